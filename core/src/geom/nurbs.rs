//! NURBS patches (`NuPatch`): any order in u and v, rational ("Pw") or not, any valid knot vector,
//! clipped to `umin..umax` × `vmin..vmax`.
//!
//! At build time the surface is cut at its knots into rational Bezier spans (homogeneous control
//! points of degree `order - 1` each way, in camera space) by blossoming, which handles repeated
//! knots and the parameter clipping in one rule. A span is a piece over `[0,1]²` that splits at
//! parametric midpoints like a Bezier patch; evaluation is a homogeneous Bernstein sum, and with
//! positive weights the convex hull of a sub-range's projected control points bounds it.
//! Vertex variables are interpolated bilinearly between span corners (where the surface is
//! evaluated exactly); varying ones bilinearly, uniform ones per span, as RISpec counts them.

use super::primvar::{self, ClassCounts, Lookup, PrimVar};
use super::{BuildCtx, GeomError, ParamRange};
use crate::math::Bound3;
use crate::rib::request::{Class, ParamList};
use glam::{DVec4, Vec3, Vec4};
use serde::{Deserialize, Serialize};

/// Highest order accepted in either direction (RISpec sets none; this bounds work per point).
pub const MAX_ORDER: i32 = 16;

/// One rational Bezier span of a NURBS surface.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Span {
    /// First control point in [`NurbsSet::cps`].
    pub first: u32,
    /// Varying value indices at the span's corners (0,0), (1,0), (0,1), (1,1).
    pub corners: [u32; 4],
    /// Uniform value index.
    pub uniform: u32,
    /// The span's rectangle in the patch's (u, v) knot space: `[u0, v0, u1, v1]`.
    pub rect: [f32; 4],
}

/// The spans of one `NuPatch`, sharing primitive variables.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct NurbsSet {
    /// Order along u (degree + 1).
    pub ku: u32,
    /// Order along v.
    pub kv: u32,
    /// Homogeneous control points, `ku × kv` per span (u fastest), camera space.
    pub cps: Vec<Vec4>,
    /// The spans.
    pub spans: Vec<Span>,
    /// Primitive variables (vertex ones hold four corner values per span).
    pub vars: Vec<PrimVar>,
    /// The trim curves in force when the patch was made.
    pub trim: Option<std::sync::Arc<super::trim::TrimSet>>,
}

/// Checks a knot vector: `n + order` non-decreasing finite values.
fn check_knots(dir: &str, n: i32, order: i32, knots: &[f32]) -> Result<(), GeomError> {
    if !(2..=MAX_ORDER).contains(&order) {
        return Err(GeomError::Invalid(format!("{dir}order {order} (2..={MAX_ORDER})")));
    }
    if n < order {
        return Err(GeomError::Invalid(format!("n{dir} = {n} control points is fewer than the order {order}")));
    }
    let need = (n + order) as usize;
    if knots.len() != need {
        return Err(GeomError::ParamCount { name: format!("{dir}knot"), expected: need, got: knots.len() });
    }
    if let Some(i) = knots.iter().position(|k| !k.is_finite()) {
        return Err(GeomError::Invalid(format!("{dir}knot[{i}] is not finite")));
    }
    if let Some(i) = knots.windows(2).position(|w| w[1] < w[0]) {
        return Err(GeomError::Invalid(format!("{dir}knot decreases at index {}: {} after {}", i + 1, knots[i + 1], knots[i])));
    }
    if knots[(order - 1) as usize] >= knots[n as usize] {
        return Err(GeomError::Invalid(format!("{dir}knot: the parameter range is empty")));
    }
    Ok(())
}

/// The blossom of the B-spline with knots `t` and control values `d` (degree `p`) for the span
/// starting at knot `s`, at arguments `x` (`p` of them).
fn blossom(t: &[f64], d: &[DVec4], p: usize, s: usize, x: &[f64]) -> DVec4 {
    let mut w: Vec<DVec4> = d[s - p..=s].to_vec();
    for (r, &xr) in x.iter().enumerate().take(p) {
        let r = r + 1;
        for j in (r..=p).rev() {
            let i = s - p + j;
            let den = t[i + p + 1 - r] - t[i];
            let a = if den > 0.0 { (xr - t[i]) / den } else { 0.0 };
            w[j] = w[j - 1] * (1.0 - a) + w[j] * a;
        }
    }
    w[p]
}

/// Bezier control values of the span starting at knot `s` restricted to `[a, b]`.
fn bezier_of_span(t: &[f64], d: &[DVec4], p: usize, s: usize, a: f64, b: f64) -> Vec<DVec4> {
    (0..=p)
        .map(|j| {
            let x: Vec<f64> = (0..p).map(|k| if k < p - j { a } else { b }).collect();
            blossom(t, d, p, s, &x)
        })
        .collect()
}

/// The parameter intervals `[a, b]` of the non-empty spans inside `[lo, hi]`, with their knot
/// index and their index among all `n - order + 1` segments.
fn spans_in(t: &[f64], n: usize, order: usize, lo: f64, hi: f64) -> Vec<(usize, usize, f64, f64)> {
    let mut out = Vec::new();
    for seg in 0..=(n - order) {
        let s = seg + order - 1;
        let (a, b) = (t[s].max(lo), t[s + 1].min(hi));
        if b > a {
            out.push((s, seg, a, b));
        }
    }
    out
}

/// Builds a `NuPatch` into a [`NurbsSet`] (`None` when the clipped range is empty).
#[allow(clippy::too_many_arguments)]
pub fn build(
    nu: i32,
    uorder: i32,
    uknot: &[f32],
    umin: f32,
    umax: f32,
    nv: i32,
    vorder: i32,
    vknot: &[f32],
    vmin: f32,
    vmax: f32,
    params: &ParamList,
    ctx: &BuildCtx<'_>,
) -> Result<Option<NurbsSet>, GeomError> {
    check_knots("u", nu, uorder, uknot)?;
    check_knots("v", nv, vorder, vknot)?;
    let (nu, nv, ku, kv) = (nu as usize, nv as usize, uorder as usize, vorder as usize);
    let count = nu * nv;
    let pw: Vec<DVec4> = if let Some(p) = params.floats("Pw") {
        if p.len() != count * 4 {
            return Err(GeomError::ParamCount { name: "Pw".into(), expected: count * 4, got: p.len() });
        }
        primvar::check_finite("Pw", &p)?;
        let pts: Vec<DVec4> = p.chunks_exact(4).map(|c| Vec4::new(c[0], c[1], c[2], c[3]).as_dvec4()).collect();
        if let Some(i) = pts.iter().position(|q| q.w <= 0.0) {
            return Err(GeomError::Invalid(format!("\"Pw\" point {i} has weight {} (weights must be positive)", pts[i].w)));
        }
        pts
    } else {
        primvar::positions(params, count, None)?.into_iter().map(|q| q.as_dvec3().extend(1.0)).collect()
    };
    let tu: Vec<f64> = uknot.iter().map(|&k| f64::from(k)).collect();
    let tv: Vec<f64> = vknot.iter().map(|&k| f64::from(k)).collect();
    let (umin, umax) = (f64::from(umin.min(umax)), f64::from(umax.max(umin)));
    let (vmin, vmax) = (f64::from(vmin.min(vmax)), f64::from(vmax.max(vmin)));
    let uspans = spans_in(&tu, nu, ku, umin, umax);
    let vspans = spans_in(&tv, nv, kv, vmin, vmax);
    let (useg, vseg) = (nu - ku + 1, nv - kv + 1);
    let counts = ClassCounts { uniform: useg * vseg, varying: (useg + 1) * (vseg + 1), vertex: count, facevarying: (useg + 1) * (vseg + 1) };
    let mut vars = primvar::collect_in_object_space(params, &counts)?;
    if uspans.is_empty() || vspans.is_empty() {
        return Ok(None);
    }
    let m = ctx.object_to_camera.as_dmat4();
    let mut cps = Vec::with_capacity(uspans.len() * vspans.len() * ku * kv);
    let mut spans = Vec::new();
    // Rows converted along u once per u-span: rows[r][i] for control row r.
    let mut vertex_corner_params = Vec::new();
    for &(sv, segv, va, vb) in &vspans {
        for &(su, segu, ua, ub) in &uspans {
            // Along u for every control row, then along v for each Bezier column.
            let rows: Vec<Vec<DVec4>> = (0..nv).map(|r| bezier_of_span(&tu, &pw[r * nu..(r + 1) * nu], ku - 1, su, ua, ub)).collect();
            let first = cps.len() as u32;
            let mut patch = vec![DVec4::ZERO; ku * kv];
            for i in 0..ku {
                let column: Vec<DVec4> = rows.iter().map(|row| row[i]).collect();
                for (j, q) in bezier_of_span(&tv, &column, kv - 1, sv, va, vb).into_iter().enumerate() {
                    patch[j * ku + i] = q;
                }
            }
            for q in patch {
                let c = m * q;
                if !c.is_finite() {
                    return Err(GeomError::Invalid("NuPatch control point not finite in camera space".into()));
                }
                // Weights are positive, so only a Perspective in the transform can turn w.
                if c.w <= f64::from(crate::math::MIN_PROJECTIVE_W) {
                    return Err(primvar::behind_perspective_eye());
                }
                cps.push(c.as_vec4());
            }
            let vi = |a: usize, b: usize| ((segv + b) * (useg + 1) + segu + a) as u32;
            spans.push(Span { first, corners: [vi(0, 0), vi(1, 0), vi(0, 1), vi(1, 1)], uniform: (segv * useg + segu) as u32, rect: [ua as f32, va as f32, ub as f32, vb as f32] });
            vertex_corner_params.push([(su, ua, sv, va), (su, ub, sv, va), (su, ua, sv, vb), (su, ub, sv, vb)]);
        }
    }
    // Vertex variables: exact values at span corners (the B-spline basis, rational when "Pw" is
    // given), interpolated bilinearly in between.
    for var in vars.iter_mut().filter(|v| matches!(v.class, Class::Vertex | Class::FaceVertex)) {
        let w = var.width as usize;
        let mut values = Vec::with_capacity(spans.len() * 4 * w);
        for corners in &vertex_corner_params {
            for &(su, u, sv, v) in corners {
                let bu = basis_at(&tu, ku - 1, su, u);
                let bv = basis_at(&tv, kv - 1, sv, v);
                let mut den = 0.0;
                let mut num = vec![0.0f64; w];
                for (j, wv) in bv.iter().enumerate() {
                    for (i, wu) in bu.iter().enumerate() {
                        let k = (sv + 1 - kv + j) * nu + (su + 1 - ku + i);
                        let wt = wu * wv * pw[k].w;
                        den += wt;
                        for (c, x) in num.iter_mut().enumerate() {
                            *x += wt * f64::from(var.values[k * w + c]);
                        }
                    }
                }
                values.extend(num.iter().map(|x| if den > 0.0 { (x / den) as f32 } else { 0.0 }));
            }
        }
        var.values = values;
    }
    primvar::vars_to_camera(params, &mut vars, &ctx.object_to_camera)?;
    Ok(Some(NurbsSet { ku: ku as u32, kv: kv as u32, cps, spans, vars, trim: None }))
}

/// The `p + 1` non-zero B-spline basis values at `x` in the span starting at knot `s`
/// (Cox–de Boor, the triangular scheme).
pub(crate) fn basis_at(t: &[f64], p: usize, s: usize, x: f64) -> Vec<f64> {
    let mut n = vec![0.0; p + 1];
    n[0] = 1.0;
    let (mut left, mut right) = (vec![0.0; p + 1], vec![0.0; p + 1]);
    for j in 1..=p {
        left[j] = x - t[s + 1 - j];
        right[j] = t[s + j] - x;
        let mut saved = 0.0;
        for r in 0..j {
            let den = right[r + 1] + left[j - r];
            let tmp = if den != 0.0 { n[r] / den } else { 0.0 };
            n[r] = saved + right[r + 1] * tmp;
            saved = left[j - r] * tmp;
        }
        n[j] = saved;
    }
    n
}

/// Bernstein values and derivatives of degree `p` at `t` (into the first `p + 1` entries).
#[inline]
fn bernstein(p: usize, t: f32, b: &mut [f32; MAX_ORDER as usize], db: &mut [f32; MAX_ORDER as usize]) {
    // Degree p - 1 values first, for the derivative.
    let mut lower = [0.0f32; MAX_ORDER as usize];
    let s = 1.0 - t;
    b[0] = 1.0;
    for d in 1..=p {
        if d == p {
            lower[..p].copy_from_slice(&b[..p]);
        }
        let mut prev = 0.0;
        for bk in b.iter_mut().take(d) {
            let x = *bk;
            *bk = prev + s * x;
            prev = t * x;
        }
        b[d] = prev;
    }
    if p == 0 {
        db[0] = 0.0;
        return;
    }
    let pf = p as f32;
    for k in 0..=p {
        let a = if k > 0 { lower[k - 1] } else { 0.0 };
        let c = if k < p { lower[k] } else { 0.0 };
        db[k] = pf * (a - c);
    }
}

impl NurbsSet {
    /// Number of spans.
    pub fn len(&self) -> usize {
        self.spans.len()
    }
    /// True when there are none.
    pub fn is_empty(&self) -> bool {
        self.spans.is_empty()
    }
    fn patch(&self, i: usize) -> &[Vec4] {
        let n = (self.ku * self.kv) as usize;
        let f = self.spans[i].first as usize;
        &self.cps[f..f + n]
    }
    /// Where the values of `class` live for span `i`.
    pub fn lookup(&self, i: usize, class: Class) -> Lookup {
        let s = &self.spans[i];
        match class {
            Class::Constant => Lookup::Single(0),
            Class::Uniform => Lookup::Single(s.uniform as usize),
            Class::Varying | Class::FaceVarying => Lookup::Corners(s.corners.map(|c| c as usize)),
            Class::Vertex | Class::FaceVertex => Lookup::Corners([0, 1, 2, 3].map(|k| 4 * i + k)),
        }
    }
    /// Position and derivatives of span `i` at (u, v).
    pub fn eval(&self, i: usize, u: f32, v: f32) -> (Vec3, Vec3, Vec3) {
        let (pu, pv) = (self.ku as usize - 1, self.kv as usize - 1);
        let (mut bu, mut dbu, mut bv, mut dbv) = ([0.0f32; MAX_ORDER as usize], [0.0; MAX_ORDER as usize], [0.0; MAX_ORDER as usize], [0.0; MAX_ORDER as usize]);
        bernstein(pu, u, &mut bu, &mut dbu);
        bernstein(pv, v, &mut bv, &mut dbv);
        let cp = self.patch(i);
        let (mut h, mut hu, mut hv) = (Vec4::ZERO, Vec4::ZERO, Vec4::ZERO);
        for j in 0..=pv {
            let (mut row, mut drow) = (Vec4::ZERO, Vec4::ZERO);
            for k in 0..=pu {
                let q = cp[j * (pu + 1) + k];
                row += q * bu[k];
                drow += q * dbu[k];
            }
            h += row * bv[j];
            hu += drow * bv[j];
            hv += row * dbv[j];
        }
        // Weights are positive, so h.w > 0 up to rounding.
        let w = if h.w > 0.0 { h.w } else { f32::MIN_POSITIVE };
        let p = h.truncate() / w;
        let du = (hu.truncate() - p * hu.w) / w;
        let dv = (hv.truncate() - p * hv.w) / w;
        (p, du, dv)
    }
    /// Fills `p`, `dpdu`, `dpdv` of a grid whose `u`, `v` are set.
    pub fn dice_positions(&self, i: usize, grid: &mut crate::grid::Grid) {
        for k in 0..grid.len() {
            let (p, du, dv) = self.eval(i, grid.u[k], grid.v[k]);
            grid.p[k] = p;
            grid.dpdu[k] = du;
            grid.dpdv[k] = dv;
        }
    }
    /// The (u, v) knot-space parameters of span `i` at piece parameters (s, t).
    #[inline]
    pub fn knot_params(&self, i: usize, s: f32, t: f32) -> (f32, f32) {
        let [u0, v0, u1, v1] = self.spans[i].rect;
        (u0 + (u1 - u0) * s, v0 + (v1 - v0) * t)
    }
    /// Convex-hull bound of span `i` restricted to `r` (weights are positive); empty when the
    /// trim curves remove all of it.
    pub fn bound(&self, i: usize, r: &ParamRange) -> Bound3 {
        if let Some(trim) = &self.trim {
            let (u0, v0) = self.knot_params(i, r.u0, r.v0);
            let (u1, v1) = self.knot_params(i, r.u1, r.v1);
            if trim.removes_rect(u0.min(u1), u0.max(u1), v0.min(v1), v0.max(v1)) {
                return Bound3::EMPTY;
            }
        }
        let (ku, kv) = (self.ku as usize, self.kv as usize);
        let cp = self.patch(i);
        let mut rows = vec![DVec4::ZERO; ku * kv];
        for j in 0..kv {
            let row: Vec<DVec4> = (0..ku).map(|k| cp[j * ku + k].as_dvec4()).collect();
            for (k, q) in restrict(&row, f64::from(r.u0), f64::from(r.u1)).into_iter().enumerate() {
                rows[j * ku + k] = q;
            }
        }
        let mut bound = Bound3::EMPTY;
        for k in 0..ku {
            let col: Vec<DVec4> = (0..kv).map(|j| rows[j * ku + k]).collect();
            for q in restrict(&col, f64::from(r.v0), f64::from(r.v1)) {
                if q.w > 0.0 {
                    bound.extend((q.truncate() / q.w).as_vec3());
                }
            }
        }
        bound
    }
    /// Bound of whole spans `first..first+count`.
    pub fn group_bound(&self, first: usize, count: usize) -> Bound3 {
        let n = (self.ku * self.kv) as usize;
        let (a, b) = (self.spans[first].first as usize, self.spans[first + count - 1].first as usize + n);
        Bound3::from_points(self.cps[a..b].iter().filter(|q| q.w > 0.0).map(|q| q.truncate() / q.w))
    }
    /// Spans `first..first+count` as a standalone set (for the wire).
    pub fn extract(&self, first: u32, count: u32) -> NurbsSet {
        let n = (self.ku * self.kv) as usize;
        let (f, c) = (first as usize, count as usize);
        let mut spans = Vec::with_capacity(c);
        let mut cps = Vec::with_capacity(c * n);
        let mut corner_map: Vec<u32> = Vec::new();
        let mut uniform_map: Vec<u32> = Vec::new();
        let remap = |map: &mut Vec<u32>, x: u32| match map.iter().position(|&y| y == x) {
            Some(i) => i as u32,
            None => {
                map.push(x);
                (map.len() - 1) as u32
            }
        };
        for s in &self.spans[f..f + c] {
            let first = cps.len() as u32;
            cps.extend_from_slice(&self.cps[s.first as usize..s.first as usize + n]);
            let corners = s.corners.map(|x| remap(&mut corner_map, x));
            let uniform = remap(&mut uniform_map, s.uniform);
            spans.push(Span { first, corners, uniform, rect: s.rect });
        }
        let pick = |v: &PrimVar, idx: &[u32]| -> Vec<f32> {
            let w = v.width as usize;
            idx.iter().flat_map(|&i| v.values[i as usize * w..(i as usize + 1) * w].iter().copied()).collect()
        };
        let vars = self
            .vars
            .iter()
            .map(|v| {
                let w = v.width as usize;
                let values = match v.class {
                    Class::Constant => v.values.clone(),
                    Class::Uniform => pick(v, &uniform_map),
                    Class::Varying | Class::FaceVarying => pick(v, &corner_map),
                    Class::Vertex | Class::FaceVertex => v.values[f * 4 * w..(f + c) * 4 * w].to_vec(),
                };
                PrimVar { values, ..v.clone() }
            })
            .collect();
        NurbsSet { ku: self.ku, kv: self.kv, cps, spans, vars, trim: self.trim.clone() }
    }
}

/// Bezier control points of the polynomial (homogeneous) curve `c` restricted to `[a, b]`.
fn restrict(c: &[DVec4], a: f64, b: f64) -> Vec<DVec4> {
    let p = c.len() - 1;
    let blossom = |x: &[f64]| {
        let mut w = c.to_vec();
        for (r, &t) in x.iter().enumerate() {
            for k in 0..p - r {
                w[k] = w[k] * (1.0 - t) + w[k + 1] * t;
            }
        }
        w[0]
    };
    (0..=p)
        .map(|j| {
            let x: Vec<f64> = (0..p).map(|k| if k < p - j { a } else { b }).collect();
            blossom(&x)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// de Boor's algorithm on the whole curve (the reference).
    fn de_boor(t: &[f64], d: &[DVec4], p: usize, x: f64) -> DVec4 {
        let n = d.len();
        let mut s = p;
        while s + 1 < n && t[s + 1] <= x {
            s += 1;
        }
        let mut w: Vec<DVec4> = d[s - p..=s].to_vec();
        for r in 1..=p {
            for j in (r..=p).rev() {
                let i = s - p + j;
                let a = (x - t[i]) / (t[i + p + 1 - r] - t[i]);
                w[j] = w[j - 1] * (1.0 - a) + w[j] * a;
            }
        }
        w[p]
    }

    fn bezier_eval(c: &[DVec4], t: f64) -> DVec4 {
        let mut w = c.to_vec();
        for r in 0..c.len() - 1 {
            for k in 0..c.len() - 1 - r {
                w[k] = w[k] * (1.0 - t) + w[k + 1] * t;
            }
        }
        w[0]
    }

    proptest! {
        /// Every Bezier span from blossoming agrees with de Boor at random knots (repeated
        /// ones included), orders and rational weights.
        #[test]
        fn spans_agree_with_de_boor(order in 2usize..7, extra in 0usize..6, gaps in proptest::collection::vec(0u8..4, 12), ws in proptest::collection::vec(0.2f64..3.0, 12), f in 0.0f64..1.0) {
            let n = order + extra;
            let mut t = vec![0.0; order];
            let mut k = 0.0;
            for gap in gaps.iter().take(n - order) {
                k += f64::from(*gap) * 0.5; // 0 makes a repeated knot
                t.push(k);
            }
            let end = k + 1.0;
            t.extend(std::iter::repeat_n(end, order));
            let d: Vec<DVec4> = (0..n).map(|i| DVec4::new((i as f64 * 1.3).sin(), (i as f64).cos() * 2.0, i as f64, 1.0) * ws[i]).collect();
            let p = order - 1;
            for (s, _, a, b) in spans_in(&t, n, order, 0.0, end) {
                let bez = bezier_of_span(&t, &d, p, s, a, b);
                let x = a + (b - a) * f;
                let (q, r) = (bezier_eval(&bez, f), de_boor(&t, &d, p, x));
                let (q, r) = (q.truncate() / q.w, r.truncate() / r.w);
                prop_assert!((q - r).length() < 1e-9 * (1.0 + r.length()), "{q} vs {r}");
                let basis = basis_at(&t, p, s, x);
                prop_assert!((basis.iter().sum::<f64>() - 1.0).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn knot_vectors_are_checked() {
        assert!(check_knots("u", 4, 4, &[0.0, 0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 1.0]).is_ok());
        assert!(matches!(check_knots("u", 4, 4, &[0.0; 7]), Err(GeomError::ParamCount { .. })));
        let e = check_knots("v", 4, 2, &[0.0, 1.0, 0.5, 2.0, 3.0, 4.0]).expect_err("decreasing");
        assert!(e.to_string().contains("vknot decreases at index 2"), "{e}");
        assert!(check_knots("u", 3, 4, &[0.0; 7]).is_err(), "fewer points than the order");
        assert!(check_knots("u", 4, 4, &[1.0; 8]).is_err(), "empty range");
        assert!(check_knots("u", 4, 1, &[0.0; 5]).is_err(), "order 1");
    }

    #[test]
    fn repeated_interior_knots_make_finite_spans() {
        // Order 3 with a knot of full multiplicity in the middle (a C0 kink) and one of
        // multiplicity 2: zero-length spans are skipped, the rest stay finite.
        let t = [0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 2.0, 2.0, 3.0, 3.0, 3.0];
        let d: Vec<DVec4> = (0..8).map(|i| DVec4::new(i as f64, (i % 2) as f64, 0.0, 1.0)).collect();
        let spans = spans_in(&t, 8, 3, 0.0, 3.0);
        assert_eq!(spans.len(), 3);
        for (s, _, a, b) in spans {
            assert!(bezier_of_span(&t, &d, 2, s, a, b).iter().all(|q| q.is_finite()));
        }
    }

    #[test]
    fn bernstein_derivatives_match_differences() {
        let (mut b, mut db) = ([0.0f32; 16], [0.0f32; 16]);
        let (mut b2, mut db2) = ([0.0f32; 16], [0.0f32; 16]);
        for p in 1..8 {
            bernstein(p, 0.3, &mut b, &mut db);
            bernstein(p, 0.3001, &mut b2, &mut db2);
            assert!((b[..=p].iter().sum::<f32>() - 1.0).abs() < 1e-5);
            for k in 0..=p {
                assert!(((b2[k] - b[k]) / 1e-4 - db[k]).abs() < 2e-2, "degree {p} k {k}");
            }
        }
    }
}
