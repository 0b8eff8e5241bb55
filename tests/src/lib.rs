//! Helpers shared by the workspace-level tests: locating the public scenes, rendering a scene to
//! an in-memory image, and checking images for non-finite values.

#![forbid(unsafe_code)]

use reyes_core::output::FrameImage;
use reyes_core::render::frame::Keep;
use reyes_core::render::local::{LocalOptions, render_frame};
use reyes_core::render::{FrameSetup, RenderStats};
use reyes_core::scene::{self, LoadOptions, Overrides};
use reyes_core::shadow::{FilePlaces, FolderPlaces};
use std::path::{Path, PathBuf};

/// The repository root.
pub fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// `../shared/scenes` beside the repository, when present.
///
/// When absent, prints a skip message and returns `None` — unless `REYES_REQUIRE_SHARED=1`, in
/// which case it panics (CI makes the shared scenes mandatory).
pub fn shared_scenes(test: &str) -> Option<PathBuf> {
    let dir = repo_root().join("../shared/scenes");
    if dir.is_dir() {
        return Some(dir);
    }
    if std::env::var("REYES_REQUIRE_SHARED").is_ok_and(|v| v == "1") {
        panic!("{test}: ../shared/scenes is required (REYES_REQUIRE_SHARED=1) but absent");
    }
    eprintln!("{test}: skipped: ../shared/scenes is absent");
    None
}

/// `../shared/reference-aqsis` beside the repository, when present.
pub fn shared_reference(test: &str) -> Option<PathBuf> {
    shared_scenes(test).map(|s| s.join("../reference-aqsis"))
}

/// A scene shipped in this repository (`tests/scenes/...` or `examples/...`).
pub fn project_scene(rel: &str) -> PathBuf {
    repo_root().join(rel)
}

/// The result of rendering a scene's last frame in memory.
pub struct Rendered {
    /// The frame's setup.
    pub setup: FrameSetup,
    /// The image after exposure and imager (before quantization).
    pub image: FrameImage,
    /// Counters (`prims_culled` includes the primitives culled when filed).
    pub stats: RenderStats,
    /// Diagnostics from loading the scene.
    pub diagnostics: Vec<reyes_core::rib::Diagnostic>,
    /// The scheduler's counters at the frame's end.
    pub sched: reyes_core::render::SchedStats,
}

/// Renders the last frame of a scene (earlier frames of multi-frame scenes are usually shadow
/// or setup passes) with the given overrides, threads and bucket order. When the scene makes
/// shadow maps, the earlier frames are rendered first, their files (depth maps, MakeShadow's
/// maps) written into a temporary folder the last frame reads its maps from; otherwise no file
/// is written.
pub fn render(path: &Path, overrides: Overrides, threads: usize, shuffle: Option<u64>) -> Rendered {
    let scene = scene::load(path, &LoadOptions { overrides, root: None }).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let diagnostics = scene.diagnostics.clone();
    let makes_maps = scene
        .frames
        .iter()
        .any(|f| !f.make_shadows.is_empty() || !f.make_textures.is_empty() || f.setup.displays.iter().any(|d| d.format == reyes_core::output::ImageFormat::DepthMap));
    let files = tempfile::tempdir().unwrap_or_else(|e| panic!("tempdir: {e}"));
    let places = FolderPlaces { out_dir: files.path().to_path_buf(), scene_dir: path.parent().map(Path::to_path_buf).unwrap_or_default() };
    let mut frames = scene.frames;
    let mut frame = frames.pop().unwrap_or_else(|| panic!("{}: no frame", path.display()));
    if makes_maps {
        for mut pass in frames {
            pass.prepare_files(&places);
            for d in &mut pass.setup.displays {
                d.path = places.written(&d.path);
            }
            let opts = LocalOptions { threads, shuffle_seed: shuffle, ..LocalOptions::default() };
            let r = render_frame(&pass.setup, pass.prims, &opts, &|_, _| {}).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            r.assembly.finish(&pass.setup).unwrap_or_else(|e| panic!("{}: frame {}: {e}", path.display(), pass.setup.frame));
        }
        frame.prepare_files(&places);
    }
    let opts = LocalOptions { threads, shuffle_seed: shuffle, only_bucket: None, keep: Keep::FloatImage, defer_sampling: false };
    let r = render_frame(&frame.setup, frame.prims, &opts, &|_, _| {}).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut image = r.assembly.image.unwrap_or_default();
    reyes_core::output::apply_exposure_and_background(&mut image, &frame.setup.pixel_transform());
    assert_finite(&image, &path.display().to_string());
    // Counted as `reyes render --stats` reports them: culls at filing time included.
    let mut stats = r.stats;
    stats.prims_culled += r.culled_at_filing;
    Rendered { setup: frame.setup, image, stats, diagnostics, sched: r.sched }
}

/// Renders the last frame of the project scene `rel` with its files in `out` (the files it bakes,
/// `bake3d`'s clouds and `bake`'s samples, are written there once the frame is done; files it
/// reads are looked for there first); returns the image and the files baked.
pub fn render_baking(rel: &str, out: &Path, threads: usize, shuffle: Option<u64>) -> (FrameImage, Vec<PathBuf>) {
    let path = project_scene(rel);
    let mut s = scene::load(&path, &LoadOptions::default()).unwrap_or_else(|e| panic!("{rel}: {e}"));
    let places = FolderPlaces { out_dir: out.to_path_buf(), scene_dir: path.parent().map(Path::to_path_buf).unwrap_or_default() };
    let mut frame = s.frames.pop().unwrap_or_else(|| panic!("{rel}: no frame"));
    frame.prepare_files(&places);
    let opts = LocalOptions { threads, shuffle_seed: shuffle, keep: Keep::FloatImage, ..LocalOptions::default() };
    let r = render_frame(&frame.setup, frame.prims, &opts, &|_, _| {}).unwrap_or_else(|e| panic!("{rel}: {e}"));
    let (written, messages) = frame.setup.write_baked(&places);
    assert!(messages.is_empty(), "{rel}: {messages:?}");
    (r.assembly.image.unwrap_or_default(), written)
}

/// Writes `files` (name, text) into a fresh folder and renders `scene.rib` there (2 threads),
/// keeping the folder as long as the caller holds it.
pub fn render_in_folder(files: &[(&str, &str)]) -> (Rendered, tempfile::TempDir) {
    let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("tempdir: {e}"));
    for (name, text) in files {
        std::fs::write(dir.path().join(name), text).unwrap_or_else(|e| panic!("write {name}: {e}"));
    }
    let r = render(&dir.path().join("scene.rib"), Overrides::default(), 2, None);
    (r, dir)
}

/// Panics naming the first pixel with a NaN or infinite colour or alpha (depth may be +inf where
/// nothing was hit, but never NaN). Every float image the tests produce goes through this.
pub fn assert_finite(img: &FrameImage, what: &str) {
    for (k, px) in img.rgba.iter().enumerate() {
        if !px.iter().all(|c| c.is_finite()) {
            panic!("{what}: pixel ({}, {}) is not finite: {px:?}", k as u32 % img.width, k as u32 / img.width);
        }
    }
    for (k, z) in img.z.iter().enumerate() {
        if z.is_nan() || *z == f32::NEG_INFINITY {
            panic!("{what}: depth at ({}, {}) is {z}", k as u32 % img.width, k as u32 / img.width);
        }
    }
}

/// Bit-exact equality of two images (colour, alpha and depth).
pub fn same_bits(a: &FrameImage, b: &FrameImage) -> bool {
    a.width == b.width
        && a.height == b.height
        && a.rgba.iter().zip(&b.rgba).all(|(x, y)| x.iter().zip(y).all(|(p, q)| p.to_bits() == q.to_bits()))
        && a.z.iter().zip(&b.z).all(|(p, q)| p.to_bits() == q.to_bits())
}

/// Fraction of pixels with alpha above one half.
pub fn coverage(img: &FrameImage) -> f64 {
    img.rgba.iter().filter(|p| p[3] > 0.5).count() as f64 / img.rgba.len().max(1) as f64
}

/// Writes an image as an 8-bit PNG (for looking at test output).
pub fn save_png(img: &FrameImage, path: &Path) {
    let mut buf = image::RgbaImage::new(img.width, img.height);
    for (k, p) in img.rgba.iter().enumerate() {
        let q = |v: f32| (v.clamp(0.0, 1.0) * 255.0).round() as u8;
        buf.put_pixel(k as u32 % img.width, k as u32 / img.width, image::Rgba([q(p[0]), q(p[1]), q(p[2]), q(p[3])]));
    }
    let _ = buf.save(path);
}
