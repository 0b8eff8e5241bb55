//! Ambient occlusion over a map of many depth views (`occlusion()`, `Display "float append"`):
//! `tests/scenes/occlusion/occlusion.rib` gathers five views of a plane under two roofs, then
//! draws the plane lit by `1 - occlusion`.

use reyes_core::scene::Overrides;
use reyes_tests::{project_scene, render, same_bits};

/// The red of pixel (`col`, `row`).
fn red(img: &reyes_core::output::FrameImage, col: u32, row: u32) -> f32 {
    img.rgba[(row * img.width + col) as usize][0]
}

#[test]
fn occlusion_over_appended_views_is_the_cosine_weighted_share_of_views_that_are_hidden() {
    let scene = project_scene("tests/scenes/occlusion/occlusion.rib");
    let r = render(&scene, Overrides::default(), 2, None);
    let img = &r.image;
    // Open sky, no roof over it: unoccluded.
    let open = red(img, 32, 56);
    assert!((open - 1.0).abs() < 1e-4, "open plane {open}");
    // Under roof A, hidden from all five views.
    let under_a = red(img, 16, 32);
    assert!(under_a.abs() < 1e-4, "under roof A {under_a}");
    // Under roof B, hidden from the top view only: 1 - 1 / (1 + 4 cos 45°).
    let expected = 1.0 - 1.0 / (1.0 + 4.0 * std::f32::consts::FRAC_1_SQRT_2);
    let under_b = red(img, 48, 32);
    assert!((under_b - expected).abs() < 0.01, "under roof B {under_b}, expected {expected}");
    // The same bits whatever the threads and bucket order.
    let other = render(&scene, Overrides::default(), 1, Some(7));
    assert!(same_bits(img, &other.image), "threads and bucket order change nothing");
    // A plane wound the other way (its N away from the views and the camera) is lit the same:
    // its lights see the normal it is lit with, `faceforward(N, I)`.
    let dir = tempfile::tempdir().expect("tempdir");
    let folder = scene.parent().expect("folder");
    for name in ["occlusion.rib", "occlight.sl"] {
        std::fs::copy(folder.join(name), dir.path().join(name)).expect("copy");
    }
    std::fs::write(dir.path().join("world.rib"), "Polygon \"P\" [-4 -4 0  -4 4 0  4 4 0  4 -4 0]\n").expect("write");
    let flipped = render(&dir.path().join("occlusion.rib"), Overrides::default(), 2, None);
    for (col, row) in [(32, 56), (16, 32), (48, 32)] {
        assert!((red(&flipped.image, col, row) - red(img, col, row)).abs() < 1e-4, "flipped plane at {col},{row}");
    }
}

#[test]
fn a_missing_occlusion_map_leaves_the_surface_unoccluded() {
    let dir = tempfile::tempdir().expect("tempdir");
    let shader = std::fs::read_to_string(project_scene("tests/scenes/occlusion/occlight.sl")).expect("occlight.sl");
    std::fs::write(dir.path().join("occlight.sl"), shader).expect("write");
    let rib = "Format 8 8 1\nDisplay \"x.tif\" \"file\" \"rgba\"\nScreenWindow -1 1 -1 1\nTranslate 0 0 5\nWorldBegin\nLightSource \"occlight\" 1 \"map\" [\"absent.sm\"]\nSurface \"matte\"\nPolygon \"P\" [-2 -2 0  2 -2 0  2 2 0  -2 2 0]\nWorldEnd\n";
    std::fs::write(dir.path().join("scene.rib"), rib).expect("write");
    let r = render(&dir.path().join("scene.rib"), Overrides::default(), 1, None);
    for px in &r.image.rgba {
        assert!((px[0] - 1.0).abs() < 1e-4, "{px:?}");
    }
}
