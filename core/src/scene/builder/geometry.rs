//! Geometry requests in the builder: procedurals are expanded here (DelayedReadArchive,
//! RunProgram; DynamicLoad is refused), every other primitive goes to [`SceneBuilder::geometry`].

use super::*;

impl SceneBuilder {
    /// Primitives and procedurals.
    pub(super) fn geometry_request(&mut self, req: Request, loc: &SourceLoc) {
        match req {
            Request::Procedural { kind, args, bound } if kind == "DelayedReadArchive" => {
                if self.in_world {
                    self.delayed_read_archive(&args, &bound, loc);
                } else {
                    self.error(loc, "nesting", "Procedural outside WorldBegin/WorldEnd; ignored");
                }
            }
            Request::Procedural { kind, args, bound } if kind == "RunProgram" => {
                if self.in_world {
                    self.run_program(&args, &bound, loc);
                } else {
                    self.error(loc, "nesting", "Procedural outside WorldBegin/WorldEnd; ignored");
                }
            }
            Request::Procedural { kind, .. } if kind == "DynamicLoad" => {
                *self.unsupported.entry("Procedural \"DynamicLoad\"".into()).or_default() += 1;
                // Without --allow-run-program the parser has already refused it, located.
                if self.overrides.allow_run_program {
                    self.error(
                        loc,
                        "refused",
                        "Procedural \"DynamicLoad\" would load native code into the renderer: refused (use \"RunProgram\" or \"DelayedReadArchive\"); skipped",
                    );
                }
            }
            // Every other primitive (the table's geometry section: only that reaches here).
            primitive => {
                debug_assert_eq!(primitive.group(), RequestGroup::Geometry, "{} is no primitive", primitive.name());
                self.geometry(&primitive, loc);
            }
        }
    }

    /// `Procedural "RunProgram" [program data]`: asks the helper (RISpec's protocol, see
    /// [`crate::scene::run_program`]) and reads its RIB here, in an attribute block, as an archive.
    fn run_program(&mut self, args: &[String], bound: &[f32; 6], loc: &SourceLoc) {
        let (Some(program), data) = (args.first(), args.get(1).map_or("", String::as_str)) else {
            self.error(loc, "bad-procedural", "RunProgram needs a program name");
            return;
        };
        if !(self.run_program_requested && self.overrides.allow_run_program) {
            *self.unsupported.entry("Procedural \"RunProgram\"".into()).or_default() += 1;
            // Without --allow-run-program the parser has already refused it, located.
            if self.overrides.allow_run_program {
                self.error(
                    loc,
                    "refused",
                    format!("RunProgram \"{program}\" is off: the scene must ask for it with Option \"reyes\" \"runprogram\" 1 (before the procedural); skipped"),
                );
            }
            return;
        }
        let b = crate::math::Bound3 { min: Vec3::new(bound[0], bound[2], bound[4]), max: Vec3::new(bound[1], bound[3], bound[5]) };
        // RISpec's detail: the bound's raster area (infinite when it cannot be projected).
        let detail = self
            .world_camera
            .as_ref()
            .filter(|_| b.is_finite() && !b.is_empty())
            .and_then(|cam| cam.raster_bound_in_front(&b.transformed(&self.ctm)))
            .map_or(f32::INFINITY, |r| (r.max.x - r.min.x).max(0.0) * (r.max.y - r.min.y).max(0.0));
        let Some(opts) = self.parse_opts.clone() else {
            self.error(loc, "bad-procedural", format!("RunProgram \"{program}\": no scene folder to run it in"));
            return;
        };
        let rib = match self.run_programs.request(program, &opts.root, detail, data, self.run_program_timeout) {
            Ok(rib) => rib,
            Err(e) => {
                self.error(loc, "run-program", format!("RunProgram: {e}; skipped"));
                return;
            }
        };
        if self.delayed_depth >= 16 {
            self.error(loc, "nesting", format!("RunProgram \"{program}\": nested too deeply"));
            return;
        }
        self.delayed_depth += 1;
        self.push(Block::Attribute);
        if let Err(e) = crate::rib::parse_bytes(&format!("RunProgram \"{program}\""), &rib, &opts, self) {
            self.error(loc, "run-program", format!("RunProgram \"{program}\": {e}"));
        }
        self.pop(Block::Attribute, loc, "RunProgram");
        self.delayed_depth -= 1;
    }

    fn geometry(&mut self, req: &Request, loc: &SourceLoc) {
        match self.moving_ctm.as_ref().map(|m| m.times.clone()) {
            // Under a moving transform: the same request at every key of the transform.
            Some(times) => {
                let keys: Vec<(&Request, f32)> = times.into_iter().map(|t| (req, t)).collect();
                self.geometry_keyed(&keys, loc);
            }
            None => self.geometry_at_keys(&[(req, self.ctm)], None, loc),
        }
    }
}
