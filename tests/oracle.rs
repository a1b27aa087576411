//! Every structure (the uniform grid in each layout, the two-level grid) must return exactly
//! what brute force over all triangles returns: the same closest triangle (lowest id on ties)
//! and distance, for random triangle soups (duplicated triangles among them, so ties are
//! certain), the committed scenes and the shared models.

mod common;

use common::{models_dir, scene_files, test_rays, MODELS};
use glam::Vec3;
use gridtrace::accel::{Accel, Traversal};
use gridtrace::brute::{brute_force_any_hit, brute_force_closest_hit};
use gridtrace::geometry::Ray;
use gridtrace::grid::{Grid, GridOptions, Insertion, Mailbox, Storage, TraversalCounters};
use gridtrace::render::CpuTracer;
use gridtrace::scene::{self, LoadOptions, Scene};
use gridtrace::two_level::{TwoLevelGrid, TwoLevelOptions};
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

/// Compares every structure with brute force on every ray; brute force runs once per ray.
fn compare(scene: &Scene, grids: &[Accel], rays: &[Ray]) -> Agreement {
    let tracer = CpuTracer::new(scene, grids[0]);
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

/// Most cells a walk of `accel` may visit: `nx + ny + nz + 3` for the uniform grid; for the
/// two-level grid, that of the top grid for its top cells and of its largest sub-grid per top cell.
fn cell_cap(accel: &Accel, c: &TraversalCounters) -> Option<String> {
    let cap = |d: [u32; 3]| d.iter().map(|&d| d as u64).sum::<u64>() + 3;
    match accel {
        Accel::Grid(g) => (c.cells > cap(g.dims)).then(|| format!("{} cells exceeds the cap {}", c.cells, cap(g.dims))),
        Accel::TwoLevel(g) => {
            let sub = g.sub_grids.iter().map(|s| cap(s.dims())).max().unwrap_or(0);
            let (top, leaf) = (c.top_cells, c.cells - c.top_cells);
            (top > cap(g.top.dims) || leaf > top * sub)
                .then(|| format!("{top} top / {leaf} leaf cells exceed the caps {} / {}", cap(g.top.dims), top * sub))
        }
    }
}

/// One structure against the brute-force answers `b` (closest) and `any_b` (any-hit up to `seg`).
fn check_ray(
    grid: &Accel,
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
    if let Some(e) = cell_cap(grid, &c) {
        return (false, false, Some(format!("{ray:?}: {e}")));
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
            // A tie: another triangle hit at exactly the same distance, which the lower id beat.
            let tie = ok && brute_force_closest_hit(tris, |i| i == b.prim, ray, 0.0, b.t).is_some_and(|o| o.t == b.t);
            (true, tie, (!ok).then(|| format!("{ray:?}: same prim, t {} vs {}", g.t, b.t)))
        }
        (Some(g), Some(b)) => (
            true,
            false,
            Some(format!("{ray:?}: {:?} prim {} t {} vs brute prim {} t {}", grid.kind(), g.prim, g.t, b.prim, b.t)),
        ),
        (g, b) => (false, false, Some(format!("{ray:?}: grid {g:?} brute {b:?}"))),
    }
}

fn camera_rays(scene: &Scene, w: u32, h: u32) -> Vec<Ray> {
    let cam = scene.cameras.first().copied().unwrap_or_else(|| scene.default_camera());
    let frame = cam.frame(w, h).unwrap();
    (0..h).flat_map(|y| (0..w).map(move |x| (x, y))).map(|(x, y)| frame.ray(x as f32 + 0.5, y as f32 + 0.5)).collect()
}

/// The two-level grids every oracle test checks: the default densities, and a fine top level
/// over coarse leaves (many small sub-grids, so rays cross many sub-grid boundaries), each with
/// both insertion methods.
fn two_level_grids(scene: &Scene) -> Vec<TwoLevelGrid> {
    [(None, Insertion::Bbox), (None, Insertion::Exact), (Some((2.0, 1.0)), Insertion::Bbox)]
        .iter()
        .map(|&(densities, insertion)| {
            let mut o = TwoLevelOptions { insertion, ..Default::default() };
            if let Some((top, leaf)) = densities {
                (o.top_density, o.leaf_density) = (top, leaf);
            }
            TwoLevelGrid::build(scene, &o).unwrap()
        })
        .collect()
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
    let two_level = two_level_grids(scene);
    assert!(two_level.iter().all(|g| g.bounds() == grids[0].bounds));
    let all: Vec<Accel> = grids.iter().map(Accel::from).chain(two_level.iter().map(Accel::from)).collect();
    let mut rays = test_rays(&grids[0].bounds, rays_n, 0xC0FFEE);
    rays.extend(camera_rays(scene, 48, 36));
    let a = compare(scene, &all, &rays);
    println!("{name} ({layouts:?} + 3 two-level): {} rays, {} answers that hit, {} ties", a.rays, a.hits, a.ties);
    assert!(a.failures.is_empty(), "{name}: {} disagreements, first: {}", a.failures.len(), a.failures[0]);
    assert!(a.hits > a.rays * all.len() / 20, "{name}: too few hits ({}) for the test to mean anything", a.hits);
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
    (prop::collection::vec(tri, 1..120), 0u8..5).prop_map(|(mut tris, kind)| {
        match kind {
            // Flat: every vertex on z = 0.
            1 => tris.iter_mut().flatten().for_each(|p| p.z = 0.0),
            // Long thin slivers: the third corner pulled close to the first edge.
            2 => tris.iter_mut().for_each(|t| t[2] = t[0] + (t[1] - t[0]) * 0.37 + Vec3::splat(1e-3)),
            // A single triangle.
            3 => tris.truncate(1),
            // Every triangle twice (the copies in reverse order): every hit is an exact tie,
            // which the lower id must win.
            4 => {
                let copies: Vec<[Vec3; 3]> = tris.iter().rev().copied().collect();
                tris.extend(copies);
            }
            _ => {}
        }
        (tris, kind)
    })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 300, ..ProptestConfig::default() })]

    #[test]
    fn random_soups_match_brute_force(
        (tris, kind) in soup_strategy(),
        density in 0.5f32..16.0,
        top_density in 0.02f32..4.0,
        seed in 1u64..u64::MAX,
    ) {
        let scene = Scene::from_triangles(&tris);
        let grid = Grid::build(&scene, &GridOptions { density, ..Default::default() }).unwrap();
        let options = TwoLevelOptions { top_density, leaf_density: density, ..Default::default() };
        let two_level = TwoLevelGrid::build(&scene, &options).unwrap();
        let rays = test_rays(&grid.bounds, 200, seed);
        let a = compare(&scene, &[Accel::from(&grid), Accel::from(&two_level)], &rays);
        prop_assert!(a.failures.is_empty(), "{} disagreements, first: {}", a.failures.len(), a.failures[0]);
        if kind == 4 {
            // Each duplicated triangle that is hit ties with its copy.
            prop_assert!(a.ties == a.hits, "{} ties among {} hits", a.ties, a.hits);
        }
    }
}
