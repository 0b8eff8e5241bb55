use super::*;
use crate::camera::Camera;
use crate::shade::Light;
use proptest::prelude::*;

/// A map seen by a camera at the origin looking down +z (world = camera), 90° field of view.
fn map_with(width: u32, height: u32, depth: impl Fn(u32, u32) -> f32) -> ShadowMap {
    let camera = DepthCamera::for_frame(Mat4::IDENTITY, &Camera::perspective(width, height, 90.0));
    let depth = (0..height).flat_map(|y| (0..width).map(move |x| (x, y))).map(|(x, y)| depth(x, y)).collect();
    ShadowMap { width, height, camera, depth, more_views: Vec::new() }
}

fn lookup(map: &ShadowMap, width: f32, samples_per_side: u32, bias: f32) -> ShadowLookup {
    ShadowLookup {
        map: 0,
        to_map_camera: map.camera.world_to_camera,
        to_map_ndc: map.camera.world_to_ndc,
        blur: 0.0,
        width,
        samples_per_side,
        bias,
        camera_to_world: Mat4::IDENTITY,
    }
}

proptest! {
    /// The depth camera's NDC is the camera's own raster position divided by the image size,
    /// for perspective and orthographic cameras, with and without a crop window.
    #[test]
    fn depth_camera_ndc_matches_the_camera_projection(x in -3.0f32..3.0, y in -3.0f32..3.0, z in 0.5f32..50.0, ortho in any::<bool>(), crop in any::<bool>()) {
        let mut camera = Camera::perspective(96, 64, 50.0);
        if ortho {
            camera.projection = ProjectionKind::Orthographic;
        }
        if crop {
            camera.crop = [16, 80, 8, 40];
        }
        let world_to_camera = Mat4::from_translation(Vec3::new(0.5, -1.0, 2.0)) * Mat4::from_rotation_y(0.3);
        let dc = DepthCamera::for_frame(world_to_camera, &camera);
        let p_camera = Vec3::new(x, y, z);
        let p_world = world_to_camera.inverse().transform_point3(p_camera);
        let raster = camera.project(p_camera);
        let [x0, x1, y0, y1] = camera.crop;
        let want = ((raster.x - x0 as f32) / (x1 - x0) as f32, (raster.y - y0 as f32) / (y1 - y0) as f32);
        let h = dc.world_to_ndc * p_world.extend(1.0);
        let got = (h.x / h.w, h.y / h.w);
        let tolerance = 1e-3 * (1.0 + want.0.abs() + want.1.abs());
        prop_assert!((got.0 - want.0).abs() < tolerance && (got.1 - want.1).abs() < tolerance, "got {got:?}, want {want:?}");
        prop_assert!((dc.world_to_camera.transform_point3(p_world).z - z).abs() < 1e-3 * z);
    }
}

#[test]
fn a_point_behind_its_occluder_is_shadowed_and_one_in_front_is_lit() {
    let map = map_with(8, 8, |_, _| 5.0);
    let l = lookup(&map, 1.0, 4, 0.0);
    assert_eq!(map.occlusion(&l, Vec3::new(0.0, 0.0, 6.0)), 1.0);
    assert_eq!(map.occlusion(&l, Vec3::new(0.0, 0.0, 4.0)), 0.0);
    // A bias moves the comparison toward the light.
    assert_eq!(map.occlusion(&lookup(&map, 1.0, 4, 2.0), Vec3::new(0.0, 0.0, 6.0)), 0.0);
}

#[test]
fn points_outside_the_map_or_behind_its_camera_are_lit() {
    let map = map_with(8, 8, |_, _| 1.0);
    let l = lookup(&map, 1.0, 4, 0.0);
    assert_eq!(map.occlusion(&l, Vec3::new(0.0, 0.0, 6.0)), 1.0);
    assert_eq!(map.occlusion(&l, Vec3::new(20.0, 0.0, 6.0)), 0.0, "outside the field of view");
    assert_eq!(map.occlusion(&l, Vec3::new(0.0, 0.0, -6.0)), 0.0, "behind the map's camera");
    assert_eq!(map.occlusion(&l, Vec3::new(f32::NAN, 0.0, 6.0)), 0.0);
    let empty = map_with(8, 8, |_, _| f32::INFINITY);
    assert_eq!(empty.occlusion(&l, Vec3::new(0.0, 0.0, 1e30)), 0.0, "nothing seen: nothing casts");
}

#[test]
fn the_filter_box_gives_the_share_of_an_edge_in_shadow() {
    // Left half of the map occluded at depth 1, right half empty.
    let map = map_with(16, 16, |x, _| if x < 8 { 1.0 } else { f32::INFINITY });
    // On the edge (u = 0.5), a box 4 texels wide straddles it evenly: half the samples shadowed.
    let l = lookup(&map, 4.0, 8, 0.0);
    assert_eq!(map.occlusion(&l, Vec3::new(0.0, 0.0, 3.0)), 0.5);
    // Well inside either half the answer is whole.
    assert_eq!(map.occlusion(&l, Vec3::new(-1.5, 0.0, 3.0)), 1.0);
    assert_eq!(map.occlusion(&l, Vec3::new(1.5, 0.0, 3.0)), 0.0);
    // Blur widens the box by a share of the map: a quarter of the map, centred a sixteenth of
    // the map into the lit half, has a quarter of its samples in shadow.
    let blurred = ShadowLookup { blur: 0.25, width: 0.0, ..l };
    let u = 0.5 + 1.0 / 16.0;
    let x = (2.0 * u - 1.0) * 3.0;
    assert_eq!(map.occlusion(&blurred, Vec3::new(x, 0.0, 3.0)), 0.25);
}

#[test]
fn maps_round_trip_through_openexr_with_their_camera() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("m.shad");
    let mut map = map_with(5, 3, |x, y| (x + 10 * y) as f32 * 0.5);
    map.depth[7] = f32::INFINITY;
    map.camera = DepthCamera::for_frame(Mat4::from_translation(Vec3::new(1.0, 2.0, 3.0)), &Camera::perspective(5, 3, 40.0));
    map.write(&path).unwrap();
    assert_eq!(ShadowMap::read(&path).unwrap(), map);
}

#[test]
fn reading_what_is_not_a_depth_map_names_the_file_and_the_reason() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("missing.z");
    let e = ShadowMap::read(&missing).unwrap_err().to_string();
    assert!(e.starts_with("cannot read ") && e.contains("missing.z"), "{e}");
    let garbage = dir.path().join("garbage.z");
    std::fs::write(&garbage, b"not an image").unwrap();
    assert!(matches!(ShadowMap::read(&garbage), Err(ShadowError::Read { .. })));
    // A colour EXR without the camera attributes.
    let colour = dir.path().join("colour.exr");
    let spec = crate::output::DisplaySpec {
        path: colour.clone(),
        format: crate::output::ImageFormat::ExrFloat,
        mode: crate::output::DisplayMode::Z,
        quantize: crate::output::Quantize::FLOAT,
        tile: 0,
        depth_camera: None,
        append: false,
    };
    let img = crate::output::FrameImage { width: 2, height: 1, rgba: vec![[0.0; 4]; 2], z: vec![1.0, 2.0] };
    crate::output::write_display(&img, &spec).unwrap();
    let e = ShadowMap::read(&colour).unwrap_err().to_string();
    assert!(e.contains("colour.exr is not a depth image") && e.contains("worldToCamera"), "{e}");
}

/// Every file in one folder.
struct InFolder(PathBuf);

impl FilePlaces for InFolder {
    fn written(&self, name: &Path) -> PathBuf {
        self.0.join(name)
    }
    fn candidates(&self, name: &str) -> Vec<PathBuf> {
        vec![self.0.join(name)]
    }
    fn read_dirs(&self) -> Vec<PathBuf> {
        vec![self.0.clone()]
    }
}

fn shadow_light(name: &str) -> Light {
    let params = crate::rib::ParamList(vec![crate::rib::Param { name: "shadowname".into(), decl: None, value: crate::rib::ParamValue::Str(vec![name.into()]) }]);
    let (mut light, _) = Light::from_request("shadowspot", &params, &Mat4::IDENTITY).unwrap();
    if let Some(s) = &mut light.shadow {
        s.origin = "scene.rib:7:1".into();
    }
    light
}

#[test]
fn make_shadow_then_resolve_loads_each_map_once_and_names_what_is_missing() {
    let dir = tempfile::tempdir().unwrap();
    let places = InFolder(dir.path().to_path_buf());
    map_with(4, 4, |_, _| 2.0).write(&dir.path().join("pass.z")).unwrap();
    let loc = crate::rib::SourceLoc { file: "scene.rib".into(), line: 3, col: 1 };
    let jobs = vec![
        MakeShadowJob { picture: "pass.z".into(), texture: "pass.shad".into(), loc: loc.clone() },
        MakeShadowJob { picture: "nowhere.z".into(), texture: "nowhere.shad".into(), loc },
    ];
    let messages = run_make_shadows(&jobs, &places);
    assert_eq!(messages.len(), 1, "{messages:?}");
    assert!(messages[0].starts_with("scene.rib:3:1: warning: MakeShadow: cannot read") && messages[0].contains("nowhere.z"), "{messages:?}");
    assert_eq!(ShadowMap::read(&dir.path().join("pass.shad")).unwrap(), map_with(4, 4, |_, _| 2.0));

    let mut lights = vec![shadow_light("pass.shad"), shadow_light("pass.shad"), shadow_light("nowhere.shad"), shadow_light("")];
    let mut maps = Vec::new();
    let messages = resolve_shadow_maps(&mut lights, &mut maps, &mut Vec::new(), 0.25, &places);
    assert_eq!(maps.len(), 1, "one map, loaded once for both lights");
    let lookups: Vec<Option<(u32, f32, u32)>> = lights.iter().map(|l| l.shadow.as_ref().and_then(|s| s.lookup).map(|k| (k.map, k.bias, k.samples_per_side))).collect();
    assert_eq!(lookups, [Some((0, 0.25, 4)), Some((0, 0.25, 4)), None, None]);
    assert_eq!(messages.len(), 1, "{messages:?}");
    assert!(messages[0].starts_with("scene.rib:7:1: warning: shadow map \"nowhere.shad\" not found"), "{messages:?}");
}

#[test]
fn a_wide_shadow_filter_is_smooth_across_an_edge_instead_of_banding() {
    // Left half occluded: sweep a point across the edge with a box of 24 texels and 4×4
    // samples (6 texels apart). Point sampling steps by 1/4 whenever a column of samples
    // crosses the edge; the bilinear tests change by at most 1/4 × 0.16 per 0.16-texel move.
    let map = map_with(64, 64, |x, _| if x < 32 { 1.0 } else { f32::INFINITY });
    let l = lookup(&map, 1.0, 4, 0.0);
    let at = |u: f32| map.occlusion_over(&l, Vec3::new((2.0 * u - 1.0) * 6.0, 0.0, 6.0), [24.0, 24.0]);
    let mut last = at(0.25);
    assert!((last - 1.0).abs() < 1e-6, "well inside the shadow: {last}");
    for k in 1..=200 {
        let now = at(0.25 + 0.5 * k as f32 / 200.0);
        assert!((now - last).abs() <= 0.05, "step {k}: {last} → {now}");
        last = now;
    }
    assert!(last.abs() < 1e-6, "well outside: {last}");
}

#[test]
fn the_shaded_area_sets_the_shadow_filter_through_width() {
    let map = map_with(64, 64, |_, _| 5.0);
    let l = lookup(&map, 1.0, 4, 0.0);
    // At depth 6 with a 90° camera the map spans 12 units over 64 texels: 0.75 unit is 4 texels.
    let area = map.footprint_texels(&l, Vec3::new(0.0, 0.0, 6.0), [Vec3::new(0.75, 0.0, 0.0), Vec3::new(0.0, 0.375, 0.0)]);
    assert!((area[0] - 4.0).abs() < 1e-3 && (area[1] - 2.0).abs() < 1e-3, "{area:?}");
    // Behind the map's camera there is no area.
    assert_eq!(map.footprint_texels(&l, Vec3::new(0.0, 0.0, -6.0), [Vec3::X, Vec3::Y]), [0.0, 0.0]);
}

#[test]
fn shadow_filter_box_spreads_as_aqsis_gaussian() {
    use crate::shadow::gaussian_matched_box;
    // A sharp lookup still spans the reconstruction filter's 1.58 texels (σ = 0.455 texel).
    let sharp = gaussian_matched_box(0.0, 0.0);
    assert!((sharp - 1.576).abs() < 1e-3, "{sharp}");
    // A wide footprint grows as √(1.3·12/2π) ≈ 1.576 times itself (shadowpos_60's width 60).
    let wide = gaussian_matched_box(60.0, 0.0);
    assert!((wide / 60.0 - 1.576).abs() < 1e-2, "{wide}");
    // A blur alone is a Gaussian of half its width: a box √3 of it, about 1.73 times.
    let blurred = gaussian_matched_box(0.0, 100.0);
    assert!((blurred / 100.0 - 3f32.sqrt()).abs() < 1e-2, "{blurred}");
    // Variances add, so the combined box is narrower than the sum of the two.
    assert!(gaussian_matched_box(60.0, 100.0) < wide + blurred);
    assert_eq!(gaussian_matched_box(f32::INFINITY, 0.0), crate::shadow::MAX_FILTER_TEXELS);
    assert_eq!(gaussian_matched_box(f32::NAN, 0.0), crate::shadow::MAX_FILTER_TEXELS);
}

/// An orthographic view down +z of the window x ∈ [cx − 1, cx + 1], y ∈ [−1, 1], its camera at
/// z = `cz` (world = render camera space), `size`² texels all at `depth`.
fn ortho_view(cx: f32, cz: f32, size: u32, depth: f32) -> ShadowMap {
    let world_to_camera = Mat4::from_translation(Vec3::new(-cx, 0.0, -cz));
    let camera_to_ndc = Mat4::from_cols(Vec4::new(0.5, 0.0, 0.0, 0.0), Vec4::new(0.0, -0.5, 0.0, 0.0), Vec4::new(0.0, 0.0, 1.0, 0.0), Vec4::new(0.5, 0.5, 0.0, 1.0));
    let camera = DepthCamera { world_to_camera, world_to_ndc: camera_to_ndc * world_to_camera };
    ShadowMap { width: size, height: size, camera, depth: vec![depth; (size * size) as usize], more_views: Vec::new() }
}

/// Views in one map, as [`ShadowMap::load`] packs them.
fn many(views: Vec<ShadowMap>) -> ShadowMap {
    let mut views = views.into_iter();
    let mut first = views.next().unwrap();
    first.more_views = views.collect();
    first
}

#[test]
fn a_point_seen_only_by_the_second_view_is_shadowed_by_it_and_one_in_no_view_is_lit() {
    // An occluder at depth 1 in both views: view 0 over x ∈ [-3, -1], view 1 over [1, 3].
    let map = many(vec![ortho_view(-2.0, 0.0, 8, 1.0), ortho_view(2.0, 0.0, 8, 1.0)]);
    let l = lookup(&map, 1.0, 2, 0.0);
    assert_eq!(map.occlusion(&l, Vec3::new(2.0, 0.0, 5.0)), 1.0, "only view 1 sees it, behind the occluder");
    assert_eq!(map.occlusion(&l, Vec3::new(2.0, 0.0, 0.5)), 0.0, "only view 1 sees it, in front");
    assert_eq!(map.occlusion(&l, Vec3::new(-2.0, 0.0, 5.0)), 1.0, "view 0");
    assert_eq!(map.occlusion(&l, Vec3::new(0.0, 0.0, 5.0)), 0.0, "between the views: in no frustum");
    assert_eq!(map.occlusion(&l, Vec3::new(2.0, 0.0, -5.0)), 0.0, "behind every camera");
    // View 0 alone (the one view `shadow()` used before) leaves the first point lit.
    let first_only = ortho_view(-2.0, 0.0, 8, 1.0);
    assert_eq!(first_only.occlusion(&l, Vec3::new(2.0, 0.0, 5.0)), 0.0);
}

#[test]
fn of_views_holding_a_point_the_one_it_lies_deepest_in_answers_as_in_aqsis() {
    // Both see x ∈ [-1, 1]; view 0 (camera at z = 0) saw nothing, view 1 (camera at z = -5)
    // an occluder at depth 7. The point at z = 5 is 5 deep in view 0 and 10 in view 1.
    let p = Vec3::new(0.0, 0.0, 5.0);
    let lit_then_shadowed = many(vec![ortho_view(0.0, 0.0, 8, f32::INFINITY), ortho_view(0.0, -5.0, 8, 7.0)]);
    assert_eq!(lit_then_shadowed.occlusion(&lookup(&lit_then_shadowed, 1.0, 2, 0.0), p), 1.0);
    // The same views in the other order: the same answer, whichever comes first.
    let shadowed_then_lit = many(vec![ortho_view(0.0, -5.0, 8, 7.0), ortho_view(0.0, 0.0, 8, f32::INFINITY)]);
    assert_eq!(shadowed_then_lit.occlusion(&lookup(&shadowed_then_lit, 1.0, 2, 0.0), p), 1.0);
    // The deeper view lit, the shallower shadowed: lit.
    let deeper_lit = many(vec![ortho_view(0.0, 0.0, 8, 1.0), ortho_view(0.0, -5.0, 8, f32::INFINITY)]);
    assert_eq!(deeper_lit.occlusion(&lookup(&deeper_lit, 1.0, 2, 0.0), p), 0.0);
}

#[test]
fn shaders_shadow_calls_choose_among_the_views_of_a_multi_view_file() {
    let dir = tempfile::tempdir().unwrap();
    let views = [ortho_view(-2.0, 0.0, 8, 1.0), ortho_view(2.0, 0.0, 8, 1.0)];
    write_depth_views(&dir.path().join("many.shad"), &views.iter().map(DepthView::of).collect::<Vec<_>>()).unwrap();
    views[0].write(&dir.path().join("one.shad")).unwrap();
    // A file of one view loads as it reads, with no other views.
    let one = ShadowMap::load(&dir.path().join("one.shad")).unwrap();
    assert_eq!(one, ShadowMap::read(&dir.path().join("one.shad")).unwrap());
    assert!(one.more_views.is_empty());
    let (mut maps, mut files) = (Vec::new(), Vec::new());
    let names = ["many.shad".to_string(), "one.shad".to_string()];
    let (lookups, messages) = resolve_program_shadow_maps(&names, &mut maps, &mut files, Mat4::IDENTITY, 0.0, &InFolder(dir.path().to_path_buf()));
    assert!(messages.is_empty(), "{messages:?}");
    assert_eq!(maps[0].more_views.len(), 1);
    let cache = crate::texture::cache::TextureCache::new(1 << 20);
    let occlusion = crate::occlusion::OcclusionMaps::default();
    let point_clouds = crate::pointcloud::PointClouds::default();
    let map_lookups = MapLookups {
        maps: &maps,
        names: &lookups,
        bias: 0.0,
        textures: crate::texture::Textures::new(&cache, &[]),
        occlusion: &occlusion,
        point_clouds: &point_clouds,
        baked: &point_clouds,
        camera_to_world: Mat4::IDENTITY,
    };
    let options = ShadowOptions { blur: 0.0, samples: 4.0, bias: None, width: [1.0, 1.0] };
    let shadow = |name: &str, p: Vec3| crate::shading::exec::Lookups::shadow(&map_lookups, name, p, [Vec3::ZERO; 2], &options);
    assert_eq!(shadow("many.shad", Vec3::new(2.0, 0.0, 5.0)), Some(1.0), "seen by the second view only");
    assert_eq!(shadow("many.shad", Vec3::new(0.0, 0.0, 5.0)), Some(0.0), "in no view");
    assert_eq!(shadow("one.shad", Vec3::new(2.0, 0.0, 5.0)), Some(0.0), "outside the only view");
    assert_eq!(shadow("one.shad", Vec3::new(-2.0, 0.0, 5.0)), Some(1.0));
}

/// One directory of a TIFF shadow map: size, depths, and its Pixar matrices as sixteen floats
/// (`None`: the tag left out).
struct PixarView<'a> {
    width: u32,
    height: u32,
    depth: Vec<f32>,
    to_camera: Option<&'a [f32]>,
    to_screen: Option<&'a [f32]>,
}

/// Writes a TIFF shadow map as PRMan and Aqsis do: one float directory per view, with its
/// texture format.
fn write_pixar_shadow(path: &Path, views: &[PixarView], format: &str) {
    use crate::texture::pixar;
    use tiff::encoder::{TiffEncoder, colortype::Gray32Float};
    use tiff::tags::Tag;
    let mut encoder = TiffEncoder::new(std::io::BufWriter::new(std::fs::File::create(path).unwrap())).unwrap();
    for PixarView { width, height, depth, to_camera, to_screen } in views {
        let mut image = encoder.new_image::<Gray32Float>(*width, *height).unwrap();
        image.encoder().write_tag(Tag::Unknown(pixar::TEXTURE_FORMAT), format).unwrap();
        if let Some(m) = to_camera {
            image.encoder().write_tag(Tag::Unknown(pixar::WORLD_TO_CAMERA), *m).unwrap();
        }
        if let Some(m) = to_screen {
            image.encoder().write_tag(Tag::Unknown(pixar::WORLD_TO_SCREEN), *m).unwrap();
        }
        image.write_data(depth).unwrap();
    }
}

#[test]
fn a_pixar_tiff_shadow_map_loads_with_its_matrices_row_vector_layout_and_screen_window() {
    let dir = tempfile::tempdir().unwrap();
    // Row-vector matrices row by row, as Aqsis's CqMatrix stores them: the translation is
    // elements 12..14. The camera sits at z = -1; the screen is the camera's x, y halved
    // (an orthographic window [-2, 2]²), z kept.
    let to_camera = [1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 1.0];
    let to_screen = [0.5, 0.0, 0.0, 0.0, 0.0, 0.5, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 1.0];
    // Left half of the image: an occluder at depth 3; right half: nothing.
    let depth: Vec<f32> = (0..8).flat_map(|_| (0..8).map(|x| if x < 4 { 3.0 } else { f32::INFINITY })).collect();
    let path = dir.path().join("aqsis.shd");
    let view = |depth: Vec<f32>| PixarView { width: 8, height: 8, depth, to_camera: Some(&to_camera), to_screen: Some(&to_screen) };
    write_pixar_shadow(&path, &[view(depth.clone()), view(vec![0.5; 64])], "Shadow");
    let map = ShadowMap::load(&path).unwrap();
    assert_eq!((map.width, map.height, map.more_views.len()), (8, 8, 1));
    assert_eq!(map.depth, depth);
    assert_eq!(map.camera.world_to_camera.transform_point3(Vec3::ZERO), Vec3::new(0.0, 0.0, 1.0));
    // World (1, 1, 4): screen (0.5, 0.5), so NDC u = 0.75 and v = 0.25 (y down).
    let h = map.camera.world_to_ndc * Vec4::new(1.0, 1.0, 4.0, 1.0);
    assert!(((h.x / h.w) - 0.75).abs() < 1e-6 && ((h.y / h.w) - 0.25).abs() < 1e-6, "{h}");
    assert_eq!(ShadowMap::read(&path).unwrap().more_views.len(), 0, "read gives the first view alone");
    let l = lookup(&map, 1.0, 1, 0.0);
    // Depth 5 behind the left half's occluder; the right half saw nothing; nearer than 3 lit.
    let first = ShadowMap { more_views: Vec::new(), ..map.clone() };
    assert_eq!(first.occlusion(&l, Vec3::new(-1.0, 0.0, 4.0)), 1.0);
    assert_eq!(first.occlusion(&l, Vec3::new(1.0, 0.0, 4.0)), 0.0);
    assert_eq!(first.occlusion(&l, Vec3::new(-1.0, 0.0, 1.0)), 0.0);
}

#[test]
fn malformed_pixar_shadow_tiffs_are_errors_naming_the_file_and_the_tag() {
    let dir = tempfile::tempdir().unwrap();
    let m: [f32; 16] = Mat4::IDENTITY.to_cols_array();
    let short = &m[..15];
    // File, world-to-camera, world-to-screen, texture format, what the error must name.
    type Case<'a> = (&'a str, Option<&'a [f32]>, Option<&'a [f32]>, &'a str, &'a str);
    let cases: [Case; 4] = [
        ("noscreen.shd", Some(&m), None, "Shadow", "MatrixWorldToScreen"),
        ("nocamera.shd", None, Some(&m), "Shadow", "MatrixWorldToCamera"),
        ("short.shd", Some(short), Some(&m), "Shadow", "33306"),
        ("texture.shd", Some(&m), Some(&m), "Plain Texture", "\"Plain Texture\""),
    ];
    for (name, to_camera, to_screen, format, said) in cases {
        let path = dir.path().join(name);
        write_pixar_shadow(&path, &[PixarView { width: 4, height: 4, depth: vec![1.0; 16], to_camera, to_screen }], format);
        let e = ShadowMap::load(&path).unwrap_err();
        assert!(matches!(e, ShadowError::NotDepth { .. }), "{name}: {e}");
        let e = e.to_string();
        assert!(e.contains(name) && e.contains(said), "{name}: {e}");
    }
}
