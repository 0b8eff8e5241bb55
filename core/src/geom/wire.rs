//! The serialized form of a [`Shape`]: a piece carries only its own slice of the shared mesh
//! data, so forwarding one face of a 70k-face mesh to another worker does not ship the whole
//! mesh. Deserializing gives a standalone piece (its own small shared data, index 0).

use super::nurbs::NurbsSet;
use super::patch::PatchSet;
use super::polygon::{FacePiece, Pieces, PolyMesh};
use super::primvar::PrimVar;
use super::{CurveSet, ParamRange, PointSet, Quadric, Shape};
use crate::rib::request::Class;
use glam::Vec3;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::sync::Arc;

/// [`Shape`] on the wire: groups and pieces refer to compacted data starting at index 0.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub enum ShapeWire {
    /// All patches of `set`.
    Patches {
        /// Compacted patches.
        set: Arc<PatchSet>,
    },
    /// Patch 0 of `set`.
    Patch {
        /// The one patch.
        set: Arc<PatchSet>,
        /// Sub-range.
        range: ParamRange,
    },
    /// All pieces of `mesh`.
    Faces {
        /// Compacted pieces.
        mesh: Arc<PolyMesh>,
    },
    /// Piece 0 of `mesh`.
    Face {
        /// The one piece.
        mesh: Arc<PolyMesh>,
        /// Sub-range.
        range: ParamRange,
    },
    /// All spans of `set`.
    NurbsSpans {
        /// Compacted spans.
        set: Arc<NurbsSet>,
    },
    /// Span 0 of `set`.
    NurbsSpan {
        /// The one span.
        set: Arc<NurbsSet>,
        /// Sub-range.
        range: ParamRange,
    },
    /// A quadric.
    Quadric {
        /// The quadric (small).
        quadric: Arc<Quadric>,
        /// Sub-range.
        range: ParamRange,
    },
    /// All points of `set`.
    Points {
        /// Compacted points.
        set: Arc<PointSet>,
    },
    /// All segments of `set`.
    Curves {
        /// Compacted segments.
        set: Arc<CurveSet>,
    },
    /// Segment 0 of `set`.
    Curve {
        /// The one segment.
        set: Arc<CurveSet>,
        /// Sub-range.
        range: ParamRange,
    },
    /// A delayed archive: its deferred builds name requests of the frame's table, which
    /// travels once with the frame setup.
    Archive {
        /// Bound and deferred builds.
        archive: Arc<super::archive::Archive>,
    },
    /// A Blobby region over a set cut down to the leaves reaching it.
    Blobby {
        /// The set (only the region's leaves, when it is not the whole Blobby).
        set: Arc<super::blobby::BlobbySet>,
        /// The region.
        region: super::blobby::Region,
        /// Its leaves, numbered in `set`.
        leaves: Vec<u32>,
    },
}

/// Index remapping in first-use order.
#[derive(Default)]
pub(super) struct Remap {
    map: HashMap<u32, u32>,
    pub(super) old: Vec<u32>,
}

impl Remap {
    pub(super) fn get(&mut self, i: u32) -> u32 {
        let next = self.old.len() as u32;
        *self.map.entry(i).or_insert_with(|| {
            self.old.push(i);
            next
        })
    }
}

/// Values of `var` at the old value indices `old` (in that order).
pub(super) fn gather(var: &PrimVar, old: &[u32]) -> PrimVar {
    let w = var.width as usize;
    let mut values = Vec::with_capacity(old.len() * w);
    for &i in old {
        let i = i as usize;
        values.extend_from_slice(&var.values[i * w..(i + 1) * w]);
    }
    PrimVar { values, ..var.clone() }
}

fn full(set_len: usize, first: u32, count: u32) -> bool {
    first == 0 && count as usize == set_len
}

impl PatchSet {
    /// Patches `first..first+count` as a standalone set.
    pub fn extract(&self, first: u32, count: u32) -> PatchSet {
        let (f, n) = (first as usize, count as usize);
        let mut varying = Remap::default();
        let corners: Vec<[u32; 4]> = self.corners[f..f + n].iter().map(|c| c.map(|i| varying.get(i))).collect();
        let vars = self
            .vars
            .iter()
            .map(|v| {
                let w = v.width as usize;
                match v.class {
                    Class::Constant => v.clone(),
                    Class::Uniform => PrimVar { values: v.values[f * w..(f + n) * w].to_vec(), ..v.clone() },
                    Class::Varying | Class::FaceVarying => gather(v, &varying.old),
                    Class::Vertex | Class::FaceVertex => PrimVar { values: v.values[f * 16 * w..(f + n) * 16 * w].to_vec(), ..v.clone() },
                }
            })
            .collect();
        let mesh_uv = self.mesh_uv.get(f..f + n).map_or_else(Vec::new, <[[f32; 4]]>::to_vec);
        PatchSet { cps: self.cps[f * 16..(f + n) * 16].to_vec(), corners, vars, mesh_uv }
    }
}

impl PolyMesh {
    /// Pieces `first..first+count` as a standalone mesh.
    pub fn extract(&self, first: u32, count: u32) -> PolyMesh {
        let (mut corner, mut vertex, mut face) = (Remap::default(), Remap::default(), Remap::default());
        let pieces: Pieces = (first as usize..(first + count) as usize)
            .map(|i| {
                let p = self.pieces.get(i);
                FacePiece { corners: p.corners.map(|c| corner.get(c)), face: face.get(p.face) }
            })
            .collect();
        let corner_vertex: Vec<u32> = corner.old.iter().map(|&c| vertex.get(self.corner_vertex[c as usize])).collect();
        let points = vertex.old.iter().map(|&v| self.points[v as usize]).collect();
        let vars = self
            .vars
            .iter()
            .map(|v| match v.class {
                Class::Constant => v.clone(),
                Class::Uniform => gather(v, &face.old),
                Class::Varying | Class::Vertex => gather(v, &vertex.old),
                Class::FaceVarying | Class::FaceVertex => gather(v, &corner.old),
            })
            .collect();
        let face_normals = face.old.iter().map(|&f| self.face_normals.get(f as usize).copied().unwrap_or(Vec3::ZERO)).collect();
        PolyMesh { points, corner_vertex, pieces, vars, face_normals }
    }
}

impl From<Shape> for ShapeWire {
    fn from(s: Shape) -> Self {
        match s {
            Shape::Patches { set, first, count } => {
                let set = if full(set.len(), first, count) { set } else { Arc::new(set.extract(first, count)) };
                ShapeWire::Patches { set }
            }
            Shape::Patch { set, index, range } => {
                let set = if set.len() == 1 { set } else { Arc::new(set.extract(index, 1)) };
                ShapeWire::Patch { set, range }
            }
            Shape::Faces { mesh, first, count } => {
                let mesh = if full(mesh.pieces.len(), first, count) { mesh } else { Arc::new(mesh.extract(first, count)) };
                ShapeWire::Faces { mesh }
            }
            Shape::Face { mesh, index, range } => {
                let mesh = if mesh.pieces.len() == 1 { mesh } else { Arc::new(mesh.extract(index, 1)) };
                ShapeWire::Face { mesh, range }
            }
            Shape::Quadric { quadric, range } => ShapeWire::Quadric { quadric, range },
            Shape::NurbsSpans { set, first, count } => {
                let set = if full(set.len(), first, count) { set } else { Arc::new(set.extract(first, count)) };
                ShapeWire::NurbsSpans { set }
            }
            Shape::NurbsSpan { set, index, range } => {
                let set = if set.len() == 1 { set } else { Arc::new(set.extract(index, 1)) };
                ShapeWire::NurbsSpan { set, range }
            }
            Shape::Curves { set, first, count } => {
                let set = if full(set.len(), first, count) { set } else { Arc::new(set.extract(first, count)) };
                ShapeWire::Curves { set }
            }
            Shape::Points { set, first, count } => {
                let set = if full(set.len(), first, count) { set } else { Arc::new(set.extract(first, count)) };
                ShapeWire::Points { set }
            }
            Shape::Curve { set, index, range } => {
                let set = if set.len() == 1 { set } else { Arc::new(set.extract(index, 1)) };
                ShapeWire::Curve { set, range }
            }
            Shape::Archive { archive } => ShapeWire::Archive { archive },
            Shape::Blobby { set, region, leaves } => {
                if leaves.len() == set.leaf_count() {
                    ShapeWire::Blobby { set, region, leaves: leaves.to_vec() }
                } else {
                    let (set, leaves) = set.extract(&leaves);
                    ShapeWire::Blobby { set: Arc::new(set), region, leaves }
                }
            }
        }
    }
}

impl From<ShapeWire> for Shape {
    fn from(w: ShapeWire) -> Self {
        match w {
            ShapeWire::Patches { set } => {
                let count = set.len() as u32;
                Shape::Patches { set, first: 0, count }
            }
            ShapeWire::Patch { set, range } => Shape::Patch { set, index: 0, range },
            ShapeWire::Faces { mesh } => {
                let count = mesh.pieces.len() as u32;
                Shape::Faces { mesh, first: 0, count }
            }
            ShapeWire::Face { mesh, range } => Shape::Face { mesh, index: 0, range },
            ShapeWire::Quadric { quadric, range } => Shape::Quadric { quadric, range },
            ShapeWire::NurbsSpans { set } => {
                let count = set.len() as u32;
                Shape::NurbsSpans { set, first: 0, count }
            }
            ShapeWire::NurbsSpan { set, range } => Shape::NurbsSpan { set, index: 0, range },
            ShapeWire::Curves { set } => {
                let count = set.len() as u32;
                Shape::Curves { set, first: 0, count }
            }
            ShapeWire::Curve { set, range } => Shape::Curve { set, index: 0, range },
            ShapeWire::Points { set } => {
                let count = set.len() as u32;
                Shape::Points { set, first: 0, count }
            }
            ShapeWire::Archive { archive } => Shape::Archive { archive },
            ShapeWire::Blobby { set, region, leaves } => Shape::Blobby { set, region, leaves: Arc::new(leaves) },
        }
    }
}
