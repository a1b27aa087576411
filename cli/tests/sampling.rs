//! Sampling that trades speed for error: adaptive supersampling spends samples where
//! neighbouring pixels disagree, and beats uniform sampling of the same budget against the f64
//! reference; the GPU refines the same pixels the CPU does.

#[path = "../../tests/gpu_common/mod.rs"]
mod gpu_common;

use gpu_common::{assert_parity, context};
use gridtrace::gpu::{GpuOptions, GpuTracer};
use gridtrace::grid::{Grid, GridOptions};
use gridtrace::render::{adaptive, CpuTracer, ReferenceTracer, RenderSettings};
use gridtrace::scene::{self, LoadOptions};
use gridtrace_cli::metrics;

#[test]
fn adaptive_sampling_beats_uniform_sampling_per_sample_and_the_gpu_agrees() {
    let path = std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/..")).join("scenes/cornell-box.gltf");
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

/// Irradiance under the centre of a square emitter against the exact form factor, and a scene
/// without emissive triangles traces exactly what it traced without area lights.
#[test]
fn area_lights_converge_to_the_exact_irradiance_and_cost_nothing_without_emitters() {
    use glam::Vec3;
    use gridtrace::camera::Camera;
    use gridtrace::scene::{Material, Scene};
    let (side, height, radiance) = (1.0f32, 1.0f32, 2.0f32);
    let h = side / 2.0;
    let floor = 50.0;
    let mut scene = Scene::from_triangles(&[
        [Vec3::new(-floor, -floor, 0.0), Vec3::new(floor, -floor, 0.0), Vec3::new(floor, floor, 0.0)],
        [Vec3::new(-floor, -floor, 0.0), Vec3::new(floor, floor, 0.0), Vec3::new(-floor, floor, 0.0)],
        [Vec3::new(-h, -h, height), Vec3::new(h, h, height), Vec3::new(h, -h, height)],
        [Vec3::new(-h, -h, height), Vec3::new(-h, h, height), Vec3::new(h, h, height)],
    ]);
    scene.materials = vec![
        Material { base_color: Vec3::ONE, emissive: Vec3::ZERO },
        Material { base_color: Vec3::ZERO, emissive: Vec3::splat(radiance) },
    ];
    scene.triangle_materials = vec![0, 0, 1, 1];
    let grid = Grid::build(&scene, &GridOptions::default()).unwrap();
    // Looking at the floor point under the emitter's centre from the side.
    let camera = Camera { eye: Vec3::new(3.0, 0.2, 0.4), target: Vec3::ZERO, up: Vec3::Z, yfov: 0.3 };
    let settings = RenderSettings { width: 9, height: 9, ..Default::default() };
    let frame = camera.frame(9, 9).unwrap();
    let tracer = CpuTracer::new(&scene, &grid).with_area_lights(4096);
    assert_eq!(tracer.area_light_triangles(), 2);
    let out = tracer.render(&frame, &settings, &|_| {});
    // Form factor of a rectangle (corner above the point) x 4 quadrants; E = pi L F.
    let corner = |x: f64, y: f64| {
        let (a, b) = ((1.0 + x * x).sqrt(), (1.0 + y * y).sqrt());
        (x / a * (y / a).atan() + y / b * (x / b).atan()) / (2.0 * std::f64::consts::PI)
    };
    let q = (h / height) as f64;
    let e = std::f64::consts::PI * radiance as f64 * 4.0 * corner(q, q);
    // Lambertian albedo 1: outgoing radiance E / pi.
    let want = e / std::f64::consts::PI;
    let got = out.color[4 * 9 + 4].x as f64;
    println!("area light: centre pixel {got:.5}, exact {want:.5} ({:+.2}%)", 100.0 * (got / want - 1.0));
    assert!((got / want - 1.0).abs() < 0.02, "area light estimate {got} against exact {want}");
    let reference = ReferenceTracer::new(&scene, &grid).with_area_lights(4096).render(&frame, &settings, &|_| {});
    let got = reference.color[4 * 9 + 4].x as f64;
    println!("area light, f64 reference: {got:.5} ({:+.2}%)", 100.0 * (got / want - 1.0));
    assert!((got / want - 1.0).abs() < 0.02, "reference area light estimate {got} against exact {want}");

    // No emissive triangle: nothing is built, the same rays are traced.
    scene.triangle_materials = vec![0, 0, 0, 0];
    scene.lights = vec![gridtrace::scene::Light {
        kind: gridtrace::scene::LightKind::Point,
        position: Vec3::new(0.0, 0.0, 3.0),
        direction: -Vec3::Z,
        color: Vec3::ONE,
        intensity: 10.0,
        range: None,
    }];
    let plain = CpuTracer::new(&scene, &grid).render(&frame, &settings, &|_| {});
    let sampled = CpuTracer::new(&scene, &grid).with_area_lights(16);
    assert_eq!(sampled.area_light_triangles(), 0);
    let sampled = sampled.render(&frame, &settings, &|_| {});
    assert_eq!((plain.shadow.rays, plain.color), (sampled.shadow.rays, sampled.color));
}

/// The GPU samples the area light exactly as the CPU does (same hashes, same choices).
#[test]
fn gpu_area_lights_match_the_cpu() {
    let Some(ctx) = context() else { return };
    let root = std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/.."));
    let mut checked = 0;
    for path in
        [root.join("scenes/cornell-box.gltf"), root.join("../shared/models/CornellBox/CornellBox-Original.gltf")]
    {
        if !path.exists() {
            continue;
        }
        let (scene, camera) = gpu_common::prepare(&path);
        let grid = Grid::build(&scene, &GridOptions::default()).unwrap();
        let settings = RenderSettings {
            width: 64,
            height: 64,
            spp: 2,
            aovs: gridtrace::render::AovSet { prim: true, visibility: true, ..Default::default() },
            ..Default::default()
        };
        let frame = camera.frame(64, 64).unwrap();
        let cpu_tracer = CpuTracer::new(&scene, &grid).with_area_lights(4);
        let name = path.file_name().unwrap().to_string_lossy();
        if cpu_tracer.area_light_triangles() == 0 {
            println!("{name}: no emissive triangles");
            continue;
        }
        let cpu = cpu_tracer.render(&frame, &settings, &|_| {});
        let options = GpuOptions { light_samples: 4, ..GpuOptions::default() };
        let mut tracer = GpuTracer::new(&ctx.device, &ctx.queue, &scene, &grid, options).unwrap();
        assert_eq!(tracer.area_light_triangles(), cpu_tracer.area_light_triangles());
        let gpu = tracer.render(&frame, &settings, &|_| {}).unwrap();
        assert_parity(&format!("{name} with area lights"), &cpu, &gpu);
        let rays = (cpu.shadow.rays as f64, gpu.shadow.rays as f64);
        assert!((rays.0 - rays.1).abs() <= 1e-3 * rays.0, "{name}: shadow rays {rays:?}");
        let plain = CpuTracer::new(&scene, &grid).render(&frame, &settings, &|_| {});
        assert!(cpu.shadow.rays > plain.shadow.rays, "{name}: the area light cast no shadow ray");
        checked += 1;
    }
    assert!(checked >= 1, "no scene with emissive triangles");
}
