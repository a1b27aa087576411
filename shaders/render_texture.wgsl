// The embedding kernel: the centre ray of every pixel of the current tile, shaded, written
// straight into the caller's storage texture, declared with its encoding by the file before
// this one (texture_rgba16float.wgsl or texture_rgba8unorm.wgsl); alpha 1, or 0 where a loop
// was cut short by the driver and the pixel is not to be trusted. No readback.

@compute @workgroup_size(8, 8, 1)
fn render_texture_main(@builtin(global_invocation_id) gid: vec3<u32>) {
    if gid.x < tile.width && gid.y < tile.height {
        let x = tile.x0 + gid.x;
        let y = tile.y0 + gid.y;
        var primary = Counters(0u, 0u, 0u, 0u, 0u, 0u, 0u, 0u);
        var shadow = Counters(0u, 0u, 0u, 0u, 0u, 0u, 0u, 0u);
        let ray = camera_ray(f32(x) + 0.5, f32(y) + 0.5);
        let hit = grid_closest_hit(ray, 0.0, NEVER, &primary);
        let shaded = shading_shade(ray, hit, area_stream_key(x, y, CENTRE), &shadow);
        let trusted = (primary.truncated | shadow.truncated) == 0u;
        textureStore(out_texture, vec2<i32>(i32(x), i32(y)), vec4<f32>(texture_encode(shaded.xyz), select(0.0, 1.0, trusted)));
    }
}
