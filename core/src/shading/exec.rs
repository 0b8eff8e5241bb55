//! Running a [`Program`] over a whole grid: structure-of-arrays registers, one instruction at a
//! time over every point, a mask of active points for varying control flow.
//!
//! - A register holds one value (uniform) until something varying is stored into it; every
//!   operation on uniform operands computes one value, not one per point.
//! - Temporaries are computed at every point of the grid (inactive points included; their
//!   values are never stored), so only stores into variables look at the mask. A block whose
//!   mask has no active point is skipped.
//! - `break`, `continue` and `return` take the active points out of the mask until the loop or
//!   function they leave ends; lights are evaluated once per grid into a [`LightCache`].
//! - Registers are reused from grid to grid: a warmed-up [`Machine`] allocates nothing.

// Masks, registers and light samples are parallel arrays indexed by point: index loops say
// that most plainly.
#![allow(clippy::needless_range_loop)]

use super::builtins::Builtin;
use super::ir::{BinaryOp, Const, Conversion, Global, Inst, Program, Reg, SpaceCast, Ty, UnaryOp};
use glam::{Mat4, Vec3};
use std::sync::Arc;

/// One register's contents.
#[derive(Clone, Debug)]
enum Slot {
    /// Numbers: `width` floats (uniform) or `width × n` (varying, point-major).
    Num { data: Vec<f32>, varying: bool },
    /// Strings (uniform): one, or one per array element.
    Str(Vec<Arc<str>>),
}

impl Default for Slot {
    fn default() -> Self {
        Slot::Num { data: Vec::new(), varying: false }
    }
}

/// The coordinate systems a shader can name, each as a matrix from that space to the
/// shading space ("current", which is camera space here).
#[derive(Clone, Debug)]
pub struct Spaces<'a> {
    /// "world" to camera.
    pub world: Mat4,
    /// "object" to camera (the primitive's transform).
    pub object: Mat4,
    /// "shader" to camera (the transform when the shader was declared).
    pub shader: Mat4,
    /// Camera to "screen".
    pub screen_from_camera: Mat4,
    /// Screen to "NDC".
    pub ndc_from_screen: Mat4,
    /// NDC to "raster".
    pub raster_from_ndc: Mat4,
    /// Named coordinate systems (`CoordinateSystem`), each to camera (column-major).
    pub named: &'a [(String, [f32; 16])],
    /// Near and far clipping planes (for `depth()`).
    pub clip: (f32, f32),
}

impl Spaces<'_> {
    /// The matrix from space `name` to camera space, `None` when unknown.
    pub fn to_camera(&self, name: &str) -> Option<Mat4> {
        Some(match name {
            "current" | "camera" => Mat4::IDENTITY,
            "world" => self.world,
            "object" => self.object,
            "shader" => self.shader,
            "screen" => self.screen_from_camera.inverse(),
            "NDC" => (self.ndc_from_screen * self.screen_from_camera).inverse(),
            "raster" => (self.raster_from_ndc * self.ndc_from_screen * self.screen_from_camera).inverse(),
            other => return self.named.iter().find(|(n, _)| n == other).map(|(_, m)| Mat4::from_cols_array(m)),
        })
    }
}

impl Default for Spaces<'static> {
    fn default() -> Self {
        Spaces {
            world: Mat4::IDENTITY,
            object: Mat4::IDENTITY,
            shader: Mat4::IDENTITY,
            screen_from_camera: Mat4::IDENTITY,
            ndc_from_screen: Mat4::IDENTITY,
            raster_from_ndc: Mat4::IDENTITY,
            named: &[],
            clip: (0.0, 1.0),
        }
    }
}

/// Lookups into files a shader names: shadow maps, textures, environments.
pub trait Lookups {
    /// `1 - visibility` of `p` (camera space) in shadow map `name`, `None` when there is none.
    /// `dp` is `p`'s change over one grid step along u and along v: with `options.width` it
    /// sizes the filter, as RISpec's shadow() filters over the shaded area.
    fn shadow(&self, name: &str, p: Vec3, dp: [Vec3; 2], options: &crate::shadow::ShadowOptions) -> Option<f32>;
    /// Filtered texture lookups over `footprints`: `width` channels each into `out`. `Err`
    /// (why) when the map cannot be had; the caller fills.
    fn texture(&self, name: &str, options: &crate::texture::LookupOptions, footprints: &[crate::texture::Footprint], width: usize, out: &mut [f32]) -> Result<(), String>;
    /// Environment lookups by direction (each with its change along u and along v).
    fn environment(&self, name: &str, options: &crate::texture::LookupOptions, directions: &[[Vec3; 3]], width: usize, out: &mut [f32]) -> Result<(), String>;
    /// What `textureinfo()` tells about `name`.
    fn texture_info(&self, name: &str) -> Option<crate::texture::TextureInfo>;
    /// `bump()`'s slopes of the map's channel `options.first` per unit s and t at each
    /// footprint ([`crate::texture::Textures::slopes`]). `Err` (why) when the map cannot be had.
    fn texture_slopes(&self, name: &str, _options: &crate::texture::LookupOptions, _footprints: &[crate::texture::Footprint], _out: &mut [[f32; 2]]) -> Result<(), String> {
        Err(format!("bump \"{name}\": no texture files here"))
    }
    /// `occlusion(name, P, N, ...)` at each point (camera space) into `out`: the hidden share of
    /// the sky ([`crate::occlusion`]). `Err` (why) when the map cannot be had.
    fn occlusion(&self, name: &str, _points: &[(Vec3, Vec3)], _options: &crate::occlusion::OcclusionOptions, _out: &mut [f32]) -> Result<(), String> {
        Err(format!("occlusion map \"{name}\": no map files here"))
    }
    /// `bake3d`: adds one call's points to the frame's cloud `file` ([`crate::pointcloud`]).
    /// `Err` (why) when this frame cannot bake.
    fn bake3d(&self, file: &str, _channels: Vec<crate::pointcloud::Channel>, _data: Vec<f32>) -> Result<(), String> {
        Err(format!("bake3d(\"{file}\"): no point clouds are baked here"))
    }
    /// `bake`: adds one call's 2-D samples (`s t` and `width` floats each) to the frame's bake
    /// `file` ([`crate::texture::bake`]). `Err` (why) when this frame cannot bake.
    fn bake_2d(&self, file: &str, _width: usize, _data: Vec<f32>) -> Result<(), String> {
        Err(format!("bake(\"{file}\"): nothing is baked here"))
    }
    /// `texture3d`: the cloud `name`, read on the frame's first lookup. `Err` (why) when it
    /// cannot be had.
    fn point_cloud(&self, name: &str) -> Result<Arc<crate::pointcloud::CloudIndex>, String> {
        Err(format!("point cloud \"{name}\": no point cloud files here"))
    }
}

/// A [`Lookups`] with no files: every lookup fails.
pub struct NoLookups;

impl Lookups for NoLookups {
    fn shadow(&self, _: &str, _: Vec3, _: [Vec3; 2], _: &crate::shadow::ShadowOptions) -> Option<f32> {
        None
    }
    fn texture(&self, name: &str, _: &crate::texture::LookupOptions, _: &[crate::texture::Footprint], _: usize, _: &mut [f32]) -> Result<(), String> {
        Err(format!("texture \"{name}\": no texture files here"))
    }
    fn environment(&self, name: &str, _: &crate::texture::LookupOptions, _: &[[Vec3; 3]], _: usize, _: &mut [f32]) -> Result<(), String> {
        Err(format!("environment \"{name}\": no texture files here"))
    }
    fn texture_info(&self, _: &str) -> Option<crate::texture::TextureInfo> {
        None
    }
}

/// What one light gives at each point of a grid.
#[derive(Clone, Debug, Default)]
pub struct LightSample {
    /// An ambient light (no `illuminate` or `solar`): counted by `ambient()` only.
    pub ambient: bool,
    /// `__category` of the light.
    pub category: String,
    /// Surface-to-light vector per point (RSL's `L` in `illuminance`; its length is the
    /// distance for positional lights).
    pub l: Vec<Vec3>,
    /// `Cl` per point.
    pub cl: Vec<Vec3>,
    /// Whether the light reaches each point.
    pub reach: Vec<bool>,
    /// The light's parameters after it ran, when a surface reads them (`lightsource()`).
    pub params: ParamValues,
}

/// A shader's parameters as they stood after it ran: what message passing (`surface("Kd",
/// x)`, `lightsource(…)`, …) reads from another shader of the same primitive.
#[derive(Clone, Debug, Default)]
pub struct ParamValues {
    entries: Vec<(Arc<str>, Slot)>,
}

impl ParamValues {
    /// No parameters (nothing exported).
    pub fn clear(&mut self) {
        self.entries.clear();
    }
    /// The parameter named `name`.
    fn get(&self, name: &str) -> Option<&Slot> {
        self.entries.iter().find(|(n, _)| &**n == name).map(|(_, s)| s)
    }
}

/// The parameter values of the primitive's other shaders that this run may read.
#[derive(Clone, Copy, Debug, Default)]
pub struct Passed<'a> {
    /// The surface's (for lights and the atmosphere).
    pub surface: Option<&'a ParamValues>,
    /// The displacement's (for the surface and the atmosphere).
    pub displacement: Option<&'a ParamValues>,
}

/// The lights of one grid, evaluated at most once.
#[derive(Debug, Default)]
pub struct LightCache {
    /// One entry per light, in the primitive's light order.
    pub lights: Vec<LightSample>,
    /// True once filled for the current grid.
    pub ready: bool,
}

/// Produces the lights' samples at the given surface positions and normals (the render layer
/// implements it for built-in and compiled lights).
pub trait LightSource {
    /// Fills `cache.lights` for points `p` with normals `n`; `surface` holds the calling
    /// surface's parameters when a light reads them (`surface()` in a light shader).
    fn evaluate(&mut self, p: &[Vec3], n: &[Vec3], surface: &ParamValues, cache: &mut LightCache);
}

/// Options that change what the standard functions compute.
#[derive(Clone, Copy, Debug, Default)]
pub struct ExecOptions {
    /// `specular()`'s exponent convention.
    pub specular: crate::shade::SpecularConvention,
    /// The frame's camera is orthographic (I is along +z).
    pub orthographic: bool,
}

/// Where the grid's points lie: `nu+1` by `nv+1` in row-major order, or a plain list (lights,
/// imagers) with no neighbours.
#[derive(Clone, Copy, Debug)]
pub struct Topology {
    /// Points per row (`nu + 1`), or the point count for a list.
    pub row: usize,
    /// Rows.
    pub rows: usize,
    /// Rows per piece of a joined grid ([`crate::grid::Grid::block_rows`]; 0: one surface):
    /// differences along v never cross from one piece to the next.
    pub block_rows: usize,
}

/// Everything a run needs besides the registers.
pub struct Env<'a> {
    /// The coordinate systems.
    pub spaces: Spaces<'a>,
    /// File lookups.
    pub lookups: &'a dyn Lookups,
    /// The lights (surfaces and volumes).
    pub lights: Option<&'a mut dyn LightSource>,
    /// Options.
    pub options: ExecOptions,
    /// Grid shape, for derivatives.
    pub topology: Topology,
    /// The primitive's normals are flipped (Orientation against the transform's handedness):
    /// `calculatenormal` follows it.
    pub flip_normals: bool,
    /// Warnings raised while running (the caller reports each once).
    pub warnings: &'a mut Vec<String>,
    /// `attribute()` and `option()`: the frame's answers by name.
    pub messages: &'a MessageFn<'a>,
    /// Message passing: the parameters other shaders of the primitive left.
    pub passed: Passed<'a>,
    /// The lights read the surface's parameters: export them before evaluating lights.
    pub lights_read_surface: bool,
}

impl<'a> Env<'a> {
    /// An environment with no frame around it: identity spaces, no files, no lights, nothing
    /// passed (parameter defaults, tests).
    pub fn detached(topology: Topology, warnings: &'a mut Vec<String>, messages: &'a MessageFn<'a>) -> Self {
        Env {
            spaces: Spaces::default(),
            lookups: &NoLookups,
            lights: None,
            options: ExecOptions::default(),
            topology,
            flip_normals: false,
            warnings,
            messages,
            passed: Passed::default(),
            lights_read_surface: false,
        }
    }
}

/// Answers a query by kind and name: per-point floats (uniform when `false`), or `None`.
pub type MessageFn<'a> = dyn Fn(Builtin, &str) -> Option<PassedValue> + 'a;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum FrameKind {
    Loop,
    Function,
}

#[derive(Debug)]
struct CtlFrame {
    kind: FrameKind,
    broken: Vec<bool>,
    continued: Vec<bool>,
}

/// Passes of every loop of one run together before a run is stopped (a shader stuck in an
/// endless loop must not hang the render).
const MAX_LOOP_PASSES: u64 = 1 << 18;

/// The interpreter's state for one program: registers, masks, control frames.
#[derive(Debug, Default)]
pub struct Machine {
    slots: Vec<Slot>,
    widths: Vec<usize>,
    n: usize,
    frames: Vec<CtlFrame>,
    pool: Vec<Vec<bool>>,
    passes: u64,
    lights: LightCache,
    /// Illuminance nesting: the light index and its reach, per level.
    light_stack: Vec<usize>,
    /// Light shaders: where `illuminate`/`solar` reached.
    reached: Vec<bool>,
    rng_state: u64,
    /// A joined grid's `random()` streams, one per piece (empty otherwise), and the points of
    /// each piece: every piece draws its own stream, as it would shaded alone.
    rng_pieces: Vec<u64>,
    rng_piece_points: usize,
    /// Where the lights were evaluated (positions, normals), kept for the next grid.
    light_points: (Vec<Vec3>, Vec<Vec3>),
    /// Scratch for the lighting functions' per-point arguments.
    pub(super) light_args: (Vec<Vec3>, Vec<Vec3>, Vec<f32>),
    /// Inside `illuminance`: the current light's parameters (`lightsource()`).
    light_params: ParamValues,
    /// The surface's parameters handed to its lights (when they read them).
    caller_params: ParamValues,
}

/// Why a run stopped early.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ExecError {
    /// A loop ran too long.
    #[error("{0}: loops ran more than {MAX_LOOP_PASSES} passes on one grid: stopped")]
    Runaway(String),
}

impl Machine {
    /// A machine for `program` over `n` points: registers sized, literals loaded, every other
    /// register zero and uniform.
    pub fn prepare(&mut self, program: &Program, n: usize) {
        self.n = n;
        self.passes = 0;
        self.frames.clear();
        self.light_stack.clear();
        self.lights.ready = false;
        self.slots.resize_with(program.regs.len(), Slot::default);
        self.slots.truncate(program.regs.len());
        self.widths.clear();
        for (slot, info) in self.slots.iter_mut().zip(&program.regs) {
            let w = info.width();
            self.widths.push(w);
            match (&info.init, info.ty) {
                (Some(Const::Strs(s)), _) => *slot = Slot::Str(s.iter().map(|x| Arc::from(x.as_str())).collect()),
                (_, Ty::String) => *slot = Slot::Str(vec![Arc::from(""); info.array.map_or(1, |a| a as usize)]),
                (Some(Const::Floats(f)), _) => set_uniform(slot, f),
                (None, _) => {
                    if let Slot::Num { data, varying } = slot {
                        data.clear();
                        data.resize(w, 0.0);
                        *varying = false;
                    } else {
                        *slot = Slot::Num { data: vec![0.0; w], varying: false };
                    }
                }
            }
        }
    }

    /// Sets a register to per-point values (`values.len()` is width × n) or a uniform value
    /// (`values.len()` is the width).
    pub fn set(&mut self, reg: Reg, values: &[f32]) {
        let w = self.widths.get(reg as usize).copied().unwrap_or(0);
        let Some(slot) = self.slots.get_mut(reg as usize) else { return };
        let varying = values.len() != w;
        match slot {
            Slot::Num { data, varying: v } => {
                data.clear();
                data.extend_from_slice(values);
                *v = varying;
            }
            Slot::Str(_) => {}
        }
    }

    /// Sets a triple register from per-point vectors.
    pub fn set_vec3(&mut self, reg: Reg, values: &[Vec3]) {
        let Some(Slot::Num { data, varying }) = self.slots.get_mut(reg as usize) else { return };
        data.clear();
        data.extend(values.iter().flat_map(|v| v.to_array()));
        *varying = true;
    }

    /// Sets a string register.
    pub fn set_strings(&mut self, reg: Reg, values: &[String]) {
        if let Some(slot) = self.slots.get_mut(reg as usize) {
            *slot = Slot::Str(values.iter().map(|s| Arc::from(s.as_str())).collect());
        }
    }

    /// A register's floats and whether they vary (`None` for strings).
    pub fn get(&self, reg: Reg) -> Option<(&[f32], bool)> {
        match self.slots.get(reg as usize)? {
            Slot::Num { data, varying } => Some((data, *varying)),
            Slot::Str(_) => None,
        }
    }

    /// Writes a triple register into `out` (one entry per point).
    pub fn get_vec3(&self, reg: Reg, out: &mut [Vec3]) {
        let Some((data, varying)) = self.get(reg) else { return };
        for (i, o) in out.iter_mut().enumerate() {
            let k = if varying { 3 * i } else { 0 };
            if let Some(v) = data.get(k..k + 3) {
                *o = Vec3::new(v[0], v[1], v[2]);
            }
        }
    }

    /// Writes a float register into `out`.
    pub fn get_f32(&self, reg: Reg, out: &mut [f32]) {
        let Some((data, varying)) = self.get(reg) else { return };
        for (i, o) in out.iter_mut().enumerate() {
            if let Some(&v) = data.get(if varying { i } else { 0 }) {
                *o = v;
            }
        }
    }

    /// The string in a register (its first element).
    pub fn get_str(&self, reg: Reg) -> Option<&str> {
        match self.slots.get(reg as usize)? {
            Slot::Str(s) => s.first().map(|s| &**s),
            Slot::Num { .. } => None,
        }
    }

    /// Runs the parameters' default code.
    pub fn run_init(&mut self, program: &Program, env: &mut Env) -> Result<(), ExecError> {
        let mut mask = self.full_mask();
        let r = self.block(&program.init, &mut mask, program, env);
        self.pool.push(mask);
        r
    }

    /// Runs the body over every point.
    pub fn run(&mut self, program: &Program, env: &mut Env) -> Result<(), ExecError> {
        self.reached.clear();
        self.reached.resize(self.n, false);
        let mut mask = self.full_mask();
        let r = self.block(&program.body, &mut mask, program, env);
        self.pool.push(mask);
        r
    }

    /// Light shaders: where an `illuminate` or `solar` statement reached.
    pub fn reached(&self) -> &[bool] {
        &self.reached
    }

    fn full_mask(&mut self) -> Vec<bool> {
        let mut m = self.pool.pop().unwrap_or_default();
        m.clear();
        m.resize(self.n, true);
        m
    }

    fn empty_mask(&mut self) -> Vec<bool> {
        let mut m = self.pool.pop().unwrap_or_default();
        m.clear();
        m.resize(self.n, false);
        m
    }

    fn block(&mut self, code: &[Inst], mask: &mut Vec<bool>, program: &Program, env: &mut Env) -> Result<(), ExecError> {
        if !mask.iter().any(|&m| m) {
            return Ok(());
        }
        for inst in code {
            self.inst(inst, mask, program, env)?;
            // Only control flow changes the mask: look again after it, not after every step.
            if is_control(inst) && !mask.iter().any(|&m| m) {
                return Ok(());
            }
        }
        Ok(())
    }

    fn take(&mut self, reg: Reg) -> Slot {
        self.slots.get_mut(reg as usize).map(std::mem::take).unwrap_or_default()
    }

    fn put(&mut self, reg: Reg, slot: Slot) {
        if let Some(s) = self.slots.get_mut(reg as usize) {
            *s = slot;
        }
    }

    fn width(&self, reg: Reg) -> usize {
        self.widths.get(reg as usize).copied().unwrap_or(0)
    }

    /// (data, stride per point in floats) of a numeric register; uniform registers have
    /// stride 0 so one loop serves both.
    fn num(&self, reg: Reg) -> (&[f32], usize) {
        match self.slots.get(reg as usize) {
            Some(Slot::Num { data, varying }) => (data, if *varying { self.width(reg) } else { 0 }),
            _ => (&[], 0),
        }
    }

    fn varying(&self, reg: Reg) -> bool {
        matches!(self.slots.get(reg as usize), Some(Slot::Num { varying: true, .. }))
    }

    fn string(&self, reg: Reg) -> Arc<str> {
        match self.slots.get(reg as usize) {
            Some(Slot::Str(s)) => s.first().cloned().unwrap_or_else(|| Arc::from("")),
            _ => Arc::from(""),
        }
    }

    /// Takes `dst`'s buffer, sized for `varying` or not.
    fn out(&mut self, dst: Reg, varying: bool) -> Vec<f32> {
        let w = self.width(dst);
        let mut data = match self.take(dst) {
            Slot::Num { data, .. } => data,
            Slot::Str(_) => Vec::new(),
        };
        data.clear();
        data.resize(if varying { w * self.n } else { w }, 0.0);
        data
    }

    fn inst(&mut self, inst: &Inst, mask: &mut Vec<bool>, program: &Program, env: &mut Env) -> Result<(), ExecError> {
        match inst {
            Inst::Copy { dst, src } => {
                let slot = self.slots.get(*src as usize).cloned().unwrap_or_default();
                self.copy_into(*dst, slot);
            }
            Inst::Store { dst, src } => self.store(*dst, *src, mask),
            Inst::StoreElem { dst, index, src } => self.store_elem(*dst, *index, *src, mask),
            Inst::LoadElem { dst, src, index } => self.load_elem(*dst, *src, *index),
            Inst::Unary { op, dst, src } => {
                let varying = self.varying(*src);
                let mut out = self.out(*dst, varying);
                let (a, _) = self.num(*src);
                match op {
                    UnaryOp::Neg => out.iter_mut().zip(a).for_each(|(o, &x)| *o = -x),
                    UnaryOp::Not => {
                        let w = self.width(*src).max(1);
                        for (o, x) in out.iter_mut().zip(a.chunks(w)) {
                            *o = f32::from(u8::from(x.iter().all(|&v| v == 0.0)));
                        }
                    }
                }
                self.put(*dst, Slot::Num { data: out, varying });
            }
            Inst::Binary { op, dst, a, b } => self.binary(*op, *dst, *a, *b),
            Inst::Convert { conv, dst, src } => {
                let varying = self.varying(*src);
                let mut out = self.out(*dst, varying);
                let (a, _) = self.num(*src);
                match conv {
                    Conversion::Splat3 => {
                        for (o, &x) in out.chunks_mut(3).zip(a) {
                            o.fill(x);
                        }
                    }
                    Conversion::Diagonal => {
                        for (o, &x) in out.chunks_mut(16).zip(a) {
                            o.fill(0.0);
                            for k in 0..4 {
                                o[k * 5] = x;
                            }
                        }
                    }
                }
                self.put(*dst, Slot::Num { data: out, varying });
            }
            Inst::SpaceCast { kind, dst, space, src } => self.space_cast(*kind, *dst, *space, *src, env),
            Inst::Pack { dst, srcs } if matches!(self.slots.get(*dst as usize), Some(Slot::Str(_))) => {
                // A string array literal: strings are uniform, one per element.
                let parts: Vec<Arc<str>> = srcs.iter().map(|&s| self.string(s)).collect();
                self.put(*dst, Slot::Str(parts));
            }
            Inst::Pack { dst, srcs } => {
                let varying = srcs.iter().any(|&s| self.varying(s));
                let mut out = self.out(*dst, varying);
                let w = self.width(*dst);
                let m = if varying { self.n } else { 1 };
                let mut offset = 0;
                for &s in srcs {
                    let sw = self.width(s);
                    let (a, sa) = self.num(s);
                    for i in 0..m {
                        for k in 0..sw {
                            if let (Some(o), Some(&x)) = (out.get_mut(i * w + offset + k), a.get(i * sa + k)) {
                                *o = x;
                            }
                        }
                    }
                    offset += sw;
                }
                self.put(*dst, Slot::Num { data: out, varying });
            }
            Inst::Select { dst, cond, a, b } => {
                let varying = self.varying(*cond) || self.varying(*a) || self.varying(*b);
                let mut out = self.out(*dst, varying);
                let w = self.width(*dst);
                let (c, sc) = self.num(*cond);
                let (x, sx) = self.num(*a);
                let (y, sy) = self.num(*b);
                let m = if varying { self.n } else { 1 };
                for i in 0..m {
                    let pick_a = c.get(i * sc.min(1)).is_some_and(|&v| v != 0.0);
                    let (src, stride) = if pick_a { (x, sx) } else { (y, sy) };
                    for k in 0..w {
                        out[i * w + k] = src.get(i * stride + k).copied().unwrap_or(0.0);
                    }
                }
                self.put(*dst, Slot::Num { data: out, varying });
            }
            Inst::Call { func, dst, args, outs } => self.call(*func, *dst, args, outs, mask, program, env),
            Inst::If { cond, then, otherwise } => {
                if !self.varying(*cond) {
                    let (c, _) = self.num(*cond);
                    let taken = c.first().is_some_and(|&v| v != 0.0);
                    return self.block(if taken { then } else { otherwise }, mask, program, env);
                }
                let mut then_mask = self.empty_mask();
                let mut else_mask = self.empty_mask();
                {
                    let (c, _) = self.num(*cond);
                    for i in 0..self.n {
                        if mask[i] {
                            if c.get(i).is_some_and(|&v| v != 0.0) {
                                then_mask[i] = true;
                            } else {
                                else_mask[i] = true;
                            }
                        }
                    }
                }
                let r = self.block(then, &mut then_mask, program, env).and_then(|()| self.block(otherwise, &mut else_mask, program, env));
                for i in 0..self.n {
                    mask[i] = then_mask[i] || else_mask[i];
                }
                self.pool.push(then_mask);
                self.pool.push(else_mask);
                r?;
            }
            Inst::Loop { cond_code, cond, body, step } => self.run_loop(cond_code, *cond, body, step, mask, program, env)?,
            Inst::Break(levels) | Inst::Continue(levels) => {
                let is_break = matches!(inst, Inst::Break(_));
                let mut left = *levels;
                for f in self.frames.iter_mut().rev() {
                    if f.kind == FrameKind::Function {
                        break;
                    }
                    left -= 1;
                    if left == 0 {
                        let target = if is_break { &mut f.broken } else { &mut f.continued };
                        for (t, &m) in target.iter_mut().zip(mask.iter()) {
                            *t |= m;
                        }
                        break;
                    }
                }
                mask.fill(false);
            }
            Inst::Function { body } => {
                let returned = self.empty_mask();
                let continued = Vec::new();
                self.frames.push(CtlFrame { kind: FrameKind::Function, broken: returned, continued });
                let r = self.block(body, mask, program, env);
                if let Some(f) = self.frames.pop() {
                    for (m, &b) in mask.iter_mut().zip(&f.broken) {
                        *m |= b;
                    }
                    self.pool.push(f.broken);
                }
                r?;
            }
            Inst::Return => {
                if let Some(f) = self.frames.iter_mut().rev().find(|f| f.kind == FrameKind::Function) {
                    for (t, &m) in f.broken.iter_mut().zip(mask.iter()) {
                        *t |= m;
                    }
                }
                mask.fill(false);
            }
            Inst::Illuminance { category, pos, cone, body, l, cl } => self.illuminance(*category, *pos, *cone, body, *l, *cl, mask, program, env)?,
            Inst::Illuminate { pos, cone, body } => self.illuminate(Some(*pos), *cone, body, mask, program, env)?,
            Inst::Solar { cone, body } => self.illuminate(None, *cone, body, mask, program, env)?,
        }
        Ok(())
    }

    fn copy_into(&mut self, dst: Reg, src: Slot) {
        match (self.slots.get_mut(dst as usize), src) {
            (Some(Slot::Num { data, varying }), Slot::Num { data: s, varying: v }) => {
                data.clear();
                data.extend_from_slice(&s);
                *varying = v;
            }
            (Some(d), s) => *d = s,
            (None, _) => {}
        }
    }

    fn store(&mut self, dst: Reg, src: Reg, mask: &[bool]) {
        if dst == src {
            return;
        }
        if let Some(Slot::Str(s)) = self.slots.get(src as usize) {
            // Strings are uniform: a store under any active point takes effect.
            let s = s.clone();
            self.put(dst, Slot::Str(s));
            return;
        }
        let all = mask.iter().all(|&m| m);
        if all {
            let slot = self.slots.get(src as usize).cloned().unwrap_or_default();
            self.copy_into(dst, slot);
            return;
        }
        let w = self.width(dst);
        let n = self.n;
        self.make_varying(dst);
        let src_slot = self.take(src);
        if let (Some(Slot::Num { data, .. }), Slot::Num { data: s, varying }) = (self.slots.get_mut(dst as usize), &src_slot) {
            let ss = if *varying { w } else { 0 };
            for i in 0..n {
                if mask[i] {
                    for k in 0..w {
                        if let (Some(d), Some(&x)) = (data.get_mut(i * w + k), s.get(i * ss + k)) {
                            *d = x;
                        }
                    }
                }
            }
        }
        self.put(src, src_slot);
    }

    fn make_varying(&mut self, reg: Reg) {
        let w = self.width(reg);
        let n = self.n;
        if let Some(Slot::Num { data, varying }) = self.slots.get_mut(reg as usize)
            && !*varying
        {
            let value: smallvec::SmallVec<[f32; 16]> = data.iter().copied().take(w).collect();
            data.clear();
            for _ in 0..n {
                data.extend_from_slice(&value);
            }
            data.resize(w * n, 0.0);
            *varying = true;
        }
    }

    fn elem_width(&self, program_reg_width: usize, reg: Reg) -> (usize, usize) {
        // (element width, element count) of an array register.
        let total = self.width(reg);
        let ew = program_reg_width.max(1);
        (ew, total / ew)
    }

    fn load_elem(&mut self, dst: Reg, src: Reg, index: Reg) {
        let ew = self.width(dst);
        let (_, count) = self.elem_width(ew, src);
        if let Some(Slot::Str(s)) = self.slots.get(src as usize) {
            let (ix, _) = self.num(index);
            let i = ix.first().map_or(0, |&x| clamp_index(x, count));
            let v = s.get(i).cloned().unwrap_or_else(|| Arc::from(""));
            self.put(dst, Slot::Str(vec![v]));
            return;
        }
        let varying = self.varying(src) || self.varying(index);
        let mut out = self.out(dst, varying);
        let (a, sa) = self.num(src);
        let (ix, si) = self.num(index);
        let m = if varying { self.n } else { 1 };
        for i in 0..m {
            let e = ix.get(i * si.min(1)).map_or(0, |&x| clamp_index(x, count));
            for k in 0..ew {
                out[i * ew + k] = a.get(i * sa + e * ew + k).copied().unwrap_or(0.0);
            }
        }
        self.put(dst, Slot::Num { data: out, varying });
    }

    fn store_elem(&mut self, dst: Reg, index: Reg, src: Reg, mask: &[bool]) {
        let ew = self.width(src);
        let (_, count) = self.elem_width(ew, dst);
        if let Some(Slot::Str(s)) = self.slots.get(src as usize) {
            let v = s.first().cloned().unwrap_or_else(|| Arc::from(""));
            let (ix, _) = self.num(index);
            let i = ix.first().map_or(0, |&x| clamp_index(x, count));
            if let Some(Slot::Str(d)) = self.slots.get_mut(dst as usize)
                && let Some(e) = d.get_mut(i)
            {
                *e = v;
            }
            return;
        }
        let all = mask.iter().all(|&m| m);
        let uniform_write = all && !self.varying(src) && !self.varying(index) && !self.varying(dst);
        if !uniform_write {
            self.make_varying(dst);
        }
        let w = self.width(dst);
        let n = if uniform_write { 1 } else { self.n };
        let src_slot = self.take(src);
        let index_slot = self.take(index);
        if let (Some(Slot::Num { data, .. }), Slot::Num { data: s, varying: sv }, Slot::Num { data: ix, varying: iv }) = (self.slots.get_mut(dst as usize), &src_slot, &index_slot)
        {
            for i in 0..n {
                if uniform_write || mask[i] {
                    let e = ix.get(if *iv { i } else { 0 }).map_or(0, |&x| clamp_index(x, count));
                    for k in 0..ew {
                        if let (Some(d), Some(&x)) = (data.get_mut(i * w + e * ew + k), s.get(if *sv { i * ew } else { 0 } + k)) {
                            *d = x;
                        }
                    }
                }
            }
        }
        self.put(src, src_slot);
        self.put(index, index_slot);
    }

    fn binary(&mut self, op: BinaryOp, dst: Reg, a: Reg, b: Reg) {
        if let (Some(Slot::Str(x)), Some(Slot::Str(y))) = (self.slots.get(a as usize), self.slots.get(b as usize)) {
            let eq = x.first() == y.first();
            let v = match op {
                BinaryOp::Eq => eq,
                _ => !eq,
            };
            let mut out = self.out(dst, false);
            out[0] = f32::from(u8::from(v));
            self.put(dst, Slot::Num { data: out, varying: false });
            return;
        }
        let varying = self.varying(a) || self.varying(b);
        let mut out = self.out(dst, varying);
        let (wa, wb, w) = (self.width(a), self.width(b), self.width(dst));
        let m = if varying { self.n } else { 1 };
        let (x, sx) = self.num(a);
        let (y, sy) = self.num(b);
        match op {
            BinaryOp::Add => zip(x, sx, wa, y, sy, wb, &mut out, w, m, |p, q| p + q),
            BinaryOp::Sub => zip(x, sx, wa, y, sy, wb, &mut out, w, m, |p, q| p - q),
            BinaryOp::Mul => zip(x, sx, wa, y, sy, wb, &mut out, w, m, |p, q| p * q),
            BinaryOp::Div => zip(x, sx, wa, y, sy, wb, &mut out, w, m, |p, q| p / q),
            BinaryOp::Lt => zip(x, sx, wa, y, sy, wb, &mut out, w, m, |p, q| f32::from(u8::from(p < q))),
            BinaryOp::Le => zip(x, sx, wa, y, sy, wb, &mut out, w, m, |p, q| f32::from(u8::from(p <= q))),
            BinaryOp::Gt => zip(x, sx, wa, y, sy, wb, &mut out, w, m, |p, q| f32::from(u8::from(p > q))),
            BinaryOp::Ge => zip(x, sx, wa, y, sy, wb, &mut out, w, m, |p, q| f32::from(u8::from(p >= q))),
            BinaryOp::And => zip(x, sx, wa, y, sy, wb, &mut out, w, m, |p, q| f32::from(u8::from(p != 0.0 && q != 0.0))),
            BinaryOp::Or => zip(x, sx, wa, y, sy, wb, &mut out, w, m, |p, q| f32::from(u8::from(p != 0.0 || q != 0.0))),
            BinaryOp::Eq | BinaryOp::Ne => {
                let wide = wa.max(wb);
                let (ka, kb) = (usize::from(wa > 1), usize::from(wb > 1));
                for i in 0..m {
                    let eq = (0..wide).all(|k| x.get(i * sx + k * ka) == y.get(i * sy + k * kb));
                    out[i] = f32::from(u8::from(eq == (op == BinaryOp::Eq)));
                }
            }
            BinaryOp::Dot => {
                for i in 0..m {
                    let p = v3(x, i * sx);
                    let q = v3(y, i * sy);
                    out[i] = p.dot(q);
                }
            }
            BinaryOp::Cross => {
                for i in 0..m {
                    let c = v3(x, i * sx).cross(v3(y, i * sy));
                    out[3 * i..3 * i + 3].copy_from_slice(&c.to_array());
                }
            }
            BinaryOp::MatMul | BinaryOp::MatDiv => {
                for i in 0..m {
                    let p = m4(x, i * sx);
                    let q = m4(y, i * sy);
                    // RSL matrices are row-vector style (p * M): M1 * M2 applies M1 first,
                    // which is glam's M2 * M1 on column vectors.
                    let r = if op == BinaryOp::MatMul { q * p } else { q.inverse() * p };
                    put_m4(&mut out[16 * i..16 * i + 16], r);
                }
            }
        }
        self.put(dst, Slot::Num { data: out, varying });
    }

    fn space_cast(&mut self, kind: SpaceCast, dst: Reg, space: Reg, src: Reg, env: &mut Env) {
        let name = self.string(space);
        let varying = self.varying(src);
        let mut out = self.out(dst, varying);
        let (a, sa) = self.num(src);
        let m = if varying { self.n } else { 1 };
        if kind == SpaceCast::Color {
            let cs = super::color::ColorSpace::parse(&name);
            if cs.is_none() {
                env.warnings.push(format!("unknown colour space \"{name}\": taken as rgb"));
            }
            for i in 0..m {
                let c = [a[i * sa], a[i * sa + 1], a[i * sa + 2]];
                let rgb = cs.map_or(c, |cs| cs.to_rgb(c));
                out[3 * i..3 * i + 3].copy_from_slice(&rgb);
            }
            self.put(dst, Slot::Num { data: out, varying });
            return;
        }
        let matrix = env.spaces.to_camera(&name).unwrap_or_else(|| {
            env.warnings.push(format!("unknown coordinate system \"{name}\": taken as current"));
            Mat4::IDENTITY
        });
        match kind {
            SpaceCast::Matrix => {
                for i in 0..m {
                    let r = matrix * m4(a, i * sa);
                    put_m4(&mut out[16 * i..16 * i + 16], r);
                }
            }
            _ => {
                let normal_matrix = matrix.inverse().transpose();
                for i in 0..m {
                    let p = v3(a, i * sa);
                    let r = match kind {
                        SpaceCast::Point => matrix.project_point3(p),
                        SpaceCast::Vector => matrix.transform_vector3(p),
                        _ => normal_matrix.transform_vector3(p),
                    };
                    out[3 * i..3 * i + 3].copy_from_slice(&r.to_array());
                }
            }
        }
        self.put(dst, Slot::Num { data: out, varying });
    }

    #[allow(clippy::too_many_arguments)]
    fn run_loop(&mut self, cond_code: &[Inst], cond: Option<Reg>, body: &[Inst], step: &[Inst], mask: &mut Vec<bool>, program: &Program, env: &mut Env) -> Result<(), ExecError> {
        let broken = self.empty_mask();
        let continued = self.empty_mask();
        self.frames.push(CtlFrame { kind: FrameKind::Loop, broken, continued });
        let mut done = self.empty_mask();
        let result = (|| {
            loop {
                self.block(cond_code, mask, program, env)?;
                if let Some(c) = cond {
                    let (cv, sc) = self.num(c);
                    for i in 0..self.n {
                        if mask[i] && cv.get(i * sc.min(1)).is_none_or(|&v| v == 0.0) {
                            mask[i] = false;
                            done[i] = true;
                        }
                    }
                }
                if !mask.iter().any(|&m| m) {
                    return Ok(());
                }
                self.passes += 1;
                if self.passes > MAX_LOOP_PASSES {
                    return Err(ExecError::Runaway(program.name.clone()));
                }
                self.block(body, mask, program, env)?;
                if let Some(f) = self.frames.last_mut() {
                    for (m, c) in mask.iter_mut().zip(f.continued.iter_mut()) {
                        *m |= *c;
                        *c = false;
                    }
                }
                self.block(step, mask, program, env)?;
            }
        })();
        if let Some(f) = self.frames.pop() {
            for i in 0..self.n {
                mask[i] = done[i] || f.broken[i];
            }
            self.pool.push(f.broken);
            self.pool.push(f.continued);
        }
        self.pool.push(done);
        result
    }

    /// Evaluates the lights once per grid, at the first lighting call. As in Aqsis, the lights
    /// see (as `Ns`) that call's normal argument (`diffuse(Nf)`, `illuminance(P, Nf, …)`), or
    /// the surface's `N` when it has none (`ambient()`).
    fn ensure_lights(&mut self, pos: Reg, normal: Option<Reg>, program: &Program, env: &mut Env) {
        if self.lights.ready {
            return;
        }
        let n = self.n;
        let (mut p, mut nn) = std::mem::take(&mut self.light_points);
        p.clear();
        p.resize(n, Vec3::ZERO);
        self.get_vec3(pos, &mut p);
        nn.clear();
        nn.resize(n, Vec3::Z);
        if let Some(r) = normal.or_else(|| program.global(Global::N)) {
            self.get_vec3(r, &mut nn);
        }
        if let Some(lights) = env.lights.as_deref_mut() {
            let mut caller = std::mem::take(&mut self.caller_params);
            caller.clear();
            if env.lights_read_surface {
                self.export_params(program, &mut caller);
            }
            lights.evaluate(&p, &nn, &caller, &mut self.lights);
            self.caller_params = caller;
        } else {
            self.lights.lights.clear();
        }
        self.lights.ready = true;
        self.light_points = (p, nn);
    }

    #[allow(clippy::too_many_arguments)]
    fn illuminance(
        &mut self,
        category: Option<Reg>,
        pos: Reg,
        cone: Option<(Reg, Reg)>,
        body: &[Inst],
        l: Reg,
        cl: Reg,
        mask: &mut [bool],
        program: &Program,
        env: &mut Env,
    ) -> Result<(), ExecError> {
        self.ensure_lights(pos, cone.map(|(axis, _)| axis), program, env);
        let category = category.map(|c| self.string(c));
        let mut entry = self.empty_mask();
        entry.copy_from_slice(mask);
        let mut gone = self.empty_mask();
        let mut stopped = self.empty_mask();
        let mut lights = std::mem::take(&mut self.lights.lights);
        let mut result = Ok(());
        let n = self.n;
        for light in &mut lights {
            if light.ambient || category.as_deref().is_some_and(|c| !category_matches(c, &light.category)) {
                continue;
            }
            let mut lm = self.empty_mask();
            {
                let (axis, sa) = cone.map_or((&[][..], 0), |(a, _)| self.num(a));
                let (angle, sg) = cone.map_or((&[][..], 0), |(_, g)| self.num(g));
                for i in 0..n {
                    if !entry[i] || gone[i] || stopped[i] || !light.reach.get(i).copied().unwrap_or(false) {
                        continue;
                    }
                    let lv = light.l.get(i).copied().unwrap_or(Vec3::ZERO);
                    let ok = if cone.is_some() {
                        let ax = v3(axis, i * sa);
                        let ang = angle.get(i * sg.min(1)).copied().unwrap_or(std::f32::consts::FRAC_PI_2);
                        if ang >= std::f32::consts::PI {
                            true
                        } else {
                            let denom = lv.length() * ax.length();
                            denom > 0.0 && lv.dot(ax) >= ang.cos() * denom
                        }
                    } else {
                        true
                    };
                    lm[i] = ok;
                }
            }
            if !lm.iter().any(|&m| m) {
                self.pool.push(lm);
                continue;
            }
            self.set_vec3(l, &light.l);
            self.set_vec3(cl, &light.cl);
            let mut before = self.empty_mask();
            before.copy_from_slice(&lm);
            let broken = self.empty_mask();
            let continued = self.empty_mask();
            self.frames.push(CtlFrame { kind: FrameKind::Loop, broken, continued });
            // `lightsource()` in the body reads this light's parameters.
            std::mem::swap(&mut self.light_params, &mut light.params);
            result = self.block(body, &mut lm, program, env);
            std::mem::swap(&mut self.light_params, &mut light.params);
            if let Some(f) = self.frames.pop() {
                for i in 0..n {
                    // Points that left by `return` (or an outer break) stop for all lights and
                    // after the statement; a `break` ends the loop over lights for the point,
                    // which goes on after the statement.
                    if before[i] && !lm[i] && !f.continued[i] && !f.broken[i] {
                        gone[i] = true;
                    }
                    if f.broken[i] {
                        stopped[i] = true;
                    }
                }
                self.pool.push(f.broken);
                self.pool.push(f.continued);
            }
            self.pool.push(lm);
            self.pool.push(before);
            if result.is_err() {
                break;
            }
        }
        self.lights.lights = lights;
        for i in 0..n {
            mask[i] = entry[i] && !gone[i];
        }
        self.pool.push(gone);
        self.pool.push(stopped);
        self.pool.push(entry);
        result
    }

    fn illuminate(&mut self, pos: Option<Reg>, cone: Option<(Reg, Reg)>, body: &[Inst], mask: &mut [bool], program: &Program, env: &mut Env) -> Result<(), ExecError> {
        let n = self.n;
        let (Some(lreg), Some(psreg)) = (program.global(Global::L), program.global(Global::Ps)) else { return Ok(()) };
        // Scratch kept in the machine: a light runs once per grid and light.
        let (mut ps, mut lv) = std::mem::take(&mut self.light_points);
        ps.clear();
        ps.resize(n, Vec3::ZERO);
        self.get_vec3(psreg, &mut ps);
        lv.clear();
        lv.resize(n, Vec3::ZERO);
        let mut lm = self.empty_mask();
        lm.copy_from_slice(mask);
        {
            let (pd, sp) = pos.map_or((&[][..], 0), |p| self.num(p));
            let (axis, sa) = cone.map_or((&[][..], 0), |(a, _)| self.num(a));
            let (angle, sg) = cone.map_or((&[][..], 0), |(_, g)| self.num(g));
            for i in 0..n {
                let l = match pos {
                    Some(_) => ps[i] - v3(pd, i * sp),
                    None => {
                        if cone.is_some() {
                            v3(axis, i * sa)
                        } else {
                            ps[i]
                        }
                    }
                };
                lv[i] = l;
                if pos.is_some()
                    && let Some(_) = cone
                {
                    let ax = v3(axis, i * sa);
                    let ang = angle.get(i * sg.min(1)).copied().unwrap_or(std::f32::consts::PI);
                    if ang < std::f32::consts::PI {
                        let denom = l.length() * ax.length();
                        lm[i] = lm[i] && denom > 0.0 && l.dot(ax) >= ang.cos() * denom;
                    }
                }
            }
        }
        // Set L at the points the statement covers, keep it elsewhere.
        let mut current = std::mem::take(&mut ps);
        self.get_vec3(lreg, &mut current);
        for i in 0..n {
            if mask[i] {
                current[i] = lv[i];
            }
        }
        self.set_vec3(lreg, &current);
        self.light_points = (current, lv);
        for i in 0..n {
            if lm[i] {
                self.reached[i] = true;
            }
        }
        let broken = self.empty_mask();
        let continued = self.empty_mask();
        self.frames.push(CtlFrame { kind: FrameKind::Loop, broken, continued });
        let r = self.block(body, &mut lm, program, env);
        if let Some(f) = self.frames.pop() {
            self.pool.push(f.broken);
            self.pool.push(f.continued);
        }
        self.pool.push(lm);
        r
    }

    fn rand(&mut self) -> f32 {
        splitmix(&mut self.rng_state)
    }

    /// Seeds `random()` (the render layer uses the grid's key, so results do not depend on
    /// which thread or worker shades the grid).
    pub fn seed(&mut self, seed: u64) {
        self.rng_state = seed;
        self.rng_pieces.clear();
    }

    /// Seeds `random()` per piece of a joined grid: piece `k` is points
    /// `k * points..(k + 1) * points` and draws from `seeds[k]`'s stream.
    pub fn seed_pieces(&mut self, seeds: impl Iterator<Item = u64>, points: usize) {
        self.rng_pieces.clear();
        self.rng_pieces.extend(seeds);
        self.rng_piece_points = points;
        // A run over another number of points draws one stream: from the first piece's seed,
        // never from whatever the machine shaded before.
        self.rng_state = self.rng_pieces.first().copied().unwrap_or(0);
    }

    /// `random()` values for `n` points of `w` values each into `out`: one stream over the
    /// grid, or one per piece of a joined grid (whose points are consecutive).
    pub(super) fn fill_random(&mut self, n: usize, w: usize, out: &mut [f32]) {
        let pts = self.rng_piece_points;
        if self.rng_pieces.is_empty() || pts == 0 || self.rng_pieces.len() * pts != n {
            out.iter_mut().take(n * w).for_each(|o| *o = self.rand());
            return;
        }
        for (state, values) in self.rng_pieces.iter_mut().zip(out.chunks_mut(pts * w)) {
            values.iter_mut().for_each(|o| *o = splitmix(state));
        }
    }

    #[allow(clippy::too_many_arguments)]
    fn call(&mut self, func: Builtin, dst: Option<Reg>, args: &[Reg], outs: &[Reg], mask: &[bool], program: &Program, env: &mut Env) {
        super::stdlib::call(self, func, dst, args, outs, mask, program, env);
    }
}

/// A light's category list (comma-separated) against an illuminance category: `"name"` asks
/// for lights in that category, `"-name"` for lights not in it.
pub fn category_matches(wanted: &str, light: &str) -> bool {
    let mut cats = light.split(',').map(str::trim).filter(|c| !c.is_empty());
    match wanted.strip_prefix('-') {
        Some(w) => !cats.any(|c| c == w),
        None if wanted.is_empty() => true,
        None => cats.any(|c| c == wanted),
    }
}

fn clamp_index(x: f32, count: usize) -> usize {
    if x.is_nan() || x < 0.0 {
        return 0;
    }
    (x as usize).min(count.saturating_sub(1))
}

fn set_uniform(slot: &mut Slot, values: &[f32]) {
    match slot {
        Slot::Num { data, varying } => {
            data.clear();
            data.extend_from_slice(values);
            *varying = false;
        }
        Slot::Str(_) => *slot = Slot::Num { data: values.to_vec(), varying: false },
    }
}

/// True for instructions that may change the mask of active points.
fn is_control(inst: &Inst) -> bool {
    matches!(
        inst,
        Inst::If { .. }
            | Inst::Loop { .. }
            | Inst::Break(_)
            | Inst::Continue(_)
            | Inst::Function { .. }
            | Inst::Return
            | Inst::Illuminance { .. }
            | Inst::Illuminate { .. }
            | Inst::Solar { .. }
    )
}

/// Componentwise `f` over `m` points: operands of width 1 broadcast over the result's width.
/// The common shapes (both operands per point and as wide as the result, or one of them a
/// uniform scalar) run as plain slice loops the compiler vectorises.
#[allow(clippy::too_many_arguments)]
#[inline]
fn zip(x: &[f32], sx: usize, wa: usize, y: &[f32], sy: usize, wb: usize, out: &mut [f32], w: usize, m: usize, f: impl Fn(f32, f32) -> f32) {
    let len = (m * w).min(out.len());
    let out = &mut out[..len];
    let whole = |v: &[f32], stride: usize, width: usize| stride == width && width == w && v.len() >= len;
    if whole(x, sx, wa) && whole(y, sy, wb) {
        for ((o, &p), &q) in out.iter_mut().zip(x).zip(y) {
            *o = f(p, q);
        }
        return;
    }
    if whole(x, sx, wa) && sy == 0 && wb == 1 {
        let Some(&q) = y.first() else { return };
        for (o, &p) in out.iter_mut().zip(x) {
            *o = f(p, q);
        }
        return;
    }
    if sx == 0 && wa == 1 && whole(y, sy, wb) {
        let Some(&p) = x.first() else { return };
        for (o, &q) in out.iter_mut().zip(y) {
            *o = f(p, q);
        }
        return;
    }
    let (ka, kb) = (usize::from(wa > 1), usize::from(wb > 1));
    if w == 1 {
        for i in 0..m {
            if let (Some(&p), Some(&q), Some(o)) = (x.get(i * sx), y.get(i * sy), out.get_mut(i)) {
                *o = f(p, q);
            }
        }
        return;
    }
    for i in 0..m {
        for k in 0..w {
            if let (Some(&p), Some(&q), Some(o)) = (x.get(i * sx + k * ka), y.get(i * sy + k * kb), out.get_mut(i * w + k)) {
                *o = f(p, q);
            }
        }
    }
}

/// The triple at `offset` (zero when out of range).
#[inline]
pub(super) fn v3(data: &[f32], offset: usize) -> Vec3 {
    match data.get(offset..offset + 3) {
        Some(s) => Vec3::new(s[0], s[1], s[2]),
        None => Vec3::ZERO,
    }
}

/// The RSL matrix (16 floats, row-major as written) at `offset`, as a glam matrix acting on
/// column vectors: RSL's `p * M` is glam's `M' * p`, so the rows become columns.
#[inline]
pub(super) fn m4(data: &[f32], offset: usize) -> Mat4 {
    match data.get(offset..offset + 16) {
        Some(s) => {
            let mut a = [0.0; 16];
            a.copy_from_slice(s);
            // Row-major RSL (translation in the last row) read column-major is the transpose,
            // which is what column-vector glam wants.
            Mat4::from_cols_array(&a)
        }
        None => Mat4::IDENTITY,
    }
}

/// Writes a glam matrix as an RSL matrix.
#[inline]
pub(super) fn put_m4(out: &mut [f32], m: Mat4) {
    out.copy_from_slice(&m.to_cols_array());
}

/// Access for the standard library.
impl Machine {
    pub(super) fn n(&self) -> usize {
        self.n
    }
    pub(super) fn arg(&self, reg: Reg) -> (&[f32], usize) {
        self.num(reg)
    }
    pub(super) fn is_varying(&self, reg: Reg) -> bool {
        self.varying(reg)
    }
    pub(super) fn reg_width(&self, reg: Reg) -> usize {
        self.width(reg)
    }
    pub(super) fn arg_str(&self, reg: Reg) -> Arc<str> {
        self.string(reg)
    }
    pub(super) fn is_str(&self, reg: Reg) -> bool {
        matches!(self.slots.get(reg as usize), Some(Slot::Str(_)))
    }
    pub(super) fn out_buf(&mut self, dst: Reg, varying: bool) -> Vec<f32> {
        self.out(dst, varying)
    }
    pub(super) fn put_num(&mut self, dst: Reg, data: Vec<f32>, varying: bool) {
        self.put(dst, Slot::Num { data, varying });
    }
    pub(super) fn copy_reg(&mut self, dst: Reg, src: Reg) {
        if let Some(slot) = self.slots.get(src as usize).cloned() {
            self.put(dst, slot);
        }
    }
    pub(super) fn put_str(&mut self, dst: Reg, s: String) {
        self.put(dst, Slot::Str(vec![Arc::from(s.as_str())]));
    }
    pub(super) fn light_cache(&mut self, pos: Reg, normal: Option<Reg>, program: &Program, env: &mut Env) -> &LightCache {
        self.ensure_lights(pos, normal, program, env);
        &self.lights
    }
    /// The current light's parameter `name` (inside `illuminance`), as numbers per point
    /// (uniform when `false`) or a string.
    pub(super) fn light_param(&self, name: &str) -> Option<PassedValue> {
        self.light_params.get(name).map(passed_value)
    }
}

/// A passed parameter, copied out for the standard library.
pub enum PassedValue {
    /// Floats, per point when varying.
    Num(Vec<f32>, bool),
    /// The first string.
    Str(String),
}

fn passed_value(slot: &Slot) -> PassedValue {
    match slot {
        Slot::Num { data, varying } => PassedValue::Num(data.clone(), *varying),
        Slot::Str(s) => PassedValue::Str(s.first().map(|s| s.to_string()).unwrap_or_default()),
    }
}

impl ParamValues {
    /// Parameter `name`, copied out for the standard library.
    pub(super) fn value(&self, name: &str) -> Option<PassedValue> {
        self.get(name).map(passed_value)
    }
}

impl Machine {
    /// Copies the values every parameter of `program` holds now into `out` (message passing:
    /// another shader of the primitive may read them).
    pub fn export_params(&self, program: &Program, out: &mut ParamValues) {
        out.entries.clear();
        for p in &program.params {
            if let Some(slot) = self.slots.get(p.reg as usize) {
                out.entries.push((Arc::from(p.name.as_str()), slot.clone()));
            }
        }
    }
}

impl Machine {
    /// Every string in a string register (one per array element; `None` for numbers).
    pub fn get_strings(&self, reg: Reg) -> Option<Vec<&str>> {
        match self.slots.get(reg as usize)? {
            Slot::Str(s) => Some(s.iter().map(|s| &**s).collect()),
            Slot::Num { .. } => None,
        }
    }
}

/// splitmix64's next value as a float in [0, 1): the same sequence on every machine.
fn splitmix(state: &mut u64) -> f32 {
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    ((z >> 40) as f32) / ((1u64 << 24) as f32)
}
