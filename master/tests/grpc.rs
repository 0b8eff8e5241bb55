//! In-process gRPC tests: a master on 127.0.0.1:0 and worker tasks in one test process.
//!
//! The scene loader is replaced by a synthetic one (frames with no primitives), so these tests
//! exercise the protocol, scheduling, auth and job life cycle independently of the renderer;
//! a scene that is real RIB (it starts with `##RenderMan`) is loaded as RIB (the texture tests:
//! workers fetch a texture when a lookup first asks for it).

#![allow(clippy::unwrap_used)] // tests: a failed unwrap is a failed test

use reyes_core::scene::{Frame, LoadOptions, Scene, SceneError};
use reyes_master::{MasterConfig, SceneLoader};
use reyes_proto::v1 as pb;
use reyes_worker::connect::{MasterAddress, TokenInterceptor};
use reyes_worker::{CrashPoint, WorkerConfig};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;
use tokio_util::sync::CancellationToken;

fn frame_setup(w: u32, h: u32, bucket: u32) -> reyes_core::render::FrameSetup {
    reyes_core::render::FrameSetup::empty(w, h, bucket)
}

/// Two frames of 3×2 buckets (`frames N`: N frames numbered 1..=N); a file whose first line is
/// `bad` fails with a location; `skip` marks a skipped (unsupported) feature.
fn synthetic_loader() -> SceneLoader {
    Arc::new(|path: &Path, opts: &LoadOptions| {
        let text = std::fs::read_to_string(path).map_err(|e| SceneError::Parse(e.to_string()))?;
        if text.starts_with("##RenderMan") {
            return reyes_core::scene::load(path, opts);
        }
        if text.starts_with("bad") {
            return Err(SceneError::Parse(format!("{}:1:1: error: unknown request \"bad\"", path.display())));
        }
        let n: usize = text.strip_prefix("frames ").and_then(|t| t.trim().parse().ok()).unwrap_or(2);
        let frames: Vec<Frame> = (1..=n)
            .map(|k| {
                let mut setup = frame_setup(48, 32, 16);
                setup.frame = k as i32;
                Frame { setup, prims: vec![], make_shadows: vec![], make_textures: vec![] }
            })
            .collect();
        let mut skipped = std::collections::BTreeMap::new();
        if text.contains("skip") {
            skipped.insert("Hider \"photon\"".to_string(), 2);
        }
        Ok(Scene { frames, diagnostics: vec![], frames_before_syntax_error: n, skipped })
    })
}

struct Farm {
    url: String,
    stop: CancellationToken,
    _dir: tempfile::TempDir,
}

async fn start_master(token: Option<&str>) -> Farm {
    start_master_with(token, |_| {}).await
}

/// [`start_master`] with its configuration adjusted by `adjust`.
async fn start_master_with(token: Option<&str>, adjust: impl FnOnce(&mut MasterConfig)) -> Farm {
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = MasterConfig::new("127.0.0.1:0".parse().unwrap(), dir.path().to_path_buf());
    cfg.loader = synthetic_loader();
    cfg.token = token.map(String::from);
    cfg.lease_timeout = Duration::from_secs(2);
    adjust(&mut cfg);
    let master = reyes_master::bind(cfg).await.unwrap();
    let url = format!("http://{}", master.local_addr());
    let stop = CancellationToken::new();
    let s = stop.clone();
    tokio::spawn(master.serve(async move { s.cancelled().await }));
    Farm { url, stop, _dir: dir }
}

fn addr(url: &str, token: Option<&str>) -> MasterAddress {
    MasterAddress { url: url.into(), token: token.map(String::from), tls_ca: None }
}

type WorkerTask = (CancellationToken, tokio::task::JoinHandle<Result<(), reyes_worker::WorkerError>>);

fn spawn_worker(url: &str, token: Option<&str>, name: &str, crash: Option<CrashPoint>) -> WorkerTask {
    spawn_worker_with(url, token, name, |cfg| cfg.crash = crash)
}

/// A one-thread worker task, its configuration adjusted by `adjust`.
fn spawn_worker_with(url: &str, token: Option<&str>, name: &str, adjust: impl FnOnce(&mut WorkerConfig)) -> WorkerTask {
    let mut cfg = WorkerConfig::new(addr(url, token));
    cfg.name = name.into();
    cfg.threads = 1;
    adjust(&mut cfg);
    let stop = CancellationToken::new();
    let s = stop.clone();
    (stop, tokio::spawn(reyes_worker::run(cfg, async move { s.cancelled().await })))
}

type Client = pb::client_client::ClientClient<tonic::service::interceptor::InterceptedService<tonic::transport::Channel, TokenInterceptor>>;

async fn client(url: &str, token: Option<&str>) -> Client {
    let ch = reyes_worker::connect::connect(&addr(url, token)).await.unwrap();
    pb::client_client::ClientClient::with_interceptor(ch, TokenInterceptor::new(token).unwrap())
}

async fn submit(c: &mut Client, text: &str) -> Result<pb::JobRef, tonic::Status> {
    submit_spec(c, text, pb::JobSpec::default()).await
}

/// Submits `text` as `scene.rib` with `spec`'s options.
async fn submit_spec(c: &mut Client, text: &str, spec: pb::JobSpec) -> Result<pb::JobRef, tonic::Status> {
    let chunks = vec![
        pb::SubmitChunk { spec: Some(pb::JobSpec { name: "t".into(), scene: "scene.rib".into(), ..spec }), path: String::new(), data: Default::default() },
        pb::SubmitChunk { spec: None, path: "scene.rib".into(), data: text.as_bytes().to_vec().into() },
    ];
    c.submit_job(tokio_stream::iter(chunks)).await.map(|r| r.into_inner())
}

async fn wait_state(c: &mut Client, id: &str, want: pb::JobState) -> pb::JobInfo {
    let deadline = tokio::time::Instant::now() + Duration::from_secs(20);
    loop {
        let info = c.get_job(pb::JobId { id: id.into() }).await.unwrap().into_inner();
        if info.state == want as i32 {
            return info;
        }
        assert!(tokio::time::Instant::now() < deadline, "job never reached {want:?}: {info:?}");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_workers_render_every_bucket_of_every_frame_once() {
    let farm = start_master(None).await;
    let mut c = client(&farm.url, None).await;
    let (s1, w1) = spawn_worker(&farm.url, None, "w1", None);
    let (s2, w2) = spawn_worker(&farm.url, None, "w2", None);
    let job = submit(&mut c, "scene").await.unwrap();
    assert_eq!(job.frames, 2);
    let info = wait_state(&mut c, &job.id, pb::JobState::Done).await;
    let st = info.stats.unwrap();
    let total: u64 = st.buckets_per_worker.iter().map(|w| w.buckets).sum();
    assert_eq!(total, 12, "2 frames × 6 buckets, each counted once: {st:?}");
    assert_eq!(info.frames_done, 2);
    assert_eq!(info.outputs, vec!["out.png".to_string()]);
    let workers = c.list_workers(pb::ListWorkersRequest {}).await.unwrap().into_inner();
    assert_eq!(workers.workers.len(), 2);
    s1.cancel();
    s2.cancel();
    w1.await.unwrap().unwrap();
    w2.await.unwrap().unwrap();
    farm.stop.cancel();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_crashed_worker_is_replaced_and_the_job_completes() {
    let farm = start_master(None).await;
    let mut c = client(&farm.url, None).await;
    let job = submit(&mut c, "scene").await.unwrap();
    // This one vanishes right after its first INIT, holding leases.
    let (_s0, w0) = spawn_worker(&farm.url, None, "doomed", Some(CrashPoint::AfterInit));
    assert!(matches!(w0.await.unwrap(), Err(reyes_worker::WorkerError::SimulatedCrash)));
    let (s1, w1) = spawn_worker(&farm.url, None, "w1", None);
    let info = wait_state(&mut c, &job.id, pb::JobState::Done).await;
    let st = info.stats.unwrap();
    let total: u64 = st.buckets_per_worker.iter().map(|w| w.buckets).sum();
    assert_eq!(total, 12);
    assert!(st.buckets_reissued >= 1, "{st:?}");
    s1.cancel();
    w1.await.unwrap().unwrap();
    farm.stop.cancel();
}

/// A worker driven by hand: registered with one slot and one credit (AskBucket sent); returns
/// its outgoing messages' sender and the master's stream.
async fn hand_worker(farm: &Farm, name: &str) -> (tokio::sync::mpsc::Sender<pb::WorkerMessage>, tonic::Streaming<pb::MasterMessage>) {
    hand_worker_with_slots(&farm.url, name, 1).await
}

/// [`hand_worker`] with `slots` slots and as many credits.
async fn hand_worker_with_slots(url: &str, name: &str, slots: u32) -> (tokio::sync::mpsc::Sender<pb::WorkerMessage>, tonic::Streaming<pb::MasterMessage>) {
    let ch = reyes_worker::connect::connect(&addr(url, None)).await.unwrap();
    let mut w = pb::worker_client::WorkerClient::new(ch);
    let (tx, rx) = tokio::sync::mpsc::channel(8);
    let wmsg = |m| pb::WorkerMessage { msg: Some(m) };
    let reg = pb::Register {
        name: name.into(),
        cores: 1,
        memory_bytes: 1,
        build_version: reyes_proto::BUILD_VERSION.into(),
        protocol_version: reyes_proto::PROTOCOL_VERSION,
        slots,
        ..Default::default()
    };
    tx.send(wmsg(pb::worker_message::Msg::Register(reg))).await.unwrap();
    for _ in 0..slots {
        tx.send(wmsg(pb::worker_message::Msg::AskBucket(pb::AskBucket {}))).await.unwrap();
    }
    let inbound = w.work(tokio_stream::wrappers::ReceiverStream::new(rx)).await.unwrap().into_inner();
    (tx, inbound)
}

/// A worker that stays connected but falls silent (hung, say) sends no heartbeat: its lease ends
/// after the lease timeout with no message arriving to wake the master, and the bucket goes to
/// a worker that joins later.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_silent_worker_loses_its_lease_after_the_timeout_with_nothing_else_happening() {
    let farm = start_master(None).await;
    let mut c = client(&farm.url, None).await;
    let job = submit(&mut c, "scene").await.unwrap();
    // One credit only: once its lease is gone, nothing goes back to it.
    let (tx, mut inbound) = hand_worker(&farm, "silent").await;
    loop {
        let m = inbound.message().await.unwrap().unwrap();
        if matches!(m.msg, Some(pb::master_message::Msg::Bucket(_))) {
            break;
        }
    }
    let leased = tokio::time::Instant::now();
    // Nothing is sent from here on, and the stream stays open (`tx` lives).
    loop {
        let st = c.get_job(pb::JobId { id: job.id.clone() }).await.unwrap().into_inner().stats.unwrap();
        if st.buckets_reissued >= 1 {
            break;
        }
        assert!(leased.elapsed() < Duration::from_secs(8), "the silent worker's lease never expired (timeout 2 s): {st:?}");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    assert!(leased.elapsed() >= Duration::from_millis(1900), "expired before the lease timeout");
    let (s1, w1) = spawn_worker(&farm.url, None, "w1", None);
    let info = wait_state(&mut c, &job.id, pb::JobState::Done).await;
    let total: u64 = info.stats.unwrap().buckets_per_worker.iter().map(|w| w.buckets).sum();
    assert_eq!(total, 12);
    drop(tx);
    s1.cancel();
    w1.await.unwrap().unwrap();
    farm.stop.cancel();
}

/// The case: a registered worker sends random bytes as JUNK, then FORWARDED. The master
/// finds the junk undecodable as it arrives, discards that lease's junk, re-issues its bucket,
/// and a good worker finishes the job: nothing undecodable reaches it, nothing hangs.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn undecodable_junk_from_a_worker_is_discarded_and_the_job_still_finishes() {
    let farm = start_master(None).await;
    let mut c = client(&farm.url, None).await;
    let job = submit(&mut c, "scene").await.unwrap();
    let (tx, mut inbound) = hand_worker(&farm, "garbage").await;
    let wmsg = |m| pb::WorkerMessage { msg: Some(m) };
    let lease = loop {
        if let Some(pb::master_message::Msg::Bucket(b)) = inbound.message().await.unwrap().unwrap().msg {
            break b.lease;
        }
    };
    let noise: Vec<u8> = (0..512u32).map(|k| (k.wrapping_mul(2_654_435_761) >> 13) as u8).collect();
    let junk = pb::Junk { lease, items: vec![pb::JunkItem { i: 1, j: 0, kind: pb::ItemKind::Grid as i32, item: noise.into(), micropolygons: 1, ..Default::default() }] };
    tx.send(wmsg(pb::worker_message::Msg::Junk(junk))).await.unwrap();
    tx.send(wmsg(pb::worker_message::Msg::Forwarded(pb::Forwarded { lease }))).await.unwrap();
    // The bad lease is revoked at once (no timeout needed).
    let revoked = tokio::time::timeout(Duration::from_secs(5), async {
        loop {
            if let Some(pb::master_message::Msg::Revoke(r)) = inbound.message().await.unwrap().unwrap().msg {
                break r.lease;
            }
        }
    })
    .await
    .expect("the lease that sent undecodable junk is revoked");
    assert_eq!(revoked, lease);
    let (s1, w1) = spawn_worker(&farm.url, None, "good", None);
    let info = wait_state(&mut c, &job.id, pb::JobState::Done).await;
    let st = info.stats.unwrap();
    assert_eq!(st.buckets_per_worker.iter().map(|w| w.buckets).sum::<u64>(), 12);
    assert!(st.buckets_per_worker.iter().all(|w| w.worker == "good"), "{st:?}");
    assert!(st.fenced >= 1, "the FORWARDED of the revoked lease was fenced: {st:?}");
    drop(tx);
    s1.cancel();
    w1.await.unwrap().unwrap();
    farm.stop.cancel();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_wrong_token_is_refused_on_both_services() {
    let farm = start_master(Some("s3cret")).await;
    let mut bad = client(&farm.url, Some("nope")).await;
    let e = bad.list_jobs(pb::ListJobsRequest {}).await.unwrap_err();
    assert_eq!(e.code(), tonic::Code::Unauthenticated);
    let mut none = client(&farm.url, None).await;
    assert_eq!(none.list_jobs(pb::ListJobsRequest {}).await.unwrap_err().code(), tonic::Code::Unauthenticated);
    let mut cfg = WorkerConfig::new(addr(&farm.url, Some("nope")));
    cfg.threads = 1;
    let r = reyes_worker::run(cfg, std::future::pending()).await;
    assert!(matches!(r, Err(reyes_worker::WorkerError::Refused(_))), "{r:?}");
    let mut good = client(&farm.url, Some("s3cret")).await;
    assert!(good.list_jobs(pb::ListJobsRequest {}).await.is_ok());
    farm.stop.cancel();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_bad_scene_is_refused_with_its_location_and_unknown_jobs_are_not_found() {
    let farm = start_master(None).await;
    let mut c = client(&farm.url, None).await;
    let e = submit(&mut c, "bad\n").await.unwrap_err();
    assert_eq!(e.code(), tonic::Code::InvalidArgument);
    assert!(e.message().contains("scene.rib:1:1"), "{}", e.message());
    assert!(!e.message().contains("/jobs/"), "master paths leak: {}", e.message());
    let e = c.get_job(pb::JobId { id: "job-999".into() }).await.unwrap_err();
    assert_eq!(e.code(), tonic::Code::NotFound);
    // Upload paths outside the scene folder are refused.
    let chunks = vec![
        pb::SubmitChunk { spec: Some(pb::JobSpec { scene: "scene.rib".into(), ..Default::default() }), path: String::new(), data: Default::default() },
        pb::SubmitChunk { spec: None, path: "../evil.rib".into(), data: b"x".to_vec().into() },
    ];
    assert_eq!(c.submit_job(tokio_stream::iter(chunks)).await.unwrap_err().code(), tonic::Code::InvalidArgument);
    // So is a bucket size past the limit, by its value.
    let chunks = vec![
        pb::SubmitChunk { spec: Some(pb::JobSpec { scene: "scene.rib".into(), bucket_size: 5000, ..Default::default() }), path: String::new(), data: Default::default() },
        pb::SubmitChunk { spec: None, path: "scene.rib".into(), data: b"WorldBegin\nWorldEnd\n".to_vec().into() },
    ];
    let e = c.submit_job(tokio_stream::iter(chunks)).await.unwrap_err();
    assert_eq!(e.code(), tonic::Code::InvalidArgument);
    assert!(e.message().contains("bucket size 5000"), "{}", e.message());
    farm.stop.cancel();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn watch_reports_buckets_and_cancel_ends_the_job() {
    let farm = start_master(None).await;
    let mut c = client(&farm.url, None).await;
    let job = submit(&mut c, "scene").await.unwrap();
    let mut events = c.watch_job(pb::WatchJobRequest { id: job.id.clone(), with_pixels: false }).await.unwrap().into_inner();
    let first = events.message().await.unwrap().unwrap();
    assert!(matches!(first.event, Some(pb::job_event::Event::State(_))));
    let info = c.cancel_job(pb::JobId { id: job.id.clone() }).await.unwrap().into_inner();
    assert_eq!(info.state, pb::JobState::Cancelled as i32);
    // The watch ends with the terminal state.
    let mut last = None;
    while let Some(ev) = events.message().await.unwrap() {
        last = Some(ev);
    }
    assert!(matches!(last.and_then(|e| e.event), Some(pb::job_event::Event::State(s)) if s.state == pb::JobState::Cancelled as i32));
    let e = c.fetch_image(pb::FetchImageRequest { id: job.id.clone(), name: String::new() }).await.unwrap_err();
    assert_eq!(e.code(), tonic::Code::FailedPrecondition);
    farm.stop.cancel();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn health_and_reflection_are_served() {
    let farm = start_master(Some("t")).await;
    let ch = reyes_worker::connect::connect(&addr(&farm.url, None)).await.unwrap();
    let mut h = tonic_health::pb::health_client::HealthClient::new(ch.clone());
    let r = h.check(tonic_health::pb::HealthCheckRequest { service: "reyes.v1.Client".into() }).await.unwrap().into_inner();
    assert_eq!(r.status, tonic_health::pb::health_check_response::ServingStatus::Serving as i32);
    use tonic_reflection::pb::v1::{
        ServerReflectionRequest, server_reflection_client::ServerReflectionClient, server_reflection_request::MessageRequest, server_reflection_response::MessageResponse,
    };
    let mut r = ServerReflectionClient::new(ch);
    let req = ServerReflectionRequest { host: String::new(), message_request: Some(MessageRequest::ListServices(String::new())) };
    let mut resp = r.server_reflection_info(tokio_stream::iter(vec![req])).await.unwrap().into_inner();
    let names = match resp.message().await.unwrap().unwrap().message_response {
        Some(MessageResponse::ListServicesResponse(l)) => l.service.into_iter().map(|s| s.name).collect::<Vec<_>>(),
        other => panic!("{other:?}"),
    };
    for want in ["reyes.v1.Worker", "reyes.v1.Client", "grpc.health.v1.Health"] {
        assert!(names.iter().any(|n| n == want), "{want} missing from {names:?}");
    }
    // The older v1alpha protocol too (Python's grpcio-reflection, older grpcurl).
    {
        use tonic_reflection::pb::v1alpha::{
            ServerReflectionRequest, server_reflection_client::ServerReflectionClient, server_reflection_request::MessageRequest, server_reflection_response::MessageResponse,
        };
        let ch = reyes_worker::connect::connect(&addr(&farm.url, None)).await.unwrap();
        let mut r = ServerReflectionClient::new(ch);
        let req = ServerReflectionRequest { host: String::new(), message_request: Some(MessageRequest::ListServices(String::new())) };
        let mut resp = r.server_reflection_info(tokio_stream::iter(vec![req])).await.unwrap().into_inner();
        let names = match resp.message().await.unwrap().unwrap().message_response {
            Some(MessageResponse::ListServicesResponse(l)) => l.service.into_iter().map(|s| s.name).collect::<Vec<_>>(),
            other => panic!("{other:?}"),
        };
        assert!(names.iter().any(|n| n == "reyes.v1.Client"), "v1alpha lists {names:?}");
    }
    farm.stop.cancel();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn tls_serves_clients_that_trust_the_ca_and_workers_render_over_it() {
    let dir = tempfile::tempdir().unwrap();
    let tls = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/tls");
    let mut cfg = MasterConfig::new("127.0.0.1:0".parse().unwrap(), dir.path().to_path_buf());
    cfg.loader = synthetic_loader();
    cfg.tls = Some(reyes_master::TlsFiles { cert: tls.join("server.pem"), key: tls.join("server.key") });
    let master = reyes_master::bind(cfg).await.unwrap();
    let url = format!("https://{}", master.local_addr());
    let stop = CancellationToken::new();
    let s = stop.clone();
    tokio::spawn(master.serve(async move { s.cancelled().await }));
    let secure = MasterAddress { url: url.clone(), token: None, tls_ca: Some(tls.join("ca.pem")) };
    let ch = reyes_worker::connect::connect(&secure).await.unwrap();
    let mut c = pb::client_client::ClientClient::with_interceptor(ch, TokenInterceptor::new(None).unwrap());
    let mut wcfg = WorkerConfig::new(secure.clone());
    wcfg.threads = 1;
    let ws = CancellationToken::new();
    let w2 = ws.clone();
    let worker = tokio::spawn(reyes_worker::run(wcfg, async move { w2.cancelled().await }));
    let job = submit(&mut c, "scene").await.unwrap();
    let info = wait_state(&mut c, &job.id, pb::JobState::Done).await;
    assert_eq!(info.frames_done, 2);
    // Plain-text clients cannot talk to a TLS master.
    let plain = MasterAddress { url: url.replace("https", "http"), token: None, tls_ca: None };
    let refused = match reyes_worker::connect::connect(&plain).await {
        Err(_) => true,
        Ok(ch) => pb::client_client::ClientClient::new(ch).list_jobs(pb::ListJobsRequest {}).await.is_err(),
    };
    assert!(refused);
    ws.cancel();
    worker.await.unwrap().unwrap();
    stop.cancel();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn watch_with_pixels_streams_every_finished_bucket_for_a_preview() {
    let farm = start_master(None).await;
    let mut c = client(&farm.url, None).await;
    let job = submit(&mut c, "scene").await.unwrap();
    let mut events = c.watch_job(pb::WatchJobRequest { id: job.id.clone(), with_pixels: true }).await.unwrap().into_inner();
    let (s1, w1) = spawn_worker(&farm.url, None, "w1", None);
    let (mut buckets, mut progress_seen) = (Vec::new(), false);
    while let Some(ev) = events.message().await.unwrap() {
        match ev.event {
            Some(pb::job_event::Event::Bucket(b)) => {
                let px: reyes_core::output::EncodedRegion = postcard::from_bytes(&b.pixels).unwrap();
                assert_eq!((px.x0, px.y0, px.width, px.height), (b.x0, b.y0, b.width, b.height));
                let plane = &px.planes[0];
                assert_eq!(plane.samples.len(), (b.width * b.height) as usize * usize::from(plane.channels));
                buckets.push((b.frame, b.i, b.j));
            }
            Some(pb::job_event::Event::Progress(p)) => {
                progress_seen = true;
                assert!(p.buckets_done <= p.buckets_total);
            }
            Some(pb::job_event::Event::State(s)) if s.state == pb::JobState::Done as i32 => break,
            _ => {}
        }
    }
    buckets.sort();
    buckets.dedup();
    assert_eq!(buckets.len(), 12, "every bucket of both frames, once");
    assert!(progress_seen);
    s1.cancel();
    w1.await.unwrap().unwrap();
    farm.stop.cancel();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_full_disk_fails_the_submission_with_resource_exhausted_and_keeps_earlier_jobs() {
    let farm = start_master(None).await;
    let mut c = client(&farm.url, None).await;
    let (s1, w1) = spawn_worker(&farm.url, None, "w1", None);
    let first = submit(&mut c, "scene").await.unwrap();
    wait_state(&mut c, &first.id, pb::JobState::Done).await;
    // The next job's texture lands on /dev/full: every write fails with ENOSPC, as on a full disk.
    let scene_dir = farm._dir.path().join("jobs/job-2/scene");
    std::fs::create_dir_all(&scene_dir).unwrap();
    std::os::unix::fs::symlink("/dev/full", scene_dir.join("big.tex")).unwrap();
    let chunks = vec![
        pb::SubmitChunk { spec: Some(pb::JobSpec { scene: "scene.rib".into(), ..Default::default() }), path: String::new(), data: Default::default() },
        pb::SubmitChunk { spec: None, path: "scene.rib".into(), data: b"scene".to_vec().into() },
        pb::SubmitChunk { spec: None, path: "big.tex".into(), data: vec![7u8; 1 << 20].into() },
    ];
    let e = c.submit_job(tokio_stream::iter(chunks)).await.unwrap_err();
    assert_eq!(e.code(), tonic::Code::ResourceExhausted, "{e:?}");
    assert!(e.message().contains("big.tex") && e.message().contains("full"), "{}", e.message());
    assert!(!e.message().contains(&farm._dir.path().display().to_string()), "master paths leak: {}", e.message());
    assert!(!farm._dir.path().join("jobs/job-2").exists(), "the partial upload is removed");
    let jobs = c.list_jobs(pb::ListJobsRequest {}).await.unwrap().into_inner().jobs;
    assert_eq!(jobs.iter().map(|j| j.id.as_str()).collect::<Vec<_>>(), vec![first.id.as_str()]);
    let mut images = c.fetch_image(pb::FetchImageRequest { id: first.id.clone(), name: String::new() }).await.unwrap().into_inner();
    assert!(images.message().await.unwrap().is_some_and(|chunk| !chunk.data.is_empty()), "the earlier job's image is intact");
    s1.cancel();
    w1.await.unwrap().unwrap();
    farm.stop.cancel();
}

/// A square over the whole frame whose surface looks `maps/a.tif` up (the file is not a real
/// TIFF: the lookup gives its fill, after the worker fetched it).
const TEXTURED_SCENE: &str =
    "##RenderMan RIB\nFormat 48 32 1\nWorldBegin\nSurface \"paintedplastic\" \"texturename\" \"maps/a.tif\"\nPolygon \"P\" [-10 -10 5  10 -10 5  10 10 5  -10 10 5]\nWorldEnd\n";

/// Submits `scene.rib` (TEXTURED_SCENE) and the texture-like file `maps/a.tif`.
async fn submit_with_texture(c: &mut Client, texels: &[u8]) -> pb::JobRef {
    let chunks = vec![
        pb::SubmitChunk {
            spec: Some(pb::JobSpec { name: "t".into(), scene: "scene.rib".into(), priority: 0, output: String::new(), bucket_size: 0, ..Default::default() }),
            path: String::new(),
            data: Default::default(),
        },
        pb::SubmitChunk { spec: None, path: "scene.rib".into(), data: TEXTURED_SCENE.as_bytes().to_vec().into() },
        pb::SubmitChunk { spec: None, path: "maps/a.tif".into(), data: texels.to_vec().into() },
    ];
    c.submit_job(tokio_stream::iter(chunks)).await.unwrap().into_inner()
}

/// A TIFF-looking file of `n` bytes (the manifest takes files by their magic number), larger
/// than one FetchFile chunk.
fn texels(n: usize, seed: u8) -> Vec<u8> {
    let mut v = b"II*\0".to_vec();
    v.extend((0..n - 4).map(|i| (i as u8).wrapping_mul(31).wrapping_add(seed)));
    v
}

async fn fetch(farm: &Farm, sha256: &str, job: &str) -> Result<Vec<u8>, tonic::Status> {
    let ch = reyes_worker::connect::connect(&addr(&farm.url, None)).await.unwrap();
    let mut w = pb::worker_client::WorkerClient::new(ch).max_decoding_message_size(reyes_proto::MAX_MESSAGE_BYTES);
    let mut s = w.fetch_file(pb::FetchFileRequest { sha256: sha256.into(), job_id: job.into(), worker_id: 0 }).await?.into_inner();
    let mut data = Vec::new();
    while let Some(chunk) = s.message().await? {
        assert!(chunk.data.len() <= reyes_proto::FILE_CHUNK_BYTES);
        data.extend_from_slice(&chunk.data);
    }
    Ok(data)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn init_lists_the_job_files_by_hash_and_fetch_file_sends_them_in_bounded_chunks() {
    let farm = start_master(None).await;
    let mut c = client(&farm.url, None).await;
    let data = texels(2_500_000, 7);
    let job = submit_with_texture(&mut c, &data).await;
    let (_tx, mut inbound) = hand_worker(&farm, "hand").await;
    let init = loop {
        match inbound.message().await.unwrap().and_then(|m| m.msg) {
            Some(pb::master_message::Msg::Init(i)) => break i,
            Some(_) => continue,
            None => panic!("stream ended before INIT"),
        }
    };
    let sha = reyes_proto::sha256_hex(&data[..]).unwrap();
    let file = init.files.iter().find(|f| f.path == "scene/maps/a.tif").unwrap_or_else(|| panic!("no texture in the manifest: {:?}", init.files));
    assert_eq!((file.sha256.as_str(), file.size), (sha.as_str(), data.len() as u64));
    assert!(!init.files.iter().any(|f| f.path.ends_with("scene.rib")), "the scene is not a texture: {:?}", init.files);
    assert_eq!(fetch(&farm, &sha, &job.id).await.unwrap(), data);
    let unknown = fetch(&farm, &"0".repeat(64), &job.id).await.unwrap_err();
    assert_eq!(unknown.code(), tonic::Code::NotFound);
    // A file gone from the master's disk is refused by name.
    std::fs::remove_file(farm._dir.path().join("jobs").join(&job.id).join("scene/maps/a.tif")).unwrap();
    let gone = fetch(&farm, &sha, &job.id).await.unwrap_err();
    assert_eq!(gone.code(), tonic::Code::NotFound);
    assert!(gone.message().contains("scene/maps/a.tif"), "{gone:?}");
    let stats = c.get_job(pb::JobId { id: job.id.clone() }).await.unwrap().into_inner().stats.unwrap();
    assert_eq!(stats.files_per_worker.iter().map(|w| w.bytes).sum::<u64>(), data.len() as u64, "{stats:?}");
    farm.stop.cancel();
}

fn spawn_caching_worker(url: &str, name: &str, cache: &Path) -> (CancellationToken, tokio::task::JoinHandle<Result<(), reyes_worker::WorkerError>>) {
    let mut cfg = WorkerConfig::new(addr(url, None));
    cfg.name = name.into();
    cfg.threads = 1;
    cfg.cache_dir = Some(cache.to_path_buf());
    let stop = CancellationToken::new();
    let s = stop.clone();
    (stop, tokio::spawn(reyes_worker::run(cfg, async move { s.cancelled().await })))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_worker_fetches_a_texture_once_and_the_second_job_sends_no_bytes() {
    // Frames one after another, so that the second frame's manifest holds the first frame's
    // image (side by side, it may be filed before that image exists).
    let farm = start_master_with(None, |cfg| cfg.max_active_frames = 1).await;
    let mut c = client(&farm.url, None).await;
    let cache = tempfile::tempdir().unwrap();
    let (s1, w1) = spawn_caching_worker(&farm.url, "w1", cache.path());
    let data = texels(300_000, 1);
    let first = submit_with_texture(&mut c, &data).await;
    let st = wait_state(&mut c, &first.id, pb::JobState::Done).await.stats.unwrap();
    // The texture, once, when the first lookup asked for it.
    let sent: Vec<_> = st.files_per_worker.iter().map(|w| (w.worker.as_str(), w.files, w.bytes)).collect();
    assert_eq!(sent, [("w1", 1, data.len() as u64)], "{sent:?}");
    let sha = reyes_proto::sha256_hex(&data[..]).unwrap();
    assert_eq!(std::fs::read(cache.path().join("objects").join(&sha)).unwrap(), data);
    let second = submit_with_texture(&mut c, &data).await;
    let st = wait_state(&mut c, &second.id, pb::JobState::Done).await.stats.unwrap();
    assert_eq!(st.files_per_worker.iter().map(|w| w.bytes).sum::<u64>(), 0, "{st:?}");
    // A worker restarted on the same cache folder fetches nothing either.
    s1.cancel();
    w1.await.unwrap().unwrap();
    let (s2, w2) = spawn_caching_worker(&farm.url, "w2", cache.path());
    let third = submit_with_texture(&mut c, &data).await;
    let st = wait_state(&mut c, &third.id, pb::JobState::Done).await.stats.unwrap();
    assert_eq!(st.files_per_worker.iter().map(|w| w.bytes).sum::<u64>(), 0, "{st:?}");
    s2.cancel();
    w2.await.unwrap().unwrap();
    farm.stop.cancel();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_texture_missing_on_the_master_fails_the_job_naming_the_file() {
    let farm = start_master(None).await;
    let mut c = client(&farm.url, None).await;
    let job = submit_with_texture(&mut c, &texels(1000, 3)).await;
    // The frame is filed (its manifest made) before any worker comes; then the file goes.
    let deadline = tokio::time::Instant::now() + Duration::from_secs(10);
    while c.get_job(pb::JobId { id: job.id.clone() }).await.unwrap().into_inner().buckets_total == 0 {
        assert!(tokio::time::Instant::now() < deadline, "the frame was never filed");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    std::fs::remove_file(farm._dir.path().join("jobs").join(&job.id).join("scene/maps/a.tif")).unwrap();
    let cache = tempfile::tempdir().unwrap();
    let (s1, w1) = spawn_caching_worker(&farm.url, "w1", cache.path());
    let info = wait_state(&mut c, &job.id, pb::JobState::Failed).await;
    assert!(info.error.contains("scene/maps/a.tif"), "{}", info.error);
    assert_eq!(std::fs::read_dir(cache.path().join("objects")).unwrap().count(), 0);
    s1.cancel();
    w1.await.unwrap().unwrap();
    farm.stop.cancel();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn delete_refuses_a_live_job_unless_cancelling_and_frees_its_files() {
    let farm = start_master(None).await;
    let mut c = client(&farm.url, None).await;
    // No worker: the job stays queued.
    let job = submit(&mut c, "scene with some bytes").await.unwrap();
    let info = c.get_job(pb::JobId { id: job.id.clone() }).await.unwrap().into_inner();
    assert_eq!(info.disk_bytes, "scene with some bytes".len() as u64, "disk usage is the upload's");
    let e = c.delete_job(pb::DeleteJobRequest { id: job.id.clone(), cancel: false }).await.unwrap_err();
    assert_eq!(e.code(), tonic::Code::FailedPrecondition, "{e:?}");
    assert!(farm._dir.path().join("jobs").join(&job.id).exists());
    let r = c.delete_job(pb::DeleteJobRequest { id: job.id.clone(), cancel: true }).await.unwrap().into_inner();
    assert_eq!(r.freed_bytes, info.disk_bytes);
    assert_eq!(c.get_job(pb::JobId { id: job.id.clone() }).await.unwrap_err().code(), tonic::Code::NotFound);
    assert!(!farm._dir.path().join("jobs").join(&job.id).exists(), "its folder is gone");
    assert_eq!(c.delete_job(pb::DeleteJobRequest { id: job.id.clone(), cancel: true }).await.unwrap_err().code(), tonic::Code::NotFound);
    // A deleted job's id is not given again.
    let next = submit(&mut c, "scene").await.unwrap();
    assert_ne!(next.id, job.id);
    farm.stop.cancel();
}

fn frame_numbers_and_states(info: &pb::JobInfo) -> Vec<(i32, i32, u32, u32)> {
    info.frame_states.iter().map(|f| (f.number, f.state, f.buckets_done, f.buckets_total)).collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_frame_range_renders_only_those_frames_each_spread_over_the_workers() {
    let farm = start_master(None).await;
    let mut c = client(&farm.url, None).await;
    let (s1, w1) = spawn_worker(&farm.url, None, "w1", None);
    let (s2, w2) = spawn_worker(&farm.url, None, "w2", None);
    let job = submit_spec(&mut c, "frames 6", pb::JobSpec { frames: "2,4-5".into(), ..Default::default() }).await.unwrap();
    assert_eq!(job.frames, 3);
    let info = wait_state(&mut c, &job.id, pb::JobState::Done).await;
    let done = pb::JobState::Done as i32;
    assert_eq!(frame_numbers_and_states(&info), vec![(2, done, 6, 6), (4, done, 6, 6), (5, done, 6, 6)]);
    let st = info.stats.unwrap();
    assert_eq!(st.buckets_per_worker.iter().map(|w| w.buckets).sum::<u64>(), 18, "3 frames × 6 buckets: {st:?}");
    assert!(info.log_lines >= 7, "queued, 3 × started and done: {}", info.log_lines);
    // A frame the scene lacks is refused, naming it and the frames there are.
    let e = submit_spec(&mut c, "frames 6", pb::JobSpec { frames: "5-9".into(), ..Default::default() }).await.unwrap_err();
    assert_eq!(e.code(), tonic::Code::InvalidArgument);
    assert!(e.message().contains("no frame 7-9") && e.message().contains("1-6"), "{}", e.message());
    let e = submit_spec(&mut c, "frames 6", pb::JobSpec { frames: "3-1".into(), ..Default::default() }).await.unwrap_err();
    assert_eq!(e.code(), tonic::Code::InvalidArgument);
    s1.cancel();
    s2.cancel();
    w1.await.unwrap().unwrap();
    w2.await.unwrap().unwrap();
    farm.stop.cancel();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_job_requiring_tags_stays_queued_saying_why_until_a_tagged_worker_comes() {
    let farm = start_master(None).await;
    let mut c = client(&farm.url, None).await;
    let (s1, w1) = spawn_worker(&farm.url, None, "plain", None);
    let tagged = submit_spec(&mut c, "scene", pb::JobSpec { requires: vec!["big".into()], ..Default::default() }).await.unwrap();
    // A job behind it that any worker may render is not held up.
    let plain = submit(&mut c, "scene").await.unwrap();
    wait_state(&mut c, &plain.id, pb::JobState::Done).await;
    let info = c.get_job(pb::JobId { id: tagged.id.clone() }).await.unwrap().into_inner();
    assert_eq!(info.state, pb::JobState::Queued as i32);
    assert!(info.waiting.contains("tagged big") && info.waiting.contains("connected worker"), "{:?}", info.waiting);
    assert_eq!(info.requires, vec!["big".to_string()]);
    let (s2, w2) = spawn_worker_with(&farm.url, None, "bigbox", |cfg| cfg.tags = vec!["linux".into(), "big".into()]);
    let info = wait_state(&mut c, &tagged.id, pb::JobState::Done).await;
    assert!(info.waiting.is_empty());
    let per_worker: Vec<(String, u64)> = info.stats.unwrap().buckets_per_worker.into_iter().map(|w| (w.worker, w.buckets)).collect();
    assert_eq!(per_worker, vec![("bigbox".to_string(), 12)], "only the tagged worker renders it");
    let workers = c.list_workers(pb::ListWorkersRequest {}).await.unwrap().into_inner().workers;
    let tags: Vec<(String, Vec<String>)> = workers.into_iter().map(|w| (w.name, w.tags)).collect();
    assert!(tags.contains(&("bigbox".to_string(), vec!["big".to_string(), "linux".to_string()])), "{tags:?}");
    // A malformed tag is refused at submission.
    let e = submit_spec(&mut c, "scene", pb::JobSpec { requires: vec!["no spaces".into()], ..Default::default() }).await.unwrap_err();
    assert_eq!(e.code(), tonic::Code::InvalidArgument);
    for (s, w) in [(s1, w1), (s2, w2)] {
        s.cancel();
        w.await.unwrap().unwrap();
    }
    farm.stop.cancel();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_job_after_others_waits_for_them_and_fails_naming_the_one_cancelled() {
    let farm = start_master(None).await;
    let mut c = client(&farm.url, None).await;
    // No worker yet: nothing finishes.
    let first = submit(&mut c, "scene").await.unwrap();
    let second = submit(&mut c, "scene").await.unwrap();
    let after_first = submit_spec(&mut c, "scene", pb::JobSpec { after: vec![first.id.clone()], ..Default::default() }).await.unwrap();
    let after_both = submit_spec(&mut c, "scene", pb::JobSpec { after: vec![first.id.clone(), second.id.clone()], priority: 5, ..Default::default() }).await.unwrap();
    let e = submit_spec(&mut c, "scene", pb::JobSpec { after: vec!["job-999".into()], ..Default::default() }).await.unwrap_err();
    assert_eq!(e.code(), tonic::Code::InvalidArgument);
    assert!(e.message().contains("job-999"), "{}", e.message());
    let info = c.get_job(pb::JobId { id: after_both.id.clone() }).await.unwrap().into_inner();
    assert_eq!(info.state, pb::JobState::Queued as i32);
    assert!(info.waiting.contains(&first.id) && info.waiting.contains(&second.id), "{:?}", info.waiting);
    c.cancel_job(pb::JobId { id: second.id.clone() }).await.unwrap();
    let failed = wait_state(&mut c, &after_both.id, pb::JobState::Failed).await;
    assert!(failed.error.contains(&second.id) && failed.error.contains("cancelled"), "{}", failed.error);
    assert!(failed.warnings.iter().any(|w| w.starts_with("error:") && w.contains(&second.id)), "{:?}", failed.warnings);
    let (s1, w1) = spawn_worker(&farm.url, None, "w1", None);
    wait_state(&mut c, &after_first.id, pb::JobState::Done).await;
    let f = c.get_job(pb::JobId { id: first.id.clone() }).await.unwrap().into_inner();
    assert_eq!(f.state, pb::JobState::Done as i32, "the dependency ran first");
    s1.cancel();
    w1.await.unwrap().unwrap();
    farm.stop.cancel();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_jobs_warnings_reach_get_watch_and_a_followed_log() {
    let farm = start_master(None).await;
    let mut c = client(&farm.url, None).await;
    let job = submit(&mut c, "skip").await.unwrap();
    let info = c.get_job(pb::JobId { id: job.id.clone() }).await.unwrap().into_inner();
    assert!(info.warnings.iter().any(|w| w.contains("unsupported, skipped") && w.contains("photon")), "{:?}", info.warnings);
    // Follow the log and watch the job while a worker renders it.
    let mut follow = c.job_logs(pb::JobLogsRequest { id: job.id.clone(), follow: true }).await.unwrap().into_inner();
    let mut watch = c.watch_job(pb::WatchJobRequest { id: job.id.clone(), with_pixels: false }).await.unwrap().into_inner();
    let (s1, w1) = spawn_worker(&farm.url, None, "w1", None);
    let mut followed = Vec::new();
    while let Some(l) = tokio::time::timeout(Duration::from_secs(20), follow.message()).await.unwrap().unwrap() {
        followed.push(l);
    }
    let texts: Vec<&str> = followed.iter().map(|l| l.text.as_str()).collect();
    assert!(texts.first().is_some_and(|t| t.contains("unsupported")), "{texts:?}");
    assert!(texts.iter().any(|t| t.starts_with("frame 2 done")), "{texts:?}");
    assert!(followed.windows(2).all(|w| w[1].seq == w[0].seq + 1), "each line once, in order: {texts:?}");
    let mut watched = Vec::new();
    while let Some(ev) = tokio::time::timeout(Duration::from_secs(20), watch.message()).await.unwrap().unwrap() {
        if let Some(pb::job_event::Event::Log(l)) = ev.event {
            watched.push(l.text);
        }
    }
    // Frames may be filed before the watch starts (no worker is needed for that, and they are
    // filed side by side); they end only once the worker, started after the watch, renders them.
    assert!(watched.iter().any(|t| t.starts_with("frame 2 done")), "{watched:?}");
    // Without follow: the log so far, then the end.
    let all: Vec<pb::JobLogLine> = {
        let mut s = c.job_logs(pb::JobLogsRequest { id: job.id.clone(), follow: false }).await.unwrap().into_inner();
        let mut v = Vec::new();
        while let Some(l) = s.message().await.unwrap() {
            v.push(l);
        }
        v
    };
    assert_eq!(all, followed, "the follower saw every line of the log");
    assert_eq!(c.job_logs(pb::JobLogsRequest { id: "job-404".into(), follow: false }).await.unwrap_err().code(), tonic::Code::NotFound);
    s1.cancel();
    w1.await.unwrap().unwrap();
    farm.stop.cancel();
}

/// A RIB frame of one column of two 64-pixel buckets written as a tiled TIFF (a tile per
/// bucket); the large sphere spans both, so the upper bucket sends junk to the lower one.
const TWO_TILES_RIB: &str = "##RenderMan RIB\nDisplay \"bands.tif\" \"file\" \"rgba\"\nFormat 64 128 1\nPixelSamples 2 2\nOption \"limits\" \"bucketsize\" [64 64]\n\
Projection \"perspective\" \"fov\" [40]\nTranslate 0 0 6\nWorldBegin\nLightSource \"distantlight\" 1 \"from\" [-2 3 -4] \"to\" [0 0 0]\n\
Surface \"plastic\"\nColor [0.9 0.4 0.2]\nSphere 1.6 -1.6 1.6 360\nTranslate 0.3 1.2 -1\nColor [0.2 0.5 0.9]\nSphere 0.8 -0.8 0.8 360\nWorldEnd\n";

/// `reyes render`'s bytes of a scene's first display (rendered in this process as it does).
fn render_locally(rib: &str, dir: &Path) -> Vec<u8> {
    let path = dir.join("scene.rib");
    std::fs::write(&path, rib).unwrap();
    let scene = reyes_core::scene::load(&path, &LoadOptions::default()).unwrap();
    let frame = scene.frames.into_iter().next().unwrap();
    let mut setup = frame.setup;
    let out = dir.join("reference.tif");
    setup.displays[0].path = out.clone();
    let opts = reyes_core::render::local::LocalOptions { threads: 1, keep: reyes_core::render::frame::Keep::Displays, ..Default::default() };
    let result = reyes_core::render::local::render_frame(&setup, frame.prims, &opts, &|_, _| {}).unwrap();
    result.assembly.finish(&setup).unwrap();
    std::fs::read(&out).unwrap()
}

/// Copies a folder tree (a data dir as a killed master leaves it on disk).
fn copy_tree(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap().flatten() {
        let target = to.join(entry.file_name());
        if entry.file_type().unwrap().is_dir() {
            copy_tree(&entry.path(), &target);
        } else {
            std::fs::copy(entry.path(), &target).unwrap();
        }
    }
}

/// Waits until `ok` holds of the job's state, or fails after a minute saying what it was.
async fn wait_job(c: &mut Client, id: &str, what: &str, ok: impl Fn(&pb::JobInfo, &[pb::WorkerInfo]) -> bool) -> pb::JobInfo {
    let deadline = tokio::time::Instant::now() + Duration::from_secs(60);
    loop {
        let info = c.get_job(pb::JobId { id: id.into() }).await.unwrap().into_inner();
        let workers = c.list_workers(pb::ListWorkersRequest {}).await.unwrap().into_inner().workers;
        if ok(&info, &workers) {
            return info;
        }
        assert!(tokio::time::Instant::now() < deadline, "never {what}: {info:?} {workers:?}");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

/// A shared bucket with some bands in when its master stops: the master restarted from its data
/// dir (a copy taken as a kill leaves it) renders only the bands its journal lacks — here part 0,
/// which also sends the bucket's junk to the lower bucket, and one other band — joins them with
/// the restored ones (a tiled TIFF: on the last band's worker or the master), and the image is
/// `reyes render`'s byte for byte.
///
/// The first master's bucket B(0,0) is cut in four bands (four slots, two buckets left): a
/// worker driven by hand, whose two credits are in before the job, takes part 0 and one other
/// band and never renders them; a real worker renders the other two.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_restarted_master_renders_only_the_bands_its_journal_lacks_and_gives_the_bytes_of_render() {
    let dir = tempfile::tempdir().unwrap();
    let reference = render_locally(TWO_TILES_RIB, dir.path());
    let (data_a, data_b) = (dir.path().join("a"), dir.path().join("b"));
    let start = |data: PathBuf| async move {
        let mut cfg = MasterConfig::new("127.0.0.1:0".parse().unwrap(), data);
        cfg.loader = synthetic_loader();
        // The held bands are never renewed: they must outlive the test.
        cfg.lease_timeout = Duration::from_secs(600);
        cfg.stall_timeout = None;
        let master = reyes_master::bind(cfg).await.unwrap();
        let url = format!("http://{}", master.local_addr());
        let stop = CancellationToken::new();
        let s = stop.clone();
        tokio::spawn(master.serve(async move { s.cancelled().await }));
        (url, stop)
    };
    let (url_a, stop_a) = start(data_a.clone()).await;
    let mut c = client(&url_a, None).await;
    let (holder, _held) = hand_worker_with_slots(&url_a, "holder", 2).await;
    wait_workers(&mut c, 1).await;
    let (sw, w) = spawn_worker_with(&url_a, None, "w", |cfg| cfg.threads = 2);
    wait_workers(&mut c, 2).await;
    let job = submit(&mut c, TWO_TILES_RIB).await.unwrap();
    // The holder takes part 0 first (its credits came first), then one more band; the worker the
    // two others, and then nothing is left for it (the lower bucket waits for part 0's junk).
    let before = wait_job(&mut c, &job.id, "had the two bands rendered", |info, workers| {
        info.stats.as_ref().is_some_and(|s| s.band_leases == 3) && workers.iter().any(|w| w.name == "w" && w.leases == 0)
    })
    .await;
    assert_eq!(before.buckets_done, 0);
    // A kill leaves the data dir as it is: the journal has the two bands (appended at once, synced
    // later), and the job is recorded running.
    copy_tree(&data_a, &data_b);
    let journal = reyes_master::journal::Journal::open(&data_b.join("journal")).unwrap();
    let rec = journal.load(&job.id, 0, 1, 2).unwrap().unwrap();
    drop(journal);
    let mut journaled: Vec<(u32, u32, u8, u8)> = rec.bands.iter().map(|(b, p, _)| (b.i, b.j, p.index, p.of)).collect();
    journaled.sort_unstable();
    assert_eq!(journaled.len(), 2, "{journaled:?}");
    assert!(journaled.iter().all(|&(i, j, index, of)| (i, j, of) == (0, 0, 4) && index > 0), "two bands of B(0,0), not part 0: {journaled:?}");
    sw.cancel();
    w.await.unwrap().unwrap();
    drop(holder);
    stop_a.cancel();

    let (url_b, stop_b) = start(data_b.clone()).await;
    let mut c = client(&url_b, None).await;
    // One slot: the lower bucket is not cut (fewer buckets left than slots never holds).
    let (sw, w) = spawn_worker(&url_b, None, "w-b", None);
    let info = wait_state(&mut c, &job.id, pb::JobState::Done).await;
    let st = info.stats.unwrap();
    println!("restarted: bands restored {}, bands leased again {} (+ part 0), of 4", st.bands_restored, st.band_leases);
    assert_eq!(st.bands_restored, 2, "{st:?}");
    assert_eq!(st.band_leases, 1, "only the missing band other than part 0 is leased again: {st:?}");
    assert_eq!(st.buckets_shared, 1, "the restored bucket keeps its cut; the lower one is whole: {st:?}");
    assert_eq!(st.buckets_per_worker.iter().map(|w| w.buckets).sum::<u64>(), 2, "{st:?}");
    assert!(st.junk_committed > 0, "part 0, rendered again, sends the lower bucket its junk: {st:?}");
    let out = data_b.join("jobs").join(&job.id).join("out").join(&info.outputs[0]);
    assert!(std::fs::read(&out).unwrap() == reference, "the resumed image differs from reyes render");
    sw.cancel();
    w.await.unwrap().unwrap();
    stop_b.cancel();
}

/// Waits until `n` workers are registered.
async fn wait_workers(c: &mut Client, n: usize) {
    let deadline = tokio::time::Instant::now() + Duration::from_secs(20);
    while c.list_workers(pb::ListWorkersRequest {}).await.unwrap().into_inner().workers.len() < n {
        assert!(tokio::time::Instant::now() < deadline, "{n} workers never registered");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}
