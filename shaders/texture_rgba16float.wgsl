// The embedding kernel's output for an Rgba16Float texture: linear radiance.
@group(2) @binding(0) var out_texture: texture_storage_2d<rgba16float, write>;

fn texture_encode(c: vec3<f32>) -> vec3<f32> {
    return c;
}
