//! The RISpec quadrics as surfaces of revolution `P(u,v) = (a cosθ − b sinθ, a sinθ + b cosθ, z)`
//! with `θ = u·θmax` and a profile `(a, b, z)(v)` per kind, in object space with an
//! object → camera matrix. Bounds come from interval arithmetic over a parameter sub-range.

use super::primvar::{self, ClassCounts, Lookup, PrimVar};
use super::{BuildCtx, GeomError, ParamRange};
use crate::math::Bound3;
use crate::rib::Request;
use crate::rib::request::{Class, ParamList};
use glam::{Mat4, Vec3};
use serde::{Deserialize, Serialize};
use std::f64::consts::{FRAC_PI_2, PI, TAU};

/// The profile curve of a quadric (angles in radians).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum Profile {
    /// Sphere of radius `r`, latitude φ from `phimin` to `phimax`.
    Sphere {
        /// Radius (negative mirrors the surface inside out).
        r: f32,
        /// Start latitude.
        phimin: f32,
        /// End latitude.
        phimax: f32,
    },
    /// Cone of height `h` and base radius `r`.
    Cone {
        /// Height.
        h: f32,
        /// Base radius.
        r: f32,
    },
    /// Cylinder.
    Cylinder {
        /// Radius.
        r: f32,
        /// Start z.
        zmin: f32,
        /// End z.
        zmax: f32,
    },
    /// Hyperboloid: the line from `p1` to `p2` swept about z.
    Hyperboloid {
        /// First end.
        p1: [f32; 3],
        /// Second end.
        p2: [f32; 3],
    },
    /// Paraboloid `r = rmax·sqrt(z / zref)`.
    Paraboloid {
        /// Radius at `zref`.
        rmax: f32,
        /// Start z.
        zmin: f32,
        /// End z.
        zmax: f32,
        /// The request's own zmax, where the radius is rmax (RISpec's equations use it even
        /// when zmin > zmax, which changes the shape, not just the direction).
        zref: f32,
    },
    /// Disk at height `h`.
    Disk {
        /// Height.
        h: f32,
        /// Radius.
        r: f32,
    },
    /// Torus.
    Torus {
        /// Major radius.
        major: f32,
        /// Minor radius.
        minor: f32,
        /// Start angle of the tube circle.
        phimin: f32,
        /// End angle.
        phimax: f32,
    },
}

/// A quadric with its sweep, transform and primitive variables.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Quadric {
    /// Profile.
    pub profile: Profile,
    /// Sweep angle in radians (may be negative).
    pub thetamax: f32,
    /// Object → camera.
    pub to_camera: Mat4,
    /// Primitive variables (varying/vertex: 4 corner values).
    pub vars: Vec<PrimVar>,
}

/// A closed interval.
#[derive(Clone, Copy, Debug)]
struct Iv {
    lo: f64,
    hi: f64,
}

impl Iv {
    fn new(a: f64, b: f64) -> Iv {
        Iv { lo: a.min(b), hi: a.max(b) }
    }
    fn mul(self, o: Iv) -> Iv {
        let p = [self.lo * o.lo, self.lo * o.hi, self.hi * o.lo, self.hi * o.hi];
        Iv { lo: p.iter().copied().fold(f64::INFINITY, f64::min), hi: p.iter().copied().fold(f64::NEG_INFINITY, f64::max) }
    }
    fn add(self, o: Iv) -> Iv {
        Iv { lo: self.lo + o.lo, hi: self.hi + o.hi }
    }
    fn sub(self, o: Iv) -> Iv {
        Iv { lo: self.lo - o.hi, hi: self.hi - o.lo }
    }
    fn scale(self, k: f64) -> Iv {
        Iv::new(self.lo * k, self.hi * k)
    }
    fn offset(self, k: f64) -> Iv {
        Iv { lo: self.lo + k, hi: self.hi + k }
    }
}

/// Range of cos over `[a, b]`.
fn cos_range(a: f64, b: f64) -> Iv {
    let (a, b) = (a.min(b), a.max(b));
    if b - a >= TAU {
        return Iv { lo: -1.0, hi: 1.0 };
    }
    let mut r = Iv::new(a.cos(), b.cos());
    // A maximum at 2kπ, a minimum at (2k+1)π inside the interval.
    if (a / TAU).ceil() * TAU <= b {
        r.hi = 1.0;
    }
    if ((a - PI) / TAU).ceil() * TAU + PI <= b {
        r.lo = -1.0;
    }
    r
}

/// Range of sin over `[a, b]`.
fn sin_range(a: f64, b: f64) -> Iv {
    cos_range(a - FRAC_PI_2, b - FRAC_PI_2)
}

/// Converts degrees to radians, clamped to one turn either way.
fn sweep(deg: f32) -> f32 {
    deg.clamp(-360.0, 360.0).to_radians()
}

fn finite(vals: &[f32]) -> Result<(), GeomError> {
    primvar::check_finite("quadric argument", vals)
}

/// Builds a quadric request; `Ok(None)` when it has no surface (radius 0, sweep 0, ...).
pub fn build(req: &Request, ctx: &BuildCtx<'_>) -> Result<Option<Quadric>, GeomError> {
    let (profile, thetamax, params): (Profile, f32, &ParamList) = match req {
        Request::Sphere { radius, zmin, zmax, thetamax, params } => {
            finite(&[*radius, *zmin, *zmax, *thetamax])?;
            let r = *radius;
            let lim = r.abs();
            let (z0, z1) = (zmin.min(*zmax).clamp(-lim, lim), zmin.max(*zmax).clamp(-lim, lim));
            if r == 0.0 || z0 >= z1 {
                return Ok(None);
            }
            let phi = |z: f32| (z / r).clamp(-1.0, 1.0).asin();
            (Profile::Sphere { r, phimin: phi(z0), phimax: phi(z1) }, *thetamax, params)
        }
        Request::Cone { height, radius, thetamax, params } => {
            finite(&[*height, *radius, *thetamax])?;
            if *radius == 0.0 {
                return Ok(None);
            }
            (Profile::Cone { h: *height, r: *radius }, *thetamax, params)
        }
        Request::Cylinder { radius, zmin, zmax, thetamax, params } => {
            finite(&[*radius, *zmin, *zmax, *thetamax])?;
            if *radius == 0.0 || zmin == zmax {
                return Ok(None);
            }
            (Profile::Cylinder { r: *radius, zmin: zmin.min(*zmax), zmax: zmin.max(*zmax) }, *thetamax, params)
        }
        Request::Hyperboloid { p1, p2, thetamax, params } => {
            finite(p1)?;
            finite(p2)?;
            finite(&[*thetamax])?;
            let on_axis = |p: &[f32; 3]| p[0] == 0.0 && p[1] == 0.0;
            if p1 == p2 || (on_axis(p1) && on_axis(p2)) {
                return Ok(None);
            }
            (Profile::Hyperboloid { p1: *p1, p2: *p2 }, *thetamax, params)
        }
        Request::Paraboloid { rmax, zmin, zmax, thetamax, params } => {
            finite(&[*rmax, *zmin, *zmax, *thetamax])?;
            // The surface exists where z / zmax ≥ 0.
            let (mut z0, mut z1) = (zmin.min(*zmax), zmin.max(*zmax));
            if *zmax > 0.0 {
                z0 = z0.max(0.0);
            } else if *zmax < 0.0 {
                z1 = z1.min(0.0);
            }
            if *rmax == 0.0 || *zmax == 0.0 || z0 >= z1 {
                return Ok(None);
            }
            let (a, b) = if *zmax > 0.0 { (z0, z1) } else { (z1, z0) };
            (Profile::Paraboloid { rmax: *rmax, zmin: a, zmax: b, zref: *zmax }, *thetamax, params)
        }
        Request::Disk { height, radius, thetamax, params } => {
            finite(&[*height, *radius, *thetamax])?;
            if *radius == 0.0 {
                return Ok(None);
            }
            (Profile::Disk { h: *height, r: *radius }, *thetamax, params)
        }
        Request::Torus { major_radius, minor_radius, phimin, phimax, thetamax, params } => {
            finite(&[*major_radius, *minor_radius, *phimin, *phimax, *thetamax])?;
            if *minor_radius == 0.0 || phimin == phimax {
                return Ok(None);
            }
            let d = (phimax - phimin).clamp(-360.0, 360.0);
            let p0 = phimin.to_radians();
            (Profile::Torus { major: *major_radius, minor: *minor_radius, phimin: p0, phimax: p0 + d.to_radians() }, *thetamax, params)
        }
        other => return Err(GeomError::Unsupported(other.name().to_string())),
    };
    let thetamax = sweep(thetamax);
    if thetamax == 0.0 {
        return Ok(None);
    }
    let counts = ClassCounts { uniform: 1, varying: 4, vertex: 4, facevarying: 4 };
    let vars = primvar::collect(params, &counts, &ctx.object_to_camera)?;
    if !ctx.object_to_camera.is_finite() {
        return Err(GeomError::Invalid("non-finite transform".into()));
    }
    let quadric = Quadric { profile, thetamax, to_camera: ctx.object_to_camera, vars };
    if crate::math::is_projective(&quadric.to_camera) && !quadric.bound(&ParamRange::UNIT).is_finite() {
        return Err(primvar::behind_perspective_eye());
    }
    Ok(Some(quadric))
}

impl Quadric {
    /// Profile `(a, b, z)` and its v-derivative at `v`.
    #[inline]
    fn profile(&self, v: f32) -> ([f32; 3], [f32; 3]) {
        match self.profile {
            Profile::Sphere { r, phimin, phimax } => {
                let d = phimax - phimin;
                let phi = phimin * (1.0 - v) + phimax * v;
                let (s, mut c) = phi.sin_cos();
                // cos(π/2) is 4e-8 in f32: make the poles exact so their derivative vanishes.
                if phi.abs() >= std::f32::consts::FRAC_PI_2 {
                    c = 0.0;
                }
                ([r * c, 0.0, r * s], [-r * s * d, 0.0, r * c * d])
            }
            Profile::Cone { h, r } => ([r * (1.0 - v), 0.0, h * v], [-r, 0.0, h]),
            Profile::Cylinder { r, zmin, zmax } => ([r, 0.0, zmin * (1.0 - v) + zmax * v], [0.0, 0.0, zmax - zmin]),
            Profile::Hyperboloid { p1, p2 } => {
                // Lerp form: exact end points (an end on the axis has exactly zero radius).
                let at = |i: usize| p1[i] * (1.0 - v) + p2[i] * v;
                ([at(0), at(1), at(2)], [p2[0] - p1[0], p2[1] - p1[1], p2[2] - p1[2]])
            }
            Profile::Paraboloid { rmax, zmin, zmax, zref } => {
                let dz = zmax - zmin;
                let z = zmin * (1.0 - v) + zmax * v;
                let q = (z / zref).max(0.0).sqrt();
                // At the apex the radius' derivative is unbounded: leave it 0 (the normal is
                // repaired from the neighbourhood there).
                let da = if q > 1e-12 { rmax * dz / zref / (2.0 * q) } else { 0.0 };
                ([rmax * q, 0.0, z], [da, 0.0, dz])
            }
            Profile::Disk { h, r } => ([r * (1.0 - v), 0.0, h], [-r, 0.0, 0.0]),
            Profile::Torus { major, minor, phimin, phimax } => {
                let d = phimax - phimin;
                let (s, c) = (phimin * (1.0 - v) + phimax * v).sin_cos();
                ([major + minor * c, 0.0, minor * s], [-minor * s * d, 0.0, minor * c * d])
            }
        }
    }

    /// Camera-space position and derivatives at (u, v).
    #[inline]
    pub fn eval(&self, u: f32, v: f32) -> (Vec3, Vec3, Vec3) {
        let ([a, b, z], [da, db, dz]) = self.profile(v);
        let (s, c) = (u * self.thetamax).sin_cos();
        let p = Vec3::new(a * c - b * s, a * s + b * c, z);
        let pu = self.thetamax * Vec3::new(-a * s - b * c, a * c - b * s, 0.0);
        let pv = Vec3::new(da * c - db * s, da * s + db * c, dz);
        let m = &self.to_camera;
        (crate::math::map_point(m, p), crate::math::map_tangent(m, p, pu), crate::math::map_tangent(m, p, pv))
    }

    /// Fills `p`, `dpdu`, `dpdv` of a grid whose `u`, `v` are set: one profile evaluation per
    /// row and one sin/cos per column (kept in `grid.s`/`grid.t`, which are written later).
    pub fn dice_positions(&self, grid: &mut crate::grid::Grid) {
        let row = grid.row();
        for iu in 0..row {
            let (s, c) = (grid.u[iu] * self.thetamax).sin_cos();
            grid.s[iu] = c;
            grid.t[iu] = s;
        }
        let m = &self.to_camera;
        // A Perspective in the transform stack divides by w (checked positive at build).
        let projective = crate::math::is_projective(m);
        for iv in 0..=grid.nv {
            let ([a, b, z], [da, db, dz]) = self.profile(grid.v[iv * row]);
            for iu in 0..row {
                let (c, s) = (grid.s[iu], grid.t[iu]);
                let k = iv * row + iu;
                let p = Vec3::new(a * c - b * s, a * s + b * c, z);
                let pu = self.thetamax * Vec3::new(-a * s - b * c, a * c - b * s, 0.0);
                let pv = Vec3::new(da * c - db * s, da * s + db * c, dz);
                if projective {
                    grid.p[k] = m.project_point3(p);
                    grid.dpdu[k] = crate::math::map_tangent(m, p, pu);
                    grid.dpdv[k] = crate::math::map_tangent(m, p, pv);
                } else {
                    grid.p[k] = m.transform_point3(p);
                    grid.dpdu[k] = m.transform_vector3(pu);
                    grid.dpdv[k] = m.transform_vector3(pv);
                }
            }
        }
    }

    /// Where the values of `class` live (4 corners, or the single value).
    pub fn lookup(class: Class) -> Lookup {
        match class {
            Class::Constant | Class::Uniform => Lookup::Single(0),
            _ => Lookup::Corners([0, 1, 2, 3]),
        }
    }

    /// Conservative camera-space bound of the sub-range `r`.
    pub fn bound(&self, r: &ParamRange) -> Bound3 {
        let (v0, v1) = (f64::from(r.v0), f64::from(r.v1));
        let lin = |x0: f32, x1: f32| Iv::new(f64::from(x0) + v0 * f64::from(x1 - x0), f64::from(x0) + v1 * f64::from(x1 - x0));
        let zero = Iv { lo: 0.0, hi: 0.0 };
        let (a, b, z) = match self.profile {
            Profile::Sphere { r, phimin, phimax } => {
                let d = f64::from(phimax - phimin);
                let (p0, p1) = (f64::from(phimin) + v0 * d, f64::from(phimin) + v1 * d);
                (cos_range(p0, p1).scale(f64::from(r)), zero, sin_range(p0, p1).scale(f64::from(r)))
            }
            Profile::Cone { h, r } => (lin(r, 0.0), zero, lin(0.0, h)),
            Profile::Cylinder { r, zmin, zmax } => (Iv::new(f64::from(r), f64::from(r)), zero, lin(zmin, zmax)),
            Profile::Hyperboloid { p1, p2 } => (lin(p1[0], p2[0]), lin(p1[1], p2[1]), lin(p1[2], p2[2])),
            Profile::Paraboloid { rmax, zmin, zmax, zref } => {
                let z = lin(zmin, zmax);
                let rad = |z: f64| f64::from(rmax) * (z / f64::from(zref)).max(0.0).sqrt();
                (Iv::new(rad(z.lo), rad(z.hi)), zero, z)
            }
            Profile::Disk { h, r } => (lin(r, 0.0), zero, Iv::new(f64::from(h), f64::from(h))),
            Profile::Torus { major, minor, phimin, phimax } => {
                let d = f64::from(phimax - phimin);
                let (p0, p1) = (f64::from(phimin) + v0 * d, f64::from(phimin) + v1 * d);
                (cos_range(p0, p1).scale(f64::from(minor)).offset(f64::from(major)), zero, sin_range(p0, p1).scale(f64::from(minor)))
            }
        };
        let tm = f64::from(self.thetamax);
        let (t0, t1) = (f64::from(r.u0) * tm, f64::from(r.u1) * tm);
        let (c, s) = (cos_range(t0, t1), sin_range(t0, t1));
        let x = a.mul(c).sub(b.mul(s));
        let y = a.mul(s).add(b.mul(c));
        let obj = Bound3 { min: Vec3::new(x.lo as f32, y.lo as f32, z.lo as f32), max: Vec3::new(x.hi as f32, y.hi as f32, z.hi as f32) };
        obj.transformed(&self.to_camera)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn trig_ranges_include_interior_extremes() {
        let r = cos_range(-0.5, 0.5);
        assert!((r.hi - 1.0).abs() < 1e-12 && (r.lo - 0.5f64.cos()).abs() < 1e-12);
        let r = cos_range(3.0, 3.5);
        assert_eq!(r.lo, -1.0);
        let r = sin_range(0.0, PI);
        assert!(r.hi == 1.0 && r.lo.abs() < 1e-12);
        let r = cos_range(0.1, 0.1 + TAU);
        assert!(r.lo == -1.0 && r.hi == 1.0);
    }
}
