//! End-to-end farm tests with real processes on 127.0.0.1 (`reyes master`, `reyes worker`,
//! `reyes submit`...).
//!
//! The scenes are in `tests/scenes/farm/`: `spheres.rib` (160×120, 80 buckets, large primitives
//! that spill right and down, an archive to upload), `spheres_big.rib` (the same, slow enough to
//! cancel or join mid-job), `spheres_blur.rib` (motion blur and depth of field) and `bad.rib`
//! (a located error); the shading-language scenes are written into temporary folders by the
//! tests that use them.

#![allow(clippy::unwrap_used)] // tests: a failed unwrap is a failed test

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

const REYES: &str = env!("CARGO_BIN_EXE_reyes");

fn scene(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/scenes/farm").join(name)
}

/// A child process killed when dropped.
struct Proc(Child);

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

struct Master {
    proc: Proc,
    url: String,
    data: PathBuf,
    token: Option<String>,
}

fn start_master(data: &Path, token: Option<&str>) -> Master {
    start_master_at(data, token, "127.0.0.1:0")
}

/// A master listening on `listen` (a fixed port, to restart it where its clients left it).
fn start_master_at(data: &Path, token: Option<&str>, listen: &str) -> Master {
    start_master_with(data, token, listen, &[])
}

/// A master with extra options (`--early-start-mib 80` for the tests of early start).
fn start_master_with(data: &Path, token: Option<&str>, listen: &str, extra: &[&str]) -> Master {
    std::fs::create_dir_all(data).unwrap();
    let addr_file = data.join("addr");
    let _ = std::fs::remove_file(&addr_file);
    let mut cmd = Command::new(REYES);
    cmd.args(["master", "--listen", listen, "--lease-timeout", "2", "--addr-file"])
        .arg(&addr_file)
        .arg("--data-dir")
        .arg(data.join("master"))
        .args(extra)
        .env_remove("REYES_TOKEN")
        .stdout(Stdio::null())
        .stderr(Stdio::null());
    if let Some(t) = token {
        cmd.args(["--token", t]);
    }
    let proc = Proc(cmd.spawn().unwrap());
    let deadline = Instant::now() + Duration::from_secs(20);
    let addr = loop {
        if let Ok(a) = std::fs::read_to_string(&addr_file) {
            break a;
        }
        assert!(Instant::now() < deadline, "master did not start");
        std::thread::sleep(Duration::from_millis(20));
    };
    Master { proc, url: format!("http://{addr}"), data: data.to_path_buf(), token: token.map(String::from) }
}

impl Master {
    fn cmd(&self, args: &[&str]) -> Command {
        let mut c = Command::new(REYES);
        c.args(args).env("REYES_MASTER", &self.url).env_remove("REYES_TOKEN");
        if let Some(t) = &self.token {
            c.env("REYES_TOKEN", t);
        }
        c
    }
    fn run(&self, args: &[&str]) -> Output {
        self.cmd(args).current_dir(&self.data).output().unwrap()
    }
    fn worker(&self, name: &str, extra: &[&str]) -> Proc {
        let mut args = vec!["worker", "--threads", "1", "--name", name];
        args.extend_from_slice(extra);
        Proc(self.cmd(&args).stdout(Stdio::null()).stderr(Stdio::null()).spawn().unwrap())
    }
    fn submit(&self, scene: &Path, extra: &[&str]) -> String {
        let mut args = vec!["submit", scene.to_str().unwrap()];
        args.extend_from_slice(extra);
        let out = self.run(&args);
        assert!(out.status.success(), "submit failed: {}", String::from_utf8_lossy(&out.stderr));
        String::from_utf8_lossy(&out.stdout).lines().next().unwrap_or_default().trim().to_string()
    }
    /// Waits (20 s at most) until `n` workers are registered.
    fn wait_workers(&self, n: usize) {
        let deadline = Instant::now() + Duration::from_secs(20);
        while worker_rows(self).len() < n {
            assert!(Instant::now() < deadline, "the workers did not register");
            std::thread::sleep(Duration::from_millis(20));
        }
    }
    fn job(&self, id: &str) -> String {
        String::from_utf8_lossy(&self.run(&["job", id]).stdout).into_owned()
    }
    fn wait_state(&self, id: &str, state: &str, within: Duration) -> String {
        let deadline = Instant::now() + within;
        loop {
            let j = self.job(id);
            if j.lines().next().is_some_and(|l| l.contains(&format!("  {state}  "))) {
                return j;
            }
            assert!(Instant::now() < deadline, "job {id} never became {state}:\n{j}");
            std::thread::sleep(Duration::from_millis(50));
        }
    }
    fn fetch(&self, id: &str, out: &Path) {
        let o = self.run(&["fetch", id, "-o", out.to_str().unwrap()]);
        assert!(o.status.success(), "fetch failed: {}", String::from_utf8_lossy(&o.stderr));
    }
}

/// `reyes render scene -o out` (the single-process reference).
fn render_reference(scene: &Path, out: &Path) -> Vec<u8> {
    let o = Command::new(REYES).arg("render").arg(scene).arg("-o").arg(out).output().unwrap();
    assert!(o.status.success(), "reyes render failed: {}", String::from_utf8_lossy(&o.stderr));
    std::fs::read(out).unwrap()
}

/// Bucket counts per worker from `reyes job` ("worker NAME: N buckets").
fn buckets_per_worker(job: &str) -> Vec<(String, u64)> {
    job.lines()
        .filter_map(|l| {
            let rest = l.trim().strip_prefix("worker ")?;
            let (name, n) = rest.split_once(": ")?;
            Some((name.to_string(), n.strip_suffix(" buckets")?.parse().ok()?))
        })
        .collect()
}

fn stat(job: &str, key: &str) -> u64 {
    // The first `key N` (log lines quoted in the report may also hold the word).
    job.split_whitespace().collect::<Vec<_>>().windows(2).filter(|w| w[0] == key).find_map(|w| w[1].parse().ok()).unwrap_or(0)
}

/// Junk bytes from `reyes job` ("junk: P primitives, G grids, B bytes; ...").
fn junk_bytes(job: &str) -> u64 {
    job.lines().find_map(|l| l.trim().strip_prefix("junk: ")).and_then(|l| l.split(", ").nth(2)).and_then(|b| b.split_whitespace().next()).and_then(|n| n.parse().ok()).unwrap_or(0)
}

/// The spheres scene is 160×120 in 16-pixel buckets.
const SPHERES_BUCKETS: u64 = 10 * 8;

#[test]
fn a_wrong_token_is_refused_by_clients_and_workers() {
    let dir = tempfile::tempdir().unwrap();
    let m = start_master(dir.path(), Some("right"));
    let out = Command::new(REYES).args(["jobs", "--master", &m.url, "--token", "wrong"]).env_remove("REYES_TOKEN").output().unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("unauthenticated"), "{}", String::from_utf8_lossy(&out.stderr));
    let out = Command::new(REYES).args(["jobs", "--master", &m.url]).env_remove("REYES_TOKEN").output().unwrap();
    assert!(!out.status.success(), "a missing token must be refused too");
    // A worker with the wrong token gives up at once instead of retrying forever.
    let mut w = Command::new(REYES)
        .args(["worker", "--master", &m.url, "--token", "wrong", "--threads", "1"])
        .env_remove("REYES_TOKEN")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(10);
    let status = loop {
        if let Some(s) = w.try_wait().unwrap() {
            break s;
        }
        assert!(Instant::now() < deadline, "worker kept running with a wrong token");
        std::thread::sleep(Duration::from_millis(20));
    };
    assert!(!status.success());
    let mut err = String::new();
    w.stderr.take().unwrap().read_to_string(&mut err).unwrap();
    assert!(err.contains("refused") || err.contains("nauthenticated"), "{err}");
    let ok = m.run(&["jobs"]);
    assert!(ok.status.success(), "{}", String::from_utf8_lossy(&ok.stderr));
}

#[test]
fn a_bad_rib_is_refused_with_its_location() {
    let dir = tempfile::tempdir().unwrap();
    let m = start_master(dir.path(), None);
    let out = m.run(&["submit", scene("bad.rib").to_str().unwrap()]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("invalid argument"), "{err}");
    // file:line:col, relative to the scene folder.
    let loc = err.split("bad.rib:").nth(1).unwrap_or_else(|| panic!("no location in {err}"));
    let mut parts = loc.split(':');
    assert_eq!(parts.next().and_then(|l| l.parse::<u32>().ok()), Some(5), "{err}");
    assert!(parts.next().is_some_and(|c| c.parse::<u32>().is_ok()), "{err}");
    assert!(!err.contains("/jobs/"), "the master's own paths must not leak: {err}");
}

#[test]
fn farm_output_is_byte_identical_to_render_for_1_2_and_5_workers() {
    let dir = tempfile::tempdir().unwrap();
    let reference = render_reference(&scene("spheres.rib"), &dir.path().join("ref.tif"));
    for n in [1usize, 2, 5] {
        // Early start on (off by default): its parts, parking and late junk must not change a byte.
        let m = start_master_with(&dir.path().join(format!("n{n}")), None, "127.0.0.1:0", &["--early-start-mib", "80"]);
        let _workers: Vec<Proc> = (0..n).map(|k| m.worker(&format!("w{k}"), &[])).collect();
        let out = dir.path().join(format!("farm{n}.tif"));
        let o = m.run(&["submit", scene("spheres.rib").to_str().unwrap(), "--wait", "-o", out.to_str().unwrap()]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        assert!(std::fs::read(&out).unwrap() == reference, "{n} workers: output differs from reyes render");
        let job = m.job("job-1");
        let counts = buckets_per_worker(&job);
        assert_eq!(counts.iter().map(|c| c.1).sum::<u64>(), SPHERES_BUCKETS, "{job}");
        assert!(junk_bytes(&job) > 0, "large primitives must spill into later buckets: {job}");
        let forwarded = job.split("junk forwarded early ").nth(1).and_then(|r| r.split_whitespace().next()).and_then(|v| v.parse::<u64>().ok());
        assert_eq!(forwarded, Some(SPHERES_BUCKETS), "every bucket commits its junk before its RESULT: {job}");
        if n > 1 {
            assert!(stat(&job, "early") > 0, "several workers start buckets early (and the bytes above are unchanged): {job}");
        }
    }
}

#[test]
fn a_tiled_tiff_from_the_farm_is_byte_identical_to_render() {
    // 64-pixel buckets: each bucket is a TIFF tile compressed by its worker.
    let dir = tempfile::tempdir().unwrap();
    let scene = scene("spheres_tiled.rib");
    let check = Command::new(REYES).arg("check").arg(&scene).output().unwrap();
    let report = String::from_utf8_lossy(&check.stdout);
    assert!(check.status.success() && report.contains("0 error(s), 0 warning(s)"), "{report}");
    let reference = render_reference(&scene, &dir.path().join("ref.tif"));
    let m = start_master(&dir.path().join("m"), None);
    let _workers: Vec<Proc> = (0..2).map(|k| m.worker(&format!("w{k}"), &[])).collect();
    let out = dir.path().join("farm.tif");
    let o = m.run(&["submit", scene.to_str().unwrap(), "--wait", "-o", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(std::fs::read(&out).unwrap() == reference, "tiled output differs from reyes render");
    let mut d = tiff::decoder::Decoder::new(std::fs::File::open(&out).unwrap()).unwrap();
    assert_eq!(d.get_chunk_type(), tiff::decoder::ChunkType::Tile);
    assert_eq!(d.chunk_dimensions(), (64, 64));
    assert_eq!(d.dimensions().unwrap(), (160, 120));
}

/// Sharing the frame's tail (`--share-parts`, on by default): once fewer buckets than worker
/// slots are left, each bucket leased is cut into bands of rows leased on their own. The bands'
/// RESULTs, joined by the master or, for a tiled TIFF, by part 0's worker once the master has
/// sent it the other bands (the tile compressed there), must give the bytes of `reyes render`,
/// with blur and depth of field too, and each bucket must count once.
#[test]
fn buckets_of_the_tail_shared_in_bands_among_workers_give_the_bytes_of_render() {
    let dir = tempfile::tempdir().unwrap();
    // The tiled scene has 3×2 buckets of 64 pixels: with four slots all but the first two are
    // shared. The blurred one has 80 buckets of 16.
    for (name, workers, buckets, parts) in [("spheres_tiled.rib", 4, 6, "4"), ("spheres_blur.rib", 6, SPHERES_BUCKETS, "3")] {
        let reference = render_reference(&scene(name), &dir.path().join(format!("ref-{name}.tif")));
        let m = start_master_with(&dir.path().join(name), None, "127.0.0.1:0", &["--share-parts", parts]);
        let _workers: Vec<Proc> = (0..workers).map(|k| m.worker(&format!("w{k}"), &[])).collect();
        // Every worker registered first, so that the tail is judged against all their slots.
        m.wait_workers(workers);
        let out = dir.path().join(format!("farm-{name}.tif"));
        let o = m.run(&["submit", scene(name).to_str().unwrap(), "--wait", "-o", out.to_str().unwrap()]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        assert!(std::fs::read(&out).unwrap() == reference, "{name}: output with shared buckets differs from reyes render");
        let job = m.job("job-1");
        assert!(stat(&job, "shared") >= 1, "{name}: no bucket was shared: {job}");
        assert_eq!(buckets_per_worker(&job).iter().map(|c| c.1).sum::<u64>(), buckets, "{name}: a shared bucket counts once: {job}");
        assert_eq!(stat(&job, "re-issued"), 0, "{job}");
    }
}

#[test]
fn a_worker_killed_mid_job_is_replaced_and_the_output_is_unchanged() {
    let dir = tempfile::tempdir().unwrap();
    let reference = render_reference(&scene("spheres.rib"), &dir.path().join("ref.tif"));
    // Four reproducible kill points (after INIT, mid-PRIMS, after JUNK before RESULT, after
    // FORWARDED — its junk already committed — before RESULT) and one real SIGKILL while
    // rendering.
    let kills: [&[&str]; 5] = [&["--die-after-init"], &["--die-after-prims", "2"], &["--die-after-junk", "1", "--junk-batch-kib", "1"], &["--die-after-forwarded"], &[]];
    for (k, flags) in kills.iter().enumerate() {
        let m = start_master(&dir.path().join(format!("k{k}")), None);
        let mut doomed = m.worker("doomed", flags);
        let id = m.submit(&scene("spheres.rib"), &[]);
        if flags.is_empty() {
            // Let it get going, then SIGKILL it.
            let deadline = Instant::now() + Duration::from_secs(20);
            while !m.job(&id).contains("worker doomed") {
                assert!(Instant::now() < deadline);
                std::thread::sleep(Duration::from_millis(10));
            }
            doomed.0.kill().unwrap();
        } else {
            let s = doomed.0.wait().unwrap();
            assert_eq!(s.code(), Some(137), "the crash hook fired");
        }
        let _rescue = m.worker("rescue", &[]);
        let job = m.wait_state(&id, "done", Duration::from_secs(60));
        let out = dir.path().join(format!("k{k}.tif"));
        m.fetch(&id, &out);
        assert!(std::fs::read(&out).unwrap() == reference, "kill {flags:?}: output differs");
        let counts = buckets_per_worker(&job);
        assert_eq!(counts.iter().map(|c| c.1).sum::<u64>(), SPHERES_BUCKETS, "no bucket counted twice: {job}");
        assert!(stat(&job, "re-issued") >= 1 || flags.is_empty(), "{job}");
    }
}

#[test]
fn a_blurred_scene_on_the_farm_is_byte_identical_to_render_with_1_2_and_5_workers_and_a_killed_one() {
    // Motion blur (a moving and a deforming sphere) and depth of field: blurred grids and their
    // swept, lens-widened bounds go through bucket filing, junk and several workers' hiders.
    let dir = tempfile::tempdir().unwrap();
    let blurred = scene("spheres_blur.rib");
    let reference = render_reference(&blurred, &dir.path().join("ref.tif"));
    let sharp = render_reference(&scene("spheres.rib"), &dir.path().join("sharp.tif"));
    assert!(reference != sharp, "the blurred scene renders differently from the sharp one");
    for n in [1usize, 2, 5] {
        let m = start_master(&dir.path().join(format!("n{n}")), None);
        let _workers: Vec<Proc> = (0..n).map(|k| m.worker(&format!("w{k}"), &[])).collect();
        let out = dir.path().join(format!("farm{n}.tif"));
        let o = m.run(&["submit", blurred.to_str().unwrap(), "--wait", "-o", out.to_str().unwrap()]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        assert!(std::fs::read(&out).unwrap() == reference, "{n} workers: blurred output differs from reyes render");
        assert!(junk_bytes(&m.job("job-1")) > 0, "moving geometry spills into later buckets");
    }
    // A worker dying mid-bucket (after part of its primitives, and after some junk), replaced.
    let kills: [&[&str]; 2] = [&["--die-after-prims", "2"], &["--die-after-junk", "1", "--junk-batch-kib", "1"]];
    for (k, flags) in kills.iter().enumerate() {
        let m = start_master(&dir.path().join(format!("k{k}")), None);
        let mut doomed = m.worker("doomed", flags);
        let id = m.submit(&blurred, &[]);
        assert_eq!(doomed.0.wait().unwrap().code(), Some(137), "the crash hook fired");
        let _rescue = m.worker("rescue", &[]);
        let job = m.wait_state(&id, "done", Duration::from_secs(120));
        let out = dir.path().join(format!("k{k}.tif"));
        m.fetch(&id, &out);
        assert!(std::fs::read(&out).unwrap() == reference, "kill {flags:?}: blurred output differs");
        assert!(stat(&job, "re-issued") >= 1, "{job}");
    }
}

#[test]
fn buckets_stuck_behind_a_slow_worker_are_stolen_and_the_output_is_unchanged() {
    let dir = tempfile::tempdir().unwrap();
    let reference = render_reference(&scene("spheres.rib"), &dir.path().join("ref.tif"));
    let m = start_master(&dir.path().join("m"), None);
    // The slow worker takes a bucket and a prefetched one; while it dawdles over the first's last
    // part, the fast ones run out of ready work and take the second.
    let _slow = m.worker("slow", &["--slow-last-part-ms", "150"]);
    let _fast: Vec<Proc> = (0..2).map(|k| m.worker(&format!("fast{k}"), &[])).collect();
    let out = dir.path().join("farm.tif");
    let o = m.run(&["submit", scene("spheres.rib").to_str().unwrap(), "--wait", "-o", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(std::fs::read(&out).unwrap() == reference, "output differs from reyes render");
    let job = m.job("job-1");
    assert!(stat(&job, "stolen") >= 1, "{job}");
    assert_eq!(stat(&job, "re-issued"), 0, "a steal is not a loss: {job}");
    let counts = buckets_per_worker(&job);
    assert_eq!(counts.iter().map(|c| c.1).sum::<u64>(), SPHERES_BUCKETS, "no bucket counted twice: {job}");
}

/// SIGTERM drains the farm's only worker mid-job: it finishes what it can, gives back the buckets
/// it started early, and leaves; a worker that joins later finishes the job, with the bytes of
/// `reyes render` and no bucket counted twice. (The deadlock this guards against, early buckets
/// waiting for a bucket nobody takes, depends on timing here; the manager's unit test
/// `a_draining_worker_gives_back_its_early_buckets_and_finishes_the_rest` pins it.)
#[test]
fn the_only_worker_drained_mid_job_leaves_and_a_later_one_finishes_identically() {
    let dir = tempfile::tempdir().unwrap();
    let reference = render_reference(&scene("spheres.rib"), &dir.path().join("ref.tif"));
    let m = start_master_with(&dir.path().join("m"), None, "127.0.0.1:0", &["--early-start-mib", "80"]);
    // Slow last parts keep the job going while the worker is stopped; one worker with credits to
    // spare starts waiting buckets early.
    let mut leaving = m.worker("leaving", &["--slow-last-part-ms", "100"]);
    let id = m.submit(&scene("spheres.rib"), &[]);
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        let j = m.job(&id);
        if stat(&j, "early") >= 1 && j.contains("worker leaving: ") {
            break;
        }
        assert!(Instant::now() < deadline, "no bucket was started early:\n{j}");
        std::thread::sleep(Duration::from_millis(10));
    }
    let term = Command::new("kill").args(["-TERM", &leaving.0.id().to_string()]).status().unwrap();
    assert!(term.success());
    let deadline = Instant::now() + Duration::from_secs(20);
    let status = loop {
        if let Some(status) = leaving.0.try_wait().unwrap() {
            break status;
        }
        assert!(Instant::now() < deadline, "the draining worker never left:\n{}", m.job(&id));
        std::thread::sleep(Duration::from_millis(50));
    };
    assert!(status.success(), "drained worker exit: {status}");
    let j = m.job(&id);
    assert!(j.lines().next().is_some_and(|l| l.contains("  running  ")), "the job ended before the worker left, so nothing was given back:\n{j}");
    let _rescue = m.worker("rescue", &[]);
    let job = m.wait_state(&id, "done", Duration::from_secs(60));
    let out = dir.path().join("farm.tif");
    m.fetch(&id, &out);
    assert!(std::fs::read(&out).unwrap() == reference, "output differs from reyes render");
    let counts = buckets_per_worker(&job);
    assert_eq!(counts.iter().map(|c| c.1).sum::<u64>(), SPHERES_BUCKETS, "no bucket counted twice: {job}");
}

#[test]
fn a_worker_joining_mid_job_gets_work() {
    let dir = tempfile::tempdir().unwrap();
    let m = start_master(dir.path(), None);
    let _first = m.worker("first", &[]);
    let id = m.submit(&scene("spheres_big.rib"), &[]);
    let deadline = Instant::now() + Duration::from_secs(30);
    while !m.job(&id).contains("worker first") {
        assert!(Instant::now() < deadline);
        std::thread::sleep(Duration::from_millis(5));
    }
    let _late = m.worker("late", &[]);
    let job = m.wait_state(&id, "done", Duration::from_secs(60));
    let counts = buckets_per_worker(&job);
    assert!(counts.iter().any(|(n, b)| n == "late" && *b > 0), "the late worker got no bucket: {job}");
}

#[test]
fn cancel_stops_the_workers_within_a_second() {
    let dir = tempfile::tempdir().unwrap();
    let m = start_master(dir.path(), None);
    let _w: Vec<Proc> = (0..2).map(|k| m.worker(&format!("w{k}"), &[])).collect();
    let id = m.submit(&scene("spheres_big.rib"), &[]);
    let deadline = Instant::now() + Duration::from_secs(30);
    while !m.job(&id).contains("worker ") {
        assert!(Instant::now() < deadline);
        std::thread::sleep(Duration::from_millis(5));
    }
    let out = m.run(&["cancel", &id]);
    assert!(out.status.success());
    let t0 = Instant::now();
    // Within a second every worker holds no lease.
    loop {
        let ws = String::from_utf8_lossy(&m.run(&["workers"]).stdout).into_owned();
        let busy = ws.lines().skip(1).any(|l| l.split_whitespace().nth(4).is_some_and(|n| n != "0"));
        if !busy {
            break;
        }
        assert!(t0.elapsed() < Duration::from_secs(1), "workers still hold leases:\n{ws}");
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(m.job(&id).contains("cancelled"));
}

#[test]
fn a_restarted_master_renders_its_queued_job() {
    let dir = tempfile::tempdir().unwrap();
    let reference = render_reference(&scene("spheres.rib"), &dir.path().join("ref.tif"));
    let m = start_master(dir.path(), None);
    let id = m.submit(&scene("spheres.rib"), &[]);
    drop(m); // SIGKILL, with the job queued
    let m = start_master(dir.path(), None);
    let _w = m.worker("w", &[]);
    m.wait_state(&id, "done", Duration::from_secs(60));
    let out = dir.path().join("restarted.tif");
    m.fetch(&id, &out);
    assert!(std::fs::read(&out).unwrap() == reference);
    drop(m.proc);
}

#[test]
fn a_submit_waiting_through_a_master_restart_gets_its_image() {
    let dir = tempfile::tempdir().unwrap();
    let reference = render_reference(&scene("spheres.rib"), &dir.path().join("ref.tif"));
    let m = start_master(dir.path(), None);
    let out = dir.path().join("waited.tif");
    // No worker yet: the job stays queued while the master goes down and comes back.
    let waiting = m
        .cmd(&["submit", scene("spheres.rib").to_str().unwrap(), "--wait", "-o", out.to_str().unwrap()])
        .current_dir(&m.data)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(20);
    while !m.run(&["jobs"]).stdout.windows(5).any(|w| w == b"job-1") {
        assert!(Instant::now() < deadline, "the job was never submitted");
        std::thread::sleep(Duration::from_millis(20));
    }
    let listen = m.url.trim_start_matches("http://").to_string();
    drop(m); // SIGKILL, with the client following the job
    std::thread::sleep(Duration::from_millis(500));
    let m = start_master_at(dir.path(), None, &listen);
    let _w = m.worker("w", &[]);
    let o = waiting.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "submit --wait failed across the restart: {stderr}");
    assert!(stderr.contains("lost the master") && stderr.contains("reconnected"), "the client did not say it reconnected: {stderr}");
    assert!(std::fs::read(&out).unwrap() == reference);
}

#[test]
fn following_an_unknown_job_fails_at_once_with_not_found() {
    let dir = tempfile::tempdir().unwrap();
    let m = start_master(dir.path(), None);
    let started = Instant::now();
    let o = m.run(&["watch", "job-99"]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && stderr.contains("not found") && stderr.contains("job-99"), "{stderr}");
    // Not retried as if the master were away (that would take RECONNECT_FOR, 120 s).
    assert!(started.elapsed() < Duration::from_secs(30), "took {:?}", started.elapsed());
}

#[test]
fn a_bucket_size_given_at_submission_is_rendered_as_reyes_render_renders_it() {
    let dir = tempfile::tempdir().unwrap();
    let reference = dir.path().join("ref32.tif");
    let o = Command::new(REYES).arg("render").arg(scene("spheres.rib")).args(["--bucket-size", "32", "-o"]).arg(&reference).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let m = start_master(dir.path(), None);
    let _w = m.worker("w", &[]);
    let out = dir.path().join("farm32.tif");
    let id = m.submit(&scene("spheres.rib"), &["--bucket-size", "32", "--wait", "-o", out.to_str().unwrap()]);
    let job = m.job(&id);
    // 160×120 in 32-pixel buckets: 5 × 4.
    assert!(job.contains("buckets 20 "), "{job}");
    assert!(std::fs::read(&out).unwrap() == std::fs::read(&reference).unwrap());
}

/// Level-of-detail windows and solids travel with the attributes and frame setup (INIT) and
/// with forwarded grid pieces (JUNK: the dissolving square and the solids straddle bucket
/// borders): two workers give the images `reyes render` gives.
#[test]
fn level_of_detail_and_solids_on_the_farm_are_byte_identical_to_render() {
    let dir = tempfile::tempdir().unwrap();
    let m = start_master(dir.path(), None);
    let _workers: Vec<Proc> = (0..2).map(|k| m.worker(&format!("w{k}"), &[])).collect();
    for name in ["level_of_detail", "solids"] {
        let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("../tests/scenes/{name}.rib"));
        let reference = render_reference(&scene, &dir.path().join(format!("{name}-ref.tif")));
        let out = dir.path().join(format!("{name}-farm.tif"));
        let id = m.submit(&scene, &["--wait", "-o", out.to_str().unwrap()]);
        let job = m.job(&id);
        assert!(junk_bytes(&job) > 0, "{name}: the primitives spill into later buckets: {job}");
        assert!(std::fs::read(&out).unwrap() == reference, "{name}: farm output differs from reyes render");
    }
}

/// `-o` on a scene of several frames: the farm names and downloads the images as `reyes render
/// -o` writes them (`two.0001.png`, `two.0002.png`, by frame number), with the same bytes.
#[test]
fn a_several_frame_job_writes_numbered_images_as_render_does() {
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("two.rib");
    std::fs::write(&scene, "Format 48 32 1\nFrameBegin 1\nWorldBegin\nTranslate 0 0 5\nSphere 1 -1 1 360\nWorldEnd\nFrameEnd\nFrameBegin 2\nWorldBegin\nTranslate 0 0 5\nSphere 0.5 -0.5 0.5 360\nWorldEnd\nFrameEnd\n").unwrap();
    let local = dir.path().join("local");
    let farm = dir.path().join("farm");
    std::fs::create_dir_all(&local).unwrap();
    std::fs::create_dir_all(&farm).unwrap();
    let o = Command::new(REYES).arg("render").arg(&scene).arg("-o").arg(local.join("two.png")).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let m = start_master(&dir.path().join("m"), None);
    let _w = m.worker("w", &[]);
    m.submit(&scene, &["--wait", "-o", farm.join("two.png").to_str().unwrap()]);
    for name in ["two.0001.png", "two.0002.png"] {
        let a = std::fs::read(local.join(name)).unwrap_or_else(|e| panic!("reyes render wrote no {name}: {e}"));
        let b = std::fs::read(farm.join(name)).unwrap_or_else(|e| panic!("the farm wrote no {name}: {e}"));
        assert!(a == b, "{name}: the farm's image differs from reyes render's");
    }
    assert!(!farm.join("two.png").exists(), "no unnumbered image");
}

#[test]
fn a_shadow_map_made_on_the_farm_lights_the_beauty_pass_as_reyes_render_does() {
    let dir = tempfile::tempdir().unwrap();
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/scenes/shadows.rib");
    let local = dir.path().join("local");
    let farm = dir.path().join("farm");
    std::fs::create_dir_all(&local).unwrap();
    std::fs::create_dir_all(&farm).unwrap();
    let o = Command::new(REYES).arg("render").arg(&scene).current_dir(&local).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let m = start_master(&dir.path().join("m"), None);
    let _w1 = m.worker("w1", &[]);
    let _w2 = m.worker("w2", &[]);
    let id = m.submit(&scene, &["--wait", "-o", farm.join("shadows.tif").to_str().unwrap()]);
    let a = std::fs::read(local.join("shadows.tif")).unwrap();
    let b = std::fs::read(farm.join("shadows.tif")).unwrap_or_else(|e| panic!("the farm wrote no shadows.tif: {e}"));
    assert!(a == b, "the farm's shadowed image differs from reyes render's");
    // The map went to the workers by hash, as a file (INIT leaves it out).
    let (files, bytes) = files_sent(&m.job(&id));
    assert!(files >= 1 && bytes > 0, "the shadow map was not sent as a file: {files} files, {bytes} bytes");
}

/// An occlusion map gathered by the job's earlier frames (`Display "shadow" "z" "float append"`,
/// each frame's view appended by the master as the frame is assembled) and read by
/// `occlusion()` in its last frame gives `reyes render`'s bytes on the farm.
#[test]
fn an_occlusion_map_appended_by_earlier_frames_lights_the_last_as_reyes_render_does() {
    let dir = tempfile::tempdir().unwrap();
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/scenes/occlusion");
    let (local, farm) = (dir.path().join("local"), dir.path().join("farm"));
    for d in [&local, &farm] {
        std::fs::create_dir_all(d).unwrap();
        for name in ["occlusion.rib", "world.rib", "occlight.sl"] {
            std::fs::copy(src.join(name), d.join(name)).unwrap();
        }
    }
    let o = Command::new(REYES).arg("render").arg("occlusion.rib").current_dir(&local).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let m = start_master(&dir.path().join("m"), None);
    let _workers: Vec<Proc> = (0..2).map(|k| m.worker(&format!("w{k}"), &[])).collect();
    let out = dir.path().join("farm-occlusion.tif");
    m.submit(&farm.join("occlusion.rib"), &["--wait", "-o", out.to_str().unwrap()]);
    let a = std::fs::read(local.join("occlusion.tif")).unwrap();
    let b = std::fs::read(&out).unwrap_or_else(|e| panic!("the farm wrote no occlusion.tif: {e}"));
    assert!(a == b, "the farm's occlusion-lit image differs from reyes render's");
    // The map changed the image: without it (a map not found is unoccluded) the bytes differ.
    let rib = std::fs::read_to_string(local.join("occlusion.rib")).unwrap();
    std::fs::write(local.join("unoccluded.rib"), rib.replace("[\"occl.sm\"] \"samples\"", "[\"absent.sm\"] \"samples\"").replace("occlusion.tif", "unoccluded.tif")).unwrap();
    let o = Command::new(REYES).arg("render").arg("unoccluded.rib").current_dir(&local).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(std::fs::read(local.join("unoccluded.tif")).unwrap() != a, "the occlusion map changed nothing");
}

/// A scene with its own shaders: a surface (with an `#include`) and a light on the scene's
/// searchpath, a displacement beside the scene, and a layered surface (the own shader's `Ci`
/// connected into a layer of the standard `constant`, which runs compiled from built-in source).
fn write_rsl_scene(dir: &Path) -> PathBuf {
    std::fs::create_dir_all(dir.join("shaders")).unwrap();
    std::fs::write(
        dir.join("scene.rib"),
        "Option \"searchpath\" \"shader\" [\"shaders:&\"]\nFormat 64 48 1\nPixelSamples 2 2\nProjection \"perspective\" \"fov\" 40\n\
         WorldBegin\nLightSource \"mylight\" 1 \"intensity\" 80 \"from\" [2 3 -4]\nLightSource \"ambientlight\" 2 \"intensity\" 0.1\n\
         AttributeBegin\nTranslate -0.7 0 5\nAttribute \"displacementbound\" \"sphere\" [0.1]\nDisplacement \"ripple\" \"Km\" 0.05\n\
         Color [1 0.8 0.6]\nSurface \"mytex\" \"float freq\" 6\nSphere 1 -1 1 360\nAttributeEnd\n\
         AttributeBegin\nTranslate 1 0 6\nRotate 30 1 1 0\nSurface \"mytex\"\nPatch \"bilinear\" \"P\" [-1 -1 0 1 -1 0 -1 1 0 1 1 0]\nAttributeEnd\n\
         AttributeBegin\nTranslate 0 1.2 5\nShaderLayer \"surface\" \"mytex\" \"base\" \"float freq\" 3\nShaderLayer \"surface\" \"constant\" \"top\"\n\
         ConnectShaderLayers \"surface\" \"base\" \"Ci\" \"top\" \"Cs\"\nDisk 0 0.5 360\nAttributeEnd\nWorldEnd\n",
    )
    .unwrap();
    std::fs::write(dir.join("shaders/common.h"), "float ramp(float x) { return smoothstep(0, 1, x); }\n").unwrap();
    std::fs::write(
        dir.join("shaders/mytex.sl"),
        "#include \"common.h\"\nsurface mytex(float Kd = 0.8; float freq = 4;) {\n  normal Nf = faceforward(normalize(N), I);\n\
         \x20 color c = color(s, ramp(t), noise(P * freq));\n  Ci = Os * Cs * c * (ambient() + Kd * diffuse(Nf));\n  Oi = Os;\n}\n",
    )
    .unwrap();
    std::fs::write(
        dir.join("shaders/mylight.sl"),
        "light mylight(float intensity = 1; color lightcolor = 1; point from = point \"shader\" (0, 0, 0);) {\n\
         \x20 illuminate(from) { Cl = intensity * lightcolor / (L . L); }\n}\n",
    )
    .unwrap();
    std::fs::write(
        dir.join("ripple.sl"),
        "displacement ripple(float Km = 0.1; float freq = 8;) {\n  P += Km * sin(freq * 2 * PI * s) * normalize(N);\n  N = calculatenormal(P);\n}\n",
    )
    .unwrap();
    dir.join("scene.rib")
}

/// The master compiles the uploaded `.sl` files (searchpath and beside the scene, with their
/// includes) and ships the programs to the workers: the image is `reyes render`'s, byte for byte.
#[test]
fn a_scene_with_its_own_shaders_renders_on_the_farm_byte_identically_to_render() {
    let dir = tempfile::tempdir().unwrap();
    let scene = write_rsl_scene(&dir.path().join("scene"));
    let check = Command::new(REYES).arg("check").arg(&scene).output().unwrap();
    let report = String::from_utf8_lossy(&check.stdout);
    assert!(check.status.success() && report.contains("0 error(s), 0 warning(s)"), "{report}");
    let reference = render_reference(&scene, &dir.path().join("ref.tif"));
    let m = start_master(&dir.path().join("m"), None);
    let _workers: Vec<Proc> = (0..2).map(|k| m.worker(&format!("w{k}"), &[])).collect();
    let out = dir.path().join("farm.tif");
    let o = m.run(&["submit", scene.to_str().unwrap(), "--wait", "-o", out.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(!err.contains("not found") && !err.contains("not uploaded"), "{err}");
    assert!(std::fs::read(&out).unwrap() == reference, "the farm's RSL-shaded image differs from reyes render's");
    // And render used the compiled shaders, not fallbacks: without the shader files the image
    // differs.
    let bare = dir.path().join("bare");
    std::fs::create_dir_all(&bare).unwrap();
    std::fs::copy(&scene, bare.join("scene.rib")).unwrap();
    let fallback = Command::new(REYES).arg("render").arg(bare.join("scene.rib")).arg("-o").arg(dir.path().join("bare.tif")).output().unwrap();
    assert!(fallback.status.success(), "{}", String::from_utf8_lossy(&fallback.stderr));
    assert!(std::fs::read(dir.path().join("bare.tif")).unwrap() != reference, "the shaders changed nothing");
}

/// A shader that does not compile is an error of the scene: `reyes render` prints it located in
/// the shader's source and renders with defaultsurface (RISpec's default error handler), the
/// farm refuses the job at submission with the same location, as for any other error.
#[test]
fn a_shader_with_a_compile_error_fails_submit_with_its_location() {
    let dir = tempfile::tempdir().unwrap();
    let scene_dir = dir.path().join("scene");
    let scene = write_rsl_scene(&scene_dir);
    std::fs::write(scene_dir.join("shaders/mytex.sl"), "surface mytex() {\n  Ci = undefined_thing;\n}\n").unwrap();
    let o = Command::new(REYES).arg("render").arg(&scene).arg("-o").arg(dir.path().join("local.tif")).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(err.contains("mytex.sl:2:8: error: undeclared variable"), "{err}");
    let m = start_master(&dir.path().join("m"), None);
    let o = m.run(&["submit", scene.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "submit must refuse a scene whose shader does not compile");
    assert!(err.contains("invalid argument"), "{err}");
    assert!(err.contains("shaders/mytex.sl:2:8: error: undeclared variable"), "located, relative to the scene folder: {err}");
    assert!(!err.contains("/jobs/"), "the master's own paths must not leak: {err}");
    let jobs = String::from_utf8_lossy(&m.run(&["jobs"]).stdout).into_owned();
    assert!(!jobs.contains("job-1"), "no job was queued: {jobs}");
}

/// Buckets done and in the frame of a running job, from its `reyes job` frame line
/// ("frame N running  D/T buckets").
fn current_buckets(job: &str) -> Option<(u64, u64)> {
    job.lines().map(str::trim).filter(|l| l.starts_with("frame ") && l.contains(" running ")).find_map(|l| {
        let words: Vec<&str> = l.split_whitespace().collect();
        let at = words.iter().position(|w| *w == "buckets")?;
        let (done, total) = words.get(at.checked_sub(1)?)?.split_once('/')?;
        Some((done.parse().ok()?, total.parse().ok()?))
    })
}

/// "buckets restored N" from `reyes job` (absent: 0).
fn buckets_restored(job: &str) -> u64 {
    job.lines().find_map(|l| l.trim().strip_prefix("buckets restored ")).and_then(|r| r.split_whitespace().next()).and_then(|n| n.parse().ok()).unwrap_or(0)
}

/// The number right after the first `prefix` in `reyes job`'s report (absent: 0).
fn number_after(job: &str, prefix: &str) -> u64 {
    job.split_once(prefix).map_or(0, |(_, rest)| rest.chars().take_while(char::is_ascii_digit).collect::<String>().parse().unwrap_or(0))
}

/// The kill test in the frame's tail, where buckets are shared in bands: the master is SIGKILLed
/// once some bands are leased (every last part slowed, so that bands are in and out at the
/// kill); the restarted master restores the journaled bands (`bands restored`), renders the
/// rest, and the image is `reyes render`'s. The fraction of bands rendered again is printed.
#[test]
fn a_master_killed_while_buckets_are_shared_in_bands_resumes_with_the_journaled_bands() {
    let dir = tempfile::tempdir().unwrap();
    let name = "spheres_tiled.rib";
    let reference = render_reference(&scene(name), &dir.path().join("ref.tif"));
    let data = dir.path().join("tail");
    let m = start_master_with(&data, None, "127.0.0.1:0", &["--share-parts", "4"]);
    let listen = m.url.trim_start_matches("http://").to_string();
    // 3×2 buckets and four slots: all but the first two buckets are cut in four bands.
    let workers = 4;
    let _workers: Vec<Proc> = (0..workers).map(|k| m.worker(&format!("w{k}"), &["--slow-last-part-ms", "300"])).collect();
    m.wait_workers(workers);
    let id = m.submit(&scene(name), &[]);
    let deadline = Instant::now() + Duration::from_secs(120);
    let leased = loop {
        let n = number_after(&m.job(&id), "bands leased ");
        if n >= 6 {
            break n;
        }
        assert!(Instant::now() < deadline, "bands were never leased:\n{}", m.job(&id));
        std::thread::sleep(Duration::from_millis(5));
    };
    // A moment for the journal's batch, as in the test above, then SIGKILL.
    std::thread::sleep(Duration::from_millis(150));
    let before = m.job(&id);
    let killed_mid_frame = current_buckets(&before).is_some();
    drop(m);
    let m = start_master_at(&data, None, &listen);
    let job = m.wait_state(&id, "done", Duration::from_secs(180));
    let (restored, bands_restored) = (buckets_restored(&job), number_after(&job, "bands restored "));
    let rerendered: u64 = buckets_per_worker(&job).iter().map(|c| c.1).sum();
    let bands_again = number_after(&job, "bands leased ");
    println!(
        "master SIGKILLed with {leased} bands leased: {restored} buckets restored, {rerendered} rendered again; {bands_restored} bands restored, {bands_again} bands (other than part 0) leased again by the restarted master"
    );
    if killed_mid_frame {
        assert_eq!(restored + rerendered, 6, "only the unfinished buckets are rendered again, each once\n{job}");
    } else {
        println!("  (the frame was written before the kill landed: nothing to resume)");
    }
    let out = data.join("resumed.tif");
    m.fetch(&id, &out);
    assert!(std::fs::read(&out).unwrap() == reference, "the resumed image differs from reyes render");
}

#[test]
fn a_master_killed_mid_frame_resumes_from_its_journal_rendering_only_the_unfinished_buckets() {
    let dir = tempfile::tempdir().unwrap();
    let big = scene("spheres_big.rib");
    let reference = render_reference(&big, &dir.path().join("ref.tif"));
    for fraction in [0.2, 0.5, 0.9] {
        let data = dir.path().join(format!("at{}", (fraction * 100.0) as u32));
        let m = start_master(&data, None);
        let listen = m.url.trim_start_matches("http://").to_string();
        // The same two workers serve both masters: they reconnect to the restarted one.
        let _workers = [m.worker("a", &[]), m.worker("b", &[])];
        let id = m.submit(&big, &[]);
        let deadline = Instant::now() + Duration::from_secs(120);
        let (seen_done, total) = loop {
            if let Some((d, t)) = current_buckets(&m.job(&id))
                && d as f64 >= fraction * t as f64
            {
                break (d, t);
            }
            assert!(Instant::now() < deadline, "the frame never reached {fraction}");
            std::thread::sleep(Duration::from_millis(5));
        };
        // The journal commits in batches behind the manager; a moment lets the batch holding
        // the buckets seen done land (so they must all be restored), then SIGKILL.
        std::thread::sleep(Duration::from_millis(150));
        // At 90 % the frame may finish within that moment: then there is nothing to resume.
        let killed_mid_frame = current_buckets(&m.job(&id)).is_some();
        drop(m);
        let m = start_master_at(&data, None, &listen);
        let job = m.wait_state(&id, "done", Duration::from_secs(180));
        let restored = buckets_restored(&job);
        // The restarted master's per-worker counts are what it rendered itself: the record it
        // resumed from was stored when the frame began.
        let rerendered: u64 = buckets_per_worker(&job).iter().map(|c| c.1).sum();
        println!(
            "master SIGKILLed at {:.0}% ({seen_done}/{total} buckets seen done): {restored} restored from the journal, {rerendered} rendered again = {:.1}% of the frame (unfinished at the kill: {:.1}%)",
            fraction * 100.0,
            100.0 * rerendered as f64 / total as f64,
            100.0 * (total - seen_done) as f64 / total as f64
        );
        if killed_mid_frame {
            assert!(restored >= seen_done, "every bucket seen done before the kill is restored: {restored} < {seen_done}\n{job}");
            assert_eq!(restored + rerendered, total, "only the unfinished buckets are rendered again, each once\n{job}");
        } else {
            println!("  (the frame was written before the kill landed: nothing to resume)");
        }
        let out = data.join("resumed.tif");
        m.fetch(&id, &out);
        assert!(std::fs::read(&out).unwrap() == reference, "killed at {fraction}: the resumed image differs from reyes render");
    }
}

/// A scene that makes a mipmapped texture (`MakeTexture`, run by the master on the farm) and
/// reads it on a ground plane, and reads its plain TIFF input directly on a sphere (converted on
/// first use).
fn write_textured_scene(dir: &Path) -> PathBuf {
    let mut pixels = Vec::new();
    for y in 0..256u32 {
        for x in 0..256u32 {
            let on = (x / 16 + y / 16) % 2 == 0;
            pixels.extend_from_slice(&[if on { 240 } else { 20 }, x as u8, y as u8]);
        }
    }
    image::RgbImage::from_raw(256, 256, pixels).unwrap().save(dir.join("checker.tif")).unwrap();
    let scene = "MakeTexture \"checker.tif\" \"checker.tx\" \"periodic\" \"periodic\" \"gaussian\" 2 2\n\
        Format 160 120 1\nPixelSamples 2 2\nProjection \"perspective\" \"fov\" 60\nTranslate 0 -1 3\nRotate -70 1 0 0\n\
        WorldBegin\nLightSource \"ambientlight\" 1 \"intensity\" 1\n\
        AttributeBegin\nSurface \"paintedplastic\" \"texturename\" \"checker.tx\" \"Ka\" 1 \"Kd\" 0\n\
        Patch \"bilinear\" \"P\" [-8 -8 0 8 -8 0 -8 8 0 8 8 0] \"st\" [0 0 8 0 0 8 8 8]\nAttributeEnd\n\
        AttributeBegin\nTranslate 0 1 0.6\nSurface \"paintedplastic\" \"texturename\" \"checker.tif\" \"Ka\" 1 \"Kd\" 0\nSphere 0.6 -0.6 0.6 360\nAttributeEnd\n\
        WorldEnd\n";
    let path = dir.join("textured.rib");
    std::fs::write(&path, scene).unwrap();
    path
}

/// Files sent to workers for a job, from `reyes job` ("files sent N (B bytes)").
fn files_sent(job: &str) -> (u64, u64) {
    let line = job.lines().find_map(|l| l.trim().strip_prefix("files sent ")).unwrap_or_else(|| panic!("no files line in:\n{job}"));
    let (n, rest) = line.split_once(" (").unwrap();
    (n.parse().unwrap(), rest.split_whitespace().next().unwrap().parse().unwrap())
}

#[test]
fn a_textured_scene_on_3_workers_is_byte_identical_to_render_and_its_texture_is_sent_once() {
    let dir = tempfile::tempdir().unwrap();
    let src = dir.path().join("src");
    std::fs::create_dir_all(&src).unwrap();
    let scene = write_textured_scene(&src);
    // A texture beside the scene that nothing looks up: workers fetch files on first lookup,
    // so it is never sent (4 MiB of noise, more than everything else sent together).
    let mut noise = vec![0u8; 3 << 20];
    let mut x = 0x2545_f491_u32;
    for b in &mut noise {
        x ^= x << 13;
        x ^= x >> 17;
        x ^= x << 5;
        *b = x as u8;
    }
    image::RgbImage::from_raw(1024, 1024, noise).unwrap().save(src.join("unused.tif")).unwrap();
    let local = dir.path().join("local");
    std::fs::create_dir_all(&local).unwrap();
    let o = Command::new(REYES).arg("render").arg(&scene).arg("-o").arg(local.join("out.tif")).current_dir(&local).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let reference = std::fs::read(local.join("out.tif")).unwrap();
    let m = start_master(&dir.path().join("m"), None);
    let caches: Vec<PathBuf> = (1..=3).map(|i| dir.path().join(format!("cache{i}"))).collect();
    let _workers: Vec<Proc> = caches.iter().enumerate().map(|(i, c)| m.worker(&format!("w{}", i + 1), &["--cache-dir", c.to_str().unwrap(), "--cache-size", "64M"])).collect();
    let mut sent = Vec::new();
    for round in 0..2 {
        let out = dir.path().join(format!("farm{round}.tif"));
        let id = m.submit(&scene, &["--wait", "-o", out.to_str().unwrap()]);
        let image = std::fs::read(&out).unwrap_or_else(|e| panic!("the farm wrote no image: {e}"));
        assert!(image == reference, "round {round}: the farm's textured image differs from reyes render's");
        sent.push(files_sent(&m.job(&id)));
    }
    // Each worker fetched each file its lookups asked for once (the made texture and the plain
    // TIFF, not the unused one, nor the scene); the second job found them in the caches.
    let cached: Vec<usize> = caches.iter().map(|c| c.join("objects").read_dir().map_or(0, |d| d.count())).collect();
    assert!(cached.iter().all(|&n| n <= 2) && cached.iter().sum::<usize>() as u64 == sent[0].0 && sent[0].1 > 0, "{sent:?}, caches hold {cached:?}");
    assert!(sent[0].1 < 3 << 20, "the unused texture was sent: {sent:?}");
    assert_eq!(sent[1], (0, 0), "the second job sent texture bytes: {sent:?}");
}

/// Four frames, each with its own Display name (`f<N>.png`), and a surface the renderer lacks.
fn write_four_frame_scene(dir: &Path) -> PathBuf {
    let mut rib = String::from("Format 64 48 1\n");
    for n in 1..=4 {
        rib.push_str(&format!(
            "FrameBegin {n}\nDisplay \"f{n}.png\" \"file\" \"rgba\"\nOption \"limits\" \"bucketsize\" [16 16]\nProjection \"perspective\" \"fov\" [40]\nWorldBegin\nSurface \"nosuchshader\"\nTranslate {} 0 5\nSphere 1 -1 1 360\nWorldEnd\nFrameEnd\n",
            f64::from(n) * 0.2 - 0.5
        ));
    }
    let scene = dir.join("four.rib");
    std::fs::write(&scene, rib).unwrap();
    scene
}

/// A farm manager's features with real processes: a frame range rendered only by the workers
/// with the required tag, a job after it, its warnings in `reyes job` and `reyes logs`, and
/// progress off a terminal as lines (and JSON).
#[test]
fn a_frame_range_on_tagged_workers_after_another_job_matches_render_frame_by_frame() {
    let dir = tempfile::tempdir().unwrap();
    let scene = write_four_frame_scene(dir.path());
    let local = dir.path().join("local");
    std::fs::create_dir_all(&local).unwrap();
    let o = Command::new(REYES).arg("render").arg(&scene).current_dir(&local).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let m = start_master(&dir.path().join("m"), None);
    // The first job waits for a tagged worker; the second waits for the first.
    let first = m.submit(&scene, &["--frames", "2-3", "--requires", "big"]);
    let second = m.submit(&scene, &["--frames", "4", "--after", &first]);
    let unknown = m.run(&["submit", scene.to_str().unwrap(), "--after", "job-77"]);
    assert!(!unknown.status.success() && String::from_utf8_lossy(&unknown.stderr).contains("job-77"), "{}", String::from_utf8_lossy(&unknown.stderr));
    let _plain = m.worker("plain", &[]);
    let deadline = Instant::now() + Duration::from_secs(20);
    while !m.job(&first).contains("waiting for a worker tagged big") {
        assert!(Instant::now() < deadline, "the tagged job never said why it waits:\n{}", m.job(&first));
        std::thread::sleep(Duration::from_millis(50));
    }
    assert!(m.job(&second).contains(&format!("waiting for {first} to finish")), "{}", m.job(&second));
    let _big1 = m.worker("big1", &["--tags", "big,linux"]);
    let _big2 = m.worker("big2", &["--tags", "big"]);
    // `submit --wait` off a terminal would print the same lines; `watch`-like following of the
    // second job's log until it ends:
    let logs = m.cmd(&["logs", &second, "--follow"]).current_dir(&m.data).output().unwrap();
    assert!(logs.status.success(), "{}", String::from_utf8_lossy(&logs.stderr));
    let logs = String::from_utf8_lossy(&logs.stdout).into_owned();
    assert!(logs.contains("frame 4 done: f4.png"), "{logs}");
    assert!(logs.contains("nosuchshader"), "the scene's warning is in the job's log:\n{logs}");
    let job = m.wait_state(&first, "done", Duration::from_secs(60));
    assert!(job.contains("frame 2 done") && job.contains("frame 3 done") && job.contains("f2.png") && job.contains("f3.png"), "{job}");
    assert!(job.contains("requires tags big"), "{job}");
    assert!(job.contains("warning:") && job.contains("nosuchshader"), "{job}");
    let per_worker = buckets_per_worker(&job);
    assert!(per_worker.iter().all(|(w, _)| w.starts_with("big")), "only tagged workers render it: {per_worker:?}");
    assert_eq!(per_worker.iter().map(|(_, n)| n).sum::<u64>(), 2 * 12, "two frames of 4×3 buckets: {per_worker:?}");
    m.wait_state(&second, "done", Duration::from_secs(60));
    let workers = String::from_utf8_lossy(&m.run(&["workers"]).stdout).into_owned();
    assert!(workers.contains("big,linux") && workers.contains("TAGS"), "{workers}");
    for (id, frames) in [(&first, &["f2.png", "f3.png"][..]), (&second, &["f4.png"][..])] {
        let out = dir.path().join(id);
        std::fs::create_dir_all(&out).unwrap();
        let o = m.cmd(&["fetch", id]).current_dir(&out).output().unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        for name in frames {
            let a = std::fs::read(local.join(name)).unwrap();
            let b = std::fs::read(out.join(name)).unwrap_or_else(|e| panic!("{id} wrote no {name}: {e}"));
            assert!(a == b, "{name}: the farm's frame differs from reyes render's");
        }
        assert!(!out.join("f1.png").exists(), "frame 1 was not asked for");
    }
    // Progress off a terminal: a line per tenth, then as JSON objects.
    let text = m.run(&["submit", scene.to_str().unwrap(), "--frames", "1", "--wait", "-o", dir.path().join("one.png").to_str().unwrap()]);
    assert!(text.status.success(), "{}", String::from_utf8_lossy(&text.stderr));
    let err = String::from_utf8_lossy(&text.stderr).into_owned();
    let tenths: Vec<&str> = err.lines().filter(|l| l.contains("% (")).collect();
    assert_eq!(tenths.len(), 10, "{err}");
    assert!(tenths[9].contains("100% (12/12 buckets"), "{err}");
    let json = m.run(&["--log-format", "json", "submit", scene.to_str().unwrap(), "--frames", "1", "--wait", "-o", dir.path().join("two.png").to_str().unwrap()]);
    assert!(json.status.success(), "{}", String::from_utf8_lossy(&json.stderr));
    let objects: Vec<serde_json::Value> = String::from_utf8_lossy(&json.stderr).lines().filter_map(|l| serde_json::from_str(l).ok()).collect();
    let percents: Vec<u64> = objects.iter().filter(|v| v["event"] == "progress").filter_map(|v| v["percent"].as_u64()).collect();
    assert_eq!(percents, (1..=10).map(|k| k * 10).collect::<Vec<_>>(), "{objects:?}");
    assert!(objects.iter().any(|v| v["event"] == "state" && v["state"] == "done"), "{objects:?}");
}

/// A network namespace joined to this one by a veth pair (`HOST_IP` here, `WORKER_IP` there),
/// removed with its link when dropped.
struct NetNs {
    name: String,
    /// The namespace's end of the pair.
    link: String,
    host_ip: String,
    worker_ip: String,
}

impl NetNs {
    /// Creates the namespace, or says why it cannot (not root, no `ip`).
    fn create() -> Result<NetNs, String> {
        let pid = std::process::id();
        let name = format!("reyes-part-{pid}");
        let (host_link, link) = (format!("rph{}", pid % 100_000), format!("rpw{}", pid % 100_000));
        let subnet = format!("10.213.{}", pid % 250 + 1);
        let ns = NetNs { name: name.clone(), link: link.clone(), host_ip: format!("{subnet}.1"), worker_ip: format!("{subnet}.2") };
        let steps: [Vec<String>; 8] = [
            vec!["netns".into(), "add".into(), name.clone()],
            vec!["link".into(), "add".into(), host_link.clone(), "type".into(), "veth".into(), "peer".into(), "name".into(), link.clone()],
            vec!["link".into(), "set".into(), link.clone(), "netns".into(), name.clone()],
            vec!["addr".into(), "add".into(), format!("{}/24", ns.host_ip), "dev".into(), host_link.clone()],
            vec!["link".into(), "set".into(), host_link, "up".into()],
            vec!["-n".into(), name.clone(), "addr".into(), "add".into(), format!("{}/24", ns.worker_ip), "dev".into(), link.clone()],
            vec!["-n".into(), name.clone(), "link".into(), "set".into(), link, "up".into()],
            vec!["-n".into(), name, "link".into(), "set".into(), "lo".into(), "up".into()],
        ];
        for step in steps {
            match Command::new("ip").args(&step).output() {
                Ok(o) if o.status.success() => {}
                Ok(o) => return Err(format!("`ip {}` failed: {}", step.join(" "), String::from_utf8_lossy(&o.stderr).trim())),
                Err(e) => return Err(format!("cannot run `ip`: {e}")),
            }
        }
        Ok(ns)
    }

    /// Sets the namespace's link down (the worker's cable pulled) or up again.
    fn set_link(&self, up: bool) {
        let o = Command::new("ip").args(["-n", &self.name, "link", "set", &self.link, if up { "up" } else { "down" }]).output().unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
}

impl Drop for NetNs {
    fn drop(&mut self) {
        // Deleting the namespace deletes its end of the pair, and with it the other end.
        let _ = Command::new("ip").args(["netns", "del", &self.name]).output();
    }
}

/// `reyes workers` as (name, leases, buckets done).
fn worker_rows(m: &Master) -> Vec<(String, u64, u64)> {
    let out = String::from_utf8_lossy(&m.run(&["workers"]).stdout).into_owned();
    out.lines()
        .skip(1)
        .filter_map(|l| {
            let f: Vec<&str> = l.split_whitespace().collect();
            Some((f.get(1)?.to_string(), f.get(4)?.parse().ok()?, f.get(5)?.parse().ok()?))
        })
        .collect()
}

/// A worker in its own network namespace loses its network for 30 s, then gets it back: the
/// master revokes its leases (lease timeout 2 s) and re-issues them to the other worker; the
/// connection outlives the cut (keepalive 120 s here), so what the cut worker sent meanwhile
/// arrives late and is fenced; the image is byte-identical to `reyes render`. Needs root and
/// `ip` (skipped otherwise, unless REYES_REQUIRE_NETNS=1, as `.ci/run` sets).
#[test]
fn a_worker_cut_off_for_30_s_loses_its_leases_its_late_messages_are_fenced_and_the_image_is_unchanged() {
    let ns = match NetNs::create() {
        Ok(ns) => ns,
        Err(why) => {
            assert_ne!(std::env::var("REYES_REQUIRE_NETNS").as_deref(), Ok("1"), "REYES_REQUIRE_NETNS=1 but no network namespace: {why}");
            eprintln!("skipped: the partition test needs root and `ip netns` ({why})");
            return;
        }
    };
    const CUT: Duration = Duration::from_secs(30);
    let dir = tempfile::tempdir().unwrap();
    let reference = render_reference(&scene("spheres_big.rib"), &dir.path().join("ref.tif"));
    let m = start_master_with(&dir.path().join("m"), None, &format!("{}:0", ns.host_ip), &["--keepalive", "120"]);
    let _host = m.worker("host", &["--keepalive", "120"]);
    let _cut = Proc(
        Command::new("ip")
            .args(["netns", "exec", &ns.name, REYES, "worker", "--threads", "1", "--name", "cut", "--keepalive", "120", "--master", &m.url])
            .env_remove("REYES_TOKEN")
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    let out = dir.path().join("farm.tif");
    let id = m.submit(&scene("spheres_big.rib"), &["-o", out.to_str().unwrap()]);
    // Cut once the namespaced worker is rendering: it holds leases and has finished some.
    let deadline = Instant::now() + Duration::from_secs(60);
    while !worker_rows(&m).iter().any(|(n, leases, done)| n == "cut" && *leases > 0 && *done >= 3) {
        assert!(Instant::now() < deadline, "the namespaced worker never got work: {:?}\n{}", worker_rows(&m), m.job(&id));
        std::thread::sleep(Duration::from_millis(20));
    }
    let before = m.job(&id);
    ns.set_link(false);
    let cut_at = Instant::now();
    // Its leases are revoked within the lease timeout (plus the expiry's wake-up).
    let revoked_after = loop {
        let rows = worker_rows(&m);
        if rows.iter().any(|(n, leases, _)| n == "cut" && *leases == 0) && stat(&m.job(&id), "re-issued") > stat(&before, "re-issued") {
            break cut_at.elapsed();
        }
        assert!(cut_at.elapsed() < CUT, "the cut worker kept its leases for the whole cut: {rows:?}\n{}", m.job(&id));
        std::thread::sleep(Duration::from_millis(50));
    };
    let during = m.job(&id);
    std::thread::sleep(CUT.saturating_sub(cut_at.elapsed()));
    ns.set_link(true);
    let restored_at = Instant::now();
    let done = m.wait_state(&id, "done", Duration::from_secs(300));
    // Late messages arrive when TCP retransmits (its back-off may be tens of seconds by now).
    let deadline = Instant::now() + Duration::from_secs(90);
    let mut report = done.clone();
    while stat(&report, "messages") <= stat(&during, "messages") {
        assert!(Instant::now() < deadline, "nothing the cut worker sent during the cut arrived and was fenced:\n{report}");
        std::thread::sleep(Duration::from_millis(100));
        report = m.job(&id);
    }
    let fenced_after = restored_at.elapsed();
    m.fetch(&id, &out);
    assert!(std::fs::read(&out).unwrap() == reference, "the image after a partition differs from reyes render");
    let rows = worker_rows(&m);
    assert!(rows.iter().any(|(n, _, _)| n == "cut"), "the cut worker's connection did not survive the cut: {rows:?}");
    let counts = buckets_per_worker(&report);
    assert_eq!(counts.iter().map(|c| c.1).sum::<u64>(), 2700, "{report}");
    eprintln!(
        "partition: leases revoked {:.1} s into the 30 s cut; re-issued {} (before the cut {}), fenced {} (during the cut {}), the first fenced late message {:.1} s after the restore; buckets per worker {counts:?}",
        revoked_after.as_secs_f64(),
        stat(&report, "re-issued"),
        stat(&before, "re-issued"),
        stat(&report, "messages"),
        stat(&during, "messages"),
        fenced_after.as_secs_f64()
    );
}

/// Frames of a range render side by side: with three workers, a frame's first diagonals leave
/// workers idle, and they take the next frame's buckets. Seen in `reyes job` (two frames
/// part-done at once); every frame byte-identical to `reyes render`'s.
#[test]
fn frames_of_a_range_render_side_by_side_across_workers_each_byte_identical_to_render() {
    let dir = tempfile::tempdir().unwrap();
    let mut rib = String::from("Format 160 120 1\nPixelSamples 2 2\nPixelFilter \"gaussian\" 2 2\nOption \"limits\" \"bucketsize\" [16 16]\n");
    for n in 1..=4 {
        rib.push_str(&format!(
            "FrameBegin {n}\nDisplay \"sf{n}.tif\" \"file\" \"rgba\"\nProjection \"perspective\" \"fov\" [40]\nTranslate 0 0 8\nWorldBegin\nLightSource \"distantlight\" 1 \"from\" [1 2 -3] \"to\" [0 0 0]\nSurface \"plastic\"\nTranslate {} 0 0\nSphere 1.6 -1.6 1.6 360\nTranslate 1.5 -0.5 1\nSphere 1 -1 1 360\nWorldEnd\nFrameEnd\n",
            f64::from(n) * 0.3 - 0.8
        ));
    }
    let scene = dir.path().join("range.rib");
    std::fs::write(&scene, rib).unwrap();
    let local = dir.path().join("local");
    std::fs::create_dir_all(&local).unwrap();
    let o = Command::new(REYES).arg("render").arg(&scene).current_dir(&local).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let m = start_master(&dir.path().join("m"), None);
    let _workers: Vec<Proc> = (0..3).map(|k| m.worker(&format!("w{k}"), &[])).collect();
    let id = m.submit(&scene, &["--frames", "1-4"]);
    // Frames part-done at once, from `reyes job`'s frame lines ("frame N running D/T buckets").
    let mut most_at_once = 0;
    let deadline = Instant::now() + Duration::from_secs(300);
    let report = loop {
        let j = m.job(&id);
        let part_done = j
            .lines()
            .filter_map(|l| l.trim().strip_prefix("frame "))
            .filter(|l| l.contains(" running "))
            .filter_map(|l| l.split_whitespace().nth(2)?.split_once('/').and_then(|(d, t)| Some((d.parse::<u32>().ok()?, t.parse::<u32>().ok()?))))
            .filter(|&(d, t)| d > 0 && d < t)
            .count();
        most_at_once = most_at_once.max(part_done);
        if j.lines().next().is_some_and(|l| l.contains("  done  ")) {
            break j;
        }
        assert!(Instant::now() < deadline, "the range never finished:\n{j}");
        std::thread::sleep(Duration::from_millis(20));
    };
    let out = dir.path().join("out");
    std::fs::create_dir_all(&out).unwrap();
    let o = m.cmd(&["fetch", &id]).current_dir(&out).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for n in 1..=4 {
        let name = format!("sf{n}.tif");
        assert!(std::fs::read(local.join(&name)).unwrap() == std::fs::read(out.join(&name)).unwrap(), "{name}: the farm's frame differs from reyes render's");
    }
    let per_worker = buckets_per_worker(&report);
    eprintln!("frames part-done at once (most seen): {most_at_once}; buckets per worker {per_worker:?}");
    assert_eq!(per_worker.iter().map(|(_, n)| n).sum::<u64>(), 4 * 80, "{report}");
    assert!(most_at_once >= 2, "no two frames were ever rendered at once:\n{report}");
}

/// Delayed archives travel to the workers unexpanded (their deferred builds, the requests once
/// in the frame setup) and the worker rendering a bucket builds them: the image is `reyes
/// render`'s, byte for byte, with one archive file shared by every call and one off the image.
#[test]
fn delayed_archives_expanded_by_two_workers_render_byte_identically_to_render() {
    let dir = tempfile::tempdir().unwrap();
    let job = dir.path().join("job");
    std::fs::create_dir_all(&job).unwrap();
    std::fs::write(
        job.join("piece.rib"),
        "AttributeBegin\nColor [1 0.6 0.3]\nPointsPolygons [3 3 4] [0 1 2 2 1 3 1 4 5 3] \"P\" [-1 -1 0 1 -1 0 -1 1 0 1 1 0.4 1.6 -1 0.3 1.6 1 0.3]\nAttributeEnd\n\
         Translate 0 0 -0.3\nSurface \"plastic\"\nSphere 0.5 -0.5 0.5 360\n",
    )
    .unwrap();
    let mut rib = String::from("Format 96 64 1\nPixelSamples 2 2\nProjection \"perspective\" \"fov\" 45\nLightSource \"distantlight\" 1\nWorldBegin\n");
    for k in 0..12 {
        let (x, y, z) = (-3.0 + 0.55 * k as f32, 0.8 * ((k % 3) as f32 - 1.0), 7.0 + 0.5 * (k % 4) as f32);
        rib.push_str(&format!(
            "AttributeBegin\nTranslate {x} {y} {z}\nRotate {} 1 1 0\nProcedural \"DelayedReadArchive\" [\"piece.rib\"] [-1 1.6 -1 1 -0.8 0.5]\nAttributeEnd\n",
            17 * k
        ));
    }
    rib.push_str("AttributeBegin\nTranslate 60 0 7\nProcedural \"DelayedReadArchive\" [\"piece.rib\"] [-1 1.6 -1 1 -0.8 0.5]\nAttributeEnd\nWorldEnd\n");
    let scene = job.join("archives.rib");
    std::fs::write(&scene, rib).unwrap();
    let reference = render_reference(&scene, &dir.path().join("ref.tif"));
    let m = start_master(&dir.path().join("m"), None);
    let _workers: Vec<Proc> = (0..2).map(|k| m.worker(&format!("w{k}"), &[])).collect();
    let out = dir.path().join("farm.tif");
    let id = m.submit(&scene, &["--wait", "-o", out.to_str().unwrap()]);
    let report = m.job(&id);
    assert!(junk_bytes(&report) > 0, "the archives' primitives spill into later buckets: {report}");
    assert!(std::fs::read(&out).unwrap() == reference, "the farm's image differs from reyes render's");
}

/// Output variables travel in the workers' RESULTs beside the colour (a plane per display): a
/// scene with a global's, a compiled shader's output parameter's and a quantized AOV display
/// downloads every image byte-identical to `reyes render`'s, with 1, 2 and 3 workers.
#[test]
fn output_variable_displays_from_the_farm_are_byte_identical_to_render() {
    let dir = tempfile::tempdir().unwrap();
    let scene_dir = dir.path().join("scene");
    std::fs::create_dir_all(&scene_dir).unwrap();
    let scene = scene_dir.join("scene.rib");
    std::fs::write(
        &scene,
        "Declare \"height\" \"varying float\"\nFormat 80 48 1\nPixelSamples 2 2\nOption \"limits\" \"bucketsize\" [16 16]\nProjection \"perspective\" \"fov\" 40\n\
         Display \"beauty.tif\" \"file\" \"rgba\"\nDisplay \"+n.tif\" \"file\" \"N\" \"quantize\" [128 255 0 255]\nDisplay \"+height.tif\" \"file\" \"height\"\n\
         Display \"+diff.exr\" \"exr\" \"color diff\"\nWorldBegin\nLightSource \"distantlight\" 1\nTranslate 0 0 5\nSurface \"outputs\"\n\
         AttributeBegin\nTranslate -1 0 0\nSphere 1 -1 1 360\nAttributeEnd\nAttributeBegin\nTranslate 1.2 0 1\nOpacity 0.5 0.5 0.5\nSphere 1 -1 1 360\nAttributeEnd\nWorldEnd\n",
    )
    .unwrap();
    std::fs::write(
        scene_dir.join("outputs.sl"),
        "surface outputs(output varying float height = 0; output varying color diff = 0;) {\n  height = ycomp(P);\n  diff = color(s, t, 0.5) * diffuse(normalize(N));\n  Oi = Os;\n  Ci = Os * Cs * diff;\n}\n",
    )
    .unwrap();
    let names = ["beauty.tif", "n.tif", "height.tif", "diff.exr"];
    let reference = dir.path().join("ref");
    std::fs::create_dir_all(&reference).unwrap();
    render_reference(&scene, &reference.join("beauty.tif"));
    let m = start_master(&dir.path().join("m"), None);
    let mut workers = Vec::new();
    for n in 1..=3usize {
        workers.push(m.worker(&format!("w{n}"), &[]));
        let out = dir.path().join(format!("farm{n}"));
        std::fs::create_dir_all(&out).unwrap();
        let o = m.cmd(&["submit", scene.to_str().unwrap(), "--wait"]).current_dir(&out).output().unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        for name in names {
            let a = std::fs::read(reference.join(name)).unwrap_or_else(|e| panic!("reyes render wrote no {name}: {e}"));
            let b = std::fs::read(out.join(name)).unwrap_or_else(|e| panic!("the farm wrote no {name}: {e}"));
            assert!(a == b, "{n} worker(s): {name} differs from reyes render's");
        }
    }
}

/// A three-frame scene whose first frame bakes a light's colour into `glow.ptc` (`bake3d()`) and a
/// surface's (s, t) pattern into `stripes.bake` (`bake()`), and whose second frame lights the same
/// view by reading the cloud back with `texture3d()` (tests/scenes/pointcloud, tests/scenes/bake);
/// the third is [`HIDDEN_FRAME`].
/// A third frame for [`write_baking_scene`]: an opaque wall across the view and, behind it, a
/// small sphere inside one bucket, which `reyes render` culls unshaded (the wall is sampled
/// first) and so does not bake into `hidden.ptc`. Sampled later (a worker's early forwarding),
/// the wall would not hide it yet, and the farm would bake points `reyes render` does not.
const HIDDEN_FRAME: &str = "FrameBegin 3\nFormat 64 48 1\nPixelSamples 2 2\nOption \"limits\" \"bucketsize\" [16 16]\nDisplay \"hidden.tif\" \"file\" \"rgba\"\n\
     Projection \"perspective\" \"fov\" [40]\nWorldBegin\n  LightSource \"glow\" 1 \"float bake\" [1] \"string cloud\" [\"hidden.ptc\"]\n  Surface \"matte\"\n\
     \x20 AttributeBegin\n  Translate 0 0 5\n  Polygon \"P\" [-10 -10 0  -10 10 0  10 10 0  10 -10 0]\n  AttributeEnd\n\
     \x20 AttributeBegin\n  Translate 0.5 0 8\n  Sphere 0.05 -0.05 0.05 360\n  AttributeEnd\nWorldEnd\nFrameEnd\n";

/// A fourth frame for [`baked_point_clouds_and_2d_bakes_from_two_workers_are_reyes_renders_bytes_and_a_later_frame_reads_the_cloud`]:
/// [`HIDDEN_FRAME`] as frame 4 into `unhidden.*`, with `Attribute "cull" "hidden" 0` when
/// `keep` (so that the hidden sphere is shaded and bakes, still hidden in the image).
/// Its cloud goes into a folder, `maps/unhidden.ptc`, which `reyes fetch` keeps.
fn unhidden_frame(keep: bool) -> String {
    let frame = HIDDEN_FRAME.replace("FrameBegin 3", "FrameBegin 4").replace("hidden.", "unhidden.").replace("\"unhidden.ptc\"", "\"maps/unhidden.ptc\"");
    if keep { frame.replace("  Surface \"matte\"\n", "  Surface \"matte\"\n  Attribute \"cull\" \"hidden\" 0\n") } else { frame }
}

/// `size` is the image's width and height in pixels (16-pixel buckets).
fn write_baking_scene(dir: &Path, size: (u32, u32)) -> PathBuf {
    std::fs::create_dir_all(dir).unwrap();
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/scenes");
    for (from, name) in [("pointcloud", "glow.sl"), ("pointcloud", "world.rib"), ("bake", "stripes.sl")] {
        std::fs::copy(root.join(from).join(name), dir.join(name)).unwrap();
    }
    let view = format!(
        "Format {} {} 1\nPixelSamples 2 2\nOption \"limits\" \"bucketsize\" [16 16]\nProjection \"perspective\" \"fov\" [40]\nTranslate 0 0 9\nRotate -120 1 0 0\n",
        size.0, size.1
    );
    let rib = format!(
        "FrameBegin 1\n{view}Display \"bake.tif\" \"file\" \"rgba\"\nWorldBegin\n  LightSource \"glow\" 1 \"float bake\" [1]\n  Surface \"matte\"\n  ReadArchive \"world.rib\"\n\
         \x20 AttributeBegin\n  Surface \"stripes\" \"float bake\" [1]\n  Translate 0 0 1.5\n  Patch \"bilinear\" \"P\" [-1 1 0  1 1 0  -1 -1 0  1 -1 0]\n  AttributeEnd\nWorldEnd\nFrameEnd\n\
         FrameBegin 2\n{view}Display \"lookup.tif\" \"file\" \"rgba\"\nWorldBegin\n  LightSource \"glow\" 1 \"float bake\" [0]\n  Surface \"matte\"\n  ReadArchive \"world.rib\"\nWorldEnd\nFrameEnd\n{HIDDEN_FRAME}"
    );
    std::fs::write(dir.join("bake.rib"), rib).unwrap();
    dir.join("bake.rib")
}

/// The farm gathers what each bucket's shaders bake with its RESULT, merges it as `reyes render`
/// does and writes the files into the job's output folder, where the next frame's `texture3d()`
/// finds the cloud: every file, baked and rendered, is `reyes render`'s, byte for byte. Two
/// workers, with tail sharing and early start asked for: a baking frame uses neither, nor a
/// worker's early forwarding (with them, the third frame's `hidden.ptc` gains the hidden
/// sphere's points: checked by hand, 279,594 bytes against `reyes render`'s 277,434). A fourth
/// frame ([`unhidden_frame`]) keeps that sphere with `Attribute "cull" "hidden" 0`: it bakes on
/// the farm as in `reyes render`, and the image is the frame's without the attribute.
#[test]
fn baked_point_clouds_and_2d_bakes_from_two_workers_are_reyes_renders_bytes_and_a_later_frame_reads_the_cloud() {
    let dir = tempfile::tempdir().unwrap();
    let local = dir.path().join("local");
    // With a fourth frame: the third's with the hidden sphere kept for baking.
    let with_unhidden = |dir: &Path| {
        let scene = write_baking_scene(dir, (64, 48));
        let rib = std::fs::read_to_string(&scene).unwrap() + &unhidden_frame(true);
        std::fs::write(&scene, rib).unwrap();
        scene
    };
    let scene = with_unhidden(&local);
    std::fs::create_dir_all(local.join("maps")).unwrap();
    let o = Command::new(REYES).arg("render").arg("bake.rib").current_dir(&local).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let m = start_master_with(&dir.path().join("m"), None, "127.0.0.1:0", &["--share-parts", "4", "--early-start-mib", "80"]);
    let _workers: Vec<Proc> = (0..2).map(|k| m.worker(&format!("w{k}"), &[])).collect();
    // Both registered before the job comes, so that both render part of it.
    m.wait_workers(2);
    let id = m.submit(&with_unhidden(&dir.path().join("farm")), &[]);
    let job = m.wait_state(&id, "done", Duration::from_secs(120));
    let per_worker = buckets_per_worker(&job);
    assert!(per_worker.len() == 2 && per_worker.iter().all(|(_, n)| *n > 0), "both workers rendered: {per_worker:?}\n{job}");
    // The baking frame's buckets were rendered whole and once final. The lookup frame's light
    // calls bake3d() too, in a branch its "bake" 0 rules out: that frame renders as one that
    // bakes nothing.
    let logs = String::from_utf8_lossy(&m.run(&["logs", &id]).stdout).into_owned();
    assert!(logs.contains("frame 1 started: 12 buckets (its shaders bake files: each bucket is rendered whole once final"), "{logs}");
    assert!(logs.contains("frame 2 started: 12 buckets\n"), "{logs}");
    // The fourth frame keeps every piece out of occlusion culling, so what it bakes depends on
    // no order: it keeps early start (and tail sharing: the next test), and its cloud below is
    // still `reyes render`'s.
    assert!(logs.contains("frame 4 started: 12 buckets (its shaders bake files, from pieces kept out of occlusion culling"), "{logs}");
    let fetched = dir.path().join("fetched");
    std::fs::create_dir_all(&fetched).unwrap();
    let o = m.cmd(&["fetch", &id]).current_dir(&fetched).output().unwrap();
    assert!(o.status.success(), "fetch failed: {}", String::from_utf8_lossy(&o.stderr));
    for name in ["glow.ptc", "stripes.bake", "bake.tif", "lookup.tif", "hidden.ptc", "hidden.tif", "maps/unhidden.ptc", "unhidden.tif"] {
        let a = std::fs::read(local.join(name)).unwrap_or_else(|e| panic!("reyes render wrote no {name}: {e}"));
        let b = std::fs::read(fetched.join(name)).unwrap_or_else(|e| panic!("the farm wrote no {name}: {e}\n{job}"));
        assert!(a == b, "{name}: the farm's bytes differ from reyes render's ({} and {} bytes)", a.len(), b.len());
    }
    // "cull" "hidden" 0: the hidden sphere (camera z about 8; the wall is at 5) bakes, and the
    // image stays the culled frame's.
    let read_cloud = |name: &str| reyes_core::pointcloud::PointCloud::from_bytes(&std::fs::read(fetched.join(name)).unwrap(), Path::new(name)).unwrap();
    let sphere_points = |c: &reyes_core::pointcloud::PointCloud| (0..c.len()).filter(|&i| c.point(i)[2] > 7.0).count();
    let (hidden, unhidden) = (read_cloud("hidden.ptc"), read_cloud("maps/unhidden.ptc"));
    assert_eq!(sphere_points(&hidden), 0, "culled, the hidden sphere bakes nothing");
    assert!(sphere_points(&unhidden) > 10, "kept, it bakes ({} points)", sphere_points(&unhidden));
    assert_eq!(unhidden.len() - sphere_points(&unhidden), hidden.len(), "the wall bakes the same points");
    // The image is the frame's without the attribute (the same frame number: the dither is
    // seeded by it).
    let control = dir.path().join("control");
    std::fs::create_dir_all(control.join("maps")).unwrap();
    std::fs::copy(local.join("glow.sl"), control.join("glow.sl")).unwrap();
    std::fs::write(control.join("unhidden.rib"), unhidden_frame(false)).unwrap();
    let o = Command::new(REYES).arg("render").arg("unhidden.rib").current_dir(&control).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(std::fs::read(control.join("unhidden.tif")).unwrap() == std::fs::read(fetched.join("unhidden.tif")).unwrap(), "the sphere stays hidden: the same image bytes");
    let cloud = reyes_core::pointcloud::PointCloud::from_bytes(&std::fs::read(fetched.join("glow.ptc")).unwrap(), Path::new("glow.ptc")).unwrap();
    assert!(cloud.len() > 1000, "{} points", cloud.len());
    // The second frame read the cloud: without it (a lookup finds nothing) its image differs.
    let bare = dir.path().join("bare");
    std::fs::create_dir_all(&bare).unwrap();
    let only_lookup = std::fs::read_to_string(&scene).unwrap();
    let only_lookup = &only_lookup[only_lookup.find("FrameBegin 2").unwrap()..only_lookup.find("FrameBegin 3").unwrap()];
    std::fs::write(bare.join("lookup.rib"), only_lookup).unwrap();
    for name in ["glow.sl", "world.rib"] {
        std::fs::copy(local.join(name), bare.join(name)).unwrap();
    }
    let o = Command::new(REYES).arg("render").arg("lookup.rib").current_dir(&bare).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(std::fs::read(bare.join("lookup.tif")).unwrap() != std::fs::read(fetched.join("lookup.tif")).unwrap(), "the cloud changed nothing in the second frame");
}

/// A frame whose baking pieces are all kept out of occlusion culling (`Attribute "cull"
/// "hidden" 0`, here under a light that bakes) bakes the same points in any order and in any
/// cut: the farm shares its tail in bands (early start off, so that the last buckets are leased
/// last), each band shading and baking what reaches its rows, and the merged cloud and the
/// image are still `reyes render`'s bytes.
#[test]
fn a_frame_baking_only_pieces_kept_out_of_occlusion_culling_shares_its_tail_and_bakes_reyes_renders_points() {
    let dir = tempfile::tempdir().unwrap();
    let glow = Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/scenes/pointcloud/glow.sl");
    let folder = |name: &str| {
        let d = dir.path().join(name);
        std::fs::create_dir_all(d.join("maps")).unwrap();
        std::fs::copy(&glow, d.join("glow.sl")).unwrap();
        std::fs::write(d.join("frame.rib"), unhidden_frame(true)).unwrap();
        d
    };
    let local = folder("local");
    let o = Command::new(REYES).arg("render").arg("frame.rib").current_dir(&local).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let m = start_master_with(&dir.path().join("m"), None, "127.0.0.1:0", &["--share-parts", "4"]);
    let _workers: Vec<Proc> = (0..2).map(|k| m.worker(&format!("w{k}"), &[])).collect();
    m.wait_workers(2);
    let id = m.submit(&folder("farm").join("frame.rib"), &[]);
    let job = m.wait_state(&id, "done", Duration::from_secs(120));
    assert!(stat(&job, "shared") >= 1, "the tail was shared\n{job}");
    let fetched = dir.path().join("fetched");
    fetch_all(&m, &id, &fetched);
    for name in ["maps/unhidden.ptc", "unhidden.tif"] {
        let (a, b) = (std::fs::read(local.join(name)).unwrap(), std::fs::read(fetched.join(name)).unwrap());
        assert!(a == b, "{name}: the farm's bytes differ from reyes render's ({} and {} bytes)\n{job}", a.len(), b.len());
    }
}

/// Fetches every output of job `id` into `into`.
fn fetch_all(m: &Master, id: &str, into: &Path) {
    std::fs::create_dir_all(into).unwrap();
    let o = m.cmd(&["fetch", id]).current_dir(into).output().unwrap();
    assert!(o.status.success(), "fetch failed: {}", String::from_utf8_lossy(&o.stderr));
}

/// Buckets given to another worker keep the baked files `reyes render`'s: re-issued when their
/// worker dies after forwarding its junk, before its RESULT (its bucket is rendered again,
/// baked again, and counted once), and stolen from a slow worker (the bucket's points come from
/// the lease whose RESULT the master takes).
#[test]
fn baked_files_stay_reyes_renders_bytes_when_buckets_are_reissued_after_a_worker_dies_or_stolen_from_a_slow_one() {
    let dir = tempfile::tempdir().unwrap();
    let local = dir.path().join("local");
    write_baking_scene(&local, (160, 120));
    let o = Command::new(REYES).arg("render").arg("bake.rib").current_dir(&local).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let compare = |fetched: &Path, case: &str| {
        for name in ["glow.ptc", "stripes.bake", "bake.tif", "lookup.tif", "hidden.ptc", "hidden.tif"] {
            let a = std::fs::read(local.join(name)).unwrap();
            let b = std::fs::read(fetched.join(name)).unwrap_or_else(|e| panic!("{case}: the farm wrote no {name}: {e}"));
            assert!(a == b, "{case}: {name} differs from reyes render's");
        }
    };
    // A worker that dies after its first FORWARDED, before that bucket's RESULT.
    let m = start_master(&dir.path().join("died"), None);
    let mut doomed = m.worker("doomed", &["--die-after-forwarded"]);
    let id = m.submit(&write_baking_scene(&dir.path().join("died-scene"), (160, 120)), &[]);
    assert_eq!(doomed.0.wait().unwrap().code(), Some(137), "the crash hook fired");
    let _rescue = m.worker("rescue", &[]);
    let job = m.wait_state(&id, "done", Duration::from_secs(60));
    assert!(stat(&job, "re-issued") >= 1, "{job}");
    assert_eq!(buckets_per_worker(&job).iter().map(|c| c.1).sum::<u64>(), 2 * 80 + 12, "no bucket counted twice: {job}");
    fetch_all(&m, &id, &dir.path().join("died-out"));
    compare(&dir.path().join("died-out"), "re-issued");
    drop(m);
    // A slow worker whose queued buckets the fast ones take.
    let m = start_master(&dir.path().join("slow"), None);
    let _slow = m.worker("slow", &["--slow-last-part-ms", "150"]);
    let _fast: Vec<Proc> = (0..2).map(|k| m.worker(&format!("fast{k}"), &[])).collect();
    let id = m.submit(&write_baking_scene(&dir.path().join("slow-scene"), (160, 120)), &[]);
    let job = m.wait_state(&id, "done", Duration::from_secs(120));
    assert!(stat(&job, "stolen") >= 1, "{job}");
    assert_eq!(buckets_per_worker(&job).iter().map(|c| c.1).sum::<u64>(), 2 * 80 + 12, "no bucket counted twice: {job}");
    fetch_all(&m, &id, &dir.path().join("slow-out"));
    compare(&dir.path().join("slow-out"), "stolen");
}

/// A master SIGKILLed while a frame bakes: the restarted master does not resume that frame from
/// its journal (the points of the buckets done before are not journaled) but renders it again
/// from its start, and every file is still `reyes render`'s.
#[test]
fn a_master_killed_while_a_frame_bakes_renders_that_frame_again_from_its_start_with_reyes_renders_bytes() {
    let dir = tempfile::tempdir().unwrap();
    let local = dir.path().join("local");
    write_baking_scene(&local, (320, 240));
    let o = Command::new(REYES).arg("render").arg("bake.rib").current_dir(&local).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let data = dir.path().join("m");
    let m = start_master(&data, None);
    let listen = m.url.trim_start_matches("http://").to_string();
    // Slowed, so that the kill lands inside the first (baking) frame of 300 buckets.
    let _workers = [m.worker("a", &["--slow-last-part-ms", "10"]), m.worker("b", &["--slow-last-part-ms", "10"])];
    let id = m.submit(&write_baking_scene(&dir.path().join("farm"), (320, 240)), &[]);
    let deadline = Instant::now() + Duration::from_secs(60);
    let seen_done = loop {
        let job = m.job(&id);
        if let Some((d, t)) = current_buckets(&job)
            && job.contains("frame 1 running")
            && d * 3 >= t
        {
            break d;
        }
        assert!(Instant::now() < deadline, "the first frame never got a third done:\n{job}");
        std::thread::sleep(Duration::from_millis(5));
    };
    // A moment for the journal's batch holding those buckets to land, then SIGKILL.
    std::thread::sleep(Duration::from_millis(150));
    assert!(m.job(&id).contains("frame 1 running"), "the kill must land in the baking frame");
    drop(m);
    let m = start_master_at(&data, None, &listen);
    let job = m.wait_state(&id, "done", Duration::from_secs(120));
    assert_eq!(buckets_restored(&job), 0, "{seen_done} buckets were done before the kill, none is restored:\n{job}");
    assert_eq!(buckets_per_worker(&job).iter().map(|c| c.1).sum::<u64>(), 2 * 300 + 12, "the restarted master rendered every frame whole:\n{job}");
    let fetched = dir.path().join("fetched");
    fetch_all(&m, &id, &fetched);
    for name in ["glow.ptc", "stripes.bake", "bake.tif", "lookup.tif", "hidden.ptc", "hidden.tif"] {
        let a = std::fs::read(local.join(name)).unwrap();
        let b = std::fs::read(fetched.join(name)).unwrap_or_else(|e| panic!("the farm wrote no {name}: {e}\n{job}"));
        assert!(a == b, "{name} differs from reyes render's after the restart");
    }
}
