//! Hider throughput: point-in-micropolygon sample tests per second for a 16×16 bucket with a
//! gaussian 2×2 filter, and the cost of resolving (filtering) a bucket.

// criterion_group! generates an undocumented public function.
#![allow(missing_docs)]

use criterion::{Criterion, Throughput, criterion_group};
use glam::Vec3;
use reyes_core::filter::{Filter, FilterKind};
use reyes_core::hider::{BucketHider, BucketPixels, DepthFilter, HiderConfig};
use reyes_core::math::Rect;
use reyes_core::shaded::{PrimKey, ShadedGrid};
use std::hint::black_box;

fn config(samples: u32, transparency: bool) -> HiderConfig {
    HiderConfig {
        samples_x: samples,
        samples_y: samples,
        jitter: true,
        seed: 1,
        filter: Filter { kind: FilterKind::Gaussian, xwidth: 2.0, ywidth: 2.0 },
        transparency,
        solids: Default::default(),
        depth_filter: DepthFilter::Min,
        near: 0.01,
        far: 1.0e6,
        blur: None,
        aov_stride: 0,
    }
}

/// A wavy `n × n` grid of roughly one-pixel micropolygons (shading rate 1) over `[x0, x0+size]²`.
fn grid(id: u32, n: u32, x0: f32, size: f32, z: f32, opacity: f32) -> ShadedGrid {
    let mut pos = Vec::new();
    let mut ci = Vec::new();
    for j in 0..=n {
        for i in 0..=n {
            let (u, v) = (i as f32 / n as f32, j as f32 / n as f32);
            let wobble = 0.3 * (u * 9.0).sin() * (v * 7.0).cos();
            pos.push(Vec3::new(x0 + size * u + wobble, x0 + size * v - wobble, z + u + 0.5 * v));
            ci.push(Vec3::new(u, v, 0.5) * opacity);
        }
    }
    let nv = pos.len();
    let mut g = ShadedGrid {
        key: PrimKey::root(id),
        nu: n,
        nv: n,
        pos,
        ci,
        oi: vec![Vec3::splat(opacity); nv],
        aov: Vec::new(),
        visible: Vec::new(),
        matte: false,
        smooth: true,
        bound: Rect::EMPTY,
        first_mp: 0,
        mp_stride: n,
        lod: None,
        solid: None,
        blur: None,
    };
    g.compute_bound();
    g
}

fn bench_hider(c: &mut Criterion) {
    let grids = [grid(1, 20, -2.0, 20.0, 5.0, 1.0), grid(2, 20, -1.0, 19.0, 5.5, 1.0)];
    for (name, samples, transparency) in [("opaque 4x4", 4, false), ("opaque 8x8", 8, false), ("transparent 4x4", 4, true)] {
        let cfg = config(samples, transparency);
        let mut hider = BucketHider::new();
        let mut out = BucketPixels::default();
        let bucket = |hider: &mut BucketHider, out: &mut BucketPixels| {
            hider.begin(&cfg, 0, 0, 16, 16);
            for g in &grids {
                hider.sample(&cfg, black_box(g));
            }
            hider.resolve(&cfg, out);
        };
        bucket(&mut hider, &mut out);
        let tests = hider.stats().sample_tests;
        let mut group = c.benchmark_group("hider");
        group.throughput(Throughput::Elements(tests));
        group.bench_function(format!("bucket 16x16 {name} (elements = sample tests)"), |b| b.iter(|| bucket(&mut hider, &mut out)));
        group.throughput(Throughput::Elements(16 * 16));
        group.bench_function(format!("resolve 16x16 {name} (elements = pixels)"), |b| b.iter(|| hider.resolve(&cfg, &mut out)));
        group.finish();
    }
}

criterion_group!(benches, bench_hider);

/// `HIDER_FIXED_ITERS=n` runs n opaque 4×4 buckets and nothing else, for counting cycles with
/// `perf stat -e cycles:u` or instructions with callgrind on a loaded machine (wall-clock
/// timings there are unreliable). `HIDER_FIXED_MODE=resolve` filters one sampled bucket n
/// times; `transparent` keeps visible-point lists.
fn main() {
    if let Some(n) = std::env::var("HIDER_FIXED_ITERS").ok().and_then(|v| v.parse::<u32>().ok()) {
        let mode = std::env::var("HIDER_FIXED_MODE").unwrap_or_default();
        let grids = [grid(1, 20, -2.0, 20.0, 5.0, 1.0), grid(2, 20, -1.0, 19.0, 5.5, 1.0)];
        let cfg = config(4, mode == "transparent");
        let mut hider = BucketHider::new();
        let mut out = BucketPixels::default();
        // "resolve" samples one bucket and filters it n times; otherwise each of the n buckets
        // is begun, sampled and filtered.
        hider.begin(&cfg, 0, 0, 16, 16);
        for g in &grids {
            hider.sample(&cfg, black_box(g));
        }
        for _ in 0..n {
            if mode != "resolve" {
                hider.begin(&cfg, 0, 0, 16, 16);
                for g in &grids {
                    hider.sample(&cfg, black_box(g));
                }
            }
            hider.resolve(&cfg, &mut out);
        }
        black_box(&out);
        return;
    }
    benches();
    Criterion::default().configure_from_args().final_summary();
}
