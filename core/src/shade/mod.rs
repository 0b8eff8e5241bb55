//! Built-in shading over whole grids: the RI standard surface and light shaders in Rust.
//!
//! - [`SurfaceShader::from_request`] builds a surface from `Surface "name" params`; an unknown
//!   name falls back to `defaultsurface` and returns a warning.
//! - [`Light::from_request`] builds a light from `LightSource "name" params`, with its
//!   `from`/`to` points transformed into camera space by `shader_to_camera`.
//! - [`shade_grid`] reads `p, n, ng, cs, os` (and user variables overriding shader parameters)
//!   of a diced grid and writes `ci, oi`.
//!
//! The lighting functions follow RISpec 3.2 §15: `ambient()` sums the lights without an
//! `illuminate`/`solar` statement, `diffuse(N)` and `specular(N, V, roughness)` sum the others
//! inside `illuminance(P, N, PI/2)`, i.e. only lights on the front side of `N` contribute.

mod eval;
mod params;

pub use eval::{MAX_RADIANCE, ShadeOptions, SpecularConvention, bounded_radiance, builtin_light_sample, shade_builtin_from_lights, shade_grid_with};
pub(crate) use eval::{pow_unit, smoothstep};

use crate::grid::Grid;
use crate::rib::ParamList;
use glam::{Mat4, Vec3};
use params::ParamReader;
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

impl SurfaceKind {
    /// The kind for a RIB shader name, if it is one of the built-ins.
    pub fn from_name(name: &str) -> Option<SurfaceKind> {
        Some(match name {
            "defaultsurface" => SurfaceKind::DefaultSurface,
            "constant" => SurfaceKind::Constant,
            "matte" => SurfaceKind::Matte,
            "metal" => SurfaceKind::Metal,
            "shinymetal" => SurfaceKind::ShinyMetal,
            "plastic" => SurfaceKind::Plastic,
            "paintedplastic" => SurfaceKind::PaintedPlastic,
            _ => return None,
        })
    }

    /// The RIB name of this shader.
    pub fn name(self) -> &'static str {
        match self {
            SurfaceKind::DefaultSurface => "defaultsurface",
            SurfaceKind::Constant => "constant",
            SurfaceKind::Matte => "matte",
            SurfaceKind::Metal => "metal",
            SurfaceKind::ShinyMetal => "shinymetal",
            SurfaceKind::Plastic => "plastic",
            SurfaceKind::PaintedPlastic => "paintedplastic",
        }
    }
}

/// A surface shader instance with its parameters resolved (defaults as in RISpec).
///
/// Only the parameters the shader declares are meaningful; the others keep neutral values.
/// `shinymetal` adds `Kr * environment(texturename, R)` to `metal` and `paintedplastic`
/// multiplies `plastic`'s `Cs` by `texture(texturename)`: with no texture named they shade
/// exactly as `metal` and `plastic`.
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
    /// texturename (paintedplastic, shinymetal); empty: none.
    #[serde(default)]
    pub texture_name: String,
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
    /// `shadowspot`/`shadowdistant`: the light's `shadow()` lookup.
    #[serde(default)]
    pub shadow: Option<crate::shadow::LightShadow>,
    /// A light compiled from the shading language: when set, it alone says what the light
    /// does (the fields above keep their defaults).
    #[serde(default)]
    pub program: Option<Box<crate::shading::instance::ShaderRef>>,
}

/// Smallest roughness accepted: the specular exponent is 8/roughness (or 1/roughness), so zero or negative values
/// would give infinite or negative exponents (and NaN highlights).
const MIN_ROUGHNESS: f32 = 1e-4;

impl SurfaceShader {
    /// The shader with RISpec's default parameters for `kind`.
    pub fn with_defaults(kind: SurfaceKind) -> SurfaceShader {
        let (ka, kd, ks, kr) = match kind {
            SurfaceKind::DefaultSurface | SurfaceKind::Constant => (0.0, 0.0, 0.0, 0.0),
            SurfaceKind::Matte => (1.0, 1.0, 0.0, 0.0),
            SurfaceKind::Metal => (1.0, 0.0, 1.0, 0.0),
            SurfaceKind::ShinyMetal => (1.0, 0.0, 1.0, 1.0),
            SurfaceKind::Plastic | SurfaceKind::PaintedPlastic => (1.0, 0.5, 0.5, 0.0),
        };
        SurfaceShader { kind, ka, kd, ks, kr, roughness: 0.1, specular_color: [1.0; 3], texture_name: String::new() }
    }

    /// Builds a surface from its RIB name and parameters. Unknown names give `defaultsurface`
    /// and `Some(warning text)`; parameters the shader does not declare, or with the wrong type,
    /// are ignored and named in the warning text too.
    pub fn from_request(name: &str, params: &ParamList) -> (SurfaceShader, Option<String>) {
        let Some(kind) = SurfaceKind::from_name(name) else {
            let warning = format!("unknown surface shader \"{name}\": using defaultsurface");
            return (SurfaceShader::with_defaults(SurfaceKind::DefaultSurface), Some(warning));
        };
        let mut shader = SurfaceShader::with_defaults(kind);
        let mut reader = ParamReader::new(name, params);
        let uses_ka = !matches!(kind, SurfaceKind::DefaultSurface | SurfaceKind::Constant);
        let uses_kd = matches!(kind, SurfaceKind::Matte | SurfaceKind::Plastic | SurfaceKind::PaintedPlastic);
        let uses_ks = matches!(kind, SurfaceKind::Metal | SurfaceKind::ShinyMetal | SurfaceKind::Plastic | SurfaceKind::PaintedPlastic);
        let uses_specular_color = matches!(kind, SurfaceKind::Plastic | SurfaceKind::PaintedPlastic);
        let uses_texture = matches!(kind, SurfaceKind::ShinyMetal | SurfaceKind::PaintedPlastic);
        if uses_ka {
            reader.float("Ka", &mut shader.ka);
        }
        if uses_kd {
            reader.float("Kd", &mut shader.kd);
        }
        if uses_ks {
            reader.float("Ks", &mut shader.ks);
            reader.float("roughness", &mut shader.roughness);
            if shader.roughness < MIN_ROUGHNESS {
                reader.warn(format!("roughness {} is not positive: clamped to {MIN_ROUGHNESS}", shader.roughness));
                shader.roughness = MIN_ROUGHNESS;
            }
        }
        if kind == SurfaceKind::ShinyMetal {
            reader.float("Kr", &mut shader.kr);
        }
        if uses_specular_color {
            reader.color("specularcolor", &mut shader.specular_color);
        }
        if uses_texture {
            // paintedplastic's texture map, shinymetal's environment map (looked up by the
            // renderer around the lighting: `crate::texture::builtin`).
            reader.string("texturename", &mut shader.texture_name);
        }
        (shader, reader.finish())
    }
}

impl Light {
    /// Builds a light from its RIB name and parameters; `shader_to_camera` maps the light's
    /// shader space (the current transform at LightSource) to camera space. `shadowspot` and
    /// `shadowdistant` are `spotlight` and `distantlight` times `1 - shadow(shadowname, Ps)`:
    /// their shadow parameters go in [`Light::shadow`], which the scene builder completes with
    /// the frame's camera and the renderer with the map ([`crate::shadow::resolve_shadow_maps`]).
    /// Unknown names are an `Err(message)`. Parameters the light does not declare, or with the
    /// wrong type, are ignored and named in the returned warning text (as for surfaces), which
    /// the scene builder turns into a located warning.
    pub fn from_request(name: &str, params: &ParamList, shader_to_camera: &Mat4) -> Result<(Light, Option<String>), String> {
        let kind = match name {
            "ambientlight" => LightKind::Ambient,
            "distantlight" | "shadowdistant" => LightKind::Distant,
            "pointlight" => LightKind::Point,
            "spotlight" | "shadowspot" => LightKind::Spot,
            _ => return Err(format!("unknown light shader \"{name}\"")),
        };
        let mut reader = ParamReader::new(name, params);
        let shadow = matches!(name, "shadowspot" | "shadowdistant").then(|| {
            let mut shadow = crate::shadow::LightShadow {
                name: String::new(),
                origin: String::new(),
                blur: 0.0,
                samples: 16.0,
                width: 1.0,
                bias: None,
                camera_to_world: Mat4::IDENTITY,
                lookup: None,
            };
            reader.string("shadowname", &mut shadow.name);
            reader.float("blur", &mut shadow.blur);
            reader.float("samples", &mut shadow.samples);
            reader.float("width", &mut shadow.width);
            let mut bias = f32::NAN;
            reader.float("bias", &mut bias);
            shadow.bias = bias.is_finite().then_some(bias);
            shadow
        });
        let mut intensity = 1.0;
        let mut color = [1.0; 3];
        let mut from = [0.0; 3];
        let mut to = [0.0, 0.0, 1.0];
        let mut cone_angle = 30f32.to_radians();
        let mut cone_delta_angle = 5f32.to_radians();
        let mut beam_distribution = 2.0;
        reader.float("intensity", &mut intensity);
        reader.color("lightcolor", &mut color);
        if kind != LightKind::Ambient {
            reader.point("from", &mut from);
        }
        if matches!(kind, LightKind::Distant | LightKind::Spot) {
            reader.point("to", &mut to);
        }
        if kind == LightKind::Spot {
            reader.float("coneangle", &mut cone_angle);
            reader.float("conedeltaangle", &mut cone_delta_angle);
            reader.float("beamdistribution", &mut beam_distribution);
        }
        let from_camera = crate::math::map_point(shader_to_camera, Vec3::from(from));
        let to_camera = crate::math::map_point(shader_to_camera, Vec3::from(to));
        if matches!(kind, LightKind::Distant | LightKind::Spot) && (to_camera - from_camera).length_squared() == 0.0 {
            reader.warn("from and to coincide: the light has no direction and lights nothing".to_string());
        }
        let warning = reader.finish();
        let light =
            Light { kind, intensity, color, from: from_camera.to_array(), to: to_camera.to_array(), cone_angle, cone_delta_angle, beam_distribution, shadow, program: None };
        Ok((light, warning))
    }
}

/// Shades a diced grid: writes `grid.ci` and `grid.oi` from the surface and the lights.
/// `orthographic` selects the viewing vector I (camera rays along +z instead of through P).
///
/// Uses the default [`ShadeOptions`] (PRMan's specular exponent `8/roughness`); see
/// [`shade_grid_with`] for RISpec's literal `1/roughness`.
///
/// `N` is faceforwarded against I with `Ng` as the reference (RSL's default), so the dicer must
/// orient `n` and `ng` consistently: a shading normal opposite to its geometric normal ends up
/// facing away from the viewer, as in any RenderMan renderer.
pub fn shade_grid(grid: &mut Grid, surface: &SurfaceShader, lights: &[&Light], maps: &[crate::shadow::ShadowMap], orthographic: bool) {
    shade_grid_with(grid, surface, lights, maps, orthographic, &ShadeOptions::default());
}

#[cfg(test)]
mod tests;
