//! The master's HTTP listener (`reyes master --http-listen ADDR`): Prometheus metrics at
//! `/metrics`, and a small web page at `/` showing jobs, workers with their buckets and a live
//! mosaic of the running frame, with cancel and priority buttons.
//!
//! Reading (metrics, the page, `/api/jobs`, `/api/workers`, the event stream) needs no token,
//! as a scrape target usually does not; changing a job (cancel, priority) needs the master's
//! token as `Authorization: Bearer`, checked as on gRPC ([`Auth`]). The mosaic is fed by
//! `/api/jobs/{id}/events`, server-sent events made from the same job events as WatchJob, with
//! each finished bucket's pixels as 8-bit RGBA ([`preview`]).

pub mod preview;

use crate::manager::obs::PreviewFormat;
use crate::service::{Auth, PixelWatch, Shared, lock};
use axum::Json;
use axum::extract::{ConnectInfo, Path, State};
use axum::http::{HeaderMap, StatusCode, header};
use axum::response::sse::{Event as SseEvent, KeepAlive, Sse};
use axum::response::{Html, IntoResponse, Response};
use axum::routing::{get, post};
use base64::Engine;
use reyes_proto::v1 as pb;
use serde_json::{Value, json};
use std::convert::Infallible;
use std::net::SocketAddr;
use std::time::Duration;
use tokio_stream::StreamExt;
use tokio_stream::wrappers::ReceiverStream;
use tokio_util::sync::CancellationToken;

/// The page: plain HTML and JavaScript, no build step.
const PAGE: &str = include_str!("page.html");

#[derive(Clone)]
struct AppState {
    mgr: Shared,
    auth: Auth,
    stop: CancellationToken,
}

/// Serves the HTTP listener until `stop` is cancelled.
pub async fn serve(listener: tokio::net::TcpListener, mgr: Shared, auth: Auth, stop: CancellationToken) -> std::io::Result<()> {
    let app = axum::Router::new()
        .route("/", get(|| async { Html(PAGE) }))
        .route("/metrics", get(metrics))
        .route("/api/jobs", get(jobs))
        .route("/api/workers", get(workers))
        .route("/api/jobs/{id}/events", get(events))
        .route("/api/jobs/{id}/cancel", post(cancel))
        .route("/api/jobs/{id}/priority", post(priority))
        .with_state(AppState { mgr, auth, stop: stop.clone() });
    axum::serve(listener, app.into_make_service_with_connect_info::<SocketAddr>()).with_graceful_shutdown(stop.cancelled_owned()).await
}

async fn metrics(State(s): State<AppState>) -> impl IntoResponse {
    let m = {
        let g = lock(&s.mgr);
        let snapshot = g.farm_snapshot();
        let m = g.metrics();
        m.set_state(&snapshot);
        m
    };
    ([(header::CONTENT_TYPE, "application/openmetrics-text; version=1.0.0; charset=utf-8")], m.encode())
}

use reyes_proto::job_state_name as state_name;

fn job_json(j: &pb::JobInfo) -> Value {
    json!({
        "id": j.id, "name": j.name, "state": state_name(j.state), "priority": j.priority,
        "frames": j.frames, "frames_done": j.frames_done, "buckets_done": j.buckets_done,
        "buckets_total": j.buckets_total, "outputs": j.outputs, "error": j.error,
    })
}

async fn jobs(State(s): State<AppState>) -> Json<Value> {
    let jobs = lock(&s.mgr).list_jobs();
    Json(Value::Array(jobs.iter().map(job_json).collect()))
}

async fn workers(State(s): State<AppState>) -> Json<Value> {
    let (infos, buckets) = {
        let m = lock(&s.mgr);
        let now = m.now_ms();
        (m.list_workers(now), m.worker_buckets())
    };
    let list = infos
        .iter()
        .map(|w| {
            let b = buckets.iter().find(|b| b.id == w.id);
            json!({
                "id": w.id, "name": w.name, "slots": w.slots, "leases": w.leases,
                "buckets_done": w.buckets_done, "draining": b.is_some_and(|b| b.draining),
                "buckets": b.map(|b| b.buckets.iter().map(|(i, j)| [*i, *j]).collect::<Vec<_>>()).unwrap_or_default(),
                "blocklisted_jobs": w.blocklisted_jobs,
            })
        })
        .collect();
    Json(Value::Array(list))
}

fn refuse(status: StatusCode, why: impl Into<String>) -> Response {
    (status, Json(json!({ "error": why.into() }))).into_response()
}

/// The token check for requests that change a job.
fn authorize(s: &AppState, headers: &HeaderMap, peer: SocketAddr) -> Result<(), Response> {
    s.auth.check(headers.get(header::AUTHORIZATION).map(|v| v.as_bytes()), &peer.to_string(), "http").map_err(|why| refuse(StatusCode::UNAUTHORIZED, why))
}

fn job_result(r: Result<pb::JobInfo, crate::MasterError>) -> Response {
    match r {
        Ok(info) => Json(job_json(&info)).into_response(),
        Err(e @ crate::MasterError::UnknownJob(_)) => refuse(StatusCode::NOT_FOUND, e.to_string()),
        Err(e) => refuse(StatusCode::CONFLICT, e.to_string()),
    }
}

async fn cancel(State(s): State<AppState>, ConnectInfo(peer): ConnectInfo<SocketAddr>, Path(id): Path<String>, headers: HeaderMap) -> Response {
    if let Err(r) = authorize(&s, &headers, peer) {
        return r;
    }
    tracing::info!(job = %id, %peer, "cancel requested over HTTP");
    job_result(lock(&s.mgr).cancel(&id))
}

/// Body of a priority change.
#[derive(serde::Deserialize)]
struct PriorityBody {
    priority: i32,
}

async fn priority(
    State(s): State<AppState>,
    ConnectInfo(peer): ConnectInfo<SocketAddr>,
    Path(id): Path<String>,
    headers: HeaderMap,
    body: Result<Json<PriorityBody>, axum::extract::rejection::JsonRejection>,
) -> Response {
    if let Err(r) = authorize(&s, &headers, peer) {
        return r;
    }
    let body = match body {
        Ok(Json(b)) => b,
        Err(e) => return refuse(StatusCode::BAD_REQUEST, format!("expected a JSON body {{\"priority\": N}}: {e}")),
    };
    job_result(lock(&s.mgr).set_priority(&id, body.priority))
}

/// The JSON of one job event for the page; `fmt` is the frame's preview layout, looked up once
/// per frame.
fn event_json(mgr: &Shared, job: &str, ev: &pb::job_event::Event, fmt: &mut Option<(u32, PreviewFormat)>) -> (&'static str, Value) {
    match ev {
        pb::job_event::Event::State(info) => ("state", job_json(info)),
        pb::job_event::Event::Progress(p) => ("progress", json!({ "frame": p.frame, "buckets_done": p.buckets_done, "buckets_total": p.buckets_total, "eta_ms": p.eta_ms })),
        pb::job_event::Event::Bucket(b) => {
            if fmt.is_none_or(|(frame, _)| frame != b.frame)
                && let Some(f) = lock(mgr).preview_format(job)
            {
                *fmt = Some((b.frame, f));
            }
            let layout = fmt.filter(|(frame, _)| *frame == b.frame).map(|(_, f)| f);
            let mut v = json!({
                "frame": b.frame, "i": b.i, "j": b.j, "x0": b.x0, "y0": b.y0, "width": b.width, "height": b.height,
                "worker": b.worker, "image_width": layout.map(|f| f.width), "image_height": layout.map(|f| f.height),
            });
            match preview::bucket_rgba(&b.pixels, layout) {
                Ok((_, rgba)) => v["rgba"] = Value::String(base64::engine::general_purpose::STANDARD.encode(rgba)),
                Err(e) => v["preview_error"] = Value::String(e.to_string()),
            }
            ("bucket", v)
        }
        pb::job_event::Event::Log(l) => ("log", json!({ "seq": l.seq, "time_ms": l.time_ms, "level": l.level, "text": l.text })),
    }
}

async fn events(State(s): State<AppState>, Path(id): Path<String>) -> Response {
    let (mut rx, first, watchers, fmt, restored) = {
        let m = lock(&s.mgr);
        let first = match m.job_info(&id) {
            Ok(i) => i,
            Err(e) => return refuse(StatusCode::NOT_FOUND, e.to_string()),
        };
        (m.subscribe(), first, m.pixel_watchers(), m.preview_format(&id), m.restored_buckets(&id))
    };
    let (tx, out) = tokio::sync::mpsc::channel::<SseEvent>(256);
    let (mgr, stop) = (s.mgr.clone(), s.stop.clone());
    tokio::spawn(async move {
        // While it lives, bucket events carry pixels.
        let _guard = PixelWatch::new(watchers);
        let terminal = |info: &pb::JobInfo| matches!(pb::JobState::try_from(info.state), Ok(pb::JobState::Done | pb::JobState::Failed | pb::JobState::Cancelled));
        let mut fmt = fmt.map(|f| (first.frames_done, f));
        let mut state = json!({ "job": job_json(&first) });
        if let Some((_, f)) = fmt {
            state["image_width"] = json!(f.width);
            state["image_height"] = json!(f.height);
        }
        if tx.send(SseEvent::default().event("hello").data(state.to_string())).await.is_err() || terminal(&first) {
            return;
        }
        // After a master's restart, the buckets it restored from its journal come first.
        for b in restored {
            let (name, v) = event_json(&mgr, &id, &pb::job_event::Event::Bucket(b), &mut fmt);
            if tx.send(SseEvent::default().event(name).data(v.to_string())).await.is_err() {
                return;
            }
        }
        loop {
            let ev = tokio::select! {
                ev = rx.recv() => ev,
                _ = stop.cancelled() => return,
            };
            let ev = match ev {
                Ok(ev) if ev.0 == id => ev,
                Ok(_) => continue,
                Err(tokio::sync::broadcast::error::RecvError::Lagged(n)) => {
                    // Missed buckets stay blank in the mosaic; say so rather than hide it.
                    let _ = tx.send(SseEvent::default().event("lagged").data(n.to_string())).await;
                    continue;
                }
                Err(_) => return,
            };
            let Some(e) = &ev.1.event else { continue };
            let (name, v) = event_json(&mgr, &id, e, &mut fmt);
            let end = matches!(e, pb::job_event::Event::State(info) if terminal(info));
            if tx.send(SseEvent::default().event(name).data(v.to_string())).await.is_err() || end {
                return;
            }
        }
    });
    Sse::new(ReceiverStream::new(out).map(Ok::<_, Infallible>)).keep_alive(KeepAlive::new().interval(Duration::from_secs(15))).into_response()
}
