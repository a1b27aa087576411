//! `gridtrace render --gpu` end to end: same image as `--cpu`, GPU facts in `--stats`, and one
//! clear line for an adapter that does not exist. Skips (with a reason) when no adapter exists,
//! except on CI, where that fails.

#[path = "../../tests/gpu_common/mod.rs"]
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
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/..")).join("scenes/cornell-box.gltf").to_string_lossy().into_owned()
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
    // Trace and shade: the kernels' GPU time when the adapter has timestamp queries, else null.
    let ctx = gpu_common::context().unwrap();
    let has = ctx.adapter.features().contains(wgpu::Features::TIMESTAMP_QUERY);
    assert_eq!(stats["timestamp_queries"].as_bool(), Some(has), "{stats}");
    let phases = &stats["phases"];
    if has {
        let ms = |k: &str| phases[k].as_f64().unwrap_or_else(|| panic!("phases.{k} in {phases}"));
        let (trace, shade, render) = (ms("trace_ms"), ms("shade_ms"), ms("render_ms"));
        assert!(trace > 0.0 && shade > 0.0 && trace + shade <= render, "{phases}");
    } else {
        assert!(phases["trace_ms"].is_null() && phases["shade_ms"].is_null(), "{phases}");
    }
    assert!(phases["trace_thread_ms"].is_null() && phases["shade_thread_ms"].is_null(), "thread time is the CPU's");
    let text = gridtrace(&[
        "render",
        &scene(),
        "-o",
        dir.path().join("text.png").to_str().unwrap(),
        "--gpu",
        "--width",
        "32",
        "-q",
        "--stats-format",
        "text",
    ]);
    assert!(text.status.success(), "{}", String::from_utf8_lossy(&text.stderr));
    let table = String::from_utf8(text.stdout).unwrap();
    let line = table.lines().find(|l| l.starts_with("phases:")).unwrap_or_else(|| panic!("{table}"));
    assert!(line.contains(" = trace ") && line.contains("| upload ") && line.contains("| readback "), "{table}");
    assert_eq!(has, !line.contains("trace - + shade -"), "{table}");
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

#[test]
fn gpu_aov_files_match_cpu_files_within_parity_tolerances() {
    if !have_adapter() {
        return;
    }
    let scene = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/..")).join("scenes/many-nodes.gltf");
    if !scene.exists() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let file = |b: &str, name: &str| dir.path().join(format!("{b}-{name}")).to_string_lossy().into_owned();
    for b in ["cpu", "gpu"] {
        let (png, depth, prim, vis) = (file(b, "c.png"), file(b, "d.pfm"), file(b, "p.pfm"), file(b, "v.exr"));
        let args = [
            "render",
            scene.to_str().unwrap(),
            "-o",
            &png,
            &format!("--{b}"),
            "--width",
            "80",
            "--height",
            "48",
            "--spp",
            "3",
            "--quiet",
            "--aov",
            &format!("depth={depth}"),
            "--aov",
            &format!("prim={prim}"),
            "--aov",
            &format!("visibility={vis}"),
        ];
        let r = gridtrace(&args);
        assert!(r.status.success(), "{b}: {}", String::from_utf8_lossy(&r.stderr));
    }
    let n = 80 * 48;
    // The tolerances of tests/gpu_parity.rs: lavapipe's division, sqrt and reciprocal may differ by
    // a few ulps from the CPU's on some hosts, so values are close, not byte-identical.
    let (cpu_png, gpu_png) = (read_png(&file("cpu", "c.png")), read_png(&file("gpu", "c.png")));
    let color_bad = (0..n).filter(|&i| (0..3).any(|c| cpu_png[3 * i + c].abs_diff(gpu_png[3 * i + c]) > 2)).count();
    assert!(color_bad <= n / 1000, "{color_bad} of {n} pixels differ by more than 2/255");

    let (cpu_prim, gpu_prim) = (read_aov(&file("cpu", "p.pfm")), read_aov(&file("gpu", "p.pfm")));
    let prim_same = (0..n).filter(|&i| cpu_prim[i] == gpu_prim[i]).count();
    assert!(prim_same * 1000 >= n * 999, "primitive ids agree on {prim_same} of {n} pixels");
    assert!(cpu_prim.iter().any(|&p| p >= 0.0), "the view shows nothing, so the comparison proves nothing");

    let (cpu_depth, gpu_depth) = (read_aov(&file("cpu", "d.pfm")), read_aov(&file("gpu", "d.pfm")));
    for i in (0..n).filter(|&i| cpu_prim[i] == gpu_prim[i] && cpu_prim[i] >= 0.0) {
        let rel = (cpu_depth[i] - gpu_depth[i]).abs() / cpu_depth[i].abs().max(1e-30);
        assert!(rel <= 1e-4, "pixel {i}: depth {} vs {}", cpu_depth[i], gpu_depth[i]);
    }

    let (cpu_vis, gpu_vis) = (read_aov(&file("cpu", "v.exr")), read_aov(&file("gpu", "v.exr")));
    assert_eq!(cpu_vis.len(), n);
    let vis_close = (0..n).filter(|&i| (cpu_vis[i] - gpu_vis[i]).abs() <= 1e-4).count();
    assert!(vis_close * 1000 >= n * 999, "visibility agrees on {vis_close} of {n} pixels");
    assert!(cpu_vis.iter().any(|&v| v > 0.0 && v < 1.0), "no partly lit pixel: --spp 3 was not averaged");
}

fn read_png(path: &str) -> Vec<u8> {
    image::open(path).unwrap().to_rgb8().into_raw()
}

/// One-channel AOV from a PFM or single-channel EXR file, top row first.
fn read_aov(path: &str) -> Vec<f32> {
    if path.ends_with(".pfm") {
        let (_, _, channels, values) = gridtrace::output::read_pfm(Path::new(path)).unwrap();
        assert_eq!(channels, 1);
        return values;
    }
    let image = exr::prelude::read_first_flat_layer_from_file(path).unwrap();
    let channels = &image.layer_data.channel_data.list;
    assert_eq!(channels.len(), 1, "{path}: one channel expected");
    channels[0].sample_data.values_as_f32().collect()
}

#[test]
fn gpu_light_buffer_from_the_command_line_matches_the_cpu() {
    if !have_adapter() || !Path::new(&scene()).exists() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let mut stats = Vec::new();
    let mut images = Vec::new();
    for b in ["--cpu", "--gpu"] {
        let png = dir.path().join(format!("{b}.png"));
        let args = ["render", &scene(), "-o", png.to_str().unwrap(), b, "--light-buffer", "16", "--width", "64"];
        let cached =
            gridtrace(&[&args[..], &["--height", "48", "-q", "--light-buffer-cache", "on", "--stats"]].concat());
        assert!(cached.status.success(), "{b} with the cache: {}", String::from_utf8_lossy(&cached.stderr));
        let v: serde_json::Value = serde_json::from_slice(&cached.stdout).expect("stats JSON");
        assert!(v["shadow"]["light_buffer_cache_hits"].as_u64().unwrap() > 0, "{b}: the cache never answered: {v}");
        // Without the cache the counts are deterministic, so CPU and GPU can be compared.
        let r = gridtrace(&[&args[..], &["--height", "48", "-q", "--stats"]].concat());
        assert!(r.status.success(), "{b}: {}", String::from_utf8_lossy(&r.stderr));
        stats.push(serde_json::from_slice::<serde_json::Value>(&r.stdout).expect("stats JSON"));
        images.push(image::open(&png).unwrap().to_rgb8());
    }
    for s in &stats {
        assert_eq!(s["shadow"]["cells_per_ray"], 1.0, "one light-buffer cell per shadow ray: {s}");
        assert_eq!(s["shadow"]["light_buffer_cache_hits"], 0, "no cache, no cache hits: {s}");
        assert_eq!(s["light_buffer"]["resolution"], 16);
    }
    assert_eq!(stats[0]["shadow"]["tests_per_ray"], stats[1]["shadow"]["tests_per_ray"]);
    let worst = images[0].as_raw().iter().zip(images[1].as_raw()).map(|(x, y)| x.abs_diff(*y)).max().unwrap();
    assert!(worst <= 2, "GPU PNG differs from CPU PNG by {worst}/255");
}

#[test]
fn a_command_the_device_rejects_is_one_clear_line_and_a_failure() {
    if !have_adapter() || !Path::new(&scene()).exists() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("x.png");
    let r = Command::new(env!("CARGO_BIN_EXE_gridtrace"))
        .args(["render", &scene(), "-o", out.to_str().unwrap(), "--gpu", "--width", "16", "-q"])
        .env("GRIDTRACE_GPU_FAULT_FOR_TEST", "1")
        .output()
        .expect("run gridtrace");
    assert_eq!(r.status.code(), Some(1), "{}", String::from_utf8_lossy(&r.stderr));
    let stderr = String::from_utf8_lossy(&r.stderr);
    let lines: Vec<&str> = stderr.lines().filter(|l| !l.starts_with("note:")).collect();
    assert_eq!(lines.len(), 1, "{stderr}");
    assert!(lines[0].starts_with("error: gpu: the GPU rejected"), "{stderr}");
    assert!(!out.exists());
}
