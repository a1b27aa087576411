//! Embree beside the grid (feature `embree`; `.ci/run` installs libembree-dev and runs these):
//! Embree must be cast with exactly gridtrace's rays, agree with it hit for hit, and the bench
//! must print the ratios.
#![cfg(feature = "embree")]

use std::process::Command;

use gridtrace::geometry::Ray;
use gridtrace::grid::{Grid, GridOptions};
use gridtrace::render::{CpuTracer, RenderSettings};
use gridtrace_cli::bench::{run_embree, EmbreeSweep, PreparedScene, SceneEntry};
use gridtrace_cli::embree::{measure, EmbreeScene, Quality};

fn cornell() -> std::path::PathBuf {
    std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/..")).join("scenes/cornell-box.gltf")
}

/// The rays Embree gets are the rays gridtrace traces: as many camera and shadow rays as the
/// CPU tracer counts in a 1-spp render, and the same hits on (nearly) every one.
#[test]
fn embree_is_cast_with_gridtraces_rays_and_agrees_with_its_hits() {
    let prepared = PreparedScene::load(&cornell(), 96, 72).unwrap();
    let grid = Grid::build(&prepared.scene, &GridOptions::default()).unwrap();
    let tracer = CpuTracer::new(&prepared.scene, &grid);
    let frame = prepared.camera.frame(96, 72).unwrap();
    let settings = RenderSettings { width: 96, height: 72, ..Default::default() };
    let out = tracer.render(&frame, &settings, &|_| {});
    let rates = measure(&prepared.scene, &tracer, &frame, Quality::High, 1).unwrap();
    assert_eq!(rates.primary_rays, out.primary.rays);
    assert_eq!(rates.shadow_rays, out.shadow.rays);
    assert!(rates.shadow_rays > rates.primary_rays, "9 lights: several shadow rays per hit");
    assert!(rates.primary_agreement >= 0.999, "primary hits agree on {}", rates.primary_agreement);
    assert!(rates.shadow_agreement >= 0.999, "shadow rays agree on {}", rates.shadow_agreement);
    assert!(rates.packet_agreement >= 0.999, "packets agree on {}", rates.packet_agreement);
    assert!(rates.primary_1 > 0.0 && rates.shadow_1 > 0.0 && rates.primary_8 > 0.0 && rates.shadow_8 > 0.0);
}

/// Single rays and packets on a hand-made case: a ray straight at a triangle hits it at the
/// right distance, one beside it misses, and a segment stopping short is not occluded.
#[test]
fn embree_single_rays_and_packets_give_known_answers() {
    let tri = [glam::Vec3::new(-1.0, -1.0, 0.0), glam::Vec3::new(1.0, -1.0, 0.0), glam::Vec3::new(0.0, 1.0, 0.0)];
    let scene = gridtrace::scene::Scene::from_triangles(&[tri]);
    for quality in [Quality::Low, Quality::Medium, Quality::High] {
        let embree = EmbreeScene::build(&scene, quality, 1).unwrap();
        let at = Ray::new(glam::Vec3::new(0.0, 0.0, -2.0), glam::Vec3::Z);
        let beside = Ray::new(glam::Vec3::new(5.0, 0.0, -2.0), glam::Vec3::Z);
        let (prim, t) = embree.intersect1(&at, f32::MAX).expect("hit");
        assert_eq!(prim, 0);
        assert!((t - 2.0).abs() < 1e-6, "{t}");
        assert_eq!(embree.intersect1(&beside, f32::MAX), None);
        assert!(embree.occluded1(&at, 3.0));
        assert!(!embree.occluded1(&at, 1.5), "the segment stops before the triangle");
        let rays = [(at, f32::MAX), (beside, f32::MAX), (at, 1.5)];
        let mut hits = [None; 3];
        embree.intersect8(&rays, &mut hits);
        assert_eq!(hits.map(|h| h.map(|h| h.0)), [Some(0), None, None]);
        let mut blocked = [false; 3];
        embree.occluded8(&rays, &mut blocked);
        assert_eq!(blocked, [true, false, false]);
    }
}

/// A scene entry's view and light reach Embree, and a bad quality is refused.
#[test]
fn run_embree_uses_the_entry_view_and_refuses_unknown_qualities() {
    let mut entry = SceneEntry::new(cornell());
    entry.view.light = Some([0.0, 1.5, 0.0]);
    let prepared = PreparedScene::for_entry(&entry, 32, 24).unwrap();
    assert_eq!(prepared.scene.lights.len(), 1);
    let rates = run_embree(&prepared, &EmbreeSweep { quality: "medium".into() }, 1).unwrap();
    assert_eq!(rates.quality, "medium");
    assert!(rates.medium_build_ms > 0.0);
    assert!(rates.shadow_rays <= rates.primary_rays, "one light: at most one shadow ray per pixel");
    let err = run_embree(&prepared, &EmbreeSweep { quality: "ultra".into() }, 1).unwrap_err();
    assert!(err.to_string().contains("unknown embree quality"), "{err}");
}

/// `gridtrace bench` with an `embree` section prints Embree's row and gridtrace's ratios.
#[test]
fn bench_prints_embree_and_the_ratios() {
    let dir = tempfile::tempdir().unwrap();
    let sweep = dir.path().join("sweep.json");
    let scene = cornell();
    std::fs::write(
        &sweep,
        format!(
            r#"{{"scenes": [{{"path": "{}", "eye": [0, 1, 3.5], "target": [0, 1, 0], "fov": 45}}],
                "width": 48, "height": 32, "repetitions": 1, "reference_spp": 1,
                "configs": [{{"name": "cpu"}}], "embree": {{"quality": "high"}}}}"#,
            scene.display()
        ),
    )
    .unwrap();
    let out = dir.path().join("r.jsonl");
    let r = Command::new(env!("CARGO_BIN_EXE_gridtrace"))
        .args(["bench", sweep.to_str().unwrap(), "-q", "--out", out.to_str().unwrap()])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&r.stdout);
    assert!(r.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&r.stderr));
    assert!(stdout.contains("| cornell-box.gltf | embree high |"), "{stdout}");
    assert!(stdout.contains("vs Embree 1-ray"), "{stdout}");
    let ratio_line = stdout.lines().find(|l| l.starts_with("| cornell-box.gltf | cpu | cpu |") && l.contains("x /"));
    assert!(ratio_line.is_some(), "{stdout}");
    let results = gridtrace_cli::bench::read_results(&out).unwrap();
    let e = results[0].embree.as_ref().expect("the row carries Embree's figures");
    assert_eq!(e.primary_rays, results[0].primary_rays);
}
