//! `reyes bench`: wall time of the benchmark scenes at 1 and 2 threads (best of K, in this
//! process), micropolygons shaded per second per core, the 2-thread speed-up, the ratio to
//! Aqsis 1.8.4's times read from `../shared/reference-aqsis/TIMINGS.md`, and peak memory.
//! Prints a Markdown table (for docs/benchmarks.md). Renders stay in memory: no file is written.

use anyhow::{Context, Result};
use clap::Args;
use reyes_core::render::local::{LocalOptions, render_frame};
use reyes_core::scene::{self, LoadOptions, Overrides};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

/// Arguments of `reyes bench`.
#[derive(Args, Debug)]
pub struct BenchArgs {
    /// The public scenes folder.
    #[arg(long, default_value = "../shared/scenes")]
    pub scenes: PathBuf,
    /// Renders per case (the fastest is kept).
    #[arg(long, default_value_t = 3)]
    pub repeat: u32,
    /// Thread counts to measure.
    #[arg(long, value_delimiter = ',', default_value = "1,2")]
    pub threads: Vec<usize>,
    /// Only cases whose name contains this.
    #[arg(long)]
    pub only: Option<String>,
}

struct Case {
    name: &'static str,
    scene: &'static str,
    resolution: Option<(u32, u32)>,
}

const CASES: &[Case] = &[
    Case { name: "teapot_plastic", scene: "teapot/teapot_plastic.rib", resolution: None },
    Case { name: "bunny_res2_plastic", scene: "stanford-bunny/bunny_res2_plastic.rib", resolution: None },
    Case { name: "teapot_grid_1080p", scene: "teapot/teapot_grid_1080p.rib", resolution: None },
    Case { name: "bunny_full_1080p", scene: "stanford-bunny/bunny_full_1080p.rib", resolution: None },
    Case { name: "teapot_grid_3200x2400", scene: "teapot/teapot_grid_1080p.rib", resolution: Some((3200, 2400)) },
];

/// Reads Aqsis's best wall times by case name from its TIMINGS.md table.
fn aqsis_times(scenes: &Path) -> HashMap<String, f64> {
    let mut m = HashMap::new();
    let Ok(text) = std::fs::read_to_string(scenes.join("../reference-aqsis/TIMINGS.md")) else { return m };
    for line in text.lines() {
        let cols: Vec<&str> = line.split('|').map(str::trim).collect();
        // | case | scene | resolution | samples | shading rate | bucket | wall s | ...
        if cols.len() > 7 {
            if let Ok(t) = cols[7].parse::<f64>() {
                m.insert(cols[1].to_string(), t);
            }
        }
    }
    m
}

fn reset_peak_rss() {
    // Linux: writing 5 to clear_refs resets VmHWM, so each case reports its own peak.
    let _ = std::fs::write("/proc/self/clear_refs", "5");
}

/// Runs `reyes bench`.
pub fn run(args: BenchArgs) -> Result<ExitCode> {
    let aqsis = aqsis_times(&args.scenes);
    println!("| case | resolution | threads | best wall s | micropolygons | Mmp/s per core | speed-up vs 1 thread | Aqsis 1 thread s | Aqsis / ours | peak RSS MiB |");
    println!("|---|---|---|---|---|---|---|---|---|---|");
    for case in CASES {
        if args.only.as_deref().is_some_and(|o| !case.name.contains(o)) {
            continue;
        }
        let path = args.scenes.join(case.scene);
        let overrides = Overrides { resolution: case.resolution, ..Default::default() };
        let mut one_thread = None;
        for &threads in &args.threads {
            let mut best = f64::INFINITY;
            let mut mps = 0;
            let mut peak = 0u64;
            let mut res = (0, 0);
            for _ in 0..args.repeat.max(1) {
                reset_peak_rss();
                let t = Instant::now();
                let sc = scene::load(&path, &LoadOptions { overrides: overrides.clone(), root: None }).with_context(|| format!("{}", path.display()))?;
                for frame in sc.frames {
                    res = (frame.setup.camera.xres, frame.setup.camera.yres);
                    let r = render_frame(&frame.setup, frame.prims, &LocalOptions { threads, ..Default::default() }, &|_, _| {}).map_err(|e| anyhow::anyhow!(e))?;
                    mps = r.stats.micropolygons;
                }
                best = best.min(t.elapsed().as_secs_f64());
                peak = peak.max(crate::render::peak_rss_bytes().unwrap_or(0));
            }
            if threads == 1 {
                one_thread = Some(best);
            }
            let speedup = one_thread.map(|t1| format!("{:.2}", t1 / best)).unwrap_or_else(|| "-".into());
            let (aq, ratio) = match (aqsis.get(case.name), case.resolution) {
                (Some(&a), None) => (format!("{a:.2}"), format!("{:.2}", a / best)),
                _ => ("-".into(), "-".into()),
            };
            let per_core = mps as f64 / best / threads as f64 / 1e6;
            println!(
                "| {} | {}x{} | {} | {:.3} | {} | {:.2} | {} | {} | {} | {:.1} |",
                case.name, res.0, res.1, threads, best, mps, per_core, speedup, aq, ratio, peak as f64 / 1048576.0
            );
        }
    }
    Ok(ExitCode::SUCCESS)
}
