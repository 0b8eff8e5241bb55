//! Assembles bucket results into a frame and writes its displays.

use super::FrameSetup;
use crate::hider::BucketPixels;
use crate::output::{AovPixels, DisplayFrame, DisplayMode, EncodedRegion, FrameImage, OutputError, PlacementError, encode_band, encode_region_with, sub_rect, sub_rect_aov};

/// What a frame assembly keeps.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Keep {
    /// The displays' encoded samples, ready to write (what `reyes render` and the master need).
    #[default]
    Displays,
    /// The linear float image only (exposure not applied): for measuring error, no files.
    FloatImage,
    /// Both.
    Both,
}

/// A frame being assembled from bucket results (in any order).
#[derive(Debug)]
pub struct FrameAssembly {
    /// The displays' samples (crop-window sized), unless only the float image is kept.
    pub displays: Option<DisplayFrame>,
    /// The linear float image (crop-window sized, exposure not applied), when kept.
    pub image: Option<FrameImage>,
    x0: u32,
    y0: u32,
}

/// Encodes a bucket's pixels for every display of the frame: the part of a bucket's result
/// that the farm's RESULT carries, computed where the bucket was rendered. Pixels outside the
/// crop window are dropped; coordinates become image coordinates.
pub fn encode_bucket(setup: &FrameSetup, px: &BucketPixels) -> EncodedRegion {
    encode_pixels(setup, px, encode_region_with)
}

/// Encodes a band of a shared bucket's pixels ([`crate::render::BucketRenderer::begin_part`])
/// in plain samples for every display; the master joins the bands
/// ([`crate::output::join_bands`]) into what [`encode_bucket`] gives for the whole bucket.
pub fn encode_bucket_band(setup: &FrameSetup, px: &BucketPixels) -> EncodedRegion {
    encode_pixels(setup, px, encode_band)
}

/// Refuses a region that is not the `expected` rectangle (x, y, width, height in the image).
fn check_rectangle(expected: [u32; 4], region: &EncodedRegion) -> Result<(), PlacementError> {
    let got = [region.x0, region.y0, region.width, region.height];
    if got != expected {
        return Err(PlacementError::WrongRectangle { expected, got });
    }
    Ok(())
}

type Encoder = fn(&[[f32; 4]], &[f32], AovPixels<'_>, u32, (u32, u32), &crate::output::PixelTransform, &[crate::output::DisplaySpec]) -> EncodedRegion;

fn encode_pixels(setup: &FrameSetup, px: &BucketPixels, encode: Encoder) -> EncodedRegion {
    let [cx0, cx1, cy0, cy1] = setup.camera.crop;
    let (x0, x1) = (px.x0.max(cx0), (px.x0 + px.width).min(cx1));
    let (y0, y1) = (px.y0.max(cy0), (px.y0 + px.height).min(cy1));
    let (w, h) = (x1.saturating_sub(x0), y1.saturating_sub(y0));
    let origin = (x0 - cx0, y0 - cy0);
    let complete = px.rgba.len() == px.width as usize * px.height as usize && px.z.len() == px.rgba.len();
    let stride = setup.aovs.stride as usize;
    let aov_complete = px.aov.len() == px.rgba.len() * stride;
    if complete && aov_complete && (x0, y0, w, h) == (px.x0, px.y0, px.width, px.height) {
        // The usual case: the bucket lies inside the crop window, nothing to cut out.
        return encode(&px.rgba, &px.z, AovPixels { values: &px.aov, stride }, w, origin, &setup.pixel_transform(), &setup.displays);
    }
    // A malformed bucket (fewer pixels than its rectangle) encodes as nothing, which the
    // master refuses as the wrong rectangle.
    let at = (x0 - px.x0, y0 - px.y0);
    let (rgba, z) = sub_rect(&px.rgba, &px.z, px.width, at, (w, h)).unwrap_or_default();
    let aov = if stride == 0 { Vec::new() } else { sub_rect_aov(&px.aov, stride, px.width, at, (w, h)).unwrap_or_default() };
    encode(&rgba, &z, AovPixels { values: &aov, stride }, w, origin, &setup.pixel_transform(), &setup.displays)
}

impl FrameAssembly {
    /// An empty frame for `setup`'s crop window, keeping `keep`.
    pub fn new(setup: &FrameSetup, keep: Keep) -> Self {
        let [x0, x1, y0, y1] = setup.camera.crop;
        let (w, h) = (x1 - x0, y1 - y0);
        let n = w as usize * h as usize;
        let displays = (keep != Keep::FloatImage).then(|| DisplayFrame::new(w, h, &setup.displays));
        let image = (keep != Keep::Displays).then(|| FrameImage { width: w, height: h, rgba: vec![[0.0; 4]; n], z: vec![f32::INFINITY; n] });
        FrameAssembly { displays, image, x0, y0 }
    }

    /// Checks that `region` is exactly bucket `b`'s pixels, encoded for this frame's displays
    /// (a farm master checks a worker's RESULT before committing anything).
    pub fn check_encoded(&self, setup: &FrameSetup, b: crate::render::BucketId, region: &EncodedRegion) -> Result<(), PlacementError> {
        let (x0, y0, x1, y1) = setup.bucket_pixels(b);
        check_rectangle([x0 - self.x0, y0 - self.y0, x1 - x0, y1 - y0], region)?;
        match &self.displays {
            Some(d) => d.check(region),
            None => Ok(()),
        }
    }

    /// Checks that `region` is exactly the band of rows `part` of bucket `b` renders, in plain
    /// samples of this frame's displays ([`encode_bucket_band`]).
    pub fn check_band(&self, setup: &FrameSetup, b: crate::render::BucketId, part: crate::render::Part, region: &EncodedRegion) -> Result<(), PlacementError> {
        let (x0, y0, x1, y1) = setup.bucket_pixels(b);
        let (first, end) = part.rows(y1 - y0);
        check_rectangle([x0 - self.x0, y0 + first - self.y0, x1 - x0, end - first], region)?;
        match &self.displays {
            Some(d) => d.check_band(region),
            None => Ok(()),
        }
    }

    /// Places a bucket's encoded samples (from [`encode_bucket`], here or on a worker).
    pub fn add_encoded(&mut self, region: &EncodedRegion) -> Result<(), PlacementError> {
        match &mut self.displays {
            Some(d) => d.place(region),
            None => Ok(()),
        }
    }

    /// Copies a bucket's float pixels into the float image, when kept (pixels outside the
    /// crop window are ignored).
    pub fn add_float(&mut self, px: &BucketPixels) {
        let Some(image) = &mut self.image else { return };
        for row in 0..px.height {
            for col in 0..px.width {
                let (x, y) = (px.x0 + col, px.y0 + row);
                if x < self.x0 || y < self.y0 || x - self.x0 >= image.width || y - self.y0 >= image.height {
                    continue;
                }
                let d = ((y - self.y0) * image.width + (x - self.x0)) as usize;
                let s = (row * px.width + col) as usize;
                if let (Some(&c), Some(&z)) = (px.rgba.get(s), px.z.get(s)) {
                    image.rgba[d] = c;
                    image.z[d] = z;
                }
            }
        }
    }

    /// Writes every display. Returns the files written. Pixels no bucket covered (a partial
    /// render) are written as empty pixels.
    pub fn finish(self, setup: &FrameSetup) -> Result<Vec<std::path::PathBuf>, OutputError> {
        let mut displays = match self.displays {
            Some(d) => d,
            None => {
                // Only floats were kept: encode them whole.
                let mut image = self.image.unwrap_or_default();
                crate::output::apply_exposure_and_background(&mut image, &setup.pixel_transform());
                let mut written = Vec::new();
                for d in &setup.displays {
                    // The float image holds no output variables (only the encoded displays do).
                    if matches!(d.mode, DisplayMode::Aov { .. }) {
                        tracing::warn!(path = %d.path.display(), "output variable display not written: only the float image was kept");
                        continue;
                    }
                    crate::output::write_display(&image, d)?;
                    written.push(d.path.clone());
                }
                return Ok(written);
            }
        };
        displays.fill_uncovered(&setup.pixel_transform(), &setup.displays);
        let mut written = Vec::new();
        for (d, plane) in setup.displays.iter().zip(&displays.planes) {
            crate::output::write_frame_plane(plane, displays.width, displays.height, d)?;
            written.push(d.path.clone());
        }
        Ok(written)
    }
}
