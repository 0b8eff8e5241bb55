//! Filtered lookups in one face of a mipmapped texture.
//!
//! A lookup's footprint is a parallelogram in (s, t): its centre and two edge vectors (the
//! change of (s, t) over one grid step along u and along v, or the four-point form's edges),
//! scaled by `swidth`/`twidth`, widened by `sblur`/`tblur` (fractions of the texture).
//!
//! - **gaussian** (the default): an elliptical weighted average (Heckbert's EWA, as pbrt-v4's
//!   `MIPMap` does it). The ellipse's axes are the footprint's vectors; a texel of
//!   reconstruction is added so magnified textures stay smooth; the level is chosen so the
//!   ellipse's minor axis covers about a texel, the eccentricity is capped at
//!   [`MAX_ANISOTROPY`] (by widening the minor axis), and the results at the two nearest levels
//!   are blended.
//! - **box**: the area-weighted average over the footprint's bounding box (at least one texel
//!   wide, so magnification is bilinear interpolation), at the level where the box's shorter
//!   side is about a texel (its longer side at most [`MAX_ANISOTROPY`] times that), blended
//!   between the two nearest levels.
//!
//! Both are deterministic sums in a fixed order over the texels. Texels past the edge follow the
//! file's wrap modes; `black` contributes zero.

use super::cache::{TextureCache, Tile};
use super::format::{TILE, TextureHeader};
use super::make::wrap_index;
use super::{TextureError, Wrap};

/// The largest ratio of an ellipse's major to minor axis before its minor axis is widened.
pub const MAX_ANISOTROPY: f32 = 16.0;

/// Which filter weights texels.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum FilterKind {
    /// Elliptical gaussian (EWA).
    #[default]
    Gaussian,
    /// Area-weighted box.
    Box,
}

/// The options of one `texture()` or `environment()` call.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LookupOptions {
    /// First channel read.
    pub first: usize,
    /// Blur along s, as a fraction of the texture.
    pub sblur: f32,
    /// Blur along t.
    pub tblur: f32,
    /// Footprint scale along s.
    pub swidth: f32,
    /// Footprint scale along t.
    pub twidth: f32,
    /// The value of channels the texture does not have.
    pub fill: f32,
    /// Filter.
    pub filter: FilterKind,
}

impl Default for LookupOptions {
    fn default() -> Self {
        LookupOptions { first: 0, sblur: 0.0, tblur: 0.0, swidth: 1.0, twidth: 1.0, fill: 0.0, filter: FilterKind::Gaussian }
    }
}

impl FilterKind {
    /// From a lookup's `"filter"` name (`"ewa"` is the gaussian).
    pub fn from_name(name: &str) -> Option<FilterKind> {
        Some(match name {
            "box" => FilterKind::Box,
            "gaussian" | "ewa" => FilterKind::Gaussian,
            _ => return None,
        })
    }
    /// The name.
    pub fn name(self) -> &'static str {
        match self {
            FilterKind::Box => "box",
            FilterKind::Gaussian => "gaussian",
        }
    }
}

/// One filter for every lookup of a frame, replacing what shaders ask for (`reyes sweep
/// --texture-filter`, `reyes render --texture-filter`): the kind, and a factor on the
/// footprint (`swidth`/`twidth`; 0 turns the minification filter off).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ForcedFilter {
    /// Filter kind.
    pub kind: FilterKind,
    /// Factor on each lookup's widths.
    pub width: f32,
}

impl ForcedFilter {
    /// `kind[:width]`, as `gaussian:0.5` or `box`.
    pub fn parse(spec: &str) -> Result<ForcedFilter, String> {
        let (name, width) = spec.split_once(':').unwrap_or((spec, "1"));
        let kind = FilterKind::from_name(name).ok_or_else(|| format!("texture filter {name:?}: expected box or gaussian"))?;
        let width: f32 = width.parse().map_err(|_| format!("texture filter {spec:?}: the width {width:?} is not a number"))?;
        if !(width >= 0.0 && width.is_finite()) {
            return Err(format!("texture filter {spec:?}: the width must be 0 or more"));
        }
        Ok(ForcedFilter { kind, width })
    }
    /// `kind:width`.
    pub fn label(&self) -> String {
        format!("{}:{}", self.kind.name(), self.width)
    }
    /// `options` with this filter.
    pub fn apply(&self, options: &LookupOptions) -> LookupOptions {
        LookupOptions { filter: self.kind, swidth: options.swidth * self.width, twidth: options.twidth * self.width, ..*options }
    }
}

/// A lookup's footprint: centre and the two edge vectors, all in (s, t).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Footprint {
    /// Centre.
    pub st: [f32; 2],
    /// Change of (s, t) along the first direction.
    pub a: [f32; 2],
    /// Change of (s, t) along the second.
    pub b: [f32; 2],
}

impl Footprint {
    /// The footprint of the four-point form: corners (s1,t1) (s2,t2) (s3,t3) (s4,t4) in RSL's
    /// order (the second across from the first, the third below it).
    pub fn from_corners(c: [[f32; 2]; 4]) -> Footprint {
        let mean = |k: usize| (c[0][k] + c[1][k] + c[2][k] + c[3][k]) * 0.25;
        let a = |k: usize| ((c[1][k] - c[0][k]) + (c[3][k] - c[2][k])) * 0.5;
        let b = |k: usize| ((c[2][k] - c[0][k]) + (c[3][k] - c[1][k])) * 0.5;
        Footprint { st: [mean(0), mean(1)], a: [a(0), a(1)], b: [b(0), b(1)] }
    }
}

/// Reads texels of one file through the cache, keeping the last few tiles at hand so a
/// lookup takes the cache's lock once per tile, not once per texel.
pub struct TexelReader<'a> {
    cache: &'a TextureCache,
    file: u32,
    header: &'a TextureHeader,
    recent: [Option<(u32, u32, Tile)>; 4],
    next: usize,
}

impl<'a> TexelReader<'a> {
    /// A reader of `file` (id in `cache`).
    pub fn new(cache: &'a TextureCache, file: u32, header: &'a TextureHeader) -> TexelReader<'a> {
        TexelReader { cache, file, header, recent: [None, None, None, None], next: 0 }
    }

    /// The header.
    pub fn header(&self) -> &'a TextureHeader {
        self.header
    }

    /// Adds `weight` × texel (x, y) of directory `image` (whose tiles are `tiles_x` across)
    /// into `sum`, channels `first..first + sum.len()`.
    #[inline]
    #[allow(clippy::too_many_arguments)]
    fn accumulate(&mut self, image: u32, tiles_x: u32, x: u32, y: u32, weight: f32, first: usize, sum: &mut [f32]) -> Result<(), TextureError> {
        let index = (y / TILE) * tiles_x + x / TILE;
        let slot = match self.recent.iter().position(|r| matches!(r, Some((i, t, _)) if *i == image && *t == index)) {
            Some(k) => k,
            None => {
                let tile = self.cache.tile(self.file, self.header, image, index)?;
                let k = self.next;
                self.recent[k] = Some((image, index, tile));
                self.next = (k + 1) % self.recent.len();
                k
            }
        };
        let Some((_, _, tile)) = &self.recent[slot] else { return Ok(()) };
        let channels = self.header.channels;
        let at = (((y % TILE) * TILE + x % TILE) as usize) * channels;
        let end = channels.min(first + sum.len());
        if let Some(texel) = tile.get(at + first..at + end.max(first)) {
            for (s, v) in sum.iter_mut().zip(texel) {
                *s += weight * v;
            }
        }
        Ok(())
    }
}

/// Filters face `face` of the reader's texture over `fp` into `out` (its channels from
/// `options.first`; channels the file lacks get `options.fill`).
pub fn filter_face(reader: &mut TexelReader, face: usize, fp: &Footprint, options: &LookupOptions, out: &mut [f32]) -> Result<(), TextureError> {
    let header = reader.header();
    let (swrap, twrap) = (header.swrap, header.twrap);
    let levels = header.levels_per_face;
    let Some(base) = header.level(face, 0) else { return Ok(()) };
    let (w0, h0) = (base.width as f32, base.height as f32);
    let present = header.channels.saturating_sub(options.first).min(out.len());
    out.fill(0.0);
    if !(fp.st[0].is_finite() && fp.st[1].is_finite()) {
        out[present..].fill(options.fill);
        return Ok(());
    }
    let clean = |v: f32| if v.is_finite() { v } else { 0.0 };
    let a = [clean(fp.a[0]) * options.swidth, clean(fp.a[1]) * options.twidth];
    let b = [clean(fp.b[0]) * options.swidth, clean(fp.b[1]) * options.twidth];
    let (sblur, tblur) = (options.sblur.max(0.0), options.tblur.max(0.0));
    let mut level_sum = [0.0f32; 16];
    let n = present.min(level_sum.len());
    let (lod, weights) = match options.filter {
        FilterKind::Gaussian => {
            // Axis lengths in level-0 texels, blur added in quadrature.
            let texels = |v: [f32; 2]| ((v[0] * w0).powi(2) + (v[1] * h0).powi(2)).sqrt();
            let blur = ((sblur * w0).powi(2) + (tblur * h0).powi(2)).sqrt();
            let (mut major, mut minor) = (texels(a).max(texels(b)), texels(a).min(texels(b)));
            major = (major * major + blur * blur).sqrt();
            minor = (minor * minor + blur * blur).sqrt();
            if minor * MAX_ANISOTROPY < major {
                minor = major / MAX_ANISOTROPY;
            }
            (minor.max(1e-8).log2().max(0.0), None)
        }
        FilterKind::Box => {
            let hs = 0.5 * (a[0].abs() + b[0].abs()) + 0.5 * sblur;
            let ht = 0.5 * (a[1].abs() + b[1].abs()) + 0.5 * tblur;
            let (es, et) = (2.0 * hs * w0, 2.0 * ht * h0);
            let (short, long) = (es.min(et), es.max(et));
            (short.max(long / MAX_ANISOTROPY).max(1e-8).log2().max(0.0), Some((hs, ht)))
        }
    };
    let last = levels.saturating_sub(1);
    let lower = (lod.floor() as usize).min(last);
    let upper = (lower + 1).min(last);
    let blend = if upper == lower { 0.0 } else { (lod - lower as f32).clamp(0.0, 1.0) };
    for (level, share) in [(lower, 1.0 - blend), (upper, blend)] {
        if share <= 0.0 {
            continue;
        }
        let image = (face * levels + level) as u32;
        let Some(info) = header.level(face, level) else { continue };
        let (w, h, tiles_x) = (info.width, info.height, info.tiles_x);
        level_sum[..n].fill(0.0);
        let total = match weights {
            None => ewa(reader, image, (w, h, tiles_x), (swrap, twrap), fp.st, a, b, (sblur, tblur), options.first, &mut level_sum[..n])?,
            Some((hs, ht)) => area_box(reader, image, (w, h, tiles_x), (swrap, twrap), fp.st, (hs, ht), options.first, &mut level_sum[..n])?,
        };
        if total > 0.0 {
            for (o, s) in out.iter_mut().zip(&level_sum[..n]) {
                *o += share * s / total;
            }
        }
    }
    out[present..].fill(options.fill);
    Ok(())
}

/// The elliptical gaussian at one level; returns the sum of weights.
#[allow(clippy::too_many_arguments)]
fn ewa(
    reader: &mut TexelReader,
    image: u32,
    (w, h, tiles_x): (u32, u32, u32),
    (swrap, twrap): (Wrap, Wrap),
    st: [f32; 2],
    a: [f32; 2],
    b: [f32; 2],
    (sblur, tblur): (f32, f32),
    first: usize,
    sum: &mut [f32],
) -> Result<f32, TextureError> {
    let (wf, hf) = (w as f32, h as f32);
    let (s, t) = (st[0] * wf - 0.5, st[1] * hf - 0.5);
    let (ax, ay, bx, by) = (a[0] * wf, a[1] * hf, b[0] * wf, b[1] * hf);
    // Covariance of the footprint plus a texel of reconstruction and the blur.
    let cxx = ax * ax + bx * bx + 1.0 + (sblur * wf).powi(2);
    let cyy = ay * ay + by * by + 1.0 + (tblur * hf).powi(2);
    let mut cxy = ax * ay + bx * by;
    // Cap the eccentricity: widen the ellipse until its axes' ratio is at most MAX_ANISOTROPY.
    let trace = cxx + cyy;
    let det = (cxx * cyy - cxy * cxy).max(0.0);
    let disc = (trace * trace * 0.25 - det).max(0.0).sqrt();
    let (l1, l2) = (trace * 0.5 + disc, (trace * 0.5 - disc).max(0.0));
    let floor = l1 / (MAX_ANISOTROPY * MAX_ANISOTROPY);
    let (mut cxx, mut cyy) = (cxx, cyy);
    if l2 < floor {
        // Adding (floor - l2) to both variances raises the smallest eigenvalue to floor.
        cxx += floor - l2;
        cyy += floor - l2;
    }
    // Keep very long ellipses (a grazing plane) within a bounded number of texels.
    let limit = (wf.max(hf) * 0.5).max(1.0).powi(2) + 1.0;
    let scale = (cxx.max(cyy) / limit).max(1.0);
    cxx /= scale;
    cyy /= scale;
    cxy /= scale;
    // Shrinking must not leave the minor axis under a texel (no texel centre could fall inside).
    let reconstruction = (1.0 - cxx.min(cyy)).max(0.0);
    cxx += reconstruction;
    cyy += reconstruction;
    let det = cxx * cyy - cxy * cxy;
    if det <= 0.0 || !det.is_finite() {
        return Ok(0.0);
    }
    // The quadratic form of the inverse covariance: r² = A dx² + B dx dy + C dy².
    let (qa, qb, qc) = (cyy / det, -2.0 * cxy / det, cxx / det);
    let (rx, ry) = (cxx.sqrt(), cyy.sqrt());
    let (x0, x1) = ((s - rx).ceil() as i64, (s + rx).floor() as i64);
    let (y0, y1) = ((t - ry).ceil() as i64, (t + ry).floor() as i64);
    let edge = (-2.0f32).exp();
    let mut total = 0.0;
    for y in y0..=y1 {
        let Some(ty) = wrap_index(y, h, twrap) else {
            // Black: the weight counts, the texel adds nothing.
            for x in x0..=x1 {
                let (dx, dy) = (x as f32 - s, y as f32 - t);
                let r2 = qa * dx * dx + qb * dx * dy + qc * dy * dy;
                if r2 < 1.0 {
                    total += (-2.0 * r2).exp() - edge;
                }
            }
            continue;
        };
        let dy = y as f32 - t;
        for x in x0..=x1 {
            let dx = x as f32 - s;
            let r2 = qa * dx * dx + qb * dx * dy + qc * dy * dy;
            if r2 >= 1.0 {
                continue;
            }
            let weight = (-2.0 * r2).exp() - edge;
            total += weight;
            if let Some(tx) = wrap_index(x, w, swrap) {
                reader.accumulate(image, tiles_x, tx, ty, weight, first, sum)?;
            }
        }
    }
    Ok(total)
}

/// The area-weighted box at one level; returns the sum of weights.
#[allow(clippy::too_many_arguments)]
fn area_box(
    reader: &mut TexelReader,
    image: u32,
    (w, h, tiles_x): (u32, u32, u32),
    (swrap, twrap): (Wrap, Wrap),
    st: [f32; 2],
    (hs, ht): (f32, f32),
    first: usize,
    sum: &mut [f32],
) -> Result<f32, TextureError> {
    let (wf, hf) = (w as f32, h as f32);
    // At least one texel wide (bilinear when magnified), at most the whole texture.
    let half_x = (hs * wf).clamp(0.5, wf * 0.5 + 0.5);
    let half_y = (ht * hf).clamp(0.5, hf * 0.5 + 0.5);
    let (cx, cy) = (st[0] * wf, st[1] * hf);
    let (xa, xb, ya, yb) = (cx - half_x, cx + half_x, cy - half_y, cy + half_y);
    let mut total = 0.0;
    for y in ya.floor() as i64..yb.ceil() as i64 {
        let wy = ((y + 1) as f32).min(yb) - (y as f32).max(ya);
        if wy <= 0.0 {
            continue;
        }
        let ty = wrap_index(y, h, twrap);
        for x in xa.floor() as i64..xb.ceil() as i64 {
            let wx = ((x + 1) as f32).min(xb) - (x as f32).max(xa);
            if wx <= 0.0 {
                continue;
            }
            let weight = wx * wy;
            total += weight;
            if let (Some(tx), Some(ty)) = (wrap_index(x, w, swrap), ty) {
                reader.accumulate(image, tiles_x, tx, ty, weight, first, sum)?;
            }
        }
    }
    Ok(total)
}
