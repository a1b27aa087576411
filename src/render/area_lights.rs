//! Emissive triangles as area lights (`--light-samples N`): all emissive triangles of a scene
//! form one area light, sampled N times per shaded point, each sample choosing a triangle in
//! proportion to its power (area x luminance of its emission) and a point uniformly on it.
//! A scene without emissive triangles builds nothing and pays nothing. A triangle whose emission
//! is textured is chosen by its factor's power (a bound of the texture's), and a sample adds the
//! factor times the texture at its point, so the estimate stays unbiased.

use glam::Vec3;

use super::luminance;
use crate::scene::Scene;

/// The emissive triangles of a scene and the distribution they are sampled from.
#[derive(Clone, Debug)]
pub struct AreaLights {
    /// Ids of the emissive, non-degenerate triangles.
    pub triangles: Vec<u32>,
    /// Running sum of their powers (area x luminance), for choosing one by power.
    pub cumulative_power: Vec<f32>,
    /// Their areas.
    pub areas: Vec<f32>,
}

/// One point sampled on the area light.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LightSample {
    /// The emitting triangle.
    pub triangle: u32,
    /// The point on it.
    pub point: Vec3,
    /// Its unit geometric normal (by winding; emission is two-sided).
    pub normal: Vec3,
    /// Density of the point per unit area: P(triangle) / area.
    pub pdf_area: f32,
    /// The point's barycentric weight of the triangle's corner 0 (for its texture coordinates,
    /// where the emission is textured).
    pub b0: f32,
    /// Its weight of corner 1.
    pub b1: f32,
    /// Its weight of corner 2 (`1 - b0 - b1`).
    pub b2: f32,
}

impl AreaLights {
    /// The scene's emissive triangles, or None when it has none.
    pub fn from_scene(scene: &Scene) -> Option<AreaLights> {
        let (mut triangles, mut cumulative_power, mut areas) = (Vec::new(), Vec::new(), Vec::new());
        let mut total = 0.0f32;
        for id in 0..scene.triangle_count() as u32 {
            let emissive = scene.materials[scene.triangle_materials[id as usize] as usize].emissive;
            if emissive == Vec3::ZERO || scene.is_degenerate(id) {
                continue;
            }
            let t = scene.triangle(id);
            let area = 0.5 * (t[1] - t[0]).cross(t[2] - t[0]).length();
            let power = area * luminance(emissive);
            if !(power > 0.0 && power.is_finite()) {
                continue;
            }
            total += power;
            triangles.push(id);
            cumulative_power.push(total);
            areas.push(area);
        }
        (!triangles.is_empty()).then_some(AreaLights { triangles, cumulative_power, areas })
    }

    /// The point of the area light that uniform numbers `u` in [0, 1) select.
    pub fn sample(&self, corners: &[[Vec3; 3]], u: [f32; 3]) -> LightSample {
        let total = *self.cumulative_power.last().expect("an area light has triangles");
        let target = u[0] * total;
        let k = self.cumulative_power.partition_point(|&c| c <= target).min(self.triangles.len() - 1);
        let previous = if k == 0 { 0.0 } else { self.cumulative_power[k - 1] };
        let probability = (self.cumulative_power[k] - previous) / total;
        let id = self.triangles[k];
        let t = corners[id as usize];
        // Uniform on the triangle: sqrt-warped barycentrics.
        let su = u[1].sqrt();
        let (b0, b1) = (1.0 - su, u[2] * su);
        let b2 = 1.0 - b0 - b1;
        let point = t[0] * b0 + t[1] * b1 + t[2] * b2;
        let normal = (t[1] - t[0]).cross(t[2] - t[0]).normalize();
        LightSample { triangle: id, point, normal, pdf_area: probability / self.areas[k], b0, b1, b2 }
    }
}

/// A well-mixed 32-bit hash (Chris Wellons' lowbias32).
#[inline]
pub fn hash32(mut x: u32) -> u32 {
    x ^= x >> 16;
    x = x.wrapping_mul(0x7feb_352d);
    x ^= x >> 15;
    x = x.wrapping_mul(0x846c_a68b);
    x ^ (x >> 16)
}

/// The random stream of one camera sample: pixel (`x`, `y`), sample `s` (u32::MAX for the
/// centre ray), the render's seed.
pub fn stream_key(x: u32, y: u32, s: u32, seed: u64) -> u32 {
    hash32(hash32(hash32(x ^ (seed as u32)) ^ y ^ ((seed >> 32) as u32)) ^ s)
}

/// Number `j` of light sample `k` of a stream, uniform in [0, 1) on a 2^-24 grid.
#[inline]
pub fn uniform(key: u32, k: u32, j: u32) -> f32 {
    (hash32(key ^ hash32(3 * k + j)) >> 8) as f32 * (1.0 / (1u32 << 24) as f32)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::Material;

    #[test]
    fn triangles_are_chosen_by_power_and_points_stay_on_them() {
        let mut scene = Scene::from_triangles(&[
            [Vec3::ZERO, Vec3::X, Vec3::Y],                              // area 0.5, emission 1
            [Vec3::Z, Vec3::Z + Vec3::X * 2.0, Vec3::Z + Vec3::Y * 2.0], // area 2, emission 1
            [Vec3::splat(5.0), Vec3::splat(5.0) + Vec3::X, Vec3::splat(5.0) + Vec3::Y], // not emissive
        ]);
        scene.materials.push(Material { base_color: Vec3::ONE, emissive: Vec3::ONE });
        scene.triangle_materials = vec![1, 1, 0];
        let lights = AreaLights::from_scene(&scene).unwrap();
        assert_eq!(lights.triangles, vec![0, 1]);
        let corners: Vec<[Vec3; 3]> = (0..3).map(|i| scene.triangle(i)).collect();
        let mut counts = [0usize; 2];
        for i in 0..10_000u32 {
            let u = [uniform(i, 0, 0), uniform(i, 0, 1), uniform(i, 0, 2)];
            let s = lights.sample(&corners, u);
            counts[s.triangle as usize] += 1;
            let t = corners[s.triangle as usize];
            assert!((s.point.z - t[0].z).abs() < 1e-6 && s.point.x >= -1e-6 && s.point.y >= -1e-6);
            // P(triangle) / area: 0.2 / 0.5 and 0.8 / 2.
            assert!((s.pdf_area - 0.4).abs() < 1e-5, "{}", s.pdf_area);
        }
        // Power 0.5 : 2, so 20% : 80% of the samples.
        assert!((counts[0] as f64 / 10_000.0 - 0.2).abs() < 0.02, "{counts:?}");
        scene.triangle_materials = vec![0, 0, 0];
        assert!(AreaLights::from_scene(&scene).is_none(), "no emissive triangle, no area light");
    }
}
