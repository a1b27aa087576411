// The render kernel: one invocation per pixel of the current tile and one dispatch per sample
// (tile.sample), mirroring CpuTracer::render_tile. The centre ray gives the AOVs (and the color
// when spp is 1); for spp > 1 each dispatch adds one jittered sample to the pixel's sum, in
// sample order, and the host divides by spp exactly as the CPU does. One sample per dispatch
// keeps each invocation's loop count far below llvmpipe's per-invocation cap (see grid.wgsl).
// For adaptive refinement the host uploads the tile with SKIP_PIXEL set on the pixels that
// need no more samples, and the kernel leaves those untouched.

@compute @workgroup_size(8, 8, 1)
fn render_main(@builtin(global_invocation_id) gid: vec3<u32>) {
    if gid.x < tile.width && gid.y < tile.height {
        let x = tile.x0 + gid.x;
        let y = tile.y0 + gid.y;
        let index = gid.y * tile.width + gid.x;
        var px = GpuPixel(vec4<f32>(0.0), NEVER, NO_PRIM, 0u, 0u, 0u, 0u, 0u, 0u, 0u, 0u, 0u, 0u, 0u, 0u, 0u, 0u);
        if tile.first == 0u {
            px = pixels[index];
        }
        // Pixels the host marked (adaptive refinement of other pixels) are left as they are.
        if (px.truncated & SKIP_PIXEL) == 0u {
            var primary = Counters(0u, 0u, 0u, 0u, 0u, 0u, 0u, 0u);
            var shadow = Counters(0u, 0u, 0u, 0u, 0u, 0u, 0u, 0u);
            if tile.sample == CENTRE {
                let ray = camera_ray(f32(x) + 0.5, f32(y) + 0.5);
                let hit = grid_closest_hit(ray, 0.0, NEVER, &primary);
                let shaded = shading_shade(ray, hit, area_stream_key(x, y, CENTRE), &shadow);
                if hit.found {
                    px.depth = hit.t;
                    px.prim = hit.prim;
                }
                px.color.w = shaded.w;
                if camera.spp == 1u {
                    px.color = vec4<f32>(shaded.xyz, shaded.w);
                }
            } else {
                let o = camera_sample_offset(x, y, tile.sample);
                let ray = camera_ray(f32(x) + o.x, f32(y) + o.y);
                let hit = grid_closest_hit(ray, 0.0, NEVER, &primary);
                let shaded = shading_shade(ray, hit, area_stream_key(x, y, tile.sample), &shadow);
                px.color = vec4<f32>(px.color.xyz + shaded.xyz, px.color.w);
            }
            px.primary_rays += primary.rays;
            px.primary_cells += primary.cells;
            px.primary_tests += primary.tests;
            px.primary_non_finite += primary.non_finite;
            px.shadow_rays += shadow.rays;
            px.shadow_cells += shadow.cells;
            px.shadow_tests += shadow.tests;
            px.shadow_non_finite += shadow.non_finite;
            px.primary_mailbox_skips += primary.mailbox_skips;
            px.shadow_mailbox_skips += shadow.mailbox_skips;
            px.light_buffer_empty += shadow.light_buffer_empty;
            px.light_buffer_cache_hits += shadow.light_buffer_cache_hits;
            px.truncated |= primary.truncated | shadow.truncated;
            pixels[index] = px;
        }
    }
}
