//! The point-cloud file's round trip and refusals, merging baked batches, and lookups.

use super::*;

fn cloud() -> PointCloud {
    let channels = vec![Channel { name: "Cl".into(), width: 3 }, Channel { name: "o".into(), width: 1 }];
    let mut data = Vec::new();
    for (i, x) in [0.0f32, 1.0, 2.0, 3.0, 4.0].iter().enumerate() {
        data.extend_from_slice(&[*x, 0.0, 0.0, 0.0, 0.0, 1.0, 0.5, i as f32, 2.0 * i as f32, 3.0, -(i as f32)]);
    }
    PointCloud { channels, data }
}

#[test]
fn the_file_round_trips_to_the_bit() {
    let c = cloud();
    let bytes = c.to_bytes();
    let back = PointCloud::from_bytes(&bytes, Path::new("t.ptc")).unwrap();
    assert_eq!(back, c);
    assert_eq!(back.len(), 5);
    assert_eq!(back.channel("o"), Some((10, 1)));
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("c.ptc");
    c.write(&path).unwrap();
    assert_eq!(PointCloud::read(&path).unwrap(), c);
    // Only the file itself is left (the partial was renamed).
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
}

#[test]
fn corrupt_files_are_refused_with_the_file_named() {
    let bytes = cloud().to_bytes();
    let path = Path::new("bad.ptc");
    let cases: Vec<(Vec<u8>, &str)> = vec![
        (Vec::new(), "too short"),
        (b"NOTAPTC!xxxxxxxx".to_vec(), "bad magic"),
        (bytes[..bytes.len() - 3].to_vec(), "bytes of data"),
        ([&bytes[..], &[0u8]].concat(), "bytes of data"),
        (bytes[..14].to_vec(), "truncated header"),
        (
            {
                let mut b = bytes.clone();
                b[8] = 9;
                b
            },
            "version 9",
        ),
        (
            {
                let mut b = bytes.clone();
                b[12..16].copy_from_slice(&u32::MAX.to_le_bytes());
                b
            },
            "channels",
        ),
        (
            {
                // The first channel's width (after its 2-byte name "Cl").
                let mut b = bytes.clone();
                b[22..26].copy_from_slice(&0u32.to_le_bytes());
                b
            },
            "floats wide",
        ),
        (
            {
                let mut b = bytes.clone();
                let at = b.len() - 5 * 11 * 4 - 8;
                b[at..at + 8].copy_from_slice(&u64::MAX.to_le_bytes());
                b
            },
            "bytes of data",
        ),
    ];
    for (b, want) in cases {
        let e = PointCloud::from_bytes(&b, path).unwrap_err().to_string();
        assert!(e.contains("bad.ptc") && e.contains(want), "{e} (wanted {want})");
    }
    let missing = PointCloud::read(Path::new("/nonexistent/x.ptc")).unwrap_err().to_string();
    assert!(missing.contains("/nonexistent/x.ptc"), "{missing}");
}

#[test]
fn merged_batches_are_sorted_deduplicated_and_the_same_in_any_order() {
    let a = Batch { channels: vec![Channel { name: "o".into(), width: 1 }], data: vec![1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.1, 0.25, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.1, 0.5] };
    let b = Batch {
        channels: vec![Channel { name: "Cl".into(), width: 3 }, Channel { name: "o".into(), width: 1 }],
        data: vec![2.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.1, 1.0, 2.0, 3.0, 0.75],
    };
    // The same point baked twice (a grid shaded twice).
    let a2 = Batch { channels: a.channels.clone(), data: a.data.clone() };
    let clouds = PointClouds::default();
    let again = PointClouds::default();
    for (c, batches) in [
        (&clouds, [a, b, a2]),
        (
            &again,
            [
                Batch {
                    channels: vec![Channel { name: "Cl".into(), width: 3 }, Channel { name: "o".into(), width: 1 }],
                    data: vec![2.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.1, 1.0, 2.0, 3.0, 0.75],
                },
                Batch { channels: vec![Channel { name: "o".into(), width: 1 }], data: vec![0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.1, 0.5, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.1, 0.25] },
                Batch { channels: vec![], data: vec![] },
            ],
        ),
    ] {
        for batch in batches {
            c.bake("f.ptc", batch.channels, batch.data);
        }
    }
    assert!(clouds.is_baking());
    let (name, merged, warnings) = clouds.take_baked().pop().unwrap();
    assert!(!clouds.is_baking());
    assert_eq!(name, "f.ptc");
    assert!(warnings.is_empty());
    assert_eq!(merged.channels.iter().map(|c| c.name.as_str()).collect::<Vec<_>>(), ["Cl", "o"]);
    assert_eq!(merged.len(), 3, "the repeated point is baked once");
    // Sorted by position; the points baked without Cl have it at 0.
    assert_eq!(merged.point(0), &[0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.1, 0.0, 0.0, 0.0, 0.5]);
    assert_eq!(merged.point(2), &[2.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.1, 1.0, 2.0, 3.0, 0.75]);
    assert_eq!(again.take_baked().pop().unwrap().1.to_bytes(), merged.to_bytes());
}

#[test]
fn a_channel_baked_at_two_widths_keeps_the_narrower_with_a_warning() {
    let c = PointClouds::default();
    c.bake("f.ptc", vec![Channel { name: "x".into(), width: 3 }], vec![0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 2.0, 3.0]);
    c.bake("f.ptc", vec![Channel { name: "x".into(), width: 1 }], vec![1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 1.0, 7.0]);
    let (_, merged, warnings) = c.take_baked().pop().unwrap();
    assert_eq!(merged.channels, vec![Channel { name: "x".into(), width: 1 }]);
    assert_eq!(merged.point(0)[7], 0.0);
    assert_eq!(merged.point(1)[7], 7.0);
    assert!(warnings[0].contains("\"x\"") && warnings[0].contains("f.ptc"), "{warnings:?}");
}

#[test]
fn lookups_give_the_baked_value_at_a_point_a_blend_between_and_zero_far_away() {
    let index = CloudIndex::new(cloud());
    let mut out = [0.0; 4];
    let layout = [(7, 3), (10, 1)];
    // At a baked point its own weight dominates (the next lies 2 radii away: e^-5.2).
    assert!(index.lookup(Vec3::new(2.0, 0.0, 0.0), Vec3::Z, &layout, &mut out));
    assert!((out[0] - 2.0).abs() < 0.02 && (out[3] + 2.0).abs() < 0.02, "{out:?}");
    // Exactly midway between two points: their mean.
    assert!(index.lookup(Vec3::new(2.5, 0.0, 0.0), Vec3::Z, &layout, &mut out));
    assert!((out[0] - 2.5).abs() < 1e-3, "{out:?}");
    // Facing away from every point: no weight, 0.
    assert!(!index.lookup(Vec3::new(2.0, 0.0, 0.0), -Vec3::Z, &layout, &mut out));
    assert_eq!(out, [0.0; 4]);
    // Far from every point (the exponential underflows): 0.
    assert!(!index.lookup(Vec3::new(2.0, 100.0, 0.0), Vec3::Z, &layout, &mut out));
    assert_eq!(out, [0.0; 4]);
    // Not a position: 0.
    assert!(!index.lookup(Vec3::NAN, Vec3::Z, &layout, &mut out));
    // An empty cloud gives 0.
    let empty = CloudIndex::new(PointCloud { channels: cloud().channels, data: Vec::new() });
    assert!(!empty.lookup(Vec3::ZERO, Vec3::Z, &layout, &mut out));
}

#[test]
fn points_with_non_finite_positions_are_left_out_of_lookups() {
    let mut c = cloud();
    c.data[0] = f32::NAN;
    let index = CloudIndex::new(c);
    let mut out = [0.0; 1];
    assert!(index.lookup(Vec3::new(0.0, 0.0, 0.0), Vec3::Z, &[(10, 1)], &mut out));
    assert!(out[0].is_finite());
}

/// A frame's bakes with repeats, two channel layouts, a channel at two widths and 2-D samples.
fn bake_a_frame(c: &PointClouds) {
    let cl = |w| vec![Channel { name: "Cl".into(), width: w }];
    let mut points = Vec::new();
    for k in 0..40 {
        points.extend_from_slice(&[k as f32, (k % 7) as f32, 0.5, 0.0, 0.0, 1.0, 0.1, 1.0, 0.5, k as f32 * 0.25]);
    }
    c.bake("a.ptc", cl(3), points.clone());
    // The same points again (a grid shaded twice) and some at another width.
    c.bake("a.ptc", cl(3), points[..50].to_vec());
    c.bake("a.ptc", cl(1), vec![9.0, 9.0, 9.0, 0.0, 1.0, 0.0, 0.2, 4.0]);
    c.bake("b.ptc", vec![], vec![1.0, 2.0, 3.0, 0.0, 0.0, 1.0, 0.3]);
    c.bake_2d("c.bake", 1, vec![0.5, 0.25, 1.0, 0.0, 0.0, 2.0, 0.5, 0.25, 1.0]);
}

/// Each merged file's bytes (clouds as `to_bytes`, 2-D bakes as their text) and the warnings.
fn merged_bytes(c: &PointClouds) -> (Vec<(String, Vec<u8>)>, usize) {
    let mut out = Vec::new();
    let mut warnings = 0;
    for (name, cloud, w) in c.take_baked() {
        out.push((name, cloud.to_bytes()));
        warnings += w.len();
    }
    for (name, bake, w) in c.take_baked_2d() {
        out.push((name, bake.to_text().into_bytes()));
        warnings += w.len();
    }
    (out, warnings)
}

#[test]
fn batches_taken_cut_into_pieces_and_added_elsewhere_in_any_order_merge_to_the_same_bytes() {
    let here = PointClouds::default();
    bake_a_frame(&here);
    let expected = merged_bytes(&here);
    assert_eq!(expected.0.len(), 3);
    assert_eq!(expected.1, 1, "the channel at two widths warns once");

    let worker = PointClouds::default();
    bake_a_frame(&worker);
    let baked = worker.take_batches();
    assert!(!worker.is_baking(), "taking the batches empties the sink");
    assert_eq!(baked.files().into_iter().collect::<Vec<_>>(), ["a.ptc", "b.ptc", "c.bake"]);
    let floats = baked.floats();
    // Pieces of at most 33 floats: the 400-float batch is cut between its points.
    let mut pieces = baked.split(33);
    assert!(pieces.len() > 10, "{} pieces", pieces.len());
    assert!(pieces.iter().all(|p| p.floats() <= 33 && !p.is_empty()));
    assert_eq!(pieces.iter().map(Baked::floats).sum::<usize>(), floats);
    pieces.reverse();
    let master = PointClouds::default();
    for p in pieces {
        let bytes = postcard::to_allocvec(&p).unwrap();
        master.add_batches(postcard::from_bytes(&bytes).unwrap()).unwrap();
    }
    assert_eq!(master.baked_files(), ["a.ptc", "b.ptc", "c.bake"]);
    assert_eq!(merged_bytes(&master), expected);
}

#[test]
fn batches_from_elsewhere_with_ragged_points_or_bad_widths_are_refused_whole() {
    let ragged = Baked { clouds: vec![BakedCloud { file: "a.ptc".into(), channels: vec![], data: vec![0.0; 8] }], flat: vec![] };
    let wide = Baked { clouds: vec![BakedCloud { file: "a.ptc".into(), channels: vec![Channel { name: "x".into(), width: MAX_WIDTH + 1 }], data: vec![] }], flat: vec![] };
    let flat = Baked { clouds: vec![], flat: vec![BakedFlat { file: "c.bake".into(), width: 0, data: vec![0.0; 2] }] };
    let unnamed = Baked { clouds: vec![BakedCloud { file: String::new(), channels: vec![], data: vec![0.0; 7] }], flat: vec![] };
    let c = PointClouds::default();
    for (bad, says) in [(ragged, "8 floats"), (wide, "17 floats wide"), (flat, "c.bake"), (unnamed, "no file")] {
        let e = c.add_batches(bad).unwrap_err();
        assert!(e.to_string().contains(says), "{e}");
    }
    assert!(!c.is_baking());
}

/// The merge's order is its file's bytes: rows sorted by their floats' bits, lexicographically,
/// whatever shortcut the sort takes (ties in the first two floats, negative zero, NaN, repeats).
#[test]
fn rows_are_sorted_by_their_floats_bits_lexicographically_with_exact_repeats_dropped() {
    let reference = |rows: &[f32], stride: usize| {
        let mut v: Vec<Vec<u32>> = rows.chunks_exact(stride).map(|r| r.iter().map(|x| x.to_bits()).collect()).collect();
        v.sort();
        v.dedup();
        v.into_iter().flatten().map(f32::from_bits).collect::<Vec<f32>>()
    };
    let values = [0.0, -0.0, 1.0, -1.0, 0.5, f32::NAN, f32::INFINITY, 1e-38, 3.0];
    let mut seed = 12345u32;
    let mut next = || {
        seed ^= seed << 13;
        seed ^= seed >> 17;
        seed ^= seed << 5;
        values[seed as usize % values.len()]
    };
    for stride in [1, 2, 3, 7, 10] {
        let mut rows: Vec<f32> = (0..stride * 400).map(|_| next()).collect();
        rows.extend_from_within(..stride * 100); // exact repeats, whatever the values
        let got: Vec<u32> = sorted_unique(&rows, stride).iter().map(|x| x.to_bits()).collect();
        let want: Vec<u32> = reference(&rows, stride).iter().map(|x| x.to_bits()).collect();
        assert_eq!(got, want, "stride {stride}");
        assert!(got.len() <= stride * 400, "repeats were dropped (stride {stride})");
    }
}
