//! Persistent job records in an embedded redb database (`<data-dir>/master.redb`).

use crate::error::MasterError;
use redb::{Database, ReadableTable, TableDefinition};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

const JOBS: TableDefinition<&str, &[u8]> = TableDefinition::new("jobs");
/// Counters that outlive records: `next_seq` (so a deleted job's id is never given again).
const META: TableDefinition<&str, u64> = TableDefinition::new("meta");

/// A job's life stage, as stored.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum StoredState {
    /// Waiting for its turn.
    Queued,
    /// Being rendered.
    Running,
    /// Every frame written.
    Done,
    /// Stopped by an error.
    Failed,
    /// Stopped by a user.
    Cancelled,
}

impl StoredState {
    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            StoredState::Queued => "queued",
            StoredState::Running => "running",
            StoredState::Done => "done",
            StoredState::Failed => "failed",
            StoredState::Cancelled => "cancelled",
        }
    }
    /// True for done, failed and cancelled.
    pub fn is_terminal(self) -> bool {
        matches!(self, StoredState::Done | StoredState::Failed | StoredState::Cancelled)
    }
}

/// Per-job counters (see `JobStats` in the proto).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct StoredStats {
    /// Items sent in PRIMS.
    pub prims_sent: u64,
    /// Their bytes.
    pub prims_bytes: u64,
    /// Junk primitives received.
    pub junk_prims: u64,
    /// Junk grids received.
    pub junk_grids: u64,
    /// Micropolygons in those grids.
    pub junk_micropolygons: u64,
    /// Junk bytes received.
    pub junk_bytes: u64,
    /// Junk items committed.
    pub junk_committed: u64,
    /// Junk items discarded.
    pub junk_discarded: u64,
    /// Buckets re-issued.
    pub buckets_reissued: u64,
    /// Fenced messages.
    pub fenced: u64,
    /// Buckets leased before they were ready (early start).
    pub early_leases: u64,
    /// Buckets whose junk was committed before their result (early forwarding).
    pub forwarded_early: u64,
    /// Final buckets moved to an idle worker (work stealing).
    pub buckets_stolen: u64,
    /// Buckets of the frames' tails cut into bands shared among workers.
    pub buckets_shared: u64,
    /// Leases of those buckets' bands other than part 0.
    pub band_leases: u64,
    /// Shared buckets joined by their last band's worker rather than the master.
    pub buckets_joined_on_workers: u64,
    /// Buckets accepted per worker name.
    pub buckets_per_worker: BTreeMap<String, u64>,
    /// Buckets accepted in the job (all frames).
    pub buckets_done: u64,
    /// Referenced files sent over FetchFile per worker name: (files, bytes).
    pub files_per_worker: BTreeMap<String, (u64, u64)>,
    /// Master CPU while active (ms).
    pub master_cpu_ms: u64,
    /// Micropolygons shaded by workers.
    pub micropolygons: u64,
    /// Worker render time (ms).
    pub render_ms: u64,
    /// Largest worker peak RSS seen while rendering this job (bytes).
    pub worker_peak_rss_bytes: u64,
    /// Buckets a restarted master took from the journal instead of rendering them again.
    pub buckets_restored: u64,
    /// Bands of shared buckets (not done) a restarted master took from the journal.
    pub bands_restored: u64,
}

/// One job as stored.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct JobRecord {
    /// Id (`job-<seq>`).
    pub id: String,
    /// Submission sequence number (FIFO order).
    pub seq: u64,
    /// Name.
    pub name: String,
    /// Scene file path relative to the job's scene folder.
    pub scene: String,
    /// Priority (higher first).
    pub priority: i32,
    /// `-o` override of the first display's file name.
    pub output: Option<String>,
    /// `--bucket-size` override (absent in records of older masters).
    #[serde(default)]
    pub bucket_size: Option<u32>,
    /// State.
    pub state: StoredState,
    /// Frames in the scene.
    pub frames: u32,
    /// Frames written.
    pub frames_done: u32,
    /// Output file names (in the job's `out` folder).
    pub outputs: Vec<String>,
    /// Failure text.
    pub error: String,
    /// Submission time (ms since the Unix epoch).
    pub submitted_ms: u64,
    /// First start (ms since the Unix epoch; 0 before).
    pub started_ms: u64,
    /// End (ms since the Unix epoch; 0 before).
    pub ended_ms: u64,
    /// Counters.
    pub stats: StoredStats,
    /// Whose quota the job's files count against (a digest of the submitter's token; empty
    /// without one).
    #[serde(default)]
    pub owner: String,
    /// The frames it renders and their states (empty in older records: every frame).
    #[serde(default)]
    pub plan: crate::frames::FramePlan,
    /// Worker tags it requires and jobs it runs after.
    #[serde(default)]
    pub placement: crate::placement::Placement,
    /// Its own log (warnings, errors, frame starts and ends).
    #[serde(default)]
    pub log: crate::joblog::JobLog,
}

/// The job database.
#[derive(Debug)]
pub struct Store {
    db: Database,
}

impl Store {
    /// Opens (or creates) the database at `path`.
    pub fn open(path: &Path) -> Result<Store, MasterError> {
        let db = Database::create(path)?;
        let tx = db.begin_write()?;
        tx.open_table(JOBS)?;
        tx.open_table(META)?;
        tx.commit()?;
        Ok(Store { db })
    }

    /// Writes (inserts or replaces) a record.
    pub fn put(&self, rec: &JobRecord) -> Result<(), MasterError> {
        let bytes = serde_json::to_vec(rec).map_err(|e| MasterError::Codec(e.to_string()))?;
        let tx = self.db.begin_write()?;
        {
            let mut t = tx.open_table(JOBS)?;
            t.insert(rec.id.as_str(), bytes.as_slice())?;
        }
        tx.commit()?;
        Ok(())
    }

    /// Removes a record (absent is fine), remembering that its sequence number was used.
    pub fn delete(&self, rec_id: &str, seq: u64) -> Result<(), MasterError> {
        let tx = self.db.begin_write()?;
        {
            let mut t = tx.open_table(JOBS)?;
            t.remove(rec_id)?;
            let mut meta = tx.open_table(META)?;
            let floor = meta.get("next_seq")?.map_or(0, |v| v.value());
            meta.insert("next_seq", floor.max(seq + 1))?;
        }
        tx.commit()?;
        Ok(())
    }

    /// The lowest sequence number a new job may take (past every deleted job's).
    pub fn next_seq_floor(&self) -> Result<u64, MasterError> {
        let tx = self.db.begin_read()?;
        let meta = tx.open_table(META)?;
        Ok(meta.get("next_seq")?.map_or(1, |v| v.value()))
    }

    /// Every record (unreadable ones are skipped with a warning).
    pub fn all(&self) -> Result<Vec<JobRecord>, MasterError> {
        let tx = self.db.begin_read()?;
        let t = tx.open_table(JOBS)?;
        let mut out = Vec::new();
        for row in t.iter()? {
            let (k, v) = row?;
            match serde_json::from_slice::<JobRecord>(v.value()) {
                Ok(r) => out.push(r),
                Err(e) => tracing::warn!(job = k.value(), error = %e, "skipping unreadable job record"),
            }
        }
        Ok(out)
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests: a failed unwrap is a failed test
mod tests {
    use super::*;

    fn record(id: &str, seq: u64) -> JobRecord {
        JobRecord {
            id: id.into(),
            seq,
            name: "n".into(),
            scene: "a.rib".into(),
            priority: 0,
            output: None,
            bucket_size: None,
            state: StoredState::Queued,
            frames: 1,
            frames_done: 0,
            outputs: vec![],
            error: String::new(),
            submitted_ms: 1,
            started_ms: 0,
            ended_ms: 0,
            stats: StoredStats::default(),
            owner: String::new(),
            plan: Default::default(),
            placement: Default::default(),
            log: Default::default(),
        }
    }

    #[test]
    fn records_survive_reopening_the_database() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("m.redb");
        {
            let s = Store::open(&path).unwrap();
            s.put(&record("job-1", 1)).unwrap();
            let mut r = record("job-2", 2);
            r.state = StoredState::Running;
            s.put(&r).unwrap();
            r.frames_done = 1;
            s.put(&r).unwrap();
        }
        let s = Store::open(&path).unwrap();
        let all = s.all().unwrap();
        assert_eq!(all.len(), 2);
        assert_eq!(all[1].frames_done, 1);
        assert_eq!(all[1].state, StoredState::Running);
    }
}
