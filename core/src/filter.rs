//! Pixel reconstruction filters (RISpec 3.2 §4 plus mitchell, separable-gaussian,
//! blackman-harris and disk).
//!
//! CONTRACT (helper E): [`Filter::weight`] is the filter value at offset (dx, dy) pixels from the
//! pixel centre; zero outside `xwidth/2 × ywidth/2`.
//!
//! Weights need not be normalised: the hider divides by the sum of the weights it used. The
//! formulas follow RISpec 3.2 Appendix E where it defines them (box, triangle, catmull-rom,
//! gaussian, sinc); the others use their usual textbook definitions scaled to the filter box.

use serde::{Deserialize, Serialize};

/// Below this full width (pixels) an axis is treated as a point filter: the hider then uses a
/// 1×1 box over the pixel's own samples, and no formula ever divides by a vanishing width.
pub const POINT_FILTER_WIDTH: f32 = 1e-3;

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
    /// True when either width is too small (or not a number) to filter with: the hider then
    /// reconstructs each pixel from its own samples only, with equal weights.
    pub fn is_point(&self) -> bool {
        !(self.xwidth >= POINT_FILTER_WIDTH && self.ywidth >= POINT_FILTER_WIDTH)
    }
    /// Filter weight at offset (dx, dy) from the pixel centre.
    #[inline]
    pub fn weight(&self, dx: f32, dy: f32) -> f32 {
        // Guard every division below: a point filter has no extent but its centre.
        let xw = self.xwidth.max(POINT_FILTER_WIDTH);
        let yw = self.ywidth.max(POINT_FILTER_WIDTH);
        let (rx, ry) = (xw * 0.5, yw * 0.5);
        let (ax, ay) = (dx.abs(), dy.abs());
        // `!(<=)` also rejects NaN offsets.
        if !(ax <= rx && ay <= ry) {
            return 0.0;
        }
        match self.kind {
            FilterKind::Box => 1.0,
            FilterKind::Triangle => ((rx - ax) / rx) * ((ry - ay) / ry),
            FilterKind::Gaussian => {
                // RISpec: offsets scaled so the half-width maps to 1, then exp(-2 r²).
                let x = dx * 2.0 / xw;
                let y = dy * 2.0 / yw;
                (-2.0 * (x * x + y * y)).exp()
            }
            FilterKind::SeparableGaussian => gaussian_1d(dx * 2.0 / xw) * gaussian_1d(dy * 2.0 / yw),
            FilterKind::CatmullRom => {
                // RISpec: radial, in unscaled pixels, support r < 2 (then clipped by the box).
                let r2 = dx * dx + dy * dy;
                let r = r2.sqrt();
                if r >= 2.0 {
                    0.0
                } else if r < 1.0 {
                    3.0 * r * r2 - 5.0 * r2 + 2.0
                } else {
                    -r * r2 + 5.0 * r2 - 8.0 * r + 4.0
                }
            }
            FilterKind::Sinc => windowed_sinc(dx, xw) * windowed_sinc(dy, yw),
            FilterKind::Mitchell => {
                // The cubic lives on [-2, 2]: map the half-width onto 2.
                mitchell_1d(dx * 4.0 / xw) * mitchell_1d(dy * 4.0 / yw)
            }
            FilterKind::BlackmanHarris => blackman_harris_1d(dx, xw) * blackman_harris_1d(dy, yw),
            FilterKind::Disk => {
                let (x, y) = (dx / rx, dy / ry);
                if x * x + y * y <= 1.0 { 1.0 } else { 0.0 }
            }
        }
    }
}

/// Table entries per axis (over the half-width) of a [`FilterTable`].
const TABLE_SIZE: usize = 1024;

/// A filter prepared for evaluation at many offsets: separable kinds are tabulated per axis
/// (linear interpolation, relative error below 1e-5 of the peak), the radial ones evaluated
/// directly. The hider builds one per filter and reuses it across buckets.
#[derive(Clone, Debug, PartialEq)]
pub struct FilterTable {
    filter: Filter,
    rx: f32,
    ry: f32,
    /// Table steps per pixel of offset.
    scale_x: f32,
    scale_y: f32,
    /// Per step `i` of the 1-D factor over `[0, r]` (tabulated at `TABLE_SIZE + 1` points): its
    /// value at `i` and the difference to `i + 1`, so one look-up serves the interpolation.
    /// Empty when not separable.
    tx: Vec<[f32; 2]>,
    ty: Vec<[f32; 2]>,
    /// Every tabulated value is ≥ 0, so every interpolated weight is too.
    nonnegative: bool,
}

impl FilterTable {
    /// Tabulates `filter` (widths below [`POINT_FILTER_WIDTH`] are raised to it).
    pub fn new(filter: &Filter) -> Self {
        let xw = filter.xwidth.max(POINT_FILTER_WIDTH);
        let yw = filter.ywidth.max(POINT_FILTER_WIDTH);
        let (rx, ry) = (xw * 0.5, yw * 0.5);
        let tabulate = |r: f32, w: f32| -> Vec<[f32; 2]> {
            let values: Vec<f32> = (0..=TABLE_SIZE).filter_map(|i| profile(filter.kind, r * i as f32 / TABLE_SIZE as f32, w)).collect();
            values.windows(2).map(|p| [p[0], p[1] - p[0]]).collect()
        };
        let (tx, ty) = if profile(filter.kind, 0.0, xw).is_some() { (tabulate(rx, xw), tabulate(ry, yw)) } else { (Vec::new(), Vec::new()) };
        let nonnegative = tx.iter().chain(&ty).all(|&[a, d]| a >= 0.0 && a + d >= 0.0);
        FilterTable { nonnegative, filter: *filter, rx, ry, scale_x: TABLE_SIZE as f32 / rx, scale_y: TABLE_SIZE as f32 / ry, tx, ty }
    }
    /// The filter this table was made from.
    pub fn filter(&self) -> &Filter {
        &self.filter
    }
    /// True when the weight is a product of tabulated per-axis factors.
    pub fn is_separable(&self) -> bool {
        !self.tx.is_empty()
    }
    /// True when a separable table has no negative lobes (box, triangle, gaussian,
    /// blackman-harris): then Σ|w| = Σw.
    pub fn is_nonnegative(&self) -> bool {
        self.is_separable() && self.nonnegative
    }
    /// Weight at offset (dx, dy): [`Filter::weight`] up to the table's interpolation error.
    #[inline]
    pub fn weight(&self, dx: f32, dy: f32) -> f32 {
        if !self.is_separable() {
            return self.filter.weight(dx, dy);
        }
        self.separable_weight(dx, dy)
    }
    /// The tabulated x factor of a separable filter (0 outside the half-width).
    #[inline]
    pub fn weight_x(&self, dx: f32) -> f32 {
        let a = dx.abs();
        if a <= self.rx { lerp_table(&self.tx, a * self.scale_x) } else { 0.0 }
    }
    /// The tabulated y factor of a separable filter (0 outside the half-width).
    #[inline]
    pub fn weight_y(&self, dy: f32) -> f32 {
        let a = dy.abs();
        if a <= self.ry { lerp_table(&self.ty, a * self.scale_y) } else { 0.0 }
    }
    /// The tabulated product weight, for hot loops that checked [`FilterTable::is_separable`]
    /// once (a non-separable table gives 0 here).
    #[inline]
    pub fn separable_weight(&self, dx: f32, dy: f32) -> f32 {
        let (ax, ay) = (dx.abs(), dy.abs());
        if ax.is_nan() || ay.is_nan() || ax > self.rx || ay > self.ry {
            return 0.0;
        }
        lerp_table(&self.tx, ax * self.scale_x) * lerp_table(&self.ty, ay * self.scale_y)
    }
}

#[inline]
fn lerp_table(t: &[[f32; 2]], u: f32) -> f32 {
    // An i32 cast is one instruction plus a saturation check; usize casts cost more on x86-64.
    // `u` is never negative here (an absolute offset times a positive scale; NaN casts to 0).
    let i = (u as i32).min(TABLE_SIZE as i32 - 1).max(0) as usize;
    let f = u - i as f32;
    match t.get(i) {
        Some(&[a, d]) => a + f * d,
        None => 0.0,
    }
}

/// The per-axis factor of a separable filter at absolute offset `a` (within the half-width) for
/// full width `w`; None for the radial kinds (catmull-rom, disk).
fn profile(kind: FilterKind, a: f32, w: f32) -> Option<f32> {
    let r = w * 0.5;
    Some(match kind {
        FilterKind::Box => 1.0,
        FilterKind::Triangle => (r - a) / r,
        FilterKind::Gaussian | FilterKind::SeparableGaussian => gaussian_1d(a * 2.0 / w),
        FilterKind::Sinc => windowed_sinc(a, w),
        FilterKind::Mitchell => mitchell_1d(a * 4.0 / w),
        FilterKind::BlackmanHarris => blackman_harris_1d(a, w),
        FilterKind::CatmullRom | FilterKind::Disk => return None,
    })
}

fn gaussian_1d(x: f32) -> f32 {
    (-2.0 * x * x).exp()
}

/// RISpec 3.2 sinc: `sin(πx)/(πx)` times a cosine window `cos(πx / (2·width))`.
fn windowed_sinc(x: f32, width: f32) -> f32 {
    if x == 0.0 {
        return 1.0;
    }
    let px = x * std::f32::consts::PI;
    (0.5 * px / width).cos() * px.sin() / px
}

/// Mitchell–Netravali cubic with B = C = 1/3, support |x| < 2.
fn mitchell_1d(x: f32) -> f32 {
    const B: f32 = 1.0 / 3.0;
    const C: f32 = 1.0 / 3.0;
    let x = x.abs();
    let x2 = x * x;
    let x3 = x2 * x;
    let v = if x < 1.0 {
        (12.0 - 9.0 * B - 6.0 * C) * x3 + (-18.0 + 12.0 * B + 6.0 * C) * x2 + (6.0 - 2.0 * B)
    } else if x < 2.0 {
        (-B - 6.0 * C) * x3 + (6.0 * B + 30.0 * C) * x2 + (-12.0 * B - 48.0 * C) * x + (8.0 * B + 24.0 * C)
    } else {
        0.0
    };
    v / 6.0
}

/// Four-term Blackman–Harris window stretched over the full width, peak at the centre.
fn blackman_harris_1d(x: f32, width: f32) -> f32 {
    const A0: f32 = 0.35875;
    const A1: f32 = 0.48829;
    const A2: f32 = 0.14128;
    const A3: f32 = 0.01168;
    // The textbook window over n/N = x/width + 1/2, rewritten around the centre (the half-period
    // shift flips the odd terms' signs) so that it is exactly even in x.
    let t = std::f32::consts::TAU * (x / width);
    (A0 + A1 * t.cos() + A2 * (2.0 * t).cos() + A3 * (3.0 * t).cos()).max(0.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const ALL: [FilterKind; 9] = [
        FilterKind::Box,
        FilterKind::Triangle,
        FilterKind::Gaussian,
        FilterKind::CatmullRom,
        FilterKind::Sinc,
        FilterKind::Mitchell,
        FilterKind::SeparableGaussian,
        FilterKind::BlackmanHarris,
        FilterKind::Disk,
    ];

    fn f(kind: FilterKind, xw: f32, yw: f32) -> Filter {
        Filter { kind, xwidth: xw, ywidth: yw }
    }

    fn close(a: f32, b: f32) -> bool {
        (a - b).abs() <= 1e-5 * b.abs().max(1.0)
    }

    #[test]
    fn names_parse() {
        assert_eq!(Filter::kind_from_name("catmull-rom"), Some(FilterKind::CatmullRom));
        assert_eq!(Filter::kind_from_name("separable-gaussian"), Some(FilterKind::SeparableGaussian));
        assert_eq!(Filter::kind_from_name("blackman-harris"), Some(FilterKind::BlackmanHarris));
        assert_eq!(Filter::kind_from_name("lanczos"), None);
    }

    #[test]
    fn hand_computed_weights() {
        // box
        assert_eq!(f(FilterKind::Box, 1.0, 1.0).weight(0.49, -0.5), 1.0);
        assert_eq!(f(FilterKind::Box, 1.0, 1.0).weight(0.51, 0.0), 0.0);
        // triangle: linear falloff per axis
        assert!(close(f(FilterKind::Triangle, 2.0, 2.0).weight(0.5, 0.0), 0.5));
        assert!(close(f(FilterKind::Triangle, 2.0, 4.0).weight(0.5, 1.0), 0.5 * 0.5));
        // gaussian: width 2 → x' = x, exp(-2·0.25) at 0.5
        assert!(close(f(FilterKind::Gaussian, 2.0, 2.0).weight(0.5, 0.0), (-0.5f32).exp()));
        // width 4 → x' = x/2: at (1, 1) exp(-2·(0.25+0.25)) = exp(-1)
        assert!(close(f(FilterKind::Gaussian, 4.0, 4.0).weight(1.0, 1.0), (-1.0f32).exp()));
        // catmull-rom (RISpec radial form, unscaled)
        let cr = f(FilterKind::CatmullRom, 4.0, 4.0);
        assert!(close(cr.weight(0.0, 0.0), 2.0));
        assert!(close(cr.weight(0.5, 0.0), 1.125));
        assert!(close(cr.weight(1.0, 0.0), 0.0));
        assert!(close(cr.weight(1.5, 0.0), -0.125));
        assert!(close(cr.weight(0.0, 1.5), -0.125));
        // sinc: 1 at the centre; sin(π/2)/(π/2)·cos(π/16) at 0.5 with width 4
        let s = f(FilterKind::Sinc, 4.0, 4.0);
        assert_eq!(s.weight(0.0, 0.0), 1.0);
        let expect = (std::f32::consts::PI / 16.0).cos() * 2.0 / std::f32::consts::PI;
        assert!(close(s.weight(0.5, 0.0), expect));
        assert!(s.weight(1.0, 0.0).abs() < 1e-6, "first zero of the sinc");
        // mitchell (B = C = 1/3), width 4 → unscaled: 16/18 at 0, 1/18 at 1, 0 at 2
        let m = f(FilterKind::Mitchell, 4.0, 4.0);
        assert!(close(m.weight(0.0, 0.0), (16.0 / 18.0) * (16.0 / 18.0)));
        assert!(close(m.weight(1.0, 0.0), (1.0 / 18.0) * (16.0 / 18.0)));
        assert!(m.weight(2.0, 0.0).abs() < 1e-6);
        // blackman-harris: peak a0+a1+a2+a3 = 1 at the centre, ~0 at the edge
        let bh = f(FilterKind::BlackmanHarris, 3.0, 3.0);
        assert!(close(bh.weight(0.0, 0.0), 1.0));
        assert!(bh.weight(1.5, 0.0) < 1e-4);
        // disk: an ellipse inscribed in the box
        let d = f(FilterKind::Disk, 2.0, 2.0);
        assert_eq!(d.weight(0.7, 0.7), 1.0);
        assert_eq!(d.weight(0.8, 0.8), 0.0);
    }

    #[test]
    fn separable_gaussian_matches_the_radial_form_inside_its_box() {
        let a = f(FilterKind::Gaussian, 3.0, 2.0);
        let b = f(FilterKind::SeparableGaussian, 3.0, 2.0);
        for &(x, y) in &[(0.0, 0.0), (0.3, -0.7), (1.4, 0.9), (-1.5, 1.0)] {
            assert!(close(a.weight(x, y), b.weight(x, y)));
        }
    }

    #[test]
    fn weights_vanish_outside_the_box() {
        for kind in ALL {
            let fl = f(kind, 2.0, 3.0);
            assert_eq!(fl.weight(1.01, 0.0), 0.0, "{kind:?}");
            assert_eq!(fl.weight(0.0, -1.51), 0.0, "{kind:?}");
            assert_eq!(fl.weight(f32::NAN, 0.0), 0.0, "{kind:?}");
        }
    }

    #[test]
    fn zero_width_is_a_finite_point_filter() {
        for kind in ALL {
            let fl = f(kind, 0.0, 0.0);
            assert!(fl.is_point());
            assert!(fl.weight(0.0, 0.0).is_finite(), "{kind:?}");
            assert_eq!(fl.weight(0.1, 0.0), 0.0, "{kind:?}");
            assert!(f(kind, f32::NAN, 1.0).is_point());
            assert!(!f(kind, 1.0, 1.0).is_point());
        }
    }

    #[test]
    fn only_filters_with_negative_lobes_are_signed_tables() {
        for kind in ALL {
            for &(xw, yw) in &[(2.0f32, 2.0f32), (3.0, 1.5), (4.0, 4.0)] {
                let t = FilterTable::new(&f(kind, xw, yw));
                // Dense probe of the direct weights: any negative one makes the table signed.
                let negative = (0..=400).any(|i| (0..=400).any(|j| f(kind, xw, yw).weight(xw * 0.5 * i as f32 / 400.0, yw * 0.5 * j as f32 / 400.0) < 0.0));
                assert_eq!(t.is_nonnegative(), t.is_separable() && !negative, "{kind:?} {xw}x{yw}");
            }
        }
        assert!(FilterTable::new(&f(FilterKind::Gaussian, 2.0, 2.0)).is_nonnegative());
        assert!(!FilterTable::new(&f(FilterKind::Sinc, 4.0, 4.0)).is_nonnegative());
    }

    #[test]
    fn tables_match_the_direct_weights() {
        for kind in ALL {
            for &(xw, yw) in &[(2.0f32, 2.0f32), (3.0, 1.5), (4.0, 4.0), (0.0, 0.0)] {
                let fl = f(kind, xw, yw);
                let t = FilterTable::new(&fl);
                assert_eq!(t.is_separable(), !matches!(kind, FilterKind::CatmullRom | FilterKind::Disk));
                let peak = fl.weight(0.0, 0.0).abs();
                for i in -40..=40 {
                    for j in -40..=40 {
                        let (dx, dy) = (i as f32 * xw / 80.0 * 1.1, j as f32 * yw / 80.0 * 1.1);
                        let (a, b) = (fl.weight(dx, dy), t.weight(dx, dy));
                        assert!((a - b).abs() <= 1e-5 * peak.max(1e-3), "{kind:?} {xw}x{yw} at {dx},{dy}: {a} vs {b}");
                    }
                }
            }
        }
    }

    proptest! {
        #[test]
        fn weights_are_symmetric_and_finite(
            k in 0usize..9, xw in 0.5f32..8.0, yw in 0.5f32..8.0, dx in -5.0f32..5.0, dy in -5.0f32..5.0,
        ) {
            let fl = f(ALL[k], xw, yw);
            let w = fl.weight(dx, dy);
            prop_assert!(w.is_finite());
            prop_assert_eq!(w, fl.weight(-dx, dy));
            prop_assert_eq!(w, fl.weight(dx, -dy));
            prop_assert_eq!(w, fl.weight(-dx, -dy));
        }

        #[test]
        fn centre_weight_is_the_largest(k in 0usize..9, xw in 0.5f32..8.0, dx in -4.0f32..4.0, dy in -4.0f32..4.0) {
            let fl = f(ALL[k], xw, xw);
            prop_assert!(fl.weight(dx, dy) <= fl.weight(0.0, 0.0) + 1e-6);
        }
    }
}
