//! The farm commands: `reyes master`, `reyes worker`, `reyes submit`, `reyes jobs`, `reyes job`,
//! `reyes watch`, `reyes logs`, `reyes cancel`, `reyes fetch`, `reyes workers` and `reyes cluster`.

pub(crate) mod client;
mod cluster;
mod scan;

use anyhow::{Context, Result};
use reyes_worker::connect::MasterAddress;
use std::io::Write;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

/// Where the master is, and how to authenticate.
#[derive(clap::Args, Clone, Debug)]
pub struct ConnArgs {
    /// Master URL (`http://host:port`, `https://...`, or `host:port`).
    #[arg(long, env = "REYES_MASTER", default_value = "http://127.0.0.1:50051")]
    pub master: String,
    /// Bearer token the master requires.
    #[arg(long, env = "REYES_TOKEN", hide_env_values = true)]
    pub token: Option<String>,
    /// CA certificate (PEM) to trust for an https master.
    #[arg(long)]
    pub tls_ca: Option<PathBuf>,
}

impl ConnArgs {
    fn address(&self) -> MasterAddress {
        MasterAddress { url: self.master.clone(), token: self.token.clone(), tls_ca: self.tls_ca.clone() }
    }
}

/// `reyes master`.
#[derive(clap::Args, Clone, Debug)]
pub struct MasterArgs {
    /// Address to listen on.
    #[arg(long, default_value = "0.0.0.0:50051")]
    pub listen: SocketAddr,
    /// Jobs, their files and the job database live here.
    #[arg(long, default_value = "reyes-data")]
    pub data_dir: PathBuf,
    /// Bearer token required from workers and clients.
    #[arg(long, env = "REYES_TOKEN", hide_env_values = true)]
    pub token: Option<String>,
    /// TLS certificate (PEM); needs --tls-key.
    #[arg(long, requires = "tls_key")]
    pub tls_cert: Option<PathBuf>,
    /// TLS private key (PEM).
    #[arg(long, requires = "tls_cert")]
    pub tls_key: Option<PathBuf>,
    /// Seconds without any message from a worker before its leases are revoked.
    #[arg(long, default_value_t = 10.0)]
    pub lease_timeout: f64,
    /// Seconds a worker that is alive may hold a bucket it could render without getting on
    /// with it (asking for its work, sending results) before the bucket is re-issued; doubles
    /// each time the same bucket is. 0: never.
    #[arg(long, default_value_t = 300.0)]
    pub stall_timeout: f64,
    /// Buckets a worker may hold beyond its thread slots (prefetch depth).
    #[arg(long, default_value_t = 1)]
    pub prefetch: u32,
    /// MiB per worker thread slot for the samples of parked buckets: started before they are
    /// ready (early start: they render what is known and wait for their last junk) or stopped
    /// mid-sampling to let a final bucket go first (one, once two fit); 0 (the default) turns
    /// both off. The image is the same either way. At 256² buckets and 4×4 samples a parked
    /// bucket holds 24.4 MiB: 80 allows two started early and one yielded. Off by default since
    /// work stealing and early forwarding came: early start then cost time at 8 workers and
    /// more than halved the CPU 32 workers could use (docs/scaling.md).
    #[arg(long, default_value_t = 0)]
    pub early_start_mib: u32,
    /// Sharing the frame's tail: once fewer buckets than connected worker slots are left, each
    /// bucket leased is cut into this many bands of rows, leased on their own, so that slots the
    /// frame's end would leave idle render parts of the last buckets (part 0 does the bucket's
    /// geometry and junk, every band its own sampling and filtering). The image is the same.
    /// 0 or 1: off.
    #[arg(long, default_value_t = reyes_master::DEFAULT_SHARE_PARTS)]
    pub share_parts: u8,
    /// Largest accepted upload in MiB.
    #[arg(long, default_value_t = 1024)]
    pub max_upload_mib: u64,
    /// Uploads received at once; a submission beyond that is refused with RESOURCE_EXHAUSTED
    /// (retry later) rather than queued. 0: no limit.
    #[arg(long, default_value_t = 4)]
    pub max_concurrent_uploads: u32,
    /// MiB the jobs of one token (uploads and images) may keep on the master; `reyes delete`
    /// frees them. 0: no quota.
    #[arg(long, default_value_t = 0)]
    pub upload_quota_mib: u64,
    /// Delete jobs this many days after they end (done, failed or cancelled); fractions are
    /// fine. Default: keep them until `reyes delete`.
    #[arg(long)]
    pub keep_jobs_days: Option<f64>,
    /// Distinct workers a bucket may fail on (cannot decode or render its work, sends
    /// undecodable junk, dies or stalls holding it) before its frame and job fail.
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u32).range(1..))]
    pub bucket_attempts: u32,
    /// Buckets of one job a worker may fail before it gets no more of that job's buckets.
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u32).range(1..))]
    pub worker_failure_limit: u32,
    /// HTTP address for Prometheus metrics (`/metrics`) and the web page (`/`): jobs, workers
    /// and a live mosaic of the running frame. Reading needs no token; cancel and priority
    /// buttons need --token's value.
    #[arg(long, visible_alias = "metrics-listen")]
    pub http_listen: Option<SocketAddr>,
    /// Frames filed into buckets at once: the frames of a `--frames` range (and of other jobs)
    /// render side by side, a later one taking the workers the earlier ones leave idle. Each
    /// holds its primitives in the master's memory.
    #[arg(long, default_value_t = reyes_master::DEFAULT_MAX_ACTIVE_FRAMES, value_parser = clap::value_parser!(u32).range(1..))]
    pub max_active_frames: u32,
    /// Writes the bound address to this file once listening (for scripts using port 0).
    #[arg(long, hide = true)]
    pub addr_file: Option<PathBuf>,
    /// Test hook: HTTP/2 keepalive interval in seconds (the connection closes when a ping is not
    /// answered within twice as long); the partition test keeps connections through a cut.
    #[arg(long, hide = true, default_value_t = 10.0)]
    pub keepalive: f64,
}

/// `reyes worker`.
#[derive(clap::Args, Clone, Debug)]
pub struct WorkerArgs {
    #[command(flatten)]
    conn: ConnArgs,
    /// Buckets rendered at once (default: one per core).
    #[arg(long)]
    pub threads: Option<u32>,
    /// Name shown by `reyes workers` and in job stats (default: HOST-PID).
    #[arg(long)]
    pub name: Option<String>,
    /// Exit with an error instead of reconnecting when the master goes away.
    #[arg(long)]
    pub no_reconnect: bool,
    /// Tags this worker offers (`big,linux`): jobs submitted with `--requires` go only to workers
    /// that have every tag they require.
    #[arg(long, value_delimiter = ',')]
    pub tags: Vec<String>,
    /// Test hook: vanish (exit at once, as if killed) right after the first INIT.
    #[arg(long, hide = true)]
    pub die_after_init: bool,
    /// Test hook: vanish after receiving N PRIMS messages.
    #[arg(long, hide = true)]
    pub die_after_prims: Option<u32>,
    /// Test hook: vanish after sending N JUNK messages, before that bucket's RESULT.
    #[arg(long, hide = true)]
    pub die_after_junk: Option<u32>,
    /// Test hook: vanish after the first FORWARDED (its junk committed early), before that
    /// bucket's RESULT.
    #[arg(long, hide = true)]
    pub die_after_forwarded: bool,
    /// Junk batch size in KiB.
    #[arg(long, hide = true, default_value_t = 1024)]
    pub junk_batch_kib: usize,
    /// Test hook: HTTP/2 keepalive interval in seconds, as the master's.
    #[arg(long, hide = true, default_value_t = 10.0)]
    pub keepalive: f64,
    /// Test hook: sleep this many milliseconds before each bucket's last part (a slow worker).
    #[arg(long, hide = true)]
    pub slow_last_part_ms: Option<u64>,
    /// Disk cache of the files jobs reference (textures), keyed by content hash and kept across
    /// jobs and restarts (default: a temporary folder removed when the worker stops).
    #[arg(long)]
    pub cache_dir: Option<PathBuf>,
    /// Size bound of that cache in bytes (suffixes K, M, G: powers of 1024); least recently used
    /// files are evicted beyond it.
    #[arg(long, value_parser = parse_bytes, default_value = "8G")]
    pub cache_size: u64,
}

/// `1234`, `64K`, `512M`, `8G` (powers of 1024) as bytes.
fn parse_bytes(s: &str) -> Result<u64, String> {
    let t = s.trim();
    let (digits, unit) = match t.char_indices().last() {
        Some((i, c)) if c.is_ascii_alphabetic() => (&t[..i], c.to_ascii_uppercase()),
        _ => (t, 'B'),
    };
    let n: u64 = digits.trim().parse().map_err(|_| format!("{s:?} is not a size (bytes, or a number with K, M or G)"))?;
    let shift = match unit {
        'B' => 0,
        'K' => 10,
        'M' => 20,
        'G' => 30,
        _ => return Err(format!("{s:?}: unknown unit (K, M or G)")),
    };
    n.checked_mul(1 << shift).ok_or_else(|| format!("{s:?} is too large"))
}

/// `reyes submit`.
#[derive(clap::Args, Clone, Debug)]
pub struct SubmitArgs {
    /// The RIB scene (files it references are uploaded with it).
    pub scene: PathBuf,
    #[command(flatten)]
    conn: ConnArgs,
    /// Higher runs first (negative values are fine: `--priority -5`).
    #[arg(long, default_value_t = 0, allow_negative_numbers = true)]
    pub priority: i32,
    /// Job name (default: the scene's file name).
    #[arg(long)]
    pub name: Option<String>,
    /// Wait for the job with a progress bar, then download its images.
    #[arg(long)]
    pub wait: bool,
    /// Output file (replaces the first Display's name; with --wait, downloaded here). The
    /// extension picks the format: .png, .tif/.tiff or .exr.
    #[arg(short = 'o', long, value_parser = crate::render::image_path)]
    pub output: Option<PathBuf>,
    /// Bucket edge in pixels (default: the scene's, or 16). The farm pays per bucket: 64 or more
    /// suits it far better than 16. The size changes the image (REYES splits by bucket).
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=i64::from(reyes_core::scene::MAX_BUCKET_SIZE)))]
    pub bucket_size: Option<u32>,
    /// Render only these frames of a multi-frame RIB, by their FrameBegin numbers: `1-100`,
    /// `1,3,5-9` (default: every frame).
    #[arg(long)]
    pub frames: Option<String>,
    /// Worker tags the job needs (`big,linux`: only workers started with all of them render it).
    #[arg(long, value_delimiter = ',')]
    pub requires: Vec<String>,
    /// Start only after this job is done (repeat, or comma-separate, for several); the job fails
    /// if one of them fails or is cancelled.
    #[arg(long, value_delimiter = ',')]
    pub after: Vec<String>,
}

/// `reyes logs`.
#[derive(clap::Args, Clone, Debug)]
pub struct LogsArgs {
    /// Job id (`job-N`).
    pub id: String,
    #[command(flatten)]
    conn: ConnArgs,
    /// Keep following: print new lines until the job ends.
    #[arg(long, short)]
    pub follow: bool,
}

/// A job id and the master.
#[derive(clap::Args, Clone, Debug)]
pub struct JobArgs {
    /// Job id (`job-N`).
    pub id: String,
    #[command(flatten)]
    conn: ConnArgs,
}

/// `reyes delete`.
#[derive(clap::Args, Clone, Debug)]
pub struct DeleteArgs {
    /// Job id (`job-N`).
    pub id: String,
    /// Cancel the job first if it is queued or running (otherwise such a job is refused).
    #[arg(long)]
    pub cancel: bool,
    #[command(flatten)]
    conn: ConnArgs,
}

/// `reyes fetch`.
#[derive(clap::Args, Clone, Debug)]
pub struct FetchArgs {
    /// Job id.
    pub id: String,
    #[command(flatten)]
    conn: ConnArgs,
    /// Write the (first, or --name) output to this file; default: every output into the current folder.
    #[arg(short = 'o', long)]
    pub output: Option<PathBuf>,
    /// Which output to fetch.
    #[arg(long)]
    pub name: Option<String>,
}

/// `reyes cluster`.
#[derive(clap::Args, Clone, Debug)]
pub struct ClusterArgs {
    /// The RIB scene.
    pub scene: PathBuf,
    /// Worker processes to start.
    #[arg(long, default_value_t = 2)]
    pub workers: u32,
    /// Threads per worker.
    #[arg(long, default_value_t = 1)]
    pub threads: u32,
    /// Output file (replaces the first Display's name; the extension picks the format: .png,
    /// .tif/.tiff or .exr); images land in the current folder otherwise.
    #[arg(short = 'o', long, value_parser = crate::render::image_path)]
    pub output: Option<PathBuf>,
    /// Bucket edge in pixels (default: the scene's, or 16), as for `reyes submit`.
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=i64::from(reyes_core::scene::MAX_BUCKET_SIZE)))]
    pub bucket_size: Option<u32>,
    /// Keep the master's data here (default: a temporary folder, removed afterwards).
    #[arg(long)]
    pub data_dir: Option<PathBuf>,
    /// No progress bar, and only warnings and errors from the master and workers.
    #[arg(long, short)]
    pub quiet: bool,
}

/// The farm's subcommands (flattened into `reyes`'s command list).
#[derive(clap::Subcommand, Clone, Debug)]
pub enum FarmCommand {
    /// Run a render-farm master.
    Master(MasterArgs),
    /// Run a render-farm worker.
    Worker(WorkerArgs),
    /// Submit a scene to a master.
    Submit(SubmitArgs),
    /// List jobs.
    Jobs(ConnArgs),
    /// Show one job and its statistics.
    Job(JobArgs),
    /// Follow a job's events.
    Watch(JobArgs),
    /// Print a job's log (its warnings, errors, frames); `--follow` keeps printing new lines.
    Logs(LogsArgs),
    /// Cancel a job.
    Cancel(JobArgs),
    /// Delete an ended job and its files from the master (a queued or running one only with
    /// --cancel).
    Delete(DeleteArgs),
    /// Download a finished job's images.
    Fetch(FetchArgs),
    /// List connected workers.
    Workers(ConnArgs),
    /// Start a master and N workers on loopback, render a scene, stop them.
    Cluster(ClusterArgs),
}

fn init_tracing(log_json: bool, default: &str) {
    let ansi = std::io::IsTerminal::is_terminal(&std::io::stderr());
    let b = tracing_subscriber::fmt().with_env_filter(crate::log_filter(default)).with_writer(std::io::stderr).with_ansi(ansi).log_internal_errors(false);
    // Another subscriber (the main command's) may already be set: keep it.
    let _ = if log_json { b.json().try_init() } else { b.try_init() };
}

/// Resolves on SIGINT or SIGTERM.
pub async fn terminate_signal() {
    let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()).ok();
    tokio::select! {
        _ = tokio::signal::ctrl_c() => {}
        _ = async {
            match term.as_mut() {
                Some(t) => { t.recv().await; }
                None => std::future::pending::<()>().await,
            }
        } => {}
    }
}

/// Runs a farm command (builds its own tokio runtime).
pub fn run(cmd: FarmCommand, log_json: bool) -> Result<ExitCode> {
    let serving = matches!(cmd, FarmCommand::Master(_) | FarmCommand::Worker(_));
    init_tracing(log_json, if serving { "info" } else { "warn" });
    let mut rt = tokio::runtime::Builder::new_multi_thread();
    if matches!(cmd, FarmCommand::Master(_)) {
        // The master's async work is light; one runtime thread (heavy parsing and image writing
        // go to the blocking pool) spares the wake-ups of a second thread stealing each task.
        rt.worker_threads(1);
    }
    let rt = rt.enable_all().build().context("starting the async runtime")?;
    rt.block_on(run_async(cmd, log_json))
}

async fn run_async(cmd: FarmCommand, log_json: bool) -> Result<ExitCode> {
    let mut stdout = std::io::stdout();
    match cmd {
        FarmCommand::Master(a) => {
            let mut cfg = reyes_master::MasterConfig::new(a.listen, a.data_dir);
            cfg.token = a.token.filter(|t| !t.is_empty());
            cfg.tls = match (a.tls_cert, a.tls_key) {
                (Some(cert), Some(key)) => Some(reyes_master::TlsFiles { cert, key }),
                _ => None,
            };
            cfg.lease_timeout = Duration::from_secs_f64(a.lease_timeout.max(0.05));
            cfg.stall_timeout = (a.stall_timeout > 0.0).then(|| Duration::from_secs_f64(a.stall_timeout.max(0.05)));
            cfg.prefetch = a.prefetch;
            cfg.early_start_mib = a.early_start_mib;
            cfg.share_parts = a.share_parts;
            cfg.uploads = reyes_master::uploads::UploadLimits {
                max_bytes: a.max_upload_mib.saturating_mul(1 << 20),
                max_concurrent: a.max_concurrent_uploads,
                quota_bytes: a.upload_quota_mib.saturating_mul(1 << 20),
            };
            cfg.keep_jobs = a.keep_jobs_days.filter(|d| d.is_finite() && *d >= 0.0).map(|d| Duration::from_secs_f64(d * 86_400.0));
            cfg.failure_limits = reyes_master::failures::FailureLimits { bucket_attempts: a.bucket_attempts, worker_failures: a.worker_failure_limit };
            cfg.http_listen = a.http_listen;
            cfg.keepalive = Duration::from_secs_f64(a.keepalive.clamp(0.1, 86_400.0));
            cfg.max_active_frames = a.max_active_frames;
            let master = reyes_master::bind(cfg).await?;
            let addr = master.local_addr();
            if let Some(f) = a.addr_file {
                // Written whole then renamed, so a reader never sees half an address.
                let tmp = f.with_extension("tmp");
                std::fs::write(&tmp, addr.to_string()).with_context(|| format!("writing {}", tmp.display()))?;
                std::fs::rename(&tmp, &f)?;
            }
            master.serve(terminate_signal()).await?;
            Ok(ExitCode::SUCCESS)
        }
        FarmCommand::Worker(a) => {
            let mut cfg = reyes_worker::WorkerConfig::new(a.conn.address());
            if let Some(t) = a.threads {
                cfg.threads = t.max(1);
            }
            if let Some(n) = a.name {
                cfg.name = n;
            }
            cfg.reconnect = !a.no_reconnect;
            cfg.tags = a.tags;
            cfg.junk_batch_bytes = a.junk_batch_kib.max(1) * 1024;
            cfg.keepalive = Duration::from_secs_f64(a.keepalive.clamp(0.1, 86_400.0));
            cfg.slow_last_part = a.slow_last_part_ms.map(std::time::Duration::from_millis);
            cfg.cache_dir = a.cache_dir;
            cfg.cache_bytes = a.cache_size;
            cfg.crash = if a.die_after_init {
                Some(reyes_worker::CrashPoint::AfterInit)
            } else if let Some(n) = a.die_after_prims {
                Some(reyes_worker::CrashPoint::AfterPrims(n))
            } else if a.die_after_forwarded {
                Some(reyes_worker::CrashPoint::AfterForwarded)
            } else {
                a.die_after_junk.map(reyes_worker::CrashPoint::AfterJunk)
            };
            match reyes_worker::run(cfg, terminate_signal()).await {
                Ok(()) => Ok(ExitCode::SUCCESS),
                Err(reyes_worker::WorkerError::SimulatedCrash) => {
                    tracing::warn!("simulated crash: exiting at once");
                    // Like SIGKILL: no goodbye on the stream, the kernel closes the socket.
                    std::process::exit(137)
                }
                Err(e) => Err(e.into()),
            }
        }
        FarmCommand::Submit(a) => {
            let mut c = client::connect(&a.conn.address()).await?;
            let opts = client::SubmitOptions {
                name: a.name,
                priority: a.priority,
                output: a.output.clone(),
                bucket_size: a.bucket_size,
                frames: a.frames,
                requires: a.requires,
                after: a.after,
            };
            let job = client::submit(&mut c, &a.scene, &opts).await?;
            for w in &job.warnings {
                eprintln!("warning: {w}");
            }
            writeln!(stdout, "{}", job.id)?;
            if !a.wait {
                return Ok(ExitCode::SUCCESS);
            }
            let show = if log_json { client::Show::Json } else { client::Show::Auto };
            let info = client::wait(&mut c, &job.id, show).await?;
            finish_wait(&mut c, &info, a.output.as_deref()).await
        }
        FarmCommand::Jobs(conn) => {
            let mut c = client::connect(&conn.address()).await?;
            client::print_jobs(&mut c, &mut stdout).await?;
            Ok(ExitCode::SUCCESS)
        }
        FarmCommand::Job(a) => {
            let mut c = client::connect(&a.conn.address()).await?;
            let info = client::get_job(&mut c, &a.id).await?;
            client::print_job(&info, &mut stdout)?;
            Ok(ExitCode::SUCCESS)
        }
        FarmCommand::Watch(a) => {
            let mut c = client::connect(&a.conn.address()).await?;
            let info = client::watch(&mut c, &a.id, &mut stdout).await?;
            Ok(if info.state == reyes_proto::v1::JobState::Done as i32 { ExitCode::SUCCESS } else { ExitCode::FAILURE })
        }
        FarmCommand::Logs(a) => {
            let mut c = client::connect(&a.conn.address()).await?;
            client::logs(&mut c, &a.id, a.follow, log_json, &mut stdout).await?;
            Ok(ExitCode::SUCCESS)
        }
        FarmCommand::Cancel(a) => {
            let mut c = client::connect(&a.conn.address()).await?;
            let info = client::cancel(&mut c, &a.id).await?;
            if info.state == reyes_proto::v1::JobState::Cancelled as i32 {
                writeln!(stdout, "{} cancelled", info.id)?;
            } else {
                // Finished or failed before the request: nothing was stopped.
                writeln!(stdout, "{} already {}: nothing to cancel", info.id, client::state_name(info.state))?;
            }
            Ok(ExitCode::SUCCESS)
        }
        FarmCommand::Delete(a) => {
            let mut c = client::connect(&a.conn.address()).await?;
            let r = client::delete(&mut c, &a.id, a.cancel).await?;
            writeln!(stdout, "{} deleted ({} freed)", r.id, client::human_bytes(r.freed_bytes))?;
            Ok(ExitCode::SUCCESS)
        }
        FarmCommand::Fetch(a) => {
            let mut c = client::connect(&a.conn.address()).await?;
            let files = client::fetch(&mut c, &a.id, a.name.as_deref(), a.output.as_deref(), std::path::Path::new(".")).await?;
            for f in files {
                writeln!(stdout, "{}", f.display())?;
            }
            Ok(ExitCode::SUCCESS)
        }
        FarmCommand::Workers(conn) => {
            let mut c = client::connect(&conn.address()).await?;
            client::print_workers(&mut c, &mut stdout).await?;
            Ok(ExitCode::SUCCESS)
        }
        FarmCommand::Cluster(a) => cluster::run(a, log_json).await,
    }
}

/// After `--wait`: report, and download the images (to `-o`, or by name into the current folder;
/// a job of several frames into `-o`'s folder, numbered).
async fn finish_wait(c: &mut client::Client, info: &reyes_proto::v1::JobInfo, output: Option<&std::path::Path>) -> Result<ExitCode> {
    if info.state != reyes_proto::v1::JobState::Done as i32 {
        eprintln!("job {} {}: {}", info.id, client::state_name(info.state), info.error);
        return Ok(ExitCode::FAILURE);
    }
    // Several frames: every image, named as `reyes render -o` names them (out.0001.png, …),
    // into -o's folder; one frame: the image into -o itself.
    let (file, dir) = match output {
        Some(o) if info.frames > 1 => (None, o.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(std::path::Path::new("."))),
        _ => (output, std::path::Path::new(".")),
    };
    let files =
        client::fetch(c, &info.id, None, file, dir).await.with_context(|| format!("fetching {}'s images (they stay on the master: `reyes fetch {} -o FILE`)", info.id, info.id))?;
    for f in files {
        eprintln!("wrote {}", f.display());
    }
    Ok(ExitCode::SUCCESS)
}

/// A per-run value for the cluster's private token (not secret against local users who can read
/// the process environment; it only keeps stray clients out of a loopback cluster).
fn cluster_nonce() -> u128 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_nanos()).unwrap_or(0)
}

#[cfg(test)]
mod tests {
    #[test]
    fn cache_sizes_take_binary_suffixes() {
        assert_eq!(super::parse_bytes("1234"), Ok(1234));
        assert_eq!(super::parse_bytes("64K"), Ok(64 << 10));
        assert_eq!(super::parse_bytes("8g"), Ok(8 << 30));
        assert!(super::parse_bytes("12Q").is_err());
        assert!(super::parse_bytes("lots").is_err());
    }
}
