//! Joined grids against the pieces diced alone: the same vertices, the same shading, the same
//! samples. `Option "limits" "gridsize" [1]` makes every piece its own 1×1 grid (no group of two
//! fits), so a scene of sub-micropolygon faces rendered with it and with the default size must
//! give the same bits.

use super::*;
use crate::geom::{Prim, Shape};
use crate::render::{RenderStats, frame, local};
use crate::shaded::PrimKey;
use glam::Vec3;
use proptest::prelude::*;

/// A compiled surface reading every grid-topology builtin: derivatives of s, t, u, v, the
/// normal from P's derivatives, the area, and `random()` (seeded per grid).
const PROBE_SL: &str = "surface probe() {
    normal Nc = normalize(calculatenormal(P));
    float a = area(P);
    Ci = color(abs(Du(s)) + abs(Dv(t)) + abs(Du(u) * Dv(v)), random(), abs(xcomp(Nc)) + abs(ycomp(Nc)) + a);
    Oi = Os;
}
";

/// Renders `world` in a 48×48 frame with `options` (and the probe shader beside it), the
/// grid-size limit `grid_size`: the float pixels (colour, alpha, depth) and the counters.
fn render(options: &str, world: &str, grid_size: u32) -> (Vec<[f32; 4]>, Vec<f32>, RenderStats) {
    let dir = tempfile::tempdir().expect("tempdir");
    std::fs::write(dir.path().join("probe.sl"), PROBE_SL).expect("write the shader");
    let rib = format!(
        "Format 48 48 1\nPixelSamples 3 3\nOption \"limits\" \"gridsize\" [{grid_size}]\n{options}\nProjection \"perspective\" \"fov\" 40\n\
         WorldBegin\nLightSource \"distantlight\" 1 \"from\" [0 0 0] \"to\" [0.3 -0.4 1]\nLightSource \"ambientlight\" 2 \"intensity\" [0.2]\n{world}\nWorldEnd\n"
    );
    let path = dir.path().join("joined.rib");
    std::fs::write(&path, rib).expect("write the scene");
    let scene = crate::scene::load(&path, &crate::scene::LoadOptions::default()).expect("the test scene parses");
    assert!(scene.diagnostics.is_empty(), "{:?}", scene.diagnostics);
    let frame = scene.frames.into_iter().next().expect("one frame");
    let opts = local::LocalOptions { threads: 1, keep: frame::Keep::FloatImage, ..Default::default() };
    let r = local::render_frame(&frame.setup, frame.prims, &opts, &|_, _| {}).expect("renders");
    let image = r.assembly.image.expect("a float image");
    (image.rgba, image.z, r.stats)
}

/// A closed lat-long sphere of `n` bands as a PointsPolygons of quads with triangles at the
/// poles, about `radius` wide at depth 10, with varying Cs and facevarying N (each face's corner
/// normals tilted a little, so the facevarying values differ between faces sharing a vertex).
fn sphere_mesh(n: usize, radius: f32) -> String {
    let (rings, segs) = (n, 2 * n);
    let mut p = Vec::new();
    let mut cs = Vec::new();
    for r in 0..=rings {
        let phi = std::f32::consts::PI * r as f32 / rings as f32;
        for s in 0..segs {
            let theta = std::f32::consts::TAU * s as f32 / segs as f32;
            let d = Vec3::new(phi.sin() * theta.cos(), phi.cos(), phi.sin() * theta.sin());
            p.push(d * radius + Vec3::new(0.0, 0.0, 10.0));
            cs.push(Vec3::new(0.5 + 0.5 * d.x, 0.5 + 0.5 * d.y, 0.5 + 0.5 * d.z));
        }
    }
    let vertex = |r: usize, s: usize| r * segs + s % segs;
    let (mut nverts, mut verts, mut normals) = (Vec::new(), Vec::new(), Vec::new());
    for r in 0..rings {
        for s in 0..segs {
            let quad = [vertex(r, s), vertex(r, s + 1), vertex(r + 1, s + 1), vertex(r + 1, s)];
            // Poles: one corner of the quad is the pole repeated; keep a triangle.
            let corners: Vec<usize> = if r == 0 {
                vec![quad[0], quad[2], quad[3]]
            } else if r + 1 == rings {
                vec![quad[0], quad[1], quad[2]]
            } else {
                quad.to_vec()
            };
            nverts.push(corners.len());
            for (k, &c) in corners.iter().enumerate() {
                verts.push(c);
                let tilt = 0.05 * ((r * 7 + s * 3 + k) % 5) as f32;
                normals.push((p[c] - Vec3::new(0.0, 0.0, 10.0)).normalize() + Vec3::new(tilt, -tilt, 0.0));
            }
        }
    }
    let join = |v: &[Vec3]| v.iter().map(|x| format!("{} {} {}", x.x, x.y, x.z)).collect::<Vec<_>>().join(" ");
    let ints = |v: &[usize]| v.iter().map(|x| x.to_string()).collect::<Vec<_>>().join(" ");
    format!("PointsPolygons [{}] [{}] \"P\" [{}] \"varying color Cs\" [{}] \"facevarying normal N\" [{}]", ints(&nverts), ints(&verts), join(&p), join(&cs), join(&normals))
}

fn same_bits(a: &[[f32; 4]], b: &[[f32; 4]]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.iter().zip(y).all(|(p, q)| p.to_bits() == q.to_bits()))
}

fn same_depths(a: &[f32], b: &[f32]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(p, q)| p.to_bits() == q.to_bits())
}

/// The sphere's pieces are all smaller than a micropolygon (ShadingRate 16: four pixels
/// across): joined, they take a few grids; alone, one each; the pixels are the same bits under
/// every mode of the hider and with the built-in and compiled shaders.
#[test]
fn a_joined_grid_of_sub_micropolygon_faces_renders_the_same_bits_as_its_pieces_alone() {
    let mesh = sphere_mesh(24, 1.5);
    let cases = [
        ("plastic, one-sided", "", "Sides 1\nSurface \"plastic\""),
        ("probe shader (Du, Dv, calculatenormal, area, random)", "", "Sides 2\nSurface \"probe\""),
        ("semi-transparent (visible-point lists)", "", "Sides 2\nOpacity [0.5 0.5 0.5]\nSurface \"plastic\""),
        ("matte", "", "Matte 1\nSurface \"plastic\""),
        ("depth of field", "DepthOfField 2.8 0.2 10", "Surface \"plastic\""),
    ];
    for (what, options, attrs) in cases {
        let world = format!("ShadingRate 16\n{attrs}\n{mesh}");
        let (joined, joined_z, js) = render(options, &world, 256);
        let (alone, alone_z, als) = render(options, &world, 1);
        assert!(joined.iter().any(|p| p[3] > 0.0) || joined_z.iter().any(|z| z.is_finite()), "{what}: the sphere is drawn");
        assert!(same_bits(&joined, &alone), "{what}: colours differ");
        assert!(same_depths(&joined_z, &alone_z), "{what}: depths differ");
        // Alone, pieces hidden behind nearer ones may be culled before dicing; joined, the
        // group is shaded whole unless it is all hidden.
        assert!(js.micropolygons >= als.micropolygons, "{what}: {} micropolygons joined against {} alone", js.micropolygons, als.micropolygons);
        assert!(js.grids * 20 < als.grids, "{what}: {} grids joined against {} alone", js.grids, als.grids);
    }
}

/// A moving mesh: every motion key dices the same joined layout, and the blurred pixels are
/// those of the pieces diced alone.
#[test]
fn a_moving_joined_grid_blurs_like_its_pieces_alone() {
    let (a, b) = (sphere_mesh(16, 1.2), sphere_mesh(16, 1.25));
    let world = format!("ShadingRate 16\nSurface \"plastic\"\nMotionBegin [0 1]\n{a}\n{b}\nMotionEnd");
    let (joined, joined_z, js) = render("Shutter 0 1", &world, 256);
    let (alone, alone_z, als) = render("Shutter 0 1", &world, 1);
    assert!(same_bits(&joined, &alone) && same_depths(&joined_z, &alone_z), "blurred pixels differ");
    assert!(js.grids * 20 < als.grids, "{} grids joined against {} alone", js.grids, als.grids);
}

/// A mesh whose faces are bigger than a micropolygon is not joined: its groups split to single
/// pieces as before.
#[test]
fn coarse_faces_are_not_joined() {
    let mesh = sphere_mesh(6, 1.5);
    let world = format!("ShadingRate 1\nSurface \"plastic\"\n{mesh}");
    let (_, _, stats) = render("", &world, 256);
    let prims = crate::scene::load_bytes(
        "coarse.rib",
        format!("Format 48 48 1\nProjection \"perspective\" \"fov\" 40\nWorldBegin\n{mesh}\nWorldEnd\n").as_bytes(),
        &crate::scene::LoadOptions::default(),
    )
    .expect("parses")
    .frames
    .remove(0)
    .prims;
    let Shape::Faces { count, .. } = &prims[0].shape else { panic!("a mesh") };
    assert!(stats.grids >= u64::from(*count) / 2, "{} grids for {count} coarse pieces", stats.grids);
}

/// The vertices of a joined grid are each piece's own 1×1 grid, bit for bit, four by four.
#[test]
fn a_joined_grid_holds_each_piece_as_diced_alone() {
    let rib = format!("Format 48 48 1\nProjection \"perspective\" \"fov\" 40\nWorldBegin\n{}\nWorldEnd\n", sphere_mesh(5, 1.5));
    let mut frames = crate::scene::load_bytes("mesh.rib", rib.as_bytes(), &crate::scene::LoadOptions::default()).expect("parses").frames;
    let prim = frames.remove(0).prims.remove(0);
    let Shape::Faces { mesh, count, .. } = &prim.shape else { panic!("a mesh") };
    let attrs = Attributes::default();
    let mut grid = Grid::default();
    dice(mesh, 0, *count, &attrs, &mut grid);
    assert_eq!((grid.nu, grid.nv, grid.block_rows), (1, grid_rows(*count) as usize, ROWS_PER_PIECE));
    let mut alone = Grid::default();
    for k in 0..*count as usize {
        let piece = Prim { key: PrimKey::root(0), attr: 0, eye_splits: 0, shape: Shape::Face { mesh: mesh.clone(), index: k as u32, range: ParamRange::UNIT } };
        piece.dice(1, 1, &attrs, &mut alone);
        let at = 4 * k..4 * k + 4;
        let bits = |v: &[Vec3]| v.iter().flat_map(|x| x.to_array().map(f32::to_bits)).collect::<Vec<_>>();
        for (name, joined, own) in [
            ("P", &grid.p, &alone.p),
            ("N", &grid.n, &alone.n),
            ("Ng", &grid.ng, &alone.ng),
            ("dPdu", &grid.dpdu, &alone.dpdu),
            ("dPdv", &grid.dpdv, &alone.dpdv),
            ("Cs", &grid.cs, &alone.cs),
        ] {
            assert_eq!(bits(&joined[at.clone()]), bits(own), "piece {k}: {name}");
        }
        for (name, joined, own) in [("u", &grid.u, &alone.u), ("v", &grid.v, &alone.v), ("s", &grid.s, &alone.s), ("t", &grid.t, &alone.t)] {
            assert_eq!(joined[at.clone()].iter().map(|x| x.to_bits()).collect::<Vec<_>>(), own.iter().map(|x| x.to_bits()).collect::<Vec<_>>(), "piece {k}: {name}");
        }
    }
    // Join rows are every second one.
    assert!((0..grid.nv).all(|iv| grid.is_join_row(iv) == (iv % 2 == 1)));
}

/// A group too big for one grid, or with one piece that needs more than 1×1, is split.
#[test]
fn a_group_is_joined_only_when_every_piece_dices_one_by_one_and_it_fits() {
    let rib = format!("Format 48 48 1\nProjection \"perspective\" \"fov\" 40\nWorldBegin\n{}\nWorldEnd\n", sphere_mesh(8, 1.5));
    let mut frames = crate::scene::load_bytes("mesh.rib", rib.as_bytes(), &crate::scene::LoadOptions::default()).expect("parses").frames;
    let f = frames.remove(0);
    let Shape::Faces { mesh, count, .. } = &f.prims[0].shape else { panic!("a mesh") };
    let cam = &f.setup.camera;
    let coarse = Attributes { shading_rate: 64.0, ..Attributes::default() };
    assert_eq!(decide(mesh, 0, *count, cam, &coarse, 1024), Decision::Dice { nu: 1, nv: grid_rows(*count) });
    assert_eq!(decide(mesh, 0, *count, cam, &coarse, 2 * *count - 2), Decision::Split, "one piece too many for the grid");
    let fine = Attributes { shading_rate: 0.01, ..Attributes::default() };
    assert_eq!(decide(mesh, 0, *count, cam, &fine, 1024), Decision::Split, "pieces bigger than a micropolygon");
}

fn tiny_triangles() -> impl Strategy<Value = Vec<[f32; 9]>> {
    let corner = || (-1.2f32..1.2, -1.2f32..1.2, -0.3f32..0.3);
    let triangle = (-1.5f32..1.5, -1.5f32..1.5, 9.0f32..11.0, corner(), corner(), corner()).prop_map(|(cx, cy, cz, a, b, c)| {
        // Centres within the middle of the frame, corners within about a pixel of them.
        let (x, y) = (cx, cy);
        [x + 0.05 * a.0, y + 0.05 * a.1, cz + a.2, x + 0.05 * b.0, y + 0.05 * b.1, cz + b.2, x + 0.05 * c.0, y + 0.05 * c.1, cz + c.2]
    });
    proptest::collection::vec(triangle, 2..60)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]
    /// Random meshes of tiny, overlapping, criss-crossing triangles (sub-micropolygon at
    /// ShadingRate 16): joined or alone, the same samples are covered with the same colours.
    #[test]
    fn random_tiny_meshes_cover_the_same_samples_joined_or_alone(tris in tiny_triangles()) {
        let p: Vec<String> = tris.iter().flatten().map(|v| v.to_string()).collect();
        let nverts = vec!["3"; tris.len()].join(" ");
        let verts: Vec<String> = (0..3 * tris.len()).map(|i| i.to_string()).collect();
        let world = format!("ShadingRate 16\nSides 2\nSurface \"plastic\"\nPointsPolygons [{nverts}] [{}] \"P\" [{}]", verts.join(" "), p.join(" "));
        let (joined, joined_z, _) = render("", &world, 256);
        let (alone, alone_z, _) = render("", &world, 1);
        prop_assert!(same_bits(&joined, &alone));
        prop_assert!(same_depths(&joined_z, &alone_z));
    }
}
