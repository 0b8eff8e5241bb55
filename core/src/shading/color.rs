//! Colour spaces for the shading language's `color "space" (a, b, c)` typecast and `ctransform`.
//!
//! Colours in a shader are linear RGB; a named space says how a triple relates to it. The spaces
//! are those of RISpec 3.2 (names matched case-insensitively):
//!
//! - `"rgb"`: the identity.
//! - `"hsv"`: hue, saturation, value (Foley & van Dam's hexcone). Hue is in [0, 1), not degrees
//!   (the RSL convention); on the way in any hue is taken modulo 1. Greys, whose hue is
//!   undefined, get hue 0 (Aqsis uses −1 there; 0 is a valid hue and converts back the same).
//! - `"hsl"`: hue, saturation, lightness (Foley & van Dam's double hexcone), hue as for hsv.
//! - `"XYZ"`: CIE 1931 XYZ for linear RGB with the sRGB / Rec. 709 primaries and D65 white, the
//!   matrix derived from the chromaticities R (0.64, 0.33), G (0.30, 0.60), B (0.15, 0.06),
//!   W (0.3127, 0.3290) with white scaled to Y = 1; so RGB white is XYZ (0.9505, 1, 1.0891).
//!   (Aqsis accepts this name but leaves the colour unchanged; its conversion is unimplemented.)
//! - `"xyY"`: chromaticity x, y and luminance Y of that XYZ. Black (X + Y + Z = 0) gets the D65
//!   white point's chromaticity; a colour with y = 0 converts back to black.
//! - `"YIQ"`: NTSC YIQ with the matrix Aqsis uses (Y 0.299 0.587 0.114; I 0.596 −0.274 −0.322;
//!   Q 0.212 −0.523 0.311, so white is (1, 0, 0)); the way back is that matrix's exact inverse
//!   (Aqsis uses a rounded textbook inverse, which differs in the third decimal).
//!
//! Conversions are plain arithmetic with no clamping: out-of-gamut and negative colours pass
//! through the formulas (the matrices round-trip anything; hsv and hsl round-trip colours in
//! [0, 1]³). Nothing panics on NaN or infinite input.

/// A colour space a shader can name. Resolve the name once per grid with [`ColorSpace::parse`],
/// then convert per point with [`ColorSpace::to_rgb`] / [`ColorSpace::from_rgb`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ColorSpace {
    /// Linear RGB (the identity).
    Rgb,
    /// Hue, saturation, value; hue in [0, 1).
    Hsv,
    /// Hue, saturation, lightness; hue in [0, 1).
    Hsl,
    /// CIE XYZ (sRGB primaries, D65 white).
    Xyz,
    /// CIE xyY (chromaticity and luminance of [`ColorSpace::Xyz`]).
    XyY,
    /// NTSC YIQ.
    Yiq,
}

impl ColorSpace {
    /// The space a shader names, matched case-insensitively (`"rgb"`, `"hsv"`, `"hsl"`, `"XYZ"`,
    /// `"xyY"`, `"YIQ"`); `None` for any other name.
    pub fn parse(name: &str) -> Option<ColorSpace> {
        const NAMES: [(&str, ColorSpace); 6] =
            [("rgb", ColorSpace::Rgb), ("hsv", ColorSpace::Hsv), ("hsl", ColorSpace::Hsl), ("xyz", ColorSpace::Xyz), ("xyy", ColorSpace::XyY), ("yiq", ColorSpace::Yiq)];
        NAMES.iter().find(|(n, _)| n.eq_ignore_ascii_case(name)).map(|&(_, s)| s)
    }

    /// The space's conventional name, as RISpec spells it.
    pub fn name(self) -> &'static str {
        match self {
            ColorSpace::Rgb => "rgb",
            ColorSpace::Hsv => "hsv",
            ColorSpace::Hsl => "hsl",
            ColorSpace::Xyz => "XYZ",
            ColorSpace::XyY => "xyY",
            ColorSpace::Yiq => "YIQ",
        }
    }

    /// Converts a colour given in this space to RGB.
    #[inline]
    pub fn to_rgb(self, c: [f32; 3]) -> [f32; 3] {
        match self {
            ColorSpace::Rgb => c,
            ColorSpace::Hsv => hsv_to_rgb(c),
            ColorSpace::Hsl => hsl_to_rgb(c),
            ColorSpace::Xyz => xyz_to_rgb(c),
            ColorSpace::XyY => xyy_to_rgb(c),
            ColorSpace::Yiq => yiq_to_rgb(c),
        }
    }

    /// Converts an RGB colour to this space.
    #[inline]
    pub fn from_rgb(self, c: [f32; 3]) -> [f32; 3] {
        match self {
            ColorSpace::Rgb => c,
            ColorSpace::Hsv => rgb_to_hsv(c),
            ColorSpace::Hsl => rgb_to_hsl(c),
            ColorSpace::Xyz => rgb_to_xyz(c),
            ColorSpace::XyY => rgb_to_xyy(c),
            ColorSpace::Yiq => rgb_to_yiq(c),
        }
    }
}

/// `color "space" (a, b, c)`: the RGB colour of `c` given in the named space; `None` if the space
/// is unknown.
pub fn to_rgb(space: &str, c: [f32; 3]) -> Option<[f32; 3]> {
    ColorSpace::parse(space).map(|s| s.to_rgb(c))
}

/// An RGB colour expressed in the named space; `None` if the space is unknown.
pub fn from_rgb(space: &str, c: [f32; 3]) -> Option<[f32; 3]> {
    ColorSpace::parse(space).map(|s| s.from_rgb(c))
}

/// `ctransform(from, to, c)` with both spaces resolved: `c` given in `from`, expressed in `to`
/// (through RGB).
#[inline]
pub fn transform(from: ColorSpace, to: ColorSpace, c: [f32; 3]) -> [f32; 3] {
    to.from_rgb(from.to_rgb(c))
}

#[inline(always)]
fn mat_mul(m: &[[f32; 3]; 3], c: [f32; 3]) -> [f32; 3] {
    m.map(|r| r[0] * c[0] + r[1] * c[1] + r[2] * c[2])
}

/// Linear RGB (sRGB primaries) to CIE XYZ, D65 white.
pub const RGB_TO_XYZ: [[f32; 3]; 3] = [[0.412_390_8, 0.357_584_33, 0.180_480_8], [0.212_639, 0.715_168_7, 0.072_192_32], [0.019_330_82, 0.119_194_78, 0.950_532_14]];

/// CIE XYZ to linear RGB, the inverse of [`RGB_TO_XYZ`].
pub const XYZ_TO_RGB: [[f32; 3]; 3] = [[3.240_97, -1.537_383_2, -0.498_610_76], [-0.969_243_65, 1.875_967_5, 0.041_555_06], [0.055_630_08, -0.203_976_96, 1.056_971_5]];

/// The D65 white point's chromaticity (x, y).
pub const D65_XY: [f32; 2] = [0.3127, 0.3290];

/// RGB to NTSC YIQ (the matrix Aqsis uses).
pub const RGB_TO_YIQ: [[f32; 3]; 3] = [[0.299, 0.587, 0.114], [0.596, -0.274, -0.322], [0.212, -0.523, 0.311]];

/// NTSC YIQ to RGB, the exact inverse of [`RGB_TO_YIQ`].
pub const YIQ_TO_RGB: [[f32; 3]; 3] = [[1.0, 0.954_889_2, 0.622_103_9], [1.0, -0.271_354_8, -0.647_512], [1.0, -1.107_251, 1.702_460_4]];

/// The hue in [0, 1) of a colour with the given channel maximum and spread (`diff > 0`).
#[inline(always)]
fn hue(c: [f32; 3], max: f32, diff: f32) -> f32 {
    let [r, g, b] = c;
    // Sextant position in [-1, 5), Foley & van Dam.
    let h = if r == max {
        (g - b) / diff
    } else if g == max {
        2.0 + (b - r) / diff
    } else {
        4.0 + (r - g) / diff
    };
    let h = h / 6.0;
    let h = if h < 0.0 { h + 1.0 } else { h };
    // A tiny negative h rounds up to 1 above.
    if h >= 1.0 { 0.0 } else { h }
}

/// Reduces a hue to [0, 1) (NaN and infinities give NaN).
#[inline(always)]
fn wrap_hue(h: f32) -> f32 {
    let w = h - h.floor();
    // h - floor(h) can round up to 1 for tiny negative h.
    if w >= 1.0 { 0.0 } else { w }
}

/// RGB to hue, saturation, value.
pub fn rgb_to_hsv(c: [f32; 3]) -> [f32; 3] {
    let max = c[0].max(c[1]).max(c[2]);
    let min = c[0].min(c[1]).min(c[2]);
    let diff = max - min;
    let s = if max != 0.0 { diff / max } else { 0.0 };
    let h = if diff > 0.0 && s != 0.0 { hue(c, max, diff) } else { 0.0 };
    [h, s, max]
}

/// Hue, saturation, value to RGB.
pub fn hsv_to_rgb(c: [f32; 3]) -> [f32; 3] {
    let [h, s, v] = c;
    if s == 0.0 {
        return [v; 3];
    }
    let h6 = wrap_hue(h) * 6.0;
    let sector = h6.floor();
    let f = h6 - sector;
    let p = v * (1.0 - s);
    let q = v * (1.0 - s * f);
    let t = v * (1.0 - s * (1.0 - f));
    // A NaN hue gives sector 0 through the saturating cast, with NaN in f.
    match sector as i32 {
        0 => [v, t, p],
        1 => [q, v, p],
        2 => [p, v, t],
        3 => [p, q, v],
        4 => [t, p, v],
        _ => [v, p, q],
    }
}

/// RGB to hue, saturation, lightness.
pub fn rgb_to_hsl(c: [f32; 3]) -> [f32; 3] {
    let max = c[0].max(c[1]).max(c[2]);
    let min = c[0].min(c[1]).min(c[2]);
    let diff = max - min;
    let l = (max + min) * 0.5;
    if diff.is_nan() || diff <= 0.0 {
        // Grey (or NaN): no hue, no saturation. (Aqsis sets L = 0 here, which is a bug.)
        return [0.0, 0.0, l];
    }
    let s = if l <= 0.5 { diff / (max + min) } else { diff / (2.0 - max - min) };
    [hue(c, max, diff), s, l]
}

/// One channel of [`hsl_to_rgb`]: the double-hexcone profile at hue `h` (any real).
#[inline(always)]
fn hsl_channel(m1: f32, m2: f32, h: f32) -> f32 {
    let h = wrap_hue(h);
    if h < 1.0 / 6.0 {
        m1 + (m2 - m1) * h * 6.0
    } else if h < 0.5 {
        m2
    } else if h < 2.0 / 3.0 {
        m1 + (m2 - m1) * (2.0 / 3.0 - h) * 6.0
    } else {
        m1
    }
}

/// Hue, saturation, lightness to RGB.
pub fn hsl_to_rgb(c: [f32; 3]) -> [f32; 3] {
    let [h, s, l] = c;
    if s == 0.0 {
        return [l; 3];
    }
    let m2 = if l <= 0.5 { l * (1.0 + s) } else { l + s - l * s };
    let m1 = 2.0 * l - m2;
    [hsl_channel(m1, m2, h + 1.0 / 3.0), hsl_channel(m1, m2, h), hsl_channel(m1, m2, h - 1.0 / 3.0)]
}

/// Linear RGB to CIE XYZ ([`RGB_TO_XYZ`]).
#[inline]
pub fn rgb_to_xyz(c: [f32; 3]) -> [f32; 3] {
    mat_mul(&RGB_TO_XYZ, c)
}

/// CIE XYZ to linear RGB ([`XYZ_TO_RGB`]).
#[inline]
pub fn xyz_to_rgb(c: [f32; 3]) -> [f32; 3] {
    mat_mul(&XYZ_TO_RGB, c)
}

/// CIE XYZ to xyY; black gets the D65 chromaticity.
#[inline]
pub fn xyz_to_xyy(c: [f32; 3]) -> [f32; 3] {
    let sum = c[0] + c[1] + c[2];
    if sum == 0.0 {
        return [D65_XY[0], D65_XY[1], c[1]];
    }
    [c[0] / sum, c[1] / sum, c[1]]
}

/// CIE xyY to XYZ; y = 0 gives black.
#[inline]
pub fn xyy_to_xyz(c: [f32; 3]) -> [f32; 3] {
    let [x, y, lum] = c;
    if y == 0.0 {
        return [0.0; 3];
    }
    let k = lum / y;
    [x * k, lum, (1.0 - x - y) * k]
}

/// Linear RGB to CIE xyY.
#[inline]
pub fn rgb_to_xyy(c: [f32; 3]) -> [f32; 3] {
    xyz_to_xyy(rgb_to_xyz(c))
}

/// CIE xyY to linear RGB.
#[inline]
pub fn xyy_to_rgb(c: [f32; 3]) -> [f32; 3] {
    xyz_to_rgb(xyy_to_xyz(c))
}

/// RGB to NTSC YIQ ([`RGB_TO_YIQ`]).
#[inline]
pub fn rgb_to_yiq(c: [f32; 3]) -> [f32; 3] {
    mat_mul(&RGB_TO_YIQ, c)
}

/// NTSC YIQ to RGB ([`YIQ_TO_RGB`]).
#[inline]
pub fn yiq_to_rgb(c: [f32; 3]) -> [f32; 3] {
    mat_mul(&YIQ_TO_RGB, c)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const ALL: [ColorSpace; 6] = [ColorSpace::Rgb, ColorSpace::Hsv, ColorSpace::Hsl, ColorSpace::Xyz, ColorSpace::XyY, ColorSpace::Yiq];

    fn close(a: [f32; 3], b: [f32; 3], tol: f32) -> bool {
        a.iter().zip(&b).all(|(x, y)| (x - y).abs() <= tol)
    }

    #[test]
    fn names_parse_case_insensitively() {
        for s in ALL {
            assert_eq!(ColorSpace::parse(s.name()), Some(s));
            assert_eq!(ColorSpace::parse(&s.name().to_uppercase()), Some(s));
            assert_eq!(ColorSpace::parse(&s.name().to_lowercase()), Some(s));
        }
        assert_eq!(ColorSpace::parse("cmyk"), None);
        assert_eq!(ColorSpace::parse(""), None);
        assert_eq!(to_rgb("lab", [1.0; 3]), None);
        assert_eq!(from_rgb("rgbx", [1.0; 3]), None);
        assert_eq!(to_rgb("HSV", [0.0, 1.0, 1.0]), Some([1.0, 0.0, 0.0]));
    }

    #[test]
    fn hsv_known_values() {
        assert_eq!(rgb_to_hsv([1.0, 0.0, 0.0]), [0.0, 1.0, 1.0]);
        assert!(close(rgb_to_hsv([0.0, 1.0, 0.0]), [1.0 / 3.0, 1.0, 1.0], 1e-6));
        assert!(close(rgb_to_hsv([0.0, 0.0, 1.0]), [2.0 / 3.0, 1.0, 1.0], 1e-6));
        assert!(close(rgb_to_hsv([1.0, 0.0, 1.0]), [5.0 / 6.0, 1.0, 1.0], 1e-6));
        assert_eq!(rgb_to_hsv([0.5; 3]), [0.0, 0.0, 0.5]);
        assert_eq!(rgb_to_hsv([0.0; 3]), [0.0, 0.0, 0.0]);
        assert_eq!(hsv_to_rgb([0.0, 1.0, 1.0]), [1.0, 0.0, 0.0]);
        // Hue is periodic: 1 is red again, -1/3 is blue.
        assert!(close(hsv_to_rgb([1.0, 1.0, 1.0]), [1.0, 0.0, 0.0], 1e-6));
        assert!(close(hsv_to_rgb([-1.0 / 3.0, 1.0, 1.0]), [0.0, 0.0, 1.0], 1e-6));
    }

    #[test]
    fn hsl_known_values() {
        assert_eq!(rgb_to_hsl([1.0, 0.0, 0.0]), [0.0, 1.0, 0.5]);
        assert!(close(rgb_to_hsl([0.0, 0.0, 1.0]), [2.0 / 3.0, 1.0, 0.5], 1e-6));
        // A grey keeps its lightness (Aqsis zeroes it).
        assert_eq!(rgb_to_hsl([0.7; 3]), [0.0, 0.0, 0.7]);
        assert!(close(hsl_to_rgb([0.0, 1.0, 0.5]), [1.0, 0.0, 0.0], 1e-6));
        assert!(close(hsl_to_rgb([0.5, 1.0, 0.75]), [0.5, 1.0, 1.0], 1e-6));
        assert_eq!(hsl_to_rgb([0.3, 0.0, 0.25]), [0.25; 3]);
    }

    #[test]
    fn xyz_of_white_is_d65() {
        let w = rgb_to_xyz([1.0; 3]);
        assert!(close(w, [0.950_456, 1.0, 1.089_058], 1e-5), "{w:?}");
        let xy = rgb_to_xyy([1.0; 3]);
        assert!(close(xy, [0.3127, 0.3290, 1.0], 1e-5), "{xy:?}");
        assert_eq!(rgb_to_xyy([0.0; 3]), [0.3127, 0.3290, 0.0]);
        assert_eq!(xyy_to_rgb([0.3, 0.0, 0.5]), [0.0; 3]);
        // The matrices are inverses.
        for i in 0..3 {
            let mut e = [0.0; 3];
            e[i] = 1.0;
            assert!(close(xyz_to_rgb(rgb_to_xyz(e)), e, 1e-6));
            assert!(close(yiq_to_rgb(rgb_to_yiq(e)), e, 1e-6));
        }
    }

    #[test]
    fn yiq_of_white_and_primaries() {
        assert!(close(rgb_to_yiq([1.0; 3]), [1.0, 0.0, 0.0], 1e-6));
        assert!(close(rgb_to_yiq([1.0, 0.0, 0.0]), [0.299, 0.596, 0.212], 1e-7));
        assert!(close(yiq_to_rgb([1.0, 0.0, 0.0]), [1.0; 3], 0.0));
    }

    #[test]
    fn transform_goes_through_rgb() {
        let c = [0.2, 0.6, 0.9];
        let hsv = rgb_to_hsv(c);
        let hsl = transform(ColorSpace::Hsv, ColorSpace::Hsl, hsv);
        assert!(close(hsl, rgb_to_hsl(c), 1e-6));
    }

    #[test]
    fn odd_inputs_do_not_panic() {
        let odd = [f32::NAN, f32::INFINITY, f32::NEG_INFINITY, f32::MAX, -1.0, 0.0];
        for s in ALL {
            for &a in &odd {
                for c in [[a, 0.5, 0.5], [0.5, a, 0.5], [0.2, 0.7, a], [a; 3]] {
                    let _ = s.to_rgb(c);
                    let _ = s.from_rgb(c);
                }
            }
        }
    }

    proptest! {
        #[test]
        fn every_space_round_trips(c in prop::array::uniform3(0.0f32..=1.0)) {
            for s in ALL {
                let back = s.to_rgb(s.from_rgb(c));
                prop_assert!(close(back, c, 2e-5), "{:?}: {:?} -> {:?}", s, c, back);
            }
        }

        #[test]
        fn linear_spaces_round_trip_any_colour(c in prop::array::uniform3(-10.0f32..10.0)) {
            for s in [ColorSpace::Xyz, ColorSpace::Yiq] {
                let back = s.to_rgb(s.from_rgb(c));
                prop_assert!(close(back, c, 1e-4), "{:?}: {:?} -> {:?}", s, c, back);
            }
        }

        #[test]
        fn hue_stays_in_unit_interval(c in prop::array::uniform3(-2.0f32..2.0)) {
            let h = rgb_to_hsv(c)[0];
            prop_assert!((0.0..1.0).contains(&h), "{h}");
            let h = rgb_to_hsl(c)[0];
            prop_assert!((0.0..1.0).contains(&h), "{h}");
        }
    }
}
