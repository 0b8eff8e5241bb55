//! `reyes shader`: compile shading-language files and describe their parameters (Aqsis's
//! `aqsltell`).
//!
//! - `reyes shader check FILE.sl...` compiles every shader of each file and prints
//!   `FILE: ok (surface NAME)` or the located `file:line:col: error: message`.
//! - `reyes shader info FILE.sl` prints the shader's type and name and each parameter with its
//!   detail, type, array length and default value. Defaults are what the shader's own
//!   parameter code computes on one shading point with every space the identity (so a
//!   `point "world" (1, 0, 0)` default shows as written) and every global zero.

use anyhow::Result;
use clap::{Args, Subcommand};
use reyes_core::shading::SlError;
use reyes_core::shading::ast::Unit;
use reyes_core::shading::exec::{Env, Machine, Topology};
use reyes_core::shading::ir::{ParamInfo, Program, Ty};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// Arguments of `reyes shader`.
#[derive(Args, Debug)]
pub struct ShaderArgs {
    #[command(subcommand)]
    pub command: ShaderCommand,
}

/// The `reyes shader` subcommands.
#[derive(Subcommand, Debug)]
pub enum ShaderCommand {
    /// Compile shading-language files and report `file:line:col: error: …` or `FILE: ok`.
    Check(CheckArgs),
    /// Print a shader's type, name and parameters with their defaults.
    Info(InfoArgs),
}

/// Arguments of `reyes shader check`.
#[derive(Args, Debug)]
pub struct CheckArgs {
    /// `.sl` files to compile.
    #[arg(required = true)]
    pub files: Vec<PathBuf>,
    /// A folder searched for `#include`d files (after the including file's own folder);
    /// may be repeated.
    #[arg(short = 'I', long = "include", value_name = "DIR")]
    pub include: Vec<PathBuf>,
    /// Output format.
    #[arg(long, value_parser = ["text", "json"], default_value = "text")]
    pub format: String,
}

/// Arguments of `reyes shader info`.
#[derive(Args, Debug)]
pub struct InfoArgs {
    /// The `.sl` file.
    pub file: PathBuf,
    /// A folder searched for `#include`d files; may be repeated.
    #[arg(short = 'I', long = "include", value_name = "DIR")]
    pub include: Vec<PathBuf>,
    /// Output format.
    #[arg(long, value_parser = ["text", "json"], default_value = "text")]
    pub format: String,
}

/// Runs `reyes shader`.
pub fn run(args: ShaderArgs) -> Result<ExitCode> {
    match args.command {
        ShaderCommand::Check(a) => check(a),
        ShaderCommand::Info(a) => info(a),
    }
}

/// Parses `path` and compiles each shader it defines (the only one, usually).
fn compile_file(path: &Path, include: &[PathBuf]) -> Result<Vec<Program>, SlError> {
    let unit: Unit = reyes_core::shading::parser::parse_file(path, include)?;
    if unit.shaders.len() <= 1 {
        return Ok(vec![reyes_core::shading::compile::compile(&unit, None)?]);
    }
    unit.shaders.iter().map(|s| reyes_core::shading::compile::compile(&unit, Some(&s.name))).collect()
}

/// One file's result in `check --format json`.
#[derive(Serialize)]
struct CheckEntry {
    file: String,
    ok: bool,
    /// `[{"kind": "surface", "name": "plastic"}]` when it compiled.
    shaders: Vec<ShaderId>,
    /// The located error when it did not.
    error: Option<SlError>,
}

#[derive(Serialize)]
struct ShaderId {
    kind: &'static str,
    name: String,
}

fn check(args: CheckArgs) -> Result<ExitCode> {
    let mut entries = Vec::new();
    for file in &args.files {
        let name = file.display().to_string();
        entries.push(match compile_file(file, &args.include) {
            Ok(programs) => CheckEntry { file: name, ok: true, shaders: programs.iter().map(|p| ShaderId { kind: p.kind.keyword(), name: p.name.clone() }).collect(), error: None },
            Err(e) => CheckEntry { file: name, ok: false, shaders: Vec::new(), error: Some(e) },
        });
    }
    let failed = entries.iter().filter(|e| !e.ok).count();
    if args.format == "json" {
        let value = serde_json::json!({ "files": entries, "errors": failed });
        outln!("{}", serde_json::to_string_pretty(&value)?);
    } else {
        for e in &entries {
            match &e.error {
                Some(err) => outln!("{err}"),
                None => {
                    let what: Vec<String> = e.shaders.iter().map(|s| format!("{} {}", s.kind, s.name)).collect();
                    outln!("{}: ok ({})", e.file, what.join(", "));
                }
            }
        }
    }
    Ok(if failed > 0 { ExitCode::from(1) } else { ExitCode::SUCCESS })
}

/// A parameter's default value, as `info` shows it.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(untagged)]
pub enum DefaultValue {
    /// Numbers: one per float of the parameter (3 per triple, 16 per matrix, times the array
    /// length).
    Floats(Vec<f32>),
    /// Strings: one per element.
    Strings(Vec<String>),
}

/// One parameter, as `info` shows it.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ParamDescription {
    /// Its name.
    pub name: String,
    /// `output` parameter.
    pub output: bool,
    /// `"uniform"` or `"varying"`.
    pub detail: &'static str,
    /// The RSL type name.
    #[serde(rename = "type")]
    pub ty: &'static str,
    /// Array length, if an array.
    pub array: Option<u32>,
    /// The default.
    pub default: DefaultValue,
}

/// A shader's interface, as `info` shows it.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ShaderDescription {
    /// The file.
    pub file: String,
    /// `surface`, `light`, …
    pub kind: &'static str,
    /// The shader's name.
    pub name: String,
    /// Parameters in declaration order.
    pub params: Vec<ParamDescription>,
}

/// Describes `program`, computing its parameters' defaults by running its parameter code on
/// one point.
pub fn describe(program: &Program) -> Result<ShaderDescription> {
    let mut m = Machine::default();
    m.prepare(program, 1);
    let mut warnings = Vec::new();
    let no_messages = |_: reyes_core::shading::builtins::Builtin, _: &str| None;
    let mut env = Env::detached(Topology { row: 1, rows: 1, block_rows: 0 }, &mut warnings, &no_messages);
    m.run_init(program, &mut env)?;
    for w in &warnings {
        tracing::warn!("{}: computing the defaults: {w}", program.file);
    }
    let params = program.params.iter().map(|p| ParamDescription {
        name: p.name.clone(),
        output: p.output,
        detail: if p.varying { "varying" } else { "uniform" },
        ty: p.ty.name(),
        array: p.array,
        default: default_of(&m, p),
    });
    Ok(ShaderDescription { file: program.file.clone(), kind: program.kind.keyword(), name: program.name.clone(), params: params.collect() })
}

/// The value parameter `p` holds after the parameter code ran (point 0 when it varies).
fn default_of(m: &Machine, p: &ParamInfo) -> DefaultValue {
    if p.ty == Ty::String {
        let strings = m.get_strings(p.reg).unwrap_or_default();
        return DefaultValue::Strings(strings.into_iter().map(str::to_string).collect());
    }
    let width = p.ty.width() * p.array.map_or(1, |n| n as usize);
    let floats = m.get(p.reg).map(|(data, _)| data.get(..width).unwrap_or(data).to_vec()).unwrap_or_default();
    DefaultValue::Floats(floats)
}

/// `1`, `(1, 0, 0)`, `[1 0 0 0 …]`, `"text"`: one element of a value.
fn format_element(ty: Ty, floats: &[f32]) -> String {
    match ty {
        Ty::Float => floats.first().map_or_else(String::new, |v| format!("{v}")),
        Ty::Matrix => format!("[{}]", floats.iter().map(|v| format!("{v}")).collect::<Vec<_>>().join(" ")),
        _ => format!("({})", floats.iter().map(|v| format!("{v}")).collect::<Vec<_>>().join(", ")),
    }
}

/// The default as RSL-like text: one element, or `{a, b, …}` for an array.
fn format_default(p: &ParamDescription, ty: Ty) -> String {
    let elements: Vec<String> = match &p.default {
        DefaultValue::Strings(s) => s.iter().map(|s| format!("{s:?}")).collect(),
        DefaultValue::Floats(f) => f.chunks(ty.width().max(1)).map(|c| format_element(ty, c)).collect(),
    };
    match p.array {
        Some(_) => format!("{{{}}}", elements.join(", ")),
        None => elements.into_iter().next().unwrap_or_default(),
    }
}

/// The text `info` prints: `surface "name"` then one line per parameter.
pub fn info_text(program: &Program, d: &ShaderDescription) -> String {
    let mut s = format!("{} \"{}\" ({})\n", d.kind, d.name, d.file);
    if d.params.is_empty() {
        s.push_str("  no parameters\n");
    }
    for (p, info) in d.params.iter().zip(&program.params) {
        let array = p.array.map_or_else(String::new, |n| format!("[{n}]"));
        let output = if p.output { "output " } else { "" };
        s.push_str(&format!("  {output}{} {} {}{array} = {}\n", p.detail, p.ty, p.name, format_default(p, info.ty)));
    }
    s
}

fn info(args: InfoArgs) -> Result<ExitCode> {
    let programs = match compile_file(&args.file, &args.include) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("{e}");
            return Ok(ExitCode::from(1));
        }
    };
    let mut descriptions = Vec::new();
    for p in &programs {
        descriptions.push(describe(p)?);
    }
    if args.format == "json" {
        // One shader (the usual case) is one object; several are an array.
        let value = match descriptions.as_slice() {
            [one] => serde_json::to_value(one)?,
            many => serde_json::to_value(many)?,
        };
        outln!("{}", serde_json::to_string_pretty(&value)?);
    } else {
        for (p, d) in programs.iter().zip(&descriptions) {
            out!("{}", info_text(p, d));
        }
    }
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn program(src: &str) -> Program {
        let unit = reyes_core::shading::parser::parse("t.sl", src, &reyes_core::shading::preprocess::NoIncludes).expect("parses");
        reyes_core::shading::compile::compile(&unit, None).expect("compiles")
    }

    #[test]
    fn info_evaluates_defaults_of_every_type() {
        let p = program(
            "surface s(float Kd = 0.25 * 2; varying color c = color(1, 2, 3); string tex = \"a.tx\"; \
             uniform float arr[2] = {3, 4}; matrix m = 1; output varying point q = point(1, 0, 0) * 2;) { Ci = Kd * c; }",
        );
        let d = describe(&p).expect("init runs");
        let text = info_text(&p, &d);
        assert!(text.starts_with("surface \"s\" (t.sl)\n"), "{text}");
        for line in [
            "  uniform float Kd = 0.5\n",
            "  varying color c = (1, 2, 3)\n",
            "  uniform string tex = \"a.tx\"\n",
            "  uniform float arr[2] = {3, 4}\n",
            "  uniform matrix m = [1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1]\n",
            "  output varying point q = (2, 0, 0)\n",
        ] {
            assert!(text.contains(line), "missing {line:?} in\n{text}");
        }
        assert_eq!(d.params[1].default, DefaultValue::Floats(vec![1.0, 2.0, 3.0]));
        assert_eq!(d.params[2].default, DefaultValue::Strings(vec!["a.tx".into()]));
    }
}
