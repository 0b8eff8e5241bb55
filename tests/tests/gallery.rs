//! Scenes against Aqsis's own renders: the gallery (docs/gallery.md) and tolerance tests.
//!
//! `gallery_against_aqsis` (ignored, run in release by `.ci/run`) renders every Aqsis regression
//! scene that uses only features the renderer implements, plus the teapot, bunny and vase, and
//! compares each with Aqsis's reference image (RMSE and SSIM over RGB composited on black). With
//! `REYES_WRITE_GALLERY=1` it also writes docs/gallery.md and small PNGs into docs/gallery/.

use reyes_core::metrics::{compare, load_image_linear};
use reyes_core::output::FrameImage;
use reyes_core::rib::ParseOptions;
use reyes_core::rib::check::check_files;
use reyes_core::scene::Overrides;
use reyes_tests::{render, repo_root, shared_scenes};
use std::path::{Path, PathBuf};

/// True when the scene uses only implemented requests, and shaders that are built in or found
/// as `.sl` files that compile (what the scene builder would skip, it reports in `skipped`).
fn supported(scene: &Path) -> bool {
    let report = check_files(&[scene.to_path_buf()], ParseOptions::for_scene);
    if report.has_errors() || !report.summary.unsupported.is_empty() || report.summary.worlds == 0 {
        return false;
    }
    reyes_core::scene::load(scene, &Default::default()).is_ok_and(|s| s.skipped.is_empty())
}

/// The suite-score section of the current docs/gallery.md (between its markers), kept when
/// the gallery is regenerated: it comes from `../shared/tools/suite-score.py`, not this test.
fn suite_score_section() -> String {
    let text = std::fs::read_to_string(repo_root().join("docs/gallery.md")).unwrap_or_default();
    match (text.find(SUITE_BEGIN), text.find(SUITE_END)) {
        (Some(a), Some(b)) if b > a => format!("{}\n\n", &text[a..b + SUITE_END.len()]),
        _ => String::new(),
    }
}

const SUITE_BEGIN: &str = "<!-- suite-score: begin -->";
const SUITE_END: &str = "<!-- suite-score: end -->";

/// RGB composited on black (both images are premultiplied), alpha dropped.
fn on_black(img: &FrameImage) -> FrameImage {
    let mut out = img.clone();
    for p in &mut out.rgba {
        p[3] = 1.0;
    }
    out
}

fn thumbnail(img: &FrameImage, path: &Path) {
    let mut buf = image::RgbImage::new(img.width, img.height);
    for (k, p) in img.rgba.iter().enumerate() {
        let q = |v: f32| (v.clamp(0.0, 1.0) * 255.0).round() as u8;
        buf.put_pixel(k as u32 % img.width, k as u32 / img.width, image::Rgb([q(p[0]), q(p[1]), q(p[2])]));
    }
    let w = 240u32.min(img.width);
    let h = (img.height as u64 * u64::from(w) / u64::from(img.width.max(1))) as u32;
    let small = image::imageops::resize(&buf, w, h.max(1), image::imageops::FilterType::Triangle);
    small.save(path).expect("write thumbnail");
}

struct Row {
    name: String,
    scene: String,
    reference: Option<String>,
    rmse: Option<f64>,
    ssim: Option<f64>,
    seconds: f64,
}

fn render_and_compare(scenes: &Path, rel: &str, reference: Option<PathBuf>, out: Option<&Path>) -> Row {
    let path = scenes.join(rel);
    let t = std::time::Instant::now();
    let r = render(&path, Overrides::default(), 2, None);
    let seconds = t.elapsed().as_secs_f64();
    let name = rel.trim_end_matches(".rib").replace('/', "_");
    let mut row = Row { name: name.clone(), scene: rel.to_string(), reference: None, rmse: None, ssim: None, seconds };
    if let Some(refp) = reference.filter(|p| p.is_file())
        && let Ok(ref_img) = load_image_linear(&refp)
    {
        if ref_img.width == r.image.width
            && ref_img.height == r.image.height
            && let Ok(e) = compare(&on_black(&r.image), &on_black(&ref_img))
        {
            row.rmse = Some(e.rmse);
            row.ssim = Some(e.ssim);
        }
        if let Some(dir) = out {
            thumbnail(&ref_img, &dir.join(format!("{name}.aqsis.png")));
            row.reference = Some(format!("{name}.aqsis.png"));
        }
    }
    if let Some(dir) = out {
        thumbnail(&r.image, &dir.join(format!("{name}.png")));
    }
    row
}

/// Aqsis's reference for a scene's last frame (the one rendered): the last file a Display
/// names that has a reference in `reference/` (an animation has references for some frames
/// only; shadow passes come before the beauty pass).
fn regression_reference(scenes: &Path, scene: &Path) -> Option<PathBuf> {
    let text = std::fs::read_to_string(scene).ok()?;
    let dir = scenes.join("aqsis-regression/reference");
    text.lines()
        .rev()
        .filter(|l| l.trim_start().starts_with("Display"))
        .filter_map(|l| l.split('"').nth(1))
        .filter_map(|name| Path::new(name.trim_start_matches('+')).file_name().map(|f| dir.join(f)))
        .find(|p| p.is_file())
}

fn rib_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(rd) = std::fs::read_dir(dir) else { return };
    let mut entries: Vec<PathBuf> = rd.filter_map(|e| e.ok().map(|e| e.path())).collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            rib_files(&p, out);
        } else if p.extension().is_some_and(|e| e == "rib") {
            out.push(p);
        }
    }
}

#[test]
fn teapot_and_bunny_match_aqsis_within_tolerance() {
    let Some(scenes) = shared_scenes("teapot_and_bunny_match_aqsis_within_tolerance") else { return };
    let refs = scenes.join("../reference-aqsis");
    for (rel, reference, max_rmse, min_ssim) in [
        ("teapot/teapot_plastic.rib", "teapot_plastic__teapot_plastic.png", 0.06, 0.90),
        ("stanford-bunny/bunny_res2_plastic.rib", "bunny_res2_plastic__bunny_res2_plastic.png", 0.06, 0.90),
    ] {
        let row = render_and_compare(&scenes, rel, Some(refs.join(reference)), None);
        let (rmse, ssim) = (row.rmse.expect("comparable"), row.ssim.expect("comparable"));
        assert!(rmse < max_rmse && ssim > min_ssim, "{rel}: RMSE {rmse:.4}, SSIM {ssim:.4}");
    }
}

/// Solids and level of detail against Aqsis's renders (RGB on black, as in the gallery):
/// rendered as a union of surfaces, before solids were implemented, csg_test gave RMSE 0.35,
/// SSIM 0.34; with Detail ignored, detail.rib gave RMSE 0.121.
#[test]
fn solids_and_level_of_detail_match_aqsis_within_tolerance() {
    let Some(scenes) = shared_scenes("solids_and_level_of_detail_match_aqsis_within_tolerance") else { return };
    let regression = |rib: &str| regression_reference(&scenes, &scenes.join(rib));
    for (rel, reference, max_rmse, min_ssim) in [
        ("aqsis-regression/RIBs/SolidModeling/csg_test.rib", regression("aqsis-regression/RIBs/SolidModeling/csg_test.rib"), 0.12, 0.88),
        ("aqsis-regression/RIBs/SolidModeling/csg_test2.rib", regression("aqsis-regression/RIBs/SolidModeling/csg_test2.rib"), 0.12, 0.90),
        ("aqsis-examples/csg.rib", Some(scenes.join("../reference-aqsis/csg__csg.png")), 0.12, 0.90),
        ("aqsis-regression/RIBs/Misc/detail.rib", regression("aqsis-regression/RIBs/Misc/detail.rib"), 0.105, 0.94),
    ] {
        let row = render_and_compare(&scenes, rel, reference, None);
        let (rmse, ssim) = (row.rmse.expect("comparable"), row.ssim.expect("comparable"));
        assert!(rmse < max_rmse && ssim > min_ssim, "{rel}: RMSE {rmse:.4}, SSIM {ssim:.4}");
    }
}

#[test]
#[ignore = "renders every supported Aqsis regression scene; run in release"]
fn gallery_against_aqsis() {
    let Some(scenes) = shared_scenes("gallery_against_aqsis") else { return };
    let write = std::env::var("REYES_WRITE_GALLERY").is_ok_and(|v| v == "1");
    let dir = repo_root().join("docs/gallery");
    if write {
        std::fs::create_dir_all(&dir).expect("docs/gallery");
    }
    let out = write.then_some(dir.as_path());
    let refs = scenes.join("../reference-aqsis");
    let mut rows = vec![
        render_and_compare(&scenes, "teapot/teapot_plastic.rib", Some(refs.join("teapot_plastic__teapot_plastic.png")), out),
        render_and_compare(&scenes, "stanford-bunny/bunny_res2_plastic.rib", Some(refs.join("bunny_res2_plastic__bunny_res2_plastic.png")), out),
        render_and_compare(&scenes, "aqsis-examples/vase.rib", Some(refs.join("vase__vase.png")), out),
        render_and_compare(&scenes, "aqsis-examples/csg.rib", Some(refs.join("csg__csg.png")), out),
    ];
    let mut ribs = Vec::new();
    rib_files(&scenes.join("aqsis-regression/RIBs"), &mut ribs);
    let mut skipped = Vec::new();
    for rib in ribs {
        let rel = rib.strip_prefix(&scenes).expect("inside").to_string_lossy().to_string();
        if !supported(&rib) {
            skipped.push(rel);
            continue;
        }
        let reference = regression_reference(&scenes, &rib);
        rows.push(render_and_compare(&scenes, &rel, reference, out));
    }
    let mut md = String::from("# Gallery\n\n");
    md.push_str(&suite_score_section());
    md.push_str("Our renders (left) beside Aqsis 1.8's reference images (right) where one exists, with the RMSE and SSIM of RGB on black between the two (8-bit references read as values/255, no gamma). Generated by `REYES_WRITE_GALLERY=1 cargo test --release -p reyes-tests --test gallery -- --ignored`. Aqsis's images are one renderer's answer, not ground truth: its filtering differs from ours (both use PRMan's specular exponent 8/roughness; see docs/rib-support.md). Scenes with their own `.sl` shaders are included when every shader they name compiles.\n\n| scene | ours | Aqsis | RMSE | SSIM | render s (2 threads) |\n|---|---|---|---|---|---|\n");
    for r in &rows {
        let refcell = r.reference.as_ref().map(|f| format!("![](gallery/{f})")).unwrap_or_else(|| "—".into());
        md.push_str(&format!(
            "| `{}` | ![](gallery/{}.png) | {} | {} | {} | {:.2} |\n",
            r.scene,
            r.name,
            refcell,
            r.rmse.map(|v| format!("{v:.4}")).unwrap_or_else(|| "—".into()),
            r.ssim.map(|v| format!("{v:.3}")).unwrap_or_else(|| "—".into()),
            r.seconds
        ));
    }
    md.push_str(&format!("\n{} Aqsis regression scenes use features not implemented yet (motion blur, depth of field, textures, NURBS, subdivision, curves, points, blobbies, procedurals, imager shaders) or shaders that are not found, and are not rendered here:\n\n", skipped.len()));
    for s in &skipped {
        md.push_str(&format!("- `{s}`\n"));
    }
    if write {
        std::fs::write(repo_root().join("docs/gallery.md"), md).expect("docs/gallery.md");
    } else {
        eprintln!("{md}");
    }
    assert!(rows.len() >= 3);
}

/// Shadow maps and lights declared before `WorldBegin` against Aqsis's renders. Before, the
/// vase's two shadowspots shone unshadowed (RMSE 0.264; the teapot's displacement is still not
/// rendered, hence the remaining error), and anim.rib's only key light, declared before its
/// frames, was dropped: RMSE 0.061 against the reference of the frame it rendered.
#[test]
fn shadow_maps_and_lights_before_the_world_match_aqsis_within_tolerance() {
    let Some(scenes) = shared_scenes("shadow_maps_and_lights_before_the_world_match_aqsis_within_tolerance") else { return };
    let anim = "aqsis-regression/RIBs/Misc/anim.rib";
    for (rel, reference, max_rmse, min_ssim) in
        [("aqsis-examples/vase.rib", Some(scenes.join("../reference-aqsis/vase__vase.png")), 0.25, 0.85), (anim, regression_reference(&scenes, &scenes.join(anim)), 0.01, 0.99)]
    {
        let row = render_and_compare(&scenes, rel, reference, None);
        let (rmse, ssim) = (row.rmse.expect("comparable"), row.ssim.expect("comparable"));
        assert!(rmse < max_rmse && ssim > min_ssim, "{rel}: RMSE {rmse:.4}, SSIM {ssim:.4}");
    }
}
