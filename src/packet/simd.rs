//! Eight f32 lanes at a time, two ways: AVX2 registers through `std::arch` intrinsics, and a
//! portable build over plain arrays. Both do the very same IEEE single-precision operations
//! (no fused multiply-add, `min`/`max` that return the second operand unless the first is
//! strictly lesser/greater), so a packet's answers do not depend on which one ran.
//!
//! The packet walk is written once, generic over [`Simd`]; the AVX2 instance is only ever
//! compiled into a `#[target_feature(enable = "avx2")]` function reached after run-time
//! detection (LLVM's auto-vectoriser turned the same loops' lane masks into long shuffle
//! chains, where AVX2 has `vmovmskps`).

use super::LANES;

/// Eight-lane operations. `F` holds eight f32, `M` eight lane flags.
pub(super) trait Simd: Copy {
    /// Eight f32.
    type F: Copy;
    /// Eight lane flags.
    type M: Copy;
    /// Lanes `x[0..8]`.
    fn load(x: &[f32]) -> Self::F;
    /// Stores the eight lanes into `out[0..8]`.
    fn store(x: Self::F, out: &mut [f32]);
    /// `v` in every lane.
    fn splat(v: f32) -> Self::F;
    fn add(a: Self::F, b: Self::F) -> Self::F;
    fn sub(a: Self::F, b: Self::F) -> Self::F;
    fn mul(a: Self::F, b: Self::F) -> Self::F;
    fn div(a: Self::F, b: Self::F) -> Self::F;
    /// Correctly rounded square root, as `f32::sqrt`.
    fn sqrt(a: Self::F) -> Self::F;
    /// `a < b ? a : b` per lane.
    fn min(a: Self::F, b: Self::F) -> Self::F;
    /// `a > b ? a : b` per lane.
    fn max(a: Self::F, b: Self::F) -> Self::F;
    fn abs(a: Self::F) -> Self::F;
    fn neg(a: Self::F) -> Self::F;
    fn lt(a: Self::F, b: Self::F) -> Self::M;
    fn le(a: Self::F, b: Self::F) -> Self::M;
    fn eq(a: Self::F, b: Self::F) -> Self::M;
    fn and(a: Self::M, b: Self::M) -> Self::M;
    fn or(a: Self::M, b: Self::M) -> Self::M;
    /// `!a`.
    fn not(a: Self::M) -> Self::M;
    /// `m ? a : b` per lane.
    fn select(m: Self::M, a: Self::F, b: Self::F) -> Self::F;
    /// Lane `i`'s flag as bit `i`.
    fn bits(m: Self::M) -> u8;
    /// Bit `i` of `b` as lane `i`'s flag.
    fn from_bits(b: u8) -> Self::M;
    /// `p` moved by `(scale * n) as i32` units in the last place, away from zero where that
    /// is positive: the integer step of [`offset_ray_origin`](crate::geometry::offset_ray_origin),
    /// with Rust's saturating float-to-int cast (NaN to 0) and wrapping integer arithmetic.
    fn ulp_step(p: Self::F, n: Self::F, scale: f32) -> Self::F;
}

/// The portable build: arrays the compiler may vectorise as it can.
#[derive(Clone, Copy)]
pub(super) struct Portable;

impl Simd for Portable {
    type F = [f32; LANES];
    type M = [bool; LANES];

    #[inline(always)]
    fn load(x: &[f32]) -> Self::F {
        std::array::from_fn(|i| x[i])
    }
    #[inline(always)]
    fn store(x: Self::F, out: &mut [f32]) {
        out[..LANES].copy_from_slice(&x);
    }
    #[inline(always)]
    fn splat(v: f32) -> Self::F {
        [v; LANES]
    }
    #[inline(always)]
    fn add(a: Self::F, b: Self::F) -> Self::F {
        std::array::from_fn(|i| a[i] + b[i])
    }
    #[inline(always)]
    fn sub(a: Self::F, b: Self::F) -> Self::F {
        std::array::from_fn(|i| a[i] - b[i])
    }
    #[inline(always)]
    fn mul(a: Self::F, b: Self::F) -> Self::F {
        std::array::from_fn(|i| a[i] * b[i])
    }
    #[inline(always)]
    fn div(a: Self::F, b: Self::F) -> Self::F {
        std::array::from_fn(|i| a[i] / b[i])
    }
    #[inline(always)]
    fn sqrt(a: Self::F) -> Self::F {
        std::array::from_fn(|i| a[i].sqrt())
    }
    #[inline(always)]
    fn min(a: Self::F, b: Self::F) -> Self::F {
        std::array::from_fn(|i| if a[i] < b[i] { a[i] } else { b[i] })
    }
    #[inline(always)]
    fn max(a: Self::F, b: Self::F) -> Self::F {
        std::array::from_fn(|i| if a[i] > b[i] { a[i] } else { b[i] })
    }
    #[inline(always)]
    fn abs(a: Self::F) -> Self::F {
        std::array::from_fn(|i| a[i].abs())
    }
    #[inline(always)]
    fn neg(a: Self::F) -> Self::F {
        std::array::from_fn(|i| -a[i])
    }
    #[inline(always)]
    fn lt(a: Self::F, b: Self::F) -> Self::M {
        std::array::from_fn(|i| a[i] < b[i])
    }
    #[inline(always)]
    fn le(a: Self::F, b: Self::F) -> Self::M {
        std::array::from_fn(|i| a[i] <= b[i])
    }
    #[inline(always)]
    fn eq(a: Self::F, b: Self::F) -> Self::M {
        std::array::from_fn(|i| a[i] == b[i])
    }
    #[inline(always)]
    fn and(a: Self::M, b: Self::M) -> Self::M {
        std::array::from_fn(|i| a[i] & b[i])
    }
    #[inline(always)]
    fn or(a: Self::M, b: Self::M) -> Self::M {
        std::array::from_fn(|i| a[i] | b[i])
    }
    #[inline(always)]
    fn not(a: Self::M) -> Self::M {
        std::array::from_fn(|i| !a[i])
    }
    #[inline(always)]
    fn select(m: Self::M, a: Self::F, b: Self::F) -> Self::F {
        std::array::from_fn(|i| if m[i] { a[i] } else { b[i] })
    }
    #[inline(always)]
    fn bits(m: Self::M) -> u8 {
        let mut b = 0u8;
        for (i, &x) in m.iter().enumerate() {
            b |= (x as u8) << i;
        }
        b
    }
    #[inline(always)]
    fn from_bits(b: u8) -> Self::M {
        std::array::from_fn(|i| b >> i & 1 == 1)
    }
    #[inline(always)]
    fn ulp_step(p: Self::F, n: Self::F, scale: f32) -> Self::F {
        std::array::from_fn(|i| {
            let of = (scale * n[i]) as i32;
            let bits = p[i].to_bits() as i32;
            f32::from_bits(if p[i] < 0.0 { bits.wrapping_sub(of) } else { bits.wrapping_add(of) } as u32)
        })
    }
}

/// AVX2 registers. Only for code compiled with AVX2 enabled on a CPU that has it: every
/// method is `#[inline(always)]` into such a function (see `walk::search_avx2`).
#[cfg(target_arch = "x86_64")]
#[derive(Clone, Copy)]
pub(super) struct Avx2;

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use std::arch::x86_64::*;

    use super::{Avx2, Simd, LANES};

    // SAFETY (every block below): `Avx2` is used only inside functions compiled with AVX2
    // enabled, which run only after `is_x86_feature_detected!("avx2")`; loads and stores
    // touch exactly the eight f32 of a slice whose length is checked first.
    impl Simd for Avx2 {
        type F = __m256;
        type M = __m256;

        #[inline(always)]
        fn load(x: &[f32]) -> __m256 {
            assert!(x.len() >= LANES);
            unsafe { _mm256_loadu_ps(x.as_ptr()) }
        }
        #[inline(always)]
        fn store(x: __m256, out: &mut [f32]) {
            assert!(out.len() >= LANES);
            unsafe { _mm256_storeu_ps(out.as_mut_ptr(), x) }
        }
        #[inline(always)]
        fn splat(v: f32) -> __m256 {
            unsafe { _mm256_set1_ps(v) }
        }
        #[inline(always)]
        fn add(a: __m256, b: __m256) -> __m256 {
            unsafe { _mm256_add_ps(a, b) }
        }
        #[inline(always)]
        fn sub(a: __m256, b: __m256) -> __m256 {
            unsafe { _mm256_sub_ps(a, b) }
        }
        #[inline(always)]
        fn mul(a: __m256, b: __m256) -> __m256 {
            unsafe { _mm256_mul_ps(a, b) }
        }
        #[inline(always)]
        fn div(a: __m256, b: __m256) -> __m256 {
            unsafe { _mm256_div_ps(a, b) }
        }
        #[inline(always)]
        fn sqrt(a: __m256) -> __m256 {
            unsafe { _mm256_sqrt_ps(a) }
        }
        #[inline(always)]
        fn min(a: __m256, b: __m256) -> __m256 {
            // vminps returns its second operand unless the first is strictly less.
            unsafe { _mm256_min_ps(a, b) }
        }
        #[inline(always)]
        fn max(a: __m256, b: __m256) -> __m256 {
            unsafe { _mm256_max_ps(a, b) }
        }
        #[inline(always)]
        fn abs(a: __m256) -> __m256 {
            unsafe { _mm256_andnot_ps(_mm256_set1_ps(-0.0), a) }
        }
        #[inline(always)]
        fn neg(a: __m256) -> __m256 {
            unsafe { _mm256_xor_ps(_mm256_set1_ps(-0.0), a) }
        }
        #[inline(always)]
        fn lt(a: __m256, b: __m256) -> __m256 {
            unsafe { _mm256_cmp_ps::<_CMP_LT_OQ>(a, b) }
        }
        #[inline(always)]
        fn le(a: __m256, b: __m256) -> __m256 {
            unsafe { _mm256_cmp_ps::<_CMP_LE_OQ>(a, b) }
        }
        #[inline(always)]
        fn eq(a: __m256, b: __m256) -> __m256 {
            unsafe { _mm256_cmp_ps::<_CMP_EQ_OQ>(a, b) }
        }
        #[inline(always)]
        fn and(a: __m256, b: __m256) -> __m256 {
            unsafe { _mm256_and_ps(a, b) }
        }
        #[inline(always)]
        fn or(a: __m256, b: __m256) -> __m256 {
            unsafe { _mm256_or_ps(a, b) }
        }
        #[inline(always)]
        fn not(a: __m256) -> __m256 {
            unsafe { _mm256_xor_ps(a, _mm256_castsi256_ps(_mm256_set1_epi32(-1))) }
        }
        #[inline(always)]
        fn select(m: __m256, a: __m256, b: __m256) -> __m256 {
            unsafe { _mm256_blendv_ps(b, a, m) }
        }
        #[inline(always)]
        fn bits(m: __m256) -> u8 {
            unsafe { _mm256_movemask_ps(m) as u8 }
        }
        #[inline(always)]
        fn from_bits(b: u8) -> __m256 {
            unsafe {
                let lane_bit = _mm256_setr_epi32(1, 2, 4, 8, 16, 32, 64, 128);
                let set = _mm256_and_si256(_mm256_set1_epi32(b as i32), lane_bit);
                _mm256_castsi256_ps(_mm256_cmpeq_epi32(set, lane_bit))
            }
        }
        #[inline(always)]
        fn ulp_step(p: __m256, n: __m256, scale: f32) -> __m256 {
            unsafe {
                let scaled = _mm256_mul_ps(_mm256_set1_ps(scale), n);
                // `vcvttps2dq` gives i32::MIN for NaN and out of range; Rust's cast gives 0
                // for NaN and i32::MAX at or above 2^31.
                let of = _mm256_cvttps_epi32(scaled);
                let ordered = _mm256_castps_si256(_mm256_cmp_ps::<_CMP_ORD_Q>(scaled, scaled));
                let of = _mm256_and_si256(of, ordered);
                let high = _mm256_castps_si256(_mm256_cmp_ps::<_CMP_GE_OQ>(scaled, _mm256_set1_ps(2147483648.0)));
                let of = _mm256_blendv_epi8(of, _mm256_set1_epi32(i32::MAX), high);
                let bits = _mm256_castps_si256(p);
                let negative = _mm256_castps_si256(_mm256_cmp_ps::<_CMP_LT_OQ>(p, _mm256_setzero_ps()));
                let moved = _mm256_blendv_epi8(_mm256_add_epi32(bits, of), _mm256_sub_epi32(bits, of), negative);
                _mm256_castsi256_ps(moved)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The ulp step on hard values (NaN, infinities, zeros of both signs, denormals, huge
    /// steps), lane for lane the scalar cast-and-add, on both builds.
    #[test]
    fn ulp_steps_are_the_scalar_steps() {
        let values = [
            0.0,
            -0.0,
            1.0,
            -1.0,
            0.5,
            -0.75,
            1e-40,
            -1e-40,
            f32::NAN,
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::MAX,
            -f32::MAX,
            3e9,
            -3e9,
            1e30,
        ];
        for &scale in &[256.0f32, 1.0] {
            for chunk_p in values.chunks(LANES) {
                for chunk_n in values.chunks(LANES) {
                    let (p, n): ([f32; LANES], [f32; LANES]) =
                        (std::array::from_fn(|i| chunk_p[i % chunk_p.len()]), std::array::from_fn(|i| chunk_n[i]));
                    let expected: [u32; LANES] = std::array::from_fn(|i| {
                        let of = (scale * n[i]) as i32;
                        let bits = p[i].to_bits() as i32;
                        (if p[i] < 0.0 { bits.wrapping_sub(of) } else { bits.wrapping_add(of) }) as u32
                    });
                    let portable = Portable::ulp_step(p, n, scale).map(f32::to_bits);
                    assert_eq!(portable, expected, "portable, p {p:?} n {n:?}");
                    #[cfg(target_arch = "x86_64")]
                    if crate::packet::simd_level() == crate::packet::SimdLevel::Avx2 {
                        // SAFETY: AVX2 was detected just above.
                        let avx2 = unsafe { avx2_step(&p, &n, scale) };
                        assert_eq!(avx2, expected, "AVX2, p {p:?} n {n:?}");
                    }
                }
            }
        }
    }

    /// # Safety
    /// The CPU must support AVX2.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn avx2_step(p: &[f32; LANES], n: &[f32; LANES], scale: f32) -> [u32; LANES] {
        let mut out = [0.0f32; LANES];
        Avx2::store(Avx2::ulp_step(Avx2::load(p), Avx2::load(n), scale), &mut out);
        out.map(f32::to_bits)
    }
}
