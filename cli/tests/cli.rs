//! The `gridtrace` binary end to end: it renders real files, reports valid statistics, and
//! refuses bad input with one clear line, a non-zero exit and no output file.

#[path = "../../tests/common/mod.rs"]
mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use common::{models_dir, write_gltf};
use serde_json::json;

fn gridtrace(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_gridtrace")).args(args).output().expect("run gridtrace")
}

/// A scene that exists in every clone: the committed Cornell box, or a generated one.
fn some_scene(dir: &Path) -> PathBuf {
    let committed = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/..")).join("scenes/cornell-box.gltf");
    if committed.exists() {
        return committed;
    }
    let path = dir.join("quad.gltf");
    write_gltf(
        &path,
        &[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [1.0, 1.0, 0.2]],
        Some(&[0, 1, 2, 2, 1, 3]),
        json!({}),
    );
    path
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn renders_a_png_of_the_requested_size_with_varied_pixels() {
    let dir = tempfile::tempdir().unwrap();
    let scene = some_scene(dir.path());
    let out = dir.path().join("out.png");
    let r = gridtrace(&["render", s(&scene), "-o", s(&out), "--cpu", "--width", "64", "--height", "48", "--quiet"]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let img = image::open(&out).unwrap().to_rgb8();
    assert_eq!(img.dimensions(), (64, 48));
    let first = img.get_pixel(0, 0);
    assert!(img.pixels().any(|p| p != first), "all pixels are equal");
}

#[test]
fn stats_is_valid_json_with_the_documented_fields() {
    let dir = tempfile::tempdir().unwrap();
    let scene = some_scene(dir.path());
    let out = dir.path().join("out.png");
    // The uniform grid's own figures (the CPU default is the two-level grid: see its own test).
    let grid = ["--accel", "grid"];
    let r = gridtrace(
        &[&["render", s(&scene), "-o", s(&out), "--width", "40", "--height", "30", "--stats", "--quiet"][..], &grid]
            .concat(),
    );
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let v: serde_json::Value = serde_json::from_slice(&r.stdout).expect("stdout is one JSON object");
    for field in [
        "triangles",
        "degenerate_triangles",
        "grid_dims",
        "cells",
        "empty_cells",
        "references",
        "build_ms",
        "render_ms",
        "primary_rays",
        "shadow_rays",
        "mrays_per_s",
        "mean_cells_per_ray",
        "mean_tests_per_ray",
    ] {
        assert!(v.get(field).is_some(), "missing {field} in {v}");
    }
    assert_eq!(v["primary_rays"], 40 * 30);
    assert_eq!(v["pixels"], 40 * 30);
    // Both insertion methods' reference counts, whichever one built the grid.
    let (bbox, exact) = (v["references_bbox"].as_u64().unwrap(), v["references_exact"].as_u64().unwrap());
    assert_eq!(v["references"].as_u64(), Some(bbox), "bounding-box insertion is the default");
    assert!(0 < exact && exact <= bbox, "exact insertion lists a subset: {exact} > {bbox}");
    let r = gridtrace(
        &[&["render", s(&scene), "-o", s(&out), "--width", "8", "--insertion", "exact", "--stats", "-q"][..], &grid]
            .concat(),
    );
    let e: serde_json::Value = serde_json::from_slice(&r.stdout).expect("stdout is one JSON object");
    assert_eq!((e["references"].as_u64(), e["references_exact"].as_u64()), (Some(exact), Some(exact)));
    assert_eq!(e["references_bbox"].as_u64(), Some(bbox));
    for phase in ["load_ms", "grid_build_ms", "render_ms", "write_ms"] {
        assert!(v["phases"][phase].as_f64().is_some_and(|t| t >= 0.0), "phase {phase} in {v}");
    }
    assert!(v["phases"]["upload_ms"].is_null(), "the CPU has no upload phase");
    assert_eq!(v["phases"]["render_ms"], v["render_ms"]);
    // The render's wall time split into trace and shade, in the proportion of their thread times.
    let phase = |k: &str| v["phases"][k].as_f64().unwrap_or_else(|| panic!("phases.{k} in {v}"));
    let (trace, shade, render) = (phase("trace_ms"), phase("shade_ms"), phase("render_ms"));
    assert!(trace > 0.0 && shade > 0.0, "trace {trace} and shade {shade} ms");
    assert!((trace + shade - render).abs() <= 1e-9 * render.max(1.0), "trace {trace} + shade {shade} != {render}");
    let (trace_thread, shade_thread) = (phase("trace_thread_ms"), phase("shade_thread_ms"));
    assert!(trace_thread > 0.0 && shade_thread > 0.0, "{v}");
    assert!((trace / render - trace_thread / (trace_thread + shade_thread)).abs() < 1e-9, "{v}");
    // The same render as a table for people: the same ray counts, one line per ray kind.
    let t = gridtrace(&[
        "render",
        s(&scene),
        "-o",
        s(&out),
        "--width",
        "40",
        "--height",
        "30",
        "--stats-format",
        "text",
        "-q",
    ]);
    assert!(t.status.success(), "{}", String::from_utf8_lossy(&t.stderr));
    let table = String::from_utf8(t.stdout).unwrap();
    assert!(serde_json::from_str::<serde_json::Value>(&table).is_err(), "text, not JSON: {table}");
    let row =
        |kind: &str| table.lines().find(|l| l.starts_with(kind)).unwrap_or_else(|| panic!("no {kind} row: {table}"));
    assert_eq!(row("primary").split_whitespace().nth(1), Some("1200"), "{table}");
    let shadow_rays = v["shadow"]["rays"].to_string();
    assert_eq!(row("shadow").split_whitespace().nth(1), Some(shadow_rays.as_str()), "{table}");
    assert!(table.contains("phases: load"), "{table}");
    let phases = table.lines().find(|l| l.starts_with("phases:")).unwrap();
    assert!(
        phases.contains(" = trace ") && phases.contains(" ms + shade ") && phases.contains("| readback"),
        "{table}"
    );
    assert!(table.contains("trace/shade thread time: "), "{table}");
    assert!(v["triangles"].as_u64().unwrap() > 0);
    assert!(v["light_buffer"].is_null());
    let r = gridtrace(&[
        "render",
        s(&scene),
        "-o",
        s(&out),
        "--width",
        "40",
        "--height",
        "30",
        "--stats",
        "-q",
        "--light-buffer",
        "8",
    ]);
    let lb: serde_json::Value = serde_json::from_slice(&r.stdout).unwrap();
    assert_eq!(lb["light_buffer"]["resolution"], 8);
    assert!(lb["light_buffer"]["references"].as_u64().unwrap() > 0);
    assert_eq!(lb["shadow"]["cells_per_ray"], 1.0, "one light-buffer cell per shadow ray");
    // `--light-buffer` alone (last, so no value follows) is the measured default resolution.
    let r = gridtrace(&[
        "render",
        s(&scene),
        "-o",
        s(&out),
        "--width",
        "40",
        "--height",
        "30",
        "--stats",
        "-q",
        "--light-buffer",
    ]);
    let auto: serde_json::Value = serde_json::from_slice(&r.stdout).unwrap();
    let (res, refs) =
        (auto["light_buffer"]["resolution"].as_u64().unwrap(), auto["light_buffer"]["references"].as_u64());
    let budget = gridtrace::light_buffer::AUTO_REFERENCES_PER_TRIANGLE
        * auto["triangles"].as_f64().unwrap()
        * auto["lights"].as_f64().unwrap();
    assert!(res.is_power_of_two() && res <= gridtrace::light_buffer::DEFAULT_RESOLUTION as u64, "{auto}");
    assert!(res == 16 || refs.unwrap() as f64 <= budget, "auto resolution {res} over budget: {auto}");
    let dims: Vec<u64> = v["grid_dims"].as_array().unwrap().iter().map(|d| d.as_u64().unwrap()).collect();
    assert_eq!(dims.iter().product::<u64>(), v["cells"].as_u64().unwrap());
}

#[test]
fn aovs_are_written_and_consistent() {
    let Some(models) = models_dir() else { return };
    let dir = tempfile::tempdir().unwrap();
    let (out, depth, prim, vis) =
        (dir.path().join("c.exr"), dir.path().join("d.pfm"), dir.path().join("p.pfm"), dir.path().join("v.exr"));
    let box_path = models.join("Box/Box.gltf");
    let r = gridtrace(&[
        "render",
        s(&box_path),
        "-o",
        s(&out),
        "--width",
        "32",
        "--height",
        "24",
        "--quiet",
        "--aov",
        &format!("depth={}", s(&depth)),
        "--aov",
        &format!("prim={}", s(&prim)),
        "--aov",
        &format!("visibility={}", s(&vis)),
    ]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    assert!(out.exists() && vis.exists());
    let (w, h, c, d) = gridtrace::output::read_pfm(&depth).unwrap();
    let (_, _, _, p) = gridtrace::output::read_pfm(&prim).unwrap();
    assert_eq!((w, h, c), (32, 24, 1));
    let mut hits = 0;
    for (d, p) in d.iter().zip(&p) {
        if *p < 0.0 {
            assert_eq!(*p, -1.0);
            assert!(d.is_infinite());
        } else {
            hits += 1;
            assert!(*p < 12.0 && p.fract() == 0.0 && d.is_finite() && *d > 0.0);
        }
    }
    assert!(hits > 0 && hits < 32 * 24);

    // The linear EXR color equals the PFM color of the same render, pixel for pixel.
    let pfm = dir.path().join("c.pfm");
    let r = gridtrace(&["render", s(&box_path), "-o", s(&pfm), "--width", "32", "--height", "24", "--quiet"]);
    assert!(r.status.success());
    let exr = image::open(&out).unwrap().to_rgb32f();
    let (_, _, channels, linear) = gridtrace::output::read_pfm(&pfm).unwrap();
    assert_eq!((exr.dimensions(), channels), ((32, 24), 3));
    assert_eq!(exr.as_raw(), &linear);
    assert!(linear.iter().any(|&v| v > 0.0));
    use exr::prelude::*;
    let layer = read().no_deep_data().largest_resolution_level().all_channels().first_valid_layer().all_attributes();
    let image = layer.from_file(&vis).unwrap();
    let channels = &image.layer_data.channel_data.list;
    assert_eq!(channels.len(), 1);
    assert_eq!(channels[0].name, Text::from("visibility"));
    let values: Vec<f32> = channels[0].sample_data.values_as_f32().collect();
    assert_eq!(values.len(), 32 * 24);
    assert!(values.iter().all(|v| (0.0..=1.0).contains(v)) && values.iter().any(|&v| v > 0.0));
}

#[test]
fn same_command_same_image() {
    let dir = tempfile::tempdir().unwrap();
    let scene = some_scene(dir.path());
    let (a, b) = (dir.path().join("a.png"), dir.path().join("b.png"));
    for out in [&a, &b] {
        let r = gridtrace(&["render", s(&scene), "-o", s(out), "--width", "32", "--height", "32", "--spp", "4", "-q"]);
        assert!(r.status.success());
    }
    assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
}

/// Runs a command that must fail: non-zero exit, one stderr line containing `needle`, no output.
fn assert_refused(args: &[&str], out: &Path, needle: &str) {
    let r = gridtrace(args);
    let stderr = String::from_utf8_lossy(&r.stderr);
    assert!(!r.status.success(), "{args:?} succeeded");
    let lines: Vec<&str> = stderr.lines().filter(|l| !l.starts_with("warning:") && !l.starts_with("note:")).collect();
    assert_eq!(lines.len(), 1, "{args:?}: expected one error line, got {stderr:?}");
    assert!(lines[0].contains(needle), "{args:?}: {:?} does not mention {needle:?}", lines[0]);
    assert!(!stderr.contains("panicked") && !stderr.contains("backtrace"), "{stderr}");
    assert!(!out.exists(), "{args:?} left {}", out.display());
    let leftovers: Vec<_> = std::fs::read_dir(out.parent().unwrap())
        .into_iter()
        .flatten()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().ends_with(".tmp"))
        .collect();
    assert!(leftovers.is_empty(), "temporary files left behind");
}

#[test]
fn bad_input_is_refused_with_one_clear_line() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let scene = some_scene(d);
    let out = d.join("out.png");
    let o = s(&out);

    std::fs::write(d.join("garbage.gltf"), b"{ this is not json").unwrap();
    assert_refused(&["render", s(&d.join("garbage.gltf")), "-o", o], &out, "invalid glTF");

    let good = std::fs::read_to_string(&scene).unwrap();
    std::fs::write(d.join("truncated.gltf"), &good[..good.len() / 2]).unwrap();
    assert_refused(&["render", s(&d.join("truncated.gltf")), "-o", o], &out, "invalid glTF");

    std::fs::write(d.join("truncated.glb"), b"glTF\x02\x00\x00\x00\xff\x00\x00\x00").unwrap();
    assert_refused(&["render", s(&d.join("truncated.glb")), "-o", o], &out, "invalid glTF");

    let missing_bin = json!({
        "asset": {"version": "2.0"}, "scenes": [{"nodes": [0]}], "nodes": [{"mesh": 0}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}],
        "buffers": [{"byteLength": 36, "uri": "absent.bin"}],
        "bufferViews": [{"buffer": 0, "byteLength": 36}],
        "accessors": [{"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3", "min": [0,0,0], "max": [1,1,0]}]
    });
    std::fs::write(d.join("nobin.gltf"), missing_bin.to_string()).unwrap();
    assert_refused(&["render", s(&d.join("nobin.gltf")), "-o", o], &out, "buffer 0");

    write_gltf(&d.join("empty.gltf"), &[[0.0; 3]; 3], None, json!({"nodes": [{}]}));
    assert_refused(&["render", s(&d.join("empty.gltf")), "-o", o], &out, "no triangles");

    write_gltf(&d.join("nan.gltf"), &[[0.0, 0.0, 0.0], [f32::NAN, 1.0, 0.0], [0.0, 1.0, 0.0]], None, json!({}));
    assert_refused(&["render", s(&d.join("nan.gltf")), "-o", o], &out, "non-finite");

    // Finite in the file, beyond f32 once its node scales it: named here, not as a bad camera later.
    let far = [[0.0, 0.0, 0.0], [1e30, 0.0, 0.0], [0.0, 1.0, 0.0]];
    let mesh = json!([{"name": "far", "primitives": [{"attributes": {"POSITION": 0}}]}]);
    write_gltf(
        &d.join("far.gltf"),
        &far,
        None,
        json!({"meshes": mesh, "nodes": [{"mesh": 0, "scale": [1e30, 1e30, 1e30]}]}),
    );
    let needle = "mesh 0 (far) primitive 0: vertex 1 has a non-finite world position";
    assert_refused(&["render", s(&d.join("far.gltf")), "-o", o], &out, needle);

    assert_refused(&["render", s(&d.join("absent.gltf")), "-o", o], &out, "cannot read scene");

    let unwritable = d.join("no/such/dir/out.png");
    assert_refused(&["render", s(&scene), "-o", s(&unwritable)], &unwritable, "does not exist");
    assert_refused(&["render", s(&scene), "-o", s(&d.join("out.bmp"))], &d.join("out.bmp"), "unsupported output");

    assert_refused(&["render", s(&scene), "-o", o, "--width", "0"], &out, "zero");
    assert_refused(&["render", s(&scene), "-o", o, "--adaptive", "0.05"], &out, "--spp 4 or more");
    assert_refused(&["render", s(&scene), "-o", o, "--adaptive", "-1", "--spp", "8"], &out, "threshold");
    assert_refused(&["render", s(&scene), "-o", o, "--width", "1000000", "--height", "1000000"], &out, "too large");
    assert_refused(&["render", s(&scene), "-o", o, "--width", "-3"], &out, "--width");
    assert_refused(&["render", s(&scene), "-o", o, "--camera", "7"], &out, "camera 7 does not exist");
    assert_refused(&["render", s(&scene), "-o", o, "--eye", "1,2"], &out, "three comma-separated");
    assert_refused(&["render", s(&scene), "-o", o, "--eye", "1,x,3"], &out, "three comma-separated");
    assert_refused(&["render", s(&scene), "-o", o, "--eye", "0,0,0", "--target", "0,0,0"], &out, "same point");
    assert_refused(&["render", s(&scene), "-o", o, "--fov", "200"], &out, "--fov");
    assert_refused(&["render", s(&scene), "-o", o, "--grid", "0,4,4"], &out, "grid");
    assert_refused(&["render", s(&scene), "-o", o, "--spp", "0"], &out, "--spp");
    assert_refused(&["render", s(&scene), "-o", o, "--aov", "normals=n.pfm"], &out, "unknown AOV");
    assert_refused(
        &["render", s(&scene), "-o", o, "--aov", &format!("depth={}", s(&d.join("d.png")))],
        &out,
        "unsupported output",
    );
    // Grids beyond what a dense grid can index, or beyond the machine's memory, are refused
    // before anything is allocated.
    let huge = ["--grid", "4096,4096,4096", "--max-cells", "100000000000"];
    assert_refused(&[&["render", s(&scene), "-o", o][..], &huge[..]].concat(), &out, "can index");
    let available_gib = std::fs::read_to_string("/proc/meminfo").ok().and_then(|m| {
        let kib = m.lines().find(|l| l.starts_with("MemAvailable:"))?.split_whitespace().nth(1)?.parse::<f64>().ok()?;
        Some(kib / (1 << 20) as f64)
    });
    // 1600^3 cells take 46 GiB to build.
    if available_gib.is_some_and(|g| g < 46.0) {
        let big = ["--grid", "1600,1600,1600", "--max-cells", "100000000000"];
        assert_refused(&[&["render", s(&scene), "-o", o][..], &big[..]].concat(), &out, "memory available");
    }
    // An AOV that cannot be written is found before rendering, and the image is not written.
    assert_refused(&["render", s(&scene), "-o", o, "--aov", "depth=/proc/gridtrace-aov.pfm"], &out, "cannot create");
    // One file named as two outputs.
    let twice = format!("depth={}", s(&d.join("x.exr")));
    assert_refused(
        &["render", s(&scene), "-o", s(&d.join("x.exr")), "--aov", &twice],
        &d.join("x.exr"),
        "more than one",
    );
    // Negative numbers are read as numbers and refused for what they are.
    assert_refused(&["render", s(&scene), "-o", o, "--fov", "-5"], &out, "--fov");
    assert_refused(&["render", s(&scene), "-o", o, "--camera", "-1"], &out, "--camera");
    assert_refused(&["render", s(&scene), "-o", o, "--grid-density", "-1"], &out, "density");
    assert_refused(&["render", s(&scene), "-o", o, "--grid", "-1,2,2"], &out, "--grid");
}

#[test]
fn unsupported_required_extension_is_named_and_can_be_ignored() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("ext.gltf");
    let tri = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
    write_gltf(&path, &tri, None, json!({"extensionsUsed": ["VENDOR_magic"], "extensionsRequired": ["VENDOR_magic"]}));
    let out = dir.path().join("o.png");
    assert_refused(&["render", s(&path), "-o", s(&out)], &out, "VENDOR_magic");
    let r = gridtrace(&[
        "render",
        s(&path),
        "-o",
        s(&out),
        "--ignore-extension",
        "VENDOR_magic",
        "-q",
        "--width",
        "8",
        "--height",
        "8",
    ]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    assert!(String::from_utf8_lossy(&r.stderr).contains("ignoring required extension"));
}

#[test]
fn defaults_for_camera_and_light_are_stated() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bare.gltf");
    write_gltf(&path, &[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]], None, json!({}));
    let out = dir.path().join("o.png");
    let r = gridtrace(&["render", s(&path), "-o", s(&out), "-q", "--width", "16", "--height", "16"]);
    assert!(r.status.success());
    let stderr = String::from_utf8_lossy(&r.stderr);
    assert!(stderr.contains("no camera") && stderr.contains("no lights"), "{stderr}");
}

#[test]
fn compare_reports_error_metrics_and_writes_a_flip_map() {
    let dir = tempfile::tempdir().unwrap();
    let scene = some_scene(dir.path());
    let (one, many, small) = (dir.path().join("one.png"), dir.path().join("many.exr"), dir.path().join("small.png"));
    for (out, extra) in [(&one, "1"), (&many, "9")] {
        let r =
            gridtrace(&["render", s(&scene), "-o", s(out), "--width", "48", "--height", "48", "--spp", extra, "-q"]);
        assert!(r.status.success());
    }
    let diff = dir.path().join("diff.png");
    let r = gridtrace(&["compare", s(&many), s(&one), "--diff", s(&diff), "--json"]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let v: serde_json::Value = serde_json::from_slice(&r.stdout).unwrap();
    assert!(v["rmse"].as_f64().unwrap() > 0.0 && v["flip"].as_f64().unwrap() > 0.0);
    assert_eq!(image::open(&diff).unwrap().to_rgb8().dimensions(), (48, 48));
    let same = gridtrace(&["compare", s(&many), s(&many), "--json"]);
    let v: serde_json::Value = serde_json::from_slice(&same.stdout).unwrap();
    assert_eq!((v["rmse"].as_f64(), v["flip"].as_f64()), (Some(0.0), Some(0.0)));
    let r = gridtrace(&["render", s(&scene), "-o", s(&small), "--width", "16", "--height", "16", "-q"]);
    assert!(r.status.success());
    let out = dir.path().join("d2.png");
    assert_refused(&["compare", s(&one), s(&small), "--diff", s(&out)], &out, "sizes differ");
    assert_refused(&["compare", s(&one), s(&dir.path().join("absent.png")), "--diff", s(&out)], &out, "absent.png");
}

#[test]
fn bench_quick_preset_runs_end_to_end_and_writes_json_lines() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("quick.jsonl");
    let plots = dir.path().join("plots");
    let sweep = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/..")).join("benches/sweep-quick.json");
    let r = gridtrace(&["bench", s(&sweep), "--out", s(&out), "--plots", s(&plots), "-q"]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let text = std::fs::read_to_string(&out).unwrap();
    let all: Vec<serde_json::Value> = text.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    let rows: Vec<&serde_json::Value> = all.iter().filter(|r| r["series"] == "sweep").collect();
    assert!(rows.len() >= 6, "{} configurations measured", rows.len());
    for row in &rows {
        for field in ["render_ms_median", "shadow_ms", "primary_tests_per_ray", "grid_bytes", "primary_mrays_per_s"] {
            assert!(row[field].is_number(), "{field} missing in {row}");
        }
        assert!(row["render_ms_median"].as_f64().unwrap() > 0.0);
        // CPU rows: the medians of the render's trace and shade phases (shade includes the
        // shadow rays, so it is positive even where shadow_ms rounds to 0).
        if row["config"]["backend"] == "cpu" {
            let (trace, shade) = (row["trace_ms_median"].as_f64(), row["shade_ms_median"].as_f64());
            assert!(trace.is_some_and(|t| t > 0.0) && shade.is_some_and(|t| t > 0.0), "{row}");
        }
        // Every configuration's image is measured against the scene's reference (none equals it).
        let (rmse, psnr, flip) = (row["rmse"].as_f64(), row["psnr"].as_f64(), row["flip"].as_f64());
        let (rmse, psnr, flip) = (rmse.expect("rmse"), psnr.expect("psnr"), flip.expect("flip"));
        assert!(rmse.is_finite() && rmse > 0.0 && rmse < 1.0, "{row}");
        assert!(psnr.is_finite() && psnr > 0.0 && (psnr - 20.0 * (1.0 / rmse).log10()).abs() < 1e-9, "{row}");
        assert!(flip.is_finite() && flip > 0.0 && flip < 1.0, "{row}");
        assert_eq!(row["reference_spp"], 64);
        assert!(row["reference"].as_str().unwrap().contains("f64 CPU reference"), "{row}");
    }
    // More samples, less error: the error metrics follow the images.
    let by_name = |name: &str| rows.iter().find(|r| r["config"]["name"] == name).unwrap_or_else(|| panic!("{name}"));
    let flip = |name: &str| by_name(name)["flip"].as_f64().unwrap();
    assert!(flip("spp 16") < flip("spp 4") && flip("spp 4") < flip("baseline"));
    assert_eq!(by_name("mailbox off")["rmse"], by_name("baseline")["rmse"], "the mailbox changes no pixel");
    // Adaptive sampling spends fewer samples than uniform 16 for an error close to it.
    let adaptive = by_name("adaptive 0.03, up to 4 + 16");
    assert!(adaptive["primary_rays"].as_u64().unwrap() < by_name("spp 16")["primary_rays"].as_u64().unwrap());
    assert!(flip("adaptive 0.03, up to 4 + 16") < flip("spp 4"), "{adaptive}");
    // Rows with area lights get a reference with area lights, and cast more shadow rays.
    let lit = by_name("light samples 4");
    assert!(lit["flip"].as_f64().unwrap() < 0.2, "{lit}");
    assert!(lit["shadow_rays"].as_u64().unwrap() > by_name("baseline")["shadow_rays"].as_u64().unwrap(), "{lit}");
    let gpu_rows = rows.iter().filter(|r| r["config"]["backend"] == "gpu").count();
    if std::env::var("CI").as_deref() == Ok("true") {
        assert!(gpu_rows >= 2, "under CI=true the GPU configurations must run: {}", String::from_utf8_lossy(&r.stderr));
    }
    // The scaling series: height fields of growing triangle count, the Cornell box at growing sizes.
    let series = |name: &str| all.iter().filter(|r| r["series"] == name).collect::<Vec<_>>();
    let tris: Vec<u64> = series("scaling-triangles").iter().map(|r| r["triangles"].as_u64().unwrap()).collect();
    assert_eq!(tris, vec![968, 4050, 15842]);
    let pixels: Vec<u64> =
        series("scaling-pixels").iter().map(|r| r["width"].as_u64().unwrap() * r["height"].as_u64().unwrap()).collect();
    assert_eq!(pixels, vec![32 * 24, 64 * 48, 128 * 96]);
    // The table on stdout has one row per configuration, and the fitted slopes are printed.
    let stdout = String::from_utf8_lossy(&r.stdout);
    assert_eq!(stdout.lines().filter(|l| l.starts_with("| cornell")).count(), rows.len());
    for needle in ["slope scaling-triangles: render, baseline (cpu) time ~ triangles^", "slope scaling-pixels: render"]
    {
        assert!(stdout.contains(needle), "{needle} not in {stdout}");
    }
    assert_plots(&plots);

    // `plot` draws the same plots from the saved JSON lines, with the same fitted slopes.
    let replot = dir.path().join("replot");
    let again = gridtrace(&["plot", s(&out), "--plots", s(&replot)]);
    assert!(again.status.success(), "{}", String::from_utf8_lossy(&again.stderr));
    let slopes = |text: &str| text.lines().filter(|l| l.starts_with("slope ")).map(str::to_owned).collect::<Vec<_>>();
    assert_eq!(slopes(&String::from_utf8_lossy(&again.stdout)), slopes(&stdout));
    assert_eq!(slopes(&stdout).len(), 3);
    assert_plots(&replot);
    std::fs::write(dir.path().join("bad.jsonl"), format!("{}\n{{\"scene\": 1}}\n", text.lines().next().unwrap()))
        .unwrap();
    let never = dir.path().join("never");
    assert_refused(
        &["plot", s(&dir.path().join("bad.jsonl")), "--plots", s(&never)],
        &never,
        "line 2: not a bench result",
    );

    // Without a font the plots are still drawn (without text), and the note says so.
    let bare = dir.path().join("bare");
    let r = Command::new(env!("CARGO_BIN_EXE_gridtrace"))
        .args(["bench", s(&sweep), "--plots", s(&bare), "-q"])
        .env("GRIDTRACE_FONT", dir.path().join("no-such-font.ttf"))
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    assert!(String::from_utf8_lossy(&r.stderr).contains("no font found"));
    assert_plots(&bare);

    let bad = dir.path().join("bad.json");
    let o = dir.path().join("o.jsonl");
    std::fs::write(&bad, "{\"scenes\": []}").unwrap();
    assert_refused(&["bench", s(&bad), "--out", s(&o)], &o, "invalid sweep");
    let base = r#""scenes": ["x.gltf"], "width": 8, "height": 8, "repetitions": 1, "configs": [{"name": "a"}]"#;
    std::fs::write(&bad, format!("{{{base}, \"colour\": 3}}")).unwrap();
    assert_refused(&["bench", s(&bad), "--out", s(&o)], &o, "unknown field `colour`");
    std::fs::write(&bad, format!("{{{base}, \"scaling_triangles\": {{\"triangle\": [1]}}}}")).unwrap();
    assert_refused(&["bench", s(&bad), "--out", s(&o)], &o, "unknown field `triangle`");
    assert_refused(&["bench", s(&dir.path().join("absent.json")), "--out", s(&o)], &o, "cannot read sweep");
    // A plot directory that cannot be made (a file is in the way) is refused before any work.
    std::fs::write(dir.path().join("file"), "").unwrap();
    let blocked = dir.path().join("file/plots");
    assert_refused(
        &["bench", s(&sweep), "--out", s(&o), "--plots", s(&blocked)],
        &o,
        "cannot create the plot directory",
    );
}

/// The four plots exist, are 800x500 PNGs, and are not blank: drawn pixels of several colors.
fn assert_plots(dir: &Path) {
    for name in gridtrace_cli::plot::PLOT_FILES {
        let img = image::open(dir.join(name)).unwrap_or_else(|e| panic!("{name}: {e}")).to_rgb8();
        assert_eq!(img.dimensions(), (800, 500), "{name}");
        let drawn = img.pixels().filter(|p| p.0 != [255, 255, 255]).count();
        assert!(drawn > 800 * 500 / 50, "{name}: only {drawn} pixels drawn");
        let colors: std::collections::HashSet<[u8; 3]> = img.pixels().map(|p| p.0).collect();
        assert!(colors.len() > 8, "{name}: {} colors", colors.len());
        // Something besides the gray grid: a saturated (colored) data pixel.
        assert!(
            img.pixels().any(|p| p.0.iter().max().unwrap() - p.0.iter().min().unwrap() > 100),
            "{name}: no data drawn"
        );
    }
}

#[test]
fn reference_mode_renders_on_the_cpu_at_64_spp_and_refuses_the_gpu() {
    let dir = tempfile::tempdir().unwrap();
    let scene = some_scene(dir.path());
    let out = dir.path().join("ref.exr");
    let r = gridtrace(&[
        "render",
        s(&scene),
        "-o",
        s(&out),
        "--reference",
        "--width",
        "16",
        "--height",
        "12",
        "--stats",
        "-q",
    ]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let v: serde_json::Value = serde_json::from_slice(&r.stdout).unwrap();
    assert_eq!(v["backend"], "reference");
    assert_eq!(v["spp"], gridtrace::render::REFERENCE_SPP);
    assert_eq!(v["primary_rays"], 16 * 12 * gridtrace::render::REFERENCE_SPP as u64);
    // The reference does not time trace and shade apart: null, never made-up numbers.
    for k in ["trace_ms", "shade_ms", "trace_thread_ms", "shade_thread_ms"] {
        assert!(v["phases"][k].is_null(), "phases.{k} of the reference: {v}");
    }
    assert!(v["phases"]["render_ms"].as_f64().is_some_and(|t| t > 0.0));
    assert!(out.exists());
    let r =
        gridtrace(&["render", s(&scene), "-o", s(&out), "--reference", "--spp", "4", "--stats", "-q", "--width", "16"]);
    let v: serde_json::Value = serde_json::from_slice(&r.stdout).unwrap();
    assert_eq!(v["spp"], 4, "--spp above 1 is kept");
    let bad = dir.path().join("bad.png");
    let r = gridtrace(&["render", s(&scene), "-o", s(&bad), "--reference", "--gpu"]);
    assert!(!r.status.success() && !bad.exists());
}

/// A 40 x 40 square in the plane z = 0 made of four quadrant squares of two triangles each, in
/// quadrant order (-x-y, +x-y, -x+y, +x+y): triangle `p` lies in quadrant `p / 2`.
fn quadrant_plane() -> Vec<[f32; 3]> {
    let mut tris = Vec::new();
    for (x0, y0) in [(-20.0, -20.0), (0.0, -20.0), (-20.0, 0.0), (0.0, 0.0)] {
        let (x1, y1) = (x0 + 20.0, y0 + 20.0);
        tris.extend([[x0, y0, 0.0], [x1, y0, 0.0], [x1, y1, 0.0], [x0, y0, 0.0], [x1, y1, 0.0], [x0, y1, 0.0]]);
    }
    tris
}

/// Checks a render's depth and prim AOVs of [`quadrant_plane`] against docs/cli.md's camera
/// convention evaluated here in f64: every pixel's ray from `eye` through its centre must hit
/// the plane at that distance, in the quadrant its triangle lies in.
fn assert_camera(
    depth: &Path,
    prim: &Path,
    (w, h): (u32, u32),
    eye: [f64; 3],
    target: [f64; 3],
    up: [f64; 3],
    fov: f64,
) {
    let sub = |a: [f64; 3], b: [f64; 3]| [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    let cross =
        |a: [f64; 3], b: [f64; 3]| [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
    let norm = |a: [f64; 3]| {
        let l = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
        [a[0] / l, a[1] / l, a[2] / l]
    };
    let f = norm(sub(target, eye));
    let r = norm(cross(f, up));
    let u = cross(r, f);
    let (wd, hd) = (w as f64, h as f64);
    let tan = (fov / 2.0).tan();
    let (_, _, _, depths) = gridtrace::output::read_pfm(depth).unwrap();
    let (pw, ph, _, prims) = gridtrace::output::read_pfm(prim).unwrap();
    assert_eq!((pw, ph), (w, h));
    let mut checked = 0;
    for y in 0..h {
        for x in 0..w {
            let sx = (2.0 * (x as f64 + 0.5) / wd - 1.0) * tan * wd / hd;
            let sy = (1.0 - 2.0 * (y as f64 + 0.5) / hd) * tan;
            let d = norm([0, 1, 2].map(|a| f[a] + sx * r[a] + sy * u[a]));
            let t = -eye[2] / d[2];
            let (hx, hy) = (eye[0] + t * d[0], eye[1] + t * d[1]);
            let i = (y * w + x) as usize;
            assert!(t > 0.0 && hx.abs() < 20.0 && hy.abs() < 20.0, "pixel ({x}, {y}) should see the plane");
            let got = depths[i] as f64;
            assert!((got - t).abs() <= 1e-4 * t, "pixel ({x}, {y}): depth {got}, expected {t}");
            if hx.abs() > 1e-3 && hy.abs() > 1e-3 {
                let quadrant = (hx > 0.0) as u32 + 2 * (hy > 0.0) as u32;
                assert_eq!(prims[i] as u32 / 2, quadrant, "pixel ({x}, {y}) hits ({hx}, {hy})");
                checked += 1;
            }
        }
    }
    assert!(checked > (w * h) as usize / 2, "too few pixels away from the quadrant edges");
}

#[test]
fn camera_options_place_the_camera_as_documented() {
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("plane.gltf");
    // Two glTF cameras: 0 at (0, 0, 4) turned 30 degrees about y, 1 at (2, 1, 8) looking down -z.
    let (sin, cos) = (15f32.to_radians().sin(), 15f32.to_radians().cos());
    write_gltf(
        &scene,
        &quadrant_plane(),
        None,
        json!({
            "scenes": [{"nodes": [0, 1, 2]}],
            "nodes": [
                {"mesh": 0},
                {"camera": 0, "translation": [0.0, 0.0, 4.0], "rotation": [0.0, sin, 0.0, cos]},
                {"camera": 0, "translation": [2.0, 1.0, 8.0]}
            ],
            "cameras": [{"type": "perspective", "perspective": {"yfov": 0.5, "znear": 0.01}}],
            "extensionsUsed": [], "materials": []
        }),
    );
    let (depth, prim) = (dir.path().join("d.pfm"), dir.path().join("p.pfm"));
    let run = |extra: &[&str], size: (u32, u32)| {
        let out = dir.path().join("c.png");
        let (w, h) = (size.0.to_string(), size.1.to_string());
        let (d, p) = (format!("depth={}", s(&depth)), format!("prim={}", s(&prim)));
        let mut args = vec!["render", s(&scene), "-o", s(&out), "-q", "--width", &w, "--height", &h];
        args.extend(["--aov", &d, "--aov", &p]);
        args.extend(extra);
        let r = gridtrace(&args);
        assert!(r.status.success(), "{extra:?}: {}", String::from_utf8_lossy(&r.stderr));
    };
    // Odd sizes put a pixel centre on the optical axis; the aspect ratio is not 1.
    run(&["--camera", "1"], (33, 21));
    assert_camera(&depth, &prim, (33, 21), [2.0, 1.0, 8.0], [2.0, 1.0, 0.0], [0.0, 1.0, 0.0], 0.5);
    let yaw = 30f64.to_radians();
    run(&[], (20, 30));
    assert_camera(&depth, &prim, (20, 30), [0.0, 0.0, 4.0], [-yaw.sin(), 0.0, 4.0 - yaw.cos()], [0.0, 1.0, 0.0], 0.5);
    // Every override at once, with an up vector that is not perpendicular to the view and turns
    // the image by about 70 degrees.
    let overrides = ["--eye", "1,-2,9", "--target", "0.5,0.5,0", "--up", "1,0.4,0.3", "--fov", "40"];
    run(&overrides, (31, 17));
    assert_camera(&depth, &prim, (31, 17), [1.0, -2.0, 9.0], [0.5, 0.5, 0.0], [1.0, 0.4, 0.3], 40f64.to_radians());
    // --fov alone keeps the scene camera's position and orientation.
    run(&["--camera", "1", "--fov", "20"], (25, 25));
    assert_camera(&depth, &prim, (25, 25), [2.0, 1.0, 8.0], [2.0, 1.0, 0.0], [0.0, 1.0, 0.0], 20f64.to_radians());
}

/// Runs `args` under a pseudo-terminal (util-linux `script`), returning what the terminal saw,
/// or `None` where `script` is not installed.
fn on_terminal(args: &[&str]) -> Option<String> {
    let command = std::iter::once(env!("CARGO_BIN_EXE_gridtrace"))
        .chain(args.iter().copied())
        .map(|a| format!("'{a}'"))
        .collect::<Vec<_>>()
        .join(" ");
    let r = Command::new("script").args(["-qec", &command, "/dev/null"]).output().ok()?;
    assert!(r.status.success(), "{command}: {}", String::from_utf8_lossy(&r.stderr));
    Some(String::from_utf8_lossy(&r.stdout).into_owned())
}

#[test]
fn progress_bar_shows_on_a_terminal_unless_quiet() {
    let dir = tempfile::tempdir().unwrap();
    let scene = some_scene(dir.path());
    let out = dir.path().join("p.png");
    let base = ["render", s(&scene), "-o", s(&out), "--width", "64", "--height", "48"];
    let Some(shown) = on_terminal(&base) else {
        assert!(std::env::var_os("CI").is_none(), "util-linux `script` is needed for this test under CI");
        println!("`script` not installed: skipping");
        return;
    };
    assert!(shown.contains("rendering [") && shown.contains('%'), "no progress bar on a terminal: {shown:?}");
    // Adaptive sampling's two passes advance the same bar to the end.
    let adaptive = on_terminal(&[&base[..], &["--spp", "8", "--adaptive", "0.05"][..]].concat()).unwrap();
    assert!(adaptive.contains("100%"), "the adaptive render's bar does not reach 100%: {adaptive:?}");
    let quiet = on_terminal(&[&base[..], &["--quiet"][..]].concat()).unwrap();
    assert!(!quiet.contains("rendering ["), "--quiet still draws the bar: {quiet:?}");
    // Not a terminal: no bar either (stderr is a pipe here).
    let piped = gridtrace(&base);
    assert!(!String::from_utf8_lossy(&piped.stderr).contains("rendering ["));
}

#[test]
fn two_level_renders_the_same_image_and_reports_both_levels() {
    let dir = tempfile::tempdir().unwrap();
    let scene = some_scene(dir.path());
    let (a, b) = (dir.path().join("grid.png"), dir.path().join("two.png"));
    let size = ["--width", "48", "--height", "36", "--stats", "--quiet"];
    let r = gridtrace(&[&["render", s(&scene), "-o", s(&a), "--accel", "grid"][..], &size].concat());
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let grid: serde_json::Value = serde_json::from_slice(&r.stdout).unwrap();
    let r = gridtrace(&[&["render", s(&scene), "-o", s(&b), "--accel", "two-level"][..], &size].concat());
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let two: serde_json::Value = serde_json::from_slice(&r.stdout).unwrap();
    assert_eq!(image::open(&a).unwrap().to_rgb8(), image::open(&b).unwrap().to_rgb8());
    assert_eq!(grid["accel"], "grid");
    assert_eq!(two["accel"], "two-level");
    assert!(grid["two_level"].is_null() && two["two_level"].is_object());
    for field in ["top_dims", "top_cells", "empty_top_cells", "leaf_cells", "references", "top_density", "build_ms"] {
        assert!(!two["two_level"][field].is_null(), "two_level.{field} missing");
    }
    assert!(two["bytes_per_triangle"].as_f64().unwrap() > 0.0);
    assert!(two["primary"]["top_cells_per_ray"].as_f64().unwrap() > 0.0);
    assert_eq!(grid["primary"]["top_cells_per_ray"].as_f64(), Some(0.0));
    assert_eq!(grid["primary_rays"], two["primary_rays"]);
    // The CPU default is the two-level grid.
    let r = gridtrace(&[&["render", s(&scene), "-o", s(&b)][..], &size].concat());
    let default: serde_json::Value = serde_json::from_slice(&r.stdout).unwrap();
    assert_eq!(default["accel"], "two-level");
}

#[test]
fn two_level_options_refuse_what_they_cannot_do_in_one_line() {
    let dir = tempfile::tempdir().unwrap();
    let scene = some_scene(dir.path());
    let out = dir.path().join("out.png");
    let o = s(&out);
    assert_refused(&["render", s(&scene), "-o", o, "--reference", "--accel", "two-level"], &out, "uniform grid");
    assert_refused(&["render", s(&scene), "-o", o, "--accel", "two-level", "--top-density", "0"], &out, "density");
    assert_refused(&["render", s(&scene), "-o", o, "--accel", "two-level", "--leaf-density", "-2"], &out, "density");
    assert_refused(&["render", s(&scene), "-o", o, "--accel", "three-level"], &out, "three-level");
}
