//! The recursive ray tree (Whitted) against known answers: a mirror shows the scene as seen
//! through it (the mirrored scene, rendered directly); a glass slab shifts a line by Snell's
//! offset; total internal reflection past the critical angle; a glass sphere focuses at its
//! focal length (CPU and f64 reference); CPU/GPU parity on mirror and
//! glass scenes and on the shared models that have them; `--max-depth 0` and scenes without
//! mirrors or glass trace exactly the rays of direct light.

#[path = "../../tests/gpu_common/mod.rs"]
mod gpu_common;

use std::path::Path;
use std::process::Command;

use glam::{DVec3, Vec3};
use gpu_common::{assert_parity, context};
use gridtrace::camera::Camera;
use gridtrace::gpu::{GpuOptions, GpuTracer};
use gridtrace::grid::{Grid, GridOptions};
use gridtrace::render::{AovSet, CpuTracer, RenderOutput, RenderSettings};
use gridtrace::scene::{self, LoadOptions, Material, Scene, Specular};

/// A quad (two triangles, counter-clockwise seen from where its normal points) of material
/// `material`: corner `o`, edges `a` and `b` (normal `a x b`).
fn quad(scene: &mut Scene, o: Vec3, a: Vec3, b: Vec3, material: u32) {
    let base = scene.positions.len() as u32;
    scene.positions.extend_from_slice(&[o, o + a, o + a + b, o + b]);
    scene.triangles.extend_from_slice(&[[base, base + 1, base + 2], [base, base + 2, base + 3]]);
    scene.triangle_materials.extend_from_slice(&[material, material]);
}

/// A material index for `m` (and its ray-tree part).
fn material(scene: &mut Scene, m: Material, specular: Option<Specular>) -> u32 {
    scene.materials.push(m);
    if specular.is_some() || !scene.specular.is_empty() {
        scene.specular.resize(scene.materials.len() - 1, None);
        scene.specular.push(specular);
    }
    scene.materials.len() as u32 - 1
}

fn glow(e: f32) -> Material {
    Material { base_color: Vec3::ZERO, emissive: Vec3::splat(e) }
}

fn empty() -> Scene {
    Scene { materials: vec![Material::default()], ..Default::default() }
}

const MIRROR: Specular = Specular { metallic: 1.0, transmission: 0.0, ior: 1.5, thin: true, attenuation: Vec3::ZERO };
const GLASS: Specular = Specular { metallic: 0.0, transmission: 1.0, ior: 1.5, thin: false, attenuation: Vec3::ZERO };

fn settings(width: u32, height: u32) -> RenderSettings {
    RenderSettings {
        width,
        height,
        spp: 1,
        seed: 0x5eed,
        aovs: AovSet { prim: true, depth: true, visibility: true },
        region: None,
    }
}

fn render_cpu(scene: &Scene, camera: &Camera, s: &RenderSettings) -> RenderOutput {
    let grid = Grid::build(scene, &GridOptions::default()).unwrap();
    CpuTracer::new(scene, &grid).render(&camera.frame(s.width, s.height).unwrap(), s, &|_| {})
}

/// Emissive triangles of several brightnesses at z in [3, 4], i.e. behind a camera at z = 2
/// looking down -z; `flip` mirrors them through z = 0.
fn targets(scene: &mut Scene, flip: bool) {
    let f = |v: Vec3| if flip { Vec3::new(v.x, v.y, -v.z) } else { v };
    for (i, &(x, y, z, e)) in
        [(-1.5, -1.0, 3.0, 1.0), (0.2, -0.5, 3.5, 0.5), (-0.4, 0.6, 4.0, 0.25), (1.0, 0.8, 3.2, 0.75)]
            .iter()
            .enumerate()
    {
        let m = material(scene, glow(e), None);
        let o = f(Vec3::new(x, y, z));
        let (a, b) = (f(Vec3::new(1.2, 0.1 * i as f32, 0.0)), f(Vec3::new(0.2, 1.0, 0.3)));
        // The winding flips with the reflection, so the emitters face the same way.
        if flip {
            quad(scene, o, b, a, m);
        } else {
            quad(scene, o, a, b, m);
        }
    }
}

/// A white mirror filling the view at z = 0, the targets behind the camera.
fn mirror_scene() -> (Scene, Camera) {
    let mut scene = empty();
    let m = material(&mut scene, Material { base_color: Vec3::ONE, emissive: Vec3::ZERO }, Some(MIRROR));
    quad(&mut scene, Vec3::new(-20.0, -20.0, 0.0), Vec3::new(40.0, 0.0, 0.0), Vec3::new(0.0, 40.0, 0.0), m);
    targets(&mut scene, false);
    let camera = Camera { eye: Vec3::new(0.1, 0.05, 2.0), target: Vec3::new(0.0, 0.0, 0.0), up: Vec3::Y, yfov: 1.2 };
    (scene, camera)
}

#[test]
fn a_mirror_shows_the_scene_as_seen_from_the_mirrored_eye() {
    let (scene, camera) = mirror_scene();
    assert!(scene.has_ray_tree());
    let s = settings(96, 96);
    let seen = render_cpu(&scene, &camera, &s);
    // The same rays, straight on, into the targets mirrored through the mirror's plane.
    let mut mirrored = empty();
    targets(&mut mirrored, true);
    let direct = render_cpu(&mirrored, &camera, &s);
    let lit = direct.color.iter().filter(|c| c.x > 0.0).count();
    assert!(lit > 500, "the mirrored targets cover only {lit} pixels");
    let differ = seen.color.iter().zip(&direct.color).filter(|(a, b)| (**a - **b).abs().max_element() > 1e-5).count();
    // Pixels whose ray grazes a target's edge may land on either side in the two renders.
    println!("mirror: {lit} lit pixels, {differ} differ");
    assert!(differ * 100 <= lit, "{differ} of {lit} pixels differ from the mirrored scene");
    assert!(seen.reflection.rays == 96 * 96 && seen.refraction.rays == 0, "{:?}", seen.reflection);
    // With no secondary rays the mirror is black (no diffuse part).
    let grid = Grid::build(&scene, &GridOptions::default()).unwrap();
    let none = CpuTracer::new(&scene, &grid).with_max_depth(0).render(&camera.frame(96, 96).unwrap(), &s, &|_| {});
    assert!(none.color.iter().all(|c| *c == Vec3::ZERO) && none.reflection.rays == 0);
}

/// Refracts unit `d` through a plane of unit normal `n` (facing the incoming side), eta = ni / nt.
fn snell(d: DVec3, n: DVec3, eta: f64) -> DVec3 {
    let cos_i = -d.dot(n);
    let cos_t = (1.0 - eta * eta * (1.0 - cos_i * cos_i)).sqrt();
    (d * eta + n * (eta * cos_i - cos_t)).normalize()
}

/// A glass slab between z = -1 and z = -1.5 (its front face towards the camera at the origin),
/// behind it at z = -3 a wall of radiance 0.2 with a line of radiance 1 at |x - 1.2| < 0.1.
fn slab_scene() -> (Scene, Camera) {
    let mut scene = empty();
    let glass = material(&mut scene, Material { base_color: Vec3::ONE, emissive: Vec3::ZERO }, Some(GLASS));
    quad(&mut scene, Vec3::new(-10.0, -10.0, -1.0), Vec3::new(20.0, 0.0, 0.0), Vec3::new(0.0, 20.0, 0.0), glass);
    quad(&mut scene, Vec3::new(-10.0, -10.0, -1.5), Vec3::new(0.0, 20.0, 0.0), Vec3::new(20.0, 0.0, 0.0), glass);
    let (wall, line) = (material(&mut scene, glow(0.2), None), material(&mut scene, glow(1.0), None));
    let up = Vec3::new(0.0, 20.0, 0.0);
    quad(&mut scene, Vec3::new(-10.0, -10.0, -3.0), Vec3::new(11.1, 0.0, 0.0), up, wall);
    quad(&mut scene, Vec3::new(1.1, -10.0, -3.0), Vec3::new(0.2, 0.0, 0.0), up, line);
    quad(&mut scene, Vec3::new(1.3, -10.0, -3.0), Vec3::new(8.7, 0.0, 0.0), up, wall);
    let camera = Camera { eye: Vec3::ZERO, target: Vec3::new(0.7, 0.0, -1.0), up: Vec3::Y, yfov: 0.23 };
    (scene, camera)
}

#[test]
fn a_glass_slab_shifts_a_line_by_the_snell_offset() {
    let (scene, camera) = slab_scene();
    let (w, h) = (240, 60);
    let s = settings(w, h);
    let frame = camera.frame(w, h).unwrap();
    // Two secondary rays: in and out. A sample that chooses a reflection at either face ends
    // black (at the void behind the camera, or at the front face from inside, with no ray left).
    let grid = Grid::build(&scene, &GridOptions::default()).unwrap();
    let image = CpuTracer::new(&scene, &grid).with_max_depth(2).render(&frame, &s, &|_| {});
    let (mut checked, mut straight_differs, mut reflected) = (0, 0, 0);
    for y in 0..h {
        for x in 0..w {
            let ray = frame.ray(x as f32 + 0.5, y as f32 + 0.5);
            let d = ray.dir.as_dvec3();
            // Into the slab at z = -1, out at z = -1.5 (parallel to d again), onto the wall.
            let p1 = d * (-1.0 / d.z);
            let t = snell(d, DVec3::Z, 1.0 / 1.5);
            let p2 = p1 + t * ((-0.5) / t.z);
            let out = snell(t, DVec3::Z, 1.5);
            let p3 = p2 + out * ((-1.5) / out.z);
            let on_line = |x: f64| (x - 1.2).abs() < 0.1;
            let straight = d * (-3.0 / d.z);
            let v = image.color[(y * w + x) as usize].x;
            // A camera sample that chose a reflection.
            if v < 0.05 {
                reflected += 1;
                continue;
            }
            // Pixels within a pixel's footprint of the line's edges may go either way.
            let margin = 0.01;
            if on_line(p3.x - margin) != on_line(p3.x + margin) {
                continue;
            }
            checked += 1;
            assert_eq!(v > 0.6, on_line(p3.x), "pixel ({x}, {y}): {v}, the line at x = {} on the wall", p3.x);
            straight_differs += usize::from(on_line(p3.x) != on_line(straight.x));
        }
    }
    println!(
        "slab: {checked} pixels checked, {straight_differs} where refraction moved the line, {reflected} reflected"
    );
    assert!(checked > w as usize * h as usize * 8 / 10);
    assert!(straight_differs >= 8 * h as usize, "the slab hardly moved the line: the test would not notice");
    // Two faces, F about 4-6% each: some samples reflect, most pass.
    assert!(reflected > 0 && reflected * 5 < (w * h) as usize, "{reflected} reflected");
    assert!(image.refraction.rays > (w * h) as u64 && image.reflection.rays > 0);
}

/// The camera inside glass (below its surface z = 1, whose winding faces up, out of the glass),
/// looking up at 15-75 degrees from the vertical: above, a ceiling of radiance 1; below, a
/// floor of radiance 0.5.
fn tir_scene() -> (Scene, Camera) {
    let mut scene = empty();
    let glass = material(&mut scene, Material { base_color: Vec3::ONE, emissive: Vec3::ZERO }, Some(GLASS));
    quad(&mut scene, Vec3::new(-50.0, -50.0, 1.0), Vec3::new(100.0, 0.0, 0.0), Vec3::new(0.0, 100.0, 0.0), glass);
    let (ceiling, floor) = (material(&mut scene, glow(1.0), None), material(&mut scene, glow(0.5), None));
    quad(&mut scene, Vec3::new(-50.0, -50.0, 2.0), Vec3::new(0.0, 100.0, 0.0), Vec3::new(100.0, 0.0, 0.0), ceiling);
    quad(&mut scene, Vec3::new(-50.0, -50.0, -1.0), Vec3::new(100.0, 0.0, 0.0), Vec3::new(0.0, 100.0, 0.0), floor);
    let camera = Camera { eye: Vec3::ZERO, target: Vec3::new(1.0, 0.0, 1.0), up: Vec3::Y, yfov: 0.29 };
    (scene, camera)
}

#[test]
fn total_internal_reflection_past_the_critical_angle() {
    let (scene, camera) = tir_scene();
    let (w, h) = (200, 50);
    let image = render_cpu(&scene, &camera, &settings(w, h));
    let frame = camera.frame(w, h).unwrap();
    let critical = (1.0f64 / 1.5).asin().to_degrees();
    let (mut total, mut below, mut refracted) = (0, 0, 0);
    for y in 0..h {
        for x in 0..w {
            let d = frame.ray(x as f32 + 0.5, y as f32 + 0.5).dir.as_dvec3();
            let angle = d.z.acos().to_degrees();
            let v = image.color[(y * w + x) as usize].x;
            if angle > critical + 0.5 {
                total += 1;
                assert!((v - 0.5).abs() < 1e-4, "pixel ({x}, {y}) at {angle:.2} degrees: {v}, not the floor");
            } else if angle < critical - 0.5 {
                below += 1;
                refracted += usize::from((v - 1.0).abs() < 1e-3);
            }
        }
    }
    println!("tir: {total} pixels past {critical:.2} degrees, {below} before it, {refracted} of them refracted");
    assert!(total > 200 && below > 200);
    // Before the critical angle most light leaves the glass (Fresnel's share reflects).
    assert!(refracted * 10 > below * 7, "{refracted} of {below}");
}

fn gpu_render(ctx: &gridtrace::gpu::GpuContext, scene: &Scene, camera: &Camera, s: &RenderSettings) -> RenderOutput {
    let grid = Grid::build(scene, &GridOptions::default()).unwrap();
    let mut tracer = GpuTracer::new(&ctx.device, &ctx.queue, scene, &grid, GpuOptions::default()).unwrap();
    assert!(tracer.follows_ray_tree());
    tracer.render(&camera.frame(s.width, s.height).unwrap(), s, &|_| {}).unwrap()
}

fn assert_tree_parity(name: &str, cpu: &RenderOutput, gpu: &RenderOutput) {
    assert_parity(name, cpu, gpu);
    for (kind, c, g) in [
        ("reflection", &cpu.reflection, &gpu.reflection),
        ("refraction", &cpu.refraction, &gpu.refraction),
        ("glossy", &cpu.glossy, &gpu.glossy),
    ] {
        assert_eq!(c.rays, g.rays, "{name}: {kind} rays");
    }
    assert_eq!(cpu.shadow.rays, gpu.shadow.rays, "{name}: shadow rays");
}

#[test]
fn mirror_and_glass_scenes_match_on_cpu_and_gpu() {
    let Some(ctx) = context() else { return };
    for (name, (mut scene, camera), w, h) in
        [("mirror", mirror_scene(), 64, 64), ("slab", slab_scene(), 120, 30), ("tir", tir_scene(), 100, 25)]
    {
        // A light too, so the hits behind mirrors and glass cast shadow rays.
        scene.lights.push(scene.point_light_at(Vec3::new(0.3, 0.2, 0.5)));
        for spp in [1, 4] {
            let s = RenderSettings { spp, ..settings(w, h) };
            let cpu = {
                let grid = Grid::build(&scene, &GridOptions::default()).unwrap();
                CpuTracer::new(&scene, &grid).with_packets(false).render(&camera.frame(w, h).unwrap(), &s, &|_| {})
            };
            let gpu = gpu_render(&ctx, &scene, &camera, &s);
            assert!(cpu.reflection.rays + cpu.refraction.rays > 0, "{name}");
            assert_tree_parity(&format!("{name} spp {spp}"), &cpu, &gpu);
        }
    }
}

fn models() -> Option<std::path::PathBuf> {
    let dir = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/..")).join("../shared/models");
    if dir.exists() {
        Some(dir)
    } else {
        println!("skipping: ../shared/models is absent");
        None
    }
}

const TREE_MODELS: &[&str] = &[
    "MetalRoughSpheresNoTextures/MetalRoughSpheresNoTextures.gltf",
    "TransmissionTest/TransmissionTest.gltf",
    "GlassVaseFlowers/GlassVaseFlowers.gltf",
    "AttenuationTest/AttenuationTest.gltf",
];

#[test]
fn shared_mirror_and_glass_models_follow_the_tree_on_cpu_and_gpu() {
    let Some(dir) = models() else { return };
    let ctx = context();
    for model in TREE_MODELS {
        let path = dir.join(model);
        let (scene, camera) = gpu_common::prepare(&path);
        assert!(scene.has_ray_tree(), "{model}: no mirror or glass found");
        let s = settings(96, 72);
        let grid = Grid::build(&scene, &GridOptions::default()).unwrap();
        let frame = camera.frame(s.width, s.height).unwrap();
        let cpu = CpuTracer::new(&scene, &grid).with_packets(false).render(&frame, &s, &|_| {});
        let flat = CpuTracer::new(&scene, &grid).with_max_depth(0).render(&frame, &s, &|_| {});
        assert!(cpu.reflection.rays + cpu.refraction.rays > 0, "{model}: no secondary ray");
        assert_eq!((flat.reflection.rays, flat.refraction.rays), (0, 0));
        assert_ne!(cpu.color, flat.color, "{model}: the ray tree changed nothing");
        if let Some(ctx) = &ctx {
            let gpu = gpu_render(ctx, &scene, &camera, &s);
            assert_tree_parity(model, &cpu, &gpu);
        }
    }
}

/// The CPU's default path (packets, shadow queries answered in bulk) shades mirrors and glass
/// exactly as single rays do: the same colors, bit for bit, on the analytic scenes and the
/// shared models (the parity tests above trace single rays, to compare counters).
#[test]
fn packets_shade_the_ray_tree_as_single_rays_do() {
    let mut cases: Vec<(String, Scene, Camera, u32, u32)> = Vec::new();
    for (name, (mut scene, camera), w, h) in
        [("mirror", mirror_scene(), 64, 64), ("slab", slab_scene(), 120, 30), ("tir", tir_scene(), 100, 25)]
    {
        scene.lights.push(scene.point_light_at(Vec3::new(0.3, 0.2, 0.5)));
        cases.push((name.into(), scene, camera, w, h));
    }
    if let Some(dir) = models() {
        for model in TREE_MODELS {
            let (scene, camera) = gpu_common::prepare(&dir.join(model));
            cases.push((model.to_string(), scene, camera, 96, 72));
        }
    }
    for (name, scene, camera, w, h) in &cases {
        let s = RenderSettings { spp: 2, ..settings(*w, *h) };
        let grid = Grid::build(scene, &GridOptions::default()).unwrap();
        let frame = camera.frame(*w, *h).unwrap();
        let packets = CpuTracer::new(scene, &grid).render(&frame, &s, &|_| {});
        let single = CpuTracer::new(scene, &grid).with_packets(false).render(&frame, &s, &|_| {});
        assert!(packets.reflection.rays + packets.refraction.rays > 0, "{name}: no secondary ray");
        assert!(packets.color == single.color, "{name}: packets and single rays shade differently");
    }
}

/// `gridtrace render` with `args`; (stdout JSON of `--stats`, the image's bytes).
fn cli(scene: &Path, out: &Path, args: &[&str]) -> (serde_json::Value, Vec<u8>) {
    let mut all =
        vec!["render", scene.to_str().unwrap(), "-o", out.to_str().unwrap(), "--width", "64", "-q", "--stats"];
    all.extend_from_slice(args);
    let r = Command::new(env!("CARGO_BIN_EXE_gridtrace")).args(&all).output().unwrap();
    assert!(r.status.success(), "{all:?}: {}", String::from_utf8_lossy(&r.stderr));
    (serde_json::from_slice(&r.stdout).unwrap(), std::fs::read(out).unwrap())
}

#[test]
fn scenes_without_mirrors_or_glass_and_depth_zero_pay_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let gpu = context().is_some();
    for name in ["cornell-box.gltf", "many-nodes.gltf"] {
        let path = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/..")).join("scenes").join(name);
        let loaded = scene::load(&path, &LoadOptions::default()).unwrap();
        assert!(!loaded.has_ray_tree() && !loaded.has_glossy(), "{name}");
        for backend in if gpu { &["--cpu", "--gpu"][..] } else { &["--cpu"][..] } {
            let (a, image) = cli(&path, &dir.path().join("a.pfm"), &[backend]);
            let (b, flat) = cli(&path, &dir.path().join("b.pfm"), &[backend, "--max-depth", "0"]);
            assert!(a["ray_tree"].is_null(), "{name} {backend}");
            let factors = a["factors"].as_array().unwrap();
            assert!(!factors.iter().any(|f| f == "ray_tree" || f == "glossy"), "{name} {backend}: {factors:?}");
            assert_eq!(image, flat, "{name} {backend}");
            assert_eq!((&a["primary"]["rays"], &a["shadow"]["rays"]), (&b["primary"]["rays"], &b["shadow"]["rays"]));
            // Glossy samples change nothing where no material is glossy: the same rays and
            // image, bit for bit, and no glossy code (the GPU kernel has no HAS_GLOSSY).
            for samples in ["0", "4"] {
                let (g, glossy) = cli(&path, &dir.path().join("g.pfm"), &[backend, "--glossy-samples", samples]);
                assert_eq!(image, glossy, "{name} {backend} --glossy-samples {samples}");
                assert!(g["ray_tree"].is_null() && g["factors"] == a["factors"], "{name} {backend}");
                assert_eq!(
                    (&a["primary"]["rays"], &a["shadow"]["rays"]),
                    (&g["primary"]["rays"], &g["shadow"]["rays"])
                );
            }
        }
    }
    if let Some(ctx) = context() {
        let path = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/..")).join("scenes/cornell-box.gltf");
        let (scene, _) = gpu_common::prepare(&path);
        let grid = Grid::build(&scene, &GridOptions::default()).unwrap();
        let options = GpuOptions { glossy_samples: 4, ..GpuOptions::default() };
        let tracer = GpuTracer::new(&ctx.device, &ctx.queue, &scene, &grid, options).unwrap();
        assert!(!tracer.glossy() && !tracer.follows_ray_tree(), "the Cornell box compiled glossy code");
    }
    // A mirror scene pays, and says so; at depth 0 it traces no secondary ray.
    let Some(models) = models() else { return };
    let path = models.join(TREE_MODELS[0]);
    let (a, _) = cli(&path, &dir.path().join("m.png"), &[]);
    let (b, _) = cli(&path, &dir.path().join("m0.png"), &["--max-depth", "0"]);
    assert!(a["factors"].as_array().unwrap().iter().any(|f| f == "ray_tree"));
    assert!(a["ray_tree"]["reflection"]["rays"].as_u64().unwrap() > 0);
    assert!(b["ray_tree"].is_null());
    assert_eq!(a["primary"]["rays"], b["primary"]["rays"]);
}

#[test]
fn bad_depths_and_materials_are_one_line_errors() {
    let dir = tempfile::tempdir().unwrap();
    let scene = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/..")).join("scenes/cornell-box.gltf");
    let run = |scene: &Path, extra: &[&str]| {
        let out = dir.path().join("x.png");
        let mut args = vec!["render", scene.to_str().unwrap(), "-o", out.to_str().unwrap(), "--width", "8", "-q"];
        args.extend_from_slice(extra);
        let r = Command::new(env!("CARGO_BIN_EXE_gridtrace")).args(&args).output().unwrap();
        let err = String::from_utf8_lossy(&r.stderr).trim().to_owned();
        assert!(!r.status.success() && !out.exists(), "{extra:?} was accepted");
        assert_eq!(err.lines().count(), 1, "{err}");
        err
    };
    assert!(run(&scene, &["--max-depth", "65"]).contains("--max-depth 65"));
    assert!(run(&scene, &["--max-depth", "-1"]).contains("-1"));
    // A negative ior, a transmission above 1.
    let gltf: serde_json::Value = serde_json::from_slice(&std::fs::read(&scene).unwrap()).unwrap();
    for (ext, bad) in [
        ("KHR_materials_ior", serde_json::json!({"ior": -1.5})),
        ("KHR_materials_transmission", serde_json::json!({"transmissionFactor": 2.0})),
    ] {
        let mut g = gltf.clone();
        g["materials"][0]["extensions"] = serde_json::json!({ ext: bad });
        g["materials"][0]["pbrMetallicRoughness"]["roughnessFactor"] = serde_json::json!(0.0);
        let path = dir.path().join("bad.gltf");
        std::fs::write(&path, serde_json::to_vec(&g).unwrap()).unwrap();
        let err = run(&path, &[]);
        assert!(err.contains("material 0"), "{ext}: {err}");
    }
}

#[test]
fn the_f64_reference_follows_the_same_tree() {
    use gridtrace::render::ReferenceTracer;
    for (name, (scene, camera)) in [("mirror", mirror_scene()), ("slab", slab_scene())] {
        let s = RenderSettings { spp: 4, ..settings(48, 24) };
        let grid = Grid::build(&scene, &GridOptions::default()).unwrap();
        let frame = camera.frame(s.width, s.height).unwrap();
        let reference = ReferenceTracer::new(&scene, &grid).render(&frame, &s, &|_| {});
        let flat = ReferenceTracer::new(&scene, &grid).with_max_depth(0).render(&frame, &s, &|_| {});
        let cpu = CpuTracer::new(&scene, &grid).render(&frame, &s, &|_| {});
        let rmse = |a: &RenderOutput, b: &RenderOutput| {
            let sum: f32 = a.color.iter().zip(&b.color).map(|(x, y)| (*x - *y).length_squared()).sum();
            (sum / a.color.len() as f32).sqrt()
        };
        let (close, far) = (rmse(&reference, &cpu), rmse(&flat, &cpu));
        println!("{name}: reference against the CPU {close:.2e}, the reference at depth 0 {far:.2e}");
        assert!(reference.reflection.rays + reference.refraction.rays > 0, "{name}");
        assert!(close < 1e-3 && far > 0.1, "{name}: {close} {far}");
    }
}

/// A glass sphere of radius `r` at the origin (`rings` x `2 rings` facets, smooth normals,
/// wound outwards) and a small emissive square of half-side `w` facing +z at z = -`behind`.
fn ball_lens(r: f32, rings: u32, w: f32, behind: f32) -> Scene {
    let mut scene = empty();
    let glass = material(&mut scene, Material { base_color: Vec3::ONE, emissive: Vec3::ZERO }, Some(GLASS));
    let segments = 2 * rings;
    for i in 0..=rings {
        let theta = std::f64::consts::PI * i as f64 / rings as f64;
        for j in 0..=segments {
            let phi = 2.0 * std::f64::consts::PI * j as f64 / segments as f64;
            let n = DVec3::new(theta.sin() * phi.cos(), theta.cos(), theta.sin() * phi.sin());
            scene.positions.push((n * r as f64).as_vec3());
            scene.normals.push(n.as_vec3());
        }
    }
    let at = |i: u32, j: u32| i * (segments + 1) + j;
    for i in 0..rings {
        for j in 0..segments {
            // Outwards: the phi edge crossed with the theta edge. No facet at the poles' points.
            if i > 0 {
                scene.triangles.push([at(i, j), at(i, j + 1), at(i + 1, j + 1)]);
                scene.triangle_materials.push(glass);
            }
            if i + 1 < rings {
                scene.triangles.push([at(i, j), at(i + 1, j + 1), at(i + 1, j)]);
                scene.triangle_materials.push(glass);
            }
        }
    }
    let base = scene.positions.len();
    let lamp = material(&mut scene, glow(1.0), None);
    quad(&mut scene, Vec3::new(-w, -w, -behind), Vec3::new(2.0 * w, 0.0, 0.0), Vec3::new(0.0, 2.0 * w, 0.0), lamp);
    // The square's corners shade flat (a zero normal), like a primitive without normals.
    scene.normals.resize(base + 4, Vec3::ZERO);
    scene
}

#[test]
fn a_glass_sphere_focuses_at_its_focal_length() {
    // A ball lens of index n and radius r focuses paraxial light at f = n r / (2 (n - 1)) from
    // its centre: 1.5 r for n = 1.5. Seen from far along +z through its central part (entrance
    // heights up to 0.21 r, where spherical aberration moves the focus by about 1%), a square
    // of side 0.01 r behind it catches nearly every pixel's ray when it sits at f (they meet
    // within 0.003 r of the axis there), and fewer the further it is moved either way (0.2 r
    // off, only rays entering within about 0.04 r of the axis reach it).
    let (r, n) = (1.0f32, GLASS.ior);
    let f = n * r / (2.0 * (n - 1.0));
    assert_eq!(f, 1.5);
    let size = 48;
    let s = settings(size, size);
    let distance = 100.0;
    let camera = Camera {
        eye: Vec3::new(0.0, 0.0, distance),
        target: Vec3::ZERO,
        up: Vec3::Y,
        yfov: 2.0 * (0.15 * r / (distance - r)).atan(),
    };
    let lit_at = |behind: f32| -> (usize, usize) {
        let scene = ball_lens(r, 128, 0.005, behind);
        let grid = Grid::build(&scene, &GridOptions::default()).unwrap();
        let frame = camera.frame(size, size).unwrap();
        let cpu = CpuTracer::new(&scene, &grid).render(&frame, &s, &|_| {});
        let reference = gridtrace::render::ReferenceTracer::new(&scene, &grid).render(&frame, &s, &|_| {});
        let lit = |image: &RenderOutput| image.color.iter().filter(|c| c.x > 0.5).count();
        (lit(&cpu), lit(&reference))
    };
    let pixels = (size * size) as usize;
    let planes = [1.3, 1.4, f, 1.6, 1.7];
    let lit: Vec<(usize, usize)> = planes.iter().map(|&z| lit_at(z)).collect();
    for (k, &(cpu, reference)) in lit.iter().enumerate() {
        let z = planes[k];
        // Fresnel sends a few samples back at one of the two faces: they end black.
        if z == f {
            assert!(cpu * 10 >= pixels * 8, "at the focal length {cpu} of {pixels} pixels see the square");
            assert!(reference * 10 >= pixels * 8, "reference at the focal length: {reference} of {pixels}");
        } else {
            assert!(cpu < lit[2].0 && reference < lit[2].1, "at {z}: {cpu} / {reference} pixels, at f: {:?}", lit[2]);
        }
        if (z - f).abs() > 0.15 {
            assert!(cpu * 10 < pixels * 3, "{z} lies 0.2 from the focus but {cpu} of {pixels} pixels see the square");
        }
    }
}
