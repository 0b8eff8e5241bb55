//! `reyes sweep`: what each quality knob costs. Renders a scene once per setting (the scene's own
//! settings, each knob varied alone, and the shading-rate × pixel-samples grid), measures time,
//! CPU, work counters and peak memory, compares every image against a high-quality reference in
//! linear float, and writes `sweep.csv`, error-versus-time plots with the Pareto front marked,
//! and a contact sheet.
//!
//! The output folder is resumable: settings already in `sweep.csv` are not rendered again, and
//! the reference (`reference.exr`) is reused when present.

mod farm;
mod font;
mod measure;
mod plot;
mod sheet;

use anyhow::{Context, Result, anyhow, bail};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use reyes_core::filter::{Filter, FilterKind};
use reyes_core::metrics;
use reyes_core::output::{DisplayMode, DisplaySpec, FrameImage, ImageFormat, Quantize};
use reyes_core::render::FrameSetup;
use reyes_core::scene::{self, Frame, LoadOptions, Overrides};
use reyes_core::texture::ForcedFilter;
use std::collections::{HashMap, HashSet};
use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// Arguments of `reyes sweep`.
#[derive(Args, Debug, Clone)]
pub struct SweepArgs {
    /// The RIB scene (its last frame is measured: earlier frames are usually shadow passes).
    pub scene: PathBuf,
    /// ShadingRate values (a series, and one axis of the grid).
    #[arg(long, value_delimiter = ',', default_values_t = vec![4.0, 2.0, 1.0, 0.5, 0.25])]
    pub shading_rate: Vec<f32>,
    /// PixelSamples values, N meaning N×N (a series, and the other axis of the grid).
    #[arg(long, value_delimiter = ',', default_values_t = vec![1, 2, 4, 8])]
    pub pixel_samples: Vec<u32>,
    /// Pixel filters as name:width or name:xwidth:ywidth (`none` for no filter series).
    #[arg(long, value_delimiter = ',', default_values_t = ["box:1".to_string(), "gaussian:2".into(), "catmull-rom:3".into(), "sinc:4".into()])]
    pub filter: Vec<String>,
    /// Eye-split limits.
    #[arg(long = "eyesplits", value_delimiter = ',')]
    pub eye_splits: Vec<u16>,
    /// Grid size limits (micropolygons per grid).
    #[arg(long, value_delimiter = ',')]
    pub grid_size: Vec<u32>,
    /// Bucket edges in pixels.
    #[arg(long, value_delimiter = ',')]
    pub bucket_size: Vec<u32>,
    /// Jitter settings: on, off.
    #[arg(long, value_delimiter = ',', value_parser = parse_on_off)]
    pub jitter: Vec<bool>,
    /// Crack-prevention methods: stitch (grid edges snapped to shared polylines), none.
    #[arg(long, value_delimiter = ',', value_parser = parse_crack_prevention)]
    pub crack_prevention: Vec<bool>,
    /// Texture filters for every lookup, as KIND or KIND:WIDTH (kind box or gaussian; width a factor
    /// on each lookup's footprint, 0 for no minification filter), e.g. gaussian:1,box:1,gaussian:0.
    #[arg(long, value_delimiter = ',', value_parser = parse_texture_filter)]
    pub texture_filter: Vec<ForcedFilter>,
    /// Worker threads per render (default: all cores).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// Renders per setting; the fastest is kept.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..))]
    pub repeat: u32,
    /// Reference image (EXR, TIFF or PNG) instead of rendering one.
    #[arg(long)]
    pub reference: Option<PathBuf>,
    /// Crop window in pixels: x0,x1,y0,y1 (applied to every render and the reference).
    #[arg(long, value_delimiter = ',')]
    pub crop: Option<Vec<u32>>,
    /// Output folder (created; resumable).
    #[arg(long)]
    pub out: PathBuf,
    /// Time on the plots' axis and for the Pareto front: CPU time is the default because the
    /// machine may be shared (other load stretches wall time, not CPU time).
    #[arg(long, value_enum, default_value_t = plot::TimeAxis::Cpu)]
    pub plot_time: plot::TimeAxis,
    /// No progress output.
    #[arg(long, short)]
    pub quiet: bool,
    /// Render each setting as a job on this farm master (`http://host:port`) instead of in this
    /// process; the CSV then also records junk traffic and bucket counts.
    #[arg(long, env = "REYES_MASTER")]
    pub master: Option<String>,
    /// Bearer token the master requires.
    #[arg(long, env = "REYES_TOKEN", hide_env_values = true)]
    pub token: Option<String>,
    /// CA certificate (PEM) to trust for an https master.
    #[arg(long)]
    pub tls_ca: Option<PathBuf>,
}

fn parse_on_off(s: &str) -> Result<bool, String> {
    match s {
        "on" | "true" | "1" => Ok(true),
        "off" | "false" | "0" => Ok(false),
        other => Err(format!("jitter must be on or off, not {other:?}")),
    }
}

/// `stitch` or `none`, as `Option "reyes" "crackprevention"` takes them.
fn parse_crack_prevention(s: &str) -> Result<bool, String> {
    match s {
        "stitch" => Ok(true),
        "none" => Ok(false),
        other => Err(format!("crack prevention must be stitch or none, not {other:?}")),
    }
}

fn parse_texture_filter(s: &str) -> Result<ForcedFilter, String> {
    ForcedFilter::parse(s)
}

/// The text of a texture-filter setting (`scene`: each lookup's own).
pub fn texture_filter_label(f: Option<ForcedFilter>) -> String {
    f.map_or_else(|| "scene".to_string(), |f| f.label())
}

/// The name of a crack-prevention setting.
pub fn crack_prevention_name(stitch: bool) -> &'static str {
    if stitch { "stitch" } else { "none" }
}

/// The RIB name of a filter kind.
pub fn filter_name(kind: FilterKind) -> &'static str {
    match kind {
        FilterKind::Box => "box",
        FilterKind::Triangle => "triangle",
        FilterKind::Gaussian => "gaussian",
        FilterKind::CatmullRom => "catmull-rom",
        FilterKind::Sinc => "sinc",
        FilterKind::Mitchell => "mitchell",
        FilterKind::SeparableGaussian => "separable-gaussian",
        FilterKind::BlackmanHarris => "blackman-harris",
        FilterKind::Disk => "disk",
    }
}

/// Parses `name:width` or `name:xwidth:ywidth`.
pub fn parse_filter(spec: &str) -> Result<Filter> {
    let mut parts = spec.split(':');
    let name = parts.next().unwrap_or_default();
    let kind = Filter::kind_from_name(name).ok_or_else(|| anyhow!("unknown pixel filter {name:?} in --filter {spec}"))?;
    let widths: Vec<f32> = parts.map(|w| w.parse::<f32>().with_context(|| format!("bad filter width {w:?} in --filter {spec}"))).collect::<Result<_>>()?;
    let (xwidth, ywidth) = match widths.as_slice() {
        [w] => (*w, *w),
        [x, y] => (*x, *y),
        _ => bail!("--filter {spec}: expected name:width or name:xwidth:ywidth"),
    };
    if !(xwidth > 0.0 && ywidth > 0.0) {
        bail!("--filter {spec}: widths must be positive");
    }
    Ok(Filter { kind, xwidth, ywidth })
}

/// Every knob of one setting, fully resolved (the scene's values where not varied).
#[derive(Clone, Debug, PartialEq)]
pub struct Knobs {
    /// ShadingRate override (`None`: the scene's own, per primitive).
    pub shading_rate: Option<f32>,
    /// PixelSamples.
    pub samples: (u32, u32),
    /// Pixel filter.
    pub filter: Filter,
    /// Jittered sample positions.
    pub jitter: bool,
    /// Eye-split limit.
    pub eye_splits: u16,
    /// Grid size limit.
    pub grid_size: u32,
    /// Bucket edge in pixels.
    pub bucket_size: u32,
    /// Crack prevention by edge stitching.
    pub stitch_edges: bool,
    /// One texture filter for every lookup (`None`: each lookup's own).
    pub texture_filter: Option<ForcedFilter>,
}

impl Knobs {
    /// The knobs a loaded frame uses.
    pub fn from_setup(setup: &FrameSetup) -> Self {
        Knobs {
            shading_rate: None,
            samples: (setup.hider.samples_x, setup.hider.samples_y),
            filter: setup.hider.filter,
            jitter: setup.hider.jitter,
            eye_splits: setup.limits.eye_splits,
            grid_size: setup.limits.grid_size,
            bucket_size: setup.bucket_size,
            stitch_edges: setup.limits.stitch_edges,
            texture_filter: setup.textures.forced_filter,
        }
    }

    /// The filter as `name:xwidth` (or `name:xwidth:ywidth` when they differ).
    pub fn filter_label(&self) -> String {
        let f = &self.filter;
        if f.xwidth == f.ywidth { format!("{}:{}", filter_name(f.kind), f.xwidth) } else { format!("{}:{}:{}", filter_name(f.kind), f.xwidth, f.ywidth) }
    }

    /// The shading rate as text (`scene` for the scene's own).
    pub fn shading_rate_label(&self) -> String {
        self.shading_rate.map_or_else(|| "scene".to_string(), |r| r.to_string())
    }

    /// A canonical identity: two settings with the same key render the same image. It has no
    /// commas, so it is a plain CSV field. Stitching and the lookups' own texture filters, the
    /// defaults, add nothing, so keys written before those knobs existed still match.
    pub fn key(&self) -> String {
        let cracks = if self.stitch_edges { "" } else { " cracks=none" };
        let texture = self.texture_filter.map_or_else(String::new, |f| format!(" texfilter={}", f.label()));
        format!(
            "sr={} ps={}x{} filter={} jitter={} eyesplits={} grid={} bucket={}",
            self.shading_rate_label(),
            self.samples.0,
            self.samples.1,
            self.filter_label(),
            if self.jitter { "on" } else { "off" },
            self.eye_splits,
            self.grid_size,
            self.bucket_size
        ) + cracks
            + &texture
    }

    /// The scene overrides that produce these knobs.
    pub fn overrides(&self, crop: Option<[u32; 4]>) -> Overrides {
        Overrides {
            bucket_size: Some(self.bucket_size),
            pixel_samples: Some(self.samples),
            shading_rate: self.shading_rate,
            filter: Some((filter_name(self.filter.kind).to_string(), self.filter.xwidth, self.filter.ywidth)),
            crop_pixels: crop,
            jitter: Some(self.jitter),
            eye_splits: Some(self.eye_splits),
            grid_size: Some(self.grid_size),
            stitch_edges: Some(self.stitch_edges),
            texture_filter: self.texture_filter,
            ..Default::default()
        }
    }
}

/// One setting to measure, with the series (knob) that asked for it first.
#[derive(Clone, Debug, PartialEq)]
pub struct Setting {
    /// Series name: `baseline`, a knob name, or `sr×ps` for the grid.
    pub series: String,
    /// The resolved knobs.
    pub knobs: Knobs,
}

/// The settings of a sweep (unique by key) and which series each belongs to.
#[derive(Clone, Debug, Default)]
pub struct Plan {
    /// Unique settings, in measuring order.
    pub settings: Vec<Setting>,
    /// (series, key) memberships, in order: a setting may belong to several series.
    pub members: Vec<(String, String)>,
}

impl Plan {
    fn push(&mut self, series: &str, knobs: Knobs) {
        let key = knobs.key();
        if !self.members.iter().any(|(s, k)| s == series && *k == key) {
            self.members.push((series.to_string(), key.clone()));
        }
        if !self.settings.iter().any(|s| s.knobs.key() == key) {
            self.settings.push(Setting { series: series.to_string(), knobs });
        }
    }
}

/// The series name of the shading-rate × pixel-samples grid.
pub const GRID_SERIES: &str = "sr×ps";

/// Builds the plan: the baseline, each knob list varied alone, then the SR × PS grid.
pub fn plan(baseline: &Knobs, args: &SweepArgs) -> Result<Plan> {
    let mut p = Plan::default();
    p.push("baseline", baseline.clone());
    for &sr in &args.shading_rate {
        if !(sr > 0.0 && sr.is_finite()) {
            bail!("--shading-rate {sr}: must be positive");
        }
        p.push("shading_rate", Knobs { shading_rate: Some(sr), ..baseline.clone() });
    }
    for &ps in &args.pixel_samples {
        if ps == 0 {
            bail!("--pixel-samples 0: must be at least 1");
        }
        p.push("pixel_samples", Knobs { samples: (ps, ps), ..baseline.clone() });
    }
    for spec in args.filter.iter().filter(|s| s.as_str() != "none" && !s.is_empty()) {
        p.push("filter", Knobs { filter: parse_filter(spec)?, ..baseline.clone() });
    }
    for &e in &args.eye_splits {
        p.push("eyesplits", Knobs { eye_splits: e, ..baseline.clone() });
    }
    for &g in &args.grid_size {
        if g == 0 {
            bail!("--grid-size 0: must be at least 1");
        }
        p.push("grid_size", Knobs { grid_size: g, ..baseline.clone() });
    }
    for &b in &args.bucket_size {
        if b == 0 {
            bail!("--bucket-size 0: must be at least 1");
        }
        p.push("bucket_size", Knobs { bucket_size: b, ..baseline.clone() });
    }
    for &j in &args.jitter {
        p.push("jitter", Knobs { jitter: j, ..baseline.clone() });
    }
    for &c in &args.crack_prevention {
        p.push("crack_prevention", Knobs { stitch_edges: c, ..baseline.clone() });
    }
    for &f in &args.texture_filter {
        p.push("texture_filter", Knobs { texture_filter: Some(f), ..baseline.clone() });
    }
    for &sr in &args.shading_rate {
        for &ps in &args.pixel_samples {
            p.push(GRID_SERIES, Knobs { shading_rate: Some(sr), samples: (ps, ps), ..baseline.clone() });
        }
    }
    Ok(p)
}

/// The knobs of the default reference: 16×16 samples, ShadingRate 0.25, gaussian 2.
pub fn reference_knobs(baseline: &Knobs) -> Knobs {
    Knobs { shading_rate: Some(0.25), samples: (16, 16), filter: Filter { kind: FilterKind::Gaussian, xwidth: 2.0, ywidth: 2.0 }, ..baseline.clone() }
}

/// The CSV columns of earlier versions, still read for resuming: before the farm columns,
/// before the crack-prevention column (those rows were stitched), and before the texture-filter
/// column (the lookups' own filters).
const CSV_COLUMNS_V1: usize = 22;
const CSV_COLUMNS_V2: usize = 31;
const CSV_COLUMNS_V3: usize = 32;

/// The CSV columns, in order.
pub const CSV_COLUMNS: [&str; 33] = [
    "key",
    "series",
    "shading_rate",
    "pixel_samples_x",
    "pixel_samples_y",
    "filter",
    "jitter",
    "eye_splits",
    "grid_size",
    "bucket_size",
    "threads",
    "repeat",
    "wall_seconds",
    "cpu_seconds",
    "micropolygons",
    "samples",
    "peak_rss_bytes",
    "rmse",
    "psnr",
    "ssim",
    "max_error",
    "thumbnail",
    "runner",
    "workers",
    "junk_bytes",
    "junk_prims",
    "junk_grids",
    "prims_sent",
    "prims_bytes",
    "buckets_done",
    "buckets_reissued",
    "crack_prevention",
    "texture_filter",
];

/// One measured setting: a row of `sweep.csv`.
#[derive(Clone, Debug, PartialEq)]
pub struct Row {
    /// [`Knobs::key`].
    pub key: String,
    /// Series that measured it first.
    pub series: String,
    /// Text fields of the knobs, in CSV order (shading_rate .. bucket_size).
    pub knob_fields: [String; 8],
    /// Threads used.
    pub threads: usize,
    /// Renders made (the fastest is kept).
    pub repeat: u32,
    /// The measurement.
    pub m: measure::Measurement,
    /// Thumbnail file, relative to the output folder.
    pub thumbnail: String,
    /// Where it was rendered: `local`, or `farm` with the job's statistics.
    pub farm: Option<farm::FarmStats>,
    /// Crack-prevention method (`stitch`, `none`).
    pub crack_prevention: String,
    /// Texture filter ([`texture_filter_label`]).
    pub texture_filter: String,
}

impl Row {
    fn new(setting: &Setting, threads: usize, repeat: u32, m: measure::Measurement, thumbnail: String, farm: Option<farm::FarmStats>) -> Self {
        let k = &setting.knobs;
        Row {
            key: k.key(),
            series: setting.series.clone(),
            knob_fields: [
                k.shading_rate_label(),
                k.samples.0.to_string(),
                k.samples.1.to_string(),
                k.filter_label(),
                if k.jitter { "on".into() } else { "off".into() },
                k.eye_splits.to_string(),
                k.grid_size.to_string(),
                k.bucket_size.to_string(),
            ],
            threads,
            repeat,
            m,
            thumbnail,
            farm,
            crack_prevention: crack_prevention_name(k.stitch_edges).to_string(),
            texture_filter: texture_filter_label(k.texture_filter),
        }
    }

    /// `local` or `farm`.
    pub fn runner(&self) -> &'static str {
        if self.farm.is_some() { "farm" } else { "local" }
    }

    /// The row as a CSV line (no newline).
    pub fn to_csv(&self) -> String {
        let m = &self.m;
        let mut fields = vec![self.key.clone(), self.series.clone()];
        fields.extend(self.knob_fields.iter().cloned());
        fields.extend([
            self.threads.to_string(),
            self.repeat.to_string(),
            format!("{:.6}", m.wall_seconds),
            format!("{:.3}", m.cpu_seconds),
            m.micropolygons.to_string(),
            m.samples.to_string(),
            m.peak_rss_bytes.to_string(),
            format!("{:.8}", m.errors.rmse),
            format!("{:.4}", m.errors.psnr),
            format!("{:.6}", m.errors.ssim),
            format!("{:.6}", m.errors.max_error),
            self.thumbnail.clone(),
            self.runner().to_string(),
        ]);
        let f = self.farm.unwrap_or_default();
        fields.extend([f.workers, f.junk_bytes, f.junk_prims, f.junk_grids, f.prims_sent, f.prims_bytes, f.buckets_done, f.buckets_reissued].map(|v| v.to_string()));
        fields.push(self.crack_prevention.clone());
        fields.push(self.texture_filter.clone());
        fields.join(",")
    }

    /// Parses a CSV line written by [`Row::to_csv`].
    pub fn from_csv(line: &str) -> Result<Self> {
        let f: Vec<&str> = line.split(',').collect();
        if ![CSV_COLUMNS.len(), CSV_COLUMNS_V3, CSV_COLUMNS_V2, CSV_COLUMNS_V1].contains(&f.len()) {
            bail!("{} fields, expected {}", f.len(), CSV_COLUMNS.len());
        }
        let num = |i: usize| -> Result<f64> { f[i].parse::<f64>().with_context(|| format!("column {}: {:?}", CSV_COLUMNS[i], f[i])) };
        let int = |i: usize| -> Result<u64> { f[i].parse::<u64>().with_context(|| format!("column {}: {:?}", CSV_COLUMNS[i], f[i])) };
        let knob_fields = std::array::from_fn(|i| f[2 + i].to_string());
        Ok(Row {
            key: f[0].to_string(),
            series: f[1].to_string(),
            knob_fields,
            threads: usize::try_from(int(10)?)?,
            repeat: u32::try_from(int(11)?)?,
            m: measure::Measurement {
                wall_seconds: num(12)?,
                cpu_seconds: num(13)?,
                micropolygons: int(14)?,
                samples: int(15)?,
                peak_rss_bytes: int(16)?,
                errors: metrics::ImageErrors { rmse: num(17)?, psnr: num(18)?, ssim: num(19)?, max_error: num(20)? },
            },
            thumbnail: f[21].to_string(),
            farm: match f.get(22).copied() {
                None | Some("local") => None,
                Some("farm") => Some(farm::FarmStats {
                    workers: int(23)?,
                    junk_bytes: int(24)?,
                    junk_prims: int(25)?,
                    junk_grids: int(26)?,
                    prims_sent: int(27)?,
                    prims_bytes: int(28)?,
                    buckets_done: int(29)?,
                    buckets_reissued: int(30)?,
                }),
                Some(other) => bail!("column runner: {other:?} (expected local or farm)"),
            },
            crack_prevention: match f.get(31).copied() {
                None | Some("stitch") => "stitch".to_string(),
                Some("none") => "none".to_string(),
                Some(other) => bail!("column crack_prevention: {other:?} (expected stitch or none)"),
            },
            texture_filter: match f.get(32).copied() {
                None | Some("scene") => "scene".to_string(),
                Some(other) => ForcedFilter::parse(other).map_err(|e| anyhow!("column texture_filter: {e}"))?.label(),
            },
        })
    }
}

/// Reads `sweep.csv` (empty when absent). A header that is not ours is an error rather than
/// something to overwrite.
pub fn read_csv(path: &Path) -> Result<Vec<Row>> {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(e).with_context(|| format!("cannot read {}", path.display())),
    };
    let mut lines = text.lines();
    let old_format = match lines.next() {
        None => return Ok(Vec::new()),
        Some(h) if h == CSV_COLUMNS.join(",") => false,
        Some(h) if [CSV_COLUMNS_V1, CSV_COLUMNS_V2, CSV_COLUMNS_V3].iter().any(|&n| h == CSV_COLUMNS[..n].join(",")) => true,
        Some(_) => bail!("{}: header differs from this version's columns; use another --out folder", path.display()),
    };
    let rows = lines
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(n, l)| Row::from_csv(l).with_context(|| format!("{}:{}", path.display(), n + 2)))
        .collect::<Result<Vec<Row>>>()?;
    if old_format {
        // Rewritten with this version's columns, so new rows can be appended.
        let mut text = CSV_COLUMNS.join(",") + "\n";
        for r in &rows {
            text.push_str(&r.to_csv());
            text.push('\n');
        }
        std::fs::write(path, text).with_context(|| format!("rewriting {} with this version's columns", path.display()))?;
    }
    Ok(rows)
}

fn load_frame(path: &Path, overrides: Overrides) -> Result<(Frame, Vec<reyes_core::rib::Diagnostic>)> {
    let scene = scene::load(path, &LoadOptions { overrides, root: None }).with_context(|| format!("cannot load {}", path.display()))?;
    let frame = scene.frames.into_iter().last().ok_or_else(|| anyhow!("{}: no frame", path.display()))?;
    Ok((frame, scene.diagnostics))
}

/// A file name made from a key (letters, digits, `.`, `-`; everything else `_`).
pub fn file_stem(key: &str) -> String {
    key.chars().map(|c| if c.is_ascii_alphanumeric() || c == '.' || c == '-' { c } else { '_' }).collect()
}

/// Gets the reference: `--reference`, else `DIR/reference.exr`, else renders and saves it.
fn reference_image(args: &SweepArgs, baseline: &Knobs, crop: Option<[u32; 4]>) -> Result<FrameImage> {
    if let Some(r) = &args.reference {
        return metrics::load_image_linear(r).with_context(|| "--reference");
    }
    let path = args.out.join("reference.exr");
    if path.is_file() {
        return metrics::load_image_linear(&path).with_context(|| format!("reusing {}", path.display()));
    }
    let knobs = reference_knobs(baseline);
    if !args.quiet {
        eprintln!("sweep: rendering the reference ({}) ...", knobs.key());
    }
    let (frame, _) = load_frame(&args.scene, Overrides { float_output: true, ..knobs.overrides(crop) })?;
    let run = measure::render_once(&frame, args.threads)?;
    let spec = DisplaySpec { path: path.clone(), format: ImageFormat::ExrFloat, mode: DisplayMode::Rgba, quantize: Quantize::FLOAT, tile: 0, depth_camera: None, append: false };
    reyes_core::output::write_display(&run.image, &spec)?;
    if !args.quiet {
        eprintln!("sweep: wrote {} ({:.2} s)", path.display(), run.measurement_base.wall_seconds);
    }
    Ok(run.image)
}

/// Runs `reyes sweep`.
pub fn run(args: SweepArgs) -> Result<ExitCode> {
    let crop = match &args.crop {
        Some(c) if c.len() != 4 => bail!("--crop takes x0,x1,y0,y1 (4 values), got {}", c.len()),
        Some(c) if c[1] <= c[0] || c[3] <= c[2] => bail!("--crop {},{},{},{}: need x0 < x1 and y0 < y1", c[0], c[1], c[2], c[3]),
        Some(c) => Some([c[0], c[1], c[2], c[3]]),
        None => None,
    };
    std::fs::create_dir_all(args.out.join("thumbs")).with_context(|| format!("cannot create {}", args.out.display()))?;
    let (base_frame, diagnostics) = load_frame(&args.scene, Overrides { crop_pixels: crop, ..Default::default() })?;
    crate::render::print_diagnostics(&diagnostics, true);
    let baseline = Knobs::from_setup(&base_frame.setup);
    drop(base_frame);
    let plan = plan(&baseline, &args)?;
    let csv_path = args.out.join("sweep.csv");
    let mut rows = read_csv(&csv_path)?;
    let runner = if args.master.is_some() { "farm" } else { "local" };
    if let Some(other) = rows.iter().find(|r| r.runner() != runner) {
        bail!("{} holds settings measured {} ({}); a {runner} sweep needs another --out folder", csv_path.display(), other.runner(), other.key);
    }
    let reference = reference_image(&args, &baseline, crop)?;

    let mut farm_client = match &args.master {
        Some(url) => {
            if crop.is_some() {
                bail!("--crop is not supported with --master (the farm renders the scene's own crop window)");
            }
            let rt = tokio::runtime::Builder::new_multi_thread().enable_all().build().context("starting the async runtime")?;
            let client = rt.block_on(farm::connect(url, args.token.clone(), args.tls_ca.clone()))?;
            std::fs::create_dir_all(args.out.join("farm")).with_context(|| format!("cannot create {}", args.out.join("farm").display()))?;
            Some((rt, client))
        }
        None => None,
    };
    let done: HashSet<String> = rows.iter().map(|r| r.key.clone()).collect();
    let mut csv = std::fs::OpenOptions::new().create(true).append(true).open(&csv_path).with_context(|| format!("cannot open {}", csv_path.display()))?;
    if std::fs::metadata(&csv_path)?.len() == 0 {
        writeln!(csv, "{}", CSV_COLUMNS.join(","))?;
    }

    let todo: Vec<&Setting> = plan.settings.iter().filter(|s| !done.contains(&s.knobs.key())).collect();
    if !args.quiet && todo.len() < plan.settings.len() {
        eprintln!("sweep: {} of {} settings already in {}; skipping them", plan.settings.len() - todo.len(), plan.settings.len(), csv_path.display());
    }
    let bar = (!args.quiet && std::io::stderr().is_terminal()).then(|| {
        let pb = ProgressBar::new(todo.len() as u64);
        pb.set_style(ProgressStyle::with_template("sweep [{bar:30}] {pos}/{len} eta {eta} {msg}").unwrap_or_else(|_| ProgressStyle::default_bar()));
        pb
    });
    for (n, setting) in todo.iter().enumerate() {
        let key = setting.knobs.key();
        if let Some(pb) = &bar {
            pb.set_message(key.clone());
        }
        let (image, base, farm_stats) = match &mut farm_client {
            Some((rt, client)) => {
                let dir = args.out.join("farm");
                let rib = dir.join(format!("{}.rib", file_stem(&key)));
                farm::write_setting_rib(&args.scene, &setting.knobs, &rib)?;
                let run = rt.block_on(farm::measure(client, &rib, &setting.knobs, args.repeat, &dir))?;
                (run.image, run.measurement_base, Some(run.stats))
            }
            None => {
                let (frame, _) = load_frame(&args.scene, setting.knobs.overrides(crop))?;
                let best = measure::measure(&frame, args.threads, args.repeat)?;
                (best.image, best.measurement_base, None)
            }
        };
        let errors = metrics::compare(&reference, &image).with_context(|| format!("{key}: against the reference"))?;
        let thumbnail = format!("thumbs/{}.png", file_stem(&key));
        sheet::save_thumbnail(&image, &args.out.join(&thumbnail), sheet::THUMB_MAX)?;
        let row = Row::new(setting, args.threads, args.repeat, measure::Measurement { errors, ..base }, thumbnail, farm_stats);
        writeln!(csv, "{}", row.to_csv())?;
        csv.flush()?;
        match &bar {
            Some(pb) => pb.inc(1),
            None if !args.quiet => eprintln!(
                "sweep: [{}/{}] {key}: {:.3} s, rmse {:.5}, psnr {:.2} dB{}",
                n + 1,
                todo.len(),
                row.m.wall_seconds,
                row.m.errors.rmse,
                row.m.errors.psnr,
                row.farm.map_or_else(String::new, |f| format!(", junk {} bytes, {} buckets ({} re-issued)", f.junk_bytes, f.buckets_done, f.buckets_reissued))
            ),
            None => {}
        }
        rows.push(row);
    }
    if let Some(pb) = &bar {
        pb.finish_and_clear();
    }

    // Series memberships: this plan's, plus those of rows measured by earlier runs.
    let mut members = plan.members.clone();
    for r in &rows {
        if !members.iter().any(|(s, k)| *s == r.series && *k == r.key) {
            members.push((r.series.clone(), r.key.clone()));
        }
    }
    let by_key: HashMap<&str, &Row> = rows.iter().map(|r| (r.key.as_str(), r)).collect();
    let point = |r: &Row| plot::Point {
        seconds: match args.plot_time {
            plot::TimeAxis::Cpu => r.m.cpu_seconds,
            plot::TimeAxis::Wall => r.m.wall_seconds,
        },
        rmse: r.m.errors.rmse,
    };
    let mut series: Vec<plot::Series> = Vec::new();
    for (name, key) in &members {
        let Some(row) = by_key.get(key.as_str()) else { continue };
        let point = point(row);
        match series.iter_mut().find(|s| s.name == *name) {
            Some(s) => s.points.push(point),
            None => series.push(plot::Series { name: name.clone(), points: vec![point] }),
        }
    }
    let scene_name = args.scene.file_name().map_or_else(|| args.scene.display().to_string(), |n| n.to_string_lossy().into_owned());
    plot::write_svg(&args.out.join("error_vs_time.svg"), &scene_name, args.plot_time, &series)?;
    plot::write_png(&args.out.join("error_vs_time.png"), &scene_name, args.plot_time, &series)?;
    let front = plot::pareto_front(&rows.iter().map(point).collect::<Vec<_>>());
    let thumbs: Vec<sheet::Thumb> = rows
        .iter()
        .enumerate()
        .map(|(i, r)| sheet::Thumb {
            path: args.out.join(&r.thumbnail),
            lines: vec![
                format!("{}: sr {} ps {}x{}", r.series, r.knob_fields[0], r.knob_fields[1], r.knob_fields[2]),
                format!("{} jit {} es {} g {} b {} tex {}", r.knob_fields[3], r.knob_fields[4], r.knob_fields[5], r.knob_fields[6], r.knob_fields[7], r.texture_filter),
                format!("{:.2} s wall {:.2} cpu  rmse {:.4}{}", r.m.wall_seconds, r.m.cpu_seconds, r.m.errors.rmse, if front.contains(&i) { "  front" } else { "" }),
            ],
        })
        .collect();
    sheet::write_svg(&args.out.join("contact_sheet.svg"), &thumbs)?;
    sheet::write_png(&args.out.join("contact_sheet.png"), &thumbs)?;
    if !args.quiet {
        eprintln!("sweep: {} settings in {}; plots and contact sheet written", rows.len(), csv_path.display());
        for &i in &front {
            let r = &rows[i];
            eprintln!("  front: {:.3} s wall, {:.2} s cpu, rmse {:.5}  {}", r.m.wall_seconds, r.m.cpu_seconds, r.m.errors.rmse, r.key);
        }
    }
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Wrapper {
        #[command(flatten)]
        args: SweepArgs,
    }

    fn baseline() -> Knobs {
        Knobs {
            shading_rate: None,
            samples: (4, 4),
            filter: Filter { kind: FilterKind::Gaussian, xwidth: 2.0, ywidth: 2.0 },
            jitter: true,
            eye_splits: 10,
            grid_size: 256,
            bucket_size: 16,
            stitch_edges: true,
            texture_filter: None,
        }
    }

    #[test]
    fn plan_has_baseline_series_and_grid_without_duplicates() {
        let w = Wrapper::parse_from(["x", "s.rib", "--out", "o", "--shading-rate", "2,1", "--pixel-samples", "1,4", "--filter", "box:1,gaussian:2", "--jitter", "on,off"]);
        let p = plan(&baseline(), &w.args).expect("plan");
        // baseline, sr 2, sr 1, ps 1, (ps 4 = baseline), box, (gaussian:2 = baseline), (jitter on = baseline),
        // jitter off, grid: (2,1) (2,4 = sr 2) (1,1) (1,4 = sr 1).
        assert_eq!(p.settings.len(), 8, "{:#?}", p.settings.iter().map(|s| s.knobs.key()).collect::<Vec<_>>());
        let keys: HashSet<String> = p.settings.iter().map(|s| s.knobs.key()).collect();
        assert_eq!(keys.len(), p.settings.len());
        assert_eq!(p.members.iter().filter(|(s, _)| s == GRID_SERIES).count(), 4);
        assert_eq!(p.members.iter().filter(|(s, _)| s == "pixel_samples").count(), 2);
    }

    #[test]
    fn filter_specs_parse_and_bad_ones_are_errors() {
        let f = parse_filter("catmull-rom:3").expect("ok");
        assert_eq!((f.kind, f.xwidth, f.ywidth), (FilterKind::CatmullRom, 3.0, 3.0));
        let f = parse_filter("box:1:2").expect("ok");
        assert_eq!((f.xwidth, f.ywidth), (1.0, 2.0));
        assert!(parse_filter("lanczos:2").is_err());
        assert!(parse_filter("box").is_err());
        assert!(parse_filter("box:-1").is_err());
    }

    #[test]
    fn csv_row_round_trips_including_infinite_psnr() {
        let s = Setting { series: "filter".into(), knobs: baseline() };
        let m = measure::Measurement {
            wall_seconds: 1.25,
            cpu_seconds: 2.5,
            micropolygons: 1000,
            samples: 64000,
            peak_rss_bytes: 1 << 20,
            errors: metrics::ImageErrors { rmse: 0.0, psnr: f64::INFINITY, ssim: 1.0, max_error: 0.0 },
        };
        let row = Row::new(&s, 2, 3, m, "thumbs/a.png".into(), None);
        let line = row.to_csv();
        assert_eq!(line.split(',').count(), CSV_COLUMNS.len());
        assert_eq!(Row::from_csv(&line).expect("parse"), row);
        let stats = farm::FarmStats { workers: 2, junk_bytes: 1234, junk_prims: 5, junk_grids: 6, prims_sent: 7, prims_bytes: 8, buckets_done: 9, buckets_reissued: 1 };
        let farm_row = Row::new(&s, 0, 1, m, "thumbs/b.png".into(), Some(stats));
        let line = farm_row.to_csv();
        assert!(line.contains(",farm,2,1234,5,6,7,8,9,1"), "{line}");
        assert_eq!(Row::from_csv(&line).expect("parse"), farm_row);
    }

    /// Writes `row` as a CSV of an older version with only its first `columns` columns, reads it
    /// back (which rewrites it in this version's columns) and checks the row and the header.
    fn old_csv_round_trip(row: &Row, columns: usize) {
        let old_line: Vec<String> = row.to_csv().split(',').take(columns).map(str::to_string).collect();
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("sweep.csv");
        std::fs::write(&path, format!("{}\n{}\n", CSV_COLUMNS[..columns].join(","), old_line.join(","))).expect("write");
        assert_eq!(read_csv(&path).expect("read"), vec![row.clone()]);
        let text = std::fs::read_to_string(&path).expect("read");
        assert!(text.starts_with(&CSV_COLUMNS.join(",")), "{text}");
        assert_eq!(read_csv(&path).expect("read again"), vec![row.clone()]);
    }

    fn unit_measurement() -> measure::Measurement {
        measure::Measurement {
            wall_seconds: 1.0,
            cpu_seconds: 1.0,
            micropolygons: 1,
            samples: 1,
            peak_rss_bytes: 1,
            errors: metrics::ImageErrors { rmse: 0.5, psnr: 6.0, ssim: 0.5, max_error: 1.0 },
        }
    }

    #[test]
    fn a_csv_without_the_farm_columns_is_read_and_rewritten() {
        let row = Row::new(&Setting { series: "baseline".into(), knobs: baseline() }, 1, 1, unit_measurement(), "thumbs/a.png".into(), None);
        old_csv_round_trip(&row, CSV_COLUMNS_V1);
    }

    #[test]
    fn a_csv_without_the_crack_prevention_column_reads_as_stitched() {
        let m = unit_measurement();
        let row = Row::new(&Setting { series: "baseline".into(), knobs: baseline() }, 1, 1, m, "thumbs/a.png".into(), None);
        old_csv_round_trip(&row, CSV_COLUMNS_V2);
        // An unstitched setting has its own key and column value; the stitched key is unchanged.
        let none = Knobs { stitch_edges: false, ..baseline() };
        assert_eq!(none.key(), format!("{} cracks=none", baseline().key()));
        assert!(!baseline().key().contains("cracks"));
        let row = Row::new(&Setting { series: "crack_prevention".into(), knobs: none }, 1, 1, m, "thumbs/b.png".into(), None);
        assert!(row.to_csv().ends_with(",none,scene"), "{}", row.to_csv());
        assert_eq!(Row::from_csv(&row.to_csv()).expect("parse"), row);
    }

    #[test]
    fn crack_prevention_settings_form_a_series() {
        let w = Wrapper::parse_from(["x", "s.rib", "--out", "o", "--shading-rate", "1", "--pixel-samples", "4", "--filter", "none", "--crack-prevention", "stitch,none"]);
        let p = plan(&baseline(), &w.args).expect("plan");
        assert!(p.settings.iter().any(|s| !s.knobs.stitch_edges && s.series == "crack_prevention"));
        assert_eq!(p.members.iter().filter(|(s, _)| s == "crack_prevention").count(), 2);
        assert!(Wrapper::try_parse_from(["x", "s.rib", "--out", "o", "--crack-prevention", "glue"]).is_err());
    }

    #[test]
    fn texture_filter_settings_form_a_series_and_round_trip_through_the_csv() {
        let w =
            Wrapper::parse_from(["x", "s.rib", "--out", "o", "--shading-rate", "1", "--pixel-samples", "4", "--filter", "none", "--texture-filter", "gaussian:1,box,gaussian:0"]);
        let p = plan(&baseline(), &w.args).expect("plan");
        let series: Vec<&Setting> = p.settings.iter().filter(|s| s.series == "texture_filter").collect();
        assert_eq!(series.iter().map(|s| texture_filter_label(s.knobs.texture_filter)).collect::<Vec<_>>(), ["gaussian:1", "box:1", "gaussian:0"]);
        assert!(series[1].knobs.key().ends_with(" texfilter=box:1"), "{}", series[1].knobs.key());
        assert!(!baseline().key().contains("texfilter"));
        let row = Row::new(series[2], 1, 1, unit_measurement(), "thumbs/t.png".into(), None);
        assert!(row.to_csv().ends_with(",stitch,gaussian:0"), "{}", row.to_csv());
        assert_eq!(Row::from_csv(&row.to_csv()).expect("parse"), row);
        // A CSV from before the column reads as the lookups' own filters.
        let plain = Row::new(&Setting { series: "baseline".into(), knobs: baseline() }, 1, 1, unit_measurement(), "thumbs/a.png".into(), None);
        old_csv_round_trip(&plain, CSV_COLUMNS_V3);
        assert!(Wrapper::try_parse_from(["x", "s.rib", "--out", "o", "--texture-filter", "lanczos"]).is_err());
        assert!(Wrapper::try_parse_from(["x", "s.rib", "--out", "o", "--texture-filter", "box:-1"]).is_err());
    }

    #[test]
    fn keys_are_csv_safe_and_file_stems_are_plain() {
        let k = Knobs { shading_rate: Some(0.5), filter: parse_filter("box:1:2").expect("ok"), ..baseline() };
        assert!(!k.key().contains(','));
        assert!(file_stem(&k.key()).chars().all(|c| c.is_ascii_alphanumeric() || "._-".contains(c)));
    }
}
