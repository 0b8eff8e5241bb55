//! The web page in a real browser: headless Chromium driven over WebDriver (fantoccini). The
//! test submits a job, checks the token-protected priority button, starts a worker, waits until
//! the page's mosaic has drawn every bucket, and compares the canvas with the fetched image.
//!
//! Needs Debian's `chromium` and `chromium-driver`; without them it is skipped with a message,
//! unless REYES_REQUIRE_BROWSER=1 (set by .ci/run, which installs them).

#[path = "../../master/tests/common/mod.rs"]
mod common;

use common::*;
use fantoccini::{ClientBuilder, Locator};
use reyes_proto::v1 as pb;
use serde_json::json;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

fn find(names: &[&str]) -> Option<PathBuf> {
    let path = std::env::var_os("PATH")?;
    std::env::split_paths(&path).flat_map(|d| names.iter().map(move |n| d.join(n))).find(|p| p.is_file())
}

/// Kills chromedriver (and so its browser) when the test ends, however it ends.
struct Driver(Child);

impl Drop for Driver {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").and_then(|l| l.local_addr()).map(|a| a.port()).expect("a free port")
}

async fn eventually<T>(what: &str, mut f: impl AsyncFnMut() -> Option<T>) -> T {
    let deadline = tokio::time::Instant::now() + Duration::from_secs(90);
    loop {
        if let Some(v) = f().await {
            return v;
        }
        assert!(tokio::time::Instant::now() < deadline, "timed out waiting for {what}");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn page_mosaic_draws_every_bucket_and_matches_the_fetched_image() {
    let (Some(browser), Some(driver)) = (find(&["chromium", "chromium-browser"]), find(&["chromedriver"])) else {
        assert_ne!(std::env::var("REYES_REQUIRE_BROWSER").as_deref(), Ok("1"), "REYES_REQUIRE_BROWSER=1 but chromium or chromedriver is missing");
        eprintln!("skipped: no chromium/chromedriver on PATH (apt-get install -y chromium chromium-driver)");
        return;
    };
    let port = free_port();
    let profile = tempfile::tempdir().expect("profile dir");
    let _driver = Driver(Command::new(&driver).arg(format!("--port={port}")).stdout(Stdio::null()).stderr(Stdio::null()).spawn().expect("starts chromedriver"));
    let webdriver = format!("http://127.0.0.1:{port}");
    eventually("chromedriver to listen", async || tokio::net::TcpStream::connect(("127.0.0.1", port)).await.ok()).await;

    let mut caps = serde_json::Map::new();
    caps.insert(
        "goog:chromeOptions".into(),
        json!({
            "binary": browser,
            "args": ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
                     "--disable-component-update", "--disable-sync", "--disable-dev-shm-usage", format!("--user-data-dir={}", profile.path().display())],
        }),
    );
    let connector = hyper_util::client::legacy::connect::HttpConnector::new();
    let b = ClientBuilder::new(connector).capabilities(caps).connect(&webdriver).await.expect("a browser session");

    let farm = start_master().await;
    let mut c = client(&farm.url).await;
    // 64-pixel buckets of a tiled TIFF: 3 x 2 buckets, the right and bottom ones partial.
    let job = submit(&mut c, &scene(160, 100, 64, "out.tif")).await;
    b.goto(&format!("http://{}/", farm.http)).await.expect("opens the page");
    // The page follows the running job by itself.
    let id = job.id.clone();
    eventually("the page to subscribe to the job", async || {
        let v = b.execute("return document.body.dataset.subscribed || null", vec![]).await.ok()?;
        (v.as_str() == Some(id.as_str())).then_some(())
    })
    .await;

    // The priority button: refused without the token, applied with it.
    let click_priority = async || {
        let row = b.find(Locator::Css(&format!("tr[data-job='{}']", job.id))).await.ok()?;
        let buttons = row.find_all(Locator::Css("button")).await.ok()?;
        for btn in buttons {
            if btn.text().await.ok()?.starts_with("priority +") {
                return btn.click().await.ok();
            }
        }
        None
    };
    eventually("a priority button", click_priority).await;
    let err = eventually("the refusal shown", async || {
        let t = b.find(Locator::Id("error")).await.ok()?.text().await.ok()?;
        (!t.is_empty()).then_some(t)
    })
    .await;
    assert!(err.contains("token"), "the page says why: {err}");
    assert_eq!(c.get_job(pb::JobId { id: job.id.clone() }).await.expect("get").into_inner().priority, 0);
    let token = b.find(Locator::Id("token")).await.expect("token field");
    token.send_keys(TOKEN).await.expect("types");
    b.execute("document.getElementById('token').dispatchEvent(new Event('change'))", vec![]).await.expect("saves the token");
    eventually("a priority button", click_priority).await;
    eventually("the priority to change", async || (c.clone().get_job(pb::JobId { id: job.id.clone() }).await.ok()?.into_inner().priority == 1).then_some(())).await;

    let (ws, w) = spawn_worker(&farm.url, "w1");
    let total = 6;
    eventually("the mosaic to draw every bucket", async || {
        let n = b.execute("return window.reyesMosaic.drawn.size", vec![]).await.ok()?.as_u64()?;
        (n == total).then_some(())
    })
    .await;
    wait_state(&mut c, &job.id, pb::JobState::Done).await;
    let url = b.execute("return document.getElementById('mosaic').toDataURL('image/png')", vec![]).await.expect("reads the canvas");
    let url = url.as_str().expect("a data URL");
    let png = base64::Engine::decode(&base64::engine::general_purpose::STANDARD, url.trim_start_matches("data:image/png;base64,")).expect("base64");
    let canvas = image::load_from_memory(&png).expect("decodes").to_rgba8();
    let want = fetch_rgba(&mut c, &job.id).await;
    assert_eq!(canvas.dimensions(), want.dimensions());
    let differing = canvas.pixels().zip(want.pixels()).filter(|(a, b)| a.0[..3] != b.0[..3]).count();
    println!("canvas {}x{}: {differing} pixels differ in colour from the fetched image", canvas.width(), canvas.height());
    assert_eq!(differing, 0);
    assert!(want.pixels().any(|p| p.0[0] > 100), "the scene is not blank");
    b.close().await.expect("closes the browser");
    ws.cancel();
    w.await.expect("joins").expect("worker ends cleanly");
    farm.stop.cancel();
}
