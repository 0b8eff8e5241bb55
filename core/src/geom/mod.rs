//! Geometric primitives: one closed enum with bound, split and dice.
//!
//! Every primitive becomes a parametric piece over `[0,1]²` (or a group of them) in camera
//! space: bicubic Bezier patches ([`patch`]: all bases and bilinear patches are converted at build
//! time), bilinear pieces of polygons ([`polygon`]: convex faces as quad fans, concave faces and
//! holes through `earcut`), and quadrics ([`quadric`]: analytic, with an object → camera matrix).
//! Meshes and patch meshes share their data through `Arc`, and a split piece is that data plus a
//! [`ParamRange`]. Two shapes become pieces only as they are split: a delayed archive
//! ([`archive`]) builds its primitives, a blobby region ([`blobby`]) halves until small and then
//! polygonizes its own cells into a mesh of polygon pieces. [`dice`] holds the shared decision
//! and dicing code; [`primvar`] the primitive variables; [`wire`] the compact serialized form.
//!
//! Normal convention: `ng = dPdu × dPdv` in camera space, negated when
//! `Attributes::flip_normals`. Where that cross product vanishes (poles, collapsed edges) the
//! normal is taken a little way toward the primitive's parametric centre.
//!
//! CONTRACT (helper B fills this module; keep the public signatures):
//! - [`build`] turns one geometry [`Request`] into primitives in camera space.
//! - [`Prim::bound`] is conservative: every point [`Prim::dice`] produces lies inside it.
//! - [`Prim::decide`] depends only on the primitive and the camera (never on the bucket).

use crate::attrs::Attributes;
use crate::camera::Camera;
use crate::grid::Grid;
use crate::math::Bound3;
use crate::rib::Request;
use crate::shaded::PrimKey;
use glam::Mat4;

use serde::{Deserialize, Serialize};
use std::sync::Arc;

pub mod archive;
pub mod basis;
pub mod blobby;
pub mod curves;
pub mod dice;
pub mod joined;
pub mod nurbs;
pub mod patch;
pub mod points;
pub mod polygon;
pub mod primvar;
pub mod quadric;
pub mod subdiv;
pub mod teapot;
#[cfg(test)]
mod tests;
pub mod trim;
pub mod wire;

pub use curves::CurveSet;
pub use dice::Piece;
pub use nurbs::NurbsSet;
pub use patch::PatchSet;
pub use points::PointSet;
pub use polygon::PolyMesh;
pub use quadric::Quadric;

/// What the scene builder knows when it turns a request into primitives.
pub struct BuildCtx<'a> {
    /// Object space → camera space.
    pub object_to_camera: Mat4,
    /// The attribute record the primitives will refer to.
    pub attrs: &'a Attributes,
    /// Its index in the frame's attribute table.
    pub attr_index: u32,
    /// Current u basis (bezier is the RISpec default), as a 4×4 matrix in RIB order.
    pub ubasis: Mat4,
    /// Current v basis.
    pub vbasis: Mat4,
    /// Current u step.
    pub ustep: u32,
    /// Current v step.
    pub vstep: u32,
    /// Next primitive id to hand out (incremented per primitive made).
    pub next_id: &'a mut u32,
    /// The frame's camera, for primitives that face it or measure pixels (curves); `None`
    /// outside a world block and in tests (perspective, nothing widened).
    pub camera: Option<&'a Camera>,
}

/// Why a request could not become primitives.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum GeomError {
    /// A parameter's value count does not match what the primitive needs.
    #[error("parameter \"{name}\": expected {expected} values, got {got}")]
    ParamCount {
        /// Parameter.
        name: String,
        /// Needed.
        expected: usize,
        /// Given.
        got: usize,
    },
    /// Required data is missing (e.g. no "P").
    #[error("missing required parameter \"{0}\"")]
    Missing(String),
    /// Values that make no primitive (non-finite numbers, bad indices...).
    #[error("invalid geometry: {0}")]
    Invalid(String),
    /// The request is geometry the renderer does not implement yet.
    #[error("{0} is not supported by the renderer yet")]
    Unsupported(String),
    /// Well-formed geometry that cannot be drawn where it is (a warning, not an input error).
    #[error("{0}")]
    NotDrawable(String),
}

/// The dicing decision for a primitive.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Decision {
    /// Dice into `nu × nv` micropolygons.
    Dice {
        /// Along u.
        nu: u32,
        /// Along v.
        nv: u32,
    },
    /// Split first.
    Split,
}

/// A rectangle of parameter space `[u0, u1] × [v0, v1]` of a primitive (a split piece).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ParamRange {
    /// Start u.
    pub u0: f32,
    /// End u.
    pub u1: f32,
    /// Start v.
    pub v0: f32,
    /// End v.
    pub v1: f32,
}

impl ParamRange {
    /// The whole unit square.
    pub const UNIT: ParamRange = ParamRange { u0: 0.0, u1: 1.0, v0: 0.0, v1: 1.0 };
    /// Width along u.
    pub fn du(&self) -> f32 {
        self.u1 - self.u0
    }
    /// Width along v.
    pub fn dv(&self) -> f32 {
        self.v1 - self.v0
    }
    /// The two halves along u (`along_u`) or v.
    pub fn halves(&self, along_u: bool) -> [ParamRange; 2] {
        let mut a = *self;
        let mut b = *self;
        if along_u {
            let m = 0.5 * (self.u0 + self.u1);
            a.u1 = m;
            b.u0 = m;
        } else {
            let m = 0.5 * (self.v0 + self.v1);
            a.v1 = m;
            b.v0 = m;
        }
        [a, b]
    }
}

/// The shapes. Groups (`Patches`, `Faces`) split into their members first; members split in
/// parameter space.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(into = "wire::ShapeWire", from = "wire::ShapeWire")]
pub enum Shape {
    /// Patches `first..first+count` of a patch set, not yet separated.
    Patches {
        /// Shared patch data.
        set: Arc<PatchSet>,
        /// First patch.
        first: u32,
        /// Number of patches (≥ 2).
        count: u32,
    },
    /// A parameter range of one bicubic Bezier patch (bilinear patches are degree-elevated).
    Patch {
        /// Shared patch data.
        set: Arc<PatchSet>,
        /// The patch.
        index: u32,
        /// Sub-range of the patch.
        range: ParamRange,
    },
    /// Pieces `first..first+count` of a polygon mesh, not yet separated.
    Faces {
        /// Shared mesh data.
        mesh: Arc<PolyMesh>,
        /// First piece.
        first: u32,
        /// Number of pieces (≥ 2).
        count: u32,
    },
    /// A parameter range of one bilinear piece of a polygon.
    Face {
        /// Shared mesh data.
        mesh: Arc<PolyMesh>,
        /// The piece.
        index: u32,
        /// Sub-range of the piece.
        range: ParamRange,
    },
    /// Spans `first..first+count` of a NURBS patch, not yet separated.
    NurbsSpans {
        /// Shared NURBS data.
        set: Arc<NurbsSet>,
        /// First span.
        first: u32,
        /// Number of spans (≥ 2).
        count: u32,
    },
    /// A parameter range of one rational Bezier span of a NURBS patch.
    NurbsSpan {
        /// Shared NURBS data.
        set: Arc<NurbsSet>,
        /// The span.
        index: u32,
        /// Sub-range of the span.
        range: ParamRange,
    },
    /// A parameter range of a quadric.
    Quadric {
        /// The quadric.
        quadric: Arc<Quadric>,
        /// Sub-range (u along θ, v along the profile).
        range: ParamRange,
    },
    /// Segments `first..first+count` of a curve set, not yet separated.
    Curves {
        /// Shared curve data.
        set: Arc<CurveSet>,
        /// First segment.
        first: u32,
        /// Number of segments (≥ 2).
        count: u32,
    },
    /// Points `first..first+count` of a point set: split into runs until one grid holds them,
    /// then diced whole.
    Points {
        /// Shared point data.
        set: Arc<PointSet>,
        /// First point.
        first: u32,
        /// Number of points (≥ 1).
        count: u32,
    },
    /// A parameter range of one curve segment (u across the ribbon, v along it).
    Curve {
        /// Shared curve data.
        set: Arc<CurveSet>,
        /// The segment.
        index: u32,
        /// Sub-range of the segment.
        range: ParamRange,
    },
    /// A `DelayedReadArchive` whose geometry is built when its bucket first needs it
    /// ([`archive`]): its bound is the procedural's; splitting it builds its primitives.
    Archive {
        /// The deferred geometry and its bound.
        archive: Arc<archive::Archive>,
    },
    /// A region of a Blobby's lattice, polygonized when it is small enough ([`blobby`]): split
    /// into halves, then into its own cells' triangles (a group of faces).
    Blobby {
        /// The decoded program, lattice and variables, shared by every region.
        set: Arc<blobby::BlobbySet>,
        /// The blocks of the lattice this piece covers.
        region: blobby::Region,
        /// Leaf numbers whose support reaches the region, ascending (a thin pointer: the
        /// variant stays no larger than a patch's, and so every `Prim`).
        leaves: Arc<Vec<u32>>,
    },
}

impl Shape {
    /// This shape's piece (group members, parameter range) over `other`'s data: what the same
    /// split gives at another motion key, whose data has the same topology. Shapes of different
    /// kinds (which a motion block's checks rule out) give this shape unchanged.
    pub fn over_data_of(&self, other: &Shape) -> Shape {
        let patches = |o: &Shape| match o {
            Shape::Patches { set, .. } | Shape::Patch { set, .. } => Some(set.clone()),
            _ => None,
        };
        let mesh = |o: &Shape| match o {
            Shape::Faces { mesh, .. } | Shape::Face { mesh, .. } => Some(mesh.clone()),
            _ => None,
        };
        let nurbs = |o: &Shape| match o {
            Shape::NurbsSpans { set, .. } | Shape::NurbsSpan { set, .. } => Some(set.clone()),
            _ => None,
        };
        let curves = |o: &Shape| match o {
            Shape::Curves { set, .. } | Shape::Curve { set, .. } => Some(set.clone()),
            _ => None,
        };
        match (self, other) {
            (Shape::Patches { first, count, .. }, o) => patches(o).map(|set| Shape::Patches { set, first: *first, count: *count }),
            (Shape::Patch { index, range, .. }, o) => patches(o).map(|set| Shape::Patch { set, index: *index, range: *range }),
            (Shape::Faces { first, count, .. }, o) => mesh(o).map(|mesh| Shape::Faces { mesh, first: *first, count: *count }),
            (Shape::Face { index, range, .. }, o) => mesh(o).map(|mesh| Shape::Face { mesh, index: *index, range: *range }),
            (Shape::Quadric { range, .. }, Shape::Quadric { quadric, .. }) => Some(Shape::Quadric { quadric: quadric.clone(), range: *range }),
            (Shape::NurbsSpans { first, count, .. }, o) => nurbs(o).map(|set| Shape::NurbsSpans { set, first: *first, count: *count }),
            (Shape::NurbsSpan { index, range, .. }, o) => nurbs(o).map(|set| Shape::NurbsSpan { set, index: *index, range: *range }),
            (Shape::Curves { first, count, .. }, o) => curves(o).map(|set| Shape::Curves { set, first: *first, count: *count }),
            (Shape::Curve { index, range, .. }, o) => curves(o).map(|set| Shape::Curve { set, index: *index, range: *range }),
            (Shape::Points { first, count, .. }, Shape::Points { set, .. }) => Some(Shape::Points { set: set.clone(), first: *first, count: *count }),
            _ => None,
        }
        .unwrap_or_else(|| self.clone())
    }
}

/// A primitive (or a piece split from one), in camera space.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Prim {
    /// Stable identity (scene order + split path).
    pub key: PrimKey,
    /// Index into the frame's attribute table.
    pub attr: u32,
    /// Splits made so far because the primitive straddled the eye plane.
    pub eye_splits: u16,
    /// The geometry (at the first motion key when the primitive moves).
    pub shape: Shape,
}

/// A moving primitive's later motion keys: the same topology as [`Prim::shape`] at each key
/// time, so every key splits with the same parameters and dices at the same rates. Positions
/// between keys are piecewise linear ([`crate::motion`]). Kept once per primitive id in the
/// frame's [`MotionTable`], not in [`Prim`] (which stays as small as a still scene needs): a
/// piece split from the primitive finds its keys as its own shape over each key's data
/// ([`Shape::over_data_of`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PrimMotion {
    /// Key times, increasing; `times[0]` is the first key's, `times[k]` is `shapes[k - 1]`'s.
    pub times: Arc<[f32]>,
    /// The unsplit primitive's shapes at the keys after the first.
    pub shapes: Vec<Shape>,
}

/// The frame's moving primitives' keys, by primitive id (empty in a frame without motion).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MotionTable {
    /// By ascending id.
    entries: Vec<(u32, Arc<PrimMotion>)>,
}

impl MotionTable {
    /// Records primitive `id`'s keys (ids are handed out in increasing order).
    pub fn insert(&mut self, id: u32, motion: PrimMotion) {
        let at = self.entries.partition_point(|e| e.0 < id);
        self.entries.insert(at, (id, Arc::new(motion)));
    }
    /// The keys of primitive `id` (and of every piece split from it), if it moves.
    #[inline]
    pub fn get(&self, id: u32) -> Option<&PrimMotion> {
        if self.entries.is_empty() {
            return None;
        }
        self.entries.binary_search_by_key(&id, |e| e.0).ok().map(|i| &*self.entries[i].1)
    }
    /// True when nothing moves.
    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }
}

/// Turns one geometry request into primitives appended to `out`.
///
/// Primitives with no surface (radius 0, sweep 0, only degenerate faces) add nothing and are not
/// an error. Unimplemented geometry gives [`GeomError::Unsupported`].
pub fn build(req: &Request, ctx: &mut BuildCtx<'_>, out: &mut Vec<Prim>) -> Result<(), GeomError> {
    let shape = match req {
        r if r.is_quadric() => quadric::build(r, ctx)?.map(|q| Shape::Quadric { quadric: Arc::new(q), range: ParamRange::UNIT }),
        Request::Patch { kind, params } => {
            let n = if kind == "bilinear" { 2 } else { 4 };
            patch::build_mesh(kind, n, "nonperiodic", n, "nonperiodic", params, ctx, true)?.map(patch_shape)
        }
        Request::PatchMesh { kind, nu, uwrap, nv, vwrap, params } => patch::build_mesh(kind, *nu, uwrap, *nv, vwrap, params, ctx, false)?.map(patch_shape),
        Request::Curves { kind, nvertices, wrap, params } => curves::build(kind, nvertices, wrap, params, ctx)?.map(curve_shape),
        Request::Points { params } => points::build(params, ctx)?.map(|set| {
            let count = set.len() as u32;
            Shape::Points { set: Arc::new(set), first: 0, count }
        }),
        Request::Polygon { params } => polygon::build(None, None, None, params, ctx)?.map(mesh_shape),
        Request::GeneralPolygon { nverts, params } => polygon::build(None, Some(nverts), None, params, ctx)?.map(mesh_shape),
        Request::PointsPolygons { nverts, verts, params } => polygon::build(None, Some(nverts), Some(verts), params, ctx)?.map(mesh_shape),
        Request::PointsGeneralPolygons { nloops, nverts, verts, params } => polygon::build(Some(nloops), Some(nverts), Some(verts), params, ctx)?.map(mesh_shape),
        Request::SubdivisionMesh { scheme, nverts, verts, tags, nargs, intargs, floatargs, params } => {
            let tags = subdiv::split_tags(tags, nargs, 2, intargs, floatargs)?;
            subdiv::build(scheme, nverts, verts, &tags, params, ctx)?.map(patch_shape)
        }
        Request::NuPatch { nu, uorder, uknot, umin, umax, nv, vorder, vknot, vmin, vmax, params } => {
            nurbs::build(*nu, *uorder, uknot, *umin, *umax, *nv, *vorder, vknot, *vmin, *vmax, params, ctx)?.map(nurbs_shape)
        }
        Request::Blobby { nleaf, code, floats, params, .. } => blobby::build(*nleaf, code, floats, params, ctx)?,
        Request::Geometry { kind, .. } if kind == "teapot" => Some(patch_shape(teapot::build(ctx)?)),
        // Aqsis's second built-in: the unit sphere, with the request's primitive variables.
        Request::Geometry { kind, params } if kind == "sphere" => {
            let sphere = Request::Sphere { radius: 1.0, zmin: -1.0, zmax: 1.0, thetamax: 360.0, params: params.clone() };
            quadric::build(&sphere, ctx)?.map(|q| Shape::Quadric { quadric: Arc::new(q), range: ParamRange::UNIT })
        }
        Request::Geometry { kind, .. } => {
            return Err(GeomError::Unsupported(format!("Geometry \"{kind}\" (only {} are known)", BUILTIN_GEOMETRY.map(|n| format!("\"{n}\"")).join(" and "))));
        }
        other => return Err(GeomError::Unsupported(other.name().to_string())),
    };
    if let Some(shape) = shape {
        out.push(Prim { key: PrimKey::root(*ctx.next_id), attr: ctx.attr_index, eye_splits: 0, shape });
        *ctx.next_id += 1;
    }
    Ok(())
}

/// The `Geometry` names the renderer draws: Aqsis's two built-ins.
pub const BUILTIN_GEOMETRY: [&str; 2] = ["teapot", "sphere"];

/// What of `req` is drawn otherwise than asked (parts the renderer does not implement but can
/// draw around), one message each, for the scene builder to report at the request.
pub fn notes(req: &Request) -> Vec<String> {
    match req {
        Request::Blobby { nleaf, code, floats, strings, params } => blobby::notes(*nleaf, code, floats, strings, params),
        _ => Vec::new(),
    }
}

fn patch_shape(set: PatchSet) -> Shape {
    let count = set.len() as u32;
    let set = Arc::new(set);
    if count == 1 { Shape::Patch { set, index: 0, range: ParamRange::UNIT } } else { Shape::Patches { set, first: 0, count } }
}

fn nurbs_shape(set: NurbsSet) -> Shape {
    let count = set.len() as u32;
    let set = Arc::new(set);
    if count == 1 { Shape::NurbsSpan { set, index: 0, range: ParamRange::UNIT } } else { Shape::NurbsSpans { set, first: 0, count } }
}

fn curve_shape(set: CurveSet) -> Shape {
    let count = set.len() as u32;
    let set = Arc::new(set);
    if count == 1 { Shape::Curve { set, index: 0, range: ParamRange::UNIT } } else { Shape::Curves { set, first: 0, count } }
}

impl Shape {
    /// True for shapes that may lower their opacity below the attributes' (curves widened
    /// below a pixel): the frame then needs the transparent hider.
    pub fn lowers_opacity(&self) -> bool {
        match self {
            Shape::Curves { set, .. } | Shape::Curve { set, .. } => set.widen.is_some(),
            _ => false,
        }
    }

    /// The same piece over `range` of its parameter space (a split's child); `None` for a group
    /// or a shape with no range (points, archives, blobby regions).
    fn over_range(&self, range: ParamRange) -> Option<Shape> {
        Some(match self {
            Shape::Patch { set, index, .. } => Shape::Patch { set: set.clone(), index: *index, range },
            Shape::Face { mesh, index, .. } => Shape::Face { mesh: mesh.clone(), index: *index, range },
            Shape::Quadric { quadric, .. } => Shape::Quadric { quadric: quadric.clone(), range },
            Shape::NurbsSpan { set, index, .. } => Shape::NurbsSpan { set: set.clone(), index: *index, range },
            Shape::Curve { set, index, .. } => Shape::Curve { set: set.clone(), index: *index, range },
            Shape::Patches { .. } | Shape::Faces { .. } | Shape::NurbsSpans { .. } | Shape::Curves { .. } | Shape::Points { .. } | Shape::Archive { .. } | Shape::Blobby { .. } => {
                return None;
            }
        })
    }
}

fn mesh_shape(mesh: PolyMesh) -> Shape {
    let count = mesh.pieces.len() as u32;
    let mesh = Arc::new(mesh);
    if count == 1 { Shape::Face { mesh, index: 0, range: ParamRange::UNIT } } else { Shape::Faces { mesh, first: 0, count } }
}

/// Most children a group splits into at once ([`PrimKey::child`] allows 16).
const GROUP_FANOUT: u32 = 16;

/// Point runs at most this long split in halves rather than sixteenths.
const POINT_HALVING: u32 = 1024;

/// Relative growth of every bound, covering f32 rounding between bounding and dicing.
const BOUND_SLACK: f32 = 4e-6;

impl Prim {
    /// The parametric piece and its range, or `None` for a group.
    pub fn piece(&self) -> Option<(Piece<'_>, ParamRange)> {
        match &self.shape {
            Shape::Patch { set, index, range } => Some((Piece::Patch(set, *index as usize), *range)),
            Shape::Face { mesh, index, range } => Some((Piece::Face(mesh, *index as usize), *range)),
            Shape::Quadric { quadric, range } => Some((Piece::Quadric(quadric), *range)),
            Shape::NurbsSpan { set, index, range } => Some((Piece::Nurbs(set, *index as usize), *range)),
            Shape::Curve { set, index, range } => Some((Piece::Curve(set, *index as usize), *range)),
            Shape::Patches { .. } | Shape::Faces { .. } | Shape::NurbsSpans { .. } | Shape::Curves { .. } | Shape::Points { .. } | Shape::Archive { .. } | Shape::Blobby { .. } => {
                None
            }
        }
    }

    /// Conservative camera-space bound (displacement bound included).
    pub fn bound(&self, attrs: &Attributes) -> Bound3 {
        self.bound_over(attrs, None)
    }

    /// [`Prim::bound`] over the whole shutter when the primitive moves (`motion`: its keys):
    /// every position between two keys is a blend of the two, inside the union of the keys'
    /// boxes.
    pub fn bound_over(&self, attrs: &Attributes, motion: Option<&PrimMotion>) -> Bound3 {
        let mut b = shape_bound(&self.shape);
        if let Some(m) = motion {
            for s in &m.shapes {
                b = b.union(&shape_bound(&self.shape.over_data_of(s)));
            }
        }
        if b.is_empty() {
            return b;
        }
        let scale = b.min.abs().max(b.max.abs()).max_element();
        let disp = if attrs.displacement_bound.is_finite() { attrs.displacement_bound.max(0.0) } else { 0.0 };
        b.grown(disp + BOUND_SLACK * scale)
    }

    /// Dice or split? `max_grid` is `Option "limits" "gridsize"` (micropolygons per grid).
    pub fn decide(&self, cam: &Camera, attrs: &Attributes, max_grid: u32) -> Decision {
        if let Shape::Points { count, .. } = &self.shape {
            return if *count <= PointSet::per_grid(max_grid) { Decision::Dice { nu: 1, nv: PointSet::grid_rows(*count) } } else { Decision::Split };
        }
        if let Shape::Faces { mesh, first, count } = &self.shape {
            // Pieces all smaller than a micropolygon: one grid for the lot (see `joined`).
            return joined::decide(mesh, *first, *count, cam, attrs, max_grid);
        }
        match self.piece() {
            Some((piece, range)) => dice::decide(&piece, &range, cam, attrs, max_grid),
            None => Decision::Split,
        }
    }

    /// Splits into pieces appended to `out` (keys from [`PrimKey::child`]; `eye_splits` copied,
    /// the caller increments it for eye splits).
    pub fn split(&self, cam: &Camera, out: &mut Vec<Prim>) {
        let child = |i: u32, n: u32, shape: Shape| Prim { key: self.key.child(i, n), attr: self.attr, eye_splits: self.eye_splits, shape };
        match &self.shape {
            Shape::Patches { set, first, count } => {
                let chunks = split_group(*first, *count);
                let n = chunks.len() as u32;
                for (i, (f, c)) in chunks.into_iter().enumerate() {
                    let shape = if c == 1 { Shape::Patch { set: set.clone(), index: f, range: ParamRange::UNIT } } else { Shape::Patches { set: set.clone(), first: f, count: c } };
                    out.push(child(i as u32, n, shape));
                }
            }
            Shape::Faces { mesh, first, count } => {
                let chunks = split_group(*first, *count);
                let n = chunks.len() as u32;
                for (i, (f, c)) in chunks.into_iter().enumerate() {
                    let shape =
                        if c == 1 { Shape::Face { mesh: mesh.clone(), index: f, range: ParamRange::UNIT } } else { Shape::Faces { mesh: mesh.clone(), first: f, count: c } };
                    out.push(child(i as u32, n, shape));
                }
            }
            Shape::NurbsSpans { set, first, count } => {
                let chunks = split_group(*first, *count);
                let n = chunks.len() as u32;
                for (i, (f, c)) in chunks.into_iter().enumerate() {
                    let shape =
                        if c == 1 { Shape::NurbsSpan { set: set.clone(), index: f, range: ParamRange::UNIT } } else { Shape::NurbsSpans { set: set.clone(), first: f, count: c } };
                    out.push(child(i as u32, n, shape));
                }
            }
            Shape::Points { set, first, count } => {
                // Halves once a few grids' worth is left, so that runs end near the grid size
                // (at worst half full); a single point (split only at the eye plane) stays itself.
                let chunks = match *count {
                    1 => vec![(*first, 1)],
                    c if c <= POINT_HALVING => vec![(*first, c / 2), (*first + c / 2, c - c / 2)],
                    c => split_group(*first, c),
                };
                let n = chunks.len() as u32;
                for (i, (f, c)) in chunks.into_iter().enumerate() {
                    out.push(child(i as u32, n, Shape::Points { set: set.clone(), first: f, count: c }));
                }
            }
            Shape::Blobby { set, region, leaves } => set.split(region, leaves, false, |i, n, shape| out.push(child(i, n, shape))),
            Shape::Curves { set, first, count } => {
                let chunks = split_group(*first, *count);
                let n = chunks.len() as u32;
                for (i, (f, c)) in chunks.into_iter().enumerate() {
                    let shape = if c == 1 { Shape::Curve { set: set.clone(), index: f, range: ParamRange::UNIT } } else { Shape::Curves { set: set.clone(), first: f, count: c } };
                    out.push(child(i as u32, n, shape));
                }
            }
            _ => {
                let Some((piece, range)) = self.piece() else { return };
                let along_u = dice::split_along_u(&piece, &range, cam);
                for (i, half) in range.halves(along_u).into_iter().enumerate() {
                    let Some(shape) = self.shape.over_range(half) else { return };
                    out.push(child(i as u32, 2, shape));
                }
            }
        }
    }

    /// Splits a piece that straddles the eye plane into quarters (halves in both directions),
    /// so each of the `eyesplits` allowed halves its size both ways; groups split as usual.
    pub fn split_at_eye(&self, cam: &Camera, out: &mut Vec<Prim>) {
        if let Shape::Blobby { set, region, leaves } = &self.shape {
            // Octants: a region's halvings would use up its eye splits before it is polygonized.
            let child = |i: u32, n: u32, shape: Shape| Prim { key: self.key.child(i, n), attr: self.attr, eye_splits: self.eye_splits, shape };
            return set.split(region, leaves, true, |i, n, shape| out.push(child(i, n, shape)));
        }
        let Some((_, range)) = self.piece() else {
            self.split(cam, out);
            return;
        };
        let quarters = range.halves(true).into_iter().flat_map(|h| h.halves(false));
        for (i, quarter) in quarters.enumerate() {
            let Some(shape) = self.shape.over_range(quarter) else { return };
            out.push(Prim { key: self.key.child(i as u32, 4), attr: self.attr, eye_splits: self.eye_splits, shape });
        }
    }

    /// Dices into `grid` (resized by [`Grid::reset`]): p, n, ng, dpdu, dpdv, u, v, s, t, cs, os
    /// and user variables. A group of faces diced at its joined rate gives a joined grid
    /// ([`joined`]); other groups (which [`Prim::decide`] never dices) leave an empty grid.
    pub fn dice(&self, nu: u32, nv: u32, attrs: &Attributes, grid: &mut Grid) {
        if let Shape::Points { set, first, count } = &self.shape {
            // Points have their own layout whatever the rate asked.
            return set.dice(*first as usize, *count as usize, attrs, grid);
        }
        if let Shape::Faces { mesh, first, count } = &self.shape {
            // Only at the rate `decide` gives a joined group (a group diced otherwise, at the
            // end of its eye splits, is dropped as before).
            if (nu, nv) == (1, joined::grid_rows(*count)) {
                return joined::dice(mesh, *first, *count, attrs, grid);
            }
        }
        match self.piece() {
            Some((piece, range)) => dice::dice(&piece, &range, nu, nv, attrs, grid),
            None => grid.reset(0, 0),
        }
    }
}

/// True when two motion keys of a primitive have the same topology: the same kind of shape
/// over data of the same sizes (patches, control points, pieces, points), so that one split or
/// dice applies to both.
pub fn same_topology(a: &Shape, b: &Shape) -> bool {
    let patches = |x: &PatchSet, y: &PatchSet| x.len() == y.len() && x.cps.len() == y.cps.len() && x.corners == y.corners;
    let meshes = |x: &PolyMesh, y: &PolyMesh| x.pieces.len() == y.pieces.len() && x.points.len() == y.points.len() && x.corner_vertex == y.corner_vertex;
    match (a, b) {
        (Shape::Patches { set: x, first: f1, count: c1 }, Shape::Patches { set: y, first: f2, count: c2 }) => f1 == f2 && c1 == c2 && patches(x, y),
        (Shape::Patch { set: x, index: i1, .. }, Shape::Patch { set: y, index: i2, .. }) => i1 == i2 && patches(x, y),
        (Shape::Faces { mesh: x, first: f1, count: c1 }, Shape::Faces { mesh: y, first: f2, count: c2 }) => f1 == f2 && c1 == c2 && meshes(x, y),
        (Shape::Face { mesh: x, index: i1, .. }, Shape::Face { mesh: y, index: i2, .. }) => i1 == i2 && meshes(x, y),
        (Shape::Quadric { .. }, Shape::Quadric { .. }) => true,
        (Shape::NurbsSpans { set: x, first: f1, count: c1 }, Shape::NurbsSpans { set: y, first: f2, count: c2 }) => {
            f1 == f2 && c1 == c2 && x.len() == y.len() && x.cps.len() == y.cps.len()
        }
        (Shape::NurbsSpan { set: x, index: i1, .. }, Shape::NurbsSpan { set: y, index: i2, .. }) => i1 == i2 && x.len() == y.len() && x.cps.len() == y.cps.len(),
        (Shape::Curves { set: x, first: f1, count: c1 }, Shape::Curves { set: y, first: f2, count: c2 }) => {
            f1 == f2 && c1 == c2 && x.len() == y.len() && x.cps.len() == y.cps.len()
        }
        (Shape::Curve { set: x, index: i1, .. }, Shape::Curve { set: y, index: i2, .. }) => i1 == i2 && x.len() == y.len() && x.cps.len() == y.cps.len(),
        (Shape::Points { set: x, first: f1, count: c1 }, Shape::Points { set: y, first: f2, count: c2 }) => f1 == f2 && c1 == c2 && x.positions.len() == y.positions.len(),
        _ => false,
    }
}

/// The bound of one shape (one motion key), before displacement and slack.
fn shape_bound(shape: &Shape) -> Bound3 {
    match shape {
        Shape::Patches { set, first, count } => set.group_bound(*first as usize, *count as usize),
        Shape::Faces { mesh, first, count } => mesh.group_bound(*first as usize, *count as usize),
        Shape::Patch { set, index, range } => Piece::Patch(set, *index as usize).bound(range),
        Shape::Face { mesh, index, range } => Piece::Face(mesh, *index as usize).bound(range),
        Shape::Quadric { quadric, range } => Piece::Quadric(quadric).bound(range),
        Shape::NurbsSpans { set, first, count } => set.group_bound(*first as usize, *count as usize),
        Shape::NurbsSpan { set, index, range } => Piece::Nurbs(set, *index as usize).bound(range),
        Shape::Curves { set, first, count } => set.group_bound(*first as usize, *count as usize),
        Shape::Curve { set, index, range } => Piece::Curve(set, *index as usize).bound(range),
        Shape::Points { set, first, count } => set.bound(*first as usize, *count as usize),
        Shape::Archive { archive } => archive.bound,
        Shape::Blobby { set, region, leaves } => set.bound(region, leaves),
    }
}

/// Cuts `first..first+count` into at most [`GROUP_FANOUT`] consecutive chunks.
fn split_group(first: u32, count: u32) -> Vec<(u32, u32)> {
    let size = count.div_ceil(GROUP_FANOUT).max(1);
    (0..count.div_ceil(size)).map(|i| (first + i * size, size.min(count - i * size))).collect()
}
