//! Arbitrary output variables: Displays whose mode names a shader global or a surface shader's
//! parameter, rendered whole (scene → shading → hider → filter → file) and read back.

use reyes_core::image_read::read_image_linear;
use reyes_core::render::local::{LocalOptions, render_frame};
use reyes_core::rib::Diagnostic;
use reyes_core::scene::{self, LoadOptions};
use std::path::Path;

/// Writes `files` into `dir`, renders every frame of `scene.rib` there (displays named relative
/// to the scene are written beside it) and returns the scene's diagnostics.
fn render_in(dir: &Path, files: &[(&str, &str)]) -> Vec<Diagnostic> {
    for (name, text) in files {
        std::fs::write(dir.join(name), text).expect("write");
    }
    let scene = scene::load(&dir.join("scene.rib"), &LoadOptions::default()).expect("the scene loads");
    for mut frame in scene.frames {
        for d in &mut frame.setup.displays {
            d.path = dir.join(&d.path);
        }
        let r = render_frame(&frame.setup, frame.prims, &LocalOptions { threads: 2, ..LocalOptions::default() }, &|_, _| {}).expect("renders");
        r.assembly.finish(&frame.setup).expect("writes its displays");
    }
    scene.diagnostics
}

/// A written image, as (width, pixels of RGBA in linear float).
fn read(dir: &Path, name: &str) -> (u32, Vec<[f32; 4]>) {
    let img = read_image_linear(&dir.join(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
    (img.width, img.rgba)
}

/// Channels and sample type of a TIFF.
fn tiff_layout(path: &Path) -> (usize, tiff::ColorType) {
    let mut d = tiff::decoder::Decoder::new(std::fs::File::open(path).expect("open")).expect("a TIFF");
    let ty = d.colortype().expect("colour type");
    let channels = match ty {
        tiff::ColorType::Gray(_) => 1,
        tiff::ColorType::RGB(_) => 3,
        tiff::ColorType::RGBA(_) => 4,
        _ => 0,
    };
    (channels, ty)
}

const SPHERE_VIEW: &str = "Format 64 64 1\nPixelSamples 3 3\nProjection \"perspective\" \"fov\" 40\nTranslate 0 0 5\nWorldBegin\n";

/// A bilinear patch filling an orthographic frame exactly: s runs left to right, t top to bottom.
const PATCH_VIEW: &str = "Format 64 64 1\nPixelSamples 3 3\nProjection \"orthographic\"\nScreenWindow -1 1 -1 1\nTranslate 0 0 5\nWorldBegin\n";
const PATCH: &str = "Patch \"bilinear\" \"P\" [-1 1 0  1 1 0  -1 -1 0  1 -1 0]\n";

#[test]
fn an_n_output_of_a_sphere_facing_the_camera_is_the_unit_normal_towards_the_eye_at_its_centre() {
    let dir = tempfile::tempdir().expect("tempdir");
    let rib = format!("Display \"rgba.tif\" \"file\" \"rgba\"\nDisplay \"+n.tif\" \"file\" \"N\"\n{SPHERE_VIEW}Surface \"matte\"\nSphere 1 -1 1 360\nWorldEnd\n");
    render_in(dir.path(), &[("scene.rib", &rib)]);
    assert_eq!(tiff_layout(&dir.path().join("n.tif")), (3, tiff::ColorType::RGB(32)), "a normal is three floats");
    let (w, n) = read(dir.path(), "n.tif");
    let at = |x: usize, y: usize| n[y * w as usize + x];
    // Camera space looks down +z: the surface facing the eye has N = (0, 0, -1).
    let centre = at(32, 32);
    assert!(centre[0].abs() < 0.05 && centre[1].abs() < 0.05 && (centre[2] + 1.0).abs() < 0.01, "centre N {centre:?}");
    // Towards the right limb N turns right (+x), towards the top it turns up (raster y is down,
    // camera y up: -y in the image is +y in camera space).
    // (The sphere is about 17 pixels in radius: 12 pixels off centre N leans by about 0.65.)
    assert!(at(44, 32)[0] > 0.5 && at(20, 32)[0] < -0.5, "{:?} {:?}", at(44, 32), at(20, 32));
    assert!(at(32, 20)[1] > 0.5 && at(32, 44)[1] < -0.5, "{:?} {:?}", at(32, 20), at(32, 44));
    for p in [at(44, 32), at(20, 32), at(32, 20), at(32, 44), centre] {
        let length = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
        assert!((length - 1.0).abs() < 0.01, "inside the silhouette N is unit length: {p:?}");
    }
    // Nothing was hit in the corner: zeros.
    assert_eq!(at(1, 1), [0.0, 0.0, 0.0, 1.0]);
}

#[test]
fn s_and_t_outputs_are_ramps_across_a_patch() {
    let dir = tempfile::tempdir().expect("tempdir");
    let rib = format!("Display \"rgba.tif\" \"file\" \"rgba\"\nDisplay \"+s.tif\" \"file\" \"s\"\nDisplay \"+t.tif\" \"file\" \"t\"\n{PATCH_VIEW}{PATCH}WorldEnd\n");
    render_in(dir.path(), &[("scene.rib", &rib)]);
    assert_eq!(tiff_layout(&dir.path().join("s.tif")), (1, tiff::ColorType::Gray(32)), "a float is one float channel");
    let (w, s) = read(dir.path(), "s.tif");
    let (_, t) = read(dir.path(), "t.tif");
    // Away from the frame's edge (where the filter reaches past the patch) each pixel holds the
    // parameter at its centre.
    for y in (4..60).step_by(7) {
        for x in (4..60).step_by(5) {
            let (ps, pt) = (s[y * w as usize + x][0], t[y * w as usize + x][0]);
            let want = |k: usize| (k as f32 + 0.5) / 64.0;
            assert!((ps - want(x)).abs() < 0.003, "s at ({x}, {y}) is {ps}, want {}", want(x));
            assert!((pt - want(y)).abs() < 0.003, "t at ({x}, {y}) is {pt}, want {}", want(y));
        }
    }
}

/// A surface with two output parameters: a float (declared by `Declare`) and a colour (typed
/// inline by the Display).
const OUTPUTS_SL: &str = "surface outputs(output varying float height = 0; output varying color diff = 0;)\n{\n    height = 2 * s + 0.5;\n    diff = color(s, t, 0.25);\n    Oi = Os;\n    Ci = Os * Cs;\n}\n";

#[test]
fn output_parameters_of_a_compiled_shader_are_written_declared_or_inline_typed() {
    let dir = tempfile::tempdir().expect("tempdir");
    let rib = format!(
        "Declare \"height\" \"varying float\"\nDisplay \"rgba.tif\" \"file\" \"rgba\"\nDisplay \"+height.tif\" \"file\" \"height\"\nDisplay \"+diff.tif\" \"file\" \"color diff\"\nDisplay \"+diff8.tif\" \"file\" \"color diff\" \"quantize\" [0 255 0 255]\n{PATCH_VIEW}Surface \"outputs\"\n{PATCH}WorldEnd\n"
    );
    let diagnostics = render_in(dir.path(), &[("scene.rib", &rib), ("outputs.sl", OUTPUTS_SL)]);
    assert!(diagnostics.iter().all(|d| !d.message.contains("height") && !d.message.contains("diff")), "{diagnostics:?}");
    let (w, height) = read(dir.path(), "height.tif");
    let (_, diff) = read(dir.path(), "diff.tif");
    let (_, diff8) = read(dir.path(), "diff8.tif");
    assert_eq!(tiff_layout(&dir.path().join("diff8.tif")), (3, tiff::ColorType::RGB(8)), "the display's quantize makes 8 bits");
    for (x, y) in [(10usize, 20usize), (32, 32), (50, 7)] {
        let s = (x as f32 + 0.5) / 64.0;
        let t = (y as f32 + 0.5) / 64.0;
        let i = y * w as usize + x;
        assert!((height[i][0] - (2.0 * s + 0.5)).abs() < 0.006, "height at ({x}, {y}) {:?}", height[i]);
        for (got, want) in diff[i][..3].iter().zip([s, t, 0.25]) {
            assert!((got - want).abs() < 0.003, "diff at ({x}, {y}) {:?}", diff[i]);
        }
        for (got, want) in diff8[i][..3].iter().zip([s, t, 0.25]) {
            assert!((got - want).abs() <= 1.0 / 255.0 + 0.003, "8-bit diff at ({x}, {y}) {:?}", diff8[i]);
        }
    }
}

#[test]
fn output_displays_leave_the_colour_image_byte_identical_and_each_gets_its_own_file() {
    let dir = tempfile::tempdir().expect("tempdir");
    let body = format!("{SPHERE_VIEW}Surface \"outputs\"\nColor 1 0.5 0.25\nSphere 1 -1 1 360\nWorldEnd\n");
    let plain = format!("Display \"plain.tif\" \"file\" \"rgba\"\n{body}");
    let with_aovs = format!(
        "Display \"rgba.tif\" \"file\" \"rgba\"\nDisplay \"+cs.tif\" \"file\" \"Cs\"\nDisplay \"+h.exr\" \"exr\" \"float height\"\nDisplay \"+s.png\" \"png\" \"s\" \"quantize\" [0 255 0 255]\nDisplay \"+ci.tif\" \"file\" \"Ci\"\n{body}"
    );
    render_in(dir.path(), &[("scene.rib", &plain), ("outputs.sl", OUTPUTS_SL)]);
    render_in(dir.path(), &[("scene.rib", &with_aovs)]);
    let bytes = |name: &str| std::fs::read(dir.path().join(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
    assert!(bytes("plain.tif") == bytes("rgba.tif"), "output variables must not change the colour image");
    let (w, cs) = read(dir.path(), "cs.tif");
    let (_, ci) = read(dir.path(), "ci.tif");
    let (_, rgba) = read(dir.path(), "rgba.tif");
    let centre = 32 * w as usize + 32;
    assert_eq!(cs[centre], [1.0, 0.5, 0.25, 1.0]);
    // Ci is the colour before quantization: within a level of the 8-bit image.
    for c in 0..3 {
        assert!((ci[centre][c] - rgba[centre][c]).abs() <= 1.0 / 255.0, "Ci {:?} against rgba {:?}", ci[centre], rgba[centre]);
    }
    let h = read_image_linear(&dir.path().join("h.exr")).expect("the EXR reads");
    assert!(h.rgba[centre][0] > 0.5 && h.rgba[centre][0] < 2.5, "height {:?}", h.rgba[centre]);
    assert!(read_image_linear(&dir.path().join("s.png")).is_ok());
}

#[test]
fn an_unknown_variable_is_a_located_warning_and_a_declared_one_no_shader_has_is_zeros() {
    let dir = tempfile::tempdir().expect("tempdir");
    let rib = format!(
        "Display \"rgba.tif\" \"file\" \"rgba\"\nDisplay \"+nosuch.tif\" \"file\" \"nosuch\"\nDisplay \"+absent.tif\" \"file\" \"float absent\"\n{SPHERE_VIEW}Surface \"matte\"\nSphere 1 -1 1 360\nWorldEnd\n"
    );
    let diagnostics = render_in(dir.path(), &[("scene.rib", &rib)]);
    let unknown = diagnostics.iter().find(|d| d.message.contains("\"nosuch\"")).unwrap_or_else(|| panic!("no warning names nosuch: {diagnostics:?}"));
    assert_eq!(unknown.loc.line, 2, "the warning points at the Display: {unknown:?}");
    assert!(!dir.path().join("nosuch.tif").exists(), "an unknown variable makes no display");
    let absent = diagnostics.iter().find(|d| d.message.contains("\"absent\"") && d.message.contains("zeros")).unwrap_or_else(|| panic!("{diagnostics:?}"));
    assert_eq!(absent.loc.line, 3, "the warning points at the Display: {absent:?}");
    let (_, zeros) = read(dir.path(), "absent.tif");
    assert!(zeros.iter().all(|p| p[0] == 0.0));
}

#[test]
fn a_transparent_layer_gives_its_own_values_as_the_nearest_hit() {
    let dir = tempfile::tempdir().expect("tempdir");
    // A half-transparent red patch in front of an opaque blue one: the sample's Cs is the
    // nearest surface's (Aqsis keeps the front layer's values; colour alone is composited).
    let rib = format!(
        "Display \"rgba.tif\" \"file\" \"rgba\"\nDisplay \"+cs.tif\" \"file\" \"Cs\"\n{PATCH_VIEW}Surface \"constant\"\nAttributeBegin\nColor 0 0 1\nTranslate 0 0 1\n{PATCH}AttributeEnd\nAttributeBegin\nColor 1 0 0\nOpacity 0.5 0.5 0.5\n{PATCH}AttributeEnd\nWorldEnd\n"
    );
    render_in(dir.path(), &[("scene.rib", &rib)]);
    let (w, cs) = read(dir.path(), "cs.tif");
    let (_, rgba) = read(dir.path(), "rgba.tif");
    let centre = 32 * w as usize + 32;
    assert_eq!(cs[centre], [1.0, 0.0, 0.0, 1.0]);
    assert!(rgba[centre][2] > 0.4 && rgba[centre][0] > 0.4, "the colour is composited: {:?}", rgba[centre]);
}
