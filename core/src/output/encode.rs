//! Display encoding: from a rectangle of filtered pixels to the exact sample values each Display
//! stores — Imager "background", Exposure, Quantize with its dither, the channels of the mode,
//! PNG's straight alpha — so that writing a file is only copying rows and compressing.
//!
//! Every value depends only on its pixel and the pixel's image coordinates (the dither is a hash
//! of them), so a frame encoded bucket by bucket — on farm workers or on render threads — equals
//! the frame encoded whole, byte for byte. This is what lets the farm master receive quantized
//! samples (a quarter of the float pixels' bytes at 8 bits) and spend no time on quantization.

use super::{DisplayMode, DisplaySpec, Exposure, FrameImage, ImageFormat, Quantize};
use serde::{Deserialize, Serialize};

/// The samples of one plane, interleaved by channel, row-major.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Samples {
    /// 8-bit integers (quantized with `max <= 255`).
    U8(#[serde(with = "serde_bytes")] Vec<u8>),
    /// 16-bit integers.
    U16(Vec<u16>),
    /// Floats (unquantized colour, depth, EXR).
    F32(Vec<f32>),
}

impl Samples {
    /// Number of samples held.
    pub fn len(&self) -> usize {
        match self {
            Samples::U8(v) => v.len(),
            Samples::U16(v) => v.len(),
            Samples::F32(v) => v.len(),
        }
    }
    /// True when no samples are held.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Copies `count` samples from `src[from..]` to `self[to..]`; false when the types differ or
    /// a range is out of bounds.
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

fn layout(spec: &DisplaySpec) -> (u8, Kind) {
    match spec.format {
        ImageFormat::ExrHalf | ImageFormat::ExrFloat => (
            match spec.mode {
                DisplayMode::Rgb => 3,
                DisplayMode::Rgba => 4,
                DisplayMode::Z | DisplayMode::A => 1,
                DisplayMode::Rgbaz => 5,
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

/// The quantization a display's integer samples use: its own, except that PNG cannot store
/// floats and takes 16 bits instead.
pub(super) fn stored_quantize(spec: &DisplaySpec) -> Quantize {
    if spec.format == ImageFormat::Png && spec.quantize.is_float() { Quantize::SIXTEEN_BIT } else { spec.quantize }
}

/// Imager "background" and Exposure, as [`super::apply_exposure_and_background`] defines them.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PixelTransform {
    /// Exposure.
    pub exposure: Exposure,
    /// Imager "background" colour.
    pub background: Option<[f32; 3]>,
}

impl PixelTransform {
    /// No imager, unit exposure.
    pub const IDENTITY: PixelTransform = PixelTransform { exposure: Exposure { gain: 1.0, gamma: 1.0 }, background: None };
}

/// Encodes the pixels of a `width`-wide rectangle whose top-left pixel is `origin` in image
/// coordinates, for every display in `displays`. `rgba` holds filtered premultiplied linear
/// pixels; `z` their depths (may be empty when no display stores depth).
pub fn encode_region(rgba: &[[f32; 4]], z: &[f32], width: u32, origin: (u32, u32), transform: &PixelTransform, displays: &[DisplaySpec]) -> EncodedRegion {
    let width_px = width.max(1) as usize;
    let height = (rgba.len() / width_px) as u32;
    let mut exposed = rgba.to_vec();
    super::transform_pixels(&mut exposed, transform.exposure, transform.background);
    let planes = displays.iter().map(|d| encode_plane(&exposed, z, width_px, origin, d)).collect();
    EncodedRegion { x0: origin.0, y0: origin.1, width: if rgba.is_empty() { 0 } else { width }, height, planes }
}

/// Encodes a whole (exposed) frame image for one display.
pub(super) fn encode_image(img: &FrameImage, spec: &DisplaySpec) -> Plane {
    encode_plane(&img.rgba, &img.z, img.width.max(1) as usize, (0, 0), spec)
}

fn encode_plane(rgba: &[[f32; 4]], z: &[f32], width: usize, origin: (u32, u32), spec: &DisplaySpec) -> Plane {
    let (channels, kind) = layout(spec);
    let depth = |i: usize| z.get(i).copied().unwrap_or(f32::INFINITY);
    if kind == Kind::F32 {
        let mut out = Vec::with_capacity(rgba.len() * usize::from(channels));
        let exr = matches!(spec.format, ImageFormat::ExrHalf | ImageFormat::ExrFloat);
        for (i, p) in rgba.iter().enumerate() {
            match (spec.mode, channels) {
                (DisplayMode::Z, _) => out.push(depth(i)),
                (DisplayMode::A, _) => out.push(p[3]),
                (_, 3) => out.extend_from_slice(&p[..3]),
                (DisplayMode::Rgbaz, 5) if exr => {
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
    let mut levels = Vec::with_capacity(rgba.len() * usize::from(channels));
    for (i, p) in rgba.iter().enumerate() {
        let x = origin.0 + (i % width) as u32;
        let y = origin.1 + (i / width) as u32;
        let level = |c: usize| super::quantize_value(p[c], x, y, c as u32, &q).clamp(0, 65535) as u16;
        match channels {
            1 => levels.push(level(3)),
            3 => levels.extend([level(0), level(1), level(2)]),
            _ if straight_alpha => {
                let a = level(3);
                levels.extend([super::unpremultiply(level(0), a, &q), super::unpremultiply(level(1), a, &q), super::unpremultiply(level(2), a, &q), a]);
            }
            _ => levels.extend([level(0), level(1), level(2), level(3)]),
        }
    }
    let samples = if kind == Kind::U16 { Samples::U16(levels) } else { Samples::U8(levels.into_iter().map(|v| v.min(255) as u8).collect()) };
    Plane { channels, samples }
}

/// A frame's displays assembled from encoded regions: each display's samples for the whole image.
#[derive(Clone, Debug, PartialEq)]
pub struct DisplayFrame {
    /// Image width.
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// One plane per display, `width * height` pixels each.
    pub planes: Vec<Plane>,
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
                let len = n * usize::from(channels);
                let samples = match kind {
                    Kind::U8 => Samples::U8(vec![0; len]),
                    Kind::U16 => Samples::U16(vec![0; len]),
                    Kind::F32 => Samples::F32(vec![0.0; len]),
                };
                Plane { channels, samples }
            })
            .collect();
        DisplayFrame { width, height, planes, placed: Vec::new(), covered: 0 }
    }

    /// Checks that a region fits the image and has one plane of the right layout per display.
    pub fn check(&self, r: &EncodedRegion) -> Result<(), PlacementError> {
        let fits = r.x0.checked_add(r.width).is_some_and(|x1| x1 <= self.width) && r.y0.checked_add(r.height).is_some_and(|y1| y1 <= self.height);
        if !fits {
            return Err(PlacementError::OutOfBounds { x0: r.x0, y0: r.y0, width: r.width, height: r.height, image_w: self.width, image_h: self.height });
        }
        if r.planes.len() != self.planes.len() {
            return Err(PlacementError::Layout { index: r.planes.len().min(self.planes.len()), what: format!("{} planes for {} displays", r.planes.len(), self.planes.len()) });
        }
        let pixels = r.width as usize * r.height as usize;
        for (index, (dst, src)) in self.planes.iter().zip(&r.planes).enumerate() {
            let same_type = std::mem::discriminant(&dst.samples) == std::mem::discriminant(&src.samples);
            if dst.channels != src.channels || !same_type || src.samples.len() != pixels * usize::from(src.channels) {
                return Err(PlacementError::Layout { index, what: format!("{} channels, {} samples; expected {} channels of the display's type", src.channels, src.samples.len(), dst.channels) });
            }
        }
        Ok(())
    }

    /// Copies an encoded region into place, after [`DisplayFrame::check`].
    pub fn place(&mut self, r: &EncodedRegion) -> Result<(), PlacementError> {
        self.check(r)?;
        let pixels = r.width as usize * r.height as usize;
        for (dst, src) in self.planes.iter_mut().zip(&r.planes) {
            let c = usize::from(dst.channels);
            let row = r.width as usize * c;
            for y in 0..r.height as usize {
                let to = ((r.y0 as usize + y) * self.width as usize + r.x0 as usize) * c;
                // Bounds were checked above, so the copy cannot fail.
                let copied = dst.samples.copy_run(to, &src.samples, y * row, row);
                debug_assert!(copied);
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
        let w = self.width as usize;
        // Row runs of uncovered pixels, each encoded as a one-row region.
        for y in 0..self.height as usize {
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
                let empty = encode_region(&vec![[0.0; 4]; len], &vec![f32::INFINITY; len], len as u32, (start as u32, y as u32), transform, displays);
                for (dst, src) in self.planes.iter_mut().zip(&empty.planes) {
                    let c = usize::from(dst.channels);
                    let copied = dst.samples.copy_run((y * w + start) * c, &src.samples, 0, len * c);
                    debug_assert!(copied);
                }
            }
        }
        self.covered = n as u64;
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests: a failed unwrap is a failed test
mod tests {
    use super::*;
    use std::path::PathBuf;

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
        let quantizes = [Quantize::default(), Quantize { one: 65535, min: 0, max: 65535, dither: 0.5 }, Quantize::FLOAT, Quantize { one: 255, min: 10, max: 240, dither: 0.0 }];
        for format in [ImageFormat::Tiff, ImageFormat::Png, ImageFormat::ExrHalf, ImageFormat::ExrFloat] {
            for mode in [DisplayMode::Rgb, DisplayMode::Rgba, DisplayMode::Z, DisplayMode::A, DisplayMode::Rgbaz] {
                for quantize in quantizes {
                    out.push(DisplaySpec { path: PathBuf::from("unused"), format, mode, quantize });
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
        let transform = PixelTransform { exposure: Exposure { gain: 1.7, gamma: 2.2 }, background: Some([0.1, 0.2, 0.3]) };
        let mut exposed = img.clone();
        super::super::apply_exposure_and_background(&mut exposed, transform.exposure, transform.background);
        let whole: Vec<Plane> = specs.iter().map(|d| encode_image(&exposed, d)).collect();
        // Uneven 5x4 regions, placed in reverse order.
        let mut assembled = DisplayFrame::new(w, h, &specs);
        let mut regions = Vec::new();
        for y0 in (0..h).step_by(4) {
            for x0 in (0..w).step_by(5) {
                let (rw, rh) = ((w - x0).min(5), (h - y0).min(4));
                let at = |x: u32, y: u32| ((y0 + y) * w + x0 + x) as usize;
                let rgba: Vec<[f32; 4]> = (0..rh).flat_map(|y| (0..rw).map(move |x| (x, y))).map(|(x, y)| img.rgba[at(x, y)]).collect();
                let z: Vec<f32> = (0..rh).flat_map(|y| (0..rw).map(move |x| (x, y))).map(|(x, y)| img.z[at(x, y)]).collect();
                regions.push(encode_region(&rgba, &z, rw, (x0, y0), &transform, &specs));
            }
        }
        for r in regions.iter().rev() {
            assembled.place(r).unwrap();
        }
        for (k, (a, b)) in assembled.planes.iter().zip(&whole).enumerate() {
            assert_eq!(a, b, "display {k}: {:?}", specs[k]);
        }
    }

    #[test]
    fn layouts_match_what_each_format_stores() {
        let img = frame(2, 1);
        let spec = |format, mode, quantize| DisplaySpec { path: PathBuf::from("x"), format, mode, quantize };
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
        let transform = PixelTransform { exposure: Exposure::default(), background: Some([0.5, 0.25, 0.0]) };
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
        super::super::apply_exposure_and_background(&mut img, transform.exposure, transform.background);
        for (k, plane) in frame.planes.iter().enumerate() {
            assert_eq!(plane, &encode_image(&img, &specs[k]), "display {k}");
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
}
