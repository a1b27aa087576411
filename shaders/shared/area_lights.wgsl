// Emissive triangles as one area light: twin of src/render/area_lights.rs. A sample chooses a
// triangle by power (binary search over the running power) and a point uniformly on it, from
// 32-bit hashes of the camera sample's stream, exactly as the CPU does.

// area_lights::hash32 (lowbias32).
fn area_hash32(v: u32) -> u32 {
    var x = v;
    x ^= x >> 16u;
    x *= 0x7feb352du;
    x ^= x >> 15u;
    x *= 0x846ca68bu;
    return x ^ (x >> 16u);
}

// area_lights::stream_key: the random stream of camera sample s (CENTRE for the centre ray).
fn area_stream_key(x: u32, y: u32, s: u32) -> u32 {
    return area_hash32(area_hash32(area_hash32(x ^ camera.seed_lo) ^ y ^ camera.seed_hi) ^ s);
}

// area_lights::uniform: number j of light sample k, in [0, 1) on a 2^-24 grid.
fn area_uniform(key: u32, k: u32, j: u32) -> f32 {
    return f32(area_hash32(key ^ area_hash32(3u * k + j)) >> 8u) * (1.0 / 16777216.0);
}

struct AreaSample {
    triangle: u32,
    point: vec3<f32>,
    normal: vec3<f32>,
    pdf_area: f32,
    // Barycentric weights of corners 0, 1, 2 (textured emission).
    b0: f32,
    b1: f32,
    b2: f32,
}

// AreaLights::sample. The search loop runs at most 32 times, added to `spent` (pixel.wgsl); a
// cut-short search sets `truncated` like every other loop.
fn area_sample(u0: f32, u1: f32, u2: f32, spent: ptr<function, u32>, c: ptr<function, Counters>) -> AreaSample {
    let n = grid.area_count;
    let total = bitcast<f32>(scene_word(grid.area_power_base + n - 1u));
    let target_power = u0 * total;
    // partition_point(|c| c <= target): the first running power above the target.
    var lo = 0u;
    var hi = n;
    var i = 0u;
    for (; lo < hi && i < 32u; i++) {
        let mid = (lo + hi) / 2u;
        if bitcast<f32>(scene_word(grid.area_power_base + mid)) <= target_power {
            lo = mid + 1u;
        } else {
            hi = mid;
        }
    }
    *spent += i;
    (*c).truncated |= u32(lo < hi);
    let k = min(lo, n - 1u);
    var previous = 0.0;
    if k > 0u {
        previous = bitcast<f32>(scene_word(grid.area_power_base + k - 1u));
    }
    let probability = (bitcast<f32>(scene_word(grid.area_power_base + k)) - previous) / total;
    let id = scene_word(grid.area_ids_base + k);
    let t = scene_triangle(id);
    let su = sqrt(u1);
    let b0 = 1.0 - su;
    let b1 = u2 * su;
    let b2 = 1.0 - b0 - b1;
    let point = t.v0.xyz * b0 + t.v1.xyz * b1 + t.v2.xyz * b2;
    let normal = vec_normalize(vec_cross(t.v1.xyz - t.v0.xyz, t.v2.xyz - t.v0.xyz));
    let area = bitcast<f32>(scene_word(grid.area_areas_base + k));
    return AreaSample(id, point, normal, probability / area, b0, b1, b2);
}
