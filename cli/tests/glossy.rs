//! Glossy materials (GGX, glTF's metallic-roughness BRDF; docs/design.md, "Glossy materials")
//! against known answers: a point light's highlight on a glossy plane has the closed form at
//! the mirror point; a white metal floor in a uniformly glowing box converges to GGX-Smith's
//! directional albedo, computed here by quadrature; roughness towards 0 approaches the mirror's
//! image; `--glossy-samples 0` leaves the direct light alone and N samples cut the variance
//! about N-fold; CPU and GPU agree on glossy scenes, ray kind by ray kind; the loader's
//! cut-off; bad values are one line of error.

#[path = "../../tests/gpu_common/mod.rs"]
mod gpu_common;

use std::f64::consts::PI;
use std::path::Path;
use std::process::Command;

use glam::{DVec3, Vec3};
use gpu_common::{assert_parity, context};
use gridtrace::camera::Camera;
use gridtrace::gpu::{GpuContext, GpuOptions, GpuTracer};
use gridtrace::grid::{Grid, GridOptions};
use gridtrace::render::{AovSet, CpuTracer, ReferenceTracer, RenderOutput, RenderSettings};
use gridtrace::scene::{self, Glossy, Light, LightKind, LoadOptions, Material, Scene, Specular};

/// A quad (two triangles, counter-clockwise seen from where its normal points) of material
/// `material`: corner `o`, edges `a` and `b` (normal `a x b`).
fn quad(scene: &mut Scene, o: Vec3, a: Vec3, b: Vec3, material: u32) {
    let base = scene.positions.len() as u32;
    scene.positions.extend_from_slice(&[o, o + a, o + a + b, o + b]);
    scene.triangles.extend_from_slice(&[[base, base + 1, base + 2], [base, base + 2, base + 3]]);
    scene.triangle_materials.extend_from_slice(&[material, material]);
}

/// A material index for `m`, with its ray-tree part or glossy part.
fn material(scene: &mut Scene, m: Material, specular: Option<Specular>, glossy: Option<Glossy>) -> u32 {
    scene.materials.push(m);
    let n = scene.materials.len();
    if specular.is_some() || !scene.specular.is_empty() {
        scene.specular.resize(n - 1, None);
        scene.specular.push(specular);
    }
    if glossy.is_some() || !scene.glossy.is_empty() {
        scene.glossy.resize(n - 1, None);
        scene.glossy.push(glossy);
    }
    n as u32 - 1
}

fn glow(e: f32) -> Material {
    Material { base_color: Vec3::ZERO, emissive: Vec3::splat(e) }
}

fn empty() -> Scene {
    Scene { materials: vec![Material::default()], ..Default::default() }
}

fn settings(width: u32, height: u32, spp: u32) -> RenderSettings {
    RenderSettings { width, height, spp, seed: 0x5eed, aovs: AovSet::default(), region: None }
}

fn cpu(scene: &Scene, camera: &Camera, s: &RenderSettings, glossy_samples: u32) -> RenderOutput {
    let grid = Grid::build(scene, &GridOptions::default()).unwrap();
    let frame = camera.frame(s.width, s.height).unwrap();
    CpuTracer::new(scene, &grid).with_glossy_samples(glossy_samples).render(&frame, s, &|_| {})
}

fn mean(image: &[Vec3]) -> f64 {
    image.iter().map(|c| c.x as f64).sum::<f64>() / image.len() as f64
}

/// GGX's distribution, written out independently of the renderer's.
fn ggx(alpha: f64, cos_h: f64) -> f64 {
    let tan2 = (1.0 - cos_h * cos_h) / (cos_h * cos_h);
    let a2 = alpha * alpha;
    a2 / (PI * cos_h.powi(4) * (a2 + tan2).powi(2))
}

/// Smith's Lambda for GGX at a direction of cosine `cos` with the normal.
fn lambda(alpha: f64, cos: f64) -> f64 {
    let tan2 = (1.0 - cos * cos) / (cos * cos);
    ((1.0 + alpha * alpha * tan2).sqrt() - 1.0) / 2.0
}

/// The height-correlated masking-shadowing G2 = 1 / (1 + Lambda(v) + Lambda(l)).
fn g2(alpha: f64, cos_o: f64, cos_l: f64) -> f64 {
    1.0 / (1.0 + lambda(alpha, cos_o) + lambda(alpha, cos_l))
}

// ---------------------------------------------------------------------------------------------
// The highlight of a point light.

/// A glossy plane z = 0 (base `c`, `metallic`, `roughness`), a point light of intensity 10 at
/// (1, 0, 2) and the camera at (-1, 0, 2) looking at the origin, the mirror point: the centre
/// pixel of an odd-sized image sees it.
fn highlight_scene(c: Vec3, metallic: f32, roughness: f32) -> (Scene, Camera) {
    let mut scene = empty();
    let m = material(
        &mut scene,
        Material { base_color: c, emissive: Vec3::ZERO },
        None,
        Some(Glossy { metallic, roughness }),
    );
    quad(&mut scene, Vec3::new(-10.0, -10.0, 0.0), Vec3::new(20.0, 0.0, 0.0), Vec3::new(0.0, 20.0, 0.0), m);
    scene.lights.push(Light {
        kind: LightKind::Point,
        position: Vec3::new(1.0, 0.0, 2.0),
        direction: -Vec3::Z,
        color: Vec3::ONE,
        intensity: 10.0,
        range: None,
    });
    let camera = Camera { eye: Vec3::new(-1.0, 0.0, 2.0), target: Vec3::ZERO, up: Vec3::Y, yfov: 0.2 };
    (scene, camera)
}

/// The radiance at the mirror point: `I / r^2 * cos * (D G F / (4 cos_i cos_o) + diffuse)` with
/// `D = 1 / (pi alpha^2)` at h = n, Schlick's F with F0 = mix(0.04, c, metallic) and the
/// dielectric's Lambertian part `(1 - metallic)(1 - F_dielectric) c / pi`.
fn highlight(c: Vec3, metallic: f32, roughness: f32) -> DVec3 {
    let (c, m) = (c.as_dvec3(), metallic as f64);
    let alpha = (roughness as f64).powi(2);
    let (r2, cos) = (5.0, 2.0 / 5f64.sqrt());
    let d = 1.0 / (PI * alpha * alpha);
    let s = (1.0 - cos).powi(5);
    let f0 = DVec3::splat(0.04) * (1.0 - m) + c * m;
    let f = f0 + (DVec3::ONE - f0) * s;
    let specular = f * (d * g2(alpha, cos, cos) / (4.0 * cos * cos));
    let diffuse = c * ((1.0 - m) * (1.0 - (0.04 + 0.96 * s)) / PI);
    (specular + diffuse) * (10.0 / r2 * cos)
}

#[test]
fn a_point_lights_highlight_has_the_closed_form_at_the_mirror_point() {
    let ctx = context();
    let c = Vec3::new(0.75, 0.5, 0.25);
    let s = settings(33, 33, 1);
    let centre = (16 * 33 + 16) as usize;
    for (metallic, roughness) in [(0.0, 0.5), (1.0, 0.5), (0.5, 0.25), (1.0, 0.125), (0.0, 0.625), (1.0, 0.05)] {
        let (scene, camera) = highlight_scene(c, metallic, roughness);
        assert!(scene.has_glossy());
        let want = highlight(c, metallic, roughness);
        let got = cpu(&scene, &camera, &s, 1).color[centre].as_dvec3();
        let grid = Grid::build(&scene, &GridOptions::default()).unwrap();
        let frame = camera.frame(33, 33).unwrap();
        let reference = ReferenceTracer::new(&scene, &grid).render(&frame, &s, &|_| {}).color[centre].as_dvec3();
        let rel = |x: DVec3| ((x - want) / want).abs().max_element();
        println!(
            "metallic {metallic}, roughness {roughness}: closed form {want:.6?}, CPU {got:.6?} ({:.1e}), reference \
             ({:.1e})",
            rel(got),
            rel(reference)
        );
        assert!(rel(got) < 1e-5, "CPU {got} vs {want}");
        assert!(rel(reference) < 1e-6, "reference {reference} vs {want}");
        if let Some(ctx) = ctx.as_ref().filter(|_| roughness < 0.2) {
            // The GPU's BRDF, through its packets' point-light shading (no ray tree) and
            // through the tree's.
            for (packets, max_depth) in [(true, 0), (false, 5)] {
                let options = GpuOptions { packets, max_depth, ..GpuOptions::default() };
                let gpu = gpu_render(ctx, &scene, &camera, &s, options).color[centre].as_dvec3();
                assert!(rel(gpu) < 1e-5, "GPU (packets {packets}, max depth {max_depth}) {gpu} vs {want}");
            }
        }
    }
    // A rough (Lambertian) plane's point is albedo / pi times the irradiance, as before.
    let (scene, camera) = highlight_scene(c, 0.0, 0.75);
    assert!(!scene.glossy.iter().flatten().any(|g| gridtrace::scene::glossy_alpha(g.roughness).is_some()));
    let lambert = c.as_dvec3() / PI * (10.0 / 5.0 * (2.0 / 5f64.sqrt()));
    let got = cpu(&scene, &camera, &s, 1).color[centre].as_dvec3();
    assert!(((got - lambert) / lambert).abs().max_element() < 1e-5, "{got} vs {lambert}");
}

// ---------------------------------------------------------------------------------------------
// The directional albedo.

/// A closed box [-10, 10] x [-1, 1]^2 whose walls glow with radiance 1 (black base), the floor
/// z = -1 a white metal (F0 = 1) of `roughness`; the camera, 1.5 above the floor near one end,
/// looks at it at `theta` from its normal, through a field of view of 0.002 radians.
fn albedo_box(roughness: f32, theta: f64) -> (Scene, Camera) {
    let mut scene = empty();
    let floor = material(
        &mut scene,
        Material { base_color: Vec3::ONE, emissive: Vec3::ZERO },
        None,
        Some(Glossy { metallic: 1.0, roughness }),
    );
    let wall = material(&mut scene, glow(1.0), None, None);
    let (x, y, z) = (Vec3::X * 20.0, Vec3::Y * 2.0, Vec3::Z * 2.0);
    let o = Vec3::new(-10.0, -1.0, -1.0);
    quad(&mut scene, o, x, y, floor);
    quad(&mut scene, o + z, y, x, wall);
    quad(&mut scene, o, z, x, wall);
    quad(&mut scene, o + y, x, z, wall);
    quad(&mut scene, o, y, z, wall);
    quad(&mut scene, o + x, z, y, wall);
    let eye = Vec3::new(-8.0, 0.0, 0.5);
    let target = eye + Vec3::new(1.5 * theta.tan() as f32, 0.0, -1.5);
    let camera = Camera { eye, target, up: Vec3::Y, yfov: 0.002 };
    (scene, camera)
}

/// GGX-Smith's directional albedo for F = 1 at view angle `theta`: the integral over the
/// upper hemisphere of l of `D G2 / (4 cos_o)`, taken over half-vectors h (`dl = 4 (v.h) dh`)
/// by the midpoint rule. Also returns the integral of `D cos_h` (1 for a normalised D).
fn albedo_quadrature(alpha: f64, theta: f64) -> (f64, f64) {
    let v = DVec3::new(theta.sin(), 0.0, theta.cos());
    let (nt, np) = (6000, 720);
    let (dt, dp) = (0.5 * PI / nt as f64, 2.0 * PI / np as f64);
    let (mut albedo, mut norm) = (0.0, 0.0);
    for i in 0..nt {
        let th = (i as f64 + 0.5) * dt;
        let (sin, cos) = th.sin_cos();
        let d = ggx(alpha, cos) * sin * dt * dp;
        norm += d * cos * np as f64;
        for k in 0..np {
            let ph = (k as f64 + 0.5) * dp;
            let h = DVec3::new(sin * ph.cos(), sin * ph.sin(), cos);
            let vh = v.dot(h);
            let l = h * (2.0 * vh) - v;
            if vh <= 0.0 || l.z <= 0.0 {
                continue;
            }
            albedo += d * g2(alpha, v.z, l.z) * vh / v.z;
        }
    }
    (albedo, norm)
}

#[test]
fn a_white_metal_in_a_glowing_box_converges_to_the_ggx_directional_albedo() {
    let ctx = context();
    let (w, h, spp) = (8, 8, 1024);
    let s = settings(w, h, spp);
    for (roughness, theta_deg) in [(0.5f32, 30.0f64), (0.5, 70.0), (0.7, 60.0)] {
        let theta = theta_deg.to_radians();
        let alpha = (roughness as f64).powi(2);
        let (want, norm) = albedo_quadrature(alpha, theta);
        assert!((norm - 1.0).abs() < 1e-4, "the quadrature integrates D cos to {norm}");
        let (scene, camera) = albedo_box(roughness, theta);
        let check = |what: &str, image: &RenderOutput| {
            let got = mean(&image.color);
            // The standard error of the mean, from the spread of the pixels' means.
            let var = image.color.iter().map(|c| (c.x as f64 - got).powi(2)).sum::<f64>() / (w * h - 1) as f64;
            let tolerance = 4.0 * (var / (w * h) as f64).sqrt() + 2e-4;
            println!(
                "roughness {roughness}, {theta_deg} degrees, {what}: {got:.5} vs quadrature {want:.5} (tolerance {tolerance:.5})"
            );
            assert!(tolerance < 0.01, "{what}: the tolerance {tolerance} proves nothing");
            assert!((got - want).abs() < tolerance, "{what}: {got} vs {want}");
        };
        let one = cpu(&scene, &camera, &s, 1);
        // One glossy ray per camera sample, but where it would leave below the floor.
        let samples = (w * h * spp) as u64;
        assert!(one.glossy.rays <= samples && one.glossy.rays * 2 > samples, "{} glossy rays", one.glossy.rays);
        check("CPU", &one);
        check("CPU, 4 glossy samples", &cpu(&scene, &camera, &s, 4));
        let grid = Grid::build(&scene, &GridOptions::default()).unwrap();
        let frame = camera.frame(w, h).unwrap();
        let reference = ReferenceTracer::new(&scene, &grid).render(&frame, &s, &|_| {});
        check("reference", &reference);
        if let Some(ctx) = &ctx {
            let gpu = gpu_render(ctx, &scene, &camera, &s, GpuOptions { glossy_samples: 4, ..GpuOptions::default() });
            check("GPU, 4 glossy samples", &gpu);
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Towards the mirror; glossy samples off; the variance.

/// Emissive quads of several brightnesses behind a camera at z = 2 looking down -z, and at z = 0
/// a white metal plane filling the view: a mirror (`None`) or glossy of `roughness`; with
/// `light`, a point light too.
fn targets_scene(roughness: Option<f32>, light: bool) -> (Scene, Camera) {
    let mut scene = empty();
    let white = Material { base_color: Vec3::new(0.9, 0.8, 0.7), emissive: Vec3::ZERO };
    let plane = match roughness {
        None => {
            let mirror = Specular { metallic: 1.0, transmission: 0.0, ior: 1.5, thin: true, attenuation: Vec3::ZERO };
            material(&mut scene, white, Some(mirror), None)
        }
        Some(roughness) => material(&mut scene, white, None, Some(Glossy { metallic: 1.0, roughness })),
    };
    quad(&mut scene, Vec3::new(-20.0, -20.0, 0.0), Vec3::new(40.0, 0.0, 0.0), Vec3::new(0.0, 40.0, 0.0), plane);
    for (i, &(x, y, z, e)) in
        [(-1.5, -1.0, 3.0, 1.0), (0.2, -0.5, 3.5, 0.5), (-0.4, 0.6, 4.0, 0.25), (1.0, 0.8, 3.2, 0.75)]
            .iter()
            .enumerate()
    {
        let m = material(&mut scene, glow(e), None, None);
        quad(&mut scene, Vec3::new(x, y, z), Vec3::new(1.2, 0.1 * i as f32, 0.0), Vec3::new(0.2, 1.0, 0.3), m);
    }
    if light {
        scene.lights.push(scene.point_light_at(Vec3::new(0.3, 0.2, 1.5)));
    }
    let camera = Camera { eye: Vec3::new(0.1, 0.05, 2.0), target: Vec3::ZERO, up: Vec3::Y, yfov: 1.2 };
    (scene, camera)
}

fn rmse(a: &RenderOutput, b: &RenderOutput) -> f64 {
    let sum: f64 = a.color.iter().zip(&b.color).map(|(x, y)| (*x - *y).as_dvec3().length_squared()).sum();
    (sum / a.color.len() as f64).sqrt()
}

#[test]
fn roughness_towards_zero_approaches_the_mirror() {
    let s = settings(64, 64, 4);
    let (mirror, camera) = targets_scene(None, false);
    let mirror = cpu(&mirror, &camera, &s, 1);
    let mut last = f64::MAX;
    for roughness in [0.6, 0.4, 0.2, 0.1, 0.05] {
        let (scene, camera) = targets_scene(Some(roughness), false);
        let image = cpu(&scene, &camera, &s, 1);
        let e = rmse(&image, &mirror);
        println!("roughness {roughness}: RMSE against the mirror {e:.4}, {} glossy rays", image.glossy.rays);
        assert!(image.glossy.rays > 0 && image.reflection.rays == 0);
        assert!(e < last, "roughness {roughness}: {e} is not closer to the mirror than {last}");
        last = e;
    }
    // At the smallest roughness the reflection is nearly the mirror's (Schlick's F, Smith's
    // G2 / G1 near 1): what differs is the targets' edges, where a sample's direction off the
    // mirror's by about alpha may fall either side.
    assert!(last < 0.05, "{last}");
}

#[test]
fn glossy_samples_zero_leaves_the_direct_light_alone() {
    let (scene, camera) = targets_scene(Some(0.3), true);
    let s = settings(48, 48, 2);
    let grid = Grid::build(&scene, &GridOptions::default()).unwrap();
    let frame = camera.frame(48, 48).unwrap();
    let render = |samples: u32, depth: u32| {
        CpuTracer::new(&scene, &grid).with_glossy_samples(samples).with_max_depth(depth).render(&frame, &s, &|_| {})
    };
    let off = render(0, 5);
    let direct = render(1, 0);
    assert_eq!(off.glossy.rays, 0);
    assert!(off.color == direct.color, "--glossy-samples 0 is not the direct light alone");
    // The direct light is the BRDF's: a highlight of the light, and no image of the targets.
    assert!(off.color.iter().any(|c| c.x > 0.0));
    let on = render(1, 5);
    assert!(on.glossy.rays > 0 && on.color != off.color);
    assert!(mean(&on.color) > mean(&off.color) + 0.01, "the glossy rays add the targets' light");
}

#[test]
fn glossy_samples_cut_the_variance_about_n_fold() {
    // At one sample per pixel (the pixel centre) the only noise is the glossy rays'; the mean
    // squared error against a converged image falls as 1/N (or faster: the directions are
    // stratified).
    let (scene, camera) = targets_scene(Some(0.35), false);
    let s = settings(48, 48, 1);
    let converged: Vec<Vec3> = {
        let runs: Vec<RenderOutput> =
            (0..4).map(|seed| cpu(&scene, &camera, &RenderSettings { seed, ..s }, 64)).collect();
        (0..runs[0].color.len()).map(|i| runs.iter().map(|r| r.color[i]).sum::<Vec3>() / 4.0).collect()
    };
    let mse = |n: u32| {
        let mut sum = 0.0;
        for seed in 10..14 {
            let image = cpu(&scene, &camera, &RenderSettings { seed, ..s }, n);
            sum += image.color.iter().zip(&converged).map(|(a, b)| (*a - *b).as_dvec3().length_squared()).sum::<f64>();
        }
        sum / (4 * converged.len()) as f64
    };
    let (one, four, sixteen) = (mse(1), mse(4), mse(16));
    println!(
        "MSE: 1 glossy sample {one:.3e}, 4: {four:.3e} ({:.2}x less), 16: {sixteen:.3e} ({:.2}x less than 4)",
        one / four,
        four / sixteen
    );
    assert!(one / four > 3.0 && one / four < 12.0, "{one} / {four}");
    assert!(four / sixteen > 2.5, "{four} / {sixteen}");
}

// ---------------------------------------------------------------------------------------------
// CPU and GPU.

fn gpu_render(
    ctx: &GpuContext,
    scene: &Scene,
    camera: &Camera,
    s: &RenderSettings,
    options: GpuOptions,
) -> RenderOutput {
    gpu_renders(ctx, scene, camera, s, options, 1).remove(0)
}

/// `count` renders with one GPU tracer (one kernel compiled).
fn gpu_renders(
    ctx: &GpuContext,
    scene: &Scene,
    camera: &Camera,
    s: &RenderSettings,
    options: GpuOptions,
    count: usize,
) -> Vec<RenderOutput> {
    let grid = Grid::build(scene, &GridOptions::default()).unwrap();
    let mut tracer = GpuTracer::new(&ctx.device, &ctx.queue, scene, &grid, options).unwrap();
    assert!(tracer.glossy(), "a scene with glossy materials compiles HAS_GLOSSY");
    let frame = camera.frame(s.width, s.height).unwrap();
    (0..count).map(|_| tracer.render(&frame, s, &|_| {}).unwrap()).collect()
}

/// The same rays of every kind on both paths: exactly (the glossy directions come from the same
/// f32 operations, `ray_tree::turn`), or within 1e-3 of each kind where the area lights'
/// points or the diffuse bounces' directions (whose sines and cosines may differ by an ulp)
/// may flip a rare test, as `sampling.rs` allows the area lights.
fn assert_kinds(name: &str, cpu: &RenderOutput, gpu: &RenderOutput, exact: bool) {
    for (kind, c, g) in [
        ("shadow", &cpu.shadow, &gpu.shadow),
        ("reflection", &cpu.reflection, &gpu.reflection),
        ("refraction", &cpu.refraction, &gpu.refraction),
        ("indirect", &cpu.indirect, &gpu.indirect),
        ("glossy", &cpu.glossy, &gpu.glossy),
    ] {
        if exact {
            assert_eq!(c.rays, g.rays, "{name}: {kind} rays");
        } else {
            assert!(
                c.rays.abs_diff(g.rays) as f64 <= 1e-3 * c.rays as f64,
                "{name}: {kind} rays {} {}",
                c.rays,
                g.rays
            );
        }
    }
}

#[test]
fn glossy_scenes_match_on_cpu_and_gpu() {
    let Some(ctx) = context() else { return };
    // One kernel per specialisation (lights, area lights): the settings in between are uniforms.
    let (mut scene, camera) = targets_scene(Some(0.3), true);
    // A mirror and glass beside the glossy plane, and the targets as area lights too.
    let glass = Specular { metallic: 0.0, transmission: 1.0, ior: 1.5, thin: true, attenuation: Vec3::ZERO };
    let g = material(&mut scene, Material { base_color: Vec3::ONE, emissive: Vec3::ZERO }, Some(glass), None);
    quad(&mut scene, Vec3::new(-1.0, -1.0, 0.5), Vec3::new(0.8, 0.0, 0.0), Vec3::new(0.0, 0.8, 0.0), g);
    let rough = material(
        &mut scene,
        Material { base_color: Vec3::new(0.2, 0.6, 0.3), emissive: Vec3::ZERO },
        None,
        Some(Glossy { metallic: 0.0, roughness: 0.5 }),
    );
    quad(&mut scene, Vec3::new(0.3, 0.2, 0.3), Vec3::new(0.7, 0.0, 0.1), Vec3::new(0.0, 0.7, 0.1), rough);
    let (w, h) = (64, 64);
    for (samples, bounces, light_samples, spp) in [(1, 0, 0, 1), (3, 0, 0, 4), (2, 2, 0, 2), (3, 1, 2, 2), (1, 0, 2, 2)]
    {
        let s = RenderSettings { aovs: AovSet { depth: true, prim: true, visibility: true }, ..settings(w, h, spp) };
        let grid = Grid::build(&scene, &GridOptions::default()).unwrap();
        let frame = camera.frame(w, h).unwrap();
        let tracer = CpuTracer::new(&scene, &grid)
            .with_glossy_samples(samples)
            .with_bounces(bounces)
            .with_area_lights(light_samples)
            .with_packets(false);
        let cpu = tracer.render(&frame, &s, &|_| {});
        let options = GpuOptions { glossy_samples: samples, bounces, light_samples, ..GpuOptions::default() };
        let gpu = gpu_renders(&ctx, &scene, &camera, &s, options, 2);
        let (gpu, twice) = (&gpu[0], &gpu[1]);
        let name = format!("glossy samples {samples}, bounces {bounces}, light samples {light_samples}, spp {spp}");
        assert!(cpu.glossy.rays > 0, "{name}");
        let p = assert_parity(&name, &cpu, gpu);
        assert_kinds(&name, &cpu, gpu, bounces == 0 && light_samples == 0);
        if bounces == 0 && light_samples == 0 {
            assert_eq!(p.identical, p.pixels, "{name}: not every pixel is bit-identical");
        }
        // Deterministic, and the CPU's packets shade as its single rays do.
        let again = CpuTracer::new(&scene, &grid)
            .with_glossy_samples(samples)
            .with_bounces(bounces)
            .with_area_lights(light_samples)
            .render(&frame, &s, &|_| {});
        assert!(again.color == cpu.color, "{name}: packets or a second render differ");
        assert!(twice.color == gpu.color, "{name}: the GPU's second render differs");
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

#[test]
fn metal_rough_spheres_are_glossy_on_cpu_and_gpu() {
    let Some(dir) = models() else { return };
    let path = dir.join("MetalRoughSpheresNoTextures/MetalRoughSpheresNoTextures.gltf");
    let (scene, camera) = gpu_common::prepare(&path);
    // Roughness 1/6 to 2/3 of the 7 x 7 grid is glossy, 5/6 and 1 Lambertian, 0 a mirror.
    assert_eq!(scene.glossy.iter().flatten().count(), 4 * 14);
    let s = RenderSettings { aovs: AovSet { depth: true, prim: true, visibility: true }, ..settings(96, 72, 2) };
    let grid = Grid::build(&scene, &GridOptions::default()).unwrap();
    let frame = camera.frame(s.width, s.height).unwrap();
    let render = |samples: u32| {
        CpuTracer::new(&scene, &grid).with_glossy_samples(samples).with_packets(false).render(&frame, &s, &|_| {})
    };
    let (off, two) = (render(0), render(2));
    assert!(two.glossy.rays > 0 && off.glossy.rays == 0 && two.color != off.color);
    if let Some(ctx) = context() {
        let gpu = gpu_render(&ctx, &scene, &camera, &s, GpuOptions { glossy_samples: 2, ..GpuOptions::default() });
        assert_parity("MetalRoughSpheresNoTextures, 2 glossy samples", &two, &gpu);
        assert_kinds("MetalRoughSpheresNoTextures, 2 glossy samples", &two, &gpu, false);
    }
}

// ---------------------------------------------------------------------------------------------
// The loader and the command line.

#[test]
fn the_loader_makes_glossy_only_what_lies_below_the_cut_off() {
    let dir = tempfile::tempdir().unwrap();
    let cornell = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/..")).join("scenes/cornell-box.gltf");
    let gltf: serde_json::Value = serde_json::from_slice(&std::fs::read(&cornell).unwrap()).unwrap();
    // Roughness factor: what the material becomes (glTF's default is 1).
    for (roughness, glossy) in
        [(None, false), (Some(1.0), false), (Some(0.75), false), (Some(0.5), true), (Some(0.01), true)]
    {
        let mut g = gltf.clone();
        let pbr = &mut g["materials"][0]["pbrMetallicRoughness"];
        match roughness {
            Some(r) => pbr["roughnessFactor"] = serde_json::json!(r),
            None => {
                pbr.as_object_mut().unwrap().remove("roughnessFactor");
            }
        }
        let path = dir.path().join("g.gltf");
        std::fs::write(&path, serde_json::to_vec(&g).unwrap()).unwrap();
        let scene = scene::load(&path, &LoadOptions::default()).unwrap();
        assert_eq!(scene.has_glossy(), glossy, "roughness {roughness:?}");
        assert!(!scene.has_ray_tree(), "roughness {roughness:?}");
    }
    // The committed scenes are all rough: nothing glossy.
    for name in ["cornell-box.gltf", "many-nodes.gltf"] {
        let path = cornell.with_file_name(name);
        assert!(!scene::load(&path, &LoadOptions::default()).unwrap().has_glossy(), "{name}");
    }
}

/// `gridtrace render` with `args`: its output.
fn gridtrace(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_gridtrace")).args(args).output().unwrap()
}

#[test]
fn bad_glossy_samples_are_one_line_errors_and_stats_name_the_factor() {
    let dir = tempfile::tempdir().unwrap();
    let cornell = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/..")).join("scenes/cornell-box.gltf");
    let out = dir.path().join("x.png");
    for bad in ["65", "-1", "many"] {
        let r = gridtrace(&["render", cornell.to_str().unwrap(), "-o", out.to_str().unwrap(), "--glossy-samples", bad]);
        let err = String::from_utf8_lossy(&r.stderr).trim().to_owned();
        assert!(!r.status.success() && !out.exists(), "--glossy-samples {bad} was accepted");
        assert_eq!(err.lines().count(), 1, "{err}");
        assert!(err.contains(bad), "{err}");
    }
    // A glossy plane: the factor, the glossy rays in the ray tree, counted per pixel.
    let mut g: serde_json::Value = serde_json::from_slice(&std::fs::read(&cornell).unwrap()).unwrap();
    for m in g["materials"].as_array_mut().unwrap() {
        m["pbrMetallicRoughness"]["roughnessFactor"] = serde_json::json!(0.3);
    }
    let glossy = dir.path().join("glossy.gltf");
    std::fs::write(&glossy, serde_json::to_vec(&g).unwrap()).unwrap();
    let stats = |extra: &[&str]| {
        let mut args = vec!["render", glossy.to_str().unwrap(), "-o", out.to_str().unwrap(), "--width", "32", "-q"];
        args.extend_from_slice(&["--stats"]);
        args.extend_from_slice(extra);
        let r = gridtrace(&args);
        assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
        serde_json::from_slice::<serde_json::Value>(&r.stdout).unwrap()
    };
    let on = stats(&["--glossy-samples", "2"]);
    let factors = on["factors"].as_array().unwrap();
    assert!(factors.iter().any(|f| f == "glossy") && factors.iter().any(|f| f == "ray_tree"), "{factors:?}");
    assert!(on["ray_tree"]["glossy"]["rays"].as_u64().unwrap() > 0);
    assert_eq!(on["ray_tree"]["glossy_samples"], 2);
    let off = stats(&["--glossy-samples", "0"]);
    assert!(off["factors"].as_array().unwrap().iter().any(|f| f == "glossy"), "the direct BRDF is still paid for");
    assert!(off["ray_tree"].is_null());
    assert!(on["ray_tree"]["rays_per_pixel"].as_f64().unwrap() > 1.0);
}
