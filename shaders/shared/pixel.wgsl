// One pixel's work as a resumable state machine: twin of CpuTracer::render_tile's work on one
// pixel (each camera sample traced to its closest hit, shaded with a shadow ray per light and
// area-light sample, added to the pixel). Its state lives in `states` between dispatches: each
// advance dispatch loads it, runs it until it is parked (below) or has spent band.budget loop
// iterations, all loops together, and stores it back; the host repeats advance dispatches until
// no pixel of the band is live (band_args.wgsl). So no invocation comes near llvmpipe's cap of
// 65535 loop iterations (LP_MAX_TGSI_LOOP_ITERATIONS), however much work a pixel needs.
//
// The loops nest as the CPU's do (samples, then the walk, then the lights with a walk each)
// rather than as one flat switch over the phases: llvmpipe runs the body of an `if` (masked)
// for its whole SIMD group as soon as one lane takes it (Mesa 25 skips it when none does:
// docs/gpu.md), and leaves a loop once no lane is left in it, so a triangle test or a cell step
// runs only the code of the loop it is in.

const PH_GEN: u32 = 0u;
const PH_CLOSEST: u32 = 1u;
const PH_SHADE: u32 = 2u;
const PH_LIGHTS: u32 = 3u;
const PH_SHADOW: u32 = 4u;
const PH_LB: u32 = 5u;
const PH_FINISH: u32 = 6u;
const PH_DONE: u32 = 7u;

// What the pipeline runs. 0 (the default kernel): everything, every sample. 1 (the timed trace
// kernel): one sample's camera rays, each parked at PH_SHADE once its closest hit is known.
// 2 (the timed shade kernel): their shading, each parked at the next PH_GEN.
override STAGE: u32 = 0u;

// The band pixel invocation `lid` of 8 x 8 workgroup `wg` advances: each run of eight
// consecutive invocations (one SIMD group on lavapipe, whose lanes step together) covers a 4 x 2
// tile rather than a row of 8, as the CPU's packets do, so its rays stay closer together.
fn pixel_of_invocation(wg: vec3<u32>, lid: u32) -> vec2<u32> {
    let x = (lid & 3u) | ((lid >> 1u) & 4u);
    let y = ((lid >> 2u) & 1u) | ((lid >> 3u) & 6u);
    return vec2<u32>(8u * wg.x + x, 8u * wg.y + y);
}

// pixel_advance's answers.
const PIXEL_IDLE: u32 = 0u;
const PIXEL_LIVE: u32 = 1u;
const PIXEL_FINISHED: u32 = 2u;

// GpuRayState.flags.
const STATE_ALIVE: u32 = 1u;
const STATE_BEHIND: u32 = 2u;
const STATE_FOUND: u32 = 4u;
const STATE_BLOCKED: u32 = 8u;
const STATE_SEARCHING: u32 = 16u;
// TWO_LEVEL: the outer (top-level) walk's flags, a sub-grid being walked, the visited top
// cell's sub-grid walked.
const STATE_OUTER_ALIVE: u32 = 32u;
const STATE_OUTER_BEHIND: u32 = 64u;
const STATE_IN_LEAF: u32 = 128u;
const STATE_DESCENDED: u32 = 256u;

// GpuRayState unpacked: PH_GEN starts camera sample `slot`; PH_CLOSEST walks its ray (origin,
// dir) to the closest hit (search.best, kept through the shading); PH_SHADE sets up the shading
// at it; PH_LIGHTS takes light (then area sample) `light`; PH_SHADOW and PH_LB walk its shadow
// ray through the grid or the light buffer; PH_FINISH adds the sample to the pixel.
struct PixelWork {
    phase: u32,
    slot: u32,
    light: u32,
    origin: vec3<f32>,
    dir: vec3<f32>,
    t_max: f32,
    search: GridSearch,
    lb: LightBufferSearch,
    p: vec3<f32>,
    ng: vec3<f32>,
    n: vec3<f32>,
    base_color: vec3<f32>,
    color: vec3<f32>,
    reaching: f32,
    possible: f32,
    contribution: vec3<f32>,
    weight: f32,
    // HAS_GLOSSY: towards the viewer, and the point's GGX alpha (0: Lambertian) and metallic,
    // stored in the w of p, ng, n, base_color and color.
    view: vec3<f32>,
    alpha: f32,
    metallic: f32,
}

fn pixel_flag(flags: u32, bit: u32) -> bool {
    return (flags & bit) != 0u;
}

fn pixel_load(index: u32) -> PixelWork {
    let r = states[index];
    let f = r.flags;
    let walk = GridWalk(
        bitcast<vec3<i32>>(r.cell.xyz),
        bitcast<vec3<i32>>(r.step.xyz),
        r.next.xyz,
        r.dir.w,
        pixel_flag(f, STATE_ALIVE),
        bitcast<vec3<i32>>(r.visit.xyz),
        r.cell.w,
        pixel_flag(f, STATE_BEHIND),
        r.next.w,
        r.step.w,
        r.visit.w,
    );
    var outer: GridWalk;
    if TWO_LEVEL {
        outer = GridWalk(
            bitcast<vec3<i32>>(r.outer_cell.xyz),
            bitcast<vec3<i32>>(r.outer_step.xyz),
            r.outer_next.xyz,
            r.outer_exit.x,
            pixel_flag(f, STATE_OUTER_ALIVE),
            bitcast<vec3<i32>>(r.outer_visit.xyz),
            r.outer_cell.w,
            pixel_flag(f, STATE_OUTER_BEHIND),
            r.outer_next.w,
            r.outer_step.w,
            r.outer_visit.w,
        );
    }
    let best = GridHit(r.best_t, r.best_prim, r.best_u, r.best_v, pixel_flag(f, STATE_FOUND));
    let search = GridSearch(
        walk,
        r.k,
        r.last,
        best,
        pixel_flag(f, STATE_BLOCKED),
        pixel_flag(f, STATE_SEARCHING),
        outer,
        pixel_flag(f, STATE_IN_LEAF),
        pixel_flag(f, STATE_DESCENDED),
    );
    return PixelWork(
        r.phase,
        r.slot,
        r.light,
        r.origin.xyz,
        r.dir.xyz,
        r.origin.w,
        search,
        LightBufferSearch(r.lb_cell, r.lb_bound, r.lb_cached),
        r.p.xyz,
        r.ng.xyz,
        r.n.xyz,
        r.base_color.xyz,
        r.color.xyz,
        r.reaching,
        r.possible,
        r.contribution.xyz,
        r.weight,
        vec3<f32>(r.p.w, r.ng.w, r.n.w),
        r.base_color.w,
        r.color.w,
    );
}

// Stores the state, and the mailbox where MAILBOX carries one.
fn pixel_store(index: u32, s: PixelWork, m: MailboxSlots) {
    let w = s.search.walk;
    let b = s.search.best;
    var f = select(0u, STATE_ALIVE, w.alive) | select(0u, STATE_BEHIND, w.behind);
    f |= select(0u, STATE_FOUND, b.found) | select(0u, STATE_BLOCKED, s.search.blocked);
    f |= select(0u, STATE_SEARCHING, s.search.searching);
    let o = s.search.outer;
    if TWO_LEVEL {
        f |= select(0u, STATE_OUTER_ALIVE, o.alive) | select(0u, STATE_OUTER_BEHIND, o.behind);
        f |= select(0u, STATE_IN_LEAF, s.search.in_leaf) | select(0u, STATE_DESCENDED, s.search.descended);
    }
    var mailbox: array<vec4<u32>, 4>;
    if MAILBOX {
        mailbox[0] = vec4<u32>(m[0], m[1], m[2], m[3]);
        mailbox[1] = vec4<u32>(m[4], m[5], m[6], m[7]);
        mailbox[2] = vec4<u32>(m[8], m[9], m[10], m[11]);
        mailbox[3] = vec4<u32>(m[12], m[13], m[14], m[15]);
    }
    states[index] = GpuRayState(
        vec4<f32>(s.origin, s.t_max),
        vec4<f32>(s.dir, w.t_exit),
        vec4<f32>(w.next, w.confirm_below),
        vec4<u32>(bitcast<vec3<u32>>(w.cell), w.pending),
        vec4<u32>(bitcast<vec3<u32>>(w.step), w.steps),
        vec4<u32>(bitcast<vec3<u32>>(w.visit), w.axis),
        b.t,
        b.prim,
        b.u,
        b.v,
        s.search.k,
        s.search.last,
        f,
        s.phase,
        s.slot,
        s.light,
        s.lb.cell,
        s.lb.bound,
        s.lb.cached,
        s.reaching,
        s.possible,
        s.weight,
        vec4<f32>(s.p, select(0.0, s.view.x, HAS_GLOSSY)),
        vec4<f32>(s.ng, select(0.0, s.view.y, HAS_GLOSSY)),
        vec4<f32>(s.n, select(0.0, s.view.z, HAS_GLOSSY)),
        vec4<f32>(s.base_color, select(0.0, s.alpha, HAS_GLOSSY)),
        vec4<f32>(s.color, select(0.0, s.metallic, HAS_GLOSSY)),
        vec4<f32>(s.contribution, 0.0),
        mailbox,
        vec4<f32>(o.next, o.confirm_below),
        vec4<u32>(bitcast<vec3<u32>>(o.cell), o.pending),
        vec4<u32>(bitcast<vec3<u32>>(o.step), o.steps),
        vec4<u32>(bitcast<vec3<u32>>(o.visit), o.axis),
        vec4<f32>(o.t_exit, 0.0, 0.0, 0.0),
    );
}

// A pixel parked at PH_SHADE (every pixel between the timed trace and shade kernels) needs
// only what shading_begin reads: the camera ray's direction and its closest hit, 11 words
// instead of GpuRayState's 80, mailbox included (llvmpipe scatters storage writes one lane at a
// time). The mailbox is not carried: every shadow ray starts a fresh one.
fn pixel_store_hit(index: u32, s: PixelWork) {
    let b = s.search.best;
    states[index].dir = vec4<f32>(s.dir, 0.0);
    states[index].best_t = b.t;
    states[index].best_prim = b.prim;
    states[index].best_u = b.u;
    states[index].best_v = b.v;
    states[index].flags = select(0u, STATE_FOUND, b.found);
    states[index].phase = s.phase;
    states[index].slot = s.slot;
}

// pixel_store_hit's words back; shading_begin sets up the rest of the state anew.
fn pixel_load_hit(index: u32) -> PixelWork {
    var s: PixelWork;
    s.phase = PH_SHADE;
    s.slot = states[index].slot;
    s.dir = states[index].dir.xyz;
    let found = pixel_flag(states[index].flags, STATE_FOUND);
    s.search.best = GridHit(states[index].best_t, states[index].best_prim, states[index].best_u, states[index].best_v, found);
    return s;
}

// The camera sample of `slot`: the centre ray first when the render wants it (the AOVs, or
// the color at spp 1), then the jittered samples 0 .. spp in order.
fn pixel_sample(slot: u32) -> u32 {
    if camera.want_centre == 0u {
        return slot;
    }
    if slot == 0u {
        return CENTRE;
    }
    return slot - 1u;
}

// Whether a pixel in `phase` waits for another kernel (or is done): it is not live.
fn pixel_parked(phase: u32) -> bool {
    var waits = PH_DONE;
    if STAGE == 1u {
        waits = PH_SHADE;
    } else if STAGE == 2u {
        waits = PH_GEN;
    }
    return phase == PH_DONE || phase == waits;
}

// A pixel before its first sample: no color, no hit, no counts.
fn pixel_fresh() -> GpuPixel {
    return GpuPixel(vec4<f32>(0.0), NEVER, NO_PRIM, 0u, 0u, 0u, 0u, 0u, 0u, 0u, 0u, 0u, 0u, 0u, 0u, 0u, 0u, 0u, 0u, 0u, 0u, 0u, 0u, 0u, 0u, 0u, 0u, 0u, 0u);
}

// The state every pixel of the band starts from. Its pixel starts fresh (pixel_fresh, made in
// the first advance dispatch, which covers every pixel of the band: not written here and read
// back there, 32 words each way), or (band.first = 0) is the host's, whose SKIP_PIXEL ones are
// done already.
fn pixel_init(index: u32) {
    var skip = false;
    if band.first == 0u {
        skip = (pixels[index].truncated & SKIP_PIXEL) != 0u;
    }
    // PH_GEN sets up everything else (pixel_advance reads nothing more before it).
    states[index].phase = select(PH_GEN, PH_DONE, skip);
    states[index].slot = 0u;
}

// The camera ray of sample `slot` at pixel (x, y), started on its closest-hit search.
fn pixel_generate(
    s: ptr<function, PixelWork>,
    x: u32,
    y: u32,
    mailbox: ptr<function, MailboxSlots>,
    spent: ptr<function, u32>,
    c: ptr<function, Counters>,
) {
    let ray = pixel_camera_ray(s, x, y, spent);
    var search = (*s).search;
    search.best = GridHit(NEVER, NO_PRIM, 0.0, 0.0, false);
    grid_search_start(ray, NEVER, &search, mailbox, spent, c);
    (*s).search = search;
    (*s).phase = PH_CLOSEST;
}

// The camera ray of sample `slot` at pixel (x, y), made the pixel's ray.
fn pixel_camera_ray(s: ptr<function, PixelWork>, x: u32, y: u32, spent: ptr<function, u32>) -> Ray {
    *spent += 1u;
    let sample = pixel_sample((*s).slot);
    var o = vec2<f32>(0.5, 0.5);
    var lens = vec2<f32>(0.5, 0.5);
    if sample != CENTRE {
        o = camera_sample_offset(x, y, sample);
        if camera.lens_radius != 0.0 && camera.spp > 1u {
            lens = camera_lens_offset(x, y, sample);
        }
    }
    let ray = camera_lens_ray(f32(x) + o.x, f32(y) + o.y, lens);
    (*s).origin = ray.origin;
    (*s).dir = ray.dir;
    (*s).t_max = NEVER;
    return ray;
}

// Adds the finished sample to the pixel, as render_tile does: the centre ray gives the AOVs
// (and the color at spp 1); a jittered sample adds to the sum the host divides by spp. With
// HAS_RAY_TREE the color is the path's radiance, the AOVs came from its first hit
// (tree_vertex_done).
fn pixel_finish(s: ptr<function, PixelWork>, px: ptr<function, GpuPixel>, tree: GpuTreeState) {
    if HAS_RAY_TREE {
        let c = tree.radiance.xyz;
        if pixel_sample((*s).slot) == CENTRE {
            if camera.spp == 1u {
                (*px).color = vec4<f32>(c, (*px).color.w);
            }
        } else {
            (*px).color = vec4<f32>((*px).color.xyz + c, (*px).color.w);
        }
        (*s).slot += 1u;
        (*s).phase = select(PH_DONE, PH_GEN, (*s).slot < band.samples);
        return;
    }
    let shaded = shading_result(*s);
    let hit = (*s).search.best;
    if pixel_sample((*s).slot) == CENTRE {
        if hit.found {
            (*px).depth = hit.t;
            (*px).prim = hit.prim;
        }
        (*px).color.w = shaded.w;
        if camera.spp == 1u {
            (*px).color = shaded;
        }
    } else {
        (*px).color = vec4<f32>((*px).color.xyz + shaded.xyz, (*px).color.w);
    }
    (*s).slot += 1u;
    (*s).phase = select(PH_DONE, PH_GEN, (*s).slot < band.samples);
}

// With PACKETS, before a dispatch's loop: a pixel about to start a sample traces its camera ray
// with the other lanes doing so (packet.wgsl), and a pixel about to shade a hit sends its
// point-light shadow rays likewise, light by light. Here, outside the loop, that code runs once
// per dispatch; in the loop llvmpipe would run it (masked) on every iteration. A ray the packet
// did not finish within the budget takes its own walk in the loop, as every later sample does.
fn pixel_packets(
    s: ptr<function, PixelWork>,
    x: u32,
    y: u32,
    tree: ptr<function, GpuTreeState>,
    spent: ptr<function, u32>,
    primary: ptr<function, Counters>,
    shadow: ptr<function, Counters>,
    mailbox: ptr<function, MailboxSlots>,
) {
    if STAGE != 2u {
        let camera = (*s).phase == PH_GEN;
        var ray: Ray;
        if camera {
            ray = pixel_camera_ray(s, x, y, spent);
        }
        var best: GridHit;
        let done = packet_closest(ray, NEVER, camera, &best, spent, primary);
        if camera {
            var search = (*s).search;
            search.best = GridHit(NEVER, NO_PRIM, 0.0, 0.0, false);
            if done {
                search.best = best;
                search.searching = false;
                (*s).phase = PH_SHADE;
            } else {
                grid_search_start(ray, NEVER, &search, mailbox, spent, primary);
                (*s).phase = PH_CLOSEST;
            }
            (*s).search = search;
            if HAS_RAY_TREE {
                *tree = tree_start();
            }
        }
    }
    // Light buffers and the ray tree's paths keep their own shadow rays.
    if STAGE == 1u || LIGHT_BUFFER || HAS_RAY_TREE {
        return;
    }
    var shading = (*s).phase == PH_SHADE;
    if shading {
        *spent += 1u;
        var key = 0u;
        if HAS_AREA_LIGHTS {
            key = area_stream_key(x, y, pixel_sample((*s).slot));
        }
        shading_begin(s, tree, key);
        shading = (*s).phase == PH_LIGHTS;
    }
    let lights = select(0u, grid.light_count, HAS_LIGHTS);
    for (var i = 0u; i < lights && packet_vote(shading); i++) {
        let q = shading_light_query(*s, i);
        let wanted = shading && q.wanted;
        let ray = intersect_make_ray((*s).origin, q.dir);
        var blocked = false;
        let done = packet_any(ray, q.t_max, wanted, &blocked, spent, shadow);
        if shading {
            (*s).light = i + 1u;
        }
        if wanted {
            (*s).possible += q.weight;
            if done {
                if !blocked {
                    (*s).color += q.contribution;
                    (*s).reaching += q.weight;
                }
            } else {
                // Its own walk in the loop; the lights after it one at a time.
                shading_start_shadow(s, q.dir, q.t_max, q.contribution, q.weight, i, false, mailbox, spent, shadow);
                shading = false;
            }
        }
    }
}

// Adds one dispatch's counters to the pixel.
fn pixel_count(px: ptr<function, GpuPixel>, primary: Counters, shadow: Counters) {
    (*px).primary_rays += primary.rays;
    (*px).primary_cells += primary.cells;
    (*px).primary_tests += primary.tests;
    (*px).primary_non_finite += primary.non_finite;
    (*px).shadow_rays += shadow.rays;
    (*px).shadow_cells += shadow.cells;
    (*px).shadow_tests += shadow.tests;
    (*px).shadow_non_finite += shadow.non_finite;
    (*px).primary_mailbox_skips += primary.mailbox_skips;
    (*px).shadow_mailbox_skips += shadow.mailbox_skips;
    (*px).light_buffer_empty += shadow.light_buffer_empty;
    (*px).light_buffer_cache_hits += shadow.light_buffer_cache_hits;
    (*px).truncated |= primary.truncated | shadow.truncated;
}

// Runs pixel `index` of the band (image pixel x, y) for at most band.budget loop iterations:
// PIXEL_LIVE when it has work left for this kernel, PIXEL_FINISHED when its last sample ended in
// this dispatch, PIXEL_IDLE when it had nothing to do.
fn pixel_advance(index: u32, x: u32, y: u32) -> u32 {
    let phase = states[index].phase;
    if pixel_parked(phase) {
        return PIXEL_IDLE;
    }
    // A pixel about to start a sample needs only its sample number: every other part of the
    // state is set up anew (most pixels of a scene finish within one dispatch, so this saves
    // them the whole load, and the store below, of GpuRayState).
    var s: PixelWork;
    if phase == PH_GEN {
        s.phase = PH_GEN;
        s.slot = states[index].slot;
    } else if phase == PH_SHADE {
        s = pixel_load_hit(index);
    } else {
        s = pixel_load(index);
    }
    // A fresh pixel (first sample of a band the host did not fill) is made, not read. Never in
    // the shade kernel, which only resumes pixels: a read under a condition costs lavapipe more
    // than a plain one (docs/gpu.md).
    var px: GpuPixel;
    if STAGE != 2u && band.first != 0u && phase == PH_GEN && s.slot == 0u {
        px = pixel_fresh();
    } else {
        px = pixels[index];
    }
    var mailbox = grid_mailbox_new();
    if MAILBOX {
        // PH_GEN starts a fresh mailbox.
        var m = array<vec4<u32>, 4>(vec4<u32>(MAILBOX_EMPTY), vec4<u32>(MAILBOX_EMPTY), vec4<u32>(MAILBOX_EMPTY), vec4<u32>(MAILBOX_EMPTY));
        if phase != PH_GEN && phase != PH_SHADE {
            m = states[index].mailbox;
        }
        mailbox = MailboxSlots(
            m[0].x, m[0].y, m[0].z, m[0].w, m[1].x, m[1].y, m[1].z, m[1].w,
            m[2].x, m[2].y, m[2].z, m[2].w, m[3].x, m[3].y, m[3].z, m[3].w,
        );
    }
    var primary = Counters(0u, 0u, 0u, 0u, 0u, 0u, 0u, 0u);
    var shadow = Counters(0u, 0u, 0u, 0u, 0u, 0u, 0u, 0u);
    // The ray tree's secondary rays (added to the pixel by kind: tree_count), and the path.
    var secondary = Counters(0u, 0u, 0u, 0u, 0u, 0u, 0u, 0u);
    var tree: GpuTreeState;
    if HAS_RAY_TREE {
        tree = tree_load(index);
    }
    var spent = 0u;
    let budget = band.budget;
    var cut = false;
    if PACKETS {
        pixel_packets(&s, x, y, &tree, &spent, &primary, &shadow, &mailbox);
    }
    loop {
        if pixel_parked(s.phase) || spent >= budget {
            break;
        }
        // A secondary ray's closest hit belongs to the shading (the timed shade kernel).
        var secondary_ray = HAS_RAY_TREE && tree.info.x > 0u;
        if STAGE != 2u || secondary_ray {
            if s.phase == PH_GEN {
                pixel_generate(&s, x, y, &mailbox, &spent, &primary);
                if HAS_RAY_TREE {
                    tree = tree_start();
                    secondary_ray = false;
                }
            }
            if s.phase == PH_CLOSEST {
                var search = s.search;
                var c = primary;
                if secondary_ray {
                    c = secondary;
                }
                grid_closest_resume(intersect_make_ray(s.origin, s.dir), &search, &mailbox, &spent, &c);
                if secondary_ray {
                    secondary = c;
                } else {
                    primary = c;
                }
                s.search = search;
                if !search.searching {
                    s.phase = PH_SHADE;
                    if secondary_ray {
                        tree_count(&px, &secondary, tree.info.y & 0xffu);
                    }
                }
            }
        }
        if STAGE != 1u {
            var base_key = 0u;
            if HAS_AREA_LIGHTS || HAS_RAY_TREE {
                base_key = area_stream_key(x, y, pixel_sample(s.slot));
            }
            // The current hit's stream: a glossy split's continuation has its own.
            var key = base_key;
            if HAS_GLOSSY && HAS_RAY_TREE {
                key = tree_key(tree, base_key);
            }
            if s.phase == PH_SHADE {
                spent += 1u;
                shading_begin(&s, &tree, key);
            }
            loop {
                let shading = s.phase == PH_LIGHTS || s.phase == PH_SHADOW || s.phase == PH_LB;
                if !shading || spent >= budget {
                    break;
                }
                if s.phase == PH_LIGHTS {
                    shading_next(&s, key, &mailbox, &spent, &shadow);
                }
                if s.phase == PH_SHADOW {
                    var search = s.search;
                    grid_any_resume(intersect_make_ray(s.origin, s.dir), s.t_max, &search, &mailbox, &spent, &shadow);
                    s.search = search;
                    if !search.searching {
                        shading_shadow_done(&s);
                    }
                }
                if LIGHT_BUFFER {
                    if s.phase == PH_LB {
                        var search = s.search;
                        var lb = s.lb;
                        lb_resume(intersect_make_ray(s.origin, s.dir), s.t_max, &search, &lb, &spent, &shadow);
                        s.search = search;
                        if !search.searching {
                            shading_shadow_done(&s);
                        }
                    }
                }
            }
            let shading = s.phase == PH_LIGHTS || s.phase == PH_SHADOW || s.phase == PH_LB;
            cut = cut || (shading && spent < budget);
            if s.phase == PH_FINISH {
                if HAS_RAY_TREE {
                    tree_vertex_done(&s, &tree, &px, &mailbox, &spent, &secondary, base_key);
                }
                if s.phase == PH_FINISH {
                    pixel_finish(&s, &px, tree);
                }
            }
        }
    }
    cut = cut || !(pixel_parked(s.phase) || spent >= budget);
    primary.truncated |= u32(cut);
    if HAS_RAY_TREE {
        // A secondary ray still searching: what it has cost so far.
        tree_count(&px, &secondary, tree.info.y & 0xffu);
        tree_store(index, tree);
    }
    if COUNTERS {
        pixel_count(&px, primary, shadow);
        pixels[index] = px;
    } else {
        // Only what the image needs: the counter words are neither read nor written.
        pixels[index].color = px.color;
        pixels[index].depth = px.depth;
        pixels[index].prim = px.prim;
        pixels[index].truncated = px.truncated | primary.truncated | shadow.truncated;
    }
    if s.phase == PH_DONE || s.phase == PH_GEN {
        states[index].phase = s.phase;
        states[index].slot = s.slot;
    } else if s.phase == PH_SHADE {
        pixel_store_hit(index, s);
    } else {
        pixel_store(index, s, mailbox);
    }
    if s.phase == PH_DONE {
        return PIXEL_FINISHED;
    }
    return select(PIXEL_LIVE, PIXEL_IDLE, pixel_parked(s.phase));
}
