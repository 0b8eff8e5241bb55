//! `Procedural "DelayedReadArchive"` as one primitive whose geometry is built late.
//!
//! The scene builder reads an archive file once (however many procedurals name it) and plays
//! its graphics state (attributes, shaders, transforms, blocks) at parse time, so the frame's
//! attribute table is the same as when the archive was expanded eagerly. Its geometry requests
//! are not built then: each becomes a [`DeferredBuild`] (which request, its object → camera
//! matrix, its attribute entry, the primitive id it was given in scene order). The archive is one
//! [`Archive`] primitive bounded by the procedural's bound in camera space (RISpec's contract:
//! the bound holds everything the archive draws). Filing, culling and routing see only that
//! bound; the bucket that first processes it builds its children ([`Archive::expand`]), which are
//! the primitives eager expansion made (same keys, same attributes), so the image is the same,
//! and their data lives only until the last piece made from them is sampled.
//!
//! The requests are kept once per frame, in the frame's [`DeferredRequests`] table (which travels
//! to farm workers with the frame setup), so an archive primitive is small on the wire and the
//! worker that renders its bucket expands it.

use super::{BuildCtx, Prim};
use crate::attrs::Attributes;
use crate::camera::Camera;
use crate::math::Bound3;
use crate::rib::Request;
use crate::shaded::PrimKey;
use glam::Mat4;
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// The current basis and step when a patch request was met (what [`BuildCtx`] gives patches).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PatchBasis {
    /// u basis, RIB order.
    pub ubasis: Mat4,
    /// v basis.
    pub vbasis: Mat4,
    /// u step.
    pub ustep: u32,
    /// v step.
    pub vstep: u32,
}

/// One geometry request of an archive, recorded at parse time and built when the archive's
/// bucket is rendered.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DeferredBuild {
    /// Index of the request in the frame's [`DeferredRequests`].
    pub request: u32,
    /// Object → camera at the request.
    pub object_to_camera: Mat4,
    /// Its attribute entry in the frame's table.
    pub attr: u32,
    /// The primitive id it was given in scene order (its child's key is `PrimKey::root(id)`).
    pub id: u32,
    /// Basis and step, for the requests that use them (patch meshes).
    pub basis: Option<PatchBasis>,
}

/// A delayed archive's deferred geometry and its camera-space bound.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Archive {
    /// The procedural's bound in camera space, grown by the largest displacement bound of the
    /// attributes its geometry is built under.
    pub bound: Bound3,
    /// Its geometry, in scene order.
    pub builds: Vec<DeferredBuild>,
}

/// The frame's deferred geometry requests, each kept once however many archive calls use it.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct DeferredRequests {
    requests: Vec<Arc<Request>>,
}

impl DeferredRequests {
    /// The index of `req` (added when new). `known` maps a request's address to its index, so
    /// the thousands of calls naming one archive file share one entry.
    pub fn index_of(&mut self, req: &Arc<Request>, known: &mut std::collections::HashMap<usize, u32>) -> u32 {
        *known.entry(Arc::as_ptr(req) as usize).or_insert_with(|| {
            self.requests.push(req.clone());
            (self.requests.len() - 1) as u32
        })
    }
    /// The request at `index`.
    pub fn get(&self, index: u32) -> Option<&Request> {
        self.requests.get(index as usize).map(|r| &**r)
    }
    /// How many requests.
    pub fn len(&self) -> usize {
        self.requests.len()
    }
    /// No deferred geometry in the frame.
    pub fn is_empty(&self) -> bool {
        self.requests.is_empty()
    }
}

/// True for the geometry requests an archive may defer: those whose build depends only on the
/// request, its matrix, the basis and the attribute index (not on the camera or the attribute
/// values). Curves, points and blobbies measure pixels or the shading rate and are built at
/// parse time as before.
pub fn deferrable(req: &Request) -> bool {
    req.is_quadric()
        || matches!(
            req,
            Request::Polygon { .. }
                | Request::GeneralPolygon { .. }
                | Request::PointsPolygons { .. }
                | Request::PointsGeneralPolygons { .. }
                | Request::Patch { .. }
                | Request::PatchMesh { .. }
                | Request::SubdivisionMesh { .. }
                | Request::NuPatch { .. }
        )
        || matches!(req, Request::Geometry { kind, .. } if super::BUILTIN_GEOMETRY.contains(&kind.as_str()))
}

impl Archive {
    /// Builds the archive's primitives into `out` (what eager expansion made at parse time:
    /// the same keys and attributes). A build that fails (the builder checked each request once
    /// at parse time, so this means a bug) is logged and skipped.
    pub fn expand(&self, requests: &DeferredRequests, attrs: &[Attributes], camera: &Camera, out: &mut Vec<Prim>) {
        let fallback = Attributes::default();
        for b in &self.builds {
            let Some(req) = requests.get(b.request) else {
                tracing::error!(request = b.request, "a deferred archive build names no request of the frame; skipped");
                continue;
            };
            let basis = b.basis.unwrap_or(PatchBasis { ubasis: Mat4::IDENTITY, vbasis: Mat4::IDENTITY, ustep: 3, vstep: 3 });
            let mut next_id = b.id;
            let mut ctx = BuildCtx {
                object_to_camera: b.object_to_camera,
                attrs: attrs.get(b.attr as usize).unwrap_or(&fallback),
                attr_index: b.attr,
                ubasis: basis.ubasis,
                vbasis: basis.vbasis,
                ustep: basis.ustep,
                vstep: basis.vstep,
                next_id: &mut next_id,
                camera: Some(camera),
            };
            if let Err(e) = super::build(req, &mut ctx, out) {
                tracing::error!(id = b.id, "deferred {} could not be built: {e}; skipped", req.name());
            }
        }
    }

    /// The archive primitive: keyed by its first build's id (no build of another primitive has
    /// it, and an archive is never diced, so the key only orders work), under `attr`.
    pub fn into_prim(self, attr: u32) -> Option<Prim> {
        let id = self.builds.first()?.id;
        Some(Prim { key: PrimKey::root(id), attr, eye_splits: 0, shape: super::Shape::Archive { archive: Arc::new(self) } })
    }
}
