//! Shading a diced grid with compiled shaders: the bridge between [`Grid`] and the
//! [`Machine`]. Displacement first (it moves `P` and sets `N`), then the surface (with its
//! lights, built-in or compiled, evaluated once per grid), then the atmosphere.
//!
//! Only the globals a program uses are filled ([`Program::globals`]): a shader that never
//! reads `dPdu` or `s` costs nothing for them.

use super::exec::{Env, ExecOptions, LightCache, LightSample, LightSource, Lookups, Machine, ParamValues, Passed, Spaces, Topology};
use super::instance::ShaderRef;
use super::ir::{Const, Global, MessageReads, Program};
use super::layers::{LayeredShader, Port};
use crate::grid::Grid;
use crate::shade::{Light, SurfaceShader};
use crate::shadow::ShadowMap;
use glam::Vec3;
use std::sync::Arc;

/// Per-thread state: machines reused from grid to grid.
#[derive(Debug, Default)]
pub struct ShadingScratch {
    surface: Machine,
    light: Machine,
    lights: LightCache,
    warnings: Vec<String>,
    buf: Vec<Vec3>,
    /// The grid's displacement parameters after it ran, when a shader reads them.
    displaced: ParamValues,
    /// The grid's surface parameters after it ran, when the atmosphere reads them.
    surfaced: ParamValues,
}

impl ShadingScratch {
    /// Forgets what the previous grid's shaders passed on: call before shading a grid.
    pub fn begin_grid(&mut self) {
        self.displaced.clear();
        self.surfaced.clear();
    }
}

/// What shading needs from the frame.
pub struct FrameShading<'a> {
    /// The frame's compiled programs.
    pub programs: &'a [Arc<Program>],
    /// The coordinate systems ("object" and "shader" are set per primitive and shader).
    pub spaces: Spaces<'a>,
    /// Options.
    pub options: ExecOptions,
    /// File lookups.
    pub lookups: &'a dyn Lookups,
    /// The frame's shadow maps (for built-in shadowed lights).
    pub maps: &'a [ShadowMap],
    /// Answers `attribute()` and `option()`.
    pub messages: &'a super::exec::MessageFn<'a>,
    /// Which shaders' parameters the frame's programs read by message passing (those shaders
    /// export their values; the others pay nothing).
    pub reads: MessageReads,
    /// The frame's output variables, copied from the surface after it ran (none: nothing is).
    pub aovs: &'a crate::aov::FrameAovs,
}

impl FrameShading<'_> {
    /// The coordinate systems for a shader: "object" is the primitive's (camera space for
    /// lights and volumes), "shader" the instance's.
    fn spaces_for(&self, object: Option<glam::Mat4>, shader: &ShaderRef) -> Spaces<'_> {
        let mut spaces = self.spaces.clone();
        if let Some(object) = object {
            spaces.object = object;
        }
        spaces.shader = shader.shader_space();
        spaces
    }

    /// A run's environment without lights or passed values.
    fn env<'a>(&'a self, spaces: Spaces<'a>, topology: Topology, warnings: &'a mut Vec<String>, flip_normals: bool) -> Env<'a> {
        Env {
            spaces,
            lookups: self.lookups,
            lights: None,
            options: self.options,
            topology,
            warnings,
            messages: self.messages,
            flip_normals,
            passed: Passed::default(),
            lights_read_surface: self.reads.surface,
        }
    }
}

/// What shading needs from the primitive being shaded.
#[derive(Clone, Copy, Debug)]
pub struct PrimContext {
    /// "object" space to camera space.
    pub object_to_camera: glam::Mat4,
    /// Its normals are flipped (Orientation against the transform's handedness).
    pub flip_normals: bool,
}

/// The surface of a primitive: built in, compiled, or layers of compiled shaders.
#[derive(Clone, Copy, Debug)]
pub enum Surface<'a> {
    /// A standard shader in Rust.
    Builtin(&'a SurfaceShader),
    /// A compiled one.
    Program(&'a ShaderRef),
    /// Compiled layers run in turn ([`LayeredShader`]).
    Layered(&'a LayeredShader),
}

/// Reports `message` about `shader` once per process and `topic` (later messages on the
/// same topic, say with other amounts, are not shown).
pub fn warn_once(shader: &str, topic: &str, message: String) {
    use std::collections::HashSet;
    use std::sync::{Mutex, OnceLock};
    static SEEN: OnceLock<Mutex<HashSet<String>>> = OnceLock::new();
    let fresh = SEEN.get_or_init(Default::default).lock().map(|mut s| s.insert(format!("{shader}/{topic}"))).unwrap_or(false);
    if fresh {
        tracing::warn!(target: "reyes::shader", "{shader}: {message} (reported once)");
    }
}

/// Reports a shader's warning once per process (per shader and message).
fn report(shader: &str, warnings: &mut Vec<String>) {
    use std::collections::HashSet;
    use std::sync::{Mutex, OnceLock};
    static SEEN: OnceLock<Mutex<HashSet<String>>> = OnceLock::new();
    if warnings.is_empty() {
        return;
    }
    let seen = SEEN.get_or_init(Default::default);
    for w in warnings.drain(..) {
        let key = format!("{shader}: {w}");
        let fresh = seen.lock().map(|mut s| s.insert(key.clone())).unwrap_or(false);
        if fresh {
            tracing::warn!(target: "reyes::shader", "{key}");
        }
    }
}

fn topology(grid: &Grid) -> Topology {
    Topology { row: grid.row(), rows: grid.nv + 1, block_rows: grid.block_rows }
}

/// The grid's parameter steps (u and v are linear along rows and columns).
fn steps(grid: &Grid) -> (f32, f32) {
    let row = grid.row();
    let du = if grid.nu > 0 && grid.u.len() > 1 { (grid.u[1] - grid.u[0]).abs() } else { 0.0 };
    let dv = if grid.nv > 0 && grid.v.len() > row { (grid.v[row] - grid.v[0]).abs() } else { 0.0 };
    (du, dv)
}

/// Loads the program's globals from the grid.
fn bind_globals(m: &mut Machine, program: &Program, grid: &Grid, orthographic: bool, buf: &mut Vec<Vec3>) {
    let n = grid.len();
    let (du, dv) = steps(grid);
    for &(g, reg) in &program.globals {
        match g {
            Global::P | Global::Ps => m.set_vec3(reg, &grid.p[..n]),
            Global::N => m.set_vec3(reg, &grid.n[..n]),
            Global::Ng => m.set_vec3(reg, &grid.ng[..n]),
            Global::dPdu => m.set_vec3(reg, &grid.dpdu[..n]),
            Global::dPdv => m.set_vec3(reg, &grid.dpdv[..n]),
            Global::Cs => m.set_vec3(reg, &grid.cs[..n]),
            Global::Os | Global::Oi => m.set_vec3(reg, &grid.os[..n]),
            Global::Ci => m.set_vec3(reg, &grid.cs[..n]),
            Global::I => {
                buf.clear();
                buf.extend(grid.p[..n].iter().map(|&p| if orthographic { Vec3::new(0.0, 0.0, p.z) } else { p }));
                m.set_vec3(reg, buf);
            }
            Global::s => m.set(reg, &grid.s[..n]),
            Global::t => m.set(reg, &grid.t[..n]),
            Global::u => m.set(reg, &grid.u[..n]),
            Global::v => m.set(reg, &grid.v[..n]),
            Global::du => m.set(reg, &[du]),
            Global::dv => m.set(reg, &[dv]),
            Global::alpha => m.set(reg, &[1.0]),
            Global::ncomps => m.set(reg, &[3.0]),
            Global::E | Global::L | Global::Cl | Global::Ol | Global::dPdtime => m.set(reg, &[0.0, 0.0, 0.0]),
            Global::time | Global::dtime => m.set(reg, &[0.0]),
        }
    }
}

/// Runs the parameters' defaults, then the instance's values, then primitive variables of the
/// same name and width (per point).
fn bind_params(m: &mut Machine, program: &Program, shader: &ShaderRef, grid: Option<&Grid>, env: &mut Env) -> bool {
    if let Err(e) = m.run_init(program, env) {
        env.warnings.push(e.to_string());
        return false;
    }
    for (index, value) in &shader.overrides {
        let Some(p) = program.params.get(*index as usize) else { continue };
        match value {
            Const::Floats(v) => m.set(p.reg, v),
            Const::Strs(s) => m.set_strings(p.reg, s),
        }
    }
    if let Some(grid) = grid {
        let n = grid.len();
        for var in &grid.vars {
            if let Some(p) = program.param(&var.name)
                && p.ty.width() * p.array.map_or(1, |a| a as usize) == var.width
                && var.values.len() >= n * var.width
            {
                m.set(p.reg, &var.values[..n * var.width]);
            }
        }
    }
    true
}

/// Runs a displacement shader over the grid: moves `grid.p`, sets `grid.n`. Returns the
/// largest distance a point moved (to check against the displacement bound).
pub fn displace(grid: &mut Grid, shader: &ShaderRef, frame: &FrameShading, prim: &PrimContext, scratch: &mut ShadingScratch) -> f32 {
    displace_with(grid, shader, frame, prim, scratch, |_| {})
}

/// [`displace`], with `bound` called on the machine after the parameters are bound (a layer's
/// connected inputs).
fn displace_with(grid: &mut Grid, shader: &ShaderRef, frame: &FrameShading, prim: &PrimContext, scratch: &mut ShadingScratch, bound: impl FnOnce(&mut Machine)) -> f32 {
    let (object, flip_normals, orthographic) = (prim.object_to_camera, prim.flip_normals, frame.options.orthographic);
    let Some(program) = frame.programs.get(shader.program as usize) else { return 0.0 };
    let n = grid.len();
    let ShadingScratch { surface: m, warnings, buf, displaced, .. } = scratch;
    let mut env = frame.env(frame.spaces_for(Some(object), shader), topology(grid), warnings, flip_normals);
    m.prepare(program, n);
    seed(m, grid);
    bind_globals(m, program, grid, orthographic, buf);
    let mut moved = 0.0f32;
    if bind_params(m, program, shader, Some(grid), &mut env) {
        bound(m);
        if let Err(e) = m.run(program, &mut env) {
            env.warnings.push(e.to_string());
        }
        if let Some(r) = program.global(Global::P) {
            buf.clear();
            buf.resize(n, Vec3::ZERO);
            m.get_vec3(r, buf);
            for (p, q) in grid.p[..n].iter_mut().zip(buf.iter()) {
                if q.is_finite() {
                    moved = moved.max(p.distance(*q));
                    *p = *q;
                }
            }
        }
        if let Some(r) = program.global(Global::N) {
            m.get_vec3(r, &mut grid.n[..n]);
        }
        if frame.reads.displacement {
            m.export_params(program, displaced);
        }
    }
    report(&program.name, env.warnings);
    moved
}

/// Lights of one grid: built-in ones in Rust, compiled ones on their own machine.
struct GridLights<'a, 'b> {
    lights: &'a [&'a Light],
    frame: &'a FrameShading<'b>,
    machine: &'a mut Machine,
    warnings: &'a mut Vec<String>,
    /// Points per piece of the grid (a joined grid's; 0: one piece), for `random()`'s seeds.
    piece_points: usize,
}

impl LightSource for GridLights<'_, '_> {
    fn evaluate(&mut self, p: &[Vec3], n: &[Vec3], surface: &ParamValues, cache: &mut LightCache) {
        cache.lights.resize_with(self.lights.len(), LightSample::default);
        for (k, (light, out)) in self.lights.iter().zip(cache.lights.iter_mut()).enumerate() {
            out.params.clear();
            match &light.program {
                None => crate::shade::builtin_light_sample(light, self.frame.maps, p, out),
                Some(shader) => {
                    // A light's random() draws from the shaded points, not from whatever grid
                    // the machine shaded before (which depends on the thread).
                    seed_points(self.machine, p, self.piece_points, stream_salt(k));
                    run_light(shader, self.frame, self.machine, (p, n), surface, out, self.warnings);
                }
            }
        }
    }
}

fn run_light(shader: &ShaderRef, frame: &FrameShading, m: &mut Machine, (p, n): (&[Vec3], &[Vec3]), surface: &ParamValues, out: &mut LightSample, warnings: &mut Vec<String>) {
    let count = p.len();
    out.category.clone_from(&shader.category);
    out.l.clear();
    out.cl.clear();
    out.reach.clear();
    let Some(program) = frame.programs.get(shader.program as usize) else {
        out.ambient = true;
        out.l.resize(count, Vec3::ZERO);
        out.cl.resize(count, Vec3::ZERO);
        out.reach.resize(count, false);
        return;
    };
    let mut local = Vec::new();
    let mut env = frame.env(frame.spaces_for(None, shader), Topology { row: count, rows: 1, block_rows: 0 }, &mut local, false);
    env.passed.surface = Some(surface);
    m.prepare(program, count);
    for &(g, reg) in &program.globals {
        match g {
            Global::Ps | Global::P => m.set_vec3(reg, p),
            Global::N | Global::Ng => m.set_vec3(reg, n),
            _ => {}
        }
    }
    let ok = bind_params(m, program, shader, None, &mut env) && {
        if let Err(e) = m.run(program, &mut env) {
            env.warnings.push(e.to_string());
        }
        true
    };
    out.ambient = !program.has_illuminate;
    out.l.resize(count, Vec3::ZERO);
    out.cl.resize(count, Vec3::ZERO);
    if ok {
        if let Some(r) = program.global(Global::L) {
            m.get_vec3(r, &mut out.l);
            // The light's L points from the light to the surface; illuminance wants the other way.
            out.l.iter_mut().for_each(|v| *v = -*v);
        }
        if let Some(r) = program.global(Global::Cl) {
            m.get_vec3(r, &mut out.cl);
        }
        if frame.reads.lightsource {
            m.export_params(program, &mut out.params);
        }
    }
    if program.has_illuminate {
        out.reach.extend_from_slice(m.reached());
        out.reach.resize(count, false);
    } else {
        out.reach.resize(count, ok);
    }
    warnings.append(&mut local);
    report(&program.name, warnings);
}

/// Shades the grid's surface: writes `grid.ci` and `grid.oi`.
pub fn shade_surface(grid: &mut Grid, surface: Surface, lights: &[&Light], frame: &FrameShading, prim: &PrimContext, scratch: &mut ShadingScratch) {
    let n = grid.len();
    match surface {
        Surface::Builtin(s) => {
            let ShadingScratch { light, lights: cache, warnings, buf, .. } = scratch;
            let orthographic = frame.options.orthographic;
            let mut gl = GridLights { lights, frame, machine: light, warnings, piece_points: grid.block_rows * grid.row() };
            // The standard shaders light with `Nf = faceforward(normalize(N), I)` (`diffuse(Nf)`),
            // which is what Aqsis's lights then see as `Ns`; only compiled lights read it.
            let reads_normal = lights.iter().any(|l| l.program.as_ref().is_some_and(|s| frame.programs.get(s.program as usize).is_some_and(|p| p.global(Global::N).is_some())));
            if reads_normal {
                buf.clear();
                buf.extend(grid.p[..n].iter().zip(&grid.n[..n]).map(|(&p, &normal)| {
                    let view = if orthographic { Vec3::Z } else { p };
                    let unit = normal.normalize_or_zero();
                    if unit.dot(view) > 0.0 { -unit } else { unit }
                }));
                gl.evaluate(&grid.p[..n], buf, &ParamValues::default(), cache);
            } else {
                gl.evaluate(&grid.p[..n], &grid.n[..n], &ParamValues::default(), cache);
            }
            let opts = crate::shade::ShadeOptions { specular: frame.options.specular };
            crate::shade::shade_builtin_from_lights(grid, s, &cache.lights, orthographic, &opts);
            frame.aovs.capture_from_grid(grid);
            report(s.kind.name(), warnings);
        }
        Surface::Program(shader) => {
            let Some(program) = frame.programs.get(shader.program as usize) else { return };
            run_surface(grid, shader, program, lights, frame, prim, scratch, false, |_| {});
            finish_surface(grid, program, frame, scratch);
        }
        Surface::Layered(layered) => {
            let mut pending = PendingInputs::new();
            let mut last = None;
            for (k, layer) in layered.layers.iter().enumerate() {
                let Some(program) = frame.programs.get(layer.shader.program as usize) else { continue };
                hand_globals(&pending, k, program, grid);
                run_surface(grid, &layer.shader, program, lights, frame, prim, scratch, last.is_some(), |m| hand_params(&pending, k, program, m, n));
                carry_globals(grid, &scratch.surface, program);
                collect_outputs(layered, k, &scratch.surface, program, grid, &mut pending);
                last = Some(program);
            }
            match last {
                Some(program) => finish_surface(grid, program, frame, scratch),
                None => shade_surface(grid, Surface::Builtin(&SurfaceShader::default()), lights, frame, prim, scratch),
            }
        }
    }
}

/// Runs one compiled surface over the grid into `grid.ci` and `grid.oi`. `carried`: those hold
/// a previous layer's results, which are this layer's starting `Ci` and `Oi` (and stay when it
/// does not set them). `bound` is called on the machine after the parameters are bound.
#[allow(clippy::too_many_arguments)]
fn run_surface(
    grid: &mut Grid,
    shader: &ShaderRef,
    program: &Program,
    lights: &[&Light],
    frame: &FrameShading,
    prim: &PrimContext,
    scratch: &mut ShadingScratch,
    carried: bool,
    bound: impl FnOnce(&mut Machine),
) {
    let (object, flip_normals, orthographic) = (prim.object_to_camera, prim.flip_normals, frame.options.orthographic);
    let n = grid.len();
    let ShadingScratch { surface: m, light, warnings, buf, displaced, .. } = scratch;
    let mut local = Vec::new();
    let mut gl = GridLights { lights, frame, machine: light, warnings, piece_points: grid.block_rows * grid.row() };
    let mut env = frame.env(frame.spaces_for(Some(object), shader), topology(grid), &mut local, flip_normals);
    env.lights = Some(&mut gl);
    env.passed.displacement = Some(displaced);
    m.prepare(program, n);
    seed(m, grid);
    bind_globals(m, program, grid, orthographic, buf);
    if carried {
        for (g, values) in [(Global::Ci, &grid.ci), (Global::Oi, &grid.oi)] {
            if let Some(r) = program.global(g) {
                m.set_vec3(r, &values[..n]);
            }
        }
    }
    if bind_params(m, program, shader, Some(grid), &mut env) {
        bound(m);
        if let Err(e) = m.run(program, &mut env) {
            env.warnings.push(e.to_string());
        }
    }
    grid.ci.resize(n, Vec3::ZERO);
    grid.oi.resize(n, Vec3::ZERO);
    match program.global(Global::Ci) {
        Some(r) => m.get_vec3(r, &mut grid.ci[..n]),
        None if carried => {}
        None => grid.ci[..n].fill(Vec3::ZERO),
    }
    match program.global(Global::Oi) {
        Some(r) => m.get_vec3(r, &mut grid.oi[..n]),
        None if carried => {}
        None => {
            let (ci, os) = (&mut grid.oi, &grid.os);
            ci[..n].copy_from_slice(&os[..n]);
        }
    }
    let _ = env;
    local.append(gl.warnings);
    report(&program.name, &mut local);
}

/// After a layer ran: the globals it may have changed that the next layer starts from.
fn carry_globals(grid: &mut Grid, m: &Machine, program: &Program) {
    let n = grid.len();
    for g in [Global::Cs, Global::Os, Global::N] {
        if let (Some(r), Some(v)) = (program.global(g), grid_triple(grid, g)) {
            m.get_vec3(r, &mut v[..n]);
        }
    }
}

/// After the (last) surface program ran: bounds the colours, exports its parameters for the
/// atmosphere's message passing and captures the output variables.
fn finish_surface(grid: &mut Grid, program: &Program, frame: &FrameShading, scratch: &mut ShadingScratch) {
    let n = grid.len();
    for c in grid.ci[..n].iter_mut().chain(grid.oi[..n].iter_mut()) {
        *c = crate::shade::bounded_radiance(*c);
    }
    if frame.reads.surface {
        scratch.surface.export_params(program, &mut scratch.surfaced);
    }
    frame.aovs.capture_from_program(grid, &scratch.surface, program);
}

/// A value one layer hands a later one (`ConnectShaderLayers`).
#[derive(Debug)]
enum Handed {
    /// Numbers: per point when `varying`, else one value.
    Floats { data: Vec<f32>, width: usize, varying: bool },
    /// Strings.
    Strs(Vec<String>),
}

/// A connection's value waiting for its target layer: (layer, input, value).
type PendingInputs = Vec<(u32, String, Handed)>;

/// The grid's per-point triple for global `g`, where the grid keeps one.
fn grid_triple(grid: &mut Grid, g: Global) -> Option<&mut Vec<Vec3>> {
    Some(match g {
        Global::P | Global::Ps => &mut grid.p,
        Global::N => &mut grid.n,
        Global::Ng => &mut grid.ng,
        Global::Cs => &mut grid.cs,
        Global::Os => &mut grid.os,
        Global::Ci => &mut grid.ci,
        Global::Oi => &mut grid.oi,
        Global::dPdu => &mut grid.dpdu,
        Global::dPdv => &mut grid.dpdv,
        _ => return None,
    })
}

/// The grid's per-point float for global `g`, where the grid keeps one.
fn grid_scalar(grid: &mut Grid, g: Global) -> Option<&mut Vec<f32>> {
    Some(match g {
        Global::s => &mut grid.s,
        Global::t => &mut grid.t,
        Global::u => &mut grid.u,
        Global::v => &mut grid.v,
        _ => return None,
    })
}

/// Spreads `data` (`from` floats per point, or one value when not `varying`) to `to` floats per
/// point over `n` points: a float fills a triple.
fn widen(data: &[f32], from: usize, to: usize, varying: bool, n: usize) -> Option<Vec<f32>> {
    let count = if varying { n } else { 1 };
    if data.len() < from * count || from == 0 {
        return None;
    }
    match (from, to) {
        _ if from == to => Some(data[..from * count].to_vec()),
        (1, 3) => Some(data[..count].iter().flat_map(|&x| [x; 3]).collect()),
        _ => None,
    }
}

/// Reads connection output `name` of the layer that just ran on `m`.
fn handed_value(m: &Machine, program: &Program, grid: &mut Grid, name: &str) -> Option<Handed> {
    let n = grid.len();
    match Port::find(program, name)? {
        Port::Param(i) => {
            let p = program.params.get(i)?;
            if let Some(strs) = m.get_strings(p.reg) {
                return Some(Handed::Strs(strs.into_iter().map(str::to_string).collect()));
            }
            let (data, varying) = m.get(p.reg)?;
            Some(Handed::Floats { data: data.to_vec(), width: Port::Param(i).width(program), varying })
        }
        Port::Global(g) => {
            if let Some(v) = grid_triple(grid, g) {
                return Some(Handed::Floats { data: v.iter().take(n).flat_map(|x| x.to_array()).collect(), width: 3, varying: true });
            }
            let v = grid_scalar(grid, g)?;
            Some(Handed::Floats { data: v[..n.min(v.len())].to_vec(), width: 1, varying: true })
        }
    }
}

/// Puts the values waiting for layer `k` in globals into the grid, before the layer binds them.
fn hand_globals(pending: &PendingInputs, k: usize, program: &Program, grid: &mut Grid) {
    let n = grid.len();
    for (_, input, value) in pending.iter().filter(|(to, ..)| *to as usize == k) {
        let (Some(Port::Global(g)), Handed::Floats { data, width, varying }) = (Port::find(program, input), value) else { continue };
        if let Some(v) = grid_triple(grid, g) {
            if let Some(w) = widen(data, *width, 3, *varying, n) {
                v.clear();
                if *varying {
                    v.extend(w.chunks_exact(3).map(Vec3::from_slice));
                } else {
                    v.resize(n, Vec3::from_slice(&w));
                }
            }
        } else if let Some(v) = grid_scalar(grid, g)
            && let Some(w) = widen(data, *width, 1, *varying, n)
        {
            v.clear();
            if *varying {
                v.extend_from_slice(&w);
            } else {
                v.resize(n, w[0]);
            }
        }
    }
}

/// Puts the values waiting for layer `k` in parameters into its registers, after its defaults
/// and instance values were bound (`n` points).
fn hand_params(pending: &PendingInputs, k: usize, program: &Program, m: &mut Machine, n: usize) {
    for (_, input, value) in pending.iter().filter(|(to, ..)| *to as usize == k) {
        let Some(Port::Param(i)) = Port::find(program, input) else { continue };
        let Some(p) = program.params.get(i) else { continue };
        match value {
            Handed::Floats { data, width, varying } => {
                if let Some(w) = widen(data, *width, Port::Param(i).width(program), *varying, n) {
                    m.set(p.reg, &w);
                }
            }
            Handed::Strs(s) => m.set_strings(p.reg, s),
        }
    }
}

/// After layer `k` ran: the values its connections hand to later layers.
fn collect_outputs(layered: &LayeredShader, k: usize, m: &Machine, program: &Program, grid: &mut Grid, pending: &mut PendingInputs) {
    for c in layered.connections.iter().filter(|c| c.from as usize == k) {
        if let Some(v) = handed_value(m, program, grid, &c.output) {
            // A later connection into the same input replaces an earlier one.
            pending.retain(|(to, input, _)| !(*to == c.to && *input == c.input));
            pending.push((c.to, c.input.clone(), v));
        }
    }
}

/// Runs a layered displacement: each layer moves `grid.p` and sets `grid.n` in turn. Returns
/// the largest distance a point moved from where dicing put it.
pub fn displace_layered(grid: &mut Grid, layered: &LayeredShader, frame: &FrameShading, prim: &PrimContext, scratch: &mut ShadingScratch) -> f32 {
    let start: Vec<Vec3> = grid.p[..grid.len()].to_vec();
    let mut pending = PendingInputs::new();
    for (k, layer) in layered.layers.iter().enumerate() {
        let Some(program) = frame.programs.get(layer.shader.program as usize) else { continue };
        hand_globals(&pending, k, program, grid);
        let n = grid.len();
        displace_with(grid, &layer.shader, frame, prim, scratch, |m| hand_params(&pending, k, program, m, n));
        collect_outputs(layered, k, &scratch.surface, program, grid, &mut pending);
    }
    grid.p.iter().zip(&start).map(|(p, q)| p.distance(*q)).fold(0.0, f32::max)
}

/// Runs an atmosphere (volume) shader on the grid's shaded colours.
pub fn shade_atmosphere(grid: &mut Grid, shader: &ShaderRef, frame: &FrameShading, scratch: &mut ShadingScratch) {
    let orthographic = frame.options.orthographic;
    let Some(program) = frame.programs.get(shader.program as usize) else { return };
    let n = grid.len();
    let ShadingScratch { surface: m, warnings, buf, displaced, surfaced, .. } = scratch;
    let mut env = frame.env(frame.spaces_for(None, shader), topology(grid), warnings, false);
    env.passed = Passed { surface: Some(surfaced), displacement: Some(displaced) };
    m.prepare(program, n);
    seed_points(m, &grid.p[..n], grid.block_rows * grid.row(), stream_salt(usize::MAX - 1));
    bind_globals(m, program, grid, orthographic, buf);
    // The surface's results are the volume's input.
    if let Some(r) = program.global(Global::Ci) {
        m.set_vec3(r, &grid.ci[..n]);
    }
    if let Some(r) = program.global(Global::Oi) {
        m.set_vec3(r, &grid.oi[..n]);
    }
    if bind_params(m, program, shader, Some(grid), &mut env) {
        if let Err(e) = m.run(program, &mut env) {
            env.warnings.push(e.to_string());
        }
        if let Some(r) = program.global(Global::Ci) {
            m.get_vec3(r, &mut grid.ci[..n]);
        }
        if let Some(r) = program.global(Global::Oi) {
            m.get_vec3(r, &mut grid.oi[..n]);
        }
        for c in grid.ci[..n].iter_mut().chain(grid.oi[..n].iter_mut()) {
            *c = crate::shade::bounded_radiance(*c);
        }
    }
    report(&program.name, env.warnings);
}

/// A seed for `random()` from the grid's own data (its first position), so a grid shades the
/// same whichever thread or worker dices it.
fn seed_of(p: Option<&Vec3>) -> u64 {
    p.map_or(0, |p| (u64::from(p.x.to_bits()) << 32) ^ u64::from(p.y.to_bits()) ^ (u64::from(p.z.to_bits()) << 16))
}

/// Seeds the machine's `random()` from the grid ([`seed_of`]), or each piece of a joined grid
/// from its own first position, as that piece's own grid would be.
fn seed(m: &mut Machine, grid: &Grid) {
    seed_points(m, &grid.p, grid.block_rows * grid.row(), 0);
}

/// [`seed`] over points `p` whose pieces are `piece_points` long (0: one piece), each seed
/// mixed with `salt` so that the lights and the atmosphere of a grid draw streams of their own.
fn seed_points(m: &mut Machine, p: &[Vec3], piece_points: usize, salt: u64) {
    if piece_points == 0 || !p.len().is_multiple_of(piece_points) {
        m.seed(seed_of(p.first()) ^ salt);
    } else {
        m.seed_pieces(p.chunks(piece_points).map(|piece| seed_of(piece.first()) ^ salt), piece_points);
    }
}

/// The salt of light `index`'s `random()` streams, and of the atmosphere's.
fn stream_salt(index: usize) -> u64 {
    (index as u64 + 1).wrapping_mul(0x9e37_79b9_7f4a_7c15)
}

/// Runs an imager shader over a rectangle of filtered, premultiplied pixels, `width` wide,
/// whose top-left pixel is `raster` in raster coordinates.
///
/// As Aqsis (and BMRT and 3Delight, which it follows) run imagers: `P` is the pixel's raster
/// position `(x, y, 0)`, `s, t` its centre, `Ci` the premultiplied colour, `Oi` the coverage as
/// a grey opacity and `alpha` the coverage; afterwards the pixel is `Ci` with alpha the mean
/// of `Oi`, so an imager that sets `Oi = 1` makes the image opaque.
pub fn shade_imager(pixels: &mut [[f32; 4]], width: usize, raster: (u32, u32), shader: &ShaderRef, frame: &FrameShading) {
    let Some(program) = frame.programs.get(shader.program as usize) else { return };
    let n = pixels.len();
    if n == 0 || width == 0 {
        return;
    }
    let mut m = Machine::default();
    let mut warnings = Vec::new();
    let mut env = frame.env(frame.spaces_for(None, shader), Topology { row: width, rows: n.div_ceil(width), block_rows: 0 }, &mut warnings, false);
    m.prepare(program, n);
    // From the rectangle's place: every bucket would otherwise draw the same random() values.
    m.seed(seed_of(Some(&Vec3::new(raster.0 as f32, raster.1 as f32, 0.0))) ^ stream_salt(usize::MAX - 2));
    let at = |i: usize| ((raster.0 as usize + i % width) as f32, (raster.1 as usize + i / width) as f32);
    for &(g, reg) in &program.globals {
        let values: Vec<f32> = match g {
            Global::P | Global::Ps => (0..n).flat_map(|i| [at(i).0, at(i).1, 0.0]).collect(),
            Global::Ci => pixels.iter().flat_map(|p| [p[0], p[1], p[2]]).collect(),
            Global::Oi | Global::Os => pixels.iter().flat_map(|p| [p[3]; 3]).collect(),
            Global::alpha => pixels.iter().map(|p| p[3]).collect(),
            Global::s => (0..n).map(|i| at(i).0 + 0.5).collect(),
            Global::t => (0..n).map(|i| at(i).1 + 0.5).collect(),
            Global::ncomps => vec![4.0],
            _ => continue,
        };
        m.set(reg, &values);
    }
    if bind_params(&mut m, program, shader, None, &mut env) {
        if let Err(e) = m.run(program, &mut env) {
            env.warnings.push(e.to_string());
        }
        let mut ci = vec![Vec3::ZERO; n];
        let mut oi = vec![Vec3::ZERO; n];
        if let Some(r) = program.global(Global::Ci) {
            m.get_vec3(r, &mut ci);
        }
        if let Some(r) = program.global(Global::Oi) {
            m.get_vec3(r, &mut oi);
        }
        for (i, px) in pixels.iter_mut().enumerate() {
            if program.global(Global::Ci).is_some() {
                let c = crate::shade::bounded_radiance(ci[i]);
                px[..3].copy_from_slice(&c.to_array());
            }
            if program.global(Global::Oi).is_some() {
                let o = crate::shade::bounded_radiance(oi[i]);
                px[3] = (o.x + o.y + o.z) / 3.0;
            }
        }
    }
    report(&program.name, env.warnings);
}
