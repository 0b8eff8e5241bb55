//! Finds the files a RIB scene references (archives, textures...) so `reyes submit` can upload
//! them with the scene.
//!
//! Until the full RIB parser is wired in here, this is a lexical scan: it tokenizes the RIB
//! (strings, comments, brackets), and every quoted string that names an existing file inside the
//! scene's folder is uploaded, except display names (outputs). Referenced `.rib` files are scanned
//! the same way, recursively.

use std::collections::BTreeSet;
use std::path::{Component, Path, PathBuf};

/// The quoted strings of a RIB text, in order, with the request word that precedes each (the
/// last bare word before it).
pub fn quoted_strings(text: &str) -> Vec<(String, String)> {
    let mut out = Vec::new();
    let mut request = String::new();
    let mut chars = text.chars().peekable();
    while let Some(c) = chars.next() {
        match c {
            '#' => {
                for c in chars.by_ref() {
                    if c == '\n' {
                        break;
                    }
                }
            }
            '"' => {
                let mut s = String::new();
                while let Some(c) = chars.next() {
                    match c {
                        '"' => break,
                        '\\' => {
                            if let Some(n) = chars.next() {
                                s.push(n);
                            }
                        }
                        _ => s.push(c),
                    }
                }
                out.push((request.clone(), s));
            }
            c if c.is_ascii_alphabetic() => {
                let mut w = String::from(c);
                while let Some(&n) = chars.peek() {
                    if n.is_ascii_alphanumeric() || n == '_' {
                        w.push(n);
                        chars.next();
                    } else {
                        break;
                    }
                }
                if w.chars().next().is_some_and(|c| c.is_ascii_uppercase()) {
                    request = w;
                }
            }
            _ => {}
        }
    }
    out
}

/// A relative path that stays inside its folder (no root, no `..`).
fn confined(p: &str) -> Option<PathBuf> {
    let path = Path::new(p);
    let mut out = PathBuf::new();
    for c in path.components() {
        match c {
            Component::Normal(n) => out.push(n),
            Component::CurDir => {}
            _ => return None,
        }
    }
    (!out.as_os_str().is_empty()).then_some(out)
}

/// Files referenced by `scene` (relative to its folder), the scene itself first. Strings that
/// look like files but point outside the folder are returned in the second list (not uploaded).
pub fn referenced_files(scene: &Path) -> std::io::Result<(Vec<PathBuf>, Vec<String>)> {
    let root = scene.parent().map(Path::to_path_buf).unwrap_or_default();
    let name = scene.file_name().map(PathBuf::from).ok_or_else(|| std::io::Error::other("the scene path has no file name"))?;
    let mut files = vec![name.clone()];
    let mut seen: BTreeSet<PathBuf> = BTreeSet::from([name.clone()]);
    let mut outside = Vec::new();
    let mut queue = vec![name];
    while let Some(rel) = queue.pop() {
        let bytes = std::fs::read(root.join(&rel))?;
        let text = String::from_utf8_lossy(&bytes);
        let here = rel.parent().map(Path::to_path_buf).unwrap_or_default();
        for (request, s) in quoted_strings(&text) {
            if request == "Display" || s.is_empty() || s.len() > 4096 {
                continue;
            }
            // RIB archives resolve against the scene folder; also try the including file's folder.
            let candidates = [confined(&s), confined(&here.join(&s).to_string_lossy())];
            let mut found = false;
            for c in candidates.into_iter().flatten() {
                if root.join(&c).is_file() {
                    found = true;
                    if seen.insert(c.clone()) {
                        files.push(c.clone());
                        if is_rib(&c) {
                            queue.push(c);
                        }
                    }
                    break;
                }
            }
            if !found && confined(&s).is_none() && Path::new(&s).is_file() {
                outside.push(s);
            }
        }
    }
    Ok((files, outside))
}

fn is_rib(p: &Path) -> bool {
    p.extension().is_some_and(|e| e.eq_ignore_ascii_case("rib"))
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests: a failed unwrap is a failed test
mod tests {
    use super::*;

    #[test]
    fn strings_carry_their_request_and_comments_are_skipped() {
        let t = "# ReadArchive \"no.rib\"\nDisplay \"out.tif\" \"file\" \"rgba\"\nReadArchive \"a\\\"b.rib\"\nSurface \"plastic\" \"Ks\" [0.5]";
        let s = quoted_strings(t);
        assert_eq!(s[0], ("Display".into(), "out.tif".into()));
        assert_eq!(s[3], ("ReadArchive".into(), "a\"b.rib".into()));
        assert_eq!(s[4], ("Surface".into(), "plastic".into()));
        assert!(!s.iter().any(|(_, v)| v == "no.rib"));
    }

    #[test]
    fn archives_are_found_recursively_and_outputs_and_escapes_are_not_uploaded() {
        let dir = std::env::temp_dir().join(format!("reyes-scan-test-{}", std::process::id()));
        std::fs::create_dir_all(dir.join("sub")).unwrap();
        std::fs::write(dir.join("main.rib"), "Display \"out.tif\" \"file\" \"rgb\"\nWorldBegin\nReadArchive \"sub/a.rib\"\nReadArchive \"../x.rib\"\nWorldEnd\n").unwrap();
        std::fs::write(dir.join("sub/a.rib"), "ReadArchive \"sub/b.rib\"\nSurface \"paintedplastic\" \"texturename\" \"tex.tif\"\n").unwrap();
        std::fs::write(dir.join("sub/b.rib"), "Sphere 1 -1 1 360\n").unwrap();
        std::fs::write(dir.join("tex.tif"), "x").unwrap();
        std::fs::write(dir.join("out.tif"), "old output").unwrap();
        let (files, _) = referenced_files(&dir.join("main.rib")).unwrap();
        let names: Vec<String> = files.iter().map(|p| p.to_string_lossy().into_owned()).collect();
        assert_eq!(names, vec!["main.rib", "sub/a.rib", "sub/b.rib", "tex.tif"]);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
