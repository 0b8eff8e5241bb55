//! Environment lookups by direction.
//!
//! - **Cube faces** (`MakeCubeFaceEnvironment px nx py ny pz nz`): the face is the direction's
//!   largest component. Each face is the view from the origin along its axis in RenderMan's
//!   left-handed camera convention (x right, y up, looking down +z), turned to the axis: +x
//!   (right −z, up +y), −x (right +z, up +y), +y (right +x, up −z), −y (right +x, up +z),
//!   +z (right +x, up +y), −z (right −x, up +y). A face's field of view `fov` scales the
//!   projection (90°: the faces just meet).
//! - **Lat-long**: +z is the north pole (t = 0), s the longitude from −x round by +y.
//!
//! The footprint comes from the direction's change along the grid: the neighbouring
//! directions are projected the same way (onto the centre's face for cubes), and filtered as a
//! texture lookup in that face.

use super::filter::{Footprint, LookupOptions, TexelReader, filter_face};
use super::{MapKind, TextureError};
use glam::Vec3;

/// Face index (0..6: +x −x +y −y +z −z) and its (right, up, forward) axes.
fn face_of(d: Vec3) -> (usize, Vec3, Vec3, Vec3) {
    let a = d.abs();
    if a.x >= a.y && a.x >= a.z {
        if d.x >= 0.0 { (0, Vec3::NEG_Z, Vec3::Y, Vec3::X) } else { (1, Vec3::Z, Vec3::Y, Vec3::NEG_X) }
    } else if a.y >= a.z {
        if d.y >= 0.0 { (2, Vec3::X, Vec3::NEG_Z, Vec3::Y) } else { (3, Vec3::X, Vec3::Z, Vec3::NEG_Y) }
    } else if d.z >= 0.0 {
        (4, Vec3::X, Vec3::Y, Vec3::Z)
    } else {
        (5, Vec3::NEG_X, Vec3::Y, Vec3::NEG_Z)
    }
}

/// (s, t) of direction `d` on a face with axes `(right, up, forward)`; `scale` is
/// `1 / tan(fov / 2)`.
fn face_st(d: Vec3, (right, up, forward): (Vec3, Vec3, Vec3), scale: f32) -> [f32; 2] {
    let f = d.dot(forward).max(1e-6);
    [0.5 + 0.5 * scale * d.dot(right) / f, 0.5 - 0.5 * scale * d.dot(up) / f]
}

fn latlong_st(d: Vec3) -> [f32; 2] {
    let d = d.normalize_or_zero();
    let s = (d.y.atan2(d.x) + std::f32::consts::PI) / std::f32::consts::TAU;
    [s, d.z.clamp(-1.0, 1.0).acos() / std::f32::consts::PI]
}

/// Filters the environment in the reader's file for direction `dir[0]` with its changes
/// `dir[1]`, `dir[2]` into `out`.
pub fn lookup(reader: &mut TexelReader, dir: &[Vec3; 3], options: &LookupOptions, out: &mut [f32]) -> Result<(), TextureError> {
    let d = dir[0];
    if d.length_squared() <= 0.0 || !d.is_finite() {
        out.fill(options.fill);
        return Ok(());
    }
    let clean = |v: Vec3| if v.is_finite() { v } else { Vec3::ZERO };
    let (du, dv) = (clean(dir[1]), clean(dir[2]));
    let header = reader.header();
    match header.kind {
        MapKind::CubeFace => {
            let scale = 1.0 / (header.fov.to_radians() * 0.5).tan();
            let (face, right, up, forward) = face_of(d);
            let axes = (right, up, forward);
            let st = face_st(d, axes, scale);
            let at = |e: Vec3| {
                let p = face_st(d + e, axes, scale);
                [p[0] - st[0], p[1] - st[1]]
            };
            let fp = Footprint { st, a: at(du), b: at(dv) };
            filter_face(reader, face, &fp, options, out)
        }
        MapKind::LatLong | MapKind::Texture => {
            // A plain texture used as an environment is read as a lat-long map.
            let st = latlong_st(d);
            let at = |e: Vec3| {
                let p = latlong_st(d + e);
                // Across the seam the nearer way round.
                let ds = p[0] - st[0];
                [ds - ds.round(), p[1] - st[1]]
            };
            let fp = Footprint { st, a: at(du), b: at(dv) };
            filter_face(reader, 0, &fp, options, out)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_axis_lands_in_the_middle_of_its_own_face() {
        let axes = [Vec3::X, Vec3::NEG_X, Vec3::Y, Vec3::NEG_Y, Vec3::Z, Vec3::NEG_Z];
        for (k, &d) in axes.iter().enumerate() {
            let (face, right, up, forward) = face_of(d);
            assert_eq!(face, k);
            let st = face_st(d, (right, up, forward), 1.0);
            assert!((st[0] - 0.5).abs() < 1e-6 && (st[1] - 0.5).abs() < 1e-6);
        }
    }

    #[test]
    fn the_cube_faces_meet_at_their_edges() {
        // A direction on the +x/+z edge is on the right edge of +z and the left edge of +x.
        let d = Vec3::new(1.0, 0.0, 1.0);
        let pz = face_st(d, (Vec3::X, Vec3::Y, Vec3::Z), 1.0);
        let px = face_st(d, (Vec3::NEG_Z, Vec3::Y, Vec3::X), 1.0);
        assert!((pz[0] - 1.0).abs() < 1e-6 && px[0].abs() < 1e-6);
    }
}
