//! `reyes`: render RIB scenes locally, check them, run or use a render farm, and measure what
//! accuracy costs in time.

use anyhow::Result;
use clap::{Parser, Subcommand};
use std::process::ExitCode;

/// `println!` for the command's output: when the reader has gone (`reyes check x.rib | head`),
/// the command stops quietly instead of panicking on the broken pipe.
macro_rules! outln {
    () => {
        $crate::write_out("\n")
    };
    ($($arg:tt)*) => {
        $crate::write_out(&format!("{}\n", format_args!($($arg)*)))
    };
}

/// [`outln!`] without the newline.
macro_rules! out {
    ($($arg:tt)*) => {
        $crate::write_out(&format!($($arg)*))
    };
}

/// The allocator: mimalloc. The renderer's threads free what other threads allocated (grids
/// and work items forwarded to later buckets), which glibc's malloc does under the allocating
/// arena's lock. Measured in one session, interleaved (docs/benchmarks.md, "Session 11"): two
/// threads went from 1.90–1.93× one thread to 1.93–1.95× (bunny_res2, teapot_grid_1080p).
/// Built with `no_thp`: with transparent huge pages, its eagerly committed arenas doubled a
/// render's peak RSS and made a farm worker's 5× (21 → 117 MiB); without, 21 → 35 MiB.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

mod bench;
mod check;
mod compare;
mod farm;
mod farm_sim;
mod maketexture;
mod render;
mod shader;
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
    /// Compile shading-language (.sl) files, or describe a shader's parameters.
    Shader(shader::ShaderArgs),
    /// Measure wall time, throughput and memory on the benchmark scenes.
    Bench(bench::BenchArgs),
    /// Make a mipmapped, tiled texture (or environment) file from images, as MakeTexture does.
    Maketexture(maketexture::MakeTextureArgs),
    /// Compare two images: RMSE, PSNR, SSIM and the largest difference, in linear float.
    Compare(compare::CompareArgs),
    /// Measure what each quality knob costs: error against time, with the Pareto front.
    Sweep(sweep::SweepArgs),
    /// Measure a scene's buckets once and simulate N ideal farm workers under both readiness rules.
    FarmSim(farm_sim::FarmSimArgs),
    #[command(flatten)]
    Farm(farm::FarmCommand),
}

/// Logs to stderr at `default_level` unless `REYES_LOG` says otherwise.
/// The log filter: `REYES_LOG`, else the conventional `RUST_LOG`, else `default_level`.
///
/// Logging never fails the program: a log sink that cannot be written (a closed pipe, a full
/// disk) loses the lines (`log_internal_errors(false)` where the subscribers are built: the
/// report of such a failure would itself panic on the same broken stderr).
pub fn log_filter(default_level: &str) -> tracing_subscriber::EnvFilter {
    tracing_subscriber::EnvFilter::try_from_env("REYES_LOG")
        .or_else(|_| tracing_subscriber::EnvFilter::try_from_env("RUST_LOG"))
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(default_level))
}

fn init_tracing(format: LogFormat, default_level: &str) {
    let builder = tracing_subscriber::fmt().with_env_filter(log_filter(default_level)).with_writer(std::io::stderr).log_internal_errors(false);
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
        // `render --quiet` hides warnings, the logged ones too (errors still show).
        let level = if matches!(&cli.command, Command::Render(a) if a.quiet) { "error" } else { "warn" };
        init_tracing(cli.log_format, level);
    }
    let result: Result<ExitCode> = match cli.command {
        Command::Render(a) => render::run(a),
        Command::Check(a) => check::run(a),
        Command::Shader(a) => shader::run(a),
        Command::Bench(a) => bench::run(a),
        Command::Compare(a) => compare::run(a),
        Command::Maketexture(a) => maketexture::run(a),
        Command::Sweep(a) => sweep::run(a),
        Command::FarmSim(a) => farm_sim::run(a),
        Command::Farm(cmd) => farm::run(cmd, log_json),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            // Each cause once (the worker's connection errors are joined the same way).
            eprintln!("reyes: error: {}", reyes_worker::connect::error_chain(e.as_ref()));
            // A bad combination of arguments is a usage error, as clap's own are (README).
            ExitCode::from(if e.downcast_ref::<UsageError>().is_some() { 2 } else { 1 })
        }
    }
}

/// Writes `text` to standard output; exits with success when the reader has closed the pipe.
pub fn write_out(text: &str) {
    use std::io::Write;
    let mut stdout = std::io::stdout().lock();
    match stdout.write_all(text.as_bytes()).and_then(|()| stdout.flush()) {
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => std::process::exit(0),
        // Output that cannot be written (a full disk) is the command's failure, said once.
        Err(e) => {
            eprintln!("reyes: error: writing the output: {e}");
            std::process::exit(1);
        }
        Ok(()) => {}
    }
}

/// A progress bar style for buckets whose `{rate}` is buckets per second with one decimal
/// (indicatif's own `{per_sec}` prints four, with a thousands separator).
pub fn bucket_bar_style(template: &str) -> indicatif::ProgressStyle {
    indicatif::ProgressStyle::with_template(template).unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()).with_key(
        "rate",
        |state: &indicatif::ProgressState, w: &mut dyn std::fmt::Write| {
            let _ = write!(w, "{:.1}/s", state.per_sec());
        },
    )
}

/// An argument the command line parser accepted but the command cannot use (exit code 2).
#[derive(Debug)]
pub struct UsageError(pub String);

impl std::fmt::Display for UsageError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for UsageError {}

#[cfg(test)]
mod tests {
    use reyes_worker::connect::error_chain;

    /// What `main` prints for an error.
    fn describe(e: &anyhow::Error) -> String {
        error_chain(e.as_ref())
    }

    #[derive(Debug)]
    struct Repeating(&'static str, Option<Box<Repeating>>);
    impl std::fmt::Display for Repeating {
        fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            f.write_str(self.0)
        }
    }
    impl std::error::Error for Repeating {
        fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
            self.1.as_deref().map(|e| e as _)
        }
    }

    #[test]
    fn describe_prints_each_cause_once() {
        let inner = Repeating("tcp connect error: Connection refused", None);
        let middle = Repeating("tcp connect error", Some(Box::new(inner)));
        let e = anyhow::Error::new(Repeating("transport error", Some(Box::new(middle)))).context("cannot connect");
        assert_eq!(describe(&e), "cannot connect: transport error: tcp connect error: Connection refused");
        let io = anyhow::Error::new(std::io::Error::other("No such file")).context("No such file");
        assert_eq!(describe(&io), "No such file");
    }
}
