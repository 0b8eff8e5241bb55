//! Bucket processing, the seed's data flow in one place.
//!
//! [`FrameSetup`] is everything a bucket needs besides its own work (a farm sends it in INIT).
//! [`file_prims`] files each primitive in the bucket holding the top-left corner of its raster
//! bound grown by the filter radius. [`BucketRenderer::render_bucket`] takes one bucket's work
//! (primitives filed there, split pieces and shaded grids forwarded to it), splits, dices, shades,
//! samples, forwards what spills right or down to a [`BucketSink`], and returns the bucket's
//! filtered pixels. The same code serves `reyes render`'s threads ([`local`]) and farm workers.

pub mod local;

use crate::attrs::Attributes;
use crate::camera::Camera;
use crate::geom::Prim;
use crate::hider::{BucketPixels, HiderConfig};
use crate::output::{DisplaySpec, Exposure};
use crate::shade::Light;
use crate::shaded::ShadedGrid;
use reyes_sched::BucketId;
use serde::{Deserialize, Serialize};

/// One unit of bucket work: a primitive (or split piece) or an already shaded grid.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum WorkItem {
    /// A primitive to bound, split or dice.
    Prim(Prim),
    /// A grid shaded in an earlier bucket, to be sampled here.
    Grid(ShadedGrid),
}

/// Which optional machinery a frame needs (computed once per frame from the scene).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Effects {
    /// Some primitive is partly transparent: visible-point lists are kept.
    pub transparency: bool,
    /// Some primitive is Matte.
    pub matte: bool,
    /// A display asks for depth.
    pub z_output: bool,
}

impl Effects {
    /// Names of the effects in use (for `--stats`).
    pub fn names(&self) -> Vec<&'static str> {
        let mut v = Vec::new();
        if self.transparency {
            v.push("opacity");
        }
        if self.matte {
            v.push("matte");
        }
        if self.z_output {
            v.push("z-output");
        }
        v
    }
}

/// Limits from `Option "limits"`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct RenderLimits {
    /// `"eyesplits"`: how often a primitive straddling the eye plane may be split (default 10).
    pub eye_splits: u16,
    /// `"gridsize"`: most micropolygons per grid (default 256).
    pub grid_size: u32,
    /// Hard cap on splits of any piece (guards against runaway splitting).
    pub max_split_depth: u32,
}

impl Default for RenderLimits {
    fn default() -> Self {
        RenderLimits { eye_splits: 10, grid_size: 256, max_split_depth: 48 }
    }
}

/// Everything a bucket needs besides its own work: the INIT of a farm.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FrameSetup {
    /// Frame number (FrameBegin), 0 when none.
    pub frame: i32,
    /// Camera and raster mapping.
    pub camera: Camera,
    /// Sampling and hiding settings.
    pub hider: HiderConfig,
    /// Bucket edge in pixels.
    pub bucket_size: u32,
    /// Limits.
    pub limits: RenderLimits,
    /// Attribute table (primitives refer to it by index).
    pub attrs: Vec<Attributes>,
    /// Light table (attributes refer to it by index).
    pub lights: Vec<Light>,
    /// Exposure.
    pub exposure: Exposure,
    /// Imager "background" colour, if any.
    pub background: Option<[f32; 3]>,
    /// The displays to write.
    pub displays: Vec<DisplaySpec>,
    /// Effects in use.
    pub effects: Effects,
}

impl FrameSetup {
    /// Buckets across and down for the crop window.
    pub fn bucket_counts(&self) -> (u32, u32) {
        let [x0, x1, y0, y1] = self.camera.crop;
        let bs = self.bucket_size.max(1);
        ((x1 - x0).div_ceil(bs).max(1), (y1 - y0).div_ceil(bs).max(1))
    }
    /// Pixel rectangle `x0, y0, x1, y1` of a bucket (clipped to the crop window).
    pub fn bucket_pixels(&self, b: BucketId) -> (u32, u32, u32, u32) {
        let [cx0, cx1, cy0, cy1] = self.camera.crop;
        let bs = self.bucket_size.max(1);
        let x0 = cx0 + b.i * bs;
        let y0 = cy0 + b.j * bs;
        (x0, y0, (x0 + bs).min(cx1), (y0 + bs).min(cy1))
    }
}

/// Where a bucket sends what spills into later buckets.
pub trait BucketSink {
    /// Forwards `item` to bucket `dest` (right of and/or below the current bucket).
    fn forward(&mut self, dest: BucketId, item: WorkItem);
}

/// Counters of one bucket or one frame (they add up).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RenderStats {
    /// Primitives received (filed or forwarded).
    pub prims_in: u64,
    /// Primitives culled (off screen, outside near/far or clipping planes, back-facing).
    pub prims_culled: u64,
    /// Splits made.
    pub splits: u64,
    /// Splits made because a piece straddled the eye plane.
    pub eye_splits: u64,
    /// Pieces culled because eye splits ran out.
    pub eye_split_culled: u64,
    /// Grids diced and shaded.
    pub grids: u64,
    /// Micropolygons shaded.
    pub micropolygons: u64,
    /// Samples taken (sample positions tested inside a micropolygon).
    pub samples: u64,
    /// Primitives forwarded to later buckets.
    pub prims_forwarded: u64,
    /// Shaded grids forwarded to later buckets.
    pub grids_forwarded: u64,
    /// Nanoseconds spent splitting/bounding, dicing, shading, sampling, filtering.
    pub ns_split: u64,
    /// Dicing time.
    pub ns_dice: u64,
    /// Shading time.
    pub ns_shade: u64,
    /// Sampling time.
    pub ns_sample: u64,
    /// Filtering time.
    pub ns_filter: u64,
}

impl RenderStats {
    /// Adds another counter set into this one.
    pub fn add(&mut self, o: &RenderStats) {
        self.prims_in += o.prims_in;
        self.prims_culled += o.prims_culled;
        self.splits += o.splits;
        self.eye_splits += o.eye_splits;
        self.eye_split_culled += o.eye_split_culled;
        self.grids += o.grids;
        self.micropolygons += o.micropolygons;
        self.samples += o.samples;
        self.prims_forwarded += o.prims_forwarded;
        self.grids_forwarded += o.grids_forwarded;
        self.ns_split += o.ns_split;
        self.ns_dice += o.ns_dice;
        self.ns_shade += o.ns_shade;
        self.ns_sample += o.ns_sample;
        self.ns_filter += o.ns_filter;
    }
}

/// Files primitives into the buckets holding the top-left corner of their filter-grown raster
/// bound; calls `file(bucket, item)` for each kept primitive and returns how many were culled.
pub fn file_prims(setup: &FrameSetup, prims: Vec<Prim>, mut file: impl FnMut(BucketId, WorkItem)) -> u64 {
    let _ = (setup, prims, &mut file);
    0
}

/// Per-thread (per-worker-slot) reusable state for rendering buckets.
#[derive(Debug, Default)]
pub struct BucketRenderer {}

impl BucketRenderer {
    /// A renderer with empty scratch buffers.
    pub fn new() -> Self {
        Self::default()
    }
    /// Renders one bucket from its work, forwarding spill to `sink`; returns its pixels.
    pub fn render_bucket(&mut self, setup: &FrameSetup, bucket: BucketId, work: Vec<WorkItem>, sink: &mut dyn BucketSink, stats: &mut RenderStats) -> BucketPixels {
        let _ = (setup, bucket, work, sink, stats);
        BucketPixels::default()
    }
}

/// Assembles bucket results into a frame image and writes its displays.
pub mod frame {
    use super::FrameSetup;
    use crate::hider::BucketPixels;
    use crate::output::{FrameImage, OutputError};

    /// A frame being assembled from bucket results (in any order).
    #[derive(Debug)]
    pub struct FrameAssembly {
        /// The image (crop-window sized).
        pub image: FrameImage,
        x0: u32,
        y0: u32,
    }

    impl FrameAssembly {
        /// An empty frame for `setup`'s crop window.
        pub fn new(setup: &FrameSetup) -> Self {
            let [x0, x1, y0, y1] = setup.camera.crop;
            let (w, h) = (x1 - x0, y1 - y0);
            let n = w as usize * h as usize;
            FrameAssembly { image: FrameImage { width: w, height: h, rgba: vec![[0.0; 4]; n], z: vec![f32::INFINITY; n] }, x0, y0 }
        }
        /// Copies a bucket's pixels into place (pixels outside the crop window are ignored).
        pub fn add(&mut self, px: &BucketPixels) {
            for row in 0..px.height {
                for col in 0..px.width {
                    let (x, y) = (px.x0 + col, px.y0 + row);
                    if x < self.x0 || y < self.y0 || x - self.x0 >= self.image.width || y - self.y0 >= self.image.height {
                        continue;
                    }
                    let d = ((y - self.y0) * self.image.width + (x - self.x0)) as usize;
                    let s = (row * px.width + col) as usize;
                    self.image.rgba[d] = px.rgba[s];
                    self.image.z[d] = px.z[s];
                }
            }
        }
        /// Applies exposure and imager, then writes every display. Returns the files written.
        pub fn finish(mut self, setup: &FrameSetup) -> Result<Vec<std::path::PathBuf>, OutputError> {
            crate::output::apply_exposure_and_background(&mut self.image, setup.exposure, setup.background);
            let mut written = Vec::new();
            for d in &setup.displays {
                crate::output::write_display(&self.image, d)?;
                written.push(d.path.clone());
            }
            Ok(written)
        }
    }
}
