//! Joined grids: a run of polygon pieces that are each smaller than a micropolygon, diced as ONE
//! grid rather than one 1×1 grid apiece.
//!
//! A mesh of sub-pixel faces (a teapot a few pixels wide, a scanned model seen whole) would
//! otherwise split down to single pieces and dice each as its own grid: per-grid overheads
//! (bounding, deciding, shading setup, sampling setup) paid once per micropolygon, millions of
//! times. A group of pieces every one of which [`dice::decide`] would dice 1×1, and few enough
//! for one grid, is instead diced into a grid one micropolygon wide holding each piece's 1×1 grid
//! as two consecutive vertex rows ([`Grid::block_rows`] = 2): vertices `4k..4k+4` are piece `k`'s,
//! exactly as its own grid would hold them (the same dicing code fills them). The micropolygon
//! row between two pieces joins them and is never sampled (the shaded grid marks it invisible);
//! shading's differences along v stay inside each piece, and `random()` is seeded per piece, so
//! every piece shades as it would alone.

use super::dice::{self, Piece};
use super::polygon::PolyMesh;
use super::{Decision, ParamRange};
use crate::attrs::Attributes;
use crate::camera::Camera;
use crate::grid::Grid;
use std::cell::RefCell;

/// Vertex rows per piece: the bottom and top edges of its 1×1 grid.
pub const ROWS_PER_PIECE: usize = 2;

/// Most pieces one joined grid of at most `max_grid` micropolygons holds (joins included).
pub fn max_pieces(max_grid: u32) -> u32 {
    (max_grid.saturating_add(1) / ROWS_PER_PIECE as u32).max(1)
}

/// Micropolygon rows of a joined grid of `count` pieces (a piece's, then a join, and so on).
pub fn grid_rows(count: u32) -> u32 {
    (ROWS_PER_PIECE as u32 * count.max(1)).saturating_sub(1)
}

/// Dice pieces `first..first+count` of `mesh` as one joined grid, or split them: joined when
/// they fit one grid and every one of them alone would be diced 1×1.
pub fn decide(mesh: &PolyMesh, first: u32, count: u32, cam: &Camera, attrs: &Attributes, max_grid: u32) -> Decision {
    let one = Decision::Dice { nu: 1, nv: 1 };
    let fits = count <= max_pieces(max_grid);
    // Stops at the first piece that needs more: a coarse mesh pays one estimate per group.
    if fits && (first..first + count).all(|i| dice::decide(&Piece::Face(mesh, i as usize), &ParamRange::UNIT, cam, attrs, max_grid) == one) {
        Decision::Dice { nu: 1, nv: grid_rows(count) }
    } else {
        Decision::Split
    }
}

thread_local! {
    /// One piece's 1×1 grid, diced before being copied into its rows of the joined grid.
    static PIECE: RefCell<Grid> = RefCell::new(Grid::default());
}

/// Dices pieces `first..first+count` of `mesh` into one joined grid (see the module docs).
pub fn dice(mesh: &PolyMesh, first: u32, count: u32, attrs: &Attributes, grid: &mut Grid) {
    let count = (count as usize).min(mesh.pieces.len().saturating_sub(first as usize));
    if count == 0 {
        grid.reset(0, 0);
        return;
    }
    grid.reset(1, grid_rows(count as u32) as usize);
    grid.block_rows = ROWS_PER_PIECE;
    PIECE.with_borrow_mut(|piece| {
        for k in 0..count {
            dice::dice(&Piece::Face(mesh, first as usize + k), &ParamRange::UNIT, 1, 1, attrs, piece);
            let at = k * 4;
            grid.copy_diced_from(piece, at);
            if k == 0 {
                for var in &piece.vars {
                    let joined = grid.new_var(&var.name, var.width);
                    grid.vars.push(joined);
                }
            }
            // Every piece of a mesh has the same variables, in the same order.
            for (to, from) in grid.vars.iter_mut().zip(&piece.vars) {
                let w = from.width;
                to.values[at * w..(at + 4) * w].copy_from_slice(&from.values);
            }
        }
    });
}

#[cfg(test)]
#[path = "joined_tests.rs"]
mod tests;
