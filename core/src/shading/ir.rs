//! The compiled form of a shader: a typed, structured instruction tree over numbered registers,
//! what [`super::compile`] produces from the syntax tree and [`super::exec`] runs over grids.
//!
//! - Every register has a static type ([`Ty`]) and optional array length; its *detail* (uniform
//!   or varying) is tracked at run time, so a value stays one scalar until something varying
//!   reaches it (the cheapest correct answer to RSL's uniform/varying inference).
//! - Control flow stays structured (`If`, `Loop`, `Illuminance`, …): the executor runs a block
//!   under a mask of active points and skips it when none is active.
//! - User functions are inlined at each call (RSL forbids recursion), so there is no call stack;
//!   an inlined body is a [`Inst::Function`] frame that `return` leaves.
//! - Programs are plain data (serde): a farm master compiles once and ships them in INIT.

use super::ast::ShaderKind;
use serde::{Deserialize, Serialize};

/// A register number.
pub type Reg = u32;

/// Static type of a register.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Ty {
    /// `float` (also booleans, as 0 and 1)
    Float,
    /// `point`
    Point,
    /// `vector`
    Vector,
    /// `normal`
    Normal,
    /// `color`
    Color,
    /// `matrix`
    Matrix,
    /// `string`
    String,
    /// no value
    Void,
}

impl Ty {
    /// Floats per element.
    pub fn width(self) -> usize {
        match self {
            Ty::Float => 1,
            Ty::Point | Ty::Vector | Ty::Normal | Ty::Color => 3,
            Ty::Matrix => 16,
            Ty::String => 1,
            Ty::Void => 0,
        }
    }
    /// True for point, vector, normal and color (three floats).
    pub fn is_triple(self) -> bool {
        matches!(self, Ty::Point | Ty::Vector | Ty::Normal | Ty::Color)
    }
    /// True for point, vector and normal.
    pub fn is_pointlike(self) -> bool {
        matches!(self, Ty::Point | Ty::Vector | Ty::Normal)
    }
    /// The RSL name.
    pub fn name(self) -> &'static str {
        match self {
            Ty::Float => "float",
            Ty::Point => "point",
            Ty::Vector => "vector",
            Ty::Normal => "normal",
            Ty::Color => "color",
            Ty::Matrix => "matrix",
            Ty::String => "string",
            Ty::Void => "void",
        }
    }
}

/// A register's declaration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RegInfo {
    /// Element type.
    pub ty: Ty,
    /// Array length (`None`: a scalar of `ty`).
    pub array: Option<u32>,
    /// A constant the register holds from the start (literals), uniform.
    pub init: Option<Const>,
}

impl RegInfo {
    /// Floats per shading point (element width times array length).
    pub fn width(&self) -> usize {
        self.ty.width() * self.array.map_or(1, |n| n as usize)
    }
}

/// A constant value.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Const {
    /// Numbers (width floats).
    Floats(Vec<f32>),
    /// Strings (one, or one per array element).
    Strs(Vec<String>),
}

/// The global variables of RSL a shader may read or write.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[allow(non_camel_case_types, missing_docs)]
pub enum Global {
    P,
    N,
    Ng,
    I,
    E,
    Cs,
    Os,
    Ci,
    Oi,
    s,
    t,
    u,
    v,
    du,
    dv,
    dPdu,
    dPdv,
    L,
    Cl,
    Ol,
    Ps,
    alpha,
    ncomps,
    time,
    dtime,
    dPdtime,
}

impl Global {
    /// Every global, for lookup by name.
    pub const ALL: [Global; 26] = [
        Global::P,
        Global::N,
        Global::Ng,
        Global::I,
        Global::E,
        Global::Cs,
        Global::Os,
        Global::Ci,
        Global::Oi,
        Global::s,
        Global::t,
        Global::u,
        Global::v,
        Global::du,
        Global::dv,
        Global::dPdu,
        Global::dPdv,
        Global::L,
        Global::Cl,
        Global::Ol,
        Global::Ps,
        Global::alpha,
        Global::ncomps,
        Global::time,
        Global::dtime,
        Global::dPdtime,
    ];

    /// The RSL name.
    pub fn name(self) -> &'static str {
        match self {
            Global::P => "P",
            Global::N => "N",
            Global::Ng => "Ng",
            Global::I => "I",
            Global::E => "E",
            Global::Cs => "Cs",
            Global::Os => "Os",
            Global::Ci => "Ci",
            Global::Oi => "Oi",
            Global::s => "s",
            Global::t => "t",
            Global::u => "u",
            Global::v => "v",
            Global::du => "du",
            Global::dv => "dv",
            Global::dPdu => "dPdu",
            Global::dPdv => "dPdv",
            Global::L => "L",
            Global::Cl => "Cl",
            Global::Ol => "Ol",
            Global::Ps => "Ps",
            Global::alpha => "alpha",
            Global::ncomps => "ncomps",
            Global::time => "time",
            Global::dtime => "dtime",
            Global::dPdtime => "dPdtime",
        }
    }

    /// The global's type.
    pub fn ty(self) -> Ty {
        match self {
            Global::P | Global::Ps => Ty::Point,
            Global::N | Global::Ng => Ty::Normal,
            Global::I | Global::L | Global::dPdu | Global::dPdv | Global::dPdtime => Ty::Vector,
            Global::E => Ty::Point,
            Global::Cs | Global::Os | Global::Ci | Global::Oi | Global::Cl | Global::Ol => Ty::Color,
            _ => Ty::Float,
        }
    }

    /// The global named `name`, if any.
    pub fn from_name(name: &str) -> Option<Global> {
        Global::ALL.iter().copied().find(|g| g.name() == name)
    }
}

/// One of a shader's instance parameters.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ParamInfo {
    /// Its name.
    pub name: String,
    /// Element type.
    pub ty: Ty,
    /// Array length.
    pub array: Option<u32>,
    /// The register holding it.
    pub reg: Reg,
    /// `output` parameter.
    pub output: bool,
    /// Declared `varying` (a primitive variable may then override it per point; uniform ones
    /// accept a primitive variable too, as PRMan does, and become varying).
    pub varying: bool,
}

/// Unary operations.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum UnaryOp {
    /// componentwise negation
    Neg,
    /// logical not (float)
    Not,
}

/// Binary operations; operand widths come from the registers (a width-1 operand broadcasts).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum BinaryOp {
    /// componentwise `+`
    Add,
    /// componentwise `-`
    Sub,
    /// componentwise `*`
    Mul,
    /// componentwise `/`
    Div,
    /// triple dot product
    Dot,
    /// triple cross product
    Cross,
    /// matrix product
    MatMul,
    /// `a * inverse(b)`
    MatDiv,
    /// every component equal (strings: same text)
    Eq,
    /// some component differs
    Ne,
    /// `<`
    Lt,
    /// `<=`
    Le,
    /// `>`
    Gt,
    /// `>=`
    Ge,
    /// logical and
    And,
    /// logical or
    Or,
}

/// Conversions between types.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Conversion {
    /// float to a triple: all three components
    Splat3,
    /// float to a matrix: that value on the diagonal
    Diagonal,
}

/// What a typecast with a space does.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum SpaceCast {
    /// A point from the named space to current.
    Point,
    /// A vector.
    Vector,
    /// A normal.
    Normal,
    /// A colour from the named colour space to rgb.
    Color,
    /// `matrix "space" m`: m from the named space (space-to-current times m).
    Matrix,
}

/// An instruction.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Inst {
    /// `dst = src` at every point (temporaries: no mask needed).
    Copy {
        /// destination
        dst: Reg,
        /// source
        src: Reg,
    },
    /// `dst = src` at the active points (assignment to a variable).
    Store {
        /// the variable
        dst: Reg,
        /// the value
        src: Reg,
    },
    /// `dst[index] = src` at the active points.
    StoreElem {
        /// the array variable
        dst: Reg,
        /// the element index (float, rounded down)
        index: Reg,
        /// the value
        src: Reg,
    },
    /// `dst = src[index]`.
    LoadElem {
        /// destination
        dst: Reg,
        /// the array
        src: Reg,
        /// the element index
        index: Reg,
    },
    /// `dst = op src`
    Unary {
        /// operation
        op: UnaryOp,
        /// destination
        dst: Reg,
        /// operand
        src: Reg,
    },
    /// `dst = a op b`
    Binary {
        /// operation
        op: BinaryOp,
        /// destination
        dst: Reg,
        /// left operand
        a: Reg,
        /// right operand
        b: Reg,
    },
    /// `dst = convert(src)`
    Convert {
        /// conversion
        conv: Conversion,
        /// destination
        dst: Reg,
        /// source
        src: Reg,
    },
    /// `dst = type "space" src`
    SpaceCast {
        /// what kind of value
        kind: SpaceCast,
        /// destination
        dst: Reg,
        /// the space's name (a string register)
        space: Reg,
        /// the value
        src: Reg,
    },
    /// `dst = (srcs[0], srcs[1], …)`: a triple or matrix from floats, or an array from its
    /// elements (each source one element wide).
    Pack {
        /// destination
        dst: Reg,
        /// the parts, in order
        srcs: Vec<Reg>,
    },
    /// `cond ? a : b` per point, into a temporary.
    Select {
        /// destination
        dst: Reg,
        /// condition
        cond: Reg,
        /// where the condition holds
        a: Reg,
        /// elsewhere
        b: Reg,
    },
    /// A standard-library function.
    Call {
        /// which one
        func: super::builtins::Builtin,
        /// the result (`None` for void functions)
        dst: Option<Reg>,
        /// arguments
        args: Vec<Reg>,
        /// registers the function writes besides its result (output arguments), in the
        /// compiler's order for that function; the compiler stores them back into variables.
        outs: Vec<Reg>,
    },
    /// `if`
    If {
        /// condition (float)
        cond: Reg,
        /// where it holds
        then: Vec<Inst>,
        /// elsewhere
        otherwise: Vec<Inst>,
    },
    /// `while`/`for`: `cond_code` computes `cond` before each pass.
    Loop {
        /// computes the condition
        cond_code: Vec<Inst>,
        /// the condition (`None`: always true)
        cond: Option<Reg>,
        /// the body
        body: Vec<Inst>,
        /// run after the body (`for`'s step), also for points that `continue`d
        step: Vec<Inst>,
    },
    /// `break n`
    Break(u32),
    /// `continue n`
    Continue(u32),
    /// An inlined function body: `return` leaves it.
    Function {
        /// the body
        body: Vec<Inst>,
    },
    /// `return` (the value was stored already)
    Return,
    /// `illuminance`: the body runs once per light reaching each point, with `L` and `Cl` set.
    Illuminance {
        /// light category filter (a string register)
        category: Option<Reg>,
        /// the surface position
        pos: Reg,
        /// axis and cone half-angle; `None`: every direction
        cone: Option<(Reg, Reg)>,
        /// the body
        body: Vec<Inst>,
        /// the surface's `L` and `Cl` registers, set per light
        l: Reg,
        /// see `l`
        cl: Reg,
    },
    /// `illuminate` (light shaders): sets `L = Ps - pos` and runs the body where the cone holds.
    Illuminate {
        /// the light's position
        pos: Reg,
        /// axis and cone half-angle
        cone: Option<(Reg, Reg)>,
        /// the body
        body: Vec<Inst>,
    },
    /// `solar` (light shaders): `L` is the axis (or, with no axis, the direction to the point).
    Solar {
        /// axis and cone half-angle
        cone: Option<(Reg, Reg)>,
        /// the body
        body: Vec<Inst>,
    },
}

/// A compiled shader.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Program {
    /// surface, light, …
    pub kind: ShaderKind,
    /// The shader's name.
    pub name: String,
    /// The file it came from (for messages).
    pub file: String,
    /// Every register.
    pub regs: Vec<RegInfo>,
    /// Instance parameters, in declaration order.
    pub params: Vec<ParamInfo>,
    /// The globals the shader reads or writes, with their registers.
    pub globals: Vec<(Global, Reg)>,
    /// Computes the parameters' defaults (run before the RIB's values are applied).
    pub init: Vec<Inst>,
    /// The body.
    pub body: Vec<Inst>,
    /// A light with an `illuminate` or `solar` statement (the others are ambient lights).
    pub has_illuminate: bool,
    /// The builtins the program calls that need grid topology (Du, Dv, area, …), so the
    /// executor knows to keep it; also a quick "reads derivatives" test.
    pub uses_derivatives: bool,
    /// The other shaders whose parameters this one reads by message passing.
    pub reads: MessageReads,
}

/// Which shaders' parameters a program reads (`surface("Kd", x)`, `lightsource(…)`, …), so
/// the shaders it reads from export their values only when someone asks.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct MessageReads {
    /// `surface()`
    pub surface: bool,
    /// `displacement()`
    pub displacement: bool,
    /// `lightsource()`
    pub lightsource: bool,
    /// `atmosphere()`
    pub atmosphere: bool,
}

impl MessageReads {
    /// What any of `programs` reads.
    pub fn of<'a>(programs: impl IntoIterator<Item = &'a Program>) -> Self {
        programs.into_iter().fold(Self::default(), |a, p| MessageReads {
            surface: a.surface || p.reads.surface,
            displacement: a.displacement || p.reads.displacement,
            lightsource: a.lightsource || p.reads.lightsource,
            atmosphere: a.atmosphere || p.reads.atmosphere,
        })
    }
}

impl Program {
    /// The register of `global`, when the shader uses it.
    pub fn global(&self, global: Global) -> Option<Reg> {
        self.globals.iter().find(|(g, _)| *g == global).map(|&(_, r)| r)
    }
    /// The parameter named `name`.
    pub fn param(&self, name: &str) -> Option<&ParamInfo> {
        self.params.iter().find(|p| p.name == name)
    }
    /// True when the program calls `func` anywhere (its body or its parameters' defaults).
    pub fn calls(&self, func: super::builtins::Builtin) -> bool {
        let call = |inst: &Inst| matches!(inst, Inst::Call { func: f, .. } if *f == func);
        any_inst(&self.init, &call) || any_inst(&self.body, &call)
    }
}

impl Inst {
    /// The blocks nested in the instruction (an `if`'s sides, a loop's condition code, body and
    /// step, a function's or lighting statement's body), empty ones for the rest.
    pub fn blocks(&self) -> [&[Inst]; 3] {
        match self {
            Inst::If { then, otherwise, .. } => [then, otherwise, &[]],
            Inst::Loop { cond_code, body, step, .. } => [cond_code, body, step],
            Inst::Function { body } | Inst::Illuminance { body, .. } | Inst::Illuminate { body, .. } | Inst::Solar { body, .. } => [body, &[], &[]],
            _ => [&[], &[], &[]],
        }
    }
}

/// True when some instruction of `code`, or of the blocks nested in it, satisfies `pred`.
pub fn any_inst(code: &[Inst], pred: &impl Fn(&Inst) -> bool) -> bool {
    code.iter().any(|inst| pred(inst) || inst.blocks().iter().any(|b| any_inst(b, pred)))
}
