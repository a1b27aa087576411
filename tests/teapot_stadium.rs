//! "The teapot in a stadium costs what the teapot costs" (issue 11): cells and triangle tests
//! per camera ray on `scenes/teapot-stadium.glb` against the same teapot alone, on the uniform
//! and the two-level grid; on the rays that hit the teapot, the two-level grid in the stadium
//! must stay within 2x of the two-level and of the uniform grid on the teapot alone. Figures are printed
//! (`-- --nocapture`) for docs/design.md.

use glam::Vec3;
use gridtrace::accel::{Accel, Traversal};
use gridtrace::geometry::Aabb;
use gridtrace::grid::{Grid, GridOptions, Mailbox, TraversalCounters};
use gridtrace::scene::{self, LoadOptions, Scene};
use gridtrace::two_level::{TwoLevelGrid, TwoLevelOptions};

/// The teapot's triangles: the file's first node (see `examples/make_scenes.rs`).
const TEAPOT_TRIANGLES: usize = 16_256;

/// Per camera ray (mailbox on, as the CPU tracer traces them): cells, tests and the hit triangle.
fn primary_costs(scene: &Scene, accel: Accel, w: u32, h: u32) -> Vec<(u64, u64, Option<u32>)> {
    let frame = scene.cameras[0].frame(w, h).unwrap();
    let tris: Vec<[Vec3; 3]> = (0..scene.triangle_count() as u32).map(|i| scene.triangle(i)).collect();
    let mut out = Vec::new();
    for y in 0..h {
        for x in 0..w {
            let ray = frame.ray(x as f32 + 0.5, y as f32 + 0.5);
            let mut c = TraversalCounters::default();
            let hit = accel.closest_hit_filtered(&tris, &ray, 0.0, f32::MAX, &mut c, &mut Mailbox::default());
            out.push((c.cells, c.tests, hit.map(|h| h.prim)));
        }
    }
    out
}

/// Mean cells and tests over the rays `keep` selects.
fn mean(costs: &[(u64, u64, Option<u32>)], keep: &[bool]) -> (f64, f64) {
    let n = keep.iter().filter(|&&k| k).count() as f64;
    let sum = |f: fn(&(u64, u64, Option<u32>)) -> u64| {
        costs.iter().zip(keep).filter(|(_, &k)| k).map(|(c, _)| f(c)).sum::<u64>() as f64 / n
    };
    (sum(|c| c.0), sum(|c| c.1))
}

#[test]
fn teapot_in_a_stadium_against_the_teapot_alone() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/teapot-stadium.glb");
    let stadium = scene::load(&path, &LoadOptions::default()).unwrap();
    let tris: Vec<[Vec3; 3]> = (0..TEAPOT_TRIANGLES as u32).map(|i| stadium.triangle(i)).collect();
    let mut teapot = Scene::from_triangles(&tris);
    teapot.cameras = stadium.cameras.clone();
    let mut b = Aabb::EMPTY;
    tris.iter().flatten().for_each(|&p| b.grow(p));
    assert!(b.extent().max_element() < 4.0, "the first {TEAPOT_TRIANGLES} triangles are the teapot: {b:?}");
    let (w, h) = (160, 90);
    let mut costs = Vec::new();
    for scene in [&stadium, &teapot] {
        let grid = Grid::build(scene, &GridOptions::default()).unwrap();
        let two_level = TwoLevelGrid::build(scene, &TwoLevelOptions::default()).unwrap();
        costs.push(primary_costs(scene, Accel::from(&grid), w, h));
        costs.push(primary_costs(scene, Accel::from(&two_level), w, h));
    }
    // Rays that hit the teapot in the stadium (the others cross the stadium to its stands or
    // floor, where the teapot alone has nothing to hit).
    let on_teapot: Vec<bool> = costs[0].iter().map(|c| c.2.is_some_and(|p| (p as usize) < TEAPOT_TRIANGLES)).collect();
    let all = vec![true; on_teapot.len()];
    let teapot_rays = on_teapot.iter().filter(|&&k| k).count();
    assert!(teapot_rays > (w * h / 10) as usize, "{teapot_rays} rays hit the teapot: the comparison needs them");
    for (i, name) in
        ["stadium, grid", "stadium, two-level", "teapot alone, grid", "teapot alone, two-level"].iter().enumerate()
    {
        let (a, t) = (mean(&costs[i], &all), mean(&costs[i], &on_teapot));
        println!(
            "{name:<24} all rays: cells {:7.2} tests {:8.2} | the {teapot_rays} teapot rays: cells {:7.2} tests {:8.2}",
            a.0, a.1, t.0, t.1
        );
    }
    // Same hits on the teapot with and without the stadium, by either structure.
    for c in &costs[1..] {
        let same = costs[0].iter().zip(c).zip(&on_teapot).filter(|((a, b), &k)| k && a.2 == b.2).count();
        assert!(same * 100 >= teapot_rays * 99, "{same} of {teapot_rays} teapot rays hit the same triangle");
    }
    let (stadium_two, stadium_grid) = (mean(&costs[1], &on_teapot), mean(&costs[0], &on_teapot));
    // Issue 11's bound, on the rays that hit the teapot: the two-level grid in the stadium costs
    // at most twice what the same structure costs on the teapot alone, and what the uniform grid
    // costs there, in cells and in tests.
    for alone in [mean(&costs[3], &on_teapot), mean(&costs[2], &on_teapot)] {
        assert!(stadium_two.0 <= 2.0 * alone.0, "cells {} vs teapot alone {}", stadium_two.0, alone.0);
        assert!(stadium_two.1 <= 2.0 * alone.1, "tests {} vs teapot alone {}", stadium_two.1, alone.1);
    }
    // The two-level grid removes most of the uniform grid's cost of the stadium.
    assert!(
        stadium_two.1 * 4.0 < stadium_grid.1,
        "two-level tests/ray {} vs uniform {}",
        stadium_two.1,
        stadium_grid.1
    );
}
