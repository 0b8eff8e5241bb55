//! How much memory a loaded scene holds, against the numbers its RIB holds.
//!
//! Issue #2 sets a target: the parsed scene within 1.5× the size of its numbers as f32. This
//! module measures both sides exactly, by accounting rather than sampling:
//!
//! - [`NumberCount`] is an [`RiTarget`] that counts every number the parser hands over
//!   (positional arguments, index arrays and parameter values, archives included);
//! - [`scene_memory`] adds up the heap bytes the loaded [`Scene`] keeps: the primitive list,
//!   each shared shape (counted once however many split pieces point at it) with its primitive
//!   variables, and the per-frame tables (attributes, lights, displays).
//!
//! Vec sizes are their *capacities*, so growth slack is counted; `Arc` blocks count their two
//! reference counters. What is not counted: the allocator's own per-block bookkeeping, and the
//! builder's transient state (dropped once the scene is built).

use super::Scene;
use crate::geom::primvar::PrimVar;
use crate::geom::{PatchSet, PolyMesh, Quadric, Shape};
use crate::rib::{Request, RiTarget, SourceLoc, TargetAbort};
use std::collections::HashSet;
use std::mem::size_of;

/// Packs a finished frame's primitives for the frame's lifetime: the lone bicubic patches that
/// carry no primitive variables (one `Patch` request each, as most patch scenes are written) move
/// their control points into one shared [`PatchSet`], and the list drops its growth slack.
///
/// A patch of its own costs an `Arc` block and a set (about 100 bytes) beside its 192 bytes of
/// control points; pooled, it costs its control points and corner indices only. A pooled patch is
/// the same piece (same control points, same key), so splitting, dicing and the wire form (which
/// extracts a piece's own patch) are unchanged.
pub fn pack_prims(prims: &mut Vec<crate::geom::Prim>, motion: &crate::geom::MotionTable) {
    use crate::geom::ParamRange;
    let lone = |shape: &Shape| match shape {
        Shape::Patch { set, index: 0, range } => set.len() == 1 && set.cps.len() == 16 && set.vars.is_empty() && *range == ParamRange::UNIT,
        _ => false,
    };
    // Moving primitives keep their own data: their later keys index it as the first does.
    let lone = |p: &crate::geom::Prim| motion.get(p.key.id).is_none() && lone(&p.shape);
    let count = prims.iter().filter(|p| lone(p)).count();
    if count >= 2 {
        let mut cps = Vec::with_capacity(count * 16);
        let mut corners = Vec::with_capacity(count);
        for p in prims.iter().filter(|p| lone(p)) {
            if let Shape::Patch { set, .. } = &p.shape {
                let offset = 4 * corners.len() as u32;
                cps.extend_from_slice(&set.cps);
                corners.push(set.corners[0].map(|c| c + offset));
            }
        }
        let pool = std::sync::Arc::new(PatchSet { cps, corners, vars: Vec::new(), mesh_uv: Vec::new() });
        for (index, p) in prims.iter_mut().filter(|p| lone(p)).enumerate() {
            p.shape = Shape::Patch { set: pool.clone(), index: index as u32, range: ParamRange::UNIT };
        }
    }
    prims.shrink_to_fit();
}

/// Counts the numbers (floats and integers) of every request it receives.
#[derive(Debug, Default)]
pub struct NumberCount {
    /// Numbers seen so far.
    pub numbers: u64,
    /// Requests seen so far.
    pub requests: u64,
}

impl NumberCount {
    /// The numbers one request holds: every numeric leaf of its serialized form.
    pub fn of(req: &Request) -> u64 {
        // Serializing is slow but exact and covers all request shapes at once; this is a
        // measurement tool, not a render path.
        serde_json::to_value(req).map(|v| count_numbers(&v)).unwrap_or(0)
    }

    /// The numbers' size as f32 (4 bytes each).
    pub fn f32_bytes(&self) -> u64 {
        self.numbers * 4
    }
}

fn count_numbers(v: &serde_json::Value) -> u64 {
    match v {
        serde_json::Value::Number(_) => 1,
        serde_json::Value::Array(items) => items.iter().map(count_numbers).sum(),
        // A parameter's declaration (its array length) is type information, not a number.
        serde_json::Value::Object(fields) => fields.iter().filter(|(k, _)| k.as_str() != "decl").map(|(_, v)| count_numbers(v)).sum(),
        serde_json::Value::Null | serde_json::Value::Bool(_) | serde_json::Value::String(_) => 0,
    }
}

impl RiTarget for NumberCount {
    fn request(&mut self, req: Request, _loc: &SourceLoc) -> Result<(), TargetAbort> {
        self.numbers += Self::of(&req);
        self.requests += 1;
        Ok(())
    }
}

/// Heap bytes a loaded scene holds, by part.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SceneMemory {
    /// Primitives (the `Vec<Prim>` of every frame).
    pub prims: u64,
    /// Shared shape data: patch sets, polygon meshes and quadrics, their arrays and primitive
    /// variables, `Arc` counters included.
    pub shapes: u64,
    /// Per-frame tables: attributes, lights, displays.
    pub setup: u64,
    /// Primitive count.
    pub prim_count: u64,
    /// Distinct shared shapes.
    pub shape_count: u64,
}

impl SceneMemory {
    /// Everything counted.
    pub fn total(&self) -> u64 {
        self.prims + self.shapes + self.setup
    }
}

const ARC_COUNTERS: u64 = 2 * size_of::<usize>() as u64;

fn vec_bytes<T>(v: &Vec<T>) -> u64 {
    (v.capacity() * size_of::<T>()) as u64
}

fn vars_bytes(vars: &Vec<PrimVar>) -> u64 {
    vec_bytes(vars) + vars.iter().map(|v| v.name.capacity() as u64 + vec_bytes(&v.values)).sum::<u64>()
}

fn patch_set_bytes(set: &PatchSet) -> u64 {
    ARC_COUNTERS + size_of::<PatchSet>() as u64 + vec_bytes(&set.cps) + vec_bytes(&set.corners) + vars_bytes(&set.vars)
}

fn mesh_bytes(mesh: &PolyMesh) -> u64 {
    ARC_COUNTERS + size_of::<PolyMesh>() as u64 + mesh.heap_bytes() + vars_bytes(&mesh.vars)
}

fn nurbs_bytes(set: &crate::geom::NurbsSet) -> u64 {
    ARC_COUNTERS + size_of::<crate::geom::NurbsSet>() as u64 + vec_bytes(&set.cps) + vec_bytes(&set.spans) + vars_bytes(&set.vars)
}

fn curve_set_bytes(c: &crate::geom::CurveSet) -> u64 {
    ARC_COUNTERS
        + size_of::<crate::geom::CurveSet>() as u64
        + vec_bytes(&c.cps)
        + vec_bytes(&c.widths)
        + vec_bytes(&c.normals)
        + vec_bytes(&c.sides)
        + vec_bytes(&c.segments)
        + vars_bytes(&c.vars)
}

fn quadric_bytes(q: &Quadric) -> u64 {
    ARC_COUNTERS + size_of::<Quadric>() as u64 + vars_bytes(&q.vars)
}

/// Adds up the heap bytes `scene` holds (see the module documentation for what is counted).
pub fn scene_memory(scene: &Scene) -> SceneMemory {
    let mut m = SceneMemory::default();
    let mut seen: HashSet<usize> = HashSet::new();
    for frame in &scene.frames {
        m.prims += vec_bytes(&frame.prims);
        m.prim_count += frame.prims.len() as u64;
        for prim in &frame.prims {
            let (ptr, bytes) = match &prim.shape {
                Shape::Patches { set, .. } | Shape::Patch { set, .. } => (std::sync::Arc::as_ptr(set) as usize, patch_set_bytes(set)),
                Shape::Faces { mesh, .. } | Shape::Face { mesh, .. } => (std::sync::Arc::as_ptr(mesh) as usize, mesh_bytes(mesh)),
                Shape::Quadric { quadric, .. } => (std::sync::Arc::as_ptr(quadric) as usize, quadric_bytes(quadric)),
                Shape::NurbsSpans { set, .. } | Shape::NurbsSpan { set, .. } => (std::sync::Arc::as_ptr(set) as usize, nurbs_bytes(set)),
                Shape::Curves { set, .. } | Shape::Curve { set, .. } => (std::sync::Arc::as_ptr(set) as usize, curve_set_bytes(set)),
                Shape::Points { set, .. } => (
                    std::sync::Arc::as_ptr(set) as usize,
                    ARC_COUNTERS + size_of::<crate::geom::PointSet>() as u64 + vec_bytes(&set.positions) + vec_bytes(&set.widths) + vars_bytes(&set.vars),
                ),
                // Its requests are the frame's (shared by every call), not counted per archive.
                Shape::Archive { archive } => {
                    (std::sync::Arc::as_ptr(archive) as usize, ARC_COUNTERS + size_of::<crate::geom::archive::Archive>() as u64 + vec_bytes(&archive.builds))
                }
                Shape::Blobby { set, .. } => (std::sync::Arc::as_ptr(set) as usize, ARC_COUNTERS + size_of::<crate::geom::blobby::BlobbySet>() as u64 + set.heap_bytes()),
            };
            if seen.insert(ptr) {
                m.shapes += bytes;
                m.shape_count += 1;
            }
        }
        let setup = &frame.setup;
        m.setup += vec_bytes(&setup.attrs)
            + setup.attrs.iter().map(|a| vec_bytes(&a.lights) + a.name.as_ref().map_or(0, |n| n.capacity() as u64)).sum::<u64>()
            + vec_bytes(&setup.lights)
            + vec_bytes(&setup.displays)
            + setup.displays.iter().map(|d| d.path.capacity() as u64).sum::<u64>();
    }
    m
}

/// Both sides of the memory target for one scene file.
#[derive(Clone, Copy, Debug)]
pub struct MemoryRatio {
    /// Numbers the RIB holds (archives included).
    pub numbers: u64,
    /// What the loaded scene holds.
    pub memory: SceneMemory,
}

impl MemoryRatio {
    /// Loaded bytes over the numbers' size as f32 (the target is ≤ 1.5).
    pub fn ratio(&self) -> f64 {
        self.memory.total() as f64 / (self.numbers * 4).max(1) as f64
    }
}

/// Parses `path` once counting its numbers, then loads it as a scene and measures that.
pub fn measure_file(path: &std::path::Path) -> Result<MemoryRatio, super::SceneError> {
    let mut count = NumberCount::default();
    crate::rib::parse_file(path, &crate::rib::ParseOptions::for_scene(path), &mut count).map_err(|e| super::SceneError::Parse(e.to_string()))?;
    let scene = super::load(path, &super::LoadOptions::default())?;
    Ok(MemoryRatio { numbers: count.numbers, memory: scene_memory(&scene) })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rib::{ParseOptions, parse_bytes};
    use crate::scene::{LoadOptions, load_bytes};

    #[test]
    fn number_count_counts_arguments_indices_and_parameter_values() {
        let rib = b"Sphere 1 -1 1 360\nPointsPolygons [3] [0 1 2] \"P\" [0 0 0 1 0 0 0 1 0] \"Cs\" [1 0 0 0 1 0 0 0 1]\nSurface \"plastic\" \"Kd\" .5 \"texturename\" \"x\"\n";
        let mut count = NumberCount::default();
        parse_bytes("t.rib", rib, &ParseOptions::for_scene(std::path::Path::new("t.rib")), &mut count).expect("parses");
        // Sphere 4, PointsPolygons 1 + 3 + 9 + 9, Surface 1.
        assert_eq!((count.requests, count.numbers), (3, 27));
        assert_eq!(count.f32_bytes(), 108);
    }

    #[test]
    fn a_shared_mesh_is_counted_once_and_arrays_by_capacity() {
        let rib = b"WorldBegin\nPointsPolygons [4 4] [0 1 3 2 2 3 5 4] \"P\" [0 0 1 1 0 1 0 1 1 1 1 1 0 2 1 1 2 1]\nWorldEnd\n";
        let scene = load_bytes("t.rib", rib, &LoadOptions::default()).expect("loads");
        let m = scene_memory(&scene);
        assert_eq!((m.prim_count, m.shape_count), (1, 1));
        let Shape::Faces { mesh, .. } = &scene.frames[0].prims[0].shape else { panic!("a face group") };
        assert_eq!(m.shapes, ARC_COUNTERS + size_of::<PolyMesh>() as u64 + mesh.heap_bytes());
        assert!(mesh.heap_bytes() >= 6 * 12 + 8 * 4, "points and corners at least: {}", mesh.heap_bytes());
        assert_eq!(m.prims, (scene.frames[0].prims.capacity() * size_of::<crate::geom::Prim>()) as u64);
    }

    #[test]
    fn lone_patches_share_one_set_and_render_the_same_pieces() {
        let patch = |z: f32| {
            let p: Vec<String> = (0..16).map(|k| format!("{} {} {z}", k % 4, k / 4)).collect();
            format!("Patch \"bicubic\" \"P\" [{}]\n", p.join(" "))
        };
        let rib = format!(
            "WorldBegin\n{}{}Color 1 0 0\n{}Patch \"bicubic\" \"P\" [{}] \"Cs\" [1 0 0 0 1 0 0 0 1 1 1 1]\nWorldEnd\n",
            patch(5.0),
            patch(6.0),
            patch(7.0),
            (0..16).map(|k| format!("{} {} 8", k % 4, k / 4)).collect::<Vec<_>>().join(" ")
        );
        let mut scene = load_bytes("t.rib", rib.as_bytes(), &LoadOptions::default()).expect("loads");
        let prims = &mut scene.frames[0].prims;
        assert_eq!(prims.len(), 4);
        let sets: Vec<(usize, u32)> = prims
            .iter()
            .map(|p| match &p.shape {
                Shape::Patch { set, index, .. } => (std::sync::Arc::as_ptr(set) as usize, *index),
                s => panic!("not a patch: {s:?}"),
            })
            .collect();
        // The three plain patches share one set, in order; the one with Cs keeps its own.
        assert!(sets[0].0 == sets[1].0 && sets[1].0 == sets[2].0 && sets[3].0 != sets[0].0, "{sets:?}");
        assert_eq!(sets.iter().map(|s| s.1).collect::<Vec<_>>(), vec![0, 1, 2, 0]);
        // Each pooled piece is still its own patch: its wire form is the standalone patch.
        for (k, z) in [(0usize, 5.0f32), (1, 6.0), (2, 7.0)] {
            let wire: crate::geom::wire::ShapeWire = prims[k].shape.clone().into();
            let crate::geom::wire::ShapeWire::Patch { set, .. } = wire else { panic!("patch") };
            assert_eq!(set.len(), 1);
            assert!(set.cps.iter().all(|p| p.z == z), "patch {k}");
            assert_eq!(set.corners, vec![[0, 1, 2, 3]]);
        }
        assert_eq!(prims.capacity(), prims.len());
    }

    /// Issue #2's target on the two number-heavy shared scenes (skips when they are absent).
    #[test]
    fn loaded_shared_scenes_hold_at_most_one_and_a_half_times_their_numbers_as_f32() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/scenes");
        if !dir.is_dir() {
            assert!(std::env::var("REYES_REQUIRE_SHARED").as_deref() != Ok("1"), "shared scenes missing and REYES_REQUIRE_SHARED=1");
            eprintln!("skipping: shared scenes not found at {}", dir.display());
            return;
        }
        for rel in ["stanford-bunny/bunny_full_1080p.rib", "teapot/teapot_grid_1080p.rib"] {
            let r = measure_file(&dir.join(rel)).expect("loads");
            eprintln!("{rel}: {} numbers ({} bytes as f32), loaded {:?}, total {} bytes, ratio {:.3}", r.numbers, r.numbers * 4, r.memory, r.memory.total(), r.ratio());
            assert!(r.ratio() <= 1.5, "{rel}: ratio {:.3}", r.ratio());
        }
    }
}
