//! Layered shaders: `ShaderLayer "surface" "texmap" "layer1" …` stacks compiled shaders into
//! one, and `ConnectShaderLayers "surface" "layer1" "Cout" "layer2" "Cs"` feeds a value one layer
//! computed into a later layer's parameter or global (RenderMan's shader networks, as Aqsis 1.8
//! runs them).
//!
//! The layers run in the order they were given, on the same grid and the same globals: what one
//! layer leaves in `Ci`, `Oi`, `Cs`, `Os`, `N` (and, for displacement, `P`) is what the next one
//! starts from. After a layer ran, each connection leaving it copies the named output (a
//! parameter of that layer, else a global) into the named input of the target layer (a
//! parameter, set after the target's own defaults and instance values, else a global, set before
//! it runs). A float connected to a triple fills all three components.
//!
//! This module holds the description the scene builder makes and the farm ships;
//! [`super::run`] runs it.

use super::instance::ShaderRef;
use super::ir::{Global, Program};
use serde::{Deserialize, Serialize};

/// One layer: a compiled shader instance under the name the scene gave it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Layer {
    /// The layer's name (`ShaderLayer`'s third argument).
    pub name: String,
    /// The shader instance.
    pub shader: ShaderRef,
}

/// `ConnectShaderLayers`: layer `from`'s `output` goes to layer `to`'s `input` (indices into
/// [`LayeredShader::layers`]; `from < to`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Connection {
    /// The layer whose value is read, after it ran.
    pub from: u32,
    /// Its parameter or global.
    pub output: String,
    /// The layer that receives it, before it runs.
    pub to: u32,
    /// Its parameter or global.
    pub input: String,
}

/// A stack of layers and the connections between them.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LayeredShader {
    /// In running order.
    pub layers: Vec<Layer>,
    /// In the order given (a later connection into the same input wins).
    pub connections: Vec<Connection>,
}

/// Where a connection's value lives in a program.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Port {
    /// The program's parameter of that index.
    Param(usize),
    /// A global variable.
    Global(Global),
}

impl Port {
    /// `name` in `program`: its parameter, else a global of that name.
    pub fn find(program: &Program, name: &str) -> Option<Port> {
        if let Some(i) = program.params.iter().position(|p| p.name == name) {
            return Some(Port::Param(i));
        }
        Global::ALL.iter().copied().find(|g| g.name() == name).map(Port::Global)
    }

    /// Floats per point of the value at this port (0 for strings).
    pub fn width(self, program: &Program) -> usize {
        match self {
            Port::Param(i) => program.params.get(i).map_or(0, |p| if p.ty == super::ir::Ty::String { 0 } else { p.ty.width() * p.array.map_or(1, |a| a as usize) }),
            Port::Global(g) => g.ty().width(),
        }
    }
}

impl LayeredShader {
    /// The layer named `name` (the last of that name, as a name given twice refers to the newer).
    pub fn layer_index(&self, name: &str) -> Option<usize> {
        self.layers.iter().rposition(|l| l.name == name)
    }

    /// Adds a layer at the end.
    pub fn push(&mut self, name: &str, shader: ShaderRef) {
        self.layers.push(Layer { name: name.to_string(), shader });
    }

    /// Adds `ConnectShaderLayers from output to input`, checked against the layers' programs:
    /// both layers exist, `from` runs before `to`, both variables exist and their values fit.
    /// The error says which part is wrong.
    pub fn connect(&mut self, programs: &[std::sync::Arc<Program>], (from, output): (&str, &str), (to, input): (&str, &str)) -> Result<(), String> {
        let index = |name: &str| self.layer_index(name).ok_or_else(|| format!("there is no layer \"{name}\" (layers: {})", self.names()));
        let (a, b) = (index(from)?, index(to)?);
        if a >= b {
            return Err(format!("layer \"{from}\" runs after (or is) layer \"{to}\": a value can only flow to a later layer"));
        }
        let program = |i: usize| programs.get(self.layers[i].shader.program as usize).ok_or_else(|| format!("layer \"{}\" has no program", self.layers[i].name));
        let (pa, pb) = (program(a)?, program(b)?);
        let out = Port::find(pa, output).ok_or_else(|| format!("layer \"{from}\" (shader \"{}\") has no parameter or global \"{output}\"", pa.name))?;
        let inp = Port::find(pb, input).ok_or_else(|| format!("layer \"{to}\" (shader \"{}\") has no parameter or global \"{input}\"", pb.name))?;
        let (wa, wb) = (out.width(pa), inp.width(pb));
        if !(wa == wb || (wa == 1 && wb == 3)) {
            return Err(format!("\"{output}\" of layer \"{from}\" ({wa} values per point) does not fit \"{input}\" of layer \"{to}\" ({wb})"));
        }
        self.connections.push(Connection { from: a as u32, output: output.to_string(), to: b as u32, input: input.to_string() });
        Ok(())
    }

    /// The layers' names, for messages.
    fn names(&self) -> String {
        self.layers.iter().map(|l| format!("\"{}\"", l.name)).collect::<Vec<_>>().join(", ")
    }

    /// Every layer's shader instance.
    pub fn shaders(&self) -> impl Iterator<Item = &ShaderRef> {
        self.layers.iter().map(|l| &l.shader)
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use crate::shading::{compile, parser, preprocess};
    use std::sync::Arc;

    fn program(src: &str) -> Arc<Program> {
        let unit = parser::parse("t.sl", src, &preprocess::NoIncludes).unwrap();
        Arc::new(compile::compile(&unit, None).unwrap())
    }

    fn stack() -> (LayeredShader, Vec<Arc<Program>>) {
        let programs =
            vec![program("surface tex(output varying color Cout = 0; float f = 1;) { Cout = color(s, t, 0); }"), program("surface lit(color tint = 1;) { Ci = Cs * tint; }")];
        let shader = |i: u32| ShaderRef {
            program: i,
            name: programs[i as usize].name.clone(),
            overrides: Vec::new(),
            shader_to_camera: glam::Mat4::IDENTITY.to_cols_array(),
            category: String::new(),
        };
        let mut l = LayeredShader::default();
        l.push("a", shader(0));
        l.push("b", shader(1));
        (l, programs)
    }

    #[test]
    fn a_connection_to_a_parameter_or_a_global_of_a_later_layer_is_kept() {
        let (mut l, programs) = stack();
        l.connect(&programs, ("a", "Cout"), ("b", "Cs")).unwrap();
        l.connect(&programs, ("a", "f"), ("b", "tint")).unwrap();
        assert_eq!(l.connections.len(), 2);
        assert_eq!(l.connections[0], Connection { from: 0, output: "Cout".into(), to: 1, input: "Cs".into() });
    }

    #[test]
    fn connections_that_cannot_flow_say_why() {
        let (mut l, programs) = stack();
        let e = l.connect(&programs, ("b", "Ci"), ("a", "Cout")).unwrap_err();
        assert!(e.contains("later layer"), "{e}");
        let e = l.connect(&programs, ("a", "Cout"), ("c", "Cs")).unwrap_err();
        assert!(e.contains("no layer \"c\"") && e.contains("\"a\", \"b\""), "{e}");
        let e = l.connect(&programs, ("a", "nothing"), ("b", "Cs")).unwrap_err();
        assert!(e.contains("no parameter or global \"nothing\""), "{e}");
        let e = l.connect(&programs, ("a", "Cout"), ("b", "s")).unwrap_err();
        assert!(e.contains("does not fit"), "{e}");
        assert!(l.connections.is_empty());
    }
}
