//! Unit tests of the job manager (no network): queue order, the message flow of one frame,
//! junk staging and commit, fencing, lease expiry, worker loss and restart.
#![allow(clippy::unwrap_used)] // tests: a failed unwrap is a failed test

use super::*;
use crate::store::StoredStats;
use pb::master_message::Msg as Out;
use pb::worker_message::Msg as In;
use reyes_core::filter::Filter;
use reyes_core::hider::DepthFilter;
use reyes_core::output::ImageFormat;

pub(crate) fn setup(w: u32, h: u32, bucket: u32) -> FrameSetup {
    FrameSetup::empty(w, h, bucket)
}

/// The manager settings these tests start from (one-second leases, no stall timeout, prefetch
/// 1, no early start or sharing, one active frame), on `dir`.
fn test_config(dir: &Path) -> ManagerConfig {
    ManagerConfig {
        data_dir: dir.to_path_buf(),
        lease_ttl_ms: 1000,
        stall_ttl_ms: u64::MAX,
        prefetch: 1,
        early_start_mib: 0,
        loader: core_loader(),
        failure_limits: Default::default(),
        max_active_frames: 1,
        share_parts: 0,
    }
}

fn manager(dir: &Path) -> Manager {
    manager_with_early_start(dir, 0)
}

fn manager_with_early_start(dir: &Path, early_start_mib: u32) -> Manager {
    Manager::open(ManagerConfig { early_start_mib, ..test_config(dir) }).unwrap()
}

fn record(m: &mut Manager, priority: i32) -> JobRecord {
    let (id, seq) = m.reserve_job();
    JobRecord {
        id,
        seq,
        name: "t".into(),
        scene: "s.rib".into(),
        priority,
        output: None,
        bucket_size: None,
        state: StoredState::Queued,
        frames: 1,
        frames_done: 0,
        outputs: vec![],
        error: String::new(),
        submitted_ms: 0,
        started_ms: 0,
        ended_ms: 0,
        stats: StoredStats::default(),
        owner: String::new(),
        plan: Default::default(),
        placement: Default::default(),
        log: Default::default(),
    }
}

/// A 2×2-bucket frame with one item filed in B(0,0), installed for `job`.
fn install_frame(m: &mut Manager, job: &str, filed: &[(BucketId, &'static [u8])]) {
    let items: Vec<(BucketId, Item)> = filed.iter().map(|(b, it)| (*b, Bytes::from_static(it).into())).collect();
    install_frame_items(m, job, &items);
}

/// [`install_frame`] with items that say which rows they reach.
/// The prepared frame `install` takes: `job`'s `frame` set up as `s`, its buckets filed in
/// `sched`, its image assembling in `assembly`, with what a journal `restored`.
fn prepared(job: impl Into<String>, frame: u32, s: FrameSetup, sched: Scheduler<Item>, assembly: FrameAssembly, restored: crate::journal::Resumed) -> PreparedFrame {
    let setup_bytes = Bytes::from(postcard::to_allocvec(&s).unwrap());
    PreparedFrame {
        job: job.into(),
        frame,
        setup: Arc::new(s),
        setup_bytes,
        assembly,
        file_root: PathBuf::new(),
        files: Vec::new(),
        sched,
        scene: None,
        cpu_start_ms: 0,
        messages: vec![],
        restored,
    }
}

fn install_frame_items(m: &mut Manager, job: &str, filed: &[(BucketId, Item)]) {
    install_frame_setup(m, job, filed, setup(32, 32, 16));
}

/// [`install_frame_items`] with the frame set up as `s` (32×32 pixels, 16-pixel buckets).
fn install_frame_setup(m: &mut Manager, job: &str, filed: &[(BucketId, Item)], s: FrameSetup) {
    let task = m.next_to_prepare().expect("a job to prepare");
    assert_eq!(task.job, job);
    let mut sched = Scheduler::new(2, 2, 1000);
    sched.set_stall_ttl(m.config().stall_ttl_ms);
    for (b, it) in filed {
        sched.file(*b, it.clone()).unwrap();
    }
    let assembly = FrameAssembly::new(&s, Keep::Displays);
    m.install(prepared(job, 0, s, sched, assembly, Default::default()));
}

/// Adds a job of priority 0 and returns its id.
fn queued_job(m: &mut Manager) -> String {
    let r = record(m, 0);
    let id = r.id.clone();
    m.add_job(r, None).unwrap();
    id
}

/// A manager with one queued job whose frame files one primitive in B(0,0), and workers of one
/// slot registered by `names` before the frame is installed.
fn one_bucket_job(dir: &Path, names: &[&str]) -> (Manager, String, Vec<WorkerId>) {
    let mut m = manager(dir);
    let id = queued_job(&mut m);
    let workers = names.iter().map(|n| register(&mut m, n, 1)).collect();
    install_frame(&mut m, &id, &[(BucketId::new(0, 0), b"prim-a")]);
    (m, id, workers)
}

/// A REGISTER of this build from a worker `name` with `slots` slots.
fn registration(name: &str, slots: u32) -> pb::Register {
    pb::Register {
        name: name.into(),
        cores: 1,
        memory_bytes: 1,
        build_version: reyes_proto::BUILD_VERSION.into(),
        protocol_version: reyes_proto::PROTOCOL_VERSION,
        slots,
        ..Default::default()
    }
}

fn register(m: &mut Manager, name: &str, slots: u32) -> WorkerId {
    m.register(&registration(name, slots), "test".into(), 0).unwrap().0
}

fn lease_of(out: &[pb::MasterMessage]) -> Vec<(pb::LeaseRef, u32, u32)> {
    out.iter()
        .filter_map(|m| match &m.msg {
            Some(Out::Bucket(b)) => Some((b.lease.unwrap(), b.i, b.j)),
            _ => None,
        })
        .collect()
}

/// Bucket (x0/16, y0/16)'s pixels of [`install_frame`]'s frame, encoded as a worker sends them.
fn pixels(x0: u32, y0: u32) -> EncodedRegion {
    let px = reyes_core::hider::BucketPixels { x0, y0, width: 16, height: 16, rgba: vec![[0.5; 4]; 256], z: vec![1.0; 256], aov: Vec::new() };
    reyes_core::render::frame::encode_bucket(&setup(32, 32, 16), &px)
}

fn result(l: pb::LeaseRef) -> In {
    In::Result(pb::Result { lease: Some(l), pixels: Bytes::new(), stats: Bytes::new(), render_ms: 1, peak_rss_bytes: 0 })
}

#[test]
fn jobs_run_by_priority_then_submission_order() {
    let dir = tempfile::tempdir().unwrap();
    let mut m = manager(dir.path());
    let a = record(&mut m, 0);
    let b = record(&mut m, 5);
    let c = record(&mut m, 5);
    let (ida, idb, idc) = (a.id.clone(), b.id.clone(), c.id.clone());
    for r in [a, b, c] {
        m.add_job(r, None).unwrap();
    }
    let mut order = Vec::new();
    while let Some(t) = m.next_to_prepare() {
        order.push(t.job.clone());
        // Cancelling while preparing makes install drop the frame and frees the queue.
        m.cancel(&t.job).unwrap();
        let s = setup(16, 16, 16);
        let assembly = FrameAssembly::new(&s, Keep::Displays);
        m.install(prepared(t.job, 0, s, Scheduler::new(1, 1, 1000), assembly, Default::default()));
    }
    assert_eq!(order, vec![idb, idc, ida]);
}

#[test]
fn a_frame_flows_init_bucket_prims_eob_junk_result_and_commits_junk() {
    let dir = tempfile::tempdir().unwrap();
    let (mut m, id, w) = one_bucket_job(dir.path(), &["w"]);
    let w = w[0];
    // Two credits (1 slot + prefetch 1) but only B(0,0) is ready.
    m.on_message(w, In::AskBucket(pb::AskBucket {}), None, 1);
    m.on_message(w, In::AskBucket(pb::AskBucket {}), None, 1);
    let out = m.take_outbox(w);
    assert!(matches!(out[0].msg, Some(Out::Init(_))), "INIT comes first: {out:?}");
    let leases = lease_of(&out);
    assert_eq!(leases.len(), 1);
    let (l0, i, j) = leases[0];
    assert_eq!((i, j), (0, 0));

    m.on_message(w, In::AskPrims(pb::AskPrims { lease: Some(l0) }), None, 2);
    let out = m.take_outbox(w);
    match (&out[0].msg, &out[1].msg) {
        (Some(Out::Prims(p)), Some(Out::Eob(_))) => assert_eq!(p.items, vec![Bytes::from_static(b"prim-a")]),
        other => panic!("expected PRIMS then EOB, got {other:?}"),
    }
    let junk = pb::Junk {
        lease: Some(l0),
        items: vec![pb::JunkItem { i: 1, j: 0, kind: pb::ItemKind::Grid as i32, item: Bytes::from_static(b"grid-b"), micropolygons: 12, ..Default::default() }],
    };
    m.on_message(w, In::Junk(junk), None, 3);
    m.on_message(w, In::Result(pb::Result { lease: Some(l0), pixels: Bytes::new(), stats: Bytes::new(), render_ms: 1, peak_rss_bytes: 0 }), Some(pixels(0, 0)), 4);

    // The second credit now gets B(1,0) (ties on i+j go row first), INIT not repeated.
    let out = m.take_outbox(w);
    assert!(!out.iter().any(|m| matches!(m.msg, Some(Out::Init(_)))));
    let leases = lease_of(&out);
    assert_eq!(leases.iter().map(|l| (l.1, l.2)).collect::<Vec<_>>(), vec![(1, 0)]);
    m.on_message(w, In::AskPrims(pb::AskPrims { lease: Some(leases[0].0) }), None, 5);
    let out = m.take_outbox(w);
    match &out[0].msg {
        Some(Out::Prims(p)) => assert_eq!(p.items, vec![Bytes::from_static(b"grid-b")], "committed junk reaches its bucket"),
        other => panic!("expected PRIMS, got {other:?}"),
    }
    let info = m.job_info(&id).unwrap();
    let st = info.stats.unwrap();
    assert_eq!((st.junk_grids, st.junk_micropolygons, st.junk_prims, st.junk_bytes, st.junk_committed), (1, 12, 0, 6, 1));
    assert_eq!(st.prims_sent, 2);
    assert_eq!(info.buckets_done, 1);
}

#[test]
fn a_lost_worker_loses_its_leases_and_late_messages_are_fenced() {
    let dir = tempfile::tempdir().unwrap();
    let mut m = manager(dir.path());
    let id = queued_job(&mut m);
    let a = register(&mut m, "a", 1);
    let b = register(&mut m, "b", 1);
    install_frame(&mut m, &id, &[(BucketId::new(0, 0), b"p")]);
    m.on_message(a, In::AskBucket(pb::AskBucket {}), None, 1);
    let la = lease_of(&m.take_outbox(a))[0].0;
    m.on_message(
        a,
        In::Junk(pb::Junk { lease: Some(la), items: vec![pb::JunkItem { i: 1, j: 1, kind: 1, item: Bytes::from_static(b"x"), micropolygons: 0, ..Default::default() }] }),
        None,
        2,
    );
    m.disconnect(a, 3);
    // B asks and gets the same bucket under a new lease.
    m.on_message(b, In::AskBucket(pb::AskBucket {}), None, 4);
    let (lb, i, j) = lease_of(&m.take_outbox(b))[0];
    assert_eq!((i, j), (0, 0));
    assert_ne!(lb, la);
    // A's late RESULT (as if delivered after the loss) is refused.
    m.on_message(a, result(la), Some(pixels(0, 0)), 5);
    m.on_message(b, result(lb), Some(pixels(0, 0)), 6);
    m.on_message(b, result(lb), Some(pixels(0, 0)), 7);
    let info = m.job_info(&id).unwrap();
    let st = info.stats.unwrap();
    assert_eq!(info.buckets_done, 1, "the bucket is counted once");
    assert_eq!(st.buckets_reissued, 1);
    assert_eq!(st.junk_discarded, 1, "the lost lease's junk is dropped");
    assert_eq!(st.junk_committed, 0);
    assert!(st.fenced >= 2, "late and duplicate results are fenced: {st:?}");
    assert_eq!(st.buckets_per_worker.iter().map(|w| (w.worker.as_str(), w.buckets)).collect::<Vec<_>>(), vec![("b", 1)]);
}

#[test]
fn a_result_whose_pixels_do_not_fit_its_bucket_revokes_the_lease() {
    let dir = tempfile::tempdir().unwrap();
    let mut m = manager(dir.path());
    let id = queued_job(&mut m);
    let w = register(&mut m, "w", 1);
    install_frame(&mut m, &id, &[(BucketId::new(0, 0), b"p")]);
    m.on_message(w, In::AskBucket(pb::AskBucket {}), None, 1);
    let (l, ..) = lease_of(&m.take_outbox(w))[0];
    // Another bucket's rectangle, then the right rectangle with a plane of the wrong type: each
    // time nothing is committed and the bucket goes out again under a new lease.
    let mut wrong_type = pixels(0, 0);
    wrong_type.planes[0].samples = reyes_core::output::Samples::U16(vec![0; 16 * 16 * 4]);
    let mut lease = l;
    for (k, bad) in [pixels(16, 0), wrong_type].into_iter().enumerate() {
        let now = 2 + 2 * k as u64;
        m.on_message(w, result(lease), Some(bad), now);
        assert_eq!(m.job_info(&id).unwrap().buckets_done, 0, "case {k}: nothing committed");
        m.on_message(w, In::AskBucket(pb::AskBucket {}), None, now + 1);
        let again = lease_of(&m.take_outbox(w));
        assert_eq!(again.iter().map(|l| (l.1, l.2)).collect::<Vec<_>>(), vec![(0, 0)], "case {k}: the bucket is re-issued");
        assert_ne!(again[0].0, lease);
        lease = again[0].0;
    }
    m.on_message(w, result(lease), Some(pixels(0, 0)), 10);
    assert_eq!(m.job_info(&id).unwrap().buckets_done, 1, "the good RESULT commits");
}

#[test]
fn a_silent_lease_expires_and_its_worker_is_told() {
    let dir = tempfile::tempdir().unwrap();
    let mut m = manager(dir.path());
    let id = queued_job(&mut m);
    let w = register(&mut m, "w", 1);
    install_frame(&mut m, &id, &[]);
    let now = m.now_ms();
    m.on_message(w, In::AskBucket(pb::AskBucket {}), None, now);
    let l = lease_of(&m.take_outbox(w))[0].0;
    // A heartbeat inside the timeout keeps it.
    m.on_message(w, In::Heartbeat(pb::Heartbeat { busy_slots: 1, peak_rss_bytes: 1 }), None, now + 900);
    m.expire(now + 1500);
    assert!(m.take_outbox(w).is_empty());
    m.expire(now + 2000);
    let out = m.take_outbox(w);
    assert!(out.iter().any(|x| matches!(&x.msg, Some(Out::Revoke(r)) if r.lease == Some(l))), "{out:?}");
    // Asking the prims of the dead lease gets another Revoke, never a silent hang.
    m.on_message(w, In::AskPrims(pb::AskPrims { lease: Some(l) }), None, now + 2001);
    assert!(m.take_outbox(w).iter().any(|x| matches!(x.msg, Some(Out::Revoke(_)))));
}

/// A worker that heartbeats but never gets on with its bucket (the trial's "zombie": it takes
/// buckets, then only sends heartbeats) loses the bucket at the stall timeout, and another
/// worker gets it. Before, the frame waited for as long as the zombie's stream stayed open.
#[test]
fn a_worker_alive_but_not_rendering_loses_its_bucket_at_the_stall_timeout() {
    let dir = tempfile::tempdir().unwrap();
    let mut m = Manager::open(ManagerConfig { stall_ttl_ms: 3000, ..test_config(dir.path()) }).unwrap();
    let id = queued_job(&mut m);
    let zombie = register(&mut m, "zombie", 1);
    install_frame(&mut m, &id, &[]);
    let now = m.now_ms();
    m.on_message(zombie, In::AskBucket(pb::AskBucket {}), None, now);
    let l = lease_of(&m.take_outbox(zombie))[0].0;
    let healthy = register(&mut m, "healthy", 1);
    m.on_message(healthy, In::AskBucket(pb::AskBucket {}), None, now);
    assert!(lease_of(&m.take_outbox(healthy)).is_empty(), "nothing else is ready yet");
    for t in (500..=3000).step_by(500) {
        m.on_message(zombie, In::Heartbeat(pb::Heartbeat { busy_slots: 1, peak_rss_bytes: 1 }), None, now + t);
        m.expire(now + t);
    }
    assert!(!m.take_outbox(zombie).iter().any(|x| matches!(x.msg, Some(Out::Revoke(_)))), "alive and within its allowance");
    m.on_message(zombie, In::Heartbeat(pb::Heartbeat { busy_slots: 1, peak_rss_bytes: 1 }), None, now + 3001);
    m.expire(now + 3001);
    let out = m.take_outbox(zombie);
    assert!(out.iter().any(|x| matches!(&x.msg, Some(Out::Revoke(r)) if r.lease == Some(l))), "{out:?}");
    let given = lease_of(&m.take_outbox(healthy));
    assert_eq!(given.iter().map(|(_, i, j)| (*i, *j)).collect::<Vec<_>>(), vec![(0, 0)], "the healthy worker gets B(0,0)");
}

#[test]
fn cancel_tells_the_workers_holding_its_buckets() {
    let dir = tempfile::tempdir().unwrap();
    let mut m = manager(dir.path());
    let id = queued_job(&mut m);
    let w = register(&mut m, "w", 1);
    install_frame(&mut m, &id, &[]);
    m.on_message(w, In::AskBucket(pb::AskBucket {}), None, 1);
    m.take_outbox(w);
    let info = m.cancel(&id).unwrap();
    assert_eq!(info.state, pb::JobState::Cancelled as i32);
    assert!(m.take_outbox(w).iter().any(|x| matches!(x.msg, Some(Out::Cancel(_)))));
    assert!(m.next_to_prepare().is_none());
}

#[test]
fn a_running_job_is_queued_again_after_a_restart() {
    let dir = tempfile::tempdir().unwrap();
    let id = {
        let mut m = manager(dir.path());
        let r = record(&mut m, 0);
        let id = r.id.clone();
        m.add_job(r, None).unwrap();
        install_frame(&mut m, &id, &[]);
        assert_eq!(m.job_state(&id).unwrap(), StoredState::Running);
        id
    };
    let mut m = manager(dir.path());
    assert_eq!(m.job_state(&id).unwrap(), StoredState::Queued);
    let t = m.next_to_prepare().unwrap();
    assert_eq!((t.job.as_str(), t.frame), (id.as_str(), 0));
    // New ids do not collide with stored ones.
    assert_ne!(m.reserve_job().0, id);
}

#[test]
fn a_worker_with_another_build_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let mut m = manager(dir.path());
    let reg = pb::Register { build_version: "0.0.1".into(), ..registration("old", 1) };
    let err = m.register(&reg, String::new(), 0).unwrap_err();
    assert_eq!(tonic::Status::from(err).code(), tonic::Code::FailedPrecondition);
}

#[test]
fn proc_stat_cpu_time_is_parsed_after_the_command_name() {
    let line = "1234 (re yes) (x) S 1 2 3 4 5 6 7 8 9 10 150 50 0 0 20 0 1 0 100 0 0";
    assert_eq!(parse_proc_stat_cpu_ms(line, 100), Some(2000));
    assert_eq!(parse_proc_stat_cpu_ms("garbage", 100), None);
}

#[test]
fn parking_room_follows_bucket_size_and_samples() {
    // 4×4 samples, gaussian 2 (radius 1): a 130×130-pixel sample region per 128² bucket.
    let mut s = setup(1024, 1024, 128);
    s.hider.samples_x = 4;
    s.hider.samples_y = 4;
    s.hider.filter = Filter { kind: reyes_core::filter::FilterKind::Gaussian, xwidth: 2.0, ywidth: 2.0 };
    // A parked bucket keeps 24 bytes a sample (depth, tie number, colour): 130² × 16 × 24 bytes
    // = 6.19 MiB a bucket, so three fit 24 MiB, not four: two start early, one may yield.
    assert_eq!(SAMPLE_BYTES, 24, "the parked hider's per-sample state changed: re-check the default budget and docs/scaling.md");
    assert_eq!(parking_room(&s, 24), (2, 1));
    assert_eq!(parking_room(&s, 6), (0, 0), "less than one bucket's samples: no parking");
    assert_eq!(parking_room(&s, 7), (1, 0), "one: it starts early, sampling does not yield");
    // The seed set-up (256² buckets, 258² × 16 samples, 24.4 MiB parked each).
    let mut seed = s.clone();
    seed.bucket_size = 256;
    assert_eq!(parking_room(&seed, 48), (1, 0));
    assert_eq!(parking_room(&seed, 49), (1, 1));
    // The default (80 MiB): three sets, measured within 128 MiB of worker RSS (docs/scaling.md).
    assert_eq!(parking_room(&seed, 80), (2, 1));
    assert_eq!(parking_room(&seed, 98), (3, 1), "four sets measured 141 MiB: above the target");
    // Midpoint depth and transparency keep 8 bytes more a sample: 32.5 MiB a bucket.
    seed.hider.depth_filter = DepthFilter::Midpoint;
    seed.hider.transparency = true;
    assert_eq!(parking_room(&seed, 80), (1, 1));
    assert_eq!(parking_room(&s, 0), (0, 0), "no budget, no parking");
    assert_eq!(parking_room(&setup(64, 64, 8), 1024).0, MAX_EARLY_PER_SLOT, "capped");
}

fn started(l: pb::LeaseRef) -> In {
    In::Started(pb::Started { lease: Some(l) })
}

fn forwarded(l: pb::LeaseRef) -> In {
    In::Forwarded(pb::Forwarded { lease: Some(l) })
}

fn revoked(out: &[pb::MasterMessage]) -> Vec<pb::LeaseRef> {
    out.iter()
        .filter_map(|m| match &m.msg {
            Some(Out::Revoke(r)) => r.lease,
            _ => None,
        })
        .collect()
}

/// A has rendered B(0,0) and holds B(1,0) and B(0,1) (its slot and its prefetch credit); B has
/// no credit yet. Returns (manager, job, A, B, A's leases of B(1,0) and B(0,1)).
fn two_buckets_on_one_worker(mut m: Manager) -> (Manager, String, WorkerId, WorkerId, pb::LeaseRef, pb::LeaseRef) {
    let id = queued_job(&mut m);
    let a = register(&mut m, "a", 1);
    let b = register(&mut m, "b", 1);
    install_frame(&mut m, &id, &[(BucketId::new(0, 0), b"p")]);
    m.on_message(a, In::AskBucket(pb::AskBucket {}), None, 1);
    let l00 = lease_of(&m.take_outbox(a))[0].0;
    for msg in [started(l00), forwarded(l00)] {
        m.on_message(a, msg, None, 2);
    }
    m.on_message(a, result(l00), Some(pixels(0, 0)), 3);
    m.on_message(a, In::AskBucket(pb::AskBucket {}), None, 4);
    m.on_message(a, In::AskBucket(pb::AskBucket {}), None, 4);
    let leases = lease_of(&m.take_outbox(a));
    assert_eq!(leases.iter().map(|l| (l.1, l.2)).collect::<Vec<_>>(), vec![(1, 0), (0, 1)]);
    (m, id, a, b, leases[0].0, leases[1].0)
}

#[test]
fn an_idle_worker_steals_a_final_bucket_queued_behind_a_busy_one() {
    let dir = tempfile::tempdir().unwrap();
    let (mut m, id, a, b, l10, l01) = two_buckets_on_one_worker(manager(dir.path()));
    // A renders B(1,0)'s last part, which does not yield: B(0,1) waits behind it.
    m.on_message(a, started(l10), None, 5);
    m.on_message(b, In::AskBucket(pb::AskBucket {}), None, 6);
    let moved = lease_of(&m.take_outbox(b));
    assert_eq!(moved.iter().map(|l| (l.1, l.2)).collect::<Vec<_>>(), vec![(0, 1)], "B takes B(0,1)");
    assert_ne!(moved[0].0, l01, "under a new lease");
    assert_eq!(revoked(&m.take_outbox(a)), vec![l01], "A is told to drop it");
    // A's late work under the old lease is refused; B's counts once.
    m.on_message(a, started(l01), None, 7);
    m.on_message(a, result(l01), Some(pixels(0, 16)), 8);
    m.on_message(b, In::AskPrims(pb::AskPrims { lease: Some(moved[0].0) }), None, 9);
    let out = m.take_outbox(b);
    assert!(matches!(out.last().and_then(|m| m.msg.as_ref()), Some(Out::Eob(e)) if !e.more), "the whole bucket, final: {out:?}");
    m.on_message(b, result(moved[0].0), Some(pixels(0, 16)), 10);
    let info = m.job_info(&id).unwrap();
    let st = info.stats.unwrap();
    assert_eq!(info.buckets_done, 2);
    assert_eq!((st.buckets_stolen, st.buckets_reissued), (1, 0));
    assert!(st.fenced >= 2, "{st:?}");
    assert_eq!(st.buckets_per_worker.iter().map(|w| (w.worker.as_str(), w.buckets)).collect::<Vec<_>>(), vec![("a", 1), ("b", 1)]);
}

/// Asserts that B, asking now, gets none of A's buckets (at most B(1,1), early) and A keeps them.
fn assert_nothing_moves(m: &mut Manager, id: &str, a: WorkerId, b: WorkerId) {
    m.on_message(b, In::AskBucket(pb::AskBucket {}), None, 20);
    assert!(lease_of(&m.take_outbox(b)).iter().all(|l| (l.1, l.2) == (1, 1)));
    assert!(revoked(&m.take_outbox(a)).is_empty());
    assert_eq!(m.job_info(id).unwrap().stats.unwrap().buckets_stolen, 0);
}

#[test]
fn a_bucket_its_holder_has_started_is_not_stolen() {
    let dir = tempfile::tempdir().unwrap();
    let (mut m, id, a, b, l10, l01) = two_buckets_on_one_worker(manager(dir.path()));
    m.on_message(a, started(l10), None, 5);
    m.on_message(a, started(l01), None, 5);
    assert_nothing_moves(&mut m, &id, a, b);
}

#[test]
fn a_bucket_behind_sampling_is_stolen_only_when_sampling_may_not_yield() {
    // B(1,0) forwarded and samples. With parking room, INIT lets it yield its slot to B(0,1)'s
    // last part; without (no early start), B(0,1) waits for it unless moved.
    let dir = tempfile::tempdir().unwrap();
    let (mut m, id, a, b, l10, _) = two_buckets_on_one_worker(manager_with_early_start(&dir.path().join("room"), 1));
    let init = m.active.values().next().map(|f| f.sampling_yields);
    assert_eq!(init, Some(1));
    m.on_message(a, started(l10), None, 5);
    m.on_message(a, forwarded(l10), None, 5);
    assert_nothing_moves(&mut m, &id, a, b);

    let (mut m, id, a, b, l10, l01) = two_buckets_on_one_worker(manager(&dir.path().join("none")));
    m.on_message(a, started(l10), None, 5);
    m.on_message(a, forwarded(l10), None, 5);
    m.on_message(b, In::AskBucket(pb::AskBucket {}), None, 6);
    assert_eq!(lease_of(&m.take_outbox(b)).iter().map(|l| (l.1, l.2)).collect::<Vec<_>>(), vec![(0, 1)]);
    assert_eq!(revoked(&m.take_outbox(a)), vec![l01]);
    assert_eq!(m.job_info(&id).unwrap().stats.unwrap().buckets_stolen, 1);
}

#[test]
fn a_bucket_whose_holder_is_idle_is_not_stolen() {
    let dir = tempfile::tempdir().unwrap();
    let (mut m, id, a, b, _, _) = two_buckets_on_one_worker(manager(dir.path()));
    assert_nothing_moves(&mut m, &id, a, b);
}

/// A draining worker keeps the bucket it can finish and gives back the ones it started early:
/// they wait for buckets it will not take, so as the last worker it would wait forever.
#[test]
fn a_draining_worker_gives_back_its_early_buckets_and_finishes_the_rest() {
    let dir = tempfile::tempdir().unwrap();
    let mut m = manager_with_early_start(dir.path(), 80);
    let id = queued_job(&mut m);
    let a = register(&mut m, "a", 1);
    install_frame(&mut m, &id, &[(BucketId::new(0, 0), b"p")]);
    for _ in 0..4 {
        m.on_message(a, In::AskBucket(pb::AskBucket {}), None, 1);
    }
    let leases = lease_of(&m.take_outbox(a));
    let at = |i, j| leases.iter().find(|l| (l.1, l.2) == (i, j)).map(|l| l.0);
    let (l00, l10, l01) = (at(0, 0).unwrap(), at(1, 0), at(0, 1));
    assert!(l10.is_some() && l01.is_some(), "B(1,0) and B(0,1) started early: {leases:?}");
    m.on_message(a, In::Drain(pb::Drain {}), None, 2);
    let mut back = revoked(&m.take_outbox(a));
    back.sort_by_key(|l| l.lease);
    let mut early: Vec<pb::LeaseRef> = leases.iter().filter(|l| (l.1, l.2) != (0, 0)).map(|l| l.0).collect();
    early.sort_by_key(|l| l.lease);
    assert_eq!(back, early, "every early bucket is given back, B(0,0) is kept");
    // A finishes B(0,0); the buckets it gave back go to the next worker, once each.
    m.on_message(a, result(l00), Some(pixels(0, 0)), 3);
    m.on_message(a, In::AskBucket(pb::AskBucket {}), None, 3);
    assert!(lease_of(&m.take_outbox(a)).is_empty(), "a draining worker gets nothing new");
    let c = register(&mut m, "c", 1);
    let mut done = 1;
    for t in 4..20 {
        m.on_message(c, In::AskBucket(pb::AskBucket {}), None, t);
        for (l, i, j) in lease_of(&m.take_outbox(c)) {
            m.on_message(c, result(l), Some(pixels(i * 16, j * 16)), t);
            done += 1;
        }
    }
    let st = m.job_info(&id).unwrap().stats.unwrap();
    assert_eq!(done, 4);
    assert_eq!(st.buckets_per_worker.iter().map(|w| (w.worker.as_str(), w.buckets)).collect::<Vec<_>>(), vec![("a", 1), ("c", 3)], "{st:?}");
}

fn failed(l: pb::LeaseRef, reason: &str) -> In {
    In::Failed(pb::Failed { lease: Some(l), reason: reason.into() })
}

/// Asks for a bucket as `w` and returns the lease it got (or was given since it last looked).
fn ask(m: &mut Manager, w: WorkerId, now: u64) -> Option<(pb::LeaseRef, u32, u32)> {
    m.on_message(w, In::AskBucket(pb::AskBucket {}), None, now);
    lease_of(&m.take_outbox(w)).into_iter().next()
}

#[test]
fn a_bucket_failing_on_three_workers_fails_the_job_and_the_queue_moves_on() {
    let dir = tempfile::tempdir().unwrap();
    let mut m = manager(dir.path());
    let id = queued_job(&mut m);
    let next = queued_job(&mut m);
    let workers: Vec<WorkerId> = ["a", "b", "c"].iter().map(|n| register(&mut m, n, 1)).collect();
    install_frame(&mut m, &id, &[(BucketId::new(0, 0), b"prim-a")]);
    for (k, &w) in workers.iter().enumerate() {
        let (l, i, j) = ask(&mut m, w, 1).expect("B(0,0) is offered to a worker that has not failed it");
        assert_eq!((i, j), (0, 0));
        m.on_message(w, failed(l, &format!("cannot decode item {k}")), None, 2);
        // The failed worker is told to drop the bucket (the last one's job is cancelled).
        let told = m.take_outbox(w);
        assert!(told.iter().any(|o| matches!(&o.msg, Some(Out::Revoke(r)) if r.lease == Some(l))) || k == 2, "{told:?}");
    }
    let info = m.job_info(&id).unwrap();
    assert_eq!(info.state, pb::JobState::Failed as i32);
    for part in ["B(0,0)", "3 workers", "cannot decode item 0", "cannot decode item 2", "(b)"] {
        assert!(info.error.contains(part), "{part:?} missing from {}", info.error);
    }
    assert_eq!(m.next_to_prepare().map(|t| t.job), Some(next), "the next job runs");
}

#[test]
fn a_failed_bucket_goes_to_another_worker_and_a_worker_failing_three_is_blocklisted() {
    let dir = tempfile::tempdir().unwrap();
    let (mut m, id, w) = one_bucket_job(dir.path(), &["bad", "good"]);
    let (bad, good) = (w[0], w[1]);
    let (l, ..) = ask(&mut m, bad, 1).expect("a bucket");
    m.on_message(bad, failed(l, "boom"), None, 2);
    assert!(ask(&mut m, bad, 3).is_none(), "B(0,0) is kept for a worker that has not failed it");
    let (l, i, j) = ask(&mut m, good, 4).expect("the other worker gets it");
    assert_eq!((i, j), (0, 0));
    assert_ne!(m.job_info(&id).unwrap().state, pb::JobState::Failed as i32);
    // The bad worker fails two more buckets: blocklisted, and `reyes workers` says so.
    m.on_message(good, In::AskPrims(pb::AskPrims { lease: Some(l) }), None, 5);
    m.on_message(good, result(l), Some(pixels(0, 0)), 6);
    // (it is given B(1,0) and B(0,1), credit for two).
    m.on_message(bad, In::AskBucket(pb::AskBucket {}), None, 7);
    let held = lease_of(&m.take_outbox(bad));
    assert_eq!(held.len(), 2, "{held:?}");
    for (now, (l, ..)) in [8, 9].into_iter().zip(held) {
        m.on_message(bad, failed(l, "boom"), None, now);
    }
    let infos = m.list_workers(10);
    let listed = |name: &str| infos.iter().find(|w| w.name == name).map(|w| w.blocklisted_jobs.clone()).unwrap_or_default();
    assert_eq!(listed("bad"), vec![id.clone()]);
    assert!(listed("good").is_empty());
    assert!(ask(&mut m, bad, 11).is_none(), "a blocklisted worker gets no bucket of the job");
    assert!(ask(&mut m, good, 12).is_some(), "the good worker goes on");
}

#[test]
fn undecodable_junk_discards_the_lease_and_re_renders_its_bucket_elsewhere() {
    let dir = tempfile::tempdir().unwrap();
    let (mut m, id, w) = one_bucket_job(dir.path(), &["bad", "good"]);
    let (bad, good) = (w[0], w[1]);
    let (l, ..) = ask(&mut m, bad, 1).expect("a bucket");
    m.on_message(bad, In::AskPrims(pb::AskPrims { lease: Some(l) }), None, 2);
    m.junk_undecodable(bad, l, "item 0: unexpected end of input", 3);
    // Its later messages are fenced; the bucket is re-rendered by the other worker.
    m.on_message(bad, In::Forwarded(pb::Forwarded { lease: Some(l) }), None, 4);
    let (l2, i, j) = ask(&mut m, good, 5).expect("re-issued");
    assert_eq!((i, j), (0, 0));
    assert_ne!(l2.lease, l.lease);
    assert!(m.job_info(&id).unwrap().stats.map_or(0, |s| s.fenced) >= 1, "the old lease's FORWARDED was fenced");
}

#[test]
fn buckets_of_a_job_requiring_tags_go_only_to_workers_that_have_them() {
    let dir = tempfile::tempdir().unwrap();
    let mut m = manager(dir.path());
    let plain = register(&mut m, "plain", 1);
    let mut r = record(&mut m, 0);
    r.placement.requires = vec!["big".into()];
    let id = r.id.clone();
    m.add_job(r, None).unwrap();
    assert!(m.next_to_prepare().is_none(), "no worker has the tag: the job waits");
    assert!(m.job_info(&id).unwrap().waiting.contains("tagged big"));
    let reg = pb::Register { tags: vec!["big".into()], ..registration("big", 1) };
    let big = m.register(&reg, "test".into(), 0).unwrap().0;
    install_frame(&mut m, &id, &[]);
    for w in [plain, big] {
        m.on_message(w, In::AskBucket(pb::AskBucket {}), None, 0);
    }
    assert!(lease_of(&m.take_outbox(plain)).is_empty(), "the untagged worker gets nothing");
    assert_eq!(lease_of(&m.take_outbox(big)).len(), 1);
    let bad = pb::Register { tags: vec!["a b".into()], ..registration("odd", 1) };
    assert!(m.register(&bad, "test".into(), 0).is_err(), "a malformed tag is refused");
}

#[test]
fn a_job_after_another_is_prepared_only_once_that_one_is_done() {
    let dir = tempfile::tempdir().unwrap();
    let mut m = manager(dir.path());
    let first = queued_job(&mut m);
    let mut r = record(&mut m, 10);
    r.placement.after = vec![first.clone()];
    let second = r.id.clone();
    m.add_job(r, None).unwrap();
    let mut unknown = record(&mut m, 0);
    unknown.placement.after = vec!["job-99".into()];
    assert!(m.add_job(unknown, None).is_err(), "an unknown dependency is refused");
    let t = m.next_to_prepare().unwrap();
    assert_eq!(t.job, first, "the higher priority job waits for its dependency");
    m.frame_written(&first, 0, 0, vec!["out.png".into()]);
    m.preparing = None;
    assert_eq!(m.next_to_prepare().unwrap().job, second);
    let info = m.job_info(&first).unwrap();
    assert_eq!(info.state, pb::JobState::Done as i32);
    assert!(m.job_log(&first).unwrap().iter().any(|l| l.text == "frame 1 done: out.png"));
}

fn manager_with_frames(dir: &Path, max_active_frames: u32) -> Manager {
    Manager::open(ManagerConfig { max_active_frames, ..test_config(dir) }).unwrap()
}

/// Prepares the next frame as a one-bucket 16×16 frame and installs it; returns (job, position).
fn install_next_one_bucket_frame(m: &mut Manager) -> Option<(String, u32)> {
    let t = m.next_to_prepare()?;
    let s = setup(16, 16, 16);
    let assembly = FrameAssembly::new(&s, Keep::Displays);
    let (job, frame) = (t.job.clone(), t.frame);
    m.install(prepared(t.job, t.frame, s, Scheduler::new(1, 1, 1000), assembly, Default::default()));
    Some((job, frame))
}

/// A job of `frames` frames (numbered from 1), side by side or not.
fn frame_range_job(m: &mut Manager, frames: u32, side_by_side: bool) -> String {
    let mut r = record(m, 0);
    r.frames = frames;
    r.plan = crate::frames::FramePlan::select(&(1..=frames as i32).collect::<Vec<_>>(), None).unwrap();
    r.plan.side_by_side = side_by_side;
    let id = r.id.clone();
    m.add_job(r, None).unwrap();
    id
}

/// The INIT tasks and bucket leases a worker was sent.
fn inits_and_leases(out: &[pb::MasterMessage]) -> (Vec<u64>, Vec<pb::LeaseRef>) {
    let inits = out.iter().filter_map(|m| if let Some(Out::Init(i)) = &m.msg { Some(i.task) } else { None }).collect();
    (inits, lease_of(out).into_iter().map(|l| l.0).collect())
}

#[test]
fn frames_of_a_range_render_side_by_side_on_different_workers_within_the_bound() {
    let dir = tempfile::tempdir().unwrap();
    let mut m = manager_with_frames(dir.path(), 2);
    let id = frame_range_job(&mut m, 3, true);
    let (a, b) = (register(&mut m, "a", 1), register(&mut m, "b", 1));
    assert_eq!(install_next_one_bucket_frame(&mut m), Some((id.clone(), 0)));
    assert_eq!(install_next_one_bucket_frame(&mut m), Some((id.clone(), 1)), "the second frame is filed while the first renders");
    assert!(m.next_to_prepare().is_none(), "two frames at most");
    assert_eq!(m.farm_snapshot().pending_frames, 1, "the third frame is not cut yet");
    m.on_message(a, In::AskBucket(pb::AskBucket {}), None, 1);
    m.on_message(b, In::AskBucket(pb::AskBucket {}), None, 1);
    let (ia, la) = inits_and_leases(&m.take_outbox(a));
    let (ib, lb) = inits_and_leases(&m.take_outbox(b));
    assert_eq!((la.len(), lb.len()), (1, 1), "each worker renders a frame");
    assert_ne!(la[0].task, lb[0].task, "the two frames' buckets went to different workers");
    assert_eq!((ia, ib), (vec![la[0].task], vec![lb[0].task]), "each got its frame's INIT");
    let info = m.job_info(&id).unwrap();
    let running: Vec<i32> = info.frame_states.iter().map(|f| f.state).collect();
    assert_eq!(running, vec![pb::JobState::Running as i32, pb::JobState::Running as i32, pb::JobState::Queued as i32]);
    // The second frame ends first; both are written, out of order.
    let px = reyes_core::render::frame::encode_bucket(
        &setup(16, 16, 16),
        &reyes_core::hider::BucketPixels { x0: 0, y0: 0, width: 16, height: 16, rgba: vec![[0.5; 4]; 256], z: vec![1.0; 256], aov: Vec::new() },
    );
    m.on_message(b, result(lb[0]), Some(px.clone()), 2);
    m.on_message(a, result(la[0]), Some(px), 3);
    let first = m.take_finished().unwrap();
    let second = m.take_finished().unwrap();
    assert_eq!((first.frame, second.frame), (1, 0));
    assert!(m.next_to_prepare().is_none(), "frames being written count against the bound");
    m.frame_written(&id, 1, 0, vec!["b.png".into()]);
    assert_eq!(m.job_info(&id).unwrap().frames_done, 1);
    assert_eq!(m.next_to_prepare().map(|t| t.frame), Some(2), "the last frame starts as soon as one is written");
    m.frame_written(&id, 0, 0, vec!["a.png".into()]);
    let info = m.job_info(&id).unwrap();
    assert_eq!((info.frames_done, info.state), (2, pb::JobState::Running as i32), "one frame is left");
}

/// Two frames side by side on two one-slot workers, sharing in two bands: the first frame's
/// four buckets will take both slots, so the second frame's one bucket is not in a tail of its
/// own and is leased whole (judged against all the farm's slots it would be cut in two).
#[test]
fn a_frame_behind_another_judges_its_tail_against_the_slots_left_over() {
    let dir = tempfile::tempdir().unwrap();
    let mut m = Manager::open(ManagerConfig { max_active_frames: 2, share_parts: 2, ..test_config(dir.path()) }).unwrap();
    let id = frame_range_job(&mut m, 2, true);
    let (a, b) = (register(&mut m, "a", 1), register(&mut m, "b", 1));
    let t = m.next_to_prepare().unwrap();
    let mut sched = Scheduler::new(2, 2, 1000);
    for (bucket, item) in one_item_per_bucket() {
        sched.file(bucket, item).unwrap();
    }
    let s = setup(32, 32, 16);
    let assembly = FrameAssembly::new(&s, Keep::Displays);
    m.install(prepared(t.job, t.frame, s, sched, assembly, Default::default()));
    let t = m.next_to_prepare().unwrap();
    let mut sched = Scheduler::new(1, 1, 1000);
    sched.file(BucketId::new(0, 0), Item { bytes: Bytes::from_static(b"prim"), reach: None }).unwrap();
    let s = setup(16, 16, 16);
    let assembly = FrameAssembly::new(&s, Keep::Displays);
    m.install(prepared(t.job, t.frame, s, sched, assembly, Default::default()));
    m.on_message(a, In::AskBucket(pb::AskBucket {}), None, 1);
    m.on_message(b, In::AskBucket(pb::AskBucket {}), None, 1);
    let got: Vec<(u64, u32)> = [a, b]
        .iter()
        .flat_map(|&w| m.take_outbox(w))
        .filter_map(|o| match o.msg {
            Some(Out::Bucket(b)) => Some((b.lease.unwrap().task, b.parts)),
            _ => None,
        })
        .collect();
    assert_eq!(got.len(), 2, "{got:?}");
    assert!(got.iter().all(|&(_, parts)| parts == 0), "both leased whole: {got:?}");
    assert_eq!(m.job_info(&id).unwrap().stats.unwrap().buckets_shared, 0);
}

#[test]
fn frames_that_depend_on_each_other_render_one_after_another() {
    let dir = tempfile::tempdir().unwrap();
    let mut m = manager_with_frames(dir.path(), 4);
    let id = frame_range_job(&mut m, 2, false);
    assert_eq!(install_next_one_bucket_frame(&mut m), Some((id.clone(), 0)));
    assert!(m.next_to_prepare().is_none(), "a frame may read the maps the one before writes");
}

#[test]
fn a_tagged_job_and_another_job_render_at_once_each_on_its_workers() {
    let dir = tempfile::tempdir().unwrap();
    let mut m = manager_with_frames(dir.path(), 4);
    let plain = register(&mut m, "plain", 1);
    let reg = pb::Register { tags: vec!["big".into()], ..registration("big", 1) };
    let big = m.register(&reg, "test".into(), 0).unwrap().0;
    let mut r = record(&mut m, 5);
    r.placement.requires = vec!["big".into()];
    let tagged = r.id.clone();
    m.add_job(r, None).unwrap();
    let other = queued_job(&mut m);
    assert_eq!(install_next_one_bucket_frame(&mut m).map(|f| f.0), Some(tagged.clone()));
    assert_eq!(install_next_one_bucket_frame(&mut m).map(|f| f.0), Some(other.clone()), "the other job does not wait for the tagged job's frame");
    for w in [plain, big] {
        m.on_message(w, In::AskBucket(pb::AskBucket {}), None, 0);
    }
    let (_, lp) = inits_and_leases(&m.take_outbox(plain));
    let (_, lb) = inits_and_leases(&m.take_outbox(big));
    assert_eq!((lp.len(), lb.len()), (1, 1));
    let task_of = |job: &str| m.active.values().find(|a| a.job == job).map(|a| a.task);
    assert_eq!(Some(lb[0].task), task_of(&tagged), "the tagged worker takes the tagged (higher priority) job");
    assert_eq!(Some(lp[0].task), task_of(&other), "the untagged worker renders the other job meanwhile");
}

#[test]
fn concurrent_uploads_of_one_token_cannot_pass_its_quota_together() {
    let dir = tempfile::tempdir().unwrap();
    let mut m = manager(dir.path());
    m.reserve_upload("tok", 60, 100).unwrap();
    assert_eq!(m.owner_quota_usage("tok"), 60);
    let e = m.reserve_upload("tok", 60, 100).unwrap_err();
    assert_eq!(tonic::Status::from(e).code(), tonic::Code::ResourceExhausted, "the second upload's bytes would pass the quota");
    m.reserve_upload("other", 60, 100).unwrap();
    m.release_upload("tok", 60);
    m.reserve_upload("tok", 60, 100).unwrap();
}

#[test]
fn log_lines_between_stored_records_survive_a_restart() {
    let dir = tempfile::tempdir().unwrap();
    let id;
    {
        let mut m = manager(dir.path());
        id = queued_job(&mut m);
        // Logged without a state change: the record is not stored again.
        m.log(&id, Level::Warning, "bucket 3,4 failed on worker w: it went silent holding it; re-issued");
        m.journal.flush();
    }
    let m = manager(dir.path());
    let lines: Vec<String> = m.job_log(&id).unwrap().into_iter().map(|l| l.text).collect();
    assert_eq!(lines, ["queued", "bucket 3,4 failed on worker w: it went silent holding it; re-issued"]);
}

#[test]
fn buckets_restored_after_a_restart_reach_watchers_then_and_later() {
    let dir = tempfile::tempdir().unwrap();
    let id;
    {
        let mut m = manager(dir.path());
        id = queued_job(&mut m);
        let w = register(&mut m, "w", 1);
        install_frame(&mut m, &id, &[]);
        m.on_message(w, In::AskBucket(pb::AskBucket {}), None, 1);
        let (l, _, _) = lease_of(&m.take_outbox(w))[0];
        let px = pixels(0, 0);
        let encoded = Bytes::from(postcard::to_allocvec(&px).unwrap());
        m.on_message(w, In::Result(pb::Result { lease: Some(l), pixels: encoded, stats: Bytes::new(), render_ms: 1, peak_rss_bytes: 0 }), Some(px), 2);
        m.journal.flush();
    }
    // The restarted master files the frame again and resumes it from the journal.
    let mut m = manager(dir.path());
    let t = m.next_to_prepare().unwrap();
    let s = setup(32, 32, 16);
    let mut sched = Scheduler::new(2, 2, 1000);
    let mut assembly = FrameAssembly::new(&s, Keep::Displays);
    let restored = crate::journal::resume_frame(&t.journal, &id, 0, &s, &mut sched, &mut assembly);
    assert_eq!(restored.shown.len(), 1, "B(0,0) was finished before the restart");
    let mut events = m.subscribe();
    m.install(prepared(id.clone(), 0, s, sched, assembly, restored));
    let mut seen = Vec::new();
    while let Ok(ev) = events.try_recv() {
        if let Some(pb::job_event::Event::Bucket(b)) = &ev.1.event {
            seen.push((b.i, b.j, b.worker.clone(), b.width));
        }
    }
    assert_eq!(seen, vec![(0, 0, "restored".to_string(), 16)], "a watcher of the frame sees the restored bucket");
    let later = m.restored_buckets(&id);
    assert_eq!(later.len(), 1, "and one subscribing later gets it");
    assert!(!later[0].pixels.is_empty(), "with its pixels, for the mosaic");
}

/// Rows `first..end` of bucket (x0/16, y0/16) of [`install_frame`]'s frame, as a worker sends a
/// shared bucket's band.
fn band_pixels(x0: u32, y0: u32, (first, end): (u32, u32)) -> EncodedRegion {
    let n = (16 * (end - first)) as usize;
    let px = reyes_core::hider::BucketPixels { x0, y0: y0 + first, width: 16, height: end - first, rgba: vec![[0.5; 4]; n], z: vec![1.0; n], aov: Vec::new() };
    reyes_core::render::frame::encode_bucket_band(&setup(32, 32, 16), &px)
}

/// A manager on `dir` sharing the tail in two bands.
fn sharing_manager(dir: &Path) -> Manager {
    Manager::open(ManagerConfig { share_parts: 2, ..test_config(dir) }).unwrap()
}

/// Four one-slot workers registered.
fn four_workers(m: &mut Manager) -> Vec<WorkerId> {
    ["a", "b", "c", "d"].iter().map(|n| register(m, n, 1)).collect()
}

/// A manager sharing the tail in two bands, a queued job and four one-slot workers.
fn sharing_in_two(dir: &Path) -> (Manager, String, Vec<WorkerId>) {
    let mut m = sharing_manager(dir);
    let id = queued_job(&mut m);
    let workers = four_workers(&mut m);
    (m, id, workers)
}

/// Every worker of [`sharing_in_two`] asks for work and the first finishes B(0,0) (leased whole)
/// with `b00`: B(1,0) is then cut in two bands on the second and third workers, B(0,1)'s part 0
/// is on the fourth and its part 1 waits for a free slot.
fn cut_tail(m: &mut Manager, workers: &[WorkerId], b00: EncodedRegion) {
    for &w in workers {
        m.on_message(w, In::AskBucket(pb::AskBucket {}), None, 1);
    }
    let first = lease_of(&m.take_outbox(workers[0]));
    m.on_message(workers[0], encoded_result(first[0].0, &b00), Some(b00), 2);
}

/// One item filed in each bucket of the 2×2 frame: a bucket with no work is never cut into bands.
fn one_item_per_bucket() -> Vec<(BucketId, Item)> {
    [(0, 0, b"prim-a"), (1, 0, b"prim-b"), (0, 1, b"prim-c"), (1, 1, b"prim-d")]
        .map(|(i, j, bytes): (u32, u32, &'static [u8; 6])| (BucketId::new(i, j), Item { bytes: Bytes::from_static(bytes), reach: None }))
        .to_vec()
}

/// [`sharing_in_two`] with one item filed in each bucket of a frame set up as `s`, then
/// [`cut_tail`] with B(0,0) done (its pixels a uniform grey).
fn tail_in_two(dir: &Path, s: FrameSetup) -> (Manager, String, Vec<WorkerId>) {
    let (mut m, id, workers) = sharing_in_two(dir);
    let b00 = grey_bucket(&s, 0);
    install_frame_setup(&mut m, &id, &one_item_per_bucket(), s);
    cut_tail(&mut m, &workers, b00);
    (m, id, workers)
}

/// The top-row bucket at `x0` of a frame set up as `s` (16-pixel buckets), uniformly grey,
/// encoded as a worker sends a whole bucket.
fn grey_bucket(s: &FrameSetup, x0: u32) -> EncodedRegion {
    let px = reyes_core::hider::BucketPixels { x0, y0: 0, width: 16, height: 16, rgba: vec![[0.25; 4]; 256], z: vec![1.0; 256], aov: Vec::new() };
    reyes_core::render::frame::encode_bucket(s, &px)
}

/// [`setup`] writing a TIFF tiled in its 16-pixel buckets.
fn tiled_setup() -> FrameSetup {
    let mut tiled = setup(32, 32, 16);
    tiled.displays[0].path = "out.tif".into();
    tiled.displays[0].format = ImageFormat::Tiff;
    tiled.displays[0].tile = 16;
    tiled
}

#[test]
fn the_tail_is_shared_in_bands_whose_results_make_one_bucket() {
    let dir = tempfile::tempdir().unwrap();
    let (mut m, id, workers) = sharing_in_two(dir.path());
    install_frame_items(&mut m, &id, &one_item_per_bucket());
    for &w in &workers {
        m.on_message(w, In::AskBucket(pb::AskBucket {}), None, 1);
    }
    // (lease, (i, j), (part, parts)) of each BUCKET sent.
    type Leased = (pb::LeaseRef, (u32, u32), (u32, u32));
    let parts = |out: &[pb::MasterMessage]| -> Vec<Leased> {
        out.iter()
            .filter_map(|m| match &m.msg {
                Some(Out::Bucket(b)) => Some((b.lease.unwrap(), (b.i, b.j), (b.part, b.parts))),
                _ => None,
            })
            .collect()
    };
    // Four buckets left for four slots: B(0,0) goes whole.
    let first = parts(&m.take_outbox(workers[0]));
    assert_eq!(first.iter().map(|p| (p.1, p.2)).collect::<Vec<_>>(), vec![((0, 0), (0, 0))]);
    m.on_message(workers[0], result(first[0].0), Some(pixels(0, 0)), 2);
    // Then fewer buckets than slots: B(1,0) is cut in two, its second band goes to the next idle
    // worker before B(0,1) (cut too).
    let got: Vec<_> = workers[1..].iter().map(|&w| parts(&m.take_outbox(w))).collect();
    let flat: Vec<_> = got.iter().flatten().map(|p| (p.1, p.2)).collect();
    assert_eq!(flat, vec![((1, 0), (0, 2)), ((1, 0), (1, 2)), ((0, 1), (0, 2))], "{got:?}");
    let (b0, b1) = (got[0][0].0, got[1][0].0);
    // A band of the wrong rows is refused (its lease revoked, the band re-issued).
    m.on_message(workers[2], result(b1), Some(band_pixels(16, 0, (0, 8))), 3);
    assert!(revoked(&m.take_outbox(workers[2])).contains(&b1));
    m.on_message(workers[0], In::AskBucket(pb::AskBucket {}), None, 4);
    let again = parts(&m.take_outbox(workers[0]));
    assert_eq!(again.iter().map(|p| (p.1, p.2)).collect::<Vec<_>>(), vec![((1, 0), (1, 2))], "the lost band is leased again, to another worker");
    m.on_message(workers[1], result(b0), Some(band_pixels(16, 0, (0, 8))), 5);
    assert_eq!(m.job_info(&id).unwrap().buckets_done, 1, "half a bucket is not a bucket");
    m.on_message(workers[0], result(again[0].0), Some(band_pixels(16, 0, (8, 16))), 6);
    let info = m.job_info(&id).unwrap();
    assert_eq!(info.buckets_done, 2, "both bands in: B(1,0) is done, once");
    assert_eq!(info.stats.unwrap().buckets_per_worker.iter().map(|w| w.buckets).sum::<u64>(), 2);
}

#[test]
fn a_bucket_is_never_cut_into_more_bands_than_its_rows() {
    // 32×33 pixels in 16-pixel buckets: the last row of buckets is one pixel high.
    assert_eq!(super::bands_for(&setup(32, 33, 16), 4), 1);
    assert_eq!(super::bands_for(&setup(32, 35, 16), 4), 3);
    assert_eq!(super::bands_for(&setup(32, 32, 16), 4), 4);
    assert_eq!(super::bands_for(&setup(32, 32, 16), 0), 0);
}

#[test]
fn a_band_is_sent_only_the_items_that_reach_its_rows() {
    let dir = tempfile::tempdir().unwrap();
    let (mut m, id, workers) = sharing_in_two(dir.path());
    // B(1,0) holds rows 0..16; cut in two, its bands are rows 0..8 and 8..16.
    let item = |bytes: &'static [u8], reach| Item { bytes: Bytes::from_static(bytes), reach };
    install_frame_items(
        &mut m,
        &id,
        &[
            (BucketId::new(0, 0), item(b"prim-a", None)),
            (BucketId::new(1, 0), item(b"top", Some((-1.5, 6.0)))),
            (BucketId::new(1, 0), item(b"bottom", Some((9.0, 20.0)))),
            (BucketId::new(1, 0), item(b"anywhere", None)),
            (BucketId::new(1, 0), item(b"both", Some((7.0, 9.0)))),
        ],
    );
    cut_tail(&mut m, &workers, pixels(0, 0));
    let bands: Vec<pb::LeaseRef> = workers[1..3].iter().map(|&w| lease_of(&m.take_outbox(w))[0].0).collect();
    let sent = |m: &mut Manager, w: WorkerId, l: pb::LeaseRef| -> Vec<Bytes> {
        m.on_message(w, In::AskPrims(pb::AskPrims { lease: Some(l) }), None, 3);
        m.take_outbox(w)
            .into_iter()
            .filter_map(|o| match o.msg {
                Some(Out::Prims(p)) => Some(p.items),
                _ => None,
            })
            .flatten()
            .collect()
    };
    let part0 = sent(&mut m, workers[1], bands[0]);
    assert_eq!(part0, ["top", "bottom", "anywhere", "both"].map(|s| Bytes::from_static(s.as_bytes())), "part 0 renders the bucket's junk: it gets everything");
    let part1 = sent(&mut m, workers[2], bands[1]);
    assert_eq!(part1, ["bottom", "anywhere", "both"].map(|s| Bytes::from_static(s.as_bytes())), "the lower band is spared the item that reaches only the upper rows");
}

/// Once all bands of a tiled TIFF's shared bucket but one are in, the one still rendering is
/// sent the others (BAND, under its own lease); holding them all, it sends the whole bucket,
/// joined and compressed on the worker, and the master takes that as the bucket's RESULT
/// instead of joining (LZW) the tile itself. Whichever band ends last.
#[test]
fn the_last_band_of_a_tiled_shared_bucket_is_sent_the_others_and_may_send_the_bucket_joined() {
    let tiled = tiled_setup();
    let band = |first, end| {
        let n = (16 * (end - first)) as usize;
        let px = reyes_core::hider::BucketPixels { x0: 16, y0: first, width: 16, height: end - first, rgba: vec![[0.25; 4]; n], z: vec![1.0; n], aov: Vec::new() };
        reyes_core::render::frame::encode_bucket_band(&tiled, &px)
    };
    let joined = reyes_core::output::join_bands(&[band(0, 8), band(8, 16)], &tiled.displays).unwrap();
    assert_eq!(joined, grey_bucket(&tiled, 16), "joined bands are the whole bucket's encoding");
    for first_in in [1usize, 0] {
        let dir = tempfile::tempdir().unwrap();
        let (mut m, id, workers) = tail_in_two(dir.path(), tiled.clone());
        // B(1,0) is cut in two: part 0 on workers[1], part 1 on workers[2].
        let holders = [workers[1], workers[2]];
        let leases = [lease_of(&m.take_outbox(holders[0]))[0].0, lease_of(&m.take_outbox(holders[1]))[0].0];
        let (early, late) = (first_in, 1 - first_in);
        let early_band = band(if early == 0 { 0 } else { 8 }, if early == 0 { 8 } else { 16 });
        let early_bytes = Bytes::from(postcard::to_allocvec(&early_band).unwrap());
        m.on_message(
            holders[early],
            In::Result(pb::Result { lease: Some(leases[early]), pixels: early_bytes.clone(), stats: Bytes::new(), render_ms: 1, peak_rss_bytes: 0 }),
            Some(early_band),
            3,
        );
        let sent: Vec<pb::Band> = m
            .take_outbox(holders[late])
            .into_iter()
            .filter_map(|o| match o.msg {
                Some(Out::Band(b)) => Some(b),
                _ => None,
            })
            .collect();
        assert_eq!(sent, vec![pb::Band { lease: Some(leases[late]), pixels: early_bytes }], "band {late}'s holder is sent band {early} under its own lease");
        assert_eq!(m.job_info(&id).unwrap().buckets_done, 1, "half a bucket is not a bucket");
        // The late band joins both into the whole bucket's tile: accepted as B(1,0)'s RESULT.
        m.on_message(holders[late], result(leases[late]), Some(joined.clone()), 4);
        assert!(revoked(&m.take_outbox(holders[late])).is_empty(), "the joined bucket fits");
        assert_eq!(m.job_info(&id).unwrap().buckets_done, 2, "both bands in: B(1,0) is done");
    }
}

/// A last band leased after every other band is in is sent them right after its BUCKET.
#[test]
fn a_last_band_leased_after_the_others_are_in_is_sent_them_with_its_bucket() {
    let tiled = tiled_setup();
    let dir = tempfile::tempdir().unwrap();
    let (mut m, _id, workers) = tail_in_two(dir.path(), tiled.clone());
    // B(1,0) in two bands on workers[1] and [2]; B(0,1)'s part 0 on workers[3], its part 1 not
    // leased yet (no slot free).
    let _ = (m.take_outbox(workers[1]), m.take_outbox(workers[2]));
    let b01 = lease_of(&m.take_outbox(workers[3]))[0];
    assert_eq!((b01.1, b01.2), (0, 1));
    let px = reyes_core::hider::BucketPixels { x0: 0, y0: 16, width: 16, height: 8, rgba: vec![[0.25; 4]; 128], z: vec![1.0; 128], aov: Vec::new() };
    let upper = reyes_core::render::frame::encode_bucket_band(&tiled, &px);
    let upper_bytes = Bytes::from(postcard::to_allocvec(&upper).unwrap());
    m.on_message(workers[3], In::Result(pb::Result { lease: Some(b01.0), pixels: upper_bytes.clone(), stats: Bytes::new(), render_ms: 1, peak_rss_bytes: 0 }), Some(upper), 3);
    // workers[0] asks again and gets B(0,1)'s lower band, and with it the upper one.
    m.on_message(workers[0], In::AskBucket(pb::AskBucket {}), None, 4);
    let out = m.take_outbox(workers[0]);
    let lower = out.iter().find_map(|o| match &o.msg {
        Some(Out::Bucket(b)) if (b.i, b.j, b.part, b.parts) == (0, 1, 1, 2) => b.lease,
        _ => None,
    });
    let lower = lower.expect("B(0,1)'s lower band leased");
    let bands: Vec<&pb::Band> = out
        .iter()
        .filter_map(|o| match &o.msg {
            Some(Out::Band(b)) => Some(b),
            _ => None,
        })
        .collect();
    assert_eq!(bands, vec![&pb::Band { lease: Some(lower), pixels: upper_bytes }]);
}

/// A whole bucket's pixels from a band whose other bands are not all in is refused (its lease
/// revoked), not taken as the bucket.
#[test]
fn a_joined_bucket_from_a_band_before_the_others_are_in_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let (mut m, id, workers) = tail_in_two(dir.path(), setup(32, 32, 16));
    let part0 = lease_of(&m.take_outbox(workers[1]))[0].0;
    m.on_message(workers[1], result(part0), Some(pixels(16, 0)), 3);
    assert!(revoked(&m.take_outbox(workers[1])).contains(&part0));
    assert_eq!(m.job_info(&id).unwrap().buckets_done, 1);
}

/// Without a tiled display (a PNG), the master joins bands itself: nothing is sent to the last
/// band (joining plain samples is a copy).
#[test]
fn bands_of_an_untiled_display_are_not_sent_to_the_last_band() {
    let dir = tempfile::tempdir().unwrap();
    let (mut m, _id, workers) = tail_in_two(dir.path(), setup(32, 32, 16));
    let part1 = lease_of(&m.take_outbox(workers[2]))[0].0;
    let _ = m.take_outbox(workers[1]);
    m.on_message(workers[2], result(part1), Some(band_pixels(16, 0, (8, 16))), 3);
    assert!(!m.take_outbox(workers[1]).iter().any(|o| matches!(o.msg, Some(Out::Band(_)))));
}

/// A RESULT as a worker sends it: the pixels encoded in the message too (what the journal
/// keeps).
fn encoded_result(l: pb::LeaseRef, band: &EncodedRegion) -> In {
    In::Result(pb::Result { lease: Some(l), pixels: Bytes::from(postcard::to_allocvec(band).unwrap()), stats: Bytes::new(), render_ms: 1, peak_rss_bytes: 0 })
}

/// [`tail_in_two`]'s master restarted on `dir`: the job's frame (set up as `s`, its items
/// filed again) resumed from the journal, and four one-slot workers asking for work. Returns
/// each worker's BUCKETs as (lease, (i, j), (part, parts)) and BANDs.
#[allow(clippy::type_complexity)]
fn restarted_in_two(dir: &Path, id: &str, s: FrameSetup) -> (Manager, Vec<WorkerId>, Vec<Vec<(pb::LeaseRef, (u32, u32), (u32, u32))>>, Vec<Vec<pb::Band>>) {
    let mut m = sharing_manager(dir);
    let t = m.next_to_prepare().expect("the running job is prepared again");
    let mut sched = Scheduler::new(2, 2, 1000);
    for (b, item) in one_item_per_bucket() {
        sched.file(b, item).unwrap();
    }
    let mut assembly = FrameAssembly::new(&s, Keep::Displays);
    let restored = crate::journal::resume_frame(&t.journal, id, 0, &s, &mut sched, &mut assembly);
    m.install(prepared(id, 0, s, sched, assembly, restored));
    let workers = four_workers(&mut m);
    let (mut buckets, mut bands) = (Vec::new(), Vec::new());
    for &w in &workers {
        m.on_message(w, In::AskBucket(pb::AskBucket {}), None, 10);
    }
    for &w in &workers {
        let out = m.take_outbox(w);
        buckets.push(
            out.iter()
                .filter_map(|o| match &o.msg {
                    Some(Out::Bucket(b)) => Some((b.lease.unwrap(), (b.i, b.j), (b.part, b.parts))),
                    _ => None,
                })
                .collect(),
        );
        bands.push(
            out.into_iter()
                .filter_map(|o| match o.msg {
                    Some(Out::Band(b)) => Some(b),
                    _ => None,
                })
                .collect(),
        );
    }
    (m, workers, buckets, bands)
}

/// A shared bucket's band that was in when the master stopped is journaled: the restarted master
/// leases only the missing band (here part 0, whose junk was never committed: from ready, as
/// before), keeps the restored band, and joins both into the bucket when part 0 is in.
#[test]
fn a_restarted_master_leases_only_the_bands_missing_from_its_journal() {
    let dir = tempfile::tempdir().unwrap();
    let s = setup(32, 32, 16);
    let lower = band_pixels(16, 0, (8, 16));
    let id = {
        let (mut m, id, workers) = tail_in_two(dir.path(), s.clone());
        let part1 = lease_of(&m.take_outbox(workers[2]))[0].0;
        m.on_message(workers[2], encoded_result(part1, &lower), Some(lower.clone()), 3);
        m.journal.flush();
        id
    };
    let (mut m, workers, buckets, _) = restarted_in_two(dir.path(), &id, s);
    let b10: Vec<_> = buckets.iter().enumerate().flat_map(|(k, got)| got.iter().filter(|b| b.1 == (1, 0)).map(move |b| (k, b.0, b.2))).collect();
    assert_eq!(b10.iter().map(|b| b.2).collect::<Vec<_>>(), vec![(0, 2)], "B(1,0): only part 0 is leased again, still one of two");
    let a = m.active.values().next().unwrap();
    let kept: Vec<_> = a.bands[&BucketId::new(1, 0)].iter().map(|(r, _)| r.clone()).collect();
    assert_eq!(kept, vec![lower], "the restored band is kept as an arriving one is");
    let info = m.job_info(&id).unwrap();
    let st = info.stats.unwrap();
    assert_eq!((info.buckets_done, st.buckets_restored, st.bands_restored), (1, 1, 1));
    let (k, part0, _) = b10[0];
    m.on_message(workers[k], encoded_result(part0, &band_pixels(16, 0, (0, 8))), Some(band_pixels(16, 0, (0, 8))), 11);
    assert!(revoked(&m.take_outbox(workers[k])).is_empty(), "part 0 fits");
    assert_eq!(m.job_info(&id).unwrap().buckets_done, 2, "part 0 and the restored band make B(1,0)");
    assert!(!m.active.values().next().unwrap().bands.contains_key(&BucketId::new(1, 0)), "joined: its bands are dropped");
    m.journal.flush();
    let rec = m.journal.load(&id, 0, 2, 2).unwrap().unwrap();
    assert!(rec.bands.is_empty(), "the joined bucket's record supersedes its bands in the journal");
}

/// Part 0 of a tiled TIFF's shared bucket was in when the master stopped: the restarted master
/// leases the other band alone (the bucket's junk is committed) and sends it the restored band
/// (BAND, as journaled), so that its worker joins the tile as without the restart.
#[test]
fn a_restored_band_is_sent_to_the_last_bands_worker_to_join_the_tile() {
    let dir = tempfile::tempdir().unwrap();
    let tiled = tiled_setup();
    let band = |first: u32, end: u32| {
        let n = (16 * (end - first)) as usize;
        let px = reyes_core::hider::BucketPixels { x0: 16, y0: first, width: 16, height: end - first, rgba: vec![[0.25; 4]; n], z: vec![1.0; n], aov: Vec::new() };
        reyes_core::render::frame::encode_bucket_band(&tiled, &px)
    };
    let upper = band(0, 8);
    let id = {
        let (mut m, id, workers) = tail_in_two(dir.path(), tiled.clone());
        let part0 = lease_of(&m.take_outbox(workers[1]))[0].0;
        m.on_message(workers[1], forwarded(part0), None, 3);
        m.on_message(workers[1], encoded_result(part0, &upper), Some(upper.clone()), 3);
        m.journal.flush();
        id
    };
    let (mut m, workers, buckets, bands) = restarted_in_two(dir.path(), &id, tiled.clone());
    let b10: Vec<_> = buckets.iter().enumerate().flat_map(|(k, got)| got.iter().filter(|b| b.1 == (1, 0)).map(move |b| (k, b.0, b.2))).collect();
    assert_eq!(b10.iter().map(|b| b.2).collect::<Vec<_>>(), vec![(1, 2)], "B(1,0): only part 1 is leased again");
    let (k, part1, _) = b10[0];
    let upper_bytes = Bytes::from(postcard::to_allocvec(&upper).unwrap());
    assert_eq!(bands[k], vec![pb::Band { lease: Some(part1), pixels: upper_bytes }], "its worker is sent the restored part 0");
    assert!(bands.iter().enumerate().all(|(o, b)| o == k || b.is_empty()));
    let joined = reyes_core::output::join_bands(&[upper, band(8, 16)], &tiled.displays).unwrap();
    m.on_message(workers[k], result(part1), Some(joined), 11);
    assert!(revoked(&m.take_outbox(workers[k])).is_empty(), "the joined tile fits");
    let info = m.job_info(&id).unwrap();
    let st = info.stats.unwrap();
    assert_eq!((info.buckets_done, st.bands_restored, st.buckets_joined_on_workers, st.band_leases), (2, 1, 1, 1 + 1), "B(1,0)'s part 1 and B(0,1)'s");
}

/// Bucket (i, j) of a frame set up as `s` (16-pixel buckets), uniformly grey, as its worker
/// encodes it: whole when `parts` is 0, else band `part` of `parts`.
fn grey_part(s: &FrameSetup, (i, j): (u32, u32), (part, parts): (u32, u32)) -> EncodedRegion {
    let (first, end) = (16 * part).checked_div(parts).zip((16 * (part + 1)).checked_div(parts)).unwrap_or((0, 16));
    let n = (16 * (end - first)) as usize;
    let px = reyes_core::hider::BucketPixels { x0: 16 * i, y0: 16 * j + first, width: 16, height: end - first, rgba: vec![[0.25; 4]; n], z: vec![1.0; n], aov: Vec::new() };
    if parts == 0 { reyes_core::render::frame::encode_bucket(s, &px) } else { reyes_core::render::frame::encode_bucket_band(s, &px) }
}

/// A worker's JOINED for `j`: its bands joined as the worker does.
fn worker_joined(s: &FrameSetup, j: &pb::Join) -> (In, Option<EncodedRegion>) {
    let bands: Vec<EncodedRegion> = j.bands.iter().map(|b| postcard::from_bytes(b).unwrap()).collect();
    let region = reyes_core::output::join_bands(&bands, &s.displays).unwrap();
    let pixels = Bytes::from(postcard::to_allocvec(&region).unwrap());
    (In::Joined(pb::Joined { task: j.task, i: j.i, j: j.j, pixels, error: String::new() }), Some(region))
}

/// The JOINs in a worker's outbox.
fn joins_of(out: &[pb::MasterMessage]) -> Vec<pb::Join> {
    out.iter()
        .filter_map(|o| match &o.msg {
            Some(Out::Join(j)) => Some(j.clone()),
            _ => None,
        })
        .collect()
}

/// [`tail_in_two`] on a tiled TIFF where B(1,0)'s part 0 is in first and part 1's RESULT (its
/// band alone) reaches the master before the BAND reached part 1's worker. Returns the JOIN sent.
fn last_band_before_its_band(dir: &Path) -> (Manager, String, Vec<WorkerId>, pb::Join) {
    let tiled = tiled_setup();
    let (mut m, id, workers) = tail_in_two(dir, tiled.clone());
    let part0 = lease_of(&m.take_outbox(workers[1]))[0].0;
    let part1 = lease_of(&m.take_outbox(workers[2]))[0].0;
    let (upper, lower) = (grey_part(&tiled, (1, 0), (0, 2)), grey_part(&tiled, (1, 0), (1, 2)));
    m.on_message(workers[1], encoded_result(part0, &upper), Some(upper), 3);
    m.on_message(workers[2], encoded_result(part1, &lower), Some(lower), 4);
    let out = m.take_outbox(workers[2]);
    assert!(revoked(&out).is_empty(), "the band fits");
    let joins = joins_of(&out);
    assert_eq!(joins.len(), 1, "the last band's worker is sent the bands to join: {out:?}");
    (m, id, workers, joins[0].clone())
}

/// What the master writes for B(1,0) of [`last_band_before_its_band`] joining it itself.
fn master_join_of_b10() -> Bytes {
    let tiled = tiled_setup();
    let joined = reyes_core::output::join_bands(&[grey_part(&tiled, (1, 0), (0, 2)), grey_part(&tiled, (1, 0), (1, 2))], &tiled.displays).unwrap();
    Bytes::from(postcard::to_allocvec(&joined).unwrap())
}

/// B(1,0)'s done record in the journal, if any.
fn journaled_b10(m: &Manager, id: &str) -> Option<Bytes> {
    m.journal.flush();
    let rec = m.journal.load(id, 0, 2, 2).unwrap().unwrap();
    rec.done.into_iter().find(|(b, _)| *b == BucketId::new(1, 0)).map(|(_, p)| p)
}

/// Every worker asks for work and renders whatever it is leased (grey), answering JOINs as a
/// worker does, except JOINs of `held`, until nothing more is sent.
fn render_the_rest(m: &mut Manager, workers: &[WorkerId], held: BucketId, mut now: u64) {
    let s = tiled_setup();
    loop {
        let mut busy = false;
        for &w in workers {
            m.on_message(w, In::AskBucket(pb::AskBucket {}), None, now);
            for o in m.take_outbox(w) {
                match o.msg {
                    Some(Out::Bucket(b)) => {
                        let px = grey_part(&s, (b.i, b.j), (b.part, b.parts));
                        m.on_message(w, encoded_result(b.lease.unwrap(), &px), Some(px), now);
                        busy = true;
                    }
                    Some(Out::Join(j)) if BucketId::new(j.i, j.j) != held => {
                        let (joined, region) = worker_joined(&s, &j);
                        m.on_message(w, joined, region, now);
                        busy = true;
                    }
                    _ => {}
                }
                now += 1;
            }
        }
        if !busy {
            return;
        }
    }
}

/// The last band of a tiled TIFF's shared bucket in before the BANDs reached its worker: the
/// master does not join (LZW) the tile but sends that worker the bands (JOIN); the bucket is
/// not done, nor the frame finished, until JOINED, whose pixels become the bucket's.
#[test]
fn a_last_band_in_before_its_bands_is_joined_by_its_worker_and_the_frame_waits_for_it() {
    let dir = tempfile::tempdir().unwrap();
    let (mut m, id, workers, join) = last_band_before_its_band(dir.path());
    assert_eq!((join.i, join.j, join.bands.len()), (1, 0, 2));
    let joined_on_workers = |m: &Manager| m.job_info(&id).unwrap().stats.unwrap().buckets_joined_on_workers;
    assert!(m.active.values().all(|a| a.joins.contains_key(&BucketId::new(1, 0))), "B(1,0) waits for its join");
    assert_eq!(joined_on_workers(&m), 0);
    assert!(journaled_b10(&m, &id).is_none(), "no done record before JOINED");
    render_the_rest(&mut m, &workers, BucketId::new(1, 0), 5);
    let before = joined_on_workers(&m);
    assert!(m.take_finished().is_none(), "the frame is not written while a join is pending");
    assert!(m.active.values().all(|a| a.sched.is_finished()), "every other bucket is done");
    let (joined, region) = worker_joined(&tiled_setup(), &join);
    m.on_message(workers[2], joined, region, 100);
    assert_eq!(joined_on_workers(&m), before + 1, "counted as joined on a worker");
    assert_eq!(journaled_b10(&m, &id), Some(master_join_of_b10()), "the worker's join is journaled once, as the master's would be");
    assert!(m.take_finished().is_some(), "JOINED finished the frame");
}

/// A join that does not come back — the worker leaves, answers an error, sends pixels that do
/// not fit the bucket, or never answers within a lease's time to live — is done by the master
/// from the bands it holds, with the same bytes.
#[test]
fn a_join_the_worker_does_not_deliver_is_done_by_the_master() {
    for how in ["leaves", "error", "misfit", "silent"] {
        let dir = tempfile::tempdir().unwrap();
        let (mut m, id, workers, join) = last_band_before_its_band(dir.path());
        match how {
            "leaves" => m.disconnect(workers[2], 5),
            "silent" => {
                // Alive, but it never answers: the master waits a lease's time to live.
                m.expire(5);
                assert!(m.active.values().any(|a| !a.joins.is_empty()), "not yet");
                let deadline = m.active.values().flat_map(|a| a.joins.values().map(|p| p.deadline_ms)).max().unwrap();
                assert!(m.next_expiry_ms().is_some_and(|t| t <= deadline), "the driver wakes for it");
                m.expire(deadline);
            }
            "error" => m.on_message(workers[2], In::Joined(pb::Joined { task: join.task, i: 1, j: 0, pixels: Bytes::new(), error: "no setup".into() }), None, 5),
            _ => {
                let band = grey_part(&tiled_setup(), (1, 0), (1, 2));
                m.on_message(
                    workers[2],
                    In::Joined(pb::Joined { task: join.task, i: 1, j: 0, pixels: Bytes::from(postcard::to_allocvec(&band).unwrap()), error: String::new() }),
                    Some(band),
                    5,
                );
            }
        }
        let info = m.job_info(&id).unwrap();
        let st = info.stats.unwrap();
        assert_eq!((info.buckets_done, st.buckets_joined_on_workers), (2, 0), "{how}: the master joined B(1,0)");
        // Credited to the last band's worker ("c"), named even when it has left.
        let credited: Vec<(&str, u64)> = st.buckets_per_worker.iter().map(|w| (w.worker.as_str(), w.buckets)).collect();
        assert!(credited.contains(&("c", 1)) && credited.iter().all(|w| !w.0.is_empty()), "{how}: {credited:?}");
        assert_eq!(journaled_b10(&m, &id), Some(master_join_of_b10()), "{how}");
        assert!(m.active.values().all(|a| a.joins.is_empty()), "{how}");
        // A late JOINED changes nothing.
        let (joined, region) = worker_joined(&tiled_setup(), &join);
        m.on_message(workers[3], joined, region, 6);
        assert_eq!(m.job_info(&id).unwrap().buckets_done, 2, "{how}");
    }
}

/// A master stopped while a worker joined a shared bucket has every band in its journal and no
/// record of the bucket: the restarted master joins them itself instead of starting over.
#[test]
fn a_restarted_master_joins_the_bands_of_a_bucket_whose_join_was_pending() {
    let dir = tempfile::tempdir().unwrap();
    let id = {
        let (m, id, _workers, _join) = last_band_before_its_band(dir.path());
        m.journal.flush();
        id
    };
    let (m, _workers, buckets, _) = restarted_in_two(dir.path(), &id, tiled_setup());
    assert!(buckets.iter().flatten().all(|b| b.1 != (1, 0) && b.1 != (0, 0)), "B(0,0) and B(1,0) are not rendered again: {buckets:?}");
    let info = m.job_info(&id).unwrap();
    assert_eq!((info.buckets_done, info.stats.unwrap().buckets_restored), (2, 2));
    assert_eq!(journaled_b10(&m, &id), Some(master_join_of_b10()), "joined at resume and journaled as done");
}

#[test]
fn a_scene_whose_shaders_bake_is_accepted_but_an_imager_that_bakes_is_refused_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("baker.sl"), "light baker() { if (1 > 0) { bake3d(\"x.ptc\", \"\", Ps, Ns, \"Cl\", Cl); } }\n").unwrap();
    let rib = "Format 8 8 1\nDisplay \"x.tif\" \"file\" \"rgba\"\nWorldBegin\nLightSource \"baker\" 1\nSphere 1 -1 1 360\nWorldEnd\n";
    std::fs::write(dir.path().join("bake.rib"), rib).unwrap();
    let (scene, _) = load_scene(&core_loader(), &dir.path().join("bake.rib"), dir.path(), None, None).unwrap();
    assert!(scene.frames[0].setup.bakes(), "the light's bake3d() is seen");
    // What an imager bakes is not gathered: refused, naming the scene, the shader and its file.
    std::fs::write(dir.path().join("flat.sl"), "imager flat() { bake(\"x.bake\", s, t, Ci); }\n").unwrap();
    std::fs::write(dir.path().join("imager.rib"), rib.replace("WorldBegin", "Imager \"flat\"\nWorldBegin")).unwrap();
    let e = load_scene(&core_loader(), &dir.path().join("imager.rib"), dir.path(), None, None).unwrap_err().to_string();
    assert!(e.contains("imager.rib") && e.contains("Imager shader \"flat\"") && e.contains("flat.sl") && e.contains("bake()") && e.contains("reyes render"), "{e}");
    assert!(!e.contains(&dir.path().display().to_string()), "paths are the job's own: {e}");
}

/// BAKED carrying `points` points (7 floats each, no channel) into `file`, all of value `v`.
fn baked(l: pb::LeaseRef, file: &str, v: f32, points: usize) -> In {
    let b = reyes_core::pointcloud::Baked {
        clouds: vec![reyes_core::pointcloud::BakedCloud { file: file.into(), channels: vec![], data: (0..points * 7).map(|k| v + k as f32).collect() }],
        flat: vec![],
    };
    In::Baked(pb::Baked { lease: Some(l), data: Bytes::from(postcard::to_allocvec(&b).unwrap()) })
}

/// The frame of `job` being rendered.
fn active_of<'a>(m: &'a mut Manager, job: &str) -> &'a mut ActiveFrame {
    m.active.values_mut().find(|a| a.job == job).unwrap()
}

#[test]
fn baked_points_of_a_failed_or_fenced_lease_are_dropped_and_only_the_accepted_leases_kept() {
    let dir = tempfile::tempdir().unwrap();
    let (mut m, id, w) = one_bucket_job(dir.path(), &["a"]);
    let a = w[0];
    let (l0, ..) = ask(&mut m, a, 1).unwrap();
    m.on_message(a, baked(l0, "x.ptc", 100.0, 3), None, 2);
    assert_eq!(active_of(&mut m, &id).bakes.staged_leases(), 1, "staged under its lease");
    // The lease fails: its points go with it; what it sends later is fenced.
    m.on_message(a, In::Failed(pb::Failed { lease: Some(l0), reason: "boom".into() }), None, 3);
    assert_eq!(active_of(&mut m, &id).bakes.staged_leases(), 0);
    let fenced_before = m.job_info(&id).unwrap().stats.unwrap().fenced;
    m.on_message(a, baked(l0, "x.ptc", 200.0, 3), None, 4);
    m.on_message(a, result(l0), Some(pixels(0, 0)), 5);
    assert_eq!(m.job_info(&id).unwrap().stats.unwrap().fenced, fenced_before + 2, "the late BAKED and RESULT are fenced");
    assert_eq!(active_of(&mut m, &id).bakes.staged_leases(), 0);
    assert!(active_of(&mut m, &id).bakes.files().is_empty(), "nothing of the dead lease is kept");
    // Another worker renders the bucket again: its points are kept once its RESULT is in.
    let b = register(&mut m, "b", 1);
    m.on_message(b, In::AskBucket(pb::AskBucket {}), None, 6);
    let (l1, i, j) = lease_of(&m.take_outbox(b))[0];
    assert_eq!((i, j), (0, 0));
    m.on_message(b, baked(l1, "x.ptc", 300.0, 2), None, 7);
    m.on_message(b, baked(l1, "x.ptc", 400.0, 1), None, 7);
    assert!(active_of(&mut m, &id).bakes.files().is_empty(), "staged, not kept, before the RESULT");
    m.on_message(b, result(l1), Some(pixels(0, 0)), 8);
    let frame = active_of(&mut m, &id);
    assert_eq!(frame.bakes.files(), ["x.ptc"]);
    let (name, cloud, _) = frame.bakes.take().take_baked().pop().unwrap();
    assert_eq!(name, "x.ptc");
    assert_eq!(cloud.len(), 3, "the accepted lease's three points, none of the failed one's");
    assert!(cloud.data.iter().all(|&v| v >= 300.0), "{:?}", cloud.data);
}

#[test]
fn a_baked_file_named_outside_the_job_fails_the_job_naming_it_and_undecodable_points_fail_the_lease() {
    let dir = tempfile::tempdir().unwrap();
    let (mut m, id, w) = one_bucket_job(dir.path(), &["w"]);
    let w = w[0];
    let (l0, ..) = ask(&mut m, w, 1).unwrap();
    m.on_message(w, In::Baked(pb::Baked { lease: Some(l0), data: Bytes::from_static(b"\xff\xff\xff") }), None, 2);
    assert!(m.active.values().any(|a| a.job == id && a.sched.lease_info(LeaseId(l0.lease)).is_none()), "the lease is revoked");
    m.on_message(w, In::AskBucket(pb::AskBucket {}), None, 3);
    let (l1, ..) = lease_of(&m.take_outbox(w))[0];
    m.on_message(w, baked(l1, "../../escape.ptc", 1.0, 1), None, 4);
    let info = m.job_info(&id).unwrap();
    assert_eq!(info.state, pb::JobState::Failed as i32);
    assert!(info.error.contains("\"../../escape.ptc\"") && info.error.contains("output folder"), "{}", info.error);
}
