//! What the renderer implements: every request is [`Support::Supported`], [`Support::Ignored`]
//! (accepted without effect, e.g. IfBegin) or [`Support::Unsupported`] with a reason. The checker
//! turns unsupported requests into `"unsupported"` warnings.

use super::request::Request;

/// How the renderer treats a request.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Support {
    /// Implemented.
    Supported,
    /// Parsed but not rendered, with the reason.
    Unsupported(&'static str),
    /// Accepted and deliberately without effect.
    Ignored,
}

/// Surface shaders the renderer implements natively.
pub const SURFACES: &[&str] = &["constant", "matte", "metal", "shinymetal", "plastic", "paintedplastic", "defaultsurface"];
/// RISpec's null shader, which every class has, and which does nothing: a null surface draws
/// as defaultsurface (as Aqsis draws it) and a null light is an ambient light of `Cl` 0, unless
/// a `null.sl` is found on the shader path; a null displacement, atmosphere, interior,
/// exterior or imager turns theirs off whatever the path holds.
pub const NULL_SHADER: &str = "null";
/// Light shaders the renderer implements natively.
pub const LIGHTS: &[&str] = &["ambientlight", "distantlight", "pointlight", "spotlight", "shadowspot", "shadowdistant"];

/// The renderer's support for `req`.
pub fn renderer_support(req: &Request) -> Support {
    use Request as Q;
    use Support::*;
    match req {
        // RISpec's null shader of any class does nothing, which is what is drawn.
        Q::Displacement { name, .. } | Q::Atmosphere { name, .. } | Q::Interior { name, .. } | Q::Exterior { name, .. } | Q::Surface { name, .. } | Q::LightSource { name, .. }
            if name == NULL_SHADER =>
        {
            Supported
        }
        Q::Displacement { .. } => Unsupported("displacement shaders need a .sl file: there are no built-in ones"),
        Q::Atmosphere { .. } => Unsupported("atmosphere shaders need a .sl file: there are no built-in ones"),
        Q::Interior { .. } => Unsupported("interior shaders are not implemented"),
        Q::Exterior { .. } => Unsupported("exterior shaders are not implemented"),
        Q::AreaLightSource { .. } => Unsupported("area lights are not implemented"),
        Q::Imager { name, .. } if !matches!(name.as_str(), "background" | NULL_SHADER | "") => Unsupported("imager shaders other than \"background\" need a .sl file"),
        Q::MakeBrickMap { .. } => Unsupported("brick maps are not implemented"),
        Q::SubdivisionMesh { scheme, .. } if scheme != "catmull-clark" => Unsupported("only catmull-clark subdivision meshes are implemented"),
        Q::Procedural { kind, .. } if kind == "RunProgram" => Unsupported("RunProgram runs only with Option \"reyes\" \"runprogram\" 1 and reyes render --allow-run-program"),
        Q::Procedural { kind, .. } if kind == "DynamicLoad" => Unsupported("DynamicLoad (native code in the renderer) is refused"),
        Q::Procedural { kind, .. } if kind != "DelayedReadArchive" => Unsupported("only DelayedReadArchive and RunProgram procedurals are expanded by the renderer"),
        Q::Geometry { kind, .. } if !crate::geom::BUILTIN_GEOMETRY.contains(&kind.as_str()) => Unsupported("the only Geometry the renderer knows are \"teapot\" and \"sphere\""),
        Q::Surface { name, .. } if !SURFACES.contains(&name.as_str()) => Unsupported("surface shader not implemented (falls back to defaultsurface)"),
        Q::LightSource { name, .. } if !LIGHTS.contains(&name.as_str()) => Unsupported("light shader not implemented (the light is skipped)"),
        Q::ShaderLayer { kind, .. } | Q::ConnectShaderLayers { kind, .. } if !kind.eq_ignore_ascii_case("surface") && !kind.eq_ignore_ascii_case("displacement") => {
            Unsupported("only surface and displacement shaders are layered")
        }
        Q::Unknown { .. } => Unsupported("unknown request"),
        Q::IfBegin(_) | Q::ElseIf(_) | Q::Else | Q::IfEnd => Ignored,
        _ => Supported,
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use crate::rib::request::{LightHandle, ParamList};

    #[test]
    fn support_table() {
        assert_eq!(renderer_support(&Request::Sphere { radius: 1.0, zmin: -1.0, zmax: 1.0, thetamax: 360.0, params: ParamList::default() }), Support::Supported);
        assert_eq!(renderer_support(&Request::Points { params: ParamList::default() }), Support::Supported);
        assert_eq!(renderer_support(&Request::DepthOfField { fstop: f32::INFINITY, focal_length: 1.0, focal_distance: 1.0 }), Support::Supported);
        assert_eq!(renderer_support(&Request::DepthOfField { fstop: 2.8, focal_length: 1.0, focal_distance: 1.0 }), Support::Supported);
        assert_eq!(renderer_support(&Request::Surface { name: "plastic".into(), params: ParamList::default() }), Support::Supported);
        assert!(matches!(renderer_support(&Request::Surface { name: "wood".into(), params: ParamList::default() }), Support::Unsupported(_)));
        assert!(matches!(renderer_support(&Request::LightSource { name: "arealight".into(), handle: LightHandle::Int(1), params: ParamList::default() }), Support::Unsupported(_)));
        assert_eq!(renderer_support(&Request::Imager { name: "background".into(), params: ParamList::default() }), Support::Supported);
        assert_eq!(renderer_support(&Request::Surface { name: "null".into(), params: ParamList::default() }), Support::Supported);
        assert_eq!(renderer_support(&Request::LightSource { name: "null".into(), handle: LightHandle::Int(1), params: ParamList::default() }), Support::Supported);
        assert_eq!(renderer_support(&Request::Detail([0.0; 6])), Support::Supported);
        assert_eq!(renderer_support(&Request::Perspective(45.0)), Support::Supported, "drawn since session 20");
        assert_eq!(renderer_support(&Request::IfBegin("true".into())), Support::Ignored);
    }

    #[test]
    fn check_does_not_call_motion_blur_or_depth_of_field_unsupported() {
        // Both render since session 16: `reyes check` must not tell users otherwise.
        assert_eq!(renderer_support(&Request::MotionBegin(vec![0.0, 1.0])), Support::Supported);
        assert_eq!(renderer_support(&Request::MotionEnd), Support::Supported);
        assert_eq!(renderer_support(&Request::DepthOfField { fstop: 2.8, focal_length: 0.1, focal_distance: 5.0 }), Support::Supported);
    }

    #[test]
    fn texturename_of_paintedplastic_and_shinymetal_and_texture_making_are_supported() {
        use crate::rib::request::{Class, Decl, Param, ParamValue, Type};
        let decl = Some(Decl { class: Class::Uniform, ty: Type::String, array: 1 });
        let texture = ParamList(vec![Param { name: "texturename".into(), decl, value: ParamValue::Str(vec!["wood.tex".into()]) }]);
        for shader in ["paintedplastic", "shinymetal"] {
            assert_eq!(renderer_support(&Request::Surface { name: shader.into(), params: texture.clone() }), Support::Supported);
        }
        let make = Request::MakeTexture {
            picture: "a.tif".into(),
            texture: "a.tx".into(),
            swrap: "periodic".into(),
            twrap: "clamp".into(),
            filter: "box".into(),
            swidth: 1.0,
            twidth: 1.0,
            params: ParamList::default(),
        };
        assert_eq!(renderer_support(&make), Support::Supported);
    }
}
