//! End-to-end renders of small project scenes for features that span the front end and the
//! renderer.

use reyes_core::rib::Severity;
use reyes_core::scene::Overrides;
use reyes_tests::{coverage, project_scene, render};

#[test]
fn delayed_read_archive_is_read_only_when_its_bound_can_be_seen() {
    let r = render(&project_scene("tests/scenes/delayed_archive.rib"), Overrides::default(), 2, None);
    assert!(coverage(&r.image) > 0.05, "the visible archive was read and rendered");
    let errors: Vec<_> = r.diagnostics.iter().filter(|d| d.severity == Severity::Error).collect();
    assert!(errors.is_empty(), "the archive behind the camera is never opened: {errors:?}");
}

#[test]
fn example_scenes_render() {
    for scene in ["examples/teapot.rib", "examples/quadrics.rib"] {
        let r = render(&project_scene(scene), Overrides { pixel_samples: Some((1, 1)), ..Default::default() }, 2, None);
        assert!(coverage(&r.image) > 0.1, "{scene}: coverage {}", coverage(&r.image));
    }
}

/// `Detail`/`DetailRange`: each object shows the level its raster area asks for, and in a
/// transition every sample sees exactly one of the two levels (the pixel's red and blue add up
/// to one), with the share given by the ramp, identically whatever the threads and buckets.
#[test]
fn level_of_detail_picks_and_dissolves_levels_by_raster_area() {
    let scene = project_scene("tests/scenes/level_of_detail.rib");
    let r = render(&scene, Overrides::default(), 2, None);
    assert!(r.diagnostics.is_empty(), "{:?}", r.diagnostics);
    assert!(r.setup.effects.names().contains(&"level-of-detail"), "{:?}", r.setup.effects.names());
    assert_eq!(r.stats.prims_culled, 2, "the hidden levels of the small and large squares are culled");
    let img = &r.image;
    let px = |x: u32, y: u32| img.rgba[(y * img.width + x) as usize];
    let region = |x0: u32, x1: u32, y0: u32, y1: u32| (y0..y1).flat_map(move |y| (x0..x1).map(move |x| (x, y)));
    for (x, y) in region(18, 22, 48, 52) {
        assert_eq!(px(x, y), [0.0, 0.0, 1.0, 1.0], "small square, coarse level, at {x},{y}");
    }
    for (x, y) in region(73, 87, 43, 57) {
        assert_eq!(px(x, y), [1.0, 0.0, 0.0, 1.0], "large square, fine level, at {x},{y}");
    }
    let (mut red, mut n, mut mixed) = (0.0f64, 0u32, 0u32);
    for (x, y) in region(46, 54, 46, 54) {
        let [r, g, b, a] = px(x, y);
        assert!((r + b - 1.0).abs() < 1e-5 && g == 0.0 && (a - 1.0).abs() < 1e-6, "middle square at {x},{y}: {:?}", px(x, y));
        red += f64::from(r);
        n += 1;
        mixed += u32::from(r > 0.0 && b > 0.0);
    }
    // 64 pixels × 16 samples, each red with probability 1/2: the mean's deviation is ~0.016.
    let mean = red / f64::from(n);
    assert!((mean - 0.5).abs() < 0.08, "mean red {mean} in the transition");
    assert!(mixed > n / 2, "the levels dissolve sample by sample, not pixel by pixel: {mixed} of {n} pixels mixed");
    let other = render(&scene, Overrides { bucket_size: Some(8), ..Default::default() }, 1, Some(5));
    assert!(reyes_tests::same_bits(img, &other.image), "level-of-detail numbers depend only on pixel and sample");
}

/// `SolidBegin`: a difference bores through a sphere and dents another (the dent is a back face
/// that `Sides 1` must not cull in a solid), an intersection keeps only the lens two spheres
/// share; identical whatever the threads and bucket order, and pixels away from the edges are
/// the exact surface colours.
#[test]
fn solids_show_only_the_surfaces_of_their_set_operations() {
    let scene = project_scene("tests/scenes/solids.rib");
    let r = render(&scene, Overrides::default(), 2, None);
    assert!(r.diagnostics.is_empty(), "{:?}", r.diagnostics);
    assert_eq!(r.setup.effects.names(), ["solids"]);
    let img = &r.image;
    let px = |x: u32, y: u32| img.rgba[(y * img.width + x) as usize];
    let (white, green, yellow, blue, magenta) = ([1.0, 1.0, 1.0, 1.0], [0.0, 1.0, 0.0, 1.0], [1.0, 1.0, 0.0, 1.0], [0.0, 0.0, 1.0, 1.0], [1.0, 0.0, 1.0, 1.0]);
    for (x, y, want, what) in [
        (32, 32, white, "the backdrop through the bore"),
        (30, 30, white, "the backdrop through the bore"),
        (48, 32, green, "the bored sphere beside its bore"),
        (96, 32, yellow, "the dent: the far side of the subtracted sphere"),
        (115, 32, green, "the dented sphere beside its dent"),
        (163, 32, blue, "the lens's right half: the left-hand sphere"),
        (156, 32, magenta, "the lens's left half: the right-hand sphere"),
        (174, 32, white, "beyond the lens: one sphere only, so the backdrop"),
        (140, 32, white, "beyond the lens: one sphere only, so the backdrop"),
    ] {
        assert_eq!(px(x, y), want, "{what}, at {x},{y}");
    }
    let other = render(&scene, Overrides::default(), 1, Some(3));
    assert!(reyes_tests::same_bits(img, &other.image), "solids render the same whatever the threads and bucket order");
}

#[test]
fn clipping_planes_clip_the_side_their_normal_points_to_at_micropolygon_resolution() {
    let r = render(&project_scene("tests/scenes/clipping_plane.rib"), Overrides::default(), 2, None);
    let img = &r.image;
    let alpha = |x: u32, y: u32| img.rgba[(y * img.width + x) as usize][3];
    // Kept: camera-space x < 0 (left of the centre) and x + y > 0 (above the diagonal through
    // the centre rising to the left); cx, cy are a pixel centre's offsets from the image centre,
    // in pixels, y up.
    let mut wrong = 0;
    for y in 0..64u32 {
        for x in 0..64u32 {
            let (cx, cy) = (x as f32 + 0.5 - 32.0, 32.0 - (y as f32 + 0.5));
            let kept = cx < 0.0 && cx + cy > 0.0;
            // A pixel the plane does not cross is wholly in or out; those within about a
            // pixel of a plane may be partly covered.
            let near_plane = cx.abs() < 1.5 || (cx + cy).abs() < 2.2;
            if !near_plane && (alpha(x, y) > 0.5) != kept {
                wrong += 1;
            }
        }
    }
    assert_eq!(wrong, 0, "pixels on the wrong side of a clipping plane");
    assert!(alpha(8, 4) == 1.0 && alpha(40, 4) == 0.0 && alpha(8, 60) == 0.0, "the kept and clipped regions");
}
