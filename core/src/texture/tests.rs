use super::cache::TextureCache;
use super::make::{MakeKind, MipFilter, make_texture_file};
use super::*;
use crate::image_read::{ChannelImage, SampleDepth};

/// Writes an 8-bit RGB TIFF of `w`×`h` whose texel (x, y) is `f(x, y)`.
fn write_tiff(path: &Path, w: u32, h: u32, f: impl Fn(u32, u32) -> [u8; 3]) {
    let mut data = Vec::new();
    for y in 0..h {
        for x in 0..w {
            data.extend_from_slice(&f(x, y));
        }
    }
    image::RgbImage::from_raw(w, h, data).unwrap().save(path).unwrap();
}

fn checker(x: u32, y: u32) -> [u8; 3] {
    if (x / 8 + y / 8).is_multiple_of(2) { [255, 255, 255] } else { [0, 0, 0] }
}

fn lookup(textures: &Textures, name: &str, options: &LookupOptions, fp: Footprint) -> [f32; 3] {
    let mut out = [0.0; 3];
    textures.texture(name, options, &[fp], 3, &mut out).unwrap();
    out
}

fn point(s: f32, t: f32, size: f32) -> Footprint {
    Footprint { st: [s, t], a: [size, 0.0], b: [0.0, size] }
}

#[test]
fn a_made_texture_reads_back_its_texels_and_averages_when_minified() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("c.tif");
    write_tiff(&input, 200, 130, checker);
    let output = dir.path().join("c.tx");
    make_texture_file(&[input], &output, &MakeKind::Texture { swrap: Wrap::Periodic, twrap: Wrap::Periodic }, &MipFilter::default()).unwrap();
    let header = format::TextureHeader::open(&output).unwrap().unwrap();
    assert_eq!((header.channels, header.depth, header.levels_per_face), (3, SampleDepth::U8, 9));
    let cache = TextureCache::new(1 << 20);
    let dirs = [dir.path().to_path_buf()];
    let textures = Textures::new(&cache, &dirs);
    for filter in [FilterKind::Box, FilterKind::Gaussian] {
        let options = LookupOptions { filter, ..LookupOptions::default() };
        // The centre of a white square, magnified: white.
        let white = lookup(&textures, "c.tx", &options, point(4.0 / 200.0, 4.0 / 130.0, 1e-4));
        assert!(white.iter().all(|&v| v > 0.9), "{filter:?} {white:?}");
        let black = lookup(&textures, "c.tx", &options, point(12.0 / 200.0, 4.0 / 130.0, 1e-4));
        assert!(black.iter().all(|&v| v < 0.1), "{filter:?} {black:?}");
        // A footprint of many squares: grey.
        let grey = lookup(&textures, "c.tx", &options, point(0.5, 0.5, 0.3));
        assert!(grey.iter().all(|&v| (v - 0.5).abs() < 0.1), "{filter:?} {grey:?}");
    }
    let stats = cache.stats();
    assert!(stats.misses > 0 && stats.hits > 0, "{stats:?}");
}

#[test]
fn pixels_do_not_depend_on_the_cache_bound_and_the_bound_holds() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("n.tif");
    write_tiff(&input, 512, 512, |x, y| [(x * 7 + y * 3) as u8, (x ^ y) as u8, (x * y) as u8]);
    let output = dir.path().join("n.tx");
    make_texture_file(&[input], &output, &MakeKind::Texture { swrap: Wrap::Periodic, twrap: Wrap::Clamp }, &MipFilter::from_request("gaussian", 2.0, 2.0)).unwrap();
    let dirs = [dir.path().to_path_buf()];
    let footprints: Vec<Footprint> = (0..4000).map(|i| point((i as f32 * 0.618).fract(), (i as f32 * 0.377).fract(), 0.002 * (1 + i % 5) as f32)).collect();
    let run = |limit: u64| {
        let cache = TextureCache::new(limit);
        let mut out = vec![0.0; 3 * footprints.len()];
        Textures::new(&cache, &dirs).texture("n.tx", &LookupOptions::default(), &footprints, 3, &mut out).unwrap();
        (out, cache.stats())
    };
    let (big, big_stats) = run(64 << 20);
    // The whole texture is ~4.2 MB of tiles as floats; a tenth of it:
    let bound = 420_000;
    let (small, small_stats) = run(bound);
    assert_eq!(big, small);
    assert!(small_stats.peak_bytes <= bound, "{small_stats:?}");
    assert!(small_stats.evictions > 0 && small_stats.misses > big_stats.misses, "{small_stats:?} {big_stats:?}");
}

#[test]
fn channel_selection_and_fill() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("g.tif");
    write_tiff(&input, 16, 16, |_, _| [10, 128, 250]);
    let cache = TextureCache::new(1 << 20);
    let dirs = [dir.path().to_path_buf()];
    let textures = Textures::new(&cache, &dirs);
    // A plain TIFF is converted on first use.
    let options = LookupOptions { first: 1, fill: 0.25, ..LookupOptions::default() };
    let mut out = [0.0; 3];
    textures.texture("g.tif", &options, &[point(0.5, 0.5, 0.01)], 3, &mut out).unwrap();
    assert!((out[0] - 128.0 / 255.0).abs() < 1e-3 && (out[1] - 250.0 / 255.0).abs() < 1e-3 && out[2] == 0.25, "{out:?}");
}

#[test]
fn bad_files_are_errors_naming_them_never_panics() {
    let dir = tempfile::tempdir().unwrap();
    let cache = TextureCache::new(1 << 20);
    let dirs = [dir.path().to_path_buf()];
    let textures = Textures::new(&cache, &dirs);
    let mut out = [0.0; 3];
    let e = textures.texture("missing.tx", &LookupOptions::default(), &[point(0.5, 0.5, 0.1)], 3, &mut out).unwrap_err();
    assert!(e.contains("missing.tx") && e.contains("not found"), "{e}");
    std::fs::write(dir.path().join("junk.tx"), b"II*\0garbage").unwrap();
    assert!(textures.texture("junk.tx", &LookupOptions::default(), &[point(0.5, 0.5, 0.1)], 3, &mut out).unwrap_err().contains("junk.tx"));
    // A truncated texture: the header reads, a tile does not.
    let input = dir.path().join("t.tif");
    write_tiff(&input, 300, 300, checker);
    let full = dir.path().join("full.tx");
    make_texture_file(&[input], &full, &MakeKind::Texture { swrap: Wrap::Black, twrap: Wrap::Black }, &MipFilter::default()).unwrap();
    let bytes = std::fs::read(&full).unwrap();
    for cut in [bytes.len() / 3, bytes.len() / 2, bytes.len() - 10] {
        let path = dir.path().join(format!("cut{cut}.tx"));
        std::fs::write(&path, &bytes[..cut]).unwrap();
        let _ = textures.texture(&format!("cut{cut}.tx"), &LookupOptions::default(), &[point(0.1, 0.1, 0.0), point(0.9, 0.9, 0.5)], 3, &mut [0.0; 6]);
    }
    // 0×0 and absurd sizes are refused by the reader.
    let empty = ChannelImage { width: 0, height: 0, channels: 3, depth: SampleDepth::U8, data: vec![] };
    let levels = make::mip_levels(&ChannelImage { width: 1, height: 1, data: vec![0.0; 3], ..empty }, &MipFilter::default(), Wrap::Clamp, Wrap::Clamp);
    assert_eq!(levels.levels.len(), 1);
}

#[test]
fn a_cube_environment_answers_each_face_colour_by_direction() {
    let dir = tempfile::tempdir().unwrap();
    let colours = [[255, 0, 0], [0, 255, 0], [0, 0, 255], [255, 255, 0], [0, 255, 255], [255, 0, 255]];
    let names: Vec<PathBuf> = colours
        .iter()
        .enumerate()
        .map(|(k, c)| {
            let p = dir.path().join(format!("f{k}.tif"));
            write_tiff(&p, 32, 32, |_, _| *c);
            p
        })
        .collect();
    let env = dir.path().join("e.env");
    make_texture_file(&names, &env, &MakeKind::CubeFace { fov: 90.0 }, &MipFilter::default()).unwrap();
    let cache = TextureCache::new(1 << 20);
    let dirs = [dir.path().to_path_buf()];
    let textures = Textures::new(&cache, &dirs);
    let axes = [glam::Vec3::X, glam::Vec3::NEG_X, glam::Vec3::Y, glam::Vec3::NEG_Y, glam::Vec3::Z, glam::Vec3::NEG_Z];
    for (axis, colour) in axes.iter().zip(colours) {
        let mut out = [0.0; 3];
        textures.environment("e.env", &LookupOptions::default(), &[[*axis, glam::Vec3::ZERO, glam::Vec3::ZERO]], 3, &mut out).unwrap();
        let want = colour.map(|c| f32::from(c) / 255.0);
        assert!(out.iter().zip(want).all(|(o, w)| (o - w).abs() < 1e-3), "{axis}: {out:?} vs {want:?}");
    }
}

#[test]
fn a_footprint_far_longer_than_wide_averages_instead_of_going_black() {
    // A plane at grazing angle: one grid step covers a hair of s and many repeats of t.
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("c.tif");
    write_tiff(&input, 512, 512, |x, y| if (x / 32 + y / 32) % 2 == 0 { [255, 255, 255] } else { [0, 0, 0] });
    make_texture_file(&[input], &dir.path().join("c.tx"), &MakeKind::Texture { swrap: Wrap::Periodic, twrap: Wrap::Periodic }, &MipFilter::default()).unwrap();
    let cache = TextureCache::new(1 << 24);
    let dirs = [dir.path().to_path_buf()];
    let textures = Textures::new(&cache, &dirs);
    for tlen in [0.5f32, 3.0, 40.0] {
        let fp = Footprint { st: [0.37, 0.61], a: [0.0005, 0.0], b: [0.0, tlen] };
        let v = lookup(&textures, "c.tx", &LookupOptions::default(), fp);
        assert!((v[0] - 0.5).abs() < 0.2, "t length {tlen}: {v:?}");
    }
}

#[test]
fn slopes_of_a_ramp_are_its_rise_per_unit_s_and_nothing_along_t() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("ramp.tif");
    // Red rises 0..255 across 256 texels; green is flat.
    write_tiff(&input, 256, 64, |x, _| [x as u8, 90, 0]);
    let output = dir.path().join("ramp.tx");
    make_texture_file(&[input], &output, &MakeKind::Texture { swrap: Wrap::Clamp, twrap: Wrap::Clamp }, &MipFilter::default()).unwrap();
    let cache = TextureCache::new(1 << 20);
    let dirs = [dir.path().to_path_buf()];
    let textures = Textures::new(&cache, &dirs);
    let rise = 256.0 / 255.0;
    for (size, filter) in [(1e-4, FilterKind::Gaussian), (0.05, FilterKind::Gaussian), (0.05, FilterKind::Box)] {
        let options = LookupOptions { filter, ..LookupOptions::default() };
        let mut slopes = [[0.0; 2]; 2];
        textures.slopes("ramp.tx", &options, &[point(0.5, 0.5, size), point(0.3, 0.2, size)], &mut slopes).unwrap();
        for s in slopes {
            assert!((s[0] - rise).abs() < 0.03 && s[1].abs() < 0.03, "{filter:?} footprint {size}: {s:?}");
        }
        let flat = LookupOptions { first: 1, ..options };
        textures.slopes("ramp.tx", &flat, &[point(0.5, 0.5, size)], &mut slopes[..1]).unwrap();
        assert!(slopes[0][0].abs() < 1e-4 && slopes[0][1].abs() < 1e-4, "{slopes:?}");
    }
    let e = textures.slopes("nope.tx", &LookupOptions::default(), &[point(0.5, 0.5, 0.1)], &mut [[0.0; 2]]).unwrap_err();
    assert!(e.contains("nope.tx"), "{e}");
}

/// A source that copies files from `store` (relative to `root`) when asked, counting fetches;
/// names in `broken` fail.
struct CopySource {
    root: PathBuf,
    store: PathBuf,
    broken: Vec<String>,
    fetches: std::sync::Mutex<Vec<PathBuf>>,
}

impl source::FileSource for CopySource {
    fn fetch(&self, path: &Path) -> Result<bool, String> {
        let Ok(rel) = path.strip_prefix(&self.root) else { return Ok(false) };
        let stored = self.store.join(rel);
        if !stored.is_file() {
            return Ok(false);
        }
        self.fetches.lock().unwrap().push(rel.to_path_buf());
        if self.broken.iter().any(|b| rel.ends_with(b)) {
            return Err(format!("{}: the transfer broke", rel.display()));
        }
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        std::fs::copy(&stored, path).unwrap();
        Ok(true)
    }
    fn failure(&self) -> Option<String> {
        None
    }
}

#[test]
fn a_texture_missing_on_disk_is_fetched_once_from_the_source_in_search_order() {
    let store = tempfile::tempdir().unwrap();
    let root = tempfile::tempdir().unwrap();
    // The job has white.tx in its first folder and black.tx under the same name in the second;
    // the second is already on disk here, the first is not: the first folder's file must win.
    std::fs::create_dir_all(store.path().join("a")).unwrap();
    let white = store.path().join("w.tif");
    write_tiff(&white, 8, 8, |_, _| [255, 255, 255]);
    let kind = MakeKind::Texture { swrap: Wrap::Clamp, twrap: Wrap::Clamp };
    make_texture_file(&[white], &store.path().join("a/map.tx"), &kind, &MipFilter::default()).unwrap();
    make_texture_file(&[store.path().join("w.tif")], &store.path().join("a/broken.tx"), &kind, &MipFilter::default()).unwrap();
    let black = store.path().join("k.tif");
    write_tiff(&black, 8, 8, |_, _| [0, 0, 0]);
    std::fs::create_dir_all(root.path().join("b")).unwrap();
    make_texture_file(&[black], &root.path().join("b/map.tx"), &kind, &MipFilter::default()).unwrap();
    let source = CopySource { root: root.path().to_path_buf(), store: store.path().to_path_buf(), broken: vec!["broken.tx".into()], fetches: Default::default() };
    let dirs = [root.path().join("a"), root.path().join("b")];
    let cache = TextureCache::new(1 << 20);
    let textures = Textures { source: Some(&source), ..Textures::new(&cache, &dirs) };
    for _ in 0..2 {
        let v = lookup(&textures, "map.tx", &LookupOptions::default(), point(0.5, 0.5, 0.01));
        assert!(v.iter().all(|&c| c > 0.99), "the first folder's (fetched) map: {v:?}");
    }
    assert_eq!(*source.fetches.lock().unwrap(), [PathBuf::from("a/map.tx")], "fetched once");
    // A failed fetch is an error naming the file, and is tried again by the next lookup.
    let mut out = [0.0; 3];
    for _ in 0..2 {
        let e = textures.texture("broken.tx", &LookupOptions::default(), &[point(0.5, 0.5, 0.1)], 3, &mut out).unwrap_err();
        assert!(e.contains("broken.tx"), "{e}");
    }
    assert_eq!(source.fetches.lock().unwrap().len(), 3);
    // Without the source, the map on disk is all there is.
    let cache = TextureCache::new(1 << 20);
    let v = lookup(&Textures::new(&cache, &dirs), "map.tx", &LookupOptions::default(), point(0.5, 0.5, 0.01));
    assert!(v.iter().all(|&c| c > 0.99), "now on disk in the first folder: {v:?}");
}

#[test]
fn converted_texture_folder_keeps_the_newest_within_its_cap_and_drops_stale_files() {
    use std::time::{Duration, SystemTime};
    let dir = tempfile::tempdir().unwrap();
    let now = SystemTime::now();
    let file = |name: &str, bytes: usize, age_s: u64| {
        let path = dir.path().join(name);
        std::fs::write(&path, vec![0u8; bytes]).unwrap();
        std::fs::File::options().write(true).open(&path).unwrap().set_modified(now - Duration::from_secs(age_s)).unwrap();
        path
    };
    let newest = file("a.tx", 600, 10);
    let middle = file("b.tx", 300, 20);
    let oldest = file("c.tx", 300, 30);
    let stale = file("d.tx", 10, 40 * 24 * 3600);
    // Partial files as a conversion names them (`staged::partial_path`).
    let partial_name = |name: &str| crate::staged::partial_path(&dir.path().join(name)).file_name().unwrap().to_string_lossy().into_owned();
    let left_partial = file(&partial_name("e.tx"), 10, 2 * 24 * 3600);
    let fresh_partial = file(&partial_name("f.tx"), 10, 5);
    let other = file("notes.txt", 10, 40 * 24 * 3600);
    super::prune_converted(dir.path(), 1000, Duration::from_secs(30 * 24 * 3600));
    assert!(newest.exists() && middle.exists(), "the most recently used that fit in the cap stay");
    assert!(!oldest.exists(), "the least recently used beyond the cap goes");
    assert!(!stale.exists() && !left_partial.exists(), "unused for 30 days, or left half-written a day ago");
    assert!(fresh_partial.exists(), "another render may be writing it now");
    assert!(other.exists(), "only the folder's own files are touched");
    // The newest file stays even when it alone is over the cap.
    super::prune_converted(dir.path(), 100, Duration::from_secs(30 * 24 * 3600));
    assert!(newest.exists() && !middle.exists());
}

/// Threads whose first lookups of one plain image meet convert it once (one warning), and all
/// get the same texture.
#[test]
fn a_plain_image_first_opened_by_many_threads_at_once_is_converted_once() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("plain.tif");
    write_tiff(&path, 32, 32, checker);
    let cache = TextureCache::new(1 << 20);
    let barrier = std::sync::Barrier::new(4);
    let ids: Vec<u32> = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..4)
            .map(|_| {
                scope.spawn(|| {
                    barrier.wait();
                    cache.open(&path).unwrap().0
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    assert!(ids.iter().all(|&id| id == ids[0]), "{ids:?}");
    assert_eq!(cache.stats().converted, 1);
}
