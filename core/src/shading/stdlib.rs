//! What each standard-library function computes, over a grid: math, geometry, colour, matrix,
//! string, lighting, lookups and message passing (RISpec 3.2 §15). The compiler has already
//! picked the overload ([`super::builtins`]) and converted the arguments to its types, so each
//! function here reads registers of known widths.
//!
//! Lighting (`ambient`, `diffuse`, `specular`, `phong`, `specularbrdf`) reads the grid's
//! [`LightCache`](super::exec::LightCache), filled once per grid, the way `illuminance` does.

use super::builtins::Builtin;
use super::exec::{Env, Machine, m4, put_m4, v3};
use super::ir::{Global, Program, Reg};
use glam::{Mat4, Vec3};
use std::sync::Arc;

/// Runs `func`.
#[allow(clippy::too_many_arguments)]
pub(super) fn call(m: &mut Machine, func: Builtin, dst: Option<Reg>, args: &[Reg], outs: &[Reg], mask: &[bool], program: &Program, env: &mut Env) {
    use Builtin::*;
    let a = |i: usize| args.get(i).copied().unwrap_or(0);
    if func == Bake {
        super::bake::bake_2d(m, args, mask, program, env);
        return;
    }
    let Some(d) = dst.or_else(|| outs.first().copied()) else { return };
    match func {
        Bake3d => super::bake::bake3d(m, d, args, mask, program, env),
        Texture3d => super::bake::texture3d(m, d, args, outs, mask, program, env),
        Radians => compwise(m, d, args, |v| v[0].to_radians()),
        Degrees => compwise(m, d, args, |v| v[0].to_degrees()),
        Sin => compwise(m, d, args, |v| v[0].sin()),
        Asin => compwise(m, d, args, |v| v[0].clamp(-1.0, 1.0).asin()),
        Cos => compwise(m, d, args, |v| v[0].cos()),
        Acos => compwise(m, d, args, |v| v[0].clamp(-1.0, 1.0).acos()),
        Tan => compwise(m, d, args, |v| v[0].tan()),
        Atan => compwise(m, d, args, |v| v[0].atan()),
        Atan2 => compwise(m, d, args, |v| v[0].atan2(v[1])),
        Pow => compwise(m, d, args, |v| pow(v[0], v[1])),
        Exp => compwise(m, d, args, |v| v[0].exp()),
        Sqrt => compwise(m, d, args, |v| if v[0] > 0.0 { v[0].sqrt() } else { 0.0 }),
        InverseSqrt => compwise(m, d, args, |v| if v[0] > 0.0 { 1.0 / v[0].sqrt() } else { 0.0 }),
        Log => compwise(m, d, args, |v| v[0].ln()),
        LogBase => compwise(m, d, args, |v| v[0].ln() / v[1].ln()),
        Mod => compwise(m, d, args, |v| if v[1] == 0.0 { 0.0 } else { v[0] - v[1] * (v[0] / v[1]).floor() }),
        Abs => compwise(m, d, args, |v| v[0].abs()),
        Sign => compwise(m, d, args, |v| {
            if v[0] > 0.0 {
                1.0
            } else if v[0] < 0.0 {
                -1.0
            } else {
                0.0
            }
        }),
        Floor => compwise(m, d, args, |v| v[0].floor()),
        Ceil => compwise(m, d, args, |v| v[0].ceil()),
        Round => compwise(m, d, args, |v| v[0].round()),
        IsNan => compwise(m, d, args, |v| f32::from(u8::from(v[0].is_nan()))),
        Min => compwise(m, d, args, |v| v.iter().copied().fold(f32::INFINITY, f32::min)),
        Max => compwise(m, d, args, |v| v.iter().copied().fold(f32::NEG_INFINITY, f32::max)),
        Clamp => compwise(m, d, args, |v| v[0].max(v[1]).min(v[2])),
        Mix => compwise(m, d, args, |v| v[0] * (1.0 - v[2]) + v[1] * v[2]),
        Step => compwise(m, d, args, |v| if v[1] < v[0] { 0.0 } else { 1.0 }),
        Smoothstep => compwise(m, d, args, |v| crate::shade::smoothstep(v[0], v[1], v[2])),
        Filterstep => filterstep(m, d, args, program, env),
        Spline | SplineBasis => spline(m, d, args, func == SplineBasis, env),
        Du | Dv => {
            let du = global_value(m, program, if func == Du { Global::du } else { Global::dv });
            derivative(m, d, a(0), func == Du, du, env);
        }
        Deriv => deriv(m, d, a(0), a(1), env),
        Random => {
            let w = m.reg_width(d);
            let n = m.n();
            let mut out = m.out_buf(d, true);
            m.fill_random(n, w, &mut out);
            m.put_num(d, out, true);
        }
        Noise | PNoise | CellNoise => noise(m, func, d, args),
        XComp => per_point_f(m, d, args, false, |m, i| fv3(m, a(0), i).x),
        YComp => per_point_f(m, d, args, false, |m, i| fv3(m, a(0), i).y),
        ZComp => per_point_f(m, d, args, false, |m, i| fv3(m, a(0), i).z),
        SetXComp | SetYComp | SetZComp => {
            let k = match func {
                SetXComp => 0,
                SetYComp => 1,
                _ => 2,
            };
            per_point_v(m, d, args, false, |m, i| {
                let mut v = fv3(m, a(0), i);
                v[k] = f(m, a(1), i);
                v
            });
        }
        Comp => per_point_f(m, d, args, false, |m, i| {
            let v = fv3(m, a(0), i);
            match f(m, a(1), i) as i32 {
                1 => v.y,
                2 => v.z,
                _ => v.x,
            }
        }),
        SetComp => per_point_v(m, d, args, false, |m, i| {
            let mut v = fv3(m, a(0), i);
            let k = (f(m, a(1), i) as i32).clamp(0, 2) as usize;
            v[k] = f(m, a(2), i);
            v
        }),
        Length => per_point_f(m, d, args, false, |m, i| fv3(m, a(0), i).length()),
        Normalize => per_point_v(m, d, args, false, |m, i| fv3(m, a(0), i).normalize_or_zero()),
        Distance => per_point_f(m, d, args, false, |m, i| fv3(m, a(0), i).distance(fv3(m, a(1), i))),
        PtLineD => per_point_f(m, d, args, false, |m, i| {
            let (p0, p1, q) = (fv3(m, a(0), i), fv3(m, a(1), i), fv3(m, a(2), i));
            let seg = p1 - p0;
            let len2 = seg.length_squared();
            let t = if len2 > 0.0 { ((q - p0).dot(seg) / len2).clamp(0.0, 1.0) } else { 0.0 };
            q.distance(p0 + seg * t)
        }),
        RotatePoint => per_point_v(m, d, args, false, |m, i| {
            let (q, angle, p0, p1) = (fv3(m, a(0), i), f(m, a(1), i), fv3(m, a(2), i), fv3(m, a(3), i));
            let axis = (p1 - p0).normalize_or_zero();
            if axis == Vec3::ZERO {
                return q;
            }
            glam::Quat::from_axis_angle(axis, angle) * (q - p0) + p0
        }),
        Area => {
            let (du, dv) = (global_value(m, program, Global::du), global_value(m, program, Global::dv));
            let mut dpu = vec![Vec3::ZERO; m.n()];
            let mut dpv = vec![Vec3::ZERO; m.n()];
            diff_vec3(m, a(0), true, env, &mut dpu);
            diff_vec3(m, a(0), false, env, &mut dpv);
            per_point_f(m, d, args, true, |_, i| (dpu[i] * du.max(0.0)).cross(dpv[i] * dv.max(0.0)).length());
        }
        FaceForward | FaceForward3 => per_point_v(m, d, args, false, |m, i| {
            let n = fv3(m, a(0), i);
            let incident = fv3(m, a(1), i);
            let reference = if func == FaceForward3 { fv3(m, a(2), i) } else { global_v3(m, program, Global::Ng, i).unwrap_or(n) };
            if incident.dot(reference) > 0.0 { -n } else { n }
        }),
        Reflect => per_point_v(m, d, args, false, |m, i| {
            let (incident, n) = (fv3(m, a(0), i), fv3(m, a(1), i));
            incident - 2.0 * incident.dot(n) * n
        }),
        Refract => per_point_v(m, d, args, false, |m, i| refract(fv3(m, a(0), i), fv3(m, a(1), i), f(m, a(2), i))),
        Fresnel | FresnelRT => fresnel(m, args, outs, func == FresnelRT),
        Transform | VTransform | NTransform | Transform2 | VTransform2 | NTransform2 | TransformM | VTransformM | NTransformM | TransformSM | VTransformSM | NTransformSM => {
            transform(m, func, d, args, env)
        }
        Depth => {
            let (near, far) = env.spaces.clip;
            per_point_f(m, d, args, false, |m, i| (fv3(m, a(0), i).z - near) / (far - near))
        }
        CalculateNormal => {
            let mut dpu = vec![Vec3::ZERO; m.n()];
            let mut dpv = vec![Vec3::ZERO; m.n()];
            diff_vec3(m, a(0), true, env, &mut dpu);
            diff_vec3(m, a(0), false, env, &mut dpv);
            let flip = env.flip_normals;
            per_point_v(m, d, args, true, |_, i| {
                let n = dpu[i].cross(dpv[i]);
                if flip { -n } else { n }
            });
        }
        CTransform | CTransform2 => {
            let (from, to) = if func == CTransform { (None, m.arg_str(a(0))) } else { (Some(m.arg_str(a(0))), m.arg_str(a(1))) };
            let parse = |name: &str, env: &mut Env| {
                let cs = super::color::ColorSpace::parse(name);
                if cs.is_none() {
                    env.warnings.push(format!("unknown colour space \"{name}\": taken as rgb"));
                }
                cs
            };
            let from = from.and_then(|f| parse(&f, env));
            let to = parse(&to, env);
            let c = if func == CTransform { a(1) } else { a(2) };
            per_point_v(m, d, &[c], false, |m, i| {
                let mut x = fv3(m, c, i).to_array();
                if let Some(cs) = from {
                    x = cs.to_rgb(x);
                }
                if let Some(cs) = to {
                    x = cs.from_rgb(x);
                }
                Vec3::from(x)
            });
        }
        MComp => per_point_f(m, d, args, false, |m, i| {
            let (data, s) = m.arg(a(0));
            let r = (f(m, a(1), i) as i32).clamp(0, 3) as usize;
            let c = (f(m, a(2), i) as i32).clamp(0, 3) as usize;
            data.get(i * s + r * 4 + c).copied().unwrap_or(0.0)
        }),
        MSetComp => {
            let varying = args.iter().any(|&r| m.is_varying(r));
            let cnt = if varying { m.n() } else { 1 };
            let mut out = m.out_buf(d, varying);
            for i in 0..cnt {
                let (data, s) = m.arg(a(0));
                for k in 0..16 {
                    out[16 * i + k] = data.get(i * s + k).copied().unwrap_or(0.0);
                }
                let r = (f(m, a(1), i) as i32).clamp(0, 3) as usize;
                let c = (f(m, a(2), i) as i32).clamp(0, 3) as usize;
                out[16 * i + r * 4 + c] = f(m, a(3), i);
            }
            m.put_num(d, out, varying);
        }
        Determinant => per_point_f(m, d, args, false, |m, i| mat(m, a(0), i).determinant()),
        Translate => per_point_m(m, d, args, |m, i| mat(m, a(0), i) * Mat4::from_translation(fv3(m, a(1), i))),
        RotateMatrix => per_point_m(m, d, args, |m, i| {
            let axis = fv3(m, a(2), i).normalize_or_zero();
            let r = if axis == Vec3::ZERO { Mat4::IDENTITY } else { Mat4::from_axis_angle(axis, f(m, a(1), i)) };
            mat(m, a(0), i) * r
        }),
        ScaleMatrix => per_point_m(m, d, args, |m, i| mat(m, a(0), i) * Mat4::from_scale(fv3(m, a(1), i))),
        Concat => {
            let s: String = args.iter().map(|&r| m.arg_str(r).to_string()).collect();
            m.put_str(d, s);
        }
        Printf | Format => {
            let first = mask.iter().position(|&x| x).unwrap_or(0);
            let text = format_rsl(m, args, first);
            if func == Printf {
                tracing::info!(target: "reyes::shader", shader = %program.name, "{}", text.trim_end_matches('\n'));
            } else {
                m.put_str(d, text);
            }
        }
        Match => {
            let (pattern, subject) = (m.arg_str(a(0)), m.arg_str(a(1)));
            let found = match regex::Regex::new(&pattern) {
                Ok(re) => re.is_match(&subject),
                Err(e) => {
                    env.warnings.push(format!("match: bad pattern \"{pattern}\": {e}"));
                    false
                }
            };
            let mut out = m.out_buf(d, false);
            out[0] = f32::from(u8::from(found));
            m.put_num(d, out, false);
        }
        Ambient | Diffuse | Specular | Phong => lighting(m, func, d, args, program, env),
        SpecularBrdf => {
            let conv = env.options.specular;
            per_point_v(m, d, args, false, |m, i| {
                let (l, n, v, r) = (fv3(m, a(0), i).normalize_or_zero(), fv3(m, a(1), i).normalize_or_zero(), fv3(m, a(2), i).normalize_or_zero(), f(m, a(3), i));
                let h = (l + v).normalize_or_zero();
                Vec3::splat(crate::shade::pow_unit(n.dot(h), conv.exponent(r.max(1e-4))))
            });
        }
        Trace => {
            env.warnings.push("trace() returns black: this renderer does not trace rays".to_string());
            let out = m.out_buf(d, false);
            m.put_num(d, out, false);
        }
        Shadow => shadow(m, d, args, env),
        Occlusion => occlusion(m, d, args, program, env),
        Texture | Environment | Bump => lookup(m, func, d, args, program, env),
        TextureInfo => {
            let (name, what) = (m.arg_str(a(0)), m.arg_str(a(1)));
            use super::exec::PassedValue;
            let found = env.lookups.texture_info(&name).and_then(|info| match &*what {
                "resolution" => Some(PassedValue::Num(info.resolution.to_vec(), false)),
                "channels" => Some(PassedValue::Num(vec![info.channels], false)),
                "type" => Some(PassedValue::Str(info.kind.to_string())),
                _ => None,
            });
            answer(m, d, found, false, outs.first().copied().zip(args.get(2).copied()));
        }
        Bake => {}
        MsgSurface | MsgDisplacement | MsgLightsource | MsgAtmosphere | MsgIncident | MsgOpposite | Attribute | OptionQuery | RendererInfo => {
            let out = outs.first().copied().zip(args.get(1).copied());
            message(m, func, d, a(0), out, env);
        }
    }
}

#[inline]
fn pow(x: f32, y: f32) -> f32 {
    if y == 1.0 {
        x
    } else if y == 2.0 {
        x * x
    } else {
        x.powf(y)
    }
}

/// The float of register `r` at point `i`.
#[inline]
pub(super) fn f(m: &Machine, r: Reg, i: usize) -> f32 {
    let (d, s) = m.arg(r);
    d.get(i * s.min(1)).copied().unwrap_or(0.0)
}

/// The triple of register `r` at point `i`.
#[inline]
pub(super) fn fv3(m: &Machine, r: Reg, i: usize) -> Vec3 {
    let (d, s) = m.arg(r);
    v3(d, i * s)
}

#[inline]
fn mat(m: &Machine, r: Reg, i: usize) -> Mat4 {
    let (d, s) = m.arg(r);
    m4(d, i * s)
}

fn global_value(m: &Machine, program: &Program, g: Global) -> f32 {
    program.global(g).map_or(0.0, |r| f(m, r, 0))
}

fn global_v3(m: &Machine, program: &Program, g: Global, i: usize) -> Option<Vec3> {
    program.global(g).map(|r| fv3(m, r, i))
}

/// Componentwise over the result's width; arguments of width 1 broadcast.
fn compwise(m: &mut Machine, dst: Reg, args: &[Reg], f: impl Fn(&[f32]) -> f32) {
    let varying = args.iter().any(|&a| m.is_varying(a));
    let w = m.reg_width(dst);
    let cnt = if varying { m.n() } else { 1 };
    let mut out = m.out_buf(dst, varying);
    let k = args.len().min(32);
    let mut vals = [0.0f32; 32];
    let mut views: smallvec::SmallVec<[(&[f32], usize, usize); 8]> = smallvec::SmallVec::new();
    for &r in &args[..k] {
        let (d, s) = m.arg(r);
        views.push((d, s, usize::from(m.reg_width(r) > 1)));
    }
    for i in 0..cnt {
        for c in 0..w {
            for (j, &(d, s, wide)) in views.iter().enumerate() {
                vals[j] = d.get(i * s + c * wide).copied().unwrap_or(0.0);
            }
            out[i * w + c] = f(&vals[..k]);
        }
    }
    drop(views);
    m.put_num(dst, out, varying);
}

fn per_point_f(m: &mut Machine, dst: Reg, args: &[Reg], always: bool, f: impl Fn(&Machine, usize) -> f32) {
    let varying = always || args.iter().any(|&a| m.is_varying(a));
    let cnt = if varying { m.n() } else { 1 };
    let mut out = m.out_buf(dst, varying);
    for (i, o) in out.iter_mut().enumerate().take(cnt) {
        *o = f(m, i);
    }
    m.put_num(dst, out, varying);
}

fn per_point_v(m: &mut Machine, dst: Reg, args: &[Reg], always: bool, f: impl Fn(&Machine, usize) -> Vec3) {
    let varying = always || args.iter().any(|&a| m.is_varying(a));
    let cnt = if varying { m.n() } else { 1 };
    let mut out = m.out_buf(dst, varying);
    for i in 0..cnt {
        let v = f(m, i);
        if let Some(o) = out.get_mut(3 * i..3 * i + 3) {
            o.copy_from_slice(&v.to_array());
        }
    }
    m.put_num(dst, out, varying);
}

fn per_point_m(m: &mut Machine, dst: Reg, args: &[Reg], f: impl Fn(&Machine, usize) -> Mat4) {
    let varying = args.iter().any(|&a| m.is_varying(a));
    let cnt = if varying { m.n() } else { 1 };
    let mut out = m.out_buf(dst, varying);
    for i in 0..cnt {
        put_m4(&mut out[16 * i..16 * i + 16], f(m, i));
    }
    m.put_num(dst, out, varying);
}

/// Finite differences of register `r` along u (`along_u`) or v per unit of the grid's
/// parameter step: central inside the grid, one-sided on its edges. Lists of points without
/// neighbours (lights, imagers) have no derivative: zero.
fn diff_into(m: &Machine, r: Reg, along_u: bool, env: &Env, w: usize, out: &mut [f32]) {
    out.fill(0.0);
    let (d, s) = m.arg(r);
    if s == 0 {
        return;
    }
    let (row, rows) = (env.topology.row, env.topology.rows);
    if row * rows != m.n() {
        return;
    }
    // A joined grid's pieces (blocks of rows) are differenced each on its own, as alone.
    let block = env.topology.block_rows;
    let (blocks, block) = if !along_u && block > 0 && rows % block == 0 { (rows / block, block) } else { (1, rows) };
    let (count, stride) = if along_u { (row, 1) } else { (block, row) };
    if count < 2 {
        return;
    }
    // Lines of points to difference: rows, or each block's columns.
    for line in 0..(if along_u { rows } else { blocks * row }) {
        let base = if along_u { line * row } else { (line / row) * block * row + line % row };
        for k in 0..count {
            let (lo, hi) = if k == 0 {
                (0, 1)
            } else if k + 1 == count {
                (k - 1, k)
            } else {
                (k - 1, k + 1)
            };
            let span = (hi - lo) as f32;
            let i = base + k * stride;
            let (il, ih) = (base + lo * stride, base + hi * stride);
            for c in 0..w {
                let (a, b) = (d.get(il * s + c).copied().unwrap_or(0.0), d.get(ih * s + c).copied().unwrap_or(0.0));
                if let Some(o) = out.get_mut(i * w + c) {
                    *o = (b - a) / span;
                }
            }
        }
    }
}

pub(super) fn diff_vec3(m: &Machine, r: Reg, along_u: bool, env: &Env, out: &mut [Vec3]) {
    let mut flat = vec![0.0; 3 * m.n()];
    diff_into(m, r, along_u, env, 3, &mut flat);
    for (o, c) in out.iter_mut().zip(flat.chunks(3)) {
        *o = Vec3::new(c[0], c[1], c[2]);
    }
}

/// `Du(x)`/`Dv(x)`: the difference per grid step divided by the step `du` (or `dv`).
fn derivative(m: &mut Machine, dst: Reg, src: Reg, along_u: bool, step: f32, env: &Env) {
    let w = m.reg_width(src);
    let mut out = m.out_buf(dst, true);
    diff_into(m, src, along_u, env, w, &mut out);
    let scale = if step != 0.0 { 1.0 / step } else { 0.0 };
    out.iter_mut().for_each(|x| *x *= scale);
    m.put_num(dst, out, true);
}

/// `Deriv(num, den)`: dnum/dden by the chain rule along u and v.
fn deriv(m: &mut Machine, dst: Reg, num: Reg, den: Reg, env: &Env) {
    let n = m.n();
    let w = m.reg_width(num);
    let mut nu = vec![0.0; w * n];
    let mut nv = vec![0.0; w * n];
    let mut du = vec![0.0; n];
    let mut dv = vec![0.0; n];
    diff_into(m, num, true, env, w, &mut nu);
    diff_into(m, num, false, env, w, &mut nv);
    diff_into(m, den, true, env, 1, &mut du);
    diff_into(m, den, false, env, 1, &mut dv);
    let mut out = m.out_buf(dst, true);
    for i in 0..n {
        for c in 0..w {
            let mut x = 0.0;
            if du[i] != 0.0 {
                x += nu[i * w + c] / du[i];
            }
            if dv[i] != 0.0 {
                x += nv[i * w + c] / dv[i];
            }
            out[i * w + c] = x;
        }
    }
    m.put_num(dst, out, true);
}

/// `filterstep(edge, s1 [, s2])`: a step from 0 to 1 at `edge`, box-filtered over the
/// interval [s1, s2], or over s1's change across one micropolygon when s2 is not given.
fn filterstep(m: &mut Machine, dst: Reg, args: &[Reg], program: &Program, env: &Env) {
    let _ = program;
    let n = m.n();
    let edge = args.first().copied().unwrap_or(0);
    let s1 = args.get(1).copied().unwrap_or(0);
    let s2 = args.get(2).copied().filter(|&r| !m.is_str(r));
    let mut width = vec![0.0; n];
    if s2.is_none() {
        let mut du = vec![0.0; n];
        let mut dv = vec![0.0; n];
        diff_into(m, s1, true, env, 1, &mut du);
        diff_into(m, s1, false, env, 1, &mut dv);
        for i in 0..n {
            width[i] = du[i].abs() + dv[i].abs();
        }
    }
    per_point_f(m, dst, &[edge, s1], true, |m, i| {
        let e = f(m, edge, i);
        let (lo, hi) = match s2 {
            Some(r2) => {
                let (a, b) = (f(m, s1, i), f(m, r2, i));
                (a.min(b), a.max(b))
            }
            None => {
                let c = f(m, s1, i);
                (c - width[i] * 0.5, c + width[i] * 0.5)
            }
        };
        if hi <= lo {
            return if lo < e { 0.0 } else { 1.0 };
        }
        ((hi - e) / (hi - lo)).clamp(0.0, 1.0)
    });
}

fn spline(m: &mut Machine, dst: Reg, args: &[Reg], with_basis: bool, env: &mut Env) {
    let (basis, rest) = if with_basis {
        let name = m.arg_str(args[0]);
        let b = super::spline::SplineBasis::parse(&name).unwrap_or_else(|| {
            env.warnings.push(format!("spline: unknown basis \"{name}\": using catmull-rom"));
            super::spline::SplineBasis::CatmullRom
        });
        (b, &args[1..])
    } else {
        (super::spline::SplineBasis::CatmullRom, args)
    };
    let Some((&t, values)) = rest.split_first() else { return };
    let w = m.reg_width(dst).max(1);
    let varying = rest.iter().any(|&r| m.is_varying(r));
    let cnt = if varying { m.n() } else { 1 };
    let mut out = m.out_buf(dst, varying);
    let mut knots: Vec<f32> = Vec::with_capacity(values.len() * w);
    for i in 0..cnt {
        knots.clear();
        for &r in values {
            let (d, s) = m.arg(r);
            let rw = m.reg_width(r);
            // An array argument contributes all its elements.
            knots.extend((0..rw).map(|k| d.get(i * s + k).copied().unwrap_or(0.0)));
        }
        super::spline::spline(basis, f(m, t, i), &knots, w, &mut out[i * w..i * w + w]);
    }
    m.put_num(dst, out, varying);
}

fn noise(m: &mut Machine, func: Builtin, dst: Reg, args: &[Reg]) {
    use super::noise as nz;
    let w = m.reg_width(dst);
    let varying = args.iter().any(|&a| m.is_varying(a));
    let cnt = if varying { m.n() } else { 1 };
    let widths: smallvec::SmallVec<[usize; 4]> = args.iter().map(|&r| m.reg_width(r)).collect();
    let mut out = m.out_buf(dst, varying);
    for i in 0..cnt {
        let fa = |k: usize| f(m, args[k], i);
        let va = |k: usize| fv3(m, args[k], i).to_array();
        let r: [f32; 3] = match (func, widths.as_slice(), w) {
            (Builtin::Noise, [1], 1) => [nz::noise1(fa(0)); 3],
            (Builtin::Noise, [1, 1], 1) => [nz::noise2(fa(0), fa(1)); 3],
            (Builtin::Noise, [3], 1) => [nz::noise3(va(0)); 3],
            (Builtin::Noise, [3, 1], 1) => [nz::noise4(va(0), fa(1)); 3],
            (Builtin::Noise, [1], _) => nz::vnoise1(fa(0)),
            (Builtin::Noise, [1, 1], _) => nz::vnoise2(fa(0), fa(1)),
            (Builtin::Noise, [3], _) => nz::vnoise3(va(0)),
            (Builtin::Noise, [3, 1], _) => nz::vnoise4(va(0), fa(1)),
            (Builtin::PNoise, [1, 1], 1) => [nz::pnoise1(fa(0), fa(1)); 3],
            (Builtin::PNoise, [1, 1, 1, 1], 1) => [nz::pnoise2(fa(0), fa(1), fa(2), fa(3)); 3],
            (Builtin::PNoise, [3, 3], 1) => [nz::pnoise3(va(0), va(1)); 3],
            (Builtin::PNoise, [3, 1, 3, 1], 1) => [nz::pnoise4(va(0), fa(1), va(2), fa(3)); 3],
            (Builtin::PNoise, [1, 1], _) => nz::vpnoise1(fa(0), fa(1)),
            (Builtin::PNoise, [1, 1, 1, 1], _) => nz::vpnoise2(fa(0), fa(1), fa(2), fa(3)),
            (Builtin::PNoise, [3, 3], _) => nz::vpnoise3(va(0), va(1)),
            (Builtin::PNoise, [3, 1, 3, 1], _) => nz::vpnoise4(va(0), fa(1), va(2), fa(3)),
            (Builtin::CellNoise, [1], 1) => [nz::cellnoise1(fa(0)); 3],
            (Builtin::CellNoise, [1, 1], 1) => [nz::cellnoise2(fa(0), fa(1)); 3],
            (Builtin::CellNoise, [3], 1) => [nz::cellnoise3(va(0)); 3],
            (Builtin::CellNoise, [3, 1], 1) => [nz::cellnoise4(va(0), fa(1)); 3],
            (Builtin::CellNoise, [1], _) => nz::vcellnoise1(fa(0)),
            (Builtin::CellNoise, [1, 1], _) => nz::vcellnoise2(fa(0), fa(1)),
            (Builtin::CellNoise, [3], _) => nz::vcellnoise3(va(0)),
            (Builtin::CellNoise, [3, 1], _) => nz::vcellnoise4(va(0), fa(1)),
            _ => [0.0; 3],
        };
        out[i * w..i * w + w].copy_from_slice(&r[..w]);
    }
    m.put_num(dst, out, varying);
}

fn refract(i: Vec3, n: Vec3, eta: f32) -> Vec3 {
    let idotn = i.dot(n);
    let k = 1.0 - eta * eta * (1.0 - idotn * idotn);
    if k < 0.0 { Vec3::ZERO } else { eta * i - (eta * idotn + k.sqrt()) * n }
}

/// `fresnel(I, N, eta, Kr, Kt [, R, T])`: the dielectric reflection and transmission
/// coefficients (unpolarised), and the reflected and refracted directions.
fn fresnel(m: &mut Machine, args: &[Reg], outs: &[Reg], with_dirs: bool) {
    let (ri, rn, reta) = (args[0], args[1], args[2]);
    let varying = [ri, rn, reta].iter().any(|&r| m.is_varying(r));
    let cnt = if varying { m.n() } else { 1 };
    let mut kr = m.out_buf(outs[0], varying);
    let mut kt = m.out_buf(outs[1], varying);
    let mut rr = if with_dirs { m.out_buf(outs[2], varying) } else { Vec::new() };
    let mut tt = if with_dirs { m.out_buf(outs[3], varying) } else { Vec::new() };
    for k in 0..cnt {
        let i = fv3(m, ri, k);
        let n = fv3(m, rn, k);
        let eta = f(m, reta, k);
        let i_n = i.normalize_or_zero();
        let c = -i_n.dot(n.normalize_or_zero());
        let g2 = 1.0 / (eta * eta) - 1.0 + c * c;
        let r = if g2 < 0.0 {
            1.0
        } else {
            let g = g2.sqrt();
            let (a, b) = (g - c, g + c);
            let x = (c * b - 1.0) / (c * a + 1.0);
            0.5 * (a * a) / (b * b) * (1.0 + x * x)
        };
        kr[k] = r.clamp(0.0, 1.0);
        kt[k] = 1.0 - kr[k];
        if with_dirs {
            let refl = i - 2.0 * i.dot(n) * n;
            let refr = refract(i_n, n.normalize_or_zero(), eta);
            rr[3 * k..3 * k + 3].copy_from_slice(&refl.to_array());
            tt[3 * k..3 * k + 3].copy_from_slice(&refr.to_array());
        }
    }
    m.put_num(outs[0], kr, varying);
    m.put_num(outs[1], kt, varying);
    if with_dirs {
        m.put_num(outs[2], rr, varying);
        m.put_num(outs[3], tt, varying);
    }
}

fn space_matrix(env: &mut Env, name: &str) -> Mat4 {
    env.spaces.to_camera(name).unwrap_or_else(|| {
        env.warnings.push(format!("unknown coordinate system \"{name}\": taken as current"));
        Mat4::IDENTITY
    })
}

fn transform(m: &mut Machine, func: Builtin, dst: Reg, args: &[Reg], env: &mut Env) {
    use Builtin::*;
    // The matrix from current space to the result's space, uniform per call.
    let (matrix, value) = match func {
        Transform | VTransform | NTransform => {
            let to = m.arg_str(args[0]);
            (space_matrix(env, &to).inverse(), args[1])
        }
        Transform2 | VTransform2 | NTransform2 => {
            let (from, to) = (m.arg_str(args[0]), m.arg_str(args[1]));
            (space_matrix(env, &to).inverse() * space_matrix(env, &from), args[2])
        }
        TransformM | VTransformM | NTransformM => (mat(m, args[0], 0), args[1]),
        _ => {
            let from = m.arg_str(args[0]);
            (mat(m, args[1], 0) * space_matrix(env, &from).inverse(), args[2])
        }
    };
    let normal = matrix.inverse().transpose();
    let kind = match func {
        Transform | Transform2 | TransformM | TransformSM => 0,
        VTransform | VTransform2 | VTransformM | VTransformSM => 1,
        _ => 2,
    };
    per_point_v(m, dst, &[value], false, |m, i| {
        let p = fv3(m, value, i);
        match kind {
            0 => matrix.project_point3(p),
            1 => matrix.transform_vector3(p),
            _ => normal.transform_vector3(p),
        }
    });
}

fn lighting(m: &mut Machine, func: Builtin, dst: Reg, args: &[Reg], program: &Program, env: &mut Env) {
    let Some(pos) = program.global(Global::P) else { return };
    let n = m.n();
    let conv = env.options.specular;
    // Arguments per point, read before the cache is borrowed.
    let (mut normal, mut view, mut rough) = std::mem::take(&mut m.light_args);
    normal.clear();
    normal.resize(n, Vec3::Z);
    view.clear();
    view.resize(n, Vec3::Z);
    rough.clear();
    rough.resize(n, 0.1);
    if let Some(&r) = args.first() {
        m.get_vec3(r, &mut normal);
        normal.iter_mut().for_each(|v| *v = v.normalize_or_zero());
    }
    if let Some(&r) = args.get(1) {
        m.get_vec3(r, &mut view);
        view.iter_mut().for_each(|v| *v = v.normalize_or_zero());
    }
    if let Some(&r) = args.get(2) {
        m.get_f32(r, &mut rough);
    }
    let mut out = m.out_buf(dst, true);
    let lights_normal = if func == Builtin::Ambient { None } else { args.first().copied() };
    let cache = m.light_cache(pos, lights_normal, program, env);
    out.fill(0.0);
    for light in &cache.lights {
        if func == Builtin::Ambient {
            if light.ambient {
                for i in 0..n {
                    let c = light.cl.get(i).copied().unwrap_or(Vec3::ZERO);
                    add3(&mut out, i, c);
                }
            }
            continue;
        }
        if light.ambient {
            continue;
        }
        for i in 0..n {
            if !light.reach.get(i).copied().unwrap_or(false) {
                continue;
            }
            let l = light.l.get(i).copied().unwrap_or(Vec3::ZERO).normalize_or_zero();
            let nd = normal[i].dot(l);
            if nd <= 0.0 {
                continue;
            }
            let cl = light.cl.get(i).copied().unwrap_or(Vec3::ZERO);
            let c = match func {
                Builtin::Diffuse => cl * nd,
                Builtin::Specular => {
                    let h = (l + view[i]).normalize_or_zero();
                    // Integral exponents (80 for the default roughness) by multiplication, as
                    // the built-in shaders do.
                    cl * crate::shade::pow_unit(normal[i].dot(h), conv.exponent(rough[i].max(1e-4)))
                }
                _ => {
                    // phong(N, V, size): the reflection of the view direction against L.
                    let r = -view[i] - 2.0 * (-view[i]).dot(normal[i]) * normal[i];
                    cl * pow(r.dot(l).max(0.0), rough[i])
                }
            };
            add3(&mut out, i, c);
        }
    }
    m.put_num(dst, out, true);
    m.light_args = (normal, view, rough);
}

#[inline]
fn add3(out: &mut [f32], i: usize, c: Vec3) {
    if let Some(o) = out.get_mut(3 * i..3 * i + 3) {
        o[0] += c.x;
        o[1] += c.y;
        o[2] += c.z;
    }
}

/// Reads the `"name", value` option pairs after a lookup's fixed arguments (numbers at the
/// first point; string values, such as `"filter"`, in the second field).
fn lookup_options(m: &Machine, opts: &[Reg]) -> Vec<(String, f32, Option<Arc<str>>)> {
    let mut out = Vec::new();
    let mut k = 0;
    while k + 1 < opts.len() {
        if m.is_str(opts[k]) {
            let value = opts[k + 1];
            let text = m.is_str(value).then(|| m.arg_str(value));
            out.push((m.arg_str(opts[k]).to_string(), if text.is_some() { 0.0 } else { f(m, value, 0) }, text));
            k += 2;
        } else {
            k += 1;
        }
    }
    out
}

fn shadow(m: &mut Machine, dst: Reg, args: &[Reg], env: &mut Env) {
    // args: name, channel, P (or four points), options…
    let name = m.arg_str(args[0]);
    let p = args.get(2).copied().unwrap_or(0);
    let rest_start = if args.len() >= 6 && (3..6).all(|k| !m.is_str(args[k])) { 6 } else { 3 };
    let opts = lookup_options(m, args.get(rest_start..).unwrap_or(&[]));
    let get = |k: &str| opts.iter().find(|(n, _, _)| n == k).map(|&(_, v, _)| v);
    let width = get("width").unwrap_or(1.0);
    let options = crate::shadow::ShadowOptions {
        blur: get("blur").unwrap_or(0.0),
        samples: get("samples").unwrap_or(16.0),
        bias: get("bias"),
        width: [get("swidth").unwrap_or(width), get("twidth").unwrap_or(width)],
    };
    let w = m.reg_width(dst);
    let n = m.n();
    let mut out = m.out_buf(dst, true);
    let mut missing = false;
    // The shaded area: P's change over one grid step each way (zero on a one-point grid).
    let mut du = vec![Vec3::ZERO; n];
    let mut dv = vec![Vec3::ZERO; n];
    if !m.is_str(p) && m.reg_width(p) == 3 {
        diff_vec3(m, p, true, env, &mut du);
        diff_vec3(m, p, false, env, &mut dv);
    }
    for i in 0..n {
        let pt = fv3(m, p, i);
        let v = match env.lookups.shadow(&name, pt, [du[i], dv[i]], &options) {
            Some(v) => v,
            None => {
                missing = true;
                0.0
            }
        };
        out[i * w..i * w + w].fill(v);
    }
    if missing {
        env.warnings.push(format!("shadow(\"{name}\"): no such shadow map: unshadowed"));
    }
    m.put_num(dst, out, true);
}

/// `occlusion(mapname, P, N, samples, "blur", b, "sblur", b, "tblur", b, "bias", b, "samples",
/// n)`: the hidden share of the sky over an occlusion map of many depth views
/// ([`crate::occlusion`]). A map that cannot be had gives 0 (unhidden) and a warning.
fn occlusion(m: &mut Machine, dst: Reg, args: &[Reg], program: &Program, env: &mut Env) {
    let name = m.arg_str(args[0]);
    let (p, n_reg) = (args.get(1).copied().unwrap_or(0), args.get(2).copied().unwrap_or(0));
    let positional = args.get(3).map_or(0.0, |&r| f(m, r, 0));
    let opts = lookup_options(m, args.get(4..).unwrap_or(&[]));
    let get = |k: &str| opts.iter().find(|(n, _, _)| n == k).map(|&(_, v, _)| v).filter(|v| v.is_finite());
    // Aqsis reads only the "samples" option; a positive positional count stands in when the
    // option is absent.
    let samples = get("samples").or((positional > 0.0).then_some(positional)).unwrap_or(crate::occlusion::DEFAULT_SAMPLES);
    let blur = get("blur").unwrap_or(0.0);
    let options = crate::occlusion::OcclusionOptions { samples, blur: [get("sblur").unwrap_or(blur), get("tblur").unwrap_or(blur)], bias: get("bias") };
    let points: Vec<(Vec3, Vec3)> = (0..m.n()).map(|i| (fv3(m, p, i), fv3(m, n_reg, i))).collect();
    let mut values = vec![0.0f32; points.len()];
    if let Err(e) = env.lookups.occlusion(&name, &points, &options, &mut values) {
        values.fill(0.0);
        env.warnings.push(format!("occlusion(\"{name}\") in {}: {e}; unoccluded", program.file));
    }
    let w = m.reg_width(dst);
    let mut out = m.out_buf(dst, true);
    for (o, v) in out.chunks_mut(w.max(1)).zip(values) {
        o.fill(v);
    }
    m.put_num(dst, out, true);
}

fn lookup(m: &mut Machine, func: Builtin, dst: Reg, args: &[Reg], program: &Program, env: &mut Env) {
    let name = m.arg_str(args[0]);
    let first = f(m, args[1], 0).max(0.0) as usize;
    let w = m.reg_width(dst);
    let n = m.n();
    let mut out = m.out_buf(dst, true);
    let coords: Vec<Reg> = args[2..].iter().copied().take_while(|&r| !m.is_str(r)).collect();
    let opts = lookup_options(m, &args[2 + coords.len()..]);
    let get = |k: &str| opts.iter().find(|(n, _, _)| n == k).map(|&(_, v, _)| v).filter(|v| v.is_finite());
    let mut options = crate::texture::LookupOptions { first, fill: get("fill").unwrap_or(0.0), ..Default::default() };
    if let Some(b) = get("blur") {
        (options.sblur, options.tblur) = (b, b);
    }
    options.sblur = get("sblur").unwrap_or(options.sblur);
    options.tblur = get("tblur").unwrap_or(options.tblur);
    if let Some(wd) = get("width") {
        (options.swidth, options.twidth) = (wd, wd);
    }
    options.swidth = get("swidth").unwrap_or(options.swidth);
    options.twidth = get("twidth").unwrap_or(options.twidth);
    if let Some((_, _, Some(filter))) = opts.iter().find(|(k, _, _)| k == "filter") {
        match crate::texture::FilterKind::from_name(filter) {
            Some(kind) => options.filter = kind,
            None => env.warnings.push(format!("texture filter \"{filter}\": box and gaussian are supported; gaussian used")),
        }
    }
    // "samples" asks for stochastic sampling; the filters here are deterministic sums over
    // texels, so it is accepted and needs nothing.
    let result = match func {
        Builtin::Texture => {
            let footprints = texture_footprints(m, &coords, program, env);
            env.lookups.texture(&name, &options, &footprints, w, &mut out)
        }
        Builtin::Environment => {
            let directions = environment_directions(m, &coords, env);
            env.lookups.environment(&name, &options, &directions, w, &mut out)
        }
        _ => bump(m, &name, &options, &coords, program, env, w, &mut out),
    };
    if let Err(why) = result {
        out.fill(options.fill);
        let what = match func {
            Builtin::Texture => "texture",
            Builtin::Environment => "environment",
            _ => "bump",
        };
        env.warnings.push(format!("{what}(\"{name}\"): {why}: the lookup gives its fill value {}", options.fill));
    }
    if out.len() < n * w {
        out.resize(n * w, options.fill);
    }
    m.put_num(dst, out, true);
}

/// `bump(name[channel], N, dPds, dPdt, …)`: the change of `N` that tilts it as the surface
/// displaced along N by the map's value would tilt (Blinn's perturbation): with the map's slopes
/// Fs, Ft per unit s and t, ΔN = σ |N| / |dPds × dPdt| · (Fs (n̂ × dPdt) − Ft (n̂ × dPds)), σ the
/// sign of N · (dPds × dPdt), so either orientation tilts away from where the map rises. For
/// N = dPds × dPdt this is Blinn's formula; the |N| factor keeps `N + bump(…)` right whatever
/// N's length. The footprint (and the slopes' step) comes from the (s, t) or four-point
/// coordinates after dPdt, as texture()'s does.
#[allow(clippy::too_many_arguments)]
fn bump(m: &Machine, name: &str, options: &crate::texture::LookupOptions, coords: &[Reg], program: &Program, env: &Env, width: usize, out: &mut [f32]) -> Result<(), String> {
    let [normal, dpds, dpdt, rest @ ..] = coords else {
        return Err("bump() needs N, dPds and dPdt".to_string());
    };
    let footprints = texture_footprints(m, rest, program, env);
    let mut slopes = vec![[0.0; 2]; footprints.len()];
    env.lookups.texture_slopes(name, options, &footprints, &mut slopes)?;
    for (i, (slope, o)) in slopes.iter().zip(out.chunks_mut(width)).enumerate() {
        let (n, along_s, along_t) = (fv3(m, *normal, i), fv3(m, *dpds, i), fv3(m, *dpdt, i));
        let tangent_normal = along_s.cross(along_t);
        let (area, length) = (tangent_normal.length(), n.length());
        let change = if area > 0.0 && length > 0.0 {
            let unit = n / length;
            let sign = if n.dot(tangent_normal) < 0.0 { -1.0 } else { 1.0 };
            (slope[0] * unit.cross(along_t) - slope[1] * unit.cross(along_s)) * (sign * length / area)
        } else {
            Vec3::ZERO
        };
        for (o, c) in o.iter_mut().zip(change.to_array()) {
            *o = c;
        }
    }
    Ok(())
}

/// Each point's texture footprint: the four-point form's quadrilateral, or (s, t) (given, or
/// the globals) with its change over one grid step along u and along v.
fn texture_footprints(m: &Machine, coords: &[Reg], program: &Program, env: &Env) -> Vec<crate::texture::Footprint> {
    let n = m.n();
    if let [s1, t1, s2, t2, s3, t3, s4, t4, ..] = *coords {
        return (0..n)
            .map(|i| crate::texture::Footprint::from_corners([[f(m, s1, i), f(m, t1, i)], [f(m, s2, i), f(m, t2, i)], [f(m, s3, i), f(m, t3, i)], [f(m, s4, i), f(m, t4, i)]]))
            .collect();
    }
    let (s, t) = match *coords {
        [s, t, ..] => (Some(s), Some(t)),
        _ => (program.global(Global::s), program.global(Global::t)),
    };
    let mut steps = vec![0.0; 4 * n];
    let (su, rest) = steps.split_at_mut(n);
    let (sv, rest) = rest.split_at_mut(n);
    let (tu, tv) = rest.split_at_mut(n);
    if let Some(s) = s {
        diff_into(m, s, true, env, 1, su);
        diff_into(m, s, false, env, 1, sv);
    }
    if let Some(t) = t {
        diff_into(m, t, true, env, 1, tu);
        diff_into(m, t, false, env, 1, tv);
    }
    let at = |r: Option<Reg>, i: usize| r.map_or(0.0, |r| f(m, r, i));
    (0..n).map(|i| crate::texture::Footprint { st: [at(s, i), at(t, i)], a: [su[i], tu[i]], b: [sv[i], tv[i]] }).collect()
}

/// Each point's direction with its change along u and v (the four-direction form: the first
/// and its differences to the second and third).
fn environment_directions(m: &Machine, coords: &[Reg], env: &Env) -> Vec<[Vec3; 3]> {
    let n = m.n();
    let Some(&r) = coords.first() else { return vec![[Vec3::ZERO; 3]; n] };
    if let [r1, r2, r3, _, ..] = *coords {
        return (0..n)
            .map(|i| {
                let d = fv3(m, r1, i);
                [d, fv3(m, r2, i) - d, fv3(m, r3, i) - d]
            })
            .collect();
    }
    let mut du = vec![Vec3::ZERO; n];
    let mut dv = vec![Vec3::ZERO; n];
    diff_vec3(m, r, true, env, &mut du);
    diff_vec3(m, r, false, env, &mut dv);
    (0..n).map(|i| [fv3(m, r, i), du[i], dv[i]]).collect()
}

/// Message passing and queries: writes the value into `out` and returns 1 when found.
///
/// A parameter passed from another shader must have the output variable's type (RISpec: the
/// value is not converted); `attribute()`/`option()` answers fill the variable's width.
/// `out` is the output register and the variable it is stored into afterwards: a value not
/// found leaves the variable as it was (RISpec).
fn message(m: &mut Machine, func: Builtin, dst: Reg, name: Reg, out: Option<(Reg, Reg)>, env: &mut Env) {
    let (out, variable) = (out.map(|(o, _)| o), out.map(|(_, v)| v));
    use super::exec::PassedValue;
    let key = m.arg_str(name);
    let (found, exact) = match func {
        Builtin::RendererInfo => (
            match &*key {
                "renderer" => Some(PassedValue::Str("reyes-farm".to_string())),
                "version" => Some(PassedValue::Num(vec![0.0, 1.0, 0.0, 0.0], false)),
                "versionstring" => Some(PassedValue::Str(env!("CARGO_PKG_VERSION").to_string())),
                _ => None,
            },
            false,
        ),
        Builtin::MsgSurface => (env.passed.surface.and_then(|p| p.value(&key)), true),
        Builtin::MsgDisplacement => (env.passed.displacement.and_then(|p| p.value(&key)), true),
        Builtin::MsgLightsource => (m.light_param(&key), true),
        Builtin::MsgAtmosphere => {
            // The atmosphere runs after the surface and the lights: nothing to read yet.
            env.warnings.push(format!("atmosphere(\"{key}\"): the atmosphere shader runs after this one: returns 0"));
            (None, true)
        }
        Builtin::MsgIncident | Builtin::MsgOpposite => {
            let fname = if func == Builtin::MsgIncident { "incident" } else { "opposite" };
            env.warnings.push(format!("{fname}(\"{key}\"): interior and exterior volume shaders are not run: returns 0"));
            (None, true)
        }
        _ => {
            let found = (env.messages)(func, &key);
            // A `user:` name the scene did not set is the scene's own business (RISpec: 0);
            // another name is a RISpec or renderer option this renderer does not keep: say so.
            if found.is_none() && !key.starts_with("user:") {
                let fname = if func == Builtin::OptionQuery { "option" } else { "attribute" };
                env.warnings.push(format!("{fname}(\"{key}\"): not known to this renderer: returns 0"));
            }
            (found, false)
        }
    };
    answer(m, dst, found, exact, out.zip(variable));
}

/// Writes a query's answer (numbers, uniform or varying, or a string) into the output register
/// when its type fits (`exact`: the width must match; otherwise the answer may be wider), and 1
/// (written) or 0 into `dst`. `out` is the output register and the variable it is stored into
/// afterwards: an answer not written leaves the variable as it was (RISpec).
fn answer(m: &mut Machine, dst: Reg, found: Option<super::exec::PassedValue>, exact: bool, out: Option<(Reg, Reg)>) {
    use super::exec::PassedValue;
    let (out, variable) = (out.map(|(o, _)| o), out.map(|(_, v)| v));
    let ok = match (found, out) {
        (Some(PassedValue::Num(values, varying)), Some(o)) if !m.is_str(o) => {
            let w = m.reg_width(o);
            let per = if varying { values.len() / m.n().max(1) } else { values.len() };
            if per == w || (!exact && per > w) {
                let cnt = if varying { m.n() } else { 1 };
                let mut buf = m.out_buf(o, varying);
                for i in 0..cnt {
                    buf[i * w..i * w + w].copy_from_slice(&values[i * per..i * per + w]);
                }
                m.put_num(o, buf, varying);
                true
            } else {
                false
            }
        }
        (Some(PassedValue::Str(s)), Some(o)) if m.is_str(o) => {
            m.put_str(o, s);
            true
        }
        _ => false,
    };
    if !ok && let (Some(o), Some(v)) = (out, variable) {
        m.copy_reg(o, v);
    }
    let mut buf = m.out_buf(dst, false);
    buf[0] = f32::from(u8::from(ok));
    m.put_num(dst, buf, false);
}

/// `printf`/`format`: `%f %g %d %s %c %p %m` and `%%`, values at point `i`.
fn format_rsl(m: &Machine, args: &[Reg], i: usize) -> String {
    let fmt = m.arg_str(args[0]);
    let mut out = String::new();
    let mut next = 1;
    let mut chars = fmt.chars().peekable();
    while let Some(c) = chars.next() {
        if c != '%' {
            out.push(c);
            continue;
        }
        // Skip flags, width and precision.
        let mut spec = String::new();
        while let Some(&d) = chars.peek() {
            if d.is_ascii_digit() || matches!(d, '.' | '-' | '+' | ' ' | '#') {
                spec.push(d);
                chars.next();
            } else {
                break;
            }
        }
        let Some(conv) = chars.next() else { break };
        if conv == '%' {
            out.push('%');
            continue;
        }
        let Some(&r) = args.get(next) else {
            out.push('%');
            out.push(conv);
            continue;
        };
        next += 1;
        let precision = spec.split('.').nth(1).and_then(|p| p.parse::<usize>().ok());
        if m.is_str(r) {
            out.push_str(&m.arg_str(r));
            continue;
        }
        let w = m.reg_width(r);
        let (d, s) = m.arg(r);
        let vals: Vec<f32> = (0..w).map(|k| d.get(i * s + k).copied().unwrap_or(0.0)).collect();
        let text: Vec<String> = vals
            .iter()
            .map(|v| match (conv, precision) {
                ('d' | 'i', _) => format!("{}", *v as i64),
                (_, Some(p)) => format!("{v:.p$}"),
                _ => format!("{v}"),
            })
            .collect();
        out.push_str(&text.join(" "));
    }
    out
}
