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

use glam::Vec3;

use super::area_lights::{hash32, uniform};
use super::luminance;
use crate::geometry::offset_ray_origin;
use crate::scene::Specular;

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

/// The kind of a traced ray, for `--stats`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RayKind {
    /// Mirror reflection, total internal reflection included.
    Reflection,
    /// Transmission: refraction into or out of a volume, or straight through a thin wall.
    Refraction,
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
pub fn next_branch(
    hit: &TreeHit,
    spec: &Specular,
    l: &Lobes,
    throughput: Vec3,
    medium: u32,
    key: u32,
    depth: u32,
) -> Option<Branch> {
    let pr = luminance(l.reflect);
    let pt = luminance(l.transmit);
    let sum = pr + pt;
    if sum.is_nan() || sum <= 0.0 {
        return None;
    }
    let reflect = if pt <= 0.0 {
        true
    } else if pr <= 0.0 {
        false
    } else {
        uniform(hash32(key ^ CHOICE_SALT), depth, 0) * sum < pr
    };
    let branch = if reflect {
        let weight = if pt <= 0.0 { l.reflect } else { l.reflect * (sum / pr) };
        Branch {
            kind: RayKind::Reflection,
            origin: offset_ray_origin(hit.p, hit.ng),
            dir: reflect_dir(hit.dir, hit.n, hit.ng, l.cos_i),
            throughput: throughput * weight,
            medium,
        }
    } else {
        let weight = if pr <= 0.0 { l.transmit } else { l.transmit * (sum / pt) };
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
        }
    };
    (branch.throughput.max_element() >= MIN_THROUGHPUT).then_some(branch)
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
            let b = next_branch(&hit, &mirror, &l, Vec3::ONE, NO_MEDIUM, key, 0).unwrap();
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
            let b = next_branch(&hit, &spec, &l, Vec3::ONE, NO_MEDIUM, key, 0).unwrap();
            match b.kind {
                RayKind::Reflection => reflected += 1,
                RayKind::Refraction => {
                    assert_eq!(b.medium, 3);
                    assert!(b.origin.y < 0.0 && b.dir == dir);
                }
            }
        }
        // F = 0.04 at normal incidence.
        let share = reflected as f32 / n as f32;
        assert!((share - 0.04).abs() < 0.015, "{share}");
        let out = TreeHit { entering: false, ..hit };
        let l = lobes(&spec, Vec3::ONE, dir, Vec3::Y, false);
        let b = (0..64)
            .find_map(|k| next_branch(&out, &spec, &l, Vec3::ONE, 3, k, 1).filter(|b| b.kind == RayKind::Refraction));
        assert_eq!(b.unwrap().medium, NO_MEDIUM);
    }

    #[test]
    fn a_thin_wall_transmits_straight_on_and_weak_paths_stop() {
        let spec = glass(true);
        let dir = Vec3::new(0.6, -0.8, 0.0);
        let l = lobes(&spec, Vec3::ONE, dir, Vec3::Y, false);
        assert!(l.eta < 1.0, "a thin wall is always entered");
        let hit = TreeHit { dir, p: Vec3::ZERO, ng: Vec3::Y, n: Vec3::Y, entering: false, material: 1 };
        let b = (0..64).find_map(|k| {
            next_branch(&hit, &spec, &l, Vec3::ONE, NO_MEDIUM, k, 0).filter(|b| b.kind == RayKind::Refraction)
        });
        assert_eq!(b.unwrap().dir, dir);
        assert!(next_branch(&hit, &spec, &l, Vec3::splat(1e-4), NO_MEDIUM, 0, 0).is_none());
        assert_eq!(attenuation(Vec3::new(0.0, 1.0, 2.0), 0.5), Vec3::new(1.0, (-0.5f32).exp(), (-1.0f32).exp()));
    }
}
