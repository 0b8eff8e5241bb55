//! Sampling and hiding for one bucket: stratified jittered sample positions that are a pure
//! function of (pixel, sample index, seed); an opaque z-buffer, or depth-sorted visible-point
//! lists when the frame has transparency; reconstruction of the bucket's pixels with the filter.
//!
//! CONTRACT (helper E fills the bodies; keep the public signatures):
//! - [`BucketHider::begin`] prepares the reusable scratch for one bucket (no allocation once
//!   warmed up to the bucket size).
//! - [`BucketHider::sample`] samples every visible micropolygon of a grid that overlaps the
//!   bucket's sample region; equal depths are broken by `ShadedGrid::key` then micropolygon index.
//! - [`BucketHider::resolve`] filters the bucket's own pixels.

use crate::filter::Filter;
use crate::shaded::ShadedGrid;
use serde::{Deserialize, Serialize};

/// How the z output combines the depths of a pixel's samples.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum DepthFilter {
    /// Nearest depth of the samples (default).
    #[default]
    Min,
    /// Midpoint of the two nearest surfaces.
    Midpoint,
    /// Largest.
    Max,
    /// Average.
    Average,
}

/// Per-frame hider settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct HiderConfig {
    /// PixelSamples x (≥ 1).
    pub samples_x: u32,
    /// PixelSamples y (≥ 1).
    pub samples_y: u32,
    /// `Hider "hidden" "jitter"` (default on).
    pub jitter: bool,
    /// Seed mixed into every sample position hash (per frame).
    pub seed: u32,
    /// The pixel filter.
    pub filter: Filter,
    /// The frame uses partial opacity: keep depth-sorted visible-point lists.
    pub transparency: bool,
    /// How z output is formed.
    pub depth_filter: DepthFilter,
    /// Near clipping depth: samples nearer than this are not taken.
    pub near: f32,
    /// Far clipping depth.
    pub far: f32,
}

/// A bucket's filtered pixels: premultiplied RGBA and depth, row-major.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct BucketPixels {
    /// Leftmost pixel column.
    pub x0: u32,
    /// Top pixel row.
    pub y0: u32,
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// RGBA per pixel, premultiplied, linear.
    pub rgba: Vec<[f32; 4]>,
    /// Depth per pixel (f32::INFINITY where nothing was hit).
    pub z: Vec<f32>,
}

/// Reusable per-bucket sampling state.
#[derive(Debug, Default)]
pub struct BucketHider {
    x0: u32,
    y0: u32,
    x1: u32,
    y1: u32,
}

impl BucketHider {
    /// An empty hider; buffers grow on first use.
    pub fn new() -> Self {
        Self::default()
    }
    /// Starts a bucket covering pixels `x0..x1, y0..y1` (the sample region is that rectangle
    /// grown by the filter radius).
    pub fn begin(&mut self, cfg: &HiderConfig, x0: u32, y0: u32, x1: u32, y1: u32) {
        let _ = cfg;
        (self.x0, self.y0, self.x1, self.y1) = (x0, y0, x1, y1);
    }
    /// Samples a shaded grid.
    pub fn sample(&mut self, cfg: &HiderConfig, grid: &ShadedGrid) {
        let _ = (cfg, grid);
    }
    /// Filters the bucket's pixels into `out`.
    pub fn resolve(&mut self, cfg: &HiderConfig, out: &mut BucketPixels) {
        let _ = cfg;
        out.x0 = self.x0;
        out.y0 = self.y0;
        out.width = self.x1 - self.x0;
        out.height = self.y1 - self.y0;
        let n = (out.width * out.height) as usize;
        out.rgba.clear();
        out.rgba.resize(n, [0.0; 4]);
        out.z.clear();
        out.z.resize(n, f32::INFINITY);
    }
}
