//! Property test: whatever numbers a RIB holds — huge, tiny, negative, overflowing to infinity —
//! rendering never produces a non-finite pixel (`reyes_tests::render` checks every pixel).

use proptest::prelude::*;
use reyes_core::scene::{self, LoadOptions};

fn number() -> impl Strategy<Value = String> {
    prop_oneof![
        (-10.0f64..10.0).prop_map(|v| format!("{v}")),
        (-1e30f64..1e30).prop_map(|v| format!("{v:e}")),
        prop_oneof![Just("1e39"), Just("-1e39"), Just("0"), Just("1e-45"), Just("3.4e38")].prop_map(str::to_string),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]
    #[test]
    fn random_rib_numbers_never_produce_a_non_finite_pixel(n in proptest::collection::vec(number(), 16)) {
        let rib = format!(
            "Format 24 16 1\nPixelSamples 2 2\nProjection \"perspective\" \"fov\" [{fov}]\nTranslate 0 0 {tz}\n\
             WorldBegin\nLightSource \"pointlight\" 1 \"from\" [{a} {b} {c}] \"intensity\" [{i}]\nSurface \"plastic\" \"roughness\" [{r}]\n\
             Sphere {rad} {zmin} {zmax} {theta}\nTranslate {a} {b} 0\n\
             Patch \"bilinear\" \"P\" [{a} {b} {c}  1 0 {d}  0 1 {e}  {f} {g} 1]\nWorldEnd\n",
            fov = n[0], tz = n[1], a = n[2], b = n[3], c = n[4], i = n[5], r = n[6], rad = n[7], zmin = n[8],
            zmax = n[9], theta = n[10], d = n[11], e = n[12], f = n[13], g = n[14],
        );
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("random.rib");
        std::fs::write(&path, rib).expect("write");
        // A scene may be refused outright (no frame), never crash or render NaN.
        if scene::load(&path, &LoadOptions::default()).is_ok() {
            let _ = reyes_tests::render(&path, Default::default(), 1, None);
        }
    }
}
