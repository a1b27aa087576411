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
use gridtrace::two_level::{TwoLevelGrid, TwoLevelOptions};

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

/// The two-level grid on the GPU (`TWO_LEVEL`) against the CPU's walk of the same structure, on
/// every scene and model: the same image and AOVs, and the same work, cell for cell and test
/// for test (single rays without the mailbox, as the GPU runs them; cells count top and leaf
/// cells alike). Then with a budget of a few dozen loop iterations per dispatch, so that rays
/// are parked and resumed inside sub-grids (the paused top walk stored and loaded): the same
/// pixels and counts again.
#[test]
fn gpu_walks_the_two_level_grid_as_the_cpu_does() {
    let Some(ctx) = context() else { return };
    let paths = gpu_common::scene_paths();
    assert!(!paths.is_empty(), "no models or scenes found");
    let (width, height) = (96, 72);
    let settings = RenderSettings {
        width,
        height,
        aovs: AovSet { depth: true, prim: true, visibility: true },
        ..Default::default()
    };
    for (i, path) in paths.iter().enumerate() {
        let (scene, camera) = gpu_common::prepare(path);
        let two_level = TwoLevelGrid::build(&scene, &TwoLevelOptions::default()).unwrap();
        let frame = camera.frame(width, height).unwrap();
        let cpu = CpuTracer::new(&scene, &two_level).with_packets(false).with_mailbox(false).render(
            &frame,
            &settings,
            &|_| {},
        );
        let name = path.file_name().unwrap().to_string_lossy().into_owned();
        // Short budgets on every other scene keep the test's time in bounds.
        let budgets: &[u32] = if i % 2 == 0 { &[8192, 37] } else { &[8192] };
        for &budget in budgets {
            let options = GpuOptions { budget, ..GpuOptions::default() };
            let mut tracer = GpuTracer::new(&ctx.device, &ctx.queue, &scene, &two_level, options).unwrap();
            let gpu = tracer.render(&frame, &settings, &|_| {}).unwrap();
            let what = format!("{name} two-level, budget {budget}");
            let p = assert_parity(&what, &cpu, &gpu);
            println!(
                "  {} advance dispatches, {} of {} px bit-identical",
                tracer.timings().advance_dispatches,
                p.identical,
                p.pixels
            );
            for (kind, g, c) in [("primary", &gpu.primary, &cpu.primary), ("shadow", &gpu.shadow, &cpu.shadow)] {
                assert_eq!((g.rays, g.cells, g.tests), (c.rays, c.cells, c.tests), "{what}: {kind} counters");
            }
            assert!(budget > 100 || tracer.timings().advance_dispatches > 1, "{what}: nothing was resumed");
        }
    }
}
