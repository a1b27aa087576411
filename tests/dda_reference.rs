//! The 3D-DDA against an independent reference in f64: for random and adversarial rays on
//! grids from 1x1x1 to 512^3, every cell the exact ray passes through, however short its
//! segment, is visited, in order; the only other cells visited are the conservative walk's side
//! cells where f32 cannot order two crossings (few, and none at all for most random rays);
//! consecutive visits are neighbours; and no walk exceeds its cap.

mod common;
#[allow(dead_code)]
mod gpu_common;

use common::Rng;
use glam::{DVec3, Vec3};
use gridtrace::geometry::{Aabb, Ray};
use gridtrace::grid::{Grid, Lattice};
use gridtrace::scene::Scene;
use gridtrace::two_level::{TwoLevelGrid, TwoLevelOptions};

/// A grid with geometry but no triangles: the walk needs only bounds and dims.
fn empty_grid(bounds: Aabb, dims: [u32; 3]) -> Grid {
    Grid::without_cells(bounds, dims)
}

/// Per axis, the cell indices a segment may be assigned to: one, or the two neighbours of a
/// plane the ray lies exactly in (either side is right: insertion lists a triangle touching
/// the plane on both).
type Choices = [(u32, u32); 3];

/// Cells the ray crosses for longer than `min_len` (in f64), in order: sample the ray's interval
/// inside the box at the midpoints between consecutive plane crossings.
fn reference_cells(grid: &Lattice, ray: &Ray, min_len: f64) -> Vec<(Choices, f64)> {
    let o = DVec3::new(ray.origin.x as f64, ray.origin.y as f64, ray.origin.z as f64);
    let d = DVec3::new(ray.dir.x as f64, ray.dir.y as f64, ray.dir.z as f64);
    let plane = |a: usize, k: u32| grid.plane(a, k) as f64;
    let (mut t0, mut t1) = (0.0f64, f64::MAX);
    for a in 0..3 {
        // The walk clips the ray to `bounds`; a grid's last plane may round an ulp past it.
        let (bmin, bmax) = (plane(a, 0), plane(a, grid.dims[a]).min(grid.bounds.max[a] as f64));
        if d[a] == 0.0 {
            if o[a] < bmin || o[a] > bmax {
                return Vec::new();
            }
            continue;
        }
        let (mut n, mut f) = ((bmin - o[a]) / d[a], (bmax - o[a]) / d[a]);
        if n > f {
            std::mem::swap(&mut n, &mut f);
        }
        t0 = t0.max(n);
        t1 = t1.min(f);
    }
    if t0 >= t1 {
        return Vec::new();
    }
    let mut ts = vec![t0, t1];
    for a in 0..3 {
        if d[a] != 0.0 {
            for k in 0..=grid.dims[a] {
                let t = (plane(a, k) - o[a]) / d[a];
                if t > t0 && t < t1 {
                    ts.push(t);
                }
            }
        }
    }
    ts.sort_by(|a, b| a.partial_cmp(b).unwrap());
    let mut cells = Vec::new();
    for w in ts.windows(2) {
        if w[1] - w[0] <= min_len {
            continue;
        }
        let p = o + d * ((w[0] + w[1]) * 0.5);
        let cell: Choices = std::array::from_fn(|a| {
            let mut k = 0;
            while k + 1 < grid.dims[a] && p[a] >= plane(a, k + 1) {
                k += 1;
            }
            if d[a] == 0.0 && k > 0 && p[a] == plane(a, k) {
                (k - 1, k)
            } else {
                (k, k)
            }
        });
        match cells.last_mut() {
            Some((last, len)) if *last == cell => *len += w[1] - w[0],
            _ => cells.push((cell, w[1] - w[0])),
        }
    }
    cells
}

/// Visited cells beyond the reference's, summed over the rays checked.
#[derive(Default)]
struct Extra {
    rays: usize,
    visited: usize,
    extra: usize,
    rays_with_extra: usize,
}

/// Checks one walk (`visited`, in order) against the f64 reference and returns how many cells
/// it visited beyond the reference.
fn check_visits(grid: &Lattice, ray: &Ray, visited: &[[u32; 3]], what: &str) -> usize {
    let cap = 4 * (grid.dims.iter().map(|&d| d as usize).sum::<usize>() + 3) + 8;
    assert!(visited.len() <= cap, "{what}: {} cells > cap {cap}", visited.len());
    for w in visited.windows(2) {
        let far = (0..3).any(|a| w[0][a].abs_diff(w[1][a]) > 1);
        assert!(!far, "{what}: consecutive cells {:?} -> {:?} are not neighbours", w[0], w[1]);
    }
    // Only segments below f64's own resolution of the magnitudes involved are left out.
    let magnitude = ray.origin.abs().max_element()
        + grid.bounds.min.abs().max(grid.bounds.max.abs()).max_element()
        + (grid.bounds.center() - ray.origin).length()
        + grid.bounds.extent().length();
    let min_len = 1e-12 * magnitude as f64;
    let reference = reference_cells(grid, ray, min_len);
    let mut at = 0;
    for (cell, len) in &reference {
        let fits = |c: &[u32; 3]| (0..3).all(|a| cell[a].0 <= c[a] && c[a] <= cell[a].1);
        match visited[at..].iter().position(fits) {
            Some(i) => at += i + 1,
            None => panic!(
                "{what}: {ray:?} skipped cell {cell:?} crossed over length {len:e}; visited {visited:?}, reference {:?}",
                reference
            ),
        }
    }
    visited.len() - reference.len().min(visited.len())
}

fn check(grid: &Grid, ray: &Ray, what: &str, extra: &mut Extra) {
    let visited = grid.visited_cells(ray, 0.0, f32::MAX);
    let e = check_visits(&grid.lattice(), ray, &visited, what);
    extra.rays += 1;
    extra.visited += visited.len();
    extra.extra += e;
    extra.rays_with_extra += (e > 0) as usize;
}

fn adversarial_rays(grid: &Lattice, rng: &mut Rng, n: usize) -> Vec<Ray> {
    let b = grid.bounds;
    let mut rays = Vec::new();
    for i in 0..n {
        // Origins on cell planes, edges and corners; directions along axes, diagonals and random.
        let corner = |rng: &mut Rng| -> Vec3 {
            Vec3::new(
                grid.plane(0, (rng.next_u64() % (grid.dims[0] as u64 + 1)) as u32),
                grid.plane(1, (rng.next_u64() % (grid.dims[1] as u64 + 1)) as u32),
                grid.plane(2, (rng.next_u64() % (grid.dims[2] as u64 + 1)) as u32),
            )
        };
        let origin = match i % 4 {
            0 => corner(rng),
            1 => rng.point_in(&b),
            2 => b.center() + rng.unit() * b.extent().length(),
            _ => {
                let mut p = rng.point_in(&b);
                let a = (rng.next_u64() % 3) as usize;
                p[a] = corner(rng)[a];
                p
            }
        };
        let dir = match (i / 4) % 5 {
            0 => [Vec3::X, Vec3::Y, Vec3::Z, -Vec3::X, -Vec3::Y, -Vec3::Z][(rng.next_u64() % 6) as usize],
            1 => Vec3::new(1.0, 1.0, 1.0).normalize() * if rng.next_u64() % 2 == 0 { 1.0 } else { -1.0 },
            2 => Vec3::new(1e-30, -0.0, 1.0),
            3 => (corner(rng) - origin).normalize_or(Vec3::X),
            _ => rng.unit(),
        };
        rays.push(Ray::new(origin, dir));
    }
    rays
}

#[test]
fn dda_visits_every_cell_the_ray_crosses() {
    let mut rng = Rng(0xDDA);
    let bounds = Aabb { min: Vec3::new(-1.5, 0.25, -3.0), max: Vec3::new(2.0, 1.75, 4.0) };
    let mut extra = Extra::default();
    for dims in [[1, 1, 1], [2, 3, 5], [17, 1, 9], [64, 64, 64], [200, 3, 150], [512, 512, 512]] {
        let grid = empty_grid(bounds, dims);
        let n = if dims[0] >= 512 { 300 } else { 1500 };
        for (i, ray) in adversarial_rays(&grid.lattice(), &mut rng, n).iter().enumerate() {
            check(&grid, ray, &format!("grid {dims:?} ray {i}"), &mut extra);
        }
    }
    println!(
        "adversarial rays: {} rays, {} cells visited, {} beyond the exact sequence ({} rays)",
        extra.rays, extra.visited, extra.extra, extra.rays_with_extra
    );
}

/// A two-level walk checked level by level against the f64 reference: the top walk visits every
/// top cell the exact ray crosses, and in every non-empty top cell it visits, the sub-grid's walk
/// visits every leaf cell the exact ray crosses in that sub-grid's box. Together: no leaf cell
/// holding a triangle part the ray passes through is skipped. Returns the cells beyond the
/// reference (top, leaf) and the leaf cells visited.
fn check_two_level(grid: &TwoLevelGrid, ray: &Ray, what: &str) -> (usize, usize, usize) {
    let visited = grid.visited_cells(ray, 0.0, f32::MAX);
    let tops: Vec<[u32; 3]> = visited.iter().map(|v| v.0).collect();
    let top_extra = check_visits(&grid.top, ray, &tops, &format!("{what} (top)"));
    let (mut leaf_extra, mut leaves) = (0, 0);
    for (top, leaf_cells) in &visited {
        let sub = &grid.sub_grids[grid.top.cell_index(*top)];
        if !sub.has_leaves() {
            assert!(leaf_cells.is_empty());
            continue;
        }
        leaf_extra += check_visits(&sub.lattice(), ray, leaf_cells, &format!("{what} (top cell {top:?})"));
        leaves += leaf_cells.len();
    }
    (top_extra, leaf_extra, leaves)
}

fn soup(rng: &mut Rng, n: usize, b: &Aabb, size: f32) -> Scene {
    let tris: Vec<[Vec3; 3]> = (0..n)
        .map(|_| {
            let c = rng.point_in(b);
            [c, c + rng.unit() * rng.range(0.001, size), c + rng.unit() * rng.range(0.001, size)]
        })
        .collect();
    Scene::from_triangles(&tris)
}

#[test]
fn two_level_walk_visits_every_cell_the_ray_crosses_at_both_levels() {
    let mut rng = Rng(0x2DDA);
    let bounds = Aabb { min: Vec3::new(-1.5, 0.25, -3.0), max: Vec3::new(2.0, 1.75, 4.0) };
    let (mut rays, mut leaves, mut top_extra, mut leaf_extra) = (0, 0, 0, 0);
    // Clustered and spread soups, coarse and fine top levels, coarse and fine leaves.
    for (n, size, top_density, leaf_density) in
        [(300, 0.5, 0.05, 4.0), (2000, 0.2, 0.5, 8.0), (800, 1.5, 2.0, 1.0), (5000, 0.05, 0.125, 16.0)]
    {
        let scene = soup(&mut rng, n, &bounds, size);
        let options = TwoLevelOptions { top_density, leaf_density, ..Default::default() };
        let grid = TwoLevelGrid::build(&scene, &options).unwrap();
        // Adversarial rays of the top lattice, then of sub-grids: origins on their planes,
        // edges and corners, directions along axes and diagonals.
        let mut set = adversarial_rays(&grid.top, &mut rng, 600);
        let subs: Vec<Lattice> = grid.sub_grids.iter().filter(|s| s.has_leaves()).map(|s| s.lattice()).collect();
        assert!(subs.len() > 1, "{n} triangles: want several sub-grids");
        for k in 0..40 {
            set.extend(adversarial_rays(&subs[(k * 7919) % subs.len()], &mut rng, 40));
        }
        for (i, ray) in set.iter().enumerate() {
            let (t, l, v) = check_two_level(&grid, ray, &format!("two-level {n} tris ray {i}"));
            (top_extra, leaf_extra, leaves) = (top_extra + t, leaf_extra + l, leaves + v);
            rays += 1;
        }
    }
    println!(
        "two-level: {rays} rays, {leaves} leaf cells visited, {top_extra} top and {leaf_extra} leaf cells beyond the \
         exact sequence"
    );
    assert!(leaves > 10_000, "the rays must cross sub-grids: {leaves} leaf cells");
}

#[test]
fn random_rays_visit_no_cell_beyond_the_exact_sequence() {
    // The conservative walk's side cells appear only at near-ties of two crossings, which
    // random rays (almost) never meet: the price of robustness is nil for them.
    let mut rng = Rng(0x5EED);
    let bounds = Aabb { min: Vec3::new(-1.5, 0.25, -3.0), max: Vec3::new(2.0, 1.75, 4.0) };
    let grid = empty_grid(bounds, [97, 41, 203]);
    let mut extra = Extra::default();
    for i in 0..3000 {
        let origin = bounds.center() + rng.unit() * bounds.extent().length() * rng.range(0.0, 1.5);
        let ray = Ray::new(origin, rng.unit());
        check(&grid, &ray, &format!("random ray {i}"), &mut extra);
    }
    println!(
        "random rays: {} rays, {} cells visited, {} beyond the exact sequence ({} rays)",
        extra.rays, extra.visited, extra.extra, extra.rays_with_extra
    );
    assert!(extra.visited > 20_000, "the rays cross the grid: {} cells", extra.visited);
    assert!(extra.extra * 10_000 <= extra.visited, "{} extra cells of {}", extra.extra, extra.visited);
}

#[test]
fn rays_far_from_the_origin_do_not_drift() {
    // A long walk across 512 cells, far from the coordinate origin, with a tiny slope.
    let mut rng = Rng(77);
    let bounds = Aabb { min: Vec3::splat(1e5), max: Vec3::splat(1e5) + Vec3::new(512.0, 4.0, 4.0) };
    let grid = empty_grid(bounds, [512, 4, 4]);
    for _ in 0..500 {
        let o = Vec3::new(bounds.min.x - 1.0, rng.range(1e5 + 0.1, 1e5 + 3.9), rng.range(1e5 + 0.1, 1e5 + 3.9));
        let dir = Vec3::new(1.0, rng.range(-0.005, 0.005), rng.range(-0.005, 0.005)).normalize();
        check(&grid, &Ray::new(o, dir), "far", &mut Extra::default());
    }
}

#[test]
fn gpu_walk_visits_every_cell_the_ray_crosses() {
    // The shader's walk (the functions the render kernels call) against the same f64
    // reference, on the same grids and rays as the CPU test; and the same cells as the CPU's
    // walk wherever lavapipe's arithmetic matches the CPU's (all rays, on this machine).
    let Some(ctx) = gpu_common::context() else { return };
    let mut rng = Rng(0xDDA);
    let bounds = Aabb { min: Vec3::new(-1.5, 0.25, -3.0), max: Vec3::new(2.0, 1.75, 4.0) };
    let (mut rays_checked, mut same_as_cpu, mut extra) = (0usize, 0usize, 0usize);
    for dims in [[1, 1, 1], [2, 3, 5], [17, 1, 9], [64, 64, 64], [200, 3, 150], [512, 512, 512]] {
        let grid = empty_grid(bounds, dims);
        let n = if dims[0] >= 512 { 300 } else { 1500 };
        let rays = adversarial_rays(&grid.lattice(), &mut rng, n);
        let gpu = gridtrace::gpu::walk::gpu_visited_cells(&ctx.device, &ctx.queue, &grid, &rays).unwrap();
        for (i, (ray, visited)) in rays.iter().zip(&gpu).enumerate() {
            extra += check_visits(&grid.lattice(), ray, visited, &format!("GPU grid {dims:?} ray {i}"));
            same_as_cpu += (*visited == grid.visited_cells(ray, 0.0, f32::MAX)) as usize;
            rays_checked += 1;
        }
    }
    println!(
        "GPU walk: {rays_checked} rays, {extra} cells beyond the exact sequence, {same_as_cpu} identical to the CPU's"
    );
    assert!(same_as_cpu * 1000 >= rays_checked * 999, "{same_as_cpu} of {rays_checked} GPU walks equal the CPU's");
}

#[test]
fn gpu_walk_far_from_the_origin_does_not_drift() {
    let Some(ctx) = gpu_common::context() else { return };
    let mut rng = Rng(77);
    let bounds = Aabb { min: Vec3::splat(1e5), max: Vec3::splat(1e5) + Vec3::new(512.0, 4.0, 4.0) };
    let grid = empty_grid(bounds, [512, 4, 4]);
    let rays: Vec<Ray> = (0..500)
        .map(|_| {
            let o = Vec3::new(bounds.min.x - 1.0, rng.range(1e5 + 0.1, 1e5 + 3.9), rng.range(1e5 + 0.1, 1e5 + 3.9));
            Ray::new(o, Vec3::new(1.0, rng.range(-0.005, 0.005), rng.range(-0.005, 0.005)).normalize())
        })
        .collect();
    let gpu = gridtrace::gpu::walk::gpu_visited_cells(&ctx.device, &ctx.queue, &grid, &rays).unwrap();
    let mut same_as_cpu = 0;
    for (ray, visited) in rays.iter().zip(&gpu) {
        check_visits(&grid.lattice(), ray, visited, "GPU far");
        same_as_cpu += (*visited == grid.visited_cells(ray, 0.0, f32::MAX)) as usize;
    }
    assert!(same_as_cpu >= 499, "{same_as_cpu} of 500 GPU walks equal the CPU's");
}

#[test]
fn non_finite_rays_end_at_once_as_misses() {
    let grid = empty_grid(Aabb { min: Vec3::ZERO, max: Vec3::ONE }, [4, 4, 4]);
    let rays = [Ray::new(Vec3::splat(f32::NAN), Vec3::X), Ray::new(Vec3::ZERO, Vec3::new(f32::NAN, 0.0, 1.0))];
    for ray in &rays {
        assert!(grid.visited_cells(ray, 0.0, f32::MAX).is_empty());
    }
    if let Some(ctx) = gpu_common::context() {
        let gpu = gridtrace::gpu::walk::gpu_visited_cells(&ctx.device, &ctx.queue, &grid, &rays).unwrap();
        assert!(gpu.iter().all(|v| v.is_empty()), "GPU walks of non-finite rays: {gpu:?}");
    }
}
