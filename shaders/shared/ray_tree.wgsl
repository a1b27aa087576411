// The recursive ray tree (Whitted): twin of src/render/ray_tree.rs, the same operations in the
// same order. At a hit on a smooth material (GpuMaterial.tree_flags) shading_begin asks
// tree_at_hit for the Lambertian albedo and chooses the path's next ray; once the hit's lights
// are done, tree_vertex_done adds the hit's light to the path's radiance and starts that ray.
// No recursion and no stack: one ray per hit (glass chooses reflection or transmission by a
// hash, with Fresnel probability), its state in `states` between dispatches, every step
// counted against the dispatch's budget like the rest of pixel.wgsl. With HAS_GLOSSY a glossy
// hit continues with a glossy ray or a diffuse bounce (tree_glossy_choose); a path with
// --glossy-samples N above 1 splits at its first glossy hit into N continuations, followed one
// after the other: each one that ends starts the next from the split hit, kept in the state
// (tree_next_continuation).

const TREE_SMOOTH: u32 = 1u;
const TREE_THIN: u32 = 2u;
const TREE_GLOSSY: u32 = 4u;
// ray_tree::NO_MEDIUM.
const NO_MEDIUM: u32 = 0xffffffffu;
// Ray kinds in GpuTreeState.info.y (bits 0-7 the current ray's, 8-15 the next one's, 16 and up
// the path's diffuse bounces): the camera ray, and RayKind's three.
const KIND_PRIMARY: u32 = 0u;
const KIND_REFLECTION: u32 = 1u;
const KIND_REFRACTION: u32 = 2u;
const KIND_INDIRECT: u32 = 3u;
const KIND_GLOSSY: u32 = 4u;
// ray_tree::MIN_THROUGHPUT (1 / 1024), CHOICE_SALT, BOUNCE_SALT and ROULETTE_BOUNCES.
const MIN_THROUGHPUT: f32 = 0.0009765625;
const CHOICE_SALT: u32 = 0x74726565u;
const BOUNCE_SALT: u32 = 0x626e6365u;
const ROULETTE_BOUNCES: u32 = 2u;

// ray_tree::first_of_two: whether a hit with two lobes of luminance a and b (sum = a + b > 0)
// follows the first (always where b carries nothing, never where a does not, else with odds
// a / sum from the sample's stream).
fn tree_first_of_two(a: f32, b: f32, sum: f32, key: u32, depth: u32) -> bool {
    if b <= 0.0 {
        return true;
    }
    if a <= 0.0 {
        return false;
    }
    return area_uniform(area_hash32(key ^ CHOICE_SALT), depth, 0u) * sum < a;
}
// ray_tree::GLOSSY_SALT and SPLIT_SALT; GpuTreeState.split.x once the path has split.
const GLOSSY_SALT: u32 = 0x676c7379u;
const SPLIT_SALT: u32 = 0x73706c74u;
const SPLIT_DONE: u32 = 0x80000000u;

struct Lobes {
    albedo: vec3<f32>,
    reflect: vec3<f32>,
    transmit: vec3<f32>,
    eta: f32,
    cos_i: f32,
    cos_t: f32,
}

// Where pixel `index`'s path is kept: a GpuRayState slot after the band's own (the host sizes
// `states` twice the band where the kernel has HAS_RAY_TREE), its vec4 fields holding the
// GpuTreeState's.
fn tree_slot(index: u32) -> u32 {
    return band.width * band.height + index;
}

fn tree_load(index: u32) -> GpuTreeState {
    let i = tree_slot(index);
    var t: GpuTreeState;
    t.throughput = states[i].origin;
    t.radiance = states[i].dir;
    t.next_dir = states[i].next;
    t.next_throughput = states[i].p;
    t.info = states[i].cell;
    if HAS_GLOSSY {
        t.split = states[i].step;
        t.split_dir = states[i].ng;
        t.split_throughput = states[i].n;
        t.split_path = states[i].visit;
    }
    return t;
}

fn tree_store(index: u32, t: GpuTreeState) {
    let i = tree_slot(index);
    states[i].origin = t.throughput;
    states[i].dir = t.radiance;
    states[i].next = t.next_dir;
    states[i].p = t.next_throughput;
    states[i].cell = t.info;
    if HAS_GLOSSY {
        states[i].step = t.split;
        states[i].ng = t.split_dir;
        states[i].n = t.split_throughput;
        states[i].visit = t.split_path;
    }
}

// The state of a camera sample's path before its first hit.
fn tree_start() -> GpuTreeState {
    var t: GpuTreeState;
    t.throughput = vec4<f32>(1.0, 1.0, 1.0, 0.0);
    t.info = vec4<u32>(0u, KIND_PRIMARY, NO_MEDIUM, NO_MEDIUM);
    return t;
}

// ray_tree::sub_key: the stream of continuation j of a path split at a glossy hit.
fn tree_sub_key(key: u32, j: u32) -> u32 {
    return area_hash32(key ^ area_hash32(SPLIT_SALT ^ j));
}

// The stream of the path's current hit: a continuation's past the split hit, else the
// camera sample's `key` (CpuTracer::follow_tree's PathItem::key).
fn tree_key(tree: GpuTreeState, key: u32) -> u32 {
    if (tree.split.x & SPLIT_DONE) != 0u && tree.info.x > tree.split_path.x {
        return tree_sub_key(key, tree.split.x & 0xffffu);
    }
    return key;
}

// ray_tree::fresnel_dielectric: (reflectance, refraction cosine); (1, 0) when total.
fn tree_fresnel(cos_i: f32, eta: f32) -> vec2<f32> {
    let sin2_t = eta * eta * (1.0 - cos_i * cos_i);
    if sin2_t >= 1.0 {
        return vec2<f32>(1.0, 0.0);
    }
    let cos_t = sqrt(1.0 - sin2_t);
    let rs = (eta * cos_i - cos_t) / (eta * cos_i + cos_t);
    let rp = (cos_i - eta * cos_t) / (cos_i + eta * cos_t);
    return vec2<f32>(0.5 * (rs * rs + rp * rp), cos_t);
}

// ray_tree::lobes.
fn tree_lobes(m: GpuMaterial, c: vec3<f32>, dir: vec3<f32>, n: vec3<f32>, entering: bool) -> Lobes {
    let cos_i = clamp(-vec_dot(dir, n), 0.0, 1.0);
    let thin = (m.tree_flags & TREE_THIN) != 0u;
    let metallic = m.specular.x;
    let transmission = m.specular.y;
    let ior = m.specular.z;
    let inside = !entering && !thin && transmission > 0.0;
    var eta = 1.0 / ior;
    if inside {
        eta = ior;
    }
    let fr = tree_fresnel(cos_i, eta);
    let f = fr.x;
    let x = 1.0 - cos_i;
    let x2 = x * x;
    let schlick = x2 * x2 * x;
    let metal = c + (vec3<f32>(1.0) - c) * schlick;
    let dielectric = (1.0 - metallic) * (1.0 - f);
    return Lobes(
        c * (dielectric * (1.0 - transmission)),
        metal * metallic + vec3<f32>((1.0 - metallic) * f),
        c * (dielectric * transmission),
        eta,
        cos_i,
        fr.y,
    );
}

// ray_tree::attenuation.
fn tree_attenuation(sigma: vec3<f32>, t: f32) -> vec3<f32> {
    let a = sigma * t;
    return vec3<f32>(exp(-a.x), exp(-a.y), exp(-a.z));
}

// ray_tree::reflect_dir.
fn tree_reflect_dir(dir: vec3<f32>, n: vec3<f32>, ng: vec3<f32>, cos_i: f32) -> vec3<f32> {
    let r = vec_normalize(dir + n * (2.0 * cos_i));
    if vec_dot(r, ng) > 0.0 {
        return r;
    }
    let cos_g = clamp(-vec_dot(dir, ng), 0.0, 1.0);
    return vec_normalize(dir + ng * (2.0 * cos_g));
}

// ray_tree::refract_dir.
fn tree_refract_dir(dir: vec3<f32>, n: vec3<f32>, ng: vec3<f32>, eta: f32, cos_i: f32, cos_t: f32) -> vec3<f32> {
    let t = vec_normalize(dir * eta + n * (eta * cos_i - cos_t));
    if vec_dot(t, ng) < 0.0 {
        return t;
    }
    let cos_g = clamp(-vec_dot(dir, ng), 0.0, 1.0);
    let sin2_t = eta * eta * (1.0 - cos_g * cos_g);
    if sin2_t >= 1.0 {
        return dir;
    }
    let cos_gt = sqrt(1.0 - sin2_t);
    return vec_normalize(dir * eta + ng * (eta * cos_g - cos_gt));
}

// ray_tree::cosine_direction: cosine-weighted about the unit normal n.
fn tree_cosine_direction(n: vec3<f32>, u: f32, v: f32) -> vec3<f32> {
    let d = camera_concentric_disc(u, v);
    let z = sqrt(max(1.0 - d.x * d.x - d.y * d.y, 0.0));
    var sign = -1.0;
    if n.z >= 0.0 {
        sign = 1.0;
    }
    let a = -1.0 / (sign + n.z);
    let b = n.x * n.y * a;
    let t = vec3<f32>(1.0 + sign * n.x * n.x * a, sign * b, -sign * n.x);
    let bt = vec3<f32>(b, sign + n.y * n.y * a, -n.y);
    return vec_normalize(t * d.x + bt * d.y + n * z);
}

// The orthonormal basis of tree_cosine_direction about unit n (ray_tree::basis).
struct TreeBasis {
    t: vec3<f32>,
    b: vec3<f32>,
}

fn tree_basis(n: vec3<f32>) -> TreeBasis {
    var sign = -1.0;
    if n.z >= 0.0 {
        sign = 1.0;
    }
    let a = -1.0 / (sign + n.z);
    let b = n.x * n.y * a;
    return TreeBasis(vec3<f32>(1.0 + sign * n.x * n.x * a, sign * b, -sign * n.x), vec3<f32>(b, sign + n.y * n.y * a, -n.y));
}

// ray_tree::turn: (cos, sin) of 2 pi u from the same multiplications and additions as the CPU.
fn tree_turn(u: f32) -> vec2<f32> {
    let t = 4.0 * u;
    let q = floor(t + 0.5);
    let x = (t - q) * (0.5 * PI);
    let x2 = x * x;
    let s = x * (1.0 + x2 * (-1.0 / 6.0 + x2 * (1.0 / 120.0 + x2 * (-1.0 / 5040.0 + x2 * (1.0 / 362880.0 - x2 * (1.0 / 39916800.0))))));
    let c = 1.0 + x2 * (-0.5 + x2 * (1.0 / 24.0 + x2 * (-1.0 / 720.0 + x2 * (1.0 / 40320.0 - x2 * (1.0 / 3628800.0)))));
    let k = i32(q) & 3;
    if k == 0 {
        return vec2<f32>(c, s);
    } else if k == 1 {
        return vec2<f32>(-s, c);
    } else if k == 2 {
        return vec2<f32>(-c, -s);
    }
    return vec2<f32>(s, -c);
}

// ray_tree::sample_vndf: a GGX normal visible from v (the normal's frame, v.z >= 0).
fn tree_sample_vndf(v: vec3<f32>, alpha: f32, u1: f32, u2: f32) -> vec3<f32> {
    let vh = vec_normalize(vec3<f32>(alpha * v.x, alpha * v.y, v.z));
    let lensq = vh.x * vh.x + vh.y * vh.y;
    var t1 = vec3<f32>(1.0, 0.0, 0.0);
    if lensq > 0.0 {
        t1 = vec3<f32>(-vh.y, vh.x, 0.0) / sqrt(lensq);
    }
    let t2 = vec_cross(vh, t1);
    let r = sqrt(u1);
    let turn = tree_turn(u2);
    let p1 = r * turn.x;
    let s = 0.5 * (1.0 + vh.z);
    let p2 = (1.0 - s) * sqrt(max(1.0 - p1 * p1, 0.0)) + s * (r * turn.y);
    let nh = t1 * p1 + t2 * p2 + vh * sqrt(max(1.0 - p1 * p1 - p2 * p2, 0.0));
    return vec_normalize(vec3<f32>(alpha * nh.x, alpha * nh.y, max(nh.z, 0.0)));
}

// ray_tree::glossy_branch at a glossy hit (base c, metallic, alpha; the ray along dir, normals
// ng and n), for a path of `throughput` in `medium` after `bounces` diffuse bounces and `depth`
// secondary rays, stream `key`, the glossy direction in stratum j of `count`: the next ray
// (info.y's next kind, next_dir, next_throughput, info.w), or none.
fn tree_glossy_choose(
    tree: ptr<function, GpuTreeState>,
    c: vec3<f32>,
    metallic: f32,
    alpha: f32,
    dir: vec3<f32>,
    ng: vec3<f32>,
    n: vec3<f32>,
    throughput: vec3<f32>,
    medium: u32,
    bounces: u32,
    depth: u32,
    glossy: bool,
    bounce: bool,
    key: u32,
    j: u32,
    count: u32,
) {
    let v = -dir;
    let cos_o = clamp(vec_dot(v, n), 0.0, 1.0);
    let s = shading_schlick(cos_o);
    let f0 = shading_glossy_f0(c, metallic);
    var pg = 0.0;
    if glossy {
        pg = shading_luminance(f0 + (vec3<f32>(1.0) - f0) * s);
    }
    let diffuse = c * ((1.0 - metallic) * (1.0 - (0.04 + 0.96 * s)));
    var pd = 0.0;
    if bounce {
        pd = shading_luminance(diffuse);
    }
    let sum = pg + pd;
    if !(sum > 0.0) {
        return;
    }
    let choose_glossy = tree_first_of_two(pg, pd, sum, key, depth);
    let frame = tree_basis(n);
    var next = KIND_GLOSSY;
    var next_dir = dir;
    var next_throughput = vec3<f32>(0.0);
    var next_bounces = bounces;
    var roulette = false;
    if !choose_glossy {
        // A diffuse bounce (ray_tree::bounce_onwards), its weight from the drawn half-vector.
        let stream = area_hash32(key ^ BOUNCE_SALT);
        next_dir = tree_cosine_direction(n, area_uniform(stream, depth, 0u), area_uniform(stream, depth, 1u));
        if vec_dot(next_dir, ng) <= 0.0 {
            return;
        }
        let h = vec_normalize(v + next_dir);
        let fd = 0.04 + 0.96 * shading_schlick(clamp(vec_dot(v, h), 0.0, 1.0));
        let weight = c * ((1.0 - metallic) * (1.0 - fd) * (sum / pd));
        next = KIND_INDIRECT;
        next_bounces = bounces + 1u;
        next_throughput = throughput * weight;
        if next_bounces > ROULETTE_BOUNCES {
            let survive = min(vec_max_element(next_throughput), 1.0);
            if area_uniform(stream, depth, 2u) >= survive {
                return;
            }
            next_throughput = next_throughput / survive;
            roulette = true;
        }
    } else {
        let local = vec3<f32>(vec_dot(v, frame.t), vec_dot(v, frame.b), cos_o);
        if local.z <= 0.0 {
            return;
        }
        let stream = area_hash32(key ^ GLOSSY_SALT);
        let u1 = (f32(j) + area_uniform(stream, depth, 0u)) / f32(count);
        let m = tree_sample_vndf(local, alpha, u1, area_uniform(stream, depth, 1u));
        let vm = vec_dot(local, m);
        let l = m * (2.0 * vm) - local;
        next_dir = vec_normalize(frame.t * l.x + frame.b * l.y + n * l.z);
        if l.z <= 0.0 || vec_dot(next_dir, ng) <= 0.0 {
            return;
        }
        let cos_l = l.z;
        let term_o = shading_smith_term(alpha, cos_o);
        let term_l = shading_smith_term(alpha, cos_l);
        let g2_over_g1 = cos_l * (cos_o + term_o) / (cos_l * term_o + cos_o * term_l);
        let f = f0 + (vec3<f32>(1.0) - f0) * shading_schlick(clamp(vm, 0.0, 1.0));
        next_throughput = throughput * (f * (g2_over_g1 * (sum / pg)));
    }
    if roulette || vec_max_element(next_throughput) >= MIN_THROUGHPUT {
        (*tree).info.y = ((*tree).info.y & 0xffu) | (next << 8u) | (next_bounces << 16u);
        (*tree).info.w = medium;
        (*tree).next_dir = vec4<f32>(next_dir, 0.0);
        (*tree).next_throughput = vec4<f32>(next_throughput, 0.0);
    }
}

// Where a path goes on from a glossy hit (CpuTracer::continue_path), once the hit's lights are
// done (its surface and material in `s`): the path's first glossy hit with more than one
// glossy sample and a specular ray left splits (the hit recorded) into continuation 0 (stream
// tree_sub_key(key, 0), throughput / N); any other glossy hit continues with one ray. Then,
// while the path has no next ray and its split has continuations left, the next one starts
// from the split hit (its surface found again as shading_begin finds it, into `s`, so the ray
// leaves from it). One call of tree_glossy_choose for all of them (the kernel's size).
fn tree_glossy_next(s: ptr<function, PixelWork>, tree: ptr<function, GpuTreeState>, key: u32, spent: ptr<function, u32>) {
    let count = grid.glossy_samples;
    // This hit's choice is still to make.
    var pending = (*s).alpha > 0.0 && (*s).search.best.found;
    loop {
        let info = (*tree).info;
        var depth = info.x;
        var bounces = info.y >> 16u;
        var medium = info.z;
        var through = (*tree).throughput.xyz;
        var glossy = true;
        var bounce = bounces < grid.max_bounces;
        var sub = tree_key(*tree, key);
        var j = 0u;
        var n = 1u;
        if pending {
            pending = false;
            glossy = depth - bounces < grid.max_depth && count > 0u;
            if !glossy && !bounce {
                // No ray from here: the split's next continuation, if any.
                continue;
            }
            if count > 1u && glossy && ((*tree).split.x & SPLIT_DONE) == 0u {
                let hit = (*s).search.best;
                (*tree).split = vec4<u32>(SPLIT_DONE, hit.prim, bitcast<u32>(hit.u), bitcast<u32>(hit.v));
                (*tree).split_dir = vec4<f32>(-(*s).view, hit.t);
                (*tree).split_throughput = vec4<f32>(through, 0.0);
                (*tree).split_path = vec4<u32>(depth, bounces, medium, 0u);
                through = through / f32(count);
                sub = tree_sub_key(key, 0u);
                n = count;
            }
        } else {
            let split = (*tree).split.x;
            j = (split & 0xffffu) + 1u;
            if ((info.y >> 8u) & 0xffu) != KIND_PRIMARY || (split & SPLIT_DONE) == 0u || j >= count {
                return;
            }
            *spent += 1u;
            (*tree).split.x = SPLIT_DONE | j;
            let hit = GridHit((*tree).split_dir.w, (*tree).split.y, bitcast<f32>((*tree).split.z), bitcast<f32>((*tree).split.w), true);
            let dir = (*tree).split_dir.xyz;
            let tri = scene_triangle(hit.prim);
            let w = 1.0 - hit.u - hit.v;
            var ng = vec_normalize(vec_cross(tri.v1.xyz - tri.v0.xyz, tri.v2.xyz - tri.v0.xyz));
            if vec_dot(ng, dir) > 0.0 {
                ng = -ng;
            }
            let material = texture_material_at(hit.prim, w, hit.u, hit.v);
            let mr = texture_metallic_roughness_of(material, hit.prim, w, hit.u, hit.v);
            (*s).p = tri.v0.xyz * w + tri.v1.xyz * hit.u + tri.v2.xyz * hit.v;
            (*s).ng = ng;
            (*s).n = shading_normal(hit, w, ng);
            (*s).base_color = material.base_color.xyz;
            (*s).view = -dir;
            (*s).alpha = shading_glossy_alpha(mr.y);
            (*s).metallic = mr.x;
            let path = (*tree).split_path;
            depth = path.x;
            bounces = path.y;
            medium = path.z;
            (*tree).info = vec4<u32>(depth, bounces << 16u, medium, medium);
            bounce = bounces < grid.max_bounces;
            through = (*tree).split_throughput.xyz / f32(count);
            sub = tree_sub_key(key, j);
            n = count;
        }
        tree_glossy_choose(tree, (*s).base_color, (*s).metallic, (*s).alpha, -(*s).view, (*s).ng, (*s).n, through, medium, bounces, depth, glossy, bounce, sub, j, n);
        if (((*tree).info.y >> 8u) & 0xffu) != KIND_PRIMARY {
            return;
        }
    }
}

// CpuTracer::branch_at and ray_tree::next_branch at the hit shading_begin sets up (material
// `m` of index `index`, base color `c`, distance `t` along `dir`): the segment's absorption
// when the path was inside a volume, then the next ray (info.y's next kind, next_dir,
// next_throughput, info.w) when the material is smooth and the depth allows one (a glossy
// hit, `alpha` above 0, chooses later: tree_glossy_next). Returns the albedo the lights see.
fn tree_at_hit(
    tree: ptr<function, GpuTreeState>,
    m: GpuMaterial,
    index: u32,
    c: vec3<f32>,
    t: f32,
    dir: vec3<f32>,
    ng: vec3<f32>,
    n: vec3<f32>,
    entering: bool,
    key: u32,
    alpha: f32,
) -> vec3<f32> {
    let medium = (*tree).info.z;
    var throughput = (*tree).throughput.xyz;
    if medium != NO_MEDIUM {
        throughput = throughput * tree_attenuation(scene_material(medium).attenuation.xyz, t);
        (*tree).throughput = vec4<f32>(throughput, 0.0);
    }
    let kind = (*tree).info.y & 0xffu;
    let bounces = (*tree).info.y >> 16u;
    (*tree).info.y = kind | (bounces << 16u);
    let is_smooth = (m.tree_flags & TREE_SMOOTH) != 0u;
    let depth = (*tree).info.x;
    let specular = depth - bounces < grid.max_depth;
    let bounce = bounces < grid.max_bounces;
    if HAS_GLOSSY && alpha > 0.0 {
        // A glossy hit chooses once its lights are done (tree_glossy_next).
        return c;
    }
    if !is_smooth && !bounce {
        return c;
    }
    var l = Lobes(c, vec3<f32>(0.0), vec3<f32>(0.0), 1.0, 0.0, 0.0);
    if is_smooth {
        l = tree_lobes(m, c, dir, n, entering);
    }
    if !specular {
        if !bounce {
            return l.albedo;
        }
        // Past the specular depth limit only the Lambertian part may bounce on.
        l.reflect = vec3<f32>(0.0);
        l.transmit = vec3<f32>(0.0);
    }
    var diffuse = vec3<f32>(0.0);
    if bounce {
        diffuse = l.albedo;
    }
    let pr = shading_luminance(l.reflect);
    let pt = shading_luminance(l.transmit);
    let pd = shading_luminance(diffuse);
    // The lobe followed (ray_tree::next_branch): 0 reflection, 1 transmission, 2 a diffuse
    // bounce, with its weight divided by its odds.
    var lobe = 0u;
    var weight = l.reflect;
    if pd > 0.0 {
        let sum = pr + pt + pd;
        let pick = area_uniform(area_hash32(key ^ CHOICE_SALT), depth, 0u) * sum;
        if pick < pr {
            weight = l.reflect * (sum / pr);
        } else if pick < pr + pt {
            lobe = 1u;
            weight = l.transmit * (sum / pt);
        } else {
            lobe = 2u;
            weight = diffuse * (sum / pd);
        }
    } else {
        let sum = pr + pt;
        if !(sum > 0.0) {
            return l.albedo;
        }
        lobe = select(1u, 0u, tree_first_of_two(pr, pt, sum, key, depth));
        if lobe == 0u && pt > 0.0 {
            weight = l.reflect * (sum / pr);
        } else if lobe == 1u {
            weight = l.transmit;
            if pr > 0.0 {
                weight = l.transmit * (sum / pt);
            }
        }
    }
    var next = KIND_REFLECTION;
    var next_dir = dir;
    var next_medium = medium;
    var next_bounces = bounces;
    var roulette = false;
    var survive = 1.0;
    if lobe == 0u {
        next_dir = tree_reflect_dir(dir, n, ng, l.cos_i);
    } else if lobe == 1u {
        next = KIND_REFRACTION;
        if (m.tree_flags & TREE_THIN) == 0u {
            next_medium = select(NO_MEDIUM, index, entering);
            next_dir = tree_refract_dir(dir, n, ng, l.eta, l.cos_i, l.cos_t);
        }
    } else {
        // ray_tree::bounce_branch.
        next = KIND_INDIRECT;
        let stream = area_hash32(key ^ BOUNCE_SALT);
        next_dir = tree_cosine_direction(n, area_uniform(stream, depth, 0u), area_uniform(stream, depth, 1u));
        if !(vec_dot(next_dir, ng) > 0.0) {
            return l.albedo;
        }
        next_bounces = bounces + 1u;
        if next_bounces > ROULETTE_BOUNCES {
            survive = min(vec_max_element(throughput * weight), 1.0);
            if area_uniform(stream, depth, 2u) >= survive {
                return l.albedo;
            }
            roulette = true;
        }
    }
    var next_throughput = throughput * weight;
    if roulette {
        // ray_tree::bounce_branch divides the product by the survival odds.
        next_throughput = next_throughput / survive;
    }
    if roulette || vec_max_element(next_throughput) >= MIN_THROUGHPUT {
        (*tree).info.y = kind | (next << 8u) | (next_bounces << 16u);
        (*tree).info.w = next_medium;
        (*tree).next_dir = vec4<f32>(next_dir, 0.0);
        (*tree).next_throughput = vec4<f32>(next_throughput, 0.0);
    }
    return l.albedo;
}

// The hit's lights are done (PH_FINISH): its light, times the path's throughput, joins the
// radiance (CpuTracer::follow_tree's order); the camera ray's hit gives the AOVs; then the next
// ray, if tree_at_hit chose one, starts its closest-hit search (counted in `c`).
fn tree_vertex_done(
    s: ptr<function, PixelWork>,
    tree: ptr<function, GpuTreeState>,
    px: ptr<function, GpuPixel>,
    mailbox: ptr<function, MailboxSlots>,
    spent: ptr<function, u32>,
    c: ptr<function, Counters>,
    key: u32,
) {
    *spent += 1u;
    (*tree).radiance = vec4<f32>((*tree).radiance.xyz + (*tree).throughput.xyz * (*s).color, 0.0);
    let hit = (*s).search.best;
    if (*tree).info.x == 0u && pixel_sample((*s).slot) == CENTRE {
        if hit.found {
            (*px).depth = hit.t;
            (*px).prim = hit.prim;
        }
        (*px).color.w = shading_result(*s).w;
    }
    var next = ((*tree).info.y >> 8u) & 0xffu;
    if HAS_GLOSSY {
        tree_glossy_next(s, tree, key, spent);
        next = ((*tree).info.y >> 8u) & 0xffu;
    }
    if next == KIND_PRIMARY {
        return;
    }
    let bounces = (*tree).info.y >> 16u;
    (*tree).info = vec4<u32>((*tree).info.x + 1u, next | (bounces << 16u), (*tree).info.w, (*tree).info.w);
    (*tree).throughput = (*tree).next_throughput;
    var side = -(*s).ng;
    if next == KIND_REFLECTION || next == KIND_INDIRECT || next == KIND_GLOSSY {
        side = (*s).ng;
    }
    let ray = intersect_make_ray(intersect_offset_origin((*s).p, side), (*tree).next_dir.xyz);
    (*s).origin = ray.origin;
    (*s).dir = ray.dir;
    (*s).t_max = NEVER;
    // Copied out and back: see grid_search_advance.
    var search = (*s).search;
    search.best = GridHit(NEVER, NO_PRIM, 0.0, 0.0, false);
    grid_search_start(ray, NEVER, &search, mailbox, spent, c);
    (*s).search = search;
    (*s).phase = PH_CLOSEST;
}

// Adds a secondary ray's counters (since the last call) to the pixel's, by its kind.
fn tree_count(px: ptr<function, GpuPixel>, c: ptr<function, Counters>, kind: u32) {
    if kind == KIND_REFLECTION {
        (*px).reflection_rays += (*c).rays;
        (*px).reflection_cells += (*c).cells;
        (*px).reflection_tests += (*c).tests;
    } else if kind == KIND_INDIRECT {
        (*px).indirect_rays += (*c).rays;
        (*px).indirect_cells += (*c).cells;
        (*px).indirect_tests += (*c).tests;
    } else if kind == KIND_GLOSSY {
        (*px).glossy_rays += (*c).rays;
        (*px).glossy_cells += (*c).cells;
        (*px).glossy_tests += (*c).tests;
    } else {
        (*px).refraction_rays += (*c).rays;
        (*px).refraction_cells += (*c).cells;
        (*px).refraction_tests += (*c).tests;
    }
    (*px).truncated |= (*c).truncated;
    *c = Counters(0u, 0u, 0u, 0u, 0u, 0u, 0u, 0u);
}
