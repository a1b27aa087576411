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
    /// Watertight-test frame (Woop, Benthin and Wald 2013): axes `[kx, ky, kz]` with `kz` the
    /// dominant direction axis (kx, ky swapped when `dir[kz] < 0`, keeping the winding).
    pub axes: [usize; 3],
    /// Shear `(dir[kx] / dir[kz], dir[ky] / dir[kz], 1 / dir[kz])`.
    pub shear: Vec3,
}

impl Ray {
    /// Makes a ray; `dir` should already be normalized.
    #[inline]
    pub fn new(origin: Vec3, dir: Vec3) -> Ray {
        let (axes, shear) = shear_frame(dir);
        Ray { origin, dir, inv_dir: Vec3::new(safe_recip(dir.x), safe_recip(dir.y), safe_recip(dir.z)), axes, shear }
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

/// The dominant axis of `d` (ties: x, then y) and the shear of the watertight test. A zero
/// or non-finite direction gets a zero shear; such rays are stopped before any test.
#[inline]
fn shear_frame(d: Vec3) -> ([usize; 3], Vec3) {
    let a = d.abs();
    let kz = if a.x >= a.y && a.x >= a.z {
        0
    } else if a.y >= a.z {
        1
    } else {
        2
    };
    let (mut kx, mut ky) = ((kz + 1) % 3, (kz + 2) % 3);
    if d[kz] < 0.0 {
        std::mem::swap(&mut kx, &mut ky);
    }
    if a[kz].is_nan() || a[kz] < f32::MIN_POSITIVE {
        return ([kx, ky, kz], Vec3::ZERO);
    }
    let inv = 1.0 / d[kz];
    ([kx, ky, kz], Vec3::new(d[kx] * inv, d[ky] * inv, inv))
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

/// Relative slack of a computed plane crossing: `(plane - origin) * inv_dir` carries at most a
/// few ulps of relative error (three roundings, plus lavapipe's reciprocal being a few ulps off),
/// so two crossings closer than this may be in either order. 2^-19 is 16 ulps.
pub const CROSSING_SLACK: f32 = 1.0 / 524_288.0;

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
    // Ize (2013): the far distance is widened by the slack, so a ray grazing the box (or a
    // hit on its face) is not lost to rounding.
    (t0 * (1.0 - CROSSING_SLACK) <= t1).then_some((t0, t1))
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

/// The 2D edge function `q.x * p.y - q.y * p.x` of the sheared edge from `p` to `q` (the ray
/// is the origin), evaluated as `(q - p) x (-p)`: `(q.x - p.x) * p.y - (q.y - p.y) * p.x`. That
/// form multiplies the short edge by the distance instead of subtracting two nearly equal large
/// products, so a small triangle far from the ray never cancels to a false zero (a plain
/// `q.x * p.y - q.y * p.x` does, and an exact zero counts as inside). The endpoints are always
/// taken in one canonical (lexicographic) order, the value negated when swapped: two triangles
/// sharing an edge then compute bit-identical magnitudes of opposite sign for it, whatever the
/// compiler does with the products (fused or not), so no ray slips between them.
#[inline(always)]
fn edge_function(p: (f32, f32), q: (f32, f32)) -> f32 {
    if p.0 < q.0 || (p.0 == q.0 && p.1 <= q.1) {
        (q.0 - p.0) * p.1 - (q.1 - p.1) * p.0
    } else {
        -((p.0 - q.0) * q.1 - (p.1 - q.1) * q.0)
    }
}

/// Watertight ray/triangle test (Woop, Benthin and Wald, JCGT 2013), two-sided, accepting `t`
/// in `(t_min, t_max]`. Vertices are translated to the ray origin, permuted so the ray's
/// dominant axis is z and sheared so the ray is the z axis; the hit is decided by the signs of
/// three 2D edge functions with no division before the decision. An edge function that is
/// exactly zero counts as inside, for both triangles sharing that edge, so a ray through an
/// edge or a vertex hits at least one of them (a tie then goes to the lower primitive id). The
/// paper's double-precision fallback is not needed for that: WGSL has no f64, and only the
/// side of an exact zero is decided here, not its true sign. Written out without fused
/// multiply-add, in the same order as the WGSL twin.
#[inline]
pub fn intersect_triangle(ray: &Ray, tri: &[Vec3; 3], t_min: f32, t_max: f32) -> Option<TriangleHit> {
    crate::with_ray_axes!(ray.axes, intersect_triangle_in(ray, tri, t_min, t_max))
}

/// [`intersect_triangle`] for a ray whose `axes` are `[KX, KY, KZ]`: the permutation is known at
/// compile time, so hot loops dispatch once per ray (with [`with_ray_axes!`]) instead of
/// indexing vectors at run time in every test.
#[inline(always)]
pub fn intersect_triangle_in<const KX: usize, const KY: usize, const KZ: usize>(
    ray: &Ray,
    tri: &[Vec3; 3],
    t_min: f32,
    t_max: f32,
) -> Option<TriangleHit> {
    let (kx, ky, kz) = (KX, KY, KZ);
    let s = ray.shear;
    let a = tri[0] - ray.origin;
    let b = tri[1] - ray.origin;
    let c = tri[2] - ray.origin;
    let sheared = |p: Vec3| (p[kx] - s.x * p[kz], p[ky] - s.y * p[kz]);
    let (pa, pb, pc) = (sheared(a), sheared(b), sheared(c));
    let u = edge_function(pb, pc);
    let v = edge_function(pc, pa);
    let w = edge_function(pa, pb);
    if (u < 0.0 || v < 0.0 || w < 0.0) && (u > 0.0 || v > 0.0 || w > 0.0) {
        return None;
    }
    let det = u + v + w;
    if det == 0.0 {
        return None;
    }
    let t_scaled = u * (s.z * a[kz]) + v * (s.z * b[kz]) + w * (s.z * c[kz]);
    let inv_det = 1.0 / det;
    let t = t_scaled * inv_det;
    (t > t_min && t <= t_max).then_some(TriangleHit { t, u: v * inv_det, v: w * inv_det })
}

/// Calls `$f::<KX, KY, KZ>(args)` with the ray's axis permutation as const parameters.
#[macro_export]
macro_rules! with_ray_axes {
    ($axes:expr, $f:ident ( $($arg:expr),* $(,)? )) => {
        match $axes {
            [1, 2, 0] => $f::<1, 2, 0>($($arg),*),
            [2, 1, 0] => $f::<2, 1, 0>($($arg),*),
            [2, 0, 1] => $f::<2, 0, 1>($($arg),*),
            [0, 2, 1] => $f::<0, 2, 1>($($arg),*),
            [0, 1, 2] => $f::<0, 1, 2>($($arg),*),
            _ => $f::<1, 0, 2>($($arg),*),
        }
    };
}

/// Moves a surface point off its surface along the normal `n` (facing the side the new ray
/// leaves from), so the ray cannot hit the surface it starts on (Wachter and Binder, Ray
/// Tracing Gems chapter 6): by a fixed number of units in the last place of each coordinate,
/// which scales with the coordinates' magnitude, and by a small absolute distance near the
/// origin, where ulps become too small. Integer arithmetic on the float bits, same on the GPU.
#[inline]
pub fn offset_ray_origin(p: Vec3, n: Vec3) -> Vec3 {
    const ORIGIN: f32 = 1.0 / 32.0;
    const FLOAT_SCALE: f32 = 1.0 / 65536.0;
    const INT_SCALE: f32 = 256.0;
    let step = |p: f32, n: f32| -> f32 {
        let of = (INT_SCALE * n) as i32;
        let bits = p.to_bits() as i32;
        let moved = f32::from_bits(if p < 0.0 { bits.wrapping_sub(of) } else { bits.wrapping_add(of) } as u32);
        if p.abs() < ORIGIN {
            p + FLOAT_SCALE * n
        } else {
            moved
        }
    };
    Vec3::new(step(p.x, n.x), step(p.y, n.y), step(p.z, n.z))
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
