//! Two-level build: the top grid is a uniform grid built as usual (count, prefix sum, scatter,
//! sorted ids per cell); then every non-empty top cell, in parallel, gets a sub-grid over the
//! triangles it lists, clipped to its box, with the same insertion rules; the sub-grids are
//! concatenated in top-cell order. Ids stay ascending per cell, so the build is deterministic.

use std::time::Instant;

use rayon::prelude::*;

use super::{SubGrid, TwoLevelGrid, TwoLevelInfo, TwoLevelOptions};
use crate::error::{Error, Result};
use crate::geometry::Aabb;
use crate::grid::build::{check_density, padded_bounds, Prepared, MAX_REFERENCES};
use crate::grid::{resolution, triangle_overlaps_box, Grid, GridOptions, Insertion, Lattice, Storage};
use crate::scene::Scene;

use glam::Vec3;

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

/// Most triangles a top cell lists itself; where more span most of it, they all go into the
/// sub-grid (testing them on every visit would cost more than the leaves they stretch).
const MAX_BIG: usize = 8;

impl TwoLevelGrid {
    /// Builds the two-level grid over the scene's non-degenerate triangles.
    pub fn build(scene: &Scene, options: &TwoLevelOptions) -> Result<TwoLevelGrid> {
        let start = Instant::now();
        check_density(options.top_density, "top-level density")?;
        check_density(options.leaf_density, "leaf-level density")?;
        let prepared = Prepared::new(scene);
        let top_options = GridOptions {
            density: options.top_density,
            dims: options.top_dims,
            insertion: options.insertion,
            max_cells: options.max_cells,
            storage: Storage::Dense,
        };
        let top = Grid::build_prepared(&prepared, &top_options)?;
        let lattice = top.lattice();
        let [nx, ny, _] = top.dims;
        let parts: Vec<Part> = (0..top.cell_count() as usize)
            .into_par_iter()
            .map(|c| {
                let ids = top.cell(c);
                if ids.is_empty() {
                    return Part::EMPTY;
                }
                let coords = [
                    (c % nx as usize) as u32,
                    ((c / nx as usize) % ny as usize) as u32,
                    (c / (nx * ny) as usize) as u32,
                ];
                sub_grid(&prepared.triangles, ids, &lattice.cell_box(coords), options)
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
            chunks.push((part, first_id, cells, ids, big));
            first_cell += part.counts.len() as u32;
            first_id += part.ids.len() as u32;
            big_start += part.big.len() as u32;
        }
        chunks.into_par_iter().for_each(|(part, first_id, cells, ids, big)| {
            let mut end = first_id;
            for (slot, &n) in cells.iter_mut().zip(&part.counts) {
                end += n;
                *slot = end;
            }
            ids.copy_from_slice(&part.ids);
            big.copy_from_slice(&part.big);
        });

        let empty_top_cells = parts.iter().filter(|p| p.sub.is_empty()).count() as u64;
        let empty_leaf_cells = parts.iter().flat_map(|p| &p.counts).filter(|&&n| n == 0).count() as u64;
        let references_bbox = parts.iter().map(|p| p.references_bbox).sum();
        let info = TwoLevelInfo {
            triangles: prepared.triangles.len(),
            degenerate_triangles: prepared.triangles.len() - prepared.valid.len(),
            top_dims: top.dims,
            top_cells: top.cell_count(),
            empty_top_cells,
            top_references: top.prim_ids.len() as u64,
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

/// The box of the triangles `ids` clipped to `cell`: the part of the top cell they occupy.
fn occupied_box(triangles: &[[Vec3; 3]], ids: &[u32], cell: &Aabb) -> Aabb {
    let mut b = Aabb::EMPTY;
    for &id in ids {
        let t = Aabb::of_triangle(&triangles[id as usize]);
        b.grow(t.min.max(cell.min));
        b.grow(t.max.min(cell.max));
    }
    b
}

/// The lattice of a sub-grid over `bounds`: cells from the density, and the cell size rounded up
/// where needed so the last plane (`min + n * cell_size`, the box's max) is not below `bounds.max`.
fn sub_lattice(bounds: Aabb, triangles: usize, options: &TwoLevelOptions) -> Lattice {
    let dims = resolution(bounds.extent(), triangles, options.leaf_density, options.max_cells);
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

/// True when `tri`'s box covers at least half of `cell` on two axes or more.
fn spans_cell(tri: &[Vec3; 3], cell: &Aabb) -> bool {
    let t = Aabb::of_triangle(tri);
    let covered = t.max.min(cell.max) - t.min.max(cell.min);
    (0..3).filter(|&a| covered[a] >= 0.5 * cell.extent()[a]).count() >= 2
}

/// The sub-grid of one non-empty top cell listing `ids` (ascending), whose box is `cell`; the
/// few triangles spanning most of the cell stay in the top cell's own list.
fn sub_grid(triangles: &[[Vec3; 3]], ids: &[u32], cell: &Aabb, options: &TwoLevelOptions) -> Part {
    let (big, small): (Vec<u32>, Vec<u32>) = ids.iter().partition(|&&id| spans_cell(&triangles[id as usize], cell));
    let (big, small) = if big.len() <= MAX_BIG && !big.is_empty() { (big, small) } else { (Vec::new(), ids.to_vec()) };
    let mut part = if small.is_empty() { Part::EMPTY } else { leaves(triangles, &small, cell, options) };
    part.references_bbox += big.len() as u64;
    part.big = big;
    part
}

/// The sub-grid over the triangles `ids` (ascending) of the top cell whose box is `cell`.
fn leaves(triangles: &[[Vec3; 3]], ids: &[u32], cell: &Aabb, options: &TwoLevelOptions) -> Part {
    let lattice = sub_lattice(padded_bounds(occupied_box(triangles, ids, cell)), ids.len(), options);
    // (leaf cell, id) pairs in id order, then a stable counting sort by cell: ids stay ascending.
    let mut pairs: Vec<(u32, u32)> = Vec::with_capacity(ids.len() * 2);
    let mut references_bbox = 0u64;
    for &id in ids {
        let tri = &triangles[id as usize];
        let r = lattice.box_cells(&Aabb::of_triangle(tri));
        references_bbox += r.iter().map(|&(lo, hi)| (hi - lo + 1) as u64).product::<u64>();
        for z in r[2].0..=r[2].1 {
            for y in r[1].0..=r[1].1 {
                for x in r[0].0..=r[0].1 {
                    let c = [x, y, z];
                    if options.insertion == Insertion::Exact && !triangle_overlaps_box(tri, &lattice.cell_box(c)) {
                        continue;
                    }
                    pairs.push((lattice.cell_index(c) as u32, id));
                }
            }
        }
    }
    let mut counts = vec![0u32; lattice.cell_count() as usize];
    for &(c, _) in &pairs {
        counts[c as usize] += 1;
    }
    let mut cursor: Vec<u32> = Vec::with_capacity(counts.len());
    let mut total = 0;
    for &n in &counts {
        cursor.push(total);
        total += n;
    }
    let mut sorted = vec![0u32; pairs.len()];
    for &(c, id) in &pairs {
        sorted[cursor[c as usize] as usize] = id;
        cursor[c as usize] += 1;
    }
    let sub = SubGrid {
        min: lattice.bounds.min.to_array(),
        cell_size: lattice.cell_size.to_array(),
        nx: lattice.dims[0],
        max: lattice.bounds.max.to_array(),
        ny: lattice.dims[1],
        nz: lattice.dims[2],
        ..SubGrid::EMPTY
    };
    Part { sub, counts, ids: sorted, big: Vec::new(), references_bbox }
}
