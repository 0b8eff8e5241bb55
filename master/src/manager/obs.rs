//! What the manager tells watchers beyond the gRPC API: counts for the metrics, the buckets each
//! worker holds and the active frame's pixel layout for the web page, and priority changes.

use super::Manager;
use crate::error::MasterError;
use crate::metrics::Metrics;
use crate::store::StoredState;
use reyes_proto::v1 as pb;
use reyes_sched::{BucketId, BucketState};
use std::sync::Arc;

/// Counts of the farm's state, in the order of [`crate::metrics`]' label lists.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct FarmSnapshot {
    /// Jobs: queued, running, done, failed, cancelled.
    pub jobs: [u64; 5],
    /// Buckets of the active frames: ready, waiting, leased, done.
    pub buckets: [u64; 4],
    /// Frames of queued and running jobs that are not cut into buckets yet (not prepared, or
    /// being prepared): work a worker pool should grow for before any bucket shows.
    pub pending_frames: u64,
    /// Workers: idle, busy, draining.
    pub workers: [u64; 3],
}

impl FarmSnapshot {
    /// Buckets still to hand out (ready plus waiting): the queue depth that autoscaling follows.
    pub fn queued_buckets(&self) -> u64 {
        self.buckets[0] + self.buckets[1]
    }
}

/// How the first display of a frame stores its samples, to turn a bucket's encoded pixels into
/// a preview.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PreviewFormat {
    /// Image width (the crop window's).
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// TIFF tile edge (0: plain samples).
    pub tile: u32,
    /// Bytes per sample in a tile (1, 2, or 4 for floats).
    pub tile_bytes_per_sample: u8,
    /// The quantize maximum (full intensity) of integer samples; `None` for float output.
    pub quantize_max: Option<f32>,
}

/// A connected worker and the buckets it holds on the active frame.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct WorkerBuckets {
    /// Worker id.
    pub id: u64,
    /// Asked to finish its work and leave.
    pub draining: bool,
    /// (column, row) of each bucket it holds a lease on.
    pub buckets: Vec<(u32, u32)>,
}

impl Manager {
    /// This master's metrics.
    pub fn metrics(&self) -> Arc<Metrics> {
        self.metrics.clone()
    }

    /// Counts jobs, the active frame's buckets and workers per state.
    pub fn farm_snapshot(&self) -> FarmSnapshot {
        let mut s = FarmSnapshot::default();
        for e in self.jobs.values() {
            let k = match e.rec.state {
                StoredState::Queued => 0,
                StoredState::Running => 1,
                StoredState::Done => 2,
                StoredState::Failed => 3,
                StoredState::Cancelled => 4,
            };
            s.jobs[k] += 1;
        }
        for e in self.jobs.values().filter(|e| matches!(e.rec.state, StoredState::Queued | StoredState::Running)) {
            let cut = self.active.values().filter(|a| a.job == e.rec.id).count()
                + self.finished.iter().filter(|f| f.job == e.rec.id).count()
                + self.writing.iter().filter(|(j, _)| *j == e.rec.id).count();
            s.pending_frames += u64::from(e.rec.frames.saturating_sub(e.rec.frames_done)).saturating_sub(cut as u64);
        }
        for a in self.active.values() {
            for j in 0..a.sched.ny() {
                for i in 0..a.sched.nx() {
                    let k = match a.sched.state(BucketId::new(i, j)) {
                        Ok(BucketState::Ready) => 0,
                        Ok(BucketState::Waiting) => 1,
                        Ok(BucketState::Leased(_)) => 2,
                        Ok(BucketState::Done) => 3,
                        Err(_) => continue,
                    };
                    s.buckets[k] += 1;
                }
            }
        }
        for w in self.workers.values() {
            let k = if w.draining {
                2
            } else if w.leases.is_empty() {
                0
            } else {
                1
            };
            s.workers[k] += 1;
        }
        s
    }

    /// Each connected worker with the buckets it holds on the active frames.
    pub fn worker_buckets(&self) -> Vec<WorkerBuckets> {
        self.workers
            .iter()
            .map(|(w, s)| {
                let buckets = s.leases.iter().filter_map(|(t, l)| self.active.get(t)?.sched.lease_info(*l)).map(|(b, _)| (b.i, b.j)).collect();
                WorkerBuckets { id: w.0, draining: s.draining, buckets }
            })
            .collect()
    }

    /// The preview layout of `job`'s first frame being rendered or waiting to be written
    /// (`None` when there is none, or the frame has no display).
    pub fn preview_format(&self, job: &str) -> Option<PreviewFormat> {
        let setup = match self.active.values().find(|a| a.job == job) {
            Some(a) => &a.setup,
            None => &self.finished.iter().find(|f| f.job == job)?.setup,
        };
        let d = setup.displays.first()?;
        let q = d.quantize;
        let tile_bytes_per_sample = if q.one == 0 {
            4
        } else if q.max <= 255 {
            1
        } else {
            2
        };
        let tile = if d.format == reyes_core::output::ImageFormat::Tiff { d.tile } else { 0 };
        let c = setup.camera.crop;
        Some(PreviewFormat {
            width: c[1].saturating_sub(c[0]),
            height: c[3].saturating_sub(c[2]),
            tile,
            tile_bytes_per_sample,
            quantize_max: (q.one != 0).then_some(q.max.max(1) as f32),
        })
    }

    /// Changes a job's priority; it takes effect when the next frame is chosen (a frame being
    /// rendered is not interrupted). Refused for finished jobs.
    pub fn set_priority(&mut self, id: &str, priority: i32) -> Result<pb::JobInfo, MasterError> {
        let e = self.jobs.get_mut(id).ok_or_else(|| MasterError::UnknownJob(id.to_string()))?;
        if e.rec.state.is_terminal() {
            return Err(MasterError::WrongState { id: id.to_string(), state: e.rec.state.name(), why: "a finished job's priority cannot change" });
        }
        e.rec.priority = priority;
        tracing::info!(job = id, priority, "job priority changed");
        self.persist(id);
        self.emit_state(id);
        self.job_info(id)
    }
}
