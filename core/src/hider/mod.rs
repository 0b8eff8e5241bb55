//! Sampling and hiding for one bucket: stratified jittered sample positions that are a pure
//! function of (pixel, sample index, seed); an opaque z-buffer, or depth-sorted visible-point
//! lists when the frame has transparency; reconstruction of the bucket's pixels with the filter.
//!
//! The bucket's life:
//! - [`BucketHider::begin`] prepares the reusable scratch for one bucket (no allocation once
//!   warmed up to the bucket size).
//! - [`BucketHider::sample`] samples every visible micropolygon of a grid that overlaps the
//!   bucket's sample region; equal depths are broken by `ShadedGrid::key` then micropolygon index.
//! - [`BucketHider::resolve`] filters the bucket's own pixels.
//!
//! Layout: the sample region (bucket grown by [`sample_margin`]) is one grid of strata,
//! `samples_x` per pixel across and `samples_y` down, stored row-major. A micropolygon's raster
//! bound maps to a rectangle of strata directly, so only samples that can be inside it are tested,
//! and only strata within the filter's reach of a bucket pixel ([`reach_margin`]) are sampled.
//! Positions are kept relative to the region's top-left corner: small numbers, so the f32 jitter
//! keeps its resolution anywhere in a large image.
//!
//! Occlusion culling: where a sample keeps only its nearest opaque hit, a grid whose every
//! reachable stratum already holds a strictly nearer one is skipped whole (it could not change a
//! bit).
//!
//! Determinism: what a sample holds depends only on the *set* of hits it received. Opaque hits
//! are kept by the smallest (z, key, micropolygon index); visible points are sorted by the same
//! order (then by their colour bits) before compositing; filtering sums samples in a fixed order.

mod blur;
mod blur_pattern;
mod filtering;
mod jitter;
mod raster;

pub use jitter::{mix64, salted_jitter, salted_lod_number, sample_hash, sample_jitter, sample_salt};

use crate::attrs::LodWindow;
use crate::filter::{Filter, FilterKind, FilterTable};
use crate::math::Rect;
use crate::shaded::{PrimKey, ShadedGrid};
use filtering::{PixelSum, Scatter};
use glam::{Vec3, Vec4};
use raster::{Chunk, Kernel, LANES, Triangle, lane_mask, strata_range};
use serde::{Deserialize, Serialize};

/// Largest number of strata per pixel along one axis; larger requests are clamped.
pub const MAX_SAMPLES_PER_AXIS: u32 = 64;
/// Largest sample margin (pixels) around a bucket; wider filters are clamped to it.
pub const MAX_MARGIN: u32 = 16;

/// How the z output combines the depths of a pixel's samples.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum DepthFilter {
    /// Nearest depth of the samples (default).
    #[default]
    Min,
    /// Midpoint of the two nearest surfaces.
    Midpoint,
    /// Largest.
    Max,
    /// Average.
    Average,
}

/// Per-frame hider settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct HiderConfig {
    /// PixelSamples x (≥ 1).
    pub samples_x: u32,
    /// PixelSamples y (≥ 1).
    pub samples_y: u32,
    /// `Hider "hidden" "jitter"` (default on).
    pub jitter: bool,
    /// Seed mixed into every sample position hash (per frame).
    pub seed: u32,
    /// The pixel filter.
    pub filter: Filter,
    /// The frame uses partial opacity or solids: keep depth-sorted visible-point lists.
    pub transparency: bool,
    /// The frame's solids (empty when it has none).
    pub solids: crate::csg::SolidTable,
    /// How z output is formed.
    pub depth_filter: DepthFilter,
    /// Near clipping depth: samples nearer than this are not taken.
    pub near: f32,
    /// Far clipping depth.
    pub far: f32,
    /// Motion blur and depth of field (`None`: neither, and the hider runs its sharp path).
    #[serde(default)]
    pub blur: Option<BlurConfig>,
    /// Floats of output variables per sample ([`crate::aov::FrameAovs::stride`]; 0: none, and
    /// nothing of them is kept).
    #[serde(default)]
    pub aov_stride: u32,
}

/// The frame's blur: what chooses the hider's blurred variant (the private `blur` module).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct BlurConfig {
    /// Shutter open and close times (equal: no motion).
    pub shutter: [f32; 2],
    /// Some primitive moves within the shutter.
    pub motion: bool,
    /// The lens, for depth of field.
    pub lens: Option<crate::lens::Lens>,
}

/// A bucket's filtered pixels: premultiplied RGBA and depth, row-major.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct BucketPixels {
    /// Leftmost pixel column.
    pub x0: u32,
    /// Top pixel row.
    pub y0: u32,
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// RGBA per pixel, premultiplied, linear.
    pub rgba: Vec<[f32; 4]>,
    /// Depth per pixel (f32::INFINITY where nothing was hit).
    pub z: Vec<f32>,
    /// Output variables per pixel, `HiderConfig::aov_stride` floats each, filtered like colour
    /// (empty in a frame without AOVs).
    #[serde(default)]
    pub aov: Vec<f32>,
}

/// The rows of a shared bucket's band ([`BucketHider::restrict_rows`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Band {
    /// Its pixel rows `[first, end)`, relative to the bucket's top row.
    pub(crate) rows: (usize, usize),
    /// The region's strata rows `[lo, hi]` whose samples can reach them (a superset).
    pub(crate) strata: (usize, usize),
}

/// Counters accumulated by a hider since it was made (for `--stats`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct HiderStats {
    /// Visible micropolygons whose bound met a sample region.
    pub micropolygons: u64,
    /// Point-in-micropolygon tests made.
    pub sample_tests: u64,
    /// Tests that hit (inside, within near/far).
    pub sample_hits: u64,
    /// Grids (or pieces) skipped whole because every sample they could reach already held a
    /// nearer opaque hit ([`BucketHider::set_occlusion_culling`]).
    pub grids_occluded: u64,
    /// Visible points stored in transparency lists.
    pub visible_points: u64,
}

/// A depth no sample of `grid` can be nearer than: barycentric interpolation may round a few
/// units in the last place below the nearest vertex, so the nearest finite vertex depth is
/// lowered by four millionths of the largest magnitude (about thirty such units). Occlusion
/// culling compares against it, strictly.
fn grid_cut(grid: &ShadedGrid) -> f32 {
    let (lo, hi) = grid.depth_range();
    if lo > hi { f32::INFINITY } else { lo - 4e-6 * lo.abs().max(hi.abs()) }
}

/// The sample margin in pixels (x, y) that a bucket adds on each side for `filter`.
///
/// Pixel `p` holds samples in `[p, p+1)`; a bucket pixel's filter reaches `radius` from its
/// centre, so pixels up to `ceil(radius - 0.5)` away can contribute. A point filter needs none.
pub fn sample_margin(filter: &Filter) -> (u32, u32) {
    if filter.is_point() {
        return (0, 0);
    }
    let (rx, ry) = filter.radius();
    let m = |r: f32| ((r - 0.5).ceil().max(0.0) as u32).min(MAX_MARGIN);
    (m(rx), m(ry))
}

/// How far (x, y), in pixels, outside a bucket a sample can still be weighed into one of its
/// pixels: the filter's radius less the half pixel to the outermost centres (at least the
/// pixels' own extent, which a point filter and the fallback to a pixel's own samples use),
/// within [`sample_margin`]. Samples farther out in the margin are never looked at, so the
/// hider does not sample them and a grid need not be forwarded to reach them.
pub fn reach_margin(filter: &Filter) -> (f32, f32) {
    if filter.is_point() {
        return (0.0, 0.0);
    }
    let (rx, ry) = filter.radius();
    let (mx, my) = sample_margin(filter);
    let m = |r: f32, cap: u32| (r.max(0.5) - 0.5).min(cap as f32);
    (m(rx, mx), m(ry, my))
}

/// Sentinel "no list" / "no hit" values.
const NO_POINT: u32 = u32::MAX;
const NO_HIT: u32 = u32::MAX;
/// Written by compositing where only a solid's surface was hit, so that the depth output sees a
/// hit there; nothing reads it as a tie number afterwards.
const SOLID_HIT: u32 = NO_HIT - 1;
/// The full tie order of "no hit": after every real hit ([`tie_key`] never reaches it, as a
/// split path stays below 2^61).
const NO_HIT_ORDER: u128 = u128::MAX;

/// The total tie-break order of a hit after depth: primitive id, split path, micropolygon.
#[inline]
fn tie_key(key: PrimKey, mp: u32) -> u128 {
    (u128::from(key.id) << 96) | (u128::from(key.path) << 32) | u128::from(mp)
}

/// One run of the bucket's compact tie numbers: tie `base + k` stands for micropolygon
/// `first_mp + k` of the grid keyed `key`.
///
/// A sample stores only its 4-byte tie number; equal depths (rare) are resolved by looking the
/// number up here and comparing the full [`tie_key`] order, so the winner is the same whatever
/// order the grids arrive in (the numbers themselves follow arrival order).
#[derive(Clone, Copy, Debug)]
struct TieRun {
    base: u32,
    first_mp: u32,
    key: PrimKey,
}

/// A semi-transparent hit kept for compositing (transparent frames only).
#[derive(Clone, Copy, Debug)]
struct VisPoint {
    z: f32,
    matte: bool,
    next: u32,
    /// The solid leaf plus one, 0 when the point is on no solid.
    solid: u32,
    tie: u128,
    ci: [f32; 3],
    oi: [f32; 3],
}

impl VisPoint {
    /// Depth, then key, then the colour bits: a total order, so sorting is deterministic even
    /// when a scene repeats a key.
    fn order(&self, o: &VisPoint) -> std::cmp::Ordering {
        let bits = |p: &VisPoint| {
            let mut b = [0u32; 8];
            for k in 0..3 {
                b[k] = p.ci[k].to_bits();
                b[k + 3] = p.oi[k].to_bits();
            }
            b[6] = u32::from(p.matte);
            b[7] = p.solid;
            b
        };
        self.z.total_cmp(&o.z).then(self.tie.cmp(&o.tie)).then_with(|| bits(self).cmp(&bits(o)))
    }
}

/// Bytes of per-sample state a parked bucket keeps in an opaque frame (see
/// [`BucketHider::park`]): the nearest depth, its compact tie number and the colour. Positions
/// are rebuilt on resume. For memory budgets such as the farm's early start; kept beside the
/// fields it counts.
pub const PARKED_BYTES_PER_SAMPLE: usize = size_of::<f32>() + size_of::<u32>() + size_of::<[f32; 4]>();

/// Bytes of per-sample state a bucket being sampled holds in an opaque frame: the parked state
/// plus the sample position (split x and y arrays).
pub const BYTES_PER_SAMPLE: usize = PARKED_BYTES_PER_SAMPLE + 2 * size_of::<f32>();

/// Bytes per sample a parked bucket keeps under `cfg`: [`PARKED_BYTES_PER_SAMPLE`], plus the
/// second depth of `DepthFilter::Midpoint` and the list head of transparent frames. (The
/// visible points themselves depend on the scene and are not counted.)
pub fn parked_bytes_per_sample(cfg: &HiderConfig) -> usize {
    let second = if cfg.depth_filter == DepthFilter::Midpoint { size_of::<f32>() } else { 0 };
    let head = if cfg.transparency { size_of::<u32>() } else { 0 };
    PARKED_BYTES_PER_SAMPLE + second + head
}

/// A hider's rebuildable buffers (sample positions, salts, resolve scratch), moved out of a
/// parked bucket by [`BucketHider::park`] and into the next one by [`BucketHider::resume`], so
/// that parking and resuming allocate and free nothing once warmed up.
#[derive(Debug, Default)]
pub struct HiderScratch {
    xs: Vec<f32>,
    ys: Vec<f32>,
    salts: Vec<u64>,
    composite: Vec<[f32; 4]>,
    sorted: Vec<VisPoint>,
    scatter: Scatter,
}

/// Reusable per-bucket sampling state.
#[derive(Debug, Default)]
pub struct BucketHider {
    x0: u32,
    y0: u32,
    x1: u32,
    y1: u32,
    /// Region origin (absolute pixels, may be negative) and size in pixels.
    ox: i64,
    oy: i64,
    margin_x: usize,
    margin_y: usize,
    /// The strata columns and rows of the region whose samples a bucket pixel can use
    /// ([`reach_margin`]): the only ones sampled.
    useful_cols: (usize, usize),
    useful_rows: (usize, usize),
    /// A shared bucket's band ([`BucketHider::restrict_rows`]): its pixel rows (relative to the
    /// bucket's top) and the strata rows that can reach them, one pixel to spare.
    band: Option<Band>,
    region_w: usize,
    region_h: usize,
    /// Strata per pixel and per region row / column.
    sx: usize,
    sy: usize,
    strata_w: usize,
    strata_h: usize,
    transparency: bool,
    track_second: bool,
    /// Jitter on/off and seed of the current bucket (positions are made on first use).
    jitter: bool,
    seed: u32,
    /// The sample buffers of the current bucket are laid out (some grid reached its region).
    prepared: bool,
    /// `xs`, `ys` and `salts` hold the current bucket's positions (false after
    /// [`BucketHider::park`] until they are rebuilt).
    positioned: bool,
    /// Hits taken in the current bucket: none means every buffer is still in its reset state.
    bucket_hits: u64,
    /// Occlusion culling turned off ([`BucketHider::set_occlusion_culling`]).
    no_occlusion_culling: bool,
    /// Per stratum: position relative to the region origin, as separate x and y arrays for the
    /// chunked test, followed by [`LANES`] NaN entries so that a chunk starting at any stratum
    /// can be read whole.
    xs: Vec<f32>,
    ys: Vec<f32>,
    /// [`sample_salt`] per sample index of a pixel.
    salts: Vec<u64>,
    /// Per stratum: nearest opaque hit (its tie number is [`NO_HIT`] when there is none).
    z: Vec<f32>,
    tie: Vec<u32>,
    rgba: Vec<[f32; 4]>,
    /// What the current bucket's tie numbers stand for, by ascending `base`.
    tie_runs: Vec<TieRun>,
    /// The next free tie number.
    next_tie: u32,
    /// Tie numbers available per bucket; 0 means all below [`NO_HIT`]. Tests lower it to
    /// exercise renumbering.
    tie_space: u32,
    /// Per stratum: second-nearest opaque depth (only for `DepthFilter::Midpoint`).
    z2: Vec<f32>,
    /// Per stratum: head of its visible-point list (only in transparent frames).
    heads: Vec<u32>,
    points: Vec<VisPoint>,
    /// The pixel filter, tabulated (rebuilt only when the filter changes).
    table: Option<FilterTable>,
    /// Resolve scratch.
    composite: Vec<[f32; 4]>,
    scatter: Scatter,
    sorted: Vec<VisPoint>,
    /// Which solids the ray being composited is inside.
    walk: crate::csg::SolidWalk,
    stats: HiderStats,
    /// The frame's blur (motion, lens) and the bucket's sample times and lens positions.
    blur: Option<BlurConfig>,
    blur_samples: blur::BlurSamples,
    /// Floats of output variables per sample (0: the frame has none and these stay empty).
    aov_stride: usize,
    /// Per stratum: the output variables of its nearest hit, `aov_stride` floats each.
    aov: Vec<f32>,
    /// Per stratum, transparent frames only: depth and tie order of the hit `aov` holds (the
    /// nearest of every layer, opaque or not).
    aov_nearest: Vec<(f32, u128)>,
}

impl BucketHider {
    /// An empty hider; buffers grow on first use.
    pub fn new() -> Self {
        Self::default()
    }
    /// Starts a bucket covering pixels `x0..x1, y0..y1` (the sample region is that rectangle
    /// grown by the filter radius).
    ///
    /// The sampling layout (strata, margin, transparency lists, second depths) is fixed here;
    /// pass the same `cfg` to [`BucketHider::sample`] and [`BucketHider::resolve`].
    /// Buffers are cleared and resized, never shrunk: after the first bucket of a given size
    /// nothing is allocated.
    pub fn begin(&mut self, cfg: &HiderConfig, x0: u32, y0: u32, x1: u32, y1: u32) {
        (self.x0, self.y0, self.x1, self.y1) = (x0, y0, x1.max(x0), y1.max(y0));
        let (mx, my) = sample_margin(&cfg.filter);
        self.margin_x = mx as usize;
        self.margin_y = my as usize;
        self.ox = i64::from(x0) - i64::from(mx);
        self.oy = i64::from(y0) - i64::from(my);
        self.region_w = (self.x1 - x0) as usize + 2 * self.margin_x;
        self.region_h = (self.y1 - y0) as usize + 2 * self.margin_y;
        if self.x1 == x0 || self.y1 == y0 {
            self.region_w = 0;
            self.region_h = 0;
        }
        self.sx = cfg.samples_x.clamp(1, MAX_SAMPLES_PER_AXIS) as usize;
        self.sy = cfg.samples_y.clamp(1, MAX_SAMPLES_PER_AXIS) as usize;
        self.strata_w = self.region_w * self.sx;
        self.strata_h = self.region_h * self.sy;
        // The pixels' own strata and those within reach of their centres (strata_range keeps
        // every stratum whose extent can hold a sample of the interval, rounding included).
        let (ux, uy) = reach_margin(&cfg.filter);
        let (bw, bh) = ((self.x1 - x0) as f32, (self.y1 - y0) as f32);
        let useful = |m: usize, u: f32, len: f32, s: usize, n: usize| strata_range(m as f32 - u, m as f32 + len + u, s as f32, n).unwrap_or((1, 0));
        self.useful_cols = useful(self.margin_x, ux, bw, self.sx, self.strata_w);
        self.useful_rows = useful(self.margin_y, uy, bh, self.sy, self.strata_h);
        self.band = None;
        self.transparency = cfg.transparency;
        self.track_second = cfg.depth_filter == DepthFilter::Midpoint;
        self.jitter = cfg.jitter;
        self.seed = cfg.seed;
        self.blur = cfg.blur;
        self.aov_stride = cfg.aov_stride as usize;
        self.prepared = false;
        self.positioned = false;
        self.bucket_hits = 0;
        self.tie_runs.clear();
        self.next_tie = 0;
        if self.table.as_ref().map(FilterTable::filter) != Some(&cfg.filter) {
            self.table = Some(FilterTable::new(&cfg.filter));
        }
        self.points.clear();
    }
    /// Sharing a bucket among workers: only the pixel rows `y0..y1` (image rows inside the
    /// bucket begun) will be used, so only the strata rows within their filter's reach (one
    /// pixel to spare) are sampled and filtered. The region, the sample positions and every
    /// sample's value stay the bucket's, so those rows' pixels are the whole bucket's, bit for
    /// bit; [`BucketHider::resolve`] leaves the other rows' pixels unfinished.
    pub fn restrict_rows(&mut self, cfg: &HiderConfig, y0: u32, y1: u32) {
        let (first, end) = (y0.clamp(self.y0, self.y1) - self.y0, y1.clamp(self.y0, self.y1) - self.y0);
        let (_, uy) = reach_margin(&cfg.filter);
        let m = self.margin_y as f32;
        let strata = strata_range(m + first as f32 - uy - 1.0, m + end as f32 + uy + 1.0, self.sy as f32, self.strata_h).unwrap_or((1, 0));
        self.useful_rows = (self.useful_rows.0.max(strata.0), self.useful_rows.1.min(strata.1));
        self.band = Some(Band { rows: (first as usize, end as usize), strata });
    }
    /// Lays out the bucket's sample positions and resets its buffers. Called when the first
    /// grid reaches the sample region: a bucket that no grid reaches (background) skips it,
    /// and [`BucketHider::resolve`] then writes the empty result directly.
    fn prepare(&mut self) {
        self.prepared = true;
        let n = self.strata_w * self.strata_h;
        self.lay_out_positions();
        if let Some(blur) = self.blur {
            self.lay_out_blur(&blur);
        }
        reset(&mut self.z, n, f32::INFINITY);
        reset(&mut self.tie, n, NO_HIT);
        reset(&mut self.rgba, n, [0.0; 4]);
        // Effects on demand: these stay empty (never allocated) unless the frame needs them.
        reset(&mut self.z2, if self.track_second { n } else { 0 }, f32::INFINITY);
        reset(&mut self.heads, if self.transparency { n } else { 0 }, NO_POINT);
        reset(&mut self.aov, n * self.aov_stride, 0.0);
        reset(&mut self.aov_nearest, if self.transparency && self.aov_stride > 0 { n } else { 0 }, (f32::INFINITY, NO_HIT_ORDER));
        self.points.clear();
        self.tie_runs.clear();
        self.next_tie = 0;
    }
    /// Computes the current bucket's sample positions (a pure function of the layout and the
    /// seed, so a parked bucket can drop them and get the same bits back).
    fn lay_out_positions(&mut self) {
        self.positioned = true;
        let n = self.strata_w * self.strata_h;
        // NaN padding after the region: every edge test fails on it, so a chunk overrunning
        // the region hits nothing. (The region itself is overwritten below.)
        reset(&mut self.xs, n + LANES, f32::NAN);
        reset(&mut self.ys, n + LANES, f32::NAN);
        let (sx, sy) = (self.sx, self.sy);
        self.salts.clear();
        self.salts.extend((0..sx * sy).map(|s| sample_salt(s as u32, self.seed)));
        if self.strata_w == 0 {
            // An empty region (chunks of zero would panic): only the padding.
            return;
        }
        // `(k + j) / s` as a product when `1/s` is exact (s a power of two, as 1, 2, 4, 8 are):
        // the same bits, without a division per coordinate. The common case (jittered, powers
        // of two) gets its own copy of the loop, with nothing left to decide per sample.
        let exact_inverse = |s: usize| s.is_power_of_two().then(|| 1.0 / s as f32);
        let (sxf, syf) = (sx as f32, sy as f32);
        match (self.jitter, exact_inverse(sx), exact_inverse(sy)) {
            (true, Some(ix), Some(iy)) => self.place_samples(salted_jitter, |v| v * ix, |v| v * iy),
            (jitter, inv_x, inv_y) => {
                let scale = |s: f32, inv: Option<f32>| {
                    move |v: f32| match inv {
                        Some(i) => v * i,
                        None => v / s,
                    }
                };
                let jitter = move |px, py, salt| if jitter { salted_jitter(px, py, salt) } else { (0.5, 0.5) };
                self.place_samples(jitter, scale(sxf, inv_x), scale(syf, inv_y));
            }
        }
    }
    /// Writes every stratum's position: stratum column `k` (of pixel column `k / sx`) at
    /// `scale_x(k + jx)`, row `r` at `scale_y(r + jy)`, with `(jx, jy)` the jitter of the
    /// sample's pixel and salt, kept inside its pixel ([`inside_pixel`]).
    #[inline(always)]
    fn place_samples(&mut self, jitter: impl Fn(i64, i64, u64) -> (f32, f32), scale_x: impl Fn(f32) -> f32, scale_y: impl Fn(f32) -> f32) {
        let (sx, sy, strata_w, region_w) = (self.sx, self.sy, self.strata_w, self.region_w);
        let rows = self.xs.chunks_exact_mut(strata_w).zip(self.ys.chunks_exact_mut(strata_w)).take(self.strata_h);
        // A shared bucket's band: only the strata rows it samples and filters (the others stay
        // NaN, which no test hits, and are never read).
        let band = self.band.map_or((0, usize::MAX), |b| b.strata);
        for (row, (row_x, row_y)) in rows.enumerate() {
            if row < band.0 || row > band.1 {
                continue;
            }
            let (pixel_row, j) = (row / sy, row % sy);
            let py = self.oy + pixel_row as i64;
            let fy = row as u32 as f32;
            let salts = self.salts.get(j * sx..(j + 1) * sx).unwrap_or_default();
            let pixels = row_x.chunks_exact_mut(sx).zip(row_y.chunks_exact_mut(sx)).take(region_w);
            for (pixel_col, (px_x, px_y)) in pixels.enumerate() {
                let px = self.ox + pixel_col as i64;
                // The stratum column as a float, counted up: the same integers as converting
                // each index (all below 2^24), without a usize conversion per sample.
                let mut col = (pixel_col * sx) as u32 as f32;
                for ((x, y), &salt) in px_x.iter_mut().zip(px_y.iter_mut()).zip(salts) {
                    let (jx, jy) = jitter(px, py, salt);
                    *x = inside_pixel(scale_x(col + jx), pixel_col);
                    *y = inside_pixel(scale_y(fy + jy), pixel_row);
                    col += 1.0;
                }
            }
        }
    }
    /// Parks the current bucket: keeps what its samples hold (depths, tie numbers, colours,
    /// visible points) and hands out everything that can be rebuilt — sample positions, salts
    /// and the resolve scratch — for another bucket to use. Sampling or resolving afterwards
    /// rebuilds the positions first (or call [`BucketHider::resume`]), with the same bits, so a
    /// parked bucket's result is unchanged. Used by the farm's early start, where a worker
    /// holds buckets waiting for their last work.
    pub fn park(&mut self) -> HiderScratch {
        self.positioned = false;
        HiderScratch {
            xs: std::mem::take(&mut self.xs),
            ys: std::mem::take(&mut self.ys),
            salts: std::mem::take(&mut self.salts),
            composite: std::mem::take(&mut self.composite),
            sorted: std::mem::take(&mut self.sorted),
            scatter: std::mem::take(&mut self.scatter),
        }
    }
    /// Takes `scratch` (any hider's, e.g. from [`BucketHider::park`]; its contents do not
    /// matter) as this hider's buffers and rebuilds the parked bucket's positions in it.
    pub fn resume(&mut self, scratch: HiderScratch) {
        self.install_scratch(scratch);
        if self.prepared && !self.positioned {
            self.lay_out_positions();
        }
    }
    /// Takes `scratch` as this hider's buffers without laying anything out (an idle hider: the
    /// next [`BucketHider::begin`] starts afresh).
    pub(crate) fn install_scratch(&mut self, scratch: HiderScratch) {
        let HiderScratch { xs, ys, salts, composite, sorted, scatter } = scratch;
        (self.xs, self.ys, self.salts, self.composite, self.sorted, self.scatter) = (xs, ys, salts, composite, sorted, scatter);
        self.positioned = false;
    }
    /// The hider holds position buffers (it was not parked since they were last used).
    pub fn holds_scratch(&self) -> bool {
        self.xs.capacity() > 0
    }
    /// The first of `count` consecutive tie numbers for micropolygons `first_mp..` of a grid
    /// keyed `key`, renumbering the bucket's live ties when the numbers run out; `None` if even
    /// that leaves too few.
    fn tie_base(&mut self, key: PrimKey, first_mp: u32, count: u64) -> Option<u32> {
        let space = if self.tie_space == 0 { NO_HIT } else { self.tie_space };
        if u64::from(self.next_tie) + count > u64::from(space) {
            self.renumber_ties();
            if u64::from(self.next_tie) + count > u64::from(space) {
                return None;
            }
        }
        let base = self.next_tie;
        self.tie_runs.push(TieRun { base, first_mp, key });
        // Fits: checked against `space` above.
        self.next_tie = base + count as u32;
        Some(base)
    }
    /// Gives the tie numbers still held by samples consecutive new numbers in the same order
    /// (so comparisons through [`BucketHider::tie_order`] are unchanged) and drops the rest.
    /// Only a bucket sampling billions of micropolygons gets here.
    fn renumber_ties(&mut self) {
        let mut live: Vec<u32> = self.tie.iter().copied().filter(|&t| t != NO_HIT).collect();
        live.sort_unstable();
        live.dedup();
        let runs: Vec<TieRun> = live
            .iter()
            .enumerate()
            .map(|(rank, &t)| {
                let old = self.tie_run(t);
                TieRun { base: rank as u32, first_mp: old.map_or(0, |r| r.first_mp + (t - r.base)), key: old.map_or(PrimKey { id: u32::MAX, path: u64::MAX }, |r| r.key) }
            })
            .collect();
        for t in self.tie.iter_mut().filter(|t| **t != NO_HIT) {
            // Every live number is in `live`.
            *t = live.binary_search(t).map_or(NO_HIT, |rank| rank as u32);
        }
        tracing::debug!(live = live.len(), was = self.next_tie, "tie numbers renumbered");
        self.next_tie = live.len() as u32;
        self.tie_runs = runs;
    }
    /// The run a tie number belongs to.
    fn tie_run(&self, t: u32) -> Option<&TieRun> {
        let i = self.tie_runs.partition_point(|r| r.base <= t);
        self.tie_runs.get(i.checked_sub(1)?)
    }
    /// The full tie-break order of a stored tie number ([`tie_key`]; [`NO_HIT_ORDER`] for none).
    fn tie_order(&self, t: u32) -> u128 {
        if t == NO_HIT {
            return NO_HIT_ORDER;
        }
        self.tie_run(t).map_or(NO_HIT_ORDER, |r| tie_key(r.key, r.first_mp + (t - r.base)))
    }
    /// Samples a shaded grid.
    ///
    /// Each visible micropolygon is split along its (iu,iv)–(iu+1,iv+1) diagonal into two
    /// triangles; samples inside (top-left fill rule, so shared edges count once) and within
    /// `near..=far` are hits, with depth and (smooth) colour interpolated barycentrically.
    /// Micropolygons with a non-finite corner and grids whose arrays disagree with `nu × nv`
    /// are skipped (the latter with a warning); an empty `oi` means opaque.
    pub fn sample(&mut self, cfg: &HiderConfig, grid: &ShadedGrid) {
        if self.strata_w == 0 || self.strata_h == 0 || grid.nu == 0 || grid.nv == 0 {
            return;
        }
        let (nu, nv) = (grid.nu as usize, grid.nv as usize);
        let nvert = (nu + 1) * (nv + 1);
        let oi_ok = grid.oi.len() == nvert || grid.oi.is_empty();
        if grid.pos.len() != nvert || grid.ci.len() != nvert || !oi_ok || !(grid.visible.is_empty() || grid.visible.len() == nu * nv) || !grid.indexing_ok() {
            tracing::warn!(key = ?grid.key, nu, nv, "shaded grid with inconsistent array sizes skipped");
            return;
        }
        let (ox, oy) = (self.ox as f32, self.oy as f32);
        let (rw, rh) = (self.region_w as f32, self.region_h as f32);
        if !grid.bound.is_empty() {
            // Closed-interval test: a sample may sit exactly on the region's edge.
            let b = grid.bound;
            if b.max.x < ox || b.min.x > ox + rw || b.max.y < oy || b.min.y > oy + rh {
                return;
            }
            // A shared bucket's band: a grid a pixel or more away from its strata rows.
            if let Some(band) = self.band {
                let sy = self.sy as f32;
                if band.strata.0 > band.strata.1 || b.max.y - oy < band.strata.0 as f32 / sy - 1.0 || b.min.y - oy > (band.strata.1 + 1) as f32 / sy + 1.0 {
                    return;
                }
            }
        }
        if !self.prepared {
            self.prepare();
        } else if !self.positioned {
            self.lay_out_positions();
        }
        if self.bucket_hits > 0 && self.culls_occluded(cfg) && self.occluded(&grid.bound, grid_cut(grid)) {
            self.stats.grids_occluded += 1;
            return;
        }
        // Tie numbers follow the micropolygons' numbers in the grid as diced, so a piece of a grid
        // (forwarded to a later bucket) breaks ties exactly as the whole grid would.
        let span = u64::from(grid.nv - 1) * u64::from(grid.mp_stride) + u64::from(grid.nu);
        let Some(tie_base) = self.tie_base(grid.key, grid.first_mp, span) else {
            tracing::warn!(key = ?grid.key, "too many micropolygons in one bucket to order ties; grid skipped");
            return;
        };
        if let Some(blur) = &grid.blur {
            if self.aov_stride > 0 {
                self.sample_blurred::<true>(cfg, grid, blur, tie_base);
            } else {
                self.sample_blurred::<false>(cfg, grid, blur, tie_base);
            }
            return;
        }
        // Frames with output variables get their own copy of the loop: the one without them
        // keeps its code exactly (a call left in it, even never taken, cost 3 % of a frame).
        if self.aov_stride > 0 {
            self.sample_sharp::<true>(cfg, grid, tie_base);
        } else {
            self.sample_sharp::<false>(cfg, grid, tie_base);
        }
    }
    /// [`Self::sample`] of an unblurred grid, recording output variables when `AOV`.
    #[inline(always)]
    fn sample_sharp<const AOV: bool>(&mut self, cfg: &HiderConfig, grid: &ShadedGrid, tie_base: u32) {
        let (nu, nv) = (grid.nu as usize, grid.nv as usize);
        let stride = grid.mp_stride as usize;
        let (ox, oy) = (self.ox as f32, self.oy as f32);
        let (rw, rh) = (self.region_w as f32, self.region_h as f32);
        let (near, far) = (cfg.near, cfg.far);
        let (sxf, syf) = (self.sx as f32, self.sy as f32);
        let row = nu + 1;
        let lod = grid.lod;
        for iv in 0..nv {
            for iu in 0..nu {
                let mp = iv * nu + iu;
                if !grid.is_visible(mp) {
                    continue;
                }
                let k0 = iv * row + iu;
                let verts = [k0, k0 + 1, k0 + row + 1, k0 + row];
                // Arrays written out, not `array::map`: whether the compiler inlined map's
                // generic try_map here changed with unrelated code (4-5 % of wall time).
                let p = [grid.pos[verts[0]], grid.pos[verts[1]], grid.pos[verts[2]], grid.pos[verts[3]]];
                // Without short-circuits: one branch instead of twelve.
                if !p.iter().fold(true, |ok, v| ok & v.x.is_finite() & v.y.is_finite() & v.z.is_finite()) {
                    continue;
                }
                let quad = [[p[0].x - ox, p[0].y - oy], [p[1].x - ox, p[1].y - oy], [p[2].x - ox, p[2].y - oy], [p[3].x - ox, p[3].y - oy]];
                let (mut minx, mut maxx, mut miny, mut maxy) = (quad[0][0], quad[0][0], quad[0][1], quad[0][1]);
                let (mut minz, mut maxz) = (p[0].z, p[0].z);
                // Plain comparisons: every value is finite here, so f32::min's NaN handling is
                // not needed.
                for k in 1..4 {
                    let (x, y, z) = (quad[k][0], quad[k][1], p[k].z);
                    minx = if x < minx { x } else { minx };
                    maxx = if x > maxx { x } else { maxx };
                    miny = if y < miny { y } else { miny };
                    maxy = if y > maxy { y } else { maxy };
                    minz = if z < minz { z } else { minz };
                    maxz = if z > maxz { z } else { maxz };
                }
                if maxx < 0.0 || minx > rw || maxy < 0.0 || miny > rh || maxz < near || minz > far {
                    continue;
                }
                let Some((clo, chi)) = strata_range(minx, maxx, sxf, self.strata_w) else { continue };
                let Some((rlo, rhi)) = strata_range(miny, maxy, syf, self.strata_h) else { continue };
                // Only the strata a bucket pixel can use.
                let (clo, chi) = (clo.max(self.useful_cols.0), chi.min(self.useful_cols.1));
                let (rlo, rhi) = (rlo.max(self.useful_rows.0), rhi.min(self.useful_rows.1));
                if clo > chi || rlo > rhi {
                    continue;
                }
                let tris = [Triangle::new(&quad, [0, 1, 2]), Triangle::new(&quad, [0, 2, 3])];
                if tris[0].is_none() && tris[1].is_none() {
                    continue;
                }
                let tris = [tris[0].unwrap_or(Triangle::EMPTY), tris[1].unwrap_or(Triangle::EMPTY)];
                self.stats.micropolygons += 1;
                self.stats.sample_tests += ((rhi - rlo + 1) * (chi - clo + 1)) as u64;
                let z = [p[0].z, p[1].z, p[2].z, p[3].z];
                let local = (iv * stride + iu) as u32;
                let mpoly = Micropolygon {
                    grid,
                    verts,
                    tie: tie_base + local,
                    order: tie_key(grid.key, grid.first_mp + local),
                    corners: [tris[0].corners, tris[1].corners],
                    kernel: Kernel::new(&tris, z),
                };
                let mut hits = 0u64;
                let mut chunk = Chunk::default();
                for r in rlo..=rhi {
                    let base = r * self.strata_w;
                    let mut c = clo;
                    while c <= chi {
                        let start = base + c;
                        let lanes = (chi + 1 - c).min(LANES);
                        c += LANES;
                        let (Some(xs), Some(ys)) = (self.xs.get(start..).and_then(<[f32]>::first_chunk), self.ys.get(start..).and_then(<[f32]>::first_chunk)) else { continue };
                        mpoly.kernel.test(xs, ys, near, far, &mut chunk);
                        let mut mask = chunk.mask & lane_mask(lanes);
                        if let Some(window) = lod {
                            mask = self.lod_filter(window, start, mask);
                        }
                        hits += u64::from(mask.count_ones());
                        while mask != 0 {
                            let lane = mask.trailing_zeros() as usize;
                            mask &= mask - 1;
                            let hit = Hit { z: chunk.z[lane], w: [chunk.w1[lane], chunk.w2[lane]], second: chunk.second & (1 << lane) != 0 };
                            if self.transparency {
                                self.record_transparent::<AOV>(&mpoly, start + lane, &hit);
                            } else {
                                self.record_opaque::<AOV>(&mpoly, start + lane, &hit);
                            }
                        }
                    }
                }
                self.stats.sample_hits += hits;
                self.bucket_hits += hits;
            }
        }
    }
    /// Turns occlusion culling on (the default) or off. Either way the samples are the same,
    /// bit for bit: culling only skips grids that could not change them. Off serves tests and
    /// measurements.
    pub fn set_occlusion_culling(&mut self, on: bool) {
        self.no_occlusion_culling = !on;
    }
    /// Whether grids hidden behind the samples' opaque hits may be skipped in this frame: only
    /// when a sample keeps nothing but its nearest opaque hit. Visible-point lists (partial
    /// opacity, solids) keep hits behind others, and midpoint depth keeps the second-nearest.
    #[inline]
    fn culls_occluded(&self, cfg: &HiderConfig) -> bool {
        !self.no_occlusion_culling && !self.transparency && !self.track_second && cfg.solids.is_empty()
    }
    /// True when occlusion culling is on in this frame and anything with raster bound `b` and
    /// no depth nearer than `near` would change none of the current bucket's samples
    /// (the private `occluded` test).
    pub fn hides(&self, cfg: &HiderConfig, b: &Rect, near: f32) -> bool {
        self.bucket_hits > 0 && self.culls_occluded(cfg) && self.occluded(b, near)
    }
    /// True when every sampled stratum that raster bound `b` can reach (none: true) already
    /// holds an opaque hit strictly nearer than `zmin`. Depths only ever decrease, and a hit
    /// replaces another only when nearer or equally near, so a grid within `b` and no nearer
    /// than `zmin` would lose every test. The strata are those [`strata_range`] gives for `b`,
    /// a superset of each micropolygon's own.
    fn occluded(&self, b: &Rect, zmin: f32) -> bool {
        if b.is_empty() || !self.prepared {
            return false;
        }
        let (ox, oy) = (self.ox as f32, self.oy as f32);
        let Some((clo, chi)) = strata_range(b.min.x - ox, b.max.x - ox, self.sx as f32, self.strata_w) else { return false };
        let Some((rlo, rhi)) = strata_range(b.min.y - oy, b.max.y - oy, self.sy as f32, self.strata_h) else { return false };
        // Only the strata that are sampled (the others stay empty whatever is in front).
        let (clo, chi) = (clo.max(self.useful_cols.0), chi.min(self.useful_cols.1));
        let (rlo, rhi) = (rlo.max(self.useful_rows.0), rhi.min(self.useful_rows.1));
        for r in rlo..=rhi {
            let base = r * self.strata_w;
            let Some(row) = self.z.get(base + clo..=base + chi) else { return false };
            // Without an early exit inside the row, so the comparison runs as SIMD.
            if !row.iter().fold(true, |all, &z| all & (z < zmin)) {
                return false;
            }
        }
        true
    }
    /// Clears from `mask` the lanes (strata `start + lane`) whose level-of-detail number is
    /// outside `window`: those samples see another level of the model.
    #[inline(never)]
    fn lod_filter(&self, window: LodWindow, start: usize, mask: u32) -> u32 {
        let mut kept = mask;
        let mut rest = mask;
        while rest != 0 {
            let lane = rest.trailing_zeros();
            rest &= rest - 1;
            if !window.admits(self.lod_number(start + lane as usize)) {
                kept &= !(1 << lane);
            }
        }
        kept
    }
    /// The level-of-detail number of stratum `idx`: a function of its pixel and sample index
    /// only, like its position, so every bucket and worker sampling it agrees.
    fn lod_number(&self, idx: usize) -> f32 {
        let (row, col) = (idx / self.strata_w.max(1), idx % self.strata_w.max(1));
        let sample = (row % self.sy) * self.sx + col % self.sx;
        let salt = self.salts.get(sample).copied().unwrap_or_default();
        salted_lod_number(self.ox + (col / self.sx) as i64, self.oy + (row / self.sy) as i64, salt)
    }
    /// Records a hit of sample `idx` in a transparent frame: a semi-transparent one goes on the
    /// sample's visible-point list, an opaque one into its z-buffer entry.
    #[inline]
    fn record_transparent<const AOV: bool>(&mut self, mp: &Micropolygon<'_>, idx: usize, hit: &Hit) {
        let z = hit.z;
        let c = mp.corners(hit.second);
        let w = [0.0, hit.w[0], hit.w[1]];
        if AOV && self.aov_nearest.get(idx).is_some_and(|&(nz, order)| z < nz || (z == nz && mp.order < order)) {
            self.aov_nearest[idx] = (z, mp.order);
            self.record_aov(mp, idx, c, w);
        }
        let grid = mp.grid;
        let interp = |attr: &[Vec3]| mp.colour(attr, c, w);
        let opacity = if self.transparency && !grid.oi.is_empty() { Some(interp(&grid.oi).clamp(Vec3::ZERO, Vec3::ONE)) } else { grid.solid.map(|_| Vec3::ONE) };
        let nearer = z < self.z[idx] || (z == self.z[idx] && mp.order < self.tie_order(self.tie[idx]));
        let solid = grid.solid.map_or(0, |leaf| leaf.saturating_add(1));
        match opacity {
            // Semi-transparent, or on a solid (seen or not once the solids are walked in depth
            // order): keep it unless an opaque hit already hides it.
            Some(oi) if oi.min_element() < 1.0 || solid != 0 => {
                if !nearer {
                    return;
                }
                let Ok(index) = u32::try_from(self.points.len()) else { return };
                if index == NO_POINT {
                    return;
                }
                let ci = if grid.matte { Vec3::ZERO } else { interp(&grid.ci) };
                self.points.push(VisPoint { z, matte: grid.matte, next: self.heads[idx], solid, tie: mp.order, ci: ci.to_array(), oi: oi.to_array() });
                self.heads[idx] = index;
                self.stats.visible_points += 1;
            }
            _ => {
                if nearer {
                    if self.track_second {
                        self.z2[idx] = self.z[idx];
                    }
                    self.z[idx] = z;
                    self.tie[idx] = mp.tie;
                    self.rgba[idx] = if grid.matte { [0.0; 4] } else { interp(&grid.ci).extend(1.0).to_array() };
                } else if self.track_second && z < self.z2[idx] {
                    self.z2[idx] = z;
                }
            }
        }
    }
    /// Records a hit of sample `idx` in an opaque frame: kept when nearer than the sample's
    /// current hit (depth, then key); colour is interpolated only then.
    #[inline(always)]
    fn record_opaque<const AOV: bool>(&mut self, mp: &Micropolygon<'_>, idx: usize, hit: &Hit) {
        let z = hit.z;
        let (Some(&cur_z), Some(&cur_tie)) = (self.z.get(idx), self.tie.get(idx)) else { return };
        // Equal depths are rare: only they look the current tie up.
        if z < cur_z || (z == cur_z && mp.order < self.tie_order(cur_tie)) {
            if self.track_second {
                self.z2[idx] = cur_z;
            }
            self.z[idx] = z;
            self.tie[idx] = mp.tie;
            self.rgba[idx] = if mp.grid.matte { [0.0; 4] } else { mp.colour(&mp.grid.ci, mp.corners(hit.second), [0.0, hit.w[0], hit.w[1]]).extend(1.0).to_array() };
            if AOV {
                self.record_aov(mp, idx, mp.corners(hit.second), [0.0, hit.w[0], hit.w[1]]);
            }
        } else if self.track_second && z < self.z2[idx] {
            self.z2[idx] = z;
        }
    }
    /// Writes the output variables of micropolygon `mp` at barycentric `w` over corners `c` as
    /// sample `idx`'s (interpolated as colour is: smooth, or the first corner's). Out of line:
    /// only frames with AOVs call it.
    #[inline(never)]
    fn record_aov(&mut self, mp: &Micropolygon<'_>, idx: usize, c: [usize; 3], w: [f32; 3]) {
        let stride = self.aov_stride;
        let values = &mp.grid.aov;
        let Some(out) = self.aov.get_mut(idx * stride..(idx + 1) * stride) else { return };
        let vertex = |k: usize| values.get(mp.verts[k] * stride..(mp.verts[k] + 1) * stride);
        match (mp.grid.smooth, vertex(c[0]), vertex(c[1]), vertex(c[2])) {
            (true, Some(a0), Some(a1), Some(a2)) => {
                for (j, o) in out.iter_mut().enumerate() {
                    *o = a0[j] + w[1] * (a1[j] - a0[j]) + w[2] * (a2[j] - a0[j]);
                }
            }
            _ => match vertex(0) {
                Some(a) => out.copy_from_slice(a),
                // A grid carrying no output variables (none shaded): zeros.
                None => out.fill(0.0),
            },
        }
    }
    /// Cumulative counters since [`BucketHider::new`].
    pub fn stats(&self) -> HiderStats {
        self.stats
    }
    /// The current bucket's sample region in absolute pixels: `(x0, y0, x1, y1)`, exclusive
    /// upper bounds; empty before the first [`BucketHider::begin`].
    pub fn sample_region(&self) -> (i64, i64, i64, i64) {
        (self.ox, self.oy, self.ox + self.region_w as i64, self.oy + self.region_h as i64)
    }
    /// Heap bytes held by the scratch buffers (capacity, for peak-memory accounting).
    pub fn heap_bytes(&self) -> usize {
        use std::mem::size_of;
        (self.xs.capacity() + self.ys.capacity()) * size_of::<f32>()
            + self.salts.capacity() * size_of::<u64>()
            + self.z.capacity() * size_of::<f32>()
            + self.tie.capacity() * size_of::<u32>()
            + self.tie_runs.capacity() * size_of::<TieRun>()
            + self.rgba.capacity() * size_of::<[f32; 4]>()
            + self.z2.capacity() * size_of::<f32>()
            + self.aov.capacity() * size_of::<f32>()
            + self.aov_nearest.capacity() * size_of::<(f32, u128)>()
            + self.composite.capacity() * size_of::<[f32; 4]>()
            + self.scatter.acc.capacity() * size_of::<PixelSum>()
            + self.scatter.wx.capacity() * size_of::<f32>()
            + self.visible_list_bytes()
    }
    /// Heap bytes held for visible-point lists: zero unless a transparent frame was sampled.
    pub fn visible_list_bytes(&self) -> usize {
        use std::mem::size_of;
        self.heads.capacity() * size_of::<u32>() + (self.points.capacity() + self.sorted.capacity()) * size_of::<VisPoint>()
    }
}

/// One micropolygon's per-sample inputs, set up once.
struct Micropolygon<'a> {
    grid: &'a ShadedGrid,
    /// Grid vertex indices of corners (iu,iv), (iu+1,iv), (iu+1,iv+1), (iu,iv+1).
    verts: [usize; 4],
    /// Its compact tie number in the bucket, and the full order that number stands for.
    tie: u32,
    order: u128,
    /// Which of the four corners each triangle's vertices are.
    corners: [[u8; 3]; 2],
    /// The triangles flattened for the chunked sample test.
    kernel: Kernel,
}

/// One sample's hit on a micropolygon, from [`Kernel::test`].
struct Hit {
    z: f32,
    /// Barycentric weights of the triangle's second and third corners.
    w: [f32; 2],
    /// The hit is in the micropolygon's second triangle.
    second: bool,
}

/// Keeps a sample coordinate strictly inside its pixel `[p, p+1)`: rounding `(k + j) / s` can
/// land exactly on `p + 1`, which would make a pixel-aligned edge cover 15 of 16 samples.
#[inline]
fn inside_pixel(v: f32, pixel: usize) -> f32 {
    // (Region sizes fit in u32, whose conversion to f32 is cheaper than usize's.)
    let end = (pixel + 1) as u32 as f32;
    if v >= end { end.next_down() } else { v }
}

impl Micropolygon<'_> {
    /// Corner indices (into `verts`) of the first or second triangle.
    #[inline(always)]
    fn corners(&self, second: bool) -> [usize; 3] {
        self.corners[usize::from(second)].map(usize::from)
    }
    /// A vertex attribute at barycentric `w` over corners `c` (smooth), or at the first corner.
    #[inline(always)]
    fn colour(&self, attr: &[Vec3], c: [usize; 3], w: [f32; 3]) -> Vec3 {
        let at = |k: usize| attr.get(self.verts[k]).copied().unwrap_or(Vec3::ZERO);
        if self.grid.smooth {
            let a0 = at(c[0]);
            a0 + w[1] * (at(c[1]) - a0) + w[2] * (at(c[2]) - a0)
        } else {
            at(0)
        }
    }
}

/// Clears `v` and refills it with `n` copies of `value`, keeping its capacity.
fn reset<T: Copy>(v: &mut Vec<T>, n: usize, value: T) {
    v.clear();
    v.resize(n, value);
}

#[cfg(test)]
mod tests;
