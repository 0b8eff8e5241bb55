//! What a frame's shaders bake on the farm (`bake3d()` point clouds, `bake()` 2-D samples),
//! gathered from the workers and written as `reyes render` writes it (docs/farm.md, "Baked
//! files").
//!
//! - **Per lease.** A worker sends each bucket's batches in BAKED messages just before its
//!   RESULT. They are staged under the lease ([`FrameBakes::stage`]) and kept only when the
//!   master accepts that RESULT ([`FrameBakes::accept`]); a revoked, fenced, failed or stolen
//!   lease's batches are dropped ([`FrameBakes::drop_lease`]) as its pixels are, so each bucket's
//!   points are counted from exactly one rendering of it.
//! - **Merged as `reyes render` merges.** The kept batches go into a
//!   [`reyes_core::pointcloud::PointClouds`], whose merge (channels in name order, points sorted
//!   by their floats' bits, exact repeats dropped) does not depend on how the points were cut
//!   into batches or the order they came in; the frame's files are written with core's
//!   `write_baked` once every bucket is in ([`write()`]).
//! - **Inside the job.** A baked file's name is relative to the job's output folder (a name with
//!   folders keeps them there, so that a later frame's `texture3d()` of the same name finds it
//!   where its lookups look); a name with `..`, a root or a drive would leave the folder and is
//!   refused ([`check_name`]).

use crate::error::MasterError;
use reyes_core::pointcloud::{Baked, PointClouds};
use reyes_core::render::FrameSetup;
use reyes_sched::LeaseId;
use std::collections::HashMap;
use std::path::{Component, Path, PathBuf};

/// A frame's bakes: staged per lease until its RESULT is accepted, then kept for the merge.
#[derive(Debug, Default)]
pub struct FrameBakes {
    staged: HashMap<LeaseId, Vec<Baked>>,
    kept: PointClouds,
    /// Floats kept so far (for the log: [`Self::kept_floats`]).
    floats: usize,
}

impl FrameBakes {
    /// Stages batches sent under `lease` (checked by the caller: [`Baked::check`], [`check_name`]).
    pub fn stage(&mut self, lease: LeaseId, baked: Baked) {
        self.staged.entry(lease).or_default().push(baked);
    }

    /// The lease's RESULT was accepted: its staged batches join the frame's.
    pub fn accept(&mut self, lease: LeaseId) {
        for baked in self.staged.remove(&lease).unwrap_or_default() {
            self.floats += baked.floats();
            if let Err(e) = self.kept.add_batches(baked) {
                // Checked when staged, so this cannot happen.
                tracing::error!(error = %e, "staged baked batches refused");
            }
        }
    }

    /// The lease will never be accepted (revoked, fenced, failed, stolen): its batches go.
    pub fn drop_lease(&mut self, lease: LeaseId) {
        self.staged.remove(&lease);
    }

    /// Floats (points and samples) the accepted leases baked so far.
    pub fn kept_floats(&self) -> usize {
        self.floats
    }

    /// Leases with staged batches (tests).
    pub fn staged_leases(&self) -> usize {
        self.staged.len()
    }

    /// The files baked into by accepted leases so far, in name order.
    pub fn files(&self) -> Vec<String> {
        self.kept.baked_files()
    }

    /// Takes what the accepted leases baked, for writing once the frame is complete.
    pub fn take(&mut self) -> PointClouds {
        self.staged.clear();
        self.floats = 0;
        std::mem::take(&mut self.kept)
    }
}

/// Writes a complete frame's bakes into `out_dir`, merged as `reyes render` merges them. Returns
/// the files written (relative to `out_dir`, `/`-separated) and warnings (channels baked at two
/// widths). A name that would leave the folder, or a file that cannot be written, is an error
/// naming it and the frame's shaders that bake.
pub fn write(bakes: &PointClouds, setup: &FrameSetup, out_dir: &Path) -> Result<(Vec<String>, Vec<String>), MasterError> {
    let names = bakes.baked_files();
    if names.is_empty() {
        return Ok((Vec::new(), Vec::new()));
    }
    for name in &names {
        check_name(name, setup)?;
        if let Some(parent) = Path::new(name).parent().filter(|p| !p.as_os_str().is_empty()) {
            let dir = out_dir.join(parent);
            std::fs::create_dir_all(&dir).map_err(|e| MasterError::io(&dir, e))?;
        }
    }
    let (written, messages) = bakes.write_baked(&JobOutput { out_dir: out_dir.to_path_buf() });
    if let Some(error) = messages.iter().find(|m| m.starts_with("error:")) {
        return Err(MasterError::FrameFailed(format!("frame {}: {error} (baked by {})", setup.frame, shaders_that_bake(setup))));
    }
    let files =
        written.iter().filter_map(|p| p.strip_prefix(out_dir).ok()).map(|p| p.components().map(|c| c.as_os_str().to_string_lossy()).collect::<Vec<_>>().join("/")).collect();
    let warnings = messages.iter().map(|m| m.strip_prefix("warning: ").unwrap_or(m).to_string()).collect();
    Ok((files, warnings))
}

/// Refuses a baked file name that would leave the job's output folder (`..`, an absolute path,
/// a drive), or names no file, with an error naming the file and the frame's shaders that bake.
pub fn check_name(name: &str, setup: &FrameSetup) -> Result<(), MasterError> {
    let path = Path::new(name);
    let inside = path.components().all(|c| matches!(c, Component::Normal(_) | Component::CurDir)) && path.components().any(|c| matches!(c, Component::Normal(_)));
    if inside {
        return Ok(());
    }
    Err(MasterError::BadScene(format!(
        "frame {}: {} bakes \"{name}\": a baked file is written inside the job's output folder, so its name must be relative to it, without `..` or a leading `/`; nothing was written",
        setup.frame,
        shaders_that_bake(setup)
    )))
}

/// The frame's shaders that bake, as `shader "name" (file.sl)`, for errors.
fn shaders_that_bake(setup: &FrameSetup) -> String {
    let named: Vec<String> = setup.baking_shaders().iter().map(|(p, call)| format!("shader \"{}\" ({}, {call}())", p.name, display_file(&p.file))).collect();
    if named.is_empty() { "a shader".to_string() } else { named.join(" or ") }
}

/// A shader's file as the user named it: its file name (the master's folders are not theirs).
fn display_file(file: &str) -> String {
    Path::new(file).file_name().map_or_else(|| file.to_string(), |n| n.to_string_lossy().into_owned())
}

/// Where a job's baked files go: under its output folder, at the name the shader gave.
struct JobOutput {
    out_dir: PathBuf,
}

impl reyes_core::shadow::FilePlaces for JobOutput {
    fn written(&self, name: &Path) -> PathBuf {
        self.out_dir.join(name)
    }
    fn candidates(&self, name: &str) -> Vec<PathBuf> {
        vec![self.out_dir.join(name)]
    }
    fn read_dirs(&self) -> Vec<PathBuf> {
        vec![self.out_dir.clone()]
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn baked_names_with_dotdot_or_a_root_are_refused_naming_the_file_and_relative_ones_pass() {
        let setup = crate::manager::tests::setup(8, 8, 8);
        for bad in ["../x.ptc", "/tmp/x.ptc", "a/../../x.ptc", ""] {
            let e = check_name(bad, &setup).unwrap_err().to_string();
            assert!(e.contains(&format!("\"{bad}\"")) && e.contains("output folder"), "{e}");
        }
        for good in ["x.ptc", "clouds/x.ptc", "./x.ptc"] {
            assert!(check_name(good, &setup).is_ok(), "{good}");
        }
    }

    #[test]
    fn a_frames_bakes_are_written_under_the_output_folder_keeping_their_folders_as_core_merges_them() {
        let dir = tempfile::tempdir().unwrap();
        let setup = crate::manager::tests::setup(8, 8, 8);
        let bake = |c: &PointClouds| {
            c.bake("clouds/a.ptc", vec![], vec![2.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.5, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.5]);
            c.bake("clouds/a.ptc", vec![], vec![1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.5]);
            c.bake_2d("b.bake", 1, vec![0.5, 0.5, 1.0]);
        };
        let bakes = PointClouds::default();
        bake(&bakes);
        let (files, warnings) = write(&bakes, &setup, dir.path()).unwrap();
        assert_eq!(files, ["clouds/a.ptc", "b.bake"]);
        assert!(warnings.is_empty(), "{warnings:?}");
        let expected = PointClouds::default();
        bake(&expected);
        let (_, cloud, _) = expected.take_baked().pop().unwrap();
        assert_eq!(cloud.len(), 2, "the repeated point is written once");
        assert_eq!(std::fs::read(dir.path().join("clouds/a.ptc")).unwrap(), cloud.to_bytes());
        assert_eq!(std::fs::read_to_string(dir.path().join("b.bake")).unwrap(), expected.take_baked_2d().pop().unwrap().1.to_text());
        // Nothing baked: nothing written.
        assert_eq!(write(&PointClouds::default(), &setup, dir.path()).unwrap(), (Vec::new(), Vec::new()));
    }
}
