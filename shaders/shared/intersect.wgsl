// Vector helpers written in glam's operation order, the ray/box slab test and Moller-Trumbore:
// twins of src/geometry.rs. Builtin dot/cross/normalize are avoided on purpose: their operation
// order (and fusing) is up to the driver, and parity with the CPU wants the same roundings.

fn vec_dot(a: vec3<f32>, b: vec3<f32>) -> f32 {
    return (a.x * b.x) + (a.y * b.y) + (a.z * b.z);
}

fn vec_cross(a: vec3<f32>, b: vec3<f32>) -> vec3<f32> {
    return vec3<f32>(a.y * b.z - b.y * a.z, a.z * b.x - b.z * a.x, a.x * b.y - b.x * a.y);
}

// glam's normalize: v * (1 / length).
fn vec_normalize(v: vec3<f32>) -> vec3<f32> {
    return v * (1.0 / sqrt(vec_dot(v, v)));
}

// glam's normalize_or_zero.
fn vec_normalize_or_zero(v: vec3<f32>) -> vec3<f32> {
    let len = sqrt(vec_dot(v, v));
    if len < MIN_NORMAL {
        return vec3<f32>(0.0);
    }
    return v * (1.0 / len);
}

fn vec_max_element(v: vec3<f32>) -> f32 {
    return max(max(v.x, v.y), v.z);
}

// geometry::safe_recip: 1/x, or 0 (parallel axis) where the CPU's reciprocal is not finite.
// Any normal x has a finite reciprocal, so testing |x| first gives the same answer without inf.
fn intersect_safe_recip(x: f32) -> f32 {
    if abs(x) < MIN_NORMAL {
        return 0.0;
    }
    return 1.0 / x;
}

fn intersect_make_ray(origin: vec3<f32>, dir: vec3<f32>) -> Ray {
    let inv = vec3<f32>(intersect_safe_recip(dir.x), intersect_safe_recip(dir.y), intersect_safe_recip(dir.z));
    return Ray(origin, dir, inv);
}

// Ray::is_finite, as far as WGSL lets us ask: NaN fails x == x, infinity fails |x| <= MAX.
fn intersect_ray_is_finite(ray: Ray) -> bool {
    let o = abs(ray.origin);
    let d = abs(ray.dir);
    return all(o <= vec3<f32>(NEVER)) && all(d <= vec3<f32>(NEVER));
}

// geometry::ray_box: the interval where the ray is inside the box, clipped to [t_min, t_max];
// x > y means a miss.
fn intersect_ray_box(ray: Ray, lo: vec3<f32>, hi: vec3<f32>, t_min: f32, t_max: f32) -> vec2<f32> {
    var t0 = t_min;
    var t1 = t_max;
    for (var a = 0u; a < 3u; a++) {
        let o = ray.origin[a];
        let inv = ray.inv_dir[a];
        if inv == 0.0 {
            if o < lo[a] || o > hi[a] {
                return vec2<f32>(1.0, 0.0);
            }
            continue;
        }
        var near = (lo[a] - o) * inv;
        var far = (hi[a] - o) * inv;
        if near > far {
            let tmp = near;
            near = far;
            far = tmp;
        }
        t0 = max(t0, near);
        t1 = min(t1, far);
    }
    if t0 <= t1 {
        return vec2<f32>(t0, t1);
    }
    return vec2<f32>(1.0, 0.0);
}

// A ray/triangle hit: t < 0 when there is none.
struct TriangleHit {
    t: f32,
    u: f32,
    v: f32,
    hit: bool,
}

// geometry::intersect_triangle: two-sided Moller-Trumbore accepting t in (t_min, t_max].
fn intersect_triangle(ray: Ray, tri: GpuTriangle, t_min: f32, t_max: f32) -> TriangleHit {
    let none = TriangleHit(0.0, 0.0, 0.0, false);
    let p0 = tri.v0.xyz;
    let e1 = tri.v1.xyz - p0;
    let e2 = tri.v2.xyz - p0;
    let pvec = vec_cross(ray.dir, e2);
    let det = vec_dot(e1, pvec);
    if det == 0.0 {
        return none;
    }
    let inv_det = 1.0 / det;
    let tvec = ray.origin - p0;
    let u = vec_dot(tvec, pvec) * inv_det;
    if !(u >= 0.0 && u <= 1.0) {
        return none;
    }
    let qvec = vec_cross(tvec, e1);
    let v = vec_dot(ray.dir, qvec) * inv_det;
    if v < 0.0 || u + v > 1.0 {
        return none;
    }
    let t = vec_dot(e2, qvec) * inv_det;
    if t > t_min && t <= t_max {
        return TriangleHit(t, u, v, true);
    }
    return none;
}
