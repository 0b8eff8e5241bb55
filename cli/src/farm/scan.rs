//! Finds the files a RIB scene references (archives, delayed archives, textures) so
//! `reyes submit` can upload them with the scene.
//!
//! The scene is parsed with the core front end, with the same confinement the master applies:
//! every archive the parser opens for `ReadArchive` is reported to the target
//! ([`RiTarget::archive_opened`]), `Procedural "DelayedReadArchive"` files are read the same way
//! (all of them: the client cannot know which the camera will need), and string parameters of
//! shaders and texture-making requests that name files in the scene's folder (texture maps) are
//! taken too. Display names are outputs and never uploaded.
//!
//! Shaders travel as source: the master compiles them when it builds the scene. Each name a
//! Surface, Displacement, Atmosphere, Interior, Exterior, LightSource, AreaLightSource or
//! Imager request gives is looked up as the scene builder looks it up ([`ShaderLibrary`]: the
//! `Option "searchpath" "shader"` in force at the request, then beside the scene), and the
//! `.sl` file found is uploaded with every file it `#include`s (beside the includer, then on
//! the searchpath), all at their paths relative to the scene folder, so the same searchpath
//! finds them in the master's job folder. A shader or include outside the scene folder is
//! reported and not uploaded.

use reyes_core::rib::{self, Diagnostic, ParamList, ParseOptions, Request, RiTarget, Severity, SourceLoc, TargetAbort};
use reyes_core::shading::library::ShaderLibrary;
use reyes_core::shading::preprocess::{DirResolver, IncludeResolver};
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

/// Collects references while the parser walks the scene.
struct References {
    root: PathBuf,
    files: Vec<PathBuf>,
    seen: BTreeSet<PathBuf>,
    delayed: Vec<String>,
    problems: Vec<String>,
    /// Resolves shader names under the searchpath in force.
    shaders: ShaderLibrary,
    /// Shader sources already scanned (with their includes).
    shader_files: BTreeSet<PathBuf>,
}

/// The `#include` lines of shading-language source: the names between `"…"` or `<…>`.
/// Conservative: includes in any `#if` branch are listed, so every file a compile may read is.
fn include_names(source: &str) -> Vec<&str> {
    source
        .lines()
        .filter_map(|line| {
            let rest = line.trim_start().strip_prefix('#')?.trim_start().strip_prefix("include")?.trim();
            let (open, close) = match rest.chars().next()? {
                '"' => ('"', '"'),
                '<' => ('<', '>'),
                _ => return None,
            };
            let inner = rest.strip_prefix(open)?;
            inner.find(close).map(|end| &inner[..end]).filter(|n| !n.is_empty())
        })
        .collect()
}

impl References {
    /// Records a file given by its path (absolute or relative to the scene folder) when it lies
    /// inside the scene folder; otherwise notes it as not uploadable.
    fn add(&mut self, path: &Path) {
        let full = if path.is_absolute() { path.to_path_buf() } else { self.root.join(path) };
        let Ok(canon) = full.canonicalize() else { return };
        if !canon.is_file() {
            return;
        }
        match canon.strip_prefix(&self.root) {
            Ok(rel) => {
                if self.seen.insert(rel.to_path_buf()) {
                    self.files.push(rel.to_path_buf());
                }
            }
            Err(_) => self.problems.push(format!("{} lies outside the scene folder and is not uploaded", canon.display())),
        }
    }

    /// The `.sl` file shader `name` resolves to, and the files it includes.
    fn add_shader(&mut self, name: &str) {
        if name.is_empty() || name == "null" || name.len() > 4096 {
            return;
        }
        let Some(path) = self.shaders.locate_file(name) else { return };
        if !self.shader_files.insert(path.clone()) {
            return;
        }
        self.add(&path);
        let dirs = self.shaders.search_dirs().to_vec();
        // What the compiler reads (this also finds includes named by macros)…
        let mut included: Vec<PathBuf> = match reyes_core::shading::parser::parse_file(&path, &dirs) {
            Ok(unit) => unit.files.iter().skip(1).map(PathBuf::from).collect(),
            Err(_) => Vec::new(), // the master reports it, located
        };
        // …and every `#include` line, even in a file that does not parse.
        let resolver = DirResolver { dirs };
        let mut pending = vec![path.display().to_string()];
        let mut read = BTreeSet::new();
        while let Some(file) = pending.pop() {
            if !read.insert(file.clone()) {
                continue;
            }
            let Ok(bytes) = std::fs::read(&file) else { continue };
            let text = String::from_utf8_lossy(&bytes);
            for inc in include_names(&text) {
                if let Ok(Some((resolved, _))) = resolver.resolve(inc, &file) {
                    included.push(PathBuf::from(&resolved));
                    pending.push(resolved);
                }
            }
        }
        for f in included {
            self.add(&f);
        }
    }

    /// String parameters that name files in the scene folder (texture maps and the like).
    fn add_named_files(&mut self, params: &ParamList) {
        for p in &params.0 {
            if let rib::ParamValue::Str(values) = &p.value {
                for v in values {
                    if !v.is_empty() && v.len() <= 4096 && !Path::new(v).is_absolute() && self.root.join(v).is_file() {
                        self.add(Path::new(v));
                    }
                }
            }
        }
    }
}

impl RiTarget for References {
    fn request(&mut self, req: Request, _loc: &SourceLoc) -> Result<(), TargetAbort> {
        match &req {
            Request::Procedural { kind, args, .. } if kind == "DelayedReadArchive" => {
                if let Some(name) = args.first() {
                    self.delayed.push(name.clone());
                }
            }
            Request::Option { name, params } if name == "searchpath" => {
                if let Some(v) = params.string("shader") {
                    self.shaders.set_searchpath(v);
                }
            }
            Request::Surface { name, params }
            | Request::Displacement { name, params }
            | Request::Atmosphere { name, params }
            | Request::Interior { name, params }
            | Request::Exterior { name, params }
            | Request::Imager { name, params }
            | Request::LightSource { name, params, .. }
            | Request::AreaLightSource { name, params, .. } => {
                self.add_shader(name);
                self.add_named_files(params);
            }
            Request::MakeTexture { picture, .. } | Request::MakeLatLongEnvironment { picture, .. } | Request::MakeShadow { picture, .. } => {
                let p = PathBuf::from(picture);
                self.add(&p);
            }
            Request::MakeCubeFaceEnvironment { faces, .. } => {
                for f in faces.clone() {
                    self.add(Path::new(&f));
                }
            }
            _ => {}
        }
        Ok(())
    }

    fn diagnostic(&mut self, diag: Diagnostic) {
        // Missing or refused archives matter to the user now; other errors are the master's to
        // report (it parses the scene again and refuses it with the location).
        if diag.severity == Severity::Error && diag.code.starts_with("archive") {
            self.problems.push(diag.to_string());
        }
    }

    fn archive_opened(&mut self, path: &Path, _loc: &SourceLoc) {
        self.add(path);
    }
}

/// Files referenced by `scene` (relative to its folder), the scene itself first, and messages
/// about references that cannot be uploaded (outside the folder, missing, refused).
pub fn referenced_files(scene: &Path) -> Result<(Vec<PathBuf>, Vec<String>), rib::ParseError> {
    let opts = ParseOptions::for_scene(scene);
    let root = opts.root.canonicalize().map_err(|source| rib::ParseError::Io { path: opts.root.clone(), source })?;
    let opts = ParseOptions { root: root.clone(), ..opts };
    let shaders = ShaderLibrary::new(&root);
    let mut refs = References { root, files: Vec::new(), seen: BTreeSet::new(), delayed: Vec::new(), problems: Vec::new(), shaders, shader_files: BTreeSet::new() };
    // The scene may be given relative to the working directory, not to its own folder.
    let scene_abs = scene.canonicalize().map_err(|source| rib::ParseError::Io { path: scene.to_path_buf(), source })?;
    refs.add(&scene_abs);
    rib::parse_file(scene, &opts, &mut refs)?;
    let mut read = BTreeSet::new();
    while let Some(name) = refs.delayed.pop() {
        if !read.insert(name.clone()) {
            continue; // read already (or a cycle)
        }
        match rib::read_archive_into(Path::new(&name), &opts, &mut refs) {
            Ok(_) => refs.add(Path::new(&name)),
            Err(e) => refs.problems.push(format!("DelayedReadArchive \"{name}\": {e}")),
        }
    }
    Ok((refs.files, refs.problems))
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests: a failed unwrap is a failed test
mod tests {
    use super::*;

    #[test]
    fn archives_are_found_recursively_and_outputs_and_escapes_are_not_uploaded() {
        let dir = std::env::temp_dir().join(format!("reyes-scan-test-{}", std::process::id()));
        std::fs::create_dir_all(dir.join("sub")).unwrap();
        std::fs::write(
            dir.join("main.rib"),
            "# ReadArchive \"comment.rib\"\nDisplay \"out.tif\" \"file\" \"rgb\"\nWorldBegin\nReadArchive \"sub/a.rib\"\nReadArchive \"../x.rib\"\n\
             Procedural \"DelayedReadArchive\" [\"sub/lazy.rib\"] [-1 1 -1 1 -1 1]\nReadArchive \"missing.rib\"\nWorldEnd\n",
        )
        .unwrap();
        // Archives resolve against the scene folder, as in the master's parser.
        std::fs::write(dir.join("sub/a.rib"), "ReadArchive \"sub/b.rib\"\nSurface \"paintedplastic\" \"texturename\" \"tex.tif\"\n").unwrap();
        std::fs::write(dir.join("sub/b.rib"), "Sphere 1 -1 1 360\n").unwrap();
        std::fs::write(dir.join("sub/lazy.rib"), "ReadArchive \"sub/c.rib\"\n").unwrap();
        std::fs::write(dir.join("sub/c.rib"), "Sphere 1 -1 1 360\n").unwrap();
        for f in ["tex.tif", "comment.rib", "out.tif"] {
            std::fs::write(dir.join(f), "x").unwrap();
        }
        let (files, problems) = referenced_files(&dir.join("main.rib")).unwrap();
        let names: Vec<String> = files.iter().map(|p| p.to_string_lossy().into_owned()).collect();
        assert_eq!(names, vec!["main.rib", "sub/a.rib", "sub/b.rib", "tex.tif", "sub/c.rib", "sub/lazy.rib"]);
        assert_eq!(problems.len(), 2, "{problems:?}");
        assert!(problems.iter().any(|p| p.contains("../x.rib")), "{problems:?}");
        assert!(problems.iter().any(|p| p.contains("missing.rib") && p.contains("main.rib:")), "located: {problems:?}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn shaders_found_on_the_searchpath_or_beside_the_scene_are_uploaded_with_their_includes() {
        let dir = tempfile::tempdir().unwrap();
        let root = dir.path().join("scene");
        for d in ["shaders", "lib", "elsewhere"] {
            std::fs::create_dir_all(root.join(d)).unwrap();
        }
        std::fs::write(
            root.join("main.rib"),
            "Option \"searchpath\" \"shader\" [\"shaders:@\"]\nWorldBegin\nSurface \"mytex\"\nDisplacement \"bumps\"\n\
             LightSource \"plastic\" 1\nSurface \"plastic\"\nOption \"searchpath\" \"shader\" [\"lib:&\"]\nAtmosphere \"fog\"\nSurface \"mytex\"\n\
             Imager \"unused\"\nWorldEnd\n",
        )
        .unwrap();
        // An include beside the includer, one on the searchpath, one only in a false #if
        // branch (uploaded too: a compile may read it), one that does not exist.
        std::fs::write(
            root.join("shaders/mytex.sl"),
            "#include \"near.h\"\n#include <lib/far.h>\n#if 0\n#include \"cond.h\"\n#endif\n#include \"none.h\"\nsurface mytex() { Ci = 1; }\n",
        )
        .unwrap();
        for f in ["shaders/near.h", "shaders/cond.h", "lib/far.h"] {
            std::fs::write(root.join(f), "// header\n").unwrap();
        }
        // Beside the scene (the `@` folder) and in the folder the second searchpath adds.
        std::fs::write(root.join("bumps.sl"), "displacement bumps() { P += N * 0.1; }\n").unwrap();
        std::fs::write(root.join("lib/fog.sl"), "#include \"../elsewhere/x.h\"\nvolume fog() { Ci = Ci; }\n").unwrap();
        std::fs::write(root.join("elsewhere/x.h"), "\n").unwrap();
        std::fs::write(root.join("elsewhere/unused.sl"), "imager unused() { }\n").unwrap();
        let (files, problems) = referenced_files(&root.join("main.rib")).unwrap();
        let names: Vec<String> = files.iter().map(|p| p.to_string_lossy().into_owned()).collect();
        assert_eq!(names, vec!["main.rib", "shaders/mytex.sl", "shaders/near.h", "lib/far.h", "shaders/cond.h", "bumps.sl", "lib/fog.sl", "elsewhere/x.h"], "{problems:?}");
        assert!(problems.is_empty(), "{problems:?}");
    }

    #[test]
    fn a_scene_given_relative_to_the_working_directory_is_listed_first() {
        let dir = std::env::temp_dir().join(format!("reyes-scan-rel-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("main.rib"), "WorldBegin\nReadArchive \"a.rib\"\nWorldEnd\n").unwrap();
        std::fs::write(dir.join("a.rib"), "Sphere 1 -1 1 360\n").unwrap();
        // The same folder, reached from the working directory by a relative path.
        let cwd = std::env::current_dir().unwrap();
        let up = "../".repeat(cwd.components().count() - 1);
        let relative = PathBuf::from(up).join(dir.strip_prefix("/").unwrap()).join("main.rib");
        assert!(relative.is_relative());
        let (files, problems) = referenced_files(&relative).unwrap();
        let names: Vec<String> = files.iter().map(|p| p.to_string_lossy().into_owned()).collect();
        assert_eq!(names, vec!["main.rib", "a.rib"], "{problems:?}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
