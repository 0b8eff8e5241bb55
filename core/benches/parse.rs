//! Parse throughput (MB/s of RIB, one core) on the shared number-heavy scenes, and the memory
//! the loaded scenes hold against their numbers as f32 (issue #2's 1.5× target; exact accounting
//! by `reyes_core::scene::memory`). Skips cleanly when the shared scene folder is absent.
//! Run: `cargo bench -p reyes-core --bench parse`.

// criterion_group! generates an undocumented `benches` function.
#![allow(missing_docs)]

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use reyes_core::rib::{ParseOptions, Request, RiTarget, SourceLoc, TargetAbort, parse_bytes};
use std::path::Path;

/// Counts requests and keeps nothing, so the bench measures the front end alone.
struct Count(u64);

impl RiTarget for Count {
    fn request(&mut self, req: Request, _loc: &SourceLoc) -> Result<(), TargetAbort> {
        self.0 += 1;
        drop(req);
        Ok(())
    }
}

fn bench_parse(c: &mut Criterion) {
    let scenes = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/scenes");
    let mut group = c.benchmark_group("parse");
    group.sample_size(20);
    for rel in ["stanford-bunny/bunny_full.rib", "teapot/teapot_grid_1080p.rib", "aqsis-regression/RIBs/Misc/many_teapots.rib"] {
        let path = scenes.join(rel);
        let Ok(bytes) = std::fs::read(&path) else {
            eprintln!("skipping {rel}: not found at {}", path.display());
            continue;
        };
        let opts = ParseOptions::for_scene(&path);
        // Throughput counts every byte parsed, archives included (teapot_grid reads 240 archives).
        let parsed = match parse_bytes(rel, &bytes, &opts, &mut Count(0)) {
            Ok(stats) => stats.bytes,
            Err(e) => {
                eprintln!("skipping {rel}: {e}");
                continue;
            }
        };
        group.throughput(Throughput::Bytes(parsed));
        group.bench_function(rel, |b| {
            b.iter(|| {
                let mut target = Count(0);
                let _ = parse_bytes(rel, &bytes, &opts, &mut target);
                target.0
            })
        });
    }
    group.finish();
}

/// Not timed: prints the loaded scenes' memory against their numbers as f32.
fn report_memory(_c: &mut Criterion) {
    let scenes = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/scenes");
    for rel in ["stanford-bunny/bunny_full_1080p.rib", "teapot/teapot_grid_1080p.rib"] {
        match reyes_core::scene::memory::measure_file(&scenes.join(rel)) {
            Ok(r) => eprintln!(
                "memory {rel}: {} numbers = {} bytes as f32; loaded {} bytes (prims {}, shapes {}, setup {}; {} prims, {} shared shapes): {:.3}x",
                r.numbers,
                r.numbers * 4,
                r.memory.total(),
                r.memory.prims,
                r.memory.shapes,
                r.memory.setup,
                r.memory.prim_count,
                r.memory.shape_count,
                r.ratio()
            ),
            Err(e) => eprintln!("skipping memory of {rel}: {e}"),
        }
    }
}

criterion_group!(benches, bench_parse, report_memory);
criterion_main!(benches);
