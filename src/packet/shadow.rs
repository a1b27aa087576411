//! Shading's set-up made eight hits at a time: each hit's surface (point, normals, the origin of
//! its shadow rays) and its shadow ray towards a point light, straight into a block's lanes.
//! One hit at a time this set-up is a chain of about a dozen divisions and square roots, and
//! it cost as much as the shadow rays' search itself (Sponza, 1024x768: 26 of the shade
//! phase's 46 ms outside the search). Here the same IEEE operations, in the same order, run in
//! eight lanes, so every surface and every ray is bit for bit the scalar one
//! ([`SurfaceInput::surface`], [`PointLight::query`]; `tests` below check it).

use glam::Vec3;

use super::rays::frame_parts;
use super::simd::{Portable, Simd};
use super::{RayPacket, LANES, MAX_RAYS};
use crate::geometry::{offset_ray_origin, Ray};

/// Axis frames of the watertight test (the dominant axis and its sign).
pub const FRAMES: usize = 6;

/// Which of the [`FRAMES`] an axis order `axes` is: the dominant axis `axes[2]`, and whether
/// the other two are in cyclic order (which the sign of the direction decides).
pub fn frame_of(axes: [usize; 3]) -> usize {
    let [x, _, z] = axes;
    z * 2 + usize::from(x != (z + 1) % 3)
}

/// The axis order of frame `f` (the inverse of [`frame_of`]).
fn axes_of(f: usize) -> [usize; 3] {
    let z = f / 2;
    let (next, after) = ((z + 1) % 3, (z + 2) % 3);
    if f % 2 == 0 {
        [next, after, z]
    } else {
        [after, next, z]
    }
}

/// A hit's surface as shading needs it: the point, the geometric normal facing the ray's
/// origin, the shading normal, and the origin of its shadow rays.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SurfacePoint {
    /// The hit point.
    pub p: Vec3,
    /// The geometric normal, facing the ray's origin.
    pub ng: Vec3,
    /// The shading normal (the interpolated vertex normal on `ng`'s side, or `ng`).
    pub n: Vec3,
    /// `p` moved off the surface on `ng`'s side, robustly at any scale.
    pub origin: Vec3,
}

/// What a hit's surface is computed from.
#[derive(Clone, Copy, Debug)]
pub struct SurfaceInput {
    /// The triangle's corners.
    pub corners: [Vec3; 3],
    /// Its vertex normals, where the scene has them.
    pub normals: Option<[Vec3; 3]>,
    /// The hit's barycentric coordinates of corners 1 and 2.
    pub u: f32,
    /// See `u`.
    pub v: f32,
    /// The ray's direction.
    pub dir: Vec3,
}

impl SurfaceInput {
    /// The surface, one hit at a time: the definition [`surfaces`] follows bit for bit.
    pub fn surface(&self) -> SurfacePoint {
        let [a, b, c] = self.corners;
        let w = 1.0 - self.u - self.v;
        let p = a * w + b * self.u + c * self.v;
        let mut ng = (b - a).cross(c - a).normalize();
        if ng.dot(self.dir) > 0.0 {
            ng = -ng;
        }
        let n = match self.normals {
            None => ng,
            Some([na, nb, nc]) => {
                let n = (na * w + nb * self.u + nc * self.v).normalize_or_zero();
                if n == Vec3::ZERO {
                    ng
                } else if n.dot(ng) < 0.0 {
                    -n
                } else {
                    n
                }
            }
        };
        SurfacePoint { p, ng, n, origin: offset_ray_origin(p, ng) }
    }
}

/// Eight [`SurfaceInput`]s by component, filled in place (no input is copied whole).
#[derive(Clone, Copy, Default)]
pub struct SurfaceLanes {
    corners: [[[f32; LANES]; 3]; 3],
    normals: [[[f32; LANES]; 3]; 3],
    u: [f32; LANES],
    v: [f32; LANES],
    dir: [[f32; LANES]; 3],
}

impl SurfaceLanes {
    /// Lane `l`'s input: corners, vertex normals (zero where the scene has none), barycentric
    /// coordinates and ray direction.
    #[inline(always)]
    pub fn set(&mut self, l: usize, corners: &[Vec3; 3], normals: [Vec3; 3], u: f32, v: f32, dir: Vec3) {
        for k in 0..3 {
            for a in 0..3 {
                self.corners[k][a][l] = corners[k][a];
                self.normals[k][a][l] = normals[k][a];
            }
            self.dir[k][l] = dir[k];
        }
        (self.u[l], self.v[l]) = (u, v);
    }

    /// Lane `l` as a [`SurfaceInput`].
    pub fn input(&self, l: usize, with_normals: bool) -> SurfaceInput {
        let corner = |c: &[[f32; LANES]; 3]| Vec3::new(c[0][l], c[1][l], c[2][l]);
        SurfaceInput {
            corners: self.corners.map(|c| corner(&c)),
            normals: with_normals.then(|| self.normals.map(|c| corner(&c))),
            u: self.u[l],
            v: self.v[l],
            dir: corner(&self.dir),
        }
    }
}

/// [`SurfaceInput::surface`] of each of eight inputs (all with vertex normals or all without).
pub fn surfaces(inputs: &[SurfaceInput; LANES]) -> [SurfacePoint; LANES] {
    let mut lanes = SurfaceLanes::default();
    for (l, i) in inputs.iter().enumerate() {
        lanes.set(l, &i.corners, i.normals.unwrap_or([Vec3::ZERO; 3]), i.u, i.v, i.dir);
    }
    surfaces_of_lanes(&lanes, inputs[0].normals.is_some())
}

/// [`surfaces`] of inputs given by component; `with_normals`: whether they have vertex normals.
pub fn surfaces_of_lanes(lanes: &SurfaceLanes, with_normals: bool) -> [SurfacePoint; LANES] {
    let group = surface_group(lanes, with_normals);
    std::array::from_fn(|l| group.point(l))
}

/// The surfaces of eight inputs by component, lane for lane ([`surfaces_of_lanes`] without
/// the transposing): what [`ShadowBlock::fill_group`] makes shadow rays from.
pub fn surface_group(lanes: &SurfaceLanes, with_normals: bool) -> SurfaceGroup {
    #[cfg(target_arch = "x86_64")]
    if super::simd_level() == super::SimdLevel::Avx2 {
        // SAFETY: AVX2 was detected on this CPU just above.
        return unsafe { surfaces_avx2(lanes, with_normals) };
    }
    surfaces_in::<Portable>(lanes, with_normals)
}

/// # Safety
/// The CPU must support AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn surfaces_avx2(lanes: &SurfaceLanes, with_normals: bool) -> SurfaceGroup {
    surfaces_in::<super::simd::Avx2>(lanes, with_normals)
}

/// Eight surfaces by component: lane `l` is [`SurfaceGroup::point`]`(l)`.
#[derive(Clone, Copy, Debug, Default)]
pub struct SurfaceGroup {
    p: Lanes3,
    ng: Lanes3,
    n: Lanes3,
    origin: Lanes3,
}

impl SurfaceGroup {
    /// Lane `l`'s surface.
    #[inline]
    pub fn point(&self, l: usize) -> SurfacePoint {
        SurfacePoint { p: lane(&self.p, l), ng: lane(&self.ng, l), n: lane(&self.n, l), origin: lane(&self.origin, l) }
    }

    /// Lane `l`'s shading normal.
    #[inline]
    pub fn normal(&self, l: usize) -> Vec3 {
        lane(&self.n, l)
    }

    /// The surfaces `at` by component (lanes without one repeat the first that has one).
    fn of_points(at: &[Option<SurfacePoint>; LANES]) -> SurfaceGroup {
        let mut g = SurfaceGroup::default();
        let Some(first) = at.iter().flatten().next().copied() else { return g };
        for (l, a) in at.iter().enumerate() {
            let s = a.unwrap_or(first);
            for (c, v) in [(&mut g.p, s.p), (&mut g.ng, s.ng), (&mut g.n, s.n), (&mut g.origin, s.origin)] {
                (c[0][l], c[1][l], c[2][l]) = (v.x, v.y, v.z);
            }
        }
        g
    }
}

/// Three components by lane.
type Lanes3 = [[f32; LANES]; 3];

#[inline(always)]
fn load3<S: Simd>(c: &Lanes3) -> [S::F; 3] {
    [S::load(&c[0]), S::load(&c[1]), S::load(&c[2])]
}

#[inline(always)]
fn dot<S: Simd>(a: [S::F; 3], b: [S::F; 3]) -> S::F {
    S::add(S::add(S::mul(a[0], b[0]), S::mul(a[1], b[1])), S::mul(a[2], b[2]))
}

#[inline(always)]
fn scale<S: Simd>(a: [S::F; 3], s: S::F) -> [S::F; 3] {
    [S::mul(a[0], s), S::mul(a[1], s), S::mul(a[2], s)]
}

#[inline(always)]
fn select3<S: Simd>(m: S::M, a: [S::F; 3], b: [S::F; 3]) -> [S::F; 3] {
    [S::select(m, a[0], b[0]), S::select(m, a[1], b[1]), S::select(m, a[2], b[2])]
}

#[inline(always)]
fn neg3<S: Simd>(a: [S::F; 3]) -> [S::F; 3] {
    [S::neg(a[0]), S::neg(a[1]), S::neg(a[2])]
}

#[inline(always)]
fn sub3<S: Simd>(a: [S::F; 3], b: [S::F; 3]) -> [S::F; 3] {
    [S::sub(a[0], b[0]), S::sub(a[1], b[1]), S::sub(a[2], b[2])]
}

/// `x w + y u + z v` per component, glam's order.
#[inline(always)]
fn blend<S: Simd>(x: [S::F; 3], y: [S::F; 3], z: [S::F; 3], w: S::F, u: S::F, v: S::F) -> [S::F; 3] {
    let one = |a: usize| S::add(S::add(S::mul(x[a], w), S::mul(y[a], u)), S::mul(z[a], v));
    [one(0), one(1), one(2)]
}

#[inline(always)]
fn store3<S: Simd>(v: [S::F; 3]) -> Lanes3 {
    let mut out = [[0.0; LANES]; 3];
    for (o, c) in out.iter_mut().zip(v) {
        S::store(c, o);
    }
    out
}

#[inline(always)]
fn lane(c: &Lanes3, l: usize) -> Vec3 {
    Vec3::new(c[0][l], c[1][l], c[2][l])
}

/// [`offset_ray_origin`] of each lane of `p` along `n`, its operations lane by lane.
#[inline(always)]
fn offset_origins<S: Simd>(p: [S::F; 3], n: [S::F; 3]) -> [S::F; 3] {
    const ORIGIN: f32 = 1.0 / 32.0;
    const FLOAT_SCALE: f32 = 1.0 / 65536.0;
    const INT_SCALE: f32 = 256.0;
    // A function, not a closure: a closure's intrinsics were not inlined into the AVX2 caller.
    #[inline(always)]
    fn step<S: Simd>(p: S::F, n: S::F) -> S::F {
        let near_zero = S::lt(S::abs(p), S::splat(ORIGIN));
        S::select(near_zero, S::add(p, S::mul(S::splat(FLOAT_SCALE), n)), S::ulp_step(p, n, INT_SCALE))
    }
    [step::<S>(p[0], n[0]), step::<S>(p[1], n[1]), step::<S>(p[2], n[2])]
}

#[inline(always)]
fn surfaces_in<S: Simd>(lanes: &SurfaceLanes, with_normals: bool) -> SurfaceGroup {
    let (a, b, c) = (load3::<S>(&lanes.corners[0]), load3::<S>(&lanes.corners[1]), load3::<S>(&lanes.corners[2]));
    let (u, v) = (S::load(&lanes.u), S::load(&lanes.v));
    let dir = load3::<S>(&lanes.dir);
    let (zero, one) = (S::splat(0.0), S::splat(1.0));
    let w = S::sub(S::sub(one, u), v);
    let p = blend::<S>(a, b, c, w, u, v);
    // (b - a) x (c - a), normalised: v * (1 / sqrt(v . v)).
    let (e1, e2) = (sub3::<S>(b, a), sub3::<S>(c, a));
    let cross = [
        S::sub(S::mul(e1[1], e2[2]), S::mul(e2[1], e1[2])),
        S::sub(S::mul(e1[2], e2[0]), S::mul(e2[2], e1[0])),
        S::sub(S::mul(e1[0], e2[1]), S::mul(e2[0], e1[1])),
    ];
    let ng = scale::<S>(cross, S::div(one, S::sqrt(dot::<S>(cross, cross))));
    let ng = select3::<S>(S::lt(zero, dot::<S>(ng, dir)), neg3::<S>(ng), ng);
    let n = if with_normals {
        let normal = |k: usize| load3::<S>(&lanes.normals[k]);
        let sum = blend::<S>(normal(0), normal(1), normal(2), w, u, v);
        // normalize_or_zero: the reciprocal length where it is finite and positive, else zero.
        let rcp = S::div(one, S::sqrt(dot::<S>(sum, sum)));
        let usable = S::and(S::lt(zero, rcp), S::lt(rcp, S::splat(f32::INFINITY)));
        let n = select3::<S>(usable, scale::<S>(sum, rcp), [zero; 3]);
        let is_zero = S::and(S::and(S::eq(n[0], zero), S::eq(n[1], zero)), S::eq(n[2], zero));
        let n = select3::<S>(S::lt(dot::<S>(n, ng), zero), neg3::<S>(n), n);
        select3::<S>(is_zero, ng, n)
    } else {
        ng
    };
    let origin = offset_origins::<S>(p, ng);
    SurfaceGroup { p: store3::<S>(p), ng: store3::<S>(ng), n: store3::<S>(n), origin: store3::<S>(origin) }
}

/// A point light without a range window or a cone, as its shadow queries see it.
#[derive(Clone, Copy, Debug)]
pub struct PointLight {
    /// Where it is.
    pub position: Vec3,
    /// Its color times its intensity (candela).
    pub radiant: Vec3,
    /// Fraction of the distance to the light a shadow ray covers.
    pub reach: f32,
}

impl PointLight {
    /// The shadow ray from `at` towards the light with its `t_max`, and the irradiance the light
    /// brings there (the cosine included) if the ray reaches it; `None` where the light cannot
    /// light `at` (behind either normal, at the light itself, no irradiance). One surface at a
    /// time: the definition [`ShadowBlock::fill`] follows bit for bit, and the point-light case
    /// of the shade loop's queries (`render::incident_light`; the CPU tracer's tests check both
    /// agree).
    pub fn query(&self, at: &SurfacePoint) -> Option<(Ray, f32, Vec3)> {
        let d = self.position - at.p;
        let dist2 = d.length_squared();
        if dist2 == 0.0 || !dist2.is_finite() {
            return None;
        }
        let to_light = d / dist2.sqrt();
        let e = self.radiant * (1.0 / dist2);
        if e == Vec3::ZERO {
            return None;
        }
        let cos = at.n.dot(to_light);
        if cos <= 0.0 || at.ng.dot(to_light) <= 0.0 {
            return None;
        }
        let t_max = (self.position - at.origin).length() * self.reach;
        Some((Ray::new(at.origin, to_light), t_max, e * cos))
    }
}

/// The shadow rays of a block of up to [`MAX_RAYS`] surfaces towards one light, by lane (a
/// lane per surface, in the block's order), with the irradiance each brings if unblocked.
pub struct ShadowBlock {
    /// Lanes with a ray.
    pub casting: u64,
    /// The rays by component; `t_min` 0, `t_max` the reach. Lanes without a ray hold junk.
    rays: RayPacket,
    /// Each casting lane's axis frame ([`frame_of`]), `None` where its ray is not finite.
    frames: [Option<u8>; MAX_RAYS],
    /// The irradiance of each casting lane's light at its surface, cosine included.
    pub irradiance: [Vec3; MAX_RAYS],
}

impl Default for ShadowBlock {
    fn default() -> ShadowBlock {
        ShadowBlock {
            casting: 0,
            rays: RayPacket::zeroed(0, [0, 1, 2]),
            frames: [None; MAX_RAYS],
            irradiance: [Vec3::ZERO; MAX_RAYS],
        }
    }
}

impl ShadowBlock {
    /// Empties the block.
    pub fn clear(&mut self) {
        self.casting = 0;
    }

    /// Puts `ray` (with its `t_max`, and the irradiance it brings) in lane `l`.
    pub fn set(&mut self, l: usize, ray: &Ray, t_max: f32, irradiance: Vec3) {
        self.rays.put(l, ray, 0.0, t_max);
        self.frames[l] = ray.is_finite().then(|| frame_of(ray.axes) as u8);
        self.irradiance[l] = irradiance;
        self.casting |= 1 << l;
    }

    /// The ray of lane `l` with its `t_max`, as [`ShadowBlock::set`] or [`ShadowBlock::fill`]
    /// put it.
    pub fn ray(&self, l: usize) -> (Ray, f32) {
        let r = &self.rays;
        let v = |c: &[[f32; MAX_RAYS]; 3]| Vec3::new(c[0][l], c[1][l], c[2][l]);
        let dir = v(&r.dir);
        let axes = match self.frames[l] {
            Some(f) => axes_of(f as usize),
            None => Ray::new(Vec3::ZERO, dir).axes,
        };
        (Ray { origin: v(&r.origin), dir, inv_dir: v(&r.inv_dir), axes, shear: v(&r.shear) }, r.t_max[l])
    }

    /// The casting lanes by axis frame (bit `l` of entry `f` for a ray of frame `f`), and the
    /// lanes whose rays are not finite.
    pub fn by_frame(&self) -> ([u64; FRAMES], u64) {
        let (mut frames, mut other) = ([0u64; FRAMES], 0u64);
        let mut m = self.casting;
        while m != 0 {
            let l = m.trailing_zeros() as usize;
            m &= m - 1;
            match self.frames[l] {
                Some(f) => frames[f as usize] |= 1 << l,
                None => other |= 1 << l,
            }
        }
        (frames, other)
    }

    /// The packet of the lanes `lanes` (one axis frame, finite rays, at least one): each ray in
    /// its own lane, the other lanes repeating the first, as [`RayPacket::gather_lanes`] makes
    /// it.
    pub fn packet(&self, lanes: u64) -> RayPacket {
        let mut p = self.rays.clone();
        Self::shape(&mut p, lanes);
        p
    }

    /// `f` of [`ShadowBlock::packet`]`(lanes)`, made in place (no copy) when `lanes` are all the
    /// casting lanes, as they nearly always are; the block's other lanes are junk then anyway.
    pub fn with_packet<R>(&mut self, lanes: u64, f: impl FnOnce(&RayPacket) -> R) -> R {
        if lanes != self.casting {
            return f(&self.packet(lanes));
        }
        Self::shape(&mut self.rays, lanes);
        f(&self.rays)
    }

    /// Makes `p` the packet of its lanes `lanes`.
    fn shape(p: &mut RayPacket, lanes: u64) {
        let first = lanes.trailing_zeros() as usize;
        p.lanes = lanes;
        p.len = lanes.count_ones() as usize;
        let dir = Vec3::new(p.dir[0][first], p.dir[1][first], p.dir[2][first]);
        p.axes = Ray::new(Vec3::ZERO, dir).axes;
        p.t_min = [0.0; MAX_RAYS];
        for l in (0..MAX_RAYS).filter(|l| lanes >> l & 1 == 0) {
            p.copy_lane(first, l);
        }
    }

    /// Lanes `base..base + 8` from the surfaces `at` (`None`: no surface, no ray) towards the
    /// point light `light`: [`PointLight::query`] of each, bit for bit.
    pub fn fill(&mut self, base: usize, at: &[Option<SurfacePoint>; LANES], light: &PointLight) {
        let present = at.iter().enumerate().fold(0u8, |m, (l, a)| m | (u8::from(a.is_some()) << l));
        self.fill_group(base, &SurfaceGroup::of_points(at), present, light);
    }

    /// [`ShadowBlock::fill`] from surfaces by component: lanes `base..base + 8` from the
    /// lanes of `group` set in `present` (the others cast no ray).
    pub fn fill_group(&mut self, base: usize, group: &SurfaceGroup, present: u8, light: &PointLight) {
        if present == 0 {
            return;
        }
        #[cfg(target_arch = "x86_64")]
        if super::simd_level() == super::SimdLevel::Avx2 {
            // SAFETY: AVX2 was detected on this CPU just above.
            return unsafe { self.fill_avx2(base, group, present, light) };
        }
        self.fill_in::<Portable>(base, group, present, light)
    }

    /// # Safety
    /// The CPU must support AVX2.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn fill_avx2(&mut self, base: usize, group: &SurfaceGroup, present: u8, light: &PointLight) {
        self.fill_in::<super::simd::Avx2>(base, group, present, light)
    }

    #[inline(always)]
    fn fill_in<S: Simd>(&mut self, base: usize, group: &SurfaceGroup, present: u8, light: &PointLight) {
        let (p, ng) = (load3::<S>(&group.p), load3::<S>(&group.ng));
        let (n, origin) = (load3::<S>(&group.n), load3::<S>(&group.origin));
        let (zero, one) = (S::splat(0.0), S::splat(1.0));
        let position = [S::splat(light.position.x), S::splat(light.position.y), S::splat(light.position.z)];
        let d = sub3::<S>(position, p);
        let dist2 = dot::<S>(d, d);
        let dist = S::sqrt(dist2);
        let to_light = [S::div(d[0], dist), S::div(d[1], dist), S::div(d[2], dist)];
        let falloff = S::div(one, dist2);
        let radiant = [S::splat(light.radiant.x), S::splat(light.radiant.y), S::splat(light.radiant.z)];
        let e = [S::mul(radiant[0], falloff), S::mul(radiant[1], falloff), S::mul(radiant[2], falloff)];
        let cos = dot::<S>(n, to_light);
        let cos_g = dot::<S>(ng, to_light);
        let rest = sub3::<S>(position, origin);
        let t_max = S::mul(S::sqrt(dot::<S>(rest, rest)), S::splat(light.reach));
        // The query's early outs, as masks: a usable distance (non-zero, finite: `dist2 < inf`
        // is false for NaN), some irradiance, and the light in front of both normals (a NaN
        // cosine does not cull, as `cos <= 0.0` is false for it).
        let usable = S::and(S::not(S::eq(dist2, zero)), S::lt(dist2, S::splat(f32::INFINITY)));
        let some = S::not(S::and(S::and(S::eq(e[0], zero), S::eq(e[1], zero)), S::eq(e[2], zero)));
        let facing = S::not(S::or(S::le(cos, zero), S::le(cos_g, zero)));
        let casting = S::bits(S::and(S::and(usable, some), facing)) & present;
        let parts = frame_parts::<S>(to_light);
        let irradiance = store3::<S>(scale::<S>(e, cos));
        let r = &mut self.rays;
        for a in 0..3 {
            S::store(origin[a], &mut r.origin[a][base..]);
            S::store(to_light[a], &mut r.dir[a][base..]);
            S::store(parts.inv[a], &mut r.inv_dir[a][base..]);
            S::store(parts.shear[a], &mut r.shear[a][base..]);
        }
        S::store(t_max, &mut r.t_max[base..]);
        for l in (0..LANES).filter(|l| casting >> l & 1 == 1) {
            let k = base + l;
            let finite = (0..3).all(|a| r.origin[a][k].is_finite() && r.dir[a][k].is_finite());
            self.frames[k] = finite.then(|| frame_of(parts.axes(l)) as u8);
            self.irradiance[k] = lane(&irradiance, l);
        }
        self.casting |= (casting as u64) << base;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A small xorshift, so the test needs no crate.
    fn next(state: &mut u32) -> f32 {
        *state ^= *state << 13;
        *state ^= *state >> 17;
        *state ^= *state << 5;
        *state as f32 / u32::MAX as f32
    }

    fn point(s: &mut u32, scale: f32) -> Vec3 {
        Vec3::new(next(s) - 0.5, next(s) - 0.5, next(s) - 0.5) * scale
    }

    /// Bit patterns, so NaN lanes compare too.
    fn bits(v: &[Vec3]) -> Vec<u32> {
        v.iter().flat_map(|v| v.to_array().map(f32::to_bits)).collect()
    }

    /// Random hits, with hard ones among them: degenerate and tiny triangles, huge coordinates,
    /// normals that cancel, hits on edges and corners.
    fn inputs(s: &mut u32, case: usize, with_normals: bool) -> [SurfaceInput; LANES] {
        std::array::from_fn(|l| {
            let scale = [1.0, 1e-20, 1e20, 3e4][(case + l) % 4];
            let a = point(s, scale);
            let mut corners = [a, a + point(s, scale * 0.1), a + point(s, scale * 0.1)];
            if (case + l) % 9 == 0 {
                corners[2] = corners[1];
            }
            let mut normals = [point(s, 2.0), point(s, 2.0), point(s, 2.0)];
            if (case + l) % 7 == 0 {
                normals = [Vec3::X, -Vec3::X, Vec3::ZERO];
            }
            let (mut u, mut v) = (next(s), next(s));
            if u + v > 1.0 {
                (u, v) = (1.0 - u, 1.0 - v);
            }
            if (case + l) % 5 == 0 {
                (u, v) = ([0.0, 1.0, 0.5][l % 3], 0.0);
            }
            SurfaceInput {
                corners,
                normals: with_normals.then_some(normals),
                u,
                v,
                dir: point(s, 1.0).normalize_or_zero(),
            }
        })
    }

    fn surface_bits(s: &SurfacePoint) -> Vec<u32> {
        bits(&[s.p, s.ng, s.n, s.origin])
    }

    #[test]
    fn surfaces_are_the_scalar_surfaces_bit_for_bit() {
        let mut s = 0x2545_f491u32;
        for case in 0..600 {
            let inputs = inputs(&mut s, case, case % 2 == 0);
            let expected = inputs.map(|i| i.surface());
            let mut lanes = SurfaceLanes::default();
            for (l, i) in inputs.iter().enumerate() {
                lanes.set(l, &i.corners, i.normals.unwrap_or([Vec3::ZERO; 3]), i.u, i.v, i.dir);
                let back = lanes.input(l, i.normals.is_some());
                assert_eq!(
                    (back.corners, back.normals, back.u, back.v, back.dir),
                    (i.corners, i.normals, i.u, i.v, i.dir)
                );
            }
            let group = surfaces_in::<Portable>(&lanes, case % 2 == 0);
            for made in [surfaces(&inputs), std::array::from_fn(|l| group.point(l))] {
                for l in 0..LANES {
                    assert_eq!(surface_bits(&made[l]), surface_bits(&expected[l]), "case {case} lane {l}");
                }
            }
        }
    }

    #[test]
    fn shadow_rays_are_the_scalar_queries_bit_for_bit() {
        let mut s = 0x9e37_79b9u32;
        let mut cast = 0;
        for case in 0..400 {
            let inputs = inputs(&mut s, case, true);
            let light = PointLight {
                position: match case % 4 {
                    0 => inputs[0].corners[0],
                    1 => point(&mut s, 1e30),
                    _ => point(&mut s, 10.0),
                },
                radiant: if case % 11 == 0 { Vec3::ZERO } else { Vec3::new(next(&mut s), 1e-30, next(&mut s) * 1e6) },
                reach: 1.0 - 1.0 / 65536.0,
            };
            let at: [Option<SurfacePoint>; LANES] =
                std::array::from_fn(|l| (l % 3 != 1 || case % 2 == 0).then(|| inputs[l].surface()));
            for portable in [false, true] {
                let mut block = ShadowBlock::default();
                if portable {
                    let present = at.iter().enumerate().fold(0u8, |m, (l, a)| m | (u8::from(a.is_some()) << l));
                    block.fill_in::<Portable>(8, &SurfaceGroup::of_points(&at), present, &light);
                } else {
                    block.fill(8, &at, &light);
                }
                assert_eq!(block.casting & 0xff, 0, "lanes outside the group stay empty");
                for (l, surface) in at.iter().enumerate() {
                    let expected = surface.as_ref().and_then(|a| light.query(a));
                    assert_eq!(block.casting >> (8 + l) & 1 == 1, expected.is_some(), "case {case} lane {l}");
                    let Some((ray, t_max, e)) = expected else { continue };
                    cast += 1;
                    let (made, made_t) = block.ray(8 + l);
                    assert_eq!(
                        bits(&[made.origin, made.dir, made.inv_dir, made.shear]),
                        bits(&[ray.origin, ray.dir, ray.inv_dir, ray.shear])
                    );
                    assert_eq!((made.axes, made_t.to_bits()), (ray.axes, t_max.to_bits()));
                    assert_eq!(bits(&[block.irradiance[8 + l]]), bits(&[e]));
                    let frame = block.by_frame();
                    let expected_frame = ray.is_finite().then(|| frame_of(ray.axes));
                    let found = (0..FRAMES).find(|&f| frame.0[f] >> (8 + l) & 1 == 1);
                    assert_eq!(found, expected_frame);
                }
            }
        }
        assert!(cast > 500, "{cast} rays cast");
    }

    #[test]
    fn frames_and_axes_are_inverse() {
        for f in 0..FRAMES {
            assert_eq!(frame_of(axes_of(f)), f);
        }
        for d in [Vec3::X, -Vec3::X, Vec3::Y, -Vec3::Y, Vec3::Z, -Vec3::Z] {
            let axes = Ray::new(Vec3::ZERO, d).axes;
            assert_eq!(axes_of(frame_of(axes)), axes, "{d}");
        }
    }

    #[test]
    fn packets_of_a_block_are_gathered_packets() {
        let mut s = 7u32;
        let mut block = ShadowBlock::default();
        let dir = Vec3::new(0.3, 1.0, -0.2).normalize();
        let mut rays = Vec::new();
        for l in (0..MAX_RAYS).filter(|l| l % 3 != 0) {
            let ray = Ray::new(point(&mut s, 5.0), (dir + point(&mut s, 0.1)).normalize());
            block.set(l, &ray, 2.0 + l as f32, Vec3::ONE);
            rays.push((l, ray));
        }
        let (frames, other) = block.by_frame();
        assert_eq!(other, 0);
        let lanes = frames[frame_of(rays[0].1.axes)];
        assert_eq!(lanes, block.casting, "one frame");
        let made = block.packet(lanes);
        let gathered = RayPacket::gather_lanes(lanes, |l| {
            let (_, ray) = rays.iter().find(|(k, _)| *k == l).unwrap();
            (*ray, 0.0, 2.0 + l as f32)
        })
        .unwrap();
        assert_eq!((made.lanes, made.len, made.axes), (gathered.lanes, gathered.len, gathered.axes));
        assert_eq!((made.origin, made.dir, made.inv_dir), (gathered.origin, gathered.dir, gathered.inv_dir));
        assert_eq!((made.shear, made.t_min, made.t_max), (gathered.shear, gathered.t_min, gathered.t_max));
        let in_place = block.with_packet(lanes, |p| p.clone());
        assert_eq!((in_place.lanes, in_place.len, in_place.axes), (made.lanes, made.len, made.axes));
        assert_eq!((in_place.origin, in_place.dir, in_place.inv_dir), (made.origin, made.dir, made.inv_dir));
        assert_eq!((in_place.shear, in_place.t_min, in_place.t_max), (made.shear, made.t_min, made.t_max));
    }
}
