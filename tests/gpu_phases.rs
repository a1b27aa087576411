//! The GPU's trace/shade split: asked for (`GpuOptions::phase_timing`) and with timestamp
//! queries (lavapipe has them), both kernels are timed and their GPU time fits in the render's
//! wall time; on a device without them (an embedding application's), or not asked for (the
//! fused kernel), everything renders the same, to the bit, and the split is `None`.

mod gpu_common;

use glam::Vec3;
use gpu_common::{assert_parity, context};
use gridtrace::camera::Camera;
use gridtrace::gpu::{GpuContext, GpuOptions, GpuTracer};
use gridtrace::grid::{Grid, GridOptions};
use gridtrace::render::{adaptive, AovSet, CpuTracer, RenderOutput, RenderSettings};
use gridtrace::scene::{self, LoadOptions, Scene};

/// The options that ask for the trace/shade split.
fn timed() -> GpuOptions {
    GpuOptions { phase_timing: true, ..GpuOptions::default() }
}

fn cornell() -> Option<(Scene, Camera)> {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/cornell-box.gltf");
    let scene = scene::load(&path, &LoadOptions::default()).ok()?;
    let camera = scene.cameras.first().copied().unwrap_or_else(|| scene.default_camera());
    Some((scene, camera))
}

/// With timestamps: trace and shade measured, positive, and within the render's wall time.
fn assert_timed(what: &str, out: &RenderOutput) {
    let s = out.split.unwrap_or_else(|| panic!("{what}: the device has timestamp queries but no split"));
    assert!(s.trace_ms > 0.0 && s.shade_ms > 0.0, "{what}: {s:?}");
    assert!(s.trace_ms + s.shade_ms <= out.render_ms, "{what}: {s:?} > render {} ms", out.render_ms);
    assert!(s.trace_thread_ms.is_none() && s.shade_thread_ms.is_none(), "{what}: GPU time, no thread time");
    println!("{what}: render {:.2} ms = trace {:.2} + shade {:.2} + rest", out.render_ms, s.trace_ms, s.shade_ms);
}

fn timestamps(ctx: &GpuContext) -> bool {
    let has = ctx.device.features().contains(wgpu::Features::TIMESTAMP_QUERY);
    assert_eq!(has, ctx.adapter.features().contains(wgpu::Features::TIMESTAMP_QUERY), "requested when available");
    has
}

#[test]
fn trace_and_shade_kernels_are_timed_when_the_adapter_has_timestamps() {
    let Some(ctx) = context() else { return };
    let Some((scene, camera)) = cornell() else { return };
    let has = timestamps(&ctx);
    eprintln!("TIMESTAMP_QUERY: {has}");
    let grid = Grid::build(&scene, &GridOptions::default()).unwrap();
    let mut tracer = GpuTracer::new(&ctx.device, &ctx.queue, &scene, &grid, timed()).unwrap();
    assert_eq!(tracer.timings().timestamps, has);
    let cpu = CpuTracer::new(&scene, &grid);
    let all = AovSet { depth: true, prim: true, visibility: true };
    for (spp, aovs) in [(1, AovSet::default()), (2, all)] {
        let settings = RenderSettings { width: 160, height: 96, spp, aovs, ..Default::default() };
        let frame = camera.frame(settings.width, settings.height).unwrap();
        let gpu = tracer.render(&frame, &settings, &|_| {}).unwrap();
        assert_parity(&format!("split kernels, spp {spp}"), &cpu.render(&frame, &settings, &|_| {}), &gpu);
        if has {
            assert_timed(&format!("spp {spp}"), &gpu);
        } else {
            assert!(gpu.split.is_none());
        }
    }
    // Adaptive supersampling adds both passes' kernel times.
    let settings = RenderSettings { width: 96, height: 64, spp: 8, ..Default::default() };
    let frame = camera.frame(settings.width, settings.height).unwrap();
    let (out, report) = adaptive::render(&mut tracer, &frame, &settings, 0.03).unwrap();
    assert!(report.refined_pixels > 0);
    if has {
        assert_timed("adaptive", &out);
    }
}

#[test]
fn more_samples_than_the_query_set_holds_are_timed_in_chunks() {
    let Some(ctx) = context() else { return };
    let Some((scene, camera)) = cornell() else { return };
    let grid = Grid::build(&scene, &GridOptions::default()).unwrap();
    let mut tracer = GpuTracer::new(&ctx.device, &ctx.queue, &scene, &grid, timed()).unwrap();
    // 600 samples per tile: the timestamps are read back in three chunks of at most 256.
    let settings = RenderSettings { width: 8, height: 6, spp: 600, ..Default::default() };
    let frame = camera.frame(settings.width, settings.height).unwrap();
    let gpu = tracer.render(&frame, &settings, &|_| {}).unwrap();
    let cpu = CpuTracer::new(&scene, &grid).render(&frame, &settings, &|_| {});
    assert_parity("600 spp", &cpu, &gpu);
    if timestamps(&ctx) {
        assert_timed("600 spp", &gpu);
    }
}

#[test]
fn a_scene_without_lights_is_timed_too() {
    let Some(ctx) = context() else { return };
    let (scene, camera) = gpu_common::emissive_only_scene();
    let grid = Grid::build(&scene, &GridOptions::default()).unwrap();
    let mut tracer = GpuTracer::new(&ctx.device, &ctx.queue, &scene, &grid, timed()).unwrap();
    let settings = RenderSettings { width: 64, height: 48, ..Default::default() };
    let frame = camera.frame(settings.width, settings.height).unwrap();
    let gpu = tracer.render(&frame, &settings, &|_| {}).unwrap();
    assert_eq!(gpu.shadow.rays, 0, "no light, no shadow ray: shading is only the arithmetic");
    assert!(gpu.color.contains(&Vec3::new(0.25, 0.5, 0.75)));
    if timestamps(&ctx) {
        assert_timed("no lights", &gpu);
    }
}

#[test]
fn a_device_without_timestamp_queries_renders_the_same_untimed() {
    let Some(ctx) = context() else { return };
    let Some((scene, camera)) = cornell() else { return };
    // What an embedding application may hand the tracer: a device with no optional feature.
    let (device, queue) = pollster::block_on(ctx.adapter.request_device(&wgpu::DeviceDescriptor {
        label: Some("no timestamps"),
        required_features: wgpu::Features::empty(),
        required_limits: GpuContext::wanted_limits(&ctx.adapter.limits()),
        experimental_features: wgpu::ExperimentalFeatures::disabled(),
        memory_hints: wgpu::MemoryHints::Performance,
        trace: wgpu::Trace::Off,
    }))
    .unwrap();
    assert!(!device.features().contains(wgpu::Features::TIMESTAMP_QUERY));
    let grid = Grid::build(&scene, &GridOptions::default()).unwrap();
    let mut plain = GpuTracer::new(&device, &queue, &scene, &grid, timed()).unwrap();
    let mut with_timer = GpuTracer::new(&ctx.device, &ctx.queue, &scene, &grid, timed()).unwrap();
    assert!(!plain.timings().timestamps);
    let settings = RenderSettings { width: 96, height: 64, spp: 2, ..Default::default() };
    let frame = camera.frame(settings.width, settings.height).unwrap();
    let a = plain.render(&frame, &settings, &|_| {}).unwrap();
    let b = with_timer.render(&frame, &settings, &|_| {}).unwrap();
    assert!(a.split.is_none(), "no timestamp queries: trace and shade unmeasured, not made up");
    assert_eq!(a.color, b.color, "timing changes no pixel");
    assert_eq!((a.primary, a.shadow), (b.primary, b.shadow));
    // The embedding path works on it too.
    let texture = device.create_texture(&wgpu::TextureDescriptor {
        label: None,
        size: wgpu::Extent3d { width: 96, height: 64, depth_or_array_layers: 1 },
        mip_level_count: 1,
        sample_count: 1,
        dimension: wgpu::TextureDimension::D2,
        format: wgpu::TextureFormat::Rgba16Float,
        usage: wgpu::TextureUsages::STORAGE_BINDING,
        view_formats: &[],
    });
    plain.render_to_texture(&camera.frame(96, 64).unwrap(), &texture).unwrap();
    let wait = wgpu::PollType::Wait { submission_index: None, timeout: Some(std::time::Duration::from_secs(60)) };
    device.poll(wait).unwrap();
}

#[test]
fn the_fused_kernel_renders_what_the_timed_pair_renders_untimed() {
    let Some(ctx) = context() else { return };
    let Some((scene, camera)) = cornell() else { return };
    let grid = Grid::build(&scene, &GridOptions::default()).unwrap();
    let mut fused = GpuTracer::new(&ctx.device, &ctx.queue, &scene, &grid, GpuOptions::default()).unwrap();
    let mut pair = GpuTracer::new(&ctx.device, &ctx.queue, &scene, &grid, timed()).unwrap();
    assert!(!fused.timings().timestamps, "nothing is timed unless asked for");
    let all = AovSet { depth: true, prim: true, visibility: true };
    for (spp, aovs) in [(1, all), (3, all), (4, AovSet::default())] {
        let settings = RenderSettings { width: 150, height: 90, spp, aovs, ..Default::default() };
        let frame = camera.frame(settings.width, settings.height).unwrap();
        let a = fused.render(&frame, &settings, &|_| {}).unwrap();
        let b = pair.render(&frame, &settings, &|_| {}).unwrap();
        assert!(a.split.is_none(), "spp {spp}: the fused kernel has no split to report");
        assert_eq!(a.color, b.color, "spp {spp}: color");
        assert_eq!((&a.depth, &a.prim, &a.visibility), (&b.depth, &b.prim, &b.visibility), "spp {spp}: AOVs");
        assert_eq!((a.primary, a.shadow), (b.primary, b.shadow), "spp {spp}: counters");
        assert!(a.primary.rays > 0 && a.shadow.rays > 0);
    }
    // The refinement pass (SKIP_PIXEL on the pixels left alone) too.
    let settings = RenderSettings { width: 96, height: 64, spp: 8, ..Default::default() };
    let frame = camera.frame(settings.width, settings.height).unwrap();
    let (a, ra) = adaptive::render(&mut fused, &frame, &settings, 0.03).unwrap();
    let (b, rb) = adaptive::render(&mut pair, &frame, &settings, 0.03).unwrap();
    assert!(ra.refined_pixels > 0 && ra == rb);
    assert_eq!(a.color, b.color, "adaptive");
    assert_eq!((a.primary, a.shadow), (b.primary, b.shadow));
}
