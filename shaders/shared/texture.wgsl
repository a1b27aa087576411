// Texture lookups: twin of src/scene/texture.rs (Texture::sample, Wrap::apply) and of
// Scene::material_at / Scene::metallic_roughness_at. The same decode table, the same integer
// wrap arithmetic and the same f32 operations in the same order, over the same packed RGBA8
// texels (in the scene heap). Compiled away without HAS_TEXTURES.

const NO_TEXTURE: u32 = 0xffffffffu;
// texture::COORD_LIMIT: texel coordinates are clamped to +-2^23 before floor.
const COORD_LIMIT: f32 = 8388608.0;
// texture::LINEAR_TABLE: offset of the plain i / 255 half of the decode table.
const LINEAR_TABLE: u32 = 256u;
// Wrap::code.
const WRAP_CLAMP: u32 = 1u;
const WRAP_MIRROR: u32 = 2u;

fn texture_get(index: u32) -> GpuTexture {
    let w = grid.textures_base + 16u * index;
    let a = scene_vec4(w);
    let b = scene_vec4(w + 4u);
    var t = GpuTexture(a.x, a.y, a.z, a.w, b.x, b.y, b.z, b.w, vec4<f32>(), vec4<f32>());
    // Only a transformed texture's lookups read its matrix.
    if t.transformed != 0u {
        t.transform_u = scene_vec4f(w + 8u);
        t.transform_v = scene_vec4f(w + 12u);
    }
    return t;
}

// UvTransform::apply: KHR_texture_transform's affine map, the same products and sums in the
// same order.
fn texture_transform_uv(t: GpuTexture, uv: vec2<f32>) -> vec2<f32> {
    let m = t.transform_u;
    let n = t.transform_v;
    return vec2<f32>(m.x * uv.x + m.y * uv.y + m.z, n.x * uv.x + n.y * uv.y + n.z);
}

// Wrap::apply: texel index i folded into 0 .. size.
fn texture_wrap(i: i32, size: i32, mode: u32) -> i32 {
    if mode == WRAP_CLAMP {
        return clamp(i, 0, size - 1);
    }
    if mode == WRAP_MIRROR {
        let period = 2 * size;
        let m = ((i % period) + period) % period;
        return select(m, period - 1 - m, m >= size);
    }
    return ((i % size) + size) % size;
}

// One texel decoded: rgb through the table half at `rgb` (0 sRGB, LINEAR_TABLE linear), alpha linear.
fn texture_texel(t: GpuTexture, i: i32, j: i32, rgb: u32) -> vec4<f32> {
    let v = scene_word(t.texels_base + u32(j * i32(t.width) + i));
    let table = grid.texel_table_base;
    return vec4<f32>(
        bitcast<f32>(scene_word(table + rgb + (v & 0xffu))),
        bitcast<f32>(scene_word(table + rgb + ((v >> 8u) & 0xffu))),
        bitcast<f32>(scene_word(table + rgb + ((v >> 16u) & 0xffu))),
        bitcast<f32>(scene_word(table + LINEAR_TABLE + (v >> 24u))),
    );
}

// Texture::sample: bilinear at uv ((0, 0) the image's top-left corner, texel centres at
// half-integers).
fn texture_sample(index: u32, uv_in: vec2<f32>, srgb: bool) -> vec4<f32> {
    let t = texture_get(index);
    var uv = uv_in;
    if t.transformed != 0u {
        uv = texture_transform_uv(t, uv_in);
    }
    let x = clamp(uv.x * f32(t.width) - 0.5, -COORD_LIMIT, COORD_LIMIT);
    let y = clamp(uv.y * f32(t.height) - 0.5, -COORD_LIMIT, COORD_LIMIT);
    let x0 = floor(x);
    let y0 = floor(y);
    let fx = x - x0;
    let fy = y - y0;
    let xi = i32(x0);
    let yi = i32(y0);
    let w = i32(t.width);
    let h = i32(t.height);
    let i0 = texture_wrap(xi, w, t.wrap_s);
    let i1 = texture_wrap(xi + 1, w, t.wrap_s);
    let j0 = texture_wrap(yi, h, t.wrap_t);
    let j1 = texture_wrap(yi + 1, h, t.wrap_t);
    let rgb = select(LINEAR_TABLE, 0u, srgb);
    let top = texture_texel(t, i0, j0, rgb) * (1.0 - fx) + texture_texel(t, i1, j0, rgb) * fx;
    let bottom = texture_texel(t, i0, j1, rgb) * (1.0 - fx) + texture_texel(t, i1, j1, rgb) * fx;
    return top * (1.0 - fy) + bottom * fy;
}

// Scene::texcoord_at: triangle prim's texture coordinates at barycentric weights w, u, v.
fn texture_uv(prim: u32, w: f32, u: f32, v: f32) -> vec2<f32> {
    let base = grid.texcoords_base + 8u * prim;
    let a = scene_vec4f(base);
    let b = scene_vec4f(base + 4u);
    return a.xy * w + a.zw * u + b.xy * v;
}

// Scene::material_at: triangle prim's material with its base color and emission multiplied by
// their textures at barycentric weights w, u, v. Without HAS_TEXTURES: scene_material_of.
fn texture_material_at(prim: u32, w: f32, u: f32, v: f32) -> GpuMaterial {
    var m = scene_material_of(prim);
    if HAS_TEXTURES && (m.base_color_texture != NO_TEXTURE || m.emissive_texture != NO_TEXTURE) {
        let uv = texture_uv(prim, w, u, v);
        if m.base_color_texture != NO_TEXTURE {
            let texel = texture_sample(m.base_color_texture, uv, true);
            m.base_color = vec4<f32>(m.base_color.xyz * texel.xyz, m.base_color.w);
        }
        if m.emissive_texture != NO_TEXTURE {
            let texel = texture_sample(m.emissive_texture, uv, true);
            m.emissive = vec4<f32>(m.emissive.xyz * texel.xyz, m.emissive.w);
        }
    }
    return m;
}

// Scene::metallic_roughness_at: metallic (x) and roughness (y), the factors times the
// texture's B and G (a glossy material's factors are its own: GpuMaterial.tree_flags).
fn texture_metallic_roughness(prim: u32, w: f32, u: f32, v: f32) -> vec2<f32> {
    return texture_metallic_roughness_of(scene_material_of(prim), prim, w, u, v);
}

// texture_metallic_roughness of triangle prim's material m (Scene::glossy_at's arithmetic).
fn texture_metallic_roughness_of(m: GpuMaterial, prim: u32, w: f32, u: f32, v: f32) -> vec2<f32> {
    if HAS_TEXTURES && m.metallic_roughness_texture != NO_TEXTURE {
        let texel = texture_sample(m.metallic_roughness_texture, texture_uv(prim, w, u, v), false);
        return vec2<f32>(m.metallic * texel.z, m.roughness * texel.y);
    }
    return vec2<f32>(m.metallic, m.roughness);
}
