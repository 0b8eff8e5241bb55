//! Aqsis's automatic shadow maps: with `Option "render" "multipass" 1`, every light declared
//! under `Attribute "autoshadows" "shadowmapname" [name]` (and optionally `"res" [n]`, default
//! 300) gets a depth pass rendered from the light before the world's own frame, written as the
//! shadow map `name` that the light's shader then reads.
//!
//! The pass replays the world's recorded requests through the same builder with the camera
//! moved to the light, so every primitive, instance and motion block is built exactly as in
//! the beauty pass. Its camera follows Aqsis (libs/core/renderer.cpp, `RenderAutoShadows`): the
//! scene's projection (so its field of view), a square `res`×`res` image with ScreenWindow
//! -1 1 -1 1, one sample per pixel, a 1×1 box filter, no jitter, the midpoint depth filter and
//! no depth of field.

use super::{Options, SceneBuilder};
use crate::filter::{Filter, FilterKind};
use crate::hider::DepthFilter;
use crate::rib::{ParamList, Request, SourceLoc};
use glam::Mat4;

/// Resolution Aqsis gives an automatic shadow map without a `"res"` attribute.
pub(super) const DEFAULT_RES: u32 = 300;
/// Largest automatic shadow map side accepted.
const MAX_RES: u32 = 16384;

/// `Attribute "autoshadows"` as it stands on a light.
#[derive(Clone, Debug, PartialEq)]
pub(super) struct AutoShadowAttr {
    /// The map's file name (empty: no automatic map).
    pub map: String,
    /// Its side in pixels.
    pub res: u32,
}

impl Default for AutoShadowAttr {
    fn default() -> Self {
        AutoShadowAttr { map: String::new(), res: DEFAULT_RES }
    }
}

/// A light that asked for an automatic shadow map in the current world.
#[derive(Clone, Debug)]
pub(super) struct AutoShadowLight {
    map: String,
    res: u32,
    /// World space to the light's space: the pass's camera transform.
    world_to_light: Mat4,
    /// Where the light was declared.
    loc: SourceLoc,
}

/// The world being recorded for automatic shadow passes.
#[derive(Debug, Default)]
pub(super) struct WorldLog {
    /// Every request between WorldBegin and WorldEnd, in order.
    requests: Vec<(Request, SourceLoc)>,
    /// Lights that asked for a map.
    lights: Vec<AutoShadowLight>,
}

impl SceneBuilder {
    /// `Attribute "autoshadows" ...`.
    pub(super) fn autoshadow_attribute(&mut self, params: &ParamList, loc: &SourceLoc) {
        if let Some(name) = params.string("shadowmapname") {
            self.attr.autoshadow.map = name.to_string();
        }
        if let Some(r) = params.float("res") {
            if r.is_finite() && r >= 1.0 && r <= MAX_RES as f32 {
                self.attr.autoshadow.res = r as u32;
            } else {
                self.error(loc, "bad-attribute", format!("Attribute \"autoshadows\" \"res\" {r} must be 1..{MAX_RES}; keeping {}", self.attr.autoshadow.res));
            }
        }
    }

    /// At WorldBegin: start recording when the scene asks for multipass rendering.
    pub(super) fn autoshadow_world_begin(&mut self) {
        self.world_log = (self.options.multipass && !self.replaying_world).then(WorldLog::default);
    }

    /// Every request inside a recorded world (called before it is handled).
    pub(super) fn autoshadow_record(&mut self, req: &Request, loc: &SourceLoc) {
        if let Some(log) = &mut self.world_log
            && self.in_world
            && !matches!(req, Request::WorldEnd | Request::FrameEnd)
        {
            log.requests.push((req.clone(), loc.clone()));
        }
    }

    /// A light was declared with `to_camera` as its space.
    pub(super) fn autoshadow_light(&mut self, to_camera: Mat4, loc: &SourceLoc) {
        if self.replaying_world || !self.in_world || self.attr.autoshadow.map.is_empty() {
            return;
        }
        let Some(log) = &mut self.world_log else { return };
        // Light space is the pass's camera space: world → camera → light.
        let world_to_light = to_camera.inverse() * self.world_to_camera;
        if !world_to_light.is_finite() {
            self.error(loc, "bad-transform", format!("automatic shadow map \"{}\": the light's transform is singular; no map made", self.attr.autoshadow.map));
            return;
        }
        log.lights.push(AutoShadowLight { map: self.attr.autoshadow.map.clone(), res: self.attr.autoshadow.res, world_to_light, loc: loc.clone() });
    }

    /// At WorldEnd, after the world's frame was made: render one depth pass per light that asked
    /// for a map, and put them before that frame (with the frame's MakeShadow/MakeTexture jobs,
    /// which must run before anything of the world renders).
    pub(super) fn autoshadow_world_end(&mut self, loc: &SourceLoc) {
        let Some(log) = self.world_log.take() else { return };
        if log.lights.is_empty() || self.frames.is_empty() {
            return;
        }
        let mut insert_at = self.frames.len() - 1;
        let first_pass = insert_at;
        for light in &log.lights {
            let saved_options = self.options.clone();
            let saved = (self.ctm, self.moving_ctm.take(), self.frames_made);
            let (diagnostics, unknown, unsupported) = (self.diagnostics.len(), self.unknown_shaders.clone(), self.unsupported.clone());
            self.options = shadow_pass_options(&saved_options, light);
            self.ctm = light.world_to_light;
            self.replaying_world = true;
            let frames_before = self.frames.len();
            self.handle(Request::WorldBegin, &light.loc);
            for (req, req_loc) in &log.requests {
                self.handle(req.clone(), req_loc);
            }
            if self.in_world {
                self.handle(Request::WorldEnd, loc);
            }
            self.replaying_world = false;
            self.options = saved_options;
            (self.ctm, self.moving_ctm, self.frames_made) = (saved.0, saved.1, saved.2);
            // The beauty pass already reported everything the world says.
            self.diagnostics.truncate(diagnostics);
            self.unknown_shaders = unknown;
            self.unsupported = unsupported;
            if self.frames.len() != frames_before + 1 {
                continue;
            }
            let (Some(frame), Some(mark), Some(_)) = (self.frames.pop(), self.frame_marks.pop(), self.output_overridden.pop()) else { continue };
            self.frames.insert(insert_at, frame);
            self.frame_marks.insert(insert_at, mark);
            self.output_overridden.insert(insert_at, false);
            insert_at += 1;
        }
        // The world's jobs run before its first pass.
        let beauty = insert_at;
        if beauty != first_pass {
            let make_shadows = std::mem::take(&mut self.frames[beauty].make_shadows);
            let make_textures = std::mem::take(&mut self.frames[beauty].make_textures);
            self.frames[first_pass].make_shadows = make_shadows;
            self.frames[first_pass].make_textures = make_textures;
        }
    }
}

/// The options of a light's depth pass (Aqsis's `RenderAutoShadows`).
fn shadow_pass_options(beauty: &Options, light: &AutoShadowLight) -> Options {
    let mut o = beauty.clone();
    o.xres = light.res;
    o.yres = light.res;
    o.pixel_aspect = 1.0;
    o.frame_aspect = Some(1.0);
    o.screen = Some([-1.0, 1.0, -1.0, 1.0]);
    o.crop = [0.0, 1.0, 0.0, 1.0];
    o.samples = (1, 1);
    o.filter = Filter { kind: FilterKind::Box, xwidth: 1.0, ywidth: 1.0 };
    o.jitter = false;
    o.depth_filter = DepthFilter::Midpoint;
    o.depth_of_field = None;
    o.imager = None;
    o.multipass = false;
    o.displays = vec![(light.map.clone(), "shadow".to_string(), "z".to_string(), ParamList::default(), light.loc.clone())];
    o
}
