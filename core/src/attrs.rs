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
    /// The surface shader.
    pub surface: SurfaceShader,
    /// Indices into the frame's light table of the lights illuminating this primitive.
    pub lights: Vec<u32>,
    /// `Attribute "displacementbound" "sphere"` in camera-space units (0 when none).
    pub displacement_bound: f32,
    /// The object name (`Attribute "identifier" "name"`), for messages.
    pub name: Option<String>,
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
            lights: Vec::new(),
            displacement_bound: 0.0,
            name: None,
        }
    }
}

impl Attributes {
    /// True when the primitive is not fully opaque.
    pub fn is_transparent(&self) -> bool {
        self.opacity.iter().any(|&o| o < 1.0)
    }
}
