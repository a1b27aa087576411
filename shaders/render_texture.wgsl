// The embedding kernel: render_advance (render.wgsl) for the centre ray of every pixel of the
// band, each pixel written straight into the caller's storage texture, declared with its
// encoding by the file before this one (texture_rgba16float.wgsl or texture_rgba8unorm.wgsl),
// in the dispatch that finishes it; alpha 1, or 0 where the driver cut a loop short and the
// pixel is not to be trusted. Started by render_init; no readback but the live count.

var<workgroup> texture_live: atomic<u32>;

@compute @workgroup_size(8, 8, 1)
fn render_texture_main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    if lid == 0u {
        atomicStore(&texture_live, 0u);
    }
    workgroupBarrier();
    if gid.x < band.width && gid.y < band.height {
        let index = gid.y * band.width + gid.x;
        let x = band.x0 + gid.x;
        let y = band.y0 + gid.y;
        let state = pixel_advance(index, x, y);
        if state == PIXEL_LIVE {
            atomicAdd(&texture_live, 1u);
        } else if state == PIXEL_FINISHED {
            let px = pixels[index];
            let trusted = (px.truncated & ~SKIP_PIXEL) == 0u;
            textureStore(out_texture, vec2<i32>(i32(x), i32(y)), vec4<f32>(texture_encode(px.color.xyz), select(0.0, 1.0, trusted)));
        }
    }
    workgroupBarrier();
    if lid == 0u {
        let live = atomicLoad(&texture_live);
        if live > 0u {
            atomicAdd(&control[0], live);
        }
    }
}
