// Direct lighting at a hit: twin of CpuTracer::shade, shading_normal and lighting::incident_light,
// resumable: shading_begin sets up the point, shading_next takes one light (then one area-light
// sample) per call and starts its shadow ray, shading_shadow_done adds what it let through; the
// pixel's state (PixelWork, pixel.wgsl) carries everything between them.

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

// scene::GLOSSY_MAX and scene::MIN_GLOSSY_ROUGHNESS.
const GLOSSY_MAX: f32 = 0.75;
const MIN_GLOSSY_ROUGHNESS: f32 = 0.05;

// scene::glossy_alpha: GGX alpha of a per-hit roughness, 0 where it is Lambertian.
fn shading_glossy_alpha(roughness: f32) -> f32 {
    if !(roughness < GLOSSY_MAX) {
        return 0.0;
    }
    let r = max(roughness, MIN_GLOSSY_ROUGHNESS);
    return r * r;
}

// ray_tree::schlick_weight: (1 - cos)^5.
fn shading_schlick(cos: f32) -> f32 {
    let x = 1.0 - cos;
    let x2 = x * x;
    return x2 * x2 * x;
}

// ray_tree::ggx_d (the squared sine from a cross product).
fn shading_ggx_d(alpha: f32, cos_h: f32, sin2_h: f32) -> f32 {
    let a2 = alpha * alpha;
    let d = a2 * (cos_h * cos_h) + sin2_h;
    return a2 / (PI * d * d);
}

// ray_tree::smith_term.
fn shading_smith_term(alpha: f32, cos: f32) -> f32 {
    let a2 = alpha * alpha;
    return sqrt(a2 + (1.0 - a2) * cos * cos);
}

// ray_tree::glossy_f0: mix(0.04, base, metallic).
fn shading_glossy_f0(c: vec3<f32>, metallic: f32) -> vec3<f32> {
    return vec3<f32>(0.04 * (1.0 - metallic)) + c * metallic;
}

// ray_tree::glossy_brdf: GGX specular plus the dielectric's Lambertian part, from unit l
// towards unit v about shading normal n.
fn shading_glossy_brdf(v: vec3<f32>, n: vec3<f32>, l: vec3<f32>, c: vec3<f32>, metallic: f32, alpha: f32) -> vec3<f32> {
    let cos_o = clamp(vec_dot(v, n), 0.0, 1.0);
    let cos_l = clamp(vec_dot(l, n), 0.0, 1.0);
    let h = vec_normalize(v + l);
    let cos_h = clamp(vec_dot(n, h), 0.0, 1.0);
    let x = vec_cross(n, h);
    let sin2_h = vec_dot(x, x);
    let s = shading_schlick(clamp(vec_dot(v, h), 0.0, 1.0));
    let f0 = shading_glossy_f0(c, metallic);
    let f = f0 + (vec3<f32>(1.0) - f0) * s;
    let visibility = 0.5 / (cos_l * shading_smith_term(alpha, cos_o) + cos_o * shading_smith_term(alpha, cos_l));
    let specular = shading_ggx_d(alpha, cos_h, sin2_h) * visibility;
    let diffuse = c * ((1.0 - metallic) * (1.0 - (0.04 + 0.96 * s)) * INV_PI);
    return diffuse + f * specular;
}

// What a light of irradiance e from unit l brings to the shaded point: e times its BRDF (the
// glossy one where s.alpha > 0, else Lambertian).
fn shading_reflect(s: PixelWork, l: vec3<f32>, e: vec3<f32>) -> vec3<f32> {
    if HAS_GLOSSY && s.alpha > 0.0 {
        return shading_glossy_brdf(s.view, s.n, l, s.base_color, s.metallic, s.alpha) * e;
    }
    return s.base_color * INV_PI * e;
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

// CpuTracer::shade up to its light loop, at the ray's closest hit (s.search.best): the shading
// frame, and the emission as the color so far; a miss goes straight to PH_FINISH. With
// HAS_RAY_TREE a smooth material's Lambertian lobe is the albedo, and tree_at_hit chooses the
// path's next ray (`key`: the camera sample's stream).
fn shading_begin(s: ptr<function, PixelWork>, tree: ptr<function, GpuTreeState>, key: u32) {
    (*s).color = vec3<f32>(0.0);
    (*s).reaching = 0.0;
    (*s).possible = 0.0;
    (*s).light = 0u;
    (*s).phase = PH_FINISH;
    if HAS_GLOSSY {
        (*s).alpha = 0.0;
    }
    let hit = (*s).search.best;
    if hit.found {
        let tri = scene_triangle(hit.prim);
        let w = 1.0 - hit.u - hit.v;
        let p = tri.v0.xyz * w + tri.v1.xyz * hit.u + tri.v2.xyz * hit.v;
        var ng = vec_normalize(vec_cross(tri.v1.xyz - tri.v0.xyz, tri.v2.xyz - tri.v0.xyz));
        let entering = !(vec_dot(ng, (*s).dir) > 0.0);
        if !entering {
            ng = -ng;
        }
        let material = texture_material_at(hit.prim, w, hit.u, hit.v);
        let n = shading_normal(hit, w, ng);
        var albedo = material.base_color.xyz;
        // Scene::glossy_at: a glossy material's metallic and alpha here (alpha 0: Lambertian).
        var alpha = 0.0;
        var metallic = 0.0;
        if HAS_GLOSSY && (material.tree_flags & TREE_GLOSSY) != 0u {
            let mr = texture_metallic_roughness_of(material, hit.prim, w, hit.u, hit.v);
            alpha = shading_glossy_alpha(mr.y);
            metallic = mr.x;
        }
        if HAS_RAY_TREE {
            let index = scene_material_index(hit.prim);
            albedo = tree_at_hit(tree, material, index, albedo, hit.t, (*s).dir, ng, n, entering, key, alpha);
        }
        (*s).color = material.emissive.xyz;
        let kind = (*tree).info.y & 0xffu;
        if HAS_RAY_TREE && HAS_AREA_LIGHTS && (kind == 3u || kind == 4u) {
            // A diffuse bounce's or glossy ray's hit: the area lights' samples counted its
            // emission already.
            (*s).color = vec3<f32>(0.0);
        }
        if HAS_GLOSSY {
            (*s).view = -(*s).dir;
            (*s).alpha = alpha;
            (*s).metallic = metallic;
        }
        (*s).base_color = albedo;
        (*s).p = p;
        (*s).ng = ng;
        (*s).n = n;
        // Every shadow ray of this point starts here.
        (*s).origin = intersect_offset_origin(p, ng);
        (*s).phase = PH_LIGHTS;
    }
}

// Starts the shadow ray towards `dir` over (0, t_max] that decides whether `contribution`
// (luminance `weight`) reaches the point: through light `light`'s light buffer (PH_LB) or the
// grid (PH_SHADOW).
fn shading_start_shadow(
    s: ptr<function, PixelWork>,
    dir: vec3<f32>,
    t_max: f32,
    contribution: vec3<f32>,
    weight: f32,
    light: u32,
    through_light_buffer: bool,
    mailbox: ptr<function, MailboxSlots>,
    spent: ptr<function, u32>,
    c: ptr<function, Counters>,
) {
    let ray = intersect_make_ray((*s).origin, dir);
    (*s).dir = dir;
    (*s).t_max = t_max;
    (*s).contribution = contribution;
    (*s).weight = weight;
    // Copied out and back: see grid_search_advance.
    var search = (*s).search;
    if through_light_buffer {
        var lb = (*s).lb;
        lb_start(light, ray, t_max, &search, &lb, c);
        (*s).lb = lb;
        (*s).phase = PH_LB;
    } else {
        grid_search_start(ray, t_max, &search, mailbox, spent, c);
        (*s).phase = PH_SHADOW;
    }
    (*s).search = search;
}

// Light i's shadow ray from the shaded point, if the light can reach it: its direction and
// length, and what it brings (contribution, luminance weight) where nothing blocks it.
struct ShadowQuery {
    wanted: bool,
    dir: vec3<f32>,
    t_max: f32,
    contribution: vec3<f32>,
    weight: f32,
}

fn shading_light_query(s: PixelWork, i: u32) -> ShadowQuery {
    var q = ShadowQuery(false, vec3<f32>(0.0, 0.0, 1.0), 0.0, vec3<f32>(0.0), 0.0);
    let light = scene_light(i);
    let inc = shading_incident(light, s.p);
    let cos = vec_dot(s.n, inc.to_light);
    if inc.valid && cos > 0.0 && vec_dot(s.ng, inc.to_light) > 0.0 {
        let e = inc.irradiance * cos;
        q.wanted = true;
        q.dir = inc.to_light;
        q.weight = shading_luminance(e);
        q.t_max = NEVER;
        if inc.distance != NEVER {
            let to_light = light.position.xyz - s.origin;
            q.t_max = sqrt(vec_dot(to_light, to_light)) * SHADOW_REACH;
        }
        q.contribution = shading_reflect(s, inc.to_light, e);
    }
    return q;
}

// One step of CpuTracer::shade's loops over the lights, then over the area light's samples
// (compiled away without HAS_AREA_LIGHTS): the next one whose light may reach the point starts
// its shadow ray; one that cannot is passed over; after the last, PH_FINISH.
fn shading_next(
    s: ptr<function, PixelWork>,
    key: u32,
    mailbox: ptr<function, MailboxSlots>,
    spent: ptr<function, u32>,
    c: ptr<function, Counters>,
) {
    *spent += 1u;
    let light_count = select(0u, grid.light_count, HAS_LIGHTS);
    let samples = select(0u, grid.light_samples, HAS_AREA_LIGHTS);
    let i = (*s).light;
    (*s).light = i + 1u;
    let p = (*s).p;
    let n = (*s).n;
    let ng = (*s).ng;
    if i < light_count {
        let q = shading_light_query(*s, i);
        if q.wanted {
            (*s).possible += q.weight;
            shading_start_shadow(s, q.dir, q.t_max, q.contribution, q.weight, i, LIGHT_BUFFER, mailbox, spent, c);
        }
    } else if i < light_count + samples {
        let k = i - light_count;
        let u0 = area_uniform(key, k, 0u);
        let sample = area_sample(u0, area_uniform(key, k, 1u), area_uniform(key, k, 2u), spent, c);
        let d = sample.point - p;
        let dist2 = vec_dot(d, d);
        if sample.triangle != (*s).search.best.prim && dist2 > 0.0 {
            let to_light = d / sqrt(dist2);
            let cos = vec_dot(n, to_light);
            let cos_light = abs(vec_dot(sample.normal, to_light));
            if cos > 0.0 && vec_dot(ng, to_light) > 0.0 && cos_light > 0.0 {
                let emitted = texture_material_at(sample.triangle, sample.b0, sample.b1, sample.b2).emissive.xyz;
                let e = emitted * (cos * cos_light / (dist2 * sample.pdf_area * f32(samples)));
                let weight = shading_luminance(e);
                (*s).possible += weight;
                let to_point = sample.point - (*s).origin;
                let t_max = sqrt(vec_dot(to_point, to_point)) * SHADOW_REACH;
                let contribution = shading_reflect(*s, to_light, e);
                shading_start_shadow(s, to_light, t_max, contribution, weight, 0u, false, mailbox, spent, c);
            }
        }
    } else {
        (*s).phase = PH_FINISH;
    }
}

// The shadow ray's answer: its contribution counts where nothing blocked it.
fn shading_shadow_done(s: ptr<function, PixelWork>) {
    if !(*s).search.blocked {
        (*s).color += (*s).contribution;
        (*s).reaching += (*s).weight;
    }
    (*s).phase = PH_LIGHTS;
}

// The sample's shaded color (rgb) and visibility AOV (w).
fn shading_result(s: PixelWork) -> vec4<f32> {
    var visibility = 0.0;
    if s.possible > 0.0 {
        visibility = s.reaching / s.possible;
    }
    return vec4<f32>(s.color, visibility);
}
