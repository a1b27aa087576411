//! GPU features beyond the single-sample parity test: stratified samples (spp > 1), scenes
//! without lights or normals (specialised away), and camera updates on an uploaded scene.

use glam::Vec3;
use gridtrace::camera::Camera;
use gridtrace::gpu::{GpuContext, GpuOptions, GpuTracer};
use gridtrace::grid::{Grid, GridOptions};
use gridtrace::render::{AovSet, CpuTracer, RenderOutput, RenderSettings};
use gridtrace::scene::{self, LoadOptions, Scene};

fn context() -> Option<GpuContext> {
    match GpuContext::new(None) {
        Ok(c) => Some(c),
        Err(e) if std::env::var("CI").as_deref() == Ok("true") => panic!("CI=true but no GPU adapter: {e}"),
        Err(e) => {
            eprintln!("skipping GPU test: {e}");
            None
        }
    }
}

fn max_diff(a: &RenderOutput, b: &RenderOutput) -> f32 {
    a.color.iter().zip(&b.color).map(|(x, y)| (*x - *y).abs().max_element()).fold(0.0, f32::max)
}

fn both(ctx: &GpuContext, scene: &Scene, camera: &Camera, settings: &RenderSettings) -> (RenderOutput, RenderOutput) {
    let grid = Grid::build(scene, &GridOptions::default()).unwrap();
    let frame = camera.frame(settings.width, settings.height).unwrap();
    let cpu = CpuTracer::new(scene, &grid).render(&frame, settings, &|_| {});
    let mut tracer = GpuTracer::new(&ctx.device, &ctx.queue, scene, &grid, GpuOptions::default()).unwrap();
    (cpu, tracer.render(&frame, settings, &|_| {}).unwrap())
}

#[test]
fn jittered_samples_match_the_cpu() {
    let Some(ctx) = context() else { return };
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/many-nodes.gltf");
    if !path.exists() {
        return;
    }
    let scene = scene::load(&path, &LoadOptions::default()).unwrap();
    let camera = scene.cameras[0];
    for aovs in [AovSet::default(), AovSet { depth: true, prim: true, visibility: true }] {
        let settings = RenderSettings { width: 48, height: 32, spp: 5, seed: 0x1234_5678_9abc, aovs };
        let (cpu, gpu) = both(&ctx, &scene, &camera, &settings);
        println!("spp 5 max color diff {:e}, rays {} / {}", max_diff(&cpu, &gpu), cpu.primary.rays, gpu.primary.rays);
        assert!(max_diff(&cpu, &gpu) <= 1e-5);
        assert_eq!((cpu.primary.rays, cpu.shadow.rays), (gpu.primary.rays, gpu.shadow.rays));
        assert_eq!(cpu.prim, gpu.prim);
    }
}

#[test]
fn scene_without_lights_or_normals_shows_only_emission() {
    let Some(ctx) = context() else { return };
    let tris = [
        [Vec3::new(-1.0, -1.0, 0.0), Vec3::new(1.0, -1.0, 0.0), Vec3::new(0.0, 1.0, 0.0)],
        [Vec3::new(-2.0, -2.0, -1.0), Vec3::new(2.0, -2.0, -1.0), Vec3::new(0.0, 2.0, -1.0)],
    ];
    let mut scene = Scene::from_triangles(&tris);
    scene.materials[0].emissive = Vec3::new(0.25, 0.5, 0.75);
    let camera = Camera { eye: Vec3::new(0.0, 0.0, 4.0), target: Vec3::ZERO, up: Vec3::Y, yfov: 1.0 };
    let settings = RenderSettings {
        width: 40,
        height: 30,
        aovs: AovSet { depth: true, prim: true, visibility: true },
        ..Default::default()
    };
    let (cpu, gpu) = both(&ctx, &scene, &camera, &settings);
    assert_eq!(cpu.prim, gpu.prim);
    assert_eq!(cpu.depth, gpu.depth);
    assert_eq!(max_diff(&cpu, &gpu), 0.0);
    assert!(gpu.color.contains(&Vec3::new(0.25, 0.5, 0.75)) && gpu.shadow.rays == 0);
}

#[test]
fn camera_moves_without_reupload() {
    let Some(ctx) = context() else { return };
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/cornell-box.gltf");
    if !path.exists() {
        return;
    }
    let scene = scene::load(&path, &LoadOptions::default()).unwrap();
    let grid = Grid::build(&scene, &GridOptions::default()).unwrap();
    let settings = RenderSettings {
        width: 32,
        height: 32,
        aovs: AovSet { prim: true, ..Default::default() },
        ..Default::default()
    };
    let mut tracer = GpuTracer::new(&ctx.device, &ctx.queue, &scene, &grid, GpuOptions::default()).unwrap();
    let cpu = CpuTracer::new(&scene, &grid);
    let mut camera = scene.cameras[0];
    for step in 0..3 {
        camera.eye += Vec3::new(0.05 * step as f32, 0.02, 0.1);
        let frame = camera.frame(32, 32).unwrap();
        let gpu = tracer.render(&frame, &settings, &|_| {}).unwrap();
        assert_eq!(gpu.prim, cpu.render(&frame, &settings, &|_| {}).prim, "frame {step}");
    }
}
