//! Rays made eight at a time. A ray's set-up (normalising its direction, three reciprocals, the
//! watertight test's shear) is a chain of divisions and a square root; one ray at a time it cost
//! about a third of the primary ray search (`perf`, Stanford bunny, 1024x768). Here the same
//! IEEE operations, in the same order, run in eight lanes, so every ray is bit for bit the
//! scalar [`CameraFrame::ray`] / [`Ray::new`] of the same input (`tests` below check it).

use glam::Vec3;

use super::simd::{Portable, Simd};
use super::{RayPacket, GROUPS, LANES, MAX_RAYS};
use crate::camera::CameraFrame;
use crate::geometry::Ray;

/// [`CameraFrame::ray`] of `(px[i], py[i])` for each of the eight lanes.
pub fn camera_rays(frame: &CameraFrame, px: &[f32; LANES], py: &[f32; LANES]) -> [Ray; LANES] {
    #[cfg(target_arch = "x86_64")]
    if super::simd_level() == super::SimdLevel::Avx2 {
        // SAFETY: AVX2 was detected on this CPU just above.
        return unsafe { camera_rays_avx2(frame, px, py) };
    }
    camera_rays_in::<Portable>(frame, px, py)
}

/// [`Ray::new`] of `(origin[i], dir[i])` for each of the eight lanes: the set-up shared with
/// [`camera_rays`], tested apart on the directions a camera never makes.
#[cfg(test)]
fn rays_along(origin: &[Vec3; LANES], dir: &[Vec3; LANES]) -> [Ray; LANES] {
    #[cfg(target_arch = "x86_64")]
    if super::simd_level() == super::SimdLevel::Avx2 {
        // SAFETY: AVX2 was detected on this CPU just above.
        return unsafe { rays_avx2(origin, dir) };
    }
    rays_in::<Portable>(origin, dir)
}

/// The camera rays of positions `(px[l], py[l])` for the lanes `l` set in `lanes`, made
/// straight into a packet's lanes (no [`Ray`] in between, and no transposing): the rays of
/// [`camera_rays`] bit for bit, each with `t` in `(0, f32::MAX]`; `None` when they do not
/// share one axis frame, one is not finite, or `lanes` is 0.
pub fn camera_packet(frame: &CameraFrame, px: &[f32; MAX_RAYS], py: &[f32; MAX_RAYS], lanes: u64) -> Option<RayPacket> {
    #[cfg(target_arch = "x86_64")]
    if super::simd_level() == super::SimdLevel::Avx2 {
        // SAFETY: AVX2 was detected on this CPU just above.
        return unsafe { camera_packet_avx2(frame, px, py, lanes) };
    }
    camera_packet_in::<Portable>(frame, px, py, lanes)
}

/// # Safety
/// The CPU must support AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn camera_packet_avx2(
    frame: &CameraFrame,
    px: &[f32; MAX_RAYS],
    py: &[f32; MAX_RAYS],
    lanes: u64,
) -> Option<RayPacket> {
    camera_packet_in::<super::simd::Avx2>(frame, px, py, lanes)
}

#[inline(always)]
fn camera_packet_in<S: Simd>(
    frame: &CameraFrame,
    px: &[f32; MAX_RAYS],
    py: &[f32; MAX_RAYS],
    lanes: u64,
) -> Option<RayPacket> {
    if lanes == 0 {
        return None;
    }
    let first = lanes.trailing_zeros() as usize;
    let mut p = RayPacket {
        len: lanes.count_ones() as usize,
        lanes,
        axes: [0; 3],
        origin: [[frame.eye.x; MAX_RAYS], [frame.eye.y; MAX_RAYS], [frame.eye.z; MAX_RAYS]],
        dir: [[0.0; MAX_RAYS]; 3],
        inv_dir: [[0.0; MAX_RAYS]; 3],
        shear: [[0.0; MAX_RAYS]; 3],
        t_min: [0.0; MAX_RAYS],
        t_max: [f32::MAX; MAX_RAYS],
    };
    let mut axes = None;
    for g in 0..GROUPS {
        let group = (lanes >> (g * LANES)) as u8;
        if group == 0 {
            continue;
        }
        let base = g * LANES;
        let (pxs, pys) = (&px[base..base + LANES], &py[base..base + LANES]);
        let dir = camera_dirs::<S>(frame, pxs, pys);
        let parts = frame_parts::<S>(dir);
        for (a, &d) in dir.iter().enumerate() {
            S::store(d, &mut p.dir[a][base..]);
            S::store(parts.inv[a], &mut p.inv_dir[a][base..]);
            S::store(parts.shear[a], &mut p.shear[a][base..]);
        }
        // One comparison per group, on the frame masks: comparing each lane's axes with the
        // first's stalled on store forwarding (half of this function's time in `perf annotate`).
        let group_axes = parts.shared_axes(group)?;
        if *axes.get_or_insert(group_axes) != group_axes {
            return None;
        }
        for l in (0..LANES).filter(|l| group >> l & 1 == 1) {
            if !(0..3).all(|a| p.dir[a][base + l].is_finite()) {
                return None;
            }
        }
    }
    p.axes = axes?;
    // Inactive lanes repeat the first ray, as RayPacket promises.
    for l in (0..MAX_RAYS).filter(|l| lanes >> l & 1 == 0) {
        p.copy_lane(first, l);
    }
    Some(p)
}

/// # Safety
/// The CPU must support AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn camera_rays_avx2(frame: &CameraFrame, px: &[f32; LANES], py: &[f32; LANES]) -> [Ray; LANES] {
    camera_rays_in::<super::simd::Avx2>(frame, px, py)
}

/// # Safety
/// The CPU must support AVX2.
#[cfg(all(test, target_arch = "x86_64"))]
#[target_feature(enable = "avx2")]
unsafe fn rays_avx2(origin: &[Vec3; LANES], dir: &[Vec3; LANES]) -> [Ray; LANES] {
    rays_in::<super::simd::Avx2>(origin, dir)
}

#[inline(always)]
fn camera_rays_in<S: Simd>(frame: &CameraFrame, px: &[f32; LANES], py: &[f32; LANES]) -> [Ray; LANES] {
    finish::<S>(&[frame.eye; LANES], camera_dirs::<S>(frame, px, py))
}

/// The unit directions of [`CameraFrame::ray`] for the eight positions `(px[i], py[i])`.
#[inline(always)]
fn camera_dirs<S: Simd>(frame: &CameraFrame, px: &[f32], py: &[f32]) -> [S::F; 3] {
    let (two, one) = (S::splat(2.0), S::splat(1.0));
    // sx = (2 px / width - 1) scale_x, sy = (1 - 2 py / height) scale_y, as CameraFrame::ray.
    let sx =
        S::mul(S::sub(S::div(S::mul(two, S::load(px)), S::splat(frame.width as f32)), one), S::splat(frame.scale_x));
    let sy =
        S::mul(S::sub(one, S::div(S::mul(two, S::load(py)), S::splat(frame.height as f32))), S::splat(frame.scale_y));
    // forward + right sx + up sy, then normalised as glam does: v * (1 / sqrt(v . v)).
    let axis = |a: usize| {
        S::add(
            S::add(S::splat(frame.forward[a]), S::mul(S::splat(frame.right[a]), sx)),
            S::mul(S::splat(frame.up[a]), sy),
        )
    };
    let (x, y, z) = (axis(0), axis(1), axis(2));
    let length = S::sqrt(S::add(S::add(S::mul(x, x), S::mul(y, y)), S::mul(z, z)));
    let recip = S::div(one, length);
    [S::mul(x, recip), S::mul(y, recip), S::mul(z, recip)]
}

#[cfg(test)]
#[inline(always)]
fn rays_in<S: Simd>(origin: &[Vec3; LANES], dir: &[Vec3; LANES]) -> [Ray; LANES] {
    let component = |a: usize| {
        let c: [f32; LANES] = std::array::from_fn(|l| dir[l][a]);
        S::load(&c)
    };
    finish::<S>(origin, [component(0), component(1), component(2)])
}

/// What [`Ray::new`] derives from eight unit directions: the reciprocals, the shear, and the
/// bits that give each lane's axis frame.
pub(super) struct FrameParts<S: Simd> {
    pub(super) inv: [S::F; 3],
    pub(super) shear: [S::F; 3],
    on_x: u8,
    on_y: u8,
    flipped: u8,
}

impl<S: Simd> FrameParts<S> {
    /// The axes `[kx, ky, kz]` all lanes set in `group` share, or `None` when two of them
    /// differ (or `group` is 0): the same answer as comparing [`axes`](Self::axes) lane by
    /// lane, since a lane's axes follow from its dominant axis and whether it is flipped.
    #[inline(always)]
    pub(super) fn shared_axes(&self, group: u8) -> Option<[usize; 3]> {
        let on_x = self.on_x & group;
        let on_y = self.on_y & !self.on_x & group;
        let on_z = !(self.on_x | self.on_y) & group;
        let flipped = self.flipped & group;
        let one_axis = on_x == group || on_y == group || on_z == group;
        let one_side = flipped == 0 || flipped == group;
        (group != 0 && one_axis && one_side).then(|| self.axes(group.trailing_zeros() as usize))
    }

    /// Lane `l`'s axes `[kx, ky, kz]`, as `Ray::new` orders them.
    #[inline(always)]
    pub(super) fn axes(&self, l: usize) -> [usize; 3] {
        let kz = if self.on_x >> l & 1 == 1 {
            0
        } else if self.on_y >> l & 1 == 1 {
            1
        } else {
            2
        };
        let (kx, ky) = ((kz + 1) % 3, (kz + 2) % 3);
        if self.flipped >> l & 1 == 1 {
            [ky, kx, kz]
        } else {
            [kx, ky, kz]
        }
    }
}

/// The rays from `origin` along the unit directions `dir` (by component): the reciprocals
/// and shear frame of [`Ray::new`], with its branches as selects.
#[inline(always)]
fn finish<S: Simd>(origin: &[Vec3; LANES], dir: [S::F; 3]) -> [Ray; LANES] {
    let parts = frame_parts::<S>(dir);
    let lanes = |v: [S::F; 3]| {
        let mut out = [[0.0f32; LANES]; 3];
        for (o, c) in out.iter_mut().zip(v) {
            S::store(c, o);
        }
        out
    };
    let (d, i, s) = (lanes(dir), lanes(parts.inv), lanes(parts.shear));
    std::array::from_fn(|l| {
        let v = |c: &[[f32; LANES]; 3]| Vec3::new(c[0][l], c[1][l], c[2][l]);
        Ray { origin: origin[l], dir: v(&d), inv_dir: v(&i), axes: parts.axes(l), shear: v(&s) }
    })
}

/// [`FrameParts`] of the unit directions `dir` (by component).
#[inline(always)]
pub(super) fn frame_parts<S: Simd>(dir: [S::F; 3]) -> FrameParts<S> {
    let [x, y, z] = dir;
    let (zero, one, tiny) = (S::splat(0.0), S::splat(1.0), S::splat(f32::MIN_POSITIVE));
    // safe_recip: 0 where |d| < MIN_POSITIVE (zero or denormal), else 1 / d.
    let recip = |d: S::F| S::select(S::lt(S::abs(d), tiny), zero, S::div(one, d));
    let inv = [recip(x), recip(y), recip(z)];
    // The dominant axis kz (ties: x, then y), then (kx, ky) = (kz + 1, kz + 2) mod 3, swapped
    // where d[kz] < 0.
    let (ax, ay, az) = (S::abs(x), S::abs(y), S::abs(z));
    let on_x = S::and(S::le(ay, ax), S::le(az, ax));
    let on_y = S::and(S::not(on_x), S::le(az, ay));
    let pick = |for_x: S::F, for_y: S::F, for_z: S::F| S::select(on_x, for_x, S::select(on_y, for_y, for_z));
    let d_kz = pick(x, y, z);
    let (d_next, d_after) = (pick(y, z, x), pick(z, x, y));
    let flipped = S::lt(d_kz, zero);
    let d_kx = S::select(flipped, d_after, d_next);
    let d_ky = S::select(flipped, d_next, d_after);
    // A zero, denormal or NaN dominant component gets a zero shear (such rays are stopped
    // before any test); `!(|d_kz| >= MIN_POSITIVE)` covers NaN too.
    let usable = S::le(tiny, S::abs(d_kz));
    let inv_kz = S::div(one, d_kz);
    let shear = [
        S::select(usable, S::mul(d_kx, inv_kz), zero),
        S::select(usable, S::mul(d_ky, inv_kz), zero),
        S::select(usable, inv_kz, zero),
    ];
    FrameParts { inv, shear, on_x: S::bits(on_x), on_y: S::bits(on_y), flipped: S::bits(flipped) }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::Camera;

    /// Bit patterns, so NaN lanes compare too.
    fn bits(r: &Ray) -> ([u32; 12], [usize; 3]) {
        let v = [r.origin, r.dir, r.inv_dir, r.shear];
        (std::array::from_fn(|k| v[k / 3][k % 3].to_bits()), r.axes)
    }

    #[test]
    fn a_groups_shared_axes_are_those_every_lane_has() {
        let mut seed = 0x2545_f491u32;
        let mut next = move || {
            seed ^= seed << 13;
            seed ^= seed >> 17;
            seed ^= seed << 5;
            (seed >> 8) as u8
        };
        for _ in 0..20_000 {
            let on_x = next();
            // frame_parts makes on_y exclusive of on_x; shared_axes must not rely on it.
            let on_y = next() & if next() & 1 == 0 { !on_x } else { 0xff };
            // Sparse masks too, so that one-class groups come up often.
            let (flipped, group) = (next() & next(), next() & next() & next());
            let parts =
                FrameParts::<Portable> { inv: [[0.0; LANES]; 3], shear: [[0.0; LANES]; 3], on_x, on_y, flipped };
            let lanes: Vec<[usize; 3]> = (0..LANES).filter(|l| group >> l & 1 == 1).map(|l| parts.axes(l)).collect();
            let expected = lanes.first().copied().filter(|first| lanes.iter().all(|a| a == first));
            assert_eq!(
                parts.shared_axes(group),
                expected,
                "on_x {on_x:08b} on_y {on_y:08b} flipped {flipped:08b} group {group:08b}"
            );
        }
    }

    fn check(made: [Ray; LANES], expected: impl Fn(usize) -> Ray) {
        for (l, r) in made.iter().enumerate() {
            assert_eq!(bits(r), bits(&expected(l)), "lane {l}: {r:?} vs {:?}", expected(l));
        }
    }

    /// A small xorshift, so the test needs no crate.
    fn next(state: &mut u32) -> f32 {
        *state ^= *state << 13;
        *state ^= *state >> 17;
        *state ^= *state << 5;
        *state as f32 / u32::MAX as f32
    }

    #[test]
    fn camera_rays_are_the_scalar_rays_bit_for_bit() {
        let mut s = 0x9e37_79b9u32;
        for case in 0..400 {
            let cam = Camera {
                eye: Vec3::new(next(&mut s) - 0.5, next(&mut s) * 1e3, -next(&mut s) * 1e-3),
                target: Vec3::new(next(&mut s) * 4.0 - 2.0, next(&mut s) - 0.5, next(&mut s) * 3.0 - 1.0),
                up: if case % 3 == 0 { Vec3::Y } else { Vec3::new(next(&mut s), 1.0, next(&mut s)) },
                yfov: 0.05 + next(&mut s) * 3.0,
            };
            let (w, h) = (1 + (next(&mut s) * 2000.0) as u32, 1 + (next(&mut s) * 1500.0) as u32);
            let Ok(frame) = cam.frame(w, h) else { continue };
            let px: [f32; LANES] = std::array::from_fn(|l| match l {
                0 => 0.0,
                1 => w as f32,
                2 => w as f32 * 0.5,
                _ => next(&mut s) * w as f32,
            });
            let py: [f32; LANES] =
                std::array::from_fn(|l| if l == 2 { h as f32 * 0.5 } else { next(&mut s) * h as f32 });
            check(camera_rays(&frame, &px, &py), |l| frame.ray(px[l], py[l]));
            check(camera_rays_in::<Portable>(&frame, &px, &py), |l| frame.ray(px[l], py[l]));
        }
    }

    #[test]
    fn camera_packets_hold_the_scalar_rays_or_refuse_mixed_frames() {
        let mut s = 0x1234_5678u32;
        let (mut made, mut refused) = (0, 0);
        for case in 0..300 {
            let cam = Camera {
                eye: Vec3::new(next(&mut s), next(&mut s), next(&mut s)),
                target: Vec3::new(next(&mut s) * 2.0 - 1.0, next(&mut s) * 2.0 - 1.0, next(&mut s) * 2.0 - 1.0),
                up: Vec3::Y,
                // Wide fields of view put different dominant axes into one block.
                yfov: 0.1 + next(&mut s) * 3.0,
            };
            let (w, h) = (64u32, 48u32);
            let Ok(frame) = cam.frame(w, h) else { continue };
            let lanes = match case % 3 {
                0 => u64::MAX,
                1 => (1u64 << (1 + case % 63)) - 1,
                _ => (next(&mut s) as f64 * u64::MAX as f64) as u64 | 1 << 9,
            };
            let px: [f32; MAX_RAYS] = std::array::from_fn(|_| next(&mut s) * w as f32);
            let py: [f32; MAX_RAYS] = std::array::from_fn(|_| next(&mut s) * h as f32);
            let rays: Vec<(usize, Ray)> =
                (0..MAX_RAYS).filter(|l| lanes >> l & 1 == 1).map(|l| (l, frame.ray(px[l], py[l]))).collect();
            let shared = rays.iter().all(|(_, r)| r.axes == rays[0].1.axes);
            for packet in
                [camera_packet(&frame, &px, &py, lanes), camera_packet_in::<Portable>(&frame, &px, &py, lanes)]
            {
                match packet {
                    Some(p) => {
                        assert!(shared, "a packet of mixed frames");
                        assert_eq!((p.lanes, p.len()), (lanes, rays.len()));
                        for (l, r) in &rays {
                            assert_eq!(bits(&p.ray(*l)), bits(r), "lane {l}");
                            assert_eq!((p.t_min[*l], p.t_max[*l]), (0.0, f32::MAX));
                        }
                        made += 1;
                    }
                    None => {
                        assert!(!shared, "refused a packet of one frame");
                        refused += 1;
                    }
                }
            }
        }
        assert!(made > 50 && refused > 50, "{made} packets, {refused} refused");
        let frame = Camera { eye: Vec3::ZERO, target: -Vec3::Z, up: Vec3::Y, yfov: 1.0 }.frame(8, 8).unwrap();
        assert!(camera_packet(&frame, &[0.0; MAX_RAYS], &[0.0; MAX_RAYS], 0).is_none());
    }

    #[test]
    fn rays_are_ray_new_bit_for_bit_on_hard_directions() {
        let tiny = f32::MIN_POSITIVE;
        let hard = [
            Vec3::X,
            -Vec3::Y,
            Vec3::Z,
            -Vec3::Z,
            Vec3::ZERO,
            Vec3::new(tiny * 0.5, -tiny * 0.25, 0.0),
            Vec3::new(1.0, 1.0, 0.0).normalize(),
            Vec3::new(0.0, -1.0, -1.0).normalize(),
            Vec3::new(-1.0, 1.0, 1.0).normalize(),
            Vec3::new(f32::NAN, 0.5, 0.5),
            Vec3::new(0.5, f32::NAN, 0.1),
            Vec3::new(1.0, tiny * 0.5, -tiny),
            Vec3::new(-0.0, -0.0, -1.0),
            Vec3::new(f32::INFINITY, 0.0, 0.0),
            Vec3::new(1e-30, 1e-38, -1e-30),
            Vec3::new(0.3, -0.3, 0.3),
        ];
        let mut s = 12345u32;
        let mut dirs: Vec<Vec3> = hard.to_vec();
        for _ in 0..800 {
            let v = Vec3::new(next(&mut s) - 0.5, next(&mut s) - 0.5, next(&mut s) - 0.5);
            dirs.push(v.normalize_or_zero());
        }
        for chunk in dirs.chunks(LANES).filter(|c| c.len() == LANES) {
            let dir: [Vec3; LANES] = std::array::from_fn(|l| chunk[l]);
            let origin: [Vec3; LANES] = std::array::from_fn(|l| Vec3::splat(l as f32 - 3.5));
            check(rays_along(&origin, &dir), |l| Ray::new(origin[l], dir[l]));
            check(rays_in::<Portable>(&origin, &dir), |l| Ray::new(origin[l], dir[l]));
        }
    }
}
