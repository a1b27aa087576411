//! Two-level build, in passes over boxes rather than triangles:
//! 1. every triangle's bounding box, once, in parallel (degenerate triangles left out);
//! 2. the top grid: the triangles are split into a few runs of ascending ids, and each run, in
//!    parallel, counts its boxes per top cell and then scatters them (with their ids) into its
//!    own list ordered by top cell; a top cell's boxes are its runs' pieces in run order, so
//!    ids stay ascending and no cell is sorted;
//! 3. every non-empty top cell, in parallel, gathers its boxes (sequential memory, not the
//!    triangles): the few spanning most of it stay in its own list, the rest go into a sub-grid
//!    over their box clipped to the cell, by a counting sort over its leaf cells (each box's
//!    cell range computed once); the sub-grids are then copied, in parallel, into place.
//!
//! Insertion rules are the uniform grid's (closed intervals, exact triangle/box tests with
//! `--insertion exact`), and ids stay ascending per cell, so the arrays are the ones sorting
//! each cell would give: the build is deterministic.

use std::time::Instant;

use rayon::prelude::*;

use super::{SubGrid, TwoLevelGrid, TwoLevelInfo, TwoLevelOptions};
use crate::error::{Error, Result};
use crate::geometry::Aabb;
use crate::grid::build::{check_density, grid_dims, padded_bounds, MAX_REFERENCES};
use crate::grid::{resolution, triangle_overlaps_box, Grid, GridOptions, Insertion, Lattice, Storage};
use crate::scene::Scene;

use glam::Vec3;

/// A triangle's bounding box and id, as the top level hands it to the sub-grids.
#[derive(Clone, Copy)]
struct Boxed {
    min: Vec3,
    max: Vec3,
    id: u32,
}

impl Boxed {
    const ZERO: Boxed = Boxed { min: Vec3::ZERO, max: Vec3::ZERO, id: 0 };

    fn aabb(&self) -> Aabb {
        Aabb { min: self.min, max: self.max }
    }
}

/// One run of ascending triangle ids after the top level's scatter: its boxes ordered by top
/// cell, top cell `c`'s at `boxes[start[c] .. start[c + 1]]`.
struct Run {
    start: Vec<u32>,
    boxes: Vec<Boxed>,
}

/// One top cell before concatenation: its record (`first_cell` and `big_start` still 0), the
/// triangle count of each of its leaf cells, the leaves' ids cell after cell, and its own list.
struct Part {
    sub: SubGrid,
    counts: Vec<u32>,
    ids: Vec<u32>,
    big: Vec<u32>,
    references_bbox: u64,
}

impl Part {
    const EMPTY: Part =
        Part { sub: SubGrid::EMPTY, counts: Vec::new(), ids: Vec::new(), big: Vec::new(), references_bbox: 0 };
}

/// A thread's scratch space while it builds sub-grids: one top cell's boxes, their leaf cell
/// ranges (bounding-box insertion) or (leaf cell, id) pairs (exact insertion).
#[derive(Default)]
struct Scratch {
    boxes: Vec<Boxed>,
    ranges: Vec<[(u32, u32); 3]>,
    pairs: Vec<(u32, u32)>,
}

/// Most triangles a top cell lists itself; where more span most of it, they all go into the
/// sub-grid (testing them on every visit would cost more than the leaves they stretch).
const MAX_BIG: usize = 8;

/// Most entries of all the runs' per-cell offsets together (fewer runs where the top grid has
/// more cells; one run is the serial build).
const MAX_RUN_OFFSETS: u64 = 1 << 24;

impl TwoLevelGrid {
    /// Builds the two-level grid over the scene's non-degenerate triangles.
    pub fn build(scene: &Scene, options: &TwoLevelOptions) -> Result<TwoLevelGrid> {
        let start = Instant::now();
        check_density(options.top_density, "top-level density")?;
        check_density(options.leaf_density, "leaf-level density")?;
        // Every triangle's box (`None`: degenerate), the valid ids and the padded scene box.
        let boxes: Vec<Option<Aabb>> = (0..scene.triangle_count() as u32)
            .into_par_iter()
            .map(|i| (!scene.is_degenerate(i)).then(|| Aabb::of_triangle(&scene.triangle(i))))
            .collect();
        let valid: Vec<u32> =
            (0..boxes.len() as u32).into_par_iter().filter(|&i| boxes[i as usize].is_some()).collect();
        let union = |mut a: Aabb, b: Aabb| {
            a.grow(b.min);
            a.grow(b.max);
            a
        };
        let mut bounds = valid.par_iter().map(|&i| boxes[i as usize].unwrap()).reduce(|| Aabb::EMPTY, union);
        if bounds.is_empty() {
            bounds = Aabb { min: Vec3::ZERO, max: Vec3::ZERO };
        }
        let bounds = padded_bounds(bounds);

        let top_options = GridOptions {
            density: options.top_density,
            dims: options.top_dims,
            insertion: options.insertion,
            max_cells: options.max_cells,
            storage: Storage::Dense,
        };
        let top = Grid::without_cells(bounds, grid_dims(bounds, valid.len(), &top_options)?);
        top.check_dense_cells()?;
        top.check_memory(12 * top.cell_count(), "its cells")?;
        let lattice = top.lattice();
        let top_cells = lattice.cell_count() as usize;
        let runs = top_runs(scene, &boxes, &valid, &top, options.insertion)?;
        let top_references: u64 = runs.iter().map(|r| r.boxes.len() as u64).sum();

        let [nx, ny, _] = lattice.dims;
        let parts: Vec<Part> = (0..top_cells)
            .into_par_iter()
            .map_init(Scratch::default, |scratch, c| {
                scratch.boxes.clear();
                for r in &runs {
                    scratch.boxes.extend_from_slice(&r.boxes[r.start[c] as usize..r.start[c + 1] as usize]);
                }
                if scratch.boxes.is_empty() {
                    return Part::EMPTY;
                }
                let coords = [
                    (c % nx as usize) as u32,
                    ((c / nx as usize) % ny as usize) as u32,
                    (c / (nx * ny) as usize) as u32,
                ];
                sub_grid(scene, scratch, &lattice.cell_box(coords), options)
            })
            .collect();

        let leaf_cells: u64 = parts.iter().map(|p| p.counts.len() as u64).sum();
        let leaf_references: u64 = parts.iter().map(|p| p.ids.len() as u64).sum();
        let big_references: u64 = parts.iter().map(|p| p.big.len() as u64).sum();
        let references = leaf_references + big_references;
        if leaf_cells >= u32::MAX as u64 || references > MAX_REFERENCES {
            return Err(Error::InvalidSetting(format!(
                "two-level grid would hold {leaf_cells} leaf cells and {references} triangle references, more than \
                 fits: lower --leaf-density"
            )));
        }
        let empty_top_cells = parts.iter().filter(|p| p.sub.is_empty()).count() as u64;
        let empty_leaf_cells = parts.iter().flat_map(|p| &p.counts).filter(|&&n| n == 0).count() as u64;
        let references_bbox = parts.iter().map(|p| p.references_bbox).sum();

        // Offsets of each part's cells and ids (all leaves' ids first, then all top cells' own
        // lists), then a parallel copy into disjoint slices.
        let mut cell_start = vec![0u32; leaf_cells as usize + 1];
        let mut prim_ids = vec![0u32; references as usize];
        let mut sub_grids = Vec::with_capacity(parts.len());
        let mut chunks = Vec::with_capacity(parts.len());
        let (leaf_ids, big_ids) = prim_ids.split_at_mut(leaf_references as usize);
        let (mut cells_rest, mut ids_rest, mut big_rest) = (&mut cell_start[1..], leaf_ids, big_ids);
        let (mut first_cell, mut first_id, mut big_start) = (0u32, 0u32, leaf_references as u32);
        for part in &parts {
            let (cells, tail) = std::mem::take(&mut cells_rest).split_at_mut(part.counts.len());
            cells_rest = tail;
            let (ids, tail) = std::mem::take(&mut ids_rest).split_at_mut(part.ids.len());
            ids_rest = tail;
            let (big, tail) = std::mem::take(&mut big_rest).split_at_mut(part.big.len());
            big_rest = tail;
            sub_grids.push(SubGrid { first_cell, big_start, big_count: part.big.len() as u32, ..part.sub });
            if !part.counts.is_empty() || !part.big.is_empty() {
                chunks.push((part, first_id, cells, ids, big));
            }
            first_cell += part.counts.len() as u32;
            first_id += part.ids.len() as u32;
            big_start += part.big.len() as u32;
        }
        chunks.into_par_iter().with_min_len(64).for_each(|(part, first_id, cells, ids, big)| {
            let mut end = first_id;
            for (slot, &n) in cells.iter_mut().zip(&part.counts) {
                end += n;
                *slot = end;
            }
            ids.copy_from_slice(&part.ids);
            big.copy_from_slice(&part.big);
        });

        let info = TwoLevelInfo {
            triangles: scene.triangle_count(),
            degenerate_triangles: scene.triangle_count() - valid.len(),
            top_dims: lattice.dims,
            top_cells: lattice.cell_count(),
            empty_top_cells,
            top_references,
            leaf_cells,
            empty_leaf_cells,
            references: leaf_references,
            big_references,
            references_bbox,
            insertion: options.insertion,
            top_density: options.top_density,
            leaf_density: options.leaf_density,
            build_ms: 0.0,
        };
        let mut grid = TwoLevelGrid { top: lattice, sub_grids, cell_start, prim_ids, info };
        grid.info.build_ms = start.elapsed().as_secs_f64() * 1e3;
        Ok(grid)
    }
}

/// Calls `f` with the linear index of every cell of `lattice` that the triangle of `b` is
/// inserted into.
#[inline(always)]
fn for_each_cell(scene: &Scene, lattice: &Lattice, insertion: Insertion, b: &Boxed, mut f: impl FnMut(usize)) {
    let r = lattice.box_cells(&b.aabb());
    if insertion == Insertion::Bbox {
        return for_each_in(lattice, &r, f);
    }
    let tri = scene.triangle(b.id);
    for z in r[2].0..=r[2].1 {
        for y in r[1].0..=r[1].1 {
            for x in r[0].0..=r[0].1 {
                let c = [x, y, z];
                if triangle_overlaps_box(&tri, &lattice.cell_box(c)) {
                    f(lattice.cell_index(c));
                }
            }
        }
    }
}

/// One run of the top level between its two passes: its ids, their cell ranges (bounding-box
/// insertion), each top cell's count at `counts[c + 1]`, and their sum.
struct Counted<'a> {
    ids: &'a [u32],
    ranges: Vec<[(u32, u32); 3]>,
    counts: Vec<u32>,
    total: u64,
}

/// The top level: the valid ids split into runs, each run's boxes counted per top cell, then
/// (once the references are known to fit) scattered in id order, every run in parallel.
fn top_runs(
    scene: &Scene,
    boxes: &[Option<Aabb>],
    valid: &[u32],
    top: &Grid,
    insertion: Insertion,
) -> Result<Vec<Run>> {
    let lattice = top.lattice();
    let cells = lattice.cell_count() as usize;
    let runs = (rayon::current_num_threads() as u64 * 4).min(MAX_RUN_OFFSETS / (cells as u64 + 1)).max(1) as usize;
    let run_len = valid.len().div_ceil(runs).max(1);
    let boxed = |id: u32| {
        let b = boxes[id as usize].expect("a valid triangle has a box");
        Boxed { min: b.min, max: b.max, id }
    };
    let counted: Vec<Counted> = valid
        .par_chunks(run_len)
        .map(|ids| {
            let mut counts = vec![0u32; cells + 1];
            let mut total = 0u64;
            let mut ranges = Vec::new();
            if insertion == Insertion::Bbox {
                // Each box's cell range, computed once for both passes.
                ranges = ids.iter().map(|&id| lattice.box_cells(&boxed(id).aabb())).collect();
                for r in &ranges {
                    total += r.iter().map(|&(lo, hi)| (hi - lo + 1) as u64).product::<u64>();
                    for_each_in(&lattice, r, |c| counts[c + 1] += 1);
                }
            } else {
                for &id in ids {
                    for_each_cell(scene, &lattice, insertion, &boxed(id), |c| {
                        counts[c + 1] += 1;
                        total += 1;
                    });
                }
            }
            Counted { ids, ranges, counts, total }
        })
        .collect();
    let total: u64 = counted.iter().map(|c| c.total).sum();
    if total > MAX_REFERENCES {
        return Err(top.too_many_references());
    }
    top.check_memory(total * (std::mem::size_of::<Boxed>() as u64 + 4), "its triangle references")?;
    Ok(counted
        .into_par_iter()
        .map(|Counted { ids, ranges, counts: mut start, .. }| {
            prefix_sums(&mut start);
            let mut cursor = start.clone();
            let mut out = vec![Boxed::ZERO; start[cells] as usize];
            let mut put = |b: Boxed, c: usize| {
                out[cursor[c] as usize] = b;
                cursor[c] += 1;
            };
            if insertion == Insertion::Bbox {
                for (&id, r) in ids.iter().zip(&ranges) {
                    let b = boxed(id);
                    for_each_in(&lattice, r, |c| put(b, c));
                }
            } else {
                for &id in ids {
                    let b = boxed(id);
                    for_each_cell(scene, &lattice, insertion, &b, |c| put(b, c));
                }
            }
            Run { start, boxes: out }
        })
        .collect())
}

/// Turns counts at `v[1..]` (`v[0]` is 0) into running sums: `v[c]` is where cell `c` starts.
fn prefix_sums(v: &mut [u32]) {
    for c in 1..v.len() {
        v[c] += v[c - 1];
    }
}

/// Calls `f` with the linear index of every cell of the per-axis ranges `r` of `lattice`.
#[inline(always)]
fn for_each_in(lattice: &Lattice, r: &[(u32, u32); 3], mut f: impl FnMut(usize)) {
    // Half-open ranges: the inclusive kind costs a check per step.
    for z in r[2].0..r[2].1 + 1 {
        for y in r[1].0..r[1].1 + 1 {
            let row = lattice.cell_index([0, y, z]);
            for x in r[0].0 as usize..r[0].1 as usize + 1 {
                f(row + x);
            }
        }
    }
}

/// The sub-grid of one non-empty top cell whose boxes (ids ascending) are `scratch.boxes` and
/// whose box is `cell`; the few triangles spanning most of the cell stay in its own list.
fn sub_grid(scene: &Scene, scratch: &mut Scratch, cell: &Aabb, options: &TwoLevelOptions) -> Part {
    let mut big: Vec<u32> = Vec::new();
    for b in &scratch.boxes {
        if spans_cell(&b.aabb(), cell) {
            if big.len() == MAX_BIG {
                big.clear();
                break;
            }
            big.push(b.id);
        }
    }
    if !big.is_empty() {
        scratch.boxes.retain(|b| !spans_cell(&b.aabb(), cell));
    }
    let mut part = if scratch.boxes.is_empty() { Part::EMPTY } else { leaves(scene, scratch, cell, options) };
    part.references_bbox += big.len() as u64;
    part.big = big;
    part
}

/// The sub-grid over the boxes `scratch.boxes` (ids ascending) of the top cell whose box is
/// `cell`: a counting sort by leaf cell, so ids stay ascending in each.
fn leaves(scene: &Scene, scratch: &mut Scratch, cell: &Aabb, options: &TwoLevelOptions) -> Part {
    let mut occupied = Aabb::EMPTY;
    for b in &scratch.boxes {
        occupied.grow(b.min.max(cell.min));
        occupied.grow(b.max.min(cell.max));
    }
    let lattice = sub_lattice(padded_bounds(occupied), scratch.boxes.len(), options);
    let mut counts = vec![0u32; lattice.cell_count() as usize];
    let mut references_bbox = 0u64;
    let ids = if options.insertion == Insertion::Bbox {
        scratch.ranges.clear();
        for b in &scratch.boxes {
            let r = lattice.box_cells(&b.aabb());
            references_bbox += r.iter().map(|&(lo, hi)| (hi - lo + 1) as u64).product::<u64>();
            for_each_in(&lattice, &r, |c| counts[c] += 1);
            scratch.ranges.push(r);
        }
        let mut cursor = starts(&counts);
        let mut ids = vec![0u32; references_bbox as usize];
        for (b, r) in scratch.boxes.iter().zip(&scratch.ranges) {
            for_each_in(&lattice, r, |c| {
                ids[cursor[c] as usize] = b.id;
                cursor[c] += 1;
            });
        }
        ids
    } else {
        scratch.pairs.clear();
        for b in &scratch.boxes {
            let r = lattice.box_cells(&b.aabb());
            references_bbox += r.iter().map(|&(lo, hi)| (hi - lo + 1) as u64).product::<u64>();
            for_each_cell(scene, &lattice, options.insertion, b, |c| {
                counts[c] += 1;
                scratch.pairs.push((c as u32, b.id));
            });
        }
        let mut cursor = starts(&counts);
        let mut ids = vec![0u32; scratch.pairs.len()];
        for &(c, id) in &scratch.pairs {
            ids[cursor[c as usize] as usize] = id;
            cursor[c as usize] += 1;
        }
        ids
    };
    let sub = SubGrid {
        min: lattice.bounds.min.to_array(),
        cell_size: lattice.cell_size.to_array(),
        nx: lattice.dims[0],
        max: lattice.bounds.max.to_array(),
        ny: lattice.dims[1],
        nz: lattice.dims[2],
        ..SubGrid::EMPTY
    };
    Part { sub, counts, ids, big: Vec::new(), references_bbox }
}

/// Where each cell's ids start, from the cells' counts.
fn starts(counts: &[u32]) -> Vec<u32> {
    let mut total = 0;
    counts
        .iter()
        .map(|&n| {
            total += n;
            total - n
        })
        .collect()
}

/// How much finer than the top level's own share of triangles a crowded top cell's leaves get:
/// its leaf density is `leaf_density * crowding^(1/5)`, where crowding is its triangle count
/// over the top grid's mean (`1 / top_density`). A top cell holding a whole dense mesh (the
/// teapot in a stadium: 508 times the mean) holds a surface the top grid could not resolve, and
/// a uniform sub-grid over its box wastes most of its cells on empty space; the extra cells buy
/// back the resolution on the surface. The fifth root balances cells against tests on the teapot
/// in a stadium (docs/design.md, "Two-level grid"): at 1/3 cells per ray grow past 2x the teapot
/// alone, at 0 tests do.
const CROWDING_EXPONENT: f64 = 0.2;

/// A sub-grid's leaf density for a top cell of `triangles` triangles.
fn leaf_density(triangles: usize, options: &TwoLevelOptions) -> f32 {
    let crowding = (triangles as f64 * options.top_density as f64).max(1.0);
    (options.leaf_density as f64 * crowding.powf(CROWDING_EXPONENT)) as f32
}

/// The lattice of a sub-grid over `bounds`: cells from the density, and the cell size rounded up
/// where needed so the last plane (`min + n * cell_size`, the box's max) is not below `bounds.max`.
fn sub_lattice(bounds: Aabb, triangles: usize, options: &TwoLevelOptions) -> Lattice {
    let dims = resolution(bounds.extent(), triangles, leaf_density(triangles, options), options.max_cells);
    let mut lattice = Lattice::new(bounds, dims);
    for (a, &n) in dims.iter().enumerate() {
        while lattice.plane(a, n) < bounds.max[a] {
            lattice.cell_size[a] = f32::from_bits(lattice.cell_size[a].to_bits() + 1);
        }
        lattice.bounds.max[a] = lattice.plane(a, n);
    }
    lattice.inv_cell_size = lattice.cell_size.recip();
    lattice
}

/// True when a triangle's box `t` covers at least half of `cell` on two axes or more.
fn spans_cell(t: &Aabb, cell: &Aabb) -> bool {
    let covered = t.max.min(cell.max) - t.min.max(cell.min);
    (0..3).filter(|&a| covered[a] >= 0.5 * cell.extent()[a]).count() >= 2
}
