//! The recursive ray tree (Whitted): at a hit on a perfectly smooth material
//! ([`Specular`]) the light splits into a mirror reflection, a transmission and a Lambertian
//! part; the tracers follow one secondary ray per hit, iteratively, up to a depth limit.
//! Twin: `shaders/shared/ray_tree.wgsl`, with the same operations in the same order.
//!
//! - **Fresnel.** The dielectric layer uses the exact unpolarised Fresnel equations (which give
//!   total internal reflection where `sin t >= 1`); the metal uses Schlick's form with F0 = the
//!   base color, as glTF's metal model does.
//! - **Lobes.** With metallic `m`, transmission `tr`, dielectric Fresnel `F`, base color `c`:
//!   reflection `m * (c + (1 - c)(1 - cos)^5) + (1 - m) F`, transmission `(1 - m) tr (1 - F) c`,
//!   Lambertian albedo `(1 - m)(1 - tr)(1 - F) c` (lit by the shadow rays as before).
//! - **One branch per hit.** Where both reflection and transmission carry light (glass), one of
//!   them is followed, chosen by a hash of the camera sample and the depth with probability in
//!   proportion to its luminance, and its weight divided by that probability: unbiased, the
//!   same on both paths bit for bit, and no stack on the GPU. Mirrors and total internal
//!   reflection never choose.
//! - **Cut-offs.** At most `max_depth` secondary rays per camera sample, and none once the
//!   path's throughput is below [`MIN_THROUGHPUT`] in every channel.
//! - **Offsets.** A reflected ray starts off the surface on the incoming side, a transmitted one
//!   on the other ([`offset_ray_origin`] along the geometric normal), so no ray meets its own
//!   surface again and none leaks through it.
//! - **Volumes.** Thin walls (no `KHR_materials_volume`) transmit straight on. A volume's
//!   refracted ray enters it; the next hit multiplies the throughput by `exp(-sigma t)`.
//! - **Indirect light** (`--bounces N`, path tracing). The Lambertian part becomes a third lobe
//!   of weight `albedo` while the path has made fewer than N diffuse bounces: the choice is then
//!   among three lobes by luminance, and a diffuse bounce goes in a cosine-weighted direction
//!   about the shading normal (so its weight is the albedo), from its own hash of the sample
//!   and depth. The shadow rays at every vertex are the next-event estimate; a vertex reached by
//!   a diffuse bounce adds no emission where the emissive triangles are sampled as area lights
//!   (the estimate counted it already). Past [`ROULETTE_BOUNCES`] diffuse bounces a path
//!   survives each further one with probability `min(1, max throughput)` (Russian roulette),
//!   its throughput divided by it. With N = 0 nothing of this runs: the tree is the Whitted
//!   tree above, bit for bit.
//! - **Glossy materials** ([`GlossyPoint`], `0 < roughness < GLOSSY_MAX`): glTF's
//!   metallic-roughness BRDF, a GGX specular lobe (alpha = roughness^2, height-correlated
//!   Smith masking-shadowing, Schlick's Fresnel with F0 = mix(0.04, base, metallic)) over the
//!   dielectric's Lambertian part `(1 - metallic)(1 - F_dielectric(v.h)) base / pi`
//!   ([`glossy_brdf`], what every light and area-light sample is shaded with). The path may
//!   continue with a glossy ray sampled from the distribution of visible normals (Heitz 2018,
//!   [`sample_vndf`]), weight `F G2 / G1`, or (with `--bounces`) a diffuse bounce, chosen by
//!   luminance of their estimates as above ([`glossy_branch`]). Glossy rays count against
//!   `--max-depth` like mirror rays, not against `--bounces`; a glossy ray's hit adds no
//!   emission where the area lights are sampled (next-event estimation only, no MIS).
//!   `--glossy-samples N` splits a path at its first glossy hit into N continuations, each
//!   weighted 1/N with its own stream ([`sub_key`]) and its glossy direction stratified in
//!   the first number; deeper glossy hits continue with one ray (no stack on the GPU: its
//!   path re-starts from the stored split vertex for each continuation).

use std::f32::consts::PI;

use glam::Vec3;

use super::area_lights::{hash32, uniform};
use super::luminance;
use crate::geometry::offset_ray_origin;
use crate::scene::{GlossyPoint, Specular};

/// `--max-depth` default: secondary rays per camera sample. Five lets a ray pass through a
/// glass's two walls and back (four surfaces) and reflect once more.
pub const DEFAULT_MAX_DEPTH: u32 = 5;
/// Largest `--max-depth`.
pub const MAX_DEPTH: u32 = 64;
/// A path whose throughput is below this in every channel stops (its light could change an
/// 8-bit pixel by at most about a quarter of a step).
pub const MIN_THROUGHPUT: f32 = 1.0 / 1024.0;
/// "Not inside any volume" (`Path::medium`).
pub const NO_MEDIUM: u32 = u32::MAX;
/// Salt of the branch choice's stream, so it is independent of the area light's samples.
const CHOICE_SALT: u32 = 0x7472_6565;
/// Salt of a diffuse bounce's direction and of the roulette ("bnce").
const BOUNCE_SALT: u32 = 0x626e_6365;
/// Diffuse bounces before Russian roulette may end a path.
pub const ROULETTE_BOUNCES: u32 = 2;
/// `--bounces` default: direct light only (indirect light costs rays and noise; docs/design.md).
pub const DEFAULT_BOUNCES: u32 = 0;
/// Largest `--bounces`.
pub const MAX_BOUNCES: u32 = 64;
/// `--glossy-samples` default: one glossy continuation per glossy hit.
pub const DEFAULT_GLOSSY_SAMPLES: u32 = 1;
/// Largest `--glossy-samples`.
pub const MAX_GLOSSY_SAMPLES: u32 = 64;
/// Salt of a glossy ray's direction stream ("glsy").
const GLOSSY_SALT: u32 = 0x676c_7379;
/// Salt of the streams of a path's continuations at its first glossy hit ("splt").
const SPLIT_SALT: u32 = 0x7370_6c74;

/// The kind of a traced ray, for `--stats`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RayKind {
    /// Mirror reflection, total internal reflection included.
    Reflection,
    /// Transmission: refraction into or out of a volume, or straight through a thin wall.
    Refraction,
    /// A diffuse bounce (indirect light, `--bounces`).
    Indirect,
    /// A glossy ray, sampled from a glossy material's GGX lobe (`--glossy-samples`).
    Glossy,
}

/// How one smooth hit splits its light (all RGB weights of the light arriving along each lobe).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Lobes {
    /// Albedo of the Lambertian part, which the shadow rays light.
    pub albedo: Vec3,
    /// Weight of the mirror reflection.
    pub reflect: Vec3,
    /// Weight of the transmission.
    pub transmit: Vec3,
    /// `eta_i / eta_t` across the surface.
    pub eta: f32,
    /// Cosine of the incidence angle against the shading normal.
    pub cos_i: f32,
    /// Cosine of the refraction angle (0 under total internal reflection).
    pub cos_t: f32,
}

impl Lobes {
    /// A rough material's only lobe: its base color as the Lambertian albedo.
    pub fn lambertian(base: Vec3) -> Lobes {
        Lobes { albedo: base, reflect: Vec3::ZERO, transmit: Vec3::ZERO, eta: 1.0, cos_i: 0.0, cos_t: 0.0 }
    }
}

/// What [`next_branch`] is given for a rough material (whose lobes are
/// [`Lobes::lambertian`]): no metal, no transmission.
pub const ROUGH: Specular =
    Specular { metallic: 0.0, transmission: 0.0, ior: 1.5, thin: true, attenuation: Vec3::ZERO };

/// The exact unpolarised Fresnel reflectance of a dielectric at incidence cosine `cos_i` with
/// `eta = eta_i / eta_t`, and the refraction cosine: `(1, 0)` under total internal reflection.
#[inline]
pub fn fresnel_dielectric(cos_i: f32, eta: f32) -> (f32, f32) {
    let sin2_t = eta * eta * (1.0 - cos_i * cos_i);
    if sin2_t >= 1.0 {
        return (1.0, 0.0);
    }
    let cos_t = (1.0 - sin2_t).sqrt();
    let rs = (eta * cos_i - cos_t) / (eta * cos_i + cos_t);
    let rp = (cos_i - eta * cos_t) / (cos_i + eta * cos_t);
    (0.5 * (rs * rs + rp * rp), cos_t)
}

/// The lobes of `spec` with base color `c` for a ray along `dir` meeting shading normal `n`
/// (facing the ray's origin); `entering`: the ray meets the triangle's front face (its
/// winding's normal points against the ray), i.e. enters a volume rather than leaving it.
pub fn lobes(spec: &Specular, c: Vec3, dir: Vec3, n: Vec3, entering: bool) -> Lobes {
    let cos_i = (-dir.dot(n)).clamp(0.0, 1.0);
    let inside = !entering && !spec.thin && spec.transmission > 0.0;
    let eta = if inside { spec.ior } else { 1.0 / spec.ior };
    let (f, cos_t) = fresnel_dielectric(cos_i, eta);
    let m = spec.metallic;
    let x = 1.0 - cos_i;
    let x2 = x * x;
    let schlick = x2 * x2 * x;
    let metal = c + (Vec3::ONE - c) * schlick;
    let dielectric = (1.0 - m) * (1.0 - f);
    Lobes {
        albedo: c * (dielectric * (1.0 - spec.transmission)),
        reflect: metal * m + Vec3::splat((1.0 - m) * f),
        transmit: c * (dielectric * spec.transmission),
        eta,
        cos_i,
        cos_t,
    }
}

/// The throughput factor of a segment of length `t` inside a volume of coefficient `sigma`.
#[inline]
pub fn attenuation(sigma: Vec3, t: f32) -> Vec3 {
    let a = sigma * t;
    Vec3::new((-a.x).exp(), (-a.y).exp(), (-a.z).exp())
}

/// The secondary ray a hit continues its path with.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Branch {
    /// Reflection or refraction.
    pub kind: RayKind,
    /// Start, off the surface on the side the ray leaves on.
    pub origin: Vec3,
    /// Unit direction.
    pub dir: Vec3,
    /// The path's throughput along it.
    pub throughput: Vec3,
    /// The volume it travels in ([`NO_MEDIUM`]: none).
    pub medium: u32,
    /// Diffuse bounces the path has made, this one included.
    pub bounces: u32,
}

/// A hit as the tree needs it.
#[derive(Clone, Copy, Debug)]
pub struct TreeHit {
    /// The incoming ray's unit direction.
    pub dir: Vec3,
    /// The hit point.
    pub p: Vec3,
    /// Geometric normal facing the incoming ray's origin.
    pub ng: Vec3,
    /// Shading normal on the side of `ng`.
    pub n: Vec3,
    /// Whether the ray meets the triangle's front face.
    pub entering: bool,
    /// The hit's material index.
    pub material: u32,
}

/// The next ray of a path at `hit` (lobes `l` of material `spec`), whose throughput is
/// `throughput` and medium `medium` so far; `key`: the camera sample's random stream, `depth`
/// the number of secondary rays the path has traced. `None` when nothing carries light on or
/// the throughput falls below [`MIN_THROUGHPUT`]. The caller checks the depth limit.
#[allow(clippy::too_many_arguments)]
pub fn next_branch(
    hit: &TreeHit,
    spec: &Specular,
    l: &Lobes,
    diffuse: Vec3,
    throughput: Vec3,
    medium: u32,
    bounces: u32,
    key: u32,
    depth: u32,
) -> Option<Branch> {
    let pr = luminance(l.reflect);
    let pt = luminance(l.transmit);
    let pd = luminance(diffuse);
    let branch = if pd > 0.0 {
        // Three lobes: one chosen by luminance, its weight divided by its odds.
        let sum = pr + pt + pd;
        if sum.is_nan() {
            return None;
        }
        let pick = uniform(hash32(key ^ CHOICE_SALT), depth, 0) * sum;
        if pick < pr {
            reflect_branch(hit, l, l.reflect * (sum / pr), throughput, medium, bounces)
        } else if pick < pr + pt {
            transmit_branch(hit, spec, l, l.transmit * (sum / pt), throughput, medium, bounces)
        } else {
            return bounce_branch(hit, diffuse * (sum / pd), throughput, medium, bounces, key, depth);
        }
    } else {
        let sum = pr + pt;
        if sum.is_nan() || sum <= 0.0 {
            return None;
        }
        if first_of_two(pr, pt, sum, key, depth) {
            let weight = if pt <= 0.0 { l.reflect } else { l.reflect * (sum / pr) };
            reflect_branch(hit, l, weight, throughput, medium, bounces)
        } else {
            let weight = if pr <= 0.0 { l.transmit } else { l.transmit * (sum / pt) };
            transmit_branch(hit, spec, l, weight, throughput, medium, bounces)
        }
    };
    (branch.throughput.max_element() >= MIN_THROUGHPUT).then_some(branch)
}

/// Whether a hit with two lobes of luminance `a` and `b` (`sum = a + b > 0`) follows the
/// first: always where the second carries nothing, never where the first does not, else with
/// odds `a / sum` from the camera sample's stream `key` at `depth`.
fn first_of_two(a: f32, b: f32, sum: f32, key: u32, depth: u32) -> bool {
    if b <= 0.0 {
        true
    } else if a <= 0.0 {
        false
    } else {
        uniform(hash32(key ^ CHOICE_SALT), depth, 0) * sum < a
    }
}

/// The mirror reflection of `hit` with lobe weight `weight`.
fn reflect_branch(hit: &TreeHit, l: &Lobes, weight: Vec3, throughput: Vec3, medium: u32, bounces: u32) -> Branch {
    Branch {
        kind: RayKind::Reflection,
        origin: offset_ray_origin(hit.p, hit.ng),
        dir: reflect_dir(hit.dir, hit.n, hit.ng, l.cos_i),
        throughput: throughput * weight,
        medium,
        bounces,
    }
}

/// The transmission through `hit` with lobe weight `weight`: straight on through a thin
/// wall, else refracted into or out of the material's volume.
fn transmit_branch(
    hit: &TreeHit,
    spec: &Specular,
    l: &Lobes,
    weight: Vec3,
    throughput: Vec3,
    medium: u32,
    bounces: u32,
) -> Branch {
    let (dir, medium) = if spec.thin {
        (hit.dir, medium)
    } else {
        let next = if hit.entering { hit.material } else { NO_MEDIUM };
        (refract_dir(hit.dir, hit.n, hit.ng, l.eta, l.cos_i, l.cos_t), next)
    };
    Branch {
        kind: RayKind::Refraction,
        origin: offset_ray_origin(hit.p, -hit.ng),
        dir,
        throughput: throughput * weight,
        medium,
        bounces,
    }
}

/// A diffuse bounce from `hit` with lobe weight `weight`: cosine-weighted about the shading
/// normal, absorbed where that points below the surface, and past [`ROULETTE_BOUNCES`]
/// continued with probability `min(1, max throughput)`, its throughput divided by it.
fn bounce_branch(
    hit: &TreeHit,
    weight: Vec3,
    throughput: Vec3,
    medium: u32,
    bounces: u32,
    key: u32,
    depth: u32,
) -> Option<Branch> {
    let stream = hash32(key ^ BOUNCE_SALT);
    let dir = cosine_direction(hit.n, uniform(stream, depth, 0), uniform(stream, depth, 1));
    if dir.dot(hit.ng) <= 0.0 {
        return None;
    }
    bounce_onwards(hit, dir, weight, throughput, medium, bounces, stream, depth)
}

/// A diffuse bounce from `hit` along `dir` (drawn from `stream`) with lobe weight `weight`:
/// the roulette, then the branch.
#[allow(clippy::too_many_arguments)]
fn bounce_onwards(
    hit: &TreeHit,
    dir: Vec3,
    weight: Vec3,
    throughput: Vec3,
    medium: u32,
    bounces: u32,
    stream: u32,
    depth: u32,
) -> Option<Branch> {
    let mut through = throughput * weight;
    let bounces = bounces + 1;
    if bounces > ROULETTE_BOUNCES {
        let survive = through.max_element().min(1.0);
        if uniform(stream, depth, 2) >= survive {
            return None;
        }
        through /= survive;
    } else if through.max_element() < MIN_THROUGHPUT {
        return None;
    }
    Some(Branch {
        kind: RayKind::Indirect,
        origin: offset_ray_origin(hit.p, hit.ng),
        dir,
        throughput: through,
        medium,
        bounces,
    })
}

/// The key of continuation `j` of a path (stream `key`) split at its first glossy hit.
#[inline]
pub fn sub_key(key: u32, j: u32) -> u32 {
    hash32(key ^ hash32(SPLIT_SALT ^ j))
}

/// Schlick's `(1 - cos)^5`, squared twice and multiplied as [`lobes`] does.
#[inline]
fn schlick_weight(cos: f32) -> f32 {
    let x = 1.0 - cos;
    let x2 = x * x;
    x2 * x2 * x
}

/// GGX's normal distribution at a half-vector of cosine `cos_h` and squared sine `sin2_h`
/// with the normal: `alpha^2 / (pi (alpha^2 cos^2 + sin^2)^2)`. The sine comes from a cross
/// product, not from `1 - cos^2`, which f32 cannot resolve near the peak of a small alpha.
#[inline]
pub fn ggx_d(alpha: f32, cos_h: f32, sin2_h: f32) -> f32 {
    let a2 = alpha * alpha;
    let d = a2 * (cos_h * cos_h) + sin2_h;
    a2 / (PI * d * d)
}

/// `sqrt(alpha^2 + (1 - alpha^2) cos^2)`: Smith's term for a direction of cosine `cos`.
#[inline]
fn smith_term(alpha: f32, cos: f32) -> f32 {
    let a2 = alpha * alpha;
    (a2 + (1.0 - a2) * cos * cos).sqrt()
}

/// The height-correlated Smith visibility `G2 / (4 cos_o cos_l)` of GGX (glTF's `V`).
#[inline]
pub fn smith_visibility(alpha: f32, cos_o: f32, cos_l: f32) -> f32 {
    0.5 / (cos_l * smith_term(alpha, cos_o) + cos_o * smith_term(alpha, cos_l))
}

/// F0 of a glossy point: `mix(0.04, base, metallic)`.
#[inline]
fn glossy_f0(g: &GlossyPoint) -> Vec3 {
    Vec3::splat(0.04 * (1.0 - g.metallic)) + g.base * g.metallic
}

/// The BRDF of glossy point `g` (shading normal `n`) from unit `l` towards unit `v` (both on
/// `n`'s side): the GGX specular lobe `F D G2 / (4 cos_o cos_l)` plus the dielectric's
/// Lambertian part `(1 - metallic)(1 - F_dielectric) base / pi`, Fresnel at `v.h`. A light's
/// irradiance times it is its reflected radiance. Twin: shading.wgsl `shading_glossy_brdf`.
pub fn glossy_brdf(g: &GlossyPoint, v: Vec3, n: Vec3, l: Vec3) -> Vec3 {
    let cos_o = v.dot(n).clamp(0.0, 1.0);
    let cos_l = l.dot(n).clamp(0.0, 1.0);
    let h = (v + l).normalize();
    let cos_h = n.dot(h).clamp(0.0, 1.0);
    let sin2_h = n.cross(h).length_squared();
    let s = schlick_weight(v.dot(h).clamp(0.0, 1.0));
    let f0 = glossy_f0(g);
    let f = f0 + (Vec3::ONE - f0) * s;
    let specular = ggx_d(g.alpha, cos_h, sin2_h) * smith_visibility(g.alpha, cos_o, cos_l);
    let diffuse = g.base * ((1.0 - g.metallic) * (1.0 - (0.04 + 0.96 * s)) * (1.0 / PI));
    diffuse + f * specular
}

/// The orthonormal basis (t, b) about unit `n` of Duff et al. (2017), as [`cosine_direction`]
/// builds it.
#[inline]
fn basis(n: Vec3) -> (Vec3, Vec3) {
    let sign = if n.z >= 0.0 { 1.0 } else { -1.0 };
    let a = -1.0 / (sign + n.z);
    let b = n.x * n.y * a;
    (Vec3::new(1.0 + sign * n.x * n.x * a, sign * b, -sign * n.x), Vec3::new(b, sign + n.y * n.y * a, -n.y))
}

/// `(cos, sin)` of `2 pi u` for `u` in [0, 1], from the same f32 multiplications and additions
/// on both paths (no `sin`/`cos` intrinsic, whose last bits differ between libm and the GPU
/// driver): the turn folded to the nearest quarter exactly (`4u` and its rounding are exact
/// on the uniforms' 2^-24 grid), then Taylor polynomials to the 11th/10th power on
/// [-pi/4, pi/4] (error below 4e-8). Twin: ray_tree.wgsl `tree_turn`.
#[inline]
pub fn turn(u: f32) -> (f32, f32) {
    let t = 4.0 * u;
    let q = (t + 0.5).floor();
    let x = (t - q) * (0.5 * PI);
    let x2 = x * x;
    let s = x
        * (1.0
            + x2 * (-1.0 / 6.0
                + x2 * (1.0 / 120.0 + x2 * (-1.0 / 5040.0 + x2 * (1.0 / 362_880.0 - x2 * (1.0 / 39_916_800.0))))));
    let c =
        1.0 + x2 * (-0.5 + x2 * (1.0 / 24.0 + x2 * (-1.0 / 720.0 + x2 * (1.0 / 40_320.0 - x2 * (1.0 / 3_628_800.0)))));
    match (q as i32) & 3 {
        0 => (c, s),
        1 => (-s, c),
        2 => (-c, -s),
        _ => (s, -c),
    }
}

/// A GGX microfacet normal, in the frame where the normal is +z, drawn from the distribution
/// of normals visible from `v` (unit, `v.z >= 0`) with `(u1, u2)` in [0, 1]^2 (Heitz 2018,
/// "Sampling the GGX Distribution of Visible Normals"). Twin: ray_tree.wgsl
/// `tree_sample_vndf`.
pub fn sample_vndf(v: Vec3, alpha: f32, u1: f32, u2: f32) -> Vec3 {
    let vh = Vec3::new(alpha * v.x, alpha * v.y, v.z).normalize();
    let lensq = vh.x * vh.x + vh.y * vh.y;
    let t1 = if lensq > 0.0 { Vec3::new(-vh.y, vh.x, 0.0) / lensq.sqrt() } else { Vec3::X };
    let t2 = vh.cross(t1);
    let r = u1.sqrt();
    let (cos, sin) = turn(u2);
    let p1 = r * cos;
    let s = 0.5 * (1.0 + vh.z);
    let p2 = (1.0 - s) * (1.0 - p1 * p1).max(0.0).sqrt() + s * (r * sin);
    let nh = t1 * p1 + t2 * p2 + vh * (1.0 - p1 * p1 - p2 * p2).max(0.0).sqrt();
    Vec3::new(alpha * nh.x, alpha * nh.y, nh.z.max(0.0)).normalize()
}

/// Where a glossy hit may continue to: the glossy lobe (within `--max-depth` and with glossy
/// samples), the diffuse bounce (within `--bounces`), and the stratum `(j, n)` of the glossy
/// direction's first number (`(0, 1)`: unstratified).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GlossyChoice {
    /// The glossy lobe may be followed.
    pub glossy: bool,
    /// The diffuse part may bounce.
    pub bounce: bool,
    /// Stratum `j` of `n` of the glossy direction.
    pub stratum: (u32, u32),
}

/// The next ray of a path at glossy `hit` (material `g`), as [`next_branch`] chooses for a
/// smooth one: the glossy lobe (estimate `F(cos_o)`) and the diffuse part (estimate
/// `(1 - metallic)(1 - F_dielectric(cos_o)) base`, only with `choice.bounce`) by luminance,
/// the chosen one's weight divided by its odds. A glossy ray's direction is the mirror of `v`
/// about a visible GGX normal ([`sample_vndf`]), weight `F(v.h) G2 / G1`; a diffuse bounce's
/// is cosine-weighted, weight `(1 - metallic)(1 - F_dielectric(v.h)) base`. `None` when the
/// sampled direction leaves below the surface, nothing carries light or the path is too weak.
#[allow(clippy::too_many_arguments)]
pub fn glossy_branch(
    hit: &TreeHit,
    g: &GlossyPoint,
    choice: GlossyChoice,
    throughput: Vec3,
    medium: u32,
    bounces: u32,
    key: u32,
    depth: u32,
) -> Option<Branch> {
    let v = -hit.dir;
    let cos_o = v.dot(hit.n).clamp(0.0, 1.0);
    let s = schlick_weight(cos_o);
    let f0 = glossy_f0(g);
    let pg = if choice.glossy { luminance(f0 + (Vec3::ONE - f0) * s) } else { 0.0 };
    let diffuse = g.base * ((1.0 - g.metallic) * (1.0 - (0.04 + 0.96 * s)));
    let pd = if choice.bounce { luminance(diffuse) } else { 0.0 };
    let sum = pg + pd;
    if sum.is_nan() || sum <= 0.0 {
        return None;
    }
    let glossy = first_of_two(pg, pd, sum, key, depth);
    let (t, b) = basis(hit.n);
    if !glossy {
        // A diffuse bounce, its weight from the half-vector of the drawn direction.
        let stream = hash32(key ^ BOUNCE_SALT);
        let dir = cosine_direction(hit.n, uniform(stream, depth, 0), uniform(stream, depth, 1));
        if dir.dot(hit.ng) <= 0.0 {
            return None;
        }
        let h = (v + dir).normalize();
        let fd = 0.04 + 0.96 * schlick_weight(v.dot(h).clamp(0.0, 1.0));
        let weight = g.base * ((1.0 - g.metallic) * (1.0 - fd) * (sum / pd));
        return bounce_onwards(hit, dir, weight, throughput, medium, bounces, stream, depth);
    }
    let local = Vec3::new(v.dot(t), v.dot(b), cos_o);
    if local.z <= 0.0 {
        return None;
    }
    let stream = hash32(key ^ GLOSSY_SALT);
    let (j, n) = choice.stratum;
    let u1 = (j as f32 + uniform(stream, depth, 0)) / n as f32;
    let m = sample_vndf(local, g.alpha, u1, uniform(stream, depth, 1));
    let vm = local.dot(m);
    let l = m * (2.0 * vm) - local;
    let dir = (t * l.x + b * l.y + hit.n * l.z).normalize();
    if l.z <= 0.0 || dir.dot(hit.ng) <= 0.0 {
        return None;
    }
    let cos_l = l.z;
    let (term_o, term_l) = (smith_term(g.alpha, cos_o), smith_term(g.alpha, cos_l));
    let g2_over_g1 = cos_l * (cos_o + term_o) / (cos_l * term_o + cos_o * term_l);
    let f = f0 + (Vec3::ONE - f0) * schlick_weight(vm.clamp(0.0, 1.0));
    let through = throughput * (f * (g2_over_g1 * (sum / pg)));
    (through.max_element() >= MIN_THROUGHPUT).then_some(Branch {
        kind: RayKind::Glossy,
        origin: offset_ray_origin(hit.p, hit.ng),
        dir,
        throughput: through,
        medium,
        bounces,
    })
}

/// A cosine-weighted direction about the unit normal `n` from `(u, v)` in [0, 1)^2: the
/// concentric disc point lifted onto the hemisphere (Malley's method), in the orthonormal
/// basis of Duff et al. (2017).
pub fn cosine_direction(n: Vec3, u: f32, v: f32) -> Vec3 {
    let (x, y) = crate::camera::concentric_disc(u, v);
    let z = (1.0 - x * x - y * y).max(0.0).sqrt();
    let sign = if n.z >= 0.0 { 1.0 } else { -1.0 };
    let a = -1.0 / (sign + n.z);
    let b = n.x * n.y * a;
    let t = Vec3::new(1.0 + sign * n.x * n.x * a, sign * b, -sign * n.x);
    let bt = Vec3::new(b, sign + n.y * n.y * a, -n.y);
    (t * x + bt * y + n * z).normalize()
}

/// Mirror direction of `dir` about the shading normal `n` (`cos_i = -dir.n`); about the
/// geometric normal `ng` instead where the shading normal would send it into the surface.
pub fn reflect_dir(dir: Vec3, n: Vec3, ng: Vec3, cos_i: f32) -> Vec3 {
    let r = (dir + n * (2.0 * cos_i)).normalize();
    if r.dot(ng) > 0.0 {
        return r;
    }
    let cos_g = (-dir.dot(ng)).clamp(0.0, 1.0);
    (dir + ng * (2.0 * cos_g)).normalize()
}

/// Snell refraction of `dir` through the shading normal `n`; through the geometric normal
/// `ng` where that would not cross the surface (straight on if even that reflects totally).
pub fn refract_dir(dir: Vec3, n: Vec3, ng: Vec3, eta: f32, cos_i: f32, cos_t: f32) -> Vec3 {
    let t = (dir * eta + n * (eta * cos_i - cos_t)).normalize();
    if t.dot(ng) < 0.0 {
        return t;
    }
    let cos_g = (-dir.dot(ng)).clamp(0.0, 1.0);
    let sin2_t = eta * eta * (1.0 - cos_g * cos_g);
    if sin2_t >= 1.0 {
        return dir;
    }
    let cos_gt = (1.0 - sin2_t).sqrt();
    (dir * eta + ng * (eta * cos_g - cos_gt)).normalize()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn glass(thin: bool) -> Specular {
        Specular { metallic: 0.0, transmission: 1.0, ior: 1.5, thin, attenuation: Vec3::ZERO }
    }

    #[test]
    fn fresnel_at_normal_incidence_is_the_squared_ratio_and_total_past_the_critical_angle() {
        let (f, cos_t) = fresnel_dielectric(1.0, 1.0 / 1.5);
        assert!((f - 0.04).abs() < 1e-6 && (cos_t - 1.0).abs() < 1e-6);
        let critical = (1.0f32 / 1.5).asin();
        assert_eq!(fresnel_dielectric((critical + 0.01).cos(), 1.5), (1.0, 0.0));
        assert!(fresnel_dielectric((critical - 0.01).cos(), 1.5).0 < 1.0);
        // Grazing incidence reflects everything.
        assert!((fresnel_dielectric(0.0, 1.0 / 1.5).0 - 1.0).abs() < 1e-6);
    }

    #[test]
    fn refraction_obeys_snell_and_energy_is_conserved() {
        let dir = Vec3::new(0.6, -0.8, 0.0);
        let n = Vec3::Y;
        let l = lobes(&glass(false), Vec3::ONE, dir, n, true);
        let t = refract_dir(dir, n, n, l.eta, l.cos_i, l.cos_t);
        // sin t = sin i / 1.5.
        assert!((t.x - 0.6 / 1.5).abs() < 1e-6 && t.y < 0.0);
        let total = l.albedo + l.reflect + l.transmit;
        assert!((total - Vec3::ONE).abs().max_element() < 1e-6);
        let r = reflect_dir(dir, n, n, l.cos_i);
        assert!((r - Vec3::new(0.6, 0.8, 0.0)).abs().max_element() < 1e-6);
    }

    #[test]
    fn a_mirror_reflects_its_base_color_and_never_chooses() {
        let mirror = Specular { metallic: 1.0, transmission: 0.0, ior: 1.5, thin: true, attenuation: Vec3::ZERO };
        let c = Vec3::new(0.9, 0.5, 0.1);
        let dir = -Vec3::Y;
        let l = lobes(&mirror, c, dir, Vec3::Y, true);
        assert_eq!((l.reflect, l.albedo, l.transmit), (c, Vec3::ZERO, Vec3::ZERO));
        let hit = TreeHit { dir, p: Vec3::ZERO, ng: Vec3::Y, n: Vec3::Y, entering: true, material: 1 };
        for key in 0..64 {
            let b = next_branch(&hit, &mirror, &l, Vec3::ZERO, Vec3::ONE, NO_MEDIUM, 0, key, 0).unwrap();
            assert_eq!((b.kind, b.throughput, b.dir), (RayKind::Reflection, c, Vec3::Y));
            assert!(b.origin.y > 0.0);
        }
    }

    #[test]
    fn glass_chooses_by_fresnel_and_enters_and_leaves_its_volume() {
        let spec = glass(false);
        let dir = -Vec3::Y;
        let l = lobes(&spec, Vec3::ONE, dir, Vec3::Y, true);
        let hit = TreeHit { dir, p: Vec3::ZERO, ng: Vec3::Y, n: Vec3::Y, entering: true, material: 3 };
        let (mut reflected, n) = (0, 4000);
        for key in 0..n {
            let b = next_branch(&hit, &spec, &l, Vec3::ZERO, Vec3::ONE, NO_MEDIUM, 0, key, 0).unwrap();
            match b.kind {
                RayKind::Reflection => reflected += 1,
                RayKind::Refraction => {
                    assert_eq!(b.medium, 3);
                    assert!(b.origin.y < 0.0 && b.dir == dir);
                }
                RayKind::Indirect | RayKind::Glossy => panic!("no diffuse bounce or glossy ray at smooth glass"),
            }
        }
        // F = 0.04 at normal incidence.
        let share = reflected as f32 / n as f32;
        assert!((share - 0.04).abs() < 0.015, "{share}");
        let out = TreeHit { entering: false, ..hit };
        let l = lobes(&spec, Vec3::ONE, dir, Vec3::Y, false);
        let b = (0..64).find_map(|k| {
            next_branch(&out, &spec, &l, Vec3::ZERO, Vec3::ONE, 3, 0, k, 1).filter(|b| b.kind == RayKind::Refraction)
        });
        assert_eq!(b.unwrap().medium, NO_MEDIUM);
    }

    /// GGX's distribution is normalised (the integral of `D cos` over the hemisphere is 1),
    /// down to the smallest alpha, by the midpoint rule in f64 over `ggx_d`'s f32.
    #[test]
    fn ggx_is_normalised_and_the_brdf_reciprocal() {
        for roughness in [crate::scene::MIN_GLOSSY_ROUGHNESS, 0.2, 0.5, 0.7] {
            let alpha = roughness * roughness;
            let n = 200_000;
            let dt = std::f64::consts::FRAC_PI_2 / n as f64;
            let integral: f64 = (0..n)
                .map(|i| {
                    let (sin, cos) = ((i as f64 + 0.5) * dt).sin_cos();
                    let d = ggx_d(alpha, cos as f32, (sin * sin) as f32) as f64;
                    d * cos * sin * dt * 2.0 * std::f64::consts::PI
                })
                .sum();
            assert!((integral - 1.0).abs() < 2e-3, "roughness {roughness}: {integral}");
        }
        let g = GlossyPoint { base: Vec3::new(0.8, 0.5, 0.2), metallic: 0.4, alpha: 0.09 };
        let (v, l) = (Vec3::new(0.3, 0.1, 0.9).normalize(), Vec3::new(-0.5, 0.2, 0.7).normalize());
        let (a, b) = (glossy_brdf(&g, v, Vec3::Z, l), glossy_brdf(&g, l, Vec3::Z, v));
        assert!(((a - b) / a).abs().max_element() < 1e-5, "{a} {b}");
    }

    /// A glossy hit without bounces always continues with a glossy ray (or none, below the
    /// surface), above the surface, its weight at most F's (G2 <= G1) and positive.
    #[test]
    fn glossy_branches_stay_above_the_surface() {
        let g = GlossyPoint { base: Vec3::new(0.9, 0.6, 0.3), metallic: 1.0, alpha: 0.25 };
        let dir = Vec3::new(0.5, 0.0, -0.5).normalize();
        let hit = TreeHit { dir, p: Vec3::ZERO, ng: Vec3::Z, n: Vec3::Z, entering: true, material: 1 };
        let choice = GlossyChoice { glossy: true, bounce: false, stratum: (0, 1) };
        let mut made = 0;
        for key in 0..2000 {
            let Some(b) = glossy_branch(&hit, &g, choice, Vec3::ONE, NO_MEDIUM, 0, key, 0) else { continue };
            made += 1;
            assert_eq!(b.kind, RayKind::Glossy);
            assert!(b.dir.z > 0.0 && b.origin.z > 0.0 && (b.dir.length() - 1.0).abs() < 1e-5);
            assert!(b.throughput.min_element() > 0.0 && b.throughput.cmple(Vec3::ONE + 1e-5).all(), "{b:?}");
        }
        assert!(made > 1800, "{made}");
        let none = GlossyChoice { glossy: false, bounce: false, stratum: (0, 1) };
        assert!(glossy_branch(&hit, &g, none, Vec3::ONE, NO_MEDIUM, 0, 0, 0).is_none());
        let bounce = GlossyChoice { glossy: false, bounce: true, stratum: (0, 1) };
        let dielectric = GlossyPoint { metallic: 0.0, ..g };
        let b = glossy_branch(&hit, &dielectric, bounce, Vec3::ONE, NO_MEDIUM, 0, 3, 0).unwrap();
        assert_eq!((b.kind, b.bounces), (RayKind::Indirect, 1));
    }

    #[test]
    fn a_thin_wall_transmits_straight_on_and_weak_paths_stop() {
        let spec = glass(true);
        let dir = Vec3::new(0.6, -0.8, 0.0);
        let l = lobes(&spec, Vec3::ONE, dir, Vec3::Y, false);
        assert!(l.eta < 1.0, "a thin wall is always entered");
        let hit = TreeHit { dir, p: Vec3::ZERO, ng: Vec3::Y, n: Vec3::Y, entering: false, material: 1 };
        let b = (0..64).find_map(|k| {
            next_branch(&hit, &spec, &l, Vec3::ZERO, Vec3::ONE, NO_MEDIUM, 0, k, 0)
                .filter(|b| b.kind == RayKind::Refraction)
        });
        assert_eq!(b.unwrap().dir, dir);
        assert!(next_branch(&hit, &spec, &l, Vec3::ZERO, Vec3::splat(1e-4), NO_MEDIUM, 0, 0, 0).is_none());
        assert_eq!(attenuation(Vec3::new(0.0, 1.0, 2.0), 0.5), Vec3::new(1.0, (-0.5f32).exp(), (-1.0f32).exp()));
    }
}
