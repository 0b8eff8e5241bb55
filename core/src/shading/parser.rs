//! Recursive-descent parsing of shading-language tokens into the [`super::ast`] syntax tree:
//! file-scope functions and shaders, statements, and expressions with RISpec's precedence.
//!
//! Precedence, low to high (as RISpec 3.2 appendix B and Aqsis's `aqsl` grammar have it):
//! assignment (right-associative), `?:`, `||`, `&&`, `== !=`, `< <= > >=`, `+ -`, `^` (cross),
//! `* /`, `.` (dot), then unary `- ! +`, prefix `++ --` and typecasts, then postfix `[]`,
//! `++ --`. A typecast applies to one unary operand: `color "hsv" (h,s,v) * 2` casts the tuple.
//!
//! Errors name the offending token's `file:line:col`. Nesting deeper than [`MAX_DEPTH`] is a
//! located error, so no input can exhaust the stack, and no tree the parser returns is deeper
//! than about that many levels (so recursive walks over it are safe too).

use std::path::{Path, PathBuf};

use super::SlError;
use super::ast::{ArrayLen, AssignOp, BaseType, BinOp, Detail, Expr, ExprKind, Function, Loc, Param, ShaderDef, ShaderKind, Stmt, TypeSpec, UnOp, Unit, VarDecl};
use super::lexer::{Kw, Punct, Tok, Token, lex};
use super::preprocess::{DirResolver, IncludeResolver, Preprocessed, preprocess};

/// Deepest nesting of statements and of operands (parentheses, calls, unary and binary
/// operators, indexing): a bound on the depth of the trees the parser builds.
pub const MAX_DEPTH: usize = 256;

/// Preprocesses, lexes and parses `source` (named `main_name`), reading includes through
/// `resolver`.
pub fn parse(main_name: &str, source: &str, resolver: &dyn IncludeResolver) -> Result<Unit, SlError> {
    let pp = preprocess(main_name, source, resolver)?;
    parse_preprocessed(&pp)
}

/// Parses the `.sl` file at `path`; includes are found beside the including file, then in
/// `include_dirs` in order.
pub fn parse_file(path: &Path, include_dirs: &[PathBuf]) -> Result<Unit, SlError> {
    let name = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|e| SlError { file: name.clone(), line: 1, col: 1, message: format!("cannot read shader source: {e}") })?;
    // Lossy: old shaders carry Latin-1 in comments, which must not stop a parse.
    let source = String::from_utf8_lossy(&bytes);
    parse(&name, &source, &DirResolver { dirs: include_dirs.to_vec() })
}

/// Lexes and parses already-preprocessed text.
pub fn parse_preprocessed(pp: &Preprocessed) -> Result<Unit, SlError> {
    let toks = lex(pp)?;
    let mut p = Parser { toks: &toks, pos: 0, pp, depth: 0 };
    let mut unit = Unit { files: pp.files.clone(), ..Unit::default() };
    loop {
        match p.peek() {
            Tok::Eof => break,
            Tok::P(Punct::Semi) => p.bump(),
            Tok::Kw(k) if shader_kind(*k).is_some() => unit.shaders.push(p.shader()?),
            Tok::Kw(k) if base_type(*k).is_some() || detail(*k).is_some() => unit.functions.push(p.function()?),
            Tok::Ident(_) => unit.functions.push(p.function()?),
            other => return Err(p.err_here(format!("expected a shader or function definition, found {other}"))),
        }
    }
    Ok(unit)
}

fn shader_kind(k: Kw) -> Option<ShaderKind> {
    Some(match k {
        Kw::Surface => ShaderKind::Surface,
        Kw::Displacement => ShaderKind::Displacement,
        Kw::Light => ShaderKind::Light,
        Kw::Volume => ShaderKind::Volume,
        Kw::Imager => ShaderKind::Imager,
        Kw::Transformation => ShaderKind::Transformation,
        _ => return None,
    })
}

fn base_type(k: Kw) -> Option<BaseType> {
    Some(match k {
        Kw::Float => BaseType::Float,
        Kw::Point => BaseType::Point,
        Kw::Vector => BaseType::Vector,
        Kw::Normal => BaseType::Normal,
        Kw::Color => BaseType::Color,
        Kw::Matrix => BaseType::Matrix,
        Kw::String => BaseType::String,
        Kw::Void => BaseType::Void,
        _ => return None,
    })
}

fn detail(k: Kw) -> Option<Detail> {
    match k {
        Kw::Uniform => Some(Detail::Uniform),
        Kw::Varying => Some(Detail::Varying),
        _ => None,
    }
}

/// Binary operators with their precedence (higher binds tighter).
fn binop(t: &Tok) -> Option<(BinOp, u8)> {
    let Tok::P(p) = t else { return None };
    Some(match p {
        Punct::OrOr => (BinOp::Or, 1),
        Punct::AndAnd => (BinOp::And, 2),
        Punct::EqEq => (BinOp::Eq, 3),
        Punct::Ne => (BinOp::Ne, 3),
        Punct::Lt => (BinOp::Lt, 4),
        Punct::Le => (BinOp::Le, 4),
        Punct::Gt => (BinOp::Gt, 4),
        Punct::Ge => (BinOp::Ge, 4),
        Punct::Plus => (BinOp::Add, 5),
        Punct::Minus => (BinOp::Sub, 5),
        Punct::Caret => (BinOp::Cross, 6),
        Punct::Star => (BinOp::Mul, 7),
        Punct::Slash => (BinOp::Div, 7),
        Punct::Dot => (BinOp::Dot, 8),
        _ => return None,
    })
}

fn assign_op(t: &Tok) -> Option<AssignOp> {
    Some(match t {
        Tok::P(Punct::Assign) => AssignOp::Set,
        Tok::P(Punct::PlusEq) => AssignOp::Add,
        Tok::P(Punct::MinusEq) => AssignOp::Sub,
        Tok::P(Punct::StarEq) => AssignOp::Mul,
        Tok::P(Punct::SlashEq) => AssignOp::Div,
        _ => return None,
    })
}

/// Returned past the end of the tokens (the lexer always ends them with one anyway).
static EOF: Token = Token { tok: Tok::Eof, loc: Loc { file: 0, line: 1, col: 1 } };

struct Parser<'a> {
    toks: &'a [Token],
    pos: usize,
    pp: &'a Preprocessed,
    depth: usize,
}

type Res<T> = Result<T, SlError>;

impl Parser<'_> {
    fn token(&self, ahead: usize) -> &Token {
        self.toks.get(self.pos + ahead).or(self.toks.last()).unwrap_or(&EOF)
    }

    fn peek(&self) -> &Tok {
        &self.token(0).tok
    }

    fn loc(&self) -> Loc {
        self.token(0).loc
    }

    fn bump(&mut self) {
        if self.pos < self.toks.len() {
            self.pos += 1;
        }
    }

    fn is(&self, p: Punct) -> bool {
        *self.peek() == Tok::P(p)
    }

    fn eat(&mut self, p: Punct) -> bool {
        let hit = self.is(p);
        if hit {
            self.bump();
        }
        hit
    }

    fn err_here(&self, message: impl Into<String>) -> SlError {
        self.pp.error(self.loc(), message)
    }

    /// Consumes `p` or fails with "expected 'p' `context`, found ...".
    fn expect(&mut self, p: Punct, context: &str) -> Res<Loc> {
        let loc = self.loc();
        if self.eat(p) { Ok(loc) } else { Err(self.err_here(format!("expected '{}' {context}, found {}", p.as_str(), self.peek()))) }
    }

    fn ident(&mut self, what: &str) -> Res<(String, Loc)> {
        let loc = self.loc();
        if let Tok::Ident(name) = self.peek() {
            let name = name.clone();
            self.bump();
            Ok((name, loc))
        } else {
            Err(self.err_here(format!("expected {what}, found {}", self.peek())))
        }
    }

    /// Runs `f` one nesting level deeper, failing past [`MAX_DEPTH`].
    fn nested<T>(&mut self, f: impl FnOnce(&mut Self) -> Res<T>) -> Res<T> {
        if self.depth >= MAX_DEPTH {
            return Err(self.err_here(format!("nesting deeper than {MAX_DEPTH} levels")));
        }
        self.depth += 1;
        let r = f(self);
        self.depth -= 1;
        r
    }

    // ----- definitions -----

    fn shader(&mut self) -> Res<ShaderDef> {
        let loc = self.loc();
        let kind = match self.peek() {
            Tok::Kw(k) => shader_kind(*k),
            _ => None,
        };
        let Some(kind) = kind else { return Err(self.err_here("expected a shader type")) };
        self.bump();
        let (name, _) = self.ident("a shader name")?;
        self.expect(Punct::LParen, "after the shader name")?;
        let params = self.formals()?;
        self.expect(Punct::RParen, "after the shader parameters")?;
        let body = self.block_body("the shader body")?;
        Ok(ShaderDef { kind, name, params, body, loc })
    }

    /// `[detail] [type] name ( formals ) { body }`
    fn function(&mut self) -> Res<Function> {
        let mut det = None;
        if let Tok::Kw(k) = self.peek()
            && let Some(d) = detail(*k)
        {
            det = Some(d);
            self.bump();
        }
        let mut base = BaseType::Void;
        if let Tok::Kw(k) = self.peek()
            && let Some(b) = base_type(*k)
        {
            base = b;
            self.bump();
        } else if det.is_some() {
            return Err(self.err_here(format!("expected a type, found {}", self.peek())));
        }
        self.function_rest(TypeSpec { detail: det, base })
    }

    /// After the return type: `name ( formals ) { body }`.
    fn function_rest(&mut self, ret: TypeSpec) -> Res<Function> {
        let (name, loc) = self.ident("a function name")?;
        self.expect(Punct::LParen, "after the function name")?;
        let params = self.formals()?;
        self.expect(Punct::RParen, "after the function parameters")?;
        let body = self.block_body("the function body")?;
        Ok(Function { ret, name, params, body, loc })
    }

    /// `{ statements }`
    fn block_body(&mut self, what: &str) -> Res<Vec<Stmt>> {
        self.expect(Punct::LBrace, &format!("to open {what}"))?;
        let mut body = Vec::new();
        while !self.is(Punct::RBrace) {
            if *self.peek() == Tok::Eof {
                return Err(self.err_here(format!("expected '}}' to close {what}, found end of input")));
            }
            body.push(self.stmt()?);
        }
        self.bump();
        Ok(body)
    }

    fn starts_type(&self) -> bool {
        matches!(self.peek(), Tok::Kw(k) if base_type(*k).is_some() || detail(*k).is_some() || *k == Kw::Output || *k == Kw::Extern)
    }

    /// `[output] [uniform|varying] type` in any order of the first two.
    fn param_type(&mut self) -> Res<(bool, TypeSpec)> {
        let mut output = false;
        let mut det = None;
        loop {
            match self.peek() {
                Tok::Kw(Kw::Output) => output = true,
                Tok::Kw(k) if detail(*k).is_some() => det = detail(*k),
                Tok::Kw(k) if base_type(*k).is_some() => break,
                other => return Err(self.err_here(format!("expected a parameter type, found {other}"))),
            }
            self.bump();
        }
        let base = match self.peek() {
            Tok::Kw(k) => base_type(*k).unwrap_or(BaseType::Void),
            _ => BaseType::Void,
        };
        self.bump();
        Ok((output, TypeSpec { detail: det, base }))
    }

    /// Parameters up to (not including) `)`: groups of one type separated by `;` (or `,`
    /// before a new type), names within a group by `,`, optional trailing `;`.
    fn formals(&mut self) -> Res<Vec<Param>> {
        let mut params = Vec::new();
        'groups: while !self.is(Punct::RParen) {
            let (output, ty) = self.param_type()?;
            loop {
                let (name, loc) = self.ident("a parameter name")?;
                let array = self.array_suffix()?;
                let default = if self.eat(Punct::Assign) { Some(self.initialiser()?) } else { None };
                params.push(Param { output, ty, name, array, default, loc });
                if !self.eat(Punct::Comma) {
                    break;
                }
                if self.starts_type() {
                    continue 'groups;
                }
            }
            if !self.eat(Punct::Semi) && !self.is(Punct::RParen) {
                return Err(self.err_here(format!("expected ';' or ')' after a parameter, found {}", self.peek())));
            }
        }
        Ok(params)
    }

    /// `[n]` or `[]`, when present.
    fn array_suffix(&mut self) -> Res<Option<ArrayLen>> {
        if !self.eat(Punct::LBracket) {
            return Ok(None);
        }
        if self.eat(Punct::RBracket) {
            return Ok(Some(ArrayLen::Unsized));
        }
        let len = match self.peek() {
            Tok::Number(v) if *v >= 0.0 && v.fract() == 0.0 && *v < 1e9 => *v as usize,
            other => return Err(self.err_here(format!("expected an array length, found {other}"))),
        };
        self.bump();
        self.expect(Punct::RBracket, "after the array length")?;
        Ok(Some(ArrayLen::Fixed(len)))
    }

    /// A default or initial value: an expression or `{a, b, ...}`.
    fn initialiser(&mut self) -> Res<Expr> {
        let loc = self.loc();
        if !self.eat(Punct::LBrace) {
            return self.assign();
        }
        let mut items = Vec::new();
        while !self.is(Punct::RBrace) {
            items.push(self.nested(Self::assign)?);
            if !self.eat(Punct::Comma) {
                break;
            }
        }
        self.expect(Punct::RBrace, "to close the array initialiser")?;
        Ok(Expr { kind: ExprKind::ArrayLit(items), loc })
    }

    // ----- statements -----

    fn stmt(&mut self) -> Res<Stmt> {
        self.nested(Self::stmt_inner)
    }

    fn stmt_inner(&mut self) -> Res<Stmt> {
        let loc = self.loc();
        match self.peek().clone() {
            Tok::P(Punct::LBrace) => Ok(Stmt::Block(self.block_body("the block")?)),
            Tok::P(Punct::Semi) => {
                self.bump();
                Ok(Stmt::Empty)
            }
            Tok::Kw(Kw::If) => {
                self.bump();
                let cond = self.paren_expr("'if'")?;
                let then = Box::new(self.stmt()?);
                let otherwise = if *self.peek() == Tok::Kw(Kw::Else) {
                    self.bump();
                    Some(Box::new(self.stmt()?))
                } else {
                    None
                };
                Ok(Stmt::If { cond, then, otherwise })
            }
            Tok::Kw(Kw::While) => {
                self.bump();
                let cond = self.paren_expr("'while'")?;
                Ok(Stmt::While { cond, body: Box::new(self.stmt()?) })
            }
            Tok::Kw(Kw::For) => {
                self.bump();
                self.expect(Punct::LParen, "after 'for'")?;
                let init = if self.is(Punct::Semi) { None } else { Some(self.expr()?) };
                self.expect(Punct::Semi, "after the 'for' initialiser")?;
                let cond = if self.is(Punct::Semi) { None } else { Some(self.expr()?) };
                self.expect(Punct::Semi, "after the 'for' condition")?;
                let step = if self.is(Punct::RParen) { None } else { Some(self.expr()?) };
                self.expect(Punct::RParen, "after the 'for' step")?;
                Ok(Stmt::For { init, cond, step, body: Box::new(self.stmt()?) })
            }
            Tok::Kw(k @ (Kw::Break | Kw::Continue)) => {
                self.bump();
                let levels = match self.peek() {
                    Tok::Number(v) if *v >= 1.0 && v.fract() == 0.0 && *v < 1e9 => {
                        let n = *v as u32;
                        self.bump();
                        n
                    }
                    Tok::Number(_) => return Err(self.err_here(format!("expected a level count of 1 or more after '{}'", k.as_str()))),
                    _ => 1,
                };
                self.expect(Punct::Semi, &format!("after '{}'", k.as_str()))?;
                Ok(if k == Kw::Break { Stmt::Break(levels, loc) } else { Stmt::Continue(levels, loc) })
            }
            Tok::Kw(Kw::Return) => {
                self.bump();
                let value = if self.is(Punct::Semi) { None } else { Some(self.expr()?) };
                self.expect(Punct::Semi, "after 'return'")?;
                Ok(Stmt::Return(value, loc))
            }
            Tok::Kw(k @ (Kw::Illuminance | Kw::Illuminate | Kw::Solar)) => {
                self.bump();
                self.expect(Punct::LParen, &format!("after '{}'", k.as_str()))?;
                let args = self.args()?;
                let body = Box::new(self.stmt()?);
                Ok(match k {
                    Kw::Illuminance => Stmt::Illuminance { args, body, loc },
                    Kw::Illuminate => Stmt::Illuminate { args, body, loc },
                    _ => Stmt::Solar { args, body, loc },
                })
            }
            Tok::Kw(Kw::Gather) => {
                self.bump();
                self.skip_parens("'gather'")?;
                // The body (and an `else` branch) are parsed to find their end, then dropped.
                self.stmt()?;
                if *self.peek() == Tok::Kw(Kw::Else) {
                    self.bump();
                    self.stmt()?;
                }
                Ok(Stmt::Gather(loc))
            }
            Tok::Kw(Kw::Else) => Err(self.err_here("'else' without 'if'")),
            _ if self.starts_type() => self.decl_or_function(),
            Tok::Ident(_) if self.is_void_function_def() => {
                let f = self.function_rest(TypeSpec { detail: None, base: BaseType::Void })?;
                Ok(Stmt::Function(f))
            }
            _ => {
                let e = self.expr()?;
                self.expect(Punct::Semi, "after expression")?;
                Ok(Stmt::Expr(e))
            }
        }
    }

    /// `( expr )` after a keyword.
    fn paren_expr(&mut self, after: &str) -> Res<Expr> {
        self.expect(Punct::LParen, &format!("after {after}"))?;
        let e = self.expr()?;
        self.expect(Punct::RParen, &format!("after the {after} condition"))?;
        Ok(e)
    }

    /// Skips a balanced `( ... )`.
    fn skip_parens(&mut self, after: &str) -> Res<()> {
        self.expect(Punct::LParen, &format!("after {after}"))?;
        let mut depth = 1usize;
        while depth > 0 {
            match self.peek() {
                Tok::P(Punct::LParen) => depth += 1,
                Tok::P(Punct::RParen) => depth -= 1,
                Tok::Eof => return Err(self.err_here(format!("expected ')' to close the {after} arguments, found end of input"))),
                _ => {}
            }
            self.bump();
        }
        Ok(())
    }

    /// At `name (`: whether the matching `)` is followed by `{` (a nested function with no
    /// return type written) rather than being a call.
    fn is_void_function_def(&self) -> bool {
        if self.token(1).tok != Tok::P(Punct::LParen) {
            return false;
        }
        let mut depth = 0usize;
        for (k, t) in self.toks.iter().enumerate().skip(self.pos + 1) {
            match t.tok {
                Tok::P(Punct::LParen) => depth += 1,
                Tok::P(Punct::RParen) => {
                    depth = depth.saturating_sub(1);
                    if depth == 0 {
                        return self.toks.get(k + 1).is_some_and(|n| n.tok == Tok::P(Punct::LBrace));
                    }
                }
                // Braces cannot be in a call's arguments: stop early on broken input.
                Tok::P(Punct::LBrace | Punct::RBrace) | Tok::Eof => return false,
                _ => {}
            }
        }
        false
    }

    /// A declaration statement, or a nested function with a return type.
    fn decl_or_function(&mut self) -> Res<Stmt> {
        let loc = self.loc();
        let (mut is_extern, mut output, mut det) = (false, false, None);
        let base = loop {
            match self.peek() {
                Tok::Kw(Kw::Extern) => is_extern = true,
                Tok::Kw(Kw::Output) => output = true,
                Tok::Kw(k) if detail(*k).is_some() => det = detail(*k),
                Tok::Kw(k) if base_type(*k).is_some() => {
                    let b = base_type(*k).unwrap_or(BaseType::Void);
                    self.bump();
                    break b;
                }
                other => return Err(self.err_here(format!("expected a type, found {other}"))),
            }
            self.bump();
        };
        let ty = TypeSpec { detail: det, base };
        if !is_extern && !output && matches!(self.peek(), Tok::Ident(_)) && self.token(1).tok == Tok::P(Punct::LParen) {
            return Ok(Stmt::Function(self.function_rest(ty)?));
        }
        let mut vars = Vec::new();
        loop {
            let (name, vloc) = self.ident("a variable name")?;
            let array = self.array_suffix()?;
            let init = if self.eat(Punct::Assign) { Some(self.initialiser()?) } else { None };
            vars.push(VarDecl { name, array, init, loc: vloc });
            if !self.eat(Punct::Comma) {
                break;
            }
        }
        self.expect(Punct::Semi, "after declaration")?;
        Ok(Stmt::Decls { is_extern, output, ty, vars, loc })
    }

    // ----- expressions -----

    fn expr(&mut self) -> Res<Expr> {
        self.assign()
    }

    /// Call and statement arguments after `(`, through the closing `)`.
    fn args(&mut self) -> Res<Vec<Expr>> {
        let mut args = Vec::new();
        if self.eat(Punct::RParen) {
            return Ok(args);
        }
        loop {
            args.push(self.nested(Self::assign)?);
            if self.eat(Punct::RParen) {
                return Ok(args);
            }
            if !self.eat(Punct::Comma) {
                return Err(self.err_here(format!("expected ',' or ')' in the argument list, found {}", self.peek())));
            }
        }
    }

    fn assign(&mut self) -> Res<Expr> {
        let target = self.cond()?;
        let Some(op) = assign_op(self.peek()) else { return Ok(target) };
        if !matches!(target.kind, ExprKind::Ident(_) | ExprKind::Index { .. }) {
            return Err(self.pp.error(target.loc, format!("cannot assign to this expression (before '{}')", assign_op_str(op))));
        }
        self.bump();
        let value = self.nested(Self::assign)?;
        let loc = target.loc;
        Ok(Expr { kind: ExprKind::Assign { op, target: Box::new(target), value: Box::new(value) }, loc })
    }

    fn cond(&mut self) -> Res<Expr> {
        let c = self.binary(1)?;
        if !self.eat(Punct::Question) {
            return Ok(c);
        }
        let then = self.nested(Self::assign)?;
        self.expect(Punct::Colon, "in the conditional expression")?;
        let otherwise = self.nested(Self::cond)?;
        let loc = c.loc;
        Ok(Expr { kind: ExprKind::Cond { cond: Box::new(c), then: Box::new(then), otherwise: Box::new(otherwise) }, loc })
    }

    /// Left-associative binary operators of precedence `min` and above.
    ///
    /// Each operator of a chain counts as a nesting level: `a + b + c` builds a tree as deep as
    /// the chain is long, and trees are walked (and dropped) recursively.
    fn binary(&mut self, min: u8) -> Res<Expr> {
        let mut lhs = self.unary()?;
        let saved = self.depth;
        while let Some((op, prec)) = binop(self.peek()) {
            if prec < min {
                break;
            }
            self.deeper()?;
            self.bump();
            let rhs = self.binary(prec + 1)?;
            let loc = lhs.loc;
            lhs = Expr { kind: ExprKind::Binary { op, lhs: Box::new(lhs), rhs: Box::new(rhs) }, loc };
        }
        self.depth = saved;
        Ok(lhs)
    }

    /// One more nesting level that the caller gives back itself.
    fn deeper(&mut self) -> Res<()> {
        if self.depth >= MAX_DEPTH {
            return Err(self.err_here(format!("nesting deeper than {MAX_DEPTH} levels")));
        }
        self.depth += 1;
        Ok(())
    }

    fn unary(&mut self) -> Res<Expr> {
        let loc = self.loc();
        let op = match self.peek() {
            Tok::P(Punct::Minus) => Some(UnOp::Neg),
            Tok::P(Punct::Bang) => Some(UnOp::Not),
            Tok::P(Punct::Plus) => Some(UnOp::Plus),
            _ => None,
        };
        if let Some(op) = op {
            self.bump();
            let expr = self.nested(Self::unary)?;
            return Ok(Expr { kind: ExprKind::Unary { op, expr: Box::new(expr) }, loc });
        }
        if let Tok::P(p @ (Punct::PlusPlus | Punct::MinusMinus)) = *self.peek() {
            self.bump();
            let target = self.nested(Self::unary)?;
            let delta = if p == Punct::PlusPlus { 1 } else { -1 };
            return Ok(Expr { kind: ExprKind::IncDec { target: Box::new(target), delta, prefix: true }, loc });
        }
        if let Tok::Kw(k) = *self.peek()
            && let Some(ty) = base_type(k)
        {
            if ty == BaseType::Void {
                return Err(self.err_here("expected an expression, found 'void'"));
            }
            self.bump();
            // `type "space" operand`: the string is a space when an operand follows it.
            let mut space = None;
            if let Tok::Str(s) = self.peek()
                && self.starts_operand(1)
            {
                space = Some(Box::new(Expr { kind: ExprKind::Str(s.clone()), loc: self.loc() }));
                self.bump();
            }
            let expr = self.nested(Self::unary)?;
            return Ok(Expr { kind: ExprKind::Cast { ty, space, expr: Box::new(expr) }, loc });
        }
        self.postfix()
    }

    /// Whether the token `ahead` can begin a unary expression.
    fn starts_operand(&self, ahead: usize) -> bool {
        match &self.token(ahead).tok {
            Tok::Ident(_) | Tok::Number(_) | Tok::Str(_) => true,
            Tok::Kw(k) => base_type(*k).is_some_and(|b| b != BaseType::Void),
            Tok::P(p) => matches!(p, Punct::LParen | Punct::Minus | Punct::Plus | Punct::Bang | Punct::PlusPlus | Punct::MinusMinus),
            Tok::Eof => false,
        }
    }

    fn postfix(&mut self) -> Res<Expr> {
        let mut e = self.primary()?;
        let saved = self.depth;
        loop {
            let loc = e.loc;
            // Like a binary chain, `a[1][2]` and `a++ ++` nest one level per suffix.
            if matches!(self.peek(), Tok::P(Punct::LBracket | Punct::PlusPlus | Punct::MinusMinus)) {
                self.deeper()?;
            }
            match self.peek() {
                Tok::P(Punct::LBracket) => {
                    self.bump();
                    let index = self.nested(Self::assign)?;
                    self.expect(Punct::RBracket, "after the index")?;
                    e = Expr { kind: ExprKind::Index { base: Box::new(e), index: Box::new(index) }, loc };
                }
                Tok::P(p @ (Punct::PlusPlus | Punct::MinusMinus)) => {
                    let delta = if *p == Punct::PlusPlus { 1 } else { -1 };
                    self.bump();
                    e = Expr { kind: ExprKind::IncDec { target: Box::new(e), delta, prefix: false }, loc };
                }
                _ => {
                    self.depth = saved;
                    return Ok(e);
                }
            }
        }
    }

    fn primary(&mut self) -> Res<Expr> {
        let loc = self.loc();
        let kind = match self.peek().clone() {
            Tok::Number(v) => {
                self.bump();
                ExprKind::Number(v)
            }
            Tok::Str(s) => {
                self.bump();
                ExprKind::Str(s)
            }
            Tok::Ident(name) => {
                self.bump();
                if self.eat(Punct::LParen) {
                    let args = self.args()?;
                    ExprKind::Call { name, args }
                } else {
                    ExprKind::Ident(name)
                }
            }
            // The message-passing functions `surface()` and `displacement()` share their names
            // with shader-type keywords.
            Tok::Kw(k @ (Kw::Surface | Kw::Displacement)) if matches!(&self.token(1).tok, Tok::P(Punct::LParen)) => {
                self.bump();
                self.bump();
                let args = self.args()?;
                let name = if k == Kw::Surface { "surface" } else { "displacement" };
                ExprKind::Call { name: name.to_string(), args }
            }
            Tok::P(Punct::LParen) => {
                self.bump();
                let first = self.nested(Self::assign)?;
                if self.eat(Punct::RParen) {
                    // A parenthesised expression keeps its own kind; its location is the `(`.
                    return Ok(Expr { kind: first.kind, loc });
                }
                let mut items = vec![first];
                while self.eat(Punct::Comma) {
                    items.push(self.nested(Self::assign)?);
                }
                if !self.is(Punct::RParen) {
                    return Err(self.err_here(format!("expected ',' or ')' in the parenthesised expression, found {}", self.peek())));
                }
                if items.len() != 3 && items.len() != 16 {
                    return Err(self.pp.error(loc, format!("a tuple has 3 or 16 elements, this one has {}", items.len())));
                }
                self.bump();
                ExprKind::Tuple(items)
            }
            other => return Err(self.err_here(format!("expected an expression, found {other}"))),
        };
        Ok(Expr { kind, loc })
    }
}

fn assign_op_str(op: AssignOp) -> &'static str {
    match op {
        AssignOp::Set => "=",
        AssignOp::Add => "+=",
        AssignOp::Sub => "-=",
        AssignOp::Mul => "*=",
        AssignOp::Div => "/=",
    }
}

#[cfg(test)]
mod tests;
