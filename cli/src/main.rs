//! `reyes`: render RIB scenes locally, check them, run or use a render farm, and measure what
//! accuracy costs in time.

use anyhow::Result;
use clap::{Parser, Subcommand};
use std::process::ExitCode;

mod bench;
mod check;
mod compare;
mod farm;
mod farm_sim;
mod render;
mod sweep;

/// A distributed REYES renderer for RenderMan RIB scenes.
#[derive(Parser, Debug)]
#[command(name = "reyes", version, about)]
struct Cli {
    /// Log format for diagnostics and tracing output.
    #[arg(long, global = true, value_enum, default_value_t = LogFormat::Text)]
    log_format: LogFormat,
    #[command(subcommand)]
    command: Command,
}

/// How logs are printed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum LogFormat {
    /// Human-readable lines.
    Text,
    /// One JSON object per line.
    Json,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Render a RIB scene on this machine (master and workers in one process).
    Render(render::RenderArgs),
    /// Parse RIB files and report errors, warnings and a summary.
    Check(check::CheckArgs),
    /// Measure wall time, throughput and memory on the benchmark scenes.
    Bench(bench::BenchArgs),
    /// Compare two images: RMSE, PSNR, SSIM and the largest difference, in linear float.
    Compare(compare::CompareArgs),
    /// Measure what each quality knob costs: error against time, with the Pareto front.
    Sweep(sweep::SweepArgs),
    /// Measure a scene's buckets once and simulate N ideal farm workers under both readiness rules.
    FarmSim(farm_sim::FarmSimArgs),
    #[command(flatten)]
    Farm(farm::FarmCommand),
}

fn init_tracing(format: LogFormat) {
    let filter = tracing_subscriber::EnvFilter::try_from_env("REYES_LOG").unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn"));
    let builder = tracing_subscriber::fmt().with_env_filter(filter).with_writer(std::io::stderr);
    match format {
        LogFormat::Json => builder.json().init(),
        LogFormat::Text => builder.init(),
    }
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            let code = if e.use_stderr() { 2 } else { 0 };
            let _ = e.print();
            return ExitCode::from(code);
        }
    };
    let log_json = cli.log_format == LogFormat::Json;
    // The farm commands set up their own tracing (spans per job and bucket); the others share one.
    if !matches!(cli.command, Command::Farm(_)) {
        init_tracing(cli.log_format);
    }
    let result: Result<ExitCode> = match cli.command {
        Command::Render(a) => render::run(a),
        Command::Check(a) => check::run(a),
        Command::Bench(a) => bench::run(a),
        Command::Compare(a) => compare::run(a),
        Command::Sweep(a) => sweep::run(a),
        Command::FarmSim(a) => farm_sim::run(a),
        Command::Farm(cmd) => farm::run(cmd, log_json),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("reyes: error: {e:#}");
            ExitCode::from(1)
        }
    }
}
