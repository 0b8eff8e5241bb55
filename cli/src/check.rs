//! `reyes check`: parse RIB files, print located errors and warnings and a summary.

use anyhow::Result;
use clap::Args;
use reyes_core::rib::ParseOptions;
use reyes_core::rib::check::check_files;
use std::path::PathBuf;
use std::process::ExitCode;

/// Arguments of `reyes check`.
#[derive(Args, Debug)]
pub struct CheckArgs {
    /// RIB files to check.
    #[arg(required = true)]
    pub scenes: Vec<PathBuf>,
    /// Output format.
    #[arg(long, value_parser = ["text", "json"], default_value = "text")]
    pub format: String,
}

/// Runs `reyes check`: exit 0 without errors, 1 with errors (2 is clap's usage error).
pub fn run(args: CheckArgs) -> Result<ExitCode> {
    let report = check_files(&args.scenes, ParseOptions::for_scene);
    if args.format == "json" {
        println!("{}", serde_json::to_string_pretty(&report.to_json())?);
    } else {
        print!("{}", report.to_text());
    }
    Ok(if report.has_errors() { ExitCode::from(1) } else { ExitCode::SUCCESS })
}
