//! Crack tests for subdivision surfaces and NURBS: closed convex shapes seen obliquely with a
//! coarse shading rate, so neighbouring pieces (subdivision patches of different depths, NURBS
//! spans and separate patches sharing seams) dice at different rates. The silhouette of a convex
//! shape crosses every row as one run of pixels: any pixel well inside a run that is not fully
//! covered is background showing through a crack.

use reyes_core::scene::Overrides;
use reyes_tests::{project_scene, render};

/// (pixels inside the silhouette not fully covered, pixels inside).
fn interior_gaps(scene: &str) -> (Vec<(usize, usize, f32)>, usize) {
    let r = render(&project_scene(scene), Overrides::default(), 2, None);
    assert!(r.diagnostics.iter().all(|d| !d.to_string().contains("unsupported")), "{:?}", r.diagnostics);
    let (w, h) = (r.image.width as usize, r.image.height as usize);
    let alpha = |x: usize, y: usize| r.image.rgba[y * w + x][3];
    let (mut gaps, mut inside) = (Vec::new(), 0);
    for y in 0..h {
        let covered: Vec<usize> = (0..w).filter(|&x| alpha(x, y) > 0.5).collect();
        let (Some(&first), Some(&last)) = (covered.first(), covered.last()) else { continue };
        // Two pixels of margin: the silhouette's own partial coverage is not a crack.
        for x in first + 2..last.saturating_sub(1) {
            inside += 1;
            if alpha(x, y) < 0.999 {
                gaps.push((x, y, alpha(x, y)));
            }
        }
    }
    (gaps, inside)
}

#[test]
fn no_cracks_between_subdivision_patches_at_a_grazing_view() {
    let (gaps, inside) = interior_gaps("tests/scenes/subdiv_grazing.rib");
    assert!(inside > 5000, "the cube covers the frame ({inside} inner pixels)");
    assert!(gaps.is_empty(), "{} background pixels inside the silhouette, e.g. {:?}", gaps.len(), &gaps[..gaps.len().min(8)]);
}

#[test]
fn no_cracks_between_nurbs_spans_and_patches_at_a_grazing_view() {
    let (gaps, inside) = interior_gaps("tests/scenes/nurbs_grazing.rib");
    assert!(inside > 3000, "the tube covers the frame ({inside} inner pixels)");
    assert!(gaps.is_empty(), "{} background pixels inside the silhouette, e.g. {:?}", gaps.len(), &gaps[..gaps.len().min(8)]);
}
