//! Texture-making requests in the builder: MakeTexture, the environments and MakeShadow are
//! queued for the frame (shadows are made before the world that reads them); brick maps are not.

use super::*;

impl SceneBuilder {
    /// Texture, environment and shadow making.
    pub(super) fn texture_request(&mut self, req: Request, loc: &SourceLoc) {
        match req {
            Request::MakeShadow { picture, texture, .. } => {
                if self.in_world {
                    self.error(loc, "nesting", "MakeShadow inside a world block; ignored");
                } else {
                    self.make_shadows.push(crate::shadow::MakeShadowJob { picture: picture.into(), texture: texture.into(), loc: loc.clone() });
                }
            }
            Request::MakeTexture { picture, texture, swrap, twrap, filter, swidth, twidth, .. } => {
                let mut wrap = |name: &str| {
                    crate::texture::Wrap::from_name(name).unwrap_or_else(|| {
                        self.warn(loc, "bad-parameter", format!("MakeTexture wrap mode \"{name}\": expected periodic, clamp or black; periodic used"));
                        crate::texture::Wrap::Periodic
                    })
                };
                let kind = crate::texture::make::MakeKind::Texture { swrap: wrap(&swrap), twrap: wrap(&twrap) };
                self.make_texture(vec![picture], texture, kind, &filter, swidth, twidth, loc);
            }
            Request::MakeLatLongEnvironment { picture, texture, filter, swidth, twidth, .. } => {
                self.make_texture(vec![picture], texture, crate::texture::make::MakeKind::LatLong, &filter, swidth, twidth, loc);
            }
            Request::MakeCubeFaceEnvironment { faces, texture, fov, filter, swidth, twidth, .. } => {
                if faces.len() == 6 {
                    self.make_texture(faces, texture, crate::texture::make::MakeKind::CubeFace { fov }, &filter, swidth, twidth, loc);
                } else {
                    self.error(loc, "bad-request", format!("MakeCubeFaceEnvironment needs six faces, not {}; ignored", faces.len()));
                }
            }
            Request::MakeBrickMap { .. } => {
                *self.unsupported.entry("MakeBrickMap".into()).or_default() += 1;
                self.warn(loc, "unsupported", "MakeBrickMap is not supported; ignored");
            }
            other => debug_assert_ne!(other.group(), RequestGroup::Textures, "{} has no arm in textures.rs", other.name()),
        }
    }

    /// Queues a texture-making request for the next frame (outside a world block only).
    #[allow(clippy::too_many_arguments)]
    fn make_texture(&mut self, inputs: Vec<String>, output: String, kind: crate::texture::make::MakeKind, filter: &str, swidth: f32, twidth: f32, loc: &SourceLoc) {
        if self.in_world {
            self.error(loc, "nesting", "texture-making request inside a world block; ignored");
            return;
        }
        let filter = crate::texture::make::MipFilter::from_request(filter, swidth, twidth);
        self.make_textures.push(crate::texture::make::MakeTextureJob { inputs, output, kind, filter, loc: loc.clone() });
    }
}
