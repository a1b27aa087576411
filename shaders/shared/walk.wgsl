// The conservative walk of Grid::walk (see its comment, and CROSSING_SLACK): where f32 cannot
// order two plane crossings, the cells of both orders are visited ("side" cells, right after
// the main cell); where the entry point may lie just past a plane, the cell behind is visited
// first. WGSL has no closures, so the walk is a state machine: `visit` is the cell to test now,
// `pending` the side cells still to visit (bit m set: main cell + sign * sum of step[a] over the
// axes a in mask m, popped lowest mask first as the CPU loops), `confirm_below` the distance
// at or below which a hit may end a closest-hit search. The same walk runs over any Lattice: the
// uniform grid's (grid_top_lattice), or the top grid and each sub-grid of the two-level grid.
struct GridWalk {
    cell: vec3<i32>,
    step: vec3<i32>,
    next: vec3<f32>,
    t_exit: f32,
    alive: bool,
    visit: vec3<i32>,
    pending: u32,
    behind: bool,
    confirm_below: f32,
    steps: u32,
    // The axis of the main cell's first crossing, chosen once in grid_walk_enter_main.
    axis: u32,
}

// geometry::CROSSING_SLACK (2^-19) and traverse::CONFIRM_SLACK (2^-17).
const CROSSING_SLACK: f32 = 1.9073486328125e-6;
const CONFIRM_SLACK: f32 = 7.62939453125e-6;
// Nothing is confirmed in a cell visited before the entry cell.
const NO_CONFIRM: f32 = -3.40282347e+38;

// Twin of grid::Lattice: a box cut into `dims` equal cells, and the walk's step cap
// (nx + ny + nz + 3: more cells than any straight line can cross).
struct Lattice {
    min: vec3<f32>,
    max: vec3<f32>,
    cell_size: vec3<f32>,
    inv_cell_size: vec3<f32>,
    dims: vec3<i32>,
    max_steps: u32,
}

// The uniform grid's lattice, or the two-level grid's top lattice.
fn grid_top_lattice() -> Lattice {
    return Lattice(
        grid.bounds_min.xyz,
        grid.bounds_max.xyz,
        grid.cell_size.xyz,
        grid.inv_cell_size.xyz,
        vec3<i32>(vec3<u32>(grid.nx, grid.ny, grid.nz)),
        grid.max_steps,
    );
}

// Lattice::plane: the one formula insertion and traversal share.
fn grid_plane(lat: Lattice, axis: u32, k: i32) -> f32 {
    return lat.min[axis] + f32(k) * lat.cell_size[axis];
}

// Entry cell and first crossing on one axis (one cell ahead when the entry already crossed the
// plane ahead, within the slack); true when the plane behind is crossed at or after the entry
// (within the slack), so the ray may have entered in the cell behind. Called per axis rather
// than in a loop, so that no loop iteration escapes the budget (pixel.wgsl).
fn grid_walk_start_axis(lat: Lattice, w: ptr<function, GridWalk>, ray: Ray, entry: vec3<f32>, t_enter: f32, a: u32) -> bool {
    let n = lat.dims[a];
    let f = floor((entry[a] - lat.min[a]) * lat.inv_cell_size[a]);
    // Clamped as a float first: out-of-range float-to-int conversion is not portable.
    var cell = i32(clamp(f, 0.0, f32(n - 1)));
    // Settled against the planes themselves, as Lattice::walk_settled does: where the cell size
    // is not a power of two the float estimate can be a cell off, and a ray that barely moves on
    // this axis would then walk the neighbouring column. Two steps each way, unrolled.
    if cell > 0 && entry[a] < grid_plane(lat, a, cell) {
        cell -= 1;
    }
    if cell > 0 && entry[a] < grid_plane(lat, a, cell) {
        cell -= 1;
    }
    if cell + 1 < n && entry[a] >= grid_plane(lat, a, cell + 1) {
        cell += 1;
    }
    if cell + 1 < n && entry[a] >= grid_plane(lat, a, cell + 1) {
        cell += 1;
    }
    (*w).cell[a] = cell;
    let inv = ray.inv_dir[a];
    var ahead = cell + 1;
    var back = cell;
    var step = 1;
    if inv < 0.0 {
        step = -1;
        ahead = cell;
        back = cell + 1;
    } else if inv == 0.0 {
        return false;
    }
    (*w).step[a] = step;
    (*w).next[a] = (grid_plane(lat, a, ahead) - ray.origin[a]) * inv;
    // The entry point is rounded, so its cell can be one off either way (as on the CPU).
    let ahead_cell = cell + step;
    if (*w).next[a] * (1.0 - CROSSING_SLACK) <= t_enter && ahead_cell >= 0 && ahead_cell < n {
        (*w).cell[a] = ahead_cell;
        back += step;
        (*w).next[a] = (grid_plane(lat, a, ahead + step) - ray.origin[a]) * inv;
    }
    return (grid_plane(lat, a, back) - ray.origin[a]) * inv >= t_enter * (1.0 - CROSSING_SLACK);
}

// The cell `base + sign * step` over the axes of `mask` (bits 0..2).
fn grid_offset_cell(w: GridWalk, mask: u32, sign: i32) -> vec3<i32> {
    let m = vec3<i32>(vec3<u32>(mask & 1u, (mask >> 1u) & 1u, (mask >> 2u) & 1u));
    return w.cell + sign * m * w.step;
}

fn grid_in_range(lat: Lattice, c: vec3<i32>) -> bool {
    return all(c >= vec3<i32>(0)) && all(c < lat.dims);
}

// Bit m when mask m (1..7) is a subset of `axes` and its cell is in range, else 0.
fn grid_pending_mask(lat: Lattice, w: GridWalk, axes: u32, sign: i32, m: u32) -> u32 {
    if (m & ~axes) == 0u && grid_in_range(lat, grid_offset_cell(w, m, sign)) {
        return 1u << m;
    }
    return 0u;
}

// The masks (bit m for mask m, 1..7) of the non-empty subsets of `axes` whose cell is in range.
// Unrolled: every loop iteration counts towards the per-invocation budget (pixel.wgsl).
fn grid_pending_masks(lat: Lattice, w: GridWalk, axes: u32, sign: i32) -> u32 {
    let low = grid_pending_mask(lat, w, axes, sign, 1u) | grid_pending_mask(lat, w, axes, sign, 2u) | grid_pending_mask(lat, w, axes, sign, 3u);
    let high = grid_pending_mask(lat, w, axes, sign, 4u) | grid_pending_mask(lat, w, axes, sign, 5u) | grid_pending_mask(lat, w, axes, sign, 6u);
    return low | high | grid_pending_mask(lat, w, axes, sign, 7u);
}

// The axis whose plane the ray crosses first; ties go to x, then y (as on the CPU).
fn grid_walk_axis(w: GridWalk) -> u32 {
    if w.next.x <= w.next.y && w.next.x <= w.next.z {
        return 0u;
    } else if w.next.y <= w.next.z {
        return 1u;
    }
    return 2u;
}

// Makes the main cell the one to visit, with its confirmation distance and its side cells.
fn grid_walk_enter_main(lat: Lattice, w: ptr<function, GridWalk>) {
    let axis = grid_walk_axis(*w);
    (*w).axis = axis;
    let first = (*w).next[axis];
    (*w).visit = (*w).cell;
    (*w).behind = false;
    (*w).confirm_below = min(first, (*w).t_exit) * (1.0 - CONFIRM_SLACK);
    // Unrolled, like grid_pending_masks.
    let late = (*w).next * (1.0 - CROSSING_SLACK);
    var ties = 0u;
    if axis != 0u && (*w).step.x != 0 && late.x <= first {
        ties |= 1u;
    }
    if axis != 1u && (*w).step.y != 0 && late.y <= first {
        ties |= 2u;
    }
    if axis != 2u && (*w).step.z != 0 && late.z <= first {
        ties |= 4u;
    }
    (*w).pending = 0u;
    if ties != 0u {
        (*w).pending = grid_pending_masks(lat, *w, ties, 1);
    }
}

// Grid::walk up to the loop, for the uniform grid or the two-level grid's top level: counts
// the ray, refuses a non-finite one, then walk_start over the top lattice.
fn grid_walk_start(ray: Ray, t_min: f32, t_max: f32, c: ptr<function, Counters>) -> GridWalk {
    (*c).rays += 1u;
    if !intersect_ray_is_finite(ray) {
        (*c).non_finite += 1u;
        return GridWalk(vec3<i32>(0), vec3<i32>(0), vec3<f32>(NEVER), 0.0, false, vec3<i32>(0), 0u, false, NO_CONFIRM, 0u, 0u);
    }
    return walk_start(grid_top_lattice(), ray, t_min, t_max);
}

// Lattice::walk_settled up to the loop, over `lat`, for a finite ray: slab test, entry cell by
// floor + clamp (settled against the planes), first crossings, and the cells behind the entry
// point to visit first.
fn walk_start(lat: Lattice, ray: Ray, t_min: f32, t_max: f32) -> GridWalk {
    var w = GridWalk(vec3<i32>(0), vec3<i32>(0), vec3<f32>(NEVER), 0.0, false, vec3<i32>(0), 0u, false, NO_CONFIRM, 0u, 0u);
    let span = intersect_ray_box(ray, lat.min, lat.max, t_min, t_max);
    // The miss test of intersect_ray_box: a grazing span (t0 just above t1) is walked.
    if span.x * (1.0 - CROSSING_SLACK) > span.y {
        return w;
    }
    w.t_exit = span.y;
    w.alive = true;
    let entry = ray.origin + ray.dir * span.x;
    var behind = 0u;
    if grid_walk_start_axis(lat, &w, ray, entry, span.x, 0u) {
        behind |= 1u;
    }
    if grid_walk_start_axis(lat, &w, ray, entry, span.x, 1u) {
        behind |= 2u;
    }
    if grid_walk_start_axis(lat, &w, ray, entry, span.x, 2u) {
        behind |= 4u;
    }
    if behind != 0u {
        w.pending = grid_pending_masks(lat, w, behind, -1);
    }
    if w.pending != 0u {
        w.behind = true;
        w.confirm_below = NO_CONFIRM;
        grid_walk_pop(&w);
    } else {
        grid_walk_enter_main(lat, &w);
    }
    return w;
}

// Visits the next pending cell: behind the entry, the largest mask first (a superset's mask is
// larger, so the furthest cell behind comes first); side cells the smallest first. Either way
// the cells come in the order the ray may pass them, as on the CPU.
fn grid_walk_pop(w: ptr<function, GridWalk>) {
    if (*w).behind {
        let m = firstLeadingBit((*w).pending);
        (*w).pending &= ~(1u << m);
        (*w).visit = grid_offset_cell(*w, m, -1);
    } else {
        let m = firstTrailingBit((*w).pending);
        (*w).pending &= (*w).pending - 1u;
        (*w).visit = grid_offset_cell(*w, m, 1);
    }
}

// Linear index of the cell the walk visits now, in `lat`.
fn walk_index(lat: Lattice, w: GridWalk) -> u32 {
    let d = vec3<u32>(lat.dims);
    return u32(w.visit.x) + d.x * (u32(w.visit.y) + d.y * u32(w.visit.z));
}

fn grid_walk_index(w: GridWalk) -> u32 {
    return walk_index(grid_top_lattice(), w);
}

// Moves to the next cell to visit: a pending side cell, else the entry cell after the cells
// behind it, else the next main cell along the first crossing. False when the walk is over
// (the ray left the lattice, t_exit was passed, or the step cap was reached). The next crossing
// is recomputed from the integer cell, never accumulated.
fn walk_advance(lat: Lattice, w: ptr<function, GridWalk>, ray: Ray) -> bool {
    if (*w).pending != 0u {
        grid_walk_pop(w);
        return true;
    }
    if (*w).behind {
        grid_walk_enter_main(lat, w);
        return true;
    }
    let axis = (*w).axis;
    if (*w).next[axis] * (1.0 - CROSSING_SLACK) >= (*w).t_exit {
        return false;
    }
    let cell = (*w).cell[axis] + (*w).step[axis];
    (*w).steps += 1u;
    if cell < 0 || cell >= lat.dims[axis] || (*w).steps >= lat.max_steps {
        return false;
    }
    (*w).cell[axis] = cell;
    var plane = cell;
    if (*w).step[axis] > 0 {
        plane = cell + 1;
    }
    (*w).next[axis] = (grid_plane(lat, axis, plane) - ray.origin[axis]) * ray.inv_dir[axis];
    grid_walk_enter_main(lat, w);
    return true;
}

// walk_advance over the uniform grid (or the top level).
fn grid_walk_advance(w: ptr<function, GridWalk>, ray: Ray) -> bool {
    return walk_advance(grid_top_lattice(), w, ray);
}

// Loop bound of a walk's visits: the main steps plus at most three side cells each, and seven
// cells behind the entry.
fn grid_max_visits() -> u32 {
    return 4u * grid.max_steps + 8u;
}
