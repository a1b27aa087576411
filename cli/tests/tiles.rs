//! `--tile i/n` and `gridtrace stitch`: tiles of a large image as independent jobs. A region of
//! the image, rendered alone on either tracer, has exactly the whole render's pixels and AOVs;
//! tiles rendered by the command line and stitched are the whole render's files byte for byte
//! (PNG and PFM, with the features whose samples are hashed by pixel); bad tiles and bad
//! stitches are one line and write nothing.

#[path = "../../tests/gpu_common/mod.rs"]
mod gpu_common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use gridtrace::gpu::{GpuOptions, GpuTracer};
use gridtrace::grid::{Grid, GridOptions};
use gridtrace::render::{AovSet, CpuTracer, Region, RenderOutput, RenderSettings};

fn gridtrace(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_gridtrace")).args(args).output().expect("run gridtrace")
}

fn cornell() -> PathBuf {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/..")).join("scenes/cornell-box.gltf")
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// `whole`'s pixels inside `r` (a region of an image `width` wide), next to `part`'s: equal to
/// the bit, color and every AOV.
fn assert_crop(whole: &RenderOutput, part: &RenderOutput, r: Region, what: &str) {
    assert_eq!((part.width, part.height), (r.width, r.height), "{what}: the output is the region's size");
    let crop = |v: &[f32]| -> Vec<u32> {
        (r.y0..r.y0 + r.height)
            .flat_map(|y| (r.x0..r.x0 + r.width).map(move |x| (y * whole.width + x) as usize))
            .map(|i| v[i].to_bits())
            .collect()
    };
    let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<u32>>();
    let color = |o: &RenderOutput| o.color.iter().flat_map(|c| c.to_array()).collect::<Vec<f32>>();
    let whole_color = color(whole);
    let crop_color: Vec<u32> = (r.y0..r.y0 + r.height)
        .flat_map(|y| (r.x0..r.x0 + r.width).map(move |x| (y * whole.width + x) as usize))
        .flat_map(|i| whole_color[3 * i..3 * i + 3].iter().map(|x| x.to_bits()).collect::<Vec<_>>())
        .collect();
    assert_eq!(crop_color, bits(&color(part)), "{what}: color");
    for (name, a, b) in [
        ("depth", &whole.depth, &part.depth),
        ("prim", &whole.prim, &part.prim),
        ("visibility", &whole.visibility, &part.visibility),
    ] {
        assert_eq!(crop(a.as_ref().unwrap()), bits(b.as_ref().unwrap()), "{what}: {name}");
    }
}

/// A region that starts inside a CPU tile and a GPU workgroup and ends inside others, at 3
/// spp: both tracers give the whole render's pixels there, and count only the region's rays.
#[test]
fn a_region_has_the_whole_renders_pixels_on_both_tracers() {
    let (scene, camera) = gpu_common::prepare(&cornell());
    let grid = Grid::build(&scene, &GridOptions::default()).unwrap();
    let (width, height) = (77, 45);
    let all = AovSet { depth: true, prim: true, visibility: true };
    let whole = RenderSettings { width, height, spp: 3, seed: 0x77, aovs: all, region: None };
    let region = Region { x0: 35, y0: 3, width: 37, height: 29 };
    let part = RenderSettings { region: Some(region), ..whole };
    let frame = camera.frame(width, height).unwrap();
    let cpu = CpuTracer::new(&scene, &grid);
    let (cpu_whole, cpu_part) = (cpu.render(&frame, &whole, &|_| {}), cpu.render(&frame, &part, &|_| {}));
    assert_crop(&cpu_whole, &cpu_part, region, "cpu");
    // 3 samples and the centre ray per pixel.
    assert_eq!(cpu_part.primary.rays, region.pixels() * 4);
    let bad = RenderSettings { region: Some(Region { x0: 60, ..region }), ..whole };
    let e = bad.validate().unwrap_err().to_string();
    assert!(e.contains("not inside the 77x45 image"), "{e}");

    let Some(ctx) = gpu_common::context() else { return };
    let mut gpu = GpuTracer::new(&ctx.device, &ctx.queue, &scene, &grid, GpuOptions::default()).unwrap();
    let gpu_whole = gpu.render(&frame, &whole, &|_| {}).unwrap();
    let gpu_part = gpu.render(&frame, &part, &|_| {}).unwrap();
    assert_crop(&gpu_whole, &gpu_part, region, "gpu");
    assert_eq!(gpu_part.primary.rays, cpu_part.primary.rays);
}

/// Tiles from the command line, stitched: the whole render's PNG and PFM files, byte for
/// byte, with area-light samples, a bounce and a thin lens (all hashed by pixel), on the CPU
/// and on the GPU.
#[test]
fn tiles_stitched_are_the_whole_render_byte_for_byte() {
    let dir = tempfile::tempdir().unwrap();
    let view = [
        "--width",
        "64",
        "--height",
        "50",
        "--spp",
        "3",
        "--light-samples",
        "2",
        "--bounces",
        "1",
        "--aperture",
        "0.05",
        "-q",
    ];
    let backends: &[&str] = if gpu_common::context().is_some() { &["--cpu", "--gpu"] } else { &["--cpu"] };
    for &backend in backends {
        let whole_png = dir.path().join("whole.png");
        let whole_pfm = dir.path().join("whole.pfm");
        let out = gridtrace(
            &[
                &["render", s(&cornell()), "-o", s(&whole_png), "--aov", &format!("depth={}", s(&whole_pfm))][..],
                &view,
                &[backend],
            ]
            .concat(),
        );
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let count = 3;
        let (mut pngs, mut pfms) = (Vec::new(), Vec::new());
        for i in 0..count {
            let (png, pfm) = (dir.path().join(format!("t{i}.png")), dir.path().join(format!("t{i}.pfm")));
            let tile = format!("{i}/{count}");
            let out = gridtrace(
                &[
                    &["render", s(&cornell()), "-o", s(&png), "--aov", &format!("depth={}", s(&pfm)), "--tile", &tile]
                        [..],
                    &view,
                    &[backend, "--stats"],
                ]
                .concat(),
            );
            assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
            let stats: serde_json::Value = serde_json::from_slice(&out.stdout).expect("stats JSON");
            let t = &stats["tile"];
            assert_eq!((t["index"].as_u64(), t["count"].as_u64()), (Some(i), Some(count)), "{t}");
            // 50 rows in 3: 16, 17, 17.
            assert_eq!(t["first_row"].as_u64(), Some([0, 16, 33][i as usize]), "{t}");
            assert_eq!(t["image_height"].as_u64(), Some(50), "{t}");
            pngs.push(png);
            pfms.push(pfm);
        }
        for (tiles, whole, name) in [(&pngs, &whole_png, "stitched.png"), (&pfms, &whole_pfm, "stitched.pfm")] {
            let stitched = dir.path().join(name);
            let args: Vec<&str> =
                ["stitch", "-o", s(&stitched)].into_iter().chain(tiles.iter().map(|p| s(p))).collect();
            let out = gridtrace(&args);
            assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
            assert!(
                std::fs::read(&stitched).unwrap() == std::fs::read(whole).unwrap(),
                "{backend}: {name} differs from the whole render"
            );
        }
    }
}

/// Bad tiles and bad stitches: one line, exit 1, no file.
#[test]
fn bad_tiles_and_stitches_are_one_line_and_write_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let png = dir.path().join("x.png");
    let small = ["--width", "16", "--height", "8", "-q"];
    for (flags, message) in [
        (&["--tile", "3/3"][..], "must be I/N"),
        (&["--tile", "1/0"], "must be I/N"),
        (&["--tile", "one/two"], "must be I/N"),
        (&["--tile", "0/9"], "only 8 rows"),
        (&["--tile", "0/2", "--spp", "8", "--adaptive", "0.1"], "does not go with --adaptive"),
    ] {
        let out = gridtrace(&[&["render", s(&cornell()), "-o", s(&png)][..], &small, flags].concat());
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{flags:?}: {err}");
        assert!(err.contains(message) && err.trim().lines().count() == 1, "{flags:?}: {err}");
        assert!(!png.exists(), "{flags:?} wrote a file");
    }
    // Two tiles of different widths, a missing tile, mixed formats: one line, nothing written.
    let (a, b) = (dir.path().join("a.png"), dir.path().join("b.png"));
    for (path, width) in [(&a, "16"), (&b, "12")] {
        let out = gridtrace(&["render", s(&cornell()), "-o", s(path), "--width", width, "--height", "8", "-q"]);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    }
    let out_png = dir.path().join("out.png");
    let missing = dir.path().join("missing.png");
    let pfm = dir.path().join("c.pfm");
    for (tiles, message) in
        [(vec![&a, &b], "pixels wide"), (vec![&a, &missing], "missing.png"), (vec![&a, &pfm], "not the format")]
    {
        let args: Vec<&str> = ["stitch", "-o", s(&out_png)].into_iter().chain(tiles.iter().map(|p| s(p))).collect();
        let out = gridtrace(&args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{tiles:?}: {err}");
        assert!(err.contains(message) && err.trim().lines().count() == 1, "{tiles:?}: {err}");
        assert!(!out_png.exists());
    }
}
