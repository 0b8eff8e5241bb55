//! Crack prevention between neighbouring grids ("edge stitching").
//!
//! Two pieces that share an edge may dice at different rates (their raster sizes differ), so the
//! finer side has vertices on the true curve between the coarser side's vertices, and the
//! coarser side's straight chords leave slivers of background: the classic REYES crack. Here every
//! boundary edge of a grid gets a *canonical* rate computed from that edge alone (its two ends and
//! its midpoint, projected) — both pieces sharing the edge compute the same rate — and the grid's
//! boundary vertices are moved onto the polyline through the edge's canonical vertices. Both sides
//! then have exactly the same boundary, whatever their interior rates. The grid's own rate along
//! an edge is raised to the canonical one if it was lower, so the polyline is always followed.
//!
//! Moved vertices stay on chords between surface points, so they remain inside the piece's
//! (convex-hull) bound: forwarding stays exact.

use crate::camera::Projector;
use crate::geom::dice::Piece;
use crate::geom::{ParamRange, Prim};
use crate::grid::Grid;
use glam::Vec3;

/// The four boundary edges of a grid.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Edge {
    /// v = v0 (row 0).
    Bottom,
    /// v = v1 (last row).
    Top,
    /// u = u0 (column 0).
    Left,
    /// u = u1 (last column).
    Right,
}

const EDGES: [Edge; 4] = [Edge::Bottom, Edge::Top, Edge::Left, Edge::Right];

/// Parameters of the point at fraction `f` along an edge of `r`.
fn edge_param(r: &ParamRange, e: Edge, f: f32) -> (f32, f32) {
    let along = |a: f32, b: f32| {
        if f >= 1.0 {
            b
        } else if f <= 0.0 {
            a
        } else {
            a + (b - a) * f
        }
    };
    match e {
        Edge::Bottom => (along(r.u0, r.u1), r.v0),
        Edge::Top => (along(r.u0, r.u1), r.v1),
        Edge::Left => (r.u0, along(r.v0, r.v1)),
        Edge::Right => (r.u1, along(r.v0, r.v1)),
    }
}

/// Canonical rates of the four edges of a piece, from each edge alone.
pub struct EdgeRates {
    rates: [u32; 4],
}

/// True for pieces whose edges can be curved (patches and quadrics); polygon faces have
/// straight edges and need no stitching.
fn curved(piece: &Piece<'_>) -> bool {
    !matches!(piece, Piece::Face(..))
}

/// Computes the canonical edge rates of a piece, or `None` when it needs no stitching.
pub fn edge_rates(prim: &Prim, proj: &Projector, shading_rate: f32, cap: u32) -> Option<EdgeRates> {
    let (piece, range) = prim.piece()?;
    if !curved(&piece) {
        return None;
    }
    let step = f64::from(shading_rate.max(1e-6)).sqrt();
    let mut rates = [1u32; 4];
    for (k, e) in EDGES.iter().enumerate() {
        let p = |f: f32| {
            let (u, v) = edge_param(&range, *e, f);
            proj.project(piece.eval(u, v).0)
        };
        let (a, m, b) = (p(0.0), p(0.5), p(1.0));
        let len = f64::from((m - a).truncate().length()) + f64::from((b - m).truncate().length());
        let n = (len / step).ceil();
        rates[k] = if n.is_finite() { n.clamp(1.0, f64::from(cap.max(1))) as u32 } else { cap.max(1) };
    }
    Some(EdgeRates { rates })
}

impl EdgeRates {
    /// The grid rates raised so that each edge has at least its canonical number of segments.
    pub fn raise(&self, nu: u32, nv: u32) -> (u32, u32) {
        let [b, t, l, r] = self.rates;
        (nu.max(b).max(t), nv.max(l).max(r))
    }

    /// Moves the boundary vertices of a diced grid onto each edge's canonical polyline.
    /// `scratch` holds the canonical vertices (reused between grids).
    pub fn stitch(&self, prim: &Prim, grid: &mut Grid, scratch: &mut Vec<Vec3>) {
        let Some((piece, range)) = prim.piece() else { return };
        let (nu, nv) = (grid.nu, grid.nv);
        let row = nu + 1;
        for (k, e) in EDGES.iter().enumerate() {
            let n = if matches!(e, Edge::Bottom | Edge::Top) { nu } else { nv };
            let r = self.rates[k] as usize;
            if r >= n || n == 0 {
                continue; // the grid's own vertices are the canonical ones
            }
            scratch.clear();
            for j in 0..=r {
                let (u, v) = edge_param(&range, *e, j as f32 / r as f32);
                scratch.push(piece.eval(u, v).0);
            }
            for i in 0..=n {
                let s = i as f64 * r as f64 / n as f64;
                let seg = (s.floor() as usize).min(r - 1);
                let f = (s - seg as f64) as f32;
                let p = scratch[seg].lerp(scratch[seg + 1], f);
                let idx = match e {
                    Edge::Bottom => i,
                    Edge::Top => nv * row + i,
                    Edge::Left => i * row,
                    Edge::Right => i * row + nu,
                };
                grid.p[idx] = p;
            }
        }
    }
}
