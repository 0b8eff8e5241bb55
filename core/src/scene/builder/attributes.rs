//! Attribute requests in the builder: colour and opacity, shaders and lights, shading rate and
//! interpolation, sidedness and orientation, level of detail, bases and trim curves, kept in
//! the attribute state that AttributeBegin/End scope.

use super::*;

impl SceneBuilder {
    /// Shading and geometric attributes of the current attribute state.
    pub(super) fn attribute_request(&mut self, req: Request, loc: &SourceLoc) {
        match req {
            Request::Attribute { name, params } => self.attribute(&name, &params, loc),
            Request::Color(c) => {
                if finite_all(&c) {
                    self.attr.attrs.color = c;
                } else {
                    self.error(loc, "bad-number", "Color has non-finite components; ignored");
                }
            }
            Request::Opacity(c) => {
                if finite_all(&c) {
                    // As given: the shader sees Os unclamped (Ci = Os * Cs * … can exceed 1, as
                    // in the reference renderers); only the hider clamps Oi to [0, 1] where it
                    // composites.
                    self.attr.attrs.opacity = c;
                } else {
                    self.error(loc, "bad-number", "Opacity has non-finite components; ignored");
                }
            }
            Request::TextureCoordinates(tc) => {
                if finite_all(&tc) {
                    self.attr.attrs.texture_coords = tc;
                }
            }
            Request::Surface { name, params } => {
                self.attr.attrs.surface_layers = None;
                self.surface(&name, &params, loc);
            }
            Request::Displacement { name, params } => self.displacement_or_atmosphere(&name, &params, loc, true),
            Request::Atmosphere { name, params } => self.displacement_or_atmosphere(&name, &params, loc, false),
            Request::Interior { name, .. } | Request::Exterior { name, .. } => {
                if name != crate::rib::support::NULL_SHADER && !name.is_empty() && self.count_unknown_shader(&name) {
                    self.warn(loc, "unsupported", format!("interior and exterior volume shaders (\"{name}\") need ray tracing, which this renderer does not do; ignored"));
                }
            }
            Request::LightSource { name, handle, params } => self.light(&name, &handle, &params, loc),
            Request::AreaLightSource { name, handle, params } => {
                *self.unsupported.entry("AreaLightSource".into()).or_default() += 1;
                self.warn(loc, "unsupported", "area lights are not supported: treated as a point light at the current origin");
                self.light(&name, &handle, &params, loc);
            }
            Request::Illuminate { light, on } => match self.light_handles.get(&light).copied() {
                Some(i) => {
                    let l = &mut self.attr.attrs.lights;
                    if on {
                        if !l.contains(&i) {
                            l.push(i);
                            l.sort_unstable();
                        }
                    } else {
                        l.retain(|&x| x != i);
                    }
                }
                None => self.warn(loc, "unknown-light", format!("Illuminate of unknown light {light}")),
            },
            Request::ShadingRate(r) => {
                if r.is_finite() && r > 0.0 {
                    self.attr.attrs.shading_rate = r.clamp(1e-4, 1e6);
                } else {
                    self.error(loc, "bad-number", format!("ShadingRate {r} must be positive; ignored"));
                }
            }
            Request::ShadingInterpolation(s) => {
                self.attr.attrs.interpolation = if s == "constant" { Interpolation::Constant } else { Interpolation::Smooth };
            }
            Request::Matte(m) => self.attr.attrs.matte = m,
            Request::Bound(_) | Request::GeometricApproximation { .. } => {}
            Request::Detail(b) => self.detail(b, loc),
            Request::DetailRange(r) => self.detail_range(r, loc),
            Request::Orientation(o) => {
                self.attr.reverse_orientation = match o.as_str() {
                    "outside" => self.ctm.determinant() < 0.0,
                    "inside" => self.ctm.determinant() >= 0.0,
                    "lh" => false,
                    "rh" => true,
                    other => {
                        self.warn(loc, "bad-attribute", format!("Orientation \"{other}\" unknown"));
                        self.attr.reverse_orientation
                    }
                };
            }
            Request::ReverseOrientation => self.attr.reverse_orientation = !self.attr.reverse_orientation,
            Request::Sides(n) => self.attr.attrs.sides = if n == 1 { 1 } else { 2 },
            Request::Basis { ubasis, ustep, vbasis, vstep } => {
                if let (Some(u), Some(v)) = (self.basis(&ubasis, loc), self.basis(&vbasis, loc)) {
                    self.attr.ubasis = u;
                    self.attr.vbasis = v;
                    if !(1..=4).contains(&ustep) || !(1..=4).contains(&vstep) {
                        self.error(
                            loc,
                            "bad-basis",
                            format!(
                                "Basis steps must be 1 to 4 (a patch mesh's next patch starts that many control points on); {ustep} and {vstep} taken as {} and {}",
                                ustep.clamp(1, 4),
                                vstep.clamp(1, 4)
                            ),
                        );
                    }
                    self.attr.ustep = ustep.clamp(1, 4) as u32;
                    self.attr.vstep = vstep.clamp(1, 4) as u32;
                }
            }
            Request::TrimCurve { ncurves, order, knot, min, max, n, u, v, w } => {
                let args = geom::trim::TrimArgs { ncurves: &ncurves, order: &order, knot: &knot, min: &min, max: &max, n: &n, u: &u, v: &v, w: &w };
                match geom::trim::TrimSet::new(&args) {
                    Ok(t) => self.attr.trim = Some(std::sync::Arc::new(t)),
                    Err(e) => self.error(loc, "bad-geometry", format!("TrimCurve: {e}; ignored")),
                }
            }
            Request::ShaderLayer { kind, name, layer, params } => self.shader_layer(&kind, &name, &layer, &params, loc),
            Request::ConnectShaderLayers { kind, from_layer, output, to_layer, input } => match layered_slot(&mut self.attr.attrs, &kind) {
                Some(Some(layered)) => {
                    if let Err(e) = layered.connect(self.shaders.programs(), (&from_layer, &output), (&to_layer, &input)) {
                        self.warn(loc, "bad-connection", format!("ConnectShaderLayers \"{kind}\" \"{from_layer}\" \"{output}\" \"{to_layer}\" \"{input}\": {e}; ignored"));
                    }
                }
                Some(None) => self.warn(
                    loc,
                    "bad-connection",
                    format!("ConnectShaderLayers \"{kind}\": the current {kind} shader has no layers (no ShaderLayer \"{kind}\" since it was set); ignored"),
                ),
                None => self.warn(loc, "unsupported", format!("ConnectShaderLayers \"{kind}\": only surface and displacement shaders are layered; ignored")),
            },
            other => debug_assert_ne!(other.group(), RequestGroup::Attributes, "{} has no arm in attributes.rs", other.name()),
        }
    }

    /// `ShaderLayer kind name layer params`: adds a layer to the current layered shader of that
    /// kind, or starts one (replacing the kind's plain shader), as Aqsis does. A standard surface
    /// without a `.sl` file runs compiled from our own source of it. A layer whose shader cannot
    /// be found or compiled is left out with a located message; the others still run.
    fn shader_layer(&mut self, kind: &str, name: &str, layer: &str, params: &ParamList, loc: &SourceLoc) {
        use crate::shading::library::Found;
        let shader_kind = match kind.to_ascii_lowercase().as_str() {
            "surface" => ShaderKind::Surface,
            "displacement" => ShaderKind::Displacement,
            _ => {
                *self.unsupported.entry(format!("ShaderLayer \"{kind}\"")).or_default() += 1;
                self.warn(loc, "unsupported", format!("ShaderLayer \"{kind}\": only surface and displacement shaders are layered; layer \"{layer}\" ignored"));
                return;
            }
        };
        let index = match self.shaders.find_compiled(name) {
            Found::Program(index) => index,
            Found::Failed(e) => {
                if self.reported_shader_errors.insert(name.to_string()) {
                    self.error(loc, "shader-compile", format!("shader \"{name}\" cannot be used: {e}; layer \"{layer}\" left out"));
                }
                return;
            }
            Found::NotFound | Found::Builtin(_) => {
                if self.count_unknown_shader(name) {
                    self.warn(loc, "unknown-shader", format!("unknown shader \"{name}\": layer \"{layer}\" left out (later uses of it are not reported again)"));
                }
                return;
            }
        };
        let Some(program) = self.shaders.programs().get(index as usize).cloned() else { return };
        if program.kind != shader_kind {
            self.error(loc, "shader-kind", format!("shader \"{name}\" is a {} shader, not {}: layer \"{layer}\" left out", program.kind.keyword(), shader_kind.keyword()));
            return;
        }
        let (r, warnings) = crate::shading::instance::bind(&program, index, params, self.ctm);
        for w in warnings {
            self.warn(loc, "shader-param", w);
        }
        let slot = if shader_kind == ShaderKind::Surface { &mut self.attr.attrs.surface_layers } else { &mut self.attr.attrs.displacement_layers };
        slot.get_or_insert_with(Default::default).push(layer, r);
        if shader_kind == ShaderKind::Surface {
            self.attr.attrs.surface_program = None;
            self.attr.attrs.surface = SurfaceShader::default();
        } else {
            self.attr.attrs.displacement = None;
        }
    }

    /// `Surface name params`: a compiled shader when a file for it is found, else the built-in
    /// of that name (defaultsurface for unknown names).
    fn surface(&mut self, name: &str, params: &ParamList, loc: &SourceLoc) {
        match self.program_shader(name, params, loc, ShaderKind::Surface) {
            Some(Ok(r)) => {
                self.attr.attrs.surface_program = Some(r);
                self.attr.attrs.surface = SurfaceShader::default();
            }
            Some(Err(())) => {
                *self.unknown_shaders.entry(name.to_string()).or_default() += 1;
                self.attr.attrs.surface_program = None;
                self.attr.attrs.surface = SurfaceShader::default();
            }
            // RISpec's null surface: no shading of its own, drawn as defaultsurface (Aqsis's
            // practice) and not reported as unknown.
            None if name == crate::rib::support::NULL_SHADER => {
                self.attr.attrs.surface_program = None;
                self.attr.attrs.surface = SurfaceShader::with_defaults(crate::shade::SurfaceKind::DefaultSurface);
            }
            None => {
                let (s, warning) = SurfaceShader::from_request(name, params);
                if let Some(w) = warning {
                    if crate::shade::SurfaceKind::from_name(name).is_some() {
                        self.warn(loc, "shader-param", w);
                    } else if self.count_unknown_shader(name) {
                        self.warn(loc, "unknown-shader", format!("{w} (later uses of it are not reported again)"));
                    }
                }
                self.attr.attrs.surface_program = None;
                self.attr.attrs.surface = s;
            }
        }
    }

    /// `Detail`: the box whose raster area measures detail for the `DetailRange`s that follow.
    fn detail(&mut self, b: [f32; 6], loc: &SourceLoc) {
        let [x0, x1, y0, y1, z0, z1] = b;
        if !finite_all(&b) || x0 > x1 || y0 > y1 || z0 > z1 {
            self.error(loc, "bad-bound", format!("Detail {} must be finite with min ≤ max on each axis; ignored", rib_floats(&b)));
            return;
        }
        let object_box = crate::math::Bound3 { min: Vec3::new(x0, y0, z0), max: Vec3::new(x1, y1, z1) };
        self.attr.detail_box = Some(object_box.corners().map(|c| crate::math::map_point(&self.ctm, c)));
    }

    /// `DetailRange`: how visible the geometry that follows is at the current detail.
    fn detail_range(&mut self, r: [f32; 4], loc: &SourceLoc) {
        if r.iter().any(|v| v.is_nan()) || !(r[0] <= r[1] && r[1] <= r[2] && r[2] <= r[3]) {
            self.error(
                loc,
                "bad-detail-range",
                format!("DetailRange {} must be non-decreasing (minvisible ≤ lowertransition ≤ uppertransition ≤ maxvisible); ignored", rib_floats(&r)),
            );
            return;
        }
        let Some(camera) = self.world_camera.clone() else {
            self.warn(loc, "detail-outside-world", "DetailRange outside a world block has no camera to measure detail with; ignored");
            return;
        };
        let detail = match &self.attr.detail_box {
            Some(corners) => detail_of(&camera, corners) * self.options.relative_detail,
            None => {
                self.warn(loc, "no-detail-box", "DetailRange without a Detail box: the detail is taken as infinite (the finest level is drawn)");
                f32::INFINITY
            }
        };
        self.attr.attrs.lod = crate::attrs::LodWindow::for_detail(detail, r);
        tracing::debug!(%loc, detail, range = ?r, window = ?self.attr.attrs.lod, "level of detail");
    }

    /// `Displacement` and `Atmosphere`: compiled shaders only ("null" turns them off).
    fn displacement_or_atmosphere(&mut self, name: &str, params: &ParamList, loc: &SourceLoc, is_displacement: bool) {
        let kind = if is_displacement { ShaderKind::Displacement } else { ShaderKind::Volume };
        let slot = if name == crate::rib::support::NULL_SHADER || name.is_empty() {
            None
        } else {
            match self.program_shader(name, params, loc, kind) {
                Some(Ok(r)) => Some(r),
                Some(Err(())) => {
                    *self.unknown_shaders.entry(name.to_string()).or_default() += 1;
                    None
                }
                None => {
                    if self.count_unknown_shader(name) {
                        let what = if is_displacement { "displacement" } else { "atmosphere" };
                        self.warn(loc, "unknown-shader", format!("unknown {what} shader \"{name}\": ignored (later uses of it are not reported again)"));
                    }
                    None
                }
            }
        };
        if is_displacement {
            self.attr.attrs.displacement = slot;
            self.attr.attrs.displacement_layers = None;
        } else {
            self.attr.attrs.atmosphere = slot;
        }
    }

    fn light(&mut self, name: &str, handle: &LightHandle, params: &ParamList, loc: &SourceLoc) {
        let to_camera = self.ctm;
        // A compiled light's own program decides what it emits; the fields are placeholders.
        let bare = |intensity: f32, program| Light {
            kind: crate::shade::LightKind::Ambient,
            intensity,
            color: [1.0; 3],
            from: [0.0; 3],
            to: [0.0, 0.0, 1.0],
            cone_angle: 0.0,
            cone_delta_angle: 0.0,
            beam_distribution: 0.0,
            shadow: None,
            program,
        };
        let found = match self.program_shader(name, params, loc, ShaderKind::Light) {
            Some(Ok(r)) => Ok((bare(1.0, Some(Box::new(r))), None)),
            Some(Err(())) => {
                *self.unknown_shaders.entry(name.to_string()).or_default() += 1;
                return;
            }
            // RISpec's null light does nothing: a light without `illuminate` or `solar` is an
            // ambient one, and its `Cl` is 0. Its handle still works with `Illuminate`.
            None if name == crate::rib::support::NULL_SHADER => Ok((bare(0.0, None), None)),
            None => Light::from_request(name, params, &to_camera),
        };
        match found {
            Ok((mut l, warning)) => {
                if let Some(w) = warning {
                    self.warn(loc, "shader-param", w);
                }
                if let Some(shadow) = &mut l.shadow {
                    shadow.origin = loc.to_string();
                }
                if !self.in_world {
                    // A light before WorldBegin belongs to every world that follows (its space
                    // is the camera's, as the transform stood): keep it apart from the lights of
                    // the last world, which the next WorldBegin drops.
                    self.lights.truncate(self.lights_outside_world);
                    self.light_handles.retain(|_, &mut i| (i as usize) < self.lights_outside_world);
                }
                let idx = self.lights.len() as u32;
                self.lights.push(l);
                self.light_handles.insert(handle.clone(), idx);
                if !self.attr.attrs.lights.contains(&idx) {
                    self.attr.attrs.lights.push(idx);
                }
                if !self.in_world {
                    self.lights_outside_world = self.lights.len();
                }
                self.autoshadow_light(to_camera, loc);
            }
            Err(msg) => {
                if self.count_unknown_shader(name) {
                    self.warn(loc, "unknown-shader", format!("{msg}; light ignored (later uses of it are not reported again)"));
                }
            }
        }
    }

    fn attribute(&mut self, name: &str, params: &ParamList, loc: &SourceLoc) {
        match name {
            "displacementbound" => {
                if let Some(s) = params.float("sphere") {
                    // Coordinate-system option ignored: the bound is taken in the current space
                    // and scaled by the transform's largest axis scale into camera space.
                    let m = self.ctm;
                    let scale = [m.x_axis, m.y_axis, m.z_axis].iter().map(|a| a.truncate().length()).fold(0.0f32, f32::max);
                    self.attr.attrs.displacement_bound = (s * scale).abs();
                }
            }
            "identifier" => {
                if let Some(n) = params.string("name") {
                    self.attr.attrs.name = Some(n.to_string());
                }
            }
            // Attributes of features not rendered yet, or with no effect on this renderer.
            "user" => crate::attrs::set_user_values(&mut self.attr.attrs.user, params),
            "dice" | "trimcurve" | "render" | "visibility" | "shadow" | "trace" | "irradiance" | "light" | "stochastic" | "sides" | "displacement" => {}
            "autoshadows" => self.autoshadow_attribute(params, loc),
            "cull" => self.cull_attribute(params, loc),
            "reyes" => {
                if let Some(join) = params.string("linearjoin") {
                    match join {
                        "segments" => self.attr.attrs.linear_join = crate::attrs::LinearJoin::Segments,
                        "miter" => self.attr.attrs.linear_join = crate::attrs::LinearJoin::Miter,
                        other => self.warn(loc, "bad-attribute", format!("Attribute \"reyes\" \"linearjoin\" \"{other}\" unknown (\"segments\" or \"miter\"); ignored")),
                    }
                }
            }
            other => self.warn(loc, "unused-param", format!("Attribute \"{other}\" is not used by this renderer; ignored")),
        }
    }

    /// `Attribute "cull" "hidden"` / `"backfacing"`: each 1 (cull, the default) or 0. Any other
    /// value is a located `bad-attribute` warning and keeps the current setting; other names
    /// are left to the parser's declaration check.
    fn cull_attribute(&mut self, params: &ParamList, loc: &SourceLoc) {
        for p in &params.0 {
            let hidden = match p.name.as_str() {
                "hidden" => true,
                "backfacing" => false,
                _ => continue,
            };
            let on = match p.value.as_floats().as_deref() {
                Some([v]) if *v == 0.0 => Some(false),
                Some([v]) if *v == 1.0 => Some(true),
                _ => None,
            };
            let cull = &mut self.attr.attrs.cull;
            let slot = if hidden { &mut cull.hidden } else { &mut cull.backfacing };
            match on {
                Some(on) => *slot = on,
                None => {
                    let keep = u8::from(*slot);
                    self.warn(loc, "bad-attribute", format!("Attribute \"cull\" \"{}\" {} must be 0 or 1; keeping {keep}", p.name, describe_value(&p.value)));
                }
            }
        }
    }

    fn basis(&mut self, spec: &BasisSpec, loc: &SourceLoc) -> Option<Mat4> {
        match spec {
            BasisSpec::Named(n) => match geom::basis::named(n) {
                Some((m, _)) => Some(m),
                None => {
                    self.error(loc, "bad-basis", format!("unknown basis \"{n}\""));
                    None
                }
            },
            BasisSpec::Matrix(m) => Some(Mat4::from_cols_array(m)),
        }
    }
}

/// A parameter's values as a message shows them: `[2]`, `[0.5 1]`, `["on"]`.
fn describe_value(value: &crate::rib::ParamValue) -> String {
    let items: Vec<String> = match value {
        crate::rib::ParamValue::Float(v) => v.iter().map(f32::to_string).collect(),
        crate::rib::ParamValue::Int(v) => v.iter().map(i32::to_string).collect(),
        crate::rib::ParamValue::Str(v) => v.iter().map(|s| format!("{s:?}")).collect(),
    };
    format!("[{}]", items.join(" "))
}

/// The layered shader of `kind` ("surface" or "displacement", any case) in `attrs`: `None` for
/// other kinds, `Some(None)` when that shader is not layered.
fn layered_slot<'a>(attrs: &'a mut crate::attrs::Attributes, kind: &str) -> Option<Option<&'a mut crate::shading::layers::LayeredShader>> {
    match kind.to_ascii_lowercase().as_str() {
        "surface" => Some(attrs.surface_layers.as_deref_mut()),
        "displacement" => Some(attrs.displacement_layers.as_deref_mut()),
        _ => None,
    }
}
