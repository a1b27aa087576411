//! One triangle against [`LANES`] rays at once. Each lane runs the arithmetic of
//! [`intersect_triangle_in`](crate::geometry::intersect_triangle_in) operation for operation
//! (IEEE single precision, no fused multiply-add: Rust never contracts), with the branches turned
//! into selects, so a lane's hit is the single ray's, bit for bit. The loops are written over
//! plain arrays for the compiler to vectorise: with AVX2 (detected at run time) one register
//! holds all eight lanes; without it the same code runs on SSE2, with the same results.

use glam::Vec3;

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
fn edge(px: f32, py: f32, qx: f32, qy: f32) -> f32 {
    // `|` and `&`, not `||` and `&&`: no branch, so the eight lanes stay in one register.
    let forward = (px < qx) | ((px == qx) & (py <= qy));
    let a = (qx - px) * py - (qy - py) * px;
    let b = -((px - qx) * qy - (py - qy) * qx);
    if forward {
        a
    } else {
        b
    }
}

/// The eight lanes of group `g` against triangle `tri`, each accepting `t` in
/// `(packet.t_min, t_max[i]]` (`t_max` holds the group's eight lanes): bit `i` of the result is set where lane `i` hits, with its
/// distance and barycentrics in `t`, `u`, `v`.
#[inline(always)]
pub(super) fn test_group<const KX: usize, const KY: usize, const KZ: usize>(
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
    let mut hit = [false; LANES];
    for i in 0..LANES {
        let l = base + i;
        let (ox, oy, oz) = (o[KX][l], o[KY][l], o[KZ][l]);
        let (sx, sy, sz) = (s[0][l], s[1][l], s[2][l]);
        let (ax, ay, az) = (tri[0][KX] - ox, tri[0][KY] - oy, tri[0][KZ] - oz);
        let (bx, by, bz) = (tri[1][KX] - ox, tri[1][KY] - oy, tri[1][KZ] - oz);
        let (cx, cy, cz) = (tri[2][KX] - ox, tri[2][KY] - oy, tri[2][KZ] - oz);
        let (pax, pay) = (ax - sx * az, ay - sy * az);
        let (pbx, pby) = (bx - sx * bz, by - sy * bz);
        let (pcx, pcy) = (cx - sx * cz, cy - sy * cz);
        let e0 = edge(pbx, pby, pcx, pcy);
        let e1 = edge(pcx, pcy, pax, pay);
        let e2 = edge(pax, pay, pbx, pby);
        let outside = ((e0 < 0.0) | (e1 < 0.0) | (e2 < 0.0)) & ((e0 > 0.0) | (e1 > 0.0) | (e2 > 0.0));
        let det = e0 + e1 + e2;
        let t_scaled = e0 * (sz * az) + e1 * (sz * bz) + e2 * (sz * cz);
        let inv_det = 1.0 / det;
        let d = t_scaled * inv_det;
        t[i] = d;
        u[i] = e1 * inv_det;
        v[i] = e2 * inv_det;
        hit[i] = !outside & (det != 0.0) & (d > p.t_min[l]) & (d <= t_max[i]);
    }
    let mut mask = 0u8;
    for (i, &h) in hit.iter().enumerate() {
        mask |= (h as u8) << i;
    }
    mask
}
