//! Point clouds from a scene: `tests/scenes/pointcloud/bake.rib` bakes a light's colour with
//! `bake3d`, `lookup.rib` lights the same view by reading it back with `texture3d`.

use reyes_tests::{render_baking, same_bits};
use std::path::Path;

fn render(name: &str, out: &Path, threads: usize, shuffle: Option<u64>) -> (reyes_core::output::FrameImage, Vec<std::path::PathBuf>) {
    render_baking(&format!("tests/scenes/pointcloud/{name}"), out, threads, shuffle)
}

#[test]
fn a_baked_cloud_is_the_same_file_whatever_the_threads_and_bucket_order() {
    let first = tempfile::tempdir().expect("tempdir");
    let (image, written) = render("bake.rib", first.path(), 2, None);
    assert_eq!(written, vec![first.path().join("glow.ptc")]);
    let bytes = std::fs::read(&written[0]).expect("the cloud");
    let cloud = reyes_core::pointcloud::PointCloud::from_bytes(&bytes, &written[0]).expect("reads back");
    assert!(cloud.len() > 1000, "{} points", cloud.len());
    assert_eq!(cloud.channels.iter().map(|c| (c.name.as_str(), c.width)).collect::<Vec<_>>(), [("Cl", 3)]);
    for (threads, shuffle) in [(1, None), (2, Some(3)), (1, Some(11))] {
        let dir = tempfile::tempdir().expect("tempdir");
        let (other, again) = render("bake.rib", dir.path(), threads, shuffle);
        assert!(std::fs::read(&again[0]).expect("the cloud") == bytes, "threads {threads}, shuffle {shuffle:?}: another file");
        assert!(same_bits(&image, &other), "threads {threads}, shuffle {shuffle:?}: another image");
    }
    // Written beside its name and renamed: nothing else is left in the folder.
    let names: Vec<String> = std::fs::read_dir(first.path()).expect("dir").map(|e| e.expect("entry").file_name().to_string_lossy().into_owned()).collect();
    assert_eq!(names, ["glow.ptc"]);
}

#[test]
fn a_cloud_read_back_with_texture3d_lights_the_view_as_the_baking_render_did() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (baked, _) = render("bake.rib", dir.path(), 2, None);
    let (looked_up, written) = render("lookup.rib", dir.path(), 2, None);
    assert!(written.is_empty(), "a lookup bakes nothing");
    // Weighted by coverage: a silhouette pixel of tiny alpha may blend another surface's points.
    let (mut sum, mut weight) = (0.0f64, 0.0f64);
    for (a, b) in baked.rgba.iter().zip(&looked_up.rgba) {
        let w = f64::from(a[3].min(b[3]));
        for k in 0..3 {
            sum += w * f64::from(a[k] - b[k]).powi(2);
        }
        weight += 3.0 * w;
    }
    let rmse = (sum / weight).sqrt();
    assert!(rmse < 0.01, "RMSE {rmse}");
    let lit: f32 = looked_up.rgba.iter().map(|p| p[0] + p[1]).sum();
    assert!(lit > 0.1 * looked_up.rgba.len() as f32, "the lookup lights the scene");
    // The same bits whatever the threads and bucket order.
    let (again, _) = render("lookup.rib", dir.path(), 1, Some(5));
    assert!(same_bits(&looked_up, &again));
}

#[test]
fn a_lookup_of_a_missing_cloud_leaves_the_light_dark_and_renders_on() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (image, _) = render("lookup.rib", dir.path(), 2, None);
    assert!(image.rgba.iter().all(|p| p[0] == 0.0 && p[1] == 0.0 && p[2] == 0.0), "Cl stays 0 where nothing was read");
    // A corrupt file is refused the same way (not a panic).
    std::fs::write(dir.path().join("glow.ptc"), b"REYESPTC\x01\x00\x00\x00garbage").expect("write");
    let (image, _) = render("lookup.rib", dir.path(), 2, None);
    assert!(image.rgba.iter().all(|p| p[0] == 0.0));
}
