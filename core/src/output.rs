//! From filtered pixels to files: Exposure, Imager "background", Quantize (with deterministic
//! dither), and the display drivers (TIFF, PNG, EXR half/float; "framebuffer" → PNG).
//!
//! CONTRACT (helper E fills the bodies; keep the public signatures).

use serde::{Deserialize, Serialize};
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

/// Picks a format from a display driver name and the file name's extension.
pub fn format_for(driver: &str, path: &Path) -> ImageFormat {
    let _ = (driver, path);
    ImageFormat::Png
}

/// Applies Exposure and Imager "background" (color under premultiplied pixels) in place.
pub fn apply_exposure_and_background(img: &mut FrameImage, exposure: Exposure, background: Option<[f32; 3]>) {
    let _ = (img, exposure, background);
}

/// Writes one display of a frame.
pub fn write_display(img: &FrameImage, spec: &DisplaySpec) -> Result<(), OutputError> {
    let _ = (img, spec);
    Ok(())
}
