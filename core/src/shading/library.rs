//! Finding and compiling the shaders a scene names, once per scene load.
//!
//! - A name is looked up as `NAME.sl` (or `NAME` when it ends in `.sl`) in each folder of
//!   `Option "searchpath" "shader"` (colon- or semicolon-separated; `&` stands for the path as
//!   it was, `@` for the default, which is the scene's folder), relative folders being taken
//!   from the scene's folder; then beside the scene; then in a `shaders` folder beside the
//!   scene or in any folder above it (the usual project layout, and what a default shader
//!   path points at in other renderers' set-ups); then the extra folders given on the command
//!   line; then the built-in shaders.
//! - A file whose text, without comments and whitespace, is one of the standard shaders as
//!   Aqsis ships them runs as the equivalent built-in shader (Rust, faster; the equivalence is
//!   tested), unless `Option "reyes" "builtinshaders" 0` asks for the compiled form.
//! - Each file is compiled once; its errors are kept and reported once per name.

use super::SlError;
use super::ast::ShaderKind;
use super::ir::Program;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// How many folders up from the scene a `shaders` folder is looked for.
const PROJECT_LEVELS: usize = 8;

/// What a shader name resolved to.
#[derive(Clone, Debug, PartialEq)]
pub enum Found {
    /// A compiled program: its index in [`ShaderLibrary::programs`].
    Program(u32),
    /// A file that is a standard shader: use the built-in of this name.
    Builtin(String),
    /// No file: the built-in of that name, if there is one.
    NotFound,
    /// A file that does not compile (the error, located).
    Failed(SlError),
}

/// The shaders of one scene.
#[derive(Debug, Default)]
pub struct ShaderLibrary {
    root: PathBuf,
    searchpath: Vec<PathBuf>,
    programs: Vec<Arc<Program>>,
    found: HashMap<String, Found>,
    /// Folders searched last (before the built-ins), e.g. `--shader-path`.
    pub extra_dirs: Vec<PathBuf>,
    /// Use built-in forms of standard shaders (default true).
    pub prefer_builtins: bool,
    /// Read shader files (and their includes) only under this folder: a farm job's folder, so
    /// a job cannot make the master read other files.
    pub confine: Option<PathBuf>,
}

/// An include resolver that refuses files outside a folder.
struct Confined<'a> {
    inner: super::preprocess::DirResolver,
    root: &'a Path,
}

impl super::preprocess::IncludeResolver for Confined<'_> {
    fn resolve(&self, name: &str, includer: &str) -> Result<Option<(String, String)>, String> {
        let found = self.inner.resolve(name, includer)?;
        match found {
            Some((path, _)) if !within(Path::new(&path), self.root) => Err(format!("\"{name}\" lies outside the job's folder: not read")),
            other => Ok(other),
        }
    }
}

/// True when `path` (resolved through links) lies under `root`.
fn within(path: &Path, root: &Path) -> bool {
    match (std::fs::canonicalize(path), std::fs::canonicalize(root)) {
        (Ok(p), Ok(r)) => p.starts_with(r),
        _ => false,
    }
}

/// FNV-1a 64 of the shader text with comments and whitespace removed: how a file is recognised
/// as a standard shader whatever its layout.
pub fn text_hash(source: &str) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let bytes = source.as_bytes();
    let mut i = 0;
    let mut in_string = false;
    while i < bytes.len() {
        let b = bytes[i];
        if in_string {
            if b == b'\\' && i + 1 < bytes.len() {
                for &x in &bytes[i..i + 2] {
                    h = (h ^ u64::from(x)).wrapping_mul(0x0100_0000_01b3);
                }
                i += 2;
                continue;
            }
            if b == b'"' {
                in_string = false;
            }
        } else if b == b'/' && bytes.get(i + 1) == Some(&b'*') {
            i += 2;
            while i + 1 < bytes.len() && !(bytes[i] == b'*' && bytes[i + 1] == b'/') {
                i += 1;
            }
            i += 2;
            continue;
        } else if b == b'/' && bytes.get(i + 1) == Some(&b'/') {
            while i < bytes.len() && bytes[i] != b'\n' {
                i += 1;
            }
            continue;
        } else if b.is_ascii_whitespace() {
            i += 1;
            continue;
        } else if b == b'"' {
            in_string = true;
        }
        h = (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3);
        i += 1;
    }
    h
}

/// The standard shaders whose built-in forms are equivalent to these texts (by
/// [`text_hash`]): the versions Aqsis 1.8 ships and its regression suite uses.
const STANDARD_TEXTS: &[(u64, &str)] = &[
    (0xf16c_2a23_9f8d_362e, "ambientlight"),
    (0x6b32_e5e0_3dae_9581, "constant"),
    (0x02ad_7e9e_f940_6eb9, "distantlight"),
    (0xf9b2_b69a_81e9_09b4, "matte"),
    (0x83f6_1656_91c9_c30c, "metal"),
    (0x7fec_5b59_aa16_a895, "paintedplastic"),
    (0x3f24_50b9_495b_7f20, "plastic"),
    (0xd69c_33a5_10b8_c517, "pointlight"),
    (0x134d_0bd3_e31a_3aaa, "shadowdistant"),
    (0xa53b_f647_9cbc_1521, "shadowspot"),
    (0x1ba3_c1d6_3a6a_d4d7, "shinymetal"),
    (0xa240_378a_3b92_51b1, "spotlight"),
];

/// The built-in shader a file's text is, if it is a standard one.
pub fn standard_shader(source: &str) -> Option<&'static str> {
    let h = text_hash(source);
    STANDARD_TEXTS.iter().find(|(x, _)| *x == h).map(|&(_, n)| n)
}

impl ShaderLibrary {
    /// A library for a scene whose folder is `root`.
    pub fn new(root: &Path) -> ShaderLibrary {
        ShaderLibrary {
            root: root.to_path_buf(),
            searchpath: Vec::new(),
            programs: Vec::new(),
            found: HashMap::new(),
            extra_dirs: Vec::new(),
            prefer_builtins: true,
            confine: None,
        }
    }

    /// `Option "searchpath" "shader" value`.
    pub fn set_searchpath(&mut self, value: &str) {
        let previous = std::mem::take(&mut self.searchpath);
        let mut out = Vec::new();
        for part in value.split([':', ';']).filter(|p| !p.is_empty()) {
            match part {
                "&" => out.extend(previous.iter().cloned()),
                "@" => out.push(self.root.clone()),
                p => {
                    let path = Path::new(p);
                    out.push(if path.is_absolute() { path.to_path_buf() } else { self.root.join(path) });
                }
            }
        }
        self.searchpath = out;
        // Names may resolve differently now.
        self.found.clear();
    }

    /// Every compiled program so far (a frame ships this table).
    pub fn programs(&self) -> &[Arc<Program>] {
        &self.programs
    }

    /// `shaders` folders beside the scene and above it, nearest first.
    fn project_dirs(&self) -> Vec<PathBuf> {
        let root = if self.root.as_os_str().is_empty() { Path::new(".") } else { &self.root };
        let start = std::fs::canonicalize(root).unwrap_or_else(|_| root.to_path_buf());
        start.ancestors().take(PROJECT_LEVELS).map(|d| d.join("shaders")).filter(|d| d.is_dir()).collect()
    }

    /// The file for `name`, if any.
    fn locate(&self, name: &str) -> Option<PathBuf> {
        let file = if name.ends_with(".sl") { name.to_string() } else { format!("{name}.sl") };
        let direct = Path::new(&file);
        let allowed = |p: &PathBuf| p.is_file() && self.confine.as_deref().is_none_or(|root| within(p, root));
        if direct.is_absolute() {
            return Some(direct.to_path_buf()).filter(allowed);
        }
        self.searchpath.iter().chain(std::iter::once(&self.root)).chain(&self.project_dirs()).chain(&self.extra_dirs).map(|d| d.join(&file)).find(allowed)
    }

    /// Resolves `name`, compiling its file the first time.
    pub fn find(&mut self, name: &str) -> Found {
        if let Some(f) = self.found.get(name) {
            return f.clone();
        }
        let found = match self.locate(name) {
            None => Found::NotFound,
            Some(path) => self.load(&path, name),
        };
        self.found.insert(name.to_string(), found.clone());
        found
    }

    fn load(&mut self, path: &Path, name: &str) -> Found {
        let source = match std::fs::read(path) {
            Ok(bytes) => String::from_utf8_lossy(&bytes).into_owned(),
            Err(e) => return Found::Failed(SlError { file: path.display().to_string(), line: 1, col: 1, message: format!("cannot read: {e}") }),
        };
        if self.prefer_builtins
            && let Some(builtin) = standard_shader(&source)
        {
            return Found::Builtin(builtin.to_string());
        }
        // Includes: beside the shader first (the parser's rule), then the same folders.
        let dirs: Vec<PathBuf> = self.searchpath.iter().chain(&self.project_dirs()).chain(&self.extra_dirs).cloned().collect();
        let parsed = match &self.confine {
            None => super::parser::parse_file(path, &dirs),
            Some(root) => {
                let resolver = Confined { inner: super::preprocess::DirResolver { dirs }, root };
                super::parser::parse(&path.display().to_string(), &source, &resolver)
            }
        };
        let unit = match parsed {
            Ok(u) => u,
            Err(e) => return Found::Failed(e),
        };
        let stem = Path::new(name).file_stem().and_then(|s| s.to_str()).unwrap_or(name);
        let wanted = unit.shaders.iter().any(|s| s.name == stem).then_some(stem);
        match super::compile::compile(&unit, wanted) {
            Ok(p) => {
                self.programs.push(Arc::new(p));
                Found::Program((self.programs.len() - 1) as u32)
            }
            Err(e) => Found::Failed(e),
        }
    }

    /// Resolves `name` to a compiled program even where [`ShaderLibrary::find`] would run a
    /// built-in shader: a standard shader (found as a standard text, or not found at all) is
    /// compiled from our own source of it ([`super::standard`]). Layers of a layered shader
    /// need this, since they run as programs.
    pub fn find_compiled(&mut self, name: &str) -> Found {
        let key = format!("\0compiled {name}");
        if let Some(f) = self.found.get(&key) {
            return f.clone();
        }
        let found = match self.find(name) {
            Found::Builtin(_) | Found::NotFound => match super::standard::surface_source(name) {
                Some(source) => self.compile_text(name, source),
                None => Found::NotFound,
            },
            other => other,
        };
        self.found.insert(key, found.clone());
        found
    }

    /// Compiles shader text that is not read from a file.
    fn compile_text(&mut self, name: &str, source: &str) -> Found {
        let unit = match super::parser::parse(&format!("{name}.sl (built in)"), source, &super::preprocess::NoIncludes) {
            Ok(u) => u,
            Err(e) => return Found::Failed(e),
        };
        match super::compile::compile(&unit, Some(name)) {
            Ok(p) => {
                self.programs.push(Arc::new(p));
                Found::Program((self.programs.len() - 1) as u32)
            }
            Err(e) => Found::Failed(e),
        }
    }

    /// The kind of program `index`.
    pub fn kind(&self, index: u32) -> Option<ShaderKind> {
        self.programs.get(index as usize).map(|p| p.kind)
    }
}

impl ShaderLibrary {
    /// The file `name` resolves to under the current searchpath (what [`ShaderLibrary::find`]
    /// would read), without reading it: for tools that list a scene's shader files.
    pub fn locate_file(&self, name: &str) -> Option<PathBuf> {
        self.locate(name)
    }

    /// The searchpath's folders, in order (also the include folders of the files it finds).
    pub fn search_dirs(&self) -> &[PathBuf] {
        &self.searchpath
    }
}
