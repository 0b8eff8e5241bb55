//! Baking from shaders and reading the bakes back: `bake3d()` and `texture3d()` over point
//! clouds ([`crate::pointcloud`]), as PRMan names them and Aqsis 1.8 computes them.
//!
//! - `float bake3d(string file; string displaychannels; point P; normal N; ...)`: adds a point
//!   per running shading point to the frame's cloud `file`, with the values of the name/value
//!   pairs that follow (`"Cl", Cl`); returns 1 where a point was baked. `displaychannels` is
//!   read and ignored, as Aqsis ignores it (its example passes "rgba" and bakes `Cl`). Options
//!   among the pairs: `"coordsystem"` (the space P and N are stored in; "world" by default),
//!   `"radius"` (each point's disk; by default half the longer diagonal of the grid step, so
//!   neighbouring disks just overlap), `"radiusscale"` (multiplies it) and `"interpolate"` (1:
//!   one point per micropolygon at its corners' mean, its radius the farthest corner).
//! - `float texture3d(string file; point P; normal N; ...)`: the pairs name channels and the
//!   variables (output arguments) the blended values go into ([`crate::pointcloud::CloudIndex::lookup`]);
//!   returns 1 where looked up. A cloud that cannot be had, a channel it lacks or one of another
//!   width leaves the variable as it was, with a warning naming the shader and the file.
//! - `bake(string file; float s, t; value)`: a 2-D sample (s, t and the float or triple value)
//!   per running point into the frame's bake file `file` ([`crate::texture::bake`]).

use super::exec::{Env, Machine};
use super::ir::{Program, Reg};
use super::stdlib::{diff_vec3, f, fv3};
use crate::pointcloud::{Channel, FIXED};
use glam::{Mat4, Vec3};

/// Pair names of `texture3d` that are options, not channels (Aqsis ignores the brick-map ones).
pub fn is_texture3d_option(name: &str) -> bool {
    matches!(name, "coordsystem" | "filterradius" | "filterscale" | "maxdepth")
}

/// The matrix from camera space to `space` and the one for normals, or a warning.
fn to_space(env: &Env, space: &str, call: &str, program: &Program) -> Result<(Mat4, Mat4), String> {
    let to_camera = env.spaces.to_camera(space).ok_or_else(|| format!("{call} in {}: unknown coordinate system \"{space}\"", program.file))?;
    // Normals go by the inverse transpose of camera → space, i.e. the transpose of its inverse.
    Ok((to_camera.inverse(), to_camera.transpose()))
}

/// Point `i`'s `w` floats of register `r` (uniform registers give their one value).
fn values(m: &Machine, r: Reg, i: usize, w: usize) -> &[f32] {
    let (d, s) = m.arg(r);
    d.get(i * s..i * s + w).unwrap_or(&[])
}

/// `bake3d` (see the module docs). `dst` gets 1 where a point was baked, 0 elsewhere.
pub(super) fn bake3d(m: &mut Machine, dst: Reg, args: &[Reg], mask: &[bool], program: &Program, env: &mut Env) {
    let n = m.n();
    let mut result = m.out_buf(dst, true);
    let a = |i: usize| args.get(i).copied().unwrap_or(0);
    let file = m.arg_str(a(0));
    let call = format!("bake3d(\"{file}\")");
    let (p, nreg) = (a(2), a(3));
    let mut space = "world".to_string();
    let (mut radius, mut scale, mut interpolate) = (None, None, false);
    let mut channels = Vec::new();
    let mut regs = Vec::new();
    for pair in args.get(4..).unwrap_or(&[]).chunks(2) {
        let [name, value] = *pair else {
            env.warnings.push(format!("{call} in {}: a name without a value at the end is ignored", program.file));
            break;
        };
        if !m.is_str(name) {
            env.warnings.push(format!("{call} in {}: a parameter name is not a string; that pair is ignored", program.file));
            continue;
        }
        let key = m.arg_str(name);
        match (&*key, m.is_str(value)) {
            ("coordsystem", true) => space = m.arg_str(value).to_string(),
            ("radius", false) => radius = Some(value),
            ("radiusscale", false) => scale = Some(value),
            ("interpolate", false) => interpolate = f(m, value, 0) != 0.0,
            (_, true) => env.warnings.push(format!("{call} in {}: \"{key}\" is a string: only numbers are baked", program.file)),
            (_, false) => {
                channels.push(Channel { name: key.to_string(), width: m.reg_width(value) as u32 });
                regs.push(value);
            }
        }
    }
    let (to_space, normal_to_space) = match to_space(env, &space, &call, program) {
        Ok(t) => t,
        Err(e) => {
            env.warnings.push(format!("{e}; nothing baked"));
            m.put_num(dst, result, true);
            return;
        }
    };
    let stride = FIXED + channels.iter().map(|c| c.width as usize).sum::<usize>();
    let mut data = Vec::new();
    let push = |m: &Machine, data: &mut Vec<f32>, pos: Vec3, normal: Vec3, r: f32, corners: &[usize]| {
        let pos = to_space.transform_point3(pos);
        let normal = normal_to_space.transform_vector3(normal);
        data.extend_from_slice(&pos.to_array());
        data.extend_from_slice(&normal.to_array());
        data.push(r);
        for (c, &reg) in channels.iter().zip(&regs) {
            let w = c.width as usize;
            let start = data.len();
            data.resize(start + w, 0.0);
            for &i in corners {
                for (o, v) in data[start..].iter_mut().zip(values(m, reg, i, w)) {
                    *o += v / corners.len() as f32;
                }
            }
        }
    };
    let scaled = |m: &Machine, r: f32, i: usize| scale.map_or(r, |s| r * f(m, s, i));
    if interpolate {
        // One point per micropolygon: the mean of its four corners (Aqsis's rule); differences
        // never cross from one piece of a joined grid to the next.
        let (row, rows, block) = (env.topology.row, env.topology.rows, env.topology.block_rows);
        for iv in 0..rows.saturating_sub(1) {
            if block > 0 && (iv + 1) % block == 0 {
                continue;
            }
            for iu in 0..row.saturating_sub(1) {
                let i = iv * row + iu;
                if !mask.get(i).copied().unwrap_or(false) {
                    continue;
                }
                let corners = [i, i + 1, i + row, i + row + 1];
                let mean = corners.iter().map(|&c| fv3(m, p, c)).sum::<Vec3>() / 4.0;
                let normal = corners.iter().map(|&c| fv3(m, nreg, c)).sum::<Vec3>() / 4.0;
                let r = match radius {
                    Some(r) => f(m, r, i),
                    None => corners.iter().map(|&c| (fv3(m, p, c) - mean).length()).fold(0.0, f32::max),
                };
                push(m, &mut data, mean, normal, scaled(m, r, i), &corners);
                result[i] = 1.0;
            }
        }
    } else {
        let mut du = vec![Vec3::ZERO; n];
        let mut dv = vec![Vec3::ZERO; n];
        if radius.is_none() {
            diff_vec3(m, p, true, env, &mut du);
            diff_vec3(m, p, false, env, &mut dv);
        }
        for i in 0..n {
            if !mask.get(i).copied().unwrap_or(false) {
                continue;
            }
            // Half the distance to the farther diagonal neighbour: the disks just overlap.
            let r = match radius {
                Some(r) => f(m, r, i),
                None => 0.5 * (du[i] + dv[i]).length().max((du[i] - dv[i]).length()),
            };
            push(m, &mut data, fv3(m, p, i), fv3(m, nreg, i), scaled(m, r, i), &[i]);
            result[i] = 1.0;
        }
    }
    debug_assert_eq!(data.len() % stride, 0);
    if let Err(e) = env.lookups.bake3d(&file, channels, data) {
        env.warnings.push(format!("{e} (in {}); nothing baked", program.file));
        result.fill(0.0);
    }
    m.put_num(dst, result, true);
}

/// `bake(file, s, t, value)`: one 2-D sample per running point ([`crate::texture::bake`]).
pub(super) fn bake_2d(m: &mut Machine, args: &[Reg], mask: &[bool], program: &Program, env: &mut Env) {
    let a = |i: usize| args.get(i).copied().unwrap_or(0);
    let file = m.arg_str(a(0));
    let (s, t, value) = (a(1), a(2), a(3));
    if m.is_str(value) {
        env.warnings.push(format!("bake(\"{file}\") in {}: the value is a string: nothing baked", program.file));
        return;
    }
    let w = m.reg_width(value).max(1);
    let mut data = Vec::new();
    for i in (0..m.n()).filter(|&i| mask.get(i).copied().unwrap_or(false)) {
        data.push(f(m, s, i));
        data.push(f(m, t, i));
        let start = data.len();
        data.resize(start + w, 0.0);
        for (o, v) in data[start..].iter_mut().zip(values(m, value, i, w)) {
            *o = *v;
        }
    }
    if let Err(e) = env.lookups.bake_2d(&file, w, data) {
        env.warnings.push(format!("{e} (in {})", program.file));
    }
}

/// `texture3d` (see the module docs). `outs` holds one register per name/value pair, in order:
/// the output a channel's values go into (stored back into the variable by the compiler).
pub(super) fn texture3d(m: &mut Machine, dst: Reg, args: &[Reg], outs: &[Reg], mask: &[bool], program: &Program, env: &mut Env) {
    let n = m.n();
    let mut result = m.out_buf(dst, true);
    let a = |i: usize| args.get(i).copied().unwrap_or(0);
    let name = m.arg_str(a(0));
    let call = format!("texture3d(\"{name}\")");
    let (p, nreg) = (a(1), a(2));
    // Each output starts as its variable's value: what is not looked up is left as it was.
    let mut space = "world".to_string();
    let mut wanted = Vec::new();
    for (k, pair) in args.get(3..).unwrap_or(&[]).chunks(2).enumerate() {
        let [key, value] = *pair else { break };
        let Some(&out) = outs.get(k) else { break };
        let w = m.reg_width(value);
        if !m.is_str(value) {
            let mut buf = vec![0.0; w * n];
            for i in 0..n {
                for (o, v) in buf[i * w..(i + 1) * w].iter_mut().zip(values(m, value, i, w)) {
                    *o = *v;
                }
            }
            m.put_num(out, buf, true);
        } else {
            m.copy_reg(out, value);
        }
        if !m.is_str(key) {
            env.warnings.push(format!("{call} in {}: a parameter name is not a string; that pair is ignored", program.file));
            continue;
        }
        let key = m.arg_str(key);
        if is_texture3d_option(&key) {
            if &*key == "coordsystem" && m.is_str(value) {
                space = m.arg_str(value).to_string();
            }
            continue;
        }
        if m.is_str(value) {
            env.warnings.push(format!("{call} in {}: \"{key}\" is a string: only numbers are read", program.file));
            continue;
        }
        wanted.push((key, out, w));
    }
    if wanted.is_empty() {
        m.put_num(dst, result, true);
        return;
    }
    let cloud = match env.lookups.point_cloud(&name) {
        Ok(c) => c,
        Err(e) => {
            env.warnings.push(format!("{call} in {}: {e}; its outputs are left as they were", program.file));
            m.put_num(dst, result, true);
            return;
        }
    };
    let (to_space, normal_to_space) = match to_space(env, &space, &call, program) {
        Ok(t) => t,
        Err(e) => {
            env.warnings.push(format!("{e}; its outputs are left as they were"));
            m.put_num(dst, result, true);
            return;
        }
    };
    // The channels the file has at the width of their variable.
    let mut found = Vec::new();
    for (key, out, w) in wanted {
        match cloud.cloud.channel(&key) {
            Some((offset, width)) if width == w => found.push((offset, width, out)),
            Some((_, width)) => env.warnings.push(format!("{call} in {}: channel \"{key}\" is {width} floats wide, its variable {w}; left as it was", program.file)),
            None => {
                let have: Vec<&str> = cloud.cloud.channels.iter().map(|c| c.name.as_str()).collect();
                env.warnings.push(format!("{call} in {}: the file has no channel \"{key}\" (it has: {}); left as it was", program.file, have.join(", ")));
            }
        }
    }
    if found.is_empty() {
        m.put_num(dst, result, true);
        return;
    }
    let layout: Vec<(usize, usize)> = found.iter().map(|&(o, w, _)| (o, w)).collect();
    let total: usize = layout.iter().map(|&(_, w)| w).sum();
    let mut blended = vec![0.0; total * n];
    for i in 0..n {
        if !mask.get(i).copied().unwrap_or(false) {
            continue;
        }
        let pos = to_space.transform_point3(fv3(m, p, i));
        let normal = normal_to_space.transform_vector3(fv3(m, nreg, i));
        cloud.lookup(pos, normal, &layout, &mut blended[i * total..(i + 1) * total]);
        result[i] = 1.0;
    }
    let mut at = 0;
    for (_, w, out) in found {
        // The output holds its variable's values (varying, set above); overwrite what was looked up.
        let mut buf = m.arg(out).0.to_vec();
        buf.resize(w * n, 0.0);
        for i in (0..n).filter(|&i| result[i] != 0.0) {
            buf[i * w..(i + 1) * w].copy_from_slice(&blended[i * total + at..i * total + at + w]);
        }
        m.put_num(out, buf, true);
        at += w;
    }
    m.put_num(dst, result, true);
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests;
