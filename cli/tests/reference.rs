//! The f64 reference renderer (`--reference`): depth exact to f32 rounding where the f32 tracer
//! is off by ulps, and the same image as the CPU tracer otherwise.

use glam::Vec3;
use gridtrace::camera::Camera;
use gridtrace::grid::{Grid, GridOptions};
use gridtrace::render::{AovSet, CpuTracer, ReferenceTracer, RenderSettings};
use gridtrace::scene::{self, LoadOptions, Scene};
use gridtrace_cli::metrics;

fn ulps(a: f32, b: f32) -> u32 {
    (a.to_bits() as i64 - b.to_bits() as i64).unsigned_abs() as u32
}

/// A wall 1e6 away, seen obliquely: the reference's depth is the analytic distance rounded to
/// f32 on every pixel.
#[test]
fn reference_depth_is_exact_to_f32_rounding_far_away() {
    let z = -1.0e6f32 - 0.37;
    let s = 4.0e6f32;
    let scene = Scene::from_triangles(&[
        [Vec3::new(-s, -s, z), Vec3::new(s, -s, z), Vec3::new(s, s, z)],
        [Vec3::new(-s, -s, z), Vec3::new(s, s, z), Vec3::new(-s, s, z)],
    ]);
    let grid = Grid::build(&scene, &GridOptions::default()).unwrap();
    let camera = Camera { eye: Vec3::new(0.3, -0.2, 0.1), target: Vec3::new(3e5, 2e5, z), up: Vec3::Y, yfov: 1.0 };
    let settings = RenderSettings {
        width: 48,
        height: 32,
        aovs: AovSet { depth: true, ..Default::default() },
        ..Default::default()
    };
    let frame = camera.frame(48, 32).unwrap();
    let reference = ReferenceTracer::new(&scene, &grid).render(&frame, &settings, &|_| {});
    let cpu = CpuTracer::new(&scene, &grid).render(&frame, &settings, &|_| {});
    let (rd, cd) = (reference.depth.unwrap(), cpu.depth.unwrap());
    let (mut worst_ref, mut worst_f32) = (0, 0);
    for y in 0..32 {
        for x in 0..48 {
            // CameraFrame::ray in f64, and the plane's distance along it.
            let sx = (2.0 * (x as f64 + 0.5) / 48.0 - 1.0) * frame.scale_x as f64;
            let sy = (1.0 - 2.0 * (y as f64 + 0.5) / 32.0) * frame.scale_y as f64;
            let d = (frame.forward.as_dvec3() + frame.right.as_dvec3() * sx + frame.up.as_dvec3() * sy).normalize();
            let t = (z as f64 - frame.eye.z as f64) / d.z;
            let want = t as f32;
            worst_ref = worst_ref.max(ulps(rd[y * 48 + x], want));
            worst_f32 = worst_f32.max(ulps(cd[y * 48 + x], want));
        }
    }
    println!("depth 1e6 away: reference within {worst_ref} ulp of exact, f32 tracer within {worst_f32} ulp");
    assert!(worst_ref <= 1, "reference depth off by {worst_ref} ulp");
}

/// On an ordinary scene the reference renders what the CPU tracer renders, samples and all.
#[test]
fn reference_agrees_with_the_cpu_tracer() {
    let path = std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/..")).join("scenes/cornell-box.gltf");
    let scene = scene::load(&path, &LoadOptions::default()).unwrap();
    let grid = Grid::build(&scene, &GridOptions::default()).unwrap();
    let settings = RenderSettings {
        width: 48,
        height: 48,
        spp: 4,
        aovs: AovSet { prim: true, visibility: true, ..Default::default() },
        ..Default::default()
    };
    let frame = scene.cameras[0].frame(48, 48).unwrap();
    let reference = ReferenceTracer::new(&scene, &grid).render(&frame, &settings, &|_| {});
    let cpu = CpuTracer::new(&scene, &grid).render(&frame, &settings, &|_| {});
    let (rp, cp) = (reference.prim.unwrap(), cpu.prim.unwrap());
    let same = rp.iter().zip(&cp).filter(|(a, b)| a == b).count();
    let c = metrics::compare(48, 48, &reference.color, &cpu.color).unwrap();
    println!("reference vs CPU: prim {same} of {} px, PSNR {:.1} dB, FLIP {:.5}", rp.len(), c.psnr_db, c.flip);
    assert!(same * 100 >= rp.len() * 99, "prim agrees on {same} of {} px", rp.len());
    assert!(c.psnr_db > 40.0, "PSNR {:.1} dB", c.psnr_db);
    assert!(rp.iter().any(|&p| p >= 0.0));
    assert_eq!(reference.primary.rays, cpu.primary.rays, "centre ray plus 4 samples per pixel on both");
}
