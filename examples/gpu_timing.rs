//! Times the GPU tracer under different options on one scene (the advance budget, rounds per
//! submit, band size, loop-bounding checks, one kernel against the timed trace/shade pair, the
//! per-ray mailbox, pre-gathered or indexed triangles), each after a warm-up render so shader
//! compilation is not counted; then the same
//! scene without lights, with the kernel specialised on that (`HAS_LIGHTS` off) and with the
//! generic lighting kernel, to measure that a scene pays nothing for lighting it does not use.
//!
//! `cargo run --release --example gpu_timing -- ../shared/models/Sponza/Sponza.geom.gltf 1024 768`

use gridtrace::gpu::{GpuContext, GpuOptions, GpuTracer};
use gridtrace::job::{Backend, JobSettings, Prepared};
use gridtrace::render::CpuTracer;

fn main() -> Result<(), gridtrace::Error> {
    let args: Vec<String> = std::env::args().collect();
    let path = args.get(1).map(String::as_str).unwrap_or("scenes/cornell-box.gltf");
    let width = args.get(2).and_then(|a| a.parse().ok()).unwrap_or(640);
    let height = args.get(3).and_then(|a| a.parse().ok()).unwrap_or(480);
    // The scene as `gridtrace render --gpu` prepares it: its first camera (or one framing it),
    // a default light if it has none, the two-level grid.
    let job = JobSettings { backend: Backend::Gpu, width: Some(width), height: Some(height), ..JobSettings::default() };
    let Prepared { scene, structure, frame, settings, .. } = Prepared::new(path.as_ref(), &job, &|_| {})?;
    let accel = structure.as_accel();
    let cpu = CpuTracer::new(&scene, accel).render(&frame, &settings, &|_| {});
    let rays = (cpu.primary.rays + cpu.shadow.rays) as f64;
    println!("cpu: {:.0} ms, {:.2} Mrays/s", cpu.render_ms, rays / (cpu.render_ms * 1e3));
    let ctx = GpuContext::new(None)?;
    println!("adapter: {}", ctx.describe());
    let base = GpuOptions::default();
    let variants = [
        ("default (budget 8192, 4 rounds per submit)", base),
        ("budget 2048", GpuOptions { budget: 2048, ..base }),
        ("budget 32768", GpuOptions { budget: 32768, ..base }),
        ("1 round per submit", GpuOptions { rounds_per_submit: 1, ..base }),
        ("16 rounds per submit", GpuOptions { rounds_per_submit: 16, ..base }),
        ("bands of 65536 pixels", GpuOptions { max_band_pixels: Some(65536), ..base }),
        ("loop checks on", GpuOptions { loop_bounding: true, ..base }),
        ("trace and shade kernels one after the other, timed", GpuOptions { phase_timing: true, ..base }),
        ("mailbox on", GpuOptions { mailbox: true, ..base }),
        ("indexed triangles", GpuOptions { indexed_triangles: true, ..base }),
    ];
    let mut tracers = Vec::new();
    for (name, options) in variants {
        let tracer = GpuTracer::new(&ctx.device, &ctx.queue, &scene, accel, options)?;
        let (bytes, _) = tracer.heap_layout();
        println!(
            "gpu {name}: upload {:.0} ms, scene heap {:.1} MiB",
            tracer.timings().upload_ms,
            bytes as f64 / 1048576.0
        );
        tracers.push((name, tracer, f64::MAX));
    }
    // Interleaved rounds, best of each: the machine's other load hits every variant alike.
    for _ in 0..3 {
        for (_, tracer, best) in &mut tracers {
            *best = best.min(tracer.render(&frame, &settings, &|_| {})?.render_ms);
        }
    }
    for (name, _, best) in &tracers {
        println!("gpu {name}: best render {best:.0} ms, {:.2} Mrays/s", rays / (best * 1e3));
    }

    let mut dark = scene.clone();
    dark.lights.clear();
    let specialised = GpuTracer::new(&ctx.device, &ctx.queue, &dark, accel, base)?;
    let generic = GpuTracer::new(&ctx.device, &ctx.queue, &dark, accel, GpuOptions { generic_lighting: true, ..base })?;
    let mut pair = [
        ("no lights, specialised kernel", specialised, f64::MAX, None),
        ("no lights, generic kernel", generic, f64::MAX, None),
    ];
    for _ in 0..3 {
        for (_, tracer, best, image) in &mut pair {
            let out = tracer.render(&frame, &settings, &|_| {})?;
            *best = best.min(out.render_ms);
            *image = Some(out.color);
        }
    }
    assert_eq!(pair[0].3, pair[1].3, "the specialisation must not change the image");
    for (name, _, best, _) in &pair {
        println!("gpu {name}: best render {best:.0} ms");
    }
    Ok(())
}
