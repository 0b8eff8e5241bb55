//! Front-end tests over whole RIB texts: request families, every diagnostic kind with its exact
//! location, archives and confinement, limits, gzip and binary RIB, writer round trips, and the
//! checker over the shared scene collection.

#![allow(clippy::unwrap_used)]

use super::check::check_files;
use super::writer::requests_to_string;
use super::*;
use std::path::{Path, PathBuf};

#[derive(Default)]
struct Collect {
    reqs: Vec<(Request, SourceLoc)>,
    diags: Vec<Diagnostic>,
    comments: Vec<(String, SourceLoc)>,
}

impl RiTarget for Collect {
    fn request(&mut self, req: Request, loc: &SourceLoc) -> Result<(), TargetAbort> {
        self.reqs.push((req, loc.clone()));
        Ok(())
    }
    fn diagnostic(&mut self, diag: Diagnostic) {
        self.diags.push(diag);
    }
    fn structure_comment(&mut self, text: &str, loc: &SourceLoc) {
        self.comments.push((text.to_string(), loc.clone()));
    }
}

impl Collect {
    fn requests(&self) -> Vec<Request> {
        self.reqs.iter().map(|(r, _)| r.clone()).collect()
    }
    fn errors(&self) -> Vec<&Diagnostic> {
        self.diags.iter().filter(|d| d.severity == Severity::Error).collect()
    }
    /// `(code, line, col)` of every diagnostic.
    fn codes(&self) -> Vec<(&'static str, u32, u32)> {
        self.diags.iter().map(|d| (d.code, d.loc.line, d.loc.col)).collect()
    }
}

fn opts() -> ParseOptions {
    ParseOptions::for_scene(Path::new("t.rib"))
}

fn parse(text: &str) -> Collect {
    let mut c = Collect::default();
    parse_bytes("t.rib", text.as_bytes(), &opts(), &mut c).expect("parse");
    c
}

fn parse_ok(text: &str) -> Vec<Request> {
    let c = parse(text);
    assert!(c.diags.is_empty(), "unexpected diagnostics: {:#?}", c.diags);
    c.requests()
}

fn decl(class: Class, ty: Type, array: u32) -> Option<Decl> {
    Some(Decl { class, ty, array })
}

fn fparam(name: &str, d: Option<Decl>, v: &[f32]) -> Param {
    Param { name: name.into(), decl: d, value: ParamValue::Float(v.to_vec()) }
}

fn pts(n: usize) -> String {
    (0..n * 3).map(|i| format!("{}", i % 7)).collect::<Vec<_>>().join(" ")
}

// ---- request families -------------------------------------------------------------------------

#[test]
fn structure_requests_parse() {
    let r = parse_ok(
        "version 3.03\nFrameBegin 1\nWorldBegin\nAttributeBegin\nTransformBegin\nTransformEnd\nAttributeEnd\n\
         SolidBegin \"union\"\nSolidEnd\nObjectBegin 1\nObjectEnd\nObjectBegin \"tree\"\nObjectEnd\n\
         ObjectInstance 1\nMotionBegin [0 1]\nTranslate 1 0 0\nTranslate 2 0 0\nMotionEnd\nIfBegin \"0\"\nTranslate 9 9 9\nElseIf \"1\"\nTranslate 3 0 0\nElse\nTranslate 9 9 9\nIfEnd\n\
         ErrorHandler \"print\"\nWorldEnd\nFrameEnd\n",
    );
    use Request::*;
    assert_eq!(
        r,
        vec![
            Version(3.03),
            FrameBegin(1),
            WorldBegin,
            AttributeBegin,
            TransformBegin,
            TransformEnd,
            AttributeEnd,
            SolidBegin("union".into()),
            SolidEnd,
            ObjectBegin(LightHandle::Int(1)),
            ObjectEnd,
            ObjectBegin(LightHandle::Name("tree".into())),
            ObjectEnd,
            ObjectInstance(LightHandle::Int(1)),
            MotionBegin(vec![0.0, 1.0]),
            Translate([1.0, 0.0, 0.0]),
            Translate([2.0, 0.0, 0.0]),
            MotionEnd,
            Translate([3.0, 0.0, 0.0]),
            ErrorHandler("print".into()),
            WorldEnd,
            FrameEnd,
        ]
    );
}

// ---- conditional RIB ---------------------------------------------------------------------------

/// The x of each `Translate` that reached the target: which branches were taken.
fn taken(c: &Collect) -> Vec<f32> {
    c.requests().iter().filter_map(|r| if let Request::Translate(t) = r { Some(t[0]) } else { None }).collect()
}

#[test]
fn only_the_taken_branch_reaches_the_target() {
    let c = parse(
        "Option \"user\" \"string pass\" \"shadow\" \"float level\" [2]\nFrameBegin 7\n\
         IfBegin \"$user:pass == 'beauty'\"\nTranslate 1 0 0\nElseIf \"$user:pass =~ 'sha*' && $Frame == 7\"\nTranslate 2 0 0\nElse\nTranslate 3 0 0\nIfEnd\n\
         IfBegin \"$user:level >= 2\"\nTranslate 4 0 0\nIfEnd\n\
         IfBegin \"!($Frame < 7) || 0\"\nTranslate 5 0 0\nElse\nTranslate 6 0 0\nIfEnd\n\
         IfBegin \"$Frame != 7\"\nTranslate 7 0 0\nElse\nTranslate 8 0 0\nIfEnd\nFrameEnd\n",
    );
    assert!(c.diags.is_empty(), "{:#?}", c.diags);
    assert_eq!(taken(&c), vec![2.0, 4.0, 5.0, 8.0]);
    assert!(!c.requests().iter().any(|r| matches!(r, Request::IfBegin(_) | Request::ElseIf(_) | Request::Else | Request::IfEnd)));
}

#[test]
fn nested_conditionals_and_branches_not_taken_are_not_evaluated() {
    let c = parse(
        "Option \"user\" \"int quality\" [2]\n\
         IfBegin \"$user:quality > 1\"\n  IfBegin \"$user:quality > 2\"\n    Translate 1 0 0\n  Else\n    Translate 2 0 0\n  IfEnd\n\
         Else\n  IfBegin \"this is not evaluated\"\n    Translate 3 0 0\n  ElseIf \"nor (this\"\n  Else\n    Translate 4 0 0\n  IfEnd\n  Translate 5 0 0\nIfEnd\nTranslate 6 0 0\n",
    );
    assert!(c.diags.is_empty(), "{:#?}", c.diags);
    assert_eq!(taken(&c), vec![2.0, 6.0]);
}

#[test]
fn options_set_in_a_frame_are_restored_at_frame_end() {
    let c = parse(
        "FrameBegin 1\nOption \"user\" \"string pass\" \"a\"\nIfBegin \"$user:pass == 'a'\"\nTranslate 1 0 0\nIfEnd\nFrameEnd\n\
         IfBegin \"$user:pass == 'a'\"\nTranslate 2 0 0\nIfEnd\n",
    );
    assert_eq!(taken(&c), vec![1.0]);
    assert_eq!(c.codes(), vec![("condition", 7, 1)], "$user:pass is unset after FrameEnd: {:#?}", c.diags);
    assert!(c.diags[0].message.contains("$user:pass is not set by an Option"), "{}", c.diags[0].message);
}

#[test]
fn requests_in_a_branch_not_taken_have_no_effect() {
    let d = scene_dir(&[(
        "s.rib",
        "IfBegin \"0\"\nDeclare \"foo\" \"uniform float\"\nReadArchive \"missing.rib\"\nOption \"user\" \"string pass\" \"x\"\nAttributeBegin\nIfEnd\nSurface \"plastic\" \"foo\" 1\nIfBegin \"$user:pass == 'x'\"\nTranslate 1 0 0\nIfEnd\n",
    )]);
    let mut c = Collect::default();
    parse_file(&d.path().join("s.rib"), &ParseOptions::for_scene(&d.path().join("s.rib")), &mut c).expect("parse");
    // No archive error, no unclosed AttributeBegin; "foo" stays undeclared; the Option was not set.
    assert_eq!(c.codes(), vec![("unknown-param", 7, 19), ("condition", 8, 1)], "{:#?}", c.diags);
    assert_eq!(taken(&c), Vec::<f32>::new());
}

#[test]
fn malformed_conditions_are_located_errors_and_skip_the_block() {
    let c = parse(
        "IfBegin \"$Frame = 1\"\nTranslate 1 0 0\nElseIf \"1\"\nTranslate 2 0 0\nElse\nTranslate 3 0 0\nIfEnd\n\
         IfBegin \"0\"\nTranslate 4 0 0\nElseIf \"(1\"\nTranslate 5 0 0\nElse\nTranslate 6 0 0\nIfEnd\n\
         Translate 7 0 0\n",
    );
    assert_eq!(taken(&c), vec![7.0]);
    let errors: Vec<String> = c.errors().iter().map(|d| format!("{}:{}: {}", d.loc.line, d.loc.col, d.message)).collect();
    assert_eq!(
        errors,
        vec![
            "1:1: IfBegin \"$Frame = 1\": '=' is not an operator (use '==' or '=~') at offset 7 of the condition; the block is skipped".to_string(),
            "10:1: ElseIf \"(1\": expected ')' at offset 2 of the condition; the block is skipped".to_string(),
        ]
    );
}

#[test]
fn conditional_nesting_errors_are_located() {
    let c =
        parse("Else\nIfEnd\nElseIf \"1\"\nIfBegin \"1\"\nElse\nElse\nTranslate 1 0 0\nIfEnd\nIfBegin \"1\"\nAttributeBegin\nIfEnd\nAttributeEnd\nIfBegin \"0\"\nIfBegin \"1\"\n");
    assert_eq!(
        c.codes(),
        vec![
            ("nesting", 1, 1),    // Else without IfBegin
            ("nesting", 2, 1),    // IfEnd without IfBegin
            ("nesting", 3, 1),    // ElseIf without IfBegin
            ("nesting", 6, 1),    // second Else
            ("nesting", 11, 1),   // IfEnd inside an open AttributeBegin
            ("truncated", 13, 1), // never closed (live IfBegin)
            ("truncated", 14, 1), // never closed (IfBegin in a branch not taken)
        ],
        "{:#?}",
        c.diags
    );
    assert_eq!(taken(&c), Vec::<f32>::new(), "a second Else skips the rest of the block");
}

#[test]
fn option_requests_parse() {
    let r = parse_ok(
        "Format 640 480 1\nFrameAspectRatio 1.333\nScreenWindow -1 1 -.75 .75\nCropWindow [0 1 0 .5]\n\
         Projection \"perspective\" \"fov\" [45]\nClipping .1 1000\nClippingPlane 0 0 1 0 0 -1\nDepthOfField 2.8 1 10\n\
         Shutter 0 1\nPixelVariance .01\nPixelSamples 4 4\nPixelFilter \"gaussian\" 2 2\nExposure 1 2.2\n\
         Imager \"background\" \"background\" [1 1 1]\nQuantize \"rgba\" 255 0 255 .5\n\
         Display \"out.tif\" \"file\" \"rgba\"\nDisplay \"+z.tif\" \"zfile\" \"z\" \"origin\" [0 0]\nHider \"hidden\" \"jitter\" [1]\n\
         ColorSamples [1 0 0 0 1 0 0 0 1] [1 0 0 0 1 0 0 0 1]\nRelativeDetail 1\nOption \"searchpath\" \"shader\" [\"a:&\"]\n\
         Camera \"world\"\n",
    );
    use Request::*;
    assert_eq!(r[0], Format { xres: 640, yres: 480, pixel_aspect: 1.0 });
    assert_eq!(r[2], ScreenWindow { left: -1.0, right: 1.0, bottom: -0.75, top: 0.75 });
    assert_eq!(r[3], CropWindow { xmin: 0.0, xmax: 1.0, ymin: 0.0, ymax: 0.5 });
    assert_eq!(r[4], Projection { name: "perspective".into(), params: ParamList(vec![fparam("fov", decl(Class::Uniform, Type::Float, 1), &[45.0])]) });
    assert_eq!(r[7], DepthOfField { fstop: 2.8, focal_length: 1.0, focal_distance: 10.0 });
    assert_eq!(r[11], PixelFilter { name: "gaussian".into(), xwidth: 2.0, ywidth: 2.0 });
    assert_eq!(r[14], Quantize { kind: "rgba".into(), one: 255, min: 0, max: 255, dither: 0.5 });
    match &r[16] {
        Display { name, params, .. } => {
            assert_eq!(name, "+z.tif");
            assert_eq!(params.get("origin").map(|p| &p.value), Some(&ParamValue::Int(vec![0, 0])));
        }
        other => panic!("{other:?}"),
    }
    match &r[17] {
        Hider { params, .. } => assert_eq!(params.0[0].value, ParamValue::Int(vec![1])),
        other => panic!("{other:?}"),
    }
    match &r[20] {
        Option { name, params } => {
            assert_eq!(name, "searchpath");
            assert_eq!(params.string("shader"), Some("a:&"));
        }
        other => panic!("{other:?}"),
    }
    assert_eq!(r.len(), 22);
}

#[test]
fn attribute_requests_parse_in_bare_and_array_forms() {
    let r = parse_ok(
        "Color [1 0 0]\nColor 1 0 0\nOpacity .5 .5 .5\nTextureCoordinates 0 0 1 0 0 1 1 1\nSurface \"plastic\" \"Kd\" .8\n\
         Displacement \"bumpy\" \"amplitude\" [2]\nAtmosphere \"fog\"\nInterior \"x\"\nExterior \"y\"\n\
         LightSource \"pointlight\" 1 \"intensity\" 10\nLightSource \"spotlight\" \"key\" \"from\" [0 0 0]\n\
         AreaLightSource \"arealight\" 2\nIlluminate 1 0\nIlluminate \"key\" 1\nShadingRate 1\nShadingInterpolation \"smooth\"\n\
         Matte 1\nBound -1 1 -1 1 -1 1\nDetail [-1 1 -1 1 -1 1]\nDetailRange 0 0 10 20\nGeometricApproximation \"flatness\" .5\n\
         Orientation \"lh\"\nReverseOrientation\nSides 2\nSides [1]\nBasis \"bezier\" 3 \"b-spline\" 1\n\
         Basis [1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1] 1 \"catmull-rom\" 1\nAttribute \"identifier\" \"name\" [\"obj\"]\n\
         TrimCurve [1] [2] [0 0 1 1] [0] [1] [2] [0 1] [0 1] [1 1]\n",
    );
    use Request::*;
    assert_eq!(r[0], Color([1.0, 0.0, 0.0]));
    assert_eq!(r[0], r[1]);
    assert_eq!(r[4], Surface { name: "plastic".into(), params: ParamList(vec![fparam("Kd", decl(Class::Uniform, Type::Float, 1), &[0.8])]) });
    match &r[9] {
        LightSource { name, handle, params } => {
            assert_eq!(name, "pointlight");
            assert_eq!(*handle, LightHandle::Int(1));
            assert_eq!(params.float("intensity"), Some(10.0));
        }
        other => panic!("{other:?}"),
    }
    match &r[10] {
        LightSource { handle, params, .. } => {
            assert_eq!(*handle, LightHandle::Name("key".into()));
            assert_eq!(params.float3("from"), Some([0.0; 3]));
        }
        other => panic!("{other:?}"),
    }
    assert_eq!(r[12], Illuminate { light: LightHandle::Int(1), on: false });
    assert_eq!(r[13], Illuminate { light: LightHandle::Name("key".into()), on: true });
    assert_eq!(r[16], Matte(true));
    assert_eq!(r[17], Bound([-1.0, 1.0, -1.0, 1.0, -1.0, 1.0]));
    assert_eq!(r[23], Sides(2));
    assert_eq!(r[24], Sides(1));
    assert_eq!(r[25], Basis { ubasis: BasisSpec::Named("bezier".into()), ustep: 3, vbasis: BasisSpec::Named("b-spline".into()), vstep: 1 });
    match &r[26] {
        Basis { ubasis: BasisSpec::Matrix(m), vbasis: BasisSpec::Named(v), .. } => {
            assert_eq!(m[5], 1.0);
            assert_eq!(v, "catmull-rom");
        }
        other => panic!("{other:?}"),
    }
    assert!(matches!(&r[28], TrimCurve { knot, .. } if knot.len() == 4));
}

#[test]
fn light_source_without_handle_gets_a_unique_one() {
    let r = parse_ok("LightSource \"ambientlight\" \"intensity\" [.1]\nLightSource \"ambientlight\"\n");
    match (&r[0], &r[1]) {
        (Request::LightSource { handle: a, params, .. }, Request::LightSource { handle: b, .. }) => {
            assert_ne!(a, b);
            assert_eq!(params.float("intensity"), Some(0.1));
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn transform_requests_parse() {
    let r = parse_ok(
        "Identity\nTransform [1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1]\nConcatTransform [2 0 0 0 0 2 0 0 0 0 2 0 1 2 3 1]\n\
         Perspective 90\nTranslate 1 2 3\nRotate 90 0 0 1\nScale 1 2 3\nSkew 45 0 1 0 1 0 0\nCoordinateSystem \"cam\"\n\
         ScopedCoordinateSystem \"s\"\nCoordSysTransform \"cam\"\n",
    );
    use Request::*;
    assert_eq!(r[0], Identity);
    assert!(matches!(&r[2], ConcatTransform(m) if m[12] == 1.0 && m[14] == 3.0));
    assert_eq!(r[5], Rotate { angle: 90.0, axis: [0.0, 0.0, 1.0] });
    assert_eq!(r[7], Skew { angle: 45.0, d1: [0.0, 1.0, 0.0], d2: [1.0, 0.0, 0.0] });
    assert_eq!(r[10], CoordSysTransform("cam".into()));
}

#[test]
fn geometry_requests_parse() {
    let text = format!(
        "Polygon \"P\" [{p4}] \"Cs\" [{c4}]\nGeneralPolygon [4 3] \"P\" [{p7}]\n\
         PointsPolygons [3 3] [0 1 2 2 1 3] \"P\" [{p4}] \"N\" [{p4}] \"uniform color Cs\" [1 0 0 0 1 0]\n\
         PointsGeneralPolygons [1 2] [3 4 3] [0 1 2 0 1 2 3 4 5 6] \"P\" [{p7}]\n\
         Patch \"bilinear\" \"P\" [{p4}]\nPatch \"bicubic\" \"Pz\" [{z16}]\n\
         Basis \"b-spline\" 1 \"b-spline\" 1\nPatchMesh \"bicubic\" 5 \"nonperiodic\" 4 \"nonperiodic\" \"P\" [{p20}] \"Cs\" [{c6}]\n\
         NuPatch 4 4 [0 0 0 0 1 1 1 1] 0 1 2 2 [0 0 1 1] 0 1 \"Pw\" [{pw8}]\n\
         SubdivisionMesh \"catmull-clark\" [4] [0 1 2 3] [\"crease\"] [2 1] [0 1] [5] \"P\" [{p4}]\n\
         SubdivisionMesh \"catmull-clark\" [4] [0 1 2 3] \"P\" [{p4}]\n\
         Sphere 1 -1 1 360\nSphere [1 -1 1 360] \"constant float Kd\" [1]\nCone 1 1 360\nCylinder 1 -1 1 360\nHyperboloid 1 0 0 0 1 1 360\n\
         Paraboloid 1 0 1 360\nDisk 0 1 360\nTorus 1 .25 0 360 360\nPoints \"P\" [{p4}] \"constantwidth\" .1\n\
         Curves \"cubic\" [4] \"nonperiodic\" \"P\" [{p4}] \"width\" [1 1]\nBlobby 2 [1001 0 1001 16 0 2 0 1] [{m32}] [] \n\
         Procedural \"DelayedReadArchive\" [\"x.rib\"] [-1 1 -1 1 -1 1]\nGeometry \"teapot\"\n",
        p4 = pts(4),
        c4 = pts(4),
        p7 = pts(7),
        z16 = (0..16).map(|i| i.to_string()).collect::<Vec<_>>().join(" "),
        p20 = pts(20),
        c6 = pts(6),
        pw8 = (0..32).map(|i| (i % 5).to_string()).collect::<Vec<_>>().join(" "),
        m32 = (0..32).map(|i| (i % 5).to_string()).collect::<Vec<_>>().join(" "),
    );
    let r = parse_ok(&text);
    let names: Vec<&str> = r.iter().map(Request::name).collect();
    assert_eq!(
        names,
        vec![
            "Polygon",
            "GeneralPolygon",
            "PointsPolygons",
            "PointsGeneralPolygons",
            "Patch",
            "Patch",
            "Basis",
            "PatchMesh",
            "NuPatch",
            "SubdivisionMesh",
            "SubdivisionMesh",
            "Sphere",
            "Sphere",
            "Cone",
            "Cylinder",
            "Hyperboloid",
            "Paraboloid",
            "Disk",
            "Torus",
            "Points",
            "Curves",
            "Blobby",
            "Procedural",
            "Geometry"
        ]
    );
    match &r[2] {
        Request::PointsPolygons { nverts, verts, params } => {
            assert_eq!(nverts, &vec![3, 3]);
            assert_eq!(verts.len(), 6);
            assert_eq!(params.get("Cs").and_then(|p| p.decl), decl(Class::Uniform, Type::Color, 1));
        }
        other => panic!("{other:?}"),
    }
    assert_eq!(
        r[12],
        Request::Sphere { radius: 1.0, zmin: -1.0, zmax: 1.0, thetamax: 360.0, params: ParamList(vec![fparam("Kd", decl(Class::Constant, Type::Float, 1), &[1.0])]) }
    );
    match &r[9] {
        Request::SubdivisionMesh { tags, nargs, floatargs, .. } => {
            assert_eq!(tags, &vec!["crease".to_string()]);
            assert_eq!(nargs, &vec![2, 1]);
            assert_eq!(floatargs, &vec![5.0]);
        }
        other => panic!("{other:?}"),
    }
    assert_eq!(r[22], Request::Procedural { kind: "DelayedReadArchive".into(), args: vec!["x.rib".into()], bound: [-1.0, 1.0, -1.0, 1.0, -1.0, 1.0] });
}

#[test]
fn hierarchical_subdivision_mesh_reads_as_a_subdivision_mesh_without_string_arguments() {
    let r =
        parse_ok("HierarchicalSubdivisionMesh \"catmull-clark\" [4] [0 1 2 3] [\"crease\" \"interpolateboundary\"] [2 1 0 0 0 0] [0 1] [3] [] \"P\" [0 0 0 1 0 0 1 1 0 0 1 0]\n");
    match &r[0] {
        Request::SubdivisionMesh { scheme, tags, nargs, intargs, floatargs, .. } => {
            assert_eq!(scheme, "catmull-clark");
            assert_eq!(tags.len(), 2);
            assert_eq!(nargs, &vec![2, 1, 0, 0]);
            assert_eq!(intargs, &vec![0, 1]);
            assert_eq!(floatargs, &vec![3.0]);
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn texture_requests_parse() {
    let r = parse_ok(
        "MakeTexture \"a.tif\" \"a.tx\" \"periodic\" \"clamp\" \"gaussian\" 2 2\nMakeLatLongEnvironment \"e.tif\" \"e.env\" \"box\" 1 1\n\
         MakeCubeFaceEnvironment \"px\" \"nx\" \"py\" \"ny\" \"pz\" \"nz\" \"c.env\" 95 \"box\" 1 1\nMakeShadow \"z.zfile\" \"s.shad\"\n\
         MakeBrickMap [\"a.ptc\"] \"b.bkm\"\nDeclare \"foo\" \"uniform float[2]\"\nSurface \"s\" \"foo\" [1 2]\n",
    );
    assert!(matches!(&r[2], Request::MakeCubeFaceEnvironment { faces, fov, .. } if faces.len() == 6 && *fov == 95.0));
    match &r[6] {
        Request::Surface { params, .. } => assert_eq!(params.0[0].decl, decl(Class::Uniform, Type::Float, 2)),
        other => panic!("{other:?}"),
    }
}

#[test]
fn structure_comments_reach_the_target_with_locations() {
    let c = parse("##RenderMan RIB-Structure 1.1\n# ordinary\n##Scene foo\nWorldBegin\nWorldEnd\n");
    assert_eq!(c.comments.iter().map(|(t, l)| (t.as_str(), l.line)).collect::<Vec<_>>(), vec![("RenderMan RIB-Structure 1.1", 1), ("Scene foo", 3)]);
}

#[test]
fn request_locations_are_line_and_column() {
    let c = parse("WorldBegin\n  Sphere 1 -1 1 360\nWorldEnd");
    let locs: Vec<(u32, u32)> = c.reqs.iter().map(|(_, l)| (l.line, l.col)).collect();
    assert_eq!(locs, vec![(1, 1), (2, 3), (3, 1)]);
    assert_eq!(&*c.reqs[1].1.file, "t.rib");
}

// ---- diagnostics with exact locations ---------------------------------------------------------

#[test]
fn unknown_request_is_a_located_warning_and_parsing_goes_on() {
    let c = parse("WorldBegin\n  Frobnicate 1 \"a\" [2 3]\nWorldEnd\n");
    assert_eq!(c.codes(), vec![("unknown-request", 2, 3)]);
    assert_eq!(c.diags[0].severity, Severity::Warning);
    assert_eq!(c.reqs[1].0, Request::Unknown { name: "Frobnicate".into(), args: vec![Arg::Number(1.0), Arg::Str("a".into()), Arg::Numbers(vec![2.0, 3.0])] });
    assert_eq!(c.reqs.len(), 3);
}

/// Arguments that run out are the request's error, at the request (the token that came instead,
/// the next request, is named in the message): not a line further on, at a request that is fine.
#[test]
fn missing_argument_is_located_at_its_request() {
    let c = parse("Sphere 1 -1\nColor 1 0 0\n");
    assert_eq!(c.codes(), vec![("syntax", 1, 1)]);
    assert!(c.diags[0].message.contains("Sphere") && c.diags[0].message.contains("request name Color"), "{}", c.diags[0].message);
    assert_eq!(c.requests(), vec![Request::Color([1.0, 0.0, 0.0])]);
    let c = parse("WorldBegin\nDetail [-1 1 -1 1]\nSphere 1 -1 1 360\nWorldEnd\nTranslate 1 2");
    assert_eq!(c.codes(), vec![("syntax", 2, 1), ("syntax", 5, 1)], "{:?}", c.diags);
}

#[test]
fn unexpected_token_resynchronises_at_the_next_request() {
    let c = parse("Translate 1 2 3 4 5\nScale 1 1 1\n] 7 \"x\"\nIdentity\n");
    assert_eq!(c.codes(), vec![("syntax", 1, 17), ("syntax", 3, 1)]);
    assert_eq!(c.requests(), vec![Request::Translate([1.0, 2.0, 3.0]), Request::Scale([1.0; 3]), Request::Identity]);
}

#[test]
fn wrong_type_argument_is_an_error() {
    let c = parse("Format \"a\" 2 1\nSides 1.5\nIdentity\n");
    assert_eq!(c.codes(), vec![("syntax", 1, 8), ("syntax", 2, 7)]);
    assert_eq!(c.requests(), vec![Request::Identity]);
}

#[test]
fn lexical_errors_are_located() {
    let c = parse("Identity\n  { Identity\nSurface \"unterminated\n");
    assert_eq!(c.codes(), vec![("syntax", 2, 3), ("syntax", 3, 9)]);
    assert_eq!(c.requests().len(), 2);
}

#[test]
fn param_count_mismatch_is_an_error_and_skips_the_request() {
    let c = parse(&format!("Polygon \"P\" [{}] \"Cs\" [1 0 0]\nSphere 1 -1 1 360 \"varying float t\" [1 2]\n", pts(4)));
    assert_eq!(c.codes(), vec![("param-count", 1, 1), ("param-count", 2, 1)]);
    assert!(c.diags[0].message.contains("\"Cs\" has 3 values, expected 12"), "{}", c.diags[0].message);
    assert!(c.reqs.is_empty());
}

#[test]
fn patch_mesh_counts_use_the_current_basis_and_attribute_scope() {
    // 5x4 b-spline (step 1): 2x1 patches, varying 3x2 = 6 colors; with bezier (step 3) this
    // would be malformed for nu=5: (5-4)/3+1 = 1 patch → 2x2 = 4 varying.
    let mesh = format!("PatchMesh \"bicubic\" 5 \"nonperiodic\" 4 \"nonperiodic\" \"P\" [{}] \"Cs\" [{}]\n", pts(20), pts(6));
    let c = parse(&format!("AttributeBegin\nBasis \"b-spline\" 1 \"b-spline\" 1\n{mesh}AttributeEnd\n{mesh}"));
    assert_eq!(c.codes(), vec![("param-count", 5, 1)]);
}

#[test]
fn missing_position_is_an_error() {
    let c = parse("Polygon \"Cs\" [1 0 0]\nPointsPolygons [3] [0 1 2] \"N\" [0 0 1 0 0 1 0 0 1]\n");
    assert_eq!(c.codes(), vec![("missing-P", 1, 1), ("missing-P", 2, 1)]);
}

#[test]
fn malformed_mesh_indices_are_errors() {
    let c = parse(&format!("PointsPolygons [3 3] [0 1 2] \"P\" [{}]\n", pts(3)));
    assert_eq!(c.codes(), vec![("geometry", 1, 1)]);
}

#[test]
fn unknown_parameter_is_a_located_warning() {
    let c = parse("Surface \"plastic\" \"Kd\" .5 \"glow\" [1 2]\n");
    assert_eq!(c.codes(), vec![("unknown-param", 1, 27)]);
    match &c.reqs[0].0 {
        Request::Surface { params, .. } => {
            assert_eq!(params.get("glow").map(|p| (p.decl, &p.value)), Some((None, &ParamValue::Float(vec![1.0, 2.0]))));
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn malformed_declarations_are_errors() {
    let c = parse("Declare \"x\" \"uniform banana\"\nSurface \"s\" \"uniform qq y\" 1\nIdentity\n");
    assert_eq!(c.codes(), vec![("bad-decl", 1, 1), ("bad-decl", 2, 13)]);
    assert_eq!(c.requests(), vec![Request::Identity]);
}

#[test]
fn declared_types_decide_value_kinds() {
    let r = parse_ok("Declare \"n\" \"uniform integer[2]\"\nDeclare \"names\" \"constant string[2]\"\nAttribute \"user\" \"n\" [1 2] \"names\" [\"a\" \"b\"]\n");
    match &r[2] {
        Request::Attribute { params, .. } => {
            assert_eq!(params.get("n").map(|p| &p.value), Some(&ParamValue::Int(vec![1, 2])));
            assert_eq!(params.get("names").map(|p| &p.value), Some(&ParamValue::Str(vec!["a".into(), "b".into()])));
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn unmatched_attribute_end_is_a_nesting_error_and_not_forwarded() {
    let c = parse("AttributeBegin\nAttributeEnd\nAttributeEnd\nIdentity\n");
    assert_eq!(c.codes(), vec![("nesting", 3, 1)]);
    assert_eq!(c.requests(), vec![Request::AttributeBegin, Request::AttributeEnd, Request::Identity]);
}

#[test]
fn mismatched_block_end_names_the_open_block() {
    let c = parse("WorldBegin\nAttributeBegin\nTransformEnd\nAttributeEnd\nWorldEnd\n");
    assert_eq!(c.codes(), vec![("nesting", 3, 1)]);
    assert!(c.diags[0].message.contains("AttributeBegin at t.rib:2:1"), "{}", c.diags[0].message);
    let c = parse("WorldBegin\nWorldBegin\nWorldEnd\nElse\nArchiveEnd\nFrameBegin 1\n");
    assert_eq!(c.codes(), vec![("nesting", 2, 1), ("nesting", 4, 1), ("nesting", 5, 1), ("truncated", 6, 1)]);
}

/// A forgotten end inside a block that is then closed (AttributeEnd or SolidEnd missing before
/// WorldEnd) costs an error at the closing request, not the frame: the parser closes the inner
/// blocks itself and forwards their ends first, so the scene builder still makes the frame.
#[test]
fn an_end_closes_the_blocks_left_open_inside_it_with_an_error_each() {
    let c = parse("WorldBegin\nAttributeBegin\nSolidBegin \"primitive\"\nSphere 1 -1 1 360\nWorldEnd\n");
    assert_eq!(c.codes(), vec![("nesting", 5, 1), ("nesting", 5, 1)]);
    assert!(c.diags[0].message.contains("SolidBegin at t.rib:3:1 is not closed before WorldEnd"), "{}", c.diags[0].message);
    assert!(c.diags[1].message.contains("AttributeBegin at t.rib:2:1"), "{}", c.diags[1].message);
    let reqs = c.requests();
    assert_eq!(&reqs[reqs.len() - 3..], &[Request::SolidEnd, Request::AttributeEnd, Request::WorldEnd]);
}

#[test]
fn a_file_ending_inside_open_blocks_is_a_truncation_error_at_each_begin() {
    // A file cut short between requests reads cleanly to its end: the blocks still open are
    // what shows it, and they count as syntax errors (frames after them are not trusted).
    let c = parse("WorldBegin\n  AttributeBegin\n");
    assert_eq!(c.codes(), vec![("truncated", 1, 1), ("truncated", 2, 3)]);
    assert!(c.diags.iter().all(Diagnostic::is_syntax_error));
    assert!(c.diags[0].message.contains("ends inside WorldBegin"), "{}", c.diags[0].message);
    // An inline archive left open is reported at its ArchiveBegin, not at what it swallowed.
    let c = parse("Color 1 0 0\nArchiveBegin \"x\"\nColor 0 1 0\nWorldBegin\n");
    assert_eq!(c.codes(), vec![("truncated", 2, 1)]);
}

#[test]
fn an_unknown_error_handler_is_a_located_error() {
    let c = parse("ErrorHandler \"print\"\nErrorHandler \"bogus\"\n");
    assert_eq!(c.codes(), vec![("bad-handler", 2, 1)]);
}

#[test]
fn an_if_block_left_open_inside_a_world_is_closed_at_world_end() {
    let c = parse("WorldBegin\nIfBegin \"1\"\nSphere 1 -1 1 360\nWorldEnd\nTranslate 1 0 0\n");
    assert_eq!(c.codes(), vec![("nesting", 4, 1)]);
    assert!(c.requests().contains(&Request::WorldEnd), "the world still ends: {:?}", c.requests());
    assert!(c.requests().contains(&Request::Translate([1.0, 0.0, 0.0])), "and what follows is outside the conditional");
}

#[test]
fn wrongly_typed_parameter_values_drop_the_parameter_and_keep_the_request() {
    // Numbers for a string, a fraction for an integer: each parameter is dropped with a located
    // param-type error; the request and its other parameters stay.
    let c = parse("Attribute \"identifier\" \"name\" 5 \"uniform integer n\" [1 2.5] \"uniform string s\" [] \"uniform float f\" 2\n");
    assert_eq!(c.codes(), vec![("param-type", 1, 31), ("param-type", 1, 56)]);
    let Some(Request::Attribute { params, .. }) = c.requests().into_iter().next() else { panic!("the attribute is kept") };
    assert_eq!(params.0.iter().map(|p| p.name.as_str()).collect::<Vec<_>>(), vec!["s", "f"]);
    // In a request's own arguments a fraction where an integer belongs is a syntax error, as in
    // `Format 64.5 48 1`.
    let c = parse("PointsPolygons [4] [0 1 2.7 3] \"P\" [0 0 0 1 0 0 1 1 0 0 1 0]\n");
    assert_eq!(c.codes(), vec![("syntax", 1, 25)]);
    assert!(c.diags[0].message.contains("2.7"), "{}", c.diags[0].message);
}

#[test]
fn motion_blocks_hold_one_request_per_sample() {
    // Motion blocks hold one request per time sample.
    let c = parse("MotionBegin [0 1]\nTranslate 0 0 0\nTranslate 1 0 0\nMotionEnd\n");
    assert!(c.diags.is_empty());
    let c = parse("MotionBegin [0 1]\nTranslate 0 0 0\nTranslate 1 0 0\nScale 1 1 1\nMotionEnd\n");
    assert_eq!(c.codes(), vec![("motion", 5, 1)]);
}

#[test]
fn programs_are_flagged_unless_allowed() {
    let text = "Procedural \"RunProgram\" [\"evil\" \"\"] [-1 1 -1 1 -1 1]\n";
    let c = parse(text);
    assert_eq!(c.codes(), vec![("program", 1, 1)]);
    assert_eq!(c.reqs.len(), 1, "still forwarded (the renderer never runs it)");
    let mut o = opts();
    o.allow_programs = true;
    let mut c = Collect::default();
    parse_bytes("t.rib", text.as_bytes(), &o, &mut c).unwrap();
    assert!(c.diags.is_empty());
}

#[test]
fn error_handler_abort_stops_at_the_first_error() {
    let mut c = Collect::default();
    let e = parse_bytes("t.rib", b"ErrorHandler \"abort\"\nSphere 1\nIdentity\n", &opts(), &mut c).unwrap_err();
    assert!(matches!(e, ParseError::ErrorHandlerAbort(ref l) if l.line == 2), "{e}");
    assert!(!c.requests().contains(&Request::Identity));
}

#[test]
fn target_abort_stops_parsing() {
    struct Stop;
    impl RiTarget for Stop {
        fn request(&mut self, _req: Request, loc: &SourceLoc) -> Result<(), TargetAbort> {
            Err(TargetAbort { loc: loc.clone(), message: "enough".into() })
        }
    }
    let e = parse_bytes("t.rib", b"Identity\nIdentity\n", &opts(), &mut Stop).unwrap_err();
    assert!(matches!(e, ParseError::Aborted(_)));
}

// ---- limits -----------------------------------------------------------------------------------

fn parse_limited(text: &[u8], limits: Limits) -> (Collect, Result<ParseStats, ParseError>) {
    let mut o = opts();
    o.limits = limits;
    let mut c = Collect::default();
    let r = parse_bytes("t.rib", text, &o, &mut c);
    (c, r)
}

#[test]
fn array_length_limit_stops_the_parse() {
    let (c, r) = parse_limited(b"Identity\nPolygon \"P\" [0 0 0 1 0 0 1 1 0]\nIdentity\n", Limits { max_array_len: 8, ..Limits::default() });
    assert!(matches!(r, Err(ParseError::Limit { ref loc, .. }) if loc.line == 2), "{r:?}");
    assert_eq!(c.codes(), vec![("limit", 2, 30)]);
    assert_eq!(c.requests(), vec![Request::Identity]);
}

#[test]
fn string_length_limit_stops_the_parse() {
    let (_, r) = parse_limited(b"Surface \"aaaaaaaaaaaaaaaaaaaa\"\n", Limits { max_string_len: 10, ..Limits::default() });
    assert!(matches!(r, Err(ParseError::Limit { .. })));
}

#[test]
fn total_values_limit_stops_the_parse() {
    let mut text = String::new();
    for _ in 0..10 {
        text.push_str(&format!("Polygon \"P\" [{}]\n", pts(4)));
    }
    let (c, r) = parse_limited(text.as_bytes(), Limits { max_total_values: 100, ..Limits::default() });
    assert!(matches!(r, Err(ParseError::Limit { ref loc, .. }) if loc.line == 9), "{r:?}");
    assert_eq!(c.reqs.len(), 8);
}

// ---- archives and confinement -----------------------------------------------------------------

fn scene_dir(files: &[(&str, &str)]) -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    for (name, text) in files {
        let p = dir.path().join(name);
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        std::fs::write(p, text).unwrap();
    }
    dir
}

fn parse_scene(dir: &Path, main: &str) -> (Collect, Result<ParseStats, ParseError>) {
    let path = dir.join(main);
    let mut c = Collect::default();
    let r = parse_file(&path, &ParseOptions::for_scene(&path), &mut c);
    (c, r)
}

#[test]
fn read_archive_resolves_relative_to_the_including_file() {
    let d = scene_dir(&[
        ("main.rib", "WorldBegin\nReadArchive \"sub/a.rib\"\nWorldEnd\n"),
        ("sub/a.rib", "Sphere 1 -1 1 360\nReadArchive \"b.rib\"\n"),
        ("sub/b.rib", "  Disk 0 1 360\n"),
    ]);
    let (c, r) = parse_scene(d.path(), "main.rib");
    let stats = r.unwrap();
    assert!(c.diags.is_empty(), "{:?}", c.diags);
    let names: Vec<&str> = c.reqs.iter().map(|(r, _)| r.name()).collect();
    assert_eq!(names, vec!["WorldBegin", "ReadArchive", "Sphere", "ReadArchive", "Disk", "WorldEnd"]);
    let disk_loc = &c.reqs[4].1;
    assert!(disk_loc.file.ends_with("b.rib") && disk_loc.line == 1 && disk_loc.col == 3, "{disk_loc}");
    assert_eq!((stats.files, stats.archives), (3, 2));
}

#[test]
fn read_archive_uses_the_archive_search_path() {
    let d = scene_dir(&[("main.rib", "Option \"searchpath\" \"archive\" [\"lib:&\"]\nReadArchive \"a.rib\"\n"), ("lib/a.rib", "Identity\n")]);
    let (c, r) = parse_scene(d.path(), "main.rib");
    r.unwrap();
    assert!(c.diags.is_empty(), "{:?}", c.diags);
    assert_eq!(c.requests().last(), Some(&Request::Identity));
}

#[test]
fn archive_outside_the_scene_folder_is_refused() {
    let d = scene_dir(&[
        ("scene/main.rib", "ReadArchive \"../../etc/passwd\"\nReadArchive \"/etc/passwd\"\nReadArchive \"../secret.rib\"\nIdentity\n"),
        ("secret.rib", "Sphere 1 -1 1 360\n"),
    ]);
    let (c, r) = parse_scene(&d.path().join("scene"), "main.rib");
    r.unwrap();
    assert_eq!(c.codes(), vec![("archive", 1, 1), ("archive", 2, 1), ("archive", 3, 1)]);
    assert!(c.diags.iter().all(|d| d.message.contains("outside the scene folder")), "{:?}", c.diags);
    assert!(c.diags[0].message.contains("passwd"));
    assert!(!c.requests().iter().any(|r| matches!(r, Request::Sphere { .. })));
}

#[cfg(unix)]
#[test]
fn symlink_escaping_the_scene_folder_is_refused() {
    let d = scene_dir(&[("scene/main.rib", "ReadArchive \"link.rib\"\n"), ("secret.rib", "Sphere 1 -1 1 360\n")]);
    std::os::unix::fs::symlink(d.path().join("secret.rib"), d.path().join("scene/link.rib")).unwrap();
    let (c, r) = parse_scene(&d.path().join("scene"), "main.rib");
    r.unwrap();
    assert_eq!(c.codes(), vec![("archive", 1, 1)]);
    assert!(c.diags[0].message.contains("outside the scene folder"));
}

#[test]
fn missing_archive_is_a_located_error() {
    let d = scene_dir(&[("main.rib", "\n  ReadArchive \"nope.rib\"\n")]);
    let (c, _) = parse_scene(d.path(), "main.rib");
    assert_eq!(c.codes(), vec![("archive", 2, 3)]);
    assert!(c.diags[0].message.contains("not found"));
}

#[test]
fn include_cycles_are_detected() {
    let d = scene_dir(&[("main.rib", "ReadArchive \"a.rib\"\n"), ("a.rib", "Identity\nReadArchive \"main.rib\"\n")]);
    let (c, r) = parse_scene(d.path(), "main.rib");
    r.unwrap();
    assert_eq!(c.codes(), vec![("archive-cycle", 2, 1)]);
    assert!(c.diags[0].loc.file.ends_with("a.rib"));
}

#[test]
fn archive_depth_is_limited() {
    let mut files = Vec::new();
    let texts: Vec<String> = (0..6).map(|i| format!("ReadArchive \"f{}.rib\"\n", i + 1)).collect();
    let names: Vec<String> = (0..6).map(|i| format!("f{i}.rib")).collect();
    for i in 0..6 {
        files.push((names[i].as_str(), texts[i].as_str()));
    }
    let d = scene_dir(&files);
    let path = d.path().join("f0.rib");
    let mut o = ParseOptions::for_scene(&path);
    o.limits.max_archive_depth = 3;
    let mut c = Collect::default();
    parse_file(&path, &o, &mut c).unwrap();
    assert_eq!(c.errors().len(), 1);
    assert_eq!(c.errors()[0].code, "archive-depth");
    assert!(c.errors()[0].loc.file.ends_with("f3.rib"));
}

#[test]
fn inline_archives_are_recorded_and_replayed() {
    let c = parse("ArchiveBegin \"obj\"\n  Sphere 1 -1 1 360\nArchiveEnd\nWorldBegin\nReadArchive \"obj\"\nReadArchive \"obj\"\nWorldEnd\n");
    assert!(c.diags.is_empty(), "{:?}", c.diags);
    let names: Vec<&str> = c.reqs.iter().map(|(r, _)| r.name()).collect();
    assert_eq!(names, vec!["ArchiveBegin", "ArchiveEnd", "WorldBegin", "ReadArchive", "Sphere", "ReadArchive", "Sphere", "WorldEnd"]);
    assert_eq!((c.reqs[4].1.line, c.reqs[4].1.col), (2, 3));
}

#[test]
fn inline_archive_reading_itself_is_a_cycle() {
    let c = parse("ArchiveBegin \"a\"\nReadArchive \"a\"\nArchiveEnd\nReadArchive \"a\"\n");
    assert_eq!(c.codes(), vec![("archive-cycle", 2, 1)]);
}

#[test]
fn read_archive_into_expands_delayed_archives_and_confines_them() {
    let d = scene_dir(&[("main.rib", "Procedural \"DelayedReadArchive\" [\"a.rib\"] [-1 1 -1 1 -1 1]\n"), ("a.rib", "Sphere 1 -1 1 360\n")]);
    let o = ParseOptions::for_scene(&d.path().join("main.rib"));
    let mut c = Collect::default();
    read_archive_into(Path::new("a.rib"), &o, &mut c).unwrap();
    assert!(matches!(c.requests()[..], [Request::Sphere { .. }]));
    let mut c = Collect::default();
    assert!(matches!(read_archive_into(Path::new("../../etc/passwd"), &o, &mut c), Err(ParseError::Outside(_))));
}

#[test]
fn main_file_outside_root_is_refused() {
    let d = scene_dir(&[("a/main.rib", "Identity\n"), ("b/x", "")]);
    let o = ParseOptions::for_scene(&d.path().join("b/x"));
    let mut c = Collect::default();
    assert!(matches!(parse_file(&d.path().join("a/main.rib"), &o, &mut c), Err(ParseError::Outside(_))));
}

// ---- gzip and binary --------------------------------------------------------------------------

#[test]
fn gzip_rib_is_detected_and_parsed() {
    use std::io::Write;
    let text = format!("WorldBegin\nPolygon \"P\" [{}]\nWorldEnd\n", pts(4));
    let mut gz = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::default());
    gz.write_all(text.as_bytes()).unwrap();
    let bytes = gz.finish().unwrap();
    let mut c = Collect::default();
    let stats = parse_bytes("t.rib.gz", &bytes, &opts(), &mut c).unwrap();
    assert_eq!(c.requests(), parse_ok(&text));
    assert_eq!(stats.bytes, text.len() as u64);
}

fn gzipped(text: &str) -> Vec<u8> {
    use std::io::Write;
    let mut gz = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::default());
    gz.write_all(text.as_bytes()).unwrap();
    gz.finish().unwrap()
}

#[test]
fn gzip_members_are_concatenated_and_trailing_bytes_are_a_warning_not_a_lost_scene() {
    let (a, b) = (format!("WorldBegin\nPolygon \"P\" [{}]\n", pts(4)), "WorldEnd\n");
    let mut bytes = gzipped(&a);
    bytes.extend(gzipped(b));
    let mut c = Collect::default();
    parse_bytes("t.rib.gz", &bytes, &opts(), &mut c).unwrap();
    assert_eq!(c.requests(), parse_ok(&format!("{a}{b}")), "two members read as one file");
    bytes.extend_from_slice(b"garbage\n");
    let mut c = Collect::default();
    parse_bytes("t.rib.gz", &bytes, &opts(), &mut c).unwrap();
    assert_eq!(c.requests(), parse_ok(&format!("{a}{b}")), "everything before the garbage is kept");
    assert_eq!(c.diags.iter().map(|d| (d.code, d.severity)).collect::<Vec<_>>(), vec![("trailing-data", Severity::Warning)]);
}

#[test]
fn a_cut_gzip_stream_keeps_what_it_decoded_and_ends_as_a_truncation() {
    // Frames that differ, so the compressed stream is long and decodes as it goes.
    let frame = |n: u32| format!("FrameBegin {n}\nWorldBegin\nPolygon \"P\" [0 0 {n} 1 0 {} 1 1 {} 0 1 {}]\nWorldEnd\nFrameEnd\n", n * 7 % 13, n * 31 % 17, n * n % 23);
    let text: String = (1..400).map(frame).collect();
    let bytes = gzipped(&text);
    let mut c = Collect::default();
    parse_bytes("t.rib.gz", &bytes[..bytes.len() / 2], &opts(), &mut c).expect("a damaged stream is reported, not fatal");
    assert!(c.requests().iter().filter(|r| matches!(r, Request::FrameEnd)).count() >= 1, "the first frame is read");
    assert!(c.diags.iter().any(|d| d.is_syntax_error() && d.message.contains("reading the file failed")), "{:?}", c.diags);
}

#[test]
fn a_byte_order_mark_is_skipped_and_other_file_formats_are_named() {
    let c = parse("\u{feff}WorldBegin\nWorldEnd\n");
    assert!(c.diags.is_empty(), "{:?}", c.diags);
    assert_eq!(c.requests(), vec![Request::WorldBegin, Request::WorldEnd]);
    let mut c = Collect::default();
    let err = parse_bytes("x.rib", b"\x89PNG\r\n\x1a\n\0\0\0\rIHDR", &opts(), &mut c).expect_err("not RIB");
    assert!(err.to_string().contains("this is a PNG image, not a RIB file"), "{err}");
}

fn sample_scene() -> String {
    format!(
        "version 3.04\nFormat 320 240 1\nDisplay \"out.tif\" \"file\" \"rgba\"\nProjection \"perspective\" \"fov\" 40\nFrameBegin 1\nWorldBegin\n\
         LightSource \"distantlight\" 1 \"intensity\" 2\nAttributeBegin\nColor 1 .5 .25\nSurface \"plastic\" \"Kd\" .8 \"texturename\" \"a.tx\"\n\
         Translate -1 0 5\nSphere 1 -1 1 360\nPointsPolygons [3 3] [0 1 2 2 1 3] \"P\" [{}] \"uniform integer id\" [7 -70000]\n\
         AttributeEnd\nWorldEnd\nFrameEnd\n",
        pts(4)
    )
}

#[test]
fn binary_writer_output_parses_back_identically() {
    let reqs = parse_ok(&sample_scene());
    let mut w = BinaryRibWriter::new(Vec::new());
    let loc = SourceLoc::new("x", 1, 1);
    for r in &reqs {
        w.request(r.clone(), &loc).unwrap();
    }
    let bytes = w.into_inner().unwrap();
    assert!(bytes.iter().any(|&b| b >= 0x80), "binary encoding used");
    let mut c = Collect::default();
    parse_bytes("b.rib", &bytes, &opts(), &mut c).unwrap();
    assert!(c.diags.is_empty(), "{:?}", c.diags);
    assert_eq!(c.requests(), reqs);
}

#[test]
fn ascii_writer_output_parses_back_identically() {
    let reqs = parse_ok(&sample_scene());
    let text = requests_to_string(&reqs);
    assert_eq!(parse_ok(&text), reqs);
}

fn shared_scenes() -> Option<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/scenes");
    if dir.is_dir() {
        Some(dir)
    } else if std::env::var("REYES_REQUIRE_SHARED").is_ok_and(|v| v == "1") {
        panic!("shared scenes missing at {} and REYES_REQUIRE_SHARED=1", dir.display());
    } else {
        eprintln!("skipping: shared scenes not found at {}", dir.display());
        None
    }
}

#[test]
fn aqsis_binary_and_gzip_ribs_parse() {
    let Some(dir) = shared_scenes() else { return };
    let dir = dir.join("aqsis-regression/RIBs/RIBProcessing");
    let mut all = Vec::new();
    for f in ["binary.rib", "binary_gzip.rib", "ascii_gzip.rib"] {
        let path = dir.join(f);
        let mut c = Collect::default();
        parse_file(&path, &ParseOptions::for_scene(&path), &mut c).unwrap();
        assert!(c.errors().is_empty(), "{f}: {:?}", c.errors());
        assert!(c.reqs.iter().any(|(r, _)| r.name() == "WorldEnd"), "{f} parsed to the end");
        assert!(c.reqs.iter().any(|(r, _)| r.is_geometry()), "{f} has geometry");
        all.push(c);
    }
    match &all[0].reqs.iter().find(|(r, _)| matches!(r, Request::Format { .. })).map(|(r, _)| r.clone()) {
        Some(Request::Format { xres, yres, .. }) => assert_eq!((*xres, *yres), (200, 150)),
        other => panic!("{other:?}"),
    }
    assert!(all[0].requests().iter().any(|r| matches!(r, Request::Version(v) if (v - 3.03).abs() < 1e-4)));
}

// ---- round-trip property ----------------------------------------------------------------------

mod roundtrip {
    use super::*;
    use proptest::collection::vec;
    use proptest::prelude::*;

    fn float() -> impl Strategy<Value = f32> {
        prop_oneof![-1e6f32..1e6, Just(0.0f32), Just(1e-7f32), Just(3.5e30f32), (-1000i32..1000).prop_map(|i| i as f32)]
    }
    fn text() -> impl Strategy<Value = String> {
        "[ -~\t\n\\\\\"é]{0,12}"
    }
    fn ident() -> impl Strategy<Value = String> {
        "[a-z][a-zA-Z0-9_]{0,8}"
    }
    fn param() -> impl Strategy<Value = Param> {
        let class = prop_oneof![Just(Class::Constant), Just(Class::Uniform), Just(Class::Varying), Just(Class::Vertex), Just(Class::FaceVarying)];
        let ty = prop_oneof![Just(Type::Float), Just(Type::Integer), Just(Type::String), Just(Type::Point), Just(Type::Color), Just(Type::Matrix)];
        (ident(), class, ty, 1u32..3, 0usize..6).prop_flat_map(|(name, class, ty, array, n)| {
            let d = Decl { class, ty, array };
            let value: BoxedStrategy<ParamValue> = match ty {
                Type::Integer => vec(any::<i32>(), n).prop_map(ParamValue::Int).boxed(),
                Type::String => vec(text(), n).prop_map(ParamValue::Str).boxed(),
                _ => vec(float(), n).prop_map(ParamValue::Float).boxed(),
            };
            value.prop_map(move |value| Param { name: name.clone(), decl: Some(d), value })
        })
    }
    fn params() -> impl Strategy<Value = ParamList> {
        vec(param(), 0..4).prop_map(ParamList)
    }
    fn handle() -> impl Strategy<Value = LightHandle> {
        prop_oneof![(-5i32..100).prop_map(LightHandle::Int), ident().prop_map(|s| LightHandle::Name(format!("light_{s}")))]
    }

    fn request() -> impl Strategy<Value = Request> {
        use Request as Q;
        prop_oneof![
            float().prop_map(Q::Version),
            (any::<i32>(), any::<i32>(), float()).prop_map(|(xres, yres, pixel_aspect)| Q::Format { xres, yres, pixel_aspect }),
            proptest::array::uniform4(float()).prop_map(|[left, right, bottom, top]| Q::ScreenWindow { left, right, bottom, top }),
            (text(), params()).prop_map(|(name, params)| Q::Projection { name, params }),
            (text(), text(), text(), params()).prop_map(|(name, driver, mode, params)| Q::Display { name, driver, mode, params }),
            (ident(), params()).prop_map(|(name, params)| Q::Attribute { name, params }),
            (text(), params()).prop_map(|(name, params)| Q::Surface { name, params }),
            (text(), handle(), params()).prop_map(|(name, handle, params)| Q::LightSource { name, handle, params }),
            (handle(), any::<bool>()).prop_map(|(light, on)| Q::Illuminate { light, on }),
            proptest::array::uniform3(float()).prop_map(Q::Color),
            proptest::array::uniform16(float()).prop_map(Q::ConcatTransform),
            (float(), proptest::array::uniform3(float())).prop_map(|(angle, axis)| Q::Rotate { angle, axis }),
            (any::<i32>()).prop_map(Q::Sides),
            (text(), 1i32..4, proptest::array::uniform16(float()), 1i32..4).prop_map(|(u, ustep, m, vstep)| Q::Basis {
                ubasis: BasisSpec::Named(u.to_ascii_lowercase()),
                ustep,
                vbasis: BasisSpec::Matrix(m),
                vstep
            }),
            text().prop_map(Q::CoordinateSystem),
            (float(), float(), float(), float()).prop_map(|(radius, zmin, zmax, thetamax)| Q::Sphere { radius, zmin, zmax, thetamax, params: ParamList::default() }),
            (3usize..8).prop_flat_map(|n| vec(float(), n * 3)).prop_map(|p| Q::Polygon {
                params: ParamList(vec![Param { name: "P".into(), decl: Some(Decl { class: Class::Vertex, ty: Type::Point, array: 1 }), value: ParamValue::Float(p) }])
            }),
            (text(), vec(text(), 0..3), proptest::array::uniform6(float())).prop_map(|(kind, args, bound)| Q::Procedural { kind: format!("p{kind}"), args, bound }),
            (vec(float(), 0..4), vec(float(), 0..4)).prop_map(|(n_rgb, rgb_n)| Q::ColorSamples { n_rgb, rgb_n }),
            Just(Q::Identity),
            Just(Q::ReverseOrientation),
        ]
    }

    fn reparse(bytes: &[u8]) -> Vec<Request> {
        let mut c = Collect::default();
        parse_bytes("rt.rib", bytes, &opts(), &mut c).unwrap();
        assert!(c.errors().is_empty(), "{:?}\n{}", c.errors(), String::from_utf8_lossy(bytes));
        c.requests()
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(128))]
        #[test]
        fn ascii_write_then_parse_gives_the_same_requests(reqs in vec(request(), 0..12)) {
            let text = requests_to_string(&reqs);
            prop_assert_eq!(reparse(text.as_bytes()), reqs);
        }

        #[test]
        fn binary_write_then_parse_gives_the_same_requests(reqs in vec(request(), 0..12)) {
            let mut w = BinaryRibWriter::new(Vec::new());
            let loc = SourceLoc::new("x", 1, 1);
            for r in &reqs {
                w.request(r.clone(), &loc).unwrap();
            }
            let bytes = w.into_inner().unwrap();
            prop_assert_eq!(reparse(&bytes), reqs);
        }

        #[test]
        fn arbitrary_bytes_never_panic(bytes in vec(any::<u8>(), 0..400)) {
            let mut c = Collect::default();
            let _ = parse_bytes("fuzz.rib", &bytes, &opts(), &mut c);
        }

        #[test]
        fn mutated_scenes_never_panic(cut in 0usize..600, junk in vec(any::<u8>(), 0..8)) {
            let mut bytes = sample_scene().into_bytes();
            let at = cut.min(bytes.len());
            bytes.splice(at..at, junk);
            let mut c = Collect::default();
            let _ = parse_bytes("fuzz.rib", &bytes, &opts(), &mut c);
        }
    }
}

// ---- the shared scene collection ----------------------------------------------------------------

/// Files of the shared collection that are expected to have errors, with why (mirrors
/// docs/rib-support.md).
const EXPECTED_ERRORS: &[(&str, &str)] = &[
    ("aqsis-regression/RIBs/Camera/objects/Plane-0000.rib", "archive fragment: its ReadArchive names are relative to the including scene's folder (Camera/), which is not its own"),
    (
        "aqsis-regression/RIBs/Camera/wcscenes/Scene-0000_SceneBeauty.rib",
        "archive fragment: its ReadArchive names are relative to the including scene's folder (Camera/), which is not its own",
    ),
];

fn collect_ribs(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else { return };
    for e in entries.flatten() {
        let p = e.path();
        if p.is_dir() {
            collect_ribs(&p, out);
        } else if p.to_string_lossy().ends_with(".rib") || p.to_string_lossy().ends_with(".rib.gz") {
            out.push(p);
        }
    }
}

#[test]
fn checker_passes_every_shared_scene() {
    let Some(dir) = shared_scenes() else { return };
    let mut files = Vec::new();
    collect_ribs(&dir, &mut files);
    files.sort();
    assert!(files.len() > 50, "found only {} RIB files", files.len());
    let mut failures = Vec::new();
    for f in &files {
        let report = check_files(std::slice::from_ref(f), ParseOptions::for_scene);
        let rel = f.strip_prefix(&dir).unwrap_or(f).to_string_lossy().replace('\\', "/");
        let expected = EXPECTED_ERRORS.iter().any(|(name, _)| *name == rel);
        if std::env::var_os("REYES_CHECK_VERBOSE").is_some() {
            for d in report.diagnostics.iter().filter(|d| d.code != "unsupported") {
                eprintln!("{d} [{}]", d.code);
            }
        }
        if report.has_errors() != expected {
            let errs: Vec<String> = report.diagnostics.iter().filter(|d| d.severity == Severity::Error).map(ToString::to_string).take(5).collect();
            failures.push(format!("{rel}: expected errors: {expected}; got:\n  {}", errs.join("\n  ")));
        }
    }
    assert!(failures.is_empty(), "{} file(s) failed:\n{}", failures.len(), failures.join("\n"));
}

#[test]
fn check_report_text_and_json() {
    let d = scene_dir(&[(
        "s.rib",
        "WorldBegin\nLightSource \"pointlight\" 1\nSurface \"wood\"\nSphere 1 -1 1 360\nInterior \"water\"\nCurves \"linear\" [2] \"nonperiodic\" \"P\" [0 0 0 1 1 1]\nCurves \"linear\" [2] \"nonperiodic\" \"P\" [0 0 0 1 1 1]\nAttributeEnd\nWorldEnd\n",
    )]);
    let report = check_files(&[d.path().join("s.rib")], ParseOptions::for_scene);
    assert!(report.has_errors());
    let text = report.to_text();
    assert!(text.contains("s.rib:8:1: error: AttributeEnd does not match WorldBegin at"), "{text}");
    assert!(text.contains("s.rib:5:1: warning: Interior: interior shaders are not implemented"), "{text}");
    assert!(text.contains("Curves 2"), "{text}");
    assert!(text.contains("light pointlight"), "{text}");
    let json = report.to_json();
    assert_eq!(json["summary"]["lights"], 1);
    assert_eq!(json["summary"]["primitives"]["Sphere"], 1);
    assert_eq!(json["errors"], 1);
    assert_eq!(json["summary"]["unsupported"]["Interior: interior shaders are not implemented"], 1);
    assert!(text.contains("archives read: none"), "{text}");
}

#[test]
fn check_reports_shader_parameters_the_built_in_shaders_ignore() {
    let d = scene_dir(&[("s.rib", "WorldBegin\nLightSource \"distantlight\" 1 \"Ks\" 1\nSurface \"matte\" \"Kd\" 1 \"roughness\" .1\nSurface \"wood\" \"Kd\" 1\nWorldEnd\n")]);
    let report = check_files(&[d.path().join("s.rib")], ParseOptions::for_scene);
    let found: Vec<String> = report.diagnostics.iter().filter(|d| d.code == "shader-param").map(|d| format!("{}:{} {}", d.loc.line, d.loc.col, d.message)).collect();
    assert_eq!(found, vec!["2:1 distantlight: unknown parameter \"Ks\": ignored".to_string(), "3:1 matte: unknown parameter \"roughness\": ignored".to_string(),]);
    assert!(!report.has_errors());
}

#[test]
fn check_reports_a_broken_shader_located_in_its_source_naming_the_request() {
    let d = scene_dir(&[
        ("s.rib", "Option \"searchpath\" \"shader\" \"shaders:@\"\nWorldBegin\nSurface \"broken\"\nSphere 1 -1 1 360\nSurface \"broken\"\nWorldEnd\n"),
        ("shaders/broken.sl", "surface broken()\n{\n    Ci = undefined_thing;\n}\n"),
    ]);
    let report = check_files(&[d.path().join("s.rib")], ParseOptions::for_scene);
    assert!(report.has_errors(), "{}", report.to_text());
    let errors: Vec<&Diagnostic> = report.diagnostics.iter().filter(|d| d.severity == Severity::Error).collect();
    assert_eq!(errors.len(), 1, "reported once per name: {}", report.to_text());
    let e = errors[0];
    assert_eq!(e.code, super::check::SHADER_COMPILE_CODE);
    assert!(e.loc.file.ends_with("shaders/broken.sl"), "{e}");
    assert_eq!((e.loc.line, e.loc.col), (3, 10), "{e}");
    assert!(e.message.contains("undeclared variable"), "{e}");
    assert!(e.message.contains("used by Surface at") && e.message.contains("s.rib:3:1"), "{e}");
    // Not also an "unsupported" surface: the name was found.
    assert!(report.summary.unsupported.is_empty(), "{:?}", report.summary.unsupported);
}

#[test]
fn check_of_scene_shaders_that_compile_is_clean_and_unknown_names_list_the_builtins() {
    let d = scene_dir(&[
        (
            "s.rib",
            "WorldBegin\nLightSource \"mylight\" 1\nSurface \"good\" \"Kd\" 0.5\nDisplacement \"dent\"\nAtmosphere \"null\"\nSphere 1 -1 1 360\n\
             Surface \"nosuch\"\nDisplacement \"nodisp\"\nWorldEnd\n",
        ),
        ("good.sl", "#include \"common.h\"\nsurface good(float Kd = 1;) { Ci = Kd * twice(Cs); }\n"),
        ("common.h", "color twice(color c) { return 2 * c; }\n"),
        ("dent.sl", "displacement dent(float Km = 0.1;) { P += Km * normalize(N); N = calculatenormal(P); }\n"),
        ("mylight.sl", "light mylight(float intensity = 1;) { illuminate(point(0, 0, 0)) { Cl = intensity / (L . L); } }\n"),
    ]);
    let report = check_files(&[d.path().join("s.rib")], ParseOptions::for_scene);
    assert!(!report.has_errors(), "{}", report.to_text());
    let warnings: Vec<String> = report.diagnostics.iter().map(|d| format!("{}:{} {} [{}]", d.loc.line, d.loc.col, d.message, d.code)).collect();
    assert_eq!(warnings.len(), 2, "{warnings:?}");
    assert!(warnings[0].starts_with("7:1 shader \"nosuch\" not found (built-ins: constant, matte,"), "{warnings:?}");
    assert!(warnings[0].ends_with("defaultsurface): Surface falls back to defaultsurface [shader-not-found]"), "{warnings:?}");
    assert_eq!(warnings[1], "8:1 shader \"nodisp\" not found (built-ins: none): Displacement ignored [shader-not-found]");
    assert_eq!(report.summary.unsupported.len(), 2, "{:?}", report.summary.unsupported);
}

#[test]
fn prmans_stochastic_hider_is_the_hidden_hider_and_another_name_is_unsupported() {
    let d = scene_dir(&[
        ("s.rib", "Hider \"stochastic\" \"jitter\" [0] \"depthfilter\" \"max\"\nWorldBegin\nSphere 1 -1 1 360\nWorldEnd\n"),
        ("z.rib", "Hider \"zbuffer\"\nWorldBegin\nSphere 1 -1 1 360\nWorldEnd\n"),
    ]);
    let scene = crate::scene::load(&d.path().join("s.rib"), &Default::default()).unwrap();
    assert!(scene.diagnostics.is_empty(), "{:?}", scene.diagnostics);
    let setup = &scene.frames[0].setup;
    assert!(!setup.hider.jitter && setup.hider.depth_filter == crate::hider::DepthFilter::Max, "its parameters are read as the hidden hider's");
    let scene = crate::scene::load(&d.path().join("z.rib"), &Default::default()).unwrap();
    assert!(scene.diagnostics.iter().any(|d| d.code == "unsupported" && d.message.contains("hider \"zbuffer\"")), "{:?}", scene.diagnostics);
}

#[test]
fn check_knows_the_null_shader_of_every_class() {
    let d =
        scene_dir(&[("s.rib", "Imager \"null\"\nWorldBegin\nLightSource \"null\" 1\nAtmosphere \"null\"\nSurface \"null\"\nDisplacement \"null\"\nSphere 1 -1 1 360\nWorldEnd\n")]);
    let report = check_files(&[d.path().join("s.rib")], ParseOptions::for_scene);
    assert!(report.diagnostics.is_empty() && report.summary.unsupported.is_empty(), "{}", report.to_text());
}

#[test]
fn check_report_counts_archives_read() {
    let d = scene_dir(&[("s.rib", "ReadArchive \"a.rib\"\nReadArchive \"a.rib\"\nReadArchive \"b.rib\"\n"), ("a.rib", "Sphere 1 -1 1 360\n"), ("b.rib", "")]);
    let report = check_files(&[d.path().join("s.rib")], ParseOptions::for_scene);
    assert!(!report.has_errors(), "{}", report.to_text());
    assert!(report.to_text().contains("archives read: a.rib ×2, b.rib"), "{}", report.to_text());
    assert_eq!(report.summary.primitives.get("Sphere"), Some(&2));
    assert_eq!(report.to_json()["summary"]["archives"]["a.rib"], 2);
}

// ---- fixtures in tests/scenes/rib ---------------------------------------------------------------

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/scenes/rib").join(name)
}

#[test]
fn fixture_with_every_request_family_parses_cleanly() {
    let path = fixture("all_requests.rib");
    let mut c = Collect::default();
    let stats = parse_file(&path, &ParseOptions::for_scene(&path), &mut c).unwrap();
    assert!(c.diags.is_empty(), "{:#?}", c.diags);
    let names: std::collections::BTreeSet<&str> = c.reqs.iter().map(|(r, _)| r.name()).collect();
    // Every variant except the catch-all appears, but for the four conditionals, which the
    // front end resolves (the branches not taken hold unknown requests: never forwarded).
    assert_eq!(names.len(), 102, "missing some: {names:?}");
    assert!(!names.contains("Frobnicate") && !names.contains("IfBegin") && !names.contains("Else"));
    assert!(!c.requests().iter().any(|r| matches!(r, Request::Disk { radius, .. } if *radius > 1.5)), "branches not taken are skipped");
    assert_eq!((stats.files, stats.archives), (3, 3));
    let last_sphere = c.reqs.iter().rev().find(|(r, _)| matches!(r, Request::Sphere { .. })).map(|(_, l)| l.clone()).unwrap();
    assert!(last_sphere.file.ends_with("leaf.rib") && last_sphere.line == 2, "{last_sphere}");
    assert_eq!(c.comments[0].0, "RenderMan RIB-Structure 1.1");
}

#[test]
fn fixture_with_every_error_kind_reports_each_at_its_location() {
    let path = fixture("errors.rib");
    let text = std::fs::read_to_string(&path).unwrap();
    let expected: Vec<(u32, u32, String)> = text
        .lines()
        .filter_map(|l| l.strip_prefix("# expect "))
        .map(|l| {
            let (pos, code) = l.split_once(' ').unwrap();
            let (line, col) = pos.split_once(':').unwrap();
            (line.parse().unwrap(), col.parse().unwrap(), code.to_string())
        })
        .collect();
    assert_eq!(expected.len(), 10);
    let mut c = Collect::default();
    parse_file(&path, &ParseOptions::for_scene(&path), &mut c).unwrap();
    let got: Vec<(u32, u32, String)> = c.diags.iter().map(|d| (d.loc.line, d.loc.col, d.code.to_string())).collect();
    assert_eq!(got, expected);
    assert!(c.diags.iter().all(|d| d.loc.file.ends_with("errors.rib")));
    assert!(c.diags[7].message.contains("outside the scene folder"), "{}", c.diags[7].message);
}

#[test]
fn archives_of_a_scene_folder_reached_through_a_symlink_are_allowed() {
    let dir = tempfile::tempdir().expect("tempdir");
    let real = dir.path().join("real");
    std::fs::create_dir_all(real.join("parts")).expect("mkdir");
    std::fs::write(real.join("parts/a.rib"), "Sphere 1 -1 1 360\n").expect("write");
    std::fs::write(real.join("scene.rib"), "WorldBegin\nReadArchive \"parts/a.rib\"\nWorldEnd\n").expect("write");
    let link = dir.path().join("link");
    #[cfg(unix)]
    std::os::unix::fs::symlink(&real, &link).expect("symlink");
    #[cfg(not(unix))]
    return;
    let report = check_files(&[link.join("scene.rib")], ParseOptions::for_scene);
    assert!(!report.has_errors(), "{}", report.to_text());
    assert_eq!(report.summary.archives.len(), 1);
}

#[test]
fn a_string_for_a_numeric_parameter_drops_the_parameter_with_a_located_error_not_a_syntax_error() {
    let c = parse("Surface \"matte\" \"Kd\" \"abc\" \"Ka\" 0.5\nPolygon \"P\" [0 0 1 1 0 1]\nPolygon \"P\" \"oops\"\n");
    assert_eq!(c.codes(), [("param-type", 1, 22), ("geometry", 2, 1), ("missing-P", 3, 1), ("param-type", 3, 13)]);
    assert!(c.errors().iter().all(|d| !d.is_syntax_error()), "the file itself is well formed");
    match &c.requests()[..] {
        [Request::Surface { name, params }] => {
            assert_eq!(name, "matte");
            assert_eq!(params.0.iter().map(|p| p.name.as_str()).collect::<Vec<_>>(), ["Ka"], "the wrong parameter is dropped, the request kept");
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn a_comment_directly_before_the_closing_bracket_of_an_array_is_legal() {
    // Float, integer and string arrays alike, with the comment on the last value's line or on
    // lines of its own, and a `##` structure comment too.
    let reqs = parse_ok(
        "Polygon \"P\" [0 0 1 1 0 1 1 1 1 # c\n]\n\
         PointsPolygons [3 # n\n] [0 1 2 # i\n# more\n] \"P\" [0 0 1 1 0 1 1 1 1 ## s\n]\n\
         Attribute \"identifier\" \"name\" [\"a\" # c\n]\n",
    );
    assert_eq!(reqs.len(), 3, "{reqs:?}");
    let Request::Polygon { params } = &reqs[0] else { panic!("{:?}", reqs[0]) };
    assert_eq!(params.floats("P").as_deref(), Some(&[0.0, 0.0, 1.0, 1.0, 0.0, 1.0, 1.0, 1.0, 1.0][..]));
    let Request::PointsPolygons { nverts, verts, .. } = &reqs[1] else { panic!("{:?}", reqs[1]) };
    assert_eq!((nverts.as_slice(), verts.as_slice()), (&[3][..], &[0, 1, 2][..]));
}

#[test]
fn an_undeclared_parameter_of_a_shader_that_is_not_built_in_is_left_to_its_declarations() {
    // The shader's own parameter list types "glow"; the scene builder reports names it lacks.
    let c = parse("Surface \"myshader\" \"glow\" [1 2]\nLightSource \"mylight\" 1 \"beam\" 3\nImager \"vignette\" \"falloff\" 2\nSurface \"plastic\" \"glow\" 1\n");
    assert_eq!(c.codes(), vec![("unknown-param", 4, 19)], "{:#?}", c.diags);
}

#[test]
fn a_display_naming_a_declared_variable_reaches_the_target_as_written() {
    // The builder types it from its own declaration table; the request itself is left alone,
    // so writing it back and parsing again gives the same request.
    let reqs = parse_ok("Declare \"myval\" \"varying float\"\nDisplay \"a.tif\" \"file\" \"myval\"\nDisplay \"+b.tif\" \"file\" \"s\"\n");
    let modes: Vec<&str> = reqs.iter().filter_map(|r| if let Request::Display { mode, .. } = r { Some(mode.as_str()) } else { None }).collect();
    assert_eq!(modes, ["myval", "s"]);
}
