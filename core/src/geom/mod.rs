//! Geometric primitives: one closed enum with bound, split and dice.
//!
//! CONTRACT (helper B fills this module; keep the public signatures):
//! - [`build`] turns one geometry [`Request`] into primitives in camera space.
//! - [`Prim::bound`] is conservative: every point [`Prim::dice`] produces lies inside it.
//! - [`Prim::decide`] depends only on the primitive and the camera (never on the bucket).

use crate::attrs::Attributes;
use crate::camera::Camera;
use crate::grid::Grid;
use crate::math::Bound3;
use crate::rib::Request;
use crate::shaded::PrimKey;
use glam::Mat4;

pub mod basis;
use serde::{Deserialize, Serialize};

/// What the scene builder knows when it turns a request into primitives.
pub struct BuildCtx<'a> {
    /// Object space → camera space.
    pub object_to_camera: Mat4,
    /// The attribute record the primitives will refer to.
    pub attrs: &'a Attributes,
    /// Its index in the frame's attribute table.
    pub attr_index: u32,
    /// Current u basis (bezier is the RISpec default), as a 4×4 matrix in RIB order.
    pub ubasis: Mat4,
    /// Current v basis.
    pub vbasis: Mat4,
    /// Current u step.
    pub ustep: u32,
    /// Current v step.
    pub vstep: u32,
    /// Next primitive id to hand out (incremented per primitive made).
    pub next_id: &'a mut u32,
}

/// Why a request could not become primitives.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum GeomError {
    /// A parameter's value count does not match what the primitive needs.
    #[error("parameter \"{name}\": expected {expected} values, got {got}")]
    ParamCount {
        /// Parameter.
        name: String,
        /// Needed.
        expected: usize,
        /// Given.
        got: usize,
    },
    /// Required data is missing (e.g. no "P").
    #[error("missing required parameter \"{0}\"")]
    Missing(String),
    /// Values that make no primitive (non-finite numbers, bad indices...).
    #[error("invalid geometry: {0}")]
    Invalid(String),
    /// The request is geometry the renderer does not implement yet.
    #[error("{0} is not supported by the renderer yet")]
    Unsupported(String),
}

/// The dicing decision for a primitive.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Decision {
    /// Dice into `nu × nv` micropolygons.
    Dice {
        /// Along u.
        nu: u32,
        /// Along v.
        nv: u32,
    },
    /// Split first.
    Split,
}

/// The shapes (filled by helper B).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Shape {
    /// Placeholder until the real shapes land.
    Empty,
}

/// A primitive (or a piece split from one), in camera space.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Prim {
    /// Stable identity (scene order + split path).
    pub key: PrimKey,
    /// Index into the frame's attribute table.
    pub attr: u32,
    /// Splits made so far because the primitive straddled the eye plane.
    pub eye_splits: u16,
    /// The geometry.
    pub shape: Shape,
}

/// Turns one geometry request into primitives appended to `out`.
pub fn build(req: &Request, ctx: &mut BuildCtx<'_>, out: &mut Vec<Prim>) -> Result<(), GeomError> {
    let _ = (ctx, out);
    Err(GeomError::Unsupported(req.name().to_string()))
}

impl Prim {
    /// Conservative camera-space bound (displacement bound included).
    pub fn bound(&self, attrs: &Attributes) -> Bound3 {
        let _ = attrs;
        Bound3::EMPTY
    }
    /// Dice or split? `max_grid` is `Option "limits" "gridsize"` (micropolygons per grid).
    pub fn decide(&self, cam: &Camera, attrs: &Attributes, max_grid: u32) -> Decision {
        let _ = (cam, attrs, max_grid);
        Decision::Split
    }
    /// Splits into pieces appended to `out` (keys from [`PrimKey::child`]; `eye_splits` copied,
    /// the caller increments it for eye splits).
    pub fn split(&self, cam: &Camera, out: &mut Vec<Prim>) {
        let _ = (cam, out);
    }
    /// Dices into `grid` (resized by [`Grid::reset`]): p, n, ng, dpdu, dpdv, u, v, s, t, cs, os
    /// and user variables.
    pub fn dice(&self, nu: u32, nv: u32, attrs: &Attributes, grid: &mut Grid) {
        grid.reset(nu as usize, nv as usize);
        let _ = attrs;
    }
}
