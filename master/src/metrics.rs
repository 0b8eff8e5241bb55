//! The master's Prometheus metrics (served at `/metrics` by [`crate::http`]).
//!
//! Two kinds: gauges of the farm's current state (jobs, buckets and workers per state), set from
//! a [`crate::manager::obs::FarmSnapshot`] of the manager at each scrape, and
//! counters and a histogram that the manager and the gRPC layer bump as things happen. The
//! scaling signals for KEDA/HPA are `reyes_buckets{state=~"ready|waiting"}` (buckets to hand
//! out) and `reyes_pending_frames` (frames not cut into buckets yet: a job submitted to an empty
//! farm, or the next frames of a range), see `deploy/k8s/`.

use crate::manager::obs::FarmSnapshot;
use prometheus_client::encoding::EncodeLabelSet;
use prometheus_client::metrics::counter::Counter;
use prometheus_client::metrics::family::Family;
use prometheus_client::metrics::gauge::Gauge;
use prometheus_client::metrics::histogram::{Histogram, exponential_buckets};
use prometheus_client::registry::Registry;

/// A `state` label.
#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct StateLabel {
    /// The state's name.
    pub state: &'static str,
}

/// An auth failure's reason label.
#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct AuthLabel {
    /// `missing` (no token) or `wrong` (wrong token or scheme).
    pub reason: &'static str,
    /// `grpc` or `http`.
    pub listener: &'static str,
}

/// Job states as labelled (every one is exported, zeros included, so a query never sees gaps).
pub const JOB_STATES: [&str; 5] = ["queued", "running", "done", "failed", "cancelled"];
/// Bucket states of the active frame.
pub const BUCKET_STATES: [&str; 4] = ["ready", "waiting", "leased", "done"];
/// Worker states: `busy` holds leases, `idle` holds none, `draining` asked to finish and leave.
pub const WORKER_STATES: [&str; 3] = ["idle", "busy", "draining"];

/// Every metric of one master.
#[derive(Debug)]
pub struct Metrics {
    registry: Registry,
    jobs: Family<StateLabel, Gauge>,
    buckets: Family<StateLabel, Gauge>,
    workers: Family<StateLabel, Gauge>,
    pending_frames: Gauge,
    /// Seconds a worker spent rendering each finished bucket (as it reports).
    pub bucket_seconds: Histogram,
    /// Bytes of junk (primitives passed on to later buckets) received from workers.
    pub junk_bytes: Counter,
    /// Buckets re-issued: their lease expired, failed, or its worker was lost.
    pub reissued_buckets: Counter,
    /// Leases revoked because their worker went silent or made no progress.
    pub lease_expiries: Counter,
    /// Refused requests for want of the right token.
    pub auth_failures: Family<AuthLabel, Counter>,
    /// Bytes of scene uploads received.
    pub upload_bytes: Counter,
}

impl Default for Metrics {
    fn default() -> Self {
        Self::new()
    }
}

impl Metrics {
    /// A registry with every metric, prefixed `reyes_`.
    pub fn new() -> Self {
        let mut registry = Registry::with_prefix("reyes");
        let jobs = Family::<StateLabel, Gauge>::default();
        let buckets = Family::<StateLabel, Gauge>::default();
        let workers = Family::<StateLabel, Gauge>::default();
        let pending_frames = Gauge::default();
        // 10 ms .. ~5.5 min: buckets range from trivial to heavy displacement.
        let bucket_seconds = Histogram::new(exponential_buckets(0.01, 2.0, 16));
        let (junk_bytes, reissued_buckets, lease_expiries, upload_bytes) = (Counter::default(), Counter::default(), Counter::default(), Counter::default());
        let auth_failures = Family::<AuthLabel, Counter>::default();
        registry.register("jobs", "Jobs per state", jobs.clone());
        registry.register("buckets", "Buckets of the active frame per state (ready plus waiting is the queue depth to scale on)", buckets.clone());
        registry.register("workers", "Connected workers per state", workers.clone());
        registry.register("pending_frames", "Frames of queued and running jobs not cut into buckets yet (scale on it with the ready and waiting buckets)", pending_frames.clone());
        registry.register("bucket_seconds", "Seconds a worker spent rendering a bucket", bucket_seconds.clone());
        registry.register("junk_bytes", "Bytes of junk received from workers", junk_bytes.clone());
        registry.register("reissued_buckets", "Buckets re-issued (lease expired or failed, worker lost)", reissued_buckets.clone());
        registry.register("lease_expiries", "Leases revoked because their worker went silent or stalled", lease_expiries.clone());
        registry.register("auth_failures", "Requests refused for a missing or wrong token", auth_failures.clone());
        registry.register("upload_bytes", "Bytes of scene uploads received", upload_bytes.clone());
        Metrics { registry, jobs, buckets, workers, pending_frames, bucket_seconds, junk_bytes, reissued_buckets, lease_expiries, auth_failures, upload_bytes }
    }

    /// Sets the state gauges from a snapshot of the manager.
    pub fn set_state(&self, s: &FarmSnapshot) {
        for (state, n) in JOB_STATES.iter().zip(s.jobs) {
            self.jobs.get_or_create(&StateLabel { state }).set(n as i64);
        }
        for (state, n) in BUCKET_STATES.iter().zip(s.buckets) {
            self.buckets.get_or_create(&StateLabel { state }).set(n as i64);
        }
        for (state, n) in WORKER_STATES.iter().zip(s.workers) {
            self.workers.get_or_create(&StateLabel { state }).set(n as i64);
        }
        self.pending_frames.set(s.pending_frames as i64);
    }

    /// Counts a refused request.
    pub fn auth_failed(&self, listener: &'static str, missing: bool) {
        self.auth_failures.get_or_create(&AuthLabel { reason: if missing { "missing" } else { "wrong" }, listener }).inc();
    }

    /// The OpenMetrics text of every metric.
    pub fn encode(&self) -> String {
        let mut out = String::new();
        // Writing into a String cannot fail.
        let _ = prometheus_client::encoding::text::encode(&mut out, &self.registry);
        out
    }
}
