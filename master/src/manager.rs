//! The job manager: jobs, their queue, the active frame's scheduler and the connected workers.
//!
//! Everything here is synchronous and does no network I/O: the gRPC layer ([`crate::service`])
//! locks the manager, applies one event (a worker message, a client request, a tick), and the
//! manager queues the resulting master messages in each worker's outbox and wakes that worker's
//! writer. Slow work (parsing a scene, writing images) happens outside the lock in
//! [`prepare_frame`] and [`FinishedFrame::write`], driven by the master's driver task (`run_driver` in lib.rs).
//!
//! Several frames may be active at once (at most [`ManagerConfig::max_active_frames`]): the
//! frames of a `--frames` job side by side when they do not depend on each other's files, and
//! frames of other jobs; each is its own task with its own scheduler. Jobs are chosen by
//! priority, then submission order, and buckets go out in that order too, so a later frame only
//! takes workers the earlier ones leave idle. Buckets go to the least busy worker; a final bucket stuck behind its busy holder moves to a
//! worker with a free slot (work stealing, [`Scheduler::steal`]; see `docs/farm.md`).

pub mod obs;

use crate::error::MasterError;
use crate::failures::{FailureLimits, JobFailures};
use crate::item::Item;
use crate::joblog::Level;
use crate::journal::Journal;
use crate::placement::{DependencyState, dependency_state, meets, no_worker_reason};
use crate::store::{JobRecord, Store, StoredState, StoredStats};
use bytes::Bytes;
use reyes_core::output::EncodedRegion;
use reyes_core::render::frame::{FrameAssembly, Keep};
use reyes_core::render::{FrameSetup, file_prims};
use reyes_core::scene::{LoadOptions, Scene, SceneError};
use reyes_proto::v1 as pb;
use reyes_sched::{BucketId, Completion, LeaseId, Part, SchedStats, Scheduler, WorkerId};
use std::collections::{BTreeMap, BTreeSet, HashMap, HashSet, VecDeque};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use tokio::sync::{Notify, broadcast};

/// Parses a scene file (the core's `scene::load` by default; tests inject synthetic scenes).
pub type SceneLoader = Arc<dyn Fn(&Path, &LoadOptions) -> Result<Scene, SceneError> + Send + Sync>;

/// The default loader: `reyes_core::scene::load`.
pub fn core_loader() -> SceneLoader {
    Arc::new(|p: &Path, o: &LoadOptions| reyes_core::scene::load(p, o))
}

/// Settings of the manager.
#[derive(Clone)]
pub struct ManagerConfig {
    /// Root of jobs and the database.
    pub data_dir: PathBuf,
    /// Lease lifetime without any message from its worker.
    pub lease_ttl_ms: u64,
    /// How long a final bucket's holder may go without progress on it (asking for its work,
    /// sending junk) before the bucket is re-issued, doubling per re-issue (`u64::MAX`: never).
    pub stall_ttl_ms: u64,
    /// Extra leases a worker may hold beyond its thread slots.
    pub prefetch: u32,
    /// Early start: memory (MiB per worker thread slot) for the samples of started buckets that
    /// are not ready yet; how many a slot may hold follows from each frame's bucket size and
    /// samples (0: off).
    pub early_start_mib: u32,
    /// Scene parser.
    pub loader: SceneLoader,
    /// When failures end a frame or bar a worker from a job.
    pub failure_limits: FailureLimits,
    /// Frames filed into schedulers at once (active, or finished and not yet written); at least 1.
    pub max_active_frames: u32,
    /// Sharing the frame's tail: a bucket leased while fewer buckets than connected worker slots
    /// are left unleased is cut into this many bands of rows, leased on their own (0 or 1: off).
    pub share_parts: u8,
}

impl std::fmt::Debug for ManagerConfig {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ManagerConfig")
            .field("data_dir", &self.data_dir)
            .field("lease_ttl_ms", &self.lease_ttl_ms)
            .field("stall_ttl_ms", &self.stall_ttl_ms)
            .field("prefetch", &self.prefetch)
            .field("early_start_mib", &self.early_start_mib)
            .field("max_active_frames", &self.max_active_frames)
            .field("share_parts", &self.share_parts)
            .finish()
    }
}

/// A job event for watchers, tagged with the job id.
pub type Event = Arc<(String, pb::JobEvent)>;

/// Milliseconds since the Unix epoch.
pub fn unix_ms() -> u64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_millis() as u64).unwrap_or(0)
}

/// What a registering worker says about itself.
#[derive(Clone, Debug, Default)]
pub struct WorkerDesc {
    /// Name.
    pub name: String,
    /// Cores.
    pub cores: u32,
    /// Memory bytes.
    pub memory_bytes: u64,
    /// Thread slots.
    pub slots: u32,
    /// Build version.
    pub build_version: String,
    /// Remote address.
    pub address: String,
    /// Tags it offers (normalised by [`crate::placement::clean_tags`]).
    pub tags: Vec<String>,
}

#[derive(Debug)]
struct WorkerSlot {
    desc: WorkerDesc,
    max_leases: u32,
    pending_asks: u32,
    leases: BTreeSet<(u64, LeaseId)>,
    inited_task: Option<u64>,
    outbox: VecDeque<pb::MasterMessage>,
    notify: Arc<Notify>,
    buckets_done: u64,
    last_seen_ms: u64,
    draining: bool,
    peak_rss_bytes: u64,
}

impl WorkerSlot {
    /// Queues a message for the worker and wakes its writer.
    fn send(&mut self, m: pb::MasterMessage) {
        self.outbox.push_back(m);
        self.notify.notify_one();
    }

    /// Takes a lease back (expired, or its bucket moved to another worker) and tells the worker.
    fn take_back(&mut self, task: u64, lease: LeaseId) {
        self.leases.remove(&(task, lease));
        self.send(msg(pb::master_message::Msg::Revoke(pb::Revoke { lease: lease_ref(task, lease) })));
    }
}

#[derive(Debug)]
struct JobEntry {
    rec: JobRecord,
    /// The parsed scene, kept from submission until its frames are filed (re-parsed after a restart).
    scene: Option<Scene>,
}

#[derive(Debug)]
struct ActiveFrame {
    task: u64,
    job: String,
    frame: u32,
    setup: Arc<FrameSetup>,
    setup_bytes: Bytes,
    sched: Scheduler<Item>,
    assembly: FrameAssembly,
    cpu_start_ms: u64,
    /// Items already sent to the holder of each lease that asked for its work (early leases
    /// receive their inbox in parts).
    sent: HashMap<LeaseId, usize>,
    /// Early start: started, not yet final buckets a worker may hold per thread slot.
    early_per_slot: u32,
    /// Buckets per slot that may park mid-sampling ([`parking_room`]).
    sampling_yields: u32,
    /// Tags a worker needs to get its buckets.
    requires: Vec<String>,
    /// Leases whose holder has begun the bucket's last part (`Started`): they are not moved.
    started: HashSet<LeaseId>,
    /// The job folder the manifest's paths are relative to, and the manifest (INIT).
    file_root: String,
    files: Vec<pb::FileRef>,
    /// Buckets restored from the journal, for watchers that subscribe later.
    restored: Vec<pb::BucketDone>,
    /// Shared buckets: the bands whose RESULT is in, until the last one (then joined).
    bands: HashMap<BucketId, Vec<(reyes_core::output::EncodedRegion, Bytes)>>,
    /// Shared buckets whose bands are all in, being joined by a worker (JOIN): the frame is
    /// not finished while any is pending.
    joins: HashMap<BucketId, PendingJoin>,
    /// The frame bakes and what it bakes depends on the order its work is sampled in
    /// ([`reyes_core::render::FrameSetup::bakes_in_any_order`]): each bucket is leased whole
    /// and only once final, with no early start, as `reyes render` renders it (docs/farm.md,
    /// "Baked files").
    whole_once_final: bool,
    /// What the frame's accepted leases baked, and what others have sent so far.
    bakes: crate::bakes::FrameBakes,
}

/// A shared bucket sent to a worker to join (JOIN), with what the master needs to join it itself
/// should that worker fail or leave.
#[derive(Debug)]
struct PendingJoin {
    worker: WorkerId,
    /// Its name, which the bucket is credited to even if the worker has left by then.
    worker_name: String,
    /// The last band's lease and RESULT (its stats are the bucket's).
    lease: LeaseId,
    res: pb::Result,
    bands: Vec<EncodedRegion>,
    /// When the master stops waiting and joins it itself (a lease's time to live after JOIN): a
    /// worker that is alive but never answers must not hold the frame back.
    deadline_ms: u64,
}

/// The final buckets whose holders cannot start them soon, best priority first, as (priority,
/// holder, lease): not begun (`Started` not received), not forwarded, and the holder's slots all
/// busy with work that will not yield to them. A bucket's last part never yields; sampling after
/// FORWARDED yields to a last part unless the frame's `sampling_yields` per slot have yielded
/// already, so a holder with that many more begun, unfinished buckets than slots has none to spare.
/// A holder's slots count what it has begun on every active frame.
fn stuck_leases(active: &BTreeMap<u64, ActiveFrame>, task: u64, workers: &BTreeMap<WorkerId, WorkerSlot>) -> Vec<StuckLease> {
    let mut stuck = Vec::new();
    let Some(a) = active.get(&task) else { return stuck };
    for (&holder, s) in workers {
        let held = || s.leases.iter().filter_map(|(t, l)| active.get(t).map(|f| (f, *l)));
        let begun = held().filter(|(f, l)| f.started.contains(l)).count() as u32;
        let last_parts = held().filter(|(f, l)| f.started.contains(l) && !f.sched.is_forwarded(*l)).count() as u32;
        let slots = s.desc.slots.max(1);
        if last_parts < slots && begun < slots * (1 + a.sampling_yields) {
            continue;
        }
        for l in s.leases.iter().filter(|(t, _)| *t == task).map(|(_, l)| *l).filter(|l| !a.started.contains(l) && a.sched.is_final(*l) && !a.sched.is_forwarded(*l)) {
            if let Some((b, _)) = a.sched.lease_info(l) {
                stuck.push(((b.i + b.j, b.j, b.i), holder, l));
            }
        }
    }
    stuck.sort_unstable();
    stuck
}

/// How many bands a frame's shared buckets are cut into: `wanted`, but never more than its
/// lowest bucket has rows (the last row of buckets may be a few pixels high), so that every band
/// has a row.
fn bands_for(setup: &FrameSetup, wanted: u8) -> u8 {
    let (_, ny) = setup.bucket_counts();
    let (_, y0, _, y1) = setup.bucket_pixels(BucketId::new(0, ny - 1));
    let rows = (y1 - y0).min(setup.bucket_size.max(1));
    u8::try_from(rows).map_or(wanted, |r| wanted.min(r))
}

/// A final bucket stuck behind its busy holder: (priority i+j, row, column), holder, lease.
type StuckLease = ((u32, u32, u32), WorkerId, LeaseId);

/// Where a frame's buckets go in the order they are handed out: (higher priority first, job
/// submission, frame position).
type FrameRank = (std::cmp::Reverse<i32>, u64, u32);

/// A bucket leased from ready whose work weighs more than this many times the mean of those
/// leased before (or the mean times the buckets left per slot, when less) is cut into bands like
/// the tail's (`Scheduler::set_heavy_sharing`; docs/farm.md).
pub const HEAVY_BUCKET_FACTOR: u32 = 4;

/// Whether the frame writes a tiled TIFF, whose tiles are compressed when a shared bucket's
/// bands are joined (the join's main cost, left to workers).
fn tiled(setup: &FrameSetup) -> bool {
    setup.displays.iter().any(|d| d.tile > 0)
}

/// Joins a shared bucket's bands on the master into what a whole bucket's RESULT carries (set
/// into `res.pixels`). Each band was checked on arrival, so this cannot fail; should it, the
/// frame would miss a bucket, so say so.
fn join_here(setup: &FrameSetup, bucket: BucketId, bands: &[EncodedRegion], res: &mut pb::Result) -> Option<EncodedRegion> {
    match reyes_core::output::join_bands(bands, &setup.displays) {
        Ok(joined) => {
            res.pixels = postcard::to_allocvec(&joined).map(Bytes::from).unwrap_or_default();
            Some(joined)
        }
        Err(e) => {
            tracing::error!(bucket = %bucket, error = %e, "the bands of a shared bucket could not be joined");
            None
        }
    }
}

/// For a tiled TIFF's shared bucket with every band but `last`'s in: those bands as BAND
/// messages for `last`, whose holder joins the bucket when its own band is done (see
/// `Manager::result`). Nothing otherwise.
fn bands_for_last(a: &ActiveFrame, bucket: BucketId, part: Part, last: LeaseId) -> Vec<pb::MasterMessage> {
    let bands = match a.bands.get(&bucket) {
        Some(bands) if !part.is_whole() && bands.len() + 1 == usize::from(part.of) && tiled(&a.setup) => bands,
        _ => return Vec::new(),
    };
    bands.iter().map(|(_, bytes)| msg(pb::master_message::Msg::Band(pb::Band { lease: lease_ref(a.task, last), pixels: bytes.clone() }))).collect()
}

/// Adds a frame's scheduler counters to its job's.
fn add_sched_stats(st: &mut StoredStats, s: &SchedStats) {
    st.junk_committed += s.junk_committed;
    st.junk_discarded += s.junk_discarded;
    st.buckets_reissued += s.leases_revoked;
    st.fenced += s.fenced;
    st.early_leases += s.early_leases;
    st.forwarded_early += s.forwarded_early;
    st.buckets_stolen += s.leases_stolen;
    st.buckets_shared += u64::from(s.shared_buckets);
    st.band_leases += s.part_leases;
}

/// A root span for a job's own events: they are told in the job's name, not in the span of the
/// worker (or client) whose message happened to cause them.
fn job_span(job: &str) -> tracing::Span {
    tracing::info_span!(parent: None, "job", id = %job)
}

/// Most started-early buckets per worker thread slot, whatever the memory budget.
const MAX_EARLY_PER_SLOT: u32 = 8;

/// Bytes per sample a parked bucket holds in an opaque frame (the worker parks started-early
/// buckets with `BucketRenderer::park`); [`parking_room`] adds what the frame's effects keep.
#[cfg(test)]
const SAMPLE_BYTES: u64 = reyes_core::hider::PARKED_BYTES_PER_SAMPLE as u64;

/// A slot's parking room for a frame: (started-early buckets, buckets that may yield
/// mid-sampling), as many bucket sample sets as fit the budget for the frame's bucket size and
/// samples. One set goes to yielding once two fit: sampling that yields keeps its samples while
/// the last part it yields to renders, so it costs memory as a parked bucket does.
fn parking_room(setup: &FrameSetup, budget_mib: u32) -> (u32, u32) {
    let (rx, ry) = setup.hider.filter.radius();
    let bs = u64::from(setup.bucket_size.max(1));
    let w = bs + 2 * rx.max(0.0).ceil() as u64;
    let h = bs + 2 * ry.max(0.0).ceil() as u64;
    let samples = w * h * u64::from(setup.hider.samples_x.max(1)) * u64::from(setup.hider.samples_y.max(1));
    let per_bucket = (samples * reyes_core::hider::parked_bytes_per_sample(&setup.hider) as u64).max(1);
    let room = ((u64::from(budget_mib) << 20) / per_bucket) as u32;
    let yields = u32::from(room >= 2);
    ((room - yields).min(MAX_EARLY_PER_SLOT), yields)
}

/// Work to prepare a frame outside the lock.
#[derive(Debug)]
pub struct PrepareTask {
    /// Job id.
    pub job: String,
    /// Position of the frame among the job's frames.
    pub frame: u32,
    /// Index of that frame in the scene (file order).
    pub scene_frame: u32,
    /// The scene, when still cached from submission.
    pub scene: Option<Scene>,
    /// Scene file on disk.
    pub scene_path: PathBuf,
    /// Confinement root (the job's scene folder).
    pub root: PathBuf,
    /// `-o` override.
    pub output: Option<String>,
    /// `--bucket-size` override.
    pub bucket_size: Option<u32>,
    /// Where displays are written.
    pub out_dir: PathBuf,
    /// Lease lifetime.
    pub lease_ttl_ms: u64,
    /// A final lease's allowance without progress ([`Scheduler::set_stall_ttl`]).
    pub stall_ttl_ms: u64,
    /// Process CPU time when preparation started.
    pub cpu_start_ms: u64,
    /// Where an earlier run of the frame left it (a restarted master resumes from there).
    pub journal: Arc<Journal>,
}

/// A frame filed into its scheduler, ready to be installed.
#[derive(Debug)]
pub struct PreparedFrame {
    /// Job id.
    pub job: String,
    /// Frame index.
    pub frame: u32,
    /// The frame's setup with display paths inside the job's output folder.
    pub setup: Arc<FrameSetup>,
    /// Its postcard encoding (sent in INIT).
    pub setup_bytes: Bytes,
    /// The job folder and the files under it the frame's texture lookups may read
    /// ([`crate::files::manifest`]).
    pub file_root: PathBuf,
    /// Those files.
    pub files: Vec<crate::files::ManifestEntry>,
    /// The scheduler with every primitive filed (as encoded work items), and the journaled
    /// part of an earlier run of the frame restored.
    pub sched: Scheduler<Item>,
    /// The frame's pixels, with the restored buckets in place.
    pub assembly: FrameAssembly,
    /// The scene minus this frame's primitives, to prepare later frames without re-parsing.
    pub scene: Option<Scene>,
    /// Process CPU time when preparation started.
    pub cpu_start_ms: u64,
    /// Problems found preparing it (missing maps...), for the job's log.
    pub messages: Vec<String>,
    /// Buckets restored from the journal (as watchers are told of finished buckets), and the
    /// finished bands of shared buckets not done.
    pub restored: crate::journal::Resumed,
}

/// A frame whose buckets are all in, to be written outside the lock.
#[derive(Debug)]
pub struct FinishedFrame {
    /// Job id.
    pub job: String,
    /// Frame index.
    pub frame: u32,
    setup: Arc<FrameSetup>,
    assembly: FrameAssembly,
    cpu_start_ms: u64,
    /// What its shaders baked (merged and written with the displays), and where it goes.
    bakes: reyes_core::pointcloud::PointClouds,
    out_dir: PathBuf,
}

/// What writing a frame left: the files (relative to the job's output folder) and warnings for
/// the job's log.
#[derive(Debug, Default)]
pub struct WrittenFrame {
    /// Files written.
    pub outputs: Vec<String>,
    /// Warnings (a channel baked at two widths).
    pub warnings: Vec<String>,
}

impl FinishedFrame {
    /// Process CPU time when the frame's preparation started.
    pub fn cpu_start_ms(&self) -> u64 {
        self.cpu_start_ms
    }

    /// Applies exposure and writes the displays, then merges and writes what the frame's
    /// shaders baked (the same code as `reyes render`). Returns the file names written.
    pub fn write(self) -> Result<WrittenFrame, MasterError> {
        let written = self.assembly.finish(&self.setup).map_err(|e| MasterError::Io { path: "display".into(), source: std::io::Error::other(e.to_string()) })?;
        let mut outputs: Vec<String> = written.iter().filter_map(|p| p.file_name().map(|n| n.to_string_lossy().into_owned())).collect();
        let (baked, warnings) = crate::bakes::write(&self.bakes, &self.setup, &self.out_dir)?;
        outputs.extend(baked);
        Ok(WrittenFrame { outputs, warnings })
    }
}

/// Reads a scene (when not cached), files one frame's primitives into a fresh scheduler and
/// encodes everything the workers need. Runs on a blocking thread.
pub fn prepare_frame(task: PrepareTask, loader: &SceneLoader) -> Result<PreparedFrame, MasterError> {
    let mut scene = match task.scene {
        Some(s) => s,
        None => load_scene(loader, &task.scene_path, &task.root, task.output.as_deref(), task.bucket_size)?.0,
    };
    let n_frames = scene.frames.len();
    let frame = scene.frames.get_mut(task.scene_frame as usize).ok_or_else(|| MasterError::BadScene(format!("frame {} of {} missing", task.scene_frame, n_frames)))?;
    std::fs::create_dir_all(&task.out_dir).map_err(|e| MasterError::io(&task.out_dir, e))?;
    // Everything the scene writes goes into the job's output folder by file name (as its
    // Displays do); maps are read from there, then from the job's scene folder.
    let places = reyes_core::shadow::FolderPlaces { out_dir: task.out_dir.clone(), scene_dir: task.root.clone() };
    let mut messages = Vec::new();
    for message in frame.prepare_files(&places) {
        let text = relative_text(&message, &task.root);
        job_span(&task.job).in_scope(|| tracing::warn!(job = %task.job, frame = task.frame, "{text}"));
        messages.push(text);
    }
    let mut setup = frame.setup.clone();
    for d in &mut setup.displays {
        let name = d.path.file_name().map(|n| n.to_os_string()).unwrap_or_else(|| "out".into());
        d.path = task.out_dir.join(name);
    }
    let prims = std::mem::take(&mut frame.prims);
    let (nx, ny) = setup.bucket_counts();
    let mut sched = Scheduler::new(nx, ny, task.lease_ttl_ms);
    sched.set_stall_ttl(task.stall_ttl_ms);
    let mut encode_error = None;
    let filing = file_prims(&setup, prims, |b, item| match postcard::to_allocvec(&item) {
        Ok(v) => {
            let reach = reyes_core::render::reach_rows(&setup, &item);
            if let Err(e) = sched.file(b, Item { bytes: Bytes::from(v), reach }) {
                tracing::warn!(error = %e, "primitive filed outside the frame; dropped");
            }
        }
        Err(e) => encode_error = Some(e.to_string()),
    });
    if let Some(e) = encode_error {
        return Err(MasterError::Codec(e));
    }
    let culled = filing.culled;
    if let Err(e) = sched.set_quiet(&filing.quiet) {
        // The map comes from the same filing, so this cannot happen; the frame is still right
        // under the plain rule.
        tracing::warn!(error = %e, "quiet buckets not used");
    }
    let file_root = task.root.parent().map(Path::to_path_buf).unwrap_or_else(|| task.root.clone());
    let mut files = crate::files::manifest(&file_root, &setup.textures.dirs)?;
    // Shadow maps in the job's folder go by hash like textures: INIT leaves them out.
    let maps =
        if crate::files::add_shadow_files(&file_root, &setup.shadow_files, setup.shadow_maps.len(), &mut files)? { std::mem::take(&mut setup.shadow_maps) } else { Vec::new() };
    let setup_bytes = Bytes::from(postcard::to_allocvec(&setup).map_err(|e| MasterError::Codec(e.to_string()))?);
    if !maps.is_empty() {
        setup.shadow_maps = maps;
    }
    job_span(&task.job).in_scope(|| tracing::info!(job = %task.job, frame = task.frame, buckets = nx * ny, culled, "frame filed"));
    let mut assembly = FrameAssembly::new(&setup, Keep::Displays);
    let restored = job_span(&task.job).in_scope(|| crate::journal::resume_frame(&task.journal, &task.job, task.frame, &setup, &mut sched, &mut assembly));
    Ok(PreparedFrame {
        job: task.job,
        frame: task.frame,
        setup: Arc::new(setup),
        setup_bytes,
        file_root,
        files,
        sched,
        assembly,
        scene: Some(scene),
        cpu_start_ms: task.cpu_start_ms,
        messages,
        restored,
    })
}

/// Parses a scene with the job's options; refuses fatal errors and error diagnostics with their
/// locations. Returns the scene and its warnings.
pub fn load_scene(loader: &SceneLoader, path: &Path, root: &Path, output: Option<&str>, bucket_size: Option<u32>) -> Result<(Scene, Vec<String>), MasterError> {
    let mut opts = LoadOptions { root: Some(root.to_path_buf()), ..Default::default() };
    opts.overrides.output = output.map(PathBuf::from);
    opts.overrides.bucket_size = bucket_size;
    let scene = loader(path, &opts).map_err(|e| MasterError::BadScene(relative_text(&e.to_string(), root)))?;
    let mut errors = Vec::new();
    let mut warnings = Vec::new();
    for d in &scene.diagnostics {
        let text = relative_text(&d.to_string(), root);
        match d.severity {
            reyes_core::rib::Severity::Error => errors.push(text),
            _ => warnings.push(text),
        }
    }
    if !errors.is_empty() {
        return Err(MasterError::BadScene(errors.join("\n")));
    }
    if scene.frames.is_empty() {
        return Err(MasterError::BadScene("the scene has no frame to render".into()));
    }
    refuse_imager_baking(&scene, path, root)?;
    Ok((scene, warnings))
}

/// Refuses a scene whose Imager shader bakes files (`bake3d`, `bake`): workers gather what the
/// shaders of each bucket's surfaces and lights bake and send it with the bucket's RESULT, but an
/// imager runs where the pixels are encoded, outside that, so its points would be lost
/// (docs/farm.md). `reyes render` bakes them.
fn refuse_imager_baking(scene: &Scene, path: &Path, root: &Path) -> Result<(), MasterError> {
    use reyes_core::shading::builtins::Builtin;
    for frame in &scene.frames {
        let Some(program) = frame.setup.imager.as_ref().and_then(|r| frame.setup.shaders.get(r.program as usize)) else { continue };
        if let Some(func) = [(Builtin::Bake3d, "bake3d"), (Builtin::Bake, "bake")].iter().find(|(f, _)| program.calls(*f)).map(|(_, name)| name) {
            let scene_name = relative_text(&path.display().to_string(), root);
            let file = relative_text(&program.file, root);
            return Err(MasterError::BadScene(format!(
                "{scene_name}: frame {}: Imager shader \"{}\" ({file}) calls {func}(): the farm gathers what surfaces and lights bake, not an imager; render this frame with `reyes render`",
                frame.setup.frame, program.name
            )));
        }
    }
    Ok(())
}

/// Shows paths relative to the job's scene folder (the user's file names, not the master's disk).
fn relative_text(text: &str, root: &Path) -> String {
    let mut prefix = root.display().to_string();
    if !prefix.ends_with('/') {
        prefix.push('/');
    }
    text.replace(&prefix, "")
}

/// Process CPU time (user + system) in ms, from `/proc/self/stat`; 0 where unavailable.
pub fn process_cpu_ms() -> u64 {
    let Ok(stat) = std::fs::read_to_string("/proc/self/stat") else { return 0 };
    parse_proc_stat_cpu_ms(&stat, 100).unwrap_or(0)
}

/// utime + stime of a `/proc/<pid>/stat` line in ms, given clock ticks per second.
pub fn parse_proc_stat_cpu_ms(stat: &str, ticks_per_s: u64) -> Option<u64> {
    // The command name may contain spaces and parentheses: fields resume after the last ')'.
    let rest = &stat[stat.rfind(')')? + 1..];
    let fields: Vec<&str> = rest.split_whitespace().collect();
    // After ')': state(0) ppid(1) ... utime is field 14 of the line, i.e. index 11 here.
    let utime: u64 = fields.get(11)?.parse().ok()?;
    let stime: u64 = fields.get(12)?.parse().ok()?;
    Some((utime + stime) * 1000 / ticks_per_s.max(1))
}

/// The job manager (see the module docs).
#[derive(Debug)]
pub struct Manager {
    cfg: ManagerConfig,
    store: Store,
    jobs: BTreeMap<String, JobEntry>,
    next_seq: u64,
    /// Frames being rendered, by task.
    active: BTreeMap<u64, ActiveFrame>,
    /// The frame being prepared (job, position): one at a time, as it may take the job's cached
    /// scene.
    preparing: Option<(String, u32)>,
    /// Frames whose buckets are all in, waiting to be written.
    finished: VecDeque<FinishedFrame>,
    /// Frames being written (job, position).
    writing: BTreeSet<(String, u32)>,
    task_jobs: BTreeMap<u64, String>,
    next_task: u64,
    workers: BTreeMap<WorkerId, WorkerSlot>,
    next_worker: u64,
    events: broadcast::Sender<Event>,
    /// Watchers that asked for bucket pixels; without any, events carry no pixels, so the event
    /// ring never keeps bucket images alive.
    pixel_watchers: Arc<std::sync::atomic::AtomicUsize>,
    driver: Arc<Notify>,
    clock: std::time::Instant,
    /// Failed buckets and blocklisted workers, per job.
    failures: HashMap<String, JobFailures>,
    /// Counters for `/metrics` ([`crate::metrics`]).
    metrics: Arc<crate::metrics::Metrics>,
    /// The active frame's settled and finished buckets, for a restart to resume from.
    journal: Arc<Journal>,
    /// Bytes each job's files take (measured after its upload and after each written frame).
    disk_usage: HashMap<String, u64>,
    /// Quota bytes reserved by uploads being received, per owner ([`crate::uploads`]).
    upload_reserved: HashMap<String, u64>,
    /// Files workers may fetch by hash (FetchFile).
    files: crate::files::FileTable,
    /// The measured bucket rate of each job rendering now (for ETAs).
    rates: HashMap<String, crate::progress::BucketRate>,
}

/// At most `max` bytes of `s` (a worker's message is not trusted to be short), cut at a char.
pub(crate) fn truncate(s: &str, max: usize) -> String {
    let mut end = s.len().min(max);
    while !s.is_char_boundary(end) {
        end -= 1;
    }
    s[..end].to_string()
}

/// The junk a lease is about to commit (for the journal), unless its bucket already settled.
fn unsettled_junk(sched: &Scheduler<Item>, lease: LeaseId) -> Option<Vec<(BucketId, Item)>> {
    if sched.is_forwarded(lease) { None } else { sched.staged(lease).map(<[_]>::to_vec) }
}

fn msg(m: pb::master_message::Msg) -> pb::MasterMessage {
    pb::MasterMessage { msg: Some(m) }
}

fn lease_ref(task: u64, lease: LeaseId) -> Option<pb::LeaseRef> {
    Some(pb::LeaseRef { task, lease: lease.0 })
}

impl Manager {
    /// Opens the data directory and the database; a job that was running is queued again (its
    /// current frame restarts from scratch).
    pub fn open(cfg: ManagerConfig) -> Result<Manager, MasterError> {
        let jobs_dir = cfg.data_dir.join("jobs");
        std::fs::create_dir_all(&jobs_dir).map_err(|e| MasterError::io(&jobs_dir, e))?;
        let store = Store::open(&cfg.data_dir.join("master.redb"))?;
        let journal = Arc::new(Journal::open(&cfg.data_dir.join("journal"))?);
        let mut jobs = BTreeMap::new();
        let mut disk_usage = HashMap::new();
        let mut next_seq = store.next_seq_floor()?;
        for mut rec in store.all()? {
            next_seq = next_seq.max(rec.seq + 1);
            // Log lines added after the record was last stored.
            match journal.log_since(&rec.id, rec.log.written()) {
                Ok(lines) => lines.into_iter().for_each(|l| rec.log.restore(l)),
                Err(e) => tracing::warn!(job = %rec.id, error = %e, "cannot read the job's log lines from the journal"),
            }
            if rec.state == StoredState::Running {
                rec.state = StoredState::Queued;
                store.put(&rec)?;
                job_span(&rec.id).in_scope(|| tracing::info!(job = %rec.id, frame = rec.frames_done, "job was running at shutdown; its frame resumes from the journal"));
            }
            disk_usage.insert(rec.id.clone(), lifecycle::dir_bytes(&jobs_dir.join(&rec.id)));
            jobs.insert(rec.id.clone(), JobEntry { rec, scene: None });
        }
        let (events, _) = broadcast::channel(1024);
        Ok(Manager {
            cfg,
            store,
            jobs,
            next_seq,
            active: BTreeMap::new(),
            preparing: None,
            finished: VecDeque::new(),
            writing: BTreeSet::new(),
            task_jobs: BTreeMap::new(),
            // Task epochs start from the wall clock so leases of a previous master run never match.
            next_task: unix_ms().max(1),
            workers: BTreeMap::new(),
            next_worker: 1,
            events,
            pixel_watchers: Arc::new(std::sync::atomic::AtomicUsize::new(0)),
            driver: Arc::new(Notify::new()),
            clock: std::time::Instant::now(),
            failures: HashMap::new(),
            metrics: Arc::default(),
            journal,
            disk_usage,
            upload_reserved: HashMap::new(),
            files: crate::files::FileTable::default(),
            rates: HashMap::new(),
        })
    }

    /// Monotonic milliseconds since the manager opened.
    pub fn now_ms(&self) -> u64 {
        self.clock.elapsed().as_millis() as u64
    }

    /// The notifier that wakes the driver (frame preparation, writing, expiry).
    pub fn driver_notify(&self) -> Arc<Notify> {
        self.driver.clone()
    }

    /// Subscribes to job events.
    pub fn subscribe(&self) -> broadcast::Receiver<Event> {
        self.events.subscribe()
    }

    /// The count of watchers that want bucket pixels (a watcher increments it while it runs).
    pub fn pixel_watchers(&self) -> Arc<std::sync::atomic::AtomicUsize> {
        self.pixel_watchers.clone()
    }

    /// The configuration.
    pub fn config(&self) -> &ManagerConfig {
        &self.cfg
    }

    /// Folder of a job.
    pub fn job_dir(&self, id: &str) -> PathBuf {
        self.cfg.data_dir.join("jobs").join(id)
    }

    fn emit(&self, job: &str, ev: pb::job_event::Event) {
        // No receiver is not an error: nobody is watching.
        let _ = self.events.send(Arc::new((job.to_string(), pb::JobEvent { event: Some(ev) })));
    }

    fn emit_state(&self, job: &str) {
        if let Ok(info) = self.job_info(job) {
            self.emit(job, pb::job_event::Event::State(info));
        }
    }

    /// Adds a line to a job's log and tells its watchers.
    fn log(&mut self, job: &str, level: Level, text: &str) {
        let Some(e) = self.jobs.get_mut(job) else { return };
        let line = e.rec.log.push(level, text, unix_ms());
        // The record (log included) is stored on state changes; the journal keeps the lines
        // between them.
        self.journal.log_line(job, &line);
        let ev = crate::joblog::to_proto(job, &line);
        self.emit(job, pb::job_event::Event::Log(ev));
    }

    /// A job's log lines kept so far.
    pub fn job_log(&self, id: &str) -> Result<Vec<pb::JobLogLine>, MasterError> {
        let e = self.jobs.get(id).ok_or_else(|| MasterError::UnknownJob(id.to_string()))?;
        Ok(e.rec.log.lines().map(|l| crate::joblog::to_proto(id, l)).collect())
    }

    /// Why a queued job does not run yet (`None` when it may).
    fn waiting_reason(&self, rec: &JobRecord) -> Option<String> {
        match dependency_state(rec.placement.after.iter().map(|d| (d.as_str(), self.jobs.get(d).map(|e| e.rec.state)))) {
            DependencyState::Ready => {}
            DependencyState::Waiting(ids) => return Some(format!("waiting for {} to finish", ids.join(", "))),
            DependencyState::Broken(why) => return Some(why),
        }
        if rec.placement.requires.is_empty() {
            return None;
        }
        no_worker_reason(&rec.placement.requires, self.workers.values().filter(|s| !s.draining).map(|s| s.desc.tags.as_slice()))
    }

    /// Fails queued jobs whose dependencies failed, were cancelled or are gone.
    fn settle_dependents(&mut self) {
        let broken: Vec<(String, String)> = self
            .jobs
            .values()
            .filter(|e| e.rec.state == StoredState::Queued && !e.rec.placement.after.is_empty())
            .filter_map(|e| match dependency_state(e.rec.placement.after.iter().map(|d| (d.as_str(), self.jobs.get(d).map(|x| x.rec.state)))) {
                DependencyState::Broken(why) => Some((e.rec.id.clone(), why)),
                _ => None,
            })
            .collect();
        for (id, why) in broken {
            self.fail(&id, &MasterError::DependencyFailed(why));
        }
    }

    /// Refuses dependencies on jobs this master does not know.
    pub fn check_dependencies(&self, after: &[String]) -> Result<(), MasterError> {
        match after.iter().find(|d| !self.jobs.contains_key(*d)) {
            Some(d) => Err(MasterError::InvalidRequest(format!("--after {d}: no such job"))),
            None => Ok(()),
        }
    }

    fn persist(&self, job: &str) {
        let Some(e) = self.jobs.get(job) else { return };
        match self.store.put(&e.rec) {
            Ok(()) => self.journal.log_stored(job, e.rec.log.written()),
            Err(err) => tracing::error!(job, error = %err, "cannot persist job record"),
        }
    }

    fn push(&mut self, w: WorkerId, m: pb::MasterMessage) {
        if let Some(slot) = self.workers.get_mut(&w) {
            slot.send(m);
        }
    }

    // ----- jobs ---------------------------------------------------------------------------

    /// Reserves a new job id (its folder is `job_dir(id)`).
    pub fn reserve_job(&mut self) -> (String, u64) {
        let seq = self.next_seq;
        self.next_seq += 1;
        (format!("job-{seq}"), seq)
    }

    /// Adds a validated job to the queue.
    pub fn add_job(&mut self, rec: JobRecord, scene: Option<Scene>) -> Result<(), MasterError> {
        self.check_dependencies(&rec.placement.after)?;
        self.store.put(&rec)?;
        let id = rec.id.clone();
        job_span(&id).in_scope(|| tracing::info!(job = %id, name = %rec.name, priority = rec.priority, frames = rec.frames, "job queued"));
        self.jobs.insert(id.clone(), JobEntry { rec, scene });
        self.log(&id, Level::Info, "queued");
        self.emit_state(&id);
        self.driver.notify_one();
        Ok(())
    }

    /// A job's public view.
    pub fn job_info(&self, id: &str) -> Result<pb::JobInfo, MasterError> {
        let e = self.jobs.get(id).ok_or_else(|| MasterError::UnknownJob(id.to_string()))?;
        let r = &e.rec;
        let mut stats = r.stats.clone();
        let (mut done, mut total) = (0, 0);
        let mut live = Vec::new();
        for a in self.active.values().filter(|a| a.job == id) {
            let s = a.sched.stats();
            live.push((a.frame, s.done, s.total));
            (done, total) = (done + s.done, total + s.total);
            add_sched_stats(&mut stats, &s);
        }
        // Frames rendered side by side share the process's CPU time since the first began.
        if let Some(start) = self.active.values().filter(|a| a.job == id).map(|a| a.cpu_start_ms).min() {
            stats.master_cpu_ms += process_cpu_ms().saturating_sub(start);
        }
        let state = match r.state {
            StoredState::Queued => pb::JobState::Queued,
            StoredState::Running => pb::JobState::Running,
            StoredState::Done => pb::JobState::Done,
            StoredState::Failed => pb::JobState::Failed,
            StoredState::Cancelled => pb::JobState::Cancelled,
        };
        let end = if r.ended_ms > 0 { r.ended_ms } else { unix_ms() };
        let wall_ms = if r.started_ms > 0 { end.saturating_sub(r.started_ms) } else { 0 };
        Ok(pb::JobInfo {
            id: r.id.clone(),
            name: r.name.clone(),
            state: state as i32,
            priority: r.priority,
            frames: r.frames,
            frames_done: r.frames_done,
            buckets_done: done,
            buckets_total: total,
            outputs: r.outputs.clone(),
            error: r.error.clone(),
            submitted_ms: r.submitted_ms,
            requires: r.placement.requires.clone(),
            after: r.placement.after.clone(),
            waiting: if r.state == StoredState::Queued || (r.state == StoredState::Running && self.active.values().any(|a| a.job == id)) {
                self.waiting_reason(r).unwrap_or_default()
            } else {
                String::new()
            },
            frame_states: r.plan.infos(r.state, &live, &self.in_flight(id)),
            warnings: r.log.warnings(),
            log_lines: r.log.written(),
            stats: Some(pb::JobStats {
                prims_sent: stats.prims_sent,
                prims_bytes: stats.prims_bytes,
                junk_prims: stats.junk_prims,
                junk_grids: stats.junk_grids,
                junk_micropolygons: stats.junk_micropolygons,
                junk_bytes: stats.junk_bytes,
                junk_committed: stats.junk_committed,
                junk_discarded: stats.junk_discarded,
                buckets_reissued: stats.buckets_reissued,
                fenced: stats.fenced,
                early_leases: stats.early_leases,
                forwarded_early: stats.forwarded_early,
                buckets_stolen: stats.buckets_stolen,
                buckets_shared: stats.buckets_shared,
                band_leases: stats.band_leases,
                buckets_joined_on_workers: stats.buckets_joined_on_workers,
                buckets_per_worker: stats.buckets_per_worker.iter().map(|(w, n)| pb::WorkerBuckets { worker: w.clone(), buckets: *n }).collect(),
                files_per_worker: stats.files_per_worker.iter().map(|(w, (files, bytes))| pb::WorkerFiles { worker: w.clone(), files: *files, bytes: *bytes }).collect(),
                master_cpu_ms: stats.master_cpu_ms,
                wall_ms,
                micropolygons: stats.micropolygons,
                render_ms: stats.render_ms,
                worker_peak_rss_bytes: stats.worker_peak_rss_bytes,
                buckets_restored: stats.buckets_restored,
                bands_restored: stats.bands_restored,
            }),
            disk_bytes: self.disk_usage.get(id).copied().unwrap_or(0),
        })
    }

    /// The buckets of a job's active frames restored from the journal after a restart (with their
    /// pixels), for a watcher that subscribes now: it missed their events.
    pub fn restored_buckets(&self, id: &str) -> Vec<pb::BucketDone> {
        self.active.values().filter(|a| a.job == id).flat_map(|a| a.restored.iter().cloned()).collect()
    }

    /// Every job, in submission order.
    pub fn list_jobs(&self) -> Vec<pb::JobInfo> {
        let mut ids: Vec<(&u64, &String)> = self.jobs.values().map(|e| (&e.rec.seq, &e.rec.id)).collect();
        ids.sort();
        ids.into_iter().filter_map(|(_, id)| self.job_info(id).ok()).collect()
    }

    /// A job's state (for watchers and fetch).
    pub fn job_state(&self, id: &str) -> Result<StoredState, MasterError> {
        self.jobs.get(id).map(|e| e.rec.state).ok_or_else(|| MasterError::UnknownJob(id.to_string()))
    }

    /// A job's output files (absolute paths), when it is done.
    pub fn outputs(&self, id: &str) -> Result<Vec<(String, PathBuf)>, MasterError> {
        let e = self.jobs.get(id).ok_or_else(|| MasterError::UnknownJob(id.to_string()))?;
        if e.rec.state != StoredState::Done {
            return Err(MasterError::WrongState { id: id.to_string(), state: e.rec.state.name(), why: "only a finished job's images can be fetched" });
        }
        let out = self.job_dir(id).join("out");
        Ok(e.rec.outputs.iter().map(|n| (n.clone(), out.join(n))).collect())
    }

    /// Cancels a job; workers holding its buckets are told at once.
    pub fn cancel(&mut self, id: &str) -> Result<pb::JobInfo, MasterError> {
        let e = self.jobs.get_mut(id).ok_or_else(|| MasterError::UnknownJob(id.to_string()))?;
        if !e.rec.state.is_terminal() {
            e.rec.state = StoredState::Cancelled;
            e.rec.ended_ms = unix_ms();
            e.scene = None;
            self.drop_frames_of(id);
            self.rates.remove(id);
            self.journal.forget_job(id);
            job_span(id).in_scope(|| tracing::info!(job = id, "job cancelled"));
            self.persist(id);
            self.emit_state(id);
            self.driver.notify_one();
        }
        self.job_info(id)
    }

    /// Drops a job's active and finished frames, telling their workers to drop their leases.
    fn drop_frames_of(&mut self, job: &str) {
        let tasks: Vec<u64> = self.active.values().filter(|a| a.job == job).map(|a| a.task).collect();
        for task in tasks {
            self.drop_frame(task);
        }
        self.finished.retain(|f| f.job != job);
    }

    /// The positions of a job's frames being prepared, rendered or written.
    fn in_flight(&self, job: &str) -> BTreeSet<u32> {
        let active = self.active.values().filter(|a| a.job == job).map(|a| a.frame);
        let finished = self.finished.iter().filter(|f| f.job == job).map(|f| f.frame);
        let busy = self.preparing.iter().chain(&self.writing).filter(|(j, _)| j == job).map(|(_, f)| *f);
        active.chain(finished).chain(busy).collect()
    }

    /// The next frame of a job to prepare (its position), if it may start now: the first one
    /// neither written nor in flight; while one is in flight, only when the job's frames do not
    /// depend on each other's files ([`crate::frames::FramePlan::side_by_side`]).
    fn next_frame_of(&self, rec: &JobRecord) -> Option<u32> {
        let in_flight = self.in_flight(&rec.id);
        if rec.plan.frames.is_empty() {
            // A record from before frame plans: its frames in order, one at a time.
            return (in_flight.is_empty() && rec.frames_done < rec.frames).then_some(rec.frames_done);
        }
        if !in_flight.is_empty() && !rec.plan.side_by_side {
            return None;
        }
        rec.plan.frames.iter().enumerate().find(|(k, f)| !f.done && !in_flight.contains(&(*k as u32))).map(|(k, _)| k as u32)
    }

    /// Drops an active frame, telling its workers to drop their leases.
    fn drop_frame(&mut self, task: u64) {
        let Some(a) = self.active.remove(&task) else { return };
        self.fold_sched_stats(&a.job, &a.sched, Some(a.cpu_start_ms));
        let cancel = msg(pb::master_message::Msg::Cancel(pb::Cancel { task: a.task, job_id: a.job.clone() }));
        let holders: Vec<WorkerId> = self.workers.iter().filter(|(_, s)| s.leases.iter().any(|(t, _)| *t == a.task)).map(|(w, _)| *w).collect();
        for w in holders {
            if let Some(s) = self.workers.get_mut(&w) {
                s.leases.retain(|(t, _)| *t != a.task);
            }
            self.push(w, cancel.clone());
        }
    }

    fn fold_sched_stats(&mut self, job: &str, sched: &Scheduler<Item>, cpu_start_ms: Option<u64>) {
        let s = sched.stats();
        if let Some(e) = self.jobs.get_mut(job) {
            let st = &mut e.rec.stats;
            add_sched_stats(st, &s);
            if let Some(start) = cpu_start_ms {
                st.master_cpu_ms += process_cpu_ms().saturating_sub(start);
            }
        }
    }

    // ----- the driver's side ----------------------------------------------------------------

    /// The next frame to prepare: none while one is being prepared or
    /// [`ManagerConfig::max_active_frames`] are rendered or waiting to be written; else the next
    /// frame of the first job (by priority, then submission) that has one that may start.
    pub fn next_to_prepare(&mut self) -> Option<PrepareTask> {
        self.settle_dependents();
        let filed = self.active.len() + self.finished.len() + self.writing.len();
        if self.preparing.is_some() || filed >= self.cfg.max_active_frames.max(1) as usize {
            return None;
        }
        // A job waiting for a dependency or for a worker with its tags lets the next one run.
        let (id, position) = self
            .jobs
            .values()
            .filter(|e| matches!(e.rec.state, StoredState::Queued | StoredState::Running) && self.waiting_reason(&e.rec).is_none())
            .filter_map(|e| self.next_frame_of(&e.rec).map(|k| (e, k)))
            .min_by_key(|(e, _)| (std::cmp::Reverse(e.rec.priority), e.rec.seq))
            .map(|(e, k)| (e.rec.id.clone(), k))?;
        let job_dir = self.job_dir(&id);
        let (lease_ttl_ms, stall_ttl_ms) = (self.cfg.lease_ttl_ms, self.cfg.stall_ttl_ms);
        let e = self.jobs.get_mut(&id)?;
        let was_queued = e.rec.state == StoredState::Queued;
        e.rec.state = StoredState::Running;
        if e.rec.started_ms == 0 {
            e.rec.started_ms = unix_ms();
        }
        let task = PrepareTask {
            job: id.clone(),
            frame: position,
            scene_frame: e.rec.plan.scene_index(position),
            scene: e.scene.take(),
            scene_path: job_dir.join("scene").join(&e.rec.scene),
            root: job_dir.join("scene"),
            output: e.rec.output.clone(),
            bucket_size: e.rec.bucket_size,
            out_dir: job_dir.join("out"),
            lease_ttl_ms,
            stall_ttl_ms,
            cpu_start_ms: process_cpu_ms(),
            journal: self.journal.clone(),
        };
        self.preparing = Some((id.clone(), position));
        if was_queued {
            self.persist(&id);
            self.emit_state(&id);
        }
        Some(task)
    }

    /// Installs a prepared frame (dropped if its job was cancelled meanwhile) and hands out work.
    pub fn install(&mut self, mut p: PreparedFrame) {
        if self.preparing.as_ref().is_some_and(|(j, f)| *j == p.job && *f == p.frame) {
            self.preparing = None;
        }
        // The next frame may be prepared now.
        self.driver.notify_one();
        let Some(e) = self.jobs.get_mut(&p.job) else { return };
        if e.rec.state != StoredState::Running {
            return;
        }
        e.scene = p.scene;
        let requires = e.rec.placement.requires.clone();
        let total = p.sched.stats().total;
        e.rec.plan.cut(p.frame, total);
        let number = e.rec.plan.frames.get(p.frame as usize).map_or(i64::from(p.frame) + 1, |f| i64::from(f.number));
        let task = self.next_task;
        self.next_task += 1;
        self.task_jobs.insert(task, p.job.clone());
        job_span(&p.job).in_scope(|| tracing::info!(job = %p.job, frame = p.frame, task, buckets = p.sched.stats().total, restored = p.sched.stats().restored, bakes = p.setup.bakes(), bakes_in_any_order = p.setup.bakes_in_any_order(), "frame active"));
        self.journal.frame(&p.job, p.frame, p.sched.nx(), p.sched.ny());
        // A frame that bakes renders each bucket whole and once final, as `reyes render` does
        // (docs/farm.md, "Baked files"): what occlusion culling skips, and so what is shaded and
        // baked, depends on what was sampled before. Not when its baking pieces are kept out of
        // occlusion culling: then what it bakes depends on no order.
        let bakes_files = p.setup.bakes();
        let whole_once_final = bakes_files && !p.setup.bakes_in_any_order();
        // With the tail shared, a bucket holding far more work than those before it is cut too,
        // wherever it is leased (its encoded bytes are its weight).
        if !whole_once_final {
            p.sched.set_heavy_sharing(HEAVY_BUCKET_FACTOR, |item| item.bytes.len() as u64);
        }
        for (bucket, pixels) in std::mem::take(&mut p.restored.joined) {
            self.journal.done(&p.job, p.frame, bucket, pixels);
        }
        if let Some(e) = self.jobs.get_mut(&p.job) {
            e.rec.stats.buckets_restored += u64::from(p.sched.stats().restored);
            e.rec.stats.bands_restored += u64::from(p.sched.stats().restored_parts);
        }
        let (early_per_slot, sampling_yields) = if whole_once_final { (0, 0) } else { parking_room(&p.setup, self.cfg.early_start_mib) };
        self.files.register(&p.files);
        let (file_root, files) = (p.file_root.to_string_lossy().into_owned(), p.files.into_iter().map(|e| e.file).collect());
        if p.sched.is_finished() {
            // Every bucket was in the journal: the last run stopped before writing the images.
            self.fold_sched_stats(&p.job, &p.sched, None);
            let out_dir = self.job_dir(&p.job).join("out");
            self.finished.push_back(FinishedFrame {
                job: p.job.clone(),
                frame: p.frame,
                setup: p.setup,
                assembly: p.assembly,
                cpu_start_ms: p.cpu_start_ms,
                bakes: Default::default(),
                out_dir,
            });
            self.emit_state(&p.job);
            return;
        }
        self.active.insert(
            task,
            ActiveFrame {
                task,
                job: p.job.clone(),
                frame: p.frame,
                setup: p.setup,
                setup_bytes: p.setup_bytes,
                sched: p.sched,
                assembly: p.assembly,
                cpu_start_ms: p.cpu_start_ms,
                sent: HashMap::new(),
                early_per_slot,
                sampling_yields,
                started: HashSet::new(),
                file_root,
                files,
                requires,
                restored: Vec::new(),
                bands: p.restored.bands,
                joins: HashMap::new(),
                whole_once_final,
                bakes: Default::default(),
            },
        );
        for m in &p.messages {
            self.log(&p.job, Level::Warning, &format!("frame {number}: {m}"));
        }
        let how = if whole_once_final {
            " (its shaders bake files: each bucket is rendered whole once final, as `reyes render` renders it, and what it bakes is kept with its RESULT)"
        } else if bakes_files {
            " (its shaders bake files, from pieces kept out of occlusion culling: what it bakes is kept with each RESULT)"
        } else {
            ""
        };
        self.log(&p.job, Level::Info, &format!("frame {number} started: {total} buckets{how}"));
        self.emit_state(&p.job);
        // Watchers see the restored buckets as finished ones; later ones get them on subscribing.
        let with_pixels = self.pixel_watchers.load(std::sync::atomic::Ordering::Relaxed) > 0;
        for b in &p.restored.shown {
            let pixels = if with_pixels { b.pixels.clone() } else { Bytes::new() };
            self.emit(&p.job, pb::job_event::Event::Bucket(pb::BucketDone { pixels, ..b.clone() }));
        }
        if let Some(a) = self.active.get_mut(&task) {
            a.restored = p.restored.shown;
        }
        let now = self.now_ms();
        self.dispatch(now);
    }

    /// Marks a job failed (its frame could not be prepared or written).
    pub fn fail(&mut self, job: &str, err: &MasterError) {
        if self.preparing.as_ref().is_some_and(|(j, _)| j == job) {
            self.preparing = None;
        }
        self.drop_frames_of(job);
        self.writing.retain(|(j, _)| j != job);
        self.rates.remove(job);
        if self.jobs.get(job).is_some_and(|e| !e.rec.state.is_terminal()) {
            self.log(job, Level::Error, &err.to_string());
        }
        if let Some(e) = self.jobs.get_mut(job) {
            tracing::error!(job, error = %err, "job failed");
            e.rec.state = StoredState::Failed;
            e.rec.error = err.to_string();
            e.rec.ended_ms = unix_ms();
            e.scene = None;
            self.journal.forget_job(job);
        }
        self.persist(job);
        self.emit_state(job);
        self.driver.notify_one();
    }

    /// A finished frame to write, if any (it counts as being written until
    /// [`Manager::frame_written`] or [`Manager::fail`]).
    pub fn take_finished(&mut self) -> Option<FinishedFrame> {
        let f = self.finished.pop_front()?;
        self.writing.insert((f.job.clone(), f.frame));
        Some(f)
    }

    /// Logs what writing a frame warned about (a channel baked at two widths) in the job's log.
    pub fn frame_warnings(&mut self, job: &str, frame: u32, warnings: &[String]) {
        let number = self.jobs.get(job).and_then(|e| e.rec.plan.frames.get(frame as usize)).map_or(i64::from(frame) + 1, |f| i64::from(f.number));
        for w in warnings {
            self.log(job, Level::Warning, &format!("frame {number}: {w}"));
        }
    }

    /// Records a written frame; the job is done after its last frame.
    pub fn frame_written(&mut self, job: &str, frame: u32, cpu_start_ms: u64, outputs: Vec<String>) {
        self.writing.remove(&(job.to_string(), frame));
        // Another frame may be filed now.
        self.driver.notify_one();
        let Some(e) = self.jobs.get_mut(job) else { return };
        if e.rec.state != StoredState::Running {
            return;
        }
        e.rec.stats.master_cpu_ms += process_cpu_ms().saturating_sub(cpu_start_ms);
        let outputs_now = outputs.clone();
        for o in outputs {
            if !e.rec.outputs.contains(&o) {
                e.rec.outputs.push(o);
            }
        }
        e.rec.plan.written(frame, &outputs_now);
        let number = e.rec.plan.frames.get(frame as usize).map_or(i64::from(frame) + 1, |f| i64::from(f.number));
        // Frames side by side may end in any order: count them (old records: in order).
        e.rec.frames_done = if e.rec.plan.frames.is_empty() { frame + 1 } else { e.rec.plan.frames.iter().filter(|f| f.done).count() as u32 };
        let finished_job = e.rec.frames_done >= e.rec.frames;
        // The frame is on disk: its journal has served.
        self.journal.forget_frame(job, frame);
        self.disk_usage.insert(job.to_string(), lifecycle::dir_bytes(&self.cfg.data_dir.join("jobs").join(job)));
        let line = if outputs_now.is_empty() { format!("frame {number} done") } else { format!("frame {number} done: {}", outputs_now.join(", ")) };
        self.log(job, Level::Info, &line);
        let Some(e) = self.jobs.get_mut(job) else { return };
        if finished_job {
            e.rec.state = StoredState::Done;
            e.rec.ended_ms = unix_ms();
            e.scene = None;
            self.rates.remove(job);
            job_span(job).in_scope(|| tracing::info!(job, outputs = ?e.rec.outputs, "job done"));
        }
        self.persist(job);
        self.emit_state(job);
        self.driver.notify_one();
    }

    /// When [`Manager::expire`] may next have a lease to expire (ms on [`Manager::now_ms`]'s
    /// clock); `None` without live leases.
    pub fn next_expiry_ms(&self) -> Option<u64> {
        let joins = self.active.values().flat_map(|a| a.joins.values().map(|p| p.deadline_ms));
        self.active.values().filter_map(|a| a.sched.next_deadline_ms()).chain(joins).min()
    }

    /// Revokes leases whose worker went silent; their buckets are handed out again. Joins a
    /// worker was sent (JOIN) and did not answer within a lease's time to live are done here.
    pub fn expire(&mut self, now_ms: u64) {
        let overdue = self.take_joins(|p| p.deadline_ms <= now_ms);
        let mut any = !overdue.is_empty();
        self.join_on_master(overdue, "worker did not answer JOIN in time; the master joins the shared bucket", now_ms);
        let mut failed = Vec::new();
        for a in self.active.values_mut() {
            let task = a.task;
            let expired = a.sched.expire(now_ms);
            if expired.is_empty() {
                continue;
            }
            any = true;
            self.metrics.lease_expiries.inc_by(expired.len() as u64);
            self.metrics.reissued_buckets.inc_by(expired.len() as u64);
            for (lease, bucket, stalled) in expired {
                a.bakes.drop_lease(lease);
                let reason = if stalled {
                    tracing::warn!(task, lease = lease.0, %bucket, "lease made no progress (its worker is alive but not rendering it); bucket re-issued");
                    "made no progress on it"
                } else {
                    tracing::warn!(task, lease = lease.0, %bucket, "lease expired; bucket re-issued");
                    "went silent holding it"
                };
                if let Some((&w, s)) = self.workers.iter_mut().find(|(_, s)| s.leases.contains(&(task, lease))) {
                    s.take_back(task, lease);
                    failed.push((task, w, bucket, reason.to_string()));
                }
            }
        }
        if !any {
            return;
        }
        for (task, w, bucket, reason) in failed {
            // A frame whose job fails meanwhile is dropped: its other failures count no more.
            self.count_failure(task, w, bucket, reason);
        }
        self.dispatch(now_ms);
    }

    // ----- the workers' side ----------------------------------------------------------------

    /// A worker registers; refused when its build or protocol differs.
    pub fn register(&mut self, reg: &pb::Register, address: String, now_ms: u64) -> Result<(WorkerId, pb::Registered, Arc<Notify>), MasterError> {
        if reg.protocol_version != reyes_proto::PROTOCOL_VERSION || reg.build_version != reyes_proto::BUILD_VERSION {
            return Err(MasterError::BuildMismatch(format!(
                "worker {} runs build {} protocol {}, master runs build {} protocol {}",
                reg.name,
                reg.build_version,
                reg.protocol_version,
                reyes_proto::BUILD_VERSION,
                reyes_proto::PROTOCOL_VERSION
            )));
        }
        let tags = crate::placement::clean_tags(&reg.tags, "worker tag")?;
        let id = WorkerId(self.next_worker);
        self.next_worker += 1;
        let slots = reg.slots.clamp(1, 1024);
        let early = if self.cfg.early_start_mib > 0 { slots * MAX_EARLY_PER_SLOT } else { 0 };
        let max_leases = slots + self.cfg.prefetch + early;
        let notify = Arc::new(Notify::new());
        let desc = WorkerDesc { name: reg.name.clone(), cores: reg.cores, memory_bytes: reg.memory_bytes, slots, build_version: reg.build_version.clone(), address, tags };
        tracing::info!(worker = id.0, name = %desc.name, slots, max_leases, tags = ?desc.tags, "worker registered");
        // A job waiting for a worker with these tags may run now.
        self.driver.notify_one();
        self.workers.insert(
            id,
            WorkerSlot {
                desc,
                max_leases,
                pending_asks: 0,
                leases: BTreeSet::new(),
                inited_task: None,
                outbox: VecDeque::new(),
                notify: notify.clone(),
                buckets_done: 0,
                last_seen_ms: now_ms,
                draining: false,
                peak_rss_bytes: 0,
            },
        );
        let registered = pb::Registered { worker_id: id.0, heartbeat_interval_ms: (self.cfg.lease_ttl_ms / 4).clamp(50, 5000), max_leases };
        Ok((id, registered, notify))
    }

    /// Messages queued for a worker.
    pub fn take_outbox(&mut self, w: WorkerId) -> Vec<pb::MasterMessage> {
        self.workers.get_mut(&w).map(|s| s.outbox.drain(..).collect()).unwrap_or_default()
    }

    /// A worker's stream closed: every lease it held is revoked at once.
    pub fn disconnect(&mut self, w: WorkerId, now_ms: u64) {
        let Some(slot) = self.workers.remove(&w) else { return };
        let mut reissued = Vec::new();
        for a in self.active.values_mut() {
            // What its leases baked and staged will never be accepted.
            for &(_, lease) in slot.leases.iter().filter(|(t, _)| *t == a.task) {
                a.bakes.drop_lease(lease);
            }
            let lost = a.sched.revoke_worker(w);
            self.metrics.reissued_buckets.inc_by(lost.len() as u64);
            if !lost.is_empty() {
                tracing::warn!(worker = w.0, name = %slot.desc.name, task = a.task, reissued = ?lost, "worker lost; its buckets are re-issued");
            }
            reissued.extend(lost.into_iter().map(|b| (a.task, b)));
        }
        tracing::info!(worker = w.0, name = %slot.desc.name, "worker left");
        self.join_abandoned(w, now_ms);
        // Counted against the buckets (a bucket that kills every worker must end), not the
        // worker, which is gone anyway.
        for (task, bucket) in reissued {
            self.record_failure(task, w, &slot.desc.name, bucket, "was lost holding it".to_string());
        }
        let tasks: Vec<u64> = self.active.keys().copied().collect();
        for task in tasks {
            self.all_workers_blocklisted(task);
        }
        self.dispatch(now_ms);
    }

    fn touch(&mut self, w: WorkerId, now_ms: u64) {
        if let Some(s) = self.workers.get_mut(&w) {
            s.last_seen_ms = now_ms;
        }
        for a in self.active.values_mut() {
            a.sched.heartbeat(w, now_ms);
        }
    }

    /// Applies one message from a worker. `pixels` is the decoded RESULT payload (decoded by the
    /// caller outside the lock).
    pub fn on_message(&mut self, w: WorkerId, m: pb::worker_message::Msg, pixels: Option<EncodedRegion>, now_ms: u64) {
        use pb::worker_message::Msg;
        self.touch(w, now_ms);
        // Heartbeats only say the worker is alive; these say it is getting on with a bucket.
        let progress = match &m {
            Msg::AskPrims(x) => x.lease.as_ref(),
            Msg::Junk(x) => x.lease.as_ref(),
            Msg::Started(x) => x.lease.as_ref(),
            Msg::Forwarded(x) => x.lease.as_ref(),
            Msg::Baked(x) => x.lease.as_ref(),
            _ => None,
        };
        if let Some(l) = progress
            && let Some(a) = self.active.get_mut(&l.task)
            && a.sched.lease_info(LeaseId(l.lease)).is_some_and(|(_, holder)| holder == w)
        {
            a.sched.progress(LeaseId(l.lease), now_ms);
        }
        match m {
            Msg::Register(_) => tracing::warn!(worker = w.0, "second Register ignored"),
            Msg::Heartbeat(h) => {
                let Some(s) = self.workers.get_mut(&w) else { return };
                s.peak_rss_bytes = s.peak_rss_bytes.max(h.peak_rss_bytes);
                // A worker also sends one when a slot goes idle: it may take a stuck bucket.
                if h.busy_slots < s.desc.slots {
                    self.dispatch(now_ms);
                }
            }
            Msg::Started(st) => {
                let l = st.lease.unwrap_or_default();
                if !self.live_lease(w, &l) {
                    self.fenced(w, &l, "started");
                } else if let Some(a) = self.active.get_mut(&l.task) {
                    a.started.insert(LeaseId(l.lease));
                }
            }
            Msg::Drain(_) => {
                if let Some(s) = self.workers.get_mut(&w) {
                    s.draining = true;
                    s.pending_asks = 0;
                }
                self.give_back_early_leases(w, now_ms);
            }
            Msg::AskBucket(_) => {
                if let Some(s) = self.workers.get_mut(&w)
                    && !s.draining
                {
                    if s.pending_asks + (s.leases.len() as u32) < s.max_leases {
                        s.pending_asks += 1;
                    } else {
                        tracing::debug!(worker = w.0, "AskBucket beyond the worker's credit ignored");
                    }
                }
                self.dispatch(now_ms);
            }
            Msg::AskPrims(ask) => self.ask_prims(w, ask.lease.unwrap_or_default()),
            Msg::Junk(junk) => self.junk(w, junk),
            Msg::Result(res) => self.result(w, res, pixels, now_ms),
            Msg::Joined(j) => self.joined(w, j, pixels, now_ms),
            Msg::Forwarded(f) => self.forwarded(w, f, now_ms),
            Msg::Baked(b) => {
                let decoded = postcard::from_bytes::<reyes_core::pointcloud::Baked>(&b.data).map_err(|e| e.to_string());
                self.baked(w, b.lease.unwrap_or_default(), decoded, now_ms);
            }
            Msg::Failed(f) => {
                let l = f.lease.unwrap_or_default();
                if !self.live_lease(w, &l) {
                    self.fenced(w, &l, "failed");
                    return;
                }
                let reason = if f.reason.is_empty() { "failed (no reason given)".to_string() } else { truncate(&f.reason, 2000) };
                self.lease_failed(w, l.task, LeaseId(l.lease), reason, now_ms);
            }
        }
    }

    /// BAKED (decoded by the service, outside the lock): a piece of what a lease's shaders baked,
    /// staged until its RESULT is accepted. Batches that do not decode or hold ragged points
    /// fail the lease, as undecodable pixels do; a file name that would leave the job's folder
    /// fails the job, naming it and the shaders that bake.
    pub fn baked(&mut self, w: WorkerId, l: pb::LeaseRef, decoded: Result<reyes_core::pointcloud::Baked, String>, now_ms: u64) {
        self.touch(w, now_ms);
        if !self.live_lease(w, &l) {
            self.fenced(w, &l, "baked");
            return;
        }
        let Some(a) = self.active.get_mut(&l.task) else { return };
        let baked = match decoded.and_then(|b| b.check().map(|()| b).map_err(|e| e.to_string())) {
            Ok(b) => b,
            Err(why) => {
                tracing::warn!(worker = w.0, lease = l.lease, why, "undecodable baked points; lease revoked");
                self.lease_failed(w, l.task, LeaseId(l.lease), format!("sent baked points that do not decode: {why}"), now_ms);
                return;
            }
        };
        if let Err(e) = baked.files().into_iter().try_for_each(|name| crate::bakes::check_name(name, &a.setup)) {
            let job = a.job.clone();
            self.fail(&job, &e);
            return;
        }
        a.bakes.stage(LeaseId(l.lease), baked);
    }

    /// The worker sent JUNK that does not decode (checked by the service before it reaches
    /// here): the lease's staged junk is dropped and its bucket re-issued, as for any failure.
    pub fn junk_undecodable(&mut self, w: WorkerId, lease: pb::LeaseRef, reason: &str, now_ms: u64) {
        self.touch(w, now_ms);
        if !self.live_lease(w, &lease) {
            self.fenced(w, &lease, "junk");
            return;
        }
        tracing::warn!(worker = w.0, lease = lease.lease, reason, "undecodable junk; lease revoked, its junk discarded");
        self.lease_failed(w, lease.task, LeaseId(lease.lease), format!("sent undecodable junk: {reason}"), now_ms);
    }

    /// A live lease failed on its worker: revoke it (dropping its staged junk), re-issue the
    /// bucket, count the failure. The worker is told to drop the bucket.
    fn lease_failed(&mut self, w: WorkerId, task: u64, lease: LeaseId, reason: String, now_ms: u64) {
        let Some(a) = self.active.get_mut(&task) else { return };
        let Ok(bucket) = a.sched.revoke(lease) else { return };
        self.metrics.reissued_buckets.inc();
        a.sent.remove(&lease);
        a.bakes.drop_lease(lease);
        a.started.remove(&lease);
        if let Some(s) = self.workers.get_mut(&w) {
            s.take_back(task, lease);
        }
        tracing::warn!(worker = w.0, %bucket, lease = lease.0, reason = %reason, "bucket failed; re-issued");
        // Even when the job fails of it, other frames may use the credit.
        self.count_failure(task, w, bucket, reason);
        self.dispatch(now_ms);
    }

    /// Records a failure of `bucket` of frame `task` on connected worker `w`. Returns false when
    /// the frame (and its job) failed because of it.
    fn count_failure(&mut self, task: u64, w: WorkerId, bucket: BucketId, reason: String) -> bool {
        let name = self.workers.get(&w).map(|s| s.desc.name.clone()).unwrap_or_default();
        self.record_failure(task, w, &name, bucket, reason) && !self.all_workers_blocklisted(task)
    }

    /// Records a failure in the ledger of frame `task`'s job; fails the job when the bucket has
    /// failed on too many workers. Returns false when it did.
    fn record_failure(&mut self, task: u64, w: WorkerId, name: &str, bucket: BucketId, reason: String) -> bool {
        let Some(a) = self.active.get(&task) else { return true };
        let (job, frame) = (a.job.clone(), a.frame);
        self.log(&job, Level::Warning, &format!("bucket {bucket} failed on worker {name}: it {reason}; re-issued"));
        let out = self.failures.entry(job.clone()).or_default().record(self.cfg.failure_limits, frame, bucket, w, name, reason);
        if out.newly_blocklisted {
            job_span(&job).in_scope(|| tracing::warn!(job = %job, worker = w.0, name, "worker blocklisted for the job: it failed too many of its buckets"));
            self.log(&job, Level::Warning, &format!("worker {name} blocklisted for the job: it failed too many of its buckets"));
        }
        match out.frame_fails {
            Some(message) => {
                self.fail(&job, &MasterError::FrameFailed(message));
                false
            }
            None => true,
        }
    }

    /// When every connected worker is blocklisted for the job of frame `task`, the job fails
    /// (with every failure) rather than wait, and the queue moves on. Returns true when it did.
    fn all_workers_blocklisted(&mut self, task: u64) -> bool {
        let Some(a) = self.active.get(&task) else { return false };
        let job = a.job.clone();
        let Some(f) = self.failures.get(&job) else { return false };
        if self.workers.is_empty() || !self.workers.keys().all(|w| f.is_blocklisted(*w)) {
            return false;
        }
        let message = format!("every connected worker is blocklisted for the job: {}", f.summary());
        self.fail(&job, &MasterError::FrameFailed(message));
        true
    }

    /// A draining worker takes no new bucket, so the buckets it started early would wait for
    /// their neighbours forever if it were the last worker (and keep a drain from ending): take
    /// them back, to start again elsewhere. It keeps its final buckets and finishes them.
    fn give_back_early_leases(&mut self, w: WorkerId, now_ms: u64) {
        let Some(s) = self.workers.get_mut(&w) else { return };
        for a in self.active.values_mut() {
            let early: Vec<LeaseId> = s.leases.iter().filter(|(t, l)| *t == a.task && !a.sched.is_final(*l)).map(|(_, l)| *l).collect();
            for lease in early {
                if let Ok(bucket) = a.sched.revoke(lease) {
                    a.sent.remove(&lease);
                    tracing::info!(worker = w.0, %bucket, lease = lease.0, "draining worker gives back a bucket it started early");
                    s.take_back(a.task, lease);
                }
            }
        }
        self.dispatch(now_ms);
    }

    fn live_lease(&self, w: WorkerId, l: &pb::LeaseRef) -> bool {
        self.active.contains_key(&l.task) && self.workers.get(&w).is_some_and(|s| s.leases.contains(&(l.task, LeaseId(l.lease))))
    }

    fn fenced(&mut self, w: WorkerId, l: &pb::LeaseRef, what: &str) {
        tracing::debug!(worker = w.0, task = l.task, lease = l.lease, what, "message under a dead lease refused");
        if let Some(job) = self.task_jobs.get(&l.task).cloned()
            && let Some(e) = self.jobs.get_mut(&job)
        {
            e.rec.stats.fenced += 1;
        }
    }

    fn ask_prims(&mut self, w: WorkerId, l: pb::LeaseRef) {
        if !self.live_lease(w, &l) {
            self.fenced(w, &l, "ask_prims");
            // Tell the worker, or it would wait for this bucket's EOB forever.
            self.push(w, msg(pb::master_message::Msg::Revoke(pb::Revoke { lease: Some(l) })));
            return;
        }
        self.send_work(w, l);
    }

    /// Sends a lease's work not sent yet, then EOB (`more` while the bucket is not final).
    fn send_work(&mut self, w: WorkerId, l: pb::LeaseRef) {
        let Some(a) = self.active.get_mut(&l.task) else { return };
        let lease = LeaseId(l.lease);
        let last = a.sched.is_final(lease);
        // A band of a shared bucket other than part 0 sends no junk: it needs only the items
        // that can change its rows (the others it would cull unrendered).
        let band = match (a.sched.part_of(lease), a.sched.lease_info(lease)) {
            (Some(part), Some((bucket, _))) if !part.sends_junk() => Some(a.setup.part_rows(bucket, part)),
            _ => None,
        };
        let Ok(all) = a.sched.inbox(lease) else { return };
        let from = a.sent.get(&lease).copied().unwrap_or(0).min(all.len());
        let items = &all[from..];
        a.sent.insert(lease, all.len());
        let mut batches = Vec::new();
        let mut batch: Vec<Bytes> = Vec::new();
        let mut batch_bytes = 0usize;
        let (mut sent, mut bytes) = (0u64, 0u64);
        for it in items.iter().filter(|it| band.is_none_or(|rows| it.reaches_band(rows))) {
            let len = it.bytes.len();
            if !batch.is_empty() && batch_bytes + len > reyes_proto::BATCH_BYTES {
                batches.push(std::mem::take(&mut batch));
                batch_bytes = 0;
            }
            batch_bytes += len;
            sent += 1;
            bytes += len as u64;
            batch.push(it.bytes.clone());
        }
        if !batch.is_empty() {
            batches.push(batch);
        }
        let job = a.job.clone();
        if let Some(e) = self.jobs.get_mut(&job) {
            e.rec.stats.prims_sent += sent;
            e.rec.stats.prims_bytes += bytes;
        }
        for items in batches {
            self.push(w, msg(pb::master_message::Msg::Prims(pb::Prims { lease: Some(l), items })));
        }
        self.push(w, msg(pb::master_message::Msg::Eob(pb::Eob { lease: Some(l), more: !last })));
    }

    fn junk(&mut self, w: WorkerId, junk: pb::Junk) {
        let l = junk.lease.unwrap_or_default();
        if !self.live_lease(w, &l) {
            self.fenced(w, &l, "junk");
            return;
        }
        let Some(a) = self.active.get_mut(&l.task) else { return };
        let (mut prims, mut grids, mut micropolygons, mut bytes) = (0u64, 0u64, 0u64, 0u64);
        for it in junk.items {
            bytes += it.item.len() as u64;
            match pb::ItemKind::try_from(it.kind) {
                Ok(pb::ItemKind::Grid) => {
                    grids += 1;
                    micropolygons += u64::from(it.micropolygons);
                }
                _ => prims += 1,
            }
            let reach = it.reaches.then_some((it.reach_top, it.reach_bottom));
            if let Err(e) = a.sched.stage(LeaseId(l.lease), BucketId::new(it.i, it.j), Item { bytes: it.item, reach }) {
                tracing::warn!(worker = w.0, error = %e, "junk item refused");
            }
        }
        let job = a.job.clone();
        if let Some(e) = self.jobs.get_mut(&job) {
            e.rec.stats.junk_prims += prims;
            e.rec.stats.junk_grids += grids;
            e.rec.stats.junk_micropolygons += micropolygons;
            e.rec.stats.junk_bytes += bytes;
            self.metrics.junk_bytes.inc_by(bytes);
        }
    }

    /// FORWARDED: commits a final bucket's junk before its RESULT, so that its neighbours can
    /// start while it samples and filters.
    fn forwarded(&mut self, w: WorkerId, f: pb::Forwarded, now_ms: u64) {
        let l = f.lease.unwrap_or_default();
        if !self.live_lease(w, &l) {
            self.fenced(w, &l, "forwarded");
            return;
        }
        let Some(a) = self.active.get_mut(&l.task) else { return };
        let to_journal = unsettled_junk(&a.sched, LeaseId(l.lease));
        let c = match a.sched.forward(LeaseId(l.lease)) {
            Ok(c) => c,
            Err(e) => {
                tracing::warn!(worker = w.0, error = %e, "FORWARDED refused");
                return;
            }
        };
        tracing::debug!(worker = w.0, bucket = %c.bucket, lease = l.lease, committed = c.committed, "junk forwarded");
        if let Some(junk) = to_journal {
            self.journal.settled(&a.job, a.frame, c.bucket, junk);
        }
        self.send_updates(l.task, &c, now_ms);
        self.dispatch(now_ms);
    }

    /// Sends early-started buckets that got junk or became final what is new (to holders that
    /// have asked for their work; the others get it all when they ask).
    fn send_updates(&mut self, task: u64, c: &Completion, now_ms: u64) {
        let Some(a) = self.active.get_mut(&task) else { return };
        // A bucket that just became final starts its progress clock now (parked, it waited).
        for lease in &c.finalized {
            a.sched.progress(*lease, now_ms);
        }
        let task = a.task;
        let mut updates: Vec<(WorkerId, pb::LeaseRef)> = Vec::new();
        for lease in c.grown.iter().chain(&c.finalized) {
            if a.sent.contains_key(lease)
                && let Some((_, holder)) = a.sched.lease_info(*lease)
                && !updates.iter().any(|(_, r)| r.lease == lease.0)
            {
                updates.push((holder, pb::LeaseRef { task, lease: lease.0 }));
            }
        }
        for (holder, lease) in updates {
            self.send_work(holder, lease);
        }
    }

    fn result(&mut self, w: WorkerId, res: pb::Result, pixels: Option<EncodedRegion>, now_ms: u64) {
        let l = res.lease.unwrap_or_default();
        if !self.live_lease(w, &l) {
            self.fenced(w, &l, "result");
            return;
        }
        // The pixels must be the bucket's rectangle encoded for this frame's displays; anything
        // else is a broken worker: its lease is revoked and the bucket re-issued.
        let part = self.active.get(&l.task).and_then(|a| a.sched.part_of(LeaseId(l.lease))).unwrap_or(Part::WHOLE);
        // The last band of a shared bucket, sent every other band (BAND), sends the bucket
        // joined: the whole bucket's pixels, once every other band is in.
        let joined_by_worker = !part.is_whole()
            && matches!((&pixels, self.active.get(&l.task)), (Some(region), Some(a)) if a.sched.lease_info(LeaseId(l.lease)).is_some_and(|(bucket, _)| a.bands.get(&bucket).map_or(0, Vec::len) + 1 == usize::from(part.of) && a.assembly.check_encoded(&a.setup, bucket, region).is_ok()));
        let problem = match (&pixels, self.active.get(&l.task)) {
            (None, _) => Some("RESULT without decodable pixels".to_string()),
            (Some(region), Some(a)) => match a.sched.lease_info(LeaseId(l.lease)) {
                Some((bucket, _)) if part.is_whole() => a.assembly.check_encoded(&a.setup, bucket, region).err().map(|e| format!("RESULT pixels do not fit: {e}")),
                // Its fit was checked in `joined_by_worker`.
                Some(_) if joined_by_worker => None,
                Some((bucket, _)) => {
                    a.assembly.check_band(&a.setup, bucket, part, region).err().map(|e| format!("RESULT pixels do not fit band {} of {}: {e}", part.index, part.of))
                }
                None => None,
            },
            (Some(_), None) => None,
        };
        if let Some(problem) = problem {
            self.lease_failed(w, l.task, LeaseId(l.lease), problem, now_ms);
            return;
        }
        let Some(pixels) = pixels else { return };
        let Some(a) = self.active.get_mut(&l.task) else { return };
        let to_journal = unsettled_junk(&a.sched, LeaseId(l.lease));
        let done = match a.sched.complete(LeaseId(l.lease)) {
            Ok(c) => c,
            Err(e) => {
                tracing::warn!(worker = w.0, error = %e, "RESULT refused");
                return;
            }
        };
        a.sent.remove(&LeaseId(l.lease));
        a.started.remove(&LeaseId(l.lease));
        // Its bakes count from now on (a band's too: each band shades what reaches its rows).
        a.bakes.accept(LeaseId(l.lease));
        if let Some(junk) = to_journal {
            self.journal.settled(&a.job, a.frame, done.bucket, junk);
        }
        let mut res = res;
        let pixels = if part.is_whole() {
            pixels
        } else if joined_by_worker {
            // Every other band was in (checked above), so this completed the bucket.
            a.bands.remove(&done.bucket);
            if let Some(e) = self.jobs.get_mut(&a.job) {
                e.rec.stats.buckets_joined_on_workers += 1;
            }
            pixels
        } else {
            // A band of a shared bucket: kept until the bucket's last band is in, then joined
            // into what a whole bucket's RESULT carries.
            let bands = a.bands.entry(done.bucket).or_default();
            bands.push((pixels, res.pixels.clone()));
            let bands_in = bands.len();
            // A tiled TIFF's tile is LZW-compressed when its bands are joined, most of a join's
            // cost: once all bands but one are in and that one is being rendered, its holder is
            // sent the others (BAND, under its own lease) and joins the bucket itself when its
            // band is done; should they reach it too late, it is sent them all to join (JOIN).
            // (A last band not leased yet is sent them with its BUCKET, in `dispatch`.)
            if bands_in + 1 == usize::from(part.of)
                && let [(last, _, holder)] = a.sched.part_leases(done.bucket)[..]
                && let Some(slot) = self.workers.get_mut(&holder)
            {
                for m in bands_for_last(a, done.bucket, part, last) {
                    slot.send(m);
                }
            }
            if !done.bucket_done {
                // Journaled so that a restart renders only the bands not in (the bucket's own
                // record supersedes it once joined): one append, like a bucket's pixels.
                self.journal.band(&a.job, a.frame, done.bucket, part, res.pixels.clone());
                if let Some(s) = self.workers.get_mut(&w) {
                    s.leases.remove(&(l.task, LeaseId(l.lease)));
                    s.peak_rss_bytes = s.peak_rss_bytes.max(res.peak_rss_bytes);
                }
                if let Some(e) = self.jobs.get_mut(&a.job) {
                    e.rec.stats.render_ms += res.render_ms;
                }
                tracing::debug!(worker = w.0, bucket = %done.bucket, part = part.index, parts = part.of, "band of a shared bucket in");
                self.send_updates(l.task, &done, now_ms);
                self.dispatch(now_ms);
                return;
            }
            let (bands, encoded): (Vec<_>, Vec<_>) = a.bands.remove(&done.bucket).unwrap_or_default().into_iter().unzip();
            // A tiled TIFF's tile: the worker that sent the last band (connected, and just done)
            // joins and compresses it (JOIN), as it would have had the BANDs reached it first.
            // The last band is journaled like the others, so that a restart before JOINED joins
            // them from the journal (`journal::resume_frame`).
            if tiled(&a.setup)
                && let Some(slot) = self.workers.get_mut(&w)
            {
                self.journal.band(&a.job, a.frame, done.bucket, part, res.pixels.clone());
                slot.leases.remove(&(l.task, LeaseId(l.lease)));
                slot.peak_rss_bytes = slot.peak_rss_bytes.max(res.peak_rss_bytes);
                slot.send(msg(pb::master_message::Msg::Join(pb::Join { task: l.task, i: done.bucket.i, j: done.bucket.j, bands: encoded })));
                tracing::debug!(worker = w.0, bucket = %done.bucket, "bands of a shared bucket sent to join");
                let worker_name = slot.desc.name.clone();
                a.joins.insert(done.bucket, PendingJoin { worker: w, worker_name, lease: LeaseId(l.lease), res, bands, deadline_ms: now_ms.saturating_add(self.cfg.lease_ttl_ms) });
                self.send_updates(l.task, &done, now_ms);
                self.dispatch(now_ms);
                return;
            }
            let Some(joined) = join_here(&a.setup, done.bucket, &bands, &mut res) else { return };
            joined
        };
        self.bucket_in((w, ""), l.task, LeaseId(l.lease), done.bucket, pixels, res, Some(&done), now_ms);
    }

    /// JOINED: a worker's join of a shared bucket's bands (JOIN). Pixels that do not fit the
    /// bucket, an error, or no such pending join: the master joins the bands itself.
    fn joined(&mut self, w: WorkerId, j: pb::Joined, pixels: Option<EncodedRegion>, now_ms: u64) {
        let bucket = BucketId::new(j.i, j.j);
        let Some(a) = self.active.get_mut(&j.task) else { return };
        if a.joins.get(&bucket).is_none_or(|p| p.worker != w) {
            tracing::warn!(worker = w.0, task = j.task, bucket = %bucket, "JOINED for no join pending on this worker ignored");
            return;
        }
        let Some(mut p) = a.joins.remove(&bucket) else { return };
        let fit = match pixels {
            _ if !j.error.is_empty() => Err(truncate(&j.error, 2000)),
            None => Err("JOINED without decodable pixels".to_string()),
            Some(region) => a.assembly.check_encoded(&a.setup, bucket, &region).map(|()| region).map_err(|e| format!("JOINED pixels do not fit: {e}")),
        };
        let pixels = match fit {
            Ok(region) => {
                p.res.pixels = j.pixels;
                if let Some(e) = self.jobs.get_mut(&a.job) {
                    e.rec.stats.buckets_joined_on_workers += 1;
                }
                region
            }
            Err(why) => {
                tracing::warn!(worker = w.0, bucket = %bucket, why, "the worker did not join a shared bucket; the master joins it");
                let Some(joined) = join_here(&a.setup, bucket, &p.bands, &mut p.res) else { return };
                joined
            }
        };
        self.bucket_in((p.worker, &p.worker_name), j.task, p.lease, bucket, pixels, p.res, None, now_ms);
    }

    /// The joins pending on a worker that left: the master joins their bands itself.
    fn join_abandoned(&mut self, w: WorkerId, now_ms: u64) {
        let abandoned = self.take_joins(|p| p.worker == w);
        self.join_on_master(abandoned, "worker left before joining a shared bucket; the master joins it", now_ms);
    }

    /// Removes the pending joins `which` selects, as (task, bucket, join).
    fn take_joins(&mut self, which: impl Fn(&PendingJoin) -> bool) -> Vec<(u64, BucketId, PendingJoin)> {
        let mut taken = Vec::new();
        for a in self.active.values_mut() {
            let buckets: Vec<BucketId> = a.joins.iter().filter(|(_, p)| which(p)).map(|(b, _)| *b).collect();
            taken.extend(buckets.into_iter().filter_map(|b| a.joins.remove(&b).map(|p| (a.task, b, p))));
        }
        taken
    }

    /// Joins taken from their workers, done here.
    fn join_on_master(&mut self, joins: Vec<(u64, BucketId, PendingJoin)>, why: &str, now_ms: u64) {
        for (task, bucket, mut p) in joins {
            let Some(a) = self.active.get(&task) else { continue };
            tracing::warn!(worker = p.worker.0, bucket = %bucket, "{why}");
            let Some(joined) = join_here(&a.setup, bucket, &p.bands, &mut p.res) else { continue };
            self.bucket_in((p.worker, &p.worker_name), task, p.lease, bucket, joined, p.res, None, now_ms);
        }
    }

    /// A bucket's pixels are in (a whole bucket's RESULT, or a shared bucket joined): journals
    /// and places them, counts them, tells watchers, and finishes the frame when it was the last.
    /// `(w, name)`: the worker credited, and the name to credit if it has left meanwhile.
    #[allow(clippy::too_many_arguments)]
    fn bucket_in(
        &mut self,
        (w, gone_name): (WorkerId, &str),
        task: u64,
        lease: LeaseId,
        bucket: BucketId,
        pixels: EncodedRegion,
        res: pb::Result,
        done: Option<&Completion>,
        now_ms: u64,
    ) {
        let Some(a) = self.active.get_mut(&task) else { return };
        self.journal.done(&a.job, a.frame, bucket, res.pixels.clone());
        if let Err(e) = a.assembly.add_encoded(&pixels) {
            // Checked above, so this cannot happen; the frame would miss a bucket, so say so.
            tracing::error!(worker = w.0, error = %e, "RESULT pixels could not be placed");
        }
        let (job, frame, st) = (a.job.clone(), a.frame, a.sched.stats());
        let finished = a.sched.is_finished() && a.joins.is_empty();
        let (name, rss) = match self.workers.get_mut(&w) {
            Some(s) => {
                s.leases.remove(&(task, lease));
                s.buckets_done += 1;
                s.peak_rss_bytes = s.peak_rss_bytes.max(res.peak_rss_bytes);
                (s.desc.name.clone(), s.peak_rss_bytes)
            }
            None => (gone_name.to_string(), 0),
        };
        let render_stats: Option<reyes_core::render::RenderStats> = postcard::from_bytes(&res.stats).ok();
        let mut progress = None;
        // What is left of the job: its frames being rendered, and the frames not begun, guessed
        // to have as many buckets as this one.
        let left_in_flight: u64 = self.active.values().filter(|f| f.job == job).map(|f| f.sched.stats()).map(|s| u64::from(s.total - s.done)).sum();
        let in_flight = self.in_flight(&job).len() as u32;
        if let Some(e) = self.jobs.get_mut(&job) {
            let s = &mut e.rec.stats;
            *s.buckets_per_worker.entry(name.clone()).or_insert(0) += 1;
            s.buckets_done += 1;
            s.render_ms += res.render_ms;
            self.metrics.bucket_seconds.observe(res.render_ms as f64 / 1000.0);
            s.worker_peak_rss_bytes = s.worker_peak_rss_bytes.max(rss);
            if let Some(rs) = render_stats {
                s.micropolygons += rs.micropolygons;
            }
            let remaining = left_in_flight + u64::from(e.rec.frames.saturating_sub(e.rec.frames_done + in_flight)) * u64::from(st.total);
            let rate = self.rates.entry(job.clone()).or_default();
            rate.record(&job, now_ms);
            progress = Some(pb::Progress { frame, buckets_done: st.done, buckets_total: st.total, rate: rate.per_second(), eta_ms: rate.eta_ms(remaining) });
        }
        self.emit(
            &job,
            pb::job_event::Event::Bucket(pb::BucketDone {
                frame,
                i: bucket.i,
                j: bucket.j,
                x0: pixels.x0,
                y0: pixels.y0,
                width: pixels.width,
                height: pixels.height,
                pixels: if self.pixel_watchers.load(std::sync::atomic::Ordering::Relaxed) > 0 { res.pixels } else { Bytes::new() },
                worker: name,
            }),
        );
        if let Some(p) = progress {
            self.emit(&job, pb::job_event::Event::Progress(p));
        }
        if let Some(done) = done {
            self.send_updates(task, done, now_ms);
        }
        if finished && let Some(mut a) = self.active.remove(&task) {
            // CPU time is counted in frame_written, once the images are written.
            self.fold_sched_stats(&a.job, &a.sched, None);
            job_span(&a.job).in_scope(|| tracing::info!(job = %a.job, frame = a.frame, baked = ?a.bakes.files(), baked_floats = a.bakes.kept_floats(), "frame complete"));
            let out_dir = self.job_dir(&a.job).join("out");
            self.finished.push_back(FinishedFrame {
                job: a.job,
                frame: a.frame,
                setup: a.setup,
                assembly: a.assembly,
                cpu_start_ms: a.cpu_start_ms,
                bakes: a.bakes.take(),
                out_dir,
            });
            self.driver.notify_one();
        }
        // The freed credit may go to another frame.
        self.dispatch(now_ms);
    }

    /// Hands ready buckets to workers with credit, the least busy first; when none is ready, a
    /// final bucket stuck behind its busy holder to a worker with a free slot (work stealing);
    /// else waiting buckets to workers with room to start them early.
    ///
    /// A worker takes ready buckets while its leases that are *not* parked (started early and
    /// not final) stay within its slots plus prefetch, so parked buckets never keep it from the
    /// ready bucket they may be waiting for; it steals while those leases leave a slot free; and
    /// it takes waiting buckets while its parked ones stay within the frame's early-start room.
    fn dispatch(&mut self, now_ms: u64) {
        if self.active.is_empty() {
            return;
        }
        // Frames in the order their buckets go out: the job's priority, then submission, then
        // the frame's position; a later job's frame takes only workers the earlier ones leave idle.
        let order: Vec<(FrameRank, u64)> = self
            .active
            .values()
            .map(|a| (self.jobs.get(&a.job).map_or((std::cmp::Reverse(0), u64::MAX, a.frame), |e| (std::cmp::Reverse(e.rec.priority), e.rec.seq, a.frame)), a.task))
            .collect();
        // Sharing the tail: once fewer buckets than the farm's slots are left, the last ones are
        // cut into bands, so that the slots the frame's end would leave idle render parts of them.
        // Frames side by side: a frame's tail is judged against the slots the frames before it
        // in the order (their buckets go out first) leave over, not against all of them.
        let slots: u32 = self.workers.values().filter(|s| !s.draining).map(|s| s.desc.slots.max(1)).sum();
        let mut by_rank = order.clone();
        by_rank.sort_unstable();
        let mut left_over = slots;
        for &(_, task) in &by_rank {
            let Some(a) = self.active.get_mut(&task) else { continue };
            let parts = if a.whole_once_final { 1 } else { bands_for(&a.setup, self.cfg.share_parts) };
            a.sched.set_sharing(left_over, parts);
            left_over = left_over.saturating_sub(a.sched.unleased());
        }
        loop {
            // Least busy first: a ready bucket goes to a worker that can start it now rather
            // than queue behind what a busy worker is rendering (ready buckets are on the chain
            // the frame waits for). Parked buckets do not keep a slot busy, so they count only to
            // break ties.
            let active = &self.active;
            let mut candidates: Vec<(u64, usize, WorkerId, u32, u32)> = self
                .workers
                .iter()
                .filter(|(_, s)| s.pending_asks > 0 && !s.draining)
                .map(|(w, s)| {
                    let slots = s.desc.slots.max(1);
                    let parked = s.leases.iter().filter(|(t, l)| active.get(t).is_some_and(|a| !a.sched.is_final(*l))).count() as u32;
                    let others = s.leases.len() as u32 - parked;
                    (u64::from(others) * 1024 / u64::from(slots), s.leases.len(), *w, slots, parked)
                })
                .collect();
            candidates.sort_unstable();
            let mut granted = None;
            // Found once per grant and frame, when a candidate first needs it: O(leases), not per
            // worker.
            let mut stuck: HashMap<u64, Vec<StuckLease>> = HashMap::new();
            'workers: for (_, leases, w, slots, parked) in candidates {
                let others = leases as u32 - parked;
                // Among a job's frames, the one the worker has the INIT of comes first (no new
                // INIT); jobs stay in their order.
                let current = self.workers.get(&w).and_then(|s| s.inited_task);
                let mut frames: Vec<(FrameRank, bool, u64)> = order.iter().map(|&(rank, t)| (rank, Some(t) != current, t)).collect();
                frames.sort_unstable_by_key(|&((p, seq, frame), other, _)| (p, seq, other, frame));
                let frames: Vec<u64> = frames.into_iter().map(|(_, _, t)| t).collect();
                let eligible = |a: &ActiveFrame| {
                    let tags = self.workers.get(&w).map_or(&[][..], |s| s.desc.tags.as_slice());
                    !self.failures.get(&a.job).is_some_and(|f| f.is_blocklisted(w)) && meets(tags, &a.requires)
                };
                // A ready bucket of any frame, then a stuck one to steal, then one to start early.
                for pass in 0..3 {
                    for &task in &frames {
                        let Some(a) = self.active.get(&task) else { continue };
                        if !eligible(a) {
                            continue;
                        }
                        let failures = self.failures.get(&a.job);
                        let mut stolen_from = None;
                        let lease = match pass {
                            0 if others < slots + self.cfg.prefetch => {
                                // A bucket that failed on this worker goes to another one, when another may take it.
                                let workers = &self.workers;
                                let frame = a.frame;
                                let avoid = |b: BucketId| {
                                    failures.is_some_and(|f| f.failed_on(frame, b, w) && workers.keys().any(|&o| o != w && !f.is_blocklisted(o) && !f.failed_on(frame, b, o)))
                                };
                                let any_failed = failures.is_some_and(|f| f.any_in_frame(frame));
                                // A shared bucket's band only to a worker with a free slot: queued
                                // behind other work it would hold up its bucket.
                                let take_parts = others < slots;
                                let Some(a) = self.active.get_mut(&task) else { continue };
                                if any_failed { a.sched.lease_for(w, now_ms, avoid, take_parts) } else { a.sched.lease_for(w, now_ms, |_| false, take_parts) }
                            }
                            1 if others < slots => {
                                let victims = stuck.entry(task).or_insert_with(|| stuck_leases(&self.active, task, &self.workers));
                                let Some(&(_, victim, old)) = victims.iter().find(|(_, holder, _)| *holder != w) else { continue };
                                let Some(a) = self.active.get_mut(&task) else { continue };
                                match a.sched.steal(old, w, now_ms) {
                                    Ok(l) => {
                                        stolen_from = Some((victim, old));
                                        Some(l)
                                    }
                                    Err(_) => None,
                                }
                            }
                            2 if parked < a.early_per_slot * slots => self.active.get_mut(&task).and_then(|a| a.sched.lease_early(w, now_ms)),
                            _ => None,
                        };
                        if let Some(l) = lease {
                            granted = Some((w, task, l, stolen_from));
                            break 'workers;
                        }
                    }
                }
            }
            let Some((w, task, lease, stolen_from)) = granted else { break };
            let Some(a) = self.active.get_mut(&task) else { break };
            if let Some((victim, old)) = stolen_from {
                // The old holder drops the bucket (and whatever it kept of an early part); the
                // scheduler fences anything it still sends.
                a.sent.remove(&old);
                a.bakes.drop_lease(old);
                tracing::debug!(from = victim.0, to = w.0, bucket = %lease.bucket, old = old.0, lease = lease.id.0, "bucket stolen");
                if let Some(v) = self.workers.get_mut(&victim) {
                    v.take_back(a.task, old);
                }
            }
            let Some(s) = self.workers.get_mut(&w) else { break };
            s.pending_asks -= 1;
            s.leases.insert((a.task, lease.id));
            // The worker keeps the setups of the tasks it holds buckets of and the latest INIT's:
            // a bucket of another task than the latest INIT's gets its INIT again.
            if s.inited_task != Some(a.task) {
                s.inited_task = Some(a.task);
                s.send(msg(pb::master_message::Msg::Init(pb::Init {
                    task: a.task,
                    job_id: a.job.clone(),
                    frame: a.frame,
                    setup: a.setup_bytes.clone(),
                    sampling_yields: a.sampling_yields,
                    file_root: a.file_root.clone(),
                    files: a.files.clone(),
                })));
            }
            tracing::debug!(worker = w.0, bucket = %lease.bucket, lease = lease.id.0, part = lease.part.index, parts = lease.part.of, "bucket leased");
            let parts = if lease.part.is_whole() { 0 } else { u32::from(lease.part.of) };
            s.send(msg(pb::master_message::Msg::Bucket(pb::Bucket {
                lease: lease_ref(a.task, lease.id),
                i: lease.bucket.i,
                j: lease.bucket.j,
                part: u32::from(lease.part.index),
                parts,
            })));
            for m in bands_for_last(a, lease.bucket, lease.part, lease.id) {
                s.send(m);
            }
        }
    }

    /// The file FetchFile serves for `sha256`, its name in the job, and the asking worker's name.
    pub fn file_to_send(&self, sha256: &str, worker: u64) -> Result<(PathBuf, String, String), MasterError> {
        let (path, name) = self.files.lookup(sha256)?;
        let worker = self.workers.get(&WorkerId(worker)).map(|s| s.desc.name.clone()).unwrap_or_else(|| format!("worker {worker}"));
        Ok((path, name, worker))
    }

    /// Counts a file (or the part of it sent before the transfer broke) against a job's stats.
    pub fn file_sent(&mut self, job: &str, worker: &str, bytes: u64, whole: bool) {
        if let Some(e) = self.jobs.get_mut(job) {
            let n = e.rec.stats.files_per_worker.entry(worker.to_string()).or_insert((0, 0));
            n.0 += u64::from(whole);
            n.1 += bytes;
            self.persist(job);
        }
    }

    /// Connected workers.
    pub fn list_workers(&self, now_ms: u64) -> Vec<pb::WorkerInfo> {
        self.workers
            .iter()
            .map(|(w, s)| pb::WorkerInfo {
                id: w.0,
                name: s.desc.name.clone(),
                cores: s.desc.cores,
                memory_bytes: s.desc.memory_bytes,
                slots: s.desc.slots,
                leases: s.leases.len() as u32,
                buckets_done: s.buckets_done,
                build_version: s.desc.build_version.clone(),
                address: s.desc.address.clone(),
                idle_ms: now_ms.saturating_sub(s.last_seen_ms),
                peak_rss_bytes: s.peak_rss_bytes,
                blocklisted_jobs: self.failures.iter().filter(|(_, f)| f.is_blocklisted(*w)).map(|(j, _)| j.clone()).collect(),
                tags: s.desc.tags.clone(),
            })
            .collect()
    }
}

pub mod lifecycle;
#[cfg(test)]
pub(crate) mod tests;
