//! The RIB front end: lexer (ASCII, gzip, binary), parser, declarations, archives, the
//! [`RiTarget`] trait that receives every RI call with its source location, and a RIB writer.
//!
//! Entry points: [`parse_file`] and [`parse_bytes`]. Parsing streams: the lexer reads from a
//! `BufRead`, so a large RIB is never held in memory whole.

pub mod check;
pub mod cond;
pub mod counts;
pub mod decl;
pub mod lexer;
pub mod limits;
pub mod parser;
pub mod request;
pub mod support;
pub mod vocabulary;
pub mod writer;

#[cfg(test)]
mod tests;

pub use counts::{ClassCounts, class_counts, class_counts_with_steps};
pub use limits::{Limits, ParseOptions};
pub use parser::{ParseError, ParseStats, parse_bytes, parse_file, read_archive_into};
pub use request::*;
pub use writer::{BinaryRibWriter, RibWriter};

use serde::{Deserialize, Serialize};

/// How bad a diagnostic is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub enum Severity {
    /// Informational (e.g. "a framebuffer display shows nothing: there is no window").
    Note,
    /// Suspicious but renderable (unknown parameter, unsupported request).
    Warning,
    /// The request was wrong and was skipped (or parsing stopped).
    Error,
}

/// A located message from the front end or a target.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Diagnostic {
    /// How bad.
    pub severity: Severity,
    /// Where.
    pub loc: SourceLoc,
    /// What, in words for the user.
    pub message: String,
    /// A stable short code for tests and JSON output (e.g. `"unsupported"`, `"param-count"`).
    pub code: &'static str,
}

/// The code of the parser's diagnostics for malformed input: a request it could not read, so
/// that where it ends and the next begins had to be guessed.
pub const SYNTAX_CODE: &str = "syntax";

/// The code of the parser's error for a file that ends inside an open block: it was cut short
/// (or an end request is missing). Like a syntax error, nothing after the last complete frame
/// can be trusted.
pub const TRUNCATED_CODE: &str = "truncated";

impl Diagnostic {
    /// The input itself is malformed here ([`SYNTAX_CODE`], [`TRUNCATED_CODE`]), not merely a
    /// request that cannot be used: what follows it may have been misread.
    pub fn is_syntax_error(&self) -> bool {
        self.severity == Severity::Error && (self.code == SYNTAX_CODE || self.code == TRUNCATED_CODE)
    }
}

impl std::fmt::Display for Diagnostic {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let sev = match self.severity {
            Severity::Note => "note",
            Severity::Warning => "warning",
            Severity::Error => "error",
        };
        write!(f, "{}: {}: {}", self.loc, sev, self.message)
    }
}

/// Receives each RI call the parser reads, with its source location.
///
/// The renderer's scene builder, the farm master, the [`RibWriter`] and the
/// checker are targets. A target returns `Err` only to abort parsing altogether (a fatal error);
/// per-request problems are reported through [`RiTarget::diagnostic`] and parsing goes on, as
/// RISpec's default error handler does.
pub trait RiTarget {
    /// One request, in file order.
    fn request(&mut self, req: Request, loc: &SourceLoc) -> Result<(), TargetAbort>;
    /// A diagnostic from the front end (the default drops it).
    fn diagnostic(&mut self, diag: Diagnostic) {
        let _ = diag;
    }
    /// A `##` structure comment (text after the `##`), kept as metadata.
    fn structure_comment(&mut self, text: &str, loc: &SourceLoc) {
        let _ = (text, loc);
    }
    /// An archive file the parser resolved (inside the allowed folders) and opened for
    /// `ReadArchive` at `loc`; `path` is canonical. Lets a client upload exactly what the
    /// master's parser will read.
    fn archive_opened(&mut self, path: &std::path::Path, loc: &SourceLoc) {
        let _ = (path, loc);
    }
}

/// A target's request to stop parsing, with the reason.
#[derive(Clone, Debug, thiserror::Error, PartialEq)]
#[error("{loc}: {message}")]
pub struct TargetAbort {
    /// Where the target gave up.
    pub loc: SourceLoc,
    /// Why.
    pub message: String,
}
