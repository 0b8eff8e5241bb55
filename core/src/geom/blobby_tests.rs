//! Tests of `Blobby`: the field, the polygonization, and its lazy regions (splits, bounds, the
//! wire).
#![allow(clippy::unwrap_used)]

use super::*;
use crate::geom::Prim;
use crate::shaded::PrimKey;

fn ctx_with<T>(f: impl FnOnce(&BuildCtx<'_>) -> T) -> T {
    let attrs = crate::attrs::Attributes::default();
    let mut id = 0;
    let ctx = BuildCtx {
        object_to_camera: Mat4::from_translation(Vec3::new(0.0, 0.0, 10.0)),
        attrs: &attrs,
        attr_index: 0,
        ubasis: Mat4::IDENTITY,
        vbasis: Mat4::IDENTITY,
        ustep: 3,
        vstep: 3,
        next_id: &mut id,
        camera: None,
    };
    f(&ctx)
}

fn set_build(nleaf: i32, code: &[i32], floats: &[f32], params: &ParamList) -> Result<Option<BlobbySet>, GeomError> {
    ctx_with(|ctx| build_set(nleaf, code, floats, params, ctx))
}

/// A set over `prog` with the lattice `lat` (no variables, camera space = object space).
fn set_over(prog: Program, lat: Lattice) -> BlobbySet {
    let reach = prog.leaves.iter().map(|&k| prog.supports[k].map_or(Region { lo: [0; 3], hi: [0; 3] }, |(l, h)| lat.reach(l, h))).collect();
    BlobbySet { prog, lattice: lat, object_to_camera: Mat4::IDENTITY, reversed: false, blended: Vec::new(), constants: Vec::new(), reach }
}

fn whole_mesh(set: &BlobbySet) -> MeshOut {
    polygonize(set, &set.whole(), &set.all_leaves())
}

fn sphere(x: f32, y: f32, z: f32, s: f32) -> [f32; 16] {
    [s, 0.0, 0.0, 0.0, 0.0, s, 0.0, 0.0, 0.0, 0.0, s, 0.0, x, y, z, 1.0]
}

/// Every edge shared by exactly two triangles, met in opposite directions. Vertices are named by
/// the lattice edge they lie on, so that it holds across regions, whose meshes are separate.
fn assert_closed(meshes: &[MeshOut]) {
    /// A mesh vertex: the lattice edge it lies on.
    type EdgeKey = (u64, u64);
    let mut edges: HashMap<(EdgeKey, EdgeKey), i32> = HashMap::new();
    for m in meshes {
        let mut edge_of = vec![(0, 0); m.positions.len()];
        for (&key, &v) in &m.by_edge {
            edge_of[v as usize] = key;
        }
        for t in &m.triangles {
            for k in 0..3 {
                let (a, b) = (edge_of[t[k] as usize], edge_of[t[(k + 1) % 3] as usize]);
                *edges.entry((a.min(b), a.max(b))).or_default() += if a < b { 1 } else { -1 };
            }
        }
    }
    assert!(edges.values().all(|&c| c == 0), "open or inconsistently wound mesh");
}

#[test]
fn a_lone_ellipsoid_is_a_sphere_of_half_its_matrix_radius() {
    let prog = decode(1, &[1001, 0], &sphere(0.0, 0.0, 0.0, 2.0)).unwrap();
    let set = set_over(prog, Lattice { origin: Vec3::splat(-2.0), cell: 0.05, cells: [80; 3] });
    let mesh = whole_mesh(&set);
    assert!(!mesh.triangles.is_empty());
    for (p, n) in mesh.positions.iter().zip(&mesh.normals) {
        assert!((p.length() - 1.0).abs() < 0.01, "vertex at radius {}", p.length());
        assert!(n.dot(p.normalize()) > 0.99, "normal not outward");
    }
    assert_closed(std::slice::from_ref(&mesh));
}

#[test]
fn operators_follow_rispec() {
    let two = [sphere(-0.4, 0.0, 0.0, 1.0), sphere(0.4, 0.0, 0.0, 1.0)].concat();
    let at = |code: &[i32], p: Vec3| {
        let prog = decode(2, code, &two).unwrap();
        let mut scratch = vec![0.0; prog.ops.len()];
        prog.field(p, &prog.leaves.clone(), &mut scratch)
    };
    let (a, b) = (falloff(0.64), falloff(0.0));
    let p = Vec3::new(0.4, 0.0, 0.0);
    assert!((at(&[1001, 0, 1001, 16, 0, 2, 0, 1], p) - (a + b)).abs() < 1e-6);
    assert!((at(&[1001, 0, 1001, 16, 1, 2, 0, 1], p) - a * b).abs() < 1e-6);
    assert!((at(&[1001, 0, 1001, 16, 2, 2, 0, 1], p) - b).abs() < 1e-6);
    assert!((at(&[1001, 0, 1001, 16, 3, 2, 0, 1], p) - a).abs() < 1e-6);
    assert!((at(&[1001, 0, 1001, 16, 4, 0, 1], p) - (a - b)).abs() < 1e-6);
    assert!((at(&[1001, 0, 1001, 16, 5, 0, 1], p) - a / b).abs() < 1e-6);
    assert!((at(&[1001, 0, 1001, 16, 6, 0, 7, 2], p) + a).abs() < 1e-6, "negate, then identity of it");
    // Without operators the leaves add up.
    assert!((at(&[1001, 0, 1001, 16], p) - (a + b)).abs() < 1e-6);
}

#[test]
fn a_repelling_plane_cuts_a_ball_at_z_zero_and_leaves_its_far_side() {
    // A ball of radius 0.75 centred 0.1 below the plane (repel.rib's blob and plane).
    let ball = sphere(0.0, 0.0, -0.1, 1.5);
    let floats = [ball.as_slice(), &[0.4, 0.01, 0.3, 0.08]].concat();
    let lat = Lattice { origin: Vec3::splat(-1.0), cell: 0.02, cells: [100; 3] };
    let z_range = |prog: Program| {
        let mesh = whole_mesh(&set_over(prog, lat));
        assert!(!mesh.triangles.is_empty() && mesh.positions.iter().all(|p| p.is_finite()));
        mesh.positions.iter().fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), p| (lo.min(p.z), hi.max(p.z)))
    };
    let (bottom, top) = z_range(decode(2, &[1001, 0, 1003, 0, 16, 0, 2, 0, 1], &floats).unwrap());
    let (alone_bottom, alone_top) = z_range(decode(1, &[1001, 0], &ball).unwrap());
    assert!((alone_top - 0.65).abs() < 0.03 && (alone_bottom + 0.85).abs() < 0.03, "the ball alone spans {alone_bottom}..{alone_top}");
    assert!(top < 0.0, "the blob reaches z = {top}, across the plane");
    assert!(top > -0.05, "the blob should reach up to the plane, reaches only {top}");
    assert!((bottom - alone_bottom).abs() < 1e-4, "beyond A the plane changes nothing: {bottom} against {alone_bottom}");
}

#[test]
fn bad_code_is_a_clear_error() {
    let m = sphere(0.0, 0.0, 0.0, 1.0);
    assert!(matches!(decode(1, &[1001, 0, 0, 2, 0, 5], &m), Err(GeomError::Invalid(e)) if e.contains("operand 5")));
    assert!(matches!(decode(2, &[1001, 0], &m), Err(GeomError::Invalid(e)) if e.contains("nleaf")));
    assert!(matches!(decode(1, &[1001, 4], &m), Err(GeomError::Invalid(e)) if e.contains("past")));
    assert!(matches!(decode(1, &[1001], &m), Err(GeomError::Invalid(_))));
    assert!(matches!(decode(1, &[1003, 0, 0], &[0.0; 4]), Err(GeomError::Invalid(e)) if e.contains("must be positive")));
    assert!(matches!(decode(1, &[1003, 0, 2], &[1.0; 4]), Err(GeomError::Invalid(e)) if e.contains("past")));
    assert!(matches!(decode(1, &[1001, 0, 99], &m), Err(GeomError::Invalid(e)) if e.contains("unknown opcode 99")));
    // A dynamic blob op is skipped (its field is 0), the rest of the program kept.
    let dbo = decode(2, &[1001, 0, 9000, 2, 0, 0, 0, 2, 0, 1], &m).unwrap();
    let mut scratch = vec![0.0; dbo.ops.len()];
    assert_eq!(dbo.field(Vec3::ZERO, &dbo.leaves.clone(), &mut scratch), 1.0);
    assert!(
        matches!(decode(1, &[1001, 0, 9000, 2, 0, 0, 0, 2, 0, 1], &m), Err(GeomError::Invalid(e)) if e.contains("nleaf is 1 but the code array has 2 leaves")),
        "a dynamic blob op is a leaf"
    );
    assert!(matches!(decode(1, &[1001, 0, 9000, 3, 0], &m), Err(GeomError::Invalid(e)) if e.contains("ends inside")));
    // What is drawn otherwise than asked is named, for the builder's located warnings.
    let strings = ["flat.zfile".to_string(), "dbo_plane".to_string()];
    let pref = Param { name: "Pref".into(), decl: Some(Decl { class: Class::Vertex, ty: Type::MPoint, array: 1 }), value: ParamValue::Float(vec![0.0; 16]) };
    let floats = [m.as_slice(), &[0.4, 0.01, 0.3, 0.08]].concat();
    let notes = notes(3, &[1001, 0, 1003, 0, 16, 9000, 2, 1, 0, 0, 3, 0, 1, 2], &floats, &strings, &ParamList(vec![pref]));
    assert_eq!(notes.len(), 3, "{notes:?}");
    assert!(notes[0].contains("flat.zfile") && notes[1].contains("dbo_plane") && notes[2].contains("Pref"), "{notes:?}");
    assert!(matches!(decode(1, &[1001, 0], &[0.0; 16]), Err(GeomError::Invalid(e)) if e.contains("singular")));
}

#[test]
fn segment_blobs_are_capsules() {
    let mut f = vec![-1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0];
    f.extend(sphere(0.0, 0.0, 0.0, 1.0));
    let prog = decode(1, &[1002, 0], &f).unwrap();
    let mut s = vec![0.0; 1];
    let lv = prog.leaves.clone();
    // On the axis and beside the middle: the same falloff of the distance to the segment.
    assert!((prog.field(Vec3::new(0.3, 0.5, 0.0), &lv, &mut s) - falloff(0.25)).abs() < 1e-6);
    assert!((prog.field(Vec3::new(1.5, 0.0, 0.0), &lv, &mut s) - falloff(0.25)).abs() < 1e-6);
}

/// Operators over `several_blobs`'s five leaves: max(add(0, 1, 2), 3) + 4.
const OPERATORS: &[i32] = &[0, 3, 0, 1, 2, 2, 2, 3, 5, 0, 2, 6, 4];

/// A small program of several blobs, a segment and vertex colours, as a built set.
fn several_blobs(code_tail: &[i32]) -> BlobbySet {
    let mut floats: Vec<f32> = [sphere(-0.7, 0.0, 0.0, 1.2), sphere(0.5, 0.2, 0.0, 1.0), sphere(0.0, 0.9, 0.3, 0.8), sphere(1.6, -0.8, 0.4, 0.6)].concat();
    floats.extend([-0.5, -0.8, -0.5, 0.8, -0.8, 0.5, 0.4]);
    floats.extend(sphere(0.0, 0.0, 0.0, 1.0));
    let mut code = vec![1001, 0, 1001, 16, 1001, 32, 1001, 48, 1002, 64];
    code.extend(code_tail);
    let cs = ParamList(vec![float_param("Cs", Class::Vertex, Type::Color, (0..15).map(|i| (i % 7) as f32 / 6.0).collect())]);
    let set = set_build(5, &code, &floats, &cs).unwrap().unwrap();
    assert!(set.lattice.blocks().iter().product::<usize>() > 8 * DICE_BLOCKS, "the lattice must split: {:?}", set.lattice);
    set
}

/// The regions a set splits into down to dicing size, as the renderer splits them.
fn dice_regions(set: &BlobbySet) -> Vec<(Region, Vec<u32>)> {
    let mut stack = vec![(set.whole(), set.all_leaves())];
    let mut out = Vec::new();
    while let Some((r, leaves)) = stack.pop() {
        if r.blocks() <= DICE_BLOCKS {
            out.push((r, leaves));
            continue;
        }
        for part in r.split() {
            let reaching = leaves_meeting(set, &leaves, &part);
            if !reaching.is_empty() {
                stack.push((part, reaching));
            }
        }
    }
    out
}

/// A triangle as its corners' position, normal and colour bits, rotated to start at its least
/// corner (keeps the winding).
fn triangle_bits(mesh: &MeshOut, t: &[u32; 3]) -> [Vec<u32>; 3] {
    let corner = |v: u32| {
        let v = v as usize;
        let mut bits: Vec<u32> = mesh.positions[v].to_array().into_iter().chain(mesh.normals[v].to_array()).map(f32::to_bits).collect();
        for var in &mesh.vars {
            bits.extend(var[v * 3..v * 3 + 3].iter().map(|f| f.to_bits()));
        }
        bits
    };
    let c = t.map(corner);
    let first = (0..3).min_by_key(|&k| c[k].clone()).unwrap_or(0);
    [c[first].clone(), c[(first + 1) % 3].clone(), c[(first + 2) % 3].clone()]
}

fn triangle_set(meshes: &[MeshOut]) -> Vec<[Vec<u32>; 3]> {
    let mut all: Vec<[Vec<u32>; 3]> = meshes.iter().flat_map(|m| m.triangles.iter().map(|t| triangle_bits(m, t))).collect();
    all.sort();
    all
}

#[test]
fn region_split_meshes_equal_the_whole_lattice_mesh() {
    // A plain sum, and the same blobs under operators (the general evaluation).
    for tail in [&[][..], OPERATORS] {
        let set = several_blobs(tail);
        let whole = whole_mesh(&set);
        assert!(whole.triangles.len() > 1000, "{} triangles", whole.triangles.len());
        let regions = dice_regions(&set);
        assert!(regions.len() > 4, "{} regions", regions.len());
        let parts: Vec<MeshOut> = regions.iter().map(|(r, l)| polygonize(&set, r, l)).collect();
        assert_eq!(triangle_set(&parts), triangle_set(std::slice::from_ref(&whole)), "program tail {tail:?}");
    }
}

#[test]
fn regions_meet_without_cracks() {
    let set = several_blobs(&[]);
    let parts: Vec<MeshOut> = dice_regions(&set).iter().map(|(r, l)| polygonize(&set, r, l)).collect();
    assert!(parts.len() > 4 && parts.iter().any(|m| !m.triangles.is_empty()));
    assert_closed(&parts);
}

#[test]
fn a_regions_bound_holds_its_mesh() {
    for tail in [&[][..], OPERATORS] {
        let mut set = several_blobs(tail);
        set.object_to_camera = Mat4::from_translation(Vec3::new(0.3, -0.2, 6.0)) * Mat4::from_rotation_y(0.4);
        for (r, l) in dice_regions(&set) {
            let b = set.bound(&r, &l);
            let Some(mesh) = set.dice_mesh(&r, &l) else { continue };
            for p in &mesh.points {
                assert!(p.cmpge(b.min).all() && p.cmple(b.max).all(), "{p} outside {b:?} of region {r:?}");
            }
        }
    }
}

/// A region's junk item carries only the leaves reaching it, and dices the same after the trip.
#[test]
fn a_blobby_region_round_trips_the_wire_with_only_its_leaves() {
    for tail in [&[][..], OPERATORS] {
        let set = Arc::new(several_blobs(tail));
        let whole = Prim { key: PrimKey::root(0), attr: 0, eye_splits: 0, shape: Shape::Blobby { set: set.clone(), region: set.whole(), leaves: Arc::new(set.all_leaves()) } };
        let whole_bytes = postcard::to_allocvec(&whole).unwrap().len();
        let mut smaller = 0;
        for (region, leaves) in dice_regions(&set) {
            let piece = Prim { shape: Shape::Blobby { set: set.clone(), region, leaves: Arc::new(leaves.clone()) }, ..whole.clone() };
            let bytes = postcard::to_allocvec(&piece).unwrap();
            smaller += usize::from(bytes.len() < whole_bytes);
            let back: Prim = postcard::from_bytes(&bytes).unwrap();
            let Shape::Blobby { set: got, region: r, leaves: l } = &back.shape else { panic!("a blobby region, not {:?}", back.shape) };
            assert_eq!(*r, region);
            assert_eq!(got.leaf_count(), if set.prog.sum_only { leaves.len() } else { got.leaf_count() });
            assert_eq!(got.dice_mesh(r, l), set.dice_mesh(&region, &leaves), "region {region:?}");
            assert_eq!(back.bound(&crate::attrs::Attributes::default()), piece.bound(&crate::attrs::Attributes::default()));
            // A second trip changes nothing.
            let again: Prim = postcard::from_bytes(&postcard::to_allocvec(&back).unwrap()).unwrap();
            assert_eq!(again, back);
        }
        assert!(smaller > 0, "no region travels smaller than the whole program");
    }
}

#[test]
fn vertex_colours_blend_by_field() {
    let two = [sphere(-0.6, 0.0, 0.0, 1.0), sphere(0.6, 0.0, 0.0, 1.0)].concat();
    let cs = ParamList(vec![float_param("Cs", Class::Vertex, Type::Color, vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0])]);
    let set = set_build(2, &[1001, 0, 1001, 16, 0, 2, 0, 1], &two, &cs).unwrap().unwrap();
    let mesh = whole_mesh(&set);
    assert!(!mesh.triangles.is_empty());
    // Red on the left blob's far side, green on the right's, both in between.
    for (p, c) in mesh.positions.iter().zip(mesh.vars[0].chunks(3)) {
        assert!((c[0] + c[1] - 1.0).abs() < 1e-5 && c[2] == 0.0, "{c:?} at {p}");
        if p.x < -0.9 {
            assert!(c[0] > 0.99, "{c:?} at {p}");
        }
    }
}

/// docs/numerics.md: 10,000 elements, no NaN, bounded lattice and bounded memory (each region's
/// temporary mesh is small), finishes.
#[test]
fn a_blobby_of_ten_thousand_elements_stays_finite_and_bounded() {
    let n = 10_000usize;
    let mut floats = Vec::with_capacity(n * 16);
    let mut code = Vec::with_capacity(n * 2 + n + 2);
    // Deterministic scatter (no randomness): a golden-ratio spiral in a unit cube.
    for i in 0..n {
        let t = i as f32 * 0.618_034;
        let (x, y, z) = (t.fract(), (t * 1.618_034).fract(), i as f32 / n as f32);
        floats.extend(sphere(x * 10.0, y * 10.0, z * 10.0, 0.3));
        code.extend([1001, (i * 16) as i32]);
    }
    code.extend([0, n as i32]);
    code.extend(0..n as i32);
    let set = set_build(n as i32, &code, &floats, &ParamList::default()).unwrap().unwrap();
    assert!(set.prog.sum_only);
    let (mut triangles, mut largest) = (0usize, 0usize);
    for (r, l) in dice_regions(&set) {
        let Some(mesh) = set.dice_mesh(&r, &l) else { continue };
        assert!(mesh.points.iter().all(|p| p.is_finite()));
        triangles += mesh.pieces.len();
        largest = largest.max(mesh.pieces.len());
    }
    assert!(triangles > 0 && triangles < 4_000_000, "{triangles} triangles");
    // A region of DICE_BLOCKS blocks of 8³ cells holds at most a few triangles a cell face.
    assert!(largest < DICE_BLOCKS * 6 * BLOCK * BLOCK * 4, "a region's mesh has {largest} pieces");
}

/// Every primitive holds a `Shape`: a region must not make them all larger (the scene memory
/// target of issue #2; a patch's piece is 28 bytes and a tag).
#[test]
fn a_blobby_region_makes_no_shape_larger() {
    assert!(size_of::<Shape>() <= 32, "Shape is {} bytes", size_of::<Shape>());
}
