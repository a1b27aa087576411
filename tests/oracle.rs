//! The grid must return exactly what brute force over all triangles returns: the same closest
//! triangle and distance, for random triangle soups, the committed scenes and the shared models.

mod common;

use common::{models_dir, scene_files, test_rays, MODELS};
use glam::Vec3;
use gridtrace::brute::{brute_force_any_hit, brute_force_closest_hit};
use gridtrace::geometry::Ray;
use gridtrace::grid::{Grid, GridOptions, Insertion, Mailbox, Storage, TraversalCounters};
use gridtrace::render::CpuTracer;
use gridtrace::scene::{self, LoadOptions, Scene};
use proptest::prelude::*;
use rayon::prelude::*;

/// Outcome of comparing grid and brute force over a ray set.
#[derive(Debug, Default)]
struct Agreement {
    rays: usize,
    hits: usize,
    /// Different triangle at the same distance (a shared edge or coincident faces).
    ties: usize,
    failures: Vec<String>,
}

/// Compares every grid with brute force on every ray; brute force runs once per ray.
fn compare(scene: &Scene, grids: &[Grid], rays: &[Ray]) -> Agreement {
    let tracer = CpuTracer::new(scene, &grids[0]);
    let tris = tracer.triangles();
    let results: Vec<(bool, bool, Option<String>)> = rays
        .par_iter()
        .flat_map_iter(|ray| {
            let b = brute_force_closest_hit(tris, |i| scene.is_degenerate(i), ray, 0.0, f32::MAX);
            let seg = b.map_or(1.0, |h| h.t * 0.5);
            let any_b = brute_force_any_hit(tris, |i| scene.is_degenerate(i), ray, 0.0, seg);
            grids.iter().map(move |grid| check_ray(grid, tris, ray, b, seg, any_b))
        })
        .collect();
    let mut a = Agreement { rays: rays.len(), ..Default::default() };
    for (hit, tie, fail) in results {
        a.hits += hit as usize;
        a.ties += tie as usize;
        a.failures.extend(fail);
    }
    a
}

/// One grid against the brute-force answers `b` (closest) and `any_b` (any-hit up to `seg`).
fn check_ray(
    grid: &Grid,
    tris: &[[glam::Vec3; 3]],
    ray: &Ray,
    b: Option<gridtrace::grid::Hit>,
    seg: f32,
    any_b: bool,
) -> (bool, bool, Option<String>) {
    let mut c = TraversalCounters::default();
    let g = grid.closest_hit(tris, ray, 0.0, f32::MAX, &mut c);
    // The mailbox skips repeated tests only: the hit is identical, tests never more.
    let mut cm = TraversalCounters::default();
    let gm = grid.closest_hit_filtered(tris, ray, 0.0, f32::MAX, &mut cm, &mut Mailbox::default());
    if gm != g || cm.tests > c.tests || cm.cells != c.cells {
        return (false, false, Some(format!("{ray:?}: mailbox changed the result {gm:?} vs {g:?}")));
    }
    let cap = grid.dims.iter().map(|&d| d as u64).sum::<u64>() + 3;
    if c.cells > cap {
        return (false, false, Some(format!("{ray:?}: {} cells exceeds the cap {cap}", c.cells)));
    }
    // Shadow rays: any-hit over the same segment agrees with brute force too.
    let any_g = grid.any_hit(tris, ray, 0.0, seg, &mut c);
    let any_m = grid.any_hit_filtered(tris, ray, 0.0, seg, &mut cm, &mut Mailbox::default());
    if any_m != any_g {
        return (false, false, Some(format!("{ray:?}: mailbox changed any-hit")));
    }
    if any_g != any_b {
        return (false, false, Some(format!("{ray:?}: any-hit grid {any_g} brute {any_b}")));
    }
    match (g, b) {
        (None, None) => (false, false, None),
        (Some(g), Some(b)) if g.prim == b.prim => {
            let ok = g.t == b.t;
            (true, false, (!ok).then(|| format!("{ray:?}: same prim, t {} vs {}", g.t, b.t)))
        }
        (Some(g), Some(b)) => {
            let tie = (g.t - b.t).abs() <= 1e-6 * b.t.abs().max(1e-6);
            (
                true,
                tie,
                (!tie).then(|| format!("{ray:?}: grid prim {} t {} vs brute prim {} t {}", g.prim, g.t, b.prim, b.t)),
            )
        }
        (g, b) => (false, false, Some(format!("{ray:?}: grid {g:?} brute {b:?}"))),
    }
}

fn camera_rays(scene: &Scene, w: u32, h: u32) -> Vec<Ray> {
    let cam = scene.cameras.first().copied().unwrap_or_else(|| scene.default_camera());
    let frame = cam.frame(w, h).unwrap();
    (0..h).flat_map(|y| (0..w).map(move |x| (x, y))).map(|(x, y)| frame.ray(x as f32 + 0.5, y as f32 + 0.5)).collect()
}

fn check_scene(name: &str, scene: &Scene, rays_n: usize) {
    let layouts =
        [(Insertion::Bbox, Storage::Dense), (Insertion::Exact, Storage::Dense), (Insertion::Bbox, Storage::Hashed)];
    let grids: Vec<Grid> = layouts
        .iter()
        .map(|&(insertion, storage)| {
            Grid::build(scene, &GridOptions { insertion, storage, ..Default::default() }).unwrap()
        })
        .collect();
    assert!(grids.iter().all(|g| g.bounds == grids[0].bounds && g.dims == grids[0].dims));
    let mut rays = test_rays(&grids[0].bounds, rays_n, 0xC0FFEE);
    rays.extend(camera_rays(scene, 48, 36));
    let a = compare(scene, &grids, &rays);
    println!("{name} ({layouts:?}): {} rays, {} grid answers that hit, {} ties", a.rays, a.hits, a.ties);
    assert!(a.failures.is_empty(), "{name}: {} disagreements, first: {}", a.failures.len(), a.failures[0]);
    assert!(a.hits > a.rays * grids.len() / 20, "{name}: too few hits ({}) for the test to mean anything", a.hits);
}

#[test]
fn committed_scenes_match_brute_force() {
    let files = scene_files();
    assert!(files.len() >= 3, "scenes/ should hold the committed scenes");
    for path in files {
        let scene = scene::load(&path, &LoadOptions::default()).unwrap();
        check_scene(&path.display().to_string(), &scene, 3000);
    }
}

#[test]
fn shared_models_match_brute_force() {
    let Some(dir) = models_dir() else {
        println!("../shared/models not present: skipping the shared-model oracle");
        return;
    };
    for (file, _) in MODELS {
        let scene = scene::load(&dir.join(file), &LoadOptions::default()).unwrap();
        // Brute force costs one test per triangle per ray: fewer rays on the big models.
        let n = (60_000_000 / scene.triangle_count()).clamp(1000, 5000);
        check_scene(file, &scene, n);
    }
}

fn soup_strategy() -> impl Strategy<Value = (Vec<[Vec3; 3]>, u8)> {
    let coord = -10.0f32..10.0;
    let point = (coord.clone(), coord.clone(), coord).prop_map(|(x, y, z)| Vec3::new(x, y, z));
    let tri = (point.clone(), point.clone(), point).prop_map(|(a, b, c)| [a, b, c]);
    (prop::collection::vec(tri, 1..120), 0u8..4).prop_map(|(mut tris, kind)| {
        match kind {
            // Flat: every vertex on z = 0.
            1 => tris.iter_mut().flatten().for_each(|p| p.z = 0.0),
            // Long thin slivers: the third corner pulled close to the first edge.
            2 => tris.iter_mut().for_each(|t| t[2] = t[0] + (t[1] - t[0]) * 0.37 + Vec3::splat(1e-3)),
            // A single triangle.
            3 => tris.truncate(1),
            _ => {}
        }
        (tris, kind)
    })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 300, ..ProptestConfig::default() })]

    #[test]
    fn random_soups_match_brute_force((tris, _kind) in soup_strategy(), density in 0.5f32..16.0, seed in 1u64..u64::MAX) {
        let scene = Scene::from_triangles(&tris);
        let grid = Grid::build(&scene, &GridOptions { density, ..Default::default() }).unwrap();
        let rays = test_rays(&grid.bounds, 200, seed);
        let a = compare(&scene, std::slice::from_ref(&grid), &rays);
        prop_assert!(a.failures.is_empty(), "{} disagreements, first: {}", a.failures.len(), a.failures[0]);
    }
}
