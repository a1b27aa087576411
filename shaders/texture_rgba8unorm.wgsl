// The embedding kernel's output for an Rgba8Unorm texture: sRGB-encoded, as the PNG the CPU
// writes (output::linear_to_srgb), since WebGPU has no storage binding for *Srgb formats.
@group(2) @binding(0) var out_texture: texture_storage_2d<rgba8unorm, write>;

fn texture_srgb(x: f32) -> f32 {
    let c = clamp(x, 0.0, 1.0);
    if c <= 0.0031308 {
        return 12.92 * c;
    }
    return 1.055 * pow(c, 1.0 / 2.4) - 0.055;
}

fn texture_encode(c: vec3<f32>) -> vec3<f32> {
    return vec3<f32>(texture_srgb(c.x), texture_srgb(c.y), texture_srgb(c.z));
}
