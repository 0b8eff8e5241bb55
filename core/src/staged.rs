//! Files written beside their final name and renamed into place: a reader (a compositor
//! watching the folder, another render of the same scene, a texture lookup) sees the old file or
//! the new one, never half of one, and a write that fails leaves the old file and no partial.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

/// The name `path` is written under before it is renamed: hidden, in the same folder (so the
/// rename is atomic), ending in `.partial`, and this process's and this call's own (two renders,
/// or two threads, writing one name at once each write their own).
pub fn partial_path(path: &Path) -> PathBuf {
    static NEXT: AtomicU64 = AtomicU64::new(0);
    let n = NEXT.fetch_add(1, Ordering::Relaxed);
    let name = path.file_name().map_or_else(|| "file".into(), |n| n.to_string_lossy().into_owned());
    path.with_file_name(format!(".{name}.{}-{n}.partial", std::process::id()))
}

/// Runs `write` on a partial name (see [`partial_path`]) and renames the result to `path`; on
/// any failure the partial file is removed. `rename_error` turns a failed rename into `E`.
pub fn write_then_rename<E>(path: &Path, write: impl FnOnce(&Path) -> Result<(), E>, rename_error: impl FnOnce(std::io::Error) -> E) -> Result<(), E> {
    let partial = partial_path(path);
    let written = write(&partial).and_then(|()| std::fs::rename(&partial, path).map_err(rename_error));
    if written.is_err() {
        let _ = std::fs::remove_file(&partial);
    }
    written
}
