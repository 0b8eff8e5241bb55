//! Texture maps and environment maps: the file format, making them, the process's tile cache,
//! and filtered lookups.
//!
//! - **Format** ([`mod@format`]): a tiled TIFF, one directory per mip level (per cube face), 64×64
//!   deflate-compressed tiles, samples at the input's depth. TIFF rather than tiled OpenEXR
//!   because the `tiff` crate gives direct access to each directory's tags (tile offsets), so a
//!   tile is one seek, one read and one inflate with no per-read parsing, 8- and 16-bit inputs
//!   stay 8- and 16-bit (EXR would store them as half or float: 2-4× the bytes), and Aqsis's and
//!   PRMan's `.tx` files are TIFF too (docs/textures.md has the measurement).
//! - **2-D bakes** ([`bake`]): RSL `bake()`'s text files and `reyes maketexture --bake N`.
//! - **Making** ([`make`]): `MakeTexture`, `MakeLatLongEnvironment`, `MakeCubeFaceEnvironment`
//!   and `reyes maketexture`; inputs TIFF (8/16-bit, float, any channel count, strips or tiles),
//!   PNG, EXR. A plain image named by a lookup is converted on first use (with a warning) into
//!   the temporary folder, keyed by its path, time and size. Another tool's texture (Pixar TIFF
//!   tags, [`pixar`]) is converted the same way, keeping its wraps and kind.
//! - **Cache** ([`cache`]): one per process ([`cache::global`]), bounded by
//!   `Option "limits" "texturememory"` (KiB) or `--texture-memory`; tiles on demand, least
//!   recently used evicted; lazily opened files, a bound on open handles. Pixels never depend on
//!   the bound.
//! - **Lookups** ([`filter`], [`environment`]): EWA (gaussian) or box filtering over the
//!   footprint, the mip level from its minor axis, blended between levels; lat-long and
//!   cube-face environments by direction. [`Textures`] is what the shading language's
//!   `Lookups` and the built-in `paintedplastic`/`shinymetal` call.

pub mod bake;
pub mod builtin;
pub mod cache;
pub mod environment;
pub mod filter;
pub mod format;
pub mod make;
pub mod pixar;
pub mod source;

pub use filter::{FilterKind, Footprint, ForcedFilter, LookupOptions};

use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Why a texture could not be made or read. Each names the file.
#[derive(Debug, Clone, thiserror::Error)]
pub enum TextureError {
    /// Reading failed or the file is not a usable image.
    #[error("cannot read texture {path}: {message}")]
    Read {
        /// File.
        path: PathBuf,
        /// Why.
        message: String,
    },
    /// Writing failed.
    #[error("cannot write texture {path}: {message}")]
    Write {
        /// File.
        path: PathBuf,
        /// Why.
        message: String,
    },
}

/// What happens past a texture's edge.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum Wrap {
    /// Repeat.
    #[default]
    Periodic,
    /// The edge texel continues.
    Clamp,
    /// Zero.
    Black,
}

impl Wrap {
    /// From a RIB name (`periodic`, `clamp`, `black`).
    pub fn from_name(name: &str) -> Option<Wrap> {
        Some(match name {
            "periodic" => Wrap::Periodic,
            "clamp" => Wrap::Clamp,
            "black" => Wrap::Black,
            _ => return None,
        })
    }
    /// The RIB name.
    pub fn name(self) -> &'static str {
        match self {
            Wrap::Periodic => "periodic",
            Wrap::Clamp => "clamp",
            Wrap::Black => "black",
        }
    }
}

/// What a texture file is for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MapKind {
    /// A texture looked up by (s, t).
    Texture,
    /// An environment by longitude and latitude.
    LatLong,
    /// An environment of six cube faces.
    CubeFace,
}

impl MapKind {
    /// The name in the file's description.
    pub fn name(self) -> &'static str {
        match self {
            MapKind::Texture => "texture",
            MapKind::LatLong => "latlong",
            MapKind::CubeFace => "cube",
        }
    }
    /// From the file's description.
    pub fn from_name(name: &str) -> Option<MapKind> {
        Some(match name {
            "texture" => MapKind::Texture,
            "latlong" => MapKind::LatLong,
            "cube" => MapKind::CubeFace,
            _ => return None,
        })
    }
}

/// A frame's texture settings: where names are looked for and the cache's bound.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct FrameTextures {
    /// `Option "searchpath" "texture"` as the scene gave it (`:`-separated; `&` the previous
    /// value, `@` the default places).
    pub searchpath: Vec<String>,
    /// The folders looked in, in order, filled just before the frame renders
    /// ([`FrameTextures::resolve_dirs`]).
    pub dirs: Vec<PathBuf>,
    /// `Option "limits" "texturememory"` in KiB.
    pub memory_kib: Option<u64>,
    /// One filter for every lookup (`--texture-filter`); `None`: what each lookup asks for.
    #[serde(default)]
    pub forced_filter: Option<ForcedFilter>,
    /// Where files missing from `dirs` are fetched from (a farm worker's job files); `None`:
    /// only what is on disk.
    #[serde(skip)]
    pub source: Option<source::SharedSource>,
}

impl FrameTextures {
    /// Fills [`FrameTextures::dirs`] from the searchpath and the frame's file places: each
    /// searchpath folder relative to each place, then the places themselves.
    pub fn resolve_dirs(&mut self, places: &dyn crate::shadow::FilePlaces) {
        let bases = places.read_dirs();
        let mut dirs: Vec<PathBuf> = Vec::new();
        let mut push = |d: PathBuf| {
            if !dirs.contains(&d) {
                dirs.push(d);
            }
        };
        for entry in &self.searchpath {
            let path = Path::new(entry);
            if entry == "@" || entry == "&" {
                continue;
            }
            if path.is_absolute() {
                push(path.to_path_buf());
            } else {
                for base in &bases {
                    push(base.join(path));
                }
            }
        }
        for base in bases {
            push(base);
        }
        self.dirs = dirs;
    }

    /// Applies a `searchpath` option value (`&` keeps the previous entries in its place).
    pub fn set_searchpath(&mut self, value: &str) {
        let previous = std::mem::take(&mut self.searchpath);
        for part in value.split([':', ';']).filter(|p| !p.is_empty()) {
            if part == "&" {
                self.searchpath.extend(previous.iter().cloned());
            } else {
                self.searchpath.push(part.to_string());
            }
        }
    }
}

/// The first of `dirs` holding `name` (an absolute name as it is).
pub fn find_in(name: &str, dirs: &[PathBuf]) -> Option<PathBuf> {
    candidates(name, dirs).find(|p| p.is_file())
}

/// Where `name` is looked for, in order.
fn candidates<'a>(name: &'a str, dirs: &'a [PathBuf]) -> impl Iterator<Item = PathBuf> + 'a {
    let path = Path::new(name);
    let alone = path.is_absolute() || dirs.is_empty();
    alone.then(|| path.to_path_buf()).into_iter().chain(dirs.iter().filter(move |_| !alone).map(move |d| d.join(path)))
}

/// The first of `dirs` holding `name`, on disk or fetched from `source` when it has the file
/// there (in the same order, so the same file wins as on the machine the folders came from).
/// `Err`: a file the source has could not be fetched.
pub fn find_or_fetch(name: &str, dirs: &[PathBuf], source: &dyn source::FileSource) -> Result<Option<PathBuf>, String> {
    for path in candidates(name, dirs) {
        if path.is_file() || source.fetch(&path)? {
            return Ok(Some(path));
        }
    }
    Ok(None)
}

/// The file a lookup of `what` (an occlusion map, a point cloud) named `name` reads: the first
/// of the frame's folders holding it, fetched from the frame's source when it has it. `Err`
/// names the places looked in, or why a fetch failed.
pub fn find_file(name: &str, textures: &Textures, what: &str) -> Result<PathBuf, String> {
    let path = match textures.source {
        Some(source) => find_or_fetch(name, textures.dirs, source)?,
        None => find_in(name, textures.dirs),
    };
    path.ok_or_else(|| {
        let looked: Vec<String> = textures.dirs.iter().map(|d| d.join(name).display().to_string()).collect();
        format!("{what} \"{name}\" not found (looked for {})", if looked.is_empty() { name.to_string() } else { looked.join(", ") })
    })
}

/// Where an input image named `name` is: among the frame's places first, then the dirs.
pub fn locate(name: &str, places: &dyn crate::shadow::FilePlaces, dirs: &[PathBuf]) -> Option<PathBuf> {
    places.candidates(name).into_iter().find(|p| p.is_file()).or_else(|| find_in(name, dirs))
}

/// Converts a plain image, or another tool's texture ([`pixar`]), to a texture in the temporary
/// folder (once per path, time, size and what its tags made of it).
fn convert_on_first_use(path: &Path, identity: &(PathBuf, Option<std::time::SystemTime>, u64)) -> Result<PathBuf, TextureError> {
    let recognized = pixar::recognize(path);
    for warning in &recognized.warnings {
        tracing::warn!(texture = %path.display(), "{warning}");
    }
    // A file with no wrap modes of its own is black outside [0, 1], as in Aqsis (its default
    // wrap mode), whose images of such scenes show it.
    let plain = make::MakeKind::Texture { swrap: Wrap::Black, twrap: Wrap::Black };
    let kind = recognized.kind.as_ref().and_then(pixar::PixarKind::make_kind).unwrap_or(plain);
    // FNV-1a: a stable name for the same input on every run.
    let mut hash: u64 = 0xcbf2_9ce4_8422_2325;
    let stamp = identity.1.and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok()).map_or(0, |d| d.as_nanos());
    // The salt names how the conversion is made, and the kind what it made of the file's tags:
    // a change to either must not reuse old files (v2's were all black, whatever the tags said).
    const CONVERSION: &[u8] = b"pixar tags v3";
    let made = format!("{kind:?}");
    for byte in CONVERSION.iter().copied().chain(made.bytes()).chain(path.display().to_string().bytes()).chain(stamp.to_le_bytes()).chain(identity.2.to_le_bytes()) {
        hash = (hash ^ u64::from(byte)).wrapping_mul(0x0100_0000_01b3);
    }
    let dir = std::env::temp_dir().join("reyes-textures");
    std::fs::create_dir_all(&dir).map_err(|e| TextureError::Write { path: dir.clone(), message: e.to_string() })?;
    let out = dir.join(format!("{hash:016x}.tx"));
    if out.is_file() && matches!(format::TextureHeader::open(&out), Ok(Some(_))) {
        // Used again: the newest in the pruning order.
        let _ = std::fs::File::options().write(true).open(&out).and_then(|f| f.set_modified(std::time::SystemTime::now()));
        return Ok(out);
    }
    // Written whole, then renamed into place (`texture::format::write_texture`): a render
    // running at the same time never opens half.
    match recognized.kind.as_ref().filter(|k| **k != pixar::PixarKind::Shadow) {
        Some(pixar_kind) => {
            tracing::warn!(texture = %path.display(), converted = %out.display(), kind = ?pixar_kind, "texture made by another tool: its top level is filtered into our levels on first use (its own lower levels are not used)");
            convert_foreign(path, &out, &kind)?;
        }
        None => {
            tracing::warn!(texture = %path.display(), converted = %out.display(), "texture is not mipmapped: converted on first use (make it with MakeTexture or `reyes maketexture` to skip this)");
            make::make_texture_file(&[path.to_path_buf()], &out, &kind, &make::MipFilter::default())?;
        }
    }
    prune_converted(&dir, CONVERTED_CAP_BYTES, CONVERTED_MAX_AGE);
    Ok(out)
}

/// Makes our texture of another tool's: its top level (directory 0), cut into six faces for a
/// cube, through the same levels as `MakeTexture`.
fn convert_foreign(path: &Path, out: &Path, kind: &make::MakeKind) -> Result<(), TextureError> {
    let image = crate::image_read::read_image_channels(path).map_err(|e| TextureError::Read { path: path.to_path_buf(), message: e.to_string() })?;
    let images = match kind {
        make::MakeKind::CubeFace { .. } => pixar::cube_faces(&image).ok_or_else(|| TextureError::Read {
            path: path.to_path_buf(),
            message: format!("a cube-face environment {}x{} does not split into faces three wide and two high", image.width, image.height),
        })?,
        _ => vec![image],
    };
    make::make_texture_from_images(&images, out, kind, &make::MipFilter::default())
}

/// Most bytes of converted textures kept in the temporary folder.
const CONVERTED_CAP_BYTES: u64 = 1 << 30;

/// Converted textures unused for this long are removed.
const CONVERTED_MAX_AGE: std::time::Duration = std::time::Duration::from_secs(30 * 24 * 3600);

/// Keeps the folder of converted textures bounded: removes those not used for `max_age`, then
/// the least recently used until the rest fit in `cap_bytes` (the newest file always stays),
/// and partial files a killed process left over a day ago. Errors are ignored: the folder is a
/// cache, and a file another render removed first is already gone.
fn prune_converted(dir: &Path, cap_bytes: u64, max_age: std::time::Duration) {
    let Ok(entries) = std::fs::read_dir(dir) else { return };
    let now = std::time::SystemTime::now();
    let age = |t: std::time::SystemTime| now.duration_since(t).unwrap_or_default();
    let mut kept: Vec<(std::time::SystemTime, u64, PathBuf)> = Vec::new();
    for entry in entries.flatten() {
        let path = entry.path();
        let Ok(meta) = entry.metadata() else { continue };
        let Ok(modified) = meta.modified() else { continue };
        let name = path.file_name().and_then(|n| n.to_str()).unwrap_or_default();
        if name.ends_with(".partial") {
            if age(modified) > std::time::Duration::from_secs(24 * 3600) {
                let _ = std::fs::remove_file(&path);
            }
        } else if name.ends_with(".tx") {
            if age(modified) > max_age {
                let _ = std::fs::remove_file(&path);
            } else {
                kept.push((modified, meta.len(), path));
            }
        }
    }
    // Newest first: the total grows from the most recently used.
    kept.sort_by(|a, b| b.0.cmp(&a.0).then_with(|| a.2.cmp(&b.2)));
    let mut total = 0u64;
    for (k, (_, len, path)) in kept.iter().enumerate() {
        total += len;
        if total > cap_bytes && k > 0 {
            let _ = std::fs::remove_file(path);
        }
    }
}

/// What `textureinfo()` answers.
#[derive(Clone, Debug, PartialEq)]
pub struct TextureInfo {
    /// Full-resolution width and height.
    pub resolution: [f32; 2],
    /// Channels.
    pub channels: f32,
    /// `"texture"` or `"environment"`.
    pub kind: &'static str,
}

/// Lookups in the textures of one frame (the folders its names are looked for in), through a
/// cache.
#[derive(Clone, Copy)]
pub struct Textures<'a> {
    /// The cache.
    pub cache: &'a cache::TextureCache,
    /// The frame's folders.
    pub dirs: &'a [PathBuf],
    /// The frame's [`FrameTextures::forced_filter`].
    pub forced: Option<ForcedFilter>,
    /// The frame's [`FrameTextures::source`].
    pub source: Option<&'a dyn source::FileSource>,
}

impl<'a> Textures<'a> {
    /// The process's cache, the frame's folders and filter.
    pub fn global(frame: &'a FrameTextures) -> Textures<'a> {
        Textures { cache: cache::global(), dirs: &frame.dirs, forced: frame.forced_filter, source: frame.source.as_ref().map(|s| &*s.0) }
    }

    /// Lookups in `dirs` through `cache`, each with its own filter.
    pub fn new(cache: &'a cache::TextureCache, dirs: &'a [PathBuf]) -> Textures<'a> {
        Textures { cache, dirs, forced: None, source: None }
    }

    /// `options` as the frame filters them.
    fn options(&self, options: &LookupOptions) -> LookupOptions {
        self.forced.map_or(*options, |f| f.apply(options))
    }

    /// `texture(name, ...)` over `footprints`: `out` gets `width` values per footprint. Err:
    /// the map cannot be had (the caller fills and warns).
    pub fn texture(&self, name: &str, options: &LookupOptions, footprints: &[Footprint], width: usize, out: &mut [f32]) -> Result<(), String> {
        let options = &self.options(options);
        let (file, header) = self.cache.resolve(name, self.dirs, self.source)?;
        let mut reader = filter::TexelReader::new(self.cache, file, &header);
        for (fp, o) in footprints.iter().zip(out.chunks_mut(width)) {
            filter::filter_face(&mut reader, 0, fp, options, o).map_err(|e| e.to_string())?;
        }
        Ok(())
    }

    /// `bump()`'s slopes: the change of channel `options.first` per unit s and per unit t at
    /// each footprint. Central differences of filtered lookups half a step either side, the
    /// step the footprint's extent along that axis (scaled by the width options, at least a
    /// texel of the finest level), so the slope is of the map as filtered at the footprint's
    /// scale: a minified bump map flattens instead of aliasing.
    pub fn slopes(&self, name: &str, options: &LookupOptions, footprints: &[Footprint], out: &mut [[f32; 2]]) -> Result<(), String> {
        let options = &self.options(options);
        let (file, header) = self.cache.resolve(name, self.dirs, self.source)?;
        let base = header.level(0, 0).ok_or_else(|| format!("texture \"{name}\" has no levels"))?;
        let texel = [1.0 / base.width.max(1) as f32, 1.0 / base.height.max(1) as f32];
        let scale = [options.swidth, options.twidth];
        let mut reader = filter::TexelReader::new(self.cache, file, &header);
        let mut value = |fp: &Footprint, st: [f32; 2]| -> Result<f32, String> {
            let mut v = [options.fill];
            filter::filter_face(&mut reader, 0, &Footprint { st, ..*fp }, options, &mut v).map_err(|e| e.to_string())?;
            Ok(v[0])
        };
        for (fp, slope) in footprints.iter().zip(out.iter_mut()) {
            for axis in 0..2 {
                let extent = (fp.a[axis].abs() + fp.b[axis].abs()) * scale[axis];
                let step = if extent.is_finite() { extent.max(texel[axis]) } else { texel[axis] };
                let (mut below, mut above) = (fp.st, fp.st);
                below[axis] -= 0.5 * step;
                above[axis] += 0.5 * step;
                slope[axis] = (value(fp, above)? - value(fp, below)?) / step;
            }
        }
        Ok(())
    }

    /// `environment(name, R, ...)` for directions `dirs` (each with its change along the two
    /// grid directions).
    pub fn environment(&self, name: &str, options: &LookupOptions, directions: &[[glam::Vec3; 3]], width: usize, out: &mut [f32]) -> Result<(), String> {
        let options = &self.options(options);
        let (file, header) = self.cache.resolve(name, self.dirs, self.source)?;
        let mut reader = filter::TexelReader::new(self.cache, file, &header);
        for (d, o) in directions.iter().zip(out.chunks_mut(width)) {
            environment::lookup(&mut reader, d, options, o).map_err(|e| e.to_string())?;
        }
        Ok(())
    }

    /// `textureinfo(name, ...)`.
    pub fn info(&self, name: &str) -> Option<TextureInfo> {
        let (_, header) = self.cache.resolve(name, self.dirs, self.source).ok()?;
        let base = header.level(0, 0)?;
        Some(TextureInfo {
            resolution: [base.width as f32, base.height as f32],
            channels: header.channels as f32,
            kind: if header.kind == MapKind::Texture { "texture" } else { "environment" },
        })
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests;
