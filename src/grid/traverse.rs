//! Amanatides-Woo 3D-DDA over the grid, with the two entry points every tracer has:
//! `closest_hit` and `any_hit` (pbrt's Intersect and IntersectP). The WGSL twin follows the same
//! steps in the same order.

use std::ops::ControlFlow;

use glam::Vec3;

use super::Grid;
pub use crate::geometry::CROSSING_SLACK;
use crate::geometry::{intersect_triangle_in, Ray};

/// A confirmed closest hit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hit {
    /// Distance along the unit direction.
    pub t: f32,
    /// Global primitive id of the triangle.
    pub prim: u32,
    /// Barycentric weight of corner 1.
    pub u: f32,
    /// Barycentric weight of corner 2.
    pub v: f32,
}

/// Work counters for the cost model: how many cells and triangle tests rays needed.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct TraversalCounters {
    /// Rays traced.
    pub rays: u64,
    /// Cells visited, at every level (a two-level grid's top cells included).
    pub cells: u64,
    /// Of `cells`, those of a two-level grid's top level (0 for the uniform grid).
    pub top_cells: u64,
    /// Ray/triangle tests.
    pub tests: u64,
    /// Rays with non-finite origin or direction, ended at once as misses.
    pub non_finite: u64,
    /// Triangle tests skipped because the ray's mailbox had already tested that triangle.
    pub mailbox_skips: u64,
    /// Shadow rays the light buffer answered from an empty cell: lit with no test at all.
    pub light_buffer_empty: u64,
    /// Shadow rays the light buffer's on-demand cache answered (its last occluder blocked them).
    pub light_buffer_cache_hits: u64,
}

impl TraversalCounters {
    /// Adds another set of counters.
    pub fn add(&mut self, o: &TraversalCounters) {
        self.rays += o.rays;
        self.cells += o.cells;
        self.top_cells += o.top_cells;
        self.tests += o.tests;
        self.non_finite += o.non_finite;
        self.mailbox_skips += o.mailbox_skips;
        self.light_buffer_empty += o.light_buffer_empty;
        self.light_buffer_cache_hits += o.light_buffer_cache_hits;
    }
}

/// Decides whether a triangle met in a cell still needs its ray/triangle test.
pub trait TestFilter {
    /// True when triangle `id` has not been tested by this ray yet (and records it).
    fn first_test(&mut self, id: u32) -> bool;
}

/// Tests every triangle in every cell it is met in.
pub struct NoMailbox;

impl TestFilter for NoMailbox {
    #[inline(always)]
    fn first_test(&mut self, _id: u32) -> bool {
        true
    }
}

/// Slots of the per-ray mailbox (a power of two): chosen by measuring tests saved on the
/// shared models (docs/design.md, "Mailbox").
pub const MAILBOX_SLOTS: usize = 16;

/// The lecture's optimised mailbox: a small per-ray hash table of triangle ids already tested,
/// kept on the stack (in private memory on the GPU), so a triangle spanning several cells is
/// tested once. Direct-mapped: a colliding id evicts the older one, which can only cost a
/// repeated test, never a lost hit (a repeated test returns the same answer).
pub struct Mailbox {
    slots: [u32; MAILBOX_SLOTS],
    /// Tests skipped so far.
    pub skipped: u64,
}

impl Default for Mailbox {
    fn default() -> Self {
        Mailbox { slots: [u32::MAX; MAILBOX_SLOTS], skipped: 0 }
    }
}

impl Mailbox {
    /// Slot of triangle `id`: a multiplicative (Fibonacci) hash, as ids of one region are close.
    #[inline(always)]
    pub fn slot(id: u32) -> usize {
        (id.wrapping_mul(0x9E37_79B9) >> (32 - MAILBOX_SLOTS.trailing_zeros())) as usize
    }
}

impl TestFilter for Mailbox {
    #[inline(always)]
    fn first_test(&mut self, id: u32) -> bool {
        let slot = &mut self.slots[Self::slot(id)];
        if *slot == id {
            self.skipped += 1;
            false
        } else {
            *slot = id;
            true
        }
    }
}

/// Relative margin below a cell's exit under which a hit is confirmed: the crossing slack plus
/// the ray/triangle distance's own rounding. 2^-17 is 64 ulps.
pub const CONFIRM_SLACK: f32 = 1.0 / 131_072.0;

/// `1 / (1 - CONFIRM_SLACK)` rounded up (1 + 2^-17 + 2^-23): a hit computed at or below `t`
/// lies at most `t * CONFIRM_REACH` along the exact ray, so a walk that looks for a better hit
/// goes that far. A product, not a quotient, so every device computes it alike (Vulkan allows
/// division 2.5 ulps of error).
pub const CONFIRM_REACH: f32 = 1.0 + 1.0 / 131_072.0 + 1.0 / 8_388_608.0;

impl Grid {
    /// Walks every cell the ray passes through between `t_min` and `t_max`, in order, calling
    /// `visit(cell_index, confirm_below)`: [`Lattice::walk_settled`](super::Lattice::walk_settled) over this
    /// grid's cells, counting the ray (a non-finite ray ends at once, visiting nothing).
    #[inline]
    pub fn walk<B>(
        &self,
        ray: &Ray,
        t_min: f32,
        t_max: f32,
        counters: &mut TraversalCounters,
        visit: impl FnMut(usize, f32) -> ControlFlow<B>,
    ) -> Option<B> {
        counters.rays += 1;
        if !ray.is_finite() {
            counters.non_finite += 1;
            return None;
        }
        self.lattice().walk_settled(ray, t_min, t_max, &mut counters.cells, visit)
    }

    /// The nearest hit in `(t_min, t_max]`. A hit found in a cell counts only once the walk has
    /// reached the cell containing it (`t <= cell exit`); until then it is kept as a candidate.
    /// Equal distances resolve to the lowest primitive id.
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

    /// [`Grid::closest_hit`] with a test filter (a [`Mailbox`]). Skipping a repeated test is
    /// exact even with the current-cell rule: the first test's hit, if any, is already the
    /// candidate or was beaten by a closer one.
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

    /// [`Grid::any_hit`] with a test filter (a [`Mailbox`]).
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

    /// The cells a ray visits, in order (for tests and debugging).
    pub fn visited_cells(&self, ray: &Ray, t_min: f32, t_max: f32) -> Vec<[u32; 3]> {
        let mut out = Vec::new();
        let nx = self.dims[0] as usize;
        let ny = self.dims[1] as usize;
        self.walk::<()>(ray, t_min, t_max, &mut TraversalCounters::default(), |i, _| {
            out.push([(i % nx) as u32, ((i / nx) % ny) as u32, (i / (nx * ny)) as u32]);
            ControlFlow::Continue(())
        });
        out
    }
}

/// The body of [`Grid::closest_hit_filtered`] for one axis permutation of the ray.
#[inline(always)]
fn closest_hit_in<const KX: usize, const KY: usize, const KZ: usize>(
    grid: &Grid,
    triangles: &[[Vec3; 3]],
    ray: &Ray,
    t_min: f32,
    t_max: f32,
    counters: &mut TraversalCounters,
    filter: &mut impl TestFilter,
) -> Option<Hit> {
    let mut best: Option<Hit> = None;
    let mut best_t = t_max;
    let mut tests = 0u64;
    let confirmed = grid.walk(ray, t_min, t_max, counters, |cell, confirm_below| {
        for &id in grid.cell(cell) {
            if !filter.first_test(id) {
                continue;
            }
            tests += 1;
            if let Some(h) = intersect_triangle_in::<KX, KY, KZ>(ray, &triangles[id as usize], t_min, best_t) {
                if h.t < best_t || best.is_none_or(|b| id < b.prim) {
                    best_t = h.t;
                    best = Some(Hit { t: h.t, prim: id, u: h.u, v: h.v });
                }
            }
        }
        match best {
            Some(b) if b.t <= confirm_below => ControlFlow::Break(b),
            _ => ControlFlow::Continue(()),
        }
    });
    counters.tests += tests;
    confirmed.or(best)
}

/// The body of [`Grid::any_hit_filtered`] for one axis permutation of the ray.
#[inline(always)]
fn any_hit_in<const KX: usize, const KY: usize, const KZ: usize>(
    grid: &Grid,
    triangles: &[[Vec3; 3]],
    ray: &Ray,
    t_min: f32,
    t_max: f32,
    counters: &mut TraversalCounters,
    filter: &mut impl TestFilter,
) -> bool {
    let mut tests = 0u64;
    let hit = grid.walk(ray, t_min, t_max, counters, |cell, _| {
        for &id in grid.cell(cell) {
            if !filter.first_test(id) {
                continue;
            }
            tests += 1;
            if intersect_triangle_in::<KX, KY, KZ>(ray, &triangles[id as usize], t_min, t_max).is_some() {
                return ControlFlow::Break(());
            }
        }
        ControlFlow::Continue(())
    });
    counters.tests += tests;
    hit.is_some()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn confirm_reach_is_the_reciprocal_of_the_confirm_slack_rounded_up() {
        let exact = 1.0 / (1.0 - CONFIRM_SLACK as f64);
        assert!(CONFIRM_REACH as f64 >= exact);
        assert!((f32::from_bits(CONFIRM_REACH.to_bits() - 1) as f64) < exact);
        assert_eq!(CONFIRM_REACH, 1.0 + 2f32.powi(-17) + 2f32.powi(-23));
    }
}
