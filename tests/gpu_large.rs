//! Scenes larger than one storage binding: the scene heap is split over several bindings.
//! A small scene split artificially (tiny chunk cap) must render exactly as unsplit, and a
//! generated multi-million-triangle scene (over lavapipe's 128 MiB per binding) must match the CPU.

mod gpu_common;

use glam::Vec3;
use gpu_common::{assert_parity, context};
use gridtrace::camera::Camera;
use gridtrace::gpu::{GpuOptions, GpuTracer};
use gridtrace::grid::{Grid, GridOptions};
use gridtrace::render::{AovSet, CpuTracer, RenderSettings};
use gridtrace::scene::{self, LoadOptions, Scene};
use gridtrace::two_level::{TwoLevelGrid, TwoLevelOptions};

const ALL_AOVS: AovSet = AovSet { depth: true, prim: true, visibility: true };

#[test]
fn a_scene_split_over_several_bindings_renders_as_unsplit() {
    let Some(ctx) = context() else { return };
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/many-nodes.gltf");
    if !path.exists() {
        return;
    }
    let scene = scene::load(&path, &LoadOptions::default()).unwrap();
    let grid = Grid::build(&scene, &GridOptions::default()).unwrap();
    let settings = RenderSettings { width: 64, height: 48, aovs: ALL_AOVS, ..Default::default() };
    let frame = scene.cameras[0].frame(64, 48).unwrap();
    let mut whole = GpuTracer::new(&ctx.device, &ctx.queue, &scene, &grid, GpuOptions::default()).unwrap();
    let (bytes, chunks) = whole.heap_layout();
    assert_eq!(chunks, 1);
    // The largest power of two below a third of the heap: 3 or 4 chunks.
    let cap = (bytes / 3).next_power_of_two() / 2;
    let options = GpuOptions { max_chunk_bytes: Some(cap), ..GpuOptions::default() };
    let mut split = GpuTracer::new(&ctx.device, &ctx.queue, &scene, &grid, options).unwrap();
    let chunks = split.heap_layout().1;
    println!("heap {bytes} bytes split into {chunks} chunks of {cap} bytes");
    assert!((3..=4).contains(&chunks));
    let (a, b) = (whole.render(&frame, &settings, &|_| {}).unwrap(), split.render(&frame, &settings, &|_| {}).unwrap());
    assert_eq!((a.prim, a.depth, a.visibility, a.color), (b.prim, b.depth, b.visibility, b.color));
    let too_small = GpuOptions { max_chunk_bytes: Some(cap / 4), ..GpuOptions::default() };
    let err = GpuTracer::new(&ctx.device, &ctx.queue, &scene, &grid, too_small).err().expect("too many chunks");
    assert!(err.to_string().contains("storage bindings"), "{err}");
}

/// A wavy height field of `n` x `n` quads (2 n^2 triangles) over [-1, 1]^2.
fn height_field(n: usize) -> Scene {
    let h = |x: f32, z: f32| 0.05 * (9.0 * x).sin() * (7.0 * z).cos();
    let mut scene = Scene::from_triangles(&[]);
    scene.positions.reserve((n + 1) * (n + 1));
    for j in 0..=n {
        for i in 0..=n {
            let (x, z) = (2.0 * i as f32 / n as f32 - 1.0, 2.0 * j as f32 / n as f32 - 1.0);
            scene.positions.push(Vec3::new(x, h(x, z), z));
        }
    }
    let v = |i: usize, j: usize| (j * (n + 1) + i) as u32;
    for j in 0..n {
        for i in 0..n {
            scene.triangles.push([v(i, j), v(i + 1, j), v(i, j + 1)]);
            scene.triangles.push([v(i + 1, j), v(i + 1, j + 1), v(i, j + 1)]);
        }
    }
    scene.triangle_materials = vec![0; scene.triangles.len()];
    scene
}

#[test]
fn a_multi_million_triangle_scene_over_one_binding_matches_the_cpu() {
    let Some(ctx) = context() else { return };
    let mut scene = height_field(1100); // 2.42 M triangles: 116 MiB of triangles alone
    let grid = Grid::build(&scene, &GridOptions::default()).unwrap();
    let camera = Camera { eye: Vec3::new(0.3, 1.2, 1.6), target: Vec3::ZERO, up: Vec3::Y, yfov: 0.9 };
    let probe = CpuTracer::new(&scene, &grid);
    let light = scene.default_light(&camera, |a, b| probe.segment_clear(a, b));
    scene.lights.push(light);
    let settings = RenderSettings { width: 64, height: 48, aovs: ALL_AOVS, ..Default::default() };
    let frame = camera.frame(64, 48).unwrap();
    let cpu = CpuTracer::new(&scene, &grid).render(&frame, &settings, &|_| {});
    let mut tracer = GpuTracer::new(&ctx.device, &ctx.queue, &scene, &grid, GpuOptions::default()).unwrap();
    let (bytes, chunks) = tracer.heap_layout();
    let binding = ctx.device.limits().max_storage_buffer_binding_size;
    println!(
        "{} triangles, heap {:.0} MiB in {chunks} chunk(s), binding limit {:.0} MiB",
        scene.triangle_count(),
        bytes as f64 / 1048576.0,
        binding as f64 / 1048576.0
    );
    let gpu = tracer.render(&frame, &settings, &|_| {}).unwrap();
    if bytes > binding {
        assert!(chunks >= 2);
    }
    assert_parity("height field", &cpu, &gpu);
}

/// A 1x1x1 grid over Sponza puts all 262k triangles in one cell: a primary ray tests every one
/// of them, and its shadow ray as many again, far more loop iterations than llvmpipe runs in
/// one invocation (65535); with Sponza's triangles twice over (524k in the cell) one primary ray
/// alone needs eight times the cap. Each advance dispatch runs a pixel for at most its budget,
/// so both take many dispatches and must match the CPU.
#[test]
fn work_beyond_the_drivers_loop_cap_resumes_across_dispatches() {
    let Some(ctx) = context() else { return };
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/models/Sponza/Sponza.geom.gltf");
    if !path.exists() {
        return;
    }
    let sponza = scene::load(&path, &LoadOptions::default()).unwrap();
    let corners: Vec<[Vec3; 3]> = (0..sponza.triangle_count() as u32).map(|i| sponza.triangle(i)).collect();
    let camera = sponza.default_camera();
    for copies in [1, 2] {
        let mut scene = if copies == 1 { sponza.clone() } else { Scene::from_triangles(&corners.repeat(copies)) };
        let grid = Grid::build(&scene, &GridOptions { dims: Some([1, 1, 1]), ..GridOptions::default() }).unwrap();
        let probe = CpuTracer::new(&scene, &grid);
        let light = scene.default_light(&camera, |a, b| probe.segment_clear(a, b));
        scene.lights.push(light);
        let settings = RenderSettings { width: 4, height: 4, aovs: ALL_AOVS, ..Default::default() };
        let frame = camera.frame(4, 4).unwrap();
        let options = GpuOptions::default();
        let mut tracer = GpuTracer::new(&ctx.device, &ctx.queue, &scene, &grid, options).unwrap();
        let what = format!("Sponza x{copies} in one cell");
        let gpu = tracer.render(&frame, &settings, &|_| {}).unwrap();
        let dispatches = tracer.timings().advance_dispatches;
        println!("{what}: {dispatches} advance dispatches of {} iterations", options.budget);
        // Every primary ray alone tests all the cell's triangles: more than one budget's worth.
        let per_ray = (copies * sponza.triangle_count()) as u32;
        assert!(dispatches > per_ray / options.budget, "{what}: {dispatches} dispatches cannot have done it");
        // Single rays, so the counters can be compared with the GPU's.
        let cpu = CpuTracer::new(&scene, &grid).with_packets(false).render(&frame, &settings, &|_| {});
        assert_parity(&what, &cpu, &gpu);
        assert_eq!((cpu.primary, cpu.shadow), (gpu.primary, gpu.shadow), "{what}: counters");
    }
}

/// "Teapot in a stadium" made denser: each triangle of the committed scene's teapot (the
/// triangles near the origin) split into 9 (3 x 3 by barycentric thirds), for 146k teapot
/// triangles at the centre of a stadium about 1,000 times its size, at the default grid
/// density. Most of the teapot falls in a handful of cells, so a ray through them tests
/// tens of thousands of triangles (the old per-invocation kernel refused 624 pixels of the
/// 81,932-triangle version). Its primitive ids must equal the CPU's.
#[test]
fn a_dense_teapot_in_a_stadium_renders_with_the_cpus_primitive_ids() {
    let Some(ctx) = context() else { return };
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/teapot-stadium.glb");
    let original = scene::load(&path, &LoadOptions::default()).unwrap();
    let near = |p: Vec3| p.abs().max_element() < 5.0;
    let mut corners = Vec::new();
    let mut teapot = 0;
    for i in 0..original.triangle_count() as u32 {
        let [a, b, c] = original.triangle(i);
        if !(near(a) && near(b) && near(c)) {
            corners.push([a, b, c]);
            continue;
        }
        // Barycentric grid of thirds: 9 sub-triangles covering the triangle.
        let at = |i: f32, j: f32| a + (b - a) * (i / 3.0) + (c - a) * (j / 3.0);
        for i in 0..3 {
            for j in 0..3 - i {
                let (fi, fj) = (i as f32, j as f32);
                corners.push([at(fi, fj), at(fi + 1.0, fj), at(fi, fj + 1.0)]);
                if i + j < 2 {
                    corners.push([at(fi + 1.0, fj), at(fi + 1.0, fj + 1.0), at(fi, fj + 1.0)]);
                }
                teapot += 1 + (i + j < 2) as usize;
            }
        }
    }
    let mut scene = Scene::from_triangles(&corners);
    scene.lights = original.lights.clone();
    let grid = Grid::build(&scene, &GridOptions::default()).unwrap();
    let largest = (0..grid.cell_count() as usize).map(|c| grid.cell(c).len()).max().unwrap();
    println!(
        "{} triangles ({teapot} teapot), grid {:?}, largest cell {largest} triangles",
        scene.triangle_count(),
        grid.dims
    );
    assert!(teapot >= 81_932 && largest > 20_000, "not the worst case it is meant to be");
    let camera = original.cameras[0];
    let settings = RenderSettings { width: 64, height: 36, aovs: ALL_AOVS, ..Default::default() };
    let frame = camera.frame(settings.width, settings.height).unwrap();
    let cpu = CpuTracer::new(&scene, &grid).render(&frame, &settings, &|_| {});
    let mut tracer = GpuTracer::new(&ctx.device, &ctx.queue, &scene, &grid, GpuOptions::default()).unwrap();
    let gpu = tracer.render(&frame, &settings, &|_| {}).unwrap();
    println!("{} advance dispatches", tracer.timings().advance_dispatches);
    assert_eq!(cpu.prim, gpu.prim, "primitive ids");
    assert_parity("dense teapot in a stadium", &cpu, &gpu);
    // The two-level grid, the GPU's default, gives the teapot its own fine cells.
    let two_level = TwoLevelGrid::build(&scene, &TwoLevelOptions::default()).unwrap();
    let mut tracer = GpuTracer::new(&ctx.device, &ctx.queue, &scene, &two_level, GpuOptions::default()).unwrap();
    let gpu = tracer.render(&frame, &settings, &|_| {}).unwrap();
    println!("two-level: {} advance dispatches", tracer.timings().advance_dispatches);
    assert_eq!(cpu.prim, gpu.prim, "two-level: primitive ids");
    assert_parity("dense teapot in a stadium, two-level", &cpu, &gpu);
}
