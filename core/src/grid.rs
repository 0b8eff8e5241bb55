//! Grids: a diced patch of micropolygon vertices, stored as structure of arrays.
//!
//! A grid of `nu × nv` micropolygons has `(nu+1) × (nv+1)` vertices in row-major order
//! (`index = iv * (nu+1) + iu`). Dicing fills the geometric arrays; shading reads them and fills
//! `ci`/`oi`. The arrays are reused from grid to grid (see [`Grid::reset`]), so dicing and shading
//! allocate nothing once a bucket's scratch grid has grown to its working size.

use glam::Vec3;

/// A user-declared primitive variable carried onto a grid.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct GridVar {
    /// Variable name.
    pub name: String,
    /// Scalars per vertex (1 for float, 3 for color/point/...).
    pub width: usize,
    /// `width` scalars per vertex.
    pub values: Vec<f32>,
}

/// One diced grid (see the module docs for the layout).
#[derive(Clone, Debug, Default)]
pub struct Grid {
    /// Micropolygons along u.
    pub nu: usize,
    /// Micropolygons along v.
    pub nv: usize,
    /// Position, camera space.
    pub p: Vec<Vec3>,
    /// Shading normal (interpolated N when given, else the geometric normal), camera space,
    /// not necessarily unit length.
    pub n: Vec<Vec3>,
    /// Geometric normal, camera space, oriented per Orientation/ReverseOrientation.
    pub ng: Vec<Vec3>,
    /// ∂P/∂u.
    pub dpdu: Vec<Vec3>,
    /// ∂P/∂v.
    pub dpdv: Vec<Vec3>,
    /// Surface parameter u of the original primitive.
    pub u: Vec<f32>,
    /// Surface parameter v.
    pub v: Vec<f32>,
    /// Texture coordinate s.
    pub s: Vec<f32>,
    /// Texture coordinate t.
    pub t: Vec<f32>,
    /// Surface color Cs.
    pub cs: Vec<Vec3>,
    /// Surface opacity Os.
    pub os: Vec<Vec3>,
    /// Output color Ci (filled by shading).
    pub ci: Vec<Vec3>,
    /// Output opacity Oi (filled by shading).
    pub oi: Vec<Vec3>,
    /// User variables.
    pub vars: Vec<GridVar>,
    /// The frame's output variables after shading, [`crate::aov::FrameAovs::stride`] floats per
    /// vertex (empty in a frame without AOVs).
    pub aov: Vec<f32>,
    /// Vertex rows per piece of a grid of joined pieces ([`crate::geom::joined`]), 0 for a
    /// grid that is one surface. In a joined grid every block of `block_rows` rows is a piece
    /// of its own: differences along v stay inside it, and the micropolygon row between two
    /// blocks only joins them (it is never sampled).
    pub block_rows: usize,
    /// Buffers of user variables from earlier grids, reused by [`Grid::new_var`].
    spare_vars: Vec<GridVar>,
}

impl Grid {
    /// Vertices per row.
    #[inline]
    pub fn row(&self) -> usize {
        self.nu + 1
    }
    /// Total vertices.
    #[inline]
    pub fn len(&self) -> usize {
        (self.nu + 1) * (self.nv + 1)
    }
    /// True when the grid has no vertex.
    pub fn is_empty(&self) -> bool {
        self.p.is_empty()
    }
    /// Resizes every array for `nu × nv` micropolygons, keeping capacity (no allocation once
    /// warmed up). Contents are unspecified until written.
    pub fn reset(&mut self, nu: usize, nv: usize) {
        self.nu = nu;
        self.nv = nv;
        self.block_rows = 0;
        let n = (nu + 1) * (nv + 1);
        for a in [&mut self.p, &mut self.n, &mut self.ng, &mut self.dpdu, &mut self.dpdv, &mut self.cs, &mut self.os, &mut self.ci, &mut self.oi] {
            a.clear();
            a.resize(n, Vec3::ZERO);
        }
        for a in [&mut self.u, &mut self.v, &mut self.s, &mut self.t] {
            a.clear();
            a.resize(n, 0.0);
        }
        self.aov.clear();
        // Keep the variables' buffers for the next grid's (no allocation per grid).
        self.spare_vars.append(&mut self.vars);
    }
    /// A variable named `name` of `width` scalars per vertex, its values zero, from a spare
    /// buffer when there is one (push it onto [`Grid::vars`]).
    pub fn new_var(&mut self, name: &str, width: usize) -> GridVar {
        let mut var = self.spare_vars.pop().unwrap_or_default();
        var.name.clear();
        var.name.push_str(name);
        var.width = width;
        var.values.clear();
        var.values.resize(self.len() * width, 0.0);
        var
    }
    /// Copies `from`'s diced vertex data (positions, normals, derivatives, parameters, Cs, Os;
    /// not the user variables or shading results) into this grid's vertices from `at` on.
    pub fn copy_diced_from(&mut self, from: &Grid, at: usize) {
        let span = at..at + from.p.len();
        for (to, from) in [
            (&mut self.p, &from.p),
            (&mut self.n, &from.n),
            (&mut self.ng, &from.ng),
            (&mut self.dpdu, &from.dpdu),
            (&mut self.dpdv, &from.dpdv),
            (&mut self.cs, &from.cs),
            (&mut self.os, &from.os),
        ] {
            to[span.clone()].copy_from_slice(from);
        }
        for (to, from) in [(&mut self.u, &from.u), (&mut self.v, &from.v), (&mut self.s, &from.s), (&mut self.t, &from.t)] {
            to[span.clone()].copy_from_slice(from);
        }
    }
    /// True when micropolygon row `iv` joins two pieces of a joined grid (see
    /// [`Grid::block_rows`]) rather than being a surface.
    #[inline]
    pub fn is_join_row(&self, iv: usize) -> bool {
        self.block_rows > 0 && (iv + 1).is_multiple_of(self.block_rows)
    }
    /// True when every position, normal and color is finite.
    pub fn is_finite(&self) -> bool {
        self.p.iter().chain(&self.n).chain(&self.cs).chain(&self.os).all(|v| v.is_finite())
    }
}
