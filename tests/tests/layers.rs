//! Layered shaders (`ShaderLayer`, `ConnectShaderLayers`) rendered end to end: a lone standard
//! layer draws as its built-in shader, layers share their globals in order, connections carry
//! values to later layers, and bad connections are located warnings that lose nothing else.

use reyes_core::metrics::compare;
use reyes_tests::render_in_folder;

const CAMERA: &str = "Format 64 64 1\nPixelSamples 2 2\nProjection \"perspective\" \"fov\" 40\nTranslate 0 0 5\nWorldBegin\nLightSource \"distantlight\" 1 \"from\" [-1 1 -2] \"to\" [0 0 0]\nLightSource \"ambientlight\" 2 \"intensity\" .1\n";

fn scene(shading: &str) -> String {
    format!("{CAMERA}Color [.9 .6 .3]\n{shading}\nSphere 1 -1 1 360\nWorldEnd\n")
}

/// The pixel at the image's centre (on the sphere).
fn centre(r: &reyes_tests::Rendered) -> [f32; 4] {
    r.image.rgba[32 * 64 + 32]
}

fn messages(r: &reyes_tests::Rendered) -> Vec<String> {
    r.diagnostics.iter().map(ToString::to_string).collect()
}

#[test]
fn a_lone_standard_layer_draws_as_its_builtin_shader() {
    for (name, params) in [
        ("matte", "\"Kd\" .7"),
        ("plastic", "\"Ks\" .8 \"roughness\" .2 \"specularcolor\" [1 .5 .5]"),
        ("metal", "\"roughness\" .3"),
        ("shinymetal", ""),
        ("paintedplastic", ""),
        ("constant", ""),
        ("defaultsurface", ""),
    ] {
        let (plain, _a) = render_in_folder(&[("scene.rib", &scene(&format!("Surface \"{name}\" {params}")))]);
        let (layered, _b) = render_in_folder(&[("scene.rib", &scene(&format!("ShaderLayer \"surface\" \"{name}\" \"only\" {params}")))]);
        assert!(messages(&layered).is_empty(), "{name}: {:?}", messages(&layered));
        // The layer really ran compiled: the frame holds its program.
        assert!(layered.setup.shaders.iter().any(|p| p.name == name), "{name}: no compiled program");
        let rmse = compare(&plain.image, &layered.image).map(|m| m.rmse).unwrap_or(f64::INFINITY);
        assert!(rmse < 0.002, "{name}: RMSE {rmse} between Surface and a lone ShaderLayer");
    }
}

const TEXMAP: &str = "surface texmap(output varying color Cout = 0;) { Cout = color(s, t, 0.25); }";
const TINT: &str = "surface tint(float gain = 1; output varying float done = 0;) { Ci = Ci * gain + color(0, 0, 0.5); Oi = 1; done = 1; }";

#[test]
fn a_connected_output_becomes_a_later_layers_global() {
    let connected = scene(
        "ShaderLayer \"surface\" \"texmap\" \"pattern\"\nShaderLayer \"surface\" \"constant\" \"look\"\nConnectShaderLayers \"surface\" \"pattern\" \"Cout\" \"look\" \"Cs\"",
    );
    let unconnected = scene("ShaderLayer \"surface\" \"texmap\" \"pattern\"\nShaderLayer \"surface\" \"constant\" \"look\"");
    let (a, _a) = render_in_folder(&[("scene.rib", &connected), ("texmap.sl", TEXMAP)]);
    let (b, _b) = render_in_folder(&[("scene.rib", &unconnected), ("texmap.sl", TEXMAP)]);
    assert!(messages(&a).is_empty(), "{:?}", messages(&a));
    // constant draws Cs: the pattern's (s, t, .25) where connected, the Color where not.
    let c = centre(&a);
    assert!((c[2] - 0.25).abs() < 1e-3 && c[0] > 0.0 && c[0] < 1.0 && c[1] > 0.0 && c[1] < 1.0, "connected centre {c:?}");
    let c = centre(&b);
    assert!((c[0] - 0.9).abs() < 1e-3 && (c[1] - 0.6).abs() < 1e-3 && (c[2] - 0.3).abs() < 1e-3, "unconnected centre {c:?}");
}

#[test]
fn layers_run_in_order_on_shared_globals_and_connect_to_parameters() {
    // Layer two starts from layer one's Ci, and its gain comes from layer one's parameter.
    let gain = "surface gainsource(output uniform float g = 0.5;) { Ci = Cs; Oi = Os; }";
    let stacked =
        scene("ShaderLayer \"surface\" \"gainsource\" \"one\" \"g\" 0.5\nShaderLayer \"surface\" \"tint\" \"two\"\nConnectShaderLayers \"surface\" \"one\" \"g\" \"two\" \"gain\"");
    let (r, _d) = render_in_folder(&[("scene.rib", &stacked), ("gainsource.sl", gain), ("tint.sl", TINT)]);
    assert!(messages(&r).is_empty(), "{:?}", messages(&r));
    let c = centre(&r);
    let want = [0.9 * 0.5, 0.6 * 0.5, 0.3 * 0.5 + 0.5];
    for k in 0..3 {
        assert!((c[k] - want[k]).abs() < 1e-3, "centre {c:?}, want {want:?}");
    }
}

#[test]
fn bad_layer_connections_are_located_warnings_and_the_layers_still_draw() {
    let bad = scene(
        "ShaderLayer \"surface\" \"texmap\" \"pattern\"\nShaderLayer \"surface\" \"constant\" \"look\"\nConnectShaderLayers \"surface\" \"look\" \"Ci\" \"pattern\" \"Cout\"\nConnectShaderLayers \"surface\" \"pattern\" \"Cout\" \"nowhere\" \"Cs\"\nConnectShaderLayers \"surface\" \"pattern\" \"nothing\" \"look\" \"Cs\"\nShaderLayer \"imager\" \"texmap\" \"x\"\nShaderLayer \"surface\" \"nosuchshader\" \"y\"",
    );
    let (r, _d) = render_in_folder(&[("scene.rib", &bad), ("texmap.sl", TEXMAP)]);
    let m = messages(&r);
    for (line, what) in [
        (11, "a value can only flow to a later layer"),
        (12, "no layer \"nowhere\""),
        (13, "no parameter or global \"nothing\""),
        (14, "only surface and displacement"),
        (15, "unknown shader \"nosuchshader\""),
    ] {
        assert!(m.iter().any(|x| x.contains(&format!("scene.rib:{line}:")) && x.contains(what)), "no located message for line {line} ({what}): {m:?}");
    }
    // The two good layers still draw constant's Cs.
    let c = centre(&r);
    assert!((c[0] - 0.9).abs() < 1e-3, "centre {c:?}");
}

#[test]
fn a_later_plain_surface_replaces_the_layers() {
    let s = scene(
        "ShaderLayer \"surface\" \"texmap\" \"pattern\"\nShaderLayer \"surface\" \"constant\" \"look\"\nConnectShaderLayers \"surface\" \"pattern\" \"Cout\" \"look\" \"Cs\"\nSurface \"constant\"",
    );
    let (r, _d) = render_in_folder(&[("scene.rib", &s), ("texmap.sl", TEXMAP)]);
    let c = centre(&r);
    assert!((c[0] - 0.9).abs() < 1e-3 && (c[2] - 0.3).abs() < 1e-3, "centre {c:?}");
}

#[test]
fn displacement_layers_add_up_and_take_connected_amounts() {
    // Moves the surface up by `amount` (a direction that does not depend on N, so two moves of
    // 0.25 land exactly where one of 0.5 does).
    let push = "displacement push(float amount = 0; output uniform float next = 0.25;) { P += amount * vector \"shader\" (0, 1, 0); N = calculatenormal(P); }";
    let bound = "Attribute \"displacementbound\" \"sphere\" [0.6]\nSurface \"constant\"\n";
    let none = scene(bound);
    let one = scene(&format!("{bound}Displacement \"push\" \"amount\" 0.5"));
    // 0.25 given, then 0.25 handed from layer a's `next`: 0.5 in all.
    let two = scene(&format!(
        "{bound}ShaderLayer \"displacement\" \"push\" \"a\" \"amount\" 0.25\nShaderLayer \"displacement\" \"push\" \"b\"\nConnectShaderLayers \"displacement\" \"a\" \"next\" \"b\" \"amount\""
    ));
    let (z, _z) = render_in_folder(&[("scene.rib", &none), ("push.sl", push)]);
    let (a, _a) = render_in_folder(&[("scene.rib", &one), ("push.sl", push)]);
    let (b, _b) = render_in_folder(&[("scene.rib", &two), ("push.sl", push)]);
    assert!(messages(&b).is_empty(), "{:?}", messages(&b));
    let rmse = |x: &reyes_tests::Rendered, y: &reyes_tests::Rendered| compare(&x.image, &y.image).map(|m| m.rmse).unwrap_or(f64::INFINITY);
    assert!(rmse(&z, &a) > 0.1, "the displacement moves the sphere: RMSE {}", rmse(&z, &a));
    assert!(rmse(&a, &b) < 1e-3, "one push of 0.5 against two layers of 0.25: RMSE {}", rmse(&a, &b));
}
