//! The numerical hard cases (issue 5): each test is named after its case, renders a small scene
//! from `tests/scenes/hard/` (or a shared scene) and checks the result. Every image goes through
//! `reyes_tests::render`, which fails on any NaN or infinite pixel.

use reyes_core::output::FrameImage;
use reyes_core::rib::Severity;
use reyes_core::scene::Overrides;
use reyes_tests::{coverage, project_scene, render, shared_scenes};

fn hard(name: &str) -> std::path::PathBuf {
    project_scene(&format!("tests/scenes/hard/{name}.rib"))
}

fn luminance(p: &[f32; 4]) -> f32 {
    0.2126 * p[0] + 0.7152 * p[1] + 0.0722 * p[2]
}

/// Fully covered pixels that are much darker than every one of their 8 fully covered
/// neighbours: the "black speckles" of NaN or zero normals.
fn speckles(img: &FrameImage) -> usize {
    let (w, h) = (img.width as i64, img.height as i64);
    let at = |x: i64, y: i64| &img.rgba[(y * w + x) as usize];
    let mut n = 0;
    for y in 1..h - 1 {
        for x in 1..w - 1 {
            let c = at(x, y);
            if c[3] < 0.999 {
                continue;
            }
            let mut darkest_neighbour = f32::INFINITY;
            let mut all_covered = true;
            for (dx, dy) in [(-1, -1), (0, -1), (1, -1), (-1, 0), (1, 0), (-1, 1), (0, 1), (1, 1)] {
                let q = at(x + dx, y + dy);
                all_covered &= q[3] >= 0.999;
                darkest_neighbour = darkest_neighbour.min(luminance(q));
            }
            if all_covered && darkest_neighbour > 0.02 && luminance(c) < 0.35 * darkest_neighbour {
                n += 1;
            }
        }
    }
    n
}

fn has_diag(diags: &[reyes_core::rib::Diagnostic], needle: &str) -> bool {
    diags.iter().any(|d| d.severity >= Severity::Warning && d.message.contains(needle))
}

#[test]
fn eye_plane_crossing_splits_then_culls_and_renders_the_visible_part() {
    let r = render(&hard("eye_plane_crossing"), Overrides::default(), 2, None);
    assert!(r.stats.eye_splits > 0, "the scene crosses the eye plane");
    // The camera sits inside the sphere: its inside fills the view.
    assert!(coverage(&r.image) > 0.99, "coverage {}", coverage(&r.image));
}

#[test]
fn a_ground_plane_under_the_camera_covers_the_lower_half_of_the_image() {
    let r = render(&hard("ground_plane_under_camera"), Overrides::default(), 2, None);
    let img = &r.image;
    let row_coverage = |y: u32| (0..img.width).filter(|&x| img.rgba[(y * img.width + x) as usize][3] > 0.5).count();
    // The horizon is the middle row boundary; the plane reaches 1e4 away, a 0.006° gap above it.
    for y in 0..23 {
        assert_eq!(row_coverage(y), 0, "sky at row {y}");
    }
    for y in 25..48 {
        assert_eq!(row_coverage(y), 64, "ground at row {y} ({} eye splits, {} diced at the limit)", r.stats.eye_splits, r.stats.eye_split_culled);
    }
}

#[test]
fn eye_plane_split_limit_is_honoured() {
    let few = render(&hard("eye_plane_crossing"), Overrides { eye_splits: Some(2), ..Default::default() }, 2, None);
    let many = render(&hard("eye_plane_crossing"), Overrides { eye_splits: Some(10), ..Default::default() }, 2, None);
    assert!(few.stats.eye_splits < many.stats.eye_splits);
}

#[test]
fn eye_plane_shared_scenes_render_without_hanging() {
    let Some(dir) = shared_scenes("eye_plane_shared_scenes_render_without_hanging") else { return };
    let r = render(&dir.join("teapot/teapot_eyeplane.rib"), Overrides { crop_pixels: Some([160, 480, 120, 360]), ..Default::default() }, 2, None);
    assert!(r.stats.eye_splits > 0);
    assert!(coverage(&r.image) > 0.3, "the body and handle cover the right half of the view: {}", coverage(&r.image));
    let r = render(&dir.join("aqsis-regression/RIBs/Misc/eyeplanetest.rib"), Overrides::default(), 2, None);
    assert!(coverage(&r.image) > 0.2, "coverage {}", coverage(&r.image));
}

#[test]
fn degenerate_patch_poles_have_finite_normals_and_no_speckles() {
    let Some(dir) = shared_scenes("degenerate_patch_poles_have_finite_normals_and_no_speckles") else { return };
    for scene in ["teapot/teapot_zoom_knob_pole.rib", "teapot/teapot_zoom_bottom_pole.rib"] {
        let r = render(&dir.join(scene), Overrides { pixel_samples: Some((2, 2)), crop_pixels: Some([128, 384, 128, 384]), ..Default::default() }, 2, None);
        assert!(coverage(&r.image) > 0.2, "{scene}: coverage {}", coverage(&r.image));
        assert_eq!(speckles(&r.image), 0, "{scene}: dark speckles");
    }
}

#[test]
fn extreme_small_coordinates_render_like_unit_ones() {
    let r = render(&hard("extreme_small_coordinates"), Overrides::default(), 2, None);
    // A sphere of angular radius asin(1/3) in a 40° view covers π·(tan 19.47°/tan 20°)²/4 ≈ 0.74.
    let c = coverage(&r.image);
    assert!((c - 0.74).abs() < 0.04, "coverage {c}");
}

#[test]
fn extreme_large_coordinates_render_like_unit_ones() {
    let r = render(&hard("extreme_large_coordinates"), Overrides::default(), 2, None);
    let c = coverage(&r.image);
    assert!((c - 0.74).abs() < 0.04, "coverage {c}");
}

#[test]
fn tiny_fov_fills_the_frame() {
    let r = render(&hard("tiny_fov"), Overrides::default(), 2, None);
    assert_eq!(coverage(&r.image), 1.0);
}

#[test]
fn huge_primitive_and_extreme_shading_rates_stay_bounded() {
    let r = render(&hard("huge_primitive"), Overrides::default(), 2, None);
    assert_eq!(coverage(&r.image), 1.0, "the huge patch covers the frame");
    // Micropolygons stay proportional to the pixels covered, not to the primitive's size.
    assert!(r.stats.micropolygons < 2_000_000, "{} micropolygons", r.stats.micropolygons);
    let red = r.image.rgba.iter().filter(|p| p[0] > 0.9 && p[1] < 0.1).count();
    let green = r.image.rgba.iter().filter(|p| p[1] > 0.9 && p[0] < 0.1).count();
    assert!(red > 20 && green > 20, "both spheres visible: red {red}, green {green}");
}

#[test]
fn huge_format_with_crop_window_renders_only_the_crop() {
    let r = render(&hard("huge_format_cropped"), Overrides::default(), 2, None);
    assert!(r.image.width <= 70 && r.image.height <= 70, "{}x{}", r.image.width, r.image.height);
    assert_eq!(coverage(&r.image), 1.0);
}

#[test]
fn grazing_patch_dices_to_bounded_micropolygons() {
    let r = render(&hard("grazing_patch"), Overrides::default(), 2, None);
    assert!(r.stats.micropolygons < 500_000, "{} micropolygons", r.stats.micropolygons);
}

#[test]
fn clipping_extremes_render() {
    let r = render(&hard("clipping_extremes"), Overrides::default(), 2, None);
    // π·(0.559·24)² px of 64×48: ≈ 0.18.
    assert!(coverage(&r.image) > 0.15, "coverage {}", coverage(&r.image));
}

#[test]
fn zero_width_screen_window_and_near_equal_far_are_clear_errors() {
    let r = render(&hard("bad_screen_and_clipping"), Overrides::default(), 2, None);
    assert!(has_diag(&r.diagnostics, "ScreenWindow"), "{:?}", r.diagnostics);
    assert!(has_diag(&r.diagnostics, "Clipping"), "{:?}", r.diagnostics);
    let d = r.diagnostics.iter().find(|d| d.message.contains("ScreenWindow")).expect("located");
    assert_eq!(d.loc.line, 4, "the error names the line of the request");
}

#[test]
fn bad_numbers_are_reported_and_never_reach_a_pixel() {
    let r = render(&hard("bad_numbers"), Overrides::default(), 2, None);
    let located = r.diagnostics.iter().filter(|d| d.severity >= Severity::Warning && d.loc.line >= 9).count();
    assert!(located >= 2, "each bad request is reported at its line: {:?}", r.diagnostics);
    assert!(coverage(&r.image) > 0.1, "the good sphere still renders");
}

#[test]
fn quadric_edge_cases_render_finitely() {
    let r = render(&hard("quadric_edge_cases"), Overrides::default(), 2, None);
    assert!(coverage(&r.image) > 0.05);
}

#[test]
fn polygon_edge_cases_render_finitely() {
    let r = render(&hard("polygon_edge_cases"), Overrides::default(), 2, None);
    assert!(coverage(&r.image) > 0.02);
}

#[test]
fn sampling_limits_are_clamped_with_a_warning() {
    let r = render(&hard("sampling_limits"), Overrides::default(), 2, None);
    assert!(r.setup.hider.samples_x <= 64 && r.setup.hider.samples_y <= 64);
    assert!(r.setup.hider.filter.xwidth <= 16.0);
    assert!(r.diagnostics.iter().filter(|d| d.code == "clamped").count() >= 2);
    assert!(coverage(&r.image) > 0.2, "coverage {}", coverage(&r.image));
}

#[test]
fn zero_samples_and_zero_filter_width_are_clamped() {
    let r = render(&hard("sampling_zero"), Overrides::default(), 2, None);
    assert_eq!((r.setup.hider.samples_x, r.setup.hider.samples_y), (1, 1));
    assert!(r.setup.hider.filter.xwidth > 0.0);
    assert!(coverage(&r.image) > 0.2, "coverage {}", coverage(&r.image));
}

/// Found by the random-number property test: a light of intensity 3.4e38 gave an infinite pixel.
/// Shading bounds radiance (`MAX_RADIANCE`) and exposure clamps, so the image stays finite
/// (`render` checks every pixel) and the lit spheres are as bright as floats allow.
#[test]
fn huge_radiance_stays_finite_through_filter_and_exposure() {
    let r = render(&hard("huge_radiance"), Overrides::default(), 2, None);
    assert!(coverage(&r.image) > 0.2, "both spheres render");
    let brightest = r.image.rgba.iter().map(|p| p[0]).fold(0.0f32, f32::max);
    assert!(brightest > 1e30, "clamped, not zeroed: {brightest}");
}

// ---- motion blur and depth of field (issue 21)

/// Mean alpha over the image: how much of it the geometry covers.
fn mean_alpha(img: &FrameImage) -> f64 {
    img.rgba.iter().map(|p| f64::from(p[3])).sum::<f64>() / img.rgba.len().max(1) as f64
}

#[test]
fn an_object_moving_1000_pixels_in_the_shutter_smears_thinly_without_nan() {
    let r = render(&hard("motion_1000_pixels"), Overrides::default(), 2, None);
    assert!(r.setup.effects.motion_blur);
    // The sphere (about 26 pixels across) spends about 1/15 of the shutter crossing the image:
    // a faint streak across the whole width, nowhere near opaque.
    let img = &r.image;
    let row = img.height as usize / 2;
    let streak: Vec<f32> = (0..img.width as usize).map(|x| img.rgba[row * img.width as usize + x][3]).collect();
    assert!(streak.iter().all(|&a| a < 0.5), "{streak:?}");
    // It starts at the centre and leaves to the right: a streak over the right half, nothing
    // on the left.
    let w = img.width as usize;
    assert!(streak[w / 2 + 4..].iter().filter(|&&a| a > 0.0).count() >= (w / 2 - 4) * 8 / 10, "{streak:?}");
    assert!(streak[..w / 4].iter().all(|&a| a == 0.0), "{streak:?}");
}

#[test]
fn depth_of_field_focused_at_the_eye_stays_finite_and_bounded() {
    let r = render(&hard("dof_focus_at_eye"), Overrides::default(), 2, None);
    assert!(r.setup.effects.depth_of_field);
    // Every point is blurred over the whole image: a faint, even veil.
    assert!(mean_alpha(&r.image) < 0.5, "alpha {}", mean_alpha(&r.image));
}

#[test]
fn depth_of_field_focused_at_distance_zero_is_a_located_error_and_renders_in_focus() {
    let r = render(&hard("dof_focus_zero"), Overrides::default(), 2, None);
    assert!(!r.setup.effects.depth_of_field);
    assert!(
        r.diagnostics.iter().any(|d| d.severity == Severity::Error && d.to_string().contains("dof_focus_zero.rib:6:1") && d.message.contains("DepthOfField")),
        "{:?}",
        r.diagnostics
    );
    assert!(coverage(&r.image) > 0.05);
}

#[test]
fn an_fstop_of_1e_minus_3_blurs_everything_without_nan_or_hang() {
    let r = render(&hard("dof_fstop_1e-3"), Overrides::default(), 2, None);
    assert!(r.setup.effects.depth_of_field);
    assert!(mean_alpha(&r.image) < 0.5, "alpha {}", mean_alpha(&r.image));
}

#[test]
fn an_fstop_of_1e6_is_a_pinhole_and_matches_the_sharp_image() {
    let blurred = render(&hard("dof_fstop_1e6"), Overrides::default(), 2, None);
    assert!(blurred.setup.effects.depth_of_field);
    let sharp = render(&hard("dof_focus_zero"), Overrides::default(), 2, None);
    // Circles of confusion of a millionth of a pixel: the same coverage as without a lens.
    assert!((mean_alpha(&blurred.image) - mean_alpha(&sharp.image)).abs() < 0.01, "{} vs {}", mean_alpha(&blurred.image), mean_alpha(&sharp.image));
}

#[test]
fn a_zero_length_shutter_draws_the_motion_block_sharp_at_the_shutter_time() {
    let r = render(&hard("shutter_zero_length"), Overrides::default(), 2, None);
    assert!(!r.setup.effects.motion_blur, "nothing moves while the shutter is shut");
    // At time 0.5 the sphere is halfway between its keys: centred.
    let img = &r.image;
    let (w, h) = (img.width as usize, img.height as usize);
    assert!(img.rgba[(h / 2) * w + w / 2][3] > 0.99);
    let left: f64 = (0..h).flat_map(|y| (0..w / 2).map(move |x| (x, y))).map(|(x, y)| f64::from(img.rgba[y * w + x][3])).sum();
    let right: f64 = (0..h).flat_map(|y| (w / 2..w).map(move |x| (x, y))).map(|(x, y)| f64::from(img.rgba[y * w + x][3])).sum();
    assert!((left - right).abs() < 0.05 * (left + right), "{left} vs {right}");
}

#[test]
fn motion_keys_out_of_order_are_a_located_error_and_the_first_key_is_drawn() {
    let r = render(&hard("motion_keys_out_of_order"), Overrides::default(), 2, None);
    assert!(
        r.diagnostics.iter().any(|d| d.severity == Severity::Error && d.to_string().contains("motion_keys_out_of_order.rib:11:5") && d.message.contains("strictly increasing")),
        "{:?}",
        r.diagnostics
    );
    assert!(!r.setup.effects.motion_blur);
    assert!(coverage(&r.image) > 0.05);
}

// ---- Perspective in the transform stack (issue 21)

fn perspective(name: &str) -> std::path::PathBuf {
    project_scene(&format!("tests/scenes/perspective/{name}.rib"))
}

/// Root-mean-square difference over every channel of two images of one size.
fn rmse(a: &FrameImage, b: &FrameImage) -> f64 {
    assert_eq!((a.width, a.height), (b.width, b.height));
    let sum: f64 = a.rgba.iter().zip(&b.rgba).flat_map(|(p, q)| p.iter().zip(q).map(|(x, y)| f64::from(x - y).powi(2))).sum();
    (sum / (a.rgba.len() * 4) as f64).sqrt()
}

#[test]
fn perspective_in_the_camera_or_world_transform_draws_what_a_perspective_projection_draws() {
    let reference = render(&perspective("by_projection"), Overrides::default(), 2, None);
    for scene in ["camera_by_transform", "world_by_transform"] {
        let r = render(&perspective(scene), Overrides::default(), 2, None);
        assert!(r.diagnostics.iter().all(|d| d.severity < Severity::Warning), "{scene}: {:?}", r.diagnostics);
        // The same silhouettes; only rounding along edges differs (measured 0.0015).
        let e = rmse(&r.image, &reference.image);
        assert!(e < 0.005, "{scene}: rmse {e}");
        assert!((coverage(&r.image) - coverage(&reference.image)).abs() < 0.002, "{scene}");
    }
}

#[test]
fn a_primitive_behind_a_perspectives_eye_plane_is_a_located_warning_and_the_rest_draws() {
    let r = render(&perspective("behind_eye"), Overrides::default(), 2, None);
    for at in ["behind_eye.rib:16:3", "behind_eye.rib:21:3"] {
        assert!(
            r.diagnostics.iter().any(|d| d.severity == Severity::Warning && d.to_string().contains(at) && d.message.contains("eye plane of a Perspective")),
            "{at}: {:?}",
            r.diagnostics
        );
    }
    // The sphere in front: about 0.8/(tan 30° · 3) of the half-height, a disc of ~20 % coverage.
    let c = coverage(&r.image);
    assert!(c > 0.1 && c < 0.35, "coverage {c}");
}

#[test]
fn perspective_in_a_motion_block_blurs_the_rim_and_keeps_the_core() {
    let r = render(&perspective("moving"), Overrides::default(), 2, None);
    assert!(r.setup.effects.motion_blur);
    let img = &r.image;
    let (w, h) = (img.width as usize, img.height as usize);
    let row: Vec<f32> = (0..w).map(|x| img.rgba[(h / 2) * w + x][3]).collect();
    // The centre is covered at every time; between the radius at 80° and at 40° the sphere is
    // covered part of the shutter only.
    assert!(row[w / 2] > 0.99, "{row:?}");
    assert!(row.iter().filter(|&&a| a > 0.05 && a < 0.95).count() >= 8, "a blurred rim: {row:?}");
}
