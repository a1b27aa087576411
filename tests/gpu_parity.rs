//! CPU/GPU parity on lavapipe (or any adapter): the same view of every shared model and every
//! scene in `scenes/`, rendered by both tracers, must agree hit for hit. Figures are printed
//! (`cargo test --release --test gpu_parity -- --nocapture`) so they can be reported.

mod gpu_common;

use std::path::{Path, PathBuf};

use gpu_common::{assert_parity, context};
use gridtrace::camera::Camera;
use gridtrace::gpu::{GpuContext, GpuOptions, GpuTracer};
use gridtrace::grid::{Grid, GridOptions};
use gridtrace::render::{AovSet, CpuTracer, RenderSettings};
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
    let name = path.file_name().unwrap().to_string_lossy();
    let p = assert_parity(&format!("{name} {width}x{height}"), &cpu, &gpu);
    println!(
        "  cpu {:.0} ms, gpu {:.0} ms ({} tile(s) retraced), {} of {} px bit-identical",
        cpu.render_ms,
        gpu.render_ms,
        tracer.timings().retraced_tiles,
        p.identical,
        p.pixels
    );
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
