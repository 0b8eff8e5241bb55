//! A render-farm worker: a stream loop around the REYES core.
//!
//! [`run`] connects to a master, registers (name, cores, memory, build and protocol version,
//! thread slots) and then drives the seed's exchange with credits: it sends one ASK_BUCKET per
//! lease it may hold (slots + the master's prefetch depth), asks the PRIMS of every bucket it is
//! given at once (so the next bucket's work is already here when a slot frees up), renders each
//! bucket on a blocking thread with [`BucketRenderer::render_bucket`], streams JUNK in
//! byte-bounded batches while rendering, then sends RESULT and asks for another bucket.
//!
//! It tells the master with `Started` when a final bucket's last part begins; a bucket not begun
//! yet may be taken back with `Revoke` and given to an idle worker (work stealing), and its parked
//! samples are dropped.
//!
//! The worker holds nothing of a scene beyond its leased buckets and their frame setups. It
//! reconnects with backoff when the master goes away, and drains on shutdown: it takes no new
//! bucket, finishes the ones it holds, then closes its stream.

#![forbid(unsafe_code)]

pub mod connect;
pub mod files;

use bytes::Bytes;
use connect::{MasterAddress, TokenInterceptor};
use reyes_core::render::{BucketRenderer, BucketSink, FrameSetup, RenderScratch, RenderStats, WorkItem};
use reyes_proto::v1 as pb;
use reyes_sched::{BucketId, Part};
use std::collections::HashMap;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU32, Ordering};
use std::time::{Duration, Instant};
use tokio::sync::mpsc;
use tokio_stream::wrappers::ReceiverStream;
use tokio_util::sync::CancellationToken;

/// Where a worker simulates a crash (for fault-tolerance tests): it stops talking at once, as if
/// killed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CrashPoint {
    /// Right after the first INIT.
    AfterInit,
    /// After receiving this many PRIMS messages (mid-PRIMS, before EOB when a bucket has more).
    AfterPrims(u32),
    /// After sending this many JUNK messages, before the bucket's RESULT.
    AfterJunk(u32),
    /// After the first FORWARDED (its junk committed), before that bucket's RESULT.
    AfterForwarded,
}

/// Worker settings.
#[derive(Clone, Debug)]
pub struct WorkerConfig {
    /// The master.
    pub master: MasterAddress,
    /// Name shown by `reyes workers`.
    pub name: String,
    /// Buckets rendered at once.
    pub threads: u32,
    /// Reconnect when the master goes away (otherwise return the error).
    pub reconnect: bool,
    /// Junk batch size in bytes.
    pub junk_batch_bytes: usize,
    /// Simulated crash, for tests.
    pub crash: Option<CrashPoint>,
    /// Test hook: sleep this long before each bucket's last part (a slow worker, whose queued
    /// buckets idle workers take).
    pub slow_last_part: Option<Duration>,
    /// The disk cache of referenced files (textures), kept across jobs; `None`: a folder in the
    /// temporary directory, removed when the worker stops.
    pub cache_dir: Option<std::path::PathBuf>,
    /// Its size bound in bytes.
    pub cache_bytes: u64,
    /// Tags offered to the master (`--tags big,linux`): jobs that require tags get only workers
    /// that have them all.
    pub tags: Vec<String>,
    /// HTTP/2 keepalive interval towards the master ([`connect::DEFAULT_KEEPALIVE`]).
    pub keepalive: Duration,
}

/// Default bound of the worker's file cache (bytes).
pub const DEFAULT_CACHE_BYTES: u64 = 8 << 30;

impl WorkerConfig {
    /// Defaults: `HOST-PID` as the name, one thread per core, reconnecting, 1 MiB junk batches.
    pub fn new(master: MasterAddress) -> Self {
        let threads = std::thread::available_parallelism().map(|n| n.get() as u32).unwrap_or(1);
        WorkerConfig {
            master,
            name: default_name(),
            threads,
            reconnect: true,
            junk_batch_bytes: reyes_proto::BATCH_BYTES,
            crash: None,
            slow_last_part: None,
            cache_dir: None,
            cache_bytes: DEFAULT_CACHE_BYTES,
            tags: Vec::new(),
            keepalive: connect::DEFAULT_KEEPALIVE,
        }
    }
}

/// `HOST-PID`: the host name (or `worker`) and the process id, so that several workers on one
/// host keep apart in `reyes workers` and in a job's buckets-per-worker counts.
pub fn default_name() -> String {
    let host = std::fs::read_to_string("/proc/sys/kernel/hostname").map(|s| s.trim().to_string()).ok().filter(|s| !s.is_empty()).unwrap_or_else(|| "worker".into());
    format!("{host}-{}", std::process::id())
}

/// Total memory from `/proc/meminfo` (0 when unknown).
pub fn total_memory_bytes() -> u64 {
    std::fs::read_to_string("/proc/meminfo").ok().and_then(|t| kib_field(&t, "MemTotal:")).unwrap_or(0)
}

/// A `Key:   1234 kB` field of a /proc text file, in bytes.
pub fn kib_field(text: &str, key: &str) -> Option<u64> {
    text.lines().find_map(|l| l.strip_prefix(key)).and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<u64>().ok()).map(|kb| kb * 1024)
}

/// Peak resident set size of this process (`VmHWM` in `/proc/self/status`; 0 when unknown).
pub fn peak_rss_bytes() -> u64 {
    std::fs::read_to_string("/proc/self/status").ok().and_then(|t| kib_field(&t, "VmHWM:")).unwrap_or(0)
}

/// Worker failures.
#[derive(Debug, thiserror::Error)]
pub enum WorkerError {
    /// Could not connect (after retries, when reconnecting is off).
    #[error(transparent)]
    Connect(#[from] connect::ConnectError),
    /// The master refused this worker for good (wrong token, build mismatch).
    #[error("refused by the master: {0}")]
    Refused(String),
    /// The stream failed.
    #[error("stream: {0}")]
    Stream(String),
    /// The master broke the protocol.
    #[error("protocol: {0}")]
    Protocol(String),
    /// A simulated crash ([`CrashPoint`]) happened.
    #[error("simulated crash")]
    SimulatedCrash,
    /// The file cache could not be opened.
    #[error(transparent)]
    Files(#[from] files::FileError),
}

fn classify(status: tonic::Status) -> WorkerError {
    match status.code() {
        tonic::Code::Unauthenticated | tonic::Code::PermissionDenied | tonic::Code::FailedPrecondition | tonic::Code::InvalidArgument => {
            WorkerError::Refused(format!("{}: {}", status.code(), status.message()))
        }
        _ => WorkerError::Stream(format!("{}: {}", status.code(), status.message())),
    }
}

/// Connects, renders and reconnects until `shutdown` resolves (then drains) or the master refuses
/// this worker.
pub async fn run(cfg: WorkerConfig, shutdown: impl Future<Output = ()> + Send + 'static) -> Result<(), WorkerError> {
    let stop = CancellationToken::new();
    let s2 = stop.clone();
    tokio::spawn(async move {
        shutdown.await;
        s2.cancel();
    });
    // One cache for the process's life, across reconnects; a temporary one goes when we stop.
    let (cache_dir, temporary) = match &cfg.cache_dir {
        Some(d) => (d.clone(), false),
        None => {
            // Unique per worker, not only per process: several workers may run in one process
            // (tests, an embedding), and each removes its own temporary cache.
            static NEXT: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
            let n = NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            if n == 0 {
                reclaim_dead_caches(&std::env::temp_dir());
            }
            (std::env::temp_dir().join(format!("{TEMP_CACHE_PREFIX}{}-{n}", std::process::id())), true)
        }
    };
    let cache = Arc::new(tokio::sync::Mutex::new(files::FileCache::open(&cache_dir, cfg.cache_bytes)?));
    let ended = sessions(&cfg, &stop, &cache).await;
    if temporary {
        let _ = std::fs::remove_dir_all(&cache_dir);
    }
    ended
}

/// Temporary caches are `<temp>/reyes-worker-cache-<pid>-<n>`.
const TEMP_CACHE_PREFIX: &str = "reyes-worker-cache-";

/// Removes the temporary caches of workers that were killed (a worker removes its own when it
/// ends, but not when it is killed): those whose process is gone. Linux only (`/proc`); a cache
/// whose process may be alive is left alone.
fn reclaim_dead_caches(temp: &std::path::Path) {
    if !std::path::Path::new("/proc/self").exists() {
        return;
    }
    let Ok(entries) = std::fs::read_dir(temp) else { return };
    for entry in entries.flatten() {
        let name = entry.file_name();
        let Some(pid) = name.to_str().and_then(|n| n.strip_prefix(TEMP_CACHE_PREFIX)).and_then(|rest| rest.split('-').next()).and_then(|p| p.parse::<u32>().ok()) else { continue };
        if pid != std::process::id() && !std::path::Path::new("/proc").join(pid.to_string()).exists() {
            let _ = std::fs::remove_dir_all(entry.path());
        }
    }
}

async fn sessions(cfg: &WorkerConfig, stop: &CancellationToken, cache: &Arc<tokio::sync::Mutex<files::FileCache>>) -> Result<(), WorkerError> {
    const FIRST_BACKOFF: Duration = Duration::from_millis(100);
    let mut backoff = FIRST_BACKOFF;
    loop {
        let registered = std::sync::atomic::AtomicBool::new(false);
        let ended = session(cfg, stop, &registered, cache).await;
        // A session that got as far as registering starts the next round of retries afresh.
        if registered.load(std::sync::atomic::Ordering::Relaxed) {
            backoff = FIRST_BACKOFF;
        }
        match ended {
            Ok(Ended::Drained) => return Ok(()),
            Ok(Ended::MasterClosed) => tracing::warn!("master closed the stream"),
            Err(e @ (WorkerError::Refused(_) | WorkerError::SimulatedCrash)) => return Err(e),
            Err(e) if !cfg.reconnect => return Err(e),
            Err(e) => tracing::warn!(error = %e, "connection to the master lost"),
        }
        if stop.is_cancelled() {
            return Ok(());
        }
        tracing::info!(delay_ms = backoff.as_millis() as u64, "reconnecting");
        tokio::select! {
            _ = tokio::time::sleep(backoff) => {}
            _ = stop.cancelled() => return Ok(()),
        }
        backoff = (backoff * 2).min(Duration::from_secs(5));
    }
}

enum Ended {
    Drained,
    MasterClosed,
}

type Key = (u64, u64);

struct Held {
    task: u64,
    bucket: BucketId,
    /// The band of rows of a shared bucket this lease renders ([`Part::WHOLE`] when not shared).
    part: Part,
    /// Work received and not yet rendered.
    items: Vec<Bytes>,
    running: bool,
    cancelled: Arc<AtomicBool>,
    /// An EOB arrived: the work so far may be rendered.
    eob: bool,
    /// The final EOB arrived: no more work comes; the bucket may finish.
    last: bool,
    /// Early start: the bucket's early part is rendered; its samples wait here for the rest.
    /// Also a bucket whose junk is out (FORWARDED sent), parked mid-sampling for a more
    /// pressing one (`sampling`).
    parked: Option<(BucketRenderer, RenderStats)>,
    /// The parked bucket has forwarded its junk; what is left is sampling and filtering.
    sampling: bool,
    /// A band of a shared bucket: the other bands the master sent (BAND), to join with its own
    /// into the whole bucket once all are here.
    bands: Arc<std::sync::Mutex<Vec<reyes_core::output::EncodedRegion>>>,
}

/// Slot steps, most pressing first. A bucket's last part (finishing a parked bucket, or
/// rendering a final one whole) puts its junk out, which other buckets wait for; among last parts
/// the bucket of best priority (i + j) goes first, as the master hands them out. Sampling after
/// FORWARDED holds up only its own RESULT: it yields to a waiting last part (as many buckets
/// per slot as the master's INIT allows: they keep their samples) and resumes before early
/// parts, which only prepare.
const FINISH: u8 = 0;
const WHOLE: u8 = 1;
const SAMPLE: u8 = 2;
const EARLY_AGAIN: u8 = 3;
const EARLY: u8 = 4;

/// A bucket's last part: splitting, dicing and shading all its work, then FORWARDED.
fn is_last_part(step: u8) -> bool {
    matches!(step, FINISH | WHOLE)
}

impl Held {
    fn new(task: u64, bucket: BucketId, part: Part) -> Self {
        Held {
            task,
            bucket,
            part,
            items: Vec::new(),
            running: false,
            cancelled: Arc::new(AtomicBool::new(false)),
            eob: false,
            last: false,
            parked: None,
            sampling: false,
            bands: Arc::default(),
        }
    }

    /// What a free thread slot should do with this bucket now (`None`: nothing yet), as one of
    /// the steps above.
    fn next_step(&self) -> Option<u8> {
        if self.running || !self.eob {
            return None;
        }
        if self.sampling {
            return self.parked.is_some().then_some(SAMPLE);
        }
        match (self.last, self.parked.is_some()) {
            (true, true) => Some(FINISH),
            (true, false) => Some(WHOLE),
            // Parked with early work left over: go on with it (its samples are held already).
            (false, true) if !self.items.is_empty() => Some(EARLY_AGAIN),
            (false, true) => None, // parked, waiting for its last junk
            (false, false) => Some(EARLY),
        }
    }

    /// The order in which free slots take steps: last parts by bucket priority, then the rest
    /// by step, each oldest lease first (`None`: nothing to do yet).
    fn order(&self, key: Key) -> Option<(u8, u32, u32, u32, Key)> {
        let step = self.next_step()?;
        let b = self.bucket;
        Some(if is_last_part(step) { (FINISH, b.i + b.j, b.j, b.i, key) } else { (step, 0, 0, 0, key) })
    }

    /// A bucket's last part waits for a slot (others wait for its junk): running early parts
    /// and sampling yield to it.
    fn last_part_waits(&self) -> bool {
        self.next_step().is_some_and(is_last_part)
    }

    /// Parked mid-sampling (it yielded its slot).
    fn yielded(&self) -> bool {
        self.sampling && self.parked.is_some()
    }
}

/// When running parts should yield their slot, read by them between items.
#[derive(Default)]
struct Waiting {
    /// A last part waits: early parts yield.
    for_early: AtomicBool,
    /// A last part waits and fewer buckets than the frame allows have yielded mid-sampling:
    /// sampling yields.
    for_sampling: AtomicBool,
}

/// What a render thread tells the stream loop.
// One Done per bucket: its size does not matter, and boxing would only add an allocation.
#[allow(clippy::large_enum_variant)]
enum FromRender {
    Junk(pb::Junk),
    /// A final bucket's junk is all out (early forwarding); sampling and filtering follow.
    Forwarded(pb::Forwarded),
    /// `failure` says why the bucket could not be rendered (the master re-issues it elsewhere).
    /// `baked`: what its shaders baked, in pieces, sent before `result`.
    Done {
        key: Key,
        renderer: BucketRenderer,
        result: Option<pb::Result>,
        baked: Vec<pb::Baked>,
        crash: bool,
        failure: Option<String>,
    },
    /// An early part is rendered; the bucket waits for its last junk. `rest` is early work left
    /// for later because a finished neighbour made another bucket urgent.
    /// `scratch` is the parked renderer's rebuildable buffers, for the next bucket to start.
    /// `sampling`: the bucket had forwarded its junk and yielded its slot mid-sampling.
    Parked {
        key: Key,
        renderer: BucketRenderer,
        stats: RenderStats,
        rest: Vec<Bytes>,
        scratch: RenderScratch,
        sampling: bool,
    },
    /// A render thread panicked.
    Panicked(Key),
    /// An INIT's files can be had (the task's files, fetched as lookups need them, and its
    /// shadow maps, fetched and loaded), or why not.
    FilesReady {
        task: u64,
        ready: Result<(Arc<files::JobFiles>, Vec<reyes_core::shadow::ShadowMap>), String>,
    },
}

/// Forwards spill to the master in byte-bounded JUNK batches.
struct JunkSink {
    lease: pb::LeaseRef,
    batch: Vec<pb::JunkItem>,
    bytes: usize,
    limit: usize,
    out: mpsc::Sender<FromRender>,
    cancelled: Arc<AtomicBool>,
    junk_sent: Arc<AtomicU32>,
    crash_after_junk: Option<u32>,
    crashed: bool,
    /// What waits for a slot while this part runs.
    waiting: Arc<Waiting>,
    /// The frame (for the rows each item can reach).
    setup: Arc<FrameSetup>,
    /// The frame's job files: once a fetch has failed, the junk shaded with a texture's fill
    /// value must not be committed, so FORWARDED is not sent (the bucket ends `Failed`, and the
    /// master drops what it staged).
    files: Option<reyes_core::texture::source::SharedSource>,
}

impl JunkSink {
    /// Sends what is batched, then FORWARDED: the bucket will send no more junk.
    fn forwarded(&mut self) {
        self.flush();
        if self.crashed || self.cancelled.load(Ordering::Relaxed) || self.files.as_ref().is_some_and(|f| f.0.failure().is_some()) {
            return;
        }
        let _ = self.out.blocking_send(FromRender::Forwarded(pb::Forwarded { lease: Some(self.lease) }));
    }

    fn flush(&mut self) {
        if self.batch.is_empty() || self.crashed || self.cancelled.load(Ordering::Relaxed) {
            self.batch.clear();
            self.bytes = 0;
            return;
        }
        let items = std::mem::take(&mut self.batch);
        self.bytes = 0;
        // A closed channel means the session is over; the result will be dropped too.
        let _ = self.out.blocking_send(FromRender::Junk(pb::Junk { lease: Some(self.lease), items }));
        let n = self.junk_sent.fetch_add(1, Ordering::SeqCst) + 1;
        if self.crash_after_junk.is_some_and(|k| n >= k) {
            self.crashed = true;
        }
    }
}

impl BucketSink for JunkSink {
    fn forward(&mut self, dest: BucketId, item: WorkItem) {
        if self.crashed {
            return;
        }
        let (kind, micropolygons) = match &item {
            WorkItem::Prim(_) => (pb::ItemKind::Prim, 0),
            WorkItem::Grid(g) => (pb::ItemKind::Grid, g.nu.saturating_mul(g.nv)),
        };
        let reach = reyes_core::render::reach_rows(&self.setup, &item);
        match postcard::to_allocvec(&item) {
            Ok(v) => {
                self.bytes += v.len();
                let (reach_top, reach_bottom) = reach.unwrap_or_default();
                self.batch.push(pb::JunkItem { i: dest.i, j: dest.j, kind: kind as i32, item: Bytes::from(v), micropolygons, reaches: reach.is_some(), reach_top, reach_bottom });
            }
            Err(e) => tracing::error!(error = %e, "cannot encode a junk item"),
        }
        if self.bytes >= self.limit {
            self.flush();
        }
    }
}

struct RenderJob {
    key: Key,
    lease: pb::LeaseRef,
    setup: Arc<FrameSetup>,
    bucket: BucketId,
    part: Part,
    items: Vec<Bytes>,
    renderer: BucketRenderer,
    sink: JunkSink,
    /// Early start: `Some(stats)` continues a parked bucket; `early` renders only a first part;
    /// `sampling` goes on sampling a bucket that forwarded its junk already.
    resumed: Option<RenderStats>,
    early: bool,
    sampling: bool,
    /// Buffers for a renderer that has none (parked, or new), taken from a parked one.
    scratch: Option<RenderScratch>,
    /// See [`WorkerConfig::slow_last_part`].
    slow_last_part: Option<Duration>,
    /// [`Held::bands`].
    bands: Arc<std::sync::Mutex<Vec<reyes_core::output::EncodedRegion>>>,
}

/// Renders one bucket, or one part of it (on a blocking thread).
fn render(job: RenderJob) {
    let RenderJob { key, lease, setup, bucket, part, items, mut renderer, mut sink, resumed, early, sampling, scratch, slow_last_part, bands } = job;
    let span = tracing::info_span!("bucket", i = bucket.i, j = bucket.j, lease = lease.lease);
    let _g = span.enter();
    let t0 = Instant::now();
    let decode = |b: &Bytes| {
        postcard::from_bytes::<WorkItem>(b).map_err(|e| {
            tracing::error!(error = %e, "undecodable work item; bucket given back");
            format!("bucket {bucket}: undecodable work item ({} bytes): {e}", b.len())
        })
    };
    let resuming = resumed.is_some();
    let mut stats = resumed.unwrap_or_default();
    if let Some(scratch) = scratch {
        renderer.resume(scratch);
    }
    // A frame whose shaders bake: each bucket's points go to the master with its RESULT, and
    // the bucket renders as under `reyes render` (all its work at once, sampled as it is
    // shaded), so that occlusion culling, and with it what is shaded and baked, is the same,
    // unless its baking pieces are kept out of occlusion culling (below).
    let bakes = setup.bakes();
    if !resuming {
        renderer.begin_part(&setup, bucket, part);
        if bakes {
            renderer.collect_bakes();
        }
    }
    if early {
        // Item by item, so a parked bucket that became final (it is on the chain others wait
        // for) gets this slot soon: the rest of the early work goes back with the bucket.
        let mut rest = Vec::new();
        for (k, b) in items.iter().enumerate() {
            if sink.waiting.for_early.load(Ordering::Relaxed) {
                rest = items[k..].to_vec();
                break;
            }
            let w = match decode(b) {
                Ok(w) => w,
                Err(failure) => {
                    let _ = sink.out.blocking_send(FromRender::Done { key, renderer, result: None, baked: Vec::new(), crash: false, failure: Some(failure) });
                    return;
                }
            };
            renderer.add_work(&setup, vec![w], &mut sink, &mut stats);
        }
        sink.flush();
        // Only the samples wait for the rest: positions and scratch go to the next bucket.
        let scratch = renderer.park();
        tracing::debug!(ms = t0.elapsed().as_millis() as u64, left = rest.len(), "early part rendered; bucket parked");
        let _ = sink.out.blocking_send(FromRender::Parked { key, renderer, stats, rest, scratch, sampling: false });
        return;
    }
    let mut work = Vec::with_capacity(items.len());
    for b in &items {
        match decode(b) {
            Ok(w) => work.push(w),
            Err(failure) => {
                let _ = sink.out.blocking_send(FromRender::Done { key, renderer, result: None, baked: Vec::new(), crash: false, failure: Some(failure) });
                return;
            }
        }
    }
    drop(items);
    if !part.sends_junk() {
        // A shared bucket's other band: no junk to put out first (part 0 sends it).
        renderer.add_work(&setup, work, &mut sink, &mut stats);
    } else if !sampling {
        if let Some(d) = slow_last_part {
            std::thread::sleep(d);
        }
        // The bucket is final: split, dice and shade all that is left, hand the junk over so
        // the master can start the neighbours, and only then sample and filter (early
        // forwarding). Not when the frame bakes pieces occlusion culling may skip: sampling
        // later would cull fewer hidden pieces than `reyes render` does, and so bake points it
        // does not (for a frame that bakes, `bake_order_free` is `bakes_in_any_order()`).
        if !bakes || setup.bake_order_free {
            renderer.defer_sampling();
        }
        renderer.add_work(&setup, work, &mut sink, &mut stats);
        sink.forwarded();
        stats.ns_until_forwarded += t0.elapsed().as_nanos() as u64;
    }
    // Sampling holds up only this bucket's RESULT: it yields the slot to a bucket whose junk
    // others wait for, and goes on later.
    let waiting = sink.waiting.clone();
    if !renderer.finish_deferred_until(&setup, &mut sink, &mut stats, &|| waiting.for_sampling.load(Ordering::Relaxed)) {
        sink.flush();
        let scratch = renderer.park();
        tracing::debug!(ms = t0.elapsed().as_millis() as u64, "sampling yields its slot; bucket parked");
        let _ = sink.out.blocking_send(FromRender::Parked { key, renderer, stats, rest: Vec::new(), scratch, sampling: true });
        return;
    }
    sink.flush();
    let px = renderer.finish_bucket(&setup, &mut stats);
    // A texture this worker could not fetch was shaded with its fill value: give the bucket
    // back rather than send those pixels.
    if let Some(failure) = setup.textures.source.as_ref().and_then(|s| s.0.failure()) {
        let _ = sink.out.blocking_send(FromRender::Done { key, renderer, result: None, baked: Vec::new(), crash: false, failure: Some(failure) });
        return;
    }
    let crash = sink.crashed;
    let result = if crash || sink.cancelled.load(Ordering::Relaxed) {
        None
    } else {
        // Exposure, quantize and the displays' channels are applied here, as the seed's slaves
        // do: the master only copies the samples into place.
        let encoded = if part.is_whole() { reyes_core::render::frame::encode_bucket(&setup, px) } else { reyes_core::render::frame::encode_bucket_band(&setup, px) };
        let encoded = join_if_all_in(&setup, part, encoded, &bands);
        match (postcard::to_allocvec(&encoded), postcard::to_allocvec(&stats)) {
            (Ok(p), Ok(s)) => {
                Some(pb::Result { lease: Some(lease), pixels: Bytes::from(p), stats: Bytes::from(s), render_ms: t0.elapsed().as_millis() as u64, peak_rss_bytes: peak_rss_bytes() })
            }
            _ => None,
        }
    };
    let baked = renderer.take_bakes();
    let baked = match result {
        Some(_) => baked_pieces(lease, baked),
        None => Ok(Vec::new()),
    };
    let (baked, failure) = match baked {
        Ok(pieces) => (pieces, None),
        Err(e) => (Vec::new(), Some(e)),
    };
    let result = result.filter(|_| failure.is_none());
    tracing::debug!(ms = t0.elapsed().as_millis() as u64, grids = stats.grids, "bucket rendered");
    let _ = sink.out.blocking_send(FromRender::Done { key, renderer, result, baked, crash, failure });
}

/// A lease's bakes as BAKED messages, each at most about [`reyes_proto::BAKED_CHUNK_BYTES`]
/// (none when nothing was baked), or why they could not be encoded.
fn baked_pieces(lease: pb::LeaseRef, baked: reyes_core::pointcloud::Baked) -> Result<Vec<pb::Baked>, String> {
    if baked.is_empty() {
        return Ok(Vec::new());
    }
    let floats = reyes_proto::BAKED_CHUNK_BYTES / std::mem::size_of::<f32>();
    baked
        .split(floats)
        .iter()
        .map(|piece| {
            postcard::to_allocvec(piece).map(|data| pb::Baked { lease: Some(lease), data: Bytes::from(data) }).map_err(|e| format!("the bucket's baked points do not encode: {e}"))
        })
        .collect()
}

/// A band of a shared bucket whose worker holds every other band (BAND): the whole bucket,
/// joined (a tiled TIFF's tile compressed here rather than on the master). Otherwise its own
/// band.
fn join_if_all_in(
    setup: &FrameSetup,
    part: Part,
    own: reyes_core::output::EncodedRegion,
    bands: &std::sync::Mutex<Vec<reyes_core::output::EncodedRegion>>,
) -> reyes_core::output::EncodedRegion {
    let mut others = bands.lock().unwrap_or_else(|e| e.into_inner());
    if part.is_whole() || others.len() + 1 != usize::from(part.of) {
        return own;
    }
    // The band is done: the others are needed only for this join.
    let mut all = std::mem::take(&mut *others);
    let own_at = all.len();
    all.push(own);
    match reyes_core::output::join_bands(&all, &setup.displays) {
        Ok(joined) => joined,
        Err(e) => {
            // The master checked each band; should they not join, it joins them itself.
            tracing::warn!(error = %e, "the bands of a shared bucket do not join; sending this band alone");
            all.swap_remove(own_at)
        }
    }
}

/// JOIN: the bands of a shared bucket joined into the whole bucket's pixels, or why not.
/// The displays of the last [`RecentDisplays::KEPT`] frames set up, newest last.
#[derive(Default)]
struct RecentDisplays(std::collections::VecDeque<(u64, Arc<Vec<reyes_core::output::DisplaySpec>>)>);

impl RecentDisplays {
    const KEPT: usize = 4;

    fn keep(&mut self, task: u64, displays: &[reyes_core::output::DisplaySpec]) {
        self.0.retain(|(t, _)| *t != task);
        if self.0.len() == Self::KEPT {
            self.0.pop_front();
        }
        self.0.push_back((task, Arc::new(displays.to_vec())));
    }

    fn get(&self, task: u64) -> Option<Arc<Vec<reyes_core::output::DisplaySpec>>> {
        self.0.iter().find(|(t, _)| *t == task).map(|(_, d)| d.clone())
    }
}

fn join_for_master(displays: Option<&[reyes_core::output::DisplaySpec]>, j: pb::Join) -> pb::Joined {
    let mut joined = pb::Joined { task: j.task, i: j.i, j: j.j, ..Default::default() };
    let pixels = displays.ok_or_else(|| format!("no setup for task {}", j.task)).and_then(|displays| {
        let bands = j
            .bands
            .iter()
            .map(|b| postcard::from_bytes::<reyes_core::output::EncodedRegion>(b))
            .collect::<Result<Vec<_>, _>>()
            .map_err(|e| format!("a band does not decode: {e}"))?;
        let region = reyes_core::output::join_bands(&bands, displays).map_err(|e| format!("the bands do not join: {e}"))?;
        postcard::to_allocvec(&region).map_err(|e| format!("the joined bucket does not encode: {e}"))
    });
    match pixels {
        Ok(p) => joined.pixels = Bytes::from(p),
        Err(e) => {
            tracing::warn!(task = j.task, i = j.i, j = j.j, error = %e, "cannot join a shared bucket; the master will");
            joined.error = e;
        }
    }
    joined
}

fn wmsg(m: pb::worker_message::Msg) -> pb::WorkerMessage {
    pb::WorkerMessage { msg: Some(m) }
}

/// One connection: register, then serve buckets until drained or the stream ends.
async fn session(
    cfg: &WorkerConfig,
    stop: &CancellationToken,
    registered_flag: &std::sync::atomic::AtomicBool,
    cache: &Arc<tokio::sync::Mutex<files::FileCache>>,
) -> Result<Ended, WorkerError> {
    let channel = connect::connect_with_keepalive(&cfg.master, cfg.keepalive).await?;
    let max = reyes_proto::MAX_MESSAGE_BYTES;
    let mut client = pb::worker_client::WorkerClient::with_interceptor(channel, TokenInterceptor::new(cfg.master.token.as_deref())?)
        .max_decoding_message_size(max)
        .max_encoding_message_size(max);
    let (out, out_rx) = mpsc::channel::<pb::WorkerMessage>(256);
    let threads = cfg.threads.max(1);
    let register = pb::Register {
        name: cfg.name.clone(),
        cores: std::thread::available_parallelism().map(|n| n.get() as u32).unwrap_or(1),
        memory_bytes: total_memory_bytes(),
        build_version: reyes_proto::BUILD_VERSION.into(),
        protocol_version: reyes_proto::PROTOCOL_VERSION,
        slots: threads,
        tags: cfg.tags.clone(),
    };
    out.send(wmsg(pb::worker_message::Msg::Register(register))).await.map_err(|_| WorkerError::Stream("closed".into()))?;
    let mut inbound = client.work(ReceiverStream::new(out_rx)).await.map_err(classify)?.into_inner();
    let registered = match inbound.message().await.map_err(classify)? {
        Some(pb::MasterMessage { msg: Some(pb::master_message::Msg::Registered(r)) }) => r,
        other => return Err(WorkerError::Protocol(format!("expected Registered, got {other:?}"))),
    };
    tracing::info!(worker_id = registered.worker_id, max_leases = registered.max_leases, threads, "registered with the master");
    registered_flag.store(true, std::sync::atomic::Ordering::Relaxed);
    let send = |m: pb::worker_message::Msg| {
        let out = out.clone();
        async move { out.send(wmsg(m)).await.map_err(|_| WorkerError::Stream("outbound stream closed".into())) }
    };
    for _ in 0..registered.max_leases.max(1) {
        send(pb::worker_message::Msg::AskBucket(pb::AskBucket {})).await?;
    }

    let (render_tx, mut render_rx) = mpsc::channel::<FromRender>(64);
    let mut setups: HashMap<u64, Arc<FrameSetup>> = HashMap::new();
    // The displays of the last few frames set up: a JOIN of a shared bucket can arrive after
    // the next INIT dropped its frame's setup (no bucket of it held any more), and joining
    // needs only them.
    let mut recent_displays = RecentDisplays::default();
    // INITs whose files are being fetched (their buckets wait), and tasks whose files could not
    // be had (their buckets fail at once, naming the file, and go to other workers).
    let mut fetching: HashMap<u64, (FrameSetup, std::path::PathBuf)> = HashMap::new();
    let mut unavailable: HashMap<u64, String> = HashMap::new();
    // The view folder of each task's files, to drop those of finished frames.
    let mut views: HashMap<u64, std::path::PathBuf> = HashMap::new();
    let mut held: HashMap<Key, Held> = HashMap::new();
    let mut renderers: Vec<BucketRenderer> = Vec::new();
    // Buffers handed out by parked buckets. Renderers and buffers are never dropped: moving them
    // allocates and frees nothing, so the worker's memory is bounded by what it holds at once
    // (glibc would keep freed blocks around). At most `threads` scratch sets exist.
    let mut spare_scratch: Vec<RenderScratch> = Vec::new();
    let mut running = 0u32;
    let mut draining = false;
    let mut prims_seen = 0u32;
    let junk_sent = Arc::new(AtomicU32::new(0));
    let mut heartbeat = tokio::time::interval(Duration::from_millis(registered.heartbeat_interval_ms.max(50)));
    heartbeat.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);

    let waiting = Arc::new(Waiting::default());
    // Buckets per slot that may park mid-sampling, from the latest INIT.
    let mut sampling_yields = 0u32;
    loop {
        // Start every runnable bucket a slot is free for, in the order of the steps above.
        while running < threads {
            let Some((_, _, _, _, key)) = held.iter().filter(|(_, h)| setups.contains_key(&h.task)).filter_map(|(k, h)| h.order(*k)).min() else { break };
            let Some(h) = held.get_mut(&key) else { break };
            let Some(step) = h.next_step() else { break };
            // Every BUCKET follows its INIT, so this cannot fail; stop rather than spin if it does.
            let Some(setup) = setups.get(&h.task).cloned() else { break };
            h.running = true;
            running += 1;
            let sink = JunkSink {
                lease: pb::LeaseRef { task: key.0, lease: key.1 },
                batch: Vec::new(),
                bytes: 0,
                limit: cfg.junk_batch_bytes.max(1),
                out: render_tx.clone(),
                cancelled: h.cancelled.clone(),
                junk_sent: junk_sent.clone(),
                crash_after_junk: match cfg.crash {
                    Some(CrashPoint::AfterJunk(n)) => Some(n),
                    _ => None,
                },
                crashed: false,
                waiting: waiting.clone(),
                files: setup.textures.source.clone(),
                setup: setup.clone(),
            };
            let (renderer, resumed) = match h.parked.take() {
                Some((r, s)) => (r, Some(s)),
                None => (renderers.pop().unwrap_or_default(), None),
            };
            // A parked or new renderer has no scratch: a parked bucket's, else an idle renderer's.
            let scratch = if renderer.holds_scratch() { None } else { spare_scratch.pop().or_else(|| renderers.iter_mut().find(|r| r.holds_scratch()).map(BucketRenderer::park)) };
            let job = RenderJob {
                key,
                lease: sink.lease,
                setup,
                bucket: h.bucket,
                part: h.part,
                items: std::mem::take(&mut h.items),
                renderer,
                sink,
                resumed,
                early: step >= EARLY_AGAIN,
                sampling: step == SAMPLE,
                scratch,
                slow_last_part: cfg.slow_last_part,
                bands: h.bands.clone(),
            };
            // A render that panics (a bug) sends nothing back: its slot would stay busy and its
            // lease alive forever. End the session instead; the master then re-issues every lease.
            let render_task = tokio::task::spawn_blocking(move || render(job));
            let panicked = render_tx.clone();
            tokio::spawn(async move {
                if render_task.await.is_err() {
                    let _ = panicked.send(FromRender::Panicked(key)).await;
                }
            });
            if is_last_part(step) {
                // From now on the master leaves this bucket here (it may move a final bucket
                // that has not started to an idle worker).
                send(Msg2::Started(pb::Started { lease: Some(pb::LeaseRef { task: key.0, lease: key.1 }) })).await?;
            }
        }
        // Parts running now yield to final buckets that found no slot.
        let last_part_waits = held.values().any(Held::last_part_waits);
        waiting.for_early.store(last_part_waits, Ordering::Relaxed);
        let may_yield = held.values().filter(|h| h.yielded()).count() < (threads * sampling_yields) as usize;
        waiting.for_sampling.store(last_part_waits && may_yield, Ordering::Relaxed);
        if draining && held.is_empty() && running == 0 {
            tracing::info!("drained; leaving");
            return Ok(Ended::Drained);
        }

        tokio::select! {
            m = inbound.message() => {
                let m = match m {
                    Ok(Some(pb::MasterMessage { msg: Some(m) })) => m,
                    Ok(Some(_)) => continue,
                    Ok(None) => return Ok(Ended::MasterClosed),
                    Err(s) => return Err(classify(s)),
                };
                use pb::master_message::Msg;
                match m {
                    Msg::Registered(_) | Msg::NoWork(_) => {}
                    Msg::Init(init) => {
                        let setup: FrameSetup = postcard::from_bytes(&init.setup).map_err(|e| WorkerError::Protocol(format!("bad INIT: {e}")))?;
                        // Keep only setups some held bucket still needs, plus the new one.
                        setups.retain(|t, _| held.values().any(|h| h.task == *t));
                        views.retain(|t, _| setups.contains_key(t));
                        unavailable.retain(|t, _| held.values().any(|h| h.task == *t));
                        recent_displays.keep(init.task, &setup.displays);
                        if init.files.is_empty() {
                            setups.insert(init.task, Arc::new(setup));
                        } else {
                            // Buckets of this task wait for its files; the stream goes on meanwhile
                            // (heartbeats, other tasks' work).
                            // Shadow maps the master sends by file (it left them out of the setup).
                            let map_files = if setup.shadow_maps.is_empty() { setup.shadow_files.clone() } else { Vec::new() };
                            fetching.insert(init.task, (setup, std::path::PathBuf::from(&init.file_root)));
                            let (cache, client, done, task) = (cache.clone(), client.clone(), render_tx.clone(), init.task);
                            let worker_id = registered.worker_id;
                            let init = init.clone();
                            tokio::spawn(async move {
                                let ready = async {
                                    let job_files = files::JobFiles::open(cache, client, &init, worker_id).await.map_err(|e| format!("the job's file {e}"))?;
                                    let maps = job_files.shadow_maps(&map_files, std::path::Path::new(&init.file_root)).await?;
                                    Ok::<_, String>((Arc::new(job_files), maps))
                                }
                                .await;
                                let _ = done.send(FromRender::FilesReady { task, ready }).await;
                            });
                        }
                        sampling_yields = init.sampling_yields;
                        tracing::info!(job = %init.job_id, frame = init.frame, task = init.task, "INIT");
                        if cfg.crash == Some(CrashPoint::AfterInit) {
                            return Err(WorkerError::SimulatedCrash);
                        }
                    }
                    Msg::Bucket(b) => {
                        let l = b.lease.unwrap_or_default();
                        if let Some(reason) = unavailable.get(&l.task) {
                            send(Msg2::Failed(pb::Failed { lease: Some(l), reason: reason.clone() })).await?;
                            if !draining {
                                send(Msg2::AskBucket(pb::AskBucket {})).await?;
                            }
                            continue;
                        }
                        if !setups.contains_key(&l.task) && !fetching.contains_key(&l.task) {
                            return Err(WorkerError::Protocol(format!("BUCKET for task {} without INIT", l.task)));
                        }
                        // Out of range: a master that has a bug; render the whole bucket, which it refuses.
                        let part = match (u8::try_from(b.part), u8::try_from(b.parts)) {
                            (Ok(index), Ok(of)) if of > 1 && index < of => Part { index, of },
                            _ => Part::WHOLE,
                        };
                        held.insert((l.task, l.lease), Held::new(l.task, BucketId::new(b.i, b.j), part));
                        // Ask the work now, even when every slot is busy: that is the prefetch.
                        send(Msg2::AskPrims(pb::AskPrims { lease: Some(l) })).await?;
                    }
                    Msg::Prims(p) => {
                        let l = p.lease.unwrap_or_default();
                        if let Some(h) = held.get_mut(&(l.task, l.lease)) {
                            h.items.extend(p.items);
                        }
                        prims_seen += 1;
                        if matches!(cfg.crash, Some(CrashPoint::AfterPrims(n)) if prims_seen >= n) {
                            return Err(WorkerError::SimulatedCrash);
                        }
                    }
                    Msg::Eob(e) => {
                        let l = e.lease.unwrap_or_default();
                        if let Some(h) = held.get_mut(&(l.task, l.lease)) {
                            h.eob = true;
                            h.last |= !e.more;
                        }
                    }
                    Msg::Cancel(c) => {
                        tracing::info!(job = %c.job_id, "job cancelled: dropping its buckets");
                        let keys: Vec<Key> = held.keys().filter(|k| k.0 == c.task).copied().collect();
                        for k in keys {
                            renderers.extend(drop_lease(&mut held, k, draining, &send).await?);
                        }
                        setups.remove(&c.task);
                        fetching.remove(&c.task);
                    }
                    Msg::Band(b) => {
                        let l = b.lease.unwrap_or_default();
                        if let Some(h) = held.get(&(l.task, l.lease))
                            && let Ok(region) = postcard::from_bytes::<reyes_core::output::EncodedRegion>(&b.pixels)
                        {
                            h.bands.lock().unwrap_or_else(|e| e.into_inner()).push(region);
                        }
                    }
                    Msg::Join(j) => {
                        // Joining compresses a tiled TIFF's tile: off the message loop, on the
                        // blocking pool like renders. Without the task's setup the answer is an
                        // error, and the master joins.
                        let displays = setups.get(&j.task).map(|s| Arc::new(s.displays.clone())).or_else(|| recent_displays.get(j.task));
                        let out = out.clone();
                        tokio::spawn(async move {
                            let joined = tokio::task::spawn_blocking(move || join_for_master(displays.as_deref().map(Vec::as_slice), j)).await;
                            if let Ok(joined) = joined {
                                let _ = out.send(wmsg(Msg2::Joined(joined))).await;
                            }
                        });
                    }
                    Msg::Revoke(r) => {
                        let l = r.lease.unwrap_or_default();
                        renderers.extend(drop_lease(&mut held, (l.task, l.lease), draining, &send).await?);
                    }
                }
            }
            Some(ev) = render_rx.recv() => match ev {
                FromRender::FilesReady { task, ready } => {
                    let Some((mut setup, file_root)) = fetching.remove(&task) else { continue };
                    match ready {
                        Ok((job_files, maps)) => {
                            files::relocate_dirs(&mut setup.textures.dirs, &file_root, job_files.view());
                            if setup.shadow_maps.is_empty() {
                                setup.shadow_maps = maps;
                            }
                            views.insert(task, job_files.view().to_path_buf());
                            setup.textures.source = Some(reyes_core::texture::source::SharedSource(job_files));
                            // Another fetch may be building its view: clean up only when none is.
                            if fetching.is_empty() {
                                cache.lock().await.drop_views_except(&views.values().cloned().collect::<Vec<_>>());
                            }
                            setups.insert(task, Arc::new(setup));
                        }
                        Err(reason) => {
                            tracing::error!(task, "{reason}");
                            let keys: Vec<Key> = held.keys().filter(|k| k.0 == task).copied().collect();
                            for key in keys {
                                held.remove(&key);
                                send(Msg2::Failed(pb::Failed { lease: Some(pb::LeaseRef { task: key.0, lease: key.1 }), reason: reason.clone() })).await?;
                                if !draining {
                                    send(Msg2::AskBucket(pb::AskBucket {})).await?;
                                }
                            }
                            unavailable.insert(task, reason);
                        }
                    }
                }
                FromRender::Panicked(key) => {
                    return Err(WorkerError::Stream(format!("rendering the bucket of lease {} failed (a bug: see the panic above); leaving so that the master re-issues it", key.1)));
                }
                FromRender::Junk(j) => send(Msg2::Junk(j)).await?,
                FromRender::Forwarded(f) => {
                    send(Msg2::Forwarded(f)).await?;
                    if cfg.crash == Some(CrashPoint::AfterForwarded) {
                        // Let FORWARDED reach the master, then vanish before the RESULT.
                        tokio::time::sleep(Duration::from_millis(300)).await;
                        return Err(WorkerError::SimulatedCrash);
                    }
                }
                FromRender::Parked { key, mut renderer, stats, rest, scratch, sampling } => {
                    running -= 1;
                    // A slot went idle without a RESULT: say so, so that the master can move a
                    // final bucket stuck behind a busy worker here.
                    send(Msg2::Heartbeat(pb::Heartbeat { busy_slots: running, peak_rss_bytes: peak_rss_bytes() })).await?;
                    spare_scratch.push(scratch);
                    match held.get_mut(&key) {
                        Some(h) if !h.cancelled.load(Ordering::Relaxed) => {
                            h.running = false;
                            h.parked = Some((renderer, stats));
                            h.sampling = sampling;
                            h.items.extend(rest);
                        }
                        _ => {
                            // Dropped while its part ran: the credit comes back now, and the
                            // renderer forgets the bucket (and any grids it held back).
                            held.remove(&key);
                            renderer.abandon_bucket();
                            renderers.push(renderer);
                            if !draining {
                                send(Msg2::AskBucket(pb::AskBucket {})).await?;
                            }
                        }
                    }
                }
                FromRender::Done { key, renderer, result, baked, crash, failure } => {
                    running -= 1;
                    renderers.push(renderer);
                    if crash {
                        // Let the JUNK already queued reach the master, then vanish.
                        tokio::time::sleep(Duration::from_millis(300)).await;
                        return Err(WorkerError::SimulatedCrash);
                    }
                    let was_held = held.remove(&key).is_some();
                    if let Some(r) = result.filter(|_| was_held) {
                        // Its bakes first: the master keeps them only once the RESULT is in.
                        for b in baked {
                            send(Msg2::Baked(b)).await?;
                        }
                        send(Msg2::Result(r)).await?;
                    }
                    if let Some(reason) = failure.filter(|_| was_held) {
                        send(Msg2::Failed(pb::Failed { lease: Some(pb::LeaseRef { task: key.0, lease: key.1 }), reason })).await?;
                    }
                    // A file of the task could not be fetched: its other buckets fail at once here
                    // (they go to other workers, or the frame fails naming the file).
                    if let Some(reason) = setups.get(&key.0).and_then(|s| s.textures.source.as_ref()).and_then(|s| s.0.failure()) {
                        unavailable.entry(key.0).or_insert(reason);
                    }
                    // A finished render always frees one credit, even when its lease was dropped.
                    if !draining {
                        send(Msg2::AskBucket(pb::AskBucket {})).await?;
                    }
                }
            },
            _ = heartbeat.tick() => {
                send(Msg2::Heartbeat(pb::Heartbeat { busy_slots: running, peak_rss_bytes: peak_rss_bytes() })).await?;
            }
            _ = stop.cancelled(), if !draining => {
                tracing::info!(held = held.len(), "draining: finishing held buckets");
                draining = true;
                send(Msg2::Drain(pb::Drain {})).await?;
            }
        }
    }
}

use pb::worker_message::Msg as Msg2;

/// Drops a lease the master took back; a running bucket finishes but its output is discarded. A
/// parked bucket's renderer comes back, reset, for the next bucket.
async fn drop_lease<F, Fut>(held: &mut HashMap<Key, Held>, key: Key, draining: bool, send: &F) -> Result<Option<BucketRenderer>, WorkerError>
where
    F: Fn(Msg2) -> Fut,
    Fut: Future<Output = Result<(), WorkerError>>,
{
    let Some(h) = held.get(&key) else { return Ok(None) };
    if h.running {
        // Its Done handler removes it and returns the credit.
        h.cancelled.store(true, Ordering::Relaxed);
        held.remove(&key);
        return Ok(None);
    }
    let parked = held.remove(&key).and_then(|h| h.parked).map(|(mut r, _)| {
        r.abandon_bucket();
        r
    });
    if !draining {
        send(Msg2::AskBucket(pb::AskBucket {})).await?;
    }
    Ok(parked)
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests: a failed unwrap is a failed test
mod tests {
    use super::*;

    #[test]
    fn a_join_without_the_tasks_setup_answers_an_error_for_the_master_to_join() {
        let joined = super::join_for_master(None, pb::Join { task: 7, i: 1, j: 2, bands: vec![Bytes::from_static(b"x")] });
        assert_eq!((joined.task, joined.i, joined.j), (7, 1, 2));
        assert!(joined.pixels.is_empty() && joined.error.contains("no setup"), "{joined:?}");
    }

    #[test]
    fn a_join_after_the_next_frames_init_still_finds_its_frames_displays() {
        let mut recent = RecentDisplays::default();
        for task in 1..=RecentDisplays::KEPT as u64 {
            recent.keep(task, &[]);
        }
        assert!(recent.get(1).is_some(), "the oldest of the last few frames is kept");
        // Task 1 set up again is the newest: the next one pushes task 2 out.
        recent.keep(1, &[]);
        recent.keep(9, &[]);
        assert!(recent.get(2).is_none(), "beyond the last few frames set up, it is dropped");
        assert!(recent.get(1).is_some() && recent.get(3).is_some() && recent.get(9).is_some());
        assert_eq!(recent.0.len(), RecentDisplays::KEPT);
    }

    /// A killed worker's temporary cache goes when the next worker starts; a live process's,
    /// this one's, and other files stay.
    #[test]
    fn temporary_caches_of_dead_workers_are_reclaimed() {
        let temp = tempfile::tempdir().unwrap();
        // Beyond Linux's largest pid (2^22): no such process.
        let dead = temp.path().join(format!("{TEMP_CACHE_PREFIX}4294967294-0"));
        let alive = temp.path().join(format!("{TEMP_CACHE_PREFIX}1-0"));
        let own = temp.path().join(format!("{TEMP_CACHE_PREFIX}{}-3", std::process::id()));
        let other = temp.path().join("reyes-worker-cachet");
        for d in [&dead, &alive, &own, &other] {
            std::fs::create_dir_all(d.join("objects")).unwrap();
        }
        reclaim_dead_caches(temp.path());
        assert!(!dead.exists(), "the dead worker's cache is removed");
        assert!(alive.exists() && own.exists() && other.exists());
    }

    #[test]
    fn proc_kib_fields_are_read_in_bytes() {
        let status = "Name:\treyes\nVmPeak:\t  200 kB\nVmHWM:\t    1536 kB\n";
        assert_eq!(kib_field(status, "VmHWM:"), Some(1536 * 1024));
        assert_eq!(kib_field(status, "VmRSS:"), None);
        assert!(peak_rss_bytes() > 0, "this test process has a resident set");
    }

    #[test]
    fn refusals_are_final_and_transport_errors_are_retried() {
        assert!(matches!(classify(tonic::Status::unauthenticated("x")), WorkerError::Refused(_)));
        assert!(matches!(classify(tonic::Status::failed_precondition("build")), WorkerError::Refused(_)));
        assert!(matches!(classify(tonic::Status::unavailable("down")), WorkerError::Stream(_)));
    }
}
