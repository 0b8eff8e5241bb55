//! `reyes sweep` end to end on small scenes: the CSV's rows and columns, resuming, and that more
//! pixel samples bring the image closer to the reference.

use std::path::{Path, PathBuf};
use std::process::Command;

fn scene(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join(rel)
}

/// Runs `reyes sweep` and returns its stderr; panics when it fails.
fn sweep(args: &[&str]) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_reyes")).arg("sweep").args(args).output().expect("run reyes");
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "reyes sweep {args:?} failed:\n{stderr}");
    stderr
}

const COLUMNS: &str = "key,series,shading_rate,pixel_samples_x,pixel_samples_y,filter,jitter,eye_splits,grid_size,bucket_size,threads,repeat,wall_seconds,cpu_seconds,micropolygons,samples,peak_rss_bytes,rmse,psnr,ssim,max_error,thumbnail";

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
    let base = ["--shading-rate", "2,1", "--filter", "box:1", "--jitter", "off", "--threads", "2", "--out", out_s, scene_s];
    sweep(&[&["--pixel-samples", "1,2"], &base[..]].concat());
    let csv = std::fs::read_to_string(out.join("sweep.csv")).expect("csv");
    assert_eq!(csv.lines().next(), Some(COLUMNS));
    let first = rows(&csv);
    // The scene has PixelSamples 2 2, ShadingRate 1, gaussian 2, jitter on: baseline, sr 2, sr 1,
    // ps 1, box:1, jitter off, and the grid's (sr 2, ps 1) and (sr 1, ps 1) — the rest coincide.
    assert_eq!(first.len(), 8, "{csv}");
    let keys: std::collections::HashSet<&String> = first.iter().map(|r| &r["key"]).collect();
    assert_eq!(keys.len(), 8);
    for series in ["baseline", "shading_rate", "pixel_samples", "filter", "jitter", "sr×ps"] {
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
    let samples_of = |sr: &str, ps: &str| first.iter().find(|r| r["shading_rate"] == sr && r["pixel_samples_x"] == ps && r["filter"] == "gaussian:2" && r["jitter"] == "on").map(|r| num(r, "samples")).expect("row");
    let ratio = samples_of("2", "2") / samples_of("2", "1");
    assert!((3.0..=5.0).contains(&ratio), "samples ratio {ratio}");
    for f in ["reference.exr", "error_vs_time.svg", "error_vs_time.png", "contact_sheet.svg", "contact_sheet.png"] {
        assert!(out.join(f).is_file(), "{f} missing");
    }

    // Rerun: nothing is rendered again, the CSV is unchanged byte for byte.
    let stderr = sweep(&[&["--pixel-samples", "1,2"], &base[..]].concat());
    assert!(stderr.contains("8 of 8 settings already"), "{stderr}");
    assert_eq!(std::fs::read_to_string(out.join("sweep.csv")).expect("csv"), csv);

    // A longer list adds only the new settings (ps 4 alone and in the grid) after the old rows.
    let stderr = sweep(&[&["--pixel-samples", "1,2,4"], &base[..]].concat());
    assert!(stderr.contains("8 of 11 settings already"), "{stderr}");
    let grown = std::fs::read_to_string(out.join("sweep.csv")).expect("csv");
    assert!(grown.starts_with(&csv));
    assert_eq!(rows(&grown).len(), 11);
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
