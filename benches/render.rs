//! Criterion benchmarks of the CPU path: grid build and primary + shadow rendering, on a
//! generated scene (always) and the shared models (when `../shared/models` exists).
//! Run: `cargo bench --bench render`.

use std::path::Path;

use criterion::{criterion_group, criterion_main, Criterion};
use glam::Vec3;
use gridtrace::grid::{Grid, GridOptions};
use gridtrace::render::{CpuTracer, RenderSettings};
use gridtrace::scene::{self, LoadOptions, Scene};

/// A bumpy height-field of `n * n * 2` triangles: a stand-in that exists in every clone.
fn terrain(n: usize) -> Scene {
    let h = |x: f32, z: f32| (x * 7.0).sin() * (z * 5.0).cos() * 0.1;
    let mut tris = Vec::with_capacity(n * n * 2);
    let s = 1.0 / n as f32;
    for i in 0..n {
        for j in 0..n {
            let (x0, z0, x1, z1) = (i as f32 * s, j as f32 * s, (i + 1) as f32 * s, (j + 1) as f32 * s);
            let p = |x: f32, z: f32| Vec3::new(x, h(x, z), z);
            tris.push([p(x0, z0), p(x1, z0), p(x0, z1)]);
            tris.push([p(x1, z0), p(x1, z1), p(x0, z1)]);
        }
    }
    Scene::from_triangles(&tris)
}

fn scenes() -> Vec<(String, Scene)> {
    let mut out = vec![("terrain-80k".to_owned(), terrain(200))];
    let models = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/models");
    for file in ["StanfordBunny/stanford-bunny.gltf", "Sponza/Sponza.geom.gltf"] {
        if let Ok(s) = scene::load(&models.join(file), &LoadOptions::default()) {
            out.push((file.split('/').next().unwrap_or(file).to_owned(), s));
        }
    }
    out
}

fn bench(c: &mut Criterion) {
    let settings = RenderSettings { width: 256, height: 192, ..Default::default() };
    for (name, mut scene) in scenes() {
        let mut group = c.benchmark_group(&name);
        group.sample_size(10);
        group.bench_function("grid_build", |b| b.iter(|| Grid::build(&scene, &GridOptions::default()).unwrap()));
        let grid = Grid::build(&scene, &GridOptions::default()).unwrap();
        let camera = scene.cameras.first().copied().unwrap_or_else(|| scene.default_camera());
        if scene.lights.is_empty() {
            let light = scene.default_light(&camera, |_, _| true);
            scene.lights.push(light);
        }
        let frame = camera.frame(settings.width, settings.height).unwrap();
        let tracer = CpuTracer::new(&scene, &grid);
        group.bench_function("render_256x192", |b| b.iter(|| tracer.render(&frame, &settings, &|_| {})));
        group.finish();
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
