//! Which SIMD instruction set the hot kernels (noise, fused rollout + cost) run with, chosen at
//! run time.
//!
//! # Why `#[target_feature]` over plain lane loops
//!
//! The released binary is built for the x86-64 baseline (SSE2), so anything fixed at compile
//! time (`-C target-cpu`, the `wide` crate, whose types are picked by the build's target
//! features) would run SSE2 code on an AVX-512 machine. Instead each kernel is written once as
//! plain fixed-width lane loops (`[f32; 16]` arrays, no libm calls, branch-free selects,
//! unchecked but clamped costmap indices) and instantiated three times: inside a function
//! compiled with `#[target_feature(enable = "avx512f,...")]`, one with `"avx2,fma"`, and one at
//! the baseline. LLVM vectorises each with that instruction set (16-wide `zmm`, two 8-wide
//! `ymm`, or four 4-wide `xmm`, with hardware gathers for the costmap on AVX2 / AVX-512), and
//! [`SimdLevel::current`] picks one with `is_x86_feature_detected!`. This needs no dependency
//! and no hand-written intrinsics per instruction set.
//!
//! Rust never contracts `a * b + c` into a fused multiply-add by itself, and the kernels use
//! no `mul_add`, so every instantiation performs the same IEEE operations in the same order:
//! the three paths give bit-identical results (tests still compare them within a tolerance, so
//! that a later kernel may use FMA).
//!
//! `CUNIFORM_SIMD=avx512|avx2|scalar|reference` forces a path (read once per process); a level
//! the CPU lacks falls back to the best one it has. `reference` selects the unfused per-trajectory
//! path of the engine (the pre-SIMD code, kept as the reference).

use std::sync::OnceLock;

/// Taylor coefficients of sin x / x - 1 in x^2 to x^10 ([`sincos_small`] and the AVX2
/// kernels' `sincos`; one table so the two cannot drift apart).
pub const SIN_FULL: [f32; 5] = [
    -1.0 / 6.0,
    1.0 / 120.0,
    -1.0 / 5040.0,
    1.0 / 362_880.0,
    -1.0 / 39_916_800.0,
];

/// Taylor coefficients of cos x - 1 in x^2 to x^12, as [`SIN_FULL`].
pub const COS_FULL: [f32; 6] = [
    -0.5,
    1.0 / 24.0,
    -1.0 / 720.0,
    1.0 / 40_320.0,
    -1.0 / 3_628_800.0,
    1.0 / 479_001_600.0,
];

/// sin and cos for |x| <= pi/2 (Taylor to x^12; error < 6e-8 at the ends, ~1e-12 at 0.6):
/// no libm call, so it vectorises inside the lane kernels (the rollout's heading rotation and
/// the noise's Box-Muller angle).
#[inline(always)]
pub fn sincos_small(x: f32) -> (f32, f32) {
    let x2 = x * x;
    let s = x * (1.0 + x2 * horner(x2, &SIN_FULL));
    let c = 1.0 + x2 * horner(x2, &COS_FULL);
    (s, c)
}

/// Polynomial of Cephes `expf` in the reduced argument r, coefficients of r^2 .. r^7 over
/// r^2 (e^r = 1 + r + r^2 (p0 + p1 r + ...)): the fast path's exp, scalar and AVX2.
pub const EXP_POLY: [f32; 6] = [
    0.500_000_1,
    1.666_666_5e-1,
    4.166_579_6e-2,
    8.333_452e-3,
    1.398_199_9e-3,
    1.987_569_1e-4,
];

/// ln 2 split into a short high part and the rest (Cody-Waite), for exact argument reduction.
pub const LN2_HI: f32 = 0.693_359_4;
/// The rest of ln 2 after [`LN2_HI`].
pub const LN2_LO: f32 = -2.121_944_4e-4;

/// The largest |x| [`sincos_short`] is accurate for: there its dropped Taylor terms are below
/// 6e-8 (x^9 / 9! and x^10 / 10!), the accuracy of [`sincos_small`] at pi/2.
pub const SHORT_TRIG_MAX: f32 = 0.65;

/// Terms of [`SIN_FULL`] and [`COS_FULL`] the short series keeps (to x^7 and x^8).
pub const SHORT_TERMS: (usize, usize) = (3, 4);

/// `c[0] + x c[1] + x^2 c[2] + ...` by Horner's rule, highest coefficient first (the
/// polynomials of the lane kernels; a constant-length slice unrolls).
#[inline(always)]
pub fn horner(x: f32, c: &[f32]) -> f32 {
    let (&last, rest) = c.split_last().expect("a polynomial has a coefficient");
    rest.iter().rev().fold(last, |p, &k| p * x + k)
}

/// All ones where `b`, else zero: a select mask that vectorises on every baseline (SSE2 has
/// no blend instruction, and `if` on floats stays scalar there).
#[inline(always)]
pub fn lane_mask(b: bool) -> u32 {
    (b as u32).wrapping_neg()
}

/// `a` where `m` is all ones, else `b` (`m` from [`lane_mask`]): exactly the branch's value.
#[inline(always)]
pub fn lane_pick(m: u32, a: f32, b: f32) -> f32 {
    f32::from_bits((a.to_bits() & m) | (b.to_bits() & !m))
}

/// sin and cos for |x| <= [`SHORT_TRIG_MAX`] (Taylor to x^7 and x^8; error below 1e-7 there,
/// tested): the rollouts' angles when the vehicle's limits bound them (steering angles and
/// heading changes of one step are far below pi/2), four multiply-adds fewer than
/// [`sincos_small`].
#[inline(always)]
pub fn sincos_short(x: f32) -> (f32, f32) {
    let x2 = x * x;
    let s = horner(x2, &SIN_FULL[..SHORT_TERMS.0]) * x2 * x + x;
    let c = horner(x2, &COS_FULL[..SHORT_TERMS.1]) * x2 + 1.0;
    (s, c)
}

/// Lanes of the lane kernels (one AVX-512 vector of f32; the portable fast path uses 8).
pub const LANES: usize = 16;

/// An instruction set for the hot kernels.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "snake_case")]
pub enum SimdLevel {
    /// The engine's per-trajectory reference path (rollout, then `Cost::evaluate` per
    /// trajectory); noise as [`SimdLevel::Scalar`].
    Reference,
    /// The lane kernels at the build's baseline target (SSE2 on x86-64).
    Scalar,
    /// The lane kernels compiled for AVX2 + FMA.
    Avx2,
    /// The lane kernels compiled for AVX-512 (F, BW, DQ, VL).
    Avx512,
}

impl Default for SimdLevel {
    /// [`SimdLevel::current`].
    fn default() -> Self {
        Self::current()
    }
}

impl SimdLevel {
    /// Every level, slowest first.
    pub const ALL: [SimdLevel; 4] = [
        SimdLevel::Reference,
        SimdLevel::Scalar,
        SimdLevel::Avx2,
        SimdLevel::Avx512,
    ];

    /// The best level this CPU supports.
    pub fn detect() -> Self {
        #[cfg(target_arch = "x86_64")]
        {
            if is_x86_feature_detected!("avx512f")
                && is_x86_feature_detected!("avx512bw")
                && is_x86_feature_detected!("avx512dq")
                && is_x86_feature_detected!("avx512vl")
                && is_x86_feature_detected!("avx2")
                && is_x86_feature_detected!("fma")
            {
                return SimdLevel::Avx512;
            }
            if is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma") {
                return SimdLevel::Avx2;
            }
        }
        SimdLevel::Scalar
    }

    /// Whether this CPU can run `self`.
    pub fn supported(self) -> bool {
        self <= Self::detect()
    }

    /// `self` if supported, else the best supported level below it.
    pub fn or_supported(self) -> Self {
        self.min(Self::detect())
    }

    /// The fastest level on this CPU: the lane kernels with AVX2 or AVX-512, else the
    /// per-trajectory reference path (the lane kernels at the SSE2 baseline measured slower
    /// than it: 24 against 21 ns per sample-step).
    pub fn preferred() -> Self {
        match Self::detect() {
            SimdLevel::Scalar => SimdLevel::Reference,
            best => best,
        }
    }

    /// The level in use: `CUNIFORM_SIMD` if set (and supported), else
    /// [`SimdLevel::preferred`]. Read once per process.
    pub fn current() -> Self {
        static LEVEL: OnceLock<SimdLevel> = OnceLock::new();
        *LEVEL.get_or_init(|| {
            std::env::var("CUNIFORM_SIMD")
                .ok()
                .and_then(|v| Self::parse(&v))
                .unwrap_or_else(Self::preferred)
                .or_supported()
        })
    }

    /// Parse `avx512`, `avx2`, `scalar` or `reference` (`auto` gives `None`).
    pub fn parse(s: &str) -> Option<Self> {
        match s.trim().to_ascii_lowercase().as_str() {
            "avx512" | "avx-512" => Some(SimdLevel::Avx512),
            "avx2" => Some(SimdLevel::Avx2),
            "scalar" => Some(SimdLevel::Scalar),
            "reference" | "off" => Some(SimdLevel::Reference),
            _ => None,
        }
    }

    /// Short name (as [`SimdLevel::parse`] reads it).
    pub fn name(self) -> &'static str {
        match self {
            SimdLevel::Reference => "reference",
            SimdLevel::Scalar => "scalar",
            SimdLevel::Avx2 => "avx2",
            SimdLevel::Avx512 => "avx512",
        }
    }
}

/// Define `$name(level, args...)` that runs the `#[inline(always)]` body `$body(args...)`
/// compiled for `level`'s instruction set (see the module docs). Unsupported levels must not
/// be passed; [`SimdLevel::or_supported`] is applied inside, so they fall back safely.
#[macro_export]
#[doc(hidden)]
macro_rules! simd_dispatch {
    // `=> gather body`: `body::<HW>` with `HW = true` (AVX2 hardware gathers) on the AVX2
    // path only, see [`gather_f32`].
    ($(#[$m:meta])* $vis:vis fn $name:ident($($arg:ident : $ty:ty),* $(,)?) => gather $body:ident) => {
        $(#[$m])*
        #[allow(clippy::too_many_arguments)]
        $vis fn $name(level: $crate::simd::SimdLevel, $($arg: $ty),*) {
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f,avx512bw,avx512dq,avx512vl,avx2,fma")]
                #[allow(clippy::too_many_arguments)]
                unsafe fn avx512($($arg: $ty),*) {
                    $body::<false>($($arg),*)
                }
                #[target_feature(enable = "avx2,fma")]
                #[allow(clippy::too_many_arguments)]
                unsafe fn avx2($($arg: $ty),*) {
                    $body::<true>($($arg),*)
                }
                match level.or_supported() {
                    // SAFETY: `or_supported` returned a level whose features this CPU has.
                    $crate::simd::SimdLevel::Avx512 => return unsafe { avx512($($arg),*) },
                    // SAFETY: as above.
                    $crate::simd::SimdLevel::Avx2 => return unsafe { avx2($($arg),*) },
                    _ => {}
                }
            }
            let _ = level;
            $body::<false>($($arg),*)
        }
    };
    ($(#[$m:meta])* $vis:vis fn $name:ident($($arg:ident : $ty:ty),* $(,)?) => $body:path) => {
        $(#[$m])*
        #[allow(clippy::too_many_arguments)]
        $vis fn $name(level: $crate::simd::SimdLevel, $($arg: $ty),*) {
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f,avx512bw,avx512dq,avx512vl,avx2,fma")]
                #[allow(clippy::too_many_arguments)]
                unsafe fn avx512($($arg: $ty),*) {
                    $body($($arg),*)
                }
                #[target_feature(enable = "avx2,fma")]
                #[allow(clippy::too_many_arguments)]
                unsafe fn avx2($($arg: $ty),*) {
                    $body($($arg),*)
                }
                match level.or_supported() {
                    // SAFETY: `or_supported` returned a level whose features this CPU has.
                    $crate::simd::SimdLevel::Avx512 => return unsafe { avx512($($arg),*) },
                    // SAFETY: as above.
                    $crate::simd::SimdLevel::Avx2 => return unsafe { avx2($($arg),*) },
                    _ => {}
                }
            }
            let _ = level;
            $body($($arg),*)
        }
    };
}

/// `out[l] = table[idx[l]]` for `N` lanes (a multiple of 8 with `HW`). With `HW` the loads
/// use the AVX2 hardware gather (`vgatherdps`); LLVM emits gathers by itself for AVX-512 but,
/// without a CPU tuning that marks gathers fast, scalarises them for AVX2, so the AVX2 kernels
/// ask for them. `HW` must only be true inside a function compiled with AVX2 enabled.
///
/// # Safety
/// Every `idx[l]` must be `< table.len()` and `table.len() <= i32::MAX`; with `HW` the CPU must
/// support AVX2.
#[inline(always)]
pub unsafe fn gather_f32<const HW: bool, const N: usize>(
    table: &[f32],
    idx: &[u32; N],
    out: &mut [f32; N],
) {
    #[cfg(target_arch = "x86_64")]
    if HW {
        use std::arch::x86_64::{
            __m256i, _mm256_i32gather_ps, _mm256_loadu_si256, _mm256_storeu_ps,
        };
        const {
            assert!(
                N.is_multiple_of(8),
                "the hardware gather takes whole groups of 8 lanes"
            )
        };
        for h in 0..N / 8 {
            // SAFETY: the caller guarantees AVX2 and in-range indices; loads and stores stay
            // within the N-lane arrays (N a multiple of 8).
            unsafe {
                let vi = _mm256_loadu_si256(idx.as_ptr().add(8 * h) as *const __m256i);
                let v = _mm256_i32gather_ps::<4>(table.as_ptr(), vi);
                _mm256_storeu_ps(out.as_mut_ptr().add(8 * h), v);
            }
        }
        return;
    }
    for l in 0..N {
        // SAFETY: the caller guarantees idx[l] < table.len().
        out[l] = unsafe { *table.get_unchecked(idx[l] as usize) };
    }
}

/// Ask the CPU to start loading `data` into its caches (a hint: no effect on results, never a
/// fault). Bank candidates are gathered from random places of a bank of tens of MB, so each
/// one is a chain of cache misses; issuing the loads of the next few candidates while placing
/// the current one overlaps those misses (and the bank draw's swap targets, one element at a
/// time). No-op off x86-64.
#[inline]
pub fn prefetch<T>(data: &[T]) {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::{_mm_prefetch, _MM_HINT_T0};
        // One hint per 64-byte line.
        for line in data.chunks((64 / std::mem::size_of::<T>().max(1)).max(1)) {
            // SAFETY: prefetching is a hint that never faults, whatever the address; the
            // pointer comes from a live slice anyway.
            #[allow(unused_unsafe)]
            unsafe {
                _mm_prefetch::<_MM_HINT_T0>(line.as_ptr().cast());
            }
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let _ = data;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parse_names_and_fallback() {
        for l in SimdLevel::ALL {
            assert_eq!(SimdLevel::parse(l.name()), Some(l));
            assert!(l.or_supported().supported());
        }
        assert_eq!(SimdLevel::parse("auto"), None);
        assert!(SimdLevel::current().supported());
        assert!(SimdLevel::Scalar.supported());
    }
}
