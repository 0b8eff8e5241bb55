//! Tests of the whole geometry stage through the public contract (build → bound/decide/split/dice).

use super::*;
use crate::rib::request::{Class, Decl, Param, ParamList, ParamValue, Type};
use glam::{Quat, Vec3};
use proptest::prelude::*;

fn param(name: &str, class: Class, ty: Type, v: Vec<f32>) -> Param {
    Param { name: name.into(), decl: Some(Decl { class, ty, array: 1 }), value: ParamValue::Float(v) }
}

fn points(p: &[[f32; 3]]) -> Param {
    param("P", Class::Vertex, Type::Point, p.iter().flatten().copied().collect())
}

fn build_with(req: &Request, m: Mat4, ubasis: &str, vbasis: &str) -> Result<Vec<Prim>, GeomError> {
    let attrs = Attributes::default();
    let mut id = 0;
    let (ub, us) = basis::named(ubasis).expect("basis");
    let (vb, vs) = basis::named(vbasis).expect("basis");
    let mut ctx = BuildCtx { object_to_camera: m, attrs: &attrs, attr_index: 0, ubasis: ub, vbasis: vb, ustep: us, vstep: vs, next_id: &mut id, camera: None };
    let mut out = Vec::new();
    build(req, &mut ctx, &mut out)?;
    Ok(out)
}

const MIN_WIDTH_FOR_TESTS: f32 = dice::MIN_WIDTH / 2.0;

fn build_one(req: &Request, m: Mat4) -> Vec<Prim> {
    build_with(req, m, "bezier", "bezier").expect("builds")
}

fn at_z(z: f32) -> Mat4 {
    Mat4::from_translation(Vec3::new(0.0, 0.0, z))
}

fn sphere(radius: f32, zmin: f32, zmax: f32, thetamax: f32) -> Request {
    Request::Sphere { radius, zmin, zmax, thetamax, params: ParamList(vec![]) }
}

fn diced(prim: &Prim, nu: u32, nv: u32) -> Grid {
    let mut g = Grid::default();
    prim.dice(nu, nv, &Attributes::default(), &mut g);
    g
}

/// Splits like the renderer does until everything dices (culling what leaves the screen and
/// giving up on the eye plane after 10 eye splits); returns (piece, nu, nv).
fn leaves(prims: Vec<Prim>, cam: &Camera, max_grid: u32) -> Vec<(Prim, u32, u32)> {
    let attrs = Attributes::default();
    let mut stack = prims;
    let mut out = Vec::new();
    let mut steps = 0;
    let screen = cam.crop_rect();
    while let Some(p) = stack.pop() {
        steps += 1;
        assert!(steps < 200_000, "splitting does not terminate");
        assert!(p.key.depth() < 60, "split depth unbounded");
        let b = p.bound(&attrs);
        assert!(b.is_finite(), "bound not finite: {b:?}");
        let eye = match cam.raster_bound(&b) {
            None => true,
            Some(r) if !r.overlaps(&screen) => continue,
            Some(_) => false,
        };
        if eye {
            if p.eye_splits >= 10 {
                continue;
            }
            let before = stack.len();
            p.split(cam, &mut stack);
            for c in &mut stack[before..] {
                c.eye_splits += 1;
            }
            continue;
        }
        match p.decide(cam, &attrs, max_grid) {
            Decision::Dice { nu, nv } => {
                assert!(nu >= 1 && nv >= 1 && u64::from(nu) * u64::from(nv) <= u64::from(max_grid));
                out.push((p, nu, nv));
            }
            Decision::Split => {
                let before = stack.len();
                p.split(cam, &mut stack);
                // A blobby region the surface does not cross polygonizes to nothing.
                assert!(stack.len() > before || matches!(p.shape, Shape::Blobby { .. }), "split made nothing");
            }
        }
    }
    out
}

fn assert_grid_in_bound(prim: &Prim, g: &Grid) {
    let b = prim.bound(&Attributes::default());
    assert!(g.is_finite(), "grid not finite");
    for p in &g.p {
        assert!(b.contains_approx(*p, 1e-6), "{p} outside {b:?}");
    }
}

#[test]
fn sphere_normals_point_outward_and_face_the_camera_at_the_near_point() {
    let prims = build_one(&sphere(1.0, -1.0, 1.0, 360.0), at_z(5.0));
    assert_eq!(prims.len(), 1);
    let g = diced(&prims[0], 16, 16);
    let centre = Vec3::new(0.0, 0.0, 5.0);
    for k in 0..g.len() {
        assert!(((g.p[k] - centre).length() - 1.0).abs() < 1e-5);
        assert!(g.ng[k].normalize().dot((g.p[k] - centre).normalize()) > 0.99, "inward at {k}: {}", g.ng[k]);
    }
    // u = θ/θmax, v along latitude: v = 0.5, u = 0.5 is θ = π, φ = 0: the point (-1, 0, 5). The
    // point nearest the camera is z = 4, where the sphere's own z is -1: v = 0 (the south pole).
    let k = 8 * 17 + 8;
    assert!((g.p[k] - Vec3::new(-1.0, 0.0, 5.0)).length() < 1e-5);
    let near = (0..g.len()).min_by(|&a, &b| g.p[a].z.total_cmp(&g.p[b].z)).expect("points");
    assert!(g.ng[near].z < 0.0 && g.ng[near].dot(g.p[near]) < 0.0, "near point must face the eye");
}

#[test]
fn sphere_poles_have_finite_unit_direction_normals() {
    let prims = build_one(&sphere(2.0, -2.0, 2.0, 360.0), at_z(10.0));
    let g = diced(&prims[0], 8, 8);
    for k in [0, 8, 9 * 8, 9 * 9 - 1] {
        let n = g.ng[k].normalize();
        assert!(n.is_finite() && n.z.abs() > 0.999, "pole normal {n}");
    }
    assert!(g.ng[0].z < 0.0 && g.ng[80].z > 0.0);
}

#[test]
fn flip_normals_negates_ng() {
    let prims = build_one(&sphere(1.0, -1.0, 1.0, 360.0), at_z(5.0));
    let attrs = Attributes { flip_normals: true, ..Attributes::default() };
    let mut g = Grid::default();
    prims[0].dice(4, 4, &attrs, &mut g);
    let plain = diced(&prims[0], 4, 4);
    for k in 0..g.len() {
        assert!((g.ng[k] + plain.ng[k]).length() < 1e-6);
        assert_eq!(g.n[k], g.ng[k]);
    }
}

#[test]
fn every_quadric_is_outward_with_default_orientation() {
    let params = || ParamList(vec![]);
    let reqs = [
        Request::Cone { height: 2.0, radius: 1.0, thetamax: 360.0, params: params() },
        Request::Cylinder { radius: 1.0, zmin: -1.0, zmax: 1.0, thetamax: 360.0, params: params() },
        Request::Hyperboloid { p1: [1.0, 0.0, -1.0], p2: [1.0, 0.0, 1.0], thetamax: 360.0, params: params() },
        Request::Paraboloid { rmax: 1.0, zmin: 0.0, zmax: 2.0, thetamax: 360.0, params: params() },
        Request::Torus { major_radius: 2.0, minor_radius: 0.5, phimin: 0.0, phimax: 360.0, thetamax: 360.0, params: params() },
    ];
    for req in &reqs {
        let prims = build_one(req, Mat4::IDENTITY);
        let g = diced(&prims[0], 12, 12);
        for k in 0..g.len() {
            let p = g.p[k];
            // Outward: away from the axis (torus: away from the tube centre; paraboloid/cone:
            // away from the axis and not upward-facing inside).
            let axis_out = match req {
                Request::Torus { .. } => p - Vec3::new(p.x, p.y, 0.0).normalize_or_zero() * 2.0,
                _ => Vec3::new(p.x, p.y, 0.0),
            };
            if axis_out.length() > 1e-3 {
                assert!(g.ng[k].dot(axis_out) > 0.0, "{} inward at {p}: {}", req.name(), g.ng[k]);
            }
            assert!(g.ng[k].is_finite() && g.ng[k].length() > 0.0);
        }
    }
    let disk = build_one(&Request::Disk { height: 1.0, radius: 1.0, thetamax: 360.0, params: params() }, Mat4::IDENTITY);
    let g = diced(&disk[0], 6, 6);
    assert!(g.ng.iter().all(|n| n.normalize().z > 0.999), "disk faces +z");
}

#[test]
fn quadric_edge_cases_follow_rispec() {
    assert!(build_one(&sphere(0.0, -1.0, 1.0, 360.0), Mat4::IDENTITY).is_empty(), "radius 0");
    assert!(build_one(&sphere(1.0, -1.0, 1.0, 0.0), Mat4::IDENTITY).is_empty(), "thetamax 0");
    assert!(build_one(&sphere(1.0, 0.5, 0.5, 360.0), Mat4::IDENTITY).is_empty(), "zmin = zmax");
    // zmin > zmax is swapped; thetamax beyond a turn is clamped.
    let a = build_one(&sphere(1.0, 0.5, -0.5, 720.0), at_z(5.0));
    let b = build_one(&sphere(1.0, -0.5, 0.5, 360.0), at_z(5.0));
    assert_eq!(a[0].shape, b[0].shape);
    // Negative radius: the RISpec formulas taken literally mirror the surface through the axis
    // (θ → θ + π, φ runs from asin(zmin/r)); the sphere is the same, still outward-facing.
    let neg = build_one(&sphere(-1.0, -1.0, 1.0, 360.0), at_z(5.0));
    let g = diced(&neg[0], 8, 8);
    let c = Vec3::new(0.0, 0.0, 5.0);
    for k in 0..g.len() {
        assert!(((g.p[k] - c).length() - 1.0).abs() < 1e-5);
        assert!(g.ng[k].dot(g.p[k] - c) > 0.0);
    }
    assert!((g.p[0] - Vec3::new(0.0, 0.0, 4.0)).length() < 1e-5, "v = 0 is still z = zmin");
    let half = build_one(&sphere(-1.0, 0.0, 1.0, 90.0), at_z(5.0));
    let g = diced(&half[0], 4, 4);
    assert!(g.p.iter().all(|p| p.x <= 1e-6 && p.y <= 1e-6 && p.z >= 5.0 - 1e-6), "mirrored quarter");
    // A paraboloid's radius is rmax at the request's own zmax (RISpec: x = rmax·sqrt(z/zmax)
    // cos θ), also when zmin > zmax: Paraboloid 1 1.5 0.2 is a wider cup than 1 0.2 1.5.
    let wide = build_one(&Request::Paraboloid { rmax: 1.0, zmin: 1.5, zmax: 0.2, thetamax: 360.0, params: ParamList(vec![]) }, Mat4::IDENTITY);
    let g = diced(&wide[0], 8, 8);
    let widest = g.p.iter().map(|p| Vec3::new(p.x, p.y, 0.0).length()).fold(0.0f32, f32::max);
    assert!((widest - (1.5f32 / 0.2).sqrt()).abs() < 1e-3, "radius at z = 1.5: {widest}");
    assert!(g.p.iter().all(|p| (Vec3::new(p.x, p.y, 0.0).length() - (p.z / 0.2).sqrt()).abs() < 1e-3), "r = sqrt(z / 0.2) everywhere");
    assert_grid_in_bound(&wide[0], &g);
    // A torus whose minor radius exceeds its major one is fine.
    let t = build_one(&Request::Torus { major_radius: 0.5, minor_radius: 1.0, phimin: 0.0, phimax: 360.0, thetamax: 360.0, params: ParamList(vec![]) }, at_z(5.0));
    let g = diced(&t[0], 16, 16);
    assert!(g.is_finite() && g.ng.iter().all(|n| n.length() > 0.0));
    assert_grid_in_bound(&t[0], &g);
    // Non-finite arguments are invalid, not NaN later.
    assert!(matches!(build_with(&sphere(f32::INFINITY, -1.0, 1.0, 360.0), Mat4::IDENTITY, "bezier", "bezier"), Err(GeomError::Invalid(_))));
}

#[test]
fn partial_sphere_dices_its_range() {
    let prims = build_one(&sphere(1.0, 0.0, 1.0, 90.0), Mat4::IDENTITY);
    let g = diced(&prims[0], 4, 4);
    // u = 1, v = 0: θ = 90°, φ = 0.
    assert!((g.p[4] - Vec3::new(0.0, 1.0, 0.0)).length() < 1e-5, "{}", g.p[4]);
    for p in &g.p {
        assert!(p.x >= -1e-6 && p.y >= -1e-6 && p.z >= -1e-6);
    }
    assert_grid_in_bound(&prims[0], &g);
}

#[test]
fn default_texture_coordinates_and_colors_come_from_attributes() {
    let prims = build_one(&sphere(1.0, -1.0, 1.0, 360.0), at_z(5.0));
    let attrs = Attributes { color: [0.2, 0.4, 0.6], texture_coords: [0.0, 0.0, 2.0, 0.0, 0.0, 4.0, 2.0, 4.0], ..Attributes::default() };
    let mut g = Grid::default();
    prims[0].dice(2, 2, &attrs, &mut g);
    assert_eq!(g.cs[4], Vec3::new(0.2, 0.4, 0.6));
    assert!((g.s[4] - 1.0).abs() < 1e-6 && (g.t[4] - 2.0).abs() < 1e-6);
    assert!((g.s[8] - 2.0).abs() < 1e-6 && (g.t[8] - 4.0).abs() < 1e-6);
}

#[test]
fn varying_and_user_variables_interpolate_on_quadrics() {
    let req = Request::Cylinder {
        radius: 1.0,
        zmin: 0.0,
        zmax: 1.0,
        thetamax: 360.0,
        params: ParamList(vec![
            param("Cs", Class::Varying, Type::Color, vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 1.0]),
            param("foo", Class::Varying, Type::Float, vec![0.0, 1.0, 2.0, 3.0]),
            param("bar", Class::Constant, Type::Float, vec![7.0]),
        ]),
    };
    let prims = build_one(&req, Mat4::IDENTITY);
    let g = diced(&prims[0], 2, 2);
    assert_eq!(g.cs[0], Vec3::new(1.0, 0.0, 0.0));
    assert_eq!(g.cs[8], Vec3::new(1.0, 1.0, 1.0));
    assert!((g.cs[4] - Vec3::new(0.5, 0.5, 0.5)).length() < 1e-6);
    let foo = g.vars.iter().find(|v| v.name == "foo").expect("foo carried");
    assert_eq!(foo.width, 1);
    assert!((foo.values[4] - 1.5).abs() < 1e-6 && (foo.values[2] - 1.0).abs() < 1e-6);
    let bar = g.vars.iter().find(|v| v.name == "bar").expect("bar carried");
    assert!(bar.values.iter().all(|&x| x == 7.0));
}

/// Direct evaluation of a bicubic patch in an arbitrary basis.
fn direct(m: &basis::Basis, pts: &[[f32; 3]], u: f64, v: f64) -> Vec3 {
    let (wu, wv) = (basis::basis_weights(m, u), basis::basis_weights(m, v));
    let mut p = glam::DVec3::ZERO;
    for j in 0..4 {
        for i in 0..4 {
            p += wu[i] * wv[j] * glam::DVec3::from(pts[j * 4 + i].map(f64::from));
        }
    }
    p.as_vec3()
}

fn wavy_points() -> Vec<[f32; 3]> {
    (0..16)
        .map(|k| {
            let (i, j) = ((k % 4) as f32, (k / 4) as f32);
            [i, j, ((i * 1.3 + j * 0.7).sin() + 0.3 * i * j) * 0.5]
        })
        .collect()
}

#[test]
fn bicubic_patches_in_every_basis_match_direct_basis_evaluation() {
    let pts = wavy_points();
    for (name, m) in [("b-spline", basis::B_SPLINE), ("catmull-rom", basis::CATMULL_ROM), ("hermite", basis::HERMITE), ("power", basis::POWER), ("bezier", basis::BEZIER)] {
        let req = Request::Patch { kind: "bicubic".into(), params: ParamList(vec![points(&pts)]) };
        let prims = build_with(&req, Mat4::IDENTITY, name, name).expect("builds");
        let g = diced(&prims[0], 4, 4);
        for iv in 0..=4 {
            for iu in 0..=4 {
                let want = direct(&m, &pts, iu as f64 / 4.0, iv as f64 / 4.0);
                let got = g.p[iv * 5 + iu];
                assert!((want - got).length() < 1e-4, "{name} at ({iu},{iv}): {want} vs {got}");
            }
        }
        assert_grid_in_bound(&prims[0], &g);
    }
}

#[test]
fn patches_in_bases_without_partition_of_unity_move_rigidly_with_their_transform() {
    // Hermite and power weights do not sum to one, so the basis must be applied in object space
    // (RISpec's surface) before the transform; applied after, a translation bends the patch.
    // A vertex "point" variable is converted the same way.
    let pts = wavy_points();
    let m = Mat4::from_rotation_translation(Quat::from_rotation_y(0.4), Vec3::new(3.0, -2.0, 40.0));
    let pref = param("Pref", Class::Vertex, Type::Point, pts.iter().flatten().copied().collect());
    for (name, b) in [("hermite", basis::HERMITE), ("power", basis::POWER), ("b-spline", basis::B_SPLINE)] {
        let req = Request::Patch { kind: "bicubic".into(), params: ParamList(vec![points(&pts), pref.clone()]) };
        let prims = build_with(&req, m, name, name).expect("builds");
        let g = diced(&prims[0], 4, 4);
        let Shape::Patch { set, .. } = &prims[0].shape else { panic!("a single patch") };
        let pref = set.vars.iter().find(|v| v.name == "Pref").expect("Pref carried");
        for iv in 0..=4 {
            for iu in 0..=4 {
                let (u, v) = (iu as f64 / 4.0, iv as f64 / 4.0);
                let want = m.transform_point3(direct(&b, &pts, u, v));
                let got = g.p[iv * 5 + iu];
                assert!((want - got).length() < 1e-3, "{name} at ({iu},{iv}): {want} vs {got}");
                let (wu, wv) = (basis::bernstein(u as f32).0, basis::bernstein(v as f32).0);
                let mut pr = Vec3::ZERO;
                for (j, wj) in wv.iter().enumerate() {
                    for (i, wi) in wu.iter().enumerate() {
                        let k = (j * 4 + i) * 3;
                        pr += wi * wj * Vec3::from_slice(&pref.values[k..k + 3]);
                    }
                }
                assert!((want - pr).length() < 1e-3, "{name} Pref at ({iu},{iv}): {want} vs {pr}");
            }
        }
    }
}

#[test]
fn explicit_basis_matrix_equals_the_named_one() {
    let pts = wavy_points();
    let req = Request::Patch { kind: "bicubic".into(), params: ParamList(vec![points(&pts)]) };
    let named = build_with(&req, Mat4::IDENTITY, "catmull-rom", "catmull-rom").expect("builds");
    let attrs = Attributes::default();
    let mut id = 0;
    let m = basis::to_mat4(&basis::CATMULL_ROM);
    let mut ctx = BuildCtx { object_to_camera: Mat4::IDENTITY, attrs: &attrs, attr_index: 0, ubasis: m, vbasis: m, ustep: 1, vstep: 1, next_id: &mut id, camera: None };
    let mut out = Vec::new();
    build(&req, &mut ctx, &mut out).expect("builds");
    assert_eq!(named[0].shape, out[0].shape);
    assert_eq!(id, 1);
}

#[test]
fn bilinear_patch_dices_to_the_bilinear_interpolant() {
    let c = [[0.0, 0.0, 5.0], [2.0, 0.0, 5.0], [0.0, 1.0, 6.0], [2.0, 1.0, 4.0]];
    let req = Request::Patch { kind: "bilinear".into(), params: ParamList(vec![points(&c)]) };
    let prims = build_one(&req, Mat4::IDENTITY);
    let g = diced(&prims[0], 2, 2);
    let centre = (Vec3::from(c[0]) + Vec3::from(c[1]) + Vec3::from(c[2]) + Vec3::from(c[3])) / 4.0;
    assert!((g.p[4] - centre).length() < 1e-5);
    assert!((g.dpdu[0] - Vec3::new(2.0, 0.0, 0.0)).length() < 1e-5);
}

#[test]
fn heightfield_patch_takes_z_from_pz() {
    let req = Request::Patch { kind: "bilinear".into(), params: ParamList(vec![param("Pz", Class::Vertex, Type::Float, vec![1.0, 2.0, 3.0, 4.0])]) };
    let prims = build_one(&req, Mat4::IDENTITY);
    let g = diced(&prims[0], 1, 1);
    assert_eq!(g.p[3], Vec3::new(1.0, 1.0, 4.0));
}

#[test]
fn patch_meshes_make_the_rispec_number_of_patches() {
    let cam = Camera::perspective(32, 32, 60.0);
    let grid_pts = |nu: usize, nv: usize| -> Vec<[f32; 3]> { (0..nu * nv).map(|k| [(k % nu) as f32, (k / nu) as f32, 20.0 + ((k * 7) % 3) as f32]).collect() };
    for (kind, nu, uwrap, nv, vwrap, basis_name, want) in [
        ("bicubic", 7, "nonperiodic", 4, "nonperiodic", "bezier", 2),
        ("bicubic", 6, "periodic", 5, "nonperiodic", "b-spline", 12),
        ("bilinear", 3, "nonperiodic", 3, "periodic", "bezier", 6),
    ] {
        let req = Request::PatchMesh { kind: kind.into(), nu, uwrap: uwrap.into(), nv, vwrap: vwrap.into(), params: ParamList(vec![points(&grid_pts(nu as usize, nv as usize))]) };
        let prims = build_with(&req, Mat4::IDENTITY, basis_name, basis_name).expect("builds");
        let set = match &prims[0].shape {
            Shape::Patches { set, .. } => set.clone(),
            s => panic!("expected a group, got {s:?}"),
        };
        assert_eq!(set.len(), want, "{kind} {nu}×{nv}");
        let all = leaves(prims, &cam, 256);
        let mut seen: Vec<u32> = all
            .iter()
            .filter_map(|(p, _, _)| match p.shape {
                Shape::Patch { index, .. } => Some(index),
                _ => None,
            })
            .collect();
        seen.sort_unstable();
        seen.dedup();
        assert_eq!(seen.len(), want);
    }
    let bad =
        Request::PatchMesh { kind: "bicubic".into(), nu: 5, uwrap: "nonperiodic".into(), nv: 4, vwrap: "nonperiodic".into(), params: ParamList(vec![points(&grid_pts(5, 4))]) };
    assert!(matches!(build_with(&bad, Mat4::IDENTITY, "bezier", "bezier"), Err(GeomError::Invalid(_))));
}

#[test]
fn periodic_patch_meshes_close_up() {
    // A b-spline tube: 8 control points around, periodic in u; 4 along z.
    let mut pts = Vec::new();
    for j in 0..4 {
        for i in 0..8 {
            let a = i as f32 / 8.0 * std::f32::consts::TAU;
            pts.push([a.cos(), a.sin(), j as f32 + 10.0]);
        }
    }
    let req = Request::PatchMesh { kind: "bicubic".into(), nu: 8, uwrap: "periodic".into(), nv: 4, vwrap: "nonperiodic".into(), params: ParamList(vec![points(&pts)]) };
    let prims = build_with(&req, Mat4::IDENTITY, "b-spline", "b-spline").expect("builds");
    let set = match &prims[0].shape {
        Shape::Patches { set, .. } => set.clone(),
        s => panic!("{s:?}"),
    };
    assert_eq!(set.len(), 8);
    for i in 0..8 {
        let next = (i + 1) % 8;
        for v in [0.0, 0.3, 1.0] {
            let a = set.eval(i, 1.0, v).0;
            let b = set.eval(next, 0.0, v).0;
            assert!((a - b).length() < 1e-5, "seam between {i} and {next}: {a} vs {b}");
        }
    }
}

#[test]
fn points_general_polygons_cut_holes_per_face() {
    // Two faces: a square with a square hole, and a plain triangle.
    let p = [
        [0.0, 0.0, 5.0],
        [4.0, 0.0, 5.0],
        [4.0, 4.0, 5.0],
        [0.0, 4.0, 5.0],
        [1.0, 1.0, 5.0],
        [1.0, 3.0, 5.0],
        [3.0, 3.0, 5.0],
        [3.0, 1.0, 5.0],
        [5.0, 0.0, 5.0],
        [6.0, 0.0, 5.0],
        [5.0, 1.0, 5.0],
    ];
    let req = Request::PointsGeneralPolygons {
        nloops: vec![2, 1],
        nverts: vec![4, 4, 3],
        verts: vec![0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10],
        params: ParamList(vec![points(&p), param("k", Class::Uniform, Type::Float, vec![1.0, 2.0])]),
    };
    let prims = build_one(&req, Mat4::IDENTITY);
    assert!((mesh_area(&prims) - 12.5).abs() < 1e-4, "area {}", mesh_area(&prims));
    let bad = Request::PointsGeneralPolygons { nloops: vec![2], nverts: vec![4], verts: vec![0, 1, 2, 3], params: ParamList(vec![points(&p)]) };
    assert!(matches!(build_with(&bad, Mat4::IDENTITY, "bezier", "bezier"), Err(GeomError::Invalid(_))));
}

#[test]
fn split_halves_share_their_edge_vertices_exactly() {
    let patch = build_one(&Request::Patch { kind: "bicubic".into(), params: ParamList(vec![points(&wavy_points())]) }, at_z(10.0));
    let ball = build_one(&sphere(1.0, -1.0, 1.0, 300.0), at_z(5.0));
    let quad = build_one(&Request::Polygon { params: ParamList(vec![points(&[[0.0, 0.0, 5.0], [3.0, 0.0, 6.0], [3.0, 1.0, 5.0], [0.0, 1.0, 4.0]])]) }, Mat4::IDENTITY);
    let cam = Camera::perspective(64, 64, 60.0);
    for prim in [&patch[0], &ball[0], &quad[0]] {
        let mut kids = Vec::new();
        prim.split(&cam, &mut kids);
        assert_eq!(kids.len(), 2);
        let along_u = match (&kids[0].shape, &kids[1].shape) {
            (Shape::Patch { range: a, .. }, Shape::Patch { range: b, .. })
            | (Shape::Face { range: a, .. }, Shape::Face { range: b, .. })
            | (Shape::Quadric { range: a, .. }, Shape::Quadric { range: b, .. }) => {
                assert!(a.u1 == b.u0 || a.v1 == b.v0);
                a.u1 == b.u0 && a.v0 == b.v0
            }
            s => panic!("{s:?}"),
        };
        let (a, b) = (diced(&kids[0], 5, 5), diced(&kids[1], 5, 5));
        for k in 0..=5 {
            let (ia, ib) = if along_u { (k * 6 + 5, k * 6) } else { (5 * 6 + k, k) };
            assert_eq!(a.p[ia], b.p[ib], "shared edge vertex {k} differs");
        }
    }
}

/// Teapot patches 21 (lid knob: row 0 and row 2 collapsed) and 29 (bottom: row 0 collapsed).
const KNOB: [[f32; 3]; 16] = [
    [0.0, 0.0, 3.15],
    [0.0, 0.0, 3.15],
    [0.0, 0.0, 3.15],
    [0.0, 0.0, 3.15],
    [0.8, 0.0, 3.15],
    [0.8, -0.45, 3.15],
    [0.45, -0.8, 3.15],
    [0.0, -0.8, 3.15],
    [0.0, 0.0, 2.85],
    [0.0, 0.0, 2.85],
    [0.0, 0.0, 2.85],
    [0.0, 0.0, 2.85],
    [0.2, 0.0, 2.7],
    [0.2, -0.112, 2.7],
    [0.112, -0.2, 2.7],
    [0.0, -0.2, 2.7],
];
const BOTTOM: [[f32; 3]; 16] = [
    [0.0, 0.0, 0.0],
    [0.0, 0.0, 0.0],
    [0.0, 0.0, 0.0],
    [0.0, 0.0, 0.0],
    [1.425, 0.0, 0.0],
    [1.425, 0.798, 0.0],
    [0.798, 1.425, 0.0],
    [0.0, 1.425, 0.0],
    [1.5, 0.0, 0.075],
    [1.5, 0.84, 0.075],
    [0.84, 1.5, 0.075],
    [0.0, 1.5, 0.075],
    [1.5, 0.0, 0.15],
    [1.5, 0.84, 0.15],
    [0.84, 1.5, 0.15],
    [0.0, 1.5, 0.15],
];

#[test]
fn teapot_pole_normals_are_finite_and_continuous() {
    let view = Mat4::from_translation(Vec3::new(0.0, -1.5, 8.0)) * Mat4::from_rotation_x(-1.2);
    for (cps, pole_dir) in [(KNOB, Vec3::Z), (BOTTOM, Vec3::NEG_Z)] {
        let req = Request::Patch { kind: "bicubic".into(), params: ParamList(vec![points(&cps)]) };
        let prims = build_one(&req, view);
        for n in [1, 3, 8, 16] {
            let g = diced(&prims[0], n, n);
            assert!(g.is_finite() && g.ng.iter().all(|x| x.is_finite() && x.length() > 0.0));
            // The collapsed edge is v = 0: its normals point along the axis, as their neighbours.
            let axis = view.transform_vector3(pole_dir);
            for iu in 0..=n as usize {
                let pole = g.ng[iu].normalize();
                let next = g.ng[g.row() + iu].normalize();
                assert!(n < 8 || pole.dot(next) > 0.5, "pole normal {pole} disagrees with neighbour {next}");
                assert!(pole.dot(axis) > 0.99, "pole normal {pole} not along the outward axis {axis}");
            }
        }
    }
}

#[test]
fn extreme_scales_keep_bounds_and_normals() {
    for scale in [1e-6f32, 1e-3, 1.0, 1e4, 1e7] {
        let m = Mat4::from_translation(Vec3::new(0.0, 0.0, 20.0 * scale)) * Mat4::from_scale(Vec3::splat(scale));
        let req = Request::Patch { kind: "bicubic".into(), params: ParamList(vec![points(&KNOB)]) };
        let knob = build_one(&req, m * Mat4::from_translation(Vec3::new(0.0, 0.0, -3.0)));
        let ball = build_one(&sphere(1.0, -1.0, 1.0, 360.0), m);
        for prim in knob.iter().chain(&ball) {
            let g = diced(prim, 8, 8);
            assert_grid_in_bound(prim, &g);
            assert!(g.ng.iter().all(|n| n.is_finite() && n.length() > 0.0), "scale {scale}");
        }
        let g = diced(&ball[0], 8, 8);
        let c = m.transform_point3(Vec3::ZERO);
        for k in 0..g.len() {
            assert!(g.ng[k].normalize().dot((g.p[k] - c).normalize()) > 0.99, "scale {scale}: {}", g.ng[k]);
        }
        let cam = Camera { projection: crate::camera::ProjectionKind::Perspective { fov: 0.05 }, ..Camera::perspective(256, 256, 0.05) };
        let _ = leaves(ball, &cam, 256);
    }
}

#[test]
fn long_thin_surfaces_keep_their_own_normals() {
    let pipe = Request::Cylinder { radius: 1e-4, zmin: 0.0, zmax: 1e3, thetamax: 360.0, params: ParamList(vec![]) };
    let prims = build_one(&pipe, Mat4::IDENTITY);
    let g = diced(&prims[0], 8, 8);
    for k in 0..g.len() {
        let radial = Vec3::new(g.p[k].x, g.p[k].y, 0.0).normalize();
        assert!(g.ng[k].normalize().dot(radial) > 0.999, "{} at {}", g.ng[k], g.p[k]);
    }
    let strip = [[0.0, 0.0, 5.0], [1e3, 0.0, 5.0], [1e3, 1e-3, 5.0], [0.0, 1e-3, 5.0]];
    let prims = build_one(&Request::Polygon { params: ParamList(vec![points(&strip)]) }, Mat4::IDENTITY);
    let g = diced(&prims[0], 8, 1);
    assert!(g.ng.iter().all(|n| n.normalize().z > 0.999));
}

#[test]
fn polygon_normals_follow_vertex_order_and_stay_faceted() {
    // Counter-clockwise seen from the camera (x right, y up): cross(dPdu, dPdv) points away.
    let sq = [[-1.0, -1.0, 5.0], [1.0, -1.0, 5.0], [1.0, 1.0, 5.0], [-1.0, 1.0, 5.0]];
    let prims = build_one(&Request::Polygon { params: ParamList(vec![points(&sq)]) }, Mat4::IDENTITY);
    assert_eq!(prims.len(), 1);
    let g = diced(&prims[0], 3, 3);
    for k in 0..g.len() {
        assert!(g.ng[k].normalize().z > 0.999);
        assert_eq!(g.n[k], g.ng[k]);
        assert!((g.p[k].z - 5.0).abs() < 1e-6);
    }
    assert_grid_in_bound(&prims[0], &g);
}

#[test]
fn triangles_are_collapsed_quads_with_finite_normals() {
    let tri = [[0.0, 0.0, 5.0], [1.0, 0.0, 5.0], [0.0, 1.0, 5.0]];
    let req = Request::Polygon { params: ParamList(vec![points(&tri), param("Cs", Class::Varying, Type::Color, vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0])]) };
    let prims = build_one(&req, Mat4::IDENTITY);
    let g = diced(&prims[0], 4, 4);
    assert!(g.ng.iter().all(|n| n.is_finite() && n.normalize().z > 0.999));
    // The collapsed edge (v = 1) is the third vertex, with its color.
    assert!((g.p[g.len() - 1] - Vec3::new(0.0, 1.0, 5.0)).length() < 1e-6);
    assert!((g.cs[g.len() - 1] - Vec3::new(0.0, 0.0, 1.0)).length() < 1e-6);
}

/// Area of a mesh's pieces (each a planar triangle or quad here).
fn mesh_area(prims: &[Prim]) -> f32 {
    let mesh = match &prims[0].shape {
        Shape::Faces { mesh, .. } | Shape::Face { mesh, .. } => mesh.clone(),
        s => panic!("not a mesh: {s:?}"),
    };
    (0..mesh.pieces.len())
        .map(|i| {
            let [a, b, c, d] = mesh.piece_points(i);
            0.5 * (d - a).cross(c - b).length()
        })
        .sum()
}

#[test]
fn concave_polygons_and_holes_are_triangulated_exactly() {
    // An L shape (area 3) given to Polygon.
    let l = [[0.0, 0.0, 5.0], [2.0, 0.0, 5.0], [2.0, 1.0, 5.0], [1.0, 1.0, 5.0], [1.0, 2.0, 5.0], [0.0, 2.0, 5.0]];
    let prims = build_one(&Request::Polygon { params: ParamList(vec![points(&l)]) }, Mat4::IDENTITY);
    assert!((mesh_area(&prims) - 3.0).abs() < 1e-5);
    // A 4×4 square with a 2×2 hole touching nothing, and one touching the border.
    for hole in [[[1.0, 1.0], [1.0, 3.0], [3.0, 3.0], [3.0, 1.0]], [[0.0, 1.0], [0.0, 3.0], [2.0, 3.0], [2.0, 1.0]]] {
        let mut p: Vec<[f32; 3]> = vec![[0.0, 0.0, 5.0], [4.0, 0.0, 5.0], [4.0, 4.0, 5.0], [0.0, 4.0, 5.0]];
        p.extend(hole.iter().map(|h| [h[0], h[1], 5.0]));
        let req = Request::GeneralPolygon { nverts: vec![4, 4], params: ParamList(vec![points(&p)]) };
        let prims = build_one(&req, Mat4::IDENTITY);
        assert!((mesh_area(&prims) - 12.0).abs() < 1e-4, "area {}", mesh_area(&prims));
        let cam = Camera::perspective(64, 64, 60.0);
        for (leaf, nu, nv) in leaves(prims, &cam, 256) {
            let mut g = Grid::default();
            leaf.dice(nu, nv, &Attributes::default(), &mut g);
            assert!(g.ng.iter().all(|n| n.normalize().z > 0.999), "winding kept");
            for q in &g.p {
                let inside_hole = q.x > hole[0][0] + 1e-3 && q.x < hole[2][0] - 1e-3 && q.y > 1.0 + 1e-3 && q.y < 3.0 - 1e-3;
                assert!(!inside_hole, "diced point {q} in the hole");
            }
        }
    }
}

#[test]
fn degenerate_polygons_are_skipped_quietly() {
    let collinear = [[0.0, 0.0, 5.0], [1.0, 0.0, 5.0], [2.0, 0.0, 5.0]];
    assert!(build_one(&Request::Polygon { params: ParamList(vec![points(&collinear)]) }, Mat4::IDENTITY).is_empty());
    let same = [[1.0, 1.0, 5.0]; 4];
    assert!(build_one(&Request::Polygon { params: ParamList(vec![points(&same)]) }, Mat4::IDENTITY).is_empty());
    // Duplicate vertices leave a proper triangle.
    let dup = [[0.0, 0.0, 5.0], [1.0, 0.0, 5.0], [1.0, 0.0, 5.0], [0.0, 1.0, 5.0]];
    let prims = build_one(&Request::Polygon { params: ParamList(vec![points(&dup)]) }, Mat4::IDENTITY);
    let g = diced(&prims[0], 3, 3);
    assert!(g.ng.iter().all(|n| n.is_finite() && n.normalize().z > 0.999));
}

#[test]
fn points_polygons_share_points_and_check_counts_and_indices() {
    let p = [[0.0, 0.0, 5.0], [1.0, 0.0, 5.0], [1.0, 1.0, 5.0], [0.0, 1.0, 5.0], [2.0, 0.0, 5.0]];
    let ok = Request::PointsPolygons {
        nverts: vec![4, 3],
        verts: vec![0, 1, 2, 3, 1, 4, 2],
        params: ParamList(vec![
            points(&p),
            param("N", Class::Varying, Type::Normal, [[0.0, 0.0, -1.0]; 5].iter().flatten().copied().collect()),
            param("st", Class::FaceVarying, Type::Float, vec![0.0; 0]),
        ]),
    };
    // "st" as declared here is a float with 1 value per corner: 7 expected, 0 given.
    let err = build_with(&ok, Mat4::IDENTITY, "bezier", "bezier").expect_err("must fail");
    assert_eq!(err, GeomError::ParamCount { name: "st".into(), expected: 7, got: 0 });
    let mut good = ok.clone();
    if let Request::PointsPolygons { params, .. } = &mut good {
        params.0.pop();
        params.0.push(param("k", Class::Uniform, Type::Float, vec![10.0, 20.0]));
    }
    let prims = build_one(&good, Mat4::IDENTITY);
    let cam = Camera::perspective(16, 16, 60.0);
    let all = leaves(prims, &cam, 256);
    assert_eq!(all.len(), 2);
    for (leaf, nu, nv) in &all {
        let g = diced(leaf, *nu, *nv);
        assert!(g.n.iter().all(|n| *n == Vec3::new(0.0, 0.0, -1.0)), "smooth N used as given");
        let k = g.vars.iter().find(|v| v.name == "k").expect("uniform var");
        assert!(k.values.iter().all(|&x| x == 10.0 || x == 20.0));
    }
    let bad = Request::PointsPolygons { nverts: vec![3], verts: vec![0, 1, 9], params: ParamList(vec![points(&p)]) };
    assert!(matches!(build_with(&bad, Mat4::IDENTITY, "bezier", "bezier"), Err(GeomError::Invalid(_))));
}

#[test]
fn bad_numbers_and_unsupported_requests_are_typed_errors() {
    let inf = [[0.0, 0.0, 5.0], [1.0, f32::INFINITY, 5.0], [0.0, 1.0, 5.0]];
    let r = build_with(&Request::Polygon { params: ParamList(vec![points(&inf)]) }, Mat4::IDENTITY, "bezier", "bezier");
    assert!(matches!(r, Err(GeomError::Invalid(_))));
    let r = build_with(&Request::Polygon { params: ParamList(vec![]) }, Mat4::IDENTITY, "bezier", "bezier");
    assert_eq!(r.expect_err("must fail"), GeomError::Missing("P".into()));
    let r = build_with(&Request::Points { params: ParamList(vec![]) }, Mat4::IDENTITY, "bezier", "bezier");
    assert_eq!(r.expect_err("must fail"), GeomError::Missing("P".into()));
    let blobby = Request::Blobby { nleaf: 0, code: vec![], floats: vec![], strings: vec![], params: ParamList(vec![]) };
    let r = build_with(&blobby, Mat4::IDENTITY, "bezier", "bezier");
    assert_eq!(r.expect_err("must fail"), GeomError::Invalid("Blobby: no leaves".into()), "a Blobby without elements is invalid");
    // Overflow in camera space (1e38 scaled by 10) is invalid too.
    let big = [[0.0, 0.0, 1e38], [1.0, 0.0, 5.0], [0.0, 1.0, 5.0]];
    let r = build_with(&Request::Polygon { params: ParamList(vec![points(&big)]) }, Mat4::from_scale(Vec3::splat(10.0)), "bezier", "bezier");
    assert!(matches!(r, Err(GeomError::Invalid(_))));
}

#[test]
fn dice_rates_follow_raster_size_and_shading_rate() {
    // A 2×2 square at z = 2 with fov 90 on 100×100: it spans half the screen, 50 pixels.
    let sq = [[-1.0, -1.0, 2.0], [1.0, -1.0, 2.0], [1.0, 1.0, 2.0], [-1.0, 1.0, 2.0]];
    let prims = build_one(&Request::Polygon { params: ParamList(vec![points(&sq)]) }, Mat4::IDENTITY);
    let cam = Camera::perspective(100, 100, 90.0);
    assert_eq!(prims[0].decide(&cam, &Attributes::default(), 4096), Decision::Dice { nu: 50, nv: 50 });
    let coarse = Attributes { shading_rate: 4.0, ..Attributes::default() };
    assert_eq!(prims[0].decide(&cam, &coarse, 4096), Decision::Dice { nu: 25, nv: 25 });
    assert_eq!(prims[0].decide(&cam, &Attributes::default(), 256), Decision::Split);
}

#[test]
fn huge_raster_sizes_and_the_eye_plane_never_overflow_or_hang() {
    // 1e9 pixels across: split until the parameter range is exhausted, then clamp.
    let sq = [[-1e6, -1e6, 1.0], [1e6, -1e6, 1.0], [1e6, 1e6, 1.0], [-1e6, 1e6, 1.0]];
    let prims = build_one(&Request::Polygon { params: ParamList(vec![points(&sq)]) }, Mat4::IDENTITY);
    let cam = Camera::perspective(1000, 1000, 90.0);
    assert_eq!(prims[0].decide(&cam, &Attributes::default(), 256), Decision::Split);
    let mut p = prims[0].clone();
    let mut out = Vec::new();
    for _ in 0..100 {
        out.clear();
        p.split(&cam, &mut out);
        p = out[0].clone();
        if let Decision::Dice { nu, nv } = p.decide(&cam, &Attributes::default(), 256) {
            assert!(nu * nv <= 256);
            break;
        }
    }
    assert!(matches!(p.decide(&cam, &Attributes::default(), 256), Decision::Dice { .. }));
    // A piece exhausted along u but huge along it: splitting v must stop once v fits.
    let strip = Prim {
        shape: match &prims[0].shape {
            Shape::Face { mesh, index, .. } => Shape::Face { mesh: mesh.clone(), index: *index, range: ParamRange { u0: 0.5, u1: 0.5 + MIN_WIDTH_FOR_TESTS, v0: 0.0, v1: 1.0 } },
            s => panic!("{s:?}"),
        },
        ..prims[0].clone()
    };
    let all = leaves(vec![strip], &cam, 256);
    assert!(!all.is_empty() && all.len() < 4096, "{} pieces", all.len());
    // Crossing the eye plane: a split, never NaN; shading rate 0 or NaN is survivable.
    let cross = [[-1.0, -1.0, -1.0], [1.0, -1.0, -1.0], [1.0, 1.0, 3.0], [-1.0, 1.0, 3.0]];
    let prims = build_one(&Request::Polygon { params: ParamList(vec![points(&cross)]) }, Mat4::IDENTITY);
    assert_eq!(prims[0].decide(&cam, &Attributes::default(), 256), Decision::Split);
    let weird = Attributes { shading_rate: f32::NAN, ..Attributes::default() };
    let _ = prims[0].decide(&cam, &weird, 0);
    let mut out = Vec::new();
    prims[0].split(&cam, &mut out);
    // The eye plane is crossed along v: that is the direction split.
    match (&out[0].shape, &out[1].shape) {
        (Shape::Face { range: a, .. }, Shape::Face { range: b, .. }) => assert!(a.v1 == 0.5 && b.v0 == 0.5),
        s => panic!("{s:?}"),
    }
}

#[test]
fn grazing_views_dice_to_bounded_grids() {
    // A big square seen almost edge-on.
    let sq = [[-10.0, 0.0, 2.0], [10.0, 0.0, 2.0], [10.0, 0.001, 60.0], [-10.0, 0.001, 60.0]];
    let prims = build_one(&Request::Polygon { params: ParamList(vec![points(&sq)]) }, Mat4::from_translation(Vec3::new(0.0, -0.3, 0.0)));
    let cam = Camera::perspective(640, 480, 40.0);
    let all = leaves(prims, &cam, 256);
    let micropolygons: u64 = all.iter().map(|(_, nu, nv)| u64::from(*nu) * u64::from(*nv)).sum();
    assert!(micropolygons < 640 * 480 * 4, "{micropolygons} micropolygons");
    for (leaf, nu, nv) in &all {
        let g = diced(leaf, *nu, *nv);
        assert_grid_in_bound(leaf, &g);
    }
}

#[test]
fn meshes_split_into_their_faces_first() {
    let n = 40usize;
    let mut p = Vec::new();
    for j in 0..=n {
        for i in 0..=n {
            p.push([i as f32 * 0.1, j as f32 * 0.1, 10.0]);
        }
    }
    let mut verts = Vec::new();
    for j in 0..n {
        for i in 0..n {
            let a = (j * (n + 1) + i) as i32;
            verts.extend([a, a + 1, a + n as i32 + 2, a + n as i32 + 1]);
        }
    }
    let req = Request::PointsPolygons { nverts: vec![4; n * n], verts, params: ParamList(vec![points(&p)]) };
    let prims = build_one(&req, Mat4::IDENTITY);
    assert_eq!(prims.len(), 1);
    let root_bound = prims[0].bound(&Attributes::default());
    let cam = Camera::perspective(64, 64, 60.0);
    let all = leaves(prims, &cam, 256);
    // The faces are smaller than a micropolygon: runs of them dice as joined grids.
    let pieces = |p: &Prim| match p.shape {
        Shape::Faces { count, .. } => count as usize,
        _ => 1,
    };
    assert_eq!(all.iter().map(|(p, _, _)| pieces(p)).sum::<usize>(), n * n, "every face is in one leaf");
    assert!(all.len() < n * n / 16, "{} leaves for {} faces", all.len(), n * n);
    let mut keys: Vec<_> = all.iter().map(|(p, _, _)| p.key).collect();
    keys.sort();
    keys.dedup();
    assert_eq!(keys.len(), all.len(), "child keys are distinct");
    for (leaf, nu, nv) in &all {
        let g = diced(leaf, *nu, *nv);
        assert!(g.p.iter().all(|q| root_bound.contains_approx(*q, 1e-6)));
    }
}

#[test]
fn prims_round_trip_through_serde() {
    let prims = build_one(&sphere(1.0, -1.0, 1.0, 270.0), at_z(5.0));
    let bytes = postcard::to_allocvec(&prims[0]).expect("serialize");
    let back: Prim = postcard::from_bytes(&bytes).expect("deserialize");
    assert_eq!(back, prims[0]);
}

fn same_dice(a: &Prim, b: &Prim) {
    let (ga, gb) = (diced(a, 3, 3), diced(b, 3, 3));
    assert_eq!(ga.p, gb.p);
    assert_eq!(ga.ng, gb.ng);
    assert_eq!(ga.cs, gb.cs);
    assert_eq!(ga.s, gb.s);
    assert_eq!(ga.vars, gb.vars);
    assert_eq!(a.bound(&Attributes::default()), b.bound(&Attributes::default()));
}

#[test]
fn serialized_pieces_carry_only_their_own_mesh_data() {
    let n = 30usize;
    let mut p = Vec::new();
    for j in 0..=n {
        for i in 0..=n {
            p.push([i as f32, j as f32, 40.0 + (i * j % 5) as f32]);
        }
    }
    let mut verts = Vec::new();
    for j in 0..n {
        for i in 0..n {
            let a = (j * (n + 1) + i) as i32;
            verts.extend([a, a + 1, a + n as i32 + 2, a + n as i32 + 1]);
        }
    }
    let nv = (n + 1) * (n + 1);
    let req = Request::PointsPolygons {
        nverts: vec![4; n * n],
        verts: verts.clone(),
        params: ParamList(vec![
            points(&p),
            param("Cs", Class::Varying, Type::Color, (0..nv * 3).map(|k| k as f32 / (nv * 3) as f32).collect()),
            param("s", Class::FaceVarying, Type::Float, (0..verts.len()).map(|k| k as f32).collect()),
            param("id", Class::Uniform, Type::Float, (0..n * n).map(|k| k as f32).collect()),
        ]),
    };
    let prims = build_one(&req, Mat4::IDENTITY);
    let whole = postcard::to_allocvec(&prims[0]).expect("serialize").len();
    let mut kids = Vec::new();
    prims[0].split(&Camera::perspective(64, 64, 60.0), &mut kids);
    let mut faces = Vec::new();
    kids[3].split(&Camera::perspective(64, 64, 60.0), &mut faces);
    let mut quarters = Vec::new();
    faces[2].split(&Camera::perspective(64, 64, 60.0), &mut quarters);
    for piece in kids.iter().chain(&faces).chain(&quarters) {
        let bytes = postcard::to_allocvec(piece).expect("serialize");
        assert!(bytes.len() * 8 < whole, "{} bytes of {whole}", bytes.len());
        let back: Prim = postcard::from_bytes(&bytes).expect("deserialize");
        assert_eq!(back.key, piece.key);
        match back.piece() {
            Some(_) => same_dice(&back, piece),
            None => assert_eq!(back.bound(&Attributes::default()), piece.bound(&Attributes::default())),
        }
    }
    // Patch meshes too.
    let pts: Vec<[f32; 3]> = (0..7 * 7).map(|k| [(k % 7) as f32, (k / 7) as f32, 30.0 + (k % 3) as f32]).collect();
    let req = Request::PatchMesh {
        kind: "bicubic".into(),
        nu: 7,
        uwrap: "nonperiodic".into(),
        nv: 7,
        vwrap: "nonperiodic".into(),
        params: ParamList(vec![points(&pts), param("Os", Class::Varying, Type::Color, (0..27).map(|k| k as f32 / 27.0).collect())]),
    };
    let prims = build_one(&req, Mat4::IDENTITY);
    let mut kids = Vec::new();
    prims[0].split(&Camera::perspective(64, 64, 60.0), &mut kids);
    for piece in &kids {
        let back: Prim = postcard::from_bytes(&postcard::to_allocvec(piece).expect("serialize")).expect("deserialize");
        same_dice(&back, piece);
    }
}

fn transform_strategy() -> impl Strategy<Value = Mat4> {
    (-3.0f32..3.0, -3.0f32..3.0, -3.0f32..3.0, 0.0f32..6.3, 0.1f32..3.0, 5.0f32..40.0).prop_map(|(ax, ay, az, angle, s, z)| {
        let axis = Vec3::new(ax, ay, az).try_normalize().unwrap_or(Vec3::Y);
        Mat4::from_translation(Vec3::new(0.0, 0.0, z)) * Mat4::from_quat(Quat::from_axis_angle(axis, angle)) * Mat4::from_scale(Vec3::splat(s))
    })
}

fn quadric_strategy() -> impl Strategy<Value = Request> {
    let e = || ParamList(vec![]);
    (0usize..7, -2.0f32..2.0, -2.0f32..2.0, -2.0f32..2.0, -400.0f32..400.0, -400.0f32..400.0).prop_map(move |(kind, a, b, c, t, phi)| match kind {
        0 => Request::Sphere { radius: a, zmin: b, zmax: c, thetamax: t, params: e() },
        1 => Request::Cone { height: a, radius: b, thetamax: t, params: e() },
        2 => Request::Cylinder { radius: a, zmin: b, zmax: c, thetamax: t, params: e() },
        3 => Request::Hyperboloid { p1: [a, b, c], p2: [b, c * 0.5, a], thetamax: t, params: e() },
        4 => Request::Paraboloid { rmax: a, zmin: b, zmax: c, thetamax: t, params: e() },
        5 => Request::Disk { height: a, radius: b, thetamax: t, params: e() },
        _ => Request::Torus { major_radius: a, minor_radius: b, phimin: phi, phimax: phi * 0.3 + c * 50.0, thetamax: t, params: e() },
    })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    #[test]
    fn every_diced_point_of_a_random_patch_lies_in_its_bound(
        cps in prop::collection::vec(prop::array::uniform3(-5.0f32..5.0), 16),
        m in transform_strategy(),
        basis_name in prop::sample::select(vec!["bezier", "b-spline", "catmull-rom", "hermite"]),
    ) {
        let req = Request::Patch { kind: "bicubic".into(), params: ParamList(vec![points(&cps)]) };
        let prims = build_with(&req, m, basis_name, basis_name).expect("builds");
        let root = prims[0].bound(&Attributes::default());
        let cam = Camera::perspective(48, 36, 50.0);
        for (leaf, nu, nv) in leaves(prims, &cam, 64) {
            let g = diced(&leaf, nu, nv);
            assert_grid_in_bound(&leaf, &g);
            prop_assert!(g.p.iter().all(|q| root.contains_approx(*q, 1e-6)));
            prop_assert!(g.ng.iter().all(|n| n.is_finite() && n.length() > 0.0));
        }
    }

    #[test]
    fn every_diced_point_of_a_random_quadric_lies_in_its_bound(req in quadric_strategy(), m in transform_strategy()) {
        let prims = build_one(&req, m);
        let cam = Camera::perspective(40, 30, 60.0);
        let Some(root) = prims.first().map(|p| p.bound(&Attributes::default())) else { return Ok(()) };
        for (leaf, nu, nv) in leaves(prims, &cam, 64) {
            let g = diced(&leaf, nu, nv);
            assert_grid_in_bound(&leaf, &g);
            prop_assert!(g.p.iter().all(|q| root.contains_approx(*q, 1e-6)));
            prop_assert!(g.ng.iter().all(|n| n.is_finite() && n.length() > 0.0));
        }
    }

    #[test]
    fn random_star_polygons_triangulate_to_their_area_and_stay_in_bound(
        radii in prop::collection::vec(0.2f32..2.0, 3..24),
        m in transform_strategy(),
    ) {
        // Star-shaped about the origin: simple, often concave.
        let n = radii.len();
        let pts: Vec<[f32; 3]> = radii.iter().enumerate().map(|(i, r)| {
            let a = i as f32 / n as f32 * std::f32::consts::TAU;
            [r * a.cos(), r * a.sin(), 0.0]
        }).collect();
        let shoelace: f32 = (0..n).map(|i| {
            let (p, q) = (pts[i], pts[(i + 1) % n]);
            0.5 * (p[0] * q[1] - q[0] * p[1])
        }).sum();
        let s = m.transform_vector3(Vec3::X).length();
        let prims = build_one(&Request::Polygon { params: ParamList(vec![points(&pts)]) }, m);
        prop_assert!((mesh_area(&prims) - shoelace * s * s).abs() <= 1e-3 * shoelace * s * s, "{} vs {}", mesh_area(&prims), shoelace * s * s);
        let cam = Camera::perspective(40, 30, 60.0);
        let facing = m.transform_vector3(Vec3::Z).normalize();
        for (leaf, nu, nv) in leaves(prims, &cam, 64) {
            let g = diced(&leaf, nu, nv);
            assert_grid_in_bound(&leaf, &g);
            prop_assert!(g.ng.iter().all(|x| x.normalize().dot(facing) > 0.99), "normals keep the winding");
        }
    }
}

/// Found by `random_star_polygons_triangulate_to_their_area_and_stay_in_bound`: a star polygon
/// far from the camera triangulates into sliver triangles whose derivative cross products, from
/// rounded camera-space points, pointed 20° off the face. Pieces now take the face's plane normal.
#[test]
fn sliver_triangles_of_a_distant_star_polygon_keep_the_face_normal() {
    let radii = [1.5163877f32, 1.5236684, 1.0152094, 1.2427495, 0.7677744, 0.7200089, 0.2, 0.2, 0.444217, 0.20264222, 0.2, 0.2, 0.2, 0.2, 0.2, 1.7778248, 1.4185774, 1.3949736];
    let m = Mat4::from_cols(
        glam::Vec4::new(0.08206619, -0.043101728, 0.03751508, 0.0),
        glam::Vec4::new(0.022844791, 0.084926166, 0.047598977, 0.0),
        glam::Vec4::new(-0.0523761, -0.030492425, 0.07954217, 0.0),
        glam::Vec4::new(0.0, 0.0, 39.875954, 1.0),
    );
    let n = radii.len();
    let pts: Vec<[f32; 3]> = radii
        .iter()
        .enumerate()
        .map(|(i, r)| {
            let a = i as f32 / n as f32 * std::f32::consts::TAU;
            [r * a.cos(), r * a.sin(), 0.0]
        })
        .collect();
    let prims = build_one(&Request::Polygon { params: ParamList(vec![points(&pts)]) }, m);
    let facing = m.transform_vector3(Vec3::Z).normalize();
    let cam = Camera::perspective(40, 30, 60.0);
    let mut checked = 0;
    for (leaf, nu, nv) in leaves(prims, &cam, 64) {
        for ng in diced(&leaf, nu, nv).ng {
            assert!(ng.normalize().dot(facing) > 0.9999, "{ng} vs {facing}");
            checked += 1;
        }
    }
    assert!(checked > 0);
}

/// A 5×4 order-3×4 rational NURBS (a bumpy sheet with a repeated interior u knot) with a varying
/// colour, in front of the camera.
fn nurbs_sheet(weight: f32) -> Request {
    let (nu, nv) = (5usize, 4usize);
    let mut pw = Vec::new();
    for j in 0..nv {
        for i in 0..nu {
            let w = if (i + j) % 2 == 0 { 1.0 } else { weight };
            pw.extend([i as f32 * w, j as f32 * w, ((i * j) % 3) as f32 * 0.3 * w, w]);
        }
    }
    let uknot = vec![0.0, 0.0, 0.0, 1.0, 1.0, 2.0, 2.0, 2.0];
    let vknot = vec![0.0, 0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 1.0];
    // Segments: 3 in u (one of zero length) and 1 in v: varying is 4 × 2.
    let cs = param("Cs", Class::Varying, Type::Color, (0..8).flat_map(|k| [k as f32 / 8.0, 0.5, 1.0]).collect());
    Request::NuPatch {
        nu: nu as i32,
        uorder: 3,
        uknot,
        umin: 0.0,
        umax: 2.0,
        nv: nv as i32,
        vorder: 4,
        vknot,
        vmin: 0.0,
        vmax: 1.0,
        params: ParamList(vec![param("Pw", Class::Vertex, Type::HPoint, pw), cs]),
    }
}

/// A cube as a subdivision mesh with a crease and a facevarying st.
fn subdivision_cube() -> Request {
    let p = [[-1.0, -1.0, -1.0], [1.0, -1.0, -1.0], [1.0, 1.0, -1.0], [-1.0, 1.0, -1.0], [-1.0, -1.0, 1.0], [1.0, -1.0, 1.0], [1.0, 1.0, 1.0], [-1.0, 1.0, 1.0]];
    let verts = vec![0, 3, 2, 1, 4, 5, 6, 7, 0, 1, 5, 4, 1, 2, 6, 5, 2, 3, 7, 6, 3, 0, 4, 7];
    let st = param("st", Class::FaceVarying, Type::Float, (0..24).flat_map(|k| [(k % 4) as f32 / 4.0, (k / 4) as f32 / 6.0]).collect());
    let st = Param { decl: Some(Decl { class: Class::FaceVarying, ty: Type::Float, array: 2 }), ..st };
    Request::SubdivisionMesh {
        scheme: "catmull-clark".into(),
        nverts: vec![4; 6],
        verts,
        tags: vec!["crease".into()],
        nargs: vec![2, 1],
        intargs: vec![0, 1],
        floatargs: vec![2.5],
        params: ParamList(vec![points(&p), st]),
    }
}

#[test]
fn nurbs_and_subdivision_pieces_round_trip_the_wire_and_stay_in_their_bounds() {
    let cam = Camera::perspective(64, 64, 60.0);
    for (req, m) in [(nurbs_sheet(0.5), at_z(8.0)), (subdivision_cube(), at_z(6.0))] {
        let prims = build_one(&req, m);
        assert_eq!(prims.len(), 1);
        let root = prims[0].bound(&Attributes::default());
        // The whole group and every leaf survive the wire and dice identically.
        let bytes = postcard::to_allocvec(&prims[0]).expect("serialize");
        let back: Prim = postcard::from_bytes(&bytes).expect("deserialize");
        assert_eq!(back, prims[0]);
        let all = leaves(prims, &cam, 64);
        assert!(all.len() > 1);
        for (leaf, nu, nv) in &all {
            let bytes = postcard::to_allocvec(leaf).expect("serialize");
            let back: Prim = postcard::from_bytes(&bytes).expect("deserialize");
            same_dice(leaf, &back);
            let g = diced(leaf, *nu, *nv);
            let b = leaf.bound(&Attributes::default());
            assert!(g.p.iter().all(|q| b.contains_approx(*q, 1e-5) && root.contains_approx(*q, 1e-5)), "diced point outside its bound");
            assert!(g.ng.iter().chain(&g.n).all(|n| n.is_finite()));
        }
    }
}

#[test]
fn nurbs_with_repeated_interior_knots_and_zero_weights_gives_no_nan() {
    // Repeated interior knots: finite everywhere.
    let prims = build_one(&nurbs_sheet(0.25), at_z(8.0));
    let all = leaves(prims, &Camera::perspective(64, 64, 60.0), 64);
    for (leaf, nu, nv) in &all {
        let g = diced(leaf, *nu, *nv);
        assert!(g.p.iter().chain(&g.ng).all(|x| x.is_finite()));
    }
    // A zero (or negative) weight has no point: a clear error, never a NaN.
    let e = build_with(&nurbs_sheet(0.0), at_z(8.0), "bezier", "bezier").expect_err("zero weight");
    assert!(e.to_string().contains("weight"), "{e}");
    let e = build_with(&nurbs_sheet(-1.0), at_z(8.0), "bezier", "bezier").expect_err("negative weight");
    assert!(e.to_string().contains("weight"), "{e}");
}

/// A polygon without s, t takes them from its object-space x, y when its shaders may read them
/// (the attributes then keep the object transform); a triangle's u, v are the affine ones of
/// the parallelogram it is half of, so for a right triangle on the axes they equal x, y.
#[test]
fn polygons_take_s_t_from_object_x_y_and_triangles_affine_u_v() {
    let object = Mat4::from_translation(Vec3::new(0.5, -0.25, 6.0)) * Mat4::from_quat(Quat::from_rotation_y(0.3));
    let tri = Request::Polygon { params: ParamList(vec![points(&[[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [0.0, 2.0, 0.0]])]) };
    let prims = build_one(&tri, object);
    let attrs = Attributes { object_to_camera: Some(object.to_cols_array()), ..Attributes::default() };
    let mut g = Grid::default();
    prims[0].dice(4, 4, &attrs, &mut g);
    let to_object = object.inverse();
    for k in 0..g.len() {
        let p = to_object.transform_point3(g.p[k]);
        assert!((g.s[k] - p.x).abs() < 1e-4 && (g.t[k] - p.y).abs() < 1e-4, "s,t {} {} at object {p}", g.s[k], g.t[k]);
        assert!((2.0 * g.u[k] - p.x).abs() < 1e-4 && (2.0 * g.v[k] - p.y).abs() < 1e-4, "u,v {} {} at object {p}", g.u[k], g.v[k]);
    }
    // Without a shader that reads them, s, t stay the attribute defaults (the pieces' u, v).
    let mut plain = Grid::default();
    prims[0].dice(4, 4, &Attributes::default(), &mut plain);
    assert_eq!(plain.s[1], 0.25);
}

/// u and v run 0 → 1 over a whole PatchMesh (RISpec), so each of its patches covers its own
/// part of them; s, t default to them, and ∂P/∂u is per mesh unit.
#[test]
fn patch_mesh_u_v_span_the_whole_mesh() {
    let pts: Vec<[f32; 3]> = (0..6).map(|k| [(k % 3) as f32, (k / 3) as f32, 5.0]).collect();
    let req = Request::PatchMesh { kind: "bilinear".into(), nu: 3, uwrap: "nonperiodic".into(), nv: 2, vwrap: "nonperiodic".into(), params: ParamList(vec![points(&pts)]) };
    let cam = Camera::perspective(32, 32, 60.0);
    let mut spans = Vec::new();
    for (leaf, nu, nv) in leaves(build_one(&req, Mat4::IDENTITY), &cam, 256) {
        let g = diced(&leaf, nu, nv);
        for k in 0..g.len() {
            assert!((g.u[k] - g.p[k].x / 2.0).abs() < 1e-5, "u {} at x {}", g.u[k], g.p[k].x);
            assert!((g.s[k] - g.u[k]).abs() < 1e-6 && (g.t[k] - g.v[k]).abs() < 1e-6);
            assert!((g.dpdu[k] - Vec3::new(2.0, 0.0, 0.0)).length() < 1e-4, "{}", g.dpdu[k]);
        }
        spans.push(g.u.iter().copied().fold(f32::INFINITY, f32::min));
    }
    spans.sort_by(f32::total_cmp);
    assert_eq!(spans.first().copied(), Some(0.0));
    assert!(spans.iter().any(|&u| (u - 0.5).abs() < 1e-6), "the second patch starts at u = 0.5: {spans:?}");
}

/// Curves without N face along the camera's -z (Aqsis's default normal): each cross-section
/// lies at one depth, even for a curve running away from the eye.
#[test]
fn curves_without_normals_lie_across_the_view_direction() {
    let req = Request::Curves {
        kind: "linear".into(),
        nvertices: vec![2],
        wrap: "nonperiodic".into(),
        params: ParamList(vec![points(&[[2.0, -1.0, 4.0], [30.0, 30.0, 108.0]]), param("constantwidth", Class::Constant, Type::Float, vec![1.0])]),
    };
    let cam = Camera::perspective(64, 64, 60.0);
    for (leaf, nu, nv) in leaves(build_one(&req, Mat4::IDENTITY), &cam, 256) {
        let g = diced(&leaf, nu, nv);
        for row in g.p.chunks_exact(g.row()) {
            assert!(row.iter().all(|p| (p.z - row[0].z).abs() < 1e-3 * row[0].z), "a cross-section across depths: {row:?}");
        }
    }
}

#[test]
fn geometry_sphere_is_the_unit_sphere_with_the_requests_primitive_variables() {
    let view = Mat4::from_translation(Vec3::new(0.3, -0.2, 6.0));
    let cs = Param { name: "Cs".into(), decl: Some(Decl { class: Class::Constant, ty: Type::Color, array: 1 }), value: ParamValue::Float(vec![0.2, 0.4, 0.6]) };
    let geometry = build_one(&Request::Geometry { kind: "sphere".into(), params: ParamList(vec![cs.clone()]) }, view);
    let mut sphere = sphere(1.0, -1.0, 1.0, 360.0);
    if let Some(params) = sphere.geometry_params_mut() {
        params.0.push(cs);
    }
    let sphere = build_one(&sphere, view);
    assert_eq!(geometry.len(), 1);
    let (a, b) = (diced(&geometry[0], 6, 6), diced(&sphere[0], 6, 6));
    assert_eq!(a.p, b.p);
    assert_eq!(a.ng, b.ng);
    assert_eq!(format!("{:?}", geometry[0].shape), format!("{:?}", sphere[0].shape), "the same quadric and primitive variables");
}

/// Whatever the Orientation and the handedness of the transform, a blobby's geometric normals
/// point out of the implicit surface (as Aqsis draws them): the prman blobby examples render
/// in the default orientation, where they used to face inward and shade black.
#[test]
fn blobby_normals_point_outward_in_every_orientation() {
    let ellipsoid = Request::Blobby {
        nleaf: 1,
        code: vec![1001, 0],
        floats: vec![2.0, 0.0, 0.0, 0.0, 0.0, 2.0, 0.0, 0.0, 0.0, 0.0, 2.0, 0.0, 0.0, 0.0, 0.0, 1.0],
        strings: vec![],
        params: ParamList::default(),
    };
    let centre = Vec3::new(0.0, 0.0, 8.0);
    for mirror in [false, true] {
        for reverse_orientation in [false, true] {
            let m = Mat4::from_translation(centre) * Mat4::from_scale(Vec3::new(if mirror { -1.0 } else { 1.0 }, 1.0, 1.0));
            // The builder's rule: the flip is the transform's handedness against Orientation.
            let attrs = Attributes { flip_normals: (m.determinant() < 0.0) != reverse_orientation, ..Attributes::default() };
            let mut id = 0;
            let mut ctx =
                BuildCtx { object_to_camera: m, attrs: &attrs, attr_index: 0, ubasis: Mat4::IDENTITY, vbasis: Mat4::IDENTITY, ustep: 3, vstep: 3, next_id: &mut id, camera: None };
            let mut prims = Vec::new();
            build(&ellipsoid, &mut ctx, &mut prims).expect("builds");
            assert!(!prims.is_empty());
            let (mut outward, mut total) = (0, 0);
            for (prim, nu, nv) in leaves(prims, &Camera::perspective(64, 64, 40.0), 64) {
                let mut g = Grid::default();
                prim.dice(nu, nv, &attrs, &mut g);
                for k in 0..g.len() {
                    total += 1;
                    outward += usize::from(g.ng[k].dot(g.p[k] - centre) > 0.0);
                }
            }
            assert_eq!(outward, total, "mirror {mirror}, reversed {reverse_orientation}: {outward} of {total} normals point out");
        }
    }
}
