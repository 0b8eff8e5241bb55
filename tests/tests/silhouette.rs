//! The teapot's silhouette against a mask computed independently of the renderer, by dense
//! evaluation of its Bezier patches: no background pixel inside the mask (no cracks between
//! grids diced at different rates) and no covered pixel outside it.

use glam::{Mat4, Vec3};
use reyes_core::scene::Overrides;
use reyes_tests::{project_scene, render};

/// The 32 Bezier patches of `newell_teapot.rib`, read with a parser of our own (not the
/// renderer's): every `Patch "bicubic" "P" [48 numbers]`.
fn teapot_patches(file: &str) -> Vec<[Vec3; 16]> {
    let text = std::fs::read_to_string(project_scene(file)).expect("teapot data");
    let mut patches = Vec::new();
    for chunk in text.split("Patch").skip(1) {
        let Some(open) = chunk.find('[') else { continue };
        let Some(close) = chunk.find(']') else { continue };
        let nums: Vec<f32> = chunk[open + 1..close].split_whitespace().filter_map(|t| t.parse().ok()).collect();
        if nums.len() == 48 {
            let mut p = [Vec3::ZERO; 16];
            for (k, q) in p.iter_mut().enumerate() {
                *q = Vec3::new(nums[3 * k], nums[3 * k + 1], nums[3 * k + 2]);
            }
            patches.push(p);
        }
    }
    patches
}

fn bernstein(t: f32) -> [f32; 4] {
    let s = 1.0 - t;
    [s * s * s, 3.0 * t * s * s, 3.0 * t * t * s, t * t * t]
}

/// Pixels hit by densely evaluated surface points, for a camera `to_camera`, fov and resolution.
fn dense_mask(file: &str, to_camera: Mat4, fov_deg: f32, w: usize, h: usize) -> Vec<bool> {
    let mut mask = vec![false; w * h];
    let aspect = w as f32 / h as f32;
    let f = 1.0 / (fov_deg.to_radians() / 2.0).tan();
    let n = 240;
    for patch in teapot_patches(file) {
        for a in 0..=n {
            let bu = bernstein(a as f32 / n as f32);
            for b in 0..=n {
                let bv = bernstein(b as f32 / n as f32);
                let mut p = Vec3::ZERO;
                for (j, wv) in bv.iter().enumerate() {
                    for (i, wu) in bu.iter().enumerate() {
                        p += patch[4 * j + i] * (wu * wv);
                    }
                }
                let c = to_camera.transform_point3(p);
                if c.z <= 0.0 {
                    continue;
                }
                // Screen window [-aspect, aspect] × [-1, 1].
                let sx = c.x * f / c.z;
                let sy = c.y * f / c.z;
                let x = (sx + aspect) / (2.0 * aspect) * w as f32;
                let y = (1.0 - sy) / 2.0 * h as f32;
                if x >= 0.0 && y >= 0.0 && (x as usize) < w && (y as usize) < h {
                    mask[y as usize * w + x as usize] = true;
                }
            }
        }
    }
    mask
}

/// Renders `scene` and compares it with the dense mask of `data`: returns (inner pixels not fully
/// covered, covered pixels outside), after asserting the mask is substantial.
/// Pixels (x, y) with their coverage.
type PixelList = Vec<(usize, usize, f32)>;

fn check_silhouette(scene: &str, data: &str, to_world_camera: Mat4, fov: f32, erode: usize) -> (PixelList, PixelList) {
    let r = render(&project_scene(scene), Overrides::default(), 2, None);
    let (w, h) = (r.image.width as usize, r.image.height as usize);
    let object = Mat4::from_rotation_x((-90f32).to_radians()) * Mat4::from_translation(Vec3::new(-0.2625, 0.0, -1.575));
    let mask = dense_mask(data, to_world_camera * object, fov, w, h);
    let at = |m: &Vec<bool>, x: usize, y: usize| m[y * w + x];
    let mut cracks = Vec::new();
    let mut spill = Vec::new();
    let mut inside = 0;
    // "Inside" pixels have the whole (2·erode+1)² neighbourhood in the mask, "outside" ones none
    // of it: the margin absorbs the flat-micropolygon (chord) approximation of a curved
    // silhouette, which grows with the shading rate and is not a crack.
    let e = erode as isize;
    for y in erode..h - erode {
        for x in erode..w - erode {
            let mut all = true;
            let mut none = true;
            for dy in -e..=e {
                for dx in -e..=e {
                    let m = at(&mask, (x as isize + dx) as usize, (y as isize + dy) as usize);
                    all &= m;
                    none &= !m;
                }
            }
            let alpha = r.image.rgba[y * w + x][3];
            if all {
                inside += 1;
                if alpha < 0.999 {
                    cracks.push((x, y, alpha));
                }
            } else if none && alpha > 0.0 {
                spill.push((x, y, alpha));
            }
        }
    }
    assert!(inside > 1000, "{scene}: the mask holds the teapot ({inside} inner pixels)");
    (cracks, spill)
}

#[test]
fn teapot_silhouette_matches_dense_bezier_evaluation() {
    let cam = Mat4::from_translation(Vec3::new(0.0, 0.0, 12.0)) * Mat4::from_rotation_x((-25f32).to_radians()) * Mat4::from_rotation_y(35f32.to_radians());
    let (gaps, spill) = check_silhouette("tests/scenes/teapot_silhouette.rib", "tests/scenes/newell_teapot.rib", cam, 30.0, 1);
    assert!(spill.is_empty(), "{} covered pixels outside the silhouette, e.g. {:?}", spill.len(), &spill[..spill.len().min(8)]);
    // The Newell model itself is not watertight where the handle, spout and lid meet the body;
    // the crack test below uses the closed body alone.
    assert!(gaps.len() <= 12, "{} pixels inside the silhouette not fully covered, e.g. {:?}", gaps.len(), &gaps[..gaps.len().min(8)]);
}

#[test]
fn no_cracks_between_grids_at_a_grazing_view() {
    let cam = Mat4::from_translation(Vec3::new(0.0, -0.4, 7.0)) * Mat4::from_rotation_x((-2f32).to_radians()) * Mat4::from_rotation_y(80f32.to_radians());
    let (cracks, spill) = check_silhouette("tests/scenes/teapot_grazing.rib", "tests/scenes/teapot_body.rib", cam, 45.0, 2);
    assert!(cracks.is_empty(), "{} background pixels inside the silhouette, e.g. {:?}", cracks.len(), &cracks[..cracks.len().min(8)]);
    assert!(spill.is_empty(), "{} covered pixels outside the silhouette, e.g. {:?}", spill.len(), &spill[..spill.len().min(8)]);
}

#[test]
fn no_cracks_on_the_closed_body_at_the_default_view() {
    let cam = Mat4::from_translation(Vec3::new(0.0, 0.0, 12.0)) * Mat4::from_rotation_x((-25f32).to_radians()) * Mat4::from_rotation_y(35f32.to_radians());
    let (cracks, spill) = check_silhouette("tests/scenes/teapot_body_view.rib", "tests/scenes/teapot_body.rib", cam, 30.0, 1);
    assert!(cracks.is_empty(), "{} background pixels inside the silhouette, e.g. {:?}", cracks.len(), &cracks[..cracks.len().min(8)]);
    assert!(spill.is_empty(), "{} covered pixels outside", spill.len());
}
