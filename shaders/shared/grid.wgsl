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
// whether the search goes on.
struct GridSearch {
    walk: GridWalk,
    k: u32,
    last: u32,
    best: GridHit,
    blocked: bool,
    searching: bool,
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
    if (*s).searching {
        grid_enter_cell(s, spent, c);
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
    let budget = band.budget;
    var cut = false;
    loop {
        if !(*s).searching || *spent >= budget {
            break;
        }
        var k = (*s).k;
        let last = (*s).last;
        var best = (*s).best;
        for (; k < last && *spent < budget; k++) {
            *spent += 1u;
            grid_test_closest(ray, k, 0.0, &best, mailbox, c);
        }
        cut = cut || (k < last && *spent < budget);
        (*s).best = best;
        (*s).k = k;
        if k < last {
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
    let budget = band.budget;
    var cut = false;
    loop {
        if !(*s).searching || *spent >= budget {
            break;
        }
        var k = (*s).k;
        let last = (*s).last;
        var blocked = false;
        for (; k < last && !blocked && *spent < budget; k++) {
            *spent += 1u;
            blocked = grid_test_any(ray, k, 0.0, t_max, mailbox, c);
        }
        cut = cut || (k < last && !blocked && *spent < budget);
        (*s).k = k;
        (*s).blocked = blocked;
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
