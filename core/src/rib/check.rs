//! The scene checker behind `reyes check`: parses files, collects every diagnostic, flags
//! requests the renderer does not implement and summarises the scene.
//!
//! Shaders are resolved as the scene builder resolves them ([`ShaderLibrary`]: the
//! `Option "searchpath" "shader"` in force at the request, then the scene's folder, then the
//! built-ins): a `.sl` file found is compiled, and its errors are reported located in the
//! shader's file, naming the request that used it; a name that is neither found nor built in
//! is a warning listing the built-ins.

use super::parser::parse_file;
use super::support::{NULL_SHADER, Support, renderer_support};
use super::{Diagnostic, ParseOptions, Request, RiTarget, Severity, SourceLoc, TargetAbort};
use crate::shading::ast::ShaderKind;
use crate::shading::library::{Found, ShaderLibrary};
use serde::Serialize;
use std::collections::{BTreeMap, BTreeSet, HashSet};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

impl CheckSummary {
    /// Frames the scenes make: FrameBegin blocks, or world blocks where there are more (a world
    /// outside any FrameBegin is a frame of its own).
    pub fn frames_made(&self) -> u64 {
        self.frames.max(self.worlds)
    }
}

/// What the checked scenes contain.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct CheckSummary {
    /// Files checked (main files).
    pub files: usize,
    /// Requests read, over all files.
    pub requests: u64,
    /// Bytes read.
    pub bytes: u64,
    /// FrameBegin blocks.
    pub frames: u64,
    /// WorldBegin blocks (images rendered).
    pub worlds: u64,
    /// Geometry requests by request name.
    pub primitives: BTreeMap<String, u64>,
    /// LightSource and AreaLightSource requests.
    pub lights: u64,
    /// Shader names used, as `"kind name"` (e.g. `"surface plastic"`).
    pub shaders: BTreeSet<String>,
    /// Archives read: ReadArchive name → times read.
    pub archives: BTreeMap<String, u64>,
    /// Requests the renderer does not implement: `"Name: reason"` → count.
    pub unsupported: BTreeMap<String, u64>,
}

/// The result of checking some files.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct CheckReport {
    /// Every diagnostic, in order.
    pub diagnostics: Vec<Diagnostic>,
    /// The scene summary.
    pub summary: CheckSummary,
}

impl CheckReport {
    /// True when any diagnostic is an error.
    pub fn has_errors(&self) -> bool {
        self.diagnostics.iter().any(|d| d.severity == Severity::Error)
    }

    /// Count of diagnostics of a severity.
    pub fn count(&self, severity: Severity) -> usize {
        self.diagnostics.iter().filter(|d| d.severity == severity).count()
    }

    /// `file:line:col: error: message` lines, then the summary.
    pub fn to_text(&self) -> String {
        let mut s = String::new();
        for d in &self.diagnostics {
            let _ = writeln!(s, "{d}");
        }
        let m = &self.summary;
        let _ = writeln!(
            s,
            "checked {} file(s): {} requests, {} bytes; {} error(s), {} warning(s)",
            m.files,
            m.requests,
            m.bytes,
            self.count(Severity::Error),
            self.count(Severity::Warning)
        );
        // A world outside any FrameBegin is a frame too: report what renders.
        let _ = writeln!(s, "frames: {}  worlds: {}  lights: {}", m.frames_made(), m.worlds, m.lights);
        let prims: Vec<String> = m.primitives.iter().map(|(k, v)| format!("{k} {v}")).collect();
        let _ = writeln!(s, "primitives: {}", if prims.is_empty() { "none".into() } else { prims.join(", ") });
        let shaders: Vec<&str> = m.shaders.iter().map(String::as_str).collect();
        let _ = writeln!(s, "shaders: {}", if shaders.is_empty() { "none".into() } else { shaders.join(", ") });
        let archives: Vec<String> = m.archives.iter().map(|(k, v)| if *v == 1 { k.clone() } else { format!("{k} ×{v}") }).collect();
        let _ = writeln!(s, "archives read: {}", if archives.is_empty() { "none".into() } else { archives.join(", ") });
        if m.unsupported.is_empty() {
            let _ = writeln!(s, "unsupported: none");
        } else {
            let _ = writeln!(s, "unsupported:");
            for (k, v) in &m.unsupported {
                let _ = writeln!(s, "  {k} ×{v}");
            }
        }
        s
    }

    /// The same as JSON: `{"diagnostics": [...], "summary": {...}, "errors": n, "warnings": n}`.
    pub fn to_json(&self) -> serde_json::Value {
        let mut v = serde_json::to_value(self).unwrap_or(serde_json::Value::Null);
        if let serde_json::Value::Object(map) = &mut v {
            // Frames as the text gives them: a world outside any FrameBegin is a frame too.
            if let Some(serde_json::Value::Object(summary)) = map.get_mut("summary") {
                summary.insert("frames".into(), self.summary.frames_made().into());
            }
            map.insert("errors".into(), self.count(Severity::Error).into());
            map.insert("warnings".into(), self.count(Severity::Warning).into());
        }
        v
    }
}

/// The code of a shader that does not compile (located in the shader's file).
pub const SHADER_COMPILE_CODE: &str = "shader-compile";
/// The code of a shader name that is neither a `.sl` file found nor a built-in.
pub const SHADER_NOT_FOUND_CODE: &str = "shader-not-found";

/// The checker's target: tallies requests and keeps diagnostics.
struct Checker<'r> {
    report: &'r mut CheckReport,
    /// (request name, reason) already warned about in this file.
    warned: HashSet<(String, &'static str)>,
    /// The scene's shaders, resolved as the scene builder resolves them.
    shaders: ShaderLibrary,
    /// Shader names (with the kind asked for) already reported in this file.
    reported_shaders: HashSet<(String, ShaderKind)>,
}

/// The shader a request names, with the kind of program it needs; `None` for other requests
/// and for the ones the renderer never runs compiled (imagers, interior and exterior volumes).
fn shader_of(req: &Request) -> Option<(&str, ShaderKind)> {
    let (name, kind) = match req {
        Request::Surface { name, .. } => (name, ShaderKind::Surface),
        Request::Displacement { name, .. } => (name, ShaderKind::Displacement),
        Request::Atmosphere { name, .. } => (name, ShaderKind::Volume),
        Request::LightSource { name, .. } | Request::AreaLightSource { name, .. } => (name, ShaderKind::Light),
        Request::Imager { name, .. } => (name, ShaderKind::Imager),
        Request::ShaderLayer { kind, name, .. } if kind.eq_ignore_ascii_case("surface") => (name, ShaderKind::Surface),
        Request::ShaderLayer { kind, name, .. } if kind.eq_ignore_ascii_case("displacement") => (name, ShaderKind::Displacement),
        _ => return None,
    };
    // "null" (or nothing) turns a displacement, atmosphere or imager off.
    let off = matches!(kind, ShaderKind::Displacement | ShaderKind::Volume | ShaderKind::Imager) && (name.is_empty() || name == NULL_SHADER);
    (!off).then_some((name.as_str(), kind))
}

/// The built-in shaders of a kind (those that run without a `.sl` file).
fn builtins_of(kind: ShaderKind) -> &'static [&'static str] {
    match kind {
        ShaderKind::Surface => super::support::SURFACES,
        ShaderKind::Light => super::support::LIGHTS,
        ShaderKind::Imager => &["background"],
        _ => &[],
    }
}

impl Checker<'_> {
    /// Follows the options that change how shader names resolve.
    fn shader_option(&mut self, name: &str, params: &super::ParamList) {
        match name {
            "searchpath" => {
                if let Some(v) = params.string("shader") {
                    self.shaders.set_searchpath(v);
                }
            }
            "reyes" => {
                if let Some(v) = params.float("builtinshaders") {
                    self.shaders.prefer_builtins = v != 0.0;
                }
            }
            _ => {}
        }
    }

    /// Resolves the shader `req` names, compiling its file; reports a compile error (at the
    /// shader's source), a program of the wrong kind or a name found nowhere, once per name.
    /// Returns whether the name is a compiled program (its parameters are then the program's,
    /// not a built-in's).
    fn resolve_shader(&mut self, req: &Request, name: &str, kind: ShaderKind, loc: &SourceLoc) -> bool {
        let found = self.shaders.find(name);
        let first = self.reported_shaders.insert((name.to_string(), kind));
        match found {
            Found::Builtin(_) => false,
            Found::Program(index) => {
                let actual = self.shaders.kind(index);
                if first && let Some(actual) = actual.filter(|&a| a != kind) {
                    self.report.diagnostics.push(Diagnostic {
                        severity: Severity::Error,
                        loc: loc.clone(),
                        message: format!("shader \"{name}\" is a {} shader, not {}; ignored", actual.keyword(), kind.keyword()),
                        code: "shader-kind",
                    });
                }
                true
            }
            Found::Failed(e) => {
                if first {
                    self.report.diagnostics.push(Diagnostic {
                        severity: Severity::Error,
                        // As the scene names files (no "./" for a scene in the working folder).
                        loc: SourceLoc::new(e.file.strip_prefix("./").unwrap_or(&e.file), e.line, e.col),
                        message: format!("{} (shader \"{name}\", used by {} at {loc})", e.message, req.name()),
                        code: SHADER_COMPILE_CODE,
                    });
                }
                true
            }
            Found::NotFound => {
                let builtins = builtins_of(kind);
                if builtins.contains(&name) || name == NULL_SHADER {
                    return false;
                }
                let consequence = match kind {
                    ShaderKind::Surface => "falls back to defaultsurface",
                    ShaderKind::Light => "the light is skipped",
                    _ => "ignored",
                };
                *self.report.summary.unsupported.entry(format!("{} \"{name}\": shader not found", req.name())).or_default() += 1;
                if first {
                    let list = if builtins.is_empty() { "none".to_string() } else { builtins.join(", ") };
                    self.report.diagnostics.push(Diagnostic {
                        severity: Severity::Warning,
                        loc: loc.clone(),
                        message: format!("shader \"{name}\" not found (built-ins: {list}): {} {consequence}", req.name()),
                        code: SHADER_NOT_FOUND_CODE,
                    });
                }
                false
            }
        }
    }
}

impl RiTarget for Checker<'_> {
    fn request(&mut self, req: Request, loc: &SourceLoc) -> Result<(), TargetAbort> {
        let m = &mut self.report.summary;
        match &req {
            Request::FrameBegin(_) => m.frames += 1,
            Request::WorldBegin => m.worlds += 1,
            Request::LightSource { name, .. } | Request::AreaLightSource { name, .. } => {
                m.lights += 1;
                m.shaders.insert(format!("light {name}"));
            }
            Request::Surface { name, .. } => {
                m.shaders.insert(format!("surface {name}"));
            }
            Request::Displacement { name, .. } => {
                m.shaders.insert(format!("displacement {name}"));
            }
            Request::Atmosphere { name, .. } | Request::Interior { name, .. } | Request::Exterior { name, .. } => {
                m.shaders.insert(format!("volume {name}"));
            }
            Request::Imager { name, .. } => {
                m.shaders.insert(format!("imager {name}"));
            }
            Request::ShaderLayer { kind, name, .. } => {
                m.shaders.insert(format!("{} {name}", kind.to_ascii_lowercase()));
            }
            Request::ReadArchive { name, .. } => *m.archives.entry(name.clone()).or_default() += 1,
            _ => {}
        }
        if req.is_geometry() {
            *m.primitives.entry(req.name().to_string()).or_default() += 1;
        }
        if let Request::Option { name, params } = &req {
            self.shader_option(name, params);
        }
        let shader = shader_of(&req);
        let compiled = shader.is_some_and(|(name, kind)| self.resolve_shader(&req, name, kind, loc));
        // A compiled shader's parameters are checked by the scene builder against its own
        // declarations.
        if !compiled && let Some(warning) = shader_param_warning(&req) {
            self.report.diagnostics.push(Diagnostic { severity: Severity::Warning, loc: loc.clone(), message: warning, code: "shader-param" });
        }
        // Shader names were resolved above; what remains unsupported is the request itself.
        let support = match &req {
            Request::AreaLightSource { .. } => renderer_support(&req),
            // Resolved above, or "null" (turned off).
            Request::Displacement { .. } | Request::Atmosphere { .. } | Request::Imager { .. } => Support::Supported,
            // A built-in surface may still ignore a parameter (paintedplastic's texturename).
            Request::Surface { name, .. } if !compiled && crate::shade::SurfaceKind::from_name(name).is_some() => renderer_support(&req),
            _ if shader.is_some() => Support::Supported,
            _ => renderer_support(&req),
        };
        if let Support::Unsupported(reason) = support {
            let label = match &req {
                Request::Surface { name, .. } | Request::LightSource { name, .. } => format!("{} \"{name}\"", req.name()),
                _ => req.name().to_string(),
            };
            *self.report.summary.unsupported.entry(format!("{label}: {reason}")).or_default() += 1;
            // The parser has already warned of an unknown request, at the same place.
            if !matches!(req, Request::Unknown { .. }) && self.warned.insert((label.clone(), reason)) {
                self.report.diagnostics.push(Diagnostic { severity: Severity::Warning, loc: loc.clone(), message: format!("{label}: {reason}"), code: "unsupported" });
            }
        }
        Ok(())
    }

    fn diagnostic(&mut self, diag: Diagnostic) {
        self.report.diagnostics.push(diag);
    }
}

/// The parameters a built-in surface or light shader ignores (undeclared by it, or mistyped), as
/// the scene builder reports them when rendering; `None` for other requests and unknown shaders
/// (those are `unsupported`).
fn shader_param_warning(req: &Request) -> Option<String> {
    match req {
        Request::Surface { name, params } if crate::shade::SurfaceKind::from_name(name).is_some() => crate::shade::SurfaceShader::from_request(name, params).1,
        Request::LightSource { name, params, .. } | Request::AreaLightSource { name, params, .. } => {
            crate::shade::Light::from_request(name, params, &glam::Mat4::IDENTITY).ok().and_then(|(_, warning)| warning)
        }
        _ => None,
    }
}

/// Checks each file with the options `opts_for(file)` gives.
pub fn check_files(paths: &[PathBuf], opts_for: impl Fn(&Path) -> ParseOptions) -> CheckReport {
    let mut report = CheckReport::default();
    for path in paths {
        report.summary.files += 1;
        let opts = opts_for(path);
        let shaders = ShaderLibrary::new(&opts.root);
        let mut checker = Checker { report: &mut report, warned: HashSet::new(), shaders, reported_shaders: HashSet::new() };
        match parse_file(path, &opts, &mut checker) {
            Ok(stats) => {
                report.summary.requests += stats.requests;
                report.summary.bytes += stats.bytes;
            }
            Err(e) => {
                let loc = match &e {
                    super::ParseError::Limit { loc, .. } => loc.clone(),
                    super::ParseError::Aborted(a) => a.loc.clone(),
                    super::ParseError::ErrorHandlerAbort(l) => l.clone(),
                    _ => SourceLoc::new(path.to_string_lossy().as_ref(), 1, 1),
                };
                // Limit errors were already reported as located diagnostics.
                if !matches!(e, super::ParseError::Limit { .. }) {
                    report.diagnostics.push(Diagnostic { severity: Severity::Error, loc, message: e.to_string(), code: "fatal" });
                }
            }
        }
    }
    report
}
