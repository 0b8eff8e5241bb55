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

/// Renders a one-bucket 48×48 view baking with `glow.sl` (its points: position first), with
/// `attribute` (an `Attribute "cull"` line, or nothing) and `world` after it in the world, and
/// returns the image and the baked cloud (empty when nothing was baked).
fn render_cull(attribute: &str, world: &str) -> (reyes_core::output::FrameImage, reyes_core::pointcloud::PointCloud) {
    let dir = tempfile::tempdir().expect("tempdir");
    let shader = std::fs::read_to_string(reyes_tests::project_scene("tests/scenes/pointcloud/glow.sl")).expect("glow.sl");
    std::fs::write(dir.path().join("glow.sl"), shader).expect("write glow.sl");
    let scene = format!(
        "Format 48 48 1\nPixelSamples 2 2\nOption \"limits\" \"bucketsize\" [48 48] \"gridsize\" [64]\nDisplay \"cull.tif\" \"file\" \"rgba\"\nProjection \"perspective\" \"fov\" [40]\nWorldBegin\n  LightSource \"glow\" 1 \"float bake\" [1]\n  Surface \"matte\"\n  {attribute}\n{world}\nWorldEnd\n"
    );
    let path = dir.path().join("cull.rib");
    std::fs::write(&path, scene).expect("write the scene");
    let (image, written) = render_baking(path.to_str().expect("a UTF-8 path"), dir.path(), 2, None);
    let cloud = match written.first() {
        Some(file) => reyes_core::pointcloud::PointCloud::read(file).expect("the cloud reads back"),
        None => reyes_core::pointcloud::PointCloud { channels: Vec::new(), data: Vec::new() },
    };
    (image, cloud)
}

/// The points of `cloud` (all their floats) whose position passes `keep`.
fn points_where(cloud: &reyes_core::pointcloud::PointCloud, keep: impl Fn([f32; 3]) -> bool) -> Vec<Vec<f32>> {
    (0..cloud.len()).map(|i| cloud.point(i)).filter(|p| keep([p[0], p[1], p[2]])).map(<[f32]>::to_vec).collect()
}

/// An opaque wall at z 4 filling the view; a sphere behind it (z 6 to 10).
const WALL: &str = "  Polygon \"P\" [-2 -2 4  2 -2 4  2 2 4  -2 2 4]\n";
const SPHERE_BEHIND: &str = "  AttributeBegin\n    Translate 0 0 8\n    Sphere 2 -2 2 360\n  AttributeEnd\n";

#[test]
fn a_sphere_hidden_behind_a_wall_bakes_nothing_but_bakes_every_point_with_cull_hidden_0_and_the_image_is_the_same_bits() {
    let behind = |p: [f32; 3]| p[2] > 5.0;
    let (culled_image, culled) = render_cull("", &format!("{WALL}{SPHERE_BEHIND}"));
    let (kept_image, kept) = render_cull("Attribute \"cull\" \"hidden\" 0", &format!("{WALL}{SPHERE_BEHIND}"));
    // (Alone, the sphere's front hides its back half: that is kept too.)
    let (_, alone) = render_cull("Attribute \"cull\" \"hidden\" 0", SPHERE_BEHIND);
    let sphere = points_where(&alone, behind);
    assert!(sphere.len() > 500, "the sphere alone bakes {} points", sphere.len());
    assert!(!points_where(&culled, |p| !behind(p)).is_empty(), "the wall bakes");
    assert_eq!(points_where(&culled, behind).len(), 0, "occlusion culling drops the hidden sphere unshaded");
    assert!(points_where(&kept, behind) == sphere, "with \"hidden\" 0 the hidden sphere bakes the points it bakes unhidden");
    assert_eq!(points_where(&kept, |p| !behind(p)), points_where(&culled, |p| !behind(p)), "the wall's points are the same");
    assert!(same_bits(&culled_image, &kept_image), "the wall still hides the sphere: the same image");
}

/// With `Sides 1`: a square at z 6, left of the centre, wound to face away from the eye, and a
/// sphere right of it facing the eye.
const BACK_FACING: &str = "  Polygon \"P\" [-2 -1 6  -0.2 -1 6  -0.2 1 6  -2 1 6]\n  AttributeBegin\n    Translate 1.2 0 8\n    Sphere 1 -1 1 360\n  AttributeEnd\n";

#[test]
fn a_back_facing_sides_1_square_bakes_nothing_but_bakes_every_point_with_cull_backfacing_0_and_the_image_is_the_same_bits() {
    let square = |p: [f32; 3]| p[0] < 0.0;
    let (culled_image, culled) = render_cull("Sides 1", BACK_FACING);
    let (kept_image, kept) = render_cull("Sides 1\n  Attribute \"cull\" \"backfacing\" 0", BACK_FACING);
    let (two_sided_image, two_sided) = render_cull("Sides 2", BACK_FACING);
    let all = points_where(&two_sided, square);
    assert!(all.len() > 200, "the square bakes {} points two-sided", all.len());
    assert_eq!(points_where(&culled, square).len(), 0, "Sides 1 does not shade the back-facing square");
    assert!(points_where(&kept, square) == all, "with \"backfacing\" 0 it bakes what it bakes two-sided");
    assert!(same_bits(&culled_image, &kept_image), "Sides 1 still does not draw it: the same image");
    let left_alpha = |img: &reyes_core::output::FrameImage| img.rgba.chunks(48).flat_map(|row| &row[..12]).map(|p| p[3]).sum::<f32>();
    assert_eq!(left_alpha(&kept_image), 0.0, "the back face is not drawn");
    assert!(left_alpha(&two_sided_image) > 50.0, "two-sided, the square is drawn");
}
