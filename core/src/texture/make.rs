//! Making texture files: `MakeTexture`, `MakeLatLongEnvironment`, `MakeCubeFaceEnvironment`
//! (and `reyes maketexture`, and the conversion of a plain image on first use).
//!
//! Each level halves the last (rounding up) down to 1×1. A coarser texel is its four finer
//! texels' neighbourhood weighted by the request's filter (`box`, `triangle`, `gaussian`,
//! `catmull-rom`, `sinc` are accepted; the last two are taken as gaussian) of the request's
//! width in coarse texels, with the wrap mode deciding what lies past the edges. Widths
//! below 1 are taken as 1 (a narrower filter would alias).

use super::format::{FaceLevels, WriteSpec, write_texture};
use super::{MapKind, TextureError, Wrap};
use crate::image_read::{ChannelImage, read_image_channels};
use crate::rib::SourceLoc;
use std::path::{Path, PathBuf};

/// The filter that makes coarser levels.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MipFilter {
    /// Gaussian (true) or box (false) weights.
    pub gaussian: bool,
    /// Width along s in coarse texels.
    pub swidth: f32,
    /// Width along t.
    pub twidth: f32,
}

impl MipFilter {
    /// The filter a RIB request names (unknown names: gaussian).
    pub fn from_request(name: &str, swidth: f32, twidth: f32) -> MipFilter {
        let clean = |w: f32| if w.is_finite() { w.clamp(1.0, 8.0) } else { 1.0 };
        MipFilter { gaussian: !matches!(name, "box"), swidth: clean(swidth), twidth: clean(twidth) }
    }
}

impl Default for MipFilter {
    fn default() -> Self {
        MipFilter { gaussian: false, swidth: 1.0, twidth: 1.0 }
    }
}

/// What to make.
#[derive(Clone, Debug, PartialEq)]
pub enum MakeKind {
    /// `MakeTexture` with its wraps.
    Texture {
        /// swrap
        swrap: Wrap,
        /// twrap
        twrap: Wrap,
    },
    /// `MakeLatLongEnvironment`.
    LatLong,
    /// `MakeCubeFaceEnvironment`: six inputs +x −x +y −y +z −z, and the faces' field of view.
    CubeFace {
        /// Field of view of each face, degrees.
        fov: f32,
    },
}

/// One texture-making request, run before the frame after it (as `MakeShadow` is).
#[derive(Clone, Debug, PartialEq)]
pub struct MakeTextureJob {
    /// Input images as the scene names them (six for a cube).
    pub inputs: Vec<String>,
    /// Output file as the scene names it.
    pub output: String,
    /// What kind of map.
    pub kind: MakeKind,
    /// The filter of the coarser levels.
    pub filter: MipFilter,
    /// Where the request is.
    pub loc: SourceLoc,
}

/// Index `i` along an axis of `n` texels under `wrap`: `None` for black outside.
#[inline]
pub(crate) fn wrap_index(i: i64, n: u32, wrap: Wrap) -> Option<u32> {
    let n = i64::from(n);
    match wrap {
        Wrap::Periodic => Some(i.rem_euclid(n) as u32),
        Wrap::Clamp => Some(i.clamp(0, n - 1) as u32),
        Wrap::Black => (0..n).contains(&i).then_some(i as u32),
    }
}

/// Weights of the finer texels that make coarse texel `x` along one axis: (first fine index,
/// weights). The coarse texel's centre is at fine coordinate `2x + 1`.
fn weights(x: u32, fine_n: u32, coarse_n: u32, width: f32, gaussian: bool) -> (i64, Vec<f32>) {
    // Scale from coarse to fine: 2, except where the finer axis is odd and ends (taken as 2).
    let scale = f64::from(fine_n) / f64::from(coarse_n);
    let centre = (f64::from(x) + 0.5) * scale;
    let radius = 0.5 * f64::from(width) * scale;
    let first = (centre - radius).floor() as i64;
    let last = (centre + radius).ceil() as i64;
    let mut w = Vec::with_capacity((last - first) as usize);
    for i in first..last {
        let (lo, hi) = (i as f64, i as f64 + 1.0);
        let value = if gaussian {
            // Gaussian of standard deviation radius/2, at the texel centre.
            let d = (i as f64 + 0.5 - centre) / radius.max(1e-6);
            if d.abs() >= 1.0 { 0.0 } else { (-2.0 * d * d).exp() - (-2.0f64).exp() }
        } else {
            // The box's overlap with the texel.
            (hi.min(centre + radius) - lo.max(centre - radius)).max(0.0)
        };
        w.push(value as f32);
    }
    let sum: f32 = w.iter().sum();
    if sum > 0.0 {
        w.iter_mut().for_each(|v| *v /= sum);
    }
    (first, w)
}

/// Halves a level along both axes with the filter (separably: rows, then columns).
fn downsample(width: u32, height: u32, channels: usize, texels: &[f32], filter: &MipFilter, swrap: Wrap, twrap: Wrap) -> (u32, u32, Vec<f32>) {
    let (nw, nh) = (width.div_ceil(2).max(1), height.div_ceil(2).max(1));
    let along_s = |x: u32| weights(x, width, nw, filter.swidth, filter.gaussian);
    let along_t = |y: u32| weights(y, height, nh, filter.twidth, filter.gaussian);
    // Rows first: width nw, height `height`.
    let mut rows = vec![0.0f32; nw as usize * height as usize * channels];
    let column_weights: Vec<(i64, Vec<f32>)> = (0..nw).map(along_s).collect();
    for y in 0..height as usize {
        for (x, (first, w)) in column_weights.iter().enumerate() {
            let out = &mut rows[(y * nw as usize + x) * channels..][..channels];
            for (k, &wk) in w.iter().enumerate() {
                let Some(sx) = wrap_index(first + k as i64, width, swrap) else { continue };
                let at = (y * width as usize + sx as usize) * channels;
                for c in 0..channels {
                    out[c] += wk * texels[at + c];
                }
            }
        }
    }
    let mut out = vec![0.0f32; nw as usize * nh as usize * channels];
    for y in 0..nh {
        let (first, w) = along_t(y);
        for (k, &wk) in w.iter().enumerate() {
            let Some(sy) = wrap_index(first + k as i64, height, twrap) else { continue };
            let src = &rows[sy as usize * nw as usize * channels..][..nw as usize * channels];
            let dst = &mut out[y as usize * nw as usize * channels..][..nw as usize * channels];
            for (d, s) in dst.iter_mut().zip(src) {
                *d += wk * s;
            }
        }
    }
    (nw, nh, out)
}

/// Every level of an image, full size first, down to 1×1.
pub fn mip_levels(image: &ChannelImage, filter: &MipFilter, swrap: Wrap, twrap: Wrap) -> FaceLevels {
    let channels = image.channels;
    let expected = image.width as usize * image.height as usize * channels;
    let mut levels = vec![(image.width, image.height, image.data[..expected].to_vec())];
    while let Some((w, h, texels)) = levels.last()
        && (*w > 1 || *h > 1)
    {
        let next = downsample(*w, *h, channels, texels, filter, swrap, twrap);
        levels.push(next);
    }
    FaceLevels { levels }
}

/// The largest texture edge accepted (bigger images are refused, not truncated).
pub const MAX_EDGE: u32 = 1 << 16;

fn check_size(path: &Path, image: &ChannelImage) -> Result<(), TextureError> {
    if image.width > MAX_EDGE || image.height > MAX_EDGE {
        return Err(TextureError::Read { path: path.to_path_buf(), message: format!("{}x{} is larger than {MAX_EDGE} texels on a side", image.width, image.height) });
    }
    Ok(())
}

fn read_input(path: &Path) -> Result<ChannelImage, TextureError> {
    let image = read_image_channels(path).map_err(|e| TextureError::Read { path: path.to_path_buf(), message: e.to_string() })?;
    check_size(path, &image)?;
    Ok(image)
}

/// Makes a texture file from images on disk.
pub fn make_texture_file(inputs: &[PathBuf], output: &Path, kind: &MakeKind, filter: &MipFilter) -> Result<(), TextureError> {
    let (map_kind, swrap, twrap, fov) = spec_of(kind);
    let wanted = if map_kind == MapKind::CubeFace { 6 } else { 1 };
    if inputs.len() != wanted {
        return Err(TextureError::Read { path: output.to_path_buf(), message: format!("{} inputs where {wanted} are needed", inputs.len()) });
    }
    let images = inputs.iter().map(|p| read_input(p)).collect::<Result<Vec<_>, _>>()?;
    if let Some((_, bad)) = images.iter().zip(inputs).find(|(i, _)| (i.width, i.height, i.channels) != (images[0].width, images[0].height, images[0].channels)) {
        return Err(TextureError::Read { path: bad.clone(), message: "the cube faces differ in size or channels".into() });
    }
    write_images(&images, output, (map_kind, swrap, twrap, fov), filter)
}

/// Makes a texture file from images already read: one, or six cube faces of one size (the
/// faces of another tool's cube map, [`super::pixar::cube_faces`]).
pub fn make_texture_from_images(images: &[ChannelImage], output: &Path, kind: &MakeKind, filter: &MipFilter) -> Result<(), TextureError> {
    let wanted = if matches!(kind, MakeKind::CubeFace { .. }) { 6 } else { 1 };
    if images.len() != wanted {
        return Err(TextureError::Read { path: output.to_path_buf(), message: format!("{} images where {wanted} are needed", images.len()) });
    }
    for image in images {
        check_size(output, image)?;
    }
    write_images(images, output, spec_of(kind), filter)
}

/// The map kind, wraps and field of view `kind` makes.
fn spec_of(kind: &MakeKind) -> (MapKind, Wrap, Wrap, f32) {
    match *kind {
        MakeKind::Texture { swrap, twrap } => (MapKind::Texture, swrap, twrap, 90.0),
        // Longitude wraps around; latitude stops at the poles.
        MakeKind::LatLong => (MapKind::LatLong, Wrap::Periodic, Wrap::Clamp, 90.0),
        MakeKind::CubeFace { fov } => (MapKind::CubeFace, Wrap::Clamp, Wrap::Clamp, if fov.is_finite() && fov > 0.0 && fov < 180.0 { fov } else { 90.0 }),
    }
}

/// Builds each image's levels and writes them.
fn write_images(images: &[ChannelImage], output: &Path, (map_kind, swrap, twrap, fov): (MapKind, Wrap, Wrap, f32), filter: &MipFilter) -> Result<(), TextureError> {
    let Some(first) = images.first() else { return Err(TextureError::Read { path: output.to_path_buf(), message: "no images".into() }) };
    let faces: Vec<FaceLevels> = images.iter().map(|i| mip_levels(i, filter, swrap, twrap)).collect();
    let spec = WriteSpec { kind: map_kind, swrap, twrap, fov, channels: first.channels, depth: first.depth };
    write_texture(output, &spec, &faces)
}

/// Makes a `size`×`size` texture from a 2-D bake file ([`super::bake`]), as `teqser -bake=N`.
pub fn make_baked_texture(input: &Path, size: u32, output: &Path, swrap: Wrap, twrap: Wrap, filter: &MipFilter) -> Result<(), TextureError> {
    if size == 0 || size > MAX_EDGE {
        return Err(TextureError::Read { path: input.to_path_buf(), message: format!("a baked texture of {size} texels a side (1 to {MAX_EDGE})") });
    }
    let image = super::bake::bake_to_image(&super::bake::Bake2d::read(input)?, size);
    let spec = WriteSpec { kind: MapKind::Texture, swrap, twrap, fov: 90.0, channels: image.channels, depth: image.depth };
    write_texture(output, &spec, &[mip_levels(&image, filter, swrap, twrap)])
}

/// Runs a frame's texture-making jobs: inputs are looked for where the frame's files are
/// (`places`, then the texture searchpath `dirs`), outputs go where the frame writes. Returns
/// located messages for the jobs that failed (the frame goes on; lookups of a map that was not
/// made give their fill value).
pub fn run_make_textures(jobs: &[MakeTextureJob], places: &dyn crate::shadow::FilePlaces, dirs: &[PathBuf]) -> Vec<String> {
    let mut messages = Vec::new();
    for job in jobs {
        let mut inputs = Vec::new();
        for name in &job.inputs {
            match super::locate(name, places, dirs) {
                Some(p) => inputs.push(p),
                None => {
                    messages.push(format!("{}: warning: {}: input \"{name}\" not found", job.loc, job.request_name()));
                    break;
                }
            }
        }
        if inputs.len() != job.inputs.len() {
            continue;
        }
        let output = places.written(Path::new(&job.output));
        match make_texture_file(&inputs, &output, &job.kind, &job.filter) {
            Ok(()) => tracing::info!(output = %output.display(), "{}", job.request_name()),
            Err(e) => messages.push(format!("{}: warning: {}: {e}", job.loc, job.request_name())),
        }
    }
    messages
}

impl MakeTextureJob {
    /// The RIB request's name.
    pub fn request_name(&self) -> &'static str {
        match self.kind {
            MakeKind::Texture { .. } => "MakeTexture",
            MakeKind::LatLong => "MakeLatLongEnvironment",
            MakeKind::CubeFace { .. } => "MakeCubeFaceEnvironment",
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn levels_halve_down_to_one_texel_and_a_box_keeps_the_mean() {
        let image = ChannelImage { width: 5, height: 3, channels: 1, depth: crate::image_read::SampleDepth::F32, data: (0..15).map(|i| i as f32).collect() };
        let levels = mip_levels(&image, &MipFilter::default(), Wrap::Clamp, Wrap::Clamp);
        let sizes: Vec<(u32, u32)> = levels.levels.iter().map(|(w, h, _)| (*w, *h)).collect();
        assert_eq!(sizes, [(5, 3), (3, 2), (2, 1), (1, 1)]);
        let top = &levels.levels[3].2;
        assert!((top[0] - 7.0).abs() < 1.0, "{top:?}");
    }

    #[test]
    fn weights_sum_to_one_for_both_filters() {
        for gaussian in [false, true] {
            for width in [1.0, 2.0, 3.5] {
                let (_, w) = weights(3, 16, 8, width, gaussian);
                assert!((w.iter().sum::<f32>() - 1.0).abs() < 1e-5);
            }
        }
    }
}
