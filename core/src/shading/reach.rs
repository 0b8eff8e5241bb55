//! Which standard functions a shader *instance* can reach: its program walked with the values
//! its parameters are known to hold, so that a call under a branch the instance never takes
//! (`if (bake == 1) bake3d(…)` with `bake` 0, the usual way a shader library makes baking
//! optional) does not count. The farm renders a frame that may bake with each bucket whole and
//! once final (docs/farm.md, "Baked files"), which costs it its tail sharing and early start;
//! a frame whose instances cannot bake keeps them.
//!
//! The walk is conservative: a register holds a known value only when every point has it, for
//! sure — literals, the parameters' defaults, the instance's values, and what copies,
//! comparisons and logic make of them, computed as [`super::exec`] computes them. A parameter a
//! primitive variable may set is unknown; anything written in a loop, a lighting loop, or a
//! function that returns early is unknown after it; a branch on an unknown condition walks both
//! sides and keeps only the values they agree on. Any other instruction makes what it writes
//! unknown.

use super::builtins::Builtin;
use super::ir::{BinaryOp, Const, Conversion, Inst, ParamInfo, Program, Reg, UnaryOp, any_inst};

/// True when `program`, bound to `overrides` (the instance's values: parameter index, value),
/// may call `func`. `fixed` says which parameters keep their instance value at every point (no
/// primitive variable of the frame has their name); the others are unknown.
pub fn instance_may_call(program: &Program, overrides: &[(u32, Const)], fixed: &dyn Fn(&ParamInfo) -> bool, func: Builtin) -> bool {
    let mut walk = Walk {
        known: program.regs.iter().map(|r| r.init.clone()).collect(),
        widths: program.regs.iter().map(|r| r.width()).collect(),
        globals: program.globals.iter().map(|&(_, r)| r).collect(),
        func,
        reached: false,
    };
    walk.block(&program.init);
    for (index, value) in overrides {
        if let Some(p) = program.params.get(*index as usize) {
            walk.set(p.reg, Some(value.clone()));
        }
    }
    for p in &program.params {
        if !fixed(p) {
            walk.set(p.reg, None);
        }
    }
    walk.block(&program.body);
    walk.reached
}

/// The abstract machine: a known value (or none) per register.
struct Walk {
    known: Vec<Option<Const>>,
    widths: Vec<usize>,
    /// The globals' registers: the executor sets some of them (`L`, `Cl`) in lighting loops.
    globals: Vec<Reg>,
    func: Builtin,
    reached: bool,
}

impl Walk {
    fn get(&self, r: Reg) -> Option<&Const> {
        self.known.get(r as usize).and_then(Option::as_ref)
    }

    fn set(&mut self, r: Reg, v: Option<Const>) {
        if let Some(slot) = self.known.get_mut(r as usize) {
            *slot = v;
        }
    }

    fn width(&self, r: Reg) -> usize {
        self.widths.get(r as usize).copied().unwrap_or(0)
    }

    fn floats(&self, r: Reg) -> Option<&[f32]> {
        match self.get(r)? {
            Const::Floats(v) if v.len() == self.width(r) && !v.is_empty() => Some(v),
            _ => None,
        }
    }

    fn forget_written(&mut self, code: &[Inst]) {
        let mut written = Vec::new();
        writes(code, &mut written);
        for r in written {
            self.set(r, None);
        }
    }

    fn forget_lighting(&mut self, inst: &Inst) {
        self.forget_written(std::slice::from_ref(inst));
        for r in self.globals.clone() {
            self.set(r, None);
        }
    }

    fn block(&mut self, code: &[Inst]) {
        for inst in code {
            self.inst(inst);
        }
    }

    fn inst(&mut self, inst: &Inst) {
        match inst {
            Inst::Copy { dst, src } | Inst::Store { dst, src } => {
                let v = self.get(*src).cloned();
                self.set(*dst, v);
            }
            Inst::Unary { op, dst, src } => {
                let v = self.floats(*src).map(|x| match op {
                    UnaryOp::Neg => x.iter().map(|&v| -v).collect(),
                    UnaryOp::Not => vec![f32::from(u8::from(x.iter().all(|&v| v == 0.0)))],
                });
                let v = v.filter(|v: &Vec<f32>| v.len() == self.width(*dst));
                self.set(*dst, v.map(Const::Floats));
            }
            Inst::Binary { op, dst, a, b } => {
                let v = self.binary(*op, *a, *b).filter(|_| self.width(*dst) == 1);
                self.set(*dst, v.map(|v| Const::Floats(vec![v])));
            }
            Inst::Convert { conv: Conversion::Splat3, dst, src } => {
                let v = self.floats(*src).filter(|x| x.len() == 1 && self.width(*dst) == 3).map(|x| Const::Floats(vec![x[0]; 3]));
                self.set(*dst, v);
            }
            Inst::If { cond, then, otherwise } => match self.floats(*cond).map(|c| c[0] != 0.0) {
                // A uniform condition runs one side, as the executor does.
                Some(true) => self.block(then),
                Some(false) => self.block(otherwise),
                None => {
                    let before = self.known.clone();
                    self.block(then);
                    let after_then = std::mem::replace(&mut self.known, before);
                    self.block(otherwise);
                    for (k, t) in self.known.iter_mut().zip(after_then) {
                        if *k != t {
                            *k = None;
                        }
                    }
                }
            },
            Inst::Loop { .. } => {
                // Any pass may see what an earlier one wrote.
                self.forget_written(std::slice::from_ref(inst));
                for code in inst.blocks() {
                    self.block(code);
                }
                self.forget_written(std::slice::from_ref(inst));
            }
            Inst::Illuminance { body, .. } | Inst::Illuminate { body, .. } | Inst::Solar { body, .. } => {
                // Once per light, or not at all: a loop, which sets globals too.
                self.forget_lighting(inst);
                self.block(body);
                self.forget_lighting(inst);
            }
            Inst::Function { body } => {
                self.block(body);
                // Points that returned early skipped the stores after their `return`.
                if leaves_early(body) {
                    self.forget_written(body);
                }
            }
            Inst::Call { func, .. } => {
                if *func == self.func {
                    self.reached = true;
                }
                self.forget_written(std::slice::from_ref(inst));
            }
            Inst::Break(_) | Inst::Continue(_) | Inst::Return => {}
            _ => self.forget_written(std::slice::from_ref(inst)),
        }
    }

    /// `a op b` when both are known and the executor's result is one float.
    fn binary(&self, op: BinaryOp, a: Reg, b: Reg) -> Option<f32> {
        let truth = |v: bool| f32::from(u8::from(v));
        if let (Some(Const::Strs(x)), Some(Const::Strs(y))) = (self.get(a), self.get(b)) {
            let eq = x.first() == y.first();
            return match op {
                BinaryOp::Eq => Some(truth(eq)),
                BinaryOp::Ne => Some(truth(!eq)),
                _ => None,
            };
        }
        let (x, y) = (self.floats(a)?, self.floats(b)?);
        match op {
            BinaryOp::Eq | BinaryOp::Ne => {
                // Widths broadcast from 1, as in the executor.
                let wide = x.len().max(y.len());
                if (x.len() != wide && x.len() != 1) || (y.len() != wide && y.len() != 1) {
                    return None;
                }
                let at = |v: &[f32], k: usize| v[if v.len() > 1 { k } else { 0 }];
                let eq = (0..wide).all(|k| at(x, k) == at(y, k));
                Some(truth(eq == (op == BinaryOp::Eq)))
            }
            _ if x.len() != 1 || y.len() != 1 => None,
            BinaryOp::Lt => Some(truth(x[0] < y[0])),
            BinaryOp::Le => Some(truth(x[0] <= y[0])),
            BinaryOp::Gt => Some(truth(x[0] > y[0])),
            BinaryOp::Ge => Some(truth(x[0] >= y[0])),
            BinaryOp::And => Some(truth(x[0] != 0.0 && y[0] != 0.0)),
            BinaryOp::Or => Some(truth(x[0] != 0.0 || y[0] != 0.0)),
            _ => None,
        }
    }
}

/// True when `code` holds a `return`, `break` or `continue` (points may leave before its end).
fn leaves_early(code: &[Inst]) -> bool {
    any_inst(code, &|inst| matches!(inst, Inst::Return | Inst::Break(_) | Inst::Continue(_)))
}

/// Every register `code` may write (in its nested blocks too), into `out`.
fn writes(code: &[Inst], out: &mut Vec<Reg>) {
    for inst in code {
        match inst {
            Inst::Copy { dst, .. }
            | Inst::Store { dst, .. }
            | Inst::StoreElem { dst, .. }
            | Inst::LoadElem { dst, .. }
            | Inst::Unary { dst, .. }
            | Inst::Binary { dst, .. }
            | Inst::Convert { dst, .. }
            | Inst::SpaceCast { dst, .. }
            | Inst::Pack { dst, .. }
            | Inst::Select { dst, .. } => out.push(*dst),
            Inst::Call { dst, outs, .. } => {
                out.extend(dst.iter().copied());
                out.extend(outs.iter().copied());
            }
            // `illuminate` and `solar` also set globals (`L`): [`Walk::forget_lighting`].
            Inst::Illuminance { l, cl, .. } => out.extend([*l, *cl]),
            _ => {}
        }
        for block in inst.blocks() {
            writes(block, out);
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests: a failed unwrap is a failed test
mod tests {
    use super::*;
    use crate::shading::tests::program;

    const BAKE: &str = "bake3d(\"a.ptc\", \"\", P, N, \"Ci\", Ci);";

    /// Whether `src`'s surface, with `overrides` by parameter name and `primvars` set per
    /// primitive, may reach `bake3d()`.
    fn bakes(src: &str, overrides: &[(&str, Const)], primvars: &[&str]) -> bool {
        let p = program(&src.replace("BAKE", BAKE));
        let overrides: Vec<(u32, Const)> = overrides.iter().map(|(n, v)| (p.params.iter().position(|q| q.name == *n).unwrap() as u32, v.clone())).collect();
        instance_may_call(&p, &overrides, &|q| !primvars.contains(&q.name.as_str()), Builtin::Bake3d)
    }

    fn num(v: f32) -> Const {
        Const::Floats(vec![v])
    }

    #[test]
    fn a_bake_call_under_a_branch_the_instances_values_rule_out_is_not_reached() {
        let toggle = "surface s(float bake = 0;) { Ci = 1; if (bake == 1) { BAKE } }";
        assert!(!bakes(toggle, &[], &[]), "the default, 0, rules it out");
        assert!(bakes(toggle, &[("bake", num(1.0))], &[]), "the instance's 1 reaches it");
        assert!(!bakes(toggle, &[("bake", num(2.0))], &[]));
        assert!(bakes(toggle, &[], &["bake"]), "a primitive variable may set it per primitive");
        assert!(!bakes(toggle, &[], &["Kd"]), "a primitive variable of another name does not");
        // Other ways of writing the switch.
        assert!(!bakes("surface s(float bake = 0;) { if (bake != 0) { BAKE } }", &[], &[]));
        assert!(!bakes("surface s(float bake = 0;) { if (bake) { BAKE } }", &[], &[]));
        assert!(!bakes("surface s(float bake = 0;) { if (!(bake > 0.5) || bake < 0) { } else { BAKE } }", &[], &[]));
        assert!(!bakes("surface s(float a = 1; float b = 0;) { if (a == 1 && b == 1) { BAKE } }", &[], &[]));
        let named = "surface s(string cloud = \"\";) { if (cloud != \"\") { bake3d(cloud, \"\", P, N, \"Ci\", Ci); } }";
        assert!(!bakes(named, &[], &[]));
        assert!(bakes(named, &[("cloud", Const::Strs(vec!["x.ptc".into()]))], &[]));
        // A uniform local copied from the parameter, and the else side.
        assert!(!bakes("surface s(float bake = 0;) { uniform float on = bake; if (on == 0) { Ci = 0; } else { BAKE } }", &[], &[]));
        assert!(bakes("surface s(float bake = 0;) { if (bake == 0) { BAKE } }", &[], &[]));
        // An unconditional call, and one in a loop or a lighting loop, are reached.
        assert!(bakes("surface s() { BAKE }", &[], &[]));
        assert!(bakes("surface s() { float i; for (i = 0; i < 2; i += 1) { BAKE } }", &[], &[]));
        assert!(bakes("surface s() { illuminance(P) { BAKE } }", &[], &[]));
    }

    /// What the walk cannot know counts as "may": values that vary per point, that a loop, a
    /// lighting loop or an early `return` changes, that message passing or arithmetic makes.
    #[test]
    fn a_value_the_walk_cannot_know_for_every_point_reaches_both_sides() {
        for src in [
            "surface s(float bake = 0;) { float b = bake; if (s > 0.5) b = 1; if (b == 1) { BAKE } }",
            "surface s() { float b = 0; float i; for (i = 0; i < 3; i += 1) { if (i == 2) b = 1; } if (b == 1) { BAKE } }",
            "surface s() { float b = 0; while (b < 1) { b = 1; } if (b == 1) { BAKE } }",
            "void f(output float b) { b = 0; if (s > 0.5) return; b = 1; }\nsurface s() { float b = 0; f(b); if (b == 0) { BAKE } }",
            "surface s() { float b = 0; surface(\"bake\", b); if (b == 1) { BAKE } }",
            "surface s(float bake = 0;) { if (bake + 1 == 2) { BAKE } }",
            "surface s() { float b = 0; illuminance(P) { b = 1; } if (b == 1) { BAKE } }",
            "surface s(float bake = 0;) { bake = s; if (bake == 1) { BAKE } }",
        ] {
            assert!(bakes(src, &[], &[]), "{src}");
        }
    }

    /// The scene builder decides per frame: a frame whose instances all leave the switch off
    /// renders as one that bakes nothing (on the farm: with sharing and early start).
    #[test]
    fn a_frame_whose_instances_leave_their_bake_switch_off_does_not_bake() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("maybake.sl"), format!("surface maybake(float bake = 0;) {{ Ci = Cs; if (bake == 1) {{ {BAKE} }} }}\n")).unwrap();
        let frame = |surface: &str, sphere: &str| {
            format!("FrameBegin 1\nFormat 8 8 1\nDisplay \"x.tif\" \"file\" \"rgba\"\nWorldBegin\n{surface}\nSphere 1 -1 1 360 {sphere}\nWorldEnd\nFrameEnd\n")
        };
        let rib = [
            frame("Surface \"maybake\"", ""),
            frame("Surface \"maybake\" \"float bake\" [1]", ""),
            frame("Surface \"maybake\"", "\"constant float bake\" [1]"),
            frame("Surface \"maybake\"", "\"constant float other\" [1]"),
        ]
        .concat();
        let path = dir.path().join("frames.rib");
        std::fs::write(&path, rib).unwrap();
        let scene = crate::scene::load(&path, &Default::default()).unwrap();
        let bakes: Vec<bool> = scene.frames.iter().map(|f| f.setup.bakes()).collect();
        assert_eq!(bakes, [false, true, true, false]);
        assert!(scene.frames.iter().all(|f| !f.setup.bakes_in_any_order()), "occlusion culling is on");
        assert!(scene.frames.iter().all(|f| f.setup.baking_shaders().len() == 1), "the program calls bake3d() in each");
    }

    /// With every baking piece kept out of occlusion culling, what a frame bakes depends on no
    /// order; a light that bakes needs every piece kept out.
    #[test]
    fn a_frame_bakes_in_any_order_when_its_baking_pieces_are_kept_out_of_occlusion_culling() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("glowing.sl"), "light glowing() { Cl = 1; bake3d(\"l.ptc\", \"\", Ps, Ns, \"Cl\", Cl); }\n").unwrap();
        std::fs::write(dir.path().join("baking.sl"), format!("surface baking() {{ Ci = Cs; {BAKE} }}\n")).unwrap();
        let frame = |world: &str| format!("FrameBegin 1\nFormat 8 8 1\nDisplay \"x.tif\" \"file\" \"rgba\"\nWorldBegin\n{world}\nWorldEnd\nFrameEnd\n");
        let keep = "Attribute \"cull\" \"hidden\" [0]";
        let sphere = "Sphere 1 -1 1 360";
        let rib = [
            // The baking surface kept out, the other one culled as usual.
            frame(&format!("AttributeBegin\n{keep}\nSurface \"baking\"\n{sphere}\nAttributeEnd\nSurface \"matte\"\n{sphere}")),
            // The baking surface culled.
            frame(&format!("Surface \"baking\"\n{sphere}\nAttributeBegin\n{keep}\nSurface \"matte\"\n{sphere}\nAttributeEnd")),
            // A baking light: every piece must be kept out.
            frame(&format!("LightSource \"glowing\" 1\n{keep}\nSurface \"matte\"\n{sphere}")),
            frame(&format!("LightSource \"glowing\" 1\nSurface \"matte\"\n{sphere}\n{keep}\n{sphere}")),
        ]
        .concat();
        let path = dir.path().join("frames.rib");
        std::fs::write(&path, rib).unwrap();
        let scene = crate::scene::load(&path, &Default::default()).unwrap();
        let any_order: Vec<bool> = scene.frames.iter().map(|f| f.setup.bakes_in_any_order()).collect();
        assert!(scene.frames.iter().all(|f| f.setup.bakes()));
        assert_eq!(any_order, [true, false, true, false]);
    }
}
