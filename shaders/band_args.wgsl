// Between two advance dispatches (render.wgsl): the next one's workgroup count, the band's own
// (control[1], control[2], written by the host) while a pixel is live, else none, so the host
// may queue more advance dispatches than a band needs at no cost but their launch. control[0]
// (the live pixels the last advance counted) is cleared for the next; control[3] counts the
// advance dispatches that ran.

@group(0) @binding(0) var<storage, read_write> control: array<atomic<u32>>;
@group(0) @binding(1) var<storage, read_write> args: array<u32>;

@compute @workgroup_size(1, 1, 1)
fn band_args() {
    let live = atomicExchange(&control[0], 0u);
    let go = live > 0u;
    args[0] = select(0u, atomicLoad(&control[1]), go);
    args[1] = select(0u, atomicLoad(&control[2]), go);
    args[2] = 1u;
    if go {
        atomicAdd(&control[3], 1u);
    }
}
