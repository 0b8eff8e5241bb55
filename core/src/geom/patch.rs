//! Bilinear and bicubic patches and patch meshes, all held as bicubic Bezier control points in
//! camera space (bilinear patches are degree-elevated, other bases converted at build time), so
//! evaluation is one tensor-product Bernstein sum and the convex hull of a sub-range's control
//! points bounds it.

use super::basis::{self, Basis};
use super::primvar::{self, ClassCounts, Lookup, PrimVar};
use super::{BuildCtx, GeomError, ParamRange};
use crate::math::Bound3;
use crate::rib::request::{Class, ParamList};
use glam::{DVec3, Vec3};
use serde::{Deserialize, Serialize};

/// A set of bicubic Bezier patches sharing primitive variables (one Patch or one PatchMesh).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PatchSet {
    /// 16 Bezier control points per patch (u fastest), camera space.
    pub cps: Vec<Vec3>,
    /// Per patch: varying value indices at its corners (0,0), (1,0), (0,1), (1,1).
    pub corners: Vec<[u32; 4]>,
    /// Primitive variables; vertex-class ones hold 16 Bezier values per patch.
    pub vars: Vec<PrimVar>,
    /// A `PatchMesh` of several patches: per patch, where it lies in the mesh's (u, v), as
    /// `[u0, v0, du, dv]` (RISpec: u and v run 0 → 1 over the whole mesh, and s, t default to
    /// them). Empty when every patch spans (u, v) ∈ [0, 1]² on its own.
    #[serde(default)]
    pub mesh_uv: Vec<[f32; 4]>,
}

/// How a patch mesh wraps in one direction.
fn periodic(wrap: &str) -> Result<bool, GeomError> {
    match wrap {
        "periodic" => Ok(true),
        "nonperiodic" => Ok(false),
        w => Err(GeomError::Invalid(format!("unknown patch wrap mode \"{w}\""))),
    }
}

/// Patches along one direction of a mesh of `n` control points.
fn patch_count(n: usize, cubic: bool, step: usize, wrap: bool) -> Result<usize, GeomError> {
    let bad = || GeomError::Invalid(format!("{n} control points do not make whole patches (step {step})"));
    if !cubic {
        return match (wrap, n) {
            (true, n) if n >= 2 => Ok(n),
            (false, n) if n >= 2 => Ok(n - 1),
            _ => Err(bad()),
        };
    }
    if step == 0 {
        return Err(bad());
    }
    if wrap {
        if n >= 4 && n.is_multiple_of(step) { Ok(n / step) } else { Err(bad()) }
    } else if n >= 4 && (n - 4).is_multiple_of(step) {
        Ok((n - 4) / step + 1)
    } else {
        Err(bad())
    }
}

/// The linear map from one patch's control values (4×4 for bicubic, 2×2 for bilinear, `g[j][i]`
/// with u along `i`) to its 16 Bezier control values, applied one direction at a time.
struct BezierConversion {
    /// Control values per direction: 4 or 2.
    order: usize,
    /// `bez[k] = Σᵢ u[k][i] · g[i]` along u; likewise `v` along v.
    u: [[f64; 4]; 4],
    v: [[f64; 4]; 4],
    /// Both directions are already Bezier: the values pass through unchanged.
    identity: bool,
}

impl BezierConversion {
    fn new(cubic: bool, ub: &Basis, vb: &Basis) -> Self {
        if !cubic {
            // Degree elevation of a line: Bezier points at thirds along it.
            let lin = [0, 1, 2, 3].map(|k| {
                let t = f64::from(k) / 3.0;
                [1.0 - t, t, 0.0, 0.0]
            });
            return Self { order: 2, u: lin, v: lin, identity: false };
        }
        let identity = basis::is_bezier(ub) && basis::is_bezier(vb);
        Self { order: 4, u: basis::to_bezier(ub), v: basis::to_bezier(vb), identity }
    }
    /// The 16 Bezier values (u fastest) of one patch's control values.
    #[inline]
    fn apply(&self, g: &[[f64; 4]; 4]) -> [f64; 16] {
        let mut out = [0.0; 16];
        if self.identity {
            for (o, x) in out.iter_mut().zip(g.iter().flatten()) {
                *o = *x;
            }
            return out;
        }
        let n = self.order;
        // Along u within each row, then along v within each column.
        let mut rows = [[0.0f64; 4]; 4];
        for (row, gj) in rows.iter_mut().zip(g).take(n) {
            for (r, uk) in row.iter_mut().zip(&self.u) {
                *r = uk.iter().zip(gj).take(n).map(|(a, b)| a * b).sum();
            }
        }
        for (l, vl) in self.v.iter().enumerate() {
            for k in 0..4 {
                out[l * 4 + k] = vl.iter().zip(&rows).take(n).map(|(a, row)| a * row[k]).sum();
            }
        }
        out
    }
}

/// Builds a `Patch` (`nu = nv = 4` or 2) or `PatchMesh` into one [`PatchSet`].
#[allow(clippy::too_many_arguments)]
pub fn build_mesh(kind: &str, nu: i32, uwrap: &str, nv: i32, vwrap: &str, params: &ParamList, ctx: &BuildCtx<'_>, single: bool) -> Result<Option<PatchSet>, GeomError> {
    let cubic = match kind {
        "bicubic" => true,
        "bilinear" => false,
        k => return Err(GeomError::Invalid(format!("unknown patch type \"{k}\""))),
    };
    if nu <= 0 || nv <= 0 {
        return Err(GeomError::Invalid(format!("patch mesh size {nu}×{nv}")));
    }
    let (nu, nv) = (nu as usize, nv as usize);
    let (wu, wv) = (periodic(uwrap)?, periodic(vwrap)?);
    // A single Patch takes its 16 (or 4) points whatever the step.
    let (su, sv) = if single { (4, 4) } else { (ctx.ustep.max(1) as usize, ctx.vstep.max(1) as usize) };
    let (pu, pv) = (patch_count(nu, cubic, su, wu)?, patch_count(nv, cubic, sv, wv)?);
    let (vu, vv) = (if wu { pu } else { pu + 1 }, if wv { pv } else { pv + 1 });
    let counts = ClassCounts { uniform: pu * pv, varying: vu * vv, vertex: nu * nv, facevarying: vu * vv };
    let xy = |i: usize| {
        let (iu, iv) = (i % nu, i / nu);
        let fu = if wu { nu } else { nu - 1 }.max(1) as f32;
        let fv = if wv { nv } else { nv - 1 }.max(1) as f32;
        (iu as f32 / fu, iv as f32 / fv)
    };
    // The basis is applied in object space, where RISpec defines the surface; only then are the
    // Bezier control points (whose weights sum to one) transformed. Converting after the
    // transformation would move a Hermite or power patch under a translation.
    let pts = primvar::positions(params, nu * nv, Some(&xy))?;
    let mut vars = primvar::collect_in_object_space(params, &counts)?;

    let (ub, vb) = (basis::from_mat4(&ctx.ubasis), basis::from_mat4(&ctx.vbasis));
    let conv = BezierConversion::new(cubic, &ub, &vb);
    let (stu, stv) = if cubic { (su, sv) } else { (1, 1) };
    // Control-point index of local control (i, j) of patch (pi, pj).
    let ctrl = |pi: usize, pj: usize, i: usize, j: usize| ((pj * stv + j) % nv) * nu + (pi * stu + i) % nu;
    // One patch's control values (`value` of each control-point index), `g[j][i]`.
    let gather = |pi: usize, pj: usize, value: &dyn Fn(usize) -> f64| {
        let mut g = [[0.0f64; 4]; 4];
        for (j, row) in g.iter_mut().enumerate().take(conv.order) {
            for (i, x) in row.iter_mut().enumerate().take(conv.order) {
                *x = value(ctrl(pi, pj, i, j));
            }
        }
        g
    };

    let mut cps = Vec::with_capacity(pu * pv * 16);
    let mut corners = Vec::with_capacity(pu * pv);
    let mesh_uv = if single || pu * pv == 1 {
        Vec::new()
    } else {
        let (du, dv) = (1.0 / pu as f32, 1.0 / pv as f32);
        (0..pv).flat_map(|pj| (0..pu).map(move |pi| [pi as f32 * du, pj as f32 * dv, du, dv])).collect()
    };
    for pj in 0..pv {
        for pi in 0..pu {
            let [x, y, z] = [0, 1, 2].map(|c| conv.apply(&gather(pi, pj, &|k| f64::from(pts[k][c]))));
            for ((x, y), z) in x.iter().zip(&y).zip(&z) {
                cps.push(Vec3::new(*x as f32, *y as f32, *z as f32));
            }
            let vi = |a: usize, b: usize| (((pj + b) % vv) * vu + (pi + a) % vu) as u32;
            corners.push([vi(0, 0), vi(1, 0), vi(0, 1), vi(1, 1)]);
        }
    }
    primvar::to_camera(&mut cps, &ctx.object_to_camera)?;
    // Vertex variables are interpolated like the position: convert them the same way.
    for var in vars.iter_mut().filter(|v| matches!(v.class, Class::Vertex | Class::FaceVertex)) {
        let w = var.width as usize;
        let mut converted = Vec::with_capacity(pu * pv * 16 * w);
        for pj in 0..pv {
            for pi in 0..pu {
                let base = converted.len();
                converted.resize(base + 16 * w, 0.0);
                for c in 0..w {
                    let bez = conv.apply(&gather(pi, pj, &|k| f64::from(var.values[k * w + c])));
                    for (k, t) in bez.iter().enumerate() {
                        converted[base + k * w + c] = *t as f32;
                    }
                }
            }
        }
        var.values = converted;
    }
    primvar::vars_to_camera(params, &mut vars, &ctx.object_to_camera)?;
    Ok(Some(PatchSet { cps, corners, vars, mesh_uv }))
}

impl PatchSet {
    /// Turns a diced grid's patch parameters into the mesh's (u, v), with ∂P/∂u and ∂P/∂v
    /// per mesh unit, and the default s, t from them; after the primitive variables, which
    /// are interpolated per patch.
    pub fn to_mesh_uv(&self, i: usize, attrs: &crate::attrs::Attributes, grid: &mut crate::grid::Grid) {
        let Some(&[u0, v0, du, dv]) = self.mesh_uv.get(i) else { return };
        for k in 0..grid.len() {
            grid.u[k] = u0 + du * grid.u[k];
            grid.v[k] = v0 + dv * grid.v[k];
            grid.dpdu[k] /= du;
            grid.dpdv[k] /= dv;
        }
        primvar::fill_default_st(&self.vars, attrs, grid);
    }

    /// Number of patches.
    pub fn len(&self) -> usize {
        self.corners.len()
    }
    /// True when there is no patch.
    pub fn is_empty(&self) -> bool {
        self.corners.is_empty()
    }
    /// The 16 control points of patch `i`.
    #[inline]
    pub fn patch(&self, i: usize) -> &[Vec3] {
        &self.cps[i * 16..i * 16 + 16]
    }
    /// Where the values of `class` live for patch `i`.
    pub fn lookup(&self, i: usize, class: Class) -> Lookup {
        match class {
            Class::Constant => Lookup::Single(0),
            Class::Uniform => Lookup::Single(i),
            Class::Varying | Class::FaceVarying => Lookup::Corners(self.corners[i].map(|c| c as usize)),
            Class::Vertex | Class::FaceVertex => Lookup::Bezier(i * 16),
        }
    }
    /// Position and derivatives of patch `i` at (u, v).
    pub fn eval(&self, i: usize, u: f32, v: f32) -> (Vec3, Vec3, Vec3) {
        let cp = self.patch(i);
        let (q, dq) = collapse_v(cp, v);
        let (wu, _) = basis::bernstein(u);
        (cubic(&wu, &q), hodograph(u, &q), cubic(&wu, &dq))
    }
    /// Fills `p`, `dpdu`, `dpdv` of a grid whose `u`, `v` are set, row by row: the four v-curves
    /// are collapsed once per row, then each vertex costs one cubic in u.
    pub fn dice_positions(&self, i: usize, grid: &mut crate::grid::Grid) {
        let cp = self.patch(i);
        let row = grid.row();
        for iv in 0..=grid.nv {
            let (q, dq) = collapse_v(cp, grid.v[iv * row]);
            for k in iv * row..(iv + 1) * row {
                let u = grid.u[k];
                let (wu, _) = basis::bernstein(u);
                grid.p[k] = cubic(&wu, &q);
                grid.dpdu[k] = hodograph(u, &q);
                grid.dpdv[k] = cubic(&wu, &dq);
            }
        }
    }
    /// Convex-hull bound of patch `i` restricted to `r`.
    pub fn bound(&self, i: usize, r: &ParamRange) -> Bound3 {
        let cp = self.patch(i);
        let mut rows = [[DVec3::ZERO; 4]; 4];
        for j in 0..4 {
            let c = [0, 1, 2, 3].map(|i| cp[j * 4 + i].as_dvec3());
            rows[j] = restrict(c, f64::from(r.u0), f64::from(r.u1));
        }
        let mut bound = Bound3::EMPTY;
        for (((p0, p1), p2), p3) in rows[0].iter().zip(&rows[1]).zip(&rows[2]).zip(&rows[3]) {
            for p in restrict([*p0, *p1, *p2, *p3], f64::from(r.v0), f64::from(r.v1)) {
                bound.extend(p.as_vec3());
            }
        }
        bound
    }
    /// Bound of whole patches `first..first+count`.
    pub fn group_bound(&self, first: usize, count: usize) -> Bound3 {
        Bound3::from_points(self.cps[first * 16..(first + count) * 16].iter().copied())
    }
}

/// The patch's four u-curves at `v`: control points and their v-derivatives.
#[inline]
fn collapse_v(cp: &[Vec3], v: f32) -> ([Vec3; 4], [Vec3; 4]) {
    let (wv, _) = basis::bernstein(v);
    let b2 = basis::bernstein2(v);
    let mut q = [Vec3::ZERO; 4];
    let mut dq = [Vec3::ZERO; 4];
    for i in 0..4 {
        let c = [cp[i], cp[4 + i], cp[8 + i], cp[12 + i]];
        q[i] = cubic(&wv, &c);
        dq[i] = 3.0 * (b2[0] * (c[1] - c[0]) + b2[1] * (c[2] - c[1]) + b2[2] * (c[3] - c[2]));
    }
    (q, dq)
}

#[inline]
fn cubic(w: &[f32; 4], c: &[Vec3; 4]) -> Vec3 {
    w[0] * c[0] + w[1] * c[1] + w[2] * c[2] + w[3] * c[3]
}

/// Derivative of the cubic `c` at `t`, from control-point differences.
#[inline]
fn hodograph(t: f32, c: &[Vec3; 4]) -> Vec3 {
    let b2 = basis::bernstein2(t);
    3.0 * (b2[0] * (c[1] - c[0]) + b2[1] * (c[2] - c[1]) + b2[2] * (c[3] - c[2]))
}

/// Bezier control points of the cubic `c` restricted to `[a, b]` (by blossoming).
pub(super) fn restrict(c: [DVec3; 4], a: f64, b: f64) -> [DVec3; 4] {
    let blossom = |t: [f64; 3]| {
        let l1 = [c[0].lerp(c[1], t[0]), c[1].lerp(c[2], t[0]), c[2].lerp(c[3], t[0])];
        let l2 = [l1[0].lerp(l1[1], t[1]), l1[1].lerp(l1[2], t[1])];
        l2[0].lerp(l2[1], t[2])
    };
    [blossom([a, a, a]), blossom([a, a, b]), blossom([a, b, b]), blossom([b, b, b])]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn restricted_curve_matches_the_original_on_the_sub_range() {
        let c = [DVec3::new(0.0, 0.0, 0.0), DVec3::new(1.0, 2.0, 0.0), DVec3::new(3.0, -1.0, 1.0), DVec3::new(4.0, 0.0, 2.0)];
        let eval = |c: &[DVec3; 4], t: f64| {
            let s = 1.0 - t;
            c[0] * s * s * s + c[1] * 3.0 * t * s * s + c[2] * 3.0 * t * t * s + c[3] * t * t * t
        };
        let sub = restrict(c, 0.25, 0.75);
        for k in 0..=4 {
            let t = k as f64 / 4.0;
            assert!((eval(&sub, t) - eval(&c, 0.25 + 0.5 * t)).length() < 1e-12);
        }
    }

    #[test]
    fn patch_counts_follow_rispec() {
        assert_eq!(patch_count(7, true, 3, false), Ok(2));
        assert_eq!(patch_count(6, true, 1, true), Ok(6));
        assert_eq!(patch_count(5, false, 1, false), Ok(4));
        assert!(patch_count(6, true, 3, false).is_err());
    }
}
