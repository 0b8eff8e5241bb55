//! Determinism: the same scene gives bit-identical pixels whatever the number of threads and
//! whatever order the ready buckets are processed in.
#![allow(clippy::unwrap_used)] // tests: a failed unwrap is a failed test

use reyes_core::scene::Overrides;
use reyes_tests::{project_scene, render, same_bits};

#[test]
fn output_is_identical_for_any_thread_count_and_shuffled_bucket_order() {
    let scene = project_scene("tests/scenes/teapot_small.rib");
    let base = render(&scene, Overrides::default(), 1, None);
    assert!(base.setup.effects.transparency && base.setup.effects.matte, "the scene exercises opacity and matte");
    assert!(reyes_tests::coverage(&base.image) > 0.3, "the scene renders something");
    for (threads, shuffle) in [(2, None), (3, None), (1, Some(7)), (2, Some(12345)), (4, Some(99))] {
        let other = render(&scene, Overrides::default(), threads, shuffle);
        assert!(same_bits(&base.image, &other.image), "threads {threads}, shuffle {shuffle:?} changed the pixels");
        assert_eq!(base.stats.micropolygons, other.stats.micropolygons, "dicing must not depend on bucket order");
    }
}

/// Blobbies are split into lattice regions polygonized in whichever bucket they reach first:
/// the pixels and the micropolygons must not depend on threads, bucket order or bucket size.
#[test]
fn blobby_regions_render_identically_for_any_thread_count_bucket_order_and_size() {
    let scene = project_scene("tests/scenes/blobby_small.rib");
    let base = render(&scene, Overrides::default(), 1, None);
    assert!(reyes_tests::coverage(&base.image) > 0.2, "the scene renders something");
    for (threads, shuffle) in [(2, None), (3, Some(7)), (2, Some(12345))] {
        let other = render(&scene, Overrides::default(), threads, shuffle);
        assert!(same_bits(&base.image, &other.image), "threads {threads}, shuffle {shuffle:?} changed the pixels");
        assert_eq!(base.stats.micropolygons, other.stats.micropolygons, "dicing must not depend on bucket order");
    }
    // What occlusion culling skips depends on the buckets; without it every piece is diced.
    let off = |bucket_size| Overrides { bucket_size: Some(bucket_size), occlusion_culling: Some(false), ..Default::default() };
    let (a, b) = (render(&scene, off(8), 2, Some(3)), render(&scene, off(32), 2, None));
    assert_eq!(a.stats.micropolygons, b.stats.micropolygons, "dicing must not depend on the bucket size");
}

#[test]
fn small_buckets_forward_more_but_dice_the_same() {
    let scene = project_scene("tests/scenes/teapot_small.rib");
    let a = render(&scene, Overrides { bucket_size: Some(8), ..Default::default() }, 2, None);
    let b = render(&scene, Overrides { bucket_size: Some(32), ..Default::default() }, 2, None);
    assert_eq!(a.stats.micropolygons, b.stats.micropolygons, "dice rates depend only on primitive and camera");
    assert!(a.stats.grids_forwarded > b.stats.grids_forwarded);
}

#[test]
fn an_all_opaque_scene_uses_no_optional_effects() {
    let r = render(&project_scene("tests/scenes/opaque_small.rib"), Overrides::default(), 2, None);
    assert!(r.setup.effects.names().is_empty(), "effects in use: {:?}", r.setup.effects.names());
    assert!(!r.setup.hider.transparency);
}

/// A sink that drops what a bucket forwards.
struct DropSink;
impl reyes_core::render::BucketSink for DropSink {
    fn forward(&mut self, _: reyes_core::render::BucketId, _: reyes_core::render::WorkItem) {}
}

/// The small teapot scene's last frame with its primitives filed into `bucket_size` buckets.
fn filed_teapot(bucket_size: u32) -> (reyes_core::render::FrameSetup, std::collections::BTreeMap<reyes_core::render::BucketId, Vec<reyes_core::render::WorkItem>>) {
    filed_scene("tests/scenes/teapot_small.rib", bucket_size)
}

/// A project scene's last frame with its primitives filed into `bucket_size` buckets.
fn filed_scene(rel: &str, bucket_size: u32) -> (reyes_core::render::FrameSetup, std::collections::BTreeMap<reyes_core::render::BucketId, Vec<reyes_core::render::WorkItem>>) {
    let path = project_scene(rel);
    let overrides = Overrides { bucket_size: Some(bucket_size), ..Default::default() };
    let scene = reyes_core::scene::load(&path, &reyes_core::scene::LoadOptions { overrides, root: None }).unwrap();
    let frame = scene.frames.into_iter().next_back().unwrap();
    let mut filed: std::collections::BTreeMap<_, Vec<_>> = Default::default();
    reyes_core::render::file_prims(&frame.setup, frame.prims, |b, item| filed.entry(b).or_default().push(item));
    (frame.setup, filed)
}

/// A bucket's pixels as bits, for exact comparison.
fn bits(p: &reyes_core::hider::BucketPixels) -> Vec<u32> {
    p.rgba.iter().flatten().chain(p.z.iter()).chain(p.aov.iter()).map(|v| v.to_bits()).collect()
}

/// Early start renders a bucket's work in parts (what is known, then the late junk): the pixels
/// must be those of one pass over all of it, whatever the split.
#[test]
fn a_bucket_rendered_in_parts_equals_one_pass() {
    use reyes_core::render::{BucketId, BucketRenderer, RenderStats};
    let (setup, filed) = filed_teapot(4096);
    let bucket = BucketId::new(0, 0);
    let work = filed.get(&bucket).cloned().unwrap_or_default();
    assert!(work.len() > 8, "the scene has enough primitives to split");
    let whole = BucketRenderer::new().render_bucket(&setup, bucket, work.clone(), &mut DropSink, &mut RenderStats::default()).clone();
    for split in [1, work.len() / 3, work.len() - 1] {
        let mut r = BucketRenderer::new();
        let mut stats = RenderStats::default();
        r.begin_bucket(&setup, bucket);
        // The late part first in the list, to make the order differ as well.
        let (early, late) = work.split_at(split);
        r.add_work(&setup, late.to_vec(), &mut DropSink, &mut stats);
        // Parked in between, as a worker's early start does: positions and scratch are rebuilt.
        let scratch = r.park();
        if split % 2 == 0 {
            r.resume(scratch);
        }
        r.add_work(&setup, early.to_vec(), &mut DropSink, &mut stats);
        let parts = r.finish_bucket(&setup, &mut stats).clone();
        assert_eq!(bits(&parts), bits(&whole), "split at {split} changed the pixels");
    }
}

/// Early forwarding: with sampling deferred, a bucket has sent all of its junk when `add_work`
/// returns (nothing more comes from `finish_deferred`), the junk is the same set, and so are the
/// pixels.
#[test]
fn deferred_sampling_sends_all_junk_first_and_keeps_the_pixels() {
    // Transparent (visible-point lists) and opaque (occlusion culling).
    for rel in ["tests/scenes/teapot_small.rib", "tests/scenes/teapot_body_view.rib"] {
        deferred_sampling_keeps_junk_and_pixels(rel);
    }
}

fn deferred_sampling_keeps_junk_and_pixels(rel: &str) {
    use reyes_core::render::{BucketId, BucketRenderer, BucketSink, RenderStats, WorkItem};
    #[derive(Default)]
    struct Record(Vec<(BucketId, bool, String)>);
    impl BucketSink for Record {
        fn forward(&mut self, dest: BucketId, item: WorkItem) {
            let (grid, key) = match &item {
                WorkItem::Prim(p) => (false, format!("{:?}", p.key)),
                WorkItem::Grid(g) => (true, format!("{:?}", g.key)),
            };
            self.0.push((dest, grid, key));
        }
    }
    let (setup, filed) = filed_scene(rel, 32);
    // The bucket with the most filed work (it splits, and spills right and down).
    let (&bucket, work) = filed.iter().max_by_key(|(_, w)| w.len()).unwrap();
    let mut plain_junk = Record::default();
    let plain = bits(BucketRenderer::new().render_bucket(&setup, bucket, work.clone(), &mut plain_junk, &mut RenderStats::default()));
    let mut r = BucketRenderer::new();
    let (mut junk, mut after, mut stats) = (Record::default(), Record::default(), RenderStats::default());
    r.begin_bucket(&setup, bucket);
    r.defer_sampling();
    r.add_work(&setup, work.clone(), &mut junk, &mut stats);
    r.finish_deferred(&setup, &mut after, &mut stats);
    let deferred = bits(r.finish_bucket(&setup, &mut stats));
    assert!(!plain_junk.0.is_empty() && plain_junk.0.iter().any(|j| j.1) && plain_junk.0.iter().any(|j| !j.1), "{rel}: the bucket forwards grids and primitives");
    assert!(after.0.is_empty(), "{rel}: junk after the commit: {:?}", after.0);
    let sorted = |mut v: Vec<(BucketId, bool, String)>| {
        v.sort();
        v
    };
    assert_eq!(sorted(junk.0), sorted(plain_junk.0), "{rel}: the same junk");
    assert_eq!(deferred, plain, "{rel}: the same pixels");
    assert!(stats.peak_deferred_bytes > 0, "{rel}: grids were held back");

    // A worker's sampling after FORWARDED yields its slot and is parked, then goes on: the same
    // pixels, whatever the number of stops.
    for every in [1usize, 2, 5] {
        let mut r = BucketRenderer::new();
        let (mut junk, mut stats) = (Record::default(), RenderStats::default());
        r.begin_bucket(&setup, bucket);
        r.defer_sampling();
        r.add_work(&setup, work.clone(), &mut junk, &mut stats);
        let calls = std::cell::Cell::new(0usize);
        let mut stops = 0;
        while !r.finish_deferred_until(&setup, &mut junk, &mut stats, &|| {
            calls.set(calls.get() + 1);
            calls.get().is_multiple_of(every + 1)
        }) {
            stops += 1;
            let scratch = r.park();
            r.resume(scratch);
        }
        assert!(stops > 0, "{rel}, every {every}: it stopped");
        assert_eq!(bits(r.finish_bucket(&setup, &mut stats)), plain, "{rel}: stopping every {every} changed the pixels");
    }
}

/// A worker whose lease was taken away mid-sampling (the bucket moved to another worker) reuses
/// its renderer: the grids that bucket held back must not reach the next one.
#[test]
fn a_renderer_abandoned_mid_sampling_renders_its_next_bucket_as_a_fresh_one() {
    use reyes_core::render::{BucketRenderer, RenderStats};
    let (setup, filed) = filed_teapot(32);
    let mut by_size: Vec<_> = filed.into_iter().collect();
    by_size.sort_by_key(|(_, w)| std::cmp::Reverse(w.len()));
    let ((lost, lost_work), (next, next_work)) = (&by_size[0], &by_size[1]);
    let fresh = bits(BucketRenderer::new().render_bucket(&setup, *next, next_work.clone(), &mut DropSink, &mut RenderStats::default()));
    let mut r = BucketRenderer::new();
    let mut stats = RenderStats::default();
    r.begin_bucket(&setup, *lost);
    r.defer_sampling();
    r.add_work(&setup, lost_work.clone(), &mut DropSink, &mut stats);
    assert!(!r.finish_deferred_until(&setup, &mut DropSink, &mut stats, &|| true), "it stops with grids held back");
    r.abandon_bucket();
    assert_eq!(bits(r.render_bucket(&setup, *next, next_work.clone(), &mut DropSink, &mut RenderStats::default())), fresh);
}

/// Occlusion culling skips grids (and primitives) hidden behind nearer opaque surfaces. It must
/// change no bit of any image, in any bucket order, and it must actually skip something where
/// surfaces hide others (the teapot's far side behind its near side).
#[test]
fn occlusion_culling_skips_hidden_surfaces_and_changes_no_pixel() {
    let off = Overrides { occlusion_culling: Some(false), ..Default::default() };
    for (rel, hides) in [
        ("tests/scenes/teapot_body_view.rib", true),
        ("tests/scenes/teapot_grazing.rib", true),
        ("examples/quadrics.rib", false),
        ("tests/scenes/level_of_detail.rib", false),
        ("tests/scenes/clipping_plane.rib", false),
        ("tests/scenes/blobby_small.rib", false),
        ("tests/scenes/hard/eye_plane_crossing.rib", false),
        ("tests/scenes/hard/ground_plane_under_camera.rib", false),
    ] {
        let scene = project_scene(rel);
        let plain = render(&scene, off.clone(), 1, None);
        assert_eq!((plain.stats.grids_occluded, plain.stats.prims_occluded), (0, 0), "{rel}: culling was off");
        for (threads, shuffle) in [(1, None), (2, Some(5))] {
            let culled = render(&scene, Overrides::default(), threads, shuffle);
            assert!(same_bits(&plain.image, &culled.image), "{rel}: occlusion culling changed the pixels (threads {threads}, shuffle {shuffle:?})");
            if hides {
                assert!(culled.stats.grids_occluded > 0, "{rel}: nothing was culled");
                assert!(culled.stats.samples < plain.stats.samples, "{rel}: culling saved no sample tests");
            }
        }
    }
}

#[test]
fn random_in_light_and_atmosphere_shaders_is_the_same_for_any_thread_count_and_bucket_order() {
    // A light and an atmosphere drawing random() behind a built-in surface: their streams
    // were never seeded per grid, so they went on from whatever grid the thread shaded before.
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(
        dir.path().join("flicker.sl"),
        "light flicker(float intensity = 1) { solar(vector \"shader\" (0, 0, 1), 0) { Cl = intensity * color(random(), random(), random()); } }\n",
    )
    .unwrap();
    std::fs::write(dir.path().join("speckle.sl"), "volume speckle() { Ci *= 0.5 + 0.5 * random(); }\n").unwrap();
    let mut rib = String::from(
        "Format 96 64 1\nPixelSamples 2 2\nOption \"limits\" \"bucketsize\" [8 8]\nProjection \"perspective\" \"fov\" 45\nWorldBegin\nLightSource \"flicker\" 1\nAtmosphere \"speckle\"\nSurface \"matte\"\n",
    );
    for k in 0..6 {
        rib.push_str(&format!("AttributeBegin\nTranslate {} {} 6\nSphere 0.8 -0.8 0.8 360\nAttributeEnd\n", (k % 3) as f32 * 1.8 - 1.8, (k / 3) as f32 * 1.6 - 0.8));
    }
    rib.push_str("WorldEnd\n");
    let scene = dir.path().join("flicker.rib");
    std::fs::write(&scene, rib).unwrap();
    let base = render(&scene, Overrides::default(), 1, None);
    assert!(reyes_tests::coverage(&base.image) > 0.2, "the scene renders something");
    assert!(base.diagnostics.iter().all(|d| d.code != "shader-compile"), "{:?}", base.diagnostics);
    for (threads, shuffle) in [(2, None), (3, Some(5)), (1, Some(77))] {
        let other = render(&scene, Overrides::default(), threads, shuffle);
        assert!(same_bits(&base.image, &other.image), "threads {threads}, shuffle {shuffle:?} changed the pixels");
    }
}

/// Records what a bucket forwards, for the later buckets' inboxes.
#[derive(Default)]
struct Collect(Vec<(reyes_core::render::BucketId, reyes_core::render::WorkItem)>);
impl reyes_core::render::BucketSink for Collect {
    fn forward(&mut self, dest: reyes_core::render::BucketId, item: reyes_core::render::WorkItem) {
        self.0.push((dest, item));
    }
}

/// A farm may share a frame's last buckets among idle workers (`reyes_sched::Part`): each part
/// renders the bucket's whole work but samples and filters one band of rows. Every band must
/// be the whole bucket's rows bit for bit, whatever the filter (separable, radial, box), with
/// transparency and matte, motion blur and depth of field; part 0 must send exactly the whole
/// bucket's junk, and the others none. The other parts are given only the work items that reach
/// their rows (`reach_rows`, as a master sends a band), and those must be fewer.
#[test]
fn every_band_of_a_shared_bucket_is_the_whole_buckets_rows_bit_for_bit() {
    use reyes_core::render::Part;
    use reyes_core::render::{BucketId, BucketRenderer, RenderStats, WorkItem};
    for (rel, bucket_size, filter, aovs) in [
        ("tests/scenes/teapot_small.rib", 32, None, false),
        ("tests/scenes/teapot_small.rib", 64, None, false),
        ("tests/scenes/teapot_small.rib", 16, Some("\"catmull-rom\" 3 3"), false),
        ("tests/scenes/teapot_small.rib", 32, Some("\"box\" 1 1"), false),
        ("tests/scenes/farm/spheres_blur.rib", 32, None, false),
        ("tests/scenes/hard/dof_fstop_1e-3.rib", 16, None, false),
        ("tests/scenes/teapot_body_view.rib", 32, None, false),
        // Output variables are cut into bands with the colour.
        ("tests/scenes/teapot_small.rib", 32, None, true),
    ] {
        let scene_text = std::fs::read_to_string(project_scene(rel)).unwrap();
        let text = match filter {
            Some(f) => format!("PixelFilter {f}\n{scene_text}").replacen("PixelFilter \"gaussian\" 2 2", "", 1),
            None => scene_text,
        };
        let text = if aovs { text.replacen("WorldBegin", "Display \"+n.tif\" \"file\" \"N\"\nDisplay \"+s.tif\" \"file\" \"float s\"\nWorldBegin", 1) } else { text };
        let dir = tempfile::tempdir().unwrap();
        let src = project_scene(rel);
        for entry in std::fs::read_dir(src.parent().unwrap()).unwrap().flatten() {
            if entry.path().is_file() {
                std::fs::copy(entry.path(), dir.path().join(entry.file_name())).unwrap();
            }
        }
        let path = dir.path().join("scene.rib");
        std::fs::write(&path, text).unwrap();
        let overrides = Overrides { bucket_size: Some(bucket_size), ..Default::default() };
        let scene = reyes_core::scene::load(&path, &reyes_core::scene::LoadOptions { overrides, root: None }).unwrap();
        let frame = scene.frames.into_iter().next_back().unwrap();
        let setup = frame.setup;
        let mut inbox: std::collections::BTreeMap<BucketId, Vec<WorkItem>> = Default::default();
        reyes_core::render::file_prims(&setup, frame.prims, |b, item| inbox.entry(b).or_default().push(item));
        let (nx, ny) = setup.bucket_counts();
        let (mut whole, mut part) = (BucketRenderer::new(), BucketRenderer::new());
        let mut bands = 0;
        // Sample tests of the whole buckets and of all their quarters: a band samples its rows.
        let (mut whole_samples, mut quarter_samples) = (0u64, 0u64);
        // Work items a band other than part 0 could be given, and those reaching its rows.
        let (mut offered, mut given) = (0usize, 0usize);
        for j in 0..ny {
            for i in 0..nx {
                let b = BucketId::new(i, j);
                let work = inbox.remove(&b).unwrap_or_default();
                let mut junk = Collect::default();
                let mut whole_stats = RenderStats::default();
                let px = whole.render_bucket(&setup, b, work.clone(), &mut junk, &mut whole_stats).clone();
                whole_samples += whole_stats.samples;
                let stride = setup.aovs.stride as usize;
                assert_eq!(stride > 0, aovs, "{rel}: the frame carries output variables");
                let rows = |p: &reyes_core::hider::BucketPixels, a: u32, e: u32| {
                    let (a, e) = ((a * p.width) as usize, (e * p.width) as usize);
                    p.rgba[a..e].iter().flatten().chain(p.z[a..e].iter()).chain(p.aov[a * stride..e * stride].iter()).map(|v| v.to_bits()).collect::<Vec<u32>>()
                };
                for of in [2u8, 3, 4] {
                    let mut encoded = Vec::new();
                    for index in 0..of {
                        let p = Part { index, of };
                        let mut sent = Collect::default();
                        part.begin_part(&setup, b, p);
                        let mut part_stats = RenderStats::default();
                        let band_work: Vec<WorkItem> = if p.sends_junk() {
                            work.clone()
                        } else {
                            let rows = setup.part_rows(b, p);
                            work.iter().filter(|it| reyes_core::render::reaches_band(reyes_core::render::reach_rows(&setup, it), rows)).cloned().collect()
                        };
                        if !p.sends_junk() {
                            (offered, given) = (offered + work.len(), given + band_work.len());
                        }
                        part.add_work(&setup, band_work, &mut sent, &mut part_stats);
                        let band = part.finish_bucket(&setup, &mut part_stats).clone();
                        if of == 4 {
                            quarter_samples += part_stats.samples;
                        }
                        encoded.push(reyes_core::render::frame::encode_bucket_band(&setup, &band));
                        let (a, e) = p.rows(px.height);
                        assert_eq!((band.x0, band.y0, band.width, band.height), (px.x0, px.y0 + a, px.width, e - a), "{rel}: {b} part {index}/{of}");
                        assert!(
                            rows(&px, a, e) == bits(&band),
                            "{rel} (bucket {bucket_size}, filter {filter:?}, output variables {aovs}): {b} part {index}/{of} differs from the whole bucket's rows"
                        );
                        if index == 0 {
                            assert_eq!(sent.0, junk.0, "{rel}: {b} part 0 of {of} sends the whole bucket's junk");
                        } else {
                            assert!(sent.0.is_empty(), "{rel}: {b} part {index}/{of} sent junk");
                        }
                        bands += 1;
                    }
                    // What the master writes: the bands joined (a tiled display's tile compressed
                    // then) equal the whole bucket encoded by its worker.
                    encoded.reverse();
                    let joined = reyes_core::output::join_bands(&encoded, &setup.displays).unwrap();
                    assert!(joined == reyes_core::render::frame::encode_bucket(&setup, &px), "{rel}: {b} in {of} bands encodes differently");
                }
                for (dest, item) in junk.0 {
                    inbox.entry(dest).or_default().push(item);
                }
            }
        }
        assert!(bands > 0);
        assert!(given < offered, "{rel}: bands were given {given} of {offered} work items");
        eprintln!("{rel} (bucket {bucket_size}): bands other than part 0 were given {given} of {offered} work items");
        if bucket_size == 64 {
            assert!(setup.displays.iter().any(|d| d.tile > 0), "{rel}: the tiled case stores tiles");
        }
        // Without the restriction each band would test all of them (4×); small buckets here, so
        // the bands' margins weigh.
        assert!(quarter_samples < whole_samples * 5 / 2, "{rel}: four bands took {quarter_samples} sample tests, the whole buckets {whole_samples}");
    }
}

/// Quiet buckets (buckets no primitive reaches start at once and hold up nobody) and filing big
/// primitives as pieces change the order buckets run in, never their work: no bit of any image
/// may change, whatever the threads and bucket order, and nothing may be dropped as straying
/// outside its primitive's bound. Scenes with a sky above the ground (the seed set-up's
/// teapot), eye-plane and huge primitives, motion blur, depth of field, displacement, curves,
/// points, delayed archives, blobby regions.
#[test]
fn quiet_buckets_and_filing_big_primitives_as_pieces_change_no_pixel() {
    let plain_rule = Overrides { quiet_buckets: Some(false), ..Default::default() };
    let mut scenes: Vec<(std::path::PathBuf, bool)> = [
        ("tests/scenes/teapot_body_view.rib", false),
        ("examples/teapot.rib", true),
        ("examples/quadrics.rib", true),
        ("tests/scenes/delayed_archive.rib", false),
        ("tests/scenes/hard/eye_plane_crossing.rib", false),
        ("tests/scenes/hard/ground_plane_under_camera.rib", false),
        ("tests/scenes/hard/huge_primitive.rib", false),
        ("tests/scenes/hard/motion_1000_pixels.rib", false),
        ("tests/scenes/hard/dof_fstop_1e-3.rib", false),
        ("tests/scenes/blobby_small.rib", false),
    ]
    .into_iter()
    .map(|(rel, quiet)| (project_scene(rel), quiet))
    .collect();
    if let Some(shared) = reyes_tests::shared_scenes("quiet_buckets_and_filing_big_primitives_as_pieces_change_no_pixel") {
        let regression = shared.join("aqsis-regression/RIBs");
        for rel in
            ["Subdivision/sds_displacement.rib", "Curves/bezier.rib", "Points/points1.rib", "DepthOfField/dofmb.rib", "MotionBlur/mblur2a.rib", "Procedurals/delayedproc.rib"]
        {
            scenes.push((regression.join(rel), false));
        }
    }
    for (scene, has_quiet) in scenes {
        let name = scene.display().to_string();
        let plain = render(&scene, plain_rule.clone(), 1, None);
        assert_eq!(plain.sched.quiet, 0, "{name}: the plain rule has no quiet bucket");
        for (threads, shuffle) in [(1, None), (2, Some(3))] {
            let quiet = render(&scene, Overrides::default(), threads, shuffle);
            assert!(same_bits(&plain.image, &quiet.image), "{name}: quiet buckets changed the pixels (threads {threads}, shuffle {shuffle:?})");
            assert_eq!(quiet.sched.junk_outside_reach, 0, "{name}: junk strayed outside its primitive's bound");
            if has_quiet {
                assert!(quiet.sched.quiet > 0, "{name}: no bucket was quiet");
            }
        }
    }
}

/// The same over every scene of the Aqsis suites (slow: run with `--ignored`; docs/farm.md
/// records the last run). Scenes that fail to render are skipped.
#[test]
#[ignore]
fn quiet_buckets_change_no_pixel_of_any_suite_scene() {
    let Some(shared) = reyes_tests::shared_scenes("quiet_buckets_change_no_pixel_of_any_suite_scene") else { return };
    let mut ribs = Vec::new();
    let mut dirs = vec![shared.join("aqsis-regression/RIBs"), shared.join("aqsis-examples")];
    while let Some(d) = dirs.pop() {
        for e in std::fs::read_dir(&d).unwrap().flatten() {
            let p = e.path();
            if p.is_dir() {
                dirs.push(p);
            } else if p.extension().is_some_and(|x| x == "rib") {
                ribs.push(p);
            }
        }
    }
    ribs.sort();
    let (mut same, mut with_quiet, mut skipped) = (0, 0, 0);
    for scene in ribs {
        let name = scene.display().to_string();
        let plain = std::panic::catch_unwind(|| render(&scene, Overrides { quiet_buckets: Some(false), ..Default::default() }, 2, None));
        let Ok(plain) = plain else {
            skipped += 1;
            continue;
        };
        let quiet = render(&scene, Overrides::default(), 2, Some(11));
        assert!(same_bits(&plain.image, &quiet.image), "{name}: quiet buckets changed the pixels");
        assert_eq!(quiet.sched.junk_outside_reach, 0, "{name}: junk strayed outside its primitive's bound");
        same += 1;
        with_quiet += usize::from(quiet.sched.quiet > 0);
    }
    eprintln!("{same} scenes identical ({with_quiet} with quiet buckets), {skipped} skipped");
}
