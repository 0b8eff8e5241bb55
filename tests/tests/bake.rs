//! 2-D bakes from a scene: `tests/scenes/bake/bake.rib` bakes a surface's colour by (s, t) with
//! RSL `bake()`, the texture made of it (`reyes maketexture --bake N`'s conversion) colours
//! `lookup.rib`'s same view.

use reyes_core::texture::Wrap;
use reyes_core::texture::make::{MipFilter, make_baked_texture};
use reyes_tests::{render_baking, same_bits};

#[test]
fn a_bake_is_the_same_file_whatever_the_threads_and_its_texture_gives_the_baked_colours() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (baked, written) = render_baking("tests/scenes/bake/bake.rib", dir.path(), 2, None);
    assert_eq!(written, vec![dir.path().join("stripes.bake")]);
    let text = std::fs::read_to_string(&written[0]).expect("the bake");
    assert!(text.starts_with("Aqsis bake file\n3\n"), "{}", &text[..40.min(text.len())]);
    assert!(text.lines().count() > 1000);
    for (threads, shuffle) in [(1, None), (2, Some(9))] {
        let other = tempfile::tempdir().expect("tempdir");
        let (image, again) = render_baking("tests/scenes/bake/bake.rib", other.path(), threads, shuffle);
        assert!(std::fs::read_to_string(&again[0]).expect("the bake") == text, "threads {threads}, shuffle {shuffle:?}: another file");
        assert!(same_bits(&baked, &image));
    }
    make_baked_texture(&written[0], 128, &dir.path().join("stripes.tex"), Wrap::Periodic, Wrap::Periodic, &MipFilter::default()).expect("the texture");
    let (looked_up, none) = render_baking("tests/scenes/bake/lookup.rib", dir.path(), 2, None);
    assert!(none.is_empty());
    let n = baked.rgba.len() as f64;
    let rmse = (baked.rgba.iter().zip(&looked_up.rgba).map(|(a, b)| (0..3).map(|k| f64::from(a[k] - b[k]).powi(2)).sum::<f64>()).sum::<f64>() / (3.0 * n)).sqrt();
    // The texture's disk filter (4 texels of 128) softens the stripes a little.
    assert!(rmse < 0.04, "RMSE {rmse}");
}

#[test]
fn a_bad_bake_file_is_refused_naming_it() {
    let dir = tempfile::tempdir().expect("tempdir");
    let input = dir.path().join("bad.bake");
    std::fs::write(&input, "Aqsis bake file\n3\n0 0 1 1\n").expect("write");
    let e = make_baked_texture(&input, 16, &dir.path().join("out.tex"), Wrap::Periodic, Wrap::Periodic, &MipFilter::default()).expect_err("refused").to_string();
    assert!(e.contains("bad.bake") && e.contains("line 3"), "{e}");
    assert!(!dir.path().join("out.tex").exists());
}
