//! Reading image files: PNG, TIFF and OpenEXR into linear float RGBA ([`read_image_linear`]),
//! and an OpenEXR file's first layer with every channel and attribute ([`read_exr_layer`]).
//!
//! The one place image files are decoded: the metrics (`reyes compare`, sweeps), the shadow
//! maps and the output tests read through it, and textures will. It depends on no other module
//! of the renderer, so none of them depends on another just to read a file.

use std::path::Path;

/// Why an image file could not be read (the decoder's message; the caller names the file).
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct ImageReadError(pub String);

/// A whole frame's pixels after hiding and filtering (premultiplied linear RGBA, depth), or an
/// image file read as such. Also [`crate::output::FrameImage`].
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

/// The first valid layer of an OpenEXR file: every channel as flat samples, with the layer's
/// attributes.
pub type ExrLayer = exr::prelude::Layer<exr::prelude::AnyChannels<exr::prelude::FlatSamples>>;

/// Reads a PNG, TIFF (8/16-bit integer or 32-bit float; grey, grey+alpha, RGB, RGBA) or EXR file
/// into premultiplied linear RGBA: integer values are divided by their maximum (255 or 65535)
/// with no gamma conversion; PNG's and unassociated TIFF alpha are multiplied into the colour.
/// Grey files give equal R, G, B. `z` holds an EXR's `Z` channel when it has one, else is empty.
pub fn read_image_linear(path: &Path) -> Result<FrameImage, ImageReadError> {
    let extension = path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
    match extension.as_deref() {
        Some("exr") => load_exr(path),
        Some("tif" | "tiff") => load_tiff(path),
        _ => load_with_image(path),
    }
    .map_err(ImageReadError)
}

fn premultiply(pixels: &mut [[f32; 4]]) {
    for p in pixels {
        for c in 0..3 {
            p[c] *= p[3];
        }
    }
}

fn load_with_image(path: &Path) -> Result<FrameImage, String> {
    let decoded = image::open(path).map_err(|e| e.to_string())?.into_rgba32f();
    let (width, height) = decoded.dimensions();
    let mut rgba: Vec<[f32; 4]> = decoded.pixels().map(|p| p.0).collect();
    premultiply(&mut rgba);
    Ok(FrameImage { width, height, rgba, z: Vec::new() })
}

fn load_tiff(path: &Path) -> Result<FrameImage, String> {
    use tiff::ColorType;
    use tiff::decoder::{Decoder, DecodingResult};
    let file = std::fs::File::open(path).map_err(|e| e.to_string())?;
    let mut decoder = Decoder::new(std::io::BufReader::new(file)).map_err(|e| e.to_string())?;
    let (width, height) = decoder.dimensions().map_err(|e| e.to_string())?;
    let color = decoder.colortype().map_err(|e| e.to_string())?;
    // ExtraSamples 2 is unassociated alpha; 1 (associated) or absent is taken as premultiplied.
    let unassociated = decoder.find_tag_unsigned_vec::<u16>(tiff::tags::Tag::ExtraSamples).ok().flatten().is_some_and(|v| v.first() == Some(&2));
    let channels = match color {
        ColorType::Gray(_) => 1,
        ColorType::GrayA(_) => 2,
        ColorType::RGB(_) => 3,
        ColorType::RGBA(_) => 4,
        other => return Err(format!("unsupported TIFF colour type {other:?}")),
    };
    let values: Vec<f32> = match decoder.read_image().map_err(|e| e.to_string())? {
        DecodingResult::U8(v) => v.into_iter().map(|x| f32::from(x) / 255.0).collect(),
        DecodingResult::U16(v) => v.into_iter().map(|x| f32::from(x) / 65535.0).collect(),
        DecodingResult::F16(v) => v.into_iter().map(f32::from).collect(),
        DecodingResult::F32(v) => v,
        _ => return Err("unsupported TIFF sample format".into()),
    };
    let pixels = width as usize * height as usize;
    if values.len() < pixels * channels {
        return Err(format!("{} samples for {width}x{height}x{channels}", values.len()));
    }
    let mut rgba: Vec<[f32; 4]> = values
        .chunks_exact(channels)
        .take(pixels)
        .map(|s| match channels {
            1 => [s[0], s[0], s[0], 1.0],
            2 => [s[0], s[0], s[0], s[1]],
            3 => [s[0], s[1], s[2], 1.0],
            _ => [s[0], s[1], s[2], s[3]],
        })
        .collect();
    if unassociated || channels == 2 {
        premultiply(&mut rgba);
    }
    Ok(FrameImage { width, height, rgba, z: Vec::new() })
}

/// How a file stored its samples (what a texture made from it keeps).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SampleDepth {
    /// 8-bit integers.
    U8,
    /// 16-bit integers.
    U16,
    /// 32-bit floats (also half floats, widened).
    F32,
}

/// An image with every channel it has, as stored: no premultiplication, integers divided by
/// their maximum. Samples interleaved, rows from the top.
#[derive(Clone, Debug, PartialEq)]
pub struct ChannelImage {
    /// Width.
    pub width: u32,
    /// Height.
    pub height: u32,
    /// Channels per pixel (1 or more).
    pub channels: usize,
    /// How the file stored them.
    pub depth: SampleDepth,
    /// `width * height * channels` values.
    pub data: Vec<f32>,
}

/// Reads a PNG, TIFF (8/16-bit, float; any channel count; strips or tiles) or EXR file with all
/// its channels as stored (for textures). EXR channels come R, G, B, A first (or Y), then the
/// others by name.
pub fn read_image_channels(path: &Path) -> Result<ChannelImage, ImageReadError> {
    let extension = path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
    let image = match extension.as_deref() {
        Some("exr") => exr_channels(path),
        Some("png" | "jpg" | "jpeg") => png_channels(path),
        // TIFF whatever the name says (textures are often named .tx, .map, .temp).
        _ => tiff_channels(path).or_else(|tiff_error| png_channels(path).map_err(|_| tiff_error)),
    }
    .map_err(ImageReadError)?;
    let expected = image.width as usize * image.height as usize * image.channels;
    if image.width == 0 || image.height == 0 || image.channels == 0 {
        return Err(ImageReadError(format!("empty image ({}x{}, {} channels)", image.width, image.height, image.channels)));
    }
    if image.data.len() < expected {
        return Err(ImageReadError(format!("{} samples for {}x{}x{}", image.data.len(), image.width, image.height, image.channels)));
    }
    Ok(image)
}

fn png_channels(path: &Path) -> Result<ChannelImage, String> {
    let decoded = image::open(path).map_err(|e| e.to_string())?;
    let channels = usize::from(decoded.color().channel_count());
    let depth = if decoded.color().bytes_per_pixel() as usize / channels.max(1) >= 2 { SampleDepth::U16 } else { SampleDepth::U8 };
    let (width, height) = (decoded.width(), decoded.height());
    let data: Vec<f32> = match channels {
        1 => decoded.to_luma32f().into_raw(),
        2 => decoded.to_luma_alpha32f().into_raw(),
        3 => decoded.into_rgb32f().into_raw(),
        _ => decoded.into_rgba32f().into_raw(),
    };
    Ok(ChannelImage { width, height, channels: channels.min(4), depth, data })
}

fn tiff_channels(path: &Path) -> Result<ChannelImage, String> {
    use tiff::ColorType;
    use tiff::decoder::{Decoder, DecodingResult};
    let file = std::fs::File::open(path).map_err(|e| e.to_string())?;
    let mut decoder = Decoder::new(std::io::BufReader::new(file)).map_err(|e| e.to_string())?;
    let (width, height) = decoder.dimensions().map_err(|e| e.to_string())?;
    let channels = match decoder.colortype().map_err(|e| e.to_string())? {
        ColorType::Gray(_) => 1,
        ColorType::GrayA(_) => 2,
        ColorType::RGB(_) => 3,
        ColorType::RGBA(_) => 4,
        ColorType::Multiband { num_samples, .. } => usize::from(num_samples),
        other => return Err(format!("unsupported TIFF colour type {other:?}")),
    };
    let (depth, data) = match decoder.read_image().map_err(|e| e.to_string())? {
        DecodingResult::U8(v) => (SampleDepth::U8, v.into_iter().map(|x| f32::from(x) / 255.0).collect()),
        DecodingResult::U16(v) => (SampleDepth::U16, v.into_iter().map(|x| f32::from(x) / 65535.0).collect()),
        DecodingResult::F16(v) => (SampleDepth::F32, v.into_iter().map(f32::from).collect()),
        DecodingResult::F32(v) => (SampleDepth::F32, v),
        DecodingResult::F64(v) => (SampleDepth::F32, v.into_iter().map(|x| x as f32).collect()),
        _ => return Err("unsupported TIFF sample format".into()),
    };
    Ok(ChannelImage { width, height, channels, depth, data })
}

fn exr_channels(path: &Path) -> Result<ChannelImage, String> {
    let layer = exr_layer(path)?;
    let (w, h) = (layer.size.width(), layer.size.height());
    let rank = |name: &str| match name {
        "R" | "Y" => 0,
        "G" => 1,
        "B" => 2,
        "A" => 3,
        _ => 4,
    };
    let mut list: Vec<(String, Vec<f32>)> =
        layer.channel_data.list.iter().map(|c| (c.name.to_string(), c.sample_data.values_as_f32().collect::<Vec<f32>>())).filter(|(_, v)| v.len() == w * h).collect();
    list.sort_by(|a, b| rank(&a.0).cmp(&rank(&b.0)).then(a.0.cmp(&b.0)));
    let channels = list.len();
    let mut data = vec![0.0; w * h * channels];
    for (c, (_, values)) in list.iter().enumerate() {
        for (i, v) in values.iter().enumerate() {
            data[i * channels + c] = *v;
        }
    }
    let width = u32::try_from(w).map_err(|e| e.to_string())?;
    let height = u32::try_from(h).map_err(|e| e.to_string())?;
    Ok(ChannelImage { width, height, channels, depth: SampleDepth::F32, data })
}

/// The first valid layer of an OpenEXR file, every channel, at full resolution, with its
/// attributes.
pub fn read_exr_layer(path: &Path) -> Result<ExrLayer, ImageReadError> {
    exr_layer(path).map_err(ImageReadError)
}

fn exr_layer(path: &Path) -> Result<ExrLayer, String> {
    use exr::prelude::{ReadChannels, ReadLayers, read};
    let image = read().no_deep_data().largest_resolution_level().all_channels().first_valid_layer().all_attributes().from_file(path).map_err(|e| e.to_string())?;
    Ok(image.layer_data)
}

fn load_exr(path: &Path) -> Result<FrameImage, String> {
    let layer = &exr_layer(path)?;
    let (w, h) = (layer.size.width(), layer.size.height());
    let pixels = w * h;
    let channel = |name: &str| -> Option<Vec<f32>> {
        layer.channel_data.list.iter().find(|c| c.name.to_string() == name).map(|c| c.sample_data.values_as_f32().collect::<Vec<f32>>()).filter(|v| v.len() == pixels)
    };
    let alpha = channel("A");
    let (r, g, b) = match (channel("R"), channel("G"), channel("B"), channel("Y")) {
        (Some(r), Some(g), Some(b), _) => (r, g, b),
        (_, _, _, Some(y)) => (y.clone(), y.clone(), y),
        _ => {
            let zero = vec![0.0; pixels];
            (zero.clone(), zero.clone(), zero)
        }
    };
    let rgba = (0..pixels).map(|i| [r[i], g[i], b[i], alpha.as_ref().map_or(1.0, |a| a[i])]).collect();
    let width = u32::try_from(w).map_err(|e| e.to_string())?;
    let height = u32::try_from(h).map_err(|e| e.to_string())?;
    Ok(FrameImage { width, height, rgba, z: channel("Z").unwrap_or_default() })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn png_alpha_is_multiplied_into_the_colour_as_linear_values() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("a.png");
        image::RgbaImage::from_raw(1, 1, vec![255, 102, 0, 51]).expect("one pixel").save(&path).expect("write");
        let img = read_image_linear(&path).expect("reads");
        assert_eq!((img.width, img.height, img.z.len()), (1, 1, 0));
        let a = 51.0 / 255.0;
        let expected = [a, 0.4 * a, 0.0, a];
        assert!(img.rgba[0].iter().zip(expected).all(|(x, e)| (x - e).abs() < 1e-6), "{:?}", img.rgba[0]);
    }

    #[test]
    fn unreadable_files_are_errors_not_panics() {
        let dir = tempfile::tempdir().expect("tempdir");
        for name in ["x.png", "x.tif", "x.exr"] {
            let path = dir.path().join(name);
            assert!(read_image_linear(&path).is_err(), "{name}: missing");
            std::fs::write(&path, b"not an image").expect("write");
            assert!(read_image_linear(&path).is_err(), "{name}: garbage");
        }
        assert!(read_exr_layer(&dir.path().join("x.exr")).is_err());
    }
}
