// The light buffer (Haines and Greenberg): twin of src/light_buffer/mod.rs, resumable like
// grid.wgsl. A shadow ray looks up the cell of its direction from the light and tests only that
// cell's list, nearest first,
// stopping at the first occluder or once the list lies beyond the shaded point. LIGHT_BUFFER =
// false compiles it away (shadow rays walk the grid); LIGHT_BUFFER_CACHE tries the cell's last
// occluder first (the on-demand variant).
override LIGHT_BUFFER: bool = false;
override LIGHT_BUFFER_CACHE: bool = false;

// light_buffer::KEY_SLACK: relative slack on the early-exit bound.
const LB_KEY_SLACK: f32 = 1e-5;

struct LightBufferCell {
    cell: u32,
    // Keys above this lie beyond the ray's origin, seen from the light.
    bound: f32,
}

// Twin of layout::GpuLightFrame: 16 words per light.
fn lb_frame(light: u32) -> GpuLightFrame {
    let w = grid.lb_frames_base + 16u * light;
    let tail = scene_vec4(w + 12u);
    return GpuLightFrame(
        scene_vec4f(w),
        scene_vec4f(w + 4u),
        scene_vec4f(w + 8u),
        tail.x,
        tail.y,
        bitcast<f32>(tail.z),
        bitcast<f32>(tail.w),
    );
}

// project::face_cell: cell of face coordinate x in [-1, 1] on a face of r cells.
fn lb_face_cell(x: f32, r: u32) -> u32 {
    let c = floor((x + 1.0) * 0.5 * f32(r));
    // Clamped as a float first: out-of-range float-to-int conversion is not portable.
    return u32(clamp(c, 0.0, f32(r - 1u)));
}

// project::cube_cell: the cell index within one light's cube of direction d (from the light);
// axis ties go to x, then y; d = 0 maps to face 0's corner cell.
fn lb_cube_cell(d: vec3<f32>, r: u32) -> u32 {
    let a = abs(d);
    var axis = 2u;
    if a.x >= a.y && a.x >= a.z {
        axis = 0u;
    } else if a.y >= a.z {
        axis = 1u;
    }
    let m = a[axis];
    if m == 0.0 {
        return 0u;
    }
    let face = axis * 2u + u32(!(d[axis] >= 0.0));
    let i = lb_face_cell(d[(axis + 1u) % 3u] / m, r);
    let j = lb_face_cell(d[(axis + 2u) % 3u] / m, r);
    return (face * r + j) * r + i;
}

// LightBuffer::lookup, parallel case: cell of coordinate x on one axis of the grid.
fn lb_parallel_cell(x: f32, m: f32, s: f32, r: u32) -> u32 {
    let c = max(floor((x - m) * s), 0.0);
    return u32(min(c, f32(r - 1u)));
}

// LightBuffer::lookup: the cell a shadow ray from `origin` reads for `light`, and its bound.
fn lb_lookup(light: u32, origin: vec3<f32>) -> LightBufferCell {
    let frame = lb_frame(light);
    let r = grid.lb_resolution;
    if frame.kind == 0u {
        let d = origin - frame.origin.xyz;
        let dist = sqrt(vec_dot(d, d));
        return LightBufferCell(frame.base + lb_cube_cell(d, r), dist + dist * LB_KEY_SLACK);
    }
    let i = lb_parallel_cell(vec_dot(origin, frame.e1.xyz), frame.e1.w, frame.scale0, r);
    let j = lb_parallel_cell(vec_dot(origin, frame.e2.xyz), frame.e2.w, frame.scale1, r);
    let h = vec_dot(origin, frame.origin.xyz);
    return LightBufferCell(frame.base + j * r + i, -h + abs(h) * LB_KEY_SLACK + LB_KEY_SLACK);
}

// A shadow ray's light-buffer lookup, kept while its cell's list is walked.
struct LightBufferSearch {
    cell: u32,
    // Keys above this lie beyond the ray's origin.
    bound: f32,
    // The cell's cached last occluder, tested first (NO_PRIM: none).
    cached: u32,
}

// LightBuffer::occluded up to its list loop: the ray's cell, and its cached occluder tried first.
// The list itself is walked by lb_resume, prim_ids[k..last] of `s`; `s.searching` is false once
// the answer (`s.blocked`) is known.
fn lb_start(
    light: u32,
    ray: Ray,
    t_max: f32,
    s: ptr<function, GridSearch>,
    lb: ptr<function, LightBufferSearch>,
    c: ptr<function, Counters>,
) {
    (*c).rays += 1u;
    (*c).cells += 1u;
    let look = lb_lookup(light, ray.origin);
    let start = scene_word(grid.lb_cell_start_base + look.cell);
    let end = scene_word(grid.lb_cell_start_base + look.cell + 1u);
    var blocked = false;
    (*c).light_buffer_empty += u32(start == end);
    var cached = NO_PRIM;
    if start < end {
        if LIGHT_BUFFER_CACHE {
            cached = atomicLoad(&lb_last_occluder[look.cell]);
        }
        if cached != NO_PRIM {
            (*c).tests += 1u;
            blocked = intersect_triangle(ray, scene_triangle(cached), 0.0, t_max).hit;
            (*c).light_buffer_cache_hits += u32(blocked);
        }
    }
    *lb = LightBufferSearch(look.cell, look.bound, cached);
    (*s).k = start;
    (*s).last = end;
    (*s).blocked = blocked;
    (*s).searching = start < end && !blocked;
}

// LightBuffer::occluded's list loop, resumed: nearest first, until an occluder or a key beyond
// the ray's origin, or until the budget is spent (pixel.wgsl).
fn lb_resume(
    ray: Ray,
    t_max: f32,
    s: ptr<function, GridSearch>,
    lb: ptr<function, LightBufferSearch>,
    spent: ptr<function, u32>,
    c: ptr<function, Counters>,
) {
    // Already answered by lb_start (the cached occluder blocks): the list, which skips that
    // occluder, must not be walked again and overwrite the answer.
    if !(*s).searching {
        return;
    }
    let budget = band.budget;
    let end = (*s).last;
    let cached = (*lb).cached;
    var blocked = false;
    var beyond = false;
    var k = (*s).k;
    for (; k < end && !blocked && !beyond && *spent < budget; k++) {
        *spent += 1u;
        beyond = bitcast<f32>(scene_word(grid.lb_keys_base + k)) > (*lb).bound;
        let id = scene_word(grid.lb_prim_ids_base + k);
        if !beyond && id != cached {
            (*c).tests += 1u;
            blocked = intersect_triangle(ray, scene_triangle(id), 0.0, t_max).hit;
            if blocked && LIGHT_BUFFER_CACHE {
                atomicStore(&lb_last_occluder[(*lb).cell], id);
            }
        }
    }
    (*c).truncated |= u32(k < end && !blocked && !beyond && *spent < budget);
    (*s).k = k;
    (*s).blocked = blocked;
    (*s).searching = k < end && !blocked && !beyond;
}
