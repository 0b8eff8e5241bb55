//! `reyes farm-sim`: what the seed's readiness rule allows a farm of N ideal workers to do on a
//! scene, with and without early start.
//!
//! Renders the scene once in this process, keeps every bucket's measured wall time (and the part
//! of it that must follow the bucket's last junk), then list-schedules those buckets on N workers
//! with no communication cost ([`reyes_sched::simulate`]). The efficiency T1 / (N · TN) is the
//! ceiling a real farm can approach: what the diagonal readiness chain costs by itself.

use anyhow::{Context, Result};
use clap::Args;
use reyes_core::render::local::{LocalOptions, render_frame};
use reyes_core::scene::{self, LoadOptions, Overrides};
use reyes_sched::simulate::{BucketCost, SharedRules, makespan, makespan_early_start, schedule_shared};
use std::path::PathBuf;
use std::process::ExitCode;

/// Arguments of `reyes farm-sim`.
#[derive(Args, Debug)]
pub struct FarmSimArgs {
    /// The scene (its last frame is measured).
    pub scene: PathBuf,
    /// Image size `WxH` (replaces the scene's Format).
    #[arg(long, value_parser = parse_size)]
    pub size: Option<(u32, u32)>,
    /// Bucket edge in pixels.
    #[arg(long)]
    pub bucket_size: Option<u32>,
    /// Worker counts to simulate.
    #[arg(long, value_delimiter = ',', default_value = "1,2,4,8,16")]
    pub workers: Vec<usize>,
    /// Render threads for the measuring render (bucket times are wall times of one bucket).
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
    /// Early start: started buckets a worker may hold while they wait for their last junk.
    #[arg(long, default_value_t = 2)]
    pub parked: usize,
    /// Also print every bucket's cost and late part (ms).
    #[arg(long)]
    pub buckets: bool,
    /// Sharing the tail (as `reyes master --share-parts`): buckets leased while fewer than N
    /// are left are cut into this many bands of rows. 0 or 1: that table is not printed.
    #[arg(long, default_value_t = 4)]
    pub share_parts: u8,
    /// What each lease costs before its work starts, in milliseconds (a farm's lease, PRIMS and
    /// FORWARDED round trips, at the workers' speed): the sharing table's chain pays it per step.
    #[arg(long, default_value_t = 0.0)]
    pub latency_ms: f64,
}

fn parse_size(s: &str) -> Result<(u32, u32), String> {
    let (w, h) = s.split_once('x').ok_or_else(|| format!("expected WxH, got {s:?}"))?;
    let w: u32 = w.parse().map_err(|_| format!("bad width in {s:?}"))?;
    let h: u32 = h.parse().map_err(|_| format!("bad height in {s:?}"))?;
    if w == 0 || h == 0 {
        return Err(format!("{s:?}: width and height must be positive"));
    }
    Ok((w, h))
}

/// Runs `reyes farm-sim`; prints a Markdown table.
pub fn run(args: FarmSimArgs) -> Result<ExitCode> {
    let overrides = Overrides { resolution: args.size, bucket_size: args.bucket_size, ..Default::default() };
    let loaded = scene::load(&args.scene, &LoadOptions { overrides, root: None }).with_context(|| format!("loading {}", args.scene.display()))?;
    let frame = loaded.frames.into_iter().next_back().with_context(|| format!("{}: no frame", args.scene.display()))?;
    let (nx, ny) = frame.setup.bucket_counts();
    // Buckets measured as farm workers render them: grids held back until the junk is out.
    let opts = LocalOptions { threads: args.threads, defer_sampling: true, ..Default::default() };
    let r = render_frame(&frame.setup, frame.prims, &opts, &|_, _| {}).map_err(|e| anyhow::anyhow!(e))?;
    let costs = r.bucket_costs;
    let total: u64 = costs.iter().map(|c| c.cost).sum();
    let busiest = costs.iter().map(|c| c.cost).max().unwrap_or(0);
    outln!("{}: {}x{} buckets, bucket work {:.3} s in all, slowest bucket {:.3} s", args.scene.display(), nx, ny, total as f64 * 1e-9, busiest as f64 * 1e-9);
    if args.buckets {
        let mut sorted = costs.clone();
        sorted.sort_by_key(|c| (c.bucket.j, c.bucket.i));
        for c in &sorted {
            outln!("{} {:.1} ms, late {:.1} ms, junk out after {:.1} ms", c.bucket, c.cost as f64 * 1e-6, c.late as f64 * 1e-6, c.forwarded as f64 * 1e-6);
        }
    }
    outln!();
    let late: u64 = costs.iter().map(|c| c.late).sum();
    outln!("late parts (filtering, sampling forwarded grids): {:.3} s in all", late as f64 * 1e-9);
    outln!();
    // The seed's rule forwards junk with the result; early forwarding as soon as it is out.
    let at_end: Vec<BucketCost> = costs.iter().map(|c| BucketCost { forwarded: c.cost, ..*c }).collect();
    outln!("| workers | seed rule: makespan s | efficiency | early start | efficiency | early forwarding | efficiency | both | efficiency |");
    outln!("|---|---|---|---|---|---|---|---|---|");
    for &n in &args.workers {
        let runs = [
            makespan(nx, ny, &at_end, n),
            makespan_early_start(nx, ny, &at_end, n, args.parked),
            makespan(nx, ny, &costs, n),
            makespan_early_start(nx, ny, &costs, n, args.parked),
        ];
        let eff = |t: u64| if t == 0 { 1.0 } else { total as f64 / (n as f64 * t as f64) };
        let cells: Vec<String> = runs.iter().map(|&t| format!("{:.3} | {:.3}", t as f64 * 1e-9, eff(t))).collect();
        outln!("| {n} | {} |", cells.join(" | "));
    }
    if args.share_parts > 1 {
        let parts = args.share_parts;
        outln!();
        outln!(
            "Early forwarding, sharing the tail: buckets leased while fewer than N are left are cut into {parts} bands of rows (part 0 does the geometry, each band its own sampling and filtering; each lease costs {} ms before its work; quiet buckets: those no primitive reaches start at once and hold up nobody; utilization = work / (N · makespan), overhead = work / work at N = 1):",
            args.latency_ms
        );
        outln!();
        outln!("| workers | rule | makespan s | efficiency | utilization | overhead |");
        outln!("|---|---|---|---|---|---|");
        for &n in &args.workers {
            // The tail only, then the start too (a bucket leased while fewer are ready than
            // workers idle).
            let latency = (args.latency_ms.max(0.0) * 1e6) as u64;
            for (rule, start, quiet, heavy) in [
                ("tail", false, false, 0),
                ("tail and start", true, false, 0),
                ("tail, quiet buckets", false, true, 0),
                ("tail, quiet, heavy (the farm's rules, costs as weights)", false, true, u64::from(reyes_master::manager::HEAVY_BUCKET_FACTOR)),
            ] {
                let r = schedule_shared(nx, ny, &costs, n, n, parts, SharedRules { start, quiet, latency, heavy });
                let per = |v: u64| if r.makespan == 0 { 1.0 } else { v as f64 / (n as f64 * r.makespan as f64) };
                outln!("| {n} | {rule} | {:.3} | {:.3} | {:.3} | {:.3} |", r.makespan as f64 * 1e-9, per(total), per(r.work), r.work as f64 / total.max(1) as f64);
            }
        }
    }
    Ok(ExitCode::SUCCESS)
}
