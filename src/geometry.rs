//! Rays, boxes and the two intersection tests every tracer shares. Ray/triangle lives here and
//! only here, so the robustness work (watertight intersection) has one place to change.

use glam::Vec3;

/// An axis-aligned box; `EMPTY` has min > max so that growing it by any point gives that point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Aabb {
    /// Smallest corner.
    pub min: Vec3,
    /// Largest corner.
    pub max: Vec3,
}

impl Aabb {
    /// The empty box.
    pub const EMPTY: Aabb = Aabb { min: Vec3::splat(f32::INFINITY), max: Vec3::splat(f32::NEG_INFINITY) };

    /// Grows the box to contain `p`.
    #[inline]
    pub fn grow(&mut self, p: Vec3) {
        self.min = self.min.min(p);
        self.max = self.max.max(p);
    }

    /// The box of a triangle.
    #[inline]
    pub fn of_triangle(t: &[Vec3; 3]) -> Aabb {
        Aabb { min: t[0].min(t[1]).min(t[2]), max: t[0].max(t[1]).max(t[2]) }
    }

    /// True when no point was ever added.
    pub fn is_empty(&self) -> bool {
        self.min.x > self.max.x || self.min.y > self.max.y || self.min.z > self.max.z
    }

    /// Edge lengths.
    pub fn extent(&self) -> Vec3 {
        self.max - self.min
    }

    /// Centre point.
    pub fn center(&self) -> Vec3 {
        (self.min + self.max) * 0.5
    }
}

/// A ray with a unit direction; distances `t` are measured along that unit direction.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ray {
    /// Start point.
    pub origin: Vec3,
    /// Unit direction.
    pub dir: Vec3,
    /// Per-axis reciprocal of `dir`, with 0 for zero or denormal components (the axis is treated
    /// as parallel: no inf or NaN ever enters the traversal, as WGSL does not promise them).
    pub inv_dir: Vec3,
}

impl Ray {
    /// Makes a ray; `dir` should already be normalized.
    #[inline]
    pub fn new(origin: Vec3, dir: Vec3) -> Ray {
        Ray { origin, dir, inv_dir: Vec3::new(safe_recip(dir.x), safe_recip(dir.y), safe_recip(dir.z)) }
    }

    /// The point at distance `t`.
    #[inline]
    pub fn at(&self, t: f32) -> Vec3 {
        self.origin + self.dir * t
    }

    /// True when origin and direction are finite.
    pub fn is_finite(&self) -> bool {
        self.origin.is_finite() && self.dir.is_finite()
    }
}

/// `1/x`, or 0 when `x` is zero, `-0` or denormal (the axis is then treated as parallel). The
/// reciprocal of every normal float is finite, so no infinity is ever made; and deciding on `x`
/// rather than on the result gives the same answer on GPUs, where denormals are unspecified.
#[inline]
pub fn safe_recip(x: f32) -> f32 {
    if x.abs() < f32::MIN_POSITIVE {
        0.0
    } else {
        1.0 / x
    }
}

/// Slab test: the parametric interval `[t_enter, t_exit]` where the ray is inside `b`, clipped to
/// `[t_min, t_max]`, or `None`. Axes with a zero reciprocal are parallel: inside the slab or a miss.
#[inline]
pub fn ray_box(ray: &Ray, b: &Aabb, t_min: f32, t_max: f32) -> Option<(f32, f32)> {
    let mut t0 = t_min;
    let mut t1 = t_max;
    for a in 0..3 {
        let o = ray.origin[a];
        let inv = ray.inv_dir[a];
        if inv == 0.0 {
            if o < b.min[a] || o > b.max[a] {
                return None;
            }
            continue;
        }
        let mut near = (b.min[a] - o) * inv;
        let mut far = (b.max[a] - o) * inv;
        if near > far {
            std::mem::swap(&mut near, &mut far);
        }
        t0 = t0.max(near);
        t1 = t1.min(far);
    }
    (t0 <= t1).then_some((t0, t1))
}

/// A ray/triangle hit: distance and barycentrics of corners 1 and 2.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TriangleHit {
    /// Distance along the unit direction.
    pub t: f32,
    /// Barycentric weight of corner 1.
    pub u: f32,
    /// Barycentric weight of corner 2.
    pub v: f32,
}

/// Moller-Trumbore ray/triangle test, two-sided, accepting `t` in `(t_min, t_max]`.
/// The operation order is written out (no fused multiply-add) to match the WGSL twin.
#[inline]
pub fn intersect_triangle(ray: &Ray, tri: &[Vec3; 3], t_min: f32, t_max: f32) -> Option<TriangleHit> {
    let e1 = tri[1] - tri[0];
    let e2 = tri[2] - tri[0];
    let pvec = ray.dir.cross(e2);
    let det = e1.dot(pvec);
    if det == 0.0 {
        return None;
    }
    let inv_det = 1.0 / det;
    let tvec = ray.origin - tri[0];
    let u = tvec.dot(pvec) * inv_det;
    if !(0.0..=1.0).contains(&u) {
        return None;
    }
    let qvec = tvec.cross(e1);
    let v = ray.dir.dot(qvec) * inv_det;
    if v < 0.0 || u + v > 1.0 {
        return None;
    }
    let t = e2.dot(qvec) * inv_det;
    (t > t_min && t <= t_max).then_some(TriangleHit { t, u, v })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_entry_from_outside_inside_and_on_face() {
        let b = Aabb { min: Vec3::ZERO, max: Vec3::ONE };
        let r = Ray::new(Vec3::new(-1.0, 0.5, 0.5), Vec3::X);
        assert_eq!(ray_box(&r, &b, 0.0, f32::MAX), Some((1.0, 2.0)));
        let inside = Ray::new(Vec3::splat(0.5), -Vec3::X);
        assert_eq!(ray_box(&inside, &b, 0.0, f32::MAX), Some((0.0, 0.5)));
        let on_face = Ray::new(Vec3::new(0.0, 0.5, 0.5), Vec3::Y);
        assert_eq!(ray_box(&on_face, &b, 0.0, f32::MAX), Some((0.0, 0.5)));
        let parallel_outside = Ray::new(Vec3::new(-1.0, 2.0, 0.5), Vec3::X);
        assert_eq!(ray_box(&parallel_outside, &b, 0.0, f32::MAX), None);
        let neg_zero = Ray::new(Vec3::new(0.5, 0.5, -1.0), Vec3::new(-0.0, 0.0, 1.0));
        assert_eq!(ray_box(&neg_zero, &b, 0.0, f32::MAX), Some((1.0, 2.0)));
    }

    #[test]
    fn triangle_hit_distance_and_barycentrics() {
        let tri = [Vec3::ZERO, Vec3::X, Vec3::Y];
        let r = Ray::new(Vec3::new(0.25, 0.25, 2.0), -Vec3::Z);
        let h = intersect_triangle(&r, &tri, 0.0, f32::MAX).unwrap();
        assert!((h.t - 2.0).abs() < 1e-6 && (h.u - 0.25).abs() < 1e-6 && (h.v - 0.25).abs() < 1e-6);
        let behind = Ray::new(Vec3::new(0.25, 0.25, -2.0), -Vec3::Z);
        assert!(intersect_triangle(&behind, &tri, 0.0, f32::MAX).is_none());
        let outside = Ray::new(Vec3::new(0.75, 0.75, 2.0), -Vec3::Z);
        assert!(intersect_triangle(&outside, &tri, 0.0, f32::MAX).is_none());
        let beyond_max = Ray::new(Vec3::new(0.25, 0.25, 2.0), -Vec3::Z);
        assert!(intersect_triangle(&beyond_max, &tri, 0.0, 1.5).is_none());
    }
}
