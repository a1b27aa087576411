//! Grid construction: resolution from the density `lambda`, then count, prefix sum and scatter,
//! all in parallel, with ids sorted inside each cell so the layout is deterministic.

use std::sync::atomic::{AtomicU32, Ordering};
use std::time::Instant;

use glam::Vec3;
use rayon::prelude::*;

use super::hashed::{HashedCells, EMPTY_KEY};
use super::overlap::triangle_overlaps_box;
use super::{Grid, GridInfo, DEFAULT_DENSITY, DEFAULT_MAX_CELLS};
use crate::error::{Error, Result};
use crate::geometry::Aabb;
use crate::scene::Scene;

/// How triangles are assigned to cells.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Insertion {
    /// Every cell the triangle's bounding box overlaps (the lecture's method).
    #[default]
    Bbox,
    /// Only cells the triangle itself overlaps (separating-axis triangle/box test).
    Exact,
}

/// How the cells are stored.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Storage {
    /// `cell_start` with one entry per cell (plus one): the compact dense layout.
    #[default]
    Dense,
    /// A hash table of the non-empty cells only.
    Hashed,
    /// Hashed when that takes at most half the bytes of dense (that is, when more than about
    /// 83% of the cells are empty), dense otherwise.
    Auto,
}

/// Most cells a hashed grid may have: cell indices are `u32` keys and `u32::MAX` marks a free slot.
pub const MAX_HASHED_CELLS: u64 = u32::MAX as u64 - 1;

/// Settings for building a grid.
#[derive(Clone, Copy, Debug)]
pub struct GridOptions {
    /// `lambda`: target cells per triangle.
    pub density: f32,
    /// Explicit cells per axis, overriding `density`.
    pub dims: Option<[u32; 3]>,
    /// Insertion method.
    pub insertion: Insertion,
    /// Upper bound on the number of cells of a dense grid (and of any grid sized by density).
    pub max_cells: u64,
    /// Dense, hashed, or chosen by sparsity.
    pub storage: Storage,
}

impl Default for GridOptions {
    fn default() -> Self {
        GridOptions {
            density: DEFAULT_DENSITY,
            dims: None,
            insertion: Insertion::Bbox,
            max_cells: DEFAULT_MAX_CELLS,
            storage: Storage::Dense,
        }
    }
}

/// Most references (triangle-in-cell entries) a grid may hold: 2 GiB of `prim_ids`.
pub(crate) const MAX_REFERENCES: u64 = 1 << 29;

/// Cells per axis: `n_a = ceil(d_a * cbrt(lambda * N / V))`, clamped to at least 1 and to
/// `max_cells`. An axis whose extent would get less than one cell (a flat scene) is given one
/// cell and the density is recomputed over the remaining axes, so flat scenes still get about
/// `lambda * N` cells instead of a huge 2D grid.
pub fn resolution(extent: Vec3, triangles: usize, density: f32, max_cells: u64) -> [u32; 3] {
    let target = (density as f64 * triangles as f64).max(1.0);
    let d = [extent.x as f64, extent.y as f64, extent.z as f64];
    let mut active = [d[0] > 0.0, d[1] > 0.0, d[2] > 0.0];
    let mut k = 0.0;
    for _ in 0..3 {
        let dims_active = active.iter().filter(|&&a| a).count();
        if dims_active == 0 {
            break;
        }
        let volume: f64 = (0..3).filter(|&a| active[a]).map(|a| d[a]).product();
        k = (target / volume).powf(1.0 / dims_active as f64);
        let mut changed = false;
        for a in 0..3 {
            if active[a] && d[a] * k < 1.0 {
                active[a] = false;
                changed = true;
            }
        }
        if !changed {
            break;
        }
    }
    let dims_for = |k: f64| -> [u32; 3] {
        std::array::from_fn(|a| if active[a] { (d[a] * k).ceil().clamp(1.0, 1e6) as u32 } else { 1 })
    };
    let cells = |n: [u32; 3]| n.iter().map(|&x| x as u64).product::<u64>();
    let mut n = dims_for(k);
    while cells(n) > max_cells.max(1) {
        k *= 0.97 * (max_cells as f64 / cells(n) as f64).cbrt().min(1.0);
        n = dims_for(k);
    }
    n
}

/// Pads the scene box so no triangle lies on the outer planes by accident, and so a flat scene
/// still has a box of non-zero volume. The pad grows with the coordinates' magnitude because
/// f32 spacing does.
pub(crate) fn padded_bounds(b: Aabb) -> Aabb {
    let largest_extent = b.extent().max_element();
    let largest_coord = b.min.abs().max(b.max.abs()).max_element();
    let pad = (largest_extent * 1e-5 + largest_coord * 1e-6).max(f32::MIN_POSITIVE * 1e6);
    Aabb { min: b.min - Vec3::splat(pad), max: b.max + Vec3::splat(pad) }
}

/// A scene's triangles gathered by primitive id, the non-degenerate ones among them, and the
/// padded box around those: where every structure's build starts.
pub(crate) struct Prepared {
    pub triangles: Vec<[Vec3; 3]>,
    pub valid: Vec<u32>,
    pub bounds: Aabb,
}

impl Prepared {
    pub fn new(scene: &Scene) -> Prepared {
        let triangles: Vec<[Vec3; 3]> = (0..scene.triangle_count() as u32).map(|i| scene.triangle(i)).collect();
        let valid: Vec<u32> =
            (0..triangles.len() as u32).into_par_iter().filter(|&i| !scene.is_degenerate(i)).collect();
        let mut bounds = Aabb::EMPTY;
        for &i in &valid {
            for p in triangles[i as usize] {
                bounds.grow(p);
            }
        }
        if bounds.is_empty() {
            bounds = Aabb { min: Vec3::ZERO, max: Vec3::ZERO };
        }
        Prepared { triangles, valid, bounds: padded_bounds(bounds) }
    }
}

/// The cells per axis `options` ask for over `bounds` holding `triangles` valid triangles:
/// explicit dims (checked), else from the density.
pub(crate) fn grid_dims(bounds: Aabb, triangles: usize, options: &GridOptions) -> Result<[u32; 3]> {
    Ok(match options.dims {
        Some(d) => {
            let cells: u64 = d.iter().map(|&x| x as u64).product();
            let cap = if options.storage == Storage::Dense { options.max_cells } else { MAX_HASHED_CELLS };
            if d.contains(&0) || cells > cap {
                return Err(Error::InvalidSetting(format!(
                    "grid {}x{}x{} is invalid: each axis needs at least 1 cell and at most {cap} cells in all{}",
                    d[0],
                    d[1],
                    d[2],
                    if options.storage == Storage::Dense { " (--grid-storage hashed allows more)" } else { "" }
                )));
            }
            d
        }
        None => {
            check_density(options.density, "grid density")?;
            resolution(bounds.extent(), triangles, options.density, options.max_cells)
        }
    })
}

/// `density` as a valid lambda, or the one-line error naming `what`.
pub(crate) fn check_density(density: f32, what: &str) -> Result<()> {
    if density > 0.0 && density.is_finite() {
        Ok(())
    } else {
        Err(Error::InvalidSetting(format!("{what} {density} must be a positive number")))
    }
}

impl Grid {
    /// Builds the grid over the scene's non-degenerate triangles.
    pub fn build(scene: &Scene, options: &GridOptions) -> Result<Grid> {
        let start = Instant::now();
        let mut grid = Grid::build_prepared(&Prepared::new(scene), options)?;
        grid.info.build_ms = start.elapsed().as_secs_f64() * 1e3;
        Ok(grid)
    }

    /// [`Grid::build`] from gathered triangles (`build_ms` is left 0).
    pub(crate) fn build_prepared(prepared: &Prepared, options: &GridOptions) -> Result<Grid> {
        let (triangles, valid, bounds) = (&prepared.triangles, &prepared.valid, prepared.bounds);
        let dims = grid_dims(bounds, valid.len(), options)?;
        let mut grid = Grid::without_cells(bounds, dims);
        let hashed = match options.storage {
            Storage::Dense => false,
            Storage::Hashed => true,
            Storage::Auto => grid.cell_count() > options.max_cells,
        };
        if hashed {
            grid.fill_hashed(triangles, valid, options.insertion)?;
        } else {
            grid.fill(triangles, valid, options.insertion)?;
        }
        let empty_cells = match &grid.hashed {
            None => grid.cell_start.windows(2).filter(|w| w[0] == w[1]).count() as u64,
            Some(h) => grid.cell_count() - h.slots.iter().filter(|s| s.key != EMPTY_KEY).count() as u64,
        };
        let references_bbox = match options.insertion {
            Insertion::Bbox => grid.prim_ids.len() as u64,
            Insertion::Exact => valid.par_iter().map(|&i| grid.bbox_reference_count(&triangles[i as usize])).sum(),
        };
        grid.info = GridInfo {
            triangles: triangles.len(),
            degenerate_triangles: triangles.len() - valid.len(),
            empty_cells,
            references: grid.prim_ids.len() as u64,
            references_bbox,
            references_exact: (options.insertion == Insertion::Exact).then_some(grid.prim_ids.len() as u64),
            insertion: options.insertion,
            storage: if grid.hashed.is_some() { Storage::Hashed } else { Storage::Dense },
            density: options.dims.is_none().then_some(options.density),
            build_ms: 0.0,
        };
        if options.storage == Storage::Auto && grid.hashed.is_none() && 2 * grid.hashed_bytes() <= grid.dense_bytes() {
            grid.convert_to_hashed();
        }
        Ok(grid)
    }

    /// Replaces `cell_start` by a hash table of the non-empty cells; `prim_ids` is unchanged.
    fn convert_to_hashed(&mut self) {
        let cells: Vec<(u32, u32, u32)> = (0..self.cell_count() as usize)
            .filter(|&c| self.cell_start[c + 1] > self.cell_start[c])
            .map(|c| (c as u32, self.cell_start[c], self.cell_start[c + 1] - self.cell_start[c]))
            .collect();
        self.hashed = Some(HashedCells::new(cells.into_iter()));
        self.cell_start = Vec::new();
        self.info.storage = Storage::Hashed;
    }

    /// Fills a hashed grid: (cell, triangle) pairs sorted by cell, so no array of all cells is
    /// ever allocated and resolutions far beyond the dense cap fit in memory.
    fn fill_hashed(&mut self, triangles: &[[Vec3; 3]], valid: &[u32], insertion: Insertion) -> Result<()> {
        let upper: u64 = valid.par_iter().map(|&i| self.bbox_reference_count(&triangles[i as usize])).sum();
        if upper > MAX_REFERENCES {
            return Err(self.too_many_references());
        }
        let mut pairs: Vec<(u32, u32)> = valid
            .par_iter()
            .flat_map_iter(|&i| {
                let mut cells = Vec::new();
                self.for_each_cell(&triangles[i as usize], insertion, |c| cells.push((c as u32, i)));
                cells
            })
            .collect();
        pairs.par_sort_unstable();
        let mut cells = Vec::new();
        let mut start = 0usize;
        while start < pairs.len() {
            let key = pairs[start].0;
            let end = start + pairs[start..].partition_point(|p| p.0 == key);
            cells.push((key, start as u32, (end - start) as u32));
            start = end;
        }
        self.prim_ids = pairs.into_iter().map(|p| p.1).collect();
        self.hashed = Some(HashedCells::new(cells.into_iter()));
        Ok(())
    }

    /// Refuses more cells than a dense grid can index.
    pub(crate) fn check_dense_cells(&self) -> Result<()> {
        let cell_count = self.cell_count();
        if cell_count > MAX_DENSE_CELLS {
            return Err(Error::InvalidSetting(format!(
                "grid {}x{}x{} has {cell_count} cells, more than the {MAX_DENSE_CELLS} a dense grid can index",
                self.dims[0], self.dims[1], self.dims[2]
            )));
        }
        Ok(())
    }

    /// Refuses a build that would need more memory than the machine has available now, so a
    /// huge `--grid` or `--max-cells` ends in an error instead of the allocator aborting (or the
    /// kernel's OOM killer). Where the available memory is unknown, allocation failures are
    /// still caught ([`try_filled`]).
    pub(crate) fn check_memory(&self, bytes: u64, what: &str) -> Result<()> {
        match crate::memory::available_bytes() {
            Some(available) if bytes > available => Err(Error::InvalidSetting(format!(
                "grid {}x{}x{} needs {:.1} GiB for {what}, more than the {:.1} GiB of memory available: lower --grid, \
                 --grid-density or --max-cells, or use --grid-storage hashed",
                self.dims[0],
                self.dims[1],
                self.dims[2],
                bytes as f64 / GIB,
                available as f64 / GIB
            ))),
            _ => Ok(()),
        }
    }

    fn out_of_memory(&self, e: std::collections::TryReserveError) -> Error {
        Error::InvalidSetting(format!(
            "grid {}x{}x{} does not fit in memory ({e}): lower --grid, --grid-density or --max-cells",
            self.dims[0], self.dims[1], self.dims[2]
        ))
    }

    pub(crate) fn too_many_references(&self) -> Error {
        Error::InvalidSetting(format!(
            "grid {}x{}x{} would hold more than {MAX_REFERENCES} triangle references: lower --grid-density or --grid",
            self.dims[0], self.dims[1], self.dims[2]
        ))
    }

    /// How many references `insertion` would make for these triangles in this grid's cells,
    /// without storing them (for reporting both insertion methods side by side).
    pub fn count_references(&self, scene: &Scene, insertion: Insertion) -> u64 {
        (0..scene.triangle_count() as u32)
            .into_par_iter()
            .filter(|&i| !scene.is_degenerate(i))
            .map(|i| {
                let mut n = 0u64;
                self.for_each_cell(&scene.triangle(i), insertion, |_| n += 1);
                n
            })
            .sum()
    }

    fn bbox_cells(&self, tri: &[Vec3; 3]) -> [(u32, u32); 3] {
        let b = Aabb::of_triangle(tri);
        std::array::from_fn(|a| self.cell_range(a, b.min[a], b.max[a]))
    }

    fn bbox_reference_count(&self, tri: &[Vec3; 3]) -> u64 {
        self.bbox_cells(tri).iter().map(|&(lo, hi)| (hi - lo + 1) as u64).product()
    }

    /// Calls `f` with the linear index of every cell `tri` is inserted into.
    fn for_each_cell(&self, tri: &[Vec3; 3], insertion: Insertion, mut f: impl FnMut(usize)) {
        let r = self.bbox_cells(tri);
        for z in r[2].0..=r[2].1 {
            for y in r[1].0..=r[1].1 {
                for x in r[0].0..=r[0].1 {
                    let c = [x, y, z];
                    if insertion == Insertion::Exact && !triangle_overlaps_box(tri, &self.cell_box(c)) {
                        continue;
                    }
                    f(self.cell_index(c));
                }
            }
        }
    }

    /// Count, prefix sum, scatter, then sort each cell's ids.
    fn fill(&mut self, triangles: &[[Vec3; 3]], valid: &[u32], insertion: Insertion) -> Result<()> {
        let cell_count = self.cell_count();
        self.check_dense_cells()?;
        // Counts, cursors and `cell_start`: 12 bytes a cell while building.
        self.check_memory(12 * cell_count, "its cells")?;
        let cells = cell_count as usize;
        let counts: Vec<AtomicU32> = try_filled(cells, || AtomicU32::new(0)).map_err(|e| self.out_of_memory(e))?;
        valid.par_iter().for_each(|&i| {
            self.for_each_cell(&triangles[i as usize], insertion, |c| {
                counts[c].fetch_add(1, Ordering::Relaxed);
            })
        });
        let mut cell_start = Vec::new();
        cell_start.try_reserve_exact(cells + 1).map_err(|e| self.out_of_memory(e))?;
        let mut total: u64 = 0;
        cell_start.push(0u32);
        for c in &counts {
            total += c.load(Ordering::Relaxed) as u64;
            if total > MAX_REFERENCES {
                return Err(self.too_many_references());
            }
            cell_start.push(total as u32);
        }
        // The scattered ids and their sorted copy: 8 bytes a reference.
        self.check_memory(8 * total, "its triangle references")?;
        let cursor: Vec<AtomicU32> = cell_start[..cells].iter().map(|&s| AtomicU32::new(s)).collect();
        let slots: Vec<AtomicU32> =
            try_filled(total as usize, || AtomicU32::new(0)).map_err(|e| self.out_of_memory(e))?;
        valid.par_iter().for_each(|&i| {
            self.for_each_cell(&triangles[i as usize], insertion, |c| {
                let at = cursor[c].fetch_add(1, Ordering::Relaxed);
                slots[at as usize].store(i, Ordering::Relaxed);
            })
        });
        let mut prim_ids: Vec<u32> = slots.into_iter().map(AtomicU32::into_inner).collect();
        sort_cells(&cell_start, &mut prim_ids);
        self.cell_start = cell_start;
        self.prim_ids = prim_ids;
        Ok(())
    }
}

const GIB: f64 = (1u64 << 30) as f64;

/// Most cells a dense grid may have: cell indices are `u32` on the GPU.
pub const MAX_DENSE_CELLS: u64 = u32::MAX as u64;

/// A vector of `len` values made by `make`, or the allocation error instead of an abort.
fn try_filled<T>(len: usize, make: impl Fn() -> T) -> std::result::Result<Vec<T>, std::collections::TryReserveError> {
    let mut v = Vec::new();
    v.try_reserve_exact(len)?;
    v.extend((0..len).map(|_| make()));
    Ok(v)
}

/// Sorts the ids inside every cell, in parallel over blocks of cells.
fn sort_cells(cell_start: &[u32], prim_ids: &mut [u32]) {
    const BLOCK: usize = 4096;
    let cells = cell_start.len() - 1;
    let mut chunks = Vec::new();
    let mut rest = prim_ids;
    let mut first = 0;
    while first < cells {
        let last = (first + BLOCK).min(cells);
        let len = (cell_start[last] - cell_start[first]) as usize;
        let (chunk, tail) = rest.split_at_mut(len);
        chunks.push((first, last, chunk));
        rest = tail;
        first = last;
    }
    chunks.into_par_iter().for_each(|(first, last, chunk)| {
        let base = cell_start[first];
        for c in first..last {
            chunk[(cell_start[c] - base) as usize..(cell_start[c + 1] - base) as usize].sort_unstable();
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resolution_follows_the_formula_for_a_cube() {
        // 1000 triangles, lambda 8, unit cube: cbrt(8000) = 20 cells per axis.
        assert_eq!(resolution(Vec3::ONE, 1000, 8.0, 1 << 24), [20, 20, 20]);
        // Elongated box: cells stay cubic.
        let n = resolution(Vec3::new(4.0, 1.0, 1.0), 1000, 4.0, 1 << 24);
        assert_eq!(n, [40, 10, 10]);
    }

    #[test]
    fn flat_scene_gets_about_lambda_n_cells() {
        let n = resolution(Vec3::new(1.0, 1.0, 1e-6), 10_000, 4.0, 1 << 24);
        assert_eq!(n[2], 1);
        let cells = n[0] as u64 * n[1] as u64;
        assert!((40_000..=41_000).contains(&cells), "{n:?}");
    }

    #[test]
    fn memory_cap_is_respected() {
        let n = resolution(Vec3::ONE, 10_000_000, 8.0, 1 << 20);
        assert!(n.iter().map(|&x| x as u64).product::<u64>() <= 1 << 20);
        assert!(n[0] > 90, "{n:?}");
    }
}
