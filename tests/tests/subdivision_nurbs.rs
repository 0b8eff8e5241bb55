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
    // Each row's and each column's run of covered pixels (convex shapes: one run each).
    let run = |covered: Vec<usize>| covered.first().copied().zip(covered.last().copied());
    let rows: Vec<Option<(usize, usize)>> = (0..h).map(|y| run((0..w).filter(|&x| alpha(x, y) > 0.5).collect())).collect();
    let cols: Vec<Option<(usize, usize)>> = (0..w).map(|x| run((0..h).filter(|&y| alpha(x, y) > 0.5).collect())).collect();
    // Two pixels of margin both ways: the silhouette's own partial coverage is not a crack.
    let within = |r: Option<(usize, usize)>, i: usize| r.is_some_and(|(a, b)| i >= a + 2 && i + 2 <= b);
    for (y, &row) in rows.iter().enumerate() {
        for (x, &col) in cols.iter().enumerate() {
            if within(row, x) && within(col, y) {
                inside += 1;
                if alpha(x, y) < 0.999 {
                    gaps.push((x, y, alpha(x, y)));
                }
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

#[test]
fn subdivision_nurbs_and_trims_render_the_same_for_any_threads_and_bucket_order() {
    for scene in ["tests/scenes/subdiv_grazing.rib", "tests/scenes/nurbs_grazing.rib", "tests/scenes/nurbs_trimmed.rib"] {
        let path = project_scene(scene);
        let base = render(&path, Overrides { bucket_size: Some(8), ..Default::default() }, 1, None);
        assert!(reyes_tests::coverage(&base.image) > 0.02, "{scene} renders something");
        let other = render(&path, Overrides { bucket_size: Some(8), ..Default::default() }, 3, Some(4242));
        assert!(reyes_tests::same_bits(&base.image, &other.image), "{scene}: threads and bucket order changed the pixels");
    }
}

#[test]
fn a_trim_curve_cuts_a_hole_and_culls_the_pieces_it_removes() {
    let r = render(&project_scene("tests/scenes/nurbs_trimmed.rib"), Overrides::default(), 2, None);
    let (w, h) = (r.image.width as usize, r.image.height as usize);
    let alpha = |x: usize, y: usize| r.image.rgba[y * w + x][3];
    // The square patch fills the middle of the frame; the nested loops keep a ring of it.
    assert!(alpha(w / 2, h / 2) == 0.0, "the inner loop's hole is empty");
    assert!(alpha(w / 2, h / 2 - h / 4) > 0.999, "the ring between the loops is kept");
    assert!(alpha(w / 2 - w / 4 - w / 16, h / 2 - h / 4 - h / 16) == 0.0, "outside the outer loop is trimmed");
    assert!(r.stats.prims_culled > 0, "pieces wholly trimmed away are culled");
}
