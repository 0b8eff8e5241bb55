//! `reyes bench`: wall time of the benchmark scenes at 1 and 2 threads (best of K, in this
//! process), micropolygons shaded per second per core, the 2-thread speed-up, the ratio to
//! Aqsis 1.8.4's times read from `../shared/reference-aqsis/TIMINGS.md`, how busy the threads
//! were (the structure's own limit on the speed-up), the machine's own ceiling for it (N
//! independent one-thread copies at once), and peak memory.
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
    /// Internal: time this many independent one-thread copies of the case named by `--only`
    /// in this process and print the seconds (the parent runs it as a child process, so that
    /// the copies' memory does not stay in the parent and inflate its peak RSS figures).
    #[arg(long, hide = true)]
    pub copies: Option<usize>,
}

struct Case {
    name: &'static str,
    scene: &'static str,
    resolution: Option<(u32, u32)>,
    /// Run the standard shaders compiled from `aqsis-shaders-standard/*.sl` (the shading
    /// language's interpreter) instead of as built-ins.
    compiled: bool,
}

impl Case {
    fn overrides(&self, scenes: &Path) -> Overrides {
        let mut o = Overrides { resolution: self.resolution, ..Default::default() };
        if self.compiled {
            o.builtin_shaders = Some(false);
            o.shader_dirs = vec![scenes.join("aqsis-shaders-standard")];
        }
        o
    }
}

const CASES: &[Case] = &[
    Case { name: "teapot_plastic", scene: "teapot/teapot_plastic.rib", resolution: None, compiled: false },
    Case { name: "bunny_res2_plastic", scene: "stanford-bunny/bunny_res2_plastic.rib", resolution: None, compiled: false },
    Case { name: "teapot_grid_1080p", scene: "teapot/teapot_grid_1080p.rib", resolution: None, compiled: false },
    Case { name: "bunny_full_1080p", scene: "stanford-bunny/bunny_full_1080p.rib", resolution: None, compiled: false },
    Case { name: "teapot_grid_3200x2400", scene: "teapot/teapot_grid_1080p.rib", resolution: Some((3200, 2400)), compiled: false },
    Case { name: "rsl_teapot_plastic", scene: "teapot/teapot_plastic.rib", resolution: None, compiled: true },
    Case { name: "rsl_bunny_res2_plastic", scene: "stanford-bunny/bunny_res2_plastic.rib", resolution: None, compiled: true },
];

/// Reads Aqsis's best wall times by case name from its TIMINGS.md table.
fn aqsis_times(scenes: &Path) -> HashMap<String, f64> {
    let mut m = HashMap::new();
    let Ok(text) = std::fs::read_to_string(scenes.join("../reference-aqsis/TIMINGS.md")) else { return m };
    for line in text.lines() {
        let cols: Vec<&str> = line.split('|').map(str::trim).collect();
        // | case | scene | resolution | samples | shading rate | bucket | wall s | ...
        if cols.len() > 7
            && let Ok(t) = cols[7].parse::<f64>()
        {
            m.insert(cols[1].to_string(), t);
        }
    }
    m
}

fn reset_peak_rss() {
    // Linux: writing 5 to clear_refs resets VmHWM, so each case reports its own peak.
    let _ = std::fs::write("/proc/self/clear_refs", "5");
}

/// The best run of one case at one thread count.
#[derive(Clone, Copy)]
struct Best {
    wall: f64,
    micropolygons: u64,
    busy: f64,
    peak: u64,
    resolution: (u32, u32),
}

/// Loads and renders `path` once in memory; the wall time includes loading, as Aqsis's does.
fn render_once(path: &Path, overrides: &Overrides, threads: usize) -> Result<Best> {
    reset_peak_rss();
    let t = Instant::now();
    // The loader's errors name the file.
    let sc = scene::load(path, &LoadOptions { overrides: overrides.clone(), root: None }).context("loading a benchmark scene")?;
    let (mut micropolygons, mut busy, mut resolution) = (0, 0.0, (0, 0));
    for frame in sc.frames {
        resolution = (frame.setup.camera.xres, frame.setup.camera.yres);
        let r = render_frame(&frame.setup, frame.prims, &LocalOptions { threads, ..Default::default() }, &|_, _| {}).map_err(|e| anyhow::anyhow!(e))?;
        micropolygons = r.stats.micropolygons;
        busy = r.occupancy.busy_fraction();
    }
    let wall = t.elapsed().as_secs_f64();
    Ok(Best { wall, micropolygons, busy, peak: crate::render::peak_rss_bytes().unwrap_or(0), resolution })
}

/// Wall time of `copies` one-thread renders of `path` running at once, each in its own thread
/// with its own scene: perfectly parallel work, so `copies · T1 / this` is the speed-up this
/// machine can give `copies` cores at the moment, whatever the renderer does (shared caches,
/// memory bandwidth, a host busy with other guests).
fn render_copies_here(path: &Path, overrides: &Overrides, copies: usize) -> Result<f64> {
    let t = Instant::now();
    std::thread::scope(|scope| {
        let runs: Vec<_> = (0..copies).map(|_| scope.spawn(|| render_once(path, overrides, 1))).collect();
        runs.into_iter().try_for_each(|r| r.join().map_err(|_| anyhow::anyhow!("a benchmark thread panicked"))?.map(drop))
    })?;
    Ok(t.elapsed().as_secs_f64())
}

/// [`render_copies_here`] in a child process of this binary (see [`BenchArgs::copies`]).
fn render_copies(scenes: &Path, case: &Case, copies: usize) -> Result<f64> {
    let exe = std::env::current_exe().context("finding this program to time the copies")?;
    let out = std::process::Command::new(exe)
        .arg("bench")
        .arg("--scenes")
        .arg(scenes)
        .args(["--only", case.name, "--copies", &copies.to_string()])
        .output()
        .context("running the copies")?;
    let text = String::from_utf8_lossy(&out.stdout);
    if !out.status.success() {
        anyhow::bail!("timing {copies} copies of {} failed: {}", case.name, String::from_utf8_lossy(&out.stderr).trim());
    }
    text.trim().parse::<f64>().with_context(|| format!("the copies' time for {}: {text:?}", case.name))
}

/// Runs `reyes bench`.
///
/// The thread counts alternate within each round (1, 2, 1, 2, …), so that a change in the
/// machine's speed during the run (it is shared) reaches every count alike and the speed-up,
/// a ratio of two best times, compares like with like. Each round also times N independent
/// one-thread copies at once for every N > 1 ([`render_copies`]): the machine's own ceiling
/// for the speed-up, measured in the same run.
pub fn run(args: BenchArgs) -> Result<ExitCode> {
    if let Some(copies) = args.copies {
        let case = CASES.iter().find(|c| Some(c.name) == args.only.as_deref()).context("--copies needs --only with an exact case name")?;
        let overrides = case.overrides(&args.scenes);
        outln!("{}", render_copies_here(&args.scenes.join(case.scene), &overrides, copies)?);
        return Ok(ExitCode::SUCCESS);
    }
    if !args.scenes.is_dir() {
        anyhow::bail!(
            "{}: no such folder; the benchmark scenes (teapot, Stanford bunny) are public scenes kept outside this repository: point --scenes at the folder holding teapot/ and stanford-bunny/",
            args.scenes.display()
        );
    }
    let aqsis = aqsis_times(&args.scenes);
    outln!(
        "| case | resolution | threads | best wall s | micropolygons | Mmp/s per core | speed-up vs 1 thread | machine ceiling | threads busy % | Aqsis 1 thread s | Aqsis / ours | peak RSS MiB |"
    );
    outln!("|---|---|---|---|---|---|---|---|---|---|---|---|");
    for case in CASES {
        if args.only.as_deref().is_some_and(|o| !case.name.contains(o)) {
            continue;
        }
        let path = args.scenes.join(case.scene);
        let overrides = case.overrides(&args.scenes);
        let mut best: Vec<Option<Best>> = vec![None; args.threads.len()];
        let mut copies_best = vec![f64::INFINITY; args.threads.len()];
        for _ in 0..args.repeat.max(1) {
            for (slot, &threads) in copies_best.iter_mut().zip(&args.threads) {
                if threads > 1 {
                    *slot = slot.min(render_copies(&args.scenes, case, threads)?);
                }
            }
            for (slot, &threads) in best.iter_mut().zip(&args.threads) {
                let run = render_once(&path, &overrides, threads)?;
                let peak = slot.map_or(0, |b| b.peak).max(run.peak);
                if slot.is_none_or(|b| run.wall < b.wall) {
                    *slot = Some(run);
                }
                if let Some(b) = slot.as_mut() {
                    b.peak = peak;
                }
            }
        }
        let one_thread = args.threads.iter().zip(&best).find(|(t, _)| **t == 1).and_then(|(_, b)| b.map(|b| b.wall));
        for ((b, &threads), &copies) in best.iter().zip(&args.threads).zip(&copies_best) {
            let Some(b) = b else { continue };
            let speedup = one_thread.map(|t1| format!("{:.2}", t1 / b.wall)).unwrap_or_else(|| "-".into());
            let ceiling = match one_thread {
                Some(t1) if copies.is_finite() => format!("{:.2}", threads as f64 * t1 / copies),
                _ => "-".into(),
            };
            let (aq, ratio) = match (aqsis.get(case.name), case.resolution) {
                (Some(&a), None) => (format!("{a:.2}"), format!("{:.2}", a / b.wall)),
                _ => ("-".into(), "-".into()),
            };
            let per_core = b.micropolygons as f64 / b.wall / threads as f64 / 1e6;
            outln!(
                "| {} | {}x{} | {} | {:.3} | {} | {:.2} | {} | {} | {:.1} | {} | {} | {:.1} |",
                case.name,
                b.resolution.0,
                b.resolution.1,
                threads,
                b.wall,
                b.micropolygons,
                per_core,
                speedup,
                ceiling,
                100.0 * b.busy,
                aq,
                ratio,
                b.peak as f64 / 1048576.0
            );
        }
    }
    Ok(ExitCode::SUCCESS)
}
