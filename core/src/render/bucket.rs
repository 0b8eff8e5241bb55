//! One bucket's processing: [`BucketRenderer::render_bucket`] takes the bucket's work
//! (primitives filed there, split pieces and shaded grids forwarded to it), splits, dices,
//! shades, samples, forwards what spills right or down, and returns the bucket's filtered
//! pixels; [`RenderStats`] counts what it did.
//!
//! Within a bucket, work goes nearest first, so that occlusion culling finds what hides a grid
//! already sampled: a grid (or a primitive that cannot leave the bucket) behind opaque hits at
//! every sample it can reach is skipped. The pixels do not depend on the order either way.

use super::routing::{Route, forward_chained, forward_pieces, last_bucket, not_earlier, reaches_band, route};
use super::setup::{frame_query, frame_shading};
use super::stitch;
use super::{BucketSink, FrameSetup, WorkItem};
use crate::attrs::{Attributes, Interpolation};
use crate::geom::{Decision, Prim};
use crate::grid::Grid;
use crate::hider::{BucketHider, BucketPixels, HiderStats};
use crate::math::Rect;
use crate::shade::{Light, shade_grid_with};
use crate::shaded::ShadedGrid;
use glam::Vec3;
use reyes_sched::BucketId;
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// Counters of one bucket or one frame (they add up).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RenderStats {
    /// Primitives received (filed or forwarded).
    pub prims_in: u64,
    /// Primitives culled (off screen, outside near/far or clipping planes, back-facing, or hidden
    /// by their level of detail).
    pub prims_culled: u64,
    /// Splits made.
    pub splits: u64,
    /// Splits made because a piece straddled the eye plane.
    pub eye_splits: u64,
    /// Pieces still at the eye plane (and in view) when eye splits ran out: diced as they are,
    /// their micropolygons at or behind the eye dropped.
    pub eye_split_culled: u64,
    /// Grids diced (and shaded, but for those counted in `grids_backfacing`).
    pub grids: u64,
    /// Micropolygons diced (and shaded, but for those of `grids_backfacing`).
    pub micropolygons: u64,
    /// Samples taken (sample positions tested inside a micropolygon).
    pub samples: u64,
    /// Primitives forwarded to later buckets.
    pub prims_forwarded: u64,
    /// Shaded grids (whole, or the pieces later buckets need) forwarded to later buckets.
    pub grids_forwarded: u64,
    /// Micropolygons in the forwarded grids.
    pub micropolygons_forwarded: u64,
    /// Grids (or forwarded pieces) not sampled in a bucket because everything they could reach
    /// there was already covered by nearer opaque surfaces (occlusion culling).
    #[serde(default)]
    pub grids_occluded: u64,
    /// Primitives dropped unsplit and undiced because they could reach only this bucket and
    /// were hidden there (occlusion culling).
    #[serde(default)]
    pub prims_occluded: u64,
    /// Grids diced but not surface-shaded, sampled or forwarded: with `Sides 1`, every
    /// micropolygon faced away (`Attribute "cull" "backfacing" 1`, the default).
    #[serde(default)]
    pub grids_backfacing: u64,
    /// Nanoseconds spent splitting/bounding, dicing, shading, sampling, filtering.
    pub ns_split: u64,
    /// Dicing time.
    pub ns_dice: u64,
    /// Shading time.
    pub ns_shade: u64,
    /// Sampling time.
    pub ns_sample: u64,
    /// Part of `ns_sample` spent on grids forwarded from earlier buckets.
    pub ns_sample_forwarded: u64,
    /// Filtering time.
    pub ns_filter: u64,
    /// Time from a bucket's start until its junk was out (early forwarding), for
    /// [`reyes_sched::simulate`]; summed like the other times.
    pub ns_until_forwarded: u64,
    /// Most bytes of shaded grids held back at once for sampling after the junk was out
    /// (early forwarding; the largest over the buckets added together).
    pub peak_deferred_bytes: u64,
    /// Delayed archives whose geometry was built here (their bucket first needed them).
    #[serde(default)]
    pub archives_expanded: u64,
    /// Primitives built from those archives.
    #[serde(default)]
    pub archive_prims: u64,
}

impl RenderStats {
    /// Adds another counter set into this one.
    pub fn add(&mut self, o: &RenderStats) {
        self.prims_in += o.prims_in;
        self.prims_culled += o.prims_culled;
        self.splits += o.splits;
        self.eye_splits += o.eye_splits;
        self.eye_split_culled += o.eye_split_culled;
        self.grids += o.grids;
        self.micropolygons += o.micropolygons;
        self.samples += o.samples;
        self.peak_deferred_bytes = self.peak_deferred_bytes.max(o.peak_deferred_bytes);
        self.prims_forwarded += o.prims_forwarded;
        self.grids_forwarded += o.grids_forwarded;
        self.micropolygons_forwarded += o.micropolygons_forwarded;
        self.grids_occluded += o.grids_occluded;
        self.prims_occluded += o.prims_occluded;
        self.grids_backfacing += o.grids_backfacing;
        self.ns_split += o.ns_split;
        self.ns_dice += o.ns_dice;
        self.ns_shade += o.ns_shade;
        self.ns_sample += o.ns_sample;
        self.ns_sample_forwarded += o.ns_sample_forwarded;
        self.ns_filter += o.ns_filter;
        self.ns_until_forwarded += o.ns_until_forwarded;
        self.archives_expanded += o.archives_expanded;
        self.archive_prims += o.archive_prims;
    }
}

/// Drops what it is given, with an error: for primitives that cannot spill, processed where no
/// junk may go any more (it would be a bug in the bound that said so).
struct NoSpill;

impl BucketSink for NoSpill {
    fn forward(&mut self, dest: BucketId, _item: WorkItem) {
        tracing::error!(%dest, "a primitive bounded inside its bucket spilled after the bucket's junk was committed; dropped");
    }
}

/// A renderer's rebuildable buffers, handed from a parked bucket to the next one
/// ([`BucketRenderer::park`], [`BucketRenderer::resume`]).
#[derive(Debug, Default)]
pub struct RenderScratch {
    hider: crate::hider::HiderScratch,
    grid: Grid,
    shaded: Option<ShadedGrid>,
    stack: Vec<(f32, Prim)>,
    children: Vec<Prim>,
    pixels: BucketPixels,
    edge_points: Vec<Vec3>,
    spare_grids: Vec<ShadedGrid>,
}

/// Per-thread (per-worker-slot) reusable state for rendering buckets: the scratch grid, the
/// hider's sample buffers, the shaded-grid buffer and the work stack are kept between buckets, so
/// the hot loops allocate nothing once warmed up.
#[derive(Debug, Default)]
pub struct BucketRenderer {
    grid: Grid,
    shaded: Option<ShadedGrid>,
    hider: BucketHider,
    /// Primitives to process, each with its nearest depth; the nearest is on top.
    stack: Vec<(f32, Prim)>,
    children: Vec<Prim>,
    /// Grids forwarded from earlier buckets, waiting to be sampled among the primitives in
    /// order of nearest depth (the nearest last), so that occlusion culling finds their
    /// occluders already sampled.
    pending: Vec<(f32, ShadedGrid)>,
    pixels: BucketPixels,
    edge_points: Vec<Vec3>,
    /// The bucket being rendered (between [`BucketRenderer::begin_bucket`] and
    /// [`BucketRenderer::finish_bucket`]) and the hider's counters at its start.
    current: Option<(BucketId, HiderStats)>,
    /// A shared bucket's part ([`BucketRenderer::begin_part`]): its image rows `[first, end)`.
    band: Option<(u32, u32)>,
    /// False for a shared bucket's parts other than part 0: they send no junk, so nothing is
    /// cut into pieces for later buckets.
    sends_junk: bool,
    /// Early forwarding: shaded grids kept for sampling after the bucket's junk is out
    /// ([`BucketRenderer::defer_sampling`]), their bytes, and buffers of sampled ones for reuse.
    deferring: bool,
    /// Held-back grids, each with whether it was forwarded here from an earlier bucket.
    deferred: Vec<(ShadedGrid, bool)>,
    deferred_bytes: usize,
    /// Primitives that cannot spill into another bucket, processed after the junk is out.
    deferred_prims: Vec<Prim>,
    spare_grids: Vec<ShadedGrid>,
    /// Per micropolygon of the grid being forwarded: its raster bound (scratch of
    /// [`forward_pieces`]).
    mp_bounds: Vec<Rect>,
    /// The shading-language machines, for primitives with compiled shaders.
    shading: crate::shading::run::ShadingScratch,
    /// Where this renderer's `bake3d`/`bake` calls put their points when not into the frame's
    /// sink ([`BucketRenderer::collect_bakes`]).
    bakes: Option<crate::pointcloud::PointClouds>,
    /// Motion blur: the dicing grid of a later motion key, the camera-space positions of every
    /// later key of the grid being shaded, and its first key's positions before shading.
    key_grid: Grid,
    motion_keys: Vec<Vec3>,
    unshaded_p: Vec<Vec3>,
}

/// Shaded grids a renderer holds back for sampling after its junk is out, at most: past it,
/// grids are sampled at once (the junk then simply goes out later).
pub const DEFER_LIMIT_BYTES: usize = 24 << 20;

/// Spare shaded-grid buffers a renderer keeps for deferred grids.
const SPARE_GRIDS: usize = 64;

/// Approximate heap bytes of a shaded grid (its per-vertex and per-micropolygon arrays).
fn grid_bytes(g: &ShadedGrid) -> usize {
    (g.pos.capacity() + g.ci.capacity() + g.oi.capacity()) * std::mem::size_of::<Vec3>() + g.visible.capacity()
}

impl BucketRenderer {
    /// A renderer with empty scratch buffers.
    pub fn new() -> Self {
        Self::default()
    }

    /// Renders one bucket from its work, forwarding spill to `sink`; returns its pixels.
    ///
    /// The result depends only on the *set* of work items, not their order: the hider breaks
    /// ties by key, and dicing decisions depend only on the primitive and the camera.
    pub fn render_bucket(&mut self, setup: &FrameSetup, bucket: BucketId, work: Vec<WorkItem>, sink: &mut dyn BucketSink, stats: &mut RenderStats) -> &BucketPixels {
        self.begin_bucket(setup, bucket);
        self.add_work(setup, work, sink, stats);
        self.finish_bucket(setup, stats)
    }

    /// Starts a bucket: clears the hider's samples for its pixels. Work may then be added in any
    /// number of parts ([`Self::add_work`]) before [`Self::finish_bucket`] filters the pixels;
    /// the result is the same as one [`Self::render_bucket`] of all the parts (early start).
    pub fn begin_bucket(&mut self, setup: &FrameSetup, bucket: BucketId) {
        debug_assert!(self.deferred.is_empty(), "the last bucket was finished, which samples what it held back");
        self.deferring = false;
        self.band = None;
        self.sends_junk = true;
        self.bakes = None;
        let (x0, y0, x1, y1) = setup.bucket_pixels(bucket);
        self.current = Some((bucket, self.hider.stats()));
        self.hider.set_occlusion_culling(setup.limits.occlusion_culling);
        self.hider.begin(&setup.hider, x0, y0, x1, y1);
        if let Some(kib) = setup.textures.memory_kib {
            crate::texture::cache::global().set_limit(kib.saturating_mul(1024));
        }
    }

    /// Starts one part of a bucket shared among workers ([`reyes_sched::Part`]): the whole
    /// bucket's work is added as usual, but only the part's band of rows is sampled, filtered and
    /// returned by [`Self::finish_bucket`], and pieces that cannot reach the band are skipped
    /// (part 0 keeps every piece that sends junk; the other parts send none, and their sink
    /// should drop anything). The band's pixels are the whole bucket's, bit for bit.
    pub fn begin_part(&mut self, setup: &FrameSetup, bucket: BucketId, part: reyes_sched::Part) {
        self.begin_bucket(setup, bucket);
        if part.is_whole() {
            return;
        }
        let (first, end) = setup.part_rows(bucket, part);
        self.hider.restrict_rows(&setup.hider, first, end);
        self.band = Some((first, end));
        self.sends_junk = part.sends_junk();
    }

    /// Splits, dices, shades and samples one part of the current bucket's work, forwarding what
    /// spills right or down to `sink`. Without a begun bucket there is nothing to add to and the
    /// work is ignored.
    pub fn add_work(&mut self, setup: &FrameSetup, work: Vec<WorkItem>, sink: &mut dyn BucketSink, stats: &mut RenderStats) {
        let Some((bucket, _)) = self.current else { return };
        self.stack.clear();
        self.pending.clear();
        for item in work {
            // A blurred grid travels on along its chain as soon as it arrives (before any
            // deferral: its junk must be out with the bucket's).
            if let WorkItem::Grid(g) = &item
                && let Some(b) = &g.blur
                && self.sends_junk
            {
                forward_chained(setup, bucket, g, b.leads, &mut self.mp_bounds, sink, stats);
            }
            match item {
                WorkItem::Grid(g) if self.deferring && self.deferred_bytes < DEFER_LIMIT_BYTES => {
                    self.deferred_bytes += grid_bytes(&g);
                    self.deferred.push((g, true));
                }
                WorkItem::Grid(g) => self.pending.push((g.nearest_depth(), g)),
                WorkItem::Prim(p) => {
                    stats.prims_in += 1;
                    self.stack.push((nearest_depth(setup, &p), p));
                }
            }
        }
        // Nearest first, so that what hides others is sampled before them (occlusion culling);
        // equal depths in a stable order. The pixels do not depend on the order.
        self.stack.sort_by(|(za, a), (zb, b)| zb.total_cmp(za).then(b.key.cmp(&a.key)));
        self.pending.sort_by(|(za, a), (zb, b)| zb.total_cmp(za).then((b.key, b.first_mp).cmp(&(a.key, a.first_mp))));
        self.drain_stack(setup, bucket, sink, stats);
    }

    /// Processes the work stack until it is empty (splitting pushes the pieces back on it),
    /// sampling each waiting forwarded grid once no primitive left is nearer than it.
    fn drain_stack(&mut self, setup: &FrameSetup, bucket: BucketId, sink: &mut dyn BucketSink, stats: &mut RenderStats) {
        loop {
            let grid_first = match (self.pending.last(), self.stack.last()) {
                (None, None) => break,
                (Some(_), None) => true,
                (None, Some(_)) => false,
                (Some((zg, _)), Some((zp, _))) => zg <= zp,
            };
            if grid_first {
                if let Some((_, g)) = self.pending.pop() {
                    let t = Instant::now();
                    self.hider.sample(&setup.hider, &g);
                    let ns = t.elapsed().as_nanos() as u64;
                    stats.ns_sample += ns;
                    stats.ns_sample_forwarded += ns;
                    self.recycle(g);
                }
            } else if let Some((_, prim)) = self.stack.pop() {
                self.process(setup, bucket, prim, sink, stats);
            }
        }
    }

    /// Early forwarding: from now until [`Self::finish_deferred`], work added to the current
    /// bucket is split, diced, shaded and forwarded at once, but its grids are sampled only
    /// then, and primitives that cannot spill into another bucket (their filter-grown bound,
    /// with a pixel to spare, ends inside this one) wait whole. Everything the bucket sends to
    /// others is therefore out when [`Self::add_work`] returns, before the sampling and
    /// filtering that are most of a bucket's time, and its neighbours need not wait for those.
    /// (Up to [`DEFER_LIMIT_BYTES`] of grids wait; later ones are sampled at once.) The pixels
    /// are the same: sampling is order-independent.
    pub fn defer_sampling(&mut self) {
        self.deferring = true;
    }

    /// Renders what was held back since [`Self::defer_sampling`] — the primitives that cannot
    /// spill (whatever they forward anyway goes to `sink`, with an error: it would come after
    /// the junk was committed), then the grids — and ends deferral.
    pub fn finish_deferred(&mut self, setup: &FrameSetup, sink: &mut dyn BucketSink, stats: &mut RenderStats) {
        self.finish_deferred_until(setup, sink, stats, &|| false);
    }

    /// [`Self::finish_deferred`], stopping between primitives and grids once `stop()` says so
    /// (a worker's slot is wanted by a bucket others wait for). Returns true when everything
    /// held back is rendered; otherwise the rest stays held (the bucket may be parked and
    /// resumed) and calling it again goes on.
    pub fn finish_deferred_until(&mut self, setup: &FrameSetup, sink: &mut dyn BucketSink, stats: &mut RenderStats, stop: &dyn Fn() -> bool) -> bool {
        self.deferring = false;
        if let Some((bucket, _)) = self.current {
            let before = stats.prims_forwarded + stats.grids_forwarded;
            // Nearest first, as add_work does (the order does not change the pixels).
            self.deferred_prims.sort_by_cached_key(|p| std::cmp::Reverse((OrderedDepth::of(nearest_depth(setup, p)), p.key)));
            while let Some(prim) = self.deferred_prims.pop() {
                if stop() {
                    self.deferred_prims.push(prim);
                    return false;
                }
                self.stack.clear();
                self.stack.push((f32::NEG_INFINITY, prim));
                self.drain_stack(setup, bucket, sink, stats);
            }
            if stats.prims_forwarded + stats.grids_forwarded != before {
                tracing::error!(%bucket, "primitives bounded inside their bucket spilled after its junk was committed");
            }
        }
        self.deferred_prims.clear();
        stats.peak_deferred_bytes = stats.peak_deferred_bytes.max(self.deferred_bytes as u64);
        self.deferred_bytes = 0;
        let mut grids = std::mem::take(&mut self.deferred);
        // Nearest last (popped first), as add_work orders its work, for occlusion culling.
        grids.sort_by_cached_key(|(g, _)| std::cmp::Reverse((OrderedDepth::of(g.nearest_depth()), g.key, g.first_mp)));
        let mut finished = true;
        while let Some((g, forwarded)) = grids.pop() {
            if stop() {
                grids.push((g, forwarded));
                finished = false;
                break;
            }
            let t = Instant::now();
            self.hider.sample(&setup.hider, &g);
            let ns = t.elapsed().as_nanos() as u64;
            stats.ns_sample += ns;
            if forwarded {
                stats.ns_sample_forwarded += ns;
            }
            self.recycle(g);
        }
        self.deferred = grids;
        finished
    }

    /// From now on, what this renderer's shaders bake (`bake3d()`, `bake()`) goes into a sink of
    /// its own instead of the frame's ([`FrameSetup::point_clouds`]), until
    /// [`Self::take_bakes`]: a farm worker sends each bucket's points with its result, and
    /// buckets rendered at once on other threads keep theirs apart. Call it after
    /// [`Self::begin_bucket`] (or [`Self::begin_part`]), which drops any sink a previous bucket
    /// left.
    pub fn collect_bakes(&mut self) {
        self.bakes = Some(crate::pointcloud::PointClouds::default());
    }

    /// What was baked since [`Self::collect_bakes`], as its calls' batches (empty without it);
    /// the renderer bakes into the frame's sink again.
    pub fn take_bakes(&mut self) -> crate::pointcloud::Baked {
        self.bakes.take().map(|b| b.take_batches()).unwrap_or_default()
    }

    /// Drops the current bucket and the work it held back (its lease was lost while it ran or
    /// was parked), so that the renderer can start another one: without this, a grid held back
    /// for one bucket would be sampled into the next.
    pub fn abandon_bucket(&mut self) {
        for (g, _) in std::mem::take(&mut self.deferred) {
            self.recycle(g);
        }
        self.deferred_prims.clear();
        for (_, g) in std::mem::take(&mut self.pending) {
            self.recycle(g);
        }
        self.deferred_bytes = 0;
        self.deferring = false;
        self.current = None;
        self.bakes = None;
    }

    /// Keeps a sampled grid's buffers for the next deferred grid.
    fn recycle(&mut self, g: ShadedGrid) {
        if self.spare_grids.len() < SPARE_GRIDS {
            self.spare_grids.push(g);
        }
    }

    /// Parks the current bucket between parts of its work (the farm's early start): keeps what
    /// its samples hold and hands out every buffer that is rebuilt on demand — the hider's
    /// sample positions and resolve scratch ([`BucketHider::park`]), the dicing grid, the
    /// shaded-grid buffer, the work stacks and the pixel buffer. A parked bucket holds
    /// [`crate::hider::PARKED_BYTES_PER_SAMPLE`] bytes per sample instead of
    /// [`crate::hider::BYTES_PER_SAMPLE`] plus scratch.
    ///
    /// Give the scratch to the next bucket started or resumed ([`Self::resume`]) rather than
    /// dropping it: moving buffers between renderers frees and allocates nothing, which keeps
    /// the allocator from holding freed memory (glibc keeps large freed blocks once it has seen
    /// some). On a renderer with no bucket in progress this just takes its buffers.
    pub fn park(&mut self) -> RenderScratch {
        RenderScratch {
            hider: self.hider.park(),
            grid: std::mem::take(&mut self.grid),
            shaded: self.shaded.take(),
            stack: std::mem::take(&mut self.stack),
            children: std::mem::take(&mut self.children),
            pixels: std::mem::take(&mut self.pixels),
            edge_points: std::mem::take(&mut self.edge_points),
            spare_grids: std::mem::take(&mut self.spare_grids),
        }
    }

    /// Takes `scratch` (any renderer's; its contents do not matter) as this renderer's buffers
    /// and, for a parked bucket, rebuilds its sample positions (from the frame's seed, the same
    /// bits). Adding work or finishing without it works too: the buffers then regrow as used.
    pub fn resume(&mut self, scratch: RenderScratch) {
        let RenderScratch { hider, grid, shaded, stack, children, pixels, edge_points, spare_grids } = scratch;
        if self.current.is_some() {
            self.hider.resume(hider);
        } else {
            self.hider.install_scratch(hider);
        }
        (self.grid, self.shaded, self.stack, self.children, self.pixels, self.edge_points, self.spare_grids) = (grid, shaded, stack, children, pixels, edge_points, spare_grids);
    }

    /// The renderer holds its scratch buffers (it was not parked since it last rendered).
    pub fn holds_scratch(&self) -> bool {
        self.hider.holds_scratch()
    }

    /// Filters the current bucket's pixels and ends it. The pixels live in the renderer (reused
    /// from bucket to bucket, so a long-running worker does not allocate them per bucket) until
    /// the next bucket.
    pub fn finish_bucket(&mut self, setup: &FrameSetup, stats: &mut RenderStats) -> &BucketPixels {
        if self.deferring || !self.deferred.is_empty() || !self.deferred_prims.is_empty() {
            self.finish_deferred(setup, &mut NoSpill, stats);
        }
        let before = self.current.take().map_or(self.hider.stats(), |c| c.1);
        let t = Instant::now();
        self.hider.resolve(&setup.hider, &mut self.pixels);
        if let Some((first, end)) = self.band.take() {
            // A shared bucket's part: its band of rows only.
            let px = &mut self.pixels;
            let w = px.width as usize;
            let (a, b) = ((first.saturating_sub(px.y0) as usize).min(px.height as usize), (end.saturating_sub(px.y0) as usize).min(px.height as usize));
            px.rgba.truncate(b * w);
            px.rgba.drain(..a * w);
            if px.z.len() >= b * w {
                px.z.truncate(b * w);
                px.z.drain(..a * w);
            }
            // Output variables: `stride` floats per pixel, cut to the same rows.
            let stride = setup.aovs.stride as usize;
            if stride > 0 && px.aov.len() >= b * w * stride {
                px.aov.truncate(b * w * stride);
                px.aov.drain(..a * w * stride);
            }
            px.y0 += a as u32;
            px.height = (b - a) as u32;
        }
        stats.ns_filter += t.elapsed().as_nanos() as u64;
        let after = self.hider.stats();
        stats.samples += after.sample_tests.saturating_sub(before.sample_tests);
        stats.grids_occluded += after.grids_occluded.saturating_sub(before.grids_occluded);
        &self.pixels
    }

    fn process(&mut self, setup: &FrameSetup, bucket: BucketId, prim: Prim, sink: &mut dyn BucketSink, stats: &mut RenderStats) {
        let t = Instant::now();
        let route = route(setup, &prim);
        if matches!(prim.shape, crate::geom::Shape::Archive { .. }) {
            self.expand_archive(setup, bucket, prim, route, sink, stats);
            stats.ns_split += t.elapsed().as_nanos() as u64;
            return;
        }
        let attrs = &setup.attrs[prim.attr as usize];
        // What to dice, if anything: the rate and whether the piece still reaches the eye plane.
        // One call site below, so the dicing, shading and sampling stay inlined here.
        let dice = match route {
            Route::Cull => {
                stats.prims_culled += 1;
                None
            }
            Route::EyePlane if prim.eye_splits >= setup.limits.eye_splits || prim.key.depth() >= setup.limits.max_split_depth => {
                // Still straddling the eye plane, and its part in front of it still in view
                // (invisible ones are culled by `route`): dice it at the grid cap, and the
                // projection drops the micropolygons that reach to or behind the eye. Culling
                // the whole piece instead lost the near part of big ground planes.
                stats.eye_split_culled += 1;
                let s = (setup.limits.grid_size as f32).sqrt().max(1.0) as u32;
                Some(((s, s), true))
            }
            Route::EyePlane => {
                stats.eye_splits += 1;
                self.split(setup, prim, true, stats);
                stats.ns_split += t.elapsed().as_nanos() as u64;
                return;
            }
            Route::Home(home, raster, cut) => {
                let home = not_earlier(home, bucket);
                if home != bucket {
                    // (A shared bucket's other parts leave it to part 0.)
                    if self.sends_junk {
                        stats.prims_forwarded += 1;
                        sink.forward(home, WorkItem::Prim(prim));
                    }
                    stats.ns_split += t.elapsed().as_nanos() as u64;
                    return;
                }
                // A piece whose grids cannot reach another bucket's samples: its filter-grown
                // bound, with a pixel to spare for rounding, ends in this bucket.
                let (rx, ry) = setup.hider.filter.radius();
                let reach = raster.grown(rx + 1.0, ry + 1.0);
                let stays_here = last_bucket(setup, &reach) == bucket;
                // A shared bucket's band: a piece that cannot reach its rows adds nothing to its
                // pixels; part 0 still renders every piece that sends junk.
                if let Some(band) = self.band
                    && (stays_here || !self.sends_junk)
                    && !reaches_band(Some((reach.min.y, reach.max.y)), band)
                {
                    stats.prims_culled += 1;
                    stats.ns_split += t.elapsed().as_nanos() as u64;
                    return;
                }
                // Occlusion culling: such a piece hidden here is hidden everywhere, and need
                // not be split, diced or shaded. The bound is widened by an eighth of a pixel,
                // for the rounding of its grids. `Attribute "cull" "hidden" 0` keeps it (shaded
                // for its shaders' bakes; the z-buffer still hides it).
                if stays_here && attrs.cull.hidden && self.hider.hides(&setup.hider, &raster.grown(0.125, 0.125), cut) {
                    stats.prims_occluded += 1;
                    stats.ns_split += t.elapsed().as_nanos() as u64;
                    return;
                }
                if self.deferring && stays_here {
                    // Early forwarding: a piece that forwards nothing can wait until the junk
                    // is out.
                    self.deferred_prims.push(prim);
                    stats.ns_split += t.elapsed().as_nanos() as u64;
                    return;
                }
                let decision = if prim.key.depth() >= setup.limits.max_split_depth {
                    // Split depth exhausted: dice at the grid cap whatever the size.
                    let s = (setup.limits.grid_size as f32).sqrt().max(1.0) as u32;
                    Decision::Dice { nu: s, nv: s }
                } else {
                    prim.decide(&setup.camera, attrs, setup.limits.grid_size)
                };
                match decision {
                    Decision::Split => {
                        self.split(setup, prim, false, stats);
                        stats.ns_split += t.elapsed().as_nanos() as u64;
                        return;
                    }
                    Decision::Dice { nu, nv } => Some(((nu, nv), false)),
                }
            }
        };
        stats.ns_split += t.elapsed().as_nanos() as u64;
        if let Some((rate, at_eye)) = dice {
            self.dice_shade_sample(setup, bucket, &prim, rate, at_eye, sink, stats);
        }
    }

    /// A delayed archive reached a bucket: culled or forwarded as its bound says, or its
    /// primitives built here and pushed on the work stack as if they had been filed here (no
    /// split counted, no eye split used up: they are the primitives eager expansion made).
    fn expand_archive(&mut self, setup: &FrameSetup, bucket: BucketId, prim: Prim, route: Route, sink: &mut dyn BucketSink, stats: &mut RenderStats) {
        let crate::geom::Shape::Archive { archive } = &prim.shape else { return };
        let home = match route {
            Route::Home(home, ..) => not_earlier(home, bucket),
            _ => bucket,
        };
        match route {
            Route::Cull => stats.prims_culled += 1,
            Route::Home(..) if home != bucket => {
                if self.sends_junk {
                    stats.prims_forwarded += 1;
                    sink.forward(home, WorkItem::Prim(prim));
                }
            }
            Route::Home(..) | Route::EyePlane => {
                self.children.clear();
                archive.expand(&setup.deferred, &setup.attrs, &setup.camera, &mut self.children);
                stats.archives_expanded += 1;
                stats.archive_prims += self.children.len() as u64;
                self.push_children(setup, None);
            }
        }
    }

    fn split(&mut self, setup: &FrameSetup, prim: Prim, eye: bool, stats: &mut RenderStats) {
        stats.splits += 1;
        self.children.clear();
        if eye {
            prim.split_at_eye(&setup.camera, &mut self.children);
        } else {
            prim.split(&setup.camera, &mut self.children);
        }
        self.push_children(setup, eye.then_some(prim.eye_splits + 1));
    }

    /// Moves `children` onto the work stack, the nearest on top and equal depths in key order;
    /// `eye_splits`: what to record on each (the splits at the eye plane made so far).
    fn push_children(&mut self, setup: &FrameSetup, eye_splits: Option<u16>) {
        let first = self.stack.len();
        for mut c in self.children.drain(..) {
            if let Some(e) = eye_splits {
                c.eye_splits = e;
            }
            self.stack.push((nearest_depth(setup, &c), c));
        }
        if let Some(pieces) = self.stack.get_mut(first..) {
            pieces.sort_by(|(za, a), (zb, b)| zb.total_cmp(za).then(b.key.cmp(&a.key)));
        }
    }

    /// Dices `prim` at `(nu, nv)`, shades and samples the grid; `at_eye`: the piece still
    /// reaches the eye plane (its edges cannot all be projected, so they are not stitched).
    #[allow(clippy::too_many_arguments)]
    fn dice_shade_sample(&mut self, setup: &FrameSetup, bucket: BucketId, prim: &Prim, (nu, nv): (u32, u32), at_eye: bool, sink: &mut dyn BucketSink, stats: &mut RenderStats) {
        let attrs = &setup.attrs[prim.attr as usize];
        let t = Instant::now();
        let rates = if setup.limits.stitch_edges && !at_eye {
            stitch::edge_rates(prim, &setup.camera.projector(), attrs.shading_rate, setup.limits.grid_size.max(nu).max(nv))
        } else {
            None
        };
        let (nu, nv) = rates.as_ref().map_or((nu, nv), |r| r.raise(nu, nv));
        prim.dice(nu.max(1), nv.max(1), attrs, &mut self.grid);
        if let Some(r) = &rates {
            r.stitch(prim, &mut self.grid, &mut self.edge_points);
        }
        // A moving piece: every later key diced at the same rates (positions only are kept).
        let moving = setup.motion.get(prim.key.id).filter(|_| setup.effects.motion_blur);
        if let Some(motion) = moving {
            self.motion_keys.clear();
            for shape in &motion.shapes {
                let key = Prim { shape: prim.shape.over_data_of(shape), ..*prim };
                key.dice(nu.max(1), nv.max(1), attrs, &mut self.key_grid);
                if let Some(r) = &rates {
                    r.stitch(&key, &mut self.key_grid, &mut self.edge_points);
                }
                self.motion_keys.extend_from_slice(&self.key_grid.p);
            }
            self.unshaded_p.clear();
            self.unshaded_p.extend_from_slice(&self.grid.p);
        }
        stats.ns_dice += t.elapsed().as_nanos() as u64;
        stats.grids += 1;
        stats.micropolygons += if self.grid.block_rows > 0 { surface_micropolygons(&self.grid) } else { u64::from(nu) * u64::from(nv) };
        let t = Instant::now();
        let lights: smallvec::SmallVec<[&crate::shade::Light; 8]> = attrs.lights.iter().filter_map(|&i| setup.lights.get(i as usize)).collect();
        let programs = attrs.has_programs() || lights.iter().any(|l| l.program.is_some());
        // Sides 1: a grid whose every micropolygon faces away draws nothing, and is not shaded
        // either unless `Attribute "cull" "backfacing" 0` asks for it (for its shaders' bakes);
        // with programs, the test waits for the displacement. A layered surface's connections
        // may hand the grid new positions: it is shaded as before.
        let cull_back = attrs.cull.backfacing && attrs.sides == 1 && attrs.solid.is_none() && attrs.surface_layers.is_none();
        if cull_back && !programs && all_back_facing(&self.grid, !setup.camera.is_perspective()) {
            stats.grids_backfacing += 1;
            stats.ns_shade += t.elapsed().as_nanos() as u64;
            return;
        }
        let builtin_maps = attrs.surface_program.is_none() && attrs.surface_layers.is_none() && crate::texture::builtin::uses_maps(&attrs.surface);
        if builtin_maps {
            crate::texture::builtin::paint_surface_colour(&mut self.grid, &attrs.surface, &crate::texture::Textures::global(&setup.textures));
        }
        if programs {
            if !shade_with_programs(setup, attrs, &lights, &mut self.grid, &mut self.shading, self.bakes.as_ref(), cull_back) {
                stats.grids_backfacing += 1;
                stats.ns_shade += t.elapsed().as_nanos() as u64;
                return;
            }
        } else {
            let shade_options = crate::shade::ShadeOptions { specular: setup.limits.specular };
            shade_grid_with(&mut self.grid, &attrs.surface, &lights, &setup.shadow_maps, !setup.camera.is_perspective(), &shade_options);
        }
        if builtin_maps {
            let world = glam::Mat4::from_cols_array(&setup.spaces.world_to_camera);
            let camera_to_world = if world == glam::Mat4::ZERO { glam::Mat4::IDENTITY } else { world.inverse() };
            crate::texture::builtin::add_environment(
                &mut self.grid,
                &attrs.surface,
                &crate::texture::Textures::global(&setup.textures),
                camera_to_world,
                !setup.camera.is_perspective(),
            );
        }
        if !setup.aovs.is_empty() {
            // (Shading with programs captured the surface's values already.)
            if !programs {
                setup.aovs.capture_from_grid(&mut self.grid);
            }
            setup.aovs.refresh_colour(&mut self.grid);
        }
        let mut sg = self.shaded.take().or_else(|| self.spare_grids.pop()).unwrap_or_else(|| ShadedGrid {
            key: prim.key,
            nu: 0,
            nv: 0,
            pos: Vec::new(),
            ci: Vec::new(),
            oi: Vec::new(),
            aov: Vec::new(),
            visible: Vec::new(),
            matte: false,
            smooth: true,
            bound: Rect::EMPTY,
            first_mp: 0,
            mp_stride: 0,
            lod: None,
            solid: None,
            blur: None,
        });
        if moving.is_some() {
            // Displacement moved the first key's points: every key moves with them (shading,
            // displacement included, happens once, at the first key).
            let n = self.grid.p.len();
            if self.unshaded_p.len() == n && self.grid.p != self.unshaded_p {
                for key in self.motion_keys.chunks_exact_mut(n.max(1)) {
                    for ((k, &after), &before) in key.iter_mut().zip(&self.grid.p).zip(&self.unshaded_p) {
                        *k += after - before;
                    }
                }
            }
        }
        let keys = moving.map(|m| (&m.times[..], &self.motion_keys[..]));
        let any_visible = project_grid(&self.grid, keys, setup, attrs, prim, &mut sg);
        stats.ns_shade += t.elapsed().as_nanos() as u64;
        if any_visible {
            if !self.sends_junk {
                // A shared bucket's other part: its part 0 sends the pieces.
            } else if sg.blur.is_some() {
                forward_chained(setup, bucket, &sg, true, &mut self.mp_bounds, sink, stats);
            } else {
                forward_pieces(setup, bucket, &sg, &mut self.mp_bounds, sink, stats);
            }
            if self.deferring && self.deferred_bytes < DEFER_LIMIT_BYTES {
                self.deferred_bytes += grid_bytes(&sg);
                self.deferred.push((sg, false));
                return;
            }
            let t = Instant::now();
            self.hider.sample(&setup.hider, &sg);
            stats.ns_sample += t.elapsed().as_nanos() as u64;
        }
        self.shaded = Some(sg);
    }
}

/// The micropolygons of a diced grid that are surface (a joined grid's join rows are not).
fn surface_micropolygons(grid: &Grid) -> u64 {
    let rows = (0..grid.nv).filter(|&iv| !grid.is_join_row(iv)).count();
    (grid.nu * rows) as u64
}

/// Shades a grid whose primitive or lights use compiled shaders: displacement, surface (its
/// lights evaluated once), atmosphere. `cull_back`: after the displacement, a grid whose every
/// micropolygon faces away ([`all_back_facing`]) is shaded no further, and false returned.
fn shade_with_programs(
    setup: &FrameSetup,
    attrs: &Attributes,
    lights: &[&Light],
    grid: &mut Grid,
    scratch: &mut crate::shading::run::ShadingScratch,
    bakes: Option<&crate::pointcloud::PointClouds>,
    cull_back: bool,
) -> bool {
    use crate::shading::run;
    let object = attrs.object_to_camera.map_or(glam::Mat4::IDENTITY, |m| glam::Mat4::from_cols_array(&m));
    let mut lookups = setup.map_lookups();
    if let Some(bakes) = bakes {
        lookups.baked = bakes;
    }
    let messages = |func: crate::shading::builtins::Builtin, name: &str| frame_query(setup, Some(attrs), func, name);
    let mut frame = frame_shading(setup, &lookups, &messages);
    frame.spaces.object = object;
    scratch.begin_grid();
    let prim = run::PrimContext { object_to_camera: object, flip_normals: attrs.flip_normals };
    let displaced = match (&attrs.displacement_layers, &attrs.displacement) {
        (Some(layers), _) => Some((run::displace_layered(grid, layers, &frame, &prim, scratch), layers.layers.first().map_or("", |l| l.shader.name.as_str()))),
        (None, Some(d)) => Some((run::displace(grid, d, &frame, &prim, scratch), d.name.as_str())),
        (None, None) => None,
    };
    if let Some((moved, name)) = displaced
        && moved > attrs.displacement_bound * 1.0001 + 1e-6
    {
        run::warn_once(
            name,
            "displacementbound",
            format!(
                "displaced points by {moved} (camera space), beyond its displacementbound of {}: parts may be cut off at bucket edges; raise Attribute \"displacementbound\" \"sphere\"",
                attrs.displacement_bound
            ),
        );
    }
    if cull_back && all_back_facing(grid, !setup.camera.is_perspective()) {
        return false;
    }
    let surface = match (&attrs.surface_layers, &attrs.surface_program) {
        (Some(layers), _) => run::Surface::Layered(layers),
        (None, Some(r)) => run::Surface::Program(r),
        (None, None) => run::Surface::Builtin(&attrs.surface),
    };
    run::shade_surface(grid, surface, lights, &frame, &prim, scratch);
    if let Some(a) = &attrs.atmosphere {
        run::shade_atmosphere(grid, a, &frame, scratch);
    }
    true
}

/// True when micropolygon `k` (its first corner's index; `row` points a grid row) faces the
/// eye by its geometric normals, as `Sides 1` draws it: seen from the first corner (along +z
/// when `ortho`).
#[inline]
fn faces_eye(grid: &Grid, k: usize, row: usize, ortho: bool) -> bool {
    let n: Vec3 = [k, k + 1, k + row, k + row + 1].iter().map(|&q| grid.ng[q]).sum();
    let i = if ortho { Vec3::Z } else { grid.p[k] };
    n.dot(i) <= 0.0
}

/// True when no micropolygon of `grid` (join rows aside, which are no surface) faces the eye:
/// with `Sides 1`, [`project_grid`] would drop every one of them, so shading it changes no
/// pixel. Stops at the first that faces the eye (most grids: the first one).
fn all_back_facing(grid: &Grid, ortho: bool) -> bool {
    let row = grid.nu + 1;
    if grid.p.len() < row * (grid.nv + 1) || grid.ng.len() < grid.p.len() {
        return false;
    }
    (0..grid.nv).filter(|&iv| !grid.is_join_row(iv)).all(|iv| (0..grid.nu).all(|iu| !faces_eye(grid, iv * row + iu, row, ortho)))
}

/// The nearest camera-space depth a primitive can reach (its bound's near face); minus
/// infinity when unbounded, so that such a piece is processed (and culled) early.
fn nearest_depth(setup: &FrameSetup, prim: &Prim) -> f32 {
    let b = prim.bound_over(&setup.attrs[prim.attr as usize], setup.motion.get(prim.key.id));
    if b.min.z.is_nan() { f32::NEG_INFINITY } else { b.min.z }
}

/// A depth as a totally ordered sort key (IEEE total order, as `f32::total_cmp`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
struct OrderedDepth(i32);

impl OrderedDepth {
    fn of(z: f32) -> Self {
        let b = z.to_bits() as i32;
        OrderedDepth(b ^ (((b >> 31) as u32) >> 1) as i32)
    }
}

/// Projects a shaded camera-space grid to raster space and culls back faces (Sides 1) and
/// micropolygons entirely outside near/far. Returns false when nothing is left to sample.
/// `keys`: a moving grid's key times and later keys' camera-space positions (each laid out as
/// `grid.p`); a micropolygon is kept when it is in front of the eye at every key and within
/// near/far at some (back faces are judged at the first key, where it was shaded).
fn project_grid(grid: &Grid, keys: Option<(&[f32], &[Vec3])>, setup: &FrameSetup, attrs: &Attributes, prim: &Prim, out: &mut ShadedGrid) -> bool {
    let proj = setup.camera.projector();
    out.key = prim.key;
    out.nu = grid.nu as u32;
    out.nv = grid.nv as u32;
    out.first_mp = 0;
    out.mp_stride = out.nu;
    out.matte = attrs.matte;
    out.smooth = attrs.interpolation == Interpolation::Smooth;
    out.lod = attrs.lod;
    out.solid = attrs.solid;
    out.pos.clear();
    out.pos.extend(grid.p.iter().map(|&p| proj.project(p)));
    out.blur = setup.hider.blur.and_then(|blur| {
        let lens = blur.lens;
        match keys {
            Some((times, later)) => Some(Box::new(crate::shaded::GridBlur { times: times.to_vec(), keys: later.iter().map(|&p| proj.project(p)).collect(), lens, leads: true })),
            None => lens.map(|lens| Box::new(crate::shaded::GridBlur { times: vec![blur.shutter[0]], keys: Vec::new(), lens: Some(lens), leads: true })),
        }
    });
    let n = grid.p.len();
    let later: &[Vec3] = keys.map_or(&[], |k| k.1);
    out.ci.clear();
    out.ci.extend_from_slice(&grid.ci);
    out.aov.clear();
    out.aov.extend_from_slice(&grid.aov);
    out.oi.clear();
    // An all-opaque frame never reads opacity (empty means opaque), so forwarded grids carry
    // none: a third less junk on the farm.
    if setup.hider.transparency {
        out.oi.extend_from_slice(&grid.oi);
    }
    out.visible.clear();
    let row = grid.nu + 1;
    let (near, far) = (setup.camera.near, setup.camera.far);
    // A solid's back faces are where rays leave it: they are kept whatever Sides says.
    let one_sided = attrs.sides == 1 && attrs.solid.is_none();
    let ortho = !setup.camera.is_perspective();
    let trim = match &prim.shape {
        crate::geom::Shape::NurbsSpan { set, index, .. } if set.trim.is_some() => Some((set.as_ref(), *index as usize)),
        _ => None,
    };
    let mut all = true;
    let mut any = false;
    out.visible.reserve(grid.nu * grid.nv);
    for iv in 0..grid.nv {
        for iu in 0..grid.nu {
            let k = iv * row + iu;
            let quad = [k, k + 1, k + row, k + row + 1];
            let mut zmin = quad.iter().map(|&q| grid.p[q].z).fold(f32::INFINITY, f32::min);
            let mut zmax = quad.iter().map(|&q| grid.p[q].z).fold(f32::NEG_INFINITY, f32::max);
            let mut finite = quad.iter().all(|&q| out.pos[q].is_finite());
            if !later.is_empty() {
                let projected = out.blur.as_ref().map_or(&[][..], |b| &b.keys[..]);
                for (key, raster) in later.chunks_exact(n.max(1)).zip(projected.chunks_exact(n.max(1))) {
                    for &q in &quad {
                        zmin = zmin.min(key[q].z);
                        zmax = zmax.max(key[q].z);
                        finite &= raster[q].is_finite();
                    }
                }
            }
            // A perspective micropolygon reaching to or behind the eye plane has no projection
            // (its corners' divisions flip or blow up): dropped.
            let in_front = ortho || zmin > crate::camera::EYE_EPSILON;
            // A joined grid's join rows are no surface (`geom::joined`).
            let mut vis = in_front && zmax >= near && zmin <= far && finite && !grid.is_join_row(iv);
            // Clipping planes cut at micropolygon resolution: a micropolygon whose centre is on
            // a plane's clipped side is dropped (bounds only cull whole pieces).
            if vis && !setup.camera.clip_planes.is_empty() {
                let centre = quad.iter().map(|&q| grid.p[q]).sum::<Vec3>() * 0.25;
                vis = !setup.camera.clipped_by_planes(centre);
            }
            // Trim curves cut at micropolygon resolution too, by the centre's parameters.
            if let (true, Some((set, i))) = (vis, trim) {
                let (u, v) = quad.iter().fold((0.0, 0.0), |(u, v), &q| (u + grid.u[q], v + grid.v[q]));
                let (u, v) = set.knot_params(i, 0.25 * u, 0.25 * v);
                vis = set.trim.as_ref().is_none_or(|t| t.keeps(u, v));
            }
            if vis && one_sided {
                vis = faces_eye(grid, k, row, ortho);
            }
            all &= vis;
            any |= vis;
            out.visible.push(vis);
        }
    }
    if all {
        out.visible.clear();
    }
    out.compute_bound();
    any
}
