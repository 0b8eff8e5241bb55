//! Motion blur's time keys: where a time falls among a primitive's motion keys, and the
//! piecewise-linear blend between them that transforms, positions and the hider share.
//!
//! A moving primitive carries its keys ([`crate::geom::PrimMotion`]); a diced, shaded grid
//! carries its vertices' raster positions at each key ([`crate::shaded::GridBlur`]). Times are
//! the scene's own (RIB `MotionBegin` times, within `Shutter`); before the first key and after
//! the last, the end keys hold.

use glam::{Mat4, Vec3};

/// The keys `(a, b)` around time `t` among increasing `times`, and the weight of `b` in `[0, 1]`
/// (`a == b` outside the keys or with one key). Never NaN: equal neighbouring times (which the
/// scene builder refuses) give the later key.
#[inline]
pub fn segment(times: &[f32], t: f32) -> (usize, usize, f32) {
    let n = times.len();
    // NaN compares false: it takes the first key.
    if n < 2 || t.partial_cmp(&times[0]) != Some(std::cmp::Ordering::Greater) {
        return (0, 0, 0.0);
    }
    if t >= times[n - 1] {
        return (n - 1, n - 1, 0.0);
    }
    // Keys are few (a handful): a linear scan beats a binary search.
    let b = times.iter().position(|&k| k > t).unwrap_or(n - 1).max(1);
    let a = b - 1;
    let span = times[b] - times[a];
    let w = if span > 0.0 { ((t - times[a]) / span).clamp(0.0, 1.0) } else { 1.0 };
    (a, b, w)
}

/// The blend of `keys` (one per time) at time `t`.
pub fn blend_matrices(times: &[f32], keys: &[Mat4], t: f32) -> Mat4 {
    let (a, b, w) = segment(times, t);
    match (keys.get(a), keys.get(b)) {
        (Some(&ma), Some(&mb)) if w > 0.0 => ma * (1.0 - w) + mb * w,
        (Some(&ma), _) => ma,
        _ => Mat4::IDENTITY,
    }
}

/// Linear blend of two points (`w` = 0 gives `a`), the one formula every stage uses so that
/// bounds and samples agree.
#[inline(always)]
pub fn lerp3(a: Vec3, b: Vec3, w: f32) -> Vec3 {
    a + (b - a) * w
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn segment_clamps_outside_and_blends_inside() {
        let t = [0.0, 0.5, 1.0];
        assert_eq!(segment(&t, -1.0), (0, 0, 0.0));
        assert_eq!(segment(&t, 2.0), (2, 2, 0.0));
        assert_eq!(segment(&t, 0.25), (0, 1, 0.5));
        assert_eq!(segment(&t, 0.75), (1, 2, 0.5));
        assert_eq!(segment(&[3.0], 7.0), (0, 0, 0.0));
        let (_, _, w) = segment(&t, f32::NAN);
        assert!(!w.is_nan());
    }

    #[test]
    fn matrices_blend_piecewise_linearly() {
        let keys = [Mat4::from_translation(Vec3::ZERO), Mat4::from_translation(Vec3::X * 2.0)];
        let m = blend_matrices(&[0.0, 1.0], &keys, 0.5);
        assert!((m.transform_point3(Vec3::ZERO) - Vec3::X).length() < 1e-6);
    }
}
