//! Focal samples (the thin lens of `--aperture` and `--focus-distance`): a point off the focus
//! plane blurs into a disc of the circle-of-confusion diameter, a point on it stays sharp, and
//! the CPU, the GPU and the f64 reference render the same lens.

#[path = "../../tests/common/mod.rs"]
mod common;

use std::path::Path;
use std::process::Command;

use glam::Vec3;
use gridtrace::camera::CameraOverrides;
use gridtrace::job::{Backend, JobSettings, RenderJob};

const SIZE: u32 = 128;
const FOV_DEGREES: f32 = 30.0;
const FOCUS: f32 = 5.0;
const APERTURE: f32 = 1.0;
/// The square's side over its distance: it spans 0.02 of the image plane at distance 1.
const ANGULAR_SIDE: f32 = 0.02;

/// A small emissive square (black base color) facing the camera at distance `d` on the -z axis.
fn square_at(dir: &Path, d: f32) -> std::path::PathBuf {
    let h = 0.5 * ANGULAR_SIDE * d;
    let positions = [[-h, -h, -d], [h, -h, -d], [h, h, -d], [-h, h, -d]];
    let path = dir.join(format!("square-{d}.gltf"));
    let material = serde_json::json!({"materials": [{
        "pbrMetallicRoughness": {"baseColorFactor": [0.0, 0.0, 0.0, 1.0]},
        "emissiveFactor": [1.0, 1.0, 1.0]
    }]});
    let prim = common::Primitive {
        positions: &positions,
        indices: Some(&[0, 1, 2, 0, 2, 3]),
        material: Some(0),
        ..Default::default()
    };
    common::write_gltf_meshes(&path, &[&[prim]], material);
    path
}

fn settings(backend: Backend, spp: u32, aperture: f32) -> JobSettings {
    JobSettings {
        backend,
        width: Some(SIZE),
        height: Some(SIZE),
        spp,
        aperture,
        focus_distance: Some(FOCUS),
        overrides: CameraOverrides {
            eye: Some(Vec3::ZERO),
            target: Some(-Vec3::Z),
            up: Some(Vec3::Y),
            fov_degrees: Some(FOV_DEGREES),
        },
        ..JobSettings::default()
    }
}

fn render(scene: &Path, settings: JobSettings) -> Vec<Vec3> {
    RenderJob::new(scene, settings).run(&|_| {}).expect("the render runs").image.color
}

/// Pixels per unit of the image plane at distance 1.
fn pixels_per_unit() -> f32 {
    SIZE as f32 / (2.0 * (0.5 * FOV_DEGREES.to_radians()).tan())
}

/// The radius, in pixels, of the uniform disc whose blur of the square gives `image`: from the
/// brightness-weighted second moment about the centroid, which for a disc of radius R is R^2 / 2,
/// less the square's own a^2 / 6 and a pixel's 1 / 6 (second moments of convolved images add).
fn blur_radius(image: &[Vec3]) -> f32 {
    let (mut w, mut cx, mut cy) = (0.0f64, 0.0f64, 0.0f64);
    for (i, c) in image.iter().enumerate() {
        let (x, y) = ((i as u32 % SIZE) as f64 + 0.5, (i as u32 / SIZE) as f64 + 0.5);
        let v = c.x as f64;
        w += v;
        cx += v * x;
        cy += v * y;
    }
    assert!(w > 0.0, "the square is seen");
    let (cx, cy) = (cx / w, cy / w);
    let m2: f64 = image
        .iter()
        .enumerate()
        .map(|(i, c)| {
            let (x, y) = ((i as u32 % SIZE) as f64 + 0.5, (i as u32 / SIZE) as f64 + 0.5);
            c.x as f64 * ((x - cx).powi(2) + (y - cy).powi(2))
        })
        .sum::<f64>()
        / w;
    let side = (ANGULAR_SIDE * pixels_per_unit()) as f64;
    (2.0 * (m2 - side * side / 6.0 - 1.0 / 6.0)).max(0.0).sqrt() as f32
}

/// The circle of confusion's radius in pixels for a point at distance `d`.
fn expected_radius(d: f32) -> f32 {
    0.5 * APERTURE * (1.0 / FOCUS - 1.0 / d).abs() * pixels_per_unit()
}

#[test]
fn a_point_off_the_focus_plane_blurs_into_its_circle_of_confusion_and_one_on_it_stays_sharp() {
    let dir = tempfile::tempdir().unwrap();
    for d in [2.5f32, 10.0] {
        let scene = square_at(dir.path(), d);
        let radius = blur_radius(&render(&scene, settings(Backend::Cpu, 256, APERTURE)));
        let expected = expected_radius(d);
        println!("square at {d}: blur radius {radius:.2} px, circle of confusion {expected:.2} px");
        assert!((radius / expected - 1.0).abs() < 0.02, "at distance {d}: {radius} px, expected {expected} px");
        // The pinhole keeps it sharp.
        let pinhole = blur_radius(&render(&scene, settings(Backend::Cpu, 256, 0.0)));
        assert!(pinhole < 1.0, "pinhole blur {pinhole} px");
    }
    let on_focus = square_at(dir.path(), FOCUS);
    let radius = blur_radius(&render(&on_focus, settings(Backend::Cpu, 256, APERTURE)));
    assert!(radius < 1.0, "a square on the focus plane blurs by {radius} px");
}

#[test]
fn the_gpu_and_the_reference_render_the_same_lens_as_the_cpu() {
    let dir = tempfile::tempdir().unwrap();
    let scene = square_at(dir.path(), 10.0);
    let cpu = render(&scene, settings(Backend::Cpu, 64, APERTURE));
    let rmse = |a: &[Vec3], b: &[Vec3]| {
        (a.iter().zip(b).map(|(x, y)| (*x - *y).length_squared() as f64).sum::<f64>() / (3 * a.len()) as f64).sqrt()
    };
    let reference = render(&scene, settings(Backend::Reference, 64, APERTURE));
    let r = rmse(&cpu, &reference);
    println!("reference vs CPU: RMSE {r:.2e}");
    assert!(r < 2e-3, "reference vs CPU RMSE {r}");
    if common::gpu_context().is_some() {
        let gpu = render(&scene, settings(Backend::Gpu, 64, APERTURE));
        let g = rmse(&cpu, &gpu);
        println!("GPU vs CPU: RMSE {g:.2e}");
        assert!(g < 2e-3, "GPU vs CPU RMSE {g}");
        let (radius, expected) = (blur_radius(&gpu), expected_radius(10.0));
        assert!((radius / expected - 1.0).abs() < 0.03, "GPU blur {radius} px, expected {expected} px");
    }
}

#[test]
fn bad_lens_settings_are_one_line_and_no_file() {
    let dir = tempfile::tempdir().unwrap();
    let scene = square_at(dir.path(), 10.0);
    let out = dir.path().join("out.png");
    for (flag, value, says) in [
        ("--aperture", "-1", "--aperture -1 must be finite and at least 0"),
        ("--aperture", "nan", "--aperture NaN must be finite and at least 0"),
        ("--aperture", "inf", "--aperture inf must be finite and at least 0"),
        ("--focus-distance", "0", "--focus-distance 0 must be finite and above 0"),
        ("--focus-distance", "-3", "--focus-distance -3 must be finite and above 0"),
    ] {
        // A focus distance is checked with and without a lens: bad input is an error either way.
        let lens: &[&str] = if flag == "--aperture" { &[] } else { &["--aperture", "0.5"] };
        let run = Command::new(env!("CARGO_BIN_EXE_gridtrace"))
            .args(["render", scene.to_str().unwrap(), "-o", out.to_str().unwrap()])
            .args(lens)
            .args([flag, value])
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&run.stderr);
        assert_eq!(run.status.code(), Some(1), "{flag} {value}: {stderr}");
        assert_eq!(stderr.trim(), format!("error: {says}"), "{flag} {value}");
        assert!(!out.exists(), "{flag} {value} left a file");
    }
    // A good lens renders, and --stats says the render paid for focal samples.
    let run = Command::new(env!("CARGO_BIN_EXE_gridtrace"))
        .args(["render", scene.to_str().unwrap(), "-o", out.to_str().unwrap(), "--aperture", "0.5", "--spp", "4"])
        .args(["--width", "32", "--stats"])
        .output()
        .unwrap();
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let stats: serde_json::Value = serde_json::from_slice(&run.stdout).unwrap();
    assert_eq!(stats["factors"], serde_json::json!(["focal"]));
}
