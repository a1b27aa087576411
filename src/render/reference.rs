//! The reference renderer (`--reference`): the CPU tracer's image, computed in f64 wherever the
//! result is decided (camera rays, ray/triangle tests, hit points, normals, lighting, shadow
//! rays), at a high sample count. It is the ground truth the error metrics measure against.
//!
//! The grid only proposes candidates: the walk runs on the f32 rounding of the f64 ray and
//! stops only once the best f64 hit lies clearly inside the cell just visited (a relative
//! margin of 1e-5), so a hit near a cell face is confirmed in the next cell. Cells the f32 walk
//! could miss are those the ray enters by less than f32 resolves (4 ulps, `dda_reference`):
//! far below a pixel's footprint at any sample count this is used with.

use std::time::Instant;

use glam::DVec3;
use rayon::prelude::*;

use super::area_lights::{hash32, stream_key, uniform, AreaLights};
use super::ray_tree::{self, sub_key, NO_MEDIUM};
use super::{RenderOutput, RenderSettings, SampleStrata};
use crate::camera::CameraFrame;
use crate::geometry::Ray;
use crate::grid::{Grid, TraversalCounters};
use crate::scene::{GlossyPoint, Light, LightKind, Scene, Specular};

/// Samples per pixel `--reference` uses unless `--spp` asks for more than one.
pub const REFERENCE_SPP: u32 = 64;

/// Relative margin below a cell's exit (f32) that an f64 hit must lie to end the walk there.
const EXIT_MARGIN: f64 = 1e-5;

/// A scene ready to render in f64.
pub struct ReferenceTracer<'a> {
    scene: &'a Scene,
    grid: &'a Grid,
    triangles: Vec<[DVec3; 3]>,
    /// Offset of shadow-ray origins along the normal: 1e-9 of the scene's size (f64 leaves
    /// ample room below any feature an f32 scene can hold).
    offset: f64,
    /// Emissive triangles as an area light, and the shadow rays per shaded point.
    area_lights: Option<(AreaLights, u32)>,
    /// Most secondary rays per camera sample (`CpuTracer::with_max_depth`).
    max_depth: u32,
    /// Most diffuse bounces per camera sample (`CpuTracer::with_bounces`).
    bounces: u32,
    /// Glossy continuations at a path's first glossy hit (`CpuTracer::with_glossy_samples`).
    glossy_samples: u32,
}

/// A path of the ray tree as the reference follows it: the current ray and its hit, the
/// throughput, the medium, diffuse bounces and secondary rays so far, and the stream.
#[derive(Clone, Copy)]
struct Path64 {
    o: DVec3,
    d: DVec3,
    hit: Hit64,
    throughput: DVec3,
    medium: u32,
    bounces: u32,
    depth: u32,
    key: u32,
    /// Whether it split at a glossy hit already.
    split: bool,
}

/// f64 twin of `ray_tree::schlick_weight`.
fn schlick64(cos: f64) -> f64 {
    (1.0 - cos).powi(5)
}

/// f64 twin of the GGX distribution `ray_tree::ggx_d`.
fn ggx_d64(alpha: f64, cos_h: f64, sin2_h: f64) -> f64 {
    let a2 = alpha * alpha;
    let d = a2 * (cos_h * cos_h) + sin2_h;
    a2 / (std::f64::consts::PI * d * d)
}

/// f64 twin of `ray_tree::smith_term`.
fn smith_term64(alpha: f64, cos: f64) -> f64 {
    let a2 = alpha * alpha;
    (a2 + (1.0 - a2) * cos * cos).sqrt()
}

/// F0, base and metallic of a glossy point in f64.
fn glossy64(g: &GlossyPoint) -> (DVec3, DVec3, f64, f64) {
    let (base, m) = (g.base.as_dvec3(), g.metallic as f64);
    (DVec3::splat(0.04 * (1.0 - m)) + base * m, base, m, g.alpha as f64)
}

/// f64 twin of `ray_tree::glossy_brdf`.
fn glossy_brdf64(g: &GlossyPoint, v: DVec3, n: DVec3, l: DVec3) -> DVec3 {
    let (f0, base, m, alpha) = glossy64(g);
    let (cos_o, cos_l) = (v.dot(n).clamp(0.0, 1.0), l.dot(n).clamp(0.0, 1.0));
    let h = (v + l).normalize();
    let s = schlick64(v.dot(h).clamp(0.0, 1.0));
    let f = f0 + (DVec3::ONE - f0) * s;
    let visibility = 0.5 / (cos_l * smith_term64(alpha, cos_o) + cos_o * smith_term64(alpha, cos_l));
    let specular = ggx_d64(alpha, n.dot(h).clamp(0.0, 1.0), n.cross(h).length_squared()) * visibility;
    base * ((1.0 - m) * (1.0 - (0.04 + 0.96 * s)) * std::f64::consts::FRAC_1_PI) + f * specular
}

/// f64 twin of `ray_tree::sample_vndf` (the random numbers are the CPU's f32 ones).
fn sample_vndf64(v: DVec3, alpha: f64, u1: f64, u2: f64) -> DVec3 {
    let vh = DVec3::new(alpha * v.x, alpha * v.y, v.z).normalize();
    let lensq = vh.x * vh.x + vh.y * vh.y;
    let t1 = if lensq > 0.0 { DVec3::new(-vh.y, vh.x, 0.0) / lensq.sqrt() } else { DVec3::X };
    let t2 = vh.cross(t1);
    let r = u1.sqrt();
    let phi = 2.0 * std::f64::consts::PI * u2;
    let p1 = r * phi.cos();
    let s = 0.5 * (1.0 + vh.z);
    let p2 = (1.0 - s) * (1.0 - p1 * p1).max(0.0).sqrt() + s * (r * phi.sin());
    let nh = t1 * p1 + t2 * p2 + vh * (1.0 - p1 * p1 - p2 * p2).max(0.0).sqrt();
    DVec3::new(alpha * nh.x, alpha * nh.y, nh.z.max(0.0)).normalize()
}

/// f64 twin of the basis of `ray_tree::cosine_direction`.
fn basis64(n: DVec3) -> (DVec3, DVec3) {
    let sign = if n.z >= 0.0 { 1.0 } else { -1.0 };
    let s = -1.0 / (sign + n.z);
    let k = n.x * n.y * s;
    (DVec3::new(1.0 + sign * n.x * n.x * s, sign * k, -sign * n.x), DVec3::new(k, sign + n.y * n.y * s, -n.y))
}

/// f64 twin of `camera::concentric_disc` (the random numbers are the CPU's f32 ones).
fn concentric_disc64(u: f32, v: f32) -> (f64, f64) {
    let (a, b) = (u as f64 * 2.0 - 1.0, v as f64 * 2.0 - 1.0);
    if a == 0.0 && b == 0.0 {
        return (0.0, 0.0);
    }
    let quarter = std::f64::consts::FRAC_PI_4;
    let (r, phi) = if a.abs() > b.abs() { (a, quarter * (b / a)) } else { (b, 2.0 * quarter - quarter * (a / b)) };
    (r * phi.cos(), r * phi.sin())
}

/// f64 twin of `ray_tree::cosine_direction`.
fn cosine_direction64(n: DVec3, u: f32, v: f32) -> DVec3 {
    let (x, y) = concentric_disc64(u, v);
    let z = (1.0 - x * x - y * y).max(0.0).sqrt();
    let sign = if n.z >= 0.0 { 1.0 } else { -1.0 };
    let s = -1.0 / (sign + n.z);
    let k = n.x * n.y * s;
    let t = DVec3::new(1.0 + sign * n.x * n.x * s, sign * k, -sign * n.x);
    let bt = DVec3::new(k, sign + n.y * n.y * s, -n.y);
    (t * x + bt * y + n * z).normalize()
}

/// f64 twin of `ray_tree::lobes`: (albedo, reflection, transmission, eta, cos_i, cos_t).
fn lobes64(spec: &Specular, c: DVec3, d: DVec3, n: DVec3, entering: bool) -> (DVec3, DVec3, DVec3, f64, f64, f64) {
    let cos_i = (-d.dot(n)).clamp(0.0, 1.0);
    let inside = !entering && !spec.thin && spec.transmission > 0.0;
    let eta = if inside { spec.ior as f64 } else { 1.0 / spec.ior as f64 };
    let sin2_t = eta * eta * (1.0 - cos_i * cos_i);
    let (f, cos_t) = if sin2_t >= 1.0 {
        (1.0, 0.0)
    } else {
        let cos_t = (1.0 - sin2_t).sqrt();
        let rs = (eta * cos_i - cos_t) / (eta * cos_i + cos_t);
        let rp = (cos_i - eta * cos_t) / (cos_i + eta * cos_t);
        (0.5 * (rs * rs + rp * rp), cos_t)
    };
    let (m, tr) = (spec.metallic as f64, spec.transmission as f64);
    let metal = c + (DVec3::ONE - c) * (1.0 - cos_i).powi(5);
    let dielectric = (1.0 - m) * (1.0 - f);
    (c * (dielectric * (1.0 - tr)), metal * m + DVec3::splat((1.0 - m) * f), c * (dielectric * tr), eta, cos_i, cos_t)
}

/// An f64 hit's surface: point, geometric normal facing the ray, shading normal, front face.
struct Surface64 {
    p: DVec3,
    ng: DVec3,
    n: DVec3,
    entering: bool,
}

/// An f64 hit: distance along the unit ray, barycentrics, triangle id.
#[derive(Clone, Copy, Debug)]
struct Hit64 {
    t: f64,
    u: f64,
    v: f64,
    prim: u32,
}

/// Moller-Trumbore in f64: `(t, u, v)` for a hit in `(t_min, t_max)`.
fn intersect(o: DVec3, d: DVec3, tri: &[DVec3; 3], t_min: f64, t_max: f64) -> Option<(f64, f64, f64)> {
    let (e1, e2) = (tri[1] - tri[0], tri[2] - tri[0]);
    let p = d.cross(e2);
    let det = e1.dot(p);
    if det == 0.0 || !det.is_finite() {
        return None;
    }
    let inv = 1.0 / det;
    let s = o - tri[0];
    let u = s.dot(p) * inv;
    if !(0.0..=1.0).contains(&u) {
        return None;
    }
    let q = s.cross(e1);
    let v = d.dot(q) * inv;
    if v < 0.0 || u + v > 1.0 {
        return None;
    }
    let t = e2.dot(q) * inv;
    (t > t_min && t < t_max).then_some((t, u, v))
}

/// f64 twin of `lighting::incident_light`: (unit direction to the light, distance, irradiance).
fn incident(light: &Light, p: DVec3) -> Option<(DVec3, f64, DVec3)> {
    let radiant = light.color.as_dvec3() * light.intensity as f64;
    if light.kind == LightKind::Directional {
        return Some((-light.direction.as_dvec3().normalize(), f64::MAX, radiant));
    }
    let d = light.position.as_dvec3() - p;
    let dist2 = d.length_squared();
    if dist2 == 0.0 || !dist2.is_finite() {
        return None;
    }
    let dist = dist2.sqrt();
    let to_light = d / dist;
    let window = match light.range {
        Some(r) if r > 0.0 => (1.0 - (dist / r as f64).powi(4)).clamp(0.0, 1.0),
        _ => 1.0,
    };
    let mut e = radiant * (window / dist2);
    if let LightKind::Spot { inner_cone, outer_cone } = light.kind {
        let cos_outer = (outer_cone as f64).cos();
        let scale = 1.0 / ((inner_cone as f64).cos() - cos_outer).max(0.001);
        let a = (light.direction.as_dvec3().dot(-to_light) * scale - cos_outer * scale).clamp(0.0, 1.0);
        e *= a * a;
    }
    (e != DVec3::ZERO).then_some((to_light, dist, e))
}

impl<'a> ReferenceTracer<'a> {
    /// Prepares `scene` (with `grid` built from it) for f64 rendering.
    pub fn new(scene: &'a Scene, grid: &'a Grid) -> ReferenceTracer<'a> {
        let triangles = (0..scene.triangle_count() as u32).map(|i| scene.triangle(i).map(|p| p.as_dvec3())).collect();
        let size = (grid.bounds.max - grid.bounds.min).as_dvec3().max_element().max(f64::MIN_POSITIVE);
        ReferenceTracer {
            scene,
            grid,
            triangles,
            offset: 1e-9 * size,
            area_lights: None,
            max_depth: ray_tree::DEFAULT_MAX_DEPTH,
            bounces: ray_tree::DEFAULT_BOUNCES,
            glossy_samples: ray_tree::DEFAULT_GLOSSY_SAMPLES,
        }
    }

    /// Glossy rays as the CPU tracer follows them (`CpuTracer::with_glossy_samples`: the same
    /// choices, splits and random numbers; directions and weights in f64).
    pub fn with_glossy_samples(mut self, samples: u32) -> Self {
        self.glossy_samples = samples;
        self
    }

    /// At most `bounces` diffuse bounces per camera sample, as the CPU tracer makes them (the
    /// same choices, directions' random numbers and roulette from the same hashes; the rest in
    /// f64).
    pub fn with_bounces(mut self, bounces: u32) -> Self {
        self.bounces = bounces;
        self
    }

    /// Follows at most `depth` secondary rays per camera sample, as the CPU tracer does (the
    /// same branch choices from the same hashes; directions, Fresnel and weights in f64).
    pub fn with_max_depth(mut self, depth: u32) -> Self {
        self.max_depth = depth;
        self
    }

    /// Whether renders follow the ray tree (some material is smooth or glossy, the depth
    /// allows it), as `CpuTracer::follows_ray_tree`.
    pub fn follows_ray_tree(&self) -> bool {
        let glossy = self.scene.has_glossy() && self.glossy_samples > 0;
        (self.max_depth > 0 && (self.scene.has_ray_tree() || glossy)) || self.bounces > 0
    }

    /// The glossy material at `hit`, where it is glossy there.
    fn glossy_at(&self, hit: &Hit64) -> Option<GlossyPoint> {
        if !self.scene.has_glossy() {
            return None;
        }
        let w = (1.0 - hit.u - hit.v) as f32;
        let (u, v) = (hit.u as f32, hit.v as f32);
        let base = self.scene.material_at(hit.prim, w, u, v).base_color;
        self.scene.glossy_at(hit.prim, w, u, v, base)
    }

    /// The radiance of camera sample `key`'s ray `o + t d`: its first hit's direct light, then
    /// the ray tree's secondary rays as `CpuTracer::follow_tree` follows them. Returns the first
    /// hit, its direct light and visibility, and the path's radiance.
    fn trace_path(
        &self,
        o: DVec3,
        d: DVec3,
        key: u32,
        c: &mut [TraversalCounters; 6],
    ) -> (Option<Hit64>, DVec3, f64, DVec3) {
        let Some(hit) = self.closest_hit(o, d, 0.0, f64::MAX, &mut c[0]) else {
            return (None, DVec3::ZERO, 0.0, DVec3::ZERO);
        };
        let (color, visibility) = self.shade(d, &hit, o, key, &mut c[1], true);
        if !self.follows_ray_tree() {
            return (Some(hit), color, visibility, color);
        }
        let path =
            Path64 { o, d, hit, throughput: DVec3::ONE, medium: NO_MEDIUM, bounces: 0, depth: 0, key, split: false };
        (Some(hit), color, visibility, color + self.follow(path, (0, 1), c))
    }

    /// The light `path` gathers past its current hit (whose own light is counted already):
    /// its next rays until it ends. `stratum`: the glossy direction's stratum at this hit, as
    /// `CpuTracer::continue_path` gives a continuation; at the path's first glossy hit with
    /// more than one glossy sample, the sum of its continuations.
    fn follow(&self, mut path: Path64, mut stratum: (u32, u32), c: &mut [TraversalCounters; 6]) -> DVec3 {
        let mut radiance = DVec3::ZERO;
        while path.depth < self.max_depth + self.bounces {
            let Path64 { o, d, hit, depth, bounces, key, .. } = path;
            let material = self.scene.triangle_materials[hit.prim as usize];
            let smooth = self.scene.specular_of(material);
            let specular = depth - bounces < self.max_depth;
            let bounce = bounces < self.bounces;
            let glossy = self.glossy_at(&hit);
            if glossy.is_some() && !path.split && self.glossy_samples > 1 && specular {
                // The continuations (CpuTracer::continue_path), each from this hit.
                let n = self.glossy_samples;
                for j in 0..n {
                    let sub =
                        Path64 { throughput: path.throughput / n as f64, key: sub_key(key, j), split: true, ..path };
                    radiance += self.follow(sub, (j, n), c);
                }
                return radiance;
            }
            if (smooth.is_none() || !specular) && !bounce && glossy.is_none() {
                break;
            }
            let at = self.surface(d, &hit, o);
            let off = self.offset + 1e-12 * at.p.abs().max_element();
            let lum = |c: DVec3| 0.2126 * c.x + 0.7152 * c.y + 0.0722 * c.z;
            let choice = uniform(hash32(key ^ 0x7472_6565), depth, 0) as f64;
            let next = if let Some(g) = glossy {
                match self.glossy_next(&path, &g, &at, specular && self.glossy_samples > 0, bounce, stratum) {
                    Some(next) => next,
                    None => break,
                }
            } else {
                let spec = smooth.copied().unwrap_or(ray_tree::ROUGH);
                let w = 1.0 - hit.u - hit.v;
                let base = self.scene.material_at(hit.prim, w as f32, hit.u as f32, hit.v as f32).base_color.as_dvec3();
                // A rough material has its Lambertian lobe alone; past the specular depth limit a
                // smooth one keeps only its Lambertian part (CpuTracer::branch_at).
                let (albedo, kr, kt, eta, cos_i, cos_t) = match smooth {
                    None => (base, DVec3::ZERO, DVec3::ZERO, 1.0, 0.0, 0.0),
                    Some(_) if !specular => {
                        (lobes64(&spec, base, d, at.n, at.entering).0, DVec3::ZERO, DVec3::ZERO, 1.0, 0.0, 0.0)
                    }
                    Some(_) => lobes64(&spec, base, d, at.n, at.entering),
                };
                let kd = if bounce { albedo } else { DVec3::ZERO };
                let (pr, pt, pd) = (lum(kr), lum(kt), lum(kd));
                let sum = pr + pt + pd;
                if sum.is_nan() || sum <= 0.0 {
                    break;
                }
                if pd > 0.0 && choice * sum >= pr + pt {
                    // A diffuse bounce (ray_tree::bounce_branch in f64).
                    let stream = hash32(key ^ 0x626e_6365);
                    let next_d = cosine_direction64(at.n, uniform(stream, depth, 0), uniform(stream, depth, 1));
                    if next_d.dot(at.ng) <= 0.0 {
                        break;
                    }
                    match self.roulette(path.throughput * (kd * (sum / pd)), bounces, stream, depth) {
                        Some(t) => (at.p + at.ng * off, next_d, t, bounces + 1, path.medium, 4),
                        None => break,
                    }
                } else {
                    let reflect =
                        if pd > 0.0 { choice * sum < pr } else { pt <= 0.0 || (pr > 0.0 && choice * sum < pr) };
                    if reflect {
                        let r = (d + at.n * (2.0 * cos_i)).normalize();
                        let r = if r.dot(at.ng) > 0.0 { r } else { (d + at.ng * (2.0 * -d.dot(at.ng))).normalize() };
                        let weight = if pt <= 0.0 && pd <= 0.0 { kr } else { kr * (sum / pr) };
                        (at.p + at.ng * off, r, path.throughput * weight, bounces, path.medium, 2)
                    } else {
                        let mut medium = path.medium;
                        let t = if spec.thin {
                            d
                        } else {
                            medium = if at.entering { material } else { NO_MEDIUM };
                            let t = (d * eta + at.n * (eta * cos_i - cos_t)).normalize();
                            if t.dot(at.ng) < 0.0 {
                                t
                            } else {
                                let cos_g = (-d.dot(at.ng)).clamp(0.0, 1.0);
                                let sin2 = eta * eta * (1.0 - cos_g * cos_g);
                                if sin2 >= 1.0 {
                                    d
                                } else {
                                    (d * eta + at.ng * (eta * cos_g - (1.0 - sin2).sqrt())).normalize()
                                }
                            }
                        };
                        let weight = if pr <= 0.0 && pd <= 0.0 { kt } else { kt * (sum / pt) };
                        (at.p - at.ng * off, t, path.throughput * weight, bounces, medium, 3)
                    }
                }
            };
            let (next_o, next_d, throughput, next_bounces, medium, kind) = next;
            // Diffuse bounces below the roulette and every other ray stop when too weak.
            if (kind != 4 || next_bounces <= ray_tree::ROULETTE_BOUNCES)
                && throughput.max_element() < ray_tree::MIN_THROUGHPUT as f64
            {
                break;
            }
            let Some(next_hit) = self.closest_hit(next_o, next_d, 0.0, f64::MAX, &mut c[kind]) else { break };
            path = Path64 {
                o: next_o,
                d: next_d,
                hit: next_hit,
                throughput,
                medium,
                bounces: next_bounces,
                depth: depth + 1,
                ..path
            };
            stratum = (0, 1);
            if let Some(volume) = self.scene.specular_of(medium) {
                let a = volume.attenuation.as_dvec3() * next_hit.t;
                path.throughput *= DVec3::new((-a.x).exp(), (-a.y).exp(), (-a.z).exp());
            }
            // A diffuse bounce's or glossy ray's hit: the area lights' samples counted the
            // emission it would find.
            let emit = !(matches!(kind, 4 | 5) && self.area_lights.is_some());
            radiance += path.throughput * self.shade(next_d, &next_hit, next_o, path.key, &mut c[1], emit).0;
        }
        radiance
    }

    /// Russian roulette past two diffuse bounces (ray_tree::bounce_branch): the throughput
    /// divided by its survival odds, or `None` where the path ends.
    fn roulette(&self, throughput: DVec3, bounces: u32, stream: u32, depth: u32) -> Option<DVec3> {
        if bounces + 1 > ray_tree::ROULETTE_BOUNCES {
            let survive = throughput.max_element().min(1.0);
            if uniform(stream, depth, 2) as f64 >= survive {
                return None;
            }
            return Some(throughput / survive);
        }
        Some(throughput)
    }

    /// `ray_tree::glossy_branch` in f64: the next ray of `path` at glossy point `g` (surface
    /// `at`) as (origin, direction, throughput, bounces, medium, counter index 4 or 5).
    fn glossy_next(
        &self,
        path: &Path64,
        g: &GlossyPoint,
        at: &Surface64,
        glossy: bool,
        bounce: bool,
        stratum: (u32, u32),
    ) -> Option<(DVec3, DVec3, DVec3, u32, u32, usize)> {
        let (f0, base, m, alpha) = glossy64(g);
        let lum = |c: DVec3| 0.2126 * c.x + 0.7152 * c.y + 0.0722 * c.z;
        let v = -path.d;
        let cos_o = v.dot(at.n).clamp(0.0, 1.0);
        let s = schlick64(cos_o);
        let pg = if glossy { lum(f0 + (DVec3::ONE - f0) * s) } else { 0.0 };
        let pd = if bounce { lum(base * ((1.0 - m) * (1.0 - (0.04 + 0.96 * s)))) } else { 0.0 };
        let sum = pg + pd;
        if sum.is_nan() || sum <= 0.0 {
            return None;
        }
        let (key, depth) = (path.key, path.depth);
        let choose_glossy = if pd <= 0.0 {
            true
        } else if pg <= 0.0 {
            false
        } else {
            (uniform(hash32(key ^ 0x7472_6565), depth, 0) as f64) * sum < pg
        };
        let off = self.offset + 1e-12 * at.p.abs().max_element();
        if !choose_glossy {
            let stream = hash32(key ^ 0x626e_6365);
            let d = cosine_direction64(at.n, uniform(stream, depth, 0), uniform(stream, depth, 1));
            if d.dot(at.ng) <= 0.0 {
                return None;
            }
            let h = (v + d).normalize();
            let fd = 0.04 + 0.96 * schlick64(v.dot(h).clamp(0.0, 1.0));
            let weight = base * ((1.0 - m) * (1.0 - fd) * (sum / pd));
            let throughput = self.roulette(path.throughput * weight, path.bounces, stream, depth)?;
            return Some((at.p + at.ng * off, d, throughput, path.bounces + 1, path.medium, 4));
        }
        let (t, b) = basis64(at.n);
        let local = DVec3::new(v.dot(t), v.dot(b), cos_o);
        if local.z <= 0.0 {
            return None;
        }
        let stream = hash32(key ^ 0x676c_7379);
        let u1 = (stratum.0 as f64 + uniform(stream, depth, 0) as f64) / stratum.1 as f64;
        let h = sample_vndf64(local, alpha, u1, uniform(stream, depth, 1) as f64);
        let vh = local.dot(h);
        let l = h * (2.0 * vh) - local;
        let d = (t * l.x + b * l.y + at.n * l.z).normalize();
        if l.z <= 0.0 || d.dot(at.ng) <= 0.0 {
            return None;
        }
        let (term_o, term_l) = (smith_term64(alpha, cos_o), smith_term64(alpha, l.z));
        let g2_over_g1 = l.z * (cos_o + term_o) / (l.z * term_o + cos_o * term_l);
        let f = f0 + (DVec3::ONE - f0) * schlick64(vh.clamp(0.0, 1.0));
        let throughput = path.throughput * (f * (g2_over_g1 * (sum / pg)));
        Some((at.p + at.ng * off, d, throughput, path.bounces, path.medium, 5))
    }

    /// Samples the scene's emissive triangles as an area light, `samples` shadow rays per
    /// shaded point (choices as the other paths make them, points and weights in f64).
    pub fn with_area_lights(mut self, samples: u32) -> Self {
        self.area_lights = (samples > 0).then(|| AreaLights::from_scene(self.scene)).flatten().map(|a| (a, samples));
        self
    }

    /// The closest f64 hit along `o + t d` (`d` unit) in `(t_min, t_max)`.
    fn closest_hit(&self, o: DVec3, d: DVec3, t_min: f64, t_max: f64, c: &mut TraversalCounters) -> Option<Hit64> {
        let ray = Ray::new(o.as_vec3(), d.as_vec3());
        let mut best: Option<Hit64> = None;
        let mut tests = 0;
        self.grid.walk::<()>(&ray, 0.0, f32::MAX, c, |cell, cell_exit| {
            for &id in self.grid.cell(cell) {
                tests += 1;
                if let Some((t, u, v)) = intersect(o, d, &self.triangles[id as usize], t_min, t_max) {
                    // The closest hit; at equal distance the lower id, as on the other paths.
                    if best.is_none_or(|b| t < b.t || (t == b.t && id < b.prim)) {
                        best = Some(Hit64 { t, u, v, prim: id });
                    }
                }
            }
            match best {
                Some(b) if b.t < cell_exit as f64 * (1.0 - EXIT_MARGIN) => std::ops::ControlFlow::Break(()),
                _ => std::ops::ControlFlow::Continue(()),
            }
        });
        c.tests += tests;
        best
    }

    /// True when any triangle lies on `o + t d` for t in `(0, t_max)`.
    fn occluded(&self, o: DVec3, d: DVec3, t_max: f64, c: &mut TraversalCounters) -> bool {
        let ray = Ray::new(o.as_vec3(), d.as_vec3());
        let mut tests = 0;
        let blocked = self.grid.walk(&ray, 0.0, f32::MAX, c, |cell, _| {
            for &id in self.grid.cell(cell) {
                tests += 1;
                if intersect(o, d, &self.triangles[id as usize], 0.0, t_max).is_some() {
                    return std::ops::ControlFlow::Break(());
                }
            }
            std::ops::ControlFlow::Continue(())
        });
        c.tests += tests;
        blocked.is_some()
    }

    /// The hit point, the geometric normal facing the ray's origin, the shading normal on its
    /// side, and whether the ray meets the triangle's front face (by winding).
    fn surface(&self, d: DVec3, hit: &Hit64, o: DVec3) -> Surface64 {
        let tri = &self.triangles[hit.prim as usize];
        let w = 1.0 - hit.u - hit.v;
        let p = o + d * hit.t;
        let ng_raw = (tri[1] - tri[0]).cross(tri[2] - tri[0]).normalize();
        let facing = ng_raw.dot(d);
        let entering = facing <= 0.0 || facing.is_nan();
        let ng = if entering { ng_raw } else { -ng_raw };
        let n = if self.scene.normals.is_empty() {
            ng
        } else {
            let [a, b, c] = self.scene.triangles[hit.prim as usize];
            let ns = &self.scene.normals;
            let n =
                (ns[a as usize].as_dvec3() * w + ns[b as usize].as_dvec3() * hit.u + ns[c as usize].as_dvec3() * hit.v)
                    .normalize_or_zero();
            if n == DVec3::ZERO {
                ng
            } else if n.dot(ng) < 0.0 {
                -n
            } else {
                n
            }
        };
        Surface64 { p, ng, n, entering }
    }

    /// Emission plus each light's Lambertian reflection when its f64 shadow ray is clear;
    /// returns (color, visibility) like the CPU tracer's shading.
    fn shade(
        &self,
        d: DVec3,
        hit: &Hit64,
        o: DVec3,
        key: u32,
        shadow: &mut TraversalCounters,
        emit: bool,
    ) -> (DVec3, f64) {
        let Surface64 { p, ng, n, entering } = self.surface(d, hit, o);
        let w = 1.0 - hit.u - hit.v;
        // Textures are 8-bit data: looked up at the f64 barycentrics rounded to f32, the f32
        // filter's error (about 1e-7) lies far below a texel step.
        let material = &self.scene.material_at(hit.prim, w as f32, hit.u as f32, hit.v as f32);
        let mut albedo = material.base_color.as_dvec3();
        let glossy = self.glossy_at(hit);
        // What a light of irradiance e from unit l brings: e times the BRDF.
        let reflect = |albedo: DVec3, l: DVec3| match &glossy {
            Some(g) => glossy_brdf64(g, -d, n, l),
            None => albedo * std::f64::consts::FRAC_1_PI,
        };
        if self.follows_ray_tree() {
            if let Some(spec) = self.scene.specular_of(self.scene.triangle_materials[hit.prim as usize]) {
                albedo = lobes64(spec, albedo, d, n, entering).0;
            }
        }
        let mut color = if emit { material.emissive.as_dvec3() } else { DVec3::ZERO };
        let (mut reaching, mut possible) = (0.0, 0.0);
        let origin = p + ng * (self.offset + 1e-12 * p.abs().max_element());
        for light in &self.scene.lights {
            let Some((to_light, dist, irradiance)) = incident(light, p) else { continue };
            let cos = n.dot(to_light);
            if cos <= 0.0 || ng.dot(to_light) <= 0.0 {
                continue;
            }
            let e = irradiance * cos;
            let weight = 0.2126 * e.x + 0.7152 * e.y + 0.0722 * e.z;
            possible += weight;
            // The shadow ray runs from the offset origin to the light itself (not parallel to the
            // shading direction, which would reach a light's surface early at grazing angles).
            let (shadow_dir, t_max) = if dist == f64::MAX {
                (to_light, f64::MAX)
            } else {
                let to = light.position.as_dvec3() - origin;
                (to.normalize(), to.length() * (1.0 - 1e-9))
            };
            if !self.occluded(origin, shadow_dir, t_max, shadow) {
                color += reflect(albedo, to_light) * e;
                reaching += weight;
            }
        }
        if let Some((area, samples)) = &self.area_lights {
            let total = *area.cumulative_power.last().unwrap_or(&1.0) as f64;
            for k in 0..*samples {
                let u = [uniform(key, k, 0), uniform(key, k, 1), uniform(key, k, 2)];
                // The triangle as the other paths choose it; its probability as the f32 running
                // power gives it (what the choice really uses), the point in f64.
                let i =
                    area.cumulative_power.partition_point(|&c| c <= u[0] * total as f32).min(area.triangles.len() - 1);
                let previous = if i == 0 { 0.0 } else { area.cumulative_power[i - 1] as f64 };
                let probability = (area.cumulative_power[i] as f64 - previous) / total;
                let id = area.triangles[i];
                if id == hit.prim {
                    continue;
                }
                let t = &self.triangles[id as usize];
                let cross = (t[1] - t[0]).cross(t[2] - t[0]);
                let su = (u[1] as f64).sqrt();
                let (b0, b1) = (1.0 - su, u[2] as f64 * su);
                let q = t[0] * b0 + t[1] * b1 + t[2] * (1.0 - b0 - b1);
                let to = q - p;
                let dist2 = to.length_squared();
                if dist2 <= 0.0 {
                    continue;
                }
                let to_light = to / dist2.sqrt();
                let (cos, cos_light) = (n.dot(to_light), cross.normalize().dot(to_light).abs());
                if cos <= 0.0 || ng.dot(to_light) <= 0.0 || cos_light <= 0.0 {
                    continue;
                }
                let pdf_area = probability / (0.5 * cross.length());
                let emitted =
                    self.scene.material_at(id, b0 as f32, b1 as f32, (1.0 - b0 - b1) as f32).emissive.as_dvec3();
                let e = emitted * (cos * cos_light / (dist2 * pdf_area * *samples as f64));
                let weight = 0.2126 * e.x + 0.7152 * e.y + 0.0722 * e.z;
                possible += weight;
                let to_q = q - origin;
                if !self.occluded(origin, to_q.normalize(), to_q.length() * (1.0 - 1e-9), shadow) {
                    color += reflect(albedo, to_light) * e;
                    reaching += weight;
                }
            }
        }
        (color, if possible > 0.0 { reaching / possible } else { 0.0 })
    }

    /// The f64 camera ray through image point `(px, py)` from lens position `lens`:
    /// `CameraFrame::lens_ray` in f64.
    fn camera_ray(frame: &CameraFrame, px: f64, py: f64, lens: (f32, f32)) -> (DVec3, DVec3) {
        let sx = (2.0 * px / frame.width as f64 - 1.0) * frame.scale_x as f64;
        let sy = (1.0 - 2.0 * py / frame.height as f64) * frame.scale_y as f64;
        let (forward, right, up) = (frame.forward.as_dvec3(), frame.right.as_dvec3(), frame.up.as_dvec3());
        let pinhole = (forward + right * sx + up * sy).normalize();
        let eye = frame.eye.as_dvec3();
        let Some(l) = frame.lens else { return (eye, pinhole) };
        let focus = eye + pinhole * (l.focus_distance as f64 / pinhole.dot(forward));
        let (dx, dy) = concentric_disc64(lens.0, lens.1);
        let radius = 0.5 * l.aperture as f64;
        let origin = eye + right * (dx * radius) + up * (dy * radius);
        (origin, (focus - origin).normalize())
    }

    /// Renders `frame` with `settings.spp` stratified samples per pixel (the pattern the other
    /// paths use) and the AOVs of the pixel-centre ray. `on_row(pixels)` reports progress.
    pub fn render(
        &self,
        frame: &CameraFrame,
        settings: &RenderSettings,
        on_row: &(dyn Fn(u64) + Sync),
    ) -> RenderOutput {
        let start = Instant::now();
        let (area, spp) = (settings.area(), settings.spp.max(1));
        let w = area.width;
        let strata = SampleStrata::new(spp);
        let rows: Vec<_> = (area.y0..area.y0 + area.height)
            .into_par_iter()
            .map(|y| {
                let mut counters = [TraversalCounters::default(); 6];
                let mut pixels = Vec::with_capacity(w as usize);
                for x in area.x0..area.x0 + w {
                    let mut trace = |px: f64, py: f64, s: u32, lens: (f32, f32)| {
                        let (o, d) = Self::camera_ray(frame, px, py, lens);
                        let key = stream_key(x, y, s, settings.seed);
                        let (hit, _, visibility, radiance) = self.trace_path(o, d, key, &mut counters);
                        (hit, (radiance, visibility))
                    };
                    // The centre ray gives the AOVs, and the color too when spp is 1.
                    let want_centre = spp == 1 || settings.aovs.any();
                    let (centre, (centre_color, visibility)) = if want_centre {
                        trace(x as f64 + 0.5, y as f64 + 0.5, u32::MAX, (0.5, 0.5))
                    } else {
                        (None, (DVec3::ZERO, 0.0))
                    };
                    let color = if spp == 1 {
                        centre_color
                    } else {
                        let mut sum = DVec3::ZERO;
                        for s in 0..spp {
                            let (dx, dy) = strata.offset(x, y, s, settings.seed);
                            let lens = strata.lens_offset(x, y, s, settings.seed);
                            sum += trace(x as f64 + dx as f64, y as f64 + dy as f64, s, lens).1 .0;
                        }
                        sum / spp as f64
                    };
                    pixels.push((color.as_vec3(), centre.map_or(f32::INFINITY, |h| h.t as f32), centre, visibility));
                }
                on_row(w as u64);
                (pixels, counters)
            })
            .collect();
        let mut out = RenderOutput::blank(settings);
        for (y, (pixels, [primary, shadow, reflection, refraction, indirect, glossy])) in rows.into_iter().enumerate() {
            out.primary.add(&primary);
            out.shadow.add(&shadow);
            out.reflection.add(&reflection);
            out.refraction.add(&refraction);
            out.indirect.add(&indirect);
            out.glossy.add(&glossy);
            for (x, (color, depth, hit, visibility)) in pixels.into_iter().enumerate() {
                let i = y * w as usize + x;
                out.color[i] = color;
                if let Some(d) = &mut out.depth {
                    d[i] = depth;
                }
                if let Some(d) = &mut out.prim {
                    d[i] = hit.map_or(-1.0, |h| h.prim as f32);
                }
                if let Some(d) = &mut out.visibility {
                    d[i] = visibility as f32;
                }
            }
        }
        out.render_ms = start.elapsed().as_secs_f64() * 1e3;
        out
    }
}
