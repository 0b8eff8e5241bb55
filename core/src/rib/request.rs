//! The typed RenderMan Interface calls that the parser produces and every [`RiTarget`] receives.
//!
//! One variant per RISpec 3.2 request (plus the 3.3/3.4 additions Aqsis and PRMan accept), each
//! written once in the [vocabulary table](super::vocabulary). Positional arguments are typed
//! fields; the trailing parameter list is a [`ParamList`] whose entries already carry their
//! resolved declaration (from `Declare`, an inline declaration or the predeclared standard
//! names), so targets never re-parse type strings.
//!
//! [`RiTarget`]: super::RiTarget

use serde::{Deserialize, Serialize};
use std::fmt;
use std::sync::Arc;

/// Where a request starts in its source: file, 1-based line and column.
#[derive(Clone, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct SourceLoc {
    /// The file as the user named it (or `<inline>` for in-memory sources).
    pub file: Arc<str>,
    /// 1-based line.
    pub line: u32,
    /// 1-based column (in bytes).
    pub col: u32,
}

impl SourceLoc {
    /// A location in a named source.
    pub fn new(file: impl Into<Arc<str>>, line: u32, col: u32) -> Self {
        Self { file: file.into(), line, col }
    }
}

impl fmt::Display for SourceLoc {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}:{}:{}", self.file, self.line, self.col)
    }
}

/// Storage class of a primitive variable (RISpec 3.2 §5.1, plus facevertex from 3.3).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Class {
    /// One value for the whole primitive.
    Constant,
    /// One value per face / patch.
    Uniform,
    /// One value per corner of each face / patch, interpolated bilinearly.
    Varying,
    /// One value per control vertex, interpolated like the position.
    Vertex,
    /// One value per face corner, interpolated bilinearly.
    FaceVarying,
    /// One value per face corner, interpolated like the position.
    FaceVertex,
}

/// Base type of a declared parameter.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Type {
    /// `float`
    Float,
    /// `integer` / `int`
    Integer,
    /// `string`
    String,
    /// `point` (3 floats)
    Point,
    /// `vector` (3 floats)
    Vector,
    /// `normal` (3 floats)
    Normal,
    /// `color` (3 floats; ColorSamples is 3 here)
    Color,
    /// `hpoint` (4 floats)
    HPoint,
    /// `matrix` (16 floats)
    Matrix,
    /// `mpoint` (16 floats: PRMan's per-blob coordinate frame, a Blobby vertex variable)
    MPoint,
    /// `bool` (Aqsis extension, stored as integers)
    Bool,
}

impl Type {
    /// Number of scalar components of one element.
    pub fn components(self) -> usize {
        match self {
            Type::Float | Type::Integer | Type::String | Type::Bool => 1,
            Type::Point | Type::Vector | Type::Normal | Type::Color => 3,
            Type::HPoint => 4,
            Type::Matrix | Type::MPoint => 16,
        }
    }
}

/// A resolved declaration: `"uniform float[2]"` is `{Uniform, Float, 2}`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct Decl {
    /// Storage class.
    pub class: Class,
    /// Element type.
    pub ty: Type,
    /// Array length (1 when not an array).
    pub array: u32,
}

impl Decl {
    /// Scalars per value of this declaration (components × array length).
    pub fn scalars_per_value(&self) -> usize {
        self.ty.components() * self.array as usize
    }
}

/// The values of one parameter, stored compactly (floats as f32, as the renderer uses them).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum ParamValue {
    /// Float-valued (float, point, color, normal, vector, hpoint, matrix).
    Float(Vec<f32>),
    /// Integer-valued.
    Int(Vec<i32>),
    /// String-valued.
    Str(Vec<String>),
}

impl ParamValue {
    /// Number of scalars held.
    pub fn len(&self) -> usize {
        match self {
            ParamValue::Float(v) => v.len(),
            ParamValue::Int(v) => v.len(),
            ParamValue::Str(v) => v.len(),
        }
    }
    /// True when no scalar is held.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// The values as floats (integers converted), if numeric.
    pub fn as_floats(&self) -> Option<std::borrow::Cow<'_, [f32]>> {
        match self {
            ParamValue::Float(v) => Some(std::borrow::Cow::Borrowed(v)),
            ParamValue::Int(v) => Some(std::borrow::Cow::Owned(v.iter().map(|&i| i as f32).collect())),
            ParamValue::Str(_) => None,
        }
    }
}

/// One `"name" value` entry of a parameter list.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Param {
    /// The bare name (inline declaration stripped: `"uniform float Kd"` → `Kd`).
    pub name: String,
    /// The resolved declaration; `None` when the name is neither declared nor standard
    /// (the parser has already emitted a located warning for it).
    pub decl: Option<Decl>,
    /// The values.
    pub value: ParamValue,
}

/// A request's parameter list, in source order.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ParamList(pub Vec<Param>);

impl ParamList {
    /// The entry named `name`, if present (the last one wins, as in RISpec).
    pub fn get(&self, name: &str) -> Option<&Param> {
        self.0.iter().rev().find(|p| p.name == name)
    }
    /// Float values of `name` (integers converted).
    pub fn floats(&self, name: &str) -> Option<std::borrow::Cow<'_, [f32]>> {
        self.get(name).and_then(|p| p.value.as_floats())
    }
    /// First float of `name`.
    pub fn float(&self, name: &str) -> Option<f32> {
        self.floats(name).and_then(|v| v.first().copied())
    }
    /// First three floats of `name` as an array.
    pub fn float3(&self, name: &str) -> Option<[f32; 3]> {
        self.floats(name).and_then(|v| (v.len() >= 3).then(|| [v[0], v[1], v[2]]))
    }
    /// First string of `name`.
    pub fn string(&self, name: &str) -> Option<&str> {
        match &self.get(name)?.value {
            ParamValue::Str(v) => v.first().map(String::as_str),
            _ => None,
        }
    }
    /// Number of entries.
    pub fn len(&self) -> usize {
        self.0.len()
    }
    /// True when there are no entries.
    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }
}

/// A positional argument of an unrecognised or generic request.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Arg {
    /// A number.
    Number(f64),
    /// A string.
    Str(String),
    /// An array of numbers.
    Numbers(Vec<f32>),
    /// An array of strings.
    Strings(Vec<String>),
}

/// A 4×4 matrix in RIB order (row vectors, translation in the last row).
pub type RibMatrix = [f32; 16];

/// A parametric basis given by name or explicit matrix.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum BasisSpec {
    /// `"bezier"`, `"b-spline"`, `"catmull-rom"`, `"hermite"`, `"power"` (lower-case name).
    Named(String),
    /// An explicit 4×4 basis matrix.
    Matrix(RibMatrix),
}

pub use super::vocabulary::{Request, RequestGroup};

/// Handle of a light source: RIB allows integer or string handles.
#[derive(Clone, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum LightHandle {
    /// Numeric handle.
    Int(i32),
    /// String handle (RISpec 3.3+).
    Name(String),
}

/// As written in RIB: `7` or `"key"`.
impl fmt::Display for LightHandle {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            LightHandle::Int(n) => write!(f, "{n}"),
            LightHandle::Name(s) => write!(f, "\"{s}\""),
        }
    }
}

/// Handle of a retained object (ObjectBegin/ObjectInstance).
pub type ObjectHandle = LightHandle;

impl Request {
    /// True for the seven quadrics, which their arguments define (no positions).
    pub fn is_quadric(&self) -> bool {
        matches!(
            self,
            Request::Sphere { .. }
                | Request::Cone { .. }
                | Request::Cylinder { .. }
                | Request::Hyperboloid { .. }
                | Request::Paraboloid { .. }
                | Request::Disk { .. }
                | Request::Torus { .. }
        )
    }

    /// True for requests that create geometry (the geometry group, and object instances).
    pub fn is_geometry(&self) -> bool {
        self.group() == RequestGroup::Geometry || matches!(self, Request::ObjectInstance(_))
    }
}
