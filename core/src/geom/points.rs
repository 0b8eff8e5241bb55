//! `Points` (RISpec §5.6): each point a disk of its width parallel to the image plane (so it
//! projects to a circle of the width's diameter at its depth, as PRMan's and Aqsis's points
//! do; a disk turned toward the eye would grow by 1/cos of its angle off the view axis), drawn
//! as a hexagon of the disk's area and shaded with its normal toward the eye. A set of points is one shared array (position, width, variables per point)
//! split into runs of consecutive points; a run small enough for one grid is diced into a
//! single grid of two trapezoids per point, joined to the next point's by micropolygons of zero
//! area (which hold no sample). So a million points make about twenty thousand grids, not a
//! million, and the memory is the point data itself.

use super::primvar::{self, ClassCounts, Lookup, PrimVar, VarRole};
use super::{BuildCtx, GeomError};
use crate::attrs::Attributes;
use crate::camera::Camera;
use crate::grid::{Grid, GridVar};
use crate::math::Bound3;
use crate::rib::request::{Class, ParamList};
use glam::Vec3;
use serde::{Deserialize, Serialize};

/// Grid rows per point: bottom edge, middle, top edge, and two rows joining it to the next.
const ROWS_PER_POINT: usize = 5;

/// Hexagon circumradius over disk radius for equal areas: `sqrt(π / (3√3/2))`.
const HEX_RADIUS: f32 = 1.099_571_5;

/// A `Points` request in camera space.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PointSet {
    /// Centres.
    pub positions: Vec<Vec3>,
    /// Diameters in camera space: one per point, or a single one for all.
    pub widths: Vec<f32>,
    /// Primitive variables (one value per point, or one for all).
    pub vars: Vec<PrimVar>,
    /// Perspective projection (disks face the eye point) rather than orthographic (they face −z).
    pub perspective: bool,
}

/// Builds a `Points` request, or `None` without points, its points ordered along the screen
/// ([`PointSet::screen_order`]).
pub fn build(params: &ParamList, ctx: &BuildCtx<'_>) -> Result<Option<PointSet>, GeomError> {
    Ok(build_in_scene_order(params, ctx)?.map(|mut set| {
        let order = set.screen_order();
        set.permute(&order);
        set
    }))
}

/// Builds a `Points` request keeping the scene's order of points: a moving set's later motion
/// keys take the first key's screen order ([`PointSet::permute`]), so that point `i` is the
/// same point at every key.
pub fn build_in_scene_order(params: &ParamList, ctx: &BuildCtx<'_>) -> Result<Option<PointSet>, GeomError> {
    let n = primvar::position_count(params)?;
    if n == 0 {
        return Ok(None);
    }
    let counts = ClassCounts { uniform: 1, varying: n, vertex: n, facevarying: n };
    let mut positions = primvar::positions(params, n, None)?;
    let m = ctx.object_to_camera;
    // Under a Perspective in the transform stack each point's width scales with its own depth.
    let local_scales: Option<Vec<f32>> = crate::math::is_projective(&m).then(|| positions.iter().map(|&p| crate::math::local_scale(&m, p)).collect());
    primvar::to_camera(&mut positions, &m)?;
    let mut vars = primvar::collect(params, &counts, &m)?;
    let scale = crate::math::local_scale(&m, Vec3::ZERO);
    let widths: Vec<f32> = match (vars.iter().find(|v| v.name == "width" && v.width == 1), vars.iter().find(|v| v.name == "constantwidth" && v.width == 1)) {
        (Some(w), _) if matches!(w.class, Class::Constant | Class::Uniform) => vec![w.values.first().copied().unwrap_or(1.0)],
        (Some(w), _) => w.values.clone(),
        (None, Some(c)) => vec![c.values.first().copied().unwrap_or(1.0)],
        (None, None) => vec![1.0],
    };
    let widths: Vec<f32> = match local_scales {
        Some(scales) => scales.iter().enumerate().map(|(i, k)| (widths[i.min(widths.len() - 1)] * k).max(0.0)).collect(),
        None => widths.into_iter().map(|w| (w * scale).max(0.0)).collect(),
    };
    primvar::check_finite("width", &widths)?;
    vars.retain(|v| v.name != "width" && v.name != "constantwidth");
    let perspective = ctx.camera.is_none_or(Camera::is_perspective);
    Ok(Some(PointSet { positions, widths, vars, perspective }))
}

/// Interleaves the low 16 bits of `x` and `y` (a Morton code).
fn morton(x: u32, y: u32) -> u64 {
    let spread = |v: u32| {
        let mut v = u64::from(v & 0xffff);
        v = (v | (v << 8)) & 0x00ff_00ff;
        v = (v | (v << 4)) & 0x0f0f_0f0f;
        v = (v | (v << 2)) & 0x3333_3333;
        (v | (v << 1)) & 0x5555_5555
    };
    spread(x) | (spread(y) << 1)
}

impl PointSet {
    /// Number of points.
    pub fn len(&self) -> usize {
        self.positions.len()
    }
    /// True without points.
    pub fn is_empty(&self) -> bool {
        self.positions.is_empty()
    }
    #[inline]
    fn width(&self, i: usize) -> f32 {
        if self.widths.len() == 1 { self.widths[0] } else { self.widths.get(i).copied().unwrap_or(0.0) }
    }
    /// The order of the points along a Morton curve of their screen position (indices into
    /// the set), so that a run of consecutive points (one grid) is compact on screen: otherwise
    /// a run of scattered points has a bound covering the frame, and its grid is sampled (or
    /// forwarded) everywhere. A deterministic function of the data (ties keep the scene's order).
    pub fn screen_order(&self) -> Vec<usize> {
        let screen = |p: Vec3| if self.perspective && p.z > 0.0 { (p.x / p.z, p.y / p.z) } else { (p.x, p.y) };
        let pts: Vec<(f32, f32)> = self.positions.iter().map(|&p| screen(p)).collect();
        let finite = pts.iter().filter(|p| p.0.is_finite() && p.1.is_finite());
        let (mut lo, mut hi) = ((f32::INFINITY, f32::INFINITY), (f32::NEG_INFINITY, f32::NEG_INFINITY));
        for p in finite {
            lo = (lo.0.min(p.0), lo.1.min(p.1));
            hi = (hi.0.max(p.0), hi.1.max(p.1));
        }
        let quant = |v: f32, a: f32, b: f32| if v.is_finite() && b > a { (((v - a) / (b - a)).clamp(0.0, 1.0) * 65535.0) as u32 } else { 0 };
        let mut order: Vec<(u64, u32)> = pts.iter().enumerate().map(|(i, p)| (morton(quant(p.0, lo.0, hi.0), quant(p.1, lo.1, hi.1)), i as u32)).collect();
        order.sort_unstable();
        order.iter().map(|&(_, i)| i as usize).collect()
    }

    /// Reorders the points: point `k` becomes the old point `perm[k]` (with its width and
    /// per-point variables). `perm` is a permutation of `0..len()` (from
    /// [`PointSet::screen_order`], of this set or of another motion key of it).
    pub fn permute(&mut self, perm: &[usize]) {
        // (Callers pass a permutation of this set's length; a stray index would give a NaN point,
        // which dicing drops, rather than a panic.)
        self.positions = perm.iter().map(|&i| self.positions.get(i).copied().unwrap_or(Vec3::NAN)).collect();
        if self.widths.len() > 1 {
            self.widths = perm.iter().map(|&i| self.widths.get(i).copied().unwrap_or(0.0)).collect();
        }
        for var in self.vars.iter_mut().filter(|v| !matches!(v.class, Class::Constant | Class::Uniform)) {
            let w = var.width as usize;
            let mut values = Vec::with_capacity(var.values.len());
            for &i in perm {
                values.extend_from_slice(var.values.get(i * w..(i + 1) * w).unwrap_or(&[]));
            }
            var.values = values;
        }
    }

    /// Most points one grid of `max_grid` micropolygons holds (at least one).
    pub fn per_grid(max_grid: u32) -> u32 {
        ((max_grid as usize + 3) / ROWS_PER_POINT).max(1) as u32
    }
    /// Micropolygons along v of a grid of `count` points (one along u).
    pub fn grid_rows(count: u32) -> u32 {
        (ROWS_PER_POINT as u32 * count.max(1)).saturating_sub(3)
    }
    /// Bound of points `first..first+count` with their hexagons.
    pub fn bound(&self, first: usize, count: usize) -> Bound3 {
        let mut b = Bound3::EMPTY;
        let mut r = 0.0f32;
        for i in first..(first + count).min(self.len()) {
            b.extend(self.positions[i]);
            r = r.max(self.width(i));
        }
        if b.is_empty() { b } else { b.grown(0.5 * HEX_RADIUS * r) }
    }

    /// Dices points `first..first+count` into one grid (one micropolygon across, five rows per
    /// point): positions, normals toward the eye, defaults from `attrs`, per-point variables.
    pub fn dice(&self, first: usize, count: usize, attrs: &Attributes, grid: &mut Grid) {
        let count = count.min(self.len().saturating_sub(first)).max(1);
        let nv = Self::grid_rows(count as u32) as usize;
        grid.reset(1, nv);
        // Hexagon rows (x offsets of the two vertices, y) in units of the circumradius.
        const HALF_H: f32 = 0.866_025_4;
        const ROWS: [(f32, f32); 3] = [(0.5, -HALF_H), (1.0, 0.0), (0.5, HALF_H)];
        for k in 0..count {
            let i = (first + k).min(self.len() - 1);
            let c = self.positions[i];
            let r = 0.5 * HEX_RADIUS * self.width(i);
            let toward = if self.perspective { -c } else { Vec3::NEG_Z };
            let e = if toward.length_squared() > 0.0 && toward.is_finite() { toward.normalize() } else { Vec3::NEG_Z };
            // The disk lies in the plane z = c.z, right × up = -z (toward the image plane),
            // as a disk on the view axis was before.
            let (right, up) = (Vec3::NEG_X, Vec3::Y);
            let (dx, dy) = (right * r, up * r);
            let base = k * ROWS_PER_POINT * 2;
            for (row, (x, y)) in ROWS.iter().enumerate() {
                for (side, sign) in [-1.0f32, 1.0].iter().enumerate() {
                    let j = base + row * 2 + side;
                    grid.p[j] = c + dx * (sign * x) + dy * *y;
                    grid.u[j] = 0.5 + 0.5 * sign * x;
                    grid.v[j] = 0.5 + 0.5 * y;
                }
            }
            let rows_end = if k + 1 < count { base + ROWS_PER_POINT * 2 } else { base + 6 };
            for j in base..rows_end {
                grid.ng[j] = e;
                grid.dpdu[j] = right;
                grid.dpdv[j] = up;
            }
        }
        // Joining rows: the top-left corner twice, then the next point's bottom-left twice, copied
        // so that every micropolygon between them is exactly a line, holding no sample.
        for k in 0..count.saturating_sub(1) {
            let base = k * ROWS_PER_POINT * 2;
            let (top_left, next_bottom_left) = (grid.p[base + 4], grid.p[base + 10]);
            for (j, p) in [(base + 6, top_left), (base + 7, top_left), (base + 8, next_bottom_left), (base + 9, next_bottom_left)] {
                grid.p[j] = p;
                grid.u[j] = 0.0;
                grid.v[j] = 0.0;
            }
        }
        primvar::fill_grid(&[], &|_| Lookup::Single(0), attrs, grid);
        self.fill_vars(first, count, grid);
    }

    /// Per-point values of the primitive variables onto the grid.
    fn fill_vars(&self, first: usize, count: usize, grid: &mut Grid) {
        let len = grid.len();
        let point_of = |j: usize| (j / (ROWS_PER_POINT * 2)).min(count - 1);
        for var in &self.vars {
            let w = var.width as usize;
            let index = |j: usize| match var.class {
                Class::Constant | Class::Uniform => 0,
                _ => first + point_of(j),
            };
            let value = |j: usize, c: usize| var.values.get(index(j) * w + c).copied().unwrap_or(0.0);
            match var.role {
                VarRole::Cs | VarRole::Os | VarRole::N => {
                    for j in 0..len {
                        let x = Vec3::new(value(j, 0), value(j, 1), value(j, 2));
                        match var.role {
                            VarRole::Cs => grid.cs[j] = x,
                            VarRole::Os => grid.os[j] = x,
                            _ if x.length_squared() > 0.0 && x.is_finite() => grid.n[j] = x,
                            _ => {}
                        }
                    }
                }
                VarRole::S => (0..len).for_each(|j| grid.s[j] = value(j, 0)),
                VarRole::T => (0..len).for_each(|j| grid.t[j] = value(j, 0)),
                VarRole::St => {
                    for j in 0..len {
                        grid.s[j] = value(j, 0);
                        grid.t[j] = value(j, 1);
                    }
                }
                VarRole::User => {
                    let mut values = Vec::with_capacity(len * w);
                    for j in 0..len {
                        for c in 0..w {
                            values.push(value(j, c));
                        }
                    }
                    grid.vars.push(GridVar { name: var.name.clone(), width: w, values });
                }
            }
        }
    }

    /// Points `first..first+count` as a standalone set (for the wire).
    pub fn extract(&self, first: u32, count: u32) -> PointSet {
        let (f, n) = (first as usize, count as usize);
        let vars = self
            .vars
            .iter()
            .map(|v| match v.class {
                Class::Constant | Class::Uniform => v.clone(),
                _ => {
                    let w = v.width as usize;
                    PrimVar { values: v.values[f * w..(f + n) * w].to_vec(), ..v.clone() }
                }
            })
            .collect();
        PointSet {
            positions: self.positions[f..f + n].to_vec(),
            widths: if self.widths.len() == 1 { self.widths.clone() } else { self.widths[f..f + n].to_vec() },
            vars,
            perspective: self.perspective,
        }
    }
}

#[cfg(test)]
#[path = "points_tests.rs"]
mod tests;
