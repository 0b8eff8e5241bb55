//! From filtered pixels to files: Exposure, Imager "background", Quantize (with deterministic
//! dither), and the display drivers (TIFF, PNG, EXR half/float). A scene's "framebuffer"
//! displays write nothing (there is no window; the scene builder drops them with a note).
//!
//! Order (RISpec 3.2 §4.1.4): filtered premultiplied pixels → Imager "background" →
//! Exposure → Quantize → display driver.
//!
//! Stored alpha conventions: TIFF and EXR keep premultiplied colour (TIFF tagged as associated
//! alpha, as RenderMan writes it); PNG, whose specification says colour is not premultiplied,
//! gets colour divided by alpha after quantization. EXR is a float format and ignores Quantize.

pub mod encode;

pub use encode::{
    AovPixels, DisplayFrame, EncodedRegion, FramePlane, PixelImager, PixelTransform, PlacementError, Plane, Samples, TiledPlane, encode_band, encode_region, encode_region_with,
    join_bands, sub_rect, sub_rect_aov,
};

use crate::rib::ParamList;
use serde::{Deserialize, Serialize};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

pub use crate::image_read::FrameImage;

/// `Exposure gain gamma`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Exposure {
    /// Gain.
    pub gain: f32,
    /// Gamma.
    pub gamma: f32,
}

impl Default for Exposure {
    fn default() -> Self {
        Exposure { gain: 1.0, gamma: 1.0 }
    }
}

/// `Quantize "rgba" one min max dither`, and a Display's `"quantize" [zero one min max]`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Quantize {
    /// Value that 0.0 maps to (a Display's "quantize" sets it; 0 otherwise). Output variables
    /// such as normals use it to centre signed values in an unsigned range.
    #[serde(default)]
    pub zero: i32,
    /// Value that 1.0 maps to (0 means float output, no quantization).
    pub one: i32,
    /// Clamp min.
    pub min: i32,
    /// Clamp max.
    pub max: i32,
    /// Dither amplitude.
    pub dither: f32,
}

impl Default for Quantize {
    fn default() -> Self {
        Quantize { zero: 0, one: 255, min: 0, max: 255, dither: 0.5 }
    }
}

/// Which channels a display writes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum DisplayMode {
    /// rgb
    Rgb,
    /// rgba
    Rgba,
    /// z
    Z,
    /// a
    A,
    /// rgbaz
    Rgbaz,
    /// An output variable ([`crate::aov`]): `width` floats from `offset` of each pixel's
    /// output variables.
    Aov {
        /// First float in the frame's per-pixel stride.
        offset: u32,
        /// 1 or 3.
        width: u32,
    },
}

/// The file format a display driver writes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum ImageFormat {
    /// TIFF ("file", "tiff").
    Tiff,
    /// PNG ("png", and "framebuffer" written to a file).
    Png,
    /// OpenEXR ("exr", "openexr"), half floats.
    ExrHalf,
    /// OpenEXR, full floats.
    ExrFloat,
    /// A depth map for shadows ("zfile", "shadow"): float OpenEXR depth with the camera's
    /// `worldToCamera` and `worldToNDC` (see [`crate::shadow`]).
    DepthMap,
}

/// One Display of a frame, resolved.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DisplaySpec {
    /// Output path.
    pub path: PathBuf,
    /// Format.
    pub format: ImageFormat,
    /// Channels.
    pub mode: DisplayMode,
    /// Quantization for this display (the frame's unless the display overrides it).
    pub quantize: Quantize,
    /// TIFF only: tile edge in pixels, 0 for strips. Tiles are the frame's buckets (see
    /// [`encode::tiff_tile_for`]), compressed where each bucket is rendered.
    #[serde(default)]
    pub tile: u32,
    /// Depth maps only: the camera the depths are seen from.
    #[serde(default)]
    pub depth_camera: Option<crate::shadow::DepthCamera>,
    /// Depth maps only (`Display "shadow" "z" "float append" [1]`): the frame's depths are one
    /// more view of the file's views (an occlusion map of many views) instead of replacing it.
    #[serde(default)]
    pub append: bool,
}

/// Output failures.
#[derive(Debug, thiserror::Error)]
pub enum OutputError {
    /// Writing the file failed.
    #[error("cannot write {path}: {message}")]
    Write {
        /// File.
        path: PathBuf,
        /// Why.
        message: String,
    },
}

impl Quantize {
    /// `Quantize "rgba" 0 0 0 0`: float output, no quantization.
    pub const FLOAT: Quantize = Quantize { zero: 0, one: 0, min: 0, max: 0, dither: 0.0 };
    /// 16-bit quantization without dither: what integer-only formats (PNG) use for float output.
    pub const SIXTEEN_BIT: Quantize = Quantize { zero: 0, one: 65535, min: 0, max: 65535, dither: 0.0 };

    /// True when `one == 0`: values are written as floats.
    pub fn is_float(&self) -> bool {
        self.one == 0
    }

    /// True when the quantized values need more than 8 bits (`max > 255`).
    pub fn is_wide(&self) -> bool {
        self.max > 255
    }
}

/// Picks a format from a display driver name and the file name's extension.
///
/// "file"/"tiff" → TIFF, "png" → PNG, "exr"/"openexr" → EXR half, "framebuffer" → PNG (for a
/// caller that writes one: the scene builder writes nothing for framebuffer displays),
/// "zfile"/"shadow" → a depth map; any other driver goes by the extension
/// (.tif/.tiff/.png/.exr), else TIFF.
pub fn format_for(driver: &str, path: &Path) -> ImageFormat {
    match driver.to_ascii_lowercase().as_str() {
        "zfile" | "shadow" => ImageFormat::DepthMap,
        "file" | "tiff" => ImageFormat::Tiff,
        "png" => ImageFormat::Png,
        "framebuffer" => ImageFormat::Png,
        "exr" | "openexr" => ImageFormat::ExrHalf,
        _ => {
            let extension = path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
            match extension.as_deref() {
                Some("png") => ImageFormat::Png,
                Some("exr") => ImageFormat::ExrHalf,
                _ => ImageFormat::Tiff,
            }
        }
    }
}

/// The file a Display writes: its name, with ".png" appended for the "framebuffer" driver when
/// the name has no extension (framebuffer names are window titles, not file names).
pub fn display_path(name: &str, driver: &str) -> PathBuf {
    let path = PathBuf::from(name);
    if driver.eq_ignore_ascii_case("framebuffer") && path.extension().is_none() { PathBuf::from(format!("{name}.png")) } else { path }
}

/// [`format_for`], then EXR in full floats when the Display's parameters ask for it:
/// `"string type" "float"` (PRMan's openexr driver) or `"string exrpixeltype" "float"` (Aqsis).
pub fn format_for_display(driver: &str, path: &Path, params: &ParamList) -> ImageFormat {
    let format = format_for(driver, path);
    let wants_float = ["type", "exrpixeltype"].iter().any(|name| params.string(name).is_some_and(|v| v.eq_ignore_ascii_case("float")));
    if format == ImageFormat::ExrHalf && wants_float { ImageFormat::ExrFloat } else { format }
}

/// Parses a Display mode string ("rgb", "rgba", "z", "a", "rgbaz"; case-insensitive).
pub fn parse_display_mode(mode: &str) -> Option<DisplayMode> {
    Some(match mode.to_ascii_lowercase().as_str() {
        "rgb" => DisplayMode::Rgb,
        "rgba" => DisplayMode::Rgba,
        "z" => DisplayMode::Z,
        "a" => DisplayMode::A,
        "rgbaz" => DisplayMode::Rgbaz,
        _ => return None,
    })
}

/// Applies Exposure and Imager "background" (color under premultiplied pixels) in place.
///
/// RISpec order: the imager first (`Ci += (1 - alpha) * background; alpha = 1`, as the standard
/// `background` imager does), then `c = (c * gain)^(1/gamma)` on the colour channels. Negative
/// colours (from negative filter lobes) are clamped to 0 before a non-unit gamma.
pub fn apply_exposure_and_background(img: &mut FrameImage, transform: &PixelTransform) {
    let width = img.width as usize;
    transform_pixels(&mut img.rgba, width, (0, 0), transform);
}

/// [`apply_exposure_and_background`] on a rectangle of pixels `width` wide at `origin` in
/// image coordinates. A gamma that is not positive and finite counts as 1 (the scene builder
/// refuses such an Exposure with its location).
fn transform_pixels(pixels: &mut [[f32; 4]], width: usize, origin: (u32, u32), transform: &PixelTransform) {
    let (exposure, background) = (transform.exposure, transform.background);
    if let Some(imager) = transform.imager {
        imager.apply(pixels, width, origin);
    } else if let Some(bg) = background {
        for pixel in pixels.iter_mut() {
            let uncovered = 1.0 - pixel[3];
            for c in 0..3 {
                pixel[c] += uncovered * bg[c];
            }
            pixel[3] = 1.0;
        }
    }
    if exposure.gain == 1.0 && exposure.gamma == 1.0 {
        return;
    }
    let gain = exposure.gain;
    let inverse_gamma = if exposure.gamma > 0.0 && exposure.gamma.is_finite() { 1.0 / exposure.gamma } else { 1.0 };
    for pixel in pixels.iter_mut() {
        for c in &mut pixel[..3] {
            let v = if inverse_gamma == 1.0 { *c * gain } else { (*c * gain).max(0.0).powf(inverse_gamma) };
            // A huge gain on a bright pixel must not leave infinities (or NaN) in the image.
            *c = if v.is_nan() { 0.0 } else { v.clamp(-f32::MAX, f32::MAX) };
        }
    }
}

/// A deterministic pseudo-random number in `[-1, 1)` for pixel `(x, y)` and `channel`: a hash,
/// not a random stream, so every worker and thread dithers a pixel identically.
pub fn dither_noise(x: u32, y: u32, channel: u32) -> f32 {
    let mut h = (u64::from(x) << 32 | u64::from(y)) ^ u64::from(channel).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    // SplitMix64 finaliser: every input bit affects every output bit.
    h = (h ^ (h >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    h = (h ^ (h >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    h ^= h >> 31;
    // 24 high bits → [0, 1) exactly representable in f32.
    let unit = (h >> 40) as f32 / (1u32 << 24) as f32;
    2.0 * unit - 1.0
}

/// `x.round()` (halves away from zero) for a value about to become an integer: the same
/// integer after `as i32`, without the libm call that `round` is on baseline x86-64 (which has
/// no rounding instruction); it ran once per channel of every pixel. The sign of a zero result
/// may differ, which no integer conversion sees.
#[inline]
pub fn round_to_integer(x: f32) -> f32 {
    // From 2^23 up every f32 is an integer already; NaN and infinities pass through too.
    if x.is_nan() || x.abs() >= 8_388_608.0 {
        return x;
    }
    // Truncation is exact below 2^23, and so is the fraction left over. The two steps are
    // selects, not branches: with dither the fraction is random, and a branch on it was
    // mispredicted about every other channel.
    let whole = x as i32 as f32;
    let fraction = x - whole;
    let up = if fraction >= 0.5 { 1.0 } else { 0.0 };
    let down = if fraction <= -0.5 { 1.0 } else { 0.0 };
    whole + up - down
}

/// RISpec's quantization of one channel value of pixel `(x, y)`:
/// `round(one * v + dither * random(-1..1))` clamped to `[min, max]`. NaN counts as 0.
/// With `one == 0` (float output) the value is returned unchanged, rounded to an integer.
/// A nonzero `zero` maps 0 there: `round(zero + v · (one − zero) + dither · random)`, as Aqsis
/// computes it for a Display's `"quantize" [zero one min max]`.
pub fn quantize_value(v: f32, x: u32, y: u32, channel: u32, q: &Quantize) -> i32 {
    if q.zero == 0 { quantize_level::<false>(v, x, y, channel, q) } else { quantize_level::<true>(v, x, y, channel, q) }
}

/// [`quantize_value`] with `ZERO` telling whether `q.zero` is used: the per-channel loops pick
/// one once, so the common case (zero 0) keeps its exact arithmetic and no test per channel.
#[inline(always)]
pub(crate) fn quantize_level<const ZERO: bool>(v: f32, x: u32, y: u32, channel: u32, q: &Quantize) -> i32 {
    let v = if v.is_nan() { 0.0 } else { v };
    let noise = if q.dither != 0.0 { q.dither * dither_noise(x, y, channel) } else { 0.0 };
    let scaled = if ZERO { q.zero as f32 + (q.one - q.zero) as f32 * v } else { q.one as f32 * v };
    let value = round_to_integer(scaled + noise);
    if q.is_float() {
        return value as i32;
    }
    // f32 → i32 saturates, so huge values cannot wrap before the clamp.
    (value as i32).clamp(q.min, q.max.max(q.min))
}

/// Colour divided by alpha on quantized values, for formats storing unassociated alpha.
fn unpremultiply(level: u16, alpha: u16, q: &Quantize) -> u16 {
    if alpha == 0 {
        return 0;
    }
    // round(level · one / alpha), halves up, in integers: the same value as in floating point
    // (a quotient of integers this small is never within rounding of a half unless it is one),
    // without the libm `round` call per channel.
    let (level, alpha) = (i64::from(level), i64::from(alpha));
    let straight = if q.one <= 0 { 0 } else { (2 * level * i64::from(q.one) + alpha) / (2 * alpha) };
    let low = i64::from(q.min.max(0));
    // (A minimum above the maximum must not panic the clamp.)
    straight.clamp(low, i64::from(q.max.clamp(0, 65535)).max(low)).min(65535) as u16
}

/// Writes one display of a frame (exposure already applied).
///
/// The parent directory must exist (it is not created). Errors name the path.
pub fn write_display(img: &FrameImage, spec: &DisplaySpec) -> Result<(), OutputError> {
    let fail = |message: String| OutputError::Write { path: spec.path.clone(), message };
    let pixels = img.width as usize * img.height as usize;
    if img.rgba.len() != pixels {
        return Err(fail(format!("{} RGBA pixels for a {}x{} image", img.rgba.len(), img.width, img.height)));
    }
    if matches!(spec.mode, DisplayMode::Z | DisplayMode::Rgbaz) && img.z.len() != pixels {
        return Err(fail(format!("mode needs depth but the frame has {} depth values for {pixels} pixels", img.z.len())));
    }
    let frame = DisplayFrame::from_image(img, std::slice::from_ref(spec));
    match frame.planes.first() {
        Some(plane) => write_frame_plane(plane, img.width, img.height, spec),
        None => Err(fail("no plane encoded".into())),
    }
}

/// Writes one display of an assembled frame (see [`DisplayFrame`]).
///
/// The parent directory must exist (it is not created). Errors name the path.
pub fn write_frame_plane(plane: &FramePlane, width: u32, height: u32, spec: &DisplaySpec) -> Result<(), OutputError> {
    let fail = |message: String| OutputError::Write { path: spec.path.clone(), message };
    if width == 0 || height == 0 {
        return Err(fail("the image is empty".into()));
    }
    check_parent(spec).map_err(fail)?;
    if spec.mode == DisplayMode::Rgbaz && !matches!(spec.format, ImageFormat::ExrHalf | ImageFormat::ExrFloat | ImageFormat::DepthMap) {
        warn_depth_dropped(spec);
    }
    let earlier_views = if spec.append && spec.format == ImageFormat::DepthMap { earlier_views(&spec.path) } else { Vec::new() };
    // Renamed into place whole (`staged`): never half an image, a failed write keeps the old.
    crate::staged::write_then_rename(
        &spec.path,
        |partial| {
            let staged = DisplaySpec { path: partial.to_path_buf(), ..spec.clone() };
            match plane {
                FramePlane::Whole(p) => write_plane(p, width, height, &staged, &earlier_views),
                FramePlane::Tiles(t) => write_tiled_tiff(t, width, height, partial),
            }
        },
        |e| e.to_string(),
    )
    .map_err(fail)
}

/// The views an appending depth display adds to: the file's, or none when there is no file
/// yet (the first frame of an occlusion map) or it is not a depth map (said, then replaced).
fn earlier_views(path: &Path) -> Vec<crate::shadow::ShadowMap> {
    if !path.is_file() {
        return Vec::new();
    }
    match crate::shadow::ShadowMap::read_views(path) {
        Ok(views) => views,
        Err(e) => {
            tracing::warn!(path = %path.display(), "Display \"append\": {e}; the file is replaced by this frame's view");
            Vec::new()
        }
    }
}

/// The parent directory of a display's file must exist (it is not created).
fn check_parent(spec: &DisplaySpec) -> Result<(), String> {
    match spec.path.parent() {
        Some(parent) if !parent.as_os_str().is_empty() && !parent.is_dir() => Err(format!("directory {} does not exist", parent.display())),
        _ => Ok(()),
    }
}

/// Writes a tiled TIFF from compressed tiles: the same tags the strip writer uses, with tiles.
fn write_tiled_tiff(t: &TiledPlane, width: u32, height: u32, path: &Path) -> Result<(), String> {
    use tiff::tags::{CompressionMethod, PhotometricInterpretation, PlanarConfiguration, Predictor, ResolutionUnit, SampleFormat, Tag};
    let err = |e: tiff::TiffError| e.to_string();
    if t.tiles.iter().any(Vec::is_empty) {
        return Err("a tile is missing".into());
    }
    let file = File::create(path).map_err(|e| e.to_string())?;
    let mut encoder = tiff::encoder::TiffEncoder::new(BufWriter::new(file)).map_err(err)?;
    let mut dir = encoder.image_directory().map_err(err)?;
    let channels = usize::from(t.channels);
    dir.write_tag(Tag::ImageWidth, width).map_err(err)?;
    dir.write_tag(Tag::ImageLength, height).map_err(err)?;
    dir.write_tag(Tag::Compression, CompressionMethod::LZW.to_u16()).map_err(err)?;
    dir.write_tag(Tag::Predictor, Predictor::None.to_u16()).map_err(err)?;
    let photometric = if channels == 1 { PhotometricInterpretation::BlackIsZero } else { PhotometricInterpretation::RGB };
    dir.write_tag(Tag::PhotometricInterpretation, photometric.to_u16()).map_err(err)?;
    dir.write_tag(Tag::SamplesPerPixel, t.channels as u16).map_err(err)?;
    dir.write_tag(Tag::BitsPerSample, &vec![t.bits; channels][..]).map_err(err)?;
    let format = if t.float { SampleFormat::IEEEFP } else { SampleFormat::Uint };
    dir.write_tag(Tag::SampleFormat, &vec![format.to_u16(); channels][..]).map_err(err)?;
    if channels == 4 {
        dir.write_tag(Tag::ExtraSamples, &[tiff::tags::ExtraSamples::AssociatedAlpha.to_u16()][..]).map_err(err)?;
    }
    dir.write_tag(Tag::PlanarConfiguration, PlanarConfiguration::Chunky.to_u16()).map_err(err)?;
    dir.write_tag(Tag::XResolution, tiff::encoder::Rational { n: 1, d: 1 }).map_err(err)?;
    dir.write_tag(Tag::YResolution, tiff::encoder::Rational { n: 1, d: 1 }).map_err(err)?;
    dir.write_tag(Tag::ResolutionUnit, ResolutionUnit::None.to_u16()).map_err(err)?;
    dir.write_tag(Tag::TileWidth, t.tile).map_err(err)?;
    dir.write_tag(Tag::TileLength, t.tile).map_err(err)?;
    let mut offsets = Vec::with_capacity(t.tiles.len());
    let mut counts = Vec::with_capacity(t.tiles.len());
    for tile in &t.tiles {
        let offset = dir.write_data(&tile[..]).map_err(err)?;
        offsets.push(u32::try_from(offset).map_err(|_| "the image is too large for a classic TIFF (over 4 GiB)".to_string())?);
        counts.push(u32::try_from(tile.len()).map_err(|_| "a tile is over 4 GiB".to_string())?);
    }
    dir.write_tag(Tag::TileOffsets, &offsets[..]).map_err(err)?;
    dir.write_tag(Tag::TileByteCounts, &counts[..]).map_err(err)?;
    dir.finish().map_err(err)
}

/// Writes one display from its samples for the whole image (checked by [`write_frame_plane`]).
fn write_plane(plane: &Plane, width: u32, height: u32, spec: &DisplaySpec, earlier_views: &[crate::shadow::ShadowMap]) -> Result<(), String> {
    if plane.samples.len() != width as usize * height as usize * usize::from(plane.channels) {
        return Err(format!("{} samples of {} channels for a {width}x{height} image", plane.samples.len(), plane.channels));
    }
    match spec.format {
        ImageFormat::Png => write_png(plane, width, height, spec),
        ImageFormat::Tiff => write_tiff(plane, width, height, spec),
        ImageFormat::ExrHalf => write_exr(plane, width, height, spec, false),
        ImageFormat::ExrFloat => write_exr(plane, width, height, spec, true),
        ImageFormat::DepthMap => {
            let Samples::F32(depth) = &plane.samples else { return Err("depth map plane is not float".into()) };
            let camera = spec.depth_camera.ok_or("a depth map needs its camera")?;
            if earlier_views.is_empty() {
                return crate::shadow::write_depth_exr(&spec.path, width, height, depth, &camera);
            }
            let this_frame = crate::shadow::DepthView { width, height, depth, camera: &camera };
            let views: Vec<crate::shadow::DepthView> = earlier_views.iter().map(crate::shadow::DepthView::of).chain([this_frame]).collect();
            crate::shadow::write_depth_views(&spec.path, &views)
        }
    }
}

/// Depth mapped to 16 bits for integer formats: the nearest finite depth → 0, the farthest → 65535;
/// empty pixels (infinite or huge depth) → 65535.
fn normalized_depth(z: &[f32]) -> Vec<u16> {
    let is_hit = |d: f32| d.is_finite() && d < 1e30;
    let (near, far) = z.iter().copied().filter(|&d| is_hit(d)).fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), d| (lo.min(d), hi.max(d)));
    let range = far - near;
    z.iter()
        .map(|&d| {
            if !is_hit(d) {
                65535
            } else if range > 0.0 {
                ((d - near) / range * 65535.0).round() as u16
            } else {
                0
            }
        })
        .collect()
}

fn warn_depth_dropped(spec: &DisplaySpec) {
    tracing::warn!(path = %spec.path.display(), "rgbaz: this format stores no depth channel; writing rgba (use EXR for z)");
}

fn write_png(plane: &Plane, w: u32, h: u32, spec: &DisplaySpec) -> Result<(), String> {
    let save16 = |data: Vec<u16>, channels: u8| -> Result<(), String> {
        let result = match channels {
            1 => image::ImageBuffer::<image::Luma<u16>, _>::from_raw(w, h, data).map(|b| b.save_with_format(&spec.path, image::ImageFormat::Png)),
            3 => image::ImageBuffer::<image::Rgb<u16>, _>::from_raw(w, h, data).map(|b| b.save_with_format(&spec.path, image::ImageFormat::Png)),
            _ => image::ImageBuffer::<image::Rgba<u16>, _>::from_raw(w, h, data).map(|b| b.save_with_format(&spec.path, image::ImageFormat::Png)),
        };
        result.ok_or_else(|| "pixel buffer size mismatch".to_string())?.map_err(|e| e.to_string())
    };
    if spec.mode == DisplayMode::Z {
        tracing::info!(path = %spec.path.display(), "PNG cannot store float depth: z normalised to 16 bits (nearest 0, farthest and empty 65535)");
        let Samples::F32(z) = &plane.samples else { return Err("depth plane is not float".into()) };
        return save16(normalized_depth(z), 1);
    }
    if spec.quantize.is_float() {
        tracing::info!(path = %spec.path.display(), "PNG cannot store floats: Quantize one=0 written as 16 bits");
    }
    match &plane.samples {
        Samples::U16(levels) => save16(levels.clone(), plane.channels),
        Samples::U8(bytes) => {
            let color = match plane.channels {
                1 => image::ExtendedColorType::L8,
                3 => image::ExtendedColorType::Rgb8,
                _ => image::ExtendedColorType::Rgba8,
            };
            image::save_buffer_with_format(&spec.path, bytes, w, h, color, image::ImageFormat::Png).map_err(|e| e.to_string())
        }
        Samples::F32(_) | Samples::Tile(_) => Err("PNG colour plane is not integer samples".into()),
    }
}

/// Writes one TIFF image of colour type `C`; `alpha` adds an associated-alpha extra sample.
fn tiff_image<C: tiff::encoder::colortype::ColorType>(path: &Path, w: u32, h: u32, data: &[C::Inner], alpha: bool) -> Result<(), String>
where
    [C::Inner]: tiff::encoder::TiffValue,
{
    let file = File::create(path).map_err(|e| e.to_string())?;
    let mut encoder = tiff::encoder::TiffEncoder::new(BufWriter::new(file)).map_err(|e| e.to_string())?.with_compression(tiff::encoder::Compression::Lzw);
    let mut image = encoder.new_image::<C>(w, h).map_err(|e| e.to_string())?;
    if alpha {
        image.extra_samples(&[tiff::tags::ExtraSamples::AssociatedAlpha]).map_err(|e| e.to_string())?;
    }
    image.write_data(data).map_err(|e| e.to_string())
}

fn write_tiff(plane: &Plane, w: u32, h: u32, spec: &DisplaySpec) -> Result<(), String> {
    use tiff::encoder::colortype::{Gray8, Gray16, Gray32Float, RGB8, RGB16, RGB32Float};
    let path = spec.path.as_path();
    let alpha = plane.channels == 4;
    match (&plane.samples, plane.channels) {
        (Samples::F32(v), 1) => tiff_image::<Gray32Float>(path, w, h, v, false),
        (Samples::F32(v), _) => tiff_image::<RGB32Float>(path, w, h, v, alpha),
        (Samples::U16(v), 1) => tiff_image::<Gray16>(path, w, h, v, false),
        (Samples::U16(v), _) => tiff_image::<RGB16>(path, w, h, v, alpha),
        (Samples::U8(v), 1) => tiff_image::<Gray8>(path, w, h, v, false),
        (Samples::U8(v), _) => tiff_image::<RGB8>(path, w, h, v, alpha),
        (Samples::Tile(_), _) => Err("a single tile is not an image".into()),
    }
}

fn write_exr(plane: &Plane, w: u32, h: u32, spec: &DisplaySpec, full_float: bool) -> Result<(), String> {
    use exr::prelude::{AnyChannel, AnyChannels, Encoding, FlatSamples, Image, Layer, LayerAttributes, SmallVec, WritableImage, f16};
    let Samples::F32(values) = &plane.samples else { return Err("EXR plane is not float".into()) };
    let stride = usize::from(plane.channels);
    let channel = |index: usize, full: bool| -> FlatSamples {
        let it = values.iter().skip(index).step_by(stride).copied();
        if full { FlatSamples::F32(it.collect()) } else { FlatSamples::F16(it.map(f16::from_f32).collect()) }
    };
    let mut channels: SmallVec<[AnyChannel<FlatSamples>; 4]> = SmallVec::new();
    let (colour, alpha, depth) = match spec.mode {
        DisplayMode::Rgb => (true, None, None),
        DisplayMode::Rgba => (true, Some(3), None),
        DisplayMode::Rgbaz => (true, Some(3), Some(4)),
        DisplayMode::A => (false, Some(0), None),
        DisplayMode::Z => (false, None, Some(0)),
        DisplayMode::Aov { .. } => (false, None, None),
    };
    // An output variable: three values as R, G, B (so viewers show them), one as Y.
    if let DisplayMode::Aov { width, .. } = spec.mode {
        let names: &[&str] = if width == 1 { &["Y"] } else { &["R", "G", "B"] };
        for (index, name) in names.iter().enumerate() {
            channels.push(AnyChannel::new(*name, channel(index, full_float)));
        }
    }
    if colour {
        for (index, name) in ["R", "G", "B"].into_iter().enumerate() {
            channels.push(AnyChannel::new(name, channel(index, full_float)));
        }
    }
    if let Some(a) = alpha {
        channels.push(AnyChannel::new("A", channel(a, full_float)));
    }
    if let Some(z) = depth {
        // Depth is always full float: half floats would band depth badly.
        channels.push(AnyChannel::new("Z", channel(z, true)));
    }
    let size = (w as usize, h as usize);
    // Blocks in increasing order: with the default (unspecified) order the parallel compressor
    // writes them as they finish, so the same image gave different file bytes run to run.
    let encoding = Encoding { line_order: exr::prelude::LineOrder::Increasing, ..Encoding::FAST_LOSSLESS };
    let layer = Layer::new(size, LayerAttributes::default(), encoding, AnyChannels::sort(channels));
    Image::from_layer(layer).write().to_file(&spec.path).map_err(|e| e.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::image_read::read_image_linear as load_image_linear;
    use crate::rib::{Param, ParamValue};
    use proptest::prelude::*;

    const NO_DITHER: Quantize = Quantize { zero: 0, one: 255, min: 0, max: 255, dither: 0.0 };

    /// Every value next to a half (k/2 and its neighbours one ulp either side, both signs) up
    /// to 2^17, the exact halves and integers around 2^23, and the specials round to the same
    /// integer as `f32::round`.
    #[test]
    fn round_to_integer_matches_round_at_every_half() {
        let check = |x: f32| {
            assert_eq!(round_to_integer(x) as i32, x.round() as i32, "{x:e}");
            assert_eq!(round_to_integer(x).is_nan(), x.is_nan());
        };
        for k in 0..(1u32 << 18) {
            let half = k as f32 * 0.5;
            for x in [half, half.next_up(), half.next_down()] {
                check(x);
                check(-x);
            }
        }
        for k in -64i32..64 {
            let x = 8_388_608.0f32 + k as f32 * 0.5;
            check(x);
            check(-x);
            check(x.next_down());
        }
        for x in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY, f32::MAX, f32::MIN, f32::MIN_POSITIVE, -0.0, 0.49999997, -0.49999997] {
            check(x);
        }
    }

    /// A 3×2 frame with distinct, exactly representable values and depths.
    fn frame() -> FrameImage {
        FrameImage {
            width: 3,
            height: 2,
            rgba: vec![[0.0, 0.25, 0.5, 1.0], [1.0, 0.75, 0.125, 1.0], [0.25, 0.25, 0.25, 0.5], [0.0, 0.0, 0.0, 0.0], [2.0, -1.0, 0.5, 1.0], [0.0625, 0.375, 0.875, 0.75]],
            z: vec![1.0, 2.5, 4.0, f32::INFINITY, 1.5, 3.0],
        }
    }

    fn spec(path: PathBuf, format: ImageFormat, mode: DisplayMode, quantize: Quantize) -> DisplaySpec {
        DisplaySpec { path, format, mode, quantize, tile: 0, depth_camera: None, append: false }
    }

    fn level(v: f32) -> u16 {
        (v.clamp(0.0, 1.0) * 255.0).round() as u16
    }

    #[test]
    fn format_follows_driver_then_extension() {
        let p = |s: &str| PathBuf::from(s);
        assert_eq!(format_for("file", &p("a.png")), ImageFormat::Tiff);
        assert_eq!(format_for("tiff", &p("a")), ImageFormat::Tiff);
        assert_eq!(format_for("png", &p("a.tif")), ImageFormat::Png);
        assert_eq!(format_for("framebuffer", &p("a")), ImageFormat::Png);
        assert_eq!(format_for("openexr", &p("a.tif")), ImageFormat::ExrHalf);
        assert_eq!(format_for("exr", &p("a")), ImageFormat::ExrHalf);
        assert_eq!(format_for("zfile", &p("a.EXR")), ImageFormat::DepthMap);
        assert_eq!(format_for("shadow", &p("a.tif")), ImageFormat::DepthMap);
        assert_eq!(format_for("Mydriver", &p("a.EXR")), ImageFormat::ExrHalf);
        assert_eq!(format_for("mydriver", &p("a.png")), ImageFormat::Png);
        assert_eq!(format_for("mydriver", &p("a.tiff")), ImageFormat::Tiff);
        assert_eq!(format_for("mydriver", &p("a.jpg")), ImageFormat::Tiff);
        let float = ParamList(vec![Param { name: "type".into(), decl: None, value: ParamValue::Str(vec!["float".into()]) }]);
        assert_eq!(format_for_display("openexr", &p("a.exr"), &float), ImageFormat::ExrFloat);
        assert_eq!(format_for_display("openexr", &p("a.exr"), &ParamList::default()), ImageFormat::ExrHalf);
        assert_eq!(format_for_display("png", &p("a.png"), &float), ImageFormat::Png);
        assert_eq!(display_path("teapot", "framebuffer"), p("teapot.png"));
        assert_eq!(display_path("out/teapot.png", "framebuffer"), p("out/teapot.png"));
        assert_eq!(display_path("teapot", "file"), p("teapot"));
        assert_eq!(parse_display_mode("RGBA"), Some(DisplayMode::Rgba));
        assert_eq!(parse_display_mode("rgbaz"), Some(DisplayMode::Rgbaz));
        assert_eq!(parse_display_mode("cmyk"), None);
    }

    #[test]
    fn exposure_applies_gain_then_inverse_gamma_to_colour_only() {
        let mut img = FrameImage { width: 1, height: 1, rgba: vec![[0.25, 0.5, -0.5, 0.5]], z: vec![1.0] };
        apply_exposure_and_background(&mut img, &PixelTransform { exposure: Exposure { gain: 2.0, gamma: 1.0 }, background: None, imager: None });
        assert_eq!(img.rgba[0], [0.5, 1.0, -1.0, 0.5]);
        apply_exposure_and_background(&mut img, &PixelTransform { exposure: Exposure { gain: 0.5, gamma: 2.0 }, background: None, imager: None });
        assert_eq!(img.rgba[0], [0.5, 0.5f32.sqrt(), 0.0, 0.5]);
        // A non-positive gamma is ignored rather than producing NaN or infinities.
        apply_exposure_and_background(&mut img, &PixelTransform { exposure: Exposure { gain: 2.0, gamma: 0.0 }, background: None, imager: None });
        assert_eq!(img.rgba[0], [1.0, 2.0 * 0.5f32.sqrt(), 0.0, 0.5]);
    }

    #[test]
    fn background_goes_under_the_pixel_before_exposure() {
        let mut img = FrameImage { width: 2, height: 1, rgba: vec![[0.2, 0.2, 0.2, 0.5], [0.0; 4]], z: vec![] };
        apply_exposure_and_background(&mut img, &PixelTransform { exposure: Exposure { gain: 2.0, gamma: 1.0 }, background: Some([1.0, 0.0, 0.5]), imager: None });
        // (0.2 + 0.5 * bg) * 2, alpha 1.
        assert_eq!(img.rgba[0], [1.4, 0.4, 0.9, 1.0]);
        assert_eq!(img.rgba[1], [2.0, 0.0, 1.0, 1.0]);
    }

    #[test]
    fn quantize_rounds_and_clamps_without_dither() {
        assert_eq!(quantize_value(0.5, 0, 0, 0, &NO_DITHER), 128);
        assert_eq!(quantize_value(0.25, 0, 0, 0, &NO_DITHER), 64);
        assert_eq!(quantize_value(1.2, 0, 0, 0, &NO_DITHER), 255);
        assert_eq!(quantize_value(-0.1, 0, 0, 0, &NO_DITHER), 0);
        assert_eq!(quantize_value(f32::NAN, 0, 0, 0, &NO_DITHER), 0);
        assert_eq!(quantize_value(f32::INFINITY, 0, 0, 0, &NO_DITHER), 255);
        let narrow = Quantize { zero: 0, one: 1000, min: 10, max: 900, dither: 0.0 };
        assert_eq!(quantize_value(0.5, 0, 0, 0, &narrow), 500);
        // A Display's "quantize" [128 255 0 255]: -1..1 onto 1..255, 0 at 128 (normals).
        let centred = Quantize { zero: 128, ..NO_DITHER };
        assert_eq!([-1.0, 0.0, 1.0].map(|v| quantize_value(v, 0, 0, 0, &centred)), [1, 128, 255]);
        assert_eq!(quantize_value(0.0, 0, 0, 0, &narrow), 10);
        assert_eq!(quantize_value(1.0, 0, 0, 0, &narrow), 900);
    }

    #[test]
    fn dither_is_a_pure_function_of_pixel_and_channel() {
        let mut seen = std::collections::HashSet::new();
        for y in 0..64 {
            for x in 0..64 {
                for c in 0..4 {
                    let n = dither_noise(x, y, c);
                    assert_eq!(n, dither_noise(x, y, c));
                    assert!((-1.0..1.0).contains(&n));
                    seen.insert(n.to_bits());
                }
            }
        }
        // Essentially all distinct: no repeating pattern across pixels or channels.
        assert!(seen.len() > 16_000, "{}", seen.len());
    }

    #[test]
    fn dither_averages_to_the_exact_value() {
        // one * v = 10.25: values are 10 or 11 and average close to 10.25 over many pixels.
        let q = Quantize { zero: 0, one: 255, min: 0, max: 255, dither: 0.5 };
        let v = 10.25 / 255.0;
        let mut sum = 0i64;
        for y in 0..100 {
            for x in 0..100 {
                let level = quantize_value(v, x, y, 0, &q);
                assert!(level == 10 || level == 11, "{level}");
                sum += i64::from(level);
            }
        }
        let mean = sum as f64 / 10_000.0;
        assert!((mean - 10.25).abs() < 0.03, "{mean}");
    }

    #[test]
    fn exr_files_are_byte_identical_run_to_run() {
        // Many 64-pixel blocks, so the parallel compressor finishes them in varying order.
        let (w, h) = (512u32, 384u32);
        let n = (w * h) as usize;
        let img =
            FrameImage { width: w, height: h, rgba: (0..n).map(|i| [(i % 97) as f32 / 97.0, (i % 13) as f32 / 13.0, 0.5, 1.0]).collect(), z: (0..n).map(|i| i as f32).collect() };
        let dir = tempfile::tempdir().expect("tempdir");
        let bytes: Vec<Vec<u8>> = (0..4)
            .map(|k| {
                let path = dir.path().join(format!("{k}.exr"));
                write_display(&img, &spec(path.clone(), ImageFormat::ExrHalf, DisplayMode::Rgbaz, Quantize::default())).expect("written");
                std::fs::read(&path).expect("read")
            })
            .collect();
        assert!(bytes.iter().all(|b| *b == bytes[0]), "the same image wrote different EXR bytes");
    }

    #[test]
    fn quantized_buckets_match_the_whole_image() {
        let q = Quantize::default();
        let img = FrameImage { width: 8, height: 4, rgba: (0..32).map(|i| [i as f32 / 32.0, 0.3, 0.7, 1.0]).collect(), z: vec![] };
        let specs = [spec(PathBuf::from("x.tif"), ImageFormat::Tiff, DisplayMode::Rgba, q)];
        let Samples::U8(whole) = encode_region(&img.rgba, &[], 8, (0, 0), &PixelTransform::IDENTITY, &specs).planes.remove(0).samples else { panic!("8-bit") };
        // The 4×2 region at (4, 2) quantized alone.
        let region: Vec<[f32; 4]> = (2..4).flat_map(|y| (4..8).map(move |x| (x, y))).map(|(x, y)| img.rgba[y * 8 + x]).collect();
        let Samples::U8(part) = encode_region(&region, &[], 4, (4, 2), &PixelTransform::IDENTITY, &specs).planes.remove(0).samples else { panic!("8-bit") };
        let expected: Vec<u8> = (2..4).flat_map(|y| (4..8).map(move |x| (x, y))).flat_map(|(x, y)| whole[(y * 8 + x) * 4..(y * 8 + x) * 4 + 4].to_vec()).collect();
        assert_eq!(part, expected);
    }

    proptest! {
        #[test]
        fn round_to_integer_matches_round(x in proptest::num::f32::ANY) {
            prop_assert_eq!(round_to_integer(x) as i32, x.round() as i32);
        }

        #[test]
        fn unpremultiply_rounds_as_floating_point_does(level in 0u16..=65535, alpha in 0u16..=65535, one in -5i32..70000, min in -10i32..300, max in -10i32..70000) {
            let q = Quantize { zero: 0, one, min, max, dither: 0.0 };
            let low = f64::from(min.max(0));
            let expected = if alpha == 0 {
                0
            } else {
                (f64::from(level) * f64::from(one) / f64::from(alpha)).round().clamp(low, f64::from(max.clamp(0, 65535)).max(low)).min(65535.0) as u16
            };
            prop_assert_eq!(unpremultiply(level, alpha, &q), expected);
        }

        #[test]
        fn quantized_values_stay_within_bounds(
            v in -2.0f32..3.0, x in 0u32..4096, y in 0u32..4096, c in 0u32..4,
            one in 1i32..70000, min in -10i32..100, span in 0i32..70000, dither in 0.0f32..2.0,
        ) {
            let q = Quantize { zero: 0, one, min, max: min + span, dither };
            let level = quantize_value(v, x, y, c, &q);
            prop_assert!(level >= q.min && level <= q.max);
            prop_assert_eq!(level, quantize_value(v, x, y, c, &q));
            // Dither moves a value by at most `dither` levels before rounding.
            let exact = one as f32 * v;
            let unclamped = level > q.min && level < q.max;
            prop_assert!(!unclamped || (level as f32 - exact).abs() <= dither + 0.5 + exact.abs() * 1e-6);
        }
    }

    #[test]
    fn missing_directory_is_a_write_error_naming_the_path() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("no/such/dir/out.png");
        let err = write_display(&frame(), &spec(path.clone(), ImageFormat::Png, DisplayMode::Rgb, NO_DITHER)).expect_err("fails");
        assert!(matches!(&err, OutputError::Write { path: p, .. } if *p == path));
        assert!(err.to_string().contains("out.png"));
    }

    #[test]
    fn an_image_is_renamed_into_place_whole_and_a_failed_write_keeps_the_old_one() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("out.tif");
        std::fs::write(&path, b"the previous image").expect("write");
        write_display(&frame(), &spec(path.clone(), ImageFormat::Tiff, DisplayMode::Rgb, NO_DITHER)).expect("writes");
        let names: Vec<String> = std::fs::read_dir(dir.path()).expect("dir").map(|e| e.expect("entry").file_name().to_string_lossy().into_owned()).collect();
        assert_eq!(names, ["out.tif"], "no partial file is left beside it");
        let written = std::fs::read(&path).expect("read");
        assert!(written.starts_with(b"II*\0") || written.starts_with(b"MM\0*"), "a whole TIFF replaced the old file");
        // A write that fails at the end (the name is taken by a folder, so the rename fails)
        // is an error naming the file and leaves no partial file behind.
        let taken = dir.path().join("taken.tif");
        std::fs::create_dir(&taken).expect("mkdir");
        let err = write_display(&frame(), &spec(taken.clone(), ImageFormat::Tiff, DisplayMode::Rgb, NO_DITHER)).expect_err("fails");
        assert!(matches!(&err, OutputError::Write { path: p, .. } if *p == taken));
        assert_eq!(std::fs::read_dir(dir.path()).expect("dir").count(), 2, "out.tif and the folder only");
        assert_eq!(std::fs::read(&path).expect("read"), written);
    }

    #[test]
    fn depth_modes_need_depth() {
        let dir = tempfile::tempdir().expect("tempdir");
        let mut img = frame();
        img.z.clear();
        let s = spec(dir.path().join("z.exr"), ImageFormat::ExrFloat, DisplayMode::Z, Quantize::FLOAT);
        assert!(write_display(&img, &s).is_err());
    }

    #[test]
    fn png_rgb_8bit_round_trips_exact_levels() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("out.png");
        let img = frame();
        write_display(&img, &spec(path.clone(), ImageFormat::Png, DisplayMode::Rgb, NO_DITHER)).expect("written");
        let read = image::open(&path).expect("png").into_rgb8();
        assert_eq!(read.dimensions(), (3, 2));
        for (p, expected) in read.pixels().zip(&img.rgba) {
            assert_eq!(p.0, [level(expected[0]), level(expected[1]), level(expected[2])].map(|v| v as u8));
        }
    }

    #[test]
    fn png_rgba_stores_unpremultiplied_colour() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("out.png");
        write_display(&frame(), &spec(path.clone(), ImageFormat::Png, DisplayMode::Rgba, NO_DITHER)).expect("written");
        let read = image::open(&path).expect("png").into_rgba8();
        // (0.25, 0.25, 0.25, 0.5): levels 64 and 128 → colour 64 * 255 / 128 = 127.5 → 128.
        assert_eq!(read.get_pixel(2, 0).0, [128, 128, 128, 128]);
        assert_eq!(read.get_pixel(0, 1).0, [0, 0, 0, 0]);
        assert_eq!(read.get_pixel(0, 0).0, [0, 64, 128, 255]);
        // Loading premultiplies again.
        let back = load_image_linear(&path).expect("load");
        assert!((back.rgba[2][0] - 128.0 / 255.0 * 128.0 / 255.0).abs() < 1e-6);
    }

    #[test]
    fn png_16bit_and_float_fallback() {
        let dir = tempfile::tempdir().expect("tempdir");
        let q16 = Quantize { zero: 0, one: 65535, min: 0, max: 65535, dither: 0.0 };
        for (name, q) in [("a.png", q16), ("b.png", Quantize::FLOAT)] {
            let path = dir.path().join(name);
            write_display(&frame(), &spec(path.clone(), ImageFormat::Png, DisplayMode::Rgb, q)).expect("written");
            let read = image::open(&path).expect("png").into_rgb16();
            assert_eq!(read.get_pixel(0, 0).0, [0, 16384, 32768]);
            assert_eq!(read.get_pixel(1, 1).0, [65535, 0, 32768]);
        }
    }

    #[test]
    fn png_alpha_and_normalised_depth() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("a.png");
        write_display(&frame(), &spec(path.clone(), ImageFormat::Png, DisplayMode::A, NO_DITHER)).expect("written");
        let alpha: Vec<u8> = image::open(&path).expect("png").into_luma8().into_raw();
        assert_eq!(alpha, vec![255, 255, 128, 0, 255, 191]);
        let path = dir.path().join("z.png");
        write_display(&frame(), &spec(path.clone(), ImageFormat::Png, DisplayMode::Z, NO_DITHER)).expect("written");
        let depth: Vec<u16> = image::open(&path).expect("png").into_luma16().into_raw();
        // Depths 1..4 → 0..65535; the empty pixel → 65535.
        assert_eq!(depth, vec![0, 32768, 65535, 65535, 10923, 43690]);
    }

    fn read_tiff(path: &Path) -> (tiff::ColorType, Option<Vec<u16>>, tiff::decoder::DecodingResult) {
        let mut d = tiff::decoder::Decoder::new(std::io::BufReader::new(File::open(path).expect("open"))).expect("tiff");
        let color = d.colortype().expect("colortype");
        let extra = d.find_tag_unsigned_vec::<u16>(tiff::tags::Tag::ExtraSamples).expect("tag");
        (color, extra, d.read_image().expect("pixels"))
    }

    #[test]
    fn tiff_rgba_8bit_is_premultiplied_with_associated_alpha() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("out.tif");
        let img = frame();
        write_display(&img, &spec(path.clone(), ImageFormat::Tiff, DisplayMode::Rgba, NO_DITHER)).expect("written");
        let (color, extra, data) = read_tiff(&path);
        assert_eq!(color, tiff::ColorType::RGBA(8));
        assert_eq!(extra, Some(vec![1]));
        let tiff::decoder::DecodingResult::U8(bytes) = data else { panic!("8-bit") };
        let expected: Vec<u8> = img.rgba.iter().flat_map(|p| p.map(|v| level(v) as u8)).collect();
        assert_eq!(bytes, expected);
        let back = load_image_linear(&path).expect("load");
        assert_eq!(back.rgba[2], [64.0 / 255.0, 64.0 / 255.0, 64.0 / 255.0, 128.0 / 255.0]);
    }

    #[test]
    fn tiff_16bit_rgb_and_gray_alpha() {
        let dir = tempfile::tempdir().expect("tempdir");
        let q = Quantize { zero: 0, one: 65535, min: 0, max: 65535, dither: 0.0 };
        let path = dir.path().join("rgb.tif");
        write_display(&frame(), &spec(path.clone(), ImageFormat::Tiff, DisplayMode::Rgb, q)).expect("written");
        let (color, _, data) = read_tiff(&path);
        assert_eq!(color, tiff::ColorType::RGB(16));
        let tiff::decoder::DecodingResult::U16(words) = data else { panic!("16-bit") };
        assert_eq!(&words[..6], &[0, 16384, 32768, 65535, 49151, 8192]);
        let path = dir.path().join("a.tif");
        write_display(&frame(), &spec(path.clone(), ImageFormat::Tiff, DisplayMode::A, NO_DITHER)).expect("written");
        let (color, _, data) = read_tiff(&path);
        assert_eq!(color, tiff::ColorType::Gray(8));
        let tiff::decoder::DecodingResult::U8(bytes) = data else { panic!("8-bit") };
        assert_eq!(bytes, vec![255, 255, 128, 0, 255, 191]);
    }

    #[test]
    fn tiff_float_colour_and_depth_are_exact() {
        let dir = tempfile::tempdir().expect("tempdir");
        let img = frame();
        let path = dir.path().join("f.tif");
        write_display(&img, &spec(path.clone(), ImageFormat::Tiff, DisplayMode::Rgba, Quantize::FLOAT)).expect("written");
        let (color, extra, data) = read_tiff(&path);
        assert_eq!((color, extra), (tiff::ColorType::RGBA(32), Some(vec![1])));
        let tiff::decoder::DecodingResult::F32(values) = data else { panic!("float") };
        assert_eq!(values, img.rgba.iter().flatten().copied().collect::<Vec<_>>());
        let path = dir.path().join("z.tif");
        write_display(&img, &spec(path.clone(), ImageFormat::Tiff, DisplayMode::Z, NO_DITHER)).expect("written");
        let (color, _, data) = read_tiff(&path);
        assert_eq!(color, tiff::ColorType::Gray(32));
        let tiff::decoder::DecodingResult::F32(values) = data else { panic!("float") };
        assert_eq!(values, img.z);
    }

    #[test]
    fn exr_half_and_float_round_trip_with_depth() {
        let dir = tempfile::tempdir().expect("tempdir");
        let img = frame();
        // Half: every test value is exactly representable.
        let path = dir.path().join("h.exr");
        write_display(&img, &spec(path.clone(), ImageFormat::ExrHalf, DisplayMode::Rgbaz, Quantize::default())).expect("written");
        let back = load_image_linear(&path).expect("load");
        assert_eq!((back.width, back.height), (3, 2));
        assert_eq!(back.rgba, img.rgba);
        assert_eq!(back.z, img.z);
        // Float: arbitrary values survive bit for bit.
        let mut odd = img.clone();
        odd.rgba[0] = [0.1, 1.0 / 3.0, 1e-7, 0.999];
        let path = dir.path().join("f.exr");
        write_display(&odd, &spec(path.clone(), ImageFormat::ExrFloat, DisplayMode::Rgb, Quantize::default())).expect("written");
        let back = load_image_linear(&path).expect("load");
        assert_eq!(back.rgba[0], [0.1, 1.0 / 3.0, 1e-7, 1.0]);
        assert!(back.z.is_empty());
    }

    #[test]
    fn same_frame_gives_byte_identical_files() {
        let dir = tempfile::tempdir().expect("tempdir");
        for (name, format) in [("a.png", ImageFormat::Png), ("a.tif", ImageFormat::Tiff), ("a.exr", ImageFormat::ExrHalf)] {
            let first = dir.path().join(format!("1{name}"));
            let second = dir.path().join(format!("2{name}"));
            for path in [&first, &second] {
                write_display(&frame(), &spec(path.clone(), format, DisplayMode::Rgba, Quantize::default())).expect("written");
            }
            assert_eq!(std::fs::read(&first).expect("read"), std::fs::read(&second).expect("read"), "{name}");
        }
    }
}
