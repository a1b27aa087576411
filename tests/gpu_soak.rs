//! A soak of the embedding API: many frames with a moving camera rendered into the caller's
//! own texture on the caller's device (the GpuContext's here, used as an application would),
//! with the process's resident memory and the device's live buffers (wgpu's internal counters)
//! sampled as it goes. Both must stay flat: nothing the tracer allocates per frame may
//! accumulate. `GRIDTRACE_SOAK_FRAMES` sets the frame count
//! (default 300; docs/robustness.md has a 1,000-frame run).

mod gpu_common;

use gpu_common::context;
use gridtrace::camera::Camera;
use gridtrace::gpu::{GpuOptions, GpuTracer};
use gridtrace::grid::{Grid, GridOptions};
use gridtrace::scene::{self, LoadOptions};

/// The device's live buffers and their bytes (wgpu's `counters` feature).
fn gpu_buffers(device: &wgpu::Device) -> (isize, isize) {
    let hal = device.get_internal_counters().hal;
    (hal.buffers.read(), hal.buffer_memory.read())
}

/// Resident set size of this process, bytes (Linux `/proc/self/statm`).
fn resident_bytes() -> Option<u64> {
    let statm = std::fs::read_to_string("/proc/self/statm").ok()?;
    let pages: u64 = statm.split_whitespace().nth(1)?.parse().ok()?;
    Some(pages * 4096)
}

#[test]
fn many_frames_into_the_callers_texture_keep_memory_flat() {
    let Some(ctx) = context() else { return };
    let frames: u32 = std::env::var("GRIDTRACE_SOAK_FRAMES").ok().and_then(|v| v.parse().ok()).unwrap_or(300);
    assert!(frames >= 100, "the soak samples memory at frame 100");
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/cornell-box.gltf");
    let scene = scene::load(&path, &LoadOptions::default()).unwrap();
    let grid = Grid::build(&scene, &GridOptions::default()).unwrap();
    let base = scene.cameras.first().copied().unwrap_or_else(|| scene.default_camera());
    let mut tracer = GpuTracer::new(&ctx.device, &ctx.queue, &scene, &grid, GpuOptions::default()).unwrap();
    let (w, h) = (64, 48);
    let texture = ctx.device.create_texture(&wgpu::TextureDescriptor {
        label: Some("caller's texture"),
        size: wgpu::Extent3d { width: w, height: h, depth_or_array_layers: 1 },
        mip_level_count: 1,
        sample_count: 1,
        dimension: wgpu::TextureDimension::D2,
        format: wgpu::TextureFormat::Rgba16Float,
        usage: wgpu::TextureUsages::STORAGE_BINDING | wgpu::TextureUsages::COPY_SRC,
        view_formats: &[],
    });
    let mut samples = Vec::new();
    let start = std::time::Instant::now();
    for frame in 1..=frames {
        let angle = 0.5 * (frame as f32 / frames as f32 - 0.5);
        let offset = base.eye - base.target;
        let eye = base.target
            + glam::Vec3::new(
                offset.x * angle.cos() + offset.z * angle.sin(),
                offset.y,
                -offset.x * angle.sin() + offset.z * angle.cos(),
            );
        let camera = Camera { eye, ..base };
        tracer.render_to_texture(&camera.frame(w, h).unwrap(), &texture).unwrap();
        let sampled = [1, 10, 100, frames].contains(&frame);
        if frame % 10 == 0 || sampled {
            // Let the queue drain now and then, as a presenting application's swapchain would
            // (and before each sample, so buffers a finished frame dropped are gone).
            let wait =
                wgpu::PollType::Wait { submission_index: None, timeout: Some(std::time::Duration::from_secs(60)) };
            ctx.device.poll(wait).unwrap();
        }
        if sampled {
            samples.push((frame, resident_bytes().unwrap_or(0), gpu_buffers(&ctx.device)));
        }
    }
    let mib = |b: u64| b as f64 / 1048576.0;
    let line: Vec<String> = samples
        .iter()
        .map(|(f, b, (n, bytes))| {
            format!("frame {f}: {:.1} MiB resident, {n} GPU buffers of {:.2} MiB", mib(*b), mib(*bytes as u64))
        })
        .collect();
    println!("{frames} frames of {w}x{h} in {:.1} s; {}", start.elapsed().as_secs_f64(), line.join("; "));
    let at = |f: u32| samples.iter().find(|s| s.0 == f).map_or(0, |s| s.1);
    let buffers_at = |f: u32| samples.iter().find(|s| s.0 == f).map_or((0, 0), |s| s.2);
    // The counters count: the tracer's own buffers are live from the first frame on.
    assert!(buffers_at(1).0 > 0 && buffers_at(1).1 > 0, "wgpu's counters see no buffers: {:?}", buffers_at(1));
    // A frame may make and drop buffers, but none may outlive it: after warm-up the device
    // holds exactly as many buffers, of exactly as many bytes, at the last frame as at frame 100.
    assert_eq!(buffers_at(frames), buffers_at(100), "live GPU buffers (count, bytes) at frame {frames} vs frame 100");
    if resident_bytes().is_some() {
        // After warm-up (by frame 100 pipelines are built and buffers made), growth must stay
        // within allocator noise, 8 MiB, while a leak of one 64x48 float image per frame
        // (48 KiB) would add 9 MiB over 200 frames.
        let growth = at(frames).saturating_sub(at(100));
        assert!(growth < 8 << 20, "resident memory grew {:.1} MiB from frame 100 to {frames}", mib(growth));
    }
}

/// A queue that does not finish in time gives an error naming the wait, never a hang: a render
/// of the README's Cornell box (nine lights, 640 x 640) on a tracer whose wait is 1 ms. Then a
/// lost device (destroyed under the tracer, as a driver reset would leave it) gives an error too.
#[test]
fn a_queue_that_times_out_and_a_lost_device_are_errors_not_hangs() {
    let Some(ctx) = context() else { return };
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/cornell-box.gltf");
    let scene = scene::load(&path, &LoadOptions::default()).unwrap();
    let grid = Grid::build(&scene, &GridOptions::default()).unwrap();
    let camera = scene.cameras.first().copied().unwrap_or_else(|| scene.default_camera());
    let settings = gridtrace::render::RenderSettings { width: 640, height: 640, ..Default::default() };
    let frame = camera.frame(settings.width, settings.height).unwrap();
    let one_line = |e: gridtrace::Error| {
        let text = e.to_string();
        assert!(!text.contains('\n'), "{text}");
        text
    };
    let options = GpuOptions { timeout: std::time::Duration::from_millis(1), ..GpuOptions::default() };
    let started = std::time::Instant::now();
    let mut tracer = GpuTracer::new(&ctx.device, &ctx.queue, &scene, &grid, options).unwrap();
    let err = tracer.render(&frame, &settings, &|_| {}).expect_err("a 1 ms wait cannot see this frame through");
    let text = one_line(err);
    assert!(text.contains("did not finish") || text.contains("never completed"), "{text}");
    drop(tracer);
    // A tracer on a device that is then lost.
    let mut tracer = GpuTracer::new(&ctx.device, &ctx.queue, &scene, &grid, GpuOptions::default()).unwrap();
    ctx.device.destroy();
    let err = tracer.render(&frame, &settings, &|_| {}).expect_err("a lost device renders nothing");
    let text = one_line(err);
    println!("lost device: {text}");
    assert!(text.contains("lost") || text.contains("destroyed") || text.contains("invalid"), "{text}");
    assert!(started.elapsed().as_secs() < 100, "the errors took {:?}", started.elapsed());
}
