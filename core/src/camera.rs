//! The camera: projection from camera space (x right, y up, z forward, left-handed as in RISpec)
//! to raster space (pixels, y down), the screen window, crop window and clipping planes.

use crate::math::{Bound3, Rect};
use glam::{Vec2, Vec3};
use serde::{Deserialize, Serialize};

/// The projection kind.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum ProjectionKind {
    /// Perspective with a field of view (degrees, across the smaller screen-window side).
    Perspective {
        /// Field of view in degrees.
        fov: f32,
    },
    /// Orthographic.
    Orthographic,
}

/// Everything needed to map camera space to raster space for one frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Camera {
    /// Projection.
    pub projection: ProjectionKind,
    /// Screen window: left, right, bottom, top.
    pub screen: [f32; 4],
    /// Image width in pixels.
    pub xres: u32,
    /// Image height in pixels.
    pub yres: u32,
    /// Pixel aspect ratio (width/height of a pixel).
    pub pixel_aspect: f32,
    /// Near clipping distance.
    pub near: f32,
    /// Far clipping distance.
    pub far: f32,
    /// Pixel range actually rendered: x0..x1, y0..y1 (from CropWindow).
    pub crop: [u32; 4],
    /// Extra clipping planes in camera space: (point, normal); points with
    /// `dot(p - point, normal) > 0` are clipped away (RISpec 3.2 `RiClippingPlane`: all geometry
    /// on the positive side of the plane, the way its normal points, is clipped).
    pub clip_planes: Vec<(Vec3, Vec3)>,
}

/// Closest depth the projector accepts; anything nearer straddles the eye plane and must be split.
pub const EYE_EPSILON: f32 = 1e-6;

impl Camera {
    /// A perspective camera with RISpec default screen window for the given resolution.
    pub fn perspective(xres: u32, yres: u32, fov: f32) -> Camera {
        let aspect = xres as f32 / yres as f32;
        Camera {
            projection: ProjectionKind::Perspective { fov },
            screen: default_screen_window(aspect),
            xres,
            yres,
            pixel_aspect: 1.0,
            near: f32::EPSILON,
            far: f32::INFINITY,
            crop: [0, xres, 0, yres],
            clip_planes: Vec::new(),
        }
    }

    /// Screen-space scale of the perspective divide: 1/tan(fov/2) (1 for orthographic).
    fn focal(&self) -> f32 {
        match self.projection {
            ProjectionKind::Perspective { fov } => 1.0 / (fov.to_radians() * 0.5).tan(),
            ProjectionKind::Orthographic => 1.0,
        }
    }

    /// Camera space to RenderMan's "screen" space: the projection (x and y by the focal
    /// scale, over z for perspective; z mapped to 0 at near and 1 at far).
    pub fn screen_from_camera(&self) -> glam::Mat4 {
        let f = self.focal();
        let (near, far) = (self.near.max(EYE_EPSILON), self.far);
        if self.is_perspective() {
            let (a, b) = if far.is_finite() && far > near { (far / (far - near), -far * near / (far - near)) } else { (1.0, -near) };
            glam::Mat4::from_cols(glam::Vec4::new(f, 0.0, 0.0, 0.0), glam::Vec4::new(0.0, f, 0.0, 0.0), glam::Vec4::new(0.0, 0.0, a, 1.0), glam::Vec4::new(0.0, 0.0, b, 0.0))
        } else {
            let (a, b) = if far.is_finite() && far > near { (1.0 / (far - near), -near / (far - near)) } else { (1.0, 0.0) };
            glam::Mat4::from_cols(glam::Vec4::X, glam::Vec4::Y, glam::Vec4::new(0.0, 0.0, a, 0.0), glam::Vec4::new(0.0, 0.0, b, 1.0))
        }
    }

    /// Screen space to "NDC": the screen window to [0, 1]², y down.
    pub fn ndc_from_screen(&self) -> glam::Mat4 {
        let [l, r, b, t] = self.screen;
        glam::Mat4::from_cols(
            glam::Vec4::new(1.0 / (r - l), 0.0, 0.0, 0.0),
            glam::Vec4::new(0.0, -1.0 / (t - b), 0.0, 0.0),
            glam::Vec4::Z,
            glam::Vec4::new(-l / (r - l), t / (t - b), 0.0, 1.0),
        )
    }

    /// NDC to "raster": pixels.
    pub fn raster_from_ndc(&self) -> glam::Mat4 {
        glam::Mat4::from_scale(glam::Vec3::new(self.xres as f32, self.yres as f32, 1.0))
    }

    /// True for perspective projections.
    pub fn is_perspective(&self) -> bool {
        matches!(self.projection, ProjectionKind::Perspective { .. })
    }

    /// Camera space → raster (x, y in pixels; z stays the camera-space depth).
    /// The caller guarantees `p.z > EYE_EPSILON` for perspective.
    #[inline]
    pub fn project(&self, p: Vec3) -> Vec3 {
        let f = self.focal();
        let (sx, sy) = if self.is_perspective() { (p.x * f / p.z, p.y * f / p.z) } else { (p.x, p.y) };
        let [l, r, b, t] = self.screen;
        let x = (sx - l) / (r - l) * self.xres as f32;
        let y = (t - sy) / (t - b) * self.yres as f32;
        Vec3::new(x, y, p.z)
    }

    /// A precomputed projector for hot loops.
    pub fn projector(&self) -> Projector {
        let [l, r, b, t] = self.screen;
        let f = self.focal();
        let kx = f / (r - l) * self.xres as f32;
        let ky = -f / (t - b) * self.yres as f32;
        Projector { perspective: self.is_perspective(), kx, ky, ox: -l / (r - l) * self.xres as f32, oy: t / (t - b) * self.yres as f32 }
    }

    /// Raster bound of a camera-space box, or `None` when it reaches to or behind the eye
    /// plane (perspective only), in which case it must be split or culled.
    pub fn raster_bound(&self, b: &Bound3) -> Option<Rect> {
        if b.is_empty() {
            return Some(Rect::EMPTY);
        }
        self.raster_rect(&b.corners())
    }

    /// True when a camera-space point is clipped away by one of the clipping planes.
    #[inline]
    pub fn clipped_by_planes(&self, p: Vec3) -> bool {
        self.clip_planes.iter().any(|(pt, n)| (p - *pt).dot(*n) > 0.0)
    }

    /// Raster bound of the part of a camera-space box in front of the near clipping plane (and
    /// of the eye plane), or `None` when no part is.
    pub fn raster_bound_in_front(&self, b: &Bound3) -> Option<Rect> {
        let mut front = *b;
        front.min.z = front.min.z.max(self.near).max(2.0 * EYE_EPSILON);
        if front.is_empty() || front.min.z > front.max.z {
            return None;
        }
        self.raster_rect(&front.corners())
    }

    /// True when a raster rectangle overlaps the pixels this frame renders (its crop window).
    pub fn overlaps_crop(&self, r: &Rect) -> bool {
        let [x0, x1, y0, y1] = self.crop;
        // NaN bounds overlap: they cannot prove anything invisible.
        !(r.max.x < x0 as f32 || r.min.x > x1 as f32 || r.max.y < y0 as f32 || r.min.y > y1 as f32)
    }

    /// Raster bound of camera-space points, or `None` when one reaches to or behind the eye
    /// plane (perspective only).
    pub fn raster_rect(&self, points: &[Vec3]) -> Option<Rect> {
        if self.is_perspective() && points.iter().any(|p| p.z <= EYE_EPSILON) {
            return None;
        }
        let mut r = Rect::EMPTY;
        for &p in points {
            let q = self.project(p);
            r.extend(Vec2::new(q.x, q.y));
        }
        Some(r)
    }

    /// The raster rectangle actually rendered (the crop window).
    pub fn crop_rect(&self) -> Rect {
        Rect { min: Vec2::new(self.crop[0] as f32, self.crop[2] as f32), max: Vec2::new(self.crop[1] as f32, self.crop[3] as f32) }
    }

    /// True when a camera-space box is wholly outside near/far or a clipping plane.
    pub fn outside_depth_or_planes(&self, b: &Bound3) -> bool {
        if b.max.z < self.near || b.min.z > self.far {
            return true;
        }
        self.clip_planes.iter().any(|(pt, n)| b.corners().iter().all(|c| (*c - *pt).dot(*n) > 0.0))
    }
}

/// The RISpec default screen window for a frame aspect ratio.
pub fn default_screen_window(aspect: f32) -> [f32; 4] {
    if aspect >= 1.0 { [-aspect, aspect, -1.0, 1.0] } else { [-1.0, 1.0, -1.0 / aspect, 1.0 / aspect] }
}

/// Camera → raster mapping with its constants folded, for per-vertex use.
#[derive(Clone, Copy, Debug)]
pub struct Projector {
    perspective: bool,
    kx: f32,
    ky: f32,
    ox: f32,
    oy: f32,
}

impl Projector {
    /// Camera space → raster (x, y pixels, z depth).
    #[inline]
    pub fn project(&self, p: Vec3) -> Vec3 {
        let inv = if self.perspective { 1.0 / p.z } else { 1.0 };
        Vec3::new(p.x * inv * self.kx + self.ox, p.y * inv * self.ky + self.oy, p.z)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn center_of_view_maps_to_center_of_image() {
        let c = Camera::perspective(640, 480, 90.0);
        let q = c.project(Vec3::new(0.0, 0.0, 5.0));
        assert!((q.x - 320.0).abs() < 1e-3 && (q.y - 240.0).abs() < 1e-3);
        let p = c.projector().project(Vec3::new(1.0, 1.0, 5.0));
        let q = c.project(Vec3::new(1.0, 1.0, 5.0));
        assert!((p - q).length() < 1e-3);
    }

    #[test]
    fn fov_covers_the_short_side() {
        // fov 90: y = z maps to the top edge.
        let c = Camera::perspective(640, 480, 90.0);
        let q = c.project(Vec3::new(0.0, 2.0, 2.0));
        assert!(q.y.abs() < 1e-3, "{q}");
    }
}
