//! The RenderMan Shading Language: shaders from `.sl` source, compiled once per frame setup and
//! run over whole grids.
//!
//! - [`preprocess`]: the C-style preprocessor pass (`#include`, `#define`, `#if…`).
//! - [`lexer`], [`parser`]: source to the syntax tree of [`ast`], with located errors.
//! - [`noise`], [`color`]: the fixed numeric library (noise that is the same on every machine,
//!   colour spaces, splines) the standard functions use.
//! - [`layers`]: layered shaders (`ShaderLayer`, `ConnectShaderLayers`); [`standard`]: the
//!   standard surfaces as source, for layers.
//! - [`reach`]: which standard functions a shader instance can reach given its parameters'
//!   values (a frame whose instances cannot bake renders as one that does not).
//! - `bake`: `bake3d()` and `texture3d()` over point clouds ([`crate::pointcloud`]).

pub mod ast;
mod bake;
pub mod builtins;
pub mod color;
pub mod compile;
pub mod exec;
pub mod instance;
pub mod ir;
pub mod layers;
pub mod lexer;
pub mod library;
pub mod noise;
pub mod parser;
pub mod preprocess;
pub mod reach;
pub mod run;
pub mod spline;
pub mod standard;
mod stdlib;

use serde::{Deserialize, Serialize};

/// A located error in shading-language source (preprocessing, syntax, types).
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error, Serialize, Deserialize)]
#[error("{file}:{line}:{col}: error: {message}")]
pub struct SlError {
    /// The file, as it was named.
    pub file: String,
    /// Line, from 1.
    pub line: u32,
    /// Column, from 1.
    pub col: u32,
    /// What is wrong.
    pub message: String,
}

#[cfg(test)]
mod tests;
