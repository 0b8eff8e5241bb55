//! The shading language's standard library as the compiler sees it: every function's name,
//! overloads and output arguments ([`SIGNATURES`]), and the [`Builtin`] each overload runs.
//! What each one computes lives in [`super::exec`] (per point, over a grid).
//!
//! A signature is written compactly: the return type then the argument types, one letter each —
//! `f` float, `p` point, `v` vector, `n` normal, `c` color, `t` any triple (point, vector,
//! normal or colour), `m` matrix, `s` string, `x` anything; upper case marks an output argument
//! (the function writes it), a trailing `.` takes any number of further arguments like the last
//! one (min/max operands, spline values) and a trailing `*` any further arguments at all
//! (optional texture parameters, printf values). A return of `t` has the type of the
//! first triple argument; `_` is void.

use serde::{Deserialize, Serialize};

/// A standard-library function (one per distinct behaviour; overloads may share one).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[allow(missing_docs)]
pub enum Builtin {
    Radians,
    Degrees,
    Sin,
    Asin,
    Cos,
    Acos,
    Tan,
    Atan,
    Atan2,
    Pow,
    Exp,
    Sqrt,
    InverseSqrt,
    Log,
    LogBase,
    Mod,
    Abs,
    Sign,
    Floor,
    Ceil,
    Round,
    Min,
    Max,
    Clamp,
    Mix,
    Step,
    Smoothstep,
    Filterstep,
    Spline,
    SplineBasis,
    Du,
    Dv,
    Deriv,
    Random,
    Noise,
    PNoise,
    CellNoise,
    XComp,
    YComp,
    ZComp,
    SetXComp,
    SetYComp,
    SetZComp,
    Length,
    Normalize,
    Distance,
    PtLineD,
    RotatePoint,
    Area,
    FaceForward,
    FaceForward3,
    Reflect,
    Refract,
    Fresnel,
    FresnelRT,
    Transform,
    Transform2,
    TransformM,
    TransformSM,
    VTransform,
    VTransform2,
    VTransformM,
    VTransformSM,
    NTransform,
    NTransform2,
    NTransformM,
    NTransformSM,
    Depth,
    CalculateNormal,
    Comp,
    SetComp,
    CTransform,
    CTransform2,
    MComp,
    MSetComp,
    Determinant,
    Translate,
    RotateMatrix,
    ScaleMatrix,
    Concat,
    Printf,
    Format,
    Match,
    Ambient,
    Diffuse,
    Specular,
    SpecularBrdf,
    Phong,
    Trace,
    Shadow,
    Texture,
    Environment,
    Bump,
    TextureInfo,
    MsgSurface,
    MsgDisplacement,
    MsgLightsource,
    MsgAtmosphere,
    MsgIncident,
    MsgOpposite,
    Attribute,
    OptionQuery,
    RendererInfo,
    IsNan,
    Bake,
    Occlusion,
    Bake3d,
    Texture3d,
}

impl Builtin {
    /// True when the result varies over the grid even for uniform arguments (it depends on the
    /// grid's topology, the lights, or per-point randomness).
    pub fn always_varying(self) -> bool {
        use Builtin::*;
        matches!(
            self,
            Du | Dv
                | Deriv
                | Random
                | Area
                | CalculateNormal
                | Ambient
                | Diffuse
                | Specular
                | Phong
                | Trace
                | Shadow
                | Texture
                | Environment
                | Bump
                | Occlusion
                | Bake3d
                | Texture3d
        )
    }
    /// True when the function needs the grid's topology (finite differences).
    pub fn needs_topology(self) -> bool {
        use Builtin::*;
        matches!(self, Du | Dv | Deriv | Area | CalculateNormal | Filterstep | Texture | Environment | Bump | Bake3d)
    }
}

/// One overload: name, `ret(args)` in the letter code, and what it runs.
#[derive(Clone, Copy, Debug)]
pub struct Signature {
    /// Function name.
    pub name: &'static str,
    /// Return letter.
    pub ret: u8,
    /// Argument letters (see the module docs).
    pub args: &'static str,
    /// The behaviour.
    pub func: Builtin,
}

macro_rules! sigs {
    ($($name:literal $ret:literal $args:literal $func:ident;)*) => {
        /// Every overload, in preference order for equal matches.
        pub const SIGNATURES: &[Signature] = &[$(Signature { name: $name, ret: $ret, args: $args, func: Builtin::$func }),*];
    };
}

sigs! {
    "radians" b'f' "f" Radians;
    "degrees" b'f' "f" Degrees;
    "sin" b'f' "f" Sin;
    "asin" b'f' "f" Asin;
    "cos" b'f' "f" Cos;
    "acos" b'f' "f" Acos;
    "tan" b'f' "f" Tan;
    "atan" b'f' "f" Atan;
    "atan" b'f' "ff" Atan2;
    "pow" b'f' "ff" Pow;
    "pow" b't' "tf" Pow;
    "exp" b'f' "f" Exp;
    "exp" b't' "t" Exp;
    "sqrt" b'f' "f" Sqrt;
    "sqrt" b't' "t" Sqrt;
    "inversesqrt" b'f' "f" InverseSqrt;
    "log" b'f' "f" Log;
    "log" b'f' "ff" LogBase;
    "mod" b'f' "ff" Mod;
    "mod" b't' "tf" Mod;
    "abs" b'f' "f" Abs;
    "abs" b't' "t" Abs;
    "sign" b'f' "f" Sign;
    "floor" b'f' "f" Floor;
    "floor" b't' "t" Floor;
    "ceil" b'f' "f" Ceil;
    "ceil" b't' "t" Ceil;
    "round" b'f' "f" Round;
    "round" b't' "t" Round;
    "min" b'f' "ff." Min;
    "min" b't' "tt." Min;
    "max" b'f' "ff." Max;
    "max" b't' "tt." Max;
    "clamp" b'f' "fff" Clamp;
    "clamp" b't' "ttt" Clamp;
    "clamp" b't' "tff" Clamp;
    "mix" b'f' "fff" Mix;
    "mix" b't' "ttf" Mix;
    "mix" b't' "ttt" Mix;
    "step" b'f' "ff" Step;
    "smoothstep" b'f' "fff" Smoothstep;
    "filterstep" b'f' "ff*" Filterstep;
    "spline" b'f' "ff." Spline;
    "spline" b't' "ft." Spline;
    "spline" b'f' "sff." SplineBasis;
    "spline" b't' "sft." SplineBasis;
    "Du" b'f' "f" Du;
    "Du" b'v' "t" Du;
    "Dv" b'f' "f" Dv;
    "Dv" b'v' "t" Dv;
    "Deriv" b'f' "ff" Deriv;
    "Deriv" b'v' "tf" Deriv;
    "random" b'f' "" Random;
    "random" b'c' "" Random;
    "random" b'p' "" Random;
    "random" b'v' "" Random;
    "noise" b'f' "f" Noise;
    "noise" b'f' "ff" Noise;
    "noise" b'f' "p" Noise;
    "noise" b'f' "pf" Noise;
    "noise" b'c' "f" Noise;
    "noise" b'c' "ff" Noise;
    "noise" b'c' "p" Noise;
    "noise" b'c' "pf" Noise;
    "noise" b'p' "f" Noise;
    "noise" b'p' "ff" Noise;
    "noise" b'p' "p" Noise;
    "noise" b'p' "pf" Noise;
    "noise" b'v' "f" Noise;
    "noise" b'v' "ff" Noise;
    "noise" b'v' "p" Noise;
    "noise" b'v' "pf" Noise;
    "pnoise" b'f' "ff" PNoise;
    "pnoise" b'f' "ffff" PNoise;
    "pnoise" b'f' "pp" PNoise;
    "pnoise" b'f' "pfpf" PNoise;
    "pnoise" b'c' "ff" PNoise;
    "pnoise" b'c' "ffff" PNoise;
    "pnoise" b'c' "pp" PNoise;
    "pnoise" b'c' "pfpf" PNoise;
    "pnoise" b'p' "ff" PNoise;
    "pnoise" b'p' "ffff" PNoise;
    "pnoise" b'p' "pp" PNoise;
    "pnoise" b'p' "pfpf" PNoise;
    "pnoise" b'v' "ff" PNoise;
    "pnoise" b'v' "ffff" PNoise;
    "pnoise" b'v' "pp" PNoise;
    "pnoise" b'v' "pfpf" PNoise;
    "cellnoise" b'f' "f" CellNoise;
    "cellnoise" b'f' "ff" CellNoise;
    "cellnoise" b'f' "p" CellNoise;
    "cellnoise" b'f' "pf" CellNoise;
    "cellnoise" b'c' "f" CellNoise;
    "cellnoise" b'c' "ff" CellNoise;
    "cellnoise" b'c' "p" CellNoise;
    "cellnoise" b'c' "pf" CellNoise;
    "cellnoise" b'p' "f" CellNoise;
    "cellnoise" b'p' "ff" CellNoise;
    "cellnoise" b'p' "p" CellNoise;
    "cellnoise" b'p' "pf" CellNoise;
    "cellnoise" b'v' "f" CellNoise;
    "cellnoise" b'v' "ff" CellNoise;
    "cellnoise" b'v' "p" CellNoise;
    "cellnoise" b'v' "pf" CellNoise;
    "xcomp" b'f' "t" XComp;
    "ycomp" b'f' "t" YComp;
    "zcomp" b'f' "t" ZComp;
    "setxcomp" b'_' "Tf" SetXComp;
    "setycomp" b'_' "Tf" SetYComp;
    "setzcomp" b'_' "Tf" SetZComp;
    "length" b'f' "t" Length;
    "normalize" b't' "t" Normalize;
    "distance" b'f' "pp" Distance;
    "ptlined" b'f' "ppp" PtLineD;
    "rotate" b'p' "pfpp" RotatePoint;
    "rotate" b'm' "mfv" RotateMatrix;
    "area" b'f' "p" Area;
    "faceforward" b't' "tt" FaceForward;
    "faceforward" b't' "ttt" FaceForward3;
    "reflect" b'v' "tt" Reflect;
    "refract" b'v' "ttf" Refract;
    "fresnel" b'_' "ttfFF" Fresnel;
    "fresnel" b'_' "ttfFFVV" FresnelRT;
    "transform" b'p' "sp" Transform;
    "transform" b'p' "ssp" Transform2;
    "transform" b'p' "mp" TransformM;
    "transform" b'p' "smp" TransformSM;
    "vtransform" b'v' "sv" VTransform;
    "vtransform" b'v' "ssv" VTransform2;
    "vtransform" b'v' "mv" VTransformM;
    "vtransform" b'v' "smv" VTransformSM;
    "ntransform" b'n' "sn" NTransform;
    "ntransform" b'n' "ssn" NTransform2;
    "ntransform" b'n' "mn" NTransformM;
    "ntransform" b'n' "smn" NTransformSM;
    "depth" b'f' "p" Depth;
    "calculatenormal" b'n' "p" CalculateNormal;
    "comp" b'f' "tf" Comp;
    "comp" b'f' "mff" MComp;
    "setcomp" b'_' "Tff" SetComp;
    "setcomp" b'_' "Mfff" MSetComp;
    "ctransform" b'c' "sc" CTransform;
    "ctransform" b'c' "ssc" CTransform2;
    "determinant" b'f' "m" Determinant;
    "translate" b'm' "mv" Translate;
    "scale" b'm' "mp" ScaleMatrix;
    "concat" b's' "s." Concat;
    "printf" b'_' "s*" Printf;
    "format" b's' "s*" Format;
    "match" b'f' "ss" Match;
    "ambient" b'c' "" Ambient;
    "diffuse" b'c' "n" Diffuse;
    "specular" b'c' "nvf" Specular;
    "specularbrdf" b'c' "vnvf" SpecularBrdf;
    "phong" b'c' "nvf" Phong;
    "trace" b'c' "pv" Trace;
    "trace" b'f' "pv" Trace;
    "shadow" b'f' "sp*" Shadow;
    "shadow" b'c' "sp*" Shadow;
    "texture" b'f' "s*" Texture;
    "texture" b'c' "s*" Texture;
    "environment" b'f' "s*" Environment;
    "environment" b'c' "s*" Environment;
    "bump" b'p' "snvv*" Bump;
    "textureinfo" b'f' "ssX" TextureInfo;
    "surface" b'f' "sX" MsgSurface;
    "displacement" b'f' "sX" MsgDisplacement;
    "lightsource" b'f' "sX" MsgLightsource;
    "atmosphere" b'f' "sX" MsgAtmosphere;
    "incident" b'f' "sX" MsgIncident;
    "opposite" b'f' "sX" MsgOpposite;
    "attribute" b'f' "sX" Attribute;
    "option" b'f' "sX" OptionQuery;
    "rendererinfo" b'f' "sX" RendererInfo;
    "isnan" b'f' "f" IsNan;
    "bake" b'_' "sffx" Bake;
    "occlusion" b'f' "spnf*" Occlusion;
    "bake3d" b'f' "sspn*" Bake3d;
    "texture3d" b'f' "spn*" Texture3d;
}

/// True when some overload of `name` exists.
pub fn is_builtin(name: &str) -> bool {
    SIGNATURES.iter().any(|s| s.name == name)
}
