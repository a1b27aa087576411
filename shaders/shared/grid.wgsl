// The two visitors of the 3D-DDA (walk.wgsl): twin of src/grid/traverse.rs. WGSL has no
// closures, so Grid::walk is a state (GridWalk) with start/advance functions, and its two
// visitors are the loops of grid_closest_hit and grid_any_hit. Every loop here is bounded: the
// walk by grid_max_visits(), the triangle loops by the cell's entry count.

struct GridHit {
    t: f32,
    prim: u32,
    u: f32,
    v: f32,
    found: bool,
}

// llvmpipe (Mesa lavapipe) ends every loop of an invocation once 65535 loop iterations have
// run in it, all loops together (LP_MAX_TGSI_LOOP_ITERATIONS). So every loop checks afterwards
// whether it stopped with its condition still true, and such a truncated result sets
// `truncated`. The host then traces the tile again with TRI_UNROLL = 4 (four triangle tests per
// loop iteration: a quarter of the iterations, but about twice the time on llvmpipe, which runs
// the bodies of `if`s whether or not any lane takes them), and refuses the image if even that
// is cut short. Each dispatch traces one sample, which keeps the per-invocation count low too.
override TRI_UNROLL: u32 = 1u;

// The per-ray mailbox (Mailbox in traverse.rs): a direct-mapped table of the triangle ids this
// ray has tested, in private memory, so a triangle spanning several cells is tested once.
// MAILBOX = false compiles it away: every test runs, as on the CPU with --mailbox off.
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

// Grid::closest_hit: nearest hit in (t_min, t_max]; a hit counts once no cell still to visit
// can beat it (t <= confirm_below); equal distances go to the lowest primitive id.
fn grid_closest_hit(ray: Ray, t_min: f32, t_max: f32, c: ptr<function, Counters>) -> GridHit {
    var best = GridHit(t_max, NO_PRIM, 0.0, 0.0, false);
    var mailbox = grid_mailbox_new();
    var w = grid_walk_start(ray, t_min, t_max, c);
    var walking = w.alive;
    var i = 0u;
    for (; walking && i < grid_max_visits(); i++) {
        (*c).cells += 1u;
        let index = grid_walk_index(w);
        let range = scene_cell_range(index);
        (*c).truncated |= range.z;
        let first = range.x;
        let last = range.y;
        var k = first;
        for (; k < last; k += TRI_UNROLL) {
            grid_test_closest(ray, k, t_min, &best, &mailbox, c);
            if TRI_UNROLL == 4u {
                if k + 1u < last {
                    grid_test_closest(ray, k + 1u, t_min, &best, &mailbox, c);
                }
                if k + 2u < last {
                    grid_test_closest(ray, k + 2u, t_min, &best, &mailbox, c);
                }
                if k + 3u < last {
                    grid_test_closest(ray, k + 3u, t_min, &best, &mailbox, c);
                }
            }
        }
        (*c).truncated |= u32(k < last);
        walking = !(best.found && best.t <= w.confirm_below) && grid_walk_advance(&w, ray);
    }
    (*c).truncated |= u32(walking && i < grid_max_visits());
    return best;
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

// Grid::any_hit: true when any triangle is hit in (t_min, t_max]; stops at the first one.
fn grid_any_hit(ray: Ray, t_min: f32, t_max: f32, c: ptr<function, Counters>) -> bool {
    var blocked = false;
    var mailbox = grid_mailbox_new();
    var w = grid_walk_start(ray, t_min, t_max, c);
    var walking = w.alive;
    var i = 0u;
    for (; walking && i < grid_max_visits(); i++) {
        (*c).cells += 1u;
        let index = grid_walk_index(w);
        let range = scene_cell_range(index);
        (*c).truncated |= range.z;
        let first = range.x;
        let last = range.y;
        var k = first;
        for (; k < last && !blocked; k += TRI_UNROLL) {
            blocked = grid_test_any(ray, k, t_min, t_max, &mailbox, c);
            if TRI_UNROLL == 4u {
                if !blocked && k + 1u < last {
                    blocked = grid_test_any(ray, k + 1u, t_min, t_max, &mailbox, c);
                }
                if !blocked && k + 2u < last {
                    blocked = grid_test_any(ray, k + 2u, t_min, t_max, &mailbox, c);
                }
                if !blocked && k + 3u < last {
                    blocked = grid_test_any(ray, k + 3u, t_min, t_max, &mailbox, c);
                }
            }
        }
        (*c).truncated |= u32(k < last && !blocked);
        walking = !blocked && grid_walk_advance(&w, ray);
    }
    (*c).truncated |= u32(walking && i < grid_max_visits());
    return blocked;
}
