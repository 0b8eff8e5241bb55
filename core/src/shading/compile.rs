//! From the syntax tree to a [`Program`]: name resolution, type checking, overload resolution
//! against the standard library ([`super::builtins`]) and user functions, and code generation.
//!
//! - Every expression gets a fresh register (temporaries are computed at every point, so only
//!   stores into variables need the executor's mask).
//! - User functions are inlined at each call; a call that reaches a function already being
//!   inlined is refused as recursion. Output parameters bound to a variable alias it; other
//!   parameters alias the argument's register when the body never assigns them (no copy).
//! - A nested function sees the variables of the scopes around its definition (RISpec asks for
//!   `extern`; declaring one is accepted and checked, leaving it out is accepted too, as PRMan
//!   and Aqsis do).
//! - Types: point, vector and normal convert into each other freely and to colour (with the
//!   compilers scenes were written for); a float promotes to a triple or a matrix.

use super::SlError;
use super::ast::{self, AssignOp, BaseType, BinOp, Expr, ExprKind, Loc, ShaderKind, Stmt, UnOp};
use super::builtins::{Builtin, SIGNATURES, Signature};
use super::ir::{BinaryOp, Const, Conversion, Global, Inst, ParamInfo, Program, Reg, RegInfo, SpaceCast, Ty, UnaryOp};
use std::collections::HashMap;

/// Compiles the shader named `name` (or the unit's only shader when `name` is `None`).
pub fn compile(unit: &ast::Unit, name: Option<&str>) -> Result<Program, SlError> {
    let shader = match name {
        Some(n) => unit.shaders.iter().find(|s| s.name == n),
        None => unit.shaders.first(),
    };
    let Some(shader) = shader else {
        let file = unit.files.first().cloned().unwrap_or_default();
        let message = match name {
            Some(n) => format!("no shader named \"{n}\" in this file"),
            None => "the file defines no shader".to_string(),
        };
        return Err(SlError { file, line: 1, col: 1, message });
    };
    let mut c = Compiler::new(unit, shader.kind);
    c.shader(shader)?;
    let file = unit.files.first().cloned().unwrap_or_default();
    Ok(Program {
        kind: shader.kind,
        name: shader.name.clone(),
        file,
        regs: c.regs,
        params: c.params,
        globals: c.globals,
        init: c.init,
        body: c.code,
        has_illuminate: c.has_illuminate,
        uses_derivatives: c.uses_derivatives,
        reads: c.reads,
    })
}

/// A typed value: the register holding it.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Val {
    reg: Reg,
    ty: Ty,
    array: Option<u32>,
}

/// A variable in scope.
#[derive(Clone, Copy, Debug)]
struct Var {
    reg: Reg,
    ty: Ty,
    array: Option<u32>,
}

/// A user function visible in a scope, with the scopes it was defined in.
#[derive(Clone)]
struct FuncDef<'u> {
    def: &'u ast::Function,
    env: Vec<Scope<'u>>,
}

#[derive(Clone, Default)]
struct Scope<'u> {
    vars: HashMap<String, Var>,
    funcs: HashMap<String, Vec<FuncDef<'u>>>,
}

/// An inlined function being compiled: where `return` stores, and the loop depth it started at.
struct Frame {
    ret: Option<Val>,
    loops_at_entry: u32,
}

struct Compiler<'u> {
    unit: &'u ast::Unit,
    kind: ShaderKind,
    regs: Vec<RegInfo>,
    params: Vec<ParamInfo>,
    globals: Vec<(Global, Reg)>,
    scopes: Vec<Scope<'u>>,
    file_funcs: HashMap<String, Vec<FuncDef<'u>>>,
    inlining: Vec<String>,
    frames: Vec<Frame>,
    loops: u32,
    code: Vec<Inst>,
    init: Vec<Inst>,
    has_illuminate: bool,
    uses_derivatives: bool,
    reads: crate::shading::ir::MessageReads,
    float_consts: HashMap<u32, Reg>,
    inlined: usize,
}

/// Deepest chain of inlined calls.
const MAX_INLINE_DEPTH: usize = 64;

/// Most function bodies inlined into one shader: functions that each call the next twice
/// would otherwise grow the program exponentially.
const MAX_INLINED: usize = 20_000;

impl<'u> Compiler<'u> {
    fn new(unit: &'u ast::Unit, kind: ShaderKind) -> Self {
        let mut file_funcs: HashMap<String, Vec<FuncDef<'u>>> = HashMap::new();
        for f in &unit.functions {
            file_funcs.entry(f.name.clone()).or_default().push(FuncDef { def: f, env: Vec::new() });
        }
        Compiler {
            unit,
            kind,
            regs: Vec::new(),
            params: Vec::new(),
            globals: Vec::new(),
            scopes: vec![Scope::default()],
            file_funcs,
            inlining: Vec::new(),
            frames: Vec::new(),
            loops: 0,
            code: Vec::new(),
            init: Vec::new(),
            has_illuminate: false,
            uses_derivatives: false,
            reads: Default::default(),
            float_consts: HashMap::new(),
            inlined: 0,
        }
    }

    fn err(&self, loc: Loc, message: impl Into<String>) -> SlError {
        let file = self.unit.files.get(loc.file as usize).cloned().unwrap_or_default();
        SlError { file, line: loc.line, col: loc.col, message: message.into() }
    }

    fn reg(&mut self, ty: Ty, array: Option<u32>) -> Reg {
        self.regs.push(RegInfo { ty, array, init: None });
        (self.regs.len() - 1) as Reg
    }

    fn temp(&mut self, ty: Ty) -> Val {
        Val { reg: self.reg(ty, None), ty, array: None }
    }

    fn float_const(&mut self, value: f32) -> Val {
        if let Some(&reg) = self.float_consts.get(&value.to_bits()) {
            return Val { reg, ty: Ty::Float, array: None };
        }
        self.regs.push(RegInfo { ty: Ty::Float, array: None, init: Some(Const::Floats(vec![value])) });
        let reg = (self.regs.len() - 1) as Reg;
        self.float_consts.insert(value.to_bits(), reg);
        Val { reg, ty: Ty::Float, array: None }
    }

    fn str_const(&mut self, value: &str) -> Val {
        self.regs.push(RegInfo { ty: Ty::String, array: None, init: Some(Const::Strs(vec![value.to_string()])) });
        Val { reg: (self.regs.len() - 1) as Reg, ty: Ty::String, array: None }
    }

    fn emit(&mut self, inst: Inst) {
        self.code.push(inst);
    }

    /// Compiles `f` into a separate instruction list.
    fn block<T>(&mut self, f: impl FnOnce(&mut Self) -> Result<T, SlError>) -> Result<(Vec<Inst>, T), SlError> {
        let saved = std::mem::take(&mut self.code);
        let result = f(self);
        let code = std::mem::replace(&mut self.code, saved);
        result.map(|r| (code, r))
    }

    fn global(&mut self, g: Global) -> Val {
        if let Some(&(_, reg)) = self.globals.iter().find(|(x, _)| *x == g) {
            return Val { reg, ty: g.ty(), array: None };
        }
        let reg = self.reg(g.ty(), None);
        self.globals.push((g, reg));
        Val { reg, ty: g.ty(), array: None }
    }

    fn lookup(&self, name: &str) -> Option<Var> {
        self.scopes.iter().rev().find_map(|s| s.vars.get(name).copied())
    }

    fn declare(&mut self, name: &str, var: Var) {
        if let Some(scope) = self.scopes.last_mut() {
            scope.vars.insert(name.to_string(), var);
        }
    }

    fn shader(&mut self, shader: &'u ast::ShaderDef) -> Result<(), SlError> {
        if shader.kind == ShaderKind::Transformation {
            return Err(self.err(shader.loc, "transformation shaders are not supported"));
        }
        for p in &shader.params {
            let ty = base_ty(p.ty.base);
            if ty == Ty::Void {
                return Err(self.err(p.loc, format!("parameter \"{}\" cannot be void", p.name)));
            }
            let array = self.array_len(p.array, p.default.as_ref(), p.loc)?;
            let reg = self.reg(ty, array);
            let var = Var { reg, ty, array };
            if let Some(default) = &p.default {
                let (code, value) = self.block(|c| {
                    let v = c.expr(default, Some(ty))?;
                    c.coerce_to(v, var, default.loc)
                })?;
                self.init.extend(code);
                self.init.push(Inst::Copy { dst: reg, src: value.reg });
            }
            self.params.push(ParamInfo { name: p.name.clone(), ty, array, reg, output: p.output, varying: p.ty.detail == Some(ast::Detail::Varying) });
            self.declare(&p.name, var);
        }
        self.scopes.push(Scope::default());
        self.frames.push(Frame { ret: None, loops_at_entry: 0 });
        let (body, ()) = self.block(|c| c.stmts(&shader.body))?;
        self.frames.pop();
        self.scopes.pop();
        self.code = vec![Inst::Function { body }];
        Ok(())
    }

    /// The array length of a declaration: written, or from an array literal for `[]`.
    fn array_len(&self, array: Option<ast::ArrayLen>, init: Option<&Expr>, loc: Loc) -> Result<Option<u32>, SlError> {
        match array {
            None => Ok(None),
            Some(ast::ArrayLen::Fixed(n)) if n > 0 && n <= 1 << 16 => Ok(Some(n as u32)),
            Some(ast::ArrayLen::Fixed(n)) => Err(self.err(loc, format!("array length {n} is out of range"))),
            Some(ast::ArrayLen::Unsized) => match init.map(|e| &e.kind) {
                Some(ExprKind::ArrayLit(items)) if !items.is_empty() => Ok(Some(items.len() as u32)),
                _ => Err(self.err(loc, "an array of unspecified length needs an initialiser {…}")),
            },
        }
    }

    fn stmts(&mut self, stmts: &'u [Stmt]) -> Result<(), SlError> {
        stmts.iter().try_for_each(|s| self.stmt(s))
    }

    fn scoped(&mut self, stmt: &'u Stmt) -> Result<Vec<Inst>, SlError> {
        self.scopes.push(Scope::default());
        let result = self.block(|c| c.stmt(stmt));
        self.scopes.pop();
        result.map(|(code, ())| code)
    }

    fn condition(&mut self, e: &'u Expr) -> Result<Reg, SlError> {
        let v = self.expr(e, Some(Ty::Float))?;
        if v.ty != Ty::Float || v.array.is_some() {
            return Err(self.err(e.loc, format!("a condition must be a float or a comparison, not a {}", v.ty.name())));
        }
        Ok(v.reg)
    }

    fn stmt(&mut self, stmt: &'u Stmt) -> Result<(), SlError> {
        match stmt {
            Stmt::Empty => Ok(()),
            Stmt::Expr(e) => self.expr(e, None).map(drop),
            Stmt::Block(stmts) => {
                self.scopes.push(Scope::default());
                let r = self.stmts(stmts);
                self.scopes.pop();
                r
            }
            Stmt::Decls { is_extern, ty, vars, loc, .. } => self.decls(*is_extern, *ty, vars, *loc),
            Stmt::If { cond, then, otherwise } => {
                let cond = self.condition(cond)?;
                let then = self.scoped(then)?;
                let otherwise = match otherwise {
                    Some(s) => self.scoped(s)?,
                    None => Vec::new(),
                };
                self.emit(Inst::If { cond, then, otherwise });
                Ok(())
            }
            Stmt::While { cond, body } => {
                let (cond_code, cond) = self.block(|c| c.condition(cond))?;
                self.loops += 1;
                let body = self.scoped(body);
                self.loops -= 1;
                self.emit(Inst::Loop { cond_code, cond: Some(cond), body: body?, step: Vec::new() });
                Ok(())
            }
            Stmt::For { init, cond, step, body } => {
                if let Some(init) = init {
                    self.expr(init, None)?;
                }
                let (cond_code, cond) = match cond {
                    Some(cond) => {
                        let (code, reg) = self.block(|c| c.condition(cond))?;
                        (code, Some(reg))
                    }
                    None => (Vec::new(), None),
                };
                self.loops += 1;
                let body = self.scoped(body);
                self.loops -= 1;
                let body = body?;
                let (step, _) = match step {
                    Some(step) => self.block(|c| c.expr(step, None).map(drop))?,
                    None => (Vec::new(), ()),
                };
                self.emit(Inst::Loop { cond_code, cond, body, step });
                Ok(())
            }
            Stmt::Break(n, loc) | Stmt::Continue(n, loc) => {
                let available = self.loops - self.frames.last().map_or(0, |f| f.loops_at_entry);
                if *n == 0 || *n > available {
                    let what = if matches!(stmt, Stmt::Break(..)) { "break" } else { "continue" };
                    return Err(self.err(*loc, format!("{what} {n} is not inside {n} loop(s)")));
                }
                self.emit(if matches!(stmt, Stmt::Break(..)) { Inst::Break(*n) } else { Inst::Continue(*n) });
                Ok(())
            }
            Stmt::Return(value, loc) => {
                let ret = self.frames.last().and_then(|f| f.ret);
                match (value, ret) {
                    (Some(e), Some(ret)) => {
                        let v = self.expr(e, Some(ret.ty))?;
                        let v = self.coerce(v, ret.ty, e.loc)?;
                        self.emit(Inst::Store { dst: ret.reg, src: v.reg });
                    }
                    (Some(e), None) => {
                        if self.frames.len() <= 1 {
                            return Err(self.err(*loc, "a shader cannot return a value"));
                        }
                        // A void function returning an expression: evaluate it, as C does.
                        self.expr(e, None)?;
                    }
                    (None, _) => {}
                }
                self.emit(Inst::Return);
                Ok(())
            }
            Stmt::Illuminance { args, body, loc } => self.illuminance(args, body, *loc),
            Stmt::Illuminate { args, body, loc } => {
                if self.kind != ShaderKind::Light {
                    return Err(self.err(*loc, "illuminate is only allowed in light shaders"));
                }
                self.has_illuminate = true;
                let (pos, cone) = match args.as_slice() {
                    [pos] => (self.triple_arg(pos)?, None),
                    [pos, axis, angle] => {
                        let pos = self.triple_arg(pos)?;
                        let axis = self.triple_arg(axis)?;
                        let angle = self.float_arg(angle)?;
                        (pos, Some((axis, angle)))
                    }
                    _ => return Err(self.err(*loc, "illuminate takes (position) or (position, axis, angle)")),
                };
                self.global(Global::L);
                self.global(Global::Ps);
                self.loops += 1;
                let body = self.scoped(body);
                self.loops -= 1;
                self.emit(Inst::Illuminate { pos, cone, body: body? });
                Ok(())
            }
            Stmt::Solar { args, body, loc } => {
                if self.kind != ShaderKind::Light {
                    return Err(self.err(*loc, "solar is only allowed in light shaders"));
                }
                self.has_illuminate = true;
                let cone = match args.as_slice() {
                    [] => None,
                    [axis, angle] => {
                        let axis = self.triple_arg(axis)?;
                        let angle = self.float_arg(angle)?;
                        Some((axis, angle))
                    }
                    _ => return Err(self.err(*loc, "solar takes () or (axis, angle)")),
                };
                self.global(Global::L);
                self.global(Global::Ps);
                self.loops += 1;
                let body = self.scoped(body);
                self.loops -= 1;
                self.emit(Inst::Solar { cone, body: body? });
                Ok(())
            }
            Stmt::Gather(loc) => Err(self.err(*loc, "gather is not supported: this renderer does not trace rays")),
            Stmt::Function(f) => {
                let env = self.scopes.clone();
                if let Some(scope) = self.scopes.last_mut() {
                    scope.funcs.entry(f.name.clone()).or_default().push(FuncDef { def: f, env });
                }
                Ok(())
            }
        }
    }

    fn triple_arg(&mut self, e: &'u Expr) -> Result<Reg, SlError> {
        let v = self.expr(e, Some(Ty::Point))?;
        Ok(self.coerce(v, Ty::Point, e.loc)?.reg)
    }

    fn float_arg(&mut self, e: &'u Expr) -> Result<Reg, SlError> {
        let v = self.expr(e, Some(Ty::Float))?;
        Ok(self.coerce(v, Ty::Float, e.loc)?.reg)
    }

    fn illuminance(&mut self, args: &'u [Expr], body: &'u Stmt, loc: Loc) -> Result<(), SlError> {
        if !matches!(self.kind, ShaderKind::Surface | ShaderKind::Volume) {
            return Err(self.err(loc, "illuminance is only allowed in surface and volume shaders"));
        }
        let mut rest = args;
        let mut category = None;
        if let Some(first) = rest.first() {
            let mark = self.code.len();
            let v = self.expr(first, None)?;
            if v.ty == Ty::String {
                category = Some(v.reg);
                rest = &rest[1..];
            } else {
                // Not a category: it is compiled again below as the position.
                self.code.truncate(mark);
            }
        }
        let (pos, cone) = match rest {
            [pos] => (self.triple_arg(pos)?, None),
            [pos, axis, angle] => {
                let pos = self.triple_arg(pos)?;
                let axis = self.triple_arg(axis)?;
                let angle = self.float_arg(angle)?;
                (pos, Some((axis, angle)))
            }
            _ => return Err(self.err(loc, "illuminance takes ([category,] position [, axis, angle])")),
        };
        let l = self.global(Global::L).reg;
        let cl = self.global(Global::Cl).reg;
        self.loops += 1;
        let body = self.scoped(body);
        self.loops -= 1;
        self.emit(Inst::Illuminance { category, pos, cone, body: body?, l, cl });
        Ok(())
    }

    fn decls(&mut self, is_extern: bool, ty: ast::TypeSpec, vars: &'u [ast::VarDecl], loc: Loc) -> Result<(), SlError> {
        let base = base_ty(ty.base);
        if base == Ty::Void {
            return Err(self.err(loc, "a variable cannot be void"));
        }
        for var in vars {
            if is_extern {
                // Must name a variable of an enclosing scope or a global.
                if let Some(found) = self.lookup(&var.name) {
                    self.declare(&var.name, found);
                } else if let Some(g) = self.global_named(&var.name) {
                    let v = self.global(g);
                    self.declare(&var.name, Var { reg: v.reg, ty: v.ty, array: None });
                } else {
                    return Err(self.err(var.loc, format!("extern \"{}\" names no variable of an enclosing scope", var.name)));
                }
                continue;
            }
            let array = self.array_len(var.array, var.init.as_ref(), var.loc)?;
            let reg = self.reg(base, array);
            let target = Var { reg, ty: base, array };
            if let Some(init) = &var.init {
                let value = self.expr(init, Some(base))?;
                let value = self.coerce_to(value, target, init.loc)?;
                self.emit(Inst::Copy { dst: reg, src: value.reg });
            }
            self.declare(&var.name, target);
        }
        Ok(())
    }

    /// Converts `v` to scalar type `ty`.
    fn coerce(&mut self, v: Val, ty: Ty, loc: Loc) -> Result<Val, SlError> {
        if v.array.is_some() {
            return Err(self.err(loc, format!("an array of {} cannot be used as a single {}", v.ty.name(), ty.name())));
        }
        if v.ty == ty {
            return Ok(v);
        }
        if v.ty.is_triple() && ty.is_triple() {
            return Ok(Val { ty, ..v });
        }
        let conv = match (v.ty, ty) {
            (Ty::Float, t) if t.is_triple() => Conversion::Splat3,
            (Ty::Float, Ty::Matrix) => Conversion::Diagonal,
            _ => return Err(self.err(loc, format!("cannot convert a {} to a {}", v.ty.name(), ty.name()))),
        };
        let out = self.temp(ty);
        self.emit(Inst::Convert { conv, dst: out.reg, src: v.reg });
        Ok(out)
    }

    /// Converts `v` to the type of variable `target` (arrays must match in length).
    fn coerce_to(&mut self, v: Val, target: Var, loc: Loc) -> Result<Val, SlError> {
        match (target.array, v.array) {
            (None, _) => self.coerce(v, target.ty, loc),
            (Some(n), Some(m)) if n == m && (v.ty == target.ty || (v.ty.is_triple() && target.ty.is_triple())) => Ok(Val { ty: target.ty, ..v }),
            (Some(n), _) => {
                Err(self.err(loc, format!("cannot assign a {}{} to an array of {} {}", v.ty.name(), v.array.map_or(String::new(), |m| format!("[{m}]")), n, target.ty.name())))
            }
        }
    }

    fn expr(&mut self, e: &'u Expr, expected: Option<Ty>) -> Result<Val, SlError> {
        match &e.kind {
            ExprKind::Number(x) => Ok(self.float_const(*x)),
            ExprKind::Str(s) => Ok(self.str_const(s)),
            ExprKind::Ident(name) => self.ident(name, e.loc),
            ExprKind::Index { base, index } => {
                let b = self.expr(base, None)?;
                let Some(_) = b.array else {
                    return Err(self.err(e.loc, format!("a {} cannot be indexed (only arrays, and texture names in texture calls)", b.ty.name())));
                };
                let i = self.float_arg(index)?;
                let out = self.temp(b.ty);
                self.emit(Inst::LoadElem { dst: out.reg, src: b.reg, index: i });
                Ok(out)
            }
            ExprKind::Call { name, args } => self.call(name, args, expected, e.loc),
            ExprKind::Unary { op, expr } => {
                let v = self.expr(expr, expected)?;
                if v.array.is_some() || v.ty == Ty::String {
                    return Err(self.err(e.loc, format!("operator {} needs a number, not a {}", unop_text(*op), v.ty.name())));
                }
                match op {
                    UnOp::Plus => Ok(v),
                    UnOp::Neg => {
                        let out = self.temp(v.ty);
                        self.emit(Inst::Unary { op: UnaryOp::Neg, dst: out.reg, src: v.reg });
                        Ok(out)
                    }
                    UnOp::Not => {
                        let out = self.temp(Ty::Float);
                        self.emit(Inst::Unary { op: UnaryOp::Not, dst: out.reg, src: v.reg });
                        Ok(out)
                    }
                }
            }
            ExprKind::Binary { op, lhs, rhs } => {
                let hint = if matches!(op, BinOp::Add | BinOp::Sub | BinOp::Mul | BinOp::Div) { expected } else { None };
                let a = self.expr(lhs, hint)?;
                let b = self.expr(rhs, hint)?;
                self.binary(*op, a, b, e.loc)
            }
            ExprKind::Assign { op, target, value } => self.assign(*op, target, value, e.loc),
            ExprKind::IncDec { target, delta, prefix } => {
                let old = self.expr(target, None)?;
                if old.ty != Ty::Float || old.array.is_some() {
                    return Err(self.err(e.loc, "++ and -- need a float variable"));
                }
                let saved = if *prefix {
                    None
                } else {
                    let t = self.temp(Ty::Float);
                    self.emit(Inst::Copy { dst: t.reg, src: old.reg });
                    Some(t)
                };
                let one = self.float_const(f32::from(*delta));
                let new = self.temp(Ty::Float);
                self.emit(Inst::Binary { op: BinaryOp::Add, dst: new.reg, a: old.reg, b: one.reg });
                self.store(target, new, e.loc)?;
                Ok(saved.unwrap_or(new))
            }
            ExprKind::Cond { cond, then, otherwise } => {
                let c = self.condition(cond)?;
                let a = self.expr(then, expected)?;
                let b = self.expr(otherwise, expected)?;
                let ty = unify(a.ty, b.ty).ok_or_else(|| self.err(e.loc, format!("the branches of ?: have types {} and {}", a.ty.name(), b.ty.name())))?;
                let a = self.coerce(a, ty, then.loc)?;
                let b = self.coerce(b, ty, otherwise.loc)?;
                let out = self.temp(ty);
                self.emit(Inst::Select { dst: out.reg, cond: c, a: a.reg, b: b.reg });
                Ok(out)
            }
            ExprKind::Cast { ty, space, expr } => self.cast(*ty, space.as_deref(), expr, e.loc),
            ExprKind::Tuple(items) => {
                let ty = match (items.len(), expected) {
                    (3, Some(t)) if t.is_triple() => t,
                    (3, _) => Ty::Point,
                    (16, _) => Ty::Matrix,
                    (1, _) => return self.expr(&items[0], expected),
                    (n, _) => return Err(self.err(e.loc, format!("a tuple must have 3 or 16 floats, not {n}"))),
                };
                let mut srcs = Vec::with_capacity(items.len());
                for item in items {
                    srcs.push(self.float_arg(item)?);
                }
                let out = self.temp(ty);
                self.emit(Inst::Pack { dst: out.reg, srcs });
                Ok(out)
            }
            ExprKind::ArrayLit(items) => {
                let ty = expected.unwrap_or(Ty::Float);
                let mut srcs = Vec::with_capacity(items.len());
                for item in items {
                    let v = self.expr(item, Some(ty))?;
                    srcs.push(self.coerce(v, ty, item.loc)?.reg);
                }
                if srcs.is_empty() {
                    return Err(self.err(e.loc, "an empty array initialiser"));
                }
                let reg = self.reg(ty, Some(srcs.len() as u32));
                self.emit(Inst::Pack { dst: reg, srcs });
                Ok(Val { reg, ty, array: Some(items.len() as u32) })
            }
        }
    }

    /// The global a name means in this kind of shader: light shaders also read the surface's
    /// normal as `Ns` (Aqsis's name for it there, which its occlusion and environment lights use).
    fn global_named(&self, name: &str) -> Option<Global> {
        Global::from_name(name).or_else(|| (self.kind == ShaderKind::Light && name == "Ns").then_some(Global::N))
    }

    fn ident(&mut self, name: &str, loc: Loc) -> Result<Val, SlError> {
        if let Some(v) = self.lookup(name) {
            return Ok(Val { reg: v.reg, ty: v.ty, array: v.array });
        }
        if let Some(g) = self.global_named(name) {
            return Ok(self.global(g));
        }
        if name == "PI" {
            return Ok(self.float_const(std::f32::consts::PI));
        }
        Err(self.err(loc, format!("undeclared variable \"{name}\"")))
    }

    fn binary(&mut self, op: BinOp, a: Val, b: Val, loc: Loc) -> Result<Val, SlError> {
        let bad = |c: &Self| c.err(loc, format!("operator {} cannot take a {} and a {}", binop_text(op), type_text(a), type_text(b)));
        if a.array.is_some() || b.array.is_some() {
            return Err(bad(self));
        }
        let (iop, ty) = match op {
            BinOp::Add | BinOp::Sub | BinOp::Mul | BinOp::Div => {
                let iop = match op {
                    BinOp::Add => BinaryOp::Add,
                    BinOp::Sub => BinaryOp::Sub,
                    BinOp::Mul => BinaryOp::Mul,
                    _ => BinaryOp::Div,
                };
                match (a.ty, b.ty) {
                    (Ty::String, _) | (_, Ty::String) => return Err(bad(self)),
                    (Ty::Matrix, Ty::Matrix) => match op {
                        BinOp::Mul => (BinaryOp::MatMul, Ty::Matrix),
                        BinOp::Div => (BinaryOp::MatDiv, Ty::Matrix),
                        _ => (iop, Ty::Matrix),
                    },
                    (Ty::Matrix, Ty::Float) | (Ty::Float, Ty::Matrix) => (iop, Ty::Matrix),
                    (Ty::Matrix, _) | (_, Ty::Matrix) => return Err(bad(self)),
                    (Ty::Float, t) | (t, Ty::Float) => (iop, t),
                    (x, _) => (iop, x),
                }
            }
            BinOp::Dot if a.ty.is_triple() && b.ty.is_triple() => (BinaryOp::Dot, Ty::Float),
            BinOp::Cross if a.ty.is_triple() && b.ty.is_triple() => (BinaryOp::Cross, if a.ty.is_pointlike() { Ty::Vector } else { a.ty }),
            BinOp::Dot | BinOp::Cross => return Err(bad(self)),
            BinOp::Eq | BinOp::Ne => {
                let iop = if op == BinOp::Eq { BinaryOp::Eq } else { BinaryOp::Ne };
                let ok = a.ty == b.ty || (a.ty != Ty::String && b.ty != Ty::String && (a.ty == Ty::Float || b.ty == Ty::Float || (a.ty.is_triple() && b.ty.is_triple())));
                if !ok {
                    return Err(bad(self));
                }
                (iop, Ty::Float)
            }
            BinOp::Lt | BinOp::Le | BinOp::Gt | BinOp::Ge => {
                if a.ty != Ty::Float || b.ty != Ty::Float {
                    return Err(bad(self));
                }
                let iop = match op {
                    BinOp::Lt => BinaryOp::Lt,
                    BinOp::Le => BinaryOp::Le,
                    BinOp::Gt => BinaryOp::Gt,
                    _ => BinaryOp::Ge,
                };
                (iop, Ty::Float)
            }
            BinOp::And | BinOp::Or => {
                if a.ty != Ty::Float || b.ty != Ty::Float {
                    return Err(bad(self));
                }
                (if op == BinOp::And { BinaryOp::And } else { BinaryOp::Or }, Ty::Float)
            }
        };
        let out = self.temp(ty);
        self.emit(Inst::Binary { op: iop, dst: out.reg, a: a.reg, b: b.reg });
        Ok(out)
    }

    /// The variable (and element index) an assignment target names.
    fn lvalue(&mut self, target: &'u Expr) -> Result<(Var, Option<Reg>), SlError> {
        match &target.kind {
            ExprKind::Ident(name) => {
                if let Some(v) = self.lookup(name) {
                    return Ok((v, None));
                }
                if let Some(g) = self.global_named(name) {
                    let v = self.global(g);
                    return Ok((Var { reg: v.reg, ty: v.ty, array: None }, None));
                }
                Err(self.err(target.loc, format!("undeclared variable \"{name}\"")))
            }
            ExprKind::Index { base, index } => {
                let (var, inner) = self.lvalue(base)?;
                if inner.is_some() || var.array.is_none() {
                    return Err(self.err(target.loc, "only array variables can be indexed on the left of ="));
                }
                let i = self.float_arg(index)?;
                Ok((var, Some(i)))
            }
            _ => Err(self.err(target.loc, "this cannot be assigned to (not a variable or array element)")),
        }
    }

    fn store(&mut self, target: &'u Expr, value: Val, loc: Loc) -> Result<(), SlError> {
        let (var, index) = self.lvalue(target)?;
        match index {
            None => {
                let v = self.coerce_to(value, var, loc)?;
                self.emit(Inst::Store { dst: var.reg, src: v.reg });
            }
            Some(i) => {
                let v = self.coerce(value, var.ty, loc)?;
                self.emit(Inst::StoreElem { dst: var.reg, index: i, src: v.reg });
            }
        }
        Ok(())
    }

    fn assign(&mut self, op: AssignOp, target: &'u Expr, value: &'u Expr, loc: Loc) -> Result<Val, SlError> {
        let (var, index) = self.lvalue(target)?;
        let elem_ty = var.ty;
        let v = self.expr(value, Some(elem_ty))?;
        let v = if op == AssignOp::Set {
            v
        } else {
            let current = match index {
                None => Val { reg: var.reg, ty: var.ty, array: var.array },
                Some(i) => {
                    let out = self.temp(var.ty);
                    self.emit(Inst::LoadElem { dst: out.reg, src: var.reg, index: i });
                    out
                }
            };
            let bop = match op {
                AssignOp::Add => BinOp::Add,
                AssignOp::Sub => BinOp::Sub,
                AssignOp::Mul => BinOp::Mul,
                _ => BinOp::Div,
            };
            self.binary(bop, current, v, loc)?
        };
        match index {
            None => {
                let v = self.coerce_to(v, var, value.loc)?;
                self.emit(Inst::Store { dst: var.reg, src: v.reg });
                Ok(Val { reg: var.reg, ty: var.ty, array: var.array })
            }
            Some(i) => {
                let v = self.coerce(v, var.ty, value.loc)?;
                self.emit(Inst::StoreElem { dst: var.reg, index: i, src: v.reg });
                Ok(v)
            }
        }
    }

    fn cast(&mut self, ty: BaseType, space: Option<&'u Expr>, expr: &'u Expr, loc: Loc) -> Result<Val, SlError> {
        let ty = base_ty(ty);
        if matches!(ty, Ty::Void | Ty::String) {
            let v = self.expr(expr, Some(ty))?;
            return self.coerce(v, ty, loc);
        }
        let v = self.expr(expr, Some(ty))?;
        let v = if v.ty.is_triple() && ty.is_triple() { Val { ty, ..v } } else { self.coerce(v, ty, expr.loc)? };
        let Some(space) = space else { return Ok(v) };
        let sp = self.expr(space, Some(Ty::String))?;
        if sp.ty != Ty::String {
            return Err(self.err(space.loc, "a space name must be a string"));
        }
        let kind = match ty {
            Ty::Point => SpaceCast::Point,
            Ty::Vector => SpaceCast::Vector,
            Ty::Normal => SpaceCast::Normal,
            Ty::Color => SpaceCast::Color,
            Ty::Matrix => SpaceCast::Matrix,
            _ => return Err(self.err(loc, format!("a {} has no space", ty.name()))),
        };
        let out = self.temp(ty);
        self.emit(Inst::SpaceCast { kind, dst: out.reg, space: sp.reg, src: v.reg });
        Ok(out)
    }

    fn user_functions(&self, name: &str) -> Option<Vec<FuncDef<'u>>> {
        for scope in self.scopes.iter().rev() {
            if let Some(f) = scope.funcs.get(name) {
                return Some(f.clone());
            }
        }
        self.file_funcs.get(name).cloned()
    }

    fn call(&mut self, name: &str, args: &'u [Expr], expected: Option<Ty>, loc: Loc) -> Result<Val, SlError> {
        if let Some(defs) = self.user_functions(name) {
            return self.inline(name, &defs, args, expected, loc);
        }
        if !super::builtins::is_builtin(name) {
            return Err(self.err(loc, format!("unknown function \"{name}\"")));
        }
        let texture_like = matches!(name, "texture" | "environment" | "shadow" | "bump");
        let mut vals = Vec::with_capacity(args.len() + 1);
        let mut channel = None;
        for (i, a) in args.iter().enumerate() {
            if i == 0
                && texture_like
                && let ExprKind::Index { base, index } = &a.kind
            {
                let b = self.expr(base, Some(Ty::String))?;
                if b.ty == Ty::String && b.array.is_none() {
                    channel = Some(self.float_arg(index)?);
                    vals.push(b);
                    continue;
                }
            }
            // Literal tuples take the type the function wants later; points are the default.
            vals.push(self.expr(a, None)?);
        }
        let (sig, ret) = self.resolve(name, &vals, expected).ok_or_else(|| {
            let types: Vec<String> = vals.iter().map(|v| type_text(*v)).collect();
            self.err(loc, format!("no function {name}({}) (wrong argument types or count)", types.join(", ")))
        })?;
        // Convert fixed arguments to the letters' types; collect the output arguments.
        let letters = sig.args.as_bytes();
        let mut regs = Vec::with_capacity(vals.len() + 1);
        let mut outs = Vec::new();
        let mut out_targets = Vec::new();
        let tri = first_triple(&vals, letters);
        for (i, v) in vals.iter().enumerate() {
            let letter = letter_at(letters, i);
            // texture3d's pairs after P and N: each value is an output (one register per pair,
            // in order), a variable's value stored back unless its name is a literal option.
            if sig.func == Builtin::Texture3d && i >= 3 && (i - 3) % 2 == 1 {
                let option = args.get(i - 1).is_some_and(|a| matches!(&a.kind, ExprKind::Str(k) if super::bake::is_texture3d_option(k)));
                match args.get(i) {
                    Some(arg) if !option && matches!(arg.kind, ExprKind::Ident(_)) => {
                        let (var, _) = self.lvalue(arg)?;
                        let out = self.reg(var.ty, var.array);
                        outs.push(out);
                        out_targets.push((var, out));
                        regs.push(var.reg);
                    }
                    _ => {
                        outs.push(self.reg(v.ty, v.array));
                        regs.push(v.reg);
                    }
                }
                continue;
            }
            if letter.is_ascii_uppercase() {
                let Some(arg) = args.get(i) else { continue };
                let (var, index) = self.lvalue(arg)?;
                if index.is_some() {
                    return Err(self.err(arg.loc, format!("{name}: an output argument must be a variable")));
                }
                let out = self.reg(var.ty, var.array);
                outs.push(out);
                out_targets.push((var, out));
                regs.push(var.reg);
                continue;
            }
            let target = match letter {
                b'f' => Some(Ty::Float),
                b'p' => Some(if v.ty.is_pointlike() { v.ty } else { Ty::Point }),
                b'v' => Some(if v.ty.is_pointlike() { v.ty } else { Ty::Vector }),
                b'n' => Some(if v.ty.is_pointlike() { v.ty } else { Ty::Normal }),
                b'c' => Some(Ty::Color),
                b't' => Some(if v.ty.is_triple() { v.ty } else { tri }),
                b'm' => Some(Ty::Matrix),
                _ => None,
            };
            let arg_loc = args.get(i).map_or(loc, |a| a.loc);
            let r = match target {
                Some(t) if v.array.is_none() => self.coerce(*v, t, arg_loc)?.reg,
                _ => v.reg,
            };
            regs.push(r);
            if i == 0 && texture_like {
                let ch = match channel {
                    Some(c) => c,
                    None => self.float_const(0.0).reg,
                };
                regs.push(ch);
            }
        }
        if sig.func.needs_topology() {
            self.uses_derivatives = true;
        }
        match sig.func {
            Builtin::MsgSurface => self.reads.surface = true,
            Builtin::MsgDisplacement => self.reads.displacement = true,
            Builtin::MsgLightsource => self.reads.lightsource = true,
            Builtin::MsgAtmosphere => self.reads.atmosphere = true,
            _ => {}
        }
        if matches!(sig.func, Builtin::Ambient | Builtin::Diffuse | Builtin::Specular | Builtin::Phong | Builtin::SpecularBrdf)
            && !matches!(self.kind, ShaderKind::Surface | ShaderKind::Volume)
        {
            return Err(self.err(loc, format!("{name}() needs lights: only surface and volume shaders may call it")));
        }
        if sig.func == Builtin::Diffuse || sig.func == Builtin::Specular || sig.func == Builtin::Phong || sig.func == Builtin::Ambient {
            // The lights are evaluated at the surface position.
            self.global(Global::P);
        }
        // Globals the function reads implicitly: faceforward's reference Ng, a texture's
        // default coordinates.
        if sig.func == Builtin::FaceForward {
            self.global(Global::Ng);
        }
        if matches!(sig.func, Builtin::Texture | Builtin::Bump) {
            self.global(Global::s);
            self.global(Global::t);
        }
        if matches!(sig.func, Builtin::Du | Builtin::Dv | Builtin::Deriv | Builtin::Area | Builtin::CalculateNormal | Builtin::Filterstep) {
            self.global(Global::du);
            self.global(Global::dv);
        }
        let dst = (ret != Ty::Void).then(|| self.temp(ret));
        self.emit(Inst::Call { func: sig.func, dst: dst.map(|d| d.reg), args: regs, outs });
        for (var, out) in out_targets {
            self.emit(Inst::Store { dst: var.reg, src: out });
        }
        Ok(dst.unwrap_or(Val { reg: self.float_const(0.0).reg, ty: Ty::Void, array: None }))
    }

    /// Picks the best overload of builtin `name` for `vals`, and its result type.
    fn resolve(&self, name: &str, vals: &[Val], expected: Option<Ty>) -> Option<(Signature, Ty)> {
        let mut best: Option<(u32, Signature, Ty)> = None;
        for sig in SIGNATURES.iter().filter(|s| s.name == name) {
            let Some(cost) = match_cost(sig, vals) else { continue };
            let ret = match sig.ret {
                b't' => first_triple(vals, sig.args.as_bytes()),
                r => letter_ty(r),
            };
            let cost = cost * 4
                + if expected.is_some_and(|e| e == ret || (e.is_triple() && ret.is_triple() && e != Ty::Color && ret != Ty::Color)) {
                    0
                } else if expected.is_some() {
                    2
                } else {
                    0
                };
            if best.as_ref().is_none_or(|(c, ..)| cost < *c) {
                best = Some((cost, *sig, ret));
            }
        }
        best.map(|(_, s, r)| (s, r))
    }

    fn inline(&mut self, name: &str, defs: &[FuncDef<'u>], args: &'u [Expr], expected: Option<Ty>, loc: Loc) -> Result<Val, SlError> {
        if self.inlining.iter().any(|n| n == name) {
            return Err(self.err(loc, format!("recursive call of \"{name}\": the shading language does not allow recursion")));
        }
        if self.inlining.len() >= MAX_INLINE_DEPTH {
            return Err(self.err(loc, format!("calls nested more than {MAX_INLINE_DEPTH} deep")));
        }
        self.inlined += 1;
        if self.inlined > MAX_INLINED {
            return Err(self.err(loc, format!("more than {MAX_INLINED} function calls after inlining: the shader is too large")));
        }
        let mut vals = Vec::with_capacity(args.len());
        for a in args {
            vals.push(self.expr(a, None)?);
        }
        // Best overload by argument conversions (then by return type).
        let mut best: Option<(u32, &FuncDef<'u>)> = None;
        for d in defs {
            if d.def.params.len() != vals.len() {
                continue;
            }
            let mut cost = 0;
            let mut ok = true;
            for (p, v) in d.def.params.iter().zip(&vals) {
                let pt = base_ty(p.ty.base);
                let c = if p.array.is_some() != v.array.is_some() {
                    None
                } else if pt == v.ty {
                    Some(0)
                } else if pt.is_triple() && v.ty.is_triple() {
                    Some(1)
                } else if v.ty == Ty::Float && (pt.is_triple() || pt == Ty::Matrix) && !p.output {
                    Some(2)
                } else {
                    None
                };
                match c {
                    Some(c) => cost += c,
                    None => ok = false,
                }
            }
            if !ok {
                continue;
            }
            let ret = base_ty(d.def.ret.base);
            let cost = cost * 2 + u32::from(expected.is_some_and(|e| e != ret));
            if best.as_ref().is_none_or(|(c, _)| cost < *c) {
                best = Some((cost, d));
            }
        }
        let Some((_, def)) = best else {
            let types: Vec<String> = vals.iter().map(|v| type_text(*v)).collect();
            return Err(self.err(loc, format!("no function {name}({}) matches these argument types", types.join(", "))));
        };
        let def = def.clone();
        let f = def.def;
        let ret_ty = base_ty(f.ret.base);
        // Bind parameters in a fresh scope over the definition's environment.
        let mut scope = Scope::default();
        let mut copy_back = Vec::new();
        for ((p, v), a) in f.params.iter().zip(&vals).zip(args) {
            let pt = base_ty(p.ty.base);
            let assigned = assigns(&f.body, &p.name);
            if p.output {
                match self.lvalue(a) {
                    Ok((var, None)) => {
                        scope.vars.insert(p.name.clone(), Var { reg: var.reg, ty: pt, array: var.array });
                        continue;
                    }
                    Ok((var, Some(index))) => {
                        let local = self.reg(pt, None);
                        self.emit(Inst::LoadElem { dst: local, src: var.reg, index });
                        scope.vars.insert(p.name.clone(), Var { reg: local, ty: pt, array: None });
                        copy_back.push((var, index, local));
                        continue;
                    }
                    Err(_) => return Err(self.err(a.loc, format!("argument for output parameter \"{}\" of {name} must be a variable", p.name))),
                }
            }
            let v = if p.array.is_some() { *v } else { self.coerce(*v, pt, a.loc)? };
            if assigned {
                let local = self.reg(pt, v.array);
                self.emit(Inst::Copy { dst: local, src: v.reg });
                scope.vars.insert(p.name.clone(), Var { reg: local, ty: pt, array: v.array });
            } else {
                scope.vars.insert(p.name.clone(), Var { reg: v.reg, ty: pt, array: v.array });
            }
        }
        let ret = (ret_ty != Ty::Void).then(|| self.temp(ret_ty));
        let mut env = if def.env.is_empty() { vec![Scope::default()] } else { def.env.clone() };
        env.push(scope);
        let saved_scopes = std::mem::replace(&mut self.scopes, env);
        self.inlining.push(name.to_string());
        self.frames.push(Frame { ret, loops_at_entry: self.loops });
        let body = self.block(|c| c.stmts(&f.body));
        self.frames.pop();
        self.inlining.pop();
        self.scopes = saved_scopes;
        let (body, ()) = body?;
        self.emit(Inst::Function { body });
        for (var, index, local) in copy_back {
            self.emit(Inst::StoreElem { dst: var.reg, index, src: local });
        }
        Ok(ret.unwrap_or(Val { reg: self.float_const(0.0).reg, ty: Ty::Void, array: None }))
    }
}

/// True when `stmts` may assign to the variable `name` (any assignment whose target is it,
/// and any call passing it, which might be to an output parameter).
fn assigns(stmts: &[Stmt], name: &str) -> bool {
    fn expr(e: &Expr, name: &str) -> bool {
        match &e.kind {
            ExprKind::Assign { target, value, .. } => is_named(target, name) || expr(target, name) || expr(value, name),
            ExprKind::IncDec { target, .. } => is_named(target, name),
            ExprKind::Call { args, .. } => args.iter().any(|a| is_named(a, name) || expr(a, name)),
            ExprKind::Index { base, index } => expr(base, name) || expr(index, name),
            ExprKind::Unary { expr: x, .. } => expr(x, name),
            ExprKind::Binary { lhs, rhs, .. } => expr(lhs, name) || expr(rhs, name),
            ExprKind::Cond { cond, then, otherwise } => expr(cond, name) || expr(then, name) || expr(otherwise, name),
            ExprKind::Cast { space, expr: x, .. } => space.as_ref().is_some_and(|s| expr(s, name)) || expr(x, name),
            ExprKind::Tuple(items) | ExprKind::ArrayLit(items) => items.iter().any(|i| expr(i, name)),
            ExprKind::Number(_) | ExprKind::Str(_) | ExprKind::Ident(_) => false,
        }
    }
    fn is_named(e: &Expr, name: &str) -> bool {
        match &e.kind {
            ExprKind::Ident(n) => n == name,
            ExprKind::Index { base, .. } => is_named(base, name),
            _ => false,
        }
    }
    fn stmt(s: &Stmt, name: &str) -> bool {
        match s {
            Stmt::Expr(e) => expr(e, name),
            Stmt::Decls { vars, .. } => vars.iter().any(|v| v.init.as_ref().is_some_and(|i| expr(i, name))),
            Stmt::Block(b) => b.iter().any(|s| stmt(s, name)),
            Stmt::If { cond, then, otherwise } => expr(cond, name) || stmt(then, name) || otherwise.as_ref().is_some_and(|o| stmt(o, name)),
            Stmt::While { cond, body } => expr(cond, name) || stmt(body, name),
            Stmt::For { init, cond, step, body } => [init, cond, step].iter().any(|x| x.as_ref().is_some_and(|e| expr(e, name))) || stmt(body, name),
            Stmt::Return(Some(e), _) => expr(e, name),
            Stmt::Illuminance { args, body, .. } | Stmt::Illuminate { args, body, .. } | Stmt::Solar { args, body, .. } => args.iter().any(|a| expr(a, name)) || stmt(body, name),
            // A nested function may assign it through `extern`: be safe.
            Stmt::Function(_) => true,
            Stmt::Return(None, _) | Stmt::Break(..) | Stmt::Continue(..) | Stmt::Gather(_) | Stmt::Empty => false,
        }
    }
    stmts.iter().any(|s| stmt(s, name))
}

fn base_ty(b: BaseType) -> Ty {
    match b {
        BaseType::Float => Ty::Float,
        BaseType::Point => Ty::Point,
        BaseType::Vector => Ty::Vector,
        BaseType::Normal => Ty::Normal,
        BaseType::Color => Ty::Color,
        BaseType::Matrix => Ty::Matrix,
        BaseType::String => Ty::String,
        BaseType::Void => Ty::Void,
    }
}

fn letter_ty(l: u8) -> Ty {
    match l.to_ascii_lowercase() {
        b'f' => Ty::Float,
        b'p' => Ty::Point,
        b'v' => Ty::Vector,
        b'n' => Ty::Normal,
        b'c' => Ty::Color,
        b't' => Ty::Vector,
        b'm' => Ty::Matrix,
        b's' => Ty::String,
        _ => Ty::Void,
    }
}

/// The letter for argument `i`: fixed, or the variadic rule's.
fn letter_at(letters: &[u8], i: usize) -> u8 {
    let n = letters.len();
    match letters.last() {
        Some(b'.') if i + 1 >= n => letters.get(n.wrapping_sub(2)).copied().unwrap_or(b'x'),
        Some(b'*') if i + 1 >= n => b'x',
        _ => letters.get(i).copied().unwrap_or(b'x'),
    }
}

/// The type `t` letters take: the first triple argument's, a vector when there is none.
fn first_triple(vals: &[Val], letters: &[u8]) -> Ty {
    vals.iter()
        .enumerate()
        .find(|(i, v)| v.ty.is_triple() && matches!(letter_at(letters, *i).to_ascii_lowercase(), b't' | b'p' | b'v' | b'n' | b'c'))
        .map_or(Ty::Vector, |(_, v)| v.ty)
}

/// How well `vals` fit `sig` (lower is better), or `None` when they cannot.
fn match_cost(sig: &Signature, vals: &[Val]) -> Option<u32> {
    let letters = sig.args.as_bytes();
    let variadic = matches!(letters.last(), Some(b'.' | b'*'));
    let fixed = if variadic { letters.len() - 1 } else { letters.len() };
    if vals.len() < fixed || (!variadic && vals.len() > fixed) {
        return None;
    }
    let spline = matches!(sig.func, Builtin::Spline | Builtin::SplineBasis);
    let mut cost = 0;
    for (i, v) in vals.iter().enumerate() {
        let letter = letter_at(letters, i).to_ascii_lowercase();
        if v.array.is_some() && !(spline && i + 1 == vals.len() && i + 1 >= fixed) && letter != b'x' {
            return None;
        }
        cost += match (letter, v.ty) {
            (b'x', _) => 0,
            (b'f', Ty::Float) | (b's', Ty::String) | (b'm', Ty::Matrix) | (b'c', Ty::Color) => 0,
            (b'p' | b'v' | b'n', t) if t.is_pointlike() => u32::from(letter_ty(letter) != t),
            (b'p' | b'v' | b'n', Ty::Color) => 3,
            (b'c', t) if t.is_pointlike() => 3,
            (b't', t) if t.is_triple() => 0,
            (b'p' | b'v' | b'n' | b'c' | b't' | b'm', Ty::Float) => 2,
            _ => return None,
        };
    }
    // Arguments that must be lvalues are checked when the call is compiled.
    Some(cost)
}

fn unify(a: Ty, b: Ty) -> Option<Ty> {
    match (a, b) {
        _ if a == b => Some(a),
        (Ty::Float, t) | (t, Ty::Float) if t.is_triple() || t == Ty::Matrix => Some(t),
        _ if a.is_triple() && b.is_triple() => Some(a),
        _ => None,
    }
}

fn type_text(v: Val) -> String {
    match v.array {
        Some(n) => format!("{}[{n}]", v.ty.name()),
        None => v.ty.name().to_string(),
    }
}

fn unop_text(op: UnOp) -> &'static str {
    match op {
        UnOp::Neg => "-",
        UnOp::Not => "!",
        UnOp::Plus => "+",
    }
}

fn binop_text(op: BinOp) -> &'static str {
    match op {
        BinOp::Add => "+",
        BinOp::Sub => "-",
        BinOp::Mul => "*",
        BinOp::Div => "/",
        BinOp::Dot => ".",
        BinOp::Cross => "^",
        BinOp::Eq => "==",
        BinOp::Ne => "!=",
        BinOp::Lt => "<",
        BinOp::Le => "<=",
        BinOp::Gt => ">",
        BinOp::Ge => ">=",
        BinOp::And => "&&",
        BinOp::Or => "||",
    }
}
