//! The process's texture cache: tiles read on demand, kept under a memory bound, the least
//! recently used evicted first; files opened lazily, at most [`MAX_OPEN_FILES`] at once.
//!
//! What a lookup sees never depends on what the cache holds: a tile is the same texels whether
//! it was resident or read again, so images are identical whatever the bound (the bound only
//! changes how often tiles are read). Thread-safe: tiles are shared `Arc`s; the tile table, the
//! file table and the open handles each sit behind their own lock, and reading a tile holds
//! only the handles' lock.

use super::TextureError;
use super::format::{TextureHeader, read_tile};
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard, OnceLock};

/// Most texture files open at once; the least recently read is closed to open another.
pub const MAX_OPEN_FILES: usize = 32;

/// The default memory bound (when neither the scene nor the command line gives one): 256 MiB.
pub const DEFAULT_MEMORY_BYTES: u64 = 256 << 20;

/// A tile: file, directory (face × level), tile index.
type TileKey = (u32, u32, u32);

/// What a name resolved to: the file's id and header, or why not.
type Resolved = Result<(u32, Arc<TextureHeader>), String>;

/// A resident tile's texels.
pub type Tile = Arc<Vec<f32>>;

#[derive(Default)]
struct Tiles {
    resident: HashMap<TileKey, (Tile, u64)>,
    by_age: BTreeMap<u64, TileKey>,
    bytes: u64,
    clock: u64,
}

#[derive(Default)]
struct Files {
    /// (path, modified, length) → id: a file rewritten between frames is a new texture.
    by_identity: HashMap<(PathBuf, Option<std::time::SystemTime>, u64), u32>,
    headers: Vec<Arc<TextureHeader>>,
    /// (name, search dirs) → what it resolved to.
    names: HashMap<(String, Vec<PathBuf>), Resolved>,
}

#[derive(Default)]
struct Handles {
    open: HashMap<u32, (std::fs::File, u64)>,
    clock: u64,
}

/// What the cache did, for `--stats`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct CacheStats {
    /// Tile requests answered from memory.
    pub hits: u64,
    /// Tile requests that read the file.
    pub misses: u64,
    /// Bytes read from texture files (compressed tiles).
    pub bytes_read: u64,
    /// Tiles evicted to stay under the bound.
    pub evictions: u64,
    /// The most tile memory resident at once, bytes.
    pub peak_bytes: u64,
    /// Tile memory resident now, bytes.
    pub resident_bytes: u64,
    /// The bound, bytes.
    pub limit_bytes: u64,
    /// Files opened (reopening after a close counts again).
    pub opens: u64,
    /// Plain images converted to textures on first use (once each per process).
    pub converted: u64,
}

/// A texture cache. Renders share [`global`]; tests may make their own.
pub struct TextureCache {
    tiles: Mutex<Tiles>,
    files: Mutex<Files>,
    handles: Mutex<Handles>,
    /// Held while a file not open yet is opened, so that two threads' first lookups of a plain
    /// image convert it once (and warn once), not once each.
    opening: Mutex<()>,
    limit: AtomicU64,
    hits: AtomicU64,
    misses: AtomicU64,
    bytes_read: AtomicU64,
    evictions: AtomicU64,
    peak: AtomicU64,
    opens: AtomicU64,
    converted: AtomicU64,
}

/// The process's cache.
pub fn global() -> &'static TextureCache {
    static CACHE: OnceLock<TextureCache> = OnceLock::new();
    CACHE.get_or_init(|| TextureCache::new(DEFAULT_MEMORY_BYTES))
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    // A panic elsewhere while holding a lock leaves tables that are still consistent (every
    // update is a single insert or remove), so go on with them.
    m.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

impl TextureCache {
    /// An empty cache holding at most `limit_bytes` of tiles (at least one tile is kept).
    pub fn new(limit_bytes: u64) -> TextureCache {
        TextureCache {
            tiles: Mutex::default(),
            files: Mutex::default(),
            handles: Mutex::default(),
            opening: Mutex::default(),
            limit: AtomicU64::new(limit_bytes),
            hits: AtomicU64::new(0),
            misses: AtomicU64::new(0),
            bytes_read: AtomicU64::new(0),
            evictions: AtomicU64::new(0),
            peak: AtomicU64::new(0),
            opens: AtomicU64::new(0),
            converted: AtomicU64::new(0),
        }
    }

    /// Sets the memory bound (evicting down to it at the next read).
    pub fn set_limit(&self, bytes: u64) {
        self.limit.store(bytes.max(1), Ordering::Relaxed);
    }

    /// What the cache has done so far.
    pub fn stats(&self) -> CacheStats {
        let resident_bytes = lock(&self.tiles).bytes;
        CacheStats {
            hits: self.hits.load(Ordering::Relaxed),
            misses: self.misses.load(Ordering::Relaxed),
            bytes_read: self.bytes_read.load(Ordering::Relaxed),
            evictions: self.evictions.load(Ordering::Relaxed),
            peak_bytes: self.peak.load(Ordering::Relaxed),
            resident_bytes,
            limit_bytes: self.limit.load(Ordering::Relaxed),
            opens: self.opens.load(Ordering::Relaxed),
            converted: self.converted.load(Ordering::Relaxed),
        }
    }

    /// Forgets which file each name resolved to (called before a frame: a `MakeTexture` may
    /// have written a new one). Resident tiles stay; a rewritten file gets a new id.
    pub fn forget_names(&self) {
        lock(&self.files).names.clear();
    }

    /// The texture file `name` resolves to in `dirs` (absolute names as they are), its id and
    /// header; a plain image is converted to a texture on first use, with a warning. A name not
    /// on disk is fetched from `source` when it has it (a farm worker's job files). Memoised
    /// until [`TextureCache::forget_names`], except a failed fetch (the next lookup tries again).
    pub fn resolve(&self, name: &str, dirs: &[PathBuf], source: Option<&dyn super::source::FileSource>) -> Result<(u32, Arc<TextureHeader>), String> {
        let key = (name.to_string(), dirs.to_vec());
        if let Some(found) = lock(&self.files).names.get(&key) {
            return found.clone();
        }
        let path = match source {
            None => Ok(super::find_in(name, dirs)),
            Some(source) => super::find_or_fetch(name, dirs, source),
        };
        let found = match path {
            Err(fetch_failed) => {
                tracing::warn!("{fetch_failed}");
                return Err(fetch_failed);
            }
            Ok(Some(path)) => self.open(&path).map_err(|e| e.to_string()),
            Ok(None) => {
                let tried: Vec<String> = dirs.iter().map(|d| d.join(name).display().to_string()).collect();
                Err(format!("texture \"{name}\" not found (looked for {})", if tried.is_empty() { name.to_string() } else { tried.join(", ") }))
            }
        };
        if let Err(e) = &found {
            tracing::warn!("{e}");
        }
        lock(&self.files).names.insert(key, found.clone());
        found
    }

    /// Opens (or finds open) the texture file at `path`.
    pub fn open(&self, path: &Path) -> Result<(u32, Arc<TextureHeader>), TextureError> {
        let meta = std::fs::metadata(path).map_err(|e| TextureError::Read { path: path.to_path_buf(), message: e.to_string() })?;
        let identity = (path.to_path_buf(), meta.modified().ok(), meta.len());
        let known = |files: &Files| files.by_identity.get(&identity).map(|&id| (id, files.headers[id as usize].clone()));
        if let Some(found) = known(&lock(&self.files)) {
            return Ok(found);
        }
        let _opening = lock(&self.opening);
        if let Some(found) = known(&lock(&self.files)) {
            // Opened (or converted) by another thread while this one waited.
            return Ok(found);
        }
        let header = match TextureHeader::open(path)? {
            Some(h) => h,
            None => {
                let converted = super::convert_on_first_use(path, &identity)?;
                self.converted.fetch_add(1, Ordering::Relaxed);
                TextureHeader::open(&converted)?.ok_or_else(|| TextureError::Read { path: converted.clone(), message: "the converted texture does not read back".into() })?
            }
        };
        let header = Arc::new(header);
        let mut files = lock(&self.files);
        let id = files.headers.len() as u32;
        files.headers.push(header.clone());
        files.by_identity.insert(identity, id);
        Ok((id, header))
    }

    /// Tile `index` of directory `image` of file `file` (whose header is `header`).
    pub fn tile(&self, file: u32, header: &TextureHeader, image: u32, index: u32) -> Result<Tile, TextureError> {
        let key = (file, image, index);
        {
            let mut tiles = lock(&self.tiles);
            tiles.clock += 1;
            let now = tiles.clock;
            if let Some((tile, age)) = tiles.resident.get_mut(&key) {
                let (tile, old) = (tile.clone(), std::mem::replace(age, now));
                tiles.by_age.remove(&old);
                tiles.by_age.insert(now, key);
                self.hits.fetch_add(1, Ordering::Relaxed);
                return Ok(tile);
            }
        }
        self.misses.fetch_add(1, Ordering::Relaxed);
        let mut texels = Vec::new();
        let read = {
            let mut handles = lock(&self.handles);
            handles.clock += 1;
            let now = handles.clock;
            if !handles.open.contains_key(&file) {
                if handles.open.len() >= MAX_OPEN_FILES
                    && let Some(&oldest) = handles.open.iter().min_by_key(|(_, (_, age))| *age).map(|(id, _)| id)
                {
                    handles.open.remove(&oldest);
                }
                let f = std::fs::File::open(&header.path).map_err(|e| TextureError::Read { path: header.path.clone(), message: e.to_string() })?;
                self.opens.fetch_add(1, Ordering::Relaxed);
                handles.open.insert(file, (f, now));
            }
            let Some((f, age)) = handles.open.get_mut(&file) else {
                return Err(TextureError::Read { path: header.path.clone(), message: "lost its handle".into() });
            };
            *age = now;
            read_tile(header, f, image as usize, index as usize, &mut texels)?
        };
        self.bytes_read.fetch_add(read, Ordering::Relaxed);
        let tile: Tile = Arc::new(texels);
        let size = (tile.len() * std::mem::size_of::<f32>()) as u64;
        let mut tiles = lock(&self.tiles);
        if let Some((existing, _)) = tiles.resident.get(&key) {
            // Another thread read it meanwhile: the same texels.
            return Ok(existing.clone());
        }
        let limit = self.limit.load(Ordering::Relaxed);
        while tiles.bytes + size > limit {
            let Some((_, oldest)) = tiles.by_age.pop_first() else { break };
            if let Some((t, _)) = tiles.resident.remove(&oldest) {
                tiles.bytes -= (t.len() * std::mem::size_of::<f32>()) as u64;
                self.evictions.fetch_add(1, Ordering::Relaxed);
            }
        }
        tiles.clock += 1;
        let now = tiles.clock;
        tiles.resident.insert(key, (tile.clone(), now));
        tiles.by_age.insert(now, key);
        tiles.bytes += size;
        self.peak.fetch_max(tiles.bytes, Ordering::Relaxed);
        Ok(tile)
    }
}
