//! The scene builder: an [`RiTarget`](crate::rib::RiTarget) that keeps the graphics state
//! (options, attribute and transform stacks, lights, retained objects) and turns each frame into a
//! [`Frame`]: a [`FrameSetup`] and its camera-space primitives.

use crate::geom::Prim;
use crate::render::FrameSetup;
use crate::rib::Diagnostic;

/// One frame of a scene, ready to render.
#[derive(Clone, Debug)]
pub struct Frame {
    /// Setup (camera, hider, attributes, lights, displays...).
    pub setup: FrameSetup,
    /// Primitives in scene order.
    pub prims: Vec<Prim>,
    /// `MakeShadow` requests between the previous frame and this one: run before it renders.
    pub make_shadows: Vec<crate::shadow::MakeShadowJob>,
    /// `MakeTexture`, `MakeLatLongEnvironment`, `MakeCubeFaceEnvironment` requests between the
    /// previous frame and this one: run before it renders, before its `MakeShadow` jobs.
    pub make_textures: Vec<crate::texture::make::MakeTextureJob>,
}

impl Frame {
    /// What must happen just before the frame renders, in order: finding the folders texture
    /// names are read from, its texture-making jobs, its `MakeShadow` jobs, then finding the
    /// shadow maps its lights name. Returns located warnings (a failed job or a missing map
    /// leaves the lights concerned unshadowed, the lookups concerned at their fill value; the
    /// frame renders).
    pub fn prepare_files(&mut self, places: &dyn crate::shadow::FilePlaces) -> Vec<String> {
        self.setup.textures.resolve_dirs(places);
        let mut messages = crate::texture::make::run_make_textures(&self.make_textures, places, &self.setup.textures.dirs);
        // Names may resolve to files just made.
        crate::texture::cache::global().forget_names();
        messages.extend(crate::shadow::run_make_shadows(&self.make_shadows, places));
        messages.extend(self.setup.resolve_shadows(places));
        messages
    }
}

/// A parsed scene: its frames and every diagnostic.
#[derive(Clone, Debug, Default)]
pub struct Scene {
    /// Frames in file order.
    pub frames: Vec<Frame>,
    /// Located warnings and errors from the front end and the builder.
    pub diagnostics: Vec<Diagnostic>,
    /// How many of the frames were complete before the first syntax error (all of them when
    /// there is none): those were read from well-formed text and can be trusted.
    pub frames_before_syntax_error: usize,
    /// Features the scene uses that the renderer skips (unknown shaders, unsupported requests,
    /// ignored shader parameters), with how often: what `reyes render` summarises in one line
    /// and `--strict` refuses.
    pub skipped: std::collections::BTreeMap<String, u32>,
}

/// How to load a scene.
#[derive(Clone, Debug, Default)]
pub struct LoadOptions {
    /// Overrides applied after the scene's own options (command-line flags, sweep settings).
    pub overrides: Overrides,
    /// Confinement root for archives (default: the scene's folder).
    pub root: Option<std::path::PathBuf>,
}

/// The largest bucket edge in pixels, from the scene (`Option "limits" "bucketsize"`) or from
/// any override (`--bucket-size`, a farm job's).
pub const MAX_BUCKET_SIZE: u32 = 4096;

/// Settings that replace the scene's own (each `None` keeps the scene's value).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Overrides {
    /// Bucket edge in pixels.
    pub bucket_size: Option<u32>,
    /// PixelSamples.
    pub pixel_samples: Option<(u32, u32)>,
    /// ShadingRate for every primitive.
    pub shading_rate: Option<f32>,
    /// PixelFilter name and widths.
    pub filter: Option<(String, f32, f32)>,
    /// Crop window in pixels: x0, x1, y0, y1.
    pub crop_pixels: Option<[u32; 4]>,
    /// First display's file name.
    pub output: Option<std::path::PathBuf>,
    /// Jitter on/off.
    pub jitter: Option<bool>,
    /// Eye split limit.
    pub eye_splits: Option<u16>,
    /// Grid size limit.
    pub grid_size: Option<u32>,
    /// Crack prevention: stitch grid edges (true) or not (false).
    pub stitch_edges: Option<bool>,
    /// Occlusion culling on or off (the image is the same; off costs time).
    pub occlusion_culling: Option<bool>,
    /// Quiet buckets and filing big primitives as pieces on or off (the image is the same).
    pub quiet_buckets: Option<bool>,
    /// One texture filter for every lookup (`--texture-filter`).
    pub texture_filter: Option<crate::texture::ForcedFilter>,
    /// `specular()`'s exponent convention (`reyes render --specular`).
    pub specular: Option<crate::shade::SpecularConvention>,
    /// Write unquantized float output (for references).
    pub float_output: bool,
    /// Standard shaders found as `.sl` files run as built-ins (`Some(false)`: compiled).
    pub builtin_shaders: Option<bool>,
    /// Folders searched for shaders after the scene's own search path and folder.
    pub shader_dirs: Vec<std::path::PathBuf>,
    /// Image resolution (replaces Format's; the crop window scales with it).
    pub resolution: Option<(u32, u32)>,
    /// `Procedural "RunProgram"` may run helper programs (when the scene also asks, with
    /// `Option "reyes" "runprogram" 1`).
    pub allow_run_program: bool,
}

/// Fatal scene loading failures (per-request problems are diagnostics).
#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    /// The front end could not read the scene.
    #[error("{0}")]
    Parse(String),
    /// The scene contains no frame with a WorldBegin/WorldEnd.
    #[error("{0}: no WorldBegin/WorldEnd block: nothing to render")]
    Empty(String),
    /// No frame survived the scene's errors (an unterminated string, say, ends the file early):
    /// the first of them, which is what to fix.
    #[error("{first} ({count} error(s) in all; no frame left to render)")]
    NoFrameAfterErrors {
        /// The first error, located (`file:line:col: error: …`).
        first: String,
        /// How many errors the scene has.
        count: usize,
    },
}

/// Parses a scene file into frames. Per-request problems become diagnostics and the bad request
/// is skipped (RISpec's default error handler); only a failure to read the scene at all, a limit
/// exceeded, or a scene without any world block is an error.
pub fn load(path: &std::path::Path, opts: &LoadOptions) -> Result<Scene, SceneError> {
    let mut popts = crate::rib::ParseOptions::for_scene(path);
    popts.allow_programs = opts.overrides.allow_run_program;
    if let Some(root) = &opts.root {
        popts.root = root.clone();
    }
    let mut b = builder::SceneBuilder::new(opts.overrides.clone());
    b.set_parse_options(popts.clone());
    if let Some(root) = &opts.root {
        // A given root is a confinement (a farm job's folder): shaders are read only there.
        b.confine_shaders(root);
    }
    crate::rib::parse_file(path, &popts, &mut b).map_err(|e| SceneError::Parse(e.to_string()))?;
    finish(b, &path.display().to_string())
}

/// Parses a scene held in memory (`name` is used in messages and to resolve archives).
pub fn load_bytes(name: &str, bytes: &[u8], opts: &LoadOptions) -> Result<Scene, SceneError> {
    let mut popts = crate::rib::ParseOptions::for_scene(std::path::Path::new(name));
    popts.allow_programs = opts.overrides.allow_run_program;
    if let Some(root) = &opts.root {
        popts.root = root.clone();
    }
    let mut b = builder::SceneBuilder::new(opts.overrides.clone());
    b.set_parse_options(popts.clone());
    if let Some(root) = &opts.root {
        b.confine_shaders(root);
    }
    crate::rib::parse_bytes(name, bytes, &popts, &mut b).map_err(|e| SceneError::Parse(e.to_string()))?;
    finish(b, name)
}

fn finish(mut b: builder::SceneBuilder, name: &str) -> Result<Scene, SceneError> {
    b.number_overridden_outputs();
    if b.frames.is_empty() {
        let mut errors = b.diagnostics.iter().filter(|d| d.severity == crate::rib::Severity::Error);
        if let Some(first) = errors.next() {
            return Err(SceneError::NoFrameAfterErrors { first: first.to_string(), count: 1 + errors.count() });
        }
        return Err(SceneError::Empty(name.to_string()));
    }
    let first_syntax_error = b.diagnostics.iter().position(Diagnostic::is_syntax_error).unwrap_or(usize::MAX);
    let frames_before_syntax_error = b.frame_marks.iter().take_while(|&&mark| mark <= first_syntax_error).count();
    let skipped = b.skipped();
    Ok(Scene { frames: b.frames, diagnostics: b.diagnostics, frames_before_syntax_error, skipped })
}

pub mod builder;
pub mod memory;
pub mod run_program;
