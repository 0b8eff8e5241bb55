//! Bicubic bases (RISpec §5.4): the named basis matrices, conversion of any basis to Bezier form,
//! and Bernstein weights for fast tensor-product evaluation.
//!
//! Matrices are kept as in RIB: `M[r][c]` is the r-th row as written in a `Basis` call, and the
//! curve through control points `g` is `C(u) = [u³ u² u 1] · M · g`. As a [`Mat4`] they are stored
//! "in RIB order", i.e. `Mat4::from_cols_array(&rib16)`, so `mat.col(r)[c] == M[r][c]`.

use glam::Mat4;

/// A basis matrix in row-major RIB order, in f64 for exact-ish conversions.
pub type Basis = [[f64; 4]; 4];

/// The Bezier basis.
pub const BEZIER: Basis = [[-1.0, 3.0, -3.0, 1.0], [3.0, -6.0, 3.0, 0.0], [-3.0, 3.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]];
/// The uniform cubic B-spline basis.
pub const B_SPLINE: Basis =
    [[-1.0 / 6.0, 3.0 / 6.0, -3.0 / 6.0, 1.0 / 6.0], [3.0 / 6.0, -6.0 / 6.0, 3.0 / 6.0, 0.0], [-3.0 / 6.0, 0.0, 3.0 / 6.0, 0.0], [1.0 / 6.0, 4.0 / 6.0, 1.0 / 6.0, 0.0]];
/// The Catmull-Rom basis.
pub const CATMULL_ROM: Basis = [[-0.5, 1.5, -1.5, 0.5], [1.0, -2.5, 2.0, -0.5], [-0.5, 0.0, 0.5, 0.0], [0.0, 1.0, 0.0, 0.0]];
/// The Hermite basis (control points P0, T0, P1, T1).
pub const HERMITE: Basis = [[2.0, 1.0, -2.0, 1.0], [-3.0, -2.0, 3.0, -1.0], [0.0, 1.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]];
/// The power basis (control values are polynomial coefficients of u³, u², u, 1).
pub const POWER: Basis = [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]];

/// Inverse of [`BEZIER`].
const BEZIER_INV: Basis = [[0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 1.0 / 3.0, 1.0], [0.0, 1.0 / 3.0, 2.0 / 3.0, 1.0], [1.0, 1.0, 1.0, 1.0]];

/// The named RISpec basis as a [`Mat4`] in RIB order with its default step, for the scene builder.
pub fn named(name: &str) -> Option<(Mat4, u32)> {
    let (b, step) = match name {
        "bezier" => (BEZIER, 3),
        "b-spline" | "bspline" => (B_SPLINE, 1),
        "catmull-rom" | "catmullrom" => (CATMULL_ROM, 1),
        "hermite" => (HERMITE, 2),
        "power" => (POWER, 4),
        _ => return None,
    };
    Some((to_mat4(&b), step))
}

/// An explicit `Basis` matrix from its 16 RIB numbers, in the layout [`BuildCtx`] expects.
///
/// [`BuildCtx`]: super::BuildCtx
pub fn from_rib(m: &[f32; 16]) -> Mat4 {
    Mat4::from_cols_array(m)
}

/// A basis as a [`Mat4`] in RIB order.
pub fn to_mat4(b: &Basis) -> Mat4 {
    let mut a = [0.0f32; 16];
    for r in 0..4 {
        for c in 0..4 {
            a[r * 4 + c] = b[r][c] as f32;
        }
    }
    Mat4::from_cols_array(&a)
}

/// A [`Mat4`] in RIB order back to a row-major basis.
pub fn from_mat4(m: &Mat4) -> Basis {
    let a = m.to_cols_array();
    let mut b = [[0.0; 4]; 4];
    for r in 0..4 {
        for c in 0..4 {
            b[r][c] = f64::from(a[r * 4 + c]);
        }
    }
    b
}

/// True when `b` is (numerically) the Bezier basis.
pub fn is_bezier(b: &Basis) -> bool {
    b.iter().flatten().zip(BEZIER.iter().flatten()).all(|(x, y)| (x - y).abs() < 1e-6)
}

/// The matrix `C = Mb⁻¹ · M` mapping a curve's control values in basis `M` to Bezier control
/// values: `bez[k] = Σᵢ C[k][i] · g[i]`.
pub fn to_bezier(m: &Basis) -> Basis {
    let mut c = [[0.0; 4]; 4];
    for k in 0..4 {
        for i in 0..4 {
            c[k][i] = (0..4).map(|r| BEZIER_INV[k][r] * m[r][i]).sum();
        }
    }
    c
}

/// Cubic Bernstein weights and their derivatives at `t`.
#[inline]
pub fn bernstein(t: f32) -> ([f32; 4], [f32; 4]) {
    let s = 1.0 - t;
    let w = [s * s * s, 3.0 * t * s * s, 3.0 * t * t * s, t * t * t];
    let d = [-3.0 * s * s, 3.0 * s * s - 6.0 * t * s, 6.0 * t * s - 3.0 * t * t, 3.0 * t * t];
    (w, d)
}

/// Quadratic Bernstein weights at `t`, for derivatives in hodograph form
/// (`C'(t) = 3 Σ b²ᵢ(t) (Pᵢ₊₁ − Pᵢ)`), which is exactly zero where control points coincide.
#[inline]
pub fn bernstein2(t: f32) -> [f32; 3] {
    let s = 1.0 - t;
    [s * s, 2.0 * t * s, t * t]
}

/// Evaluates the basis functions of `m` at `t` (weights of the four control values).
pub fn basis_weights(m: &Basis, t: f64) -> [f64; 4] {
    let pw = [t * t * t, t * t, t, 1.0];
    let mut w = [0.0; 4];
    for (i, wi) in w.iter_mut().enumerate() {
        *wi = (0..4).map(|r| pw[r] * m[r][i]).sum();
    }
    w
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bezier_converts_to_identity() {
        let c = to_bezier(&BEZIER);
        for (k, row) in c.iter().enumerate() {
            for (i, v) in row.iter().enumerate() {
                assert!((v - if i == k { 1.0 } else { 0.0 }).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn converted_curves_match_direct_basis_evaluation() {
        let g = [0.3, -1.0, 2.5, 0.7];
        for m in [B_SPLINE, CATMULL_ROM, HERMITE, POWER] {
            let c = to_bezier(&m);
            let bez: Vec<f64> = (0..4).map(|k| (0..4).map(|i| c[k][i] * g[i]).sum()).collect();
            for j in 0..=10 {
                let t = j as f64 / 10.0;
                let direct: f64 = basis_weights(&m, t).iter().zip(g).map(|(w, x)| w * x).sum();
                let (w, _) = bernstein(t as f32);
                let via: f64 = w.iter().zip(&bez).map(|(w, x)| f64::from(*w) * x).sum();
                assert!((direct - via).abs() < 1e-5, "{direct} vs {via}");
            }
        }
    }

    #[test]
    fn named_bases_round_trip_through_mat4() {
        let (m, step) = named("catmull-rom").expect("known basis");
        assert_eq!(step, 1);
        assert_eq!(from_mat4(&m)[1][1], -2.5);
        assert!(named("nurbs").is_none());
        assert!(is_bezier(&from_mat4(&named("bezier").expect("bezier").0)));
    }

    #[test]
    fn bernstein_weights_sum_to_one_and_derivatives_to_zero() {
        for j in 0..=8 {
            let (w, d) = bernstein(j as f32 / 8.0);
            assert!((w.iter().sum::<f32>() - 1.0).abs() < 1e-6);
            assert!(d.iter().sum::<f32>().abs() < 1e-5);
        }
    }
}
