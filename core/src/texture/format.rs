//! The texture file: a tiled TIFF with one image (IFD) per mip level, per face.
//!
//! Levels run from the full image down to 1×1, each half the last (rounded up); a cube-face
//! environment holds six such chains (+x, −x, +y, −y, +z, −z), one after the other. Tiles are
//! `TILE`×`TILE` texels (edge tiles padded, as TIFF requires), interleaved samples, each tile
//! deflate-compressed on its own so one can be read without the others. Samples keep the input's
//! depth (8-bit, 16-bit or float). The `ImageDescription` tag says what the file is
//! (`reyes-texture 1 kind=… swrap=… twrap=… faces=… fov=…`); other TIFF readers see an ordinary
//! tiled multi-page TIFF.
//!
//! [`TextureHeader::open`] reads every directory once (sizes, tile offsets); [`read_tile`] then
//! reads one tile with one seek and one read.

use super::{MapKind, TextureError, Wrap};
use crate::image_read::SampleDepth;
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

/// Tile edge in texels.
pub const TILE: u32 = 64;

/// The first word of our `ImageDescription`.
const MAGIC: &str = "reyes-texture 1";

/// One mip level of one face.
#[derive(Clone, Debug, PartialEq)]
pub struct LevelInfo {
    /// Width in texels.
    pub width: u32,
    /// Height in texels.
    pub height: u32,
    /// Tiles across.
    pub tiles_x: u32,
    /// File offset of each tile, row-major.
    pub offsets: Vec<u64>,
    /// Compressed size of each tile.
    pub counts: Vec<u64>,
}

/// What a texture file holds, read once when it is opened.
#[derive(Clone, Debug, PartialEq)]
pub struct TextureHeader {
    /// The file.
    pub path: PathBuf,
    /// Channels per texel.
    pub channels: usize,
    /// Stored sample depth.
    pub depth: SampleDepth,
    /// Plain texture, lat-long or cube-face environment.
    pub kind: MapKind,
    /// Wrap mode along s.
    pub swrap: Wrap,
    /// Wrap mode along t.
    pub twrap: Wrap,
    /// Cube faces' field of view in degrees (90 when the faces just meet).
    pub fov: f32,
    /// Levels per face.
    pub levels_per_face: usize,
    /// Every level of every face: face `f`, level `l` is `levels[f * levels_per_face + l]`.
    pub levels: Vec<LevelInfo>,
    /// The file is little-endian.
    little_endian: bool,
}

/// The pixels of one face at full resolution, to be written with its mip levels.
pub struct FaceLevels {
    /// Each level's texels (interleaved, `width * height * channels`), full size first.
    pub levels: Vec<(u32, u32, Vec<f32>)>,
}

/// How a texture file is written.
#[derive(Clone, Debug)]
pub struct WriteSpec {
    /// What it is.
    pub kind: MapKind,
    /// Wraps.
    pub swrap: Wrap,
    /// Wraps.
    pub twrap: Wrap,
    /// Cube faces' field of view.
    pub fov: f32,
    /// Channels.
    pub channels: usize,
    /// Sample depth to store.
    pub depth: SampleDepth,
}

fn write_err(path: &Path, e: impl std::fmt::Display) -> TextureError {
    TextureError::Write { path: path.to_path_buf(), message: e.to_string() }
}

/// Writes faces (one, or six for a cube) with their levels as a texture file. The file is
/// written beside its final name and renamed into place, so a reader never sees half a file.
pub fn write_texture(path: &Path, spec: &WriteSpec, faces: &[FaceLevels]) -> Result<(), TextureError> {
    let levels_per_face = faces.first().map_or(0, |f| f.levels.len());
    if levels_per_face == 0 || faces.iter().any(|f| f.levels.len() != levels_per_face) || spec.channels == 0 {
        return Err(write_err(path, "no levels to write"));
    }
    crate::staged::write_then_rename(path, |partial| write_levels(partial, path, spec, faces), |e| write_err(path, e))
}

/// [`write_texture`]'s file, written at `partial` (errors name `path`).
fn write_levels(partial: &Path, path: &Path, spec: &WriteSpec, faces: &[FaceLevels]) -> Result<(), TextureError> {
    use tiff::encoder::TiffEncoder;
    use tiff::tags::Tag;
    let file = std::fs::File::create(partial).map_err(|e| write_err(partial, e))?;
    let mut encoder = TiffEncoder::new(std::io::BufWriter::new(file)).map_err(|e| write_err(path, e))?;
    let description = format!("{MAGIC} kind={} swrap={} twrap={} faces={} fov={}", spec.kind.name(), spec.swrap.name(), spec.twrap.name(), faces.len(), spec.fov);
    let (bits, format) = match spec.depth {
        SampleDepth::U8 => (8u16, 1u16),
        SampleDepth::U16 => (16, 1),
        SampleDepth::F32 => (32, 3),
    };
    let channels = spec.channels;
    for (face_index, face) in faces.iter().enumerate() {
        for (level_index, (width, height, texels)) in face.levels.iter().enumerate() {
            let (width, height) = (*width, *height);
            if texels.len() != width as usize * height as usize * channels {
                return Err(write_err(path, "a level's texels do not match its size"));
            }
            let mut dir = encoder.image_directory().map_err(|e| write_err(path, e))?;
            let (tiles_x, tiles_y) = (width.div_ceil(TILE), height.div_ceil(TILE));
            let mut offsets = Vec::with_capacity((tiles_x * tiles_y) as usize);
            let mut counts = Vec::with_capacity(offsets.capacity());
            let mut raw = Vec::with_capacity((TILE * TILE) as usize * channels * 4);
            for ty in 0..tiles_y {
                for tx in 0..tiles_x {
                    raw.clear();
                    for y in ty * TILE..(ty + 1) * TILE {
                        for x in tx * TILE..(tx + 1) * TILE {
                            // Padding repeats the edge texel (compresses well, filters sanely).
                            let (cx, cy) = (x.min(width - 1) as usize, y.min(height - 1) as usize);
                            let at = (cy * width as usize + cx) * channels;
                            for &v in &texels[at..at + channels] {
                                match spec.depth {
                                    SampleDepth::U8 => raw.push((v.clamp(0.0, 1.0) * 255.0).round() as u8),
                                    SampleDepth::U16 => raw.extend_from_slice(&((v.clamp(0.0, 1.0) * 65535.0).round() as u16).to_ne_bytes()),
                                    SampleDepth::F32 => raw.extend_from_slice(&v.to_ne_bytes()),
                                }
                            }
                        }
                    }
                    let mut z = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::fast());
                    z.write_all(&raw).map_err(|e| write_err(path, e))?;
                    let packed = z.finish().map_err(|e| write_err(path, e))?;
                    let offset = dir.write_data(packed.as_slice()).map_err(|e| write_err(path, e))?;
                    offsets.push(u32::try_from(offset).map_err(|_| write_err(path, "the file would pass 4 GiB"))?);
                    counts.push(packed.len() as u32);
                }
            }
            let reduced = face_index > 0 || level_index > 0;
            let tag = |r: Result<(), tiff::TiffError>| r.map_err(|e| write_err(path, e));
            tag(dir.write_tag(Tag::NewSubfileType, u32::from(reduced)))?;
            tag(dir.write_tag(Tag::ImageWidth, width))?;
            tag(dir.write_tag(Tag::ImageLength, height))?;
            tag(dir.write_tag(Tag::BitsPerSample, &vec![bits; channels][..]))?;
            tag(dir.write_tag(Tag::Compression, 8u16))?;
            tag(dir.write_tag(Tag::PhotometricInterpretation, if channels >= 3 { 2u16 } else { 1u16 }))?;
            tag(dir.write_tag(Tag::SamplesPerPixel, channels as u16))?;
            tag(dir.write_tag(Tag::PlanarConfiguration, 1u16))?;
            tag(dir.write_tag(Tag::TileWidth, TILE))?;
            tag(dir.write_tag(Tag::TileLength, TILE))?;
            tag(dir.write_tag(Tag::TileOffsets, &offsets[..]))?;
            tag(dir.write_tag(Tag::TileByteCounts, &counts[..]))?;
            tag(dir.write_tag(Tag::SampleFormat, &vec![format; channels][..]))?;
            let extra = if channels >= 3 { channels - 3 } else { channels - 1 };
            if extra > 0 {
                // 0: unspecified; a texture's fourth channel is data, not necessarily alpha.
                tag(dir.write_tag(Tag::ExtraSamples, &vec![0u16; extra][..]))?;
            }
            tag(dir.write_tag(Tag::ImageDescription, description.as_str()))?;
            dir.finish().map_err(|e| write_err(path, e))?;
        }
    }
    drop(encoder);
    Ok(())
}

/// The value of `key=` in our description.
fn field<'a>(description: &'a str, key: &str) -> Option<&'a str> {
    description.split_whitespace().find_map(|w| w.strip_prefix(key)?.strip_prefix('='))
}

impl TextureHeader {
    /// Reads a texture file's directories. `Ok(None)`: a readable image, but not one of our
    /// mipmapped textures (it is converted on first use).
    pub fn open(path: &Path) -> Result<Option<TextureHeader>, TextureError> {
        use tiff::decoder::Decoder;
        use tiff::tags::Tag;
        let read_err = |e: &dyn std::fmt::Display| TextureError::Read { path: path.to_path_buf(), message: e.to_string() };
        let file = std::fs::File::open(path).map_err(|e| read_err(&e))?;
        let Ok(mut decoder) = Decoder::new(std::io::BufReader::new(file)) else { return Ok(None) };
        let description = match decoder.get_tag_ascii_string(Tag::ImageDescription) {
            Ok(d) if d.starts_with(MAGIC) => d,
            _ => return Ok(None),
        };
        let kind = field(&description, "kind").and_then(MapKind::from_name).ok_or_else(|| read_err(&"its description names no map kind"))?;
        let swrap = field(&description, "swrap").and_then(Wrap::from_name).unwrap_or(Wrap::Periodic);
        let twrap = field(&description, "twrap").and_then(Wrap::from_name).unwrap_or(Wrap::Periodic);
        let faces: usize = field(&description, "faces").and_then(|f| f.parse().ok()).filter(|&f| f == 1 || f == 6).ok_or_else(|| read_err(&"bad face count"))?;
        let fov: f32 = field(&description, "fov").and_then(|f| f.parse().ok()).filter(|f: &f32| f.is_finite() && *f > 0.0 && *f < 180.0).unwrap_or(90.0);
        let little_endian = matches!(decoder.byte_order(), tiff::tags::ByteOrder::LittleEndian);
        let mut levels = Vec::new();
        let mut channels = 0;
        let mut depth = SampleDepth::U8;
        loop {
            let tags = |d: &mut Decoder<_>| -> Result<(LevelInfo, usize, SampleDepth), tiff::TiffError> {
                let (width, height) = d.dimensions()?;
                let tile_w = d.get_tag_u32(Tag::TileWidth)?;
                let tile_h = d.get_tag_u32(Tag::TileLength)?;
                let samples = d.get_tag_u32(Tag::SamplesPerPixel)? as usize;
                let bits = d.get_tag_u16_vec(Tag::BitsPerSample)?;
                let compression = d.get_tag_u32(Tag::Compression)?;
                let offsets = d.get_tag_u64_vec(Tag::TileOffsets)?;
                let counts = d.get_tag_u64_vec(Tag::TileByteCounts)?;
                let depth = match bits.first() {
                    Some(8) => SampleDepth::U8,
                    Some(16) => SampleDepth::U16,
                    _ => SampleDepth::F32,
                };
                let tiles_x = width.div_ceil(TILE);
                let ok = tile_w == TILE
                    && tile_h == TILE
                    && compression == 8
                    && width > 0
                    && height > 0
                    && offsets.len() == counts.len()
                    && offsets.len() as u64 == u64::from(tiles_x) * u64::from(height.div_ceil(TILE));
                if !ok {
                    return Err(tiff::TiffError::FormatError(tiff::TiffFormatError::InvalidTag));
                }
                Ok((LevelInfo { width, height, tiles_x, offsets, counts }, samples, depth))
            };
            let (level, samples, level_depth) = tags(&mut decoder).map_err(|e| read_err(&format!("directory {}: {e}", levels.len())))?;
            if levels.is_empty() {
                (channels, depth) = (samples, level_depth);
            } else if samples != channels || level_depth != depth {
                return Err(read_err(&"its levels differ in channels or depth"));
            }
            levels.push(level);
            if !decoder.more_images() {
                break;
            }
            decoder.next_image().map_err(|e| read_err(&e))?;
        }
        if channels == 0 || levels.len() % faces != 0 {
            return Err(read_err(&"its directories do not make whole faces"));
        }
        let levels_per_face = levels.len() / faces;
        Ok(Some(TextureHeader { path: path.to_path_buf(), channels, depth, kind, swrap, twrap, fov, levels_per_face, levels, little_endian }))
    }

    /// Level `level` of face `face`.
    pub fn level(&self, face: usize, level: usize) -> Option<&LevelInfo> {
        self.levels.get(face * self.levels_per_face + level)
    }

    /// Faces (1 or 6).
    pub fn faces(&self) -> usize {
        self.levels.len() / self.levels_per_face.max(1)
    }
}

/// Reads tile `index` of directory `image` into `out` (`TILE * TILE * channels` floats).
/// Returns the bytes read from the file.
pub fn read_tile(header: &TextureHeader, file: &mut std::fs::File, image: usize, index: usize, out: &mut Vec<f32>) -> Result<u64, TextureError> {
    let read_err = |e: &dyn std::fmt::Display| TextureError::Read { path: header.path.clone(), message: format!("tile {index} of level {image}: {e}") };
    let level = header.levels.get(image).ok_or_else(|| read_err(&"no such level"))?;
    let (&offset, &count) = level.offsets.get(index).zip(level.counts.get(index)).ok_or_else(|| read_err(&"no such tile"))?;
    let texels = (TILE * TILE) as usize * header.channels;
    let bytes_per = match header.depth {
        SampleDepth::U8 => 1,
        SampleDepth::U16 => 2,
        SampleDepth::F32 => 4,
    };
    // A tile never packs bigger than its raw size plus zlib's overhead: a larger count is corrupt.
    if count > (texels * bytes_per + 1024) as u64 * 2 {
        return Err(read_err(&"its byte count is implausible"));
    }
    let mut packed = vec![0u8; count as usize];
    file.seek(SeekFrom::Start(offset)).map_err(|e| read_err(&e))?;
    file.read_exact(&mut packed).map_err(|e| read_err(&e))?;
    let mut raw = Vec::with_capacity(texels * bytes_per);
    flate2::read::ZlibDecoder::new(packed.as_slice()).take((texels * bytes_per) as u64 + 1).read_to_end(&mut raw).map_err(|e| read_err(&e))?;
    if raw.len() != texels * bytes_per {
        return Err(read_err(&format!("it unpacks to {} bytes, not {}", raw.len(), texels * bytes_per)));
    }
    out.clear();
    let le = header.little_endian;
    match header.depth {
        SampleDepth::U8 => out.extend(raw.iter().map(|&b| f32::from(b) / 255.0)),
        SampleDepth::U16 => out.extend(raw.chunks_exact(2).map(|b| {
            let v = if le { u16::from_le_bytes([b[0], b[1]]) } else { u16::from_be_bytes([b[0], b[1]]) };
            f32::from(v) / 65535.0
        })),
        SampleDepth::F32 => out.extend(raw.chunks_exact(4).map(|b| {
            let a = [b[0], b[1], b[2], b[3]];
            let v = if le { f32::from_le_bytes(a) } else { f32::from_be_bytes(a) };
            // A texture never feeds NaN or infinity into shading.
            if v.is_finite() { v } else { 0.0 }
        })),
    }
    Ok(count)
}
