//! Timing one setting: K in-process renders, the fastest kept, with wall time, process CPU time
//! (`/proc/self/stat`), work counters and peak resident memory (VmHWM, reset before each render
//! through `/proc/self/clear_refs`).

use anyhow::{Result, anyhow};
use reyes_core::metrics::ImageErrors;
use reyes_core::output::FrameImage;
use reyes_core::render::frame::Keep;
use reyes_core::render::local::{LocalOptions, render_frame};
use reyes_core::scene::Frame;
use std::time::Instant;

/// What one setting cost, and its error against the reference.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Measurement {
    /// Wall-clock seconds of the render (parsing excluded).
    pub wall_seconds: f64,
    /// Process CPU seconds (user + system, all threads) during the render.
    pub cpu_seconds: f64,
    /// Micropolygons shaded.
    pub micropolygons: u64,
    /// Pixel samples taken: image pixels × PixelSamples (the renderer's own sample counter is
    /// not filled in yet).
    pub samples: u64,
    /// Peak resident memory during the render, in bytes (0 when unknown).
    pub peak_rss_bytes: u64,
    /// Error against the reference.
    pub errors: ImageErrors,
}

/// One render's image and costs (errors not yet computed: zero).
pub struct Run {
    /// The image after exposure and imager, unquantized.
    pub image: FrameImage,
    /// Costs; `errors` is left at zero.
    pub measurement_base: Measurement,
}

/// Linux reports `/proc` times in USER_HZ ticks, fixed at 100 per second for user space.
const USER_HZ: f64 = 100.0;

/// Process CPU seconds (utime + stime), if `/proc/self/stat` is readable.
pub fn cpu_seconds() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // The command name may hold spaces and parentheses: fields are counted after the last ')'.
    let rest = &stat[stat.rfind(')')? + 1..];
    let fields: Vec<&str> = rest.split_whitespace().collect();
    // Fields 14 and 15 of stat(5); the first field after ')' is field 3.
    let utime: f64 = fields.get(11)?.parse().ok()?;
    let stime: f64 = fields.get(12)?.parse().ok()?;
    Some((utime + stime) / USER_HZ)
}

/// Resets the peak resident set size (VmHWM) to the current one. Best effort: without
/// permission the peak covers the whole process so far.
pub fn reset_peak_rss() {
    if let Err(e) = std::fs::write("/proc/self/clear_refs", "5") {
        tracing::debug!("cannot reset VmHWM: {e}");
    }
}

/// Runs one render of `frame`, timed.
pub fn render_once(frame: &Frame, threads: usize) -> Result<Run> {
    let prims = frame.prims.clone();
    reset_peak_rss();
    let cpu_before = cpu_seconds();
    let start = Instant::now();
    // The sweep measures error on the linear float image and writes no display files.
    let opts = LocalOptions { threads, keep: Keep::FloatImage, ..Default::default() };
    let result = render_frame(&frame.setup, prims, &opts, &|_, _| {}).map_err(|e| anyhow!("frame {}: {e}", frame.setup.frame))?;
    let mut image = result.assembly.image.unwrap_or_default();
    reyes_core::output::apply_exposure_and_background(&mut image, &frame.setup.pixel_transform());
    let wall_seconds = start.elapsed().as_secs_f64();
    let cpu_seconds = match (cpu_before, cpu_seconds()) {
        (Some(a), Some(b)) => b - a,
        _ => f64::NAN,
    };
    let peak_rss_bytes = crate::render::peak_rss_bytes().unwrap_or(0);
    let measurement_base = Measurement {
        wall_seconds,
        cpu_seconds,
        micropolygons: result.stats.micropolygons,
        samples: u64::from(image.width) * u64::from(image.height) * u64::from(frame.setup.hider.samples_x) * u64::from(frame.setup.hider.samples_y),
        peak_rss_bytes,
        errors: ImageErrors { rmse: 0.0, psnr: 0.0, ssim: 0.0, max_error: 0.0 },
    };
    Ok(Run { image, measurement_base })
}

/// Renders `repeat` times and keeps the fastest run (all runs of a setting render the same
/// image: sample positions are seeded per frame).
pub fn measure(frame: &Frame, threads: usize, repeat: u32) -> Result<Run> {
    let mut best = render_once(frame, threads)?;
    for _ in 1..repeat {
        let run = render_once(frame, threads)?;
        if run.measurement_base.wall_seconds < best.measurement_base.wall_seconds {
            best = run;
        }
    }
    Ok(best)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cpu_seconds_grow_with_work() {
        let before = cpu_seconds().expect("linux /proc");
        let start = Instant::now();
        let mut x = 0u64;
        // Spin until the process has used 50 ms of CPU (the machine may be loaded: allow 20 s).
        while cpu_seconds().expect("linux /proc") < before + 0.05 && start.elapsed().as_secs() < 20 {
            for _ in 0..10_000 {
                x = x.wrapping_mul(6364136223846793005).wrapping_add(std::hint::black_box(1));
            }
        }
        std::hint::black_box(x);
        assert!(cpu_seconds().expect("linux /proc") >= before + 0.05);
    }

    #[test]
    fn peak_rss_is_known_after_reset() {
        reset_peak_rss();
        let peak = crate::render::peak_rss_bytes().expect("linux /proc");
        assert!(peak > 0);
    }
}
