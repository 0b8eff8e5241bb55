//! Error-versus-time plots: one series per knob on log–log axes, the Pareto front (no other
//! setting is both faster and more accurate) drawn as a black staircase with ringed points.
//!
//! The SVG and the PNG carry the same title, axis labels and legend: the PNG's text is drawn
//! with the built-in font ([`super::font`]).

use anyhow::{Result, anyhow};
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::Path;

/// One measured setting on the plot.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Point {
    /// Render time in seconds (wall or CPU: see [`TimeAxis`]).
    pub seconds: f64,
    /// RMSE against the reference.
    pub rmse: f64,
}

/// A named series of points, in the order the knob was varied.
#[derive(Clone, Debug, PartialEq)]
pub struct Series {
    /// Series (knob) name.
    pub name: String,
    /// Points.
    pub points: Vec<Point>,
}

/// Indices of the Pareto-optimal points (minimal time and RMSE: no other point is at least as
/// good on both and better on one), sorted by time.
pub fn pareto_front(points: &[Point]) -> Vec<usize> {
    let dominated = |i: usize| {
        let p = points[i];
        points.iter().any(|q| q.seconds <= p.seconds && q.rmse <= p.rmse && (q.seconds < p.seconds || q.rmse < p.rmse))
    };
    let mut front: Vec<usize> = (0..points.len()).filter(|&i| !dominated(i)).collect();
    front.sort_by(|&a, &b| points[a].seconds.total_cmp(&points[b].seconds).then(a.cmp(&b)));
    // Exact duplicates are all non-dominated: keep one of each.
    front.dedup_by(|a, b| points[*a] == points[*b]);
    front
}

/// Smallest RMSE drawn: log axes cannot show zero.
const RMSE_FLOOR: f64 = 1e-6;

fn bounds(series: &[Series]) -> ((f64, f64), (f64, f64)) {
    let all = series.iter().flat_map(|s| s.points.iter());
    let (mut t0, mut t1, mut e0, mut e1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    for p in all {
        t0 = t0.min(p.seconds.max(1e-6));
        t1 = t1.max(p.seconds.max(1e-6));
        e0 = e0.min(p.rmse.max(RMSE_FLOOR));
        e1 = e1.max(p.rmse.max(RMSE_FLOOR));
    }
    if !t0.is_finite() {
        return ((0.01, 1.0), (0.001, 1.0));
    }
    // A margin of a fifth of a decade around the data, widened to whole decades when it would
    // hold fewer than two powers of ten: a log axis labels only those.
    let pad = 10f64.powf(0.2);
    (whole_decades(t0 / pad, t1 * pad), whole_decades(e0 / pad, e1 * pad))
}

/// `(lo, hi)`, or the decades enclosing it when it contains fewer than two powers of ten.
fn whole_decades(lo: f64, hi: f64) -> (f64, f64) {
    let (a, b) = (lo.log10().ceil(), hi.log10().floor());
    if b > a { (lo, hi) } else { (10f64.powf(lo.log10().floor()), 10f64.powf(hi.log10().ceil().max(lo.log10().floor() + 1.0))) }
}

fn colour(i: usize) -> RGBColor {
    let c = Palette99::pick(i).to_rgba();
    RGBColor(c.0, c.1, c.2)
}

/// Which time the plots use.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum TimeAxis {
    /// Process CPU seconds: what the render costs, little disturbed by other load on the machine.
    Cpu,
    /// Wall-clock seconds (fastest of K).
    Wall,
}

impl TimeAxis {
    /// The axis description.
    pub fn describe(self) -> &'static str {
        match self {
            TimeAxis::Cpu => "render CPU time (s, user+system, fastest run of K)",
            TimeAxis::Wall => "render wall time (s, fastest of K)",
        }
    }
}

fn draw<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, title: &str, axis: TimeAxis, series: &[Series]) -> Result<()>
where
    DB::ErrorType: 'static,
{
    super::font::register()?;
    let err = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow!("plot: {e}");
    root.fill(&WHITE).map_err(err)?;
    let ((t0, t1), (e0, e1)) = bounds(series);
    let mut builder = ChartBuilder::on(root);
    builder.margin(20);
    builder.caption(title, (super::font::FAMILY, 22)).x_label_area_size(45).y_label_area_size(70);
    let mut chart = builder.build_cartesian_2d((t0..t1).log_scale(), (e0..e1).log_scale()).map_err(err)?;
    let mut mesh = chart.configure_mesh();
    mesh.label_style((super::font::FAMILY, 12))
        .axis_desc_style((super::font::FAMILY, 14))
        .x_desc(axis.describe())
        .y_desc("RMSE against the reference (linear)")
        .x_label_formatter(&|v| format!("{v:.3}"))
        .y_label_formatter(&|v| format!("{v:.0e}"));
    mesh.draw().map_err(err)?;
    for (i, s) in series.iter().enumerate() {
        let c = colour(i);
        let pts: Vec<(f64, f64)> = s.points.iter().map(|p| (p.seconds.max(1e-6), p.rmse.max(RMSE_FLOOR))).collect();
        // The grid is a cloud, not a curve: points only. Knob series are joined in knob order.
        if s.name != super::GRID_SERIES && pts.len() > 1 {
            chart.draw_series(LineSeries::new(pts.clone(), c.stroke_width(2))).map_err(err)?;
        }
        let drawn = chart.draw_series(pts.iter().map(|&p| Circle::new(p, 4, c.filled()))).map_err(err)?;
        drawn.label(s.name.clone()).legend(move |(x, y)| Circle::new((x + 10, y), 5, c.filled()));
    }
    let all: Vec<Point> = series.iter().flat_map(|s| s.points.iter().copied()).collect();
    let front: Vec<(f64, f64)> = pareto_front(&all).into_iter().map(|i| (all[i].seconds.max(1e-6), all[i].rmse.max(RMSE_FLOOR))).collect();
    // Staircase: from each front point right to the next one's time, then down.
    let mut stairs = Vec::new();
    for (k, &p) in front.iter().enumerate() {
        stairs.push(p);
        if let Some(&next) = front.get(k + 1) {
            stairs.push((next.0, p.1));
        }
    }
    if stairs.len() > 1 {
        chart.draw_series(LineSeries::new(stairs, BLACK.stroke_width(1))).map_err(err)?;
    }
    let rings = chart.draw_series(front.iter().map(|&p| Circle::new(p, 8, BLACK.stroke_width(2)))).map_err(err)?;
    rings.label("Pareto front").legend(|(x, y)| Circle::new((x + 10, y), 6, BLACK.stroke_width(2)));
    chart
        .configure_series_labels()
        .label_font((super::font::FAMILY, 13))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .position(SeriesLabelPosition::UpperRight)
        .draw()
        .map_err(err)?;
    root.present().map_err(err)?;
    Ok(())
}

/// Plot size in pixels.
pub const PLOT_SIZE: (u32, u32) = (960, 640);

/// Writes the SVG plot.
pub fn write_svg(path: &Path, scene: &str, axis: TimeAxis, series: &[Series]) -> Result<()> {
    let root = SVGBackend::new(path, PLOT_SIZE).into_drawing_area();
    draw(&root, &format!("{scene}: error against time"), axis, series)
}

/// Writes the PNG plot (the same as the SVG, text included).
pub fn write_png(path: &Path, scene: &str, axis: TimeAxis, series: &[Series]) -> Result<()> {
    let (w, h) = PLOT_SIZE;
    let mut buf = vec![0u8; w as usize * h as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut buf, PLOT_SIZE).into_drawing_area();
        draw(&root, &format!("{scene}: error against time"), axis, series)?;
    }
    let img = image::RgbImage::from_raw(w, h, buf).ok_or_else(|| anyhow!("plot buffer size"))?;
    img.save_with_format(path, image::ImageFormat::Png).map_err(|e| anyhow!("cannot write {}: {e}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p(t: f64, e: f64) -> Point {
        Point { seconds: t, rmse: e }
    }

    #[test]
    fn narrow_ranges_widen_to_whole_decades_so_the_log_axes_get_labels() {
        // The crack sweep's times: 0.50 to 0.54 s, padded, hold no power of ten.
        assert_eq!(whole_decades(0.316, 0.855), (0.1, 1.0));
        assert_eq!(whole_decades(1.0, 5.0), (1.0, 10.0));
        assert_eq!(whole_decades(0.5, 20.0), (0.5, 20.0), "two powers of ten inside: kept");
        let ((t0, t1), (e0, e1)) = bounds(&[Series { name: "s".into(), points: vec![p(0.50, 0.00119), p(0.54, 0.00118)] }]);
        for (lo, hi) in [(t0, t1), (e0, e1)] {
            let powers = (lo.log10().ceil() as i32..=hi.log10().floor() as i32).count();
            assert!(powers >= 2, "({lo}, {hi}) holds {powers} powers of ten");
        }
    }

    #[test]
    fn pareto_front_keeps_only_undominated_points_in_time_order() {
        let pts = [p(1.0, 0.1), p(2.0, 0.05), p(2.5, 0.07), p(0.5, 0.3), p(3.0, 0.01), p(3.0, 0.02)];
        assert_eq!(pareto_front(&pts), vec![3, 0, 1, 4]);
    }

    #[test]
    fn pareto_front_of_duplicates_keeps_one() {
        let pts = [p(1.0, 0.1), p(1.0, 0.1)];
        assert_eq!(pareto_front(&pts), vec![0]);
    }

    #[test]
    fn svg_and_png_plots_are_written() {
        let dir = tempfile::tempdir().expect("tmp");
        let series = vec![
            Series { name: "shading_rate".into(), points: vec![p(0.1, 0.05), p(0.3, 0.02)] },
            Series { name: super::super::GRID_SERIES.into(), points: vec![p(0.2, 0.04), p(0.5, 0.0)] },
        ];
        write_svg(&dir.path().join("a.svg"), "scene.rib", TimeAxis::Cpu, &series).expect("svg");
        write_png(&dir.path().join("a.png"), "scene.rib", TimeAxis::Cpu, &series).expect("png");
        let svg = std::fs::read_to_string(dir.path().join("a.svg")).expect("read");
        assert!(svg.contains("Pareto front") && svg.contains("shading_rate"));
        let png = image::open(dir.path().join("a.png")).expect("png decodes");
        assert_eq!((png.width(), png.height()), PLOT_SIZE);
    }

    /// Dark pixels in a band of rows: text and lines drawn there.
    fn ink(img: &image::RgbImage, rows: std::ops::Range<u32>) -> usize {
        rows.flat_map(|y| (0..img.width()).map(move |x| (x, y))).filter(|&(x, y)| img.get_pixel(x, y).0.iter().all(|&c| c < 100)).count()
    }

    #[test]
    fn the_png_plot_carries_the_title_text() {
        let dir = tempfile::tempdir().expect("tmp");
        let series = vec![Series { name: "shading_rate".into(), points: vec![p(0.1, 0.05), p(0.3, 0.02)] }];
        write_png(&dir.path().join("titled.png"), "scene.rib", TimeAxis::Cpu, &series).expect("png");
        let png = image::open(dir.path().join("titled.png")).expect("decodes").to_rgb8();
        // The caption sits in the top margin, above the chart's frame: nothing else is drawn there.
        assert!(ink(&png, 20..42) > 200, "title glyphs: {} dark pixels", ink(&png, 20..42));
        assert_eq!(ink(&png, 0..18), 0, "the margin above the title stays blank");
    }
}
