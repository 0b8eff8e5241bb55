//! The `reyes.v1` gRPC protocol: the seed's master/worker messages (INIT, ASK_BUCKET, BUCKET,
//! ASK_PRIMS, PRIMS, JUNK, EOB, RESULT) on one bidirectional stream per worker, and the client
//! service that submits, watches and fetches jobs.
//!
//! Scene payloads are postcard-encoded `reyes-core` types in `bytes` fields ([`bytes::Bytes`]).

#![forbid(unsafe_code)]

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
/// shaders in attributes and lights, and the frame's imager shader.
pub const PROTOCOL_VERSION: u32 = 7;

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
