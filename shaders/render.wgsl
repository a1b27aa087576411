// The render kernels, over one band of the image (the whole image when its pixels' state fits
// one binding): render_init starts every pixel of the band (pixel_init), then the host repeats
// render_advance dispatches, each advancing every live pixel by at most band.budget loop
// iterations (pixel.wgsl), until none is live. Each live pixel adds one to control[0], which
// band_args.wgsl turns into the next advance dispatch's size (none once the band is done) and
// the host reads back now and then. The STAGE override makes the same entry
// point the whole work (the default), or the timed trace and shade kernels (GpuOptions::
// phase_timing), run one after the other for each sample.

@compute @workgroup_size(8, 8, 1)
fn render_init(@builtin(global_invocation_id) gid: vec3<u32>) {
    if gid.x < band.width && gid.y < band.height {
        pixel_init(gid.y * band.width + gid.x);
    }
}

// Each live pixel adds itself to control[0]. A workgroup sum (shared atomic, two barriers)
// measured 4-10% slower on lavapipe, which runs a kernel with barriers as coroutines.
@compute @workgroup_size(8, 8, 1)
fn render_advance(@builtin(workgroup_id) wg: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let at = pixel_of_invocation(wg, lid);
    if at.x < band.width && at.y < band.height {
        let index = at.y * band.width + at.x;
        if pixel_advance(index, band.x0 + at.x, band.y0 + at.y) == PIXEL_LIVE {
            atomicAdd(&control[0], 1u);
        }
    }
}
