//! The worker's disk cache of the files jobs reference (textures, environment maps), keyed by
//! content hash and kept across jobs and reconnects: a file is fetched from the master
//! (`FetchFile`, bounded chunks) only when the cache lacks its hash.
//!
//! Files are fetched when first needed: a texture when a lookup first asks for it (the texture
//! cache calls [`JobFiles`] through `reyes_core::texture::source::FileSource`, which blocks
//! that lookup until the file is here), the frame's shadow maps before its buckets start (every
//! shadowed light reads them). A file the frame never reads is never sent.
//!
//! Layout under the cache folder: `objects/<sha256>` (complete, verified files), `tmp/` (files
//! being received: written there, hashed as they arrive, renamed into `objects/` only when size
//! and hash match, so a worker killed mid-fetch leaves no corrupt entry; emptied on open) and
//! `views/<id>/` (one per manifest: the manifest's paths, each a hard link to its object made
//! when the file is first needed; the folder the frame's lookups read). Objects are evicted
//! least recently used once the cache exceeds its size, never those of the manifest fetching.

use reyes_proto::v1 as pb;
use std::collections::{HashMap, HashSet};
use std::path::{Component, Path, PathBuf};
use std::sync::Arc;

/// Why a job's files could not be made available (each names the file).
#[derive(Debug, thiserror::Error)]
pub enum FileError {
    /// The master has no such file (not referenced, or gone from its disk).
    #[error("{name}: the master cannot send it: {message}")]
    Missing {
        /// The file's path in the job.
        name: String,
        /// The master's reason.
        message: String,
    },
    /// What arrived does not hash to what the manifest says.
    #[error("{name}: received {size} bytes with SHA-256 {got}, the manifest says {expected_size} bytes with {expected}; discarded")]
    HashMismatch {
        /// The file's path in the job.
        name: String,
        /// The manifest's hash.
        expected: String,
        /// The received bytes' hash.
        got: String,
        /// The manifest's size.
        expected_size: u64,
        /// Bytes received.
        size: u64,
    },
    /// The transfer broke (the master went away mid-file).
    #[error("{name}: the transfer broke after {received} bytes: {message}")]
    Transfer {
        /// The file's path in the job.
        name: String,
        /// Bytes received before it broke.
        received: u64,
        /// The transport's reason.
        message: String,
    },
    /// The manifest names a path that is not a plain relative path, or a malformed hash.
    #[error("bad manifest entry {name:?} ({sha256:?})")]
    BadEntry {
        /// The path as sent.
        name: String,
        /// The hash as sent.
        sha256: String,
    },
    /// The cache folder failed.
    #[error("file cache {path}: {source}")]
    Io {
        /// File or folder.
        path: PathBuf,
        /// Cause.
        source: std::io::Error,
    },
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> FileError + '_ {
    move |source| FileError::Io { path: path.to_path_buf(), source }
}

/// The disk cache.
#[derive(Debug)]
pub struct FileCache {
    dir: PathBuf,
    limit_bytes: u64,
    /// Hash → (size, last use): the use clock orders eviction.
    entries: HashMap<String, (u64, u64)>,
    clock: u64,
    /// Files and bytes fetched since the cache opened.
    pub fetched: (u64, u64),
}

impl FileCache {
    /// Opens (or creates) the cache in `dir`, bounded to `limit_bytes`: removes half-received
    /// files and old views, and indexes the objects, oldest first by modification time.
    pub fn open(dir: &Path, limit_bytes: u64) -> Result<FileCache, FileError> {
        for sub in ["tmp", "views"] {
            let p = dir.join(sub);
            if p.exists() {
                std::fs::remove_dir_all(&p).map_err(io(&p))?;
            }
        }
        for sub in ["objects", "tmp", "views"] {
            let p = dir.join(sub);
            std::fs::create_dir_all(&p).map_err(io(&p))?;
        }
        let objects = dir.join("objects");
        let mut found = Vec::new();
        for entry in std::fs::read_dir(&objects).map_err(io(&objects))?.flatten() {
            let name = entry.file_name().to_string_lossy().into_owned();
            let Ok(meta) = entry.metadata() else { continue };
            if reyes_proto::is_sha256_hex(&name) && meta.is_file() {
                found.push((meta.modified().unwrap_or(std::time::SystemTime::UNIX_EPOCH), name, meta.len()));
            }
        }
        found.sort();
        let mut cache = FileCache { dir: dir.to_path_buf(), limit_bytes, entries: HashMap::new(), clock: 0, fetched: (0, 0) };
        for (_, name, len) in found {
            cache.clock += 1;
            cache.entries.insert(name, (len, cache.clock));
        }
        tracing::info!(dir = %dir.display(), files = cache.entries.len(), bytes = cache.total_bytes(), limit_bytes, "file cache opened");
        Ok(cache)
    }

    /// Bytes of the cached objects.
    pub fn total_bytes(&self) -> u64 {
        self.entries.values().map(|e| e.0).sum()
    }

    /// Whether the file with `sha256` is cached.
    pub fn has(&self, sha256: &str) -> bool {
        self.entries.contains_key(sha256)
    }

    fn object(&self, sha256: &str) -> PathBuf {
        self.dir.join("objects").join(sha256)
    }

    fn touch(&mut self, sha256: &str) {
        self.clock += 1;
        if let Some(e) = self.entries.get_mut(sha256) {
            e.1 = self.clock;
        }
    }

    /// Receives one file from `chunks` into `tmp/`, checks its size and hash, and only then
    /// makes it an object. On any error the partial file is removed.
    pub async fn receive<S>(&mut self, file: &pb::FileRef, mut chunks: S) -> Result<(), FileError>
    where
        S: tokio_stream::Stream<Item = Result<Bytes, String>> + Unpin,
    {
        use tokio::io::AsyncWriteExt;
        use tokio_stream::StreamExt;
        check_entry(file)?;
        let tmp = self.dir.join("tmp").join(format!("{}.{}", file.sha256, std::process::id()));
        let mut out = tokio::fs::File::create(&tmp).await.map_err(io(&tmp))?;
        let mut hasher = reyes_proto::Sha256Hex::default();
        let mut received = 0u64;
        let result: Result<(), FileError> = async {
            while let Some(chunk) = chunks.next().await {
                let data = chunk.map_err(|message| FileError::Transfer { name: file.path.clone(), received, message })?;
                received += data.len() as u64;
                // A master that sends more than the manifest says is wrong: stop reading.
                if received > file.size {
                    break;
                }
                hasher.update(&data);
                out.write_all(&data).await.map_err(io(&tmp))?;
            }
            out.flush().await.map_err(io(&tmp))?;
            out.sync_all().await.map_err(io(&tmp))?;
            Ok(())
        }
        .await;
        drop(out);
        let result = result.and_then(|()| {
            let got = hasher.finish();
            if got != file.sha256 || received != file.size {
                return Err(FileError::HashMismatch { name: file.path.clone(), expected: file.sha256.clone(), got, expected_size: file.size, size: received });
            }
            let dest = self.object(&file.sha256);
            std::fs::rename(&tmp, &dest).map_err(io(&dest))
        });
        if result.is_err() {
            let _ = std::fs::remove_file(&tmp);
            return result;
        }
        self.clock += 1;
        self.entries.insert(file.sha256.clone(), (file.size, self.clock));
        self.fetched.0 += 1;
        self.fetched.1 += file.size;
        Ok(())
    }

    /// Evicts least recently used objects not in `pinned` until the cache fits its limit (a
    /// manifest larger than the limit stays whole: the frame needs it).
    pub fn evict(&mut self, pinned: &HashSet<String>) {
        let mut total = self.total_bytes();
        if total <= self.limit_bytes {
            return;
        }
        let mut order: Vec<(u64, String, u64)> = self.entries.iter().filter(|(h, _)| !pinned.contains(*h)).map(|(h, (len, used))| (*used, h.clone(), *len)).collect();
        order.sort();
        for (_, hash, len) in order {
            if total <= self.limit_bytes {
                break;
            }
            let path = self.object(&hash);
            match std::fs::remove_file(&path) {
                Ok(()) => {
                    self.entries.remove(&hash);
                    total -= len;
                    tracing::debug!(file = %hash, bytes = len, "evicted from the file cache");
                }
                Err(e) => tracing::warn!(file = %path.display(), error = %e, "cannot evict"),
            }
        }
        if total > self.limit_bytes {
            tracing::warn!(bytes = total, limit = self.limit_bytes, "the files in use exceed the file cache's size");
        }
    }

    /// The folder where `files` appear at their manifest paths as they are placed
    /// ([`FileCache::place`]); one per manifest, created empty.
    pub fn view_folder(&mut self, files: &[pb::FileRef]) -> Result<PathBuf, FileError> {
        let mut id = reyes_proto::Sha256Hex::default();
        for f in files {
            check_entry(f)?;
            id.update(f.path.as_bytes());
            id.update(b"\0");
            id.update(f.sha256.as_bytes());
            id.update(b"\n");
        }
        let id = id.finish();
        let view = self.dir.join("views").join(&id[..32]);
        std::fs::create_dir_all(&view).map_err(io(&view))?;
        Ok(view)
    }

    /// Puts cached `file` into `view` at its manifest path (a hard link to the object, a copy
    /// where links are refused) and returns that path.
    pub fn place(&mut self, view: &Path, file: &pb::FileRef) -> Result<PathBuf, FileError> {
        check_entry(file)?;
        self.touch(&file.sha256);
        let dest = view.join(&file.path);
        if dest.is_file() {
            return Ok(dest);
        }
        if let Some(parent) = dest.parent() {
            std::fs::create_dir_all(parent).map_err(io(parent))?;
        }
        // Made aside and renamed, so a file that is in a view is whole.
        let partial = dest.with_file_name(format!(".{}.partial", file.sha256));
        let _ = std::fs::remove_file(&partial);
        let src = self.object(&file.sha256);
        if std::fs::hard_link(&src, &partial).is_err() {
            std::fs::copy(&src, &partial).map_err(io(&partial))?;
        }
        std::fs::rename(&partial, &dest).map_err(io(&dest))?;
        Ok(dest)
    }

    /// Removes the views not in `keep` (their frames are over).
    pub fn drop_views_except(&self, keep: &[PathBuf]) {
        let views = self.dir.join("views");
        let Ok(read) = std::fs::read_dir(&views) else { return };
        for entry in read.flatten() {
            let p = entry.path();
            if !keep.contains(&p) {
                let _ = std::fs::remove_dir_all(&p);
            }
        }
    }
}

use bytes::Bytes;

/// The worker service client as a session holds it.
pub type Client = pb::worker_client::WorkerClient<tonic::service::interceptor::InterceptedService<tonic::transport::Channel, crate::connect::TokenInterceptor>>;

/// Fetches `file` from the master into the cache (the caller checked that it lacks it).
async fn fetch_one(cache: &mut FileCache, mut client: Client, job_id: &str, worker_id: u64, file: &pb::FileRef) -> Result<(), FileError> {
    use tokio_stream::StreamExt;
    let req = pb::FetchFileRequest { sha256: file.sha256.clone(), job_id: job_id.to_string(), worker_id };
    let stream = match client.fetch_file(req).await {
        Ok(r) => r.into_inner(),
        Err(s) if s.code() == tonic::Code::NotFound => return Err(FileError::Missing { name: file.path.clone(), message: s.message().to_string() }),
        Err(s) => return Err(FileError::Transfer { name: file.path.clone(), received: 0, message: format!("{}: {}", s.code(), s.message()) }),
    };
    let chunks = stream.map(|r| r.map(|d| d.data).map_err(|s| format!("{}: {}", s.code(), s.message())));
    cache.receive(file, chunks).await?;
    tracing::info!(file = %file.path, bytes = file.size, "fetched from the master");
    Ok(())
}

/// One task's files on this worker: its manifest, the view folder its lookups read, and the
/// fetch of a file the first time it is needed.
pub struct JobFiles {
    view: PathBuf,
    by_path: HashMap<String, pb::FileRef>,
    pinned: HashSet<String>,
    cache: Arc<tokio::sync::Mutex<FileCache>>,
    client: Client,
    job_id: String,
    worker_id: u64,
    runtime: tokio::runtime::Handle,
    failure: std::sync::Mutex<Option<String>>,
}

impl JobFiles {
    /// The files of `init` (nothing fetched yet: its view folder is empty).
    pub async fn open(cache: Arc<tokio::sync::Mutex<FileCache>>, client: Client, init: &pb::Init, worker_id: u64) -> Result<JobFiles, FileError> {
        let view = cache.lock().await.view_folder(&init.files)?;
        Ok(JobFiles {
            view,
            by_path: init.files.iter().map(|f| (f.path.clone(), f.clone())).collect(),
            pinned: init.files.iter().map(|f| f.sha256.clone()).collect(),
            cache,
            client,
            job_id: init.job_id.clone(),
            worker_id,
            runtime: tokio::runtime::Handle::current(),
            failure: std::sync::Mutex::new(None),
        })
    }

    /// The folder the task's files appear in (the master's `file_root` moves here).
    pub fn view(&self) -> &Path {
        &self.view
    }

    /// The manifest entry of a path under the view, if the task has a file there.
    fn entry_at(&self, path: &Path) -> Option<&pb::FileRef> {
        let rel = path.strip_prefix(&self.view).ok()?;
        manifest_path(rel).and_then(|p| self.by_path.get(&p))
    }

    /// Makes `file` present in the view, fetching it first when the cache lacks it (then
    /// evicting what no longer fits, never this manifest's files).
    pub async fn materialize(&self, file: &pb::FileRef) -> Result<PathBuf, FileError> {
        let mut cache = self.cache.lock().await;
        if !cache.has(&file.sha256) {
            fetch_one(&mut cache, self.client.clone(), &self.job_id, self.worker_id, file).await?;
            cache.evict(&self.pinned);
        }
        cache.place(&self.view, file)
    }

    /// Loads the frame's shadow maps from `files` (the master's paths, in the order of the
    /// setup's maps): those inside `file_root` are fetched by hash first; others are read where
    /// they are (a shared filesystem).
    pub async fn shadow_maps(&self, files: &[PathBuf], file_root: &Path) -> Result<Vec<reyes_core::shadow::ShadowMap>, String> {
        let mut maps = Vec::with_capacity(files.len());
        for path in files {
            let entry = path.strip_prefix(file_root).ok().and_then(manifest_path).and_then(|p| self.by_path.get(&p));
            let local = match entry {
                Some(file) => self.materialize(file).await.map_err(|e| format!("the job's shadow map {e}"))?,
                None => path.clone(),
            };
            let map = tokio::task::spawn_blocking(move || reyes_core::shadow::ShadowMap::load(&local)).await.map_err(|e| e.to_string())?;
            maps.push(map.map_err(|e| format!("the job's shadow map: {e}"))?);
        }
        Ok(maps)
    }
}

impl reyes_core::texture::source::FileSource for JobFiles {
    /// Called by the texture cache on a render thread (not inside the async runtime), so it may
    /// block on the fetch.
    fn fetch(&self, path: &Path) -> Result<bool, String> {
        let Some(file) = self.entry_at(path) else { return Ok(false) };
        match self.runtime.block_on(self.materialize(file)) {
            Ok(_) => Ok(true),
            Err(e) => {
                let reason = format!("the job's file {e}");
                self.failure.lock().unwrap_or_else(std::sync::PoisonError::into_inner).get_or_insert_with(|| reason.clone());
                Err(reason)
            }
        }
    }

    fn failure(&self) -> Option<String> {
        self.failure.lock().unwrap_or_else(std::sync::PoisonError::into_inner).clone()
    }
}

/// A relative path as a manifest writes it (`a/b/c`), or `None` when it is not plain.
fn manifest_path(rel: &Path) -> Option<String> {
    let mut parts = Vec::new();
    for c in rel.components() {
        match c {
            Component::Normal(p) => parts.push(p.to_str()?),
            Component::CurDir => {}
            _ => return None,
        }
    }
    (!parts.is_empty()).then(|| parts.join("/"))
}

/// A manifest entry must be a plain relative path and a well-formed hash (it names files here).
fn check_entry(f: &pb::FileRef) -> Result<(), FileError> {
    let plain = !f.path.is_empty() && Path::new(&f.path).components().all(|c| matches!(c, Component::Normal(_)));
    if plain && reyes_proto::is_sha256_hex(&f.sha256) { Ok(()) } else { Err(FileError::BadEntry { name: f.path.clone(), sha256: f.sha256.clone() }) }
}

/// The frame's texture folders on this worker: each folder inside the master's `file_root` moves
/// into `view`; folders outside it are kept as they are (a shared filesystem).
pub fn relocate_dirs(dirs: &mut [PathBuf], file_root: &Path, view: &Path) {
    for d in dirs {
        if let Ok(rel) = d.strip_prefix(file_root) {
            *d = view.join(rel);
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests: a failed unwrap is a failed test
mod tests {
    use super::*;

    fn entry(path: &str, data: &[u8]) -> pb::FileRef {
        pb::FileRef { path: path.into(), sha256: reyes_proto::sha256_hex(data).unwrap(), size: data.len() as u64 }
    }

    fn chunks(parts: Vec<Result<&'static [u8], String>>) -> impl tokio_stream::Stream<Item = Result<Bytes, String>> + Unpin {
        tokio_stream::iter(parts.into_iter().map(|p| p.map(Bytes::from_static)))
    }

    #[tokio::test]
    async fn a_received_file_is_kept_only_when_its_hash_matches() {
        let dir = tempfile::tempdir().unwrap();
        let mut cache = FileCache::open(dir.path(), 1 << 20).unwrap();
        let good = entry("maps/a.tif", b"hello world");
        cache.receive(&good, chunks(vec![Ok(b"hello "), Ok(b"world")])).await.unwrap();
        assert!(cache.has(&good.sha256));
        let bad = entry("b.tif", b"expected");
        let e = cache.receive(&bad, chunks(vec![Ok(b"tampered")])).await.unwrap_err();
        assert!(matches!(e, FileError::HashMismatch { .. }) && e.to_string().contains("b.tif"), "{e}");
        assert!(!cache.has(&bad.sha256));
        let broken = entry("c.tif", b"0123456789");
        let e = cache.receive(&broken, chunks(vec![Ok(b"01234"), Err("connection reset".into())])).await.unwrap_err();
        assert!(e.to_string().contains("c.tif") && e.to_string().contains("after 5 bytes"), "{e}");
        assert!(!cache.has(&broken.sha256));
        // Nothing half-received is left behind, and a reopened cache still has the good file.
        assert_eq!(std::fs::read_dir(dir.path().join("tmp")).unwrap().count(), 0);
        drop(cache);
        let cache = FileCache::open(dir.path(), 1 << 20).unwrap();
        assert!(cache.has(&good.sha256) && !cache.has(&bad.sha256));
        assert_eq!(cache.total_bytes(), 11);
    }

    #[tokio::test]
    async fn a_file_left_half_written_by_a_killed_worker_is_not_an_entry() {
        let dir = tempfile::tempdir().unwrap();
        drop(FileCache::open(dir.path(), 1 << 20).unwrap());
        let f = entry("a.tif", b"whole file");
        std::fs::write(dir.path().join("tmp").join(format!("{}.999", f.sha256)), b"whole").unwrap();
        let cache = FileCache::open(dir.path(), 1 << 20).unwrap();
        assert!(!cache.has(&f.sha256));
        assert_eq!(std::fs::read_dir(dir.path().join("tmp")).unwrap().count(), 0);
    }

    #[tokio::test]
    async fn the_least_recently_used_unpinned_files_are_evicted_first() {
        let dir = tempfile::tempdir().unwrap();
        let mut cache = FileCache::open(dir.path(), 20).unwrap();
        let (a, b, c) = (entry("a", b"aaaaaaaaaa"), entry("b", b"bbbbbbbbbb"), entry("c", b"cccccccccc"));
        for (e, d) in [(&a, b"aaaaaaaaaa"), (&b, b"bbbbbbbbbb"), (&c, b"cccccccccc")] {
            cache.receive(e, chunks(vec![Ok(&d[..])])).await.unwrap();
        }
        // a is used again (placed in a view), so b is the least recently used.
        let view = cache.view_folder(std::slice::from_ref(&a)).unwrap();
        cache.place(&view, &a).unwrap();
        cache.evict(&HashSet::from([c.sha256.clone()]));
        assert!(cache.has(&a.sha256) && !cache.has(&b.sha256) && cache.has(&c.sha256));
        assert_eq!(cache.total_bytes(), 20);
    }

    #[tokio::test]
    async fn a_view_holds_the_manifest_paths_and_moves_only_folders_inside_the_root() {
        let dir = tempfile::tempdir().unwrap();
        let mut cache = FileCache::open(dir.path(), 1 << 20).unwrap();
        let f = entry("scene/maps/a.tif", b"texels");
        cache.receive(&f, chunks(vec![Ok(b"texels")])).await.unwrap();
        let view = cache.view_folder(std::slice::from_ref(&f)).unwrap();
        assert!(!view.join("scene/maps/a.tif").exists(), "a file appears when it is placed");
        assert_eq!(cache.place(&view, &f).unwrap(), view.join("scene/maps/a.tif"));
        assert_eq!(std::fs::read(view.join("scene/maps/a.tif")).unwrap(), b"texels");
        assert_eq!(cache.view_folder(std::slice::from_ref(&f)).unwrap(), view);
        assert_eq!(cache.place(&view, &f).unwrap(), view.join("scene/maps/a.tif"), "placing again is harmless");
        let mut dirs = vec![PathBuf::from("/data/jobs/j1/scene/maps"), PathBuf::from("/elsewhere")];
        relocate_dirs(&mut dirs, Path::new("/data/jobs/j1"), &view);
        assert_eq!(dirs, [view.join("scene/maps"), PathBuf::from("/elsewhere")]);
        let escape = pb::FileRef { path: "../x".into(), ..f.clone() };
        assert!(matches!(cache.view_folder(std::slice::from_ref(&escape)), Err(FileError::BadEntry { .. })));
        assert!(matches!(cache.place(&view, &escape), Err(FileError::BadEntry { .. })));
        assert_eq!(manifest_path(Path::new("scene/./maps/a.tif")).as_deref(), Some("scene/maps/a.tif"));
        assert_eq!(manifest_path(Path::new("../a.tif")), None);
    }
}
