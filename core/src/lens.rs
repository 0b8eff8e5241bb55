//! Depth of field: the thin lens of `DepthOfField fstop focallength focaldistance`.
//!
//! Conventions follow Aqsis 1.8 (read for the facts, not the code): the circle of confusion's
//! raster radius at camera depth `z` is `M · |1/z − 1/focaldistance|` times the camera→raster
//! scale at unit depth, with `M = ½ · D · focaldistance / (focaldistance + D)` and the lens
//! diameter `D = focallength / fstop`. A sample at lens position `l` (on the unit disk) sees a
//! point at depth `z` shifted by `l` times that radius, signed (nearer and farther than the
//! focal plane shift opposite ways).

use crate::camera::Camera;
use serde::{Deserialize, Serialize};

/// A frame's lens, in raster units.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Lens {
    /// Raster shift (x, y) per unit of `1/z − 1/focaldistance` at the lens's rim.
    pub scale: [f32; 2],
    /// `1 / focaldistance`.
    pub inv_focal: f32,
    /// Largest circle of confusion radius kept, in pixels: a point that much out of focus
    /// covers the whole image already (an fstop of 1e-3, a focal distance at the eye), and
    /// larger numbers would only cost samples and lose precision.
    pub max_radius: f32,
}

impl Lens {
    /// The lens of `DepthOfField fstop focallength focaldistance` for `camera`, or `None` when
    /// the parameters give no finite, positive aperture (a pinhole: everything in focus).
    pub fn new(fstop: f32, focal_length: f32, focal_distance: f32, camera: &Camera) -> Option<Lens> {
        if !(fstop.is_finite() && fstop > 0.0 && focal_length.is_finite() && focal_length > 0.0 && focal_distance.is_finite() && focal_distance > 0.0) {
            return None;
        }
        let diameter = focal_length / fstop;
        let multiplier = 0.5 * diameter * focal_distance / (focal_distance + diameter);
        // Camera→raster scale at unit depth: a unit offset at z = 1 projects this many pixels.
        let p = camera.projector();
        let (o, e) = (p.project(glam::Vec3::new(0.0, 0.0, 1.0)), p.project(glam::Vec3::new(1.0, 1.0, 1.0)));
        let scale = [multiplier * (e.x - o.x).abs(), multiplier * (e.y - o.y).abs()];
        let max_radius = 4.0 * camera.xres.max(camera.yres) as f32;
        let lens = Lens { scale, inv_focal: 1.0 / focal_distance, max_radius };
        (scale.iter().all(|s| s.is_finite() && *s > 0.0) && lens.inv_focal.is_finite()).then_some(lens)
    }
    /// The signed blur factor at depth `z`: a sample at lens position `l` sees the point
    /// shifted by `(l.x · scale.x, l.y · scale.y) · factor`, clamped to [`Lens::max_radius`].
    #[inline(always)]
    pub fn factor(&self, z: f32) -> f32 {
        let f = 1.0 / z - self.inv_focal;
        let cap = self.max_radius / self.scale[0].max(self.scale[1]);
        if f.is_nan() { 0.0 } else { f.clamp(-cap, cap) }
    }
    /// The circle of confusion radius (x, y) in pixels at depth `z`.
    pub fn radius(&self, z: f32) -> (f32, f32) {
        let f = self.factor(z).abs();
        (f * self.scale[0], f * self.scale[1])
    }
    /// The largest circle of confusion radius (x, y) over depths `zmin..=zmax` (the factor is
    /// monotonic in depth, so one of the ends).
    pub fn max_radius_over(&self, zmin: f32, zmax: f32) -> (f32, f32) {
        let (a, b) = (self.radius(zmin), self.radius(zmax));
        (a.0.max(b.0), a.1.max(b.1))
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests: a failed unwrap is a failed test
mod tests {
    use super::*;

    #[test]
    fn focal_plane_is_sharp_and_blur_grows_away_from_it() {
        let cam = Camera::perspective(100, 100, 90.0);
        let lens = Lens::new(2.8, 1.0, 10.0, &cam).unwrap();
        assert!(lens.radius(10.0).0 < 1e-4);
        assert!(lens.radius(5.0).0 > lens.radius(8.0).0);
        assert!(lens.factor(5.0) * lens.factor(20.0) < 0.0, "opposite sides shift opposite ways");
    }

    #[test]
    fn extreme_apertures_stay_finite() {
        let cam = Camera::perspective(100, 100, 90.0);
        for fstop in [1e-3, 1e6] {
            let lens = Lens::new(fstop, 1.0, 10.0, &cam).unwrap();
            for z in [1e-6, 0.1, 10.0, 1e9] {
                let (rx, ry) = lens.radius(z);
                assert!(rx.is_finite() && ry.is_finite() && rx <= lens.max_radius * 1.0001);
            }
        }
        assert!(Lens::new(f32::INFINITY, 1.0, 10.0, &cam).is_none());
        assert!(Lens::new(2.8, 1.0, 0.0, &cam).is_none());
    }
}
