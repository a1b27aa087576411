//! Generated scenes: a height field of any triangle count under one fixed camera and light,
//! so that render time can be measured against triangle count with everything else equal.

use glam::Vec3;

use super::{Light, LightKind, Material, Scene};
use crate::camera::Camera;

/// The height of the generated surface over `(x, z)` in `[-1, 1]^2`: smooth hills with finer
/// ripples, the same surface at every tessellation.
pub fn height(x: f32, z: f32) -> f32 {
    0.18 * (2.5 * x).sin() * (2.0 * z).cos() + 0.04 * (9.0 * x + 7.0 * z).sin()
}

/// Quads per side of a height field with about `triangles` triangles (two per quad, at least one quad).
pub fn height_field_side(triangles: usize) -> usize {
    ((triangles as f64 / 2.0).sqrt().round() as usize).max(1)
}

/// A height field over `[-1, 1]^2` (y up) of `2 n^2` triangles, `n` = [`height_field_side`],
/// shaded flat, with one camera looking at it obliquely from above and one point light; the
/// camera, light and surface are the same for every `triangles`, so only the tessellation changes.
pub fn height_field(triangles: usize) -> Scene {
    let n = height_field_side(triangles);
    let side = n + 1;
    let mut positions = Vec::with_capacity(side * side);
    for j in 0..side {
        for i in 0..side {
            let x = -1.0 + 2.0 * i as f32 / n as f32;
            let z = -1.0 + 2.0 * j as f32 / n as f32;
            positions.push(Vec3::new(x, height(x, z), z));
        }
    }
    let mut tris = Vec::with_capacity(2 * n * n);
    for j in 0..n {
        for i in 0..n {
            let a = (j * side + i) as u32;
            let b = a + 1;
            let c = a + side as u32;
            let d = c + 1;
            tris.push([a, c, b]);
            tris.push([b, c, d]);
        }
    }
    let camera = Camera {
        eye: Vec3::new(0.0, 1.3, 2.1),
        target: Vec3::new(0.0, -0.1, 0.0),
        up: Vec3::Y,
        yfov: 45f32.to_radians(),
    };
    let light_position = Vec3::new(1.2, 2.0, 1.4);
    let light = Light {
        kind: LightKind::Point,
        position: light_position,
        direction: -Vec3::Y,
        color: Vec3::ONE,
        // A white surface at the centre facing the light reflects radiance 1.
        intensity: std::f32::consts::PI * light_position.length_squared(),
        range: None,
    };
    Scene {
        positions,
        normals: Vec::new(),
        triangle_materials: vec![0; tris.len()],
        triangles: tris,
        materials: vec![Material { base_color: Vec3::new(0.8, 0.62, 0.4), emissive: Vec3::ZERO }],
        lights: vec![light],
        cameras: vec![camera],
        camera_aspect_ratios: vec![None],
        warnings: Vec::new(),
        origin: glam::DVec3::ZERO,
        ..Scene::default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn height_field_has_the_asked_triangle_count_and_no_degenerate_triangle() {
        assert_eq!(height_field_side(1), 1);
        assert_eq!(height_field_side(2_000), 32);
        assert_eq!(height_field_side(4_000_000), 1414);
        let s = height_field(2_000);
        assert_eq!(s.triangle_count(), 2 * 32 * 32);
        assert!((0..s.triangle_count() as u32).all(|t| !s.is_degenerate(t)));
        let b = s.bounds();
        assert!((b.min.x + 1.0).abs() < 1e-6 && (b.max.z - 1.0).abs() < 1e-6, "{b:?}");
        // Every triangle faces up (counter-clockwise seen from above), so none is seen from behind.
        assert!((0..s.triangle_count() as u32).all(|t| {
            let [a, b, c] = s.triangle(t);
            (b - a).cross(c - a).y > 0.0
        }));
    }
}
