//! 2-D bakes: what RSL `bake(file, s, t, value)` writes (BMRT's and Aqsis's shadeop) and
//! `reyes maketexture --bake N` turns into a texture (as Aqsis's `teqser -bake=N` does).
//!
//! - **The file** is Aqsis's text bake format, so either renderer's tools read the other's: a
//!   line `Aqsis bake file`, a line with the value's width (1 for a float, 3 for a colour, point,
//!   vector or normal), then one line per sample, `s t v…`, numbers separated by spaces. We
//!   write each number in its shortest exact decimal form. A frame's samples are sorted by their
//!   floats' bits and exact repeats dropped before the file is written once, at the frame's end
//!   (so the file is the same bytes whatever the threads or bucket order); Aqsis appends as
//!   samples come and empties the file on a process's first bake.
//! - **The texture** ([`bake_to_image`]): N×N texels, channels as the file's width. Each sample
//!   falls on texel `(⌊s·(N−1)⌋, ⌊t·(N−1)⌋)` (t = 0 the top row) and spreads over the texels
//!   whose centres lie within 4 texels of it, Aqsis's disk filter of width 8; a texel is the mean
//!   of the samples reaching it, 0 where none does. When some s or t lies outside [0, 1], each
//!   axis is first stretched from its least to its greatest value onto [0, 1], as Aqsis does.
//!   (Aqsis centres its disk half a texel up-left and skips the disk's last row; we centre it.)

use super::TextureError;
use crate::image_read::{ChannelImage, SampleDepth};
use std::path::Path;

/// The first line of a bake file.
pub const HEADER: &str = "Aqsis bake file";
/// The widest value a bake file may hold.
pub const MAX_WIDTH: usize = 16;
/// The disk a sample spreads over, in texels (Aqsis's filter width of 8, halved).
const SPREAD_RADIUS: i64 = 4;

/// Samples of one bake file: `2 + width` floats each (s, t, the value).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Bake2d {
    /// Floats per value.
    pub width: usize,
    /// The samples, `2 + width` floats each.
    pub data: Vec<f32>,
}

impl Bake2d {
    /// The file's text (see the module docs).
    pub fn to_text(&self) -> String {
        use std::fmt::Write;
        let mut out = format!("{HEADER}\n{}\n", self.width);
        for row in self.data.chunks_exact(2 + self.width) {
            for v in row {
                let _ = write!(out, "{v} ");
            }
            out.push('\n');
        }
        out
    }

    /// Reads a bake file's text; `path` names it in errors.
    pub fn from_text(text: &str, path: &Path) -> Result<Bake2d, TextureError> {
        let bad = |message: String| TextureError::Read { path: path.to_path_buf(), message };
        let mut lines = text.lines();
        if lines.next().map(str::trim) != Some(HEADER) {
            return Err(bad(format!("not a bake file (its first line is not \"{HEADER}\")")));
        }
        let width: usize = lines
            .next()
            .and_then(|l| l.trim().parse().ok())
            .filter(|w| (1..=MAX_WIDTH).contains(w))
            .ok_or_else(|| bad(format!("line 2 is not a value width from 1 to {MAX_WIDTH}")))?;
        let mut data = Vec::new();
        for (k, line) in lines.enumerate() {
            if line.trim().is_empty() {
                continue;
            }
            let start = data.len();
            for word in line.split_whitespace() {
                data.push(word.parse::<f32>().map_err(|_| bad(format!("line {}: \"{word}\" is not a number", k + 3)))?);
            }
            if data.len() - start != 2 + width {
                return Err(bad(format!("line {}: {} numbers where s, t and {width} values make {}", k + 3, data.len() - start, 2 + width)));
            }
        }
        Ok(Bake2d { width, data })
    }

    /// Writes the file atomically (beside its name, then renamed).
    pub fn write(&self, path: &Path) -> Result<(), TextureError> {
        let err = |e: std::io::Error| TextureError::Write { path: path.to_path_buf(), message: e.to_string() };
        let text = self.to_text();
        crate::staged::write_then_rename(path, |partial| std::fs::write(partial, &text).map_err(err), err)
    }

    /// Reads a file.
    pub fn read(path: &Path) -> Result<Bake2d, TextureError> {
        let text = std::fs::read_to_string(path).map_err(|e| TextureError::Read { path: path.to_path_buf(), message: e.to_string() })?;
        Bake2d::from_text(&text, path)
    }
}

/// The `size`×`size` image of a bake's samples (see the module docs).
pub fn bake_to_image(bake: &Bake2d, size: u32) -> ChannelImage {
    let w = bake.width.max(1);
    let n = size.max(1) as usize;
    let rows: Vec<&[f32]> = bake.data.chunks_exact(2 + bake.width).filter(|r| r[0].is_finite() && r[1].is_finite()).collect();
    let range = |k: usize| rows.iter().fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), r| (lo.min(r[k]), hi.max(r[k])));
    let (s_range, t_range) = (range(0), range(1));
    let inside = |(lo, hi): (f32, f32)| lo >= 0.0 && hi <= 1.0;
    let stretch = !(inside(s_range) && inside(t_range));
    let place = |v: f32, (lo, hi): (f32, f32)| {
        let v = if !stretch {
            v
        } else if hi > lo {
            (v - lo) / (hi - lo)
        } else {
            v.abs().min(1.0)
        };
        (v.clamp(0.0, 1.0) * (n - 1) as f32) as i64
    };
    let mut sums = vec![0.0f64; n * n * w];
    let mut counts = vec![0u32; n * n];
    for r in &rows {
        let (x, y) = (place(r[0], s_range), place(r[1], t_range));
        for j in (y - SPREAD_RADIUS).max(0)..=(y + SPREAD_RADIUS).min(n as i64 - 1) {
            for i in (x - SPREAD_RADIUS).max(0)..=(x + SPREAD_RADIUS).min(n as i64 - 1) {
                if (i - x).pow(2) + (j - y).pow(2) >= SPREAD_RADIUS * SPREAD_RADIUS {
                    continue;
                }
                let texel = j as usize * n + i as usize;
                counts[texel] += 1;
                for c in 0..w {
                    sums[texel * w + c] += f64::from(r[2 + c]);
                }
            }
        }
    }
    let data = sums.iter().enumerate().map(|(k, s)| if counts[k / w] > 0 { (s / f64::from(counts[k / w])) as f32 } else { 0.0 }).collect();
    ChannelImage { width: n as u32, height: n as u32, channels: w, depth: SampleDepth::F32, data }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn the_text_round_trips_exactly() {
        let b = Bake2d { width: 3, data: vec![0.25, 0.5, 1.0, 0.1, 1e-7, 0.75, 0.125, -2.5, 3.0, 1.0 / 3.0] };
        let text = b.to_text();
        assert!(text.starts_with("Aqsis bake file\n3\n0.25 0.5 1 0.1 0.0000001 \n"), "{text}");
        assert_eq!(Bake2d::from_text(&text, Path::new("x.bake")).unwrap(), b);
    }

    #[test]
    fn bad_bake_files_are_refused_naming_the_file_and_line() {
        for (text, want) in [
            ("hello\n1\n", "not a bake file"),
            ("Aqsis bake file\n0\n", "line 2"),
            ("Aqsis bake file\n1\n0 0 1\n0 1\n", "line 4: 2 numbers"),
            ("Aqsis bake file\n1\n0 x 1\n", "line 3: \"x\""),
        ] {
            let e = Bake2d::from_text(text, Path::new("in.bake")).unwrap_err().to_string();
            assert!(e.contains("in.bake") && e.contains(want), "{e} (wanted {want})");
        }
    }

    #[test]
    fn texels_are_the_mean_of_the_samples_reaching_them_and_zero_elsewhere() {
        // Two samples 5 texels apart on a 16×16 image: alone near each, their mean between.
        let b = Bake2d { width: 1, data: vec![0.0, 0.0, 1.0, 5.5 / 15.0, 0.0, 3.0] };
        let img = bake_to_image(&b, 16);
        assert_eq!((img.width, img.height, img.channels), (16, 16, 1));
        let at = |x: usize, y: usize| img.data[y * 16 + x];
        assert_eq!(at(0, 3), 1.0, "only the first reaches (0, 3)");
        assert_eq!(at(2, 0), 2.0, "both reach (2, 0)");
        assert_eq!(at(8, 0), 3.0, "only the second reaches (8, 0)");
        assert_eq!(at(12, 12), 0.0, "none reaches (12, 12)");
        // Out of [0, 1]: stretched onto it.
        let far = Bake2d { width: 1, data: vec![-10.0, 0.0, 1.0, 10.0, 20.0, 2.0] };
        let img = bake_to_image(&far, 16);
        assert_eq!(img.data[0], 1.0);
        assert_eq!(img.data[16 * 16 - 1], 2.0);
    }
}
