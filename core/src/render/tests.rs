//! Forwarding tests: what a later bucket receives of a shaded grid (the piece of it that can
//! reach the bucket's samples) samples exactly as the whole grid would there.

use super::routing::{forward_pieces, last_bucket};
use super::*;
use crate::hider::{BucketHider, BucketPixels};
use crate::math::Rect;
use crate::shaded::PrimKey;
use crate::shaded::ShadedGrid;
use glam::Vec3;
use proptest::prelude::*;

/// A frame of 48×40 pixels with the given filter and bucket size, 3×3 samples.
fn frame(filter: &str, bucket: u32, transparency: bool) -> FrameSetup {
    let rib = format!("Format 48 40 1\nOption \"limits\" \"bucketsize\" [{bucket} {bucket}]\nPixelSamples 3 3\nPixelFilter {filter}\nWorldBegin\nWorldEnd\n");
    let scene = crate::scene::load_bytes("forward.rib", rib.as_bytes(), &crate::scene::LoadOptions::default()).expect("the test scene parses");
    let mut setup = scene.frames.into_iter().next().expect("one frame").setup;
    setup.hider.transparency = transparency;
    setup
}

#[derive(Default)]
struct Recorder(Vec<(BucketId, WorkItem)>);

impl BucketSink for Recorder {
    fn forward(&mut self, dest: BucketId, item: WorkItem) {
        self.0.push((dest, item));
    }
}

/// Shape of a test grid: micropolygons across and down, raster origin and size, rotation,
/// depth tilt (0: flat, so overlapping micropolygons tie).
#[derive(Clone, Copy, Debug)]
struct Shape {
    nu: u32,
    nv: u32,
    origin: (f32, f32),
    size: (f32, f32),
    angle: f32,
    tilt: f32,
}

fn grid(key: PrimKey, s: Shape, seed: u64, opacity: f32) -> ShadedGrid {
    let (sin, cos) = s.angle.sin_cos();
    let mut pos = Vec::new();
    let mut ci = Vec::new();
    for v in 0..=s.nv {
        for u in 0..=s.nu {
            let (a, b) = (s.size.0 * u as f32 / s.nu as f32, s.size.1 * v as f32 / s.nv as f32);
            pos.push(Vec3::new(s.origin.0 + a * cos - b * sin, s.origin.1 + a * sin + b * cos, 5.0 + s.tilt * (u + v) as f32));
            let h = crate::hider::mix64(seed ^ u64::from(v * 1000 + u));
            ci.push(Vec3::new((h & 0xff) as f32 / 255.0, ((h >> 8) & 0xff) as f32 / 255.0, ((h >> 16) & 0xff) as f32 / 255.0));
        }
    }
    let n = pos.len();
    // Some micropolygons culled (back-facing, say).
    let visible = (0..s.nu * s.nv).map(|m| !crate::hider::mix64(seed + u64::from(m)).is_multiple_of(7)).collect();
    let mut g = ShadedGrid {
        key,
        nu: s.nu,
        nv: s.nv,
        pos,
        ci,
        oi: if opacity < 1.0 { vec![Vec3::splat(opacity); n] } else { Vec::new() },
        aov: Vec::new(),
        visible,
        matte: false,
        smooth: seed.is_multiple_of(2),
        bound: Rect::EMPTY,
        first_mp: 0,
        mp_stride: s.nu,
        lod: None,
        solid: None,
        blur: None,
    };
    g.compute_bound();
    g
}

/// The bits of bucket `b` after sampling `grids` in order.
fn bucket_bits(setup: &FrameSetup, b: BucketId, grids: &[&ShadedGrid]) -> Vec<u32> {
    let (x0, y0, x1, y1) = setup.bucket_pixels(b);
    let mut h = BucketHider::new();
    h.begin(&setup.hider, x0, y0, x1, y1);
    for g in grids {
        h.sample(&setup.hider, g);
    }
    let mut out = BucketPixels::default();
    h.resolve(&setup.hider, &mut out);
    out.rgba.iter().flatten().chain(out.z.iter()).map(|v| v.to_bits()).collect()
}

fn shape() -> impl Strategy<Value = Shape> {
    (1u32..12, 1u32..12, (-6.0f32..44.0, -6.0f32..36.0), (1.0f32..40.0, 1.0f32..40.0), -0.8f32..0.8, prop_oneof![Just(0.0f32), -0.05f32..0.05])
        .prop_map(|(nu, nv, origin, size, angle, tilt)| Shape { nu, nv, origin, size, angle, tilt })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(96))]

    /// Every later bucket a grid reaches gets the piece of it that covers its samples: sampled
    /// there beside another grid (at the same depth when both are flat, under the same key when
    /// `same_key`, as saturated split paths give), the piece leaves the same bits as the whole
    /// grid; and a bucket that got nothing is one the whole grid leaves untouched.
    #[test]
    fn forwarded_pieces_sample_as_the_whole_grid(
        a in shape(),
        b in shape(),
        seed in any::<u64>(),
        filter in prop_oneof![Just("\"box\" 1 1"), Just("\"gaussian\" 2.5 2.5"), Just("\"catmull-rom\" 4 4"), Just("\"sinc\" 7 3")],
        bucket in prop_oneof![Just(4u32), Just(8), Just(16)],
        transparency in any::<bool>(),
        same_key in any::<bool>(),
    ) {
        let setup = frame(filter, bucket, transparency);
        let opacity = if transparency { 0.6 } else { 1.0 };
        let ka = PrimKey::root(3);
        let whole = grid(ka, a, seed, opacity);
        let other = grid(if same_key { ka } else { PrimKey::root(4) }, b, seed.rotate_left(17), opacity);
        let (rx, ry) = setup.hider.filter.radius();
        let Some(home) = home_bucket(&setup, &whole.bound.grown(rx, ry)) else { return Ok(()) };
        let last = last_bucket(&setup, &whole.bound.grown(rx, ry));
        let mut sink = Recorder::default();
        let mut stats = RenderStats::default();
        forward_pieces(&setup, home, &whole, &mut Vec::new(), &mut sink, &mut stats);
        prop_assert_eq!(stats.grids_forwarded as usize, sink.0.len());
        let (nx, ny) = setup.bucket_counts();
        for j in home.j..ny {
            for i in home.i..nx {
                let dest = BucketId::new(i, j);
                if dest == home {
                    continue;
                }
                let got: Vec<&ShadedGrid> = sink.0.iter().filter(|(d, _)| *d == dest).map(|(_, item)| match item {
                    WorkItem::Grid(g) => g,
                    WorkItem::Prim(_) => unreachable!("only grids are forwarded here"),
                }).collect();
                prop_assert!(got.len() <= 1, "one piece per bucket");
                prop_assert!(got.is_empty() || (i <= last.i && j <= last.j), "forwarded beyond the grid's reach");
                // In both orders: grids repeating a key *and* a micropolygon number tie for
                // good, and then arrival order decides, the same for a piece as for the whole.
                let before = bucket_bits(&setup, dest, &[&whole, &other]);
                let after = bucket_bits(&setup, dest, &[&other, &whole]);
                match got.first() {
                    Some(piece) => {
                        prop_assert!(piece.nu * piece.nv <= whole.nu * whole.nv);
                        prop_assert_eq!(&bucket_bits(&setup, dest, &[piece, &other]), &before, "bucket {}", dest);
                        prop_assert_eq!(&bucket_bits(&setup, dest, &[&other, piece]), &after, "bucket {}, other first", dest);
                    }
                    None => {
                        let alone = bucket_bits(&setup, dest, &[&other]);
                        prop_assert!(alone == before && alone == after, "bucket {} got nothing but the grid reaches it", dest);
                    }
                }
            }
        }
    }
}

#[test]
fn a_piece_keeps_its_vertices_visibility_and_micropolygon_numbers() {
    let s = Shape { nu: 5, nv: 4, origin: (0.0, 0.0), size: (10.0, 8.0), angle: 0.0, tilt: 0.0 };
    let whole = grid(PrimKey::root(1), s, 9, 0.5);
    let mut piece = ShadedGrid { pos: Vec::new(), ci: Vec::new(), oi: Vec::new(), aov: Vec::new(), visible: Vec::new(), blur: None, ..whole };
    whole.piece_into((2, 5), (1, 3), &mut piece);
    assert_eq!((piece.nu, piece.nv, piece.first_mp, piece.mp_stride), (3, 2, 7, 5));
    // Vertex (u, v) of the piece is vertex (u + 2, v + 1) of the whole.
    for v in 0..=2usize {
        for u in 0..=3usize {
            assert_eq!(piece.pos[v * 4 + u], whole.pos[(v + 1) * 6 + u + 2]);
            assert_eq!(piece.ci[v * 4 + u], whole.ci[(v + 1) * 6 + u + 2]);
            assert_eq!(piece.oi[v * 4 + u], whole.oi[(v + 1) * 6 + u + 2]);
        }
    }
    for m in 0..6usize {
        let (u, v) = (m % 3, m / 3);
        let there = (v + 1) * 5 + u + 2;
        assert_eq!(piece.diced_index(m), there as u32);
        assert_eq!(piece.visible[m], whole.visible[there]);
    }
    // A piece of a piece still counts in the grid as diced.
    let mut inner = piece.clone();
    piece.piece_into((1, 3), (1, 2), &mut inner);
    assert_eq!((inner.first_mp, inner.diced_index(1)), (13, 14));
    assert!(piece.indexing_ok() && inner.indexing_ok());
    assert!(piece.bound.min.x >= 4.0 - 1e-5 && piece.bound.max.x <= 10.0 + 1e-5);
}

/// The farm's junk and the in-process forwarding carry a grazing grid's few micropolygons, not
/// the whole grid.
#[test]
fn a_grid_grazing_the_next_bucket_forwards_only_the_columns_that_reach_it() {
    let setup = frame("\"box\" 1 1", 16, false);
    // 12 columns over x 2..14.5 in bucket (0, 0): only the last reaches x ≥ 16 − margin.
    let s = Shape { nu: 12, nv: 3, origin: (2.0, 2.0), size: (14.5, 6.0), angle: 0.0, tilt: 0.0 };
    let mut g = grid(PrimKey::root(1), s, 2, 1.0);
    g.visible.clear();
    let mut sink = Recorder::default();
    let mut stats = RenderStats::default();
    forward_pieces(&setup, BucketId::new(0, 0), &g, &mut Vec::new(), &mut sink, &mut stats);
    assert_eq!(sink.0.len(), 1);
    let (dest, WorkItem::Grid(piece)) = &sink.0[0] else { panic!("a grid") };
    assert_eq!(*dest, BucketId::new(1, 0));
    assert_eq!((piece.nu, piece.nv, piece.first_mp), (1, 3, 11));
    assert_eq!(stats.micropolygons_forwarded, 3);
}

/// Renders a 4×4 orthographic RIB world (a box filter one pixel wide, one sample per pixel) and
/// returns its float pixels.
fn render_world(world: &str) -> Vec<[f32; 4]> {
    let rib = format!("Format 4 4 1\nProjection \"orthographic\"\nScreenWindow -1 1 -1 1\nPixelSamples 1 1\nPixelFilter \"box\" 1 1\nWorldBegin\n{world}\nWorldEnd\n");
    let scene = crate::scene::load_bytes("clamp.rib", rib.as_bytes(), &crate::scene::LoadOptions::default()).expect("the test scene parses");
    assert!(scene.diagnostics.is_empty(), "{:?}", scene.diagnostics);
    let frame = scene.frames.into_iter().next().expect("one frame");
    let opts = local::LocalOptions { threads: 1, keep: frame::Keep::FloatImage, ..Default::default() };
    let r = local::render_frame(&frame.setup, frame.prims, &opts, &|_, _| {}).expect("renders");
    r.assembly.image.expect("a float image").rgba
}

fn square(z: f32) -> String {
    format!("Polygon \"P\" [-2 -2 {z}  2 -2 {z}  2 2 {z}  -2 2 {z}]")
}

#[test]
fn opacity_and_color_above_one_reach_the_shader_unclamped() {
    // constant: Ci = Os * Cs = 2 * (.5, .25, .1); an opaque surface keeps alpha 1.
    let px = render_world(&format!("Surface \"constant\"\nColor [0.5 0.25 0.1]\nOpacity [2 2 2]\n{}", square(1.0)));
    for p in &px {
        assert!((p[0] - 1.0).abs() < 1e-6 && (p[1] - 0.5).abs() < 1e-6 && (p[2] - 0.2).abs() < 1e-6, "{p:?}");
        assert_eq!(p[3], 1.0);
    }
    // Color above 1 too: (3, 2, 1) * Os 1.
    let px = render_world(&format!("Surface \"constant\"\nColor [3 2 1]\n{}", square(1.0)));
    assert!(px.iter().all(|p| p[..3] == [3.0, 2.0, 1.0] && p[3] == 1.0), "{:?}", px[0]);
}

#[test]
fn opacity_above_one_behind_a_transparent_surface_composites_as_opaque() {
    // Front: Os .5, Cs 1 → Ci .5. Behind: Os 2, Cs .25 → Ci .5 from the shader, and the hider
    // takes its coverage opacity as 1: colour .5 + (1 - .5) * .5 = .75, alpha 1.
    let world = format!(
        "Surface \"constant\"\nAttributeBegin\nColor [1 1 1]\nOpacity [0.5 0.5 0.5]\n{}\nAttributeEnd\nAttributeBegin\nColor [0.25 0.25 0.25]\nOpacity [2 2 2]\n{}\nAttributeEnd",
        square(1.0),
        square(2.0)
    );
    for p in render_world(&world) {
        assert!((p[0] - 0.75).abs() < 1e-6 && (p[3] - 1.0).abs() < 1e-6, "{p:?}");
    }
}

/// Renders a 64×64 perspective RIB world (2×2 samples, 16-pixel buckets, grids of at most 16
/// micropolygons, one thread; a matte surface in an ambient light) and returns its float image
/// and counters. Text before a line `WORLD` goes before the frame's options.
fn render_counted(world: &str) -> (crate::output::FrameImage, RenderStats) {
    let (options, world) = world.split_once("WORLD\n").unwrap_or(("", world));
    let rib = format!(
        "{options}Format 64 64 1\nOption \"limits\" \"bucketsize\" [16 16] \"gridsize\" [16]\nPixelSamples 2 2\nProjection \"perspective\" \"fov\" [40]\nWorldBegin\nSurface \"matte\"\nLightSource \"ambientlight\" 1 \"intensity\" [1]\n{world}\nWorldEnd\n"
    );
    let scene = crate::scene::load_bytes("cull.rib", rib.as_bytes(), &crate::scene::LoadOptions::default()).expect("the test scene parses");
    assert!(scene.diagnostics.is_empty(), "{:?}", scene.diagnostics);
    let frame = scene.frames.into_iter().next().expect("one frame");
    let opts = local::LocalOptions { threads: 1, keep: frame::Keep::FloatImage, ..Default::default() };
    let r = local::render_frame(&frame.setup, frame.prims, &opts, &|_, _| {}).expect("renders");
    (r.assembly.image.expect("a float image"), r.stats)
}

/// Bit-exact equality of two float images (colour, alpha and depth).
fn same_image(a: &crate::output::FrameImage, b: &crate::output::FrameImage) -> bool {
    let bits = |i: &crate::output::FrameImage| (i.rgba.iter().flatten().map(|c| c.to_bits()).collect::<Vec<_>>(), i.z.iter().map(|z| z.to_bits()).collect::<Vec<_>>());
    bits(a) == bits(b)
}

/// An opaque wall at z 4 filling the view.
const WALL: &str = "Polygon \"P\" [-4 -4 4  4 -4 4  4 4 4  -4 4 4]";
/// A sphere at z 8, behind [`WALL`]; `{cull}` stands for an attribute line of its own.
const SPHERE: &str = "AttributeBegin\n{cull}\nTranslate 0 0 8\nSphere 2 -2 2 360\nAttributeEnd";

#[test]
fn cull_hidden_0_shades_the_pieces_occlusion_culling_drops_and_leaves_the_image_bit_identical() {
    let hidden_sphere = |all: &str, sphere: &str| render_counted(&format!("{all}\n{WALL}\n{}", SPHERE.replace("{cull}", sphere)));
    let keep = "Attribute \"cull\" \"hidden\" 0";
    let (culled, culled_stats) = hidden_sphere("", "");
    let (kept, kept_stats) = hidden_sphere(keep, "");
    assert!(culled_stats.prims_occluded > 0, "the sphere's pieces are culled by default: {culled_stats:?}");
    assert_eq!(kept_stats.prims_occluded, 0, "none is culled with \"hidden\" 0");
    assert!(kept_stats.grids > culled_stats.grids, "the sphere is diced and shaded: {} grids against {}", kept_stats.grids, culled_stats.grids);
    assert!(same_image(&culled, &kept), "the z-buffer still hides the sphere");
    // Per primitive: set on the sphere alone it keeps the sphere; on the wall alone, nothing.
    let (sphere_kept, sphere_stats) = hidden_sphere("", keep);
    assert_eq!((sphere_stats.prims_occluded, sphere_stats.grids), (0, kept_stats.grids));
    assert!(same_image(&culled, &sphere_kept));
    let (_, wall_stats) = render_counted(&format!("AttributeBegin\n{keep}\n{WALL}\nAttributeEnd\n{}", SPHERE.replace("{cull}", "")));
    assert_eq!((wall_stats.prims_occluded, wall_stats.grids), (culled_stats.prims_occluded, culled_stats.grids));
}

/// With `Sides 1`: a square at z 6 wound to face away from the eye, and a sphere at z 8 beside
/// it (its far half faces away).
const BACK_FACING: &str = "Option \"reyes\" \"occlusionculling\" [0]\nWORLD\nSides 1\nPolygon \"P\" [-2 -1 6  -0.2 -1 6  -0.2 1 6  -2 1 6]\nAttributeBegin\nTranslate 1.2 0 8\nSphere 1 -1 1 360\nAttributeEnd";

#[test]
fn cull_backfacing_0_shades_grids_sides_1_does_not_draw_and_leaves_the_image_bit_identical() {
    let (culled, culled_stats) = render_counted(BACK_FACING);
    let (kept, kept_stats) = render_counted(&BACK_FACING.replace("WORLD\n", "WORLD\nAttribute \"cull\" \"backfacing\" 0\n"));
    assert!(culled_stats.grids_backfacing > 0, "wholly back-facing grids are not shaded by default: {culled_stats:?}");
    assert_eq!(kept_stats.grids_backfacing, 0, "every grid is shaded with \"backfacing\" 0");
    assert_eq!(kept_stats.grids, culled_stats.grids, "the same grids are diced either way");
    assert!(same_image(&culled, &kept), "Sides 1 still draws no back face");
    // The square draws nothing (it faces away); the sphere draws its near half.
    let left: f32 = culled.rgba.chunks(64).flat_map(|row| &row[..16]).map(|p| p[3]).sum();
    let all: f32 = culled.rgba.iter().map(|p| p[3]).sum();
    assert_eq!(left, 0.0, "the back-facing square is not drawn");
    assert!(all > 20.0, "the sphere is drawn: coverage {all}");
    // Two-sided, nothing is culled and the square is drawn.
    let (two, two_stats) = render_counted(&BACK_FACING.replace("Sides 1", "Sides 2"));
    assert_eq!(two_stats.grids_backfacing, 0);
    assert!(two.rgba.chunks(64).flat_map(|row| &row[..16]).map(|p| p[3]).sum::<f32>() > 10.0, "a two-sided square is drawn");
}
