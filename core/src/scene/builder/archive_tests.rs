//! Delayed archives: read once, built only by the bucket that needs them, the same image as
//! expanding them at parse time.

use crate::geom::Shape;
use crate::render::{RenderStats, frame, local};
use crate::scene::{Frame, LoadOptions, Scene};
use std::path::Path;

/// An archive of mixed geometry: a triangle mesh with facevarying normals, a patch, a quadric,
/// its own attributes and a nested delayed archive.
const ARCHIVE: &str = "AttributeBegin\nColor [1 0.5 0.2]\n\
    PointsPolygons [3 3] [0 1 2 2 1 3] \"P\" [-1 -1 0 1 -1 0 -1 1 0 1 1 0.5] \"facevarying normal N\" [0 0 -1 0 0 -1 0 0 -1 0 0 -1 0 0 -1 0 0 -1]\n\
    AttributeEnd\nTranslate 0 0 0.2\nPatch \"bilinear\" \"P\" [-0.5 -0.5 0 0.5 -0.5 0 -0.5 0.5 0 0.5 0.5 0]\n\
    Procedural \"DelayedReadArchive\" [\"inner.rib\"] [-0.3 0.3 -0.3 0.3 -0.3 0.3]\n";
const INNER: &str = "Surface \"plastic\"\nSphere 0.3 -0.3 0.3 360\n";
const BOUND: &str = "[-1 1 -1 1 -0.5 1]";

/// A scene calling the archive at `places` (x y z of each call), delayed or, with `eager`, read
/// in an attribute block by `ReadArchive` (what eager expansion did), in a folder of its own.
fn scene(dir: &Path, places: &[(f32, f32, f32)], eager: bool) -> Scene {
    scene_with(dir, places, eager, "", "")
}

/// [`scene`] with `options` before the world and `before_call` before each call (in its block).
fn scene_with(dir: &Path, places: &[(f32, f32, f32)], eager: bool, options: &str, before_call: &str) -> Scene {
    std::fs::write(dir.join("a.rib"), ARCHIVE).expect("the test folder is writable");
    std::fs::write(dir.join("inner.rib"), INNER).expect("the test folder is writable");
    // The nested one is eager in the eager scene too.
    std::fs::write(
        dir.join("a_eager.rib"),
        ARCHIVE.replace("Procedural \"DelayedReadArchive\" [\"inner.rib\"] [-0.3 0.3 -0.3 0.3 -0.3 0.3]", "AttributeBegin\nReadArchive \"inner.rib\"\nAttributeEnd"),
    )
    .expect("the test folder is writable");
    let mut rib = format!(
        "Format 96 64 1\nPixelSamples 2 2\nProjection \"perspective\" \"fov\" 40\n{options}LightSource \"distantlight\" 1\nWorldBegin\nAttribute \"identifier\" \"name\" \"t\"\n"
    );
    for (k, (x, y, z)) in places.iter().enumerate() {
        rib.push_str(&format!("AttributeBegin\nTranslate {x} {y} {z}\nRotate {} 0 1 0\n{before_call}", 20 * k));
        if eager {
            rib.push_str("AttributeBegin\nReadArchive \"a_eager.rib\"\nAttributeEnd\n");
        } else {
            rib.push_str(&format!("Procedural \"DelayedReadArchive\" [\"a.rib\"] {BOUND}\n"));
        }
        rib.push_str("AttributeEnd\n");
    }
    rib.push_str("WorldEnd\n");
    let path = dir.join(if eager { "eager.rib" } else { "lazy.rib" });
    std::fs::write(&path, rib).expect("the test folder is writable");
    crate::scene::load(&path, &LoadOptions::default()).expect("the scene loads")
}

fn render(frame: Frame, threads: usize) -> (Vec<[f32; 4]>, RenderStats) {
    let opts = local::LocalOptions { threads, keep: frame::Keep::FloatImage, ..Default::default() };
    let r = local::render_frame(&frame.setup, frame.prims, &opts, &|_, _| {}).expect("renders");
    (r.assembly.image.expect("a float image").rgba, r.stats)
}

const PLACES: [(f32, f32, f32); 4] = [(-1.2, 0.0, 6.0), (1.0, 0.3, 5.0), (0.0, -0.4, 8.0), (0.4, 0.4, 7.0)];

#[test]
fn delayed_archives_render_the_image_eager_expansion_renders() {
    let dir = tempfile::tempdir().expect("a temporary folder");
    let lazy = scene(dir.path(), &PLACES, false);
    let eager = scene(dir.path(), &PLACES, true);
    assert!(lazy.diagnostics.is_empty() && eager.diagnostics.is_empty(), "{:?} {:?}", lazy.diagnostics, eager.diagnostics);
    let (lazy, eager) = (lazy.frames.into_iter().next().expect("one frame"), eager.frames.into_iter().next().expect("one frame"));
    assert_eq!(lazy.setup.attrs, eager.setup.attrs, "the attribute table is built at parse time either way");
    let (a, stats) = render(lazy, 2);
    let (b, _) = render(eager, 2);
    assert_eq!(stats.archives_expanded, 4);
    assert_eq!(stats.archive_prims, 4 * 3, "mesh, patch and the nested sphere per call");
    assert!(a == b, "the lazily expanded image differs from the eager one");
}

/// An archive reaching behind the eye (expanded by the first bucket, its children eye-split as
/// their own) and archives under a moving transform (built at parse time, blurred): the eager
/// image either way.
#[test]
fn archives_at_the_eye_plane_and_moving_render_as_eager_expansion_does() {
    let dir = tempfile::tempdir().expect("a temporary folder");
    let near = [(0.0, 0.0, 0.4), (0.8, -0.2, 5.0)];
    let cases = [("", "", near.as_slice(), 2), ("Shutter 0 1\n", "MotionBegin [0 1]\nTranslate 0 0 0\nTranslate 0.4 0.1 0\nMotionEnd\n", &PLACES[..2], 0)];
    for (options, before_call, places, archives) in cases {
        let lazy = scene_with(dir.path(), places, false, options, before_call);
        let eager = scene_with(dir.path(), places, true, options, before_call);
        assert!(lazy.diagnostics.is_empty(), "{:?}", lazy.diagnostics);
        let lazy = lazy.frames.into_iter().next().expect("one frame");
        let deferred = lazy.prims.iter().filter(|p| matches!(p.shape, Shape::Archive { .. })).count();
        assert_eq!(deferred, archives, "{before_call:?}: archive primitives");
        let (a, stats) = render(lazy, 2);
        assert_eq!(stats.archives_expanded, archives as u64, "{before_call:?}: archives expanded by buckets");
        let (b, _) = render(eager.frames.into_iter().next().expect("one frame"), 2);
        assert!(a.iter().any(|p| p[3] > 0.0), "{before_call:?}: something is drawn");
        assert!(a == b, "{before_call:?}: the image differs from eager expansion's");
    }
}

#[test]
fn a_delayed_archive_is_parsed_once_and_built_only_by_its_bucket() {
    let dir = tempfile::tempdir().expect("a temporary folder");
    let s = scene(dir.path(), &PLACES, false);
    let frame = s.frames.into_iter().next().expect("one frame");
    // Nothing was built at parse time: one archive primitive per call, each holding its three
    // deferred builds, over two requests shared by every call (the file was read once).
    assert_eq!(frame.prims.len(), 4);
    for p in &frame.prims {
        let Shape::Archive { archive } = &p.shape else { panic!("an archive primitive, not {:?}", p.shape) };
        assert_eq!(archive.builds.len(), 3);
    }
    assert_eq!(frame.setup.deferred.len(), 3, "mesh, patch and sphere requests, once each");
}

#[test]
fn an_archive_off_the_image_is_never_read() {
    let dir = tempfile::tempdir().expect("a temporary folder");
    // Beside the image (inside near/far), and behind the camera: the file does not even exist.
    let rib = "Format 64 64 1\nProjection \"perspective\" \"fov\" 40\nWorldBegin\n\
        AttributeBegin\nTranslate 40 0 5\nProcedural \"DelayedReadArchive\" [\"missing.rib\"] [-1 1 -1 1 -1 1]\nAttributeEnd\n\
        AttributeBegin\nTranslate 0 0 -5\nProcedural \"DelayedReadArchive\" [\"missing.rib\"] [-1 1 -1 1 -1 1]\nAttributeEnd\nWorldEnd\n";
    let path = dir.path().join("off.rib");
    std::fs::write(&path, rib).expect("the test folder is writable");
    let s = crate::scene::load(&path, &LoadOptions::default()).expect("the scene loads");
    assert!(s.diagnostics.is_empty(), "{:?}", s.diagnostics);
    assert!(s.frames[0].prims.is_empty());
    // In view, the same missing file is a located error naming it.
    let rib = rib.replace("Translate 40 0 5", "Translate 0 0 5");
    std::fs::write(&path, rib).expect("the test folder is writable");
    let s = crate::scene::load(&path, &LoadOptions::default()).expect("the scene loads");
    let d = s.diagnostics.iter().find(|d| d.code == "archive").expect("an archive error");
    assert!(d.message.contains("missing.rib") && d.loc.line == 6, "{d:?}");
}

#[test]
fn a_broken_archive_is_reported_at_each_call_with_its_location() {
    let dir = tempfile::tempdir().expect("a temporary folder");
    std::fs::write(dir.path().join("bad.rib"), "PointsPolygons [3] [0 1 7] \"P\" [0 0 0 1 0 0 0 1 0]\n").expect("the test folder is writable");
    let rib = "Format 64 64 1\nProjection \"perspective\" \"fov\" 40\nWorldBegin\nTranslate 0 0 5\n\
        Procedural \"DelayedReadArchive\" [\"bad.rib\"] [-1 1 -1 1 -1 1]\nProcedural \"DelayedReadArchive\" [\"bad.rib\"] [-1 1 -1 1 -1 1]\nWorldEnd\n";
    let path = dir.path().join("bad_scene.rib");
    std::fs::write(&path, rib).expect("the test folder is writable");
    let s = crate::scene::load(&path, &LoadOptions::default()).expect("the scene loads");
    // Read once, reported at both calls, as reading it at each call did.
    let bad: Vec<_> = s.diagnostics.iter().filter(|d| d.severity == crate::rib::Severity::Error).collect();
    assert_eq!(bad.len(), 2, "{:?}", s.diagnostics);
    assert!(bad.iter().all(|d| d.loc.file.ends_with("bad.rib") && d.loc.line == 1), "{bad:?}");
    assert!(s.frames[0].prims.is_empty());
}

#[test]
fn an_archive_prim_survives_the_wire() {
    let dir = tempfile::tempdir().expect("a temporary folder");
    let s = scene(dir.path(), &PLACES[..1], false);
    let p = &s.frames[0].prims[0];
    let bytes = postcard::to_allocvec(p).expect("serializes");
    let back: crate::geom::Prim = postcard::from_bytes(&bytes).expect("deserializes");
    assert_eq!(&back, p);
    assert!(bytes.len() < 1024, "an archive primitive carries its builds, not its geometry: {} bytes", bytes.len());
}
