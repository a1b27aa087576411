//! Two-level traversal: the uniform grid's conservative walk over the top cells, and inside
//! each non-empty top cell the same walk over its sub-grid ([`Lattice::walk_settled`](crate::grid::Lattice::walk_settled), whose
//! entry cell is settled against the planes at both levels), with the same two entry points
//! (`closest_hit`, `any_hit`).
//!
//! "Hit must lie in the current cell" holds at the leaf level, across top cells: the closest
//! candidate found so far is confirmed in a leaf cell only when its distance is at most both the
//! leaf cell's and the top cell's confirmation threshold (every cell of either level the ray
//! passes through before it has then been visited), and after a whole top cell when it is at
//! most the top cell's. Until then it is carried on, into later leaf cells and top cells. A
//! sub-grid is walked only up to the candidate's distance (widened by [`CONFIRM_REACH`], so a
//! tie is still met), so a sub-grid beyond the candidate, like one whose box the ray misses,
//! costs one slab test. A top cell's own triangles (those spanning most of it) are tested
//! before its sub-grid is walked.

use std::ops::ControlFlow;

use glam::Vec3;

use super::TwoLevelGrid;
use crate::geometry::{intersect_triangle_in, Ray};
use crate::grid::{Hit, NoMailbox, TestFilter, TraversalCounters, CONFIRM_REACH};

impl TwoLevelGrid {
    /// The nearest hit in `(t_min, t_max]`; equal distances resolve to the lowest primitive id,
    /// exactly as [`Grid::closest_hit`](crate::grid::Grid::closest_hit).
    pub fn closest_hit(
        &self,
        triangles: &[[Vec3; 3]],
        ray: &Ray,
        t_min: f32,
        t_max: f32,
        counters: &mut TraversalCounters,
    ) -> Option<Hit> {
        self.closest_hit_filtered(triangles, ray, t_min, t_max, counters, &mut NoMailbox)
    }

    /// [`TwoLevelGrid::closest_hit`] with a test filter (a [`Mailbox`](crate::grid::Mailbox)),
    /// one per ray across both levels.
    pub fn closest_hit_filtered(
        &self,
        triangles: &[[Vec3; 3]],
        ray: &Ray,
        t_min: f32,
        t_max: f32,
        counters: &mut TraversalCounters,
        filter: &mut impl TestFilter,
    ) -> Option<Hit> {
        crate::with_ray_axes!(ray.axes, closest_hit_in(self, triangles, ray, t_min, t_max, counters, filter))
    }

    /// True when any triangle is hit in `(t_min, t_max]`; stops at the first one found.
    pub fn any_hit(
        &self,
        triangles: &[[Vec3; 3]],
        ray: &Ray,
        t_min: f32,
        t_max: f32,
        counters: &mut TraversalCounters,
    ) -> bool {
        self.any_hit_filtered(triangles, ray, t_min, t_max, counters, &mut NoMailbox)
    }

    /// [`TwoLevelGrid::any_hit`] with a test filter.
    pub fn any_hit_filtered(
        &self,
        triangles: &[[Vec3; 3]],
        ray: &Ray,
        t_min: f32,
        t_max: f32,
        counters: &mut TraversalCounters,
        filter: &mut impl TestFilter,
    ) -> bool {
        crate::with_ray_axes!(ray.axes, any_hit_in(self, triangles, ray, t_min, t_max, counters, filter))
    }

    /// The cells a ray visits over its whole `[t_min, t_max]`, in order: each top cell with the
    /// leaf cells of its sub-grid (none for an empty top cell). For tests and debugging.
    pub fn visited_cells(&self, ray: &Ray, t_min: f32, t_max: f32) -> Vec<([u32; 3], Vec<[u32; 3]>)> {
        let mut out = Vec::new();
        if !ray.is_finite() {
            return out;
        }
        let coords = |i: usize, d: [u32; 3]| {
            let (nx, ny) = (d[0] as usize, d[1] as usize);
            [(i % nx) as u32, ((i / nx) % ny) as u32, (i / (nx * ny)) as u32]
        };
        self.top.walk_settled::<()>(ray, t_min, t_max, &mut 0, |top, _| {
            let sub = &self.sub_grids[top];
            let mut leaves = Vec::new();
            if sub.has_leaves() {
                sub.lattice().walk_settled::<()>(ray, t_min, t_max, &mut 0, |leaf, _| {
                    leaves.push(coords(leaf, sub.dims()));
                    ControlFlow::Continue(())
                });
            }
            out.push((coords(top, self.top.dims), leaves));
            ControlFlow::Continue(())
        });
        out
    }
}

/// The body of [`TwoLevelGrid::closest_hit_filtered`] for one axis permutation of the ray.
#[inline(always)]
fn closest_hit_in<const KX: usize, const KY: usize, const KZ: usize>(
    grid: &TwoLevelGrid,
    triangles: &[[Vec3; 3]],
    ray: &Ray,
    t_min: f32,
    t_max: f32,
    counters: &mut TraversalCounters,
    filter: &mut impl TestFilter,
) -> Option<Hit> {
    counters.rays += 1;
    if !ray.is_finite() {
        counters.non_finite += 1;
        return None;
    }
    let mut best: Option<Hit> = None;
    let mut best_t = t_max;
    let (mut tests, mut top_cells, mut leaf_cells) = (0u64, 0u64, 0u64);
    let confirmed = grid.top.walk_settled(ray, t_min, t_max, &mut top_cells, |top, top_confirm| {
        let sub = &grid.sub_grids[top];
        if sub.is_empty() {
            return ControlFlow::Continue(());
        }
        let mut test = |ids: &[u32], best: &mut Option<Hit>, best_t: &mut f32| {
            for &id in ids {
                if !filter.first_test(id) {
                    continue;
                }
                tests += 1;
                if let Some(h) = intersect_triangle_in::<KX, KY, KZ>(ray, &triangles[id as usize], t_min, *best_t) {
                    if h.t < *best_t || best.is_none_or(|b| id < b.prim) {
                        *best_t = h.t;
                        *best = Some(Hit { t: h.t, prim: id, u: h.u, v: h.v });
                    }
                }
            }
        };
        // The top cell's own triangles first: a leaf may then confirm against all of them.
        test(grid.big(sub), &mut best, &mut best_t);
        if sub.has_leaves() {
            // A hit computed at or below best_t lies at most this far along the exact ray.
            let reach = if best.is_some() { (best_t * CONFIRM_REACH).min(t_max) } else { t_max };
            let first = sub.first_cell as usize;
            let leaf = sub.lattice().walk_settled(ray, t_min, reach, &mut leaf_cells, |cell, leaf_confirm| {
                test(grid.leaf(first + cell), &mut best, &mut best_t);
                match best {
                    Some(b) if b.t <= leaf_confirm.min(top_confirm) => ControlFlow::Break(b),
                    _ => ControlFlow::Continue(()),
                }
            });
            if let Some(b) = leaf {
                return ControlFlow::Break(b);
            }
        }
        match best {
            Some(b) if b.t <= top_confirm => ControlFlow::Break(b),
            _ => ControlFlow::Continue(()),
        }
    });
    counters.cells += top_cells + leaf_cells;
    counters.top_cells += top_cells;
    counters.tests += tests;
    confirmed.or(best)
}

/// The body of [`TwoLevelGrid::any_hit_filtered`] for one axis permutation of the ray.
#[inline(always)]
fn any_hit_in<const KX: usize, const KY: usize, const KZ: usize>(
    grid: &TwoLevelGrid,
    triangles: &[[Vec3; 3]],
    ray: &Ray,
    t_min: f32,
    t_max: f32,
    counters: &mut TraversalCounters,
    filter: &mut impl TestFilter,
) -> bool {
    counters.rays += 1;
    if !ray.is_finite() {
        counters.non_finite += 1;
        return false;
    }
    let (mut tests, mut top_cells, mut leaf_cells) = (0u64, 0u64, 0u64);
    let hit = grid.top.walk_settled(ray, t_min, t_max, &mut top_cells, |top, _| {
        let sub = &grid.sub_grids[top];
        if sub.is_empty() {
            return ControlFlow::Continue(());
        }
        let mut occluded = |ids: &[u32]| {
            for &id in ids {
                if !filter.first_test(id) {
                    continue;
                }
                tests += 1;
                if intersect_triangle_in::<KX, KY, KZ>(ray, &triangles[id as usize], t_min, t_max).is_some() {
                    return true;
                }
            }
            false
        };
        if occluded(grid.big(sub)) {
            return ControlFlow::Break(());
        }
        if !sub.has_leaves() {
            return ControlFlow::Continue(());
        }
        let first = sub.first_cell as usize;
        let found = sub.lattice().walk_settled(ray, t_min, t_max, &mut leaf_cells, |cell, _| {
            if occluded(grid.leaf(first + cell)) {
                ControlFlow::Break(())
            } else {
                ControlFlow::Continue(())
            }
        });
        match found {
            Some(()) => ControlFlow::Break(()),
            None => ControlFlow::Continue(()),
        }
    });
    counters.cells += top_cells + leaf_cells;
    counters.top_cells += top_cells;
    counters.tests += tests;
    hit.is_some()
}
