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

/// Each axis's direction in cube environment `name` finds its face's colour (+x −x +y −y +z −z).
fn assert_faces(textures: &Textures, name: &str, colours: [[u8; 3]; 6]) {
    let axes = [glam::Vec3::X, glam::Vec3::NEG_X, glam::Vec3::Y, glam::Vec3::NEG_Y, glam::Vec3::Z, glam::Vec3::NEG_Z];
    for (axis, colour) in axes.iter().zip(colours) {
        let mut out = [0.0; 3];
        textures.environment(name, &LookupOptions::default(), &[[*axis, glam::Vec3::ZERO, glam::Vec3::ZERO]], 3, &mut out).unwrap();
        let want = colour.map(|c| f32::from(c) / 255.0);
        assert!(out.iter().zip(want).all(|(o, w)| (o - w).abs() < 1e-3), "{axis}: {out:?} vs {want:?}");
    }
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
    assert_faces(&textures, "e.env", colours);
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

/// A Pixar tag's value as another tool writes it.
enum PixarValue<'a> {
    /// An ASCII tag.
    Text(&'a str),
    /// Float tags (one, or sixteen for a matrix).
    Floats(&'a [f32]),
}

/// Samples of a TIFF written in a test: 8-bit RGB or one float channel.
enum Samples {
    /// Interleaved RGB.
    Rgb8(Vec<u8>),
    /// One channel of floats.
    GrayF32(Vec<f32>),
}

/// Writes a TIFF another tool might have made: `w`×`h`, tiled `tile`×`tile` (uncompressed, edge
/// tiles padded) or in LZW strips (`None`), with `tags` (Pixar tag number and value).
fn write_foreign_tiff(path: &Path, w: u32, h: u32, samples: &Samples, tile: Option<u32>, tags: &[(u16, PixarValue)]) {
    use tiff::encoder::{Compression, TiffEncoder, colortype};
    use tiff::tags::Tag;
    let file = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    let put = |dir: &mut tiff::encoder::DirectoryEncoder<'_, _, _>| {
        for (tag, value) in tags {
            match value {
                PixarValue::Text(s) => dir.write_tag(Tag::Unknown(*tag), *s).unwrap(),
                PixarValue::Floats(f) => dir.write_tag(Tag::Unknown(*tag), *f).unwrap(),
            }
        }
    };
    let Some(tile) = tile else {
        let mut encoder = TiffEncoder::new(file).unwrap().with_compression(Compression::Lzw);
        match samples {
            Samples::Rgb8(v) => {
                let mut image = encoder.new_image::<colortype::RGB8>(w, h).unwrap();
                put(image.encoder());
                image.write_data(v).unwrap();
            }
            Samples::GrayF32(v) => {
                let mut image = encoder.new_image::<colortype::Gray32Float>(w, h).unwrap();
                put(image.encoder());
                image.write_data(v).unwrap();
            }
        }
        return;
    };
    let (channels, bytes, format) = match samples {
        Samples::Rgb8(_) => (3usize, 1usize, 1u16),
        Samples::GrayF32(_) => (1, 4, 3),
    };
    let texel = |x: u32, y: u32| -> Vec<u8> {
        let at = (y.min(h - 1) * w + x.min(w - 1)) as usize * channels;
        match samples {
            Samples::Rgb8(v) => v[at..at + 3].to_vec(),
            Samples::GrayF32(v) => v[at].to_ne_bytes().to_vec(),
        }
    };
    let mut encoder = TiffEncoder::new(file).unwrap();
    let mut dir = encoder.image_directory().unwrap();
    let (mut offsets, mut counts) = (Vec::new(), Vec::new());
    for ty in 0..h.div_ceil(tile) {
        for tx in 0..w.div_ceil(tile) {
            let raw: Vec<u8> = (ty * tile..(ty + 1) * tile).flat_map(|y| (tx * tile..(tx + 1) * tile).flat_map(move |x| texel(x, y))).collect();
            offsets.push(dir.write_data(raw.as_slice()).unwrap() as u32);
            counts.push(raw.len() as u32);
        }
    }
    dir.write_tag(Tag::ImageWidth, w).unwrap();
    dir.write_tag(Tag::ImageLength, h).unwrap();
    dir.write_tag(Tag::BitsPerSample, &vec![(bytes * 8) as u16; channels][..]).unwrap();
    dir.write_tag(Tag::Compression, 1u16).unwrap();
    dir.write_tag(Tag::PhotometricInterpretation, if channels == 3 { 2u16 } else { 1u16 }).unwrap();
    dir.write_tag(Tag::SamplesPerPixel, channels as u16).unwrap();
    dir.write_tag(Tag::PlanarConfiguration, 1u16).unwrap();
    dir.write_tag(Tag::TileWidth, tile).unwrap();
    dir.write_tag(Tag::TileLength, tile).unwrap();
    dir.write_tag(Tag::TileOffsets, &offsets[..]).unwrap();
    dir.write_tag(Tag::TileByteCounts, &counts[..]).unwrap();
    dir.write_tag(Tag::SampleFormat, &vec![format; channels][..]).unwrap();
    put(&mut dir);
    dir.finish().unwrap();
}

/// Red left half, blue right half.
fn halves(w: u32, h: u32) -> Samples {
    Samples::Rgb8((0..h).flat_map(|_| (0..w).flat_map(move |x| if x < w / 2 { [255, 0, 0] } else { [0, 0, 255] })).collect())
}

fn header_of(cache: &TextureCache, path: &Path) -> std::sync::Arc<format::TextureHeader> {
    cache.open(path).unwrap().1
}

#[test]
fn pixar_wrap_modes_of_a_tiled_8_bit_texture_are_kept_instead_of_black() {
    let dir = tempfile::tempdir().unwrap();
    // txmake and maketx write "swrap,twrap".
    write_foreign_tiff(
        &dir.path().join("t.tex"),
        32,
        24,
        &halves(32, 24),
        Some(16),
        &[(pixar::TEXTURE_FORMAT, PixarValue::Text("Plain Texture")), (pixar::WRAP_MODES, PixarValue::Text("periodic,clamp"))],
    );
    let cache = TextureCache::new(1 << 20);
    let header = header_of(&cache, &dir.path().join("t.tex"));
    assert_eq!((header.kind, header.swrap, header.twrap, header.channels), (MapKind::Texture, Wrap::Periodic, Wrap::Clamp, 3));
    let dirs = [dir.path().to_path_buf()];
    let textures = Textures::new(&cache, &dirs);
    let options = LookupOptions { filter: FilterKind::Box, ..LookupOptions::default() };
    // Past s = 1 periodic: the left (red) half again; past t = 1 clamped: the last row (red).
    let red = [1.0, 0.0, 0.0];
    for (s, t) in [(1.2, 0.5), (0.2, 1.4), (-0.8, -0.3)] {
        let got = lookup(&textures, "t.tex", &options, point(s, t, 1e-3));
        assert!(got.iter().zip(red).all(|(g, w)| (g - w).abs() < 0.02), "({s}, {t}): {got:?}");
    }
}

#[test]
fn pixar_wrap_modes_of_stripped_and_tiled_float_textures_are_kept_teqser_maketx_and_old_aqsis_spellings() {
    let dir = tempfile::tempdir().unwrap();
    // A ramp 0..4 along s (floats keep values above 1).
    let ramp = Samples::GrayF32((0..8).flat_map(|_| (0..16).map(|x| x as f32 * 4.0 / 15.0)).collect());
    write_foreign_tiff(
        &dir.path().join("clamp.tif"),
        16,
        8,
        &ramp,
        None,
        &[(pixar::TEXTURE_FORMAT, PixarValue::Text("Plain Texture")), (pixar::WRAP_MODES, PixarValue::Text("clamp periodic box 1.000000 1.000000"))],
    );
    write_foreign_tiff(
        &dir.path().join("black.tif"),
        16,
        8,
        &ramp,
        None,
        &[(pixar::TEXTURE_FORMAT, PixarValue::Text("Plain Texture")), (pixar::WRAP_MODES, PixarValue::Text("black black"))],
    );
    // The same ramp in 16×16 tiles (a tile taller than the image), maketx's spelling.
    write_foreign_tiff(
        &dir.path().join("tiled.tif"),
        16,
        8,
        &ramp,
        Some(16),
        &[(pixar::TEXTURE_FORMAT, PixarValue::Text("Plain Texture")), (pixar::WRAP_MODES, PixarValue::Text("clamp,periodic"))],
    );
    let cache = TextureCache::new(1 << 20);
    let clamp = header_of(&cache, &dir.path().join("clamp.tif"));
    assert_eq!((clamp.swrap, clamp.twrap, clamp.depth, clamp.channels), (Wrap::Clamp, Wrap::Periodic, SampleDepth::F32, 1));
    assert_eq!((header_of(&cache, &dir.path().join("black.tif")).swrap, header_of(&cache, &dir.path().join("black.tif")).twrap), (Wrap::Black, Wrap::Black));
    let dirs = [dir.path().to_path_buf()];
    let textures = Textures::new(&cache, &dirs);
    let options = LookupOptions { filter: FilterKind::Box, ..LookupOptions::default() };
    let one = |name: &str, s: f32, t: f32| {
        let mut out = [0.0];
        textures.texture(name, &options, &[point(s, t, 1e-3)], 1, &mut out).unwrap();
        out[0]
    };
    // Past s = 1 clamped: the last column's 4; past t = 1 periodic: the same ramp.
    assert!((one("clamp.tif", 1.5, 0.5) - 4.0).abs() < 0.05, "{}", one("clamp.tif", 1.5, 0.5));
    assert!((one("clamp.tif", 0.5, 1.5) - one("clamp.tif", 0.5, 0.5)).abs() < 1e-4);
    assert_eq!(one("black.tif", 1.5, 0.5), 0.0);
    for (s, t) in [(1.5, 0.5), (0.5, 1.5), (0.3, 0.7)] {
        assert_eq!(one("tiled.tif", s, t), one("clamp.tif", s, t), "({s}, {t})");
    }
}

#[test]
fn a_pixar_latlong_environment_loads_as_an_environment() {
    let dir = tempfile::tempdir().unwrap();
    // North (t = 0, +z) half green, south half blue.
    let image = Samples::Rgb8((0..16).flat_map(|y| (0..32).flat_map(move |_| if y < 8 { [0, 255, 0] } else { [0, 0, 255] })).collect());
    write_foreign_tiff(
        &dir.path().join("sky.tex"),
        32,
        16,
        &image,
        Some(16),
        &[(pixar::TEXTURE_FORMAT, PixarValue::Text("LatLong Environment")), (pixar::WRAP_MODES, PixarValue::Text("periodic,clamp"))],
    );
    let cache = TextureCache::new(1 << 20);
    let dirs = [dir.path().to_path_buf()];
    let textures = Textures::new(&cache, &dirs);
    assert_eq!(header_of(&cache, &dir.path().join("sky.tex")).kind, MapKind::LatLong);
    assert_eq!(textures.info("sky.tex").unwrap().kind, "environment");
    for (d, want) in [(glam::Vec3::Z, [0.0, 1.0, 0.0]), (glam::Vec3::NEG_Z, [0.0, 0.0, 1.0])] {
        let mut out = [0.0; 3];
        textures.environment("sky.tex", &LookupOptions::default(), &[[d, glam::Vec3::ZERO, glam::Vec3::ZERO]], 3, &mut out).unwrap();
        assert!(out.iter().zip(want).all(|(o, w)| (o - w).abs() < 1e-3), "{d}: {out:?}");
    }
}

#[test]
fn a_pixar_cube_face_environment_splits_its_three_by_two_image_into_faces() {
    let dir = tempfile::tempdir().unwrap();
    // teqser's layout: +x +y +z on the top row, -x -y -z beneath.
    let colours = [[255, 0, 0], [0, 255, 0], [0, 0, 255], [255, 255, 0], [0, 255, 255], [255, 0, 255]];
    let face_at = |x: u32, y: u32| {
        let (col, row) = ((x / 8) as usize, (y / 8) as usize);
        colours[col * 2 + row]
    };
    let image = Samples::Rgb8((0..16).flat_map(|y| (0..24).flat_map(move |x| face_at(x, y))).collect());
    write_foreign_tiff(
        &dir.path().join("cube.env"),
        24,
        16,
        &image,
        None,
        &[(pixar::TEXTURE_FORMAT, PixarValue::Text("CubeFace Environment")), (pixar::FOV_COT, PixarValue::Floats(&[1.0]))],
    );
    let cache = TextureCache::new(1 << 20);
    let header = header_of(&cache, &dir.path().join("cube.env"));
    assert_eq!((header.kind, header.faces(), header.fov), (MapKind::CubeFace, 6, 90.0));
    let dirs = [dir.path().to_path_buf()];
    let textures = Textures::new(&cache, &dirs);
    assert_faces(&textures, "cube.env", colours);
}

#[test]
fn malformed_pixar_tags_warn_naming_the_file_and_value_and_convert_as_before() {
    let dir = tempfile::tempdir().unwrap();
    // File, tags, the value the warning must name.
    type Case<'a> = (&'a str, &'a [(u16, PixarValue<'a>)], &'a str);
    let cases: [Case; 5] = [
        ("mirror.tif", &[(pixar::TEXTURE_FORMAT, PixarValue::Text("Plain Texture")), (pixar::WRAP_MODES, PixarValue::Text("periodic,mirror"))], "\"periodic,mirror\""),
        ("one.tif", &[(pixar::WRAP_MODES, PixarValue::Text("clamp"))], "\"clamp\""),
        ("kind.tif", &[(pixar::TEXTURE_FORMAT, PixarValue::Text("Volume Texture"))], "\"Volume Texture\""),
        ("fov.tif", &[(pixar::TEXTURE_FORMAT, PixarValue::Text("CubeFace Environment")), (pixar::FOV_COT, PixarValue::Floats(&[-1.0]))], "-1"),
        ("wrapnum.tif", &[(pixar::TEXTURE_FORMAT, PixarValue::Text("Plain Texture")), (pixar::WRAP_MODES, PixarValue::Floats(&[2.5]))], "2.5"),
    ];
    let cache = TextureCache::new(1 << 20);
    for (name, tags, value) in cases {
        let path = dir.path().join(name);
        write_foreign_tiff(&path, 24, 16, &halves(24, 16), Some(16), tags);
        let found = pixar::recognize(&path);
        assert_eq!(found.kind, None, "{name}");
        assert_eq!(found.warnings.len(), 1, "{name}: {:?}", found.warnings);
        assert!(found.warnings[0].contains(&path.display().to_string()) && found.warnings[0].contains(value), "{name}: {:?}", found.warnings);
        // As before: a plain texture, black outside.
        let header = header_of(&cache, &path);
        assert_eq!((header.kind, header.swrap, header.twrap), (MapKind::Texture, Wrap::Black, Wrap::Black), "{name}");
    }
    // A cube whose image does not split three by two.
    let odd = dir.path().join("odd.env");
    write_foreign_tiff(&odd, 20, 16, &halves(20, 16), None, &[(pixar::TEXTURE_FORMAT, PixarValue::Text("CubeFace Environment"))]);
    let found = pixar::recognize(&odd);
    assert!(found.kind.is_none() && found.warnings.len() == 1 && found.warnings[0].contains("20x16"), "{found:?}");
    // Files with no Pixar tags: nothing to say.
    let plain = dir.path().join("plain.tif");
    write_tiff(&plain, 8, 8, checker);
    assert_eq!(pixar::recognize(&plain), pixar::Recognized::default());
}

/// The cache file name the conversion before Pixar tags (salt "wrap black v2") gave a file.
fn v2_conversion_name(path: &Path) -> PathBuf {
    let meta = std::fs::metadata(path).unwrap();
    let stamp = meta.modified().unwrap().duration_since(std::time::UNIX_EPOCH).unwrap().as_nanos();
    let mut hash: u64 = 0xcbf2_9ce4_8422_2325;
    for byte in b"wrap black v2".iter().copied().chain(path.display().to_string().bytes()).chain(stamp.to_le_bytes()).chain(meta.len().to_le_bytes()) {
        hash = (hash ^ u64::from(byte)).wrapping_mul(0x0100_0000_01b3);
    }
    std::env::temp_dir().join("reyes-textures").join(format!("{hash:016x}.tx"))
}

#[test]
fn a_black_conversion_left_by_the_old_cache_key_is_not_reused_for_a_tagged_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("old.tex");
    write_foreign_tiff(
        &path,
        32,
        24,
        &halves(32, 24),
        Some(16),
        &[(pixar::TEXTURE_FORMAT, PixarValue::Text("Plain Texture")), (pixar::WRAP_MODES, PixarValue::Text("periodic,periodic"))],
    );
    // What the old conversion left for this very file: black wraps.
    let stale = v2_conversion_name(&path);
    std::fs::create_dir_all(stale.parent().unwrap()).unwrap();
    make_texture_file(std::slice::from_ref(&path), &stale, &MakeKind::Texture { swrap: Wrap::Black, twrap: Wrap::Black }, &MipFilter::default()).unwrap();
    let header = header_of(&TextureCache::new(1 << 20), &path);
    assert_ne!(header.path, stale);
    assert_eq!((header.swrap, header.twrap), (Wrap::Periodic, Wrap::Periodic));
    let _ = std::fs::remove_file(stale);
}
