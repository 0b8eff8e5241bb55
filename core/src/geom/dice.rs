//! The split/dice decision and dicing shared by every parametric piece: raster-size estimates,
//! dice rates that cannot overflow, and normals that stay finite where derivatives vanish.

use super::curves::CurveSet;
use super::nurbs::NurbsSet;
use super::patch::PatchSet;
use super::polygon::PolyMesh;
use super::primvar::{self, Lookup, PrimVar};
use super::quadric::Quadric;
use super::{Decision, ParamRange};
use crate::attrs::Attributes;
use crate::camera::{Camera, EYE_EPSILON};
use crate::grid::Grid;
use crate::math::Bound3;
use crate::rib::request::Class;
use glam::Vec3;

/// Narrowest parameter range that is still split (f32 parameters near 1 keep ~8 ulps).
pub const MIN_WIDTH: f32 = 1.0 / 1_048_576.0;

/// Points per side of the lattice used to estimate a piece's raster size: enough for the
/// curvature of a cubic or a quadric sweep; a bilinear piece needs fewer.
const SAMPLES: usize = 5;
/// Lattice points per side for bilinear pieces.
const FACE_SAMPLES: usize = 3;

/// Largest dice rate considered before clamping (keeps products far from overflow).
const RATE_CAP: f64 = 1e12;

/// One parametric surface that can be evaluated, bounded and diced.
#[derive(Clone, Copy)]
pub enum Piece<'a> {
    /// Patch `.1` of a patch set.
    Patch(&'a PatchSet, usize),
    /// Bilinear piece `.1` of a polygon mesh.
    Face(&'a PolyMesh, usize),
    /// A quadric.
    Quadric(&'a Quadric),
    /// Rational Bezier span `.1` of a NURBS patch.
    Nurbs(&'a NurbsSet, usize),
    /// Segment `.1` of a curve set.
    Curve(&'a CurveSet, usize),
}

impl Piece<'_> {
    /// Camera-space position, ∂P/∂u, ∂P/∂v at piece parameters (u, v).
    #[inline]
    pub fn eval(&self, u: f32, v: f32) -> (Vec3, Vec3, Vec3) {
        match *self {
            Piece::Patch(s, i) => s.eval(i, u, v),
            Piece::Face(m, i) => m.eval(i, u, v),
            Piece::Quadric(q) => q.eval(u, v),
            Piece::Nurbs(s, i) => s.eval(i, u, v),
            Piece::Curve(c, i) => c.eval(i, u, v),
        }
    }
    /// Conservative camera-space bound of the sub-range `r` (before any growth).
    pub fn bound(&self, r: &ParamRange) -> Bound3 {
        match *self {
            Piece::Patch(s, i) => s.bound(i, r),
            Piece::Face(m, i) => m.bound(i, r),
            Piece::Quadric(q) => q.bound(r),
            Piece::Nurbs(s, i) => s.bound(i, r),
            Piece::Curve(c, i) => c.bound(i, r),
        }
    }
    /// Camera-space position only.
    #[inline]
    pub fn eval_p(&self, u: f32, v: f32) -> Vec3 {
        match *self {
            Piece::Face(m, i) => m.eval_p(i, u, v),
            _ => self.eval(u, v).0,
        }
    }
    fn vars(&self) -> &[PrimVar] {
        match *self {
            Piece::Patch(s, _) => &s.vars,
            Piece::Face(m, _) => &m.vars,
            Piece::Quadric(q) => &q.vars,
            Piece::Nurbs(s, _) => &s.vars,
            Piece::Curve(c, _) => &c.vars,
        }
    }
    fn lookup(&self, class: Class) -> Lookup {
        match *self {
            Piece::Patch(s, i) => s.lookup(i, class),
            Piece::Face(m, i) => m.lookup(i, class),
            Piece::Quadric(_) => Quadric::lookup(class),
            Piece::Nurbs(s, i) => s.lookup(i, class),
            Piece::Curve(c, i) => c.lookup(i, class),
        }
    }
    /// The normal of a flat piece's plane (polygon pieces: their face's), which serves better
    /// than derivatives however thin the piece; `None` for curved pieces.
    fn plane_normal(&self) -> Option<Vec3> {
        match *self {
            Piece::Face(m, i) => m.piece_normal(i),
            Piece::Patch(..) | Piece::Quadric(_) | Piece::Nurbs(..) | Piece::Curve(..) => None,
        }
    }
    fn dice_positions(&self, grid: &mut Grid) {
        match *self {
            Piece::Patch(s, i) => s.dice_positions(i, grid),
            Piece::Face(m, i) => m.dice_positions(i, grid),
            Piece::Quadric(q) => q.dice_positions(grid),
            Piece::Nurbs(s, i) => s.dice_positions(i, grid),
            // Curves dice whole (see `dice`).
            Piece::Curve(..) => {}
        }
    }
}

/// Estimated lengths of a piece along u and v, in raster pixels and in camera space.
#[derive(Clone, Copy, Debug)]
pub struct Extent {
    /// Longest raster polyline along u (∞ when unmeasurable).
    pub raster_u: f64,
    /// Longest raster polyline along v.
    pub raster_v: f64,
    /// Longest camera-space polyline along u (measured only when `behind`, else 0).
    pub camera_u: f64,
    /// Longest camera-space polyline along v (likewise).
    pub camera_v: f64,
    /// Some sample lies at or behind the eye plane (perspective).
    pub behind: bool,
}

/// Measures a piece on a small lattice of projected points.
pub fn extent(piece: &Piece<'_>, r: &ParamRange, cam: &Camera) -> Extent {
    match piece {
        Piece::Face(..) => extent_n::<FACE_SAMPLES>(piece, r, cam),
        _ => extent_n::<SAMPLES>(piece, r, cam),
    }
}

fn extent_n<const N: usize>(piece: &Piece<'_>, r: &ParamRange, cam: &Camera) -> Extent {
    let mut cam_pts = [[Vec3::ZERO; N]; N];
    let mut ras = [[Vec3::ZERO; N]; N];
    let persp = cam.is_perspective();
    let proj = cam.projector();
    let mut behind = false;
    let last = (N - 1) as f32;
    // A polygon piece's corners looked up once, not at every lattice point (the same sums).
    let face = match *piece {
        Piece::Face(m, i) => Some(m.piece_points(i)),
        _ => None,
    };
    for j in 0..N {
        let v = r.v0 + r.dv() * (j as f32 / last);
        for i in 0..N {
            let u = r.u0 + r.du() * (i as f32 / last);
            let p = match face {
                Some(corners) => super::polygon::bilinear_point(corners, u, v),
                None => piece.eval_p(u, v),
            };
            cam_pts[j][i] = p;
            let mut q = p;
            if persp && !q.z.gt(&EYE_EPSILON) {
                behind = true;
                q.z = EYE_EPSILON;
            }
            ras[j][i] = proj.project(q);
        }
    }
    let seg = |a: Vec3, b: Vec3, xy: bool| {
        let d = (b - a).as_dvec3();
        let l = if xy { d.truncate().length() } else { d.length() };
        if l.is_finite() { l } else { f64::INFINITY }
    };
    let mut e = Extent { raster_u: 0.0, raster_v: 0.0, camera_u: 0.0, camera_v: 0.0, behind };
    for a in 0..N {
        let (mut ru, mut rv, mut cu, mut cv) = (0.0, 0.0, 0.0, 0.0);
        for b in 0..N - 1 {
            ru += seg(ras[a][b], ras[a][b + 1], true);
            rv += seg(ras[b][a], ras[b + 1][a], true);
            // Camera-space lengths only matter at the eye plane.
            if behind {
                cu += seg(cam_pts[a][b], cam_pts[a][b + 1], false);
                cv += seg(cam_pts[b][a], cam_pts[b + 1][a], false);
            }
        }
        e.raster_u = e.raster_u.max(ru);
        e.raster_v = e.raster_v.max(rv);
        e.camera_u = e.camera_u.max(cu);
        e.camera_v = e.camera_v.max(cv);
    }
    e
}

/// Dice rate for a raster length: `ceil(len / sqrt(shading rate))`, at least 1, capped.
fn rate(len: f64, step: f64) -> f64 {
    let n = (len / step).ceil();
    if n.is_finite() { n.clamp(1.0, RATE_CAP) } else { RATE_CAP }
}

/// Fewest segments along u and v that keep a curved piece recognisable: one per 45° of sweep
/// for quadrics (and of latitude for spheres and tori); none for flat or polynomial pieces,
/// whose dice rates follow their raster size alone.
fn min_rates(piece: &Piece<'_>, r: &ParamRange) -> (f64, f64) {
    const PER_SEGMENT: f64 = std::f64::consts::FRAC_PI_4;
    match piece {
        Piece::Quadric(q) => {
            let seg = |angle: f64| (angle.abs() / PER_SEGMENT).ceil().clamp(1.0, 8.0);
            let u = seg(f64::from(q.thetamax) * f64::from(r.du()));
            let v = match q.profile {
                super::quadric::Profile::Sphere { phimin, phimax, .. } | super::quadric::Profile::Torus { phimin, phimax, .. } => {
                    seg(f64::from(phimax - phimin) * f64::from(r.dv()))
                }
                _ => 1.0,
            };
            (u, v)
        }
        _ => (1.0, 1.0),
    }
}

/// Dice or split a piece.
pub fn decide(piece: &Piece<'_>, r: &ParamRange, cam: &Camera, attrs: &Attributes, max_grid: u32) -> Decision {
    let e = extent(piece, r, cam);
    let sr = f64::from(attrs.shading_rate);
    let step = if sr.is_finite() && sr > 1e-8 { sr.sqrt() } else { 1e-4 };
    let (mut nu, mut nv) = (rate(e.raster_u, step), rate(e.raster_v, step));
    // Curved directions need a few segments however coarse the shading rate: a sphere diced 1×1
    // is a line (its corners are the poles and the seam) and would vanish.
    let (min_u, min_v) = min_rates(piece, r);
    nu = nu.max(min_u);
    nv = nv.max(min_v);
    let max = f64::from(max_grid.max(1));
    let (can_u, can_v) = (r.du() > MIN_WIDTH, r.dv() > MIN_WIDTH);
    if e.behind && (can_u || can_v) {
        return Decision::Split;
    }
    // A direction that can no longer be split keeps its (clamped) rate; splitting the other
    // one only helps while the product is too big, so this always terminates.
    if !can_u {
        nu = nu.min(max);
    }
    if !can_v {
        nv = nv.min(max);
    }
    if nu * nv > max && (can_u || can_v) {
        return Decision::Split;
    }
    // Nothing left to split: clamp to the grid size limit (micropolygons get bigger, but the
    // count stays bounded).
    nu = nu.min(max);
    nv = nv.min((max / nu).floor().max(1.0));
    Decision::Dice { nu: nu as u32, nv: nv as u32 }
}

/// Which way to split: along u (`true`) or v. The longer raster direction, or the longer
/// camera-space one when the piece reaches the eye plane.
pub fn split_along_u(piece: &Piece<'_>, r: &ParamRange, cam: &Camera) -> bool {
    let (can_u, can_v) = (r.du() > MIN_WIDTH, r.dv() > MIN_WIDTH);
    if can_u != can_v {
        return can_u;
    }
    let e = extent(piece, r, cam);
    let (lu, lv) = if e.behind { (e.camera_u, e.camera_v) } else { (e.raster_u, e.raster_v) };
    // NaN-safe: ties and unmeasurable lengths go to u.
    !lv.gt(&lu)
}

/// True when a normal from `a × b` carries no direction: zero, not finite, the derivatives
/// (nearly) parallel, or one of them vanishing next to the other. Evaluation makes derivatives
/// exactly zero on collapsed edges and poles (hodograph forms, exact end parameters), so the
/// "vanishing" threshold can be tiny and long thin surfaces keep their own normals.
#[inline]
fn degenerate(n: Vec3, a: Vec3, b: Vec3) -> bool {
    // In f64: at scales of 1e-10 or 1e10 the squares leave the f32 range.
    let (la, lb) = (a.as_dvec3().length_squared(), b.as_dvec3().length_squared());
    let nn = n.as_dvec3().length_squared();
    let s = la + lb;
    !nn.gt(&(1e-12 * la * lb)) || !nn.gt(&(1e-20 * s * s)) || !n.is_finite()
}

/// A normal for a point whose derivatives carry none (a pole or collapsed edge): the normal
/// a little way toward the middle of the primitive, where the surface is regular.
fn repaired_normal(piece: &Piece<'_>, u: f32, v: f32) -> Option<Vec3> {
    for t in [1e-4f32, 1e-3, 1e-2, 0.1, 0.5] {
        let (uu, vv) = (u + t * (0.5 - u), v + t * (0.5 - v));
        let (_, a, b) = piece.eval(uu, vv);
        let n = a.cross(b);
        if !degenerate(n, a, b) {
            return Some(n.normalize());
        }
    }
    None
}

/// Dices the range `r` of a piece into `grid`.
pub fn dice(piece: &Piece<'_>, r: &ParamRange, nu: u32, nv: u32, attrs: &Attributes, grid: &mut Grid) {
    if let Piece::Curve(c, i) = *piece {
        // Ribbons have their own normals, curve-wide v and coverage.
        return c.dice(i, r, nu, nv, attrs, grid);
    }
    let (nu, nv) = (nu.max(1) as usize, nv.max(1) as usize);
    grid.reset(nu, nv);
    let row = nu + 1;
    for iv in 0..=nv {
        // Exact end values so neighbouring pieces evaluate their shared edge identically.
        let v = if iv == nv { r.v1 } else { r.v0 + r.dv() * (iv as f32 / nv as f32) };
        for iu in 0..=nu {
            let u = if iu == nu { r.u1 } else { r.u0 + r.du() * (iu as f32 / nu as f32) };
            grid.u[iv * row + iu] = u;
            grid.v[iv * row + iu] = v;
        }
    }
    piece.dice_positions(grid);
    let sign = if attrs.flip_normals { -1.0 } else { 1.0 };
    if let Some(n) = piece.plane_normal() {
        grid.ng.fill(sign * n);
    } else {
        derivative_normals(piece, sign, grid);
    }
    primvar::fill_grid(piece.vars(), &|c| piece.lookup(c), attrs, grid);
    match *piece {
        Piece::Face(mesh, i) => {
            mesh.fill_object_st(attrs, grid);
            mesh.fill_triangle_uv(i, grid);
        }
        Piece::Patch(set, i) => set.to_mesh_uv(i, attrs, grid),
        Piece::Quadric(_) | Piece::Nurbs(..) | Piece::Curve(..) => {}
    }
}

/// Geometric normals from ∂P/∂u × ∂P/∂v, repaired where they carry no direction.
fn derivative_normals(piece: &Piece<'_>, sign: f32, grid: &mut Grid) {
    for k in 0..grid.len() {
        let (a, b) = (grid.dpdu[k], grid.dpdv[k]);
        let n = a.cross(b);
        grid.ng[k] = if !degenerate(n, a, b) {
            sign * n
        } else if let Some(n) = repaired_normal(piece, grid.u[k], grid.v[k]) {
            sign * n
        } else {
            // No area anywhere near: face the eye (no orientation is meaningful).
            let p = grid.p[k];
            if p.length_squared() > 0.0 && p.is_finite() { -p.normalize() } else { Vec3::NEG_Z }
        };
    }
}
