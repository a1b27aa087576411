//! CPU/GPU parity on lavapipe (or any adapter): the same view of every shared model and every
//! scene in `scenes/`, rendered by both tracers, must agree hit for hit. Figures are printed
//! (`cargo test --release --test gpu_parity -- --nocapture`) so they can be reported.

mod gpu_common;

use std::path::Path;

use gpu_common::{assert_parity, context};
use gridtrace::accel::Accel;
use gridtrace::camera::Camera;
use gridtrace::gpu::{GpuContext, GpuOptions, GpuTracer};
use gridtrace::grid::{Grid, GridOptions};
use gridtrace::render::{AovSet, CpuTracer, RenderOutput, RenderSettings};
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

/// The same pixels to the bit: color, depth, primitive ids and visibility.
fn assert_identical(what: &str, a: &RenderOutput, b: &RenderOutput) {
    let bits = |v: &Option<Vec<f32>>| v.as_ref().map(|v| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>());
    let color = |o: &RenderOutput| o.color.iter().map(|c| c.to_array().map(f32::to_bits)).collect::<Vec<_>>();
    let (ca, cb) = (color(a), color(b));
    let bad = (0..ca.len()).filter(|&i| ca[i] != cb[i]).count();
    assert!(bad == 0, "{what}: colors differ in {bad} px");
    assert!(bits(&a.depth) == bits(&b.depth), "{what}: depths differ");
    assert!(bits(&a.prim) == bits(&b.prim), "{what}: primitive ids differ");
    assert!(bits(&a.visibility) == bits(&b.visibility), "{what}: visibility differs");
}

/// Packets on the GPU (`GpuOptions::packets`, the subgroup's rays walked together) against
/// single rays on the GPU and the CPU, on every scene and model, on both structures (the
/// uniform grid on every third scene): the same pixels to the bit as the GPU's single rays, the
/// CPU's parity, and the same ray counts. Then with a budget so short that packets run out of
/// it and hand their rays to the single-ray walk: the same pixels again.
#[test]
fn gpu_packets_give_the_single_rays_pixels() {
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
    let mut resumed = false;
    for (i, path) in paths.iter().enumerate() {
        let (scene, camera) = gpu_common::prepare(path);
        let frame = camera.frame(width, height).unwrap();
        let name = path.file_name().unwrap().to_string_lossy().into_owned();
        let grid;
        let two_level;
        let (accel, structure): (Accel, &str) = if i % 3 == 2 {
            grid = Grid::build(&scene, &GridOptions::default()).unwrap();
            (Accel::from(&grid), "grid")
        } else {
            two_level = TwoLevelGrid::build(&scene, &TwoLevelOptions::default()).unwrap();
            (Accel::from(&two_level), "two-level")
        };
        let cpu = CpuTracer::new(&scene, accel).render(&frame, &settings, &|_| {});
        let mut single = GpuTracer::new(&ctx.device, &ctx.queue, &scene, accel, GpuOptions::default()).unwrap();
        assert!(!single.packets(), "packets are off by default");
        let reference = single.render(&frame, &settings, &|_| {}).unwrap();
        for budget in [8192, 60] {
            let options = GpuOptions { packets: true, budget, ..GpuOptions::default() };
            let mut tracer = GpuTracer::new(&ctx.device, &ctx.queue, &scene, accel, options).unwrap();
            if std::env::var_os("CI").is_some() {
                assert!(tracer.packets(), "lavapipe has subgroup operations, so packets must be on");
            }
            let gpu = tracer.render(&frame, &settings, &|_| {}).unwrap();
            let what = format!("{name} {structure} packets, budget {budget}");
            assert_identical(&what, &reference, &gpu);
            assert_parity(&what, &cpu, &gpu);
            assert_eq!(gpu.shadow.rays, reference.shadow.rays, "{what}: shadow ray counts");
            resumed |= budget < 100 && tracer.timings().advance_dispatches > 1;
        }
    }
    assert!(resumed, "the short budget parked no ray on any scene, so the hand-over went untested");
}
