//! Determinism: the same scene gives bit-identical pixels whatever the number of threads and
//! whatever order the ready buckets are processed in.

use reyes_core::render::Readiness;
use reyes_core::render::local::LocalOptions;
use reyes_core::scene::Overrides;
use reyes_tests::{project_scene, render, render_with, same_bits};

#[test]
fn output_is_identical_for_any_thread_count_and_shuffled_bucket_order() {
    let scene = project_scene("tests/scenes/teapot_small.rib");
    let base = render(&scene, Overrides::default(), 1, None);
    assert!(base.setup.effects.transparency && base.setup.effects.matte, "the scene exercises opacity and matte");
    assert!(reyes_tests::coverage(&base.image) > 0.3, "the scene renders something");
    for (threads, shuffle) in [(2, None), (3, None), (1, Some(7)), (2, Some(12345)), (4, Some(99))] {
        let other = render(&scene, Overrides::default(), threads, shuffle);
        assert!(same_bits(&base.image, &other.image), "threads {threads}, shuffle {shuffle:?} changed the pixels");
        assert_eq!(base.stats.micropolygons, other.stats.micropolygons, "dicing must not depend on bucket order");
    }
}

#[test]
fn small_buckets_forward_more_but_dice_the_same() {
    let scene = project_scene("tests/scenes/teapot_small.rib");
    let a = render(&scene, Overrides { bucket_size: Some(8), ..Default::default() }, 2, None);
    let b = render(&scene, Overrides { bucket_size: Some(32), ..Default::default() }, 2, None);
    assert_eq!(a.stats.micropolygons, b.stats.micropolygons, "dice rates depend only on primitive and camera");
    assert!(a.stats.grids_forwarded > b.stats.grids_forwarded);
}

#[test]
fn an_all_opaque_scene_uses_no_optional_effects() {
    let r = render(&project_scene("tests/scenes/opaque_small.rib"), Overrides::default(), 2, None);
    assert!(r.setup.effects.names().is_empty(), "effects in use: {:?}", r.setup.effects.names());
    assert!(!r.setup.hider.transparency);
}

/// The reach rule releases buckets earlier than the seed's rule, but only once nothing more can
/// arrive for them: every bucket must see exactly the work it sees under the seed's rule.
#[test]
fn reach_readiness_gives_the_seed_rule_image_bit_for_bit() {
    for (rel, bucket) in [
        ("tests/scenes/teapot_small.rib", 8),
        ("tests/scenes/teapot_grazing.rib", 16),
        ("tests/scenes/hard/eye_plane_crossing.rib", 8),
        ("tests/scenes/hard/huge_primitive.rib", 8),
        ("examples/quadrics.rib", 16),
    ] {
        let scene = project_scene(rel);
        let overrides = || Overrides { bucket_size: Some(bucket), resolution: Some((96, 72)), ..Default::default() };
        let seed = render_with(&scene, overrides(), &LocalOptions { threads: 1, readiness: Readiness::Seed, ..Default::default() });
        for (threads, shuffle) in [(1, None), (3, Some(5)), (2, Some(77))] {
            let reach = render_with(&scene, overrides(), &LocalOptions { threads, shuffle_seed: shuffle, readiness: Readiness::Reach, ..Default::default() });
            assert!(same_bits(&seed.image, &reach.image), "{rel}: reach rule (threads {threads}, shuffle {shuffle:?}) changed the pixels");
            assert_eq!(seed.stats.grids_forwarded, reach.stats.grids_forwarded, "{rel}: the same grids travel");
        }
    }
}
