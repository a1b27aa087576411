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

// geometry::shear_frame: the dominant axis kz (ties: x, then y), kx and ky after it (swapped
// when dir[kz] < 0), and the shear (dir[kx] / dir[kz], dir[ky] / dir[kz], 1 / dir[kz]).
fn intersect_make_ray(origin: vec3<f32>, dir: vec3<f32>) -> Ray {
    let inv = vec3<f32>(intersect_safe_recip(dir.x), intersect_safe_recip(dir.y), intersect_safe_recip(dir.z));
    let a = abs(dir);
    var kz = 2u;
    if a.x >= a.y && a.x >= a.z {
        kz = 0u;
    } else if a.y >= a.z {
        kz = 1u;
    }
    var kx = (kz + 1u) % 3u;
    var ky = (kz + 2u) % 3u;
    if dir[kz] < 0.0 {
        let tmp = kx;
        kx = ky;
        ky = tmp;
    }
    var shear = vec3<f32>(0.0);
    if a[kz] >= MIN_NORMAL {
        let r = 1.0 / dir[kz];
        shear = vec3<f32>(dir[kx] * r, dir[ky] * r, r);
    }
    return Ray(origin, dir, inv, vec3<u32>(kx, ky, kz), shear);
}

// Ray::is_finite, as far as WGSL lets us ask: NaN fails x == x, infinity fails |x| <= MAX.
fn intersect_ray_is_finite(ray: Ray) -> bool {
    let o = abs(ray.origin);
    let d = abs(ray.dir);
    return all(o <= vec3<f32>(NEVER)) && all(d <= vec3<f32>(NEVER));
}

// One axis of the slab test: the span (t0, t1) narrowed to the slab, t0 > t1 once missed.
// The three axes are three calls, not a loop: llvmpipe's per-invocation loop cap (grid.wgsl)
// could otherwise cut this loop short without any later loop noticing.
fn intersect_slab(span: vec2<f32>, o: f32, inv: f32, lo: f32, hi: f32) -> vec2<f32> {
    if inv == 0.0 {
        if o < lo || o > hi {
            return vec2<f32>(1.0, 0.0);
        }
        return span;
    }
    var near = (lo - o) * inv;
    var far = (hi - o) * inv;
    if near > far {
        let tmp = near;
        near = far;
        far = tmp;
    }
    // A miss stays a miss: t0 only grows from >= 1 and t1 only shrinks from <= 0.
    return vec2<f32>(max(span.x, near), min(span.y, far));
}

// geometry::ray_box: the interval where the ray is inside the box, clipped to [t_min, t_max];
// x > y means a miss.
fn intersect_ray_box(ray: Ray, lo: vec3<f32>, hi: vec3<f32>, t_min: f32, t_max: f32) -> vec2<f32> {
    var span = vec2<f32>(t_min, t_max);
    span = intersect_slab(span, ray.origin.x, ray.inv_dir.x, lo.x, hi.x);
    span = intersect_slab(span, ray.origin.y, ray.inv_dir.y, lo.y, hi.y);
    span = intersect_slab(span, ray.origin.z, ray.inv_dir.z, lo.z, hi.z);
    // Ize (2013): the far distance widened by the crossing slack (walk.wgsl), as on the CPU.
    if span.x * (1.0 - CROSSING_SLACK) <= span.y {
        return span;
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

// geometry::edge_function: q.x * p.y - q.y * p.x evaluated as (q - p) x (-p), free of the
// cancellation that gives far, small triangles false zeros, with the endpoints in canonical
// order so two triangles sharing an edge get bit-identical magnitudes of opposite sign.
fn intersect_edge(p: vec2<f32>, q: vec2<f32>) -> f32 {
    if p.x < q.x || (p.x == q.x && p.y <= q.y) {
        return (q.x - p.x) * p.y - (q.y - p.y) * p.x;
    }
    return -((p.x - q.x) * q.y - (p.y - q.y) * q.x);
}

fn intersect_shear(p: vec3<f32>, ray: Ray) -> vec2<f32> {
    return vec2<f32>(p[ray.axes.x] - ray.shear.x * p[ray.axes.z], p[ray.axes.y] - ray.shear.y * p[ray.axes.z]);
}

// geometry::intersect_triangle: the watertight test of Woop, Benthin and Wald (see the Rust twin
// for why an exactly-zero edge function counting as inside keeps shared edges closed), two-sided,
// accepting t in (t_min, t_max].
fn intersect_triangle(ray: Ray, tri: GpuTriangle, t_min: f32, t_max: f32) -> TriangleHit {
    var result = TriangleHit(0.0, 0.0, 0.0, false);
    let a = tri.v0.xyz - ray.origin;
    let b = tri.v1.xyz - ray.origin;
    let c = tri.v2.xyz - ray.origin;
    let pa = intersect_shear(a, ray);
    let pb = intersect_shear(b, ray);
    let pc = intersect_shear(c, ray);
    let u = intersect_edge(pb, pc);
    let v = intersect_edge(pc, pa);
    let w = intersect_edge(pa, pb);
    let outside = (u < 0.0 || v < 0.0 || w < 0.0) && (u > 0.0 || v > 0.0 || w > 0.0);
    let det = u + v + w;
    if !outside && det != 0.0 {
        let kz = ray.axes.z;
        let t_scaled = u * (ray.shear.z * a[kz]) + v * (ray.shear.z * b[kz]) + w * (ray.shear.z * c[kz]);
        let inv_det = 1.0 / det;
        let t = t_scaled * inv_det;
        if t > t_min && t <= t_max {
            result = TriangleHit(t, v * inv_det, w * inv_det, true);
        }
    }
    return result;
}

// geometry::offset_ray_origin (Wachter and Binder): 256 ulps along n per coordinate, by integer
// arithmetic on the float bits, or 1/65536 absolute within 1/32 of the origin.
fn intersect_offset_coord(p: f32, n: f32) -> f32 {
    if abs(p) < 1.0 / 32.0 {
        return p + (1.0 / 65536.0) * n;
    }
    let ulps = i32(256.0 * n);
    let bits = bitcast<i32>(p);
    if p < 0.0 {
        return bitcast<f32>(bits - ulps);
    }
    return bitcast<f32>(bits + ulps);
}

// One call per coordinate rather than a loop, for the loop-cap reason of intersect_slab.
fn intersect_offset_origin(p: vec3<f32>, n: vec3<f32>) -> vec3<f32> {
    return vec3<f32>(intersect_offset_coord(p.x, n.x), intersect_offset_coord(p.y, n.y), intersect_offset_coord(p.z, n.z));
}
