//! The request vocabulary: every RenderMan request the front end knows, written once.
//!
//! Each row of the table at the bottom gives a request's variant, its RIB spelling (when it is
//! not the variant name), its fields in RIB order with the label its positional arguments carry
//! in messages, and how its parameter list is read. From the table come [`Request`] itself,
//! [`Request::name`], [`Request::group`], [`Request::geometry_params`], the parser's reading of
//! positional arguments and the writer's writing of them, so they cannot drift apart.
//!
//! A field is read and written by its type (`f32` a number, `i32` an integer, `bool` an
//! integer flag, `[f32; N]` exactly N numbers bare or bracketed, `Vec<_>` an array, `String`,
//! `LightHandle`, `BasisSpec`, `ParamList` the trailing parameter list). Row syntax:
//!
//! - `Name;` — no arguments.
//! - `Name(field: Type = "label");` — one argument, a tuple variant.
//! - `Name { a: Type = "label", b: Type, params: ParamList => reader(arg) }` — fields in RIB
//!   order; the label defaults to the field name; `=> reader(arg)` reads the parameter list
//!   with a `Parser` method (`primvars()` marks a geometry request's primitive variables,
//!   `category(name)` and `shader(name)` type undeclared names by the request's own name).
//! - `{ [a, b, c] = "label"; ... }` — leading `f32` fields read as one group of numbers (so
//!   `Sphere [1 -1 1] 360` reads as `Sphere 1 -1 1 360`, and a short group is one error).
//! - `as "spelling"` — the RIB spelling when it is not the variant name (`version`).
//! - `parse f` / `write f` — the irregular few: a `Parser` method reads the arguments, or a
//!   function of the fields writes them.

use super::parser::{Parser, Positional, R, Source};
use super::request::{Arg, BasisSpec, LightHandle, ObjectHandle, ParamList, RibMatrix};
use super::writer::{self, Emit, WriteArg};
use serde::{Deserialize, Serialize};

/// The part of the interface a request belongs to (the table's sections): the scene builder
/// hands each group to its own file.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum RequestGroup {
    /// Blocks, declarations, archives, conditionals, motion.
    Structure,
    /// Camera, image and hider options (fixed for a frame at WorldBegin).
    Options,
    /// Shading and geometric attributes (scoped by AttributeBegin/End).
    Attributes,
    /// The current transformation and named coordinate systems.
    Transforms,
    /// Primitives.
    Geometry,
    /// Texture, environment, shadow and brick map making.
    Textures,
    /// A request the front end does not know.
    Unknown,
}

/// `stringify!` of the variant unless the row gives a spelling.
macro_rules! rib_spelling {
    ([$spelling:literal] $name:ident) => {
        $spelling
    };
    ([] $name:ident) => {
        stringify!($name)
    };
}

/// A field's label: given, or the field's name.
macro_rules! field_label {
    ([$label:literal] $field:ident) => {
        $label
    };
    ([] $field:ident) => {
        stringify!($field)
    };
}

/// Reads one field: by its type, or by the parser method the row names.
macro_rules! read_field {
    ($p:ident $s:ident $ty:ty, $label:expr, []) => {
        <$ty as Positional>::read($p, $s, $label)?
    };
    ($p:ident $s:ident $ty:ty, $label:expr, [$reader:ident $($arg:ident)?]) => {
        $p.$reader($s $(, &$arg)?)?
    };
}

/// Number of identifiers: a group's size.
macro_rules! count {
    () => { 0 };
    ($head:ident $($tail:ident)*) => { 1 + count!($($tail)*) };
}

/// The positional arguments of one row: the row's own parser method, or its fields in order.
macro_rules! parse_row {
    ($p:ident $s:ident [$custom:ident] $($rest:tt)*) => {
        $p.$custom($s)
    };
    ($p:ident $s:ident [] $name:ident) => {
        Ok(Request::$name)
    };
    ($p:ident $s:ident [] $name:ident ($field:ident : $ty:ty, $label:expr)) => {
        Ok(Request::$name(read_field!($p $s $ty, $label, [])))
    };
    ($p:ident $s:ident [] $name:ident { $([$($group:ident),+] $glabel:expr)?; $($field:ident : $ty:ty, $label:expr, [$($reader:tt)*]);* }) => {{
        $( let [$($group),+] = $s.fixed::<{ count!($($group)+) }>($glabel)?; )?
        $( let $field = read_field!($p $s $ty, $label, [$($reader)*]); )*
        Ok(Request::$name { $($($group,)+)? $($field),* })
    }};
}

/// Writes the positional arguments of one row (whose fields are bound by name).
macro_rules! write_row {
    ($e:ident [$custom:ident] $($field:ident)*) => {
        writer::$custom($e, $($field),*)
    };
    ($e:ident [] $($field:ident)*) => {{
        $( WriteArg::write($field, $e)?; )*
        Ok(())
    }};
}

/// The field a row marks as its primitive variables (`=> primvars()`), if any.
macro_rules! primvars_field {
    () => {
        None
    };
    ($field:ident [primvars] $($rest:tt)*) => {
        Some($field)
    };
    ($field:ident [$($reader:ident $($arg:ident)?)?] $($rest:tt)*) => {
        primvars_field!($($rest)*)
    };
}

/// Generates the vocabulary from the table below (the module doc gives the row syntax).
macro_rules! requests {
    ($(
        $group:ident {
            $(
                $(#[$meta:meta])*
                $name:ident
                $( ( $tfield:ident : $tty:ty $(= $tlabel:literal)? ) )?
                $( {
                    $( [ $($gfield:ident),+ ] = $glabel:literal ; )?
                    $( $field:ident : $fty:ty $(= $label:literal)? $(=> $reader:ident ( $($rarg:ident)? ))? ),* $(,)?
                } )?
                $( as $spelling:literal )?
                $( parse $parse_fn:ident )?
                $( write $write_fn:ident )?
                ;
            )*
        }
    )*) => {
        /// Every RenderMan Interface request, typed (one variant per row of the vocabulary table).
        #[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
        #[allow(missing_docs)] // variant fields are the RISpec argument names
        pub enum Request {
            $($(
                $(#[$meta])*
                $name $( ($tty) )? $( { $($($gfield: f32,)+)? $($field: $fty),* } )?,
            )*)*
            /// A request name the front end does not know (reported as a located warning).
            Unknown { name: String, args: Vec<Arg> },
        }

        impl Request {
            /// The request name (the variant's; RIB spells `Version` as `version`).
            pub fn name(&self) -> &str {
                match self {
                    $($( Request::$name { .. } => stringify!($name), )*)*
                    Request::Unknown { name, .. } => name.as_str(),
                }
            }

            /// The part of the interface the request belongs to.
            pub fn group(&self) -> RequestGroup {
                match self {
                    $($( Request::$name { .. } => RequestGroup::$group, )*)*
                    Request::Unknown { .. } => RequestGroup::Unknown,
                }
            }

            /// The parameter list of a geometry request (primitive variables), `None` for the others.
            #[allow(unused_variables)] // each arm binds every field; one is returned at most
            pub fn geometry_params(&self) -> Option<&ParamList> {
                match self {
                    $($( Request::$name $( ($tfield) )? $( { $($($gfield,)+)? $($field),* } )? => primvars_field!($($( $field [$($reader $($rarg)?)?] )*)?), )*)*
                    Request::Unknown { .. } => None,
                }
            }

            /// [`Request::geometry_params`], mutable.
            #[allow(unused_variables)]
            pub fn geometry_params_mut(&mut self) -> Option<&mut ParamList> {
                match self {
                    $($( Request::$name $( ($tfield) )? $( { $($($gfield,)+)? $($field),* } )? => primvars_field!($($( $field [$($reader $($rarg)?)?] )*)?), )*)*
                    Request::Unknown { .. } => None,
                }
            }

            /// The RIB spelling of every request in the table, with its group.
            pub const VOCABULARY: &[(&str, RequestGroup)] = &[$($( (rib_spelling!([$($spelling)?] $name), RequestGroup::$group), )*)*];
        }

        /// Reads the positional arguments (and parameter list) of the request spelled `name`;
        /// `unlisted` reads a request the table does not have. (One `R<Request>` straight from
        /// the row: wrapping it in an `Option` cost a copy of every request.)
        pub(super) fn parse_known(
            p: &mut Parser<'_, '_>,
            s: &mut Source<'_>,
            name: &str,
            unlisted: impl FnOnce(&mut Parser<'_, '_>, &mut Source<'_>) -> R<Request>,
        ) -> R<Request> {
            match name {
                $($(
                    rib_spelling!([$($spelling)?] $name) => parse_row!(p s [$($parse_fn)?] $name
                        $( ($tfield : $tty, field_label!([$($tlabel)?] $tfield)) )?
                        $( { $([$($gfield),+] $glabel)?; $( $field : $fty, field_label!([$($label)?] $field), [$($reader $($rarg)?)?] );* } )?),
                )*)*
                _ => unlisted(p, s),
            }
        }

        /// Writes a request's name and positional arguments (and parameter list), without the
        /// end of the request.
        pub(super) fn write_known<E: Emit>(e: &mut E, req: &Request) -> std::io::Result<()> {
            match req {
                $($(
                    Request::$name $( ($tfield) )? $( { $($($gfield,)+)? $($field),* } )? => {
                        e.request(rib_spelling!([$($spelling)?] $name))?;
                        write_row!(e [$($write_fn)?] $($tfield)? $($($($gfield)+)? $($field)*)?)
                    }
                )*)*
                Request::Unknown { name, args } => {
                    e.request(name)?;
                    args.iter().try_for_each(|a| WriteArg::write(a, e))
                }
            }
        }

        /// One value of every request in the table, built from sample field values (for the
        /// round-trip test that pins the table).
        #[cfg(test)]
        pub(super) fn samples() -> Vec<Request> {
            vec![$($(
                Request::$name $( (<$tty as Sample>::sample()) )? $( { $($($gfield: 0.5,)+)? $($field: <$fty as Sample>::sample()),* } )?,
            )*)*]
        }
    };
}

requests! {
    Structure {
        Version(version: f32) as "version";
        Declare { name: String, declaration: String };
        FrameBegin(frame: i32 = "frame number") parse frame_begin;
        FrameEnd;
        WorldBegin;
        WorldEnd;
        AttributeBegin;
        AttributeEnd;
        TransformBegin;
        TransformEnd;
        SolidBegin(operation: String);
        SolidEnd;
        ObjectBegin(handle: ObjectHandle = "object handle");
        ObjectEnd;
        ObjectInstance(handle: ObjectHandle = "object handle");
        MotionBegin(times: Vec<f32>) parse motion_begin;
        MotionEnd;
        ArchiveBegin { name: String = "archive name", params: ParamList };
        ArchiveEnd;
        /// Emitted by the parser when it starts reading an archive (ReadArchive or inline), for
        /// targets that report archives read; the archive's requests follow.
        ReadArchive { name: String = "archive name", params: ParamList };
        IfBegin(condition: String);
        ElseIf(condition: String);
        Else;
        IfEnd;
        ErrorHandler(handler: String);
    }
    Options {
        Format { xres: i32 = "xresolution", yres: i32 = "yresolution", pixel_aspect: f32 = "pixel aspect ratio" };
        FrameAspectRatio(ratio: f32 = "frame aspect ratio");
        ScreenWindow { [left, right, bottom, top] = "ScreenWindow"; };
        CropWindow { [xmin, xmax, ymin, ymax] = "CropWindow"; };
        Projection { name: String = "projection", params: ParamList };
        Clipping { near: f32, far: f32 };
        ClippingPlane { [x, y, z, nx, ny, nz] = "ClippingPlane"; };
        DepthOfField { fstop: f32, focal_length: f32, focal_distance: f32 } parse depth_of_field write depth_of_field;
        Shutter { open: f32, close: f32 };
        PixelVariance(variation: f32);
        PixelSamples { x: f32 = "xsamples", y: f32 = "ysamples" };
        PixelFilter { name: String = "filter", xwidth: f32, ywidth: f32 };
        Exposure { gain: f32, gamma: f32 };
        Imager { name: String = "imager", params: ParamList => shader_params_of(name) };
        Quantize { kind: String = "type", one: i32, min: i32, max: i32, dither: f32 = "dither amplitude" };
        Display { name: String = "display name", driver: String = "display type", mode: String = "display mode", params: ParamList };
        Hider { name: String = "hider", params: ParamList => category_params(name) };
        ColorSamples { n_rgb: Vec<f32> = "nRGB", rgb_n: Vec<f32> = "RGBn" };
        RelativeDetail(detail: f32 = "relative detail");
        Option { name: String = "option name", params: ParamList => category_params(name) };
        Camera { name: String = "camera name", params: ParamList };
    }
    Attributes {
        Attribute { name: String = "attribute name", params: ParamList => category_params(name) };
        Color(color: [f32; 3] = "Color");
        Opacity(opacity: [f32; 3] = "Opacity");
        TextureCoordinates(st: [f32; 8] = "TextureCoordinates");
        Surface { name: String = "shader name", params: ParamList => shader_params_of(name) };
        Displacement { name: String = "shader name", params: ParamList => shader_params_of(name) };
        Atmosphere { name: String = "shader name", params: ParamList => shader_params_of(name) };
        Interior { name: String = "shader name", params: ParamList => shader_params_of(name) };
        Exterior { name: String = "shader name", params: ParamList => shader_params_of(name) };
        ShaderLayer { kind: String = "shader type", name: String = "shader name", layer: String = "layer name", params: ParamList => shader_params_of(name) };
        ConnectShaderLayers { kind: String = "shader type", from_layer: String = "layer name", output: String = "variable name", to_layer: String = "layer name", input: String = "variable name" };
        LightSource { name: String, handle: LightHandle, params: ParamList } parse light_source;
        AreaLightSource { name: String, handle: LightHandle, params: ParamList } parse area_light_source;
        Illuminate { light: LightHandle = "light handle", on: bool = "onoff" };
        ShadingRate(rate: f32 = "shading rate");
        ShadingInterpolation(interpolation: String);
        Matte(on: bool = "onoff");
        Bound(bound: [f32; 6] = "Bound");
        Detail(bound: [f32; 6] = "Detail");
        DetailRange(range: [f32; 4] = "DetailRange");
        GeometricApproximation { kind: String = "type", value: f32 };
        Orientation(orientation: String);
        ReverseOrientation;
        Sides(sides: i32);
        Basis { ubasis: BasisSpec, ustep: i32, vbasis: BasisSpec, vstep: i32 };
        TrimCurve { ncurves: Vec<i32>, order: Vec<i32>, knot: Vec<f32>, min: Vec<f32>, max: Vec<f32>, n: Vec<i32>, u: Vec<f32>, v: Vec<f32>, w: Vec<f32> };
    }
    Transforms {
        Identity;
        Transform(matrix: RibMatrix = "Transform");
        ConcatTransform(matrix: RibMatrix = "ConcatTransform");
        Perspective(fov: f32);
        Translate(delta: [f32; 3] = "Translate");
        Rotate { angle: f32, axis: [f32; 3] } parse rotate write rotate;
        Scale(scale: [f32; 3] = "Scale");
        Skew { angle: f32, d1: [f32; 3], d2: [f32; 3] } parse skew write skew;
        CoordinateSystem(space: String = "space name");
        ScopedCoordinateSystem(space: String = "space name");
        CoordSysTransform(space: String = "space name");
    }
    Geometry {
        Polygon { params: ParamList => primvars() };
        GeneralPolygon { nverts: Vec<i32>, params: ParamList => primvars() };
        PointsPolygons { nverts: Vec<i32>, verts: Vec<i32> = "vertices", params: ParamList => primvars() };
        PointsGeneralPolygons { nloops: Vec<i32>, nverts: Vec<i32>, verts: Vec<i32> = "vertices", params: ParamList => primvars() };
        Patch { kind: String = "type", params: ParamList => primvars() };
        PatchMesh { kind: String = "type", nu: i32, uwrap: String, nv: i32, vwrap: String, params: ParamList => primvars() };
        NuPatch { nu: i32, uorder: i32, uknot: Vec<f32>, umin: f32, umax: f32, nv: i32, vorder: i32, vknot: Vec<f32>, vmin: f32, vmax: f32, params: ParamList => primvars() };
        SubdivisionMesh { scheme: String, nverts: Vec<i32>, verts: Vec<i32>, tags: Vec<String>, nargs: Vec<i32>, intargs: Vec<i32>, floatargs: Vec<f32>, params: ParamList => primvars() } parse subdivision_mesh;
        Sphere { [radius, zmin, zmax, thetamax] = "Sphere"; params: ParamList => primvars() };
        Cone { [height, radius, thetamax] = "Cone"; params: ParamList => primvars() };
        Cylinder { [radius, zmin, zmax, thetamax] = "Cylinder"; params: ParamList => primvars() };
        Hyperboloid { p1: [f32; 3], p2: [f32; 3], thetamax: f32, params: ParamList => primvars() } parse hyperboloid write hyperboloid;
        Paraboloid { [rmax, zmin, zmax, thetamax] = "Paraboloid"; params: ParamList => primvars() };
        Disk { [height, radius, thetamax] = "Disk"; params: ParamList => primvars() };
        Torus { [major_radius, minor_radius, phimin, phimax, thetamax] = "Torus"; params: ParamList => primvars() };
        Points { params: ParamList => primvars() };
        Curves { kind: String = "type", nvertices: Vec<i32>, wrap: String, params: ParamList => primvars() };
        Blobby { nleaf: i32, code: Vec<i32>, floats: Vec<f32>, strings: Vec<String>, params: ParamList => primvars() };
        Procedural { kind: String = "procedural", args: Vec<String> = "arguments", bound: [f32; 6] };
        Geometry { kind: String = "type", params: ParamList };
    }
    Textures {
        MakeTexture { picture: String, texture: String, swrap: String, twrap: String, filter: String, swidth: f32, twidth: f32, params: ParamList };
        MakeLatLongEnvironment { picture: String, texture: String, filter: String, swidth: f32, twidth: f32, params: ParamList };
        MakeCubeFaceEnvironment { faces: Vec<String>, texture: String, fov: f32, filter: String, swidth: f32, twidth: f32, params: ParamList } parse cube_face_environment write cube_face_environment;
        MakeShadow { picture: String, texture: String, params: ParamList };
        MakeBrickMap { ptcs: Vec<String> = "point clouds", brickmap: String = "brick map", params: ParamList };
    }
}

/// A value of each positional type that writes and reads back as itself (the vocabulary's
/// round-trip test builds one request of every kind from them).
#[cfg(test)]
trait Sample {
    fn sample() -> Self;
}

#[cfg(test)]
mod sample_values {
    use super::*;
    use crate::rib::request::{Class, Decl, Param, ParamValue, Type};
    impl Sample for f32 {
        fn sample() -> Self {
            0.25
        }
    }
    impl Sample for i32 {
        fn sample() -> Self {
            3
        }
    }
    impl Sample for bool {
        fn sample() -> Self {
            true
        }
    }
    impl Sample for String {
        fn sample() -> Self {
            "s".into()
        }
    }
    impl Sample for Vec<f32> {
        fn sample() -> Self {
            vec![0.5, -1.5]
        }
    }
    impl Sample for Vec<i32> {
        fn sample() -> Self {
            vec![1, 2]
        }
    }
    /// Six, so that MakeCubeFaceEnvironment's faces are whole.
    impl Sample for Vec<String> {
        fn sample() -> Self {
            ["a", "b", "c", "d", "e", "f"].map(String::from).to_vec()
        }
    }
    impl<const N: usize> Sample for [f32; N] {
        fn sample() -> Self {
            std::array::from_fn(|i| i as f32 + 0.5)
        }
    }
    impl Sample for LightHandle {
        fn sample() -> Self {
            LightHandle::Int(7)
        }
    }
    impl Sample for BasisSpec {
        fn sample() -> Self {
            BasisSpec::Named("catmull-rom".into())
        }
    }
    /// One declared float, so that the parameter list is written and read too.
    impl Sample for ParamList {
        fn sample() -> Self {
            let decl = Some(Decl { class: Class::Uniform, ty: Type::Float, array: 1 });
            ParamList(vec![Param { name: "Ka".into(), decl, value: ParamValue::Float(vec![0.5]) }])
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use crate::rib::parser::parse_one;
    use crate::rib::{BinaryRibWriter, RibWriter};

    /// A request written by its row alone (the writer target turns archive requests into
    /// comments, their contents being expanded already).
    fn written<E: Emit>(mut e: E, req: &Request) -> E {
        write_known(&mut e, req).unwrap();
        e.end().unwrap();
        e
    }

    /// The promise of the table: whatever a row declares, the writer writes and the parser
    /// reads back as the same request, in both encodings, under the name it is listed by.
    #[test]
    fn every_request_in_the_vocabulary_round_trips_through_writer_and_parser() {
        let samples = samples();
        assert_eq!(samples.len(), Request::VOCABULARY.len());
        for (req, (spelling, group)) in samples.iter().zip(Request::VOCABULARY) {
            assert_eq!(req.group(), *group, "{spelling}");
            assert!(req.name().eq_ignore_ascii_case(spelling), "{} listed as {spelling}", req.name());
            let text = written(RibWriter::new(Vec::new()), req).into_inner().unwrap();
            let text = String::from_utf8(text).unwrap();
            assert!(text.starts_with(spelling), "{text}");
            assert_eq!(parse_one(text.as_bytes()).as_ref(), Ok(req), "ASCII {text}");
            let binary = written(BinaryRibWriter::new(Vec::new()), req).into_inner().unwrap();
            assert_eq!(parse_one(&binary).as_ref(), Ok(req), "binary {text}");
        }
    }

    #[test]
    fn names_are_unique_and_primitive_variables_belong_to_geometry() {
        let mut names: Vec<&str> = Request::VOCABULARY.iter().map(|(n, _)| *n).collect();
        names.sort_unstable();
        names.dedup();
        assert_eq!(names.len(), Request::VOCABULARY.len());
        for req in samples() {
            if req.geometry_params().is_some() {
                assert_eq!(req.group(), RequestGroup::Geometry, "{}", req.name());
            }
        }
        assert!(samples().iter().filter(|r| r.geometry_params().is_some()).count() == 18, "the primitives with primitive variables");
    }
}
