//! Shading against hand-computed values: one-vertex grids with known N, I and lights.

use super::eval::smoothstep;
use super::*;
use crate::rib::{Class, Decl, Param, ParamValue, Type};
use proptest::prelude::*;

fn decl(ty: Type) -> Option<Decl> {
    Some(Decl { class: Class::Uniform, ty, array: 1 })
}

fn float_param(name: &str, v: f32) -> Param {
    Param { name: name.into(), decl: decl(Type::Float), value: ParamValue::Float(vec![v]) }
}

fn triple_param(name: &str, ty: Type, v: [f32; 3]) -> Param {
    Param { name: name.into(), decl: decl(ty), value: ParamValue::Float(v.to_vec()) }
}

fn params(list: Vec<Param>) -> ParamList {
    ParamList(list)
}

/// A one-vertex grid at `p` whose shading and geometric normals are `n`.
fn vertex(p: Vec3, n: Vec3, cs: Vec3, os: Vec3) -> Grid {
    let mut g = Grid::default();
    g.reset(0, 0);
    g.p[0] = p;
    g.n[0] = n;
    g.ng[0] = n;
    g.cs[0] = cs;
    g.os[0] = os;
    g
}

fn light(name: &str, list: Vec<Param>) -> Light {
    let (light, warning) = Light::from_request(name, &params(list), &Mat4::IDENTITY).expect("known light");
    assert_eq!(warning, None, "{name}");
    light
}

fn ambient(intensity: f32) -> Light {
    light("ambientlight", vec![float_param("intensity", intensity)])
}

fn point_light(from: [f32; 3], intensity: f32) -> Light {
    light("pointlight", vec![triple_param("from", Type::Point, from), float_param("intensity", intensity)])
}

fn surface(name: &str, list: Vec<Param>) -> SurfaceShader {
    let (s, warning) = SurfaceShader::from_request(name, &params(list));
    assert_eq!(warning, None);
    s
}

fn assert_close(actual: Vec3, expected: Vec3) {
    assert!((actual - expected).abs().max_element() < 1e-5, "got {actual:?}, expected {expected:?}");
}

fn shade_one(g: &mut Grid, s: &SurfaceShader, lights: &[&Light]) -> Vec3 {
    shade_grid(g, s, lights, &[], false);
    g.ci[0]
}

#[test]
fn surface_defaults_follow_rispec() {
    let plastic = surface("plastic", vec![]);
    assert_eq!((plastic.ka, plastic.kd, plastic.ks, plastic.roughness), (1.0, 0.5, 0.5, 0.1));
    assert_eq!(plastic.specular_color, [1.0; 3]);
    let matte = surface("matte", vec![]);
    assert_eq!((matte.kind, matte.ka, matte.kd), (SurfaceKind::Matte, 1.0, 1.0));
    let metal = surface("metal", vec![]);
    assert_eq!((metal.ka, metal.ks, metal.roughness), (1.0, 1.0, 0.1));
    let shiny = surface("shinymetal", vec![]);
    assert_eq!((shiny.kind, shiny.ka, shiny.ks, shiny.kr), (SurfaceKind::ShinyMetal, 1.0, 1.0, 1.0));
    assert_eq!(surface("paintedplastic", vec![]).kd, 0.5);
}

#[test]
fn surface_parameters_override_defaults() {
    let s = surface("plastic", vec![float_param("Kd", 0.8), float_param("roughness", 0.25), triple_param("specularcolor", Type::Color, [1.0, 0.5, 0.0])]);
    assert_eq!((s.kd, s.roughness, s.specular_color), (0.8, 0.25, [1.0, 0.5, 0.0]));
    // Integers are accepted for floats.
    let p = params(vec![Param { name: "Ka".into(), decl: decl(Type::Integer), value: ParamValue::Int(vec![2]) }]);
    assert_eq!(SurfaceShader::from_request("matte", &p).0.ka, 2.0);
}

#[test]
fn wrongly_typed_and_unknown_parameters_are_ignored_with_a_warning() {
    let p = params(vec![
        Param { name: "Kd".into(), decl: decl(Type::String), value: ParamValue::Str(vec!["x".into()]) },
        triple_param("specularcolor", Type::Point, [0.0; 3]),
        float_param("bogus", 1.0),
        float_param("Ks", 0.7),
    ]);
    let (s, warning) = SurfaceShader::from_request("plastic", &p);
    assert_eq!((s.kd, s.ks, s.specular_color), (0.5, 0.7, [1.0; 3]));
    let warning = warning.expect("warned");
    assert!(warning.contains("\"Kd\"") && warning.contains("\"specularcolor\"") && warning.contains("\"bogus\""), "{warning}");
    // A parameter another shader declares is unknown to matte.
    let (_, warning) = SurfaceShader::from_request("matte", &params(vec![float_param("Ks", 1.0)]));
    assert!(warning.expect("warned").contains("\"Ks\""));
}

#[test]
fn unknown_surface_falls_back_to_defaultsurface_with_warning() {
    let (s, warning) = SurfaceShader::from_request("wood", &params(vec![float_param("Kd", 1.0)]));
    assert_eq!(s.kind, SurfaceKind::DefaultSurface);
    assert!(warning.expect("warned").contains("wood"));
}

#[test]
fn unknown_light_is_an_error() {
    assert!(Light::from_request("arealight", &ParamList::default(), &Mat4::IDENTITY).is_err());
}

#[test]
fn light_parameters_it_does_not_declare_or_mistypes_are_named_in_the_warning() {
    let list = vec![float_param("intensity", 2.0), float_param("Kd", 0.5), float_param("lightcolor", 1.0)];
    let (light, warning) = Light::from_request("pointlight", &params(list), &Mat4::IDENTITY).expect("pointlight");
    assert_eq!((light.intensity, light.color), (2.0, [1.0; 3]));
    let warning = warning.expect("warned");
    assert!(warning.contains("unknown parameter \"Kd\""), "{warning}");
    assert!(warning.contains("\"lightcolor\" must be a color"), "{warning}");
    assert!(!warning.contains("intensity"), "{warning}");
}

#[test]
fn light_defaults_follow_rispec() {
    let spot = light("spotlight", vec![]);
    assert_eq!((spot.kind, spot.intensity, spot.color), (LightKind::Spot, 1.0, [1.0; 3]));
    assert_eq!((spot.from, spot.to), ([0.0; 3], [0.0, 0.0, 1.0]));
    assert!((spot.cone_angle - 30f32.to_radians()).abs() < 1e-7);
    assert!((spot.cone_delta_angle - 5f32.to_radians()).abs() < 1e-7);
    assert_eq!(spot.beam_distribution, 2.0);
    let distant = light("distantlight", vec![]);
    assert_eq!((distant.from, distant.to), ([0.0; 3], [0.0, 0.0, 1.0]));
}

#[test]
fn light_points_are_transformed_from_shader_to_camera_space() {
    let m = Mat4::from_translation(Vec3::new(1.0, 2.0, 3.0)) * Mat4::from_scale(Vec3::splat(2.0));
    let l = Light::from_request("spotlight", &params(vec![triple_param("to", Type::Point, [0.0, 1.0, 0.0])]), &m).expect("spotlight").0;
    assert_eq!(l.from, [1.0, 2.0, 3.0]);
    assert_eq!(l.to, [1.0, 4.0, 3.0]);
}

#[test]
fn constant_is_os_times_cs() {
    let mut g = vertex(Vec3::new(0.0, 0.0, 5.0), Vec3::Z, Vec3::new(0.2, 0.4, 0.8), Vec3::splat(0.5));
    let ci = shade_one(&mut g, &surface("constant", vec![]), &[&ambient(3.0)]);
    assert_close(ci, Vec3::new(0.1, 0.2, 0.4));
    assert_eq!(g.oi[0], Vec3::splat(0.5));
}

#[test]
fn defaultsurface_falls_off_with_the_squared_cosine_between_n_and_i() {
    // Facing the camera: .2 + .8 * 1².
    let mut g = vertex(Vec3::new(0.0, 0.0, 2.0), -Vec3::Z, Vec3::new(1.0, 0.5, 0.25), Vec3::ONE);
    assert_close(shade_one(&mut g, &SurfaceShader::default(), &[]), Vec3::new(1.0, 0.5, 0.25));
    // Normal at 60° to I, facing away (the square takes both sides): .2 + .8 * .5² = .4, times Os.
    let n = Vec3::new(60f32.to_radians().sin(), 0.0, 60f32.to_radians().cos());
    let mut g = vertex(Vec3::new(0.0, 0.0, 2.0), n * 3.0, Vec3::ONE, Vec3::splat(0.5));
    assert_close(shade_one(&mut g, &SurfaceShader::default(), &[]), Vec3::splat(0.2));
    // Facing toward the camera at 60°: the same.
    let mut g = vertex(Vec3::new(0.0, 0.0, 2.0), -n, Vec3::ONE, Vec3::ONE);
    assert_close(shade_one(&mut g, &SurfaceShader::default(), &[]), Vec3::splat(0.4));
    // Edge-on: Ka alone.
    let mut g = vertex(Vec3::new(0.0, 0.0, 2.0), Vec3::X, Vec3::ONE, Vec3::ONE);
    assert_close(shade_one(&mut g, &SurfaceShader::default(), &[]), Vec3::splat(0.2));
}

#[test]
fn matte_sums_ambient_and_lambert() {
    // Distant light along +z onto a surface facing the camera: cos = 1.
    let mut g = vertex(Vec3::new(0.0, 0.0, 5.0), -Vec3::Z, Vec3::new(0.5, 1.0, 0.25), Vec3::ONE);
    let distant = light("distantlight", vec![]);
    let ci = shade_one(&mut g, &surface("matte", vec![]), &[&ambient(0.2), &distant]);
    assert_close(ci, Vec3::new(0.6, 1.2, 0.3));
    // Tilted light: to = (0, -1, 1) relative to from: cos 45°.
    let tilted = light("distantlight", vec![triple_param("to", Type::Point, [0.0, -1.0, 1.0])]);
    let ci = shade_one(&mut g, &surface("matte", vec![float_param("Kd", 2.0)]), &[&tilted]);
    assert_close(ci, Vec3::new(0.5, 1.0, 0.25) * 2.0 * std::f32::consts::FRAC_1_SQRT_2);
}

#[test]
fn plastic_matches_hand_computed_blinn() {
    // P = (0,0,4), N toward the camera; point light at (0,4,1): L = (0,4,-3), |L| = 5, so with
    // intensity 25, Cl = 1; N·L = .6; H = normalize((0,.8,-.6) + (0,0,-1)), N·H = 2/√5;
    // roughness 4 → PRMan's exponent 8/4 = 2 → (N·H)² = .8.
    // Ci = Os * (Cs * Kd * .6 + specularcolor * Ks * .8) = Cs * .3 + .4.
    let mut g = vertex(Vec3::new(0.0, 0.0, 4.0), -Vec3::Z, Vec3::new(1.0, 0.5, 0.0), Vec3::ONE);
    let s = surface("plastic", vec![float_param("roughness", 4.0)]);
    let l = point_light([0.0, 4.0, 1.0], 25.0);
    assert_close(shade_one(&mut g, &s, &[&l]), Vec3::new(0.7, 0.55, 0.4));
    // Opacity scales Ci and passes through as Oi.
    g.os[0] = Vec3::splat(0.5);
    assert_close(shade_one(&mut g, &s, &[&l]), Vec3::new(0.35, 0.275, 0.2));
    assert_eq!(g.oi[0], Vec3::splat(0.5));
    // RISpec's literal convention: exponent 1/4 → .8^(1/8).
    g.os[0] = Vec3::ONE;
    let rispec = ShadeOptions { specular: SpecularConvention::RiSpec };
    shade_grid_with(&mut g, &s, &[&l], &[], false, &rispec);
    assert_close(g.ci[0], Vec3::new(0.3, 0.15, 0.0) + Vec3::splat(0.5 * 0.8f32.powf(0.125)));
    // The same highlight under RISpec needs roughness 4/8 = .5 (exponent 2 again).
    let half = surface("plastic", vec![float_param("roughness", 0.5)]);
    shade_grid_with(&mut g, &half, &[&l], &[], false, &rispec);
    assert_close(g.ci[0], Vec3::new(0.7, 0.55, 0.4));
}

#[test]
fn default_specular_convention_is_prman_one_over_roughness_over_eight() {
    assert_eq!(SpecularConvention::default(), SpecularConvention::PrMan);
    assert_eq!(ShadeOptions::default().specular, SpecularConvention::PrMan);
    // RISpec's default roughness .1: exponent 80 (Aqsis's 1/(.1/8)), not RISpec's 10.
    for r in [0.1f32, 0.3, 0.05, 1e-4, 2.0] {
        assert_eq!(SpecularConvention::PrMan.exponent(r), 1.0 / (r / 8.0), "roughness {r}");
        assert_eq!(SpecularConvention::RiSpec.exponent(r), 1.0 / r, "roughness {r}");
    }
    assert_eq!(SpecularConvention::PrMan.exponent(0.1), 80.0);
    // Names as in Option "reyes" "specularconvention".
    for c in [SpecularConvention::PrMan, SpecularConvention::RiSpec] {
        assert_eq!(SpecularConvention::from_name(c.name()), Some(c));
    }
    assert_eq!(SpecularConvention::from_name("Aqsis"), Some(SpecularConvention::PrMan));
    assert_eq!(SpecularConvention::from_name("phong"), None);
}

#[test]
fn default_roughness_highlight_is_n_dot_h_to_the_80th() {
    // RISpec's default roughness .1 under the default convention: the exponent 80 takes the
    // repeated-multiplication path and agrees with the exact power.
    let mut g = vertex(Vec3::new(0.0, 0.0, 4.0), -Vec3::Z, Vec3::ONE, Vec3::ONE);
    let s = surface("metal", vec![float_param("Ka", 0.0)]);
    let l = point_light([0.0, 4.0, 1.0], 25.0);
    let expected = (2.0 / 5f64.sqrt()).powi(80) as f32;
    let ci = shade_one(&mut g, &s, &[&l]);
    assert!((ci.x - expected).abs() <= expected * 1e-5, "{ci:?} vs {expected}");
}

#[test]
fn non_integral_specular_exponent_uses_the_exact_power() {
    // As in the plastic test, N·H = 2/√5; roughness 3 → exponent 8/3 (not an integer).
    let mut g = vertex(Vec3::new(0.0, 0.0, 4.0), -Vec3::Z, Vec3::ONE, Vec3::ONE);
    let s = surface("metal", vec![float_param("Ka", 0.0), float_param("roughness", 3.0)]);
    let l = point_light([0.0, 4.0, 1.0], 25.0);
    let expected = (2.0 / 5f64.sqrt()).powf(8.0 / 3.0) as f32;
    assert_close(shade_one(&mut g, &s, &[&l]), Vec3::splat(expected));
}

#[test]
fn plastic_specularcolor_tints_only_the_highlight() {
    let mut g = vertex(Vec3::new(0.0, 0.0, 4.0), -Vec3::Z, Vec3::new(1.0, 0.5, 0.0), Vec3::ONE);
    let s = surface("plastic", vec![float_param("roughness", 4.0), triple_param("specularcolor", Type::Color, [1.0, 0.0, 0.5])]);
    let l = point_light([0.0, 4.0, 1.0], 25.0);
    assert_close(shade_one(&mut g, &s, &[&l]), Vec3::new(0.3 + 0.4, 0.15, 0.2));
}

#[test]
fn metal_is_cs_times_ambient_and_specular() {
    // Same geometry as the plastic test: spec = .8; Ci = Cs * (Ka*.5 + Ks*.8).
    let mut g = vertex(Vec3::new(0.0, 0.0, 4.0), -Vec3::Z, Vec3::new(1.0, 0.5, 0.0), Vec3::ONE);
    let s = surface("metal", vec![float_param("roughness", 4.0)]);
    let l = point_light([0.0, 4.0, 1.0], 25.0);
    assert_close(shade_one(&mut g, &s, &[&l, &ambient(0.5)]), Vec3::new(1.3, 0.65, 0.0));
    // shinymetal without an environment map shades as metal.
    let shiny = surface("shinymetal", vec![float_param("roughness", 4.0)]);
    assert_close(shade_one(&mut g, &shiny, &[&l, &ambient(0.5)]), Vec3::new(1.3, 0.65, 0.0));
}

#[test]
fn specular_at_mirror_direction_is_cl() {
    // Light straight behind the camera: H = V = N, so N·H = 1 whatever the roughness.
    let mut g = vertex(Vec3::new(0.0, 0.0, 3.0), -Vec3::Z, Vec3::ONE, Vec3::ONE);
    let s = surface("metal", vec![float_param("Ka", 0.0), float_param("roughness", 0.01)]);
    let l = point_light([0.0, 0.0, 0.0], 9.0);
    assert_close(shade_one(&mut g, &s, &[&l]), Vec3::ONE);
}

#[test]
fn light_behind_the_surface_contributes_nothing() {
    let mut g = vertex(Vec3::new(0.0, 0.0, 4.0), -Vec3::Z, Vec3::ONE, Vec3::ONE);
    let behind = point_light([0.0, 0.0, 10.0], 100.0);
    assert_close(shade_one(&mut g, &surface("plastic", vec![]), &[&behind]), Vec3::ZERO);
    // A distant light shining from behind.
    let from_behind = light("distantlight", vec![triple_param("to", Type::Point, [0.0, 0.0, -1.0])]);
    assert_close(shade_one(&mut g, &surface("matte", vec![]), &[&from_behind]), Vec3::ZERO);
}

#[test]
fn faceforward_flips_normals_facing_away_from_the_viewer() {
    // The normal points away from the camera; after faceforward it faces the light at the eye.
    let mut g = vertex(Vec3::new(0.0, 0.0, 2.0), Vec3::Z * 5.0, Vec3::ONE, Vec3::ONE);
    let l = point_light([0.0, 0.0, 0.0], 4.0);
    assert_close(shade_one(&mut g, &surface("matte", vec![]), &[&l]), Vec3::ONE);
}

#[test]
fn orthographic_view_vector_is_plus_z() {
    // Off-axis point: with perspective I is P, with orthographic I is (0,0,1). A normal tilted
    // toward +x faces away under perspective (I = (10,0,1)) but toward the eye under ortho.
    let n = Vec3::new(-1.0, 0.0, -0.2);
    let mut g = vertex(Vec3::new(10.0, 0.0, 1.0), n, Vec3::ONE, Vec3::ONE);
    let s = SurfaceShader::default();
    shade_grid(&mut g, &s, &[], &[], true);
    let ortho = 0.2 + 0.8 * n.normalize().dot(Vec3::Z).powi(2);
    assert_close(g.ci[0], Vec3::splat(ortho));
    shade_grid(&mut g, &s, &[], &[], false);
    let persp = 0.2 + 0.8 * n.normalize().dot(Vec3::new(10.0, 0.0, 1.0).normalize()).powi(2);
    assert_close(g.ci[0], Vec3::splat(persp));
}

#[test]
fn pointlight_falls_off_with_inverse_square_distance() {
    let s = surface("matte", vec![]);
    let l = point_light([0.0, 0.0, 0.0], 1.0);
    for d in [0.5f32, 2.0, 4.0] {
        let mut g = vertex(Vec3::new(0.0, 0.0, d), -Vec3::Z, Vec3::ONE, Vec3::ONE);
        assert_close(shade_one(&mut g, &s, &[&l]), Vec3::splat(1.0 / (d * d)));
    }
}

/// Matte under a default spotlight at the origin pointing down +z, for a point at `angle` off
/// the axis at distance `d`, with the surface facing the light.
fn spot_matte(angle_deg: f32, d: f32, beam: f32) -> f32 {
    let dir = Vec3::new(angle_deg.to_radians().sin(), 0.0, angle_deg.to_radians().cos());
    let mut g = vertex(dir * d, -dir, Vec3::ONE, Vec3::ONE);
    let l = light("spotlight", vec![float_param("beamdistribution", beam)]);
    shade_one(&mut g, &surface("matte", vec![]), &[&l]).x
}

#[test]
fn spotlight_cone_beam_and_smoothstep_edge() {
    // On the axis: cos = 1, atten = 1/d².
    assert!((spot_matte(0.0, 2.0, 2.0) - 0.25).abs() < 1e-6);
    // Inside the inner cone (25°): cos^beam / d².
    let c20 = 20f32.to_radians().cos();
    assert!((spot_matte(20.0, 2.0, 2.0) - c20 * c20 / 4.0).abs() < 1e-6);
    assert!((spot_matte(20.0, 1.0, 3.0) - c20.powi(3)).abs() < 1e-6);
    // In the edge band between 25° and 30°: smoothstep(cos 30°, cos 25°, cos 27.5°).
    let (c25, c27, c30) = (25f32.to_radians().cos(), 27.5f32.to_radians().cos(), 30f32.to_radians().cos());
    let t = (c27 - c30) / (c25 - c30);
    let edge = t * t * (3.0 - 2.0 * t);
    assert!((spot_matte(27.5, 1.0, 2.0) - c27 * c27 * edge).abs() < 1e-5);
    assert!(edge > 0.0 && edge < 1.0);
    // Outside the cone: nothing.
    assert_eq!(spot_matte(31.0, 1.0, 2.0), 0.0);
    assert_eq!(spot_matte(90.0, 1.0, 2.0), 0.0);
}

#[test]
fn smoothstep_matches_rsl() {
    assert_eq!(smoothstep(0.0, 1.0, -0.5), 0.0);
    assert_eq!(smoothstep(0.0, 1.0, 1.5), 1.0);
    assert_eq!(smoothstep(0.0, 1.0, 0.5), 0.5);
    assert!((smoothstep(0.0, 2.0, 0.5) - 0.15625).abs() < 1e-7);
    // Degenerate edge: a step.
    assert_eq!(smoothstep(1.0, 1.0, 0.99), 0.0);
    assert_eq!(smoothstep(1.0, 1.0, 1.0), 1.0);
}

#[test]
fn primitive_variables_override_shader_parameters_per_vertex() {
    let mut g = Grid::default();
    g.reset(1, 0);
    for i in 0..2 {
        g.p[i] = Vec3::new(0.0, 0.0, 5.0);
        g.n[i] = -Vec3::Z;
        g.ng[i] = -Vec3::Z;
        g.cs[i] = Vec3::ONE;
        g.os[i] = Vec3::ONE;
    }
    g.vars.push(crate::grid::GridVar { name: "Kd".into(), width: 1, values: vec![0.25, 0.75] });
    let distant = light("distantlight", vec![]);
    shade_grid(&mut g, &surface("matte", vec![]), &[&distant], &[], false);
    assert_close(g.ci[0], Vec3::splat(0.25));
    assert_close(g.ci[1], Vec3::splat(0.75));
}

#[test]
fn zero_length_normals_do_not_produce_nan() {
    let mut g = vertex(Vec3::new(0.0, 0.0, 5.0), Vec3::ZERO, Vec3::ONE, Vec3::ONE);
    let l = point_light([0.0, 0.0, 0.0], 1.0);
    for name in ["plastic", "matte", "metal", "defaultsurface"] {
        let ci = shade_one(&mut g, &surface(name, vec![]), &[&l, &ambient(0.1)]);
        assert!(ci.is_finite(), "{name}: {ci:?}");
    }
}

proptest! {
    /// Shading a grid equals shading each of its vertices alone (no cross-vertex state), and
    /// matte under one unit distant light and an ambient light stays within [0, Cs*(Ka*a + Kd)].
    #[test]
    fn grid_shading_is_per_vertex_and_bounded(
        verts in proptest::collection::vec(
            (-5.0f32..5.0, -5.0f32..5.0, 0.5f32..20.0, -1.0f32..1.0, -1.0f32..1.0, -1.0f32..1.0, 0.0f32..1.0),
            1..12,
        ),
        amb in 0.0f32..1.0,
    ) {
        let mut g = Grid::default();
        g.reset(verts.len() - 1, 0);
        for (i, &(x, y, z, nx, ny, nz, c)) in verts.iter().enumerate() {
            g.p[i] = Vec3::new(x, y, z);
            g.n[i] = Vec3::new(nx, ny, nz);
            g.ng[i] = g.n[i];
            g.cs[i] = Vec3::new(c, 1.0 - c, 0.5);
            g.os[i] = Vec3::ONE;
        }
        let s = surface("matte", vec![]);
        let distant = light("distantlight", vec![triple_param("to", Type::Point, [0.3, -0.5, 1.0])]);
        let a = ambient(amb);
        shade_grid(&mut g, &s, &[&distant, &a], &[], false);
        for i in 0..verts.len() {
            let mut one = vertex(g.p[i], g.n[i], g.cs[i], g.os[i]);
            let ci = shade_one(&mut one, &s, &[&distant, &a]);
            prop_assert_eq!(ci, g.ci[i]);
            prop_assert!(ci.cmpge(Vec3::ZERO).all());
            prop_assert!(ci.cmple(g.cs[i] * (amb + 1.0) + Vec3::splat(1e-5)).all());
        }
    }
}

#[test]
fn shadowspot_is_a_spotlight_with_its_shadow_parameters() {
    let shadow = vec![
        Param { name: "shadowname".into(), decl: decl(Type::String), value: ParamValue::Str(vec!["shad1.shad".into()]) },
        float_param("blur", 0.008),
        float_param("samples", 4.0),
        float_param("bias", 0.05),
        float_param("coneangle", 0.35),
    ];
    let (l, warning) = Light::from_request("shadowspot", &params(shadow), &Mat4::IDENTITY).expect("shadowspot");
    assert_eq!((l.kind, l.cone_angle), (LightKind::Spot, 0.35));
    assert_eq!(warning, None, "the shadow parameters are known");
    let s = l.shadow.expect("a shadow lookup");
    assert_eq!((s.name.as_str(), s.blur, s.samples, s.width, s.bias), ("shad1.shad", 0.008, 4.0, 1.0, Some(0.05)));
    assert!(s.lookup.is_none(), "the map is found when the frame renders");
    let (d, _) = Light::from_request("shadowdistant", &params(vec![]), &Mat4::IDENTITY).expect("shadowdistant");
    assert_eq!(d.kind, LightKind::Distant);
    assert_eq!(d.shadow.map(|s| (s.name, s.bias)), Some((String::new(), None)), "no map named: unshadowed");
    let (plain, _) = Light::from_request("spotlight", &params(vec![]), &Mat4::IDENTITY).expect("spotlight");
    assert!(plain.shadow.is_none());
}

#[test]
fn bounded_radiance_clamps_huge_values_and_zeroes_nan() {
    use super::eval::{MAX_RADIANCE, bounded_radiance};
    let c = bounded_radiance(Vec3::new(f32::INFINITY, f32::NAN, -3e38));
    assert_eq!(c, Vec3::new(MAX_RADIANCE, 0.0, -MAX_RADIANCE));
    let ordinary = Vec3::new(0.25, 1.5, 0.0);
    assert_eq!(bounded_radiance(ordinary), ordinary, "ordinary colours pass untouched");
}

#[test]
fn opacity_above_one_scales_ci_and_passes_through_as_oi() {
    // Matte under an ambient light of 1: Ci = Os * Cs * Ka; nothing is clamped before shading.
    let mut g = vertex(Vec3::new(0.0, 0.0, 4.0), -Vec3::Z, Vec3::new(2.0, 1.0, 0.5), Vec3::splat(1.5));
    assert_close(shade_one(&mut g, &surface("matte", vec![]), &[&ambient(1.0)]), Vec3::new(3.0, 1.5, 0.75));
    assert_eq!(g.oi[0], Vec3::splat(1.5));
}
