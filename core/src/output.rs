//! From filtered pixels to files: Exposure, Imager "background", Quantize (with deterministic
//! dither), and the display drivers (TIFF, PNG, EXR half/float; "framebuffer" → PNG).
//!
//! Order (RISpec 3.2 §4.1.4): filtered premultiplied pixels → Imager "background" →
//! Exposure → Quantize → display driver.
//!
//! Stored alpha conventions: TIFF and EXR keep premultiplied colour (TIFF tagged as associated
//! alpha, as RenderMan writes it); PNG, whose specification says colour is not premultiplied,
//! gets colour divided by alpha after quantization. EXR is a float format and ignores Quantize.

use crate::rib::ParamList;
use serde::{Deserialize, Serialize};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

/// A whole frame's pixels after hiding and filtering (premultiplied linear RGBA, depth).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FrameImage {
    /// Width (the crop window's width).
    pub width: u32,
    /// Height.
    pub height: u32,
    /// RGBA per pixel, row-major.
    pub rgba: Vec<[f32; 4]>,
    /// Depth per pixel.
    pub z: Vec<f32>,
}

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

/// `Quantize "rgba" one min max dither`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Quantize {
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
        Quantize { one: 255, min: 0, max: 255, dither: 0.5 }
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
    pub const FLOAT: Quantize = Quantize { one: 0, min: 0, max: 0, dither: 0.0 };
    /// 16-bit quantization without dither: what integer-only formats (PNG) use for float output.
    pub const SIXTEEN_BIT: Quantize = Quantize { one: 65535, min: 0, max: 65535, dither: 0.0 };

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
/// "file"/"tiff" → TIFF, "png" → PNG, "exr"/"openexr" → EXR half, "framebuffer" → PNG (there is
/// no window to open); any other driver goes by the extension (.tif/.tiff/.png/.exr), else TIFF.
pub fn format_for(driver: &str, path: &Path) -> ImageFormat {
    match driver.to_ascii_lowercase().as_str() {
        "file" | "tiff" => ImageFormat::Tiff,
        "png" | "framebuffer" => ImageFormat::Png,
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
pub fn apply_exposure_and_background(img: &mut FrameImage, exposure: Exposure, background: Option<[f32; 3]>) {
    if let Some(bg) = background {
        for pixel in &mut img.rgba {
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
    let inverse_gamma = 1.0 / exposure.gamma;
    for pixel in &mut img.rgba {
        for c in &mut pixel[..3] {
            *c = if inverse_gamma == 1.0 { *c * gain } else { (*c * gain).max(0.0).powf(inverse_gamma) };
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

/// RISpec's quantization of one channel value of pixel `(x, y)`:
/// `round(one * v + dither * random(-1..1))` clamped to `[min, max]`. NaN counts as 0.
/// With `one == 0` (float output) the value is returned unchanged, rounded to an integer.
pub fn quantize_value(v: f32, x: u32, y: u32, channel: u32, q: &Quantize) -> i32 {
    let v = if v.is_nan() { 0.0 } else { v };
    let noise = if q.dither != 0.0 { q.dither * dither_noise(x, y, channel) } else { 0.0 };
    let value = (q.one as f32 * v + noise).round();
    if q.is_float() {
        return value as i32;
    }
    // f32 → i32 saturates, so huge values cannot wrap before the clamp.
    (value as i32).clamp(q.min, q.max.max(q.min))
}

/// Quantizes premultiplied RGBA pixels of a region whose top-left pixel is `origin` in the image
/// (dither depends on image coordinates, so buckets quantized apart match the whole image).
/// Four values per pixel, clamped to `0..=65535`. Float quantization (`one == 0`) falls back to
/// [`Quantize::SIXTEEN_BIT`].
pub fn quantize_pixels(pixels: &[[f32; 4]], width: u32, origin: (u32, u32), q: &Quantize) -> Vec<u16> {
    let q = if q.is_float() { Quantize::SIXTEEN_BIT } else { *q };
    let mut out = Vec::with_capacity(pixels.len() * 4);
    let width = width.max(1) as usize;
    for (index, pixel) in pixels.iter().enumerate() {
        let x = origin.0 + (index % width) as u32;
        let y = origin.1 + (index / width) as u32;
        for (channel, &v) in pixel.iter().enumerate() {
            out.push(quantize_value(v, x, y, channel as u32, &q).clamp(0, 65535) as u16);
        }
    }
    out
}

/// Quantizes a whole frame's RGBA (see [`quantize_pixels`]): deterministic bytes for files and
/// for the farm's RESULT message.
pub fn quantize_rgba(img: &FrameImage, q: &Quantize) -> Vec<u16> {
    quantize_pixels(&img.rgba, img.width, (0, 0), q)
}

/// Colour divided by alpha on quantized values, for formats storing unassociated alpha.
fn unpremultiply(level: u16, alpha: u16, q: &Quantize) -> u16 {
    if alpha == 0 {
        return 0;
    }
    let straight = (f64::from(level) * f64::from(q.one) / f64::from(alpha)).round();
    straight.clamp(f64::from(q.min.max(0)), f64::from(q.max.clamp(0, 65535))) as u16
}

/// Writes one display of a frame.
///
/// The parent directory must exist (it is not created). Errors name the path.
pub fn write_display(img: &FrameImage, spec: &DisplaySpec) -> Result<(), OutputError> {
    let fail = |message: String| OutputError::Write { path: spec.path.clone(), message };
    let pixels = img.width as usize * img.height as usize;
    if img.width == 0 || img.height == 0 {
        return Err(fail("the image is empty".into()));
    }
    if img.rgba.len() != pixels {
        return Err(fail(format!("{} RGBA pixels for a {}x{} image", img.rgba.len(), img.width, img.height)));
    }
    if matches!(spec.mode, DisplayMode::Z | DisplayMode::Rgbaz) && img.z.len() != pixels {
        return Err(fail(format!("mode needs depth but the frame has {} depth values for {pixels} pixels", img.z.len())));
    }
    if let Some(parent) = spec.path.parent()
        && !parent.as_os_str().is_empty()
        && !parent.is_dir()
    {
        return Err(fail(format!("directory {} does not exist", parent.display())));
    }
    match spec.format {
        ImageFormat::Png => write_png(img, spec),
        ImageFormat::Tiff => write_tiff(img, spec),
        ImageFormat::ExrHalf => write_exr(img, spec, false),
        ImageFormat::ExrFloat => write_exr(img, spec, true),
    }
    .map_err(fail)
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

fn write_png(img: &FrameImage, spec: &DisplaySpec) -> Result<(), String> {
    let (w, h) = (img.width, img.height);
    let save16 = |data: Vec<u16>, channels: usize| -> Result<(), String> {
        let result = match channels {
            1 => image::ImageBuffer::<image::Luma<u16>, _>::from_raw(w, h, data).map(|b| b.save_with_format(&spec.path, image::ImageFormat::Png)),
            3 => image::ImageBuffer::<image::Rgb<u16>, _>::from_raw(w, h, data).map(|b| b.save_with_format(&spec.path, image::ImageFormat::Png)),
            _ => image::ImageBuffer::<image::Rgba<u16>, _>::from_raw(w, h, data).map(|b| b.save_with_format(&spec.path, image::ImageFormat::Png)),
        };
        result.ok_or_else(|| "pixel buffer size mismatch".to_string())?.map_err(|e| e.to_string())
    };
    let save8 = |data: Vec<u16>, channels: usize| -> Result<(), String> {
        let bytes: Vec<u8> = data.into_iter().map(|v| v.min(255) as u8).collect();
        let color = match channels {
            1 => image::ExtendedColorType::L8,
            3 => image::ExtendedColorType::Rgb8,
            _ => image::ExtendedColorType::Rgba8,
        };
        image::save_buffer_with_format(&spec.path, &bytes, w, h, color, image::ImageFormat::Png).map_err(|e| e.to_string())
    };

    if spec.mode == DisplayMode::Z {
        tracing::info!(path = %spec.path.display(), "PNG cannot store float depth: z normalised to 16 bits (nearest 0, farthest and empty 65535)");
        return save16(normalized_depth(&img.z), 1);
    }
    let q = if spec.quantize.is_float() {
        tracing::info!(path = %spec.path.display(), "PNG cannot store floats: Quantize one=0 written as 16 bits");
        Quantize::SIXTEEN_BIT
    } else {
        spec.quantize
    };
    if spec.mode == DisplayMode::Rgbaz {
        warn_depth_dropped(spec);
    }
    let levels = quantize_rgba(img, &q);
    let (data, channels): (Vec<u16>, usize) = match spec.mode {
        DisplayMode::Rgb => (levels.chunks_exact(4).flat_map(|p| [p[0], p[1], p[2]]).collect(), 3),
        DisplayMode::A => (levels.chunks_exact(4).map(|p| p[3]).collect(), 1),
        _ => (
            levels
                .chunks_exact(4)
                .flat_map(|p| [unpremultiply(p[0], p[3], &q), unpremultiply(p[1], p[3], &q), unpremultiply(p[2], p[3], &q), p[3]])
                .collect(),
            4,
        ),
    };
    if q.is_wide() { save16(data, channels) } else { save8(data, channels) }
}

/// Writes one TIFF image of colour type `C`; `alpha` adds an associated-alpha extra sample.
fn tiff_image<C: tiff::encoder::colortype::ColorType>(path: &Path, w: u32, h: u32, data: &[C::Inner], alpha: bool) -> Result<(), String>
where
    [C::Inner]: tiff::encoder::TiffValue,
{
    let file = File::create(path).map_err(|e| e.to_string())?;
    let mut encoder = tiff::encoder::TiffEncoder::new(BufWriter::new(file))
        .map_err(|e| e.to_string())?
        .with_compression(tiff::encoder::Compression::Lzw);
    let mut image = encoder.new_image::<C>(w, h).map_err(|e| e.to_string())?;
    if alpha {
        image.extra_samples(&[tiff::tags::ExtraSamples::AssociatedAlpha]).map_err(|e| e.to_string())?;
    }
    image.write_data(data).map_err(|e| e.to_string())
}

fn write_tiff(img: &FrameImage, spec: &DisplaySpec) -> Result<(), String> {
    use tiff::encoder::colortype::{Gray8, Gray16, Gray32Float, RGB8, RGB16, RGB32Float};
    let (w, h, path) = (img.width, img.height, spec.path.as_path());
    if spec.mode == DisplayMode::Rgbaz {
        warn_depth_dropped(spec);
    }
    let with_alpha = matches!(spec.mode, DisplayMode::Rgba | DisplayMode::Rgbaz);
    if spec.mode == DisplayMode::Z {
        return tiff_image::<Gray32Float>(path, w, h, &img.z, false);
    }
    if spec.quantize.is_float() {
        return match spec.mode {
            DisplayMode::A => tiff_image::<Gray32Float>(path, w, h, &img.rgba.iter().map(|p| p[3]).collect::<Vec<_>>(), false),
            DisplayMode::Rgb => tiff_image::<RGB32Float>(path, w, h, &img.rgba.iter().flat_map(|p| [p[0], p[1], p[2]]).collect::<Vec<_>>(), false),
            _ => tiff_image::<RGB32Float>(path, w, h, &img.rgba.iter().flatten().copied().collect::<Vec<_>>(), true),
        };
    }
    let levels = quantize_rgba(img, &spec.quantize);
    let data: Vec<u16> = match spec.mode {
        DisplayMode::A => levels.chunks_exact(4).map(|p| p[3]).collect(),
        DisplayMode::Rgb => levels.chunks_exact(4).flat_map(|p| [p[0], p[1], p[2]]).collect(),
        _ => levels,
    };
    let gray = spec.mode == DisplayMode::A;
    if spec.quantize.is_wide() {
        if gray { tiff_image::<Gray16>(path, w, h, &data, false) } else { tiff_image::<RGB16>(path, w, h, &data, with_alpha) }
    } else {
        let bytes: Vec<u8> = data.into_iter().map(|v| v.min(255) as u8).collect();
        if gray { tiff_image::<Gray8>(path, w, h, &bytes, false) } else { tiff_image::<RGB8>(path, w, h, &bytes, with_alpha) }
    }
}

fn write_exr(img: &FrameImage, spec: &DisplaySpec, full_float: bool) -> Result<(), String> {
    use exr::prelude::{AnyChannel, AnyChannels, Encoding, FlatSamples, Image, Layer, LayerAttributes, SmallVec, WritableImage, f16};
    let color = |index: usize| -> FlatSamples {
        if full_float {
            FlatSamples::F32(img.rgba.iter().map(|p| p[index]).collect())
        } else {
            FlatSamples::F16(img.rgba.iter().map(|p| f16::from_f32(p[index])).collect())
        }
    };
    let mut channels: SmallVec<[AnyChannel<FlatSamples>; 4]> = SmallVec::new();
    if matches!(spec.mode, DisplayMode::Rgb | DisplayMode::Rgba | DisplayMode::Rgbaz) {
        for (index, name) in ["R", "G", "B"].into_iter().enumerate() {
            channels.push(AnyChannel::new(name, color(index)));
        }
    }
    if matches!(spec.mode, DisplayMode::Rgba | DisplayMode::Rgbaz | DisplayMode::A) {
        channels.push(AnyChannel::new("A", color(3)));
    }
    if matches!(spec.mode, DisplayMode::Z | DisplayMode::Rgbaz) {
        // Depth is always full float: half floats would band depth badly.
        channels.push(AnyChannel::new("Z", FlatSamples::F32(img.z.clone())));
    }
    let size = (img.width as usize, img.height as usize);
    let layer = Layer::new(size, LayerAttributes::default(), Encoding::FAST_LOSSLESS, AnyChannels::sort(channels));
    Image::from_layer(layer).write().to_file(&spec.path).map_err(|e| e.to_string())
}
