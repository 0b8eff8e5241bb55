//! The RIB parser: tokens → typed [`Request`]s with located diagnostics, declarations, class-count
//! checks, block nesting, archives (files and inline), confinement of every file access and
//! resource limits.
//!
//! Error policy (RISpec's default error handler): a bad request is reported as a located error
//! and skipped, the parser resynchronises at the next request name and goes on. Fatal problems
//! (I/O on the main file, a limit exceeded, a target abort) end the parse with a [`ParseError`].

use super::cond;
use super::counts::{check_param_counts, class_counts_with_steps};
use super::decl::{DeclTable, type_name};
use super::lexer::{LexError, LexErrorKind, Lexer, Token, TrailingGarbage, is_exact_i32, maybe_gunzip};
use super::limits::{ParseOptions, absolute, is_within, normalize};
use super::request::*;
use super::{Diagnostic, RiTarget, SYNTAX_CODE, Severity, TRUNCATED_CODE, TargetAbort};
use std::collections::HashMap;
use std::io::BufReader;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// A value a number type does not hold exactly, with its line and column.
type InexactAt = (f64, u32, u32);

/// Counters of one parse.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct ParseStats {
    /// Requests forwarded to the target (including replayed archive contents).
    pub requests: u64,
    /// Bytes read (after decompression), over all files.
    pub bytes: u64,
    /// Files opened (the main file and archives).
    pub files: u32,
    /// Archives read (files and inline).
    pub archives: u32,
    /// Error diagnostics emitted.
    pub errors: u32,
    /// Warning diagnostics emitted.
    pub warnings: u32,
}

/// A fatal parse problem.
#[derive(Debug, thiserror::Error)]
pub enum ParseError {
    /// The main file could not be read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A resource limit was exceeded (the located error was also sent as a diagnostic).
    #[error("{loc}: {message}")]
    Limit {
        /// Where.
        loc: SourceLoc,
        /// Which limit.
        message: String,
    },
    /// The main file lies outside the allowed folders.
    #[error("{0}: outside the scene folder")]
    Outside(PathBuf),
    /// The target asked to stop.
    #[error(transparent)]
    Aborted(#[from] TargetAbort),
    /// `ErrorHandler "abort"` was in effect and an error occurred.
    #[error("{0}: parsing aborted by ErrorHandler \"abort\"")]
    ErrorHandlerAbort(SourceLoc),
}

/// A per-request failure while reading arguments.
pub(super) enum Fail {
    /// Reported as an error; the request is skipped.
    Bad { line: u32, col: u32, code: &'static str, msg: String },
    /// A lexer error (fatal ones end the parse).
    Lex(LexError),
}

impl From<LexError> for Fail {
    fn from(e: LexError) -> Self {
        Fail::Lex(e)
    }
}

pub(super) type R<T> = Result<T, Fail>;

/// One open source: a lexer and where it comes from.
pub(super) struct Source<'a> {
    lx: Lexer<'a>,
    file: Arc<str>,
    /// Folder relative archive names are resolved against.
    dir: PathBuf,
}

fn describe(t: Token, text: &str) -> String {
    match t {
        Token::Name => format!("request name {text}"),
        Token::Str => format!("string \"{text}\""),
        Token::Num(v) => format!("number {v}"),
        Token::ArrayOpen => "'['".into(),
        Token::ArrayClose => "']'".into(),
        Token::FloatArray => "a float array".into(),
        Token::Eof => "end of file".into(),
    }
}

impl Source<'_> {
    fn loc(&self, line: u32, col: u32) -> SourceLoc {
        SourceLoc { file: self.file.clone(), line, col }
    }

    fn bad<T>(&self, code: &'static str, msg: String) -> R<T> {
        Err(Fail::Bad { line: self.lx.tok_line, col: self.lx.tok_col, code, msg })
    }

    fn expected<T>(&mut self, what: &str) -> R<T> {
        let t = self.lx.peek()?;
        let found = describe(t, &self.lx.text);
        self.bad(SYNTAX_CODE, format!("expected {what}, found {found}"))
    }

    fn num(&mut self, what: &str) -> R<f64> {
        match self.lx.peek()? {
            Token::Num(v) => {
                self.lx.bump();
                Ok(v)
            }
            Token::ArrayOpen => {
                // Tolerate a one-element array where a number is expected (`Sides [2]`).
                self.lx.bump();
                let mut v = Vec::new();
                self.lx.scan_floats(&mut v)?;
                match v.as_slice() {
                    [x] => Ok(f64::from(*x)),
                    _ => self.bad(SYNTAX_CODE, format!("expected one number for {what}, found an array of {}", v.len())),
                }
            }
            _ => self.expected(&format!("a number ({what})")),
        }
    }

    fn f(&mut self, what: &str) -> R<f32> {
        self.num(what).map(|v| v as f32)
    }

    fn int(&mut self, what: &str) -> R<i32> {
        let v = self.num(what)?;
        if !is_exact_i32(v) {
            return self.bad(SYNTAX_CODE, format!("expected an integer for {what}, found {v}"));
        }
        Ok(v as i32)
    }

    fn string(&mut self, what: &str) -> R<String> {
        match self.lx.peek()? {
            Token::Str => {
                self.lx.bump();
                Ok(self.lx.text.clone())
            }
            Token::ArrayOpen => {
                self.lx.bump();
                let mut v = Vec::new();
                self.lx.scan_strings(&mut v)?;
                match v.pop() {
                    Some(s) if v.is_empty() => Ok(s),
                    _ => self.bad(SYNTAX_CODE, format!("expected one string for {what}")),
                }
            }
            _ => self.expected(&format!("a string ({what})")),
        }
    }

    /// Exactly `N` numbers, bare or in arrays (`Color 1 0 0` and `Color [1 0 0]`).
    pub(super) fn fixed<const N: usize>(&mut self, what: &str) -> R<[f32; N]> {
        let mut out = [0f32; N];
        let mut n = 0;
        let mut tmp = Vec::new();
        while n < N {
            match self.lx.peek()? {
                Token::Num(v) => {
                    self.lx.bump();
                    out[n] = v as f32;
                    n += 1;
                }
                Token::ArrayOpen | Token::FloatArray => {
                    tmp.clear();
                    if self.lx.next_token()? == Token::ArrayOpen {
                        self.lx.scan_floats(&mut tmp)?;
                    } else {
                        tmp.extend_from_slice(&self.lx.floats);
                    }
                    if n + tmp.len() > N {
                        return self.bad(SYNTAX_CODE, format!("expected {N} numbers for {what}, found {}", n + tmp.len()));
                    }
                    out[n..n + tmp.len()].copy_from_slice(&tmp);
                    n += tmp.len();
                }
                _ => {
                    let found = describe(self.lx.peek()?, &self.lx.text);
                    return self.bad(SYNTAX_CODE, format!("expected {N} numbers for {what}, found {n} then {found}"));
                }
            }
        }
        Ok(out)
    }

    fn floats(&mut self, what: &str) -> R<Vec<f32>> {
        self.numbers(what)
    }

    fn ints(&mut self, what: &str) -> R<Vec<i32>> {
        self.numbers(what)
    }

    /// An array of numbers, a binary float array, or a single number, as `T`; a value `T` cannot
    /// hold exactly (a fractional or huge integer) is a syntax error, as in `Format 64.5 48 1`.
    fn numbers<T: RibNumber>(&mut self, what: &str) -> R<Vec<T>> {
        let (v, inexact) = self.numbers_as::<T>(what)?;
        if let Some((x, line, col)) = inexact {
            return Err(Fail::Bad { line, col, code: SYNTAX_CODE, msg: format!("expected {} for {what}, found {x}", T::PLURAL) });
        }
        Ok(v)
    }

    /// [`Self::numbers`], handing back the first value `T` does not hold exactly (with its line
    /// and column) instead of failing.
    fn numbers_as<T: RibNumber>(&mut self, what: &str) -> R<(Vec<T>, Option<InexactAt>)> {
        self.lx.inexact_int = None;
        let mut v = Vec::new();
        match self.lx.peek()? {
            Token::ArrayOpen => {
                self.lx.bump();
                T::scan(&mut self.lx, &mut v)?;
            }
            Token::FloatArray => {
                if let Some(&x) = self.lx.floats.iter().find(|&&f| T::inexact(f64::from(f))) {
                    self.lx.inexact_int = Some((f64::from(x), self.lx.tok_line, self.lx.tok_col));
                }
                self.lx.bump();
                v.extend(self.lx.floats.iter().map(|&f| T::from_f32(f)));
            }
            Token::Num(x) => {
                if T::inexact(x) {
                    self.lx.inexact_int = Some((x, self.lx.tok_line, self.lx.tok_col));
                }
                self.lx.bump();
                v.push(T::from_f64(x));
            }
            _ => return self.expected(&format!("an array of {} ({what})", T::PLURAL)),
        }
        // Growth by doubling may leave up to 2× capacity; parsed scenes keep these arrays.
        v.shrink_to_fit();
        Ok((v, self.lx.inexact_int.take()))
    }

    fn strings(&mut self, what: &str) -> R<Vec<String>> {
        let mut v = Vec::new();
        match self.lx.peek()? {
            Token::ArrayOpen => {
                self.lx.bump();
                self.lx.scan_strings(&mut v)?;
            }
            Token::Str => {
                self.lx.bump();
                v.push(self.lx.text.clone());
            }
            _ => return self.expected(&format!("an array of strings ({what})")),
        }
        Ok(v)
    }

    fn basis(&mut self, what: &str) -> R<BasisSpec> {
        match self.lx.peek()? {
            Token::Str => {
                self.lx.bump();
                Ok(BasisSpec::Named(self.lx.text.to_ascii_lowercase()))
            }
            _ => Ok(BasisSpec::Matrix(self.fixed::<16>(what)?)),
        }
    }

    fn handle(&mut self, what: &str) -> R<LightHandle> {
        match self.lx.peek()? {
            Token::Str => {
                self.lx.bump();
                Ok(LightHandle::Name(self.lx.text.clone()))
            }
            _ => Ok(LightHandle::Int(self.int(what)?)),
        }
    }

    /// True when the next token starts a new request (or the input ends).
    fn at_request_end(&mut self) -> R<bool> {
        Ok(matches!(self.lx.peek()?, Token::Name | Token::Eof))
    }
}

/// Kinds of blocks checked for nesting.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Block {
    Frame,
    World,
    Attribute,
    Transform,
    Solid,
    Object,
    Motion,
    If,
}

impl Block {
    fn begin_name(self) -> &'static str {
        match self {
            Block::Frame => "FrameBegin",
            Block::World => "WorldBegin",
            Block::Attribute => "AttributeBegin",
            Block::Transform => "TransformBegin",
            Block::Solid => "SolidBegin",
            Block::Object => "ObjectBegin",
            Block::Motion => "MotionBegin",
            Block::If => "IfBegin",
        }
    }

    /// The request that closes the block, for blocks the parser may close on the scene's behalf
    /// (conditionals are resolved by the parser itself and have none).
    fn end_request(self) -> Option<Request> {
        Some(match self {
            Block::Frame => Request::FrameEnd,
            Block::World => Request::WorldEnd,
            Block::Attribute => Request::AttributeEnd,
            Block::Transform => Request::TransformEnd,
            Block::Solid => Request::SolidEnd,
            Block::Object => Request::ObjectEnd,
            Block::Motion => Request::MotionEnd,
            Block::If => return None,
        })
    }
}

/// The open blocks, innermost last, with a count per kind: whether a kind is open anywhere is
/// asked at every begin and mismatched end, and a scan of a deep stack each time made broken
/// files (thousands of unclosed blocks) quadratic.
#[derive(Default)]
struct BlockStack {
    open: Vec<OpenBlock>,
    counts: [u32; BLOCK_KINDS],
}

const BLOCK_KINDS: usize = 8;

impl BlockStack {
    fn push(&mut self, b: OpenBlock) {
        self.counts[b.kind as usize] += 1;
        self.open.push(b);
    }
    fn pop(&mut self) -> Option<OpenBlock> {
        let b = self.open.pop()?;
        self.counts[b.kind as usize] -= 1;
        Some(b)
    }
    fn last(&self) -> Option<&OpenBlock> {
        self.open.last()
    }
    fn len(&self) -> usize {
        self.open.len()
    }
    fn contains(&self, kind: Block) -> bool {
        self.counts[kind as usize] > 0
    }
    /// Index of the innermost open block of `kind`.
    fn innermost(&self, kind: Block) -> Option<usize> {
        if !self.contains(kind) {
            return None;
        }
        self.open.iter().rposition(|b| b.kind == kind)
    }
    fn remove(&mut self, at: usize) -> OpenBlock {
        let b = self.open.remove(at);
        self.counts[b.kind as usize] -= 1;
        b
    }
    fn take_all(&mut self) -> Vec<OpenBlock> {
        self.counts = [0; BLOCK_KINDS];
        std::mem::take(&mut self.open)
    }
}

struct OpenBlock {
    kind: Block,
    loc: SourceLoc,
    /// Basis steps to restore when the block closes.
    saved_steps: (i32, i32),
}

/// An inline archive being recorded.
struct Recording {
    name: String,
    /// Where its ArchiveBegin is.
    loc: SourceLoc,
    depth: u32,
    requests: Vec<(Request, SourceLoc)>,
}

/// One open `IfBegin` block.
struct CondBlock {
    loc: SourceLoc,
    /// The current branch's requests are delivered.
    active: bool,
    /// No later branch may be taken (one was, or a condition was malformed).
    done: bool,
    /// `Else` was seen.
    else_seen: bool,
    /// The whole block lies in a branch not taken: nothing in it is evaluated.
    dead: bool,
}

struct MotionState {
    samples: usize,
    seen: usize,
}

/// The parser state shared by all files of one parse.
pub(super) struct Parser<'o, 't> {
    opts: &'o ParseOptions,
    target: &'t mut dyn RiTarget,
    decls: DeclTable,
    stats: ParseStats,
    blocks: BlockStack,
    /// Ends of blocks left open inside the one an end request closes, to forward before it.
    implied_ends: Vec<Request>,
    steps: (i32, i32),
    /// `Option "searchpath" "archive"` entries (already split, `&` expanded).
    archive_path: Vec<String>,
    /// Canonical paths of the files being read (include-cycle detection).
    open_files: Vec<PathBuf>,
    /// Allowed folders, absolute and normalised (canonical when they exist).
    allowed: Vec<PathBuf>,
    inline_archives: HashMap<String, Arc<Vec<(Request, SourceLoc)>>>,
    recording: Vec<Recording>,
    replaying: Vec<String>,
    motion: Option<MotionState>,
    budget: u64,
    abort_on_error: bool,
    abort_at: Option<SourceLoc>,
    auto_light: u32,
    /// Reading the parameters of a shader that is not built in: an undeclared name is typed
    /// by the shader's own declaration (the scene builder reports names it lacks).
    shader_declares: bool,
    pending: Vec<Diagnostic>,
    /// Open conditional blocks, innermost last.
    conds: Vec<CondBlock>,
    /// Option values seen so far, as `category:name` (for `$category:name` in conditions).
    option_values: HashMap<String, ParamValue>,
    /// Option values and frame number saved at each open FrameBegin (restored at FrameEnd).
    frame_saves: Vec<(HashMap<String, ParamValue>, Option<i32>)>,
    /// The enclosing FrameBegin's number (`$Frame`).
    frame: Option<i32>,
    /// Diagnostics handed to the target, and whether a syntax error was among them.
    forwarded: usize,
    syntax_forwarded: bool,
    /// Diagnostics past [`MAX_DIAGNOSTICS`], counted only, and where the last of them was.
    suppressed: usize,
    last_suppressed: Option<SourceLoc>,
}

/// Diagnostics one parse hands on; later ones are counted (see the parser's `diag`).
pub const MAX_DIAGNOSTICS: usize = 1000;

/// The number types RIB arrays are read as (floats, and integers).
trait RibNumber: Sized {
    /// "numbers" or "integers", for messages.
    const PLURAL: &'static str;
    /// True when `x` is not exactly a value of this type.
    fn inexact(x: f64) -> bool;
    fn from_f64(x: f64) -> Self;
    fn from_f32(x: f32) -> Self;
    fn scan(lx: &mut Lexer<'_>, out: &mut Vec<Self>) -> Result<usize, LexError>;
}

impl RibNumber for f32 {
    const PLURAL: &'static str = "numbers";
    fn inexact(_: f64) -> bool {
        false
    }
    fn from_f64(x: f64) -> Self {
        x as f32
    }
    fn from_f32(x: f32) -> Self {
        x
    }
    fn scan(lx: &mut Lexer<'_>, out: &mut Vec<Self>) -> Result<usize, LexError> {
        lx.scan_floats(out)
    }
}

impl RibNumber for i32 {
    const PLURAL: &'static str = "integers";
    fn inexact(x: f64) -> bool {
        !is_exact_i32(x)
    }
    fn from_f64(x: f64) -> Self {
        x as i32
    }
    fn from_f32(x: f32) -> Self {
        x as i32
    }
    fn scan(lx: &mut Lexer<'_>, out: &mut Vec<Self>) -> Result<usize, LexError> {
        lx.scan_ints(out)
    }
}

/// A positional argument type of the vocabulary table: how a field of that type is read.
pub(super) trait Positional: Sized {
    /// Reads one argument; `what` names it in messages.
    fn read(p: &mut Parser<'_, '_>, s: &mut Source<'_>, what: &str) -> R<Self>;
}

/// Implements [`Positional`] by one [`Source`] reader.
macro_rules! positional {
    ($($ty:ty => $read:ident),* $(,)?) => {
        $(impl Positional for $ty {
            fn read(_: &mut Parser<'_, '_>, s: &mut Source<'_>, what: &str) -> R<Self> {
                s.$read(what)
            }
        })*
    };
}

positional!(f32 => f, i32 => int, String => string, Vec<f32> => floats, Vec<i32> => ints, Vec<String> => strings, LightHandle => handle, BasisSpec => basis);

/// An on/off flag, written as an integer.
impl Positional for bool {
    fn read(_: &mut Parser<'_, '_>, s: &mut Source<'_>, what: &str) -> R<Self> {
        Ok(s.int(what)? != 0)
    }
}

/// Exactly `N` numbers, bare or bracketed.
impl<const N: usize> Positional for [f32; N] {
    fn read(_: &mut Parser<'_, '_>, s: &mut Source<'_>, what: &str) -> R<Self> {
        s.fixed::<N>(what)
    }
}

/// The trailing parameter list, with nothing to type undeclared names by.
impl Positional for ParamList {
    fn read(p: &mut Parser<'_, '_>, s: &mut Source<'_>, _: &str) -> R<Self> {
        p.params(s, None, None)
    }
}

fn canonical_or_normal(p: &Path) -> PathBuf {
    std::fs::canonicalize(p).unwrap_or_else(|_| absolute(p))
}

impl<'o, 't> Parser<'o, 't> {
    fn new(opts: &'o ParseOptions, target: &'t mut dyn RiTarget) -> Self {
        // Each allowed folder in both forms: as named (lexical paths are checked against it, so a
        // scene folder reached through a symlink still holds its archives) and canonical
        // (resolved paths are checked against it, so a symlink inside cannot escape).
        let mut allowed = Vec::new();
        for root in std::iter::once(&opts.root).chain(&opts.search_paths) {
            allowed.push(canonical_or_normal(root));
            allowed.push(absolute(root));
        }
        Self {
            opts,
            target,
            decls: DeclTable::new(),
            stats: ParseStats::default(),
            blocks: BlockStack::default(),
            implied_ends: Vec::new(),
            steps: (3, 3),
            archive_path: Vec::new(),
            open_files: Vec::new(),
            allowed,
            inline_archives: HashMap::new(),
            recording: Vec::new(),
            replaying: Vec::new(),
            motion: None,
            budget: opts.limits.max_total_values,
            abort_on_error: false,
            abort_at: None,
            auto_light: 0,
            shader_declares: false,
            pending: Vec::new(),
            conds: Vec::new(),
            option_values: HashMap::new(),
            frame_saves: Vec::new(),
            frame: None,
            forwarded: 0,
            syntax_forwarded: false,
            suppressed: 0,
            last_suppressed: None,
        }
    }

    fn diag(&mut self, severity: Severity, loc: SourceLoc, code: &'static str, message: String) {
        match severity {
            Severity::Error => {
                self.stats.errors += 1;
                if self.abort_on_error && self.abort_at.is_none() {
                    self.abort_at = Some(loc.clone());
                }
            }
            Severity::Warning => self.stats.warnings += 1,
            Severity::Note => {}
        }
        let d = Diagnostic { severity, loc, message, code };
        // Past the cap only the first syntax error still goes out (it decides which frames are
        // trusted); the rest are counted, so a file of junk cannot fill memory with messages.
        if self.forwarded < MAX_DIAGNOSTICS || (d.is_syntax_error() && !self.syntax_forwarded) {
            self.forwarded += 1;
            self.syntax_forwarded |= d.is_syntax_error();
            self.target.diagnostic(d);
        } else {
            self.suppressed += 1;
            self.last_suppressed = Some(d.loc);
        }
    }

    fn error(&mut self, loc: SourceLoc, code: &'static str, message: String) {
        self.diag(Severity::Error, loc, code, message);
    }

    fn warn(&mut self, loc: SourceLoc, code: &'static str, message: String) {
        self.diag(Severity::Warning, loc, code, message);
    }

    fn flush_pending(&mut self) {
        for d in std::mem::take(&mut self.pending) {
            self.diag(d.severity, d.loc, d.code, d.message);
        }
    }

    fn check_abort(&self) -> Result<(), ParseError> {
        match &self.abort_at {
            Some(loc) => Err(ParseError::ErrorHandlerAbort(loc.clone())),
            None => Ok(()),
        }
    }

    /// Parses a whole source, forwarding its requests.
    fn run(&mut self, src: &mut Source<'_>) -> Result<(), ParseError> {
        src.lx.set_budget(self.budget, self.opts.limits.max_total_values);
        let result = self.run_inner(src);
        if src.lx.trailing_garbage.as_ref().is_some_and(|t| t.get()) {
            let loc = src.loc(src.lx.tok_line, src.lx.tok_col);
            self.warn(loc, "trailing-data", "bytes that are not gzip follow the compressed scene; ignored".into());
        }
        self.budget = src.lx.budget;
        self.stats.bytes += src.lx.bytes_consumed();
        self.flush_comments(src);
        result
    }

    fn flush_comments(&mut self, src: &mut Source<'_>) {
        for c in src.lx.comments.drain(..) {
            let loc = SourceLoc { file: src.file.clone(), line: c.line, col: c.col };
            self.target.structure_comment(&c.text, &loc);
        }
    }

    fn fatal_lex(&mut self, src: &Source<'_>, e: LexError) -> ParseError {
        let loc = src.loc(e.line, e.col);
        let (code, message) = match &e.kind {
            // A damaged compressed stream, say: the file is read up to here, like a truncated one.
            LexErrorKind::Io(err) => (TRUNCATED_CODE, format!("reading the file failed here ({err}); nothing after this point is read")),
            LexErrorKind::NotRib(_) => (SYNTAX_CODE, e.kind.to_string()),
            _ => ("limit", e.kind.to_string()),
        };
        self.error(loc.clone(), code, message.clone());
        match e.kind {
            LexErrorKind::Io(source) => ParseError::Io { path: PathBuf::from(&*src.file), source },
            _ => ParseError::Limit { loc, message },
        }
    }

    /// Skips tokens up to the next request name.
    fn resync(&mut self, src: &mut Source<'_>) -> Result<(), ParseError> {
        loop {
            match src.lx.peek() {
                Ok(Token::Name | Token::Eof) => return Ok(()),
                Ok(_) => src.lx.bump(),
                Err(e) if e.is_fatal() => return Err(self.fatal_lex(src, e)),
                Err(_) => {}
            }
        }
    }

    fn run_inner(&mut self, src: &mut Source<'_>) -> Result<(), ParseError> {
        let mut name = String::new();
        loop {
            let tok = match src.lx.peek() {
                Ok(t) => t,
                Err(e) if e.is_fatal() => return Err(self.fatal_lex(src, e)),
                Err(e) => {
                    self.flush_comments(src);
                    self.error(src.loc(e.line, e.col), SYNTAX_CODE, e.kind.to_string());
                    self.check_abort()?;
                    continue;
                }
            };
            self.flush_comments(src);
            let loc = src.loc(src.lx.tok_line, src.lx.tok_col);
            match tok {
                Token::Eof => return Ok(()),
                Token::Name => {
                    name.clear();
                    name.push_str(&src.lx.text);
                    src.lx.bump();
                    let parsed = self.parse_request(src, &name, &loc);
                    match parsed {
                        Ok(req) => {
                            self.budget = src.lx.budget;
                            let dir = src.dir.clone();
                            let r = self.deliver(req, loc, &dir);
                            src.lx.budget = self.budget;
                            // After delivery, so diagnostics come out in source order: the
                            // request's own errors (at its start), then those of its parameters
                            // and of the token after it.
                            self.flush_pending();
                            r?;
                        }
                        Err(Fail::Lex(e)) if e.is_fatal() => {
                            self.flush_pending();
                            return Err(self.fatal_lex(src, e));
                        }
                        Err(Fail::Lex(e)) => {
                            self.flush_pending();
                            self.error(src.loc(e.line, e.col), SYNTAX_CODE, format!("{name}: {}", e.kind));
                            self.resync(src)?;
                        }
                        Err(Fail::Bad { line, col, code, msg }) => {
                            self.flush_pending();
                            // Arguments that ran out (the next request or the end of the file
                            // came instead) are the request's own error: reported where the
                            // request is, not at the next request, often a line further on.
                            let next = src.lx.peek();
                            let ran_out = matches!(next, Ok(Token::Name | Token::Eof)) && (line, col) == (src.lx.tok_line, src.lx.tok_col);
                            let at = if ran_out { loc.clone() } else { src.loc(line, col) };
                            self.error(at, code, format!("{name}: {msg}"));
                            self.resync(src)?;
                        }
                    }
                }
                other => {
                    let found = describe(other, &src.lx.text);
                    self.error(loc, SYNTAX_CODE, format!("expected a request name, found {found}"));
                    src.lx.bump();
                    self.resync(src)?;
                }
            }
            self.check_abort()?;
        }
    }

    /// A shader request's parameter list: undeclared names are left to the shader's own
    /// declarations unless the shader is built in.
    fn shader_params(&mut self, src: &mut Source<'_>, shader: &str, first: Option<(String, SourceLoc)>) -> R<ParamList> {
        use super::support::{LIGHTS, SURFACES};
        self.shader_declares = !SURFACES.contains(&shader) && !LIGHTS.contains(&shader) && shader != "background";
        let params = self.params(src, None, first);
        self.shader_declares = false;
        params
    }

    /// Reads a parameter list up to the next request. `category` is the Option/Attribute name;
    /// `first` a parameter name already read.
    fn params(&mut self, src: &mut Source<'_>, category: Option<&str>, mut first: Option<(String, SourceLoc)>) -> R<ParamList> {
        let mut list = Vec::new();
        loop {
            let (token, loc) = match first.take() {
                Some(f) => f,
                None => match src.lx.peek()? {
                    Token::Str => {
                        let loc = src.loc(src.lx.tok_line, src.lx.tok_col);
                        src.lx.bump();
                        (src.lx.text.clone(), loc)
                    }
                    Token::Name | Token::Eof => break,
                    _ => return src.expected("a parameter name (string)"),
                },
            };
            let (name, decl) = match self.decls.resolve(&token, category) {
                Ok((n, d)) => (n.to_string(), d),
                Err(e) => return Err(Fail::Bad { line: loc.line, col: loc.col, code: "bad-decl", msg: format!("parameter \"{token}\": {e}") }),
            };
            if decl.is_none() && !self.shader_declares {
                self.pending.push(Diagnostic { severity: Severity::Warning, loc: loc.clone(), message: format!("parameter \"{name}\" is not declared"), code: "unknown-param" });
            }
            // A string where the declaration wants numbers is a well-formed value of the wrong
            // type: the parameter is dropped with a located error and the request kept, as
            // wrongly typed shader parameters are (not a syntax error that refuses the file).
            if decl.is_some_and(|d| d.ty != Type::String) && matches!(src.lx.peek()?, Token::Str) {
                let loc = src.loc(src.lx.tok_line, src.lx.tok_col);
                let got = src.strings(&name)?;
                let ty = decl.map(|d| d.ty);
                self.pending.push(Diagnostic {
                    severity: Severity::Error,
                    loc,
                    message: format!(
                        "parameter \"{name}\" is declared {} but given the string \"{}\": parameter ignored",
                        ty.map_or("numeric", type_name),
                        got.first().map(String::as_str).unwrap_or_default()
                    ),
                    code: "param-type",
                });
                continue;
            }
            // Numbers where the declaration wants strings: likewise.
            if decl.is_some_and(|d| d.ty == Type::String) && !matches!(src.lx.peek()?, Token::Str) {
                let loc = src.loc(src.lx.tok_line, src.lx.tok_col);
                match self.untyped_value(src, &name)? {
                    ParamValue::Str(v) => list.push(Param { name, decl, value: ParamValue::Str(v) }),
                    ParamValue::Float(v) if v.is_empty() => list.push(Param { name, decl, value: ParamValue::Str(Vec::new()) }),
                    _ => self.pending.push(Diagnostic {
                        severity: Severity::Error,
                        loc,
                        message: format!("parameter \"{name}\" is declared string but given numbers: parameter ignored"),
                        code: "param-type",
                    }),
                }
                continue;
            }
            let value = match decl.map(|d| d.ty) {
                Some(Type::Integer | Type::Bool) => {
                    let (v, inexact) = src.numbers_as::<i32>(&name)?;
                    if let Some((x, line, col)) = inexact {
                        self.pending.push(Diagnostic {
                            severity: Severity::Error,
                            loc: src.loc(line, col),
                            message: format!("parameter \"{name}\" is declared integer but given {x}: parameter ignored"),
                            code: "param-type",
                        });
                        continue;
                    }
                    ParamValue::Int(v)
                }
                Some(Type::String) => ParamValue::Str(src.strings(&name)?),
                Some(_) => ParamValue::Float(src.floats(&name)?),
                None => self.untyped_value(src, &name)?,
            };
            list.push(Param { name, decl, value });
        }
        Ok(ParamList(list))
    }

    /// The value of an undeclared parameter: strings or numbers by what the file holds.
    fn untyped_value(&mut self, src: &mut Source<'_>, name: &str) -> R<ParamValue> {
        match src.lx.peek()? {
            Token::Str => Ok(ParamValue::Str(src.strings(name)?)),
            Token::ArrayOpen => {
                src.lx.bump();
                match src.lx.peek()? {
                    Token::Str => {
                        let mut v = Vec::new();
                        src.lx.scan_strings(&mut v)?;
                        Ok(ParamValue::Str(v))
                    }
                    Token::ArrayClose => {
                        src.lx.bump();
                        Ok(ParamValue::Float(Vec::new()))
                    }
                    _ => {
                        let mut v = Vec::new();
                        if let Token::Num(x) = src.lx.next_token()? {
                            v.push(x as f32);
                            src.lx.scan_floats(&mut v)?;
                            Ok(ParamValue::Float(v))
                        } else {
                            src.bad(SYNTAX_CODE, format!("bad value for parameter \"{name}\""))
                        }
                    }
                }
            }
            _ => Ok(ParamValue::Float(src.floats(name)?)),
        }
    }

    fn light_args(&mut self, src: &mut Source<'_>) -> R<(String, LightHandle, ParamList)> {
        let name = src.string("shader name")?;
        let handle;
        let mut first = None;
        match src.lx.peek()? {
            Token::Num(_) => handle = src.handle("light handle")?,
            Token::Str => {
                // A string handle (RISpec 3.3) or the first parameter name: it is a parameter
                // when a value follows or when the name is declared.
                let loc = src.loc(src.lx.tok_line, src.lx.tok_col);
                src.lx.bump();
                let s = src.lx.text.clone();
                let value_follows = matches!(src.lx.peek()?, Token::Num(_) | Token::ArrayOpen | Token::FloatArray);
                let declared = matches!(self.decls.resolve(&s, None), Ok((_, Some(_))));
                if value_follows || declared {
                    self.auto_light += 1;
                    handle = LightHandle::Name(format!("__auto_light_{}", self.auto_light));
                    first = Some((s, loc));
                } else {
                    handle = LightHandle::Name(s);
                }
            }
            _ => {
                self.auto_light += 1;
                handle = LightHandle::Name(format!("__auto_light_{}", self.auto_light));
            }
        }
        let params = self.shader_params(src, &name, first)?;
        Ok((name, handle, params))
    }

    fn unknown_args(&mut self, src: &mut Source<'_>) -> R<Vec<Arg>> {
        let mut args = Vec::new();
        loop {
            match src.lx.peek()? {
                Token::Name | Token::Eof => return Ok(args),
                Token::Num(v) => {
                    src.lx.bump();
                    args.push(Arg::Number(v));
                }
                Token::Str => {
                    src.lx.bump();
                    args.push(Arg::Str(src.lx.text.clone()));
                }
                Token::FloatArray => {
                    src.lx.bump();
                    args.push(Arg::Numbers(src.lx.floats.clone()));
                }
                Token::ArrayOpen => match self.untyped_value(src, "argument")? {
                    ParamValue::Str(v) => args.push(Arg::Strings(v)),
                    ParamValue::Float(v) => args.push(Arg::Numbers(v)),
                    ParamValue::Int(v) => args.push(Arg::Numbers(v.into_iter().map(|i| i as f32).collect())),
                },
                Token::ArrayClose => return src.expected("an argument"),
            }
        }
    }

    /// A parameter list whose undeclared names the Option/Attribute/Hider `category` types.
    pub(super) fn category_params(&mut self, s: &mut Source<'_>, category: &str) -> R<ParamList> {
        self.params(s, Some(category), None)
    }

    /// The parameter list of the shader named `shader`.
    pub(super) fn shader_params_of(&mut self, s: &mut Source<'_>, shader: &str) -> R<ParamList> {
        self.shader_params(s, shader, None)
    }

    /// A geometry request's primitive variables (checked against its class counts on delivery).
    pub(super) fn primvars(&mut self, s: &mut Source<'_>) -> R<ParamList> {
        self.params(s, None, None)
    }

    // ---- the requests the vocabulary table reads with a method of their own ----------------

    /// `FrameBegin` with its number optional.
    pub(super) fn frame_begin(&mut self, s: &mut Source<'_>) -> R<Request> {
        Ok(Request::FrameBegin(if s.at_request_end()? { 0 } else { s.int("frame number")? }))
    }

    /// `MotionBegin` times, as one array or several.
    pub(super) fn motion_begin(&mut self, s: &mut Source<'_>) -> R<Request> {
        let mut times = Vec::new();
        while !s.at_request_end()? {
            times.extend(s.floats("times")?);
        }
        Ok(Request::MotionBegin(times))
    }

    /// `DepthOfField` with no arguments turns depth of field off (an infinite f-stop).
    pub(super) fn depth_of_field(&mut self, s: &mut Source<'_>) -> R<Request> {
        if s.at_request_end()? {
            return Ok(Request::DepthOfField { fstop: f32::INFINITY, focal_length: 0.0, focal_distance: 0.0 });
        }
        let [fstop, focal_length, focal_distance] = s.fixed::<3>("DepthOfField")?;
        Ok(Request::DepthOfField { fstop, focal_length, focal_distance })
    }

    pub(super) fn light_source(&mut self, s: &mut Source<'_>) -> R<Request> {
        let (name, handle, params) = self.light_args(s)?;
        Ok(Request::LightSource { name, handle, params })
    }

    pub(super) fn area_light_source(&mut self, s: &mut Source<'_>) -> R<Request> {
        let (name, handle, params) = self.light_args(s)?;
        Ok(Request::AreaLightSource { name, handle, params })
    }

    /// `Rotate angle x y z`: four numbers, the last three the axis.
    pub(super) fn rotate(&mut self, s: &mut Source<'_>) -> R<Request> {
        let [angle, x, y, z] = s.fixed::<4>("Rotate")?;
        Ok(Request::Rotate { angle, axis: [x, y, z] })
    }

    /// `Skew angle dx1 dy1 dz1 dx2 dy2 dz2`: seven numbers.
    pub(super) fn skew(&mut self, s: &mut Source<'_>) -> R<Request> {
        let [angle, a, b, c, d, e, f] = s.fixed::<7>("Skew")?;
        Ok(Request::Skew { angle, d1: [a, b, c], d2: [d, e, f] })
    }

    /// `Hyperboloid x1 y1 z1 x2 y2 z2 thetamax`: seven numbers, then primitive variables.
    pub(super) fn hyperboloid(&mut self, s: &mut Source<'_>) -> R<Request> {
        let [a, b, c, d, e, f, thetamax] = s.fixed::<7>("Hyperboloid")?;
        Ok(Request::Hyperboloid { p1: [a, b, c], p2: [d, e, f], thetamax, params: self.primvars(s)? })
    }

    /// `SubdivisionMesh` with its four tag arrays optional.
    pub(super) fn subdivision_mesh(&mut self, s: &mut Source<'_>) -> R<Request> {
        let scheme = s.string("scheme")?;
        let nverts = s.ints("nvertices")?;
        let verts = s.ints("vertices")?;
        let (mut tags, mut nargs, mut intargs, mut floatargs) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        if matches!(s.lx.peek()?, Token::ArrayOpen) {
            tags = s.strings("tags")?;
            nargs = s.ints("nargs")?;
            intargs = s.ints("intargs")?;
            floatargs = s.floats("floatargs")?;
        }
        Ok(Request::SubdivisionMesh { scheme, nverts, verts, tags, nargs, intargs, floatargs, params: self.primvars(s)? })
    }

    /// The hierarchical form adds string arguments (three counts per tag); no tag the renderer
    /// knows takes strings, so it becomes the plain form with two counts per tag.
    fn hierarchical_subdivision_mesh(&mut self, s: &mut Source<'_>) -> R<Request> {
        let scheme = s.string("scheme")?;
        let nverts = s.ints("nvertices")?;
        let verts = s.ints("vertices")?;
        let tags = s.strings("tags")?;
        let nargs3 = s.ints("nargs")?;
        let intargs = s.ints("intargs")?;
        let floatargs = s.floats("floatargs")?;
        let _stringargs = s.strings("stringargs")?;
        let nargs = nargs3.chunks(3).flat_map(|c| c.iter().take(2).copied()).collect();
        Ok(Request::SubdivisionMesh { scheme, nverts, verts, tags, nargs, intargs, floatargs, params: self.primvars(s)? })
    }

    /// `MakeCubeFaceEnvironment`: six face pictures given one by one.
    pub(super) fn cube_face_environment(&mut self, s: &mut Source<'_>) -> R<Request> {
        let mut faces = Vec::with_capacity(6);
        for face in ["px", "nx", "py", "ny", "pz", "nz"] {
            faces.push(s.string(face)?);
        }
        let texture = s.string("texture")?;
        let fov = s.f("fov")?;
        let filter = s.string("filter")?;
        let (swidth, twidth) = (s.f("swidth")?, s.f("twidth")?);
        Ok(Request::MakeCubeFaceEnvironment { faces, texture, fov, filter, swidth, twidth, params: self.params(s, None, None)? })
    }

    fn parse_request(&mut self, s: &mut Source<'_>, name: &str, loc: &SourceLoc) -> R<Request> {
        let req = super::vocabulary::parse_known(self, s, name, |p, s| {
            if name == "HierarchicalSubdivisionMesh" {
                return p.hierarchical_subdivision_mesh(s);
            }
            p.pending.push(Diagnostic { severity: Severity::Warning, loc: loc.clone(), message: format!("unknown request {name}"), code: "unknown-request" });
            Ok(Request::Unknown { name: name.to_string(), args: p.unknown_args(s)? })
        });
        // Whatever follows a complete request is reported by the main loop (it expects a request
        // name there), so a stray token costs only itself, not the request before it. (The
        // request is handed on as read, not unwrapped and wrapped again: that was a copy.)
        if req.is_ok()
            && let Err(e) = s.lx.peek()
        {
            if e.is_fatal() {
                return Err(Fail::Lex(e));
            }
            self.pending.push(Diagnostic { severity: Severity::Error, loc: s.loc(e.line, e.col), message: e.kind.to_string(), code: SYNTAX_CODE });
        }
        req
    }

    /// Validates a geometry request's parameters against its class counts; false to skip it.
    fn check_geometry(&mut self, req: &mut Request, loc: &SourceLoc) -> bool {
        let Some(params) = req.geometry_params() else { return true };
        // Quadrics and blobbies are defined by their arguments; every other primitive by positions.
        let needs_positions = !(req.is_quadric() || matches!(req, Request::Blobby { .. }));
        let has_pos = params.get("P").is_some() || params.get("Pw").is_some() || (matches!(req, Request::Patch { .. } | Request::PatchMesh { .. }) && params.get("Pz").is_some());
        if needs_positions && !has_pos {
            self.error(loc.clone(), "missing-P", format!("{} has no \"P\" (or \"Pw\") parameter", req.name()));
            return false;
        }
        if let Some(msg) = structure_problem(req) {
            self.error(loc.clone(), "geometry", format!("{}: {msg}", req.name()));
            return false;
        }
        let Some(counts) = class_counts_with_steps(req, self.steps.0, self.steps.1) else { return true };
        let mut bad = check_param_counts(params, &counts);
        if bad.is_empty() {
            return true;
        }
        // Exporters often give a predeclared varying name (typically "st") one value per face
        // corner without declaring it facevarying; accept that with a warning.
        let name = req.name().to_string();
        if let Some(list) = req.geometry_params_mut() {
            bad.retain(|m| {
                let Some(p) = list.0.iter_mut().find(|p| p.name == m.name) else { return true };
                let Some(d) = p.decl else { return true };
                let facevarying = counts.facevarying * d.scalars_per_value();
                let from_table = self.decls.lookup(&p.name, None) == Some(d);
                if from_table && d.class == Class::Varying && p.value.len() == facevarying && facevarying > 0 {
                    p.decl = Some(Decl { class: Class::FaceVarying, ..d });
                    self.pending.push(Diagnostic {
                        severity: Severity::Warning,
                        loc: loc.clone(),
                        message: format!("{name}: \"{}\" has one value per face corner; taken as facevarying (declare it \"facevarying\")", p.name),
                        code: "param-class",
                    });
                    false
                } else {
                    true
                }
            });
        }
        if bad.is_empty() {
            return true;
        }
        for m in bad {
            self.error(loc.clone(), "param-count", format!("{}: parameter \"{}\" has {} values, expected {}", req.name(), m.name, m.got, m.expected));
        }
        false
    }

    /// Handles one parsed (or replayed) request: declarations, recording, nesting, state, then
    /// forwarding to the target and expanding archives.
    fn deliver(&mut self, mut req: Request, loc: SourceLoc, dir: &Path) -> Result<(), ParseError> {
        // Conditionals are resolved here, so only the taken branch reaches the target. Inside an
        // inline archive definition they are recorded as written and evaluated on replay.
        if self.recording.is_empty() && !self.conditional(&req, &loc) {
            return Ok(());
        }
        if let Request::Declare { name, declaration } = &req
            && let Err(e) = self.decls.declare(name, declaration)
        {
            self.error(loc, "bad-decl", format!("Declare \"{name}\": {e}"));
            return Ok(());
        }
        if let Some(rec) = self.recording.last_mut() {
            match &req {
                Request::ArchiveBegin { .. } => rec.depth += 1,
                Request::ArchiveEnd if rec.depth == 0 => {
                    if let Some(rec) = self.recording.pop() {
                        self.inline_archives.insert(rec.name, Arc::new(rec.requests));
                    }
                    return self.forward(req, &loc);
                }
                Request::ArchiveEnd => rec.depth -= 1,
                _ => {}
            }
            if req.is_geometry() && !self.check_geometry(&mut req, &loc) {
                return Ok(());
            }
            if let Some(rec) = self.recording.last_mut() {
                rec.requests.push((req, loc));
            }
            return Ok(());
        }
        if !self.check_nesting(&req, &loc) {
            return Ok(());
        }
        for end in std::mem::take(&mut self.implied_ends) {
            self.forward(end, &loc)?;
        }
        if req.is_geometry() && !self.check_geometry(&mut req, &loc) {
            return Ok(());
        }
        match &req {
            Request::Basis { ustep, vstep, .. } => self.steps = (*ustep, *vstep),
            Request::ErrorHandler(h) => {
                if !matches!(h.as_str(), "ignore" | "print" | "abort") {
                    self.error(loc.clone(), "bad-handler", format!("unknown ErrorHandler \"{h}\" (RISpec's are \"ignore\", \"print\" and \"abort\"); errors go on being printed"));
                }
                self.abort_on_error = h == "abort";
            }
            Request::Option { name, params } => {
                for p in &params.0 {
                    self.option_values.insert(format!("{name}:{}", p.name), p.value.clone());
                }
                if name == "searchpath"
                    && let Some(path) = params.string("archive")
                {
                    let previous = std::mem::take(&mut self.archive_path);
                    // `@` is the renderer's built-in default, which for archives is empty.
                    for part in path.split(':').filter(|p| !p.is_empty() && *p != "@") {
                        if part == "&" {
                            self.archive_path.extend(previous.iter().cloned());
                        } else {
                            self.archive_path.push(part.to_string());
                        }
                    }
                }
            }
            Request::FrameBegin(n) => {
                self.frame_saves.push((self.option_values.clone(), self.frame));
                self.frame = Some(*n);
            }
            Request::FrameEnd => {
                if let Some((values, frame)) = self.frame_saves.pop() {
                    self.option_values = values;
                    self.frame = frame;
                }
            }
            Request::Procedural { kind, .. } if (kind == "RunProgram" || kind == "DynamicLoad") && !self.opts.allow_programs => {
                let how = if kind == "RunProgram" { " (reyes render --allow-run-program, with Option \"reyes\" \"runprogram\" 1 in the scene, allows RunProgram)" } else { "" };
                self.error(loc.clone(), "program", format!("Procedural \"{kind}\" runs a program; refused (programs are not allowed){how}"));
            }
            _ => {}
        }
        if let Some(m) = &mut self.motion
            && !matches!(req, Request::MotionBegin(_) | Request::MotionEnd)
        {
            m.seen += 1;
        }
        match req {
            Request::ArchiveBegin { ref name, .. } => {
                self.recording.push(Recording { name: name.clone(), loc: loc.clone(), depth: 0, requests: Vec::new() });
                self.forward(req, &loc)
            }
            Request::ReadArchive { ref name, .. } => {
                let name = name.clone();
                self.forward(req, &loc)?;
                self.flush_pending();
                self.read_archive(&name, &loc, dir)
            }
            other => self.forward(other, &loc),
        }
    }

    /// Conditional RIB: tracks `IfBegin`/`ElseIf`/`Else`/`IfEnd` (never forwarded) and tells
    /// whether any other request lies in a taken branch.
    fn conditional(&mut self, req: &Request, loc: &SourceLoc) -> bool {
        let live = self.conds.last().is_none_or(|c| c.active);
        let top_is_if = |blocks: &BlockStack| blocks.last().is_some_and(|b| b.kind == Block::If);
        match req {
            Request::IfBegin(expr) => {
                if !live {
                    self.conds.push(CondBlock { loc: loc.clone(), active: false, done: true, else_seen: false, dead: true });
                    return false;
                }
                let taken = self.condition("IfBegin", expr, loc);
                self.blocks.push(OpenBlock { kind: Block::If, loc: loc.clone(), saved_steps: self.steps });
                self.conds.push(CondBlock { loc: loc.clone(), active: taken == Some(true), done: taken != Some(false), else_seen: false, dead: false });
                false
            }
            Request::ElseIf(_) | Request::Else | Request::IfEnd => {
                let name = req.name();
                let Some((dead, done, else_seen, opened_at)) = self.conds.last().map(|c| (c.dead, c.done, c.else_seen, c.loc.clone())) else {
                    let begin = if matches!(req, Request::IfEnd) { "a matching IfBegin" } else { "an IfBegin block" };
                    self.error(loc.clone(), "nesting", format!("{name} without {begin}"));
                    return false;
                };
                if dead {
                    if matches!(req, Request::IfEnd) {
                        self.conds.pop();
                    }
                    return false;
                }
                if !top_is_if(&self.blocks)
                    && let Some(open) = self.blocks.last()
                {
                    let msg = format!("{name} inside {} at {}, which is still open", open.kind.begin_name(), open.loc);
                    self.error(loc.clone(), "nesting", msg);
                }
                match req {
                    Request::IfEnd => {
                        self.conds.pop();
                        // Crossed blocks were reported above; the If block still ends here.
                        if let Some(i) = self.blocks.innermost(Block::If) {
                            self.blocks.remove(i);
                        }
                    }
                    _ if else_seen => {
                        self.error(loc.clone(), "nesting", format!("{name} after Else (block opened at {opened_at}); skipped"));
                        if let Some(top) = self.conds.last_mut() {
                            (top.active, top.done) = (false, true);
                        }
                    }
                    Request::ElseIf(expr) => {
                        let taken = if done { Some(false) } else { self.condition("ElseIf", expr, loc) };
                        if let Some(top) = self.conds.last_mut() {
                            top.active = !top.done && taken == Some(true);
                            top.done |= taken != Some(false);
                        }
                    }
                    _ => {
                        if let Some(top) = self.conds.last_mut() {
                            (top.active, top.done, top.else_seen) = (!top.done, true, true);
                        }
                    }
                }
                false
            }
            _ => live,
        }
    }

    /// Evaluates a condition: `None` (with a located error) when it is malformed.
    fn condition(&mut self, name: &str, expr: &str, loc: &SourceLoc) -> Option<bool> {
        let mut undefined: Vec<String> = Vec::new();
        let (option_values, frame) = (&self.option_values, self.frame);
        let mut lookup = |var: &str, _at: usize| -> Option<cond::Value> {
            let found = match var {
                "Frame" => frame.map(|f| cond::Value::Num(f64::from(f))),
                _ => {
                    let key = var.strip_prefix("Option:").unwrap_or(var);
                    option_values.get(key).and_then(|v| match v {
                        ParamValue::Float(f) => f.first().map(|&x| cond::Value::Num(f64::from(x))),
                        ParamValue::Int(i) => i.first().map(|&x| cond::Value::Num(f64::from(x))),
                        ParamValue::Str(s) => s.first().map(|x| cond::Value::Str(x.clone())),
                    })
                }
            };
            if found.is_none() && !undefined.iter().any(|u| u == var) {
                undefined.push(var.to_string());
            }
            found
        };
        let result = cond::evaluate(expr, &mut lookup);
        for var in undefined {
            let what = if var == "Frame" { "outside a frame block" } else { "not set by an Option" };
            self.warn(loc.clone(), "condition", format!("{name} \"{expr}\": ${var} is {what}: taken as the empty string"));
        }
        match result {
            Ok(b) => Some(b),
            Err(e) => {
                self.error(loc.clone(), "condition", format!("{name} \"{expr}\": {e}; the block is skipped"));
                None
            }
        }
    }

    fn forward(&mut self, req: Request, loc: &SourceLoc) -> Result<(), ParseError> {
        self.stats.requests += 1;
        self.target.request(req, loc)?;
        Ok(())
    }

    /// Checks block structure; false when the request must not be forwarded.
    fn check_nesting(&mut self, req: &Request, loc: &SourceLoc) -> bool {
        let begin = match req {
            Request::FrameBegin(_) => Some(Block::Frame),
            Request::WorldBegin => Some(Block::World),
            Request::AttributeBegin => Some(Block::Attribute),
            Request::TransformBegin => Some(Block::Transform),
            Request::SolidBegin(_) => Some(Block::Solid),
            Request::ObjectBegin(_) => Some(Block::Object),
            Request::MotionBegin(_) => Some(Block::Motion),
            _ => None,
        };
        if let Some(kind) = begin {
            let inside = |k: Block| self.blocks.contains(k);
            let problem = match kind {
                Block::Frame if inside(Block::Frame) || inside(Block::World) => Some("FrameBegin inside a frame or world block"),
                Block::World if inside(Block::World) => Some("WorldBegin inside a world block"),
                Block::Motion if inside(Block::Motion) => Some("MotionBegin inside a motion block"),
                Block::Object if inside(Block::Object) => Some("ObjectBegin inside an object block"),
                _ => None,
            };
            if let Some(p) = problem {
                self.error(loc.clone(), "nesting", p.to_string());
                return false;
            }
            if let Request::MotionBegin(times) = req {
                self.motion = Some(MotionState { samples: times.len(), seen: 0 });
            }
            self.blocks.push(OpenBlock { kind, loc: loc.clone(), saved_steps: self.steps });
            return true;
        }
        let end = match req {
            Request::FrameEnd => Some(Block::Frame),
            Request::WorldEnd => Some(Block::World),
            Request::AttributeEnd => Some(Block::Attribute),
            Request::TransformEnd => Some(Block::Transform),
            Request::SolidEnd => Some(Block::Solid),
            Request::ObjectEnd => Some(Block::Object),
            Request::MotionEnd => Some(Block::Motion),
            Request::ArchiveEnd => {
                self.error(loc.clone(), "nesting", "ArchiveEnd without a matching ArchiveBegin".into());
                return false;
            }
            _ => None,
        };
        let Some(kind) = end else { return true };
        match self.blocks.last() {
            Some(top) if top.kind == kind => {
                if let Some(b) = self.blocks.pop()
                    && kind != Block::Transform
                    && kind != Block::Motion
                {
                    self.steps = b.saved_steps;
                }
                if kind == Block::Motion
                    && let Some(m) = self.motion.take()
                    && m.seen != m.samples
                {
                    self.warn(loc.clone(), "motion", format!("motion block holds {} requests for {} time samples", m.seen, m.samples));
                }
                true
            }
            Some(top) => {
                // An end whose block is open further down (a forgotten AttributeEnd before
                // WorldEnd, say): close the blocks left open inside it, each with an error, so
                // that the frame is still made and nothing already read is lost.
                // (A live IfBegin left open is closed the same way: only live branches get here.)
                // Every kind can be closed this way: conditionals are, and the rest have an end.
                let closable = self.blocks.innermost(kind);
                let Some(at) = closable else {
                    let msg = format!("{} does not match {} at {}", req.name(), top.kind.begin_name(), top.loc);
                    self.error(loc.clone(), "nesting", msg);
                    return false;
                };
                while self.blocks.len() > at + 1 {
                    let Some(b) = self.blocks.pop() else { break };
                    self.error(loc.clone(), "nesting", format!("{} at {} is not closed before {}; closed here", b.kind.begin_name(), b.loc, req.name()));
                    if b.kind != Block::Transform && b.kind != Block::Motion {
                        self.steps = b.saved_steps;
                    }
                    if b.kind == Block::Motion {
                        self.motion = None;
                    }
                    if b.kind == Block::If {
                        self.conds.pop();
                    }
                    self.implied_ends.extend(b.kind.end_request());
                }
                if let Some(b) = self.blocks.pop()
                    && kind != Block::Transform
                    && kind != Block::Motion
                {
                    self.steps = b.saved_steps;
                }
                true
            }
            None => {
                self.error(loc.clone(), "nesting", format!("{} without a matching {}", req.name(), kind.begin_name()));
                false
            }
        }
    }

    /// Expands `ReadArchive name`: an inline archive, or a file found relative to `dir` or on the
    /// archive search path, confined to the allowed folders.
    fn read_archive(&mut self, name: &str, loc: &SourceLoc, dir: &Path) -> Result<(), ParseError> {
        let depth = self.open_files.len() + self.replaying.len();
        if depth > self.opts.limits.max_archive_depth {
            self.error(loc.clone(), "archive-depth", format!("archive \"{name}\" nested deeper than {} levels", self.opts.limits.max_archive_depth));
            return Ok(());
        }
        if let Some(reqs) = self.inline_archives.get(name).cloned() {
            if self.replaying.iter().any(|n| n == name) {
                self.error(loc.clone(), "archive-cycle", format!("archive \"{name}\" reads itself (include cycle)"));
                return Ok(());
            }
            self.stats.archives += 1;
            self.replaying.push(name.to_string());
            let r = reqs.iter().try_for_each(|(req, rloc)| self.deliver(req.clone(), rloc.clone(), dir));
            self.replaying.pop();
            return r;
        }
        let path = match self.resolve_file(name, dir) {
            Ok(p) => p,
            Err(msg) => {
                self.error(loc.clone(), "archive", msg);
                return Ok(());
            }
        };
        if self.open_files.contains(&path) {
            self.error(loc.clone(), "archive-cycle", format!("archive \"{name}\" is already being read (include cycle)"));
            return Ok(());
        }
        let file = match std::fs::File::open(&path) {
            Ok(f) => f,
            Err(e) => {
                self.error(loc.clone(), "archive", format!("cannot open archive \"{name}\": {e}"));
                return Ok(());
            }
        };
        let (reader, trailing_garbage) = match maybe_gunzip(BufReader::new(file)) {
            Ok(r) => r,
            Err(e) => {
                self.error(loc.clone(), "archive", format!("cannot read archive \"{name}\": {e}"));
                return Ok(());
            }
        };
        self.stats.archives += 1;
        self.stats.files += 1;
        self.target.archive_opened(&path, loc);
        let lim = &self.opts.limits;
        let mut src = Source {
            lx: Lexer::new(reader, lim.max_string_len, lim.max_array_len).with_trailing_garbage(trailing_garbage),
            file: Arc::from(path.to_string_lossy().as_ref()),
            dir: path.parent().map(Path::to_path_buf).unwrap_or_default(),
        };
        self.open_files.push(path);
        let r = self.run(&mut src);
        self.open_files.pop();
        match r {
            // An unreadable archive is that request's error, not the whole parse's.
            Err(ParseError::Io { path, source }) => {
                self.error(loc.clone(), "archive", format!("reading archive {}: {source}", path.display()));
                Ok(())
            }
            other => other,
        }
    }

    /// Finds an archive file and checks it lies in an allowed folder. Returns its canonical path
    /// or the message of a located error.
    fn resolve_file(&self, name: &str, dir: &Path) -> Result<PathBuf, String> {
        let given = Path::new(name);
        let mut candidates = Vec::new();
        if given.is_absolute() {
            candidates.push(given.to_path_buf());
        } else {
            candidates.push(dir.join(given));
            let root = &self.opts.root;
            // Renderers resolve archive names from the directory they run in, which for a scene
            // is its folder: archives named relative to the main scene are found from nested ones.
            candidates.push(root.join(given));
            for entry in &self.archive_path {
                let base = Path::new(entry);
                let base = if base.is_absolute() { base.to_path_buf() } else { root.join(base) };
                candidates.push(base.join(given));
            }
            for sp in &self.opts.search_paths {
                candidates.push(sp.join(given));
            }
        }
        let mut refused = None;
        for c in candidates {
            let lexical = absolute(&c);
            if !is_within(&lexical, &self.allowed) {
                refused.get_or_insert(lexical);
                continue;
            }
            if let Ok(canon) = std::fs::canonicalize(&lexical) {
                if !is_within(&canon, &self.allowed) {
                    refused.get_or_insert(canon);
                    continue;
                }
                if canon.is_file() {
                    return Ok(canon);
                }
            }
        }
        match refused {
            Some(p) => Err(format!("archive \"{name}\" refused: {} is outside the scene folder", normalize(&p).display())),
            None => Err(format!("archive \"{name}\" not found")),
        }
    }

    /// Reports blocks left open at the end of the parse.
    /// At the end of the main file: a block still open means the file ends inside it, which a
    /// complete export never does (it was cut short, or an end request is missing). That is a
    /// [`TRUNCATED_CODE`] error: the frames complete before it are kept, and the command fails.
    fn finish(&mut self) {
        self.finish_blocks();
        if self.suppressed > 0 {
            let message = format!("{} more diagnostics not listed (only the first {MAX_DIAGNOSTICS} are)", self.suppressed);
            let loc = self.last_suppressed.take().unwrap_or_else(|| SourceLoc::new("<input>", 0, 0));
            self.target.diagnostic(Diagnostic { severity: Severity::Warning, loc, message, code: "too-many" });
        }
    }

    fn finish_blocks(&mut self) {
        let ends_inside = |what: String| format!("the file ends inside {what}, which is never closed (truncated?)");
        for b in self.blocks.take_all() {
            let msg = ends_inside(b.kind.begin_name().to_string());
            self.error(b.loc, TRUNCATED_CODE, msg);
        }
        // Live IfBegins are among the blocks above; those in branches not taken are not.
        for c in std::mem::take(&mut self.conds).into_iter().filter(|c| c.dead) {
            self.error(c.loc, TRUNCATED_CODE, ends_inside("IfBegin".into()));
        }
        for r in std::mem::take(&mut self.recording) {
            self.error(r.loc, TRUNCATED_CODE, ends_inside(format!("ArchiveBegin \"{}\"", r.name)));
        }
    }
}

/// Structural problems of geometry arguments (index arrays out of range and such).
fn structure_problem(req: &Request) -> Option<String> {
    let n_verts = |v: &[i32]| v.iter().map(|&n| i64::from(n)).sum::<i64>();
    match req {
        Request::PointsPolygons { nverts, verts, .. } => {
            if nverts.iter().any(|&n| n < 3) {
                return Some("a polygon has fewer than 3 vertices".into());
            }
            if n_verts(nverts) != verts.len() as i64 {
                return Some(format!("nverts sums to {} but {} vertex indices are given", n_verts(nverts), verts.len()));
            }
            verts.iter().any(|&v| v < 0).then(|| "negative vertex index".into())
        }
        Request::PointsGeneralPolygons { nloops, nverts, verts, .. } => {
            if n_verts(nloops) != nverts.len() as i64 {
                return Some(format!("nloops sums to {} but {} loops are given", n_verts(nloops), nverts.len()));
            }
            if n_verts(nverts) != verts.len() as i64 {
                return Some(format!("nverts sums to {} but {} vertex indices are given", n_verts(nverts), verts.len()));
            }
            verts.iter().any(|&v| v < 0).then(|| "negative vertex index".into())
        }
        Request::SubdivisionMesh { nverts, verts, .. } => {
            if n_verts(nverts) != verts.len() as i64 {
                return Some(format!("nvertices sums to {} but {} vertex indices are given", n_verts(nverts), verts.len()));
            }
            verts.iter().any(|&v| v < 0).then(|| "negative vertex index".into())
        }
        Request::Polygon { params } => {
            let n = super::counts::position_count(params)?;
            (n < 3).then(|| format!("a polygon needs at least 3 vertices, P holds {n}"))
        }
        Request::GeneralPolygon { nverts, params } => {
            if nverts.first().is_some_and(|&n| n < 3) {
                return Some("a polygon's outer loop has fewer than 3 vertices".into());
            }
            let n = super::counts::position_count(params)? as i64;
            (n_verts(nverts) != n).then(|| format!("nverts sums to {} but P holds {n} points", n_verts(nverts)))
        }
        Request::PatchMesh { kind, nu, nv, .. } => {
            let min = if kind == "bicubic" { 4 } else { 2 };
            (*nu < min || *nv < min).then(|| format!("{kind} patch mesh needs at least {min}×{min} points, got {nu}×{nv}"))
        }
        Request::NuPatch { nu, uorder, uknot, nv, vorder, vknot, .. } => {
            if uknot.len() as i64 != i64::from(*nu) + i64::from(*uorder) || vknot.len() as i64 != i64::from(*nv) + i64::from(*vorder) {
                return Some("knot vector length is not n + order".into());
            }
            (*uorder < 1 || *vorder < 1 || nu < uorder || nv < vorder).then(|| "order larger than the number of control points".into())
        }
        _ => None,
    }
}

fn run_main(parser: &mut Parser<'_, '_>, name: &str, (reader, trailing): (Box<dyn std::io::Read + '_>, Option<TrailingGarbage>), dir: PathBuf) -> Result<(), ParseError> {
    let lim = &parser.opts.limits;
    let mut src = Source { lx: Lexer::new(reader, lim.max_string_len, lim.max_array_len).with_trailing_garbage(trailing), file: Arc::from(name), dir };
    parser.stats.files += 1;
    let r = match parser.run(&mut src) {
        // Reported where it happened as a truncation: the frames complete before it are kept.
        Err(ParseError::Io { .. }) => Ok(()),
        r => r,
    };
    parser.finish();
    r
}

/// Parses a RIB file (ASCII, binary or gzip-compressed), forwarding every request to `target`.
pub fn parse_file(path: &Path, opts: &ParseOptions, target: &mut dyn RiTarget) -> Result<ParseStats, ParseError> {
    let mut parser = Parser::new(opts, target);
    let canon = std::fs::canonicalize(path).map_err(|source| ParseError::Io { path: path.to_path_buf(), source })?;
    if !is_within(&canon, &parser.allowed) {
        // The file named is the scene, wherever a link to it leads: its real folder is the
        // scene's folder too (archives beside it are read from there).
        if !is_within(&absolute(path), &parser.allowed) {
            return Err(ParseError::Outside(path.to_path_buf()));
        }
        parser.allowed.extend(canon.parent().map(Path::to_path_buf));
    }
    let file = std::fs::File::open(&canon).map_err(|source| ParseError::Io { path: path.to_path_buf(), source })?;
    let reader = maybe_gunzip(BufReader::new(file)).map_err(|source| ParseError::Io { path: path.to_path_buf(), source })?;
    parser.open_files.push(canon.clone());
    let dir = canon.parent().map(Path::to_path_buf).unwrap_or_default();
    run_main(&mut parser, &path.to_string_lossy(), reader, dir)?;
    Ok(parser.stats)
}

/// Parses RIB held in memory (ASCII, binary or gzip). `name` labels locations; archives are
/// resolved relative to `opts.root`.
pub fn parse_bytes(name: &str, bytes: &[u8], opts: &ParseOptions, target: &mut dyn RiTarget) -> Result<ParseStats, ParseError> {
    let mut parser = Parser::new(opts, target);
    let reader = maybe_gunzip(bytes).map_err(|source| ParseError::Io { path: PathBuf::from(name), source })?;
    run_main(&mut parser, name, reader, opts.root.clone())?;
    Ok(parser.stats)
}

/// Reads an archive file into `target` on its own (for targets that expand
/// `Procedural "DelayedReadArchive"` lazily). The path must lie under `opts.root` or a search
/// path; relative paths are taken from `opts.root`.
pub fn read_archive_into(path: &Path, opts: &ParseOptions, target: &mut dyn RiTarget) -> Result<ParseStats, ParseError> {
    let full = if path.is_absolute() { path.to_path_buf() } else { opts.root.join(path) };
    let lexical = absolute(&full);
    let parser = Parser::new(opts, target);
    if !is_within(&lexical, &parser.allowed) {
        return Err(ParseError::Outside(path.to_path_buf()));
    }
    drop(parser);
    parse_file(&full, opts, target)
}

/// Reads the one request `bytes` hold (ASCII or binary) as the parser reads any request's
/// arguments, without delivering it (no nesting or class-count checks); any diagnostic or
/// anything left over is an error.
#[cfg(test)]
pub(super) fn parse_one(bytes: &[u8]) -> Result<Request, String> {
    struct Nothing;
    impl RiTarget for Nothing {
        fn request(&mut self, _: Request, _: &SourceLoc) -> Result<(), TargetAbort> {
            Ok(())
        }
    }
    let opts = ParseOptions::for_scene(Path::new("t.rib"));
    let mut target = Nothing;
    let mut parser = Parser::new(&opts, &mut target);
    let lim = &opts.limits;
    let mut src = Source { lx: Lexer::new(Box::new(bytes), lim.max_string_len, lim.max_array_len), file: Arc::from("t.rib"), dir: PathBuf::new() };
    let loc = src.loc(1, 1);
    if src.lx.next_token().map_err(|e| e.kind.to_string())? != Token::Name {
        return Err("no request name".into());
    }
    let name = src.lx.text.clone();
    let req = parser.parse_request(&mut src, &name, &loc).map_err(|f| match f {
        Fail::Bad { msg, .. } => msg,
        Fail::Lex(e) => e.kind.to_string(),
    })?;
    match (src.lx.peek(), parser.pending.first()) {
        (_, Some(d)) => Err(d.message.clone()),
        (Ok(Token::Eof), None) => Ok(req),
        (other, None) => Err(format!("left over after {name}: {other:?}")),
    }
}
