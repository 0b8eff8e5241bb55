//! Shadow maps (RISpec 3.2 §8.2): a depth image rendered from a light (`Display "zfile"` or
//! `"shadow"`, mode `z`), made into a map by `MakeShadow`, and looked up by the `shadowspot` and
//! `shadowdistant` lights with percentage-closer filtering.
//!
//! - **File format.** Depth files and shadow maps are both OpenEXR images with one float `Z`
//!   channel and OpenEXR's standard `worldToCamera` and `worldToNDC` attributes, so other tools
//!   read them. `MakeShadow` checks its input is such a file and writes the map. TIFF maps other
//!   tools made (float directories with Pixar matrix tags, [`crate::texture::pixar`]) are read
//!   too.
//! - **Many views.** A file of many views answers each point from one view
//!   ([`ShadowMap::view_for`]: the deepest holding the point, as Aqsis chooses).
//! - **Lookup.** A shading point (render camera space) goes to the map's camera space for its
//!   depth and to the map's NDC for its texel. The filter box is `blur` (a fraction of the map)
//!   plus `width` texels wide (an RSL `shadow()` call's box spreads as PRMan's Gaussian over the
//!   shaded area: [`gaussian_matched_box`]); `samples` points on a fixed stratified pattern inside it each
//!   compare the point's depth minus `bias` with their texel's depth. The result is the share
//!   in shadow. The pattern is fixed, not random, so every bucket, thread and worker gives a
//!   point the same answer. Points outside the map or behind its camera are lit.
//! - **Cost on demand.** Only lights that found their map carry a lookup; a scene without
//!   shadowed lights shades exactly as before.

use crate::camera::{Camera, ProjectionKind};
use crate::rib::SourceLoc;
use glam::{Mat4, Vec3, Vec4};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Where a depth image was seen from: OpenEXR's `worldToCamera` and `worldToNDC`.
///
/// NDC here is the written image's: (0, 0) its top-left corner and (1, 1) its bottom-right (a
/// crop window's image covers only its part of the frame).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct DepthCamera {
    /// World space → the depth camera's space (z: depth).
    pub world_to_camera: Mat4,
    /// World space → NDC of the written image (homogeneous: divide x and y by w).
    pub world_to_ndc: Mat4,
}

impl DepthCamera {
    /// The depth camera of a frame whose camera is `camera` and whose world-to-camera transform
    /// is `world_to_camera`, for the image of its crop window.
    pub fn for_frame(world_to_camera: Mat4, camera: &Camera) -> DepthCamera {
        let [l, r, b, t] = camera.screen;
        // Camera space → screen-window fractions (0..1 left to right, top to bottom).
        let camera_to_window = match camera.projection {
            ProjectionKind::Perspective { fov } => {
                let f = 1.0 / (fov.to_radians() * 0.5).tan();
                // x' = (x f / z - l) / (r - l), y' = (t - y f / z) / (t - b), w = z.
                Mat4::from_cols(Vec4::new(f / (r - l), 0.0, 0.0, 0.0), Vec4::new(0.0, -f / (t - b), 0.0, 0.0), Vec4::new(-l / (r - l), t / (t - b), 1.0, 1.0), Vec4::ZERO)
            }
            ProjectionKind::Orthographic => Mat4::from_cols(
                Vec4::new(1.0 / (r - l), 0.0, 0.0, 0.0),
                Vec4::new(0.0, -1.0 / (t - b), 0.0, 0.0),
                Vec4::new(0.0, 0.0, 1.0, 0.0),
                Vec4::new(-l / (r - l), t / (t - b), 0.0, 1.0),
            ),
        };
        // Frame fractions → fractions of the crop window's image.
        let [x0, x1, y0, y1] = camera.crop;
        let (xres, yres) = (camera.xres.max(1) as f32, camera.yres.max(1) as f32);
        let (w, h) = ((x1.saturating_sub(x0)).max(1) as f32, (y1.saturating_sub(y0)).max(1) as f32);
        let window_to_image = Mat4::from_cols(
            Vec4::new(xres / w, 0.0, 0.0, 0.0),
            Vec4::new(0.0, yres / h, 0.0, 0.0),
            Vec4::new(0.0, 0.0, 1.0, 0.0),
            Vec4::new(-(x0 as f32) / w, -(y0 as f32) / h, 0.0, 1.0),
        );
        // Its offset column multiplies w, so it lands after the perspective divide as it should.
        let camera_to_ndc = window_to_image * camera_to_window;
        DepthCamera { world_to_camera, world_to_ndc: camera_to_ndc * world_to_camera }
    }
}

/// Failures reading or writing depth files and shadow maps. Each names the file.
#[derive(Debug, thiserror::Error)]
pub enum ShadowError {
    /// The file could not be read or is not an OpenEXR image.
    #[error("cannot read {path}: {message}")]
    Read {
        /// File.
        path: PathBuf,
        /// Why.
        message: String,
    },
    /// The file is an image but not a depth image with its camera.
    #[error("{path} is not a depth image: {message}")]
    NotDepth {
        /// File.
        path: PathBuf,
        /// What is missing.
        message: String,
    },
    /// Writing failed.
    #[error("cannot write {path}: {message}")]
    Write {
        /// File.
        path: PathBuf,
        /// Why.
        message: String,
    },
}

/// A shadow map: depths seen from a light, with the camera they were seen from.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ShadowMap {
    /// Width in texels.
    pub width: u32,
    /// Height in texels.
    pub height: u32,
    /// Where the depths were seen from.
    pub camera: DepthCamera,
    /// Depth per texel, row-major from the top-left; infinite where nothing was seen.
    pub depth: Vec<f32>,
    /// The other views of a file of many ([`ShadowMap::load`]), in the file's order, each with
    /// none of its own; empty for a map of one view.
    #[serde(default)]
    pub more_views: Vec<ShadowMap>,
}

/// The `Z` channel name OpenEXR uses for depth.
const DEPTH_CHANNEL: &str = "Z";

impl ShadowMap {
    /// Writes the map (or depth file) as a float OpenEXR image with its camera attributes.
    pub fn write(&self, path: &Path) -> Result<(), ShadowError> {
        write_depth_exr(path, self.width, self.height, &self.depth, &self.camera).map_err(|message| ShadowError::Write { path: path.to_path_buf(), message })
    }

    /// Reads a depth file or shadow map written by [`ShadowMap::write`] (or any OpenEXR image
    /// with a `Z` channel and `worldToCamera`/`worldToNDC` attributes). Of a file of many views
    /// ([`ShadowMap::read_views`]) this is the first.
    /// A TIFF shadow map another tool made (its Pixar matrix tags) is read too.
    pub fn read(path: &Path) -> Result<ShadowMap, ShadowError> {
        match crate::image_read::read_exr_layer(path) {
            Ok(layer) => ShadowMap::from_layer(&layer, path),
            Err(_) if is_tiff(path) => read_tiff_views(path, true).map(|mut views| views.swap_remove(0)),
            Err(e) => Err(ShadowError::Read { path: path.to_path_buf(), message: e.to_string() }),
        }
    }

    /// Reads every view of a map file into one map: the first view, the others in
    /// [`ShadowMap::more_views`]. What lookups load.
    pub fn load(path: &Path) -> Result<ShadowMap, ShadowError> {
        let mut views = ShadowMap::read_views(path)?.into_iter();
        let mut first = views.next().ok_or_else(|| ShadowError::NotDepth { path: path.to_path_buf(), message: "it has no views".into() })?;
        first.more_views = views.collect();
        Ok(first)
    }

    /// Reads every view of a map file: one for a plain map, one more for each frame a
    /// `Display "shadow" "z" "float append" [1]` added (each view an OpenEXR part with its own
    /// camera).
    pub fn read_views(path: &Path) -> Result<Vec<ShadowMap>, ShadowError> {
        use exr::prelude::{ReadChannels, ReadLayers, read};
        let image = read().no_deep_data().largest_resolution_level().all_channels().all_layers().all_attributes().from_file(path);
        match image {
            Ok(image) => image.layer_data.iter().map(|layer| ShadowMap::from_layer(layer, path)).collect(),
            Err(_) if is_tiff(path) => read_tiff_views(path, false),
            Err(e) => Err(ShadowError::Read { path: path.to_path_buf(), message: e.to_string() }),
        }
    }

    /// The map one OpenEXR layer (part) holds.
    fn from_layer(layer: &crate::image_read::ExrLayer, path: &Path) -> Result<ShadowMap, ShadowError> {
        let not_depth = |message: &str| ShadowError::NotDepth { path: path.to_path_buf(), message: message.to_string() };
        let attributes = &layer.attributes;
        let (Some(world_to_camera), Some(world_to_ndc)) = (attributes.world_to_camera, attributes.world_to_normalized_device) else {
            return Err(not_depth("it has no worldToCamera and worldToNDC attributes (render it with Display \"zfile\" or \"shadow\")"));
        };
        let channels = &layer.channel_data.list;
        let channel = channels
            .iter()
            .find(|c| c.name.to_string() == DEPTH_CHANNEL)
            .or_else(|| (channels.len() == 1).then(|| &channels[0]))
            .ok_or_else(|| not_depth("it has no Z channel"))?;
        let depth: Vec<f32> = channel.sample_data.values_as_f32().collect();
        let (width, height) = (layer.size.0, layer.size.1);
        if depth.len() != width * height || width == 0 || height == 0 {
            return Err(not_depth("its Z channel does not cover the image"));
        }
        let camera = DepthCamera { world_to_camera: Mat4::from_cols_array(&world_to_camera), world_to_ndc: Mat4::from_cols_array(&world_to_ndc) };
        if !camera.world_to_camera.is_finite() || !camera.world_to_ndc.is_finite() {
            return Err(not_depth("its camera matrices are not finite"));
        }
        let size = |v: usize| u32::try_from(v).map_err(|_| not_depth("it is too large"));
        Ok(ShadowMap { width: size(width)?, height: size(height)?, camera, depth, more_views: Vec::new() })
    }

    /// Depth of texel `(x, y)`, clamped to the map.
    #[inline]
    fn texel(&self, x: i64, y: i64) -> f32 {
        let x = x.clamp(0, i64::from(self.width) - 1) as usize;
        let y = y.clamp(0, i64::from(self.height) - 1) as usize;
        self.depth[y * self.width as usize + x]
    }

    /// The share (0..1) of the filter box around `p` (render camera space) that is in shadow:
    /// the lookup's blur (a share of the map) plus its width in texels.
    /// Of a map of many views, the view [`ShadowMap::view_for`] chooses answers.
    pub fn occlusion(&self, lookup: &ShadowLookup, p: Vec3) -> f32 {
        if !self.more_views.is_empty() {
            let (view, placed) = self.view_for(lookup, p);
            return view.occlusion_of_view(&placed, p);
        }
        self.occlusion_of_view(lookup, p)
    }

    /// [`ShadowMap::occlusion`] of this view alone.
    fn occlusion_of_view(&self, lookup: &ShadowLookup, p: Vec3) -> f32 {
        let (w, ht) = (self.width as f32, self.height as f32);
        self.occlusion_over(lookup, p, [lookup.blur * w + lookup.width, lookup.blur * ht + lookup.width])
    }

    /// The view that answers for `p` (render camera space) and the lookup reaching it. A map of
    /// one view: itself and `lookup` as they are. Of many views, as Aqsis's shadow sampler
    /// chooses (the view in which `p` lies deepest along the view's axis: for views around one
    /// light position, the one looking most nearly at `p`), but only among the views whose
    /// frustum holds `p`, so a point another view sees is never lit for lack of a view that
    /// does not; ties go to the earlier view. A point no view holds: the first view (which
    /// answers unshadowed).
    pub fn view_for(&self, lookup: &ShadowLookup, p: Vec3) -> (&ShadowMap, ShadowLookup) {
        if self.more_views.is_empty() {
            return (self, *lookup);
        }
        let mut best: Option<(f32, &ShadowMap, ShadowLookup)> = None;
        for view in std::iter::once(self).chain(&self.more_views) {
            let placed =
                ShadowLookup { to_map_camera: view.camera.world_to_camera * lookup.camera_to_world, to_map_ndc: view.camera.world_to_ndc * lookup.camera_to_world, ..*lookup };
            if let Some((depth, _)) = view.project(&placed, p)
                && best.as_ref().is_none_or(|(deepest, _, _)| depth > *deepest)
            {
                best = Some((depth, view, placed));
            }
        }
        best.map_or((self, *lookup), |(_, view, placed)| (view, placed))
    }

    /// `p`'s depth in the map's camera and its NDC (u, v), when it lies in the map's frustum
    /// (in front of its camera, inside the image).
    #[inline]
    fn project(&self, lookup: &ShadowLookup, p: Vec3) -> Option<(f32, [f32; 2])> {
        let depth = lookup.to_map_camera.transform_point3(p).z;
        let h = lookup.to_map_ndc * p.extend(1.0);
        // Behind the map's camera (perspective w ≤ 0) or not a number: nothing to compare with.
        if !(h.w > 0.0) || !depth.is_finite() {
            return None;
        }
        let (u, v) = (h.x / h.w, h.y / h.w);
        ((0.0..=1.0).contains(&u) && (0.0..=1.0).contains(&v)).then_some((depth, [u, v]))
    }

    /// The extent in texels (x, y) of the parallelogram `p`, `p + dp[0]`, `p + dp[1]` (render
    /// camera space) in this map; zero where it cannot be projected.
    pub fn footprint_texels(&self, lookup: &ShadowLookup, p: Vec3, dp: [Vec3; 2]) -> [f32; 2] {
        let project = |q: Vec3| {
            let h = lookup.to_map_ndc * q.extend(1.0);
            (h.w > 0.0).then(|| [h.x / h.w * self.width as f32, h.y / h.w * self.height as f32])
        };
        let (Some(c), Some(a), Some(b)) = (project(p), project(p + dp[0]), project(p + dp[1])) else { return [0.0; 2] };
        let extent = |k: usize| (a[k] - c[k]).abs() + (b[k] - c[k]).abs();
        let e = [extent(0), extent(1)];
        if e.iter().all(|x| x.is_finite()) { e } else { [0.0; 2] }
    }

    /// The share (0..1) of a filter box `box_texels` wide around `p` that is in shadow.
    /// This view alone (see [`ShadowMap::view_for`] for a map of many).
    pub fn occlusion_over(&self, lookup: &ShadowLookup, p: Vec3, box_texels: [f32; 2]) -> f32 {
        let Some((depth, [u, v])) = self.project(lookup, p) else { return 0.0 };
        let (w, ht) = (self.width as f32, self.height as f32);
        let [box_u, box_v] = box_texels;
        let side = lookup.samples_per_side.max(1);
        let compared = depth - lookup.bias;
        // Samples further apart than a texel would skip texels and band as the point moves:
        // there each sample is a bilinear percentage-closer test of its four texels instead.
        if box_u > side as f32 || box_v > side as f32 {
            return self.occlusion_bilinear(compared, [u * w, v * ht], [box_u, box_v], side);
        }
        let mut shadowed = 0u32;
        for j in 0..side {
            let fv = (j as f32 + 0.5) / side as f32 - 0.5;
            let y = (v * ht + fv * box_v).floor() as i64;
            for i in 0..side {
                let fu = (i as f32 + 0.5) / side as f32 - 0.5;
                let x = (u * w + fu * box_u).floor() as i64;
                if compared > self.texel(x, y) {
                    shadowed += 1;
                }
            }
        }
        shadowed as f32 / (side * side) as f32
    }

    /// [`Self::occlusion_over`] with each of the `side`² samples weighing its four nearest
    /// texels' tests bilinearly: smooth in the point's position however wide the box.
    fn occlusion_bilinear(&self, compared: f32, centre: [f32; 2], box_texels: [f32; 2], side: u32) -> f32 {
        let mut shadowed = 0.0f32;
        let test = |x: i64, y: i64| if compared > self.texel(x, y) { 1.0f32 } else { 0.0 };
        for j in 0..side {
            let fv = (j as f32 + 0.5) / side as f32 - 0.5;
            // Texel centres sit at +0.5: weigh the four around the sample point.
            let y = centre[1] + fv * box_texels[1] - 0.5;
            let (y0, ty) = (y.floor(), y - y.floor());
            for i in 0..side {
                let fu = (i as f32 + 0.5) / side as f32 - 0.5;
                let x = centre[0] + fu * box_texels[0] - 0.5;
                let (x0, tx) = (x.floor(), x - x.floor());
                let (xi, yi) = (x0 as i64, y0 as i64);
                let top = test(xi, yi) * (1.0 - tx) + test(xi + 1, yi) * tx;
                let bottom = test(xi, yi + 1) * (1.0 - tx) + test(xi + 1, yi + 1) * tx;
                shadowed += top * (1.0 - ty) + bottom * ty;
            }
        }
        shadowed / (side * side) as f32
    }
}

/// The file starts as a TIFF does (`II*\0` or `MM\0*`, or BigTIFF's 43).
fn is_tiff(path: &Path) -> bool {
    let mut head = [0u8; 4];
    std::fs::File::open(path).and_then(|mut f| std::io::Read::read_exact(&mut f, &mut head)).is_ok() && matches!(head, [b'I', b'I', 42 | 43, 0] | [b'M', b'M', 0, 42 | 43])
}

/// The views of a TIFF shadow map another tool made (PRMan's, Aqsis's `MakeShadow` or display):
/// each directory one float depth image with its Pixar `MatrixWorldToCamera` and
/// `MatrixWorldToScreen` tags ([`crate::texture::pixar`] has their layout). `first_only`: stop
/// after the first.
fn read_tiff_views(path: &Path, first_only: bool) -> Result<Vec<ShadowMap>, ShadowError> {
    use crate::texture::pixar;
    use tiff::decoder::{Decoder, DecodingResult};
    let read_err = |message: String| ShadowError::Read { path: path.to_path_buf(), message };
    let not_depth = |k: usize, message: String| ShadowError::NotDepth { path: path.to_path_buf(), message: format!("directory {k}: {message}") };
    let file = std::fs::File::open(path).map_err(|e| read_err(e.to_string()))?;
    let mut decoder = Decoder::new(std::io::BufReader::new(file)).map_err(|e| read_err(e.to_string()))?;
    // The screen window [-1, 1]² (y up) → NDC (0, 0) top-left; applied before the divide by w.
    let screen_to_ndc = Mat4::from_cols(Vec4::new(0.5, 0.0, 0.0, 0.0), Vec4::new(0.0, -0.5, 0.0, 0.0), Vec4::new(0.0, 0.0, 1.0, 0.0), Vec4::new(0.5, 0.5, 0.0, 1.0));
    let mut views = Vec::new();
    loop {
        let k = views.len();
        match pixar::ascii(&mut decoder, pixar::TEXTURE_FORMAT) {
            Ok(None) => {}
            Ok(Some(format)) if format == "Shadow" || format == "Occlusion" => {}
            Ok(Some(other)) => return Err(not_depth(k, format!("its Pixar texture format is \"{other}\", not \"Shadow\""))),
            Err(held) => return Err(not_depth(k, format!("its Pixar texture format is not text: {held}"))),
        }
        let mut matrix = |tag: u16, name: &str| match pixar::float_values(&mut decoder, tag, 16) {
            Ok(Some(v)) => Ok(Mat4::from_cols_slice(&v)),
            Ok(None) => Err(not_depth(k, format!("it has no {name} tag ({tag}); render it as a shadow map"))),
            Err(held) => Err(not_depth(k, format!("its {name} (tag {tag}) is not 16 finite numbers: {held}"))),
        };
        let world_to_camera = matrix(pixar::WORLD_TO_CAMERA, "MatrixWorldToCamera")?;
        let world_to_screen = matrix(pixar::WORLD_TO_SCREEN, "MatrixWorldToScreen")?;
        let (width, height) = decoder.dimensions().map_err(|e| read_err(e.to_string()))?;
        let depth = match decoder.read_image() {
            Ok(DecodingResult::F32(v)) => v,
            Ok(_) => return Err(not_depth(k, "its samples are not 32-bit floats".into())),
            Err(e) => return Err(read_err(format!("directory {k}: {e}"))),
        };
        if width == 0 || height == 0 || depth.len() != width as usize * height as usize {
            return Err(not_depth(k, "it is not one depth channel covering the image".into()));
        }
        let camera = DepthCamera { world_to_camera, world_to_ndc: screen_to_ndc * world_to_screen };
        views.push(ShadowMap { width, height, camera, depth, more_views: Vec::new() });
        if first_only || !decoder.more_images() {
            break;
        }
        decoder.next_image().map_err(|e| read_err(e.to_string()))?;
    }
    Ok(views)
}

/// Writes depths as a float OpenEXR image with one `Z` channel and the camera attributes.
pub(crate) fn write_depth_exr(path: &Path, width: u32, height: u32, depth: &[f32], camera: &DepthCamera) -> Result<(), String> {
    write_depth_views(path, &[DepthView { width, height, depth, camera }])
}

/// One view of a depth file, borrowed for writing.
#[derive(Clone, Copy)]
pub(crate) struct DepthView<'a> {
    /// Width in texels.
    pub width: u32,
    /// Height in texels.
    pub height: u32,
    /// Depth per texel, row-major from the top-left.
    pub depth: &'a [f32],
    /// Where the depths were seen from.
    pub camera: &'a DepthCamera,
}

impl<'a> DepthView<'a> {
    /// The view `map` holds.
    pub fn of(map: &'a ShadowMap) -> DepthView<'a> {
        DepthView { width: map.width, height: map.height, depth: &map.depth, camera: &map.camera }
    }
}

/// Writes views as float OpenEXR: one image as before for one view, else one part per view
/// (named `view0`, `view1`, … in order, as OpenEXR requires names of a file's parts).
pub(crate) fn write_depth_views(path: &Path, views: &[DepthView]) -> Result<(), String> {
    use exr::prelude::{AnyChannel, AnyChannels, Encoding, FlatSamples, Image, ImageAttributes, IntegerBounds, Layer, LayerAttributes, SmallVec, WritableImage};
    let mut layers = SmallVec::<[Layer<AnyChannels<FlatSamples>>; 2]>::new();
    let (mut widest, mut tallest) = (0usize, 0usize);
    for (k, view) in views.iter().enumerate() {
        let (width, height) = (view.width as usize, view.height as usize);
        if view.depth.len() != width * height {
            return Err(format!("{} depths for a {width}x{height} image", view.depth.len()));
        }
        let mut channels: SmallVec<[AnyChannel<FlatSamples>; 4]> = SmallVec::new();
        channels.push(AnyChannel::new(DEPTH_CHANNEL, FlatSamples::F32(view.depth.to_vec())));
        let attributes = LayerAttributes {
            layer_name: (views.len() > 1).then(|| format!("view{k}").as_str().into()),
            // Imath's row-vector matrices laid out row by row are glam's column-vector ones
            // laid out column by column: the same sixteen numbers.
            world_to_camera: Some(view.camera.world_to_camera.to_cols_array()),
            world_to_normalized_device: Some(view.camera.world_to_ndc.to_cols_array()),
            ..LayerAttributes::default()
        };
        let encoding = Encoding { line_order: exr::prelude::LineOrder::Increasing, ..Encoding::FAST_LOSSLESS };
        layers.push(Layer::new((width, height), attributes, encoding, AnyChannels::sort(channels)));
        (widest, tallest) = (widest.max(width), tallest.max(height));
    }
    match layers.len() {
        0 => Err("no views to write".into()),
        1 => Image::from_layer(layers.remove(0)).write().to_file(path).map_err(|e| e.to_string()),
        _ => Image::from_layers(ImageAttributes::new(IntegerBounds::from_dimensions((widest, tallest))), layers).write().to_file(path).map_err(|e| e.to_string()),
    }
}

/// A light's `shadow()` call: its parameters as the scene gave them, and once the frame's maps
/// are found, which map and how to reach it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LightShadow {
    /// `shadowname` as written in the scene.
    pub name: String,
    /// Where the light was declared, for messages.
    pub origin: String,
    /// `blur`: extra filter width, as a fraction of the map.
    pub blur: f32,
    /// `samples`: comparisons per lookup (rounded to a square).
    pub samples: f32,
    /// `width`: filter width in texels.
    pub width: f32,
    /// `bias`, if the light gives one (else `Option "shadow" "bias"`).
    pub bias: Option<f32>,
    /// Render camera space → world space (the frame's).
    pub camera_to_world: Mat4,
    /// The lookup, once the map is found ([`resolve_shadow_maps`]).
    pub lookup: Option<ShadowLookup>,
}

/// A resolved shadow lookup.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ShadowLookup {
    /// Index into the frame's shadow maps.
    pub map: u32,
    /// Render camera space → the map camera's space.
    pub to_map_camera: Mat4,
    /// Render camera space → the map's NDC.
    pub to_map_ndc: Mat4,
    /// Blur (fraction of the map).
    pub blur: f32,
    /// Width (texels).
    pub width: f32,
    /// Comparison points per side of the filter box.
    pub samples_per_side: u32,
    /// Depth bias.
    pub bias: f32,
    /// Render camera space → world space: places the other views of a map of many
    /// ([`ShadowMap::view_for`]).
    #[serde(default)]
    pub camera_to_world: Mat4,
}

/// Widest shadow filter box accepted, in texels (a wider one costs no more samples, but its
/// reads stray over the whole map).
pub const MAX_FILTER_TEXELS: f32 = 4096.0;

/// The width (texels) of the box whose spread equals the Gaussian filter PRMan and Aqsis give
/// `shadow()`: a footprint `footprint` texels wide (the shaded area's extent times `width`)
/// and a `blur` of `blur` texels. Aqsis's elliptical Gaussian has, per axis, variance
/// `k·footprint² + (blur/2)² + k` texels² with `k = 1.3/2π` (a prefilter over the footprint, the
/// blur as an added Gaussian of half its width, and a reconstruction filter of its own); a box
/// of width `b` has variance `b²/12`. So a `width` of 60 filters about 1.6 times wider than a
/// box of the footprint scaled by 60 would, and even a sharp lookup spans 1.6 texels, as the
/// suite's shadowpos_60 and shadowpos_1 images show.
pub fn gaussian_matched_box(footprint: f32, blur: f32) -> f32 {
    const K: f32 = 1.3 / (2.0 * std::f32::consts::PI);
    let variance = K * footprint * footprint + 0.25 * blur * blur + K;
    let b = (12.0 * variance).sqrt();
    if b.is_finite() { b.min(MAX_FILTER_TEXELS) } else { MAX_FILTER_TEXELS }
}

/// The options of one RSL `shadow()` call.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ShadowOptions {
    /// `"blur"`: added filter width, a share of the map.
    pub blur: f32,
    /// `"samples"`: comparisons in the filter box.
    pub samples: f32,
    /// `"bias"`, when given (else the light's or the frame's).
    pub bias: Option<f32>,
    /// `"swidth"`, `"twidth"` (or `"width"`): multipliers of the shaded area's extent in the map.
    pub width: [f32; 2],
}

/// A `MakeShadow picture texture` to run before a frame renders.
#[derive(Clone, Debug, PartialEq)]
pub struct MakeShadowJob {
    /// The depth file (`Display "zfile"`), as named in the scene.
    pub picture: PathBuf,
    /// The shadow map to write, as named in the scene.
    pub texture: PathBuf,
    /// Where the request is.
    pub loc: SourceLoc,
}

/// Where a frame's files are: what the scene writes, and where it may find what it reads.
pub trait FilePlaces {
    /// Where a file the scene writes (a Display, a MakeShadow target) named `name` goes.
    fn written(&self, name: &Path) -> PathBuf;
    /// Where to look, in order, for a map the scene names `name`.
    fn candidates(&self, name: &str) -> Vec<PathBuf>;
    /// The folders names are read from, in order (what texture names are looked for in, each
    /// texture searchpath entry relative to each).
    fn read_dirs(&self) -> Vec<PathBuf>;
}

/// Files of a render on this machine: written where the scene names them (relative to the
/// working directory, as Display files are), maps read from there or else from the scene's
/// folder.
#[derive(Clone, Debug, Default)]
pub struct LocalPlaces {
    /// The scene file's folder.
    pub scene_dir: PathBuf,
}

impl FilePlaces for LocalPlaces {
    fn written(&self, name: &Path) -> PathBuf {
        name.to_path_buf()
    }
    fn candidates(&self, name: &str) -> Vec<PathBuf> {
        let mut v = vec![PathBuf::from(name)];
        let beside_scene = self.scene_dir.join(name);
        if beside_scene != v[0] {
            v.push(beside_scene);
        }
        v
    }
    fn read_dirs(&self) -> Vec<PathBuf> {
        // The working directory (an empty path joins to the name itself), then the scene's.
        let mut v = vec![PathBuf::new()];
        if !self.scene_dir.as_os_str().is_empty() {
            v.push(self.scene_dir.clone());
        }
        v
    }
}

/// Files of a render kept in one folder (a farm job's output folder, a test's temporary one):
/// what the scene writes goes there by file name, as its Displays do; maps are looked up there
/// first, then in the scene's folder, for names that stay inside it.
#[derive(Clone, Debug)]
pub struct FolderPlaces {
    /// Where written files go.
    pub out_dir: PathBuf,
    /// The scene's folder.
    pub scene_dir: PathBuf,
}

impl FilePlaces for FolderPlaces {
    fn written(&self, name: &Path) -> PathBuf {
        self.out_dir.join(name.file_name().unwrap_or(name.as_os_str()))
    }
    fn candidates(&self, name: &str) -> Vec<PathBuf> {
        let path = Path::new(name);
        let mut v = vec![self.written(path)];
        let stays_inside = path.components().all(|c| matches!(c, std::path::Component::Normal(_) | std::path::Component::CurDir));
        if stays_inside {
            v.push(self.scene_dir.join(path));
        }
        v
    }
    fn read_dirs(&self) -> Vec<PathBuf> {
        vec![self.out_dir.clone(), self.scene_dir.clone()]
    }
}

/// Runs a frame's `MakeShadow` jobs: each reads its depth file and writes the map. A failure is
/// a located message; the other jobs and the frame go on (a light whose map is missing is then
/// unshadowed, with its own message).
pub fn run_make_shadows(jobs: &[MakeShadowJob], places: &dyn FilePlaces) -> Vec<String> {
    let mut messages = Vec::new();
    for job in jobs {
        let source = places.written(&job.picture);
        let target = places.written(&job.texture);
        let made = ShadowMap::read(&source).and_then(|map| map.write(&target));
        match made {
            Ok(()) => tracing::info!(picture = %source.display(), texture = %target.display(), "MakeShadow"),
            Err(e) => messages.push(format!("{}: warning: MakeShadow: {e}", job.loc)),
        }
    }
    messages
}

/// Finds the shadow maps a frame's lights name, loads each once into `maps` (the file each came
/// from into `files`, at the same index) and gives each light its lookup. A map that cannot be
/// found or read leaves its light unshadowed, with a message naming the light and the file.
/// Returns the messages.
pub fn resolve_shadow_maps(lights: &mut [crate::shade::Light], maps: &mut Vec<ShadowMap>, files: &mut Vec<PathBuf>, default_bias: f32, places: &dyn FilePlaces) -> Vec<String> {
    let mut messages = Vec::new();
    let mut loaded: Vec<(PathBuf, u32)> = Vec::new();
    for light in lights.iter_mut() {
        let Some(shadow) = light.shadow.as_mut() else { continue };
        shadow.lookup = None;
        if shadow.name.is_empty() {
            continue;
        }
        let candidates = places.candidates(&shadow.name);
        let Some(path) = candidates.iter().find(|p| p.is_file()) else {
            let tried: Vec<String> = candidates.iter().map(|p| p.display().to_string()).collect();
            messages.push(format!("{}: warning: shadow map \"{}\" not found (looked for {}); the light is unshadowed", shadow.origin, shadow.name, tried.join(", ")));
            continue;
        };
        let index = match loaded.iter().find(|(p, _)| p == path) {
            Some(&(_, index)) => index,
            None => match ShadowMap::load(path) {
                Ok(map) => {
                    let index = maps.len() as u32;
                    maps.push(map);
                    files.push(path.clone());
                    loaded.push((path.clone(), index));
                    index
                }
                Err(e) => {
                    messages.push(format!("{}: warning: {e}; the light is unshadowed", shadow.origin));
                    continue;
                }
            },
        };
        let camera = &maps[index as usize].camera;
        let samples = if shadow.samples.is_finite() { shadow.samples.clamp(1.0, 1024.0) } else { 16.0 };
        shadow.lookup = Some(ShadowLookup {
            map: index,
            to_map_camera: camera.world_to_camera * shadow.camera_to_world,
            to_map_ndc: camera.world_to_ndc * shadow.camera_to_world,
            blur: shadow.blur.max(0.0),
            width: shadow.width.max(0.0),
            samples_per_side: samples.sqrt().round().max(1.0) as u32,
            bias: shadow.bias.unwrap_or(default_bias),
            camera_to_world: shadow.camera_to_world,
        });
    }
    messages
}

/// Finds the shadow maps compiled shaders name through string parameters whose name holds
/// "shadow" (`shadowname`, `shadowmap`, …): loads each once into `maps` (its file into `files`)
/// and returns the lookup of each name. `camera_to_world` is the frame camera's.
pub fn resolve_program_shadow_maps(
    names: &[String],
    maps: &mut Vec<ShadowMap>,
    files: &mut Vec<PathBuf>,
    camera_to_world: Mat4,
    default_bias: f32,
    places: &dyn FilePlaces,
) -> (Vec<(String, ShadowLookup)>, Vec<String>) {
    let mut out = Vec::new();
    let mut messages = Vec::new();
    for name in names {
        if name.is_empty() || out.iter().any(|(n, _): &(String, ShadowLookup)| n == name) {
            continue;
        }
        let Some(path) = places.candidates(name).into_iter().find(|p| p.is_file()) else {
            messages.push(format!("warning: shadow map \"{name}\" named by a shader was not found; its lookups are unshadowed"));
            continue;
        };
        match ShadowMap::load(&path) {
            Ok(map) => {
                let index = maps.len() as u32;
                let lookup = ShadowLookup {
                    map: index,
                    to_map_camera: map.camera.world_to_camera * camera_to_world,
                    to_map_ndc: map.camera.world_to_ndc * camera_to_world,
                    blur: 0.0,
                    width: 1.0,
                    samples_per_side: 4,
                    bias: default_bias,
                    camera_to_world,
                };
                maps.push(map);
                files.push(path.clone());
                out.push((name.clone(), lookup));
            }
            Err(e) => messages.push(format!("warning: {e}; its lookups are unshadowed")),
        }
    }
    (out, messages)
}

/// File lookups for compiled shaders: shadow maps by name, and the frame's textures.
pub struct MapLookups<'a> {
    /// The frame's maps.
    pub maps: &'a [ShadowMap],
    /// Each name's lookup.
    pub names: &'a [(String, ShadowLookup)],
    /// `Option "shadow" "bias"`.
    pub bias: f32,
    /// Textures and environments.
    pub textures: crate::texture::Textures<'a>,
    /// Occlusion maps, read on first use.
    pub occlusion: &'a crate::occlusion::OcclusionMaps,
    /// Render camera space → world space (placing occlusion maps).
    pub camera_to_world: Mat4,
    /// The clouds `texture3d` reads (and, unless `baked` says otherwise, what is baked).
    pub point_clouds: &'a crate::pointcloud::PointClouds,
    /// Where `bake3d` and `bake` put their points: the frame's [`Self::point_clouds`], or the
    /// bucket's own sink on a farm worker ([`crate::render::BucketRenderer::collect_bakes`]).
    pub baked: &'a crate::pointcloud::PointClouds,
}

impl crate::shading::exec::Lookups for MapLookups<'_> {
    fn shadow(&self, name: &str, p: Vec3, dp: [Vec3; 2], options: &ShadowOptions) -> Option<f32> {
        let (_, base) = self.names.iter().find(|(n, _)| n == name)?;
        let map = self.maps.get(base.map as usize)?;
        let samples = if options.samples.is_finite() { options.samples.clamp(1.0, 1024.0) } else { 16.0 };
        let blur = if options.blur.is_finite() { options.blur.max(0.0) } else { 0.0 };
        let lookup = ShadowLookup { blur, samples_per_side: samples.sqrt().round().max(1.0) as u32, bias: options.bias.unwrap_or(self.bias), ..*base };
        let (map, lookup) = map.view_for(&lookup, p);
        let area = map.footprint_texels(&lookup, p, dp);
        let width = |k: usize| if options.width[k].is_finite() { options.width[k].max(0.0) * area[k] } else { 0.0 };
        let (w, h) = (map.width as f32, map.height as f32);
        Some(map.occlusion_over(&lookup, p, [gaussian_matched_box(width(0), blur * w), gaussian_matched_box(width(1), blur * h)]))
    }
    fn texture(&self, name: &str, options: &crate::texture::LookupOptions, footprints: &[crate::texture::Footprint], width: usize, out: &mut [f32]) -> Result<(), String> {
        self.textures.texture(name, options, footprints, width, out)
    }
    fn environment(&self, name: &str, options: &crate::texture::LookupOptions, directions: &[[Vec3; 3]], width: usize, out: &mut [f32]) -> Result<(), String> {
        self.textures.environment(name, options, directions, width, out)
    }
    fn texture_info(&self, name: &str) -> Option<crate::texture::TextureInfo> {
        self.textures.info(name)
    }
    fn occlusion(&self, name: &str, points: &[(Vec3, Vec3)], options: &crate::occlusion::OcclusionOptions, out: &mut [f32]) -> Result<(), String> {
        let map = self.occlusion.get(name, &self.textures, self.camera_to_world)?;
        let bias = options.bias.filter(|b| b.is_finite()).unwrap_or(self.bias);
        for (&(p, n), o) in points.iter().zip(out.iter_mut()) {
            *o = map.occlusion(p, n, options, bias);
        }
        Ok(())
    }
    fn texture_slopes(&self, name: &str, options: &crate::texture::LookupOptions, footprints: &[crate::texture::Footprint], out: &mut [[f32; 2]]) -> Result<(), String> {
        self.textures.slopes(name, options, footprints, out)
    }
    fn bake3d(&self, file: &str, channels: Vec<crate::pointcloud::Channel>, data: Vec<f32>) -> Result<(), String> {
        self.baked.bake(file, channels, data);
        Ok(())
    }
    fn bake_2d(&self, file: &str, width: usize, data: Vec<f32>) -> Result<(), String> {
        self.baked.bake_2d(file, width, data);
        Ok(())
    }
    fn point_cloud(&self, name: &str) -> Result<std::sync::Arc<crate::pointcloud::CloudIndex>, String> {
        self.point_clouds.get(name, &self.textures)
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests;
