//! Rendering a frame, in the seed's data flow: [`setup`] is what a bucket needs from its frame
//! ([`FrameSetup`], sent to farm workers in INIT), [`routing`] files primitives into buckets and
//! forwards what spills, [`bucket`] renders one bucket ([`BucketRenderer`]), [`frame`] assembles
//! bucket results and writes the displays. The same code serves `reyes render`'s threads
//! ([`local`]) and farm workers.

pub mod bucket;
pub mod frame;
pub mod local;
pub mod routing;
pub mod setup;
pub mod stitch;
#[cfg(test)]
mod tests;

pub use bucket::{BucketRenderer, DEFER_LIMIT_BYTES, RenderScratch, RenderStats};
pub use reyes_sched::{BucketId, Part, SchedStats};
pub use routing::{BucketSink, Filing, file_prims, home_bucket, reach_rows, reaches_band};
pub use setup::{Effects, FrameSetup, FrameSpaces, RenderLimits, WorkItem};
