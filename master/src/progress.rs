//! A job's rendering rate and ETA, from the buckets' measured completion times (the last
//! [`WINDOW`] buckets), not from the time since submission, which counts parsing and queueing
//! and made early ETAs far off.

use std::collections::VecDeque;

/// Buckets the rate is measured over.
pub const WINDOW: usize = 64;
/// Fewer completions than this give no rate (and no ETA) yet.
pub const MIN_SAMPLES: usize = 3;

/// Completion times of a job's recent buckets.
#[derive(Clone, Debug, Default)]
pub struct BucketRate {
    job: String,
    done_ms: VecDeque<u64>,
}

impl BucketRate {
    /// Records a bucket of `job` finished at `now_ms` (monotonic); another job starts afresh.
    pub fn record(&mut self, job: &str, now_ms: u64) {
        if self.job != job {
            self.job = job.to_string();
            self.done_ms.clear();
        }
        if self.done_ms.len() == WINDOW {
            self.done_ms.pop_front();
        }
        self.done_ms.push_back(now_ms);
    }

    /// Buckets per second over the window (0 while unknown).
    pub fn per_second(&self) -> f64 {
        let (Some(first), Some(last)) = (self.done_ms.front(), self.done_ms.back()) else { return 0.0 };
        if self.done_ms.len() < MIN_SAMPLES || last <= first {
            return 0.0;
        }
        (self.done_ms.len() - 1) as f64 * 1000.0 / (last - first) as f64
    }

    /// Milliseconds to render `remaining` buckets at the measured rate (0 while unknown).
    pub fn eta_ms(&self, remaining: u64) -> u64 {
        let rate = self.per_second();
        if rate > 0.0 { (remaining as f64 / rate * 1000.0) as u64 } else { 0 }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_rate_is_measured_over_recent_buckets_only() {
        let mut r = BucketRate::default();
        r.record("job-1", 10_000);
        r.record("job-1", 10_500);
        assert_eq!(r.eta_ms(10), 0, "too few buckets to tell");
        r.record("job-1", 11_000);
        assert!((r.per_second() - 2.0).abs() < 1e-9, "{}", r.per_second());
        assert_eq!(r.eta_ms(10), 5000);
        // A long wait before the first bucket (parsing, queueing) does not count: only the gaps
        // between finished buckets do.
        for k in 0..WINDOW as u64 {
            r.record("job-1", 20_000 + k * 100);
        }
        assert!((r.per_second() - 10.0).abs() < 1e-9, "{}", r.per_second());
        r.record("job-2", 50_000);
        assert_eq!(r.per_second(), 0.0, "a new job starts afresh");
    }
}
