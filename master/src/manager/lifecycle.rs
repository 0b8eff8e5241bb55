//! A job's life after it ends: deletion (`reyes delete`), retention (`--keep-jobs-days`) and the
//! disk its files take (`disk_bytes` in GetJob), and the quota that uploads being received reserve.
//!
//! Deleting a queued or running job is refused unless the caller asks to cancel it first: a
//! delete that silently stopped a render would be easy to type by mistake. The record, the
//! journal and the failure history go under the lock; the job's folder is removed by the caller,
//! outside it.

use super::Manager;
use crate::error::MasterError;
use crate::store::StoredState;
use std::path::{Path, PathBuf};

/// Bytes of the regular files under `dir` (0 when it is missing); symlinks are not followed.
pub fn dir_bytes(dir: &Path) -> u64 {
    let Ok(entries) = std::fs::read_dir(dir) else { return 0 };
    entries
        .flatten()
        .map(|e| match e.file_type() {
            Ok(t) if t.is_dir() => dir_bytes(&e.path()),
            Ok(t) if t.is_file() => e.metadata().map_or(0, |m| m.len()),
            _ => 0,
        })
        .sum()
}

/// A job taken out of the manager; its folder is still to be removed.
#[derive(Debug)]
pub struct DeletedJob {
    /// Job id.
    pub id: String,
    /// The job's folder.
    pub dir: PathBuf,
    /// What its files took.
    pub bytes: u64,
}

impl DeletedJob {
    /// Removes the job's folder (blocking I/O: run it outside the manager's lock).
    pub fn remove_files(&self) -> Result<(), MasterError> {
        match std::fs::remove_dir_all(&self.dir) {
            Ok(()) => Ok(()),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
            Err(e) => Err(MasterError::io(Path::new(&self.id), e)),
        }
    }
}

impl Manager {
    /// Takes a job out: refused for a queued or running job unless `cancel`, which cancels it
    /// first. The caller removes the files ([`DeletedJob::remove_files`]).
    pub fn delete(&mut self, id: &str, cancel: bool) -> Result<DeletedJob, MasterError> {
        let state = self.job_state(id)?;
        if !state.is_terminal() {
            if !cancel {
                return Err(MasterError::WrongState { id: id.to_string(), state: state.name(), why: "cancel it first, or delete with --cancel" });
            }
            self.cancel(id)?;
        }
        let seq = self.jobs.get(id).map_or(0, |e| e.rec.seq);
        self.store.delete(id, seq)?;
        self.jobs.remove(id);
        self.failures.remove(id);
        self.journal.forget_job(id);
        let bytes = self.disk_usage.remove(id).unwrap_or(0);
        super::job_span(id).in_scope(|| tracing::info!(job = id, bytes, "job deleted"));
        Ok(DeletedJob { id: id.to_string(), dir: self.job_dir(id), bytes })
    }

    /// Ended jobs (done, failed or cancelled) whose end is more than `keep_ms` before `now_ms`
    /// (ms since the Unix epoch), oldest first.
    pub fn expired_jobs(&self, keep_ms: u64, now_ms: u64) -> Vec<String> {
        let mut old: Vec<(u64, &String)> = self
            .jobs
            .values()
            .filter(|e| e.rec.state.is_terminal() && e.rec.ended_ms > 0 && e.rec.ended_ms.saturating_add(keep_ms) < now_ms)
            .map(|e| (e.rec.ended_ms, &e.rec.id))
            .collect();
        old.sort();
        old.into_iter().map(|(_, id)| id.clone()).collect()
    }

    /// Records what a job's files take now (after its upload, after each written frame).
    pub fn set_disk_usage(&mut self, id: &str, bytes: u64) {
        if self.jobs.contains_key(id) {
            self.disk_usage.insert(id.to_string(), bytes);
        }
    }

    /// The bytes on disk of the jobs whose uploads count against `owner`'s quota.
    pub fn owner_disk_usage(&self, owner: &str) -> u64 {
        self.jobs.values().filter(|e| e.rec.owner == owner).map(|e| self.disk_usage.get(&e.rec.id).copied().unwrap_or(0)).sum()
    }

    /// What counts against `owner`'s quota now: its jobs' files and what its uploads being
    /// received have reserved.
    pub fn owner_quota_usage(&self, owner: &str) -> u64 {
        self.owner_disk_usage(owner) + self.upload_reserved.get(owner).copied().unwrap_or(0)
    }

    /// Reserves `bytes` more of `owner`'s `quota` for an upload being received, refused when its
    /// usage ([`Manager::owner_quota_usage`]) would pass the quota: checked and taken under the
    /// manager's lock, so concurrent uploads of one token cannot pass it together.
    pub fn reserve_upload(&mut self, owner: &str, bytes: u64, quota: u64) -> Result<(), MasterError> {
        let used = self.owner_quota_usage(owner);
        if used.saturating_add(bytes) > quota {
            return Err(crate::uploads::quota_error(quota, used));
        }
        *self.upload_reserved.entry(owner.to_string()).or_insert(0) += bytes;
        Ok(())
    }

    /// Gives back what an upload reserved (it ended, or its job's files now count instead).
    pub fn release_upload(&mut self, owner: &str, bytes: u64) {
        if let Some(r) = self.upload_reserved.get_mut(owner) {
            *r = r.saturating_sub(bytes);
            if *r == 0 {
                self.upload_reserved.remove(owner);
            }
        }
    }

    /// True for a job that is still queued or running.
    pub fn is_live(&self, id: &str) -> bool {
        self.jobs.get(id).is_some_and(|e| matches!(e.rec.state, StoredState::Queued | StoredState::Running))
    }
}
