//! A finished bucket's encoded pixels (what workers send in RESULT) as 8-bit RGBA for the web
//! page's mosaic: the first display's samples scaled to 0..255, tiles decompressed.

use crate::manager::obs::PreviewFormat;
use reyes_core::output::{EncodedRegion, Samples};

/// Why a bucket cannot be previewed.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum PreviewError {
    /// The bytes are not an encoded region.
    #[error("pixels do not decode: {0}")]
    Decode(String),
    /// The region has no display plane.
    #[error("no display plane")]
    NoPlane,
    /// A tile was sent but the frame's layout is not known (it was not found active).
    #[error("tile without a known tile layout")]
    UnknownTile,
    /// The samples do not cover the rectangle.
    #[error("{got} samples for a {width}x{height} rectangle of {channels} channels")]
    Short {
        /// Samples held.
        got: usize,
        /// Rectangle.
        width: u32,
        /// Rectangle.
        height: u32,
        /// Channels.
        channels: u8,
    },
}

/// RGBA8 of `width * height` pixels, row-major; alpha is 255 (the page shows colour, and a
/// canvas stores premultiplied values that would not read back exactly otherwise).
pub fn bucket_rgba(postcard_bytes: &[u8], fmt: Option<PreviewFormat>) -> Result<(EncodedRegion, Vec<u8>), PreviewError> {
    let region: EncodedRegion = postcard::from_bytes(postcard_bytes).map_err(|e| PreviewError::Decode(e.to_string()))?;
    let plane = region.planes.first().ok_or(PreviewError::NoPlane)?;
    let (w, h, c) = (region.width as usize, region.height as usize, usize::from(plane.channels.max(1)));
    let max = fmt.and_then(|f| f.quantize_max);
    // Each sample as 0..255, in a row-major buffer `stride` samples per row.
    let (values, stride): (Vec<u8>, usize) = match &plane.samples {
        Samples::U8(v) => (v.iter().map(|&x| scale(f32::from(x), max.unwrap_or(255.0))).collect(), w * c),
        Samples::U16(v) => (v.iter().map(|&x| scale(f32::from(x), max.filter(|m| *m > 255.0).unwrap_or(65535.0))).collect(), w * c),
        Samples::F32(v) => (v.iter().map(|&x| scale(x, 1.0)).collect(), w * c),
        Samples::Tile(lzw) => {
            let f = fmt.filter(|f| f.tile > 0).ok_or(PreviewError::UnknownTile)?;
            let raw = weezl::decode::Decoder::with_tiff_size_switch(weezl::BitOrder::Msb, 8).decode(lzw).map_err(|e| PreviewError::Decode(e.to_string()))?;
            let vals = match f.tile_bytes_per_sample {
                1 => raw.iter().map(|&x| scale(f32::from(x), max.unwrap_or(255.0))).collect(),
                2 => raw.chunks_exact(2).map(|b| scale(f32::from(u16::from_ne_bytes([b[0], b[1]])), max.unwrap_or(65535.0))).collect(),
                _ => raw.chunks_exact(4).map(|b| scale(f32::from_ne_bytes([b[0], b[1], b[2], b[3]]), 1.0)).collect(),
            };
            (vals, f.tile as usize * c)
        }
    };
    if h > 0 && (stride < w * c || values.len() < (h - 1) * stride + w * c) {
        return Err(PreviewError::Short { got: values.len(), width: region.width, height: region.height, channels: plane.channels });
    }
    let mut rgba = Vec::with_capacity(w * h * 4);
    for y in 0..h {
        for px in values[y * stride..y * stride + w * c].chunks_exact(c) {
            match c {
                1 | 2 => rgba.extend_from_slice(&[px[0], px[0], px[0], 255]),
                _ => rgba.extend_from_slice(&[px[0], px[1], px[2], 255]),
            }
        }
    }
    Ok((region, rgba))
}

/// `v` of `full` as 0..255, rounded; NaN shows black.
fn scale(v: f32, full: f32) -> u8 {
    let x = (v / full * 255.0).round();
    if x.is_nan() { 0 } else { x.clamp(0.0, 255.0) as u8 }
}

#[cfg(test)]
mod tests {
    use super::*;
    use reyes_core::output::Plane;

    fn encoded(samples: Samples, channels: u8, w: u32, h: u32) -> Vec<u8> {
        postcard::to_stdvec(&EncodedRegion { x0: 0, y0: 0, width: w, height: h, planes: vec![Plane { channels, samples }] }).expect("encodes")
    }

    #[test]
    fn eight_bit_rgba_keeps_colour_and_sets_alpha_opaque() {
        let bytes = encoded(Samples::U8(vec![10, 20, 30, 40, 50, 60, 70, 80]), 4, 2, 1);
        let (_, rgba) = bucket_rgba(&bytes, None).expect("previews");
        assert_eq!(rgba, vec![10, 20, 30, 255, 50, 60, 70, 255]);
    }

    #[test]
    fn floats_are_clamped_to_the_displayable_range() {
        let bytes = encoded(Samples::F32(vec![0.0, 0.5, 2.0, f32::NAN]), 1, 4, 1);
        let (_, rgba) = bucket_rgba(&bytes, None).expect("previews");
        let grey: Vec<u8> = rgba.chunks(4).map(|p| p[0]).collect();
        assert_eq!(grey, vec![0, 128, 255, 0]);
    }

    #[test]
    fn a_short_plane_is_refused_not_read_past() {
        let bytes = encoded(Samples::U8(vec![1, 2, 3]), 3, 2, 2);
        assert!(matches!(bucket_rgba(&bytes, None), Err(PreviewError::Short { .. })));
    }

    #[test]
    fn a_padded_tile_is_cut_to_its_rectangle() {
        // A 2x1 grey rectangle in a 4x4 tile of 8-bit samples.
        let mut raw = vec![0u8; 16];
        raw[0] = 100;
        raw[1] = 200;
        let lzw = weezl::encode::Encoder::with_tiff_size_switch(weezl::BitOrder::Msb, 8).encode(&raw).expect("compresses");
        let bytes = encoded(Samples::Tile(lzw), 1, 2, 1);
        let fmt = PreviewFormat { width: 2, height: 1, tile: 4, tile_bytes_per_sample: 1, quantize_max: Some(255.0) };
        let (_, rgba) = bucket_rgba(&bytes, Some(fmt)).expect("previews");
        assert_eq!(rgba, vec![100, 100, 100, 255, 200, 200, 200, 255]);
        assert!(matches!(bucket_rgba(&bytes, None), Err(PreviewError::UnknownTile)));
    }
}
