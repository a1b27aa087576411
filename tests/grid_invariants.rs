//! The flat layout holds exactly what bounding-box insertion promises: every triangle in every
//! cell its box overlaps and in no other, ids ascending per cell, `cell_start` monotone.

mod common;

use common::{models_dir, scene_files, Rng, MODELS};
use glam::Vec3;
use gridtrace::geometry::Aabb;
use gridtrace::grid::{Grid, GridOptions, Insertion, Lattice};
use gridtrace::scene::{self, LoadOptions, Scene};
use gridtrace::two_level::{SubGrid, TwoLevelGrid, TwoLevelOptions};

fn overlaps_closed(a: &Aabb, b: &Aabb) -> bool {
    (0..3).all(|k| a.min[k] <= b.max[k] && a.max[k] >= b.min[k])
}

/// Checks the layout against an independent recount from `cell_box`, the boxes traversal uses.
fn check_invariants(name: &str, scene: &Scene, grid: &Grid) {
    let cells = grid.cell_count() as usize;
    assert_eq!(grid.cell_start.len(), cells + 1, "{name}");
    assert_eq!(grid.cell_start[0], 0);
    assert!(grid.cell_start.windows(2).all(|w| w[0] <= w[1]), "{name}: cell_start not monotone");
    assert_eq!(*grid.cell_start.last().unwrap() as usize, grid.prim_ids.len(), "{name}");
    for c in 0..cells {
        assert!(grid.cell(c).windows(2).all(|w| w[0] < w[1]), "{name}: cell {c} not strictly ascending");
    }
    // Expected cells per triangle, searched one cell beyond the float estimate on each side.
    let [nx, ny, nz] = grid.dims;
    let mut expected_refs = 0usize;
    for id in 0..scene.triangle_count() as u32 {
        let degenerate = scene.is_degenerate(id);
        let tb = Aabb::of_triangle(&scene.triangle(id));
        let lo = ((tb.min - grid.bounds.min) * grid.inv_cell_size).floor() - Vec3::ONE;
        let hi = ((tb.max - grid.bounds.min) * grid.inv_cell_size).floor() + Vec3::ONE;
        let clamp = |v: f32, n: u32| v.clamp(0.0, (n - 1) as f32) as u32;
        for z in clamp(lo.z, nz)..=clamp(hi.z, nz) {
            for y in clamp(lo.y, ny)..=clamp(hi.y, ny) {
                for x in clamp(lo.x, nx)..=clamp(hi.x, nx) {
                    let should = !degenerate && overlaps_closed(&tb, &grid.cell_box([x, y, z]));
                    let listed = grid.cell(grid.cell_index([x, y, z])).binary_search(&id).is_ok();
                    assert_eq!(should, listed, "{name}: triangle {id} in cell {x},{y},{z}: expected {should}");
                    expected_refs += should as usize;
                }
            }
        }
    }
    // Every expected entry is present, and the totals match: so there is no other entry.
    assert_eq!(expected_refs, grid.prim_ids.len(), "{name}: extra references");
    assert_eq!(grid.info.references_bbox as usize, expected_refs);
}

fn random_soup(n: usize, seed: u64, flat: bool) -> Scene {
    let mut rng = Rng(seed);
    let b = Aabb { min: Vec3::splat(-5.0), max: Vec3::splat(5.0) };
    let tris: Vec<[Vec3; 3]> = (0..n)
        .map(|_| {
            let c = rng.point_in(&b);
            let mut t = [c, c + rng.unit() * rng.range(0.01, 3.0), c + rng.unit() * rng.range(0.01, 3.0)];
            if flat {
                t.iter_mut().for_each(|p| p.y = 1.0);
            }
            t
        })
        .collect();
    Scene::from_triangles(&tris)
}

#[test]
fn random_soups_hold_the_bbox_invariants() {
    for (i, density) in [0.5f32, 2.0, 8.0, 30.0].into_iter().enumerate() {
        for flat in [false, true] {
            let scene = random_soup(400, 7 + i as u64, flat);
            let grid = Grid::build(&scene, &GridOptions { density, ..Default::default() }).unwrap();
            check_invariants(&format!("soup lambda {density} flat {flat}"), &scene, &grid);
        }
    }
}

#[test]
fn triangles_on_cell_planes_land_in_both_neighbours() {
    // A big triangle fixes the bounds; a small one then lies exactly in the plane between
    // x-cells 1 and 2, as the grid computes that plane.
    let big = [Vec3::ZERO, Vec3::new(4.0, 0.0, 0.0), Vec3::new(0.0, 4.0, 4.0)];
    let dims = Some([4, 4, 4]);
    let probe = Grid::build(&Scene::from_triangles(&[big]), &GridOptions { dims, ..Default::default() }).unwrap();
    let x = probe.plane(0, 2);
    let small = [Vec3::new(x, 1.0, 1.0), Vec3::new(x, 1.5, 1.0), Vec3::new(x, 1.0, 1.5)];
    let scene = Scene::from_triangles(&[big, small]);
    let grid = Grid::build(&scene, &GridOptions { dims, ..Default::default() }).unwrap();
    assert_eq!(grid.bounds, probe.bounds);
    check_invariants("plane", &scene, &grid);
    let xs: Vec<u32> = (0..64u32).filter(|&c| grid.cell(c as usize).contains(&1)).map(|c| c % 4).collect();
    assert!(xs.contains(&1) && xs.contains(&2), "x cells holding the in-plane triangle: {xs:?}");
}

#[test]
fn degenerate_triangles_are_left_out_and_counted() {
    let p = Vec3::new(1.0, 2.0, 3.0);
    let tris = [[Vec3::ZERO, Vec3::X, Vec3::Y], [p, p, p], [Vec3::ZERO, Vec3::X, Vec3::X * 2.0]];
    let scene = Scene::from_triangles(&tris);
    let grid = Grid::build(&scene, &GridOptions::default()).unwrap();
    assert_eq!(grid.info.degenerate_triangles, 2);
    assert!(grid.prim_ids.iter().all(|&id| id == 0));
    check_invariants("degenerate", &scene, &grid);
}

#[test]
fn exact_insertion_lists_a_subset_of_bbox_cells() {
    let scene = random_soup(500, 99, false);
    let bbox = Grid::build(&scene, &GridOptions { density: 8.0, ..Default::default() }).unwrap();
    let exact =
        Grid::build(&scene, &GridOptions { density: 8.0, insertion: Insertion::Exact, ..Default::default() }).unwrap();
    assert_eq!(bbox.dims, exact.dims);
    for c in 0..bbox.cell_count() as usize {
        assert!(exact.cell(c).iter().all(|id| bbox.cell(c).contains(id)), "cell {c}");
    }
    assert!(exact.prim_ids.len() < bbox.prim_ids.len(), "exact insertion should drop cells for random triangles");
    assert_eq!(exact.info.references_bbox, bbox.prim_ids.len() as u64);
    assert_eq!(exact.info.references_exact, Some(exact.prim_ids.len() as u64));
}

#[test]
fn build_is_deterministic() {
    let scene = random_soup(3000, 5, false);
    let a = Grid::build(&scene, &GridOptions::default()).unwrap();
    let b = Grid::build(&scene, &GridOptions::default()).unwrap();
    assert_eq!(a.cell_start, b.cell_start);
    assert_eq!(a.prim_ids, b.prim_ids);
}

#[test]
fn scenes_and_models_hold_the_bbox_invariants() {
    let mut paths = scene_files();
    if let Some(dir) = models_dir() {
        paths.extend(MODELS.iter().map(|(f, _)| dir.join(f)));
    }
    for path in paths {
        let scene = scene::load(&path, &LoadOptions::default()).unwrap();
        let grid = Grid::build(&scene, &GridOptions::default()).unwrap();
        check_invariants(&path.display().to_string(), &scene, &grid);
    }
}

#[test]
fn hashed_storage_lists_the_same_cells_as_dense() {
    use gridtrace::grid::Storage;
    let mut scenes =
        vec![("soup".to_owned(), random_soup(2000, 3, false)), ("flat".to_owned(), random_soup(500, 4, true))];
    for path in scene_files() {
        scenes.push((path.display().to_string(), scene::load(&path, &LoadOptions::default()).unwrap()));
    }
    for (name, scene) in scenes {
        for insertion in [Insertion::Bbox, Insertion::Exact] {
            let opts = GridOptions { insertion, ..Default::default() };
            let dense = Grid::build(&scene, &opts).unwrap();
            let hashed = Grid::build(&scene, &GridOptions { storage: Storage::Hashed, ..opts }).unwrap();
            assert_eq!(dense.dims, hashed.dims);
            assert!(hashed.cell_start.is_empty() && hashed.hashed.is_some());
            assert_eq!(hashed.info.storage, Storage::Hashed);
            for c in 0..dense.cell_count() as usize {
                assert_eq!(dense.cell(c), hashed.cell(c), "{name}: cell {c}");
            }
            assert_eq!(dense.info.empty_cells, hashed.info.empty_cells, "{name}");
            assert_eq!(dense.prim_ids.len(), hashed.prim_ids.len());
        }
    }
}

#[test]
fn auto_storage_hashes_sparse_grids_and_keeps_dense_ones() {
    use gridtrace::grid::Storage;
    // A cluster of triangles in one corner of a big box (set by two specks): almost every cell empty.
    let speck = |p: Vec3| [p, p + Vec3::X * 0.01, p + Vec3::Y * 0.01];
    let mut tris = vec![speck(Vec3::ZERO), speck(Vec3::splat(100.0))];
    let mut rng = Rng(11);
    for _ in 0..300 {
        let c = Vec3::splat(1.0) + rng.unit() * 0.5;
        tris.push([c, c + rng.unit() * 0.1, c + rng.unit() * 0.1]);
    }
    let sparse = Scene::from_triangles(&tris);
    let grid =
        Grid::build(&sparse, &GridOptions { storage: Storage::Auto, dims: Some([64, 64, 64]), ..Default::default() })
            .unwrap();
    assert_eq!(grid.info.storage, Storage::Hashed);
    assert!(grid.memory_bytes() * 2 <= grid.dense_bytes());
    let dense_scene = random_soup(4000, 8, false);
    let grid = Grid::build(&dense_scene, &GridOptions { storage: Storage::Auto, ..Default::default() }).unwrap();
    assert_eq!(grid.info.storage, Storage::Dense);
}

/// The two-level grid's flat layout: one record per top cell, the sub-grids' leaf cells back to
/// back in top-cell order, `cell_start` monotone, ids strictly ascending per leaf cell; and
/// bounding-box insertion at both levels, recounted independently: a triangle is in the
/// sub-grid of every top cell its box overlaps (closed), or in that top cell's own list, that
/// sub-grid's box holds the part of its box inside the top cell, and it is listed in exactly
/// the leaf cells its box overlaps.
fn check_two_level_invariants(name: &str, scene: &Scene, grid: &TwoLevelGrid) {
    let top = &grid.top;
    assert_eq!(grid.sub_grids.len() as u64, top.cell_count(), "{name}");
    // All leaf cells' ids, then the top cells' own lists, top cell after top cell.
    let (mut next, mut next_big) = (0u32, grid.info.references as u32);
    for (c, s) in grid.sub_grids.iter().enumerate() {
        assert_eq!(s.big_start, next_big, "{name}: top cell {c}: own lists not back to back");
        assert!(s.big_count as usize <= 8, "{name}: top cell {c} lists {} triangles itself", s.big_count);
        assert!(grid.big(s).windows(2).all(|w| w[0] < w[1]), "{name}: top cell {c}: own list not ascending");
        next_big += s.big_count;
        if !s.has_leaves() {
            assert_eq!(s.dims(), [0, 0, 0], "{name}: top cell {c}");
            continue;
        }
        assert_eq!(s.first_cell, next, "{name}: top cell {c}: sub-grids not back to back");
        next += s.cell_count() as u32;
        let l = s.lattice();
        for a in 0..3 {
            assert!(s.dims()[a] >= 1);
            assert_eq!(l.plane(a, s.dims()[a]), s.max[a], "{name}: top cell {c}: max is not the last plane");
        }
    }
    assert_eq!(next_big as usize, grid.prim_ids.len(), "{name}");
    assert_eq!(grid.cell_start[next as usize], grid.info.references as u32, "{name}: leaf ids end");
    assert_eq!(grid.cell_start.len(), next as usize + 1, "{name}");
    assert_eq!(grid.cell_start[0], 0);
    assert!(grid.cell_start.windows(2).all(|w| w[0] <= w[1]), "{name}: cell_start not monotone");
    for c in 0..next as usize {
        assert!(grid.leaf(c).windows(2).all(|w| w[0] < w[1]), "{name}: leaf cell {c} not strictly ascending");
    }
    assert_eq!(grid.info.leaf_cells, next as u64);
    assert_eq!(grid.info.references + grid.info.big_references, grid.prim_ids.len() as u64);
    // Cells of `l` whose box may overlap `b`: the float estimate, one cell wider on each side.
    let window = |l: &Lattice, b: &Aabb| -> [(u32, u32); 3] {
        std::array::from_fn(|a| {
            let f = |x: f32| ((x - l.bounds.min[a]) * l.inv_cell_size[a]).floor();
            let clamp = |v: f32| v.clamp(0.0, (l.dims[a] - 1) as f32) as u32;
            (clamp(f(b.min[a]) - 1.0), clamp(f(b.max[a]) + 1.0))
        })
    };
    let cells = |r: [(u32, u32); 3]| {
        (r[2].0..=r[2].1)
            .flat_map(move |z| (r[1].0..=r[1].1).flat_map(move |y| (r[0].0..=r[0].1).map(move |x| [x, y, z])))
    };
    let mut expected = 0usize;
    for id in 0..scene.triangle_count() as u32 {
        if scene.is_degenerate(id) {
            continue;
        }
        let tb = Aabb::of_triangle(&scene.triangle(id));
        for t in cells(window(top, &tb)) {
            let top_box = top.cell_box(t);
            if !overlaps_closed(&tb, &top_box) {
                continue;
            }
            let s = &grid.sub_grids[top.cell_index(t)];
            assert!(!s.is_empty(), "{name}: triangle {id} overlaps top cell {t:?}, which lists nothing");
            if grid.big(s).binary_search(&id).is_ok() {
                expected += 1;
                continue;
            }
            assert!(s.has_leaves(), "{name}: triangle {id} overlaps top cell {t:?}, which has no sub-grid");
            let l = s.lattice();
            let part = Aabb { min: tb.min.max(top_box.min), max: tb.max.min(top_box.max) };
            assert!(
                (0..3).all(|a| l.bounds.min[a] <= part.min[a] && part.max[a] <= l.bounds.max[a]),
                "{name}: sub-grid of top cell {t:?} does not hold triangle {id}'s part"
            );
            for c in cells(window(&l, &tb)) {
                let should = overlaps_closed(&tb, &l.cell_box(c));
                let listed = grid.leaf(s.first_cell as usize + l.cell_index(c)).binary_search(&id).is_ok();
                assert_eq!(should, listed, "{name}: triangle {id} in top cell {t:?} leaf {c:?}: expected {should}");
                expected += should as usize;
            }
        }
    }
    assert_eq!(expected, grid.prim_ids.len(), "{name}: extra references");
    assert_eq!(grid.info.references_bbox as usize, expected);
}

#[test]
fn two_level_layout_holds_its_invariants() {
    assert_eq!(std::mem::size_of::<SubGrid>(), 64, "four vec4s for upload");
    for (i, (top_density, leaf_density)) in
        [(0.05f32, 4.0f32), (0.5, 1.0), (2.0, 8.0), (0.125, 30.0)].into_iter().enumerate()
    {
        for flat in [false, true] {
            let scene = random_soup(600, 21 + i as u64, flat);
            let options = TwoLevelOptions { top_density, leaf_density, ..Default::default() };
            let grid = TwoLevelGrid::build(&scene, &options).unwrap();
            assert!(grid.info.top_cells > 1 && grid.info.top_cells > grid.info.empty_top_cells);
            check_two_level_invariants(
                &format!("soup top {top_density} leaf {leaf_density} flat {flat}"),
                &scene,
                &grid,
            );
        }
    }
    let mut paths = scene_files();
    if let Some(dir) = models_dir() {
        paths.extend(MODELS.iter().map(|(f, _)| dir.join(f)));
    }
    for path in paths {
        let scene = scene::load(&path, &LoadOptions::default()).unwrap();
        let grid = TwoLevelGrid::build(&scene, &TwoLevelOptions::default()).unwrap();
        check_two_level_invariants(&path.display().to_string(), &scene, &grid);
    }
}

#[test]
fn two_level_build_is_deterministic() {
    let scene = random_soup(3000, 6, false);
    let a = TwoLevelGrid::build(&scene, &TwoLevelOptions::default()).unwrap();
    let b = TwoLevelGrid::build(&scene, &TwoLevelOptions::default()).unwrap();
    assert_eq!(a.sub_grids, b.sub_grids);
    assert_eq!(a.cell_start, b.cell_start);
    assert_eq!(a.prim_ids, b.prim_ids);
}

#[test]
fn two_level_refuses_bad_densities_in_one_line() {
    let scene = random_soup(10, 1, false);
    for (top_density, leaf_density) in [(0.0, 4.0), (1.0, f32::NAN), (-1.0, 1.0)] {
        let e = TwoLevelGrid::build(&scene, &TwoLevelOptions { top_density, leaf_density, ..Default::default() })
            .unwrap_err()
            .to_string();
        assert!(e.contains("density") && !e.contains('\n'), "{e}");
    }
}
