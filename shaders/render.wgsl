// The render kernels: one invocation per pixel of the current tile and per sample
// (tile.sample). Timed (GpuOptions::phase_timing), two dispatches in two compute passes mirror
// CpuTracer::render_tile's trace and shade loops: render_trace traces the primary ray to its
// closest hit and writes one GpuHit per pixel into `hits`; render_shade reads it back, shades
// the hit (shadow rays through the grid or the light buffer, area-light samples, the lighting
// arithmetic) and accumulates into the pixel. Untimed (the default), render_fused does both in
// one invocation, the hit record passed on in registers instead of through `hits`: the same
// functions in the same order, so the same pixels and counters. The centre ray gives the AOVs
// (and the color when spp is 1); for spp > 1 each sample adds to the pixel's sum, in sample
// order, and the host divides by spp exactly as the CPU does. One sample per dispatch keeps
// each invocation's loop count far below llvmpipe's per-invocation cap (see grid.wgsl). For
// adaptive refinement the host uploads the tile with SKIP_PIXEL set on the pixels that need no
// more samples, and every kernel leaves those untouched.

// True for a pixel the host marked to be left as it is (adaptive refinement of other pixels).
fn render_skipped(index: u32) -> bool {
    return tile.first == 0u && (pixels[index].truncated & SKIP_PIXEL) != 0u;
}

// The primary ray of pixel (x, y) for the tile's sample (the centre ray for CENTRE, else the
// jittered sample), traced to its closest hit, with its counters.
fn render_trace_pixel(x: u32, y: u32) -> GpuHit {
    var o = vec2<f32>(0.5, 0.5);
    if tile.sample != CENTRE {
        o = camera_sample_offset(x, y, tile.sample);
    }
    var primary = Counters(0u, 0u, 0u, 0u, 0u, 0u, 0u, 0u);
    let ray = camera_ray(f32(x) + o.x, f32(y) + o.y);
    let hit = grid_closest_hit(ray, 0.0, NEVER, &primary);
    return GpuHit(
        vec4<f32>(ray.dir, 0.0),
        hit.t,
        hit.prim,
        hit.u,
        hit.v,
        u32(hit.found),
        primary.rays,
        primary.cells,
        primary.tests,
        primary.non_finite,
        primary.mailbox_skips,
        primary.truncated,
        0u,
    );
}

// The pixel at `index` as this sample starts from it: zero for the tile's first sample, else
// what the earlier samples (or the host, for adaptive refinement) left.
fn render_pixel_before(index: u32) -> GpuPixel {
    if tile.first == 0u {
        return pixels[index];
    }
    return GpuPixel(vec4<f32>(0.0), NEVER, NO_PRIM, 0u, 0u, 0u, 0u, 0u, 0u, 0u, 0u, 0u, 0u, 0u, 0u, 0u, 0u);
}

// Shades the hit record `h` of pixel (x, y) and adds it, and its counters, to `before`.
fn render_shade_pixel(x: u32, y: u32, h: GpuHit, before: GpuPixel) -> GpuPixel {
    var px = before;
    // The primary ray exactly as camera_ray made it in render_trace_pixel.
    let ray = intersect_make_ray(camera.eye.xyz, h.dir.xyz);
    let hit = GridHit(h.t, h.prim, h.u, h.v, h.found != 0u);
    var shadow = Counters(0u, 0u, 0u, 0u, 0u, 0u, 0u, 0u);
    let shaded = shading_shade(ray, hit, area_stream_key(x, y, tile.sample), &shadow);
    if tile.sample == CENTRE {
        if hit.found {
            px.depth = hit.t;
            px.prim = hit.prim;
        }
        px.color.w = shaded.w;
        if camera.spp == 1u {
            px.color = vec4<f32>(shaded.xyz, shaded.w);
        }
    } else {
        px.color = vec4<f32>(px.color.xyz + shaded.xyz, px.color.w);
    }
    px.primary_rays += h.rays;
    px.primary_cells += h.cells;
    px.primary_tests += h.tests;
    px.primary_non_finite += h.non_finite;
    px.shadow_rays += shadow.rays;
    px.shadow_cells += shadow.cells;
    px.shadow_tests += shadow.tests;
    px.shadow_non_finite += shadow.non_finite;
    px.primary_mailbox_skips += h.mailbox_skips;
    px.shadow_mailbox_skips += shadow.mailbox_skips;
    px.light_buffer_empty += shadow.light_buffer_empty;
    px.light_buffer_cache_hits += shadow.light_buffer_cache_hits;
    px.truncated |= h.truncated | shadow.truncated;
    return px;
}

@compute @workgroup_size(8, 8, 1)
fn render_trace(@builtin(global_invocation_id) gid: vec3<u32>) {
    if gid.x < tile.width && gid.y < tile.height {
        let index = gid.y * tile.width + gid.x;
        if !render_skipped(index) {
            hits[index] = render_trace_pixel(tile.x0 + gid.x, tile.y0 + gid.y);
        }
    }
}

@compute @workgroup_size(8, 8, 1)
fn render_shade(@builtin(global_invocation_id) gid: vec3<u32>) {
    if gid.x < tile.width && gid.y < tile.height {
        let index = gid.y * tile.width + gid.x;
        let before = render_pixel_before(index);
        if (before.truncated & SKIP_PIXEL) == 0u {
            pixels[index] = render_shade_pixel(tile.x0 + gid.x, tile.y0 + gid.y, hits[index], before);
        }
    }
}

@compute @workgroup_size(8, 8, 1)
fn render_fused(@builtin(global_invocation_id) gid: vec3<u32>) {
    if gid.x < tile.width && gid.y < tile.height {
        let index = gid.y * tile.width + gid.x;
        let before = render_pixel_before(index);
        if (before.truncated & SKIP_PIXEL) == 0u {
            let x = tile.x0 + gid.x;
            let y = tile.y0 + gid.y;
            pixels[index] = render_shade_pixel(x, y, render_trace_pixel(x, y), before);
        }
    }
}
