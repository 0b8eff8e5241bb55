//! Thumbnails and the contact sheet: every measured image, small, with its settings. The SVG
//! embeds the thumbnails as base64 PNG under their labels; the PNG version is the same grid with
//! the same labels (drawn with the built-in font), in the same order as `sweep.csv`.

use anyhow::{Context, Result, anyhow};
use base64::Engine;
use reyes_core::output::FrameImage;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Largest thumbnail edge in pixels.
pub const THUMB_MAX: u32 = 200;

/// One cell of the sheet.
#[derive(Clone, Debug)]
pub struct Thumb {
    /// The thumbnail PNG.
    pub path: PathBuf,
    /// Label lines.
    pub lines: Vec<String>,
}

/// The image shrunk (box filter) to fit `max` pixels, as 8-bit RGB over black. Colour is the
/// renderer's output after exposure, clamped to 0..1, with no further transfer curve.
pub fn thumbnail(img: &FrameImage, max: u32) -> image::RgbImage {
    let scale = (img.width.max(img.height) as f64 / f64::from(max.max(1))).max(1.0);
    let tw = ((f64::from(img.width) / scale).round() as u32).max(1);
    let th = ((f64::from(img.height) / scale).round() as u32).max(1);
    let mut out = image::RgbImage::new(tw, th);
    for ty in 0..th {
        let y0 = (f64::from(ty) * scale) as u32;
        let y1 = (((f64::from(ty + 1)) * scale) as u32).clamp(y0 + 1, img.height);
        for tx in 0..tw {
            let x0 = (f64::from(tx) * scale) as u32;
            let x1 = (((f64::from(tx + 1)) * scale) as u32).clamp(x0 + 1, img.width);
            let mut sum = [0f64; 3];
            for y in y0..y1 {
                for x in x0..x1 {
                    let p = img.rgba[(y * img.width + x) as usize];
                    for c in 0..3 {
                        sum[c] += f64::from(p[c]);
                    }
                }
            }
            let n = f64::from((x1 - x0) * (y1 - y0));
            let q = |v: f64| ((v / n).clamp(0.0, 1.0) * 255.0).round() as u8;
            out.put_pixel(tx, ty, image::Rgb([q(sum[0]), q(sum[1]), q(sum[2])]));
        }
    }
    out
}

/// Writes the thumbnail of `img` as PNG.
pub fn save_thumbnail(img: &FrameImage, path: &Path, max: u32) -> Result<()> {
    thumbnail(img, max).save_with_format(path, image::ImageFormat::Png).with_context(|| format!("cannot write {}", path.display()))
}

/// Columns of the sheet.
const COLUMNS: usize = 5;
/// Label line height (SVG units = pixels).
const LINE: u32 = 14;

fn cell_size(thumbs: &[(image::RgbImage, &Thumb)]) -> (u32, u32) {
    let w = thumbs.iter().map(|(i, _)| i.width()).max().unwrap_or(1);
    let h = thumbs.iter().map(|(i, _)| i.height()).max().unwrap_or(1);
    (w.max(230) + 10, h + 10)
}

/// Loads the thumbnails; a missing or unreadable one is left out with a warning (a resumed
/// folder may have lost them) rather than failing the whole sweep.
fn load(thumbs: &[Thumb]) -> Vec<(image::RgbImage, &Thumb)> {
    thumbs
        .iter()
        .filter_map(|t| match image::open(&t.path) {
            Ok(img) => Some((img.to_rgb8(), t)),
            Err(e) => {
                tracing::warn!(path = %t.path.display(), "contact sheet: thumbnail left out: {e}");
                None
            }
        })
        .collect()
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;")
}

/// Writes the labelled SVG contact sheet.
pub fn write_svg(path: &Path, thumbs: &[Thumb]) -> Result<()> {
    let cells = load(thumbs);
    let (cw, ch) = cell_size(&cells);
    let label_h = LINE * cells.iter().map(|(_, t)| t.lines.len() as u32).max().unwrap_or(0) + 6;
    let rows = cells.len().div_ceil(COLUMNS) as u32;
    let (w, h) = (cw * COLUMNS.min(cells.len().max(1)) as u32, (ch + label_h) * rows.max(1));
    let mut svg = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{h}\" font-family=\"sans-serif\" font-size=\"11\">\n<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n"
    );
    for (k, (img, t)) in cells.iter().enumerate() {
        let (x, y) = ((k % COLUMNS) as u32 * cw + 5, (k / COLUMNS) as u32 * (ch + label_h) + 5);
        let mut png = Vec::new();
        img.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png).map_err(|e| anyhow!("thumbnail encode: {e}"))?;
        let data = base64::engine::general_purpose::STANDARD.encode(&png);
        writeln!(svg, "<image x=\"{x}\" y=\"{y}\" width=\"{}\" height=\"{}\" href=\"data:image/png;base64,{data}\"/>", img.width(), img.height())?;
        for (n, line) in t.lines.iter().enumerate() {
            writeln!(svg, "<text x=\"{x}\" y=\"{}\">{}</text>", y + img.height() + LINE * (n as u32 + 1), escape(line))?;
        }
    }
    svg.push_str("</svg>\n");
    std::fs::write(path, svg).with_context(|| format!("cannot write {}", path.display()))
}

/// Writes the PNG contact sheet: the SVG's layout and labels (same order as the CSV).
pub fn write_png(path: &Path, thumbs: &[Thumb]) -> Result<()> {
    use plotters::prelude::*;
    super::font::register()?;
    let cells = load(thumbs);
    let (cw, ch) = cell_size(&cells);
    let label_h = LINE * cells.iter().map(|(_, t)| t.lines.len() as u32).max().unwrap_or(0) + 6;
    let rows = cells.len().div_ceil(COLUMNS).max(1) as u32;
    let (w, h) = (cw * COLUMNS.min(cells.len().max(1)) as u32, (ch + label_h) * rows);
    let mut sheet = image::RgbImage::from_pixel(w, h, image::Rgb([255, 255, 255]));
    let origin = |k: usize| ((k % COLUMNS) as u32 * cw + 5, (k / COLUMNS) as u32 * (ch + label_h) + 5);
    for (k, (img, _)) in cells.iter().enumerate() {
        let (x, y) = origin(k);
        image::imageops::replace(&mut sheet, img, i64::from(x), i64::from(y));
    }
    {
        let raw: &mut [u8] = &mut sheet;
        let root = BitMapBackend::with_buffer(raw, (w, h)).into_drawing_area();
        let style = TextStyle::from((super::font::FAMILY, 11).into_font())
            .color(&BLACK)
            .pos(plotters::style::text_anchor::Pos::new(plotters::style::text_anchor::HPos::Left, plotters::style::text_anchor::VPos::Bottom));
        for (k, (img, t)) in cells.iter().enumerate() {
            let (x, y) = origin(k);
            for (n, line) in t.lines.iter().enumerate() {
                // Baseline positions as in the SVG (text `y` is the baseline there).
                let baseline = y + img.height() + LINE * (n as u32 + 1);
                root.draw_text(line, &style, (x as i32, baseline as i32)).map_err(|e| anyhow!("contact sheet text: {e}"))?;
            }
        }
        root.present().map_err(|e| anyhow!("contact sheet: {e}"))?;
    }
    sheet.save_with_format(path, image::ImageFormat::Png).with_context(|| format!("cannot write {}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn thumbnail_averages_blocks_and_fits_the_limit() {
        // 4×2 image: left half white, right half black; shrunk to 2×1.
        let rgba = (0..8).map(|k| if k % 4 < 2 { [1.0, 1.0, 1.0, 1.0] } else { [0.0, 0.0, 0.0, 1.0] }).collect();
        let img = FrameImage { width: 4, height: 2, rgba, z: vec![] };
        let t = thumbnail(&img, 2);
        assert_eq!(t.dimensions(), (2, 1));
        assert_eq!(t.get_pixel(0, 0).0, [255, 255, 255]);
        assert_eq!(t.get_pixel(1, 0).0, [0, 0, 0]);
        // Small images are not enlarged.
        assert_eq!(thumbnail(&img, 200).dimensions(), (4, 2));
    }

    #[test]
    fn contact_sheet_svg_embeds_every_thumbnail_with_its_label_and_skips_missing_ones() {
        let dir = tempfile::tempdir().expect("tmp");
        let img = FrameImage { width: 8, height: 6, rgba: vec![[0.5, 0.2, 0.1, 1.0]; 48], z: vec![] };
        let mut thumbs = Vec::new();
        for k in 0..7 {
            let p = dir.path().join(format!("t{k}.png"));
            save_thumbnail(&img, &p, THUMB_MAX).expect("thumb");
            thumbs.push(Thumb { path: p, lines: vec![format!("setting <{k}>")] });
        }
        // A lost thumbnail is left out, not fatal.
        thumbs.push(Thumb { path: dir.path().join("missing.png"), lines: vec!["gone".into()] });
        write_svg(&dir.path().join("s.svg"), &thumbs).expect("svg");
        write_png(&dir.path().join("s.png"), &thumbs).expect("png");
        let svg = std::fs::read_to_string(dir.path().join("s.svg")).expect("read");
        assert_eq!(svg.matches("data:image/png;base64,").count(), 7);
        assert!(svg.contains("setting &lt;6&gt;") && !svg.contains("gone"));
        let png = image::open(dir.path().join("s.png")).expect("decodes").to_rgb8();
        assert!(png.width() >= 5 * 8 && png.height() >= 2 * 6);
        // Label text under the first thumbnail (at y 5..11): dark glyph pixels in the label band.
        let dark = (12..5 + 6 + LINE + 4).flat_map(|y| (0..200).map(move |x| (x, y))).filter(|&(x, y)| png.get_pixel(x, y).0.iter().all(|&c| c < 110)).count();
        assert!(dark > 20, "label glyphs under the first thumbnail: {dark} dark pixels");
    }
}
