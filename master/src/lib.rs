//! The render-farm master: jobs and scenes, the seed's bucket scheduler behind a gRPC service.
//!
//! [`bind`] opens the data directory (jobs under `<data-dir>/jobs/<id>/`, records in
//! `<data-dir>/master.redb`) and binds the listener; [`Master::serve`] runs the Worker and Client
//! services (token-checked), grpc.health.v1 and reflection until the shutdown future resolves.
//! The protocol and its fault-tolerance rules are described in `docs/farm.md`.

#![forbid(unsafe_code)]

pub mod bakes;
pub mod error;
pub mod failures;
pub mod files;
pub mod frames;
pub mod http;
pub mod item;
pub mod joblog;
pub mod journal;
pub mod manager;
pub mod metrics;
pub mod placement;
pub mod progress;
pub mod service;
pub mod store;
pub mod uploads;

pub use error::MasterError;
pub use manager::{SceneLoader, core_loader};

use reyes_proto::v1 as pb;
use service::{Auth, ClientService, Shared, WorkerService, lock};
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tokio_util::sync::CancellationToken;

/// TLS certificate and key (PEM files).
#[derive(Clone, Debug)]
pub struct TlsFiles {
    /// Certificate chain.
    pub cert: PathBuf,
    /// Private key.
    pub key: PathBuf,
}

/// Master settings.
#[derive(Clone)]
pub struct MasterConfig {
    /// Address to listen on (`127.0.0.1:0` picks a free port).
    pub listen: SocketAddr,
    /// Jobs and the database live here.
    pub data_dir: PathBuf,
    /// Bearer token required on the Worker and Client services, when set.
    pub token: Option<String>,
    /// TLS, when set.
    pub tls: Option<TlsFiles>,
    /// A lease whose worker sends nothing for this long is revoked.
    pub lease_timeout: Duration,
    /// A final bucket whose worker is alive but makes no progress on it for this long is
    /// re-issued (the allowance doubles each time that bucket is); `None`: never.
    pub stall_timeout: Option<Duration>,
    /// Leases a worker may hold beyond its thread slots (prefetch depth).
    pub prefetch: u32,
    /// Early start: MiB per worker thread slot for the samples of started buckets that are not
    /// ready yet (0: off).
    pub early_start_mib: u32,
    /// Upload size, concurrency and quota ([`uploads`]).
    pub uploads: uploads::UploadLimits,
    /// Ended jobs are deleted this long after their end (`--keep-jobs-days`); `None`: kept.
    pub keep_jobs: Option<Duration>,
    /// The scene parser.
    pub loader: SceneLoader,
    /// When failed buckets end a frame or bar a worker from a job.
    pub failure_limits: crate::failures::FailureLimits,
    /// The HTTP listener for `/metrics` and the web page ([`http`]), when set.
    pub http_listen: Option<SocketAddr>,
    /// HTTP/2 keepalive: a ping after this long without traffic, the connection closed when it
    /// is not answered within twice as long (default 10 s). A partition shorter than that keeps
    /// the connection: the worker's late messages then arrive and are fenced.
    pub keepalive: Duration,
    /// Frames filed into buckets at once (rendered side by side, or waiting to be written);
    /// each holds its encoded primitives in memory.
    pub max_active_frames: u32,
    /// Sharing the frame's tail: once fewer buckets than connected worker slots are left, each
    /// bucket leased is cut into this many bands of rows, each leased on its own (0 or 1: off).
    pub share_parts: u8,
}

impl std::fmt::Debug for MasterConfig {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MasterConfig")
            .field("listen", &self.listen)
            .field("data_dir", &self.data_dir)
            .field("token", &self.token.as_ref().map(|_| "<set>"))
            .field("tls", &self.tls)
            .field("lease_timeout", &self.lease_timeout)
            .field("stall_timeout", &self.stall_timeout)
            .field("prefetch", &self.prefetch)
            .field("early_start_mib", &self.early_start_mib)
            .field("failure_limits", &self.failure_limits)
            .field("http_listen", &self.http_listen)
            .field("uploads", &self.uploads)
            .field("keep_jobs", &self.keep_jobs)
            .field("keepalive", &self.keepalive)
            .field("max_active_frames", &self.max_active_frames)
            .field("share_parts", &self.share_parts)
            .finish()
    }
}

impl MasterConfig {
    /// Defaults: no token, no TLS, 10 s lease timeout, 300 s stall timeout, prefetch depth 1,
    /// 1 GiB uploads four at a time without quota, jobs kept until deleted.
    pub fn new(listen: SocketAddr, data_dir: PathBuf) -> Self {
        MasterConfig {
            listen,
            data_dir,
            token: None,
            tls: None,
            lease_timeout: Duration::from_secs(10),
            stall_timeout: Some(Duration::from_secs(300)),
            prefetch: 1,
            early_start_mib: 0,
            uploads: Default::default(),
            keep_jobs: None,
            loader: core_loader(),
            failure_limits: Default::default(),
            http_listen: None,
            keepalive: DEFAULT_KEEPALIVE,
            max_active_frames: DEFAULT_MAX_ACTIVE_FRAMES,
            share_parts: DEFAULT_SHARE_PARTS,
        }
    }
}

/// The HTTP/2 keepalive interval of masters and workers (the timeout is twice as long).
pub const DEFAULT_KEEPALIVE: Duration = Duration::from_secs(10);

/// Frames a master keeps filed at once unless told otherwise.
pub const DEFAULT_MAX_ACTIVE_FRAMES: u32 = 4;

/// Bands a bucket of the frame's tail is cut into unless told otherwise (docs/scaling.md,
/// "Session 20").
pub const DEFAULT_SHARE_PARTS: u8 = 4;

/// A bound master, not yet serving.
pub struct Master {
    listener: tokio::net::TcpListener,
    addr: SocketAddr,
    http: Option<(tokio::net::TcpListener, SocketAddr)>,
    mgr: Shared,
    cfg: MasterConfig,
}

impl std::fmt::Debug for Master {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Master").field("addr", &self.addr).finish()
    }
}

/// Opens the data directory and binds the listener.
pub async fn bind(cfg: MasterConfig) -> Result<Master, MasterError> {
    let mcfg = manager::ManagerConfig {
        data_dir: cfg.data_dir.clone(),
        lease_ttl_ms: cfg.lease_timeout.as_millis() as u64,
        stall_ttl_ms: cfg.stall_timeout.map_or(u64::MAX, |d| d.as_millis() as u64),
        prefetch: cfg.prefetch,
        early_start_mib: cfg.early_start_mib,
        loader: cfg.loader.clone(),
        failure_limits: cfg.failure_limits,
        max_active_frames: cfg.max_active_frames.max(1),
        share_parts: cfg.share_parts,
    };
    let mgr = tokio::task::spawn_blocking(move || manager::Manager::open(mcfg)).await.map_err(|e| MasterError::Store(e.to_string()))??;
    let listener = tokio::net::TcpListener::bind(cfg.listen).await.map_err(|e| MasterError::io(std::path::Path::new(&cfg.listen.to_string()), e))?;
    let addr = listener.local_addr().map_err(|e| MasterError::io(std::path::Path::new("listener"), e))?;
    let http = match cfg.http_listen {
        Some(a) => {
            let l = tokio::net::TcpListener::bind(a).await.map_err(|e| MasterError::io(std::path::Path::new(&a.to_string()), e))?;
            let bound = l.local_addr().map_err(|e| MasterError::io(std::path::Path::new("http listener"), e))?;
            Some((l, bound))
        }
        None => None,
    };
    Ok(Master { listener, addr, http, mgr: Arc::new(Mutex::new(mgr)), cfg })
}

/// Binds and serves until `shutdown` resolves.
pub async fn serve(cfg: MasterConfig, shutdown: impl Future<Output = ()> + Send + 'static) -> Result<(), MasterError> {
    bind(cfg).await?.serve(shutdown).await
}

impl Master {
    /// The bound address.
    pub fn local_addr(&self) -> SocketAddr {
        self.addr
    }

    /// The bound HTTP address (metrics and the web page), when one was asked for.
    pub fn http_addr(&self) -> Option<SocketAddr> {
        self.http.as_ref().map(|(_, a)| *a)
    }

    /// Serves until `shutdown` resolves; worker streams are closed first so the server can stop.
    pub async fn serve(self, shutdown: impl Future<Output = ()> + Send + 'static) -> Result<(), MasterError> {
        let stop = CancellationToken::new();
        let driver = tokio::spawn(run_driver(self.mgr.clone(), stop.clone()));
        if let Some(keep) = self.cfg.keep_jobs {
            tokio::spawn(service::run_retention(self.mgr.clone(), keep, stop.clone()));
        }

        let auth = Auth::new(self.cfg.token.as_deref()).with_metrics(lock(&self.mgr).metrics());
        let http = match self.http {
            Some((listener, addr)) => {
                tracing::info!(%addr, "HTTP listening (/metrics, web page)");
                Some(tokio::spawn(http::serve(listener, self.mgr.clone(), auth.clone(), stop.clone())))
            }
            None => None,
        };
        let max = reyes_proto::MAX_MESSAGE_BYTES;
        let worker = pb::worker_server::WorkerServer::new(WorkerService::new(self.mgr.clone(), stop.clone())).max_decoding_message_size(max).max_encoding_message_size(max);
        let client = pb::client_server::ClientServer::new(ClientService::new(self.mgr.clone(), uploads::Uploads::new(self.cfg.uploads), stop.clone()))
            .max_decoding_message_size(max)
            .max_encoding_message_size(max);
        let (health, health_svc) = tonic_health::server::health_reporter();
        health.set_service_status("reyes.v1.Worker", tonic_health::ServingStatus::Serving).await;
        health.set_service_status("reyes.v1.Client", tonic_health::ServingStatus::Serving).await;
        health.set_service_status("", tonic_health::ServingStatus::Serving).await;
        // v1 and v1alpha: Python's grpcio-reflection and older grpcurl speak only v1alpha.
        let reflection_builder = || {
            tonic_reflection::server::Builder::configure()
                .register_encoded_file_descriptor_set(reyes_proto::FILE_DESCRIPTOR_SET)
                .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
        };
        let reflection = reflection_builder().build_v1().map_err(|e| MasterError::Transport(e.to_string()))?;
        let reflection_v1alpha = reflection_builder().build_v1alpha().map_err(|e| MasterError::Transport(e.to_string()))?;

        let mut builder = tonic::transport::Server::builder()
            .http2_keepalive_interval(Some(self.cfg.keepalive))
            .http2_keepalive_timeout(Some(self.cfg.keepalive * 2))
            .initial_stream_window_size(reyes_proto::STREAM_WINDOW_BYTES)
            .initial_connection_window_size(reyes_proto::CONNECTION_WINDOW_BYTES)
            .max_frame_size(reyes_proto::MAX_FRAME_BYTES)
            .tcp_nodelay(true);
        if let Some(tls) = &self.cfg.tls {
            let cert = tokio::fs::read(&tls.cert).await.map_err(|e| MasterError::io(&tls.cert, e))?;
            let key = tokio::fs::read(&tls.key).await.map_err(|e| MasterError::io(&tls.key, e))?;
            let identity = tonic::transport::Identity::from_pem(cert, key);
            builder = builder.tls_config(tonic::transport::ServerTlsConfig::new().identity(identity)).map_err(|e| MasterError::Transport(e.to_string()))?;
        }
        tracing::info!(addr = %self.addr, tls = self.cfg.tls.is_some(), auth = self.cfg.token.is_some(), data_dir = %self.cfg.data_dir.display(), "master serving");
        let incoming = tonic::transport::server::TcpIncoming::from(self.listener).with_nodelay(Some(true));
        let stop2 = stop.clone();
        let result = builder
            .add_service(health_svc)
            .add_service(reflection)
            .add_service(reflection_v1alpha)
            .add_service(tonic::service::interceptor::InterceptedService::new(worker, auth.clone()))
            .add_service(tonic::service::interceptor::InterceptedService::new(client, auth))
            .serve_with_incoming_shutdown(incoming, async move {
                shutdown.await;
                tracing::info!("master shutting down");
                // End the long-lived streams, or the graceful shutdown would wait for them forever.
                stop2.cancel();
            })
            .await;
        stop.cancel();
        let _ = driver.await;
        if let Some(h) = http
            && let Ok(Err(e)) = h.await
        {
            tracing::warn!(error = %e, "HTTP listener failed");
        }
        result.map_err(|e| MasterError::Transport(e.to_string()))
    }

    /// The manager (for in-process tests and tools).
    pub fn manager(&self) -> Shared {
        self.mgr.clone()
    }
}

/// Prepares frames, writes finished ones and expires silent leases, outside the manager's lock.
async fn run_driver(mgr: Shared, stop: CancellationToken) {
    let (notify, loader) = {
        let m = lock(&mgr);
        (m.driver_notify(), m.config().loader.clone())
    };
    loop {
        // Expiry is due at the earliest lease deadline, not on a tick: an idle or trickling
        // master would otherwise wake four times a second for nothing, and on a VM each wake-up
        // costs a hundred microseconds or more (docs/scaling.md, "The master's CPU at N = 1").
        let next_expiry = {
            let mut m = lock(&mgr);
            let now = m.now_ms();
            m.expire(now);
            // A lease granted while the driver sleeps ends no sooner than one lease time from
            // now, so sleeping at most that long never misses one.
            let cap = now.saturating_add(m.config().lease_ttl_ms);
            let due = m.next_expiry_ms().map_or(cap, |d| d.min(cap));
            // `expire` revokes deadlines strictly before `now`: wake just after.
            tokio::time::Instant::now() + Duration::from_millis(due.saturating_sub(now) + 1)
        };
        // Writing and preparing run on their own tasks, so that leases of the frames being
        // rendered meanwhile still expire on time; each tells the manager (which wakes this
        // loop) when it is done.
        let finished = lock(&mgr).take_finished();
        if let Some(f) = finished {
            let mgr = mgr.clone();
            tokio::spawn(async move {
                let (job, frame, cpu) = (f.job.clone(), f.frame, f.cpu_start_ms());
                let cpu_before = manager::process_cpu_ms();
                let written = tokio::task::spawn_blocking(move || f.write()).await;
                tracing::info!(job = %job, frame, cpu_ms = manager::process_cpu_ms().saturating_sub(cpu_before), frame_cpu_ms = manager::process_cpu_ms().saturating_sub(cpu), "frame written");
                match written {
                    Ok(Ok(written)) => {
                        let mut m = lock(&mgr);
                        m.frame_warnings(&job, frame, &written.warnings);
                        m.frame_written(&job, frame, cpu, written.outputs);
                    }
                    Ok(Err(e)) => lock(&mgr).fail(&job, &e),
                    Err(e) => lock(&mgr).fail(&job, &MasterError::Io { path: "display".into(), source: std::io::Error::other(e.to_string()) }),
                }
            });
            continue;
        }
        let task = lock(&mgr).next_to_prepare();
        if let Some(task) = task {
            let (mgr, loader) = (mgr.clone(), loader.clone());
            tokio::spawn(async move {
                let job = task.job.clone();
                let span = tracing::info_span!("job", id = %job, frame = task.frame);
                let cpu_before = manager::process_cpu_ms();
                let prepared = tokio::task::spawn_blocking(move || span.in_scope(|| manager::prepare_frame(task, &loader))).await;
                tracing::info!(job = %job, cpu_ms = manager::process_cpu_ms().saturating_sub(cpu_before), "frame prepared");
                match prepared {
                    Ok(Ok(p)) => lock(&mgr).install(p),
                    Ok(Err(e)) => lock(&mgr).fail(&job, &e),
                    Err(e) => lock(&mgr).fail(&job, &MasterError::Codec(e.to_string())),
                }
            });
            continue;
        }
        tokio::select! {
            _ = notify.notified() => {}
            _ = tokio::time::sleep_until(next_expiry) => {}
            _ = stop.cancelled() => break,
        }
    }
}
