//! Parameter declarations: the RISpec predeclared names, `Declare`, and inline declarations such
//! as `"uniform float Kd"`, `"varying color Cs"`, `"float[2] foo"`, `"constant string[3] names"`.

use super::request::{Class, Decl, Type};
use std::collections::HashMap;

/// Why a declaration string was rejected.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum DeclError {
    /// The type word is not a RenderMan type.
    #[error("unknown type {0:?} in declaration")]
    UnknownType(String),
    /// `[n]` malformed or zero.
    #[error("bad array size in declaration {0:?}")]
    BadArray(String),
    /// Nothing usable in the string.
    #[error("empty declaration")]
    Empty,
    /// Words left over after the name.
    #[error("malformed declaration {0:?}")]
    Malformed(String),
}

fn parse_class(word: &str) -> Option<Class> {
    Some(match word {
        "constant" => Class::Constant,
        "uniform" => Class::Uniform,
        "varying" => Class::Varying,
        "vertex" => Class::Vertex,
        "facevarying" => Class::FaceVarying,
        "facevertex" => Class::FaceVertex,
        _ => return None,
    })
}

fn parse_type(word: &str) -> Option<Type> {
    Some(match word {
        "float" => Type::Float,
        "integer" | "int" => Type::Integer,
        "string" => Type::String,
        "point" => Type::Point,
        "vector" => Type::Vector,
        "normal" => Type::Normal,
        "color" => Type::Color,
        "hpoint" => Type::HPoint,
        "matrix" => Type::Matrix,
        "mpoint" => Type::MPoint,
        "bool" => Type::Bool,
        _ => return None,
    })
}

/// The RIB spelling of a class.
pub fn class_name(c: Class) -> &'static str {
    match c {
        Class::Constant => "constant",
        Class::Uniform => "uniform",
        Class::Varying => "varying",
        Class::Vertex => "vertex",
        Class::FaceVarying => "facevarying",
        Class::FaceVertex => "facevertex",
    }
}

/// The RIB spelling of a type.
pub fn type_name(t: Type) -> &'static str {
    match t {
        Type::Float => "float",
        Type::Integer => "integer",
        Type::String => "string",
        Type::Point => "point",
        Type::Vector => "vector",
        Type::Normal => "normal",
        Type::Color => "color",
        Type::HPoint => "hpoint",
        Type::Matrix => "matrix",
        Type::MPoint => "mpoint",
        Type::Bool => "bool",
    }
}

/// Writes a declaration as RIB text (`"uniform float[2]"`).
pub fn decl_to_string(d: &Decl) -> String {
    if d.array == 1 { format!("{} {}", class_name(d.class), type_name(d.ty)) } else { format!("{} {}[{}]", class_name(d.class), type_name(d.ty), d.array) }
}

/// Parses `[class] type[[n]] [name]`; returns the declaration and the name if one was given.
/// The class defaults to uniform, as RISpec says.
pub fn parse_declaration(text: &str) -> Result<(Decl, Option<&str>), DeclError> {
    let mut words = text.split_whitespace().peekable();
    let first = words.next().ok_or(DeclError::Empty)?;
    let (class, type_word) = match parse_class(first) {
        Some(c) => (c, words.next().ok_or_else(|| DeclError::Malformed(text.to_string()))?),
        None => (Class::Uniform, first),
    };
    let (base, mut array_part) = match type_word.find('[') {
        Some(i) => (&type_word[..i], Some(type_word[i..].to_string())),
        None => (type_word, None),
    };
    // Tolerate `float [2] name` (space before the size) and `float [ 2 ]` (spaces inside it).
    if array_part.is_none() && words.peek().is_some_and(|w| w.starts_with('[')) {
        array_part = words.next().map(str::to_string);
    }
    while let Some(a) = array_part.as_mut().filter(|a| !a.ends_with(']')) {
        let Some(w) = words.next() else { break };
        a.push_str(w);
    }
    let ty = parse_type(base).ok_or_else(|| DeclError::UnknownType(base.to_string()))?;
    let array = match array_part {
        None => 1,
        Some(a) => {
            let inner = a.strip_prefix('[').and_then(|s| s.strip_suffix(']')).ok_or_else(|| DeclError::BadArray(text.to_string()))?;
            match inner.trim().parse::<u32>() {
                Ok(n) if n > 0 => n,
                _ => return Err(DeclError::BadArray(text.to_string())),
            }
        }
    };
    let name = words.next();
    if words.next().is_some() {
        return Err(DeclError::Malformed(text.to_string()));
    }
    Ok((Decl { class, ty, array }, name))
}

/// The RISpec 3.2 predeclared names (plus common standard-shader parameters).
const STANDARD: &[(&str, &str)] = &[
    ("P", "vertex point"),
    ("Pz", "vertex float"),
    ("Pw", "vertex hpoint"),
    ("N", "varying normal"),
    ("Ng", "varying normal"),
    ("Np", "uniform normal"),
    ("Cs", "varying color"),
    ("Os", "varying color"),
    ("s", "varying float"),
    ("t", "varying float"),
    ("st", "varying float[2]"),
    ("u", "varying float"),
    ("v", "varying float"),
    ("width", "varying float"),
    ("constantwidth", "constant float"),
    ("Ka", "uniform float"),
    ("Kd", "uniform float"),
    ("Ks", "uniform float"),
    ("Kr", "uniform float"),
    ("Km", "uniform float"),
    ("roughness", "uniform float"),
    ("specularcolor", "uniform color"),
    ("intensity", "uniform float"),
    ("lightcolor", "uniform color"),
    ("from", "uniform point"),
    ("to", "uniform point"),
    ("coneangle", "uniform float"),
    ("conedeltaangle", "uniform float"),
    ("beamdistribution", "uniform float"),
    ("fov", "uniform float"),
    ("texturename", "uniform string"),
    ("amplitude", "uniform float"),
    ("mindistance", "uniform float"),
    ("maxdistance", "uniform float"),
    ("distance", "uniform float"),
    ("background", "uniform color"),
    ("sphere", "uniform float"),
    ("coordinatesystem", "uniform string"),
    ("name", "uniform string"),
    ("origin", "uniform integer[2]"),
    ("shadowname", "uniform string"),
    ("jitter", "uniform integer"),
    ("depthfilter", "uniform string"),
    ("compression", "uniform string"),
    ("quantize", "uniform float[4]"),
    ("dither", "uniform float"),
    ("gain", "uniform float"),
    ("gamma", "uniform float"),
    ("bias", "uniform float"),
    ("blur", "uniform float"),
    ("samples", "uniform float"),
    ("ringscale", "uniform float"),
    ("txtscale", "uniform float"),
];

/// Known `Option`/`Attribute` parameters, keyed by `"category:name"`.
const NAMESPACED: &[(&str, &str)] = &[
    ("searchpath:shader", "uniform string"),
    ("searchpath:archive", "uniform string"),
    ("searchpath:texture", "uniform string"),
    ("searchpath:display", "uniform string"),
    ("searchpath:procedural", "uniform string"),
    ("searchpath:resource", "uniform string"),
    ("limits:bucketsize", "uniform integer[2]"),
    ("limits:gridsize", "uniform integer"),
    ("limits:texturememory", "uniform integer"),
    ("limits:eyesplits", "uniform integer"),
    // This renderer's own: "stitch" (the default) or "none".
    ("reyes:crackprevention", "uniform string"),
    ("reyes:occlusionculling", "uniform integer"),
    ("reyes:quietbuckets", "uniform integer"),
    // "prman" (the default: 8/roughness, as PRMan, BMRT and Aqsis) or "rispec" (1/roughness).
    ("reyes:specularconvention", "uniform string"),
    ("reyes:skewconvention", "uniform string"),
    // Attribute: "segments" (the default, as Aqsis draws linear curves) or "miter".
    ("reyes:linearjoin", "uniform string"),
    ("limits:zthreshold", "uniform color"),
    ("limits:othreshold", "uniform color"),
    ("statistics:endofframe", "uniform integer"),
    ("statistics:filename", "uniform string"),
    ("statistics:renderinfo", "uniform integer"),
    ("hider:jitter", "uniform integer"),
    ("hider:depthfilter", "uniform string"),
    ("shutter:offset", "uniform float"),
    ("shadow:bias", "uniform float"),
    ("shadow:bias0", "uniform float"),
    ("shadow:bias1", "uniform float"),
    ("render:bucketorder", "uniform string"),
    ("identifier:name", "uniform string"),
    ("identifier:object", "uniform string"),
    ("displacementbound:sphere", "uniform float"),
    ("displacementbound:coordinatesystem", "uniform string"),
    ("trimcurve:sense", "uniform string"),
    ("dice:binary", "uniform integer"),
    ("dice:rasterorient", "uniform integer"),
    ("visibility:camera", "uniform integer"),
    ("visibility:trace", "uniform integer"),
    ("visibility:transmission", "uniform string"),
    ("visibility:photon", "uniform integer"),
    ("visibility:diffuse", "uniform integer"),
    ("visibility:specular", "uniform integer"),
    ("light:shadows", "uniform string"),
    ("cull:backfacing", "uniform integer"),
    ("cull:hidden", "uniform integer"),
    ("sides:backfacetolerance", "uniform float"),
    ("sides:doubleshaded", "uniform integer"),
    ("stochastic:sigma", "uniform integer"),
    ("stochastic:pixelsamples", "uniform integer[2]"),
    ("System:SqShadowBias", "uniform float"),
];

/// The declaration table: predeclared names plus every `Declare` seen so far.
#[derive(Clone, Debug)]
pub struct DeclTable {
    names: HashMap<String, Decl>,
}

impl Default for DeclTable {
    fn default() -> Self {
        Self::new()
    }
}

impl DeclTable {
    /// A table seeded with the standard names.
    pub fn new() -> Self {
        let mut names = HashMap::new();
        for (name, d) in STANDARD.iter().chain(NAMESPACED) {
            if let Ok((decl, _)) = parse_declaration(d) {
                names.insert((*name).to_string(), decl);
            }
        }
        Self { names }
    }

    /// Records `Declare name declaration`.
    pub fn declare(&mut self, name: &str, declaration: &str) -> Result<Decl, DeclError> {
        // `Declare "foo" "float float"` names the parameter twice, and a name with spaces could
        // never be used: both are mistakes, not declarations.
        let (decl, extra) = parse_declaration(declaration)?;
        if extra.is_some() || name.is_empty() || name.contains(char::is_whitespace) {
            return Err(DeclError::Malformed(format!("Declare \"{name}\" \"{declaration}\"")));
        }
        self.names.insert(name.to_string(), decl);
        Ok(decl)
    }

    /// The declaration of a bare name; `category` (the Option/Attribute name) is tried first as
    /// `"category:name"`.
    pub fn lookup(&self, name: &str, category: Option<&str>) -> Option<Decl> {
        if let Some(cat) = category {
            let key = format!("{cat}:{name}");
            if let Some(d) = self.names.get(&key) {
                return Some(*d);
            }
        }
        self.names.get(name).copied()
    }

    /// True when `name` has exactly `decl` as its table declaration (so writers may omit it).
    pub fn is_declared_as(&self, name: &str, decl: &Decl) -> bool {
        self.names.get(name) == Some(decl)
    }

    /// Resolves a parameter token: an inline declaration (`"uniform float Kd"`) or a bare name.
    /// Returns the bare name and its declaration (`None` when unknown), or the error of a
    /// malformed inline declaration.
    pub fn resolve<'t>(&self, token: &'t str, category: Option<&str>) -> Result<(&'t str, Option<Decl>), DeclError> {
        let trimmed = token.trim();
        if !trimmed.contains(char::is_whitespace) && !trimmed.contains('[') {
            return Ok((trimmed, self.lookup(trimmed, category)));
        }
        let (decl, name) = parse_declaration(trimmed)?;
        match name {
            Some(n) => Ok((n, Some(decl))),
            None => Err(DeclError::Malformed(token.to_string())),
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn inline_declarations_parse() {
        let t = DeclTable::new();
        assert_eq!(t.resolve("uniform float Kd", None).unwrap(), ("Kd", Some(Decl { class: Class::Uniform, ty: Type::Float, array: 1 })));
        assert_eq!(t.resolve("varying color Cs", None).unwrap().1, Some(Decl { class: Class::Varying, ty: Type::Color, array: 1 }));
        assert_eq!(t.resolve("float[2] foo", None).unwrap(), ("foo", Some(Decl { class: Class::Uniform, ty: Type::Float, array: 2 })));
        assert_eq!(t.resolve("constant string[3] names", None).unwrap(), ("names", Some(Decl { class: Class::Constant, ty: Type::String, array: 3 })));
        assert_eq!(t.resolve("float [2] bar", None).unwrap().1.map(|d| d.array), Some(2));
    }

    #[test]
    fn standard_names_are_predeclared() {
        let t = DeclTable::new();
        assert_eq!(t.lookup("P", None), Some(Decl { class: Class::Vertex, ty: Type::Point, array: 1 }));
        assert_eq!(t.lookup("st", None).map(|d| d.scalars_per_value()), Some(2));
        assert_eq!(t.lookup("Pw", None).map(|d| d.ty), Some(Type::HPoint));
        assert_eq!(t.lookup("nosuch", None), None);
        assert_eq!(t.lookup("archive", Some("searchpath")).map(|d| d.ty), Some(Type::String));
    }

    #[test]
    fn declare_overrides() {
        let mut t = DeclTable::new();
        t.declare("Kd", "varying float").unwrap();
        assert_eq!(t.lookup("Kd", None).map(|d| d.class), Some(Class::Varying));
        assert!(t.declare("x", "uniform banana").is_err());
    }

    #[test]
    fn malformed_declarations_are_errors() {
        assert!(matches!(parse_declaration("float[0] x"), Err(DeclError::BadArray(_))));
        assert!(matches!(parse_declaration("float x y"), Err(DeclError::Malformed(_))));
        assert_eq!(parse_declaration("uniform   float [ 3 ] x").map(|(d, n)| (d.array, n)), Ok((3, Some("x"))));
        let mut t = DeclTable::default();
        assert!(matches!(t.declare("d1", "float float"), Err(DeclError::Malformed(_))), "a second type word is no declaration");
        assert!(matches!(t.declare("uniform float foo", "uniform float"), Err(DeclError::Malformed(_))), "a name with spaces");
        assert!(t.declare("d2", "varying color").is_ok());
        assert!(matches!(parse_declaration(""), Err(DeclError::Empty)));
        let t = DeclTable::new();
        assert!(t.resolve("uniform float", None).is_err());
    }

    #[test]
    fn declaration_text_round_trips() {
        for s in ["uniform float", "vertex point", "constant string[3]", "facevarying color[2]"] {
            let (d, _) = parse_declaration(s).unwrap();
            assert_eq!(decl_to_string(&d), s);
        }
    }
}
