//! Light arriving from `KHR_lights_punctual` lights, in the extension's units: point and spot
//! intensity in candela (irradiance I / d^2), directional in lux. Lambertian surfaces reflect
//! `albedo / pi * E * cos`.

use glam::Vec3;

use crate::scene::{Light, LightKind};

/// Light arriving at a point from one light, before the cosine and before shadowing.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Incident {
    /// Unit direction from the point towards the light.
    pub to_light: Vec3,
    /// Distance to the light (`f32::MAX` for directional lights).
    pub distance: f32,
    /// Irradiance on a surface facing the light, RGB.
    pub irradiance: Vec3,
}

/// Rec. 709 luminance, the weight of a light in the visibility AOV.
#[inline]
pub fn luminance(c: Vec3) -> f32 {
    0.2126 * c.x + 0.7152 * c.y + 0.0722 * c.z
}

/// The light `light` sends to point `p`, or `None` when it sends nothing (outside a spot cone,
/// beyond range, or at the light's own position).
pub fn incident_light(light: &Light, p: Vec3) -> Option<Incident> {
    let radiant = light.color * light.intensity;
    if light.kind == LightKind::Directional {
        return Some(Incident { to_light: -light.direction, distance: f32::MAX, irradiance: radiant });
    }
    let d = light.position - p;
    let dist2 = d.length_squared();
    if dist2 == 0.0 || !dist2.is_finite() {
        return None;
    }
    let dist = dist2.sqrt();
    let to_light = d / dist;
    // The extension's recommended range window: smooth cut-off at `range`.
    let window = match light.range {
        Some(r) if r > 0.0 => (1.0 - (dist / r).powi(4)).clamp(0.0, 1.0),
        _ => 1.0,
    };
    let mut e = radiant * (window / dist2);
    if let LightKind::Spot { inner_cone, outer_cone } = light.kind {
        let cos_outer = outer_cone.cos();
        let scale = 1.0 / (inner_cone.cos() - cos_outer).max(0.001);
        let offset = -cos_outer * scale;
        let cd = light.direction.dot(-to_light);
        let a = (cd * scale + offset).clamp(0.0, 1.0);
        e *= a * a;
    }
    (e != Vec3::ZERO).then_some(Incident { to_light, distance: dist, irradiance: e })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn point(intensity: f32) -> Light {
        Light {
            kind: LightKind::Point,
            position: Vec3::new(0.0, 2.0, 0.0),
            direction: -Vec3::Z,
            color: Vec3::ONE,
            intensity,
            range: None,
        }
    }

    #[test]
    fn point_light_falls_off_with_inverse_square() {
        let i = incident_light(&point(8.0), Vec3::ZERO).unwrap();
        assert_eq!(i.irradiance, Vec3::splat(2.0));
        assert_eq!(i.to_light, Vec3::Y);
        assert_eq!(i.distance, 2.0);
    }

    #[test]
    fn spot_light_is_zero_outside_its_cone_and_full_inside() {
        let mut spot = point(4.0);
        spot.direction = -Vec3::Y;
        spot.kind = LightKind::Spot { inner_cone: 0.2, outer_cone: 0.4 };
        assert_eq!(incident_light(&spot, Vec3::ZERO).unwrap().irradiance, Vec3::ONE);
        assert!(incident_light(&spot, Vec3::new(5.0, 0.0, 0.0)).is_none());
    }
}
