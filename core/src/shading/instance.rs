//! Shader instances: a compiled program bound to the parameter values a RIB request gave it
//! (`Surface "dented" "Km" 0.3`), with the shader space it was declared in.
//!
//! Values are checked against the shader's own parameter declarations (a name the RIB never
//! `Declare`d takes the shader's type, as PRMan does); points, vectors and normals given in the
//! RIB are in shader space and are moved to camera space here, once.

use super::ir::{Const, Program, Ty};
use crate::rib::{ParamList, ParamValue};
use glam::{Mat4, Vec3};
use serde::{Deserialize, Serialize};

/// A compiled shader with its instance parameters.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ShaderRef {
    /// Index into the frame's program table.
    pub program: u32,
    /// The shader's name (for messages).
    pub name: String,
    /// Parameters the RIB set: (index into the program's parameters, value).
    pub overrides: Vec<(u32, Const)>,
    /// Shader space to camera space (the transform when the shader was declared).
    pub shader_to_camera: [f32; 16],
    /// `__category` for lights.
    pub category: String,
}

impl ShaderRef {
    /// The shader-space matrix.
    pub fn shader_space(&self) -> Mat4 {
        Mat4::from_cols_array(&self.shader_to_camera)
    }
}

/// Binds `params` to `program` (at index `index` of the frame's table). Returns the instance and
/// a warning for each parameter that the shader does not declare or whose values do not fit.
pub fn bind(program: &Program, index: u32, params: &ParamList, shader_to_camera: Mat4) -> (ShaderRef, Vec<String>) {
    let mut warnings = Vec::new();
    let mut overrides: Vec<(u32, Const)> = Vec::new();
    let mut category = String::new();
    for p in &params.0 {
        if p.name == "__category"
            && let ParamValue::Str(s) = &p.value
        {
            category = s.first().cloned().unwrap_or_default();
        }
        let Some(pi) = program.params.iter().position(|x| x.name == p.name) else {
            if p.name != "__category" {
                warnings.push(format!("{}: unknown parameter \"{}\": ignored", program.name, p.name));
            }
            continue;
        };
        let info = &program.params[pi];
        let count = info.array.map_or(1, |n| n as usize);
        let value = match (&p.value, info.ty) {
            (ParamValue::Str(s), Ty::String) if s.len() >= count => Some(Const::Strs(s[..count].to_vec())),
            (ParamValue::Str(_), _) | (_, Ty::String) => None,
            (ParamValue::Float(v), ty) => numbers(v, ty, count, &shader_to_camera),
            (ParamValue::Int(v), ty) => numbers(&v.iter().map(|&x| x as f32).collect::<Vec<_>>(), ty, count, &shader_to_camera),
        };
        match value {
            Some(c) => {
                overrides.retain(|(i, _)| *i != pi as u32);
                overrides.push((pi as u32, c));
            }
            None => {
                warnings.push(format!("{}: parameter \"{}\" must be {}{}: ignored", program.name, p.name, info.ty.name(), info.array.map_or(String::new(), |n| format!("[{n}]"))))
            }
        }
    }
    let r = ShaderRef { program: index, name: program.name.clone(), overrides, shader_to_camera: shader_to_camera.to_cols_array(), category };
    (r, warnings)
}

/// `count` values of type `ty` from RIB floats, points moved from shader to camera space;
/// `None` when there are too few or a value is not finite.
fn numbers(v: &[f32], ty: Ty, count: usize, to_camera: &Mat4) -> Option<Const> {
    let w = ty.width();
    let need = w * count;
    // A single float for a colour or point is accepted as all three components (RIB writers
    // emit `"specularcolor" [1]` for grey).
    let mut values: Vec<f32> = if v.len() == 1 && w == 3 && count == 1 { vec![v[0]; 3] } else { v.get(..need)?.to_vec() };
    if values.iter().any(|x| !x.is_finite()) {
        return None;
    }
    let normal = to_camera.inverse().transpose();
    for c in values.chunks_mut(3).take(if w == 3 { count } else { 0 }) {
        let p = Vec3::new(c[0], c[1], c[2]);
        let q = match ty {
            Ty::Point => crate::math::map_point(to_camera, p),
            Ty::Vector => to_camera.transform_vector3(p),
            Ty::Normal => normal.transform_vector3(p),
            _ => p,
        };
        c.copy_from_slice(&q.to_array());
    }
    Some(Const::Floats(values))
}
