//! The typed RenderMan Interface calls that the parser produces and every [`RiTarget`] receives.
//!
//! One variant per RISpec 3.2 request (plus the 3.3/3.4 additions Aqsis and PRMan accept). Positional
//! arguments are typed fields; the trailing parameter list is a [`ParamList`] whose entries already
//! carry their resolved declaration (from `Declare`, an inline declaration or the predeclared
//! standard names), so targets never re-parse type strings.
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

/// Every RenderMan Interface request, typed.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[allow(missing_docs)] // variant fields are the RISpec argument names
pub enum Request {
    // ---- structure -------------------------------------------------------------------------
    Version(f32),
    Declare { name: String, declaration: String },
    FrameBegin(i32),
    FrameEnd,
    WorldBegin,
    WorldEnd,
    AttributeBegin,
    AttributeEnd,
    TransformBegin,
    TransformEnd,
    SolidBegin(String),
    SolidEnd,
    ObjectBegin(ObjectHandle),
    ObjectEnd,
    ObjectInstance(ObjectHandle),
    MotionBegin(Vec<f32>),
    MotionEnd,
    ArchiveBegin { name: String, params: ParamList },
    ArchiveEnd,
    /// Emitted by the parser when it starts reading an archive (ReadArchive or inline), for
    /// targets that report archives read; the archive's requests follow.
    ReadArchive { name: String, params: ParamList },
    IfBegin(String),
    ElseIf(String),
    Else,
    IfEnd,
    ErrorHandler(String),
    // ---- options ---------------------------------------------------------------------------
    Format { xres: i32, yres: i32, pixel_aspect: f32 },
    FrameAspectRatio(f32),
    ScreenWindow { left: f32, right: f32, bottom: f32, top: f32 },
    CropWindow { xmin: f32, xmax: f32, ymin: f32, ymax: f32 },
    Projection { name: String, params: ParamList },
    Clipping { near: f32, far: f32 },
    ClippingPlane { x: f32, y: f32, z: f32, nx: f32, ny: f32, nz: f32 },
    DepthOfField { fstop: f32, focal_length: f32, focal_distance: f32 },
    Shutter { open: f32, close: f32 },
    PixelVariance(f32),
    PixelSamples { x: f32, y: f32 },
    PixelFilter { name: String, xwidth: f32, ywidth: f32 },
    Exposure { gain: f32, gamma: f32 },
    Imager { name: String, params: ParamList },
    Quantize { kind: String, one: i32, min: i32, max: i32, dither: f32 },
    Display { name: String, driver: String, mode: String, params: ParamList },
    Hider { name: String, params: ParamList },
    ColorSamples { n_rgb: Vec<f32>, rgb_n: Vec<f32> },
    RelativeDetail(f32),
    Option { name: String, params: ParamList },
    Camera { name: String, params: ParamList },
    // ---- attributes ------------------------------------------------------------------------
    Attribute { name: String, params: ParamList },
    Color([f32; 3]),
    Opacity([f32; 3]),
    TextureCoordinates([f32; 8]),
    Surface { name: String, params: ParamList },
    Displacement { name: String, params: ParamList },
    Atmosphere { name: String, params: ParamList },
    Interior { name: String, params: ParamList },
    Exterior { name: String, params: ParamList },
    LightSource { name: String, handle: LightHandle, params: ParamList },
    AreaLightSource { name: String, handle: LightHandle, params: ParamList },
    Illuminate { light: LightHandle, on: bool },
    ShadingRate(f32),
    ShadingInterpolation(String),
    Matte(bool),
    Bound([f32; 6]),
    Detail([f32; 6]),
    DetailRange([f32; 4]),
    GeometricApproximation { kind: String, value: f32 },
    Orientation(String),
    ReverseOrientation,
    Sides(i32),
    Basis { ubasis: BasisSpec, ustep: i32, vbasis: BasisSpec, vstep: i32 },
    TrimCurve { ncurves: Vec<i32>, order: Vec<i32>, knot: Vec<f32>, min: Vec<f32>, max: Vec<f32>, n: Vec<i32>, u: Vec<f32>, v: Vec<f32>, w: Vec<f32> },
    // ---- transforms ------------------------------------------------------------------------
    Identity,
    Transform(RibMatrix),
    ConcatTransform(RibMatrix),
    Perspective(f32),
    Translate([f32; 3]),
    Rotate { angle: f32, axis: [f32; 3] },
    Scale([f32; 3]),
    Skew { angle: f32, d1: [f32; 3], d2: [f32; 3] },
    CoordinateSystem(String),
    ScopedCoordinateSystem(String),
    CoordSysTransform(String),
    // ---- geometry --------------------------------------------------------------------------
    Polygon { params: ParamList },
    GeneralPolygon { nverts: Vec<i32>, params: ParamList },
    PointsPolygons { nverts: Vec<i32>, verts: Vec<i32>, params: ParamList },
    PointsGeneralPolygons { nloops: Vec<i32>, nverts: Vec<i32>, verts: Vec<i32>, params: ParamList },
    Patch { kind: String, params: ParamList },
    PatchMesh { kind: String, nu: i32, uwrap: String, nv: i32, vwrap: String, params: ParamList },
    NuPatch { nu: i32, uorder: i32, uknot: Vec<f32>, umin: f32, umax: f32, nv: i32, vorder: i32, vknot: Vec<f32>, vmin: f32, vmax: f32, params: ParamList },
    SubdivisionMesh { scheme: String, nverts: Vec<i32>, verts: Vec<i32>, tags: Vec<String>, nargs: Vec<i32>, intargs: Vec<i32>, floatargs: Vec<f32>, params: ParamList },
    Sphere { radius: f32, zmin: f32, zmax: f32, thetamax: f32, params: ParamList },
    Cone { height: f32, radius: f32, thetamax: f32, params: ParamList },
    Cylinder { radius: f32, zmin: f32, zmax: f32, thetamax: f32, params: ParamList },
    Hyperboloid { p1: [f32; 3], p2: [f32; 3], thetamax: f32, params: ParamList },
    Paraboloid { rmax: f32, zmin: f32, zmax: f32, thetamax: f32, params: ParamList },
    Disk { height: f32, radius: f32, thetamax: f32, params: ParamList },
    Torus { major_radius: f32, minor_radius: f32, phimin: f32, phimax: f32, thetamax: f32, params: ParamList },
    Points { params: ParamList },
    Curves { kind: String, nvertices: Vec<i32>, wrap: String, params: ParamList },
    Blobby { nleaf: i32, code: Vec<i32>, floats: Vec<f32>, strings: Vec<String>, params: ParamList },
    Procedural { kind: String, args: Vec<String>, bound: [f32; 6] },
    Geometry { kind: String, params: ParamList },
    // ---- textures --------------------------------------------------------------------------
    MakeTexture { picture: String, texture: String, swrap: String, twrap: String, filter: String, swidth: f32, twidth: f32, params: ParamList },
    MakeLatLongEnvironment { picture: String, texture: String, filter: String, swidth: f32, twidth: f32, params: ParamList },
    MakeCubeFaceEnvironment { faces: Vec<String>, texture: String, fov: f32, filter: String, swidth: f32, twidth: f32, params: ParamList },
    MakeShadow { picture: String, texture: String, params: ParamList },
    MakeBrickMap { ptcs: Vec<String>, brickmap: String, params: ParamList },
    // ---- catch-all ---------------------------------------------------------------------------
    /// A request name the front end does not know (reported as a located warning).
    Unknown { name: String, args: Vec<Arg> },
}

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

/// The `params` of every geometry request, by reference of either kind: one list of variants
/// for [`Request::geometry_params`] and [`Request::geometry_params_mut`].
macro_rules! geometry_params {
    ($req:expr) => {
        match $req {
            Request::Polygon { params }
            | Request::GeneralPolygon { params, .. }
            | Request::PointsPolygons { params, .. }
            | Request::PointsGeneralPolygons { params, .. }
            | Request::Patch { params, .. }
            | Request::PatchMesh { params, .. }
            | Request::NuPatch { params, .. }
            | Request::SubdivisionMesh { params, .. }
            | Request::Points { params }
            | Request::Curves { params, .. }
            | Request::Sphere { params, .. }
            | Request::Cone { params, .. }
            | Request::Cylinder { params, .. }
            | Request::Hyperboloid { params, .. }
            | Request::Paraboloid { params, .. }
            | Request::Disk { params, .. }
            | Request::Torus { params, .. }
            | Request::Blobby { params, .. } => Some(params),
            _ => None,
        }
    };
}

impl Request {
    /// The parameter list of a geometry request (primitive variables), `None` for the others.
    pub fn geometry_params(&self) -> Option<&ParamList> {
        geometry_params!(self)
    }

    /// [`Request::geometry_params`], mutable.
    pub fn geometry_params_mut(&mut self) -> Option<&mut ParamList> {
        geometry_params!(self)
    }

    /// The RIB request name, as written in a file.
    pub fn name(&self) -> &str {
        // Derived from the Debug name of the variant, which matches RIB spelling.
        macro_rules! names {
            ($($v:ident),* $(,)?) => {
                match self { $(Request::$v { .. } => stringify!($v),)* Request::Unknown { name, .. } => name.as_str() }
            };
        }
        names!(
            Version, Declare, FrameBegin, FrameEnd, WorldBegin, WorldEnd, AttributeBegin, AttributeEnd,
            TransformBegin, TransformEnd, SolidBegin, SolidEnd, ObjectBegin, ObjectEnd, ObjectInstance,
            MotionBegin, MotionEnd, ArchiveBegin, ArchiveEnd, ReadArchive, IfBegin, ElseIf, Else, IfEnd,
            ErrorHandler, Format, FrameAspectRatio, ScreenWindow, CropWindow, Projection, Clipping,
            ClippingPlane, DepthOfField, Shutter, PixelVariance, PixelSamples, PixelFilter, Exposure,
            Imager, Quantize, Display, Hider, ColorSamples, RelativeDetail, Option, Camera, Attribute,
            Color, Opacity, TextureCoordinates, Surface, Displacement, Atmosphere, Interior, Exterior,
            LightSource, AreaLightSource, Illuminate, ShadingRate, ShadingInterpolation, Matte, Bound,
            Detail, DetailRange, GeometricApproximation, Orientation, ReverseOrientation, Sides, Basis,
            TrimCurve, Identity, Transform, ConcatTransform, Perspective, Translate, Rotate, Scale, Skew,
            CoordinateSystem, ScopedCoordinateSystem, CoordSysTransform, Polygon, GeneralPolygon,
            PointsPolygons, PointsGeneralPolygons, Patch, PatchMesh, NuPatch, SubdivisionMesh, Sphere,
            Cone, Cylinder, Hyperboloid, Paraboloid, Disk, Torus, Points, Curves, Blobby, Procedural,
            Geometry, MakeTexture, MakeLatLongEnvironment, MakeCubeFaceEnvironment, MakeShadow,
            MakeBrickMap,
        )
    }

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

    /// True for requests that create geometry.
    pub fn is_geometry(&self) -> bool {
        matches!(
            self,
            Request::Polygon { .. } | Request::GeneralPolygon { .. } | Request::PointsPolygons { .. }
                | Request::PointsGeneralPolygons { .. } | Request::Patch { .. } | Request::PatchMesh { .. }
                | Request::NuPatch { .. } | Request::SubdivisionMesh { .. } | Request::Sphere { .. }
                | Request::Cone { .. } | Request::Cylinder { .. } | Request::Hyperboloid { .. }
                | Request::Paraboloid { .. } | Request::Disk { .. } | Request::Torus { .. }
                | Request::Points { .. } | Request::Curves { .. } | Request::Blobby { .. }
                | Request::Procedural { .. } | Request::Geometry { .. } | Request::ObjectInstance(_)
        )
    }
}
