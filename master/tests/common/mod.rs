//! A master with its HTTP listener, a worker, a client and a bare HTTP/1.1 client, shared by
//! the HTTP tests (metrics, the event stream, the browser test).
#![allow(dead_code, missing_docs)]

use reyes_master::MasterConfig;
use reyes_proto::v1 as pb;
use reyes_worker::WorkerConfig;
use reyes_worker::connect::{MasterAddress, TokenInterceptor};
use std::net::SocketAddr;
use std::time::Duration;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio_util::sync::CancellationToken;

pub const TOKEN: &str = "s3cret-token";

/// A small scene: `width`x`height` pixels in `bucket`-pixel buckets, written to `out`.
pub fn scene(width: u32, height: u32, bucket: u32, out: &str) -> String {
    format!(
        "Display \"{out}\" \"file\" \"rgba\"\nFormat {width} {height} 1\nPixelSamples 2 2\nOption \"limits\" \"bucketsize\" [{bucket} {bucket}]\n\
         Projection \"perspective\" \"fov\" [40]\nTranslate 0 0 6\nWorldBegin\nLightSource \"distantlight\" 1 \"from\" [-2 3 -4] \"to\" [0 0 0]\n\
         Surface \"plastic\"\nColor [0.9 0.4 0.2]\nSphere 1.6 -1.6 1.6 360\nTranslate 1.5 1 -1\nColor [0.2 0.5 0.9]\nSphere 1 -1 1 360\nWorldEnd\n"
    )
}

pub struct Farm {
    pub url: String,
    pub http: SocketAddr,
    pub stop: CancellationToken,
    pub dir: tempfile::TempDir,
}

pub async fn start_master() -> Farm {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut cfg = MasterConfig::new("127.0.0.1:0".parse().expect("addr"), dir.path().to_path_buf());
    cfg.token = Some(TOKEN.into());
    cfg.http_listen = Some("127.0.0.1:0".parse().expect("addr"));
    let master = reyes_master::bind(cfg).await.expect("binds");
    let url = format!("http://{}", master.local_addr());
    let http = master.http_addr().expect("http listener");
    let stop = CancellationToken::new();
    let s = stop.clone();
    tokio::spawn(master.serve(async move { s.cancelled().await }));
    Farm { url, http, stop, dir }
}

fn addr(url: &str) -> MasterAddress {
    MasterAddress { url: url.into(), token: Some(TOKEN.into()), tls_ca: None }
}

pub fn spawn_worker(url: &str, name: &str) -> (CancellationToken, tokio::task::JoinHandle<Result<(), reyes_worker::WorkerError>>) {
    let mut cfg = WorkerConfig::new(addr(url));
    cfg.name = name.into();
    cfg.threads = 1;
    let stop = CancellationToken::new();
    let s = stop.clone();
    (stop, tokio::spawn(reyes_worker::run(cfg, async move { s.cancelled().await })))
}

pub type Client = pb::client_client::ClientClient<tonic::service::interceptor::InterceptedService<tonic::transport::Channel, TokenInterceptor>>;

pub async fn client(url: &str) -> Client {
    let ch = reyes_worker::connect::connect(&addr(url)).await.expect("connects");
    pb::client_client::ClientClient::with_interceptor(ch, TokenInterceptor::new(Some(TOKEN)).expect("token"))
}

pub async fn submit(c: &mut Client, rib: &str) -> pb::JobRef {
    submit_after(c, rib, &[]).await
}

/// [`submit`] of a job that runs after the jobs `after`.
pub async fn submit_after(c: &mut Client, rib: &str, after: &[&str]) -> pb::JobRef {
    let chunks = vec![
        pb::SubmitChunk {
            spec: Some(pb::JobSpec {
                name: "web".into(),
                scene: "scene.rib".into(),
                priority: 0,
                output: String::new(),
                bucket_size: 0,
                after: after.iter().map(|a| a.to_string()).collect(),
                ..Default::default()
            }),
            path: String::new(),
            data: Default::default(),
        },
        pb::SubmitChunk { spec: None, path: "scene.rib".into(), data: rib.as_bytes().to_vec().into() },
    ];
    c.submit_job(tokio_stream::iter(chunks)).await.expect("submits").into_inner()
}

pub async fn wait_state(c: &mut Client, id: &str, want: pb::JobState) -> pb::JobInfo {
    let deadline = tokio::time::Instant::now() + Duration::from_secs(60);
    loop {
        let info = c.get_job(pb::JobId { id: id.into() }).await.expect("get job").into_inner();
        if info.state == want as i32 {
            return info;
        }
        assert!(tokio::time::Instant::now() < deadline, "job {id} never reached {want:?}: {info:?}");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// The first output image of a finished job, fetched over gRPC, as RGBA8.
pub async fn fetch_rgba(c: &mut Client, id: &str) -> image::RgbaImage {
    let mut s = c.fetch_image(pb::FetchImageRequest { id: id.into(), name: String::new() }).await.expect("fetch").into_inner();
    let (mut name, mut bytes) = (String::new(), Vec::new());
    while let Some(chunk) = s.message().await.expect("chunk") {
        if !chunk.name.is_empty() && name.is_empty() {
            name = chunk.name.clone();
        } else if !chunk.name.is_empty() && chunk.name != name {
            break;
        }
        bytes.extend_from_slice(&chunk.data);
    }
    image::load_from_memory(&bytes).expect("decodes").to_rgba8()
}

/// One HTTP/1.1 request; returns (status, body). `Connection: close` keeps it to one exchange.
pub async fn http(addr: SocketAddr, method: &str, path: &str, token: Option<&str>, body: &str) -> (u16, String) {
    let mut s = tokio::net::TcpStream::connect(addr).await.expect("connects");
    let auth = token.map(|t| format!("Authorization: Bearer {t}\r\n")).unwrap_or_default();
    let req = format!("{method} {path} HTTP/1.1\r\nHost: test\r\nConnection: close\r\n{auth}Content-Type: application/json\r\nContent-Length: {}\r\n\r\n{body}", body.len());
    s.write_all(req.as_bytes()).await.expect("writes");
    let mut out = Vec::new();
    s.read_to_end(&mut out).await.expect("reads");
    let text = String::from_utf8_lossy(&out).into_owned();
    let status = text.split(' ').nth(1).and_then(|c| c.parse().ok()).unwrap_or(0);
    let body = text.split_once("\r\n\r\n").map(|(_, b)| b.to_string()).unwrap_or_default();
    (status, body)
}

/// The value of one series (`name{labels}` exactly as exported) in a scrape; 0 when absent.
pub fn series(scrape: &str, key: &str) -> f64 {
    scrape.lines().find_map(|l| l.strip_prefix(key).and_then(|rest| rest.strip_prefix(' ')).and_then(|v| v.trim().parse().ok())).unwrap_or(0.0)
}

pub async fn scrape(addr: SocketAddr) -> String {
    let (status, body) = http(addr, "GET", "/metrics", None, "").await;
    assert_eq!(status, 200);
    body
}

pub fn queued_buckets(scrape: &str) -> f64 {
    series(scrape, "reyes_buckets{state=\"ready\"}") + series(scrape, "reyes_buckets{state=\"waiting\"}")
}
