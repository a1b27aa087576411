//! The 3D-DDA against an independent reference in f64: for random and adversarial rays on
//! grids from 1x1x1 to 512^3, every cell the ray really passes through (for longer than f32 can
//! resolve) is visited, in order, consecutive cells are face neighbours, and the walk never
//! exceeds nx + ny + nz + 3 cells.

mod common;

use common::Rng;
use glam::{DVec3, Vec3};
use gridtrace::geometry::{Aabb, Ray};
use gridtrace::grid::Grid;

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
fn reference_cells(grid: &Grid, ray: &Ray, min_len: f64) -> Vec<(Choices, f64)> {
    let o = DVec3::new(ray.origin.x as f64, ray.origin.y as f64, ray.origin.z as f64);
    let d = DVec3::new(ray.dir.x as f64, ray.dir.y as f64, ray.dir.z as f64);
    let plane = |a: usize, k: u32| grid.plane(a, k) as f64;
    let (mut t0, mut t1) = (0.0f64, f64::MAX);
    for a in 0..3 {
        let (bmin, bmax) = (plane(a, 0), plane(a, grid.dims[a]));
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

fn check(grid: &Grid, ray: &Ray, what: &str) {
    let visited = grid.visited_cells(ray, 0.0, f32::MAX);
    let cap = grid.dims.iter().map(|&d| d as usize).sum::<usize>() + 3;
    assert!(visited.len() <= cap, "{what}: {} cells > cap {cap}", visited.len());
    for w in visited.windows(2) {
        let steps: u32 = (0..3).map(|a| w[0][a].abs_diff(w[1][a])).sum();
        assert_eq!(steps, 1, "{what}: consecutive cells {:?} -> {:?} are not face neighbours", w[0], w[1]);
    }
    // Segments shorter than a few f32 ulps of the magnitudes involved (origin, box, distance)
    // cannot be resolved by any f32 walk: they pass within rounding of a cell edge or corner.
    let magnitude = ray.origin.abs().max_element()
        + grid.bounds.min.abs().max(grid.bounds.max.abs()).max_element()
        + (grid.bounds.center() - ray.origin).length()
        + grid.bounds.extent().length();
    let min_len = 1e-4 * grid.cell_size.min_element() as f64 + 4.0 * f32::EPSILON as f64 * magnitude as f64;
    let reference = reference_cells(grid, ray, min_len);
    let mut at = 0;
    for (cell, len) in &reference {
        let fits = |c: &[u32; 3]| (0..3).all(|a| cell[a].0 <= c[a] && c[a] <= cell[a].1);
        match visited[at..].iter().position(fits) {
            Some(i) => at += i + 1,
            None => panic!(
                "{what}: {ray:?} skipped cell {cell:?} crossed over length {len:e}; visited {} cells, reference {}",
                visited.len(),
                reference.len()
            ),
        }
    }
}

fn adversarial_rays(grid: &Grid, rng: &mut Rng, n: usize) -> Vec<Ray> {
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
    for dims in [[1, 1, 1], [2, 3, 5], [17, 1, 9], [64, 64, 64], [200, 3, 150], [512, 512, 512]] {
        let grid = empty_grid(bounds, dims);
        let n = if dims[0] >= 512 { 300 } else { 1500 };
        for (i, ray) in adversarial_rays(&grid, &mut rng, n).iter().enumerate() {
            check(&grid, ray, &format!("grid {dims:?} ray {i}"));
        }
    }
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
        check(&grid, &Ray::new(o, dir), "far");
    }
}

#[test]
fn non_finite_rays_end_at_once_as_misses() {
    let grid = empty_grid(Aabb { min: Vec3::ZERO, max: Vec3::ONE }, [4, 4, 4]);
    for ray in [Ray::new(Vec3::splat(f32::NAN), Vec3::X), Ray::new(Vec3::ZERO, Vec3::new(f32::NAN, 0.0, 1.0))] {
        assert!(grid.visited_cells(&ray, 0.0, f32::MAX).is_empty());
    }
}
