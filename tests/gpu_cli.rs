//! `gridtrace render --gpu` end to end: same image as `--cpu`, GPU facts in `--stats`, and one
//! clear line for an adapter that does not exist. Skips (with a reason) when no adapter exists,
//! except on CI, where that fails.

mod gpu_common;

use std::path::Path;
use std::process::{Command, Output};

fn gridtrace(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_gridtrace")).args(args).output().expect("run gridtrace")
}

fn have_adapter() -> bool {
    gpu_common::context().is_some()
}

fn scene() -> String {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/cornell-box.gltf").to_string_lossy().into_owned()
}

#[test]
fn gpu_render_matches_cpu_render_and_reports_the_adapter() {
    if !have_adapter() || !Path::new(&scene()).exists() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let (cpu_png, gpu_png) = (dir.path().join("cpu.png"), dir.path().join("gpu.png"));
    let common = ["--width", "96", "--height", "64", "--quiet", "--stats"];
    let cpu = gridtrace(&[&["render", &scene(), "-o", cpu_png.to_str().unwrap(), "--cpu"], &common[..]].concat());
    let gpu = gridtrace(&[&["render", &scene(), "-o", gpu_png.to_str().unwrap(), "--gpu"], &common[..]].concat());
    assert!(cpu.status.success(), "{}", String::from_utf8_lossy(&cpu.stderr));
    assert!(gpu.status.success(), "{}", String::from_utf8_lossy(&gpu.stderr));
    let stats: serde_json::Value = serde_json::from_slice(&gpu.stdout).expect("stats JSON");
    assert_eq!(stats["backend"], "gpu");
    assert!(stats["adapter"].as_str().is_some_and(|a| !a.is_empty()));
    assert!(stats["upload_ms"].as_f64().is_some() && stats["readback_ms"].as_f64().is_some());
    let cpu_stats: serde_json::Value = serde_json::from_slice(&cpu.stdout).unwrap();
    assert_eq!(stats["primary_rays"], cpu_stats["primary_rays"]);
    assert_eq!(stats["shadow_rays"], cpu_stats["shadow_rays"]);
    let (a, b) = (image::open(&cpu_png).unwrap().to_rgb8(), image::open(&gpu_png).unwrap().to_rgb8());
    assert_eq!(a.dimensions(), (96, 64));
    let worst = a.as_raw().iter().zip(b.as_raw()).map(|(x, y)| x.abs_diff(*y)).max().unwrap();
    assert!(worst <= 2, "GPU PNG differs from CPU PNG by {worst}/255");
}

#[test]
fn unknown_adapter_is_one_clear_line() {
    if !have_adapter() || !Path::new(&scene()).exists() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("x.png");
    let r = gridtrace(&["render", &scene(), "-o", out.to_str().unwrap(), "--gpu", "--adapter", "no-such-gpu-xyz"]);
    assert!(!r.status.success());
    let stderr = String::from_utf8_lossy(&r.stderr);
    let line = stderr.lines().find(|l| l.starts_with("error: gpu:")).expect("an error line");
    assert!(line.contains("no-such-gpu-xyz") && line.contains("available"), "{line}");
    assert!(!out.exists());
}
