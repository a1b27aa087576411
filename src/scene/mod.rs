//! The scene as gridtrace models it: world-space triangles, per-triangle materials, lights and
//! cameras. Tracers only ever see this type, never `gltf` types (the loader converts).

pub mod animation;
mod gltf_data;
mod gltf_images;
mod gltf_load;
pub mod procedural;
pub mod texture;

pub use gltf_load::{load, LoadOptions};
pub use texture::{Image, MaterialTextures, Texture, UvTransform, Wrap};

use glam::{Vec2, Vec3};

use crate::camera::Camera;
use crate::geometry::Aabb;

/// Lambertian surface description taken from glTF's `pbrMetallicRoughness`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Material {
    /// Linear RGB albedo (`baseColorFactor.rgb`).
    pub base_color: Vec3,
    /// Linear RGB emitted radiance (`emissiveFactor` times `KHR_materials_emissive_strength`).
    pub emissive: Vec3,
}

impl Default for Material {
    /// glTF's default material: white, not emissive.
    fn default() -> Self {
        Material { base_color: Vec3::ONE, emissive: Vec3::ZERO }
    }
}

/// The ray-tree part of a perfectly smooth material (`roughnessFactor` 0): the glTF
/// metallic-roughness model's mirror and dielectric layers, and `KHR_materials_transmission`,
/// `KHR_materials_ior` and `KHR_materials_volume`. Materials with roughness above 0 have none:
/// below [`GLOSSY_MAX`] they are [`Glossy`], otherwise Lambertian. See `render::ray_tree` for
/// how a hit splits its light between the lobes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Specular {
    /// `metallicFactor`: the weight of the metal (mirror tinted by the base color, F0 = base
    /// color, Schlick's Fresnel).
    pub metallic: f32,
    /// `transmissionFactor`: of the dielectric's light not reflected, the part transmitted
    /// (tinted by the base color) rather than diffusely reflected.
    pub transmission: f32,
    /// Index of refraction (`KHR_materials_ior`, default 1.5).
    pub ior: f32,
    /// No `KHR_materials_volume` (or `thicknessFactor` 0): a thin wall, whose transmitted rays
    /// go straight on; otherwise the boundary of a volume, which refracts them.
    pub thin: bool,
    /// Absorption coefficient per unit length inside the volume, `-ln(attenuationColor) /
    /// attenuationDistance` (zero without attenuation or for thin walls).
    pub attenuation: Vec3,
}

/// Roughness at or below which a material is perfectly smooth (mirror and glass rays): only
/// exactly 0. Any roughness above it blurs a reflection by a visible angle, which perfect
/// rays cannot show: below [`GLOSSY_MAX`] such materials are [`Glossy`], above it Lambertian.
pub const SMOOTH_ROUGHNESS: f32 = 0.0;

/// Roughness (per hit: `roughnessFactor` times the metallic-roughness texture's G) from which
/// a material is Lambertian, as before the glossy model: glossy (GGX) only where
/// `0 < roughness < GLOSSY_MAX`. At 0.75 GGX's lobe (alpha = roughness^2 = 0.56) is already
/// about 50 degrees wide at half its peak: a sheen that shows no reflected image, which the
/// Lambertian lobe stands in for without a ray. glTF's default roughness 1, which most models
/// leave as it is, and the rough materials of the shared benchmark models (Sponza's 0.78 and
/// 0.9) stay Lambertian, so their images, rays and timings do not change (docs/design.md).
pub const GLOSSY_MAX: f32 = 0.75;

/// Smallest roughness the GGX model is evaluated at: a texture's G of 0, or a factor below
/// this, is taken as this (alpha 0.0025), where f32 still resolves the distribution's peak
/// (`alpha^2` stays 50 times above f32's epsilon).
pub const MIN_GLOSSY_ROUGHNESS: f32 = 0.05;

/// The glossy part of a rough material (`0 < roughnessFactor`, and below [`GLOSSY_MAX`] or
/// with a metallic-roughness texture that may bring it below): glTF's metallic-roughness BRDF
/// with a GGX (Trowbridge-Reitz) specular lobe, evaluated per hit from these factors times the
/// texture (`Scene::glossy_at`). `render::ray_tree` shades and samples it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Glossy {
    /// `metallicFactor`.
    pub metallic: f32,
    /// `roughnessFactor`.
    pub roughness: f32,
}

/// A glossy material at one point: what shading and the glossy rays need.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GlossyPoint {
    /// Base color (F0 of the metal, albedo of the dielectric's diffuse part).
    pub base: Vec3,
    /// Metallic, per hit.
    pub metallic: f32,
    /// GGX alpha: the roughness (at least [`MIN_GLOSSY_ROUGHNESS`]) squared.
    pub alpha: f32,
}

/// The GGX alpha of per-hit `roughness`, or `None` where it is Lambertian (at or above
/// [`GLOSSY_MAX`], or not a number). Twin: shading.wgsl `shading_glossy_alpha`.
#[inline]
pub fn glossy_alpha(roughness: f32) -> Option<f32> {
    (roughness < GLOSSY_MAX).then(|| {
        let r = roughness.max(MIN_GLOSSY_ROUGHNESS);
        r * r
    })
}

/// What kind of punctual light, with the parameters that kind needs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum LightKind {
    /// Emits in all directions from `position`; intensity in candela.
    Point,
    /// A cone around `direction`; intensity in candela, smooth falloff between the cone angles
    /// (radians) as `KHR_lights_punctual` defines it.
    Spot {
        /// Angle from the axis where falloff starts.
        inner_cone: f32,
        /// Angle from the axis where the light reaches zero.
        outer_cone: f32,
    },
    /// Parallel light travelling along `direction`; intensity in lux.
    Directional,
}

/// A `KHR_lights_punctual` light placed in world space.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Light {
    /// Point, spot or directional.
    pub kind: LightKind,
    /// World position (unused for directional lights).
    pub position: Vec3,
    /// Unit direction the light travels along (spot axis, directional travel); unused for points.
    pub direction: Vec3,
    /// Linear RGB color.
    pub color: Vec3,
    /// Candela for point and spot lights, lux for directional lights.
    pub intensity: f32,
    /// Range after which a point or spot light is cut off (`None`: infinite).
    pub range: Option<f32>,
}

/// Triangles in world space, in the order the loader met them (scene nodes depth first,
/// primitives in order). A triangle's index in `triangles` is its global primitive id.
#[derive(Clone, Debug, Default)]
pub struct Scene {
    /// World-space vertex positions.
    pub positions: Vec<Vec3>,
    /// World-space per-vertex normals, parallel to `positions`; empty when no primitive had
    /// normals. A zero vector marks a vertex of a primitive without normals (shaded flat).
    pub normals: Vec<Vec3>,
    /// Vertex indices of each triangle.
    pub triangles: Vec<[u32; 3]>,
    /// Index into `materials` for each triangle.
    pub triangle_materials: Vec<u32>,
    /// Materials; always at least one.
    pub materials: Vec<Material>,
    /// Punctual lights in world space.
    pub lights: Vec<Light>,
    /// Cameras found in the scene, in node order.
    pub cameras: Vec<Camera>,
    /// Each camera's `aspectRatio` (width / height), when the file gives one; parallel to `cameras`.
    pub camera_aspect_ratios: Vec<Option<f32>>,
    /// Human-readable notes the loader produced (ignored features, defaults applied).
    pub warnings: Vec<String>,
    /// World position of this scene's origin: the loader recentres a scene that lies far from
    /// the world origin (positions, cameras and lights are then relative to this point).
    pub origin: glam::DVec3,
    /// Per-vertex `TEXCOORD_0`, parallel to `positions`; empty when no material has a texture
    /// (a vertex of a primitive without texture coordinates has (0, 0)).
    pub texcoords: Vec<Vec2>,
    /// Decoded images, only those some material's texture uses.
    pub images: Vec<Image>,
    /// Textures (an image and its wrap modes); empty in a scene without textures.
    pub textures: Vec<Texture>,
    /// Each material's textures, parallel to `materials`; empty when no material has one.
    pub material_textures: Vec<MaterialTextures>,
    /// [`texture::decode_table`] when the scene has textures, else empty.
    pub texel_table: Vec<f32>,
    /// Each material's ray-tree part, parallel to `materials` (`None`: Lambertian); empty
    /// when no material is perfectly smooth, and then no secondary ray is ever traced.
    pub specular: Vec<Option<Specular>>,
    /// Each material's glossy part, parallel to `materials` (`None`: not glossy); empty when no
    /// material is glossy, and then no glossy code runs (`HAS_GLOSSY` on the GPU).
    pub glossy: Vec<Option<Glossy>>,
    /// The time (`--time`, seconds) the scene's node animations were evaluated at, where it was
    /// loaded with one and has animations; `None` for the nodes' own transforms.
    pub posed_at: Option<f32>,
}

impl Scene {
    /// The three world-space corners of triangle `id`.
    #[inline]
    pub fn triangle(&self, id: u32) -> [Vec3; 3] {
        let [a, b, c] = self.triangles[id as usize];
        [self.positions[a as usize], self.positions[b as usize], self.positions[c as usize]]
    }

    /// Number of triangles, degenerate ones included.
    pub fn triangle_count(&self) -> usize {
        self.triangles.len()
    }

    /// True when triangle `id` has zero area (repeated or collinear vertices) and can never be hit.
    pub fn is_degenerate(&self, id: u32) -> bool {
        let [a, b, c] = self.triangles[id as usize];
        if a == b || b == c || a == c {
            return true;
        }
        let [p0, p1, p2] = self.triangle(id);
        (p1 - p0).cross(p2 - p0) == Vec3::ZERO
    }

    /// Bounding box of all vertices that belong to triangles.
    pub fn bounds(&self) -> Aabb {
        let mut b = Aabb::EMPTY;
        for t in &self.triangles {
            for &v in t {
                b.grow(self.positions[v as usize]);
            }
        }
        b
    }

    /// True when some material samples a texture: the tracers then look texels up per hit
    /// (`HAS_TEXTURES` on the GPU); otherwise no texture code runs at all.
    pub fn has_textures(&self) -> bool {
        !self.textures.is_empty()
    }

    /// True when some material is a mirror or glass ([`Specular`]): the tracers then follow
    /// the recursive ray tree (`HAS_RAY_TREE` on the GPU); otherwise no ray-tree code runs.
    pub fn has_ray_tree(&self) -> bool {
        self.specular.iter().any(Option::is_some)
    }

    /// The ray-tree part of material `index`, if it has one.
    #[inline]
    pub fn specular_of(&self, index: u32) -> Option<&Specular> {
        self.specular.get(index as usize).and_then(Option::as_ref)
    }

    /// True when some material is glossy ([`Glossy`]): shading then evaluates the GGX BRDF at
    /// its hits, and glossy rays may follow (`HAS_GLOSSY` on the GPU).
    pub fn has_glossy(&self) -> bool {
        self.glossy.iter().any(Option::is_some)
    }

    /// The glossy part of material `index`, if it has one.
    #[inline]
    pub fn glossy_of(&self, index: u32) -> Option<&Glossy> {
        self.glossy.get(index as usize).and_then(Option::as_ref)
    }

    /// Triangle `prim`'s glossy material at barycentric weights `w`, `u`, `v` with base color
    /// `base` (from [`Scene::material_at`]): metallic and roughness are the factors times the
    /// metallic-roughness texture's B and G there ([`Scene::metallic_roughness_at`]'s
    /// arithmetic); `None` where the material is not glossy or the roughness there is
    /// [`GLOSSY_MAX`] or more (Lambertian). Twin: shading.wgsl `shading_glossy_at`.
    #[inline]
    pub fn glossy_at(&self, prim: u32, w: f32, u: f32, v: f32, base: Vec3) -> Option<GlossyPoint> {
        let index = self.triangle_materials[prim as usize];
        let g = self.glossy_of(index)?;
        let (mut metallic, mut roughness) = (g.metallic, g.roughness);
        if let Some(t) = self.material_textures.get(index as usize).and_then(|t| t.metallic_roughness) {
            let uv = self.texcoord_at(prim, w, u, v);
            let texel = self.textures[t as usize].sample(&self.images, &self.texel_table, uv, false);
            metallic *= texel.z;
            roughness *= texel.y;
        }
        glossy_alpha(roughness).map(|alpha| GlossyPoint { base, metallic, alpha })
    }

    /// Triangle `prim`'s texture coordinates at barycentric weights `w`, `u`, `v` of its three
    /// corners (the weights the hit point is interpolated with, in the same order).
    pub fn texcoord_at(&self, prim: u32, w: f32, u: f32, v: f32) -> Vec2 {
        let [a, b, c] = self.triangles[prim as usize];
        let t = &self.texcoords;
        t[a as usize] * w + t[b as usize] * u + t[c as usize] * v
    }

    /// The material of triangle `prim` at barycentric weights `w`, `u`, `v`: its base color and
    /// emission multiplied by their textures there (sRGB-decoded, bilinear), or the material's
    /// factors unchanged where it has no texture. Twin: shading.wgsl `shading_begin`.
    #[inline]
    pub fn material_at(&self, prim: u32, w: f32, u: f32, v: f32) -> Material {
        let index = self.triangle_materials[prim as usize] as usize;
        let mut material = self.materials[index];
        if let Some(textures) = self.material_textures.get(index) {
            if textures.base_color.is_some() || textures.emissive.is_some() {
                let uv = self.texcoord_at(prim, w, u, v);
                if let Some(t) = textures.base_color {
                    let texel = self.textures[t as usize].sample(&self.images, &self.texel_table, uv, true);
                    material.base_color *= texel.truncate();
                }
                if let Some(t) = textures.emissive {
                    let texel = self.textures[t as usize].sample(&self.images, &self.texel_table, uv, true);
                    material.emissive *= texel.truncate();
                }
            }
        }
        material
    }

    /// Metallic (x) and roughness (y) of triangle `prim` at barycentric weights `w`, `u`, `v`:
    /// the factors times the texture's B and G channels where the material has one; (1, 1),
    /// glTF's default factors, in a scene without textures, which keeps no factors here
    /// ([`Scene::glossy_at`] reads a glossy material's from [`Scene::glossy`]). Twin:
    /// texture.wgsl `texture_metallic_roughness`.
    pub fn metallic_roughness_at(&self, prim: u32, w: f32, u: f32, v: f32) -> Vec2 {
        let index = self.triangle_materials[prim as usize] as usize;
        let Some(textures) = self.material_textures.get(index) else { return Vec2::new(1.0, 1.0) };
        let [metallic, roughness] = textures.metallic_roughness_factor;
        match textures.metallic_roughness {
            Some(t) => {
                let uv = self.texcoord_at(prim, w, u, v);
                let texel = self.textures[t as usize].sample(&self.images, &self.texel_table, uv, false);
                Vec2::new(metallic * texel.z, roughness * texel.y)
            }
            None => Vec2::new(metallic, roughness),
        }
    }

    /// Bytes of texels the scene holds (4 per texel).
    pub fn texel_bytes(&self) -> u64 {
        self.images.iter().map(|i| i.texels.len() as u64 * 4).sum()
    }

    /// A triangle soup with the default material: handy for tests and generated scenes.
    pub fn from_triangles(tris: &[[Vec3; 3]]) -> Scene {
        let mut scene = Scene { materials: vec![Material::default()], ..Default::default() };
        for t in tris {
            let base = scene.positions.len() as u32;
            scene.positions.extend_from_slice(t);
            scene.triangles.push([base, base + 1, base + 2]);
            scene.triangle_materials.push(0);
        }
        scene
    }
}

/// Image size when the user gives neither width nor height.
pub const DEFAULT_WIDTH: u32 = 640;

/// Fills in a missing width or height from the camera's aspect ratio (4:3 without one).
pub fn image_size(width: Option<u32>, height: Option<u32>, aspect: Option<f32>) -> (u32, u32) {
    let aspect = aspect.filter(|a| a.is_finite() && *a > 0.0).unwrap_or(4.0 / 3.0) as f64;
    let h_for = |w: u32| ((w as f64 / aspect).round() as u32).max(1);
    let w_for = |h: u32| ((h as f64 * aspect).round().min(u32::MAX as f64) as u32).max(1);
    match (width, height) {
        (Some(w), Some(h)) => (w, h),
        (Some(w), None) => (w, h_for(w)),
        (None, Some(h)) => (w_for(h), h),
        (None, None) => (DEFAULT_WIDTH, h_for(DEFAULT_WIDTH)),
    }
}

/// Vertical field of view of the default camera.
pub const DEFAULT_FOV_DEGREES: f32 = 45.0;

impl Scene {
    /// A camera framing the scene's bounding box from the front, slightly above and to the side.
    pub fn default_camera(&self) -> Camera {
        let b = self.bounds();
        let radius = (b.extent().length() * 0.5).max(1e-6);
        let yfov = DEFAULT_FOV_DEGREES.to_radians();
        let distance = radius / (yfov * 0.5).sin() * 1.02;
        let dir = Vec3::new(0.45, 0.35, 1.0).normalize();
        Camera { eye: b.center() + dir * distance, target: b.center(), up: Vec3::Y, yfov }
    }

    /// A white point light near `camera`'s eye, lifted along its up vector as far as
    /// `unblocked(eye, position)` allows (the light must see the eye, or the view is all shadow),
    /// bright enough that a white surface facing it at the scene's centre reflects radiance 1/4:
    /// surfaces nearer the light (the light sits by the eye) then stay below white. With
    /// radiance 1 there, Sponza's foreground rendered as solid white.
    pub fn default_light(&self, camera: &Camera, unblocked: impl Fn(Vec3, Vec3) -> bool) -> Light {
        let b = self.bounds();
        let up = camera.up.normalize_or_zero() * b.extent().length();
        let position = [0.25, 0.1, 0.03]
            .iter()
            .map(|&f| camera.eye + up * f)
            .find(|&p| unblocked(camera.eye, p))
            .unwrap_or(camera.eye);
        self.point_light_at(position)
    }

    /// A white point light at `position`, as bright as [`Scene::default_light`] makes its own
    /// (a white surface facing it at the scene's centre reflects radiance 1/4).
    pub fn point_light_at(&self, position: Vec3) -> Light {
        let d2 = (self.bounds().center() - position).length_squared().max(1e-12);
        Light {
            kind: LightKind::Point,
            position,
            direction: -Vec3::Z,
            color: Vec3::ONE,
            intensity: 0.25 * std::f32::consts::PI * d2,
            range: None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn image_size_follows_the_camera_aspect_ratio() {
        assert_eq!(image_size(None, None, None), (640, 480));
        assert_eq!(image_size(None, None, Some(16.0 / 9.0)), (640, 360));
        assert_eq!(image_size(Some(100), None, Some(2.0)), (100, 50));
        assert_eq!(image_size(None, Some(100), Some(2.0)), (200, 100));
        assert_eq!(image_size(Some(30), Some(20), Some(2.0)), (30, 20));
        assert_eq!(image_size(Some(1), None, Some(1e9)), (1, 1));
    }

    #[test]
    fn default_camera_sees_the_whole_box() {
        let s = Scene::from_triangles(&[[Vec3::ZERO, Vec3::X * 10.0, Vec3::Y * 3.0]]);
        let cam = s.default_camera();
        let frame = cam.frame(64, 64).unwrap();
        let b = s.bounds();
        // Every box corner projects inside the image: the angle to the view axis is within the half fov.
        for i in 0..8 {
            let corner = Vec3::new(
                if i & 1 == 0 { b.min.x } else { b.max.x },
                if i & 2 == 0 { b.min.y } else { b.max.y },
                if i & 4 == 0 { b.min.z } else { b.max.z },
            );
            let d = (corner - cam.eye).normalize();
            assert!(d.dot(frame.forward).acos() < cam.yfov * 0.5, "corner {corner:?}");
        }
    }
}
