//! Streaming RIB lexer: ASCII RIB and the binary encoding of RISpec 3.2 appendix C, mixed freely
//! (binary tokens are the bytes ≥ 0x80), over any [`Read`] source.
//!
//! The lexer owns a fixed read buffer, so memory stays bounded however large the file. Names and
//! strings are handed out through one reused scratch [`Lexer::text`]; numbers never allocate, and
//! numeric arrays are scanned straight into the caller's `Vec` ([`Lexer::scan_floats`],
//! [`Lexer::scan_ints`]).

use std::collections::HashMap;
use std::io::Read;

/// Size of the read buffer.
const BUF_SIZE: usize = 1 << 16;
/// A number token is parsed in place when this many bytes are buffered (else via a slow path).
const NUMBER_LOOKAHEAD: usize = 128;

/// One token. Text of [`Token::Name`] and [`Token::Str`] is in [`Lexer::text`]; the values of a
/// [`Token::FloatArray`] (binary encoding only) are in [`Lexer::floats`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Token {
    /// A bare word: a request name.
    Name,
    /// A quoted (or binary-encoded) string.
    Str,
    /// A number.
    Num(f64),
    /// `[`
    ArrayOpen,
    /// `]`
    ArrayClose,
    /// A binary-encoded float array.
    FloatArray,
    /// End of input.
    Eof,
}

/// What went wrong while lexing.
#[derive(Debug, thiserror::Error)]
pub enum LexErrorKind {
    /// Reading the source failed (fatal).
    #[error("read error: {0}")]
    Io(#[from] std::io::Error),
    /// A byte that starts no token.
    #[error("unexpected character {0:?}")]
    BadChar(char),
    /// A string reached the end of the input.
    #[error("unterminated string")]
    UnterminatedString,
    /// A malformed number.
    #[error("malformed number")]
    BadNumber,
    /// A binary token that is reserved or malformed.
    #[error("bad binary RIB token: {0}")]
    BadBinary(String),
    /// A string longer than the configured limit (fatal).
    #[error("string longer than the limit of {0} bytes")]
    StringTooLong(usize),
    /// An array longer than the configured limit (fatal).
    #[error("array longer than the limit of {0} values")]
    ArrayTooLong(usize),
    /// Something other than a number inside a numeric array.
    #[error("expected a number or ']' in a numeric array")]
    NotANumber,
    /// The whole parse read more values than the configured total (fatal).
    #[error("the scene holds more than the limit of {0} values in total")]
    TotalTooLarge(u64),
    /// Something other than a string inside a string array.
    #[error("expected a string or ']' in a string array")]
    NotAString,
    /// The input starts with the signature of another file format (fatal).
    #[error("this is {0}, not a RIB file")]
    NotRib(&'static str),
}

/// A lexing error with the position where it occurred.
#[derive(Debug, thiserror::Error)]
#[error("{kind}")]
pub struct LexError {
    /// What.
    pub kind: LexErrorKind,
    /// 1-based line.
    pub line: u32,
    /// 1-based column.
    pub col: u32,
}

impl LexError {
    /// True for errors after which lexing cannot sensibly go on (I/O, limits).
    pub fn is_fatal(&self) -> bool {
        matches!(self.kind, LexErrorKind::Io(_) | LexErrorKind::StringTooLong(_) | LexErrorKind::ArrayTooLong(_) | LexErrorKind::TotalTooLarge(_) | LexErrorKind::NotRib(_))
    }
}

/// A `##` structure comment waiting to be delivered: text and position.
#[derive(Clone, Debug, PartialEq)]
pub struct PendingComment {
    /// Text after the `##`.
    pub text: String,
    /// 1-based line.
    pub line: u32,
    /// 1-based column.
    pub col: u32,
}

/// The streaming lexer.
pub struct Lexer<'a> {
    src: Box<dyn Read + 'a>,
    buf: Box<[u8]>,
    pos: usize,
    end: usize,
    eof: bool,
    line: u32,
    col: u32,
    /// Line where the last token returned by [`Lexer::peek`] starts.
    pub tok_line: u32,
    /// Column where the last token returned by [`Lexer::peek`] starts.
    pub tok_col: u32,
    /// Text of the current Name/Str token.
    pub text: String,
    /// Values of the current binary FloatArray token.
    pub floats: Vec<f32>,
    peeked: Option<Token>,
    bytes: Vec<u8>,
    defined_requests: HashMap<u8, String>,
    defined_strings: HashMap<u32, String>,
    /// `##` comments seen and not yet taken by the parser.
    pub comments: Vec<PendingComment>,
    max_string_len: usize,
    max_array_len: usize,
    consumed: u64,
    /// Values (floats, ints, string bytes) this parse may still read; see
    /// [`Limits::max_total_values`](super::Limits::max_total_values).
    pub budget: u64,
    budget_total: u64,
    /// The first value [`Lexer::scan_ints`] had to truncate (not integral, or outside i32),
    /// with its line and column; the reader decides whether that is an error.
    pub inexact_int: Option<(f64, u32, u32)>,
    /// The start of the input has been looked at (see [`Lexer::sniff`]).
    sniffed: bool,
    /// Set when a gzip input ended in bytes that are not gzip (see [`maybe_gunzip`]).
    pub trailing_garbage: Option<TrailingGarbage>,
}

fn is_number_start(b: u8) -> bool {
    b.is_ascii_digit() || b == b'-' || b == b'+' || b == b'.'
}

/// Powers of ten exactly representable in f32.
const POW10_F32: [f32; 11] = [1.0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9, 1e10];

/// Fast path for the short plain decimals that dominate RIB geometry (`-0.0378297`, `2.4`, `7`):
/// when the digits form an integer below 2^24 and at most 10 of them follow the point, both the
/// mantissa and the power of ten are exact in f32, so one IEEE division is correctly rounded
/// (Clinger's fast path). Returns the value and the bytes used, or `None` to defer to the
/// general parser (exponents, long mantissas, a number running to the end of `s`).
#[inline]
fn fast_decimal(s: &[u8]) -> Option<(f32, usize)> {
    let mut i = 0;
    let neg = match s.first()? {
        b'-' => {
            i = 1;
            true
        }
        b'+' => {
            i = 1;
            false
        }
        _ => false,
    };
    let mut mantissa: u32 = 0;
    let mut digits = 0;
    let mut frac_digits = 0usize;
    let mut seen_point = false;
    while i < s.len() {
        let c = s[i];
        if c.is_ascii_digit() {
            mantissa = mantissa.checked_mul(10)?.checked_add(u32::from(c - b'0'))?;
            digits += 1;
            if seen_point {
                frac_digits += 1;
            }
        } else if c == b'.' && !seen_point {
            seen_point = true;
        } else {
            break;
        }
        i += 1;
    }
    // The number must end before the buffer does, and not continue as an exponent.
    let next = *s.get(i)?;
    if digits == 0 || next == b'e' || next == b'E' || mantissa >= 1 << 24 || frac_digits > 10 {
        return None;
    }
    let v = mantissa as f32 / POW10_F32[frac_digits];
    Some((if neg { -v } else { v }, i))
}

fn is_name_byte(b: u8) -> bool {
    b.is_ascii_alphanumeric() || b == b'_' || b == b':'
}

impl<'a> Lexer<'a> {
    /// A lexer over `src` (already decompressed) with string/array length limits.
    pub fn new(src: Box<dyn Read + 'a>, max_string_len: usize, max_array_len: usize) -> Self {
        Self {
            src,
            buf: vec![0u8; BUF_SIZE].into_boxed_slice(),
            pos: 0,
            end: 0,
            eof: false,
            line: 1,
            col: 1,
            tok_line: 1,
            tok_col: 1,
            text: String::new(),
            floats: Vec::new(),
            peeked: None,
            bytes: Vec::new(),
            defined_requests: HashMap::new(),
            defined_strings: HashMap::new(),
            comments: Vec::new(),
            max_string_len,
            max_array_len,
            consumed: 0,
            budget: u64::MAX,
            budget_total: u64::MAX,
            inexact_int: None,
            sniffed: false,
            trailing_garbage: None,
        }
    }

    /// The flag a gzip input sets when it ends in bytes that are not gzip ([`maybe_gunzip`]).
    pub fn with_trailing_garbage(mut self, flag: Option<TrailingGarbage>) -> Self {
        self.trailing_garbage = flag;
        self
    }

    /// Sets the value budget (remaining, and the configured total for messages).
    pub fn set_budget(&mut self, remaining: u64, total: u64) {
        self.budget = remaining;
        self.budget_total = total;
    }

    #[inline]
    fn charge(&mut self, n: u64) -> Result<(), LexError> {
        match self.budget.checked_sub(n) {
            Some(b) => {
                self.budget = b;
                Ok(())
            }
            None => Err(self.err_here(LexErrorKind::TotalTooLarge(self.budget_total))),
        }
    }

    /// Bytes consumed from the (decompressed) source so far.
    pub fn bytes_consumed(&self) -> u64 {
        self.consumed + self.pos as u64
    }

    /// Current position (line, column) of the next unread byte.
    pub fn position(&self) -> (u32, u32) {
        (self.line, self.col)
    }

    fn err(&self, kind: LexErrorKind) -> LexError {
        LexError { kind, line: self.tok_line, col: self.tok_col }
    }

    fn err_here(&self, kind: LexErrorKind) -> LexError {
        LexError { kind, line: self.line, col: self.col }
    }

    /// Makes at least `n` bytes available after `pos` unless the source ends first.
    /// Returns the number available.
    fn ensure(&mut self, n: usize) -> Result<usize, LexError> {
        while self.end - self.pos < n && !self.eof {
            if self.pos > 0 {
                self.buf.copy_within(self.pos..self.end, 0);
                self.consumed += self.pos as u64;
                self.end -= self.pos;
                self.pos = 0;
            }
            match self.src.read(&mut self.buf[self.end..]) {
                Ok(0) => self.eof = true,
                Ok(k) => self.end += k,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) => return Err(self.err_here(LexErrorKind::Io(e))),
            }
        }
        Ok(self.end - self.pos)
    }

    #[inline]
    fn peek_byte(&mut self) -> Result<Option<u8>, LexError> {
        if self.pos < self.end {
            return Ok(Some(self.buf[self.pos]));
        }
        if self.ensure(1)? == 0 { Ok(None) } else { Ok(Some(self.buf[self.pos])) }
    }

    /// Consumes one byte, tracking line and column.
    #[inline]
    fn advance(&mut self, b: u8) {
        self.pos += 1;
        if b == b'\n' {
            self.line += 1;
            self.col = 1;
        } else {
            self.col += 1;
        }
    }

    /// Reads one raw byte of a binary payload (positions move by column only).
    fn raw_byte(&mut self) -> Result<u8, LexError> {
        match self.peek_byte()? {
            Some(b) => {
                self.pos += 1;
                self.col += 1;
                Ok(b)
            }
            None => Err(self.err(LexErrorKind::BadBinary("input ends inside a binary token".into()))),
        }
    }

    fn raw_uint(&mut self, nbytes: usize) -> Result<u32, LexError> {
        let mut v: u32 = 0;
        for _ in 0..nbytes {
            v = (v << 8) | u32::from(self.raw_byte()?);
        }
        Ok(v)
    }

    /// Skips whitespace and comments, queueing `##` structure comments.
    fn skip_space(&mut self) -> Result<(), LexError> {
        loop {
            let Some(b) = self.peek_byte()? else { return Ok(()) };
            match b {
                b' ' | b'\t' | b'\r' | b'\n' | 0x0c | 0 => self.advance(b),
                b'#' => {
                    let (line, col) = (self.line, self.col);
                    self.advance(b);
                    let structure = self.peek_byte()? == Some(b'#');
                    if structure {
                        self.advance(b'#');
                    }
                    self.bytes.clear();
                    while let Some(c) = self.peek_byte()? {
                        if c == b'\n' {
                            break;
                        }
                        self.advance(c);
                        // Structure comments are metadata: keep at most a string's worth.
                        if structure && self.bytes.len() < self.max_string_len {
                            self.bytes.push(c);
                        }
                    }
                    if structure {
                        let text = String::from_utf8_lossy(&self.bytes).trim_end_matches('\r').to_string();
                        self.comments.push(PendingComment { text, line, col });
                    }
                }
                _ => return Ok(()),
            }
        }
    }

    /// The next token, without consuming it.
    pub fn peek(&mut self) -> Result<Token, LexError> {
        if let Some(t) = self.peeked {
            return Ok(t);
        }
        let t = self.lex()?;
        self.peeked = Some(t);
        Ok(t)
    }

    /// Consumes the peeked token.
    pub fn bump(&mut self) {
        self.peeked = None;
    }

    /// The next token, consumed.
    pub fn next_token(&mut self) -> Result<Token, LexError> {
        let t = self.peek()?;
        self.peeked = None;
        Ok(t)
    }

    /// At the start of the input: skips a UTF-8 byte-order mark (which editors add, and whose
    /// bytes would otherwise read as reserved binary codes), and refuses files that are plainly
    /// something else, by their signature, rather than decoding them as binary RIB.
    fn sniff(&mut self) -> Result<(), LexError> {
        self.sniffed = true;
        let n = self.ensure(8)?;
        let head = &self.buf[self.pos..self.pos + n];
        if head.starts_with(b"\xef\xbb\xbf") {
            self.pos += 3;
            return Ok(());
        }
        const SIGNATURES: [(&[u8], &str); 9] = [
            (b"\x89PNG\r\n\x1a\n", "a PNG image"),
            (b"II*\0", "a TIFF image"),
            (b"MM\0*", "a TIFF image"),
            (b"\xff\xd8\xff", "a JPEG image"),
            (b"\x76\x2f\x31\x01", "an OpenEXR image"),
            (b"PK\x03\x04", "a ZIP archive"),
            (b"\x7fELF", "a program (ELF)"),
            (b"%PDF", "a PDF document"),
            (b"BZh", "a bzip2 file (only gzip is read)"),
        ];
        match SIGNATURES.iter().find(|(sig, _)| head.starts_with(sig)) {
            Some((_, what)) => Err(self.err_here(LexErrorKind::NotRib(what))),
            None => Ok(()),
        }
    }

    fn lex(&mut self) -> Result<Token, LexError> {
        if !self.sniffed {
            self.sniff()?;
        }
        loop {
            self.skip_space()?;
            self.tok_line = self.line;
            self.tok_col = self.col;
            let Some(b) = self.peek_byte()? else { return Ok(Token::Eof) };
            match b {
                b'[' => {
                    self.advance(b);
                    return Ok(Token::ArrayOpen);
                }
                b']' => {
                    self.advance(b);
                    return Ok(Token::ArrayClose);
                }
                b'"' => {
                    self.lex_string()?;
                    return Ok(Token::Str);
                }
                _ if is_number_start(b) => return Ok(Token::Num(self.lex_number()?)),
                _ if b.is_ascii_alphabetic() || b == b'_' => {
                    self.text.clear();
                    while let Some(c) = self.peek_byte()? {
                        if !is_name_byte(c) {
                            break;
                        }
                        self.advance(c);
                        self.text.push(c as char);
                        if self.text.len() > self.max_string_len {
                            return Err(self.err(LexErrorKind::StringTooLong(self.max_string_len)));
                        }
                    }
                    return Ok(Token::Name);
                }
                0x80.. => {
                    if let Some(t) = self.lex_binary()? {
                        return Ok(t);
                    }
                }
                _ => {
                    self.advance(b);
                    return Err(self.err(LexErrorKind::BadChar(b as char)));
                }
            }
        }
    }

    /// Parses an ASCII number at the current position as f64.
    fn lex_number(&mut self) -> Result<f64, LexError> {
        let avail = self.ensure(NUMBER_LOOKAHEAD)?;
        let slice = &self.buf[self.pos..self.pos + avail];
        match fast_float2::parse_partial::<f64, _>(slice) {
            Ok((v, n)) if n < avail || self.eof => {
                if !slice[..n].iter().all(|c| is_number_start(*c) || *c == b'e' || *c == b'E') {
                    // fast-float accepts "inf"/"nan" spellings that RIB does not have.
                    return Err(self.number_error());
                }
                self.pos += n;
                self.col += n as u32;
                Ok(v)
            }
            Ok(_) => self.lex_number_slow(),
            Err(_) => Err(self.number_error()),
        }
    }

    /// Consumes the bad number's characters and returns the error.
    fn number_error(&mut self) -> LexError {
        let e = self.err(LexErrorKind::BadNumber);
        while let Ok(Some(c)) = self.peek_byte() {
            if !(is_number_start(c) || c == b'e' || c == b'E') {
                break;
            }
            self.advance(c);
        }
        e
    }

    /// Numbers longer than the look-ahead window (pathological) are collected first.
    fn lex_number_slow(&mut self) -> Result<f64, LexError> {
        self.bytes.clear();
        while let Some(c) = self.peek_byte()? {
            if !(is_number_start(c) || c == b'e' || c == b'E') {
                break;
            }
            if self.bytes.len() >= self.max_string_len {
                return Err(self.err(LexErrorKind::StringTooLong(self.max_string_len)));
            }
            self.advance(c);
            self.bytes.push(c);
        }
        match fast_float2::parse_partial::<f64, _>(&self.bytes) {
            Ok((v, n)) if n == self.bytes.len() => Ok(v),
            _ => Err(self.err(LexErrorKind::BadNumber)),
        }
    }

    /// Lexes a quoted string into `text`, handling escapes and line continuations.
    fn lex_string(&mut self) -> Result<(), LexError> {
        self.advance(b'"');
        self.bytes.clear();
        loop {
            let Some(b) = self.peek_byte()? else {
                return Err(self.err(LexErrorKind::UnterminatedString));
            };
            self.advance(b);
            match b {
                b'"' => break,
                b'\\' => {
                    let Some(e) = self.peek_byte()? else {
                        return Err(self.err(LexErrorKind::UnterminatedString));
                    };
                    self.advance(e);
                    match e {
                        b'n' => self.bytes.push(b'\n'),
                        b't' => self.bytes.push(b'\t'),
                        b'r' => self.bytes.push(b'\r'),
                        b'b' => self.bytes.push(8),
                        b'f' => self.bytes.push(12),
                        b'\n' => {} // line continuation
                        b'\r' => {
                            if self.peek_byte()? == Some(b'\n') {
                                self.advance(b'\n');
                            }
                        }
                        b'0'..=b'7' => {
                            let mut v = u32::from(e - b'0');
                            for _ in 0..2 {
                                match self.peek_byte()? {
                                    Some(d @ b'0'..=b'7') => {
                                        self.advance(d);
                                        v = v * 8 + u32::from(d - b'0');
                                    }
                                    _ => break,
                                }
                            }
                            self.bytes.push((v & 0xff) as u8);
                        }
                        other => self.bytes.push(other),
                    }
                }
                _ => self.bytes.push(b),
            }
            if self.bytes.len() > self.max_string_len {
                return Err(self.err(LexErrorKind::StringTooLong(self.max_string_len)));
            }
        }
        self.set_text_from_bytes();
        Ok(())
    }

    fn set_text_from_bytes(&mut self) {
        self.text.clear();
        match std::str::from_utf8(&self.bytes) {
            Ok(s) => self.text.push_str(s),
            Err(_) => self.text.push_str(&String::from_utf8_lossy(&self.bytes)),
        }
    }

    /// Reads `len` raw bytes as a string into `text`.
    fn raw_string(&mut self, len: usize) -> Result<(), LexError> {
        if len > self.max_string_len {
            return Err(self.err(LexErrorKind::StringTooLong(self.max_string_len)));
        }
        self.bytes.clear();
        for _ in 0..len {
            let b = self.raw_byte()?;
            self.bytes.push(b);
        }
        self.set_text_from_bytes();
        Ok(())
    }

    /// Lexes one binary token (first byte ≥ 0x80). Definitions return `None` (no token).
    fn lex_binary(&mut self) -> Result<Option<Token>, LexError> {
        let b = self.raw_byte()?;
        match b {
            0x80..=0x8f => {
                let d = ((b >> 2) & 3) as i32;
                let w = (b & 3) as usize + 1;
                let raw = self.raw_uint(w)?;
                // Sign-extend the w-byte big-endian value.
                let shift = 32 - 8 * w as u32;
                let signed = ((raw << shift) as i32) >> shift;
                Ok(Some(Token::Num(f64::from(signed) / 256f64.powi(d))))
            }
            0x90..=0x9f => {
                self.raw_string(usize::from(b - 0x90))?;
                Ok(Some(Token::Str))
            }
            0xa0..=0xa3 => {
                let len = self.raw_uint(usize::from(b - 0xa0) + 1)? as usize;
                self.raw_string(len)?;
                Ok(Some(Token::Str))
            }
            0xa4 => {
                let bits = self.raw_uint(4)?;
                Ok(Some(Token::Num(f64::from(f32::from_bits(bits)))))
            }
            0xa5 => {
                let hi = u64::from(self.raw_uint(4)?);
                let lo = u64::from(self.raw_uint(4)?);
                Ok(Some(Token::Num(f64::from_bits((hi << 32) | lo))))
            }
            0xa6 => {
                let code = self.raw_byte()?;
                match self.defined_requests.get(&code) {
                    Some(name) => {
                        self.text.clear();
                        self.text.push_str(name);
                        Ok(Some(Token::Name))
                    }
                    None => Err(self.err(LexErrorKind::BadBinary(format!("request code {code} used before it was defined")))),
                }
            }
            0xc8..=0xcb => {
                let len = self.raw_uint(usize::from(b - 0xc8) + 1)? as usize;
                if len > self.max_array_len {
                    return Err(self.err(LexErrorKind::ArrayTooLong(self.max_array_len)));
                }
                self.charge(len as u64)?;
                self.floats.clear();
                for _ in 0..len {
                    let bits = self.raw_uint(4)?;
                    self.floats.push(f32::from_bits(bits));
                }
                Ok(Some(Token::FloatArray))
            }
            0xcc => {
                let code = self.raw_byte()?;
                self.definition_string()?;
                self.defined_requests.insert(code, self.text.clone());
                Ok(None)
            }
            0xcd | 0xce => {
                let token = self.raw_uint(usize::from(b - 0xcd) + 1)?;
                self.definition_string()?;
                self.defined_strings.insert(token, self.text.clone());
                Ok(None)
            }
            0xcf | 0xd0 => {
                let token = self.raw_uint(usize::from(b - 0xcf) + 1)?;
                match self.defined_strings.get(&token) {
                    Some(s) => {
                        self.text.clear();
                        self.text.push_str(s);
                        Ok(Some(Token::Str))
                    }
                    None => Err(self.err(LexErrorKind::BadBinary(format!("string token {token} used before it was defined")))),
                }
            }
            0xff => Ok(None),
            other => Err(self.err(LexErrorKind::BadBinary(format!("reserved code 0x{other:02x}")))),
        }
    }

    /// The string operand of a binary definition (binary-encoded or quoted ASCII).
    fn definition_string(&mut self) -> Result<(), LexError> {
        match self.peek_byte()? {
            Some(b'"') => self.lex_string(),
            Some(0x90..=0xa3) => match self.lex_binary()? {
                Some(Token::Str) => Ok(()),
                _ => Err(self.err(LexErrorKind::BadBinary("definition without a string".into()))),
            },
            _ => Err(self.err(LexErrorKind::BadBinary("definition without a string".into()))),
        }
    }

    /// Inside a numeric array after `count` elements: skips whitespace over the buffered bytes
    /// (the fast inner loop) and comments (a `#` comment may end any line of an array, the
    /// closing `]`'s too), then returns the next byte, or `None` once the closing `]` is
    /// consumed and the elements are charged to the memory budget.
    #[inline(always)]
    fn next_array_element(&mut self, count: usize) -> Result<Option<u8>, LexError> {
        while self.pos < self.end {
            let b = self.buf[self.pos];
            if b == b' ' || b == b'\t' || b == b'\r' {
                self.pos += 1;
                self.col += 1;
            } else if b == b'\n' {
                self.pos += 1;
                self.line += 1;
                self.col = 1;
            } else {
                break;
            }
        }
        let mut next = self.peek_byte()?;
        if next == Some(b'#') {
            self.skip_space()?;
            next = self.peek_byte()?;
        }
        let Some(b) = next else {
            return Err(self.err_here(LexErrorKind::NotANumber));
        };
        if b == b']' {
            self.advance(b);
            self.charge(count as u64)?;
            return Ok(None);
        }
        if count >= self.max_array_len {
            return Err(self.err_here(LexErrorKind::ArrayTooLong(self.max_array_len)));
        }
        Ok(Some(b))
    }

    /// After a consumed `[`: scans numbers into `out` until `]` (consumed). Returns the count.
    pub fn scan_floats(&mut self, out: &mut Vec<f32>) -> Result<usize, LexError> {
        debug_assert!(self.peeked.is_none());
        let start = out.len();
        loop {
            let Some(b) = self.next_array_element(out.len() - start)? else { return Ok(out.len() - start) };
            if is_number_start(b) {
                let avail = if self.end - self.pos >= NUMBER_LOOKAHEAD { self.end - self.pos } else { self.ensure(NUMBER_LOOKAHEAD)? };
                let slice = &self.buf[self.pos..self.pos + avail];
                if let Some((v, n)) = fast_decimal(slice) {
                    self.pos += n;
                    self.col += n as u32;
                    out.push(v);
                    continue;
                }
                match fast_float2::parse_partial::<f32, _>(slice) {
                    Ok((v, n)) if n > 0 && (n < avail || self.eof) && (slice[n - 1].is_ascii_digit() || slice[n - 1] == b'.') => {
                        self.pos += n;
                        self.col += n as u32;
                        out.push(v);
                    }
                    _ => {
                        self.tok_line = self.line;
                        self.tok_col = self.col;
                        let v = self.lex_number()?;
                        out.push(v as f32);
                    }
                }
            } else {
                self.tok_line = self.line;
                self.tok_col = self.col;
                match self.lex()? {
                    Token::Num(v) => out.push(v as f32),
                    Token::FloatArray => out.extend_from_slice(&self.floats),
                    _ => return Err(self.err(LexErrorKind::NotANumber)),
                }
            }
        }
    }

    /// After a consumed `[`: scans integers into `out` until `]` (consumed). Non-integral numbers
    /// are truncated, and the first is noted in [`Self::inexact_int`]. Returns the count.
    pub fn scan_ints(&mut self, out: &mut Vec<i32>) -> Result<usize, LexError> {
        debug_assert!(self.peeked.is_none());
        let start = out.len();
        loop {
            let Some(b) = self.next_array_element(out.len() - start)? else { return Ok(out.len() - start) };
            if b.is_ascii_digit() {
                // Fast path: plain unsigned decimal integer.
                let avail = if self.end - self.pos >= NUMBER_LOOKAHEAD { self.end - self.pos } else { self.ensure(NUMBER_LOOKAHEAD)? };
                let slice = &self.buf[self.pos..self.pos + avail];
                let mut n = 0;
                let mut v: i64 = 0;
                while n < slice.len() && slice[n].is_ascii_digit() && n < 10 {
                    v = v * 10 + i64::from(slice[n] - b'0');
                    n += 1;
                }
                let next = slice.get(n).copied();
                let clean_end = match next {
                    None => self.eof,
                    Some(c) => !(c.is_ascii_digit() || c == b'.' || c == b'e' || c == b'E'),
                };
                if clean_end && v <= i64::from(i32::MAX) {
                    self.pos += n;
                    self.col += n as u32;
                    out.push(v as i32);
                    continue;
                }
            }
            self.tok_line = self.line;
            self.tok_col = self.col;
            match self.lex()? {
                Token::Num(v) => {
                    self.note_inexact(v);
                    out.push(v as i32);
                }
                Token::FloatArray => {
                    for i in 0..self.floats.len() {
                        self.note_inexact(f64::from(self.floats[i]));
                    }
                    out.extend(self.floats.iter().map(|&f| f as i32));
                }
                _ => return Err(self.err(LexErrorKind::NotANumber)),
            }
        }
    }

    /// Records `v` in [`Self::inexact_int`] (the first only) when an i32 cannot hold it exactly.
    fn note_inexact(&mut self, v: f64) {
        if !is_exact_i32(v) && self.inexact_int.is_none() {
            self.inexact_int = Some((v, self.tok_line, self.tok_col));
        }
    }

    /// After a consumed `[`: scans strings into `out` until `]` (consumed). Returns the count.
    pub fn scan_strings(&mut self, out: &mut Vec<String>) -> Result<usize, LexError> {
        let start = out.len();
        loop {
            match self.next_token()? {
                Token::ArrayClose => {
                    let bytes: usize = out[start..].iter().map(String::len).sum();
                    self.charge((bytes + out.len() - start) as u64)?;
                    return Ok(out.len() - start);
                }
                Token::Str => {
                    if out.len() - start >= self.max_array_len {
                        return Err(self.err(LexErrorKind::ArrayTooLong(self.max_array_len)));
                    }
                    out.push(self.text.clone());
                }
                _ => return Err(self.err(LexErrorKind::NotAString)),
            }
        }
    }
}

/// True when `v` is exactly an i32 (integral and in range): what RIB integers must be.
pub fn is_exact_i32(v: f64) -> bool {
    v.fract() == 0.0 && v >= f64::from(i32::MIN) && v <= f64::from(i32::MAX)
}

/// Set by a gzip input when bytes that are no gzip member follow its last member.
pub type TrailingGarbage = std::rc::Rc<std::cell::Cell<bool>>;

/// Wraps `src` in a gzip decoder when it starts with the gzip magic bytes 1f 8b; the flag is
/// then set if the input goes on with something that is not another member.
pub fn maybe_gunzip<'a, R: std::io::BufRead + 'a>(mut src: R) -> std::io::Result<(Box<dyn Read + 'a>, Option<TrailingGarbage>)> {
    let head = src.fill_buf()?;
    if head.starts_with(&GZIP_MAGIC) {
        let flag = TrailingGarbage::default();
        Ok((Box::new(GzMembers { member: Some(flate2::bufread::GzDecoder::new(src)), trailing: flag.clone() }), Some(flag)))
    } else {
        Ok((Box::new(src), None))
    }
}

const GZIP_MAGIC: [u8; 2] = [0x1f, 0x8b];

/// Concatenated gzip members (RFC 1952 allows several), read one after another. Bytes after the
/// last member that start no new one end the input, like `gzip -d`'s "trailing garbage
/// ignored", instead of failing the whole read; a damaged member is still an error.
struct GzMembers<R: std::io::BufRead> {
    member: Option<flate2::bufread::GzDecoder<R>>,
    trailing: TrailingGarbage,
}

impl<R: std::io::BufRead> Read for GzMembers<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        if buf.is_empty() {
            return Ok(0);
        }
        loop {
            let Some(member) = self.member.as_mut() else { return Ok(0) };
            let n = member.read(buf)?;
            if n > 0 {
                return Ok(n);
            }
            let Some(mut rest) = self.member.take().map(flate2::bufread::GzDecoder::into_inner) else { return Ok(0) };
            let head = rest.fill_buf()?;
            if head.is_empty() {
                return Ok(0);
            }
            if !head.starts_with(&GZIP_MAGIC) {
                self.trailing.set(true);
                return Ok(0);
            }
            self.member = Some(flate2::bufread::GzDecoder::new(rest));
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    fn lexer(s: &[u8]) -> Lexer<'_> {
        Lexer::new(Box::new(s), 1 << 20, 1 << 20)
    }

    fn tokens(s: &str) -> Vec<String> {
        let mut lx = lexer(s.as_bytes());
        let mut out = Vec::new();
        loop {
            match lx.next_token() {
                Ok(Token::Eof) => break,
                Ok(Token::Name) => out.push(format!("N:{}", lx.text)),
                Ok(Token::Str) => out.push(format!("S:{}", lx.text)),
                Ok(Token::Num(v)) => out.push(format!("{v}")),
                Ok(Token::ArrayOpen) => out.push("[".into()),
                Ok(Token::ArrayClose) => out.push("]".into()),
                Ok(Token::FloatArray) => out.push(format!("F:{:?}", lx.floats)),
                Err(e) => out.push(format!("E:{}:{}:{}", e.line, e.col, e.kind)),
            }
        }
        out
    }

    #[test]
    fn numbers_in_all_spellings() {
        assert_eq!(tokens(".5 -1e-3 3. 1e39 +2 -.25"), vec!["0.5", "-0.001", "3", "1000000000000000000000000000000000000000", "2", "-0.25"]);
    }

    #[test]
    fn string_escapes_and_continuation() {
        assert_eq!(
            tokens(
                r#""a\nb\t\\\"\101" "x\
y""#
            ),
            vec!["S:a\nb\t\\\"A", "S:xy"]
        );
    }

    #[test]
    fn comments_and_structure_comments() {
        let mut lx = lexer(b"##RenderMan RIB\n# plain\nWorldBegin # trailing\n");
        assert_eq!(lx.next_token().unwrap(), Token::Name);
        assert_eq!(lx.text, "WorldBegin");
        assert_eq!((lx.tok_line, lx.tok_col), (3, 1));
        assert_eq!(lx.comments, vec![PendingComment { text: "RenderMan RIB".into(), line: 1, col: 1 }]);
        assert_eq!(lx.next_token().unwrap(), Token::Eof);
    }

    #[test]
    fn unterminated_string_is_located() {
        assert_eq!(tokens("Surface\n  \"plastic"), vec!["N:Surface", "E:2:3:unterminated string"]);
    }

    #[test]
    fn bad_character_is_located_and_skipped() {
        assert_eq!(tokens("a { b"), vec!["N:a", "E:1:3:unexpected character '{'", "N:b"]);
    }

    #[test]
    fn scan_floats_reads_arrays_across_lines() {
        let mut lx = lexer(b"[1 2.5\n -3e2 .5] x");
        assert_eq!(lx.next_token().unwrap(), Token::ArrayOpen);
        let mut v = Vec::new();
        assert_eq!(lx.scan_floats(&mut v).unwrap(), 4);
        assert_eq!(v, vec![1.0, 2.5, -300.0, 0.5]);
        assert_eq!(lx.next_token().unwrap(), Token::Name);
        assert_eq!((lx.tok_line, lx.tok_col), (2, 11));
    }

    #[test]
    fn scan_floats_and_ints_skip_a_comment_before_the_closing_bracket() {
        let mut lx = lexer(b"[1 1 1 # c\n] [2 # c\n# d\n3 # e\n] x");
        assert_eq!(lx.next_token().unwrap(), Token::ArrayOpen);
        let mut v = Vec::new();
        assert_eq!(lx.scan_floats(&mut v).unwrap(), 3);
        assert_eq!(v, vec![1.0; 3]);
        assert_eq!(lx.next_token().unwrap(), Token::ArrayOpen);
        let mut n = Vec::new();
        assert_eq!(lx.scan_ints(&mut n).unwrap(), 2);
        assert_eq!(n, vec![2, 3]);
        assert_eq!(lx.next_token().unwrap(), Token::Name);
        assert_eq!((lx.tok_line, lx.tok_col), (5, 3));
    }

    #[test]
    fn scan_ints_is_exact_beyond_f32() {
        let mut lx = lexer(b"[16777217 0 -5 7.0]");
        lx.next_token().unwrap();
        let mut v = Vec::new();
        lx.scan_ints(&mut v).unwrap();
        assert_eq!(v, vec![16777217, 0, -5, 7]);
    }

    #[test]
    fn scan_floats_rejects_strings() {
        let mut lx = lexer(b"[1 \"a\"]");
        lx.next_token().unwrap();
        let mut v = Vec::new();
        let e = lx.scan_floats(&mut v).unwrap_err();
        assert_eq!((e.line, e.col), (1, 4));
    }

    #[test]
    fn names_and_structure_comments_are_bounded() {
        let long = format!("##{}\n{}", "c".repeat(50), "N".repeat(50));
        let mut lx = Lexer::new(Box::new(long.as_bytes()), 10, 100);
        assert!(matches!(lx.next_token().unwrap_err().kind, LexErrorKind::StringTooLong(10)));
        assert_eq!(lx.comments[0].text.len(), 10);
    }

    #[test]
    fn array_limit_is_enforced() {
        let mut lx = Lexer::new(Box::new(&b"[1 2 3 4]"[..]), 100, 3);
        lx.next_token().unwrap();
        let mut v = Vec::new();
        assert!(matches!(lx.scan_floats(&mut v).unwrap_err().kind, LexErrorKind::ArrayTooLong(3)));
    }

    #[test]
    fn binary_tokens_decode() {
        // define request 1 = "Sphere", use it, fixed-point 3.03, int -1, float 1.0, float array.
        let mut bytes = vec![0xcc, 1, 0x96];
        bytes.extend_from_slice(b"Sphere");
        bytes.extend_from_slice(&[0xa6, 1, 0x8a, 0x03, 0x07, 0xae, 0x80, 0xff, 0xa4]);
        bytes.extend_from_slice(&1.0f32.to_be_bytes());
        bytes.extend_from_slice(&[0xc8, 2]);
        bytes.extend_from_slice(&2.0f32.to_be_bytes());
        bytes.extend_from_slice(&3.0f32.to_be_bytes());
        bytes.extend_from_slice(&[0xcd, 0, 0x92, b'h', b'i', 0xcf, 0]);
        let t = {
            let mut lx = lexer(&bytes);
            let mut out = Vec::new();
            loop {
                match lx.next_token().unwrap() {
                    Token::Eof => break,
                    Token::Name | Token::Str => out.push(lx.text.clone()),
                    Token::Num(v) => out.push(format!("{v:.4}")),
                    Token::FloatArray => out.push(format!("{:?}", lx.floats)),
                    t => out.push(format!("{t:?}")),
                }
            }
            out
        };
        assert_eq!(t, vec!["Sphere", "3.0300", "-1.0000", "1.0000", "[2.0, 3.0]", "hi"]);
    }

    #[test]
    fn undefined_binary_request_is_an_error() {
        let mut lx = lexer(&[0xa6, 9]);
        assert!(matches!(lx.next_token().unwrap_err().kind, LexErrorKind::BadBinary(_)));
    }

    #[test]
    fn long_input_crosses_buffer_boundaries() {
        let mut s = String::from("[");
        for i in 0..40000 {
            s.push_str(&format!("{}.25 ", i));
        }
        s.push(']');
        let mut lx = lexer(s.as_bytes());
        lx.next_token().unwrap();
        let mut v = Vec::new();
        lx.scan_floats(&mut v).unwrap();
        assert_eq!(v.len(), 40000);
        assert!(v.iter().enumerate().all(|(i, &x)| x == i as f32 + 0.25));
    }

    proptest::proptest! {
        #[test]
        fn fast_decimal_agrees_with_the_general_parser(m in 0u32..20_000_000, k in 0usize..12, neg: bool) {
            let digits = format!("{m:0>width$}", width = k + 1);
            let (int, frac) = digits.split_at(digits.len() - k);
            let text = format!("{}{int}{}{frac} ", if neg { "-" } else { "" }, if k > 0 { "." } else { "" });
            let exact: f32 = text.trim().parse().unwrap();
            if let Some((v, n)) = fast_decimal(text.as_bytes()) {
                proptest::prop_assert_eq!(v, exact, "{}", text);
                proptest::prop_assert_eq!(n, text.len() - 1);
            }
        }

        #[test]
        fn floats_round_trip_through_text(xs in proptest::collection::vec(-1e30f32..1e30, 0..50)) {
            let mut s = String::from("[");
            for x in &xs { s.push_str(&format!("{x:?} ")); }
            s.push(']');
            let mut lx = lexer(s.as_bytes());
            lx.next_token().unwrap();
            let mut v = Vec::new();
            lx.scan_floats(&mut v).unwrap();
            proptest::prop_assert_eq!(v, xs);
        }
    }
}
