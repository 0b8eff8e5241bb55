//! The `reyes.v1` gRPC protocol: the seed's master/worker messages (INIT, ASK_BUCKET, BUCKET,
//! ASK_PRIMS, PRIMS, JUNK, EOB, RESULT) on one bidirectional stream per worker, and the client
//! service that submits, watches and fetches jobs.
//!
//! Scene payloads are postcard-encoded `reyes-core` types in `bytes` fields ([`bytes::Bytes`]).

#![forbid(unsafe_code)]

pub mod codec;

/// Generated messages and services of package `reyes.v1`.
#[allow(missing_docs, clippy::all)]
pub mod v1 {
    tonic::include_proto!("reyes.v1");
}

/// The encoded file descriptor set of `reyes.v1`, for tonic-reflection.
pub const FILE_DESCRIPTOR_SET: &[u8] = include_bytes!(concat!(env!("OUT_DIR"), "/reyes_descriptor.bin"));

/// Wire protocol version: a worker whose version differs is refused with FAILED_PRECONDITION.
/// It covers the postcard payloads too (work items, frame setup, pixels, stats), whose layout
/// the crate version does not pin: 4 added the micropolygon numbering of forwarded grid pieces
/// and the forwarded-micropolygon count of the render stats; 5 the level-of-detail window and
/// solid leaf of attributes and shaded grids, the frame's solids in the hider settings, and the
/// level-of-detail and solids effects; 6 the shadow lookups of lights, the frame's shadow maps
/// and bias, depth-map displays and the shadows effect; 7 the worker's Failed message, compiled
/// shaders in attributes and lights, and the frame's imager shader; 8 the file manifest of INIT
/// and the FetchFile call (content-addressed textures); 9 the frame's shadow-map files, and
/// INIT leaving out shadow maps the worker fetches by hash (textures fetched on first lookup);
/// 10 the bucket part of BUCKET (a shared bucket's band of rows); 11 the rows a JUNK item can
/// reach (bands are sent only what reaches their rows) and BAND (the last band of a shared bucket
/// joins it); 12 JOIN and JOINED (a worker joins the bands of a shared bucket the master would);
/// 13 user options of the frame setup and user attributes (RSL `option()`/`attribute()`);
/// 14 BAKED (a lease's `bake3d()`/`bake()` batches, gathered by the master).
pub const PROTOCOL_VERSION: u32 = 14;

/// Build id exchanged at registration: the crate version and a hash of the sources that define
/// the protocol, the payloads and how they are rendered (proto/build.rs), so builds with the same
/// version but different code refuse each other.
pub const BUILD_VERSION: &str = concat!(env!("CARGO_PKG_VERSION"), "+src.", env!("REYES_SOURCE_HASH"));

/// Largest gRPC message either side accepts (bytes). Batches are cut well below it.
pub const MAX_MESSAGE_BYTES: usize = 64 * 1024 * 1024;

/// Target size of one PRIMS or JUNK batch (bytes).
pub const BATCH_BYTES: usize = 1024 * 1024;

/// HTTP/2 frame size both ends accept: a whole batch fits in one DATA frame, so a batch is
/// written and read in one piece rather than as 64 frames of the default 16 KiB.
pub const MAX_FRAME_BYTES: u32 = 1024 * 1024;
/// HTTP/2 flow-control window per stream: a few batches in flight before the sender waits.
pub const STREAM_WINDOW_BYTES: u32 = 4 * 1024 * 1024;
/// HTTP/2 flow-control window per connection.
pub const CONNECTION_WINDOW_BYTES: u32 = 8 * 1024 * 1024;

pub use bytes;

/// Largest BAKED payload (bytes, about): a lease's baked points are cut into pieces of this
/// size, well below [`MAX_MESSAGE_BYTES`] whatever a bucket bakes.
pub const BAKED_CHUNK_BYTES: usize = 1024 * 1024;

/// Largest FetchFile chunk (bytes).
pub const FILE_CHUNK_BYTES: usize = 1024 * 1024;

/// A job state's name as the CLI, the logs and the web page print it.
pub fn job_state_name(state: i32) -> &'static str {
    match v1::JobState::try_from(state) {
        Ok(v1::JobState::Queued) => "queued",
        Ok(v1::JobState::Running) => "running",
        Ok(v1::JobState::Done) => "done",
        Ok(v1::JobState::Failed) => "failed",
        Ok(v1::JobState::Cancelled) => "cancelled",
        _ => "unknown",
    }
}

/// The content address of a referenced file: SHA-256 of its bytes, lowercase hex.
pub fn sha256_hex(mut reader: impl std::io::Read) -> std::io::Result<String> {
    use sha2::Digest;
    let mut hasher = sha2::Sha256::new();
    let mut buf = vec![0u8; 256 * 1024];
    loop {
        let n = reader.read(&mut buf)?;
        if n == 0 {
            break;
        }
        hasher.update(&buf[..n]);
    }
    Ok(hex(&hasher.finalize()))
}

/// An incremental [`sha256_hex`], for bytes that arrive in chunks.
#[derive(Default)]
pub struct Sha256Hex(sha2::Sha256);

impl Sha256Hex {
    /// Adds bytes.
    pub fn update(&mut self, data: &[u8]) {
        sha2::Digest::update(&mut self.0, data);
    }
    /// The hex digest of everything added.
    pub fn finish(self) -> String {
        hex(&sha2::Digest::finalize(self.0))
    }
}

fn hex(bytes: &[u8]) -> String {
    use std::fmt::Write;
    bytes.iter().fold(String::with_capacity(bytes.len() * 2), |mut s, b| {
        let _ = write!(s, "{b:02x}");
        s
    })
}

/// Whether `s` looks like a [`sha256_hex`] digest (so it can name a cache file safely).
pub fn is_sha256_hex(s: &str) -> bool {
    s.len() == 64 && s.bytes().all(|b| b.is_ascii_digit() || (b'a'..=b'f').contains(&b))
}

#[cfg(test)]
mod tests {
    #[test]
    fn sha256_of_abc_is_the_standard_digest() {
        let d = super::sha256_hex(&b"abc"[..]).unwrap_or_default();
        assert_eq!(d, "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
        let mut inc = super::Sha256Hex::default();
        inc.update(b"a");
        inc.update(b"bc");
        assert_eq!(inc.finish(), d);
        assert!(super::is_sha256_hex(&d));
        assert!(!super::is_sha256_hex("../etc/passwd"));
    }
}
