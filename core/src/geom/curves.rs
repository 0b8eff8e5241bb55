//! `Curves` (RISpec §5.5): linear and cubic curves in any basis and step, periodic or not, as
//! flat ribbons. Every segment becomes a cubic Bezier centre line in camera space with a width
//! along it; the ribbon spans `u` ∈ [0, 1] across the width and `v` ∈ [0, 1] along the segment
//! (the grid's `v` is the curve's, 0 → 1 over all its segments). Without "N" the ribbon lies
//! across `T × -z` (facing the image plane, as Aqsis's curves do); with "N" it lies across
//! `T × N`, so its normal follows N.
//!
//! Linear curves: by default ([`LinearJoin::Segments`]) each segment is its own strip, square to
//! its own direction at both ends, as Aqsis draws them (the suites' images show the notch this
//! leaves on the outer side of a sharp bend). With `Attribute "reyes" "linearjoin" "miter"` the
//! side direction at each vertex is the bisector of the two segments meeting there, lengthened
//! by the miter factor, so consecutive segments share their end edge exactly: joints have no
//! cracks or overlaps whatever the bend.
//!
//! Sub-pixel widths: a ribbon much thinner than a pixel covers samples by luck and aliases into
//! dotted lines. A curve set any of whose segments can get thinner than [`MIN_RASTER_WIDTH`]
//! pixels is diced at least that wide, and its opacity `Os` scaled by `width / diced width`, so
//! the coverage it contributes equals the thin ribbon's area (PRMan's practice; pbrt-v4 reaches
//! the same end by filtering). Such sets make the frame use the transparent hider.

use super::basis::{self, Basis};
use super::patch::restrict;
use super::primvar::{self, ClassCounts, Lookup, PrimVar};
use super::{BuildCtx, GeomError, ParamRange};
use crate::attrs::{Attributes, LinearJoin};
use crate::camera::Camera;
use crate::grid::Grid;
use crate::math::Bound3;
use crate::rib::request::{Class, ParamList};
use glam::{DVec3, Vec3};

use serde::{Deserialize, Serialize};

/// Narrowest ribbon diced, in raster pixels: thinner curves are widened to this and made
/// correspondingly transparent. One pixel keeps a line's coverage continuous under any sample
/// pattern (a pixel column always meets the ribbon over its full height).
pub const MIN_RASTER_WIDTH: f32 = 1.0;

/// Most a linear joint's side vector is lengthened (a hairpin would need infinity): sharper
/// joints are cut square instead of growing spikes.
const MAX_MITER: f32 = 2.0;

/// Camera-space size of one raster pixel as a function of depth: `per_depth · z + constant`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PixelSize {
    /// Growth with depth (perspective), else 0.
    pub per_depth: f32,
    /// Size at depth 0 (orthographic), else 0.
    pub constant: f32,
}

impl PixelSize {
    /// The size of the larger pixel side of `cam`.
    pub fn of(cam: &Camera) -> PixelSize {
        let [l, r, b, t] = cam.screen;
        let s = ((r - l).abs() / cam.xres.max(1) as f32).max((t - b).abs() / cam.yres.max(1) as f32);
        match cam.projection {
            crate::camera::ProjectionKind::Perspective { fov } => {
                let focal = 1.0 / (fov.to_radians() * 0.5).tan();
                PixelSize { per_depth: s / focal, constant: 0.0 }
            }
            crate::camera::ProjectionKind::Orthographic => PixelSize { per_depth: 0.0, constant: s },
        }
    }
    /// Pixel size at depth `z` (0 at and behind the eye plane in perspective).
    #[inline]
    pub fn at(&self, z: f32) -> f32 {
        let s = self.per_depth * z.max(0.0) + self.constant;
        if s.is_finite() { s } else { 0.0 }
    }
}

/// One segment of one curve.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Segment {
    /// The curve (uniform value index).
    pub curve: u32,
    /// Position of the segment in its curve.
    pub index: u32,
    /// Segments in its curve.
    pub count: u32,
    /// Varying value indices at the segment's start and end.
    pub varying: [u32; 2],
    /// Vertex value indices at its start and end (linear curves; cubic ones store Bezier values).
    pub vertex: [u32; 2],
}

/// A `Curves` request in camera space.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CurveSet {
    /// Four Bezier control points of the centre line per segment.
    pub cps: Vec<Vec3>,
    /// Four Bezier coefficients of the camera-space width per segment.
    pub widths: Vec<f32>,
    /// Four Bezier coefficients of the orienting normal per segment; empty: facing the eye.
    pub normals: Vec<Vec3>,
    /// Linear curves: the side vectors (unit direction times miter factor) at each segment's
    /// ends; empty for cubic curves, whose side is computed from the tangent.
    pub sides: Vec<[Vec3; 2]>,
    /// The segments.
    pub segments: Vec<Segment>,
    /// Primitive variables (vertex ones of cubic curves: 16 Bezier values per segment, constant
    /// across the ribbon).
    pub vars: Vec<PrimVar>,
    /// The projection is perspective (the eye at the origin) rather than orthographic.
    pub perspective: bool,
    /// Widening below [`MIN_RASTER_WIDTH`]: the pixel size, or `None` when no segment is that
    /// thin (then widths are diced as given).
    pub widen: Option<PixelSize>,
}

/// Where one ribbon cross-section is: centre, tangent, side vector, diced width and coverage.
#[derive(Clone, Copy, Debug)]
struct Section {
    centre: Vec3,
    tangent: Vec3,
    side: Vec3,
    width: f32,
    coverage: f32,
}

fn wrap_mode(wrap: &str) -> Result<bool, GeomError> {
    match wrap {
        "periodic" => Ok(true),
        "nonperiodic" => Ok(false),
        w => Err(GeomError::Invalid(format!("unknown curve wrap mode \"{w}\""))),
    }
}

/// Segments of one curve of `n` vertices.
fn segment_count(n: usize, cubic: bool, step: usize, periodic: bool) -> Option<usize> {
    match (cubic, periodic) {
        (false, false) => (n >= 2).then(|| n - 1),
        (false, true) => (n >= 2).then_some(n),
        (true, false) => (n >= 4 && (n - 4).is_multiple_of(step)).then(|| (n - 4) / step + 1),
        (true, true) => (n >= 4 && n.is_multiple_of(step)).then(|| n / step),
    }
}

/// A cubic's value from its Bezier coefficients.
#[inline]
fn bezier1(c: &[f32], t: f32) -> f32 {
    let (w, _) = basis::bernstein(t);
    w[0] * c[0] + w[1] * c[1] + w[2] * c[2] + w[3] * c[3]
}

#[inline]
fn bezier3(c: &[Vec3], t: f32) -> Vec3 {
    let (w, _) = basis::bernstein(t);
    w[0] * c[0] + w[1] * c[1] + w[2] * c[2] + w[3] * c[3]
}

/// A line from `a` to `b` as Bezier coefficients.
fn elevate<T: Copy + std::ops::Mul<f32, Output = T> + std::ops::Add<Output = T>>(a: T, b: T) -> [T; 4] {
    [a, a * (2.0 / 3.0) + b * (1.0 / 3.0), a * (1.0 / 3.0) + b * (2.0 / 3.0), b]
}

/// Some unit vector perpendicular to `t` (for sections whose side has no better definition).
fn any_perpendicular(t: Vec3) -> Vec3 {
    let axis = if t.x.abs() < 0.9 * t.length() { Vec3::X } else { Vec3::Y };
    let s = t.cross(axis);
    if s.length_squared() > 0.0 && s.is_finite() { s.normalize() } else { Vec3::X }
}

/// How the values of one variable are laid out per vertex of the curves (for the conversion).
struct Layout<'a> {
    cubic: bool,
    step: usize,
    periodic: bool,
    nvertices: &'a [usize],
    conv: Basis,
}

impl Layout<'_> {
    /// Calls `f(curve, segment in curve, segments in curve, first vertex, vertices in curve,
    /// first varying value)` for every segment in order.
    fn for_each_segment(&self, mut f: impl FnMut(usize, usize, usize, usize, usize, usize)) {
        let (mut vbase, mut ybase) = (0, 0);
        for (c, &n) in self.nvertices.iter().enumerate() {
            let segs = segment_count(n, self.cubic, self.step, self.periodic).unwrap_or(0);
            for s in 0..segs {
                f(c, s, segs, vbase, n, ybase);
            }
            vbase += n;
            ybase += if self.periodic { segs } else { segs + 1 };
        }
    }
    /// The Bezier coefficients of a vertex-interpolated quantity on one segment.
    fn segment_bezier(&self, s: usize, vbase: usize, n: usize, value: &dyn Fn(usize) -> f64) -> [f64; 4] {
        if !self.cubic {
            let (a, b) = (value(vbase + s), value(vbase + (s + 1) % n));
            return [a, (2.0 * a + b) / 3.0, (a + 2.0 * b) / 3.0, b];
        }
        let g: [f64; 4] = std::array::from_fn(|k| value(vbase + (s * self.step + k) % n));
        std::array::from_fn(|k| (0..4).map(|i| self.conv[k][i] * g[i]).sum())
    }
}

/// Builds a `Curves` request into one [`CurveSet`], or `None` when it has no segment.
pub fn build(kind: &str, nvertices: &[i32], wrap: &str, params: &ParamList, ctx: &BuildCtx<'_>) -> Result<Option<CurveSet>, GeomError> {
    let cubic = match kind {
        "cubic" => true,
        "linear" => false,
        k => return Err(GeomError::Invalid(format!("unknown curve type \"{k}\" (linear or cubic)"))),
    };
    let periodic = wrap_mode(wrap)?;
    let step = if cubic { ctx.vstep.max(1) as usize } else { 1 };
    let mut counts = Vec::with_capacity(nvertices.len());
    let (mut vertex, mut varying, mut nsegs) = (0usize, 0usize, 0usize);
    for (c, &n) in nvertices.iter().enumerate() {
        let n = usize::try_from(n).map_err(|_| GeomError::Invalid(format!("curve {c}: negative vertex count {n}")))?;
        let segs =
            segment_count(n, cubic, step, periodic).ok_or_else(|| GeomError::Invalid(format!("curve {c}: {n} vertices do not make whole {kind} {wrap} segments (step {step})")))?;
        counts.push(n);
        vertex += n;
        varying += if periodic { segs } else { segs + 1 };
        nsegs += segs;
    }
    if nsegs == 0 {
        return Ok(None);
    }
    let class_counts = ClassCounts { uniform: nvertices.len(), varying, vertex, facevarying: varying };
    let pts = primvar::positions(params, vertex, None)?;
    let mut vars = primvar::collect_in_object_space(params, &class_counts)?;
    let layout = Layout { cubic, step, periodic, nvertices: &counts, conv: basis::to_bezier(&basis::from_mat4(&ctx.vbasis)) };

    // Centre lines: the basis in object space (where RISpec defines the curve), then the
    // Bezier points (weights summing to one) to camera space.
    let mut cps = Vec::with_capacity(nsegs * 4);
    let mut segments = Vec::with_capacity(nsegs);
    layout.for_each_segment(|c, s, segs, vbase, n, ybase| {
        let [x, y, z] = [0, 1, 2].map(|k| layout.segment_bezier(s, vbase, n, &|i| f64::from(pts[i][k])));
        for j in 0..4 {
            cps.push(Vec3::new(x[j] as f32, y[j] as f32, z[j] as f32));
        }
        let nvary = if periodic { segs } else { segs + 1 };
        segments.push(Segment {
            curve: c as u32,
            index: s as u32,
            count: segs as u32,
            varying: [(ybase + s) as u32, (ybase + (s + 1) % nvary) as u32],
            vertex: [(vbase + s) as u32, (vbase + (s + 1) % n) as u32],
        });
    });
    // Widths scale with the transformation's mean scale factor (per segment, at its middle
    // control points, under a Perspective in the transform stack).
    let m = ctx.object_to_camera;
    let projective = crate::math::is_projective(&m);
    let segment_scales: Vec<f32> = if projective { cps.chunks_exact(4).map(|c| crate::math::local_scale(&m, (c[1] + c[2]) * 0.5)).collect() } else { Vec::new() };
    let scale = crate::math::local_scale(&m, Vec3::ZERO);
    primvar::to_camera(&mut cps, &m)?;
    let width_var = vars.iter().find(|v| v.name == "width" && v.width == 1).cloned();
    let constant_width = vars.iter().find(|v| v.name == "constantwidth" && v.width == 1).and_then(|v| v.values.first().copied());
    let mut widths = Vec::with_capacity(nsegs * 4);
    for (k, seg) in segments.iter().enumerate() {
        let coefs: [f32; 4] = match (&width_var, constant_width) {
            (Some(w), _) => class_bezier(w, 0, seg, &layout),
            (None, Some(w)) => [w; 4],
            (None, None) => [1.0; 4],
        };
        let scale = segment_scales.get(k).copied().unwrap_or(scale);
        widths.extend(coefs.map(|w| (w * scale).max(0.0)));
    }
    primvar::check_finite("width", &widths)?;
    vars.retain(|v| v.name != "width" && v.name != "constantwidth");

    primvar::vars_to_camera(params, &mut vars, &ctx.object_to_camera)?;
    let normals: Vec<Vec3> = match vars.iter().find(|v| v.name == "N" && v.width == 3) {
        Some(n) => segments
            .iter()
            .flat_map(|seg| {
                let [x, y, z] = [0, 1, 2].map(|c| class_bezier(n, c, seg, &layout));
                (0..4).map(move |j| Vec3::new(x[j], y[j], z[j]))
            })
            .collect(),
        None => Vec::new(),
    };
    // Vertex variables of cubic curves are interpolated like the position: converted to Bezier
    // values, 16 per segment (the same four across the ribbon), for the patch-style lookup.
    if cubic {
        for var in vars.iter_mut().filter(|v| matches!(v.class, Class::Vertex | Class::FaceVertex)) {
            let w = var.width as usize;
            let mut converted = Vec::with_capacity(nsegs * 16 * w);
            layout.for_each_segment(|_, s, _, vbase, n, _| {
                let base = converted.len();
                converted.resize(base + 16 * w, 0.0);
                for c in 0..w {
                    let bez = layout.segment_bezier(s, vbase, n, &|i| f64::from(var.values.get(i * w + c).copied().unwrap_or(0.0)));
                    for (j, b) in bez.iter().enumerate() {
                        for i in 0..4 {
                            converted[base + (j * 4 + i) * w + c] = *b as f32;
                        }
                    }
                }
            });
            var.values = converted;
        }
    }
    let perspective = ctx.camera.is_none_or(Camera::is_perspective);
    let mut set = CurveSet { cps, widths, normals, sides: Vec::new(), segments, vars, perspective, widen: None };
    if !cubic {
        set.sides = set.linear_sides(ctx.attrs.linear_join);
    }
    if let Some(cam) = ctx.camera {
        let px = PixelSize::of(cam);
        if (0..set.segments.len()).any(|i| set.may_be_thin(i, &px)) {
            set.widen = Some(px);
        }
    }
    Ok(Some(set))
}

/// Bezier coefficients of component `c` of `var` on segment `k`, by its class.
fn class_bezier(var: &PrimVar, c: usize, seg: &Segment, layout: &Layout<'_>) -> [f32; 4] {
    let w = var.width as usize;
    let at = |i: usize| var.values.get(i * w + c).copied().unwrap_or(0.0);
    match var.class {
        Class::Constant => [at(0); 4],
        Class::Uniform => [at(seg.curve as usize); 4],
        Class::Varying | Class::FaceVarying => elevate(at(seg.varying[0] as usize), at(seg.varying[1] as usize)),
        Class::Vertex | Class::FaceVertex => {
            // The segment's vertices: rebuilt from its curve's first vertex.
            let n = layout.nvertices.get(seg.curve as usize).copied().unwrap_or(0);
            let vbase = seg.vertex[0] as usize - seg.index as usize;
            layout.segment_bezier(seg.index as usize, vbase, n.max(1), &|i| f64::from(at(i))).map(|x| x as f32)
        }
    }
}

impl CurveSet {
    /// Number of segments.
    pub fn len(&self) -> usize {
        self.segments.len()
    }
    /// True without segments.
    pub fn is_empty(&self) -> bool {
        self.segments.is_empty()
    }
    #[inline]
    fn seg_cps(&self, i: usize) -> &[Vec3] {
        &self.cps[i * 4..i * 4 + 4]
    }
    /// True when segment `i` can be thinner than [`MIN_RASTER_WIDTH`] somewhere: its narrowest
    /// width coefficient against the pixel size at its farthest control point (a width and a
    /// depth on the segment lie within their coefficients' range).
    fn may_be_thin(&self, i: usize, px: &PixelSize) -> bool {
        let wmin = self.widths[i * 4..i * 4 + 4].iter().copied().fold(f32::INFINITY, f32::min);
        let zmax = self.seg_cps(i).iter().map(|p| p.z).fold(f32::NEG_INFINITY, f32::max);
        wmin < MIN_RASTER_WIDTH * px.at(zmax)
    }

    /// The direction the ribbon's width lies along where its tangent is `t` and its orienting
    /// normal `n` (none given: the camera's -z).
    fn side_direction(t: Vec3, n: Option<Vec3>) -> Vec3 {
        // Without N the ribbon faces along the camera's -z (Aqsis's default normal), not
        // toward the eye: the two differ only for curves far off the view axis, where a
        // curve's near end then projects as Aqsis's images show it.
        let toward = n.unwrap_or(Vec3::NEG_Z);
        let s = t.cross(toward);
        if s.length_squared() > 1e-30 * t.length_squared() * toward.length_squared() && s.is_finite() { s.normalize() } else { any_perpendicular(t) }
    }

    /// Side vectors at the ends of every linear segment. At a vertex where two segments meet,
    /// the vector `s` with `s·dₐ = s·d_b = 1` for both segments' unit side directions (the miter):
    /// each segment's edge keeps its distance from its centre line, and both end on the same
    /// edge, so the joint has neither crack nor overlap.
    ///
    /// With [`LinearJoin::Segments`] every segment keeps its own side direction at both ends.
    fn linear_sides(&self, join: LinearJoin) -> Vec<[Vec3; 2]> {
        let own = |i: usize, vertex: usize| {
            let c = self.seg_cps(i);
            let d = c[3] - c[0];
            let t = if d.length_squared() > 0.0 && d.is_finite() { d } else { Vec3::X };
            Self::side_direction(t, self.end_normal(i, vertex))
        };
        let miter = |a: Vec3, b: Vec3| {
            let k = 1.0 + a.dot(b);
            let sum = a + b;
            if k > 2.0 / (MAX_MITER * MAX_MITER) {
                sum / k
            } else if sum.length_squared() > 1e-12 {
                // Sharper than the miter limit: the bisector, clamped (both segments still end
                // on the same edge; the outer corner is cut).
                sum.normalize() * MAX_MITER
            } else {
                // Folded straight back onto itself: the two ribbons overlap anyway.
                a
            }
        };
        let mut out = Vec::with_capacity(self.segments.len());
        for (i, seg) in self.segments.iter().enumerate() {
            let (s0, s1) = (own(i, 0), own(i, 1));
            if join == LinearJoin::Segments {
                out.push([s0, s1]);
                continue;
            }
            let first = i - seg.index as usize;
            let last = first + seg.count as usize - 1;
            let closed = self.is_closed(first, last);
            let prev = if seg.index > 0 {
                Some(i - 1)
            } else if closed {
                Some(last)
            } else {
                None
            };
            let next = if i < last {
                Some(i + 1)
            } else if closed {
                Some(first)
            } else {
                None
            };
            out.push([prev.map_or(s0, |p| miter(s0, own(p, 1))), next.map_or(s1, |n| miter(s1, own(n, 0)))]);
        }
        out
    }

    /// A periodic curve's last segment ends where its first begins.
    fn is_closed(&self, first: usize, last: usize) -> bool {
        let (a, b) = (self.seg_cps(first)[0], self.seg_cps(last)[3]);
        a == b && last > first
    }

    /// The orienting normal at end `vertex` (0 or 1) of segment `i`, if normals are given.
    fn end_normal(&self, i: usize, vertex: usize) -> Option<Vec3> {
        (!self.normals.is_empty()).then(|| self.normals[i * 4 + vertex * 3])
    }

    /// The cross-section of segment `i` at `v`.
    #[inline]
    fn section(&self, i: usize, v: f32) -> Section {
        let c = self.seg_cps(i);
        let centre = bezier3(c, v);
        let b2 = basis::bernstein2(v);
        let mut tangent = 3.0 * (b2[0] * (c[1] - c[0]) + b2[1] * (c[2] - c[1]) + b2[2] * (c[3] - c[2]));
        if tangent.length_squared() <= 0.0 || !tangent.is_finite() {
            tangent = c[3] - c[0];
        }
        let side = match self.sides.get(i) {
            Some([a, b]) => a.lerp(*b, v),
            None => {
                let n = (!self.normals.is_empty()).then(|| bezier3(&self.normals[i * 4..i * 4 + 4], v));
                Self::side_direction(tangent, n)
            }
        };
        let w = bezier1(&self.widths[i * 4..i * 4 + 4], v).max(0.0);
        let (width, coverage) = match &self.widen {
            Some(px) => {
                let min = MIN_RASTER_WIDTH * px.at(centre.z);
                if w < min { (min, w / min) } else { (w, 1.0) }
            }
            None => (w, 1.0),
        };
        Section { centre, tangent, side, width, coverage }
    }

    /// Position, ∂P/∂u, ∂P/∂v of segment `i` at (u, v) (∂P/∂v: the centre line's, which is
    /// what shading needs of a thin ribbon).
    #[inline]
    pub fn eval(&self, i: usize, u: f32, v: f32) -> (Vec3, Vec3, Vec3) {
        let s = self.section(i, v);
        let dpdu = s.width * s.side;
        (s.centre + (u - 0.5) * dpdu, dpdu, s.tangent)
    }

    /// The opacity factor at `v` of segment `i` (below 1 where the ribbon was widened).
    pub fn coverage(&self, i: usize, v: f32) -> f32 {
        self.section(i, v).coverage
    }

    /// Where the values of `class` live for segment `i`.
    pub fn lookup(&self, i: usize, class: Class) -> Lookup {
        let seg = &self.segments[i];
        match class {
            Class::Constant => Lookup::Single(0),
            Class::Uniform => Lookup::Single(seg.curve as usize),
            Class::Varying | Class::FaceVarying => {
                let [a, b] = seg.varying.map(|x| x as usize);
                Lookup::Corners([a, a, b, b])
            }
            Class::Vertex | Class::FaceVertex if self.sides.is_empty() => Lookup::Bezier(i * 16),
            Class::Vertex | Class::FaceVertex => {
                let [a, b] = seg.vertex.map(|x| x as usize);
                Lookup::Corners([a, a, b, b])
            }
        }
    }

    /// Conservative bound of segment `i` over `r`: the centre line's convex hull grown by half
    /// the widest diced width (times the longest side vector).
    pub fn bound(&self, i: usize, r: &ParamRange) -> Bound3 {
        let (v0, v1) = (f64::from(r.v0), f64::from(r.v1));
        let c = self.seg_cps(i).iter().map(|p| p.as_dvec3()).collect::<Vec<_>>();
        let hull = restrict([c[0], c[1], c[2], c[3]], v0, v1);
        let mut b = Bound3::EMPTY;
        for p in hull {
            b.extend(p.as_vec3());
        }
        let w = &self.widths[i * 4..i * 4 + 4];
        let wd = restrict(std::array::from_fn(|k| DVec3::new(f64::from(w[k]), 0.0, 0.0)), v0, v1);
        let mut wmax = wd.iter().map(|p| p.x as f32).fold(0.0f32, f32::max);
        if let Some(px) = &self.widen {
            wmax = wmax.max(MIN_RASTER_WIDTH * px.at(b.max.z));
        }
        let side = self.sides.get(i).map_or(1.0, |[a, b]| a.length().max(b.length()));
        let reach = (r.u0 - 0.5).abs().max((r.u1 - 0.5).abs());
        b.grown(reach * wmax * side)
    }

    /// Bound of whole segments `first..first+count`.
    pub fn group_bound(&self, first: usize, count: usize) -> Bound3 {
        let mut b = Bound3::EMPTY;
        for i in first..first + count {
            b = b.union(&self.bound(i, &ParamRange::UNIT));
        }
        b
    }

    /// Dices segment `i` over `r` into `grid`: positions, normals facing the way the ribbon is
    /// oriented, primitive variables, the curve's own `v`, and `Os` scaled by the coverage.
    pub fn dice(&self, i: usize, r: &ParamRange, nu: u32, nv: u32, attrs: &Attributes, grid: &mut Grid) {
        let (nu, nv) = (nu.max(1) as usize, nv.max(1) as usize);
        grid.reset(nu, nv);
        let row = nu + 1;
        let seg = self.segments[i];
        for iv in 0..=nv {
            let v = if iv == nv { r.v1 } else { r.v0 + r.dv() * (iv as f32 / nv as f32) };
            let s = self.section(i, v);
            let dpdu = s.width * s.side;
            // The ribbon's normal, from its side and tangent alone so zero widths keep one.
            let mut ng = s.side.cross(s.tangent);
            if !(ng.length_squared() > 0.0 && ng.is_finite()) {
                ng = if self.perspective { -s.centre } else { Vec3::NEG_Z };
            }
            for iu in 0..=nu {
                let u = if iu == nu { r.u1 } else { r.u0 + r.du() * (iu as f32 / nu as f32) };
                let k = iv * row + iu;
                grid.u[k] = u;
                grid.v[k] = v;
                grid.p[k] = s.centre + (u - 0.5) * dpdu;
                grid.dpdu[k] = dpdu;
                grid.dpdv[k] = s.tangent;
                grid.ng[k] = ng;
            }
        }
        primvar::fill_grid(&self.vars, &|c| self.lookup(i, c), attrs, grid);
        if self.widen.is_some() {
            for iv in 0..=nv {
                let c = self.coverage(i, grid.v[iv * row]);
                for o in &mut grid.os[iv * row..(iv + 1) * row] {
                    *o *= c;
                }
            }
        }
        // The curve's v runs over all its segments; s and t follow it unless given.
        let count = seg.count.max(1) as f32;
        for v in &mut grid.v {
            *v = (seg.index as f32 + *v) / count;
        }
        primvar::fill_default_st(&self.vars, attrs, grid);
    }

    /// Segments `first..first+count` as a standalone set (for the wire).
    pub fn extract(&self, first: u32, count: u32) -> CurveSet {
        let (f, n) = (first as usize, count as usize);
        let segs = &self.segments[f..f + n];
        // Uniform, varying and linear vertex values are remapped in first-use order.
        let mut uniform = super::wire::Remap::default();
        let mut varying = super::wire::Remap::default();
        let mut vertex = super::wire::Remap::default();
        let segments: Vec<Segment> = segs
            .iter()
            .map(|s| Segment { curve: uniform.get(s.curve), index: s.index, count: s.count, varying: s.varying.map(|x| varying.get(x)), vertex: s.vertex.map(|x| vertex.get(x)) })
            .collect();
        let linear = !self.sides.is_empty();
        let vars = self
            .vars
            .iter()
            .map(|v| {
                let w = v.width as usize;
                match v.class {
                    Class::Constant => v.clone(),
                    Class::Uniform => super::wire::gather(v, &uniform.old),
                    Class::Varying | Class::FaceVarying => super::wire::gather(v, &varying.old),
                    Class::Vertex | Class::FaceVertex if linear => super::wire::gather(v, &vertex.old),
                    Class::Vertex | Class::FaceVertex => PrimVar { values: v.values[f * 16 * w..(f + n) * 16 * w].to_vec(), ..v.clone() },
                }
            })
            .collect();
        CurveSet {
            cps: self.cps[f * 4..(f + n) * 4].to_vec(),
            widths: self.widths[f * 4..(f + n) * 4].to_vec(),
            normals: if self.normals.is_empty() { Vec::new() } else { self.normals[f * 4..(f + n) * 4].to_vec() },
            sides: if linear { self.sides[f..f + n].to_vec() } else { Vec::new() },
            segments,
            vars,
            perspective: self.perspective,
            widen: self.widen,
        }
    }
}

#[cfg(test)]
#[path = "curves_tests.rs"]
mod tests;
