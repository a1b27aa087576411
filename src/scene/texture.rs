//! Textures as gridtrace models them: decoded images of 8-bit RGBA texels, glTF samplers' wrap
//! modes, and the one texel lookup both tracers use (bilinear, sRGB decoded per texel through
//! a table). `shaders/shared/texture.wgsl` is the GPU twin of [`Texture::sample`]: the same
//! table, the same integer wrap arithmetic and the same floating-point operations in the same
//! order, reading the same packed texels from the scene heap.

use glam::{Vec2, Vec4};

/// How texel coordinates outside [0, size) wrap (glTF sampler `wrapS` / `wrapT`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Wrap {
    /// 10497, the glTF default: the image tiles.
    #[default]
    Repeat,
    /// 33071: the edge texel extends.
    ClampToEdge,
    /// 33648: the image tiles, every other copy mirrored.
    MirroredRepeat,
}

impl Wrap {
    /// The WGSL number of this mode (texture.wgsl `WRAP_*`).
    pub fn code(self) -> u32 {
        match self {
            Wrap::Repeat => 0,
            Wrap::ClampToEdge => 1,
            Wrap::MirroredRepeat => 2,
        }
    }

    /// Texel index `i` (any integer) wrapped into `0..size` (`size` at most [`MAX_IMAGE_SIDE`]).
    #[inline]
    pub fn apply(self, i: i32, size: i32) -> i32 {
        match self {
            Wrap::Repeat => ((i % size) + size) % size,
            Wrap::ClampToEdge => i.clamp(0, size - 1),
            Wrap::MirroredRepeat => {
                let period = 2 * size;
                let m = ((i % period) + period) % period;
                if m >= size {
                    period - 1 - m
                } else {
                    m
                }
            }
        }
    }
}

/// Longest side of an image gridtrace keeps (larger ones are halved while loading).
pub const MAX_IMAGE_SIDE: u32 = 16384;

/// Most texels over all images of a scene: 2^25, i.e. 128 MiB of 4-byte texels. The loader
/// halves the largest image until the scene fits, so the GPU heap (4 bindings of 128 MiB on
/// lavapipe) keeps at least three quarters of its room for the geometry.
pub const MAX_TEXELS: u64 = 1 << 25;

/// Texel coordinates are clamped to +-2^23 before `floor`: beyond that every f32 is an
/// integer, so the lookup is unchanged for any UV a model uses, and the i32 conversion never
/// overflows on either path.
pub const COORD_LIMIT: f32 = 8_388_608.0;

/// A decoded image: `width` x `height` texels, row-major, top row first (glTF's UV origin is
/// the image's top-left corner), each packed as RGBA8 in one little-endian u32 (red in the
/// low byte), as the image file stores them (sRGB-encoded for color images).
#[derive(Clone, Debug, PartialEq)]
pub struct Image {
    /// Width in texels.
    pub width: u32,
    /// Height in texels.
    pub height: u32,
    /// `width * height` packed texels.
    pub texels: Vec<u32>,
}

impl Image {
    /// An image of RGBA8 bytes (`width * height * 4` of them).
    pub fn from_rgba8(width: u32, height: u32, bytes: &[u8]) -> Image {
        let texels = bytes.chunks_exact(4).map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
        Image { width, height, texels }
    }

    /// This image at half its size on each side that is longer than one texel (each new
    /// texel the rounded mean of the 2 x 2 it covers; an odd last row or column is dropped).
    pub fn halved(&self) -> Image {
        let (w, h) = ((self.width / 2).max(1), (self.height / 2).max(1));
        let (sx, sy) = ((self.width > 1) as u32 + 1, (self.height > 1) as u32 + 1);
        let mut texels = Vec::with_capacity(w as usize * h as usize);
        for y in 0..h {
            for x in 0..w {
                let mut sum = [0u32; 4];
                for (dx, dy) in [(0, 0), (sx - 1, 0), (0, sy - 1), (sx - 1, sy - 1)] {
                    let t = self.texels[((y * sy + dy) * self.width + x * sx + dx) as usize];
                    for (c, s) in sum.iter_mut().enumerate() {
                        *s += t >> (8 * c) & 0xff;
                    }
                }
                texels.push(sum.iter().enumerate().fold(0, |acc, (c, s)| acc | ((s + 2) / 4) << (8 * c)));
            }
        }
        Image { width: w, height: h, texels }
    }
}

/// A glTF texture as one material slot uses it: an image, its sampler's wrap modes, and the
/// slot's `KHR_texture_transform`, if any. (Filtering is always bilinear: the samplers'
/// `magFilter`/`minFilter` are not read, and there are no mipmaps.)
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Texture {
    /// Index into `Scene::images`.
    pub image: u32,
    /// Wrap along U.
    pub wrap_s: Wrap,
    /// Wrap along V.
    pub wrap_t: Wrap,
    /// Applied to the texture coordinates before the lookup; `None`: none.
    pub transform: Option<UvTransform>,
}

/// `KHR_texture_transform`'s affine map of texture coordinates, as the 2 x 3 matrix
/// `translation * rotation * scale` of the extension's specification, row by row:
/// `u' = m[0] u + m[1] v + m[2]`, `v' = m[3] u + m[4] v + m[5]`. Made in f64 and rounded once, so
/// the GPU, which reads these six numbers, applies the very same map (texture.wgsl).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct UvTransform {
    /// The matrix, row by row.
    pub m: [f32; 6],
}

impl UvTransform {
    /// The map of `offset`, `rotation` (radians, counter-clockwise in UV space) and `scale`;
    /// `None` when it is the identity (no lookup pays for it).
    pub fn new(offset: [f32; 2], rotation: f32, scale: [f32; 2]) -> Option<UvTransform> {
        let (s, c) = (rotation as f64).sin_cos();
        let (sx, sy) = (scale[0] as f64, scale[1] as f64);
        let m = [c * sx, s * sy, offset[0] as f64, -s * sx, c * sy, offset[1] as f64].map(|x| x as f32);
        (m != [1.0, 0.0, 0.0, 0.0, 1.0, 0.0]).then_some(UvTransform { m })
    }

    /// `uv` mapped; twin: texture.wgsl `texture_transform_uv`.
    #[inline]
    pub fn apply(&self, uv: Vec2) -> Vec2 {
        let m = &self.m;
        Vec2::new(m[0] * uv.x + m[1] * uv.y + m[2], m[3] * uv.x + m[4] * uv.y + m[5])
    }
}

/// The textures of one material (indices into `Scene::textures`), with the factors glTF
/// multiplies them by.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct MaterialTextures {
    /// Multiplies `baseColorFactor`; sRGB.
    pub base_color: Option<u32>,
    /// Multiplies the emissive factor (and strength); sRGB.
    pub emissive: Option<u32>,
    /// Roughness in G, metallic in B; linear. Loaded and looked up, not yet used in shading.
    pub metallic_roughness: Option<u32>,
    /// `metallicFactor`, `roughnessFactor`.
    pub metallic_roughness_factor: [f32; 2],
}

/// The 256 linear values of the 8-bit sRGB codes, then the 256 of the plain 8-bit codes
/// (`i / 255`), each computed in f64 and rounded once: the table both paths decode texels with
/// (the GPU reads it from the heap), so no `pow` of either path enters the image.
pub fn decode_table() -> Vec<f32> {
    let srgb = (0..256).map(|i| {
        let c = i as f64 / 255.0;
        (if c <= 0.04045 { c / 12.92 } else { ((c + 0.055) / 1.055).powf(2.4) }) as f32
    });
    srgb.chain((0..256).map(|i| (i as f64 / 255.0) as f32)).collect()
}

/// Offset of the plain (linear) half of [`decode_table`].
pub const LINEAR_TABLE: u32 = 256;

impl Texture {
    /// The bilinearly filtered value at `uv` (glTF convention: (0, 0) the image's top-left
    /// corner, texel centres at half-integers). RGB through the sRGB half of `table` when
    /// `srgb`, else the linear half; alpha always linear. Twin: texture.wgsl `texture_sample`.
    pub fn sample(&self, images: &[Image], table: &[f32], uv: Vec2, srgb: bool) -> Vec4 {
        let uv = self.transform.map_or(uv, |t| t.apply(uv));
        let image = &images[self.image as usize];
        let (w, h) = (image.width as i32, image.height as i32);
        let x = (uv.x * image.width as f32 - 0.5).clamp(-COORD_LIMIT, COORD_LIMIT);
        let y = (uv.y * image.height as f32 - 0.5).clamp(-COORD_LIMIT, COORD_LIMIT);
        let (x0, y0) = (x.floor(), y.floor());
        let (fx, fy) = (x - x0, y - y0);
        let (xi, yi) = (x0 as i32, y0 as i32);
        let (i0, i1) = (self.wrap_s.apply(xi, w), self.wrap_s.apply(xi + 1, w));
        let (j0, j1) = (self.wrap_t.apply(yi, h), self.wrap_t.apply(yi + 1, h));
        let rgb = if srgb { 0 } else { LINEAR_TABLE as usize };
        let texel = |i: i32, j: i32| {
            let t = image.texels[(j * w + i) as usize];
            let byte = |c: u32| (t >> (8 * c) & 0xff) as usize;
            Vec4::new(
                table[rgb + byte(0)],
                table[rgb + byte(1)],
                table[rgb + byte(2)],
                table[LINEAR_TABLE as usize + byte(3)],
            )
        };
        let top = texel(i0, j0) * (1.0 - fx) + texel(i1, j0) * fx;
        let bottom = texel(i0, j1) * (1.0 - fx) + texel(i1, j1) * fx;
        top * (1.0 - fy) + bottom * fy
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn image(w: u32, h: u32, f: impl Fn(u32, u32) -> [u8; 4]) -> Image {
        let bytes: Vec<u8> = (0..h).flat_map(|y| (0..w).map(move |x| (x, y))).flat_map(|(x, y)| f(x, y)).collect();
        Image::from_rgba8(w, h, &bytes)
    }

    #[test]
    fn wrap_modes_fold_every_index_into_the_image() {
        let cases = [
            (Wrap::Repeat, [3, 0, 1, 2, 3, 0, 1]),
            (Wrap::ClampToEdge, [0, 0, 1, 2, 3, 3, 3]),
            (Wrap::MirroredRepeat, [0, 0, 1, 2, 3, 3, 2]),
        ];
        for (mode, expect) in cases {
            let got: Vec<i32> = [-1, 0, 1, 2, 3, 4, 5].iter().map(|&i| mode.apply(i, 4)).collect();
            assert_eq!(got, expect, "{mode:?}");
        }
        assert_eq!(Wrap::MirroredRepeat.apply(-5, 4), 3);
        assert_eq!(Wrap::Repeat.apply(i32::MIN / 2, 7), (i32::MIN / 2).rem_euclid(7));
    }

    #[test]
    fn texel_centres_read_exactly_and_midpoints_average() {
        let table = decode_table();
        let img = image(2, 2, |x, y| [if x == 1 { 255 } else { 0 }, if y == 1 { 255 } else { 0 }, 128, 255]);
        let t = Texture { image: 0, wrap_s: Wrap::ClampToEdge, wrap_t: Wrap::ClampToEdge, transform: None };
        let images = [img];
        // The centre of texel (1, 0): red 1, green 0.
        let c = t.sample(&images, &table, Vec2::new(0.75, 0.25), false);
        assert_eq!(c, Vec4::new(1.0, 0.0, table[LINEAR_TABLE as usize + 128], 1.0));
        // Between the four centres: the mean.
        let m = t.sample(&images, &table, Vec2::new(0.5, 0.5), false);
        assert_eq!((m.x, m.y), (0.5, 0.5));
        // sRGB 128 decodes to about 0.2158.
        let s = t.sample(&images, &table, Vec2::new(0.25, 0.25), true);
        assert!((s.z - 0.21586).abs() < 1e-4, "{s}");
        assert_eq!(s.w, 1.0);
        // Huge and negative UVs still land in the image.
        let r = Texture { wrap_s: Wrap::Repeat, wrap_t: Wrap::MirroredRepeat, ..t };
        for uv in [Vec2::new(-1e30, 1e30), Vec2::new(1e9, -3.25), Vec2::new(f32::MAX, f32::MIN)] {
            let v = r.sample(&images, &table, uv, true);
            assert!(v.is_finite() && v.min_element() >= 0.0 && v.max_element() <= 1.0, "{uv}: {v}");
        }
    }

    #[test]
    fn texture_transform_is_translation_rotation_scale() {
        assert_eq!(UvTransform::new([0.0, 0.0], 0.0, [1.0, 1.0]), None, "the identity costs nothing");
        // A quarter turn: u' = v, v' = -u, then scaled (2 along u, 3 along v) and offset.
        let t = UvTransform::new([0.5, -0.25], std::f32::consts::FRAC_PI_2, [2.0, 3.0]).unwrap();
        let p = t.apply(Vec2::new(0.25, 0.125));
        assert!((p - Vec2::new(3.0 * 0.125 + 0.5, -2.0 * 0.25 - 0.25)).abs().max_element() < 1e-6, "{p}");
        // Sampling through it is sampling the mapped coordinates.
        let table = decode_table();
        let img = image(4, 4, |x, y| [(x * 60) as u8, (y * 60) as u8, 0, 255]);
        let plain = Texture { image: 0, wrap_s: Wrap::Repeat, wrap_t: Wrap::Repeat, transform: None };
        let moved = Texture { transform: Some(t), ..plain };
        let uv = Vec2::new(0.3, 0.7);
        let images = [img];
        assert_eq!(moved.sample(&images, &table, uv, false), plain.sample(&images, &table, t.apply(uv), false));
    }

    #[test]
    fn decode_table_is_the_srgb_curve() {
        let t = decode_table();
        assert_eq!((t[0], t[255], t[256], t[511]), (0.0, 1.0, 0.0, 1.0));
        assert!((t[10] - 10.0 / 255.0 / 12.92).abs() < 1e-7);
        assert!(t[..256].windows(2).all(|w| w[0] < w[1]));
    }

    #[test]
    fn halving_averages_two_by_two_blocks() {
        let img = image(4, 3, |x, y| [(x * 60) as u8, (y * 100) as u8, 7, 255]);
        let half = img.halved();
        assert_eq!((half.width, half.height), (2, 1));
        assert_eq!(half.texels[0].to_le_bytes(), [30, 50, 7, 255]);
        let column = image(1, 4, |_, y| [(y * 10) as u8, 0, 0, 0]).halved();
        assert_eq!((column.width, column.height), (1, 2));
        assert_eq!(column.texels[1] & 0xff, 25);
    }
}
