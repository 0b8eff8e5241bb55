//! Texture and shadow files other tools made: PRMan's `txmake` (TIFF era), Aqsis's `teqser`,
//! OpenImageIO's `maketx`. They mark what a TIFF is with Pixar's private tags (libtiff's
//! `tif_dir` field table: 33302 `TextureFormat` and 33303 `TextureWrapModes` ASCII, 33304
//! `FieldOfViewCotangent` one float, 33305 `MatrixWorldToScreen` and 33306 `MatrixWorldToCamera`
//! sixteen floats each).
//!
//! - **Format strings** (Aqsis's `tiffdirhandle.cpp`): `Plain Texture`, `LatLong Environment`,
//!   `CubeFace Environment`, `Shadow` (and `Occlusion`, a shadow file of many views).
//! - **Wrap strings**: two names, s then t, split by a comma (`black,black`: txmake, maketx) or
//!   spaces (`periodic clamp`: teqser; older Aqsis appended its filter, `periodic periodic box 1
//!   1`, whose extra words are ignored here).
//! - **Cube faces** (teqser): the six faces in one image three faces wide and two high: +x, +y,
//!   +z along the top row, −x, −y, −z beneath them. FOVCOT is `1 / tan(fov / 2)`.
//! - **Shadow matrices**: row-vector matrices stored row by row (translation in elements 12..14),
//!   so the sixteen floats are glam's column-major layout as they stand. World-to-screen ends in
//!   the screen window [−1, 1]² with y up; NDC here has (0, 0) top-left, so
//!   `u = (x + 1) / 2`, `v = (1 − y) / 2`.
//!
//! Only the top level (directory 0) of a texture is read: its own lower levels were filtered by
//! the other tool's filter, so the levels are rebuilt by ours (docs/textures.md). Values not
//! understood give a warning naming the file and the value, and the file is taken as before (a
//! plain image, black outside [0, 1]).

use super::Wrap;
use super::make::MakeKind;
use crate::image_read::ChannelImage;
use std::path::Path;
use tiff::decoder::ifd::Value;
use tiff::tags::Tag;

/// `TIFFTAG_PIXAR_TEXTUREFORMAT`.
pub const TEXTURE_FORMAT: u16 = 33302;
/// `TIFFTAG_PIXAR_WRAPMODES`.
pub const WRAP_MODES: u16 = 33303;
/// `TIFFTAG_PIXAR_FOVCOT`.
pub const FOV_COT: u16 = 33304;
/// `TIFFTAG_PIXAR_MATRIX_WORLDTOSCREEN`.
pub const WORLD_TO_SCREEN: u16 = 33305;
/// `TIFFTAG_PIXAR_MATRIX_WORLDTOCAMERA`.
pub const WORLD_TO_CAMERA: u16 = 33306;

/// What a file's Pixar tags say it is.
#[derive(Clone, Debug, PartialEq)]
pub enum PixarKind {
    /// A texture or environment, made as the `MakeTexture` request of that kind would make it:
    /// `Plain Texture` with its wraps, `LatLong Environment`, `CubeFace Environment` (six faces
    /// in a 3×2 image) with its field of view.
    Map(MakeKind),
    /// `Shadow` or `Occlusion`: depth views with their cameras (read by [`crate::shadow`]).
    Shadow,
}

impl PixarKind {
    /// How the conversion makes our texture of it; `None`: as a plain image (a shadow file
    /// looked up as a texture).
    pub fn make_kind(&self) -> Option<MakeKind> {
        match self {
            PixarKind::Map(kind) => Some(kind.clone()),
            PixarKind::Shadow => None,
        }
    }
}

/// What [`recognize`] found: the kind, or `None` (no Pixar texture tags, or tags not
/// understood), and a warning per value not understood.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Recognized {
    /// The kind the tags name.
    pub kind: Option<PixarKind>,
    /// Each names the file and the value.
    pub warnings: Vec<String>,
}

/// Floats of a tag value (one or a list), `None` if any is not a number.
fn floats(value: Value) -> Option<Vec<f32>> {
    match value {
        Value::Float(f) => Some(vec![f]),
        Value::Double(d) => Some(vec![d as f32]),
        Value::List(list) => list.into_iter().map(|v| floats(v).and_then(|f| (f.len() == 1).then(|| f[0]))).collect(),
        _ => None,
    }
}

/// The ASCII value of `tag` in the decoder's current directory: `Ok(None)` when absent,
/// `Err(what it holds)` when it is not text.
pub fn ascii<R: std::io::Read + std::io::Seek>(decoder: &mut tiff::decoder::Decoder<R>, tag: u16) -> Result<Option<String>, String> {
    match decoder.find_tag(Tag::Unknown(tag)) {
        Ok(None) => Ok(None),
        Ok(Some(Value::Ascii(s))) => Ok(Some(s.trim_end_matches('\0').to_string())),
        Ok(Some(other)) => Err(format!("{other:?}")),
        Err(e) => Err(e.to_string()),
    }
}

/// The `count` floats of `tag`: `Ok(None)` when absent, `Err(what it holds)` when they are not
/// `count` finite numbers.
pub fn float_values<R: std::io::Read + std::io::Seek>(decoder: &mut tiff::decoder::Decoder<R>, tag: u16, count: usize) -> Result<Option<Vec<f32>>, String> {
    match decoder.find_tag(Tag::Unknown(tag)) {
        Ok(None) => Ok(None),
        Ok(Some(value)) => {
            let shown = format!("{value:?}");
            match floats(value) {
                Some(v) if v.len() == count && v.iter().all(|f| f.is_finite()) => Ok(Some(v)),
                _ => Err(shown),
            }
        }
        Err(e) => Err(e.to_string()),
    }
}

/// Two wrap names (s, t) split by commas or spaces; words after them are ignored.
fn parse_wraps(value: &str) -> Option<(Wrap, Wrap)> {
    let mut words = value.split([',', ' ', '\t']).filter(|w| !w.is_empty());
    let s = Wrap::from_name(words.next()?)?;
    let t = Wrap::from_name(words.next()?)?;
    Some((s, t))
}

/// What the Pixar tags of `path`'s first directory say it is. Not a TIFF, or a TIFF with
/// neither a texture-format nor a wrap-modes tag: no kind, no warning.
pub fn recognize(path: &Path) -> Recognized {
    let Ok(file) = std::fs::File::open(path) else { return Recognized::default() };
    let Ok(mut decoder) = tiff::decoder::Decoder::new(std::io::BufReader::new(file)) else { return Recognized::default() };
    let shown = path.display();
    let mut warnings = Vec::new();
    let mut warn = |message: String| {
        warnings.push(format!("{shown}: {message}; read as a plain image (black outside [0, 1])"));
    };
    let format = match ascii(&mut decoder, TEXTURE_FORMAT) {
        Ok(f) => f,
        Err(held) => {
            warn(format!("its Pixar texture format (tag {TEXTURE_FORMAT}) is not text: {held}"));
            return Recognized { kind: None, warnings };
        }
    };
    let wraps = ascii(&mut decoder, WRAP_MODES);
    let kind = match format.as_deref() {
        None | Some("Plain Texture") => match wraps {
            Ok(None) if format.is_none() => None,
            // A plain texture naming no wraps is black outside, as before.
            Ok(None) => Some(PixarKind::Map(MakeKind::Texture { swrap: Wrap::Black, twrap: Wrap::Black })),
            Ok(Some(text)) => match parse_wraps(&text) {
                Some((swrap, twrap)) => Some(PixarKind::Map(MakeKind::Texture { swrap, twrap })),
                None => {
                    warn(format!("its Pixar wrap modes \"{text}\" (tag {WRAP_MODES}) are not two of periodic, clamp, black"));
                    None
                }
            },
            Err(held) => {
                warn(format!("its Pixar wrap modes (tag {WRAP_MODES}) are not text: {held}"));
                None
            }
        },
        Some("LatLong Environment") => Some(PixarKind::Map(MakeKind::LatLong)),
        Some("CubeFace Environment") => match (float_values(&mut decoder, FOV_COT, 1), decoder.dimensions()) {
            (_, Ok((w, h))) if w % 3 != 0 || h % 2 != 0 || w == 0 || h == 0 => {
                warn(format!("its cube faces do not tile its {w}x{h} image three wide and two high"));
                None
            }
            (Ok(None), _) => Some(PixarKind::Map(MakeKind::CubeFace { fov: 90.0 })),
            (Ok(Some(cot)), _) if cot[0] > 0.0 => Some(PixarKind::Map(MakeKind::CubeFace { fov: 2.0 * (1.0 / cot[0]).atan().to_degrees() })),
            (Ok(Some(cot)), _) => {
                warn(format!("its Pixar field-of-view cotangent {} (tag {FOV_COT}) is not positive", cot[0]));
                None
            }
            (Err(held), _) => {
                warn(format!("its Pixar field-of-view cotangent (tag {FOV_COT}) is not one number: {held}"));
                None
            }
        },
        Some("Shadow" | "Occlusion") => Some(PixarKind::Shadow),
        Some(other) => {
            warn(format!("its Pixar texture format \"{other}\" (tag {TEXTURE_FORMAT}) is not one known"));
            None
        }
    };
    Recognized { kind, warnings }
}

/// The six faces (+x −x +y −y +z −z) of a cube image laid out three faces wide and two high
/// (+x +y +z on top, −x −y −z beneath); `None` when its size does not split so.
pub fn cube_faces(image: &ChannelImage) -> Option<Vec<ChannelImage>> {
    let (w, h) = (image.width / 3, image.height / 2);
    if w == 0 || h == 0 || w * 3 != image.width || h * 2 != image.height {
        return None;
    }
    let c = image.channels;
    // (column, row) of each face in our order.
    let places = [(0, 0), (0, 1), (1, 0), (1, 1), (2, 0), (2, 1)];
    let faces = places
        .iter()
        .map(|&(col, row)| {
            let mut data = Vec::with_capacity(w as usize * h as usize * c);
            for y in 0..h as usize {
                let start = ((row * h as usize + y) * image.width as usize + col * w as usize) * c;
                data.extend_from_slice(&image.data[start..start + w as usize * c]);
            }
            ChannelImage { width: w, height: h, channels: c, depth: image.depth, data }
        })
        .collect();
    Some(faces)
}
