//! The slice-by-slice walk of a packet over a lattice, and the closest-hit and any-hit searches
//! over the uniform and the two-level grid built on it.

use glam::Vec3;

use super::lanes::{test_group, SimdLevel};
#[cfg(target_arch = "x86_64")]
use super::simd::Avx2;
use super::simd::{Portable, Simd};
use super::{PacketAccel, RayPacket, GROUPS, LANES, MAX_RAYS};
use crate::geometry::CROSSING_SLACK;
use crate::grid::{Hit, Lattice, TraversalCounters, CONFIRM_REACH, CONFIRM_SLACK};

/// No hit yet.
const NONE: u32 = u32::MAX;

/// Per-lane values.
type Lanes = [f32; MAX_RAYS];

/// The search's state across both levels.
struct Search {
    /// Closest hit so far per lane (`t_max` while none), or the any-hit search's `t_max`.
    best_t: Lanes,
    /// How far along each lane a closer hit can still lie (the single-ray walk's reach):
    /// `t_max` while there is no hit, else the hit's distance widened by the confirmation
    /// slack (kept, not recomputed: it changes only with the hit).
    reach: Lanes,
    prim: [u32; MAX_RAYS],
    u: Lanes,
    v: Lanes,
    /// Lanes with a hit so far (closest-hit search).
    hit: u64,
    /// Rays still searching: not yet confirmed (closest hit) or not yet occluded (any hit).
    active: u64,
    /// Which groups of lanes have tested which triangles.
    mailbox: PacketMailbox,
    tests: u64,
    cells: u64,
    top_cells: u64,
    skips: u64,
}

impl Search {
    fn new(p: &RayPacket) -> Search {
        Search {
            best_t: p.t_max,
            reach: p.t_max,
            prim: [NONE; MAX_RAYS],
            u: [0.0; MAX_RAYS],
            v: [0.0; MAX_RAYS],
            hit: 0,
            active: p.all_lanes(),
            mailbox: PacketMailbox::new(),
            tests: 0,
            cells: 0,
            top_cells: 0,
            skips: 0,
        }
    }

    fn finish(self, p: &RayPacket, counters: &mut TraversalCounters) -> Self {
        counters.rays += p.len as u64;
        counters.cells += self.cells;
        counters.top_cells += self.top_cells;
        counters.tests += self.tests;
        counters.mailbox_skips += self.skips;
        self
    }
}

/// The groups of lanes with a bit set in `mask`, in ascending order.
#[inline(always)]
fn groups(mask: u64) -> impl Iterator<Item = usize> {
    set_bits(group_mask(mask))
}

/// The set bits of `m`, lowest first.
#[inline(always)]
fn set_bits(mut m: u8) -> impl Iterator<Item = usize> {
    std::iter::from_fn(move || {
        (m != 0).then(|| {
            let g = m.trailing_zeros() as usize;
            m &= m - 1;
            g
        })
    })
}

/// Which lattice a walk is over: where hits are confirmed (a uniform grid's cells, a two-level
/// grid's top cells; in a sub-grid a lane only stops walking it) and which cells count as top.
#[derive(Clone, Copy, PartialEq)]
enum Level {
    Uniform,
    Top,
    Leaf,
}

/// The lanes that pass through a box, with their parametric intervals `[lo, hi]` inside it.
struct Segments {
    lanes: u64,
    lo: Lanes,
    hi: Lanes,
}

/// Group `g`'s eight bits of the lane mask `mask`.
#[inline(always)]
fn group_bits(mask: u64, g: usize) -> u8 {
    (mask >> (g * LANES)) as u8
}

/// Group `g`'s eight bits placed in a lane mask.
#[inline(always)]
fn lane_bits(bits: u8, g: usize) -> u64 {
    (bits as u64) << (g * LANES)
}

/// The least of eight lanes (`min` semantics: the second operand unless the first is less).
#[inline(always)]
fn least<S: Simd>(x: S::F) -> f32 {
    let mut a = [0.0f32; LANES];
    S::store(x, &mut a);
    a.iter().fold(a[0], |m, &v| if m < v { m } else { v })
}

/// The greatest of eight lanes.
#[inline(always)]
fn greatest<S: Simd>(x: S::F) -> f32 {
    let mut a = [0.0f32; LANES];
    S::store(x, &mut a);
    a.iter().fold(a[0], |m, &v| if m > v { m } else { v })
}

/// `[lo, hi]` widened by the crossing slack of values of magnitude up to `mag`, per lane.
#[inline(always)]
fn widen<S: Simd>(lo: S::F, hi: S::F, mag: S::F) -> (S::F, S::F) {
    let slack = S::splat(CROSSING_SLACK);
    (S::sub(lo, S::mul(slack, S::add(S::abs(lo), mag))), S::add(hi, S::mul(slack, S::add(S::abs(hi), mag))))
}

/// Clips each lane of `lanes` to the box `[min, max]` within `[t_min, reach]`, as
/// [`ray_box`](crate::geometry::ray_box) does.
#[inline(always)]
fn clip<S: Simd>(p: &RayPacket, s: &Search, lanes: u64, min: Vec3, max: Vec3) -> Segments {
    let mut out = Segments { lanes: 0, lo: [0.0; MAX_RAYS], hi: [0.0; MAX_RAYS] };
    let (inf, neg_inf, zero) = (S::splat(f32::INFINITY), S::splat(f32::NEG_INFINITY), S::splat(0.0));
    for g in groups(lanes) {
        let base = g * LANES;
        let (mut t0, mut t1) = (S::load(&p.t_min[base..]), S::load(&s.reach[base..]));
        for a in 0..3 {
            let (o, inv) = (S::load(&p.origin[a][base..]), S::load(&p.inv_dir[a][base..]));
            let (lo, hi) = (S::splat(min[a]), S::splat(max[a]));
            let (n, f) = (S::mul(S::sub(lo, o), inv), S::mul(S::sub(hi, o), inv));
            // A ray parallel to the slab is inside it everywhere or nowhere.
            let parallel = S::eq(inv, zero);
            let inside_slab = S::select(S::and(S::le(lo, o), S::le(o, hi)), inf, neg_inf);
            let near = S::select(parallel, neg_inf, S::min(n, f));
            let far = S::select(parallel, inside_slab, S::max(n, f));
            t0 = S::max(t0, near);
            t1 = S::min(t1, far);
        }
        S::store(t0, &mut out.lo[base..]);
        S::store(t1, &mut out.hi[base..]);
        let inside = S::le(S::mul(t0, S::splat(1.0 - CROSSING_SLACK)), t1);
        out.lanes |= lane_bits(S::bits(inside), g);
    }
    out.lanes &= lanes;
    out
}

/// Columns of a slice's rectangle whose lane masks are kept (wider rectangles recompute the
/// rest per row).
const COLUMNS: usize = 32;

/// Each lane's widened extent in the two axes across a slice.
struct LaneExtents {
    u_lo: Lanes,
    u_hi: Lanes,
    v_lo: Lanes,
    v_hi: Lanes,
}

/// The lanes of `lanes` whose extent `[lo, hi]` on `axis` reaches cell `i` of `lattice`: meets
/// the closed interval between its planes, the outermost cells reaching on to infinity (as
/// [`Lattice::cell_range`] clamps).
#[inline(always)]
fn lanes_reaching<S: Simd>(lattice: &Lattice, axis: usize, i: u32, lo: &Lanes, hi: &Lanes, lanes: u64) -> u64 {
    let a = S::splat(if i == 0 { f32::NEG_INFINITY } else { lattice.plane(axis, i) });
    let b = S::splat(if i + 1 == lattice.dims[axis] { f32::INFINITY } else { lattice.plane(axis, i + 1) });
    let mut out = 0u64;
    for g in groups(lanes) {
        let base = g * LANES;
        let reaches = S::and(S::le(S::load(&lo[base..]), b), S::le(a, S::load(&hi[base..])));
        out |= lane_bits(S::bits(reaches), g);
    }
    out & lanes
}

/// Walks `lattice` slice by slice along axis `K` (the packet's dominant axis) with the
/// `segments` of the lanes inside its box, calling `visit(search, cell, lanes)` for every cell of
/// each slice's rectangle that some lane reaches, `lanes` being the active lanes whose segments
/// in the slice (widened against rounding) reach the cell. After each slice a lane whose hit
/// lies before the slice's far plane (less the confirmation slack) leaves this walk, and above
/// the leaf level also the search: nothing it has not met can be closer.
#[inline(always)]
fn walk_lattice<S: Simd, const U: usize, const V: usize, const K: usize>(
    lattice: &Lattice,
    p: &RayPacket,
    s: &mut Search,
    segments: &Segments,
    level: Level,
    mut visit: impl FnMut(&mut Search, usize, u64),
) {
    let (mut lanes, lo, hi) = (segments.lanes, &segments.lo, &segments.hi);
    if lanes == 0 {
        return;
    }
    // Magnitudes of the origins, for the rounding slack of positions; the segments' extent
    // along K.
    let mut mag = [S::splat(0.0); 3];
    let (mut k_lo, mut k_hi) = (S::splat(f32::INFINITY), S::splat(f32::NEG_INFINITY));
    for g in groups(lanes) {
        let base = g * LANES;
        let live = S::from_bits(group_bits(lanes, g));
        for (a, m) in mag.iter_mut().enumerate() {
            *m = S::select(live, S::max(S::abs(S::load(&p.origin[a][base..])), *m), *m);
        }
        let (o, d) = (S::load(&p.origin[K][base..]), S::load(&p.dir[K][base..]));
        let a = S::add(o, S::mul(d, S::load(&lo[base..])));
        let b = S::add(o, S::mul(d, S::load(&hi[base..])));
        k_lo = S::select(live, S::min(S::min(a, b), k_lo), k_lo);
        k_hi = S::select(live, S::max(S::max(a, b), k_hi), k_hi);
    }
    let mag = [greatest::<S>(mag[0]), greatest::<S>(mag[1]), greatest::<S>(mag[2])];
    let (k_lo, k_hi) = (least::<S>(k_lo), greatest::<S>(k_hi));
    let (k_lo, k_hi) = (k_lo - CROSSING_SLACK * (k_lo.abs() + mag[K]), k_hi + CROSSING_SLACK * (k_hi.abs() + mag[K]));
    let (first, last) = lattice.cell_range(K, k_lo, k_hi);
    let forward = p.dir[K][lanes.trailing_zeros() as usize] > 0.0;
    let (nu, nv) = (lattice.dims[U] as usize, lattice.dims[V] as usize);
    let stride = |axis: usize| match axis {
        0 => 1,
        1 => lattice.dims[0] as usize,
        _ => lattice.dims[0] as usize * lattice.dims[1] as usize,
    };
    let (su, sv, sk) = (stride(U), stride(V), stride(K));
    let mut ext =
        LaneExtents { u_lo: [0.0; MAX_RAYS], u_hi: [0.0; MAX_RAYS], v_lo: [0.0; MAX_RAYS], v_hi: [0.0; MAX_RAYS] };
    let mut far_t = [0.0f32; MAX_RAYS];
    let slack = S::splat(CROSSING_SLACK);
    let (mag_u, mag_v) = (S::splat(mag[U]), S::splat(mag[V]));
    for n in 0..=(last - first) {
        let slice = if forward { first + n } else { last - n };
        lanes &= s.active;
        if lanes == 0 {
            return;
        }
        let (near_plane, far_plane) = if forward {
            (lattice.plane(K, slice), lattice.plane(K, slice + 1))
        } else {
            (lattice.plane(K, slice + 1), lattice.plane(K, slice))
        };
        let (near_plane, far_plane) = (S::splat(near_plane), S::splat(far_plane));
        // Each lane's own widened extent in U and V within the slice: a cell of the slice's
        // rectangle is visited by the lanes whose extents reach it, not by the whole packet.
        let (mut u_lo, mut u_hi) = (S::splat(f32::INFINITY), S::splat(f32::NEG_INFINITY));
        let (mut v_lo, mut v_hi) = (S::splat(f32::INFINITY), S::splat(f32::NEG_INFINITY));
        let mut in_slice = 0u64;
        for g in groups(lanes) {
            let base = g * LANES;
            let (o, inv) = (S::load(&p.origin[K][base..]), S::load(&p.inv_dir[K][base..]));
            let t_near = S::mul(S::sub(near_plane, o), inv);
            let t_far = S::mul(S::sub(far_plane, o), inv);
            S::store(t_far, &mut far_t[base..]);
            let a = S::max(S::load(&lo[base..]), S::sub(t_near, S::mul(slack, S::abs(t_near))));
            let b = S::min(
                S::min(S::load(&hi[base..]), S::load(&s.reach[base..])),
                S::add(t_far, S::mul(slack, S::abs(t_far))),
            );
            let passes = S::and(S::le(a, b), S::from_bits(group_bits(lanes, g)));
            let (ou, du) = (S::load(&p.origin[U][base..]), S::load(&p.dir[U][base..]));
            let (ov, dv) = (S::load(&p.origin[V][base..]), S::load(&p.dir[V][base..]));
            let (ua, ub) = (S::add(ou, S::mul(du, a)), S::add(ou, S::mul(du, b)));
            let (va, vb) = (S::add(ov, S::mul(dv, a)), S::add(ov, S::mul(dv, b)));
            let (ul, uh) = widen::<S>(S::min(ua, ub), S::max(ua, ub), mag_u);
            let (vl, vh) = widen::<S>(S::min(va, vb), S::max(va, vb), mag_v);
            S::store(ul, &mut ext.u_lo[base..]);
            S::store(uh, &mut ext.u_hi[base..]);
            S::store(vl, &mut ext.v_lo[base..]);
            S::store(vh, &mut ext.v_hi[base..]);
            u_lo = S::select(passes, S::min(ul, u_lo), u_lo);
            u_hi = S::select(passes, S::max(uh, u_hi), u_hi);
            v_lo = S::select(passes, S::min(vl, v_lo), v_lo);
            v_hi = S::select(passes, S::max(vh, v_hi), v_hi);
            in_slice |= lane_bits(S::bits(passes), g);
        }
        if in_slice != 0 {
            let (u0, u1) = lattice.cell_range(U, least::<S>(u_lo), greatest::<S>(u_hi));
            let (v0, v1) = lattice.cell_range(V, least::<S>(v_lo), greatest::<S>(v_hi));
            debug_assert!(u1 < nu as u32 && v1 < nv as u32);
            // The lanes reaching each column of the rectangle (the first COLUMNS of them kept).
            // (A rectangle one cell wide or high needs no masks on that axis: every lane in
            // the slice reaches its one column or row.)
            let column = |u: u32| {
                if u0 == u1 {
                    in_slice
                } else {
                    lanes_reaching::<S>(lattice, U, u, &ext.u_lo, &ext.u_hi, in_slice)
                }
            };
            let mut columns = [0u64; COLUMNS];
            for (u, c) in (u0..=u1).zip(columns.iter_mut()) {
                *c = column(u);
            }
            let base = slice as usize * sk;
            for v in v0..=v1 {
                let row = if v0 == v1 {
                    in_slice
                } else {
                    lanes_reaching::<S>(lattice, V, v, &ext.v_lo, &ext.v_hi, in_slice)
                };
                if row == 0 {
                    continue;
                }
                for u in u0..=u1 {
                    let k = (u - u0) as usize;
                    let cell_lanes = row & if k < COLUMNS { columns[k] } else { column(u) } & s.active;
                    if cell_lanes == 0 {
                        continue;
                    }
                    s.cells += cell_lanes.count_ones() as u64;
                    if level == Level::Top {
                        s.top_cells += cell_lanes.count_ones() as u64;
                    }
                    visit(s, base + v as usize * sv + u as usize * su, cell_lanes);
                }
            }
        }
        // A hit before the slice's far plane cannot be beaten by a cell beyond it.
        let keep = S::splat(1.0 - CONFIRM_SLACK);
        for g in groups(lanes & s.hit) {
            let base = g * LANES;
            let bound = S::mul(S::min(S::load(&far_t[base..]), S::load(&hi[base..])), keep);
            let done = lane_bits(S::bits(S::le(S::load(&s.best_t[base..]), bound)), g) & lanes & s.hit;
            lanes &= !done;
            if level != Level::Leaf {
                s.active &= !done;
            }
        }
    }
}

/// Tests the triangles `ids` against the lanes of `lanes`: each group of lanes that has one
/// tests all its active lanes (eight at once), unless the mailbox says it already has.
#[inline(always)]
fn test_ids<S: Simd, const KX: usize, const KY: usize, const KZ: usize, const ANY: bool>(
    triangles: &[[Vec3; 3]],
    ids: &[u32],
    p: &RayPacket,
    s: &mut Search,
    lanes: u64,
) {
    let (mut t, mut u, mut v) = ([0.0f32; LANES], [0.0f32; LANES], [0.0f32; LANES]);
    for &id in ids {
        let lanes = lanes & s.active;
        if lanes == 0 {
            return;
        }
        let wanted = group_mask(lanes);
        let fresh = s.mailbox.claim(id, wanted);
        if fresh != wanted {
            s.skips += (lanes & lanes_of(wanted & !fresh)).count_ones() as u64;
        }
        let tri = &triangles[id as usize];
        for g in set_bits(fresh) {
            let shift = g * LANES;
            let group = ((s.active >> shift) & 0xff) as u8;
            s.tests += group.count_ones() as u64;
            let hits =
                test_group::<S, KX, KY, KZ>(p, g, tri, &s.best_t[shift..shift + LANES], &mut t, &mut u, &mut v) & group;
            if hits == 0 {
                continue;
            }
            if ANY {
                s.active &= !((hits as u64) << shift);
                // Which triangle blocked each lane: the next block's first guesses.
                for i in set_bits(hits) {
                    s.prim[shift + i] = id;
                }
                continue;
            }
            for i in 0..LANES {
                let l = shift + i;
                let better = hits >> i & 1 == 1 && (t[i] < s.best_t[l] || id < s.prim[l]);
                if better {
                    s.best_t[l] = t[i];
                    s.hit |= 1u64 << l;
                    s.reach[l] = (t[i] * CONFIRM_REACH).min(p.t_max[l]);
                    s.prim[l] = id;
                    s.u[l] = u[i];
                    s.v[l] = v[i];
                }
            }
        }
    }
}

/// Bit `g` set for every group of lanes with a lane in `lanes`: each byte folded onto its
/// lowest bit, then the eight bits gathered into the top byte by one multiplication.
#[inline(always)]
fn group_mask(lanes: u64) -> u8 {
    const _: () = assert!(GROUPS == 8 && LANES == 8);
    let mut m = lanes | (lanes >> 4);
    m |= m >> 2;
    m |= m >> 1;
    ((m & 0x0101_0101_0101_0101).wrapping_mul(0x0102_0408_1020_4080) >> 56) as u8
}

/// Every lane of the groups in `groups`.
#[inline(always)]
fn lanes_of(groups: u8) -> u64 {
    let mut m = 0u64;
    for g in 0..GROUPS {
        if groups >> g & 1 == 1 {
            m |= 0xff << (g * LANES);
        }
    }
    m
}

/// The packet's mailbox (the lecture's per-ray hash table, one per packet): for each triangle
/// recently met, the groups of lanes that have tested it (each for all its active lanes, and a
/// lane only ever leaves the active set). An evicted entry costs a repeated test, never a
/// missed one.
pub(super) struct PacketMailbox {
    ids: [u32; MAILBOX_SLOTS],
    groups: [u8; MAILBOX_SLOTS],
}

/// Slots of the packet mailbox (a power of two).
const MAILBOX_SLOTS: usize = 64;

impl PacketMailbox {
    fn new() -> PacketMailbox {
        PacketMailbox { ids: [u32::MAX; MAILBOX_SLOTS], groups: [0; MAILBOX_SLOTS] }
    }

    /// Of the groups `wanted`, those that have not tested triangle `id` yet; records them as
    /// having tested it.
    #[inline(always)]
    fn claim(&mut self, id: u32, wanted: u8) -> u8 {
        let slot = (id.wrapping_mul(0x9E37_79B9) >> (32 - MAILBOX_SLOTS.trailing_zeros())) as usize;
        if self.ids[slot] != id {
            self.ids[slot] = id;
            self.groups[slot] = 0;
        }
        let fresh = wanted & !self.groups[slot];
        self.groups[slot] |= fresh;
        fresh
    }
}

/// The search over either structure, for one axis frame.
#[inline(always)]
fn search<S: Simd, const KX: usize, const KY: usize, const KZ: usize, const ANY: bool>(
    accel: &PacketAccel,
    triangles: &[[Vec3; 3]],
    p: &RayPacket,
    guesses: &[u32],
) -> Search {
    let mut s = Search::new(p);
    // The any-hit search tries its guessed occluders first (any triangle on the ray answers
    // it, so the answer is the same); the mailbox keeps the walk from testing them again.
    if ANY && !guesses.is_empty() {
        let all = s.active;
        test_ids::<S, KX, KY, KZ, ANY>(triangles, guesses, p, &mut s, all);
        if s.active == 0 {
            return s;
        }
    }
    match accel {
        PacketAccel::Grid(grid) => {
            let lattice = grid.lattice();
            let segments = clip::<S>(p, &s, s.active, lattice.bounds.min, lattice.bounds.max);
            walk_lattice::<S, KX, KY, KZ>(
                &lattice,
                p,
                &mut s,
                &segments,
                Level::Uniform,
                #[inline(always)]
                |s, cell, lanes| {
                    test_ids::<S, KX, KY, KZ, ANY>(triangles, grid.cell(cell), p, s, lanes);
                },
            );
        }
        PacketAccel::TwoLevel(grid) => {
            let top = &grid.top;
            let segments = clip::<S>(p, &s, s.active, top.bounds.min, top.bounds.max);
            walk_lattice::<S, KX, KY, KZ>(
                top,
                p,
                &mut s,
                &segments,
                Level::Top,
                #[inline(always)]
                |s, top_cell, lanes| {
                    let sub = &grid.sub_grids[top_cell];
                    if sub.is_empty() {
                        return;
                    }
                    // The top cell's own triangles, for every ray reaching the cell (they need not
                    // lie in the sub-grid's box); then the sub-grid, for the rays through its box.
                    test_ids::<S, KX, KY, KZ, ANY>(triangles, grid.big(sub), p, s, lanes);
                    if sub.has_leaves() {
                        let segments = clip::<S>(p, s, lanes & s.active, Vec3::from(sub.min), Vec3::from(sub.max));
                        let first = sub.first_cell as usize;
                        walk_lattice::<S, KX, KY, KZ>(
                            &sub.lattice(),
                            p,
                            s,
                            &segments,
                            Level::Leaf,
                            #[inline(always)]
                            |s, cell, lanes| {
                                test_ids::<S, KX, KY, KZ, ANY>(triangles, grid.leaf(first + cell), p, s, lanes);
                            },
                        );
                    }
                },
            );
        }
    }
    s
}

/// [`search`] for the packet's axis frame.
#[inline(always)]
fn search_frame<S: Simd, const ANY: bool>(
    accel: &PacketAccel,
    triangles: &[[Vec3; 3]],
    p: &RayPacket,
    guesses: &[u32],
) -> Search {
    match p.axes {
        [1, 2, 0] => search::<S, 1, 2, 0, ANY>(accel, triangles, p, guesses),
        [2, 1, 0] => search::<S, 2, 1, 0, ANY>(accel, triangles, p, guesses),
        [2, 0, 1] => search::<S, 2, 0, 1, ANY>(accel, triangles, p, guesses),
        [0, 2, 1] => search::<S, 0, 2, 1, ANY>(accel, triangles, p, guesses),
        [0, 1, 2] => search::<S, 0, 1, 2, ANY>(accel, triangles, p, guesses),
        _ => search::<S, 1, 0, 2, ANY>(accel, triangles, p, guesses),
    }
}

/// [`search_frame`] on AVX2 registers, compiled for AVX2: every loop inlined into it runs
/// eight lanes a register.
///
/// # Safety
/// The CPU must support AVX2 ([`simd_level`](super::simd_level) says so).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn search_avx2<const ANY: bool>(
    accel: &PacketAccel,
    triangles: &[[Vec3; 3]],
    p: &RayPacket,
    guesses: &[u32],
) -> Search {
    search_frame::<Avx2, ANY>(accel, triangles, p, guesses)
}

/// [`search_frame`] on `level` (AVX2 only where the CPU has it; else the portable build).
fn run<const ANY: bool>(
    level: SimdLevel,
    accel: &PacketAccel,
    triangles: &[[Vec3; 3]],
    p: &RayPacket,
    guesses: &[u32],
) -> Search {
    #[cfg(target_arch = "x86_64")]
    if level == SimdLevel::Avx2 && super::simd_level() == SimdLevel::Avx2 {
        // SAFETY: AVX2 was detected on this CPU just above.
        return unsafe { search_avx2::<ANY>(accel, triangles, p, guesses) };
    }
    let _ = level;
    search_frame::<Portable, ANY>(accel, triangles, p, guesses)
}

/// Closest hits of a packet (see [`PacketAccel::closest_hits`]).
pub(super) fn closest_hits(
    level: SimdLevel,
    accel: &PacketAccel,
    triangles: &[[Vec3; 3]],
    p: &RayPacket,
    counters: &mut TraversalCounters,
) -> [Option<Hit>; MAX_RAYS] {
    let s = run::<false>(level, accel, triangles, p, &[]).finish(p, counters);
    std::array::from_fn(|l| {
        (p.lanes >> l & 1 == 1 && s.prim[l] != NONE).then(|| Hit {
            t: s.best_t[l],
            prim: s.prim[l],
            u: s.u[l],
            v: s.v[l],
        })
    })
}

/// Occlusion of a packet's rays, its guessed occluders tried first (see
/// [`PacketAccel::occluded_guessing`]).
pub(super) fn occluded(
    level: SimdLevel,
    accel: &PacketAccel,
    triangles: &[[Vec3; 3]],
    p: &RayPacket,
    guesses: &[u32],
    counters: &mut TraversalCounters,
) -> Occlusion {
    let s = run::<true>(level, accel, triangles, p, guesses).finish(p, counters);
    let blocked = !s.active & p.all_lanes();
    Occlusion { blocked, by: s.prim }
}

/// Which rays of a packet are blocked, and by what.
#[derive(Clone, Copy, Debug)]
pub struct Occlusion {
    /// Bit `l` set when ray `l` is blocked.
    pub blocked: u64,
    /// For each blocked ray, a triangle that blocks it (the first it met); other lanes hold
    /// `u32::MAX`.
    pub by: [u32; MAX_RAYS],
}
