//! Small geometric helpers shared by every stage: axis-aligned bounds in camera and raster space.

use glam::{Mat4, Vec2, Vec3};
use serde::{Deserialize, Serialize};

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
    /// The box of this box's corners under an affine transform (conservative).
    pub fn transformed(&self, m: &Mat4) -> Bound3 {
        if self.is_empty() {
            return *self;
        }
        Bound3::from_points(self.corners().into_iter().map(|c| m.transform_point3(c)))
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
