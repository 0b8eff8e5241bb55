//! Fuzz target: any bytes as a texture file: the header reader, then every tile of every level
//! through the cache's reader, then a filtered lookup. Nothing may panic or exhaust memory.

#![no_main]

use libfuzzer_sys::fuzz_target;
use reyes_core::texture::cache::TextureCache;
use reyes_core::texture::{Footprint, LookupOptions, Textures};

fuzz_target!(|data: &[u8]| {
    let Ok(dir) = tempfile::tempdir() else { return };
    let path = dir.path().join("f.tx");
    if std::fs::write(&path, data).is_err() {
        return;
    }
    let cache = TextureCache::new(1 << 20);
    if let Ok((file, header)) = cache.open(&path) {
        for (image, level) in header.levels.iter().enumerate().take(64) {
            for index in 0..level.offsets.len().min(64) {
                let _ = cache.tile(file, &header, image as u32, index as u32);
            }
        }
    }
    let dirs = [dir.path().to_path_buf()];
    let fp = Footprint { st: [0.3, 0.7], a: [0.01, 0.0], b: [0.0, 0.02] };
    let mut out = [0.0f32; 4];
    let _ = Textures { cache: &cache, dirs: &dirs }.texture("f.tx", &LookupOptions::default(), &[fp], 4, &mut out);
});
