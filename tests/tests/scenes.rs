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
