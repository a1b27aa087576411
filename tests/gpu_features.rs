//! GPU features beyond the single-sample parity test: stratified samples (spp > 1), scenes
//! without lights or normals (specialised away), and camera updates on an uploaded scene.

mod gpu_common;

use glam::Vec3;
use gpu_common::{assert_parity, context};
use gridtrace::camera::Camera;
use gridtrace::gpu::{GpuContext, GpuOptions, GpuTracer};
use gridtrace::grid::{Grid, GridOptions};
use gridtrace::render::{AovSet, CpuTracer, RenderOutput, RenderSettings};
use gridtrace::scene::{self, LoadOptions, Scene};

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
        let settings = RenderSettings { width: 48, height: 32, spp: 5, seed: 0x1234_5678_9abc, aovs, region: None };
        let (cpu, gpu) = both(&ctx, &scene, &camera, &settings);
        println!("spp 5 max color diff {:e}, rays {} / {}", max_diff(&cpu, &gpu), cpu.primary.rays, gpu.primary.rays);
        let p = assert_parity("many-nodes spp 5", &cpu, &gpu);
        // The jittered sum, divided by spp as on the CPU: close in linear terms on most pixels.
        let close = cpu.color.iter().zip(&gpu.color).filter(|(a, b)| (**a - **b).abs().max_element() <= 1e-5).count();
        assert!(close * 1000 >= p.pixels * 999, "only {close} of {} px within 1e-5", p.pixels);
    }
}

#[test]
fn scene_without_lights_or_normals_shows_only_emission() {
    let Some(ctx) = context() else { return };
    let (scene, camera) = gpu_common::emissive_only_scene();
    let settings = RenderSettings {
        width: 40,
        height: 30,
        aovs: AovSet { depth: true, prim: true, visibility: true },
        ..Default::default()
    };
    let (cpu, gpu) = both(&ctx, &scene, &camera, &settings);
    assert_parity("emission only", &cpu, &gpu);
    // No lighting arithmetic at all: every pixel is a material's emission or black, exactly.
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
        assert_parity(&format!("cornell-box frame {step}"), &cpu.render(&frame, &settings, &|_| {}), &gpu);
    }
}

/// IEEE half to f32 (normal and zero values; the test image has no denormals that matter).
fn f16_to_f32(h: u16) -> f32 {
    let (sign, exp, man) = ((h >> 15) as u32, ((h >> 10) & 0x1f) as u32, (h & 0x3ff) as u32);
    let bits = match exp {
        0 => return if sign == 1 { -0.0 } else { 0.0 } + (man as f32) * 2f32.powi(-24),
        31 => (sign << 31) | 0x7f80_0000 | (man << 13),
        _ => (sign << 31) | ((exp + 112) << 23) | (man << 13),
    };
    f32::from_bits(bits)
}

/// Renders `scene` into a new texture of `format` and reads it back: `bytes_per_texel` bytes
/// per pixel, rows of `row` bytes.
fn render_into_texture(
    ctx: &GpuContext,
    tracer: &mut GpuTracer,
    frame: &gridtrace::camera::CameraFrame,
    format: wgpu::TextureFormat,
    bytes_per_texel: u32,
) -> (Vec<u8>, usize) {
    let (w, h) = (frame.width, frame.height);
    let texture = ctx.device.create_texture(&wgpu::TextureDescriptor {
        label: None,
        size: wgpu::Extent3d { width: w, height: h, depth_or_array_layers: 1 },
        mip_level_count: 1,
        sample_count: 1,
        dimension: wgpu::TextureDimension::D2,
        format,
        usage: wgpu::TextureUsages::STORAGE_BINDING | wgpu::TextureUsages::COPY_SRC,
        view_formats: &[],
    });
    tracer.render_to_texture(frame, &texture).unwrap();
    let row = (w * bytes_per_texel).next_multiple_of(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT);
    let buffer = ctx.device.create_buffer(&wgpu::BufferDescriptor {
        label: None,
        size: (row * h) as u64,
        usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    let mut encoder = ctx.device.create_command_encoder(&Default::default());
    let layout = wgpu::TexelCopyBufferLayout { offset: 0, bytes_per_row: Some(row), rows_per_image: None };
    encoder.copy_texture_to_buffer(
        texture.as_image_copy(),
        wgpu::TexelCopyBufferInfo { buffer: &buffer, layout },
        texture.size(),
    );
    ctx.queue.submit([encoder.finish()]);
    buffer.slice(..).map_async(wgpu::MapMode::Read, |r| r.unwrap());
    let wait = wgpu::PollType::Wait { submission_index: None, timeout: Some(std::time::Duration::from_secs(60)) };
    ctx.device.poll(wait).unwrap();
    let bytes = buffer.slice(..).get_mapped_range().unwrap().to_vec();
    (bytes, row as usize)
}

#[test]
fn render_to_texture_matches_the_cpu_in_both_formats() {
    let Some(ctx) = context() else { return };
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/cornell-box.gltf");
    if !path.exists() {
        return;
    }
    let (w, h) = (40u32, 30u32);
    let scene = scene::load(&path, &LoadOptions::default()).unwrap();
    let grid = Grid::build(&scene, &GridOptions::default()).unwrap();
    let frame = scene.cameras[0].frame(w, h).unwrap();
    let cpu = CpuTracer::new(&scene, &grid).render(
        &frame,
        &RenderSettings { width: w, height: h, ..Default::default() },
        &|_| {},
    );
    let mut tracer = GpuTracer::new(&ctx.device, &ctx.queue, &scene, &grid, GpuOptions::default()).unwrap();

    // Rgba16Float: linear radiance within half precision.
    let (bytes, row) = render_into_texture(&ctx, &mut tracer, &frame, wgpu::TextureFormat::Rgba16Float, 8);
    let mut worst = 0.0f32;
    for y in 0..h as usize {
        for x in 0..w as usize {
            let at = |c: usize| {
                let o = y * row + x * 8 + 2 * c;
                f16_to_f32(u16::from_le_bytes([bytes[o], bytes[o + 1]]))
            };
            assert_eq!(at(3), 1.0, "pixel ({x}, {y}) marked untrusted");
            let want = cpu.color[y * w as usize + x];
            for (c, v) in [want.x, want.y, want.z].into_iter().enumerate() {
                worst = worst.max((at(c) - v).abs() / v.abs().max(1e-3));
            }
        }
    }
    println!("render_to_texture Rgba16Float: worst relative difference {worst:.2e}");
    assert!(worst < 2e-3, "texture differs from the CPU image by {worst:.2e} relative");

    // Rgba8Unorm: sRGB-encoded like the CPU's PNG bytes.
    let (bytes, row) = render_into_texture(&ctx, &mut tracer, &frame, wgpu::TextureFormat::Rgba8Unorm, 4);
    let srgb = gridtrace::output::to_srgb8(&cpu.color);
    let (mut worst, mut lit) = (0u8, 0);
    for y in 0..h as usize {
        for x in 0..w as usize {
            let o = y * row + x * 4;
            assert_eq!(bytes[o + 3], 255, "pixel ({x}, {y}) marked untrusted");
            for c in 0..3 {
                let want = srgb[3 * (y * w as usize + x) + c];
                worst = worst.max(bytes[o + c].abs_diff(want));
                lit += (want > 32) as usize;
            }
        }
    }
    println!("render_to_texture Rgba8Unorm: worst difference {worst}/255 from the CPU's sRGB bytes");
    assert!(worst <= 1, "Rgba8Unorm texture differs from the CPU's sRGB bytes by {worst}/255");
    assert!(lit > 0, "an image with nothing bright proves nothing about the encoding");

    let depth = ctx.device.create_texture(&wgpu::TextureDescriptor {
        label: None,
        size: wgpu::Extent3d { width: w, height: h, depth_or_array_layers: 1 },
        mip_level_count: 1,
        sample_count: 1,
        dimension: wgpu::TextureDimension::D2,
        format: wgpu::TextureFormat::R32Float,
        usage: wgpu::TextureUsages::STORAGE_BINDING,
        view_formats: &[],
    });
    let e = tracer.render_to_texture(&frame, &depth).unwrap_err().to_string();
    assert!(e.contains("Rgba16Float or Rgba8Unorm"), "{e}");
}

/// Every scene of `scenes/` and every shared model that is present, with a camera and a light.
fn every_scene() -> Vec<(String, Scene, Camera)> {
    gpu_common::scene_paths()
        .into_iter()
        .map(|path| {
            let (scene, camera) = gpu_common::prepare(&path);
            (path.file_name().unwrap().to_string_lossy().into_owned(), scene, camera)
        })
        .collect()
}

/// Hashed cell storage on the GPU: the same image as dense storage bit for bit, on every scene
/// and shared model, and the CPU's image within the parity thresholds.
#[test]
fn hashed_cell_storage_matches_dense_and_the_cpu() {
    let Some(ctx) = context() else { return };
    let settings = RenderSettings {
        width: 48,
        height: 32,
        aovs: AovSet { depth: true, prim: true, visibility: true },
        ..Default::default()
    };
    let scenes = every_scene();
    assert!(scenes.len() >= 3, "only {} scenes found", scenes.len());
    for (name, scene, camera) in &scenes {
        let dense = Grid::build(scene, &GridOptions::default()).unwrap();
        let options = GridOptions { storage: gridtrace::grid::Storage::Hashed, ..GridOptions::default() };
        let hashed = Grid::build(scene, &options).unwrap();
        assert!(hashed.hashed.is_some());
        let frame = camera.frame(48, 32).unwrap();
        let gpu_render = |grid: &Grid| {
            let mut t = GpuTracer::new(&ctx.device, &ctx.queue, scene, grid, GpuOptions::default()).unwrap();
            t.render(&frame, &settings, &|_| {}).unwrap()
        };
        let (gpu_dense, gpu) = (gpu_render(&dense), gpu_render(&hashed));
        assert!(
            gpu.color == gpu_dense.color
                && gpu.prim == gpu_dense.prim
                && gpu.depth == gpu_dense.depth
                && gpu.visibility == gpu_dense.visibility,
            "{name}: hashed and dense GPU images differ"
        );
        assert_eq!(gpu.primary.cells, gpu_dense.primary.cells, "{name}: cells walked");
        // Single rays: the counters are compared with the GPU's, which traces one ray at a time.
        let cpu = CpuTracer::new(scene, &hashed).with_packets(false).render(&frame, &settings, &|_| {});
        assert_parity(&format!("{name} hashed"), &cpu, &gpu);
        // Cells walked agree (to the rare ray an ulp sends another way); tests do not have to
        // (the CPU's mailbox skips repeated ones).
        let cells = (cpu.primary.cells as f64, gpu.primary.cells as f64);
        assert!((cells.0 - cells.1).abs() <= 1e-3 * cells.0, "{name}: cells {cells:?}");
    }
}

#[test]
fn the_generic_lighting_kernel_renders_an_unlit_scene_identically() {
    let Some(ctx) = context() else { return };
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/many-nodes.gltf");
    let mut scene = scene::load(&path, &LoadOptions::default()).unwrap();
    scene.lights.clear();
    let camera = scene.cameras[0];
    let grid = Grid::build(&scene, &GridOptions::default()).unwrap();
    let settings = RenderSettings {
        width: 48,
        height: 32,
        aovs: AovSet { prim: true, ..Default::default() },
        ..Default::default()
    };
    let frame = camera.frame(settings.width, settings.height).unwrap();
    let render = |options: GpuOptions| {
        let mut t = GpuTracer::new(&ctx.device, &ctx.queue, &scene, &grid, options).unwrap();
        t.render(&frame, &settings, &|_| {}).unwrap()
    };
    let specialised = render(GpuOptions::default());
    let generic = render(GpuOptions { generic_lighting: true, ..GpuOptions::default() });
    assert_eq!(specialised.color, generic.color);
    assert_eq!(specialised.prim, generic.prim);
    assert_eq!(specialised.shadow.rays, 0);
    assert!(specialised.prim.as_ref().unwrap().iter().any(|&p| p >= 0.0));
}

/// The GPU mailbox (`GpuOptions::mailbox`) skips repeated tests only: on every scene of
/// `scenes/` and every shared model, the image and AOVs are bit-identical with it on and off,
/// tests saved plus tests run equal the tests without it, and it saves what the CPU's saves.
#[test]
fn the_gpu_mailbox_changes_no_pixel_and_saves_what_the_cpu_saves() {
    let Some(ctx) = context() else { return };
    let mut checked = 0;
    for (name, scene, camera) in &every_scene() {
        let grid = Grid::build(scene, &GridOptions::default()).unwrap();
        let settings = RenderSettings {
            width: 64,
            height: 48,
            aovs: AovSet { depth: true, prim: true, visibility: true },
            ..Default::default()
        };
        let frame = camera.frame(64, 48).unwrap();
        let render = |mailbox: bool| {
            let options = GpuOptions { mailbox, ..GpuOptions::default() };
            GpuTracer::new(&ctx.device, &ctx.queue, scene, &grid, options).unwrap().render(&frame, &settings, &|_| {})
        };
        let (on, off) = (render(true).unwrap(), render(false).unwrap());
        let same =
            (&on.color, &on.prim, &on.depth, &on.visibility) == (&off.color, &off.prim, &off.depth, &off.visibility);
        assert!(same, "{name}: the GPU mailbox changed the image");
        for (kind, a, b) in [("primary", &on.primary, &off.primary), ("shadow", &on.shadow, &off.shadow)] {
            assert_eq!(off.primary.mailbox_skips + off.shadow.mailbox_skips, 0, "{name}: skips with the mailbox off");
            assert_eq!(a.tests + a.mailbox_skips, b.tests, "{name} {kind}: tests run + skipped != tests without");
        }
        let cpu =
            CpuTracer::new(scene, &grid).with_packets(false).with_mailbox(true).render(&frame, &settings, &|_| {});
        let (c, g) = (cpu.primary.mailbox_skips as f64, on.primary.mailbox_skips as f64);
        println!(
            "{name}: primary tests {} -> {} with the mailbox (CPU skips {c}, GPU {g})",
            off.primary.tests, on.primary.tests
        );
        assert!((c - g).abs() <= 1e-3 * c.max(1.0), "{name}: CPU mailbox skips {c}, GPU {g}");
        checked += 1;
    }
    assert!(checked >= 3, "only {checked} scenes found");
}

/// Indexed triangles (index triples into one vertex array) read the same corners as the
/// pre-gathered layout: the same image bit for bit, in less heap memory.
#[test]
fn indexed_triangles_render_the_same_image_in_less_memory() {
    let Some(ctx) = context() else { return };
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut checked = 0;
    for path in [root.join("scenes/many-nodes.gltf"), root.join("../shared/models/StanfordBunny/stanford-bunny.gltf")] {
        if !path.exists() {
            continue;
        }
        let mut scene = scene::load(&path, &LoadOptions::default()).unwrap();
        let grid = Grid::build(&scene, &GridOptions::default()).unwrap();
        let camera = scene.cameras.first().copied().unwrap_or_else(|| scene.default_camera());
        if scene.lights.is_empty() {
            let probe = CpuTracer::new(&scene, &grid);
            let light = scene.default_light(&camera, |a, b| probe.segment_clear(a, b));
            scene.lights.push(light);
        }
        let settings = RenderSettings {
            width: 64,
            height: 48,
            aovs: AovSet { depth: true, prim: true, visibility: true },
            ..Default::default()
        };
        let frame = camera.frame(64, 48).unwrap();
        let tracer = |indexed_triangles: bool| {
            let options = GpuOptions { indexed_triangles, ..GpuOptions::default() };
            GpuTracer::new(&ctx.device, &ctx.queue, &scene, &grid, options).unwrap()
        };
        let (mut gathered, mut indexed) = (tracer(false), tracer(true));
        let (a, b) =
            (gathered.render(&frame, &settings, &|_| {}).unwrap(), indexed.render(&frame, &settings, &|_| {}).unwrap());
        let name = path.file_name().unwrap().to_string_lossy();
        assert!(a.color == b.color && a.prim == b.prim && a.depth == b.depth && a.visibility == b.visibility, "{name}");
        assert!(a.prim.as_ref().unwrap().iter().any(|&p| p >= 0.0), "{name}: nothing in view");
        let (ga, ia) = (gathered.heap_layout().0, indexed.heap_layout().0);
        println!("{name}: heap {ga} bytes pre-gathered, {ia} indexed");
        assert!(ia < ga, "{name}: indexed heap {ia} not smaller than {ga}");
        checked += 1;
    }
    assert!(checked >= 1);
}

/// `GpuOptions::counters` off (the command line without `--stats`) compiles the counters out:
/// the same image and AOVs to the bit, counts of zero; on, they are the CPU's.
#[test]
fn counters_compiled_out_leave_the_image_and_are_right_when_asked_for() {
    let Some(ctx) = context() else { return };
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/cornell-box.gltf");
    if !path.exists() {
        return;
    }
    let (scene, camera) = gpu_common::prepare(&path);
    let grid = Grid::build(&scene, &GridOptions::default()).unwrap();
    let aovs = AovSet { depth: true, prim: true, visibility: true };
    let settings = RenderSettings { width: 40, height: 40, spp: 2, aovs, ..Default::default() };
    let frame = camera.frame(settings.width, settings.height).unwrap();
    // Without the mailbox, as the GPU's default: the same tests counted.
    let cpu = CpuTracer::new(&scene, &grid).with_mailbox(false).render(&frame, &settings, &|_| {});
    let render = |counters: bool, phase_timing: bool| {
        let options = GpuOptions { counters, phase_timing, ..GpuOptions::default() };
        let mut tracer = GpuTracer::new(&ctx.device, &ctx.queue, &scene, &grid, options).unwrap();
        tracer.render(&frame, &settings, &|_| {}).unwrap()
    };
    for phase_timing in [false, true] {
        let on = render(true, phase_timing);
        let off = render(false, phase_timing);
        assert!(on.color == off.color && on.depth == off.depth, "phase timing {phase_timing}: images differ");
        assert!(on.prim == off.prim && on.visibility == off.visibility, "phase timing {phase_timing}: AOVs differ");
        assert!(cpu.primary.rays > 0 && cpu.shadow.rays > 0);
        for (what, gpu, cpu) in [("primary", &on.primary, &cpu.primary), ("shadow", &on.shadow, &cpu.shadow)] {
            assert_eq!((gpu.rays, gpu.cells, gpu.tests), (cpu.rays, cpu.cells, cpu.tests), "{what} counters");
        }
        let zero = gridtrace::grid::TraversalCounters::default();
        assert!(off.primary == zero && off.shadow == zero, "counters off: {:?} {:?}", off.primary, off.shadow);
    }
}

/// A command the device rejects (here a dispatch larger than any device allows, through the
/// test hook) ends the render with one line of error, not a panic, and the tracer renders
/// normally afterwards.
#[test]
fn a_rejected_dispatch_is_one_line_of_error_and_the_tracer_recovers() {
    let Some(ctx) = context() else { return };
    let (scene, camera) = gpu_common::emissive_only_scene();
    let grid = Grid::build(&scene, &GridOptions::default()).unwrap();
    let settings = RenderSettings { width: 16, height: 16, ..Default::default() };
    let frame = camera.frame(settings.width, settings.height).unwrap();
    let mut tracer = GpuTracer::new(&ctx.device, &ctx.queue, &scene, &grid, GpuOptions::default()).unwrap();
    let good = tracer.render(&frame, &settings, &|_| {}).unwrap();
    tracer.inject_fault_for_test();
    match tracer.render(&frame, &settings, &|_| {}) {
        Err(gridtrace::Error::Gpu(message)) => {
            assert!(!message.contains('\n') && message.contains("rejected"), "{message}");
        }
        Err(other) => panic!("expected a GPU error, got {other}"),
        Ok(_) => panic!("a rejected dispatch must not give an image"),
    }
    let again = tracer.render(&frame, &settings, &|_| {}).unwrap();
    assert!(again.color == good.color, "the tracer renders as before after the error");
    assert_eq!(ctx.fault(), None, "the tracer's own scopes caught the error");
}
