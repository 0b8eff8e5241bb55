//! `Procedural "DelayedReadArchive"` in the builder: each archive file is parsed once (the
//! parsed requests cached for every call naming it), its graphics state played at the call as a
//! `ReadArchive` would, and its geometry deferred into one archive primitive
//! ([`crate::geom::archive`]) that the bucket first needing its bound expands.
//!
//! What is built at parse time as before (eager): archives whose bound is not finite, geometry
//! the archive defers nothing of (curves, points, blobbies — their builds measure pixels), anything
//! under a moving transform or in a motion block (it needs motion-table entries), inside an
//! object definition or a solid, NuPatches under trim curves, every archive of a multipass scene
//! (its world is replayed for shadow passes), and archives whose geometry carries a level of
//! detail (the archive primitive would be culled by one child's detail).

use super::{Block, SceneBuilder};
use crate::geom::archive::{Archive, DeferredBuild, PatchBasis};
use crate::math::Bound3;
use crate::rib::{Diagnostic, Request, RiTarget, SourceLoc, TargetAbort};
use glam::Vec3;
use std::sync::Arc;

/// Archives nested in archives deeper than this are refused.
const MAX_DELAYED_DEPTH: u32 = 16;

/// What parsing an archive file gave, in file order, kept for every call naming the file.
#[derive(Debug, Default)]
pub(super) struct ParsedArchive {
    events: Vec<ArchiveEvent>,
    /// Why reading stopped early (the file is missing, refused or broken).
    failure: Option<String>,
}

#[derive(Debug)]
enum ArchiveEvent {
    Request(Arc<Request>, SourceLoc),
    Diagnostic(Diagnostic),
}

/// Records a parse for [`ParsedArchive`].
#[derive(Default)]
struct Recorder(Vec<ArchiveEvent>);

impl RiTarget for Recorder {
    fn request(&mut self, req: Request, loc: &SourceLoc) -> Result<(), TargetAbort> {
        self.0.push(ArchiveEvent::Request(Arc::new(req), loc.clone()));
        Ok(())
    }
    fn diagnostic(&mut self, diag: Diagnostic) {
        self.0.push(ArchiveEvent::Diagnostic(diag));
    }
}

/// The deferred geometry of the outermost archive being played.
#[derive(Debug, Default)]
pub(super) struct Collecting {
    builds: Vec<DeferredBuild>,
}

impl SceneBuilder {
    /// `Procedural "DelayedReadArchive" [file] [bound]`: nothing when its bound cannot be seen
    /// (outside near/far, the clipping planes or the image); otherwise the file's requests are
    /// played here in an attribute block, their geometry deferred when it can be.
    pub(super) fn delayed_read_archive(&mut self, args: &[String], bound: &[f32; 6], loc: &SourceLoc) {
        let Some(file) = args.first() else {
            self.error(loc, "bad-procedural", "DelayedReadArchive needs a file name");
            return;
        };
        let b = Bound3 { min: Vec3::new(bound[0], bound[2], bound[4]), max: Vec3::new(bound[1], bound[3], bound[5]) };
        let bounded = b.is_finite() && !b.is_empty();
        let camera_bound = b.transformed(&self.ctm);
        if bounded && (camera_bound.max.z < self.options.near || camera_bound.min.z > self.options.far || self.bound_off_screen(&camera_bound)) {
            return; // never needed: nothing of it can be seen
        }
        let Some(opts) = self.parse_opts.clone() else {
            self.error(loc, "bad-procedural", format!("DelayedReadArchive \"{file}\": no scene folder to read it from"));
            return;
        };
        if self.delayed_depth >= MAX_DELAYED_DEPTH {
            self.error(loc, "nesting", format!("DelayedReadArchive \"{file}\": nested too deeply"));
            return;
        }
        let parsed = match self.archive_cache.get(file) {
            Some(p) => p.clone(),
            None => {
                let mut recorder = Recorder::default();
                let failure = crate::rib::read_archive_into(std::path::Path::new(file), &opts, &mut recorder).err().map(|e| e.to_string());
                let p = Arc::new(ParsedArchive { events: recorder.0, failure });
                self.archive_cache.insert(file.clone(), p.clone());
                p
            }
        };
        // The outermost deferrable archive collects its own and its nested archives' geometry.
        let outermost = self.collecting.is_none() && bounded && self.archive_may_defer();
        if outermost {
            self.collecting = Some(Collecting::default());
        }
        self.delayed_depth += 1;
        self.push(Block::Attribute);
        let mut failure = parsed.failure.clone();
        for event in &parsed.events {
            match event {
                ArchiveEvent::Diagnostic(d) => self.diagnostics.push(d.clone()),
                ArchiveEvent::Request(req, at) => {
                    if self.collecting.is_some() && self.defer_geometry(req) {
                        continue;
                    }
                    if let Err(abort) = RiTarget::request(self, (**req).clone(), at) {
                        failure = Some(abort.to_string());
                        break;
                    }
                }
            }
        }
        if let Some(e) = failure {
            self.error(loc, "archive", format!("DelayedReadArchive \"{file}\": {e}"));
        }
        self.pop(Block::Attribute, loc, "DelayedReadArchive");
        self.delayed_depth -= 1;
        if outermost && let Some(c) = self.collecting.take() {
            self.finish_archive(c.builds, camera_bound);
        }
    }

    /// True when a camera-space bound (the procedural's, with the current displacement bound)
    /// is wholly off the image: beside it, or beyond a clipping plane. Only for a still camera
    /// and no depth of field, where the bound's raster box is what routing will see.
    fn bound_off_screen(&self, camera_bound: &Bound3) -> bool {
        let Some(cam) = &self.world_camera else { return false };
        if self.moving_world.is_some() || self.moving_ctm.is_some() || self.options.depth_of_field.is_some() {
            return false;
        }
        let disp = self.attr.attrs.displacement_bound;
        let b = camera_bound.grown(if disp.is_finite() { disp.max(0.0) } else { 0.0 });
        if cam.outside_depth_or_planes(&b) {
            return true;
        }
        match cam.raster_bound(&b) {
            Some(r) if r.min.is_finite() && r.max.is_finite() => {
                let (rx, ry) = self.world_filter_radius;
                // A pixel to spare for the rounding between this box and the primitives'.
                !cam.overlaps_crop(&r.grown(rx + 1.0, ry + 1.0))
            }
            _ => false,
        }
    }

    /// An archive called here may defer its geometry (see the module documentation).
    fn archive_may_defer(&self) -> bool {
        self.in_world && self.world_log.is_none() && self.moving_ctm.is_none() && self.motion.is_none() && self.recording.is_none()
    }

    /// Records `req` as a deferred build of the archive being collected, when it is geometry that
    /// can wait and the state allows it; false leaves it to the ordinary (eager) path.
    fn defer_geometry(&mut self, req: &Arc<Request>) -> bool {
        if !crate::geom::archive::deferrable(req)
            || !self.archive_may_defer()
            || self.attr.attrs.solid.is_some()
            || self.solid_stack.iter().any(Option::is_some)
            || (matches!(**req, Request::NuPatch { .. }) && self.attr.trim.is_some())
        {
            return false;
        }
        let attr_index = self.current_attr_index();
        self.world_attrs.insert(attr_index);
        // Each request (one address per cached archive request) is built once here, so that
        // bad geometry is reported where it is, as eager expansion did; one that fails goes the
        // eager way at every call, which reports it each time as before.
        let address = Arc::as_ptr(req) as usize;
        let valid = match self.validated_requests.get(&address) {
            Some(&v) => v,
            None => {
                let attrs = self.attr_table[attr_index as usize].clone();
                let mut scratch_id = self.next_prim_id;
                let mut ctx = self.attr.build_ctx(self.ctm, &attrs, attr_index, &mut scratch_id, self.world_camera.as_ref());
                let v = crate::geom::build(req, &mut ctx, &mut Vec::new()).is_ok();
                self.validated_requests.insert(address, v);
                v
            }
        };
        if !valid {
            return false;
        }
        self.note_primvars(req);
        let id = self.next_prim_id;
        self.next_prim_id += 1;
        let request = self.deferred_requests.index_of(req, &mut self.deferred_known);
        let basis = matches!(**req, Request::Patch { .. } | Request::PatchMesh { .. }).then_some(PatchBasis {
            ubasis: self.attr.ubasis,
            vbasis: self.attr.vbasis,
            ustep: self.attr.ustep,
            vstep: self.attr.vstep,
        });
        let build = DeferredBuild { request, object_to_camera: self.ctm, attr: attr_index, id, basis };
        if let Some(c) = &mut self.collecting {
            c.builds.push(build);
        }
        true
    }

    /// Makes the collected archive's primitive: bounded by the procedural's camera-space bound
    /// grown by its geometry's largest displacement bound, under its first build's attributes.
    /// Geometry with a level of detail is built now instead (routing culls by the primitive's
    /// own detail, which an archive of several would get wrong).
    fn finish_archive(&mut self, builds: Vec<DeferredBuild>, camera_bound: Bound3) {
        let Some(first) = builds.first() else { return };
        let attr = first.attr;
        let attrs_of = |b: &DeferredBuild| self.attr_table.get(b.attr as usize);
        if builds.iter().any(|b| attrs_of(b).is_some_and(|a| a.lod.is_some())) {
            if let Some(cam) = self.world_camera.clone() {
                let archive = Archive { bound: camera_bound, builds };
                archive.expand(&self.deferred_requests, &self.attr_table, &cam, &mut self.prims);
            }
            return;
        }
        let disp = builds.iter().filter_map(attrs_of).map(|a| if a.displacement_bound.is_finite() { a.displacement_bound.max(0.0) } else { 0.0 }).fold(0.0f32, f32::max);
        if let Some(prim) = (Archive { bound: camera_bound.grown(disp), builds }).into_prim(attr) {
            self.prims.push(prim);
        }
    }
}

impl SceneBuilder {
    /// The world's deferred requests, for its frame (the next world starts a new table).
    pub(super) fn take_deferred_requests(&mut self) -> crate::geom::archive::DeferredRequests {
        self.deferred_known.clear();
        std::mem::take(&mut self.deferred_requests)
    }
}

#[cfg(test)]
#[path = "archive_tests.rs"]
mod tests;
