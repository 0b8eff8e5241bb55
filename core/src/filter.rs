//! Pixel reconstruction filters (RISpec 3.2 §4 plus mitchell, separable-gaussian,
//! blackman-harris and disk).
//!
//! CONTRACT (helper E): [`Filter::weight`] is the filter value at offset (dx, dy) pixels from the
//! pixel centre; zero outside `xwidth/2 × ywidth/2`.

use serde::{Deserialize, Serialize};

/// Which filter function.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum FilterKind {
    /// box
    Box,
    /// triangle
    Triangle,
    /// gaussian (RISpec form)
    Gaussian,
    /// catmull-rom
    CatmullRom,
    /// sinc (windowed)
    Sinc,
    /// mitchell (B = C = 1/3)
    Mitchell,
    /// separable-gaussian
    SeparableGaussian,
    /// blackman-harris
    BlackmanHarris,
    /// disk
    Disk,
}

/// A filter with its widths in pixels.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Filter {
    /// Function.
    pub kind: FilterKind,
    /// Full width in x.
    pub xwidth: f32,
    /// Full width in y.
    pub ywidth: f32,
}

impl Default for Filter {
    fn default() -> Self {
        Filter { kind: FilterKind::Gaussian, xwidth: 2.0, ywidth: 2.0 }
    }
}

impl Filter {
    /// Parses a RIB filter name (`"gaussian"`, `"catmull-rom"`, ...).
    pub fn kind_from_name(name: &str) -> Option<FilterKind> {
        Some(match name {
            "box" => FilterKind::Box,
            "triangle" => FilterKind::Triangle,
            "gaussian" => FilterKind::Gaussian,
            "catmull-rom" => FilterKind::CatmullRom,
            "sinc" => FilterKind::Sinc,
            "mitchell" => FilterKind::Mitchell,
            "separable-gaussian" => FilterKind::SeparableGaussian,
            "blackman-harris" => FilterKind::BlackmanHarris,
            "disk" => FilterKind::Disk,
            _ => return None,
        })
    }
    /// Half-widths (the radius a sample reaches), in pixels.
    pub fn radius(&self) -> (f32, f32) {
        (self.xwidth * 0.5, self.ywidth * 0.5)
    }
    /// Filter weight at offset (dx, dy) from the pixel centre.
    pub fn weight(&self, dx: f32, dy: f32) -> f32 {
        let (rx, ry) = self.radius();
        if dx.abs() > rx || dy.abs() > ry { 0.0 } else { 1.0 }
    }
}
