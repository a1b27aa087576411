//! Textures (docs/design.md, "Textures"): a checker's texels land where the UVs say, through
//! every wrap mode, as base color and as emission, on the CPU and the GPU; the textured shared
//! models agree on both paths; and a scene without textures pays for none: the committed
//! scenes trace exactly the rays and give exactly the images they gave before textures existed.

#[path = "../../tests/gpu_common/mod.rs"]
mod gpu_common;

use std::path::Path;
use std::process::Command;

use base64::Engine;
use glam::{DVec3, Vec3};
use gpu_common::{assert_parity, context};
use gridtrace::camera::Camera;
use gridtrace::gpu::{GpuOptions, GpuTracer};
use gridtrace::grid::{Grid, GridOptions};
use gridtrace::render::{AovSet, CpuTracer, RenderOutput, RenderSettings};
use gridtrace::scene::{self, LightKind, LoadOptions, Scene};
use serde_json::json;

/// Texels per side of the checker.
const N: u32 = 8;
/// The checker's two colors (sRGB bytes): texel (i, j) is `A` when i + j is even. As the
/// metallic-roughness texture, their G (roughness, with factor 1) stays above
/// `scene::GLOSSY_MAX`, so the quad is Lambertian and shows its base color as it is.
const A: [u8; 3] = [255, 224, 0];
const B: [u8; 3] = [0, 200, 255];
/// The quad's UVs: u runs from U0 to U0 + S left to right, v from V0 to V0 + S top to bottom,
/// so the image is seen four times over and every wrap mode matters.
const U0: f64 = -0.5;
const V0: f64 = -0.25;
const S: f64 = 2.0;

fn checker_png() -> Vec<u8> {
    let img = image::RgbaImage::from_fn(N, N, |x, y| {
        let [r, g, b] = if (x + y) % 2 == 0 { A } else { B };
        image::Rgba([r, g, b, 255])
    });
    let mut png = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png).unwrap();
    png
}

fn srgb_to_linear(byte: u8) -> f64 {
    let c = byte as f64 / 255.0;
    if c <= 0.04045 {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    }
}

fn wrap(i: i64, n: i64, mode: u32) -> i64 {
    match mode {
        33071 => i.clamp(0, n - 1),
        33648 => {
            let m = i.rem_euclid(2 * n);
            if m >= n {
                2 * n - 1 - m
            } else {
                m
            }
        }
        _ => i.rem_euclid(n),
    }
}

/// The checker filtered bilinearly at (u, v), in f64: OpenGL's rule (texel centres at
/// half-integers), the wrap mode's folding, sRGB decoded before filtering.
fn expected(u: f64, v: f64, mode: u32) -> DVec3 {
    filtered(u, v, mode, srgb_to_linear)
}

/// The checker filtered bilinearly, its bytes decoded by `decode` first.
fn filtered(u: f64, v: f64, mode: u32, decode: fn(u8) -> f64) -> DVec3 {
    let texel = |i: i64, j: i64| {
        let (i, j) = (wrap(i, N as i64, mode), wrap(j, N as i64, mode));
        let c = if (i + j) % 2 == 0 { A } else { B };
        DVec3::new(decode(c[0]), decode(c[1]), decode(c[2]))
    };
    let (x, y) = (u * N as f64 - 0.5, v * N as f64 - 0.5);
    let (x0, y0) = (x.floor(), y.floor());
    let (fx, fy) = (x - x0, y - y0);
    let (i, j) = (x0 as i64, y0 as i64);
    (texel(i, j) * (1.0 - fx) + texel(i + 1, j) * fx) * (1.0 - fy)
        + (texel(i, j + 1) * (1.0 - fx) + texel(i + 1, j + 1) * fx) * fy
}

/// A glTF quad over [-1, 1]^2 at z = 0 facing +Z, its UVs as the constants say, the checker
/// as its base color texture (`emissive` false: black emission, lit by a directional light of
/// pi lux along -Z, so its radiance is the albedo) or as its emissive texture (black base
/// color, no light). The image is a data URI, or with `in_view` a buffer view.
fn checker_gltf(dir: &Path, mode: u32, emissive: bool, in_view: bool) -> std::path::PathBuf {
    let mut bin = Vec::new();
    let corners = [[-1.0f32, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]];
    for [x, y] in corners {
        [x, y, 0.0].iter().for_each(|c| bin.extend_from_slice(&c.to_le_bytes()));
    }
    for [x, y] in corners {
        let u = (U0 + S * (x as f64 + 1.0) / 2.0) as f32;
        let v = (V0 + S * (1.0 - y as f64) / 2.0) as f32;
        [u, v].iter().for_each(|c| bin.extend_from_slice(&c.to_le_bytes()));
    }
    for i in [0u16, 1, 2, 0, 2, 3] {
        bin.extend_from_slice(&i.to_le_bytes());
    }
    let png = checker_png();
    let image = if in_view {
        bin.extend_from_slice(&png);
        json!({"bufferView": 3, "mimeType": "image/png"})
    } else {
        json!({"uri": format!("data:image/png;base64,{}", base64::engine::general_purpose::STANDARD.encode(&png))})
    };
    let texture = json!({"index": 0});
    let material = if emissive {
        json!({"pbrMetallicRoughness": {"baseColorFactor": [0.0, 0.0, 0.0, 1.0]},
               "emissiveFactor": [1.0, 1.0, 1.0], "emissiveTexture": texture})
    } else {
        // The checker is the metallic-roughness texture too (linear: B metallic, G roughness).
        json!({"pbrMetallicRoughness": {"baseColorTexture": texture, "metallicRoughnessTexture": texture,
                                        "metallicFactor": 0.5, "roughnessFactor": 1.0}})
    };
    let mut nodes = vec![json!({"mesh": 0})];
    let mut lights = json!([]);
    if !emissive {
        nodes.push(json!({"extensions": {"KHR_lights_punctual": {"light": 0}}}));
        lights = json!([{"type": "directional", "intensity": std::f32::consts::PI}]);
    }
    let gltf = json!({
        "asset": {"version": "2.0"},
        "scene": 0,
        "scenes": [{"nodes": (0..nodes.len()).collect::<Vec<_>>()}],
        "nodes": nodes,
        "extensionsUsed": ["KHR_lights_punctual"],
        "extensions": {"KHR_lights_punctual": {"lights": lights}},
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0, "TEXCOORD_0": 1}, "indices": 2, "material": 0}]}],
        "materials": [material],
        "textures": [{"source": 0, "sampler": 0}],
        "samplers": [{"wrapS": mode, "wrapT": mode}],
        "images": [image],
        "buffers": [{"uri": format!("data:application/octet-stream;base64,{}",
                                    base64::engine::general_purpose::STANDARD.encode(&bin)),
                     "byteLength": bin.len()}],
        "bufferViews": [
            {"buffer": 0, "byteOffset": 0, "byteLength": 48},
            {"buffer": 0, "byteOffset": 48, "byteLength": 32},
            {"buffer": 0, "byteOffset": 80, "byteLength": 12},
            {"buffer": 0, "byteOffset": 92, "byteLength": png.len()}
        ],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": 4, "type": "VEC3",
             "min": [-1.0, -1.0, 0.0], "max": [1.0, 1.0, 0.0]},
            {"bufferView": 1, "componentType": 5126, "count": 4, "type": "VEC2"},
            {"bufferView": 2, "componentType": 5123, "count": 6, "type": "SCALAR"}
        ]
    });
    let path = dir.join(format!("checker-{mode}-{emissive}-{in_view}.gltf"));
    std::fs::write(&path, serde_json::to_vec(&gltf).unwrap()).unwrap();
    path
}

const CAMERA: Camera = Camera { eye: Vec3::new(0.0, 0.0, 3.0), target: Vec3::ZERO, up: Vec3::Y, yfov: 0.6 };
const SIZE: u32 = 64;

/// Every pixel that sees the quad shows the checker as the analytic UV of its hit point (the
/// camera ray met with the plane z = 0, in f64) says. Returns the pixels checked.
fn check_checker(name: &str, image: &RenderOutput, mode: u32) -> usize {
    check_mapped_checker(name, image, mode, &|u, v| (u, v))
}

/// [`check_checker`] with the texture coordinates mapped by `map` before the lookup.
fn check_mapped_checker(name: &str, image: &RenderOutput, mode: u32, map: &dyn Fn(f64, f64) -> (f64, f64)) -> usize {
    let frame = CAMERA.frame(SIZE, SIZE).unwrap();
    let prim = image.prim.as_ref().unwrap();
    let (mut checked, mut worst) = (0, 0.0f64);
    for y in 0..SIZE {
        for x in 0..SIZE {
            let i = (y * SIZE + x) as usize;
            if prim[i] < 0.0 {
                continue;
            }
            let ray = frame.ray(x as f32 + 0.5, y as f32 + 0.5);
            let (o, d) = (ray.origin.as_dvec3(), ray.dir.as_dvec3());
            let p = o + d * (-o.z / d.z);
            let (u, v) = map(U0 + S * (p.x + 1.0) / 2.0, V0 + S * (1.0 - p.y) / 2.0);
            let want = expected(u, v, mode);
            let err = (image.color[i].as_dvec3() - want).abs().max_element();
            worst = worst.max(err);
            assert!(
                err < 1e-4,
                "{name}: pixel ({x}, {y}) at uv ({u:.5}, {v:.5}) is {} where the checker gives {want}",
                image.color[i]
            );
            checked += 1;
        }
    }
    println!("{name}: {checked} pixels on the checker, worst error {worst:.2e}");
    assert!(checked > SIZE as usize * SIZE as usize / 2, "{name}: the quad fills too little of the view");
    checked
}

/// Metallic and roughness, looked up at points spread over both triangles, are the factors
/// times the checker's B and G, decoded linearly (not sRGB) and filtered bilinearly.
fn check_metallic_roughness(scene: &Scene, mode: u32) {
    for prim in 0..2 {
        for k in 0..50 {
            let (u, v) = ((k % 7) as f32 / 7.0, (k / 7) as f32 / 8.0);
            let (u, v) = if u + v > 1.0 { (1.0 - u, 1.0 - v) } else { (u, v) };
            let w = 1.0 - u - v;
            let uv = scene.texcoord_at(prim, w, u, v).as_dvec2();
            let want = filtered(uv.x, uv.y, mode, |b| b as f64 / 255.0);
            let got = scene.metallic_roughness_at(prim, w, u, v).as_dvec2();
            let (metallic, roughness) = (0.5 * want.z, want.y);
            assert!(
                (got.x - metallic).abs() < 1e-5 && (got.y - roughness).abs() < 1e-5,
                "{uv}: {got} vs {metallic}, {roughness}"
            );
        }
    }
}

fn load(path: &Path) -> (Scene, Grid) {
    let scene = scene::load(path, &LoadOptions::default()).unwrap();
    let grid = Grid::build(&scene, &GridOptions::default()).unwrap();
    (scene, grid)
}

fn settings() -> RenderSettings {
    RenderSettings {
        width: SIZE,
        height: SIZE,
        aovs: AovSet { depth: true, prim: true, visibility: true },
        ..Default::default()
    }
}

const WRAPS: [(u32, &str); 3] = [(10497, "repeat"), (33071, "clamp-to-edge"), (33648, "mirrored-repeat")];

#[test]
fn checker_texels_land_where_the_uvs_say_on_the_cpu() {
    let dir = tempfile::tempdir().unwrap();
    for (mode, wrap_name) in WRAPS {
        for emissive in [false, true] {
            for in_view in [false, true] {
                let (scene, grid) = load(&checker_gltf(dir.path(), mode, emissive, in_view));
                assert!(scene.has_textures() && scene.images.len() == 1);
                assert_eq!(scene.lights.is_empty(), emissive);
                if !emissive {
                    assert_eq!(scene.lights[0].kind, LightKind::Directional);
                }
                let image =
                    CpuTracer::new(&scene, &grid).render(&CAMERA.frame(SIZE, SIZE).unwrap(), &settings(), &|_| {});
                let what = if emissive { "emissive" } else { "base color" };
                check_checker(&format!("cpu {wrap_name} {what} (image in a view: {in_view})"), &image, mode);
                if !emissive {
                    check_metallic_roughness(&scene, mode);
                }
            }
        }
    }
}

#[test]
fn checker_texels_land_where_the_uvs_say_on_the_gpu() {
    let Some(ctx) = context() else { return };
    let dir = tempfile::tempdir().unwrap();
    for (mode, wrap_name) in WRAPS {
        for emissive in [false, true] {
            let (scene, grid) = load(&checker_gltf(dir.path(), mode, emissive, mode == 10497));
            let frame = CAMERA.frame(SIZE, SIZE).unwrap();
            let mut tracer = GpuTracer::new(&ctx.device, &ctx.queue, &scene, &grid, GpuOptions::default()).unwrap();
            assert!(tracer.textured(), "a textured scene compiles the texture lookups");
            let gpu = tracer.render(&frame, &settings(), &|_| {}).unwrap();
            let what = if emissive { "emissive" } else { "base color" };
            check_checker(&format!("gpu {wrap_name} {what}"), &gpu, mode);
            let cpu = CpuTracer::new(&scene, &grid).render(&frame, &settings(), &|_| {});
            assert_parity(&format!("checker {wrap_name} {what}"), &cpu, &gpu);
        }
    }
}

/// The checker scene at `path` with `KHR_texture_transform` (required) on its base color and
/// emissive slots, not on its metallic-roughness slot, which shares their texture.
fn with_transform(path: &Path, offset: [f64; 2], rotation: f64, scale: [f64; 2]) -> std::path::PathBuf {
    let mut doc: serde_json::Value = serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap();
    let ext = json!({"KHR_texture_transform": {"offset": offset, "rotation": rotation, "scale": scale}});
    for slot in ["/materials/0/pbrMetallicRoughness/baseColorTexture", "/materials/0/emissiveTexture"] {
        if let Some(info) = doc.pointer_mut(slot) {
            info["extensions"] = ext.clone();
        }
    }
    doc["extensionsUsed"].as_array_mut().unwrap().push(json!("KHR_texture_transform"));
    doc["extensionsRequired"] = json!(["KHR_texture_transform"]);
    let out = path.with_extension("transformed.gltf");
    std::fs::write(&out, serde_json::to_vec(&doc).unwrap()).unwrap();
    out
}

/// `KHR_texture_transform`: the checker seen through an offset, a rotation and a scale lands
/// where the extension's matrix (translation x rotation x scale, worked in f64) maps the UVs,
/// through every wrap mode, as base color and emission, on the CPU and the GPU; the GPU's pixels
/// are the CPU's to the bit without a rotation and in 8 bits with one; the metallic-roughness
/// slot sharing the texture stays untransformed; a non-finite transform is one line of error.
#[test]
fn texture_transforms_move_the_texels_where_the_extension_says() {
    let dir = tempfile::tempdir().unwrap();
    let ctx = context();
    for (offset, rotation, scale) in [([0.3, -0.2], 0.0f64, [1.5, 0.75]), ([0.3, -0.2], 0.4, [1.5, 0.75])] {
        let map = |u: f64, v: f64| {
            let (s, c) = rotation.sin_cos();
            (c * scale[0] * u + s * scale[1] * v + offset[0], -s * scale[0] * u + c * scale[1] * v + offset[1])
        };
        for (mode, wrap_name) in WRAPS {
            for emissive in [false, true] {
                let path = with_transform(&checker_gltf(dir.path(), mode, emissive, false), offset, rotation, scale);
                let (scene, grid) = load(&path);
                // One image; the plain texture (which metallic-roughness keeps) and the transformed one.
                assert_eq!((scene.images.len(), scene.textures.len()), (1, 2));
                assert!(scene.textures[1].transform.is_some() && scene.textures[0].transform.is_none());
                let frame = CAMERA.frame(SIZE, SIZE).unwrap();
                let cpu = CpuTracer::new(&scene, &grid).render(&frame, &settings(), &|_| {});
                let what = if emissive { "emissive" } else { "base color" };
                check_mapped_checker(&format!("cpu transformed {wrap_name} {what}"), &cpu, mode, &map);
                if !emissive {
                    check_metallic_roughness(&scene, mode);
                }
                if let Some(ctx) = &ctx {
                    let mut tracer =
                        GpuTracer::new(&ctx.device, &ctx.queue, &scene, &grid, GpuOptions::default()).unwrap();
                    let gpu = tracer.render(&frame, &settings(), &|_| {}).unwrap();
                    check_mapped_checker(&format!("gpu transformed {wrap_name} {what}"), &gpu, mode, &map);
                    let p = assert_parity(
                        &format!("transformed checker {wrap_name} {what} (rotation {rotation})"),
                        &cpu,
                        &gpu,
                    );
                    if rotation == 0.0 {
                        assert_eq!(p.identical, p.pixels, "without a rotation every pixel is bit-identical");
                    }
                }
            }
        }
    }
    let bad = checker_gltf(dir.path(), 10497, false, false);
    let text = std::fs::read_to_string(&bad).unwrap().replace(
        "\"baseColorTexture\":{\"index\":0}",
        "\"baseColorTexture\":{\"index\":0,\"extensions\":{\"KHR_texture_transform\":{\"scale\":[1e39,1]}}}",
    );
    assert!(text.contains("1e39"), "the test edits the slot");
    std::fs::write(&bad, text).unwrap();
    let e = scene::load(&bad, &LoadOptions::default()).unwrap_err().to_string();
    assert!(e.contains("KHR_texture_transform") && e.contains("must be finite") && !e.contains('\n'), "{e}");
}

/// The shared models with textures, as the README of `../shared/models` lists them.
const TEXTURED_MODELS: &[&str] = &[
    "BoxTextured/BoxTextured.gltf",
    "TextureCoordinateTest/TextureCoordinateTest.gltf",
    "Avocado/Avocado.gltf",
    "Duck/Duck.gltf",
    "CesiumMilkTruck/CesiumMilkTruck.gltf",
];

#[test]
fn textured_shared_models_match_on_cpu_and_gpu() {
    let root = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/..")).join("../shared/models");
    if !root.is_dir() {
        println!("../shared/models not present: skipping the textured models");
        return;
    }
    let Some(ctx) = context() else { return };
    for model in TEXTURED_MODELS {
        let path = root.join(model);
        let (scene, camera) = gpu_common::prepare(&path);
        assert!(scene.has_textures(), "{model}: no texture loaded ({:?})", scene.warnings);
        let grid = Grid::build(&scene, &GridOptions::default()).unwrap();
        let (w, h) = (160, 120);
        let frame = camera.frame(w, h).unwrap();
        let settings = RenderSettings { width: w, height: h, ..settings() };
        let cpu = CpuTracer::new(&scene, &grid).render(&frame, &settings, &|_| {});
        let mut tracer = GpuTracer::new(&ctx.device, &ctx.queue, &scene, &grid, GpuOptions::default()).unwrap();
        assert!(tracer.textured());
        let gpu = tracer.render(&frame, &settings, &|_| {}).unwrap();
        let p = assert_parity(model, &cpu, &gpu);
        println!("  {model}: {} of {} px bit-identical", p.identical, p.pixels);
        // The textures change the image: against the factors alone, some hit pixels differ
        // (TextureCoordinateTest's image is white but for its labels: 4.6% of them there).
        let plain = scene::load(&path, &LoadOptions { textures: false, ..Default::default() }).unwrap();
        assert!(!plain.has_textures());
        let untextured = Scene { lights: scene.lights.clone(), ..plain };
        let flat = CpuTracer::new(&untextured, &grid).render(&frame, &settings, &|_| {});
        let hits: Vec<usize> = (0..cpu.color.len()).filter(|&i| cpu.prim.as_ref().unwrap()[i] >= 0.0).collect();
        let changed = hits.iter().filter(|&&i| (cpu.color[i] - flat.color[i]).abs().max_element() > 1e-3).count();
        assert!(
            changed * 100 > hits.len(),
            "{model}: only {changed} of {} hit pixels change with textures",
            hits.len()
        );
        println!("  {model}: {changed} of {} hit pixels differ from the factors alone", hits.len());
    }
}

/// What one committed scene's render gave before textures existed (commit 7256822): camera
/// and shadow rays, the CPU image's FNV-1a hash, and on lavapipe the image's hash (as recorded
/// on the project's machine with the driver below) and its triangle tests of each kind (the
/// CPU's tests follow its traversal, which has changed since; they are checked against the
/// same binary with textures off instead).
struct Before {
    scene: &'static str,
    args: &'static [&'static str],
    rays: (u64, u64),
    /// The CPU image's FNV-1a hash.
    cpu: u64,
    gpu: (u64, u64, u64),
}

const BEFORE: &[Before] = &[
    Before {
        scene: "cornell-box.gltf",
        args: &[],
        rays: (9216, 66848),
        cpu: 0xb13c6608a5f0d31a,
        gpu: (0xb13c6608a5f0d31a, 99801, 1217990),
    },
    Before {
        scene: "cornell-box.gltf",
        args: &["--light-samples", "2", "--spp", "2"],
        rays: (18432, 163710),
        cpu: 0x606df23abbd47d04,
        gpu: (0x7c9c92af144d453d, 198041, 2963538),
    },
    Before {
        scene: "many-nodes.gltf",
        args: &[],
        rays: (6144, 4766),
        cpu: 0xcc1a84c54d24f587,
        gpu: (0xcc1a84c54d24f587, 81502, 117505),
    },
    Before {
        scene: "teapot-stadium.glb",
        args: &[],
        rays: (5184, 8813),
        cpu: 0x295eedb4d128bade,
        gpu: (0x295eedb4d128bade, 84373108, 122584165),
    },
];

/// The lavapipe the GPU hashes were recorded with; elsewhere (lavapipe's division and sqrt
/// code depend on the host CPU) the GPU image is held to parity with the CPU's instead.
const RECORDED_DRIVER: &str = "llvmpipe Mesa 25.0.7-2~bpo12+1 (LLVM 15.0.6)";
const RECORDED_ADAPTER: &str = "llvmpipe (LLVM 15.0.6, 256 bits)";

fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| (h ^ b as u64).wrapping_mul(0x100_0000_01b3))
}

/// Renders `before`'s command to a PFM with `--stats`; returns the file's bytes and the JSON.
fn render(dir: &Path, before: &Before, backend: &str) -> (Vec<u8>, serde_json::Value) {
    render_with(dir, before, backend, &[])
}

/// [`render`] with `extra` arguments.
fn render_with(dir: &Path, before: &Before, backend: &str, extra: &[&str]) -> (Vec<u8>, serde_json::Value) {
    let scene = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/..")).join("scenes").join(before.scene);
    let out = dir.join(format!("{}-{backend}.pfm", before.scene));
    let mut args = vec!["render", scene.to_str().unwrap(), "-o", out.to_str().unwrap(), "--width", "96", "-q"];
    args.extend_from_slice(&[backend, "--stats"]);
    args.extend_from_slice(before.args);
    args.extend_from_slice(extra);
    let r = Command::new(env!("CARGO_BIN_EXE_gridtrace")).args(&args).output().unwrap();
    assert!(r.status.success(), "{args:?}: {}", String::from_utf8_lossy(&r.stderr));
    (std::fs::read(&out).unwrap(), serde_json::from_slice(&r.stdout).unwrap())
}

fn counts(stats: &serde_json::Value) -> (u64, u64, u64, u64) {
    let rays = |k: &str| stats[k]["rays"].as_u64().unwrap();
    let tests = |k: &str| (stats[k]["tests_per_ray"].as_f64().unwrap() * rays(k) as f64).round() as u64;
    (rays("primary"), rays("shadow"), tests("primary"), tests("shadow"))
}

fn assert_untextured(name: &str, stats: &serde_json::Value) {
    assert!(stats["textures"].is_null(), "{name}: {}", stats["textures"]);
    let factors = stats["factors"].as_array().unwrap();
    assert!(!factors.iter().any(|f| f == "textures"), "{name}: paid for textures: {factors:?}");
}

#[test]
fn texture_free_scenes_trace_todays_rays_and_images_on_the_cpu() {
    let dir = tempfile::tempdir().unwrap();
    for before in BEFORE {
        let name = format!("cpu {} {:?}", before.scene, before.args);
        let path = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/..")).join("scenes").join(before.scene);
        assert!(!scene::load(&path, &LoadOptions::default()).unwrap().has_textures(), "{name}");
        let (pfm, stats) = render(dir.path(), before, "--cpu");
        assert_untextured(&name, &stats);
        let (p, s, pt, st) = counts(&stats);
        assert_eq!((p, s), before.rays, "{name}: rays");
        // The CPU's triangle tests follow its traversal, which keeps getting faster: they are
        // held to the same binary's render with textures switched off.
        let (_, off) = render_with(dir.path(), before, "--cpu", &["--textures", "off"]);
        let (_, _, off_pt, off_st) = counts(&off);
        assert_eq!((pt, st), (off_pt, off_st), "{name}: triangle tests with textures on and off");
        assert_eq!(fnv1a(&pfm), before.cpu, "{name}: the image is not the one rendered before textures");
    }
}

#[test]
fn texture_free_scenes_trace_todays_rays_and_images_on_the_gpu() {
    let Some(_ctx) = context() else { return };
    let dir = tempfile::tempdir().unwrap();
    for before in BEFORE {
        let name = format!("gpu {} {:?}", before.scene, before.args);
        // The structure these figures were recorded on (the GPU's default is now two-level).
        let (pfm, stats) = render_with(dir.path(), before, "--gpu", &["--accel", "grid"]);
        assert_untextured(&name, &stats);
        let (p, s, pt, st) = counts(&stats);
        assert_eq!((p, s), before.rays, "{name}: rays");
        assert_eq!((pt, st), (before.gpu.1, before.gpu.2), "{name}: triangle tests");
        let recorded = stats["driver"] == RECORDED_DRIVER && stats["adapter"] == RECORDED_ADAPTER;
        if recorded {
            assert_eq!(fnv1a(&pfm), before.gpu.0, "{name}: the image is not the one rendered before textures");
        } else {
            println!("{name}: driver {} is not the recorded one: parity with the CPU instead", stats["driver"]);
            let (cpu, _) = render(dir.path(), before, "--cpu");
            let read = |bytes: &[u8], tag: &str| {
                let path = dir.path().join(tag);
                std::fs::write(&path, bytes).unwrap();
                gridtrace_cli::metrics::read_linear(&path).unwrap().2
            };
            let (a, b) = (read(&cpu, "a.pfm"), read(&pfm, "b.pfm"));
            let (a, b) = (gridtrace::output::to_srgb8(&a), gridtrace::output::to_srgb8(&b));
            let bad = a.chunks(3).zip(b.chunks(3)).filter(|(x, y)| x.iter().zip(*y).any(|(p, q)| p.abs_diff(*q) > 2));
            assert!(bad.count() * 1000 <= a.len() / 3, "{name}: the GPU image is not within parity of the CPU's");
        }
    }
}

/// The emissive checker quad over a floor (y = -1.2), lit only by it as an area light: the
/// floor's light comes from the texture at each sample's point, so it is dimmer than under the
/// untextured factor (the checker's mean is below 1 in every channel), and the GPU agrees.
fn area_lit_checker(dir: &Path, textured: bool) -> (Scene, Grid) {
    let path = checker_gltf(dir, 10497, true, false);
    let mut scene = scene::load(&path, &LoadOptions { textures: textured, ..Default::default() }).unwrap();
    if !textured {
        // Without the texture the loader leaves the emission out; put the factor back.
        scene.materials[1].emissive = Vec3::ONE;
    }
    let base = scene.positions.len() as u32;
    for [x, z] in [[-3.0, -3.0], [3.0, -3.0], [3.0, 3.0], [-3.0, 3.0]] {
        scene.positions.push(Vec3::new(x, -1.2, z));
    }
    if textured {
        scene.texcoords.resize(scene.positions.len(), glam::Vec2::ZERO);
    }
    for t in [[0, 2, 1], [0, 3, 2]] {
        scene.triangles.push(t.map(|i| base + i));
        scene.triangle_materials.push(0);
    }
    let grid = Grid::build(&scene, &GridOptions::default()).unwrap();
    (scene, grid)
}

const FLOOR_CAMERA: Camera =
    Camera { eye: Vec3::new(0.0, 1.5, 5.0), target: Vec3::new(0.0, -1.0, 0.0), up: Vec3::Y, yfov: 0.9 };

#[test]
fn textured_emitters_light_by_their_texture_as_area_lights() {
    let dir = tempfile::tempdir().unwrap();
    let frame = FLOOR_CAMERA.frame(SIZE, SIZE).unwrap();
    let settings = RenderSettings { spp: 2, ..settings() };
    let floor_light = |scene: &Scene, image: &RenderOutput| {
        let prim = image.prim.as_ref().unwrap();
        let floor: Vec<usize> = (0..prim.len()).filter(|&i| prim[i] >= 2.0).collect();
        assert!(floor.len() > 500, "the floor fills too little of the view");
        assert_eq!(scene.triangle_count(), 4);
        floor.iter().map(|&i| image.color[i]).sum::<Vec3>() / floor.len() as f32
    };
    let (scene, grid) = area_lit_checker(dir.path(), true);
    assert!(scene.lights.is_empty() && scene.has_textures());
    let cpu = CpuTracer::new(&scene, &grid).with_area_lights(8);
    assert_eq!(cpu.area_light_triangles(), 2);
    let textured = cpu.render(&frame, &settings, &|_| {});
    let (plain_scene, plain_grid) = area_lit_checker(dir.path(), false);
    let plain = CpuTracer::new(&plain_scene, &plain_grid).with_area_lights(8).render(&frame, &settings, &|_| {});
    let (lit, full) = (floor_light(&scene, &textured), floor_light(&plain_scene, &plain));
    println!("floor light: textured {lit}, factor only {full}");
    // The checker's mean texel, per channel, of the factor's light (16 x 16 cells over the quad
    // mix evenly as the floor sees them; measured: within 1%).
    let mean = |c: usize| (srgb_to_linear(A[c]) + srgb_to_linear(B[c])) / 2.0;
    let ratio = (lit / full).as_dvec3();
    for (c, r) in ratio.to_array().iter().enumerate() {
        assert!((r / mean(c) - 1.0).abs() < 0.05, "channel {c}: {r} of the factor's light, the mean texel {}", mean(c));
    }
    let Some(ctx) = context() else { return };
    let options = GpuOptions { light_samples: 8, ..GpuOptions::default() };
    let mut tracer = GpuTracer::new(&ctx.device, &ctx.queue, &scene, &grid, options).unwrap();
    assert!(tracer.textured() && tracer.area_light_triangles() == 2);
    let gpu = tracer.render(&frame, &settings, &|_| {}).unwrap();
    assert_parity("area-lit checker floor", &textured, &gpu);
}
