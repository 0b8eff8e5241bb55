//! Polygons and polygon meshes: every face is cut into bilinear pieces (convex faces into a fan
//! of quads, concave faces and faces with holes into triangles by `earcut` in their best-fit
//! plane; a triangle is a quad with a collapsed edge). One shared [`PolyMesh`] holds the points,
//! the face-corner table and the pieces ([`Pieces`]: 12 bytes a piece), so a triangle mesh holds
//! about as many bytes as its RIB has numbers as f32 (issue #2: at most 1.5×).

use super::primvar::{self, ClassCounts, Lookup, PrimVar};
use super::{BuildCtx, GeomError, ParamRange};
use crate::math::Bound3;
use crate::rib::request::{Class, ParamList};
use glam::{DVec3, Vec3};
use serde::{Deserialize, Serialize};

/// One bilinear piece of a face.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct FacePiece {
    /// Face-corner indices at parametric corners (0,0), (1,0), (0,1), (1,1).
    pub corners: [u32; 4],
    /// The face it belongs to (uniform index).
    pub face: u32,
}

/// A piece as stored: its corners as small offsets from the lowest one. The corners of a piece
/// all belong to one face, so for every face of fewer than 255 corners they fit in a byte each.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
struct PackedPiece {
    face: u32,
    /// The lowest corner, or (with [`WIDE`] offsets) an index into [`Pieces::wide`].
    base: u32,
    offsets: [u8; 4],
}

/// Offsets marking a piece whose corners are in [`Pieces::wide`]. No real piece has four equal
/// corners (it would have no area), so the marker is unambiguous.
const WIDE: [u8; 4] = [u8::MAX; 4];

/// The bilinear pieces of a mesh, 12 bytes each (20 for pieces of faces with 255 corners or
/// more, whose corners are kept whole).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Pieces {
    packed: Vec<PackedPiece>,
    wide: Vec<[u32; 4]>,
}

impl Pieces {
    /// Number of pieces.
    pub fn len(&self) -> usize {
        self.packed.len()
    }

    /// True when there are none.
    pub fn is_empty(&self) -> bool {
        self.packed.is_empty()
    }

    /// Piece `i`.
    #[inline]
    pub fn get(&self, i: usize) -> FacePiece {
        let p = self.packed[i];
        let corners = if p.offsets == WIDE { self.wide[p.base as usize] } else { p.offsets.map(|o| p.base + u32::from(o)) };
        FacePiece { corners, face: p.face }
    }

    /// Appends a piece.
    pub fn push(&mut self, piece: FacePiece) {
        let base = piece.corners.iter().copied().min().unwrap_or(0);
        let offsets = piece.corners.map(|c| u8::try_from(c - base).unwrap_or(u8::MAX));
        if offsets.contains(&u8::MAX) {
            self.packed.push(PackedPiece { face: piece.face, base: self.wide.len() as u32, offsets: WIDE });
            self.wide.push(piece.corners);
        } else {
            self.packed.push(PackedPiece { face: piece.face, base, offsets });
        }
    }

    /// Drops growth slack.
    pub fn shrink_to_fit(&mut self) {
        self.packed.shrink_to_fit();
        self.wide.shrink_to_fit();
    }

    /// Heap bytes held, by capacity.
    pub fn heap_bytes(&self) -> u64 {
        (self.packed.capacity() * std::mem::size_of::<PackedPiece>() + self.wide.capacity() * std::mem::size_of::<[u32; 4]>()) as u64
    }
}

impl FromIterator<FacePiece> for Pieces {
    fn from_iter<I: IntoIterator<Item = FacePiece>>(iter: I) -> Self {
        let mut pieces = Pieces::default();
        for p in iter {
            pieces.push(p);
        }
        pieces.shrink_to_fit();
        pieces
    }
}

/// Points, faces and primitive variables of one polygon request.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PolyMesh {
    /// Vertex positions, camera space.
    pub points: Vec<Vec3>,
    /// Face corner → vertex index.
    pub corner_vertex: Vec<u32>,
    /// The bilinear pieces.
    pub pieces: Pieces,
    /// Primitive variables.
    pub vars: Vec<PrimVar>,
    /// Unit normal of each face's plane (Newell's, of its whole outline; zero for a skipped
    /// face). Pieces use it as their geometric normal: a sliver triangle's own derivatives,
    /// from rounded camera-space points, can point tens of degrees off.
    pub face_normals: Vec<Vec3>,
}

/// Faces given as loops of face-corner indices (the first loop is the outline, the rest holes).
struct FaceLoops<'a> {
    /// Loop lengths per face, consecutive.
    nloops: &'a [usize],
    /// Corners per loop, consecutive.
    nverts: &'a [usize],
}

fn non_negative(name: &str, v: &[i32]) -> Result<Vec<usize>, GeomError> {
    v.iter().map(|&n| usize::try_from(n).map_err(|_| GeomError::Invalid(format!("negative value in {name}")))).collect()
}

/// Builds any of the four polygon requests. `verts` is `None` for Polygon/GeneralPolygon (the
/// corners are the points in order).
pub fn build(nloops: Option<&[i32]>, nverts: Option<&[i32]>, verts: Option<&[i32]>, params: &ParamList, ctx: &BuildCtx<'_>) -> Result<Option<PolyMesh>, GeomError> {
    build_at(nloops, nverts, verts, params, &ctx.object_to_camera)
}

/// [`build`] given only the object → camera matrix (all a polygon's build needs): what a
/// blobby region polygonized at render time, outside the scene builder, uses.
pub(super) fn build_at(
    nloops: Option<&[i32]>,
    nverts: Option<&[i32]>,
    verts: Option<&[i32]>,
    params: &ParamList,
    object_to_camera: &glam::Mat4,
) -> Result<Option<PolyMesh>, GeomError> {
    let npoints = primvar::position_count(params)?;
    let general_polygon = nloops.is_none() && verts.is_none() && nverts.is_some();
    let (nverts, corner_vertex): (Vec<usize>, Vec<u32>) = match (nverts, verts) {
        (None, _) => (vec![npoints], (0..npoints as u32).collect()),
        (Some(nv), None) => {
            let nv = non_negative("nverts", nv)?;
            let total: usize = nv.iter().sum();
            if total != npoints {
                return Err(GeomError::ParamCount { name: "P".into(), expected: total * 3, got: npoints * 3 });
            }
            (nv, (0..npoints as u32).collect())
        }
        (Some(nv), Some(vi)) => {
            let nv = non_negative("nverts", nv)?;
            let vi = non_negative("vertices", vi)?;
            let total: usize = nv.iter().sum();
            if total != vi.len() {
                return Err(GeomError::Invalid(format!("nverts sum to {total} but {} vertex indices given", vi.len())));
            }
            if let Some(&bad) = vi.iter().find(|&&i| i >= npoints) {
                return Err(GeomError::Invalid(format!("vertex index {bad} out of range ({npoints} points)")));
            }
            (nv, vi.into_iter().map(|i| i as u32).collect())
        }
    };
    let nloops: Vec<usize> = match nloops {
        Some(nl) => non_negative("nloops", nl)?,
        // GeneralPolygon: one face whose loops are all of nverts.
        None if general_polygon => vec![nverts.len()],
        None => vec![1; nverts.len()],
    };
    if nloops.iter().sum::<usize>() != nverts.len() {
        return Err(GeomError::Invalid("nloops do not match nverts".into()));
    }
    let nfaces = nloops.len();
    let counts = ClassCounts { uniform: nfaces, varying: npoints, vertex: npoints, facevarying: corner_vertex.len() };
    let mut points = primvar::positions(params, npoints, None)?;
    primvar::to_camera(&mut points, object_to_camera)?;
    let vars = primvar::collect(params, &counts, object_to_camera)?;
    let mut mesh = PolyMesh { points, corner_vertex, pieces: Pieces::default(), vars, face_normals: Vec::new() };
    mesh.cut_faces(&FaceLoops { nloops: &nloops, nverts: &nverts });
    if mesh.pieces.is_empty() {
        return Ok(None);
    }
    // The mesh lives as long as the frame: no growth slack.
    mesh.points.shrink_to_fit();
    mesh.corner_vertex.shrink_to_fit();
    mesh.pieces.shrink_to_fit();
    for v in &mut mesh.vars {
        v.values.shrink_to_fit();
    }
    mesh.vars.shrink_to_fit();
    Ok(Some(mesh))
}

impl PolyMesh {
    fn pos(&self, corner: u32) -> Vec3 {
        self.points[self.corner_vertex[corner as usize] as usize]
    }

    /// Cuts every face into pieces, skipping degenerate ones.
    fn cut_faces(&mut self, faces: &FaceLoops<'_>) {
        let mut earcut = earcut::Earcut::<f64>::new();
        let mut tris: Vec<u32> = Vec::new();
        let mut flat: Vec<[f64; 2]> = Vec::new();
        let mut holes: Vec<u32> = Vec::new();
        let mut loop_corners: Vec<u32> = Vec::new();
        let (mut loop_i, mut corner) = (0usize, 0u32);
        for (face, &nl) in faces.nloops.iter().enumerate() {
            let face = face as u32;
            loop_corners.clear();
            holes.clear();
            let mut outline_len = 0;
            for l in 0..nl {
                let n = faces.nverts[loop_i + l];
                if l > 0 {
                    holes.push(loop_corners.len() as u32);
                } else {
                    outline_len = n;
                }
                loop_corners.extend(corner..corner + n as u32);
                corner += n as u32;
            }
            loop_i += nl;
            let outline: Vec<u32> = self.dedup_loop(&loop_corners[..outline_len]);
            if outline.len() < 3 {
                continue;
            }
            let normal = newell(outline.iter().map(|&c| self.pos(c).as_dvec3()));
            self.face_normals.resize(face as usize + 1, Vec3::ZERO);
            if normal.length_squared() == 0.0 || !normal.is_finite() {
                continue;
            }
            self.face_normals[face as usize] = normal.normalize().as_vec3();
            if nl == 1 && self.is_convex(&outline, normal) {
                // Fan of quads (0, i, i+1, i+2), and a last triangle when one corner is left.
                let mut i = 1;
                while i + 2 < outline.len() {
                    let [a, b, c, d] = [outline[0], outline[i], outline[i + 1], outline[i + 2]];
                    self.push_piece([a, b, d, c], face);
                    i += 2;
                }
                if i + 1 < outline.len() {
                    self.push_piece([outline[0], outline[i], outline[i + 1], outline[i + 1]], face);
                }
                continue;
            }
            // Concave or holed: triangulate in the plane, dropping the normal's largest axis.
            let axis = normal.abs().max_position();
            let (ax, ay) = ((axis + 1) % 3, (axis + 2) % 3);
            flat.clear();
            flat.extend(loop_corners.iter().map(|&c| {
                let p = self.pos(c).as_dvec3();
                [p[ax], p[ay]]
            }));
            earcut.earcut(flat.iter().copied(), &holes, &mut tris);
            for t in tris.chunks_exact(3) {
                let [a, b, c] = [t[0], t[1], t[2]].map(|i| loop_corners[i as usize]);
                let (pa, pb, pc) = (self.pos(a).as_dvec3(), self.pos(b).as_dvec3(), self.pos(c).as_dvec3());
                // Keep the outline's winding so normals face the same way across the face.
                let (b, c) = if (pb - pa).cross(pc - pa).dot(normal) < 0.0 { (c, b) } else { (b, c) };
                self.push_piece([a, b, c, c], face);
            }
        }
    }

    /// The loop without consecutive duplicate positions (duplicate vertices).
    fn dedup_loop(&self, corners: &[u32]) -> Vec<u32> {
        let mut out: Vec<u32> = Vec::with_capacity(corners.len());
        for &c in corners {
            if out.last().is_none_or(|&l| self.pos(l) != self.pos(c)) {
                out.push(c);
            }
        }
        while out.len() > 1 && out.first().map(|&c| self.pos(c)) == out.last().map(|&c| self.pos(c)) {
            out.pop();
        }
        out
    }

    fn is_convex(&self, outline: &[u32], normal: DVec3) -> bool {
        let n = outline.len();
        let scale = normal.length();
        (0..n).all(|i| {
            let (a, b, c) = (self.pos(outline[i]).as_dvec3(), self.pos(outline[(i + 1) % n]).as_dvec3(), self.pos(outline[(i + 2) % n]).as_dvec3());
            (b - a).cross(c - b).dot(normal) >= -1e-9 * scale * scale
        })
    }

    /// Adds a piece unless it has no area.
    fn push_piece(&mut self, corners: [u32; 4], face: u32) {
        let [p00, p10, p01, p11] = corners.map(|c| self.pos(c).as_dvec3());
        let (d1, d2) = (p11 - p00, p01 - p10);
        let area = d1.cross(d2).length();
        // Diagonals less than a microradian apart: a sliver with no visible area.
        if area > 1e-6 * d1.length() * d2.length() && area > 0.0 {
            self.pieces.push(FacePiece { corners, face });
        }
    }

    /// Heap bytes of the mesh's own arrays (points, corner table, pieces; not the primitive
    /// variables), by capacity.
    pub fn heap_bytes(&self) -> u64 {
        (self.points.capacity() * std::mem::size_of::<Vec3>() + self.corner_vertex.capacity() * std::mem::size_of::<u32>()) as u64 + self.pieces.heap_bytes()
    }

    /// The four corner positions of piece `i`.
    #[inline]
    pub fn piece_points(&self, i: usize) -> [Vec3; 4] {
        self.pieces.get(i).corners.map(|c| self.pos(c))
    }

    /// Where the values of `class` live for piece `i`.
    pub fn lookup(&self, i: usize, class: Class) -> Lookup {
        let p = self.pieces.get(i);
        match class {
            Class::Constant => Lookup::Single(0),
            Class::Uniform => Lookup::Single(p.face as usize),
            Class::Varying | Class::Vertex => Lookup::Corners(p.corners.map(|c| self.corner_vertex[c as usize] as usize)),
            Class::FaceVarying | Class::FaceVertex => Lookup::Corners(p.corners.map(|c| c as usize)),
        }
    }

    /// Position and derivatives of piece `i` at (u, v).
    #[inline]
    pub fn eval(&self, i: usize, u: f32, v: f32) -> (Vec3, Vec3, Vec3) {
        let [a, b, c, d] = self.piece_points(i);
        bilinear(a, b, c, d, u, v)
    }

    /// Position of piece `i` at (u, v).
    #[inline]
    pub fn eval_p(&self, i: usize, u: f32, v: f32) -> Vec3 {
        let [a, b, c, d] = self.piece_points(i);
        bilinear(a, b, c, d, u, v).0
    }

    /// The geometric normal of piece `i`: its face's plane normal (unit), or `None` when the
    /// face has none (never for a piece that was kept).
    pub fn piece_normal(&self, i: usize) -> Option<Vec3> {
        let n = *self.face_normals.get(self.pieces.get(i).face as usize)?;
        (n != Vec3::ZERO && n.is_finite()).then_some(n)
    }

    /// A polygon without `s`, `t` takes them from its object-space x, y (RISpec's polygon
    /// parametrisation, and what PRMan's and Aqsis's images show), not from the pieces' u, v.
    /// Only primitives whose shaders may read s, t keep their object transform
    /// (`Attributes::object_to_camera`); the others keep the attribute defaults, unread.
    pub fn fill_object_st(&self, attrs: &crate::attrs::Attributes, grid: &mut crate::grid::Grid) {
        let Some(m) = attrs.object_to_camera else { return };
        let (has_s, has_t) = primvar::given_st(&self.vars);
        if has_s && has_t {
            return;
        }
        let to_object = glam::Mat4::from_cols_array(&m).inverse();
        if !to_object.is_finite() {
            return;
        }
        for k in 0..grid.len() {
            let p = to_object.project_point3(grid.p[k]);
            if !has_s {
                grid.s[k] = p.x;
            }
            if !has_t {
                grid.t[k] = p.y;
            }
        }
    }

    /// A triangle piece is a quad with its last corner doubled, so its u runs along a side
    /// that shrinks to a point; PRMan and Aqsis give a triangle the affine parameters of the
    /// parallelogram it is half of (u' = u·(1 − v), v' = v), which shaders reading u see.
    pub fn fill_triangle_uv(&self, i: usize, grid: &mut crate::grid::Grid) {
        let corners = self.pieces.get(i).corners;
        if corners[2] != corners[3] {
            return;
        }
        for (u, v) in grid.u.iter_mut().zip(&grid.v) {
            *u *= 1.0 - v;
        }
    }

    /// Fills `p`, `dpdu`, `dpdv` of a grid whose `u`, `v` are set.
    pub fn dice_positions(&self, i: usize, grid: &mut crate::grid::Grid) {
        let [a, b, c, d] = self.piece_points(i);
        for k in 0..grid.len() {
            let (p, pu, pv) = bilinear(a, b, c, d, grid.u[k], grid.v[k]);
            grid.p[k] = p;
            grid.dpdu[k] = pu;
            grid.dpdv[k] = pv;
        }
    }

    /// Bound of piece `i` over `r` (a bilinear patch lies in the hull of its corners).
    pub fn bound(&self, i: usize, r: &ParamRange) -> Bound3 {
        let [a, b, c, d] = self.piece_points(i);
        let at = |u: f32, v: f32| bilinear(a, b, c, d, u, v).0;
        Bound3::from_points([at(r.u0, r.v0), at(r.u1, r.v0), at(r.u0, r.v1), at(r.u1, r.v1)])
    }

    /// Bound of pieces `first..first+count`.
    pub fn group_bound(&self, first: usize, count: usize) -> Bound3 {
        let mut b = Bound3::EMPTY;
        for i in first..first + count {
            for p in self.piece_points(i) {
                b.extend(p);
            }
        }
        b
    }
}

/// The point at (u, v) of the bilinear piece with corners `[a, b, c, d]` (as [`PolyMesh::eval_p`]).
#[inline]
pub(crate) fn bilinear_point([a, b, c, d]: [Vec3; 4], u: f32, v: f32) -> Vec3 {
    bilinear(a, b, c, d, u, v).0
}

#[inline]
fn bilinear(a: Vec3, b: Vec3, c: Vec3, d: Vec3, u: f32, v: f32) -> (Vec3, Vec3, Vec3) {
    let bottom = a + u * (b - a);
    let top = c + u * (d - c);
    let p = bottom + v * (top - bottom);
    let pu = (1.0 - v) * (b - a) + v * (d - c);
    let pv = top - bottom;
    (p, pu, pv)
}

/// Newell's normal of a loop (its length is twice the area).
fn newell(pts: impl Iterator<Item = DVec3> + Clone) -> DVec3 {
    let first = pts.clone().next().unwrap_or(DVec3::ZERO);
    let mut n = DVec3::ZERO;
    let mut prev: Option<DVec3> = None;
    for p in pts.chain(std::iter::once(first)) {
        if let Some(q) = prev {
            let (q, p) = (q - first, p - first);
            n += DVec3::new((q.y - p.y) * (q.z + p.z), (q.z - p.z) * (q.x + p.x), (q.x - p.x) * (q.y + p.y));
        }
        prev = Some(p);
    }
    n
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pieces_pack_small_offsets_and_keep_wide_ones_whole() {
        let list = [
            FacePiece { corners: [10, 11, 13, 12], face: 3 },
            FacePiece { corners: [7, 8, 9, 9], face: 4 },
            // A piece of a face with more than 255 corners (earcut of a big outline).
            FacePiece { corners: [0, 300, 1000, 1000], face: 5 },
            FacePiece { corners: [u32::MAX - 3, u32::MAX - 1, u32::MAX, u32::MAX - 2], face: u32::MAX },
        ];
        let pieces: Pieces = list.iter().copied().collect();
        assert_eq!(pieces.len(), 4);
        for (i, p) in list.iter().enumerate() {
            assert_eq!(pieces.get(i), *p);
        }
        assert_eq!(pieces.wide.len(), 1, "only the big face's piece is stored whole");
        assert_eq!(std::mem::size_of::<PackedPiece>(), 12);
    }

    #[test]
    fn newell_normal_of_a_counter_clockwise_square_is_plus_z() {
        let sq = [DVec3::new(0.0, 0.0, 0.0), DVec3::new(1.0, 0.0, 0.0), DVec3::new(1.0, 1.0, 0.0), DVec3::new(0.0, 1.0, 0.0)];
        let n = newell(sq.iter().copied());
        assert!((n - DVec3::new(0.0, 0.0, 2.0)).length() < 1e-12, "{n}");
    }
}
