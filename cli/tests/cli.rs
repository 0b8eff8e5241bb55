//! The `reyes` binary as a user runs it: render, check, exit codes.
#![allow(clippy::unwrap_used)] // tests: a failed unwrap is a failed test

use std::path::{Path, PathBuf};
use std::process::Command;

fn reyes() -> Command {
    Command::new(env!("CARGO_BIN_EXE_reyes"))
}

fn repo(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join(rel)
}

#[test]
fn render_writes_the_requested_file_with_crop_and_stats() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("t.png");
    let o = reyes()
        .args(["render", "--quiet", "--threads", "2", "--crop", "0,64,0,48", "--stats=json", "-o"])
        .arg(&out)
        .arg(repo("tests/scenes/teapot_small.rib"))
        .output()
        .expect("run");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let img = image::open(&out).expect("png written");
    assert_eq!((img.width(), img.height()), (64, 48), "the crop window is the image");
    let stats: serde_json::Value = serde_json::from_slice(&o.stdout).expect("json stats");
    assert!(stats[0]["micropolygons"].as_u64().unwrap_or(0) > 0);
    assert!(stats[0]["samples"].as_u64().unwrap_or(0) > 0);
    assert_eq!(stats[0]["effects"].as_array().map(Vec::len), Some(2), "opacity and matte");
}

#[test]
fn render_of_one_bucket_and_bad_flags() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("b.tif");
    let o = reyes().args(["render", "--quiet", "--bucket", "1,1", "-o"]).arg(&out).arg(repo("tests/scenes/opaque_small.rib")).output().expect("run");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(out.is_file());
    let o = reyes().args(["render", "--bucket", "99,99"]).arg(repo("tests/scenes/opaque_small.rib")).output().expect("run");
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("outside"), "{}", String::from_utf8_lossy(&o.stderr));
    // Flags the command cannot use are usage errors (2), as clap's own are.
    let o = reyes().args(["render", "--crop", "1,2,3"]).arg(repo("tests/scenes/opaque_small.rib")).output().expect("run");
    assert_eq!(o.status.code(), Some(2));
    for bad in [&["--shading-rate", "0"][..], &["--bucket-size", "0"], &["--pixel-samples", "0"], &["-o", "x.jpg"], &["-o", "noextension"]] {
        let o = reyes().arg("render").args(bad).arg(repo("tests/scenes/opaque_small.rib")).current_dir(dir.path()).output().expect("run");
        assert_eq!(o.status.code(), Some(2), "{bad:?}: {}", String::from_utf8_lossy(&o.stderr));
    }
    assert!(!dir.path().join("x.jpg").exists() && !dir.path().join("noextension").exists());
}

/// Writes `text` as `name` in `dir` and runs `reyes check` on it.
fn check_scene(dir: &tempfile::TempDir, name: &str, text: &str) -> (std::path::PathBuf, std::process::Output) {
    let path = dir.path().join(name);
    std::fs::write(&path, text).expect("write");
    let o = reyes().arg("check").arg(&path).output().expect("run");
    (path, o)
}

#[test]
fn check_exit_codes_are_0_1_and_2() {
    let ok = reyes().arg("check").arg(repo("examples/teapot.rib")).output().expect("run");
    assert_eq!(ok.status.code(), Some(0), "{}", String::from_utf8_lossy(&ok.stdout));
    let dir = tempfile::tempdir().expect("tempdir");
    let (bad, o) = check_scene(&dir, "bad.rib", "WorldBegin\nAttributeEnd\nSphere 1 -1 1\nWorldEnd\n");
    assert_eq!(o.status.code(), Some(1));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("bad.rib:2:1: error"), "{text}");
    let o = reyes().args(["check", "--format", "json"]).arg(&bad).output().expect("run");
    let _: serde_json::Value = serde_json::from_slice(&o.stdout).expect("json");
    let usage = reyes().arg("check").output().expect("run");
    assert_eq!(usage.status.code(), Some(2));
    // Well formed but unusable: only building the scene finds it, and check reports it as
    // render refuses it.
    let unusable = dir.path().join("sr0.rib");
    std::fs::write(&unusable, "Format 16 16 1\nShadingRate 0\nWorldBegin\nSphere 1 -1 1 360\nWorldEnd\n").expect("write");
    let o = reyes().arg("check").arg(&unusable).output().expect("run");
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stdout).contains("sr0.rib:2:1: error: ShadingRate 0"), "{}", String::from_utf8_lossy(&o.stdout));
    // Render follows RISpec's default error handler: the unusable request is skipped, with its
    // error, and the frame renders; `ErrorHandler "abort"` stops it instead.
    let out = dir.path().join("sr0.png");
    let o = reyes().args(["render", "-o"]).arg(&out).arg(&unusable).output().expect("run");
    assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stderr).contains("sr0.rib:2:1: error: ShadingRate 0"));
    assert!(out.is_file());
    std::fs::write(&unusable, "ErrorHandler \"abort\"\nFormat 16 16 1\nShadingRate 0\nWorldBegin\nSphere 1 -1 1 360\nWorldEnd\n").expect("write");
    std::fs::remove_file(&out).expect("remove");
    let o = reyes().args(["render", "-o"]).arg(&out).arg(&unusable).output().expect("run");
    assert_eq!(o.status.code(), Some(1), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(!out.exists());
}

/// The scene builder's warnings (here: geometry in a union outside any primitive, a
/// `DetailRange` with no `Detail` box) are `reyes check`'s too, once each, with exit 0.
#[test]
fn check_reports_the_warnings_render_would_print() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (_, o) =
        check_scene(&dir, "warn.rib", "Format 16 16 1\nWorldBegin\nSolidBegin \"union\"\nSphere 1 -1 1 360\nSolidEnd\nDetailRange [0 0 10 20]\nSphere 1 -1 1 360\nWorldEnd\n");
    assert_eq!(o.status.code(), Some(0));
    let out = String::from_utf8_lossy(&o.stdout);
    assert_eq!(out.matches("warn.rib:4:1: warning:").count(), 1, "{out}");
    assert_eq!(out.matches("warn.rib:6:1: warning:").count(), 1, "{out}");
    assert!(out.contains("2 warning(s)"), "{out}");
}

#[test]
fn a_broken_rib_is_reported_with_its_location_and_nothing_is_written() {
    let dir = tempfile::tempdir().expect("tempdir");
    let bad = dir.path().join("broken.rib");
    std::fs::write(&bad, "Format 16 16 1\nWorldBegin\nSphere 1 \"oops\" 1 360\nWorldEnd\n").expect("write");
    let out = dir.path().join("x.png");
    let o = reyes().args(["render", "--quiet", "-o"]).arg(&out).arg(&bad).output().expect("run");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("broken.rib:3:"), "{err}");
    assert_eq!(o.status.code(), Some(1), "a malformed scene (a syntax error) is refused");
    assert!(!out.exists(), "nothing is written for a malformed scene");
    // An error that ends the file early (here an unterminated string) is the one reported, not
    // the missing world block it leaves behind.
    std::fs::write(&bad, "Format 16 16 1\nWorldBegin\nSurface \"plastic\" \"Ka\" \"oops\nSphere 1 -1 1 360\nWorldEnd\n").expect("write");
    let o = reyes().args(["render", "--quiet", "-o"]).arg(&out).arg(&bad).output().expect("run");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("broken.rib:3:") && err.contains("unterminated string"), "{err}");
    assert_eq!(o.status.code(), Some(1));
    assert!(!out.exists());
}

/// `reyes farm-sim` measures every bucket and simulates the readiness rule: one worker is fully
/// efficient and no schedule beats perfect sharing.
#[test]
fn farm_sim_prints_efficiencies_that_obey_the_bounds() {
    let out = reyes().args(["farm-sim"]).arg(repo("tests/scenes/teapot_small.rib")).args(["--bucket-size", "16", "--workers", "1,4"]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8_lossy(&out.stdout);
    let table = |part: &str| -> Vec<Vec<f64>> {
        part.lines().filter(|l| l.starts_with("| ") && !l.starts_with("| workers")).map(|l| l.split('|').filter_map(|c| c.trim().parse().ok()).collect()).collect()
    };
    // The readiness rules' table, then the one for sharing the tail in bands.
    let (rules, shared) = text.split_once("sharing the tail").unwrap_or((&text, ""));
    let rows = table(rules);
    assert_eq!(rows.len(), 2, "{text}");
    assert_eq!(rows[0][2], 1.0, "one worker: efficiency 1 ({text})");
    assert_eq!(rows[0][4], 1.0, "{text}");
    for r in &rows {
        assert!(r[2] > 0.0 && r[2] <= 1.0 && r[4] > 0.0 && r[4] <= 1.0, "{text}");
    }
    // Four rules (the tail; the tail and the start; the tail with quiet buckets; and with heavy
    // buckets cut too) for each worker count.
    let shared = table(shared);
    assert_eq!(shared.len(), 8, "{text}");
    assert!(text.contains("| 4 | tail, quiet buckets |"), "{text}");
    assert!(text.contains("| 4 | tail, quiet, heavy"), "{text}");
    for r in &shared {
        // workers, makespan, efficiency, utilization, overhead (the rule's name is not a number).
        assert!(r[2] > 0.0 && r[2] <= 1.0 && r[3] > 0.0 && r[3] <= 1.0 && r[4] >= 1.0 - 1e-9, "{text}");
    }
    let bad = reyes().args(["farm-sim", "missing.rib"]).output().unwrap();
    assert_eq!(bad.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("missing.rib"));
}

#[test]
fn tiled_and_striped_tiffs_of_one_scene_compare_identical() {
    let dir = tempfile::tempdir().expect("tempdir");
    let render = |bucket: &str, name: &str| {
        let out = dir.path().join(name);
        let o = reyes().args(["render", "--quiet", "--threads", "2", "--bucket-size", bucket, "-o"]).arg(&out).arg(repo("tests/scenes/opaque_small.rib")).output().expect("run");
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        out
    };
    // 64-pixel buckets are stored as TIFF tiles, 16-pixel ones as strips: same pixels.
    let (tiled, striped) = (render("64", "tiled.tif"), render("16", "striped.tif"));
    assert_ne!(std::fs::read(&tiled).expect("read"), std::fs::read(&striped).expect("read"), "different layouts");
    let o = reyes().args(["compare", "--max-error", "0"]).arg(&tiled).arg(&striped).output().expect("run");
    assert_eq!(o.status.code(), Some(0), "{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stdout).contains("identical pixels"));
    // Against an image with other pixels (fewer samples): an error, and status 1 over the threshold.
    let scene = std::fs::read_to_string(repo("tests/scenes/opaque_small.rib")).expect("read").replace("PixelSamples 2 2", "PixelSamples 1 1");
    let coarse_scene = dir.path().join("coarse.rib");
    std::fs::write(&coarse_scene, scene).expect("write");
    let coarse = dir.path().join("coarse.tif");
    let o = reyes().args(["render", "--quiet", "-o"]).arg(&coarse).arg(&coarse_scene).output().expect("run");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = reyes().args(["compare", "--json", "--max-error", "0"]).arg(&tiled).arg(&coarse).output().expect("run");
    assert_eq!(o.status.code(), Some(1));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("json");
    assert!(v["max_error"].as_f64().unwrap_or(0.0) > 0.0 && v["identical"] == false, "{v}");
    // Images of different sizes are an error naming both files.
    let small = dir.path().join("small.png");
    let o = reyes().args(["render", "--quiet", "--crop", "0,32,0,32", "-o"]).arg(&small).arg(repo("tests/scenes/opaque_small.rib")).output().expect("run");
    assert!(o.status.success());
    let o = reyes().arg("compare").arg(&tiled).arg(&small).output().expect("run");
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("tiled.tif") && err.contains("small.png"), "{err}");
}

/// Renders `tests/scenes/shadows.rib` in `dir` (its files are written where the scene names them)
/// and returns the beauty image's bytes.
fn render_shadow_scene(dir: &Path, extra: &[&str]) -> Vec<u8> {
    let o = reyes().args(["render", "--quiet"]).args(extra).arg(repo("tests/scenes/shadows.rib")).current_dir(dir).output().expect("run");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    std::fs::read(dir.join("shadows.tif")).expect("the beauty pass wrote shadows.tif")
}

#[test]
fn a_shadow_pass_and_make_shadow_darken_what_the_square_hides_from_the_light() {
    let dir = tempfile::tempdir().expect("tempdir");
    let bytes = render_shadow_scene(dir.path(), &["--threads", "1"]);
    assert!(dir.path().join("shadows.z").is_file() && dir.path().join("shadows.shad").is_file(), "the depth pass and MakeShadow wrote their files");
    let img = image::load_from_memory(&bytes).expect("tiff").to_rgba8();
    let level = |x: u32| img.get_pixel(x, 32)[0];
    // The wall behind the square's shadow gets the ambient light only: 0.1 of white (25.5,
    // dithered to 25 or 26).
    for x in 37..44 {
        assert!((25..=26).contains(&level(x)), "shadowed wall at {x},32: {}", level(x));
    }
    // Beside the shadow the spot lights the wall fully; the square itself is constant red.
    assert!(level(33) > 240, "lit wall at 33,32: {}", level(33));
    assert_eq!(img.get_pixel(50, 32).0, [255, 0, 0, 255], "the square");
    // The same bytes whatever the threads and bucket order.
    let other = tempfile::tempdir().expect("tempdir");
    assert!(render_shadow_scene(other.path(), &["--threads", "2", "--shuffle-buckets", "7"]) == bytes, "threads and bucket order change nothing");
    // Without its map a light shines unshadowed, and the render says which map is missing where.
    let scene = dir.path().join("absent.rib");
    std::fs::write(&scene, "Format 8 8 1\nDisplay \"absent.tif\" \"file\" \"rgba\"\nWorldBegin\nLightSource \"shadowdistant\" 1 \"shadowname\" \"absent.shad\"\nSurface \"matte\"\nPolygon \"P\" [-1 -1 1 1 -1 1 1 1 1 -1 1 1]\nWorldEnd\n").expect("write");
    let o = reyes().arg("render").arg(&scene).current_dir(dir.path()).output().expect("run");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(err.contains("absent.rib:4:1: warning: shadow map \"absent.shad\" not found"), "{err}");
    let lit = image::open(dir.path().join("absent.tif")).expect("tiff").to_rgba8();
    assert_eq!(lit.get_pixel(4, 4).0, [255, 255, 255, 255], "the unshadowed distant light lights the facing square fully");
}

#[test]
fn a_truncated_file_keeps_the_frames_completed_before_it_breaks() {
    let dir = tempfile::tempdir().expect("tempdir");
    let scene = dir.path().join("cut.rib");
    let frame = |n: u32| format!("FrameBegin {n}\nFormat 8 8 1\nDisplay \"f{n}.tif\" \"file\" \"rgba\"\nWorldBegin\nTranslate 0 0 5\nSphere 1 -1 1 360\nWorldEnd\nFrameEnd\n");
    // The export stopped inside frame 3's polygon.
    std::fs::write(&scene, format!("{}{}FrameBegin 3\nWorldBegin\nPolygon \"P\" [0 0 1  1 0", frame(1), frame(2))).expect("write");
    let o = reyes().arg("render").arg(&scene).current_dir(dir.path()).output().expect("run");
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "the scene is broken: {err}");
    assert!(err.contains("rendering the 2 frame(s) complete before the first one"), "{err}");
    assert!(dir.path().join("f1.tif").is_file() && dir.path().join("f2.tif").is_file(), "the finished frames are written: {err}");
}

#[test]
fn a_file_cut_between_requests_still_fails_and_keeps_its_finished_frames() {
    // Cut after a complete line inside frame 2: every request reads cleanly, only the open
    // blocks show the file is incomplete. Before, this rendered frame 1 and exited 0 with two
    // warnings (none under --quiet).
    let dir = tempfile::tempdir().expect("tempdir");
    let scene = dir.path().join("cut.rib");
    let body = "Format 8 8 1\nWorldBegin\nTranslate 0 0 5\nSphere 1 -1 1 360\n";
    std::fs::write(&scene, format!("FrameBegin 1\nDisplay \"f1.tif\" \"file\" \"rgba\"\n{body}WorldEnd\nFrameEnd\nFrameBegin 2\nDisplay \"f2.tif\" \"file\" \"rgba\"\n{body}"))
        .expect("write");
    let o = reyes().args(["render", "--quiet"]).arg(&scene).current_dir(dir.path()).output().expect("run");
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "the scene is incomplete: {err}");
    assert!(err.contains("cut.rib:9:1: error: the file ends inside FrameBegin"), "{err}");
    assert!(dir.path().join("f1.tif").is_file() && !dir.path().join("f2.tif").exists(), "frame 1 written, frame 2 not: {err}");
    let check = reyes().arg("check").arg(&scene).current_dir(dir.path()).output().expect("run");
    assert_eq!(check.status.code(), Some(1), "check agrees: {}", String::from_utf8_lossy(&check.stdout));
}

#[cfg(unix)]
#[test]
fn a_scene_named_through_a_symbolic_link_renders_with_its_archives() {
    let dir = tempfile::tempdir().expect("tempdir");
    let real = dir.path().join("real");
    let links = dir.path().join("links");
    std::fs::create_dir_all(&real).expect("mkdir");
    std::fs::create_dir_all(&links).expect("mkdir");
    std::fs::write(real.join("ball.rib"), "Sphere 1 -1 1 360\n").expect("write");
    std::fs::write(real.join("s.rib"), "Format 8 8 1\nWorldBegin\nTranslate 0 0 5\nReadArchive \"ball.rib\"\nWorldEnd\n").expect("write");
    std::os::unix::fs::symlink(real.join("s.rib"), links.join("s.rib")).expect("symlink");
    let o = reyes().arg("render").arg(links.join("s.rib")).arg("-o").arg(dir.path().join("s.png")).output().expect("run");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(!err.contains("error"), "{err}");
    let img = image::open(dir.path().join("s.png")).expect("png").to_rgba8();
    assert_eq!(img.get_pixel(4, 4).0[3], 255, "the archive's sphere covers the centre");
}

#[test]
fn quiet_hides_logged_warnings_too() {
    let dir = tempfile::tempdir().expect("tempdir");
    let scene = dir.path().join("z.rib");
    // rgbaz into a PNG logs a warning (PNG stores no depth channel).
    std::fs::write(&scene, "Format 8 8 1\nDisplay \"z.png\" \"png\" \"rgbaz\"\nWorldBegin\nSphere 1 -1 1 360\nWorldEnd\n").expect("write");
    let loud = reyes().arg("render").arg(&scene).current_dir(dir.path()).env_remove("REYES_LOG").output().expect("run");
    assert!(String::from_utf8_lossy(&loud.stderr).contains("stores no depth channel"), "{}", String::from_utf8_lossy(&loud.stderr));
    let quiet = reyes().args(["render", "--quiet"]).arg(&scene).current_dir(dir.path()).env_remove("REYES_LOG").output().expect("run");
    assert!(quiet.status.success());
    assert_eq!(String::from_utf8_lossy(&quiet.stderr), "", "--quiet prints nothing for a clean render with a warning");
}

/// Every file name in `dir`, sorted.
fn files_in(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir).expect("read_dir").map(|e| e.expect("entry").file_name().to_string_lossy().into_owned()).collect();
    names.sort();
    names
}

const DISPLAYS: &str = "Format 8 8 1\nDisplay \"a.tif\" \"file\" \"rgba\"\nDisplay \"+b.tif\" \"framebuffer\" \"rgb\"\nDisplay \"+c.tif\" \"file\" \"rgb\"\nWorldBegin\nTranslate 0 0 5\nSphere 1 -1 1 360\nWorldEnd\n";

#[test]
fn framebuffer_displays_write_nothing_and_with_o_nothing_is_written_beside_the_scene() {
    let scene_dir = tempfile::tempdir().expect("tempdir");
    let out_dir = tempfile::tempdir().expect("tempdir");
    let scene = scene_dir.path().join("d.rib");
    std::fs::write(&scene, DISPLAYS).expect("write");
    // With -o, run from the scene's folder: the first display becomes -o's file, the secondary
    // file display goes beside it, the framebuffer writes nothing anywhere.
    let out = out_dir.path().join("out.png");
    let o = reyes().args(["render", "-o"]).arg(&out).arg(&scene).current_dir(scene_dir.path()).env_remove("REYES_LOG").output().expect("run");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert_eq!(files_in(scene_dir.path()), ["d.rib"], "nothing beside the scene: {err}");
    assert_eq!(files_in(out_dir.path()), ["c.tif", "out.png"], "{err}");
    assert_eq!(err.matches("framebuffer").count(), 1, "said once, as a note: {err}");
    assert!(err.contains("note:") && err.contains("no window"), "{err}");
    // Without -o: the scene's file displays where it names them, still no framebuffer file.
    let o = reyes().args(["render", "--quiet"]).arg(&scene).current_dir(scene_dir.path()).output().expect("run");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(files_in(scene_dir.path()), ["a.tif", "c.tif", "d.rib"]);
}

#[test]
fn unknown_shaders_are_reported_once_each_summarised_under_quiet_and_refused_by_strict() {
    let dir = tempfile::tempdir().expect("tempdir");
    let scene = dir.path().join("s.rib");
    std::fs::write(
        &scene,
        "Format 8 8 1\nDisplay \"s.png\" \"png\" \"rgba\"\nWorldBegin\nSurface \"wood\"\nSphere 1 -1 1 360\nSurface \"wood\"\nSphere 1 -1 1 360\nSurface \"paintedplastic\" \"texturename\" \"grid.tex\"\nSphere 1 -1 1 360\nWorldEnd\n",
    )
    .expect("write");
    let o = reyes().arg("render").arg(&scene).current_dir(dir.path()).output().expect("run");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert_eq!(err.matches("unknown surface shader \"wood\"").count(), 1, "once per name: {err}");
    assert!(err.contains("s.rib:4:1: warning:"), "located at its first use: {err}");
    // paintedplastic's texture is looked up now: a missing one is a warning naming it.
    assert!(err.contains("texture \"grid.tex\" not found"), "{err}");
    // --quiet keeps the one-line summary of what was skipped.
    std::fs::remove_file(dir.path().join("s.png")).expect("rendered");
    let o = reyes().args(["render", "--quiet"]).arg(&scene).current_dir(dir.path()).env_remove("REYES_LOG").output().expect("run");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    let lines: Vec<&str> = err.lines().collect();
    assert_eq!(lines.len(), 1, "{err}");
    assert!(lines[0].contains("skipped") && lines[0].contains("shader \"wood\" ×2") && !lines[0].contains("texturename"), "{err}");
    // --strict: exit 1 before rendering, naming each.
    std::fs::remove_file(dir.path().join("s.png")).expect("rendered");
    let o = reyes().args(["render", "--strict"]).arg(&scene).current_dir(dir.path()).output().expect("run");
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("shader \"wood\"") && err.contains("--strict"), "{err}");
    assert!(!dir.path().join("s.png").exists(), "nothing rendered");
    // A scene that skips nothing renders under --strict.
    std::fs::write(&scene, "Format 8 8 1\nDisplay \"s.png\" \"png\" \"rgba\"\nWorldBegin\nSurface \"plastic\"\nSphere 1 -1 1 360\nWorldEnd\n").expect("write");
    let o = reyes().args(["render", "--strict", "--quiet"]).arg(&scene).current_dir(dir.path()).output().expect("run");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(String::from_utf8_lossy(&o.stderr), "");
}

#[test]
fn check_no_longer_lists_paintedplastic_texturename_as_unsupported() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (_, o) = check_scene(
        &dir,
        "t.rib",
        "MakeTexture \"a.tif\" \"a.tx\" \"periodic\" \"clamp\" \"box\" 1 1\nWorldBegin\nSurface \"paintedplastic\" \"texturename\" \"grid.tex\"\nSphere 1 -1 1 360\nWorldEnd\n",
    );
    assert_eq!(o.status.code(), Some(0));
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(!out.contains("texturename") && !out.contains("MakeTexture"), "{out}");
}

#[test]
fn maketexture_makes_a_texture_that_renders_identically_whatever_the_cache_bound() {
    let dir = tempfile::tempdir().expect("tempdir");
    // A 512x512 checker with a gradient: its tiles as floats are ~4 MiB; 64 KiB holds 1/64.
    let mut pixels = Vec::new();
    for y in 0..512u32 {
        for x in 0..512u32 {
            let on = (x / 16 + y / 16) % 2 == 0;
            pixels.extend_from_slice(&[if on { 250 } else { 10 }, (x / 2) as u8, (y / 2) as u8]);
        }
    }
    image::RgbImage::from_raw(512, 512, pixels).expect("image").save(dir.path().join("c.tif")).expect("write");
    let o = reyes().args(["maketexture", "c.tif", "c.tx", "--wrap", "periodic,clamp", "--filter", "gaussian", "--width", "2"]).current_dir(dir.path()).output().expect("run");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let scene = "Format 96 64 1\nPixelSamples 2 2\nProjection \"perspective\" \"fov\" 60\nTranslate 0 -1 3\nRotate -70 1 0 0\nWorldBegin\nLightSource \"ambientlight\" 1 \"intensity\" 1\nSurface \"paintedplastic\" \"texturename\" \"c.tx\" \"Ka\" 1 \"Kd\" 0\nPatch \"bilinear\" \"P\" [-8 -8 0 8 -8 0 -8 8 0 8 8 0] \"st\" [0 0 8 0 0 8 8 8]\nWorldEnd\n";
    std::fs::write(dir.path().join("p.rib"), scene).expect("write");
    let render = |out: &str, memory: &str| {
        let o = reyes().args(["render", "p.rib", "--threads", "2", "--stats=json", "-o", out, "--texture-memory", memory]).current_dir(dir.path()).output().expect("run");
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let stats: serde_json::Value = serde_json::from_slice(&o.stdout).expect("json");
        (std::fs::read(dir.path().join(out)).expect("image"), stats[0]["textures"].clone())
    };
    let (big, big_stats) = render("big.tif", "1048576");
    let (small, small_stats) = render("small.tif", "64");
    assert!(big == small, "the image does not depend on the texture cache's bound");
    assert!(small_stats["peak_bytes"].as_u64().expect("peak") <= 65536, "{small_stats}");
    assert!(small_stats["evictions"].as_u64().expect("evictions") > 0 && big_stats["evictions"].as_u64() == Some(0), "{small_stats} {big_stats}");
}

#[test]
fn specular_flag_takes_prman_or_rispec() {
    let dir = tempfile::tempdir().expect("tempdir");
    let scene = dir.path().join("p.rib");
    std::fs::write(&scene, "Format 16 16 1\nPixelSamples 1 1\nWorldBegin\nLightSource \"distantlight\" 1 \"from\" [0 0 0] \"to\" [0 0 1]\nTranslate 0 0 5\nSurface \"metal\" \"Ka\" 0 \"roughness\" 0.4\nSphere 2 -2 2 360\nWorldEnd\n").expect("write");
    let mut sums = Vec::new();
    for flag in ["prman", "rispec"] {
        let out = dir.path().join(format!("{flag}.png"));
        let o = reyes().args(["render", "--quiet", "--specular", flag, "-o"]).arg(&out).arg(&scene).output().expect("run");
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let img = image::open(&out).expect("png").to_rgb8();
        sums.push(img.pixels().map(|p| u64::from(p.0[0])).sum::<u64>());
    }
    assert!(sums[0] < sums[1], "PRMan's 8/roughness highlight is tighter than RISpec's 1/roughness: {sums:?}");
    let o = reyes().args(["render", "--specular", "phong"]).arg(&scene).current_dir(dir.path()).output().expect("run");
    assert_eq!(o.status.code(), Some(2));
}

/// Writes shading-language files into `dir`.
fn write_shaders(dir: &Path, files: &[(&str, &str)]) {
    for (name, text) in files {
        let p = dir.join(name);
        std::fs::create_dir_all(p.parent().expect("parent")).expect("mkdir");
        std::fs::write(p, text).expect("write");
    }
}

const GOOD_SL: &str = "#include \"ramp.h\"\nsurface good(float Kd = 0.5; color tint = color(1, 0.5, 0.25); string map = \"\";) {\n  Ci = Kd * tint * ramp(s);\n}\n";
const BAD_SL: &str = "surface bad() {\n  Ci = undefined_thing;\n}\n";

#[test]
fn shader_check_prints_ok_or_the_located_error_with_exit_codes_0_1_and_2() {
    let dir = tempfile::tempdir().expect("tempdir");
    write_shaders(dir.path(), &[("good.sl", GOOD_SL), ("inc/ramp.h", "float ramp(float x) { return x * x; }\n"), ("bad.sl", BAD_SL)]);
    let (good, bad) = (dir.path().join("good.sl"), dir.path().join("bad.sl"));
    let o = reyes().args(["shader", "check", "-I"]).arg(dir.path().join("inc")).arg(&good).output().expect("run");
    assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stdout));
    assert_eq!(String::from_utf8_lossy(&o.stdout), format!("{}: ok (surface good)\n", good.display()));
    // Without the include folder the include is an error, located at the #include.
    let o = reyes().args(["shader", "check"]).arg(&good).output().expect("run");
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stdout).contains("good.sl:1:"), "{}", String::from_utf8_lossy(&o.stdout));
    let o = reyes().args(["shader", "check", "-I"]).arg(dir.path().join("inc")).arg(&good).arg(&bad).output().expect("run");
    assert_eq!(o.status.code(), Some(1));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains(&format!("{}:2:8: error: undeclared variable", bad.display())), "{text}");
    assert!(text.contains("good.sl: ok (surface good)"), "{text}");
    let o = reyes().args(["shader", "check", "--format", "json"]).arg(&bad).output().expect("run");
    assert_eq!(o.status.code(), Some(1));
    let json: serde_json::Value = serde_json::from_slice(&o.stdout).expect("json");
    assert_eq!(json["errors"], 1);
    assert_eq!(json["files"][0]["ok"], false);
    assert_eq!((json["files"][0]["error"]["line"].as_u64(), json["files"][0]["error"]["col"].as_u64()), (Some(2), Some(8)));
    assert_eq!(reyes().args(["shader", "check"]).output().expect("run").status.code(), Some(2));
    assert_eq!(reyes().args(["shader", "frobnicate"]).output().expect("run").status.code(), Some(2));
}

#[test]
fn shader_info_lists_each_parameter_with_detail_type_and_evaluated_default() {
    let dir = tempfile::tempdir().expect("tempdir");
    write_shaders(dir.path(), &[("good.sl", GOOD_SL), ("ramp.h", "float ramp(float x) { return x * x; }\n")]);
    let good = dir.path().join("good.sl");
    let o = reyes().args(["shader", "info"]).arg(&good).output().expect("run");
    assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8_lossy(&o.stdout);
    assert_eq!(text, format!("surface \"good\" ({})\n  uniform float Kd = 0.5\n  uniform color tint = (1, 0.5, 0.25)\n  uniform string map = \"\"\n", good.display()));
    let o = reyes().args(["shader", "info", "--format", "json"]).arg(&good).output().expect("run");
    let json: serde_json::Value = serde_json::from_slice(&o.stdout).expect("json");
    assert_eq!(json["kind"], "surface");
    assert_eq!(json["name"], "good");
    assert_eq!(json["params"][1]["type"], "color");
    assert_eq!(json["params"][1]["detail"], "uniform");
    assert_eq!(json["params"][1]["default"], serde_json::json!([1.0, 0.5, 0.25]));
    assert_eq!(json["params"][2]["default"], serde_json::json!([""]));
    // A file that does not compile: its located error, exit 1.
    write_shaders(dir.path(), &[("bad.sl", BAD_SL)]);
    let o = reyes().args(["shader", "info"]).arg(dir.path().join("bad.sl")).output().expect("run");
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("bad.sl:2:8: error: undeclared variable"), "{}", String::from_utf8_lossy(&o.stderr));
}

#[test]
fn check_of_a_scene_reports_its_broken_shader_once_located_in_the_shader_source() {
    let dir = tempfile::tempdir().expect("tempdir");
    write_shaders(dir.path(), &[("shaders/bad.sl", BAD_SL), ("good.sl", GOOD_SL), ("ramp.h", "float ramp(float x) { return x; }\n")]);
    let (scene, o) = check_scene(&dir, "s.rib", "Option \"searchpath\" \"shader\" \"shaders:&\"\nFormat 16 16 1\nWorldBegin\nSurface \"bad\"\nSphere 1 -1 1 360\nWorldEnd\n");
    assert_eq!(o.status.code(), Some(1));
    let text = String::from_utf8_lossy(&o.stdout);
    let line = format!("{}:2:8: error: undeclared variable", dir.path().join("shaders/bad.sl").display());
    assert_eq!(text.matches(&line).count(), 1, "{text}");
    assert!(text.contains(&format!("used by Surface at {}:4:1", scene.display())), "{text}");
    assert!(!text.contains("cannot be used"), "the builder's report of the same error is not repeated: {text}");
    assert!(text.contains("1 error(s), 0 warning(s)"), "{text}");
    // A scene whose shader compiles is clean.
    let (_, o) = check_scene(&dir, "ok.rib", "Format 16 16 1\nWorldBegin\nSurface \"good\" \"Kd\" 1\nSphere 1 -1 1 360\nWorldEnd\n");
    let text = String::from_utf8_lossy(&o.stdout);
    assert_eq!(o.status.code(), Some(0), "{text}");
    assert!(text.contains("0 error(s), 0 warning(s)"), "{text}");
}

/// The RMSE `reyes compare --json` reports between two images.
fn rmse(a: &Path, b: &Path) -> f64 {
    let o = reyes().args(["compare", "--json"]).arg(a).arg(b).output().expect("run");
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap_or_else(|e| panic!("compare: {e}: {}", String::from_utf8_lossy(&o.stderr)));
    v["rmse"].as_f64().expect("rmse")
}

/// A checkerboard plane to the horizon (a 512² checker of 16 squares a side, repeated 100
/// times) through `Ci = texture(name, "width", w)`: at 4×4 samples the filtered lookup (width 1)
/// stays within a measured RMSE of a 16×16-sample, rate-1/16 render with no minification filter
/// (width 0, blur 0), while the unfiltered 4×4 render shows moiré and misses it by far more.
#[test]
fn a_checkerboard_to_the_horizon_at_4x4_samples_shows_no_moire() {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut pixels = Vec::new();
    for y in 0..512u32 {
        for x in 0..512u32 {
            let v = if (x / 32 + y / 32) % 2 == 0 { 255 } else { 0 };
            pixels.extend_from_slice(&[v, v, v]);
        }
    }
    image::RgbImage::from_raw(512, 512, pixels).expect("image").save(dir.path().join("checker.tif")).expect("write");
    std::fs::write(dir.path().join("lookup.sl"), "surface lookup(string name = \"\"; float w = 1;) { Ci = texture(name, \"width\", w, \"blur\", 0); Oi = 1; }\n").expect("write");
    let scene = |samples: u32, rate: f32, width: f32| {
        format!(
            "MakeTexture \"checker.tif\" \"checker.tx\" \"periodic\" \"periodic\" \"box\" 1 1\n\
             Format 160 120 1\nPixelSamples {samples} {samples}\nShadingRate {rate}\nProjection \"perspective\" \"fov\" 60\n\
             WorldBegin\nSurface \"lookup\" \"string name\" \"checker.tx\" \"float w\" {width}\n\
             Patch \"bilinear\" \"P\" [-500 -1 1  500 -1 1  -500 -1 1000  500 -1 1000] \"st\" [0 0 100 0 0 100 100 100]\nWorldEnd\n"
        )
    };
    let render = |name: &str, samples: u32, rate: f32, width: f32| {
        let rib = dir.path().join(format!("{name}.rib"));
        std::fs::write(&rib, scene(samples, rate, width)).expect("write");
        let out = dir.path().join(format!("{name}.tif"));
        let o = reyes().arg("render").arg(&rib).arg("-o").arg(&out).current_dir(dir.path()).output().expect("run");
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        out
    };
    let reference = render("reference", 16, 0.0625, 0.0);
    let filtered = render("filtered", 4, 1.0, 1.0);
    let unfiltered = render("unfiltered", 4, 1.0, 0.0);
    let (good, bad) = (rmse(&filtered, &reference), rmse(&unfiltered, &reference));
    // Measured (docs/textures.md, 2026-12-24, at this 160×120 size): filtered 0.0263,
    // unfiltered 0.0426 (the lookups are deterministic, so these do not vary between runs).
    const GOOD_BOUND: f64 = 0.03;
    assert!(good < GOOD_BOUND, "filtered 4x4 RMSE {good:.4} against the 16x16 reference (unfiltered: {bad:.4})");
    assert!(bad > 1.5 * good, "the unfiltered render should alias: {bad:.4} vs filtered {good:.4}");
}

#[test]
fn render_writes_what_a_frame_bakes_and_maketexture_bake_makes_a_texture_of_it() {
    // bake3d: the cloud goes into -o's folder beside the image; a lookup render reads it there.
    let out = tempfile::tempdir().expect("tempdir");
    let scene_dir = repo("tests/scenes/pointcloud");
    let o = reyes().args(["render", "--quiet", "-o"]).arg(out.path().join("bake.tif")).arg(scene_dir.join("bake.rib")).output().expect("run");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(files_in(out.path()), ["bake.tif", "glow.ptc"]);
    let o = reyes().args(["render", "--quiet", "-o"]).arg(out.path().join("lookup.tif")).arg(scene_dir.join("lookup.rib")).output().expect("run");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // One bucket of a baking frame writes no (partial) cloud.
    let one = tempfile::tempdir().expect("tempdir");
    let o = reyes().args(["render", "--bucket", "0,0", "-o"]).arg(one.path().join("bake.tif")).arg(scene_dir.join("bake.rib")).output().expect("run");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(!files_in(one.path()).contains(&"glow.ptc".to_string()));
    assert!(String::from_utf8_lossy(&o.stderr).contains("not written"));
    // bake: the samples file, then `maketexture --bake N`.
    let o = reyes().args(["render", "--quiet", "-o"]).arg(out.path().join("b.tif")).arg(repo("tests/scenes/bake/bake.rib")).output().expect("run");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = reyes().args(["maketexture", "--bake", "64", "stripes.bake", "stripes.tex"]).current_dir(out.path()).output().expect("run");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let info = reyes_core::texture::format::TextureHeader::open(&out.path().join("stripes.tex")).expect("reads").expect("a texture");
    assert_eq!((info.level(0, 0).map(|l| (l.width, l.height)), info.channels), (Some((64, 64)), 3));
    let o = reyes().args(["maketexture", "--bake", "64", "--map", "cube", "stripes.bake", "x.tex"]).current_dir(out.path()).output().expect("run");
    assert!(!o.status.success());
}
