//! The built-in surfaces' maps: `paintedplastic`'s `texturename` (its `Cs` times the texture at
//! (s, t)) and `shinymetal`'s (plus `Os * Cs * Kr * environment(texturename, D)`, with `D` the
//! reflected view direction in world space), as their RISpec source computes them.
//!
//! `plastic`'s colour enters only through `Cs * (Ka * ambient() + Kd * diffuse())`, so painting
//! `Cs` before the lighting is `paintedplastic`; the environment term is added after it.
//! Footprints are each point's change over one grid step, as `texture()` takes them.

use super::{Footprint, LookupOptions, Textures};
use crate::grid::Grid;
use crate::shade::{SurfaceKind, SurfaceShader};
use glam::{Mat4, Vec3};

/// Whether `surface` looks anything up.
pub fn uses_maps(surface: &SurfaceShader) -> bool {
    matches!(surface.kind, SurfaceKind::PaintedPlastic | SurfaceKind::ShinyMetal) && !surface.texture_name.is_empty()
}

/// Per-vertex change over one grid step along u (`du`) and v (`dv`): central inside, one-sided
/// at the edges (as the shading language's derivatives); along v inside each piece of a joined
/// grid (`block_rows` rows each, 0: one surface).
fn grid_steps<T: Copy + std::ops::Sub<Output = T> + std::ops::Mul<f32, Output = T>>(
    values: &[T],
    (row, rows, block_rows): (usize, usize, usize),
    zero: T,
    du: &mut Vec<T>,
    dv: &mut Vec<T>,
) {
    let n = values.len();
    du.clear();
    dv.clear();
    du.resize(n, zero);
    dv.resize(n, zero);
    if row * rows != n {
        return;
    }
    let block = if block_rows > 0 && rows % block_rows == 0 { block_rows } else { rows };
    for j in 0..rows {
        for i in 0..row {
            let k = j * row + i;
            if row > 1 {
                let (lo, hi) = (i.saturating_sub(1), (i + 1).min(row - 1));
                du[k] = (values[j * row + hi] - values[j * row + lo]) * (1.0 / (hi - lo) as f32);
            }
            if block > 1 {
                let (start, jb) = (j - j % block, j % block);
                let (lo, hi) = (start + jb.saturating_sub(1), start + (jb + 1).min(block - 1));
                dv[k] = (values[hi * row + i] - values[lo * row + i]) * (1.0 / (hi - lo) as f32);
            }
        }
    }
}

/// `paintedplastic`: multiplies the grid's `Cs` by the texture at (s, t). A map that cannot be
/// had leaves `Cs` as it is (the cache has warned, naming it).
pub fn paint_surface_colour(grid: &mut Grid, surface: &SurfaceShader, textures: &Textures) {
    if surface.kind != SurfaceKind::PaintedPlastic || surface.texture_name.is_empty() {
        return;
    }
    let n = grid.cs.len().min(grid.s.len()).min(grid.t.len());
    let shape = (grid.nu + 1, grid.nv + 1, grid.block_rows);
    let (mut su, mut sv, mut tu, mut tv) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    grid_steps(&grid.s[..n], shape, 0.0, &mut su, &mut sv);
    grid_steps(&grid.t[..n], shape, 0.0, &mut tu, &mut tv);
    let footprints: Vec<Footprint> = (0..n).map(|i| Footprint { st: [grid.s[i], grid.t[i]], a: [su[i], tu[i]], b: [sv[i], tv[i]] }).collect();
    let mut texels = vec![0.0; 3 * n];
    if textures.texture(&surface.texture_name, &LookupOptions::default(), &footprints, 3, &mut texels).is_err() {
        return;
    }
    for (cs, t) in grid.cs[..n].iter_mut().zip(texels.chunks_exact(3)) {
        *cs *= Vec3::new(t[0], t[1], t[2]);
    }
}

/// `shinymetal`: adds `Os * Cs * Kr * environment(texturename, D)` to `Ci`, with
/// `D = vtransform("world", reflect(normalize(I), faceforward(normalize(N), I)))`.
pub fn add_environment(grid: &mut Grid, surface: &SurfaceShader, textures: &Textures, camera_to_world: Mat4, orthographic: bool) {
    if surface.kind != SurfaceKind::ShinyMetal || surface.texture_name.is_empty() {
        return;
    }
    let n = grid.ci.len().min(grid.p.len()).min(grid.n.len()).min(grid.ng.len()).min(grid.cs.len()).min(grid.os.len());
    let directions: Vec<Vec3> = (0..n)
        .map(|i| {
            let view = if orthographic { Vec3::Z } else { grid.p[i].normalize_or_zero() };
            let normal = grid.n[i].normalize_or_zero();
            // faceforward(N, I): N turned to face against I (by the geometric normal's side).
            let nf = if grid.ng[i].dot(view) > 0.0 { -normal } else { normal };
            let reflected = view - 2.0 * view.dot(nf) * nf;
            camera_to_world.transform_vector3(reflected)
        })
        .collect();
    let (mut du, mut dv) = (Vec::new(), Vec::new());
    grid_steps(&directions, (grid.nu + 1, grid.nv + 1, grid.block_rows), Vec3::ZERO, &mut du, &mut dv);
    let lookups: Vec<[Vec3; 3]> = (0..n).map(|i| [directions[i], du[i], dv[i]]).collect();
    let mut env = vec![0.0; 3 * n];
    if textures.environment(&surface.texture_name, &LookupOptions::default(), &lookups, 3, &mut env).is_err() {
        return;
    }
    for i in 0..n {
        let e = Vec3::new(env[3 * i], env[3 * i + 1], env[3 * i + 2]);
        grid.ci[i] = crate::shade::bounded_radiance(grid.ci[i] + grid.os[i] * grid.cs[i] * surface.kr * e);
    }
}
