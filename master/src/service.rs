//! The gRPC layer: a thin shell over [`crate::manager::Manager`].
//!
//! Each worker stream gets a reader task (applies messages to the manager, never waits on the
//! network while doing so) and a writer task (drains the worker's outbox into a bounded channel).
//! Keeping them apart means a worker that is slow to read can never stall the master's reading of
//! its messages, so the two sides cannot deadlock on full buffers.

use crate::error::MasterError;
use crate::manager::{Manager, load_scene, unix_ms};
use crate::store::{JobRecord, StoredState, StoredStats};
use crate::uploads::{self, Uploads};
use reyes_core::output::EncodedRegion;
use reyes_core::scene::MAX_BUCKET_SIZE;
use reyes_proto::v1 as pb;
use std::path::{Path, PathBuf};
use std::pin::Pin;
use std::sync::{Arc, Mutex, MutexGuard};
use tokio::sync::mpsc;
use tokio_stream::Stream;
use tokio_stream::wrappers::ReceiverStream;
use tokio_util::sync::CancellationToken;
use tonic::{Request, Response, Status, Streaming};

/// The shared manager.
pub type Shared = Arc<Mutex<Manager>>;

/// Locks the manager. A panic while holding the lock leaves consistent-enough state (every
/// mutation is a few field updates), so a poisoned lock is recovered rather than propagated.
pub fn lock(m: &Shared) -> MutexGuard<'_, Manager> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

/// Checks `authorization: Bearer <token>` when a token is configured (the scheme in any case,
/// as RFC 7235 says schemes are case-insensitive).
#[derive(Clone, Debug)]
pub struct Auth {
    expected: Option<Arc<str>>,
    metrics: Option<Arc<crate::metrics::Metrics>>,
}

impl Auth {
    /// An interceptor for `token` (`None`: every call is allowed).
    pub fn new(token: Option<&str>) -> Self {
        Auth { expected: token.filter(|t| !t.is_empty()).map(Arc::from), metrics: None }
    }

    /// Counts refusals in `metrics`.
    pub fn with_metrics(self, metrics: Arc<crate::metrics::Metrics>) -> Self {
        Auth { metrics: Some(metrics), ..self }
    }

    /// True when `authorization` (the header's value) carries the expected token, or none is
    /// required; a refusal is logged with `peer` (never the token) and counted.
    pub fn check(&self, authorization: Option<&[u8]>, peer: &str, listener: &'static str) -> Result<(), &'static str> {
        let Some(expected) = &self.expected else { return Ok(()) };
        let refused = match authorization {
            Some(v) if bearer_token(v).is_some_and(|t| same_bytes(t, expected.as_bytes())) => return Ok(()),
            Some(_) => {
                tracing::warn!(%peer, listener, "authentication failed: wrong token or not a Bearer token");
                "wrong token"
            }
            None => {
                tracing::warn!(%peer, listener, "authentication failed: no token");
                "a token is required (--token or REYES_TOKEN)"
            }
        };
        if let Some(m) = &self.metrics {
            m.auth_failed(listener, authorization.is_none());
        }
        Err(refused)
    }
}

/// The credentials of an `authorization` value whose scheme is Bearer (any case).
fn bearer_token(value: &[u8]) -> Option<&[u8]> {
    let space = value.iter().position(|&b| b == b' ')?;
    let (scheme, rest) = value.split_at(space);
    scheme.eq_ignore_ascii_case(b"bearer").then(|| rest.trim_ascii())
}

/// Compares without an early exit, so timing does not reveal how much of a token matched.
fn same_bytes(a: &[u8], b: &[u8]) -> bool {
    if a.len() != b.len() {
        return false;
    }
    a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

impl tonic::service::Interceptor for Auth {
    fn call(&mut self, req: Request<()>) -> Result<Request<()>, Status> {
        if self.expected.is_none() {
            return Ok(req);
        }
        let peer = req.remote_addr().map_or_else(|| "unknown".to_string(), |a| a.to_string());
        match self.check(req.metadata().get("authorization").map(|v| v.as_bytes()), &peer, "grpc") {
            Ok(()) => Ok(req),
            Err(why) => Err(Status::unauthenticated(why)),
        }
    }
}

/// The Worker service.
#[derive(Clone)]
pub struct WorkerService {
    mgr: Shared,
    stop: CancellationToken,
}

impl WorkerService {
    /// A service over `mgr`; `stop` ends every stream (master shutdown).
    pub fn new(mgr: Shared, stop: CancellationToken) -> Self {
        WorkerService { mgr, stop }
    }
}

type BoxStream<T> = Pin<Box<dyn Stream<Item = Result<T, Status>> + Send + 'static>>;

#[tonic::async_trait]
impl pb::worker_server::Worker for WorkerService {
    type WorkStream = BoxStream<pb::MasterMessage>;
    type FetchFileStream = BoxStream<pb::FileData>;

    async fn fetch_file(&self, req: Request<pb::FetchFileRequest>) -> Result<Response<Self::FetchFileStream>, Status> {
        let r = req.into_inner();
        let (path, name, worker) = lock(&self.mgr).file_to_send(&r.sha256, r.worker_id)?;
        let file = tokio::fs::File::open(&path).await.map_err(|e| MasterError::UnknownFile(format!("{name} (SHA-256 {}): cannot open it on the master: {e}", r.sha256)))?;
        let (tx, rx) = mpsc::channel(4);
        let (mgr, stop) = (self.mgr.clone(), self.stop.clone());
        tokio::spawn(async move {
            use tokio::io::AsyncReadExt;
            let mut file = file;
            let mut sent = 0u64;
            let whole = loop {
                let mut buf = bytes::BytesMut::zeroed(reyes_proto::FILE_CHUNK_BYTES);
                let n = match file.read(&mut buf).await {
                    Ok(0) => break true,
                    Ok(n) => n,
                    Err(e) => {
                        let _ = tx.send(Err(Status::from(MasterError::io(&path, e)))).await;
                        break false;
                    }
                };
                buf.truncate(n);
                let gone = tokio::select! {
                    r = tx.send(Ok(pb::FileData { data: buf.freeze() })) => r.is_err(),
                    _ = stop.cancelled() => true,
                };
                if gone {
                    break false;
                }
                sent += n as u64;
            };
            tracing::debug!(file = %name, bytes = sent, whole, %worker, "file sent");
            lock(&mgr).file_sent(&r.job_id, &worker, sent, whole);
        });
        Ok(Response::new(Box::pin(ReceiverStream::new(rx))))
    }

    async fn work(&self, req: Request<Streaming<pb::WorkerMessage>>) -> Result<Response<Self::WorkStream>, Status> {
        let address = req.remote_addr().map(|a| a.to_string()).unwrap_or_default();
        let mut inbound = req.into_inner();
        let first = tokio::time::timeout(std::time::Duration::from_secs(10), inbound.message()).await.map_err(|_| Status::deadline_exceeded("no Register within 10 s"))??;
        let Some(pb::WorkerMessage { msg: Some(pb::worker_message::Msg::Register(reg)) }) = first else {
            return Err(MasterError::InvalidRequest("the first message of a worker stream must be Register".into()).into());
        };
        let (w, registered, notify) = {
            let mut m = lock(&self.mgr);
            let now = m.now_ms();
            m.register(&reg, address, now)?
        };
        let (tx, rx) = mpsc::channel::<Result<pb::MasterMessage, Status>>(256);
        tx.send(Ok(pb::MasterMessage { msg: Some(pb::master_message::Msg::Registered(registered)) })).await.map_err(|_| Status::cancelled("worker gone"))?;
        let conn = self.stop.child_token();

        // Writer: outbox -> stream.
        let (mgr, stop) = (self.mgr.clone(), conn.clone());
        tokio::spawn(async move {
            loop {
                tokio::select! {
                    _ = notify.notified() => {}
                    _ = stop.cancelled() => break,
                }
                let out = lock(&mgr).take_outbox(w);
                for m in out {
                    if tx.send(Ok(m)).await.is_err() {
                        stop.cancel();
                        return;
                    }
                }
            }
        });

        // Reader: stream -> manager.
        let (mgr, stop) = (self.mgr.clone(), conn);
        // The span is attached to the task (`instrument`), not entered across its awaits, which
        // would leave it entered on whatever runtime thread resumes and wrap other workers' and
        // jobs' events. Its field is `worker_name`: `name` is the span's own name in JSON logs.
        let span = tracing::info_span!("worker", id = w.0, worker_name = %reg.name);
        tokio::spawn(tracing::Instrument::instrument(
            async move {
                loop {
                    let next = tokio::select! {
                        r = inbound.message() => r,
                        _ = stop.cancelled() => break,
                    };
                    match next {
                        Ok(Some(pb::WorkerMessage { msg: Some(m) })) => {
                            // Payloads are decoded here, outside the lock: RESULT pixels, and every
                            // JUNK item, so undecodable junk never reaches another worker.
                            let pixels = match &m {
                                pb::worker_message::Msg::Result(r) => postcard::from_bytes::<EncodedRegion>(&r.pixels).ok(),
                                pb::worker_message::Msg::Joined(j) => postcard::from_bytes::<EncodedRegion>(&j.pixels).ok(),
                                _ => None,
                            };
                            let bad_junk = match &m {
                                pb::worker_message::Msg::Junk(j) => undecodable_junk(j).map(|reason| (j.lease.unwrap_or_default(), reason)),
                                _ => None,
                            };
                            // BAKED too: a lease's baked points, staged until its RESULT.
                            if let pb::worker_message::Msg::Baked(b) = &m {
                                let decoded = postcard::from_bytes::<reyes_core::pointcloud::Baked>(&b.data).map_err(|e| e.to_string());
                                let mut g = lock(&mgr);
                                let now = g.now_ms();
                                g.baked(w, b.lease.unwrap_or_default(), decoded, now);
                                continue;
                            }
                            let mut g = lock(&mgr);
                            let now = g.now_ms();
                            match bad_junk {
                                Some((lease, reason)) => g.junk_undecodable(w, lease, &reason, now),
                                None => g.on_message(w, m, pixels, now),
                            }
                        }
                        Ok(Some(_)) => {}
                        Ok(None) => break,
                        Err(e) => {
                            tracing::debug!(error = %e, "worker stream failed");
                            break;
                        }
                    }
                }
                stop.cancel();
                let mut g = lock(&mgr);
                let now = g.now_ms();
                g.disconnect(w, now);
            },
            span,
        ));
        Ok(Response::new(Box::pin(ReceiverStream::new(rx))))
    }
}

/// Why a JUNK message's items cannot be routed: the first item that does not decode as a work
/// item, or lies outside the frame's bucket grid (checked by the scheduler).
fn undecodable_junk(junk: &pb::Junk) -> Option<String> {
    junk.items.iter().enumerate().find_map(|(k, it)| {
        postcard::from_bytes::<reyes_core::render::WorkItem>(&it.item).err().map(|e| format!("item {k} for bucket ({}, {}), {} bytes: {e}", it.i, it.j, it.item.len()))
    })
}

/// A submission's tags and dependencies, checked (dependencies are also checked against the
/// master's jobs when the job is added).
fn job_placement(spec: &pb::JobSpec) -> Result<crate::placement::Placement, MasterError> {
    let requires = crate::placement::clean_tags(&spec.requires, "required tag")?;
    let mut after: Vec<String> = spec.after.iter().flat_map(|a| a.split(',')).map(str::trim).filter(|a| !a.is_empty()).map(String::from).collect();
    after.sort();
    after.dedup();
    if after.len() > crate::placement::MAX_DEPENDENCIES {
        return Err(MasterError::InvalidRequest(format!("more than {} jobs after --after", crate::placement::MAX_DEPENDENCIES)));
    }
    Ok(crate::placement::Placement { requires, after })
}

/// Counts a pixel-wanting watcher for as long as it lives.
pub(crate) struct PixelWatch(Arc<std::sync::atomic::AtomicUsize>);

impl PixelWatch {
    pub(crate) fn new(n: Arc<std::sync::atomic::AtomicUsize>) -> Self {
        n.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        PixelWatch(n)
    }
}

impl Drop for PixelWatch {
    fn drop(&mut self) {
        self.0.fetch_sub(1, std::sync::atomic::Ordering::Relaxed);
    }
}

/// The Client service.
#[derive(Clone)]
pub struct ClientService {
    mgr: Shared,
    uploads: Uploads,
    stop: CancellationToken,
}

impl ClientService {
    /// A service over `mgr` admitting uploads within `uploads`' limits.
    pub fn new(mgr: Shared, uploads: Uploads, stop: CancellationToken) -> Self {
        ClientService { mgr, uploads, stop }
    }
}

/// Deletes ended jobs `keep` after their end (`--keep-jobs-days`), checking every tenth of
/// `keep` (at least each second, at most each hour), until `stop`.
pub async fn run_retention(mgr: Shared, keep: std::time::Duration, stop: CancellationToken) {
    let every = (keep / 10).clamp(std::time::Duration::from_secs(1), std::time::Duration::from_secs(3600));
    loop {
        let expired = lock(&mgr).expired_jobs(keep.as_millis() as u64, unix_ms());
        for id in expired {
            let deleted = lock(&mgr).delete(&id, false);
            match deleted {
                Ok(d) => {
                    tracing::info!(job = %d.id, bytes = d.bytes, "job deleted: older than --keep-jobs-days");
                    if let Ok(Err(e)) = tokio::task::spawn_blocking(move || d.remove_files()).await {
                        tracing::warn!(job = %id, error = %e, "cannot remove an expired job's files");
                    }
                }
                Err(e) => tracing::warn!(job = %id, error = %e, "cannot delete an expired job"),
            }
        }
        tokio::select! {
            _ = tokio::time::sleep(every) => {}
            _ = stop.cancelled() => return,
        }
    }
}

/// Whether a scene's frames may render side by side: none makes maps or textures, writes a
/// depth map or bakes (`bake3d()`, `bake()`), so no frame reads a file another one writes (see [`crate::frames::FramePlan`]).
fn frames_side_by_side(scene: &reyes_core::scene::Scene) -> bool {
    scene.frames.iter().all(|f| {
        f.make_shadows.is_empty() && f.make_textures.is_empty() && !f.setup.bakes() && f.setup.displays.iter().all(|d| d.format != reyes_core::output::ImageFormat::DepthMap)
    })
}

#[tonic::async_trait]
impl pb::client_server::Client for ClientService {
    async fn submit_job(&self, req: Request<Streaming<pb::SubmitChunk>>) -> Result<Response<pb::JobRef>, Status> {
        let owner = uploads::owner_of(req.metadata());
        let peer = req.remote_addr().map_or_else(|| "unknown".to_string(), |a| a.to_string());
        let refused = |e: MasterError| {
            tracing::warn!(%peer, error = %e, "submission refused");
            Status::from(e)
        };
        let _slot = self.uploads.admit().map_err(refused)?;
        let mut stream = req.into_inner();
        let (id, seq, job_dir, loader, used, metrics) = {
            let mut m = lock(&self.mgr);
            let (id, seq) = m.reserve_job();
            (id.clone(), seq, m.job_dir(&id), m.config().loader.clone(), m.owner_quota_usage(&owner), m.metrics())
        };
        let budget = self.uploads.budget(used).map_err(refused)?;
        let mut reservation = uploads::QuotaReservation::new(self.mgr.clone(), owner.clone(), self.uploads.limits().quota_bytes);
        let scene_dir = job_dir.join("scene");
        let cleanup = |dir: PathBuf| async move {
            let _ = tokio::fs::remove_dir_all(dir).await;
        };
        if let Err(e) = tokio::fs::create_dir_all(&scene_dir).await {
            return Err(refused(uploads::upload_io(&id, e)));
        }
        let (spec, uploaded) = match uploads::receive(&mut stream, &scene_dir, budget, &mut reservation).await {
            Ok(s) => s,
            Err(e) => {
                cleanup(job_dir).await;
                return Err(refused(e));
            }
        };
        let scene_rel = match uploads::safe_relative(&spec.scene) {
            Ok(p) if scene_dir.join(&p).is_file() => p,
            Ok(_) => {
                cleanup(job_dir).await;
                return Err(MasterError::InvalidRequest(format!("scene file {:?} was not uploaded", spec.scene)).into());
            }
            Err(e) => {
                cleanup(job_dir).await;
                return Err(e.into());
            }
        };
        let output = Some(spec.output.clone()).filter(|o| !o.is_empty());
        if let Some(o) = &output
            && Path::new(o).file_name().is_none()
        {
            cleanup(job_dir).await;
            return Err(MasterError::InvalidRequest(format!("bad output name {o:?}")).into());
        }
        let bucket_size = Some(spec.bucket_size).filter(|&b| b > 0);
        if bucket_size.is_some_and(|b| b > MAX_BUCKET_SIZE) {
            cleanup(job_dir).await;
            return Err(MasterError::InvalidRequest(format!("bucket size {} is over the limit of {MAX_BUCKET_SIZE} pixels", spec.bucket_size)).into());
        }
        let (path, root, out) = (scene_dir.join(&scene_rel), scene_dir.clone(), output.clone());
        let parsed = tokio::task::spawn_blocking(move || load_scene(&loader, &path, &root, out.as_deref(), bucket_size)).await.map_err(|e| Status::internal(e.to_string()))?;
        let (scene, warnings) = match parsed {
            Ok(s) => s,
            Err(e) => {
                cleanup(job_dir).await;
                return Err(e.into());
            }
        };
        let placement = match job_placement(&spec) {
            Ok(p) => p,
            Err(e) => {
                cleanup(job_dir).await;
                return Err(e.into());
            }
        };
        let numbers: Vec<i32> = scene.frames.iter().map(|f| f.setup.frame).collect();
        let selected = match Some(spec.frames.trim()).filter(|f| !f.is_empty()).map(crate::frames::parse_frame_range).transpose() {
            Ok(sel) => sel,
            Err(e) => {
                cleanup(job_dir).await;
                return Err(e.into());
            }
        };
        let plan = match crate::frames::FramePlan::select(&numbers, selected.as_ref()) {
            Ok(mut p) => {
                p.side_by_side = frames_side_by_side(&scene);
                p
            }
            Err(e) => {
                cleanup(job_dir).await;
                return Err(e.into());
            }
        };
        let mut log = crate::joblog::JobLog::default();
        for w in &warnings {
            log.push(crate::joblog::Level::Warning, w, unix_ms());
        }
        if !scene.skipped.is_empty() {
            let list: Vec<String> = scene.skipped.iter().map(|(what, n)| if *n > 1 { format!("{what} ({n}×)") } else { what.clone() }).collect();
            log.push(crate::joblog::Level::Warning, &format!("unsupported, skipped: {}", list.join(", ")), unix_ms());
        }
        let name = if spec.name.is_empty() { scene_rel.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default() } else { spec.name };
        let rec = JobRecord {
            id: id.clone(),
            seq,
            name,
            scene: scene_rel.to_string_lossy().into_owned(),
            priority: spec.priority,
            output,
            bucket_size,
            state: StoredState::Queued,
            frames: plan.frames.len() as u32,
            frames_done: 0,
            outputs: vec![],
            error: String::new(),
            submitted_ms: unix_ms(),
            started_ms: 0,
            ended_ms: 0,
            stats: StoredStats::default(),
            owner,
            plan,
            placement,
            log,
        };
        let frames = rec.frames;
        let added = {
            let mut m = lock(&self.mgr);
            let added = m.add_job(rec, Some(scene));
            if added.is_ok() {
                m.set_disk_usage(&id, uploaded);
                reservation.settle(&mut m);
                metrics.upload_bytes.inc_by(uploaded);
            }
            added
        };
        if let Err(e) = added {
            cleanup(job_dir).await;
            return Err(e.into());
        }
        Ok(Response::new(pb::JobRef { id, frames, warnings }))
    }

    async fn get_job(&self, req: Request<pb::JobId>) -> Result<Response<pb::JobInfo>, Status> {
        Ok(Response::new(lock(&self.mgr).job_info(&req.into_inner().id)?))
    }

    async fn list_jobs(&self, _req: Request<pb::ListJobsRequest>) -> Result<Response<pb::JobList>, Status> {
        Ok(Response::new(pb::JobList { jobs: lock(&self.mgr).list_jobs() }))
    }

    type WatchJobStream = BoxStream<pb::JobEvent>;

    async fn watch_job(&self, req: Request<pb::WatchJobRequest>) -> Result<Response<Self::WatchJobStream>, Status> {
        let r = req.into_inner();
        let (mut events, first, pixel_watchers, restored) = {
            let m = lock(&self.mgr);
            (m.subscribe(), m.job_info(&r.id)?, m.pixel_watchers(), m.restored_buckets(&r.id))
        };
        let (tx, rx) = mpsc::channel(256);
        let (mgr, stop) = (self.mgr.clone(), self.stop.clone());
        let guard = r.with_pixels.then(|| PixelWatch::new(pixel_watchers));
        tokio::spawn(async move {
            let _guard = guard;
            let terminal = |info: &pb::JobInfo| matches!(pb::JobState::try_from(info.state), Ok(pb::JobState::Done | pb::JobState::Failed | pb::JobState::Cancelled));
            let done = terminal(&first);
            if tx.send(Ok(pb::JobEvent { event: Some(pb::job_event::Event::State(first)) })).await.is_err() || done {
                return;
            }
            // Buckets a restarted master restored from its journal: their events went out
            // before this watcher subscribed.
            for mut b in restored {
                if !r.with_pixels {
                    b.pixels = Default::default();
                }
                if tx.send(Ok(pb::JobEvent { event: Some(pb::job_event::Event::Bucket(b)) })).await.is_err() {
                    return;
                }
            }
            loop {
                let ev = tokio::select! {
                    ev = events.recv() => ev,
                    _ = stop.cancelled() => return,
                };
                let mut ev = match ev {
                    Ok(ev) if ev.0 == r.id => ev.1.clone(),
                    Ok(_) => continue,
                    Err(tokio::sync::broadcast::error::RecvError::Lagged(_)) => {
                        let info = lock(&mgr).job_info(&r.id);
                        match info {
                            Ok(info) => pb::JobEvent { event: Some(pb::job_event::Event::State(info)) },
                            Err(_) => return,
                        }
                    }
                    Err(_) => return,
                };
                if let Some(pb::job_event::Event::Bucket(b)) = &mut ev.event
                    && !r.with_pixels
                {
                    b.pixels = Default::default();
                }
                let end = matches!(&ev.event, Some(pb::job_event::Event::State(info)) if terminal(info));
                if tx.send(Ok(ev)).await.is_err() || end {
                    return;
                }
            }
        });
        Ok(Response::new(Box::pin(ReceiverStream::new(rx))))
    }

    async fn cancel_job(&self, req: Request<pb::JobId>) -> Result<Response<pb::JobInfo>, Status> {
        Ok(Response::new(lock(&self.mgr).cancel(&req.into_inner().id)?))
    }

    type FetchImageStream = BoxStream<pb::FileChunk>;

    async fn fetch_image(&self, req: Request<pb::FetchImageRequest>) -> Result<Response<Self::FetchImageStream>, Status> {
        let r = req.into_inner();
        let mut files = lock(&self.mgr).outputs(&r.id)?;
        if !r.name.is_empty() {
            files.retain(|(n, _)| *n == r.name);
            if files.is_empty() {
                return Err(MasterError::InvalidRequest(format!("job {} has no output named {:?}", r.id, r.name)).into());
            }
        }
        let (tx, rx) = mpsc::channel(16);
        tokio::spawn(async move {
            for (name, path) in files {
                let data = match tokio::fs::read(&path).await {
                    Ok(d) => d,
                    Err(e) => {
                        let _ = tx.send(Err(MasterError::io(&path, e).into())).await;
                        return;
                    }
                };
                let data = bytes::Bytes::from(data);
                let mut off = 0;
                loop {
                    let end = (off + 256 * 1024).min(data.len());
                    if tx.send(Ok(pb::FileChunk { name: name.clone(), data: data.slice(off..end) })).await.is_err() {
                        return;
                    }
                    off = end;
                    if off >= data.len() {
                        break;
                    }
                }
            }
        });
        Ok(Response::new(Box::pin(ReceiverStream::new(rx))))
    }

    async fn delete_job(&self, req: Request<pb::DeleteJobRequest>) -> Result<Response<pb::DeleteJobReply>, Status> {
        let r = req.into_inner();
        let deleted = lock(&self.mgr).delete(&r.id, r.cancel)?;
        let removed = tokio::task::spawn_blocking(move || deleted.remove_files().map(|()| deleted)).await.map_err(|e| Status::internal(e.to_string()))??;
        Ok(Response::new(pb::DeleteJobReply { id: removed.id, freed_bytes: removed.bytes }))
    }

    type JobLogsStream = BoxStream<pb::JobLogLine>;

    async fn job_logs(&self, req: Request<pb::JobLogsRequest>) -> Result<Response<Self::JobLogsStream>, Status> {
        let r = req.into_inner();
        // Subscribed before the lines are read, so no line falls between them (repeats are
        // skipped by number).
        let (mut events, lines, ended) = {
            let m = lock(&self.mgr);
            let state = m.job_state(&r.id)?;
            (m.subscribe(), m.job_log(&r.id)?, state.is_terminal())
        };
        let (tx, rx) = mpsc::channel(256);
        let (mgr, stop) = (self.mgr.clone(), self.stop.clone());
        tokio::spawn(async move {
            let mut last = 0;
            for l in lines {
                last = l.seq;
                if tx.send(Ok(l)).await.is_err() {
                    return;
                }
            }
            if !r.follow || ended {
                return;
            }
            loop {
                let ev = tokio::select! {
                    ev = events.recv() => ev,
                    _ = stop.cancelled() => return,
                };
                match ev {
                    Ok(ev) if ev.0 == r.id => match &ev.1.event {
                        Some(pb::job_event::Event::Log(l)) if l.seq > last => {
                            last = l.seq;
                            if tx.send(Ok(l.clone())).await.is_err() {
                                return;
                            }
                        }
                        Some(pb::job_event::Event::State(info))
                            if matches!(pb::JobState::try_from(info.state), Ok(pb::JobState::Done | pb::JobState::Failed | pb::JobState::Cancelled)) =>
                        {
                            return;
                        }
                        _ => {}
                    },
                    Ok(_) => {}
                    Err(tokio::sync::broadcast::error::RecvError::Lagged(_)) => {
                        // Missed events: catch up from the stored log.
                        let (lines, ended) = {
                            let m = lock(&mgr);
                            (m.job_log(&r.id).unwrap_or_default(), m.job_state(&r.id).map_or(true, |s| s.is_terminal()))
                        };
                        let from = last;
                        for l in lines.into_iter().filter(|l| l.seq > from) {
                            last = l.seq;
                            if tx.send(Ok(l)).await.is_err() {
                                return;
                            }
                        }
                        if ended {
                            return;
                        }
                    }
                    Err(_) => return,
                }
            }
        });
        Ok(Response::new(Box::pin(ReceiverStream::new(rx))))
    }

    async fn list_workers(&self, _req: Request<pb::ListWorkersRequest>) -> Result<Response<pb::WorkerList>, Status> {
        let m = lock(&self.mgr);
        let now = m.now_ms();
        Ok(Response::new(pb::WorkerList { workers: m.list_workers(now) }))
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests: a failed unwrap is a failed test
mod tests {
    use super::*;
    use tonic::service::Interceptor;

    #[test]
    fn the_interceptor_refuses_a_wrong_or_missing_token() {
        let mut auth = Auth::new(Some("s3cret"));
        let mut ok = Request::new(());
        ok.metadata_mut().insert("authorization", "Bearer s3cret".parse().unwrap());
        assert!(auth.call(ok).is_ok());
        let mut wrong = Request::new(());
        wrong.metadata_mut().insert("authorization", "Bearer s3cre7".parse().unwrap());
        assert_eq!(auth.call(wrong).unwrap_err().code(), tonic::Code::Unauthenticated);
        assert_eq!(auth.call(Request::new(())).unwrap_err().code(), tonic::Code::Unauthenticated);
        assert!(Auth::new(None).call(Request::new(())).is_ok());
        // RFC 7235: the scheme is case-insensitive; the token is not.
        for (value, accepted) in
            [("bearer s3cret", true), ("BEARER s3cret", true), ("Bearer  s3cret", true), ("Basic s3cret", false), ("Bearer S3CRET", false), ("Bearers3cret", false)]
        {
            let mut r = Request::new(());
            r.metadata_mut().insert("authorization", value.parse().unwrap());
            assert_eq!(auth.call(r).is_ok(), accepted, "{value:?}");
        }
    }
}
