// Primary rays and the sample pattern: twins of CameraFrame::ray and render::sample_offset.

// CameraFrame::ray: the ray through image position (px, py), y = 0 at the top.
fn camera_ray(px: f32, py: f32) -> Ray {
    let sx = (2.0 * px / camera.width_f - 1.0) * camera.scale_x;
    let sy = (1.0 - 2.0 * py / camera.height_f) * camera.scale_y;
    let dir = vec_normalize(camera.forward.xyz + camera.right.xyz * sx + camera.up.xyz * sy);
    return intersect_make_ray(camera.eye.xyz, dir);
}

// camera::concentric_disc: Shirley and Chiu's map of [0, 1)^2 onto the unit disc.
fn camera_concentric_disc(u: f32, v: f32) -> vec2<f32> {
    let a = 2.0 * u - 1.0;
    let b = 2.0 * v - 1.0;
    if a == 0.0 && b == 0.0 {
        return vec2<f32>(0.0);
    }
    let quarter = 0.7853981633974483;
    var r = b;
    var phi = 2.0 * quarter - quarter * (a / b);
    if abs(a) > abs(b) {
        r = a;
        phi = quarter * (b / a);
    }
    return vec2<f32>(r * cos(phi), r * sin(phi));
}

// CameraFrame::lens_ray: from lens position `lens` through where the pinhole ray meets the
// focus plane. A uniform branch: the pinhole pays one comparison.
fn camera_lens_ray(px: f32, py: f32, lens: vec2<f32>) -> Ray {
    let pinhole = camera_ray(px, py);
    if camera.lens_radius == 0.0 {
        return pinhole;
    }
    let d = pinhole.dir;
    let focus = camera.eye.xyz + d * (camera.focus_distance / vec_dot(d, camera.forward.xyz));
    let disc = camera_concentric_disc(lens.x, lens.y);
    let origin = camera.eye.xyz + camera.right.xyz * (disc.x * camera.lens_radius)
        + camera.up.xyz * (disc.y * camera.lens_radius);
    return intersect_make_ray(origin, vec_normalize(focus - origin));
}

// WGSL has no u64: SplitMix64 runs on (lo, hi) pairs of u32.
fn camera_add64(a: vec2<u32>, b: vec2<u32>) -> vec2<u32> {
    let lo = a.x + b.x;
    return vec2<u32>(lo, a.y + b.y + select(0u, 1u, lo < a.x));
}

// Full 32 x 32 -> 64-bit product from 16-bit halves.
fn camera_mul32_wide(a: u32, b: u32) -> vec2<u32> {
    let a0 = a & 0xffffu;
    let a1 = a >> 16u;
    let b0 = b & 0xffffu;
    let b1 = b >> 16u;
    let p00 = a0 * b0;
    let p01 = a0 * b1;
    let p10 = a1 * b0;
    let p11 = a1 * b1;
    let mid = (p00 >> 16u) + (p01 & 0xffffu) + (p10 & 0xffffu);
    let lo = (mid << 16u) | (p00 & 0xffffu);
    let hi = p11 + (p01 >> 16u) + (p10 >> 16u) + (mid >> 16u);
    return vec2<u32>(lo, hi);
}

// a * b mod 2^64.
fn camera_mul64(a: vec2<u32>, b: vec2<u32>) -> vec2<u32> {
    let low = camera_mul32_wide(a.x, b.x);
    return vec2<u32>(low.x, low.y + a.x * b.y + a.y * b.x);
}

// a >> n for 0 < n < 32.
fn camera_shr64(a: vec2<u32>, n: u32) -> vec2<u32> {
    return vec2<u32>((a.x >> n) | (a.y << (32u - n)), a.y >> n);
}

// render::hash64, the SplitMix64 finaliser.
fn camera_hash64(key: vec2<u32>) -> vec2<u32> {
    var z = camera_add64(key, vec2<u32>(0x7f4a7c15u, 0x9e3779b9u));
    z = camera_mul64(z ^ camera_shr64(z, 30u), vec2<u32>(0x1ce4e5b9u, 0xbf58476du));
    z = camera_mul64(z ^ camera_shr64(z, 27u), vec2<u32>(0x133111ebu, 0x94d049bbu));
    return z ^ camera_shr64(z, 31u);
}

// render::sample_offset for spp > 1: stratum (s % cols, s / cols) jittered by the hash of
// seed ^ (x << 40) ^ (y << 20) ^ s.
fn camera_sample_offset(x: u32, y: u32, s: u32) -> vec2<f32> {
    return camera_jittered(s, camera_hash64(camera_key(camera.seed_lo, camera.seed_hi, x, y, s)));
}

// SampleStrata::lens_offset for spp > 1: the pixel's rotation of the strata, jittered by the
// hash of the salted seed.
fn camera_lens_offset(x: u32, y: u32, s: u32) -> vec2<f32> {
    let rotation = camera_hash64(camera_key(camera.lens_seed_lo, camera.lens_seed_hi, x, y, 0xffffffffu)).y % camera.spp;
    let h = camera_hash64(camera_key(camera.lens_seed_lo, camera.lens_seed_hi, x, y, s));
    return camera_jittered((s + rotation) % camera.spp, h);
}

// seed ^ (x << 40) ^ (y << 20) ^ s as (lo, hi).
fn camera_key(seed_lo: u32, seed_hi: u32, x: u32, y: u32, s: u32) -> vec2<u32> {
    return vec2<u32>(seed_lo ^ (y << 20u) ^ s, seed_hi ^ (x << 8u) ^ (y >> 12u));
}

// SampleStrata::jittered: stratum k, jittered by the top 48 bits of h.
fn camera_jittered(k: u32, h: vec2<u32>) -> vec2<f32> {
    let scale = 1.0 / 16777216.0;
    let jx = f32(h.y >> 8u) * scale;
    let jy = f32((h.x >> 16u) | ((h.y & 0xffu) << 16u)) * scale;
    let cols = f32(camera.cols);
    let rows = f32(camera.rows);
    return vec2<f32>((f32(k % camera.cols) + jx) / cols, (f32(k / camera.cols) + jy) / rows);
}
