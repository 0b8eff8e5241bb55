//! The C-style preprocessor pass over shading-language source: `#include`, object- and
//! function-like `#define`, `#undef`, the `#if` family, `#error`, with `#pragma`, `#line` and
//! unknown directives ignored. It owns the line map from every output byte back to the
//! (file, line, column) it came from; text produced by a macro maps to the macro's use.
//!
//! Not supported: `##` pasting, variadic macros, `__FILE__`/`__LINE__`, and a macro whose
//! expansion ends in a function-like macro's name taking its `(` from the text after the use.

use std::collections::{HashMap, HashSet};
use std::path::{Path, PathBuf};
use std::rc::Rc;

use super::SlError;
use super::ast::Loc;

/// Finds and reads `#include`d files (so tests can serve files from memory).
pub trait IncludeResolver {
    /// Finds `name` as included from the file named `includer` (as it appears in
    /// [`Preprocessed::files`]): first beside the includer, then wherever the resolver looks.
    /// `Ok(Some((resolved_name, text)))` when found, `Ok(None)` when not found, `Err(reason)`
    /// when found but unreadable.
    fn resolve(&self, name: &str, includer: &str) -> Result<Option<(String, String)>, String>;
}

/// A resolver that finds nothing (source without includes).
#[derive(Clone, Copy, Debug, Default)]
pub struct NoIncludes;

impl IncludeResolver for NoIncludes {
    fn resolve(&self, _name: &str, _includer: &str) -> Result<Option<(String, String)>, String> {
        Ok(None)
    }
}

/// Reads includes from disk: beside the including file, then in each of `dirs` in order.
#[derive(Clone, Debug, Default)]
pub struct DirResolver {
    /// Include directories, searched in order after the includer's own directory.
    pub dirs: Vec<PathBuf>,
}

impl IncludeResolver for DirResolver {
    fn resolve(&self, name: &str, includer: &str) -> Result<Option<(String, String)>, String> {
        let wanted = Path::new(name);
        let mut candidates = Vec::new();
        if wanted.is_absolute() {
            candidates.push(wanted.to_path_buf());
        } else {
            let beside = Path::new(includer).parent().unwrap_or_else(|| Path::new(""));
            candidates.push(beside.join(wanted));
            candidates.extend(self.dirs.iter().map(|d| d.join(wanted)));
        }
        for path in candidates {
            if !path.is_file() {
                continue;
            }
            return match std::fs::read(&path) {
                // Lossy: old shaders carry Latin-1 in comments, which must not stop a parse.
                Ok(bytes) => Ok(Some((path.display().to_string(), String::from_utf8_lossy(&bytes).into_owned()))),
                Err(e) => Err(format!("cannot read {}: {e}", path.display())),
            };
        }
        Ok(None)
    }
}

/// Files served from memory under `/`-separated names: beside the includer, then in `dirs`.
#[derive(Clone, Debug, Default)]
pub struct MemResolver {
    /// File name to contents.
    pub files: HashMap<String, String>,
    /// Include directories (name prefixes), searched after the includer's directory.
    pub dirs: Vec<String>,
}

impl IncludeResolver for MemResolver {
    fn resolve(&self, name: &str, includer: &str) -> Result<Option<(String, String)>, String> {
        let join = |dir: &str| if dir.is_empty() { name.to_string() } else { format!("{}/{name}", dir.trim_end_matches('/')) };
        let beside = includer.rfind('/').map_or("", |i| &includer[..i]);
        let found = std::iter::once(join(beside)).chain(self.dirs.iter().map(|d| join(d))).find_map(|n| self.files.get(&n).map(|t| (n, t.clone())));
        Ok(found)
    }
}

/// A run of output bytes that came from one place.
#[derive(Clone, Copy, Debug)]
struct Seg {
    /// Byte offset in the output where the run starts.
    out: usize,
    /// Where its first character came from.
    loc: Loc,
    /// The run is source text copied through (columns advance with it), not a macro's output.
    step: bool,
}

/// The preprocessed text and its map back to the sources.
#[derive(Clone, Debug, Default)]
pub struct Preprocessed {
    /// The text, with directives done and macros expanded.
    pub text: String,
    /// The files read (the main one first); [`Loc::file`] indexes this.
    pub files: Vec<String>,
    segs: Vec<Seg>,
}

impl Preprocessed {
    /// Where the output byte at `offset` came from.
    pub fn loc_at(&self, offset: usize) -> Loc {
        let mut c = self.cursor();
        c.loc(offset)
    }

    /// A cursor for looking up locations at increasing offsets in amortised constant time.
    pub fn cursor(&self) -> LocCursor<'_> {
        LocCursor { pp: self, seg: 0, off: 0, col: self.segs.first().map_or(1, |s| s.loc.col) }
    }

    /// The file name of a location.
    pub fn file_name(&self, loc: Loc) -> &str {
        self.files.get(loc.file as usize).map_or("<unknown>", |s| s.as_str())
    }

    /// A located error.
    pub fn error(&self, loc: Loc, message: impl Into<String>) -> SlError {
        SlError { file: self.file_name(loc).to_string(), line: loc.line, col: loc.col, message: message.into() }
    }
}

/// Looks up locations of output offsets; see [`Preprocessed::cursor`].
#[derive(Clone, Debug)]
pub struct LocCursor<'a> {
    pp: &'a Preprocessed,
    seg: usize,
    off: usize,
    col: u32,
}

impl LocCursor<'_> {
    /// Where the output byte at `offset` came from (fast when offsets do not decrease).
    pub fn loc(&mut self, offset: usize) -> Loc {
        let segs = &self.pp.segs;
        if segs.is_empty() {
            return Loc { file: 0, line: 1, col: 1 };
        }
        if offset < self.off {
            // Going back: find the segment again.
            self.seg = segs.partition_point(|s| s.out <= offset).saturating_sub(1);
            self.off = segs[self.seg].out;
            self.col = segs[self.seg].loc.col;
        }
        while let Some(next) = segs.get(self.seg + 1) {
            if next.out > offset {
                break;
            }
            self.seg += 1;
            self.off = next.out;
            self.col = next.loc.col;
        }
        let seg = segs[self.seg];
        if seg.step && offset > self.off {
            let text = &self.pp.text;
            let end = offset.min(text.len());
            let piece = text.get(self.off..end).unwrap_or("");
            self.col += piece.chars().count() as u32;
            self.off = end;
        }
        Loc { file: seg.loc.file, line: seg.loc.line, col: if seg.step { self.col } else { seg.loc.col } }
    }
}

/// Preprocesses `source` (named `main_name`), reading includes through `resolver`.
pub fn preprocess(main_name: &str, source: &str, resolver: &dyn IncludeResolver) -> Result<Preprocessed, SlError> {
    preprocess_with_defines(main_name, source, resolver, &[])
}

/// [`preprocess`] with macros defined first, as `NAME` → `body` pairs (like `-DNAME=body`).
pub fn preprocess_with_defines(main_name: &str, source: &str, resolver: &dyn IncludeResolver, defines: &[(&str, &str)]) -> Result<Preprocessed, SlError> {
    let mut pp = Pp {
        resolver,
        files: vec![main_name.to_string()],
        macros: HashMap::new(),
        out: String::with_capacity(source.len() + source.len() / 4),
        segs: Vec::new(),
        cont: None,
        conds: Vec::new(),
        once: HashSet::new(),
        budget: MAX_EXPANDED_TOKENS,
        include_depth: 0,
        cond_base: 0,
        inclusions: 0,
    };
    for (name, body) in defines {
        let toks = tokenize_line(&clean_str(body), Loc::default());
        pp.macros.insert((*name).to_string(), Rc::new(Macro { params: None, body: trim_spaces(&toks).to_vec() }));
    }
    pp.run_file(0, source)?;
    Ok(Preprocessed { text: pp.out, files: pp.files, segs: pp.segs })
}

/// Most tokens all macro expansions of one unit may produce (exponential macros end here).
const MAX_EXPANDED_TOKENS: usize = 1 << 22;
/// Deepest macro-within-macro (and argument-within-argument) nesting.
const MAX_EXPANSION_DEPTH: usize = 200;
/// Deepest `#include` nesting.
const MAX_INCLUDE_DEPTH: usize = 64;
/// Most `#include`s one unit may do in all.
const MAX_INCLUSIONS: usize = 10_000;
/// Deepest `#if` expression nesting.
const MAX_IF_DEPTH: usize = 200;

/// A source character with its origin (line, column).
#[derive(Clone, Copy, Debug)]
struct SrcChar {
    c: char,
    line: u32,
    col: u32,
}

/// A logical line: continuations joined, comments replaced by a space.
struct LLine {
    chars: Vec<SrcChar>,
    /// Where the line's newline is.
    end: (u32, u32),
}

/// Splits `src` into logical lines: `\`-newline joined, `\r` dropped, `//` comments removed,
/// `/* */` comments replaced by one space (they may span lines, which then join). Strings are
/// kept whole so `//` inside them is not a comment. Err: an unterminated comment's (line, col).
fn clean(src: &str) -> Result<Vec<LLine>, (u32, u32)> {
    let chars: Vec<char> = src.chars().collect();
    let mut lines = Vec::new();
    let mut cur = Vec::new();
    let (mut line, mut col) = (1u32, 1u32);
    let mut in_str = false;
    let mut i = 0;
    let at = |k: usize| chars.get(k).copied();
    while let Some(c) = at(i) {
        if c == '\r' {
            i += 1;
            continue;
        }
        if c == '\\' && (at(i + 1) == Some('\n') || (at(i + 1) == Some('\r') && at(i + 2) == Some('\n'))) {
            i += if at(i + 1) == Some('\n') { 2 } else { 3 };
            line += 1;
            col = 1;
            continue;
        }
        if c == '\n' {
            in_str = false;
            lines.push(LLine { chars: std::mem::take(&mut cur), end: (line, col) });
            i += 1;
            line += 1;
            col = 1;
            continue;
        }
        if in_str {
            cur.push(SrcChar { c, line, col });
            i += 1;
            col += 1;
            if c == '"' {
                in_str = false;
            } else if c == '\\' && at(i).is_some_and(|n| n != '\n' && n != '\r') {
                cur.push(SrcChar { c: chars[i], line, col });
                i += 1;
                col += 1;
            }
            continue;
        }
        if c == '/' && at(i + 1) == Some('/') {
            while at(i).is_some_and(|n| n != '\n') {
                i += 1;
            }
            continue;
        }
        if c == '/' && at(i + 1) == Some('*') {
            let start = (line, col);
            cur.push(SrcChar { c: ' ', line, col });
            i += 2;
            col += 2;
            loop {
                match at(i) {
                    None => return Err(start),
                    Some('*') if at(i + 1) == Some('/') => {
                        i += 2;
                        col += 2;
                        break;
                    }
                    Some('\n') => {
                        i += 1;
                        line += 1;
                        col = 1;
                    }
                    Some(_) => {
                        i += 1;
                        col += 1;
                    }
                }
            }
            continue;
        }
        if c == '"' {
            in_str = true;
        }
        cur.push(SrcChar { c, line, col });
        i += 1;
        col += 1;
    }
    if !cur.is_empty() {
        lines.push(LLine { chars: cur, end: (line, col) });
    }
    Ok(lines)
}

/// One logical line of a string with no comments expected (command-line defines).
fn clean_str(s: &str) -> Vec<SrcChar> {
    s.chars().enumerate().map(|(i, c)| SrcChar { c, line: 1, col: i as u32 + 1 }).collect()
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum K {
    Ident,
    Number,
    Str,
    Punct,
    Space,
    Newline,
}

/// A preprocessing token.
#[derive(Clone, Debug)]
struct PTok {
    kind: K,
    text: Rc<str>,
    loc: Loc,
}

impl PTok {
    fn is(&self, punct: &str) -> bool {
        self.kind == K::Punct && &*self.text == punct
    }
    fn blank(&self) -> bool {
        matches!(self.kind, K::Space | K::Newline)
    }
}

fn ident_start(c: char) -> bool {
    c.is_ascii_alphabetic() || c == '_'
}
fn ident_char(c: char) -> bool {
    c.is_ascii_alphanumeric() || c == '_'
}

/// Splits a logical line into preprocessing tokens; `base` gives the file index.
fn tokenize_line(chars: &[SrcChar], base: Loc) -> Vec<PTok> {
    let mut toks = Vec::new();
    let mut i = 0;
    let at = |k: usize| chars.get(k).map(|s| s.c);
    while let Some(c) = at(i) {
        let start = i;
        let kind = if c == ' ' || c == '\t' || c == '\x0c' || c == '\x0b' {
            while at(i).is_some_and(|c| c == ' ' || c == '\t' || c == '\x0c' || c == '\x0b') {
                i += 1;
            }
            K::Space
        } else if ident_start(c) {
            while at(i).is_some_and(ident_char) {
                i += 1;
            }
            K::Ident
        } else if c.is_ascii_digit() || (c == '.' && at(i + 1).is_some_and(|d| d.is_ascii_digit())) {
            // A pp-number: digits, letters, dots, and a sign after an exponent letter.
            i += 1;
            while let Some(d) = at(i) {
                if ident_char(d) || d == '.' || ((d == '+' || d == '-') && matches!(at(i - 1), Some('e' | 'E'))) {
                    i += 1;
                } else {
                    break;
                }
            }
            K::Number
        } else if c == '"' {
            i += 1;
            while let Some(d) = at(i) {
                i += 1;
                if d == '"' {
                    break;
                }
                if d == '\\' && at(i).is_some() {
                    i += 1;
                }
            }
            K::Str
        } else {
            const TWO: [&str; 15] = ["&&", "||", "==", "!=", "<=", ">=", "<<", ">>", "##", "++", "--", "+=", "-=", "*=", "/="];
            let pair: String = [c, at(i + 1).unwrap_or(' ')].iter().collect();
            i += if TWO.contains(&pair.as_str()) { 2 } else { 1 };
            K::Punct
        };
        let text: String = chars[start..i].iter().map(|s| s.c).collect();
        let first = chars[start];
        toks.push(PTok { kind, text: text.into(), loc: Loc { file: base.file, line: first.line, col: first.col } });
    }
    toks
}

fn trim_spaces(toks: &[PTok]) -> &[PTok] {
    let start = toks.iter().position(|t| !t.blank()).unwrap_or(toks.len());
    let end = toks.iter().rposition(|t| !t.blank()).map_or(start, |e| e + 1);
    &toks[start..end]
}

/// A macro definition.
#[derive(Debug)]
struct Macro {
    /// Parameter names for a function-like macro.
    params: Option<Vec<Rc<str>>>,
    /// The replacement, trimmed.
    body: Vec<PTok>,
}

/// One open `#if` group.
#[derive(Debug)]
struct Cond {
    /// Lines in the current branch are kept.
    active: bool,
    /// Some branch of the group was (or is) taken.
    taken: bool,
    /// The enclosing group is active.
    parent: bool,
    /// `#else` has been seen.
    seen_else: bool,
    /// Where the `#if` is.
    loc: Loc,
}

struct Pp<'r> {
    resolver: &'r dyn IncludeResolver,
    files: Vec<String>,
    macros: HashMap<String, Rc<Macro>>,
    out: String,
    segs: Vec<Seg>,
    /// The origin the next copied character must have to extend the last segment.
    cont: Option<Loc>,
    conds: Vec<Cond>,
    /// Files that said `#pragma once`.
    once: HashSet<u32>,
    /// Tokens macro expansion may still produce.
    budget: usize,
    include_depth: usize,
    /// `conds` entries opened by the files that include the current one (which it may not close).
    cond_base: usize,
    /// Files included so far (a file including another many times cannot multiply without end).
    inclusions: usize,
}

impl Pp<'_> {
    fn err(&self, loc: Loc, message: impl Into<String>) -> SlError {
        SlError { file: self.files.get(loc.file as usize).cloned().unwrap_or_default(), line: loc.line, col: loc.col, message: message.into() }
    }

    /// The innermost `#if` group, when the current file opened it.
    fn own_cond(&self) -> Option<&Cond> {
        if self.conds.len() > self.cond_base { self.conds.last() } else { None }
    }

    fn active(&self) -> bool {
        self.conds.last().is_none_or(|c| c.active)
    }

    /// Preprocesses one file's text into the output.
    fn run_file(&mut self, file: u32, source: &str) -> Result<(), SlError> {
        let base = Loc { file, line: 1, col: 1 };
        let lines = clean(source).map_err(|(line, col)| self.err(Loc { file, line, col }, "unterminated comment"))?;
        let cond_depth = self.conds.len();
        let outer_base = std::mem::replace(&mut self.cond_base, cond_depth);
        // Consecutive text lines are expanded together, so a macro call may span lines.
        let mut run: Vec<PTok> = Vec::new();
        for ll in &lines {
            let first = ll.chars.iter().find(|s| !matches!(s.c, ' ' | '\t' | '\x0c' | '\x0b'));
            if first.is_some_and(|s| s.c == '#') {
                if !run.is_empty() {
                    self.expand_run(&run)?;
                    run.clear();
                }
                let toks = tokenize_line(&ll.chars, base);
                self.directive(file, &toks)?;
                let (line, col) = ll.end;
                self.emit_src("\n", Loc { file, line, col });
            } else if self.active() {
                run.extend(tokenize_line(&ll.chars, base));
                let (line, col) = ll.end;
                run.push(PTok { kind: K::Newline, text: "\n".into(), loc: Loc { file, line, col } });
            } else {
                let (line, col) = ll.end;
                self.emit_src("\n", Loc { file, line, col });
            }
        }
        if !run.is_empty() {
            self.expand_run(&run)?;
        }
        if self.conds.len() > cond_depth {
            let loc = self.conds.last().map_or(base, |c| c.loc);
            return Err(self.err(loc, "unterminated #if (no matching #endif)"));
        }
        self.cond_base = outer_base;
        Ok(())
    }

    /// Copies source text through, extending the last segment when it continues it.
    fn emit_src(&mut self, text: &str, loc: Loc) {
        if self.cont != Some(loc) {
            self.segs.push(Seg { out: self.out.len(), loc, step: true });
        }
        self.out.push_str(text);
        self.cont = Some(Loc { col: loc.col + text.chars().count() as u32, ..loc });
    }

    /// Writes a macro's expansion, all of it mapped to the macro's use. Tokens are separated
    /// by spaces so that neighbours never paste into a different token (`-` `-` into `--`).
    fn emit_expansion(&mut self, toks: &[PTok], loc: Loc) {
        self.segs.push(Seg { out: self.out.len(), loc, step: false });
        self.cont = None;
        self.out.push(' ');
        for t in toks.iter().filter(|t| !t.blank()) {
            self.out.push_str(&t.text);
            self.out.push(' ');
        }
    }

    /// Expands a run of text lines into the output.
    fn expand_run(&mut self, toks: &[PTok]) -> Result<(), SlError> {
        let mut i = 0;
        let mut active = Vec::new();
        while let Some(t) = toks.get(i) {
            if t.kind == K::Ident
                && let Some((mac, args, end)) = self.invocation(toks, i, &active)?
            {
                let exp = self.expand_macro(&t.text, &mac, args, &mut active, 0, t.loc)?;
                self.emit_expansion(&exp, t.loc);
                i = end;
                continue;
            }
            let (text, loc) = (t.text.clone(), t.loc);
            self.emit_src(&text, loc);
            i += 1;
        }
        Ok(())
    }

    /// When `toks[i]` (an identifier) starts a macro use that is not already being expanded:
    /// the macro, its arguments (function-like) and the index after the use.
    #[allow(clippy::type_complexity)]
    fn invocation<'t>(&self, toks: &'t [PTok], i: usize, active: &[Rc<str>]) -> Result<Option<(Rc<Macro>, Option<Vec<&'t [PTok]>>, usize)>, SlError> {
        let Some(name) = toks.get(i) else { return Ok(None) };
        let Some(mac) = self.macros.get(&*name.text) else { return Ok(None) };
        if active.iter().any(|a| **a == *name.text) {
            return Ok(None);
        }
        let Some(params) = &mac.params else { return Ok(Some((mac.clone(), None, i + 1))) };
        let mut j = i + 1;
        while toks.get(j).is_some_and(|t| t.blank()) {
            j += 1;
        }
        if !toks.get(j).is_some_and(|t| t.is("(")) {
            // A function-like macro's name without arguments is an ordinary identifier.
            return Ok(None);
        }
        let mut args = Vec::new();
        let mut depth = 0usize;
        let mut start = j + 1;
        j += 1;
        loop {
            let Some(t) = toks.get(j) else {
                return Err(self.err(name.loc, format!("unterminated argument list of macro '{}'", name.text)));
            };
            if t.is("(") {
                depth += 1;
            } else if t.is(")") {
                if depth == 0 {
                    args.push(&toks[start..j]);
                    break;
                }
                depth -= 1;
            } else if t.is(",") && depth == 0 {
                args.push(&toks[start..j]);
                start = j + 1;
            }
            j += 1;
        }
        if params.is_empty() && args.len() == 1 && trim_spaces(args[0]).is_empty() {
            args.clear();
        }
        if args.len() != params.len() {
            return Err(self.err(name.loc, format!("macro '{}' takes {} argument(s), given {}", name.text, params.len(), args.len())));
        }
        Ok(Some((mac.clone(), Some(args), j + 1)))
    }

    /// The full expansion of one use of `mac` (named `name`).
    fn expand_macro(&mut self, name: &str, mac: &Macro, args: Option<Vec<&[PTok]>>, active: &mut Vec<Rc<str>>, depth: usize, loc: Loc) -> Result<Vec<PTok>, SlError> {
        if depth > MAX_EXPANSION_DEPTH {
            return Err(self.err(loc, format!("macro expansion nested too deeply (in '{name}')")));
        }
        let substituted = match (&mac.params, args) {
            (Some(params), Some(args)) => {
                let mut expanded_args = Vec::with_capacity(args.len());
                for a in &args {
                    expanded_args.push(self.expand_list(trim_spaces(a), active, depth + 1, loc)?);
                }
                let mut out = Vec::with_capacity(mac.body.len());
                let mut k = 0;
                while let Some(t) = mac.body.get(k) {
                    k += 1;
                    let param = |tok: &PTok| {
                        if tok.kind == K::Ident { params.iter().position(|p| **p == *tok.text) } else { None }
                    };
                    if t.is("#")
                        && let Some(p) = mac.body.get(k).and_then(param)
                    {
                        // `#param`: the argument as written, as a string.
                        let text: String = trim_spaces(args[p]).iter().map(|a| if a.blank() { " " } else { &*a.text }).collect();
                        let quoted = format!("\"{}\"", text.replace('\\', "\\\\").replace('"', "\\\""));
                        out.push(PTok { kind: K::Str, text: quoted.into(), loc });
                        k += 1;
                    } else if let Some(p) = param(t) {
                        out.extend(expanded_args[p].iter().cloned());
                    } else {
                        out.push(t.clone());
                    }
                }
                out
            }
            _ => mac.body.clone(),
        };
        active.push(name.into());
        let result = self.expand_list(&substituted, active, depth + 1, loc);
        active.pop();
        result
    }

    /// Expands every macro use in `toks` (not those in `active`).
    fn expand_list(&mut self, toks: &[PTok], active: &mut Vec<Rc<str>>, depth: usize, loc: Loc) -> Result<Vec<PTok>, SlError> {
        if depth > MAX_EXPANSION_DEPTH {
            return Err(self.err(loc, "macro expansion nested too deeply"));
        }
        let mut out = Vec::with_capacity(toks.len());
        let mut i = 0;
        while let Some(t) = toks.get(i) {
            if t.kind == K::Ident
                && let Some((mac, args, end)) = self.invocation(toks, i, active)?
            {
                let exp = self.expand_macro(&t.text, &mac, args, active, depth + 1, loc)?;
                out.extend(exp);
                i = end;
            } else {
                out.push(t.clone());
                i += 1;
            }
        }
        if out.len() > self.budget {
            return Err(self.err(loc, "macro expansion too large"));
        }
        self.budget -= out.len();
        Ok(out)
    }

    /// Handles one directive line (its tokens start with `#` after any blanks).
    fn directive(&mut self, file: u32, toks: &[PTok]) -> Result<(), SlError> {
        let mut it = toks.iter().filter(|t| !t.blank());
        let Some(hash) = it.next() else { return Ok(()) };
        let hash_loc = hash.loc;
        let Some(name_tok) = it.next() else { return Ok(()) }; // The null directive.
        let name = &*name_tok.text;
        // The tokens after the directive name.
        let rest_at = toks.iter().position(|t| std::ptr::eq(t, name_tok)).map_or(toks.len(), |p| p + 1);
        let rest = trim_spaces(&toks[rest_at..]);
        match name {
            "if" | "ifdef" | "ifndef" => {
                let parent = self.active();
                let value = if !parent {
                    false
                } else if name == "if" {
                    self.eval_if(rest, hash_loc)? != 0
                } else {
                    let Some(id) = rest.first().filter(|t| t.kind == K::Ident) else {
                        return Err(self.err(hash_loc, format!("#{name} needs a macro name")));
                    };
                    self.macros.contains_key(&*id.text) == (name == "ifdef")
                };
                self.conds.push(Cond { active: parent && value, taken: value, parent, seen_else: false, loc: hash_loc });
            }
            "elif" => {
                let Some(c) = self.own_cond() else { return Err(self.err(hash_loc, "#elif without #if")) };
                if c.seen_else {
                    return Err(self.err(hash_loc, "#elif after #else"));
                }
                let run = c.parent && !c.taken;
                let value = run && self.eval_if(rest, hash_loc)? != 0;
                if let Some(c) = self.conds.last_mut() {
                    // (The group is this file's: `own_cond` said so above.)
                    c.active = value;
                    c.taken |= value;
                }
            }
            "else" => {
                if self.own_cond().is_none() {
                    return Err(self.err(hash_loc, "#else without #if"));
                }
                let Some(c) = self.conds.last_mut() else { return Err(self.err(hash_loc, "#else without #if")) };
                if c.seen_else {
                    return Err(self.err(hash_loc, "#else after #else"));
                }
                c.seen_else = true;
                c.active = c.parent && !c.taken;
                c.taken = true;
            }
            "endif" => {
                if self.own_cond().is_none() {
                    return Err(self.err(hash_loc, "#endif without #if"));
                }
                self.conds.pop();
            }
            _ if !self.active() => {}
            "define" => self.define(rest, hash_loc)?,
            "undef" => {
                if let Some(id) = rest.first().filter(|t| t.kind == K::Ident) {
                    self.macros.remove(&*id.text);
                } else {
                    return Err(self.err(hash_loc, "#undef needs a macro name"));
                }
            }
            "include" => self.include(file, rest, hash_loc)?,
            "error" => {
                let text: String = rest.iter().map(|t| &*t.text).collect();
                return Err(self.err(hash_loc, format!("#error {text}")));
            }
            "pragma" if rest.first().is_some_and(|t| &*t.text == "once") => {
                self.once.insert(file);
            }
            // `#line`, `#warning`, `#ident` and the rest: nothing to do.
            _ => {}
        }
        Ok(())
    }

    fn define(&mut self, rest: &[PTok], loc: Loc) -> Result<(), SlError> {
        let Some(name) = rest.first().filter(|t| t.kind == K::Ident) else {
            return Err(self.err(loc, "#define needs a macro name"));
        };
        let mut k = 1;
        let mut params = None;
        // Function-like only when `(` follows the name with no space between.
        if rest.get(1).is_some_and(|t| t.is("(")) {
            let mut names: Vec<Rc<str>> = Vec::new();
            k = 2;
            loop {
                while rest.get(k).is_some_and(|t| t.blank()) {
                    k += 1;
                }
                match rest.get(k) {
                    Some(t) if t.is(")") && names.is_empty() => break,
                    Some(t) if t.kind == K::Ident => names.push(t.text.clone()),
                    _ => return Err(self.err(loc, format!("bad parameter list in #define {}", name.text))),
                }
                k += 1;
                while rest.get(k).is_some_and(|t| t.blank()) {
                    k += 1;
                }
                match rest.get(k) {
                    Some(t) if t.is(",") => k += 1,
                    Some(t) if t.is(")") => break,
                    _ => return Err(self.err(loc, format!("bad parameter list in #define {}", name.text))),
                }
            }
            k += 1;
            params = Some(names);
        }
        let body = trim_spaces(rest.get(k..).unwrap_or(&[])).to_vec();
        self.macros.insert(name.text.to_string(), Rc::new(Macro { params, body }));
        Ok(())
    }

    fn include(&mut self, file: u32, rest: &[PTok], loc: Loc) -> Result<(), SlError> {
        let name: String = match rest.first() {
            Some(t) if t.kind == K::Str && t.text.len() >= 2 && t.text.ends_with('"') => t.text[1..t.text.len() - 1].to_string(),
            Some(t) if t.is("<") => {
                let Some(close) = rest.iter().position(|t| t.is(">")) else {
                    return Err(self.err(loc, "missing '>' in #include"));
                };
                rest[1..close].iter().map(|t| &*t.text).collect()
            }
            _ => return Err(self.err(loc, "#include expects \"file\" or <file>")),
        };
        if self.include_depth >= MAX_INCLUDE_DEPTH {
            return Err(self.err(loc, format!("#include nested too deeply (at \"{name}\")")));
        }
        if self.inclusions >= MAX_INCLUSIONS {
            return Err(self.err(loc, format!("more than {MAX_INCLUSIONS} #includes (at \"{name}\")")));
        }
        self.inclusions += 1;
        let includer = self.files.get(file as usize).cloned().unwrap_or_default();
        let (resolved, text) = match self.resolver.resolve(&name, &includer) {
            Ok(Some(found)) => found,
            Ok(None) => return Err(self.err(loc, format!("cannot find include file \"{name}\""))),
            Err(why) => return Err(self.err(loc, format!("cannot read include file \"{name}\": {why}"))),
        };
        let index = match self.files.iter().position(|f| *f == resolved) {
            Some(i) => i as u32,
            None => {
                self.files.push(resolved);
                (self.files.len() - 1) as u32
            }
        };
        if self.once.contains(&index) {
            return Ok(());
        }
        self.include_depth += 1;
        let result = self.run_file(index, &text);
        self.include_depth -= 1;
        result
    }

    /// Evaluates a `#if`/`#elif` expression.
    fn eval_if(&mut self, rest: &[PTok], loc: Loc) -> Result<i64, SlError> {
        // `defined X` and `defined(X)` first, so the names are not expanded.
        let mut toks = Vec::with_capacity(rest.len());
        let mut i = 0;
        let bare = |k: usize| rest.get(k).filter(|t| !t.blank());
        let next = |k: &mut usize| {
            while rest.get(*k).is_some_and(|t| t.blank()) {
                *k += 1;
            }
        };
        while let Some(t) = rest.get(i) {
            if t.kind == K::Ident && &*t.text == "defined" {
                i += 1;
                next(&mut i);
                let paren = bare(i).is_some_and(|t| t.is("("));
                if paren {
                    i += 1;
                    next(&mut i);
                }
                let Some(id) = bare(i).filter(|t| t.kind == K::Ident) else {
                    return Err(self.err(loc, "'defined' needs a macro name"));
                };
                let value = if self.macros.contains_key(&*id.text) { "1" } else { "0" };
                i += 1;
                if paren {
                    next(&mut i);
                    if !bare(i).is_some_and(|t| t.is(")")) {
                        return Err(self.err(loc, "missing ')' after 'defined'"));
                    }
                    i += 1;
                }
                toks.push(PTok { kind: K::Number, text: value.into(), loc: t.loc });
            } else {
                toks.push(t.clone());
                i += 1;
            }
        }
        let expanded = self.expand_list(&toks, &mut Vec::new(), 0, loc)?;
        let toks: Vec<PTok> = expanded.into_iter().filter(|t| !t.blank()).collect();
        let mut ev = IfEval { toks: &toks, pos: 0, depth: 0 };
        let value = ev.ternary().map_err(|m| self.err(loc, format!("in #if: {m}")))?;
        if let Some(t) = toks.get(ev.pos) {
            return Err(self.err(loc, format!("in #if: unexpected '{}'", t.text)));
        }
        Ok(value)
    }
}

/// Integer expression evaluation for `#if` (C rules: unknown names are 0).
struct IfEval<'a> {
    toks: &'a [PTok],
    pos: usize,
    depth: usize,
}

impl IfEval<'_> {
    fn peek(&self) -> Option<&str> {
        self.toks.get(self.pos).map(|t| &*t.text)
    }

    fn eat(&mut self, p: &str) -> bool {
        if self.toks.get(self.pos).is_some_and(|t| t.is(p)) {
            self.pos += 1;
            true
        } else {
            false
        }
    }

    fn ternary(&mut self) -> Result<i64, String> {
        self.depth += 1;
        if self.depth > MAX_IF_DEPTH {
            return Err("expression nested too deeply".into());
        }
        let c = self.binary(0)?;
        let v = if self.eat("?") {
            let a = self.ternary()?;
            if !self.eat(":") {
                return Err("expected ':'".into());
            }
            let b = self.ternary()?;
            if c != 0 { a } else { b }
        } else {
            c
        };
        self.depth -= 1;
        Ok(v)
    }

    /// Binary operators by precedence level, lowest first.
    fn binary(&mut self, level: usize) -> Result<i64, String> {
        const LEVELS: [&[&str]; 10] = [&["||"], &["&&"], &["|"], &["^"], &["&"], &["==", "!="], &["<", "<=", ">", ">="], &["<<", ">>"], &["+", "-"], &["*", "/", "%"]];
        let Some(ops) = LEVELS.get(level) else { return self.unary() };
        let mut lhs = self.binary(level + 1)?;
        while let Some(op) = self.peek().filter(|p| ops.contains(p) && self.toks.get(self.pos).is_some_and(|t| t.kind == K::Punct)) {
            let op = op.to_string();
            self.pos += 1;
            let rhs = self.binary(level + 1)?;
            lhs = match op.as_str() {
                "||" => i64::from(lhs != 0 || rhs != 0),
                "&&" => i64::from(lhs != 0 && rhs != 0),
                "|" => lhs | rhs,
                "^" => lhs ^ rhs,
                "&" => lhs & rhs,
                "==" => i64::from(lhs == rhs),
                "!=" => i64::from(lhs != rhs),
                "<" => i64::from(lhs < rhs),
                "<=" => i64::from(lhs <= rhs),
                ">" => i64::from(lhs > rhs),
                ">=" => i64::from(lhs >= rhs),
                "<<" => lhs.wrapping_shl(rhs as u32),
                ">>" => lhs.wrapping_shr(rhs as u32),
                "+" => lhs.wrapping_add(rhs),
                "-" => lhs.wrapping_sub(rhs),
                "*" => lhs.wrapping_mul(rhs),
                "/" | "%" if rhs == 0 => return Err("division by zero".into()),
                "/" => lhs.wrapping_div(rhs),
                _ => lhs.wrapping_rem(rhs),
            };
        }
        Ok(lhs)
    }

    fn unary(&mut self) -> Result<i64, String> {
        if self.eat("!") {
            return Ok(i64::from(self.unary_nested()? == 0));
        }
        if self.eat("-") {
            return Ok(self.unary_nested()?.wrapping_neg());
        }
        if self.eat("+") {
            return self.unary_nested();
        }
        if self.eat("~") {
            return Ok(!self.unary_nested()?);
        }
        if self.eat("(") {
            let v = self.ternary()?;
            if !self.eat(")") {
                return Err("expected ')'".into());
            }
            return Ok(v);
        }
        let Some(t) = self.toks.get(self.pos) else { return Err("expression expected".into()) };
        self.pos += 1;
        match t.kind {
            K::Ident => Ok(0),
            K::Number => parse_int(&t.text).ok_or_else(|| format!("'{}' is not an integer", t.text)),
            _ => Err(format!("unexpected '{}'", t.text)),
        }
    }

    fn unary_nested(&mut self) -> Result<i64, String> {
        self.depth += 1;
        if self.depth > MAX_IF_DEPTH {
            return Err("expression nested too deeply".into());
        }
        let v = self.unary();
        self.depth -= 1;
        v
    }
}

/// A C integer literal (decimal, `0x` hex, `0` octal, `u`/`l` suffixes).
fn parse_int(text: &str) -> Option<i64> {
    let t = text.trim_end_matches(['u', 'U', 'l', 'L']);
    let (digits, radix) = if let Some(h) = t.strip_prefix("0x").or_else(|| t.strip_prefix("0X")) {
        (h, 16)
    } else if t.len() > 1 && t.starts_with('0') {
        (&t[1..], 8)
    } else {
        (t, 10)
    };
    u64::from_str_radix(digits, radix).ok().map(|v| v as i64)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mem(files: &[(&str, &str)]) -> MemResolver {
        MemResolver { files: files.iter().map(|(n, t)| (n.to_string(), t.to_string())).collect(), dirs: vec!["inc".into()] }
    }

    fn pp(src: &str) -> Preprocessed {
        match preprocess("main.sl", src, &NoIncludes) {
            Ok(p) => p,
            Err(e) => panic!("{e}"),
        }
    }

    /// The output with runs of whitespace collapsed to one space.
    fn squash(s: &str) -> String {
        s.split_whitespace().collect::<Vec<_>>().join(" ")
    }

    fn loc_of(p: &Preprocessed, needle: &str) -> (String, u32, u32) {
        let off = p.text.find(needle).unwrap_or_else(|| panic!("{needle:?} not in {:?}", p.text));
        let l = p.loc_at(off);
        (p.file_name(l).to_string(), l.line, l.col)
    }

    #[test]
    fn object_and_function_macros() {
        let p = pp("#define PI 3.14\n#define SQ(x) ((x)*(x))\nfloat a = SQ(PI) + SQ(SQ(b));\n");
        assert_eq!(squash(&p.text), "float a = ( ( 3.14 ) * ( 3.14 ) ) + ( ( ( ( b ) * ( b ) ) ) * ( ( ( b ) * ( b ) ) ) ) ;");
    }

    #[test]
    fn nested_expansion_and_no_self_recursion() {
        let p = pp("#define A B + 1\n#define B A * 2\n#define f(x) f(x + 1)\nA; f(f(y));\n");
        // A -> B + 1 -> (A * 2) + 1, and A is not expanded again; f likewise.
        assert_eq!(squash(&p.text), "A * 2 + 1 ; f ( f ( y + 1 ) + 1 ) ;");
    }

    #[test]
    fn function_macro_name_without_parens_and_multiline_call() {
        let p = pp("#define F(a,b) a-b\nF; F(1,\n 2) x\n");
        assert_eq!(squash(&p.text), "F; 1 - 2 x");
    }

    #[test]
    fn continuation_and_stringize_and_undef() {
        let p = pp("#define LONG(a) a + \\\n  2 + #a\nLONG(z)\n#undef LONG\nLONG(z)\n");
        assert_eq!(squash(&p.text), "z + 2 + \"z\" LONG(z)");
    }

    #[test]
    fn dprocedural_macros() {
        let p = pp("#define boxstep(a,b,x) clamp(((x)-(a))/((b)-(a)),0,1)\n#define PULSE(a,b,x) (step((a),(x)) - step((b),(x)))\nv = PULSE(0, boxstep(1,2,s), t);\n");
        assert!(squash(&p.text).contains("step ( ( clamp ( ( ( s ) - ( 1 ) ) / ( ( 2 ) - ( 1 ) ) , 0 , 1 ) ) , ( t ) )"), "{}", p.text);
    }

    #[test]
    fn if_evaluation() {
        let src = "#define V 3\n#if V*2 == 6 && !defined(NOPE) && (1 << 2) > 3 && -1 < 0 && 7 % 4 == 3\nyes1\n#else\nno1\n#endif\n\
                   #if defined NOPE || 0\nno2\n#elif V - 3\nno3\n#elif UNKNOWN_IS_ZERO + 1\nyes2\n#else\nno4\n#endif\n\
                   #ifdef V\nyes3\n#endif\n#ifndef V\nno5\n#endif\n#if 0\n#if 1\nno6\n#else\nno7\n#endif\n#error hidden\n#endif\n#if 1 ? 0 : 1\nno8\n#endif\n";
        assert_eq!(squash(&pp(src).text), "yes1 yes2 yes3");
    }

    #[test]
    fn comments_are_not_directives() {
        let p = pp("// #error a\n/* \n#error b\n*/ x /* #define y z */ y\n\"// not a comment\"\n");
        assert_eq!(squash(&p.text), "x y \"// not a comment\"");
    }

    #[test]
    fn error_and_ignored_directives() {
        let p = pp("#pragma foo\n#line 10 \"x\"\n#frobnicate\n#\nok\n");
        assert_eq!(squash(&p.text), "ok");
        let e = preprocess("m.sl", "a\n  #error stop here\n", &NoIncludes).err();
        assert_eq!(e.map(|e| (e.line, e.col, e.message)), Some((2, 3, "#error stop here".to_string())));
    }

    #[test]
    fn unterminated_if_and_stray_endif() {
        let e = preprocess("m.sl", "x\n#if 1\n#ifdef Q\n#endif\n", &NoIncludes).err();
        assert_eq!(e.map(|e| (e.file, e.line, e.col)), Some(("m.sl".to_string(), 2, 1)));
        let e = preprocess("m.sl", "#endif\n", &NoIncludes).err();
        assert!(e.is_some_and(|e| e.message.contains("without #if")));
        let e = preprocess("m.sl", "#if 1\n#else\n#else\n#endif\n", &NoIncludes).err();
        assert!(e.is_some_and(|e| e.line == 3));
        let e = preprocess("m.sl", "/* open\n\n", &NoIncludes).err();
        assert_eq!(e.map(|e| (e.line, e.col)), Some((1, 1)));
    }

    #[test]
    fn includes_beside_then_dirs() {
        let r = mem(&[
            ("sub/main.sl", "#include \"a.h\"\n#include <b.h>\nmain\n"),
            ("sub/a.h", "#define FROM_A 1\nin_a\n"),
            ("inc/b.h", "#pragma once\nin_b FROM_A\n#include \"b.h\"\n"),
        ]);
        let p = match preprocess("sub/main.sl", "#include \"a.h\"\n#include <b.h>\n#include \"b.h\"\nmain\n", &r) {
            Ok(p) => p,
            Err(e) => panic!("{e}"),
        };
        assert_eq!(squash(&p.text), "in_a in_b 1 main");
        assert_eq!(p.files, vec!["sub/main.sl", "sub/a.h", "inc/b.h"]);
        assert_eq!(loc_of(&p, "in_b"), ("inc/b.h".to_string(), 2, 1));
        assert_eq!(loc_of(&p, "main"), ("sub/main.sl".to_string(), 4, 1));
    }

    #[test]
    fn missing_include_names_file_and_place() {
        let r = mem(&[("a.h", "x\n  #include \"nope.h\"\n")]);
        let e = preprocess("main.sl", "#include \"a.h\"\n", &r).err();
        let e = e.map(|e| e.to_string());
        assert_eq!(e.as_deref(), Some("a.h:2:3: error: cannot find include file \"nope.h\""));
        let r = mem(&[("a.h", "#include \"a.h\"\n")]);
        assert!(preprocess("main.sl", "#include \"a.h\"\n", &r).is_err_and(|e| e.message.contains("too deeply")));
        // Ten includes per level, four levels: bounded in all, not only in depth.
        let (a, b, c, d) = ["b", "c", "d", "e"].map(|n| format!("#include \"{n}.h\"\n").repeat(10)).into();
        let r = mem(&[("a.h", &a), ("b.h", &b), ("c.h", &c), ("d.h", &d), ("e.h", "")]);
        assert!(preprocess("main.sl", "#include \"a.h\"\n", &r).is_err_and(|e| e.message.contains("more than")));
        // An included file may not close its includer's #if, nor leave its own open.
        let r = mem(&[("end.h", "#endif\n"), ("open.h", "#if 1\n")]);
        let e = preprocess("main.sl", "#if 1\n#include \"end.h\"\n#endif\n", &r).err();
        assert_eq!(e.map(|e| (e.file, e.line, e.message)), Some(("end.h".to_string(), 1, "#endif without #if".to_string())));
        let e = preprocess("main.sl", "#include \"open.h\"\n#endif\n", &r).err();
        assert_eq!(e.map(|e| (e.file, e.line)), Some(("open.h".to_string(), 1)));
    }

    #[test]
    fn line_map() {
        let p = pp("#define M(x) (x+1)\n\tab /* c */ cd \\\nef M(q) gh\n");
        assert_eq!(loc_of(&p, "ab"), ("main.sl".to_string(), 2, 2));
        assert_eq!(loc_of(&p, "cd"), ("main.sl".to_string(), 2, 13));
        assert_eq!(loc_of(&p, "ef"), ("main.sl".to_string(), 3, 1));
        // Everything a macro produced maps to its use.
        assert_eq!(loc_of(&p, "q"), ("main.sl".to_string(), 3, 4));
        assert_eq!(loc_of(&p, "gh"), ("main.sl".to_string(), 3, 9));
        // A cursor gives the same answers in order.
        let mut c = p.cursor();
        for (i, _) in p.text.char_indices() {
            assert_eq!(c.loc(i), p.loc_at(i));
        }
    }

    #[test]
    fn many_uses_and_exponential_macros_are_bounded() {
        let mut src = String::from("#define F(a) (a*2)\n");
        for _ in 0..10_000 {
            src.push_str("F(x) ");
        }
        assert_eq!(pp(&src).text.matches('x').count(), 10_000);
        let mut src = String::new();
        for i in 0..40 {
            src.push_str(&format!("#define M{i} M{} M{}\n", i + 1, i + 1));
        }
        src.push_str("M0\n");
        assert!(preprocess("m.sl", &src, &NoIncludes).is_err_and(|e| e.message.contains("too large")));
        let deep = format!("#define f(x) x\n{}1{}\n", "f(".repeat(5000), ")".repeat(5000));
        assert!(preprocess("m.sl", &deep, &NoIncludes).is_err());
    }

    #[test]
    fn defines_option() {
        let p = preprocess_with_defines("m.sl", "#ifdef AQSIS\nV\n#endif\n", &NoIncludes, &[("AQSIS", "1"), ("V", "2")]);
        assert_eq!(p.map(|p| squash(&p.text)).ok().as_deref(), Some("2"));
    }
}
