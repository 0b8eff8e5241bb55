//! `reyes sweep` end to end on small scenes: the CSV's rows and columns, resuming, that more
//! pixel samples bring the image closer to the reference, and a sweep on a real farm (master
//! and worker processes on 127.0.0.1).

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

fn scene(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join(rel)
}

/// Runs `reyes sweep` and returns its stderr; panics when it fails.
fn sweep(args: &[&str]) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_reyes")).arg("sweep").args(args).env_remove("REYES_MASTER").env_remove("REYES_TOKEN").output().expect("run reyes");
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "reyes sweep {args:?} failed:\n{stderr}");
    stderr
}

const COLUMNS: &str = "key,series,shading_rate,pixel_samples_x,pixel_samples_y,filter,jitter,eye_splits,grid_size,bucket_size,threads,repeat,wall_seconds,cpu_seconds,micropolygons,samples,peak_rss_bytes,rmse,psnr,ssim,max_error,thumbnail,runner,workers,junk_bytes,junk_prims,junk_grids,prims_sent,prims_bytes,buckets_done,buckets_reissued,crack_prevention,texture_filter";

/// Rows of a sweep CSV as maps column → value.
fn rows(csv: &str) -> Vec<std::collections::HashMap<String, String>> {
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().expect("header").split(',').collect();
    lines.map(|l| header.iter().map(|h| h.to_string()).zip(l.split(',').map(str::to_string)).collect()).collect()
}

fn num(row: &std::collections::HashMap<String, String>, column: &str) -> f64 {
    row[column].parse().unwrap_or_else(|_| panic!("{column} = {:?}", row[column]))
}

#[test]
fn sweep_csv_has_one_row_per_unique_setting_and_resuming_skips_done_rows() {
    let dir = tempfile::tempdir().expect("tmp");
    let out = dir.path().join("sweep");
    let out_s = out.to_str().expect("utf-8 path");
    let scene = scene("tests/scenes/opaque_small.rib");
    let scene_s = scene.to_str().expect("utf-8 path");
    let base = ["--shading-rate", "2,1", "--filter", "box:1", "--jitter", "off", "--crack-prevention", "stitch,none", "--threads", "2", "--out", out_s, scene_s];
    sweep(&[&["--pixel-samples", "1,2"], &base[..]].concat());
    let csv = std::fs::read_to_string(out.join("sweep.csv")).expect("csv");
    assert_eq!(csv.lines().next(), Some(COLUMNS));
    let first = rows(&csv);
    // The scene has PixelSamples 2 2, ShadingRate 1, gaussian 2, jitter on: baseline, sr 2, sr 1,
    // ps 1, box:1, jitter off, no crack prevention, and the grid's (sr 2, ps 1) and (sr 1, ps 1) —
    // the rest coincide.
    assert_eq!(first.len(), 9, "{csv}");
    let keys: std::collections::HashSet<&String> = first.iter().map(|r| &r["key"]).collect();
    assert_eq!(keys.len(), 9);
    assert_eq!(first.iter().filter(|r| r["crack_prevention"] == "none").map(|r| r["series"].as_str()).collect::<Vec<_>>(), vec!["crack_prevention"]);
    for series in ["baseline", "shading_rate", "pixel_samples", "filter", "jitter", "crack_prevention", "sr×ps"] {
        assert!(first.iter().any(|r| r["series"] == series), "no {series} row:\n{csv}");
    }
    for r in &first {
        assert_eq!(r.len(), COLUMNS.split(',').count());
        assert!(num(r, "wall_seconds") > 0.0 && num(r, "micropolygons") > 0.0 && num(r, "samples") > 0.0, "{r:?}");
        let rmse = num(r, "rmse");
        assert!(rmse > 0.0 && rmse < 0.5, "{r:?}");
        assert!((-1.0..=1.0).contains(&num(r, "ssim")));
        assert!(num(r, "max_error") >= rmse);
        assert!(out.join(&r["thumbnail"]).is_file());
    }
    // Samples taken follow PixelSamples: ps 1 takes about a quarter of ps 2 at the same shading rate.
    let samples_of = |sr: &str, ps: &str| {
        first.iter().find(|r| r["shading_rate"] == sr && r["pixel_samples_x"] == ps && r["filter"] == "gaussian:2" && r["jitter"] == "on").map(|r| num(r, "samples")).expect("row")
    };
    let ratio = samples_of("2", "2") / samples_of("2", "1");
    assert!((3.0..=5.0).contains(&ratio), "samples ratio {ratio}");
    for f in ["reference.exr", "error_vs_time.svg", "error_vs_time.png", "contact_sheet.svg", "contact_sheet.png"] {
        assert!(out.join(f).is_file(), "{f} missing");
    }

    // Rerun: nothing is rendered again, the CSV is unchanged byte for byte.
    let stderr = sweep(&[&["--pixel-samples", "1,2"], &base[..]].concat());
    assert!(stderr.contains("9 of 9 settings already"), "{stderr}");
    assert_eq!(std::fs::read_to_string(out.join("sweep.csv")).expect("csv"), csv);

    // A longer list adds only the new settings (ps 4 alone and in the grid) after the old rows.
    let stderr = sweep(&[&["--pixel-samples", "1,2,4"], &base[..]].concat());
    assert!(stderr.contains("9 of 12 settings already"), "{stderr}");
    let grown = std::fs::read_to_string(out.join("sweep.csv")).expect("csv");
    assert!(grown.starts_with(&csv));
    assert_eq!(rows(&grown).len(), 12);
}

#[test]
fn more_pixel_samples_lower_the_error_against_the_reference() {
    let dir = tempfile::tempdir().expect("tmp");
    let out = dir.path().join("sweep");
    let scene = scene("tests/scenes/teapot_small.rib");
    sweep(&["--shading-rate", "1", "--pixel-samples", "1,8", "--filter", "none", "--out", out.to_str().expect("utf-8"), scene.to_str().expect("utf-8")]);
    let csv = std::fs::read_to_string(out.join("sweep.csv")).expect("csv");
    let all = rows(&csv);
    let rmse_at = |ps: &str| all.iter().find(|r| r["series"] == "pixel_samples" && r["pixel_samples_x"] == ps).map(|r| num(r, "rmse")).expect("row");
    let (coarse, fine) = (rmse_at("1"), rmse_at("8"));
    // Aliasing error falls roughly with the sample spacing; demand a clear drop, not an exact rate.
    assert!(fine < 0.7 * coarse, "rmse with 8x8 samples {fine} is not clearly below 1x1's {coarse}");
}

#[test]
fn a_reference_of_another_size_is_an_error() {
    let dir = tempfile::tempdir().expect("tmp");
    let out = dir.path().join("sweep");
    let scene = scene("tests/scenes/opaque_small.rib");
    // A crop changes the image size; the user's reference is the full frame.
    sweep(&["--shading-rate", "1", "--pixel-samples", "1", "--filter", "none", "--out", out.to_str().expect("utf-8"), scene.to_str().expect("utf-8")]);
    let reference = out.join("reference.exr");
    let out2 = dir.path().join("cropped");
    let result = Command::new(env!("CARGO_BIN_EXE_reyes"))
        .args(["sweep", "--shading-rate", "1", "--pixel-samples", "1", "--filter", "none", "--crop", "0,32,0,32", "--reference"])
        .arg(&reference)
        .arg("--out")
        .arg(&out2)
        .arg(&scene)
        .output()
        .expect("run");
    assert!(!result.status.success());
    assert!(String::from_utf8_lossy(&result.stderr).contains("sizes differ"), "{}", String::from_utf8_lossy(&result.stderr));
}

/// A child process killed when dropped.
struct Proc(Child);

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Starts `reyes master` on a free loopback port with a token; returns it and its URL.
fn start_master(data: &Path, token: &str) -> (Proc, String) {
    let addr_file = data.join("addr");
    let proc = Proc(
        Command::new(env!("CARGO_BIN_EXE_reyes"))
            .args(["master", "--listen", "127.0.0.1:0", "--token", token, "--addr-file"])
            .arg(&addr_file)
            .arg("--data-dir")
            .arg(data.join("master"))
            .env_remove("REYES_TOKEN")
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("spawn master"),
    );
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        if let Ok(addr) = std::fs::read_to_string(&addr_file) {
            return (proc, format!("http://{addr}"));
        }
        assert!(Instant::now() < deadline, "master did not start");
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn sweep_on_the_farm_records_job_costs_and_matches_the_local_errors() {
    let dir = tempfile::tempdir().expect("tmp");
    let (_master, url) = start_master(dir.path(), "sweep-secret");
    let _worker = Proc(
        Command::new(env!("CARGO_BIN_EXE_reyes"))
            .args(["worker", "--threads", "1", "--name", "w1", "--master", &url, "--token", "sweep-secret"])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("spawn worker"),
    );
    let scene = scene("tests/scenes/opaque_small.rib");
    // Two settings: the scene's own (ShadingRate 1, 2x2 samples) and ShadingRate 1 forced on
    // every primitive (the sr x ps grid point coincides with it).
    let knobs = ["--shading-rate", "1", "--pixel-samples", "2", "--filter", "none"];
    let local = dir.path().join("local");
    sweep(&[&knobs[..], &["--out", local.to_str().expect("utf-8"), scene.to_str().expect("utf-8")]].concat());
    let farm = dir.path().join("farm");
    // The master comes from REYES_MASTER, the token from --token.
    let out = Command::new(env!("CARGO_BIN_EXE_reyes"))
        .arg("sweep")
        .args(knobs)
        .args(["--token", "sweep-secret", "--reference"])
        .arg(local.join("reference.exr"))
        .arg("--out")
        .arg(&farm)
        .arg(&scene)
        .env("REYES_MASTER", &url)
        .env_remove("REYES_TOKEN")
        .output()
        .expect("run reyes");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "farm sweep failed:\n{stderr}");
    let csv = std::fs::read_to_string(farm.join("sweep.csv")).expect("csv");
    assert_eq!(csv.lines().next(), Some(COLUMNS));
    let farm_rows = rows(&csv);
    let local_rows = rows(&std::fs::read_to_string(local.join("sweep.csv")).expect("csv"));
    assert_eq!(farm_rows.len(), 2, "{csv}");
    for r in &farm_rows {
        assert_eq!(r["runner"], "farm", "{r:?}");
        assert_eq!(num(r, "workers"), 1.0, "{r:?}");
        // 96x64 pixels in 16-pixel buckets, no worker lost.
        assert_eq!((num(r, "buckets_done"), num(r, "buckets_reissued")), (24.0, 0.0), "{r:?}");
        assert!(num(r, "prims_sent") > 0.0 && num(r, "prims_bytes") > 0.0, "{r:?}");
        // The sphere and the cylinder span many buckets: their pieces travel as junk.
        assert!(num(r, "junk_bytes") > 0.0 && num(r, "junk_prims") + num(r, "junk_grids") > 0.0, "{r:?}");
        assert!(num(r, "wall_seconds") > 0.0 && num(r, "micropolygons") > 0.0, "{r:?}");
        assert!(farm.join(&r["thumbnail"]).is_file());
        // The farm renders what the local renderer renders: the same error against the reference.
        let same = local_rows.iter().find(|l| l["key"] == r["key"]).unwrap_or_else(|| panic!("no local row for {}", r["key"]));
        assert_eq!(same["runner"], "local");
        for column in ["rmse", "psnr", "ssim", "max_error", "micropolygons", "samples"] {
            assert_eq!(r[column], same[column], "{column} of {}", r["key"]);
        }
    }
    // Resuming a farm folder without the master is refused, not silently run locally.
    let again = Command::new(env!("CARGO_BIN_EXE_reyes")).arg("sweep").args(knobs).arg("--out").arg(&farm).arg(&scene).env_remove("REYES_MASTER").output().expect("run");
    assert!(!again.status.success());
    assert!(String::from_utf8_lossy(&again.stderr).contains("measured farm"), "{}", String::from_utf8_lossy(&again.stderr));
}
