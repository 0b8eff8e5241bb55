//! `Blobby`: implicit surfaces of blended ellipsoids and segments (RISpec 3.2 / PRMan app
//! note 31), polygonized region by region as the renderer splits it (see below).
//!
//! The code array is read as RISpec gives it: leaves `1000` constant (float index), `1001`
//! ellipsoid (index of a 16-float matrix taking the unit sphere to the blob), `1002` segment
//! (index of 23 floats: start, end, radius, matrix), `1003` repelling plane (string index of a
//! depth map, float index of its A B C D); operators `0` add, `1` multiply, `2` max, `3` min (each `count` then `count`
//! operands), `4` subtract, `5` divide (two operands), `6` negate, `7` identity (one operand).
//! Every instruction, leaf or operator, is numbered in order and operands name earlier ones; the
//! field is the last instruction's value (the sum of all leaves when there is no operator).
//!
//! Each ellipsoid or segment contributes `(1 - r²)³` inside its unit sphere (r measured in blob
//! space; for a segment, from the nearest point of the segment, divided by the radius), 0
//! outside. The surface is the level `THRESHOLD` = 0.421875 = (1 - 0.5²)³, where a lone blob's
//! surface is its matrix's sphere of radius 0.5 — the level Aqsis draws, against whose images
//! the suite is scored. Division by zero gives 0 (no infinite field).
//!
//! A repelling plane is the object-space plane z = 0 with the blobs on its z < 0 side: at
//! height `h = -z` it adds `(D·bump(h/C) - B/h)·(1 - ease(h/A))` below `h = A` and nothing above,
//! `bump` the degree-6 polynomial rising from 0 at 0 to 1 at 1 and back to 0 at 2 with two
//! vanishing derivatives at both ends, `ease` the smoothstep from 0 to 1 over [0, 1], `h` clamped
//! to 1e-6 (so the far side of the plane is strongly negative): blobs are flattened against it and
//! cut off by it, as PRMan's app note describes and Aqsis draws it. The depth map it names (a
//! height field over the plane) is not read: the plane is flat, which is also what Aqsis draws
//! when the map is missing, and a scene that names one gets a warning. The plane only shapes
//! the other leaves (it has no support of its own), so it is evaluated wherever they reach.
//!
//! Polygonization is lazy, REYES-style. The build decodes the program and fixes one lattice for
//! the whole Blobby: its cell is about `2·√ShadingRate` pixels on screen (the blob's projected
//! bound decides, from 8 to [`MAX_CELLS_PER_AXIS`] cells along its longest side; 128 when the
//! bound is not wholly in front of the camera), walked in blocks of [`BLOCK`]³ cells. The
//! primitive is a [`Region`] of blocks over the shared [`BlobbySet`] (`Shape::Blobby`), with the
//! leaves whose support (plus a cell, for the gradient's reach) meets it. Its bound is those
//! leaves' blocks within the region. Splitting halves the region along its longest side and
//! drops halves no leaf reaches; a region of at most [`DICE_BLOCKS`] blocks splits into its own
//! cells' triangles, a small temporary mesh that takes the polygon path (bound, split, dice,
//! bucket filing) and is freed once its pieces are sampled. So memory is the regions in flight,
//! not the whole surface, and 10,000 small blobs cost about what their area costs.
//!
//! Marching tetrahedra: six per cube, split along the same diagonal everywhere, on the one
//! global lattice, each block evaluated with only the leaves listed in it: a cell's triangles
//! are the same whichever region holds it, and neighbouring regions put the same vertices on
//! their shared faces (no cracks). Vertices sit on lattice edges (linear interpolation of the
//! field), shared between the triangles around them; normals are the field's gradient (central
//! differences), vertex variables (one value per leaf) are blended by the leaves' field values.
//!
//! On the wire (farm junk) a region carries a copy of the set cut down to the leaves reaching
//! it ([`BlobbySet::extract`]), not the whole program.

use super::{BuildCtx, GeomError, Shape, polygon, polygon::PolyMesh};
use crate::math::Bound3;
use crate::rib::request::{Class, Decl, Param, ParamList, ParamValue, Type};
use glam::{Mat4, Vec3};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::sync::Arc;

/// The field level drawn as the surface (see the module doc).
pub const THRESHOLD: f32 = 0.421875;

/// Cells along a block's side: the unit of sparse evaluation.
pub const BLOCK: usize = 8;

/// Most lattice cells along any side (bounds memory and time whatever the screen size).
pub const MAX_CELLS_PER_AXIS: usize = 512;

/// Cells along the longest side when the bound is not wholly in front of the camera.
const UNPROJECTED_CELLS: usize = 128;

/// One instruction of the field program.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
enum Op {
    Constant(f32),
    /// Object → blob space.
    Ellipsoid {
        to_blob: Mat4,
    },
    /// Object → blob space; the segment and radius are in blob space.
    Segment {
        to_blob: Mat4,
        start: Vec3,
        end: Vec3,
        radius: f32,
    },
    /// A repelling plane's A B C D (see the module doc), and the string index of the depth map
    /// it names (not read).
    Plane {
        reach: f32,
        repel: f32,
        bump_height: f32,
        bump_scale: f32,
        depth_map: i32,
    },
    /// A dynamic blob op (opcode 9000, a plug-in's field): never loaded, its value is 0. `name`
    /// is the string index of the plug-in's name.
    Refused {
        name: i32,
    },
    Add(Vec<usize>),
    Multiply(Vec<usize>),
    Max(Vec<usize>),
    Min(Vec<usize>),
    Subtract(usize, usize),
    Divide(usize, usize),
    Negate(usize),
    Identity(usize),
}

/// A decoded Blobby: its program and, per geometric leaf, where it is and which instruction it is.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
struct Program {
    ops: Vec<Op>,
    /// Instruction index of each leaf, in leaf order (the order of vertex values).
    leaves: Vec<usize>,
    /// Object-space bound of each geometric leaf's support (`None` for constants).
    supports: Vec<Option<(Vec3, Vec3)>>,
    /// Instruction indices of the leaves evaluated everywhere (constants, planes): listed once
    /// so that a point's field costs what reaches it, not the length of the program.
    globals: Vec<usize>,
    /// True when the field is the plain sum of the leaves (no operator, or one final add of
    /// every leaf once): evaluated by summing only the leaves that reach a point.
    sum_only: bool,
}

fn invalid(what: String) -> GeomError {
    GeomError::Invalid(format!("Blobby: {what}"))
}

/// True for the instructions that are leaves (take no operands). A refused dynamic blob op is
/// one too: it stands for a plug-in's field, and `nleaf` and the per-leaf variables count it
/// (AIR's examples do); its field is 0.
fn is_leaf(op: &Op) -> bool {
    matches!(op, Op::Constant(_) | Op::Ellipsoid { .. } | Op::Segment { .. } | Op::Plane { .. } | Op::Refused { .. })
}

/// True for the leaves evaluated everywhere, not only within a support: constants and planes.
fn is_global(op: &Op) -> bool {
    matches!(op, Op::Constant(_) | Op::Plane { .. })
}

/// True for the instructions that combine earlier ones.
fn is_operator(op: &Op) -> bool {
    !is_leaf(op)
}

/// A repelling plane's value at object-space `p` (see the module doc).
fn repulsion(p: Vec3, reach: f32, repel: f32, bump_scale: f32, bump_height: f32) -> f32 {
    let h = -p.z;
    if h >= reach {
        return 0.0;
    }
    let h = h.max(1e-6);
    let bump = |r: f32| if r <= 0.0 || r >= 2.0 { 0.0 } else { (((6.0 - r) * r - 12.0) * r + 8.0) * r * r * r };
    let ease = |r: f32| {
        if r <= 0.0 {
            0.0
        } else if r >= 1.0 {
            1.0
        } else {
            r * r * (3.0 - 2.0 * r)
        }
    };
    (bump_height * bump(h / bump_scale) - repel / h) * (1.0 - ease(h / reach))
}

/// What of a Blobby the renderer draws otherwise than asked, one message each (the scene
/// builder reports them at the request's location): depth maps of repelling planes, dynamic
/// blob ops, mpoint variables. A program that does not decode has none: `build` reports it.
pub fn notes(nleaf: i32, code: &[i32], floats: &[f32], strings: &[String], params: &ParamList) -> Vec<String> {
    let string = |i: i32| usize::try_from(i).ok().and_then(|i| strings.get(i)).filter(|s| !s.is_empty());
    let mut notes = Vec::new();
    for op in decode(nleaf, code, floats).map(|prog| prog.ops).unwrap_or_default() {
        match op {
            Op::Plane { depth_map, .. } => {
                if let Some(map) = string(depth_map) {
                    notes.push(format!("Blobby repelling plane: its depth map \"{map}\" is not read; the flat plane z = 0 is used"));
                }
            }
            Op::Refused { name } => {
                let name = string(name).map_or("?", String::as_str);
                notes.push(format!("Blobby dynamic blob op \"{name}\" (opcode 9000) would load native code: refused, its field is 0"));
            }
            _ => {}
        }
    }
    for p in params.0.iter().filter(|p| matches!(p.decl, Some(d) if d.ty == Type::MPoint)) {
        notes.push(format!("Blobby: \"{}\" is an mpoint (per-blob reference frames are not implemented); ignored", p.name));
    }
    notes
}

fn decode(nleaf: i32, code: &[i32], floats: &[f32]) -> Result<Program, GeomError> {
    let mut ops: Vec<Op> = Vec::new();
    let mut leaves = Vec::new();
    let mut pc = 0usize;
    let next = |pc: &mut usize, what: &str| -> Result<i32, GeomError> {
        let v = code.get(*pc).copied().ok_or_else(|| invalid(format!("code array ends inside an instruction ({what})")))?;
        *pc += 1;
        Ok(v)
    };
    let float_block = |index: i32, len: usize, what: &str| -> Result<&[f32], GeomError> {
        let start = usize::try_from(index).map_err(|_| invalid(format!("{what}: negative float index {index}")))?;
        let block = floats.get(start..start + len).ok_or_else(|| invalid(format!("{what}: floats {start}..{} past the {} given", start + len, floats.len())))?;
        if block.iter().any(|f| !f.is_finite()) {
            return Err(invalid(format!("{what}: non-finite value among floats {start}..{}", start + len)));
        }
        Ok(block)
    };
    let blob_matrix = |m: &[f32], what: &str| -> Result<Mat4, GeomError> {
        let mut cols = [0.0f32; 16];
        cols.copy_from_slice(m);
        let to_object = Mat4::from_cols_array(&cols);
        let det = to_object.determinant();
        if !det.is_finite() || det.abs() < 1e-30 {
            return Err(invalid(format!("{what}: singular matrix")));
        }
        Ok(to_object.inverse())
    };
    while pc < code.len() {
        let here = ops.len();
        let operand = |v: i32| -> Result<usize, GeomError> {
            usize::try_from(v).ok().filter(|&i| i < here).ok_or_else(|| invalid(format!("instruction {here}: operand {v} does not name an earlier instruction")))
        };
        let opcode = next(&mut pc, "opcode")?;
        let op = match opcode {
            1000 => Op::Constant(float_block(next(&mut pc, "constant")?, 1, "constant")?[0]),
            1001 => Op::Ellipsoid { to_blob: blob_matrix(float_block(next(&mut pc, "ellipsoid")?, 16, "ellipsoid")?, "ellipsoid")? },
            1002 => {
                let f = float_block(next(&mut pc, "segment")?, 23, "segment blob")?;
                if f[6] <= 0.0 {
                    return Err(invalid(format!("segment blob radius {} must be positive", f[6])));
                }
                Op::Segment { to_blob: blob_matrix(&f[7..23], "segment blob")?, start: Vec3::new(f[0], f[1], f[2]), end: Vec3::new(f[3], f[4], f[5]), radius: f[6] }
            }
            1003 => {
                let map = next(&mut pc, "repelling plane")?;
                let f = float_block(next(&mut pc, "repelling plane")?, 4, "repelling plane")?;
                if f[0] <= 0.0 || f[2] <= 0.0 {
                    return Err(invalid(format!("repelling plane: A ({}) and C ({}) must be positive", f[0], f[2])));
                }
                Op::Plane { reach: f[0], repel: f[1], bump_scale: f[2], bump_height: f[3], depth_map: map }
            }
            0..=3 => {
                let count = next(&mut pc, "operand count")?;
                if count < 0 {
                    return Err(invalid(format!("instruction {here}: negative operand count {count}")));
                }
                let list = (0..count).map(|_| next(&mut pc, "operand").and_then(operand)).collect::<Result<Vec<_>, _>>()?;
                match opcode {
                    0 => Op::Add(list),
                    1 => Op::Multiply(list),
                    2 => Op::Max(list),
                    _ => Op::Min(list),
                }
            }
            4 | 5 => {
                let a = operand(next(&mut pc, "operand")?)?;
                let b = operand(next(&mut pc, "operand")?)?;
                if opcode == 4 { Op::Subtract(a, b) } else { Op::Divide(a, b) }
            }
            6 => Op::Negate(operand(next(&mut pc, "operand")?)?),
            7 => Op::Identity(operand(next(&mut pc, "operand")?)?),
            // A dynamic blob op names native code to load (AIR's DBOs): refused, as DynamicLoad is,
            // and skipped by its operand count so the rest of the program still draws.
            9000 => {
                let count = next(&mut pc, "dynamic blob op")?;
                let count = usize::try_from(count).map_err(|_| invalid(format!("instruction {here}: negative operand count {count}")))?;
                let args: Vec<i32> = (0..count).map(|_| next(&mut pc, "dynamic blob op")).collect::<Result<_, _>>()?;
                Op::Refused { name: args.first().copied().unwrap_or(-1) }
            }
            other => return Err(invalid(format!("instruction {here}: unknown opcode {other}"))),
        };
        if is_leaf(&op) {
            leaves.push(here);
        }
        ops.push(op);
    }
    if usize::try_from(nleaf).ok() != Some(leaves.len()) {
        return Err(invalid(format!("nleaf is {nleaf} but the code array has {} leaves", leaves.len())));
    }
    if leaves.is_empty() {
        return Err(invalid("no leaves".into()));
    }
    let supports = ops.iter().map(support).collect();
    let has_operator = ops.iter().any(is_operator);
    let sum_only = !has_operator
        || matches!(ops.last(), Some(Op::Add(list)) if ops.len() == leaves.len() + 1 && {
            let mut sorted = list.clone();
            sorted.sort_unstable();
            sorted == leaves
        });
    let globals = ops.iter().enumerate().filter(|(_, o)| is_global(o)).map(|(k, _)| k).collect();
    Ok(Program { ops, leaves, supports, globals, sum_only })
}

/// Object-space bound of the unit ball of blob space (`to_blob` inverted), grown by `pad` blob
/// units (a segment's length and radius).
fn ball_bound(to_blob: &Mat4, centre_blob: Vec3, radius_blob: f32) -> (Vec3, Vec3) {
    let to_object = to_blob.inverse();
    let centre = to_object.transform_point3(centre_blob);
    // Half-extent of an ellipsoid along each axis: the length of that row of the linear part.
    let lin = glam::Mat3::from_mat4(to_object);
    let half = Vec3::new(lin.row(0).length(), lin.row(1).length(), lin.row(2).length()) * radius_blob;
    (centre - half, centre + half)
}

fn support(op: &Op) -> Option<(Vec3, Vec3)> {
    match op {
        Op::Ellipsoid { to_blob } => Some(ball_bound(to_blob, Vec3::ZERO, 1.0)),
        Op::Segment { to_blob, start, end, radius } => {
            let (a0, a1) = ball_bound(to_blob, *start, *radius);
            let (b0, b1) = ball_bound(to_blob, *end, *radius);
            Some((a0.min(b0), a1.max(b1)))
        }
        _ => None,
    }
}

/// `(1 - r²)³` inside the unit ball, 0 outside.
#[inline]
fn falloff(r2: f32) -> f32 {
    if r2 < 1.0 {
        let a = 1.0 - r2;
        a * a * a
    } else {
        0.0
    }
}

impl Program {
    /// Value of geometric leaf instruction `op` at object-space `p`.
    #[inline]
    fn leaf(&self, op: usize, p: Vec3) -> f32 {
        match &self.ops[op] {
            Op::Constant(c) => *c,
            Op::Ellipsoid { to_blob } => falloff(to_blob.transform_point3(p).length_squared()),
            Op::Segment { to_blob, start, end, radius } => {
                let q = to_blob.transform_point3(p);
                let d = *end - *start;
                let len2 = d.length_squared();
                let t = if len2 > 0.0 { ((q - *start).dot(d) / len2).clamp(0.0, 1.0) } else { 0.0 };
                falloff((q - (*start + d * t)).length_squared() / (radius * radius))
            }
            Op::Plane { reach, repel, bump_scale, bump_height, .. } => repulsion(p, *reach, *repel, *bump_scale, *bump_height),
            _ => 0.0,
        }
    }

    /// The field at `p` when only leaves `active` (instruction indices, ascending) can be
    /// non-zero there; `scratch` holds one value per instruction.
    fn field(&self, p: Vec3, active: &[usize], scratch: &mut [f32]) -> f32 {
        if self.sum_only {
            let globals: f32 = self.globals.iter().map(|&k| self.leaf(k, p)).sum();
            return globals + active.iter().map(|&i| self.leaf(i, p)).sum::<f32>();
        }
        for (k, op) in self.ops.iter().enumerate() {
            scratch[k] = if is_global(op) { self.leaf(k, p) } else { 0.0 };
        }
        for &i in active {
            scratch[i] = self.leaf(i, p);
        }
        for (k, op) in self.ops.iter().enumerate() {
            let v = |i: &usize| scratch[*i];
            let value = match op {
                Op::Constant(_) | Op::Ellipsoid { .. } | Op::Segment { .. } | Op::Plane { .. } | Op::Refused { .. } => continue,
                Op::Add(l) => l.iter().map(v).sum(),
                Op::Multiply(l) => l.iter().map(v).product(),
                Op::Max(l) => l.iter().map(v).fold(f32::NEG_INFINITY, f32::max),
                Op::Min(l) => l.iter().map(v).fold(f32::INFINITY, f32::min),
                Op::Subtract(a, b) => scratch[*a] - scratch[*b],
                Op::Divide(a, b) => {
                    let d = scratch[*b];
                    if d == 0.0 { 0.0 } else { scratch[*a] / d }
                }
                Op::Negate(a) => -scratch[*a],
                Op::Identity(a) => scratch[*a],
            };
            // An empty max/min has no value: none.
            scratch[k] = if value.is_finite() { value } else { 0.0 };
        }
        match self.ops.iter().rposition(is_operator) {
            Some(last) => scratch[last],
            None => self.leaves.iter().map(|&i| scratch[i]).sum(),
        }
    }
}

/// The lattice: origin, cell size and cell counts. One lattice per Blobby, fixed at build time,
/// so every region samples the same points whatever the splits.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
struct Lattice {
    origin: Vec3,
    cell: f32,
    cells: [usize; 3],
}

impl Lattice {
    fn point(&self, i: [usize; 3]) -> Vec3 {
        self.origin + Vec3::new(i[0] as f32, i[1] as f32, i[2] as f32) * self.cell
    }
    fn index(&self, i: [usize; 3]) -> u64 {
        let [nx, ny, _] = self.cells.map(|c| c as u64 + 1);
        i[0] as u64 + nx * (i[1] as u64 + ny * i[2] as u64)
    }
    /// Blocks along each side.
    fn blocks(&self) -> [usize; 3] {
        self.cells.map(|c| c.div_ceil(BLOCK))
    }
    /// The blocks a support `lo..hi` reaches, grown by a cell (the gradient's reach): the rule
    /// that lists a leaf in a block.
    fn reach(&self, lo: Vec3, hi: Vec3) -> Region {
        let blocks = self.blocks();
        let to_block = |p: Vec3, round_up: bool| -> [u16; 3] {
            let q = (p - self.origin) / (self.cell * BLOCK as f32);
            [0, 1, 2].map(|a| {
                let x = if round_up { q[a] + 1.0 / BLOCK as f32 } else { q[a] - 1.0 / BLOCK as f32 };
                (x.floor().max(0.0) as usize).min(blocks[a] - 1) as u16
            })
        };
        let (b0, b1) = (to_block(lo, false), to_block(hi, true));
        Region { lo: b0, hi: [0, 1, 2].map(|a| b1[a] + 1) }
    }
    /// Object-space box of a region's cells (the lattice's last blocks may be partial).
    fn region_box(&self, r: &Region) -> (Vec3, Vec3) {
        let corner = |b: [u16; 3]| self.point([0, 1, 2].map(|a| (b[a] as usize * BLOCK).min(self.cells[a])));
        (corner(r.lo), corner(r.hi))
    }
}

/// Lattice cell size (object units) for a bound `lo..hi`: about `2·√ShadingRate` pixels.
fn lattice_for(lo: Vec3, hi: Vec3, ctx: &BuildCtx<'_>) -> Lattice {
    let size = (hi - lo).max(Vec3::splat(1e-6));
    let longest = size.max_element();
    let bound = crate::math::Bound3 { min: lo, max: hi }.transformed(&ctx.object_to_camera);
    let pixels = ctx.camera.and_then(|cam| {
        let fully_in_front = bound.min.z > cam.near.max(1e-6) || !cam.is_perspective();
        let r = cam.raster_bound(&bound).filter(|_| fully_in_front)?;
        let extent = (r.max - r.min).max_element();
        extent.is_finite().then_some(extent)
    });
    let cells_long = match pixels {
        Some(px) => {
            let cell_px = 2.0 * ctx.attrs.shading_rate.max(1e-3).sqrt();
            ((px / cell_px).ceil() as usize).clamp(8, MAX_CELLS_PER_AXIS)
        }
        None => UNPROJECTED_CELLS,
    };
    let cell = longest / cells_long as f32;
    let cells = [0, 1, 2].map(|a| ((size[a] / cell).ceil() as usize).clamp(1, MAX_CELLS_PER_AXIS));
    // Centre the lattice on the bound (it may overhang by less than a cell).
    let span = Vec3::new(cells[0] as f32, cells[1] as f32, cells[2] as f32) * cell;
    Lattice { origin: (lo + hi) * 0.5 - span * 0.5, cell, cells }
}

/// A box of lattice blocks, `lo` inclusive to `hi` exclusive along each axis.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Region {
    /// First block along x, y, z.
    pub lo: [u16; 3],
    /// One past the last block.
    pub hi: [u16; 3],
}

impl Region {
    /// Number of blocks.
    pub fn blocks(&self) -> usize {
        (0..3).map(|a| usize::from(self.hi[a].saturating_sub(self.lo[a]))).product()
    }
    fn meets(&self, o: &Region) -> bool {
        (0..3).all(|a| self.lo[a].max(o.lo[a]) < self.hi[a].min(o.hi[a]))
    }
    fn intersection(&self, o: &Region) -> Region {
        Region { lo: [0, 1, 2].map(|a| self.lo[a].max(o.lo[a])), hi: [0, 1, 2].map(|a| self.hi[a].min(o.hi[a])) }
    }
    /// The two halves along `axis` (the first holds the odd block).
    fn halves(&self, axis: usize) -> [Region; 2] {
        let mid = self.lo[axis] + (self.hi[axis] - self.lo[axis]).div_ceil(2);
        let (mut a, mut b) = (*self, *self);
        a.hi[axis] = mid;
        b.lo[axis] = mid;
        [a, b]
    }
    /// Halves along the longest side (the first such axis on ties).
    fn split(&self) -> Vec<Region> {
        let extent = [0, 1, 2].map(|a| self.hi[a] - self.lo[a]);
        let axis = (0..3).fold(0, |best, a| if extent[a] > extent[best] { a } else { best });
        self.halves(axis).to_vec()
    }
    /// Halves along every side longer than a block (at most eight parts): at the eye plane,
    /// where every split uses up one of the piece's eye splits.
    fn octants(&self) -> Vec<Region> {
        let mut parts = vec![*self];
        for axis in 0..3 {
            if self.hi[axis] - self.lo[axis] > 1 {
                parts = parts.iter().flat_map(|p| p.halves(axis)).collect();
            }
        }
        parts
    }
}

/// Regions of at most this many blocks are polygonized (8³ cells each, about 16 pixels a side
/// at ShadingRate 1): small enough that a region's temporary mesh is a few thousand triangles,
/// big enough that the per-region cost (its leaf list, bound, mesh set-up) stays small.
pub const DICE_BLOCKS: usize = 8;

/// A vertex variable, one value per leaf, blended by the leaves' field values.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
struct Blended {
    name: String,
    decl: Decl,
    /// `width` values per leaf, in leaf order.
    values: Vec<f32>,
    /// The first leaf's values, for a vertex no leaf reaches (field from constants alone).
    fallback: Vec<f32>,
}

impl Blended {
    fn width(&self) -> usize {
        self.fallback.len()
    }
}

/// A Blobby ready to be polygonized region by region: its decoded program, its lattice and what
/// its vertices carry. Shared (`Arc`) by every region split from it; on the wire a region carries
/// a copy cut down to the leaves that reach it ([`BlobbySet::extract`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BlobbySet {
    prog: Program,
    lattice: Lattice,
    object_to_camera: Mat4,
    /// Triangles are turned round for the orientation (see [`build`]).
    reversed: bool,
    /// Vertex variables.
    blended: Vec<Blended>,
    /// Constant and uniform variables, passed through as constant.
    constants: Vec<Param>,
    /// Per leaf (leaf order): the blocks it is listed in; empty for leaves without support.
    reach: Vec<Region>,
}

/// Leaves (leaf numbers) whose blocks meet `region`, from `leaves`.
fn leaves_meeting(set: &BlobbySet, leaves: &[u32], region: &Region) -> Vec<u32> {
    leaves.iter().copied().filter(|&l| set.reach[l as usize].meets(region)).collect()
}

impl BlobbySet {
    /// The whole lattice as one region.
    pub fn whole(&self) -> Region {
        Region { lo: [0; 3], hi: self.lattice.blocks().map(|b| b as u16) }
    }

    /// The leaves that reach some block (those with a support).
    pub fn all_leaves(&self) -> Vec<u32> {
        (0..self.reach.len() as u32).filter(|&l| self.reach[l as usize].blocks() > 0).collect()
    }

    /// Camera-space bound of what `region` dices to, given the leaves reaching it: the union of
    /// those leaves' blocks within the region (the only cells polygonized) and, when the field
    /// is a plain sum of blobs, of their supports grown by a cell (a vertex lies on an edge of a
    /// cell with an inside corner, and an inside corner lies in some support).
    pub fn bound(&self, region: &Region, leaves: &[u32]) -> Bound3 {
        let lat = &self.lattice;
        let tight = self.prog.sum_only && self.prog.globals.is_empty();
        let (mut lo, mut hi) = (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY));
        for &l in leaves {
            let r = self.reach[l as usize].intersection(region);
            if r.blocks() == 0 {
                continue;
            }
            let (mut a, mut b) = lat.region_box(&r);
            if tight && let Some((s0, s1)) = self.prog.supports[self.prog.leaves[l as usize]] {
                a = a.max(s0 - Vec3::splat(lat.cell));
                b = b.min(s1 + Vec3::splat(lat.cell));
            }
            lo = lo.min(a);
            hi = hi.max(b);
        }
        if !(lo.cmple(hi).all()) {
            return Bound3::EMPTY;
        }
        // Interpolated vertices may round past a cell's corner by an ulp.
        let pad = Vec3::splat(lat.cell * 1e-3);
        Bound3 { min: lo - pad, max: hi + pad }.transformed(&self.object_to_camera)
    }

    /// Polygonizes the cells of `region` (with `leaves`, the leaves reaching it) into the
    /// triangles of those cells only, then into a mesh for the polygon path (`None` when the
    /// surface does not cross the region).
    pub fn dice_mesh(&self, region: &Region, leaves: &[u32]) -> Option<PolyMesh> {
        let mesh = polygonize(self, region, leaves);
        if mesh.triangles.is_empty() {
            return None;
        }
        let mut triangles = mesh.triangles;
        // An implicit surface has its own outside, so its normals point out of it whatever the
        // Orientation (as Aqsis draws blobbies): see `build`.
        if self.reversed {
            for t in &mut triangles {
                t.swap(1, 2);
            }
        }
        let flat = |v: &[Vec3]| v.iter().flat_map(|p| p.to_array()).collect::<Vec<f32>>();
        let mut params = vec![float_param("P", Class::Vertex, Type::Point, flat(&mesh.positions)), float_param("N", Class::Vertex, Type::Normal, flat(&mesh.normals))];
        for (b, values) in self.blended.iter().zip(mesh.vars) {
            params.push(Param { name: b.name.clone(), decl: Some(Decl { class: Class::Vertex, ..b.decl }), value: ParamValue::Float(values) });
        }
        params.extend(self.constants.iter().cloned());
        let nverts = vec![3i32; triangles.len()];
        let verts: Vec<i32> = triangles.iter().flatten().map(|&v| v as i32).collect();
        match polygon::build_at(None, Some(&nverts), Some(&verts), &ParamList(params), &self.object_to_camera) {
            Ok(mesh) => mesh,
            Err(e) => {
                // The inputs were checked at build time: this is a bug, not bad input.
                tracing::error!("a Blobby region's mesh could not be built: {e}; skipped");
                None
            }
        }
    }

    /// Splits `region`: at most [`DICE_BLOCKS`] blocks, into its polygonized mesh (one group of
    /// faces, the polygon path from there); otherwise into halves along its longest side
    /// (`eye`: into octants), each with the leaves reaching it, dropping halves none reach.
    /// Calls `out(index, count, shape)` per child.
    pub fn split(self: &Arc<Self>, region: &Region, leaves: &[u32], eye: bool, mut out: impl FnMut(u32, u32, Shape)) {
        if region.blocks() <= DICE_BLOCKS {
            if let Some(mesh) = self.dice_mesh(region, leaves) {
                out(0, 1, super::mesh_shape(mesh));
            }
            return;
        }
        let parts = if eye { region.octants() } else { region.split() };
        let n = parts.len() as u32;
        for (i, part) in parts.into_iter().enumerate() {
            let reaching = leaves_meeting(self, leaves, &part);
            if !reaching.is_empty() {
                out(i as u32, n, Shape::Blobby { set: self.clone(), region: part, leaves: Arc::new(reaching) });
            }
        }
    }

    /// A standalone copy holding only `leaves` (and what every point evaluates: constants and
    /// planes), for the wire; with the leaves' new numbers. A plain sum keeps only those leaves;
    /// a program with operators keeps its instructions (operands name them by position) with
    /// the other geometric leaves emptied to a zero field.
    pub fn extract(&self, leaves: &[u32]) -> (BlobbySet, Vec<u32>) {
        let prog = &self.prog;
        let mut wanted = vec![false; prog.leaves.len()];
        for &l in leaves {
            wanted[l as usize] = true;
        }
        if !prog.sum_only {
            let mut set = self.clone();
            for (l, &k) in prog.leaves.iter().enumerate() {
                if !wanted[l] && prog.supports[k].is_some() {
                    set.prog.ops[k] = Op::Refused { name: -1 };
                    set.prog.supports[k] = None;
                    set.reach[l] = Region { lo: [0; 3], hi: [0; 3] };
                }
            }
            return (set, leaves.to_vec());
        }
        // A sum: the kept leaves in their order (the field adds the same terms in the same order).
        let kept: Vec<usize> = (0..prog.leaves.len()).filter(|&l| wanted[l] || is_global(&prog.ops[prog.leaves[l]])).collect();
        let ops: Vec<Op> = kept.iter().map(|&l| prog.ops[prog.leaves[l]].clone()).collect();
        let supports = kept.iter().map(|&l| prog.supports[prog.leaves[l]]).collect();
        let globals = ops.iter().enumerate().filter(|(_, o)| is_global(o)).map(|(k, _)| k).collect();
        let new_prog = Program { leaves: (0..ops.len()).collect(), ops, supports, globals, sum_only: true };
        let blended = self
            .blended
            .iter()
            .map(|b| {
                let w = b.width();
                let values = kept.iter().flat_map(|&l| b.values[l * w..(l + 1) * w].iter().copied()).collect();
                Blended { values, ..b.clone() }
            })
            .collect();
        let renumbered = kept.iter().enumerate().filter(|&(_, &l)| wanted[l]).map(|(new, _)| new as u32).collect();
        let reach = kept.iter().map(|&l| self.reach[l]).collect();
        (BlobbySet { prog: new_prog, blended, reach, constants: self.constants.clone(), ..*self }, renumbered)
    }

    /// Geometric leaves (with a support) the set holds.
    pub fn leaf_count(&self) -> usize {
        self.reach.iter().filter(|r| r.blocks() > 0).count()
    }

    /// Heap bytes held (for the scene's memory account).
    pub fn heap_bytes(&self) -> u64 {
        let ops = self.prog.ops.capacity() * size_of::<Op>()
            + self
                .prog
                .ops
                .iter()
                .map(|o| match o {
                    Op::Add(l) | Op::Multiply(l) | Op::Max(l) | Op::Min(l) => l.capacity() * size_of::<usize>(),
                    _ => 0,
                })
                .sum::<usize>();
        let prog = ops + (self.prog.leaves.capacity() + self.prog.globals.capacity()) * size_of::<usize>() + self.prog.supports.capacity() * size_of::<Option<(Vec3, Vec3)>>();
        let vars = self.blended.iter().map(|b| (b.values.capacity() + b.fallback.capacity()) * 4 + b.name.capacity()).sum::<usize>();
        (prog + vars + self.reach.capacity() * size_of::<Region>()) as u64
    }
}

/// The six tetrahedra of a cube (corner `c` = x + 2y + 4z), all around the 0–7 diagonal.
const TETS: [[usize; 4]; 6] = [[0, 1, 3, 7], [0, 3, 2, 7], [0, 2, 6, 7], [0, 6, 4, 7], [0, 4, 5, 7], [0, 5, 1, 7]];

/// The triangle mesh being built: positions, normals, blended vertex values, triangles.
struct MeshOut {
    positions: Vec<Vec3>,
    normals: Vec<Vec3>,
    /// Per vertex variable: its blended values, `width` per vertex.
    vars: Vec<Vec<f32>>,
    triangles: Vec<[u32; 3]>,
    by_edge: HashMap<(u64, u64), u32>,
}

/// What one block's tetrahedra read: the set, the block's leaves and its corner values.
struct BlockCtx<'a> {
    set: &'a BlobbySet,
    /// Instruction indices of the leaves listed in the block.
    active: &'a [usize],
    /// Their leaf numbers.
    leaf_nos: &'a [u32],
}

/// Polygonizes the cells of `region` with `leaves` (leaf numbers reaching it). The triangles of a
/// cell depend only on the global lattice and on the leaves listed in its block, so a region's
/// triangles are exactly the whole lattice's triangles in its cells, and two regions put the
/// same vertices on their shared face.
fn polygonize(set: &BlobbySet, region: &Region, leaves: &[u32]) -> MeshOut {
    let (prog, lat) = (&set.prog, &set.lattice);
    let mut out = MeshOut { positions: Vec::new(), normals: Vec::new(), vars: vec![Vec::new(); set.blended.len()], triangles: Vec::new(), by_edge: HashMap::new() };
    let ext = [0, 1, 2].map(|a| usize::from(region.hi[a].saturating_sub(region.lo[a])));
    // Leaves per block of the region (local index), in leaf order.
    let mut per_block: HashMap<usize, Vec<u32>> = HashMap::new();
    for &l in leaves {
        let r = set.reach[l as usize].intersection(region);
        if r.blocks() == 0 {
            continue;
        }
        let local = |a: usize, b: u16| usize::from(b - region.lo[a]);
        for bz in r.lo[2]..r.hi[2] {
            for by in r.lo[1]..r.hi[1] {
                for bx in r.lo[0]..r.hi[0] {
                    per_block.entry(local(0, bx) + ext[0] * (local(1, by) + ext[1] * local(2, bz))).or_default().push(l);
                }
            }
        }
    }
    let mut order: Vec<usize> = per_block.keys().copied().collect();
    order.sort_unstable();
    let mut scratch = vec![0.0f32; prog.ops.len()];
    let side = BLOCK + 1;
    let mut values = vec![0.0f32; side * side * side];
    let mut active = Vec::new();
    for b in order {
        let leaf_nos = &per_block[&b];
        active.clear();
        active.extend(leaf_nos.iter().map(|&l| prog.leaves[l as usize]));
        let block = [b % ext[0], (b / ext[0]) % ext[1], b / (ext[0] * ext[1])];
        let start = [0, 1, 2].map(|a| (usize::from(region.lo[a]) + block[a]) * BLOCK);
        let counts = [0, 1, 2].map(|a| (lat.cells[a] - start[a]).min(BLOCK));
        let local = |i: usize, j: usize, k: usize| i + side * (j + side * k);
        for k in 0..=counts[2] {
            for j in 0..=counts[1] {
                for i in 0..=counts[0] {
                    let p = lat.point([start[0] + i, start[1] + j, start[2] + k]);
                    values[local(i, j, k)] = prog.field(p, &active, &mut scratch);
                }
            }
        }
        let ctx = BlockCtx { set, active: &active, leaf_nos };
        for k in 0..counts[2] {
            for j in 0..counts[1] {
                for i in 0..counts[0] {
                    let corner = |c: usize| [i + (c & 1), j + ((c >> 1) & 1), k + ((c >> 2) & 1)];
                    let vals: [f32; 8] = std::array::from_fn(|c| {
                        let [a, b, d] = corner(c);
                        values[local(a, b, d)]
                    });
                    let inside = vals.map(|v| v >= THRESHOLD);
                    if inside.iter().all(|&x| x) || inside.iter().all(|&x| !x) {
                        continue;
                    }
                    let global: [[usize; 3]; 8] = std::array::from_fn(|c| {
                        let [a, b, d] = corner(c);
                        [start[0] + a, start[1] + b, start[2] + d]
                    });
                    for tet in TETS {
                        emit_tet(&ctx, &tet, &vals, &inside, &global, &mut scratch, &mut out);
                    }
                }
            }
        }
    }
    out
}

/// The corners of `tet` that are (`want` true) or are not inside, and how many.
fn corners_where(tet: &[usize; 4], inside: &[bool; 8], want: bool) -> ([usize; 4], usize) {
    let mut list = [0usize; 4];
    let mut n = 0;
    for &c in tet {
        if inside[c] == want {
            list[n] = c;
            n += 1;
        }
    }
    (list, n)
}

/// The triangles of one tetrahedron (corners `tet`, cube values `vals`, lattice coordinates of
/// the cube's corners `global`).
fn emit_tet(ctx: &BlockCtx<'_>, tet: &[usize; 4], vals: &[f32; 8], inside: &[bool; 8], global: &[[usize; 3]; 8], scratch: &mut [f32], out: &mut MeshOut) {
    let (set, prog, lat) = (ctx.set, &ctx.set.prog, &ctx.set.lattice);
    let (ins, n_in) = corners_where(tet, inside, true);
    let (outs, n_out) = corners_where(tet, inside, false);
    if n_in == 0 || n_out == 0 {
        return;
    }
    let (ins, outs) = (&ins[..n_in], &outs[..n_out]);
    // Outward: from the inside corners' centre towards the outside corners' centre.
    let centre = |cs: &[usize]| cs.iter().map(|&c| lat.point(global[c])).sum::<Vec3>() / cs.len() as f32;
    let outward = centre(outs) - centre(ins);
    let mut vertex = |a: usize, b: usize| -> u32 {
        let (ga, gb) = (global[a], global[b]);
        let (ka, kb) = (lat.index(ga), lat.index(gb));
        let key = if ka < kb { (ka, kb) } else { (kb, ka) };
        if let Some(&v) = out.by_edge.get(&key) {
            return v;
        }
        // Interpolate from the lower-index end so both cubes sharing the edge agree exactly.
        let (pa, pb, fa, fb) = if ka < kb { (lat.point(ga), lat.point(gb), vals[a], vals[b]) } else { (lat.point(gb), lat.point(ga), vals[b], vals[a]) };
        let t = if fb != fa { ((THRESHOLD - fa) / (fb - fa)).clamp(0.0, 1.0) } else { 0.5 };
        let p = pa + (pb - pa) * t;
        let h = lat.cell * 0.25;
        let mut d = |axis: Vec3| prog.field(p + axis * h, ctx.active, scratch) - prog.field(p - axis * h, ctx.active, scratch);
        let gradient = Vec3::new(d(Vec3::X), d(Vec3::Y), d(Vec3::Z));
        let n = -gradient;
        let n = if n.length_squared() > 0.0 && n.is_finite() { n.normalize() } else { outward.try_normalize().unwrap_or(Vec3::Z) };
        let id = out.positions.len() as u32;
        out.positions.push(p);
        out.normals.push(n);
        if !set.blended.is_empty() {
            blend_at(set, ctx.leaf_nos, p, &mut out.vars);
        }
        out.by_edge.insert(key, id);
        id
    };
    // Winding from the tetrahedron's own corners (integer lattice coordinates: exact), so that
    // the triangles' normals point from the inside corners to the outside ones and every edge
    // is met in opposite directions by its two triangles, however thin the triangles are.
    let det = |o: usize, a: usize, b: usize, c: usize| -> i64 {
        let g = |k: usize| global[k].map(|x| x as i64);
        let (go, ga, gb, gc) = (g(o), g(a), g(b), g(c));
        let d = |p: [i64; 3]| [p[0] - go[0], p[1] - go[1], p[2] - go[2]];
        let (x, y, z) = (d(ga), d(gb), d(gc));
        x[0] * (y[1] * z[2] - y[2] * z[1]) - x[1] * (y[0] * z[2] - y[2] * z[0]) + x[2] * (y[0] * z[1] - y[1] * z[0])
    };
    // Stored as wound: outward by the right-hand rule (`dice_mesh` turns them for the orientation).
    let mut push = |tri: [u32; 3]| {
        if tri[0] != tri[1] && tri[1] != tri[2] && tri[0] != tri[2] {
            out.triangles.push(tri);
        }
    };
    if n_in == 2 {
        // Two in, two out: a quad across the four crossing edges.
        let (a, b, c, d) = (vertex(ins[0], outs[0]), vertex(ins[0], outs[1]), vertex(ins[1], outs[1]), vertex(ins[1], outs[0]));
        if det(ins[0], outs[0], outs[1], ins[1]) > 0 {
            push([a, b, c]);
            push([a, c, d]);
        } else {
            push([a, c, b]);
            push([a, d, c]);
        }
    } else {
        let (lone, others) = if n_in == 1 { (ins[0], outs) } else { (outs[0], ins) };
        let v = [vertex(lone, others[0]), vertex(lone, others[1]), vertex(lone, others[2])];
        // Positive: the triangle's normal points away from the lone corner.
        let away = det(lone, others[0], others[1], others[2]) > 0;
        let keep = away == (n_in == 1);
        push(if keep { v } else { [v[0], v[2], v[1]] });
    }
}

/// Appends one vertex's blended values at `p` to `vars` (one list per vertex variable): the
/// leaves' values weighted by their fields there (the first leaf's where none reaches).
fn blend_at(set: &BlobbySet, leaf_nos: &[u32], p: Vec3, vars: &mut [Vec<f32>]) {
    for (b, vals) in set.blended.iter().zip(vars.iter_mut()) {
        vals.resize(vals.len() + b.width(), 0.0);
    }
    let mut total = 0.0f32;
    for &l in leaf_nos {
        let f = set.prog.leaf(set.prog.leaves[l as usize], p);
        if f <= 0.0 {
            continue;
        }
        total += f;
        for (b, vals) in set.blended.iter().zip(vars.iter_mut()) {
            let w = b.width();
            let at = vals.len() - w;
            for (acc, v) in vals[at..].iter_mut().zip(&b.values[l as usize * w..(l as usize + 1) * w]) {
                *acc += f * v;
            }
        }
    }
    for (b, vals) in set.blended.iter().zip(vars.iter_mut()) {
        let at = vals.len() - b.width();
        if total > 0.0 {
            for acc in &mut vals[at..] {
                *acc /= total;
            }
        } else {
            vals[at..].copy_from_slice(&b.fallback);
        }
    }
}

fn float_param(name: &str, class: Class, ty: Type, values: Vec<f32>) -> Param {
    Param { name: name.into(), decl: Some(Decl { class, ty, array: 1 }), value: ParamValue::Float(values) }
}

/// Builds a Blobby into one region primitive covering its whole lattice (`None` when no leaf
/// has a support: a field of constants alone has no surface, or fills all space).
pub fn build(nleaf: i32, code: &[i32], floats: &[f32], params: &ParamList, ctx: &BuildCtx<'_>) -> Result<Option<Shape>, GeomError> {
    let Some(set) = build_set(nleaf, code, floats, params, ctx)? else { return Ok(None) };
    let (region, leaves) = (set.whole(), set.all_leaves());
    Ok(Some(Shape::Blobby { set: Arc::new(set), region, leaves: Arc::new(leaves) }))
}

/// Decodes and checks a Blobby and fixes its lattice (see [`build`]).
fn build_set(nleaf: i32, code: &[i32], floats: &[f32], params: &ParamList, ctx: &BuildCtx<'_>) -> Result<Option<BlobbySet>, GeomError> {
    let prog = decode(nleaf, code, floats)?;
    let (mut lo, mut hi) = (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY));
    for (l, h) in prog.supports.iter().flatten() {
        lo = lo.min(*l);
        hi = hi.max(*h);
    }
    if !(lo.is_finite() && hi.is_finite()) {
        // Only constants: a field without a surface (or filling all space).
        return Ok(None);
    }
    let nleaf = prog.leaves.len();
    // PRMan's per-blob reference frames (`vertex mpoint Pref`) are not drawn, as Aqsis does not
    // draw them: the variable is dropped, and the blobby kept.
    let mut blended = Vec::new();
    for p in
        params.0.iter().filter(|p| matches!(p.decl, Some(d) if d.ty != Type::MPoint && matches!(d.class, Class::Vertex | Class::Varying | Class::FaceVarying | Class::FaceVertex)))
    {
        let (Some(d), Some(v)) = (p.decl, p.value.as_floats()) else {
            return Err(invalid(format!("vertex variable \"{}\" must be numeric", p.name)));
        };
        let w = d.scalars_per_value();
        let expected = nleaf * w;
        if v.len() != expected {
            return Err(GeomError::ParamCount { name: p.name.clone(), expected, got: v.len() });
        }
        blended.push(Blended { name: p.name.clone(), decl: d, values: v.to_vec(), fallback: v[..w].to_vec() });
    }
    // Constant and uniform variables (one value for the whole blobby) pass through as constant.
    let constants = params
        .0
        .iter()
        .filter_map(|p| {
            let d = p.decl.filter(|d| d.ty != Type::MPoint && matches!(d.class, Class::Constant | Class::Uniform))?;
            Some(Param { name: p.name.clone(), decl: Some(Decl { class: Class::Constant, ..d }), value: p.value.clone() })
        })
        .collect();
    let lattice = lattice_for(lo, hi, ctx);
    let reach = prog.leaves.iter().map(|&k| prog.supports[k].map_or(Region { lo: [0; 3], hi: [0; 3] }, |(l, h)| lattice.reach(l, h))).collect();
    // An implicit surface has its own outside, so its normals point out of it whatever the
    // Orientation (as Aqsis draws blobbies). The triangles are wound outward by the right-hand
    // rule; RenderMan's default orientation ("outside" = left-handed) takes a polygon's normal
    // the other way, so they are turned round when the orientation is reversed, and the mesh's
    // flip for the transform's handedness then undoes nothing.
    let reversed = ctx.attrs.flip_normals != (ctx.object_to_camera.determinant() < 0.0);
    Ok(Some(BlobbySet { prog, lattice, object_to_camera: ctx.object_to_camera, reversed, blended, constants, reach }))
}

#[cfg(test)]
#[path = "blobby_tests.rs"]
mod tests;
