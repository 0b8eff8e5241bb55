//! Point-in-micropolygon tests: exactly antisymmetric edge functions with a top-left fill rule,
//! and the range of strata a bounding box can touch.

/// One directed triangle edge as an edge function `E(p) = d × (p - o)`.
///
/// The function is evaluated from the edge's endpoints in a canonical (lexicographic) order and
/// then negated if the edge runs the other way. Negation is exact in IEEE arithmetic, so the two
/// triangles sharing an edge see exactly opposite values at every sample: with the fill rule
/// below, a sample on the shared edge lands in exactly one of them.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Edge {
    ox: f32,
    oy: f32,
    dx: f32,
    dy: f32,
    /// Samples exactly on the edge belong to this side (the "top-left" rule).
    inclusive: bool,
}

impl Edge {
    #[inline]
    pub(crate) fn new(a: [f32; 2], b: [f32; 2]) -> Edge {
        let forward = (a[0], a[1]) < (b[0], b[1]);
        let (p, q) = if forward { (a, b) } else { (b, a) };
        let (mut dx, mut dy) = (q[0] - p[0], q[1] - p[1]);
        if !forward {
            dx = -dx;
            dy = -dy;
        }
        // Exactly one of d and -d satisfies this when d ≠ 0; a zero-length edge includes nothing.
        // With y down and interiors on the positive side, this admits left and top edges, which
        // matches pixels owning `[p, p+1)`.
        let inclusive = dy < 0.0 || (dy == 0.0 && dx > 0.0);
        Edge { ox: p[0], oy: p[1], dx, dy, inclusive }
    }
    #[inline]
    pub(crate) fn eval(&self, x: f32, y: f32) -> f32 {
        self.dx * (y - self.oy) - self.dy * (x - self.ox)
    }
    #[inline]
    pub(crate) fn admits(&self, e: f32) -> bool {
        (e > 0.0) | ((e == 0.0) & self.inclusive)
    }
}

/// A triangle of a micropolygon, oriented so that its interior has positive edge functions.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Triangle {
    /// Edge `k` is opposite vertex `k`.
    edges: [Edge; 3],
    /// Which of the micropolygon's four corners the vertices are.
    pub(crate) corners: [u8; 3],
}

impl Triangle {
    /// The triangle of corners `c` of `quad`, or None when it has no area (it can hold no sample).
    #[inline]
    pub(crate) fn new(quad: &[[f32; 2]; 4], c: [u8; 3]) -> Option<Triangle> {
        let v = |k: u8| quad[k as usize];
        let (a, b, cc) = (v(c[0]), v(c[1]), v(c[2]));
        let area2 = (b[0] - a[0]) * (cc[1] - a[1]) - (b[1] - a[1]) * (cc[0] - a[0]);
        // Zero and NaN areas fall through to the rejection.
        let corners = if area2 > 0.0 {
            c
        } else if area2 < 0.0 {
            [c[0], c[2], c[1]]
        } else {
            return None;
        };
        let (a, b, cc) = (v(corners[0]), v(corners[1]), v(corners[2]));
        Some(Triangle { edges: [Edge::new(b, cc), Edge::new(cc, a), Edge::new(a, b)], corners })
    }
    /// A triangle that holds no point (stands in for a degenerate one without branching).
    pub(crate) const EMPTY: Triangle = Triangle {
        edges: [Edge { ox: 0.0, oy: 0.0, dx: 0.0, dy: 0.0, inclusive: false }; 3],
        corners: [0, 0, 0],
    };
    /// The three edge functions at `(x, y)` and whether the point is inside, evaluated without
    /// early exits: inside/outside is unpredictable along a micropolygon's border, so one
    /// branch on the combined result beats three mispredicted ones.
    #[inline]
    pub(crate) fn edge_values(&self, x: f32, y: f32) -> ([f32; 3], bool) {
        let e = [self.edges[0].eval(x, y), self.edges[1].eval(x, y), self.edges[2].eval(x, y)];
        let inside = self.edges[0].admits(e[0]) & self.edges[1].admits(e[1]) & self.edges[2].admits(e[2]);
        (e, inside)
    }
    /// Barycentric weights from inside edge values, or None when rounding left nothing usable.
    #[inline]
    pub(crate) fn weights(e: [f32; 3]) -> Option<[f32; 3]> {
        let sum = e[0] + e[1] + e[2];
        if sum.is_nan() || sum <= 0.0 || sum.is_infinite() {
            return None;
        }
        let inv = 1.0 / sum;
        Some([e[0] * inv, e[1] * inv, e[2] * inv])
    }
    /// Barycentric weights of `(x, y)` for the triangle's corners, or None when outside.
    #[cfg(test)]
    pub(crate) fn barycentric(&self, x: f32, y: f32) -> Option<[f32; 3]> {
        let e0 = self.edges[0].eval(x, y);
        if !self.edges[0].admits(e0) {
            return None;
        }
        let e1 = self.edges[1].eval(x, y);
        if !self.edges[1].admits(e1) {
            return None;
        }
        let e2 = self.edges[2].eval(x, y);
        if !self.edges[2].admits(e2) {
            return None;
        }
        let sum = e0 + e1 + e2;
        // Rounding in a sliver can leave every edge function at zero: no usable weights.
        if sum.is_nan() || sum <= 0.0 || sum.is_infinite() {
            return None;
        }
        let inv = 1.0 / sum;
        Some([e0 * inv, e1 * inv, e2 * inv])
    }
}

/// Inclusive range of strata (along one axis, `n` strata of size `1/s` starting at 0) whose
/// closed extent can hold a sample inside `[min, max]`.
///
/// Sample positions are computed as `(k + j) / s` with `j` in `[0, 1)`; correctly rounded
/// arithmetic keeps them within `[fl(k/s), fl((k+1)/s)]`, and the range is widened by exactly
/// those rounded bounds so that no sample is ever missed (at most one extra stratum per side).
#[inline]
pub(crate) fn strata_range(min: f32, max: f32, s: f32, n: usize) -> Option<(usize, usize)> {
    let ordered = matches!(min.partial_cmp(&max), Some(std::cmp::Ordering::Less | std::cmp::Ordering::Equal));
    if n == 0 || !ordered || max < 0.0 || min > n as f32 / s {
        return None;
    }
    let last = n - 1;
    // Truncating casts are floors here (values clamped at 0 first) and avoid libm calls.
    let mut lo = ((min * s).max(0.0) as usize).min(last);
    while lo > 0 && lo as f32 / s >= min {
        lo -= 1;
    }
    let mut hi = ((max * s).max(0.0) as usize).min(last);
    while hi < last && (hi + 1) as f32 / s <= max {
        hi += 1;
    }
    (lo <= hi).then_some((lo, hi))
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn reversed_edges_are_exact_negatives_and_split_the_boundary() {
        let a = [0.3f32, 0.7];
        let b = [5.1f32, -2.9];
        let (f, r) = (Edge::new(a, b), Edge::new(b, a));
        for &(x, y) in &[(0.1f32, 0.2f32), (2.7, -1.1), (10.0, 3.0)] {
            assert_eq!(f.eval(x, y), -r.eval(x, y));
        }
        assert_ne!(f.inclusive, r.inclusive);
        let h = (Edge::new([0.0, 1.0], [2.0, 1.0]), Edge::new([2.0, 1.0], [0.0, 1.0]));
        assert_ne!(h.0.inclusive, h.1.inclusive);
    }

    #[test]
    fn degenerate_triangles_are_rejected() {
        let q = [[0.0, 0.0], [1.0, 1.0], [2.0, 2.0], [0.0, 0.0]];
        assert!(Triangle::new(&q, [0, 1, 2]).is_none());
        assert!(Triangle::new(&q, [0, 2, 3]).is_none());
        let nan = [[f32::NAN, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]];
        assert!(Triangle::new(&nan, [0, 1, 2]).is_none());
    }

    #[test]
    fn orientation_does_not_matter() {
        let q = [[0.0, 0.0], [4.0, 0.0], [4.0, 4.0], [0.0, 4.0]];
        let t = Triangle::new(&q, [0, 1, 2]).expect("area");
        let u = Triangle::new(&q, [0, 2, 1]).expect("area");
        let w = t.barycentric(3.0, 1.0).expect("inside");
        assert!((w.iter().sum::<f32>() - 1.0).abs() < 1e-6);
        assert!(u.barycentric(3.0, 1.0).is_some());
        assert!(t.barycentric(1.0, 3.0).is_none());
    }

    #[test]
    fn strata_range_handles_edges_of_the_region() {
        assert_eq!(strata_range(0.3, 0.6, 4.0, 8), Some((1, 2)));
        // Exactly on a stratum boundary: the stratum below may hold a sample at its top.
        assert_eq!(strata_range(0.25, 0.5, 4.0, 8), Some((0, 2)));
        assert_eq!(strata_range(-3.0, -1.0, 4.0, 8), None);
        assert_eq!(strata_range(2.5, 9.0, 4.0, 8), None);
        assert_eq!(strata_range(-1.0, 9.0, 4.0, 8), Some((0, 7)));
        assert_eq!(strata_range(f32::NAN, 1.0, 4.0, 8), None);
    }

    proptest! {
        #[test]
        fn strata_range_never_misses_a_sample(
            min in -2.0f32..20.0, len in 0.0f32..3.0, k in 0usize..64, j in 0.0f32..1.0, s in 1u32..65,
        ) {
            let n = 64usize;
            let sf = s as f32;
            let k = k.min(n - 1);
            let pos = (k as f32 + j) / sf;
            let max = min + len;
            if pos >= min && pos <= max {
                let (lo, hi) = strata_range(min, max, sf, n).expect("non-empty");
                prop_assert!(lo <= k && k <= hi);
            }
        }
    }
}
