//! The client side of the farm: submit (with upload and progress), jobs, watch, cancel, fetch,
//! workers.

use super::scan;
use anyhow::{Context, Result, bail};
use reyes_proto::v1 as pb;
use reyes_worker::connect::{MasterAddress, TokenInterceptor};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Duration;
use tonic::service::interceptor::InterceptedService;
use tonic::transport::Channel;

/// A Client-service stub with the token attached.
pub type Client = pb::client_client::ClientClient<InterceptedService<Channel, TokenInterceptor>>;

/// Unary calls time out after this long (the master answers them from memory).
const UNARY_DEADLINE: Duration = Duration::from_secs(30);

/// Connects to the master's Client service.
pub async fn connect(addr: &MasterAddress) -> Result<Client> {
    let ch = reyes_worker::connect::connect(addr).await?;
    let max = reyes_proto::MAX_MESSAGE_BYTES;
    Ok(pb::client_client::ClientClient::with_interceptor(ch, TokenInterceptor::new(addr.token.as_deref())?).max_decoding_message_size(max).max_encoding_message_size(max))
}

fn unary<T>(msg: T) -> tonic::Request<T> {
    let mut r = tonic::Request::new(msg);
    r.set_timeout(UNARY_DEADLINE);
    r
}

/// A gRPC status as a user-facing error (the message already carries file:line:col for scenes).
pub fn status_error(s: tonic::Status) -> anyhow::Error {
    match code_name(s.code()) {
        // The command's own "reyes: error:" already says it is an error.
        None => anyhow::anyhow!("{}", s.message()),
        Some(code) => anyhow::anyhow!("{code}: {}", s.message()),
    }
}

/// What the status code adds to its message, for the codes where it adds something.
fn code_name(c: tonic::Code) -> Option<&'static str> {
    Some(match c {
        tonic::Code::InvalidArgument => "invalid argument",
        tonic::Code::NotFound => "not found",
        tonic::Code::Unauthenticated => "unauthenticated",
        // Too large, too many uploads at once, a quota, or a full disk: the message says which.
        tonic::Code::ResourceExhausted => "resource exhausted",
        tonic::Code::FailedPrecondition => "failed precondition",
        tonic::Code::Unavailable => "master unavailable",
        tonic::Code::DeadlineExceeded => "deadline exceeded",
        tonic::Code::Internal => "master error",
        _ => return None,
    })
}

/// Options of a submission.
#[derive(Clone, Debug, Default)]
pub struct SubmitOptions {
    /// Job name.
    pub name: Option<String>,
    /// Priority.
    pub priority: i32,
    /// First display's file name override.
    pub output: Option<PathBuf>,
    /// Bucket size override.
    pub bucket_size: Option<u32>,
    /// Frames to render (`1-100`, `1,3,5-9`); `None`: all.
    pub frames: Option<String>,
    /// Worker tags the job needs.
    pub requires: Vec<String>,
    /// Jobs it runs after.
    pub after: Vec<String>,
}

/// Uploads `scene` and every file it references; returns the job.
pub async fn submit(c: &mut Client, scene: &Path, opts: &SubmitOptions) -> Result<pb::JobRef> {
    let (files, outside) = scan::referenced_files(scene).with_context(|| format!("reading {}", scene.display()))?;
    for problem in outside {
        tracing::warn!("not uploaded: {problem}");
    }
    let root = scene.parent().map(Path::to_path_buf).unwrap_or_default();
    let scene_name = files.first().map(|f| f.to_string_lossy().into_owned()).unwrap_or_default();
    let output = opts.output.as_ref().and_then(|o| o.file_name()).map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let spec = pb::JobSpec {
        name: opts.name.clone().unwrap_or_default(),
        scene: scene_name,
        priority: opts.priority,
        output,
        bucket_size: opts.bucket_size.unwrap_or(0),
        frames: opts.frames.clone().unwrap_or_default(),
        requires: opts.requires.clone(),
        after: opts.after.clone(),
    };
    // Files are read and chunked lazily by a task feeding a bounded channel, so a large upload
    // never sits in memory whole.
    let (tx, rx) = tokio::sync::mpsc::channel::<pb::SubmitChunk>(8);
    let reader = tokio::spawn(async move {
        if tx.send(pb::SubmitChunk { spec: Some(spec), path: String::new(), data: Default::default() }).await.is_err() {
            return Ok(());
        }
        for rel in files {
            let data = tokio::fs::read(root.join(&rel)).await.with_context(|| format!("reading {}", root.join(&rel).display()))?;
            let data = bytes::Bytes::from(data);
            let path = rel.to_string_lossy().replace('\\', "/");
            let mut off = 0;
            loop {
                let end = (off + reyes_proto::BATCH_BYTES).min(data.len());
                if tx.send(pb::SubmitChunk { spec: None, path: path.clone(), data: data.slice(off..end) }).await.is_err() {
                    return Ok(());
                }
                off = end;
                if off >= data.len() {
                    break;
                }
            }
        }
        anyhow::Ok(())
    });
    let r = c.submit_job(tokio_stream::wrappers::ReceiverStream::new(rx)).await;
    reader.await??;
    Ok(r.map_err(status_error)?.into_inner())
}

/// The state name of a job.
pub fn state_name(s: i32) -> &'static str {
    reyes_proto::job_state_name(s)
}

fn is_terminal(s: i32) -> bool {
    matches!(pb::JobState::try_from(s), Ok(pb::JobState::Done | pb::JobState::Failed | pb::JobState::Cancelled))
}

/// How long `wait` and `watch` keep trying to reach a master that went away: a restarted master
/// keeps its jobs (and restarts a running frame), so a follower should ride out the restart.
const RECONNECT_FOR: Duration = Duration::from_secs(120);
/// The first pause before trying again; it doubles up to `RECONNECT_MAX_PAUSE`.
const RECONNECT_FIRST_PAUSE: Duration = Duration::from_millis(200);
const RECONNECT_MAX_PAUSE: Duration = Duration::from_secs(5);

/// Errors of a transport that went away (a master restarting or unreachable), worth retrying.
fn is_transient(s: &tonic::Status) -> bool {
    matches!(s.code(), tonic::Code::Unavailable | tonic::Code::Unknown | tonic::Code::Cancelled)
}

/// Follows a job's events until it ends, handing each to `on_event`, and returns its final
/// state. When the master goes away (stream broken, or ended before the job did) it reconnects
/// with backoff for up to `RECONNECT_FOR` since the last event; other errors end the wait.
async fn follow(c: &mut Client, id: &str, mut on_event: impl FnMut(&pb::job_event::Event) -> Result<()>) -> Result<pb::JobInfo> {
    let mut lost_since: Option<std::time::Instant> = None;
    let mut pause = RECONNECT_FIRST_PAUSE;
    loop {
        let lost = match c.watch_job(pb::WatchJobRequest { id: id.into(), with_pixels: false }).await {
            Ok(r) => {
                let mut events = r.into_inner();
                loop {
                    match events.message().await {
                        Ok(Some(ev)) => {
                            if lost_since.take().is_some() {
                                eprintln!("reconnected to the master; following {id}");
                            }
                            pause = RECONNECT_FIRST_PAUSE;
                            let Some(ev) = ev.event else { continue };
                            on_event(&ev)?;
                            if let pb::job_event::Event::State(info) = ev
                                && is_terminal(info.state)
                            {
                                return Ok(info);
                            }
                        }
                        // The master ended the stream before the job ended: it is shutting down.
                        Ok(None) => break tonic::Status::unavailable("the master closed the stream"),
                        Err(s) => break s,
                    }
                }
            }
            Err(s) => s,
        };
        if !is_transient(&lost) {
            return Err(status_error(lost));
        }
        let since = *lost_since.get_or_insert_with(|| {
            eprintln!("lost the master ({}); retrying for up to {} s", lost.message(), RECONNECT_FOR.as_secs());
            std::time::Instant::now()
        });
        if since.elapsed() >= RECONNECT_FOR {
            bail!("lost the master while following {id}: no answer for {} s ({})", RECONNECT_FOR.as_secs(), lost.message());
        }
        tokio::time::sleep(pause).await;
        pause = (pause * 2).min(RECONNECT_MAX_PAUSE);
    }
}

/// How `wait` shows progress.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Show {
    /// Nothing.
    Off,
    /// A bar on a terminal; off a terminal, a line per state change and per tenth of a frame.
    Auto,
    /// The same lines as JSON objects (`--log-format json`), terminal or not.
    Json,
}

/// Follows a job until it ends. On a terminal (`Show::Auto`): a progress bar (buckets
/// done/total, rate, ETA), drawn once the frame is cut into buckets; off a terminal (a log, a
/// CI job): a line on stderr per state change and per tenth of each frame's buckets, as JSON
/// objects with `Show::Json`. New warnings and errors of the job are printed as they come.
pub async fn wait(c: &mut Client, id: &str, how: Show) -> Result<pb::JobInfo> {
    use std::io::IsTerminal;
    let show = how != Show::Off;
    let on_terminal = how == Show::Auto && std::io::stderr().is_terminal();
    let json = how == Show::Json;
    // Hidden until the frame has buckets: a bar full at 0/0 says nothing.
    let pb_bar = indicatif::ProgressBar::with_draw_target(None, indicatif::ProgressDrawTarget::hidden());
    pb_bar.set_style(crate::bucket_bar_style("{spinner} {msg} [{bar:40}] {pos}/{len} buckets  {rate}  eta {eta}").progress_chars("=> "));
    let mut lines = ProgressLines::default();
    // Frames of a range may render side by side: the bar follows the earliest unfinished one.
    let mut frames: std::collections::BTreeMap<u32, (u32, u32)> = std::collections::BTreeMap::new();
    let info = follow(c, id, |ev| {
        match ev {
            pb::job_event::Event::State(info) => {
                let frame = (info.frames_done + 1).min(info.frames);
                pb_bar.set_message(format!("{} {} frame {}/{}", info.id, state_name(info.state), frame, info.frames));
                if info.buckets_total > 0 {
                    if on_terminal && pb_bar.is_hidden() {
                        pb_bar.set_draw_target(indicatif::ProgressDrawTarget::stderr());
                    }
                    pb_bar.set_length(info.buckets_total as u64);
                    pb_bar.set_position(info.buckets_done as u64);
                }
                if show
                    && !on_terminal
                    && let Some(line) = lines.state(info, json)
                {
                    eprintln!("{line}");
                }
            }
            pb::job_event::Event::Progress(p) => {
                if p.buckets_total > 0 && on_terminal && pb_bar.is_hidden() {
                    pb_bar.set_draw_target(indicatif::ProgressDrawTarget::stderr());
                }
                frames.insert(p.frame, (p.buckets_done, p.buckets_total));
                let shown = frames.values().find(|(done, total)| done < total).or_else(|| frames.get(&p.frame)).copied().unwrap_or((p.buckets_done, p.buckets_total));
                pb_bar.set_length(u64::from(shown.1));
                pb_bar.set_position(u64::from(shown.0));
                if show
                    && !on_terminal
                    && let Some(line) = lines.progress(id, p, json)
                {
                    eprintln!("{line}");
                }
            }
            pb::job_event::Event::Log(l) => {
                if show && l.level != pb::LogLevel::Info as i32 {
                    let line = log_line(l, json);
                    if on_terminal { pb_bar.println(line) } else { eprintln!("{line}") }
                }
            }
            pb::job_event::Event::Bucket(_) => {}
        }
        Ok(())
    })
    .await;
    pb_bar.finish_and_clear();
    info
}

/// Progress as log lines: one per state (or frame) change and per tenth of a frame's buckets.
#[derive(Debug, Default)]
struct ProgressLines {
    /// The state and frame last told.
    told: Option<(i32, u32)>,
    /// How many tenths of each frame were told (frames of a range may render side by side,
    /// their progress interleaved).
    tenths: std::collections::BTreeMap<u32, u32>,
}

impl ProgressLines {
    fn state(&mut self, info: &pb::JobInfo, json: bool) -> Option<String> {
        let now = (info.state, info.frames_done);
        if self.told == Some(now) {
            return None;
        }
        self.told = Some(now);
        let frame = (info.frames_done + 1).min(info.frames);
        if json {
            let mut v = serde_json::json!({ "job": info.id, "event": "state", "state": state_name(info.state), "frame": frame, "frames": info.frames });
            if !info.waiting.is_empty() {
                v["waiting"] = info.waiting.clone().into();
            }
            if !info.error.is_empty() {
                v["error"] = info.error.clone().into();
            }
            return Some(v.to_string());
        }
        let why = if !info.waiting.is_empty() {
            format!(": {}", info.waiting)
        } else if !info.error.is_empty() {
            format!(": {}", info.error)
        } else {
            String::new()
        };
        Some(format!("{}: {} (frame {frame}/{}){why}", info.id, state_name(info.state), info.frames))
    }

    fn progress(&mut self, id: &str, p: &pb::Progress, json: bool) -> Option<String> {
        if p.buckets_total == 0 {
            return None;
        }
        let tenths = (u64::from(p.buckets_done) * 10 / u64::from(p.buckets_total)) as u32;
        let told = self.tenths.entry(p.frame).or_insert(0);
        if tenths <= *told {
            return None;
        }
        *told = tenths;
        if json {
            let mut v = serde_json::json!({ "job": id, "event": "progress", "percent": tenths * 10, "frame": p.frame, "buckets_done": p.buckets_done, "buckets_total": p.buckets_total, "rate": p.rate });
            if p.eta_ms > 0 && p.buckets_done < p.buckets_total {
                v["eta_s"] = (p.eta_ms as f64 / 1000.0).into();
            }
            return Some(v.to_string());
        }
        // No ETA until the rate is measured (a few buckets in).
        let eta = if p.buckets_done < p.buckets_total && p.eta_ms > 0 { format!(", eta {:.0} s", p.eta_ms as f64 / 1000.0) } else { String::new() };
        Some(format!("{id}: {}% ({}/{} buckets, {:.1}/s{eta})", tenths * 10, p.buckets_done, p.buckets_total, p.rate))
    }
}

/// Where an output named `name` (relative to the job's output folder: `maps/glow.ptc`) goes
/// under the folder fetched into: the same relative path, so that outputs of one name in two
/// folders stay apart and a later `reyes render` of the scene finds its baked files where the
/// farm's frames found them. A name that would leave the folder (`..`, a root, a drive) is refused.
fn output_path(name: &str) -> Result<PathBuf> {
    let mut path = PathBuf::new();
    for c in Path::new(name).components() {
        match c {
            std::path::Component::Normal(part) => path.push(part),
            std::path::Component::CurDir => {}
            _ => bail!("the master sent an output named {name:?}, which leaves the folder fetched into"),
        }
    }
    anyhow::ensure!(!path.as_os_str().is_empty(), "the master sent a nameless file");
    Ok(path)
}

/// Downloads a finished job's outputs: all into `dir`, or only the first (or `name`) into `file`.
pub async fn fetch(c: &mut Client, id: &str, name: Option<&str>, file: Option<&Path>, dir: &Path) -> Result<Vec<PathBuf>> {
    let mut stream = c.fetch_image(pb::FetchImageRequest { id: id.into(), name: name.unwrap_or_default().into() }).await.map_err(status_error)?.into_inner();
    let mut written: Vec<PathBuf> = Vec::new();
    let mut current: Option<(String, std::fs::File)> = None;
    while let Some(chunk) = stream.message().await.map_err(status_error)? {
        if current.as_ref().is_none_or(|(n, _)| *n != chunk.name) {
            if file.is_some() && !written.is_empty() {
                break; // only one file asked for
            }
            let path = match file {
                Some(f) => f.to_path_buf(),
                None => {
                    let path = dir.join(output_path(&chunk.name)?);
                    if let Some(parent) = path.parent() {
                        std::fs::create_dir_all(parent).with_context(|| format!("creating {}", parent.display()))?;
                    }
                    path
                }
            };
            let f = std::fs::File::create(&path).with_context(|| format!("creating {}", path.display()))?;
            written.push(path);
            current = Some((chunk.name.clone(), f));
        }
        if let Some((_, f)) = current.as_mut() {
            f.write_all(&chunk.data)?;
        }
    }
    Ok(written)
}

/// A job's buckets for the listings: done/total of the frame being rendered while it runs, and
/// afterwards the buckets rendered in all its frames (there is no current frame then).
fn bucket_progress(j: &pb::JobInfo) -> String {
    if j.state == pb::JobState::Running as i32 {
        return format!("{}/{}", j.buckets_done, j.buckets_total);
    }
    let rendered: u64 = j.stats.as_ref().map_or(0, |s| s.buckets_per_worker.iter().map(|w| w.buckets).sum());
    if rendered == 0 { "-".to_string() } else { rendered.to_string() }
}

/// One line per job.
pub async fn print_jobs(c: &mut Client, out: &mut impl Write) -> Result<()> {
    let jobs = c.list_jobs(unary(pb::ListJobsRequest {})).await.map_err(status_error)?.into_inner().jobs;
    writeln!(out, "{:<10} {:<10} {:>4} {:>7} {:>11}  NAME", "ID", "STATE", "PRIO", "FRAMES", "BUCKETS")?;
    for j in jobs {
        writeln!(out, "{:<10} {:<10} {:>4} {:>7} {:>11}  {}", j.id, state_name(j.state), j.priority, format!("{}/{}", j.frames_done, j.frames), bucket_progress(&j), j.name)?;
    }
    Ok(())
}

/// A job in detail, with its statistics.
pub fn print_job(info: &pb::JobInfo, out: &mut impl Write) -> Result<()> {
    writeln!(out, "job {}  {}  ({})", info.id, state_name(info.state), info.name)?;
    let buckets = if info.state == pb::JobState::Running as i32 { format!("{} (current frame)", bucket_progress(info)) } else { format!("{} (all frames)", bucket_progress(info)) };
    writeln!(out, "  priority {}  frames {}/{}  buckets {buckets}", info.priority, info.frames_done, info.frames)?;
    if !info.error.is_empty() {
        writeln!(out, "  error: {}", info.error)?;
    }
    if !info.waiting.is_empty() {
        writeln!(out, "  {}", info.waiting)?;
    }
    if !info.requires.is_empty() {
        writeln!(out, "  requires tags {}", info.requires.join(","))?;
    }
    if !info.after.is_empty() {
        writeln!(out, "  after {}", info.after.join(", "))?;
    }
    if info.frame_states.len() > 1 || info.frame_states.first().is_some_and(|f| f.number != 1) {
        for f in &info.frame_states {
            let buckets = if f.buckets_total > 0 { format!("  {}/{} buckets", f.buckets_done, f.buckets_total) } else { String::new() };
            let outputs = if f.outputs.is_empty() { String::new() } else { format!("  {}", f.outputs.join(", ")) };
            writeln!(out, "  frame {} {}{buckets}{outputs}", f.number, state_name(f.state))?;
        }
    }
    for w in &info.warnings {
        writeln!(out, "  {w}")?;
    }
    if info.log_lines > 0 {
        writeln!(out, "  log: {} lines (`reyes logs {}`)", info.log_lines, info.id)?;
    }
    if !info.outputs.is_empty() {
        writeln!(out, "  outputs: {}", info.outputs.join(", "))?;
    }
    writeln!(out, "  disk {} ({} bytes)", human_bytes(info.disk_bytes), info.disk_bytes)?;
    if let Some(s) = &info.stats {
        writeln!(out, "  primitives sent {} ({} bytes)", s.prims_sent, s.prims_bytes)?;
        writeln!(
            out,
            "  junk: {} primitives, {} grids ({} micropolygons), {} bytes; committed {}, discarded {}",
            s.junk_prims, s.junk_grids, s.junk_micropolygons, s.junk_bytes, s.junk_committed, s.junk_discarded
        )?;
        writeln!(
            out,
            "  buckets re-issued {}  fenced messages {}  started early {}  junk forwarded early {}  stolen {}  shared {} (bands leased {}, joined on workers {})",
            s.buckets_reissued, s.fenced, s.early_leases, s.forwarded_early, s.buckets_stolen, s.buckets_shared, s.band_leases, s.buckets_joined_on_workers
        )?;
        if s.buckets_restored > 0 || s.bands_restored > 0 {
            writeln!(out, "  buckets restored {}  bands restored {} (from the journal, after a master restart)", s.buckets_restored, s.bands_restored)?;
        }
        writeln!(out, "  master cpu {} ms  wall {} ms  worker render {} ms  micropolygons {}", s.master_cpu_ms, s.wall_ms, s.render_ms, s.micropolygons)?;
        writeln!(out, "  worker peak rss {} MiB", s.worker_peak_rss_bytes / (1 << 20))?;
        for w in &s.buckets_per_worker {
            writeln!(out, "  worker {}: {} buckets", w.worker, w.buckets)?;
        }
        let (files, bytes) = s.files_per_worker.iter().fold((0, 0), |(f, b), w| (f + w.files, b + w.bytes));
        writeln!(out, "  files sent {files} ({bytes} bytes)")?;
        for w in &s.files_per_worker {
            writeln!(out, "  files to {}: {} ({} bytes)", w.worker, w.files, w.bytes)?;
        }
    }
    Ok(())
}

/// Gets a job.
pub async fn get_job(c: &mut Client, id: &str) -> Result<pb::JobInfo> {
    Ok(c.get_job(unary(pb::JobId { id: id.into() })).await.map_err(status_error)?.into_inner())
}

/// Deletes a job (`cancel`: cancel it first when it is still queued or running).
pub async fn delete(c: &mut Client, id: &str, cancel: bool) -> Result<pb::DeleteJobReply> {
    Ok(c.delete_job(unary(pb::DeleteJobRequest { id: id.into(), cancel })).await.map_err(status_error)?.into_inner())
}

/// Bytes for people: `512 B`, `3.4 MiB`.
pub fn human_bytes(n: u64) -> String {
    const UNITS: [&str; 4] = ["KiB", "MiB", "GiB", "TiB"];
    if n < 1024 {
        return format!("{n} B");
    }
    let mut v = n as f64 / 1024.0;
    let mut unit = 0;
    while v >= 1024.0 && unit + 1 < UNITS.len() {
        v /= 1024.0;
        unit += 1;
    }
    format!("{v:.1} {}", UNITS[unit])
}

/// Cancels a job.
pub async fn cancel(c: &mut Client, id: &str) -> Result<pb::JobInfo> {
    Ok(c.cancel_job(unary(pb::JobId { id: id.into() })).await.map_err(status_error)?.into_inner())
}

/// Follows a job, one line per event.
///
/// One line per state change, and progress at most once a second (and when a frame's last
/// bucket is in), not a line per bucket.
pub async fn watch(c: &mut Client, id: &str, out: &mut impl Write) -> Result<pb::JobInfo> {
    let mut last_progress: Option<std::time::Instant> = None;
    follow(c, id, |ev| {
        match ev {
            pb::job_event::Event::State(info) => writeln!(out, "state {} frames {}/{}", state_name(info.state), info.frames_done, info.frames)?,
            pb::job_event::Event::Bucket(_) => return Ok(()),
            pb::job_event::Event::Log(l) => writeln!(out, "log {}", log_line(l, false))?,
            pb::job_event::Event::Progress(p) => {
                let frame_done = p.buckets_total > 0 && p.buckets_done >= p.buckets_total;
                if !frame_done && last_progress.is_some_and(|t| t.elapsed() < std::time::Duration::from_secs(1)) {
                    return Ok(());
                }
                last_progress = Some(std::time::Instant::now());
                writeln!(out, "progress frame {} {}/{} {:.1}/s eta {:.1}s", p.frame, p.buckets_done, p.buckets_total, p.rate, p.eta_ms as f64 / 1000.0)?
            }
        }
        Ok(out.flush()?)
    })
    .await
}

/// A job log line as text (`time level: text`) or a JSON object.
fn log_line(l: &pb::JobLogLine, json: bool) -> String {
    let level = match pb::LogLevel::try_from(l.level) {
        Ok(pb::LogLevel::Warning) => "warning",
        Ok(pb::LogLevel::Error) => "error",
        _ => "info",
    };
    if json {
        return serde_json::json!({ "job": l.job_id, "event": "log", "seq": l.seq, "time_ms": l.time_ms, "level": level, "text": l.text }).to_string();
    }
    let secs = l.time_ms / 1000;
    let (h, m, s) = ((secs / 3600) % 24, (secs / 60) % 60, secs % 60);
    format!("{h:02}:{m:02}:{s:02}.{:03} {} {level}: {}", l.time_ms % 1000, l.job_id, l.text)
}

/// Prints a job's log; with `follow`, new lines until the job ends (riding out a master
/// restart as `watch` does).
pub async fn logs(c: &mut Client, id: &str, follow: bool, json: bool, out: &mut impl Write) -> Result<()> {
    let mut last = 0;
    let mut lost_since: Option<std::time::Instant> = None;
    let mut pause = RECONNECT_FIRST_PAUSE;
    loop {
        let lost = match c.job_logs(pb::JobLogsRequest { id: id.into(), follow }).await {
            Ok(r) => {
                let mut lines = r.into_inner();
                loop {
                    match lines.message().await {
                        Ok(Some(l)) => {
                            lost_since = None;
                            pause = RECONNECT_FIRST_PAUSE;
                            // After a reconnection the master sends the log again from its start.
                            if l.seq > last {
                                last = l.seq;
                                writeln!(out, "{}", log_line(&l, json))?;
                                out.flush()?;
                            }
                        }
                        Ok(None) => break None,
                        Err(s) => break Some(s),
                    }
                }
            }
            Err(s) => Some(s),
        };
        let Some(lost) = lost else {
            // The stream ended: the whole log was sent, or the followed job ended. A master
            // shutting down also ends it, so a follower asks whether the job did end.
            if !follow || get_job(c, id).await.is_ok_and(|j| is_terminal(j.state)) {
                return Ok(());
            }
            tokio::time::sleep(pause).await;
            continue;
        };
        if !follow || !is_transient(&lost) {
            return Err(status_error(lost));
        }
        let since = *lost_since.get_or_insert_with(std::time::Instant::now);
        if since.elapsed() >= RECONNECT_FOR {
            bail!("lost the master while following {id}'s log: no answer for {} s ({})", RECONNECT_FOR.as_secs(), lost.message());
        }
        tokio::time::sleep(pause).await;
        pause = (pause * 2).min(RECONNECT_MAX_PAUSE);
    }
}

/// One line per worker.
pub async fn print_workers(c: &mut Client, out: &mut impl Write) -> Result<()> {
    let ws = c.list_workers(unary(pb::ListWorkersRequest {})).await.map_err(status_error)?.into_inner().workers;
    writeln!(out, "{:<4} {:<20} {:>5} {:>5} {:>6} {:>8} {:>8}  {:<16} ADDRESS", "ID", "NAME", "CORES", "SLOTS", "LEASES", "BUCKETS", "PEAK_MB", "TAGS")?;
    for w in ws {
        let blocked = if w.blocklisted_jobs.is_empty() { String::new() } else { format!("  blocklisted for {}", w.blocklisted_jobs.join(", ")) };
        let tags = if w.tags.is_empty() { "-".to_string() } else { w.tags.join(",") };
        writeln!(
            out,
            "{:<4} {:<20} {:>5} {:>5} {:>6} {:>8} {:>8}  {tags:<16} {}{blocked}",
            w.id,
            w.name,
            w.cores,
            w.slots,
            w.leases,
            w.buckets_done,
            w.peak_rss_bytes >> 20,
            w.address
        )?;
    }
    Ok(())
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests: a failed unwrap is a failed test
mod progress_tests {
    use super::*;

    #[test]
    fn fetched_outputs_keep_their_folders_inside_the_folder_fetched_into() {
        assert_eq!(output_path("maps/glow.ptc").unwrap(), Path::new("maps").join("glow.ptc"));
        assert_eq!(output_path("./teapot.png").unwrap(), Path::new("teapot.png"));
        for bad in ["../up.ptc", "maps/../../up.ptc", "/etc/passwd", "", "."] {
            assert!(output_path(bad).is_err(), "{bad:?} accepted");
        }
    }

    #[test]
    fn progress_off_a_terminal_is_a_line_per_tenth_of_each_frame() {
        let mut l = ProgressLines::default();
        let p = |frame, done| pb::Progress { frame, buckets_done: done, buckets_total: 100, rate: 2.0, eta_ms: 5000 };
        let told: Vec<String> = (0..=100).filter_map(|d| l.progress("job-1", &p(0, d), false)).collect();
        assert_eq!(told.len(), 10, "{told:?}");
        assert_eq!(told[0], "job-1: 10% (10/100 buckets, 2.0/s, eta 5 s)");
        assert_eq!(told[9], "job-1: 100% (100/100 buckets, 2.0/s)");
        assert!(l.progress("job-1", &p(0, 100), false).is_none(), "told once");
        assert!(l.progress("job-1", &p(1, 15), false).is_some_and(|s| s.contains("10%")), "a new frame starts again");
        // Frames side by side: each frame's tenths are told once, however their progress interleaves.
        assert!(l.progress("job-1", &p(2, 25), false).is_some_and(|s| s.contains("20%")));
        assert!(l.progress("job-1", &p(1, 19), false).is_none(), "frame 1 told its 10% already");
        assert!(l.progress("job-1", &p(0, 100), false).is_none(), "frame 0 is not told again");
        let info = pb::JobInfo { id: "job-1".into(), state: pb::JobState::Running as i32, frames: 2, ..Default::default() };
        assert_eq!(l.state(&info, false).as_deref(), Some("job-1: running (frame 1/2)"));
        assert!(l.state(&info, false).is_none(), "the same state is told once");
    }

    #[test]
    fn progress_as_json_is_one_object_per_tenth_with_no_eta_before_the_rate_is_known() {
        let mut l = ProgressLines::default();
        let p = |done, eta_ms| pb::Progress { frame: 0, buckets_done: done, buckets_total: 20, rate: 4.0, eta_ms };
        assert!(l.progress("job-2", &p(0, 0), true).is_none());
        let first: serde_json::Value = serde_json::from_str(&l.progress("job-2", &p(2, 0), true).unwrap()).unwrap();
        assert_eq!(first["percent"], 10);
        assert_eq!(first["event"], "progress");
        assert!(first.get("eta_s").is_none(), "no ETA while the rate is unmeasured: {first}");
        let later: serde_json::Value = serde_json::from_str(&l.progress("job-2", &p(10, 2500), true).unwrap()).unwrap();
        assert_eq!(later["percent"], 50);
        assert_eq!(later["eta_s"], 2.5);
        let text = l.progress("job-2", &p(12, 0), false).unwrap();
        assert!(!text.contains("eta"), "{text}");
        let info = pb::JobInfo { id: "job-2".into(), state: pb::JobState::Queued as i32, frames: 1, waiting: "waiting for job-1 to finish".into(), ..Default::default() };
        let st: serde_json::Value = serde_json::from_str(&l.state(&info, true).unwrap()).unwrap();
        assert_eq!(st["state"], "queued");
        assert_eq!(st["waiting"], "waiting for job-1 to finish");
    }
}
