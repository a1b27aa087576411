//! Sampling that trades speed for error: adaptive supersampling spends samples where
//! neighbouring pixels disagree, and beats uniform sampling of the same budget against the f64
//! reference; the GPU refines the same pixels the CPU does.

mod gpu_common;

use gpu_common::{assert_parity, context};
use gridtrace::gpu::{GpuOptions, GpuTracer};
use gridtrace::grid::{Grid, GridOptions};
use gridtrace::metrics;
use gridtrace::render::{adaptive, CpuTracer, ReferenceTracer, RenderSettings};
use gridtrace::scene::{self, LoadOptions};

#[test]
fn adaptive_sampling_beats_uniform_sampling_per_sample_and_the_gpu_agrees() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/cornell-box.gltf");
    let scene = scene::load(&path, &LoadOptions::default()).unwrap();
    let grid = Grid::build(&scene, &GridOptions::default()).unwrap();
    let (w, h) = (96, 96);
    let frame = scene.cameras[0].frame(w, h).unwrap();
    let at = |spp: u32| RenderSettings { width: w, height: h, spp, ..Default::default() };
    let reference = ReferenceTracer::new(&scene, &grid).render(&frame, &at(64), &|_| {});
    let cpu = CpuTracer::new(&scene, &grid);
    let error = |color: &[glam::Vec3]| metrics::compare(w, h, &reference.color, color).unwrap();

    let (image, report) = adaptive::render(&mut &cpu, &frame, &at(16), 0.03).unwrap();
    let uniform_first = cpu.render(&frame, &at(report.first_spp), &|_| {});
    let uniform_full = cpu.render(&frame, &at(16), &|_| {});
    let (ea, e4, e16) = (error(&image.color), error(&uniform_first.color), error(&uniform_full.color));
    let uniform_samples = (w * h * 16) as u64;
    println!(
        "adaptive 0.03: {} of {} px refined, {} samples (uniform 16: {uniform_samples}); RMSE {:.4} (uniform {}: {:.4}, uniform 16: {:.4})",
        report.refined_pixels,
        w * h,
        report.samples,
        ea.rmse,
        report.first_spp,
        e4.rmse,
        e16.rmse
    );
    assert!(report.refined_pixels > 0 && report.refined_pixels < (w * h) as u64 / 2);
    assert_eq!(image.primary.rays, report.samples, "one camera ray per sample");
    assert!(report.samples * 4 < uniform_samples * 3, "adaptive took {} samples", report.samples);
    assert!(ea.rmse < 0.6 * e4.rmse, "adaptive RMSE {:.4} against the first pass's {:.4}", ea.rmse, e4.rmse);
    assert!(ea.rmse < 1.1 * e16.rmse, "adaptive RMSE {:.4} against uniform 16's {:.4}", ea.rmse, e16.rmse);
    assert!(adaptive::render(&mut &cpu, &frame, &at(2), 0.02).is_err(), "spp 2 leaves nothing to adapt");

    let Some(ctx) = context() else { return };
    let mut tracer = GpuTracer::new(&ctx.device, &ctx.queue, &scene, &grid, GpuOptions::default()).unwrap();
    let (gpu_image, gpu_report) = adaptive::render(&mut tracer, &frame, &at(16), 0.03).unwrap();
    let refined = (report.refined_pixels as f64, gpu_report.refined_pixels as f64);
    assert!((refined.0 - refined.1).abs() <= 0.01 * refined.0, "refined pixels CPU {} GPU {}", refined.0, refined.1);
    assert_parity("adaptive cornell-box", &image, &gpu_image);
}
