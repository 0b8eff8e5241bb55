//! Curves: coverage against the analytic strip area, continuity of sub-pixel hair, joints that
//! share their edges exactly, extreme widths, the wire form.

use super::*;
use crate::geom::{Prim, Shape};
use crate::render::{frame, local};
use proptest::prelude::*;

/// Renders a `size`² orthographic frame where one unit is one pixel (origin at the centre,
/// y up), white constant shading, and returns its float pixels.
fn render_ortho(size: u32, samples: u32, filter: &str, world: &str) -> Vec<[f32; 4]> {
    let h = size as f32 / 2.0;
    let rib = format!(
        "Format {size} {size} 1\nProjection \"orthographic\"\nScreenWindow {} {h} {} {h}\nPixelSamples {samples} {samples}\nPixelFilter {filter}\nWorldBegin\nSurface \"constant\"\n{world}\nWorldEnd\n",
        -h, -h
    );
    let scene = crate::scene::load_bytes("curves.rib", rib.as_bytes(), &crate::scene::LoadOptions::default()).expect("the test scene parses");
    assert!(scene.diagnostics.is_empty(), "{:?}", scene.diagnostics);
    let frame = scene.frames.into_iter().next().expect("one frame");
    let opts = local::LocalOptions { threads: 1, keep: frame::Keep::FloatImage, ..Default::default() };
    local::render_frame(&frame.setup, frame.prims, &opts, &|_, _| {}).expect("renders").assembly.image.expect("a float image").rgba
}

fn line(a: (f32, f32), b: (f32, f32), width: f32) -> String {
    format!("Curves \"linear\" [2] \"nonperiodic\" \"P\" [{} {} 1  {} {} 1] \"constantwidth\" [{width}]", a.0, a.1, b.0, b.1)
}

fn total_alpha(px: &[[f32; 4]]) -> f64 {
    px.iter().map(|p| f64::from(p[3])).sum()
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]

    /// A straight ribbon of any width and direction covers its rectangle's area (width ×
    /// length, in pixels), widened below a pixel or not.
    #[test]
    fn curve_coverage_matches_analytic_strip_area(width in 0.05f32..6.0, angle in 0.0f32..std::f32::consts::PI, length in 20.0f32..40.0) {
        let (s, c) = angle.sin_cos();
        let (dx, dy) = (0.5 * length * c, 0.5 * length * s);
        let px = render_ortho(64, 4, "\"box\" 1 1", &line((-dx + 0.3, -dy + 0.1), (dx + 0.3, dy + 0.1), width));
        let area = f64::from(width * length);
        let got = total_alpha(&px);
        // Stratified samples along the two long edges: a few samples' worth of noise.
        let tol = 0.03 * area + 0.5;
        prop_assert!((got - area).abs() < tol, "width {width} angle {angle}: area {area}, covered {got}");
    }
}

/// Hair of a tenth of a pixel, nearly horizontal, with 2×2 samples: every pixel column it
/// crosses gets about a tenth of coverage, none nothing (no dotted line).
#[test]
fn sub_pixel_hair_is_continuous_not_dotted() {
    let px = render_ortho(64, 2, "\"gaussian\" 2 2", &line((-28.0, -3.0), (28.0, 4.0), 0.1));
    let columns: Vec<f32> = (8..56).map(|x| (0..64).map(|y| px[y * 64 + x][3]).sum()).collect();
    for (x, column) in columns.iter().enumerate() {
        assert!((0.06..0.14).contains(column), "column {}: coverage {column}", x + 8);
    }
    // Without widening the same hair would hit samples only here and there.
    let area = 0.1 * (56.0f64.powi(2) + 49.0).sqrt();
    assert!((total_alpha(&px) - area).abs() < 0.15 * area);
}

const ZIGZAG: [(f32, f32); 5] = [(-24.0, -10.0), (-12.0, 10.0), (0.0, -10.0), (12.0, 10.0), (24.0, -10.0)];

/// The zigzag as a linear curve 6 units wide, joined as `join` says, rendered 64² (3×3 samples).
fn zigzag(join: &str) -> Vec<[f32; 4]> {
    let p: Vec<String> = ZIGZAG.iter().map(|(x, y)| format!("{x} {y} 1")).collect();
    let world = format!("Attribute \"reyes\" \"linearjoin\" \"{join}\"\nCurves \"linear\" [{}] \"nonperiodic\" \"P\" [{}] \"constantwidth\" [6]", ZIGZAG.len(), p.join(" "));
    render_ortho(64, 3, "\"box\" 1 1", &world)
}

/// A zigzag polyline with right-angle bends: with mitered joints every pixel well inside the
/// segments' rectangles or the round joins at interior vertices is fully covered, so the joints
/// leave no crack.
#[test]
fn mitered_linear_joints_leave_no_crack() {
    let pts = ZIGZAG;
    let width = 6.0;
    let px = zigzag("miter");
    // Distance to a segment's rectangle axis (infinite beyond its square ends).
    let dist = |q: (f32, f32), a: (f32, f32), b: (f32, f32)| {
        let (ax, ay, bx, by) = (q.0 - a.0, q.1 - a.1, b.0 - a.0, b.1 - a.1);
        let len2 = bx * bx + by * by;
        let t = (ax * bx + ay * by) / len2;
        // A pixel from the square ends (which cut pixels partly).
        let margin = 1.0 / len2.sqrt();
        if (margin..=1.0 - margin).contains(&t) { ((ax - t * bx).powi(2) + (ay - t * by).powi(2)).sqrt() } else { f32::INFINITY }
    };
    let joint = |q: (f32, f32)| pts[1..pts.len() - 1].iter().map(|v| ((q.0 - v.0).powi(2) + (q.1 - v.1).powi(2)).sqrt()).fold(f32::INFINITY, f32::min);
    let mut checked = 0;
    for y in 0..64 {
        for x in 0..64 {
            // Pixel centre in world units (y up).
            let q = (x as f32 + 0.5 - 32.0, 32.0 - (y as f32 + 0.5));
            let d = pts.windows(2).map(|w| dist(q, w[0], w[1])).fold(joint(q), f32::min);
            if d < 0.5 * width - 1.0 {
                checked += 1;
                assert!(px[y * 64 + x][3] > 0.999, "crack at pixel ({x}, {y}): alpha {}", px[y * 64 + x][3]);
            }
        }
    }
    assert!(checked > 300, "{checked}");
}

/// By default (as Aqsis draws them) each segment of a linear curve is its own strip: the outer
/// side of a bend is notched where the miter would fill it, and everything else is the same.
#[test]
fn linear_segments_by_default_are_strips_square_to_their_own_direction() {
    let (segments, miter) = (
        zigzag("segments"),
        render_ortho(64, 3, "\"box\" 1 1", &{
            let p: Vec<String> = ZIGZAG.iter().map(|(x, y)| format!("{x} {y} 1")).collect();
            format!("Curves \"linear\" [5] \"nonperiodic\" \"P\" [{}] \"constantwidth\" [6]", p.join(" "))
        }),
    );
    assert_eq!(segments, miter, "segments is the default");
    let mitered = zigzag("miter");
    // The second vertex (-12, 10) bends the curve down by 118°; its outer side is above it,
    // where the miter's tip is 3 / cos 59° ≈ 5.8 units up, while straight above the vertex the
    // square strips end at the vertex itself. The pixel [-12, -11] × [12, 13] lies between.
    let at = |px: &[[f32; 4]], x: f32, y: f32| px[((32.0 - y) as usize) * 64 + (x + 32.0) as usize][3];
    assert!(at(&mitered, -11.5, 12.5) > 0.99, "the miter fills the outer corner");
    assert!(at(&segments, -11.5, 12.5) < 0.01, "square strips leave the outer notch");
    // Away from the bends the two agree.
    assert!((at(&mitered, -18.0, 0.0) - at(&segments, -18.0, 0.0)).abs() < 1e-6 && at(&segments, -18.0, 0.0) > 0.99);
}

/// The curve set of a perspective 64² scene whose world is `world` (its first primitive).
fn build_set(world: &str) -> CurveSet {
    let rib = format!("Format 64 64 1\nProjection \"perspective\" \"fov\" 40\nWorldBegin\n{world}\nWorldEnd\n");
    let scene = crate::scene::load_bytes("c.rib", rib.as_bytes(), &crate::scene::LoadOptions::default()).expect("parses");
    assert!(scene.diagnostics.is_empty(), "{:?}", scene.diagnostics);
    let frame = scene.frames.into_iter().next().expect("one frame");
    match &frame.prims.first().expect("a primitive").shape {
        Shape::Curves { set, .. } | Shape::Curve { set, .. } => (**set).clone(),
        other => panic!("not a curve: {other:?}"),
    }
}

/// Consecutive segments evaluate their shared end edge to the same bits, whatever the view:
/// ribbons oriented by N at grazing angles and camera-facing ones alike have no crack there.
#[test]
fn joints_share_their_edge_exactly() {
    let oriented = build_set(
        "Attribute \"reyes\" \"linearjoin\" \"miter\"\nCurves \"linear\" [5] \"nonperiodic\" \"P\" [0 0 5  1 0.3 6  1.5 1 9  0.2 1.2 12  -1 0 20] \"width\" [0.2 0.3 0.1 0.4 0.2] \"N\" [0 0 -1  0.1 1 -0.02  1 0 0.01  0 -1 0.001  0.3 0.3 -1]",
    );
    let facing = build_set("Attribute \"reyes\" \"linearjoin\" \"miter\"\nCurves \"linear\" [4] \"periodic\" \"P\" [-1 -1 4  -1 1 30  1 1 4  1 -1 30] \"constantwidth\" [0.05]");
    let cubic = build_set(
        "Basis \"b-spline\" 1 \"b-spline\" 1\nCurves \"cubic\" [7] \"nonperiodic\" \"P\" [0 0 5  1 0 6  1 1 7  0 1 8  -1 1 9  -1 0 10  0 -1 11] \"constantwidth\" [0.01]",
    );
    for (set, periodic) in [(&oriented, false), (&facing, true), (&cubic, false)] {
        for i in 0..set.len() {
            let seg = set.segments[i];
            let next = if seg.index + 1 < seg.count {
                i + 1
            } else if periodic {
                i + 1 - seg.count as usize
            } else {
                continue;
            };
            for u in [0.0, 0.5, 1.0] {
                let (a, b) = (set.eval(i, u, 1.0).0, set.eval(next, u, 0.0).0);
                if set.sides.is_empty() {
                    // Cubic joints: the two segments' Bezier forms of the same B-spline point.
                    assert!((a - b).length() < 1e-5 * a.length(), "segment {i}: {a} vs {b}");
                } else {
                    assert_eq!(a, b, "segment {i} at u = {u}");
                }
            }
        }
    }
}

/// A curve whose width is a millionth of a pixel is widened to a pixel at a millionth of the
/// opacity: finite everywhere, nearly invisible, no hang.
#[test]
fn curve_of_width_1e_minus_6_pixels_renders_finite() {
    let px = render_ortho(32, 2, "\"gaussian\" 2 2", &line((-12.0, -5.0), (12.0, 6.0), 1e-6));
    assert!(px.iter().all(|p| p.iter().all(|c| c.is_finite())));
    let a = total_alpha(&px);
    assert!(a > 0.0 && a < 1e-3, "{a}");
}

/// A curve 10⁴ pixels wide covers the whole frame, splits across its width into bounded grids
/// and stays finite.
#[test]
fn curve_of_width_1e4_pixels_renders_finite() {
    let px = render_ortho(32, 2, "\"box\" 1 1", &line((-5000.0, 3.0), (5000.0, -3.0), 1e4));
    assert!(px.iter().all(|p| p.iter().all(|c| c.is_finite())));
    assert!(px.iter().all(|p| (p[3] - 1.0).abs() < 1e-6));
}

/// Curve groups and single segments (with uniform, varying and vertex variables) survive the
/// wire: the compact form of a piece evaluates and dices exactly as the original.
#[test]
fn wire_format_round_trips_curves() {
    let set = std::sync::Arc::new(build_set(
        "Basis \"bezier\" 3 \"bezier\" 3\nDeclare \"k\" \"uniform float\"\nDeclare \"q\" \"vertex float\"\nCurves \"cubic\" [4 7] \"nonperiodic\" \"P\" [0 0 5  1 0 6  1 1 7  0 1 8   0 0 9  1 0 9  1 1 9  0 1 9  -1 1 9  -1 0 9  -1 -1 10] \"width\" [0.1 0.2  0.3 0.1 0.2] \"k\" [1 2] \"q\" [1 2 3 4 5 6 7 8 9 10 11] \"Cs\" [1 0 0  0 1 0  0 0 1  1 1 0  0 1 1]",
    ));
    assert_eq!(set.len(), 3);
    let attrs = Attributes::default();
    let group = Prim { key: crate::shaded::PrimKey::root(0), attr: 0, eye_splits: 0, shape: Shape::Curves { set: set.clone(), first: 0, count: 3 } };
    let back: Prim = postcard::from_bytes(&postcard::to_allocvec(&group).expect("serialize")).expect("deserialize");
    assert_eq!(back, group);
    let range = ParamRange { u0: 0.25, u1: 1.0, v0: 0.5, v1: 0.75 };
    for index in 0..3 {
        let piece = Prim { key: crate::shaded::PrimKey::root(0), attr: 0, eye_splits: 0, shape: Shape::Curve { set: set.clone(), index, range } };
        let back: Prim = postcard::from_bytes(&postcard::to_allocvec(&piece).expect("serialize")).expect("deserialize");
        let Shape::Curve { set: small, index: 0, range: r } = &back.shape else { panic!("a curve piece") };
        assert_eq!(small.len(), 1);
        assert_eq!(*r, range);
        let (mut g1, mut g2) = (Grid::default(), Grid::default());
        piece.dice(2, 3, &attrs, &mut g1);
        back.dice(2, 3, &attrs, &mut g2);
        assert_eq!((&g1.p, &g1.ng, &g1.cs, &g1.v, &g1.s, &g1.t), (&g2.p, &g2.ng, &g2.cs, &g2.v, &g2.s, &g2.t));
        assert_eq!(g1.vars, g2.vars);
        assert_eq!(piece.bound(&attrs), back.bound(&attrs));
    }
}

/// Counts that make no whole segments are located errors, not panics.
#[test]
fn bad_vertex_counts_are_errors() {
    let attrs = Attributes::default();
    let mut id = 0;
    let (b, _) = basis::named("bezier").expect("a basis");
    let ctx = BuildCtx { object_to_camera: glam::Mat4::IDENTITY, attrs: &attrs, attr_index: 0, ubasis: b, vbasis: b, ustep: 3, vstep: 3, next_id: &mut id, camera: None };
    let params = ParamList::default();
    assert!(matches!(build("cubic", &[5], "nonperiodic", &params, &ctx), Err(GeomError::Invalid(_))));
    assert!(matches!(build("linear", &[-1], "nonperiodic", &params, &ctx), Err(GeomError::Invalid(_))));
    assert!(matches!(build("quintic", &[4], "nonperiodic", &params, &ctx), Err(GeomError::Invalid(_))));
    assert!(matches!(build("linear", &[2], "sideways", &params, &ctx), Err(GeomError::Invalid(_))));
}
