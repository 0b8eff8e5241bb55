//! Temporary: render scenes to /tmp for a look.
#[test]
#[ignore]
fn debug_png() {
    let p = std::env::var("DBG_SCENE").unwrap_or_else(|_| "examples/teapot.rib".into());
    let path = if p.starts_with('/') { std::path::PathBuf::from(&p) } else { reyes_tests::project_scene(&p) };
    let r = reyes_tests::render(&path, Default::default(), 2, None);
    for d in &r.diagnostics { eprintln!("{d}"); }
    reyes_tests::save_png(&r.image, std::path::Path::new("/tmp/dbg.png"));
}
