//! `reyes cluster`: a master and N worker processes (this same binary, re-executed) on loopback,
//! one render, then everything is stopped.

use super::{ClusterArgs, client};
use anyhow::{Context, Result, bail};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::{Duration, Instant};
use tokio::process::{Child, Command};

/// Children are killed when dropped, so an error path never leaves processes behind.
struct Procs(Vec<Child>);

impl Drop for Procs {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = c.start_kill();
        }
    }
}

async fn wait_for_addr(file: &Path, master: &mut Child) -> Result<String> {
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        if let Ok(a) = std::fs::read_to_string(file)
            && !a.is_empty()
        {
            return Ok(a);
        }
        if let Some(status) = master.try_wait()? {
            bail!("the master exited before listening ({status})");
        }
        if Instant::now() > deadline {
            bail!("the master did not start listening within 20 s");
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

/// Runs the cluster.
pub async fn run(a: ClusterArgs, log_json: bool) -> Result<ExitCode> {
    let exe = std::env::current_exe().context("finding the reyes executable")?;
    let (data_dir, temporary) = match &a.data_dir {
        Some(d) => (d.clone(), false),
        None => (std::env::temp_dir().join(format!("reyes-cluster-{}", std::process::id())), true),
    };
    std::fs::create_dir_all(&data_dir).with_context(|| format!("creating {}", data_dir.display()))?;
    let addr_file = data_dir.join("master.addr");
    let _ = std::fs::remove_file(&addr_file);
    let log = if log_json { "json" } else { "text" };
    let token = format!("cluster-{}-{}", std::process::id(), crate::farm::cluster_nonce());

    let mut master = Command::new(&exe);
    master
        .args(["--log-format", log, "master", "--listen", "127.0.0.1:0", "--addr-file"])
        .arg(&addr_file)
        .arg("--data-dir")
        .arg(&data_dir)
        .env("REYES_TOKEN", &token)
        .kill_on_drop(true);
    if a.quiet {
        // Quiet: the master and workers say only what went wrong.
        master.env("REYES_LOG", "warn");
    }
    let mut procs = Procs(vec![master.spawn().context("starting the master")?]);
    let addr = wait_for_addr(&addr_file, &mut procs.0[0]).await?;
    let url = format!("http://{addr}");
    for k in 0..a.workers.max(1) {
        let mut w = Command::new(&exe);
        w.args(["--log-format", log, "worker", "--master", &url, "--threads", &a.threads.max(1).to_string(), "--name", &format!("cluster-{k}")])
            .env("REYES_TOKEN", &token)
            .kill_on_drop(true);
        if a.quiet {
            w.env("REYES_LOG", "warn");
        }
        procs.0.push(w.spawn().context("starting a worker")?);
    }

    let addr = reyes_worker::connect::MasterAddress { url, token: Some(token), tls_ca: None };
    let mut c = client::connect(&addr).await?;
    let opts = client::SubmitOptions { name: None, priority: 0, output: a.output.clone(), bucket_size: a.bucket_size, ..Default::default() };
    let job = client::submit(&mut c, &a.scene, &opts).await?;
    for w in &job.warnings {
        eprintln!("warning: {w}");
    }
    let info = client::wait(
        &mut c,
        &job.id,
        if a.quiet {
            client::Show::Off
        } else if log_json {
            client::Show::Json
        } else {
            client::Show::Auto
        },
    )
    .await?;
    let code = if info.state == reyes_proto::v1::JobState::Done as i32 {
        let files = client::fetch(&mut c, &job.id, None, a.output.as_deref(), Path::new(".")).await?;
        let st = info.stats.clone().unwrap_or_default();
        eprintln!(
            "{} done in {:.2} s with {} workers: wrote {}, master cpu {} ms, junk {} bytes",
            job.id,
            st.wall_ms as f64 / 1000.0,
            a.workers,
            files.iter().map(|f: &PathBuf| f.display().to_string()).collect::<Vec<_>>().join(", "),
            st.master_cpu_ms,
            st.junk_bytes
        );
        ExitCode::SUCCESS
    } else {
        eprintln!("job {} {}: {}", info.id, client::state_name(info.state), info.error);
        ExitCode::FAILURE
    };
    // Workers first (they would otherwise reconnect-loop), then the master.
    for child in procs.0.iter_mut().skip(1) {
        let _ = child.start_kill();
    }
    for child in procs.0.iter_mut().skip(1) {
        let _ = child.wait().await;
    }
    let _ = procs.0[0].start_kill();
    let _ = procs.0[0].wait().await;
    if temporary {
        let _ = std::fs::remove_dir_all(&data_dir);
    }
    Ok(code)
}
