//! `reyes`: the REYES renderer's command line (farm commands only in this branch; the lead's
//! main adds `render`, `check` and the rest).

mod farm;

use clap::Parser;

/// The REYES renderer and render farm.
#[derive(clap::Parser, Debug)]
#[command(name = "reyes", version)]
struct Cli {
    /// Log format: `text` or `json`.
    #[arg(long, global = true, default_value = "text")]
    log_format: String,
    #[command(subcommand)]
    command: Command,
}

#[derive(clap::Subcommand, Debug)]
enum Command {
    #[command(flatten)]
    Farm(farm::FarmCommand),
}

fn main() -> anyhow::Result<std::process::ExitCode> {
    let cli = Cli::parse();
    let log_json = cli.log_format == "json";
    match cli.command {
        Command::Farm(cmd) => farm::run(cmd, log_json),
    }
}
