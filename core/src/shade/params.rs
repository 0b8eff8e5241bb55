//! Reading shader parameters from a RIB parameter list with type checks, collecting warnings for
//! parameters that are wrongly typed or that the shader does not declare.

use crate::rib::{ParamList, ParamValue, Type};

/// Reads typed shader parameters out of a [`ParamList`], remembering which entries were used.
pub(super) struct ParamReader<'a> {
    shader: &'a str,
    params: &'a ParamList,
    /// One flag per entry of `params`: consumed (read, even if rejected) by a declared parameter.
    used: Vec<bool>,
    warnings: Vec<String>,
}

impl<'a> ParamReader<'a> {
    pub(super) fn new(shader: &'a str, params: &'a ParamList) -> Self {
        ParamReader { shader, params, used: vec![false; params.len()], warnings: Vec::new() }
    }

    /// Records a warning about this shader.
    pub(super) fn warn(&mut self, message: String) {
        self.warnings.push(message);
    }

    /// Marks every entry named `name` as used and returns the last one (RISpec: last one wins).
    fn take(&mut self, name: &str) -> Option<&'a crate::rib::Param> {
        let mut found = None;
        for (index, param) in self.params.0.iter().enumerate() {
            if param.name == name {
                self.used[index] = true;
                found = Some(param);
            }
        }
        found
    }

    /// Numeric values of `name` if its declaration (when known) is one of `types` and it holds at
    /// least `count` finite scalars; otherwise a warning and `None`.
    fn numbers(&mut self, name: &str, types: &[Type], count: usize, what: &str) -> Option<Vec<f32>> {
        let param = self.take(name)?;
        let type_ok = param.decl.is_none_or(|decl| types.contains(&decl.ty));
        let values = match &param.value {
            ParamValue::Float(values) => Some(values.clone()),
            ParamValue::Int(values) => Some(values.iter().map(|&v| v as f32).collect()),
            ParamValue::Str(_) => None,
        };
        match values {
            Some(values) if type_ok && values.len() >= count && values[..count].iter().all(|v| v.is_finite()) => Some(values),
            _ => {
                let shader = self.shader;
                self.warn(format!("{shader}: parameter \"{name}\" must be a {what}: ignored"));
                None
            }
        }
    }

    /// Overwrites `out` with the float parameter `name` when present and well typed.
    pub(super) fn float(&mut self, name: &str, out: &mut f32) {
        if let Some(values) = self.numbers(name, &[Type::Float, Type::Integer, Type::Bool], 1, "float") {
            *out = values[0];
        }
    }

    /// Overwrites `out` with the color parameter `name` when present and well typed.
    pub(super) fn color(&mut self, name: &str, out: &mut [f32; 3]) {
        if let Some(values) = self.numbers(name, &[Type::Color], 3, "color") {
            *out = [values[0], values[1], values[2]];
        }
    }

    /// Overwrites `out` with the point parameter `name` when present and well typed.
    pub(super) fn point(&mut self, name: &str, out: &mut [f32; 3]) {
        if let Some(values) = self.numbers(name, &[Type::Point, Type::Vector, Type::Normal], 3, "point") {
            *out = [values[0], values[1], values[2]];
        }
    }

    /// Overwrites `out` with the string parameter `name` when present and well typed.
    pub(super) fn string(&mut self, name: &str, out: &mut String) {
        let Some(param) = self.take(name) else { return };
        match &param.value {
            ParamValue::Str(values) if !values.is_empty() => values[0].clone_into(out),
            _ => {
                let shader = self.shader;
                self.warn(format!("{shader}: parameter \"{name}\" must be a string: ignored"));
            }
        }
    }

    /// The collected warnings (plus one for each parameter the shader does not declare), joined,
    /// or `None` when everything was fine.
    pub(super) fn finish(mut self) -> Option<String> {
        for (index, param) in self.params.0.iter().enumerate() {
            if !self.used[index] {
                self.warnings.push(format!("{}: unknown parameter \"{}\": ignored", self.shader, param.name));
            }
        }
        (!self.warnings.is_empty()).then(|| self.warnings.join("; "))
    }
}
