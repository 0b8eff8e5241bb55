//! `bake3d` and `texture3d` from source: what a bake adds, what a lookup gives its output
//! arguments, and the warnings (not panics) of bad input.

use super::super::exec::{Env, Lookups, Machine, Topology};
use super::super::ir::{Global, Program};
use super::super::tests::program;
use crate::pointcloud::{Channel, CloudIndex, PointCloud, PointClouds};
use glam::Vec3;
use std::sync::Arc;

/// Bakes into `clouds`; reads the clouds in `files` by name.
struct TestLookups {
    clouds: PointClouds,
    files: Vec<(String, Result<Arc<CloudIndex>, String>)>,
}

impl Lookups for TestLookups {
    fn shadow(&self, _: &str, _: Vec3, _: [Vec3; 2], _: &crate::shadow::ShadowOptions) -> Option<f32> {
        None
    }
    fn texture(&self, _: &str, _: &crate::texture::LookupOptions, _: &[crate::texture::Footprint], _: usize, _: &mut [f32]) -> Result<(), String> {
        Err("none".into())
    }
    fn environment(&self, _: &str, _: &crate::texture::LookupOptions, _: &[[Vec3; 3]], _: usize, _: &mut [f32]) -> Result<(), String> {
        Err("none".into())
    }
    fn texture_info(&self, _: &str) -> Option<crate::texture::TextureInfo> {
        None
    }
    fn bake3d(&self, file: &str, channels: Vec<Channel>, data: Vec<f32>) -> Result<(), String> {
        self.clouds.bake(file, channels, data);
        Ok(())
    }
    fn point_cloud(&self, name: &str) -> Result<Arc<CloudIndex>, String> {
        self.files.iter().find(|(n, _)| n == name).map_or_else(|| Err(format!("point cloud \"{name}\" not found")), |(_, c)| c.clone())
    }
}

fn no_messages(_: super::super::builtins::Builtin, _: &str) -> Option<super::super::exec::PassedValue> {
    None
}

/// Runs `p` over a row of 4 points at x = 0, 1, 2, 3 (N along z, s = x / 4); returns the
/// machine and the warnings.
fn run(p: &Program, lookups: &TestLookups) -> (Machine, Vec<String>) {
    let n = 4;
    let mut m = Machine::default();
    m.prepare(p, n);
    let pos: Vec<f32> = (0..n).flat_map(|i| [i as f32, 0.0, 5.0]).collect();
    let normal: Vec<f32> = (0..n).flat_map(|_| [0.0, 0.0, 1.0]).collect();
    let s: Vec<f32> = (0..n).map(|i| i as f32 / 4.0).collect();
    for (g, v) in [(Global::P, &pos), (Global::N, &normal), (Global::s, &s)] {
        if let Some(r) = p.global(g) {
            m.set(r, v);
        }
    }
    let mut warnings = Vec::new();
    let mut env = Env::detached(Topology { row: n, rows: 1, block_rows: 0 }, &mut warnings, &no_messages);
    env.lookups = lookups;
    m.run_init(p, &mut env).unwrap();
    m.run(p, &mut env).unwrap();
    (m, warnings)
}

fn ci(m: &Machine, p: &Program) -> Vec<[f32; 3]> {
    let mut out = vec![Vec3::ZERO; 4];
    m.get_vec3(p.global(Global::Ci).unwrap(), &mut out);
    out.iter().map(|v| v.to_array()).collect()
}

#[test]
fn bake3d_adds_a_point_per_shading_point_with_its_channels_and_radius() {
    let p = program("surface t() { float ok = bake3d(\"a.ptc\", \"rgba\", P, N, \"k\", s, \"c\", color(s, 1, 2), \"radiusscale\", 2); Ci = ok; }");
    let lookups = TestLookups { clouds: PointClouds::default(), files: Vec::new() };
    let (m, warnings) = run(&p, &lookups);
    assert!(warnings.is_empty(), "{warnings:?}");
    assert!(ci(&m, &p).iter().all(|c| c[0] == 1.0), "bake3d returns 1 where it baked");
    let (name, cloud, _) = lookups.clouds.take_baked().pop().unwrap();
    assert_eq!(name, "a.ptc");
    assert_eq!(cloud.channels, vec![Channel { name: "c".into(), width: 3 }, Channel { name: "k".into(), width: 1 }]);
    assert_eq!(cloud.len(), 4);
    // Point 2: position and normal (world = camera here), radius half the unit step, doubled.
    assert_eq!(cloud.point(2), &[2.0, 0.0, 5.0, 0.0, 0.0, 1.0, 1.0, 0.5, 1.0, 2.0, 0.5]);
}

#[test]
fn bake3d_with_interpolate_bakes_micropolygon_centres() {
    let p = program("surface t() { bake3d(\"a.ptc\", \"\", P, N, \"k\", s, \"interpolate\", 1); }");
    let lookups = TestLookups { clouds: PointClouds::default(), files: Vec::new() };
    // One row of points has no micropolygon: nothing baked.
    let _ = run(&p, &lookups);
    assert!(!lookups.clouds.is_baking());
}

fn baked_cloud() -> Arc<CloudIndex> {
    let mut data = Vec::new();
    for i in 0..4 {
        data.extend_from_slice(&[i as f32, 0.0, 5.0, 0.0, 0.0, 1.0, 0.5, 10.0 + i as f32, 0.25, 0.5, 0.75]);
    }
    Arc::new(CloudIndex::new(PointCloud { channels: vec![Channel { name: "k".into(), width: 1 }, Channel { name: "c".into(), width: 3 }], data }))
}

#[test]
fn texture3d_writes_its_output_arguments_and_returns_1() {
    let p =
        program("surface t() { float k = -1; color c = 0; float ok = texture3d(\"a.ptc\", P, N, \"k\", k, \"c\", c, \"coordsystem\", \"world\"); Ci = color(k, ok, comp(c, 2)); }");
    let lookups = TestLookups { clouds: PointClouds::default(), files: vec![("a.ptc".into(), Ok(baked_cloud()))] };
    let (m, warnings) = run(&p, &lookups);
    assert!(warnings.is_empty(), "{warnings:?}");
    for (i, c) in ci(&m, &p).iter().enumerate() {
        assert!((c[0] - (10.0 + i as f32)).abs() < 0.02, "point {i}: {c:?}");
        assert_eq!(c[1], 1.0);
        assert!((c[2] - 0.75).abs() < 1e-5);
    }
}

#[test]
fn texture3d_of_a_missing_or_corrupt_cloud_or_channel_warns_and_leaves_the_variable() {
    let p = program("surface t() { float k = -1; float ok = texture3d(\"a.ptc\", P, N, \"k\", k); Ci = color(k, ok, 0); }");
    let corrupt = PointCloud::from_bytes(b"REYESPTC", std::path::Path::new("a.ptc")).map(|c| Arc::new(CloudIndex::new(c))).map_err(|e| e.to_string());
    for files in [Vec::new(), vec![("a.ptc".to_string(), corrupt)]] {
        let lookups = TestLookups { clouds: PointClouds::default(), files };
        let (m, warnings) = run(&p, &lookups);
        assert!(ci(&m, &p).iter().all(|c| c[0] == -1.0 && c[1] == 0.0), "{:?}", ci(&m, &p));
        assert!(warnings.iter().any(|w| w.contains("a.ptc") && w.contains("test.sl")), "{warnings:?}");
    }
    let wrong = program("surface t() { float k = -1; color z = 0; texture3d(\"a.ptc\", P, N, \"nope\", k, \"k\", z); Ci = color(k, 0, 0); }");
    let lookups = TestLookups { clouds: PointClouds::default(), files: vec![("a.ptc".into(), Ok(baked_cloud()))] };
    let (m, warnings) = run(&wrong, &lookups);
    assert!(ci(&m, &wrong).iter().all(|c| c[0] == -1.0));
    assert!(warnings.iter().any(|w| w.contains("no channel \"nope\"") && w.contains("it has: k, c")), "{warnings:?}");
    assert!(warnings.iter().any(|w| w.contains("\"k\" is 1 floats wide, its variable 3")), "{warnings:?}");
}
