//! The geometry of one uniform subdivision of a box (a lattice of cells) and the conservative
//! Amanatides-Woo 3D-DDA over it. The uniform grid is one lattice; the two-level grid walks its
//! top lattice and, inside each non-empty top cell, that cell's own lattice, with this one walk.

use std::ops::ControlFlow;

use glam::Vec3;

use crate::geometry::{ray_box, Aabb, Ray, CROSSING_SLACK};

use super::traverse::CONFIRM_SLACK;

/// A box cut into `dims` equal cells: everything insertion and traversal need to agree on where
/// the cells are. Cell `(x, y, z)` has linear index `x + nx * (y + ny * z)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Lattice {
    /// The box the cells subdivide.
    pub bounds: Aabb,
    /// Cells per axis (each at least 1).
    pub dims: [u32; 3],
    /// Edge lengths of one cell.
    pub cell_size: Vec3,
    /// Reciprocal of `cell_size`.
    pub inv_cell_size: Vec3,
}

/// The confirmation threshold of a cell visited before the entry cell (a cell the ray may have
/// started in): nothing is confirmed there.
const NO_CONFIRM: f32 = f32::MIN;

/// Stands in for "no plane crossing on this axis" without relying on infinity.
const NEVER: f32 = f32::MAX;

impl Lattice {
    /// The lattice of `dims` cells over `bounds`.
    pub fn new(bounds: Aabb, dims: [u32; 3]) -> Lattice {
        let cell_size = bounds.extent() / Vec3::new(dims[0] as f32, dims[1] as f32, dims[2] as f32);
        Lattice { bounds, dims, cell_size, inv_cell_size: cell_size.recip() }
    }

    /// Total number of cells.
    pub fn cell_count(&self) -> u64 {
        self.dims.iter().map(|&d| d as u64).product()
    }

    /// Linear index of cell `(x, y, z)`.
    #[inline(always)]
    pub fn cell_index(&self, c: [u32; 3]) -> usize {
        c[0] as usize + self.dims[0] as usize * (c[1] as usize + self.dims[1] as usize * c[2] as usize)
    }

    /// Coordinate of the `k`-th cell plane on `axis` (k = 0 is `bounds.min`). Insertion and
    /// traversal both use this one formula, so they agree on where every cell boundary lies.
    #[inline(always)]
    pub fn plane(&self, axis: usize, k: u32) -> f32 {
        self.bounds.min[axis] + k as f32 * self.cell_size[axis]
    }

    /// The box of cell `c` as insertion and traversal see it.
    pub fn cell_box(&self, c: [u32; 3]) -> Aabb {
        let lo = Vec3::new(self.plane(0, c[0]), self.plane(1, c[1]), self.plane(2, c[2]));
        let hi = Vec3::new(self.plane(0, c[0] + 1), self.plane(1, c[1] + 1), self.plane(2, c[2] + 1));
        Aabb { min: lo, max: hi }
    }

    /// Cells overlapped by the closed interval `[lo, hi]` on `axis`, clamped to the lattice:
    /// cell i spans `[plane(i), plane(i+1)]`, and touching a plane counts as overlapping both
    /// neighbours.
    #[inline]
    pub fn cell_range(&self, axis: usize, lo: f32, hi: f32) -> (u32, u32) {
        let n = self.dims[axis];
        let first = |x: f32| -> u32 {
            // Truncation is floor for f >= 0 (and far cheaper than a call to floorf where the
            // target lacks SSE4.1); below 0 and NaN clamp to cell 0 either way.
            let f = (x - self.bounds.min[axis]) * self.inv_cell_size[axis];
            if f >= 0.0 {
                (f as u32).min(n - 1)
            } else {
                0
            }
        };
        // The float estimate can be one cell off; settle it against the exact plane positions.
        let mut i0 = first(lo);
        while i0 > 0 && lo <= self.plane(axis, i0) {
            i0 -= 1;
        }
        while i0 + 1 < n && lo > self.plane(axis, i0 + 1) {
            i0 += 1;
        }
        let mut i1 = first(hi).max(i0);
        while i1 + 1 < n && hi >= self.plane(axis, i1 + 1) {
            i1 += 1;
        }
        while i1 > i0 && hi < self.plane(axis, i1) {
            i1 -= 1;
        }
        (i0, i1)
    }

    /// The cells of the closed box `b` (clamped to the lattice), per axis.
    #[inline]
    pub fn box_cells(&self, b: &Aabb) -> [(u32, u32); 3] {
        std::array::from_fn(|a| self.cell_range(a, b.min[a], b.max[a]))
    }

    /// Walks every cell the ray passes through between `t_min` and `t_max`, in order, calling
    /// `visit(cell_index, confirm_below)`. Stops when `visit` breaks, the ray leaves the grid, or
    /// after `nx + ny + nz + 3` steps (more than any straight line can take).
    ///
    /// The walk is conservative, in the spirit of Ize's robust BVH traversal (2013): where two
    /// plane crossings lie within [`CROSSING_SLACK`] of each other, so f32 cannot tell which comes
    /// first, the cells of both orders are visited (the "side" cells, right after the main cell),
    /// and where the entry point lies within that slack of a plane behind it, the cell behind is
    /// visited first. So no cell the exact ray passes through is ever skipped, however short its
    /// segment (`tests/dda_reference.rs` checks this against f64). `confirm_below` is the cell's
    /// exit widened down by [`CONFIRM_SLACK`]: a hit at or below it cannot be beaten by any cell
    /// not yet visited, so a closest-hit search may stop there; a hit between it and the exit is
    /// confirmed in a later cell. The box's exit is widened up by [`CROSSING_SLACK`]. `cells`
    /// counts the cells visited. The ray must be finite (`Grid::walk` checks; a two-level walk
    /// checks once for all its levels).
    ///
    /// The entry cell is settled against the cell planes themselves (as `cell_range` settles
    /// insertion), not only estimated by `floor`. Where the cell size is not a power of two, the
    /// estimate can be one cell off; for a ray that barely moves on that axis (a direction
    /// component of 1e-30, say) an unsettled walk would walk a whole column one cell over and skips the cells the ray is in (`tests/dda_reference.rs` finds such rays on the
    /// two-level grid's sub-grids, and on the uniform grid). Every structure walks this way, and
    /// so does the WGSL twin (`walk.wgsl`), with the same two unrolled steps.
    #[inline(always)]
    pub fn walk_settled<B>(
        &self,
        ray: &Ray,
        t_min: f32,
        t_max: f32,
        cells: &mut u64,
        visit: impl FnMut(usize, f32) -> ControlFlow<B>,
    ) -> Option<B> {
        self.walk_from::<B>(ray, t_min, t_max, cells, visit)
    }

    #[inline(always)]
    fn walk_from<B>(
        &self,
        ray: &Ray,
        t_min: f32,
        t_max: f32,
        cells: &mut u64,
        mut visit: impl FnMut(usize, f32) -> ControlFlow<B>,
    ) -> Option<B> {
        let (t_enter, t_exit) = ray_box(ray, &self.bounds, t_min, t_max)?;
        let entry = ray.at(t_enter);
        let dims = self.dims.map(|d| d as i64);
        let mut cell = [0i64; 3];
        let mut step = [0i64; 3];
        let mut next = [NEVER; 3];
        let mut behind = 0usize;
        for a in 0..3 {
            // As in `cell_range`: truncation, which is floor where it matters (f >= 0).
            let f = (entry[a] - self.bounds.min[a]) * self.inv_cell_size[a];
            cell[a] = if f >= 0.0 { (f as i64).min(dims[a] - 1) } else { 0 };
            {
                // Two steps each way, as the WGSL twin (walk.wgsl) unrolls them: the estimate
                // is at most one cell off below 2^20 cells on an axis.
                for _ in 0..2 {
                    if cell[a] > 0 && entry[a] < self.plane(a, cell[a] as u32) {
                        cell[a] -= 1;
                    }
                }
                for _ in 0..2 {
                    if cell[a] + 1 < dims[a] && entry[a] >= self.plane(a, (cell[a] + 1) as u32) {
                        cell[a] += 1;
                    }
                }
            }
            let inv = ray.inv_dir[a];
            let (ahead, back) = if inv > 0.0 {
                step[a] = 1;
                (cell[a] + 1, cell[a])
            } else if inv < 0.0 {
                step[a] = -1;
                (cell[a], cell[a] + 1)
            } else {
                continue;
            };
            next[a] = (self.plane(a, ahead as u32) - ray.origin[a]) * inv;
            // The entry point is rounded, so its cell can be one off either way. If the plane
            // ahead is crossed by the entry (within the slack), start one cell ahead; then if
            // the plane behind is crossed at or after the entry, the ray may have entered in the
            // cell behind, which is visited first.
            let mut back = back;
            let ahead_cell = cell[a] + step[a];
            if next[a] * (1.0 - CROSSING_SLACK) <= t_enter && ahead_cell >= 0 && ahead_cell < dims[a] {
                cell[a] = ahead_cell;
                back += step[a];
                next[a] = (self.plane(a, (ahead + step[a]) as u32) - ray.origin[a]) * inv;
            }
            let back_t = (self.plane(a, back as u32) - ray.origin[a]) * inv;
            if back_t >= t_enter * (1.0 - CROSSING_SLACK) {
                behind |= 1 << a;
            }
        }
        let index = |c: [i64; 3]| -> Option<usize> {
            (0..3)
                .all(|a| c[a] >= 0 && c[a] < dims[a])
                .then(|| self.cell_index([c[0] as u32, c[1] as u32, c[2] as u32]))
        };
        // The cell `c + sign * sum(step[a] for a in mask)`.
        let offset = |c: [i64; 3], mask: usize, sign: i64| -> [i64; 3] {
            std::array::from_fn(|a| c[a] + if mask & (1 << a) != 0 { sign * step[a] } else { 0 })
        };
        if behind != 0 {
            // Largest mask first: a superset's number is larger, so the cells come in the order
            // the ray may pass them (furthest behind first).
            for mask in (1..8).rev() {
                if mask & !behind == 0 {
                    if let Some(i) = index(offset(cell, mask, -1)) {
                        *cells += 1;
                        if let ControlFlow::Break(b) = visit(i, NO_CONFIRM) {
                            return Some(b);
                        }
                    }
                }
            }
        }
        let cap = self.walk_cap();
        for _ in 0..cap {
            let axis = if next[0] <= next[1] && next[0] <= next[2] {
                0
            } else if next[1] <= next[2] {
                1
            } else {
                2
            };
            let confirm_below = next[axis].min(t_exit) * (1.0 - CONFIRM_SLACK);
            *cells += 1;
            let main = self.cell_index([cell[0] as u32, cell[1] as u32, cell[2] as u32]);
            if let ControlFlow::Break(b) = visit(main, confirm_below) {
                return Some(b);
            }
            // Crossings within the slack of the first one: the ray may cross those planes first.
            let mut ties = 0usize;
            for b in 0..3 {
                if b != axis && step[b] != 0 && next[b] * (1.0 - CROSSING_SLACK) <= next[axis] {
                    ties |= 1 << b;
                }
            }
            if ties != 0 {
                for mask in 1..8 {
                    if mask & !ties == 0 {
                        if let Some(i) = index(offset(cell, mask, 1)) {
                            *cells += 1;
                            if let ControlFlow::Break(b) = visit(i, confirm_below) {
                                return Some(b);
                            }
                        }
                    }
                }
            }
            if next[axis] * (1.0 - CROSSING_SLACK) >= t_exit {
                return None;
            }
            cell[axis] += step[axis];
            if cell[axis] < 0 || cell[axis] >= dims[axis] {
                return None;
            }
            // Recomputed from the integer cell coordinate, not accumulated: no drift on long walks.
            let plane = if step[axis] > 0 { cell[axis] + 1 } else { cell[axis] };
            next[axis] = (self.plane(axis, plane as u32) - ray.origin[axis]) * ray.inv_dir[axis];
        }
        None
    }

    /// Most main-cell steps a walk takes: `nx + ny + nz + 3`, more than any straight line needs.
    #[inline(always)]
    pub fn walk_cap(&self) -> u64 {
        self.dims.iter().map(|&d| d as u64).sum::<u64>() + 3
    }
}
