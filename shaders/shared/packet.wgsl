// The subgroup's rays walked together: coherent grid traversal (Wald et al. 2006), twin of
// src/packet/walk.rs. The invocations that call packet_closest or packet_any at the same time
// (on lavapipe the eight lanes of one SIMD group, a 4 x 2 pixel tile) form a packet of the rays
// of one axis frame (dominant axis K, one sign). The packet walks a lattice one slice of cells
// along K at a time: in each slice each ray's segment, widened by the crossing slack, gives its
// extent across the slice; the packet visits the cells of the rectangle the extents cover, each
// cell with the lanes whose extents reach it. So every lane meets a superset of the cells its
// own walk would, and gets the exact closest hit (lowest id on ties) or the exact any-hit answer.
//
// Every loop's trip count comes from subgroup operations (subgroupMin, subgroupMax,
// subgroupAny), so the lanes step together: a cell's range and its triangle ids are the same in
// every lane, read once, and the triangle test runs in all lanes at once. A search spends at most
// the budget its lanes have left this dispatch (every loop iteration counts); a lane the packet
// did not finish in it is handed back to its own resumable walk (grid.wgsl), from its start.
// Without the SUBGROUP feature packet_off.wgsl takes this file's place.

// Whether camera and point-light shadow rays are walked as packets (GpuOptions::packets).
override PACKETS: bool = false;

const PACKET_BIG: f32 = 3.40282347e38;
const PACKET_NONE: u32 = 0xffffffffu;

// Which walk a lattice is: a uniform grid's or a two-level top grid's (a confirmed hit ends the
// lane's search), or a sub-grid's (it only ends the lane's walk of the sub-grid).
const PACKET_TOP: u32 = 0u;
const PACKET_LEAF: u32 = 1u;

// One lane's search, and the packet's iterations (the same in every lane).
struct PacketSearch {
    best: GridHit,
    // How far along the ray a closer hit can still lie: t_max while there is no hit, else the
    // hit's distance times CONFIRM_REACH.
    reach: f32,
    t_max: f32,
    // Still searching: not confirmed (closest hit) or not blocked (any hit).
    live: bool,
    blocked: bool,
    any: bool,
    it: u32,
    budget: u32,
    // The budget ran out before the walk ended.
    aborted: bool,
}

// A slice walk over one lattice (walk_lattice in walk.rs). Uniform: the axes, the slices and
// the slice's rectangle; per lane: its segment [lo, hi] in the lattice's box, whether it is in
// the walk, its extents across the slice and the slice's far-plane distance.
struct PacketWalk {
    lat: Lattice,
    k: u32,
    u: u32,
    v: u32,
    forward: bool,
    level: u32,
    first: i32,
    count: i32,
    // The slice's rectangle of cells: columns u0..=u1, rows v0..=v1 (none when u1 < u0).
    u0: i32,
    u1: i32,
    v0: i32,
    v1: i32,
    slice: i32,
    mag_u: f32,
    mag_v: f32,
    lo: f32,
    hi: f32,
    lanes: bool,
    in_slice: bool,
    ext: vec4<f32>,
    far_t: f32,
}

// Lattice::cell_range: the cells [first, last] of `axis` that [lo, hi] meets, the float
// estimate settled against the planes, two steps each way, as selects (llvmpipe runs every
// branch of an `if` anyway, and a loop at least once).
fn packet_first_cell(lat: Lattice, axis: u32, x: f32) -> i32 {
    let f = (x - lat.min[axis]) * lat.inv_cell_size[axis];
    return select(0, i32(min(f, f32(lat.dims[axis] - 1))), f >= 0.0);
}

fn packet_cell_range(lat: Lattice, axis: u32, lo: f32, hi: f32) -> vec2<i32> {
    let n = lat.dims[axis];
    var i0 = packet_first_cell(lat, axis, lo);
    i0 = select(i0, i0 - 1, i0 > 0 && lo <= grid_plane(lat, axis, i0));
    i0 = select(i0, i0 - 1, i0 > 0 && lo <= grid_plane(lat, axis, i0));
    i0 = select(i0, i0 + 1, i0 + 1 < n && lo > grid_plane(lat, axis, i0 + 1));
    i0 = select(i0, i0 + 1, i0 + 1 < n && lo > grid_plane(lat, axis, i0 + 1));
    var i1 = max(packet_first_cell(lat, axis, hi), i0);
    i1 = select(i1, i1 + 1, i1 + 1 < n && hi >= grid_plane(lat, axis, i1 + 1));
    i1 = select(i1, i1 + 1, i1 + 1 < n && hi >= grid_plane(lat, axis, i1 + 1));
    i1 = select(i1, i1 - 1, i1 > i0 && hi < grid_plane(lat, axis, i1));
    i1 = select(i1, i1 - 1, i1 > i0 && hi < grid_plane(lat, axis, i1));
    return vec2<i32>(i0, i1);
}

// clip in walk.rs: the lane's interval inside the box [lo, hi] within [0, reach]; z = 1 when
// the lane passes through the box.
fn packet_clip_axis(span: vec2<f32>, o: f32, inv: f32, lo: f32, hi: f32) -> vec2<f32> {
    let n = (lo - o) * inv;
    let f = (hi - o) * inv;
    let parallel = inv == 0.0;
    let near = select(min(n, f), -PACKET_BIG, parallel);
    let far = select(max(n, f), select(-PACKET_BIG, PACKET_BIG, lo <= o && o <= hi), parallel);
    return vec2<f32>(max(span.x, near), min(span.y, far));
}

fn packet_clip(ray: Ray, lo: vec3<f32>, hi: vec3<f32>, reach: f32) -> vec3<f32> {
    var span = vec2<f32>(0.0, reach);
    span = packet_clip_axis(span, ray.origin.x, ray.inv_dir.x, lo.x, hi.x);
    span = packet_clip_axis(span, ray.origin.y, ray.inv_dir.y, lo.y, hi.y);
    span = packet_clip_axis(span, ray.origin.z, ray.inv_dir.z, lo.z, hi.z);
    let inside = span.x * (1.0 - CROSSING_SLACK) <= span.y;
    return vec3<f32>(span, select(0.0, 1.0, inside));
}

// The walk of `lat` by the lanes with `inside` set, each over its segment seg.xy: the slices
// the segments span along K, widened by the crossing slack (none when no lane is inside).
fn packet_walk_begin(lat: Lattice, ray: Ray, seg: vec3<f32>, inside: bool, frame: u32, level: u32) -> PacketWalk {
    var w: PacketWalk;
    w.lat = lat;
    w.k = frame >> 1u;
    w.u = (w.k + 1u) % 3u;
    w.v = (w.k + 2u) % 3u;
    w.forward = (frame & 1u) == 0u;
    w.level = level;
    w.lo = seg.x;
    w.hi = seg.y;
    w.lanes = inside;
    let o = ray.origin;
    let d = ray.dir;
    let mag = vec3<f32>(
        subgroupMax(select(0.0, abs(o.x), inside)),
        subgroupMax(select(0.0, abs(o.y), inside)),
        subgroupMax(select(0.0, abs(o.z), inside)),
    );
    w.mag_u = mag[w.u];
    w.mag_v = mag[w.v];
    let a = o[w.k] + d[w.k] * w.lo;
    let b = o[w.k] + d[w.k] * w.hi;
    var k_lo = subgroupMin(select(PACKET_BIG, min(a, b), inside));
    var k_hi = subgroupMax(select(-PACKET_BIG, max(a, b), inside));
    k_lo = k_lo - CROSSING_SLACK * (abs(k_lo) + mag[w.k]);
    k_hi = k_hi + CROSSING_SLACK * (abs(k_hi) + mag[w.k]);
    let range = packet_cell_range(lat, w.k, k_lo, k_hi);
    w.first = range.x;
    w.count = select(0, range.y - range.x + 1, subgroupAny(inside));
    return w;
}

// `[lo, hi]` widened by the crossing slack of values of magnitude up to `mag` (widen in walk.rs).
fn packet_widen(x0: f32, x1: f32, mag: f32) -> vec2<f32> {
    let lo = min(x0, x1);
    let hi = max(x0, x1);
    return vec2<f32>(lo - CROSSING_SLACK * (abs(lo) + mag), hi + CROSSING_SLACK * (abs(hi) + mag));
}

// Slice n of the walk: each lane's extents across it, and the rectangle they cover (u1 < u0
// when no lane passes through the slice).
fn packet_slice_begin(w: ptr<function, PacketWalk>, n: i32, ray: Ray, s: PacketSearch) {
    (*w).lanes = (*w).lanes && s.live;
    let lat = (*w).lat;
    let k = (*w).k;
    let slice = select((*w).first + (*w).count - 1 - n, (*w).first + n, (*w).forward);
    (*w).slice = slice;
    let near_k = select(slice + 1, slice, (*w).forward);
    let far_k = select(slice, slice + 1, (*w).forward);
    let o = ray.origin;
    let d = ray.dir;
    let t_near = (grid_plane(lat, k, near_k) - o[k]) * ray.inv_dir[k];
    let t_far = (grid_plane(lat, k, far_k) - o[k]) * ray.inv_dir[k];
    (*w).far_t = t_far;
    let a = max((*w).lo, t_near - CROSSING_SLACK * abs(t_near));
    let b = min(min((*w).hi, s.reach), t_far + CROSSING_SLACK * abs(t_far));
    let passes = a <= b && (*w).lanes;
    let u = packet_widen(o[(*w).u] + d[(*w).u] * a, o[(*w).u] + d[(*w).u] * b, (*w).mag_u);
    let v = packet_widen(o[(*w).v] + d[(*w).v] * a, o[(*w).v] + d[(*w).v] * b, (*w).mag_v);
    (*w).ext = vec4<f32>(u, v);
    (*w).in_slice = passes;
    let ur = packet_cell_range(lat, (*w).u, subgroupMin(select(PACKET_BIG, u.x, passes)), subgroupMax(select(-PACKET_BIG, u.y, passes)));
    let vr = packet_cell_range(lat, (*w).v, subgroupMin(select(PACKET_BIG, v.x, passes)), subgroupMax(select(-PACKET_BIG, v.y, passes)));
    let any = subgroupAny(passes);
    (*w).u0 = ur.x;
    (*w).u1 = select(-1, ur.y, any);
    (*w).v0 = vr.x;
    (*w).v1 = vr.y;
}

// The cells of the slice's rectangle (0 when it is empty).
fn packet_slice_cells(w: PacketWalk) -> i32 {
    return max(w.u1 - w.u0 + 1, 0) * (w.v1 - w.v0 + 1);
}

// After a slice: a lane whose hit lies before the slice's far plane (less the confirmation
// slack) leaves the walk, and above the leaf level its search, since no cell beyond can beat it.
fn packet_slice_end(w: ptr<function, PacketWalk>, s: ptr<function, PacketSearch>) {
    let bound = min((*w).far_t, (*w).hi) * (1.0 - CONFIRM_SLACK);
    let done = (*w).lanes && (*s).best.found && (*s).best.t <= bound;
    (*w).lanes = (*w).lanes && !done;
    (*s).live = (*s).live && !(done && (*w).level != PACKET_LEAF);
}

// The rectangle's cell after `at` (column, row), row by row: the next column, or the next
// row's first.
fn packet_next_cell(w: PacketWalk, at: vec2<i32>) -> vec2<i32> {
    let wrap = at.x + 1 > w.u1;
    return vec2<i32>(select(at.x + 1, w.u0, wrap), select(at.y, at.y + 1, wrap));
}

// The end of a slice's cell loop, `cut` when the budget stopped it early: a slice cut short
// confirms nothing (its cells not visited may hold a closer hit) and ends the packet's walk.
fn packet_slice_done(w: ptr<function, PacketWalk>, s: ptr<function, PacketSearch>, cut: bool) {
    (*s).aborted = (*s).aborted || cut;
    if !(*s).aborted {
        packet_slice_end(w, s);
    }
    (*s).aborted = (*s).aborted || (*s).it >= (*s).budget;
}

// Whether a lane's extent [lo, hi] on `axis` reaches cell i: meets the closed interval between
// its planes, the outermost cells reaching on to infinity (lanes_reaching in walk.rs).
fn packet_reaches(lat: Lattice, axis: u32, i: i32, lo: f32, hi: f32) -> bool {
    let a = select(-PACKET_BIG, grid_plane(lat, axis, i), i > 0);
    let b = select(PACKET_BIG, grid_plane(lat, axis, i + 1), i + 1 < lat.dims[axis]);
    return lo <= b && a <= hi;
}

// Cell (cu, cv) of the slice's rectangle: x = its index in the lattice, y = 1 in the lanes
// whose extents reach it.
fn packet_cell(w: PacketWalk, cu: i32, cv: i32, s: PacketSearch) -> vec2<i32> {
    let ext = w.ext;
    let reach = w.in_slice && s.live && packet_reaches(w.lat, w.u, cu, ext.x, ext.y) && packet_reaches(w.lat, w.v, cv, ext.z, ext.w);
    let index = w.slice * packet_stride(w.lat, w.k) + cu * packet_stride(w.lat, w.u) + cv * packet_stride(w.lat, w.v);
    return vec2<i32>(index, select(0, 1, reach));
}

// How far apart cells along `axis` lie in the lattice's cell order (x fastest). Computed, not
// stored into a vector at a dynamic index: a local indexed that way lives in memory, where
// llvmpipe can no longer see that the packet's lanes agree on it (every read made from it
// would then be one read per lane).
fn packet_stride(lat: Lattice, axis: u32) -> i32 {
    return select(select(lat.dims.x * lat.dims.y, lat.dims.x, axis == 1u), 1, axis == 0u);
}

// Tests prim_ids[k0..k1] against the lanes of `lanes` still searching: each triangle read once
// for the packet (its id is the same in every lane) and tested in every such lane.
fn packet_test(ray: Ray, k0: u32, k1: u32, lanes: bool, s: ptr<function, PacketSearch>, c: ptr<function, Counters>) {
    var it = (*s).it;
    let budget = (*s).budget;
    var live = (*s).live;
    var best = (*s).best;
    var blocked = (*s).blocked;
    var k = k0;
    // No vote per triangle (llvmpipe makes each one a loop over the lanes): the count is the
    // packet's, and a lane that stops searching only stops testing.
    loop {
        let testing = lanes && live;
        if k >= k1 || it >= budget {
            break;
        }
        it += 1u;
        let id = scene_prim_id(k);
        let h = intersect_triangle(ray, scene_triangle(id), 0.0, best.t);
        if testing {
            (*c).tests += 1u;
        }
        let hit = testing && h.hit;
        if (*s).any {
            live = live && !hit;
            blocked = blocked || hit;
        } else if hit && (h.t < best.t || !best.found || id < best.prim) {
            best = GridHit(h.t, id, h.u, h.v, true);
        }
        k += 1u;
    }
    (*s).aborted = (*s).aborted || (k < k1 && it >= budget && subgroupAny(lanes && live));
    (*s).it = it;
    (*s).live = live;
    (*s).blocked = blocked;
    if !(*s).any && best.found && best.t != (*s).best.t {
        var reach = (*s).t_max;
        if best.t < NEVER / CONFIRM_REACH {
            reach = min(best.t * CONFIRM_REACH, (*s).t_max);
        }
        (*s).reach = reach;
    }
    (*s).best = best;
}

// A sub-grid's walk by the lanes of `lanes` (those reaching its top cell), over their segments
// in its box: each of its leaf cells' triangles for the lanes reaching the cell.
fn packet_walk_sub_grid(ray: Ray, sub: SubGrid, lanes: bool, frame: u32, s: ptr<function, PacketSearch>, c: ptr<function, Counters>) {
    let seg = packet_clip(ray, sub.lat.min, sub.lat.max, (*s).reach);
    var w = packet_walk_begin(sub.lat, ray, seg, lanes && (*s).live && seg.z != 0.0, frame, PACKET_LEAF);
    for (var n = 0; n < w.count && !(*s).aborted; n++) {
        packet_slice_begin(&w, n, ray, *s);
        let cells = packet_slice_cells(w);
        var at = vec2<i32>(w.u0, w.v0);
        var j = 0;
        for (; j < cells && !(*s).aborted && (*s).it < (*s).budget; j++) {
            (*s).it += 1u;
            let cell = packet_cell(w, at.x, at.y, *s);
            at = packet_next_cell(w, at);
            let reach = cell.y != 0;
            var range = vec2<u32>(0u);
            if subgroupAny(reach) {
                if reach {
                    (*c).cells += 1u;
                }
                let i = sub.first_cell + u32(cell.x);
                range = vec2<u32>(scene_cell_start(i), scene_cell_start(i + 1u));
            }
            packet_test(ray, range.x, range.y, reach, s, c);
        }
        packet_slice_done(&w, s, j < cells);
    }
}

// One packet's search over the grid: the lanes with `live` set, all of axis frame `frame`.
// Loops nest as slices, the slice's cells, the cell's triangles (and, on the two-level grid,
// a top cell's sub-grid likewise), so that each loop runs only its own code per iteration.
fn packet_search_frame(ray: Ray, frame: u32, s: ptr<function, PacketSearch>, c: ptr<function, Counters>) {
    let top = grid_top_lattice();
    let seg = packet_clip(ray, top.min, top.max, (*s).reach);
    var w = packet_walk_begin(top, ray, seg, (*s).live && seg.z != 0.0, frame, PACKET_TOP);
    for (var n = 0; n < w.count && !(*s).aborted; n++) {
        packet_slice_begin(&w, n, ray, *s);
        let cells = packet_slice_cells(w);
        var at = vec2<i32>(w.u0, w.v0);
        var j = 0;
        for (; j < cells && !(*s).aborted && (*s).it < (*s).budget; j++) {
            (*s).it += 1u;
            let cell = packet_cell(w, at.x, at.y, *s);
            at = packet_next_cell(w, at);
            let reach = cell.y != 0;
            if reach {
                (*c).cells += 1u;
            }
            if TWO_LEVEL {
                // The top cell's own triangles, for every lane reaching it; then its sub-grid,
                // for the lanes through the sub-grid's box.
                var sub: SubGrid;
                sub.has_leaves = false;
                sub.big_count = 0u;
                if subgroupAny(reach) {
                    sub = tl_sub_grid(u32(cell.x));
                }
                packet_test(ray, sub.big_start, sub.big_start + sub.big_count, reach, s, c);
                if subgroupAny(reach && sub.has_leaves) {
                    packet_walk_sub_grid(ray, sub, reach && sub.has_leaves, frame, s, c);
                }
            } else {
                var range = vec3<u32>(0u);
                if subgroupAny(reach) {
                    var probes = 0u;
                    range = scene_cell_range(u32(cell.x), &probes);
                    (*s).it += probes;
                    (*c).truncated |= range.z;
                }
                packet_test(ray, range.x, range.y, reach, s, c);
            }
        }
        packet_slice_done(&w, s, j < cells);
    }
}

// Whether any lane of the packet has `b` set.
fn packet_vote(b: bool) -> bool {
    return subgroupAny(b);
}

// The search of the lanes with `wanted` set, frame by frame (the lowest frame number among
// those not yet searched goes next). True in a lane the packet finished: its answer is in `s`.
fn packet_search(ray: Ray, wanted: bool, s: ptr<function, PacketSearch>, spent: ptr<function, u32>, c: ptr<function, Counters>) -> bool {
    let kz = ray.axes.z;
    let frame = 2u * kz + select(0u, 1u, ray.dir[kz] < 0.0);
    // A non-finite ray is left to its own walk, which refuses and counts it.
    var todo = wanted && intersect_ray_is_finite(ray);
    var done = false;
    (*s).it = 0u;
    (*s).budget = subgroupMin(select(PACKET_NONE, band.budget - min(*spent, band.budget), wanted));
    (*s).aborted = false;
    loop {
        let lead = subgroupMin(select(PACKET_NONE, frame, todo));
        if lead == PACKET_NONE || (*s).aborted {
            break;
        }
        let mine = todo && frame == lead;
        todo = todo && !mine;
        (*s).live = mine;
        packet_search_frame(ray, lead, s, c);
        done = done || (mine && (!(*s).aborted || !(*s).live));
    }
    if wanted {
        *spent += (*s).it;
    }
    if done {
        (*c).rays += 1u;
    }
    return done;
}

// A search over (0, t_max], closest-hit or (any) any-hit, before it starts.
fn packet_search_new(t_max: f32, any: bool) -> PacketSearch {
    var s: PacketSearch;
    s.best = GridHit(t_max, NO_PRIM, 0.0, 0.0, false);
    s.reach = t_max;
    s.t_max = t_max;
    s.any = any;
    s.blocked = false;
    s.live = false;
    return s;
}

// Closest hit in (0, t_max] of the lanes with `wanted` set, as packets: true with the hit in
// `best` where the packet finished.
fn packet_closest(ray: Ray, t_max: f32, wanted: bool, best: ptr<function, GridHit>, spent: ptr<function, u32>, c: ptr<function, Counters>) -> bool {
    var s = packet_search_new(t_max, false);
    let done = packet_search(ray, wanted, &s, spent, c);
    *best = s.best;
    return done;
}

// Whether any triangle is hit in (0, t_max] by the lanes with `wanted` set, as packets: true
// with the answer in `blocked` where the packet finished.
fn packet_any(ray: Ray, t_max: f32, wanted: bool, blocked: ptr<function, bool>, spent: ptr<function, u32>, c: ptr<function, Counters>) -> bool {
    var s = packet_search_new(t_max, true);
    let done = packet_search(ray, wanted, &s, spent, c);
    *blocked = s.blocked;
    return done;
}
