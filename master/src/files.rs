//! Content-addressed files for workers: the manifest of the files a frame's texture lookups may
//! read (path, SHA-256, size) that INIT carries, the table FetchFile serves them from by hash,
//! and the bytes sent per worker that a job's stats count.
//!
//! Workers never see the master's folders: a worker fetches each manifest file its disk cache
//! lacks once, by hash (`reyes_worker::files`), and reads the frame's textures from its copy.
//! `MakeTexture` outputs are made here, on the master, before the frame's manifest is listed
//! (docs/farm.md says why), so they travel the same way.

use crate::error::MasterError;
use reyes_proto::v1 as pb;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::{Mutex, OnceLock};
use std::time::SystemTime;

/// Folder levels walked below a texture folder (names like `maps/wood/oak.tx`).
const MAX_DEPTH: usize = 8;

/// Whether a file's first bytes are an image the texture system reads (TIFF, which our mipmapped
/// textures are too, PNG or OpenEXR) or a point cloud `texture3d()` reads: only those go into a
/// manifest, so the scene, archives and shader sources in the job folder are not shipped to
/// workers.
pub fn is_texture_like(head: &[u8]) -> bool {
    head.starts_with(b"II*\0")
        || head.starts_with(b"MM\0*")
        || head.starts_with(b"II+\0")
        || head.starts_with(b"MM\0+")
        || head.starts_with(b"\x89PNG")
        || head.starts_with(&[0x76, 0x2f, 0x31, 0x01])
        || head.starts_with(reyes_core::pointcloud::MAGIC)
}

fn first_bytes(path: &Path) -> std::io::Result<Vec<u8>> {
    use std::io::Read;
    let mut head = Vec::with_capacity(8);
    std::fs::File::open(path)?.take(8).read_to_end(&mut head)?;
    Ok(head)
}

/// Each file's size, modification time and SHA-256, by path.
type HashMemo = Mutex<HashMap<PathBuf, (u64, SystemTime, String)>>;

/// Hashes already computed, by path, size and modification time: a frame after the first, and a
/// job resubmitted with the same files, hash nothing again unless a file changed.
fn hash_memo() -> &'static HashMemo {
    static MEMO: OnceLock<HashMemo> = OnceLock::new();
    MEMO.get_or_init(Default::default)
}

fn hash_file(path: &Path) -> Result<(String, u64), MasterError> {
    let meta = std::fs::metadata(path).map_err(|e| MasterError::io(path, e))?;
    let mtime = meta.modified().unwrap_or(SystemTime::UNIX_EPOCH);
    let memo = hash_memo();
    if let Some((len, t, h)) = memo.lock().unwrap_or_else(|p| p.into_inner()).get(path)
        && *len == meta.len()
        && *t == mtime
    {
        return Ok((h.clone(), *len));
    }
    let file = std::fs::File::open(path).map_err(|e| MasterError::io(path, e))?;
    let hash = reyes_proto::sha256_hex(std::io::BufReader::new(file)).map_err(|e| MasterError::io(path, e))?;
    memo.lock().unwrap_or_else(|p| p.into_inner()).insert(path.to_path_buf(), (meta.len(), mtime, hash.clone()));
    Ok((hash, meta.len()))
}

/// One manifest entry and where the file is on the master.
#[derive(Clone, Debug)]
pub struct ManifestEntry {
    /// The file on the master.
    pub path: PathBuf,
    /// What INIT carries.
    pub file: pb::FileRef,
}

/// The texture-like files under the frame's texture folders that lie inside `file_root` (the
/// job's folder), hashed, in a stable order. Folders outside it (an absolute searchpath on the
/// master) are not listed: workers read those by their own path, as before.
pub fn manifest(file_root: &Path, dirs: &[PathBuf]) -> Result<Vec<ManifestEntry>, MasterError> {
    let mut found: Vec<PathBuf> = Vec::new();
    for dir in dirs.iter().filter(|d| d.starts_with(file_root)) {
        walk(dir, 0, &mut found);
    }
    found.sort();
    found.dedup();
    let mut entries = Vec::with_capacity(found.len());
    for path in found {
        let Ok(rel) = path.strip_prefix(file_root) else { continue };
        let rel: Vec<String> = rel.components().map(|c| c.as_os_str().to_string_lossy().into_owned()).collect();
        let (sha256, size) = hash_file(&path)?;
        entries.push(ManifestEntry { file: pb::FileRef { path: rel.join("/"), sha256, size }, path });
    }
    Ok(entries)
}

/// Adds the frame's shadow-map files (`shadow_files`, one per loaded map, `maps` of them) to the
/// manifest when every one lies inside `file_root`; true when they did, so INIT may leave the
/// maps out (workers fetch the files by hash and load them). Otherwise the maps travel whole.
pub fn add_shadow_files(file_root: &Path, shadow_files: &[PathBuf], maps: usize, manifest: &mut Vec<ManifestEntry>) -> Result<bool, MasterError> {
    if maps == 0 || shadow_files.len() != maps || !shadow_files.iter().all(|f| f.starts_with(file_root)) {
        return Ok(false);
    }
    for path in shadow_files {
        if manifest.iter().any(|e| e.path == *path) {
            continue;
        }
        let Ok(rel) = path.strip_prefix(file_root) else { return Ok(false) };
        let rel: Vec<String> = rel.components().map(|c| c.as_os_str().to_string_lossy().into_owned()).collect();
        let (sha256, size) = hash_file(path)?;
        manifest.push(ManifestEntry { file: pb::FileRef { path: rel.join("/"), sha256, size }, path: path.clone() });
    }
    Ok(true)
}

fn walk(dir: &Path, depth: usize, found: &mut Vec<PathBuf>) {
    let Ok(read) = std::fs::read_dir(dir) else { return };
    for entry in read.flatten() {
        let path = entry.path();
        let Ok(kind) = entry.file_type() else { continue };
        if kind.is_dir() && depth < MAX_DEPTH {
            walk(&path, depth + 1, found);
        } else if kind.is_file() && first_bytes(&path).is_ok_and(|h| is_texture_like(&h)) {
            found.push(path);
        }
    }
}

/// Files workers may fetch, by hash: those of the manifests sent since the master started.
#[derive(Debug, Default)]
pub struct FileTable {
    by_hash: HashMap<String, (PathBuf, String)>,
}

impl FileTable {
    /// Makes a manifest's files fetchable.
    pub fn register(&mut self, entries: &[ManifestEntry]) {
        for e in entries {
            self.by_hash.insert(e.file.sha256.clone(), (e.path.clone(), e.file.path.clone()));
        }
    }

    /// The file with `sha256` and its name in the job (for errors).
    pub fn lookup(&self, sha256: &str) -> Result<(PathBuf, String), MasterError> {
        self.by_hash.get(sha256).cloned().ok_or_else(|| MasterError::UnknownFile(format!("no file with SHA-256 {sha256} on this master")))
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests: a failed unwrap is a failed test
mod tests {
    use super::*;

    #[test]
    fn a_manifest_lists_the_images_under_the_job_folder_only() {
        let dir = tempfile::tempdir().unwrap();
        let root = dir.path().join("job");
        std::fs::create_dir_all(root.join("scene/maps")).unwrap();
        std::fs::create_dir_all(root.join("out")).unwrap();
        std::fs::write(root.join("scene/scene.rib"), b"WorldBegin\nWorldEnd\n").unwrap();
        std::fs::write(root.join("scene/maps/a.tif"), b"II*\0rest").unwrap();
        std::fs::write(root.join("out/b.png"), b"\x89PNGrest").unwrap();
        // A point cloud texture3d() reads travels too; a file starting like one does not.
        std::fs::write(root.join("out/c.ptc"), reyes_core::pointcloud::PointCloud::default().to_bytes()).unwrap();
        std::fs::write(root.join("out/d.ptc"), b"REYE").unwrap();
        std::fs::write(dir.path().join("outside.tif"), b"II*\0").unwrap();
        let dirs = vec![root.join("out"), root.join("scene"), root.join("scene/maps"), dir.path().to_path_buf()];
        let m = manifest(&root, &dirs).unwrap();
        let names: Vec<&str> = m.iter().map(|e| e.file.path.as_str()).collect();
        assert_eq!(names, ["out/b.png", "out/c.ptc", "scene/maps/a.tif"]);
        assert_eq!(m[2].file.sha256, reyes_proto::sha256_hex(&b"II*\0rest"[..]).unwrap());
        assert_eq!(m[2].file.size, 8);
        let mut table = FileTable::default();
        table.register(&m);
        assert_eq!(table.lookup(&m[0].file.sha256).unwrap().1, "out/b.png");
        assert!(matches!(table.lookup("00"), Err(MasterError::UnknownFile(_))));
    }

    #[test]
    fn shadow_maps_inside_the_job_folder_join_the_manifest_once_and_others_do_not() {
        let dir = tempfile::tempdir().unwrap();
        let root = dir.path().join("job");
        std::fs::create_dir_all(root.join("out")).unwrap();
        std::fs::write(root.join("out/key.shad"), [0x76, 0x2f, 0x31, 0x01, 9, 9]).unwrap();
        std::fs::write(root.join("out/fill.shad"), [0x76, 0x2f, 0x31, 0x01, 7]).unwrap();
        let mut m = manifest(&root, &[root.join("out")]).unwrap();
        assert_eq!(m.len(), 2, "the texture folders already hold both");
        let key = root.join("out/key.shad");
        // Twice the same map file, and one that is not in a texture folder.
        std::fs::create_dir_all(root.join("lights")).unwrap();
        std::fs::write(root.join("lights/rim.shad"), [0x76, 0x2f, 0x31, 0x01]).unwrap();
        let files = [key.clone(), root.join("lights/rim.shad")];
        assert!(add_shadow_files(&root, &files, 2, &mut m).unwrap());
        let names: Vec<&str> = m.iter().map(|e| e.file.path.as_str()).collect();
        assert_eq!(names, ["out/fill.shad", "out/key.shad", "lights/rim.shad"]);
        // A map outside the job folder (or maps without their files) travel whole: nothing added.
        let mut m2 = Vec::new();
        assert!(!add_shadow_files(&root, &[key.clone(), dir.path().join("elsewhere.shad")], 2, &mut m2).unwrap());
        assert!(!add_shadow_files(&root, &[key], 2, &mut m2).unwrap());
        assert!(!add_shadow_files(&root, &[], 0, &mut m2).unwrap());
        assert!(m2.is_empty());
    }

    #[test]
    fn a_changed_file_is_hashed_again() {
        let dir = tempfile::tempdir().unwrap();
        let f = dir.path().join("t.tif");
        std::fs::write(&f, b"II*\0one").unwrap();
        let (a, _) = hash_file(&f).unwrap();
        std::fs::write(&f, b"II*\0twotwo").unwrap();
        let (b, n) = hash_file(&f).unwrap();
        assert_ne!(a, b);
        assert_eq!(n, 10);
    }
}
