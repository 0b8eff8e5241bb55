//! `reyes render`'s transport: worker threads in one process driving the shared scheduler.
//!
//! One process with N threads is simply a farm whose workers are threads: each thread leases a
//! ready bucket from the same [`Scheduler`] the farm master uses, renders it with its own
//! [`BucketRenderer`], stages what it forwards under its lease and completes the lease, which
//! commits the junk and readies the next buckets. A finished bucket's work is freed at once.

use super::frame::{FrameAssembly, Keep, encode_bucket};
use super::{BucketRenderer, BucketSink, FrameSetup, RenderStats, WorkItem, file_prims};
use crate::geom::Prim;
use reyes_sched::simulate::BucketCost;
use reyes_sched::{BucketId, Lease, Scheduler, WorkerId};
use std::sync::{Condvar, Mutex};

/// How to run a frame locally.
#[derive(Clone, Debug, Default)]
pub struct LocalOptions {
    /// Worker threads (0 = all cores).
    pub threads: usize,
    /// Test-only: hand out ready buckets in a pseudo-random order drawn from this seed instead
    /// of by priority, to prove the output does not depend on bucket order.
    pub shuffle_seed: Option<u64>,
    /// Render only this bucket's pixels (and the buckets above-left of it that can send it work).
    pub only_bucket: Option<BucketId>,
    /// What the frame assembly keeps: the displays' samples (to write files), the float image
    /// (to measure), or both.
    pub keep: Keep,
    /// Hold grids back until a bucket's junk is committed, as farm workers do
    /// ([`BucketRenderer::defer_sampling`]). Off for `reyes render`: threads in one process
    /// are not short of ready buckets, and grids sampled while still in cache are cheaper;
    /// `reyes farm-sim` turns it on to measure buckets as the farm renders them. The junk is
    /// committed once the bucket's work is added either way, and the pixels are the same.
    pub defer_sampling: bool,
}

/// What a local render produced.
#[derive(Debug)]
pub struct LocalResult {
    /// The assembled frame (call `finish` to write its displays).
    pub assembly: FrameAssembly,
    /// Summed counters.
    pub stats: RenderStats,
    /// Primitives culled at filing time.
    pub culled_at_filing: u64,
    /// Buckets rendered.
    pub buckets: u32,
    /// Each rendered bucket's wall time in nanoseconds and the part of it that must follow its
    /// last junk, for [`reyes_sched::simulate`].
    pub bucket_costs: Vec<BucketCost>,
    /// Where the threads' time went: what bounds the speed-up a second core can give.
    pub occupancy: Occupancy,
    /// The scheduler's counters at the frame's end (quiet buckets, junk committed...).
    pub sched: reyes_sched::SchedStats,
}

/// How busy the render threads were, measured inside the render: the structure's own limit on
/// the speed-up (a loaded machine slows busy threads down but does not add to `ns_idle`,
/// except where a slowed thread holds back a bucket the others wait for).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Occupancy {
    /// Threads that rendered.
    pub threads: u32,
    /// Filing the primitives into buckets, before any thread starts (serial).
    pub ns_filing: u64,
    /// Wall time from the threads' start until the last one ended.
    pub ns_threads_wall: u64,
    /// Summed over threads: time inside a bucket (rendering, encoding, committing).
    pub ns_busy: u64,
    /// Summed over threads: time waiting for a ready bucket or for the shared lock.
    pub ns_idle: u64,
}

impl Occupancy {
    /// Busy thread time over what the threads could have given from the start of filing to the
    /// end (1.0: no thread ever waited and filing took no time).
    pub fn busy_fraction(&self) -> f64 {
        let offered = f64::from(self.threads.max(1)) * (self.ns_filing + self.ns_threads_wall) as f64;
        if offered > 0.0 { self.ns_busy as f64 / offered } else { 0.0 }
    }
}

struct Shared {
    sched: Scheduler<WorkItem>,
    assembly: FrameAssembly,
    stats: RenderStats,
    pool: Vec<Lease>,
    rng: u64,
    buckets: u32,
    bucket_costs: Vec<BucketCost>,
    occupancy: Occupancy,
    failed: Option<String>,
}

/// Collects forwarded items; they are staged under the lease when the bucket finishes.
#[derive(Default)]
struct VecSink(Vec<(BucketId, WorkItem)>);

impl BucketSink for VecSink {
    fn forward(&mut self, dest: BucketId, item: WorkItem) {
        self.0.push((dest, item));
    }
}

fn splitmix(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Renders one frame with worker threads and returns the assembled image.
pub fn render_frame(setup: &FrameSetup, prims: Vec<Prim>, opts: &LocalOptions, progress: &(dyn Fn(u32, u32) + Sync)) -> Result<LocalResult, String> {
    let (nx, ny) = setup.bucket_counts();
    let mut sched: Scheduler<WorkItem> = Scheduler::new(nx, ny, u64::MAX);
    let filing_started = std::time::Instant::now();
    let mut filing_error = None;
    let filing = file_prims(setup, prims, |b, item| {
        if let Err(e) = sched.file(b, item) {
            filing_error.get_or_insert(e.to_string());
        }
    });
    if let Some(e) = filing_error {
        return Err(e);
    }
    sched.set_quiet(&filing.quiet).map_err(|e| e.to_string())?;
    let culled = filing.culled;
    let quiet_map = &filing.quiet;
    let ns_filing = filing_started.elapsed().as_nanos() as u64;
    let threads = if opts.threads == 0 { std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1) } else { opts.threads };
    let total = nx * ny;
    let shared = Mutex::new(Shared {
        sched,
        assembly: FrameAssembly::new(setup, opts.keep),
        // Splits made while filing count with the buckets' own.
        stats: RenderStats { splits: filing.splits, ..RenderStats::default() },
        pool: Vec::new(),
        rng: opts.shuffle_seed.unwrap_or(0),
        buckets: 0,
        bucket_costs: Vec::new(),
        occupancy: Occupancy { threads: threads as u32, ns_filing, ..Occupancy::default() },
        failed: None,
    });
    let wake = Condvar::new();
    let only = opts.only_bucket;
    let keep = opts.keep;
    let threads_started = std::time::Instant::now();
    std::thread::scope(|scope| {
        for t in 0..threads {
            let shared = &shared;
            let wake = &wake;
            scope.spawn(move || {
                let me = WorkerId(t as u64);
                let mut renderer = BucketRenderer::new();
                let thread_started = std::time::Instant::now();
                let mut ns_busy = 0u64;
                // Counted whichever way the thread leaves the loop.
                let account = |ns_busy: u64| {
                    let lifetime = thread_started.elapsed().as_nanos() as u64;
                    if let Ok(mut g) = shared.lock() {
                        g.occupancy.ns_busy += ns_busy;
                        g.occupancy.ns_idle += lifetime.saturating_sub(ns_busy);
                    }
                };
                loop {
                    // Lease a bucket (or wait until one is ready, or the frame is done).
                    let (lease, work) = {
                        let Ok(mut g) = shared.lock() else { return };
                        loop {
                            if g.sched.is_finished() || g.failed.is_some() {
                                drop(g);
                                account(ns_busy);
                                return;
                            }
                            let next = if opts.shuffle_seed.is_some() {
                                while let Some(l) = g.sched.lease(me, 0) {
                                    g.pool.push(l);
                                }
                                if g.pool.is_empty() {
                                    None
                                } else {
                                    let k = (splitmix(&mut g.rng) % g.pool.len() as u64) as usize;
                                    Some(g.pool.swap_remove(k))
                                }
                            } else {
                                g.sched.lease(me, 0)
                            };
                            if let Some(l) = next {
                                match g.sched.take_inbox(l.id) {
                                    Ok(w) => break (l, w),
                                    Err(e) => {
                                        g.failed = Some(e.to_string());
                                        wake.notify_all();
                                        return;
                                    }
                                }
                            }
                            g = match wake.wait(g) {
                                Ok(g) => g,
                                Err(_) => return,
                            };
                        }
                    };
                    let b = lease.bucket;
                    let empty = work.is_empty();
                    let wanted = only.is_none_or(|o| b.i <= o.i && b.j <= o.j);
                    let mut sink = VecSink::default();
                    let mut stats = RenderStats::default();
                    let started = std::time::Instant::now();
                    let pixels = if wanted {
                        // Early forwarding: split, dice and shade everything first, commit the
                        // junk so that the neighbours can start, then sample and filter.
                        renderer.begin_bucket(setup, b);
                        if opts.defer_sampling {
                            renderer.defer_sampling();
                        }
                        renderer.add_work(setup, work, &mut sink, &mut stats);
                        stats.ns_until_forwarded = started.elapsed().as_nanos() as u64;
                        {
                            let Ok(mut g) = shared.lock() else { return };
                            for (dest, item) in sink.0.drain(..) {
                                if let Err(e) = g.sched.stage(lease.id, dest, item) {
                                    g.failed.get_or_insert(e.to_string());
                                }
                            }
                            if let Err(e) = g.sched.forward(lease.id) {
                                g.failed.get_or_insert(e.to_string());
                            }
                        }
                        wake.notify_all();
                        // Anything forwarded now would come after the commit (finish_deferred
                        // logs it as the bug it is); the scheduler would drop it, as the farm's does.
                        renderer.finish_deferred(setup, &mut sink, &mut stats);
                        debug_assert!(sink.0.is_empty(), "{b}: junk after the bucket's junk was committed");
                        Some(renderer.finish_bucket(setup, &mut stats))
                    } else {
                        None
                    };
                    // Encoded here, in parallel, as a farm worker does; the lock only copies rows.
                    let shown = pixels.filter(|_| only.is_none_or(|o| o == b));
                    let encoded = shown.filter(|_| keep != Keep::FloatImage).map(|px| encode_bucket(setup, px));
                    let Ok(mut g) = shared.lock() else { return };
                    for (dest, item) in sink.0 {
                        if let Err(e) = g.sched.stage(lease.id, dest, item) {
                            g.failed.get_or_insert(e.to_string());
                        }
                    }
                    if let Err(e) = g.sched.complete(lease.id) {
                        g.failed.get_or_insert(e.to_string());
                    }
                    if let Some(region) = &encoded
                        && let Err(e) = g.assembly.add_encoded(region)
                    {
                        g.failed.get_or_insert(e.to_string());
                    }
                    if let Some(px) = shown {
                        g.assembly.add_float(px);
                    }
                    if pixels.is_some() {
                        g.stats.add(&stats);
                        g.buckets += 1;
                        // Sampling the forwarded grids and filtering must follow the last junk;
                        // the rest could run early.
                        g.bucket_costs.push(BucketCost {
                            bucket: b,
                            cost: started.elapsed().as_nanos() as u64,
                            late: stats.ns_filter + stats.ns_sample_forwarded,
                            forwarded: stats.ns_until_forwarded,
                            sampling: stats.ns_sample + stats.ns_filter,
                            quiet: quiet_map.get(b.j as usize * nx as usize + b.i as usize).copied().unwrap_or(false),
                            empty,
                        });
                    }
                    let done = g.sched.stats().done;
                    drop(g);
                    ns_busy += started.elapsed().as_nanos() as u64;
                    progress(done, total);
                    wake.notify_all();
                }
            });
        }
    });
    let ns_threads_wall = threads_started.elapsed().as_nanos() as u64;
    let s = shared.into_inner().map_err(|_| "a render thread panicked".to_string())?;
    if let Some(e) = s.failed {
        return Err(e);
    }
    let occupancy = Occupancy { ns_threads_wall, ..s.occupancy };
    let sched = s.sched.stats();
    Ok(LocalResult { assembly: s.assembly, stats: s.stats, culled_at_filing: culled, buckets: s.buckets, bucket_costs: s.bucket_costs, occupancy, sched })
}
