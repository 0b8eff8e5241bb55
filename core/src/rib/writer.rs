//! Targets that write RIB back: [`RibWriter`] (ASCII) and [`BinaryRibWriter`] (the RISpec 3.2
//! appendix C encoding, with defined requests and strings).
//!
//! The output is a *flattened* scene: archive contents arrive already expanded from the parser,
//! so `ReadArchive` and `ArchiveBegin`/`ArchiveEnd` are written as comments (ASCII) or dropped
//! (binary), never as requests that would expand a second time.

use super::decl::decl_to_string;
use super::request::*;
use super::{RiTarget, TargetAbort};
use std::collections::HashMap;
use std::io::Write;

/// The encoding-specific half of a writer: how each kind of token is written.
trait Emit {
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

fn handle<E: Emit>(e: &mut E, h: &LightHandle) -> std::io::Result<()> {
    match h {
        LightHandle::Int(i) => e.int(*i),
        LightHandle::Name(s) => e.string(s),
    }
}

fn params<E: Emit>(e: &mut E, list: &ParamList) -> std::io::Result<()> {
    for p in &list.0 {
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

fn basis<E: Emit>(e: &mut E, b: &BasisSpec) -> std::io::Result<()> {
    match b {
        BasisSpec::Named(n) => e.string(n),
        BasisSpec::Matrix(m) => e.floats(m),
    }
}

fn fl<E: Emit>(e: &mut E, vs: &[f32]) -> std::io::Result<()> {
    vs.iter().try_for_each(|&v| e.float(v))
}

/// Writes one request through an emitter.
fn write_request<E: Emit>(e: &mut E, req: &Request) -> std::io::Result<()> {
    use Request as Q;
    match req {
        Q::ReadArchive { name, .. } => return e.comment(&format!("ReadArchive \"{name}\" (expanded below)")),
        Q::ArchiveBegin { name, .. } => return e.comment(&format!("ArchiveBegin \"{name}\" (contents follow where read)")),
        Q::ArchiveEnd => return e.comment("ArchiveEnd"),
        Q::Version(_) => e.request("version")?,
        Q::Unknown { name, .. } => e.request(name)?,
        _ => e.request(req.name())?,
    }
    match req {
        Q::Version(v) => e.float(*v)?,
        Q::Declare { name, declaration } => {
            e.string(name)?;
            e.string(declaration)?;
        }
        Q::FrameBegin(n) => e.int(*n)?,
        Q::SolidBegin(s) | Q::IfBegin(s) | Q::ElseIf(s) | Q::ErrorHandler(s) => e.string(s)?,
        Q::ObjectBegin(h) | Q::ObjectInstance(h) => handle(e, h)?,
        Q::MotionBegin(t) => e.floats(t)?,
        Q::Format { xres, yres, pixel_aspect } => {
            e.int(*xres)?;
            e.int(*yres)?;
            e.float(*pixel_aspect)?;
        }
        Q::FrameAspectRatio(v) | Q::PixelVariance(v) | Q::RelativeDetail(v) | Q::ShadingRate(v) | Q::Perspective(v) => e.float(*v)?,
        Q::ScreenWindow { left, right, bottom, top } => fl(e, &[*left, *right, *bottom, *top])?,
        Q::CropWindow { xmin, xmax, ymin, ymax } => fl(e, &[*xmin, *xmax, *ymin, *ymax])?,
        Q::Clipping { near, far } => fl(e, &[*near, *far])?,
        Q::ClippingPlane { x, y, z, nx, ny, nz } => fl(e, &[*x, *y, *z, *nx, *ny, *nz])?,
        Q::DepthOfField { fstop, focal_length, focal_distance } => {
            if fstop.is_finite() {
                fl(e, &[*fstop, *focal_length, *focal_distance])?;
            }
        }
        Q::Shutter { open, close } => fl(e, &[*open, *close])?,
        Q::PixelSamples { x, y } => fl(e, &[*x, *y])?,
        Q::PixelFilter { name, xwidth, ywidth } => {
            e.string(name)?;
            fl(e, &[*xwidth, *ywidth])?;
        }
        Q::Exposure { gain, gamma } => fl(e, &[*gain, *gamma])?,
        Q::Quantize { kind, one, min, max, dither } => {
            e.string(kind)?;
            e.int(*one)?;
            e.int(*min)?;
            e.int(*max)?;
            e.float(*dither)?;
        }
        Q::Display { name, driver, mode, params: p } => {
            e.string(name)?;
            e.string(driver)?;
            e.string(mode)?;
            params(e, p)?;
        }
        Q::ColorSamples { n_rgb, rgb_n } => {
            e.floats(n_rgb)?;
            e.floats(rgb_n)?;
        }
        Q::Projection { name, params: p }
        | Q::Imager { name, params: p }
        | Q::Hider { name, params: p }
        | Q::Option { name, params: p }
        | Q::Camera { name, params: p }
        | Q::Attribute { name, params: p }
        | Q::Surface { name, params: p }
        | Q::Displacement { name, params: p }
        | Q::Atmosphere { name, params: p }
        | Q::Interior { name, params: p }
        | Q::Exterior { name, params: p } => {
            e.string(name)?;
            params(e, p)?;
        }
        Q::Color(c) | Q::Opacity(c) | Q::Translate(c) | Q::Scale(c) => e.floats(c)?,
        Q::TextureCoordinates(c) => e.floats(c)?,
        Q::LightSource { name, handle: h, params: p } | Q::AreaLightSource { name, handle: h, params: p } => {
            e.string(name)?;
            handle(e, h)?;
            params(e, p)?;
        }
        Q::Illuminate { light, on } => {
            handle(e, light)?;
            e.int(i32::from(*on))?;
        }
        Q::ShadingInterpolation(s) | Q::Orientation(s) | Q::CoordinateSystem(s) | Q::ScopedCoordinateSystem(s) | Q::CoordSysTransform(s) => e.string(s)?,
        Q::Matte(b) => e.int(i32::from(*b))?,
        Q::Bound(b) | Q::Detail(b) => e.floats(b)?,
        Q::DetailRange(b) => e.floats(b)?,
        Q::GeometricApproximation { kind, value } => {
            e.string(kind)?;
            e.float(*value)?;
        }
        Q::Sides(n) => e.int(*n)?,
        Q::Basis { ubasis, ustep, vbasis, vstep } => {
            basis(e, ubasis)?;
            e.int(*ustep)?;
            basis(e, vbasis)?;
            e.int(*vstep)?;
        }
        Q::TrimCurve { ncurves, order, knot, min, max, n, u, v, w } => {
            e.ints(ncurves)?;
            e.ints(order)?;
            e.floats(knot)?;
            e.floats(min)?;
            e.floats(max)?;
            e.ints(n)?;
            e.floats(u)?;
            e.floats(v)?;
            e.floats(w)?;
        }
        Q::Transform(m) | Q::ConcatTransform(m) => e.floats(m)?,
        Q::Rotate { angle, axis } => fl(e, &[*angle, axis[0], axis[1], axis[2]])?,
        Q::Skew { angle, d1, d2 } => fl(e, &[*angle, d1[0], d1[1], d1[2], d2[0], d2[1], d2[2]])?,
        Q::Polygon { params: p } | Q::Points { params: p } => params(e, p)?,
        Q::GeneralPolygon { nverts, params: p } => {
            e.ints(nverts)?;
            params(e, p)?;
        }
        Q::PointsPolygons { nverts, verts, params: p } => {
            e.ints(nverts)?;
            e.ints(verts)?;
            params(e, p)?;
        }
        Q::PointsGeneralPolygons { nloops, nverts, verts, params: p } => {
            e.ints(nloops)?;
            e.ints(nverts)?;
            e.ints(verts)?;
            params(e, p)?;
        }
        Q::Patch { kind, params: p } | Q::Geometry { kind, params: p } => {
            e.string(kind)?;
            params(e, p)?;
        }
        Q::PatchMesh { kind, nu, uwrap, nv, vwrap, params: p } => {
            e.string(kind)?;
            e.int(*nu)?;
            e.string(uwrap)?;
            e.int(*nv)?;
            e.string(vwrap)?;
            params(e, p)?;
        }
        Q::NuPatch { nu, uorder, uknot, umin, umax, nv, vorder, vknot, vmin, vmax, params: p } => {
            e.int(*nu)?;
            e.int(*uorder)?;
            e.floats(uknot)?;
            fl(e, &[*umin, *umax])?;
            e.int(*nv)?;
            e.int(*vorder)?;
            e.floats(vknot)?;
            fl(e, &[*vmin, *vmax])?;
            params(e, p)?;
        }
        Q::SubdivisionMesh { scheme, nverts, verts, tags, nargs, intargs, floatargs, params: p } => {
            e.string(scheme)?;
            e.ints(nverts)?;
            e.ints(verts)?;
            e.strings(tags)?;
            e.ints(nargs)?;
            e.ints(intargs)?;
            e.floats(floatargs)?;
            params(e, p)?;
        }
        Q::Sphere { radius, zmin, zmax, thetamax, params: p } | Q::Cylinder { radius, zmin, zmax, thetamax, params: p } => {
            fl(e, &[*radius, *zmin, *zmax, *thetamax])?;
            params(e, p)?;
        }
        Q::Cone { height, radius, thetamax, params: p } | Q::Disk { height, radius, thetamax, params: p } => {
            fl(e, &[*height, *radius, *thetamax])?;
            params(e, p)?;
        }
        Q::Hyperboloid { p1, p2, thetamax, params: p } => {
            fl(e, &[p1[0], p1[1], p1[2], p2[0], p2[1], p2[2], *thetamax])?;
            params(e, p)?;
        }
        Q::Paraboloid { rmax, zmin, zmax, thetamax, params: p } => {
            fl(e, &[*rmax, *zmin, *zmax, *thetamax])?;
            params(e, p)?;
        }
        Q::Torus { major_radius, minor_radius, phimin, phimax, thetamax, params: p } => {
            fl(e, &[*major_radius, *minor_radius, *phimin, *phimax, *thetamax])?;
            params(e, p)?;
        }
        Q::Curves { kind, nvertices, wrap, params: p } => {
            e.string(kind)?;
            e.ints(nvertices)?;
            e.string(wrap)?;
            params(e, p)?;
        }
        Q::Blobby { nleaf, code, floats, strings, params: p } => {
            e.int(*nleaf)?;
            e.ints(code)?;
            e.floats(floats)?;
            e.strings(strings)?;
            params(e, p)?;
        }
        Q::Procedural { kind, args, bound } => {
            e.string(kind)?;
            e.strings(args)?;
            e.floats(bound)?;
        }
        Q::MakeTexture { picture, texture, swrap, twrap, filter, swidth, twidth, params: p } => {
            for s in [picture, texture, swrap, twrap, filter] {
                e.string(s)?;
            }
            fl(e, &[*swidth, *twidth])?;
            params(e, p)?;
        }
        Q::MakeLatLongEnvironment { picture, texture, filter, swidth, twidth, params: p } => {
            for s in [picture, texture, filter] {
                e.string(s)?;
            }
            fl(e, &[*swidth, *twidth])?;
            params(e, p)?;
        }
        Q::MakeCubeFaceEnvironment { faces, texture, fov, filter, swidth, twidth, params: p } => {
            for f in faces {
                e.string(f)?;
            }
            e.string(texture)?;
            e.float(*fov)?;
            e.string(filter)?;
            fl(e, &[*swidth, *twidth])?;
            params(e, p)?;
        }
        Q::MakeShadow { picture, texture, params: p } => {
            e.string(picture)?;
            e.string(texture)?;
            params(e, p)?;
        }
        Q::MakeBrickMap { ptcs, brickmap, params: p } => {
            e.strings(ptcs)?;
            e.string(brickmap)?;
            params(e, p)?;
        }
        Q::Unknown { args, .. } => {
            for a in args {
                match a {
                    Arg::Number(v) => e.float(*v as f32)?,
                    Arg::Str(s) => e.string(s)?,
                    Arg::Numbers(v) => e.floats(v)?,
                    Arg::Strings(v) => e.strings(v)?,
                }
            }
        }
        Q::FrameEnd
        | Q::WorldBegin
        | Q::WorldEnd
        | Q::AttributeBegin
        | Q::AttributeEnd
        | Q::TransformBegin
        | Q::TransformEnd
        | Q::SolidEnd
        | Q::ObjectEnd
        | Q::MotionEnd
        | Q::Else
        | Q::IfEnd
        | Q::ReverseOrientation
        | Q::Identity
        | Q::ReadArchive { .. }
        | Q::ArchiveBegin { .. }
        | Q::ArchiveEnd => {}
    }
    e.end()
}

fn abort(loc: &SourceLoc, e: std::io::Error) -> TargetAbort {
    TargetAbort { loc: loc.clone(), message: format!("writing RIB failed: {e}") }
}

/// Writes a float so that it parses back to the same f32 (shortest round-trip form).
fn write_f32<W: Write>(w: &mut W, v: f32) -> std::io::Result<()> {
    if v.is_finite() {
        if v == v.trunc() && v.abs() < 1e15 {
            write!(w, "{}", v as f64)
        } else {
            write!(w, "{v:?}")
        }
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
            let nbytes = if len < 1 << 8 { 1 } else if len < 1 << 16 { 2 } else if len < 1 << 24 { 3 } else { 4 };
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
        let nbytes = if len < 1 << 8 { 1 } else if len < 1 << 16 { 2 } else if len < 1 << 24 { 3 } else { 4 };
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
