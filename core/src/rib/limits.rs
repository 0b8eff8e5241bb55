//! Parse options and resource limits: what a (possibly hostile) RIB may open and consume.

use std::path::{Component, Path, PathBuf};

/// Resource limits; a RIB exceeding one fails with [`ParseError::Limit`](super::ParseError::Limit).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Limits {
    /// Longest array (values) in one token sequence `[ … ]`.
    pub max_array_len: usize,
    /// Longest string (bytes).
    pub max_string_len: usize,
    /// Total floats + ints + string bytes read across the whole parse.
    pub max_total_values: u64,
    /// Deepest ReadArchive nesting.
    pub max_archive_depth: usize,
}

impl Default for Limits {
    fn default() -> Self {
        Self { max_array_len: 64 << 20, max_string_len: 1 << 20, max_total_values: 256 << 20, max_archive_depth: 32 }
    }
}

/// How to parse: where files may come from, limits, and whether program procedurals are allowed.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ParseOptions {
    /// Every file opened must lie under this folder (or a search path).
    pub root: PathBuf,
    /// Extra folders files may be read from (also searched for archives).
    pub search_paths: Vec<PathBuf>,
    /// Resource limits.
    pub limits: Limits,
    /// Accept `Procedural "RunProgram"` / `"DynamicLoad"` without an error (they are never run
    /// by the parser either way).
    pub allow_programs: bool,
}

impl ParseOptions {
    /// Options for a scene file: root is the scene's folder, default limits, no programs.
    pub fn for_scene(scene_path: &Path) -> ParseOptions {
        let root = match scene_path.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => PathBuf::from("."),
        };
        ParseOptions { root, search_paths: Vec::new(), limits: Limits::default(), allow_programs: false }
    }
}

/// Lexically normalises a path (resolves `.` and `..` without touching the file system).
pub fn normalize(path: &Path) -> PathBuf {
    let mut out = PathBuf::new();
    for c in path.components() {
        match c {
            Component::CurDir => {}
            Component::ParentDir => {
                let at_root = out.has_root() && out.parent().is_none();
                if !at_root && !out.pop() {
                    out.push("..");
                }
            }
            other => out.push(other.as_os_str()),
        }
    }
    out
}

/// Absolute, normalised form of `p` (relative paths are taken from the current directory).
pub fn absolute(p: &Path) -> PathBuf {
    let joined = if p.is_absolute() { p.to_path_buf() } else { std::env::current_dir().unwrap_or_default().join(p) };
    normalize(&joined)
}

/// True when `path` (absolute, normalised) is under one of `allowed` (absolute, normalised).
pub fn is_within(path: &Path, allowed: &[PathBuf]) -> bool {
    allowed.iter().any(|a| path.starts_with(a))
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn normalize_resolves_dots() {
        assert_eq!(normalize(Path::new("/a/b/../c/./d")), PathBuf::from("/a/c/d"));
        assert_eq!(normalize(Path::new("/a/../../etc")), PathBuf::from("/etc"));
    }

    #[test]
    fn within_checks_prefix_by_component() {
        let allowed = vec![PathBuf::from("/scenes/a")];
        assert!(is_within(Path::new("/scenes/a/x.rib"), &allowed));
        assert!(!is_within(Path::new("/scenes/ab/x.rib"), &allowed));
        assert!(!is_within(&normalize(Path::new("/scenes/a/../../etc/passwd")), &allowed));
    }

    #[test]
    fn for_scene_roots_at_the_scene_folder() {
        assert_eq!(ParseOptions::for_scene(Path::new("/x/y/s.rib")).root, PathBuf::from("/x/y"));
        assert_eq!(ParseOptions::for_scene(Path::new("s.rib")).root, PathBuf::from("."));
    }
}
