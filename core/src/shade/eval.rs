//! The shading loop: lights prepared once per grid, then one pass over the grid's vertices.

use super::{Light, LightKind, SurfaceKind, SurfaceShader};
use crate::grid::{Grid, GridVar};
use crate::shadow::{ShadowLookup, ShadowMap};
use glam::Vec3;
use serde::{Deserialize, Serialize};
use smallvec::SmallVec;

/// How `specular()` turns roughness into a Blinn exponent.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum SpecularConvention {
    /// PRMan's convention, which BMRT and Aqsis emulate (the default): the exponent is
    /// `1 / (roughness / 8)`, i.e. `pow(max(0, N·H), 8/roughness)` — Aqsis's `specular()` and
    /// `specularbrdf()` compute exactly this expression. The scenes of the RenderMan world were
    /// authored against it.
    #[default]
    PrMan,
    /// RISpec 3.2 §15 read literally: `pow(max(0, N·H), 1/roughness)`, which gives much broader
    /// highlights for the same roughness (`Option "reyes" "specularconvention" "rispec"`).
    RiSpec,
}

impl SpecularConvention {
    /// The exponent for `roughness`.
    pub fn exponent(self, roughness: f32) -> f32 {
        match self {
            SpecularConvention::RiSpec => 1.0 / roughness,
            // Written as Aqsis writes it; dividing by 8 is exact, so this is 8/roughness rounded once.
            SpecularConvention::PrMan => 1.0 / (roughness / 8.0),
        }
    }

    /// The convention named as in `Option "reyes" "specularconvention"`: `"prman"` (also
    /// `"aqsis"`, `"bmrt"`) or `"rispec"`.
    pub fn from_name(name: &str) -> Option<SpecularConvention> {
        match name.to_ascii_lowercase().as_str() {
            "prman" | "aqsis" | "bmrt" => Some(SpecularConvention::PrMan),
            "rispec" => Some(SpecularConvention::RiSpec),
            _ => None,
        }
    }

    /// The option value naming this convention.
    pub fn name(self) -> &'static str {
        match self {
            SpecularConvention::PrMan => "prman",
            SpecularConvention::RiSpec => "rispec",
        }
    }
}

/// Options of [`shade_grid_with`] (the defaults are what [`super::shade_grid`] uses).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ShadeOptions {
    /// The specular exponent's convention.
    pub specular: SpecularConvention,
}

/// The grid-invariant part of a non-ambient light, with its shadow map when it has one.
#[derive(Clone, Copy, Debug)]
struct PreparedLight<'a> {
    emission: Emission,
    shadow: Option<(&'a ShadowMap, &'a ShadowLookup)>,
}

/// How a non-ambient light reaches a point.
#[derive(Clone, Copy, Debug)]
enum Emission {
    /// `solar(A, 0)`: the surface-to-light direction and color are the same everywhere.
    Distant { to_light: Vec3, color: Vec3 },
    /// `illuminate(from)` with 1/d² falloff.
    Point { from: Vec3, color: Vec3 },
    /// `illuminate(from, A, coneangle)` with beam distribution and smoothstep edge.
    Spot { from: Vec3, axis: Vec3, cos_cone: f32, cos_inner: f32, beam: f32, color: Vec3 },
}

/// Most scenes have a handful of lights: keep them on the stack.
type PreparedLights<'a> = SmallVec<[PreparedLight<'a>; 8]>;

/// Splits lights into the summed ambient color and the prepared non-ambient lights; a light's
/// shadow lookup finds its map in `maps`.
fn prepare_lights<'a>(lights: &[&'a Light], maps: &'a [ShadowMap]) -> (Vec3, PreparedLights<'a>) {
    let mut ambient = Vec3::ZERO;
    let mut prepared = PreparedLights::new();
    for light in lights {
        let shadow = light.shadow.as_ref().and_then(|s| s.lookup.as_ref()).and_then(|l| maps.get(l.map as usize).map(|m| (m, l)));
        let mut push = |emission| prepared.push(PreparedLight { emission, shadow });
        let color = Vec3::from(light.color) * light.intensity;
        let from = Vec3::from(light.from);
        let to = Vec3::from(light.to);
        match light.kind {
            LightKind::Ambient => ambient += color,
            LightKind::Distant => {
                // The light travels along to - from; the surface sees it coming from from - to.
                let to_light = (from - to).normalize_or_zero();
                if to_light != Vec3::ZERO {
                    push(Emission::Distant { to_light, color });
                }
            }
            LightKind::Point => push(Emission::Point { from, color }),
            LightKind::Spot => {
                let axis = (to - from).normalize_or_zero();
                if axis != Vec3::ZERO {
                    push(Emission::Spot {
                        from,
                        axis,
                        cos_cone: light.cone_angle.min(std::f32::consts::PI).cos(),
                        cos_inner: (light.cone_angle - light.cone_delta_angle).cos(),
                        beam: light.beam_distribution,
                        color,
                    });
                }
            }
        }
    }
    (ambient, prepared)
}

/// RSL `smoothstep(min, max, x)`: 0 below `min`, 1 at or above `max`, Hermite in between.
#[inline]
pub(crate) fn smoothstep(min: f32, max: f32, x: f32) -> f32 {
    if x < min {
        0.0
    } else if x >= max {
        1.0
    } else {
        let t = (x - min) / (max - min);
        t * t * (3.0 - 2.0 * t)
    }
}

impl PreparedLight<'_> {
    /// `Cl` of a shadowed light scaled by `1 - shadow(shadowname, Ps)`; asked only where the
    /// light reaches the front of the surface, so no lookup is spent on the others.
    #[inline]
    fn shadowed(&self, cl: Vec3, p: Vec3) -> Vec3 {
        match self.shadow {
            None => cl,
            Some((map, lookup)) => cl * (1.0 - map.occlusion(lookup, p)),
        }
    }
}

impl Emission {
    /// The unit surface-to-light vector and `Cl` at `p`, or `None` where the light's
    /// `illuminate`/`solar` statement does not reach `p`.
    #[inline]
    fn at(&self, p: Vec3) -> Option<(Vec3, Vec3)> {
        match *self {
            Emission::Distant { to_light, color } => Some((to_light, color)),
            Emission::Point { from, color } => {
                let to_light = from - p;
                let d2 = to_light.length_squared();
                (d2 > 0.0).then(|| (to_light / d2.sqrt(), color / d2))
            }
            Emission::Spot { from, axis, cos_cone, cos_inner, beam, color } => {
                let to_light = from - p;
                let d2 = to_light.length_squared();
                if d2 <= 0.0 {
                    return None;
                }
                let distance = d2.sqrt();
                // The light shader's L is P - from: the angle to the axis is measured on it.
                let cos_angle = -to_light.dot(axis) / distance;
                if cos_angle < cos_cone {
                    return None;
                }
                let atten = pow_unit(cos_angle, beam) / d2 * smoothstep(cos_cone, cos_inner, cos_angle);
                Some((to_light / distance, color * atten))
            }
        }
    }
}

/// Per-vertex overrides of shader parameters by primitive variables of the same name.
struct Overrides<'a> {
    ka: Option<&'a [f32]>,
    kd: Option<&'a [f32]>,
    ks: Option<&'a [f32]>,
    roughness: Option<&'a [f32]>,
    specular_color: Option<&'a [f32]>,
}

impl<'a> Overrides<'a> {
    fn find(vars: &'a [GridVar], n: usize) -> Self {
        let var = |name: &str, width: usize| vars.iter().find(|v| v.name == name && v.width == width && v.values.len() >= n * width).map(|v| v.values.as_slice());
        Overrides { ka: var("Ka", 1), kd: var("Kd", 1), ks: var("Ks", 1), roughness: var("roughness", 1), specular_color: var("specularcolor", 3) }
    }
}

/// `x^exponent` for `x` in [0, 1]; integral exponents (8/roughness is 80 and 1/roughness 10 for the
/// default roughness) use repeated multiplication, several times faster than `powf`.
#[inline]
pub(crate) fn pow_unit(x: f32, exponent: f32) -> f32 {
    if x <= 0.0 {
        return 0.0;
    }
    let whole = exponent as i32;
    if whole as f32 == exponent && (0..=256).contains(&whole) { x.powi(whole) } else { x.powf(exponent) }
}

#[inline]
fn pick(values: Option<&[f32]>, index: usize, uniform: f32) -> f32 {
    values.map_or(uniform, |v| v[index])
}

/// [`super::shade_grid`] with explicit options.
///
/// Primitive variables named like a parameter of the surface (`Ka`, `Kd`, `Ks`, `roughness`
/// as floats, `specularcolor` as a color) override it per vertex, as RISpec says.
///
/// Shadowed lights look their maps up in `maps` (the frame's [`crate::render::FrameSetup::shadow_maps`]).
pub fn shade_grid_with(grid: &mut Grid, surface: &SurfaceShader, lights: &[&Light], maps: &[ShadowMap], orthographic: bool, options: &ShadeOptions) {
    // Every array has grid.len() entries after Grid::reset; take the shortest anyway so a
    // malformed grid cannot make shading index out of bounds.
    let n = grid.len().min(grid.p.len()).min(grid.n.len()).min(grid.ng.len()).min(grid.cs.len()).min(grid.os.len());
    grid.ci.resize(n, Vec3::ZERO);
    grid.oi.resize(n, Vec3::ZERO);
    grid.oi[..n].copy_from_slice(&grid.os[..n]);

    let kind = surface.kind;
    if kind == SurfaceKind::Constant {
        for i in 0..n {
            grid.ci[i] = bounded_radiance(grid.os[i] * grid.cs[i]);
        }
        return;
    }
    if kind == SurfaceKind::DefaultSurface {
        // As the reference renderers draw it (Aqsis's built-in defaultsurface): with
        // d = normalize(N)·normalize(I), Ci = Os * Cs * (Ka + Kd * d²), Ka = .2, Kd = .8, the
        // square taking both sides alike.
        for i in 0..n {
            let incident = if orthographic { Vec3::Z } else { grid.p[i].normalize_or_zero() };
            let d = grid.n[i].normalize_or_zero().dot(incident);
            grid.ci[i] = bounded_radiance(grid.os[i] * (grid.cs[i] * (0.8 * d * d + 0.2)));
        }
        return;
    }

    let (ambient, prepared) = prepare_lights(lights, maps);
    let (wants_diffuse, wants_specular, colored_specular) = light_terms(kind);
    let Grid { p: positions, n: normals, ng: geometric_normals, cs, os, ci: out_ci, vars, .. } = grid;
    let overrides = Overrides::find(vars, n);

    for i in 0..n {
        let p = positions[i];
        let incident = if orthographic { Vec3::Z } else { p };
        let view = -incident.normalize_or_zero();
        let nf = facing_normal(normals[i], geometric_normals[i], incident, view);

        let mut diffuse = Vec3::ZERO;
        let mut specular = Vec3::ZERO;
        if !prepared.is_empty() {
            let exponent = if wants_specular { options.specular.exponent(pick(overrides.roughness, i, surface.roughness).max(super::MIN_ROUGHNESS)) } else { 0.0 };
            for light in &prepared {
                let Some((to_light, cl)) = light.emission.at(p) else { continue };
                // illuminance(P, N, PI/2): lights behind the surface contribute nothing.
                let cos_light = nf.dot(to_light);
                if cos_light <= 0.0 {
                    continue;
                }
                let cl = light.shadowed(cl, p);
                if wants_diffuse {
                    diffuse += cl * cos_light;
                }
                if wants_specular {
                    let half = (to_light + view).normalize_or_zero();
                    specular += cl * pow_unit(nf.dot(half), exponent);
                }
            }
        }

        out_ci[i] = bounded_radiance(os[i] * combine(surface, &overrides, i, cs[i], ambient, diffuse, specular, colored_specular));
    }
}

/// Which light terms a built-in lit surface sums: (diffuse, specular, specular tinted by
/// `specularcolor`).
fn light_terms(kind: SurfaceKind) -> (bool, bool, bool) {
    let plastic = matches!(kind, SurfaceKind::Plastic | SurfaceKind::PaintedPlastic);
    (plastic || kind == SurfaceKind::Matte, kind != SurfaceKind::Matte, plastic)
}

/// A built-in surface's `Ci` (before `Os`) at vertex `i` from its summed light terms: RISpec's
/// matte, metal and plastic formulas (parameters overridden per vertex by primitive variables).
#[allow(clippy::too_many_arguments)]
#[inline]
fn combine(surface: &SurfaceShader, overrides: &Overrides, i: usize, cs: Vec3, ambient: Vec3, diffuse: Vec3, specular: Vec3, colored_specular: bool) -> Vec3 {
    let ka = pick(overrides.ka, i, surface.ka);
    let base = match surface.kind {
        SurfaceKind::Metal | SurfaceKind::ShinyMetal => ambient * ka + specular * pick(overrides.ks, i, surface.ks),
        _ => ambient * ka + diffuse * pick(overrides.kd, i, surface.kd),
    };
    let mut ci = cs * base;
    if colored_specular {
        let spec_color = match overrides.specular_color {
            Some(v) => Vec3::new(v[3 * i], v[3 * i + 1], v[3 * i + 2]),
            None => Vec3::from(surface.specular_color),
        };
        ci += spec_color * pick(overrides.ks, i, surface.ks) * specular;
    }
    ci
}

/// Largest colour magnitude a shaded point may carry. Far below `f32::MAX`, so the pixel filter's
/// weighted sums (thousands of samples) cannot overflow to infinity; far above any real radiance.
pub const MAX_RADIANCE: f32 = 1e30;

/// Keeps a shaded colour finite and filterable: NaN becomes 0 and magnitudes beyond
/// [`MAX_RADIANCE`] are clamped (lights of intensity 3e38 are legal RIB).
#[inline]
pub fn bounded_radiance(c: Vec3) -> Vec3 {
    let fix = |v: f32| if v.is_nan() { 0.0 } else { v.clamp(-MAX_RADIANCE, MAX_RADIANCE) };
    Vec3::new(fix(c.x), fix(c.y), fix(c.z))
}

/// `faceforward(normalize(N), I)` with RSL's default reference `Ng`: flips the shading normal
/// when the geometric normal faces along I. Degenerate normals fall back to the other normal,
/// then to the viewer, so the result is always unit length or the viewer direction.
#[inline]
fn facing_normal(n: Vec3, ng: Vec3, incident: Vec3, view: Vec3) -> Vec3 {
    let mut shading = n.normalize_or_zero();
    if shading == Vec3::ZERO {
        shading = ng.normalize_or_zero();
        if shading == Vec3::ZERO {
            return view;
        }
    }
    let reference = if ng == Vec3::ZERO { shading } else { ng };
    if incident.dot(reference) > 0.0 { -shading } else { shading }
}

/// What a built-in light gives at points `p` (camera space), in the form the shading
/// language's `illuminance` reads: surface-to-light vectors (their length the distance for
/// positional lights), `Cl` with any shadow applied, and where the light reaches.
pub fn builtin_light_sample(light: &Light, maps: &[ShadowMap], p: &[Vec3], out: &mut crate::shading::exec::LightSample) {
    let (ambient, prepared) = prepare_lights(&[light], maps);
    out.l.clear();
    out.cl.clear();
    out.reach.clear();
    out.category.clear();
    if light.kind == LightKind::Ambient {
        out.ambient = true;
        out.l.resize(p.len(), Vec3::ZERO);
        out.cl.resize(p.len(), ambient);
        out.reach.resize(p.len(), true);
        return;
    }
    out.ambient = false;
    let Some(prepared) = prepared.first() else {
        // A light with no direction lights nothing.
        out.l.resize(p.len(), Vec3::ZERO);
        out.cl.resize(p.len(), Vec3::ZERO);
        out.reach.resize(p.len(), false);
        return;
    };
    for &q in p {
        match prepared.emission.at(q) {
            Some((to_light, cl)) => {
                let distance = match prepared.emission {
                    Emission::Distant { .. } => 1.0,
                    Emission::Point { from, .. } | Emission::Spot { from, .. } => (from - q).length(),
                };
                out.l.push(to_light * distance);
                out.cl.push(prepared.shadowed(cl, q));
                out.reach.push(true);
            }
            None => {
                out.l.push(Vec3::ZERO);
                out.cl.push(Vec3::ZERO);
                out.reach.push(false);
            }
        }
    }
}

/// A built-in surface shaded from lights already evaluated at the grid's points (the path
/// taken when some light is a compiled shader): the same formulas as [`shade_grid_with`].
pub fn shade_builtin_from_lights(grid: &mut Grid, surface: &SurfaceShader, lights: &[crate::shading::exec::LightSample], orthographic: bool, options: &ShadeOptions) {
    let n = grid.len().min(grid.p.len()).min(grid.n.len()).min(grid.ng.len()).min(grid.cs.len()).min(grid.os.len());
    grid.ci.resize(n, Vec3::ZERO);
    grid.oi.resize(n, Vec3::ZERO);
    grid.oi[..n].copy_from_slice(&grid.os[..n]);
    let kind = surface.kind;
    if matches!(kind, SurfaceKind::Constant | SurfaceKind::DefaultSurface) {
        shade_grid_with(grid, surface, &[], &[], orthographic, options);
        return;
    }
    let (wants_diffuse, wants_specular, colored_specular) = light_terms(kind);
    let Grid { p: positions, n: normals, ng: geometric_normals, cs, os, ci: out_ci, vars, .. } = grid;
    let overrides = Overrides::find(vars, n);
    for i in 0..n {
        let p = positions[i];
        let incident = if orthographic { Vec3::Z } else { p };
        let view = -incident.normalize_or_zero();
        let nf = facing_normal(normals[i], geometric_normals[i], incident, view);
        let exponent = if wants_specular { options.specular.exponent(pick(overrides.roughness, i, surface.roughness).max(super::MIN_ROUGHNESS)) } else { 0.0 };
        let (mut ambient, mut diffuse, mut specular) = (Vec3::ZERO, Vec3::ZERO, Vec3::ZERO);
        for light in lights {
            let cl = light.cl.get(i).copied().unwrap_or(Vec3::ZERO);
            if light.ambient {
                ambient += cl;
                continue;
            }
            if !light.reach.get(i).copied().unwrap_or(false) {
                continue;
            }
            let to_light = light.l.get(i).copied().unwrap_or(Vec3::ZERO).normalize_or_zero();
            let cos_light = nf.dot(to_light);
            if cos_light <= 0.0 {
                continue;
            }
            if wants_diffuse {
                diffuse += cl * cos_light;
            }
            if wants_specular {
                let half = (to_light + view).normalize_or_zero();
                specular += cl * pow_unit(nf.dot(half), exponent);
            }
        }
        out_ci[i] = bounded_radiance(os[i] * combine(surface, &overrides, i, cs[i], ambient, diffuse, specular, colored_specular));
    }
}
