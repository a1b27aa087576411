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

/// One sub-grid before concatenation: its record (`first_cell` still 0), the triangle count of
/// each of its leaf cells, and their ids cell after cell.
struct Part {
    sub: SubGrid,
    counts: Vec<u32>,
    ids: Vec<u32>,
    references_bbox: u64,
}

impl Part {
    const EMPTY: Part = Part { sub: SubGrid::EMPTY, counts: Vec::new(), ids: Vec::new(), references_bbox: 0 };
}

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
        let references: u64 = parts.iter().map(|p| p.ids.len() as u64).sum();
        if leaf_cells >= u32::MAX as u64 || references > MAX_REFERENCES {
            return Err(Error::InvalidSetting(format!(
                "two-level grid would hold {leaf_cells} leaf cells and {references} triangle references, more than \
                 fits: lower --leaf-density"
            )));
        }
        // Offsets of each part's cells and ids, then a parallel copy into disjoint slices.
        let mut cell_start = vec![0u32; leaf_cells as usize + 1];
        let mut prim_ids = vec![0u32; references as usize];
        let mut sub_grids = Vec::with_capacity(parts.len());
        let mut chunks = Vec::with_capacity(parts.len());
        let (mut cells_rest, mut ids_rest) = (&mut cell_start[1..], &mut prim_ids[..]);
        let (mut first_cell, mut first_id) = (0u32, 0u32);
        for part in &parts {
            let (cells, tail) = std::mem::take(&mut cells_rest).split_at_mut(part.counts.len());
            cells_rest = tail;
            let (ids, tail) = std::mem::take(&mut ids_rest).split_at_mut(part.ids.len());
            ids_rest = tail;
            sub_grids.push(SubGrid { first_cell, ..part.sub });
            chunks.push((part, first_id, cells, ids));
            first_cell += part.counts.len() as u32;
            first_id += part.ids.len() as u32;
        }
        chunks.into_par_iter().for_each(|(part, first_id, cells, ids)| {
            let mut end = first_id;
            for (slot, &n) in cells.iter_mut().zip(&part.counts) {
                end += n;
                *slot = end;
            }
            ids.copy_from_slice(&part.ids);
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
            references,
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
    for a in 0..3 {
        while lattice.plane(a, dims[a]) < bounds.max[a] {
            lattice.cell_size[a] = f32::from_bits(lattice.cell_size[a].to_bits() + 1);
        }
        lattice.bounds.max[a] = lattice.plane(a, dims[a]);
    }
    lattice.inv_cell_size = lattice.cell_size.recip();
    lattice
}

/// The sub-grid of one non-empty top cell listing `ids` (ascending), whose box is `cell`.
fn sub_grid(triangles: &[[Vec3; 3]], ids: &[u32], cell: &Aabb, options: &TwoLevelOptions) -> Part {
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
        first_cell: 0,
        cell_size: lattice.cell_size.to_array(),
        nx: lattice.dims[0],
        inv_cell_size: lattice.inv_cell_size.to_array(),
        ny: lattice.dims[1],
        max: lattice.bounds.max.to_array(),
        nz: lattice.dims[2],
    };
    Part { sub, counts, ids: sorted, references_bbox }
}
