//! Indirect light (`--bounces N`, path tracing): the white furnace converges to its geometric
//! series with and without next-event estimation on the emitters on the CPU and the GPU, the f64
//! reference agrees, the README's Cornell box loses its black faces on both, and bad settings
//! are one line of error.

#[path = "../../tests/common/mod.rs"]
mod common;

use std::path::Path;
use std::process::Command;

use glam::Vec3;
use gridtrace::camera::Camera;
use gridtrace::gpu::{GpuOptions, GpuTracer};
use gridtrace::grid::{Grid, GridOptions};
use gridtrace::render::{CpuTracer, ReferenceTracer, RenderSettings};
use gridtrace::scene::{self, LoadOptions};

const ALBEDO: f32 = 0.5;
const EMISSION: f32 = 0.25;

/// A closed unit cube (12 triangles) of albedo [`ALBEDO`] emitting [`EMISSION`] everywhere.
fn furnace(dir: &Path) -> std::path::PathBuf {
    let p = [
        [0.0, 0.0, 0.0],
        [1.0, 0.0, 0.0],
        [1.0, 1.0, 0.0],
        [0.0, 1.0, 0.0],
        [0.0, 0.0, 1.0],
        [1.0, 0.0, 1.0],
        [1.0, 1.0, 1.0],
        [0.0, 1.0, 1.0],
    ];
    let faces: [[u32; 4]; 6] = [[0, 1, 2, 3], [4, 5, 6, 7], [0, 1, 5, 4], [3, 2, 6, 7], [0, 3, 7, 4], [1, 2, 6, 5]];
    let indices: Vec<u32> = faces.iter().flat_map(|f| [f[0], f[1], f[2], f[0], f[2], f[3]]).collect();
    let path = dir.join("furnace.gltf");
    let material = serde_json::json!({"materials": [{
        "pbrMetallicRoughness": {"baseColorFactor": [ALBEDO, ALBEDO, ALBEDO, 1.0], "metallicFactor": 0.0, "roughnessFactor": 1.0},
        "emissiveFactor": [EMISSION, EMISSION, EMISSION]
    }]});
    let prim = common::Primitive { positions: &p, indices: Some(&indices), material: Some(0), ..Default::default() };
    common::write_gltf_meshes(&path, &[&[prim]], material);
    path
}

/// `EMISSION * (1 + a + ... + a^terms-1)`.
fn series(terms: u32) -> f64 {
    let a = ALBEDO as f64;
    EMISSION as f64 * (1.0 - a.powi(terms as i32)) / (1.0 - a)
}

fn mean(image: &[Vec3]) -> f64 {
    image.iter().map(|c| (c.x + c.y + c.z) as f64 / 3.0).sum::<f64>() / image.len() as f64
}

#[test]
fn the_white_furnace_converges_to_its_geometric_series() {
    let dir = tempfile::tempdir().unwrap();
    let scene = scene::load(&furnace(dir.path()), &LoadOptions::default()).unwrap();
    assert!(scene.lights.is_empty(), "the furnace is lit by its walls alone");
    let grid = Grid::build(&scene, &GridOptions::default()).unwrap();
    let camera = Camera { eye: Vec3::splat(0.5), target: Vec3::new(0.5, 0.5, 0.0), up: Vec3::Y, yfov: 1.5 };
    let settings = RenderSettings { width: 32, height: 32, spp: 16, ..Default::default() };
    let frame = camera.frame(settings.width, settings.height).unwrap();
    let cpu = |bounces: u32, light_samples: u32| {
        CpuTracer::new(&scene, &grid).with_bounces(bounces).with_area_lights(light_samples).render(
            &frame,
            &settings,
            &|_| {},
        )
    };
    // Without bounces the walls show their emission alone, with two (before any roulette) every
    // pixel holds the series' first three terms: each bounce adds a^k E, whatever the geometry.
    assert!(cpu(0, 0).color.iter().all(|c| *c == Vec3::splat(EMISSION)));
    let two = cpu(2, 0);
    assert!(two.color.iter().all(|c| (c.x as f64 - series(3)).abs() < 1e-5), "{:?}", two.color[0]);
    assert_eq!(two.indirect.rays, 2 * 32 * 32 * 16, "two diffuse bounces per sample");
    // Ten, past the roulette: the mean converges to the series.
    let ten = mean(&cpu(10, 0).color);
    println!("10 bounces: mean {ten:.5}, series {:.5}", series(11));
    assert!((ten / series(11) - 1.0).abs() < 0.02, "{ten} vs {}", series(11));
    // With the walls also sampled as area lights, each vertex's shadow rays bring its direct
    // light (one term more) and a bounce's hit adds no emission (no term twice).
    let nee = mean(&cpu(10, 4).color);
    println!("10 bounces, 4 area-light samples: mean {nee:.5}, series {:.5}", series(12));
    assert!((nee / series(12) - 1.0).abs() < 0.02, "{nee} vs {}", series(12));
    // The f64 reference makes the same choices from the same random numbers.
    let reference = ReferenceTracer::new(&scene, &grid).with_bounces(10).render(&frame, &settings, &|_| {});
    let r = mean(&reference.color);
    println!("reference, 10 bounces: mean {r:.5}");
    assert!((r / series(11) - 1.0).abs() < 0.02, "{r} vs {}", series(11));
    // The GPU follows the same paths (its sines and cosines may differ by an ulp or so).
    if let Some(ctx) = common::gpu_context() {
        let gpu = |bounces: u32, light_samples: u32| {
            let options = GpuOptions { bounces, light_samples, ..GpuOptions::default() };
            let mut tracer = GpuTracer::new(&ctx.device, &ctx.queue, &scene, &grid, options).unwrap();
            tracer.render(&frame, &settings, &|_| {}).unwrap()
        };
        let two = gpu(2, 0);
        assert!(two.color.iter().all(|c| (c.x as f64 - series(3)).abs() < 1e-5), "GPU: {:?}", two.color[0]);
        assert_eq!(two.indirect.rays, 2 * 32 * 32 * 16, "GPU: two diffuse bounces per sample");
        let ten = mean(&gpu(10, 0).color);
        let nee = mean(&gpu(10, 4).color);
        println!("GPU, 10 bounces: mean {ten:.5}; with 4 area-light samples {nee:.5}");
        assert!((ten / series(11) - 1.0).abs() < 0.02, "GPU: {ten} vs {}", series(11));
        assert!((nee / series(12) - 1.0).abs() < 0.02, "GPU: {nee} vs {}", series(12));
    }
}

fn gridtrace(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_gridtrace")).args(args).output().unwrap()
}

#[test]
fn the_cornell_box_is_lit_by_its_bounces_and_says_so() {
    let dir = tempfile::tempdir().unwrap();
    let cornell = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/..")).join("scenes/cornell-box.gltf");
    let dark_share = |bounces: &str| {
        let out = dir.path().join(format!("cornell-{bounces}.pfm"));
        let run = gridtrace(&["render", cornell.to_str().unwrap(), "-o", out.to_str().unwrap(), "--width", "48"]);
        let run = if bounces == "0" {
            run
        } else {
            gridtrace(&[
                "render",
                cornell.to_str().unwrap(),
                "-o",
                out.to_str().unwrap(),
                "--width",
                "48",
                "--spp",
                "16",
                "--bounces",
                bounces,
                "--stats",
            ])
        };
        assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
        let (_, _, channels, data) = gridtrace::output::read_pfm(&out).unwrap();
        let pixels: Vec<&[f32]> = data.chunks(channels).collect();
        let dark = pixels.iter().filter(|c| c.iter().all(|&v| v < 0.01)).count() as f64 / pixels.len() as f64;
        (dark, run.stdout)
    };
    let (direct, _) = dark_share("0");
    let (bounced, stats) = dark_share("3");
    println!("pixels under 0.01: {:.1}% direct, {:.1}% with 3 bounces", 100.0 * direct, 100.0 * bounced);
    assert!(direct > 0.05, "the direct-light Cornell box has its black faces ({direct})");
    // What stays black: the row past the box's open front, and noise at 16 spp.
    assert!(bounced < direct / 4.0, "bounces light them: {bounced} of the pixels stay black");
    // The GPU renders the same paths: the same image up to the noise of a few paths that part.
    if common::gpu_context().is_some() {
        let (cpu_out, gpu_out) = (dir.path().join("cpu.pfm"), dir.path().join("gpu.pfm"));
        for (out, backend) in [(&cpu_out, "--cpu"), (&gpu_out, "--gpu")] {
            let args = ["render", cornell.to_str().unwrap(), "-o", out.to_str().unwrap(), "--width", "48"];
            let run = gridtrace(&[&args[..], &["--spp", "16", "--bounces", "3", backend]].concat());
            assert!(run.status.success(), "{backend}: {}", String::from_utf8_lossy(&run.stderr));
        }
        let read = |p: &Path| gridtrace::output::read_pfm(p).unwrap().3;
        let (c, g) = (read(&cpu_out), read(&gpu_out));
        let mean_c = c.iter().map(|&v| v as f64).sum::<f64>() / c.len() as f64;
        let mean_g = g.iter().map(|&v| v as f64).sum::<f64>() / g.len() as f64;
        let same = c.iter().zip(&g).filter(|(a, b)| (**a - **b).abs() <= 1e-3 * a.abs().max(1.0)).count();
        println!("Cornell, 3 bounces: mean CPU {mean_c:.4}, GPU {mean_g:.4}; {same} of {} values agree", c.len());
        assert!((mean_g / mean_c - 1.0).abs() < 0.01, "GPU mean {mean_g} vs CPU {mean_c}");
        assert!(same as f64 > 0.98 * c.len() as f64, "{same} of {} values agree", c.len());
    }
    let stats: serde_json::Value = serde_json::from_slice(&stats).unwrap();
    assert!(stats["factors"].as_array().unwrap().contains(&serde_json::json!("indirect")), "{}", stats["factors"]);
    assert!(stats["ray_tree"]["indirect"]["rays"].as_u64().unwrap() > 0, "{}", stats["ray_tree"]);
}

#[test]
fn bad_bounce_settings_are_one_line_and_no_file() {
    let dir = tempfile::tempdir().unwrap();
    let cornell = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/..")).join("scenes/cornell-box.gltf");
    let out = dir.path().join("out.png");
    for (args, says) in [
        (&["--bounces", "65"][..], "--bounces 65 must be at most 64"),
        (&["--bounces", "4000000000", "--gpu"][..], "--bounces 4000000000 must be at most 64"),
    ] {
        let run = Command::new(env!("CARGO_BIN_EXE_gridtrace"))
            .args(["render", cornell.to_str().unwrap(), "-o", out.to_str().unwrap()])
            .args(args)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&run.stderr);
        assert_eq!(run.status.code(), Some(1), "{args:?}: {stderr}");
        assert_eq!(stderr.trim(), format!("error: {says}"), "{args:?}");
        assert!(!out.exists(), "{args:?} left a file");
    }
}
