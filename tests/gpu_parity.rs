//! CPU/GPU parity on lavapipe (or any adapter): the same view of every shared model and every
//! scene in `scenes/`, rendered by both tracers, must agree hit for hit. Figures are printed
//! (`cargo test --release --test gpu_parity -- --nocapture`) so they can be reported.

mod gpu_common;

use std::path::{Path, PathBuf};

use gpu_common::context;
use gridtrace::camera::Camera;
use gridtrace::gpu::{GpuContext, GpuOptions, GpuTracer};
use gridtrace::grid::{Grid, GridOptions};
use gridtrace::output::to_srgb8;
use gridtrace::render::{AovSet, CpuTracer, RenderOutput, RenderSettings};
use gridtrace::scene::{self, LoadOptions, Scene};

const MODELS: &[&str] = &[
    "Box/Box.gltf",
    "CornellBox/CornellBox-Original.gltf",
    "Duck/Duck.geom.gltf",
    "DamagedHelmet/DamagedHelmet.geom.gltf",
    "StanfordBunny/stanford-bunny.gltf",
    "GasStation/GasStation.geom.gltf",
    "2CylinderEngine/2CylinderEngine.gltf",
    "Sponza/Sponza.geom.gltf",
];

/// Every shared model that is present, then every scene file in `scenes/`.
fn scene_paths() -> Vec<PathBuf> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let models = root.join("../shared/models");
    let mut paths: Vec<PathBuf> = MODELS.iter().map(|m| models.join(m)).filter(|p| p.exists()).collect();
    let mut scenes: Vec<PathBuf> = std::fs::read_dir(root.join("scenes"))
        .map(|d| d.filter_map(|e| e.ok().map(|e| e.path())).collect())
        .unwrap_or_default();
    scenes.retain(|p| p.extension().is_some_and(|e| e == "gltf" || e == "glb"));
    scenes.sort();
    paths.extend(scenes);
    paths
}

/// A scene as the command line prepares it: its first camera (or the default) and a default
/// light when it has none.
fn prepare(path: &Path) -> (Scene, Grid, Camera) {
    let mut scene = scene::load(path, &LoadOptions::default()).unwrap();
    let grid = Grid::build(&scene, &GridOptions::default()).unwrap();
    let camera = scene.cameras.first().copied().unwrap_or_else(|| scene.default_camera());
    if scene.lights.is_empty() {
        let probe = CpuTracer::new(&scene, &grid);
        let light = scene.default_light(&camera, |a, b| probe.segment_clear(a, b));
        scene.lights.push(light);
    }
    (scene, grid, camera)
}

struct Parity {
    prim_match: f64,
    max_depth_rel: f32,
    max_color_diff: u8,
    color_bad: usize,
    visibility_match: f64,
    hits: usize,
}

fn compare(cpu: &RenderOutput, gpu: &RenderOutput) -> Parity {
    let (cp, gp) = (cpu.prim.as_ref().unwrap(), gpu.prim.as_ref().unwrap());
    let (cd, gd) = (cpu.depth.as_ref().unwrap(), gpu.depth.as_ref().unwrap());
    let (cv, gv) = (cpu.visibility.as_ref().unwrap(), gpu.visibility.as_ref().unwrap());
    let (cc, gc) = (to_srgb8(&cpu.color), to_srgb8(&gpu.color));
    let n = cp.len();
    let mut p =
        Parity { prim_match: 0.0, max_depth_rel: 0.0, max_color_diff: 0, color_bad: 0, visibility_match: 0.0, hits: 0 };
    let (mut same, mut vis_same) = (0usize, 0usize);
    for i in 0..n {
        // Lit/shadowed mask: a pixel counts as lit when any light reaches it.
        vis_same += ((cv[i] > 0.0) == (gv[i] > 0.0)) as usize;
        if cp[i] != gp[i] {
            continue;
        }
        same += 1;
        if cp[i] >= 0.0 {
            p.max_depth_rel = p.max_depth_rel.max((cd[i] - gd[i]).abs() / cd[i].abs().max(1e-30));
        }
        let diff = (0..3).map(|c| cc[3 * i + c].abs_diff(gc[3 * i + c])).max().unwrap_or(0);
        p.max_color_diff = p.max_color_diff.max(diff);
        p.color_bad += (diff > 2) as usize;
    }
    p.hits = cp.iter().filter(|&&id| id >= 0.0).count();
    p.prim_match = same as f64 / n as f64;
    p.visibility_match = vis_same as f64 / n as f64;
    p
}

fn check(ctx: &GpuContext, path: &Path, width: u32, height: u32) {
    let (scene, grid, camera) = prepare(path);
    let settings = RenderSettings {
        width,
        height,
        aovs: AovSet { depth: true, prim: true, visibility: true },
        ..Default::default()
    };
    let frame = camera.frame(width, height).unwrap();
    let cpu = CpuTracer::new(&scene, &grid).render(&frame, &settings, &|_| {});
    let mut tracer = GpuTracer::new(&ctx.device, &ctx.queue, &scene, &grid, GpuOptions::default()).unwrap();
    let gpu = tracer.render(&frame, &settings, &|_| {}).unwrap();
    let p = compare(&cpu, &gpu);
    let name = path.file_name().unwrap().to_string_lossy();
    println!(
        "parity {name} {width}x{height}: {} hit px, prim {:.4}%, max depth rel err {:.2e}, max color diff {}/255 \
         ({} px > 2), visibility mask {:.4}%, cpu {:.0} ms, gpu {:.0} ms ({} tile(s) retraced)",
        p.hits,
        100.0 * p.prim_match,
        p.max_depth_rel,
        p.max_color_diff,
        p.color_bad,
        100.0 * p.visibility_match,
        cpu.render_ms,
        gpu.render_ms,
        tracer.timings().retraced_tiles,
    );
    assert!(p.prim_match >= 0.999, "{name}: primitive ids agree on only {:.4}%", 100.0 * p.prim_match);
    assert!(p.max_depth_rel <= 1e-4, "{name}: depth differs by {:.2e} relative", p.max_depth_rel);
    assert_eq!(p.color_bad, 0, "{name}: {} pixels differ by more than 2/255", p.color_bad);
    assert!(p.visibility_match >= 0.999, "{name}: visibility agrees on only {:.4}%", 100.0 * p.visibility_match);
    assert!(p.hits > 0, "{name}: the view shows nothing, so the comparison proves nothing");
    assert_eq!(cpu.primary.rays, gpu.primary.rays, "{name}: primary ray counts differ");
}

#[test]
fn gpu_matches_cpu_on_every_model_at_160x120() {
    let Some(ctx) = context() else { return };
    let paths = scene_paths();
    assert!(!paths.is_empty(), "no models or scenes found");
    for path in paths {
        check(&ctx, &path, 160, 120);
    }
}

#[test]
fn gpu_matches_cpu_at_640x480() {
    let Some(ctx) = context() else { return };
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/models/DamagedHelmet/DamagedHelmet.geom.gltf");
    if !path.exists() {
        eprintln!("skipping: {} is absent", path.display());
        return;
    }
    check(&ctx, &path, 640, 480);
}
