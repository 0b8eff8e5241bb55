//! Programmable shading across crates: the standard shaders compiled from their `.sl` source
//! against their built-in forms, and scenes with their own shaders.

use reyes_core::metrics::compare;
use reyes_core::scene::Overrides;
use reyes_tests::{render, render_in_folder, shared_scenes};
use std::path::Path;

/// Renders `scene` with the standard shaders built in, then compiled from
/// `shared/scenes/aqsis-shaders-standard/`, and returns the RMSE between the two.
fn builtin_against_compiled(scenes: &Path, scene: &str) -> f64 {
    let path = scenes.join(scene);
    let builtin = render(&path, Overrides { builtin_shaders: Some(true), ..Default::default() }, 2, None);
    let compiled = render(&path, Overrides { builtin_shaders: Some(false), shader_dirs: vec![scenes.join("aqsis-shaders-standard")], ..Default::default() }, 2, None);
    // The compiled render must really have run the shaders' source.
    assert!(!compiled.setup.shaders.is_empty(), "{scene}: no shader was compiled");
    compare(&builtin.image, &compiled.image).map(|m| m.rmse).unwrap_or(f64::INFINITY)
}

/// The standard shaders (plastic, matte, metal, the four lights) compiled from their `.sl`
/// source give the built-in shaders' images within RMSE 0.002.
#[test]
#[ignore = "renders full scenes: run in release by .ci/run"]
fn compiled_standard_shaders_match_their_builtin_forms() {
    let Some(scenes) = shared_scenes("compiled_standard_shaders_match_their_builtin_forms") else { return };
    for scene in [
        "aqsis-regression/RIBs/Primitives/simplesphere.rib",
        "aqsis-regression/RIBs/Polygons/poly_test.rib",
        "aqsis-regression/RIBs/Misc/matte.rib",
        "aqsis-regression/RIBs/SolidModeling/csg_test.rib",
        "aqsis-examples/vase.rib",
        "aqsis-regression/RIBs/Camera/0mm.rib",
    ] {
        let rmse = builtin_against_compiled(&scenes, scene);
        eprintln!("{scene}: built-in against compiled RMSE {rmse:.5}");
        assert!(rmse <= 0.002, "{scene}: RMSE {rmse} between the built-in and compiled standard shaders");
    }
}

const CAMERA: &str = "Format 64 64 1\nPixelSamples 2 2\nProjection \"perspective\" \"fov\" 40\nTranslate 0 0 5\nWorldBegin\n";

fn mean_rgb(img: &reyes_core::output::FrameImage) -> [f64; 3] {
    let mut m = [0.0; 3];
    for p in &img.rgba {
        for c in 0..3 {
            m[c] += f64::from(p[c]);
        }
    }
    m.map(|v| v / img.rgba.len() as f64)
}

#[test]
fn a_displacement_shader_moves_the_surface_outwards() {
    let shader = "displacement push(float amount = 0.5;) { P += amount * normalize(N); N = calculatenormal(P); }";
    let plain = format!("{CAMERA}Surface \"constant\"\nSphere 1 -1 1 360\nWorldEnd\n");
    let pushed = format!("{CAMERA}Attribute \"displacementbound\" \"sphere\" [0.6]\nDisplacement \"push\" \"amount\" 0.5\nSurface \"constant\"\nSphere 1 -1 1 360\nWorldEnd\n");
    let (a, _d1) = render_in_folder(&[("scene.rib", &plain), ("push.sl", shader)]);
    let (b, _d2) = render_in_folder(&[("scene.rib", &pushed), ("push.sl", shader)]);
    let (ca, cb) = (reyes_tests::coverage(&a.image), reyes_tests::coverage(&b.image));
    // A sphere of radius 1.5 instead of 1 covers (1.5)² = 2.25 times the pixels (nearly: perspective).
    assert!(cb > ca * 1.9 && cb < ca * 2.6, "coverage {ca} undisplaced, {cb} displaced");
}

#[test]
fn a_compiled_light_lights_a_compiled_surface() {
    let light = "light redlight(float intensity = 1; point from = point \"shader\" (0, 0, 0);) { illuminate(from) { Cl = intensity * color(1, 0, 0) / (L . L); } }";
    let surface = "surface lambert(float Kd = 1;) { normal Nf = faceforward(normalize(N), I); Ci = Os * Cs * Kd * diffuse(Nf); Oi = Os; }";
    let scene = format!("{CAMERA}LightSource \"redlight\" 1 \"intensity\" 16 \"from\" [0 0 -4]\nSurface \"lambert\"\nSphere 1 -1 1 360\nWorldEnd\n");
    let (r, _d) = render_in_folder(&[("scene.rib", &scene), ("redlight.sl", light), ("lambert.sl", surface)]);
    let m = mean_rgb(&r.image);
    assert!(m[0] > 0.05, "lit: mean red {}", m[0]);
    assert_eq!((m[1], m[2]), (0.0, 0.0), "a red light gives no green or blue");
    // The sphere's centre faces the light at distance 3: Cl = 16/9, N·L = 1.
    let centre = r.image.rgba[32 * 64 + 32];
    assert!((centre[0] - 16.0 / 9.0).abs() < 0.05, "centre {centre:?}");
}

#[test]
fn an_atmosphere_shader_fades_distant_surfaces_to_its_background() {
    let fog = "volume myfog(float distance = 1; color background = 0.5;) { float d = 1 - exp(-length(I) / distance); Ci = mix(Ci, background, d); Oi = mix(Oi, color(1), d); }";
    let scene = format!("{CAMERA}Atmosphere \"myfog\" \"distance\" 2\nSurface \"constant\"\nColor [0 0 0]\nSphere 1 -1 1 360\nWorldEnd\n");
    let (r, _d) = render_in_folder(&[("scene.rib", &scene), ("myfog.sl", fog)]);
    let centre = r.image.rgba[32 * 64 + 32];
    // The nearest point is 4 away: 1 - exp(-2) of the way to grey.
    let expected = 0.5 * (1.0 - (-2.0f32).exp());
    assert!((centre[0] - expected).abs() < 0.01, "centre {centre:?}, expected {expected}");
}

#[test]
fn a_shader_that_does_not_compile_is_a_located_error_and_the_surface_falls_back() {
    let broken = "surface broken() {\n  Ci = 1 +;\n}\n";
    let scene = format!("{CAMERA}Surface \"broken\"\nSphere 1 -1 1 360\nWorldEnd\n");
    let (r, _d) = render_in_folder(&[("scene.rib", &scene), ("broken.sl", broken)]);
    let messages: Vec<String> = r.diagnostics.iter().map(ToString::to_string).collect();
    assert!(messages.iter().any(|m| m.contains("broken.sl:2:") && m.contains("scene.rib:")), "{messages:?}");
    assert!(reyes_tests::coverage(&r.image) > 0.1, "the sphere is still drawn (defaultsurface)");
}

/// Equal to within filter rounding.
fn assert_close(got: &[f32], want: &[f32], what: &str) {
    assert!(got.iter().zip(want).all(|(g, w)| (g - w).abs() < 1e-5), "{what}: got {got:?}, want {want:?}");
}

#[test]
fn an_imager_shader_sees_raster_positions_and_coverage() {
    // Red and green carry the pixel's raster position, blue its coverage.
    let imager = "imager where() { Ci = color(xcomp(P) / 64, ycomp(P) / 64, alpha); Oi = 1; }";
    let scene = format!("{CAMERA}Surface \"constant\"\nSphere 1 -1 1 360\nWorldEnd\n");
    let scene = scene.replace("WorldBegin", "Imager \"where\"\nWorldBegin");
    let (r, _d) = render_in_folder(&[("scene.rib", &scene), ("where.sl", imager)]);
    let at = |x: usize, y: usize| r.image.rgba[y * 64 + x];
    assert_eq!(at(10, 20), [10.0 / 64.0, 20.0 / 64.0, 0.0, 1.0], "a background pixel: P is (x, y, 0), coverage 0");
    assert_close(&at(32, 32), &[0.5, 0.5, 1.0, 1.0], "the sphere covers the centre");
}

#[test]
fn an_imager_shader_in_a_crop_window_sees_full_frame_raster_positions() {
    let imager = "imager where() { Ci = color(xcomp(P) / 64, ycomp(P) / 64, 0); Oi = 1; }";
    let scene = format!("{CAMERA}WorldEnd\n").replace("WorldBegin", "CropWindow 0.5 1 0.25 1\nImager \"where\"\nWorldBegin");
    let (r, _d) = render_in_folder(&[("scene.rib", &scene), ("where.sl", imager)]);
    assert_eq!((r.image.width, r.image.height), (32, 48));
    assert_eq!(r.image.rgba[0], [32.0 / 64.0, 16.0 / 64.0, 0.0, 1.0], "the crop's first pixel is raster (32, 16)");
}

#[test]
fn the_background_imager_compiled_from_its_source_matches_the_builtin() {
    let Some(scenes) = shared_scenes("the_background_imager_compiled_from_its_source_matches_the_builtin") else { return };
    let dir = tempfile::tempdir().expect("tempdir");
    let scene = format!("{CAMERA}Surface \"constant\"\nOpacity [0.5 0.5 0.5]\nSphere 1 -1 1 360\nWorldEnd\n")
        .replace("WorldBegin", "Imager \"background\" \"bgcolor\" [0.2 0.4 0.6]\nWorldBegin");
    let path = dir.path().join("scene.rib");
    std::fs::write(&path, scene).expect("write");
    let builtin = render(&path, Overrides { builtin_shaders: Some(true), ..Default::default() }, 2, None);
    let compiled = render(&path, Overrides { builtin_shaders: Some(false), shader_dirs: vec![scenes.join("aqsis-shaders-standard")], ..Default::default() }, 2, None);
    assert!(compiled.setup.imager.is_some(), "background.sl ran as a compiled imager");
    assert!(builtin.setup.imager.is_none() && builtin.setup.background.is_some());
    let rmse = compare(&builtin.image, &compiled.image).map(|m| m.rmse).unwrap_or(f64::INFINITY);
    assert!(rmse < 1e-6, "RMSE {rmse}");
    assert_eq!(compiled.image.rgba[0], [0.2, 0.4, 0.6, 1.0]);
}

/// A surface whose colour is what it read by message passing (red: found, green: the value).
#[test]
fn a_surface_reads_its_lights_and_displacement_parameters_by_message_passing() {
    let light = "light keyed(float intensity = 1; output float key = 0.25;) { illuminate(point \"shader\" (0, 0, -4)) { Cl = intensity; } }";
    let disp = "displacement tagged(output float tag = 0;) { tag = 0.75; }";
    let surface = "surface reader() { float k = 0, t = 0, found = 0; illuminance(P) { found += lightsource(\"key\", k); } float got = displacement(\"tag\", t); Ci = color(found, k, t * got); Oi = 1; }";
    let scene = format!("{CAMERA}LightSource \"keyed\" 1\nDisplacement \"tagged\"\nSurface \"reader\"\nSphere 1 -1 1 360\nWorldEnd\n");
    let (r, _d) = render_in_folder(&[("scene.rib", &scene), ("keyed.sl", light), ("tagged.sl", disp), ("reader.sl", surface)]);
    let centre = r.image.rgba[32 * 64 + 32];
    assert_close(&centre[..3], &[1.0, 0.25, 0.75], "lightsource() found the light's output once, displacement() its tag");
}

/// RSL `option()` and `attribute()` read the scene's user options and attributes (numbers and
/// strings), the object's name, and answer 0 (leaving the variable) for a name never set.
#[test]
fn shaders_read_user_options_and_attributes_and_the_objects_name() {
    let surface = "surface asks() { string pass = \"\", name = \"\"; float id = -1, unset = 0.5;
        float a = option(\"user:pass\", pass); float b = attribute(\"user:id\", id); float c = attribute(\"identifier:name\", name);
        float d = attribute(\"user:nothing\", unset);
        Ci = color(a * (pass == \"bake\" ? 1 : 0.5), b * id / 4, c * (name == \"ball\" ? 1 : 0.5) + d + unset); Oi = 1; }";
    let scene = CAMERA.replace("WorldBegin", "Option \"user\" \"string pass\" \"bake\"\nWorldBegin");
    let scene = format!(
        "{scene}Attribute \"user\" \"float id\" [1]\nAttribute \"user\" \"float id\" [3]\nAttribute \"identifier\" \"name\" \"ball\"\nSurface \"asks\"\nSphere 1 -1 1 360\nWorldEnd\n"
    );
    let (r, _d) = render_in_folder(&[("scene.rib", &scene), ("asks.sl", surface)]);
    let centre = r.image.rgba[32 * 64 + 32];
    assert_close(&centre[..3], &[1.0, 0.75, 1.5], "the pass option, the last id attribute, the name; an unset one left at 0.5");
}

#[test]
fn shaders_read_the_frames_exposure_and_format_with_option() {
    // Exposure 1.5 2 (gain, gamma) and Format 64 64 1: the surface writes what option() answers,
    // scaled into [0, 1]; the pixels then pass through that gain and gamma.
    let surface = "surface asks() { float ex[2]; float fmt[3]; float ok = option(\"Exposure\", ex) * option(\"Format\", fmt);
        Ci = ok * color(ex[0] / 3, ex[1] / 4, fmt[0] / 256); Oi = 1; }";
    let scene = CAMERA.replace("WorldBegin", "Exposure 1.5 2\nWorldBegin");
    let scene = format!("{scene}Surface \"asks\"\nSphere 1 -1 1 360\nWorldEnd\n");
    let (r, _d) = render_in_folder(&[("scene.rib", &scene), ("asks.sl", surface)]);
    let centre = r.image.rgba[32 * 64 + 32];
    let shown = |v: f32| (v * 1.5).powf(1.0 / 2.0);
    assert_close(&centre[..3], &[shown(0.5), shown(0.5), shown(0.25)], "gain 1.5, gamma 2, 64 pixels across");
}

#[test]
fn shaders_read_the_cull_attributes() {
    // "hidden" 0 and "backfacing" left at its default 1: the surface shows what attribute() answers.
    let surface = "surface asks() { float h = -1, b = -1; float ok = attribute(\"cull:hidden\", h) * attribute(\"cull:backfacing\", b);
        Ci = color(ok, h + 0.5, b * 0.25); Oi = 1; }";
    let scene = format!("{CAMERA}Attribute \"cull\" \"hidden\" [0]\nSurface \"asks\"\nSphere 1 -1 1 360\nWorldEnd\n");
    let (r, _d) = render_in_folder(&[("scene.rib", &scene), ("asks.sl", surface)]);
    let centre = r.image.rgba[32 * 64 + 32];
    assert_close(&centre[..3], &[1.0, 0.5, 0.25], "both answered; hidden 0, backfacing 1");
}

#[test]
fn lights_and_the_atmosphere_read_the_surface_parameters_by_message_passing() {
    // The light shines with the surface's Kd; the atmosphere adds the surface's tint in blue.
    let light = "light askkd() { float kd = 0; float ok = surface(\"Kd\", kd); illuminate(point \"shader\" (0, 0, -4)) { Cl = kd * ok; } }";
    let surface = "surface lit(float Kd = 1; output float tint = 0;) { tint = 0.5; color c = 0; illuminance(P) { c += Cl; } Ci = c; Oi = 1; }";
    let volume = "volume addtint() { float t = 0; if (surface(\"tint\", t) != 0) { Ci += color(0, 0, t); } }";
    let scene = format!("{CAMERA}LightSource \"askkd\" 1\nAtmosphere \"addtint\"\nSurface \"lit\" \"Kd\" 0.625\nSphere 1 -1 1 360\nWorldEnd\n");
    let (r, _d) = render_in_folder(&[("scene.rib", &scene), ("askkd.sl", light), ("lit.sl", surface), ("addtint.sl", volume)]);
    let centre = r.image.rgba[32 * 64 + 32];
    assert_close(&centre[..3], &[0.625, 0.625, 1.125], "the light read Kd 0.625; the atmosphere read tint 0.5");
}

/// The imager shaders of the Aqsis regression suite (sky ramps, gradients, film grain, a
/// blue screen, exposure) run on a frame: finite pixels, and the image changes.
#[test]
fn the_suites_imager_shaders_run_and_change_the_image() {
    let Some(scenes) = shared_scenes("the_suites_imager_shaders_run_and_change_the_image") else { return };
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("scene.rib");
    let render_with = |imager: &str| {
        let scene = format!("{CAMERA}Surface \"constant\"\nColor [0.5 0.3 0.2]\nSphere 1 -1 1 360\nWorldEnd\n").replace("WorldBegin", &format!("{imager}\nWorldBegin"));
        std::fs::write(&path, scene).expect("write");
        render(&path, Overrides { shader_dirs: vec![scenes.join("aqsis-regression/shaders")], ..Default::default() }, 2, None)
    };
    let plain = render_with("");
    for name in ["bluescreen", "exposure", "fakesky", "filmgrain", "gradient", "iramp"] {
        let r = render_with(&format!("Imager \"{name}\""));
        assert!(r.setup.imager.is_some(), "{name}: compiled and bound");
        let rmse = compare(&plain.image, &r.image).map(|m| m.rmse).unwrap_or(0.0);
        assert!(rmse > 1e-3, "{name}: the imager changed nothing (RMSE {rmse})");
    }
}

/// As in Aqsis, a light's `Ns` is the normal of the surface's first lighting call: `diffuse(Nf)`
/// gives `Nf`, `ambient()` (no normal) the surface's `N`; the built-in standard shaders light
/// with `Nf`. Aqsis's occlusion light reads it, so a plane whose `N` points away from the camera
/// is still lit from the side it is seen from.
#[test]
fn a_light_sees_the_normal_of_the_first_lighting_call() {
    let light = "light nz() { normal n = normalize(ntransform(\"world\", Ns)); Cl = 0.5 + 0.5 * zcomp(n); }";
    let ambient_first = "surface af() { normal Nf = faceforward(normalize(N), I); color a = ambient(); color d = diffuse(Nf); Ci = a + d; Oi = 1; }";
    let diffuse_first = "surface df() { normal Nf = faceforward(normalize(N), I); color d = diffuse(Nf); color a = ambient(); Ci = a + d; Oi = 1; }";
    // The camera at the origin looks down +z; the plane's N is +z (away from the camera).
    let scene = |surface: &str| {
        format!("Format 8 8 1\nScreenWindow -1 1 -1 1\nWorldBegin\nLightSource \"nz\" 1\nSurface \"{surface}\"\nPolygon \"P\" [-2 -2 5  2 -2 5  2 2 5  -2 2 5]\nWorldEnd\n")
    };
    let centre = |surface: &str| {
        let (r, _d) = render_in_folder(&[("scene.rib", &scene(surface)), ("nz.sl", light), ("af.sl", ambient_first), ("df.sl", diffuse_first)]);
        r.image.rgba[4 * 8 + 4][0]
    };
    assert!((centre("af") - 1.0).abs() < 1e-4, "ambient() first: the surface's N (+z), {}", centre("af"));
    assert!(centre("df").abs() < 1e-4, "diffuse(Nf) first: Nf (-z, towards the camera), {}", centre("df"));
    assert!(centre("matte").abs() < 1e-4, "built-in matte: Nf, {}", centre("matte"));
}
