//! The trace/shade split of a render's time (`RenderOutput::split`, `--stats` phases): the CPU
//! measures both loops of every tile and splits the wall time in their proportion; the f64
//! reference does not time them apart and says so with `None`.

use glam::Vec3;
use gridtrace::camera::Camera;
use gridtrace::grid::{Grid, GridOptions};
use gridtrace::render::{adaptive, AovSet, CpuTracer, ReferenceTracer, RenderOutput, RenderSettings};
use gridtrace::scene::{Light, LightKind, Scene};

/// Two triangles facing the camera, lit by `lights` point lights.
fn scene(lights: usize) -> (Scene, Camera) {
    let tris = [
        [Vec3::new(-1.0, -1.0, 0.0), Vec3::new(1.0, -1.0, 0.0), Vec3::new(0.0, 1.0, 0.0)],
        [Vec3::new(-3.0, -3.0, -1.0), Vec3::new(3.0, -3.0, -1.0), Vec3::new(0.0, 3.0, -1.0)],
    ];
    let mut scene = Scene::from_triangles(&tris);
    for i in 0..lights {
        scene.lights.push(Light {
            kind: LightKind::Point,
            position: Vec3::new(i as f32, 1.0, 3.0),
            direction: -Vec3::Z,
            color: Vec3::ONE,
            intensity: 10.0,
            range: None,
        });
    }
    (scene, Camera { eye: Vec3::new(0.0, 0.0, 4.0), target: Vec3::ZERO, up: Vec3::Y, yfov: 1.0 })
}

/// Trace and shade are both measured, positive, and add up to the render's wall time (split in
/// the proportion of the thread times when `one_render`; two renders' splits add instead).
fn assert_split_adds_up(what: &str, out: &RenderOutput, one_render: bool) {
    let s = out.split.unwrap_or_else(|| panic!("{what}: the CPU measures the split"));
    assert!(s.trace_ms > 0.0 && s.shade_ms > 0.0, "{what}: {s:?}");
    let sum = s.trace_ms + s.shade_ms;
    assert!((sum - out.render_ms).abs() <= 1e-9 * out.render_ms.max(1.0), "{what}: {sum} != {}", out.render_ms);
    let (t, sh) = (s.trace_thread_ms.unwrap(), s.shade_thread_ms.unwrap());
    assert!(t > 0.0 && sh > 0.0, "{what}: thread times {t} {sh}");
    if one_render {
        assert!((s.trace_ms / out.render_ms - t / (t + sh)).abs() < 1e-9, "{what}: {s:?}");
    }
}

#[test]
fn cpu_renders_split_trace_and_shade_with_and_without_lights() {
    for lights in [0, 2] {
        let (scene, camera) = scene(lights);
        let grid = Grid::build(&scene, &GridOptions::default()).unwrap();
        let tracer = CpuTracer::new(&scene, &grid);
        for (spp, aovs) in [(1, AovSet::default()), (3, AovSet { depth: true, prim: true, visibility: true })] {
            let settings = RenderSettings { width: 70, height: 40, spp, aovs, ..Default::default() };
            let frame = camera.frame(settings.width, settings.height).unwrap();
            let out = tracer.render(&frame, &settings, &|_| {});
            assert_split_adds_up(&format!("{lights} lights, spp {spp}"), &out, true);
            // A scene without lights casts no shadow ray: shading is only the arithmetic.
            assert_eq!(out.shadow.rays == 0, lights == 0);
            assert!(out.color.iter().any(|c| *c != Vec3::ZERO) || lights == 0);
        }
    }
}

#[test]
fn adaptive_passes_add_their_splits() {
    let (scene, camera) = scene(1);
    let grid = Grid::build(&scene, &GridOptions::default()).unwrap();
    let tracer = CpuTracer::new(&scene, &grid);
    let settings = RenderSettings { width: 64, height: 48, spp: 8, ..Default::default() };
    let frame = camera.frame(settings.width, settings.height).unwrap();
    let (out, report) = adaptive::render(&mut &tracer, &frame, &settings, 0.02).unwrap();
    assert!(report.refined_pixels > 0, "the triangle's edges are refined");
    assert_split_adds_up("adaptive", &out, false);
}

#[test]
fn the_reference_reports_no_split() {
    let (scene, camera) = scene(1);
    let grid = Grid::build(&scene, &GridOptions::default()).unwrap();
    let settings = RenderSettings { width: 16, height: 12, spp: 1, ..Default::default() };
    let frame = camera.frame(settings.width, settings.height).unwrap();
    let out = ReferenceTracer::new(&scene, &grid).render(&frame, &settings, &|_| {});
    assert!(out.split.is_none(), "the reference does not time trace and shade apart");
}

#[test]
fn shadow_searches_are_timed_within_the_shade_phase() {
    let (scene, camera) = scene(2);
    let grid = Grid::build(&scene, &GridOptions::default()).unwrap();
    let settings = RenderSettings { width: 70, height: 40, ..Default::default() };
    let frame = camera.frame(settings.width, settings.height).unwrap();
    for packets in [true, false] {
        let out = CpuTracer::new(&scene, &grid).with_packets(packets).render(&frame, &settings, &|_| {});
        let s = out.split.unwrap();
        let (search, thread) = (s.shadow_search_ms.unwrap(), s.shadow_search_thread_ms.unwrap());
        assert!(out.shadow.rays > 0 && search > 0.0 && thread > 0.0, "packets {packets}: {s:?}");
        assert!(search <= s.shade_ms && thread <= s.shade_thread_ms.unwrap(), "packets {packets}: {s:?}");
        let share = s.trace_thread_ms.unwrap() + s.shade_thread_ms.unwrap();
        assert!((search / out.render_ms - thread / share).abs() < 1e-9, "packets {packets}: {s:?}");
    }
    // Through the light buffer shadow rays are answered inside the shading loop: not timed apart.
    let tracer = CpuTracer::new(&scene, &grid);
    let buffer = gridtrace::light_buffer::LightBuffer::build(&scene, tracer.triangles(), &Default::default());
    let out = CpuTracer::new(&scene, &grid).with_light_buffer(Some(&buffer), false).render(&frame, &settings, &|_| {});
    assert!(out.split.unwrap().shadow_search_ms.is_none());
}
