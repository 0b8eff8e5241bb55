//! Ambient occlusion from a map of many depth views: RSL `occlusion(mapname, P, N, samples,
//! "blur", b, "bias", b, "samples", n)` as Aqsis 1.8 computes it.
//!
//! - **The map.** A shadow-map file of many views ([`ShadowMap::read_views`]): a frame with
//!   `Display "name" "shadow" "z" "float append" [1]` adds its depths, seen from its camera, as
//!   one more view (the Aqsis example renders ~30 orthographic views from around the world).
//! - **Which views count.** A view looking along `d` tells whether a point is hidden from the
//!   direction `-d` (from the view's camera). It counts for a point with unit normal `N` when
//!   `N·(-d) > 0` (its camera is above the point's tangent plane), weighted by that cosine: the
//!   views stand for directions spread evenly over the sphere, so the cosine-weighted mean of
//!   their answers is the share of the hemisphere's (cosine-weighted) sky that is hidden.
//! - **One view's answer.** Percentage-closer filtering: the point's depth in the view, minus
//!   `bias`, against the depths of texels in a box `blur` of the map wide (`sblur`/`tblur` per
//!   axis) around the point's texel; the share of those that are nearer. Texels off the map are
//!   left out; a point whose box is wholly off the map is unhidden in that view.
//! - **Samples.** `samples` (the option, else the positional argument when positive, else 32 as
//!   in Aqsis) is spread over the views as Aqsis spreads it: a view of weight `w` gets
//!   `4·samples·w / views` texel tests. Aqsis rounds that count at random and picks the texels at
//!   random; here each view weighs by `w` itself (the mean of Aqsis's estimate), a box of at most
//!   256 texels is tested whole (the exact share), and a larger one by the count rounded up, on a
//!   fixed low-discrepancy pattern, so every bucket, thread and worker gives a point the same
//!   answer, without noise.
//! - **Loading.** Each map a frame names is read once, on the first lookup, into the frame's
//!   [`OcclusionMaps`] (looked for where textures are, fetched from a farm job's files like
//!   them). A map that cannot be found or read makes its lookups unhidden (0), with a warning
//!   naming the shader, its file and the map.

use crate::shadow::ShadowMap;
use glam::{Mat3, Mat4, Vec3};
use std::sync::{Arc, Mutex};

/// Samples of a lookup when neither the option nor the positional argument gives them (Aqsis's
/// default shadow sample count).
pub const DEFAULT_SAMPLES: f32 = 32.0;

/// Most texel tests one view makes for one point.
const MAX_TESTS_PER_VIEW: u32 = 4096;

/// A filter box of at most this many texels is tested whole, whatever the sample count: the
/// exact share (what Aqsis's random picks average to) costs little, and a subset would jump as
/// the box moves by whole texels, blotching smooth surfaces.
const WHOLE_BOX_TEXELS: i64 = 256;

/// The options of one `occlusion()` call.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OcclusionOptions {
    /// Texel tests over all views (see the module docs).
    pub samples: f32,
    /// Filter box width as a share of the map, per axis (`blur`, `sblur`, `tblur`).
    pub blur: [f32; 2],
    /// Depth bias; `None`: the frame's `Option "shadow" "bias"`.
    pub bias: Option<f32>,
}

impl Default for OcclusionOptions {
    fn default() -> Self {
        OcclusionOptions { samples: DEFAULT_SAMPLES, blur: [0.0; 2], bias: None }
    }
}

/// One view, placed in the frame's camera space.
#[derive(Clone, Debug)]
struct View {
    /// Render camera space → the view camera's space (z: depth).
    to_camera: Mat4,
    /// Render camera space → the view's NDC (homogeneous).
    to_ndc: Mat4,
    /// Unit direction from the scene towards the view's camera (render camera space).
    towards_camera: Vec3,
    /// The depths.
    map: ShadowMap,
}

/// An occlusion map placed in one frame's camera space.
#[derive(Clone, Debug)]
pub struct OcclusionMap {
    views: Vec<View>,
}

impl OcclusionMap {
    /// The map of `views` for a frame whose camera-to-world transform is `camera_to_world`.
    pub fn new(views: Vec<ShadowMap>, camera_to_world: Mat4) -> OcclusionMap {
        let views = views
            .into_iter()
            .map(|map| {
                let to_camera = map.camera.world_to_camera * camera_to_world;
                // The view camera's -z axis in render camera space: the transpose of the linear
                // part takes it back (exactly for rotations; the length is normalised away).
                let towards_camera = (Mat3::from_mat4(to_camera).transpose() * Vec3::NEG_Z).normalize_or_zero();
                View { to_camera, to_ndc: map.camera.world_to_ndc * camera_to_world, towards_camera, map }
            })
            .collect();
        OcclusionMap { views }
    }

    /// How many views the map has.
    pub fn view_count(&self) -> usize {
        self.views.len()
    }

    /// The hidden share (0..1) of the sky above `p` with normal `n` (both render camera space).
    /// `bias` is the depth bias to use.
    pub fn occlusion(&self, p: Vec3, n: Vec3, options: &OcclusionOptions, bias: f32) -> f32 {
        let n = n.normalize_or_zero();
        if self.views.is_empty() || n == Vec3::ZERO || !p.is_finite() {
            return 0.0;
        }
        let samples = if options.samples.is_finite() && options.samples > 0.0 { options.samples } else { DEFAULT_SAMPLES };
        let per_weight = 4.0 * samples / self.views.len() as f32;
        let blur = options.blur.map(|b| if b.is_finite() { b.max(0.0) } else { 0.0 });
        let (mut hidden, mut total) = (0.0f32, 0.0f32);
        for (index, view) in self.views.iter().enumerate() {
            let weight = n.dot(view.towards_camera);
            if !(weight > 0.0) {
                continue;
            }
            let tests = (per_weight * weight).ceil().clamp(1.0, MAX_TESTS_PER_VIEW as f32) as u32;
            hidden += weight * view.hidden_share(p, blur, bias, tests, index);
            total += weight;
        }
        if total > 0.0 { hidden / total } else { 0.0 }
    }
}

impl View {
    /// The share of `tests` texels of the box `blur` (shares of the map) around `p`'s texel
    /// whose depth is nearer than `p`'s minus `bias`. `index` offsets the pattern per view.
    fn hidden_share(&self, p: Vec3, blur: [f32; 2], bias: f32, tests: u32, index: usize) -> f32 {
        let depth = self.to_camera.transform_point3(p).z;
        let h = self.to_ndc * p.extend(1.0);
        if !(h.w > 0.0) || !depth.is_finite() {
            return 0.0;
        }
        let (w, ht) = (self.map.width as f32, self.map.height as f32);
        // Texel centres at whole numbers (Aqsis's raster space, half a texel in).
        let centre = [h.x / h.w * w - 0.5, h.y / h.w * ht - 0.5];
        if !centre.iter().all(|c| c.is_finite()) {
            return 0.0;
        }
        let half = [0.5 * blur[0] * w, 0.5 * blur[1] * ht];
        // The box's texels, first and count per axis (as Aqsis rounds its support).
        let span = |k: usize| {
            let first = (centre[k] - half[k]).round();
            let last = (centre[k] + half[k]).round();
            (first as i64, ((last - first) as i64 + 1).max(1))
        };
        let ((x0, nx), (y0, ny)) = (span(0), span(1));
        let compared = depth - bias;
        let (width, height) = (i64::from(self.map.width), i64::from(self.map.height));
        let test = |x: i64, y: i64, inside: &mut u32, nearer: &mut u32| {
            if (0..width).contains(&x) && (0..height).contains(&y) {
                *inside += 1;
                if compared > self.map.depth[(y * width + x) as usize] {
                    *nearer += 1;
                }
            }
        };
        let (mut inside, mut nearer) = (0u32, 0u32);
        if nx * ny <= WHOLE_BOX_TEXELS.max(i64::from(tests)) {
            // A small box, or no more texels than tests: each once, the exact share.
            for y in y0..y0 + ny {
                for x in x0..x0 + nx {
                    test(x, y, &mut inside, &mut nearer);
                }
            }
        } else {
            // The R2 low-discrepancy sequence over the box, shifted per view so the views'
            // patterns do not line up.
            const A1: f64 = 0.754_877_666_246_692_7;
            const A2: f64 = 0.569_840_290_998_053_3;
            let shift = [(index as f64 * 0.618_033_988_749_894_8).fract(), (index as f64 * 0.414_213_562_373_095_1).fract()];
            for k in 0..tests {
                let u = (shift[0] + f64::from(k) * A1).fract();
                let v = (shift[1] + f64::from(k) * A2).fract();
                let x = x0 + ((u * nx as f64) as i64).min(nx - 1);
                let y = y0 + ((v * ny as f64) as i64).min(ny - 1);
                test(x, y, &mut inside, &mut nearer);
            }
        }
        if inside == 0 { 0.0 } else { nearer as f32 / inside as f32 }
    }
}

/// A frame's occlusion maps, each read on its first lookup and kept for the frame. Clones share
/// the maps. Not part of a frame's description sent to workers: each process reads its own.
#[derive(Clone, Default)]
pub struct OcclusionMaps {
    loaded: Arc<Mutex<Vec<(String, MapLoad)>>>,
}

/// A map as its first lookup found it: read, or why it could not be.
type MapLoad = Result<Arc<OcclusionMap>, String>;

impl std::fmt::Debug for OcclusionMaps {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("OcclusionMaps")
    }
}

impl PartialEq for OcclusionMaps {
    /// Loaded maps are a cache of files: they do not tell two frames apart.
    fn eq(&self, _: &Self) -> bool {
        true
    }
}

impl OcclusionMaps {
    /// The map `name` (looked for as textures are), read on the first call for that name.
    /// `Err`: why it cannot be had (the same answer on every call).
    pub fn get(&self, name: &str, textures: &crate::texture::Textures, camera_to_world: Mat4) -> Result<Arc<OcclusionMap>, String> {
        let mut loaded = self.loaded.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        if let Some((_, found)) = loaded.iter().find(|(n, _)| n == name) {
            return found.clone();
        }
        // Read under the lock: a frame names few maps, and a second thread would read the same.
        let found = load(name, textures, camera_to_world).map(Arc::new);
        loaded.push((name.to_string(), found.clone()));
        found
    }
}

fn load(name: &str, textures: &crate::texture::Textures, camera_to_world: Mat4) -> Result<OcclusionMap, String> {
    let path = crate::texture::find_file(name, textures, "occlusion map")?;
    let views = ShadowMap::read_views(&path).map_err(|e| e.to_string())?;
    tracing::info!(map = %path.display(), views = views.len(), "occlusion map");
    Ok(OcclusionMap::new(views, camera_to_world))
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests;
