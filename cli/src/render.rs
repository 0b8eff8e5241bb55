//! `reyes render`: the embedded default — parse, render every frame with local threads, write
//! the displays, optionally print statistics.

use crate::UsageError;
use anyhow::{Context, Result, bail};
use clap::Args;
use indicatif::ProgressBar;
use reyes_core::render::frame::Keep;
use reyes_core::render::local::{LocalOptions, Occupancy, render_frame};
use reyes_core::render::{BucketId, RenderStats};
use reyes_core::rib::Severity;
use reyes_core::scene::{self, LoadOptions, Overrides};
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

/// Quality presets chosen from the measured accuracy/time front (docs/accuracy.md).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Preset {
    /// Fast look: 2×2 samples, shading rate 4 (on the measured front, docs/accuracy.md).
    Preview,
    /// The scene's own settings.
    Default,
    /// Final frames: 8×8 samples, shading rate 0.5 (on the measured front, docs/accuracy.md).
    Final,
}

/// `specular()`'s exponent convention (`--specular`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Specular {
    /// PRMan's 8/roughness, as BMRT and Aqsis (the default).
    Prman,
    /// RISpec's literal 1/roughness (broader highlights).
    Rispec,
}

impl From<Specular> for reyes_core::shade::SpecularConvention {
    fn from(s: Specular) -> Self {
        match s {
            Specular::Prman => reyes_core::shade::SpecularConvention::PrMan,
            Specular::Rispec => reyes_core::shade::SpecularConvention::RiSpec,
        }
    }
}

/// Arguments of `reyes render`.
#[derive(Args, Debug, Clone)]
pub struct RenderArgs {
    /// The RIB scene.
    pub scene: PathBuf,
    /// Output file (overrides the first Display's name; the extension picks the format:
    /// .png, .tif/.tiff or .exr).
    #[arg(short, long, value_parser = image_path)]
    pub output: Option<PathBuf>,
    /// Worker threads (default: all cores).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// Bucket edge in pixels (default: the scene's, or 16).
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=i64::from(reyes_core::scene::MAX_BUCKET_SIZE)))]
    pub bucket_size: Option<u32>,
    /// Crop window in pixels: x0,x1,y0,y1.
    #[arg(long, value_delimiter = ',')]
    pub crop: Option<Vec<u32>>,
    /// Render just this bucket (column,row), for debugging.
    #[arg(long, value_delimiter = ',')]
    pub bucket: Option<Vec<u32>>,
    /// PixelSamples override, e.g. `4` or `4,4`.
    #[arg(long, value_delimiter = ',', value_parser = clap::value_parser!(u32).range(1..=64))]
    pub pixel_samples: Option<Vec<u32>>,
    /// ShadingRate override (a positive number of pixels per micropolygon).
    #[arg(long, value_parser = positive_number)]
    pub shading_rate: Option<f32>,
    /// Quality preset.
    #[arg(long, value_enum)]
    pub preset: Option<Preset>,
    /// `specular()`'s exponent convention (replaces the scene's `Option "reyes"
    /// "specularconvention"`; default prman).
    #[arg(long, value_enum)]
    pub specular: Option<Specular>,
    /// A folder to look for shaders in after the scene's own search path (repeatable).
    #[arg(long = "shader-path", value_name = "DIR")]
    pub shader_path: Vec<PathBuf>,
    /// Run the standard shaders (plastic, matte, the lights, …) compiled from `.sl` files found
    /// for them instead of as built-ins (the same images, slower: for comparisons).
    #[arg(long)]
    pub compiled_standard_shaders: bool,
    /// Print statistics (`--stats` for text, `--stats=json`).
    #[arg(long, num_args = 0..=1, default_missing_value = "text", value_parser = ["text", "json"])]
    pub stats: Option<String>,
    /// The texture cache's memory bound in KiB (replaces the scene's `Option "limits"
    /// "texturememory"`; default 262144, 256 MiB). Images are the same whatever it is.
    #[arg(long, value_name = "KIB", value_parser = clap::value_parser!(u64).range(1..))]
    pub texture_memory: Option<u64>,
    /// One texture filter for every lookup, KIND or KIND:WIDTH (box or gaussian; width a factor on
    /// each lookup's footprint, 0 for none); replaces `Option "reyes" "texturefilter"` and what
    /// the shaders ask for.
    #[arg(long, value_name = "KIND[:WIDTH]", value_parser = reyes_core::texture::ForcedFilter::parse)]
    pub texture_filter: Option<reyes_core::texture::ForcedFilter>,
    /// No progress output, and no warnings or notes (errors and the one-line summary of
    /// skipped features are still printed; `reyes check` lists the warnings).
    #[arg(long, short)]
    pub quiet: bool,
    /// Fail (exit 1, before rendering) when the scene uses anything the renderer skips: an
    /// unknown shader, an unsupported request, an ignored shader parameter.
    #[arg(long)]
    pub strict: bool,
    /// Allow `Procedural "RunProgram"` helpers to run, for scenes that also ask for it with
    /// `Option "reyes" "runprogram" 1` (off by default: a scene must not run commands by itself).
    #[arg(long)]
    pub allow_run_program: bool,
    /// Test-only: hand out ready buckets in a shuffled order drawn from this seed.
    #[arg(long, hide = true)]
    pub shuffle_buckets: Option<u64>,
}

/// An image file name whose extension names a format we write (what `-o` accepts).
pub fn image_path(s: &str) -> Result<PathBuf, String> {
    let path = PathBuf::from(s);
    let extension = path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
    match extension.as_deref() {
        Some("png" | "tif" | "tiff" | "exr") => Ok(path),
        _ => Err("the extension picks the format: use .png, .tif, .tiff or .exr".to_string()),
    }
}

/// A finite number above zero (a shading rate of 0 would dice without end).
fn positive_number(s: &str) -> Result<f32, String> {
    match s.parse::<f32>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(v),
        Ok(_) => Err("must be a finite number above 0".to_string()),
        Err(e) => Err(e.to_string()),
    }
}

impl RenderArgs {
    /// The scene overrides these flags ask for.
    pub fn overrides(&self) -> Result<Overrides> {
        let mut o = Overrides {
            output: self.output.clone(),
            bucket_size: self.bucket_size,
            shading_rate: self.shading_rate,
            specular: self.specular.map(Into::into),
            shader_dirs: self.shader_path.clone(),
            builtin_shaders: self.compiled_standard_shaders.then_some(false),
            allow_run_program: self.allow_run_program,
            texture_filter: self.texture_filter,
            ..Default::default()
        };
        match self.preset {
            Some(Preset::Preview) => {
                o.pixel_samples = Some((2, 2));
                o.shading_rate = o.shading_rate.or(Some(4.0));
            }
            Some(Preset::Final) => {
                o.pixel_samples = Some((8, 8));
                o.shading_rate = o.shading_rate.or(Some(0.5));
            }
            Some(Preset::Default) | None => {}
        }
        if let Some(ps) = &self.pixel_samples {
            if ps.is_empty() || ps.len() > 2 {
                return Err(UsageError("--pixel-samples takes one or two numbers, e.g. 4 or 4,4".into()).into());
            }
            let x = ps[0];
            let y = *ps.get(1).unwrap_or(&x);
            o.pixel_samples = Some((x, y));
        }
        if let Some(c) = &self.crop {
            if c.len() != 4 {
                return Err(UsageError("--crop takes four numbers: x0,x1,y0,y1".into()).into());
            }
            if c[1] <= c[0] || c[3] <= c[2] {
                return Err(UsageError(format!("--crop {},{},{},{}: need x0 < x1 and y0 < y1", c[0], c[1], c[2], c[3])).into());
            }
            o.crop_pixels = Some([c[0], c[1], c[2], c[3]]);
        }
        Ok(o)
    }
}

/// One line naming every skipped feature with its count (`skipped: shader "wood" ×2, …`), or
/// `None` when the scene skips nothing.
pub fn skipped_summary(skipped: &std::collections::BTreeMap<String, u32>) -> Option<String> {
    if skipped.is_empty() {
        return None;
    }
    let items: Vec<String> = skipped.iter().map(|(k, v)| if *v == 1 { k.clone() } else { format!("{k} ×{v}") }).collect();
    Some(format!("skipped {} feature(s) this renderer does not implement: {}", skipped.len(), items.join(", ")))
}

/// Prints located diagnostics as `file:line:col: severity: message`.
pub fn print_diagnostics(diags: &[reyes_core::rib::Diagnostic], quiet: bool) {
    for d in diags {
        if quiet && d.severity < Severity::Error {
            continue;
        }
        eprintln!("{d}");
    }
}

/// Runs `reyes render`.
pub fn run(args: RenderArgs) -> Result<ExitCode> {
    let overrides = args.overrides()?;
    let t_parse = Instant::now();
    // The loader's errors name the file (and line and column) themselves.
    let scene = scene::load(&args.scene, &LoadOptions { overrides, root: None }).context("cannot render")?;
    let parse_s = t_parse.elapsed().as_secs_f64();
    print_diagnostics(&scene.diagnostics, args.quiet);
    // A syntax error means the file itself is malformed: where one request ends and the next
    // begins was guessed, and what follows may be misread (an unclosed `[` swallows the rest of
    // the file). Such a scene is refused. Any other error is a well-formed request that cannot
    // be used; RISpec's default error handler (RiErrorPrint) prints it, skips the request and
    // goes on, and so does this command (`ErrorHandler "abort"` in the scene stops at the first
    // error instead). The farm refuses both at submission, before a farm's time is spent.
    let errors = scene.diagnostics.iter().filter(|d| d.severity == Severity::Error).count();
    let syntax_errors = scene.diagnostics.iter().filter(|d| d.is_syntax_error()).count();
    // Frames complete before the first syntax error were read from well-formed text: they are
    // rendered (a truncated export keeps its finished frames), the rest is not, and the command
    // still fails.
    let mut scene = scene;
    let complete = scene.frames_before_syntax_error;
    if syntax_errors > 0 {
        if complete == 0 {
            bail!("{}: {syntax_errors} syntax error(s) above; nothing rendered", args.scene.display());
        }
        eprintln!("{}: {syntax_errors} syntax error(s) above: rendering the {complete} frame(s) complete before the first one, and nothing after it", args.scene.display());
        scene.frames.truncate(complete);
    }
    if errors > 0 && !args.quiet {
        eprintln!("{}: {errors} error(s) above: those requests are skipped and the rest is rendered", args.scene.display());
    }
    // What the scene uses and the renderer skips: one line even under --quiet (the warnings
    // above locate each), and with --strict nothing is rendered.
    if let Some(line) = skipped_summary(&scene.skipped) {
        eprintln!("{}: {line}", args.scene.display());
        if args.strict {
            bail!("{}: --strict: the scene uses features this renderer skips (listed above); nothing rendered", args.scene.display());
        }
    }
    let only_bucket = match args.bucket.as_deref() {
        None => None,
        Some([i, j]) => Some(BucketId::new(*i, *j)),
        Some(_) => return Err(UsageError("--bucket takes two numbers: column,row".into()).into()),
    };
    let interactive = std::io::stderr().is_terminal() && !args.quiet;
    let mut all_stats = Vec::new();
    let scene_dir = args.scene.parent().map(Path::to_path_buf).unwrap_or_default();
    // With -o every file the render writes (secondary displays, depth maps, MakeShadow's maps)
    // goes into -o's folder, none beside the scene; maps are looked up there, then beside it.
    let places: Box<dyn reyes_core::shadow::FilePlaces> = match &args.output {
        Some(out) => Box::new(reyes_core::shadow::FolderPlaces { out_dir: out.parent().map(Path::to_path_buf).unwrap_or_default(), scene_dir }),
        None => Box::new(reyes_core::shadow::LocalPlaces { scene_dir }),
    };
    for mut frame in scene.frames {
        if args.output.is_some() {
            for d in &mut frame.setup.displays {
                d.path = places.written(&d.path);
            }
        }
        if let Some(kib) = args.texture_memory {
            frame.setup.textures.memory_kib = Some(kib);
        }
        for message in frame.prepare_files(places.as_ref()) {
            if !args.quiet {
                eprintln!("{message}");
            }
        }
        let setup = frame.setup;
        let (nx, ny) = setup.bucket_counts();
        if let Some(b) = only_bucket
            && (b.i >= nx || b.j >= ny)
        {
            bail!("--bucket {},{} is outside the {}x{} buckets of frame {}", b.i, b.j, nx, ny, setup.frame);
        }
        let bar = if interactive {
            let pb = ProgressBar::new(u64::from(nx * ny));
            pb.set_style(crate::bucket_bar_style("{msg} [{bar:40}] {pos}/{len} buckets {rate} eta {eta}"));
            pb.set_message(format!("frame {}", setup.frame));
            Some(pb)
        } else {
            None
        };
        let last_line = std::sync::Mutex::new(0u32);
        let progress = |done: u32, total: u32| {
            if let Some(pb) = &bar {
                pb.set_position(u64::from(done));
            } else if !args.quiet {
                // Plain lines, every 10 %, when not on a terminal.
                let tenth = done * 10 / total.max(1);
                if let Ok(mut l) = last_line.lock()
                    && tenth > *l
                {
                    *l = tenth;
                    eprintln!("frame {}: {}% ({done}/{total} buckets)", setup.frame, tenth * 10);
                }
            }
        };
        let t = Instant::now();
        let opts = LocalOptions { threads: args.threads, shuffle_seed: args.shuffle_buckets, only_bucket, keep: Keep::Displays, defer_sampling: false };
        let result = render_frame(&setup, frame.prims, &opts, &progress).map_err(|e| anyhow::anyhow!("frame {}: {e}", setup.frame))?;
        if let Some(pb) = &bar {
            pb.finish_and_clear();
        }
        let render_s = t.elapsed().as_secs_f64();
        let culled = result.culled_at_filing;
        let buckets = result.buckets;
        let stats = result.stats.clone();
        let occupancy = result.occupancy;
        let sched = result.sched;
        let mut written = result.assembly.finish(&setup).with_context(|| format!("frame {}", setup.frame))?;
        // Point clouds the frame's bake3d calls baked, once every bucket has shaded; a render of
        // one bucket shaded only part of the frame and writes none (never a partial cloud).
        let (baked, messages) = if only_bucket.is_some() && setup.point_clouds.is_baking() {
            (Vec::new(), vec![format!("warning: frame {}: --bucket renders part of the frame: the point clouds its bake3d calls baked are not written", setup.frame)])
        } else {
            setup.write_baked(places.as_ref())
        };
        written.extend(baked);
        for message in messages {
            if !args.quiet {
                eprintln!("{message}");
            }
        }
        if !args.quiet {
            for w in &written {
                eprintln!("wrote {} ({:.2} s)", w.display(), render_s);
            }
        }
        all_stats.push(FrameReport {
            frame: setup.frame,
            parse_s,
            render_s,
            culled_at_filing: culled,
            buckets,
            quiet_buckets: sched.quiet,
            junk_outside_bounds: sched.junk_outside_reach,
            effects: setup.effects.names(),
            stats,
            occupancy,
            files: written,
            resolution: (setup.camera.xres, setup.camera.yres),
            textures: reyes_core::texture::cache::global().stats(),
        });
    }
    match args.stats.as_deref() {
        Some("json") => outln!("{}", serde_json::to_string_pretty(&all_stats.iter().map(FrameReport::to_json).collect::<Vec<_>>())?),
        Some(_) => {
            for r in &all_stats {
                outln!("{}", r.to_text());
            }
        }
        None => {}
    }
    if syntax_errors > 0 {
        bail!("{}: {syntax_errors} syntax error(s); only the frames before the first were rendered", args.scene.display());
    }
    Ok(ExitCode::SUCCESS)
}

/// What `--stats` reports for one frame.
pub struct FrameReport {
    /// Frame number.
    pub frame: i32,
    /// Seconds parsing the scene.
    pub parse_s: f64,
    /// Seconds rendering the frame.
    pub render_s: f64,
    /// Primitives culled before any bucket.
    pub culled_at_filing: u64,
    /// Buckets rendered.
    pub buckets: u32,
    /// Buckets no primitive reaches (ready from the start).
    pub quiet_buckets: u32,
    /// Junk dropped because it strayed outside its primitive's bound into a quiet bucket.
    pub junk_outside_bounds: u64,
    /// Effects in use.
    pub effects: Vec<&'static str>,
    /// Counters.
    pub stats: RenderStats,
    /// How busy the render threads were.
    pub occupancy: Occupancy,
    /// Files written.
    pub files: Vec<PathBuf>,
    /// Resolution.
    pub resolution: (u32, u32),
    /// The texture cache so far (the process's, so counts add up over frames).
    pub textures: reyes_core::texture::cache::CacheStats,
}

/// The texture cache's line of `--stats` (nothing when no texture was read).
fn texture_line(t: &reyes_core::texture::cache::CacheStats) -> String {
    if t.hits + t.misses == 0 {
        return String::new();
    }
    let mib = |b: u64| b as f64 / 1048576.0;
    format!(
        "\n  textures: {} tile hits, {} misses ({:.2} % hits), {:.1} MiB read, {} evictions, peak {:.1} MiB of a {:.1} MiB bound, {} file opens, {} plain images converted",
        t.hits,
        t.misses,
        100.0 * t.hits as f64 / (t.hits + t.misses) as f64,
        mib(t.bytes_read),
        t.evictions,
        mib(t.peak_bytes),
        mib(t.limit_bytes),
        t.opens,
        t.converted
    )
}

/// Peak resident memory of this process in bytes (Linux: VmHWM), if known.
pub fn peak_rss_bytes() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

impl FrameReport {
    fn to_json(&self) -> serde_json::Value {
        let s = &self.stats;
        serde_json::json!({
            "frame": self.frame,
            "resolution": [self.resolution.0, self.resolution.1],
            "parse_seconds": self.parse_s,
            "render_seconds": self.render_s,
            "buckets": self.buckets,
            "quiet_buckets": self.quiet_buckets,
            "junk_outside_bounds": self.junk_outside_bounds,
            "effects": self.effects,
            "primitives_read": s.prims_in,
            // The same count under a name that says what it is (the old key stays for scripts).
            "primitives_received_by_buckets": s.prims_in,
            "primitives_culled": s.prims_culled + self.culled_at_filing,
            "splits": s.splits,
            "eye_splits": s.eye_splits,
            "eye_split_culled": s.eye_split_culled,
            "grids": s.grids,
            "micropolygons": s.micropolygons,
            "samples": s.samples,
            "primitives_forwarded": s.prims_forwarded,
            "grids_forwarded": s.grids_forwarded,
            "micropolygons_forwarded": s.micropolygons_forwarded,
            "grids_occluded": s.grids_occluded,
            "primitives_occluded": s.prims_occluded,
            "grids_backfacing": s.grids_backfacing,
            "archives_expanded": s.archives_expanded,
            "archive_primitives": s.archive_prims,
            "seconds": {
                "split_bound": s.ns_split as f64 * 1e-9,
                "dice": s.ns_dice as f64 * 1e-9,
                "shade": s.ns_shade as f64 * 1e-9,
                "sample": s.ns_sample as f64 * 1e-9,
                "filter": s.ns_filter as f64 * 1e-9,
            },
            "threads": {
                "count": self.occupancy.threads,
                "filing_seconds": self.occupancy.ns_filing as f64 * 1e-9,
                "busy_thread_seconds": self.occupancy.ns_busy as f64 * 1e-9,
                "idle_thread_seconds": self.occupancy.ns_idle as f64 * 1e-9,
                "busy_fraction": self.occupancy.busy_fraction(),
            },
            "peak_rss_bytes": peak_rss_bytes(),
            "textures": {
                "tile_hits": self.textures.hits,
                "tile_misses": self.textures.misses,
                "bytes_read": self.textures.bytes_read,
                "evictions": self.textures.evictions,
                "peak_bytes": self.textures.peak_bytes,
                "limit_bytes": self.textures.limit_bytes,
                "files_opened": self.textures.opens,
            },
            "files": self.files,
        })
    }

    fn to_text(&self) -> String {
        let s = &self.stats;
        let eff = if self.effects.is_empty() { "none".to_string() } else { self.effects.join(", ") };
        format!(
            "frame {} ({}x{}): {:.3} s render, {:.3} s parse\n  effects in use: {}\n  primitives: {} received by buckets (filed or forwarded), {} culled, {} split, {} eye-splits ({} diced at the eye-split limit)\n  grids: {} ({} wholly back-facing, not shaded), micropolygons diced: {}, samples: {}\n  hidden by nearer surfaces: {} primitives not diced, {} grids not sampled in a bucket\n  forwarded between buckets: {} primitives, {} grids ({} micropolygons)\n  time per stage (thread-seconds): split/bound {:.3}, dice {:.3}, shade {:.3}, sample {:.3}, filter {:.3}\n  threads: {} busy {:.1} % of the time ({:.3} thread-s idle waiting for ready buckets, {:.3} s filing before they start)\n  buckets: {}, {} reached by no primitive (ready from the start){}\n  peak memory: {}{}{}",
            self.frame,
            self.resolution.0,
            self.resolution.1,
            self.render_s,
            self.parse_s,
            eff,
            s.prims_in,
            s.prims_culled + self.culled_at_filing,
            s.splits,
            s.eye_splits,
            s.eye_split_culled,
            s.grids,
            s.grids_backfacing,
            s.micropolygons,
            s.samples,
            s.prims_occluded,
            s.grids_occluded,
            s.prims_forwarded,
            s.grids_forwarded,
            s.micropolygons_forwarded,
            s.ns_split as f64 * 1e-9,
            s.ns_dice as f64 * 1e-9,
            s.ns_shade as f64 * 1e-9,
            s.ns_sample as f64 * 1e-9,
            s.ns_filter as f64 * 1e-9,
            self.occupancy.threads,
            100.0 * self.occupancy.busy_fraction(),
            self.occupancy.ns_idle as f64 * 1e-9,
            self.occupancy.ns_filing as f64 * 1e-9,
            self.buckets,
            self.quiet_buckets,
            if self.junk_outside_bounds > 0 { format!(", {} junk items dropped outside their primitives' bounds", self.junk_outside_bounds) } else { String::new() },
            peak_rss_bytes().map(|b| format!("{:.1} MiB", b as f64 / 1048576.0)).unwrap_or_else(|| "unknown".into()),
            texture_line(&self.textures),
            if s.archives_expanded > 0 {
                format!("\n  delayed archives: {} expanded by their buckets, {} primitives built from them", s.archives_expanded, s.archive_prims)
            } else {
                String::new()
            },
        )
    }
}
