// The 3D-DDA walk alone, for tests (gpu::walk): each invocation walks one ray through the grid
// and records the linear index of every cell it visits, in order, so the shader's walk is
// checked against the same f64 reference as the CPU's, on grids far too large to upload (it
// reads only the grid uniform). Slot 0 of a ray's run holds the visit count, with bit 31 set
// when the run was too short to hold the whole walk.

struct WalkRay {
    origin: vec4<f32>,
    dir: vec4<f32>,
}

@group(0) @binding(6) var<storage, read> walk_rays: array<WalkRay>;
@group(0) @binding(7) var<storage, read_write> walk_visits: array<u32>;

// Words per ray in walk_visits: the count, then up to WALK_STRIDE - 1 cells.
override WALK_STRIDE: u32 = 64u;

@compute @workgroup_size(64, 1, 1)
fn walk_debug_main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let r = gid.x;
    if r >= arrayLength(&walk_rays) {
        return;
    }
    let ray = intersect_make_ray(walk_rays[r].origin.xyz, walk_rays[r].dir.xyz);
    var c = Counters(0u, 0u, 0u, 0u, 0u, 0u, 0u, 0u);
    var w = grid_walk_start(ray, 0.0, NEVER, &c);
    let base = r * WALK_STRIDE;
    var n = 0u;
    var walking = w.alive;
    for (; walking && n + 1u < WALK_STRIDE && n < grid_max_visits(); n++) {
        walk_visits[base + 1u + n] = grid_walk_index(w);
        walking = grid_walk_advance(&w, ray);
    }
    walk_visits[base] = n | (u32(walking) << 31u);
}
