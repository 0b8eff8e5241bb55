//! Option requests in the builder: image format, camera projection and windows, clipping,
//! depth of field, shutter, sampling, filtering, exposure, quantization, displays, hider and
//! `Option` itself, each checked and kept in the options of the frame being set up.

use super::*;

impl SceneBuilder {
    /// `"class type name"` for a Display mode that is the bare name of a declared variable (not
    /// one of the colour and depth modes); `None` otherwise.
    fn typed_display_mode(&self, mode: &str) -> Option<String> {
        let name = mode.trim();
        if name.contains(char::is_whitespace) || matches!(name.to_ascii_lowercase().as_str(), "rgb" | "rgba" | "rgbz" | "rgbaz" | "a" | "z" | "az") {
            return None;
        }
        let decl = self.decls.lookup(name, None)?;
        Some(format!("{} {name}", crate::rib::decl::decl_to_string(&decl)))
    }

    /// Camera, image, sampling and hider options, checked (a bad value is a located error and
    /// changes nothing).
    pub(super) fn option_request(&mut self, req: Request, loc: &SourceLoc) {
        match req {
            Request::Format { xres, yres, pixel_aspect } => {
                if !(1..=MAX_RESOLUTION).contains(&xres) || !(1..=MAX_RESOLUTION).contains(&yres) {
                    self.error(loc, "bad-option", format!("Format {xres} {yres}: resolution must be 1..{MAX_RESOLUTION}; ignored"));
                    return;
                }
                self.options.xres = xres as u32;
                self.options.yres = yres as u32;
                self.options.pixel_aspect = if pixel_aspect.is_finite() && pixel_aspect > 0.0 { pixel_aspect } else { 1.0 };
            }
            Request::FrameAspectRatio(a) => {
                if a.is_finite() && a > 0.0 {
                    self.options.frame_aspect = Some(a);
                } else {
                    self.error(loc, "bad-option", format!("FrameAspectRatio {a} must be positive; ignored"));
                }
            }
            Request::ScreenWindow { left, right, bottom, top } => {
                let ok = finite_all(&[left, right, bottom, top]) && (right - left).abs() > f32::MIN_POSITIVE && (top - bottom).abs() > f32::MIN_POSITIVE;
                if ok {
                    self.options.screen = Some([left, right, bottom, top]);
                } else {
                    self.error(loc, "bad-option", format!("ScreenWindow {left} {right} {bottom} {top} has zero or non-finite extent; ignored"));
                }
            }
            Request::CropWindow { xmin, xmax, ymin, ymax } => {
                let c = [xmin.clamp(0.0, 1.0), xmax.clamp(0.0, 1.0), ymin.clamp(0.0, 1.0), ymax.clamp(0.0, 1.0)];
                if finite_all(&[xmin, xmax, ymin, ymax]) && c[1] > c[0] && c[3] > c[2] {
                    self.options.crop = c;
                } else {
                    self.error(loc, "bad-option", "CropWindow is empty or non-finite; ignored");
                }
            }
            Request::Projection { name, params } => match name.as_str() {
                "perspective" => {
                    let fov = params.float("fov").unwrap_or(90.0);
                    if fov.is_finite() && (MIN_FOV..=MAX_FOV).contains(&fov) {
                        self.options.projection = ProjectionKind::Perspective { fov };
                    } else {
                        self.error(loc, "bad-option", format!("perspective fov {fov} must be in [{MIN_FOV}, {MAX_FOV}] degrees; using 90"));
                        self.options.projection = ProjectionKind::Perspective { fov: 90.0 };
                    }
                    self.ctm = Mat4::IDENTITY;
                    self.moving_ctm = None;
                }
                "orthographic" => {
                    self.options.projection = ProjectionKind::Orthographic;
                    self.ctm = Mat4::IDENTITY;
                    self.moving_ctm = None;
                }
                other => {
                    *self.unsupported.entry(format!("Projection \"{other}\"")).or_default() += 1;
                    self.warn(loc, "unsupported", format!("projection \"{other}\" is not supported; using perspective"));
                    self.options.projection = ProjectionKind::Perspective { fov: 90.0 };
                }
            },
            Request::Clipping { near, far } => {
                if near.is_finite() && near > 0.0 && far > near {
                    self.options.near = near;
                    self.options.far = far;
                } else {
                    self.error(loc, "bad-option", format!("Clipping {near} {far}: need 0 < near < far; ignored"));
                }
            }
            Request::ClippingPlane { x, y, z, nx, ny, nz } => {
                let p = crate::math::map_point(&self.ctm, Vec3::new(x, y, z));
                // Normals transform by the inverse transpose.
                let n = self.ctm.inverse().transpose().transform_vector3(Vec3::new(nx, ny, nz));
                if p.is_finite() && n.is_finite() && n.length_squared() > 0.0 {
                    self.options.clip_planes.push((p, n.normalize()));
                } else {
                    self.error(loc, "bad-option", "ClippingPlane with zero or non-finite normal; ignored");
                }
            }
            Request::DepthOfField { fstop, focal_length, focal_distance } => {
                if !fstop.is_finite() {
                    self.options.depth_of_field = None;
                } else if fstop > 0.0 && focal_length.is_finite() && focal_length > 0.0 && focal_distance.is_finite() && focal_distance > 0.0 {
                    self.options.depth_of_field = Some([fstop, focal_length, focal_distance]);
                } else {
                    self.error(loc, "bad-option", format!("DepthOfField {fstop} {focal_length} {focal_distance}: need fstop, focal length and focal distance > 0; ignored"));
                }
            }
            Request::Shutter { open, close } => {
                if open.is_finite() && close.is_finite() && close >= open {
                    self.options.shutter = [open, close];
                } else {
                    self.error(loc, "bad-option", format!("Shutter {open} {close}: need finite times with open ≤ close; ignored"));
                }
            }
            Request::RelativeDetail(v) => {
                if v.is_finite() && v > 0.0 {
                    self.options.relative_detail = v;
                } else {
                    self.error(loc, "bad-number", format!("RelativeDetail {v} must be positive; ignored"));
                }
            }
            Request::PixelVariance(_) | Request::ColorSamples { .. } | Request::Camera { .. } => {}
            Request::PixelSamples { x, y } => {
                let fix = |v: f32| if v.is_finite() { v.round().clamp(1.0, MAX_PIXEL_SAMPLES as f32) as u32 } else { 1 };
                let (sx, sy) = (fix(x), fix(y));
                if (sx as f32 - x).abs() > 0.5 || (sy as f32 - y).abs() > 0.5 {
                    self.warn(loc, "clamped", format!("PixelSamples {x} {y} clamped to {sx} {sy}"));
                }
                self.options.samples = (sx, sy);
            }
            Request::PixelFilter { name, xwidth, ywidth } => {
                let Some(kind) = Filter::kind_from_name(&name) else {
                    *self.unsupported.entry(format!("PixelFilter \"{name}\"")).or_default() += 1;
                    self.warn(loc, "unsupported", format!("unknown pixel filter \"{name}\"; keeping the current one"));
                    return;
                };
                let fix = |w: f32| if w.is_finite() { w.clamp(MIN_FILTER_WIDTH, MAX_FILTER_WIDTH) } else { 1.0 };
                let (xw, yw) = (fix(xwidth), fix(ywidth));
                if xw != xwidth || yw != ywidth {
                    self.warn(loc, "clamped", format!("PixelFilter widths {xwidth} {ywidth} clamped to {xw} {yw}"));
                }
                self.options.filter = Filter { kind, xwidth: xw, ywidth: yw };
            }
            Request::Exposure { gain, gamma } => {
                if gain.is_finite() && gamma.is_finite() && gamma > 0.0 {
                    self.options.exposure = Exposure { gain, gamma };
                } else {
                    self.error(loc, "bad-option", format!("Exposure {gain} {gamma}: need finite gain and gamma > 0; ignored"));
                }
            }
            Request::Imager { name, params } => self.imager(&name, &params, loc),
            Request::Quantize { kind, one, min, max, dither } => {
                let q = Quantize { zero: 0, one, min, max, dither: if dither.is_finite() { dither.max(0.0) } else { 0.0 } };
                if min > max {
                    self.error(loc, "bad-option", format!("Quantize min {min} > max {max}; ignored"));
                    return;
                }
                match kind.as_str() {
                    "rgba" => self.options.quantize_rgba = q,
                    "z" => self.options.quantize_z = q,
                    // An output variable's, by its name (used by Displays of that variable).
                    other => match crate::aov::parse_mode(other) {
                        Ok(request) => {
                            self.options.quantize_named.retain(|(n, _)| *n != request.name);
                            self.options.quantize_named.push((request.name, q));
                        }
                        Err(_) => self.warn(loc, "bad-option", format!("Quantize \"{other}\" not understood; ignored")),
                    },
                }
            }
            Request::Display { name, driver, mode, params } => {
                // A bare name declared earlier is an output variable of that type, as if inline.
                let mode = self.typed_display_mode(&mode).unwrap_or(mode);
                self.display(&name, &driver, &mode, &params, loc)
            }
            Request::Hider { name, params } => {
                // "stochastic" is PRMan's later name for the same hider (its "jitter" and
                // "depthfilter" mean what they mean for "hidden"): scenes exported for PRMan say it.
                if name != "hidden" && name != "stochastic" {
                    *self.unsupported.entry(format!("Hider \"{name}\"")).or_default() += 1;
                    self.warn(loc, "unsupported", format!("hider \"{name}\" is not supported; using \"hidden\""));
                }
                if let Some(j) = params.float("jitter") {
                    self.options.jitter = j != 0.0;
                }
                if let Some(d) = params.string("depthfilter") {
                    self.options.depth_filter = match d {
                        "min" => DepthFilter::Min,
                        "midpoint" => DepthFilter::Midpoint,
                        "max" => DepthFilter::Max,
                        "average" => DepthFilter::Average,
                        other => {
                            self.warn(loc, "bad-option", format!("depthfilter \"{other}\" unknown; using min"));
                            DepthFilter::Min
                        }
                    };
                }
            }
            Request::Option { name, params } => self.option(&name, &params, loc),
            other => debug_assert_ne!(other.group(), RequestGroup::Options, "{} has no arm in options.rs", other.name()),
        }
    }

    /// `Imager`: a compiled shader found for the name, else the built-in "background" ("null"
    /// turns the imager off).
    fn imager(&mut self, name: &str, params: &ParamList, loc: &SourceLoc) {
        self.options.background = None;
        self.options.imager = None;
        if name == crate::rib::support::NULL_SHADER || name.is_empty() {
            return;
        }
        match self.program_shader(name, params, loc, ShaderKind::Imager) {
            Some(Ok(r)) => self.options.imager = Some(r),
            Some(Err(())) => *self.unknown_shaders.entry(name.to_string()).or_default() += 1,
            None if name == "background" => {
                self.options.background = Some(params.float3("background").or_else(|| params.float3("bgcolor")).unwrap_or([0.0; 3]));
            }
            None => {
                if self.count_unknown_shader(name) {
                    self.warn(loc, "unknown-shader", format!("unknown imager shader \"{name}\": ignored (later uses of it are not reported again)"));
                }
            }
        }
    }

    /// The first number of `Option "{option}" "{key}"`, when given and finite; a non-finite one
    /// is a located error and ignored.
    fn finite_option(&mut self, params: &ParamList, option: &str, key: &str, loc: &SourceLoc) -> Option<f32> {
        let value = params.floats(key).and_then(|v| v.first().copied())?;
        if value.is_finite() {
            return Some(value);
        }
        self.error(loc, "bad-option", format!("Option \"{option}\" \"{key}\" must be a finite number; ignored"));
        None
    }

    fn option(&mut self, name: &str, params: &ParamList, loc: &SourceLoc) {
        match name {
            "limits" => {
                if let Some(v) = params.floats("bucketsize")
                    && let Some(&b) = v.first()
                {
                    if b >= 1.0 && b <= MAX_BUCKET_SIZE as f32 {
                        self.options.bucket_size = b as u32;
                    } else {
                        self.warn(loc, "bad-option", format!("bucketsize {b} out of range 1..{MAX_BUCKET_SIZE}; kept {}", self.options.bucket_size));
                    }
                }
                if let Some(v) = params.float("eyesplits") {
                    self.options.limits.eye_splits = v.clamp(0.0, 32.0) as u16;
                }
                if let Some(v) = params.float("gridsize") {
                    self.options.limits.grid_size = v.clamp(1.0, 65536.0) as u32;
                }
                if let Some(v) = params.float("texturememory") {
                    if v.is_finite() && v >= 1.0 {
                        self.options.textures.memory_kib = Some(v as u64);
                    } else {
                        self.warn(loc, "bad-option", format!("texturememory {v} KiB: must be at least 1; ignored"));
                    }
                }
            }
            // This renderer's own options.
            "reyes" => {
                if let Some(v) = params.string("crackprevention") {
                    match v {
                        "stitch" => self.options.limits.stitch_edges = true,
                        "none" => self.options.limits.stitch_edges = false,
                        other => self.warn(
                            loc,
                            "bad-option",
                            format!("crackprevention \"{other}\": expected \"stitch\" or \"none\"; kept {}", if self.options.limits.stitch_edges { "stitch" } else { "none" }),
                        ),
                    }
                }
                if let Some(v) = params.string("texturefilter") {
                    match crate::texture::ForcedFilter::parse(v) {
                        Ok(f) => self.options.textures.forced_filter = Some(f),
                        Err(e) => self.warn(loc, "bad-option", format!("{e}; each lookup keeps its own filter")),
                    }
                }
                if let Some(v) = params.float("runprogram") {
                    self.run_program_requested = v != 0.0;
                }
                if let Some(v) = params.float("runprogramtimeout") {
                    if v.is_finite() && v > 0.0 {
                        self.run_program_timeout = std::time::Duration::from_secs_f32(v);
                    } else {
                        self.warn(loc, "bad-option", format!("runprogramtimeout {v}: must be a positive number of seconds; kept {}", self.run_program_timeout.as_secs_f32()));
                    }
                }
                if let Some(v) = params.string("skewconvention") {
                    match v {
                        "bmrt" | "aqsis" => self.skew_rispec = false,
                        "rispec" => self.skew_rispec = true,
                        other => self.warn(
                            loc,
                            "bad-option",
                            format!("skewconvention \"{other}\": expected \"bmrt\" or \"rispec\"; kept {}", if self.skew_rispec { "rispec" } else { "bmrt" }),
                        ),
                    }
                }
                if let Some(v) = params.float("occlusionculling") {
                    // Either way the image is the same; off only costs time (for measurements).
                    self.options.limits.occlusion_culling = v != 0.0;
                }
                if let Some(v) = params.float("quietbuckets") {
                    // The image is the same either way; off only costs time (for measurements).
                    self.options.limits.quiet_buckets = v != 0.0;
                }
                if let Some(v) = params.string("specularconvention") {
                    match crate::shade::SpecularConvention::from_name(v) {
                        Some(c) => self.options.limits.specular = c,
                        None => self.warn(loc, "bad-option", format!("specularconvention \"{v}\": expected \"prman\" or \"rispec\"; kept {}", self.options.limits.specular.name())),
                    }
                }
                if let Some(v) = params.float("builtinshaders")
                    && self.overrides.builtin_shaders.is_none()
                {
                    // Off: standard shaders found as .sl files run compiled (for comparisons).
                    self.shaders.prefer_builtins = v != 0.0;
                }
            }
            "searchpath" => {
                if let Some(v) = params.string("shader") {
                    self.shaders.set_searchpath(v);
                }
                if let Some(v) = params.string("texture") {
                    self.options.textures.set_searchpath(v);
                }
            }
            "shutter" => {
                if let Some(offset) = self.finite_option(params, "shutter", "offset", loc) {
                    self.options.shutter_offset = offset;
                }
            }
            "shadow" => {
                if let Some(bias) = self.finite_option(params, "shadow", "bias", loc) {
                    self.options.shadow_bias = bias;
                }
            }
            "render" | "Render" => {
                if let Some(m) = params.float("multipass") {
                    self.options.multipass = m != 0.0;
                }
            }
            // Handled by the front end (searchpath) or meaningless for this renderer's output.
            "user" => crate::attrs::set_user_values(&mut self.options.user, params),
            "statistics" | "trace" | "Ri" | "system" => {}
            other => self.warn(loc, "unused-param", format!("Option \"{other}\" is not used by this renderer; ignored")),
        }
    }

    fn display(&mut self, name: &str, driver: &str, mode: &str, params: &ParamList, loc: &SourceLoc) {
        if let Some(rest) = name.strip_prefix('+') {
            self.options.displays.push((rest.to_string(), driver.to_string(), mode.to_string(), params.clone(), loc.clone()));
        } else {
            self.options.displays.clear();
            self.options.displays.push((name.to_string(), driver.to_string(), mode.to_string(), params.clone(), loc.clone()));
        }
    }
}
