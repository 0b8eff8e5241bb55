//! Shaded grids in raster space: what the hider samples, and what travels between buckets (as
//! forwarded micropolygons, JUNK on a farm). Shading is never redone: only these travel.

use crate::attrs::LodWindow;
use crate::math::Rect;
use glam::{Vec2, Vec3};
use serde::{Deserialize, Serialize};

/// A stable identity for everything derived from a primitive: scene-order id plus split path.
///
/// The hider breaks equal depths and orders transparent layers by this key, never by arrival
/// order, so output does not depend on which worker or thread did what first.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct PrimKey {
    /// Primitive id in scene order (the n-th primitive made from the RIB).
    pub id: u32,
    /// Split path: a leading 1 bit, then one bit per binary split (0 = first child). Splits into
    /// more than two children use several bits. Depth is capped so this never overflows.
    pub path: u64,
}

impl PrimKey {
    /// The key of an unsplit primitive.
    pub fn root(id: u32) -> Self {
        PrimKey { id, path: 1 }
    }
    /// Number of path bits used.
    pub fn depth(&self) -> u32 {
        63 - self.path.leading_zeros()
    }
    /// The key of child `index` of `count` children (`count` ≤ 16). Saturates at depth 60:
    /// deeper children share their parent's path, which only costs tie-break uniqueness.
    pub fn child(&self, index: u32, count: u32) -> Self {
        let bits = 32 - count.saturating_sub(1).max(1).leading_zeros();
        if self.depth() + bits > 60 {
            return *self;
        }
        PrimKey { id: self.id, path: (self.path << bits) | u64::from(index) }
    }
}

/// A diced, shaded grid projected to raster space.
///
/// Vertices are row-major, `(nu+1) × (nv+1)`; `pos` holds raster x, y and camera-space depth z.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ShadedGrid {
    /// Identity of the primitive piece this grid was diced from.
    pub key: PrimKey,
    /// Micropolygons along u.
    pub nu: u32,
    /// Micropolygons along v.
    pub nv: u32,
    /// Raster position and depth per vertex.
    pub pos: Vec<Vec3>,
    /// Ci per vertex.
    pub ci: Vec<Vec3>,
    /// Oi per vertex.
    pub oi: Vec<Vec3>,
    /// The frame's output variables per vertex, `HiderConfig::aov_stride` floats each (empty in
    /// a frame without AOVs; see [`crate::aov`]).
    #[serde(default)]
    pub aov: Vec<f32>,
    /// Per micropolygon: false when culled (back-facing with Sides 1, or clipped). Empty means
    /// all visible.
    pub visible: Vec<bool>,
    /// Matte object: occludes but contributes nothing (alpha 0, color 0).
    pub matte: bool,
    /// Smooth (Gouraud) interpolation of Ci/Oi; otherwise constant per micropolygon.
    pub smooth: bool,
    /// Raster bound of all visible micropolygons (x, y).
    pub bound: Rect,
    /// Number, in the grid as diced, of micropolygon (0, 0) here. A piece cut out for a later
    /// bucket ([`ShadedGrid::piece_into`]) keeps its micropolygons' numbers, which the hider's
    /// tie-break uses: micropolygon (iu, iv) here is `first_mp + iv * mp_stride + iu` there.
    pub first_mp: u32,
    /// Micropolygons per row of the grid as diced (`nu` for a whole grid).
    pub mp_stride: u32,
    /// Level-of-detail transition: only samples whose level-of-detail number lies in the
    /// window see this grid (`None`: all of them).
    pub lod: Option<LodWindow>,
    /// The solid leaf this grid's surface bounds (see [`crate::csg`]), if any.
    pub solid: Option<u32>,
    /// Motion keys and lens of a frame with motion blur or depth of field (`None` otherwise:
    /// the grid is where `pos` says at every sample).
    #[serde(default)]
    pub blur: Option<Box<GridBlur>>,
}

/// What a grid needs for motion blur and depth of field: its vertices at the later motion keys
/// and the frame's lens. Shading happened once, at the first key; only positions move.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GridBlur {
    /// Key times (increasing); `times[0]` is `ShadedGrid::pos`'s. One time: no motion.
    pub times: Vec<f32>,
    /// Raster positions and depths at keys `1..times.len()`, key after key, each laid out as
    /// `ShadedGrid::pos`.
    pub keys: Vec<Vec3>,
    /// The lens, when the frame has depth of field.
    pub lens: Option<crate::lens::Lens>,
    /// Forwarded along a chain of buckets, this copy leads its row: the bucket it reaches
    /// passes it down as well as right (`render::routing::forward_chained`).
    #[serde(default)]
    pub leads: bool,
}

impl GridBlur {
    /// Grows a raster rectangle holding `z`-deep points (depths `zmin..=zmax`) by the lens's
    /// circle of confusion there.
    #[inline]
    pub fn widen(&self, r: Rect, zmin: f32, zmax: f32) -> Rect {
        match &self.lens {
            Some(lens) if !r.is_empty() => {
                let (rx, ry) = lens.max_radius_over(zmin, zmax);
                r.grown(rx, ry)
            }
            _ => r,
        }
    }
}

impl ShadedGrid {
    /// Vertices per row.
    #[inline]
    pub fn row(&self) -> usize {
        self.nu as usize + 1
    }
    /// The nearest and farthest finite vertex depths (infinity and minus infinity when there is
    /// none).
    pub fn depth_range(&self) -> (f32, f32) {
        let keys = self.blur.as_ref().map_or(&[][..], |b| &b.keys[..]);
        self.pos.iter().chain(keys).filter(|p| p.z.is_finite()).fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), p| (lo.min(p.z), hi.max(p.z)))
    }
    /// The nearest finite vertex depth (infinity when there is none).
    pub fn nearest_depth(&self) -> f32 {
        self.depth_range().0
    }
    /// True when micropolygon `i` (row-major over `nu × nv`) is to be sampled.
    #[inline]
    pub fn is_visible(&self, i: usize) -> bool {
        self.visible.is_empty() || self.visible[i]
    }
    /// Raster bound (x, y) of micropolygon (`iu`, `iv`)'s four corners, visible or not: over
    /// the whole shutter and widened by the circle of confusion when the grid is blurred.
    #[inline]
    pub fn micropolygon_bound(&self, iu: usize, iv: usize) -> Rect {
        let row = self.row();
        let corners = [iv * row + iu, iv * row + iu + 1, (iv + 1) * row + iu, (iv + 1) * row + iu + 1];
        let mut r = Rect::EMPTY;
        for k in corners {
            r.extend(Vec2::new(self.pos[k].x, self.pos[k].y));
        }
        if let Some(b) = &self.blur {
            return self.blurred_bound(b, corners, r);
        }
        r
    }
    /// [`Self::micropolygon_bound`] of a blurred grid, from the first key's rectangle `r`.
    fn blurred_bound(&self, b: &GridBlur, corners: [usize; 4], mut r: Rect) -> Rect {
        let n = self.pos.len();
        let (mut zmin, mut zmax) = (f32::INFINITY, f32::NEG_INFINITY);
        for key in std::iter::once(&self.pos[..]).chain(b.keys.chunks_exact(n.max(1))) {
            for k in corners {
                let p = key[k];
                r.extend(Vec2::new(p.x, p.y));
                zmin = zmin.min(p.z);
                zmax = zmax.max(p.z);
            }
        }
        b.widen(r, zmin, zmax)
    }
    /// Recomputes [`ShadedGrid::bound`] from the visible micropolygons.
    pub fn compute_bound(&mut self) {
        let mut r = Rect::EMPTY;
        for iv in 0..self.nv as usize {
            for iu in 0..self.nu as usize {
                if self.is_visible(iv * self.nu as usize + iu) {
                    r = r.union(&self.micropolygon_bound(iu, iv));
                }
            }
        }
        self.bound = r;
    }
    /// Number, in the grid as diced, of micropolygon `i` (row-major over `nu × nv`) of this one.
    #[inline]
    pub fn diced_index(&self, i: usize) -> u32 {
        let nu = self.nu.max(1) as usize;
        self.first_mp + ((i / nu) * self.mp_stride as usize + i % nu) as u32
    }
    /// True when the micropolygon numbering is consistent: rows no longer than the diced grid's.
    pub fn indexing_ok(&self) -> bool {
        self.mp_stride >= self.nu && u64::from(self.first_mp) + u64::from(self.nv.saturating_sub(1)) * u64::from(self.mp_stride) + u64::from(self.nu) <= u64::from(u32::MAX)
    }
    /// Writes the micropolygons `iu0..iu1` × `iv0..iv1` (columns, rows) into `out` as a grid of
    /// their own: their vertices, colours and visibility copied, the bound recomputed, their
    /// numbers kept. What a later bucket needs of a grid that only grazes it, for a fraction of
    /// the bytes. The ranges must lie inside the grid and be non-empty.
    pub fn piece_into(&self, (iu0, iu1): (u32, u32), (iv0, iv1): (u32, u32), out: &mut ShadedGrid) {
        debug_assert!(iu0 < iu1 && iu1 <= self.nu && iv0 < iv1 && iv1 <= self.nv);
        let row = self.row();
        let (u0, u1, v0, v1) = (iu0 as usize, iu1 as usize, iv0 as usize, iv1 as usize);
        out.key = self.key;
        out.nu = iu1 - iu0;
        out.nv = iv1 - iv0;
        out.matte = self.matte;
        out.smooth = self.smooth;
        out.lod = self.lod;
        out.solid = self.solid;
        out.first_mp = self.first_mp + iv0 * self.mp_stride + iu0;
        out.mp_stride = self.mp_stride;
        let copy_rows = |src: &[Vec3], dst: &mut Vec<Vec3>| {
            dst.clear();
            if !src.is_empty() {
                for v in v0..=v1 {
                    dst.extend_from_slice(&src[v * row + u0..=v * row + u1]);
                }
            }
        };
        copy_rows(&self.pos, &mut out.pos);
        out.blur = self.blur.as_ref().map(|b| {
            let n = self.pos.len().max(1);
            let mut keys = Vec::with_capacity(b.keys.len() / n * out.pos.len().max(1));
            let mut rows = Vec::new();
            for key in b.keys.chunks_exact(n) {
                copy_rows(key, &mut rows);
                keys.extend_from_slice(&rows);
            }
            Box::new(GridBlur { times: b.times.clone(), keys, lens: b.lens, leads: b.leads })
        });
        copy_rows(&self.ci, &mut out.ci);
        copy_rows(&self.oi, &mut out.oi);
        out.aov.clear();
        if !self.aov.is_empty() {
            let stride = self.aov.len() / self.pos.len().max(1);
            for v in v0..=v1 {
                out.aov.extend_from_slice(&self.aov[(v * row + u0) * stride..(v * row + u1 + 1) * stride]);
            }
        }
        out.visible.clear();
        if !self.visible.is_empty() {
            let nu = self.nu as usize;
            for v in v0..v1 {
                out.visible.extend_from_slice(&self.visible[v * nu + u0..v * nu + u1]);
            }
        }
        out.compute_bound();
    }
    /// Approximate heap size in bytes (for junk accounting).
    pub fn byte_size(&self) -> usize {
        self.pos.len() * 36 + self.aov.len() * 4 + self.blur.as_ref().map_or(0, |b| b.keys.len() * 12) + self.visible.len() + 64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn child_keys_are_distinct_and_ordered() {
        let k = PrimKey::root(7);
        let a = k.child(0, 2);
        let b = k.child(1, 2);
        assert!(a < b && a != k && a.depth() == 1);
        let q: Vec<_> = (0..4).map(|i| k.child(i, 4)).collect();
        assert!(q.windows(2).all(|w| w[0] < w[1]));
    }

    #[test]
    fn deep_split_paths_saturate_instead_of_overflowing() {
        let mut k = PrimKey::root(1);
        for _ in 0..200 {
            k = k.child(1, 2);
        }
        assert!(k.depth() <= 60);
    }
}
