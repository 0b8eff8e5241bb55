//! The hider's blurred variant: motion blur and depth of field, chosen by the frame's effects
//! (`HiderConfig::blur`); frames without either never enter this file.
//!
//! Every sample gets a time in the shutter and a position on the lens, deterministic functions
//! of its pixel, sample index and the frame seed (as its position is), so that neighbouring
//! buckets and farm workers agree bit for bit. A pixel's samples take distinct time strata and
//! distinct lens cells (an `sx × sy` grid over the lens, mapped to the unit disk by Shirley and
//! Chiu's concentric map). With square sample grids the times are an orthogonal array against the
//! position strata ([`super::blur_pattern`]: every row and column of a pixel's strata covers the
//! shutter evenly); otherwise they, and always the lens cells, are dealt by independent
//! per-pixel permutations. The
//! samples are then grouped into *classes* in a
//! few ways ([`groupings`]: time slices × lens cells), and each grid uses the grouping with the
//! fewest expected tests for its motion and circle of confusion.
//!
//! A micropolygon is tested, class by class, only against the samples of that class in the
//! pixels its sub-bound reaches: its corners over the class's time range (the keys inside it
//! included) widened by its circle of confusion over the class's lens positions. So a moving
//! micropolygon costs its path's length and the number of slices, not the samples of its whole
//! swept bound. Each sample then sees the micropolygon at its own time (keys blended linearly)
//! through its own lens position, and hits are kept exactly as the sharp path keeps them.
//!
//! The common case has its own loop: when every sample time of the bucket lies between the same
//! two keys (two-key motion, or none), a micropolygon's box is one linear function of time
//! ([`LinearBox`]), set up once. From it come the times at which it can be over the bucket at
//! all (classes outside them are skipped before any set-up: a fast mover crossing a bucket
//! spends a few of its time slices there), each class's sub-bound, and the quick reject of
//! every sample, run a chunk of samples at a time on columns of positions, times and lens
//! positions (SIMD). Only the samples it keeps get the full test.
//!
//! The per-bucket layout sorts samples into a grouping only when a grid first picks it, and
//! hashes each sample's time and lens numbers from halves computed once per bucket.

use super::blur_pattern::{OrthogonalPattern, permutation_fast, pixel_bits, rem_magic};
use super::raster::{Kernel, LANES, Triangle, lane_mask};
use super::{BlurConfig, BucketHider, Hit, Micropolygon, mix64, tie_key};
use crate::lens::Lens;
use crate::motion::{lerp3, segment};
use crate::shaded::{GridBlur, ShadedGrid};
use glam::Vec3;

/// Most sample classes per pixel (time slices × lens cells): more would cost a micropolygon
/// more sub-bounds than it saves tests.
pub const MAX_CLASSES: usize = 64;

/// At one sample per pixel, the orthogonal pattern spans tiles of this many pixels square, so
/// that the pixels a filter blends cover the shutter evenly (`MotionBlur/mblur` at
/// 1×1: RMSE against a 48×48 render 0.0436 per-pixel, 0.0386 over 2×2 tiles, 0.0404 over 4×4,
/// measured with the first version of the pattern's permutations; docs/accuracy.md has the final
/// pattern's numbers).
const ONE_SAMPLE_TILE: i64 = 2;

/// Hash streams of the time and lens numbers (apart from the position jitter's).
const CLASS_STREAM: u64 = 0x4d42_434c_4153_5321;
const TIME_STREAM: u64 = 0x4d42_5449_4d45_5f31;
const LENS_STREAM: u64 = 0x4d42_4c45_4e53_5f31;

/// One sample as the blurred test reads it: position (region-relative), time, lens position
/// and its stratum.
#[derive(Clone, Copy, Debug, Default)]
struct BlurSample {
    x: f32,
    y: f32,
    t: f32,
    lens: [f32; 2],
    idx: u32,
}

/// One way of grouping the bucket's samples into classes: `slices` time slices of the shutter
/// times a `lens.0 × lens.1` grid of cells over the lens. Every sample has one time and lens
/// position whatever the grouping; a grid picks the grouping that suits its motion and blur
/// ([`BucketHider::sample_blurred`]).
#[derive(Debug, Default)]
struct Grouping {
    slices: usize,
    lens: (usize, usize),
    /// The region's samples class by class, each class's pixels row by row, as columns:
    /// position (region-relative), time, lens position, each followed by [`LANES`] NaN
    /// entries so that a chunk starting at any sample can be read whole; and their strata.
    x: Vec<f32>,
    y: Vec<f32>,
    t: Vec<f32>,
    lx: Vec<f32>,
    ly: Vec<f32>,
    idx: Vec<u32>,
    /// Where each (class, pixel)'s samples start in the columns (one more entry at the end).
    starts: Vec<u32>,
    /// Per class: the range of its samples' times and the box of their lens positions.
    class_time: Vec<[f32; 2]>,
    class_lens: Vec<[f32; 4]>,
    /// The fields above hold the current bucket's samples (groupings are sorted on first use:
    /// a bucket whose grids all pick one grouping sorts only that one).
    built: bool,
}

impl Grouping {
    /// Sample `k` (in class order), if there is one.
    #[inline(always)]
    fn sample(&self, k: usize) -> Option<BlurSample> {
        Some(BlurSample { x: *self.x.get(k)?, y: *self.y.get(k)?, t: *self.t.get(k)?, lens: [*self.lx.get(k)?, *self.ly.get(k)?], idx: *self.idx.get(k)? })
    }
    /// The quick reject of the [`LANES`] samples from `k` against a micropolygon whose box is
    /// `linear` (times since `ta`), shifted by `shift`: one bit per sample it keeps (as
    /// [`LensShift::covers`] would, written as whole-chunk steps that compile to SIMD).
    #[inline(always)]
    fn quick_linear(&self, k: usize, linear: &LinearBox, ta: f32, shift: &LensShift) -> u32 {
        let chunk = |v: &[f32]| v.get(k..).and_then(<[f32]>::first_chunk::<LANES>).copied();
        let (Some(x), Some(y), Some(t), Some(l0), Some(l1)) = (chunk(&self.x), chunk(&self.y), chunk(&self.t), chunk(&self.lx), chunk(&self.ly)) else { return 0 };
        let (lo, dlo, hi, dhi) = (linear.lo, linear.dlo, linear.hi, linear.dhi);
        let mut keep = 0u32;
        for i in 0..LANES {
            let since = t[i] - ta;
            let (p0, q0) = (shift.k0[0] * l0[i], shift.k1[0] * l0[i]);
            let (p1, q1) = (shift.k0[1] * l1[i], shift.k1[1] * l1[i]);
            let (x_lo, x_hi) = if p0 < q0 { (p0, q0) } else { (q0, p0) };
            let (y_lo, y_hi) = if p1 < q1 { (p1, q1) } else { (q1, p1) };
            let ok = (x[i] >= lo.x + dlo.x * since + x_lo - QUICK_SLACK)
                & (x[i] <= hi.x + dhi.x * since + x_hi + QUICK_SLACK)
                & (y[i] >= lo.y + dlo.y * since + y_lo - QUICK_SLACK)
                & (y[i] <= hi.y + dhi.y * since + y_hi + QUICK_SLACK);
            keep |= u32::from(ok) << i;
        }
        keep
    }
    fn classes(&self) -> usize {
        self.slices * self.lens.0 * self.lens.1
    }
    /// The class of a sample with normalised time `u` in `[0, 1)` and lens position `l`.
    fn class_of(&self, u: f32, l: [f32; 2]) -> usize {
        let cell = |v: f32, n: usize| (((v + 1.0) * 0.5 * n as f32) as usize).min(n - 1);
        let slice = ((u * self.slices as f32) as usize).min(self.slices - 1);
        (slice * self.lens.1 + cell(l[1], self.lens.1)) * self.lens.0 + cell(l[0], self.lens.0)
    }
    /// Tests per micropolygon of about `size` pixels moving `motion` pixels (x, y) over the
    /// shutter with a circle of confusion of `coc`, plus the classes' own cost.
    fn cost(&self, size: f32, motion: (f32, f32), coc: (f32, f32), samples: usize) -> f32 {
        let t = self.slices as f32;
        let (lx, ly) = (self.lens.0 as f32, self.lens.1 as f32);
        let area = (size + motion.0 / t + 2.0 * coc.0 / lx) * (size + motion.1 / t + 2.0 * coc.1 / ly);
        area * samples as f32 + 8.0 * self.classes() as f32
    }
}

/// The per-bucket sample times, lens positions and groupings of a blurred frame.
#[derive(Debug, Default)]
pub(super) struct BlurSamples {
    /// Per region pixel, sample by sample (pixel-major): the samples as laid out.
    all: Vec<BlurSample>,
    /// Per sample: its normalised time.
    unit_time: Vec<f32>,
    /// Samples per pixel.
    per_pixel: usize,
    /// The earliest and latest sample time of the bucket.
    time_range: [f32; 2],
    groupings: Vec<Grouping>,
    /// Scratch: a pixel's permutations.
    time_rank: Vec<u32>,
    lens_rank: Vec<u32>,
    /// Scratch: the sample-index halves of the time, lens-x and lens-y hashes ([`salt`]).
    salts: Vec<[u64; 3]>,
    /// [`rem_magic`] of `i + 1` for each element `i` of a pixel's permutations.
    rem_magic: Vec<u128>,
    /// The orthogonal pattern of square sample grids.
    pattern: OrthogonalPattern,
    /// Scratch for sorting a grouping: each sample's class, and the next free slot per
    /// (class, pixel).
    class_of_sample: Vec<u8>,
    fill: Vec<u32>,
}

impl BlurSamples {
    /// Sorts the bucket's samples into grouping `g` (counting sort by class, then pixel).
    fn build(&mut self, g: usize) {
        let Some(group) = self.groupings.get_mut(g) else { return };
        let n = self.per_pixel.max(1);
        let pixels = self.all.len() / n;
        let classes = group.classes();
        self.class_of_sample.clear();
        self.class_of_sample.extend(self.all.iter().zip(&self.unit_time).map(|(smp, &u)| group.class_of(u, smp.lens) as u8));
        super::reset(&mut group.starts, classes * pixels + 1, 0);
        for (k, &class) in self.class_of_sample.iter().enumerate() {
            group.starts[usize::from(class) * pixels + k / n + 1] += 1;
        }
        for k in 1..group.starts.len() {
            group.starts[k] += group.starts[k - 1];
        }
        let total = self.all.len();
        for column in [&mut group.x, &mut group.y, &mut group.t, &mut group.lx, &mut group.ly] {
            super::reset(column, total + LANES, f32::NAN);
        }
        super::reset(&mut group.idx, total, 0);
        super::reset(&mut group.class_time, classes, [f32::INFINITY, f32::NEG_INFINITY]);
        super::reset(&mut group.class_lens, classes, [f32::INFINITY, f32::NEG_INFINITY, f32::INFINITY, f32::NEG_INFINITY]);
        self.fill.clear();
        self.fill.extend_from_slice(&group.starts);
        for (k, (smp, &class)) in self.all.iter().zip(&self.class_of_sample).enumerate() {
            let class = usize::from(class);
            let slot = class * pixels + k / n;
            let at = self.fill[slot] as usize;
            self.fill[slot] += 1;
            (group.x[at], group.y[at], group.t[at], group.lx[at], group.ly[at], group.idx[at]) = (smp.x, smp.y, smp.t, smp.lens[0], smp.lens[1], smp.idx);
            let ct = &mut group.class_time[class];
            *ct = [ct[0].min(smp.t), ct[1].max(smp.t)];
            let cl = &mut group.class_lens[class];
            *cl = [cl[0].min(smp.lens[0]), cl[1].max(smp.lens[0]), cl[2].min(smp.lens[1]), cl[3].max(smp.lens[1])];
        }
        group.built = true;
    }
}

/// The largest divisor of `n` not above `cap` (at least 1).
fn divisor_at_most(n: usize, cap: usize) -> usize {
    (1..=cap.min(n).max(1)).rev().find(|&d| n.is_multiple_of(d)).unwrap_or(1)
}

/// A `cells`-cell lens grid as (across, down), as square as `cells`'s divisors allow.
fn lens_grid(cells: usize) -> (usize, usize) {
    let across = divisor_at_most(cells, (cells as f32).sqrt().floor() as usize);
    (cells / across, across)
}

/// The groupings (time slices, lens grid) offered for `n` samples per pixel: pure time slices
/// for motion, pure lens cells for depth of field, and with both, mixes in between; each with
/// as many classes as the largest divisor of `n` up to [`MAX_CLASSES`], and at one sample per
/// pixel with 4, 16 and 64 classes too. A class then holds no sample of most pixels (a
/// sixteenth of the pixels have one in each sixteenth of the shutter), but a fast mover meets
/// only the samples of its time slice: with one class, each of its micropolygons was tested
/// against every sample its whole path covers, and one sample per pixel cost more than four
/// (MotionBlur/mblur at 800×600: 474 million tests at 1×1 against 149 million at 2×2; now 9
/// million). With two or more samples per pixel the sparser classes cost more than they save
/// (callgrind: 4 % more instructions at 2×2, 8 % at 3×3), so they are not offered.
pub(super) fn groupings(n: usize, blur: &BlurConfig) -> Vec<(usize, (usize, usize))> {
    let base = divisor_at_most(n, MAX_CLASSES);
    let sparse: &[usize] = if n <= 1 { &[4, 16, 64] } else { &[] };
    let totals = std::iter::once(base).chain(sparse.iter().copied().filter(|&t| t > base && t <= MAX_CLASSES));
    let mut v = Vec::new();
    for classes in totals {
        match (blur.motion, blur.lens.is_some()) {
            (true, false) => v.push((classes, (1, 1))),
            (false, _) => v.push((1, lens_grid(classes))),
            (true, true) => {
                v.push((classes, (1, 1)));
                let mut lens = 4;
                while lens < classes {
                    if classes.is_multiple_of(lens) {
                        v.push((classes / lens, lens_grid(lens)));
                    }
                    lens *= 4;
                }
                v.push((1, lens_grid(classes)));
            }
        }
    }
    // Only one total of one class repeats a grouping (time-only and lens-only are the same),
    // and its two entries are next to each other.
    v.dedup();
    v
}

/// The part of [`unit_salted`]'s hash that depends only on the sample index, seed and stream.
#[inline]
fn salt(sample: usize, seed: u32, stream: u64) -> u64 {
    mix64(stream ^ ((sample as u64) << 32) ^ u64::from(seed))
}

/// A number in `[0, 1)` for one sample (its pixel's [`pixel_bits`]) and stream (the sample's
/// [`salt`]), 24-bit resolution.
#[inline]
fn unit_salted(pixel: u64, salt: u64) -> f32 {
    let h = mix64(pixel ^ salt);
    ((h >> 40) as u32) as f32 * (1.0 / (1u32 << 24) as f32)
}

/// Shirley and Chiu's concentric map of the unit square onto the unit disk (strata stay
/// compact, unlike the polar map's).
pub fn concentric_disk(u: f32, v: f32) -> [f32; 2] {
    let (a, b) = (2.0 * u - 1.0, 2.0 * v - 1.0);
    if a == 0.0 && b == 0.0 {
        return [0.0, 0.0];
    }
    let quarter = std::f32::consts::FRAC_PI_4;
    let (r, phi) = if a.abs() > b.abs() { (a, quarter * (b / a)) } else { (b, 2.0 * quarter - quarter * (a / b)) };
    [r * phi.cos(), r * phi.sin()]
}

/// The raster shift range `[lo, hi]` of `scale · factor · l` for factors in `f` and lens
/// coordinates in `l` (both ranges).
#[inline]
fn shift_range(scale: f32, f: [f32; 2], l: [f32; 2]) -> [f32; 2] {
    let p = [f[0] * l[0], f[0] * l[1], f[1] * l[0], f[1] * l[1]];
    let lo = p.iter().copied().fold(f32::INFINITY, f32::min);
    let hi = p.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    [scale * lo, scale * hi]
}

impl BucketHider {
    /// Lays out the current bucket's sample times, lens positions and groupings (blurred
    /// frames only; called with the positions). Each pixel's samples take distinct time strata
    /// and distinct lens cells (an `sx × sy` grid over the lens): the times by the orthogonal
    /// pattern of [`super::blur_pattern`] when `sx == sy`, else each by its own permutation.
    pub(super) fn lay_out_blur(&mut self, blur: &BlurConfig) {
        let n = self.sx * self.sy;
        let [open, close] = blur.shutter;
        let pixels = self.region_w * self.region_h;
        let seed = self.seed;
        let (sx, sy) = (self.sx, self.sy);
        let b = &mut self.blur_samples;
        b.per_pixel = n;
        super::reset(&mut b.all, pixels * n, BlurSample::default());
        super::reset(&mut b.unit_time, pixels * n, 0.0);
        super::reset(&mut b.time_rank, n, 0);
        super::reset(&mut b.lens_rank, n, 0);
        b.salts.clear();
        b.salts.extend((0..n).map(|s| [salt(s, seed, TIME_STREAM), salt(s, seed, LENS_STREAM), salt(s, seed, CLASS_STREAM)]));
        if b.rem_magic.len() != n {
            b.rem_magic.clear();
            b.rem_magic.extend((0..n).map(|i| rem_magic(i as u64 + 1)));
        }
        let (time_salt, lens_salt) = (mix64(TIME_STREAM ^ u64::from(seed)), mix64(LENS_STREAM ^ u64::from(seed)));
        // Square sample grids take the orthogonal pattern (one sample per pixel: over tiles of
        // pixels); others deal time strata and lens cells by independent permutations.
        let square = sx == sy;
        let tile = if n == 1 { ONE_SAMPLE_TILE } else { 1 };
        let m = if n == 1 { ONE_SAMPLE_TILE as usize } else { sx };
        if square && blur.motion {
            b.pattern.set_up(m, seed);
        }
        // Fine time strata.
        let fine = if square { (m * m) as f32 } else { n as f32 };
        let mut time_range = [f32::INFINITY, f32::NEG_INFINITY];
        for prow in 0..self.region_h {
            for pcol in 0..self.region_w {
                let (px, py) = (self.ox + pcol as i64, self.oy + prow as i64);
                let bits = pixel_bits(px, py);
                // Times are dealt only when something moves (a lens alone needs none).
                if blur.motion {
                    if square {
                        b.pattern.deal(pixel_bits(px.div_euclid(tile), py.div_euclid(tile)));
                    } else {
                        permutation_fast(bits, time_salt, &b.rem_magic, &mut b.time_rank);
                    }
                }
                if blur.lens.is_some() {
                    permutation_fast(bits, lens_salt, &b.rem_magic, &mut b.lens_rank);
                }
                let pixel = prow * self.region_w + pcol;
                for s in 0..n {
                    let idx = (prow * sy + s / sx) * self.strata_w + pcol * sx + s % sx;
                    let [ts, lx, ly] = b.salts[s];
                    // The sample's column and row in the pattern: its position stratum's, or at
                    // one sample per pixel its pixel's place in the tile.
                    let u = if blur.motion {
                        let (i, j) = if n == 1 { (px.rem_euclid(tile) as usize, py.rem_euclid(tile) as usize) } else { (s % sx, s / sx) };
                        let stratum = if square { b.pattern.strata(i, j).time } else { b.time_rank[s] };
                        ((stratum as f32 + unit_salted(bits, ts)) / fine).min(1.0f32.next_down())
                    } else {
                        0.0
                    };
                    let l = if blur.lens.is_some() {
                        let (jx, jy) = (unit_salted(bits, lx), unit_salted(bits, ly));
                        let cell = b.lens_rank[s] as usize;
                        let (cx, cy) = (cell % sx, cell / sx);
                        concentric_disk((cx as f32 + jx) / sx as f32, (cy as f32 + jy) / sy as f32)
                    } else {
                        [0.0, 0.0]
                    };
                    let (x, y) = (self.xs.get(idx).copied().unwrap_or(f32::NAN), self.ys.get(idx).copied().unwrap_or(f32::NAN));
                    let t = open + (close - open) * u;
                    time_range = [time_range[0].min(t), time_range[1].max(t)];
                    b.all[pixel * n + s] = BlurSample { x, y, t, lens: l, idx: idx as u32 };
                    b.unit_time[pixel * n + s] = u;
                }
            }
        }
        b.time_range = time_range;
        let wanted = groupings(n, blur);
        b.groupings.resize_with(wanted.len(), Grouping::default);
        for (g, &(slices, lens)) in b.groupings.iter_mut().zip(&wanted) {
            g.slices = slices;
            g.lens = lens;
            g.built = false;
        }
    }

    /// Samples a blurred grid (see the module docs); `tie_base` as [`BucketHider::sample`]
    /// took it.
    pub(super) fn sample_blurred<const AOV: bool>(&mut self, cfg: &super::HiderConfig, grid: &ShadedGrid, blur: &GridBlur, tie_base: u32) {
        let n = grid.pos.len();
        let keys = blur.times.len().max(1);
        if blur.keys.len() != n * (keys - 1) {
            tracing::warn!(key = ?grid.key, "blurred grid with inconsistent motion keys skipped");
            return;
        }
        let key = |k: usize| if k == 0 { &grid.pos[..] } else { &blur.keys[(k - 1) * n..k * n] };
        let (ox, oy) = (self.ox as f32, self.oy as f32);
        let (rw, rh) = (self.region_w as f32, self.region_h as f32);
        let (near, far) = (cfg.near, cfg.far);
        let (nu, nv) = (grid.nu as usize, grid.nv as usize);
        let row = nu + 1;
        let stride = grid.mp_stride as usize;
        let lens = blur.lens;
        // The pixels holding useful strata.
        let useful = Useful { cols: (self.useful_cols.0 / self.sx, self.useful_cols.1 / self.sx), rows: (self.useful_rows.0 / self.sy, self.useful_rows.1 / self.sy) };
        if useful.cols.0 > useful.cols.1 || useful.rows.0 > useful.rows.1 {
            return;
        }
        // The grouping with the fewest expected tests for this grid's motion and blur.
        let (mut mx, mut my) = (0.0f32, 0.0f32);
        for k in blur.keys.chunks_exact(n.max(1)) {
            for (a, b) in grid.pos.iter().zip(k) {
                mx = mx.max((b.x - a.x).abs());
                my = my.max((b.y - a.y).abs());
            }
        }
        let (zlo, zhi) = grid.depth_range();
        let coc = lens.map_or((0.0, 0.0), |l| l.max_radius_over(zlo, zhi));
        let Some(choice) = (0..self.blur_samples.groupings.len()).min_by(|&a, &b| {
            let g = &self.blur_samples.groupings;
            let samples = self.sx * self.sy;
            g[a].cost(1.0, (mx, my), coc, samples).total_cmp(&g[b].cost(1.0, (mx, my), coc, samples))
        }) else {
            return;
        };
        if !self.blur_samples.groupings[choice].built {
            self.blur_samples.build(choice);
        }
        // When the keys around every sample time are the same two, each micropolygon's box is
        // one linear function of time, set up once ([`LinearBox`]).
        let span = one_segment(&blur.times, self.blur_samples.time_range);
        let dummy_kernel = Kernel::new(&[Triangle::EMPTY, Triangle::EMPTY], [0.0; 4]);
        // A micropolygon's corners at every key (region-relative x, y; depth), and their box.
        let mut corners = vec![[Vec3::ZERO; 4]; keys];
        let mut boxes = vec![[Vec3::ZERO; 2]; keys];
        // Taken out while sampling (recording hits needs the hider), put back below.
        let grouping = std::mem::take(&mut self.blur_samples.groupings[choice]);
        let classes = grouping.classes();
        for iv in 0..nv {
            for iu in 0..nu {
                let mp = iv * nu + iu;
                if !grid.is_visible(mp) {
                    continue;
                }
                let k0 = iv * row + iu;
                let verts = [k0, k0 + 1, k0 + row + 1, k0 + row];
                let mut finite = true;
                let (mut lo, mut hi) = (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY));
                for (k, (c, bx)) in corners.iter_mut().zip(boxes.iter_mut()).enumerate() {
                    let pos = key(k);
                    let (mut klo, mut khi) = (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY));
                    for (q, &v) in c.iter_mut().zip(&verts) {
                        let p = pos[v];
                        *q = Vec3::new(p.x - ox, p.y - oy, p.z);
                        finite &= q.is_finite();
                        klo = klo.min(*q);
                        khi = khi.max(*q);
                    }
                    *bx = [klo, khi];
                    lo = lo.min(klo);
                    hi = hi.max(khi);
                }
                if !finite || hi.z < near || lo.z > far {
                    continue;
                }
                // The whole shutter, the whole lens: a cheap first cull.
                let (gx, gy) = lens.map_or((0.0, 0.0), |l| l.max_radius_over(lo.z, hi.z));
                if hi.x + gx < 0.0 || lo.x - gx > rw || hi.y + gy < 0.0 || lo.y - gy > rh {
                    continue;
                }
                self.stats.micropolygons += 1;
                let local = (iv * stride + iu) as u32;
                let mut mpoly =
                    Micropolygon { grid, verts, tie: tie_base + local, order: tie_key(grid.key, grid.first_mp + local), corners: [[0, 1, 2], [0, 2, 3]], kernel: dummy_kernel };
                let test = FullTest { corners: &corners, blur, lens: lens.as_ref(), near, far };
                let mut hits = 0u64;
                if let Some((a, b)) = span {
                    // One linear box for every class; only the classes whose times can bring
                    // it over the region are looked at.
                    let ta = blur.times[a];
                    let linear = LinearBox::new(boxes[a], boxes[b], blur.times[b] - ta);
                    let window = linear.window([rw, rh], [gx, gy], 1e-5 * (blur.times[b] - ta));
                    for class in 0..classes {
                        let [t0, t1] = grouping.class_time[class];
                        let (s0, s1) = (t0 - ta, t1 - ta);
                        if !(s0 <= s1 && s1 >= window[0] && s0 <= window[1]) {
                            continue;
                        }
                        let ((lo0, hi0), (lo1, hi1)) = (linear.at(s0), linear.at(s1));
                        let (lo, hi) = (lo0.min(lo1), hi0.max(hi1));
                        let Some((shift, cols, rows)) = self.class_reach(&grouping, class, lens.as_ref(), lo, hi, near, far, useful) else { continue };
                        hits += self.sample_class::<AOV>(&grouping, class, cols, rows, &mut mpoly, &test, |k| grouping.quick_linear(k, &linear, ta, &shift));
                    }
                } else {
                    for class in 0..classes {
                        let [t0, t1] = grouping.class_time[class];
                        if t0 > t1 {
                            continue;
                        }
                        // The corners over the class's times: at both ends and every key between.
                        let (mut lo, mut hi) = (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY));
                        let mut extend = |q: Vec3| {
                            lo = lo.min(q);
                            hi = hi.max(q);
                        };
                        for t in [t0, t1] {
                            let (a, b, w) = segment(&blur.times, t);
                            for c in 0..4 {
                                extend(lerp3(corners[a][c], corners[b][c], w));
                            }
                        }
                        for (k, &kt) in blur.times.iter().enumerate() {
                            if kt > t0 && kt < t1 {
                                corners[k].iter().for_each(|&q| extend(q));
                            }
                        }
                        let Some((shift, cols, rows)) = self.class_reach(&grouping, class, lens.as_ref(), lo, hi, near, far, useful) else { continue };
                        hits += match one_segment(&blur.times, [t0, t1]) {
                            Some((a, b)) => {
                                let ta = blur.times[a];
                                let linear = LinearBox::new(boxes[a], boxes[b], blur.times[b] - ta);
                                self.sample_class::<AOV>(&grouping, class, cols, rows, &mut mpoly, &test, |k| grouping.quick_linear(k, &linear, ta, &shift))
                            }
                            None => self.sample_class::<AOV>(&grouping, class, cols, rows, &mut mpoly, &test, |k| {
                                let mut keep = 0u32;
                                for lane in 0..LANES {
                                    let Some(s) = grouping.sample(k + lane) else { break };
                                    let (a, b, w) = segment(&blur.times, s.t);
                                    let (l, h) = (lerp3(boxes[a][0], boxes[b][0], w), lerp3(boxes[a][1], boxes[b][1], w));
                                    keep |= u32::from(shift.covers(&s, [l.x, l.y], [h.x, h.y])) << lane;
                                }
                                keep
                            }),
                        };
                    }
                }
                self.stats.sample_hits += hits;
                self.bucket_hits += hits;
            }
        }
        self.blur_samples.groupings[choice] = grouping;
    }

    /// Where a micropolygon whose box over a class's times is `lo..hi` (region-relative x, y;
    /// depth) can meet the class's samples: the lens shifts of the class's lens positions over
    /// those depths, and the pixel columns and rows (within `useful`) whose samples can lie in
    /// the shifted box (a sample sits in `[p, p+1)`). `None` when it meets none.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn class_reach(&self, grouping: &Grouping, class: usize, lens: Option<&Lens>, lo: Vec3, hi: Vec3, near: f32, far: f32, useful: Useful) -> Option<ClassReach> {
        if hi.z < near || lo.z > far {
            return None;
        }
        // (With the quick reject's slack: blends round.)
        let (mut x0, mut x1, mut y0, mut y1) = (lo.x - QUICK_SLACK, hi.x + QUICK_SLACK, lo.y - QUICK_SLACK, hi.y + QUICK_SLACK);
        let mut shift = LensShift::NONE;
        if let Some(l) = lens {
            // The blur factors over the class's depths, for the per-sample quick reject too.
            let f = [l.factor(hi.z), l.factor(lo.z)];
            shift = LensShift::new(l, f);
            let cl = grouping.class_lens.get(class)?;
            let sx = shift_range(l.scale[0], f, [cl[0], cl[1]]);
            let sy = shift_range(l.scale[1], f, [cl[2], cl[3]]);
            (x0, x1, y0, y1) = (x0 + sx[0], x1 + sx[1], y0 + sy[0], y1 + sy[1]);
        }
        let (rw, rh) = (self.region_w as f32, self.region_h as f32);
        if !(x1 >= 0.0 && x0 <= rw && y1 >= 0.0 && y0 <= rh) {
            return None;
        }
        let col = |v: f32| (v.max(0.0) as usize).min(self.region_w - 1);
        let rowp = |v: f32| (v.max(0.0) as usize).min(self.region_h - 1);
        let (c0, c1) = (col(x0).max(useful.cols.0), col(x1).min(useful.cols.1));
        let (r0, r1) = (rowp(y0).max(useful.rows.0), rowp(y1).min(useful.rows.1));
        (c0 <= c1 && r0 <= r1).then_some((shift, (c0, c1), (r0, r1)))
    }

    /// Tests the samples of `class` in pixel columns `cols` and rows `rows` that the quick
    /// reject keeps (`quick(k)`: a bit per sample of the [`LANES`] from `k`) against the
    /// micropolygon and records the hits; returns how many.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn sample_class<const AOV: bool>(
        &mut self,
        grouping: &Grouping,
        class: usize,
        cols: (usize, usize),
        rows: (usize, usize),
        mpoly: &mut Micropolygon<'_>,
        test: &FullTest<'_>,
        quick: impl Fn(usize) -> u32,
    ) -> u64 {
        let pixels = self.region_w * self.region_h;
        let mut hits = 0;
        for pr in rows.0..=rows.1 {
            let run = class * pixels + pr * self.region_w;
            let (Some(&from), Some(&to)) = (grouping.starts.get(run + cols.0), grouping.starts.get(run + cols.1 + 1)) else { continue };
            let (from, to) = (from as usize, to as usize);
            self.stats.sample_tests += to.saturating_sub(from) as u64;
            let mut start = from;
            while start < to {
                let mut keep = quick(start) & lane_mask(to - start);
                while keep != 0 {
                    let lane = keep.trailing_zeros() as usize;
                    keep &= keep - 1;
                    let Some(smp) = grouping.sample(start + lane) else { continue };
                    let Some((hit, tris)) = test_blurred(test.corners, test.blur, test.lens, &smp, test.near, test.far) else { continue };
                    let idx = smp.idx as usize;
                    if let Some(window) = mpoly.grid.lod
                        && !window.admits(self.lod_number(idx))
                    {
                        continue;
                    }
                    mpoly.corners = tris;
                    hits += 1;
                    if self.transparency {
                        self.record_transparent::<AOV>(mpoly, idx, &hit);
                    } else {
                        self.record_opaque::<AOV>(mpoly, idx, &hit);
                    }
                }
                start += LANES;
            }
        }
        hits
    }
}

/// Where a micropolygon can meet a class's samples ([`BucketHider::class_reach`]): the lens
/// shifts, the pixel columns and the pixel rows.
type ClassReach = (LensShift, (usize, usize), (usize, usize));

/// The pixel columns and rows of the region whose samples a bucket pixel can use.
#[derive(Clone, Copy)]
struct Useful {
    cols: (usize, usize),
    rows: (usize, usize),
}

/// What the full per-sample test of one micropolygon reads.
struct FullTest<'a> {
    corners: &'a [[Vec3; 4]],
    blur: &'a GridBlur,
    lens: Option<&'a Lens>,
    near: f32,
    far: f32,
}

/// The keys `(a, b)` around every time in `[lo, hi]` when one segment of increasing `times`
/// holds them all (`(0, 0)` for a single key): positions are then one linear blend over the
/// whole range. `None` when the range crosses a key or leaves the keys (where they hold).
fn one_segment(times: &[f32], [lo, hi]: [f32; 2]) -> Option<(usize, usize)> {
    if lo.is_nan() || hi.is_nan() || lo > hi {
        return None;
    }
    if times.len() == 1 {
        return Some((0, 0));
    }
    times.windows(2).position(|w| w[0] < w[1] && w[0] <= lo && hi <= w[1]).map(|k| (k, k + 1))
}

/// Slack for the quick reject's blends' rounding (pixels).
const QUICK_SLACK: f32 = 1e-3;
/// Slack of a micropolygon's time window over the region (pixels): more than the quick
/// reject's, so the window never drops a sample the reject would keep.
const WINDOW_SLACK: f32 = 1e-2;

/// A micropolygon's box (x, y, depth) as a linear function of the time since key `a`, over a
/// range of times between keys `a` and `b`: the blend of the two keys' boxes, which holds the
/// blend of any two points in them. Used as a quick, conservative test of every sample (its
/// box at the sample's time, shifted by its lens position, must hold it) and, for a class of
/// samples, to bound where the micropolygon can be over the class's times.
#[derive(Clone, Copy, Debug)]
struct LinearBox {
    lo: Vec3,
    dlo: Vec3,
    hi: Vec3,
    dhi: Vec3,
}

impl LinearBox {
    /// From the boxes `[lo, hi]` at keys `a` and `b`, `span` apart in time (0: one key).
    fn new(a: [Vec3; 2], b: [Vec3; 2], span: f32) -> LinearBox {
        let inv = if span > 0.0 { 1.0 / span } else { 0.0 };
        LinearBox { lo: a[0], dlo: (b[0] - a[0]) * inv, hi: a[1], dhi: (b[1] - a[1]) * inv }
    }
    /// The box at `since` after key `a`.
    #[inline(always)]
    fn at(&self, since: f32) -> (Vec3, Vec3) {
        (self.lo + self.dlo * since, self.hi + self.dhi * since)
    }
    /// The times since key `a` at which the box grown by `grow` pixels (x, y) can meet the
    /// region `[0, size.x] × [0, size.y]`, widened by `tau`; empty (start after end) when
    /// never. A superset, by [`WINDOW_SLACK`], of where the quick reject keeps a sample.
    fn window(&self, size: [f32; 2], grow: [f32; 2], tau: f32) -> [f32; 2] {
        let mut win = [f32::NEG_INFINITY, f32::INFINITY];
        let (lo, dlo, hi, dhi) = (self.lo.to_array(), self.dlo.to_array(), self.hi.to_array(), self.dhi.to_array());
        for k in 0..2 {
            let g = grow[k] + WINDOW_SLACK;
            // lo(τ) ≤ size + g, that is dlo·τ ≤ size + g − lo; and hi(τ) ≥ −g: −dhi·τ ≤ hi + g.
            narrow(&mut win, dlo[k], size[k] + g - lo[k]);
            narrow(&mut win, -dhi[k], hi[k] + g);
        }
        [win[0] - tau, win[1] + tau]
    }
}

/// Narrows the interval `win` to the `τ` where `d·τ ≤ r`.
fn narrow(win: &mut [f32; 2], d: f32, r: f32) {
    if d > 0.0 {
        win[1] = win[1].min(r / d);
    } else if d < 0.0 {
        win[0] = win[0].max(r / d);
    } else if r.is_nan() || r < 0.0 {
        *win = [f32::INFINITY, f32::NEG_INFINITY];
    }
}

/// The raster shift per unit of lens position at the two ends of a micropolygon's blur factor
/// range (x, y): a sample at lens position `l` sees it shifted by between `k0·l` and `k1·l`.
#[derive(Clone, Copy, Debug)]
struct LensShift {
    k0: [f32; 2],
    k1: [f32; 2],
}

impl LensShift {
    const NONE: LensShift = LensShift { k0: [0.0; 2], k1: [0.0; 2] };

    fn new(l: &Lens, factors: [f32; 2]) -> LensShift {
        LensShift { k0: [l.scale[0] * factors[0], l.scale[1] * factors[0]], k1: [l.scale[0] * factors[1], l.scale[1] * factors[1]] }
    }
    /// False only when no point of the box `lo..hi` (x, y), shifted for `s`'s lens position,
    /// is `s` (with [`QUICK_SLACK`]): the full test would miss it.
    #[inline(always)]
    fn covers(&self, s: &BlurSample, lo: [f32; 2], hi: [f32; 2]) -> bool {
        let mut ok = true;
        for k in 0..2 {
            let (p, q) = (self.k0[k] * s.lens[k], self.k1[k] * s.lens[k]);
            let (shift_lo, shift_hi) = if p < q { (p, q) } else { (q, p) };
            let v = if k == 0 { s.x } else { s.y };
            ok &= v >= lo[k] + shift_lo - QUICK_SLACK && v <= hi[k] + shift_hi + QUICK_SLACK;
        }
        ok
    }
}

/// Tests sample `s` against a micropolygon (corners per key) seen at the sample's time through
/// its lens position: the hit and the corners of the two triangles as tested.
#[inline]
fn test_blurred(corners: &[[Vec3; 4]], blur: &GridBlur, lens: Option<&Lens>, s: &BlurSample, near: f32, far: f32) -> Option<(Hit, [[u8; 3]; 2])> {
    let (a, b, w) = segment(&blur.times, s.t);
    let mut q = [Vec3::ZERO; 4];
    for (c, out) in q.iter_mut().enumerate() {
        *out = lerp3(corners[a][c], corners[b][c], w);
    }
    if let Some(l) = lens {
        for p in &mut q {
            let f = l.factor(p.z);
            p.x += f * l.scale[0] * s.lens[0];
            p.y += f * l.scale[1] * s.lens[1];
        }
    }
    let quad = [[q[0].x, q[0].y], [q[1].x, q[1].y], [q[2].x, q[2].y], [q[3].x, q[3].y]];
    let tris = [Triangle::new(&quad, [0, 1, 2]), Triangle::new(&quad, [0, 2, 3])];
    let corners_of = [tris[0].map_or([0, 1, 2], |t| t.corners), tris[1].map_or([0, 2, 3], |t| t.corners)];
    for (second, tri) in tris.iter().enumerate() {
        let Some(tri) = tri else { continue };
        let Some(wt) = tri.barycentric(s.x, s.y) else { continue };
        let c = tri.corners.map(usize::from);
        let z = q[c[0]].z + wt[1] * (q[c[1]].z - q[c[0]].z) + wt[2] * (q[c[2]].z - q[c[0]].z);
        if !(z >= near && z <= far) {
            return None;
        }
        return Some((Hit { z, w: [wt[1], wt[2]], second: second == 1 }, corners_of));
    }
    None
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests: a failed unwrap is a failed test
mod tests {
    use super::*;

    #[test]
    fn groupings_cover_pure_time_pure_lens_and_mixes() {
        let both = BlurConfig { shutter: [0.0, 1.0], motion: true, lens: Some(Lens { scale: [1.0, 1.0], inv_focal: 0.1, max_radius: 100.0 }) };
        let motion = BlurConfig { lens: None, ..both };
        let lens = BlurConfig { motion: false, ..both };
        assert_eq!(groupings(16, &motion), vec![(16, (1, 1))]);
        assert_eq!(groupings(16, &lens), vec![(1, (4, 4))]);
        assert_eq!(groupings(64, &both), vec![(64, (1, 1)), (16, (2, 2)), (4, (4, 4)), (1, (8, 8))]);
        assert_eq!(groupings(4096, &motion), vec![(64, (1, 1))]);
        // One sample per pixel: 4, 16 and 64 classes are offered too.
        assert_eq!(groupings(1, &motion), vec![(1, (1, 1)), (4, (1, 1)), (16, (1, 1)), (64, (1, 1))]);
        assert_eq!(groupings(9, &motion), vec![(9, (1, 1))]);
        assert_eq!(groupings(1, &both)[..3], [(1, (1, 1)), (4, (1, 1)), (1, (2, 2))]);
        // A moving sharp grid takes pure time slices; a still blurred one pure lens cells.
        let g = |slices, lens| Grouping { slices, lens, ..Grouping::default() };
        let (time, lens_only) = (g(64, (1, 1)), g(1, (8, 8)));
        assert!(time.cost(1.0, (80.0, 0.0), (0.0, 0.0), 64) < lens_only.cost(1.0, (80.0, 0.0), (0.0, 0.0), 64));
        assert!(lens_only.cost(1.0, (0.0, 0.0), (6.0, 6.0), 64) < time.cost(1.0, (0.0, 0.0), (6.0, 6.0), 64));
    }

    /// A moving, defocused grid: `nu × nv` micropolygons over `[x0, x0 + w] × [y0, y0 + w]`,
    /// depth from `z0` to `z1` across u, moved by `moves[k]` (x, y, z) at key `k` after the
    /// first.
    fn blurred_grid(nu: u32, (x0, y0, w): (f32, f32, f32), (z0, z1): (f32, f32), times: Vec<f32>, moves: &[Vec3], lens: Option<Lens>) -> ShadedGrid {
        let mut pos = Vec::new();
        for j in 0..=nu {
            for i in 0..=nu {
                let (u, v) = (i as f32 / nu as f32, j as f32 / nu as f32);
                pos.push(Vec3::new(x0 + w * u + 0.3 * v, y0 + w * v, z0 + (z1 - z0) * u));
            }
        }
        let keys = moves.iter().flat_map(|&m| pos.iter().map(move |&p| p + m)).collect();
        let n = pos.len();
        let mut g = ShadedGrid {
            key: crate::shaded::PrimKey::root(1),
            nu,
            nv: nu,
            ci: vec![Vec3::ONE; n],
            oi: Vec::new(),
            aov: Vec::new(),
            pos,
            visible: Vec::new(),
            matte: false,
            smooth: true,
            bound: crate::math::Rect::EMPTY,
            first_mp: 0,
            mp_stride: nu,
            lod: None,
            solid: None,
            blur: Some(Box::new(GridBlur { times, keys, lens, leads: true })),
        };
        g.compute_bound();
        g
    }

    #[test]
    fn blurred_sampling_hits_exactly_the_samples_a_test_of_every_sample_hits() {
        use crate::filter::{Filter, FilterKind};
        use crate::hider::{DepthFilter, HiderConfig};
        let lens = Lens { scale: [40.0, 40.0], inv_focal: 0.1, max_radius: 100.0 };
        let blur = BlurConfig { shutter: [0.0, 1.0], motion: true, lens: Some(lens) };
        let cfg = HiderConfig {
            samples_x: 4,
            samples_y: 4,
            jitter: true,
            seed: 5,
            filter: Filter { kind: FilterKind::Box, xwidth: 1.0, ywidth: 1.0 },
            transparency: false,
            solids: Default::default(),
            depth_filter: DepthFilter::Min,
            near: 0.01,
            far: 1.0e6,
            blur: Some(blur),
            aov_stride: 0,
        };
        let grids = [
            // Fast, two keys, crossing the bucket (one linear box per micropolygon).
            blurred_grid(6, (-30.0, 2.0, 9.0), (6.0, 9.0), vec![0.0, 1.0], &[Vec3::new(50.0, 6.0, 1.0)], Some(lens)),
            // Still, out of focus (lens cells).
            blurred_grid(5, (3.0, 4.0, 8.0), (5.0, 20.0), vec![0.0], &[], Some(lens)),
            // Three keys, turning back (keys inside the shutter: the general path).
            blurred_grid(4, (2.0, 1.0, 6.0), (9.0, 11.0), vec![0.0, 0.5, 1.0], &[Vec3::new(12.0, 3.0, 0.0), Vec3::new(-4.0, 9.0, 2.0)], Some(lens)),
            // Keys starting inside the shutter: positions hold before the first.
            blurred_grid(4, (8.0, 8.0, 5.0), (9.0, 10.0), vec![0.4, 1.0], &[Vec3::new(-9.0, 0.0, 0.0)], None),
        ];
        for (which, grid) in grids.iter().enumerate() {
            let mut h = BucketHider::new();
            h.begin(&cfg, 0, 0, 16, 16);
            h.sample(&cfg, grid);
            let gb = grid.blur.as_deref().unwrap();
            let (n, row) = (grid.pos.len(), grid.row());
            let (mut expected_hits, mut hit_somewhere) = (0u64, 0);
            for smp in &h.blur_samples.all {
                let mut nearest = f32::INFINITY;
                for iv in 0..grid.nv as usize {
                    for iu in 0..grid.nu as usize {
                        let k0 = iv * row + iu;
                        let corners: Vec<[Vec3; 4]> = (0..gb.times.len())
                            .map(|k| {
                                let pos = if k == 0 { &grid.pos[..] } else { &gb.keys[(k - 1) * n..k * n] };
                                [k0, k0 + 1, k0 + row + 1, k0 + row].map(|v| pos[v])
                            })
                            .collect();
                        if let Some((hit, _)) = test_blurred(&corners, gb, gb.lens.as_ref(), smp, cfg.near, cfg.far) {
                            expected_hits += 1;
                            nearest = nearest.min(hit.z);
                        }
                    }
                }
                hit_somewhere += usize::from(nearest.is_finite());
                assert_eq!(h.z[smp.idx as usize].to_bits(), nearest.to_bits(), "grid {which}, sample {smp:?}");
            }
            assert_eq!(h.stats().sample_hits, expected_hits, "grid {which}");
            assert!(hit_somewhere > 20, "grid {which} reaches the bucket: {hit_somewhere}");
        }
    }

    #[test]
    fn a_time_window_holds_every_time_the_box_meets_the_region() {
        let b = |x0: f32, x1: f32, y0: f32, y1: f32| [Vec3::new(x0, y0, 1.0), Vec3::new(x1, y1, 1.0)];
        let cases = [
            (b(-40.0, -39.0, 3.0, 4.0), b(60.0, 61.0, 3.0, 4.0)),
            (b(5.0, 6.0, -30.0, -29.0), b(5.5, 6.5, 50.0, 51.0)),
            (b(30.0, 31.0, 3.0, 4.0), b(-30.0, -29.0, 12.0, 13.0)),
            (b(3.0, 4.0, 3.0, 4.0), b(3.0, 4.0, 3.0, 4.0)),
            (b(40.0, 41.0, 3.0, 4.0), b(40.0, 41.0, 3.0, 4.0)),
        ];
        for (a, z) in cases {
            let linear = LinearBox::new(a, z, 2.0);
            let grow = [1.5, 0.5];
            let win = linear.window([16.0, 16.0], grow, 0.0);
            for k in 0..=2000 {
                let t = k as f32 / 1000.0;
                let (lo, hi) = linear.at(t);
                let meets = |g: f32| lo.x - grow[0] - g <= 16.0 && hi.x + grow[0] + g >= 0.0 && lo.y - grow[1] - g <= 16.0 && hi.y + grow[1] + g >= 0.0;
                let inside = t >= win[0] && t <= win[1];
                // Every time it meets the region is in the window, and the window is no wider
                // than its slack.
                assert!(!meets(0.0) || inside, "{a:?} {z:?} at {t}: {win:?}");
                assert!(!inside || meets(2.0 * WINDOW_SLACK), "{a:?} {z:?} at {t}: {win:?}");
            }
        }
        assert_eq!(one_segment(&[0.0, 1.0], [0.1, 0.9]), Some((0, 1)));
        assert_eq!(one_segment(&[0.0, 0.5, 1.0], [0.1, 0.9]), None);
        assert_eq!(one_segment(&[0.0, 0.5, 1.0], [0.5, 0.9]), Some((1, 2)));
        assert_eq!(one_segment(&[0.4, 1.0], [0.1, 0.9]), None);
        assert_eq!(one_segment(&[0.3], [0.1, 0.9]), Some((0, 0)));
    }

    #[test]
    fn concentric_map_stays_in_the_disk() {
        for i in 0..=32 {
            for j in 0..=32 {
                let [x, y] = concentric_disk(i as f32 / 32.0, j as f32 / 32.0);
                assert!(x * x + y * y <= 1.0 + 1e-5 && x.is_finite() && y.is_finite());
            }
        }
    }
}
