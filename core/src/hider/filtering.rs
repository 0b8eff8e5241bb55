//! Reconstruction, the hider's filtering half: a bucket's samples become its pixels.
//! Visible-point lists are composited front to back first (transparent frames); then each
//! pixel is the filter-weighted mean of the samples within the filter's reach (a separable
//! scatter for separable filters, a general gather otherwise), with a guard against negative
//! lobes cancelling the weights, and z follows the frame's depth filter over its own samples.

use super::*;

impl BucketHider {
    /// Filters the bucket's pixels into `out`.
    ///
    /// Each pixel is Σ weight·sample / Σ weight over the samples within the filter radius of
    /// its centre (premultiplied RGBA; alpha = coverage·opacity; negative-lobed filters may
    /// ring slightly outside [0, 1], unclamped). A point filter, or weights that sum to nothing,
    /// gives the plain mean of the pixel's own samples. z follows `cfg.depth_filter` over the
    /// pixel's own samples: a sample's depth is its nearest opaque hit (mattes included;
    /// semi-transparent layers give no depth); Max and Average use only samples that hit;
    /// Midpoint is the mean of the nearest two opaque depths, infinite when there is no second.
    pub fn resolve(&mut self, cfg: &HiderConfig, out: &mut BucketPixels) {
        out.x0 = self.x0;
        out.y0 = self.y0;
        out.width = self.x1 - self.x0;
        out.height = self.y1 - self.y0;
        let n = (out.width as usize) * (out.height as usize);
        out.rgba.clear();
        out.rgba.resize(n, [0.0; 4]);
        out.z.clear();
        out.z.resize(n, f32::INFINITY);
        out.aov.clear();
        out.aov.resize(n * self.aov_stride, 0.0);
        // Nothing hit (or nothing reached the region): every sample is still empty, and every
        // path below would give exactly these zeros and infinite depths.
        if n == 0 || self.strata_w == 0 || !self.prepared || self.bucket_hits == 0 {
            return;
        }
        if !self.positioned {
            self.lay_out_positions();
        }
        if self.transparency {
            self.composite_lists(&cfg.solids);
        }
        let filter = cfg.filter;
        if self.table.as_ref().map(FilterTable::filter) != Some(&filter) {
            self.table = Some(FilterTable::new(&filter));
        }
        let samples: &[[f32; 4]] = if self.transparency { &self.composite } else { &self.rgba };
        let radius = filter.radius();
        match &self.table {
            _ if filter.is_point() => {
                self.filter_pixels(samples, cfg.depth_filter, out, None::<&fn(f32, f32) -> f32>, (0.0, 0.0));
            }
            Some(t) if t.is_separable() => {
                let mut scratch = std::mem::take(&mut self.scatter);
                self.filter_separable(samples, t, radius, &mut scratch, out);
                self.scatter = scratch;
                self.fill_depth(cfg.depth_filter, out);
            }
            // The radial kinds are cheap to evaluate directly; fix the kind so the formula inlines.
            _ if filter.kind == FilterKind::CatmullRom => {
                let f = Filter { kind: FilterKind::CatmullRom, ..filter };
                self.filter_pixels(samples, cfg.depth_filter, out, Some(&|dx, dy| f.weight(dx, dy)), radius);
            }
            _ if filter.kind == FilterKind::Disk => {
                let f = Filter { kind: FilterKind::Disk, ..filter };
                self.filter_pixels(samples, cfg.depth_filter, out, Some(&|dx, dy| f.weight(dx, dy)), radius);
            }
            _ => {
                self.filter_pixels(samples, cfg.depth_filter, out, Some(&|dx, dy| filter.weight(dx, dy)), radius);
            }
        }
        if self.aov_stride > 0 {
            self.filter_aov(&filter, out);
        }
    }
    /// Filters the output variables of every bucket pixel: the same weighted mean over the same
    /// strata as colour (samples that hit nothing count as zeros, as they do for colour), with
    /// the same fallback to the pixel's own samples. Weights come from the filter's formula, a
    /// gather per pixel: simple, and run only in frames with AOVs.
    fn filter_aov(&self, filter: &Filter, out: &mut BucketPixels) {
        let stride = self.aov_stride;
        let (sxf, syf) = (self.sx as f32, self.sy as f32);
        let radius = if filter.is_point() { (0.0, 0.0) } else { filter.radius() };
        let width = out.width as usize;
        let mut acc = vec![0.0f32; stride];
        for (o, pixel) in out.aov.chunks_exact_mut(stride).enumerate() {
            let (lx, ly) = (o % width + self.margin_x, o / width + self.margin_y);
            let (cx, cy) = (lx as f32 + 0.5, ly as f32 + 0.5);
            acc.fill(0.0);
            let (mut wsum, mut wabs) = (0.0f32, 0.0f32);
            let cols = strata_range(cx - radius.0, cx + radius.0, sxf, self.strata_w);
            let rows = strata_range(cy - radius.1, cy + radius.1, syf, self.strata_h);
            if let (false, Some((clo, chi)), Some((rlo, rhi))) = (filter.is_point(), cols, rows) {
                for r in rlo..=rhi {
                    for idx in r * self.strata_w + clo..=r * self.strata_w + chi {
                        let w = filter.weight(self.xs[idx] - cx, self.ys[idx] - cy);
                        for (a, v) in acc.iter_mut().zip(&self.aov[idx * stride..(idx + 1) * stride]) {
                            *a += w * v;
                        }
                        wsum += w;
                        wabs += w.abs();
                    }
                }
            }
            if wsum.is_nan() || wsum <= 1e-12 || wsum < NEGATIVE_LOBE_GUARD * wabs {
                acc.fill(0.0);
                wsum = 0.0;
                for r in ly * self.sy..(ly + 1) * self.sy {
                    for idx in r * self.strata_w + lx * self.sx..r * self.strata_w + (lx + 1) * self.sx {
                        for (a, v) in acc.iter_mut().zip(&self.aov[idx * stride..(idx + 1) * stride]) {
                            *a += v;
                        }
                        wsum += 1.0;
                    }
                }
            }
            for (p, a) in pixel.iter_mut().zip(&acc) {
                *p = a / wsum;
            }
        }
    }
    /// Separable filters, scattered: each sample looks up its per-axis weights for the few
    /// pixel columns and rows it reaches once, then adds their products to those pixels. This
    /// costs 2K table look-ups per sample instead of K² (K ≈ filter width + 1). Samples are
    /// visited in region order, so every pixel's sum has one fixed order.
    fn filter_separable(&self, samples: &[[f32; 4]], table: &FilterTable, radius: (f32, f32), sc: &mut Scatter, out: &mut BucketPixels) {
        if table.is_nonnegative() {
            self.scatter_separable::<false>(samples, table, radius, sc, out);
        } else {
            self.scatter_separable::<true>(samples, table, radius, sc, out);
        }
    }
    /// [`Self::filter_separable`] for filters with (`SIGNED`) or without negative lobes: only
    /// the former need Σ|w| for the guard against cancelled weights.
    ///
    /// The sums live in an accumulator padded by one pixel on every side. Then a sample in a
    /// stratum whose samples all reach the same two neighbouring pixels, or one pixel at the
    /// bucket's edge and the padding beyond it, takes the short path ([`PairReach`]): two x
    /// by two y weights, four updates, no bookkeeping. With a 2-pixel-wide filter that is
    /// nearly every sample. The padding's sums are never read, and a real pixel gets exactly
    /// the updates the general path gives it: each pixel gets at most one update per sample,
    /// in region order whichever path a sample takes, so the sums keep their one fixed order.
    fn scatter_separable<const SIGNED: bool>(&self, samples: &[[f32; 4]], table: &FilterTable, (rx, ry): (f32, f32), sc: &mut Scatter, out: &mut BucketPixels) {
        let (w, h) = (out.width as usize, out.height as usize);
        let pw = w + 2;
        reset(&mut sc.acc, pw * (h + 2), PixelSum::default());
        if w == 0 || h == 0 {
            return;
        }
        let (mx, my) = (self.margin_x as f32, self.margin_y as f32);
        // (Converted once: a usize to f32 conversion takes several instructions.)
        let (wn, hn) = ((w, w as f32), (h, h as f32));
        // What each stratum column (row) reaches, worked out once per bucket.
        stratum_reaches(&mut sc.cols, self.strata_w, self.sx, rx, mx, wn);
        stratum_reaches(&mut sc.rows, self.strata_h, self.sy, ry, my, hn);
        // Pixel centres, as the weights below take them, and one past the last (the right
        // padding's, for the pixel-pair path).
        let centres = |out: &mut Vec<f32>, m: f32, n: usize| {
            out.clear();
            out.extend((0..=n).map(|k| m + k as f32 + 0.5));
        };
        centres(&mut sc.centre_x, mx, w);
        centres(&mut sc.centre_y, my, h);
        let no_pairs = sc.no_pairs;
        let pairs = |out: &mut Vec<PairReach>, reaches: &[StratumReach], centres: &[f32], n: usize| {
            out.clear();
            out.extend(reaches.iter().map(|&r| if no_pairs { PairReach::NONE } else { PairReach::of(r, centres, n) }));
        };
        pairs(&mut sc.pair_cols, &sc.cols, &sc.centre_x, w);
        pairs(&mut sc.pair_rows, &sc.rows, &sc.centre_y, h);
        let general = General { table, rx, ry, mx, my, wn, hn, pw, cx: &sc.centre_x, cy: &sc.centre_y };
        let n = samples.len();
        let (xs, ys) = (self.xs.get(..n).unwrap_or_default(), self.ys.get(..n).unwrap_or_default());
        let rows = xs.chunks_exact(self.strata_w).zip(ys.chunks_exact(self.strata_w)).zip(samples.chunks_exact(self.strata_w));
        // The columns that reach anything: the margins' outer strata reach no pixel.
        let reaching = |r: &StratumReach| *r != StratumReach::Nothing;
        let first = sc.cols.iter().position(reaching).unwrap_or(sc.cols.len());
        let last = sc.cols.iter().rposition(reaching).map_or(first, |k| k + 1);
        // A shared bucket's band: strata rows that reach none of its pixels are skipped (only
        // rows that cannot: every band pixel gets exactly the updates, in the order, it gets in
        // the whole bucket).
        let band = self.band.map_or((0, usize::MAX), |b| b.strata);
        for (r, ((((row_x, row_y), row_smp), &row_reach), pr)) in rows.zip(&sc.rows).zip(&sc.pair_rows).enumerate() {
            if row_reach == StratumReach::Nothing || r < band.0 || r > band.1 {
                continue;
            }
            let cols = sc.cols.get(first..last).unwrap_or_default().iter().zip(sc.pair_cols.get(first..last).unwrap_or_default());
            let strata = row_x.get(first..).unwrap_or_default().iter().zip(row_y.get(first..).unwrap_or_default()).zip(row_smp.get(first..).unwrap_or_default()).zip(cols);
            for (((&x, &y), s), (&col_reach, pc)) in strata {
                if !(pc.holds(x) && pr.holds(y)) {
                    general.scatter::<SIGNED>(x, y, s, row_reach, col_reach, &mut sc.acc, &mut sc.wx);
                    continue;
                }
                let wx = [table.weight_x(x - pc.c0), table.weight_x(x - pc.c1)];
                let wy = [table.weight_y(y - pr.c0), table.weight_y(y - pr.c1)];
                let base = pr.at * pw + pc.at;
                let Some(px) = sc.acc.get_mut(base..base + pw + 2) else { continue };
                let sample = PixelSum::sample(s);
                if wy[0] != 0.0 {
                    px[0].add::<SIGNED>(sample, wx[0] * wy[0]);
                    px[1].add::<SIGNED>(sample, wx[1] * wy[0]);
                }
                if wy[1] != 0.0 {
                    px[pw].add::<SIGNED>(sample, wx[0] * wy[1]);
                    px[pw + 1].add::<SIGNED>(sample, wx[1] * wy[1]);
                }
            }
        }
        let sums = sc.acc.chunks_exact(pw).skip(1).take(h).flat_map(|row| &row[1..=w]);
        for (o, p) in sums.enumerate() {
            let wsum = p.wsum;
            // Without negative lobes Σ|w| is Σw, which the guard never rejects.
            let wabs = if SIGNED { p.wabs } else { wsum };
            out.rgba[o] = if wsum.is_nan() || wsum <= 1e-12 || wsum < NEGATIVE_LOBE_GUARD * wabs {
                self.own_mean(samples, self.margin_x + o % w, self.margin_y + o / w)
            } else {
                (p.colour / wsum).to_array()
            };
        }
    }
    /// Plain mean of a pixel's own samples (local pixel coordinates).
    fn own_mean(&self, samples: &[[f32; 4]], lx: usize, ly: usize) -> [f32; 4] {
        let mut acc = [0.0f32; 4];
        let mut n = 0.0f32;
        for r in ly * self.sy..(ly + 1) * self.sy {
            let span = r * self.strata_w + lx * self.sx..r * self.strata_w + (lx + 1) * self.sx;
            for s in &samples[span] {
                for k in 0..4 {
                    acc[k] += s[k];
                }
                n += 1.0;
            }
        }
        acc.map(|a| a / n)
    }
    /// The z output of every bucket pixel.
    fn fill_depth(&self, mode: DepthFilter, out: &mut BucketPixels) {
        let w = out.width as usize;
        // A shared bucket's band: its rows only.
        let (first, end) = self.band.map_or((0, usize::MAX), |b| b.rows);
        for (o, z) in out.z.iter_mut().enumerate() {
            if o / w.max(1) < first || o / w.max(1) >= end {
                continue;
            }
            let (lx, ly) = (self.margin_x + o % w, self.margin_y + o / w);
            *z = self.pixel_depth(mode, (ly * self.sy, (ly + 1) * self.sy - 1), (lx * self.sx, (lx + 1) * self.sx - 1));
        }
    }
    /// Filters every bucket pixel from `samples`: weighted by `weight` over the strata within
    /// `radius` of its centre, or (no weight, or weights summing to nothing) the plain mean of
    /// the pixel's own samples. Samples are visited in one fixed order.
    pub(super) fn filter_pixels<W: Fn(f32, f32) -> f32>(&self, samples: &[[f32; 4]], depth_filter: DepthFilter, out: &mut BucketPixels, weight: Option<&W>, (rx, ry): (f32, f32)) {
        let (sxf, syf) = (self.sx as f32, self.sy as f32);
        let width = out.width as usize;
        // A shared bucket's band: only its rows (the others are left as they are).
        let (first, end) = self.band.map_or((0, out.height as usize), |b| b.rows);
        for by in first..end.min(out.height as usize) {
            let ly = by + self.margin_y;
            let rows = strata_range(ly as f32 + 0.5 - ry, ly as f32 + 0.5 + ry, syf, self.strata_h);
            for bx in 0..width {
                let lx = bx + self.margin_x;
                let own_cols = (lx * self.sx, (lx + 1) * self.sx - 1);
                let own_rows = (ly * self.sy, (ly + 1) * self.sy - 1);
                let (cx, cy) = (lx as f32 + 0.5, ly as f32 + 0.5);
                let mut acc = [0.0f32; 4];
                let mut wsum = 0.0f32;
                let mut wabs = 0.0f32;
                if let Some(weight) = weight {
                    let cols = strata_range(cx - rx, cx + rx, sxf, self.strata_w);
                    if let (Some((clo, chi)), Some((rlo, rhi))) = (cols, rows) {
                        for r in rlo..=rhi {
                            let span = r * self.strata_w + clo..=r * self.strata_w + chi;
                            for ((&x, &y), s) in self.xs[span.clone()].iter().zip(&self.ys[span.clone()]).zip(&samples[span]) {
                                let w = weight(x - cx, y - cy);
                                for k in 0..4 {
                                    acc[k] += w * s[k];
                                }
                                wsum += w;
                                wabs += w.abs();
                            }
                        }
                    }
                }
                if wsum.is_nan() || wsum <= 1e-12 || wsum < NEGATIVE_LOBE_GUARD * wabs {
                    acc = [0.0; 4];
                    wsum = 0.0;
                    for r in own_rows.0..=own_rows.1 {
                        let span = r * self.strata_w + own_cols.0..=r * self.strata_w + own_cols.1;
                        for s in &samples[span] {
                            for k in 0..4 {
                                acc[k] += s[k];
                            }
                            wsum += 1.0;
                        }
                    }
                }
                // Full coverage gives alpha exactly 1: Σw·1 and Σw are the same float sums.
                let o = by * width + bx;
                out.rgba[o] = acc.map(|a| a / wsum);
                out.z[o] = self.pixel_depth(depth_filter, own_rows, own_cols);
            }
        }
    }
    /// Composites every sample's visible points front to back over its opaque hit.
    fn composite_lists(&mut self, solids: &crate::csg::SolidTable) {
        let n = self.heads.len();
        self.composite.clear();
        self.composite.reserve(n);
        for idx in 0..n {
            let mut p = self.heads[idx];
            if p == NO_POINT {
                self.composite.push(self.rgba[idx]);
                continue;
            }
            self.sorted.clear();
            while p != NO_POINT {
                let vp = self.points[p as usize];
                self.sorted.push(vp);
                p = vp.next;
            }
            self.sorted.sort_unstable_by(VisPoint::order);
            let (zb, tie) = (self.z[idx], self.tie[idx]);
            let tb = self.tie_order(tie);
            let mut trans = Vec3::ONE;
            let mut colour = Vec3::ZERO;
            let mut alpha = 0.0f32;
            // The nearest opaque surface of a solid seen by this sample: its depth for z output.
            let mut solid_depth = None;
            if !solids.is_empty() {
                self.walk.start(solids);
            }
            for vp in &self.sorted {
                // Points behind the final opaque hit were stored before it arrived: skip them.
                if vp.z > zb || (vp.z == zb && vp.tie > tb) {
                    continue;
                }
                // A solid's surface is seen only where the ray goes into or out of the solid.
                if vp.solid != 0 && !self.walk.cross(solids, vp.solid - 1) {
                    continue;
                }
                let oi = Vec3::from_array(vp.oi);
                if vp.solid != 0 && oi.min_element() >= 1.0 && solid_depth.is_none() {
                    solid_depth = Some(vp.z);
                }
                if !vp.matte {
                    colour += trans * Vec3::from_array(vp.ci);
                    alpha += (trans * oi).element_sum() / 3.0;
                }
                trans *= Vec3::ONE - oi;
                if trans.max_element() <= 0.0 {
                    break;
                }
            }
            if tie != NO_HIT {
                let s = self.rgba[idx];
                colour += trans * Vec3::new(s[0], s[1], s[2]);
                alpha += trans.element_sum() / 3.0 * s[3];
            }
            self.composite.push(colour.extend(alpha).to_array());
            // The solid's surface hides what the z-buffer holds behind it (the buffer holds only
            // surfaces of no solid, and a sample's depth is its nearest opaque surface).
            if let Some(z) = solid_depth.filter(|&z| z < zb) {
                if self.track_second {
                    self.z2[idx] = zb;
                }
                self.z[idx] = z;
                if tie == NO_HIT {
                    self.tie[idx] = SOLID_HIT;
                }
            }
        }
    }
    /// The z output of one pixel from its own strata.
    fn pixel_depth(&self, mode: DepthFilter, rows: (usize, usize), cols: (usize, usize)) -> f32 {
        let mut best = match mode {
            DepthFilter::Max => f32::NEG_INFINITY,
            _ => f32::INFINITY,
        };
        let (mut sum, mut hits) = (0.0f64, 0u32);
        for r in rows.0..=rows.1 {
            for c in cols.0..=cols.1 {
                let idx = r * self.strata_w + c;
                let z = self.z[idx];
                let hit = self.tie[idx] != NO_HIT;
                match mode {
                    DepthFilter::Min => best = best.min(z),
                    DepthFilter::Max if hit => best = best.max(z),
                    DepthFilter::Average if hit => {
                        sum += f64::from(z);
                        hits += 1;
                    }
                    DepthFilter::Midpoint if hit => {
                        // No surface behind: the midpoint is at infinity (nothing to shadow).
                        let z2 = self.z2.get(idx).copied().unwrap_or(f32::INFINITY);
                        best = best.min(if z2.is_finite() { 0.5 * (z + z2) } else { f32::INFINITY });
                    }
                    _ => {}
                }
            }
        }
        match mode {
            DepthFilter::Average if hits > 0 => (sum / f64::from(hits)) as f32,
            DepthFilter::Average => f32::INFINITY,
            DepthFilter::Max if best == f32::NEG_INFINITY => f32::INFINITY,
            _ => best,
        }
    }
}

/// A pixel whose filter weights sum to less than this fraction of their absolute sum (negative
/// lobes cancelling the positive ones, as catmull-rom or sinc with one sample per pixel can) is
/// the plain mean of its own samples instead.
const NEGATIVE_LOBE_GUARD: f32 = 0.25;

/// Per-pixel accumulators of the scattered (separable) filter.
#[derive(Debug, Default)]
pub(super) struct Scatter {
    pub(super) acc: Vec<PixelSum>,
    /// Per stratum column and row of the region: what its samples reach.
    pub(super) cols: Vec<StratumReach>,
    pub(super) rows: Vec<StratumReach>,
    /// Bucket pixel centres in region coordinates, per column and row.
    pub(super) centre_x: Vec<f32>,
    pub(super) centre_y: Vec<f32>,
    /// x weights of a sample reaching more columns than fit on the stack (huge filters).
    pub(super) wx: Vec<f32>,
    /// Per stratum column and row: the pixel pair its samples reach, if one ([`PairReach`]).
    pub(super) pair_cols: Vec<PairReach>,
    pub(super) pair_rows: Vec<PairReach>,
    /// Tests turn the short path off, to compare it with the general one bit for bit.
    pub(super) no_pairs: bool,
}

/// Bucket pixel column `i` (0-based) has its centre at local x = `m + i + 0.5` (`m` the
/// margin). The columns (or rows) `lo..=hi` whose centre lies within `r` of `v`, of `n`; i32
/// casts stand in for floor and ceil (libm calls on baseline x86-64; usize casts cost several
/// instructions more), taken only below `n`: anything at or past it gives `hi = n - 1`, or (for
/// `lo`) an empty range. Neither end ever decreases as `v` grows (every step is monotonic).
#[inline(always)]
pub(super) fn reach(v: f32, r: f32, m: f32, (n, nf): (usize, f32)) -> Option<(usize, usize)> {
    // The ceiling of a positive value (for which an i32 cast is the floor).
    let ceil_positive = |a: f32| {
        let t = a as i32;
        if (t as f32) < a { t + 1 } else { t }
    };
    let (a, b) = (v - r - 0.5 - m, v + r - 0.5 - m);
    if a > 0.0 && b < nf {
        // Inside the region on both sides (most samples): the clamps below cannot bite,
        // and `b < n` already keeps `hi` at most `n - 1`.
        let (lo, hi) = (ceil_positive(a), b as i32);
        return (lo <= hi).then_some((lo as usize, hi as usize));
    }
    if !(b >= 0.0) || a >= nf {
        return None;
    }
    let hi = if b < nf { (b as i32 as usize).min(n - 1) } else { n - 1 };
    let lo = if a <= 0.0 { 0 } else { ceil_positive(a) as usize };
    (lo <= hi).then_some((lo, hi))
}

/// The least position a sample of stratum `k` (of `s` per pixel) can take, and the most one of
/// stratum `k - 1` can: `k / s`, computed as [`BucketHider::lay_out_positions`] scales.
#[inline]
pub(super) fn stratum_start(k: usize, s: usize) -> f32 {
    let v = k as u32 as f32;
    if s.is_power_of_two() { v * (1.0 / s as f32) } else { v / s as f32 }
}

/// What each of `count` stratum columns (rows), `s` per pixel, reaches ([`reach`] with `r`, `m`,
/// `nn`), from the extent its samples' positions can take: neither end of a reach decreases as
/// the position grows, so equal reaches at both ends of the extent hold for every sample in
/// it. Only strata that a reach boundary crosses are left to look their samples up one by one.
pub(super) fn stratum_reaches(out: &mut Vec<StratumReach>, count: usize, s: usize, r: f32, m: f32, nn: (usize, f32)) {
    out.clear();
    out.extend((0..count).map(|k| {
        let (lo, hi) = (stratum_start(k, s), stratum_start(k + 1, s));
        // Left of the pixels, or right of them, for every position in between ([`reach`]'s own
        // test, at the extent's ends).
        if !(hi + r - 0.5 - m >= 0.0) || lo - r - 0.5 - m >= nn.1 {
            return StratumReach::Nothing;
        }
        // Strata edges often fall on reach boundaries (a radius of a whole or half pixel), and
        // a sample lies exactly on its stratum's edge only rarely: the ends are left out.
        let (inner_lo, inner_hi) = (lo.next_up(), hi.next_down());
        // Both ends of a reach are monotonic, so the positions sharing one reach form an
        // interval, and equal reaches at two positions hold between them; "no reach" is not (it
        // is either side of the pixels), so it proves nothing. The stratum's middle gives the
        // reach; rounding in `reach` can move a boundary a few steps into the stratum from
        // its end, so the interval is searched for, not assumed to be the whole stratum.
        let mid = (lo + hi) * 0.5;
        match reach(mid, r, m, nn) {
            Some(inner) if inner_lo <= mid && mid <= inner_hi => {
                let same = |v: f32| reach(v, r, m, nn) == Some(inner);
                let (first, last) = (last_holding(mid, inner_lo, same), last_holding(mid, inner_hi, same));
                StratumReach::Inside { lo: first.next_down(), hi: last.next_up(), reach: inner }
            }
            _ => StratumReach::Varies,
        }
    }));
}

/// Of the positions from `from` to `to` (both non-negative, in either order), the one nearest
/// `to` where `holds` does, given that it holds at `from` and changes at most once on the way:
/// a binary search over the floats in between (for non-negative floats, the order of their
/// bits is the order of their values).
fn last_holding(from: f32, to: f32, holds: impl Fn(f32) -> bool) -> f32 {
    if holds(to) {
        return to;
    }
    let (mut yes, mut no) = (from.to_bits(), to.to_bits());
    while yes.abs_diff(no) > 1 {
        let probe = yes.min(no) + yes.abs_diff(no) / 2;
        if holds(f32::from_bits(probe)) { yes = probe } else { no = probe }
    }
    f32::from_bits(yes)
}

/// What the samples of one stratum column (or row) reach in the filter ([`reach`]).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub(super) enum StratumReach {
    /// No bucket pixel, whatever the sample's position.
    #[default]
    Nothing,
    /// This reach for every position strictly between `lo` and `hi` (the ends ask [`reach`]).
    Inside { lo: f32, hi: f32, reach: (usize, usize) },
    /// A reach boundary crosses the stratum: ask per sample.
    Varies,
}

impl StratumReach {
    /// The reach of a sample at `v` in this stratum.
    #[inline(always)]
    pub(super) fn of(self, v: f32, r: f32, m: f32, nn: (usize, f32)) -> Option<(usize, usize)> {
        match self {
            StratumReach::Nothing => None,
            StratumReach::Inside { lo, hi, reach: inner } if v > lo && v < hi => Some(inner),
            StratumReach::Inside { .. } | StratumReach::Varies => reach(v, r, m, nn),
        }
    }
}

/// One pixel's filter sums, kept together so that a sample's update touches one place.
#[derive(Clone, Copy, Debug, Default)]
pub(super) struct PixelSum {
    /// Σ w·sample (premultiplied RGBA).
    colour: Vec4,
    /// Σ w.
    wsum: f32,
    /// Σ |w|: with few samples, a filter's negative lobes can cancel nearly all of its weight,
    /// and dividing by the tiny remainder would blow a pixel up.
    wabs: f32,
}

impl PixelSum {
    /// A sample's colour for [`PixelSum::add`], and whether it is empty.
    #[inline(always)]
    fn sample(s: &[f32; 4]) -> (Vec4, bool) {
        let colour = Vec4::from_array(*s);
        (colour, colour.cmpeq(Vec4::ZERO).all())
    }
    /// Adds a sample with weight `wt`. An empty sample adds exactly nothing to the colour sum
    /// (which starts at +0 and so never becomes -0): only its weight counts.
    #[inline(always)]
    fn add<const SIGNED: bool>(&mut self, (colour, empty): (Vec4, bool), wt: f32) {
        if !empty {
            self.colour += colour * wt;
        }
        self.wsum += wt;
        if SIGNED {
            self.wabs += wt.abs();
        }
    }
}

/// A stratum column (or row) all of whose samples strictly between `lo` and `hi` reach the
/// same two neighbouring pixels of the padded accumulator, `at` and `at + 1` (a bucket pixel
/// `k` is `k + 1` there), centred at `c0` and `c1`. Either both are bucket pixels, or one is
/// and the other is padding at the bucket's edge, on the side of the pixel's centre the
/// stratum lies on (so the padding is the neighbour the sample would reach next). Any other
/// stratum is [`PairReach::NONE`], which no position holds.
#[derive(Clone, Copy, Debug)]
pub(super) struct PairReach {
    pub(super) lo: f32,
    pub(super) hi: f32,
    c0: f32,
    c1: f32,
    pub(super) at: usize,
}

impl PairReach {
    const NONE: PairReach = PairReach { lo: f32::INFINITY, hi: f32::NEG_INFINITY, c0: 0.0, c1: 0.0, at: 0 };

    /// Whether a sample at `v` takes this pair.
    #[inline(always)]
    fn holds(&self, v: f32) -> bool {
        v > self.lo && v < self.hi
    }

    /// The pair of a stratum that reaches `reach`, with the bucket's `n` pixel centres (and
    /// the one past the last) in `centres`.
    pub(super) fn of(reach: StratumReach, centres: &[f32], n: usize) -> PairReach {
        let StratumReach::Inside { lo, hi, reach: (a, b) } = reach else { return Self::NONE };
        let centre = |k: usize| centres.get(k).copied();
        let pair = if b == a + 1 {
            centre(a).zip(centre(b)).map(|(c0, c1)| (a + 1, c0, c1))
        } else if a == 0 && b == 0 && centre(0).is_some_and(|c| hi <= c) {
            // Left of the first centre: the padding column before it (its weight never read).
            centre(0).map(|c1| (0, c1 - 1.0, c1))
        } else if a == b && b + 1 == n && centre(b).is_some_and(|c| lo >= c) {
            // Right of the last centre: the padding column after it.
            centre(b).zip(centre(n)).map(|(c0, c1)| (n, c0, c1))
        } else {
            None
        };
        pair.map_or(Self::NONE, |(at, c0, c1)| PairReach { lo, hi, c0, c1, at })
    }
}

/// What [`General::scatter`] needs of the bucket: the filter, the margins and pixel counts
/// ([`reach`]'s inputs), the padded accumulator's row length and the pixel centres.
struct General<'a> {
    table: &'a FilterTable,
    rx: f32,
    ry: f32,
    mx: f32,
    my: f32,
    wn: (usize, f32),
    hn: (usize, f32),
    pw: usize,
    cx: &'a [f32],
    cy: &'a [f32],
}

impl General<'_> {
    /// Adds one sample to every pixel its reach covers: the path of samples that take no
    /// [`PairReach`] (near a reach boundary, or filters wider than two pixels). Kept out of
    /// line, so that the short path's loop keeps its values in registers.
    #[inline(never)]
    #[allow(clippy::too_many_arguments)]
    fn scatter<const SIGNED: bool>(&self, x: f32, y: f32, s: &[f32; 4], row_reach: StratumReach, col_reach: StratumReach, acc: &mut [PixelSum], wx_big: &mut Vec<f32>) {
        let (Some((ylo, yhi)), Some((xlo, xhi))) = (row_reach.of(y, self.ry, self.my, self.hn), col_reach.of(x, self.rx, self.mx, self.wn)) else { return };
        let sample = PixelSum::sample(s);
        let cols = xhi - xlo + 1;
        let mut wx_small = [0.0f32; MAX_REACH];
        let wx: &mut [f32] = if cols <= MAX_REACH {
            &mut wx_small[..cols]
        } else {
            wx_big.resize(cols, 0.0);
            &mut wx_big[..cols]
        };
        for (v, &c) in wx.iter_mut().zip(self.cx.get(xlo..).unwrap_or_default()) {
            *v = self.table.weight_x(x - c);
        }
        for (j, &c) in (ylo..=yhi).zip(self.cy.get(ylo..).unwrap_or_default()) {
            let wy = self.table.weight_y(y - c);
            if wy == 0.0 {
                continue;
            }
            // Bucket pixel (i, j) is (i + 1, j + 1) in the padded accumulator.
            let base = (j + 1) * self.pw + xlo + 1;
            let Some(px) = acc.get_mut(base..base + cols) else { continue };
            for (p, &wx) in px.iter_mut().zip(wx.iter()) {
                p.add::<SIGNED>(sample, wx * wy);
            }
        }
    }
}

/// Pixel columns one sample's x weights can cover on the stack: a filter radius up to
/// [`MAX_MARGIN`] + 1/2 (the widest margin) reaches at most this many pixel centres; wider
/// filters use [`Scatter::wx`].
const MAX_REACH: usize = 2 * MAX_MARGIN as usize + 2;
