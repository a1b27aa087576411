// The two visitors of the 3D-DDA (walk.wgsl): twin of src/grid/traverse.rs, resumable. WGSL has
// no closures, so Grid::walk is a state (GridWalk) with start/advance functions, and its two
// visitors, Grid::closest_hit and Grid::any_hit, are grid_closest_resume and grid_any_resume:
// each runs until the search is over or the invocation's budget for this dispatch is spent
// (pixel.wgsl), and the next dispatch resumes it from the same GridSearch, at the same
// triangle of the same cell. Every loop iteration adds one to `spent`, so no loop can run into
// llvmpipe's per-invocation cap; each loop still checks on exit that it stopped for one of its
// own reasons (a driver cut sets `truncated`, which the host refuses).

struct GridHit {
    t: f32,
    prim: u32,
    u: f32,
    v: f32,
    found: bool,
}

// One ray's search: the walk, the visited cell's triangles still to test (prim_ids[k..last]),
// the closest hit so far (closest-hit) or whether a triangle blocks the ray (any-hit), and
// whether the search goes on. On the two-level grid (TWO_LEVEL) `walk` is the walk visiting
// now: the top level's, or (in_leaf) the sub-grid's of the top cell `outer` is paused at;
// `descended` says the visited top cell's sub-grid has been (or is being) walked.
struct GridSearch {
    walk: GridWalk,
    k: u32,
    last: u32,
    best: GridHit,
    blocked: bool,
    searching: bool,
    outer: GridWalk,
    in_leaf: bool,
    descended: bool,
}

// The two-level grid (two_level::TwoLevelGrid): the grid uniform describes its top lattice, and
// sub_grids_base locates one layout::GpuSubGrid record per top cell; cell_start runs over the
// leaf cells of all sub-grids back to back. Off, none of its code is compiled.
override TWO_LEVEL: bool = false;

// two_level::traverse's reach factor: 1 / (1 - CONFIRM_SLACK) rounded up, so a hit computed at
// or below best.t lies at most best.t * CONFIRM_REACH along the exact ray (a product is exact
// IEEE on every device; a quotient need not be).
const CONFIRM_REACH: f32 = 1.00000774860382080078125;

// One top cell's record (layout::GpuSubGrid, 20 words): its sub-grid's lattice, where its leaf
// cells start in cell_start, and its own triangles (prim_ids[big_start .. big_start +
// big_count]). An empty top cell has neither leaves nor triangles of its own.
struct SubGrid {
    lat: Lattice,
    first_cell: u32,
    big_start: u32,
    big_count: u32,
    has_leaves: bool,
}

fn tl_sub_grid(top: u32) -> SubGrid {
    let w = grid.sub_grids_base + 20u * top;
    let head = scene_vec4(w);
    var sub: SubGrid;
    sub.has_leaves = head.x != 0u;
    sub.big_count = head.w;
    if sub.has_leaves || sub.big_count != 0u {
        let min = scene_vec4(w + 4u);
        let size = scene_vec4(w + 8u);
        sub.lat = Lattice(
            bitcast<vec3<f32>>(min.xyz),
            bitcast<vec3<f32>>(scene_vec4(w + 12u).xyz),
            bitcast<vec3<f32>>(size.xyz),
            bitcast<vec3<f32>>(scene_vec4(w + 16u).xyz),
            vec3<i32>(head.xyz),
            head.x + head.y + head.z + 3u,
        );
        sub.first_cell = min.w;
        sub.big_start = size.w;
    }
    return sub;
}

fn tl_sub_is_empty(sub: SubGrid) -> bool {
    return !sub.has_leaves && sub.big_count == 0u;
}

// The record of the top cell a two-level search visits (its top walk is `outer` while a
// sub-grid is walked).
fn tl_sub_of(s: GridSearch) -> SubGrid {
    var top = s.walk;
    if s.in_leaf {
        top = s.outer;
    }
    return tl_sub_grid(grid_walk_index(top));
}

// Counts the top cell the walk now visits, reads its record, and makes its own triangles the
// ones to test.
fn tl_enter_top(s: ptr<function, GridSearch>, spent: ptr<function, u32>, c: ptr<function, Counters>) -> SubGrid {
    (*c).cells += 1u;
    *spent += 1u;
    let sub = tl_sub_grid(grid_walk_index((*s).walk));
    (*s).k = sub.big_start;
    (*s).last = sub.big_start + sub.big_count;
    (*s).descended = false;
    return sub;
}

// Counts the leaf cell the sub-grid's walk now visits and looks up its triangles.
fn tl_enter_leaf(s: ptr<function, GridSearch>, sub: SubGrid, spent: ptr<function, u32>, c: ptr<function, Counters>) {
    (*c).cells += 1u;
    *spent += 1u;
    let i = sub.first_cell + walk_index(sub.lat, (*s).walk);
    (*s).k = scene_cell_start(i);
    (*s).last = scene_cell_start(i + 1u);
}

// Walks the visited top cell's sub-grid over (0, reach]: true when the ray meets it, and its
// first leaf cell is then the one to test.
fn tl_descend(
    s: ptr<function, GridSearch>,
    sub: SubGrid,
    ray: Ray,
    reach: f32,
    spent: ptr<function, u32>,
    c: ptr<function, Counters>,
) -> bool {
    (*s).descended = true;
    let leaf = walk_start(sub.lat, ray, 0.0, reach);
    if !leaf.alive {
        return false;
    }
    (*s).outer = (*s).walk;
    (*s).walk = leaf;
    (*s).in_leaf = true;
    tl_enter_leaf(s, sub, spent, c);
    return true;
}

// The sub-grid's walk to its next leaf cell; false (and the top walk back in `walk`) when it is
// over.
fn tl_leaf_advance(
    s: ptr<function, GridSearch>,
    sub: SubGrid,
    ray: Ray,
    spent: ptr<function, u32>,
    c: ptr<function, Counters>,
) -> bool {
    var walk = (*s).walk;
    let more = walk_advance(sub.lat, &walk, ray);
    (*s).walk = walk;
    if more {
        tl_enter_leaf(s, sub, spent, c);
        return true;
    }
    (*s).walk = (*s).outer;
    (*s).in_leaf = false;
    return false;
}

// The per-ray mailbox (Mailbox in traverse.rs): a direct-mapped table of the triangle ids this
// ray has tested, in private memory (carried between dispatches in `mailboxes`), so a triangle
// spanning several cells is tested once. MAILBOX = false compiles it away: every test runs, as
// on the CPU with --mailbox off.
override MAILBOX: bool = false;
const MAILBOX_EMPTY: u32 = 0xffffffffu;
alias MailboxSlots = array<u32, 16>;

fn grid_mailbox_new() -> MailboxSlots {
    let e = MAILBOX_EMPTY;
    return MailboxSlots(e, e, e, e, e, e, e, e, e, e, e, e, e, e, e, e);
}

// Mailbox::first_test: true when `id` is to be tested (and records it), false when this ray
// already tested it. Fibonacci hash, top 4 bits: Mailbox::slot.
fn grid_first_test(mailbox: ptr<function, MailboxSlots>, id: u32, c: ptr<function, Counters>) -> bool {
    if !MAILBOX {
        (*c).tests += 1u;
        return true;
    }
    let slot = (id * 0x9e3779b9u) >> 28u;
    if (*mailbox)[slot] == id {
        (*c).mailbox_skips += 1u;
        return false;
    }
    (*mailbox)[slot] = id;
    (*c).tests += 1u;
    return true;
}

// One closest-hit candidate test, with the CPU's tie rule (lower primitive id at equal t).
fn grid_test_closest(
    ray: Ray,
    k: u32,
    t_min: f32,
    best: ptr<function, GridHit>,
    mailbox: ptr<function, MailboxSlots>,
    c: ptr<function, Counters>,
) {
    let id = scene_prim_id(k);
    if grid_first_test(mailbox, id, c) {
        let h = intersect_triangle(ray, scene_triangle(id), t_min, (*best).t);
        if h.hit && (h.t < (*best).t || !(*best).found || id < (*best).prim) {
            *best = GridHit(h.t, id, h.u, h.v, true);
        }
    }
}

// One any-hit test (unless the mailbox has seen the triangle); counts itself.
fn grid_test_any(
    ray: Ray,
    k: u32,
    t_min: f32,
    t_max: f32,
    mailbox: ptr<function, MailboxSlots>,
    c: ptr<function, Counters>,
) -> bool {
    let id = scene_prim_id(k);
    var blocked = false;
    if grid_first_test(mailbox, id, c) {
        blocked = intersect_triangle(ray, scene_triangle(id), t_min, t_max).hit;
    }
    return blocked;
}

// The visited cell's triangles still to test, prim_ids[k..last], within the budget: the
// closest-hit tests (best updated) or the any-hit tests (stopping at a blocker). True when a
// loop stopped for none of its own reasons (a driver cut).
fn grid_cell_closest(
    ray: Ray,
    s: ptr<function, GridSearch>,
    mailbox: ptr<function, MailboxSlots>,
    spent: ptr<function, u32>,
    c: ptr<function, Counters>,
) -> bool {
    let budget = band.budget;
    var k = (*s).k;
    let last = (*s).last;
    var best = (*s).best;
    for (; k < last && *spent < budget; k++) {
        *spent += 1u;
        grid_test_closest(ray, k, 0.0, &best, mailbox, c);
    }
    (*s).best = best;
    (*s).k = k;
    return k < last && *spent < budget;
}

fn grid_cell_any(
    ray: Ray,
    t_max: f32,
    s: ptr<function, GridSearch>,
    mailbox: ptr<function, MailboxSlots>,
    spent: ptr<function, u32>,
    c: ptr<function, Counters>,
) -> bool {
    let budget = band.budget;
    var k = (*s).k;
    let last = (*s).last;
    var blocked = false;
    for (; k < last && !blocked && *spent < budget; k++) {
        *spent += 1u;
        blocked = grid_test_any(ray, k, 0.0, t_max, mailbox, c);
    }
    (*s).k = k;
    (*s).blocked = blocked;
    return k < last && !blocked && *spent < budget;
}

// The walk's next cell (grid_walk_advance on the search's walk). Here and below, a member is
// copied out and back rather than passed by pointer: naga 30's SPIR-V writer drops a pointer
// to a struct member passed as a call argument (tests/gpu_shaders.rs writes every kernel).
fn grid_search_advance(s: ptr<function, GridSearch>, ray: Ray) -> bool {
    var walk = (*s).walk;
    let more = grid_walk_advance(&walk, ray);
    (*s).walk = walk;
    return more;
}

// Counts the cell the walk now visits and looks up its triangles.
fn grid_enter_cell(s: ptr<function, GridSearch>, spent: ptr<function, u32>, c: ptr<function, Counters>) {
    (*c).cells += 1u;
    *spent += 1u;
    let range = scene_cell_range(grid_walk_index((*s).walk), spent);
    (*c).truncated |= range.z;
    (*s).k = range.x;
    (*s).last = range.y;
}

// Starts a search along `ray` over (0, t_max]: the walk's start and its first cell; a fresh
// mailbox. `best` is left to the caller (a closest-hit search starts it at t_max, no hit).
fn grid_search_start(
    ray: Ray,
    t_max: f32,
    s: ptr<function, GridSearch>,
    mailbox: ptr<function, MailboxSlots>,
    spent: ptr<function, u32>,
    c: ptr<function, Counters>,
) {
    if MAILBOX {
        *mailbox = grid_mailbox_new();
    }
    (*s).walk = grid_walk_start(ray, 0.0, t_max, c);
    (*s).k = 0u;
    (*s).last = 0u;
    (*s).blocked = false;
    (*s).searching = (*s).walk.alive;
    (*s).in_leaf = false;
    if (*s).searching {
        if TWO_LEVEL {
            tl_enter_top(s, spent, c);
        } else {
            grid_enter_cell(s, spent, c);
        }
    }
}

// Grid::closest_hit, resumed: nearest hit in (0, t_max]; a hit counts once no cell still to
// visit can beat it (t <= confirm_below); equal distances go to the lowest primitive id.
// Returns with `searching` false when the search is over, else when the budget is spent.
fn grid_closest_resume(
    ray: Ray,
    s: ptr<function, GridSearch>,
    mailbox: ptr<function, MailboxSlots>,
    spent: ptr<function, u32>,
    c: ptr<function, Counters>,
) {
    if TWO_LEVEL {
        tl_closest_resume(ray, s, mailbox, spent, c);
        return;
    }
    let budget = band.budget;
    var cut = false;
    loop {
        if !(*s).searching || *spent >= budget {
            break;
        }
        cut = grid_cell_closest(ray, s, mailbox, spent, c) || cut;
        if (*s).k < (*s).last {
            break;
        }
        let confirmed = (*s).best.found && (*s).best.t <= (*s).walk.confirm_below;
        (*s).searching = !confirmed && grid_search_advance(s, ray);
        if (*s).searching {
            grid_enter_cell(s, spent, c);
        }
    }
    (*c).truncated |= u32(cut || ((*s).searching && *spent < budget));
}

// Grid::any_hit, resumed: whether any triangle is hit in (0, t_max]; stops at the first one.
// Returns with `searching` false when the answer is known, else when the budget is spent.
fn grid_any_resume(
    ray: Ray,
    t_max: f32,
    s: ptr<function, GridSearch>,
    mailbox: ptr<function, MailboxSlots>,
    spent: ptr<function, u32>,
    c: ptr<function, Counters>,
) {
    if TWO_LEVEL {
        tl_any_resume(ray, t_max, s, mailbox, spent, c);
        return;
    }
    let budget = band.budget;
    var cut = false;
    loop {
        if !(*s).searching || *spent >= budget {
            break;
        }
        cut = grid_cell_any(ray, t_max, s, mailbox, spent, c) || cut;
        let blocked = (*s).blocked;
        let k = (*s).k;
        let last = (*s).last;
        if blocked {
            (*s).searching = false;
        } else if k >= last {
            (*s).searching = grid_search_advance(s, ray);
            if (*s).searching {
                grid_enter_cell(s, spent, c);
            }
        } else {
            break;
        }
    }
    (*c).truncated |= u32(cut || ((*s).searching && *spent < budget));
}

// TwoLevelGrid::closest_hit, resumed (two_level/traverse.rs): at each non-empty top cell its
// own triangles, then its sub-grid walked up to the candidate's reach; a candidate counts once
// it is at or below both the leaf cell's and the top cell's confirmation distance, or, after a
// whole non-empty top cell, the top cell's. An empty top cell confirms nothing, as on the CPU.
fn tl_closest_resume(
    ray: Ray,
    s: ptr<function, GridSearch>,
    mailbox: ptr<function, MailboxSlots>,
    spent: ptr<function, u32>,
    c: ptr<function, Counters>,
) {
    let budget = band.budget;
    let top = grid_top_lattice();
    var sub: SubGrid;
    if (*s).searching {
        sub = tl_sub_of(*s);
    }
    var cut = false;
    loop {
        if !(*s).searching || *spent >= budget {
            break;
        }
        cut = grid_cell_closest(ray, s, mailbox, spent, c) || cut;
        if (*s).k < (*s).last {
            break;
        }
        let best = (*s).best;
        if (*s).in_leaf {
            let confirm = min((*s).walk.confirm_below, (*s).outer.confirm_below);
            if best.found && best.t <= confirm {
                (*s).searching = false;
                continue;
            }
            if tl_leaf_advance(s, sub, ray, spent, c) {
                continue;
            }
        } else if !(*s).descended && sub.has_leaves {
            // Past NEVER / CONFIRM_REACH the product would overflow: the whole ray is in reach.
            var reach = NEVER;
            if best.found && best.t < NEVER / CONFIRM_REACH {
                reach = best.t * CONFIRM_REACH;
            }
            if tl_descend(s, sub, ray, reach, spent, c) {
                continue;
            }
        }
        // The top cell is done.
        if !tl_sub_is_empty(sub) && best.found && best.t <= (*s).walk.confirm_below {
            (*s).searching = false;
            continue;
        }
        (*s).searching = grid_search_advance(s, ray);
        if (*s).searching {
            sub = tl_enter_top(s, spent, c);
        }
    }
    (*c).truncated |= u32(cut || ((*s).searching && *spent < budget));
}

// TwoLevelGrid::any_hit, resumed: each non-empty top cell's own triangles, then its sub-grid
// over the whole (0, t_max]; stops at the first triangle hit.
fn tl_any_resume(
    ray: Ray,
    t_max: f32,
    s: ptr<function, GridSearch>,
    mailbox: ptr<function, MailboxSlots>,
    spent: ptr<function, u32>,
    c: ptr<function, Counters>,
) {
    let budget = band.budget;
    var sub: SubGrid;
    if (*s).searching {
        sub = tl_sub_of(*s);
    }
    var cut = false;
    loop {
        if !(*s).searching || *spent >= budget {
            break;
        }
        cut = grid_cell_any(ray, t_max, s, mailbox, spent, c) || cut;
        let blocked = (*s).blocked;
        let k = (*s).k;
        let last = (*s).last;
        if blocked {
            (*s).searching = false;
            continue;
        }
        if k < last {
            break;
        }
        if (*s).in_leaf {
            if tl_leaf_advance(s, sub, ray, spent, c) {
                continue;
            }
        } else if !(*s).descended && sub.has_leaves {
            if tl_descend(s, sub, ray, t_max, spent, c) {
                continue;
            }
        }
        (*s).searching = grid_search_advance(s, ray);
        if (*s).searching {
            sub = tl_enter_top(s, spent, c);
        }
    }
    (*c).truncated |= u32(cut || ((*s).searching && *spent < budget));
}
