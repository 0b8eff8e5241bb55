//! Built-in shading over whole grids: the RI standard surface and light shaders in Rust.
//!
//! CONTRACT (helper C fills the bodies; keep the signatures):
//! - [`SurfaceShader::from_request`] builds a surface from `Surface "name" params`; an unknown
//!   name falls back to `defaultsurface` and returns a warning.
//! - [`Light::from_request`] builds a light from `LightSource "name" params`, with its
//!   `from`/`to` points transformed into camera space by `shader_to_camera`.
//! - [`shade_grid`] reads `p, n, ng, cs, os, s, t, u, v` of a diced grid and writes `ci, oi`.

use crate::grid::Grid;
use crate::rib::ParamList;
use glam::Mat4;
use serde::{Deserialize, Serialize};

/// Which built-in surface.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum SurfaceKind {
    /// `defaultsurface` (also the fallback for unknown names).
    #[default]
    DefaultSurface,
    /// `constant`
    Constant,
    /// `matte`
    Matte,
    /// `metal`
    Metal,
    /// `shinymetal`
    ShinyMetal,
    /// `plastic`
    Plastic,
    /// `paintedplastic`
    PaintedPlastic,
}

/// A surface shader instance with its parameters resolved (defaults as in RISpec).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SurfaceShader {
    /// Which shader.
    pub kind: SurfaceKind,
    /// Ka
    pub ka: f32,
    /// Kd
    pub kd: f32,
    /// Ks
    pub ks: f32,
    /// Kr (shinymetal)
    pub kr: f32,
    /// roughness
    pub roughness: f32,
    /// specularcolor
    pub specular_color: [f32; 3],
}

/// Which built-in light.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum LightKind {
    /// `ambientlight`
    Ambient,
    /// `distantlight`
    Distant,
    /// `pointlight`
    Point,
    /// `spotlight`
    Spot,
}

/// A light source in camera space.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Light {
    /// Which light.
    pub kind: LightKind,
    /// intensity
    pub intensity: f32,
    /// lightcolor
    pub color: [f32; 3],
    /// `from`, camera space.
    pub from: [f32; 3],
    /// `to`, camera space.
    pub to: [f32; 3],
    /// spotlight coneangle (radians)
    pub cone_angle: f32,
    /// spotlight conedeltaangle (radians)
    pub cone_delta_angle: f32,
    /// spotlight beamdistribution
    pub beam_distribution: f32,
}

impl SurfaceShader {
    /// Builds a surface from its RIB name and parameters. Unknown names give `defaultsurface`
    /// and `Some(warning text)`.
    pub fn from_request(name: &str, params: &ParamList) -> (SurfaceShader, Option<String>) {
        let _ = (name, params);
        (SurfaceShader::default(), None)
    }
}

impl Light {
    /// Builds a light from its RIB name and parameters; `shader_to_camera` maps the light's
    /// shader space (the current transform at LightSource) to camera space.
    /// Unknown names are an `Err(message)`.
    pub fn from_request(name: &str, params: &ParamList, shader_to_camera: &Mat4) -> Result<Light, String> {
        let _ = (params, shader_to_camera);
        Err(format!("unknown light shader \"{name}\""))
    }
}

/// Shades a diced grid: writes `grid.ci` and `grid.oi` from the surface and the lights.
/// `orthographic` selects the viewing vector I (camera rays along +z instead of through P).
pub fn shade_grid(grid: &mut Grid, surface: &SurfaceShader, lights: &[&Light], orthographic: bool) {
    let _ = (surface, lights, orthographic);
    grid.ci.clone_from(&grid.cs);
    grid.oi.clone_from(&grid.os);
}
