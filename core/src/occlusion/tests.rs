use super::*;
use crate::shadow::DepthCamera;
use glam::Vec4;

/// An orthographic view of the window [-2, 2]² from 10 units along `towards` (unit), looking at
/// the origin, `size`² texels all at `depth`.
fn view(towards: Vec3, size: u32, depth: f32) -> ShadowMap {
    let up = if towards.cross(Vec3::Y).length() > 1e-3 { Vec3::Y } else { Vec3::Z };
    let world_to_camera = Mat4::look_at_lh(10.0 * towards, Vec3::ZERO, up);
    // Camera (x, y) in [-2, 2] → NDC (0, 0) top-left to (1, 1) bottom-right.
    let camera_to_ndc = Mat4::from_cols(Vec4::new(0.25, 0.0, 0.0, 0.0), Vec4::new(0.0, -0.25, 0.0, 0.0), Vec4::new(0.0, 0.0, 1.0, 0.0), Vec4::new(0.5, 0.5, 0.0, 1.0));
    ShadowMap {
        width: size,
        height: size,
        camera: DepthCamera { world_to_camera, world_to_ndc: camera_to_ndc * world_to_camera },
        depth: vec![depth; (size * size) as usize],
        more_views: Vec::new(),
    }
}

fn sharp(samples: f32) -> OcclusionOptions {
    OcclusionOptions { samples, blur: [0.0; 2], bias: None }
}

/// The plane z = 0 seen from straight above at distance 10: its own depth is not hidden (the
/// bias keeps it off itself); a box at depth 5 above it hides it wholly.
#[test]
fn a_plane_is_unoccluded_alone_and_occluded_under_a_box() {
    let plane = OcclusionMap::new(vec![view(Vec3::Z, 8, 10.0)], Mat4::IDENTITY);
    assert_eq!(plane.occlusion(Vec3::ZERO, Vec3::Z, &sharp(32.0), 0.01), 0.0);
    let boxed = OcclusionMap::new(vec![view(Vec3::Z, 8, 5.0)], Mat4::IDENTITY);
    assert_eq!(boxed.occlusion(Vec3::ZERO, Vec3::Z, &sharp(32.0), 0.01), 1.0);
}

/// Views weigh by the cosine between the normal and the direction to their camera; views below
/// the tangent plane do not count.
#[test]
fn views_weigh_by_their_cosine_and_those_below_the_surface_do_not_count() {
    let slanted = Vec3::new(3f32.sqrt() / 2.0, 0.0, 0.5); // 60° from the normal: cosine 1/2
    let views = vec![view(Vec3::Z, 8, 5.0), view(slanted, 8, f32::INFINITY), view(Vec3::NEG_Z, 8, 0.0)];
    let map = OcclusionMap::new(views, Mat4::IDENTITY);
    let o = map.occlusion(Vec3::ZERO, Vec3::Z, &sharp(32.0), 0.01);
    assert!((o - 2.0 / 3.0).abs() < 1e-6, "{o}");
    // The normal's length does not matter; the other side sees only the view from below.
    assert!((map.occlusion(Vec3::ZERO, 5.0 * Vec3::Z, &sharp(32.0), 0.01) - o).abs() < 1e-6);
    assert_eq!(map.occlusion(Vec3::ZERO, Vec3::NEG_Z, &sharp(32.0), 0.01), 1.0);
    // No normal, no answer.
    assert_eq!(map.occlusion(Vec3::ZERO, Vec3::ZERO, &sharp(32.0), 0.01), 0.0);
}

/// A `size`² view from +z at depth 10 whose world x < 0 half is nearer (5): looking down -z with
/// y up, the view's x is the world's -x, so that half is columns `size/2..size`.
fn half_nearer(size: u32) -> ShadowMap {
    let mut half = view(Vec3::Z, size, 10.0);
    let size = size as usize;
    for y in 0..size {
        for x in size / 2..size {
            half.depth[y * size + x] = 5.0;
        }
    }
    half
}

/// Blur is the filter box as a share of the map: over the whole map, half of whose texels are
/// nearer, the share is a half (every texel tested once when the samples cover them).
#[test]
fn blur_averages_the_texels_of_its_box() {
    let map = OcclusionMap::new(vec![half_nearer(8)], Mat4::IDENTITY);
    let wide = OcclusionOptions { samples: 64.0, blur: [1.0; 2], bias: None };
    assert_eq!(map.occlusion(Vec3::ZERO, Vec3::Z, &wide, 0.01), 0.5);
    // A small box is tested whole however few the samples.
    let few = OcclusionOptions { samples: 1.0, ..wide };
    assert_eq!(map.occlusion(Vec3::ZERO, Vec3::Z, &few, 0.01), 0.5);
    // A box of more texels than that and than the tests: a fixed pattern, near the same share,
    // the same every call.
    let map = OcclusionMap::new(vec![half_nearer(64)], Mat4::IDENTITY);
    let sparse = OcclusionOptions { samples: 16.0, blur: [1.0; 2], bias: None };
    let o = map.occlusion(Vec3::ZERO, Vec3::Z, &sparse, 0.01);
    assert!((o - 0.5).abs() <= 0.1, "{o}");
    assert_eq!(o, map.occlusion(Vec3::ZERO, Vec3::Z, &sparse, 0.01));
    // Sharp lookups either side of the edge.
    assert_eq!(map.occlusion(Vec3::new(-1.0, 0.0, 0.0), Vec3::Z, &sharp(4.0), 0.01), 1.0);
    assert_eq!(map.occlusion(Vec3::new(1.0, 0.0, 0.0), Vec3::Z, &sharp(4.0), 0.01), 0.0);
}

/// A point the view does not cover is unhidden in it; the bias moves the comparison.
#[test]
fn points_off_the_map_are_unhidden_and_bias_offsets_depth() {
    let map = OcclusionMap::new(vec![view(Vec3::Z, 8, 9.5)], Mat4::IDENTITY);
    assert_eq!(map.occlusion(Vec3::new(3.0, 0.0, 0.0), Vec3::Z, &sharp(16.0), 0.01), 0.0);
    assert_eq!(map.occlusion(Vec3::ZERO, Vec3::Z, &sharp(16.0), 0.01), 1.0);
    assert_eq!(map.occlusion(Vec3::ZERO, Vec3::Z, &sharp(16.0), 1.0), 0.0);
}

/// The render camera's placement: a camera turned half round about y sees the world's +z as
/// its -z, and the lookup follows.
#[test]
fn the_frame_camera_places_the_views() {
    let turned = Mat4::from_rotation_y(std::f32::consts::PI);
    let map = OcclusionMap::new(vec![view(Vec3::Z, 8, 5.0)], turned);
    // World point (0, 0, 0) with world normal +z is camera normal -z.
    assert_eq!(map.occlusion(Vec3::ZERO, Vec3::NEG_Z, &sharp(16.0), 0.01), 1.0);
    assert_eq!(map.occlusion(Vec3::ZERO, Vec3::Z, &sharp(16.0), 0.01), 0.0);
}

/// Views written to one file read back in order with their cameras; one view is a plain map.
#[test]
fn a_file_of_many_views_reads_back_in_order() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("occl.sm");
    let views = [view(Vec3::Z, 4, 1.0), view(Vec3::X, 8, 2.0), view(Vec3::Y, 2, 3.0)];
    crate::shadow::write_depth_views(&path, &views.iter().map(crate::shadow::DepthView::of).collect::<Vec<_>>()).unwrap();
    let back = ShadowMap::read_views(&path).unwrap();
    assert_eq!(back, views);
    // The first view is what a plain shadow-map read gives.
    assert_eq!(ShadowMap::read(&path).unwrap(), views[0]);
    let single = dir.path().join("one.sm");
    views[1].write(&single).unwrap();
    assert_eq!(ShadowMap::read_views(&single).unwrap(), [views[1].clone()]);
}

/// `Display "shadow" "z" "float append" [1]` adds a view; without it the file is replaced; a
/// file that is not a depth map is replaced by the frame's view.
#[test]
fn an_appending_depth_display_adds_a_view() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("occl.sm");
    let camera = view(Vec3::Z, 2, 0.0).camera;
    let spec = |append| crate::output::DisplaySpec {
        path: path.clone(),
        format: crate::output::ImageFormat::DepthMap,
        mode: crate::output::DisplayMode::Z,
        quantize: crate::output::Quantize::FLOAT,
        tile: 0,
        depth_camera: Some(camera),
        append,
    };
    let frame = |z: f32| crate::output::FrameImage { width: 2, height: 1, rgba: vec![[0.0; 4]; 2], z: vec![z, z + 1.0] };
    crate::output::write_display(&frame(1.0), &spec(false)).unwrap();
    crate::output::write_display(&frame(3.0), &spec(true)).unwrap();
    crate::output::write_display(&frame(5.0), &spec(true)).unwrap();
    let depths: Vec<Vec<f32>> = ShadowMap::read_views(&path).unwrap().into_iter().map(|v| v.depth).collect();
    assert_eq!(depths, [vec![1.0, 2.0], vec![3.0, 4.0], vec![5.0, 6.0]]);
    crate::output::write_display(&frame(7.0), &spec(false)).unwrap();
    assert_eq!(ShadowMap::read_views(&path).unwrap().len(), 1);
    std::fs::write(&path, b"not a map").unwrap();
    crate::output::write_display(&frame(9.0), &spec(true)).unwrap();
    let views = ShadowMap::read_views(&path).unwrap();
    assert_eq!(views.len(), 1);
    assert_eq!(views[0].depth, [9.0, 10.0]);
}

/// A missing or unreadable map is an error naming it (the same on every lookup), never a panic.
#[test]
fn missing_and_corrupt_maps_are_errors_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("broken.sm"), b"\x76\x2f\x31\x01 truncated").unwrap();
    let dirs = [dir.path().to_path_buf()];
    let cache = crate::texture::cache::TextureCache::new(1 << 20);
    let textures = crate::texture::Textures::new(&cache, &dirs);
    let maps = OcclusionMaps::default();
    let missing = maps.get("absent.sm", &textures, Mat4::IDENTITY).unwrap_err();
    assert!(missing.contains("\"absent.sm\" not found") && missing.contains("absent.sm"), "{missing}");
    let broken = maps.get("broken.sm", &textures, Mat4::IDENTITY).unwrap_err();
    assert!(broken.contains("broken.sm"), "{broken}");
    assert_eq!(maps.get("broken.sm", &textures, Mat4::IDENTITY).unwrap_err(), broken);
    let good = dir.path().join("good.sm");
    view(Vec3::Z, 2, 1.0).write(&good).unwrap();
    assert_eq!(maps.get("good.sm", &textures, Mat4::IDENTITY).unwrap().view_count(), 1);
}
