//! The light buffer must answer every shadow query exactly as the grid's any-hit traversal does:
//! random queries on adversarial geometry (triangles straddling cube faces and the light's
//! planes, a light inside a closed box, a light on a triangle's plane, directional lights), and
//! pixel-exact visibility images on the committed scenes and the shared models, on the CPU and
//! on the GPU.

mod common;
mod gpu_common;

use common::{gpu_context, Rng};
use glam::Vec3;
use gridtrace::geometry::Ray;
use gridtrace::gpu::{GpuContext, GpuOptions, GpuTracer};
use gridtrace::grid::{Grid, GridOptions, TraversalCounters};
use gridtrace::light_buffer::{LightBuffer, LightBufferOptions};
use gridtrace::render::{AovSet, CpuTracer, RenderSettings};
use gridtrace::scene::{self, Light, LightKind, LoadOptions, Scene};

fn point_light(position: Vec3) -> Light {
    Light { kind: LightKind::Point, position, direction: -Vec3::Z, color: Vec3::ONE, intensity: 1.0, range: None }
}

fn sun(direction: Vec3) -> Light {
    Light {
        kind: LightKind::Directional,
        position: Vec3::ZERO,
        direction: direction.normalize(),
        ..point_light(Vec3::ZERO)
    }
}

/// Random shadow queries from points in the scene box towards each light: light buffer vs grid.
fn assert_queries_agree(name: &str, scene: &Scene, resolution: u32, queries: usize) -> (usize, usize) {
    let grid = Grid::build(scene, &GridOptions::default()).unwrap();
    let tris: Vec<[Vec3; 3]> = (0..scene.triangle_count() as u32).map(|i| scene.triangle(i)).collect();
    let lb = LightBuffer::build(scene, &tris, &LightBufferOptions { resolution, ..Default::default() });
    let mut rng = Rng(0x5a5a ^ resolution as u64);
    let (mut blocked, mut total) = (0, 0);
    for (li, light) in scene.lights.iter().enumerate() {
        for q in 0..queries {
            // Half the queries start on a triangle (like real shadow rays), half anywhere.
            let origin = if q % 2 == 0 {
                let t = tris[(rng.next_u64() % tris.len() as u64) as usize];
                let (a, b) = (rng.f32() * 0.5, rng.f32() * 0.5);
                t[0] + (t[1] - t[0]) * a + (t[2] - t[0]) * b
            } else {
                rng.point_in(&grid.bounds)
            };
            let (dir, t_max) = match light.kind {
                LightKind::Directional => (-light.direction, f32::MAX),
                _ => {
                    let d = light.position - origin;
                    (d.normalize_or_zero(), d.length() * 0.999)
                }
            };
            if dir == Vec3::ZERO {
                continue;
            }
            let ray = Ray::new(origin, dir);
            let mut c = TraversalCounters::default();
            let want = grid.any_hit(&tris, &ray, 1e-4, t_max, &mut c);
            for cache in [false, true] {
                let got = lb.occluded(li, &tris, &Ray::new(ray.at(1e-4), dir), t_max - 1e-4, cache, &mut c);
                assert_eq!(got, want, "{name}: light {li} query {q} from {origin:?} (cache {cache})");
            }
            blocked += want as usize;
            total += 1;
        }
    }
    (blocked, total)
}

fn random_triangles(rng: &mut Rng, n: usize, spread: f32, size: f32) -> Vec<[Vec3; 3]> {
    (0..n)
        .map(|_| {
            let c = Vec3::new(rng.range(-spread, spread), rng.range(-spread, spread), rng.range(-spread, spread));
            [c + rng.unit() * size, c + rng.unit() * size, c + rng.unit() * size]
        })
        .collect()
}

#[test]
fn straddling_and_surrounding_triangles_around_a_point_light() {
    let mut rng = Rng(3);
    // Large triangles around the light at the origin cross its axis planes and cube face edges.
    let mut tris = random_triangles(&mut rng, 300, 2.0, 2.5);
    // One triangle surrounding the light in its plane, and one passing through the light.
    tris.push([Vec3::new(-5.0, -5.0, 0.0), Vec3::new(5.0, -5.0, 0.0), Vec3::new(0.0, 5.0, 0.0)]);
    tris.push([Vec3::ZERO, Vec3::new(1.0, 0.3, 0.2), Vec3::new(0.2, 1.0, -0.4)]);
    let mut scene = Scene::from_triangles(&tris);
    scene.lights = vec![point_light(Vec3::ZERO), point_light(Vec3::new(0.7, -0.2, 1.1))];
    for r in [1, 4, 16, 64] {
        let (blocked, total) = assert_queries_agree("straddling", &scene, r, 1500);
        assert!(blocked > total / 10 && blocked < total, "{blocked} of {total} blocked: the test should see both");
    }
    visibility_images_agree("straddling", scene, gpu_context().as_ref());
}

#[test]
fn light_inside_a_closed_box_shadows_everything_outside() {
    // A closed cube of 12 triangles around the light: any point outside is in shadow.
    let (lo, hi) = (Vec3::splat(-1.0), Vec3::splat(1.0));
    let c = |x: bool, y: bool, z: bool| {
        Vec3::new(if x { hi.x } else { lo.x }, if y { hi.y } else { lo.y }, if z { hi.z } else { lo.z })
    };
    let quads = [
        [c(false, false, false), c(true, false, false), c(true, true, false), c(false, true, false)],
        [c(false, false, true), c(true, false, true), c(true, true, true), c(false, true, true)],
        [c(false, false, false), c(true, false, false), c(true, false, true), c(false, false, true)],
        [c(false, true, false), c(true, true, false), c(true, true, true), c(false, true, true)],
        [c(false, false, false), c(false, true, false), c(false, true, true), c(false, false, true)],
        [c(true, false, false), c(true, true, false), c(true, true, true), c(true, false, true)],
    ];
    let mut tris: Vec<[Vec3; 3]> = quads.iter().flat_map(|q| [[q[0], q[1], q[2]], [q[0], q[2], q[3]]]).collect();
    // A far speck so the scene box reaches beyond the cube.
    tris.push([Vec3::splat(5.0), Vec3::splat(5.0) + Vec3::X * 0.1, Vec3::splat(5.0) + Vec3::Y * 0.1]);
    let mut scene = Scene::from_triangles(&tris);
    scene.lights = vec![point_light(Vec3::new(0.1, -0.2, 0.3))];
    let tris_all: Vec<[Vec3; 3]> = (0..scene.triangle_count() as u32).map(|i| scene.triangle(i)).collect();
    let lb = LightBuffer::build(&scene, &tris_all, &LightBufferOptions { resolution: 8, ..Default::default() });
    let mut rng = Rng(9);
    let mut c = TraversalCounters::default();
    for _ in 0..2000 {
        let u = rng.unit();
        let outside = u / u.abs().max_element() * rng.range(1.05, 4.0);
        let d = scene.lights[0].position - outside;
        let ray = Ray::new(outside, d.normalize());
        assert!(lb.occluded(0, &tris_all, &ray, d.length() * 0.999, false, &mut c), "{outside:?} lit through the box");
        let inside = rng.unit() * 0.5;
        let d = scene.lights[0].position - inside;
        let ray = Ray::new(inside, d.normalize());
        assert!(!lb.occluded(0, &tris_all, &ray, d.length() * 0.999, false, &mut c), "{inside:?} shadowed inside");
    }
    assert_queries_agree("box", &scene, 8, 1000);
    visibility_images_agree("box", scene, gpu_context().as_ref());
}

#[test]
fn light_on_a_triangle_plane_and_directional_lights() {
    let mut rng = Rng(21);
    let mut tris = random_triangles(&mut rng, 200, 3.0, 1.0);
    // Triangles whose planes contain the light (z = 0 through the light at the origin).
    for _ in 0..20 {
        let c = Vec3::new(rng.range(-3.0, 3.0), rng.range(-3.0, 3.0), 0.0);
        tris.push([c, c + Vec3::new(rng.range(-1.0, 1.0), rng.range(-1.0, 1.0), 0.0), c + Vec3::new(0.5, -0.7, 0.0)]);
    }
    let mut scene = Scene::from_triangles(&tris);
    scene.lights =
        vec![point_light(Vec3::ZERO), sun(Vec3::new(-0.3, -1.0, 0.2)), sun(Vec3::X), sun(Vec3::new(0.0, 0.0, -1.0))];
    for r in [1, 8, 32] {
        let (blocked, total) = assert_queries_agree("plane+sun", &scene, r, 1500);
        assert!(blocked > 0 && blocked < total);
    }
    visibility_images_agree("plane+sun", scene, gpu_context().as_ref());
}

/// Renders `scene` with and without the light buffer (R 4 and 32, cache off and on) on the CPU
/// and, with `gpu`, on the GPU: visibility and color must be pixel-exact on each path, and the
/// GPU's light-buffer shadow rays must test what the CPU's test.
fn visibility_images_agree(name: &str, mut scene: Scene, gpu: Option<&GpuContext>) {
    let grid = Grid::build(&scene, &GridOptions::default()).unwrap();
    let camera = scene.cameras.first().copied().unwrap_or_else(|| scene.default_camera());
    if scene.lights.is_empty() {
        scene.lights.push(scene.default_light(&camera, |_, _| true));
    }
    let settings = RenderSettings {
        width: 96,
        height: 72,
        aovs: AovSet { visibility: true, ..Default::default() },
        ..Default::default()
    };
    let frame = camera.frame(settings.width, settings.height).unwrap();
    let reference = CpuTracer::new(&scene, &grid).render(&frame, &settings, &|_| {});
    let gpu_render = |lb: Option<&LightBuffer>, cache: bool| {
        gpu.map(|ctx| {
            let options = GpuOptions { light_buffer_cache: cache, ..GpuOptions::default() };
            let mut t = GpuTracer::with_light_buffer(&ctx.device, &ctx.queue, &scene, &grid, lb, options).unwrap();
            t.render(&frame, &settings, &|_| {}).unwrap()
        })
    };
    let gpu_reference = gpu_render(None, false);
    let tris: Vec<[Vec3; 3]> = (0..scene.triangle_count() as u32).map(|i| scene.triangle(i)).collect();
    for r in [4, 32] {
        let lb = LightBuffer::build(&scene, &tris, &LightBufferOptions { resolution: r, ..Default::default() });
        for cache in [false, true] {
            let out =
                CpuTracer::new(&scene, &grid).with_light_buffer(Some(&lb), cache).render(&frame, &settings, &|_| {});
            assert_eq!(out.visibility, reference.visibility, "{name}: visibility differs at R {r} cache {cache}");
            assert_eq!(out.color, reference.color, "{name}: color differs at R {r} cache {cache}");
            assert_eq!(out.shadow.rays, reference.shadow.rays);
            let (Some(g), Some(g_ref)) = (gpu_render(Some(&lb), cache), &gpu_reference) else { continue };
            let (gv, rv) = (g.visibility.as_ref().unwrap(), g_ref.visibility.as_ref().unwrap());
            let differ = gv.iter().zip(rv).filter(|(a, b)| a != b).count();
            assert_eq!(differ, 0, "{name}: GPU visibility differs on {differ} px at R {r} cache {cache}");
            assert!(g.color == g_ref.color, "{name}: GPU color differs at R {r} cache {cache}");
            assert_eq!(g.shadow.rays, g_ref.shadow.rays);
            assert_eq!(g.shadow.cells, g.shadow.rays, "{name}: one light-buffer cell per GPU shadow ray");
            if !cache {
                // Deterministic without the cache (whose contents depend on the order rays run).
                let (c, t) = (out.shadow.tests as f64, g.shadow.tests as f64);
                assert!((c - t).abs() <= 1e-3 * c.max(1.0), "{name}: CPU light buffer tested {c}, GPU {t}");
            }
        }
    }
}

#[test]
fn images_are_identical_with_and_without_the_light_buffer() {
    let paths = gpu_common::scene_paths();
    let gpu = gpu_context();
    for path in paths {
        let scene = scene::load(&path, &LoadOptions::default()).unwrap();
        visibility_images_agree(&path.display().to_string(), scene, gpu.as_ref());
    }
}

/// The automatic resolution keeps R high for many small triangles and lowers it for a few large
/// ones (whose references grow with R squared), within its references budget.
#[test]
fn automatic_resolution_follows_the_triangle_sizes() {
    let mut rng = Rng(77);
    let build = |tris: &[[Vec3; 3]]| {
        let mut scene = Scene::from_triangles(tris);
        scene.lights = vec![point_light(Vec3::new(0.1, 0.2, 0.3))];
        let all: Vec<[Vec3; 3]> = (0..scene.triangle_count() as u32).map(|i| scene.triangle(i)).collect();
        let lb = LightBuffer::build(&scene, &all, &LightBufferOptions::auto());
        (lb.resolution, lb.prim_ids.len(), tris.len())
    };
    let small = random_triangles(&mut rng, 4000, 3.0, 0.02);
    let large = random_triangles(&mut rng, 20, 3.0, 3.0);
    let (r_small, refs_small, n_small) = build(&small);
    let (r_large, refs_large, n_large) = build(&large);
    println!("auto: {n_small} small triangles -> R {r_small} ({refs_small} refs); {n_large} large -> R {r_large} ({refs_large} refs)");
    assert_eq!(r_small, gridtrace::light_buffer::DEFAULT_RESOLUTION);
    assert!(r_large < r_small, "large triangles kept R {r_large}");
    let budget = gridtrace::light_buffer::AUTO_REFERENCES_PER_TRIANGLE;
    assert!(refs_small as f64 <= budget * n_small as f64, "{refs_small} references over the budget");
    assert!(r_large == 16 || refs_large as f64 <= budget * n_large as f64, "{refs_large} references over the budget");
}
