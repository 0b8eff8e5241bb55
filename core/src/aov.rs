//! Arbitrary output variables (AOVs): Displays whose mode names a shader global (`"N"`, `"s"`,
//! `"Cs"`, ...) or a surface shader parameter (`"float myval"`, `"varying color diff"`, or a
//! name given a type by `Declare`), and how their values travel from shading to the image.
//!
//! - [`FrameAovs`] is the frame's list of channels (from every AOV Display of the frame, each
//!   variable once) and their layout: `stride` floats per micropolygon vertex, sample and pixel,
//!   channel after channel. A frame without AOVs has none, and nothing below runs.
//! - After a grid is shaded its values are copied into [`crate::grid::Grid::aov`]: a global as
//!   the surface shader left it (a compiled shader that assigns `N` gives its `N`; otherwise the
//!   value it saw), a parameter from the shader that declares it (zeros where the shader has no
//!   such parameter, as in PRMan and Aqsis), `Ci` and `Oi` after the atmosphere.
//! - The hider carries them per sample, from the nearest hit (transparent layers are not
//!   composited: the nearest surface's values are the sample's, as Aqsis keeps them), and filters
//!   them with the pixel filter like colour (samples that hit nothing count as zeros).
//! - The display writes them with its own quantization (float unless `"quantize"` or
//!   `Quantize "name"` says otherwise, as Aqsis does) and one or three channels.

use crate::grid::Grid;
use crate::shading::ir::{Global, Program};
use glam::Vec3;
use serde::{Deserialize, Serialize};

/// Most channels a frame's AOVs may have (floats per sample): more are refused with a warning.
pub const MAX_AOV_FLOATS: u32 = 64;

/// Where an AOV's values come from.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum AovSource {
    /// A shader global.
    Global(Global),
    /// A parameter of the surface shader (zeros where the shader has none of that name and width).
    Param(String),
}

/// One output variable of a frame.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct AovChannel {
    /// The variable's name.
    pub name: String,
    /// Where its values come from.
    pub source: AovSource,
    /// Floats per value: 1 (float) or 3 (color, point, vector, normal).
    pub width: u32,
    /// Its first float within a sample's `stride`.
    pub offset: u32,
}

/// The frame's output variables (empty in a frame without AOV Displays).
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct FrameAovs {
    /// The channels, in the order Displays first named them.
    pub channels: Vec<AovChannel>,
    /// Floats per vertex, sample and pixel (the sum of the channels' widths).
    pub stride: u32,
}

/// What an AOV Display mode names: a variable and, when the mode carries a type, its width.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct AovRequest {
    /// The variable's name.
    pub name: String,
    /// Floats per value from the mode's type (`None`: a bare name).
    pub width: Option<u32>,
}

/// Why a Display mode cannot be an AOV.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum AovError {
    /// Neither a shader global nor typed (inline or by `Declare`).
    #[error("\"{0}\" is not a shader global and has no type (declare it, or write e.g. \"varying float {0}\")")]
    Unknown(String),
    /// A type that has no image channels.
    #[error("\"{name}\": a {ty} cannot be an output image (float, color, point, vector and normal can)")]
    BadType {
        /// The variable.
        name: String,
        /// Its type word.
        ty: String,
    },
    /// The mode's type disagrees with the global's.
    #[error("\"{name}\" is a global of {global} floats, not {given}")]
    GlobalWidth {
        /// The variable.
        name: String,
        /// The global's width.
        global: u32,
        /// The mode's width.
        given: u32,
    },
    /// Malformed.
    #[error("display mode \"{0}\" is not a variable (\"name\" or \"[class] type name\")")]
    Malformed(String),
    /// Too many.
    #[error("the frame's output variables would need more than {MAX_AOV_FLOATS} floats per sample")]
    TooMany,
}

/// Globals a surface shader sees that can be written out. `L`, `Cl` and `Ol` exist only inside
/// `illuminance` loops and are not among them.
fn output_global(name: &str) -> Option<Global> {
    Global::from_name(name).filter(|g| !matches!(g, Global::L | Global::Cl | Global::Ol))
}

/// Floats per value of a global.
fn global_width(g: Global) -> u32 {
    g.ty().width() as u32
}

/// Reads a Display mode as a variable: `"N"`, `"myval"`, or a declaration with its name
/// (`"float myval"`, `"varying point Pw"`; RIB's own declaration syntax, the class ignored).
pub fn parse_mode(mode: &str) -> Result<AovRequest, AovError> {
    use crate::rib::decl::{DeclError, parse_declaration, type_name};
    use crate::rib::request::Type;
    let malformed = || AovError::Malformed(mode.to_string());
    let words: Vec<&str> = mode.split_whitespace().collect();
    let (width, name) = match words.as_slice() {
        [name] => (None, *name),
        [_, _] | [_, _, _] => match parse_declaration(mode) {
            Ok((decl, Some(name))) => match decl.ty {
                _ if decl.array != 1 => return Err(AovError::BadType { name: name.to_string(), ty: format!("{}[{}]", type_name(decl.ty), decl.array) }),
                Type::Float => (Some(1), name),
                Type::Color | Type::Point | Type::Vector | Type::Normal => (Some(3), name),
                other => return Err(AovError::BadType { name: name.to_string(), ty: type_name(other).to_string() }),
            },
            Err(DeclError::UnknownType(ty)) => return Err(AovError::BadType { name: words[words.len() - 1].to_string(), ty }),
            Ok((_, None)) | Err(_) => return Err(malformed()),
        },
        _ => return Err(malformed()),
    };
    let valid_name = name.chars().next().is_some_and(|c| c.is_ascii_alphabetic() || c == '_') && name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_' || c == ':');
    if !valid_name {
        return Err(malformed());
    }
    Ok(AovRequest { name: name.to_string(), width })
}

impl FrameAovs {
    /// True when the frame has no output variables.
    pub fn is_empty(&self) -> bool {
        self.channels.is_empty()
    }

    /// The channel for a Display asking for `request`, added when no earlier Display asked for
    /// the same variable: `(offset, width)` in the frame's stride.
    pub fn add(&mut self, request: &AovRequest) -> Result<(u32, u32), AovError> {
        let global = output_global(&request.name);
        let (source, width) = match (global, request.width) {
            (Some(g), Some(w)) if w != global_width(g) => return Err(AovError::GlobalWidth { name: request.name.clone(), global: global_width(g), given: w }),
            (Some(g), _) => (AovSource::Global(g), global_width(g)),
            (None, Some(w)) => (AovSource::Param(request.name.clone()), w),
            (None, None) => return Err(AovError::Unknown(request.name.clone())),
        };
        if let Some(c) = self.channels.iter().find(|c| c.name == request.name) {
            if c.width == width {
                return Ok((c.offset, c.width));
            }
            return Err(AovError::GlobalWidth { name: request.name.clone(), global: c.width, given: width });
        }
        if self.stride + width > MAX_AOV_FLOATS {
            return Err(AovError::TooMany);
        }
        let offset = self.stride;
        self.channels.push(AovChannel { name: request.name.clone(), source, width, offset });
        self.stride += width;
        Ok((offset, width))
    }

    /// Fills `grid.aov` from the shaded grid alone: globals as the grid holds them, parameters
    /// as zeros (a built-in surface has no output parameters). Does nothing without AOVs.
    pub fn capture_from_grid(&self, grid: &mut Grid) {
        self.capture(grid, None);
    }

    /// Fills `grid.aov` after a compiled surface ran on machine `m`: its parameters, and the
    /// globals it used as it left them; the others from the grid.
    pub fn capture_from_program(&self, grid: &mut Grid, m: &crate::shading::exec::Machine, program: &Program) {
        self.capture(grid, Some((m, program)));
    }

    fn capture(&self, grid: &mut Grid, shader: Option<(&crate::shading::exec::Machine, &Program)>) {
        if self.is_empty() {
            return;
        }
        let n = grid.len();
        let stride = self.stride as usize;
        let mut out = std::mem::take(&mut grid.aov);
        out.clear();
        out.resize(n * stride, 0.0);
        for c in &self.channels {
            let (offset, width) = (c.offset as usize, c.width as usize);
            let from_shader = shader.and_then(|(m, program)| {
                let reg = match &c.source {
                    // Ci and Oi are taken after the atmosphere ([`FrameAovs::refresh_colour`]).
                    AovSource::Global(Global::Ci | Global::Oi) => None,
                    AovSource::Global(g) => program.global(*g),
                    AovSource::Param(name) => program.param(name).filter(|p| p.ty.width() == width && p.array.is_none()).map(|p| p.reg),
                }?;
                m.get(reg)
            });
            match from_shader {
                Some((data, varying)) => {
                    for (i, dst) in out.chunks_exact_mut(stride).enumerate() {
                        let k = if varying { i * width } else { 0 };
                        if let Some(src) = data.get(k..k + width) {
                            dst[offset..offset + width].copy_from_slice(src);
                        }
                    }
                }
                None => match &c.source {
                    AovSource::Global(g) => write_global(grid, *g, &mut out, offset, stride),
                    // Not this shader's variable: zeros.
                    AovSource::Param(_) => {}
                },
            }
            // Normals are written as unit vectors (as Aqsis writes them): a grid's N has the
            // length dicing gave it, which no image of normals wants.
            if matches!(c.source, AovSource::Global(Global::N | Global::Ng)) {
                for value in out.chunks_exact_mut(stride) {
                    let n = Vec3::from_slice(&value[offset..offset + 3]).normalize_or_zero();
                    value[offset..offset + 3].copy_from_slice(&n.to_array());
                }
            }
        }
        grid.aov = out;
    }

    /// Writes the grid's final `Ci` and `Oi` (after the atmosphere) into its AOV channels.
    pub fn refresh_colour(&self, grid: &mut Grid) {
        let stride = self.stride as usize;
        let mut out = std::mem::take(&mut grid.aov);
        for c in self.channels.iter().filter(|c| matches!(c.source, AovSource::Global(Global::Ci | Global::Oi))) {
            if let AovSource::Global(g) = c.source {
                write_global(grid, g, &mut out, c.offset as usize, stride);
            }
        }
        grid.aov = out;
    }
}

/// Writes global `g` of every vertex of `grid` at `offset` of each `stride` floats of `out`.
fn write_global(grid: &Grid, g: Global, out: &mut [f32], offset: usize, stride: usize) {
    let n = grid.len();
    let vec3 = |values: &[Vec3], out: &mut [f32]| {
        for (dst, v) in out.chunks_exact_mut(stride).zip(values.iter().take(n)) {
            dst[offset..offset + 3].copy_from_slice(&v.to_array());
        }
    };
    let scalar = |values: &[f32], out: &mut [f32]| {
        for (dst, v) in out.chunks_exact_mut(stride).zip(values.iter().take(n)) {
            dst[offset] = *v;
        }
    };
    let constant = |values: &[f32], out: &mut [f32]| {
        for dst in out.chunks_exact_mut(stride) {
            dst[offset..offset + values.len()].copy_from_slice(values);
        }
    };
    match g {
        Global::P | Global::Ps => vec3(&grid.p, out),
        Global::N => vec3(&grid.n, out),
        Global::Ng => vec3(&grid.ng, out),
        Global::dPdu => vec3(&grid.dpdu, out),
        Global::dPdv => vec3(&grid.dpdv, out),
        Global::Cs => vec3(&grid.cs, out),
        Global::Os => vec3(&grid.os, out),
        Global::Ci => vec3(&grid.ci, out),
        Global::Oi => vec3(&grid.oi, out),
        // The eye is at the camera-space origin; I runs from it to P (a perspective camera's).
        Global::I => vec3(&grid.p, out),
        Global::s => scalar(&grid.s, out),
        Global::t => scalar(&grid.t, out),
        Global::u => scalar(&grid.u, out),
        Global::v => scalar(&grid.v, out),
        Global::du | Global::dv => {
            let row = grid.row();
            let step = match g {
                Global::du if grid.nu > 0 && grid.u.len() > 1 => (grid.u[1] - grid.u[0]).abs(),
                Global::dv if grid.nv > 0 && grid.v.len() > row => (grid.v[row] - grid.v[0]).abs(),
                _ => 0.0,
            };
            constant(&[step], out);
        }
        Global::alpha => constant(&[1.0], out),
        Global::ncomps => constant(&[3.0], out),
        Global::E | Global::L | Global::Cl | Global::Ol | Global::dPdtime => constant(&[0.0; 3], out),
        Global::time | Global::dtime => constant(&[0.0], out),
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn modes_name_globals_or_typed_variables() {
        assert_eq!(parse_mode("N").unwrap(), AovRequest { name: "N".into(), width: None });
        assert_eq!(parse_mode("float myval").unwrap(), AovRequest { name: "myval".into(), width: Some(1) });
        assert_eq!(parse_mode("varying point Pw").unwrap(), AovRequest { name: "Pw".into(), width: Some(3) });
        assert!(matches!(parse_mode("string name"), Err(AovError::BadType { .. })));
        assert!(matches!(parse_mode("a b c d"), Err(AovError::Malformed(_))));
        assert!(matches!(parse_mode("float 3x"), Err(AovError::Malformed(_))));
    }

    #[test]
    fn channels_are_laid_out_once_per_variable() {
        let mut aovs = FrameAovs::default();
        assert_eq!(aovs.add(&parse_mode("N").unwrap()).unwrap(), (0, 3));
        assert_eq!(aovs.add(&parse_mode("float myval").unwrap()).unwrap(), (3, 1));
        assert_eq!(aovs.add(&parse_mode("s").unwrap()).unwrap(), (4, 1));
        // A second Display of the same variable shares its channel.
        assert_eq!(aovs.add(&parse_mode("varying normal N").unwrap()).unwrap(), (0, 3));
        assert_eq!(aovs.stride, 5);
        assert!(matches!(aovs.add(&parse_mode("float N").unwrap()), Err(AovError::GlobalWidth { .. })));
        assert!(matches!(aovs.add(&parse_mode("undeclared").unwrap()), Err(AovError::Unknown(_))));
        assert!(matches!(aovs.add(&parse_mode("Cl").unwrap()), Err(AovError::Unknown(_))));
        assert_eq!(aovs.channels[0].source, AovSource::Global(Global::N));
        assert_eq!(aovs.channels[1].source, AovSource::Param("myval".into()));
    }

    #[test]
    fn a_grid_gives_its_globals_and_zeros_for_parameters() {
        let mut aovs = FrameAovs::default();
        for mode in ["N", "float myval", "t", "du"] {
            aovs.add(&parse_mode(mode).unwrap()).unwrap();
        }
        let mut grid = Grid::default();
        grid.reset(1, 1);
        for k in 0..4 {
            grid.n[k] = Vec3::new(k as f32, 0.0, -1.0);
            grid.t[k] = 0.25 * k as f32;
            grid.u[k] = if k % 2 == 1 { 0.5 } else { 0.0 };
        }
        aovs.capture_from_grid(&mut grid);
        assert_eq!(grid.aov.len(), 4 * 6);
        let h = std::f32::consts::FRAC_1_SQRT_2;
        assert_eq!(&grid.aov[6..12], &[h, 0.0, -h, 0.0, 0.25, 0.5]);
        assert_eq!(&grid.aov[0..3], &[0.0, 0.0, -1.0], "N is written unit length");
        assert!(FrameAovs::default().is_empty());
    }
}
