//! Targets that write RIB back: [`RibWriter`] (ASCII) and [`BinaryRibWriter`] (the RISpec 3.2
//! appendix C encoding, with defined requests and strings).
//!
//! The output is a *flattened* scene: archive contents arrive already expanded from the parser,
//! so `ReadArchive` and `ArchiveBegin`/`ArchiveEnd` are written as comments (ASCII) or dropped
//! (binary), never as requests that would expand a second time.

use super::decl::decl_to_string;
use super::request::*;
use super::vocabulary::write_known;
use super::{RiTarget, TargetAbort};
use std::collections::HashMap;
use std::io::Write;

/// The encoding-specific half of a writer: how each kind of token is written.
pub(super) trait Emit {
    fn request(&mut self, name: &str) -> std::io::Result<()>;
    fn float(&mut self, v: f32) -> std::io::Result<()>;
    fn int(&mut self, v: i32) -> std::io::Result<()>;
    fn string(&mut self, s: &str) -> std::io::Result<()>;
    fn floats(&mut self, v: &[f32]) -> std::io::Result<()>;
    fn ints(&mut self, v: &[i32]) -> std::io::Result<()>;
    fn strings(&mut self, v: &[String]) -> std::io::Result<()>;
    fn end(&mut self) -> std::io::Result<()>;
    fn comment(&mut self, text: &str) -> std::io::Result<()>;
}

/// A positional argument type of the vocabulary table: how a field of that type is written.
pub(super) trait WriteArg {
    fn write<E: Emit>(&self, e: &mut E) -> std::io::Result<()>;
}

/// Implements [`WriteArg`] by one [`Emit`] method (taking the value or a reference to it).
macro_rules! write_arg {
    ($($ty:ty => |$e:ident, $v:ident| $body:expr),* $(,)?) => {
        $(impl WriteArg for $ty {
            fn write<E: Emit>(&self, $e: &mut E) -> std::io::Result<()> {
                let $v = self;
                $body
            }
        })*
    };
}

write_arg! {
    f32 => |e, v| e.float(*v),
    i32 => |e, v| e.int(*v),
    bool => |e, v| e.int(i32::from(*v)),
    String => |e, v| e.string(v),
    Vec<f32> => |e, v| e.floats(v),
    Vec<i32> => |e, v| e.ints(v),
    Vec<String> => |e, v| e.strings(v),
}

/// Exactly `N` numbers, written as an array.
impl<const N: usize> WriteArg for [f32; N] {
    fn write<E: Emit>(&self, e: &mut E) -> std::io::Result<()> {
        e.floats(self)
    }
}

impl WriteArg for LightHandle {
    fn write<E: Emit>(&self, e: &mut E) -> std::io::Result<()> {
        match self {
            LightHandle::Int(i) => e.int(*i),
            LightHandle::Name(s) => e.string(s),
        }
    }
}

impl WriteArg for BasisSpec {
    fn write<E: Emit>(&self, e: &mut E) -> std::io::Result<()> {
        match self {
            BasisSpec::Named(n) => e.string(n),
            BasisSpec::Matrix(m) => e.floats(m),
        }
    }
}

impl WriteArg for ParamList {
    fn write<E: Emit>(&self, e: &mut E) -> std::io::Result<()> {
        for p in &self.0 {
            match &p.decl {
                Some(d) => e.string(&format!("{} {}", decl_to_string(d), p.name))?,
                None => e.string(&p.name)?,
            }
            match &p.value {
                ParamValue::Float(v) => e.floats(v)?,
                ParamValue::Int(v) => e.ints(v)?,
                ParamValue::Str(v) => e.strings(v)?,
            }
        }
        Ok(())
    }
}

/// An unknown request's argument, as it was read.
impl WriteArg for Arg {
    fn write<E: Emit>(&self, e: &mut E) -> std::io::Result<()> {
        match self {
            Arg::Number(v) => e.float(*v as f32),
            Arg::Str(s) => e.string(s),
            Arg::Numbers(v) => e.floats(v),
            Arg::Strings(v) => e.strings(v),
        }
    }
}

fn fl<E: Emit>(e: &mut E, vs: &[f32]) -> std::io::Result<()> {
    vs.iter().try_for_each(|&v| e.float(v))
}

// ---- the requests the vocabulary table writes with a function of their own ------------------

/// Nothing for the "no depth of field" form (an infinite f-stop), as it is read.
pub(super) fn depth_of_field<E: Emit>(e: &mut E, fstop: &f32, focal_length: &f32, focal_distance: &f32) -> std::io::Result<()> {
    if fstop.is_finite() { fl(e, &[*fstop, *focal_length, *focal_distance]) } else { Ok(()) }
}

/// Bare numbers, as RISpec writes them (the axis is no array).
pub(super) fn rotate<E: Emit>(e: &mut E, angle: &f32, axis: &[f32; 3]) -> std::io::Result<()> {
    fl(e, &[*angle, axis[0], axis[1], axis[2]])
}

pub(super) fn skew<E: Emit>(e: &mut E, angle: &f32, d1: &[f32; 3], d2: &[f32; 3]) -> std::io::Result<()> {
    fl(e, &[*angle, d1[0], d1[1], d1[2], d2[0], d2[1], d2[2]])
}

pub(super) fn hyperboloid<E: Emit>(e: &mut E, p1: &[f32; 3], p2: &[f32; 3], thetamax: &f32, params: &ParamList) -> std::io::Result<()> {
    fl(e, &[p1[0], p1[1], p1[2], p2[0], p2[1], p2[2], *thetamax])?;
    params.write(e)
}

/// The six faces one by one, as they are read.
#[allow(clippy::too_many_arguments)] // one per field of the request
pub(super) fn cube_face_environment<E: Emit>(
    e: &mut E,
    faces: &[String],
    texture: &str,
    fov: &f32,
    filter: &str,
    swidth: &f32,
    twidth: &f32,
    params: &ParamList,
) -> std::io::Result<()> {
    for f in faces {
        e.string(f)?;
    }
    e.string(texture)?;
    e.float(*fov)?;
    e.string(filter)?;
    fl(e, &[*swidth, *twidth])?;
    params.write(e)
}

/// Writes one request through an emitter.
fn write_request<E: Emit>(e: &mut E, req: &Request) -> std::io::Result<()> {
    match req {
        Request::ReadArchive { name, .. } => e.comment(&format!("ReadArchive \"{name}\" (expanded below)")),
        Request::ArchiveBegin { name, .. } => e.comment(&format!("ArchiveBegin \"{name}\" (contents follow where read)")),
        Request::ArchiveEnd => e.comment("ArchiveEnd"),
        _ => {
            write_known(e, req)?;
            e.end()
        }
    }
}

fn abort(loc: &SourceLoc, e: std::io::Error) -> TargetAbort {
    TargetAbort { loc: loc.clone(), message: format!("writing RIB failed: {e}") }
}

/// Writes a float so that it parses back to the same f32 (shortest round-trip form).
fn write_f32<W: Write>(w: &mut W, v: f32) -> std::io::Result<()> {
    if v.is_finite() {
        if v == v.trunc() && v.abs() < 1e15 { write!(w, "{}", v as f64) } else { write!(w, "{v:?}") }
    } else if v.is_nan() {
        // RIB has no NaN; zero is the least harmful stand-in.
        w.write_all(b"0")
    } else if v > 0.0 {
        w.write_all(b"1e39")
    } else {
        w.write_all(b"-1e39")
    }
}

fn write_quoted<W: Write>(w: &mut W, s: &str) -> std::io::Result<()> {
    w.write_all(b"\"")?;
    for b in s.bytes() {
        match b {
            b'"' => w.write_all(b"\\\"")?,
            b'\\' => w.write_all(b"\\\\")?,
            b'\n' => w.write_all(b"\\n")?,
            b'\t' => w.write_all(b"\\t")?,
            b'\r' => w.write_all(b"\\r")?,
            0..=31 | 127 => write!(w, "\\{b:03o}")?,
            _ => w.write_all(&[b])?,
        }
    }
    w.write_all(b"\"")
}

/// A target writing ASCII RIB, one request per line, indented by block depth.
pub struct RibWriter<W: Write> {
    out: W,
    depth: usize,
    /// Arguments written on the current line (for spacing).
    started: bool,
}

impl<W: Write> RibWriter<W> {
    /// A writer onto `out`.
    pub fn new(out: W) -> Self {
        Self { out, depth: 0, started: false }
    }

    /// Flushes and returns the underlying writer.
    pub fn into_inner(mut self) -> std::io::Result<W> {
        self.out.flush()?;
        Ok(self.out)
    }

    fn sep(&mut self) -> std::io::Result<()> {
        if self.started {
            self.out.write_all(b" ")?;
        }
        self.started = true;
        Ok(())
    }
}

impl<W: Write> Emit for RibWriter<W> {
    fn request(&mut self, name: &str) -> std::io::Result<()> {
        if name.ends_with("End") && self.depth > 0 {
            self.depth -= 1;
        }
        for _ in 0..self.depth {
            self.out.write_all(b"  ")?;
        }
        if name.ends_with("Begin") {
            self.depth += 1;
        }
        self.out.write_all(name.as_bytes())?;
        self.started = true;
        Ok(())
    }
    fn float(&mut self, v: f32) -> std::io::Result<()> {
        self.sep()?;
        write_f32(&mut self.out, v)
    }
    fn int(&mut self, v: i32) -> std::io::Result<()> {
        self.sep()?;
        write!(self.out, "{v}")
    }
    fn string(&mut self, s: &str) -> std::io::Result<()> {
        self.sep()?;
        write_quoted(&mut self.out, s)
    }
    fn floats(&mut self, v: &[f32]) -> std::io::Result<()> {
        self.sep()?;
        self.out.write_all(b"[")?;
        for (i, &x) in v.iter().enumerate() {
            if i > 0 {
                self.out.write_all(b" ")?;
            }
            write_f32(&mut self.out, x)?;
        }
        self.out.write_all(b"]")
    }
    fn ints(&mut self, v: &[i32]) -> std::io::Result<()> {
        self.sep()?;
        self.out.write_all(b"[")?;
        for (i, x) in v.iter().enumerate() {
            if i > 0 {
                self.out.write_all(b" ")?;
            }
            write!(self.out, "{x}")?;
        }
        self.out.write_all(b"]")
    }
    fn strings(&mut self, v: &[String]) -> std::io::Result<()> {
        self.sep()?;
        self.out.write_all(b"[")?;
        for (i, s) in v.iter().enumerate() {
            if i > 0 {
                self.out.write_all(b" ")?;
            }
            write_quoted(&mut self.out, s)?;
        }
        self.out.write_all(b"]")
    }
    fn end(&mut self) -> std::io::Result<()> {
        self.started = false;
        self.out.write_all(b"\n")
    }
    fn comment(&mut self, text: &str) -> std::io::Result<()> {
        for _ in 0..self.depth {
            self.out.write_all(b"  ")?;
        }
        writeln!(self.out, "# {}", text.replace('\n', " "))
    }
}

impl<W: Write> RiTarget for RibWriter<W> {
    fn request(&mut self, req: Request, loc: &SourceLoc) -> Result<(), TargetAbort> {
        write_request(self, &req).map_err(|e| abort(loc, e))
    }
    fn structure_comment(&mut self, text: &str, _loc: &SourceLoc) {
        // Structure comments are metadata; a failed write surfaces at the next request.
        let _ = writeln!(self.out, "##{text}");
    }
}

/// A target writing binary RIB (RISpec 3.2 appendix C): request names and strings are defined
/// once (0314 / 0315) and then referenced by code; numbers are IEEE floats or encoded integers;
/// float arrays use the 0310 encoding.
pub struct BinaryRibWriter<W: Write> {
    out: W,
    requests: HashMap<String, u8>,
    strings: HashMap<String, u16>,
}

impl<W: Write> BinaryRibWriter<W> {
    /// A writer onto `out`.
    pub fn new(out: W) -> Self {
        Self { out, requests: HashMap::new(), strings: HashMap::new() }
    }

    /// Flushes and returns the underlying writer.
    pub fn into_inner(mut self) -> std::io::Result<W> {
        self.out.flush()?;
        Ok(self.out)
    }

    fn raw_string(&mut self, s: &str) -> std::io::Result<()> {
        let b = s.as_bytes();
        if b.len() < 16 {
            self.out.write_all(&[0x90 + b.len() as u8])?;
        } else {
            let len = b.len() as u32;
            let nbytes = if len < 1 << 8 {
                1
            } else if len < 1 << 16 {
                2
            } else if len < 1 << 24 {
                3
            } else {
                4
            };
            self.out.write_all(&[0xa0 + (nbytes - 1) as u8])?;
            self.out.write_all(&len.to_be_bytes()[4 - nbytes..])?;
        }
        self.out.write_all(b)
    }
}

impl<W: Write> Emit for BinaryRibWriter<W> {
    fn request(&mut self, name: &str) -> std::io::Result<()> {
        let code = match self.requests.get(name) {
            Some(&c) => Some(c),
            None if self.requests.len() < 256 => {
                let c = self.requests.len() as u8;
                self.out.write_all(&[0xcc, c])?;
                self.raw_string(name)?;
                self.requests.insert(name.to_string(), c);
                Some(c)
            }
            None => None,
        };
        match code {
            Some(c) => self.out.write_all(&[0xa6, c]),
            // More than 256 distinct names: fall back to the ASCII spelling.
            None => write!(self.out, "\n{name} "),
        }
    }
    fn float(&mut self, v: f32) -> std::io::Result<()> {
        self.out.write_all(&[0xa4])?;
        self.out.write_all(&v.to_be_bytes())
    }
    fn int(&mut self, v: i32) -> std::io::Result<()> {
        // Shortest signed big-endian form, as an integer (no fraction bytes).
        let bytes = v.to_be_bytes();
        let n = if i32::from(v as i8) == v {
            1
        } else if i32::from(v as i16) == v {
            2
        } else if (-(1 << 23)..(1 << 23)).contains(&v) {
            3
        } else {
            4
        };
        self.out.write_all(&[0x80 + (n - 1) as u8])?;
        self.out.write_all(&bytes[4 - n..])
    }
    fn string(&mut self, s: &str) -> std::io::Result<()> {
        if let Some(&t) = self.strings.get(s) {
            return self.out.write_all(&[0xd0, (t >> 8) as u8, t as u8]);
        }
        if self.strings.len() < usize::from(u16::MAX) && s.len() < 64 {
            let t = self.strings.len() as u16;
            self.out.write_all(&[0xce, (t >> 8) as u8, t as u8])?;
            self.raw_string(s)?;
            self.strings.insert(s.to_string(), t);
            return self.out.write_all(&[0xd0, (t >> 8) as u8, t as u8]);
        }
        self.raw_string(s)
    }
    fn floats(&mut self, v: &[f32]) -> std::io::Result<()> {
        let len = v.len() as u32;
        let nbytes = if len < 1 << 8 {
            1
        } else if len < 1 << 16 {
            2
        } else if len < 1 << 24 {
            3
        } else {
            4
        };
        self.out.write_all(&[0xc8 + (nbytes - 1) as u8])?;
        self.out.write_all(&len.to_be_bytes()[4 - nbytes..])?;
        for x in v {
            self.out.write_all(&x.to_be_bytes())?;
        }
        Ok(())
    }
    fn ints(&mut self, v: &[i32]) -> std::io::Result<()> {
        self.out.write_all(b"[")?;
        for &x in v {
            self.int(x)?;
        }
        self.out.write_all(b"]")
    }
    fn strings(&mut self, v: &[String]) -> std::io::Result<()> {
        self.out.write_all(b"[")?;
        for s in v {
            self.string(s)?;
        }
        self.out.write_all(b"]")
    }
    fn end(&mut self) -> std::io::Result<()> {
        Ok(())
    }
    fn comment(&mut self, _text: &str) -> std::io::Result<()> {
        Ok(())
    }
}

impl<W: Write> RiTarget for BinaryRibWriter<W> {
    fn request(&mut self, req: Request, loc: &SourceLoc) -> Result<(), TargetAbort> {
        write_request(self, &req).map_err(|e| abort(loc, e))
    }
}

/// Writes requests as ASCII RIB into a string (handy for tests and `reyes` tools).
pub fn requests_to_string<'r>(reqs: impl IntoIterator<Item = &'r Request>) -> String {
    let mut w = RibWriter::new(Vec::new());
    for r in reqs {
        // Writing to a Vec cannot fail.
        let _ = write_request(&mut w, r);
    }
    String::from_utf8_lossy(&w.out).into_owned()
}
