//! Uploads: a submission's files stream to `<data-dir>/jobs/<id>/scene/` chunk by chunk, never
//! whole in memory, within three limits:
//!
//! - **size**: one upload may not exceed `--max-upload-mib`;
//! - **concurrency**: at most `--max-concurrent-uploads` receive at once. An upload beyond that is
//!   refused at once with RESOURCE_EXHAUSTED rather than queued: a waiting upload would hold its
//!   client's connection and file handles open with no progress to show, while a refusal tells
//!   the client to retry (`reyes submit` says so);
//! - **quota**: the files of a token's jobs still on the master (uploads and outputs) may not
//!   exceed `--upload-quota-mib`; `reyes delete` frees them. Jobs are tied to a token by a digest
//!   of it, never the token itself. An upload reserves its bytes from the quota as they arrive
//!   ([`QuotaReservation`], in steps of [`RESERVE_STEP`]), checked and taken under the manager's
//!   lock, so uploads of one token received at once cannot pass the quota together.
//!
//! A disk that fills (ENOSPC, EDQUOT) fails the submission with RESOURCE_EXHAUSTED; the partial
//! upload is removed and earlier jobs are not touched. Messages name the client's paths (the
//! upload's relative file names), never the master's.

use crate::error::MasterError;
use reyes_proto::v1 as pb;
use std::collections::BTreeSet;
use std::path::{Component, Path, PathBuf};
use std::sync::Arc;
use tokio::io::AsyncWriteExt;
use tokio::sync::{OwnedSemaphorePermit, Semaphore};
use tonic::Streaming;

/// Limits on uploads (see the module docs).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct UploadLimits {
    /// Largest accepted upload (bytes).
    pub max_bytes: u64,
    /// Uploads received at once (0: no limit).
    pub max_concurrent: u32,
    /// Bytes a token's jobs may keep on the master (0: no quota).
    pub quota_bytes: u64,
}

impl Default for UploadLimits {
    /// 1 GiB uploads, four at once, no quota.
    fn default() -> Self {
        UploadLimits { max_bytes: 1 << 30, max_concurrent: 4, quota_bytes: 0 }
    }
}

/// The admission side of the limits, shared by every submission.
#[derive(Clone, Debug)]
pub struct Uploads {
    limits: UploadLimits,
    slots: Option<Arc<Semaphore>>,
}

/// Held while an upload is received; dropping it frees its slot.
#[derive(Debug)]
pub struct UploadSlot(#[allow(dead_code)] Option<OwnedSemaphorePermit>);

impl Uploads {
    /// Admission for `limits`.
    pub fn new(limits: UploadLimits) -> Self {
        let slots = (limits.max_concurrent > 0).then(|| Arc::new(Semaphore::new(limits.max_concurrent as usize)));
        Uploads { limits, slots }
    }

    /// The limits.
    pub fn limits(&self) -> UploadLimits {
        self.limits
    }

    /// A slot for one more upload, or RESOURCE_EXHAUSTED when all are taken.
    pub fn admit(&self) -> Result<UploadSlot, MasterError> {
        match &self.slots {
            None => Ok(UploadSlot(None)),
            Some(s) => s
                .clone()
                .try_acquire_owned()
                .map(|p| UploadSlot(Some(p)))
                .map_err(|_| MasterError::Busy(format!("{} uploads are already being received (--max-concurrent-uploads); retry shortly", self.limits.max_concurrent))),
        }
    }

    /// How many bytes this upload may bring, for an owner whose jobs take `used` bytes now, and
    /// the error to give beyond it.
    pub fn budget(&self, used: u64) -> Result<(u64, Budget), MasterError> {
        let q = self.limits.quota_bytes;
        if q == 0 || self.limits.max_bytes <= q.saturating_sub(used) {
            return Ok((self.limits.max_bytes, Budget::Size(self.limits.max_bytes)));
        }
        if used >= q {
            return Err(quota_error(q, used));
        }
        Ok((q - used, Budget::Quota { quota: q, used }))
    }
}

/// Which limit bounds an upload.
#[derive(Clone, Copy, Debug)]
pub enum Budget {
    /// `--max-upload-mib`.
    Size(u64),
    /// The token's quota, of which `used` bytes are taken.
    Quota {
        /// The quota.
        quota: u64,
        /// Taken by the token's jobs before this upload.
        used: u64,
    },
}

/// The error for a quota of which `used` bytes are taken (kept or being uploaded).
pub(crate) fn quota_error(quota: u64, used: u64) -> MasterError {
    MasterError::QuotaExceeded(format!(
        "this token's jobs keep or are uploading {used} bytes on the master, and its quota is {quota} bytes (--upload-quota-mib); delete finished jobs with `reyes delete`"
    ))
}

/// Quota bytes an upload reserves at a time (fewer lock round trips than one per chunk).
pub const RESERVE_STEP: u64 = 8 << 20;

/// The part of its token's quota an upload being received holds
/// ([`Manager::reserve_upload`](crate::manager::Manager::reserve_upload)); given back when
/// dropped, or [`settled`](QuotaReservation::settle) when the job is added and its files count
/// instead.
pub struct QuotaReservation {
    mgr: crate::service::Shared,
    owner: String,
    /// 0: no quota (nothing is reserved).
    quota: u64,
    held: u64,
}

impl std::fmt::Debug for QuotaReservation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("QuotaReservation").field("owner", &self.owner).field("quota", &self.quota).field("held", &self.held).finish()
    }
}

impl QuotaReservation {
    /// Nothing reserved yet, for `owner`'s uploads under `quota` (0: none).
    pub fn new(mgr: crate::service::Shared, owner: String, quota: u64) -> Self {
        QuotaReservation { mgr, owner, quota, held: 0 }
    }

    /// Makes sure `total` bytes are reserved, reserving up to [`RESERVE_STEP`] ahead but never
    /// beyond `cap` (the upload's budget).
    pub fn cover(&mut self, total: u64, cap: u64) -> Result<(), MasterError> {
        if self.quota == 0 || total <= self.held {
            return Ok(());
        }
        let want = total.max(self.held.saturating_add(RESERVE_STEP)).min(cap.max(total)) - self.held;
        crate::service::lock(&self.mgr).reserve_upload(&self.owner, want, self.quota)?;
        self.held += want;
        Ok(())
    }

    /// Hands the reservation back inside the manager's lock, as the job's files start to count.
    pub fn settle(&mut self, m: &mut crate::manager::Manager) {
        m.release_upload(&self.owner, self.held);
        self.held = 0;
    }
}

impl Drop for QuotaReservation {
    fn drop(&mut self) {
        if self.held > 0 {
            crate::service::lock(&self.mgr).release_upload(&self.owner, self.held);
        }
    }
}

impl Budget {
    fn exceeded(self) -> MasterError {
        match self {
            Budget::Size(max) => MasterError::TooLarge(format!("upload exceeds {max} bytes")),
            Budget::Quota { quota, used } => quota_error(quota, used),
        }
    }
}

/// The quota owner of a request: a digest of its bearer credentials (empty without any). Only
/// the digest is stored, so the job database never holds a token.
pub fn owner_of(metadata: &tonic::metadata::MetadataMap) -> String {
    let Some(value) = metadata.get("authorization") else { return String::new() };
    // The credentials only: the scheme's spelling ("Bearer", "bearer") does not change the owner.
    let v = value.as_bytes();
    let credentials = v.iter().position(|&b| b == b' ').map_or(v, |sp| v[sp..].trim_ascii());
    let d = ring::digest::digest(&ring::digest::SHA256, credentials);
    let hex: String = d.as_ref()[..8].iter().map(|b| format!("{b:02x}")).collect();
    format!("sha256:{hex}")
}

/// Checks an upload path: relative, only normal components (no `..`, no root, no prefix).
pub fn safe_relative(path: &str) -> Result<PathBuf, MasterError> {
    let p = Path::new(path);
    if path.is_empty() || path.contains('\\') || path.chars().any(char::is_control) {
        return Err(MasterError::InvalidRequest(format!("bad upload path {path:?}")));
    }
    let mut out = PathBuf::new();
    for c in p.components() {
        match c {
            Component::Normal(n) => out.push(n),
            Component::CurDir => {}
            _ => return Err(MasterError::InvalidRequest(format!("upload path {path:?} must be relative and stay inside the scene folder"))),
        }
    }
    if out.as_os_str().is_empty() {
        return Err(MasterError::InvalidRequest(format!("bad upload path {path:?}")));
    }
    Ok(out)
}

/// An I/O failure on the upload's file `client_path` (the client's name for it): a full disk or
/// quota is RESOURCE_EXHAUSTED, anything else internal; neither names the master's folders.
pub fn upload_io(client_path: &str, e: std::io::Error) -> MasterError {
    const ENOSPC: i32 = 28;
    const EDQUOT: i32 = 122;
    let full = matches!(e.kind(), std::io::ErrorKind::StorageFull | std::io::ErrorKind::QuotaExceeded) || matches!(e.raw_os_error(), Some(ENOSPC | EDQUOT));
    if full { MasterError::DiskFull { path: client_path.to_string() } } else { MasterError::Upload { path: client_path.to_string(), source: e } }
}

/// Receives the chunks of an upload into `scene_dir`, at most `budget.0` bytes; returns the job
/// spec and the bytes received. Each chunk is written before the next is read, so memory holds
/// one chunk (and the transport's window) whatever the upload's size.
pub async fn receive(
    stream: &mut Streaming<pb::SubmitChunk>,
    scene_dir: &Path,
    budget: (u64, Budget),
    reservation: &mut QuotaReservation,
) -> Result<(pb::JobSpec, u64), MasterError> {
    let (max_bytes, limit) = budget;
    let mut spec = None;
    let mut current: Option<(String, tokio::fs::File)> = None;
    let mut seen = BTreeSet::new();
    let mut total = 0u64;
    while let Some(chunk) = stream.message().await.map_err(|s| MasterError::InvalidRequest(format!("the upload stream broke: {}", s.message())))? {
        if let Some(s) = chunk.spec {
            if spec.is_some() {
                return Err(MasterError::InvalidRequest("the job spec must come once, first".into()));
            }
            spec = Some(s);
        } else if spec.is_none() {
            return Err(MasterError::InvalidRequest("the first chunk must carry the job spec".into()));
        }
        total += chunk.data.len() as u64;
        if total > max_bytes {
            return Err(limit.exceeded());
        }
        reservation.cover(total, max_bytes)?;
        if !chunk.path.is_empty() && current.as_ref().is_none_or(|(p, _)| *p != chunk.path) {
            let rel = safe_relative(&chunk.path)?;
            if !seen.insert(rel.clone()) {
                return Err(MasterError::InvalidRequest(format!("file {:?} uploaded twice", chunk.path)));
            }
            if let Some((name, f)) = current.take() {
                finish_file(&name, f).await?;
            }
            let full = scene_dir.join(&rel);
            if let Some(parent) = full.parent() {
                tokio::fs::create_dir_all(parent).await.map_err(|e| upload_io(&chunk.path, e))?;
            }
            let f = tokio::fs::File::create(&full).await.map_err(|e| upload_io(&chunk.path, e))?;
            current = Some((chunk.path.clone(), f));
        }
        if !chunk.data.is_empty() {
            let Some((name, f)) = current.as_mut() else {
                return Err(MasterError::InvalidRequest("file data before any file path".into()));
            };
            f.write_all(&chunk.data).await.map_err(|e| upload_io(name, e))?;
        }
    }
    if let Some((name, f)) = current.take() {
        finish_file(&name, f).await?;
    }
    let spec = spec.ok_or_else(|| MasterError::InvalidRequest("empty upload".into()))?;
    Ok((spec, total))
}

/// Flushes a received file and syncs it: a full disk shows here at the latest, and a job is
/// only accepted with its files on disk.
async fn finish_file(name: &str, mut f: tokio::fs::File) -> Result<(), MasterError> {
    f.flush().await.map_err(|e| upload_io(name, e))?;
    f.sync_data().await.map_err(|e| upload_io(name, e))
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests: a failed unwrap is a failed test
mod tests {
    use super::*;

    #[test]
    fn upload_paths_must_stay_inside_the_scene_folder() {
        assert_eq!(safe_relative("a/b.rib").unwrap(), PathBuf::from("a/b.rib"));
        assert_eq!(safe_relative("./a.rib").unwrap(), PathBuf::from("a.rib"));
        for bad in ["", "/etc/passwd", "../x.rib", "a/../../x", "a\\..\\b", ".", "a\0b.rib", "x\n.rib"] {
            assert!(safe_relative(bad).is_err(), "{bad:?} accepted");
        }
    }

    #[test]
    fn uploads_beyond_the_concurrency_limit_are_refused_until_a_slot_frees() {
        let u = Uploads::new(UploadLimits { max_bytes: 10, max_concurrent: 2, quota_bytes: 0 });
        let a = u.admit().unwrap();
        let _b = u.admit().unwrap();
        let refused = u.admit().unwrap_err();
        assert_eq!(tonic::Status::from(refused).code(), tonic::Code::ResourceExhausted);
        drop(a);
        assert!(u.admit().is_ok());
    }

    #[test]
    fn the_quota_bounds_an_upload_by_what_the_token_keeps_already() {
        let u = Uploads::new(UploadLimits { max_bytes: 100, max_concurrent: 0, quota_bytes: 150 });
        assert_eq!(u.budget(0).unwrap().0, 100, "the size limit is tighter");
        assert_eq!(u.budget(120).unwrap().0, 30);
        assert_eq!(tonic::Status::from(u.budget(150).unwrap_err()).code(), tonic::Code::ResourceExhausted);
    }

    #[test]
    fn a_full_disk_is_resource_exhausted_and_names_the_clients_file() {
        let e = upload_io("tex/big.tx", std::io::Error::from_raw_os_error(28));
        let s = tonic::Status::from(e);
        assert_eq!(s.code(), tonic::Code::ResourceExhausted);
        assert!(s.message().contains("tex/big.tx"), "{s:?}");
        let other = tonic::Status::from(upload_io("a.rib", std::io::Error::from_raw_os_error(13)));
        assert_eq!(other.code(), tonic::Code::Internal);
        assert!(other.message().contains("a.rib"));
    }

    #[test]
    fn the_owner_is_a_digest_of_the_token_never_the_token() {
        let mut m = tonic::metadata::MetadataMap::new();
        assert_eq!(owner_of(&m), "");
        m.insert("authorization", "Bearer s3cret".parse().unwrap());
        let o = owner_of(&m);
        assert!(o.starts_with("sha256:") && !o.contains("s3cret"));
        assert_eq!(o, owner_of(&m));
    }
}
