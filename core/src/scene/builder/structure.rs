//! Structure requests in the builder: frame, world, attribute, transform and solid blocks,
//! retained objects and their instances, and the start of motion blocks. Declarations,
//! archives and conditionals were resolved by the parser and need nothing here.

use super::*;

impl SceneBuilder {
    /// Frame, world, attribute, transform, solid, object and motion blocks.
    pub(super) fn structure_request(&mut self, req: Request, loc: &SourceLoc) {
        match req {
            // The parser has reported a bad declaration where it is; the table keeps the good ones
            // (output-variable Displays read it).
            Request::Declare { name, declaration } => {
                let _ = self.decls.declare(&name, &declaration);
            }
            Request::Version(_) | Request::ErrorHandler(_) | Request::ReadArchive { .. } => {}
            Request::ArchiveBegin { .. } | Request::ArchiveEnd => {}
            Request::IfBegin(_) | Request::ElseIf(_) | Request::Else | Request::IfEnd => {}
            Request::FrameBegin(n) => {
                self.frame_number = n;
                self.frame_options.push(self.options.clone());
                self.push(Block::Frame);
            }
            Request::FrameEnd => {
                if self.in_world {
                    self.error(loc, "nesting", "FrameEnd inside a world block: closing the world");
                    self.world_end(loc);
                }
                self.pop(Block::Frame, loc, "FrameEnd");
                if let Some(o) = self.frame_options.pop() {
                    self.options = o;
                }
            }
            Request::WorldBegin => self.world_begin(loc),
            Request::WorldEnd => self.world_end(loc),
            Request::AttributeBegin => self.push(Block::Attribute),
            Request::AttributeEnd => self.pop(Block::Attribute, loc, "AttributeEnd"),
            Request::TransformBegin => self.push(Block::Transform),
            Request::TransformEnd => self.pop(Block::Transform, loc, "TransformEnd"),
            Request::SolidBegin(op) => self.solid_begin(&op, loc),
            Request::SolidEnd => {
                if matches!(self.stack.last(), Some((Block::Solid, ..))) {
                    self.solid_stack.pop();
                }
                self.pop(Block::Solid, loc, "SolidEnd");
            }
            Request::ObjectBegin(h) => self.recording = Some((h, Vec::new())),
            Request::ObjectEnd => self.error(loc, "nesting", "ObjectEnd without ObjectBegin"),
            Request::ObjectInstance(h) => {
                let Some(body) = self.objects.get(&h).cloned() else {
                    self.error(loc, "unknown-object", format!("ObjectInstance of undefined object {h}"));
                    return;
                };
                if self.instancing_depth > 16 {
                    self.error(loc, "nesting", "object instances nested too deeply");
                    return;
                }
                self.instancing_depth += 1;
                self.push(Block::Attribute);
                for (r, l) in body {
                    self.handle(r, &l);
                }
                self.pop(Block::Attribute, loc, "ObjectInstance");
                self.instancing_depth -= 1;
            }
            Request::MotionBegin(times) => self.motion = Some(MotionBlock { times, loc: loc.clone(), requests: Vec::new() }),
            Request::MotionEnd => self.error(loc, "nesting", "MotionEnd without MotionBegin"),
            other => debug_assert_ne!(other.group(), RequestGroup::Structure, "{} has no arm in structure.rs", other.name()),
        }
    }

    /// `SolidBegin`: opens a solid, a child of the enclosing one if any.
    fn solid_begin(&mut self, op_name: &str, loc: &SourceLoc) {
        let parent = self.solid_stack.iter().rev().find_map(|n| *n);
        self.push(Block::Solid);
        let node = if !self.in_world {
            self.error(loc, "nesting", "SolidBegin outside WorldBegin/WorldEnd has no geometry to combine");
            None
        } else if self.solid_stack.len() >= MAX_SOLID_DEPTH {
            self.error(loc, "bad-solid", format!("SolidBegin nested deeper than {MAX_SOLID_DEPTH} blocks; its contents are drawn as ordinary geometry"));
            None
        } else {
            match SolidOp::from_name(op_name) {
                None => {
                    self.error(loc, "bad-solid", format!("SolidBegin \"{op_name}\" is not an operation (primitive, union, intersection or difference); the block is ignored and what it holds joins the enclosing solid, if any"));
                    None
                }
                Some(_) if parent.is_some_and(|p| self.solids.nodes[p as usize].op == SolidOp::Primitive) => {
                    self.warn(loc, "bad-solid", format!("SolidBegin \"{op_name}\" inside a SolidBegin \"primitive\": its geometry belongs to the enclosing primitive"));
                    None
                }
                Some(op) => {
                    let index = self.solids.nodes.len() as u32;
                    let root = parent.map_or(index, |p| self.solids.nodes[p as usize].root);
                    self.solids.nodes.push(SolidNode { op, children: Vec::new(), root });
                    if let Some(p) = parent {
                        self.solids.nodes[p as usize].children.push(index);
                    }
                    if op == SolidOp::Primitive {
                        self.attr.attrs.solid = Some(index);
                    }
                    Some(index)
                }
            }
        };
        self.solid_stack.push(node);
    }

    fn world_begin(&mut self, loc: &SourceLoc) {
        if self.in_world {
            self.error(loc, "nesting", "WorldBegin inside a world block");
            return;
        }
        self.push(Block::World);
        self.in_world = true;
        self.options.camera_transform = self.ctm;
        self.world_to_camera = self.ctm;
        self.moving_world = self.moving_ctm.clone();
        self.autoshadow_world_begin();
        let o = self.effective_options();
        self.world_camera = Some(frame_camera(&o, [0, o.xres, 0, o.yres]));
        self.world_filter_radius = o.filter.radius();
        self.coord_systems.insert("world".into(), self.ctm);
        self.coord_systems.insert("camera".into(), Mat4::IDENTITY);
        self.coord_systems.insert("screen".into(), Mat4::IDENTITY);
        self.attr_table.clear();
        self.attr_index.clear();
        self.last_attr_index = None;
        self.lights.truncate(self.lights_outside_world);
        let kept = self.lights_outside_world;
        self.light_handles.retain(|_, &mut i| (i as usize) < kept);
        self.prims.clear();
        self.motion_table = geom::MotionTable::default();
        self.deferred_requests = Default::default();
        self.deferred_known.clear();
        self.next_prim_id = 0;
        self.solids = SolidTable::default();
        self.solid_stack.clear();
        self.primvar_opacity = false;
        self.primvar_names.clear();
        self.world_attrs.clear();
    }

    fn world_end(&mut self, loc: &SourceLoc) {
        if !self.in_world {
            self.error(loc, "nesting", "WorldEnd without WorldBegin");
            return;
        }
        // Close anything left open inside the world, with a message.
        while let Some((b, ..)) = self.stack.last() {
            if *b == Block::World {
                break;
            }
            let b = *b;
            self.error(loc, "nesting", format!("{b:?}Begin not closed before WorldEnd"));
            self.stack.pop();
        }
        self.pop(Block::World, loc, "WorldEnd");
        self.in_world = false;
        self.world_camera = None;
        self.solid_stack.clear();
        let setup = self.frame_setup(loc);
        let mut prims = std::mem::take(&mut self.prims);
        crate::scene::memory::pack_prims(&mut prims, &setup.motion);
        let make_shadows = std::mem::take(&mut self.make_shadows);
        let make_textures = std::mem::take(&mut self.make_textures);
        self.frames.push(Frame { setup, prims, make_shadows, make_textures });
        self.frame_marks.push(self.diagnostics.len());
        self.frames_made += 1;
        self.autoshadow_world_end(loc);
    }
}
