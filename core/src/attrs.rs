//! Per-primitive attribute records shared by geometry, shading and hiding.
//!
//! The scene builder snapshots the graphics state into an [`Attributes`] each time geometry is
//! declared after a change; primitives refer to it by index into the frame's table, so a farm
//! master sends the table once (in INIT) and every primitive carries only a `u32`.

use crate::shade::SurfaceShader;
use serde::{Deserialize, Serialize};

/// How shading results are interpolated across a micropolygon.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Interpolation {
    /// One color per micropolygon (its first vertex).
    Constant,
    /// Bilinear (Gouraud) across the micropolygon.
    Smooth,
}

/// How the segments of a linear curve meet at its interior vertices.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum LinearJoin {
    /// Each segment is its own strip, square to its own direction, as Aqsis draws them (and the
    /// suites' images show): a sharp bend leaves a notch on its outer side and an overlap on its
    /// inner side.
    #[default]
    Segments,
    /// The strips meet on the bisector, lengthened by the miter factor: no notch or overlap at
    /// any bend (`Attribute "reyes" "linearjoin" "miter"`).
    Miter,
}

/// PRMan's `Attribute "cull"`: what the renderer may drop before shading. Dropping changes
/// only the work done and what shaders' side effects (`bake3d`, `bake`) see, never the image.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Cull {
    /// `"hidden"` (default 1): a piece hidden behind nearer opaque surfaces may be dropped
    /// undiced and unshaded (occlusion culling). 0: it is shaded, and still hidden.
    pub hidden: bool,
    /// `"backfacing"` (default 1): with `Sides 1`, a grid whose every micropolygon faces away
    /// is not surface-shaded. 0: it is shaded, and its back faces still not drawn.
    pub backfacing: bool,
}

impl Default for Cull {
    fn default() -> Self {
        Cull { hidden: true, backfacing: true }
    }
}

/// The attribute state a primitive was declared with.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Attributes {
    /// `Color` (default white).
    pub color: [f32; 3],
    /// `Opacity` (default opaque).
    pub opacity: [f32; 3],
    /// `TextureCoordinates s1 t1 s2 t2 s3 t3 s4 t4` (default the unit square).
    pub texture_coords: [f32; 8],
    /// `ShadingRate` in pixels² per micropolygon (default 1).
    pub shading_rate: f32,
    /// `ShadingInterpolation`.
    pub interpolation: Interpolation,
    /// `Sides` (1 or 2).
    pub sides: u8,
    /// True when normals must be flipped: `Orientation` differs from the handedness of the
    /// current transform (resolved by the scene builder when the primitive is made).
    pub flip_normals: bool,
    /// `Matte`.
    pub matte: bool,
    /// The surface shader (a built-in one; see `surface_program`).
    pub surface: SurfaceShader,
    /// A compiled surface shader; when set it replaces `surface`.
    #[serde(default)]
    pub surface_program: Option<crate::shading::instance::ShaderRef>,
    /// A layered surface shader (`ShaderLayer "surface"`); when set it replaces `surface` and
    /// `surface_program`.
    #[serde(default)]
    pub surface_layers: Option<Box<crate::shading::layers::LayeredShader>>,
    /// A compiled displacement shader.
    #[serde(default)]
    pub displacement: Option<crate::shading::instance::ShaderRef>,
    /// A layered displacement shader (`ShaderLayer "displacement"`); when set it replaces
    /// `displacement`.
    #[serde(default)]
    pub displacement_layers: Option<Box<crate::shading::layers::LayeredShader>>,
    /// A compiled atmosphere shader.
    #[serde(default)]
    pub atmosphere: Option<crate::shading::instance::ShaderRef>,
    /// Object to camera space, kept only for primitives with compiled shaders (their
    /// "object" coordinate system); column-major.
    #[serde(default)]
    pub object_to_camera: Option<[f32; 16]>,
    /// Indices into the frame's light table of the lights illuminating this primitive.
    pub lights: Vec<u32>,
    /// `Attribute "displacementbound" "sphere"` in camera-space units (0 when none).
    pub displacement_bound: f32,
    /// The object name (`Attribute "identifier" "name"`), for messages.
    pub name: Option<String>,
    /// Level of detail (`Detail` and `DetailRange`): the share of each pixel's samples at which
    /// the primitive is drawn, `None` when at all of them (no range given, or the detail is
    /// inside the range's fully visible part).
    pub lod: Option<LodWindow>,
    /// The solid leaf (`SolidBegin "primitive"`, an index into the frame's
    /// [`SolidTable`](crate::csg::SolidTable)) whose closed surface this primitive is part of.
    pub solid: Option<u32>,
    /// `Attribute "reyes" "linearjoin"`: how linear curves' segments meet.
    #[serde(default)]
    pub linear_join: LinearJoin,
    /// `Attribute "cull" "hidden"` and `"backfacing"`.
    #[serde(default)]
    pub cull: Cull,
    /// `Attribute "user"` values by name, for RSL `attribute("user:name", v)`.
    #[serde(default)]
    pub user: Vec<(String, UserValue)>,
}

/// The value of a user option or attribute (`Option "user"`, `Attribute "user"`), as RSL's
/// `option()` and `attribute()` answer it: numbers (integers as floats) or a string.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum UserValue {
    /// Floats (a float, a point or colour, a matrix...).
    Num(Vec<f32>),
    /// The first string of a string parameter.
    Str(String),
}

impl UserValue {
    /// A RIB parameter's value.
    pub fn of(value: &crate::rib::ParamValue) -> UserValue {
        match value {
            crate::rib::ParamValue::Str(s) => UserValue::Str(s.first().cloned().unwrap_or_default()),
            other => UserValue::Num(other.as_floats().map(|v| v.into_owned()).unwrap_or_default()),
        }
    }
}

/// Sets each parameter of a `user` Option or Attribute in `table` (a later value of a name
/// replaces the earlier one, as RISpec's options do).
pub fn set_user_values(table: &mut Vec<(String, UserValue)>, params: &crate::rib::ParamList) {
    for p in &params.0 {
        let value = UserValue::of(&p.value);
        match table.iter_mut().find(|(name, _)| *name == p.name) {
            Some(slot) => slot.1 = value,
            None => table.push((p.name.clone(), value)),
        }
    }
}

impl Default for Attributes {
    fn default() -> Self {
        Attributes {
            color: [1.0; 3],
            opacity: [1.0; 3],
            texture_coords: [0.0, 0.0, 1.0, 0.0, 0.0, 1.0, 1.0, 1.0],
            shading_rate: 1.0,
            interpolation: Interpolation::Smooth,
            sides: 2,
            flip_normals: false,
            matte: false,
            surface: SurfaceShader::default(),
            surface_program: None,
            surface_layers: None,
            displacement: None,
            displacement_layers: None,
            atmosphere: None,
            object_to_camera: None,
            lights: Vec::new(),
            displacement_bound: 0.0,
            name: None,
            lod: None,
            solid: None,
            linear_join: LinearJoin::default(),
            cull: Cull::default(),
            user: Vec::new(),
        }
    }
}

impl Attributes {
    /// True when shading runs compiled shaders for this primitive.
    pub fn has_programs(&self) -> bool {
        self.surface_program.is_some() || self.surface_layers.is_some() || self.displacement.is_some() || self.displacement_layers.is_some() || self.atmosphere.is_some()
    }

    /// Every compiled shader instance of the primitive: its surface (or surface layers), its
    /// displacement (or layers) and its atmosphere.
    pub fn compiled_shaders(&self) -> impl Iterator<Item = &crate::shading::instance::ShaderRef> {
        let layers = [&self.surface_layers, &self.displacement_layers].into_iter().flatten().flat_map(|l| l.shaders());
        [&self.surface_program, &self.displacement, &self.atmosphere].into_iter().flatten().chain(layers)
    }

    /// The compiled surface shader instances (the one program, or every layer).
    pub fn surface_shaders(&self) -> impl Iterator<Item = &crate::shading::instance::ShaderRef> {
        self.surface_program.iter().chain(self.surface_layers.iter().flat_map(|l| l.shaders()))
    }

    /// True when the primitive is not fully opaque.
    pub fn is_transparent(&self) -> bool {
        self.opacity.iter().any(|&o| o < 1.0)
    }
}

/// RenderMan's `RI_INFINITY`: range bounds at or above it stand for infinity.
const RI_INFINITY: f32 = 1.0e38;

/// The samples at which a primitive in a level-of-detail transition is drawn: those whose
/// level-of-detail number (a per-sample value in [0, 1), the same whoever renders the pixel)
/// lies in `lo..hi`. A representation fading out takes `0..w` and the one fading in over the same
/// detail interval takes `w..1`, so two levels of a model dissolve into each other and every
/// sample sees exactly one of them.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct LodWindow {
    /// Lowest level-of-detail number drawn.
    pub lo: f32,
    /// Numbers from here up are not drawn.
    pub hi: f32,
}

impl LodWindow {
    /// Drawn at no sample.
    pub const HIDDEN: LodWindow = LodWindow { lo: 0.0, hi: 0.0 };

    /// True when no sample draws the primitive (it can be culled before dicing).
    pub fn is_hidden(&self) -> bool {
        self.lo.partial_cmp(&self.hi) != Some(std::cmp::Ordering::Less)
    }

    /// True when a sample with level-of-detail number `u` draws the primitive.
    #[inline]
    pub fn admits(&self, u: f32) -> bool {
        self.lo <= u && u < self.hi
    }

    /// RISpec's level-of-detail importance of `detail` (raster area in pixels of the `Detail`
    /// box, times `RelativeDetail`) for `DetailRange [minvisible lowertransition uppertransition
    /// maxvisible]`: 0 outside `[minvisible, maxvisible]`, rising linearly from minvisible to
    /// lowertransition, 1 up to uppertransition, falling linearly to maxvisible. `None` means
    /// importance 1 (drawn everywhere); a rising ramp takes the top of [0, 1), a falling one the
    /// bottom. The range must be non-decreasing (the scene builder checks it).
    pub fn for_detail(detail: f32, range: [f32; 4]) -> Option<LodWindow> {
        let [min_visible, lower, upper, max_visible] = range.map(|v| if v >= RI_INFINITY { f32::INFINITY } else { v });
        // Written so that a NaN detail is hidden.
        if !(detail >= min_visible && detail <= max_visible) {
            return Some(LodWindow::HIDDEN);
        }
        if detail < lower {
            let w = (detail - min_visible) / (lower - min_visible);
            return Some(if w > 0.0 { LodWindow { lo: 1.0 - w, hi: 1.0 } } else { LodWindow::HIDDEN });
        }
        if detail > upper {
            // detail is finite here (detail ≤ max_visible and detail > upper ≥ lower).
            let w = if max_visible.is_finite() { (max_visible - detail) / (max_visible - upper) } else { 1.0 };
            return (w < 1.0).then_some(if w > 0.0 { LodWindow { lo: 0.0, hi: w } } else { LodWindow::HIDDEN });
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn importance_follows_the_detail_range_ramps() {
        let r = [20.0, 30.0, 500.0, 600.0];
        assert_eq!(LodWindow::for_detail(10.0, r), Some(LodWindow::HIDDEN));
        assert_eq!(LodWindow::for_detail(700.0, r), Some(LodWindow::HIDDEN));
        assert_eq!(LodWindow::for_detail(f32::NAN, r), Some(LodWindow::HIDDEN));
        assert_eq!(LodWindow::for_detail(20.0, r), Some(LodWindow::HIDDEN));
        assert_eq!(LodWindow::for_detail(25.0, r), Some(LodWindow { lo: 0.5, hi: 1.0 }));
        assert_eq!(LodWindow::for_detail(30.0, r), None);
        assert_eq!(LodWindow::for_detail(100.0, r), None);
        assert_eq!(LodWindow::for_detail(500.0, r), None);
        assert_eq!(LodWindow::for_detail(525.0, r), Some(LodWindow { lo: 0.0, hi: 0.75 }));
        assert_eq!(LodWindow::for_detail(600.0, r), Some(LodWindow::HIDDEN));
    }

    #[test]
    fn ri_infinity_bounds_are_infinite_and_an_infinite_detail_is_the_finest_level() {
        let finest = [500.0, 600.0, 1e38, 1e38];
        assert_eq!(LodWindow::for_detail(f32::INFINITY, finest), None);
        assert_eq!(LodWindow::for_detail(1e30, finest), None);
        let coarsest = [0.0, 0.0, 20.0, 30.0];
        assert_eq!(LodWindow::for_detail(0.0, coarsest), None);
        assert_eq!(LodWindow::for_detail(f32::INFINITY, coarsest), Some(LodWindow::HIDDEN));
    }

    /// Neighbouring levels whose transitions share a detail interval split [0, 1) between them:
    /// each sample draws exactly one (up to a rounding gap of an ulp).
    #[test]
    fn adjacent_levels_partition_the_samples_across_a_transition() {
        let coarse = [0.0, 0.0, 20.0, 30.0];
        let fine = [20.0, 30.0, 1e38, 1e38];
        for k in 1..100 {
            let d = 20.0 + 10.0 * k as f32 / 100.0;
            let (Some(a), Some(b)) = (LodWindow::for_detail(d, coarse), LodWindow::for_detail(d, fine)) else { panic!("both levels are in transition at {d}") };
            assert_eq!(a.lo, 0.0);
            assert_eq!(b.hi, 1.0);
            assert!((a.hi - b.lo).abs() < 1e-6, "at {d}: {a:?} then {b:?}");
            let drawn = |u: f32| u8::from(a.admits(u)) + u8::from(b.admits(u));
            for u in [0.0, 0.1, 0.5, 0.9, 0.999] {
                if (u - a.hi).abs() > 1e-6 {
                    assert_eq!(drawn(u), 1, "at detail {d}, number {u}");
                }
            }
        }
    }
}
