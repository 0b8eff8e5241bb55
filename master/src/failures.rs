//! Failures end: the retry budget of each bucket and the blocklist of each job.
//!
//! A bucket fails when its worker says it cannot render it (`Failed`), sends junk or pixels that
//! do not decode or fit, dies holding it, or stalls on it. The bucket is re-issued, to another
//! worker when one can take it; once it has failed on [`FailureLimits::bucket_attempts`]
//! distinct workers the frame fails with every reason collected, and the job with it, so the
//! queue moves on. A worker that fails [`FailureLimits::worker_failures`] buckets of a job gets
//! no more of that job's buckets (`reyes workers` lists it); when every connected worker is
//! blocklisted the job fails too, rather than wait for a worker that may never come.

use reyes_sched::{BucketId, WorkerId};
use std::collections::{BTreeMap, HashMap};

/// How many failures end a frame or bar a worker.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FailureLimits {
    /// Distinct workers a bucket may fail on before its frame fails.
    pub bucket_attempts: u32,
    /// Buckets of one job a worker may fail before it is blocklisted for the job.
    pub worker_failures: u32,
}

impl Default for FailureLimits {
    fn default() -> Self {
        FailureLimits { bucket_attempts: 3, worker_failures: 3 }
    }
}

/// One failure, as the job's error message tells it.
#[derive(Clone, Debug, PartialEq, Eq)]
struct Failure {
    worker: WorkerId,
    worker_name: String,
    reason: String,
}

/// What a recorded failure leads to.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Outcome {
    /// The frame cannot finish: its error message, with every failure of the bucket.
    pub frame_fails: Option<String>,
    /// The worker was blocklisted for the job by this failure.
    pub newly_blocklisted: bool,
}

/// The failures of one job.
#[derive(Debug, Default)]
pub struct JobFailures {
    /// Per (frame, bucket): its failures, oldest first.
    buckets: HashMap<(u32, BucketId), Vec<Failure>>,
    /// Failed buckets per worker.
    per_worker: HashMap<WorkerId, u32>,
    /// Blocklisted workers, with their names.
    blocklisted: BTreeMap<WorkerId, String>,
}

impl JobFailures {
    /// Records that `bucket` of `frame` failed on `worker` for `reason`.
    pub fn record(&mut self, limits: FailureLimits, frame: u32, bucket: BucketId, worker: WorkerId, worker_name: &str, reason: String) -> Outcome {
        let list = self.buckets.entry((frame, bucket)).or_default();
        list.push(Failure { worker, worker_name: worker_name.to_string(), reason });
        let mut distinct: Vec<WorkerId> = list.iter().map(|f| f.worker).collect();
        distinct.sort_unstable();
        distinct.dedup();
        let frame_fails = (distinct.len() as u32 >= limits.bucket_attempts.max(1)).then(|| {
            // The same failure on the same worker is told once, with its count.
            let mut told: Vec<(&Failure, u32)> = Vec::new();
            for f in list.iter() {
                match told.iter_mut().find(|(t, _)| t.worker == f.worker && t.reason == f.reason) {
                    Some((_, n)) => *n += 1,
                    None => told.push((f, 1)),
                }
            }
            let reasons: Vec<String> = told
                .iter()
                .map(|(f, n)| format!("on worker {} ({}){}: {}", f.worker.0, f.worker_name, if *n > 1 { format!(" {n} times") } else { String::new() }, f.reason))
                .collect();
            format!("bucket {bucket} of frame {frame} failed on {} workers: {}", distinct.len(), reasons.join("; "))
        });
        let count = self.per_worker.entry(worker).or_default();
        *count += 1;
        let newly_blocklisted = *count >= limits.worker_failures.max(1) && !self.blocklisted.contains_key(&worker);
        if newly_blocklisted {
            self.blocklisted.insert(worker, worker_name.to_string());
        }
        Outcome { frame_fails, newly_blocklisted }
    }

    /// The worker failed this bucket before: give it to another worker if one can take it.
    pub fn failed_on(&self, frame: u32, bucket: BucketId, worker: WorkerId) -> bool {
        self.buckets.get(&(frame, bucket)).is_some_and(|l| l.iter().any(|f| f.worker == worker))
    }

    /// Whether any bucket of `frame` has failed (the dispatcher then looks at each bucket).
    pub fn any_in_frame(&self, frame: u32) -> bool {
        self.buckets.keys().any(|(f, _)| *f == frame)
    }

    /// The worker may take none of this job's buckets.
    pub fn is_blocklisted(&self, worker: WorkerId) -> bool {
        self.blocklisted.contains_key(&worker)
    }

    /// Every failure recorded, for a job that cannot go on.
    pub fn summary(&self) -> String {
        let mut all: Vec<String> = self
            .buckets
            .iter()
            .flat_map(|((frame, b), l)| l.iter().map(move |f| format!("bucket {b} of frame {frame} on worker {} ({}): {}", f.worker.0, f.worker_name, f.reason)))
            .collect();
        all.sort();
        all.join("; ")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_bucket_fails_its_frame_only_on_distinct_workers() {
        let limits = FailureLimits { bucket_attempts: 3, worker_failures: 10 };
        let mut f = JobFailures::default();
        let b = BucketId::new(1, 2);
        for _ in 0..5 {
            assert_eq!(f.record(limits, 0, b, WorkerId(1), "a", "boom".into()).frame_fails, None, "one worker, however often");
        }
        assert_eq!(f.record(limits, 0, b, WorkerId(2), "b", "bang".into()).frame_fails, None);
        let out = f.record(limits, 0, b, WorkerId(3), "c", "crash".into());
        let msg = out.frame_fails.expect("three distinct workers");
        for part in ["bucket B(1,2)", "frame 0", "worker 1 (a) 5 times: boom", "bang", "crash", "worker 3 (c)"] {
            assert!(msg.contains(part), "{part:?} missing from {msg}");
        }
        assert!(f.failed_on(0, b, WorkerId(2)) && !f.failed_on(1, b, WorkerId(2)) && !f.failed_on(0, BucketId::new(0, 0), WorkerId(2)));
    }

    #[test]
    fn a_worker_is_blocklisted_once_after_its_kth_failure() {
        let limits = FailureLimits { bucket_attempts: 3, worker_failures: 2 };
        let mut f = JobFailures::default();
        assert!(!f.record(limits, 0, BucketId::new(0, 0), WorkerId(7), "w", "x".into()).newly_blocklisted);
        assert!(!f.is_blocklisted(WorkerId(7)));
        assert!(f.record(limits, 0, BucketId::new(1, 0), WorkerId(7), "w", "y".into()).newly_blocklisted);
        assert!(f.is_blocklisted(WorkerId(7)));
        assert!(!f.record(limits, 1, BucketId::new(1, 0), WorkerId(7), "w", "z".into()).newly_blocklisted, "reported once");
        assert!(f.summary().contains("frame 1") && f.summary().contains("z"));
    }
}
