//! Catmull-Clark subdivision surfaces (`SubdivisionMesh "catmull-clark"` and
//! `HierarchicalSubdivisionMesh`), turned into bicubic Bezier patches of a [`PatchSet`].
//!
//! The rules are the ones OpenSubdiv documents (what PRMan does): semi-sharp creases with uniform
//! sharpness decrement and fractional blending where a vertex's rule changes, corners, holes
//! (they shape their neighbours but are not drawn) and `interpolateboundary` (0 none: faces
//! touching the boundary are not drawn; 1 edges and corners; 2 edges only).
//!
//! One global step makes every face a quad. A quad whose four corners are regular (interior,
//! valence 4, no sharpness around) is exactly a bicubic B-spline patch of its 16 neighbours.
//! Any other quad is subdivided locally (its one-ring only) up to [`MAX_DEPTH`] more levels;
//! the children that are still irregular become Coons patches bounded by the limit curves of
//! their edges: exact cubic B-spline limit curves between regular vertices, cubic Hermite curves
//! from limit positions and limit tangents elsewhere. Every patch (regular ones included) takes
//! its four boundary curves from one function of the edge's own vertices, so neighbours share
//! their edges whatever their depths, and the edge stitching of the renderer does the rest.
//!
//! Vertex variables follow the position (they are extra coordinates of every control point);
//! varying and facevarying variables are interpolated bilinearly over each face (RISpec's
//! linear facevarying interpolation); uniform ones are constant per original face.

use super::patch::PatchSet;
use super::primvar::{self, ClassCounts};
use super::{BuildCtx, GeomError};
use crate::rib::request::{Class, ParamList};
use glam::Vec3;
use std::collections::HashMap;

/// Sharpness at and above which an edge or vertex is infinitely sharp (RenderMan's convention).
pub const INFINITELY_SHARP: f32 = 10.0;

/// Levels of local subdivision below the first global one. Each level leaves a quarter of the
/// area near an extraordinary vertex (or along an infinitely sharp crease) to approximate.
pub const MAX_DEPTH: u32 = 3;

/// How boundary edges are interpolated (`interpolateboundary` integer argument).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BoundaryMode {
    /// No interpolation: faces with a boundary vertex are not drawn.
    None,
    /// Boundary edges are infinitely sharp creases; vertices of a single face stay smooth.
    EdgeOnly,
    /// Boundary edges are infinitely sharp creases and vertices of a single face are corners.
    EdgeAndCorner,
}

/// The tags of a subdivision mesh, in terms of its control mesh.
#[derive(Clone, Debug)]
pub struct Tags {
    /// Edge sharpness keyed by (lower, higher) vertex index.
    pub creases: HashMap<(u32, u32), f32>,
    /// Vertex sharpness.
    pub corners: HashMap<u32, f32>,
    /// Faces not drawn.
    pub holes: Vec<u32>,
    /// Boundary interpolation.
    pub boundary: BoundaryMode,
}

/// One tag of a `HierarchicalSubdivisionMesh` or `SubdivisionMesh`, with its arguments.
pub struct TagArgs<'a> {
    /// Tag name.
    pub name: &'a str,
    /// Integer arguments.
    pub ints: &'a [i32],
    /// Float arguments.
    pub floats: &'a [f32],
}

/// Splits the flat tag arrays of a subdivision request into per-tag slices (checking counts).
/// `nargs` holds two counts per tag (ints, floats), or three (ints, floats, strings) when
/// `per_tag` is 3 (the hierarchical form); the string arguments are not used.
pub fn split_tags<'a>(tags: &'a [String], nargs: &[i32], per_tag: usize, ints: &'a [i32], floats: &'a [f32]) -> Result<Vec<TagArgs<'a>>, GeomError> {
    if nargs.len() != tags.len() * per_tag {
        return Err(GeomError::Invalid(format!("{} tags need {} nargs values, got {}", tags.len(), tags.len() * per_tag, nargs.len())));
    }
    let (mut ni, mut nf) = (0usize, 0usize);
    let mut out = Vec::with_capacity(tags.len());
    for (k, name) in tags.iter().enumerate() {
        let (ci, cf) = (nargs[k * per_tag], nargs[k * per_tag + 1]);
        if ci < 0 || cf < 0 {
            return Err(GeomError::Invalid(format!("tag \"{name}\": negative argument count")));
        }
        let (ci, cf) = (ci as usize, cf as usize);
        let (Some(i), Some(f)) = (ints.get(ni..ni + ci), floats.get(nf..nf + cf)) else {
            return Err(GeomError::Invalid(format!("tag \"{name}\": its arguments run past the end of intargs/floatargs")));
        };
        out.push(TagArgs { name, ints: i, floats: f });
        ni += ci;
        nf += cf;
    }
    Ok(out)
}

/// Reads the tags (unknown ones are warned about and ignored).
pub fn parse_tags(tags: &[TagArgs<'_>], npoints: usize, nfaces: usize) -> Result<Tags, GeomError> {
    let mut t = Tags { creases: HashMap::new(), corners: HashMap::new(), holes: Vec::new(), boundary: BoundaryMode::None };
    let vertex = |name: &str, i: i32| -> Result<u32, GeomError> {
        if i >= 0 && (i as usize) < npoints { Ok(i as u32) } else { Err(GeomError::Invalid(format!("tag \"{name}\": vertex {i} out of range (0..{npoints})"))) }
    };
    let sharpness = |name: &str, s: f32| -> Result<f32, GeomError> {
        if s.is_nan() { Err(GeomError::Invalid(format!("tag \"{name}\": sharpness is NaN"))) } else { Ok(s.clamp(0.0, INFINITELY_SHARP)) }
    };
    for tag in tags {
        match tag.name {
            "crease" => {
                if tag.ints.len() < 2 || tag.floats.is_empty() {
                    return Err(GeomError::Invalid("tag \"crease\" needs at least two vertices and a sharpness".into()));
                }
                for (k, pair) in tag.ints.windows(2).enumerate() {
                    let (a, b) = (vertex("crease", pair[0])?, vertex("crease", pair[1])?);
                    // One sharpness for the chain, or one per edge.
                    let s = sharpness("crease", *tag.floats.get(k).filter(|_| tag.floats.len() > 1).unwrap_or(&tag.floats[0]))?;
                    if a != b && s > 0.0 {
                        t.creases.insert((a.min(b), a.max(b)), s);
                    }
                }
            }
            "corner" => {
                if tag.floats.is_empty() && !tag.ints.is_empty() {
                    return Err(GeomError::Invalid("tag \"corner\" needs a sharpness".into()));
                }
                for (k, &i) in tag.ints.iter().enumerate() {
                    let s = sharpness("corner", *tag.floats.get(k).filter(|_| tag.floats.len() > 1).unwrap_or(&tag.floats[0]))?;
                    if s > 0.0 {
                        t.corners.insert(vertex("corner", i)?, s);
                    }
                }
            }
            "hole" => {
                for &f in tag.ints {
                    if f < 0 || f as usize >= nfaces {
                        return Err(GeomError::Invalid(format!("tag \"hole\": face {f} out of range (0..{nfaces})")));
                    }
                    t.holes.push(f as u32);
                }
            }
            "interpolateboundary" => {
                t.boundary = match tag.ints.first().copied().unwrap_or(1) {
                    0 => BoundaryMode::None,
                    1 => BoundaryMode::EdgeAndCorner,
                    2 => BoundaryMode::EdgeOnly,
                    m => return Err(GeomError::Invalid(format!("tag \"interpolateboundary\": unknown mode {m} (0, 1 or 2)"))),
                };
            }
            // Facevarying values are always interpolated linearly here, so these change nothing.
            "facevaryinginterpolateboundary" | "facevaryingpropagatecorners" => {}
            other => tracing::warn!("SubdivisionMesh: unknown tag \"{other}\" ignored"),
        }
    }
    Ok(t)
}

/// Where a face of a subdivided mesh lies in the control mesh: its original face, which quad
/// of that face's first subdivision, and its corners' parameters in that quad.
#[derive(Clone, Copy, Debug)]
struct Origin {
    face: u32,
    quad: u32,
    uv: [[f32; 2]; 4],
}

/// A polygon mesh with `w` coordinates per vertex (position first, then vertex variables).
#[derive(Clone, Debug)]
struct Mesh {
    w: usize,
    data: Vec<f64>,
    starts: Vec<usize>,
    verts: Vec<u32>,
    creases: HashMap<(u32, u32), f32>,
    corners: HashMap<u32, f32>,
    hole: Vec<bool>,
    origin: Vec<Origin>,
    boundary: BoundaryMode,
}

/// Adjacency of a [`Mesh`].
struct Topo {
    /// Directed edge (a, b) → (face, position of a in it).
    half: HashMap<(u32, u32), (u32, u32)>,
    /// Per vertex: neighbours along edges, in increasing order.
    nbrs: Vec<Vec<u32>>,
    /// Per vertex: incident faces, in increasing order.
    faces: Vec<Vec<u32>>,
}

fn key(a: u32, b: u32) -> (u32, u32) {
    (a.min(b), a.max(b))
}

fn decrement(s: f32) -> f32 {
    if s >= INFINITELY_SHARP { s } else { (s - 1.0).max(0.0) }
}

/// How a vertex moves under subdivision.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Rule {
    Smooth,
    Crease,
    Corner,
}

fn rule(sharp_edges: usize, vertex_sharpness: f32) -> Rule {
    if vertex_sharpness > 0.0 || sharp_edges > 2 {
        Rule::Corner
    } else if sharp_edges == 2 {
        Rule::Crease
    } else {
        Rule::Smooth
    }
}

impl Mesh {
    fn nfaces(&self) -> usize {
        self.starts.len() - 1
    }
    fn face(&self, f: usize) -> &[u32] {
        &self.verts[self.starts[f]..self.starts[f + 1]]
    }
    fn nverts(&self) -> usize {
        self.data.len() / self.w
    }
    fn point(&self, v: u32) -> &[f64] {
        &self.data[v as usize * self.w..(v as usize + 1) * self.w]
    }
    fn pos(&self, v: u32) -> glam::DVec3 {
        let p = self.point(v);
        glam::DVec3::new(p[0], p[1], p[2])
    }

    fn topo(&self) -> Result<Topo, GeomError> {
        let n = self.nverts();
        let mut half = HashMap::with_capacity(self.verts.len());
        let mut nbrs = vec![Vec::new(); n];
        let mut faces = vec![Vec::new(); n];
        for f in 0..self.nfaces() {
            let fv = self.face(f);
            for (k, &a) in fv.iter().enumerate() {
                let b = fv[(k + 1) % fv.len()];
                if a == b {
                    return Err(GeomError::Invalid(format!("face {f} repeats vertex {a}")));
                }
                if half.insert((a, b), (f as u32, k as u32)).is_some() {
                    return Err(GeomError::Invalid(format!("edge {a}-{b} is used twice in the same direction (non-manifold or inconsistently oriented faces)")));
                }
                nbrs[a as usize].push(b);
                nbrs[b as usize].push(a);
                faces[a as usize].push(f as u32);
            }
        }
        for l in nbrs.iter_mut().chain(faces.iter_mut()) {
            l.sort_unstable();
            l.dedup();
        }
        Ok(Topo { half, nbrs, faces })
    }

    fn is_boundary(&self, t: &Topo, a: u32, b: u32) -> bool {
        !t.half.contains_key(&(a, b)) || !t.half.contains_key(&(b, a))
    }

    fn edge_sharpness(&self, t: &Topo, a: u32, b: u32) -> f32 {
        if self.is_boundary(t, a, b) { INFINITELY_SHARP } else { self.creases.get(&key(a, b)).copied().unwrap_or(0.0) }
    }

    fn vertex_sharpness(&self, t: &Topo, v: u32) -> f32 {
        let s = self.corners.get(&v).copied().unwrap_or(0.0);
        let single_face = t.faces[v as usize].len() == 1;
        if self.boundary == BoundaryMode::EdgeAndCorner && single_face { INFINITELY_SHARP } else { s }
    }

    /// One Catmull-Clark step. Children of face `f` with `n` corners are faces
    /// `starts[f]..starts[f]+n` of the result, child `k` starting at the vertex point of corner `k`.
    fn subdivide(&self, t: &Topo) -> Mesh {
        let (w, nv, nf) = (self.w, self.nverts(), self.nfaces());
        // Edges in first-use order.
        let mut edge_id: HashMap<(u32, u32), u32> = HashMap::with_capacity(self.verts.len());
        let mut edges: Vec<(u32, u32)> = Vec::with_capacity(self.verts.len());
        for f in 0..nf {
            let fv = self.face(f);
            for (k, &a) in fv.iter().enumerate() {
                let b = fv[(k + 1) % fv.len()];
                edge_id.entry(key(a, b)).or_insert_with(|| {
                    edges.push(key(a, b));
                    (edges.len() - 1) as u32
                });
            }
        }
        let ne = edges.len();
        let mut fps = vec![0.0f64; nf * w];
        for f in 0..nf {
            let fv = self.face(f);
            let inv = 1.0 / fv.len() as f64;
            for &v in fv {
                for (o, x) in fps[f * w..(f + 1) * w].iter_mut().zip(self.point(v)) {
                    *o += x * inv;
                }
            }
        }
        let face_point = |f: u32| &fps[f as usize * w..(f as usize + 1) * w];
        let mut rest = vec![0.0f64; ne * w];
        let mut vps = vec![0.0f64; nv * w];
        // Edge points.
        for (e, &(a, b)) in edges.iter().enumerate() {
            let out = &mut rest[e * w..(e + 1) * w];
            let s = self.edge_sharpness(t, a, b);
            let (pa, pb) = (self.point(a), self.point(b));
            let adjacent = [t.half.get(&(a, b)), t.half.get(&(b, a))];
            for c in 0..w {
                let mid = 0.5 * (pa[c] + pb[c]);
                out[c] = if s >= 1.0 {
                    mid
                } else {
                    let (f1, f2) = match adjacent {
                        [Some(&(f1, _)), Some(&(f2, _))] => (f1.min(f2), f1.max(f2)),
                        _ => {
                            out[c] = mid;
                            continue;
                        }
                    };
                    let smooth = 0.25 * (pa[c] + pb[c] + face_point(f1)[c] + face_point(f2)[c]);
                    smooth + (mid - smooth) * f64::from(s)
                };
            }
        }
        // Vertex points.
        let mut smooth = vec![0.0f64; w];
        let mut crease = vec![0.0f64; w];
        for v in 0..nv as u32 {
            let out = v as usize * w;
            let p = self.point(v);
            let nb = &t.nbrs[v as usize];
            let n = nb.len();
            if n == 0 {
                vps[out..out + w].copy_from_slice(p);
                continue;
            }
            let sharp: Vec<(u32, f32)> = nb.iter().map(|&b| (b, self.edge_sharpness(t, v, b))).filter(|&(_, s)| s > 0.0).collect();
            let vs = self.vertex_sharpness(t, v);
            let parent = rule(sharp.len(), vs);
            let child = rule(sharp.iter().filter(|&&(_, s)| decrement(s) > 0.0).count(), decrement(vs));
            // Smooth rule (only meaningful for interior vertices; boundary ones are never smooth).
            let interior = nb.iter().all(|&b| !self.is_boundary(t, v, b));
            let smooth_valid = interior && n >= 3;
            if smooth_valid {
                let fs = &t.faces[v as usize];
                let nf_inv = 1.0 / fs.len() as f64;
                let nn = n as f64;
                for c in 0..w {
                    let q: f64 = fs.iter().map(|&f| face_point(f)[c]).sum::<f64>() * nf_inv;
                    let r: f64 = nb.iter().map(|&b| 0.5 * (p[c] + self.point(b)[c])).sum::<f64>() / nn;
                    smooth[c] = (q + 2.0 * r + (nn - 3.0) * p[c]) / nn;
                }
            } else {
                smooth.copy_from_slice(p);
            }
            let crease_of = |out: &mut [f64]| {
                if sharp.len() >= 2 {
                    let (a, b) = (self.point(sharp[0].0), self.point(sharp[1].0));
                    for c in 0..w {
                        out[c] = (a[c] + 6.0 * p[c] + b[c]) / 8.0;
                    }
                } else {
                    out.copy_from_slice(p);
                }
            };
            let value_of = |r: Rule, out: &mut [f64], crease: &mut [f64]| match r {
                Rule::Smooth => out.copy_from_slice(&smooth),
                Rule::Crease => {
                    crease_of(crease);
                    out.copy_from_slice(crease);
                }
                Rule::Corner => out.copy_from_slice(p),
            };
            let mut pv = vec![0.0f64; w];
            value_of(parent, &mut pv, &mut crease);
            if parent != child && parent != Rule::Smooth {
                // Fractional sharpness of what stops being sharp at this level.
                let mut total = 0.0f64;
                let mut count = 0usize;
                for &(_, s) in &sharp {
                    if decrement(s) <= 0.0 {
                        total += f64::from(s);
                        count += 1;
                    }
                }
                if vs > 0.0 && decrement(vs) <= 0.0 {
                    total += f64::from(vs);
                    count += 1;
                }
                let alpha = if count > 0 { (total / count as f64).clamp(0.0, 1.0) } else { 1.0 };
                let mut cv = vec![0.0f64; w];
                value_of(child, &mut cv, &mut crease);
                for c in 0..w {
                    pv[c] = alpha * pv[c] + (1.0 - alpha) * cv[c];
                }
            }
            vps[out..out + w].copy_from_slice(&pv);
        }
        let mut data = vps;
        data.extend_from_slice(&fps);
        data.extend_from_slice(&rest);
        // Child faces, tags and origins.
        let mut starts = Vec::with_capacity(self.verts.len() + 1);
        let mut verts = Vec::with_capacity(self.verts.len() * 4);
        let mut hole = Vec::with_capacity(self.verts.len());
        let mut origin = Vec::with_capacity(self.verts.len());
        starts.push(0);
        let edge_point = |a: u32, b: u32| (nv + nf) as u32 + edge_id[&key(a, b)];
        for f in 0..nf {
            let fv = self.face(f);
            let n = fv.len();
            let o = self.origin[f];
            for k in 0..n {
                let (prev, cur, next) = (fv[(k + n - 1) % n], fv[k], fv[(k + 1) % n]);
                verts.extend_from_slice(&[cur, edge_point(cur, next), (nv + f) as u32, edge_point(prev, cur)]);
                starts.push(verts.len());
                hole.push(self.hole[f]);
                origin.push(if o.quad == u32::MAX {
                    Origin { face: o.face, quad: k as u32, uv: [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]] }
                } else {
                    let uv = o.uv;
                    let mid = |a: [f32; 2], b: [f32; 2]| [0.5 * (a[0] + b[0]), 0.5 * (a[1] + b[1])];
                    let centre = mid(mid(uv[0], uv[2]), mid(uv[1], uv[3]));
                    Origin { face: o.face, quad: o.quad, uv: [uv[k], mid(uv[k], uv[(k + 1) % 4]), centre, mid(uv[(k + 3) % 4], uv[k])] }
                });
            }
        }
        let mut creases = HashMap::new();
        for (&(a, b), &s) in &self.creases {
            let s = decrement(s);
            if let Some(&e) = edge_id.get(&(a, b)).filter(|_| s > 0.0) {
                let m = (nv + nf) as u32 + e;
                creases.insert(key(a, m), s);
                creases.insert(key(m, b), s);
            }
        }
        let corners = self.corners.iter().map(|(&v, &s)| (v, decrement(s))).filter(|&(_, s)| s > 0.0).collect();
        Mesh { w, data, starts, verts, creases, corners, hole, origin, boundary: self.boundary }
    }

    /// The faces sharing a vertex with face `f`, as a mesh of their own (vertices renumbered in
    /// increasing order), and the index of `f` in it.
    fn one_ring(&self, t: &Topo, f: usize) -> (Mesh, usize) {
        let mut faces: Vec<u32> = self.face(f).iter().flat_map(|&v| t.faces[v as usize].iter().copied()).collect();
        faces.sort_unstable();
        faces.dedup();
        let mut used: Vec<u32> = faces.iter().flat_map(|&g| self.face(g as usize).iter().copied()).collect();
        used.sort_unstable();
        used.dedup();
        let remap: HashMap<u32, u32> = used.iter().enumerate().map(|(i, &v)| (v, i as u32)).collect();
        let mut data = Vec::with_capacity(used.len() * self.w);
        for &v in &used {
            data.extend_from_slice(self.point(v));
        }
        let mut starts = vec![0];
        let mut verts = Vec::new();
        let mut centre = 0;
        for (i, &g) in faces.iter().enumerate() {
            if g as usize == f {
                centre = i;
            }
            verts.extend(self.face(g as usize).iter().map(|v| remap[v]));
            starts.push(verts.len());
        }
        let creases = self.creases.iter().filter_map(|(&(a, b), &s)| Some((key(*remap.get(&a)?, *remap.get(&b)?), s))).collect();
        let corners = self.corners.iter().filter_map(|(v, &s)| Some((*remap.get(v)?, s))).collect();
        let hole = faces.iter().map(|&g| self.hole[g as usize]).collect();
        let origin = faces.iter().map(|&g| self.origin[g as usize]).collect();
        (Mesh { w: self.w, data, starts, verts, creases, corners, hole, origin, boundary: self.boundary }, centre)
    }
}

/// The limit behaviour of a vertex of a subdivided (all-quad) mesh.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Kind {
    /// Interior, valence 4, nothing sharp around: the B-spline case.
    Regular,
    /// Interior, smooth (at most one sharp edge: a dart), any valence.
    Smooth,
    /// On a crease or boundary between these two neighbours.
    Crease(u32, u32),
    /// Fixed.
    Corner,
}

/// Limit data of the vertices of one mesh, computed once per vertex so that every edge curve
/// through a vertex uses the same numbers.
struct Limits<'a> {
    mesh: &'a Mesh,
    topo: &'a Topo,
    cache: HashMap<u32, (Kind, Vec<f64>, Option<glam::DVec3>)>,
}

impl<'a> Limits<'a> {
    fn new(mesh: &'a Mesh, topo: &'a Topo) -> Self {
        Limits { mesh, topo, cache: HashMap::new() }
    }

    fn kind(&self, v: u32) -> Kind {
        let (m, t) = (self.mesh, self.topo);
        let nb = &t.nbrs[v as usize];
        let sharp: Vec<u32> = nb.iter().copied().filter(|&b| m.edge_sharpness(t, v, b) > 0.0).collect();
        let vs = m.vertex_sharpness(t, v);
        let quads = t.faces[v as usize].iter().all(|&f| m.face(f as usize).len() == 4);
        let interior = nb.iter().all(|&b| !m.is_boundary(t, v, b));
        match rule(sharp.len(), vs) {
            Rule::Corner => Kind::Corner,
            Rule::Crease => Kind::Crease(sharp[0], sharp[1]),
            Rule::Smooth if !interior || !quads || nb.len() < 3 => Kind::Corner,
            Rule::Smooth if nb.len() == 4 && sharp.is_empty() && t.faces[v as usize].len() == 4 => Kind::Regular,
            Rule::Smooth => Kind::Smooth,
        }
    }

    /// Edge neighbours `e[i]` and diagonal points `d[i]` (between `e[i]` and `e[i+1]`) around an
    /// interior vertex of quads, in order; `None` if the ring does not close.
    fn ring(&self, v: u32) -> Option<(Vec<u32>, Vec<u32>)> {
        let (m, t) = (self.mesh, self.topo);
        let f0 = *t.faces[v as usize].first()?;
        let fv = m.face(f0 as usize);
        let k = fv.iter().position(|&x| x == v)?;
        let (mut e, mut d) = (Vec::new(), Vec::new());
        let first = fv[(k + 1) % 4];
        let mut cur = (first, fv[(k + 2) % 4], fv[(k + 3) % 4]);
        for _ in 0..=t.faces[v as usize].len() {
            e.push(cur.0);
            d.push(cur.1);
            let next = cur.2;
            if next == first {
                return Some((e, d));
            }
            let &(g, p) = t.half.get(&(v, next))?;
            let gv = m.face(g as usize);
            if gv.len() != 4 {
                return None;
            }
            let p = p as usize;
            cur = (gv[(p + 1) % 4], gv[(p + 2) % 4], gv[(p + 3) % 4]);
        }
        None
    }

    /// Kind, limit point (all coordinates) and limit normal (smooth vertices) of `v`.
    fn get(&mut self, v: u32) -> &(Kind, Vec<f64>, Option<glam::DVec3>) {
        if !self.cache.contains_key(&v) {
            let value = self.compute(v);
            self.cache.insert(v, value);
        }
        &self.cache[&v]
    }

    fn compute(&self, v: u32) -> (Kind, Vec<f64>, Option<glam::DVec3>) {
        let m = self.mesh;
        let w = m.w;
        let p = m.point(v);
        let mut kind = self.kind(v);
        if matches!(kind, Kind::Regular | Kind::Smooth) {
            if let Some((e, d)) = self.ring(v) {
                let n = e.len() as f64;
                let mut out = vec![0.0; w];
                for c in 0..w {
                    let se: f64 = e.iter().map(|&x| m.point(x)[c]).sum();
                    let sd: f64 = d.iter().map(|&x| m.point(x)[c]).sum();
                    out[c] = (n * n * p[c] + 4.0 * se + sd) / (n * (n + 5.0));
                }
                let (mut t1, mut t2) = (glam::DVec3::ZERO, glam::DVec3::ZERO);
                let step = std::f64::consts::TAU / n;
                let an = 1.0 + step.cos() + (step / 2.0).cos() * (2.0 * (9.0 + step.cos())).sqrt();
                for i in 0..e.len() {
                    let (a0, a1) = (step * i as f64, step * (i + 1) as f64);
                    t1 += an * a0.cos() * m.pos(e[i]) + (a0.cos() + a1.cos()) * m.pos(d[i]);
                    t2 += an * a0.sin() * m.pos(e[i]) + (a0.sin() + a1.sin()) * m.pos(d[i]);
                }
                let normal = t1.cross(t2);
                let normal = (normal.length_squared() > 0.0 && normal.is_finite()).then(|| normal.normalize());
                return (kind, out, normal);
            }
            kind = Kind::Corner;
        }
        match kind {
            Kind::Crease(a, b) => {
                let (pa, pb) = (m.point(a), m.point(b));
                let out = (0..w).map(|c| (pa[c] + 4.0 * p[c] + pb[c]) / 6.0).collect();
                (kind, out, None)
            }
            _ => (kind, p.to_vec(), None),
        }
    }

    /// Bezier control points (4 × w coordinates) of the limit curve of edge a → b.
    fn edge_curve(&mut self, a: u32, b: u32, out: &mut [f64]) {
        let w = self.mesh.w;
        let (ka, la, na) = self.get(a).clone();
        let (kb, lb, nb) = self.get(b).clone();
        out[..w].copy_from_slice(&la);
        out[3 * w..].copy_from_slice(&lb);
        let blends = if ka == Kind::Regular && kb == Kind::Regular { self.row_blend(a, b).zip(self.row_blend(b, a)) } else { None };
        if let Some((ca, cb)) = blends {
            for c in 0..w {
                out[w + c] = (ca[c] * 2.0 + cb[c]) / 3.0;
                out[2 * w + c] = (ca[c] + cb[c] * 2.0) / 3.0;
            }
            return;
        }
        let ta = self.tangent(a, b, ka, na);
        let tb = self.tangent(b, a, kb, nb);
        for c in 0..w {
            out[w + c] = la[c] + ta[c] / 3.0;
            out[2 * w + c] = lb[c] + tb[c] / 3.0;
        }
    }

    /// For a regular vertex `a` and its neighbour `b`: `(4a + l + r) / 6` with `l`, `r` the
    /// neighbours of `a` across the edge (the B-spline row blend at `a`).
    fn row_blend(&self, a: u32, b: u32) -> Option<Vec<f64>> {
        let (e, _) = self.ring(a)?;
        let i = e.iter().position(|&x| x == b)?;
        let (l, r) = (self.mesh.point(e[(i + 1) % 4]), self.mesh.point(e[(i + 3) % 4]));
        let p = self.mesh.point(a);
        Some((0..self.mesh.w).map(|c| (4.0 * p[c] + (l[c] + r[c])) / 6.0).collect())
    }

    /// Limit tangent (per unit of edge parameter) at `a` along the edge to `b`.
    fn tangent(&self, a: u32, b: u32, kind: Kind, normal: Option<glam::DVec3>) -> Vec<f64> {
        let m = self.mesh;
        let (pa, pb) = (m.point(a), m.point(b));
        let mut t: Vec<f64> = (0..m.w).map(|c| pb[c] - pa[c]).collect();
        match kind {
            Kind::Crease(x, y) if b == x || b == y => {
                let other = if b == x { y } else { x };
                let po = m.point(other);
                for c in 0..m.w {
                    t[c] = 0.5 * (pb[c] - po[c]);
                }
            }
            Kind::Regular | Kind::Smooth => {
                if let Some(n) = normal {
                    let d = glam::DVec3::new(t[0], t[1], t[2]);
                    let d = d - n * n.dot(d);
                    t[0] = d.x;
                    t[1] = d.y;
                    t[2] = d.z;
                }
            }
            _ => {}
        }
        t
    }
}

/// Patches accumulated from a mesh: 16 Bezier points (w coordinates each, u fastest) and the
/// origin of each.
#[derive(Default)]
struct Out {
    bez: Vec<f64>,
    origin: Vec<Origin>,
    /// Whether each patch is an exact B-spline patch (else a Coons approximation).
    regular: Vec<bool>,
}

/// B-spline → Bezier for one span of a uniform cubic B-spline.
const BSPLINE_TO_BEZIER: [[f64; 4]; 4] =
    [[1.0 / 6.0, 4.0 / 6.0, 1.0 / 6.0, 0.0], [0.0, 4.0 / 6.0, 2.0 / 6.0, 0.0], [0.0, 2.0 / 6.0, 4.0 / 6.0, 0.0], [0.0, 1.0 / 6.0, 4.0 / 6.0, 1.0 / 6.0]];

/// The 4×4 control points (`g[j][i]`, u along i) of regular quad `f`, or `None`.
fn regular_grid(m: &Mesh, t: &Topo, f: usize) -> Option<[[u32; 4]; 4]> {
    let across = |a: u32, b: u32| -> Option<[u32; 4]> {
        let &(g, p) = t.half.get(&(b, a))?;
        let gv = m.face(g as usize);
        if gv.len() != 4 {
            return None;
        }
        let p = p as usize;
        Some([gv[p], gv[(p + 1) % 4], gv[(p + 2) % 4], gv[(p + 3) % 4]])
    };
    let c = m.face(f);
    let mut g = [[0u32; 4]; 4];
    g[1][1] = c[0];
    g[1][2] = c[1];
    g[2][2] = c[2];
    g[2][1] = c[3];
    let bottom = across(c[0], c[1])?;
    g[0][1] = bottom[2];
    g[0][2] = bottom[3];
    let right = across(c[1], c[2])?;
    g[1][3] = right[2];
    g[2][3] = right[3];
    let top = across(c[2], c[3])?;
    g[3][2] = top[2];
    g[3][1] = top[3];
    let left = across(c[3], c[0])?;
    g[2][0] = left[2];
    g[1][0] = left[3];
    g[0][0] = across(c[0], g[0][1])?[3];
    g[0][3] = across(g[0][2], c[1])?[2];
    g[3][3] = across(c[2], g[3][2])?[3];
    g[3][0] = across(g[3][1], c[3])?[2];
    Some(g)
}

#[allow(clippy::needless_range_loop)] // (i, j) index the Bezier grid and the conversion alike
/// Emits the patch of quad `f` of `m`: B-spline interior if regular, Coons otherwise, boundary
/// curves always from [`Limits::edge_curve`].
fn emit(m: &Mesh, lim: &mut Limits<'_>, f: usize, regular: Option<[[u32; 4]; 4]>, out: &mut Out) {
    let w = m.w;
    let c = m.face(f);
    let base = out.bez.len();
    out.bez.resize(base + 16 * w, 0.0);
    let at = |i: usize, j: usize| base + (j * 4 + i) * w;
    let mut curve = vec![0.0; 4 * w];
    if let Some(g) = regular {
        for j in 0..4 {
            for i in 0..4 {
                let o = at(i, j);
                for (b, rb) in BSPLINE_TO_BEZIER[j].iter().enumerate() {
                    if *rb == 0.0 {
                        continue;
                    }
                    for (a, ra) in BSPLINE_TO_BEZIER[i].iter().enumerate() {
                        if *ra == 0.0 {
                            continue;
                        }
                        let p = m.point(g[b][a]);
                        for k in 0..w {
                            out.bez[o + k] += rb * ra * p[k];
                        }
                    }
                }
            }
        }
    }
    // Boundary curves: bottom c0→c1 (j = 0), top c3→c2 (j = 3), left c0→c3 (i = 0), right c1→c2.
    let edges = [(c[0], c[1], 0usize, true), (c[3], c[2], 3, true), (c[0], c[3], 0, false), (c[1], c[2], 3, false)];
    for (a, b, line, along_u) in edges {
        lim.edge_curve(a, b, &mut curve);
        for s in 0..4 {
            let o = if along_u { at(s, line) } else { at(line, s) };
            out.bez[o..o + w].copy_from_slice(&curve[s * w..(s + 1) * w]);
        }
    }
    if regular.is_none() {
        // Coons patch: ruled in u + ruled in v − bilinear, all in Bezier form.
        for j in 1..3 {
            for i in 1..3 {
                let (fu, fv) = (i as f64 / 3.0, j as f64 / 3.0);
                let o = at(i, j);
                for k in 0..w {
                    let p = |i: usize, j: usize| out.bez[at(i, j) + k];
                    let ruled_v = (1.0 - fv) * p(i, 0) + fv * p(i, 3);
                    let ruled_u = (1.0 - fu) * p(0, j) + fu * p(3, j);
                    let bilinear = (1.0 - fv) * ((1.0 - fu) * p(0, 0) + fu * p(3, 0)) + fv * ((1.0 - fu) * p(0, 3) + fu * p(3, 3));
                    out.bez[o + k] = ruled_u + ruled_v - bilinear;
                }
            }
        }
    }
    out.origin.push(m.origin[f]);
    out.regular.push(regular.is_some());
}

/// Turns every drawn face of an all-quad mesh into patches, subdividing irregular ones locally.
fn patches_of(m: &Mesh, t: &Topo, faces: &[usize], depth: u32, out: &mut Out) {
    let mut lim = Limits::new(m, t);
    for &f in faces {
        if m.hole[f] || m.face(f).len() != 4 {
            continue;
        }
        let regular = m.face(f).iter().all(|&v| lim.get(v).0 == Kind::Regular);
        let grid = if regular { regular_grid(m, t, f) } else { None };
        if grid.is_some() || depth >= MAX_DEPTH {
            emit(m, &mut lim, f, grid, out);
            continue;
        }
        let (ring, centre) = m.one_ring(t, f);
        let Ok(rt) = ring.topo() else {
            emit(m, &mut lim, f, None, out);
            continue;
        };
        let sub = ring.subdivide(&rt);
        let Ok(st) = sub.topo() else {
            emit(m, &mut lim, f, None, out);
            continue;
        };
        let first = ring.starts[centre];
        patches_of(&sub, &st, &[first, first + 1, first + 2, first + 3], depth + 1, out);
    }
}

/// The patches of a control mesh (faces touching the boundary become holes when the boundary
/// is not interpolated).
fn limit_patches(mesh: &mut Mesh) -> Result<Out, GeomError> {
    let topo = mesh.topo()?;
    if mesh.boundary == BoundaryMode::None {
        // Without boundary interpolation the limit surface stops short of the boundary: faces
        // touching it still shape their neighbours but are not drawn.
        for f in 0..mesh.nfaces() {
            let fv = mesh.face(f);
            let touches = fv.iter().any(|&v| topo.nbrs[v as usize].iter().any(|&b| mesh.is_boundary(&topo, v, b)));
            if touches {
                mesh.hole[f] = true;
            }
        }
    }
    let level1 = mesh.subdivide(&topo);
    let topo1 = level1.topo()?;
    let mut out = Out::default();
    let all: Vec<usize> = (0..level1.nfaces()).collect();
    patches_of(&level1, &topo1, &all, 0, &mut out);
    Ok(out)
}

/// Builds a `SubdivisionMesh` (or `HierarchicalSubdivisionMesh`) into one [`PatchSet`].
pub fn build(scheme: &str, nverts: &[i32], verts: &[i32], tags: &[TagArgs<'_>], params: &ParamList, ctx: &BuildCtx<'_>) -> Result<Option<PatchSet>, GeomError> {
    match scheme {
        "catmull-clark" => {}
        "loop" => return Err(GeomError::Unsupported("SubdivisionMesh scheme \"loop\"".into())),
        s => return Err(GeomError::Invalid(format!("unknown subdivision scheme \"{s}\""))),
    }
    let npoints = primvar::position_count(params)?;
    let mut starts = Vec::with_capacity(nverts.len() + 1);
    starts.push(0usize);
    for (f, &n) in nverts.iter().enumerate() {
        if n < 3 {
            return Err(GeomError::Invalid(format!("face {f} has {n} vertices (at least 3)")));
        }
        starts.push(starts[f] + n as usize);
    }
    let total = *starts.last().unwrap_or(&0);
    if total != verts.len() {
        return Err(GeomError::ParamCount { name: "vertices".into(), expected: total, got: verts.len() });
    }
    let mut vidx = Vec::with_capacity(verts.len());
    for &v in verts {
        if v < 0 || v as usize >= npoints {
            return Err(GeomError::Invalid(format!("vertex index {v} out of range (0..{npoints})")));
        }
        vidx.push(v as u32);
    }
    let tags = parse_tags(tags, npoints, nverts.len())?;
    let pts = primvar::positions(params, npoints, None)?;
    let counts = ClassCounts { uniform: nverts.len(), varying: npoints, vertex: npoints, facevarying: total };
    let mut vars = primvar::collect_in_object_space(params, &counts)?;

    // Control points: position, then every vertex variable.
    let vertex_vars: Vec<usize> = (0..vars.len()).filter(|&i| matches!(vars[i].class, Class::Vertex)).collect();
    let w = 3 + vertex_vars.iter().map(|&i| vars[i].width as usize).sum::<usize>();
    let mut data = Vec::with_capacity(npoints * w);
    for (k, p) in pts.iter().enumerate() {
        data.extend(p.to_array().iter().map(|&x| f64::from(x)));
        for &i in &vertex_vars {
            let vw = vars[i].width as usize;
            data.extend(vars[i].values[k * vw..(k + 1) * vw].iter().map(|&x| f64::from(x)));
        }
    }
    let nf = nverts.len();
    let mut hole = vec![false; nf];
    for &h in &tags.holes {
        hole[h as usize] = true;
    }
    let mut mesh = Mesh {
        w,
        data,
        starts,
        verts: vidx,
        creases: tags.creases,
        corners: tags.corners,
        hole,
        origin: (0..nf as u32).map(|face| Origin { face, quad: u32::MAX, uv: [[0.0; 2]; 4] }).collect(),
        boundary: tags.boundary,
    };
    let out = limit_patches(&mut mesh)?;
    let npatch = out.origin.len();
    if npatch == 0 {
        return Ok(None);
    }
    if !out.bez.iter().all(|x| x.is_finite()) {
        return Err(GeomError::Invalid("subdivision produced non-finite points".into()));
    }

    let mut cps: Vec<Vec3> = (0..npatch * 16)
        .map(|k| {
            let o = k * w;
            Vec3::new(out.bez[o] as f32, out.bez[o + 1] as f32, out.bez[o + 2] as f32)
        })
        .collect();
    primvar::to_camera(&mut cps, &ctx.object_to_camera)?;
    let corners: Vec<[u32; 4]> = (0..npatch as u32).map(|p| [4 * p, 4 * p + 1, 4 * p + 2, 4 * p + 3]).collect();
    let mut column = 3;
    let original = &mesh;
    for var in vars.iter_mut() {
        let vw = var.width as usize;
        match var.class {
            Class::Constant => {}
            Class::Vertex | Class::FaceVertex => {
                let mut values = Vec::with_capacity(npatch * 16 * vw);
                for k in 0..npatch * 16 {
                    values.extend(out.bez[k * w + column..k * w + column + vw].iter().map(|&x| x as f32));
                }
                column += vw;
                var.values = values;
            }
            Class::Uniform => {
                var.values = out.origin.iter().flat_map(|o| var.values[o.face as usize * vw..(o.face as usize + 1) * vw].to_vec()).collect();
            }
            Class::Varying | Class::FaceVarying => {
                let mut values = Vec::with_capacity(npatch * 4 * vw);
                for o in &out.origin {
                    let fv = original.face(o.face as usize);
                    let n = fv.len();
                    let start = original.starts[o.face as usize];
                    let value = |corner: usize, c: usize| -> f64 {
                        let idx = if var.class == Class::Varying { fv[corner % n] as usize } else { start + corner % n };
                        f64::from(var.values[idx * vw + c])
                    };
                    let k = o.quad as usize;
                    // Lookup order of a patch's corners: (0,0), (1,0), (0,1), (1,1).
                    for uv in [o.uv[0], o.uv[1], o.uv[3], o.uv[2]] {
                        let (u, v) = (f64::from(uv[0]), f64::from(uv[1]));
                        for c in 0..vw {
                            let q0 = value(k, c);
                            let q1 = 0.5 * (value(k, c) + value(k + 1, c));
                            let q2 = (0..n).map(|i| value(i, c)).sum::<f64>() / n as f64;
                            let q3 = 0.5 * (value(k + n - 1, c) + value(k, c));
                            let x = (1.0 - u) * (1.0 - v) * q0 + u * (1.0 - v) * q1 + u * v * q2 + (1.0 - u) * v * q3;
                            values.push(x as f32);
                        }
                    }
                }
                var.values = values;
            }
        }
    }
    primvar::vars_to_camera(params, &mut vars, &ctx.object_to_camera)?;
    Ok(Some(PatchSet { cps, corners, vars, mesh_uv: Vec::new() }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DVec3;

    fn mesh(points: &[[f64; 3]], faces: &[&[u32]]) -> Mesh {
        let mut starts = vec![0];
        let mut verts = Vec::new();
        for f in faces {
            verts.extend_from_slice(f);
            starts.push(verts.len());
        }
        Mesh {
            w: 3,
            data: points.iter().flatten().copied().collect(),
            starts,
            verts,
            creases: HashMap::new(),
            corners: HashMap::new(),
            hole: vec![false; faces.len()],
            origin: (0..faces.len() as u32).map(|face| Origin { face, quad: u32::MAX, uv: [[0.0; 2]; 4] }).collect(),
            boundary: BoundaryMode::EdgeAndCorner,
        }
    }

    fn cube() -> Mesh {
        let p = [[-1.0, -1.0, -1.0], [1.0, -1.0, -1.0], [1.0, 1.0, -1.0], [-1.0, 1.0, -1.0], [-1.0, -1.0, 1.0], [1.0, -1.0, 1.0], [1.0, 1.0, 1.0], [-1.0, 1.0, 1.0]];
        mesh(&p, &[&[0, 3, 2, 1], &[4, 5, 6, 7], &[0, 1, 5, 4], &[1, 2, 6, 5], &[2, 3, 7, 6], &[3, 0, 4, 7]])
    }

    #[allow(clippy::needless_range_loop)]
    fn bezier_point(bez: &[f64], w: usize, s: f64, t: f64) -> DVec3 {
        let b = |x: f64| [(1.0 - x).powi(3), 3.0 * x * (1.0 - x).powi(2), 3.0 * x * x * (1.0 - x), x.powi(3)];
        let (bu, bv) = (b(s), b(t));
        let mut p = DVec3::ZERO;
        for j in 0..4 {
            for i in 0..4 {
                let o = (j * 4 + i) * w;
                p += DVec3::new(bez[o], bez[o + 1], bez[o + 2]) * (bu[i] * bv[j]);
            }
        }
        p
    }

    /// Largest distance between the patches and the limit points of the mesh subdivided
    /// `levels` times after the first step, matched by parameter: (over exact patches, overall).
    fn limit_error(m: &Mesh, levels: u32) -> (f64, f64, usize) {
        let mut ours = m.clone();
        let out = limit_patches(&mut ours).expect("patches");
        let mut reference = m.clone();
        let t = reference.topo().expect("topology");
        reference = reference.subdivide(&t);
        for _ in 0..levels {
            let t = reference.topo().expect("topology");
            reference = reference.subdivide(&t);
        }
        let rt = reference.topo().expect("topology");
        let mut lim = Limits::new(&reference, &rt);
        let (mut exact, mut all, mut matched) = (0.0f64, 0.0f64, 0usize);
        for f in 0..reference.nfaces() {
            let o = reference.origin[f];
            for (c, &v) in reference.face(f).iter().enumerate() {
                let lp = lim.get(v).1.clone();
                let target = DVec3::new(lp[0], lp[1], lp[2]);
                let uv = o.uv[c].map(f64::from);
                for (k, po) in out.origin.iter().enumerate() {
                    if po.face != o.face || po.quad != o.quad {
                        continue;
                    }
                    let [u0, u1, u3] = [po.uv[0], po.uv[1], po.uv[3]].map(|x| x.map(f64::from));
                    let (a, b) = ([u1[0] - u0[0], u1[1] - u0[1]], [u3[0] - u0[0], u3[1] - u0[1]]);
                    let det = a[0] * b[1] - a[1] * b[0];
                    let d = [uv[0] - u0[0], uv[1] - u0[1]];
                    let (s, tt) = ((d[0] * b[1] - d[1] * b[0]) / det, (a[0] * d[1] - a[1] * d[0]) / det);
                    if !(-1e-9..=1.0 + 1e-9).contains(&s) || !(-1e-9..=1.0 + 1e-9).contains(&tt) {
                        continue;
                    }
                    let e = (bezier_point(&out.bez[k * 16 * 3..(k + 1) * 16 * 3], 3, s, tt) - target).length();
                    all = all.max(e);
                    if out.regular[k] {
                        exact = exact.max(e);
                    }
                    matched += 1;
                }
            }
        }
        (exact, all, matched)
    }

    #[test]
    fn patches_match_the_limit_surface_of_a_many_times_subdivided_cube() {
        let (exact, all, matched) = limit_error(&cube(), 5);
        assert!(matched > 10_000, "{matched} points compared");
        assert!(exact < 1e-9, "exact B-spline patches are off the limit surface by {exact}");
        // Coons patches around the valence-3 corners: a small fraction of the size 2 cube.
        assert!(all < 5e-3, "largest distance to the limit surface {all}");
    }

    /// Boundary curves (4 control points each) of every patch.
    fn boundary_curves(out: &Out) -> Vec<[DVec3; 4]> {
        let p = |k: usize, i: usize, j: usize| {
            let o = (k * 16 + j * 4 + i) * 3;
            DVec3::new(out.bez[o], out.bez[o + 1], out.bez[o + 2])
        };
        let mut curves = Vec::new();
        for k in 0..out.origin.len() {
            curves.push([0, 1, 2, 3].map(|i| p(k, i, 0)));
            curves.push([0, 1, 2, 3].map(|i| p(k, i, 3)));
            curves.push([0, 1, 2, 3].map(|j| p(k, 0, j)));
            curves.push([0, 1, 2, 3].map(|j| p(k, 3, j)));
        }
        curves
    }

    #[test]
    fn neighbouring_patches_share_their_edge_curves() {
        // Exact B-spline patches, Coons patches and creases side by side, from separate local
        // subdivisions: wherever two patches meet along a whole edge, the edge's Bezier control
        // points agree (to rounding), so the surface has no crack before dicing.
        let mut m = cube();
        m.creases.insert((0, 1), 2.5);
        m.creases.insert((4, 5), INFINITELY_SHARP);
        let out = limit_patches(&mut m).expect("patches");
        let curves = boundary_curves(&out);
        let (mut pairs, mut worst) = (0usize, 0.0f64);
        for (i, a) in curves.iter().enumerate() {
            for b in &curves[i + 1..] {
                let reversed = [b[3], b[2], b[1], b[0]];
                for c in [*b, reversed] {
                    if (a[0] - c[0]).length() < 1e-9 && (a[3] - c[3]).length() < 1e-9 {
                        pairs += 1;
                        worst = worst.max((a[1] - c[1]).length()).max((a[2] - c[2]).length());
                    }
                }
            }
        }
        assert!(pairs > 200, "{pairs} shared edges found");
        assert!(worst < 1e-9, "shared edges differ by {worst}");
    }

    #[test]
    fn semi_sharp_and_infinitely_sharp_creases_stay_near_the_limit_surface() {
        let mut m = cube();
        m.creases.insert((0, 1), 2.5);
        m.creases.insert((1, 2), 2.5);
        m.creases.insert((4, 5), INFINITELY_SHARP);
        m.creases.insert((5, 6), INFINITELY_SHARP);
        m.corners.insert(7, 1.5);
        let (exact, all, _) = limit_error(&m, 5);
        assert!(exact < 1e-9, "exact patches off by {exact}");
        assert!(all < 2e-2, "largest distance to the limit surface {all}");
    }

    #[test]
    fn a_regular_grid_is_exactly_its_b_spline_patches() {
        // 5×5 points, 4×4 quads, boundary interpolated: the inner faces are exact.
        let pts: Vec<[f64; 3]> = (0..25).map(|i| [f64::from(i % 5), f64::from(i / 5), (f64::from(i) * 0.37).sin()]).collect();
        let faces: Vec<Vec<u32>> = (0..16u32)
            .map(|q| {
                let (x, y) = (q % 4, q / 4);
                let a = y * 5 + x;
                vec![a, a + 1, a + 6, a + 5]
            })
            .collect();
        let refs: Vec<&[u32]> = faces.iter().map(|f| f.as_slice()).collect();
        let (exact, all, _) = limit_error(&mesh(&pts, &refs), 4);
        assert!(exact < 1e-9, "exact patches off by {exact}");
        assert!(all < 5e-2, "boundary patches off by {all}");
    }

    #[test]
    fn a_vertex_of_valence_20_gives_finite_bounded_patches() {
        let mut pts = vec![[0.0, 0.0, 1.0]];
        let ring: Vec<u32> = (1..=20).collect();
        for i in 0..20 {
            let a = std::f64::consts::TAU * f64::from(i) / 20.0;
            pts.push([a.cos(), a.sin(), 0.0]);
        }
        let mut faces: Vec<Vec<u32>> = (0..20).map(|i| vec![0, ring[i], ring[(i + 1) % 20]]).collect();
        faces.push(ring.iter().rev().copied().collect());
        let refs: Vec<&[u32]> = faces.iter().map(|f| f.as_slice()).collect();
        let mut m = mesh(&pts, &refs);
        let out = limit_patches(&mut m).expect("patches");
        assert!(out.bez.iter().all(|x| x.is_finite()));
        // 80 level-1 quads, each at most 3 per level plus a remainder per corner.
        assert!(out.origin.len() < 80 * 4 * (3 * MAX_DEPTH as usize + 1), "{} patches", out.origin.len());
        let (exact, all, _) = limit_error(&m, 4);
        assert!(exact < 1e-9 && all < 5e-2, "errors {exact} {all}");
    }

    #[test]
    fn a_crease_of_sharpness_a_million_is_infinitely_sharp_and_finite() {
        let tags = [TagArgs { name: "crease", ints: &[0, 1, 2], floats: &[1e6] }];
        let t = parse_tags(&tags, 8, 6).expect("tags");
        assert_eq!(t.creases.get(&(0, 1)), Some(&INFINITELY_SHARP));
        let mut m = cube();
        m.creases = t.creases;
        let out = limit_patches(&mut m).expect("patches");
        assert!(out.bez.iter().all(|x| x.is_finite()));
        // The crease edge's limit is the B-spline of its control polygon: its middle stays on it.
        let (_, all, _) = limit_error(&m, 5);
        assert!(all < 2e-2, "{all}");
    }

    #[test]
    fn bad_tags_are_reported() {
        let tags = vec!["crease".to_string()];
        assert!(split_tags(&tags, &[2], 2, &[0], &[1.0]).is_err(), "ints run past the end");
        assert!(split_tags(&tags, &[2, 1, 0], 2, &[0, 1], &[1.0]).is_err(), "nargs count");
        let ok = split_tags(&tags, &[2, 1], 2, &[0, 9], &[1.0]).expect("counts fine");
        assert!(parse_tags(&ok, 8, 6).is_err(), "vertex 9 of 8");
        let ib = [TagArgs { name: "interpolateboundary", ints: &[7], floats: &[] }];
        assert!(parse_tags(&ib, 8, 6).is_err(), "mode 7");
        let ib = [TagArgs { name: "interpolateboundary", ints: &[2], floats: &[] }];
        assert_eq!(parse_tags(&ib, 8, 6).expect("edge only").boundary, BoundaryMode::EdgeOnly);
    }

    #[test]
    fn holes_and_unsupported_boundaries_draw_fewer_faces() {
        let mut m = cube();
        let all = limit_patches(&mut m.clone()).expect("patches").origin.len();
        m.hole[0] = true;
        let out = limit_patches(&mut m).expect("patches");
        assert!(out.origin.len() < all && out.origin.iter().all(|o| o.face != 0));
        // An open grid without boundary interpolation: only faces away from the boundary.
        let pts: Vec<[f64; 3]> = (0..16).map(|i| [f64::from(i % 4), f64::from(i / 4), 0.0]).collect();
        let faces: Vec<Vec<u32>> = (0..9u32)
            .map(|q| {
                let (x, y) = (q % 3, q / 3);
                let a = y * 4 + x;
                vec![a, a + 1, a + 5, a + 4]
            })
            .collect();
        let refs: Vec<&[u32]> = faces.iter().map(|f| f.as_slice()).collect();
        let mut g = mesh(&pts, &refs);
        g.boundary = BoundaryMode::None;
        let out = limit_patches(&mut g).expect("patches");
        assert!(!out.origin.is_empty() && out.origin.iter().all(|o| o.face == 4));
    }

    #[test]
    fn non_manifold_meshes_are_refused() {
        let p = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [1.0, 1.0, 0.0]];
        let mut m = mesh(&p, &[&[0, 1, 2], &[0, 1, 3]]);
        assert!(matches!(limit_patches(&mut m), Err(GeomError::Invalid(_))));
    }
}
