//! Patch bases (stub in main; the geometry branch provides the real table).
use glam::Mat4;
/// Basis matrix and default step for a RIB basis name.
pub fn named(name: &str) -> Option<(Mat4, u32)> {
    let _ = name;
    None
}
