//! Domain errors of the master and their one mapping to gRPC status codes.

use tonic::{Code, Status};

/// Everything the master can refuse or fail at.
#[derive(Debug, thiserror::Error)]
pub enum MasterError {
    /// The scene did not parse or had errors (message carries file:line:col).
    #[error("bad scene: {0}")]
    BadScene(String),
    /// A request field is malformed (bad upload path, missing scene, unknown message order...).
    #[error("invalid request: {0}")]
    InvalidRequest(String),
    /// No job with that id.
    #[error("unknown job {0}")]
    UnknownJob(String),
    /// No referenced file with that hash, or it is gone from the master's disk.
    #[error("{0}")]
    UnknownFile(String),
    /// The upload (or one message) exceeds the configured limit.
    #[error("too large: {0}")]
    TooLarge(String),
    /// The worker's build or protocol version differs from the master's.
    #[error("worker build mismatch: {0}")]
    BuildMismatch(String),
    /// The job is not in a state that allows the request (e.g. fetching an unfinished job).
    #[error("job {id} is {state}: {why}")]
    WrongState {
        /// Job id.
        id: String,
        /// Its state.
        state: &'static str,
        /// What was asked.
        why: &'static str,
    },
    /// The job database failed.
    #[error("job database: {0}")]
    Store(String),
    /// File system failure under the data directory.
    #[error("i/o on {path}: {source}")]
    Io {
        /// File or folder.
        path: String,
        /// Cause.
        source: std::io::Error,
    },
    /// A payload could not be encoded or decoded.
    #[error("codec: {0}")]
    Codec(String),
    /// The gRPC transport failed (bind, TLS, serve).
    #[error("transport: {0}")]
    Transport(String),
    /// The master is shutting down.
    #[error("the master is shutting down")]
    ShuttingDown,
    /// A frame cannot finish: its buckets failed on too many workers, or no worker may take them.
    #[error("frame failed: {0}")]
    FrameFailed(String),
    /// Every upload slot is taken (`--max-concurrent-uploads`).
    #[error("too busy: {0}")]
    Busy(String),
    /// The submitter's token has used its disk quota.
    #[error("quota exceeded: {0}")]
    QuotaExceeded(String),
    /// The master's disk (or its file system quota) is full; `path` is the client's file name.
    #[error("the master's disk is full (while writing {path}); the submission was dropped")]
    DiskFull {
        /// The upload's file, as the client named it.
        path: String,
    },
    /// Writing an uploaded file failed otherwise; `path` is the client's file name.
    #[error("writing uploaded file {path}: {source}")]
    Upload {
        /// The upload's file, as the client named it.
        path: String,
        /// Cause.
        source: std::io::Error,
    },
    /// A job it runs after failed, was cancelled or is gone (the message names it).
    #[error("dependency failed: {0}")]
    DependencyFailed(String),
}

impl MasterError {
    /// An I/O error on `path`.
    pub fn io(path: &std::path::Path, source: std::io::Error) -> Self {
        MasterError::Io { path: path.display().to_string(), source }
    }
}

impl From<MasterError> for Status {
    fn from(e: MasterError) -> Status {
        let code = match &e {
            MasterError::BadScene(_) | MasterError::InvalidRequest(_) => Code::InvalidArgument,
            MasterError::UnknownJob(_) | MasterError::UnknownFile(_) => Code::NotFound,
            MasterError::TooLarge(_) | MasterError::Busy(_) | MasterError::QuotaExceeded(_) | MasterError::DiskFull { .. } => Code::ResourceExhausted,
            MasterError::BuildMismatch(_) | MasterError::WrongState { .. } => Code::FailedPrecondition,
            MasterError::Store(_) | MasterError::Io { .. } | MasterError::Codec(_) | MasterError::Transport(_) | MasterError::Upload { .. } => Code::Internal,
            MasterError::ShuttingDown => Code::Unavailable,
            MasterError::FrameFailed(_) | MasterError::DependencyFailed(_) => Code::Aborted,
        };
        Status::new(code, e.to_string())
    }
}

impl From<redb::Error> for MasterError {
    fn from(e: redb::Error) -> Self {
        MasterError::Store(e.to_string())
    }
}

macro_rules! store_error_from {
    ($($t:ty),*) => {$(
        impl From<$t> for MasterError {
            fn from(e: $t) -> Self {
                MasterError::Store(e.to_string())
            }
        }
    )*};
}
store_error_from!(redb::DatabaseError, redb::TransactionError, redb::TableError, redb::StorageError, redb::CommitError);

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests: a failed unwrap is a failed test
mod tests {
    use super::*;

    #[test]
    fn domain_errors_map_to_their_status_codes() {
        let cases = [
            (MasterError::BadScene("a.rib:3:7: bad".into()), Code::InvalidArgument),
            (MasterError::UnknownJob("j".into()), Code::NotFound),
            (MasterError::TooLarge("x".into()), Code::ResourceExhausted),
            (MasterError::BuildMismatch("0.1 vs 0.2".into()), Code::FailedPrecondition),
            (MasterError::Store("x".into()), Code::Internal),
            (MasterError::Busy("x".into()), Code::ResourceExhausted),
            (MasterError::QuotaExceeded("x".into()), Code::ResourceExhausted),
            (MasterError::DiskFull { path: "a.tx".into() }, Code::ResourceExhausted),
            (MasterError::Upload { path: "a.tx".into(), source: std::io::Error::other("x") }, Code::Internal),
        ];
        for (e, code) in cases {
            let s = Status::from(e);
            assert_eq!(s.code(), code, "{s:?}");
        }
        let s = Status::from(MasterError::BadScene("a.rib:3:7: bad".into()));
        assert!(s.message().contains("a.rib:3:7"));
    }
}
