//! Amanatides-Woo 3D-DDA over the grid, with the two entry points every tracer has:
//! `closest_hit` and `any_hit` (pbrt's Intersect and IntersectP). The WGSL twin follows the same
//! steps in the same order.

use std::ops::ControlFlow;

use glam::Vec3;

use super::Grid;
pub use crate::geometry::CROSSING_SLACK;
use crate::geometry::{intersect_triangle_in, ray_box, Ray};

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
    /// Cells visited.
    pub cells: u64,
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
/// shared models (see README).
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

/// The confirmation threshold of a cell visited before the entry cell (a cell the ray may have
/// started in): nothing is confirmed there.
const NO_CONFIRM: f32 = f32::MIN;

/// Stands in for "no plane crossing on this axis" without relying on infinity.
const NEVER: f32 = f32::MAX;

impl Grid {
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
    /// confirmed in a later cell. The box's exit is widened up by [`CROSSING_SLACK`].
    #[inline]
    pub fn walk<B>(
        &self,
        ray: &Ray,
        t_min: f32,
        t_max: f32,
        counters: &mut TraversalCounters,
        mut visit: impl FnMut(usize, f32) -> ControlFlow<B>,
    ) -> Option<B> {
        counters.rays += 1;
        if !ray.is_finite() {
            counters.non_finite += 1;
            return None;
        }
        let (t_enter, t_exit) = ray_box(ray, &self.bounds, t_min, t_max)?;
        let entry = ray.at(t_enter);
        let dims = self.dims.map(|d| d as i64);
        let mut cell = [0i64; 3];
        let mut step = [0i64; 3];
        let mut next = [NEVER; 3];
        let mut behind = 0usize;
        for a in 0..3 {
            let f = ((entry[a] - self.bounds.min[a]) * self.inv_cell_size[a]).floor();
            cell[a] = if f.is_nan() { 0 } else { (f as i64).clamp(0, dims[a] - 1) };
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
                        counters.cells += 1;
                        if let ControlFlow::Break(b) = visit(i, NO_CONFIRM) {
                            return Some(b);
                        }
                    }
                }
            }
        }
        let cap = self.dims.iter().map(|&d| d as u64).sum::<u64>() + 3;
        for _ in 0..cap {
            let axis = if next[0] <= next[1] && next[0] <= next[2] {
                0
            } else if next[1] <= next[2] {
                1
            } else {
                2
            };
            let confirm_below = next[axis].min(t_exit) * (1.0 - CONFIRM_SLACK);
            counters.cells += 1;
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
                            counters.cells += 1;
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
