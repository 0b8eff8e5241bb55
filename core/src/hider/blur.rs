//! The hider's blurred variant: motion blur and depth of field, chosen by the frame's effects
//! (`HiderConfig::blur`); frames without either never enter this file.
//!
//! Every sample gets a time in the shutter and a position on the lens, deterministic functions
//! of its pixel, sample index and the frame seed (as its position is), so that neighbouring
//! buckets and farm workers agree bit for bit. A pixel's samples take distinct time strata and
//! distinct lens cells (an `sx × sy` grid over the lens, mapped to the unit disk by Shirley and
//! Chiu's concentric map), each dealt by its own per-pixel permutation, so time, lens and
//! position are stratified and decorrelated. The samples are then grouped into *classes* in a
//! few ways ([`groupings`]: time slices × lens cells), and each grid uses the grouping with the
//! fewest expected tests for its motion and circle of confusion.
//!
//! A micropolygon is tested, class by class, only against the samples of that class in the
//! pixels its sub-bound reaches: its corners over the class's time range (the keys inside it
//! included) widened by its circle of confusion over the class's lens positions. So a moving
//! micropolygon costs its path's length and the number of slices, not the samples of its whole
//! swept bound. Each sample then sees the micropolygon at its own time (keys blended linearly)
//! through its own lens position, and hits are kept exactly as the sharp path keeps them.

use super::raster::{Kernel, Triangle};
use super::{BlurConfig, BucketHider, Hit, Micropolygon, mix64, tie_key};
use crate::lens::Lens;
use crate::motion::{lerp3, segment};
use crate::shaded::{GridBlur, ShadedGrid};
use glam::Vec3;

/// Most sample classes per pixel (time slices × lens cells): more would cost a micropolygon
/// more sub-bounds than it saves tests.
pub const MAX_CLASSES: usize = 64;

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
    /// The region's samples class by class, each class's pixels row by row.
    samples: Vec<BlurSample>,
    /// Where each (class, pixel)'s samples start in `samples` (one more entry at the end).
    starts: Vec<u32>,
    /// Per class: the range of its samples' times and the box of their lens positions.
    class_time: Vec<[f32; 2]>,
    class_lens: Vec<[f32; 4]>,
}

impl Grouping {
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
    groupings: Vec<Grouping>,
    /// Scratch: a pixel's permutations.
    time_rank: Vec<u32>,
    lens_rank: Vec<u32>,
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
/// for motion, pure lens cells for depth of field, and with both, mixes in between.
pub(super) fn groupings(n: usize, blur: &BlurConfig) -> Vec<(usize, (usize, usize))> {
    let classes = divisor_at_most(n, MAX_CLASSES);
    match (blur.motion, blur.lens.is_some()) {
        (true, false) => vec![(classes, (1, 1))],
        (false, _) => vec![(1, lens_grid(classes))],
        (true, true) => {
            let mut v = vec![(classes, (1, 1))];
            let mut lens = 4;
            while lens < classes {
                if classes.is_multiple_of(lens) {
                    v.push((classes / lens, lens_grid(lens)));
                }
                lens *= 4;
            }
            v.push((1, lens_grid(classes)));
            v
        }
    }
}

/// A deterministic permutation of `0..out.len()` for one pixel and stream (Fisher-Yates driven
/// by a hash chain).
fn permutation(px: i64, py: i64, seed: u32, stream: u64, out: &mut [u32]) {
    for (i, v) in out.iter_mut().enumerate() {
        *v = i as u32;
    }
    let mut h = mix64(((px as u32 as u64) | ((py as u32 as u64) << 32)) ^ mix64(stream ^ u64::from(seed)));
    for i in (1..out.len()).rev() {
        h = mix64(h.wrapping_add(0x9e37_79b9_7f4a_7c15));
        let j = (h % (i as u64 + 1)) as usize;
        out.swap(i, j);
    }
}

/// A number in `[0, 1)` for one sample of one pixel and stream (24-bit resolution).
fn unit(px: i64, py: i64, sample: usize, seed: u32, stream: u64) -> f32 {
    let h = mix64(((px as u32 as u64) | ((py as u32 as u64) << 32)) ^ mix64(stream ^ ((sample as u64) << 32) ^ u64::from(seed)));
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
    /// and distinct lens cells (an `sx × sy` grid over the lens), each by its own permutation,
    /// so time, lens and position are stratified and decorrelated.
    pub(super) fn lay_out_blur(&mut self, blur: &BlurConfig) {
        let n = self.sx * self.sy;
        let [open, close] = blur.shutter;
        let pixels = self.region_w * self.region_h;
        let seed = self.seed;
        let (sx, sy) = (self.sx, self.sy);
        let b = &mut self.blur_samples;
        super::reset(&mut b.all, pixels * n, BlurSample::default());
        super::reset(&mut b.unit_time, pixels * n, 0.0);
        super::reset(&mut b.time_rank, n, 0);
        super::reset(&mut b.lens_rank, n, 0);
        for prow in 0..self.region_h {
            for pcol in 0..self.region_w {
                let (px, py) = (self.ox + pcol as i64, self.oy + prow as i64);
                permutation(px, py, seed, TIME_STREAM, &mut b.time_rank);
                permutation(px, py, seed, LENS_STREAM, &mut b.lens_rank);
                let pixel = prow * self.region_w + pcol;
                for s in 0..n {
                    let idx = (prow * sy + s / sx) * self.strata_w + pcol * sx + s % sx;
                    let u = if blur.motion { ((b.time_rank[s] as f32 + unit(px, py, s, seed, TIME_STREAM)) / n as f32).min(1.0f32.next_down()) } else { 0.0 };
                    let l = if blur.lens.is_some() {
                        let cell = b.lens_rank[s] as usize;
                        let (cx, cy) = (cell % sx, cell / sx);
                        concentric_disk((cx as f32 + unit(px, py, s, seed, LENS_STREAM)) / sx as f32, (cy as f32 + unit(px, py, s, seed, CLASS_STREAM)) / sy as f32)
                    } else {
                        [0.0, 0.0]
                    };
                    let (x, y) = (self.xs.get(idx).copied().unwrap_or(f32::NAN), self.ys.get(idx).copied().unwrap_or(f32::NAN));
                    b.all[pixel * n + s] = BlurSample { x, y, t: open + (close - open) * u, lens: l, idx: idx as u32 };
                    b.unit_time[pixel * n + s] = u;
                }
            }
        }
        let wanted = groupings(n, blur);
        b.groupings.resize_with(wanted.len(), Grouping::default);
        for (g, &(slices, lens)) in b.groupings.iter_mut().zip(&wanted) {
            g.slices = slices;
            g.lens = lens;
            let classes = g.classes();
            // Counting sort by (class, pixel).
            super::reset(&mut g.starts, classes * pixels + 1, 0);
            for (k, smp) in b.all.iter().enumerate() {
                let slot = g.class_of(b.unit_time[k], smp.lens) * pixels + k / n;
                g.starts[slot + 1] += 1;
            }
            for k in 1..g.starts.len() {
                g.starts[k] += g.starts[k - 1];
            }
            super::reset(&mut g.samples, b.all.len(), BlurSample::default());
            super::reset(&mut g.class_time, classes, [f32::INFINITY, f32::NEG_INFINITY]);
            super::reset(&mut g.class_lens, classes, [f32::INFINITY, f32::NEG_INFINITY, f32::INFINITY, f32::NEG_INFINITY]);
            let mut fill = g.starts.clone();
            for (k, smp) in b.all.iter().enumerate() {
                let class = g.class_of(b.unit_time[k], smp.lens);
                let slot = class * pixels + k / n;
                g.samples[fill[slot] as usize] = *smp;
                fill[slot] += 1;
                let ct = &mut g.class_time[class];
                *ct = [ct[0].min(smp.t), ct[1].max(smp.t)];
                let cl = &mut g.class_lens[class];
                *cl = [cl[0].min(smp.lens[0]), cl[1].max(smp.lens[0]), cl[2].min(smp.lens[1]), cl[3].max(smp.lens[1])];
            }
        }
    }

    /// Samples a blurred grid (see the module docs); `tie_base` as [`BucketHider::sample`]
    /// took it.
    pub(super) fn sample_blurred(&mut self, cfg: &super::HiderConfig, grid: &ShadedGrid, blur: &GridBlur, tie_base: u32) {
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
        let (pc0, pc1) = (self.useful_cols.0 / self.sx, self.useful_cols.1 / self.sx);
        let (pr0, pr1) = (self.useful_rows.0 / self.sy, self.useful_rows.1 / self.sy);
        if pc0 > pc1 || pr0 > pr1 {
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
        let pixels = self.region_w * self.region_h;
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
                let mut mpoly = Micropolygon { grid, verts, tie: tie_base + local, order: tie_key(grid.key, grid.first_mp + local), corners: [[0, 1, 2], [0, 2, 3]], kernel: dummy_kernel };
                let mut hits = 0u64;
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
                    if hi.z < near || lo.z > far {
                        continue;
                    }
                    let (mut x0, mut x1, mut y0, mut y1) = (lo.x, hi.x, lo.y, hi.y);
                    // The blur factors over the class's depths, for the per-sample quick reject.
                    let mut factors = [0.0, 0.0];
                    if let Some(l) = &lens {
                        let f = [l.factor(hi.z), l.factor(lo.z)];
                        factors = f;
                        let cl = grouping.class_lens[class];
                        let sx = shift_range(l.scale[0], f, [cl[0], cl[1]]);
                        let sy = shift_range(l.scale[1], f, [cl[2], cl[3]]);
                        (x0, x1, y0, y1) = (x0 + sx[0], x1 + sx[1], y0 + sy[0], y1 + sy[1]);
                    }
                    if !(x1 >= 0.0 && x0 <= rw && y1 >= 0.0 && y0 <= rh) {
                        continue;
                    }
                    // Pixels whose samples can lie in the sub-bound (a sample sits in [p, p+1)).
                    let col = |v: f32| (v.max(0.0) as usize).min(self.region_w - 1);
                    let rowp = |v: f32| (v.max(0.0) as usize).min(self.region_h - 1);
                    let (c0, c1) = (col(x0).max(pc0), col(x1).min(pc1));
                    let (r0, r1) = (rowp(y0).max(pr0), rowp(y1).min(pr1));
                    let quick = QuickBox::new(&boxes, &blur.times, [t0, t1], lens.as_ref(), factors);
                    for pr in r0..=r1 {
                        let run = class * pixels + pr * self.region_w;
                        let (Some(&from), Some(&to)) = (grouping.starts.get(run + c0), grouping.starts.get(run + c1 + 1)) else { continue };
                        let Some(row) = grouping.samples.get(from as usize..to as usize) else { continue };
                        self.stats.sample_tests += row.len() as u64;
                        for smp in row {
                            if !quick.may_hit(smp, &boxes, &blur.times) {
                                continue;
                            }
                            let Some((hit, tris)) = test_blurred(&corners, blur, lens.as_ref(), smp, near, far) else { continue };
                            let idx = smp.idx as usize;
                            if let Some(window) = grid.lod
                                && !window.admits(self.lod_number(idx))
                            {
                                continue;
                            }
                            mpoly.corners = tris;
                            hits += 1;
                            if self.transparency {
                                self.record_transparent(&mpoly, idx, &hit);
                            } else {
                                self.record_opaque(&mpoly, idx, &hit);
                            }
                        }
                    }
                }
                self.stats.sample_hits += hits;
                self.bucket_hits += hits;
            }
        }
        self.blur_samples.groupings[choice] = grouping;
    }

}

/// A micropolygon's quick, conservative test for the samples of one class: its box per key at
/// the sample's time (boxes blend as their corners do: the blend of two boxes holds the blend
/// of any two points in them), shifted by the sample's lens position times the class's blur
/// factor range. When the class's times lie between two keys, the box is a linear function of
/// time, set up once here.
/// `lo`, `dlo`, `hi`, `dhi` (x, y each) of a box `lo + dlo·t` .. `hi + dhi·t`.
type LinearBox = ([f32; 2], [f32; 2], [f32; 2], [f32; 2]);

struct QuickBox {
    /// The box as a linear function of time, when it is one over the class.
    linear: Option<LinearBox>,
    /// The lens shift per unit of lens position at the two ends of the factor range (x, y).
    k0: [f32; 2],
    k1: [f32; 2],
}

/// Slack for the blends' rounding (pixels).
const QUICK_SLACK: f32 = 1e-3;

impl QuickBox {
    fn new(boxes: &[[Vec3; 2]], times: &[f32], [t0, t1]: [f32; 2], lens: Option<&Lens>, factors: [f32; 2]) -> QuickBox {
        let (a0, b0, _) = segment(times, t0);
        let (a1, b1, _) = segment(times, t1);
        let linear = if (a0, b0) == (a1, b1) {
            if a0 == b0 {
                let (lo, hi) = (boxes[a0][0], boxes[a0][1]);
                Some(([lo.x, lo.y], [0.0, 0.0], [hi.x, hi.y], [0.0, 0.0]))
            } else {
                let (ta, tb) = (times[a0], times[b0]);
                let inv = 1.0 / (tb - ta);
                let line = |a: Vec3, b: Vec3| {
                    let d = (b - a) * inv;
                    ([a.x - d.x * ta, a.y - d.y * ta], [d.x, d.y])
                };
                let (lo, dlo) = line(boxes[a0][0], boxes[b0][0]);
                let (hi, dhi) = line(boxes[a0][1], boxes[b0][1]);
                Some((lo, dlo, hi, dhi))
            }
        } else {
            None
        };
        let (k0, k1) = match lens {
            Some(l) => ([l.scale[0] * factors[0], l.scale[1] * factors[0]], [l.scale[0] * factors[1], l.scale[1] * factors[1]]),
            None => ([0.0; 2], [0.0; 2]),
        };
        QuickBox { linear, k0, k1 }
    }

    /// False only when the full test would miss `s`.
    #[inline(always)]
    fn may_hit(&self, s: &BlurSample, boxes: &[[Vec3; 2]], times: &[f32]) -> bool {
        let (lo, hi) = match self.linear {
            Some((lo, dlo, hi, dhi)) => ([lo[0] + dlo[0] * s.t, lo[1] + dlo[1] * s.t], [hi[0] + dhi[0] * s.t, hi[1] + dhi[1] * s.t]),
            None => {
                let (a, b, w) = segment(times, s.t);
                let (l, h) = (lerp3(boxes[a][0], boxes[b][0], w), lerp3(boxes[a][1], boxes[b][1], w));
                ([l.x, l.y], [h.x, h.y])
            }
        };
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
        assert_eq!(groupings(1, &both), vec![(1, (1, 1)), (1, (1, 1))]);
        // A moving sharp grid takes pure time slices; a still blurred one pure lens cells.
        let g = |slices, lens| Grouping { slices, lens, ..Grouping::default() };
        let (time, lens_only) = (g(64, (1, 1)), g(1, (8, 8)));
        assert!(time.cost(1.0, (80.0, 0.0), (0.0, 0.0), 64) < lens_only.cost(1.0, (80.0, 0.0), (0.0, 0.0), 64));
        assert!(lens_only.cost(1.0, (0.0, 0.0), (6.0, 6.0), 64) < time.cost(1.0, (0.0, 0.0), (6.0, 6.0), 64));
    }

    #[test]
    fn permutations_are_permutations_and_differ_by_pixel() {
        let mut a = vec![0; 16];
        let mut b = vec![0; 16];
        permutation(3, 4, 7, CLASS_STREAM, &mut a);
        permutation(4, 3, 7, CLASS_STREAM, &mut b);
        let mut sorted = a.clone();
        sorted.sort_unstable();
        assert_eq!(sorted, (0..16).collect::<Vec<_>>());
        assert_ne!(a, b);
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
