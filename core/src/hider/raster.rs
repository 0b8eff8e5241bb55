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
    #[inline(always)]
    pub(crate) fn new(a: [f32; 2], b: [f32; 2]) -> Edge {
        // Lexicographic order, spelled out: the tuple comparison goes through partial_cmp and
        // costs several branches more (same result for every input, NaN included).
        let forward = a[0] < b[0] || (a[0] == b[0] && a[1] < b[1]);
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
    /// The edge function at `(x, y)` (the scalar form of [`Kernel::test`]'s arithmetic).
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
    // Always inlined: called twice per sampled micropolygon, and a call costs a tenth of it.
    #[inline(always)]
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
    pub(crate) const EMPTY: Triangle = Triangle { edges: [Edge { ox: 0.0, oy: 0.0, dx: 0.0, dy: 0.0, inclusive: false }; 3], corners: [0, 0, 0] };
    /// The three edge functions at `(x, y)` and whether the point is inside, evaluated without
    /// early exits: inside/outside is unpredictable along a micropolygon's border, so one
    /// branch on the combined result beats three mispredicted ones.
    #[cfg(test)]
    #[inline]
    pub(crate) fn edge_values(&self, x: f32, y: f32) -> ([f32; 3], bool) {
        let e = [self.edges[0].eval(x, y), self.edges[1].eval(x, y), self.edges[2].eval(x, y)];
        let inside = self.edges[0].admits(e[0]) & self.edges[1].admits(e[1]) & self.edges[2].admits(e[2]);
        (e, inside)
    }
    /// Barycentric weights from inside edge values, or None when rounding left nothing usable.
    #[cfg(test)]
    #[inline]
    pub(crate) fn weights(e: [f32; 3]) -> Option<[f32; 3]> {
        let sum = e[0] + e[1] + e[2];
        if sum.is_nan() || sum <= 0.0 || sum.is_infinite() {
            return None;
        }
        let inv = 1.0 / sum;
        Some([e[0] * inv, e[1] * inv, e[2] * inv])
    }
    /// Barycentric weights of `(x, y)` for the triangle's corners, or None when outside (the
    /// blurred hider's one-sample test; the sharp one tests chunks with [`Kernel::test`]).
    #[inline]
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

/// Samples tested together by [`Kernel::test`]: one chunk of a stratum row. Eight covers a
/// one-pixel micropolygon's row at 4×4 samples in one go; the fixed-size loops compile to
/// SIMD arithmetic.
pub(crate) const LANES: usize = 8;
// Lane masks are bits of a u32.
const _: () = assert!(LANES <= 32);

/// A micropolygon's two triangles flattened for the chunked test: per triangle `t` and edge `k`
/// the same edge function values as [`Edge::eval`], and per triangle the depth at its first
/// corner and the differences to the other two (what the per-sample interpolation used).
#[derive(Clone, Copy, Debug)]
pub(crate) struct Kernel {
    ox: [[f32; 3]; 2],
    oy: [[f32; 3]; 2],
    dx: [[f32; 3]; 2],
    dy: [[f32; 3]; 2],
    /// The least edge value that admits a sample ([`admit_threshold`]).
    threshold: [[f32; 3]; 2],
    z0: [f32; 2],
    dz1: [f32; 2],
    dz2: [f32; 2],
}

/// What [`Kernel::test`] found for one chunk of samples.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct Chunk {
    /// Bit `i`: lane `i` is inside a triangle, has usable barycentric weights and its depth is
    /// within near..=far.
    pub(crate) mask: u32,
    /// Bit `i`: lane `i` lies in the second triangle (not the first).
    pub(crate) second: u32,
    /// Interpolated depth per lane.
    pub(crate) z: [f32; LANES],
    /// Barycentric weights of the selected triangle's second and third corners per lane.
    pub(crate) w1: [f32; LANES],
    pub(crate) w2: [f32; LANES],
}

impl Kernel {
    /// Flattens `tris` (as built by [`Triangle::new`], or [`Triangle::EMPTY`]) with the corner
    /// depths `z` of the micropolygon.
    #[inline]
    pub(crate) fn new(tris: &[Triangle; 2], z: [f32; 4]) -> Kernel {
        let mut k = Kernel { ox: [[0.0; 3]; 2], oy: [[0.0; 3]; 2], dx: [[0.0; 3]; 2], dy: [[0.0; 3]; 2], threshold: [[0.0; 3]; 2], z0: [0.0; 2], dz1: [0.0; 2], dz2: [0.0; 2] };
        for (t, tri) in tris.iter().enumerate() {
            for (j, e) in tri.edges.iter().enumerate() {
                (k.ox[t][j], k.oy[t][j], k.dx[t][j], k.dy[t][j], k.threshold[t][j]) = (e.ox, e.oy, e.dx, e.dy, admit_threshold(e.inclusive));
            }
            let c = tri.corners.map(usize::from);
            k.z0[t] = z[c[0]];
            k.dz1[t] = z[c[1]] - z[c[0]];
            k.dz2[t] = z[c[2]] - z[c[0]];
        }
        k
    }
    /// Tests the samples at `(xs[i], ys[i])` against both triangles.
    ///
    /// Bit for bit the scalar test: a sample in the first triangle belongs to it (a bow-tie can
    /// hold it in both), weights are `e_k / Σe` and depth `z0 + w1·(z1−z0) + w2·(z2−z0)` in that
    /// order, so the results do not depend on the chunking. Every lane is computed without
    /// branches; NaN positions (the padding) are never inside.
    #[inline(always)]
    pub(crate) fn test(&self, xs: &[f32; LANES], ys: &[f32; LANES], near: f32, far: f32, out: &mut Chunk) {
        // Written as whole-array steps with the per-edge constants hoisted, and with conditions
        // as 32-bit all-ones masks (what SIMD compares produce, so nothing is repacked between
        // lane widths): each loop is one short run of SIMD instructions.
        let mut e = [[[0.0f32; LANES]; 3]; 2];
        let mut inside = [[u32::MAX; LANES]; 2];
        for t in 0..2 {
            for k in 0..3 {
                let (ox, oy, dx, dy, threshold) = (self.ox[t][k], self.oy[t][k], self.dx[t][k], self.dy[t][k], self.threshold[t][k]);
                let (ek, ik) = (&mut e[t][k], &mut inside[t]);
                for i in 0..LANES {
                    let v = dx * (ys[i] - oy) - dy * (xs[i] - ox);
                    ek[i] = v;
                    ik[i] &= mask(v >= threshold);
                }
            }
        }
        // No lane inside either triangle (a chunk at the corner of the bound, or the padding):
        // nothing to weigh.
        if inside[0].iter().zip(&inside[1]).fold(0u32, |any, (a, b)| any | a | b) == 0 {
            out.mask = 0;
            return;
        }
        let mut hit = 0u32;
        let mut second = 0u32;
        for i in 0..LANES {
            let in0 = inside[0][i];
            // Bitwise select: exactly one of the two values.
            let pick = |a: f32, b: f32| f32::from_bits((a.to_bits() & in0) | (b.to_bits() & !in0));
            let (s0, s1, s2) = (pick(e[0][0][i], e[1][0][i]), pick(e[0][1][i], e[1][1][i]), pick(e[0][2][i], e[1][2][i]));
            let sum = s0 + s1 + s2;
            let inv = 1.0 / sum;
            let (w1, w2) = (s1 * inv, s2 * inv);
            let z = pick(self.z0[0], self.z0[1]) + w1 * pick(self.dz1[0], self.dz1[1]) + w2 * pick(self.dz2[0], self.dz2[1]);
            // Unusable weights when rounding left no positive finite sum; the comparisons
            // are false for NaN.
            let ok = (in0 | inside[1][i]) & mask(sum > 0.0) & mask(sum < f32::INFINITY) & mask(z >= near) & mask(z <= far);
            hit |= ok & (1 << i);
            second |= !in0 & (1 << i);
            out.z[i] = z;
            out.w1[i] = w1;
            out.w2[i] = w2;
        }
        out.mask = hit;
        out.second = second;
    }
}

/// The least edge value an edge admits, so that one comparison `v >= threshold` is
/// [`Edge::admits`]: `v > 0` is `v >= ` the smallest positive (subnormal) f32, since nothing lies
/// between them, and `v > 0 || v == 0` is `v >= 0` (-0 included); NaN fails both. (Rust never
/// sets flush-to-zero, so subnormals compare exactly.)
#[inline]
fn admit_threshold(inclusive: bool) -> f32 {
    if inclusive { 0.0 } else { f32::from_bits(1) }
}

/// All ones when `c` holds, else zero.
#[inline(always)]
fn mask(c: bool) -> u32 {
    0u32.wrapping_sub(u32::from(c))
}

/// The low `lanes` bits set.
#[inline]
pub(crate) fn lane_mask(lanes: usize) -> u32 {
    if lanes >= 32 { u32::MAX } else { (1u32 << lanes) - 1 }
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
    // Truncating casts are floors here (values clamped at 0 first) and avoid libm calls; i32
    // casts and conversions are cheaper than usize ones on x86-64 and give the same values (a
    // larger product saturates, and `min(last)` clamps either way; strata counts fit in i32).
    let mut lo = ((min * s).max(0.0) as i32 as usize).min(last);
    while lo > 0 && lo as i32 as f32 / s >= min {
        lo -= 1;
    }
    let mut hi = ((max * s).max(0.0) as i32 as usize).min(last);
    while hi < last && (hi + 1) as i32 as f32 / s <= max {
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

    /// The scalar test the chunked kernel replaced: first triangle wins, weights from the edge
    /// values, depth interpolated from the first corner.
    fn scalar_hit(tris: &[Triangle; 2], z: [f32; 4], x: f32, y: f32, near: f32, far: f32) -> Option<(bool, f32, f32, f32)> {
        let (e0, in0) = tris[0].edge_values(x, y);
        let (e1, in1) = tris[1].edge_values(x, y);
        let (t, e) = if in0 {
            (0, e0)
        } else if in1 {
            (1, e1)
        } else {
            return None;
        };
        let w = Triangle::weights(e)?;
        let c = tris[t].corners.map(usize::from);
        let z0 = z[c[0]];
        let zz = z0 + w[1] * (z[c[1]] - z0) + w[2] * (z[c[2]] - z0);
        if !(zz >= near && zz <= far) {
            return None;
        }
        Some((t == 1, zz, w[1], w[2]))
    }

    /// A coordinate on a 1/8 lattice (so corners and samples often sit exactly on edges and on
    /// each other), or anywhere.
    fn coord() -> impl Strategy<Value = f32> {
        prop_oneof![(-4i32..28).prop_map(|k| k as f32 / 8.0), -0.5f32..3.5]
    }

    #[test]
    fn one_comparison_with_the_threshold_is_the_fill_rule() {
        let values = [0.0f32, -0.0, f32::from_bits(1), -f32::from_bits(1), f32::from_bits(2), 1e-38, -1e-38, 1.0, -1.0, f32::NAN, f32::INFINITY, f32::NEG_INFINITY];
        for inclusive in [false, true] {
            let e = Edge { ox: 0.0, oy: 0.0, dx: 0.0, dy: 0.0, inclusive };
            for v in values {
                assert_eq!(v >= admit_threshold(inclusive), e.admits(v), "{v:e} inclusive {inclusive}");
            }
        }
    }

    #[test]
    fn lane_masks_cover_the_low_lanes() {
        assert_eq!(lane_mask(0), 0);
        assert_eq!(lane_mask(3), 0b111);
        assert_eq!(lane_mask(LANES), (1 << LANES) - 1);
        assert_eq!(mask(true), u32::MAX);
        assert_eq!(mask(false), 0);
    }

    proptest! {
        /// The chunked kernel gives bit for bit the scalar per-sample result on every lane:
        /// same hits, same triangle, same depth and weights (so images do not change).
        #[test]
        fn kernel_matches_the_scalar_test_bit_for_bit(
            corners in proptest::collection::vec((coord(), coord()), 4),
            depths in proptest::collection::vec(0.5f32..4.0, 4),
            samples in proptest::collection::vec((coord(), coord()), LANES),
            nan_lane in 0usize..(LANES + 4),
        ) {
            let quad: [[f32; 2]; 4] = std::array::from_fn(|k| [corners[k].0, corners[k].1]);
            let z: [f32; 4] = std::array::from_fn(|k| depths[k]);
            let tris = [Triangle::new(&quad, [0, 1, 2]), Triangle::new(&quad, [0, 2, 3])].map(|t| t.unwrap_or(Triangle::EMPTY));
            let mut xs: [f32; LANES] = std::array::from_fn(|i| samples[i].0);
            let ys: [f32; LANES] = std::array::from_fn(|i| samples[i].1);
            if nan_lane < LANES {
                xs[nan_lane] = f32::NAN;
            }
            let (near, far) = (1.0, 3.0);
            let mut chunk = Chunk::default();
            Kernel::new(&tris, z).test(&xs, &ys, near, far, &mut chunk);
            for i in 0..LANES {
                let want = scalar_hit(&tris, z, xs[i], ys[i], near, far);
                prop_assert_eq!(chunk.mask & (1 << i) != 0, want.is_some(), "lane {}", i);
                if let Some((second, zz, w1, w2)) = want {
                    prop_assert_eq!(chunk.second & (1 << i) != 0, second);
                    prop_assert_eq!(chunk.z[i].to_bits(), zz.to_bits());
                    prop_assert_eq!(chunk.w1[i].to_bits(), w1.to_bits());
                    prop_assert_eq!(chunk.w2[i].to_bits(), w2.to_bits());
                }
            }
        }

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
