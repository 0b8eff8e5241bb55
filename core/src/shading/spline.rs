//! The shading language's `spline([basis,] t, v0, v1, …)` and its array form, for floats and
//! triples alike.
//!
//! A spline over `n` control values is a chain of cubic segments, each a 4-value window
//! `v[s·step .. s·step + 4]` weighted by the basis matrix (the RiBasis matrices; rows are the
//! coefficients of t³, t², t, 1), with `(n − 4) / step + 1` segments (integer division; values
//! that do not complete a segment are ignored). `t` in [0, 1] is spread evenly over the segments:
//! `u = t · segments`, segment `min(floor(u), segments − 1)`, local parameter `u − segment`.
//!
//! | basis           | step | passes through                                   |
//! |-----------------|------|--------------------------------------------------|
//! | `"catmull-rom"` | 1    | `v1` at t = 0, every interior value, `v[n−2]` at t = 1 (`v0` and `v[n−1]` only shape the ends) |
//! | `"bezier"`      | 3    | `v0`, `v3`, `v6`, …, `v[n−1]` (use `n = 3k + 1`)  |
//! | `"bspline"`     | 1    | none in general (approximating, C2)              |
//! | `"hermite"`     | 2    | values come as (point, tangent) pairs: `p0 r0 p1 r1 …`; passes through each `p` |
//! | `"power"`       | 4    | each window is the polynomial coefficients `t³ t² t 1` |
//! | `"linear"`      | 1    | `v1 … v[n−2]`, straight between them; `v0`, `v[n−1]` are unused, as in Aqsis and RISpec's knot convention |
//! | `"constant"`    | 1    | holds `v[k]` on each linear segment's span, `v[n−2]` at t = 1 (PRMan has this basis; its exact knot convention is not documented, this one matches "linear") |
//!
//! The default (no basis given) is catmull-rom. Names are matched case-insensitively, and
//! `"b-spline"` and `"catmullrom"` are accepted as spellings of `"bspline"` and `"catmull-rom"`.
//!
//! # Edge cases (all defined, none panic)
//!
//! - `t` is clamped to [0, 1]; NaN counts as 0. So catmull-rom gives `v1` for t ≤ 0 and `v[n−2]`
//!   for t ≥ 1, as RISpec says; every other basis gives its own curve's end. (Aqsis returns
//!   `v1` / `v[n−2]` outside (0, 1) whatever the basis, which is wrong for bezier, bspline and
//!   the rest.)
//! - Fewer than 4 values (RISpec requires at least 4, so the compiler should normally reject
//!   this): whatever the basis, the result is piecewise linear through all the given values
//!   (`v0` at t = 0, the last at t = 1), so one value gives that constant. No values give 0.
//! - Only `min(width, out.len())` channels are written; trailing values that do not fill a
//!   `width`-wide entry are ignored; `width` 0 writes nothing.

/// A spline basis the shading language's `spline` accepts.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub enum SplineBasis {
    /// Catmull-Rom, the default: interpolates the interior values.
    #[default]
    CatmullRom,
    /// Bézier: step 3, interpolates every third value.
    Bezier,
    /// Uniform cubic B-spline: approximating, step 1.
    BSpline,
    /// Hermite: (point, tangent) pairs, step 2.
    Hermite,
    /// Power basis: each group of 4 is the coefficients of t³, t², t, 1.
    Power,
    /// Piecewise linear between `v1` and `v[n−2]`.
    Linear,
    /// Piecewise constant over the linear basis's segments.
    Constant,
}

// Rows: coefficients of t^3, t^2, t, 1; columns: the four window values (RiBasis layout).
const CATMULL_ROM: [[f32; 4]; 4] = [[-0.5, 1.5, -1.5, 0.5], [1.0, -2.5, 2.0, -0.5], [-0.5, 0.0, 0.5, 0.0], [0.0, 1.0, 0.0, 0.0]];
const BEZIER: [[f32; 4]; 4] = [[-1.0, 3.0, -3.0, 1.0], [3.0, -6.0, 3.0, 0.0], [-3.0, 3.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]];
const BSPLINE: [[f32; 4]; 4] = [[-1.0 / 6.0, 0.5, -0.5, 1.0 / 6.0], [0.5, -1.0, 0.5, 0.0], [-0.5, 0.0, 0.5, 0.0], [1.0 / 6.0, 2.0 / 3.0, 1.0 / 6.0, 0.0]];
const HERMITE: [[f32; 4]; 4] = [[2.0, 1.0, -2.0, 1.0], [-3.0, -2.0, 3.0, -1.0], [0.0, 1.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]];
const POWER: [[f32; 4]; 4] = [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]];
const LINEAR: [[f32; 4]; 4] = [[0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0], [0.0, -1.0, 1.0, 0.0], [0.0, 1.0, 0.0, 0.0]];

impl SplineBasis {
    /// The basis a shader names (case-insensitive); `None` for an unknown name.
    pub fn parse(name: &str) -> Option<SplineBasis> {
        const NAMES: [(&str, SplineBasis); 9] = [
            ("catmull-rom", SplineBasis::CatmullRom),
            ("catmullrom", SplineBasis::CatmullRom),
            ("bezier", SplineBasis::Bezier),
            ("bspline", SplineBasis::BSpline),
            ("b-spline", SplineBasis::BSpline),
            ("hermite", SplineBasis::Hermite),
            ("power", SplineBasis::Power),
            ("linear", SplineBasis::Linear),
            ("constant", SplineBasis::Constant),
        ];
        NAMES.iter().find(|(n, _)| n.eq_ignore_ascii_case(name)).map(|&(_, b)| b)
    }

    /// How many values one segment advances over the previous one.
    #[inline]
    pub fn step(self) -> usize {
        match self {
            SplineBasis::Bezier => 3,
            SplineBasis::Hermite => 2,
            SplineBasis::Power => 4,
            _ => 1,
        }
    }

    /// The number of segments `n` values make: `(n − 4) / step + 1`, and 1 for fewer than 4.
    #[inline]
    pub fn segments(self, n: usize) -> usize {
        if n < 4 { 1 } else { (n - 4) / self.step() + 1 }
    }

    /// The weights of the four window values at local parameter `f` in [0, 1].
    #[inline(always)]
    fn weights(self, f: f32) -> [f32; 4] {
        let m = match self {
            SplineBasis::CatmullRom => &CATMULL_ROM,
            SplineBasis::Bezier => &BEZIER,
            SplineBasis::BSpline => &BSPLINE,
            SplineBasis::Hermite => &HERMITE,
            SplineBasis::Power => &POWER,
            SplineBasis::Linear => &LINEAR,
            // Holds the window's second value; the segment end (only reached at t = 1) takes
            // the third so that t = 1 gives v[n-2] as for linear.
            SplineBasis::Constant => return if f < 1.0 { [0.0, 1.0, 0.0, 0.0] } else { [0.0, 0.0, 1.0, 0.0] },
        };
        // Horner per column: at f = 0 and f = 1 this is exact for these matrices, so
        // interpolated values come back bit for bit.
        std::array::from_fn(|j| ((m[0][j] * f + m[1][j]) * f + m[2][j]) * f + m[3][j])
    }
}

/// `spline(basis, t, v0, v1, …)` over values `width` floats wide (1 for float, 3 for colour,
/// point or vector), laid out value after value in `values`; writes the result to
/// `out[..width]`. See the module doc for the segment layout and the edge cases.
#[inline]
pub fn spline(basis: SplineBasis, t: f32, values: &[f32], width: usize, out: &mut [f32]) {
    let w = width.min(out.len());
    let n = values.len().checked_div(width).unwrap_or(0);
    if n == 0 {
        out[..w].fill(0.0);
        return;
    }
    // NaN fails the comparison and becomes 0.
    let t = if t > 0.0 { t.min(1.0) } else { 0.0 };
    if n < 4 {
        // Too few for a cubic window: straight lines through what there is.
        let u = t * (n - 1) as f32;
        let i = (u as usize).min(n.saturating_sub(2));
        let f = u - i as f32;
        let j = (i + 1).min(n - 1);
        for (c, o) in out[..w].iter_mut().enumerate() {
            let (a, b) = (values[i * width + c], values[j * width + c]);
            *o = a + f * (b - a);
        }
        return;
    }
    let segs = basis.segments(n);
    let u = t * segs as f32;
    // u is in [0, segs]; the cast cannot wrap, and t = 1 lands at the end of the last segment.
    let seg = (u as usize).min(segs - 1);
    let f = u - seg as f32;
    let wt = basis.weights(f);
    let first = seg * basis.step();
    // segments() keeps first + 3 <= n - 1; the min is a guard only.
    let idx = |j: usize| (first + j).min(n - 1) * width;
    let rows = [idx(0), idx(1), idx(2), idx(3)];
    for (c, o) in out[..w].iter_mut().enumerate() {
        *o = wt[0] * values[rows[0] + c] + wt[1] * values[rows[1] + c] + wt[2] * values[rows[2] + c] + wt[3] * values[rows[3] + c];
    }
}

/// [`spline`] for float values.
#[inline]
pub fn spline1(basis: SplineBasis, t: f32, values: &[f32]) -> f32 {
    let mut out = [0.0];
    spline(basis, t, values, 1, &mut out);
    out[0]
}

/// [`spline`] for triples (colours, points, vectors).
#[inline]
pub fn spline3(basis: SplineBasis, t: f32, values: &[[f32; 3]]) -> [f32; 3] {
    let mut out = [0.0; 3];
    spline(basis, t, values.as_flattened(), 3, &mut out);
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const ALL: [SplineBasis; 7] =
        [SplineBasis::CatmullRom, SplineBasis::Bezier, SplineBasis::BSpline, SplineBasis::Hermite, SplineBasis::Power, SplineBasis::Linear, SplineBasis::Constant];

    #[test]
    fn names_parse() {
        assert_eq!(SplineBasis::parse("catmull-rom"), Some(SplineBasis::CatmullRom));
        assert_eq!(SplineBasis::parse("Bezier"), Some(SplineBasis::Bezier));
        assert_eq!(SplineBasis::parse("b-spline"), Some(SplineBasis::BSpline));
        assert_eq!(SplineBasis::parse("BSPLINE"), Some(SplineBasis::BSpline));
        assert_eq!(SplineBasis::parse("hermite"), Some(SplineBasis::Hermite));
        assert_eq!(SplineBasis::parse("power"), Some(SplineBasis::Power));
        assert_eq!(SplineBasis::parse("linear"), Some(SplineBasis::Linear));
        assert_eq!(SplineBasis::parse("constant"), Some(SplineBasis::Constant));
        assert_eq!(SplineBasis::parse("cubic"), None);
        assert_eq!(SplineBasis::default(), SplineBasis::CatmullRom);
    }

    #[test]
    fn segment_counts() {
        assert_eq!(SplineBasis::CatmullRom.segments(4), 1);
        assert_eq!(SplineBasis::CatmullRom.segments(7), 4);
        assert_eq!(SplineBasis::Bezier.segments(7), 2);
        assert_eq!(SplineBasis::Bezier.segments(9), 2);
        assert_eq!(SplineBasis::Hermite.segments(6), 2);
        assert_eq!(SplineBasis::Power.segments(8), 2);
        assert_eq!(SplineBasis::Linear.segments(2), 1);
    }

    #[test]
    fn catmull_rom_interpolates_the_interior_values() {
        let v = [9.0, 1.0, 4.0, -2.0, 3.5, 7.0, -5.0];
        let b = SplineBasis::CatmullRom;
        assert_eq!(spline1(b, 0.0, &v), 1.0);
        assert_eq!(spline1(b, 1.0, &v), 7.0);
        assert_eq!(spline1(b, -3.0, &v), 1.0);
        assert_eq!(spline1(b, 2.0, &v), 7.0);
        for (k, &want) in v[1..6].iter().enumerate() {
            let got = spline1(b, k as f32 / 4.0, &v);
            assert!((got - want).abs() < 1e-5, "knot {k}: {got} vs {want}");
        }
        // Between knots it is the usual Catmull-Rom midpoint (-v0 + 9v1 + 9v2 - v3) / 16.
        let mid = spline1(b, 0.125, &v);
        assert!((mid - (-9.0 + 9.0 + 36.0 + 2.0) / 16.0).abs() < 1e-5, "{mid}");
    }

    #[test]
    fn linear_basis_is_straight_between_the_interior_values() {
        let v = [100.0, 0.0, 2.0, 10.0, -100.0];
        let b = SplineBasis::Linear;
        assert_eq!(spline1(b, 0.0, &v), 0.0);
        assert_eq!(spline1(b, 0.25, &v), 1.0);
        assert_eq!(spline1(b, 0.5, &v), 2.0);
        assert_eq!(spline1(b, 0.75, &v), 6.0);
        assert_eq!(spline1(b, 1.0, &v), 10.0);
    }

    #[test]
    fn constant_basis_holds_values() {
        let v = [100.0, 0.0, 2.0, 10.0, -100.0];
        let b = SplineBasis::Constant;
        assert_eq!(spline1(b, 0.0, &v), 0.0);
        assert_eq!(spline1(b, 0.49, &v), 0.0);
        assert_eq!(spline1(b, 0.5, &v), 2.0);
        assert_eq!(spline1(b, 0.99, &v), 2.0);
        assert_eq!(spline1(b, 1.0, &v), 10.0);
    }

    #[test]
    fn bezier_hits_its_end_and_joint_values() {
        let v = [1.0, 5.0, -3.0, 2.0, 8.0, 0.0, 4.0];
        let b = SplineBasis::Bezier;
        assert_eq!(spline1(b, 0.0, &v), 1.0);
        assert_eq!(spline1(b, 0.5, &v), 2.0);
        assert_eq!(spline1(b, 1.0, &v), 4.0);
        // Midpoint of the first segment: (v0 + 3v1 + 3v2 + v3) / 8.
        let m = spline1(b, 0.25, &v);
        assert!((m - (1.0 + 15.0 - 9.0 + 2.0) / 8.0).abs() < 1e-6, "{m}");
    }

    #[test]
    fn hermite_uses_point_tangent_pairs() {
        // p0 = 0, r0 = 0, p1 = 1, r1 = 0: smoothstep-shaped.
        let v = [0.0, 0.0, 1.0, 0.0];
        let b = SplineBasis::Hermite;
        assert_eq!(spline1(b, 0.0, &v), 0.0);
        assert_eq!(spline1(b, 1.0, &v), 1.0);
        assert!((spline1(b, 0.5, &v) - 0.5).abs() < 1e-6);
        assert!((spline1(b, 0.25, &v) - 0.15625).abs() < 1e-6);
    }

    #[test]
    fn bspline_and_power_values() {
        let v = [0.0, 6.0, 12.0, 6.0];
        // B-spline at t = 0: (v0 + 4v1 + v2) / 6.
        assert!((spline1(SplineBasis::BSpline, 0.0, &v) - 6.0).abs() < 1e-5);
        // Power: 1 t^3 + 2 t^2 + 3 t + 4 at t = 0.5.
        let p = [1.0, 2.0, 3.0, 4.0];
        assert_eq!(spline1(SplineBasis::Power, 0.5, &p), 0.125 + 0.5 + 1.5 + 4.0);
    }

    #[test]
    fn triples_are_splined_per_channel() {
        let v = [[0.0, 10.0, 5.0], [1.0, 20.0, 5.0], [2.0, 30.0, 5.0], [3.0, 40.0, 5.0]];
        let r = spline3(SplineBasis::CatmullRom, 0.5, &v);
        assert!((r[0] - 1.5).abs() < 1e-6 && (r[1] - 25.0).abs() < 1e-5 && r[2] == 5.0, "{r:?}");
        // Width 3 over a flat slice with a stray trailing float: the stray is ignored.
        let mut flat: Vec<f32> = v.as_flattened().to_vec();
        flat.push(99.0);
        let mut out = [0.0; 3];
        spline(SplineBasis::CatmullRom, 1.0, &flat, 3, &mut out);
        assert_eq!(out, [2.0, 30.0, 5.0]);
    }

    #[test]
    fn too_few_values_are_joined_by_straight_lines() {
        for b in ALL {
            assert_eq!(spline1(b, 0.3, &[]), 0.0);
            assert_eq!(spline1(b, 0.3, &[7.0]), 7.0, "{b:?}");
            assert_eq!(spline1(b, 0.25, &[1.0, 3.0]), 1.5, "{b:?}");
            assert_eq!(spline1(b, 0.75, &[1.0, 3.0, -1.0]), 1.0, "{b:?}");
            assert_eq!(spline1(b, 1.0, &[1.0, 3.0, -1.0]), -1.0, "{b:?}");
            assert_eq!(spline1(b, f32::NAN, &[1.0, 3.0, -1.0]), 1.0, "{b:?}");
        }
        let mut out = [5.0; 3];
        spline(SplineBasis::Linear, 0.5, &[1.0, 2.0, 3.0], 0, &mut out);
        assert_eq!(out, [5.0; 3]);
        // A short output buffer gets only what fits.
        let mut short = [0.0; 2];
        spline(SplineBasis::Linear, 0.5, &[1.0; 12], 3, &mut short);
        assert_eq!(short, [1.0, 1.0]);
    }

    #[test]
    fn non_finite_t_is_clamped() {
        let v = [9.0, 1.0, 4.0, -2.0, 3.5];
        for b in ALL {
            assert_eq!(spline1(b, f32::NAN, &v), spline1(b, 0.0, &v), "{b:?}");
            assert_eq!(spline1(b, f32::INFINITY, &v), spline1(b, 1.0, &v), "{b:?}");
            assert_eq!(spline1(b, f32::NEG_INFINITY, &v), spline1(b, 0.0, &v), "{b:?}");
        }
    }

    proptest! {
        #[test]
        fn splines_are_continuous_and_bounded(
            v in prop::collection::vec(-10.0f32..10.0, 1..20), t in -0.5f32..1.5,
            bi in 0usize..7,
        ) {
            let b = ALL[bi];
            let a = spline1(b, t, &v);
            prop_assert!(a.is_finite());
            // Catmull-Rom can overshoot the hull, but only by a bounded factor.
            prop_assert!(a.abs() <= 40.0, "{a}");
            if b != SplineBasis::Constant {
                let c = spline1(b, t + 1e-4, &v);
                prop_assert!((a - c).abs() < 0.1, "{b:?}: {a} vs {c}");
            }
        }

        #[test]
        fn linear_stays_within_its_values(
            v in prop::collection::vec(-10.0f32..10.0, 4..20), t in 0.0f32..=1.0,
        ) {
            let a = spline1(SplineBasis::Linear, t, &v);
            let inner = &v[1..v.len() - 1];
            let lo = inner.iter().copied().fold(f32::INFINITY, f32::min);
            let hi = inner.iter().copied().fold(f32::NEG_INFINITY, f32::max);
            prop_assert!(a >= lo - 1e-4 && a <= hi + 1e-4, "{a} not in [{lo}, {hi}]");
        }
    }
}
