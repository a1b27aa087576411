// For a device without the SUBGROUP feature, in packet.wgsl's place: no ray is walked as part of
// a packet, so every ray takes its own resumable walk (grid.wgsl), with the same answers.

override PACKETS: bool = false;

// Never called: without subgroups PACKETS stays off.
fn packet_vote(b: bool) -> bool {
    return b;
}

fn packet_closest(ray: Ray, t_max: f32, wanted: bool, best: ptr<function, GridHit>, spent: ptr<function, u32>, c: ptr<function, Counters>) -> bool {
    return false;
}

fn packet_any(ray: Ray, t_max: f32, wanted: bool, blocked: ptr<function, bool>, spent: ptr<function, u32>, c: ptr<function, Counters>) -> bool {
    return false;
}
