//! Small geometric helpers shared by every stage: axis-aligned bounds in camera and raster space.

use glam::{Mat4, Vec2, Vec3};
use serde::{Deserialize, Serialize};

/// True when `m` divides by w: a `Perspective` in the transform stack, or a `ConcatTransform` /
/// `Transform` whose last row is not (0 0 0 1). Every other matrix is affine, and maps points
/// exactly as it always did.
pub fn is_projective(m: &Mat4) -> bool {
    m.row(3) != glam::Vec4::W
}

/// Smallest w (of a point mapped by a projective matrix) that counts as in front of that
/// projection's eye plane: a smaller one would divide to an unbounded or mirrored point.
pub const MIN_PROJECTIVE_W: f32 = 1e-6;

/// The homogeneous w of `p` under `m` (1 for an affine `m`).
pub fn homogeneous_w(m: &Mat4, p: Vec3) -> f32 {
    m.row(3).dot(p.extend(1.0))
}

/// `p` mapped by `m`, divided by w when `m` is projective (bit-identical to
/// `transform_point3` for an affine `m`).
pub fn map_point(m: &Mat4, p: Vec3) -> Vec3 {
    if is_projective(m) { m.project_point3(p) } else { m.transform_point3(p) }
}

/// The tangent `v` at `p` mapped by `m`: the linear part for an affine `m`, the Jacobian of the
/// division by w (d(h/w) = (dh·w − h·dw)/w²) for a projective one.
pub fn map_tangent(m: &Mat4, p: Vec3, v: Vec3) -> Vec3 {
    if !is_projective(m) {
        return m.transform_vector3(v);
    }
    let h = *m * p.extend(1.0);
    let dh = *m * v.extend(0.0);
    (dh.truncate() * h.w - h.truncate() * dh.w) / (h.w * h.w)
}

/// The mean linear scale of `m` near `p` (the cube root of its Jacobian's determinant), by
/// which widths of points and curves scale. Constant for an affine `m`; for a projective one
/// the Jacobian's determinant is det(m)/w⁴.
pub fn local_scale(m: &Mat4, p: Vec3) -> f32 {
    if !is_projective(m) {
        return glam::Mat3::from_mat4(*m).determinant().abs().cbrt();
    }
    let w = homogeneous_w(m, p);
    (m.determinant().abs() / (w * w * w * w)).cbrt()
}

/// An axis-aligned box in 3-D (camera space unless said otherwise). Empty when `min > max`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Bound3 {
    /// Lower corner.
    pub min: Vec3,
    /// Upper corner.
    pub max: Vec3,
}

impl Bound3 {
    /// The empty box (extending it by a point gives that point).
    pub const EMPTY: Bound3 = Bound3 { min: Vec3::splat(f32::INFINITY), max: Vec3::splat(f32::NEG_INFINITY) };

    /// The box of a set of points.
    pub fn from_points<I: IntoIterator<Item = Vec3>>(pts: I) -> Self {
        let mut b = Self::EMPTY;
        for p in pts {
            b.extend(p);
        }
        b
    }
    /// Grows the box to hold `p`.
    pub fn extend(&mut self, p: Vec3) {
        self.min = self.min.min(p);
        self.max = self.max.max(p);
    }
    /// The smallest box holding both.
    pub fn union(&self, o: &Bound3) -> Bound3 {
        Bound3 { min: self.min.min(o.min), max: self.max.max(o.max) }
    }
    /// True when no point is inside.
    pub fn is_empty(&self) -> bool {
        self.min.x > self.max.x || self.min.y > self.max.y || self.min.z > self.max.z
    }
    /// True when both corners are finite.
    pub fn is_finite(&self) -> bool {
        self.min.is_finite() && self.max.is_finite()
    }
    /// The eight corners.
    pub fn corners(&self) -> [Vec3; 8] {
        let (a, b) = (self.min, self.max);
        [
            Vec3::new(a.x, a.y, a.z),
            Vec3::new(b.x, a.y, a.z),
            Vec3::new(a.x, b.y, a.z),
            Vec3::new(b.x, b.y, a.z),
            Vec3::new(a.x, a.y, b.z),
            Vec3::new(b.x, a.y, b.z),
            Vec3::new(a.x, b.y, b.z),
            Vec3::new(b.x, b.y, b.z),
        ]
    }
    /// The box of this box's corners under `m` (conservative). A projective `m` (a `Perspective`
    /// in the transform stack) keeps the box's image convex only while w stays positive on it, so
    /// a box reaching to or behind that projection's eye plane gives the unbounded box.
    pub fn transformed(&self, m: &Mat4) -> Bound3 {
        if self.is_empty() {
            return *self;
        }
        if !is_projective(m) {
            return Bound3::from_points(self.corners().into_iter().map(|c| m.transform_point3(c)));
        }
        // w is affine in the point, so positive at the eight corners means positive inside.
        if self.corners().iter().any(|&c| homogeneous_w(m, c) <= MIN_PROJECTIVE_W) {
            return Bound3 { min: Vec3::NEG_INFINITY, max: Vec3::INFINITY };
        }
        Bound3::from_points(self.corners().into_iter().map(|c| m.project_point3(c)))
    }
    /// Grown by `d` on every side.
    pub fn grown(&self, d: f32) -> Bound3 {
        Bound3 { min: self.min - Vec3::splat(d), max: self.max + Vec3::splat(d) }
    }
    /// True when `p` lies inside or on the boundary, with a relative tolerance.
    pub fn contains_approx(&self, p: Vec3, rel_eps: f32) -> bool {
        let scale = self.min.abs().max(self.max.abs()).max_element().max(1.0);
        let e = rel_eps * scale;
        p.cmpge(self.min - Vec3::splat(e)).all() && p.cmple(self.max + Vec3::splat(e)).all()
    }
}

/// An axis-aligned rectangle in raster space (x right, y down, pixels).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Rect {
    /// Lower corner (left, top).
    pub min: Vec2,
    /// Upper corner (right, bottom).
    pub max: Vec2,
}

impl Rect {
    /// The empty rectangle.
    pub const EMPTY: Rect = Rect { min: Vec2::splat(f32::INFINITY), max: Vec2::splat(f32::NEG_INFINITY) };
    /// Grows the rectangle to hold `p`.
    pub fn extend(&mut self, p: Vec2) {
        self.min = self.min.min(p);
        self.max = self.max.max(p);
    }
    /// The smallest rectangle holding both.
    pub fn union(&self, o: &Rect) -> Rect {
        Rect { min: self.min.min(o.min), max: self.max.max(o.max) }
    }
    /// True when no point is inside.
    pub fn is_empty(&self) -> bool {
        self.min.x > self.max.x || self.min.y > self.max.y
    }
    /// Grown by `dx`, `dy`.
    pub fn grown(&self, dx: f32, dy: f32) -> Rect {
        Rect { min: self.min - Vec2::new(dx, dy), max: self.max + Vec2::new(dx, dy) }
    }
    /// True when the two overlap (closed on min, open on max).
    pub fn overlaps(&self, o: &Rect) -> bool {
        self.min.x < o.max.x && o.min.x < self.max.x && self.min.y < o.max.y && o.min.y < self.max.y
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Vec4;

    /// RISpec's Perspective 90 (t = 1): (x, y, z) lands at (x/z, y/z, (z − 1)/z).
    fn perspective_90() -> Mat4 {
        Mat4::from_cols(Vec4::X, Vec4::Y, Vec4::new(0.0, 0.0, 1.0, 1.0), Vec4::new(0.0, 0.0, -1.0, 0.0))
    }

    #[test]
    fn affine_matrices_map_points_exactly_as_transform_point3() {
        let m = Mat4::from_scale_rotation_translation(Vec3::new(2.0, 0.5, 3.0), glam::Quat::from_rotation_y(0.7), Vec3::new(1.0, -4.0, 9.0));
        assert!(!is_projective(&m));
        let p = Vec3::new(0.3, -1.7, 2.9);
        assert_eq!(map_point(&m, p), m.transform_point3(p));
        assert_eq!(map_tangent(&m, p, Vec3::X), m.transform_vector3(Vec3::X));
        assert_eq!(local_scale(&m, p), glam::Mat3::from_mat4(m).determinant().abs().cbrt());
    }

    #[test]
    fn projective_tangents_are_the_derivative_of_the_mapped_point() {
        let m = perspective_90() * Mat4::from_rotation_x(0.4);
        assert!(is_projective(&m));
        let p = Vec3::new(0.3, -0.2, 3.0);
        for v in [Vec3::X, Vec3::Y, Vec3::Z, Vec3::new(0.3, -0.8, 0.5)] {
            let h = 1e-3;
            let numeric = (map_point(&m, p + v * h) - map_point(&m, p - v * h)) / (2.0 * h);
            let exact = map_tangent(&m, p, v);
            assert!((numeric - exact).length() < 1e-3 * exact.length().max(1.0), "{v:?}: {numeric:?} vs {exact:?}");
        }
    }

    #[test]
    fn a_box_reaching_behind_a_projections_eye_has_an_unbounded_image() {
        let m = perspective_90();
        let front = Bound3 { min: Vec3::new(-1.0, -1.0, 2.0), max: Vec3::new(1.0, 1.0, 4.0) };
        let b = front.transformed(&m);
        assert!(b.is_finite() && (b.max.x - 0.5).abs() < 1e-6 && (b.min.x + 0.5).abs() < 1e-6, "{b:?}");
        let crossing = Bound3 { min: Vec3::new(-1.0, -1.0, -1.0), max: Vec3::new(1.0, 1.0, 4.0) };
        assert!(!crossing.transformed(&m).is_finite());
    }
}
