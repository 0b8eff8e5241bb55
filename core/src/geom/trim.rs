//! Trim curves (`TrimCurve`): closed loops of rational B-spline curves in a NURBS patch's
//! (u, v) parameter space, applying to the `NuPatch`es that follow in the attribute block.
//!
//! Each curve is flattened once into a polyline (a fixed number of points per knot span, so
//! the result depends only on the curve). The kept region is the even-odd interior of all the
//! loops together: a point is kept when a ray from it crosses the loops an odd number of times
//! (nested loops make holes and islands). Trimming is applied per micropolygon when a grid is
//! projected (its centre's parameters decide, like clipping planes), so shared micropolygon edges
//! never open: there is no crack or speckle along the trim, only its micropolygon staircase.
//! A piece whose parameter rectangle lies wholly in the trimmed-away region is culled by its
//! bound.

use super::GeomError;
use super::nurbs;
use serde::{Deserialize, Serialize};

/// Polyline points per knot span of a trim curve.
const POINTS_PER_SPAN: usize = 32;

/// The flattened trim loops of a patch.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrimSet {
    /// Closed polylines in (u, v), one per loop.
    pub loops: Vec<Vec<[f32; 2]>>,
    /// Each loop's bounding rectangle `[umin, vmin, umax, vmax]`.
    pub boxes: Vec<[f32; 4]>,
}

/// The arguments of one `TrimCurve` request.
pub struct TrimArgs<'a> {
    /// Curves per loop.
    pub ncurves: &'a [i32],
    /// Order per curve.
    pub order: &'a [i32],
    /// All knots.
    pub knot: &'a [f32],
    /// Parameter range start per curve.
    pub min: &'a [f32],
    /// Parameter range end per curve.
    pub max: &'a [f32],
    /// Control points per curve.
    pub n: &'a [i32],
    /// Homogeneous u (u·w) per control point.
    pub u: &'a [f32],
    /// Homogeneous v.
    pub v: &'a [f32],
    /// Weights.
    pub w: &'a [f32],
}

impl TrimSet {
    /// Checks and flattens a `TrimCurve`.
    pub fn new(a: &TrimArgs<'_>) -> Result<TrimSet, GeomError> {
        let curves: usize = a.ncurves.iter().map(|&c| c.max(0) as usize).sum();
        if a.ncurves.iter().any(|&c| c < 1) {
            return Err(GeomError::Invalid("TrimCurve: every loop needs at least one curve".into()));
        }
        for (name, len) in [("order", a.order.len()), ("min", a.min.len()), ("max", a.max.len()), ("n", a.n.len())] {
            if len != curves {
                return Err(GeomError::ParamCount { name: format!("TrimCurve {name}"), expected: curves, got: len });
            }
        }
        let points: usize = a.n.iter().map(|&n| n.max(0) as usize).sum();
        for (name, len) in [("u", a.u.len()), ("v", a.v.len()), ("w", a.w.len())] {
            if len != points {
                return Err(GeomError::ParamCount { name: format!("TrimCurve {name}"), expected: points, got: len });
            }
        }
        let knots: usize = a.n.iter().zip(a.order).map(|(&n, &k)| (n.max(0) + k.max(0)) as usize).sum();
        if a.knot.len() != knots {
            return Err(GeomError::ParamCount { name: "TrimCurve knot".into(), expected: knots, got: a.knot.len() });
        }
        let (mut ci, mut pi, mut ki) = (0usize, 0usize, 0usize);
        let mut loops = Vec::with_capacity(a.ncurves.len());
        for &nc in a.ncurves {
            let mut poly: Vec<[f32; 2]> = Vec::new();
            for _ in 0..nc {
                let (order, n) = (a.order[ci], a.n[ci]);
                if !(2..=nurbs::MAX_ORDER).contains(&order) || n < order {
                    return Err(GeomError::Invalid(format!("TrimCurve curve {ci}: order {order} with {n} control points")));
                }
                let (k, n) = (order as usize, n as usize);
                let t: Vec<f64> = a.knot[ki..ki + n + k].iter().map(|&x| f64::from(x)).collect();
                if t.iter().any(|x| !x.is_finite()) || t.windows(2).any(|w| w[1] < w[0]) {
                    return Err(GeomError::Invalid(format!("TrimCurve curve {ci}: knots must be finite and non-decreasing")));
                }
                let pts: Vec<[f64; 3]> = (pi..pi + n).map(|i| [f64::from(a.u[i]), f64::from(a.v[i]), f64::from(a.w[i])]).collect();
                if pts.iter().any(|p| p[2].is_nan() || p[2] <= 0.0 || !p[0].is_finite() || !p[1].is_finite()) {
                    return Err(GeomError::Invalid(format!("TrimCurve curve {ci}: weights must be positive and values finite")));
                }
                let (lo, hi) = (f64::from(a.min[ci].min(a.max[ci])), f64::from(a.max[ci].max(a.min[ci])));
                for s in k - 1..n {
                    let (x0, x1) = (t[s].max(lo), t[s + 1].min(hi));
                    if x1 <= x0 {
                        continue;
                    }
                    for j in 0..=POINTS_PER_SPAN {
                        let x = x0 + (x1 - x0) * j as f64 / POINTS_PER_SPAN as f64;
                        let b = nurbs::basis_at(&t, k - 1, s, x);
                        let mut h = [0.0f64; 3];
                        for (i, bi) in b.iter().enumerate() {
                            let p = pts[s + 1 - k + i];
                            for c in 0..3 {
                                h[c] += bi * p[c];
                            }
                        }
                        if h[2] > 0.0 {
                            poly.push([(h[0] / h[2]) as f32, (h[1] / h[2]) as f32]);
                        }
                    }
                }
                ci += 1;
                pi += n;
                ki += n + k;
            }
            if poly.len() >= 3 {
                loops.push(poly);
            }
        }
        let boxes = loops
            .iter()
            .map(|l| l.iter().fold([f32::INFINITY, f32::INFINITY, f32::NEG_INFINITY, f32::NEG_INFINITY], |b, p| [b[0].min(p[0]), b[1].min(p[1]), b[2].max(p[0]), b[3].max(p[1])]))
            .collect();
        Ok(TrimSet { loops, boxes })
    }

    /// True when (u, v) is in the kept region (even-odd over every loop).
    pub fn keeps(&self, u: f32, v: f32) -> bool {
        let mut inside = false;
        for (poly, b) in self.loops.iter().zip(&self.boxes) {
            if v < b[1] || v > b[3] || u < b[0] {
                continue; // a ray towards -u from here cannot cross this loop
            }
            let mut j = poly.len() - 1;
            for i in 0..poly.len() {
                let (a, c) = (poly[j], poly[i]);
                if (a[1] > v) != (c[1] > v) {
                    let x = a[0] + (v - a[1]) / (c[1] - a[1]) * (c[0] - a[0]);
                    if x < u {
                        inside = !inside;
                    }
                }
                j = i;
            }
        }
        inside
    }

    /// True when the rectangle `[u0, u1] × [v0, v1]` lies wholly in the trimmed-away region
    /// (no loop comes near it and its centre is not kept).
    pub fn removes_rect(&self, u0: f32, u1: f32, v0: f32, v1: f32) -> bool {
        let touches = self.boxes.iter().any(|b| b[0] <= u1 && b[2] >= u0 && b[1] <= v1 && b[3] >= v0);
        !touches && !self.keeps(0.5 * (u0 + u1), 0.5 * (v0 + v1))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The circle of `trim_test.rib`: radius 0.5 about (0.5, 0.5), a rational quadratic.
    fn circle() -> TrimSet {
        let h = std::f32::consts::FRAC_1_SQRT_2;
        let args = TrimArgs {
            ncurves: &[1],
            order: &[3],
            knot: &[0.0, 0.0, 0.0, 0.25, 0.25, 0.5, 0.5, 0.75, 0.75, 1.0, 1.0, 1.0],
            min: &[0.0],
            max: &[1.0],
            n: &[9],
            u: &[0.5, 0.0, 0.0, 0.0, 0.5, h, 1.0, h, 0.5],
            v: &[1.0, h, 0.5, 0.0, 0.0, 0.0, 0.5, h, 1.0],
            w: &[1.0, h, 1.0, h, 1.0, h, 1.0, h, 1.0],
        };
        TrimSet::new(&args).expect("valid")
    }

    #[test]
    fn a_rational_circle_keeps_its_disk() {
        let c = circle();
        for p in &c.loops[0] {
            let r = ((p[0] - 0.5).powi(2) + (p[1] - 0.5).powi(2)).sqrt();
            assert!((r - 0.5).abs() < 1e-5, "on the circle: {r}");
        }
        assert!(c.keeps(0.5, 0.5) && c.keeps(0.8, 0.5));
        assert!(!c.keeps(0.02, 0.02) && !c.keeps(0.98, 0.98));
        assert!(c.removes_rect(1.1, 1.5, 0.0, 1.0));
        assert!(!c.removes_rect(0.0, 0.5, 0.0, 0.5));
    }

    #[test]
    fn nested_loops_make_a_ring() {
        let mut c = circle();
        let inner: Vec<[f32; 2]> = c.loops[0].iter().map(|p| [0.5 + (p[0] - 0.5) * 0.5, 0.5 + (p[1] - 0.5) * 0.5]).collect();
        c.boxes.push([0.375, 0.375, 0.625, 0.625]);
        c.loops.push(inner);
        assert!(!c.keeps(0.5, 0.5), "inside both loops: a hole");
        assert!(c.keeps(0.5, 0.85), "between the loops: kept");
    }

    #[test]
    fn bad_trim_curves_are_reported() {
        let bad = TrimArgs { ncurves: &[1], order: &[3], knot: &[0.0; 5], min: &[0.0], max: &[1.0], n: &[3], u: &[0.0; 3], v: &[0.0; 3], w: &[1.0; 3] };
        assert!(matches!(TrimSet::new(&bad), Err(GeomError::ParamCount { .. })));
        let zero_w = TrimArgs { knot: &[0.0, 0.0, 0.0, 1.0, 1.0, 1.0], w: &[1.0, 0.0, 1.0], ..bad };
        assert!(TrimSet::new(&zero_w).is_err());
    }
}
