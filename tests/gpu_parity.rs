//! CPU/GPU parity on lavapipe (or any adapter): the same view of every shared model and every
//! scene in `scenes/`, rendered by both tracers, must agree hit for hit. Figures are printed
//! (`cargo test --release --test gpu_parity -- --nocapture`) so they can be reported.

mod gpu_common;

use std::path::Path;

use gpu_common::{assert_parity, context};
use gridtrace::camera::Camera;
use gridtrace::gpu::{GpuContext, GpuOptions, GpuTracer};
use gridtrace::grid::{Grid, GridOptions};
use gridtrace::render::{AovSet, CpuTracer, RenderSettings};
use gridtrace::scene::Scene;

/// A scene as the command line prepares it, with its grid.
fn prepare(path: &Path) -> (Scene, Grid, Camera) {
    let (scene, camera) = gpu_common::prepare(path);
    let grid = Grid::build(&scene, &GridOptions::default()).unwrap();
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
        "  cpu {:.0} ms, gpu {:.0} ms ({} advance dispatches), {} of {} px bit-identical",
        cpu.render_ms,
        gpu.render_ms,
        tracer.timings().advance_dispatches,
        p.identical,
        p.pixels
    );
}

#[test]
fn gpu_matches_cpu_on_every_model_at_160x120() {
    let Some(ctx) = context() else { return };
    let paths = gpu_common::scene_paths();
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
