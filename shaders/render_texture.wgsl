// The embedding kernel: render_advance (render.wgsl) for the centre ray of every pixel of the
// band, each pixel written straight into the caller's storage texture, declared with its
// encoding by the file before this one (texture_rgba16float.wgsl or texture_rgba8unorm.wgsl),
// in the dispatch that finishes it; alpha 1, or 0 where the driver cut a loop short and the
// pixel is not to be trusted. Started by render_init; no readback but the live count.

// Each live pixel adds itself to control[0], without barriers (render.wgsl's render_advance).
@compute @workgroup_size(8, 8, 1)
fn render_texture_main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let at = pixel_of_invocation(wg, lid);
    if at.x < band.width && at.y < band.height {
        let index = at.y * band.width + at.x;
        let x = band.x0 + at.x;
        let y = band.y0 + at.y;
        let state = pixel_advance(index, x, y);
        if state == PIXEL_LIVE {
            atomicAdd(&control[0], 1u);
        } else if state == PIXEL_FINISHED {
            let px = pixels[index];
            let trusted = (px.truncated & ~SKIP_PIXEL) == 0u;
            textureStore(out_texture, vec2<i32>(i32(x), i32(y)), vec4<f32>(texture_encode(px.color.xyz), select(0.0, 1.0, trusted)));
        }
    }
}
