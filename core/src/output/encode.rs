//! Display encoding: from a rectangle of filtered pixels to the exact sample values each Display
//! stores — Imager "background", Exposure, Quantize with its dither, the channels of the mode,
//! PNG's straight alpha — so that writing a file is only copying rows and compressing.
//!
//! Every value depends only on its pixel and the pixel's image coordinates (the dither is a hash
//! of them), so a frame encoded bucket by bucket — on farm workers or on render threads — equals
//! the frame encoded whole, byte for byte. This is what lets the farm master receive quantized
//! samples (a quarter of the float pixels' bytes at 8 bits) and spend no time on quantization.
//!
//! TIFF displays of frames with buckets of at least [`MIN_TIFF_TILE`] pixels (a multiple of 16)
//! are stored as tiles, one per bucket, LZW-compressed where the bucket was rendered: the master
//! then only writes compressed bytes, and the compression runs in parallel with the render.

use super::{DisplayMode, DisplaySpec, Exposure, FrameImage, ImageFormat, Quantize};
use serde::{Deserialize, Serialize};

/// Smallest bucket edge stored as TIFF tiles: smaller tiles compress poorly and make long tile
/// tables, so frames with small buckets write strips, compressed when the frame is written.
pub const MIN_TIFF_TILE: u32 = 64;

/// The TIFF tile edge for a frame with buckets of `bucket_size` pixels: the bucket size when it
/// is a multiple of 16 (TIFF's rule) and at least [`MIN_TIFF_TILE`], else 0 (strips).
pub fn tiff_tile_for(bucket_size: u32) -> u32 {
    if bucket_size >= MIN_TIFF_TILE && bucket_size.is_multiple_of(16) { bucket_size } else { 0 }
}

/// The samples of one plane, interleaved by channel, row-major.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Samples {
    /// 8-bit integers (quantized with `max <= 255`).
    U8(#[serde(with = "serde_bytes")] Vec<u8>),
    /// 16-bit integers.
    U16(Vec<u16>),
    /// Floats (unquantized colour, depth, EXR).
    F32(Vec<f32>),
    /// One TIFF tile: the samples padded to the tile's full size, in native byte order,
    /// LZW-compressed as the file stores them.
    Tile(#[serde(with = "serde_bytes")] Vec<u8>),
}

impl Samples {
    /// Number of samples held (compressed bytes for a tile).
    pub fn len(&self) -> usize {
        match self {
            Samples::U8(v) | Samples::Tile(v) => v.len(),
            Samples::U16(v) => v.len(),
            Samples::F32(v) => v.len(),
        }
    }
    /// True when no samples are held.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Copies `count` samples from `src[from..]` to `self[to..]`; false when the types differ,
    /// a range is out of bounds, or either is a compressed tile.
    fn copy_run(&mut self, to: usize, src: &Samples, from: usize, count: usize) -> bool {
        fn run<T: Copy>(d: &mut [T], to: usize, s: &[T], from: usize, count: usize) -> bool {
            match (d.get_mut(to..to + count), s.get(from..from + count)) {
                (Some(d), Some(s)) => {
                    d.copy_from_slice(s);
                    true
                }
                _ => false,
            }
        }
        match (self, src) {
            (Samples::U8(d), Samples::U8(s)) => run(d, to, s, from, count),
            (Samples::U16(d), Samples::U16(s)) => run(d, to, s, from, count),
            (Samples::F32(d), Samples::F32(s)) => run(d, to, s, from, count),
            _ => false,
        }
    }
    /// The samples as bytes in native order (what TIFF tiles hold before compression).
    fn append_ne_bytes(&self, from: usize, count: usize, out: &mut Vec<u8>) {
        match self {
            Samples::U8(v) => out.extend_from_slice(&v[from..from + count]),
            Samples::U16(v) => v[from..from + count].iter().for_each(|x| out.extend_from_slice(&x.to_ne_bytes())),
            Samples::F32(v) => v[from..from + count].iter().for_each(|x| out.extend_from_slice(&x.to_ne_bytes())),
            Samples::Tile(_) => {}
        }
    }
}

/// One display's stored values for a rectangle of pixels.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Plane {
    /// Samples per pixel.
    pub channels: u8,
    /// The values, `channels` per pixel.
    pub samples: Samples,
}

/// A rectangle of pixels encoded for every display of a frame (in the order of the frame's
/// displays). Coordinates are image coordinates: relative to the crop window's top-left pixel.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EncodedRegion {
    /// Leftmost column.
    pub x0: u32,
    /// Top row.
    pub y0: u32,
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// One plane per display.
    pub planes: Vec<Plane>,
}

/// Why an encoded region cannot be placed into a frame (a peer sent something inconsistent).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum PlacementError {
    /// The region does not lie inside the image.
    #[error("region {width}x{height} at ({x0}, {y0}) lies outside the {image_w}x{image_h} image")]
    OutOfBounds {
        /// Region.
        x0: u32,
        /// Region.
        y0: u32,
        /// Region.
        width: u32,
        /// Region.
        height: u32,
        /// Image.
        image_w: u32,
        /// Image.
        image_h: u32,
    },
    /// The region is not the rectangle of the bucket it was sent for.
    #[error("region (x0, y0, width, height) = {got:?}, but the bucket is {expected:?}")]
    WrongRectangle {
        /// The bucket's rectangle in image coordinates.
        expected: [u32; 4],
        /// The region's.
        got: [u32; 4],
    },
    /// The region's planes do not match the frame's displays.
    #[error("plane {index}: {what}")]
    Layout {
        /// Display index.
        index: usize,
        /// What differs.
        what: String,
    },
}

/// The layout a display stores: samples per pixel and their type.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Kind {
    U8,
    U16,
    F32,
}

impl Kind {
    fn bits(self) -> u16 {
        match self {
            Kind::U8 => 8,
            Kind::U16 => 16,
            Kind::F32 => 32,
        }
    }
    fn zeros(self, n: usize) -> Samples {
        match self {
            Kind::U8 => Samples::U8(vec![0; n]),
            Kind::U16 => Samples::U16(vec![0; n]),
            Kind::F32 => Samples::F32(vec![0.0; n]),
        }
    }
}

fn layout(spec: &DisplaySpec) -> (u8, Kind) {
    match spec.format {
        ImageFormat::DepthMap => (1, Kind::F32),
        ImageFormat::ExrHalf | ImageFormat::ExrFloat => (
            match spec.mode {
                DisplayMode::Rgb => 3,
                DisplayMode::Rgba => 4,
                DisplayMode::Z | DisplayMode::A => 1,
                DisplayMode::Rgbaz => 5,
                DisplayMode::Aov { width, .. } => width.min(4) as u8,
            },
            Kind::F32,
        ),
        ImageFormat::Tiff | ImageFormat::Png => {
            if spec.mode == DisplayMode::Z {
                // Float depth; PNG normalises it over the whole frame when writing.
                return (1, Kind::F32);
            }
            let channels = match spec.mode {
                DisplayMode::A => 1,
                DisplayMode::Rgb => 3,
                DisplayMode::Aov { width, .. } => width.min(4) as u8,
                _ => 4,
            };
            let q = stored_quantize(spec);
            let kind = if q.is_float() {
                Kind::F32
            } else if q.is_wide() {
                Kind::U16
            } else {
                Kind::U8
            };
            (channels, kind)
        }
    }
}

/// The tile edge a display stores (0: not tiled).
fn tile_of(spec: &DisplaySpec) -> u32 {
    if spec.format == ImageFormat::Tiff { spec.tile } else { 0 }
}

/// The quantization a display's integer samples use: its own, except that PNG cannot store
/// floats and takes 16 bits instead.
pub(super) fn stored_quantize(spec: &DisplaySpec) -> Quantize {
    if spec.format == ImageFormat::Png && spec.quantize.is_float() { Quantize::SIXTEEN_BIT } else { spec.quantize }
}

/// A programmable imager (an Imager shader): changes a rectangle of filtered, premultiplied
/// pixels before Exposure.
pub trait PixelImager: Sync {
    /// `pixels` is a rectangle `width` wide whose top-left pixel is `origin` in image
    /// coordinates.
    fn apply(&self, pixels: &mut [[f32; 4]], width: usize, origin: (u32, u32));
}

/// The imager (Imager "background", or a shader) and Exposure, as
/// [`super::apply_exposure_and_background`] defines them.
#[derive(Clone, Copy)]
pub struct PixelTransform<'a> {
    /// Exposure.
    pub exposure: Exposure,
    /// Imager "background" colour.
    pub background: Option<[f32; 3]>,
    /// An imager shader (it replaces `background`).
    pub imager: Option<&'a dyn PixelImager>,
}

impl std::fmt::Debug for PixelTransform<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PixelTransform").field("exposure", &self.exposure).field("background", &self.background).field("imager", &self.imager.is_some()).finish()
    }
}

impl PixelTransform<'_> {
    /// No imager, unit exposure.
    pub const IDENTITY: PixelTransform<'static> = PixelTransform { exposure: Exposure { gain: 1.0, gamma: 1.0 }, background: None, imager: None };

    /// Leaves every pixel as it is.
    pub fn is_identity(&self) -> bool {
        self.imager.is_none() && self.background.is_none() && self.exposure == Exposure::default()
    }
}

/// The pixels (and depths, when `z` has any) of the `size` rectangle at `at` inside a block of
/// pixels `stride` wide, row by row; `None` when the block does not hold the whole rectangle.
pub fn sub_rect(rgba: &[[f32; 4]], z: &[f32], stride: u32, at: (u32, u32), size: (u32, u32)) -> Option<(Vec<[f32; 4]>, Vec<f32>)> {
    let n = size.0 as usize * size.1 as usize;
    let (mut out_rgba, mut out_z) = (Vec::with_capacity(n), Vec::with_capacity(if z.is_empty() { 0 } else { n }));
    for y in at.1..at.1 + size.1 {
        let start = (y as usize) * stride as usize + at.0 as usize;
        let row = start..start + size.0 as usize;
        out_rgba.extend_from_slice(rgba.get(row.clone())?);
        if !z.is_empty() {
            out_z.extend_from_slice(z.get(row)?);
        }
    }
    Some((out_rgba, out_z))
}

/// The output variables of a rectangle of pixels ([`crate::aov`]): `stride` floats per pixel,
/// row-major like the colour. Empty: none (AOV displays then encode zeros, as for pixels no
/// bucket covered).
#[derive(Clone, Copy, Debug, Default)]
pub struct AovPixels<'a> {
    /// `stride` floats per pixel.
    pub values: &'a [f32],
    /// Floats per pixel.
    pub stride: usize,
}

impl AovPixels<'_> {
    /// No output variables.
    pub const NONE: AovPixels<'static> = AovPixels { values: &[], stride: 0 };

    /// Value `k` of pixel `i` (0 when absent).
    #[inline]
    fn get(&self, i: usize, k: usize) -> f32 {
        self.values.get(i * self.stride + k).copied().unwrap_or(0.0)
    }
}

/// The output variables (`stride` per pixel) of the `size` rectangle at `at` of a block of pixels
/// `width` wide, row by row; `None` when the block does not hold the whole rectangle.
pub fn sub_rect_aov(values: &[f32], stride: usize, width: u32, at: (u32, u32), size: (u32, u32)) -> Option<Vec<f32>> {
    let mut out = Vec::with_capacity(size.0 as usize * size.1 as usize * stride);
    for y in at.1..at.1 + size.1 {
        let start = ((y as usize) * width as usize + at.0 as usize) * stride;
        out.extend_from_slice(values.get(start..start + size.0 as usize * stride)?);
    }
    Some(out)
}

/// [`encode_region_with`] for a frame without output variables.
pub fn encode_region(rgba: &[[f32; 4]], z: &[f32], width: u32, origin: (u32, u32), transform: &PixelTransform, displays: &[DisplaySpec]) -> EncodedRegion {
    encode_region_with(rgba, z, AovPixels::NONE, width, origin, transform, displays)
}

/// Encodes the pixels of a `width`-wide rectangle whose top-left pixel is `origin` in image
/// coordinates, for every display in `displays`. `rgba` holds filtered premultiplied linear
/// pixels; `z` their depths (may be empty when no display stores depth); `aov` their output
/// variables (neither the imager nor Exposure changes them).
///
/// For a tiled TIFF display the rectangle must be one tile (its origin on the tile grid, at most
/// a tile wide and high), as a bucket is; otherwise that display's plane holds plain samples,
/// which a tiled frame refuses.
pub fn encode_region_with(rgba: &[[f32; 4]], z: &[f32], aov: AovPixels<'_>, width: u32, origin: (u32, u32), transform: &PixelTransform, displays: &[DisplaySpec]) -> EncodedRegion {
    encode_region_as(rgba, z, aov, width, origin, transform, displays, true)
}

/// [`encode_region_with`] with plain samples for every display, tiled or not: a band of a shared
/// bucket, whose tile is compressed once the bands are joined ([`join_bands`]).
pub fn encode_band(rgba: &[[f32; 4]], z: &[f32], aov: AovPixels<'_>, width: u32, origin: (u32, u32), transform: &PixelTransform, displays: &[DisplaySpec]) -> EncodedRegion {
    encode_region_as(rgba, z, aov, width, origin, transform, displays, false)
}

/// Joins the bands of a shared bucket ([`encode_band`], in any order) into the region the whole
/// bucket encodes to ([`encode_region`]): their rows one below the other, then each tiled
/// display's tile compressed. Bands that do not stack into one rectangle with the same planes
/// are refused.
pub fn join_bands(bands: &[EncodedRegion], displays: &[DisplaySpec]) -> Result<EncodedRegion, PlacementError> {
    let mut order: Vec<&EncodedRegion> = bands.iter().collect();
    order.sort_by_key(|b| b.y0);
    let Some(first) = order.first() else {
        return Err(PlacementError::Layout { index: 0, what: "no bands to join".into() });
    };
    let (x0, y0, width) = (first.x0, first.y0, first.width);
    let mut planes: Vec<Plane> = first.planes.clone();
    let mut height = first.height;
    for b in order.iter().skip(1) {
        if (b.x0, b.width, b.y0) != (x0, width, y0 + height) || b.planes.len() != planes.len() {
            return Err(PlacementError::WrongRectangle { expected: [x0, y0 + height, width, b.height], got: [b.x0, b.y0, b.width, b.height] });
        }
        for (index, (p, q)) in planes.iter_mut().zip(&b.planes).enumerate() {
            let joined = p.channels == q.channels
                && match (&mut p.samples, &q.samples) {
                    (Samples::U8(a), Samples::U8(b)) => {
                        a.extend_from_slice(b);
                        true
                    }
                    (Samples::U16(a), Samples::U16(b)) => {
                        a.extend_from_slice(b);
                        true
                    }
                    (Samples::F32(a), Samples::F32(b)) => {
                        a.extend_from_slice(b);
                        true
                    }
                    _ => false,
                };
            if !joined {
                return Err(PlacementError::Layout { index, what: "bands of different layouts (or compressed) cannot be joined".into() });
            }
        }
        height += b.height;
    }
    let planes = planes.into_iter().zip(displays).map(|(plane, d)| finish_plane(plane, (x0, y0), d, (width, height))).collect();
    Ok(EncodedRegion { x0, y0, width, height, planes })
}

#[allow(clippy::too_many_arguments)]
fn encode_region_as(
    rgba: &[[f32; 4]],
    z: &[f32],
    aov: AovPixels<'_>,
    width: u32,
    origin: (u32, u32),
    transform: &PixelTransform,
    displays: &[DisplaySpec],
    tiles: bool,
) -> EncodedRegion {
    let width_px = width.max(1) as usize;
    let height = (rgba.len() / width_px) as u32;
    let width = if rgba.is_empty() { 0 } else { width };
    // Copied only when the imager or exposure changes the pixels.
    let exposed: std::borrow::Cow<'_, [[f32; 4]]> = if transform.is_identity() {
        std::borrow::Cow::Borrowed(rgba)
    } else {
        let mut copy = rgba.to_vec();
        super::transform_pixels(&mut copy, width_px, origin, transform);
        std::borrow::Cow::Owned(copy)
    };
    let planes = displays
        .iter()
        .map(|d| if tiles { encode_plane(&exposed, z, aov, width_px, origin, d, (width, height)) } else { plain_samples(&exposed, z, aov, width_px, origin, d) })
        .collect();
    EncodedRegion { x0: origin.0, y0: origin.1, width, height, planes }
}

/// Encodes `rgba` (exposed) of a `size` rectangle at `origin` for one display: plain samples, or
/// a compressed tile when the display is tiled and the rectangle is one tile.
fn encode_plane(rgba: &[[f32; 4]], z: &[f32], aov: AovPixels<'_>, width: usize, origin: (u32, u32), spec: &DisplaySpec, size: (u32, u32)) -> Plane {
    finish_plane(plain_samples(rgba, z, aov, width, origin, spec), origin, spec, size)
}

/// A `size` rectangle's plain samples at `origin` for one display as the display stores them:
/// as they are, or a compressed tile when the display is tiled and the rectangle is one tile.
fn finish_plane(plane: Plane, origin: (u32, u32), spec: &DisplaySpec, size: (u32, u32)) -> Plane {
    let tile = tile_of(spec);
    let is_one_tile = tile > 0 && origin.0.is_multiple_of(tile) && origin.1.is_multiple_of(tile) && size.0 <= tile && size.1 <= tile && size.0 > 0 && size.1 > 0;
    if !is_one_tile {
        return plane;
    }
    Plane { channels: plane.channels, samples: Samples::Tile(compress_tile(&plane, size, tile)) }
}

/// Pads a rectangle's samples to a full tile (zeros right and below), in native byte order, and
/// compresses it with TIFF's LZW.
fn compress_tile(plane: &Plane, size: (u32, u32), tile: u32) -> Vec<u8> {
    let c = usize::from(plane.channels);
    let bytes_per_sample = match plane.samples {
        Samples::U16(_) => 2,
        Samples::F32(_) => 4,
        _ => 1,
    };
    let (w, h, t) = (size.0 as usize, size.1 as usize, tile as usize);
    if let Samples::U8(bytes) = &plane.samples
        && (w, h) == (t, t)
    {
        // A full 8-bit tile is already the bytes to compress.
        return tiff_lzw(bytes);
    }
    let mut raw = Vec::with_capacity(t * t * c * bytes_per_sample);
    for y in 0..h {
        plane.samples.append_ne_bytes(y * w * c, w * c, &mut raw);
        raw.resize((y + 1) * t * c * bytes_per_sample, 0);
    }
    raw.resize(t * t * c * bytes_per_sample, 0);
    tiff_lzw(&raw)
}

/// TIFF's LZW (MSB first, 8-bit codes, early code-size switch), as the tiff crate writes it,
/// but encoding straight into a vector: the crate's writer goes through a stream that allocates
/// and zeroes a 16 MiB buffer per call, which per bucket cost more than the compression and made
/// workers' memory grow. Encoding into memory cannot fail; an empty result would be refused when
/// placed.
pub(super) fn tiff_lzw(raw: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(raw.len() / 2 + 64);
    let mut encoder = weezl::encode::Encoder::with_tiff_size_switch(weezl::BitOrder::Msb, 8);
    match encoder.into_vec(&mut out).encode_all(raw).status {
        Ok(_) => out,
        Err(_) => Vec::new(),
    }
}

/// The plain (uncompressed) samples of a rectangle for one display.
fn plain_samples(rgba: &[[f32; 4]], z: &[f32], aov: AovPixels<'_>, width: usize, origin: (u32, u32), spec: &DisplaySpec) -> Plane {
    let (channels, kind) = layout(spec);
    if let DisplayMode::Aov { offset, .. } = spec.mode {
        return aov_samples(rgba.len(), aov, offset as usize, width, origin, spec);
    }
    let depth = |i: usize| z.get(i).copied().unwrap_or(f32::INFINITY);
    if kind == Kind::F32 {
        let mut out = Vec::with_capacity(rgba.len() * usize::from(channels));
        for (i, p) in rgba.iter().enumerate() {
            match (spec.mode, channels) {
                (DisplayMode::Z, _) => out.push(depth(i)),
                (DisplayMode::A, _) => out.push(p[3]),
                (_, 3) => out.extend_from_slice(&p[..3]),
                // Only EXR keeps depth beside colour (5 channels).
                (DisplayMode::Rgbaz, 5) => {
                    out.extend_from_slice(p);
                    out.push(depth(i));
                }
                _ => out.extend_from_slice(p),
            }
        }
        return Plane { channels, samples: Samples::F32(out) };
    }
    let q = stored_quantize(spec);
    let straight_alpha = spec.format == ImageFormat::Png && channels == 4;
    let n = rgba.len() * usize::from(channels);
    if kind == Kind::U8 {
        // 8-bit output straight into bytes (no 16-bit buffer in between).
        let mut bytes = Vec::with_capacity(n);
        quantize_into(rgba, width, origin, &q, channels, straight_alpha, |v| bytes.push(v.min(255) as u8));
        return Plane { channels, samples: Samples::U8(bytes) };
    }
    let mut levels = Vec::with_capacity(n);
    quantize_into(rgba, width, origin, &q, channels, straight_alpha, |v| levels.push(v));
    Plane { channels, samples: Samples::U16(levels) }
}

/// The samples of an output variable's display for `pixels` pixels, `width` to a row, from
/// `offset` of each pixel's output variables: floats, or quantized with the display's own
/// quantization (dithered per channel like colour).
fn aov_samples(pixels: usize, aov: AovPixels<'_>, offset: usize, width: usize, origin: (u32, u32), spec: &DisplaySpec) -> Plane {
    let (channels, kind) = layout(spec);
    let c = usize::from(channels);
    let value = |i: usize, k: usize| aov.get(i, offset + k);
    if kind == Kind::F32 {
        let out = (0..pixels).flat_map(|i| (0..c).map(move |k| value(i, k))).collect();
        return Plane { channels, samples: Samples::F32(out) };
    }
    let q = stored_quantize(spec);
    let width = width.max(1);
    let level = |i: usize, k: usize| {
        let (x, y) = (origin.0 + (i % width) as u32, origin.1 + (i / width) as u32);
        super::quantize_value(value(i, k), x, y, k as u32, &q).clamp(0, 65535) as u16
    };
    let levels = (0..pixels).flat_map(|i| (0..c).map(move |k| (i, k))).map(|(i, k)| level(i, k));
    let samples = if kind == Kind::U8 { Samples::U8(levels.map(|v| v.min(255) as u8).collect()) } else { Samples::U16(levels.collect()) };
    Plane { channels, samples }
}

/// Quantizes pixels to `channels` levels each (see [`plain_samples`]), handing them to `out`
/// (generic, so the hand-off inlines: it runs for every channel of every pixel).
fn quantize_into(rgba: &[[f32; 4]], width: usize, origin: (u32, u32), q: &Quantize, channels: u8, straight_alpha: bool, out: impl FnMut(u16)) {
    if q.zero == 0 {
        quantize_rows::<false>(rgba, width, origin, q, channels, straight_alpha, out);
    } else {
        quantize_rows::<true>(rgba, width, origin, q, channels, straight_alpha, out);
    }
}

/// [`quantize_into`] with the use of `q.zero` fixed (see [`super::quantize_level`]).
#[inline(always)]
fn quantize_rows<const ZERO: bool>(rgba: &[[f32; 4]], width: usize, origin: (u32, u32), q: &Quantize, channels: u8, straight_alpha: bool, mut out: impl FnMut(u16)) {
    // Rows, not `i / width`: no division per pixel.
    for (row, line) in rgba.chunks(width.max(1)).enumerate() {
        let y = origin.1 + row as u32;
        for (col, p) in line.iter().enumerate() {
            let x = origin.0 + col as u32;
            let level = |c: usize| super::quantize_level::<ZERO>(p[c], x, y, c as u32, q).clamp(0, 65535) as u16;
            match channels {
                1 => out(level(3)),
                3 => (0..3).for_each(|c| out(level(c))),
                _ if straight_alpha => {
                    let a = level(3);
                    (0..3).for_each(|c| out(super::unpremultiply(level(c), a, q)));
                    out(a);
                }
                _ => (0..4).for_each(|c| out(level(c))),
            }
        }
    }
}

/// One display of a frame being assembled.
#[derive(Clone, Debug, PartialEq)]
pub enum FramePlane {
    /// The display's samples for the whole image.
    Whole(Plane),
    /// A tiled TIFF display: its compressed tiles, row-major (empty: not placed yet).
    Tiles(TiledPlane),
}

/// The compressed tiles of a tiled TIFF display.
#[derive(Clone, Debug, PartialEq)]
pub struct TiledPlane {
    /// Samples per pixel.
    pub channels: u8,
    /// Bits per sample (8, 16 or 32).
    pub bits: u16,
    /// True for float samples.
    pub float: bool,
    /// Tile edge in pixels.
    pub tile: u32,
    /// Tiles across.
    pub across: u32,
    /// Tiles, row-major.
    pub tiles: Vec<Vec<u8>>,
}

impl TiledPlane {
    /// A tiled plane of `spec`'s layout for a `width` × `height` image, no tile placed yet.
    fn empty(spec: &DisplaySpec, tile: u32, width: u32, height: u32) -> Self {
        let (channels, kind) = layout(spec);
        let (across, down) = (width.div_ceil(tile), height.div_ceil(tile));
        TiledPlane { channels, bits: kind.bits(), float: kind == Kind::F32, tile, across, tiles: vec![Vec::new(); (across * down) as usize] }
    }

    /// Origin and size of tile `index` in a `width` × `height` image (edge tiles are cut).
    fn tile_rect(&self, index: usize, width: u32, height: u32) -> ((u32, u32), (u32, u32)) {
        let at = ((index as u32 % self.across) * self.tile, (index as u32 / self.across) * self.tile);
        (at, (self.tile.min(width - at.0), self.tile.min(height - at.1)))
    }
}

/// A frame's displays assembled from encoded regions.
#[derive(Clone, Debug, PartialEq)]
pub struct DisplayFrame {
    /// Image width.
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// One plane per display.
    pub planes: Vec<FramePlane>,
    /// Regions placed so far (to find pixels no region covered).
    placed: Vec<[u32; 4]>,
    covered: u64,
}

impl DisplayFrame {
    /// An empty frame for `displays`.
    pub fn new(width: u32, height: u32, displays: &[DisplaySpec]) -> Self {
        let n = width as usize * height as usize;
        let planes = displays
            .iter()
            .map(|d| {
                let (channels, kind) = layout(d);
                match tile_of(d) {
                    0 => FramePlane::Whole(Plane { channels, samples: kind.zeros(n * usize::from(channels)) }),
                    tile => FramePlane::Tiles(TiledPlane::empty(d, tile, width, height)),
                }
            })
            .collect();
        DisplayFrame { width, height, planes, placed: Vec::new(), covered: 0 }
    }

    /// Checks that a region fits the image and has one plane of the right layout per display
    /// (a whole tile for a tiled display).
    pub fn check(&self, r: &EncodedRegion) -> Result<(), PlacementError> {
        self.check_extent(r)?;
        let pixels = r.width as usize * r.height as usize;
        for (index, (dst, src)) in self.planes.iter().zip(&r.planes).enumerate() {
            let fail = |what: String| Err(PlacementError::Layout { index, what });
            match dst {
                FramePlane::Whole(dst) => {
                    let same_type = std::mem::discriminant(&dst.samples) == std::mem::discriminant(&src.samples);
                    if dst.channels != src.channels || !same_type || src.samples.len() != pixels * usize::from(src.channels) {
                        return fail(format!("{} channels, {} samples; expected {} channels of the display's type", src.channels, src.samples.len(), dst.channels));
                    }
                }
                FramePlane::Tiles(t) => {
                    let whole_tile =
                        r.x0.is_multiple_of(t.tile) && r.y0.is_multiple_of(t.tile) && r.width == t.tile.min(self.width - r.x0) && r.height == t.tile.min(self.height - r.y0);
                    if !whole_tile {
                        return fail(format!("a {}x{} region at ({}, {}) is not one {}-pixel tile", r.width, r.height, r.x0, r.y0, t.tile));
                    }
                    if src.channels != t.channels || !matches!(&src.samples, Samples::Tile(b) if !b.is_empty()) {
                        return fail(format!("expected a compressed tile of {} channels", t.channels));
                    }
                }
            }
        }
        Ok(())
    }

    /// The region lies inside the image and has one plane per display.
    fn check_extent(&self, r: &EncodedRegion) -> Result<(), PlacementError> {
        let fits = r.x0.checked_add(r.width).is_some_and(|x1| x1 <= self.width) && r.y0.checked_add(r.height).is_some_and(|y1| y1 <= self.height);
        if !fits {
            return Err(PlacementError::OutOfBounds { x0: r.x0, y0: r.y0, width: r.width, height: r.height, image_w: self.width, image_h: self.height });
        }
        if r.planes.len() != self.planes.len() {
            return Err(PlacementError::Layout { index: r.planes.len().min(self.planes.len()), what: format!("{} planes for {} displays", r.planes.len(), self.planes.len()) });
        }
        Ok(())
    }

    /// Checks a band of a shared bucket ([`encode_band`]: plain samples of every display, tiled
    /// or not) before it is kept to be joined ([`join_bands`]): inside the image, one plane per
    /// display with the display's channels, sample type and count.
    pub fn check_band(&self, r: &EncodedRegion) -> Result<(), PlacementError> {
        self.check_extent(r)?;
        let pixels = r.width as usize * r.height as usize;
        for (index, (dst, src)) in self.planes.iter().zip(&r.planes).enumerate() {
            let (channels, same_type) = match dst {
                FramePlane::Whole(dst) => (dst.channels, std::mem::discriminant(&dst.samples) == std::mem::discriminant(&src.samples)),
                FramePlane::Tiles(t) => (
                    t.channels,
                    match &src.samples {
                        Samples::U8(_) => t.bits == 8 && !t.float,
                        Samples::U16(_) => t.bits == 16 && !t.float,
                        Samples::F32(_) => t.float,
                        Samples::Tile(_) => false,
                    },
                ),
            };
            if src.channels != channels || !same_type || src.samples.len() != pixels * usize::from(src.channels) {
                return Err(PlacementError::Layout {
                    index,
                    what: format!("band of {} channels, {} samples; expected {channels} channels of plain samples of the display's type", src.channels, src.samples.len()),
                });
            }
        }
        Ok(())
    }

    /// Copies an encoded region into place, after [`DisplayFrame::check`].
    pub fn place(&mut self, r: &EncodedRegion) -> Result<(), PlacementError> {
        self.check(r)?;
        let pixels = r.width as usize * r.height as usize;
        for (dst, src) in self.planes.iter_mut().zip(&r.planes) {
            match (dst, &src.samples) {
                (FramePlane::Tiles(t), Samples::Tile(bytes)) => {
                    let index = ((r.y0 / t.tile) * t.across + r.x0 / t.tile) as usize;
                    t.tiles[index] = bytes.clone();
                }
                (FramePlane::Whole(dst), _) => {
                    let c = usize::from(dst.channels);
                    let row = r.width as usize * c;
                    for y in 0..r.height as usize {
                        let to = ((r.y0 as usize + y) * self.width as usize + r.x0 as usize) * c;
                        // Bounds were checked above, so the copy cannot fail.
                        let copied = dst.samples.copy_run(to, &src.samples, y * row, row);
                        debug_assert!(copied);
                    }
                }
                (FramePlane::Tiles(_), _) => {} // refused by the check
            }
        }
        self.placed.push([r.x0, r.y0, r.width, r.height]);
        self.covered += pixels as u64;
        Ok(())
    }

    /// Fills the pixels no region covered with the encoding of an empty pixel (no colour, no
    /// depth), as if the whole frame had been encoded: a frame rendered partly (`--bucket`)
    /// still writes every pixel as the full renderer would leave it.
    pub fn fill_uncovered(&mut self, transform: &PixelTransform, displays: &[DisplaySpec]) {
        let n = self.width as usize * self.height as usize;
        if self.covered == n as u64 {
            return;
        }
        let mut covered = vec![false; n];
        for &[x0, y0, w, h] in &self.placed {
            for y in y0..y0 + h {
                let start = (y * self.width + x0) as usize;
                covered[start..start + w as usize].iter_mut().for_each(|c| *c = true);
            }
        }
        let (w, h) = (self.width as usize, self.height as usize);
        let empty = |len: usize, width: usize, origin: (u32, u32)| {
            let mut px = vec![[0.0f32; 4]; len];
            super::transform_pixels(&mut px, width, origin, transform);
            px
        };
        for (plane, spec) in self.planes.iter_mut().zip(displays) {
            match plane {
                FramePlane::Whole(dst) => {
                    // Row runs of uncovered pixels, each encoded as a one-row rectangle.
                    let c = usize::from(dst.channels);
                    for y in 0..h {
                        let mut x = 0;
                        while x < w {
                            if covered[y * w + x] {
                                x += 1;
                                continue;
                            }
                            let start = x;
                            while x < w && !covered[y * w + x] {
                                x += 1;
                            }
                            let len = x - start;
                            let run = plain_samples(&empty(len, len, (start as u32, y as u32)), &vec![f32::INFINITY; len], AovPixels::NONE, len, (start as u32, y as u32), spec);
                            let copied = dst.samples.copy_run((y * w + start) * c, &run.samples, 0, len * c);
                            debug_assert!(copied);
                        }
                    }
                }
                FramePlane::Tiles(t) => {
                    for index in 0..t.tiles.len() {
                        if !t.tiles[index].is_empty() {
                            continue;
                        }
                        let (at, size) = t.tile_rect(index, self.width, self.height);
                        let len = (size.0 * size.1) as usize;
                        if let Samples::Tile(b) =
                            encode_plane(&empty(len, size.0 as usize, at), &vec![f32::INFINITY; len], AovPixels::NONE, size.0 as usize, at, spec, size).samples
                        {
                            t.tiles[index] = b;
                        }
                    }
                }
            }
        }
        self.covered = n as u64;
    }

    /// Encodes a whole (exposed) image for `displays`: untiled displays in one pass, tiled ones
    /// tile by tile, as their buckets would be.
    pub fn from_image(img: &FrameImage, displays: &[DisplaySpec]) -> Self {
        let (w, h) = (img.width, img.height);
        let planes = displays
            .iter()
            .map(|d| match tile_of(d) {
                0 => FramePlane::Whole(plain_samples(&img.rgba, &img.z, AovPixels::NONE, w.max(1) as usize, (0, 0), d)),
                tile => {
                    let mut t = TiledPlane::empty(d, tile, w, h);
                    for index in 0..t.tiles.len() {
                        let (at, size) = t.tile_rect(index, w, h);
                        let (rgba, z) = sub_rect(&img.rgba, &img.z, w, at, size).unwrap_or_default();
                        if let Samples::Tile(b) = encode_plane(&rgba, &z, AovPixels::NONE, size.0 as usize, at, d, size).samples {
                            t.tiles[index] = b;
                        }
                    }
                    FramePlane::Tiles(t)
                }
            })
            .collect();
        DisplayFrame { width: w, height: h, planes, placed: vec![[0, 0, w, h]], covered: u64::from(w) * u64::from(h) }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests: a failed unwrap is a failed test
mod tests {
    use super::*;
    use std::path::PathBuf;

    /// A whole (exposed) image's plain samples for one display.
    fn encode_image(img: &FrameImage, spec: &DisplaySpec) -> Plane {
        plain_samples(&img.rgba, &img.z, AovPixels::NONE, img.width.max(1) as usize, (0, 0), spec)
    }

    /// A frame with colours over and under 0..1, partial alpha, empty pixels and depths.
    fn frame(w: u32, h: u32) -> FrameImage {
        let n = (w * h) as usize;
        let rgba = (0..n)
            .map(|i| {
                let t = i as f32 / n as f32;
                if i % 7 == 3 { [0.0; 4] } else { [t * 1.3 - 0.1, 0.5 * t, 1.0 - t, (0.25 + t).min(1.0)] }
            })
            .collect();
        let z = (0..n).map(|i| if i % 7 == 3 { f32::INFINITY } else { 1.0 + i as f32 * 0.01 }).collect();
        FrameImage { width: w, height: h, rgba, z }
    }

    fn displays() -> Vec<DisplaySpec> {
        let mut out = Vec::new();
        let quantizes = [
            Quantize::default(),
            Quantize { zero: 0, one: 65535, min: 0, max: 65535, dither: 0.5 },
            Quantize::FLOAT,
            Quantize { zero: 0, one: 255, min: 10, max: 240, dither: 0.0 },
        ];
        for format in [ImageFormat::Tiff, ImageFormat::Png, ImageFormat::ExrHalf, ImageFormat::ExrFloat] {
            for mode in [DisplayMode::Rgb, DisplayMode::Rgba, DisplayMode::Z, DisplayMode::A, DisplayMode::Rgbaz] {
                for quantize in quantizes {
                    out.push(DisplaySpec { path: PathBuf::from("unused"), format, mode, quantize, tile: 0, depth_camera: None, append: false });
                }
            }
        }
        out
    }

    #[test]
    fn a_frame_encoded_in_regions_equals_the_frame_encoded_whole() {
        let (w, h) = (13, 9);
        let img = frame(w, h);
        let specs = displays();
        let transform = PixelTransform { exposure: Exposure { gain: 1.7, gamma: 2.2 }, background: Some([0.1, 0.2, 0.3]), imager: None };
        let mut exposed = img.clone();
        super::super::apply_exposure_and_background(&mut exposed, &transform);
        let whole: Vec<Plane> = specs.iter().map(|d| encode_image(&exposed, d)).collect();
        // Uneven 5x4 regions, placed in reverse order.
        let mut assembled = DisplayFrame::new(w, h, &specs);
        let mut regions = Vec::new();
        for y0 in (0..h).step_by(4) {
            for x0 in (0..w).step_by(5) {
                let (rw, rh) = ((w - x0).min(5), (h - y0).min(4));
                let (rgba, z) = sub_rect(&img.rgba, &img.z, w, (x0, y0), (rw, rh)).unwrap();
                regions.push(encode_region(&rgba, &z, rw, (x0, y0), &transform, &specs));
            }
        }
        for r in regions.iter().rev() {
            assembled.place(r).unwrap();
        }
        for (k, (a, b)) in assembled.planes.iter().zip(&whole).enumerate() {
            assert_eq!(a, &FramePlane::Whole(b.clone()), "display {k}: {:?}", specs[k]);
        }
    }

    #[test]
    fn layouts_match_what_each_format_stores() {
        let img = frame(2, 1);
        let spec = |format, mode, quantize| DisplaySpec { path: PathBuf::from("x"), format, mode, quantize, tile: 0, depth_camera: None, append: false };
        let p = encode_image(&img, &spec(ImageFormat::Tiff, DisplayMode::Rgba, Quantize::default()));
        assert!(matches!(&p.samples, Samples::U8(v) if v.len() == 8) && p.channels == 4);
        let p = encode_image(&img, &spec(ImageFormat::Png, DisplayMode::Rgb, Quantize::FLOAT));
        assert!(matches!(&p.samples, Samples::U16(v) if v.len() == 6), "PNG stores float output as 16 bits");
        let p = encode_image(&img, &spec(ImageFormat::Tiff, DisplayMode::A, Quantize::FLOAT));
        assert_eq!(p.samples, Samples::F32(vec![img.rgba[0][3], img.rgba[1][3]]));
        let p = encode_image(&img, &spec(ImageFormat::ExrHalf, DisplayMode::Rgbaz, Quantize::default()));
        assert_eq!(p.channels, 5, "EXR keeps depth beside colour and ignores Quantize");
        assert_eq!(p.samples, Samples::F32([img.rgba[0].as_slice(), &[img.z[0]], img.rgba[1].as_slice(), &[img.z[1]]].concat()));
        let p = encode_image(&img, &spec(ImageFormat::Png, DisplayMode::Z, Quantize::default()));
        assert_eq!(p.samples, Samples::F32(img.z.clone()), "PNG depth stays float until the frame's range is known");
    }

    #[test]
    fn uncovered_pixels_are_written_as_empty_pixels() {
        let specs = displays();
        let transform = PixelTransform { exposure: Exposure::default(), background: Some([0.5, 0.25, 0.0]), imager: None };
        let (w, h) = (6, 3);
        let mut frame = DisplayFrame::new(w, h, &specs);
        let covered = frame_region(2, 1, 3, 2, &transform, &specs);
        frame.place(&covered).unwrap();
        frame.fill_uncovered(&transform, &specs);
        // The same frame from an image that is empty outside the region.
        let mut img = FrameImage { width: w, height: h, rgba: vec![[0.0; 4]; 18], z: vec![f32::INFINITY; 18] };
        for y in 1..3 {
            for x in 2..5 {
                img.rgba[(y * w + x) as usize] = [0.5, 0.5, 0.5, 1.0];
                img.z[(y * w + x) as usize] = 2.0;
            }
        }
        super::super::apply_exposure_and_background(&mut img, &transform);
        for (k, plane) in frame.planes.iter().enumerate() {
            assert_eq!(plane, &FramePlane::Whole(encode_image(&img, &specs[k])), "display {k}");
        }
    }

    fn frame_region(x0: u32, y0: u32, w: u32, h: u32, transform: &PixelTransform, specs: &[DisplaySpec]) -> EncodedRegion {
        let n = (w * h) as usize;
        encode_region(&vec![[0.5, 0.5, 0.5, 1.0]; n], &vec![2.0; n], w, (x0, y0), transform, specs)
    }

    #[test]
    fn regions_that_do_not_fit_are_refused_and_change_nothing() {
        let specs = displays();
        let mut frame = DisplayFrame::new(4, 4, &specs);
        let before = frame.clone();
        let outside = frame_region(2, 2, 3, 2, &PixelTransform::IDENTITY, &specs);
        assert!(matches!(frame.place(&outside), Err(PlacementError::OutOfBounds { x0: 2, width: 3, .. })));
        let mut short = frame_region(0, 0, 2, 2, &PixelTransform::IDENTITY, &specs);
        short.planes.pop();
        assert!(matches!(frame.place(&short), Err(PlacementError::Layout { .. })));
        let mut truncated = frame_region(0, 0, 2, 2, &PixelTransform::IDENTITY, &specs);
        if let Samples::U8(v) = &mut truncated.planes[0].samples {
            v.pop();
        }
        assert!(matches!(frame.place(&truncated), Err(PlacementError::Layout { index: 0, .. })));
        assert_eq!(frame, before);
    }

    /// TIFF displays of every sample type and channel count, tiled by `tile`.
    fn tiff_displays(dir: &std::path::Path, tile: u32) -> Vec<DisplaySpec> {
        let mut out = Vec::new();
        for (k, (mode, quantize)) in [
            (DisplayMode::Rgba, Quantize::default()),
            (DisplayMode::Rgb, Quantize { zero: 0, one: 65535, min: 0, max: 65535, dither: 0.5 }),
            (DisplayMode::A, Quantize::default()),
            (DisplayMode::Rgba, Quantize::FLOAT),
            (DisplayMode::Z, Quantize::FLOAT),
        ]
        .into_iter()
        .enumerate()
        {
            out.push(DisplaySpec { path: dir.join(format!("d{k}-{tile}.tif")), format: ImageFormat::Tiff, mode, quantize, tile, depth_camera: None, append: false });
        }
        out
    }

    fn decode_tiff(path: &std::path::Path) -> (tiff::ColorType, tiff::decoder::DecodingResult) {
        let mut d = tiff::decoder::Decoder::new(std::io::BufReader::new(std::fs::File::open(path).unwrap())).unwrap();
        (d.colortype().unwrap(), d.read_image().unwrap())
    }

    #[test]
    fn tiled_tiffs_from_buckets_decode_to_the_pixels_of_striped_tiffs() {
        let dir = tempfile::tempdir().unwrap();
        // 150x100 with 64-pixel tiles: partial tiles on the right and at the bottom.
        let (w, h, tile) = (150, 100, 64);
        let img = frame(w, h);
        let tiled = tiff_displays(dir.path(), tile);
        let striped = tiff_displays(dir.path(), 0);
        // Buckets encoded apart and placed in reverse order, as a farm may deliver them.
        let mut frame_tiles = DisplayFrame::new(w, h, &tiled);
        let mut regions = Vec::new();
        for ty in (0..h).step_by(tile as usize) {
            for tx in (0..w).step_by(tile as usize) {
                let (tw, th) = (tile.min(w - tx), tile.min(h - ty));
                let (rgba, z) = sub_rect(&img.rgba, &img.z, w, (tx, ty), (tw, th)).unwrap();
                regions.push(encode_region(&rgba, &z, tw, (tx, ty), &PixelTransform::IDENTITY, &tiled));
            }
        }
        for r in regions.iter().rev() {
            frame_tiles.place(r).unwrap();
        }
        for (k, (t, s)) in tiled.iter().zip(&striped).enumerate() {
            super::super::write_frame_plane(&frame_tiles.planes[k], w, h, t).unwrap();
            super::super::write_display(&img, s).unwrap();
            let (ct, pt) = decode_tiff(&t.path);
            let (cs, ps) = decode_tiff(&s.path);
            assert_eq!(ct, cs, "display {k}");
            assert!(format!("{pt:?}") == format!("{ps:?}"), "display {k}: tiled and striped pixels differ");
            // The whole-image writer makes the same tiled file, byte for byte.
            let whole = DisplaySpec { path: dir.path().join(format!("whole{k}.tif")), ..t.clone() };
            super::super::write_display(&img, &whole).unwrap();
            assert_eq!(std::fs::read(&whole.path).unwrap(), std::fs::read(&t.path).unwrap(), "display {k}");
        }
    }

    #[test]
    fn a_tiled_display_refuses_plain_samples_and_partial_tiles() {
        let dir = tempfile::tempdir().unwrap();
        let specs = tiff_displays(dir.path(), 64);
        let mut frame = DisplayFrame::new(100, 100, &specs);
        // A 32x32 region at the origin is a part of a tile; one off the tile grid is plain samples.
        let part = frame_region(0, 0, 32, 32, &PixelTransform::IDENTITY, &specs);
        assert!(matches!(frame.place(&part), Err(PlacementError::Layout { index: 0, .. })));
        let off_grid = frame_region(8, 0, 64, 64, &PixelTransform::IDENTITY, &specs);
        assert!(matches!(off_grid.planes[0].samples, Samples::U8(_)));
        assert!(matches!(frame.place(&off_grid), Err(PlacementError::Layout { index: 0, .. })));
        let whole = frame_region(64, 64, 36, 36, &PixelTransform::IDENTITY, &specs);
        assert!(matches!(whole.planes[0].samples, Samples::Tile(_)));
        frame.place(&whole).unwrap();
        // Missing tiles are filled as empty pixels; the file then has every tile.
        frame.fill_uncovered(&PixelTransform::IDENTITY, &specs);
        let FramePlane::Tiles(t) = &frame.planes[0] else { panic!("tiled") };
        assert!(t.tiles.iter().all(|b| !b.is_empty()));
        super::super::write_frame_plane(&frame.planes[0], 100, 100, &specs[0]).unwrap();
        let (_, pixels) = decode_tiff(&specs[0].path);
        let tiff::decoder::DecodingResult::U8(v) = pixels else { panic!("8-bit") };
        assert_eq!(v.len(), 100 * 100 * 4);
        assert_eq!(&v[..4], &[0, 0, 0, 0], "uncovered pixels are empty");
        let last = &v[(99 * 100 + 99) * 4..];
        assert!(last[..3].iter().all(|&c| (127..=128).contains(&c)) && last[3] == 255, "the placed tile's (dithered) pixels: {last:?}");
    }

    #[test]
    fn tiles_are_used_only_for_buckets_that_make_good_tiff_tiles() {
        assert_eq!(tiff_tile_for(256), 256);
        assert_eq!(tiff_tile_for(64), 64);
        assert_eq!(tiff_tile_for(48), 0, "smaller than the minimum");
        assert_eq!(tiff_tile_for(100), 0, "not a multiple of 16");
        assert_eq!(tiff_tile_for(16), 0);
    }

    #[test]
    fn tile_compression_is_the_tiff_crates_lzw() {
        use tiff::encoder::compression::{CompressionAlgorithm, Lzw};
        let data: Vec<u8> = (0..70_000u32).map(|i| ((i * 7919) % 251) as u8 ^ (i / 300) as u8).collect();
        let mut expected = Vec::new();
        Lzw.write_to(&mut expected, &data).unwrap();
        assert_eq!(tiff_lzw(&data), expected);
    }
}
