//! The graphics state machine: options, attribute and transform stacks, lights, coordinate
//! systems and retained objects, turned into [`Frame`]s at each `WorldEnd`.
//!
//! `SceneBuilder::handle` records object definitions and motion blocks, and hands every other
//! request to the file of its [`RequestGroup`]: `structure.rs`, `options.rs`, `attributes.rs`,
//! `transforms.rs`, `geometry.rs`, `textures.rs`.

use super::{Frame, MAX_BUCKET_SIZE, Overrides};
use crate::attrs::{Attributes, Interpolation};
use crate::camera::{Camera, ProjectionKind, default_screen_window};
use crate::csg::{MAX_SOLID_DEPTH, SolidNode, SolidOp, SolidTable};
use crate::filter::{Filter, FilterKind};
use crate::geom::{self, BuildCtx, Prim};
use crate::hider::{DepthFilter, HiderConfig};
use crate::output::{self, DisplayMode, DisplaySpec, Exposure, ImageFormat, Quantize};
use crate::render::{Effects, FrameSetup, RenderLimits};
use crate::rib::{BasisSpec, Diagnostic, LightHandle, ParamList, Request, RequestGroup, RiTarget, Severity, SourceLoc, TargetAbort};
use crate::shade::{Light, SurfaceShader};
use crate::shading::ast::ShaderKind;
use glam::{Mat4, Vec3, Vec4};
use std::collections::HashMap;
use std::path::PathBuf;

mod archive;
mod attributes;
mod autoshadow;
mod geometry;
mod options;
mod structure;
mod textures;
mod transforms;

/// Most samples per pixel side accepted; beyond this memory per bucket grows without bound.
pub const MAX_PIXEL_SAMPLES: u32 = 64;
/// Widest pixel filter accepted, in pixels.
pub const MAX_FILTER_WIDTH: f32 = 16.0;
/// Narrowest pixel filter accepted, in pixels.
pub const MIN_FILTER_WIDTH: f32 = 1e-3;
/// Narrowest perspective field of view accepted, in degrees (narrower overflows raster space).
pub const MIN_FOV: f32 = 1e-4;
/// Widest perspective field of view accepted, in degrees.
pub const MAX_FOV: f32 = 179.9;
/// Largest image side accepted.
pub const MAX_RESOLUTION: i32 = 1 << 16;

/// Options: the state that is fixed for a frame at WorldBegin.
#[derive(Clone, Debug)]
struct Options {
    xres: u32,
    yres: u32,
    pixel_aspect: f32,
    frame_aspect: Option<f32>,
    screen: Option<[f32; 4]>,
    crop: [f32; 4],
    projection: ProjectionKind,
    near: f32,
    far: f32,
    clip_planes: Vec<(Vec3, Vec3)>,
    samples: (u32, u32),
    filter: Filter,
    exposure: Exposure,
    background: Option<[f32; 3]>,
    /// An Imager shader (compiled); it replaces `background`.
    imager: Option<crate::shading::instance::ShaderRef>,
    quantize_rgba: Quantize,
    quantize_z: Quantize,
    /// `Quantize "name" ...` for output variables, by name.
    quantize_named: Vec<(String, Quantize)>,
    /// Name, driver, mode, parameters and where the Display request is.
    displays: Vec<(String, String, String, ParamList, SourceLoc)>,
    jitter: bool,
    depth_filter: DepthFilter,
    bucket_size: u32,
    limits: RenderLimits,
    camera_transform: Mat4,
    /// `RelativeDetail`: scales every level-of-detail measure.
    relative_detail: f32,
    /// `Option "shadow" "bias"`.
    shadow_bias: f32,
    /// Texture searchpath and memory bound.
    textures: crate::texture::FrameTextures,
    /// `Shutter open close` (RISpec's default 0 0: no motion blur).
    shutter: [f32; 2],
    /// `Option "shutter" "offset"`: added to both shutter times (PRMan's meaning), so that
    /// motion blocks can carry absolute frame times while `Shutter` stays per-frame.
    shutter_offset: f32,
    /// `DepthOfField fstop focallength focaldistance`, when the aperture is finite.
    depth_of_field: Option<[f32; 3]>,
    /// `Option "render" "multipass" 1`: automatic shadow passes (Aqsis), see [`autoshadow`].
    multipass: bool,
    /// `Option "user"` values by name, for RSL `option("user:name", v)`.
    user: Vec<(String, crate::attrs::UserValue)>,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            xres: 640,
            yres: 480,
            pixel_aspect: 1.0,
            frame_aspect: None,
            screen: None,
            crop: [0.0, 1.0, 0.0, 1.0],
            projection: ProjectionKind::Orthographic,
            near: f32::EPSILON,
            far: f32::INFINITY,
            clip_planes: Vec::new(),
            samples: (2, 2),
            filter: Filter { kind: FilterKind::Gaussian, xwidth: 2.0, ywidth: 2.0 },
            exposure: Exposure::default(),
            background: None,
            imager: None,
            quantize_rgba: Quantize::default(),
            quantize_z: Quantize { zero: 0, one: 0, min: 0, max: 0, dither: 0.0 },
            quantize_named: Vec::new(),
            displays: Vec::new(),
            jitter: true,
            depth_filter: DepthFilter::Min,
            bucket_size: 16,
            limits: RenderLimits::default(),
            camera_transform: Mat4::IDENTITY,
            relative_detail: 1.0,
            shadow_bias: 0.0,
            textures: crate::texture::FrameTextures::default(),
            shutter: [0.0, 0.0],
            shutter_offset: 0.0,
            depth_of_field: None,
            multipass: false,
            user: Vec::new(),
        }
    }
}

impl Options {
    /// The shutter is open for a while: motion blocks blur.
    fn shutter_open(&self) -> bool {
        self.shutter[1] > self.shutter[0]
    }
    /// Shutter open and close times on the motion blocks' time line (the offset added).
    fn shutter_times(&self) -> [f32; 2] {
        [self.shutter[0] + self.shutter_offset, self.shutter[1] + self.shutter_offset]
    }
}

/// The current transform at each key of a motion block that moved it (the builder's `ctm`
/// holds its value at shutter open for everything that does not move).
#[derive(Clone, Debug, PartialEq)]
struct MovingTransform {
    times: Vec<f32>,
    mats: Vec<Mat4>,
}

/// A `MotionBegin` block being collected: its times, where it began, and its requests.
#[derive(Debug)]
struct MotionBlock {
    times: Vec<f32>,
    loc: SourceLoc,
    requests: Vec<(Request, SourceLoc)>,
}

/// Attribute state on the stack (the transform is kept beside it).
#[derive(Clone, Debug)]
struct AttrState {
    attrs: Attributes,
    /// Orientation is "rh"/"inside" relative to the default.
    reverse_orientation: bool,
    ubasis: Mat4,
    vbasis: Mat4,
    ustep: u32,
    vstep: u32,
    /// The `Detail` box's corners in camera space (transformed when it was given).
    detail_box: Option<[Vec3; 8]>,
    /// The current `TrimCurve` loops, for the NuPatches that follow.
    trim: Option<std::sync::Arc<geom::trim::TrimSet>>,
    /// `Attribute "autoshadows"`, read by the lights declared under it.
    autoshadow: autoshadow::AutoShadowAttr,
}

impl AttrState {
    /// The context geometry is built in under this state (every motion key of a primitive is
    /// built in the same one, with its own matrix).
    fn build_ctx<'a>(&self, object_to_camera: Mat4, attrs: &'a Attributes, attr_index: u32, next_id: &'a mut u32, camera: Option<&'a Camera>) -> BuildCtx<'a> {
        BuildCtx { object_to_camera, attrs, attr_index, ubasis: self.ubasis, vbasis: self.vbasis, ustep: self.ustep, vstep: self.vstep, next_id, camera }
    }
}

impl Default for AttrState {
    fn default() -> Self {
        AttrState {
            attrs: Attributes::default(),
            reverse_orientation: false,
            ubasis: geom::basis::named("bezier").map(|b| b.0).unwrap_or(Mat4::IDENTITY),
            vbasis: geom::basis::named("bezier").map(|b| b.0).unwrap_or(Mat4::IDENTITY),
            ustep: 3,
            vstep: 3,
            detail_box: None,
            trim: None,
            autoshadow: autoshadow::AutoShadowAttr::default(),
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Block {
    Frame,
    World,
    Attribute,
    Transform,
    Solid,
}

/// Receives RI calls and builds frames.
pub struct SceneBuilder {
    overrides: Overrides,
    /// The scene's compiled shaders and where to find more.
    shaders: crate::shading::library::ShaderLibrary,
    /// Shader names whose compile error has been reported.
    reported_shader_errors: std::collections::HashSet<String>,
    /// `ErrorHandler "abort"` is in effect: the first error the builder itself finds (a
    /// well-formed request it cannot use) ends the scene, as the parser's own errors do.
    abort_on_error: bool,
    options: Options,
    frame_options: Vec<Options>,
    attr: AttrState,
    ctm: Mat4,
    stack: Vec<(Block, AttrState, Mat4, Option<MovingTransform>)>,
    in_world: bool,
    frame_number: i32,
    frames_made: u32,
    // per-world state
    attr_table: Vec<Attributes>,
    attr_index: HashMap<String, u32>,
    /// The entry [`Self::current_attr_index`] last returned.
    last_attr_index: Option<u32>,
    lights: Vec<Light>,
    light_handles: HashMap<LightHandle, u32>,
    prims: Vec<Prim>,
    next_prim_id: u32,
    coord_systems: HashMap<String, Mat4>,
    world_to_camera: Mat4,
    /// The current world's camera (fixed at WorldBegin), for level-of-detail measures.
    world_camera: Option<Camera>,
    /// `Procedural "RunProgram"` helpers started so far.
    run_programs: super::run_program::RunPrograms,
    /// The scene asked for RunProgram (`Option "reyes" "runprogram" 1`).
    run_program_requested: bool,
    /// `Skew` as RISpec's letter (`Option "reyes" "skewconvention" "rispec"`) rather than as
    /// BMRT and Aqsis compute it (see [`skew_matrix`]).
    skew_rispec: bool,
    /// How long one RunProgram answer may take (`Option "reyes" "runprogramtimeout" [s]`).
    run_program_timeout: std::time::Duration,
    /// The world's solids (`SolidBegin`/`SolidEnd`).
    solids: SolidTable,
    /// Per open `SolidBegin` block: its node, or `None` when the block made none (an error, or
    /// nested in a primitive).
    solid_stack: Vec<Option<u32>>,
    // retained objects
    objects: HashMap<LightHandle, Vec<(Request, SourceLoc)>>,
    recording: Option<(LightHandle, Vec<(Request, SourceLoc)>)>,
    instancing_depth: u32,
    /// The motion block being collected.
    motion: Option<MotionBlock>,
    /// The current transform's motion keys, when a motion block moved it (or the camera).
    moving_ctm: Option<MovingTransform>,
    /// The predeclared names and every `Declare` so far (RIB's table, which the parser keeps too).
    decls: crate::rib::decl::DeclTable,
    /// The camera's motion keys (world to camera), fixed at WorldBegin.
    moving_world: Option<MovingTransform>,
    /// "Moving attributes are treated as constant" was said (once per scene).
    constant_motion_noted: bool,
    /// The world's moving primitives' keys.
    motion_table: geom::MotionTable,
    /// How the scene is parsed, for archives read later (DelayedReadArchive).
    parse_opts: Option<crate::rib::ParseOptions>,
    delayed_depth: u32,
    /// Each archive file named by a DelayedReadArchive, parsed once (by the name given).
    archive_cache: HashMap<String, std::sync::Arc<archive::ParsedArchive>>,
    /// The outermost delayed archive being played, collecting its deferred geometry.
    collecting: Option<archive::Collecting>,
    /// Per cached archive request (by address): building it succeeded when it was checked.
    validated_requests: HashMap<usize, bool>,
    /// The world's deferred geometry requests, and their indices by address.
    deferred_requests: geom::archive::DeferredRequests,
    deferred_known: HashMap<usize, u32>,
    /// The current world's pixel filter radius, for culling archives off the image.
    world_filter_radius: (f32, f32),
    /// `MakeShadow` requests since the last frame: they run before the next one renders.
    make_shadows: Vec<crate::shadow::MakeShadowJob>,
    /// `MakeTexture` and the environment-making requests since the last frame: they run before
    /// the next one renders.
    make_textures: Vec<crate::texture::make::MakeTextureJob>,
    /// Per frame made: `-o` named one of its displays.
    output_overridden: Vec<bool>,
    /// The world has geometry with an `Os` variable below 1.
    primvar_opacity: bool,
    /// The names of the world's primitive variables: a shader parameter of one of these names
    /// may be set per primitive, so its instance value does not decide which code runs
    /// ([`crate::shading::reach`]).
    primvar_names: std::collections::BTreeSet<String>,
    /// The attribute entries the world's primitives use (the table itself lasts the scene).
    world_attrs: std::collections::BTreeSet<u32>,
    /// A framebuffer display has been reported (once per scene: it writes nothing).
    framebuffer_noted: bool,
    /// How many of `lights` were declared outside any world (they come first).
    lights_outside_world: usize,
    /// Per frame made: how many diagnostics there were when it was complete.
    pub(super) frame_marks: Vec<usize>,
    /// The world's requests, recorded for automatic shadow passes (multipass scenes only).
    world_log: Option<autoshadow::WorldLog>,
    /// An automatic shadow pass is replaying the world.
    replaying_world: bool,
    /// Output.
    pub frames: Vec<Frame>,
    /// Diagnostics from the builder and the front end.
    pub diagnostics: Vec<Diagnostic>,
    /// Shader names that were unknown (fell back to defaultsurface), with counts.
    pub unknown_shaders: HashMap<String, u32>,
    /// Geometry requests the renderer cannot draw yet, with counts.
    pub unsupported: HashMap<String, u32>,
}

fn diag(severity: Severity, loc: &SourceLoc, code: &'static str, message: impl Into<String>) -> Diagnostic {
    Diagnostic { severity, loc: loc.clone(), message: message.into(), code }
}

fn finite_all(v: &[f32]) -> bool {
    v.iter().all(|x| x.is_finite())
}

impl SceneBuilder {
    /// A builder applying `overrides` to every frame.
    pub fn new(overrides: Overrides) -> Self {
        let mut shaders = crate::shading::library::ShaderLibrary::new(std::path::Path::new("."));
        shaders.prefer_builtins = overrides.builtin_shaders.unwrap_or(true);
        shaders.extra_dirs.clone_from(&overrides.shader_dirs);
        SceneBuilder {
            overrides,
            abort_on_error: false,
            options: Options::default(),
            frame_options: Vec::new(),
            attr: AttrState::default(),
            ctm: Mat4::IDENTITY,
            stack: Vec::new(),
            in_world: false,
            frame_number: 0,
            frames_made: 0,
            attr_table: Vec::new(),
            attr_index: HashMap::new(),
            last_attr_index: None,
            lights: Vec::new(),
            light_handles: HashMap::new(),
            prims: Vec::new(),
            next_prim_id: 0,
            coord_systems: HashMap::new(),
            world_to_camera: Mat4::IDENTITY,
            world_camera: None,
            run_programs: Default::default(),
            run_program_requested: false,
            skew_rispec: false,
            run_program_timeout: super::run_program::DEFAULT_TIMEOUT,
            solids: SolidTable::default(),
            solid_stack: Vec::new(),
            objects: HashMap::new(),
            recording: None,
            instancing_depth: 0,
            motion: None,
            moving_ctm: None,
            decls: crate::rib::decl::DeclTable::new(),
            moving_world: None,
            constant_motion_noted: false,
            motion_table: geom::MotionTable::default(),
            parse_opts: None,
            delayed_depth: 0,
            archive_cache: HashMap::new(),
            collecting: None,
            validated_requests: HashMap::new(),
            deferred_requests: Default::default(),
            deferred_known: HashMap::new(),
            world_filter_radius: (0.0, 0.0),
            make_shadows: Vec::new(),
            make_textures: Vec::new(),
            output_overridden: Vec::new(),
            primvar_opacity: false,
            primvar_names: Default::default(),
            world_attrs: Default::default(),
            framebuffer_noted: false,
            lights_outside_world: 0,
            frame_marks: Vec::new(),
            world_log: None,
            replaying_world: false,
            frames: Vec::new(),
            diagnostics: Vec::new(),
            unknown_shaders: HashMap::new(),
            shaders,
            reported_shader_errors: Default::default(),
            unsupported: HashMap::new(),
        }
    }

    /// Reads shader files only under `root` (and the files they include).
    pub fn confine_shaders(&mut self, root: &std::path::Path) {
        self.shaders.confine = Some(root.to_path_buf());
    }

    /// Remembers the parse options, so archives named by `Procedural "DelayedReadArchive"` are
    /// read with the same confinement and limits.
    pub fn set_parse_options(&mut self, opts: crate::rib::ParseOptions) {
        let prefer = self.shaders.prefer_builtins;
        self.shaders = crate::shading::library::ShaderLibrary::new(&opts.root);
        self.shaders.prefer_builtins = self.overrides.builtin_shaders.unwrap_or(prefer);
        self.shaders.extra_dirs.clone_from(&self.overrides.shader_dirs);
        self.parse_opts = Some(opts);
    }

    /// Counts a use of a shader that cannot be used; true the first time `name` is seen, when
    /// its warning is due (one per name, at its first use).
    fn count_unknown_shader(&mut self, name: &str) -> bool {
        let count = self.unknown_shaders.entry(name.to_string()).or_default();
        *count += 1;
        *count == 1
    }

    /// Every feature the scene uses that the renderer skips, with how often: unknown shaders
    /// (`shader "name"`) and the [`Self::unsupported`] requests and parameters.
    pub fn skipped(&self) -> std::collections::BTreeMap<String, u32> {
        let mut all: std::collections::BTreeMap<String, u32> = self.unsupported.iter().map(|(k, v)| (k.clone(), *v)).collect();
        for (name, count) in &self.unknown_shaders {
            *all.entry(format!("shader \"{name}\"")).or_default() += count;
        }
        all
    }

    fn warn(&mut self, loc: &SourceLoc, code: &'static str, msg: impl Into<String>) {
        self.diagnostics.push(diag(Severity::Warning, loc, code, msg));
    }
    fn error(&mut self, loc: &SourceLoc, code: &'static str, msg: impl Into<String>) {
        self.diagnostics.push(diag(Severity::Error, loc, code, msg));
    }

    /// The current transform at time `t`.
    fn ctm_at(&self, t: f32) -> Mat4 {
        self.moving_ctm.as_ref().map_or(self.ctm, |m| crate::motion::blend_matrices(&m.times, &m.mats, t))
    }

    /// The transform `Identity` (and `Transform`'s base) sets at time `t`: world to camera in a
    /// world (moving with the camera), the identity outside one.
    fn base_at(&self, t: f32) -> Mat4 {
        if !self.in_world {
            return Mat4::IDENTITY;
        }
        self.moving_world.as_ref().map_or(self.world_to_camera, |m| crate::motion::blend_matrices(&m.times, &m.mats, t))
    }

    /// The matrix a relative transform request (Translate, Rotate, Scale, Skew,
    /// ConcatTransform) multiplies the current one by, or `None` (with an error) when it is
    /// degenerate or not one of those.
    fn relative_matrix(&mut self, req: &Request, loc: &SourceLoc) -> Option<Mat4> {
        match req {
            Request::Translate(t) => Some(Mat4::from_translation(Vec3::from(*t))),
            Request::Scale(s) => Some(Mat4::from_scale(Vec3::from(*s))),
            Request::ConcatTransform(m) => Some(Mat4::from_cols_array(m)),
            Request::Perspective(fov) => {
                let m = perspective_matrix(*fov);
                if m.is_none() {
                    self.error(loc, "bad-number", format!("Perspective field of view {fov} must lie strictly between 0 and 180 degrees; ignored"));
                }
                m
            }
            Request::Rotate { angle, axis } => {
                let a = Vec3::from(*axis);
                if a.length_squared() > 0.0 && a.is_finite() && angle.is_finite() {
                    Some(Mat4::from_axis_angle(a.normalize(), angle.to_radians()))
                } else {
                    self.error(loc, "bad-number", "Rotate about a zero or non-finite axis; ignored");
                    None
                }
            }
            Request::Skew { angle, d1, d2 } => {
                let convention = if self.skew_rispec { SkewConvention::RiSpec } else { SkewConvention::Bmrt };
                let m = skew_matrix(*angle, Vec3::from(*d1), Vec3::from(*d2), convention);
                if m.is_none() {
                    self.error(loc, "bad-number", "Skew with degenerate directions or angle; ignored");
                }
                m
            }
            _ => None,
        }
    }

    /// Ends a motion block: checks it (times increasing, one request per time, all of one
    /// kind) and applies it — transforms become the current transform's keys, geometry a
    /// moving primitive, anything else its first request (RISpec lets a renderer treat moving
    /// attributes as constant; said once). A block that fails a check is reported where it
    /// went wrong and its first request applied, so nothing before it is lost.
    fn motion_end(&mut self, block: MotionBlock, end: &SourceLoc) {
        let MotionBlock { times, loc, mut requests } = block;
        if requests.is_empty() {
            self.warn(&loc, "motion", "empty motion block; ignored");
            return;
        }
        let problem = if !finite_all(&times) || times.windows(2).any(|w| w[0] >= w[1]) {
            Some((loc.clone(), format!("MotionBegin times {} must be finite and strictly increasing", rib_floats(&times))))
        } else if requests.len() != times.len() {
            Some((end.clone(), format!("motion block holds {} requests for {} times {}", requests.len(), times.len(), rib_floats(&times))))
        } else if let Some((r, l)) = requests.iter().find(|(r, _)| r.name() != requests[0].0.name()) {
            Some((l.clone(), format!("motion block mixes {} with {}", requests[0].0.name(), r.name())))
        } else {
            None
        };
        if let Some((at, message)) = problem {
            self.error(&at, "motion", format!("{message}; only its first request is used"));
            let (first, first_loc) = requests.swap_remove(0);
            self.handle(first, &first_loc);
            return;
        }
        let kind = &requests[0].0;
        let is_transform = matches!(
            kind,
            Request::Translate(_)
                | Request::Rotate { .. }
                | Request::Scale(_)
                | Request::Skew { .. }
                | Request::ConcatTransform(_)
                | Request::Transform(_)
                | Request::Identity
                | Request::Perspective(_)
        );
        if is_transform {
            self.motion_transform(times, &requests);
        } else if kind.geometry_params().is_some() || kind.is_quadric() {
            let keys: Vec<(&Request, f32)> = requests.iter().map(|(r, _)| r).zip(times.iter().copied()).collect();
            self.geometry_keyed(&keys, &requests[0].1);
        } else {
            if !self.constant_motion_noted {
                self.constant_motion_noted = true;
                self.warn(&loc, "motion", format!("{} in a motion block is treated as constant over the shutter (its first value is used; said once)", kind.name()));
            }
            let (first, first_loc) = requests.swap_remove(0);
            self.handle(first, &first_loc);
        }
    }

    /// A motion block of transforms: the current transform gets one key per time.
    fn motion_transform(&mut self, times: Vec<f32>, requests: &[(Request, SourceLoc)]) {
        let mut mats = Vec::with_capacity(times.len());
        for ((req, loc), &t) in requests.iter().zip(&times) {
            let before = self.ctm_at(t);
            let m = match req {
                Request::Identity => self.base_at(t),
                Request::Transform(m) => {
                    let m = Mat4::from_cols_array(m);
                    if finite_all(&m.to_cols_array()) { self.base_at(t) * m } else { before }
                }
                r => match self.relative_matrix(r, loc) {
                    Some(m) if finite_all(&m.to_cols_array()) => before * m,
                    _ => before,
                },
            };
            mats.push(m);
        }
        let moving = MovingTransform { times, mats };
        // Everything that does not move (attributes, coordinate systems, lights) sees the
        // transform at shutter open; a closed shutter keeps only that.
        self.ctm = crate::motion::blend_matrices(&moving.times, &moving.mats, self.options.shutter_times()[0]);
        self.moving_ctm = self.options.shutter_open().then_some(moving);
    }

    fn push(&mut self, b: Block) {
        self.stack.push((b, self.attr.clone(), self.ctm, self.moving_ctm.clone()));
    }

    fn pop(&mut self, want: Block, loc: &SourceLoc, name: &str) {
        match self.stack.last() {
            Some((b, ..)) if *b == want => {
                if let Some((_, a, m, moving)) = self.stack.pop() {
                    if want != Block::Transform {
                        self.attr = a;
                    }
                    self.ctm = m;
                    self.moving_ctm = moving;
                }
            }
            _ => self.error(loc, "nesting", format!("{name} without a matching begin")),
        }
    }

    /// Index of the current attribute snapshot in the frame's table (deduplicated).
    fn current_attr_index(&mut self) -> u32 {
        let mut a = self.attr.attrs.clone();
        // Compiled shaders use "object" space; polygons' default s, t (object x, y) need it
        // too when a built-in shader reads them (a texture map).
        if a.has_programs() || !a.surface.texture_name.is_empty() {
            a.object_to_camera = Some(self.ctm.to_cols_array());
        }
        // Orientation vs the handedness of the current transform decides the normal flip.
        a.flip_normals = (self.ctm.determinant() < 0.0) != self.attr.reverse_orientation;
        if let Some(sr) = self.overrides.shading_rate {
            a.shading_rate = sr;
        }
        // Runs of primitives usually share their attributes: comparing with the last entry
        // handed out is far cheaper than formatting the key.
        if let Some(i) = self.last_attr_index
            && self.attr_table.get(i as usize) == Some(&a)
        {
            return i;
        }
        let key = format!("{a:?}");
        let i = match self.attr_index.get(&key) {
            Some(&i) => i,
            None => {
                let i = self.attr_table.len() as u32;
                self.attr_table.push(a);
                self.attr_index.insert(key, i);
                i
            }
        };
        self.last_attr_index = Some(i);
        i
    }

    /// What the frame must know of a geometry request's primitive variables: opacity given per
    /// primitive (an `Os` below 1) needs the visible-point lists as much as an Opacity attribute
    /// does, and every variable's name may set a shader parameter of that name.
    pub(super) fn note_primvars(&mut self, req: &Request) {
        let Some(params) = req.geometry_params() else {
            return;
        };
        if params.floats("Os").is_some_and(|os| os.iter().any(|&o| o < 1.0)) {
            self.primvar_opacity = true;
        }
        for p in &params.0 {
            if !self.primvar_names.contains(&p.name) {
                self.primvar_names.insert(p.name.clone());
            }
        }
    }

    /// Geometry with motion keys: request and time per key. With the shutter closed, only the
    /// key nearest the shutter's time is drawn, where the transform is then.
    fn geometry_keyed(&mut self, keys: &[(&Request, f32)], loc: &SourceLoc) {
        let open = self.options.shutter_times()[0];
        if !self.options.shutter_open() || keys.len() < 2 {
            let nearest = keys.iter().min_by(|a, b| (a.1 - open).abs().total_cmp(&(b.1 - open).abs()));
            if let Some(&(req, _)) = nearest {
                self.geometry_at_keys(&[(req, self.ctm_at(open))], None, loc);
            }
            return;
        }
        let with_matrices: Vec<(&Request, Mat4)> = keys.iter().map(|&(r, t)| (r, self.ctm_at(t))).collect();
        let times: std::sync::Arc<[f32]> = keys.iter().map(|k| k.1).collect();
        self.geometry_at_keys(&with_matrices, Some(times), loc);
    }

    /// Builds the primitive of `keys` (request and object → camera matrix per motion key; the
    /// key times given when there are several): one primitive, moving when there are keys.
    fn geometry_at_keys(&mut self, keys: &[(&Request, Mat4)], times: Option<std::sync::Arc<[f32]>>, loc: &SourceLoc) {
        let Some(&(req, object_to_camera)) = keys.first() else { return };
        if !self.in_world {
            self.error(loc, "nesting", format!("{} outside WorldBegin/WorldEnd; ignored", req.name()));
            return;
        }
        if self.attr.attrs.solid.is_none() && self.solid_stack.iter().any(Option::is_some) {
            self.warn(loc, "bad-solid", format!("{} inside a SolidBegin block but outside any SolidBegin \"primitive\" is drawn as ordinary geometry", req.name()));
        }
        self.note_primvars(req);
        for note in geom::notes(req) {
            self.warn(loc, "unsupported", note);
        }
        let attr_index = self.current_attr_index();
        self.world_attrs.insert(attr_index);
        let attrs = self.attr_table[attr_index as usize].clone();
        let first_id = self.next_prim_id;
        let mut ctx = self.attr.build_ctx(object_to_camera, &attrs, attr_index, &mut self.next_prim_id, self.world_camera.as_ref());
        let first_prim = self.prims.len();
        let result = geom::build(req, &mut ctx, &mut self.prims);
        if let Some(trim) = &self.attr.trim {
            for prim in &mut self.prims[first_prim..] {
                // Freshly built, so the set is not shared yet.
                if let geom::Shape::NurbsSpans { set, .. } | geom::Shape::NurbsSpan { set, .. } = &mut prim.shape
                    && let Some(set) = std::sync::Arc::get_mut(set)
                {
                    set.trim = Some(trim.clone());
                }
            }
        }
        if self.prims[first_prim..].iter().any(|p| p.shape.lowers_opacity()) {
            self.primvar_opacity = true;
        }
        if let Err(e) = result {
            match e {
                geom::GeomError::Unsupported(_) => {
                    *self.unsupported.entry(req.name().to_string()).or_default() += 1;
                    self.warn(loc, "unsupported", format!("{e}; skipped"));
                }
                geom::GeomError::NotDrawable(_) => self.warn(loc, "not-drawn", format!("{}: {e}; skipped", req.name())),
                _ => self.error(loc, "bad-geometry", format!("{}: {e}; skipped", req.name())),
            }
            return;
        }
        let Some(times) = times else { return };
        // The later keys: built the same way (the same primitive id), each checked to have
        // the first key's topology.
        let mut shapes = Vec::with_capacity(keys.len() - 1);
        for &(key_req, key_matrix) in &keys[1..] {
            let mut next_id = first_id;
            let mut ctx = self.attr.build_ctx(key_matrix, &attrs, attr_index, &mut next_id, self.world_camera.as_ref());
            let mut made = Vec::new();
            let built = geom::build(key_req, &mut ctx, &mut made);
            match (built, made.pop(), self.prims.get(first_prim)) {
                (Ok(()), Some(p), Some(first)) if made.is_empty() && geom::same_topology(&first.shape, &p.shape) => shapes.push(p.shape),
                (Err(e), ..) => {
                    self.error(loc, "motion", format!("{} motion key: {e}; drawn unmoving at its first key", req.name()));
                    return;
                }
                _ => {
                    self.error(loc, "motion", format!("{} motion keys differ in topology (vertex counts, sizes); drawn unmoving at its first key", req.name()));
                    return;
                }
            }
        }
        // Points are ordered along the screen per key; a moving set takes its first key's order at
        // every key, so that point `i` is the same point (in the same grid) through the shutter.
        if let Request::Points { params } = req {
            let mut next_id = first_id;
            let ctx = self.attr.build_ctx(object_to_camera, &attrs, attr_index, &mut next_id, self.world_camera.as_ref());
            let order = match geom::points::build_in_scene_order(params, &ctx) {
                Ok(Some(set)) => set.screen_order(),
                _ => Vec::new(),
            };
            for (shape, &(key_req, key_matrix)) in shapes.iter_mut().zip(&keys[1..]) {
                let Request::Points { params } = key_req else { continue };
                let mut next_id = first_id;
                let ctx = self.attr.build_ctx(key_matrix, &attrs, attr_index, &mut next_id, self.world_camera.as_ref());
                if let (Ok(Some(mut set)), geom::Shape::Points { set: key_set, .. }) = (geom::points::build_in_scene_order(params, &ctx), &mut *shape) {
                    set.permute(&order);
                    *key_set = std::sync::Arc::new(set);
                }
            }
        }
        if let Some(first) = self.prims.get(first_prim) {
            self.motion_table.insert(first.key.id, geom::PrimMotion { times, shapes });
        }
    }

    /// With an output override (`-o FILE`) and several frames, gives each frame's first display
    /// the frame's number before the extension (`out.0001.png`, `out.0002.png`), or its ordinal
    /// when the scene repeats a frame number: otherwise every frame would overwrite one file.
    pub(super) fn number_overridden_outputs(&mut self) {
        let Some(out) = self.overrides.output.clone() else { return };
        // Only frames with an image display take -o (a shadow pass writes only its depth map).
        let overridden: Vec<usize> = (0..self.frames.len()).filter(|&k| self.output_overridden.get(k).copied().unwrap_or(false)).collect();
        if overridden.len() < 2 {
            return;
        }
        let numbers: Vec<i64> = overridden.iter().map(|&k| i64::from(self.frames[k].setup.frame)).collect();
        let distinct = numbers.iter().collect::<std::collections::HashSet<_>>().len() == numbers.len();
        let stem = out.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
        let ext = out.extension().map(|e| format!(".{}", e.to_string_lossy())).unwrap_or_default();
        for (ordinal, &k) in overridden.iter().enumerate() {
            let n = if distinct { numbers[ordinal] } else { ordinal as i64 + 1 };
            if let Some(d) = self.frames[k].setup.displays.iter_mut().find(|d| d.format != ImageFormat::DepthMap) {
                d.path = out.with_file_name(format!("{stem}.{n:04}{ext}"));
            }
        }
    }

    /// A compiled shader for `name`, when a file for it exists: `Some(Ok)` bound to `params`,
    /// `Some(Err)` when it does not compile or is of another kind (reported once per name),
    /// `None` when there is no file or the file is a standard shader (use the built-in).
    fn program_shader(&mut self, name: &str, params: &ParamList, loc: &SourceLoc, kind: ShaderKind) -> Option<Result<crate::shading::instance::ShaderRef, ()>> {
        use crate::shading::library::Found;
        match self.shaders.find(name) {
            Found::NotFound | Found::Builtin(_) => None,
            Found::Failed(e) => {
                if self.reported_shader_errors.insert(name.to_string()) {
                    self.error(loc, "shader-compile", format!("shader \"{name}\" cannot be used: {e}; using defaultsurface"));
                }
                Some(Err(()))
            }
            Found::Program(index) => {
                let Some(program) = self.shaders.programs().get(index as usize).cloned() else { return Some(Err(())) };
                if program.kind != kind {
                    if self.reported_shader_errors.insert(format!("{name}/{kind:?}")) {
                        self.error(loc, "shader-kind", format!("shader \"{name}\" is a {} shader, not {}; ignored", program.kind.keyword(), kind.keyword()));
                    }
                    return Some(Err(()));
                }
                let (r, warnings) = crate::shading::instance::bind(&program, index, params, self.ctm);
                for w in warnings {
                    self.warn(loc, "shader-param", w);
                }
                Some(Ok(r))
            }
        }
    }

    /// The options in effect: the scene's, with the resolution override applied.
    fn effective_options(&self) -> Options {
        let mut o = self.options.clone();
        if let Some((x, y)) = self.overrides.resolution {
            o.xres = x.clamp(1, MAX_RESOLUTION as u32);
            o.yres = y.clamp(1, MAX_RESOLUTION as u32);
        }
        o
    }

    fn frame_setup(&mut self, loc: &SourceLoc) -> FrameSetup {
        let o = self.effective_options();
        let ov = self.overrides.clone();
        let mut crop = [
            ((o.xres as f32 * o.crop[0]).ceil() as u32).min(o.xres),
            ((o.xres as f32 * o.crop[1]).ceil() as u32).min(o.xres),
            ((o.yres as f32 * o.crop[2]).ceil() as u32).min(o.yres),
            ((o.yres as f32 * o.crop[3]).ceil() as u32).min(o.yres),
        ];
        if let Some(c) = ov.crop_pixels {
            crop = [c[0].min(o.xres), c[1].min(o.xres), c[2].min(o.yres), c[3].min(o.yres)];
            if crop != c {
                self.warn(
                    loc,
                    "bad-option",
                    format!(
                        "crop window {},{},{},{} reaches past the {}x{} image; rendering {},{},{},{}",
                        c[0], c[1], c[2], c[3], o.xres, o.yres, crop[0], crop[1], crop[2], crop[3]
                    ),
                );
            }
        }
        if crop[1] <= crop[0] || crop[3] <= crop[2] {
            self.error(loc, "bad-option", "crop window is empty; rendering the whole image");
            crop = [0, o.xres, 0, o.yres];
        }
        let camera = frame_camera(&o, crop);
        let (mut sx, mut sy) = ov.pixel_samples.unwrap_or(o.samples);
        sx = sx.clamp(1, MAX_PIXEL_SAMPLES);
        sy = sy.clamp(1, MAX_PIXEL_SAMPLES);
        let mut filter = o.filter;
        if let Some((name, xw, yw)) = &ov.filter
            && let Some(k) = Filter::kind_from_name(name)
        {
            filter = Filter { kind: k, xwidth: *xw, ywidth: *yw };
        }
        filter.xwidth = filter.xwidth.clamp(MIN_FILTER_WIDTH, MAX_FILTER_WIDTH);
        filter.ywidth = filter.ywidth.clamp(MIN_FILTER_WIDTH, MAX_FILTER_WIDTH);
        let mut limits = o.limits;
        if let Some(e) = ov.eye_splits {
            limits.eye_splits = e;
        }
        if let Some(g) = ov.grid_size {
            limits.grid_size = g.max(1);
        }
        if let Some(s) = ov.stitch_edges {
            limits.stitch_edges = s;
        }
        if let Some(c) = ov.occlusion_culling {
            limits.occlusion_culling = c;
        }
        if let Some(q) = ov.quiet_buckets {
            limits.quiet_buckets = q;
        }
        if let Some(c) = ov.specular {
            limits.specular = c;
        }
        let mut displays = Vec::new();
        let mut aovs = crate::aov::FrameAovs::default();
        // Where each output variable was first asked for (for the warnings about it).
        let mut aov_locs: Vec<(String, SourceLoc)> = Vec::new();
        // Without a Display, the image goes to "ri.pic" (a TIFF), as in PRMan and Aqsis: the
        // suites' scenes that have no Display line are compared against that file.
        let raw = if o.displays.is_empty() { vec![("ri.pic".to_string(), "file".to_string(), "rgba".to_string(), ParamList::default(), loc.clone())] } else { o.displays.clone() };
        // `-o FILE` names the first image display: depth maps for shadows keep their names,
        // since the frames that read them look them up by those names.
        let is_depth_map = |driver: &str| matches!(driver.to_ascii_lowercase().as_str(), "zfile" | "shadow");
        let overridden_index = ov.output.as_ref().and_then(|_| raw.iter().position(|(_, driver, _, _, _)| !is_depth_map(driver)));
        self.output_overridden.push(overridden_index.is_some());
        for (k, (name, driver, mode, params, display_loc)) in raw.iter().enumerate() {
            let mut path = PathBuf::from(name);
            let overridden = Some(k) == overridden_index;
            if overridden && let Some(p) = &ov.output {
                path = p.clone();
            }
            // There is no window to show a framebuffer display in: it writes nothing (unless -o
            // names it), and says so once per scene.
            if driver.eq_ignore_ascii_case("framebuffer") && !overridden {
                if !self.framebuffer_noted {
                    self.framebuffer_noted = true;
                    self.diagnostics.push(diag(
                        Severity::Note,
                        display_loc,
                        "framebuffer",
                        format!("Display \"{name}\" \"framebuffer\": there is no window here, so nothing is shown or written for it (-o FILE writes the image)"),
                    ));
                }
                continue;
            }
            // `-o FILE` picks the format from FILE's extension, whatever the scene's driver.
            let mut format = output::format_for(if overridden { "" } else { driver.as_str() }, &path);
            let depth_map = format == ImageFormat::DepthMap;
            if depth_map && !mode.eq_ignore_ascii_case("z") {
                self.warn(loc, "bad-display", format!("Display \"{name}\" \"{driver}\" writes depth for shadows: mode \"{mode}\" taken as \"z\""));
            }
            let mode = if depth_map { "z" } else { mode.as_str() };
            let variable = crate::aov::parse_mode(mode).map(|request| request.name).ok();
            let mode = match mode {
                "rgb" => DisplayMode::Rgb,
                "rgba" => DisplayMode::Rgba,
                "z" => DisplayMode::Z,
                "a" => DisplayMode::A,
                "rgbaz" | "rgbz" => DisplayMode::Rgbaz,
                other => match crate::aov::parse_mode(other).and_then(|request| aovs.add(&request)) {
                    Ok((offset, width)) => {
                        if let Some(v) = variable.as_ref().filter(|v| !aov_locs.iter().any(|(n, _)| n == *v)) {
                            aov_locs.push((v.clone(), display_loc.clone()));
                        }
                        DisplayMode::Aov { offset, width }
                    }
                    // As Aqsis does: a mode that is not a variable makes no display.
                    Err(e) => {
                        self.warn(display_loc, "bad-display", format!("Display \"{name}\": {e}; nothing is written for it"));
                        continue;
                    }
                },
            };
            let mut quantize = match mode {
                DisplayMode::Z => o.quantize_z,
                // Output variables are floats unless `Quantize "name"` or the display says
                // otherwise (as in Aqsis).
                DisplayMode::Aov { .. } => o.quantize_named.iter().find(|(n, _)| Some(n) == variable.as_ref()).map_or(Quantize::FLOAT, |(_, q)| *q),
                _ => o.quantize_rgba,
            };
            // RISpec's Display "quantize" [zero one min max]: the frame's dither is kept.
            if let Some(q) = params.floats("quantize")
                && q.len() >= 4
            {
                quantize = Quantize { zero: q[0] as i32, one: q[1] as i32, min: q[2] as i32, max: q[3] as i32, dither: quantize.dither };
            }
            if ov.float_output {
                quantize = Quantize { zero: 0, one: 0, min: 0, max: 0, dither: 0.0 };
                if format == ImageFormat::ExrHalf {
                    format = ImageFormat::ExrFloat;
                }
            }
            let tile = if format == ImageFormat::Tiff { crate::output::encode::tiff_tile_for(ov.bucket_size.unwrap_or(o.bucket_size).clamp(1, MAX_BUCKET_SIZE)) } else { 0 };
            let depth_camera = depth_map.then(|| crate::shadow::DepthCamera::for_frame(self.world_to_camera, &camera));
            // Aqsis's "append": the frame's depths join the file's views (an occlusion map).
            let append = depth_map && params.float("append").is_some_and(|a| a != 0.0);
            displays.push(DisplaySpec { path, format, mode, quantize, tile, depth_camera, append });
        }
        self.note_unshaded_aovs(&aovs, &aov_locs, loc);
        let effects = Effects {
            transparency: self.primvar_opacity || self.attr_table.iter().any(|a| a.is_transparent()),
            matte: self.attr_table.iter().any(|a| a.matte),
            level_of_detail: self.attr_table.iter().any(|a| a.lod.is_some()),
            solids: self.attr_table.iter().any(|a| a.solid.is_some()),
            z_output: displays.iter().any(|d| matches!(d.mode, DisplayMode::Z | DisplayMode::Rgbaz)),
            // Known once the frame's maps are found (FrameSetup::resolve_shadows).
            shadows: false,
            motion_blur: o.shutter_open() && !self.motion_table.is_empty(),
            depth_of_field: false,
        };
        // A shadow pass (a depth map) renders through a pinhole.
        let lens = o
            .depth_of_field
            .filter(|_| !displays.iter().any(|d| d.format == ImageFormat::DepthMap))
            .and_then(|[fstop, length, distance]| crate::lens::Lens::new(fstop, length, distance, &camera));
        let mut effects = effects;
        effects.depth_of_field = lens.is_some();
        let blur = (effects.motion_blur || lens.is_some()).then_some(crate::hider::BlurConfig { shutter: o.shutter_times(), motion: effects.motion_blur, lens });
        let seed = (self.frame_number as u32).wrapping_mul(0x9E37_79B9) ^ 0x5EED;
        let hider = HiderConfig {
            samples_x: sx,
            samples_y: sy,
            jitter: ov.jitter.unwrap_or(o.jitter),
            seed,
            filter,
            // Solids need every hit on their surfaces: the visible-point lists keep them.
            transparency: effects.transparency || effects.solids,
            solids: if effects.solids { self.solids.clone() } else { SolidTable::default() },
            depth_filter: o.depth_filter,
            near: o.near,
            far: o.far,
            blur,
            aov_stride: aovs.stride,
        };
        let mut setup = FrameSetup {
            frame: self.frame_number,
            camera,
            hider,
            bucket_size: ov.bucket_size.unwrap_or(o.bucket_size).clamp(1, MAX_BUCKET_SIZE),
            limits,
            attrs: self.attr_table.clone(),
            lights: self.lights_for_frame(),
            exposure: o.exposure,
            background: o.background,
            imager: o.imager.clone().map(Box::new),
            displays,
            effects,
            shadow_bias: o.shadow_bias,
            user_options: o.user.clone(),
            textures: crate::texture::FrameTextures { forced_filter: ov.texture_filter.or(o.textures.forced_filter), ..o.textures.clone() },
            shadow_maps: Vec::new(),
            shadow_files: Vec::new(),
            shadow_names: Vec::new(),
            shaders: self.shaders.programs().to_vec(),
            spaces: self.frame_spaces(),
            motion: std::mem::take(&mut self.motion_table),
            deferred: self.take_deferred_requests(),
            aovs,
            occlusion_maps: Default::default(),
            point_clouds: Default::default(),
            bake_calls_unreachable: false,
            bake_order_free: false,
        };
        if !setup.baking_shaders().is_empty() {
            let reach = setup.bake_reach(&self.primvar_names, &self.world_attrs);
            setup.bake_calls_unreachable = !reach.any;
            setup.bake_order_free = reach.order_free;
        }
        setup
    }

    /// Warns about each output variable that is a shader parameter no surface of the frame has:
    /// its image is zeros (as in PRMan and Aqsis), which is more likely a typing mistake.
    fn note_unshaded_aovs(&mut self, aovs: &crate::aov::FrameAovs, locs: &[(String, SourceLoc)], frame_loc: &SourceLoc) {
        for c in &aovs.channels {
            let crate::aov::AovSource::Param(name) = &c.source else { continue };
            let programs = self.shaders.programs();
            let shaded = self
                .attr_table
                .iter()
                .flat_map(|a| a.surface_shaders())
                .filter_map(|r| programs.get(r.program as usize))
                .any(|p| p.param(name).is_some_and(|p| p.ty.width() == c.width as usize && p.array.is_none()));
            if !shaded {
                let message = format!("output variable \"{name}\": no surface shader of this frame has a parameter of that name and type, so its image is zeros");
                let loc = locs.iter().find(|(n, _)| n == name).map_or(frame_loc, |(_, l)| l);
                self.warn(loc, "aov-unshaded", message);
            }
        }
    }

    /// The coordinate systems compiled shaders may name, for this frame.
    fn frame_spaces(&self) -> crate::render::FrameSpaces {
        let world = self.coord_systems.get("world").copied().unwrap_or(Mat4::IDENTITY);
        let named = self
            .coord_systems
            .iter()
            .filter(|(k, _)| !matches!(k.as_str(), "world" | "camera" | "screen" | "current" | "object" | "shader" | "raster" | "NDC"))
            .map(|(k, v)| (k.clone(), v.to_cols_array()))
            .collect();
        crate::render::FrameSpaces { world_to_camera: world.to_cols_array(), named }
    }

    /// The world's lights, shadowed ones told where the world's camera is.
    fn lights_for_frame(&self) -> Vec<Light> {
        let camera_to_world = self.world_to_camera.inverse();
        let mut lights = self.lights.clone();
        for shadow in lights.iter_mut().filter_map(|l| l.shadow.as_mut()) {
            shadow.camera_to_world = camera_to_world;
        }
        lights
    }

    /// One request: kept in the object or motion block being recorded, or applied by its group.
    fn handle(&mut self, req: Request, loc: &SourceLoc) {
        self.autoshadow_record(&req, loc);
        // Retained objects: record everything between ObjectBegin and ObjectEnd.
        if let Some((_, body)) = &mut self.recording {
            match req {
                Request::ObjectEnd => {
                    if let Some((h, body)) = self.recording.take() {
                        self.objects.insert(h, body);
                    }
                }
                Request::ObjectBegin(_) => self.error(loc, "nesting", "ObjectBegin inside an object definition"),
                other => body.push((other, loc.clone())),
            }
            return;
        }
        // Motion blocks: collected whole, then applied together (see `motion_end`).
        if let Some(block) = &mut self.motion {
            match req {
                Request::MotionEnd => {
                    if let Some(block) = self.motion.take() {
                        self.motion_end(block, loc);
                    }
                }
                Request::MotionBegin(_) => self.error(loc, "nesting", "MotionBegin inside a motion block"),
                other => block.requests.push((other, loc.clone())),
            }
            return;
        }
        match req.group() {
            RequestGroup::Structure => self.structure_request(req, loc),
            RequestGroup::Options => self.option_request(req, loc),
            RequestGroup::Attributes => self.attribute_request(req, loc),
            RequestGroup::Transforms => self.transform_request(req, loc),
            RequestGroup::Geometry => self.geometry_request(req, loc),
            RequestGroup::Textures => self.texture_request(req, loc),
            RequestGroup::Unknown => {
                if let Request::Unknown { name, .. } = req {
                    *self.unsupported.entry(name).or_default() += 1;
                }
            }
        }
    }
}

/// RISpec `Skew`: shears so that vector `d1` rotates by `angle` degrees towards `d2`.
/// Numbers as a RIB array, the way a scene writes them (`[0 0 100 50]`), for messages.
fn rib_floats(v: &[f32]) -> String {
    format!("[{}]", v.iter().map(f32::to_string).collect::<Vec<_>>().join(" "))
}

/// The camera of a frame with options `o`, rendering the pixels `crop` (x0, x1, y0, y1).
fn frame_camera(o: &Options, crop: [u32; 4]) -> Camera {
    let frame_aspect = o.frame_aspect.unwrap_or(o.xres as f32 * o.pixel_aspect / o.yres as f32);
    let screen = o.screen.unwrap_or_else(|| default_screen_window(frame_aspect));
    Camera { projection: o.projection, screen, xres: o.xres, yres: o.yres, pixel_aspect: o.pixel_aspect, near: o.near, far: o.far, crop, clip_planes: o.clip_planes.clone() }
}

/// The level-of-detail measure of a camera-space box: the area in pixels of its raster bound
/// (RISpec's "raster area of the bounding box"), infinite when it reaches the eye plane.
fn detail_of(camera: &Camera, corners: &[Vec3; 8]) -> f32 {
    let Some(r) = camera.raster_rect(corners) else { return f32::INFINITY };
    let area = (r.max.x - r.min.x) * (r.max.y - r.min.y);
    if area.is_nan() { f32::INFINITY } else { area.max(0.0) }
}

/// How `Skew` turns its angle into a shear.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum SkewConvention {
    /// RISpec's letter: d1 turns by exactly `angle` toward d2.
    RiSpec,
    /// Larry Gritz's formula, which BMRT and Aqsis use: the same when d1 ⟂ d2, otherwise the
    /// shear is scaled by the share of d1 perpendicular to d2 (the suites' Transformations/skew1
    /// was made with it). Skews past d2 are the identity, as there.
    Bmrt,
}

/// RISpec's `Perspective fov`: the projection with its eye at the origin looking down +z, as
/// PRMan 3.9 and Aqsis build it (x and y kept, z' = t·(z − 1), w = t·z with t = tan(fov/2)),
/// so that a point at depth z lands at (x, y)/(t·z). `None` outside 0 < fov < 180.
fn perspective_matrix(fov: f32) -> Option<Mat4> {
    if !(fov.is_finite() && fov > 0.0 && fov < 180.0) {
        return None;
    }
    let t = (fov.to_radians() / 2.0).tan();
    Some(Mat4::from_cols(glam::Vec4::X, glam::Vec4::Y, glam::Vec4::new(0.0, 0.0, t, t), glam::Vec4::new(0.0, 0.0, -t, 0.0)))
}

fn skew_matrix(angle: f32, d1: Vec3, d2: Vec3, convention: SkewConvention) -> Option<Mat4> {
    if !(angle.is_finite() && d1.is_finite() && d2.is_finite()) || d1.length_squared() == 0.0 || d2.length_squared() == 0.0 {
        return None;
    }
    let d2n = d2.normalize();
    let d1_par = d2n * d1.dot(d2n);
    let d1_perp = d1 - d1_par;
    if d1_perp.length_squared() == 0.0 {
        return None;
    }
    let d1n = d1_perp.normalize();
    let (x1, y1) = (d1.dot(d1n), d1.dot(d2n));
    let theta = angle.to_radians();
    let s = match convention {
        // Shear along d2n by s per unit of d1n so that d1's angle α grows by `angle`:
        // tan(α + θ) = (y1 + s·x1) / x1  ⇒  s = tan(α + θ) − y1 / x1.
        SkewConvention::RiSpec => {
            let rot = y1.atan2(x1) + theta;
            if rot.cos().abs() < 1e-6 || x1.abs() < 1e-12 {
                return None;
            }
            rot.tan() - y1 / x1
        }
        SkewConvention::Bmrt => {
            let len = d1.length();
            let (perp, par) = ((x1 / len).clamp(-1.0, 1.0), (y1 / len).clamp(-1.0, 1.0));
            let axis_angle = par.acos();
            if theta >= axis_angle || theta <= axis_angle - std::f32::consts::PI {
                return None; // skewed past d2: BMRT and Aqsis apply nothing either
            }
            (theta + perp.acos()).tan() * perp - par
        }
    };
    let shear = d2n * s;
    // p' = p + shear * dot(p, d1n): column-vector matrix.
    let m = Mat4::from_cols(
        Vec4::new(1.0 + shear.x * d1n.x, shear.y * d1n.x, shear.z * d1n.x, 0.0),
        Vec4::new(shear.x * d1n.y, 1.0 + shear.y * d1n.y, shear.z * d1n.y, 0.0),
        Vec4::new(shear.x * d1n.z, shear.y * d1n.z, 1.0 + shear.z * d1n.z, 0.0),
        Vec4::W,
    );
    m.to_cols_array().iter().all(|v| v.is_finite()).then_some(m)
}

impl RiTarget for SceneBuilder {
    fn request(&mut self, req: Request, loc: &SourceLoc) -> Result<(), TargetAbort> {
        if let Request::ErrorHandler(h) = &req {
            self.abort_on_error = h == "abort";
        }
        let before = self.diagnostics.len();
        self.handle(req, loc);
        if self.abort_on_error
            && let Some(e) = self.diagnostics[before..].iter().find(|d| d.severity == Severity::Error)
        {
            return Err(TargetAbort { loc: e.loc.clone(), message: format!("ErrorHandler \"abort\": {}", e.message) });
        }
        Ok(())
    }
    fn diagnostic(&mut self, d: Diagnostic) {
        self.diagnostics.push(d);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn loc(line: u32) -> SourceLoc {
        SourceLoc::new("t.rib", line, 1)
    }

    fn feed(b: &mut SceneBuilder, reqs: Vec<Request>) {
        for (k, r) in reqs.into_iter().enumerate() {
            b.handle(r, &loc(k as u32 + 1));
        }
    }

    fn world(b: &mut SceneBuilder, inner: Vec<Request>) {
        feed(b, vec![Request::WorldBegin]);
        feed(b, inner);
        feed(b, vec![Request::WorldEnd]);
    }

    #[test]
    fn options_make_the_camera_and_outputs() {
        let mut b = SceneBuilder::new(Overrides { output: Some("x.exr".into()), ..Default::default() });
        feed(
            &mut b,
            vec![
                Request::Format { xres: 320, yres: 200, pixel_aspect: 1.0 },
                Request::CropWindow { xmin: 0.25, xmax: 0.75, ymin: 0.0, ymax: 0.5 },
                Request::Projection { name: "perspective".into(), params: ParamList::default() },
                Request::Display { name: "a.tif".into(), driver: "file".into(), mode: "rgba".into(), params: ParamList::default() },
                Request::Display { name: "+a_z.exr".into(), driver: "exr".into(), mode: "z".into(), params: ParamList::default() },
            ],
        );
        world(&mut b, vec![]);
        let f = &b.frames[0].setup;
        assert_eq!((f.camera.xres, f.camera.yres), (320, 200));
        assert_eq!(f.camera.crop, [80, 240, 0, 100]);
        assert_eq!(f.displays.len(), 2);
        assert_eq!(f.displays[0].path, PathBuf::from("x.exr"), "-o overrides the first display");
        assert_eq!(f.displays[1].mode, DisplayMode::Z);
        assert!(f.effects.z_output);
        assert!(!f.effects.transparency);
    }

    #[test]
    fn unmatched_attribute_end_is_a_located_error() {
        let mut b = SceneBuilder::new(Overrides::default());
        world(&mut b, vec![Request::AttributeEnd]);
        let d = b.diagnostics.iter().find(|d| d.code == "nesting").expect("nesting error");
        assert_eq!(d.severity, Severity::Error);
        assert_eq!(d.loc.line, 1);
    }

    #[test]
    fn unknown_handles_are_named_as_written_in_rib() {
        let mut b = SceneBuilder::new(Overrides::default());
        world(&mut b, vec![Request::ObjectInstance(LightHandle::Int(7)), Request::Illuminate { light: LightHandle::Name("key".into()), on: true }]);
        let messages: Vec<&str> = b.diagnostics.iter().map(|d| d.message.as_str()).collect();
        assert_eq!(messages, vec!["ObjectInstance of undefined object 7", "Illuminate of unknown light \"key\""]);
    }

    #[test]
    fn attribute_blocks_restore_color_and_transform() {
        let mut b = SceneBuilder::new(Overrides::default());
        feed(&mut b, vec![Request::WorldBegin, Request::Color([1.0, 0.0, 0.0]), Request::AttributeBegin, Request::Color([0.0, 1.0, 0.0]), Request::Translate([1.0, 2.0, 3.0])]);
        assert_eq!(b.attr.attrs.color, [0.0, 1.0, 0.0]);
        feed(&mut b, vec![Request::AttributeEnd]);
        assert_eq!(b.attr.attrs.color, [1.0, 0.0, 0.0]);
        assert_eq!(b.ctm, Mat4::IDENTITY);
    }

    #[test]
    fn negative_scale_flips_normals_and_reverse_orientation_flips_back() {
        let mut b = SceneBuilder::new(Overrides::default());
        feed(&mut b, vec![Request::WorldBegin, Request::Scale([-1.0, 1.0, 1.0])]);
        let i = b.current_attr_index();
        assert!(b.attr_table[i as usize].flip_normals);
        feed(&mut b, vec![Request::ReverseOrientation]);
        let i = b.current_attr_index();
        assert!(!b.attr_table[i as usize].flip_normals);
    }

    #[test]
    fn pixel_samples_and_filter_widths_are_clamped_with_a_warning() {
        let mut b = SceneBuilder::new(Overrides::default());
        feed(&mut b, vec![Request::PixelSamples { x: 1000.0, y: 0.0 }, Request::PixelFilter { name: "box".into(), xwidth: 0.0, ywidth: 1000.0 }]);
        world(&mut b, vec![]);
        let h = &b.frames[0].setup.hider;
        assert_eq!((h.samples_x, h.samples_y), (MAX_PIXEL_SAMPLES, 1));
        assert_eq!((h.filter.xwidth, h.filter.ywidth), (MIN_FILTER_WIDTH, MAX_FILTER_WIDTH));
        assert_eq!(b.diagnostics.iter().filter(|d| d.code == "clamped").count(), 2);
    }

    #[test]
    fn zero_width_screen_window_is_an_error_not_a_division_by_zero() {
        let mut b = SceneBuilder::new(Overrides::default());
        feed(&mut b, vec![Request::ScreenWindow { left: 1.0, right: 1.0, bottom: -1.0, top: 1.0 }]);
        world(&mut b, vec![]);
        assert!(b.diagnostics.iter().any(|d| d.severity == Severity::Error && d.message.contains("ScreenWindow")));
        assert!(b.frames[0].setup.camera.screen.iter().all(|v| v.is_finite()));
    }

    #[test]
    fn clipping_near_equal_far_is_refused() {
        let mut b = SceneBuilder::new(Overrides::default());
        feed(&mut b, vec![Request::Clipping { near: 1.0, far: 1.0 }]);
        world(&mut b, vec![]);
        assert!(b.diagnostics.iter().any(|d| d.message.contains("Clipping")));
        let c = &b.frames[0].setup.camera;
        assert!(c.far > c.near);
    }

    #[test]
    fn frames_restore_options() {
        let mut b = SceneBuilder::new(Overrides::default());
        feed(&mut b, vec![Request::FrameBegin(1), Request::Format { xres: 10, yres: 10, pixel_aspect: 1.0 }]);
        world(&mut b, vec![]);
        feed(&mut b, vec![Request::FrameEnd, Request::FrameBegin(2)]);
        world(&mut b, vec![]);
        feed(&mut b, vec![Request::FrameEnd]);
        assert_eq!(b.frames.len(), 2);
        assert_eq!(b.frames[0].setup.camera.xres, 10);
        assert_eq!(b.frames[1].setup.camera.xres, 640);
        assert_eq!(b.frames[1].setup.frame, 2);
    }

    #[test]
    fn illuminate_turns_lights_off_and_on_within_attribute_scope() {
        let mut b = SceneBuilder::new(Overrides::default());
        b.lights.push(Light {
            kind: crate::shade::LightKind::Ambient,
            intensity: 1.0,
            color: [1.0; 3],
            from: [0.0; 3],
            to: [0.0, 0.0, 1.0],
            cone_angle: 0.5,
            cone_delta_angle: 0.1,
            beam_distribution: 2.0,
            shadow: None,
            program: None,
        });
        b.light_handles.insert(LightHandle::Int(1), 0);
        b.attr.attrs.lights.push(0);
        feed(&mut b, vec![Request::AttributeBegin, Request::Illuminate { light: LightHandle::Int(1), on: false }]);
        assert!(b.attr.attrs.lights.is_empty());
        feed(&mut b, vec![Request::AttributeEnd]);
        assert_eq!(b.attr.attrs.lights, vec![0]);
    }

    fn load_rib(rib: &str) -> super::super::Scene {
        super::super::load_bytes("t.rib", rib.as_bytes(), &super::super::LoadOptions::default()).expect("loads")
    }

    /// RISpec's null shaders, one per class, do nothing: a null surface draws as defaultsurface
    /// (as Aqsis draws it), a null light is an ambient light of `Cl` 0 whose handle still works,
    /// and neither is reported as an unknown shader.
    #[test]
    fn null_surfaces_draw_as_defaultsurface_and_null_lights_add_nothing_without_warnings() {
        let render = |world: &str| {
            let rib = format!(
                "Format 24 24 1\nPixelSamples 2 2\nProjection \"perspective\" \"fov\" 40\nWorldBegin\nLightSource \"distantlight\" 1\n{world}\nTranslate 0 0 4\nSphere 1 -1 1 360\nWorldEnd\n"
            );
            let scene = load_rib(&rib);
            assert!(scene.diagnostics.is_empty(), "{world}: {:?}", scene.diagnostics);
            let frame = scene.frames.into_iter().next().expect("one frame");
            let lights = frame.setup.lights.len();
            let opts = crate::render::local::LocalOptions { threads: 1, keep: crate::render::frame::Keep::FloatImage, ..Default::default() };
            let px = crate::render::local::render_frame(&frame.setup, frame.prims, &opts, &|_, _| {}).expect("renders").assembly.image.expect("a float image").rgba;
            (lights, px.iter().flatten().map(|v| v.to_bits()).collect::<Vec<u32>>())
        };
        let (_, plain) = render("Surface \"defaultsurface\"");
        let (_, null_surface) = render("Surface \"null\"");
        assert_eq!(null_surface, plain, "a null surface draws as defaultsurface");
        let (_, lit) = render("Surface \"matte\"");
        let (lights, null_lit) = render("LightSource \"null\" 2\nIlluminate 2 0\nIlluminate 2 1\nSurface \"matte\"");
        assert_eq!(lights, 2, "the null light is a light of the frame");
        assert_eq!(null_lit, lit, "and adds nothing");
    }

    #[test]
    fn perspective_maps_a_point_at_depth_z_to_xy_over_tan_half_fov_times_z() {
        let m = super::perspective_matrix(60.0).expect("valid fov");
        let t = 30f32.to_radians().tan();
        let q = crate::math::map_point(&m, Vec3::new(1.0, -2.0, 4.0));
        assert!((q.x - 1.0 / (t * 4.0)).abs() < 1e-6 && (q.y + 2.0 / (t * 4.0)).abs() < 1e-6, "{q:?}");
        // Depth keeps its order in front of the eye.
        assert!(crate::math::map_point(&m, Vec3::new(0.0, 0.0, 2.0)).z < crate::math::map_point(&m, Vec3::new(0.0, 0.0, 3.0)).z);
        for bad in [0.0, 180.0, -5.0, f32::NAN] {
            assert!(super::perspective_matrix(bad).is_none(), "{bad}");
        }
    }

    #[test]
    fn perspective_with_a_bad_field_of_view_is_a_located_error_and_changes_nothing() {
        let scene = load_rib("WorldBegin\nPerspective 180\nSphere 1 -1 1 360\nWorldEnd\n");
        assert!(
            scene.diagnostics.iter().any(|d| d.severity == crate::rib::Severity::Error && d.to_string().contains("t.rib:2:1") && d.message.contains("Perspective")),
            "{:?}",
            scene.diagnostics
        );
        assert_eq!(scene.frames[0].prims.len(), 1);
    }

    #[test]
    fn perspective_in_a_motion_block_makes_moving_keys() {
        let scene = load_rib(
            "Shutter 0 1\nProjection \"orthographic\"\nWorldBegin\nMotionBegin [0 1]\nPerspective 40\nPerspective 80\nMotionEnd\nTranslate 0 0 3\nSphere 1 -1 1 360\nWorldEnd\n",
        );
        assert!(scene.diagnostics.is_empty(), "{:?}", scene.diagnostics);
        let f = &scene.frames[0];
        assert!(f.setup.effects.motion_blur);
        assert!(f.setup.motion.get(f.prims[0].key.id).is_some(), "the sphere moves");
    }

    #[test]
    fn a_motion_block_of_transforms_makes_a_moving_primitive_with_its_keys() {
        let scene = load_rib("Shutter 0 1\nWorldBegin\nMotionBegin [0 0.5 1]\nTranslate 0 0 0\nTranslate 1 0 0\nTranslate 3 0 0\nMotionEnd\nSphere 1 -1 1 360\nWorldEnd\n");
        assert!(scene.diagnostics.is_empty(), "{:?}", scene.diagnostics);
        let f = &scene.frames[0];
        assert!(f.setup.effects.motion_blur && f.setup.hider.blur.is_some());
        let m = f.setup.motion.get(f.prims[0].key.id).expect("moving");
        assert_eq!(&m.times[..], &[0.0, 0.5, 1.0]);
        assert_eq!(m.shapes.len(), 2);
        // The bound covers every key.
        let b = f.prims[0].bound_over(&f.setup.attrs[0], Some(m));
        assert!(b.min.x <= -1.0 && b.max.x >= 4.0, "{b:?}");
    }

    #[test]
    fn moving_points_keep_the_first_keys_screen_order_at_every_key() {
        // The second key reverses the points along x: sorted on its own, point 0 of each key
        // would be the leftmost point of that key, a different point; the keys must pair up.
        let scene = load_rib(
            "Shutter 0 1\nWorldBegin\nMotionBegin [0 1]\nPoints \"P\" [0 0 5  1 0.5 5  2 1 5  3 1.5 5]\nPoints \"P\" [3 0 5  2 0.5 5  1 1 5  0 1.5 5]\nMotionEnd\nWorldEnd\n",
        );
        assert!(scene.diagnostics.is_empty(), "{:?}", scene.diagnostics);
        let f = &scene.frames[0];
        let first = &f.prims[0];
        let geom::Shape::Points { set: open, .. } = &first.shape else { panic!("a point set") };
        let motion = f.setup.motion.get(first.key.id).expect("moving");
        let geom::Shape::Points { set: close, .. } = &motion.shapes[0] else { panic!("a point set") };
        for (a, b) in open.positions.iter().zip(&close.positions) {
            // The same point: its y is the same at both keys, its x mirrored.
            assert_eq!(a.y, b.y, "{:?} vs {:?}", open.positions, close.positions);
            assert_eq!(a.x, 3.0 - b.x, "{:?} vs {:?}", open.positions, close.positions);
        }
    }

    #[test]
    fn shutter_offset_moves_the_shutter_along_the_motion_time_line() {
        // Shutter 0 1 offset by 10 opens at the motion block's time 10: the sphere is drawn from
        // its first key there, and samples take times in [10, 11].
        let scene = load_rib(
            "Option \"shutter\" \"offset\" [10]\nShutter 0 1\nWorldBegin\nMotionBegin [10 11]\nTranslate 0 0 0\nTranslate 1 0 0\nMotionEnd\nSphere 1 -1 1 360\nWorldEnd\n",
        );
        assert!(scene.diagnostics.is_empty(), "{:?}", scene.diagnostics);
        let f = &scene.frames[0];
        assert_eq!(f.setup.hider.blur.map(|b| b.shutter), Some([10.0, 11.0]));
        assert!(f.setup.effects.motion_blur);
        // Without the offset the same block lies wholly after the shutter: held at its first key.
        let late = load_rib("Shutter 0 1\nWorldBegin\nMotionBegin [10 11]\nTranslate 0 0 0\nTranslate 1 0 0\nMotionEnd\nSphere 1 -1 1 360\nWorldEnd\n");
        assert_eq!(late.frames[0].setup.hider.blur.map(|b| b.shutter), Some([0.0, 1.0]));
        let bad = load_rib("Option \"shutter\" \"offset\" [1e39]\nWorldBegin\nWorldEnd\n");
        assert!(bad.diagnostics.iter().any(|d| d.message.contains("offset")), "{:?}", bad.diagnostics);
    }

    #[test]
    fn without_an_open_shutter_motion_blocks_draw_one_sharp_key() {
        let scene = load_rib("WorldBegin\nMotionBegin [0 1]\nTranslate 0 0 0\nTranslate 1 0 0\nMotionEnd\nSphere 1 -1 1 360\nWorldEnd\n");
        let f = &scene.frames[0];
        assert!(f.setup.motion.is_empty() && !f.setup.effects.motion_blur && f.setup.hider.blur.is_none());
    }

    #[test]
    fn a_deforming_primitive_keeps_one_shape_per_key_and_mismatched_topology_is_located() {
        let scene = load_rib("Shutter 0 1\nWorldBegin\nMotionBegin [0 1]\nPolygon \"P\" [0 0 1 1 0 1 1 1 1]\nPolygon \"P\" [0 0 1 2 0 1 2 2 1]\nMotionEnd\nWorldEnd\n");
        assert!(scene.diagnostics.is_empty(), "{:?}", scene.diagnostics);
        assert!(!scene.frames[0].setup.motion.is_empty());
        let bad = load_rib("Shutter 0 1\nWorldBegin\nMotionBegin [0 1]\nPolygon \"P\" [0 0 1 1 0 1 1 1 1]\nPolygon \"P\" [0 0 1 2 0 1 2 2 1 0 2 1]\nMotionEnd\nWorldEnd\n");
        assert!(bad.diagnostics.iter().any(|d| d.message.contains("topology")), "{:?}", bad.diagnostics);
        assert!(bad.frames[0].setup.motion.is_empty(), "drawn at its first key");
    }

    #[test]
    fn malformed_motion_blocks_are_located_errors_that_keep_the_first_request() {
        let count = load_rib("Shutter 0 1\nWorldBegin\nMotionBegin [0 1]\nTranslate 0 0 0\nMotionEnd\nSphere 1 -1 1 360\nWorldEnd\n");
        assert!(count.diagnostics.iter().any(|d| d.to_string().starts_with("t.rib:5:1:") && d.message.contains("1 requests for 2 times")), "{:?}", count.diagnostics);
        assert_eq!(count.frames[0].prims.len(), 1);
        let mixed = load_rib("Shutter 0 1\nWorldBegin\nMotionBegin [0 1]\nTranslate 0 0 0\nScale 2 2 2\nMotionEnd\nSphere 1 -1 1 360\nWorldEnd\n");
        assert!(mixed.diagnostics.iter().any(|d| d.to_string().starts_with("t.rib:5:1:") && d.message.contains("mixes Translate with Scale")), "{:?}", mixed.diagnostics);
        let order = load_rib("Shutter 0 1\nWorldBegin\nMotionBegin [1 0]\nTranslate 0 0 0\nTranslate 1 0 0\nMotionEnd\nSphere 1 -1 1 360\nWorldEnd\n");
        assert!(order.diagnostics.iter().any(|d| d.to_string().starts_with("t.rib:3:1:") && d.message.contains("strictly increasing")), "{:?}", order.diagnostics);
        assert!(order.frames[0].setup.motion.is_empty());
    }

    #[test]
    fn camera_motion_and_motion_inside_objects_move_the_primitives() {
        let camera = load_rib("Shutter 0 1\nMotionBegin [0 1]\nTranslate 0 0 5\nTranslate 1 0 5\nMotionEnd\nWorldBegin\nSphere 1 -1 1 360\nWorldEnd\n");
        assert!(!camera.frames[0].setup.motion.is_empty(), "{:?}", camera.diagnostics);
        let object = load_rib(
            "Shutter 0 1\nWorldBegin\nObjectBegin 1\nMotionBegin [0 1]\nTranslate 0 0 0\nTranslate 1 0 0\nMotionEnd\nSphere 1 -1 1 360\nObjectEnd\nObjectInstance 1\nWorldEnd\n",
        );
        assert!(!object.frames[0].setup.motion.is_empty(), "{:?}", object.diagnostics);
        // A moving transform restored by AttributeEnd stops moving.
        let scoped =
            load_rib("Shutter 0 1\nWorldBegin\nAttributeBegin\nMotionBegin [0 1]\nTranslate 0 0 0\nTranslate 1 0 0\nMotionEnd\nAttributeEnd\nSphere 1 -1 1 360\nWorldEnd\n");
        assert!(scoped.frames[0].setup.motion.is_empty());
    }

    #[test]
    fn depth_of_field_gives_the_frame_a_lens_except_in_a_shadow_pass() {
        let dof = load_rib("Projection \"perspective\"\nDepthOfField 2.8 1 10\nWorldBegin\nWorldEnd\n");
        assert!(dof.frames[0].setup.effects.depth_of_field && dof.frames[0].setup.hider.blur.and_then(|b| b.lens).is_some());
        let shadow = load_rib("Projection \"perspective\"\nDepthOfField 2.8 1 10\nDisplay \"m.z\" \"zfile\" \"z\"\nWorldBegin\nWorldEnd\n");
        assert!(!shadow.frames[0].setup.effects.depth_of_field);
        let pinhole = load_rib("DepthOfField 2.8 1 10\nDepthOfField\nWorldBegin\nWorldEnd\n");
        assert!(pinhole.frames[0].setup.hider.blur.is_none(), "DepthOfField with no arguments turns it off");
    }

    #[test]
    fn crack_prevention_option_turns_stitching_off_and_bad_values_are_located() {
        let load = |rib: &[u8]| super::super::load_bytes("t.rib", rib, &super::super::LoadOptions::default()).expect("loads");
        let on = load(b"WorldBegin\nWorldEnd\n");
        assert!(on.frames[0].setup.limits.stitch_edges, "stitching is the default");
        let off = load(b"Option \"reyes\" \"crackprevention\" \"none\"\nWorldBegin\nWorldEnd\n");
        assert!(!off.frames[0].setup.limits.stitch_edges);
        assert!(off.diagnostics.is_empty(), "{:?}", off.diagnostics);
        let bad = load(b"\nOption \"reyes\" \"crackprevention\" \"glue\"\nWorldBegin\nWorldEnd\n");
        assert!(bad.frames[0].setup.limits.stitch_edges);
        assert!(bad.diagnostics.iter().any(|d| d.to_string().starts_with("t.rib:2:1:") && d.message.contains("glue")), "{:?}", bad.diagnostics);
    }

    #[test]
    fn texture_filter_option_and_override_force_one_filter_and_bad_values_are_located() {
        use crate::texture::{FilterKind, ForcedFilter};
        let load = |rib: &[u8], texture_filter: Option<ForcedFilter>| {
            let opts = super::super::LoadOptions { overrides: Overrides { texture_filter, ..Overrides::default() }, root: None };
            super::super::load_bytes("t.rib", rib, &opts).expect("loads")
        };
        assert_eq!(load(b"WorldBegin\nWorldEnd\n", None).frames[0].setup.textures.forced_filter, None, "each lookup's own by default");
        let rib = b"Option \"reyes\" \"texturefilter\" \"box:0.5\"\nWorldBegin\nWorldEnd\n";
        let set = load(rib, None);
        assert_eq!(set.frames[0].setup.textures.forced_filter, Some(ForcedFilter { kind: FilterKind::Box, width: 0.5 }));
        let gaussian = ForcedFilter { kind: FilterKind::Gaussian, width: 0.0 };
        assert_eq!(load(rib, Some(gaussian)).frames[0].setup.textures.forced_filter, Some(gaussian), "the command line wins");
        let bad = load(b"\nOption \"reyes\" \"texturefilter\" \"lanczos\"\nWorldBegin\nWorldEnd\n", None);
        assert_eq!(bad.frames[0].setup.textures.forced_filter, None);
        assert!(bad.diagnostics.iter().any(|d| d.to_string().starts_with("t.rib:2:1:") && d.message.contains("lanczos")), "{:?}", bad.diagnostics);
    }

    #[test]
    fn a_light_before_world_begin_lights_every_world_that_follows() {
        let rib = b"LightSource \"ambientlight\" 1 \"intensity\" 0.5\nFrameBegin 1\nWorldBegin\nLightSource \"distantlight\" 2\nSphere 1 -1 1 360\nWorldEnd\nFrameEnd\nFrameBegin 2\nWorldBegin\nSphere 1 -1 1 360\nIlluminate 2 1\nWorldEnd\nFrameEnd\n";
        let scene = super::super::load_bytes("t.rib", rib, &super::super::LoadOptions::default()).expect("loads");
        let lit_by = |f: usize| -> Vec<(crate::shade::LightKind, f32)> {
            let setup = &scene.frames[f].setup;
            setup.attrs[scene.frames[f].prims[0].attr as usize].lights.iter().map(|&i| (setup.lights[i as usize].kind, setup.lights[i as usize].intensity)).collect()
        };
        use crate::shade::LightKind::{Ambient, Distant};
        assert_eq!(lit_by(0), [(Ambient, 0.5), (Distant, 1.0)]);
        assert_eq!(lit_by(1), [(Ambient, 0.5)], "the first world's distant light is gone with its world");
        let found: Vec<String> = scene.diagnostics.iter().map(ToString::to_string).collect();
        assert_eq!(found.len(), 1, "{found:?}");
        assert!(found[0].starts_with("t.rib:11:1:"), "Illuminate of the first world's light is an unknown handle: {found:?}");
    }

    #[test]
    fn color_and_opacity_above_one_are_kept_unclamped_for_the_shader() {
        let scene = super::super::load_bytes(
            "t.rib",
            b"WorldBegin\nColor [3 2 0.5]\nOpacity [2 1.5 1]\nPolygon \"P\" [0 0 1 1 0 1 1 1 1]\nWorldEnd\n",
            &super::super::LoadOptions::default(),
        )
        .expect("loads");
        let setup = &scene.frames[0].setup;
        let attrs = setup.attrs.iter().find(|a| a.color == [3.0, 2.0, 0.5]).expect("the polygon's attributes");
        assert_eq!(attrs.opacity, [2.0, 1.5, 1.0]);
        assert!(!setup.effects.transparency, "an opacity of 1 or more is opaque: no visible-point lists");
        assert!(scene.diagnostics.is_empty(), "{:?}", scene.diagnostics);
    }

    #[test]
    fn framebuffer_displays_write_nothing_and_say_so_once() {
        let frame = |n: u32| {
            format!(
                "FrameBegin {n}\nDisplay \"a{n}.tif\" \"file\" \"rgba\"\nDisplay \"+b{n}\" \"framebuffer\" \"rgb\"\nDisplay \"+c{n}.tif\" \"file\" \"rgb\"\nWorldBegin\nWorldEnd\nFrameEnd\n"
            )
        };
        let rib = format!("{}{}", frame(1), frame(2));
        let scene = super::super::load_bytes("t.rib", rib.as_bytes(), &super::super::LoadOptions::default()).expect("loads");
        for (k, f) in scene.frames.iter().enumerate() {
            let paths: Vec<_> = f.setup.displays.iter().map(|d| d.path.clone()).collect();
            assert_eq!(paths, [PathBuf::from(format!("a{}.tif", k + 1)), PathBuf::from(format!("c{}.tif", k + 1))]);
        }
        let notes: Vec<String> = scene.diagnostics.iter().map(ToString::to_string).collect();
        assert_eq!(notes.len(), 1, "{notes:?}");
        assert!(notes[0].starts_with("t.rib:3:1: note:") && notes[0].contains("\"b1\" \"framebuffer\""), "{notes:?}");
        // A framebuffer that -o names is written, as -o's file.
        let opts = super::super::LoadOptions { overrides: Overrides { output: Some("o.png".into()), ..Default::default() }, root: None };
        let scene = super::super::load_bytes("t.rib", b"Display \"fb\" \"framebuffer\" \"rgb\"\nWorldBegin\nWorldEnd\n", &opts).expect("loads");
        let d = &scene.frames[0].setup.displays;
        assert_eq!((d.len(), d[0].path.to_str(), d[0].format), (1, Some("o.png"), ImageFormat::Png));
    }

    #[test]
    fn unknown_shaders_warn_once_per_name_at_the_first_use_and_are_listed_as_skipped() {
        let rib = b"WorldBegin\nSurface \"wood\"\nSphere 1 -1 1 360\nSurface \"wood\"\nSurface \"marble\"\nSurface \"paintedplastic\" \"texturename\" \"grid.tex\"\nSurface \"paintedplastic\" \"texturename\" \"grid.tex\"\nLightSource \"arealight2\" 1\nLightSource \"arealight2\" 2\nWorldEnd\n";
        let scene = super::super::load_bytes("t.rib", rib, &super::super::LoadOptions::default()).expect("loads");
        let found: Vec<String> = scene.diagnostics.iter().map(ToString::to_string).collect();
        let at: Vec<u32> = scene.diagnostics.iter().map(|d| d.loc.line).collect();
        // paintedplastic's texturename is looked up now: nothing to warn of at parse time.
        assert_eq!(at, [2, 5, 8], "{found:#?}");
        assert!(found[0].contains("\"wood\"") && found[0].contains("defaultsurface"), "{found:?}");
        let skipped: Vec<(&str, u32)> = scene.skipped.iter().map(|(k, v)| (k.as_str(), *v)).collect();
        assert_eq!(skipped, [("shader \"arealight2\"", 2), ("shader \"marble\"", 1), ("shader \"wood\"", 2)]);
        // A scene that skips nothing says so.
        let clean = super::super::load_bytes("t.rib", b"WorldBegin\nSurface \"plastic\"\nWorldEnd\n", &super::super::LoadOptions::default()).expect("loads");
        assert!(clean.skipped.is_empty(), "{:?}", clean.skipped);
    }

    #[test]
    fn specular_convention_option_is_prman_by_default_and_rispec_on_request() {
        let load = |opt: &str, ov: Overrides| {
            let rib = format!("{opt}\nWorldBegin\nWorldEnd\n");
            super::super::load_bytes("t.rib", rib.as_bytes(), &super::super::LoadOptions { overrides: ov, root: None }).expect("loads")
        };
        use crate::shade::SpecularConvention::{PrMan, RiSpec};
        assert_eq!(load("", Overrides::default()).frames[0].setup.limits.specular, PrMan);
        let rispec = load("Option \"reyes\" \"specularconvention\" \"rispec\"", Overrides::default());
        assert_eq!(rispec.frames[0].setup.limits.specular, RiSpec);
        assert!(rispec.diagnostics.is_empty(), "{:?}", rispec.diagnostics);
        let back = load("Option \"reyes\" \"specularconvention\" \"rispec\"\nOption \"reyes\" \"specularconvention\" \"prman\"", Overrides::default());
        assert_eq!(back.frames[0].setup.limits.specular, PrMan);
        // An override (reyes render --specular) replaces the scene's choice.
        let ov = Overrides { specular: Some(PrMan), ..Default::default() };
        assert_eq!(load("Option \"reyes\" \"specularconvention\" \"rispec\"", ov).frames[0].setup.limits.specular, PrMan);
        // An unknown name is a located warning and keeps the convention.
        let bad = load("Option \"reyes\" \"specularconvention\" \"phong\"", Overrides::default());
        assert_eq!(bad.frames[0].setup.limits.specular, PrMan);
        assert!(bad.diagnostics.iter().any(|d| d.code == "bad-option" && d.message.contains("phong")), "{:?}", bad.diagnostics);
    }

    #[test]
    fn an_os_variable_below_one_keeps_visible_point_lists_like_an_opacity_attribute() {
        let load = |os: &str| {
            super::super::load_bytes("t.rib", format!("WorldBegin\nPolygon \"P\" [0 0 1 1 0 1 1 1 1] {os}\nWorldEnd\n").as_bytes(), &super::super::LoadOptions::default())
                .expect("loads")
        };
        assert!(load("\"constant color Os\" [0.5 0.5 0.5]").frames[0].setup.effects.transparency);
        assert!(load("\"varying color Os\" [1 1 1 1 1 1 1 0.25 1]").frames[0].setup.hider.transparency);
        assert!(!load("\"constant color Os\" [1 1 1]").frames[0].setup.effects.transparency, "opaque Os costs nothing");
        assert!(!load("").frames[0].setup.effects.transparency);
    }

    #[test]
    fn shadow_passes_write_depth_maps_that_keep_their_names_under_an_output_override() {
        let rib = b"Option \"shadow\" \"bias\" 0.3\nFrameBegin 1\nDisplay \"l.z\" \"zfile\" \"rgba\"\nFormat 8 4 1\nTranslate 0 0 1\nWorldBegin\nWorldEnd\nFrameEnd\nMakeShadow \"l.z\" \"l.shad\"\nFrameBegin 2\nDisplay \"b.tif\" \"file\" \"rgba\"\nWorldBegin\nWorldEnd\nFrameEnd\n";
        let opts = super::super::LoadOptions { overrides: Overrides { output: Some("out.png".into()), ..Overrides::default() }, root: None };
        let scene = super::super::load_bytes("t.rib", rib, &opts).expect("loads");
        let found: Vec<String> = scene.diagnostics.iter().map(ToString::to_string).collect();
        assert_eq!(found, ["t.rib:7:1: warning: Display \"l.z\" \"zfile\" writes depth for shadows: mode \"rgba\" taken as \"z\""]);
        let (pass, beauty) = (&scene.frames[0], &scene.frames[1]);
        let d = &pass.setup.displays[0];
        assert_eq!((d.path.to_str(), d.format, d.mode), (Some("l.z"), ImageFormat::DepthMap, DisplayMode::Z), "-o names the image, not the depth map");
        let camera = d.depth_camera.expect("the depth map records its camera");
        assert_eq!(camera.world_to_camera, Mat4::from_translation(Vec3::new(0.0, 0.0, 1.0)));
        assert!(pass.make_shadows.is_empty());
        assert_eq!(beauty.make_shadows.iter().map(|j| (j.picture.to_str(), j.texture.to_str(), j.loc.line)).collect::<Vec<_>>(), [(Some("l.z"), Some("l.shad"), 9)]);
        assert_eq!(beauty.setup.displays[0].path.to_str(), Some("out.png"), "one image frame: no number");
        assert_eq!(beauty.setup.shadow_bias, 0.3);
    }

    #[test]
    fn light_parameters_the_light_ignores_are_located_warnings() {
        let rib = b"WorldBegin\nLightSource \"pointlight\" 1 \"intensity\" 2 \"Kd\" .5\n  LightSource \"shadowspot\" 2 \"shadowname\" \"s.shd\"\nWorldEnd\n";
        let scene = super::super::load_bytes("t.rib", rib, &super::super::LoadOptions::default()).expect("loads");
        let found: Vec<String> = scene.diagnostics.iter().filter(|d| d.code == "shader-param").map(ToString::to_string).collect();
        assert_eq!(found, vec!["t.rib:2:1: warning: pointlight: unknown parameter \"Kd\": ignored".to_string()]);
        let lights = &scene.frames[0].setup.lights;
        assert_eq!(lights.len(), 2, "both lights are kept");
        assert_eq!(lights[0].intensity, 2.0);
        let shadow = lights[1].shadow.as_ref().expect("shadowspot looks up a map");
        assert_eq!((shadow.name.as_str(), shadow.origin.as_str()), ("s.shd", "t.rib:3:3"), "named and located for its messages");
    }

    #[test]
    fn skew_moves_d1_by_the_angle_towards_d2() {
        for convention in [SkewConvention::RiSpec, SkewConvention::Bmrt] {
            let m = skew_matrix(45.0, Vec3::X, Vec3::Y, convention).expect("skew");
            let v = m.transform_vector3(Vec3::X);
            let ang = v.y.atan2(v.x).to_degrees();
            assert!((ang - 45.0).abs() < 1e-3, "{ang}");
            assert_eq!(m.transform_vector3(Vec3::Y), Vec3::Y, "points along d2 stay");
            assert!(skew_matrix(45.0, Vec3::X, Vec3::X, convention).is_none());
        }
    }

    /// With d1 at 45° to d2 the letter turns d1 by the angle; BMRT's formula shears by the
    /// perpendicular share (cos 45°) of that, and past d2 it is the identity.
    #[test]
    fn skew_of_oblique_axes_follows_bmrt_unless_the_letter_is_asked() {
        let (d1, d2) = (Vec3::new(1.0, 1.0, 0.0), Vec3::X);
        let turned = |m: Mat4| {
            let v = m.transform_vector3(d1);
            v.y.atan2(v.x).to_degrees()
        };
        let letter = skew_matrix(22.5, d1, d2, SkewConvention::RiSpec).expect("skew");
        assert!((turned(letter) - 22.5).abs() < 1e-3, "{}", turned(letter));
        let bmrt = skew_matrix(22.5, d1, d2, SkewConvention::Bmrt).expect("skew");
        let perp = std::f32::consts::FRAC_1_SQRT_2;
        let s = (22.5f32.to_radians() + perp.acos()).tan() * perp - perp;
        assert!((bmrt.transform_vector3(Vec3::Y) - Vec3::new(s, 1.0, 0.0)).length() < 1e-5, "{:?}", bmrt.transform_vector3(Vec3::Y));
        assert!(skew_matrix(50.0, d1, d2, SkewConvention::Bmrt).is_none(), "past d2");
    }

    /// An orthographic camera 100 pixels across 20 units: a unit box 2 units wide covers
    /// 10 × 10 = 100 pixels, times the square of any scale.
    const LOD_CAMERA: &str = "Format 100 100 1\nProjection \"orthographic\"\nScreenWindow -10 10 -10 10\n";
    const SQUARE: &str = "Polygon \"P\" [-1 -1 0  -1 1 0  1 1 0  1 -1 0]\n";

    fn lod_of(rib: &str) -> (Vec<Option<crate::attrs::LodWindow>>, Vec<Diagnostic>) {
        let scene = super::super::load_bytes("t.rib", rib.as_bytes(), &super::super::LoadOptions::default()).expect("loads");
        let frame = &scene.frames[0];
        (frame.prims.iter().map(|p| frame.setup.attrs[p.attr as usize].lod).collect(), scene.diagnostics)
    }

    #[test]
    fn detail_is_the_raster_area_of_the_detail_box_and_picks_the_level() {
        use crate::attrs::LodWindow;
        let levels = |scale: f32, relative: &str| {
            format!(
                "{relative}{LOD_CAMERA}WorldBegin\nTranslate 0 0 5\nScale {scale} {scale} 1\nDetail [-1 1 -1 1 -1 1]\n\
                 AttributeBegin\nDetailRange [0 0 50 150]\n{SQUARE}AttributeEnd\n\
                 AttributeBegin\nDetailRange [50 150 1e38 1e38]\n{SQUARE}AttributeEnd\n{SQUARE}WorldEnd\n"
            )
        };
        // Area 25: the coarse level only; the last square has no range and is always drawn.
        let (lod, diags) = lod_of(&levels(0.5, ""));
        assert!(diags.is_empty(), "{diags:?}");
        assert_eq!(lod, vec![None, Some(LodWindow::HIDDEN), None]);
        // Area 100 (up to the projection's rounding): halfway through the transition, the two
        // levels share the samples.
        let halfway = |lod: &[Option<LodWindow>]| {
            let near = |w: Option<LodWindow>, lo: f32, hi: f32| w.is_some_and(|w| (w.lo - lo).abs() < 1e-4 && (w.hi - hi).abs() < 1e-4);
            lod.len() == 3 && near(lod[0], 0.0, 0.5) && near(lod[1], 0.5, 1.0) && lod[2].is_none()
        };
        let (lod, _) = lod_of(&levels(1.0, ""));
        assert!(halfway(&lod), "{lod:?}");
        // Area 225: the fine level only.
        let (lod, _) = lod_of(&levels(1.5, ""));
        assert_eq!(lod, vec![Some(LodWindow::HIDDEN), None, None]);
        // RelativeDetail scales the measure: 25 · 4 = 100, the transition again.
        let (lod, _) = lod_of(&levels(0.5, "RelativeDetail 4\n"));
        assert!(halfway(&lod), "{lod:?}");
    }

    #[test]
    fn a_detail_box_reaching_the_eye_plane_is_infinitely_detailed() {
        use crate::attrs::LodWindow;
        let rib = format!(
            "Projection \"perspective\" \"fov\" 90\nWorldBegin\nDetail [-1 1 -1 1 -1 1]\nDetailRange [0 0 50 150]\n{SQUARE}DetailRange [50 150 1e38 1e38]\n{SQUARE}WorldEnd\n"
        );
        let (lod, _) = lod_of(&rib);
        assert_eq!(lod, vec![Some(LodWindow::HIDDEN), None]);
    }

    #[test]
    fn bad_detail_requests_are_located_and_change_nothing() {
        let rib = format!("{LOD_CAMERA}RelativeDetail -1\nWorldBegin\nDetail [1 -1 -1 1 -1 1]\nDetailRange [10 5 20 30]\n{SQUARE}DetailRange [0 0 50 150]\n{SQUARE}WorldEnd\n");
        let (lod, diags) = lod_of(&rib);
        let at = |line: u32, code: &str| diags.iter().any(|d| d.loc.line == line && d.code == code);
        assert!(at(4, "bad-number"), "RelativeDetail -1: {diags:?}");
        assert!(at(6, "bad-bound"), "Detail min > max: {diags:?}");
        assert!(at(7, "bad-detail-range"), "decreasing DetailRange: {diags:?}");
        // No usable Detail box: the range is measured as infinite detail, with a warning.
        assert!(at(9, "no-detail-box"), "{diags:?}");
        assert_eq!(lod, vec![None, Some(crate::attrs::LodWindow::HIDDEN)]);
    }

    #[test]
    fn solid_blocks_build_the_tree_and_tag_their_primitives() {
        use crate::csg::SolidOp;
        let rib = format!(
            "WorldBegin\n{SQUARE}SolidBegin \"difference\"\nSolidBegin \"primitive\"\n{SQUARE}{SQUARE}SolidEnd\n\
             SolidBegin \"union\"\nSolidBegin \"primitive\"\n{SQUARE}SolidEnd\nSolidBegin \"primitive\"\n{SQUARE}SolidEnd\nSolidEnd\n\
             SolidEnd\n{SQUARE}WorldEnd\n"
        );
        let scene = super::super::load_bytes("t.rib", rib.as_bytes(), &super::super::LoadOptions::default()).expect("loads");
        assert!(scene.diagnostics.is_empty(), "{:?}", scene.diagnostics);
        let frame = &scene.frames[0];
        let solids = &frame.setup.hider.solids;
        let ops: Vec<_> = solids.nodes.iter().map(|n| (n.op, n.children.clone(), n.root)).collect();
        assert_eq!(
            ops,
            vec![
                (SolidOp::Difference, vec![1, 2], 0),
                (SolidOp::Primitive, vec![], 0),
                (SolidOp::Union, vec![3, 4], 0),
                (SolidOp::Primitive, vec![], 0),
                (SolidOp::Primitive, vec![], 0),
            ]
        );
        let leaves: Vec<_> = frame.prims.iter().map(|p| frame.setup.attrs[p.attr as usize].solid).collect();
        assert_eq!(leaves, vec![None, Some(1), Some(1), Some(3), Some(4), None], "geometry outside the solid is ordinary");
        assert!(frame.setup.effects.solids && frame.setup.hider.transparency, "solids keep visible-point lists");
    }

    #[test]
    fn malformed_solid_blocks_are_located_and_their_geometry_still_drawn() {
        let rib = format!(
            "SolidBegin \"union\"\nSolidEnd\nWorldBegin\nSolidBegin \"xor\"\n{SQUARE}SolidEnd\nSolidBegin \"union\"\n{SQUARE}\
             SolidBegin \"primitive\"\nSolidBegin \"primitive\"\n{SQUARE}SolidEnd\nSolidEnd\nSolidEnd\nSolidEnd\nWorldEnd\n"
        );
        let scene = super::super::load_bytes("t.rib", rib.as_bytes(), &super::super::LoadOptions::default()).expect("loads");
        let at = |line: u32, code: &str| scene.diagnostics.iter().any(|d| d.loc.line == line && d.code == code);
        assert!(at(1, "nesting"), "SolidBegin before the world: {:?}", scene.diagnostics);
        assert!(at(4, "bad-solid"), "unknown operation: {:?}", scene.diagnostics);
        assert!(at(8, "bad-solid"), "geometry in a union outside any primitive: {:?}", scene.diagnostics);
        assert!(at(10, "bad-solid"), "a primitive inside a primitive: {:?}", scene.diagnostics);
        assert!(at(15, "nesting"), "one SolidEnd too many: {:?}", scene.diagnostics);
        let frame = &scene.frames[0];
        let leaves: Vec<_> = frame.prims.iter().map(|p| frame.setup.attrs[p.attr as usize].solid).collect();
        // The nested primitive's square belongs to the enclosing primitive (node 1 of the union 0).
        assert_eq!(leaves, vec![None, None, Some(1)]);
    }

    #[test]
    fn an_output_override_numbers_the_frames_of_a_several_frame_scene() {
        let rib = b"FrameBegin 3\nWorldBegin\nWorldEnd\nFrameEnd\nFrameBegin 7\nWorldBegin\nWorldEnd\nFrameEnd\n";
        let opts = super::super::LoadOptions { overrides: Overrides { output: Some("out/img.png".into()), ..Default::default() }, root: None };
        let scene = super::super::load_bytes("t.rib", rib, &opts).expect("loads");
        let paths: Vec<_> = scene.frames.iter().map(|f| f.setup.displays[0].path.clone()).collect();
        assert_eq!(paths, vec![PathBuf::from("out/img.0003.png"), PathBuf::from("out/img.0007.png")]);
        // Repeated frame numbers: ordinals instead. One frame: the name as given.
        let rib = b"FrameBegin 1\nWorldBegin\nWorldEnd\nFrameEnd\nFrameBegin 1\nWorldBegin\nWorldEnd\nFrameEnd\n";
        let scene = super::super::load_bytes("t.rib", rib, &opts).expect("loads");
        let paths: Vec<_> = scene.frames.iter().map(|f| f.setup.displays[0].path.clone()).collect();
        assert_eq!(paths, vec![PathBuf::from("out/img.0001.png"), PathBuf::from("out/img.0002.png")]);
        let scene = super::super::load_bytes("t.rib", b"WorldBegin\nWorldEnd\n", &opts).expect("loads");
        assert_eq!(scene.frames[0].setup.displays[0].path, PathBuf::from("out/img.png"));
    }

    #[test]
    fn multipass_autoshadows_render_a_depth_pass_from_each_light_before_the_world() {
        let world = "Projection \"perspective\" \"fov\" 40\nFormat 64 48 1\nPixelSamples 3 3\nDisplay \"beauty.tif\" \"file\" \"rgba\"\nTranslate 0 0 10\n\
            WorldBegin\nAttributeBegin\nAttribute \"autoshadows\" \"string shadowmapname\" [\"a.map\"] \"integer res\" [128]\n\
            Translate 0 0 -5\nLightSource \"shadowspot\" 1 \"shadowname\" [\"a.map\"]\nAttributeEnd\nSphere 1 -1 1 360\nWorldEnd\n";
        let scene = load_rib(&format!("Option \"render\" \"integer multipass\" [1]\n{world}"));
        assert!(scene.diagnostics.is_empty(), "{:?}", scene.diagnostics);
        assert_eq!(scene.frames.len(), 2, "the light's pass, then the world's frame");
        let (pass, beauty) = (&scene.frames[0].setup, &scene.frames[1].setup);
        assert_eq!((pass.displays.len(), pass.displays[0].path.to_str(), pass.displays[0].format), (1, Some("a.map"), ImageFormat::DepthMap));
        assert_eq!((pass.camera.xres, pass.camera.yres, pass.camera.screen), (128, 128, [-1.0, 1.0, -1.0, 1.0]));
        assert_eq!((pass.hider.samples_x, pass.hider.samples_y, pass.hider.jitter, pass.hider.depth_filter), (1, 1, false, DepthFilter::Midpoint));
        assert_eq!(beauty.displays[0].path.to_str(), Some("beauty.tif"));
        assert_eq!((beauty.camera.xres, beauty.hider.samples_x), (64, 3));
        // The sphere is 5 units in front of the light and 10 in front of the camera.
        let depth = |f: &super::super::Frame| {
            let b = f.prims[0].bound(&f.setup.attrs[f.prims[0].attr as usize]);
            0.5 * (b.min.z + b.max.z)
        };
        assert!((depth(&scene.frames[0]) - 5.0).abs() < 1e-3, "{}", depth(&scene.frames[0]));
        assert!((depth(&scene.frames[1]) - 10.0).abs() < 1e-3, "{}", depth(&scene.frames[1]));
        // Without multipass the attribute makes nothing.
        let single = load_rib(world);
        assert_eq!(single.frames.len(), 1);
    }

    #[test]
    fn cull_hidden_and_backfacing_are_read_per_primitive_and_default_to_culling() {
        let world = "WorldBegin\nSphere 1 -1 1 360\nAttributeBegin\nAttribute \"cull\" \"hidden\" 0\nSphere 1 -1 1 360\nAttribute \"cull\" \"backfacing\" 0 \"hidden\" 1\nSphere 1 -1 1 360\nAttributeEnd\nSphere 1 -1 1 360\nWorldEnd\n";
        let scene = load_rib(world);
        assert!(scene.diagnostics.is_empty(), "{:?}", scene.diagnostics);
        let frame = &scene.frames[0];
        let cull: Vec<(bool, bool)> = frame.prims.iter().map(|p| frame.setup.attrs[p.attr as usize].cull).map(|c| (c.hidden, c.backfacing)).collect();
        assert_eq!(cull, [(true, true), (false, true), (true, false), (true, true)]);
    }

    #[test]
    fn a_cull_value_other_than_0_or_1_is_a_located_warning_and_keeps_the_setting() {
        let world = "WorldBegin\nAttribute \"cull\" \"hidden\" 0\nAttribute \"cull\" \"hidden\" 2\nAttribute \"cull\" \"float backfacing\" [0.5]\nAttribute \"cull\" \"string backfacing\" \"off\"\nSphere 1 -1 1 360\nWorldEnd\n";
        let scene = load_rib(world);
        let bad: Vec<(u32, &str)> = scene.diagnostics.iter().filter(|d| d.code == "bad-attribute").map(|d| (d.loc.line, d.message.as_str())).collect();
        assert_eq!(
            bad,
            [
                (3, "Attribute \"cull\" \"hidden\" [2] must be 0 or 1; keeping 0"),
                (4, "Attribute \"cull\" \"backfacing\" [0.5] must be 0 or 1; keeping 1"),
                (5, "Attribute \"cull\" \"backfacing\" [\"off\"] must be 0 or 1; keeping 1"),
            ]
        );
        assert!(scene.diagnostics.iter().filter(|d| d.code == "bad-attribute").all(|d| d.severity == Severity::Warning));
        let frame = &scene.frames[0];
        let c = frame.setup.attrs[frame.prims[0].attr as usize].cull;
        assert_eq!((c.hidden, c.backfacing), (false, true));
    }
}
