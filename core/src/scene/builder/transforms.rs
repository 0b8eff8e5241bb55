//! Transform requests in the builder: the current transformation (and its moving keys in a
//! motion block), and named coordinate systems.

use super::*;

impl SceneBuilder {
    /// The current transformation and named coordinate systems.
    pub(super) fn transform_request(&mut self, req: Request, loc: &SourceLoc) {
        match req {
            Request::Identity => {
                self.ctm = if self.in_world { self.world_to_camera } else { Mat4::IDENTITY };
                self.moving_ctm = if self.in_world { self.moving_world.clone() } else { None };
            }
            Request::Transform(m) => {
                let m = Mat4::from_cols_array(&m);
                if finite_all(&m.to_cols_array()) {
                    self.ctm = if self.in_world { self.world_to_camera * m } else { m };
                    self.moving_ctm = if self.in_world { self.moving_world.clone() } else { None };
                    if let Some(moving) = &mut self.moving_ctm {
                        for k in &mut moving.mats {
                            *k *= m;
                        }
                    }
                } else {
                    self.error(loc, "bad-number", "Transform has non-finite entries; ignored");
                }
            }
            Request::ConcatTransform(m) => self.concat(Mat4::from_cols_array(&m), loc),
            r @ (Request::Perspective(_) | Request::Translate(_) | Request::Rotate { .. } | Request::Scale(_) | Request::Skew { .. }) => {
                if let Some(m) = self.relative_matrix(&r, loc) {
                    self.concat(m, loc);
                }
            }
            Request::CoordinateSystem(n) | Request::ScopedCoordinateSystem(n) => {
                self.coord_systems.insert(n, self.ctm);
            }
            Request::CoordSysTransform(n) => match self.coord_systems.get(&n) {
                Some(m) => {
                    self.ctm = *m;
                    self.moving_ctm = None;
                }
                None => self.error(loc, "unknown-coordsys", format!("CoordSysTransform to undefined coordinate system \"{n}\"")),
            },
            other => debug_assert_ne!(other.group(), RequestGroup::Transforms, "{} has no arm in transforms.rs", other.name()),
        }
    }

    fn concat(&mut self, m: Mat4, loc: &SourceLoc) {
        if !finite_all(&m.to_cols_array()) {
            self.error(loc, "bad-number", "transform has non-finite entries; ignored");
            return;
        }
        self.ctm *= m;
        if let Some(moving) = &mut self.moving_ctm {
            for k in &mut moving.mats {
                *k *= m;
            }
        }
    }
}
