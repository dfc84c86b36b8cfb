//! The AVX2 + FMA fast path of the MPPI step: counter-based normals (Philox4x32-10, or ARS-7
//! on the CPU's AES instructions) with a vectorised Box-Muller transform, clamped controls, the rollout of every vehicle model and the paper's J fused in
//! one pass over groups of eight samples, and vectorised softmax weights and update.
//!
//! # Why hand-written `std::arch` intrinsics
//!
//! The lane kernels of [`super::rollout`] are plain `[f32; 16]` loops that LLVM vectorises
//! under each `#[target_feature]` level; they are bit-identical to the reference path but
//! spend much of their time moving lanes through memory (transposing controls in, states
//! out, 16-wide arrays that AVX2 splits in two). Here each group of eight samples lives in
//! `__m256` registers from the noise to the cost: each group's normals are read eight rows at
//! a time and transposed in registers (a hardware gather per entry cost 7 % of the step on
//! Zen 3, whose `vgatherdps` is slow), the costmap is read with a masked hardware gather (its
//! cells are random places, and eight scalar loads measured no faster), and the weighted
//! update runs over lane-major deviations. Each group runs in two passes: first the
//! state-independent terms of every step (controls, deviations, heading change and its sine
//! and cosine: the long trigonometric chains, free to overlap), then the short state
//! recurrence with J. The sample states are not written by the step (nothing in it reads
//! them); [`replay_states`] rebuilds them from the noise, with the same arithmetic, when a
//! figure or a caller asks (`Controller::samples`). Functions are compiled with `#[target_feature(enable =
//! "avx2,fma")]` and only entered after `is_x86_feature_detected!` (see [`available`]), so the
//! default-target release binary uses them on any AVX2 machine (AVX-512 machines run this
//! AVX2 kernel too). No crate offers runtime-dispatched f32x8 with gathers, which is why this
//! is written by hand.
//!
//! # Results
//!
//! The path uses FMA, so it is not bit-identical to the reference: it is the same to a
//! stated tolerance (tests: normals within 2e-6 relative, states within 1e-4, costs within
//! 1e-4 relative with the same collision flags, the command within 1e-4 rad of its generator's
//! reference path). It is deterministic: the same seed gives the same command on every run and
//! for every thread count (each block of [`SAMPLE_BLOCK`] samples depends only on its index).
//! It runs only when `mppi.noise_rng` is `"philox"` or `"ars"` (opt-in), the noise is Gaussian, the control
//! cost is off, the cost is J ([`crate::cost::Cost::lanes`]) and the SIMD level is not the
//! per-trajectory reference ([`runs`]); the default (xoshiro) path and the committed
//! experiment results are unchanged. On CPUs without AVX2 + FMA (and at a forced `scalar`
//! level) the same passes run as portable lane loops (`portable`, vectorised for the build's
//! baseline: SSE2, NEON), the same to a tolerance.

use super::rollout::{RolloutModel, Rollouts, SAMPLE_BLOCK};
use crate::cost::{Eval, PathCost};
use crate::dynamics::State;
use crate::sampler::noise::CounterRng;
use crate::sampler::TrajectoryBank;
use crate::simd::SimdLevel;

mod batch;
pub mod packed;
mod portable;

#[cfg(target_arch = "x86_64")]
use batch::{model_code, short_trig, with_lane_model};
pub use batch::{FastBatch, GROUP};
pub use packed::PackedBank;

/// Whether the fast path runs at `level`: at every level but the per-trajectory reference,
/// with the AVX2 + FMA kernels where [`available`] and the portable ones otherwise.
pub fn runs(level: SimdLevel) -> bool {
    level != SimdLevel::Reference
}

/// Whether the fast path's AVX2 + FMA kernels run on this CPU at `level` (AVX2 + FMA detected
/// and the level is AVX2 or better).
pub fn available(level: SimdLevel) -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        level >= SimdLevel::Avx2
            && std::arch::is_x86_feature_detected!("avx2")
            && std::arch::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let _ = level;
        false
    }
}

/// Fill `out` with the same unit normals as [`crate::sampler::noise::philox_normals`] (same
/// Philox words; the Box-Muller transform uses FMA, so values agree to about 1e-6 relative).
///
/// # Panics
/// If AVX2 + FMA are not available (check [`available`]).
// Off x86-64 the arguments are unused: the function only panics there.
#[cfg_attr(not(target_arch = "x86_64"), allow(unused_variables))]
pub fn philox_normals_fast(seed: u64, block: u64, stream: u32, out: &mut [f32]) {
    assert!(
        available(SimdLevel::Avx2),
        "philox_normals_fast needs AVX2 + FMA"
    );
    assert!(out.len() <= 4 * u32::MAX as usize);
    #[cfg(target_arch = "x86_64")]
    // SAFETY: AVX2 and FMA were detected above.
    unsafe {
        avx2::philox_fill([seed as u32, (seed >> 32) as u32], block, stream, out)
    }
}

/// Whether the fast path draws ARS with its own AES kernels on this CPU at `level` (AVX2, FMA
/// and AES; else ARS comes from the reference [`crate::sampler::noise::ars_rows`]).
pub fn ars_available(level: SimdLevel) -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        available(level) && std::arch::is_x86_feature_detected!("aes")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let _ = level;
        false
    }
}

/// Fill `out` (samples of `row` entries, sample-major) with the same unit normals as
/// [`crate::sampler::noise::counter_normals`] with ARS, from the fused rollout's AES kernel
/// (values agree to about 1e-6 relative: FMA).
///
/// # Panics
/// If [`ars_available`] is false at the AVX2 level, or `out.len()` is not a multiple of `row`.
#[cfg_attr(not(target_arch = "x86_64"), allow(unused_variables))]
pub fn ars_normals_fast(seed: u64, block: u64, stream: u32, row: usize, out: &mut [f32]) {
    assert!(
        ars_available(SimdLevel::Avx2),
        "ars_normals_fast needs AVX2, FMA and AES"
    );
    #[cfg(target_arch = "x86_64")]
    // SAFETY: AVX2, FMA and AES were detected above.
    unsafe {
        avx2::ars_rows_fast(
            crate::sampler::noise::ars_key(seed),
            block,
            stream,
            row,
            out,
        )
    }
}

/// The unit normals a fast batch used (`k` samples of `row` entries, sample-major, blocks of
/// [`SAMPLE_BLOCK`]), drawn again from `gen` and the batch's `seed`: what [`replay_states`]
/// needs when the fused rollout drew ARS per group and wrote no noise buffer.
pub fn redraw_normals(gen: CounterRng, seed: u64, k: usize, row: usize) -> Vec<f32> {
    let mut z = vec![0f32; k * row];
    if row == 0 {
        return z;
    }
    for (b, chunk) in z.chunks_mut(SAMPLE_BLOCK * row).enumerate() {
        crate::sampler::noise::counter_normals(
            gen,
            SimdLevel::Scalar,
            seed,
            b as u64,
            0,
            row,
            chunk,
        );
    }
    z
}

/// Whether a fast batch with generator `gen` at `level` draws its noise inside the rollout
/// (ARS, with the AES kernels or on the portable path) and so leaves the noise buffer
/// unwritten.
pub fn noise_fused(gen: CounterRng, level: SimdLevel) -> bool {
    gen == CounterRng::Ars && runs(level) && (ars_available(level) || !available(level))
}

/// Run one batch of the fast path on `r`: unit normals into its noise buffer (not scaled by
/// the std; left unwritten when ARS is drawn inside the rollout, see [`noise_fused`] and
/// [`redraw_normals`]), the fused rollout + J into its evaluations, and the lane-major
/// deviations the update reads into `dev`. Neither its controls nor its states are written:
/// the step does not need them, and [`replay_states`] rebuilds the states from the noise when
/// they are asked for (writing 5 x (T + 1) floats per sample from the hot loop cost about a
/// seventh of the rollout, and evicted the costmap from the cache).
///
/// # Panics
/// If `p` does not match `r`'s shape.
pub fn run(r: &mut Rollouts, p: &FastBatch<'_>, dev: &mut Vec<f32>) {
    assert_eq!(p.steps, r.steps());
    assert_eq!(r.dims(), p.model.dims());
    r.run_lane_major(GROUP, dev, &|b, z, d, e| run_block(p, b, z, d, e));
}

/// One block: the unit normals into `z` (`n * T * dims`, sample-major; with ARS on the AES
/// kernels they are drawn per group inside the rollout instead, and `z` is not written), then
/// the fused rollout + J of its `n` samples; writes `dev` (lane-major deviations used by the update,
/// `ceil(n / 8) * T * dims * 8`) and `evals`. Returns the ns spent in the noise.
///
/// # Panics
/// If a buffer is too small.
// On x86-64 the AVX2 block returns early; elsewhere the portable one always runs.
#[cfg_attr(target_arch = "x86_64", allow(clippy::needless_return))]
pub fn run_block(
    p: &FastBatch<'_>,
    block: usize,
    z: &mut [f32],
    dev: &mut [f32],
    evals: &mut [Eval],
) -> u64 {
    let n = evals.len();
    let dims = p.model.dims();
    let row = p.steps * dims;
    assert!(n <= SAMPLE_BLOCK && n > 0);
    assert!(z.len() >= n * row);
    assert!(dev.len() >= n.div_ceil(GROUP) * row * GROUP && p.uf.len() >= row);
    // Gather offsets are i32 and scaled by 4 bytes.
    assert!(SAMPLE_BLOCK * row < (i32::MAX / 4) as usize);
    let zero = p.zero_first && block == 0;
    let t0 = std::time::Instant::now();
    if !available(p.level) {
        let keys;
        let normals = if noise_fused(p.rng, p.level) {
            // ARS drawn per group in the rollout's lane layout (no sample-major buffer).
            keys = crate::sampler::noise::ars_round_keys(
                crate::sampler::noise::ars_key(p.seed),
                crate::sampler::noise::ARS_ROUNDS,
            );
            portable::Normals::Ars(&keys, block as u64)
        } else {
            crate::sampler::noise::counter_normals(
                p.rng,
                SimdLevel::Scalar,
                p.seed,
                block as u64,
                0,
                row,
                &mut z[..n * row],
            );
            portable::Normals::Buffer(&z[..n * row])
        };
        let noise_ns = t0.elapsed().as_nanos() as u64;
        portable::rollout_block(p, zero, normals, dev, evals);
        return noise_ns;
    }
    #[cfg(target_arch = "x86_64")]
    {
        let keys = noise_fused(p.rng, p.level).then(|| {
            // SAFETY: AVX2 was detected (`available`).
            unsafe { avx2::ArsKeys::new(crate::sampler::noise::ars_key(p.seed)) }
        });
        let normals = if let Some(keys) = &keys {
            // ARS is drawn per group inside the rollout: no noise buffer, no transpose (its
            // time is part of the rollout's).
            avx2::Normals::Ars {
                keys,
                words: [block as u32, (block >> 32) as u32, 0],
                vaes: std::arch::is_x86_feature_detected!("vaes"),
            }
        } else {
            match p.rng {
                CounterRng::Philox => {
                    // SAFETY: AVX2 and FMA were detected (`available`); the sizes were checked.
                    unsafe {
                        let key = [p.seed as u32, (p.seed >> 32) as u32];
                        avx2::philox_fill(key, block as u64, 0, &mut z[..n * row]);
                    }
                }
                CounterRng::Ars => crate::sampler::noise::counter_normals(
                    p.rng,
                    SimdLevel::Avx2,
                    p.seed,
                    block as u64,
                    0,
                    row,
                    &mut z[..n * row],
                ),
            }
            avx2::Normals::Buffer(z)
        };
        let noise_ns = t0.elapsed().as_nanos() as u64;
        // SAFETY: as above.
        unsafe {
            with_lane_model!(
                model_code(&p.model.vehicle),
                short_trig(p.model),
                avx2::rollout_block(p, zero, &normals, dev, evals)
            )
        }
        return noise_ns;
    }
    #[cfg(not(target_arch = "x86_64"))]
    unreachable!("the AVX2 kernels are only available on x86-64");
}

/// The states of the samples of a fast batch (what [`run`] leaves unwritten), rebuilt from
/// their unit normals `z` (its rollouts' noise buffer, sample-major) with the same
/// arithmetic as the batch: `uf` is the nominal the batch sampled around, `sigma` the noise
/// std of each control entry and `zero_first` whether sample 0 was noise-free. Fills every
/// trajectory of `states` (its horizon is the batch's). `level` is the batch's.
///
/// # Panics
/// If `z` or `uf` is shorter than `states` needs.
#[allow(clippy::too_many_arguments)]
pub fn replay_states(
    level: SimdLevel,
    model: &RolloutModel,
    x0: State,
    uf: &[f32],
    sigma: [f32; 2],
    zero_first: bool,
    z: &[f32],
    states: &mut crate::trajectory::TrajBuffer,
) {
    let (n, t_n) = (states.len(), states.steps());
    let row = t_n * model.dims();
    assert!(
        z.len() >= n * row && uf.len() >= row,
        "replay_states: short input"
    );
    assert!(n * row < (i32::MAX / 4) as usize);
    if n == 0 {
        return;
    }
    if !available(level) {
        portable::replay(model, x0, uf, sigma, zero_first, z, t_n, states.data_mut());
        return;
    }
    #[cfg(target_arch = "x86_64")]
    // SAFETY: AVX2 and FMA were detected (`available`); the sizes were checked.
    unsafe {
        avx2::replay(model, x0, uf, sigma, zero_first, z, t_n, states.data_mut())
    }
}

/// The trajectories [`score_candidates`] reads: the bank's own f32 rows, or its packed copy
/// (see [`packed`] for why and how close).
#[derive(Debug, Clone, Copy)]
pub enum CandidateRows<'a> {
    /// The bank's f32 rows.
    Bank(&'a TrajectoryBank),
    /// The bank's packed 16-bit rows.
    Packed(&'a PackedBank),
}

impl CandidateRows<'_> {
    /// Trajectories.
    pub fn len(&self) -> usize {
        match self {
            Self::Bank(b) => b.len(),
            Self::Packed(p) => p.len(),
        }
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Steps of each trajectory.
    pub fn steps(&self) -> usize {
        match self {
            Self::Bank(b) => b.steps(),
            Self::Packed(p) => p.steps(),
        }
    }
}

/// Score bank trajectories `idx` placed at `pose`, over their first `steps` steps, with the
/// fast path's J: the candidate scoring of CU-MPPI when the fast path is on. From the bank's
/// rows it is the same to a tolerance as placing them (`TrajectoryBank::place`) and
/// [`super::rollout::cost_lanes_block`] (FMA in the placement and in J); from the packed rows,
/// bit for bit the same kernel on their dequantised values.
///
/// # Panics
/// If AVX2 + FMA are not available, or an index or `steps` is out of the rows' range.
#[cfg_attr(not(target_arch = "x86_64"), allow(unused_variables))]
pub fn score_candidates(
    cost: &PathCost<'_>,
    rows: CandidateRows<'_>,
    idx: &[usize],
    pose: &State,
    steps: usize,
    evals: &mut [Eval],
) {
    assert!(available(SimdLevel::Avx2), "the fast path needs AVX2 + FMA");
    assert!(steps <= rows.steps() && evals.len() <= idx.len());
    assert!(idx.iter().all(|&i| i < rows.len()));
    #[cfg(target_arch = "x86_64")]
    // SAFETY: AVX2 and FMA were detected above; the ranges were checked.
    unsafe {
        match rows {
            CandidateRows::Bank(bank) => {
                let r = avx2::BankRows {
                    local: bank.local_states(),
                    bank_steps: bank.steps(),
                };
                avx2::score_rows(cost, &r, idx, *pose, steps, evals)
            }
            CandidateRows::Packed(p) => {
                let r = avx2::PackedRows {
                    data: p.data(),
                    cw: p.channel_stride(),
                    units: p.units(),
                };
                avx2::score_rows(cost, &r, idx, *pose, steps, evals)
            }
        }
    }
}

/// Softmax weights of `evals` (temperature `lambda`, f32, vectorised) and the update
/// `acc[j] = sum_k w_k dev[k][j]` over the lane-major deviations of [`run_block`]
/// (`dev[((k / 8) * row + j) * 8 + k % 8]`). Weights whose un-normalised value is below 1e-12
/// are 0 (the reference path skips normalised weights below 1e-12). `costs` is scratch.
/// Returns `(min cost, effective sample size)`, or `None` when no cost is finite (the caller
/// falls back to the reference update).
///
/// # Panics
/// If `dev` is too short.
pub fn weights_update(
    level: SimdLevel,
    evals: &[Eval],
    lambda: f64,
    row: usize,
    dev: &[f32],
    costs: &mut Vec<f32>,
    acc: &mut [f64],
) -> Option<(f64, f64)> {
    let k = evals.len();
    let groups = k.div_ceil(GROUP);
    assert!(dev.len() >= groups * row * GROUP && acc.len() >= row);
    costs.clear();
    costs.extend(evals.iter().map(|e| e.cost));
    costs.resize(groups * GROUP, f32::INFINITY);
    let inv_lambda = (1.0 / lambda) as f32;
    if !available(level) {
        return portable::weights_update(costs, inv_lambda, row, dev, acc);
    }
    #[cfg(target_arch = "x86_64")]
    // SAFETY: AVX2 and FMA were detected (`available`); sizes checked.
    unsafe {
        avx2::weights_update(costs, inv_lambda, row, dev, acc)
    }
    #[cfg(not(target_arch = "x86_64"))]
    unreachable!("available() is false off x86-64")
}

/// Vector math and kernels, compiled for AVX2 + FMA.
#[cfg(target_arch = "x86_64")]
#[allow(clippy::too_many_arguments)]
pub mod avx2 {
    use super::batch::{with_lane_model, DriveConsts};
    use super::{FastBatch, GROUP};
    use crate::control::rollout::RolloutModel;
    use crate::cost::{Eval, PathCost};
    use crate::dynamics::State;
    use crate::sampler::noise::ARS_ROUNDS;
    use std::arch::x86_64::*;

    /// A vector of eight f32.
    pub type F = __m256;
    type I = __m256i;

    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn set(v: f32) -> F {
        _mm256_set1_ps(v)
    }

    /// [`crate::simd::horner`] with FMA, over eight lanes.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn horner(x: F, c: &[f32]) -> F {
        let (&last, rest) = c.split_last().expect("a polynomial has a coefficient");
        rest.iter()
            .rev()
            .fold(set(last), |p, &k| _mm256_fmadd_ps(p, x, set(k)))
    }

    /// sin and cos for |x| <= pi/2: the Taylor series of [`crate::simd::sincos_small`]
    /// evaluated with FMA (max error about 1e-7 against libm over [-pi/2, pi/2], tested).
    ///
    /// # Safety
    /// The CPU must have AVX2 and FMA ([`super::available`]).
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    pub fn sincos(x: F) -> (F, F) {
        // SAFETY: AVX2 + FMA are enabled here.
        let ([s], [c]) = unsafe { sincos_n([x]) };
        (s, c)
    }

    /// [`horner`] over `N` vectors, one coefficient for all of them before the next (so the
    /// `N` chains interleave).
    ///
    /// # Safety
    /// The CPU must have AVX2 and FMA ([`super::available`]).
    #[inline(always)]
    #[allow(clippy::needless_range_loop)] // one stage over all N vectors at a time, by design
    unsafe fn horner_n<const N: usize>(x: &[F; N], c: &[f32]) -> [F; N] {
        let (&last, rest) = c.split_last().expect("a polynomial has a coefficient");
        // SAFETY: AVX2 + FMA (the caller's contract).
        unsafe {
            let mut p = [_mm256_set1_ps(last); N];
            for &k in rest.iter().rev() {
                for q in 0..N {
                    p[q] = _mm256_fmadd_ps(p[q], x[q], _mm256_set1_ps(k));
                }
            }
            p
        }
    }

    /// [`sincos`] of `N` vectors, each stage over all of them (see [`horner_n`]).
    ///
    /// # Safety
    /// The CPU must have AVX2 and FMA ([`super::available`]).
    #[inline(always)]
    #[allow(clippy::needless_range_loop)] // one stage over all N vectors at a time, by design
    unsafe fn sincos_n<const N: usize>(x: [F; N]) -> ([F; N], [F; N]) {
        use crate::simd::{COS_FULL, SIN_FULL};
        // SAFETY: AVX2 + FMA (the caller's contract).
        unsafe {
            let x2 = x.map(|v| _mm256_mul_ps(v, v));
            let ps = horner_n(&x2, &SIN_FULL);
            let pc = horner_n(&x2, &COS_FULL);
            let (mut s, mut c) = (x2, x2);
            for q in 0..N {
                s[q] = _mm256_fmadd_ps(_mm256_mul_ps(ps[q], x2[q]), x[q], x[q]);
                c[q] = _mm256_fmadd_ps(pc[q], x2[q], _mm256_set1_ps(1.0));
            }
            (s, c)
        }
    }

    /// sin and cos for |x| <= [`crate::simd::SHORT_TRIG_MAX`]: the shorter Taylor series of
    /// [`crate::simd::sincos_short`] with FMA.
    ///
    /// # Safety
    /// The CPU must have AVX2 and FMA ([`super::available`]).
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    pub fn sincos_short(x: F) -> (F, F) {
        use crate::simd::{COS_FULL, SHORT_TERMS, SIN_FULL};
        let x2 = _mm256_mul_ps(x, x);
        let ps = horner(x2, &SIN_FULL[..SHORT_TERMS.0]);
        let s = _mm256_fmadd_ps(_mm256_mul_ps(ps, x2), x, x);
        let c = _mm256_fmadd_ps(horner(x2, &COS_FULL[..SHORT_TERMS.1]), x2, set(1.0));
        (s, c)
    }

    /// sin and cos of the rollout's angles: [`sincos_short`] when `S` (the batch's angles are
    /// bounded by [`crate::simd::SHORT_TRIG_MAX`], see `batch::short_trig`), else
    /// [`sincos`].
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn sincos_step<const S: bool>(x: F) -> (F, F) {
        if S {
            sincos_short(x)
        } else {
            sincos(x)
        }
    }

    /// Natural log of positive normal f32 ([`crate::sampler::noise::ln_f32`] with FMA).
    ///
    /// # Safety
    /// The CPU must have AVX2 and FMA ([`super::available`]).
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    pub fn ln(x: F) -> F {
        // SAFETY: AVX2 + FMA are enabled here.
        unsafe { ln_n([x])[0] }
    }

    /// [`ln`] of `N` vectors, each stage over all of them (see [`horner_n`]).
    ///
    /// # Safety
    /// The CPU must have AVX2 and FMA ([`super::available`]).
    #[inline(always)]
    #[allow(clippy::needless_range_loop)] // one stage over all N vectors at a time, by design
    unsafe fn ln_n<const N: usize>(x: [F; N]) -> [F; N] {
        use crate::sampler::noise::LN_POLY;
        use crate::simd::{LN2_HI, LN2_LO};
        // SAFETY: AVX2 + FMA (the caller's contract).
        unsafe {
            let (mut m, mut ef) = (x, x);
            for q in 0..N {
                let bits = _mm256_castps_si256(x[q]);
                // x > 0, so its sign bit is clear and the exponent needs no mask.
                let e = _mm256_sub_epi32(_mm256_srli_epi32(bits, 23), _mm256_set1_epi32(126));
                let m0 = _mm256_castsi256_ps(_mm256_or_si256(
                    _mm256_and_si256(bits, _mm256_set1_epi32(0x007f_ffff)),
                    _mm256_set1_epi32(0x3f00_0000),
                ));
                let small = _mm256_cmp_ps::<_CMP_LT_OQ>(
                    m0,
                    _mm256_set1_ps(std::f32::consts::FRAC_1_SQRT_2),
                );
                // e -= small (the mask is -1 where small).
                ef[q] = _mm256_cvtepi32_ps(_mm256_add_epi32(e, _mm256_castps_si256(small)));
                m[q] = _mm256_sub_ps(
                    _mm256_add_ps(m0, _mm256_and_ps(small, m0)),
                    _mm256_set1_ps(1.0),
                );
            }
            let poly = horner_n(&m, &LN_POLY);
            let mut out = x;
            for q in 0..N {
                let z = _mm256_mul_ps(m[q], m[q]);
                let y = _mm256_mul_ps(_mm256_mul_ps(poly[q], m[q]), z);
                let y = _mm256_fmadd_ps(_mm256_set1_ps(LN2_LO), ef[q], y);
                let y = _mm256_fmadd_ps(_mm256_set1_ps(-0.5), z, y);
                out[q] = _mm256_fmadd_ps(_mm256_set1_ps(LN2_HI), ef[q], _mm256_add_ps(m[q], y));
            }
            out
        }
    }

    /// e^x for x <= 0 (Cephes `expf`: 2^n split and a degree-5 polynomial; about 2e-7
    /// relative, tested); x below -87 gives 0.
    ///
    /// # Safety
    /// The CPU must have AVX2 and FMA ([`super::available`]).
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    pub fn exp_neg(x: F) -> F {
        let under = _mm256_cmp_ps::<_CMP_LT_OQ>(x, set(-87.0));
        let xc = _mm256_max_ps(x, set(-87.0));
        let n = _mm256_round_ps::<{ _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC }>(
            _mm256_mul_ps(xc, set(std::f32::consts::LOG2_E)),
        );
        use crate::simd::{EXP_POLY, LN2_HI, LN2_LO};
        let r = _mm256_fnmadd_ps(n, set(LN2_HI), xc);
        let r = _mm256_fnmadd_ps(n, set(LN2_LO), r);
        let p = horner(r, &EXP_POLY);
        let r2 = _mm256_mul_ps(r, r);
        let y = _mm256_add_ps(_mm256_fmadd_ps(p, r2, r), set(1.0));
        let pow = _mm256_slli_epi32(
            _mm256_add_epi32(_mm256_cvtps_epi32(n), _mm256_set1_epi32(127)),
            23,
        );
        let v = _mm256_mul_ps(y, _mm256_castsi256_ps(pow));
        _mm256_andnot_ps(under, v)
    }

    /// 32 x 32 -> 64-bit products of eight lanes by `m`: (high words, low words).
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn mulhilo(a: I, m: I) -> (I, I) {
        let even = _mm256_mul_epu32(a, m);
        let odd = _mm256_mul_epu32(_mm256_srli_epi64(a, 32), m);
        // The low words are one multiply (vpmulld is a single fast op on Zen 3), not a shift
        // and blend of the two widening products.
        let lo = _mm256_mullo_epi32(a, m);
        let hi = _mm256_blend_epi32::<0b1010_1010>(_mm256_srli_epi64(even, 32), odd);
        (hi, lo)
    }

    /// One Philox4x32 round `r` of eight counters (multipliers `m`, broadcast).
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn philox_round(c: [I; 4], m: (I, I), keys: &PhiloxKeys, r: usize) -> [I; 4] {
        let (h0, l0) = mulhilo(c[0], m.0);
        let (h1, l1) = mulhilo(c[2], m.1);
        [
            _mm256_xor_si256(_mm256_xor_si256(h1, c[1]), keys.0[r]),
            l1,
            _mm256_xor_si256(_mm256_xor_si256(h0, c[3]), keys.1[r]),
            l0,
        ]
    }

    /// The Philox4x32 multipliers and the counters of eight lanes (word 0 `c0`, the others
    /// broadcast).
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn philox_start(c0: I, c1: u32, c2: u32, c3: u32) -> ((I, I), [I; 4]) {
        let m = (
            _mm256_set1_epi32(0xD251_1F53u32 as i32),
            _mm256_set1_epi32(0xCD9E_8D57u32 as i32),
        );
        let c = [
            c0,
            _mm256_set1_epi32(c1 as i32),
            _mm256_set1_epi32(c2 as i32),
            _mm256_set1_epi32(c3 as i32),
        ];
        (m, c)
    }

    /// Philox4x32-10 of eight counters (word 0 varies per lane), the other words and the key
    /// broadcast: the same words as [`crate::sampler::noise::philox4x32`].
    ///
    /// # Safety
    /// The CPU must have AVX2 and FMA ([`super::available`]).
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    pub fn philox8(c0: I, c1: u32, c2: u32, c3: u32, keys: &PhiloxKeys) -> [I; 4] {
        let (m, mut c) = philox_start(c0, c1, c2, c3);
        for r in 0..10 {
            c = philox_round(c, m, keys, r);
        }
        c
    }

    /// [`philox8`] of two sets of eight counters (word 0 `a` and `b`), their rounds
    /// interleaved: one Philox chain is ten dependent multiply rounds, so two in flight
    /// keep the multipliers busy.
    ///
    /// # Safety
    /// The CPU must have AVX2 and FMA ([`super::available`]).
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    pub fn philox8x2(a: I, b: I, c1: u32, c2: u32, c3: u32, keys: &PhiloxKeys) -> ([I; 4], [I; 4]) {
        let (m, mut c) = philox_start(a, c1, c2, c3);
        let (_, mut d) = philox_start(b, c1, c2, c3);
        for r in 0..10 {
            c = philox_round(c, m, keys, r);
            d = philox_round(d, m, keys, r);
        }
        (c, d)
    }

    /// The ten round keys of Philox4x32-10, broadcast.
    pub struct PhiloxKeys([I; 10], [I; 10]);

    impl PhiloxKeys {
        /// The round keys of `key`.
        ///
        /// # Safety
        /// The CPU must have AVX2 and FMA ([`super::available`]).
        #[inline]
        #[target_feature(enable = "avx2,fma")]
        pub fn new(key: [u32; 2]) -> Self {
            let mut a = [_mm256_setzero_si256(); 10];
            let mut b = [_mm256_setzero_si256(); 10];
            let (mut k0, mut k1) = (key[0], key[1]);
            for r in 0..10 {
                if r > 0 {
                    k0 = k0.wrapping_add(0x9E37_79B9);
                    k1 = k1.wrapping_add(0xBB67_AE85);
                }
                a[r] = _mm256_set1_epi32(k0 as i32);
                b[r] = _mm256_set1_epi32(k1 as i32);
            }
            Self(a, b)
        }
    }

    /// Box-Muller of two word vectors, as [`crate::sampler::noise::box_muller`].
    ///
    /// # Safety
    /// The CPU must have AVX2 and FMA ([`super::available`]).
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    pub fn box_muller(a: I, b: I) -> (F, F) {
        // SAFETY: AVX2 + FMA are enabled here.
        let ([c], [s]) = unsafe { box_muller_n([a], [b]) };
        (c, s)
    }

    /// [`box_muller`] of `N` independent vector pairs at once, each stage ([`ln_n`], the
    /// square root, [`sincos_n`]) over all `N` pairs before the next, so that their long
    /// dependency chains interleave in the instruction stream instead of waiting on one
    /// another (in `perf`, one pair at a time stalled on its square root; four at a time made
    /// the ARS step 0.95x; calling the one-vector `ln` and `sincos` per pair instead of the
    /// stage-wise forms was 1.024x slower).
    ///
    /// # Safety
    /// The CPU must have AVX2 and FMA ([`super::available`]).
    #[inline(always)]
    #[allow(clippy::needless_range_loop)] // one stage over all N pairs at a time, by design
    unsafe fn box_muller_n<const N: usize>(a: [I; N], b: [I; N]) -> ([F; N], [F; N]) {
        // SAFETY: AVX2 + FMA (the caller's contract) for every intrinsic below.
        unsafe {
            let zero = _mm256_setzero_ps();
            let (mut u1, mut phi) = ([zero; N], [zero; N]);
            for q in 0..N {
                // (c + 0.5) 2^-31 as one FMA: scaling by a power of two is exact, so this
                // rounds exactly as an add and a multiply would.
                u1[q] = _mm256_fmadd_ps(
                    _mm256_cvtepi32_ps(_mm256_srli_epi32(a[q], 1)),
                    _mm256_set1_ps(1.0 / 2_147_483_648.0),
                    _mm256_set1_ps(0.5 / 2_147_483_648.0),
                );
                // c 2^-24 - 0.5 is exact (c < 2^24), so one FMA gives the same value.
                phi[q] = _mm256_mul_ps(
                    _mm256_fmadd_ps(
                        _mm256_cvtepi32_ps(_mm256_srli_epi32(b[q], 8)),
                        _mm256_set1_ps(1.0 / 16_777_216.0),
                        _mm256_set1_ps(-0.5),
                    ),
                    _mm256_set1_ps(std::f32::consts::PI),
                );
            }
            let lnu = ln_n(u1);
            let (s, c) = sincos_n(phi);
            let (mut zc, mut zs) = ([zero; N], [zero; N]);
            for q in 0..N {
                let r = _mm256_sqrt_ps(_mm256_mul_ps(_mm256_set1_ps(-2.0), lnu[q]));
                // The lowest bit of a, shifted to the sign.
                let sign = _mm256_slli_epi32(a[q], 31);
                zc[q] = _mm256_mul_ps(r, _mm256_xor_ps(c[q], _mm256_castsi256_ps(sign)));
                zs[q] = _mm256_mul_ps(r, s[q]);
            }
            (zc, zs)
        }
    }

    /// Word 0 of group `g`'s eight Philox counters (`lane` holds 0..8).
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn counters(g: u32, lane: I) -> I {
        _mm256_add_epi32(_mm256_set1_epi32((g * GROUP as u32) as i32), lane)
    }

    /// The 32 normals of one group's Philox words `w`, counter-major (counter `l`'s four
    /// normals are entries `4 l .. 4 l + 4`), into `chunk`.
    ///
    /// # Safety
    /// AVX2 + FMA; `chunk` holds at least 32 floats.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn emit32(w: [I; 4], chunk: &mut [f32]) {
        debug_assert!(chunk.len() >= 4 * GROUP);
        let (z0, z1) = box_muller(w[0], w[1]);
        let (z2, z3) = box_muller(w[2], w[3]);
        // A 4 x 8 transpose.
        let t0 = _mm256_unpacklo_ps(z0, z1);
        let t1 = _mm256_unpackhi_ps(z0, z1);
        let t2 = _mm256_unpacklo_ps(z2, z3);
        let t3 = _mm256_unpackhi_ps(z2, z3);
        let u0 = _mm256_shuffle_ps::<0x44>(t0, t2);
        let u1 = _mm256_shuffle_ps::<0xEE>(t0, t2);
        let u2 = _mm256_shuffle_ps::<0x44>(t1, t3);
        let u3 = _mm256_shuffle_ps::<0xEE>(t1, t3);
        let p = chunk.as_mut_ptr();
        // SAFETY: the chunk holds 32 floats.
        unsafe {
            _mm256_storeu_ps(p, _mm256_permute2f128_ps::<0x20>(u0, u1));
            _mm256_storeu_ps(p.add(8), _mm256_permute2f128_ps::<0x20>(u2, u3));
            _mm256_storeu_ps(p.add(16), _mm256_permute2f128_ps::<0x31>(u0, u1));
            _mm256_storeu_ps(p.add(24), _mm256_permute2f128_ps::<0x31>(u2, u3));
        }
    }

    /// ARS's round keys ([`crate::sampler::noise::ars_round_keys`]), each in both 128-bit
    /// halves.
    pub struct ArsKeys([I; ARS_ROUNDS + 1]);

    impl ArsKeys {
        /// The round keys of `key`.
        ///
        /// # Safety
        /// The CPU must have AVX2 ([`super::available`]).
        #[inline]
        #[target_feature(enable = "avx2,fma")]
        pub fn new(key: [u32; 4]) -> Self {
            let ks = crate::sampler::noise::ars_round_keys(key, ARS_ROUNDS);
            Self(std::array::from_fn(|i| {
                let k = ks[i];
                _mm256_setr_epi32(
                    k[0] as i32,
                    k[1] as i32,
                    k[2] as i32,
                    k[3] as i32,
                    k[0] as i32,
                    k[1] as i32,
                    k[2] as i32,
                    k[3] as i32,
                )
            }))
        }
    }

    /// One AES round (`aesenc`, or `aesenclast` when `LAST`) of both 128-bit halves: one VAES
    /// instruction when `V`, else two AES-NI ones.
    ///
    /// # Safety
    /// AVX2 and AES; VAES when `V`.
    #[inline(always)]
    unsafe fn aes_round<const V: bool, const LAST: bool>(v: I, k: I) -> I {
        // SAFETY: the caller's contract.
        unsafe {
            if V {
                if LAST {
                    _mm256_aesenclast_epi128(v, k)
                } else {
                    _mm256_aesenc_epi128(v, k)
                }
            } else {
                let (lo, hi) = (_mm256_castsi256_si128(v), _mm256_extracti128_si256::<1>(v));
                let (kl, kh) = (_mm256_castsi256_si128(k), _mm256_extracti128_si256::<1>(k));
                let (lo, hi) = if LAST {
                    (_mm_aesenclast_si128(lo, kl), _mm_aesenclast_si128(hi, kh))
                } else {
                    (_mm_aesenc_si128(lo, kl), _mm_aesenc_si128(hi, kh))
                };
                _mm256_inserti128_si256::<1>(_mm256_castsi128_si256(lo), hi)
            }
        }
    }

    /// ARS's unit normals of group `g` (eight samples) of a block, lane-major into `zt`
    /// (`zt[j]` = entry `j` of the eight samples), as [`crate::sampler::noise::ars_rows`]
    /// lays them out: entry pair `p` from the four counters `4 (g ceil(row / 2) + p) + 0..4`
    /// (`words`: block lo, block hi, stream), two per vector, four pairs' AES chains in
    /// flight; each pair's vectors split into even and odd words give the Box-Muller inputs
    /// in [`crate::sampler::noise::ARS_LANE`] order.
    ///
    /// # Safety
    /// AVX2, FMA and AES; VAES when `V`; `zt` holds `row` vectors.
    #[inline(always)]
    unsafe fn ars_group_body<const V: bool>(
        keys: &ArsKeys,
        words: [u32; 3],
        g: usize,
        row: usize,
        zt: &mut [F],
    ) {
        debug_assert!(zt.len() >= row);
        let half = row.div_ceil(2);
        let [b0, b1, st] = words.map(|w| w as i32);
        let c0 = (4 * g * half) as i32;
        let mut a = _mm256_setr_epi32(c0, b0, b1, st, c0 + 1, b0, b1, st);
        let step = _mm256_setr_epi32(4, 0, 0, 0, 4, 0, 0, 0);
        let two = _mm256_setr_epi32(2, 0, 0, 0, 2, 0, 0, 0);
        let mut p = 0;
        while p < half {
            let m = 4.min(half - p);
            // Counters 4 (g half + p + q) + (0, 1) in v[2 q], + (2, 3) in v[2 q + 1].
            let mut v = [_mm256_setzero_si256(); 8];
            for q in 0..4 {
                v[2 * q] = _mm256_xor_si256(a, keys.0[0]);
                v[2 * q + 1] = _mm256_xor_si256(_mm256_add_epi32(a, two), keys.0[0]);
                a = _mm256_add_epi32(a, step);
            }
            for k in &keys.0[1..ARS_ROUNDS] {
                for x in v.iter_mut() {
                    // SAFETY: the caller's contract.
                    *x = unsafe { aes_round::<V, false>(*x, *k) };
                }
            }
            for x in v.iter_mut() {
                // SAFETY: as above.
                *x = unsafe { aes_round::<V, true>(*x, keys.0[ARS_ROUNDS]) };
            }
            // All four pairs go through Box-Muller together (a last, partial chunk's extra
            // pairs are computed and dropped), so their chains overlap.
            let (mut even, mut odd) = ([_mm256_setzero_si256(); 4], [_mm256_setzero_si256(); 4]);
            for q in 0..4 {
                let (x, y) = (
                    _mm256_castsi256_ps(v[2 * q]),
                    _mm256_castsi256_ps(v[2 * q + 1]),
                );
                even[q] = _mm256_castps_si256(_mm256_shuffle_ps::<0x88>(x, y));
                odd[q] = _mm256_castps_si256(_mm256_shuffle_ps::<0xDD>(x, y));
            }
            // SAFETY: AVX2 + FMA (the caller's contract).
            let (zc, zs) = unsafe { box_muller_n(even, odd) };
            for q in 0..m {
                let j = 2 * (p + q);
                zt[j] = zc[q];
                if j + 1 < row {
                    zt[j + 1] = zs[q];
                }
            }
            // The unused counters of a last, partial chunk are never read again.
            p += m;
        }
    }

    /// [`ars_group_body`] with VAES.
    ///
    /// # Safety
    /// The CPU must have AVX2, FMA, AES and VAES; `zt` holds `row` vectors.
    #[target_feature(enable = "avx2,fma,aes,vaes")]
    pub unsafe fn ars_group_vaes(
        keys: &ArsKeys,
        words: [u32; 3],
        g: usize,
        row: usize,
        zt: &mut [F],
    ) {
        // SAFETY: the features are enabled; the rest is the caller's contract.
        unsafe { ars_group_body::<true>(keys, words, g, row, zt) }
    }

    /// [`ars_group_body`] with 128-bit AES-NI.
    ///
    /// # Safety
    /// The CPU must have AVX2, FMA and AES; `zt` holds `row` vectors.
    #[target_feature(enable = "avx2,fma,aes")]
    pub unsafe fn ars_group_aesni(
        keys: &ArsKeys,
        words: [u32; 3],
        g: usize,
        row: usize,
        zt: &mut [F],
    ) {
        // SAFETY: the features are enabled; the rest is the caller's contract.
        unsafe { ars_group_body::<false>(keys, words, g, row, zt) }
    }

    /// [`ars_group_vaes`] when `vaes`, else [`ars_group_aesni`].
    ///
    /// # Safety
    /// The CPU must have AVX2, FMA and AES, and VAES when `vaes`; `zt` holds `row` vectors.
    #[inline]
    unsafe fn ars_group(
        keys: &ArsKeys,
        words: [u32; 3],
        g: usize,
        row: usize,
        zt: &mut [F],
        vaes: bool,
    ) {
        // SAFETY: the caller's contract.
        unsafe {
            if vaes {
                ars_group_vaes(keys, words, g, row, zt)
            } else {
                ars_group_aesni(keys, words, g, row, zt)
            }
        }
    }

    /// Where the fused rollout reads each group's unit normals from.
    pub enum Normals<'a> {
        /// A sample-major block (Philox, or ARS drawn by the reference), transposed per group.
        Buffer(&'a [f32]),
        /// Drawn per group from ARS ([`ars_group_vaes`] when `vaes`, else
        /// [`ars_group_aesni`]); block lo, block hi and stream in `words`.
        Ars {
            /// The round keys.
            keys: &'a ArsKeys,
            /// Counter words 1-3.
            words: [u32; 3],
            /// Whether the CPU has VAES.
            vaes: bool,
        },
    }

    /// The ARS normals of `n` samples of `row` entries (a block), sample-major into `out`
    /// (`n * row`), from the fused rollout's kernel: the same values as
    /// [`crate::sampler::noise::ars_rows`] to about 1e-6 relative (FMA).
    ///
    /// # Safety
    /// The CPU must have AVX2, FMA and AES ([`super::ars_available`]).
    #[target_feature(enable = "avx2,fma,aes")]
    pub unsafe fn ars_rows_fast(
        key: [u32; 4],
        block: u64,
        stream: u32,
        row: usize,
        out: &mut [f32],
    ) {
        assert!(row > 0 && out.len().is_multiple_of(row));
        let n = out.len() / row;
        let keys = ArsKeys::new(key);
        let words = [block as u32, (block >> 32) as u32, stream];
        let vaes = std::arch::is_x86_feature_detected!("vaes");
        let mut zt = vec![set(0.0); row];
        for g in 0..n.div_ceil(GROUP) {
            // SAFETY: AVX2, FMA, AES (the contract) and VAES where detected; zt holds row.
            unsafe { ars_group(&keys, words, g, row, &mut zt, vaes) };
            for (j, z) in zt.iter().enumerate() {
                let mut lanes = [0f32; GROUP];
                // SAFETY: the array holds eight floats.
                unsafe { _mm256_storeu_ps(lanes.as_mut_ptr(), *z) };
                for (l, v) in lanes.iter().enumerate().take(GROUP.min(n - GROUP * g)) {
                    out[(GROUP * g + l) * row + j] = *v;
                }
            }
        }
    }

    /// The normals of [`super::philox_normals_fast`].
    ///
    /// # Safety
    /// The CPU must support AVX2 and FMA.
    #[target_feature(enable = "avx2,fma")]
    pub unsafe fn philox_fill(key: [u32; 2], block: u64, stream: u32, out: &mut [f32]) {
        let (b0, b1) = (block as u32, (block >> 32) as u32);
        let lane = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
        let keys = PhiloxKeys::new(key);
        let mut g = 0u32;
        // Two groups of eight counters at a time (64 normals), then one, then the rest.
        let mut pairs = out.chunks_exact_mut(8 * GROUP);
        for pair in &mut pairs {
            let (wa, wb) = philox8x2(
                counters(g, lane),
                counters(g + 1, lane),
                b0,
                b1,
                stream,
                &keys,
            );
            let (lo, hi) = pair.split_at_mut(4 * GROUP);
            // SAFETY: AVX2 + FMA (this function's contract); each half holds 32 floats.
            unsafe {
                emit32(wa, lo);
                emit32(wb, hi);
            }
            g += 2;
        }
        let mut chunks = pairs.into_remainder().chunks_exact_mut(4 * GROUP);
        for chunk in &mut chunks {
            let w = philox8(counters(g, lane), b0, b1, stream, &keys);
            // SAFETY: as above; the chunk holds 32 floats.
            unsafe { emit32(w, chunk) };
            g += 1;
        }
        let rest = chunks.into_remainder();
        if !rest.is_empty() {
            let w = philox8(counters(g, lane), b0, b1, stream, &keys);
            let (z0, z1) = box_muller(w[0], w[1]);
            let (z2, z3) = box_muller(w[2], w[3]);
            let mut z = [[0f32; GROUP]; 4];
            // SAFETY: each array holds eight floats.
            unsafe {
                _mm256_storeu_ps(z[0].as_mut_ptr(), z0);
                _mm256_storeu_ps(z[1].as_mut_ptr(), z1);
                _mm256_storeu_ps(z[2].as_mut_ptr(), z2);
                _mm256_storeu_ps(z[3].as_mut_ptr(), z3);
            }
            for (i, o) in rest.iter_mut().enumerate() {
                *o = z[i % 4][i / 4];
            }
        }
    }

    /// The terms of one Euler step of eight vehicles of model `M` (0 bicycle, 1 bicycle with
    /// speed, 2 unicycle, 3 Dubins) that do not depend on the state: the distance moved
    /// `v dt`, the heading change and its sine and cosine (as the lane models of
    /// [`crate::control::rollout`]). They are computed for every step before the state
    /// recurrence ([`advance`]), so that the long trigonometric chain of each step never
    /// waits on the previous state.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn step_terms<const M: u8, const S: bool>(kc: (F, F, F), u0: F, u1: F) -> [F; 4] {
        let (vdt_c, k_c, dt_c) = kc;
        let (vdt, dth) = match M {
            0 | 1 => {
                let (sd, cd) = sincos_step::<S>(u0);
                let t = _mm256_div_ps(sd, cd);
                if M == 0 {
                    (vdt_c, _mm256_mul_ps(k_c, t))
                } else {
                    (
                        _mm256_mul_ps(u1, dt_c),
                        _mm256_mul_ps(_mm256_mul_ps(u1, k_c), t),
                    )
                }
            }
            2 => (_mm256_mul_ps(u1, dt_c), _mm256_mul_ps(u0, dt_c)),
            _ => (vdt_c, _mm256_mul_ps(u0, dt_c)),
        };
        let (sa, ca) = sincos_step::<S>(dth);
        [vdt, dth, sa, ca]
    }

    /// One Euler step of eight vehicles of model `M` from its [`step_terms`].
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    #[allow(clippy::type_complexity)]
    fn advance<const M: u8>(terms: &[F; 4], st: (F, F, F, F, F)) -> (F, F, F, F, F) {
        let [vdt, dth, sa, ca] = *terms;
        let (mut x, mut y, th, c, s) = st;
        if M != 3 {
            x = _mm256_fmadd_ps(vdt, c, x);
            y = _mm256_fmadd_ps(vdt, s, y);
        }
        let th = _mm256_add_ps(th, dth);
        let nc = _mm256_fmsub_ps(c, ca, _mm256_mul_ps(s, sa));
        let ns = _mm256_fmadd_ps(s, ca, _mm256_mul_ps(c, sa));
        if M == 3 {
            x = _mm256_fmadd_ps(vdt, nc, x);
            y = _mm256_fmadd_ps(vdt, ns, y);
        }
        (x, y, th, nc, ns)
    }

    /// J's running state of eight lanes (flags as all-ones / zero masks).
    struct Acc {
        j: F,
        min_goal: F,
        cost: F,
        active: F,
        collided: F,
    }

    /// The constants of J and the costmap, broadcast.
    struct Consts {
        gx: F,
        gy: F,
        gc: F,
        gs: F,
        wx: F,
        wy: F,
        wh: F,
        tol2: F,
        cos_tol: F,
        w_obs: F,
        w_goal: F,
        coll_stage: F,
        w_term: F,
        inv_res: F,
        off_x: F,
        off_y: F,
        /// The padded map's row length (`width + 2`).
        pad_width: I,
        /// The clamp bounds of the shifted coordinates (`width + 1`, `height + 1`).
        x_top: F,
        y_top: F,
    }

    /// Score one state of eight lanes, as [`crate::cost::PathCost::lanes_state`]:
    /// [`state_terms`], then [`accumulate`].
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn score(k: &Consts, cells: &[f32], acc: &mut Acc, later: F, x: F, y: F, c: F, s: F) {
        let terms = state_terms(k, cells, x, y, c, s);
        accumulate(k, acc, later, &terms);
    }

    /// The parts of J at one state of eight lanes that depend on that state alone: the goal
    /// cost `g`, the reached mask and the obstacle cost (the costmap gather). No state waits
    /// on another's, so a pass of these over a whole trajectory overlaps freely; only
    /// [`accumulate`] runs in step order.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn state_terms(k: &Consts, cells: &[f32], x: F, y: F, c: F, s: F) -> [F; 3] {
        let dx = _mm256_sub_ps(x, k.gx);
        let dy = _mm256_sub_ps(y, k.gy);
        let dc = _mm256_sub_ps(c, k.gc);
        let ds = _mm256_sub_ps(s, k.gs);
        let d2 = _mm256_fmadd_ps(dy, dy, _mm256_mul_ps(dx, dx));
        let h = _mm256_fmadd_ps(ds, ds, _mm256_mul_ps(dc, dc));
        let e = _mm256_fmadd_ps(
            k.wh,
            h,
            _mm256_fmadd_ps(
                k.wy,
                _mm256_mul_ps(dy, dy),
                _mm256_mul_ps(k.wx, _mm256_mul_ps(dx, dx)),
            ),
        );
        let g = _mm256_sqrt_ps(e);
        let cos_err = _mm256_fmadd_ps(s, k.gs, _mm256_mul_ps(c, k.gc));
        let reached = _mm256_and_ps(
            _mm256_cmp_ps::<_CMP_LE_OQ>(d2, k.tol2),
            _mm256_cmp_ps::<_CMP_GE_OQ>(cos_err, k.cos_tol),
        );
        // The cell of Costmap::index_of (unfused multiply, then add), read from the padded
        // map (Costmap::padded_cells): clamping to its border needs no bounds mask.
        let fx = _mm256_add_ps(_mm256_mul_ps(x, k.inv_res), k.off_x);
        let fy = _mm256_add_ps(_mm256_mul_ps(y, k.inv_res), k.off_y);
        let px = _mm256_cvttps_epi32(_mm256_min_ps(_mm256_max_ps(fx, set(0.0)), k.x_top));
        let py = _mm256_cvttps_epi32(_mm256_min_ps(_mm256_max_ps(fy, set(0.0)), k.y_top));
        let idx = _mm256_add_epi32(_mm256_mullo_epi32(py, k.pad_width), px);
        // SAFETY: px <= width + 1 and py <= height + 1, so idx < (width + 2) (height + 2) =
        // cells.len() (the padded map, see `consts`).
        let obs = unsafe { _mm256_i32gather_ps::<4>(cells.as_ptr(), idx) };
        [g, reached, obs]
    }

    /// Fold one state's [`state_terms`] into the running J of eight lanes (`later`: the
    /// steps after this state).
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn accumulate(k: &Consts, acc: &mut Acc, later: F, terms: &[F; 3]) {
        let [g, reached, obs] = *terms;
        let a = acc.active;
        let jn = _mm256_add_ps(
            acc.j,
            _mm256_fmadd_ps(k.w_obs, obs, _mm256_mul_ps(k.w_goal, g)),
        );
        let mg = _mm256_min_ps(acc.min_goal, g);
        let coll = _mm256_andnot_ps(reached, _mm256_cmp_ps::<_CMP_GE_OQ>(obs, set(1.0)));
        let jc = _mm256_fmadd_ps(later, _mm256_fmadd_ps(k.w_goal, g, k.coll_stage), jn);
        let jf = _mm256_blendv_ps(jn, jc, coll);
        let stop = _mm256_or_ps(reached, coll);
        let fin = _mm256_and_ps(a, stop);
        acc.cost = _mm256_blendv_ps(acc.cost, _mm256_fmadd_ps(k.w_term, mg, jf), fin);
        // A stopped lane's running sum and minimum are never read again (its cost is kept
        // in `acc.cost`, and `finish` takes that for every inactive lane), so they need no
        // blend back to the stopped values.
        acc.j = jf;
        acc.min_goal = mg;
        acc.collided = _mm256_or_ps(acc.collided, _mm256_and_ps(a, coll));
        acc.active = _mm256_andnot_ps(stop, a);
    }

    /// J's constants of `cost`, broadcast.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn consts(cost: &PathCost<'_>) -> Consts {
        let pc = cost.consts();
        let cm = cost.costmap();
        let (inv_res, off_x, off_y, width, height) = cm.index_consts();
        // The gather's i32 indices reach (width + 2) (height + 2) - 1.
        debug_assert!(cm.padded_cells().len() <= i32::MAX as usize);
        Consts {
            gx: set(pc.goal[0]),
            gy: set(pc.goal[1]),
            gc: set(pc.goal[2]),
            gs: set(pc.goal[3]),
            wx: set(pc.goal_w[0]),
            wy: set(pc.goal_w[1]),
            wh: set(pc.goal_w[2]),
            tol2: set(pc.tol2),
            cos_tol: set(pc.cos_tol),
            w_obs: set(pc.w_obs),
            w_goal: set(pc.w_goal),
            coll_stage: set(pc.w_obs * pc.c_coll),
            w_term: set(pc.w_term),
            inv_res: set(inv_res),
            off_x: set(off_x),
            off_y: set(off_y),
            pad_width: _mm256_set1_epi32(width as i32 + 2),
            x_top: set(width as f32 + 1.0),
            y_top: set(height as f32 + 1.0),
        }
    }

    /// Write the finished cost and collision flag of a group's first `lanes` lanes.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn finish(k: &Consts, acc: &Acc, lanes: usize, evals: &mut [Eval]) {
        // Active lanes add the terminal term of their smallest goal cost.
        let mg = acc.min_goal;
        let fin_mg = _mm256_and_ps(mg, _mm256_cmp_ps::<_CMP_LT_OQ>(mg, set(f32::INFINITY)));
        let open = _mm256_fmadd_ps(k.w_term, fin_mg, acc.j);
        let cost = _mm256_blendv_ps(acc.cost, open, acc.active);
        let mut cs = [0f32; GROUP];
        let mut fl = [0f32; GROUP];
        // SAFETY: both arrays hold eight floats.
        unsafe {
            _mm256_storeu_ps(cs.as_mut_ptr(), cost);
            _mm256_storeu_ps(fl.as_mut_ptr(), acc.collided);
        }
        for l in 0..lanes {
            evals[l] = Eval {
                cost: cs[l],
                collided: fl[l].to_bits() != 0,
            };
        }
    }

    /// The fresh accumulator of a group: every lane active, nothing scored.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn fresh() -> Acc {
        Acc {
            j: set(0.0),
            min_goal: set(f32::INFINITY),
            cost: set(0.0),
            active: _mm256_castsi256_ps(_mm256_set1_epi32(-1)),
            collided: set(0.0),
        }
    }

    /// Where [`score_rows`] reads the candidates' states from. The kernel computes each
    /// chunk's place from `row_start(i)` and `channel_offsets()`, values it holds in registers
    /// (a place computed inside each load, from the rows' fields, made the f32 bank's scoring
    /// about 1.6x slower: measured).
    pub trait Rows {
        /// Element type of the rows.
        type T;
        /// Every trajectory's values, one row of [`Rows::row_len`] after another.
        fn data(&self) -> &[Self::T];
        /// Values per trajectory.
        fn row_len(&self) -> usize;
        /// Trajectory `i`'s values (prefetched a few groups ahead of use).
        fn row(&self, i: usize) -> &[Self::T] {
            let len = self.row_len();
            &self.data()[i * len..(i + 1) * len]
        }
        /// Where trajectory `i`'s values start.
        fn row_start(&self, i: usize) -> usize {
            i * self.row_len()
        }
        /// Where channels 0 x, 1 y, 2 cos and 3 sin (in the bank's frame) of state 0 start in
        /// a row.
        fn channel_offsets(&self) -> [usize; 4];
        /// States `t0 .. t0 + m` (`t0` a multiple of 8, `m <= 8`) of the eight trajectories
        /// whose rows start at `starts`, one lane per trajectory: `out[c][i]` is channel `c`
        /// (x, y, cos, sin) of state `t0 + i`; lanes past `m` are unspecified and never used.
        ///
        /// # Safety
        /// AVX2 + FMA; `starts` from `row_start`, `offsets` from `channel_offsets`,
        /// `t0 + m` within the rows' states.
        unsafe fn chunk(
            &self,
            starts: &[usize; GROUP],
            offsets: &[usize; 4],
            t0: usize,
            m: usize,
        ) -> [[F; GROUP]; 4];
    }

    /// The bank's own f32 rows ([`crate::sampler::TrajectoryBank::local_states`]).
    pub struct BankRows<'a> {
        /// Per trajectory `[x] [y] [heading] [cos] [sin]`, `bank_steps + 1` states each.
        pub local: &'a [f32],
        /// The bank's horizon.
        pub bank_steps: usize,
    }

    impl Rows for BankRows<'_> {
        type T = f32;
        fn data(&self) -> &[f32] {
            self.local
        }
        fn row_len(&self) -> usize {
            5 * (self.bank_steps + 1)
        }
        fn channel_offsets(&self) -> [usize; 4] {
            let sw = self.bank_steps + 1;
            [0, sw, 3 * sw, 4 * sw]
        }
        /// Eight row loads per channel and a register transpose ([`rows_transposed`]).
        #[inline]
        #[target_feature(enable = "avx2,fma")]
        unsafe fn chunk(
            &self,
            starts: &[usize; GROUP],
            offsets: &[usize; 4],
            t0: usize,
            m: usize,
        ) -> [[F; GROUP]; 4] {
            let mut ch = [[set(0.0); GROUP]; 4];
            for (chc, &off) in ch.iter_mut().zip(offsets) {
                // SAFETY: each channel holds states t0 .. t0 + m (the contract).
                *chc = unsafe { rows_transposed(self.local, starts, off + t0, m) };
            }
            ch
        }
    }

    /// The 16-bit rows of a [`super::PackedBank`] (chunk-major: see its layout).
    pub struct PackedRows<'a> {
        /// Per trajectory `cw / 8` chunks of x, y, cos and sin of eight states.
        pub data: &'a [i16],
        /// Values per channel, a multiple of eight.
        pub cw: usize,
        /// Position unit and cos / sin unit.
        pub units: (f32, f32),
    }

    impl Rows for PackedRows<'_> {
        type T = i16;
        fn data(&self) -> &[i16] {
            self.data
        }
        fn row_len(&self) -> usize {
            4 * self.cw
        }
        fn channel_offsets(&self) -> [usize; 4] {
            // In chunk 0; the chunk of state t0 starts 4 t0 further.
            [0, GROUP, 2 * GROUP, 3 * GROUP]
        }
        /// x and y of a chunk are one 256-bit load per trajectory, as are cos and sin; one
        /// 16-bit 8 x 8 transpose in each 128-bit half turns eight of them into one register
        /// per state holding x (low half) and y (high half) of the eight trajectories: 24
        /// shuffles per channel pair instead of 24 per channel.
        #[inline]
        #[target_feature(enable = "avx2,fma")]
        unsafe fn chunk(
            &self,
            starts: &[usize; GROUP],
            offsets: &[usize; 4],
            t0: usize,
            _m: usize,
        ) -> [[F; GROUP]; 4] {
            debug_assert_eq!(t0 % GROUP, 0);
            let mut out = [[set(0.0); GROUP]; 4];
            for (pair, unit) in [(0usize, self.units.0), (1, self.units.1)] {
                let mut r = [_mm256_setzero_si256(); GROUP];
                for (l, v) in r.iter_mut().enumerate() {
                    let at = starts[l] + 4 * t0 + offsets[2 * pair];
                    debug_assert!(at + 2 * GROUP <= self.data.len());
                    // SAFETY: rows hold whole chunks and t0 is within the rows' states (the
                    // contract), so the pair's 16 values lie in the row.
                    *v =
                        unsafe { _mm256_loadu_si256(self.data.as_ptr().add(at) as *const __m256i) };
                }
                let t = transpose8_i16(&r);
                let u = set(unit);
                for (i, v) in t.iter().enumerate() {
                    // Exactly PackedBank::dequantised: i16 -> f32, times the unit.
                    let lo = _mm256_cvtepi16_epi32(_mm256_castsi256_si128(*v));
                    let hi = _mm256_cvtepi16_epi32(_mm256_extracti128_si256::<1>(*v));
                    out[2 * pair][i] = _mm256_mul_ps(_mm256_cvtepi32_ps(lo), u);
                    out[2 * pair + 1][i] = _mm256_mul_ps(_mm256_cvtepi32_ps(hi), u);
                }
            }
            out
        }
    }

    /// Transpose 8 x 8 16-bit values in each 128-bit half: half h of `r[i]` entry `j`
    /// becomes half h of output `j` entry `i`.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn transpose8_i16(r: &[I; 8]) -> [I; 8] {
        let a0 = _mm256_unpacklo_epi16(r[0], r[1]);
        let a1 = _mm256_unpackhi_epi16(r[0], r[1]);
        let a2 = _mm256_unpacklo_epi16(r[2], r[3]);
        let a3 = _mm256_unpackhi_epi16(r[2], r[3]);
        let a4 = _mm256_unpacklo_epi16(r[4], r[5]);
        let a5 = _mm256_unpackhi_epi16(r[4], r[5]);
        let a6 = _mm256_unpacklo_epi16(r[6], r[7]);
        let a7 = _mm256_unpackhi_epi16(r[6], r[7]);
        let b0 = _mm256_unpacklo_epi32(a0, a2);
        let b1 = _mm256_unpackhi_epi32(a0, a2);
        let b2 = _mm256_unpacklo_epi32(a1, a3);
        let b3 = _mm256_unpackhi_epi32(a1, a3);
        let b4 = _mm256_unpacklo_epi32(a4, a6);
        let b5 = _mm256_unpackhi_epi32(a4, a6);
        let b6 = _mm256_unpacklo_epi32(a5, a7);
        let b7 = _mm256_unpackhi_epi32(a5, a7);
        [
            _mm256_unpacklo_epi64(b0, b4),
            _mm256_unpackhi_epi64(b0, b4),
            _mm256_unpacklo_epi64(b1, b5),
            _mm256_unpackhi_epi64(b1, b5),
            _mm256_unpacklo_epi64(b2, b6),
            _mm256_unpackhi_epi64(b2, b6),
            _mm256_unpacklo_epi64(b3, b7),
            _mm256_unpackhi_epi64(b3, b7),
        ]
    }

    /// The bank-candidate scoring of [`super::score_candidates`]:
    /// each group of eight trajectories is read eight steps at a time per channel,
    /// transposed in registers, placed at the pose with FMA and scored.
    ///
    /// # Safety
    /// AVX2 + FMA; every `idx` a trajectory of `rows`, `steps` within its rows' horizon,
    /// `evals.len() <= idx.len()`.
    #[target_feature(enable = "avx2,fma")]
    pub unsafe fn score_rows<R: Rows>(
        cost: &PathCost<'_>,
        rows: &R,
        idx: &[usize],
        pose: State,
        steps: usize,
        evals: &mut [Eval],
    ) {
        let k = consts(cost);
        let cells = cost.costmap().padded_cells();
        let start = cost.consts().start;
        let w = steps + 1;
        let (ps, pc) = pose[2].sin_cos();
        let (px, py, ps, pc) = (
            set(pose[0] as f32),
            set(pose[1] as f32),
            set(ps as f32),
            set(pc as f32),
        );
        let n = evals.len();
        let offsets = rows.channel_offsets();
        let mut g = 0;
        while g < n {
            let lanes = GROUP.min(n - g);
            // Requests for the rows of the group after next (random places of a large bank).
            for &i in idx.iter().skip(g + 2 * GROUP).take(GROUP) {
                crate::simd::prefetch(rows.row(i));
            }
            // Lanes past a partial group's end read its last trajectory (never written out).
            let mut starts = [0usize; GROUP];
            for (l, r) in starts.iter_mut().enumerate() {
                *r = rows.row_start(idx[g + l.min(lanes - 1)]);
            }
            let mut acc = fresh();
            let mut t0 = 0;
            while t0 < w && _mm256_movemask_ps(acc.active) != 0 {
                let m = GROUP.min(w - t0);
                // ch[c][i]: channel c (x, y, cos, sin) of step t0 + i, one lane per trajectory.
                // SAFETY: starts[l] is a trajectory's start and t0 + m <= w (the contract).
                let ch = unsafe { rows.chunk(&starts, &offsets, t0, m) };
                let [cx, cy, cc, cs] = &ch;
                for (i, (((&a, &b), &lc), &ls)) in
                    cx.iter().zip(cy).zip(cc).zip(cs).take(m).enumerate()
                {
                    let t = t0 + i;
                    if t < start {
                        continue;
                    }
                    let x = _mm256_fnmadd_ps(ps, b, _mm256_fmadd_ps(pc, a, px));
                    let y = _mm256_fmadd_ps(pc, b, _mm256_fmadd_ps(ps, a, py));
                    let c = _mm256_fmsub_ps(pc, lc, _mm256_mul_ps(ps, ls));
                    let s = _mm256_fmadd_ps(ps, lc, _mm256_mul_ps(pc, ls));
                    score(&k, cells, &mut acc, set((steps - t) as f32), x, y, c, s);
                }
                t0 += m;
            }
            finish(&k, &acc, lanes, &mut evals[g..g + lanes]);
            g += lanes;
        }
    }

    /// Entries `at .. at + m` (`m <= 8`) of the eight rows of `data` that start at `starts`,
    /// one lane per row: output `i` lane `l` is `data[starts[l] + at + i]` (outputs past `m`
    /// are 0). Eight row loads (masked for a partial chunk, so nothing past it is read) and a
    /// register transpose: on Zen 3 this costs a fraction of one hardware gather per entry.
    ///
    /// # Safety
    /// AVX2 + FMA; `starts[l] + at + m <= data.len()` for every `l`.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn rows_transposed(
        data: &[f32],
        starts: &[usize; GROUP],
        at: usize,
        m: usize,
    ) -> [F; 8] {
        debug_assert!(m <= GROUP && starts.iter().all(|&b| b + at + m <= data.len()));
        let mut r = [set(0.0); GROUP];
        if m == GROUP {
            for (v, &b) in r.iter_mut().zip(starts) {
                // SAFETY: b + at + 8 <= data.len() (the contract).
                *v = unsafe { _mm256_loadu_ps(data.as_ptr().add(b + at)) };
            }
        } else {
            // Lanes 0..m of a masked load (the others read nothing and are 0).
            let mut mk = [0i32; GROUP];
            for v in mk.iter_mut().take(m) {
                *v = -1;
            }
            // SAFETY: mk holds eight i32.
            let mask = unsafe { _mm256_loadu_si256(mk.as_ptr() as *const I) };
            for (v, &b) in r.iter_mut().zip(starts) {
                // SAFETY: only entries b + at .. b + at + m are read, all in data.
                *v = unsafe { _mm256_maskload_ps(data.as_ptr().add(b + at), mask) };
            }
        }
        transpose8(&r)
    }

    /// Transpose an 8 x 8 block: `r[i]` lane `l` becomes output `l` lane `i`.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn transpose8(r: &[F; 8]) -> [F; 8] {
        let t0 = _mm256_unpacklo_ps(r[0], r[1]);
        let t1 = _mm256_unpackhi_ps(r[0], r[1]);
        let t2 = _mm256_unpacklo_ps(r[2], r[3]);
        let t3 = _mm256_unpackhi_ps(r[2], r[3]);
        let t4 = _mm256_unpacklo_ps(r[4], r[5]);
        let t5 = _mm256_unpackhi_ps(r[4], r[5]);
        let t6 = _mm256_unpacklo_ps(r[6], r[7]);
        let t7 = _mm256_unpackhi_ps(r[6], r[7]);
        let s0 = _mm256_shuffle_ps::<0x44>(t0, t2);
        let s1 = _mm256_shuffle_ps::<0xEE>(t0, t2);
        let s2 = _mm256_shuffle_ps::<0x44>(t1, t3);
        let s3 = _mm256_shuffle_ps::<0xEE>(t1, t3);
        let s4 = _mm256_shuffle_ps::<0x44>(t4, t6);
        let s5 = _mm256_shuffle_ps::<0xEE>(t4, t6);
        let s6 = _mm256_shuffle_ps::<0x44>(t5, t7);
        let s7 = _mm256_shuffle_ps::<0xEE>(t5, t7);
        [
            _mm256_permute2f128_ps::<0x20>(s0, s4),
            _mm256_permute2f128_ps::<0x20>(s1, s5),
            _mm256_permute2f128_ps::<0x20>(s2, s6),
            _mm256_permute2f128_ps::<0x20>(s3, s7),
            _mm256_permute2f128_ps::<0x31>(s0, s4),
            _mm256_permute2f128_ps::<0x31>(s1, s5),
            _mm256_permute2f128_ps::<0x31>(s2, s6),
            _mm256_permute2f128_ps::<0x31>(s3, s7),
        ]
    }

    /// Write `m` (<= 8) buffered states `buf[comp][i]` (state `t0 + i`, lanes 0..8) of a
    /// group into its first `lanes` trajectories starting at `states[0]`.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn flush(buf: &[[F; 8]; 5], m: usize, t0: usize, w: usize, lanes: usize, states: &mut [f32]) {
        let stride = 5 * w;
        if m == 8 {
            for (comp, rows) in buf.iter().enumerate() {
                let o = transpose8(rows);
                for (l, v) in o.iter().enumerate().take(lanes) {
                    let at = l * stride + comp * w + t0;
                    debug_assert!(at + 8 <= states.len());
                    // SAFETY: the group's trajectories are in `states` (checked by run_block)
                    // and t0 + 8 <= w.
                    unsafe { _mm256_storeu_ps(states.as_mut_ptr().add(at), *v) };
                }
            }
        } else {
            let mut tmp = [0f32; 8];
            for (comp, rows) in buf.iter().enumerate() {
                for (i, r) in rows.iter().enumerate().take(m) {
                    // SAFETY: tmp holds eight floats.
                    unsafe { _mm256_storeu_ps(tmp.as_mut_ptr(), *r) };
                    for (l, &v) in tmp.iter().enumerate().take(lanes) {
                        states[l * stride + comp * w + t0 + i] = v;
                    }
                }
            }
        }
    }

    /// The control side of a batch, broadcast: what turns a group's unit normals into
    /// clamped controls and the state-independent terms of each step, and the start state.
    struct Drive<'u> {
        kc: (F, F, F),
        sig: [F; 2],
        lo: [F; 2],
        hi: [F; 2],
        uf: &'u [f32],
        clipped: bool,
        x0: (F, F, F, F, F),
    }

    impl<'u> Drive<'u> {
        #[inline]
        #[target_feature(enable = "avx2,fma")]
        fn new(
            model: &RolloutModel,
            x0: State,
            uf: &'u [f32],
            sigma: [f32; 2],
            clipped: bool,
        ) -> Self {
            let c = DriveConsts::new(model, x0, sigma);
            let (vdt, kk, dt) = c.kc;
            Drive {
                kc: (set(vdt), set(kk), set(dt)),
                sig: [set(c.sigma[0]), set(c.sigma[1])],
                lo: [set(c.lo[0]), set(c.lo[1])],
                hi: [set(c.hi[0]), set(c.hi[1])],
                uf,
                clipped,
                x0: (
                    set(c.x0[0]),
                    set(c.x0[1]),
                    set(c.x0[2]),
                    set(c.x0[3]),
                    set(c.x0[4]),
                ),
            }
        }
    }

    /// Group `g` of a batch of `n` samples: its live lanes (lanes past a partial group's end
    /// read its last sample, see [`lane_major`], and are never written out) and the noise
    /// multiplier (0 for the noise-free first sample).
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn group_lanes(g: usize, n: usize, zero_first: bool) -> (usize, F) {
        let lanes = GROUP.min(n - g * GROUP);
        let zmask = if zero_first && g == 0 {
            _mm256_setr_ps(0.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0)
        } else {
            set(1.0)
        };
        (lanes, zmask)
    }

    /// The unit normals of a group, lane-major: `zt[j]` lane `l` is entry `j` of the group's
    /// sample `l` (rows of `row` entries from `zb[0]`; lanes past `lanes` repeat the last
    /// sample), eight entries at a time by [`rows_transposed`].
    ///
    /// # Safety
    /// AVX2 + FMA; `zb` holds `lanes * row` floats, `zt` `row` vectors.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn lane_major(zb: &[f32], row: usize, lanes: usize, zt: &mut [F]) {
        debug_assert!(zb.len() >= lanes * row && zt.len() >= row && lanes >= 1);
        let mut base = [0usize; GROUP];
        for (l, b) in base.iter_mut().enumerate() {
            *b = l.min(lanes - 1) * row;
        }
        for j0 in (0..row).step_by(GROUP) {
            let m = GROUP.min(row - j0);
            // SAFETY: base[l] + row <= lanes * row <= zb.len().
            let t = unsafe { rows_transposed(zb, &base, j0, m) };
            zt[j0..j0 + m].copy_from_slice(&t[..m]);
        }
    }

    /// Pass 1 of a group: its clamped controls from the unit normals `zb` (the group's first
    /// row onwards), the deviations the update reads (into `db` when `DEV`) and the
    /// state-independent terms of every step ([`step_terms`]; no step waits on another, so
    /// they overlap freely).
    ///
    /// # Safety
    /// AVX2 + FMA; `zb` holds the group's rows (`offs` within it), `uf` and (when `DEV`) `db`
    /// hold `terms.len() * dims` entries (`db` eight floats each).
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn group_terms<const M: u8, const S: bool, const DEV: bool>(
        d: &Drive<'_>,
        zt: &[F],
        zmask: F,
        db: &mut [f32],
        terms: &mut [[F; 4]],
    ) {
        // Constant per model, so the entry loop unrolls.
        let dims = if M == 1 || M == 2 { 2 } else { 1 };
        for (t, tm) in terms.iter_mut().enumerate() {
            let mut u = [set(0.0); 2];
            for (c, uc_out) in u.iter_mut().enumerate().take(dims) {
                let j = t * dims + c;
                let e = _mm256_mul_ps(_mm256_mul_ps(d.sig[c], zt[j]), zmask);
                // SAFETY: j < uf.len() (the contract).
                let ufj = set(unsafe { *d.uf.get_unchecked(j) });
                let uc = _mm256_min_ps(_mm256_max_ps(_mm256_add_ps(ufj, e), d.lo[c]), d.hi[c]);
                if DEV {
                    let dv = if d.clipped { _mm256_sub_ps(uc, ufj) } else { e };
                    // SAFETY: db holds row * 8 floats.
                    unsafe { _mm256_storeu_ps(db.as_mut_ptr().add(j * GROUP), dv) };
                }
                *uc_out = uc;
            }
            *tm = step_terms::<M, S>(d.kc, u[0], u[1]);
        }
    }

    /// The fused noise-to-cost pass over one block (see [`super::run_block`]): deviations
    /// and evaluations; the states are not written (see [`replay_block`]).
    ///
    /// # Safety
    /// AVX2 + FMA; the buffer sizes checked by [`super::run_block`].
    #[target_feature(enable = "avx2,fma")]
    pub unsafe fn rollout_block<const M: u8, const S: bool>(
        p: &FastBatch<'_>,
        zero_first: bool,
        normals: &Normals<'_>,
        dev: &mut [f32],
        evals: &mut [Eval],
    ) {
        let n = evals.len();
        let dims = if M == 1 || M == 2 { 2 } else { 1 };
        debug_assert_eq!(dims, p.model.dims());
        let t_n = p.steps;
        let row = t_n * dims;
        let d = Drive::new(p.model, p.x0, p.uf, p.sigma, p.clipped);
        let k = consts(p.cost);
        let start = p.cost.consts().start;
        let cells = p.cost.costmap().padded_cells();
        // The state-independent terms of each step of the current group (see `step_terms`),
        // and its unit normals lane-major.
        let mut terms = vec![[set(0.0); 4]; t_n];
        let mut zt = vec![set(0.0); row];
        // The [`state_terms`] of the group's states 0..=T.
        let mut parts = vec![[set(0.0); 3]; t_n + 1];
        let mut g = 0;
        while g * GROUP < n {
            let (lanes, zmask) = group_lanes(g, n, zero_first);
            let db = &mut dev[g * row * GROUP..(g + 1) * row * GROUP];
            match normals {
                // SAFETY: z holds n * row floats and g * 8 + lanes <= n (checked by
                // run_block).
                Normals::Buffer(z) => unsafe {
                    lane_major(&z[g * GROUP * row..], row, lanes, &mut zt)
                },
                // SAFETY: `Normals::Ars` is only made where AVX2, FMA and AES (and VAES when
                // `vaes`) were detected; zt holds row vectors.
                Normals::Ars { keys, words, vaes } => unsafe {
                    ars_group(keys, *words, g, row, &mut zt, *vaes)
                },
            }
            // SAFETY: uf and db hold row entries (checked by run_block).
            unsafe { group_terms::<M, S, true>(&d, &zt, zmask, db, &mut terms) };
            // Pass 2: the state recurrence (its only chain is the heading's rotation) and
            // each scored state's own terms, which do not wait on one another; then J in
            // step order. State i has t_n - i steps after it.
            let mut st = d.x0;
            if start == 0 {
                parts[0] = state_terms(&k, cells, st.0, st.1, st.3, st.4);
            }
            for (t, (tm, pt)) in terms.iter().zip(&mut parts[1..]).enumerate() {
                st = advance::<M>(tm, st);
                if t + 1 >= start {
                    *pt = state_terms(&k, cells, st.0, st.1, st.3, st.4);
                }
            }
            let mut acc = fresh();
            for (i, pt) in parts.iter().enumerate().skip(start) {
                accumulate(&k, &mut acc, set((t_n - i) as f32), pt);
            }
            finish(&k, &acc, lanes, &mut evals[g * GROUP..]);
            g += 1;
        }
    }

    /// The states of a batch of `n` samples from their unit normals `z`, with the same
    /// arithmetic as [`rollout_block`] (see [`super::replay_states`]).
    ///
    /// # Safety
    /// AVX2 + FMA; `z` holds `n * T * dims` floats, `uf` `T * dims`, `states` `n` trajectories
    /// of `T + 1` states.
    #[target_feature(enable = "avx2,fma")]
    unsafe fn replay_block<const M: u8, const S: bool>(
        d: &Drive<'_>,
        t_n: usize,
        zero_first: bool,
        z: &[f32],
        n: usize,
        states: &mut [f32],
    ) {
        let dims = if M == 1 || M == 2 { 2 } else { 1 };
        let row = t_n * dims;
        let w = t_n + 1;
        let stride = 5 * w;
        let mut terms = vec![[set(0.0); 4]; t_n];
        let mut zt = vec![set(0.0); row];
        let mut g = 0;
        while g * GROUP < n {
            let (lanes, zmask) = group_lanes(g, n, zero_first);
            // SAFETY: as in rollout_block; no deviations are written.
            unsafe { lane_major(&z[g * GROUP * row..], row, lanes, &mut zt) };
            // SAFETY: as in rollout_block.
            unsafe { group_terms::<M, S, false>(d, &zt, zmask, &mut [], &mut terms) };
            let sb = &mut states[g * GROUP * stride..];
            let mut st = d.x0;
            let mut buf = [[st.0; 8]; 5];
            buf[0][0] = st.0;
            buf[1][0] = st.1;
            buf[2][0] = st.2;
            buf[3][0] = st.3;
            buf[4][0] = st.4;
            let mut filled = 1;
            let mut t_chunk = 0;
            for tm in terms.iter() {
                st = advance::<M>(tm, st);
                buf[0][filled] = st.0;
                buf[1][filled] = st.1;
                buf[2][filled] = st.2;
                buf[3][filled] = st.3;
                buf[4][filled] = st.4;
                filled += 1;
                if filled == 8 {
                    flush(&buf, 8, t_chunk, w, lanes, sb);
                    t_chunk += 8;
                    filled = 0;
                }
            }
            if filled > 0 {
                flush(&buf, filled, t_chunk, w, lanes, sb);
            }
            g += 1;
        }
    }

    /// [`replay_block`] for `model`'s lane model.
    ///
    /// # Safety
    /// As [`replay_block`].
    #[target_feature(enable = "avx2,fma")]
    pub unsafe fn replay(
        model: &RolloutModel,
        x0: State,
        uf: &[f32],
        sigma: [f32; 2],
        zero_first: bool,
        z: &[f32],
        t_n: usize,
        states: &mut [f32],
    ) {
        let d = Drive::new(model, x0, uf, sigma, false);
        let n = states.len() / (5 * (t_n + 1));
        // SAFETY: the contract.
        unsafe {
            with_lane_model!(
                super::model_code(&model.vehicle),
                super::short_trig(model),
                replay_block(&d, t_n, zero_first, z, n, states)
            )
        }
    }

    /// The vectorised weights and update of [`super::weights_update`]; `costs` is padded with
    /// +inf to a multiple of eight.
    ///
    /// # Safety
    /// AVX2 + FMA; `dev.len() >= costs.len() * row`, `acc.len() >= row`.
    #[target_feature(enable = "avx2,fma")]
    pub unsafe fn weights_update(
        costs: &mut [f32],
        inv_lambda: f32,
        row: usize,
        dev: &[f32],
        acc: &mut [f64],
    ) -> Option<(f64, f64)> {
        let inf = set(f32::INFINITY);
        let mut mn = inf;
        for c in costs.chunks_exact(GROUP) {
            // SAFETY: eight floats.
            let v = unsafe { _mm256_loadu_ps(c.as_ptr()) };
            // Non-finite (inf, NaN) costs do not take part in the minimum.
            let fin = _mm256_cmp_ps::<_CMP_LT_OQ>(_mm256_andnot_ps(set(-0.0), v), inf);
            mn = _mm256_min_ps(mn, _mm256_blendv_ps(inf, v, fin));
        }
        let mut m8 = [0f32; GROUP];
        // SAFETY: eight floats.
        unsafe { _mm256_storeu_ps(m8.as_mut_ptr(), mn) };
        let min = m8.iter().copied().fold(f32::INFINITY, f32::min);
        if !min.is_finite() {
            return None;
        }
        let minv = set(min);
        let il = set(inv_lambda);
        // exp(-27.63) = 1e-12: smaller weights are dropped (flushed to 0, no denormals).
        let cut = set(-27.631_021);
        let mut sum = set(0.0);
        let mut sq = set(0.0);
        for c in costs.chunks_exact_mut(GROUP) {
            // SAFETY: eight floats.
            let v = unsafe { _mm256_loadu_ps(c.as_ptr()) };
            let fin = _mm256_cmp_ps::<_CMP_LT_OQ>(_mm256_andnot_ps(set(-0.0), v), inf);
            let a = _mm256_mul_ps(_mm256_sub_ps(minv, v), il);
            let keep = _mm256_and_ps(fin, _mm256_cmp_ps::<_CMP_GE_OQ>(a, cut));
            let wv = _mm256_and_ps(exp_neg(_mm256_max_ps(a, cut)), keep);
            sum = _mm256_add_ps(sum, wv);
            sq = _mm256_fmadd_ps(wv, wv, sq);
            // SAFETY: eight floats.
            unsafe { _mm256_storeu_ps(c.as_mut_ptr(), wv) };
        }
        let mut s8 = [0f32; GROUP];
        let mut q8 = [0f32; GROUP];
        // SAFETY: eight floats each.
        unsafe {
            _mm256_storeu_ps(s8.as_mut_ptr(), sum);
            _mm256_storeu_ps(q8.as_mut_ptr(), sq);
        }
        let total: f64 = s8.iter().map(|&v| v as f64).sum();
        let sqs: f64 = q8.iter().map(|&v| v as f64).sum();
        // Lane-wise partial sums of w * dev per control entry, in f32 registers per group.
        const ACC: usize = 64;
        let mut part = [set(0.0); ACC];
        for (j0, a) in (0..row).step_by(ACC).zip(acc.chunks_mut(ACC)) {
            let m = ACC.min(row - j0);
            part[..m].fill(set(0.0));
            for (gi, c) in costs.chunks_exact(GROUP).enumerate() {
                // SAFETY: eight floats.
                let wv = unsafe { _mm256_loadu_ps(c.as_ptr()) };
                if _mm256_movemask_ps(_mm256_cmp_ps::<_CMP_GT_OQ>(wv, set(0.0))) == 0 {
                    continue;
                }
                let base = (gi * row + j0) * GROUP;
                let d = &dev[base..base + m * GROUP];
                for (i, pv) in part.iter_mut().enumerate().take(m) {
                    // SAFETY: d holds m * 8 floats.
                    let dv = unsafe { _mm256_loadu_ps(d.as_ptr().add(i * GROUP)) };
                    *pv = _mm256_fmadd_ps(wv, dv, *pv);
                }
            }
            let mut tmp = [0f32; GROUP];
            for (i, o) in a.iter_mut().enumerate().take(m) {
                // SAFETY: eight floats.
                unsafe { _mm256_storeu_ps(tmp.as_mut_ptr(), part[i]) };
                *o = tmp.iter().map(|&v| v as f64).sum::<f64>() / total;
            }
        }
        Some((min as f64, total * total / sqs))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dynamics::Vehicle;

    #[test]
    fn vector_math_is_accurate() {
        if !available(SimdLevel::Avx2) {
            return;
        }
        #[cfg(target_arch = "x86_64")]
        {
            use std::arch::x86_64::*;
            #[target_feature(enable = "avx2,fma")]
            fn check() {
                let (mut es, mut el, mut ee) = (0f64, 0f64, 0f64);
                for i in 0..20_000 {
                    let v = (i as f32 / 20_000.0 - 0.5) * std::f32::consts::PI;
                    let (s, c) = avx2::sincos(_mm256_set1_ps(v));
                    let (s, c) = (_mm256_cvtss_f32(s) as f64, _mm256_cvtss_f32(c) as f64);
                    let vd = v as f64;
                    es = es.max((s - vd.sin()).abs()).max((c - vd.cos()).abs());
                    let x = 1e-9 + i as f32 / 20_000.0;
                    let l = _mm256_cvtss_f32(avx2::ln(_mm256_set1_ps(x))) as f64;
                    let lr = (x as f64).ln();
                    el = el.max((l - lr).abs() / lr.abs().max(1.0));
                    let a = -(i as f32) / 20_000.0 * 90.0;
                    let e = _mm256_cvtss_f32(avx2::exp_neg(_mm256_set1_ps(a))) as f64;
                    let r = (a as f64).exp();
                    if a >= -87.0 {
                        ee = ee.max((e - r).abs() / r);
                    } else {
                        assert_eq!(e, 0.0);
                    }
                }
                // Stated bounds: sin/cos 2e-7 absolute, ln 3e-7 absolute (relative past |ln| = 1),
                // exp 3e-7 relative.
                assert!(es < 2e-7, "sincos {es}");
                assert!(el < 3e-7, "ln {el}");
                assert!(ee < 3e-7, "exp {ee}");
            }
            // SAFETY: AVX2 + FMA detected.
            unsafe { check() };
        }
    }

    #[test]
    fn fast_normals_match_the_counter_streams() {
        use crate::sampler::noise::{counter_normals, philox_normals};
        if !available(SimdLevel::Avx2) {
            return;
        }
        for n in [0usize, 3, 32, 100, 3840] {
            let mut a = vec![0f32; n];
            let mut b = vec![0f32; n];
            philox_normals(SimdLevel::Scalar, 42, 7, 1, &mut a);
            philox_normals_fast(42, 7, 1, &mut b);
            for (x, y) in a.iter().zip(&b) {
                assert!((x - y).abs() <= 2e-6 * x.abs().max(1.0), "{x} {y}");
            }
        }
        let mut c = vec![0f32; 3840];
        let mut d = vec![0f32; 3840];
        philox_normals_fast(42, 7, 1, &mut c);
        philox_normals_fast(42, 7, 1, &mut d);
        assert_eq!(c, d);
        if !ars_available(SimdLevel::Avx2) {
            return;
        }
        // ARS: partial groups, odd rows, several chunks of four entry pairs.
        for (n, row) in [(1usize, 1usize), (7, 15), (8, 16), (19, 30), (256, 21)] {
            let mut a = vec![0f32; n * row];
            let mut b = vec![0f32; n * row];
            counter_normals(CounterRng::Ars, SimdLevel::Scalar, 42, 7, 1, row, &mut a);
            ars_normals_fast(42, 7, 1, row, &mut b);
            for (x, y) in a.iter().zip(&b) {
                assert!(
                    (x - y).abs() <= 2e-6 * x.abs().max(1.0),
                    "ARS {n} x {row}: {x} {y}"
                );
            }
        }
        // The 128-bit AES-NI kernel gives what the VAES one gives.
        if std::arch::is_x86_feature_detected!("vaes") {
            // SAFETY: AVX2, FMA, AES and VAES were detected.
            unsafe {
                let keys = avx2::ArsKeys::new(crate::sampler::noise::ars_key(42));
                let mut c = vec![std::arch::x86_64::_mm256_setzero_ps(); 21];
                let mut d = c.clone();
                for g in [0, 5] {
                    avx2::ars_group_vaes(&keys, [7, 0, 1], g, 21, &mut c);
                    avx2::ars_group_aesni(&keys, [7, 0, 1], g, 21, &mut d);
                    let bits = |v: &[avx2::F]| {
                        v.iter()
                            .flat_map(|x| std::mem::transmute::<avx2::F, [u32; 8]>(*x))
                            .collect::<Vec<u32>>()
                    };
                    assert_eq!(bits(&c), bits(&d));
                }
            }
        }
    }

    /// Every lane model twice: with limits the short sine and cosine series covers (the
    /// first four), and with wider ones that need the full series (the last four).
    fn every_vehicle() -> [Vehicle; 8] {
        [
            Vehicle::paper(),
            Vehicle::BicycleSpeed {
                wheelbase: 0.5,
                max_steer: 0.45,
                min_speed: -1.0,
                max_speed: 2.0,
            },
            Vehicle::Unicycle {
                max_turn_rate: 1.5,
                min_speed: -0.5,
                max_speed: 1.0,
            },
            Vehicle::Dubins {
                speed: 1.0,
                max_turn_rate: 1.0,
            },
            Vehicle::Bicycle {
                speed: 1.0,
                wheelbase: 0.324,
                max_steer: 0.8,
            },
            Vehicle::BicycleSpeed {
                wheelbase: 0.5,
                max_steer: 0.6,
                min_speed: -1.0,
                max_speed: 4.0,
            },
            Vehicle::Unicycle {
                max_turn_rate: 4.0,
                min_speed: -0.5,
                max_speed: 1.0,
            },
            Vehicle::Dubins {
                speed: 1.0,
                max_turn_rate: 3.5,
            },
        ]
    }

    /// Which vehicles take the short series at dt = 0.2: exactly the first four of
    /// [`every_vehicle`]; NaN or infinite limits never do.
    #[test]
    fn short_series_follows_the_limits() {
        for (i, v) in every_vehicle().iter().enumerate() {
            let m = RolloutModel::for_vehicle(v, 0.2).unwrap();
            assert_eq!(batch::short_trig(&m), i < 4, "{v:?}");
        }
        let mut m = RolloutModel::for_vehicle(&Vehicle::paper(), 0.2).unwrap();
        m.hi[0] = f32::NAN;
        assert!(!batch::short_trig(&m));
        m.hi[0] = f32::INFINITY;
        assert!(!batch::short_trig(&m));
    }

    /// The short series within 1e-7 of sin and cos over [-SHORT_TRIG_MAX, SHORT_TRIG_MAX],
    /// scalar and (where the CPU has it) AVX2.
    #[test]
    fn short_series_is_accurate() {
        let max = crate::simd::SHORT_TRIG_MAX;
        let mut worst = 0f64;
        for i in 0..=20_000 {
            let v = (i as f32 / 10_000.0 - 1.0) * max;
            let (s, c) = crate::simd::sincos_short(v);
            let vd = v as f64;
            worst = worst
                .max((s as f64 - vd.sin()).abs())
                .max((c as f64 - vd.cos()).abs());
        }
        assert!(worst < 1e-7, "scalar {worst}");
        if !available(SimdLevel::Avx2) {
            return;
        }
        #[cfg(target_arch = "x86_64")]
        {
            use std::arch::x86_64::*;
            #[target_feature(enable = "avx2,fma")]
            fn check(max: f32) -> f64 {
                let mut worst = 0f64;
                for i in 0..=20_000 {
                    let v = (i as f32 / 10_000.0 - 1.0) * max;
                    let (s, c) = avx2::sincos_short(_mm256_set1_ps(v));
                    let (s, c) = (_mm256_cvtss_f32(s) as f64, _mm256_cvtss_f32(c) as f64);
                    let vd = v as f64;
                    worst = worst.max((s - vd.sin()).abs()).max((c - vd.cos()).abs());
                }
                worst
            }
            // SAFETY: AVX2 + FMA detected.
            let worst = unsafe { check(max) };
            assert!(worst < 1e-7, "avx2 {worst}");
        }
    }

    /// The fused block against the reference path fed the same Philox normals (scaled,
    /// clamped, rolled out by `rollout_block`, scored by `PathCost::evaluate`), for every
    /// vehicle model, both `include_initial` settings, partial lane groups (37 and 21
    /// samples), a horizon that is not a multiple of the 8-state transpose (T = 40) and rows
    /// of unit normals that end mid-way through an 8-entry chunk (T = 21).
    /// Tolerance: states 1e-4 absolute, costs 1e-4 relative, identical collision flags,
    /// deviations 1e-5.
    #[test]
    fn fused_block_matches_the_reference_for_every_model() {
        use crate::control::rollout::{cost_block, rollout_block};
        use crate::cost::{PathCost, PathCostParams};
        use crate::trajectory::TrajBuffer;
        use crate::world::{Circle, Costmap, InflationParams};
        let cm = Costmap::from_circles(
            &[
                Circle {
                    x: 1.2,
                    y: 0.2,
                    r: 0.3,
                },
                Circle {
                    x: 0.5,
                    y: -0.8,
                    r: 0.25,
                },
            ],
            -2.0,
            -3.0,
            0.05,
            100,
            120,
            &InflationParams::default(),
        )
        .unwrap();
        let mut checked = 0;
        for include_initial in [false, true] {
            let params = PathCostParams {
                include_initial,
                ..PathCostParams::default()
            };
            let cost = PathCost::new(&cm, &[1.5, -0.5, 0.3], &params).unwrap();
            for v in every_vehicle() {
                let m = RolloutModel::for_vehicle(&v, 0.2).unwrap();
                let d = m.dims();
                // T = 21: rows that end mid-way through an 8-entry chunk.
                for (t_n, n) in [(40usize, 37usize), (21, 21)] {
                    let row = t_n * d;
                    let uf: Vec<f32> = (0..row)
                        .map(|j| m.clamp_f32(j, ((j * 7919 % 101) as f32 / 50.0 - 1.0) * 0.8))
                        .collect();
                    let sigma = [0.6f32, 0.5];
                    let x0 = [0.0, 0.0, 0.1];
                    for (block, level, rng) in [0usize, 3]
                        .into_iter()
                        .flat_map(|b| [(b, SimdLevel::Avx2), (b, SimdLevel::Scalar)])
                        .filter(|&(_, l)| l == SimdLevel::Scalar || available(l))
                        .flat_map(|(b, l)| [CounterRng::Philox, CounterRng::Ars].map(|g| (b, l, g)))
                    {
                        let p = FastBatch {
                            model: &m,
                            x0,
                            steps: t_n,
                            uf: &uf,
                            sigma,
                            clipped: true,
                            zero_first: true,
                            seed: 11,
                            rng,
                            cost: &cost,
                            level,
                        };
                        let mut z = vec![0f32; n * row];
                        let mut dev = vec![0f32; n.div_ceil(GROUP) * row * GROUP];
                        let mut states = TrajBuffer::new(n, t_n);
                        let mut evals = vec![Eval::default(); n];
                        run_block(&p, block, &mut z, &mut dev, &mut evals);
                        // The reference normals.
                        let mut zr = vec![0f32; n * row];
                        crate::sampler::noise::counter_normals(
                            rng,
                            SimdLevel::Scalar,
                            11,
                            block as u64,
                            0,
                            row,
                            &mut zr,
                        );
                        // The block writes no states; they are replayed from its noise (drawn
                        // again when ARS was drawn inside the rollout: the deviations below
                        // check those normals).
                        let zin = if noise_fused(rng, level) { &zr } else { &z };
                        replay_states(level, &m, x0, &uf, sigma, block == 0, zin, &mut states);
                        let mut ctl = vec![0f32; n * row];
                        for i in 0..n {
                            for j in 0..row {
                                let e = if block == 0 && i == 0 {
                                    0.0
                                } else {
                                    sigma[j % d] * zr[i * row + j]
                                };
                                ctl[i * row + j] = (uf[j] + e).max(m.lo[j % d]).min(m.hi[j % d]);
                            }
                        }
                        let mut rs = TrajBuffer::new(n, t_n);
                        let mut re = vec![Eval::default(); n];
                        rollout_block(&m, &x0, t_n, &ctl, rs.data_mut());
                        cost_block(&cost, t_n, rs.data_mut(), &ctl, d, &mut re);
                        assert!(re.iter().any(|e| e.collided), "{}", v.name());
                        for (a, b) in states.data_mut().iter().zip(rs.data_mut().iter()) {
                            assert!((a - b).abs() <= 1e-4, "{} {a} {b}", v.name());
                        }
                        crate::control::tests::assert_evals_close(&evals, &re, 1e-4, v.name());
                        for i in 0..n {
                            for j in 0..row {
                                let dv = dev[((i / GROUP) * row + j) * GROUP + i % GROUP];
                                let want = ctl[i * row + j] - uf[j];
                                assert!((dv - want).abs() <= 1e-5, "{} {i} {j}", v.name());
                            }
                        }
                        checked += 1;
                    }
                }
            }
        }
        assert_eq!(checked, if available(SimdLevel::Avx2) { 256 } else { 128 });
    }

    /// The MPPI step on the fast path (AVX2 kernels where available, and the portable ones)
    /// against the reference path of each counter-based generator (per-trajectory rollouts, f64 weights and update) on
    /// the bench scene: the command within 1e-4 rad, the replayed sample states within 1e-4;
    /// every run and every thread count give the same command bit for bit.
    #[test]
    fn fast_mppi_step_matches_the_counter_reference() {
        use crate::sampler::noise::NoiseRng;
        for rng in [NoiseRng::Philox, NoiseRng::Ars] {
            fast_step_matches(rng);
        }
    }

    fn fast_step_matches(rng: crate::sampler::noise::NoiseRng) {
        use crate::control::{ControllerConfig, ControllerKind, MppiCore};
        use crate::cost::{PathCost, PathCostParams};
        let (cm, start, goal) = crate::control::bench::scene().unwrap();
        let cost = PathCost::new(&cm, &goal, &PathCostParams::default()).unwrap();
        let run = |level: SimdLevel, threads: usize| {
            let mut cfg = ControllerConfig::new(ControllerKind::Mppi);
            cfg.mppi.samples = 2500; // ten blocks, the last one partial
            cfg.mppi.noise_rng = rng;
            cfg.mppi.simd = Some(level);
            let mut core = MppiCore::new(&cfg, cfg.mppi.gaussian_noise()).unwrap();
            core.rollouts.threads = Some(threads);
            let mut out = Vec::new();
            let mut first_states = Vec::new();
            let mut x = start;
            for tick in 0..5 {
                let info = core.solve(&x, &cost, 100 + tick);
                out.push((core.u.clone(), info.min_cost, info.effective_samples));
                if tick == 0 {
                    // The fast path replays these from its noise (see `replay_states`).
                    let b = core.sample_states();
                    first_states = (0..b.len())
                        .flat_map(|i| (0..=b.steps()).map(move |t| (i, t)))
                        .map(|(i, t)| b.state(i, t))
                        .collect();
                }
                x = core.model.step(&x, &core.u[..1]);
            }
            (out, first_states)
        };
        let (reference, reference_states) = run(SimdLevel::Reference, 1);
        // The AVX2 kernels where the CPU has them, and the portable ones.
        for level in [SimdLevel::Avx2, SimdLevel::Scalar] {
            if level == SimdLevel::Avx2 && !available(level) {
                continue;
            }
            let (fast, fast_states) = run(level, 1);
            assert_eq!(fast_states.len(), 2500 * 16);
            for (a, b) in fast_states.iter().zip(&reference_states) {
                for (p, q) in a.iter().zip(b) {
                    assert!((p - q).abs() <= 1e-4, "{level:?} {a:?} vs {b:?}");
                }
            }
            for ((uf, mf, ef), (ur, mr, er)) in fast.iter().zip(&reference) {
                for (a, b) in uf.iter().zip(ur) {
                    assert!((a - b).abs() <= 1e-4, "{rng:?} {level:?} {a} vs {b}");
                }
                assert!(
                    (mf - mr).abs() <= 1e-4 * mr.abs().max(1.0),
                    "{rng:?} {mf} vs {mr}"
                );
                assert!((ef - er).abs() <= 1e-3 * er, "{ef} vs {er}");
            }
            assert_eq!(fast, run(level, 1).0);
            assert_eq!(fast, run(level, 2).0);
        }
    }
}
