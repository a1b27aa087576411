// Direct lighting at a hit: twin of CpuTracer::shade, shading_normal and lighting::incident_light.

struct Incident {
    to_light: vec3<f32>,
    distance: f32,
    irradiance: vec3<f32>,
    valid: bool,
}

fn shading_luminance(c: vec3<f32>) -> f32 {
    return 0.2126 * c.x + 0.7152 * c.y + 0.0722 * c.z;
}

// lighting::incident_light: what `light` sends to `p` before the cosine and shadowing.
// Written with a single exit, like every function the light loop calls: loop exits are kept
// in loop conditions so that the truncation checks of grid.wgsl see every way out.
fn shading_incident(light: GpuLight, p: vec3<f32>) -> Incident {
    var inc = Incident(-light.direction.xyz, NEVER, light.radiant.xyz, true);
    if light.kind != 2u {
        let d = light.position.xyz - p;
        let dist2 = vec_dot(d, d);
        inc.valid = dist2 != 0.0 && dist2 <= NEVER;
        let dist = sqrt(dist2);
        inc.to_light = d / dist;
        inc.distance = dist;
        var window = 1.0;
        let range = light.position.w;
        if range > 0.0 {
            let q = dist / range;
            // (q^2)^2, the squaring order powi(4) compiles to.
            let q2 = q * q;
            window = clamp(1.0 - q2 * q2, 0.0, 1.0);
        }
        var e = light.radiant.xyz * (window / dist2);
        if light.kind == 1u {
            let cd = vec_dot(light.direction.xyz, -inc.to_light);
            let a = clamp(cd * light.spot_scale + light.spot_offset, 0.0, 1.0);
            e = e * (a * a);
        }
        inc.irradiance = e;
        inc.valid = inc.valid && any(e != vec3<f32>(0.0));
    }
    return inc;
}

// CpuTracer::shading_normal: interpolated vertex normal on the side of `ng`, or `ng`.
fn shading_normal(hit: GridHit, w: f32, ng: vec3<f32>) -> vec3<f32> {
    if !HAS_NORMALS {
        return ng;
    }
    let ns = scene_normals(hit.prim);
    let n = vec_normalize_or_zero(ns.v0.xyz * w + ns.v1.xyz * hit.u + ns.v2.xyz * hit.v);
    if all(n == vec3<f32>(0.0)) {
        return ng;
    } else if vec_dot(n, ng) < 0.0 {
        return -n;
    }
    return n;
}

// CpuTracer::shade: emission plus Lambertian reflection of each light an any-hit shadow ray
// reaches. Returns rgb color and the visibility AOV in w. One exit only (see shading_incident);
// the light loop checks afterwards whether the driver cut it short (see grid.wgsl).
fn shading_shade(ray: Ray, hit: GridHit, c: ptr<function, Counters>) -> vec4<f32> {
    var color = vec3<f32>(0.0);
    var reaching = 0.0;
    var possible = 0.0;
    if hit.found {
        let tri = scene_triangle(hit.prim);
        let w = 1.0 - hit.u - hit.v;
        let p = tri.v0.xyz * w + tri.v1.xyz * hit.u + tri.v2.xyz * hit.v;
        var ng = vec_normalize(vec_cross(tri.v1.xyz - tri.v0.xyz, tri.v2.xyz - tri.v0.xyz));
        if vec_dot(ng, ray.dir) > 0.0 {
            ng = -ng;
        }
        let n = shading_normal(hit, w, ng);
        let material = scene_material_of(hit.prim);
        color = material.emissive.xyz;
        let origin = intersect_offset_origin(p, ng);
        let light_count = select(0u, grid.light_count, HAS_LIGHTS);
        var i = 0u;
        for (; i < light_count; i++) {
            let light = scene_light(i);
            let inc = shading_incident(light, p);
            let cos = vec_dot(n, inc.to_light);
            if inc.valid && cos > 0.0 && vec_dot(ng, inc.to_light) > 0.0 {
                let e = inc.irradiance * cos;
                let weight = shading_luminance(e);
                possible += weight;
                let shadow_ray = intersect_make_ray(origin, inc.to_light);
                var t_max = NEVER;
                if inc.distance != NEVER {
                    let to_light = light.position.xyz - origin;
                    t_max = sqrt(vec_dot(to_light, to_light)) * SHADOW_REACH;
                }
                var blocked = false;
                if LIGHT_BUFFER {
                    blocked = lb_occluded(i, shadow_ray, t_max, c);
                } else {
                    blocked = grid_any_hit(shadow_ray, 0.0, t_max, c);
                }
                if !blocked {
                    color += material.base_color.xyz * INV_PI * e;
                    reaching += weight;
                }
            }
        }
        (*c).truncated |= u32(i < light_count);
    }
    var visibility = 0.0;
    if possible > 0.0 {
        visibility = reaching / possible;
    }
    return vec4<f32>(color, visibility);
}
