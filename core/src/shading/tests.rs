//! Shading-language tests across the pieces: source to program to values on a grid.

use super::ast::ShaderKind;
use super::compile::compile;
use super::exec::{Env, Machine, Topology};
use super::ir::{Global, Program};
use super::parser::parse;
use super::preprocess::NoIncludes;
use std::path::PathBuf;

fn no_messages(_: super::builtins::Builtin, _: &str) -> Option<super::exec::PassedValue> {
    None
}

/// A run's environment for `n` points in a row, with every space the identity and no files.
fn test_env<'a>(n: usize, warnings: &'a mut Vec<String>, lights: Option<&'a mut dyn super::exec::LightSource>) -> Env<'a> {
    let mut env = Env::detached(Topology { row: n, rows: 1, block_rows: 0 }, warnings, &no_messages);
    env.lights = lights;
    env
}

/// Runs surface `src` at one point (its environment as `test_env` makes it, then `configure`d);
/// returns its Ci and the warnings it gave.
fn one_point_ci(src: &str, configure: impl FnOnce(&mut Env<'_>)) -> (glam::Vec3, Vec<String>) {
    let p = program(src);
    let mut m = Machine::default();
    m.prepare(&p, 1);
    let mut warnings = Vec::new();
    let mut env = test_env(1, &mut warnings, None);
    configure(&mut env);
    m.run_init(&p, &mut env).expect("init");
    m.run(&p, &mut env).expect("run");
    let mut ci = [glam::Vec3::ZERO];
    m.get_vec3(p.global(Global::Ci).expect("Ci"), &mut ci);
    (ci[0], warnings)
}

fn shared(dir: &str) -> Option<PathBuf> {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/scenes").join(dir);
    if p.is_dir() {
        return Some(p);
    }
    assert!(std::env::var("REYES_REQUIRE_SHARED").is_err(), "{} is missing and REYES_REQUIRE_SHARED is set", p.display());
    eprintln!("skipping: {} is absent", p.display());
    None
}

pub(super) fn program(src: &str) -> Program {
    let unit = parse("test.sl", src, &NoIncludes).unwrap_or_else(|e| panic!("{e}"));
    compile(&unit, None).unwrap_or_else(|e| panic!("{e}"))
}

/// Runs a surface program over `n` points with the given float globals set per point; returns
/// the machine for inspection.
pub(super) fn run_points(p: &Program, n: usize, set: &[(Global, Vec<f32>)]) -> Machine {
    let mut m = Machine::default();
    m.prepare(p, n);
    for (g, values) in set {
        if let Some(r) = p.global(*g) {
            m.set(r, values);
        }
    }
    let mut warnings = Vec::new();
    let mut env = test_env(n, &mut warnings, None);
    m.run_init(p, &mut env).expect("init");
    m.run(p, &mut env).expect("run");
    m
}

#[test]
fn every_shared_shader_compiles() {
    let mut failures = Vec::new();
    let mut count = 0;
    for dir in ["aqsis-shaders-standard", "aqsis-regression/shaders"] {
        let Some(dir) = shared(dir) else { return };
        let mut files: Vec<PathBuf> = std::fs::read_dir(&dir).expect("dir").filter_map(|e| e.ok().map(|e| e.path())).filter(|p| p.extension().is_some_and(|x| x == "sl")).collect();
        files.sort();
        for f in files {
            count += 1;
            let unit = match super::parser::parse_file(&f, std::slice::from_ref(&dir)) {
                Ok(u) => u,
                Err(e) => {
                    failures.push(format!("parse {e}"));
                    continue;
                }
            };
            // A file of functions only (a library to #include) has nothing to compile alone.
            for shader in &unit.shaders {
                if let Err(e) = compile(&unit, Some(&shader.name)) {
                    failures.push(format!("compile {e}"));
                }
            }
        }
    }
    assert!(failures.is_empty(), "{} of {count} failed:\n{}", failures.len(), failures.join("\n"));
}

#[test]
fn a_surface_writes_ci_from_its_parameters() {
    let p = program("surface s(float Kd = 0.5; color c = color(1, 2, 3);) { Ci = Kd * c; Oi = 1; }");
    assert_eq!(p.kind, ShaderKind::Surface);
    let m = run_points(&p, 2, &[]);
    let mut ci = [glam::Vec3::ZERO; 2];
    m.get_vec3(p.global(Global::Ci).expect("Ci"), &mut ci);
    assert_eq!(ci[1], glam::Vec3::new(0.5, 1.0, 1.5));
}

/// Programs whose control flow diverges between points: the grid executor must give each
/// point what running it alone gives.
const DIVERGENT: &[&str] = &[
    // if/else on a varying condition, nested
    "surface d(float k = 0.5;) { float x = s; if (x > k) { if (t > 0.5) x = x * 2; else x = -x; } else x = x + t; Ci = color(x, t, 0); }",
    // a loop whose trip count varies, with break and continue
    "surface d() { float acc = 0; float i; for (i = 0; i < 10; i += 1) { if (i > s * 10) break; if (mod(i, 2) == 0) continue; acc += i * t; } Ci = acc; }",
    // while with a varying condition and a nested loop with break 2
    "surface d() { float a = 0, b = 0; while (a < s * 5) { a += 1; for (b = 0; b < 3; b += 1) { if (b + a > t * 8) break 2; } } Ci = color(a, b, 0); }",
    // a function returning early under a varying condition, with an output parameter
    "float f(float x; output float y) { y = 1; if (x > 0.3) { y = 2; return x * x; } y = 3; return -x; }\nsurface d() { float y = 0; float r = f(s - t, y); Ci = color(r, y, 0); }",
    // ternaries, uniform branches and array elements indexed per point
    "surface d() { float arr[4] = {1, 2, 3, 4}; float k = floor(s * 3.99); uniform float u = 2; if (u > 1) arr[k] = arr[k] * 10; Ci = color(arr[k], s > t ? 1 : 0, arr[3]); }",
    // continue inside a while, and a function with a loop and return inside it
    "float g(float x) { float i = 0; while (i < 8) { i += 1; if (i * 0.1 > x) return i; } return -1; }\nsurface d() { float n = 0; float c = 0; while (n < 6) { n += 1; if (n < t * 6) continue; c += 1; } Ci = color(c, g(s), 0); }",
];

fn ci_of(p: &Program, s: &[f32], t: &[f32]) -> Vec<glam::Vec3> {
    let m = run_points(p, s.len(), &[(Global::s, s.to_vec()), (Global::t, t.to_vec())]);
    let mut ci = vec![glam::Vec3::ZERO; s.len()];
    m.get_vec3(p.global(Global::Ci).expect("Ci"), &mut ci);
    ci
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig::with_cases(64))]
    #[test]
    fn the_grid_executor_matches_one_point_at_a_time(points in proptest::collection::vec((0.0f32..1.0, 0.0f32..1.0), 1..40)) {
        let s: Vec<f32> = points.iter().map(|p| p.0).collect();
        let t: Vec<f32> = points.iter().map(|p| p.1).collect();
        for src in DIVERGENT {
            let p = program(src);
            let together = ci_of(&p, &s, &t);
            for i in 0..s.len() {
                let alone = ci_of(&p, &s[i..=i], &t[i..=i]);
                proptest::prop_assert_eq!(together[i], alone[0], "{} at point {} (s {}, t {})", src, i, s[i], t[i]);
            }
        }
    }
}

#[test]
fn divergent_programs_give_the_values_worked_out_by_hand() {
    // s = 0.2, 0.9 and t = 0.7, 0.1 through the first program: x = s + t below k; above it
    // with t <= 0.5, x = -s.
    let p = program(DIVERGENT[0]);
    let ci = ci_of(&p, &[0.2, 0.9], &[0.7, 0.1]);
    assert_eq!(ci[0].x, 0.2 + 0.7);
    assert_eq!(ci[1].x, -0.9);
    // The loop: s = 0.35 stops after i = 3 (i > 3.5 at 4); odd i in 0..=3 are 1 and 3.
    let p = program(DIVERGENT[1]);
    let ci = ci_of(&p, &[0.35], &[1.0]);
    assert_eq!(ci[0].x, 4.0);
    // The early return: s - t = 0.5 returns 0.25 with y = 2; -0.5 returns 0.5 with y = 3.
    let p = program(DIVERGENT[3]);
    let ci = ci_of(&p, &[0.6, 0.0], &[0.1, 0.5]);
    assert_eq!((ci[0].x, ci[0].y), (0.25, 2.0));
    assert_eq!((ci[1].x, ci[1].y), (0.5, 3.0));
}

#[test]
fn uniform_values_stay_uniform_until_something_varying_reaches_them() {
    let p = program("surface u(float Kd = 0.5;) { float a = Kd * 2; float b = a + s; Ci = a; Oi = b; }");
    let m = run_points(&p, 4, &[(Global::s, vec![0.0, 1.0, 2.0, 3.0])]);
    let (_, ci_varying) = m.get(p.global(Global::Ci).expect("Ci")).expect("numeric");
    let (_, oi_varying) = m.get(p.global(Global::Oi).expect("Oi")).expect("numeric");
    assert!(!ci_varying, "Kd * 2 is uniform");
    assert!(oi_varying, "a + s varies");
}

#[test]
fn compile_errors_are_located() {
    let cases = [
        ("surface a() { Ci = undefined_thing; }", 1, 20, "undeclared variable"),
        ("surface a() {\n  float x = 1;\n  x = \"text\";\n}", 3, 7, "cannot convert"),
        ("float f(float x) { return f(x); }\nsurface a() { Ci = f(1); }", 1, 27, "recursive"),
        ("surface a() { break; }", 1, 15, "not inside"),
        ("surface a() { gather(\"x\", P, N, 0, 1) { } }", 1, 15, "gather"),
        ("surface a() { Ci = nosuchfunction(1); }", 1, 20, "unknown function"),
    ];
    for (src, line, col, what) in cases {
        let unit = parse("e.sl", src, &NoIncludes).expect("parses");
        let e = compile(&unit, None).expect_err(src);
        assert_eq!((e.line, e.col), (line, col), "{src}: {e}");
        assert!(e.message.contains(what), "{src}: {e}");
        assert!(e.to_string().starts_with("e.sl:"), "{e}");
    }
}

#[test]
fn the_standard_shaders_are_recognised_by_their_text() {
    let Some(dir) = shared("aqsis-shaders-standard") else { return };
    for name in ["ambientlight", "constant", "distantlight", "matte", "metal", "paintedplastic", "plastic", "pointlight", "shinymetal", "spotlight"] {
        let src = std::fs::read_to_string(dir.join(format!("{name}.sl"))).expect("read");
        assert_eq!(super::library::standard_shader(&src), Some(name), "{name}");
        // Layout and comments do not matter; a changed token does.
        let relaid = format!("/* a comment */\n{}\n// another", src.replace("    ", "\t"));
        assert_eq!(super::library::standard_shader(&relaid), Some(name), "{name} relaid");
        let edited = src.replacen("=", "= 0.5 *", 1);
        assert_eq!(super::library::standard_shader(&edited), None, "{name} edited");
    }
}

#[test]
fn functions_calling_each_other_twice_stop_at_the_inlining_limit() {
    let mut src = String::from("float f0(float x) { return x; }\n");
    for k in 1..40 {
        src.push_str(&format!("float f{k}(float x) {{ return f{}(x) + f{}(x); }}\n", k - 1, k - 1));
    }
    src.push_str("surface s() { Ci = f39(1); }\n");
    let unit = parse("blowup.sl", &src, &NoIncludes).expect("parses");
    let e = compile(&unit, None).expect_err("too large");
    assert!(e.message.contains("too large"), "{e}");
}

#[test]
fn an_endless_loop_stops_with_an_error_instead_of_hanging() {
    let p = program("surface s() { float x = 0; while (1) { x += 1; } Ci = x; }");
    let mut m = Machine::default();
    m.prepare(&p, 4);
    let mut warnings = Vec::new();
    let mut env = test_env(4, &mut warnings, None);
    assert!(m.run(&p, &mut env).is_err());
}

#[test]
fn a_string_array_default_keeps_its_strings() {
    let p = program("surface s(string names[2] = {\"a\", \"b\"};) { Ci = 0; }");
    let m = run_points(&p, 1, &[]);
    let reg = p.param("names").expect("param").reg;
    assert_eq!(m.get_strings(reg), Some(vec!["a", "b"]));
}

#[test]
fn a_confined_library_reads_no_shader_or_include_outside_its_folder() {
    use super::library::{Found, ShaderLibrary};
    let outside = tempfile::tempdir().expect("tempdir");
    let job = tempfile::tempdir().expect("tempdir");
    std::fs::write(outside.path().join("secret.h"), "float secret() { return 42; }").expect("write");
    std::fs::write(outside.path().join("far.sl"), "surface far() { Ci = 1; }").expect("write");
    let include = format!("#include \"{}\"\nsurface inc() {{ Ci = secret(); }}", outside.path().join("secret.h").display());
    std::fs::write(job.path().join("inc.sl"), include).expect("write");
    let mut lib = ShaderLibrary::new(job.path());
    lib.confine = Some(job.path().to_path_buf());
    lib.set_searchpath(&outside.path().display().to_string());
    assert_eq!(lib.find("far"), Found::NotFound, "a searchpath outside the job's folder is not read");
    match lib.find("inc") {
        Found::Failed(e) => assert!(e.message.contains("outside the job's folder"), "{e}"),
        other => panic!("{other:?}"),
    }
    // Unconfined (a local render), both are read.
    let mut lib = ShaderLibrary::new(job.path());
    lib.set_searchpath(&outside.path().display().to_string());
    assert!(matches!(lib.find("far"), Found::Program(_)));
    assert!(matches!(lib.find("inc"), Found::Program(_)));
}

#[test]
fn break_in_illuminance_ends_the_loop_over_lights_but_not_the_shader() {
    // Two lights; each point breaks after the first, then still sets Oi after the statement.
    struct TwoLights;
    impl super::exec::LightSource for TwoLights {
        fn evaluate(&mut self, p: &[glam::Vec3], _n: &[glam::Vec3], _surface: &super::exec::ParamValues, cache: &mut super::exec::LightCache) {
            cache.lights = (0..2)
                .map(|k| super::exec::LightSample {
                    ambient: false,
                    category: String::new(),
                    l: vec![glam::Vec3::Z; p.len()],
                    cl: vec![glam::Vec3::splat(k as f32 + 1.0); p.len()],
                    reach: vec![true; p.len()],
                    params: Default::default(),
                })
                .collect();
        }
    }
    let p = program("surface b() { color sum = 0; illuminance(P) { sum += Cl; break; } Ci = sum; Oi = 0.5; }");
    let mut m = Machine::default();
    m.prepare(&p, 3);
    let mut warnings = Vec::new();
    let mut lights = TwoLights;
    let mut env = test_env(3, &mut warnings, Some(&mut lights));
    m.run_init(&p, &mut env).expect("init");
    m.run(&p, &mut env).expect("run");
    let mut ci = [glam::Vec3::ZERO; 3];
    let mut oi = [glam::Vec3::ZERO; 3];
    m.get_vec3(p.global(Global::Ci).expect("Ci"), &mut ci);
    m.get_vec3(p.global(Global::Oi).expect("Oi"), &mut oi);
    assert_eq!(ci[2], glam::Vec3::ONE, "only the first light counted");
    assert_eq!(oi[2], glam::Vec3::splat(0.5), "the shader went on after the statement");
}

#[test]
fn message_passing_outside_illuminance_or_from_volumes_never_run_finds_nothing() {
    // No light is current outside illuminance; interior shaders are never run: 0, and said.
    let (ci, warnings) = one_point_ci("surface m() { float kd = 7; float a = lightsource(\"intensity\", kd); float b = incident(\"x\", kd); Ci = color(a, b, kd); }", |_| {});
    assert_eq!(ci, glam::Vec3::new(0.0, 0.0, 7.0), "not found: 0, and the variable untouched");
    assert!(warnings.iter().any(|w| w.contains("incident(\"x\")") && w.contains("not run")), "{warnings:?}");
}

#[test]
fn an_option_or_attribute_name_this_renderer_does_not_keep_is_said_and_an_unset_user_one_is_not() {
    let (ci, warnings) =
        one_point_ci("surface q() { float v = 7, w = 8; float a = option(\"Shutter\", v); float b = attribute(\"user:tag\", w); Ci = color(a, b, v + w); }", |_| {});
    assert_eq!(ci, glam::Vec3::new(0.0, 0.0, 15.0), "neither found: 0, the variables untouched");
    assert_eq!(warnings, vec!["option(\"Shutter\"): not known to this renderer: returns 0".to_string()]);
}

/// A map whose slopes are (first channel + 1, swidth / 2) everywhere.
struct SlopeMap;

impl super::exec::Lookups for SlopeMap {
    fn shadow(&self, _: &str, _: glam::Vec3, _: [glam::Vec3; 2], _: &crate::shadow::ShadowOptions) -> Option<f32> {
        None
    }
    fn texture(&self, name: &str, _: &crate::texture::LookupOptions, _: &[crate::texture::Footprint], _: usize, _: &mut [f32]) -> Result<(), String> {
        Err(format!("{name}: not a texture here"))
    }
    fn environment(&self, name: &str, _: &crate::texture::LookupOptions, _: &[[glam::Vec3; 3]], _: usize, _: &mut [f32]) -> Result<(), String> {
        Err(format!("{name}: not an environment here"))
    }
    fn texture_info(&self, _: &str) -> Option<crate::texture::TextureInfo> {
        None
    }
    fn texture_slopes(&self, name: &str, options: &crate::texture::LookupOptions, _: &[crate::texture::Footprint], out: &mut [[f32; 2]]) -> Result<(), String> {
        if name != "ramp.tx" {
            return Err(format!("texture \"{name}\" not found"));
        }
        out.fill([options.first as f32 + 1.0, options.swidth * 0.5]);
        Ok(())
    }
}

fn bump_result(src: &str) -> (glam::Vec3, Vec<String>) {
    one_point_ci(src, |env| env.lookups = &SlopeMap)
}

#[test]
fn bump_tilts_the_normal_away_from_where_the_map_rises_whatever_the_orientation() {
    // Channel 1 gives Fs = 2; width 2 gives Ft = 1. With dPds = x, dPdt = y and |N| = 2:
    // ΔN = |N| (Fs (n × y) − Ft (n × x)) = 2 (−2x − y) for n = +z, and the same for n = −z
    // (the orientation sign undoes the flipped cross products).
    for normal in ["normal(0, 0, 2)", "normal(0, 0, -2)"] {
        let src = format!("surface b() {{ point d = bump(\"ramp.tx\"[1], {normal}, vector(1, 0, 0), vector(0, 1, 0), \"width\", 2); Ci = color(xcomp(d), ycomp(d), zcomp(d)); }}");
        let (d, warnings) = bump_result(&src);
        assert_eq!(d, glam::Vec3::new(-4.0, -2.0, 0.0), "{normal}");
        assert!(warnings.is_empty(), "{warnings:?}");
    }
    // Longer tangents: the same slope per unit s tilts less per unit of surface.
    let (d, _) = bump_result("surface b() { point d = bump(\"ramp.tx\", normal(0, 0, 1), vector(4, 0, 0), vector(0, 2, 0)); Ci = color(xcomp(d), ycomp(d), zcomp(d)); }");
    // Fs = 1, Ft = 0.5: (1 (z × 2y) − 0.5 (z × 4x)) / 8 = (−2x − 2y) / 8.
    assert_eq!(d, glam::Vec3::new(-0.25, -0.25, 0.0));
}

#[test]
fn bump_of_a_missing_map_gives_no_change_and_a_warning_naming_it() {
    let (d, warnings) = bump_result("surface b() { point d = bump(\"gone.tx\", N, dPdu, dPdv); Ci = color(xcomp(d), ycomp(d), zcomp(d)); }");
    assert_eq!(d, glam::Vec3::ZERO);
    assert!(warnings.iter().any(|w| w.contains("gone.tx")), "{warnings:?}");
}

#[test]
fn bump_without_its_normal_and_tangents_is_a_located_compile_error() {
    let unit = parse("b.sl", "surface b() { point d = bump(\"x.tx\"); }", &NoIncludes).expect("parses");
    let e = compile(&unit, None).expect_err("bump needs N, dPds, dPdt");
    assert_eq!((e.line, e.col), (1, 25), "{e}");
    assert!(e.message.contains("bump"), "{e}");
}

#[test]
fn light_shaders_read_the_surface_normal_as_ns_and_surfaces_do_not() {
    let light = parse("l.sl", "light l() { normal n = normalize(Ns); Cl = color(xcomp(n), ycomp(n), zcomp(n)); L = Ns; }", &NoIncludes).expect("parses");
    let program = compile(&light, None).expect("Ns is the surface normal in a light shader");
    assert!(program.global(Global::N).is_some(), "Ns reads the N global");
    let surface = parse("s.sl", "surface s() { Ci = color(xcomp(Ns), 0, 0); }", &NoIncludes).expect("parses");
    let e = compile(&surface, None).expect_err("no Ns in a surface shader");
    assert!(e.message.contains("undeclared variable \"Ns\""), "{e}");
}
