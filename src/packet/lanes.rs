//! One triangle against [`LANES`] rays at once. Each lane runs the arithmetic of
//! [`intersect_triangle_in`](crate::geometry::intersect_triangle_in) operation for operation
//! (IEEE single precision, no fused multiply-add: Rust never contracts), with the branches turned
//! into selects, so a lane's hit is the single ray's, bit for bit. The test is written once over
//! [`Simd`]: AVX2 registers where the CPU has them (detected at run time), plain arrays (SSE2
//! on x86-64) elsewhere, with the same results.

use glam::Vec3;

use super::simd::Simd;
use super::{RayPacket, LANES};

/// Which instruction set the packet kernels run on.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum SimdLevel {
    /// 256-bit AVX2 (eight lanes per register).
    Avx2,
    /// The portable build (SSE2 on x86-64: two registers per eight lanes).
    Portable,
}

/// The best level this CPU runs.
pub fn simd_level() -> SimdLevel {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        return SimdLevel::Avx2;
    }
    SimdLevel::Portable
}

/// The watertight test's 2D edge function, branch-free: both of
/// [`edge_function`](crate::geometry)'s orders are computed and the canonical one selected.
#[inline(always)]
fn edge<S: Simd>(px: S::F, py: S::F, qx: S::F, qy: S::F) -> S::F {
    let forward = S::or(S::lt(px, qx), S::and(S::eq(px, qx), S::le(py, qy)));
    let a = S::sub(S::mul(S::sub(qx, px), py), S::mul(S::sub(qy, py), px));
    let b = S::neg(S::sub(S::mul(S::sub(px, qx), qy), S::mul(S::sub(py, qy), qx)));
    S::select(forward, a, b)
}

/// The eight lanes of group `g` against triangle `tri`, each accepting `t` in
/// `(packet.t_min, t_max[i]]` (`t_max` holds the group's eight lanes): bit `i` of the result is
/// set where lane `i` hits, with its distance and barycentrics in `t`, `u`, `v`.
#[inline(always)]
pub(super) fn test_group<S: Simd, const KX: usize, const KY: usize, const KZ: usize>(
    p: &RayPacket,
    g: usize,
    tri: &[Vec3; 3],
    t_max: &[f32],
    t: &mut [f32; LANES],
    u: &mut [f32; LANES],
    v: &mut [f32; LANES],
) -> u8 {
    let base = g * LANES;
    let (o, s) = (&p.origin, &p.shear);
    let (ox, oy, oz) = (S::load(&o[KX][base..]), S::load(&o[KY][base..]), S::load(&o[KZ][base..]));
    let (sx, sy, sz) = (S::load(&s[0][base..]), S::load(&s[1][base..]), S::load(&s[2][base..]));
    let at = |k: usize| {
        (S::sub(S::splat(tri[k][KX]), ox), S::sub(S::splat(tri[k][KY]), oy), S::sub(S::splat(tri[k][KZ]), oz))
    };
    let ((ax, ay, az), (bx, by, bz), (cx, cy, cz)) = (at(0), at(1), at(2));
    let (pax, pay) = (S::sub(ax, S::mul(sx, az)), S::sub(ay, S::mul(sy, az)));
    let (pbx, pby) = (S::sub(bx, S::mul(sx, bz)), S::sub(by, S::mul(sy, bz)));
    let (pcx, pcy) = (S::sub(cx, S::mul(sx, cz)), S::sub(cy, S::mul(sy, cz)));
    let e0 = edge::<S>(pbx, pby, pcx, pcy);
    let e1 = edge::<S>(pcx, pcy, pax, pay);
    let e2 = edge::<S>(pax, pay, pbx, pby);
    let zero = S::splat(0.0);
    let negative = S::or(S::or(S::lt(e0, zero), S::lt(e1, zero)), S::lt(e2, zero));
    let positive = S::or(S::or(S::lt(zero, e0), S::lt(zero, e1)), S::lt(zero, e2));
    let outside = S::and(negative, positive);
    let det = S::add(S::add(e0, e1), e2);
    let t_scaled = S::add(S::add(S::mul(e0, S::mul(sz, az)), S::mul(e1, S::mul(sz, bz))), S::mul(e2, S::mul(sz, cz)));
    let inv_det = S::div(S::splat(1.0), det);
    let d = S::mul(t_scaled, inv_det);
    S::store(d, t);
    S::store(S::mul(e1, inv_det), u);
    S::store(S::mul(e2, inv_det), v);
    let in_range = S::and(S::lt(S::load(&p.t_min[base..]), d), S::le(d, S::load(t_max)));
    S::bits(S::and(S::and(S::not(outside), S::not(S::eq(det, zero))), in_range))
}
