//! What a bucket needs from its frame besides its own work: [`FrameSetup`] (a farm sends it
//! in INIT), the frame's [`Effects`] and [`RenderLimits`], the unit of bucket work
//! ([`WorkItem`]), and the frame-level context compiled shaders and the imager run in.

use crate::attrs::Attributes;
use crate::camera::Camera;
use crate::geom::Prim;
use crate::hider::HiderConfig;
use crate::output::{DisplaySpec, Exposure};
use crate::shade::Light;
use crate::shaded::ShadedGrid;
use reyes_sched::BucketId;
use serde::{Deserialize, Serialize};

/// One unit of bucket work: a primitive (or split piece) or an already shaded grid.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum WorkItem {
    /// A primitive to bound, split or dice.
    Prim(Prim),
    /// A grid shaded in an earlier bucket, to be sampled here.
    Grid(ShadedGrid),
}

/// What [`FrameSetup::bake_reach`] found of the frame's baking shader instances.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BakeReach {
    /// Some instance may reach a `bake3d()` or `bake()` call.
    pub any: bool,
    /// Every attribute entry with such an instance (every entry, when a light or the imager
    /// may bake) keeps its pieces out of occlusion culling.
    pub order_free: bool,
}

/// Which optional machinery a frame needs (computed once per frame from the scene).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Effects {
    /// Some primitive is partly transparent: visible-point lists are kept.
    pub transparency: bool,
    /// Some primitive is Matte.
    pub matte: bool,
    /// Some primitive is in a level-of-detail transition (drawn at a share of the samples) or
    /// hidden by its `DetailRange`.
    pub level_of_detail: bool,
    /// Some primitive is part of a solid (`SolidBegin`): every hit on a solid's surface is kept
    /// and the solids are walked along each sample's ray.
    pub solids: bool,
    /// A display asks for depth.
    pub z_output: bool,
    /// Some light looks up a shadow map.
    #[serde(default)]
    pub shadows: bool,
    /// Some primitive moves while the shutter is open.
    #[serde(default)]
    pub motion_blur: bool,
    /// The camera has a lens (`DepthOfField`).
    #[serde(default)]
    pub depth_of_field: bool,
}

impl Effects {
    /// Names of the effects in use (for `--stats`).
    pub fn names(&self) -> Vec<&'static str> {
        let mut v = Vec::new();
        if self.transparency {
            v.push("opacity");
        }
        if self.matte {
            v.push("matte");
        }
        if self.level_of_detail {
            v.push("level-of-detail");
        }
        if self.solids {
            v.push("solids");
        }
        if self.z_output {
            v.push("z-output");
        }
        if self.shadows {
            v.push("shadows");
        }
        if self.motion_blur {
            v.push("motion-blur");
        }
        if self.depth_of_field {
            v.push("depth-of-field");
        }
        v
    }
}

/// Limits from `Option "limits"`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct RenderLimits {
    /// `"eyesplits"`: how often a primitive straddling the eye plane may be split (default 10).
    pub eye_splits: u16,
    /// `"gridsize"`: most micropolygons per grid (default 256).
    pub grid_size: u32,
    /// Hard cap on splits of any piece (guards against runaway splitting).
    pub max_split_depth: u32,
    /// Crack prevention: stitch grid boundaries to canonical edge polylines (see [`crate::render::stitch`]).
    pub stitch_edges: bool,
    /// Skip sampling grids hidden behind nearer opaque surfaces (and primitives whose every
    /// grid would be). The image is the same either way; off serves tests and measurements.
    #[serde(default = "yes")]
    pub occlusion_culling: bool,
    /// File big primitives as pieces and start the buckets no primitive reaches at once
    /// ([`file_prims`](super::file_prims)). The image is the same either way; off serves tests
    /// and measurements (`Option "reyes" "quietbuckets" [0]`).
    #[serde(default = "yes")]
    pub quiet_buckets: bool,
    /// `Option "reyes" "specularconvention"`: how `specular()` turns roughness into an exponent
    /// (PRMan's 8/roughness by default).
    #[serde(default)]
    pub specular: crate::shade::SpecularConvention,
}

fn yes() -> bool {
    true
}

impl Default for RenderLimits {
    fn default() -> Self {
        RenderLimits {
            eye_splits: 10,
            grid_size: 256,
            max_split_depth: 48,
            stitch_edges: true,
            occlusion_culling: true,
            quiet_buckets: true,
            specular: crate::shade::SpecularConvention::default(),
        }
    }
}

/// Everything a bucket needs besides its own work: the INIT of a farm.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FrameSetup {
    /// Frame number (FrameBegin), 0 when none.
    pub frame: i32,
    /// Camera and raster mapping.
    pub camera: Camera,
    /// Sampling and hiding settings.
    pub hider: HiderConfig,
    /// Bucket edge in pixels.
    pub bucket_size: u32,
    /// Limits.
    pub limits: RenderLimits,
    /// Attribute table (primitives refer to it by index).
    pub attrs: Vec<Attributes>,
    /// Light table (attributes refer to it by index).
    pub lights: Vec<Light>,
    /// Exposure.
    pub exposure: Exposure,
    /// Imager "background" colour, if any.
    pub background: Option<[f32; 3]>,
    /// An Imager shader, if any (it replaces `background`).
    pub imager: Option<Box<crate::shading::instance::ShaderRef>>,
    /// The displays to write.
    pub displays: Vec<DisplaySpec>,
    /// Effects in use.
    pub effects: Effects,
    /// No shader instance of the frame can reach its program's `bake3d()` or `bake()` calls
    /// (they sit under branches its parameters rule out: [`Self::bake_reach`]), so the
    /// frame renders as one that bakes nothing ([`Self::bakes`]). False unless the scene
    /// builder found it so.
    #[serde(default)]
    pub bake_calls_unreachable: bool,
    /// Every piece whose shaders may bake is kept out of occlusion culling
    /// ([`Self::bakes_in_any_order`]). False unless the scene builder found it so.
    #[serde(default)]
    pub bake_order_free: bool,
    /// `Option "shadow" "bias"`: the depth bias of shadow lookups whose light gives none.
    #[serde(default)]
    pub shadow_bias: f32,
    /// `Option "user"` values by name, for RSL `option("user:name", v)`.
    #[serde(default)]
    pub user_options: Vec<(String, crate::attrs::UserValue)>,
    /// Where texture names are looked for, and the texture cache's bound.
    #[serde(default)]
    pub textures: crate::texture::FrameTextures,
    /// The shadow maps the lights use, found and loaded just before the frame renders
    /// ([`FrameSetup::resolve_shadows`]). The farm master sends them by file (`shadow_files`,
    /// fetched by hash) and workers load them; maps it cannot send that way travel here whole.
    #[serde(default)]
    pub shadow_maps: Vec<crate::shadow::ShadowMap>,
    /// The file each of `shadow_maps` was read from, at the same index.
    #[serde(default)]
    pub shadow_files: Vec<std::path::PathBuf>,
    /// Shadow-map names of `shadow()` calls in compiled shaders, with their index in
    /// `shadow_maps` (filled with the maps).
    #[serde(default)]
    pub shadow_names: Vec<(String, crate::shadow::ShadowLookup)>,
    /// The compiled shaders attributes and lights refer to (by index).
    #[serde(default)]
    pub shaders: Vec<std::sync::Arc<crate::shading::ir::Program>>,
    /// Coordinate systems for compiled shaders.
    #[serde(default)]
    pub spaces: FrameSpaces,
    /// The moving primitives' motion keys (empty without motion blur).
    #[serde(default)]
    pub motion: crate::geom::MotionTable,
    /// The geometry requests delayed archives build when their bucket is rendered (each once,
    /// however many archive primitives name it).
    #[serde(default)]
    pub deferred: crate::geom::archive::DeferredRequests,
    /// The output variables the frame's Displays ask for ([`crate::aov`]; empty: none).
    #[serde(default)]
    pub aovs: crate::aov::FrameAovs,
    /// The occlusion maps compiled shaders name, read on their first lookup (each process
    /// reads its own: they are files, not part of the frame's description).
    #[serde(skip)]
    pub occlusion_maps: crate::occlusion::OcclusionMaps,
    /// What the frame's `bake3d` calls bake (written at its end, [`FrameSetup::write_baked`])
    /// and the point clouds its `texture3d` calls read (each process its own).
    #[serde(skip)]
    pub point_clouds: crate::pointcloud::PointClouds,
}

/// The frame's coordinate systems, as compiled shaders name them.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct FrameSpaces {
    /// "world" to camera, column-major.
    pub world_to_camera: [f32; 16],
    /// `CoordinateSystem`s, each to camera, column-major.
    pub named: Vec<(String, [f32; 16])>,
}

impl FrameSetup {
    /// A frame of nothing but the defaults: a 45° perspective camera of `width × height`
    /// pixels, one sample per pixel, `bucket_size` buckets, one RGBA PNG display `out.png`, no
    /// attributes, lights or shaders. What code that files its own work items starts from (the
    /// farm's tests); a scene's frames come from [`crate::scene::load`].
    pub fn empty(width: u32, height: u32, bucket_size: u32) -> FrameSetup {
        use crate::hider::DepthFilter;
        use crate::output::{DisplayMode, ImageFormat, Quantize};
        FrameSetup {
            frame: 0,
            camera: Camera::perspective(width, height, 45.0),
            hider: HiderConfig {
                samples_x: 1,
                samples_y: 1,
                jitter: false,
                seed: 0,
                filter: crate::filter::Filter::default(),
                transparency: false,
                solids: Default::default(),
                depth_filter: DepthFilter::Min,
                near: 0.1,
                far: 1000.0,
                blur: None,
                aov_stride: 0,
            },
            bucket_size,
            limits: RenderLimits::default(),
            attrs: vec![],
            lights: vec![],
            exposure: Exposure::default(),
            background: None,
            imager: None,
            displays: vec![DisplaySpec {
                path: "out.png".into(),
                format: ImageFormat::Png,
                mode: DisplayMode::Rgba,
                quantize: Quantize::default(),
                tile: 0,
                depth_camera: None,
                append: false,
            }],
            effects: Effects::default(),
            shadow_bias: 0.0,
            user_options: Vec::new(),
            textures: Default::default(),
            shadow_maps: Vec::new(),
            shadow_files: Vec::new(),
            shadow_names: Vec::new(),
            shaders: Vec::new(),
            spaces: Default::default(),
            motion: Default::default(),
            deferred: Default::default(),
            aovs: Default::default(),
            occlusion_maps: Default::default(),
            point_clouds: Default::default(),
            bake_calls_unreachable: false,
            bake_order_free: false,
        }
    }

    /// Finds and loads the shadow maps the frame's lights name, gives each light its lookup and
    /// records the `shadows` effect when one was found. Returns located messages for maps that
    /// could not be found or read (those lights are unshadowed).
    pub fn resolve_shadows(&mut self, places: &dyn crate::shadow::FilePlaces) -> Vec<String> {
        self.shadow_maps.clear();
        self.shadow_files.clear();
        let messages = crate::shadow::resolve_shadow_maps(&mut self.lights, &mut self.shadow_maps, &mut self.shadow_files, self.shadow_bias, places);
        // Maps compiled shaders name through their string parameters.
        let mut names = Vec::new();
        let shader_refs = self.lights.iter().filter_map(|l| l.program.as_deref()).chain(self.attrs.iter().flat_map(|a| a.compiled_shaders()));
        for r in shader_refs {
            let Some(program) = self.shaders.get(r.program as usize) else { continue };
            for (index, value) in &r.overrides {
                if let (Some(p), crate::shading::ir::Const::Strs(v)) = (program.params.get(*index as usize), value)
                    && p.name.to_ascii_lowercase().contains("shadow")
                {
                    names.extend(v.iter().cloned());
                }
            }
        }
        let camera_to_world = self.camera_to_world();
        let (lookups, more) = crate::shadow::resolve_program_shadow_maps(&names, &mut self.shadow_maps, &mut self.shadow_files, camera_to_world, self.shadow_bias, places);
        self.shadow_names = lookups;
        let mut messages = messages;
        messages.extend(more);
        self.effects.shadows = !self.shadow_names.is_empty() || self.lights.iter().any(|l| l.shadow.as_ref().is_some_and(|s| s.lookup.is_some()));
        messages
    }

    /// The frame's file lookups for compiled shaders: shadow maps, textures, occlusion maps.
    pub fn map_lookups(&self) -> crate::shadow::MapLookups<'_> {
        crate::shadow::MapLookups {
            maps: &self.shadow_maps,
            names: &self.shadow_names,
            bias: self.shadow_bias,
            textures: crate::texture::Textures::global(&self.textures),
            occlusion: &self.occlusion_maps,
            camera_to_world: self.camera_to_world(),
            point_clouds: &self.point_clouds,
            baked: &self.point_clouds,
        }
    }

    /// The frame's compiled shaders that bake files (call `bake3d()` or `bake()` anywhere in
    /// their code), each with the call's name.
    pub fn baking_shaders(&self) -> Vec<(&crate::shading::ir::Program, &'static str)> {
        use crate::shading::builtins::Builtin;
        self.shaders.iter().filter_map(|p| [(Builtin::Bake3d, "bake3d"), (Builtin::Bake, "bake")].into_iter().find(|(f, _)| p.calls(*f)).map(|(_, name)| (&**p, name))).collect()
    }

    /// True when the frame may bake files: some compiled shader calls `bake3d()` or `bake()`
    /// ([`Self::baking_shaders`]) and an instance of it may reach the call (unless the scene
    /// builder found none can: [`Self::bake_reach`]).
    pub fn bakes(&self) -> bool {
        !self.bake_calls_unreachable && !self.baking_shaders().is_empty()
    }

    /// True when the frame bakes ([`Self::bakes`]) and what it bakes does not depend on the order
    /// its buckets' work is split, shaded and sampled in, nor on how a bucket is cut into bands:
    /// every piece whose shaders may bake is kept out of occlusion culling (`Attribute "cull"
    /// "hidden" 0`, as PRMan's baking passes set it), so it is shaded wherever its bucket renders
    /// it, whatever was sampled before; a band shades the pieces that reach its rows, the same
    /// grids bit for bit, and the merge drops the repeats. The farm then keeps its tail sharing
    /// and early start for the frame (docs/farm.md, "Baked files").
    pub fn bakes_in_any_order(&self) -> bool {
        self.bakes() && self.bake_order_free
    }

    /// Which of the frame's shader instances may reach a `bake3d()` or `bake()` call, given the
    /// values their parameters are known to hold ([`crate::shading::reach`]); a parameter named
    /// in `primvars` (the frame's primitive variables) may be set per primitive and counts as
    /// unknown. Surface, displacement, atmosphere, light and imager instances are walked with
    /// their values; a layered shader's layers (whose inputs connections may set) count as
    /// baking when their programs call either. `used` are the attribute entries the frame's
    /// primitives use (the table may hold other frames' entries too).
    pub fn bake_reach(&self, primvars: &std::collections::BTreeSet<String>, used: &std::collections::BTreeSet<u32>) -> BakeReach {
        use crate::shading::builtins::Builtin;
        use crate::shading::reach::instance_may_call;
        const BAKING: [Builtin; 2] = [Builtin::Bake3d, Builtin::Bake];
        let fixed = |p: &crate::shading::ir::ParamInfo| !primvars.contains(&p.name);
        let program = |r: &crate::shading::instance::ShaderRef| self.shaders.get(r.program as usize);
        let instance_bakes = |r: &crate::shading::instance::ShaderRef| program(r).is_some_and(|p| BAKING.into_iter().any(|f| instance_may_call(p, &r.overrides, &fixed, f)));
        let attrs_bake = |a: &crate::attrs::Attributes| {
            [&a.surface_layers, &a.displacement_layers].into_iter().flatten().flat_map(|l| l.shaders()).any(|r| program(r).is_some_and(|p| BAKING.into_iter().any(|f| p.calls(f))))
                || [&a.surface_program, &a.displacement, &a.atmosphere].into_iter().flatten().any(instance_bakes)
        };
        // A light's or the imager's code runs for every shaded point.
        let everywhere = self.lights.iter().filter_map(|l| l.program.as_deref()).any(instance_bakes) || self.imager.as_deref().is_some_and(instance_bakes);
        let mut reach = BakeReach { any: everywhere, order_free: true };
        for a in used.iter().filter_map(|&i| self.attrs.get(i as usize)) {
            if everywhere || attrs_bake(a) {
                reach.any = true;
                reach.order_free &= !a.cull.hidden;
            }
        }
        reach
    }

    /// Writes the point clouds the frame's `bake3d` calls baked (once the frame has rendered)
    /// where `places` puts the scene's files. Returns the files written and located messages.
    pub fn write_baked(&self, places: &dyn crate::shadow::FilePlaces) -> (Vec<std::path::PathBuf>, Vec<String>) {
        self.point_clouds.write_baked(places)
    }

    /// Render camera space → world space.
    fn camera_to_world(&self) -> glam::Mat4 {
        let world = glam::Mat4::from_cols_array(&self.spaces.world_to_camera);
        if world == glam::Mat4::ZERO { glam::Mat4::IDENTITY } else { world.inverse() }
    }

    /// Buckets across and down for the crop window.
    pub fn bucket_counts(&self) -> (u32, u32) {
        let [x0, x1, y0, y1] = self.camera.crop;
        let bs = self.bucket_size.max(1);
        ((x1 - x0).div_ceil(bs).max(1), (y1 - y0).div_ceil(bs).max(1))
    }
    /// Pixel rectangle `x0, y0, x1, y1` of a bucket (clipped to the crop window).
    pub fn bucket_pixels(&self, b: BucketId) -> (u32, u32, u32, u32) {
        let [cx0, cx1, cy0, cy1] = self.camera.crop;
        let bs = self.bucket_size.max(1);
        let x0 = cx0 + b.i * bs;
        let y0 = cy0 + b.j * bs;
        (x0, y0, (x0 + bs).min(cx1), (y0 + bs).min(cy1))
    }

    /// The image rows `[first, end)` of `part` of bucket `b` (all of its rows for the whole
    /// bucket).
    pub fn part_rows(&self, b: BucketId, part: reyes_sched::Part) -> (u32, u32) {
        let (_, y0, _, y1) = self.bucket_pixels(b);
        let (first, end) = part.rows(y1 - y0);
        (y0 + first, y0 + end)
    }
}

/// What compiled shaders need from the frame ("object" space is the camera's until a
/// primitive sets it).
pub(super) fn frame_shading<'a>(
    setup: &'a FrameSetup,
    lookups: &'a crate::shadow::MapLookups<'a>,
    messages: &'a crate::shading::exec::MessageFn<'a>,
) -> crate::shading::run::FrameShading<'a> {
    let camera = &setup.camera;
    let world = glam::Mat4::from_cols_array(&setup.spaces.world_to_camera);
    crate::shading::run::FrameShading {
        messages,
        programs: &setup.shaders,
        spaces: crate::shading::exec::Spaces {
            world: if world == glam::Mat4::ZERO { glam::Mat4::IDENTITY } else { world },
            object: glam::Mat4::IDENTITY,
            shader: glam::Mat4::IDENTITY,
            screen_from_camera: camera.screen_from_camera(),
            ndc_from_screen: camera.ndc_from_screen(),
            raster_from_ndc: camera.raster_from_ndc(),
            named: &setup.spaces.named,
            clip: (camera.near, camera.far),
        },
        options: crate::shading::exec::ExecOptions { specular: setup.limits.specular, orthographic: !camera.is_perspective() },
        lookups,
        maps: &setup.shadow_maps,
        reads: crate::shading::ir::MessageReads::of(setup.shaders.iter().map(|p| &**p)),
        aovs: &setup.aovs,
    }
}

impl crate::output::PixelImager for FrameSetup {
    /// Runs the frame's Imager shader; `origin` is in image (crop window) coordinates.
    fn apply(&self, pixels: &mut [[f32; 4]], width: usize, origin: (u32, u32)) {
        let Some(shader) = &self.imager else { return };
        let lookups = self.map_lookups();
        let messages = |func: crate::shading::builtins::Builtin, name: &str| frame_query(self, None, func, name);
        let frame = frame_shading(self, &lookups, &messages);
        let raster = (origin.0 + self.camera.crop[0], origin.1 + self.camera.crop[2]);
        crate::shading::run::shade_imager(pixels, width, raster, shader, &frame);
    }
}

impl FrameSetup {
    /// The frame's imager (Imager "background" or a shader) and Exposure.
    pub fn pixel_transform(&self) -> crate::output::PixelTransform<'_> {
        let imager = self.imager.is_some().then_some(self as &dyn crate::output::PixelImager);
        crate::output::PixelTransform { exposure: self.exposure, background: self.background, imager }
    }
}

/// `option()` and `attribute()` for compiled shaders: the options and attributes RISpec names
/// that this renderer keeps, `"identifier:name"`, and every `user:` one the scene set (no
/// attributes for an imager).
pub(super) fn frame_query(setup: &FrameSetup, attrs: Option<&Attributes>, func: crate::shading::builtins::Builtin, name: &str) -> Option<crate::shading::exec::PassedValue> {
    use crate::attrs::UserValue;
    use crate::shading::builtins::Builtin;
    use crate::shading::exec::PassedValue;
    let user = |table: &[(String, UserValue)], key: &str| {
        table.iter().find(|(n, _)| n == key).map(|(_, v)| match v {
            UserValue::Num(v) => PassedValue::Num(v.clone(), false),
            UserValue::Str(s) => PassedValue::Str(s.clone()),
        })
    };
    match (func, name.strip_prefix("user:")) {
        (Builtin::OptionQuery, Some(key)) => return user(&setup.user_options, key),
        (Builtin::Attribute, Some(key)) => return user(&attrs?.user, key),
        _ => {}
    }
    if func == Builtin::Attribute && name == "identifier:name" {
        return attrs?.name.clone().map(PassedValue::Str);
    }
    let camera = &setup.camera;
    let values = match (func, name) {
        (Builtin::OptionQuery, "Format") => vec![camera.xres as f32, camera.yres as f32, camera.pixel_aspect],
        (Builtin::OptionQuery, "Clipping") => vec![camera.near, camera.far],
        (Builtin::OptionQuery, "PixelSamples") => vec![setup.hider.samples_x as f32, setup.hider.samples_y as f32],
        (Builtin::OptionQuery, "Exposure") => vec![setup.exposure.gain, setup.exposure.gamma],
        (Builtin::Attribute, "ShadingRate") => vec![attrs?.shading_rate],
        (Builtin::Attribute, "Sides") => vec![f32::from(attrs?.sides)],
        (Builtin::Attribute, "Matte") => vec![f32::from(u8::from(attrs?.matte))],
        (Builtin::Attribute, "displacementbound:sphere") => vec![attrs?.displacement_bound],
        (Builtin::Attribute, "cull:hidden") => vec![f32::from(u8::from(attrs?.cull.hidden))],
        (Builtin::Attribute, "cull:backfacing") => vec![f32::from(u8::from(attrs?.cull.backfacing))],
        _ => return None,
    };
    Some(PassedValue::Num(values, false))
}
