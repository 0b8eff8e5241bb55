//! Image error metrics for accuracy-versus-time sweeps and reference comparisons: RMSE, PSNR,
//! SSIM and maximum error over linear float images, and [`load_image_linear`] for PNG, TIFF and
//! EXR files (the readers themselves are in [`crate::image_read`]).
//!
//! All metrics compare the colour channels R, G, B of premultiplied images (alpha is left out:
//! reference files often have none, and premultiplied colour already carries coverage). Values
//! are taken as they are, with a peak value of 1 for PSNR and SSIM; 8- and 16-bit files are read
//! as display values scaled to 0..1, with no gamma conversion.

use crate::image_read::FrameImage;
use std::path::{Path, PathBuf};

/// Metric and loading failures.
#[derive(Debug, thiserror::Error)]
pub enum MetricsError {
    /// The two images do not have the same size.
    #[error("image sizes differ: {0}x{1} against {2}x{3}")]
    SizeMismatch(u32, u32, u32, u32),
    /// An image has no pixels, or its pixel buffer does not match its size.
    #[error("malformed image: {width}x{height} with {pixels} pixels")]
    Malformed {
        /// Width.
        width: u32,
        /// Height.
        height: u32,
        /// Pixels held.
        pixels: usize,
    },
    /// Reading an image file failed.
    #[error("cannot read {path}: {message}")]
    Read {
        /// File.
        path: PathBuf,
        /// Why.
        message: String,
    },
}

/// All four error figures of one comparison.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImageErrors {
    /// Root mean square error over R, G, B.
    pub rmse: f64,
    /// Peak signal-to-noise ratio in dB (peak 1; infinite for identical images).
    pub psnr: f64,
    /// Mean structural similarity of luminance (1 for identical images).
    pub ssim: f64,
    /// Largest absolute difference of any R, G or B value.
    pub max_error: f64,
}

fn check(a: &FrameImage, b: &FrameImage) -> Result<(), MetricsError> {
    for img in [a, b] {
        let pixels = img.width as usize * img.height as usize;
        if pixels == 0 || img.rgba.len() != pixels {
            return Err(MetricsError::Malformed { width: img.width, height: img.height, pixels: img.rgba.len() });
        }
    }
    if (a.width, a.height) != (b.width, b.height) {
        return Err(MetricsError::SizeMismatch(a.width, a.height, b.width, b.height));
    }
    Ok(())
}

/// Mean squared error over R, G, B.
pub fn mse(a: &FrameImage, b: &FrameImage) -> Result<f64, MetricsError> {
    check(a, b)?;
    let sum: f64 = a.rgba.iter().zip(&b.rgba).map(|(p, q)| (0..3).map(|c| (f64::from(p[c]) - f64::from(q[c])).powi(2)).sum::<f64>()).sum();
    Ok(sum / (a.rgba.len() * 3) as f64)
}

/// Root mean square error over R, G, B.
pub fn rmse(a: &FrameImage, b: &FrameImage) -> Result<f64, MetricsError> {
    Ok(mse(a, b)?.sqrt())
}

/// Peak signal-to-noise ratio in dB with peak 1: `10 log10(1 / MSE)`; `+∞` for identical images.
pub fn psnr(a: &FrameImage, b: &FrameImage) -> Result<f64, MetricsError> {
    let error = mse(a, b)?;
    Ok(if error == 0.0 { f64::INFINITY } else { -10.0 * error.log10() })
}

/// Largest absolute difference of any R, G or B value.
pub fn max_error(a: &FrameImage, b: &FrameImage) -> Result<f64, MetricsError> {
    check(a, b)?;
    Ok(a.rgba.iter().zip(&b.rgba).flat_map(|(p, q)| (0..3).map(move |c| (f64::from(p[c]) - f64::from(q[c])).abs())).fold(0.0, f64::max))
}

/// Rec. 709 luminance of a linear RGB triple.
pub fn luminance(rgb: [f32; 3]) -> f64 {
    0.2126 * f64::from(rgb[0]) + 0.7152 * f64::from(rgb[1]) + 0.0722 * f64::from(rgb[2])
}

/// SSIM window side (Wang et al. 2004's sliding 8×8 window; shrunk to the image when smaller).
pub const SSIM_WINDOW: u32 = 8;
/// SSIM's `C1 = (0.01 L)²` with dynamic range `L = 1`.
pub const SSIM_C1: f64 = 0.0001;
/// SSIM's `C2 = (0.03 L)²` with `L = 1`.
pub const SSIM_C2: f64 = 0.0009;

/// SSIM of one window from its means, (population) variances and covariance.
pub fn ssim_from_stats(mean_a: f64, mean_b: f64, var_a: f64, var_b: f64, covariance: f64) -> f64 {
    ((2.0 * mean_a * mean_b + SSIM_C1) * (2.0 * covariance + SSIM_C2)) / ((mean_a * mean_a + mean_b * mean_b + SSIM_C1) * (var_a + var_b + SSIM_C2))
}

/// Summed-area table of `(w+1) × (h+1)` entries: `table[y][x]` sums values above-left of (x, y).
fn integral(values: impl Iterator<Item = f64>, w: usize, h: usize) -> Vec<f64> {
    let stride = w + 1;
    let mut table = vec![0.0; stride * (h + 1)];
    let mut values = values;
    for y in 0..h {
        let mut row_sum = 0.0;
        for x in 0..w {
            row_sum += values.next().unwrap_or(0.0);
            table[(y + 1) * stride + x + 1] = table[y * stride + x + 1] + row_sum;
        }
    }
    table
}

/// Mean structural similarity of the two images' luminance over every position of a sliding
/// [`SSIM_WINDOW`]² window (uniform weights, population statistics, stride 1). 1 for identical
/// images; lower (down to -1) as structure differs.
pub fn ssim(a: &FrameImage, b: &FrameImage) -> Result<f64, MetricsError> {
    check(a, b)?;
    let (w, h) = (a.width as usize, a.height as usize);
    let (win_w, win_h) = ((SSIM_WINDOW as usize).min(w), (SSIM_WINDOW as usize).min(h));
    let la: Vec<f64> = a.rgba.iter().map(|p| luminance([p[0], p[1], p[2]])).collect();
    let lb: Vec<f64> = b.rgba.iter().map(|p| luminance([p[0], p[1], p[2]])).collect();
    let sum_a = integral(la.iter().copied(), w, h);
    let sum_b = integral(lb.iter().copied(), w, h);
    let sum_aa = integral(la.iter().map(|v| v * v), w, h);
    let sum_bb = integral(lb.iter().map(|v| v * v), w, h);
    let sum_ab = integral(la.iter().zip(&lb).map(|(x, y)| x * y), w, h);
    let stride = w + 1;
    let window_sum =
        |table: &[f64], x: usize, y: usize| table[(y + win_h) * stride + x + win_w] - table[y * stride + x + win_w] - table[(y + win_h) * stride + x] + table[y * stride + x];
    let n = (win_w * win_h) as f64;
    let mut total = 0.0;
    let mut count = 0usize;
    for y in 0..=h - win_h {
        for x in 0..=w - win_w {
            let mean_a = window_sum(&sum_a, x, y) / n;
            let mean_b = window_sum(&sum_b, x, y) / n;
            // Cancellation in E[x²] - E[x]² can go slightly negative: clamp variances.
            let var_a = (window_sum(&sum_aa, x, y) / n - mean_a * mean_a).max(0.0);
            let var_b = (window_sum(&sum_bb, x, y) / n - mean_b * mean_b).max(0.0);
            let covariance = window_sum(&sum_ab, x, y) / n - mean_a * mean_b;
            total += ssim_from_stats(mean_a, mean_b, var_a, var_b, covariance);
            count += 1;
        }
    }
    Ok(total / count as f64)
}

/// RMSE, PSNR, SSIM and maximum error at once.
pub fn compare(a: &FrameImage, b: &FrameImage) -> Result<ImageErrors, MetricsError> {
    Ok(ImageErrors { rmse: rmse(a, b)?, psnr: psnr(a, b)?, ssim: ssim(a, b)?, max_error: max_error(a, b)? })
}

/// Reads a PNG, TIFF or EXR file into premultiplied linear RGBA: [`crate::image_read::read_image_linear`]
/// with its failure as a [`MetricsError::Read`].
pub fn load_image_linear(path: &Path) -> Result<FrameImage, MetricsError> {
    crate::image_read::read_image_linear(path).map_err(|e| MetricsError::Read { path: path.to_path_buf(), message: e.to_string() })
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn image(width: u32, height: u32, f: impl Fn(u32, u32) -> [f32; 4]) -> FrameImage {
        let rgba = (0..height).flat_map(|y| (0..width).map(move |x| (x, y))).map(|(x, y)| f(x, y)).collect();
        FrameImage { width, height, rgba, z: vec![1.0; (width * height) as usize] }
    }

    fn gray(v: f32) -> [f32; 4] {
        [v, v, v, 1.0]
    }

    #[test]
    fn image_against_itself_has_zero_error_and_infinite_psnr() {
        let a = image(13, 9, |x, y| [x as f32 / 13.0, y as f32 / 9.0, 0.3, 1.0]);
        let e = compare(&a, &a).expect("same size");
        assert_eq!((e.rmse, e.max_error), (0.0, 0.0));
        assert_eq!(e.psnr, f64::INFINITY);
        assert!((e.ssim - 1.0).abs() < 1e-12, "{}", e.ssim);
    }

    #[test]
    fn rmse_psnr_and_max_error_match_hand_computed_values() {
        let a = FrameImage { width: 2, height: 1, rgba: vec![[0.0, 0.0, 0.0, 1.0], [1.0, 1.0, 1.0, 1.0]], z: vec![] };
        let b = FrameImage { width: 2, height: 1, rgba: vec![[0.1, 0.0, 0.0, 0.0], [1.0, 1.0, 0.5, 1.0]], z: vec![] };
        // Squared differences .01 and .25 over 6 values (alpha ignored).
        let expected_mse: f64 = 0.26 / 6.0;
        assert!((rmse(&a, &b).expect("ok") - expected_mse.sqrt()).abs() < 1e-7);
        assert!((psnr(&a, &b).expect("ok") - 10.0 * (1.0 / expected_mse).log10()).abs() < 1e-5);
        assert!((max_error(&a, &b).expect("ok") - 0.5).abs() < 1e-7);
    }

    #[test]
    fn ssim_of_constant_images_is_the_luminance_term() {
        let a = image(8, 8, |_, _| gray(0.5));
        let b = image(8, 8, |_, _| gray(0.25));
        let expected = (2.0 * 0.5 * 0.25 + 0.0001) / (0.25 + 0.0625 + 0.0001);
        assert!((ssim(&a, &b).expect("ok") - expected).abs() < 1e-9);
    }

    #[test]
    fn ssim_of_checkerboard_against_flat_and_inverted() {
        // Checkerboard 0/1: mean .5, variance .25 in every 8×8 window.
        let checker = image(8, 8, |x, y| gray(((x + y) % 2) as f32));
        let flat = image(8, 8, |_, _| gray(0.5));
        let expected_flat = 0.0009 / (0.25 + 0.0009);
        assert!((ssim(&checker, &flat).expect("ok") - expected_flat).abs() < 1e-9);
        // Inverted: covariance -.25.
        let inverted = image(8, 8, |x, y| gray(1.0 - ((x + y) % 2) as f32));
        let expected_inverted = (-0.5 + 0.0009) / (0.5 + 0.0009);
        assert!((ssim(&checker, &inverted).expect("ok") - expected_inverted).abs() < 1e-9);
    }

    #[test]
    fn size_mismatch_is_a_typed_error() {
        let a = image(4, 4, |_, _| gray(0.0));
        let b = image(4, 5, |_, _| gray(0.0));
        for result in [rmse(&a, &b), psnr(&a, &b), ssim(&a, &b), max_error(&a, &b)] {
            assert!(matches!(result, Err(MetricsError::SizeMismatch(4, 4, 4, 5))));
        }
        let broken = FrameImage { width: 3, height: 3, rgba: vec![[0.0; 4]; 2], z: vec![] };
        assert!(matches!(rmse(&broken, &broken), Err(MetricsError::Malformed { .. })));
    }

    #[test]
    fn missing_file_is_a_read_error_naming_it() {
        let err = load_image_linear(Path::new("/nonexistent/x.png")).expect_err("missing");
        assert!(err.to_string().contains("/nonexistent/x.png"));
    }

    /// SSIM computed window by window, directly from the definition.
    fn naive_ssim(a: &FrameImage, b: &FrameImage) -> f64 {
        let (w, h) = (a.width as usize, a.height as usize);
        let (ww, wh) = (8.min(w), 8.min(h));
        let lum = |img: &FrameImage, x: usize, y: usize| {
            let p = img.rgba[y * w + x];
            luminance([p[0], p[1], p[2]])
        };
        let mut total = 0.0;
        let mut count = 0.0;
        for y0 in 0..=h - wh {
            for x0 in 0..=w - ww {
                let coords: Vec<(usize, usize)> = (y0..y0 + wh).flat_map(|y| (x0..x0 + ww).map(move |x| (x, y))).collect();
                let n = coords.len() as f64;
                let ma = coords.iter().map(|&(x, y)| lum(a, x, y)).sum::<f64>() / n;
                let mb = coords.iter().map(|&(x, y)| lum(b, x, y)).sum::<f64>() / n;
                let va = coords.iter().map(|&(x, y)| (lum(a, x, y) - ma).powi(2)).sum::<f64>() / n;
                let vb = coords.iter().map(|&(x, y)| (lum(b, x, y) - mb).powi(2)).sum::<f64>() / n;
                let cov = coords.iter().map(|&(x, y)| (lum(a, x, y) - ma) * (lum(b, x, y) - mb)).sum::<f64>() / n;
                total += ssim_from_stats(ma, mb, va, vb, cov);
                count += 1.0;
            }
        }
        total / count
    }

    proptest! {
        #[test]
        fn sliding_ssim_matches_the_definition(
            w in 1u32..14, h in 1u32..14, seed_a in proptest::collection::vec(0.0f32..1.0, 196), seed_b in proptest::collection::vec(0.0f32..1.0, 196),
        ) {
            let a = image(w, h, |x, y| gray(seed_a[(y * 14 + x) as usize]));
            let b = image(w, h, |x, y| [seed_b[(y * 14 + x) as usize], 0.2, 0.9, 1.0]);
            let fast = ssim(&a, &b).expect("ok");
            prop_assert!((fast - naive_ssim(&a, &b)).abs() < 1e-9);
            prop_assert!((-1.0..=1.0 + 1e-12).contains(&fast));
            prop_assert!(rmse(&a, &b).expect("ok") <= max_error(&a, &b).expect("ok") + 1e-12);
        }
    }
}
