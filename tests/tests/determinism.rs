//! Determinism: the same scene gives bit-identical pixels whatever the number of threads and
//! whatever order the ready buckets are processed in.

use reyes_core::scene::Overrides;
use reyes_tests::{project_scene, render, same_bits};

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
