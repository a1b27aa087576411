//! The hard cases, each on the CPU with both structures (the uniform and the two-level grid;
//! every CPU render is repeated on two-level grids and must be identical) and (through camera
//! renders) on the GPU: rays from inside
//! closed meshes never escape, axis-parallel rays in grid planes match brute force, surfaces lit
//! at grazing angles show no acne at any scale, thin walls do not leak, scaled and translated
//! copies of a scene see the same triangles, and degenerate input renders without NaN.
//! Figures are printed (`-- --nocapture`) for docs/robustness.md.

mod common;

use common::{gpu_context, models_dir, Rng};
use glam::{Mat4, Vec3};
use gridtrace::accel::{Accel, Traversal};
use gridtrace::brute::brute_force_closest_hit;
use gridtrace::camera::Camera;
use gridtrace::geometry::Ray;
use gridtrace::gpu::{GpuOptions, GpuTracer};
use gridtrace::grid::{Grid, GridOptions, TraversalCounters};
use gridtrace::render::{AovSet, CpuTracer, RenderOutput, RenderSettings};
use gridtrace::scene::{self, Light, LightKind, LoadOptions, Scene};
use gridtrace::two_level::{TwoLevelGrid, TwoLevelOptions};
use rayon::prelude::*;

fn all_aovs(width: u32, height: u32) -> RenderSettings {
    RenderSettings { width, height, aovs: AovSet { depth: true, prim: true, visibility: true }, ..Default::default() }
}

/// Two-level grids over `scene`: one whose top planes are `grid`'s (so the hard cases built on
/// those planes meet the top level), one with the default densities.
fn two_level_grids(scene: &Scene, grid: &Grid) -> Vec<TwoLevelGrid> {
    [TwoLevelOptions { top_dims: Some(grid.dims), ..Default::default() }, TwoLevelOptions::default()]
        .iter()
        .map(|o| TwoLevelGrid::build(scene, o).unwrap())
        .collect()
}

/// The uniform grid and the two-level grids, as the structures the ray-level checks loop over.
fn structures<'a>(grid: &'a Grid, two_level: &'a [TwoLevelGrid]) -> Vec<Accel<'a>> {
    std::iter::once(Accel::from(grid)).chain(two_level.iter().map(Accel::from)).collect()
}

/// The same view on both tracers (GPU `None` without an adapter outside CI; the GPU's render on
/// the uniform grid is returned). The CPU render is repeated on two-level grids, which must give
/// the same image and AOVs to the bit, and so must the GPU's on the first of them.
fn render_both(
    scene: &Scene,
    grid: &Grid,
    camera: &Camera,
    settings: &RenderSettings,
) -> (RenderOutput, Option<RenderOutput>) {
    let frame = camera.frame(settings.width, settings.height).unwrap();
    let cpu = CpuTracer::new(scene, grid).render(&frame, settings, &|_| {});
    for two_level in two_level_grids(scene, grid) {
        let other = CpuTracer::new(scene, &two_level).render(&frame, settings, &|_| {});
        let top = two_level.info.top_dims;
        assert_eq!(cpu.prim, other.prim, "two-level (top {top:?}) hits other triangles than the uniform grid");
        assert_eq!(cpu.depth, other.depth, "two-level (top {top:?}) depth differs");
        assert_eq!(cpu.visibility, other.visibility, "two-level (top {top:?}) shadows differ");
        assert_eq!(cpu.color, other.color, "two-level (top {top:?}) colors differ");
    }
    let gpu = gpu_context().map(|ctx| {
        // The GPU on the two-level grid whose top planes are the uniform grid's (where these
        // cases put their triangles and rays) walks as the CPU does: the CPU's image, bit for bit.
        let two_level = &two_level_grids(scene, grid)[0];
        let mut t = GpuTracer::new(&ctx.device, &ctx.queue, scene, two_level, GpuOptions::default()).unwrap();
        let gpu = t.render(&frame, settings, &|_| {}).unwrap();
        let top = two_level.info.top_dims;
        assert_eq!(cpu.prim, gpu.prim, "GPU two-level (top {top:?}) hits other triangles than the CPU");
        assert_eq!(cpu.depth, gpu.depth, "GPU two-level (top {top:?}) depth differs from the CPU's");
        assert_eq!(cpu.visibility, gpu.visibility, "GPU two-level (top {top:?}) shadows differ from the CPU's");
        assert_eq!(cpu.color, gpu.color, "GPU two-level (top {top:?}) colors differ from the CPU's");
        let mut t = GpuTracer::new(&ctx.device, &ctx.queue, scene, grid, GpuOptions::default()).unwrap();
        t.render(&frame, settings, &|_| {}).unwrap()
    });
    (cpu, gpu)
}

/// Fraction of pixels whose primitive ids agree.
fn prim_agreement(a: &RenderOutput, b: &RenderOutput) -> f64 {
    let (pa, pb) = (a.prim.as_ref().unwrap(), b.prim.as_ref().unwrap());
    pa.iter().zip(pb).filter(|(x, y)| x == y).count() as f64 / pa.len() as f64
}

fn uv_sphere(center: Vec3, radius: f32, lon: u32, lat: u32) -> Scene {
    let mut s = Scene::from_triangles(&[]);
    let rot = Mat4::from_rotation_y(0.3) * Mat4::from_rotation_x(0.7);
    s.positions.push(center + rot.transform_vector3(Vec3::Y * radius));
    for i in 1..lat {
        let theta = std::f32::consts::PI * i as f32 / lat as f32;
        for j in 0..lon {
            let phi = 2.0 * std::f32::consts::PI * j as f32 / lon as f32;
            let p = Vec3::new(theta.sin() * phi.cos(), theta.cos(), theta.sin() * phi.sin()) * radius;
            s.positions.push(center + rot.transform_vector3(p));
        }
    }
    s.positions.push(center + rot.transform_vector3(-Vec3::Y * radius));
    let ring = |i: u32, j: u32| 1 + (i - 1) * lon + j % lon;
    let south = s.positions.len() as u32 - 1;
    for j in 0..lon {
        s.triangles.push([0, ring(1, j + 1), ring(1, j)]);
        s.triangles.push([south, ring(lat - 1, j), ring(lat - 1, j + 1)]);
        for i in 1..lat - 1 {
            let (a, b, c, d) = (ring(i, j), ring(i, j + 1), ring(i + 1, j), ring(i + 1, j + 1));
            s.triangles.push([a, b, d]);
            s.triangles.push([a, d, c]);
        }
    }
    s.triangle_materials = vec![0; s.triangles.len()];
    s
}

fn indexed_cube(lo: Vec3, hi: Vec3) -> Scene {
    let mut s = Scene::from_triangles(&[]);
    for i in 0..8 {
        s.positions.push(Vec3::new(
            if i & 1 == 0 { lo.x } else { hi.x },
            if i & 2 == 0 { lo.y } else { hi.y },
            if i & 4 == 0 { lo.z } else { hi.z },
        ));
    }
    let faces = [[0, 2, 3, 1], [4, 5, 7, 6], [0, 1, 5, 4], [2, 6, 7, 3], [0, 4, 6, 2], [1, 3, 7, 5]];
    for f in faces {
        s.triangles.push([f[0], f[1], f[2]]);
        s.triangles.push([f[0], f[2], f[3]]);
    }
    s.triangle_materials = vec![0; 12];
    s
}

/// Rays from inside: random directions from several interior points, plus rays aimed exactly
/// at every vertex and edge midpoint. Returns (rays, misses) on the CPU.
fn rays_from_inside(scene: &Scene, grid: &impl Traversal, inside: &[Vec3], random_per_point: usize) -> (usize, usize) {
    let tris: Vec<[Vec3; 3]> = (0..scene.triangle_count() as u32).map(|i| scene.triangle(i)).collect();
    let mut targets: Vec<Vec3> = scene.positions.clone();
    for t in &scene.triangles {
        for k in 0..3 {
            targets.push((scene.positions[t[k] as usize] + scene.positions[t[(k + 1) % 3] as usize]) * 0.5);
        }
    }
    let mut rays = Vec::new();
    let mut rng = Rng(0xC105ED);
    for &o in inside {
        rays.extend(targets.iter().map(|&t| Ray::new(o, (t - o).normalize())));
        rays.extend((0..random_per_point).map(|_| Ray::new(o, rng.unit())));
    }
    let misses = rays
        .par_iter()
        .filter(|r| grid.closest_hit(&tris, r, 0.0, f32::MAX, &mut TraversalCounters::default()).is_none())
        .count();
    (rays.len(), misses)
}

/// Six 90-degree views from `eye`: a cube map of rays in all directions, on both tracers.
fn cube_map_misses(scene: &Scene, grid: &Grid, eye: Vec3, size: u32) -> (usize, usize, Option<usize>) {
    let views = [
        (Vec3::X, Vec3::Y),
        (-Vec3::X, Vec3::Y),
        (Vec3::Y, Vec3::Z),
        (-Vec3::Y, Vec3::Z),
        (Vec3::Z, Vec3::Y),
        (-Vec3::Z, Vec3::Y),
    ];
    let settings = all_aovs(size, size);
    let (mut rays, mut cpu_misses, mut gpu_misses) = (0, 0, Some(0));
    for (f, up) in views {
        let cam = Camera { eye, target: eye + f, up, yfov: 90f32.to_radians() };
        let (cpu, gpu) = render_both(scene, grid, &cam, &settings);
        rays += cpu.prim.as_ref().unwrap().len();
        cpu_misses += cpu.prim.as_ref().unwrap().iter().filter(|&&p| p < 0.0).count();
        gpu_misses = match (gpu_misses, gpu) {
            (Some(m), Some(g)) => Some(m + g.prim.as_ref().unwrap().iter().filter(|&&p| p < 0.0).count()),
            _ => None,
        };
    }
    (rays, cpu_misses, gpu_misses)
}

#[test]
fn rays_from_inside_closed_meshes_never_escape() {
    let mut meshes = vec![
        ("cube", indexed_cube(Vec3::new(-1.0, -0.5, -2.0), Vec3::new(1.5, 2.0, 0.25))),
        ("sphere 101k", uv_sphere(Vec3::new(0.3, -0.2, 0.1), 1.7, 320, 160)),
    ];
    if let Some(dir) = models_dir() {
        // The Box model: a closed cube whose faces have their own (bit-identical) vertices.
        meshes.push(("Box.gltf", scene::load(&dir.join("Box/Box.gltf"), &LoadOptions::default()).unwrap()));
    }
    for (name, mut scene) in meshes {
        let grid = Grid::build(&scene, &GridOptions::default()).unwrap();
        let c = grid.bounds.center();
        let e = grid.bounds.extent() * 0.2;
        let inside = [
            c,
            c + e * Vec3::new(0.5, -0.3, 0.2),
            c - e * Vec3::new(0.4, 0.6, -0.1),
            c + e * Vec3::new(-0.9, 0.9, 0.9),
        ];
        let random = 1_000_000 / inside.len() + 1;
        let two_level = two_level_grids(&scene, &grid);
        for accel in structures(&grid, &two_level) {
            let (rays, misses) = rays_from_inside(&scene, &accel, &inside, random);
            let kind = accel.kind();
            println!("closed {name} ({kind:?}): {rays} CPU rays from inside (vertices, edge midpoints, random), {misses} misses");
            assert_eq!(misses, 0, "{name} ({kind:?}): rays escaped");
        }
        scene.lights.clear();
        let (rays, cpu, gpu) = cube_map_misses(&scene, &grid, inside[1], 236);
        println!("closed {name}: cube map of {rays} rays: CPU misses {cpu}, GPU misses {gpu:?}");
        assert_eq!(cpu, 0);
        assert!(gpu.is_none_or(|g| g == 0), "{name}: GPU rays escaped: {gpu:?}");
    }
}

#[test]
fn axis_parallel_rays_in_grid_planes_match_brute_force() {
    // Triangles lying exactly in the grid's cell planes, rays along those planes.
    let probe = Scene::from_triangles(&[[Vec3::ZERO, Vec3::new(8.0, 0.0, 0.0), Vec3::new(0.0, 8.0, 8.0)]]);
    let dims = Some([8, 8, 8]);
    let g0 = Grid::build(&probe, &GridOptions { dims, ..Default::default() }).unwrap();
    let mut tris = vec![probe.triangle(0)];
    let mut rng = Rng(4);
    for _ in 0..400 {
        let axis = (rng.next_u64() % 3) as usize;
        // Interior planes and points, so the scene box (and with it every plane) stays put.
        let k = 1 + (rng.next_u64() % 7) as u32;
        let plane = g0.plane(axis, k);
        let inner = gridtrace::geometry::Aabb { min: Vec3::splat(0.5), max: Vec3::splat(7.5) };
        let mut t = [rng.point_in(&inner), rng.point_in(&inner), rng.point_in(&inner)];
        t.iter_mut().for_each(|p| p[axis] = plane);
        tris.push(t);
    }
    let scene = Scene::from_triangles(&tris);
    let grid = Grid::build(&scene, &GridOptions { dims, ..Default::default() }).unwrap();
    assert_eq!(grid.bounds, g0.bounds);
    let all: Vec<[Vec3; 3]> = (0..scene.triangle_count() as u32).map(|i| scene.triangle(i)).collect();
    let mut checked = 0;
    let two_level = two_level_grids(&scene, &grid);
    let accels = structures(&grid, &two_level);
    for _ in 0..20_000 {
        let axis = (rng.next_u64() % 3) as usize;
        let along = (axis + 1 + (rng.next_u64() % 2) as usize) % 3;
        let mut o = rng.point_in(&grid.bounds);
        o[axis] = grid.plane(axis, (rng.next_u64() % 9) as u32);
        o[along] = grid.bounds.min[along] - 1.0;
        let mut d = Vec3::ZERO;
        d[along] = 1.0;
        let ray = Ray::new(o, d);
        let b = brute_force_closest_hit(&all, |i| scene.is_degenerate(i), &ray, 0.0, f32::MAX);
        for accel in &accels {
            let g = accel.closest_hit(&all, &ray, 0.0, f32::MAX, &mut TraversalCounters::default());
            assert_eq!(
                g.map(|h| (h.t, h.prim)),
                b.map(|h| (h.t, h.prim)),
                "{ray:?}: {:?} {g:?} brute {b:?}",
                accel.kind()
            );
        }
        checked += 1;
    }
    println!("axis-parallel in-plane rays: {checked} checked against brute force");
    // GPU: a camera in a cell plane looking along another axis puts the middle row of rays
    // (odd height) in that plane; the whole image must match the CPU's.
    let eye = Vec3::new(grid.bounds.min.x - 2.0, grid.plane(1, 4), grid.plane(2, 3) + 0.37);
    let cam = Camera { eye, target: eye + Vec3::X, up: Vec3::Y, yfov: 1.0 };
    let (cpu, gpu) = render_both(&scene, &grid, &cam, &all_aovs(129, 97));
    if let Some(gpu) = gpu {
        let agree = prim_agreement(&cpu, &gpu);
        println!("axis-parallel view: GPU/CPU prim agreement {:.4}%", agree * 100.0);
        assert!(agree >= 0.999);
        assert_eq!(cpu.prim.as_ref().unwrap()[48 * 129..49 * 129], gpu.prim.as_ref().unwrap()[48 * 129..49 * 129]);
    }
}

/// Hits that lie exactly on a cell face (triangles in the grid's cell planes, oblique rays,
/// some aimed at cell edges and corners) are never lost: the hit counts in the cell the walk is
/// in once t <= that cell's exit, and a triangle touching a plane is listed in the cells on both
/// sides, so a hit whose rounded t lands just past one cell's exit is taken in the next. This is
/// why the cell exits need no Ize-style widening (which would accept a hit in the wrong cell and
/// break the exact "closest hit, lowest id on ties" answer the oracle tests demand).
#[test]
fn hits_on_cell_faces_are_never_lost() {
    let probe = Scene::from_triangles(&[[Vec3::ZERO, Vec3::new(8.0, 0.0, 0.0), Vec3::new(0.0, 8.0, 8.0)]]);
    let dims = Some([8, 8, 8]);
    let g0 = Grid::build(&probe, &GridOptions { dims, ..Default::default() }).unwrap();
    let mut tris = vec![probe.triangle(0)];
    let mut rng = Rng(17);
    for _ in 0..300 {
        let axis = (rng.next_u64() % 3) as usize;
        let plane = g0.plane(axis, 1 + (rng.next_u64() % 7) as u32);
        let inner = gridtrace::geometry::Aabb { min: Vec3::splat(0.5), max: Vec3::splat(7.5) };
        let mut t = [rng.point_in(&inner), rng.point_in(&inner), rng.point_in(&inner)];
        t.iter_mut().for_each(|p| p[axis] = plane);
        tris.push(t);
    }
    let scene = Scene::from_triangles(&tris);
    let grid = Grid::build(&scene, &GridOptions { dims, ..Default::default() }).unwrap();
    assert_eq!(grid.bounds, g0.bounds);
    let all: Vec<[Vec3; 3]> = (0..scene.triangle_count() as u32).map(|i| scene.triangle(i)).collect();
    let corner = |rng: &mut Rng| {
        // A point on a cell edge or corner: two or three coordinates on planes.
        let mut p = rng.point_in(&grid.bounds);
        for a in 0..3 {
            if rng.next_u64() % 3 != 0 {
                p[a] = grid.plane(a, (rng.next_u64() % 9) as u32);
            }
        }
        p
    };
    let (mut hits, mut rays) = (0, 0);
    let two_level = two_level_grids(&scene, &grid);
    let accels = structures(&grid, &two_level);
    for q in 0..30_000 {
        let o = rng.point_in(&grid.bounds) + rng.unit() * 6.0;
        let target = if q % 2 == 0 { corner(&mut rng) } else { rng.point_in(&grid.bounds) };
        let ray = Ray::new(o, (target - o).normalize_or_zero());
        let b = brute_force_closest_hit(&all, |i| scene.is_degenerate(i), &ray, 0.0, f32::MAX);
        for accel in &accels {
            let g = accel.closest_hit(&all, &ray, 0.0, f32::MAX, &mut TraversalCounters::default());
            assert_eq!(g.map(|h| (h.t, h.prim)), b.map(|h| (h.t, h.prim)), "{ray:?} ({:?})", accel.kind());
            let mut mailbox = gridtrace::grid::Mailbox::default();
            let m =
                accel.closest_hit_filtered(&all, &ray, 0.0, f32::MAX, &mut TraversalCounters::default(), &mut mailbox);
            assert_eq!(
                m.map(|h| (h.t, h.prim)),
                b.map(|h| (h.t, h.prim)),
                "{ray:?} with the mailbox ({:?})",
                accel.kind()
            );
        }
        hits += b.is_some() as usize;
        rays += 1;
    }
    println!("hits on cell faces: {rays} rays, {hits} hits, all equal to brute force (t and id)");
    assert!(hits > rays / 4, "too few hits ({hits}) to prove anything");
    // The GPU: a view straight into the stack of planes, against the CPU.
    let eye = grid.bounds.min - Vec3::new(3.0, 2.0, 4.0);
    let camera = Camera { eye, target: grid.bounds.center(), up: Vec3::Y, yfov: 0.9 };
    let (cpu, gpu) = render_both(&scene, &grid, &camera, &all_aovs(128, 96));
    if let Some(gpu) = gpu {
        let agree = prim_agreement(&cpu, &gpu);
        println!("hits on cell faces, GPU view: prim agreement with the CPU {:.4}%", agree * 100.0);
        assert!(agree >= 0.999);
    }
}

/// `x` moved `n` ulps up or down (positive `x`: its bit pattern is monotonic).
fn ulps(x: f32, n: u32, up: bool) -> f32 {
    assert!(x > 0.0);
    f32::from_bits(if up { x.to_bits() + n } else { x.to_bits() - n })
}

#[test]
fn hits_in_cells_crossed_for_a_few_ulps_are_found() {
    // A small triangle in the corner of a cell, its nearest vertex one ulp from a cell edge
    // (x = A, y = B), so it is listed in that cell only; rays climb diagonally past the edge and
    // hit it a few ulps inside the cell, which they cross for a few ulps only. Where f32 orders
    // the two plane crossings the wrong way round (or equal), a walk that follows the computed
    // order alone steps past that cell and loses the hit; the conservative walk visits it as a
    // side cell.
    let probe = Scene::from_triangles(&[[Vec3::ZERO, Vec3::new(8.0, 0.0, 0.0), Vec3::new(0.0, 8.0, 8.0)]]);
    let dims = Some([8, 8, 8]);
    let g0 = Grid::build(&probe, &GridOptions { dims, ..Default::default() }).unwrap();
    let mut tris = vec![probe.triangle(0)];
    let mut edges = Vec::new();
    for i in 1..8 {
        for j in 1..8 {
            let (a, b) = (g0.plane(0, i), g0.plane(1, j));
            let c = g0.plane(2, (i + j) % 7) + 0.5 * g0.cell_size.z;
            let v0 = Vec3::new(ulps(a, 1, false), ulps(b, 1, true), c);
            tris.push([v0, v0 - Vec3::new(0.4, 0.0, 0.0), v0 + Vec3::new(0.0, 0.4, 0.0)]);
            edges.push((tris.len() as u32 - 1, a, b, c, [i - 1, j]));
        }
    }
    let scene = Scene::from_triangles(&tris);
    let grid = Grid::build(&scene, &GridOptions { dims, ..Default::default() }).unwrap();
    assert_eq!(grid.bounds, g0.bounds);
    let all: Vec<[Vec3; 3]> = (0..scene.triangle_count() as u32).map(|i| scene.triangle(i)).collect();
    let mut rng = Rng(0xC0FE);
    let two_level = two_level_grids(&scene, &grid);
    let accels = structures(&grid, &two_level);
    let (mut hits, mut misordered_hits) = (0, 0);
    let mut misordered_rays = Vec::new();
    for _ in 0..40_000 {
        let (id, a, b, c, cell) = edges[(rng.next_u64() % edges.len() as u64) as usize];
        let q = Vec3::new(
            ulps(a, 1 + (rng.next_u64() % 2) as u32, false),
            ulps(b, 1 + (rng.next_u64() % 2) as u32, true),
            c,
        );
        let dir =
            Vec3::new(1.0 + rng.range(-1e-3, 1e-3), 1.0 + rng.range(-1e-3, 1e-3), rng.range(0.3, 0.9)).normalize();
        let ray = Ray::new(q - dir * rng.range(2.0, 5.0), dir);
        let brute = brute_force_closest_hit(&all, |i| scene.is_degenerate(i), &ray, 0.0, f32::MAX);
        for accel in &accels {
            let g = accel.closest_hit(&all, &ray, 0.0, f32::MAX, &mut TraversalCounters::default());
            assert_eq!(g.map(|h| (h.t, h.prim)), brute.map(|h| (h.t, h.prim)), "{ray:?} ({:?})", accel.kind());
            let mut mailbox = gridtrace::grid::Mailbox::default();
            let m =
                accel.closest_hit_filtered(&all, &ray, 0.0, f32::MAX, &mut TraversalCounters::default(), &mut mailbox);
            let kind = accel.kind();
            assert_eq!(m.map(|h| (h.t, h.prim)), brute.map(|h| (h.t, h.prim)), "{ray:?} with the mailbox ({kind:?})");
        }
        if brute.is_some_and(|h| h.prim == id) {
            hits += 1;
            // The walk's own crossing arithmetic: y = B is truly crossed first (the hit lies
            // above it and left of x = A); f32 saying otherwise is the case a plain DDA loses.
            let tx = (a - ray.origin.x) * ray.inv_dir.x;
            let ty = (b - ray.origin.y) * ray.inv_dir.y;
            if tx <= ty {
                misordered_hits += 1;
                misordered_rays.push((ray, cell));
            }
        }
    }
    println!("corner cells: {hits} hits on the corner triangles, {misordered_hits} with the crossings misordered in f32, all equal to brute force");
    assert!(
        hits > 1000 && misordered_hits > 50,
        "the rays must exercise the case: {hits} hits, {misordered_hits} misordered"
    );
    // The GPU's walk visits the corner cell of every misordered ray too.
    if let Some(ctx) = gpu_context() {
        let rays: Vec<Ray> = misordered_rays.iter().map(|r| r.0).collect();
        let visits = gridtrace::gpu::walk::gpu_visited_cells(&ctx.device, &ctx.queue, &grid, &rays).unwrap();
        for ((ray, [x, y]), v) in misordered_rays.iter().zip(&visits) {
            assert!(v.iter().any(|c| c[0] == *x && c[1] == *y), "GPU walk of {ray:?} misses cell x {x} y {y}: {v:?}");
        }
        println!("corner cells, GPU walk: all {} misordered rays visit the corner cell", rays.len());
    }
}

/// A large plane lit at grazing angles, `scale` and `offset` applied to everything.
fn grazing_scene(scale: f32, offset: Vec3) -> (Scene, Camera) {
    let p = |x: f32, y: f32, z: f32| Vec3::new(x, y, z) * scale + offset;
    let mut scene = Scene::from_triangles(&[
        [p(-50.0, 0.0, -50.0), p(50.0, 0.0, -50.0), p(50.0, 0.0, 50.0)],
        [p(-50.0, 0.0, -50.0), p(50.0, 0.0, 50.0), p(-50.0, 0.0, 50.0)],
    ]);
    let light =
        |kind, position, direction| Light { kind, position, direction, color: Vec3::ONE, intensity: 1.0, range: None };
    scene.lights = vec![
        light(LightKind::Directional, Vec3::ZERO, Vec3::new(1.0, -0.02, 0.3).normalize()),
        light(LightKind::Point, p(-60.0, 0.5, 10.0), Vec3::Z),
        light(LightKind::Directional, Vec3::ZERO, Vec3::new(-0.2, -0.005, -1.0).normalize()),
    ];
    let camera = Camera { eye: p(0.0, 20.0, 60.0), target: p(0.0, 0.0, 0.0), up: Vec3::Y, yfov: 1.0 };
    (scene, camera)
}

#[test]
fn no_shadow_acne_at_grazing_angles_at_any_scale() {
    for (scale, offset) in
        [(1.0, Vec3::ZERO), (1.0, Vec3::splat(1e5)), (1e-4, Vec3::ZERO), (1e-4, Vec3::new(1.0, -2.0, 3.0))]
    {
        let (scene, camera) = grazing_scene(scale, offset);
        let grid = Grid::build(&scene, &GridOptions::default()).unwrap();
        let (cpu, gpu) = render_both(&scene, &grid, &camera, &all_aovs(200, 150));
        for (name, out) in [("cpu", Some(&cpu)), ("gpu", gpu.as_ref())] {
            let Some(out) = out else { continue };
            let prim = out.prim.as_ref().unwrap();
            let vis = out.visibility.as_ref().unwrap();
            let hits = prim.iter().filter(|&&p| p >= 0.0).count();
            let acne = prim.iter().zip(vis).filter(|(&p, &v)| p >= 0.0 && v < 1.0).count();
            println!("grazing scale {scale:e} offset {offset:?} {name}: {hits} lit pixels, {acne} shadowed (acne)");
            assert!(hits > 10_000, "{name}: the plane should fill the view");
            assert_eq!(acne, 0, "{name}: shadow acne at scale {scale} offset {offset:?}");
        }
    }
}

#[test]
fn thin_walls_do_not_leak_light() {
    // A thin slab (two faces 1e-4 apart) between a point light and a floor: the floor behind it
    // is in shadow, the floor beside it lit.
    for (gap, offset) in [(1e-4f32, Vec3::ZERO), (1e-4, Vec3::new(30.0, 5.0, -20.0))] {
        let q = |x0: f32, y0: f32, x1: f32, y1: f32, z: f32| {
            let (a, b, c, d) = (Vec3::new(x0, y0, z), Vec3::new(x1, y0, z), Vec3::new(x1, y1, z), Vec3::new(x0, y1, z));
            [[a + offset, b + offset, c + offset], [a + offset, c + offset, d + offset]]
        };
        let mut tris = Vec::new();
        tris.extend(q(-1.0, 0.0, 1.0, 2.0, 0.0));
        tris.extend(q(-1.0, 0.0, 1.0, 2.0, gap));
        // Floor: y = 0, z from -6 to 6.
        let f = |x: f32, z: f32| Vec3::new(x, 0.0, z) + offset;
        tris.push([f(-6.0, -6.0), f(6.0, -6.0), f(6.0, 6.0)]);
        tris.push([f(-6.0, -6.0), f(6.0, 6.0), f(-6.0, 6.0)]);
        let mut scene = Scene::from_triangles(&tris);
        scene.lights = vec![Light {
            kind: LightKind::Point,
            position: Vec3::new(0.0, 1.0, 3.0) + offset,
            direction: Vec3::Z,
            color: Vec3::ONE,
            intensity: 10.0,
            range: None,
        }];
        let grid = Grid::build(&scene, &GridOptions::default()).unwrap();
        let camera = Camera {
            eye: Vec3::new(0.0, 6.0, -6.0) + offset,
            target: Vec3::new(0.0, 0.0, -1.5) + offset,
            up: Vec3::Y,
            yfov: 0.9,
        };
        let (cpu, gpu) = render_both(&scene, &grid, &camera, &all_aovs(160, 120));
        let frame = camera.frame(160, 120).unwrap();
        for (name, out) in [("cpu", Some(&cpu)), ("gpu", gpu.as_ref())] {
            let Some(out) = out else { continue };
            let (prim, depth, vis) =
                (out.prim.as_ref().unwrap(), out.depth.as_ref().unwrap(), out.visibility.as_ref().unwrap());
            let mut leaks = 0;
            let mut shadowed_floor = 0;
            for y in 0..120 {
                for x in 0..160 {
                    let i = y * 160 + x;
                    if prim[i] < 4.0 {
                        continue;
                    }
                    // A floor point whose segment to the light crosses the slab's plane inside the slab.
                    let p = frame.ray(x as f32 + 0.5, y as f32 + 0.5).at(depth[i]) - offset;
                    let l = Vec3::new(0.0, 1.0, 3.0);
                    if p.z >= 0.0 {
                        continue;
                    }
                    let s = (0.0 - p.z) / (l.z - p.z);
                    let c = p + (l - p) * s;
                    if c.x.abs() < 0.98 && c.y > 0.02 && c.y < 1.98 {
                        shadowed_floor += 1;
                        leaks += (vis[i] > 0.0) as usize;
                    }
                }
            }
            println!("thin wall gap {gap:e} offset {offset:?} {name}: {shadowed_floor} floor pixels behind the wall, {leaks} lit (leaks)");
            assert!(shadowed_floor > 500);
            assert_eq!(leaks, 0, "{name}: light leaks through a wall of thickness {gap}");
        }
    }
}

fn transformed(scene: &Scene, camera: &Camera, m: Mat4) -> (Scene, Camera) {
    let mut s = scene.clone();
    s.positions.iter_mut().for_each(|p| *p = m.transform_point3(*p));
    s.lights.iter_mut().for_each(|l| l.position = m.transform_point3(l.position));
    let c = Camera { eye: m.transform_point3(camera.eye), target: m.transform_point3(camera.target), ..*camera };
    (s, c)
}

#[test]
fn scaled_and_translated_scenes_see_the_same_triangles() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/cornell-box.gltf");
    let scene = scene::load(&path, &LoadOptions::default()).unwrap();
    let camera = scene.cameras[0];
    let settings = all_aovs(160, 160);
    let grid = Grid::build(&scene, &GridOptions::default()).unwrap();
    let (reference, reference_gpu) = render_both(&scene, &grid, &camera, &settings);
    let cases = [
        ("scale 1e-4", Mat4::from_scale(Vec3::splat(1e-4)), 0.999),
        ("scale 1e4", Mat4::from_scale(Vec3::splat(1e4)), 0.999),
        (
            "scale 1e4, translate 1e5",
            Mat4::from_translation(Vec3::splat(1e5)) * Mat4::from_scale(Vec3::splat(1e4)),
            0.999,
        ),
        // Vertices already rounded to f32 at 1e5 m (here by the test; in a file, by its
        // buffers): f32 spacing there is 7.8 mm, 0.8% of the 1 m box, so the input itself
        // moves edges by a few percent of a pixel and 99.9% is out of reach for any f32 input.
        // Placed there by node transforms instead, the scene keeps its precision (see
        // scenes_placed_far_away_by_their_nodes_render_as_near_the_origin).
        ("translate 1e5", Mat4::from_translation(Vec3::new(1e5, -1e5, 1e5)), 0.97),
    ];
    for (name, m, required) in cases {
        let (s, c) = transformed(&scene, &camera, m);
        let g = Grid::build(&s, &GridOptions::default()).unwrap();
        let (cpu, gpu) = render_both(&s, &g, &c, &settings);
        let a = prim_agreement(&reference, &cpu);
        println!("{name}: CPU prim AOV equal to the unscaled one on {:.3}% of pixels", a * 100.0);
        assert!(a >= required, "{name}: {a}");
        if let (Some(gpu), Some(rg)) = (gpu, &reference_gpu) {
            let ag = prim_agreement(rg, &gpu);
            let cg = prim_agreement(&cpu, &gpu);
            println!("{name}: GPU {:.3}% vs its unscaled render, {:.3}% vs the CPU", ag * 100.0, cg * 100.0);
            assert!(ag >= required && cg >= 0.999);
        }
    }
}

/// `scenes/cornell-box.gltf` with all its root nodes (camera and lights included) under one new
/// node with `translation` and uniform `scale`, written to `dir`.
fn cornell_box_placed(dir: &std::path::Path, translation: [f64; 3], scale: f64) -> std::path::PathBuf {
    let source = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/cornell-box.gltf");
    let mut json: serde_json::Value = serde_json::from_slice(&std::fs::read(source).unwrap()).unwrap();
    let roots = json["scenes"][0]["nodes"].clone();
    let nodes = json["nodes"].as_array_mut().unwrap();
    nodes.push(serde_json::json!({"translation": translation, "scale": [scale, scale, scale], "children": roots}));
    let wrapper = nodes.len() - 1;
    json["scenes"][0]["nodes"] = serde_json::json!([wrapper]);
    let path = dir.join(format!("cornell-box-{}-{scale:e}.gltf", translation[0]));
    std::fs::write(&path, serde_json::to_vec(&json).unwrap()).unwrap();
    path
}

/// A scene placed far from the origin by its node transforms (as large-world glTF files are)
/// renders as it does near the origin: the loader composes transforms in f64 and recentres.
#[test]
fn scenes_placed_far_away_by_their_nodes_render_as_near_the_origin() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/cornell-box.gltf");
    let scene = scene::load(&path, &LoadOptions::default()).unwrap();
    let settings = all_aovs(160, 160);
    let grid = Grid::build(&scene, &GridOptions::default()).unwrap();
    let (reference, reference_gpu) = render_both(&scene, &grid, &scene.cameras[0], &settings);
    let dir = tempfile::tempdir().unwrap();
    for (name, translation, scale) in [
        ("node translate 1e5", [1e5, -1e5, 1e5], 1.0),
        ("node translate 1e7", [1e7, 1e7, -1e7], 1.0),
        ("node scale 1e4, translate 1e5", [1e5, 1e5, 1e5], 1e4),
        ("node scale 1e-4, translate 1e5", [1e5, 1e5, 1e5], 1e-4),
    ] {
        let placed = scene::load(&cornell_box_placed(dir.path(), translation, scale), &LoadOptions::default()).unwrap();
        assert!(placed.origin.length() > 1e4, "{name}: not recentred ({:?})", placed.origin);
        let g = Grid::build(&placed, &GridOptions::default()).unwrap();
        let (cpu, gpu) = render_both(&placed, &g, &placed.cameras[0], &settings);
        let a = prim_agreement(&reference, &cpu);
        println!("{name}: CPU prim AOV equal to the original's on {:.3}% of pixels", a * 100.0);
        assert!(a >= 0.999, "{name}: {a}");
        if let (Some(gpu), Some(rg)) = (gpu, &reference_gpu) {
            let (ag, cg) = (prim_agreement(rg, &gpu), prim_agreement(&cpu, &gpu));
            println!("{name}: GPU {:.3}% vs the original, {:.3}% vs the CPU", ag * 100.0, cg * 100.0);
            assert!(ag >= 0.999 && cg >= 0.999, "{name}: GPU {ag} {cg}");
        }
    }
}

#[test]
fn degenerate_input_renders_deterministically_without_nan() {
    let p = Vec3::new(0.3, 0.2, 0.1);
    let tris = vec![
        [Vec3::ZERO, Vec3::X, Vec3::Y],
        [p, p, p],                            // repeated vertices
        [Vec3::ZERO, Vec3::X, Vec3::X * 2.0], // collinear
        [Vec3::new(1e-9, 2e-9, 0.5), Vec3::new(1.1e-9, 2e-9, 0.5), Vec3::new(1e-9, 2.1e-9, 0.5)], // area 5e-21
        [Vec3::splat(-1e4), Vec3::new(1e4, -1e4, 0.0), Vec3::new(0.0, 1e4, 1e4)], // spans everything
        [Vec3::new(0.0, 0.0, 1.0), Vec3::new(1.0, 0.0, 1.0), Vec3::new(0.5, 1e-7, 1.0)], // sliver
    ];
    let mut scene = Scene::from_triangles(&tris);
    scene.lights = vec![Light {
        kind: LightKind::Point,
        position: Vec3::new(0.2, 0.5, 3.0),
        direction: Vec3::Z,
        color: Vec3::ONE,
        intensity: 5.0,
        range: None,
    }];
    let grid = Grid::build(&scene, &GridOptions::default()).unwrap();
    let degenerate: Vec<u32> = (0..scene.triangle_count() as u32).filter(|&i| scene.is_degenerate(i)).collect();
    assert_eq!(degenerate, vec![1, 2], "the repeated and the collinear triangle");
    assert_eq!(grid.info.degenerate_triangles, 2);
    let camera = Camera { eye: Vec3::new(0.4, 0.3, 4.0), target: Vec3::new(0.4, 0.3, 0.0), up: Vec3::Y, yfov: 0.8 };
    let settings = all_aovs(96, 96);
    let (a, gpu) = render_both(&scene, &grid, &camera, &settings);
    let (b, _) = render_both(&scene, &grid, &camera, &settings);
    assert!(a.color.iter().all(|c| c.is_finite()) && a.visibility.as_ref().unwrap().iter().all(|v| v.is_finite()));
    assert_eq!(a.color, b.color);
    assert_eq!(a.prim, b.prim);
    if let Some(g) = gpu {
        assert!(g.color.iter().all(|c| c.is_finite()));
        assert!(prim_agreement(&a, &g) >= 0.999);
    }
}
