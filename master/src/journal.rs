//! The running frame's journal (`<data-dir>/journal/`, one append-only log per active frame):
//! the junk each settled bucket committed, the pixels of each finished bucket and of each
//! finished band of a shared bucket not yet joined, so that a restarted master resumes a frame
//! where the last run left it and re-issues only the unfinished buckets and bands.
//!
//! The manager records events in the order the scheduler applies them ([`Journal::settled`],
//! [`Journal::band`], [`Journal::done`]); a writer thread appends them in batches and syncs the logs at most once
//! a second, so the manager's lock never waits for a disk sync. Every record carries its length
//! and a CRC-32 of its payload, and reading stops at the first record that is cut short or
//! does not check: what survives a crash is always a prefix of the events, a state the
//! scheduler really was in, which [`Scheduler::resume`](reyes_sched::Scheduler::resume)
//! accepts. Losing the last batch only costs rendering its buckets again. A frame's log goes
//! once its images are written, and a job's when it is cancelled, fails or is deleted. A frame
//! whose shaders bake files is not resumed: the points its finished buckets baked are not
//! journaled, so it renders again from its start ([`resume_frame`]).
//!
//! It also keeps, in `<job>.job.log`, the job log lines added since the job's record was last
//! stored (the record, log included, is stored on state changes only), so that a restart loses
//! none of them.
//!
//! Why logs and not a B-tree store: the records are large blobs written once and read only
//! after a crash. Kept in redb (sessions 16–17), the copies into tree pages and their page
//! faults took half of the master's CPU on the seed set-up (perf, docs/scaling.md); an append
//! is one write of bytes the master already holds.

use crate::error::MasterError;
use crate::item::Item;
use bytes::Bytes;
use reyes_core::output::EncodedRegion;
use reyes_core::render::FrameSetup;
use reyes_core::render::frame::FrameAssembly;
use reyes_proto::v1 as pb;
use reyes_sched::{BucketId, Part, Scheduler};
use std::collections::{HashMap, HashSet};
use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::{Mutex, mpsc};

/// A log starts with this, then the grid: buckets across and down (u32 little-endian each).
/// (RFJ3: junk items carry the rows they reach. Band records came later under the same magic:
/// an older master stops reading at one, as at any unknown record, and renders the rest again.)
const MAGIC: &[u8; 4] = b"RFJ3";
const HEADER_LEN: usize = 12;
/// Record kinds.
const SETTLED: u8 = 1;
const DONE: u8 = 2;
/// A finished band of a shared bucket: its part (index, count: a byte each), then its pixels as
/// the worker encoded them. The bucket's DONE record, once joined, supersedes it.
const BAND: u8 = 4;
const BAND_HEAD: usize = 2;
/// A job log line (in the job's `.job.log`, whose records carry the line's number in place of
/// a bucket's column and row: low and high 32 bits).
const LOG_LINE: u8 = 3;
/// A record: kind, column, row, payload length, payload CRC-32 (u32 little-endian), then the
/// payload.
const RECORD_HEAD: usize = 17;

/// One frame's journaled state, as a restarted master finds it.
#[derive(Debug, Default)]
pub struct FrameRecord {
    /// Settled buckets with the junk they committed (destination, encoded work item).
    pub settled: Vec<(BucketId, Vec<(BucketId, Item)>)>,
    /// Finished buckets with their encoded pixels.
    pub done: Vec<(BucketId, Bytes)>,
    /// Finished bands of shared buckets not done, with their encoded pixels.
    pub bands: Vec<(BucketId, Part, Bytes)>,
}

enum Op {
    Frame {
        job: String,
        frame: u32,
        nx: u32,
        ny: u32,
    },
    Settled {
        job: String,
        frame: u32,
        bucket: BucketId,
        junk: Vec<(BucketId, Item)>,
    },
    Done {
        job: String,
        frame: u32,
        bucket: BucketId,
        pixels: Bytes,
    },
    Band {
        job: String,
        frame: u32,
        bucket: BucketId,
        part: Part,
        pixels: Bytes,
    },
    ForgetJob {
        job: String,
    },
    ForgetFrame {
        job: String,
        frame: u32,
    },
    Log {
        job: String,
        seq: u64,
        line: Vec<u8>,
    },
    /// Lines up to `upto` are in the job's stored record.
    ForgetLog {
        job: String,
        upto: u64,
    },
    /// Answered once every earlier event is on disk.
    Barrier(mpsc::Sender<()>),
}

/// The journal (see the module docs).
pub struct Journal {
    dir: PathBuf,
    /// To the writer thread; taken on drop so the thread ends.
    ops: Mutex<Option<mpsc::Sender<Op>>>,
    /// The writer thread, joined on drop, so everything sent is written before the journal
    /// is gone (a test or an embedding may open the folder again at once).
    writer: Mutex<Option<std::thread::JoinHandle<()>>>,
}

impl Drop for Journal {
    fn drop(&mut self) {
        drop(self.ops.lock().unwrap_or_else(|e| e.into_inner()).take());
        if let Some(w) = self.writer.lock().unwrap_or_else(|e| e.into_inner()).take() {
            let _ = w.join();
        }
    }
}

impl std::fmt::Debug for Journal {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Journal").field("dir", &self.dir).finish_non_exhaustive()
    }
}

/// A junk item's head: `i, j, length` (u32 little-endian each) and the rows it reaches (`top,
/// bottom`, f32 little-endian each; NaN for any row).
const JUNK_HEAD: usize = 20;

/// Junk items as their heads, then the bytes: the items are already encoded work items, so a
/// serde layer would only copy them byte by byte.
fn junk_parts(junk: &[(BucketId, Item)]) -> impl Iterator<Item = ([u8; JUNK_HEAD], &Bytes)> {
    junk.iter().map(|(dest, item)| {
        let mut head = [0u8; JUNK_HEAD];
        let (top, bottom) = item.reach.unwrap_or((f32::NAN, f32::NAN));
        head[..4].copy_from_slice(&dest.i.to_le_bytes());
        head[4..8].copy_from_slice(&dest.j.to_le_bytes());
        head[8..12].copy_from_slice(&(item.bytes.len() as u32).to_le_bytes());
        head[12..16].copy_from_slice(&top.to_le_bytes());
        head[16..].copy_from_slice(&bottom.to_le_bytes());
        (head, &item.bytes)
    })
}

#[cfg(test)]
fn encode_junk(junk: &[(BucketId, Item)]) -> Vec<u8> {
    let mut out = Vec::new();
    for (head, item) in junk_parts(junk) {
        out.extend_from_slice(&head);
        out.extend_from_slice(item);
    }
    out
}

/// The inverse of the junk encoding; `None` when the record is cut short.
fn decode_junk(data: Bytes) -> Option<Vec<(BucketId, Item)>> {
    let mut out = Vec::new();
    let mut at = 0usize;
    let word = |at: usize| data.get(at..at + 4).and_then(|w| w.try_into().ok()).map(u32::from_le_bytes);
    while at < data.len() {
        let (i, j, len) = (word(at)?, word(at + 4)?, word(at + 8)? as usize);
        let (top, bottom) = (f32::from_bits(word(at + 12)?), f32::from_bits(word(at + 16)?));
        at += JUNK_HEAD;
        let end = at.checked_add(len).filter(|&e| e <= data.len())?;
        let reach = (!top.is_nan() && !bottom.is_nan()).then_some((top, bottom));
        out.push((BucketId::new(i, j), Item { bytes: data.slice(at..end), reach }));
        at = end;
    }
    Some(out)
}

/// A job id as a file name: letters, digits, `-` and `_` kept, anything else as `%XX`.
fn file_stem(job: &str) -> String {
    let mut out = String::with_capacity(job.len());
    for b in job.bytes() {
        if b.is_ascii_alphanumeric() || b == b'-' || b == b'_' {
            out.push(char::from(b));
        } else {
            out.push_str(&format!("%{b:02X}"));
        }
    }
    out
}

fn log_path(dir: &Path, job: &str, frame: u32) -> PathBuf {
    dir.join(format!("{}.{frame}.log", file_stem(job)))
}

fn job_log_path(dir: &Path, job: &str) -> PathBuf {
    dir.join(format!("{}.job.log", file_stem(job)))
}

/// The records of a log file after its first `skip` bytes, up to the first one cut short or
/// failing its check: (kind, column, row, payload).
fn records(data: &Bytes, skip: usize) -> impl Iterator<Item = (u8, u32, u32, Bytes)> + '_ {
    let mut at = skip;
    std::iter::from_fn(move || {
        let head = data.get(at..at + RECORD_HEAD)?;
        let word = |k: usize| u32::from_le_bytes([head[k], head[k + 1], head[k + 2], head[k + 3]]);
        let (kind, a, b, len, crc) = (head[0], word(1), word(5), word(9) as usize, word(13));
        let start = at + RECORD_HEAD;
        let end = start.checked_add(len).filter(|&e| e <= data.len())?; // cut short: a crash during this append
        let payload = data.slice(start..end);
        if crc32fast::hash(&payload) != crc {
            tracing::warn!(kind, "a journal record does not check; the records after it are not used");
            return None;
        }
        at = end;
        Some((kind, a, b, payload))
    })
}

fn read_if_there(path: &Path) -> Result<Option<Bytes>, MasterError> {
    match std::fs::read(path) {
        Ok(d) => Ok(Some(Bytes::from(d))),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(MasterError::io(path, e)),
    }
}

fn header(nx: u32, ny: u32) -> [u8; HEADER_LEN] {
    let mut h = [0u8; HEADER_LEN];
    h[..4].copy_from_slice(MAGIC);
    h[4..8].copy_from_slice(&nx.to_le_bytes());
    h[8..].copy_from_slice(&ny.to_le_bytes());
    h
}

fn read_grid(data: &[u8]) -> Option<(u32, u32)> {
    let h = data.get(..HEADER_LEN)?;
    if &h[..4] != MAGIC {
        return None;
    }
    let word = |at: usize| h[at..at + 4].try_into().ok().map(u32::from_le_bytes);
    Some((word(4)?, word(8)?))
}

impl Journal {
    /// Opens (or creates) the journal folder `dir` and starts its writer thread.
    pub fn open(dir: &Path) -> Result<Journal, MasterError> {
        std::fs::create_dir_all(dir).map_err(|e| MasterError::io(dir, e))?;
        let (ops, rx) = mpsc::channel();
        let writer_dir = dir.to_path_buf();
        let writer = std::thread::Builder::new().name("journal".into()).spawn(move || write_loop(&writer_dir, &rx)).map_err(|e| MasterError::io(dir, e))?;
        Ok(Journal { dir: dir.to_path_buf(), ops: Mutex::new(Some(ops)), writer: Mutex::new(Some(writer)) })
    }

    fn send(&self, op: Op) {
        let ops = self.ops.lock().unwrap_or_else(|e| e.into_inner());
        if ops.as_ref().is_none_or(|o| o.send(op).is_err()) {
            tracing::error!("the journal writer has stopped; a restart will render this frame again");
        }
    }

    /// A frame became active with this bucket grid.
    pub fn frame(&self, job: &str, frame: u32, nx: u32, ny: u32) {
        self.send(Op::Frame { job: job.into(), frame, nx, ny });
    }

    /// A bucket settled, committing `junk`.
    pub fn settled(&self, job: &str, frame: u32, bucket: BucketId, junk: Vec<(BucketId, Item)>) {
        self.send(Op::Settled { job: job.into(), frame, bucket, junk });
    }

    /// A bucket's result was accepted.
    pub fn done(&self, job: &str, frame: u32, bucket: BucketId, pixels: Bytes) {
        self.send(Op::Done { job: job.into(), frame, bucket, pixels });
    }

    /// A band of a shared bucket was accepted, its bucket not yet done (the bucket's own
    /// record, when its bands are joined, supersedes this one).
    pub fn band(&self, job: &str, frame: u32, bucket: BucketId, part: Part, pixels: Bytes) {
        self.send(Op::Band { job: job.into(), frame, bucket, part, pixels });
    }

    /// Drops every record of a job (its frame was written, or it ended or was deleted).
    pub fn forget_job(&self, job: &str) {
        self.send(Op::ForgetJob { job: job.into() });
    }

    /// Drops the records of one frame (its images are written; the job's other frames, which may
    /// be rendered side by side, keep theirs).
    pub fn forget_frame(&self, job: &str, frame: u32) {
        self.send(Op::ForgetFrame { job: job.into(), frame });
    }

    /// A line was added to a job's log.
    pub fn log_line(&self, job: &str, line: &crate::joblog::Line) {
        match serde_json::to_vec(line) {
            Ok(bytes) => self.send(Op::Log { job: job.into(), seq: line.seq, line: bytes }),
            Err(e) => tracing::error!(job, error = %e, "cannot encode a job log line"),
        }
    }

    /// The job's record was stored with its log up to line `upto`.
    pub fn log_stored(&self, job: &str, upto: u64) {
        self.send(Op::ForgetLog { job: job.into(), upto });
    }

    /// A job's log lines after line `after`, in order (what its stored record lacks).
    pub fn log_since(&self, job: &str, after: u64) -> Result<Vec<crate::joblog::Line>, MasterError> {
        self.flush();
        let Some(data) = read_if_there(&job_log_path(&self.dir, job))? else { return Ok(Vec::new()) };
        let mut lines: Vec<crate::joblog::Line> = Vec::new();
        for (kind, lo, hi, payload) in records(&data, 0) {
            let seq = u64::from(lo) | (u64::from(hi) << 32);
            if kind != LOG_LINE || seq <= after || lines.last().is_some_and(|l| l.seq >= seq) {
                continue;
            }
            match serde_json::from_slice(&payload) {
                Ok(line) => lines.push(line),
                Err(e) => tracing::warn!(job, error = %e, "unreadable job log line in the journal"),
            }
        }
        Ok(lines)
    }

    /// Waits until everything recorded so far is on disk.
    pub fn flush(&self) {
        let (tx, rx) = mpsc::channel();
        self.send(Op::Barrier(tx));
        let _ = rx.recv();
    }

    /// The journaled state of a frame cut into `nx × ny` buckets; `None` when there is none, or
    /// when it was recorded for another grid (then it is dropped).
    pub fn load(&self, job: &str, frame: u32, nx: u32, ny: u32) -> Result<Option<FrameRecord>, MasterError> {
        self.flush();
        let Some(data) = read_if_there(&log_path(&self.dir, job, frame))? else { return Ok(None) };
        match read_grid(&data) {
            Some(g) if g == (nx, ny) => {}
            journaled => {
                tracing::warn!(job, frame, ?journaled, now = ?(nx, ny), "the journal is for another bucket grid; the frame starts over");
                self.forget_frame(job, frame);
                return Ok(None);
            }
        }
        let mut rec = FrameRecord::default();
        let (mut seen_settled, mut seen_done, mut seen_band) = (HashSet::new(), HashSet::new(), HashSet::new());
        for (kind, i, j, payload) in records(&data, HEADER_LEN) {
            let bucket = BucketId::new(i, j);
            match kind {
                SETTLED if seen_settled.insert(bucket) => match decode_junk(payload) {
                    Some(junk) => rec.settled.push((bucket, junk)),
                    // Without its junk the bucket and everything after it must render again;
                    // the scheduler refuses a record with such a hole, and the frame starts over.
                    None => tracing::warn!(job, frame, %bucket, "unreadable journal record"),
                },
                DONE if seen_done.insert(bucket) => rec.done.push((bucket, payload)),
                BAND => match payload.get(..BAND_HEAD) {
                    Some(&[index, of]) if seen_band.insert((bucket, index)) => rec.bands.push((bucket, Part { index, of }, payload.slice(BAND_HEAD..))),
                    Some(_) => {}
                    None => tracing::warn!(job, frame, %bucket, "unreadable journal record of a band"),
                },
                SETTLED | DONE => {} // written twice (a replayed event): the first counts
                _ => {
                    tracing::warn!(job, frame, kind, "unknown journal record; the records after it are not used");
                    break;
                }
            }
        }
        // A joined bucket's record supersedes its bands'.
        rec.bands.retain(|(b, _, _)| !seen_done.contains(b));
        Ok(Some(rec))
    }
}

/// What [`resume_frame`] restored besides the scheduler's and the assembly's state.
#[derive(Debug, Default)]
pub struct Resumed {
    /// The restored buckets as watchers see finished ones (`worker` "restored"), so that a
    /// mosaic drawn after a restart shows them too.
    pub shown: Vec<pb::BucketDone>,
    /// The finished bands of shared buckets not done, as the manager keeps bands until their
    /// bucket's last one is in: decoded, and as the worker encoded them (for `BAND`).
    pub bands: HashMap<BucketId, Vec<(EncodedRegion, Bytes)>>,
    /// Buckets joined here from their journaled bands (their join was pending), to journal as
    /// done once the frame's log is open again.
    pub joined: Vec<(BucketId, Bytes)>,
}

/// Restores what the journal holds of a frame into its freshly filed scheduler and its empty
/// pixel assembly. Buckets and bands whose pixels do not fit are rendered again; a record the
/// scheduler refuses (or cannot read) is dropped and the frame starts over, as it would without
/// a journal.
pub fn resume_frame(journal: &Journal, job: &str, frame: u32, setup: &FrameSetup, sched: &mut Scheduler<Item>, assembly: &mut FrameAssembly) -> Resumed {
    // What a frame's shaders bake is not journaled: the points of the buckets done before a
    // restart are gone, so such a frame renders again from its start (docs/farm.md).
    if setup.bakes() {
        if journal.load(job, frame, sched.nx(), sched.ny()).is_ok_and(|rec| rec.is_some()) {
            tracing::info!(job, frame, "the frame bakes files, whose points are not journaled: it starts over");
        }
        journal.forget_frame(job, frame);
        return Resumed::default();
    }
    let rec = match journal.load(job, frame, sched.nx(), sched.ny()) {
        Ok(Some(rec)) => rec,
        Ok(None) => return Resumed::default(),
        Err(e) => {
            tracing::warn!(job, frame, error = %e, "cannot read the journal; the frame starts over");
            journal.forget_frame(job, frame);
            return Resumed::default();
        }
    };
    let mut done = Vec::with_capacity(rec.done.len());
    let mut regions = Vec::with_capacity(rec.done.len());
    let mut shown = Vec::with_capacity(rec.done.len());
    for (b, bytes) in rec.done {
        match postcard::from_bytes::<EncodedRegion>(&bytes) {
            Ok(r) if assembly.check_encoded(setup, b, &r).is_ok() => {
                done.push(b);
                shown.push(restored_bucket(frame, b, &r, bytes));
                regions.push(r);
            }
            _ => tracing::warn!(job, frame, bucket = %b, "journaled pixels do not fit; the bucket renders again"),
        }
    }
    let mut bands: HashMap<BucketId, Vec<(EncodedRegion, Bytes)>> = HashMap::new();
    let mut parts = Vec::with_capacity(rec.bands.len());
    for (b, part, bytes) in rec.bands {
        match postcard::from_bytes::<EncodedRegion>(&bytes) {
            Ok(r) if assembly.check_band(setup, b, part, &r).is_ok() => {
                parts.push((b, part));
                bands.entry(b).or_default().push((r, bytes));
            }
            _ => tracing::warn!(job, frame, bucket = %b, part = part.index, parts = part.of, "journaled band pixels do not fit; the band renders again"),
        }
    }
    // Every band of a bucket in but no record of its own: a worker was joining it (JOIN) when
    // the master stopped. Joined here (and journaled as done on install, as JOINED would be).
    let joinable: Vec<BucketId> = bands
        .keys()
        .copied()
        .filter(|b| {
            let of = parts.iter().find(|(pb, _)| pb == b).map_or(0, |(_, p)| usize::from(p.of));
            parts.iter().filter(|(pb, _)| pb == b).map(|(_, p)| p.index).collect::<HashSet<u8>>().len() == of
        })
        .collect();
    let mut joined = Vec::new();
    for b in joinable {
        let Some(these) = bands.remove(&b) else { continue };
        parts.retain(|(pb, _)| *pb != b);
        let these: Vec<EncodedRegion> = these.into_iter().map(|(r, _)| r).collect();
        match reyes_core::output::join_bands(&these, &setup.displays) {
            Ok(r) if assembly.check_encoded(setup, b, &r).is_ok() => {
                let bytes = postcard::to_allocvec(&r).map(Bytes::from).unwrap_or_default();
                joined.push((b, bytes.clone()));
                done.push(b);
                shown.push(restored_bucket(frame, b, &r, bytes));
                regions.push(r);
            }
            // Its junk is committed (part 0 is in), so it renders again whole.
            _ => tracing::warn!(job, frame, bucket = %b, "journaled bands do not join; the bucket renders again"),
        }
    }
    let settled = rec.settled.len();
    match sched.resume_shared(rec.settled, &done, &parts) {
        Ok(restored) => {
            for r in &regions {
                if let Err(e) = assembly.add_encoded(r) {
                    // Checked above; a bucket missing here would leave a hole, so say so.
                    tracing::error!(job, frame, error = %e, "journaled pixels could not be placed");
                }
            }
            let total = sched.stats().total;
            tracing::info!(job, frame, restored, settled, total, rerender = total - restored, bands = parts.len(), "frame resumed from the journal");
            Resumed { shown, bands, joined }
        }
        Err(e) => {
            tracing::warn!(job, frame, error = %e, "the journal was refused; the frame starts over");
            journal.forget_frame(job, frame);
            Resumed::default()
        }
    }
}

/// A restored bucket as watchers see a finished one.
fn restored_bucket(frame: u32, b: BucketId, r: &EncodedRegion, pixels: Bytes) -> pb::BucketDone {
    pb::BucketDone { frame, i: b.i, j: b.j, x0: r.x0, y0: r.y0, width: r.width, height: r.height, pixels, worker: "restored".into() }
}

/// How long an appended record may wait for its sync. A killed master loses nothing written
/// (the kernel holds it); a power loss costs at most this much rendering. Syncing every batch
/// instead doubled the master's CPU on the seed set-up (the write-back is charged to it).
const SYNC_EVERY: std::time::Duration = std::time::Duration::from_secs(1);

/// Appends events in batches until the journal is dropped, syncing the logs written at most
/// every [`SYNC_EVERY`], and before answering a barrier.
fn write_loop(dir: &Path, rx: &mpsc::Receiver<Op>) {
    let mut logs: HashMap<(String, u32), File> = HashMap::new();
    let mut dirty: Vec<(String, u32)> = Vec::new();
    let mut last_sync = std::time::Instant::now();
    loop {
        let first = if dirty.is_empty() {
            match rx.recv() {
                Ok(op) => Some(op),
                Err(_) => break,
            }
        } else {
            match rx.recv_timeout(SYNC_EVERY.saturating_sub(last_sync.elapsed())) {
                Ok(op) => Some(op),
                Err(mpsc::RecvTimeoutError::Timeout) => None,
                Err(mpsc::RecvTimeoutError::Disconnected) => break,
            }
        };
        let mut barriers = Vec::new();
        if let Some(first) = first {
            let mut batch = vec![first];
            batch.extend(rx.try_iter());
            if let Err(e) = write_batch(dir, &mut logs, batch, &mut dirty, &mut barriers) {
                tracing::error!(error = %e, "journal write failed; a restart renders these buckets again");
            }
        }
        if !barriers.is_empty() || last_sync.elapsed() >= SYNC_EVERY {
            sync_logs(&logs, &mut dirty);
            last_sync = std::time::Instant::now();
        }
        for b in barriers {
            let _ = b.send(());
        }
    }
    sync_logs(&logs, &mut dirty);
}

fn sync_logs(logs: &HashMap<(String, u32), File>, dirty: &mut Vec<(String, u32)>) {
    for k in dirty.drain(..) {
        if let Some(f) = logs.get(&k)
            && let Err(e) = f.sync_data()
        {
            tracing::error!(error = %e, job = %k.0, frame = k.1, "journal sync failed; after a power loss these buckets render again");
        }
    }
}

/// Opens a frame's log for appending: the one there when it holds this grid (a resumed
/// frame goes on where it stopped), else a new one.
fn open_log(dir: &Path, job: &str, frame: u32, nx: u32, ny: u32) -> Result<File, MasterError> {
    let path = log_path(dir, job, frame);
    let io = |e| MasterError::io(&path, e);
    let mut existing = [0u8; HEADER_LEN];
    let same_grid = File::open(&path).and_then(|mut f| std::io::Read::read_exact(&mut f, &mut existing)).is_ok() && read_grid(&existing) == Some((nx, ny));
    if same_grid {
        return std::fs::OpenOptions::new().append(true).open(&path).map_err(io);
    }
    let mut f = File::create(&path).map_err(io)?;
    f.write_all(&header(nx, ny)).map_err(io)?;
    Ok(f)
}

/// Appends one record in one write: a settled bucket's junk is thousands of small parts (a
/// 12-byte head and an item each), and a write per part cost the master more than the bytes
/// (perf on the seed set-up at 32 workers: the journal thread was a quarter of its CPU, most of
/// it the file system's per-write work on partly written pages).
fn append(file: &mut File, kind: u8, bucket: BucketId, parts: &[&[u8]]) -> std::io::Result<()> {
    let len: usize = parts.iter().map(|p| p.len()).sum();
    let mut crc = crc32fast::Hasher::new();
    for p in parts {
        crc.update(p);
    }
    let mut head = [0u8; RECORD_HEAD];
    head[0] = kind;
    head[1..5].copy_from_slice(&bucket.i.to_le_bytes());
    head[5..9].copy_from_slice(&bucket.j.to_le_bytes());
    head[9..13].copy_from_slice(&(len as u32).to_le_bytes());
    head[13..17].copy_from_slice(&crc.finalize().to_le_bytes());
    // The head and the parts in place, one writev: copying a record of junk or pixels (tens of
    // MB a frame) into one buffer first cost the master a memcpy and its page faults.
    let mut slices: Vec<std::io::IoSlice<'_>> = std::iter::once(&head[..]).chain(parts.iter().copied()).map(std::io::IoSlice::new).collect();
    let mut rest = &mut slices[..];
    while !rest.is_empty() {
        // A call takes at most IOV_MAX slices (std clamps), and a settled bucket may carry
        // thousands: a short count moves on to the rest.
        match file.write_vectored(rest) {
            Ok(0) => return Err(std::io::Error::new(std::io::ErrorKind::WriteZero, "the journal took no bytes")),
            Ok(n) => std::io::IoSlice::advance_slices(&mut rest, n),
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(())
}

fn write_batch(
    dir: &Path,
    logs: &mut HashMap<(String, u32), File>,
    batch: Vec<Op>,
    touched: &mut Vec<(String, u32)>,
    barriers: &mut Vec<mpsc::Sender<()>>,
) -> Result<(), MasterError> {
    let mut failed = None;
    for op in batch {
        let key = match &op {
            Op::Frame { job, frame, .. } | Op::Settled { job, frame, .. } | Op::Done { job, frame, .. } | Op::Band { job, frame, .. } => Some((job.clone(), *frame)),
            Op::ForgetJob { .. } | Op::ForgetFrame { .. } | Op::Log { .. } | Op::ForgetLog { .. } | Op::Barrier(_) => None,
        };
        let result = match op {
            Op::Frame { job, frame, nx, ny } => open_log(dir, &job, frame, nx, ny).map(|f| {
                logs.insert((job, frame), f);
            }),
            Op::Settled { job, frame, bucket, junk } => match logs.get_mut(&(job, frame)) {
                Some(f) => {
                    let parts: Vec<([u8; JUNK_HEAD], &Bytes)> = junk_parts(&junk).collect();
                    let slices: Vec<&[u8]> = parts.iter().flat_map(|(h, b)| [&h[..], &b[..]]).collect();
                    append(f, SETTLED, bucket, &slices).map_err(|e| MasterError::Store(format!("journal: {e}")))
                }
                None => Ok(()), // its frame's log could not be opened (said then)
            },
            Op::Done { job, frame, bucket, pixels } => match logs.get_mut(&(job, frame)) {
                Some(f) => append(f, DONE, bucket, &[&pixels]).map_err(|e| MasterError::Store(format!("journal: {e}"))),
                None => Ok(()),
            },
            Op::Band { job, frame, bucket, part, pixels } => match logs.get_mut(&(job, frame)) {
                Some(f) => append(f, BAND, bucket, &[&[part.index, part.of], &pixels]).map_err(|e| MasterError::Store(format!("journal: {e}"))),
                None => Ok(()),
            },
            Op::ForgetJob { job } => {
                logs.retain(|(j, _), _| *j != job);
                touched.retain(|(j, _)| *j != job);
                remove_logs(dir, &job)
            }
            Op::ForgetFrame { job, frame } => {
                let key = (job, frame);
                logs.remove(&key);
                touched.retain(|k| *k != key);
                let path = log_path(dir, &key.0, key.1);
                std::fs::remove_file(&path).or_else(|e| if e.kind() == std::io::ErrorKind::NotFound { Ok(()) } else { Err(e) }).map_err(|e| MasterError::io(&path, e))
            }
            // Job log lines are few and small: each is appended and synced at once, so that
            // lines explaining a crash survive it.
            Op::Log { job, seq, line } => {
                let path = job_log_path(dir, &job);
                std::fs::OpenOptions::new()
                    .create(true)
                    .append(true)
                    .open(&path)
                    .and_then(|mut f| {
                        append(&mut f, LOG_LINE, BucketId::new(seq as u32, (seq >> 32) as u32), &[&line])?;
                        f.sync_data()
                    })
                    .map_err(|e| MasterError::io(&path, e))
            }
            Op::ForgetLog { job, upto } => forget_log_lines(dir, &job, upto),
            Op::Barrier(b) => {
                barriers.push(b);
                Ok(())
            }
        };
        if let Some(k) = key
            && !touched.contains(&k)
            && logs.contains_key(&k)
        {
            touched.push(k);
        }
        if let Err(e) = result {
            failed.get_or_insert(e);
        }
    }
    failed.map_or(Ok(()), Err)
}

/// Drops a job's log lines up to `upto` (its stored record holds them): the file is written
/// anew with the rest, or removed when none is left.
fn forget_log_lines(dir: &Path, job: &str, upto: u64) -> Result<(), MasterError> {
    let path = job_log_path(dir, job);
    let Some(data) = read_if_there(&path)? else { return Ok(()) };
    let io = |e| MasterError::io(&path, e);
    let mut kept: Vec<u8> = Vec::new();
    let mut at = 0usize;
    for (kind, lo, hi, payload) in records(&data, 0) {
        let len = RECORD_HEAD + payload.len();
        if kind == LOG_LINE && (u64::from(lo) | (u64::from(hi) << 32)) > upto {
            kept.extend_from_slice(&data[at..at + len]);
        }
        at += len;
    }
    if kept.is_empty() {
        return std::fs::remove_file(&path).map_err(io);
    }
    let tmp = path.with_extension("log.tmp");
    std::fs::write(&tmp, &kept).map_err(|e| MasterError::io(&tmp, e))?;
    std::fs::rename(&tmp, &path).map_err(io)
}

/// Removes every frame log of `job`, and its log lines.
fn remove_logs(dir: &Path, job: &str) -> Result<(), MasterError> {
    let prefix = format!("{}.", file_stem(job));
    let entries = match std::fs::read_dir(dir) {
        Ok(e) => e,
        Err(e) => return Err(MasterError::io(dir, e)),
    };
    for entry in entries.flatten() {
        let name = entry.file_name();
        let Some(name) = name.to_str() else { continue };
        // "<stem>.<frame>.log": the stem ends at the first dot (escaped stems have none).
        if name.strip_prefix(&prefix).is_some_and(|rest| rest.ends_with(".log") && rest[..rest.len() - 4].parse::<u32>().is_ok()) {
            std::fs::remove_file(entry.path()).map_err(|e| MasterError::io(&entry.path(), e))?;
        }
    }
    let job_log = job_log_path(dir, job);
    match std::fs::remove_file(&job_log) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(MasterError::io(&job_log, e)),
        _ => Ok(()),
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests: a failed unwrap is a failed test
mod tests {
    use super::*;

    #[test]
    fn junk_records_round_trip_and_a_cut_record_is_refused() {
        let junk = vec![(BucketId::new(2, 1), Item { bytes: Bytes::from_static(b"abc"), reach: Some((-3.5, 40.25)) }), (BucketId::new(1, 3), Item::from(Bytes::new()))];
        let enc = encode_junk(&junk);
        assert_eq!(decode_junk(Bytes::from(enc.clone())).unwrap(), junk);
        assert!(decode_junk(Bytes::from(enc[..enc.len() - 1].to_vec())).is_none());
    }

    #[test]
    fn a_reopened_journal_returns_the_frame_until_its_job_is_forgotten() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("journal");
        {
            let j = Journal::open(&path).unwrap();
            j.frame("job-1", 0, 4, 3);
            j.settled("job-1", 0, BucketId::new(0, 0), vec![(BucketId::new(1, 0), Bytes::from_static(b"x").into())]);
            j.done("job-1", 0, BucketId::new(0, 0), Bytes::from_static(b"pixels"));
            j.settled("job-1", 0, BucketId::new(1, 0), vec![]);
            j.frame("job-2", 1, 4, 3);
            j.flush();
        }
        let j = Journal::open(&path).unwrap();
        let r = j.load("job-1", 0, 4, 3).unwrap().unwrap();
        assert_eq!(r.settled.len(), 2);
        assert_eq!(r.settled[0].1, vec![(BucketId::new(1, 0), Bytes::from_static(b"x").into())]);
        assert_eq!(r.done, vec![(BucketId::new(0, 0), Bytes::from_static(b"pixels"))]);
        assert!(j.load("job-1", 1, 4, 3).unwrap().is_none(), "another frame");
        assert!(j.load("job-2", 1, 5, 3).unwrap().is_none(), "another grid");
        assert!(j.load("job-2", 1, 4, 3).unwrap().is_none(), "dropped with its grid");
        j.forget_job("job-1");
        assert!(j.load("job-1", 0, 4, 3).unwrap().is_none());
    }

    /// A record is written in place from its parts (writev, at most IOV_MAX slices a call, so
    /// several calls here): a settled bucket of 3,000 junk items (6,001 slices) reads back whole.
    #[test]
    fn a_settled_bucket_of_more_junk_items_than_one_writev_takes_reads_back_whole() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("journal");
        let junk: Vec<(BucketId, Item)> = (0..3000u32)
            .map(|k| (BucketId::new(1 + k % 3, k % 2), Item { bytes: Bytes::from(k.to_le_bytes().repeat(1 + (k % 5) as usize)), reach: Some((k as f32, k as f32 + 2.0)) }))
            .collect();
        {
            let j = Journal::open(&path).unwrap();
            j.frame("job-1", 0, 4, 2);
            j.settled("job-1", 0, BucketId::new(0, 0), junk.clone());
            j.done("job-1", 0, BucketId::new(0, 0), Bytes::from(vec![7u8; 100_000]));
            j.flush();
        }
        let r = Journal::open(&path).unwrap().load("job-1", 0, 4, 2).unwrap().unwrap();
        assert_eq!(r.settled, vec![(BucketId::new(0, 0), junk)]);
        assert_eq!(r.done, vec![(BucketId::new(0, 0), Bytes::from(vec![7u8; 100_000]))]);
    }

    /// A crash during an append leaves a record cut short, or (after a power loss) one whose
    /// bytes never reached the disk: what is read back is the prefix before it.
    #[test]
    fn a_cut_or_corrupt_last_record_leaves_the_prefix_before_it() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("journal");
        {
            let j = Journal::open(&path).unwrap();
            j.frame("job-7", 2, 2, 2);
            j.settled("job-7", 2, BucketId::new(0, 0), vec![(BucketId::new(1, 0), Bytes::from_static(b"junk").into())]);
            j.done("job-7", 2, BucketId::new(0, 0), Bytes::from_static(b"first pixels"));
            j.done("job-7", 2, BucketId::new(1, 0), Bytes::from_static(b"second pixels"));
            j.flush();
        }
        let log = log_path(&path, "job-7", 2);
        let full = std::fs::read(&log).unwrap();
        std::fs::write(&log, &full[..full.len() - 3]).unwrap();
        let r = Journal::open(&path).unwrap().load("job-7", 2, 2, 2).unwrap().unwrap();
        assert_eq!((r.settled.len(), r.done.len()), (1, 1), "the cut record is dropped");
        let mut flipped = full.clone();
        let last = flipped.len() - 1;
        flipped[last] ^= 0xff;
        std::fs::write(&log, &flipped).unwrap();
        let r = Journal::open(&path).unwrap().load("job-7", 2, 2, 2).unwrap().unwrap();
        assert_eq!(r.done, vec![(BucketId::new(0, 0), Bytes::from_static(b"first pixels"))], "the corrupt record is dropped");
    }

    /// A band is read back with its part until its bucket's own record is in, which supersedes
    /// it; a band written twice (a replayed event) counts once.
    #[test]
    fn a_bands_record_is_read_back_until_its_bucket_is_done() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("journal");
        let (b10, b01) = (BucketId::new(1, 0), BucketId::new(0, 1));
        let j = Journal::open(&path).unwrap();
        j.frame("job-1", 0, 2, 2);
        j.band("job-1", 0, b10, Part { index: 1, of: 4 }, Bytes::from_static(b"band 1"));
        j.band("job-1", 0, b10, Part { index: 1, of: 4 }, Bytes::from_static(b"again"));
        j.band("job-1", 0, b01, Part { index: 0, of: 2 }, Bytes::from_static(b"band 0"));
        j.band("job-1", 0, b10, Part { index: 3, of: 4 }, Bytes::new());
        let r = j.load("job-1", 0, 2, 2).unwrap().unwrap();
        let band = |b, index, of, bytes: &'static [u8]| (b, Part { index, of }, Bytes::from_static(bytes));
        assert_eq!(r.bands, vec![band(b10, 1, 4, b"band 1"), band(b01, 0, 2, b"band 0"), band(b10, 3, 4, b"")]);
        j.done("job-1", 0, b10, Bytes::from_static(b"joined"));
        let r = j.load("job-1", 0, 2, 2).unwrap().unwrap();
        assert_eq!(r.bands, vec![band(b01, 0, 2, b"band 0")], "the joined bucket's record supersedes its bands");
        assert_eq!(r.done, vec![(b10, Bytes::from_static(b"joined"))]);
    }

    #[test]
    fn log_lines_survive_a_reopen_until_the_record_holds_them() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("journal");
        let mut log = crate::joblog::JobLog::default();
        {
            let j = Journal::open(&path).unwrap();
            for text in ["one", "two", "three"] {
                let line = log.push(crate::joblog::Level::Warning, text, 5);
                j.log_line("job-1", &line);
            }
            j.log_stored("job-1", 1);
            j.flush();
        }
        let j = Journal::open(&path).unwrap();
        let texts: Vec<String> = j.log_since("job-1", 1).unwrap().into_iter().map(|l| l.text).collect();
        assert_eq!(texts, ["two", "three"], "line 1 is in the record; 2 and 3 only here");
        assert!(j.log_since("job-1", 3).unwrap().is_empty());
        assert!(j.log_since("job-2", 0).unwrap().is_empty());
        j.log_stored("job-1", 3);
        j.flush();
        assert!(!job_log_path(&path, "job-1").exists(), "every line is in the record: the file goes");
    }

    #[test]
    fn forgetting_a_frame_keeps_the_other_frames_of_its_job() {
        let dir = tempfile::tempdir().unwrap();
        let j = Journal::open(&dir.path().join("journal")).unwrap();
        for frame in [0, 1] {
            j.frame("job-1", frame, 2, 2);
            j.done("job-1", frame, BucketId::new(0, 0), Bytes::from_static(b"p"));
        }
        j.forget_frame("job-1", 0);
        assert!(j.load("job-1", 0, 2, 2).unwrap().is_none(), "the written frame is gone");
        assert_eq!(j.load("job-1", 1, 2, 2).unwrap().unwrap().done.len(), 1, "the frame side by side keeps its records");
    }

    /// A resumed frame's log is appended to, not started over.
    #[test]
    fn a_resumed_frame_keeps_its_records_and_appends_new_ones() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("journal");
        {
            let j = Journal::open(&path).unwrap();
            j.frame("job/odd name", 0, 3, 1);
            j.settled("job/odd name", 0, BucketId::new(0, 0), vec![]);
        }
        let j = Journal::open(&path).unwrap();
        assert_eq!(j.load("job/odd name", 0, 3, 1).unwrap().unwrap().settled.len(), 1);
        j.frame("job/odd name", 0, 3, 1);
        j.settled("job/odd name", 0, BucketId::new(1, 0), vec![]);
        let r = j.load("job/odd name", 0, 3, 1).unwrap().unwrap();
        assert_eq!(r.settled.iter().map(|(b, _)| *b).collect::<Vec<_>>(), vec![BucketId::new(0, 0), BucketId::new(1, 0)]);
        j.forget_job("job/odd name");
        j.flush();
        assert_eq!(std::fs::read_dir(&path).unwrap().count(), 0, "the job's logs are removed");
    }
    /// What a frame's shaders bake is not journaled, so a restarted master renders such a frame
    /// from its start (its journal goes) rather than resume it without the points of the buckets
    /// done before; a frame that does not bake resumes.
    #[test]
    fn a_frame_whose_shaders_bake_starts_over_after_a_restart_and_one_that_does_not_resumes() {
        let dir = tempfile::tempdir().unwrap();
        let j = Journal::open(&dir.path().join("journal")).unwrap();
        let plain = crate::manager::tests::setup(32, 32, 16);
        let px = reyes_core::hider::BucketPixels { x0: 0, y0: 0, width: 16, height: 16, rgba: vec![[0.5; 4]; 256], z: vec![1.0; 256], aov: Vec::new() };
        let pixels = Bytes::from(postcard::to_allocvec(&reyes_core::render::frame::encode_bucket(&plain, &px)).unwrap());
        j.frame("job-1", 0, 2, 2);
        j.settled("job-1", 0, BucketId::new(0, 0), vec![]);
        j.done("job-1", 0, BucketId::new(0, 0), pixels);
        j.flush();
        let resume = |setup: &FrameSetup| {
            let mut sched = Scheduler::new(2, 2, 1000);
            let mut assembly = FrameAssembly::new(setup, reyes_core::render::frame::Keep::Displays);
            resume_frame(&j, "job-1", 0, setup, &mut sched, &mut assembly);
            sched.stats().restored
        };
        assert_eq!(resume(&plain), 1, "a frame that does not bake resumes");
        let sl = dir.path().join("baker.sl");
        std::fs::write(&sl, "light baker() { bake3d(\"x.ptc\", \"\", Ps, Ns, \"Cl\", Cl); }\n").unwrap();
        let program = reyes_core::shading::compile::compile(&reyes_core::shading::parser::parse_file(&sl, &[]).unwrap(), None).unwrap();
        let mut baking = plain.clone();
        baking.shaders.push(std::sync::Arc::new(program));
        assert!(baking.bakes());
        assert_eq!(resume(&baking), 0, "a frame that bakes starts over");
        j.flush();
        assert!(j.load("job-1", 0, 2, 2).unwrap().is_none(), "and its old records are gone");
    }
}
