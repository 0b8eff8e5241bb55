//! Hider tests: coverage, fill rule, tie-breaks, order independence, transparency, matte,
//! degenerate micropolygons, depth filters and effects on demand.

use super::filtering::{PairReach, StratumReach, reach, stratum_reaches, stratum_start};
use super::*;
use crate::filter::{Filter, FilterKind};
use crate::math::Rect;
use glam::Vec3;
use proptest::prelude::*;

fn cfg(samples: u32, kind: FilterKind, width: f32) -> HiderConfig {
    HiderConfig {
        samples_x: samples,
        samples_y: samples,
        jitter: true,
        seed: 11,
        filter: Filter { kind, xwidth: width, ywidth: width },
        transparency: false,
        solids: Default::default(),
        depth_filter: DepthFilter::Min,
        near: 0.01,
        far: 1.0e6,
        blur: None,
        aov_stride: 0,
    }
}

/// A regular `nu × nv` grid over the raster rectangle, constant depth and colours.
fn rect_grid(id: u32, nu: u32, nv: u32, (x0, y0, x1, y1): (f32, f32, f32, f32), z: f32, ci: Vec3, oi: Vec3) -> ShadedGrid {
    let mut pos = Vec::new();
    for j in 0..=nv {
        for i in 0..=nu {
            let (u, v) = (i as f32 / nu as f32, j as f32 / nv as f32);
            pos.push(Vec3::new(x0 + (x1 - x0) * u, y0 + (y1 - y0) * v, z));
        }
    }
    from_positions(id, nu, nv, pos, ci, oi)
}

fn from_positions(id: u32, nu: u32, nv: u32, pos: Vec<Vec3>, ci: Vec3, oi: Vec3) -> ShadedGrid {
    let n = pos.len();
    let mut g = ShadedGrid {
        key: PrimKey::root(id),
        nu,
        nv,
        pos,
        ci: vec![ci; n],
        oi: vec![oi; n],
        aov: Vec::new(),
        visible: Vec::new(),
        matte: false,
        smooth: true,
        bound: Rect::EMPTY,
        first_mp: 0,
        mp_stride: nu,
        lod: None,
        solid: None,
        blur: None,
    };
    g.compute_bound();
    g
}

fn render(cfg: &HiderConfig, (x0, y0, x1, y1): (u32, u32, u32, u32), grids: &[&ShadedGrid]) -> BucketPixels {
    let mut h = BucketHider::new();
    h.begin(cfg, x0, y0, x1, y1);
    for g in grids {
        h.sample(cfg, g);
    }
    let mut out = BucketPixels::default();
    h.resolve(cfg, &mut out);
    out
}

fn bits(p: &BucketPixels) -> Vec<u32> {
    p.rgba.iter().flatten().chain(p.z.iter()).map(|v| v.to_bits()).collect()
}

const WHITE: Vec3 = Vec3::ONE;

#[test]
fn opaque_square_covers_exactly_the_pixels_it_spans() {
    for jitter in [false, true] {
        let mut c = cfg(4, FilterKind::Box, 1.0);
        c.jitter = jitter;
        let g = rect_grid(1, 3, 3, (4.0, 4.0, 8.0, 8.0), 5.0, Vec3::new(0.25, 0.5, 1.0), WHITE);
        let out = render(&c, (0, 0, 12, 12), &[&g]);
        for y in 0..12 {
            for x in 0..12 {
                let p = out.rgba[y * 12 + x];
                let inside = (4..8).contains(&x) && (4..8).contains(&y);
                if inside {
                    assert_eq!(p, [0.25, 0.5, 1.0, 1.0], "pixel {x},{y} jitter {jitter}");
                    assert_eq!(out.z[y * 12 + x], 5.0);
                } else {
                    assert_eq!(p, [0.0; 4], "pixel {x},{y} jitter {jitter}");
                    assert_eq!(out.z[y * 12 + x], f32::INFINITY);
                }
            }
        }
    }
}

#[test]
fn full_coverage_gives_alpha_exactly_one_with_every_filter() {
    for kind in [FilterKind::Box, FilterKind::Gaussian, FilterKind::CatmullRom, FilterKind::Sinc, FilterKind::Mitchell] {
        let c = cfg(3, kind, 3.0);
        let g = rect_grid(1, 7, 5, (-4.0, -4.0, 12.0, 12.0), 2.0, WHITE * 0.5, WHITE);
        let out = render(&c, (0, 0, 8, 8), &[&g]);
        for p in &out.rgba {
            assert_eq!(p[3], 1.0, "{kind:?}");
            assert!((p[0] - 0.5).abs() < 1e-6, "{kind:?}");
        }
    }
}

/// Two micropolygons share the edge x = 2.375, which passes through a column of stratum centres
/// (4×4, no jitter), and each quad's diagonal passes through more. Half-transparent layers would
/// show any sample counted twice (alpha 0.75) or missed (0): every pixel must be exactly 0.5.
#[test]
fn shared_micropolygon_edges_count_once() {
    for jitter in [false, true] {
        let mut c = cfg(4, FilterKind::Box, 1.0);
        c.jitter = jitter;
        c.transparency = true;
        let pos =
            vec![Vec3::new(0.0, 0.0, 1.0), Vec3::new(2.375, 0.0, 1.0), Vec3::new(4.0, 0.0, 1.0), Vec3::new(0.0, 4.0, 1.0), Vec3::new(2.375, 4.0, 1.0), Vec3::new(4.0, 4.0, 1.0)];
        let g = from_positions(1, 2, 1, pos, WHITE * 0.5, WHITE * 0.5);
        let out = render(&c, (0, 0, 4, 4), &[&g]);
        for (i, p) in out.rgba.iter().enumerate() {
            assert_eq!(p[3], 0.5, "pixel {i} jitter {jitter}");
        }
        // And opaque: exactly full coverage.
        c.transparency = false;
        let out = render(&c, (0, 0, 4, 4), &[&g]);
        assert!(out.rgba.iter().all(|p| p[3] == 1.0));
    }
}

#[test]
fn coplanar_grids_smaller_key_wins_in_any_order() {
    let c = cfg(2, FilterKind::Gaussian, 2.0);
    let a = rect_grid(3, 4, 4, (-2.0, -2.0, 10.0, 10.0), 7.0, Vec3::new(1.0, 0.0, 0.0), WHITE);
    let b = rect_grid(5, 4, 4, (-2.0, -2.0, 10.0, 10.0), 7.0, Vec3::new(0.0, 1.0, 0.0), WHITE);
    let ab = render(&c, (0, 0, 8, 8), &[&a, &b]);
    let ba = render(&c, (0, 0, 8, 8), &[&b, &a]);
    assert_eq!(bits(&ab), bits(&ba));
    assert!(ab.rgba.iter().all(|p| p[0] > 0.999 && p[1] == 0.0));
}

/// A pseudo-random but fixed set of overlapping grids: tilted, mixed opacity, one matte.
fn scene() -> Vec<ShadedGrid> {
    let mut grids = Vec::new();
    for k in 0..7u32 {
        let h = |s: u32| (mix64(u64::from(k * 16 + s)) >> 40) as f32 / (1u32 << 24) as f32;
        let (x0, y0) = (-3.0 + 10.0 * h(0), -3.0 + 10.0 * h(1));
        let (w, hgt) = (3.0 + 8.0 * h(2), 3.0 + 8.0 * h(3));
        let mut g =
            rect_grid(10 - k, 5, 4, (x0, y0, x0 + w, y0 + hgt), 1.0 + h(4) * 3.0, Vec3::new(h(5), h(6), h(7)), Vec3::splat(if k % 3 == 0 { 1.0 } else { 0.3 + 0.5 * h(8) }));
        for (i, p) in g.pos.iter_mut().enumerate() {
            p.z += 0.05 * i as f32 * h(9); // tilt in depth so grids interpenetrate
        }
        // Two grids at exactly the same depth, to exercise the tie-break.
        if k == 4 {
            g.pos = grids.last().map(|p: &ShadedGrid| p.pos.clone()).unwrap_or(g.pos);
        }
        g.smooth = k % 2 == 0;
        g.matte = k == 5;
        g.compute_bound();
        grids.push(g);
    }
    grids
}

/// Runs `check` for opaque and transparent frames with min and midpoint depth, with the frame's
/// config, `grids` as references and the bucket (0, 0)-(8, 8) rendered from them in one pass.
fn each_frame_kind(grids: &[ShadedGrid], mut check: impl FnMut(&HiderConfig, &[&ShadedGrid], &BucketPixels)) {
    for transparency in [false, true] {
        for depth_filter in [DepthFilter::Min, DepthFilter::Midpoint] {
            let mut c = cfg(3, FilterKind::Gaussian, 2.5);
            c.transparency = transparency;
            c.depth_filter = depth_filter;
            let refs: Vec<&ShadedGrid> = grids.iter().collect();
            let base = render(&c, (0, 0, 8, 8), &refs);
            check(&c, &refs, &base);
        }
    }
}

#[test]
fn shuffled_and_split_grids_give_identical_bits() {
    let grids = scene();
    each_frame_kind(&grids, |c, _, base| {
        assert!(base.rgba.iter().any(|p| p[3] > 0.0));
        for perm in 0..6u64 {
            let mut order: Vec<usize> = (0..grids.len()).collect();
            order.sort_by_key(|&i| mix64(perm * 100 + i as u64));
            // Split every grid into two calls with complementary visibility masks.
            let mut pieces = Vec::new();
            for &i in &order {
                let g = &grids[i];
                let n = (g.nu * g.nv) as usize;
                for half in [false, true] {
                    let mut piece = g.clone();
                    piece.visible = (0..n).map(|m| (mix64(m as u64 + perm) & 1 == 1) == half).collect();
                    pieces.push(piece);
                }
            }
            order.sort_by_key(|&i| mix64(perm * 7 + i as u64));
            let whole: Vec<&ShadedGrid> = order.iter().map(|&i| &grids[i]).collect();
            assert_eq!(bits(base), bits(&render(c, (0, 0, 8, 8), &whole)), "perm {perm}");
            pieces.reverse();
            let split: Vec<&ShadedGrid> = pieces.iter().collect();
            assert_eq!(bits(base), bits(&render(c, (0, 0, 8, 8), &split)), "split perm {perm}");
        }
    });
}

#[test]
fn transparent_layers_composite_front_to_back() {
    let mut c = cfg(2, FilterKind::Box, 1.0);
    c.transparency = true;
    let red = rect_grid(1, 2, 2, (0.0, 0.0, 4.0, 4.0), 1.0, Vec3::new(0.5, 0.0, 0.0), WHITE * 0.5);
    let green = rect_grid(2, 2, 2, (0.0, 0.0, 4.0, 4.0), 2.0, Vec3::new(0.0, 0.5, 0.0), WHITE * 0.5);
    for order in [[&red, &green], [&green, &red]] {
        let out = render(&c, (0, 0, 4, 4), &order);
        for p in &out.rgba {
            assert!((p[0] - 0.5).abs() < 1e-6 && (p[1] - 0.25).abs() < 1e-6 && p[2] == 0.0, "{p:?}");
            assert!((p[3] - 0.75).abs() < 1e-6);
        }
        assert!(out.z.iter().all(|&z| z == f32::INFINITY), "no opaque surface: no depth");
    }
    // An opaque blue layer between them hides green; behind red it shows through at half.
    let blue = rect_grid(3, 2, 2, (0.0, 0.0, 4.0, 4.0), 1.5, Vec3::new(0.0, 0.0, 1.0), WHITE);
    let out = render(&c, (0, 0, 4, 4), &[&green, &blue, &red]);
    for (p, z) in out.rgba.iter().zip(&out.z) {
        assert!((p[0] - 0.5).abs() < 1e-6 && p[1] == 0.0 && (p[2] - 0.5).abs() < 1e-6, "{p:?}");
        assert_eq!(p[3], 1.0);
        assert_eq!(*z, 1.5);
    }
}

#[test]
fn matte_occludes_with_zero_colour_and_alpha() {
    for transparency in [false, true] {
        let mut c = cfg(2, FilterKind::Box, 1.0);
        c.transparency = transparency;
        let back = rect_grid(1, 2, 2, (0.0, 0.0, 4.0, 4.0), 3.0, Vec3::new(1.0, 1.0, 0.0), WHITE);
        let mut matte = rect_grid(2, 2, 2, (0.0, 0.0, 2.0, 4.0), 1.0, WHITE, WHITE);
        matte.matte = true;
        let out = render(&c, (0, 0, 4, 4), &[&back, &matte]);
        for y in 0..4 {
            for x in 0..4 {
                let (p, z) = (out.rgba[y * 4 + x], out.z[y * 4 + x]);
                if x < 2 {
                    assert_eq!((p, z), ([0.0; 4], 1.0), "matte pixel {x},{y}");
                } else {
                    assert_eq!((p, z), ([1.0, 1.0, 0.0, 1.0], 3.0));
                }
            }
        }
        // Behind an opaque surface a matte changes nothing.
        let mut far_matte = rect_grid(3, 2, 2, (0.0, 0.0, 4.0, 4.0), 9.0, WHITE, WHITE);
        far_matte.matte = true;
        let out = render(&c, (0, 0, 4, 4), &[&far_matte, &back]);
        assert!(out.rgba.iter().all(|p| *p == [1.0, 1.0, 0.0, 1.0]));
    }
}

#[test]
fn semi_transparent_matte_holds_out_what_is_behind() {
    let mut c = cfg(2, FilterKind::Box, 1.0);
    c.transparency = true;
    let back = rect_grid(1, 1, 1, (0.0, 0.0, 2.0, 2.0), 3.0, Vec3::new(1.0, 0.0, 0.0), WHITE);
    let mut matte = rect_grid(2, 1, 1, (0.0, 0.0, 2.0, 2.0), 1.0, WHITE, WHITE * 0.25);
    matte.matte = true;
    let out = render(&c, (0, 0, 2, 2), &[&back, &matte]);
    for p in &out.rgba {
        assert!((p[0] - 0.75).abs() < 1e-6 && (p[3] - 0.75).abs() < 1e-6, "{p:?}");
    }
}

#[test]
fn degenerate_micropolygons_give_no_nan() {
    let z = 2.0;
    let cases: Vec<Vec<Vec3>> = vec![
        // collapsed edge: a triangle
        vec![Vec3::new(0.0, 0.0, z), Vec3::new(0.0, 0.0, z), Vec3::new(3.0, 3.0, z), Vec3::new(0.0, 3.0, z)],
        // zero area: all on a line
        vec![Vec3::new(0.0, 0.0, z), Vec3::new(1.0, 1.0, z), Vec3::new(2.0, 2.0, z), Vec3::new(3.0, 3.0, z)],
        // all four at one point
        vec![Vec3::new(1.5, 1.5, z); 4],
        // bow-tie
        vec![Vec3::new(0.0, 0.0, z), Vec3::new(3.0, 3.0, z), Vec3::new(3.0, 0.0, z), Vec3::new(0.0, 3.0, z)],
        // non-finite vertex
        vec![Vec3::new(0.0, 0.0, z), Vec3::new(f32::NAN, 0.0, z), Vec3::new(3.0, 3.0, z), Vec3::new(0.0, f32::INFINITY, z)],
        // sliver
        vec![Vec3::new(0.0, 0.0, z), Vec3::new(3.0, 1e-7, z), Vec3::new(3.0, 2e-7, z), Vec3::new(0.0, 1e-7, z)],
    ];
    for (k, raw) in cases.into_iter().enumerate() {
        // Vertex order in a 1×1 grid is (0,0),(1,0),(0,1),(1,1): corners 0,1,3,2.
        let pos = vec![raw[0], raw[1], raw[3], raw[2]];
        let g = from_positions(1, 1, 1, pos, WHITE, WHITE * 0.5);
        for transparency in [false, true] {
            for kind in [FilterKind::Box, FilterKind::Gaussian, FilterKind::Sinc, FilterKind::Disk] {
                let mut c = cfg(4, kind, 2.0);
                c.transparency = transparency;
                let out = render(&c, (0, 0, 4, 4), &[&g]);
                assert!(out.rgba.iter().flatten().all(|v| v.is_finite()), "case {k}");
                assert!(out.z.iter().all(|v| !v.is_nan()), "case {k}");
                if k == 1 || k == 2 || k == 4 {
                    assert!(out.rgba.iter().all(|p| p[3] == 0.0), "case {k} has no area");
                }
                if k == 0 || k == 3 {
                    assert!(out.rgba.iter().any(|p| p[3] > 0.0), "case {k} has area");
                }
            }
        }
    }
}

#[test]
fn depth_filters() {
    let mut c = cfg(2, FilterKind::Box, 1.0);
    let front = rect_grid(1, 1, 1, (0.0, 0.0, 1.0, 2.0), 2.0, WHITE, WHITE);
    let back = rect_grid(2, 1, 1, (0.0, 0.0, 2.0, 2.0), 6.0, WHITE, WHITE);
    let half = rect_grid(3, 1, 1, (2.0, 0.0, 2.5, 2.0), 4.0, WHITE, WHITE);
    let grids = [&front, &back, &half];
    let at = |out: &BucketPixels, x: usize| out.z[x];
    c.depth_filter = DepthFilter::Min;
    let out = render(&c, (0, 0, 3, 1), &grids);
    assert_eq!([at(&out, 0), at(&out, 1), at(&out, 2)], [2.0, 6.0, 4.0]);
    c.depth_filter = DepthFilter::Midpoint;
    let out = render(&c, (0, 0, 3, 1), &grids);
    assert_eq!([at(&out, 0), at(&out, 1), at(&out, 2)], [4.0, f32::INFINITY, f32::INFINITY]);
    c.depth_filter = DepthFilter::Max;
    let out = render(&c, (0, 0, 3, 1), &grids);
    assert_eq!([at(&out, 0), at(&out, 1), at(&out, 2)], [2.0, 6.0, 4.0]);
    c.depth_filter = DepthFilter::Average;
    c.samples_x = 4;
    c.samples_y = 1;
    c.jitter = false;
    let tilted = from_positions(4, 1, 1, vec![Vec3::new(0.0, 0.0, 1.0), Vec3::new(1.0, 0.0, 3.0), Vec3::new(0.0, 1.0, 1.0), Vec3::new(1.0, 1.0, 3.0)], WHITE, WHITE);
    let out = render(&c, (0, 0, 1, 1), &[&tilted]);
    assert!((out.z[0] - 2.0).abs() < 1e-6, "{}", out.z[0]);
}

#[test]
fn near_and_far_clip_samples() {
    let mut c = cfg(2, FilterKind::Box, 1.0);
    c.near = 1.0;
    c.far = 10.0;
    let too_near = rect_grid(1, 1, 1, (0.0, 0.0, 2.0, 2.0), 0.5, WHITE, WHITE);
    let too_far = rect_grid(2, 1, 1, (0.0, 0.0, 2.0, 2.0), 11.0, WHITE, WHITE);
    let out = render(&c, (0, 0, 2, 2), &[&too_near, &too_far]);
    assert!(out.rgba.iter().all(|p| p[3] == 0.0));
}

#[test]
fn opaque_frames_never_allocate_visible_point_lists() {
    let c = cfg(4, FilterKind::Gaussian, 2.0);
    let grids = scene();
    let mut h = BucketHider::new();
    let mut out = BucketPixels::default();
    for b in 0..4 {
        h.begin(&c, b * 4, 0, b * 4 + 4, 4);
        for g in &grids {
            h.sample(&c, g);
        }
        h.resolve(&c, &mut out);
    }
    assert_eq!(h.visible_list_bytes(), 0);
    assert!(h.stats().sample_hits > 0 && h.stats().visible_points == 0);
    // Buffers are reused: a second bucket of the same size does not grow them.
    let before = h.heap_bytes();
    h.begin(&c, 0, 4, 4, 8);
    assert_eq!(h.heap_bytes(), before);
}

#[test]
fn margin_follows_the_filter_radius() {
    let f = |w: f32| Filter { kind: FilterKind::Gaussian, xwidth: w, ywidth: w };
    assert_eq!(sample_margin(&f(1.0)), (0, 0));
    assert_eq!(sample_margin(&f(2.0)), (1, 1));
    assert_eq!(sample_margin(&f(3.0)), (1, 1));
    assert_eq!(sample_margin(&f(4.0)), (2, 2));
    assert_eq!(sample_margin(&f(0.0)), (0, 0));
    assert_eq!(sample_margin(&f(1.0e9)), (MAX_MARGIN, MAX_MARGIN));
    let mut h = BucketHider::new();
    h.begin(&cfg(1, FilterKind::Gaussian, 4.0), 16, 32, 32, 48);
    assert_eq!(h.sample_region(), (14, 30, 34, 50));
}

/// Rendering one 8×8 bucket or four 4×4 buckets gives the same pixels (margins are wide enough);
/// positions are relative to each bucket's region, so only the last bits may differ.
#[test]
fn buckets_are_independent() {
    let grids = scene();
    for transparency in [false, true] {
        let mut c = cfg(3, FilterKind::Gaussian, 3.0);
        c.transparency = transparency;
        let refs: Vec<&ShadedGrid> = grids.iter().collect();
        let whole = render(&c, (0, 0, 8, 8), &refs);
        for (bx, by) in [(0u32, 0u32), (4, 0), (0, 4), (4, 4)] {
            let part = render(&c, (bx, by, bx + 4, by + 4), &refs);
            for y in 0..4 {
                for x in 0..4 {
                    let w = ((by + y) * 8 + bx + x) as usize;
                    let p = (y * 4 + x) as usize;
                    for k in 0..4 {
                        assert!((whole.rgba[w][k] - part.rgba[p][k]).abs() < 1e-4, "pixel {x},{y} ch {k}");
                    }
                }
            }
        }
    }
}

#[test]
fn point_filter_uses_the_pixels_own_samples() {
    let c = cfg(2, FilterKind::Gaussian, 0.0);
    let g = rect_grid(1, 1, 1, (1.0, 0.0, 2.0, 1.0), 1.0, WHITE, WHITE);
    let out = render(&c, (0, 0, 3, 1), &[&g]);
    assert_eq!(out.rgba.iter().map(|p| p[3]).collect::<Vec<_>>(), vec![0.0, 1.0, 0.0]);
}

#[test]
fn sixty_four_by_sixty_four_samples_work() {
    let c = cfg(64, FilterKind::Box, 1.0);
    let g = from_positions(1, 1, 1, vec![Vec3::new(0.0, 0.0, 1.0), Vec3::new(2.0, 0.0, 1.0), Vec3::new(0.0, 2.0, 1.0), Vec3::new(2.0, 2.0, 1.0)], WHITE, WHITE);
    // The diagonal x + y = 2 halves the 2×2 square: pixels (0,0) full, (1,1) empty, others half.
    let tri = from_positions(2, 1, 1, vec![Vec3::new(0.0, 0.0, 0.5), Vec3::new(2.0, 0.0, 0.5), Vec3::new(0.0, 2.0, 0.5), Vec3::new(0.0, 2.0, 0.5)], Vec3::ZERO, WHITE);
    let out = render(&c, (0, 0, 2, 2), &[&g, &tri]);
    assert!(out.rgba.iter().all(|p| p[3] == 1.0));
    assert_eq!(out.rgba[0][0], 0.0);
    assert!((out.rgba[1][0] - 0.5).abs() < 0.02 && (out.rgba[2][0] - 0.5).abs() < 0.02);
    assert_eq!(out.rgba[3][0], 1.0);
}

#[test]
fn inconsistent_grids_are_skipped() {
    let c = cfg(2, FilterKind::Box, 1.0);
    let mut g = rect_grid(1, 2, 2, (0.0, 0.0, 2.0, 2.0), 1.0, WHITE, WHITE);
    g.ci.pop();
    let out = render(&c, (0, 0, 2, 2), &[&g]);
    assert!(out.rgba.iter().all(|p| p[3] == 0.0));
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    /// A mesh whose interior vertices are nudged by multiples of 1/8 (so edges and vertices often
    /// fall exactly on stratum centres) covers every sample inside its boundary exactly once.
    #[test]
    fn perturbed_mesh_covers_each_sample_once(nudges in proptest::collection::vec((-2i32..=2, -2i32..=2), 25), jitter in any::<bool>()) {
        let n = 4u32;
        let mut pos = Vec::new();
        for j in 0..=n {
            for i in 0..=n {
                let interior = i > 0 && j > 0 && i < n && j < n;
                let (dx, dy) = if interior { nudges[(j * 5 + i) as usize] } else { (0, 0) };
                pos.push(Vec3::new(i as f32 + dx as f32 / 8.0, j as f32 + dy as f32 / 8.0, 1.0));
            }
        }
        let g = from_positions(1, n, n, pos, WHITE * 0.5, WHITE * 0.5);
        let mut c = cfg(4, FilterKind::Box, 1.0);
        c.transparency = true;
        c.jitter = jitter;
        let mut h = BucketHider::new();
        h.begin(&c, 0, 0, n, n);
        h.sample(&c, &g);
        for idx in 0..h.heads.len() {
            let mut count = 0;
            let mut p = h.heads[idx];
            while p != NO_POINT {
                count += 1;
                p = h.points[p as usize].next;
            }
            prop_assert_eq!(count, 1, "sample {} at {:?}", idx, (h.xs[idx], h.ys[idx]));
        }
    }
}

/// The scattered, tabulated path for separable filters agrees with a direct gather of
/// `Filter::weight` over the same samples.
#[test]
fn scattered_separable_filtering_matches_direct_weights() {
    let grids = scene();
    for (kind, width) in [
        (FilterKind::Gaussian, 2.0),
        (FilterKind::Gaussian, 3.5),
        (FilterKind::Box, 1.0),
        (FilterKind::Triangle, 2.0),
        (FilterKind::Sinc, 4.0),
        (FilterKind::Mitchell, 4.0),
        (FilterKind::BlackmanHarris, 3.0),
    ] {
        let c = cfg(3, kind, width);
        let mut h = BucketHider::new();
        h.begin(&c, 2, 3, 9, 8);
        for g in &grids {
            h.sample(&c, g);
        }
        let mut fast = BucketPixels::default();
        h.resolve(&c, &mut fast);
        let mut direct = fast.clone();
        let f = c.filter;
        h.filter_pixels(&h.rgba, c.depth_filter, &mut direct, Some(&|dx, dy| f.weight(dx, dy)), f.radius());
        assert!(fast.rgba.iter().any(|p| p[3] > 0.0));
        for (a, b) in fast.rgba.iter().zip(&direct.rgba) {
            for k in 0..4 {
                assert!((a[k] - b[k]).abs() < 2e-5, "{kind:?} {width}: {a:?} vs {b:?}");
            }
        }
        assert_eq!(fast.z, direct.z);
    }
}

/// The short path of the scattered filter (a sample reaching one pair of pixels per axis,
/// padding included) gives the same bits as the general path, for filters it serves and
/// filters it does not, on buckets of every shape, jittered or not.
#[test]
fn the_pixel_pair_path_of_the_scatter_changes_no_bit() {
    let grids = scene();
    let filters = [
        (4, FilterKind::Gaussian, 2.0),
        (3, FilterKind::Gaussian, 2.0),
        (2, FilterKind::Gaussian, 1.5),
        (4, FilterKind::Box, 1.0),
        (4, FilterKind::Triangle, 2.0),
        (4, FilterKind::SeparableGaussian, 2.0),
        (3, FilterKind::Mitchell, 4.0),
    ];
    let (mut pairs_seen, mut pads_before, mut pads_after) = (false, false, false);
    for (samples, kind, width) in filters {
        for jitter in [true, false] {
            for (x0, y0, x1, y1) in [(2, 3, 9, 8), (0, 0, 1, 1), (5, 1, 6, 7), (0, 0, 16, 16)] {
                let mut c = cfg(samples, kind, width);
                c.jitter = jitter;
                let resolved = |no_pairs: bool| {
                    let mut h = BucketHider::new();
                    h.scatter.no_pairs = no_pairs;
                    h.begin(&c, x0, y0, x1, y1);
                    for g in &grids {
                        h.sample(&c, g);
                    }
                    let mut out = BucketPixels::default();
                    h.resolve(&c, &mut out);
                    // Each pair's start, and whether it is the padding after the last pixel.
                    let starts = |pairs: &[PairReach], n: u32| pairs.iter().filter(|p| p.lo.is_finite()).map(|p| (p.at, p.at == n as usize)).collect::<Vec<_>>();
                    let pairs = [starts(&h.scatter.pair_cols, x1 - x0), starts(&h.scatter.pair_rows, y1 - y0)].concat();
                    (out, pairs)
                };
                let ((short, pairs), (general, none)) = (resolved(false), resolved(true));
                assert!(none.is_empty());
                assert!(general.rgba.iter().any(|p| p[3] > 0.0), "{kind:?} {width} on {:?}: something is hit", (x0, y0, x1, y1));
                assert_eq!(bits(&short), bits(&general), "{kind:?} {width}, {samples}x{samples}, jitter {jitter}, bucket {:?}", (x0, y0, x1, y1));
                pairs_seen |= !pairs.is_empty();
                pads_before |= pairs.iter().any(|&(at, _)| at == 0);
                pads_after |= pairs.iter().any(|&(_, after)| after);
            }
        }
    }
    assert!(pairs_seen && pads_before && pads_after, "the short path ran, with the padding on both sides");
}

/// Tie numbers are a bucket-local shorthand: renumbering them when they run out (here forced by
/// a tiny tie space) must not change which hit wins, in any grid order or transparency mode.
#[test]
fn renumbered_ties_give_identical_bits_in_any_order() {
    let mut grids = scene();
    // Hidden backdrops, in pairs at equal depth: most of their tie numbers die, so renumbering
    // always makes room, and the survivors still need the full order to break their ties.
    for k in 0..30u32 {
        let colour = Vec3::new(0.1 * (k % 7) as f32, 0.5, 0.05 * (k % 5) as f32);
        grids.push(rect_grid(100 + k, 5, 4, (-2.0, -2.0, 12.0, 12.0), 100.0 + (k / 2) as f32, colour, WHITE));
    }
    let per_grid = 5 * 4;
    let requested = per_grid * grids.len() as u32;
    // Live numbers: at most every micropolygon of the scene and of the nearest backdrop pair.
    let space = per_grid * (7 + 2) + per_grid;
    each_frame_kind(&grids, |c, _, base| {
        let (transparency, depth_filter) = (c.transparency, c.depth_filter);
        for perm in 0..4u64 {
            let mut order: Vec<usize> = (0..grids.len()).collect();
            order.sort_by_key(|&i| mix64(perm * 31 + i as u64));
            let mut h = BucketHider::new();
            h.tie_space = space;
            h.begin(c, 0, 0, 8, 8);
            for &i in &order {
                h.sample(c, &grids[i]);
            }
            assert!(requested > space && h.next_tie <= space, "renumbering happened");
            let mut out = BucketPixels::default();
            h.resolve(c, &mut out);
            assert_eq!(bits(base), bits(&out), "transparency {transparency}, {depth_filter:?}, perm {perm}");
        }
    });
}

#[test]
fn a_grid_too_large_for_the_tie_space_is_skipped_not_wrapped() {
    let c = cfg(2, FilterKind::Box, 1.0);
    let g = rect_grid(1, 4, 4, (0.0, 0.0, 4.0, 4.0), 1.0, WHITE, WHITE);
    let mut h = BucketHider::new();
    h.tie_space = 15;
    h.begin(&c, 0, 0, 4, 4);
    h.sample(&c, &g);
    assert_eq!(h.stats().sample_hits, 0);
    let mut out = BucketPixels::default();
    h.resolve(&c, &mut out);
    assert!(out.rgba.iter().all(|p| *p == [0.0; 4]));
}

/// Parking drops the positions and scratch and keeps the samples; sampling on and resolving give
/// the same bits as a bucket that was never parked, for every frame kind.
#[test]
fn a_parked_bucket_resumes_with_identical_bits() {
    let grids = scene();
    each_frame_kind(&grids, |c, refs, base| {
        let (transparency, depth_filter) = (c.transparency, c.depth_filter);
        // How the bucket comes back: 0 its own scratch, 1 another hider's used scratch,
        // 2 no resume (sampling rebuilds on its own).
        for (split, how) in [(0, 2), (3, 0), (3, 1), (3, 2), (grids.len(), 0), (grids.len(), 1), (grids.len(), 2)] {
            let mut h = BucketHider::new();
            let mut out = BucketPixels::default();
            // A used hider: its scratch is warm, as in a worker.
            h.begin(c, 8, 8, 16, 16);
            refs.iter().for_each(|g| h.sample(c, g));
            h.resolve(c, &mut out);
            h.begin(c, 0, 0, 8, 8);
            refs[..split].iter().for_each(|g| h.sample(c, g));
            let own = h.park();
            assert!(h.xs.capacity() == 0 && h.ys.capacity() == 0 && h.salts.capacity() == 0 && h.scatter.acc.capacity() == 0);
            assert!(!h.holds_scratch());
            let mut other = BucketHider::new();
            other.begin(c, 3, 5, 20, 17);
            refs.iter().for_each(|g| other.sample(c, g));
            other.resolve(c, &mut out);
            match how {
                0 => h.resume(own),
                1 => h.resume(other.park()),
                _ => {}
            }
            refs[split..].iter().for_each(|g| h.sample(c, g));
            h.resolve(c, &mut out);
            assert_eq!(bits(base), bits(&out), "transparency {transparency}, {depth_filter:?}, split {split}, how {how}");
        }
    });
}

/// The per-sample byte figures the farm budgets with are what the buffers hold.
#[test]
fn bytes_per_sample_match_the_buffers() {
    let c = cfg(4, FilterKind::Gaussian, 2.0);
    let mut h = BucketHider::new();
    h.begin(&c, 0, 0, 16, 16);
    for g in &scene() {
        h.sample(&c, g);
    }
    let n = h.strata_w * h.strata_h;
    let extras =
        |h: &BucketHider| h.tie_runs.capacity() * size_of::<TieRun>() + h.salts.capacity() * size_of::<u64>() + 2 * LANES * size_of::<f32>() * usize::from(h.xs.capacity() > 0);
    assert_eq!(h.heap_bytes() - extras(&h), n * BYTES_PER_SAMPLE);
    let scratch = h.park();
    assert_eq!(h.heap_bytes() - extras(&h), n * PARKED_BYTES_PER_SAMPLE);
    h.resume(scratch);
    assert_eq!(h.heap_bytes() - extras(&h), n * BYTES_PER_SAMPLE, "the same buffers come back");
    assert_eq!((BYTES_PER_SAMPLE, PARKED_BYTES_PER_SAMPLE), (32, 24));
    assert_eq!(parked_bytes_per_sample(&c), PARKED_BYTES_PER_SAMPLE);
    // Effects on demand add theirs.
    let mut m = c.clone();
    m.depth_filter = DepthFilter::Midpoint;
    m.transparency = true;
    let mut h = BucketHider::new();
    h.begin(&m, 0, 0, 16, 16);
    for g in &scene() {
        h.sample(&m, g);
    }
    let scratch = h.park();
    let lists = (h.points.capacity() + h.sorted.capacity()) * size_of::<VisPoint>();
    assert_eq!(h.heap_bytes() - lists - extras(&h), n * parked_bytes_per_sample(&m));
    drop(scratch);
}

/// Samples `grids` in order into bucket `(0, 0)–(8, 8)` with occlusion culling `on` or off;
/// returns the pixels and how many grids were skipped.
fn render_culling(cfg: &HiderConfig, on: bool, grids: &[&ShadedGrid]) -> (BucketPixels, u64) {
    let mut h = BucketHider::new();
    h.set_occlusion_culling(on);
    h.begin(cfg, 0, 0, 8, 8);
    for g in grids {
        h.sample(cfg, g);
    }
    let mut out = BucketPixels::default();
    h.resolve(cfg, &mut out);
    (out, h.stats().grids_occluded)
}

#[test]
fn a_grid_behind_opaque_cover_is_skipped_and_changes_no_bit() {
    let c = cfg(4, FilterKind::Gaussian, 2.0);
    // The wall covers the whole sample region (margin included); the square lies behind it.
    let wall = rect_grid(1, 6, 6, (-2.0, -2.0, 10.0, 10.0), 5.0, Vec3::new(0.2, 0.4, 0.6), WHITE);
    let behind = rect_grid(2, 4, 4, (1.0, 1.0, 6.0, 6.0), 7.0, WHITE, WHITE);
    let (on, skipped) = render_culling(&c, true, &[&wall, &behind]);
    let (off, none) = render_culling(&c, false, &[&wall, &behind]);
    assert_eq!((skipped, none), (1, 0));
    assert_eq!(bits(&on), bits(&off));
    // Sampled first, the far square is not hidden yet: nothing is skipped, same pixels.
    let (first, skipped) = render_culling(&c, true, &[&behind, &wall]);
    assert_eq!(skipped, 0);
    assert_eq!(bits(&first), bits(&on));
}

#[test]
fn occlusion_culling_keeps_ties_partial_cover_and_transparency() {
    let c = cfg(2, FilterKind::Box, 1.0);
    let wall = rect_grid(5, 4, 4, (-1.0, -1.0, 9.0, 9.0), 5.0, WHITE, WHITE);
    // At exactly the wall's depth, a smaller key wins the tie: it must be sampled.
    let tie = rect_grid(1, 2, 2, (2.0, 2.0, 4.0, 4.0), 5.0, Vec3::new(1.0, 0.0, 0.0), WHITE);
    let (on, skipped) = render_culling(&c, true, &[&wall, &tie]);
    assert_eq!(skipped, 0);
    assert_eq!(bits(&on), bits(&render_culling(&c, false, &[&wall, &tie]).0));
    assert_eq!(on.rgba[2 * 8 + 2], [1.0, 0.0, 0.0, 1.0], "the tie went to the smaller key");
    // A grid reaching past the cover is sampled.
    let half = rect_grid(6, 4, 4, (-1.0, -1.0, 9.0, 4.0), 5.0, WHITE, WHITE);
    let far = rect_grid(2, 2, 2, (1.0, 1.0, 7.0, 7.0), 9.0, Vec3::new(0.0, 1.0, 0.0), WHITE);
    assert_eq!(render_culling(&c, true, &[&half, &far]).1, 0);
    // Visible-point lists keep what is behind: nothing is skipped with transparency.
    let mut t = c.clone();
    t.transparency = true;
    assert_eq!(render_culling(&t, true, &[&wall, &far]).1, 0);
    // Nor with midpoint depth, which keeps the second-nearest surface.
    let mut m = c.clone();
    m.depth_filter = DepthFilter::Midpoint;
    let (mid, skipped) = render_culling(&m, true, &[&wall, &far]);
    assert_eq!(skipped, 0);
    assert_eq!(mid.z[2 * 8 + 2], 7.0, "midpoint of the wall (5) and the square (9)");
}

proptest! {
    /// A stratum's tabulated reach is what `reach` gives for every position its samples can
    /// take, the extremes included (the filter trusts the table instead of asking per sample).
    #[test]
    fn stratum_reach_tables_agree_with_the_per_sample_reach(
        s in 1usize..9, r in prop_oneof![Just(0.5f32), Just(1.0), Just(1.5), Just(2.0), 0.01f32..4.0],
        margin in 0u32..5, pixels in 1usize..20, t in proptest::collection::vec(0.0f32..1.0, 8),
    ) {
        let m = margin as f32;
        let count = (pixels + 2 * margin as usize) * s;
        let nn = (pixels, pixels as f32);
        let mut table = Vec::new();
        stratum_reaches(&mut table, count, s, r, m, nn);
        prop_assert_eq!(table.len(), count);
        for (k, entry) in table.iter().enumerate() {
            let (lo, hi) = (stratum_start(k, s), stratum_start(k + 1, s));
            let mut positions = vec![lo, hi, hi.next_down(), lo.next_up(), hi.next_down().next_down(), lo.next_up().next_up()];
            positions.extend(t.iter().map(|&f| lo + (hi - lo) * f));
            // Either side of where the entry's interval ends, when it has one.
            if let StratumReach::Inside { lo: a, hi: b, .. } = *entry {
                positions.extend([a, a.next_up(), a.next_up().next_up(), b, b.next_down(), b.next_down().next_down(), b.next_up()]);
            }
            for v in positions.into_iter().filter(|v| (lo..=hi).contains(v)) {
                prop_assert_eq!(entry.of(v, r, m, nn), reach(v, r, m, nn), "stratum {} at {}", k, v);
            }
        }
    }
}

#[test]
fn every_sample_lies_within_its_strata_extent() {
    for s in [1u32, 2, 3, 4, 5, 7, 8] {
        let c = cfg(s, FilterKind::Gaussian, 2.0);
        let mut h = BucketHider::new();
        h.begin(&c, 16, 32, 32, 48);
        h.prepare();
        for row in 0..h.strata_h {
            for col in 0..h.strata_w {
                let (x, y) = (h.xs[row * h.strata_w + col], h.ys[row * h.strata_w + col]);
                let (sx, sy) = (h.sx, h.sy);
                assert!((stratum_start(col, sx)..=stratum_start(col + 1, sx)).contains(&x), "{s} samples: x {x} outside stratum column {col}");
                assert!((stratum_start(row, sy)..=stratum_start(row + 1, sy)).contains(&y), "{s} samples: y {y} outside stratum row {row}");
            }
        }
    }
}
