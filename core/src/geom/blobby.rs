//! `Blobby`: implicit surfaces of blended ellipsoids and segments (RISpec 3.2 / PRMan app
//! note 31), polygonized at build time into a triangle mesh that then takes the polygon path
//! (bound, split, dice, bucket filing, the wire) like any `PointsPolygons`.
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
//! Polygonization: marching tetrahedra (six per cube, split along the same diagonal everywhere
//! so neighbouring cubes share their faces' triangulation: the mesh is closed) on a lattice
//! whose cell is about `2·√ShadingRate` pixels on screen (the blob's projected bound decides,
//! from 8 to [`MAX_CELLS_PER_AXIS`] cells along its longest side; 128 when the bound is not
//! wholly in front of the camera). The lattice is walked in blocks of [`BLOCK`]³ cells and only
//! blocks that some leaf's support reaches are evaluated, each with only those leaves, so memory
//! is the output mesh plus one block, and 10,000 small blobs cost about what their area costs.
//! Vertices sit on lattice edges (linear interpolation of the field), shared between the
//! triangles around them; normals are the field's gradient (central differences), vertex
//! variables (one value per leaf) are blended by the leaves' field values.

use super::{BuildCtx, GeomError, polygon, polygon::PolyMesh};
use crate::rib::request::{Class, Decl, Param, ParamList, ParamValue, Type};
use glam::{Mat4, Vec3};
use std::collections::HashMap;

/// The field level drawn as the surface (see the module doc).
pub const THRESHOLD: f32 = 0.421875;

/// Cells along a block's side: the unit of sparse evaluation.
const BLOCK: usize = 8;

/// Most lattice cells along any side (bounds memory and time whatever the screen size).
pub const MAX_CELLS_PER_AXIS: usize = 512;

/// Cells along the longest side when the bound is not wholly in front of the camera.
const UNPROJECTED_CELLS: usize = 128;

/// One instruction of the field program.
#[derive(Clone, Debug)]
enum Op {
    Constant(f32),
    /// Object → blob space.
    Ellipsoid { to_blob: Mat4 },
    /// Object → blob space; the segment and radius are in blob space.
    Segment { to_blob: Mat4, start: Vec3, end: Vec3, radius: f32 },
    /// A repelling plane's A B C D (see the module doc), and the string index of the depth map
    /// it names (not read).
    Plane { reach: f32, repel: f32, bump_height: f32, bump_scale: f32, depth_map: i32 },
    /// A dynamic blob op (opcode 9000, a plug-in's field): never loaded, its value is 0. `name`
    /// is the string index of the plug-in's name.
    Refused { name: i32 },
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
    let ease = |r: f32| if r <= 0.0 { 0.0 } else if r >= 1.0 { 1.0 } else { r * r * (3.0 - 2.0 * r) };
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
                Op::Segment {
                    to_blob: blob_matrix(&f[7..23], "segment blob")?,
                    start: Vec3::new(f[0], f[1], f[2]),
                    end: Vec3::new(f[3], f[4], f[5]),
                    radius: f[6],
                }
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

/// The lattice: origin, cell size and cell counts.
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

/// The six tetrahedra of a cube (corner `c` = x + 2y + 4z), all around the 0–7 diagonal.
const TETS: [[usize; 4]; 6] = [[0, 1, 3, 7], [0, 3, 2, 7], [0, 2, 6, 7], [0, 6, 4, 7], [0, 4, 5, 7], [0, 5, 1, 7]];

/// The triangle mesh being built: positions, normals, blended vertex values, triangles.
struct MeshOut {
    positions: Vec<Vec3>,
    normals: Vec<Vec3>,
    weights_of: Vec<Vec<(u32, f32)>>,
    triangles: Vec<[u32; 3]>,
    by_edge: HashMap<(u64, u64), u32>,
}

/// Polygonizes the program; `want_weights` keeps per-vertex leaf weights for vertex variables.
fn polygonize(prog: &Program, lat: &Lattice, want_weights: bool) -> MeshOut {
    let mut out = MeshOut { positions: Vec::new(), normals: Vec::new(), weights_of: Vec::new(), triangles: Vec::new(), by_edge: HashMap::new() };
    let blocks = lat.cells.map(|c| c.div_ceil(BLOCK));
    // Leaves per block: a leaf is listed in every block its support (plus one cell, for the
    // gradient's reach) overlaps.
    let mut per_block: HashMap<usize, Vec<usize>> = HashMap::new();
    for (leaf_no, &op) in prog.leaves.iter().enumerate() {
        let Some((lo, hi)) = prog.supports[op] else { continue };
        let to_block = |p: Vec3, round_up: bool| -> [usize; 3] {
            let q = (p - lat.origin) / (lat.cell * BLOCK as f32);
            [0, 1, 2].map(|a| {
                let x = if round_up { q[a] + 1.0 / BLOCK as f32 } else { q[a] - 1.0 / BLOCK as f32 };
                (x.floor().max(0.0) as usize).min(blocks[a] - 1)
            })
        };
        let (b0, b1) = (to_block(lo, false), to_block(hi, true));
        for bz in b0[2]..=b1[2] {
            for by in b0[1]..=b1[1] {
                for bx in b0[0]..=b1[0] {
                    per_block.entry(bx + blocks[0] * (by + blocks[1] * bz)).or_default().push(leaf_no);
                }
            }
        }
    }
    let mut order: Vec<usize> = per_block.keys().copied().collect();
    order.sort_unstable();
    let mut scratch = vec![0.0f32; prog.ops.len()];
    let side = BLOCK + 1;
    let mut values = vec![0.0f32; side * side * side];
    for b in order {
        let leaf_nos = &per_block[&b];
        let active: Vec<usize> = leaf_nos.iter().map(|&l| prog.leaves[l]).collect();
        let start = [b % blocks[0], (b / blocks[0]) % blocks[1], b / (blocks[0] * blocks[1])].map(|x| x * BLOCK);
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
                    let global = |c: usize| {
                        let [a, b, d] = corner(c);
                        [start[0] + a, start[1] + b, start[2] + d]
                    };
                    for tet in TETS {
                        emit_tet(prog, lat, &tet, &vals, &inside, &global, &active, leaf_nos, want_weights, &mut scratch, &mut out);
                    }
                }
            }
        }
    }
    out
}

/// The triangles of one tetrahedron (corners `tet`, cube values `vals`).
#[allow(clippy::too_many_arguments)]
fn emit_tet(
    prog: &Program,
    lat: &Lattice,
    tet: &[usize; 4],
    vals: &[f32; 8],
    inside: &[bool; 8],
    global: &dyn Fn(usize) -> [usize; 3],
    active: &[usize],
    leaf_nos: &[usize],
    want_weights: bool,
    scratch: &mut [f32],
    out: &mut MeshOut,
) {
    let ins: Vec<usize> = tet.iter().copied().filter(|&c| inside[c]).collect();
    let outs: Vec<usize> = tet.iter().copied().filter(|&c| !inside[c]).collect();
    if ins.is_empty() || outs.is_empty() {
        return;
    }
    // Outward: from the inside corners' centre towards the outside corners' centre.
    let centre = |cs: &[usize]| cs.iter().map(|&c| lat.point(global(c))).sum::<Vec3>() / cs.len() as f32;
    let outward = centre(&outs) - centre(&ins);
    let mut vertex = |a: usize, b: usize| -> u32 {
        let (ga, gb) = (global(a), global(b));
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
        let mut d = |axis: Vec3| prog.field(p + axis * h, active, scratch) - prog.field(p - axis * h, active, scratch);
        let gradient = Vec3::new(d(Vec3::X), d(Vec3::Y), d(Vec3::Z));
        let n = -gradient;
        let n = if n.length_squared() > 0.0 && n.is_finite() { n.normalize() } else { outward.try_normalize().unwrap_or(Vec3::Z) };
        let id = out.positions.len() as u32;
        out.positions.push(p);
        out.normals.push(n);
        if want_weights {
            let w: Vec<(u32, f32)> = leaf_nos.iter().map(|&l| (l as u32, prog.leaf(prog.leaves[l], p))).filter(|&(_, f)| f > 0.0).collect();
            out.weights_of.push(w);
        }
        out.by_edge.insert(key, id);
        id
    };
    // Winding from the tetrahedron's own corners (integer lattice coordinates: exact), so that
    // the triangles' normals point from the inside corners to the outside ones and every edge
    // is met in opposite directions by its two triangles, however thin the triangles are.
    let det = |o: usize, a: usize, b: usize, c: usize| -> i64 {
        let g = |k: usize| global(k).map(|x| x as i64);
        let (go, ga, gb, gc) = (g(o), g(a), g(b), g(c));
        let d = |p: [i64; 3]| [p[0] - go[0], p[1] - go[1], p[2] - go[2]];
        let (x, y, z) = (d(ga), d(gb), d(gc));
        x[0] * (y[1] * z[2] - y[2] * z[1]) - x[1] * (y[0] * z[2] - y[2] * z[0]) + x[2] * (y[0] * z[1] - y[1] * z[0])
    };
    // Stored as wound: outward by the right-hand rule (`build` turns them for the orientation).
    let mut push = |tri: [u32; 3]| {
        if tri[0] != tri[1] && tri[1] != tri[2] && tri[0] != tri[2] {
            out.triangles.push(tri);
        }
    };
    match (ins.len(), outs.len()) {
        (1, 3) | (3, 1) => {
            let (lone, others) = if ins.len() == 1 { (ins[0], &outs) } else { (outs[0], &ins) };
            let v: Vec<u32> = others.iter().map(|&o| vertex(lone, o)).collect();
            // Positive: the triangle's normal points away from the lone corner.
            let away = det(lone, others[0], others[1], others[2]) > 0;
            let keep = away == (ins.len() == 1);
            push(if keep { [v[0], v[1], v[2]] } else { [v[0], v[2], v[1]] });
        }
        _ => {
            // Two in, two out: a quad across the four crossing edges.
            let (a, b, c, d) = (vertex(ins[0], outs[0]), vertex(ins[0], outs[1]), vertex(ins[1], outs[1]), vertex(ins[1], outs[0]));
            if det(ins[0], outs[0], outs[1], ins[1]) > 0 {
                push([a, b, c]);
                push([a, c, d]);
            } else {
                push([a, c, b]);
                push([a, d, c]);
            }
        }
    }
}

fn float_param(name: &str, class: Class, ty: Type, values: Vec<f32>) -> Param {
    Param { name: name.into(), decl: Some(Decl { class, ty, array: 1 }), value: ParamValue::Float(values) }
}

/// Builds a Blobby into a triangle mesh (`None` when the surface is empty).
pub fn build(nleaf: i32, code: &[i32], floats: &[f32], params: &ParamList, ctx: &BuildCtx<'_>) -> Result<Option<PolyMesh>, GeomError> {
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
    let blended: Vec<&Param> = params.0.iter().filter(|p| matches!(p.decl, Some(d) if d.ty != Type::MPoint && matches!(d.class, Class::Vertex | Class::Varying | Class::FaceVarying | Class::FaceVertex))).collect();
    for p in &blended {
        let (Some(d), Some(v)) = (p.decl, p.value.as_floats()) else {
            return Err(invalid(format!("vertex variable \"{}\" must be numeric", p.name)));
        };
        let expected = nleaf * d.scalars_per_value();
        if v.len() != expected {
            return Err(GeomError::ParamCount { name: p.name.clone(), expected, got: v.len() });
        }
    }
    let lat = lattice_for(lo, hi, ctx);
    let mut mesh = polygonize(&prog, &lat, !blended.is_empty());
    if mesh.triangles.is_empty() {
        return Ok(None);
    }
    // An implicit surface has its own outside, so its normals point out of it whatever the
    // Orientation (as Aqsis draws blobbies). The triangles are wound outward by the right-hand
    // rule; RenderMan's default orientation ("outside" = left-handed) takes a polygon's normal
    // the other way, so they are turned round when the orientation is reversed, and the mesh's
    // flip for the transform's handedness then undoes nothing.
    let reversed = ctx.attrs.flip_normals != (ctx.object_to_camera.determinant() < 0.0);
    if reversed {
        for t in &mut mesh.triangles {
            t.swap(1, 2);
        }
    }
    let flat = |v: &[Vec3]| v.iter().flat_map(|p| p.to_array()).collect::<Vec<f32>>();
    let mut out = vec![float_param("P", Class::Vertex, Type::Point, flat(&mesh.positions)), float_param("N", Class::Vertex, Type::Normal, flat(&mesh.normals))];
    for p in blended {
        let (Some(d), Some(values)) = (p.decl, p.value.as_floats()) else { continue };
        let w = d.scalars_per_value();
        let mut blended_values = Vec::with_capacity(mesh.positions.len() * w);
        for weights in &mesh.weights_of {
            let total: f32 = weights.iter().map(|&(_, f)| f).sum();
            for c in 0..w {
                let v = if total > 0.0 {
                    weights.iter().map(|&(l, f)| f * values[l as usize * w + c]).sum::<f32>() / total
                } else {
                    values[c]
                };
                blended_values.push(v);
            }
        }
        out.push(Param { name: p.name.clone(), decl: Some(Decl { class: Class::Vertex, ..d }), value: ParamValue::Float(blended_values) });
    }
    // Constant and uniform variables (one value for the whole blobby) pass through as constant.
    for p in &params.0 {
        if let Some(d) = p.decl
            && d.ty != Type::MPoint
            && matches!(d.class, Class::Constant | Class::Uniform)
        {
            out.push(Param { name: p.name.clone(), decl: Some(Decl { class: Class::Constant, ..d }), value: p.value.clone() });
        }
    }
    let nverts = vec![3i32; mesh.triangles.len()];
    let verts: Vec<i32> = mesh.triangles.iter().flatten().map(|&v| v as i32).collect();
    polygon::build(None, Some(&nverts), Some(&verts), &ParamList(out), ctx)
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    fn ctx_build(nleaf: i32, code: &[i32], floats: &[f32], params: &ParamList) -> Result<Option<PolyMesh>, GeomError> {
        let attrs = crate::attrs::Attributes::default();
        let mut id = 0;
        let ctx = BuildCtx {
            object_to_camera: Mat4::from_translation(Vec3::new(0.0, 0.0, 10.0)),
            attrs: &attrs,
            attr_index: 0,
            ubasis: Mat4::IDENTITY,
            vbasis: Mat4::IDENTITY,
            ustep: 3,
            vstep: 3,
            next_id: &mut id,
            camera: None,
        };
        build(nleaf, code, floats, params, &ctx)
    }

    fn sphere(x: f32, y: f32, z: f32, s: f32) -> [f32; 16] {
        [s, 0.0, 0.0, 0.0, 0.0, s, 0.0, 0.0, 0.0, 0.0, s, 0.0, x, y, z, 1.0]
    }

    #[test]
    fn a_lone_ellipsoid_is_a_sphere_of_half_its_matrix_radius() {
        let prog = decode(1, &[1001, 0], &sphere(0.0, 0.0, 0.0, 2.0)).unwrap();
        let lat = Lattice { origin: Vec3::splat(-2.0), cell: 0.05, cells: [80; 3] };
        let mesh = polygonize(&prog, &lat, false);
        assert!(!mesh.triangles.is_empty());
        for (p, n) in mesh.positions.iter().zip(&mesh.normals) {
            assert!((p.length() - 1.0).abs() < 0.01, "vertex at radius {}", p.length());
            assert!(n.dot(p.normalize()) > 0.99, "normal not outward");
        }
        // Closed: every edge is shared by exactly two triangles, in opposite directions.
        let mut edges: HashMap<(u32, u32), i32> = HashMap::new();
        for t in &mesh.triangles {
            for k in 0..3 {
                let (a, b) = (t[k], t[(k + 1) % 3]);
                *edges.entry((a.min(b), a.max(b))).or_default() += if a < b { 1 } else { -1 };
            }
        }
        assert!(edges.values().all(|&c| c == 0), "open or inconsistently wound mesh");
    }

    #[test]
    fn operators_follow_rispec() {
        let two = [sphere(-0.4, 0.0, 0.0, 1.0), sphere(0.4, 0.0, 0.0, 1.0)].concat();
        let at = |code: &[i32], p: Vec3| {
            let prog = decode(2, code, &two).unwrap();
            let mut scratch = vec![0.0; prog.ops.len()];
            prog.field(p, &prog.leaves.clone(), &mut scratch)
        };
        let (a, b) = (falloff(0.64), falloff(0.0));
        let p = Vec3::new(0.4, 0.0, 0.0);
        assert!((at(&[1001, 0, 1001, 16, 0, 2, 0, 1], p) - (a + b)).abs() < 1e-6);
        assert!((at(&[1001, 0, 1001, 16, 1, 2, 0, 1], p) - a * b).abs() < 1e-6);
        assert!((at(&[1001, 0, 1001, 16, 2, 2, 0, 1], p) - b).abs() < 1e-6);
        assert!((at(&[1001, 0, 1001, 16, 3, 2, 0, 1], p) - a).abs() < 1e-6);
        assert!((at(&[1001, 0, 1001, 16, 4, 0, 1], p) - (a - b)).abs() < 1e-6);
        assert!((at(&[1001, 0, 1001, 16, 5, 0, 1], p) - a / b).abs() < 1e-6);
        assert!((at(&[1001, 0, 1001, 16, 6, 0, 7, 2], p) + a).abs() < 1e-6, "negate, then identity of it");
        // Without operators the leaves add up.
        assert!((at(&[1001, 0, 1001, 16], p) - (a + b)).abs() < 1e-6);
    }

    #[test]
    fn a_repelling_plane_cuts_a_ball_at_z_zero_and_leaves_its_far_side() {
        // A ball of radius 0.75 centred 0.1 below the plane (repel.rib's blob and plane).
        let ball = sphere(0.0, 0.0, -0.1, 1.5);
        let floats = [ball.as_slice(), &[0.4, 0.01, 0.3, 0.08]].concat();
        let lat = Lattice { origin: Vec3::splat(-1.0), cell: 0.02, cells: [100; 3] };
        let z_range = |prog: &Program| {
            let mesh = polygonize(prog, &lat, false);
            assert!(!mesh.triangles.is_empty() && mesh.positions.iter().all(|p| p.is_finite()));
            mesh.positions.iter().fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), p| (lo.min(p.z), hi.max(p.z)))
        };
        let (bottom, top) = z_range(&decode(2, &[1001, 0, 1003, 0, 16, 0, 2, 0, 1], &floats).unwrap());
        let (alone_bottom, alone_top) = z_range(&decode(1, &[1001, 0], &ball).unwrap());
        assert!((alone_top - 0.65).abs() < 0.03 && (alone_bottom + 0.85).abs() < 0.03, "the ball alone spans {alone_bottom}..{alone_top}");
        assert!(top < 0.0, "the blob reaches z = {top}, across the plane");
        assert!(top > -0.05, "the blob should reach up to the plane, reaches only {top}");
        assert!((bottom - alone_bottom).abs() < 1e-4, "beyond A the plane changes nothing: {bottom} against {alone_bottom}");
    }

    #[test]
    fn bad_code_is_a_clear_error() {
        let m = sphere(0.0, 0.0, 0.0, 1.0);
        assert!(matches!(decode(1, &[1001, 0, 0, 2, 0, 5], &m), Err(GeomError::Invalid(e)) if e.contains("operand 5")));
        assert!(matches!(decode(2, &[1001, 0], &m), Err(GeomError::Invalid(e)) if e.contains("nleaf")));
        assert!(matches!(decode(1, &[1001, 4], &m), Err(GeomError::Invalid(e)) if e.contains("past")));
        assert!(matches!(decode(1, &[1001], &m), Err(GeomError::Invalid(_))));
        assert!(matches!(decode(1, &[1003, 0, 0], &[0.0; 4]), Err(GeomError::Invalid(e)) if e.contains("must be positive")));
        assert!(matches!(decode(1, &[1003, 0, 2], &[1.0; 4]), Err(GeomError::Invalid(e)) if e.contains("past")));
        assert!(matches!(decode(1, &[1001, 0, 99], &m), Err(GeomError::Invalid(e)) if e.contains("unknown opcode 99")));
        // A dynamic blob op is skipped (its field is 0), the rest of the program kept.
        let dbo = decode(2, &[1001, 0, 9000, 2, 0, 0, 0, 2, 0, 1], &m).unwrap();
        let mut scratch = vec![0.0; dbo.ops.len()];
        assert_eq!(dbo.field(Vec3::ZERO, &dbo.leaves.clone(), &mut scratch), 1.0);
        assert!(matches!(decode(1, &[1001, 0, 9000, 2, 0, 0, 0, 2, 0, 1], &m), Err(GeomError::Invalid(e)) if e.contains("nleaf is 1 but the code array has 2 leaves")), "a dynamic blob op is a leaf");
        assert!(matches!(decode(1, &[1001, 0, 9000, 3, 0], &m), Err(GeomError::Invalid(e)) if e.contains("ends inside")));
        // What is drawn otherwise than asked is named, for the builder's located warnings.
        let strings = ["flat.zfile".to_string(), "dbo_plane".to_string()];
        let pref = Param { name: "Pref".into(), decl: Some(Decl { class: Class::Vertex, ty: Type::MPoint, array: 1 }), value: ParamValue::Float(vec![0.0; 16]) };
        let floats = [m.as_slice(), &[0.4, 0.01, 0.3, 0.08]].concat();
        let notes = notes(3, &[1001, 0, 1003, 0, 16, 9000, 2, 1, 0, 0, 3, 0, 1, 2], &floats, &strings, &ParamList(vec![pref]));
        assert_eq!(notes.len(), 3, "{notes:?}");
        assert!(notes[0].contains("flat.zfile") && notes[1].contains("dbo_plane") && notes[2].contains("Pref"), "{notes:?}");
        assert!(matches!(decode(1, &[1001, 0], &[0.0; 16]), Err(GeomError::Invalid(e)) if e.contains("singular")));
    }

    #[test]
    fn segment_blobs_are_capsules() {
        let mut f = vec![-1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0];
        f.extend(sphere(0.0, 0.0, 0.0, 1.0));
        let prog = decode(1, &[1002, 0], &f).unwrap();
        let mut s = vec![0.0; 1];
        let lv = prog.leaves.clone();
        // On the axis and beside the middle: the same falloff of the distance to the segment.
        assert!((prog.field(Vec3::new(0.3, 0.5, 0.0), &lv, &mut s) - falloff(0.25)).abs() < 1e-6);
        assert!((prog.field(Vec3::new(1.5, 0.0, 0.0), &lv, &mut s) - falloff(0.25)).abs() < 1e-6);
    }

    #[test]
    fn vertex_colours_blend_by_field() {
        let two = [sphere(-0.6, 0.0, 0.0, 1.0), sphere(0.6, 0.0, 0.0, 1.0)].concat();
        let cs = ParamList(vec![float_param("Cs", Class::Vertex, Type::Color, vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0])]);
        let mesh = ctx_build(2, &[1001, 0, 1001, 16, 0, 2, 0, 1], &two, &cs).unwrap().unwrap();
        assert!(!mesh.pieces.is_empty());
    }

    /// docs/numerics.md: 10,000 elements, no NaN, bounded lattice, finishes.
    #[test]
    fn a_blobby_of_ten_thousand_elements_stays_finite_and_bounded() {
        let n = 10_000usize;
        let mut floats = Vec::with_capacity(n * 16);
        let mut code = Vec::with_capacity(n * 2 + n + 2);
        // Deterministic scatter (no randomness): a golden-ratio spiral in a unit cube.
        for i in 0..n {
            let t = i as f32 * 0.618_034;
            let (x, y, z) = (t.fract(), (t * 1.618_034).fract(), i as f32 / n as f32);
            floats.extend(sphere(x * 10.0, y * 10.0, z * 10.0, 0.3));
            code.extend([1001, (i * 16) as i32]);
        }
        code.extend([0, n as i32]);
        code.extend(0..n as i32);
        let prog = decode(n as i32, &code, &floats).unwrap();
        assert!(prog.sum_only);
        let mesh = ctx_build(n as i32, &code, &floats, &ParamList::default()).unwrap().unwrap();
        assert!(mesh.points.iter().all(|p| p.is_finite()));
        assert!(mesh.pieces.len() < 4_000_000, "{} triangles", mesh.pieces.len());
    }
}
