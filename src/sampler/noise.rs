//! Steering-noise distributions: Gaussian (MPPI) and normal x log-normal (log-MPPI), the latter
//! in both published parameterisations.
//!
//! With steering std `sigma` (rad) and X, Z ~ N(0, 1) independent:
//!
//! | kind | perturbation | effective std (RMS) |
//! |---|---|---|
//! | `gaussian` | `sigma X` | `sigma` |
//! | `log_normal_ros` (log-MPPI_ros, CU-MPPI release) | `sigma X exp(mu + s Z)`, `mu = exp(v/2)`, `s = sqrt(e^v (e^v - 1))`, `v = sigma` | `sigma exp(mu + s^2)` |
//! | `log_normal_generic` (MPPI-Generic) | `sigma X exp(sigma Z)` | `sigma exp(sigma^2)` |
//!
//! The ROS form passes the std where a variance is expected and then feeds the mean and std of
//! LN(0, v) to a sampler that wants the underlying normal's parameters (a "double transform"),
//! so at sigma = 0.1 its effective std is about 0.32 rad. It is kept as the default for
//! log-MPPI because it is what the log-MPPI paper and the CU-MPPI authors ran. Here `v` is tied
//! to the steering std (`v = sigma`); the released code derives it from the mean of its std
//! vector (0.1), and whether its 0.05 runs changed `v` too is not known.

use crate::simd::{LN2_HI, LN2_LO};
use rand::{Rng, RngCore};
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

/// xoshiro256++: a small, fast generator for the noise hot loop (about 4x cheaper per draw
/// than ChaCha8 here). Each sample block seeds one from its ChaCha8 [`crate::sampler::block_rng`]
/// stream, so results stay reproducible and independent of the thread count.
#[derive(Debug, Clone)]
pub struct FastRng {
    s: [u64; 4],
}

impl FastRng {
    /// Seed from another generator (four words; an all-zero state is avoided).
    pub fn from_rng<R: RngCore + ?Sized>(rng: &mut R) -> Self {
        let mut s = [0u64; 4];
        for w in s.iter_mut() {
            *w = rng.next_u64();
        }
        if s == [0; 4] {
            s[0] = 0x9E37_79B9_7F4A_7C15;
        }
        Self { s }
    }

    /// The generator for block `block` of a run seeded with `seed`.
    pub fn for_block(seed: u64, block: usize) -> Self {
        Self::from_rng(&mut crate::sampler::block_rng(seed, block))
    }
}

impl RngCore for FastRng {
    #[inline]
    fn next_u32(&mut self) -> u32 {
        (self.next_u64() >> 32) as u32
    }

    #[inline]
    fn next_u64(&mut self) -> u64 {
        let s = &mut self.s;
        let r = s[0].wrapping_add(s[3]).rotate_left(23).wrapping_add(s[0]);
        let t = s[1] << 17;
        s[2] ^= s[0];
        s[3] ^= s[1];
        s[1] ^= s[2];
        s[0] ^= s[3];
        s[2] ^= t;
        s[3] = s[3].rotate_left(45);
        r
    }

    fn fill_bytes(&mut self, dst: &mut [u8]) {
        for chunk in dst.chunks_mut(8) {
            let v = self.next_u64().to_le_bytes();
            chunk.copy_from_slice(&v[..chunk.len()]);
        }
    }
}

/// Which generator the MPPI family draws its noise with (`mppi.noise_rng`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum NoiseRng {
    /// [`FastRng`] (xoshiro256++ seeded per block from ChaCha8) with `rand_distr`'s ziggurat
    /// normals, one draw at a time. The default: the committed experiment results were made
    /// with it and reproduce bit for bit.
    #[default]
    Xoshiro,
    /// Philox4x32-10 counters and a vectorised Box-Muller transform ([`philox_normals`]),
    /// about 5x cheaper per sample; a different (equally valid) random stream.
    Philox,
    /// ARS-7 counters (AES rounds, [`ars4x32`]) and the same Box-Muller transform
    /// ([`counter_normals`]): cheaper again than Philox on CPUs with AES instructions; a
    /// third stream.
    Ars,
}

impl NoiseRng {
    /// The counter-based generator behind this choice, if it is one (the fast path's noise).
    pub fn counter(self) -> Option<CounterRng> {
        match self {
            NoiseRng::Xoshiro => None,
            NoiseRng::Philox => Some(CounterRng::Philox),
            NoiseRng::Ars => Some(CounterRng::Ars),
        }
    }
}

/// A counter-based generator: every output word is a pure function of (key, counter), so a
/// block of normals can be drawn in any order, on any thread, lanes in lock-step.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CounterRng {
    /// Philox4x32-10 ([`philox4x32`]).
    Philox,
    /// ARS-7 ([`ars4x32`]).
    Ars,
}

/// Philox4x32-10 (Salmon et al., "Parallel random numbers: as easy as 1, 2, 3", SC 2011):
/// four 32-bit outputs from a 128-bit counter and a 64-bit key.
///
/// Written by hand rather than taken from a crate because the point is a counter-based
/// generator whose lanes are independent pure functions of (key, counter): the block fill
/// below evaluates sixteen counters in lock-step, which LLVM turns into `vpmuludq` vectors
/// under each [`crate::simd`] level, and any sample can be regenerated from its index alone
/// (so the stream does not depend on the thread count or on the order blocks run in). The
/// crates that provide Philox generate one word at a time behind `RngCore`, which does not
/// vectorise.
#[inline(always)]
pub fn philox4x32(ctr: [u32; 4], key: [u32; 2]) -> [u32; 4] {
    let (mut c, mut k) = (ctr, key);
    for r in 0..10 {
        if r > 0 {
            k[0] = k[0].wrapping_add(PHILOX_W0);
            k[1] = k[1].wrapping_add(PHILOX_W1);
        }
        c = philox_round(c, k);
    }
    c
}

const PHILOX_M0: u32 = 0xD251_1F53;
const PHILOX_M1: u32 = 0xCD9E_8D57;
const PHILOX_W0: u32 = 0x9E37_79B9;
const PHILOX_W1: u32 = 0xBB67_AE85;

#[inline(always)]
fn philox_round(c: [u32; 4], k: [u32; 2]) -> [u32; 4] {
    let p0 = PHILOX_M0 as u64 * c[0] as u64;
    let p1 = PHILOX_M1 as u64 * c[2] as u64;
    [
        (p1 >> 32) as u32 ^ c[1] ^ k[0],
        p1 as u32,
        (p0 >> 32) as u32 ^ c[3] ^ k[1],
        p0 as u32,
    ]
}

/// Rounds of ARS the noise uses: Random123's default, a safety margin over the five that
/// Salmon et al. found to pass BigCrush.
pub const ARS_ROUNDS: usize = 7;

/// The Weyl increments of ARS's key schedule (golden ratio and sqrt(3) - 1, as 64-bit
/// fractions), added to the key's low and high 64-bit halves every round.
pub const ARS_WEYL: [u64; 2] = [0x9E37_79B9_7F4A_7C15, 0xBB67_AE85_84CA_A73B];

/// The round keys of ARS with `rounds` rounds: `key + i * ARS_WEYL` (two 64-bit halves,
/// wrapping), `i = 0..=rounds`, as four little-endian words each.
pub fn ars_round_keys(key: [u32; 4], rounds: usize) -> Vec<[u32; 4]> {
    let mut lo = key[0] as u64 | (key[1] as u64) << 32;
    let mut hi = key[2] as u64 | (key[3] as u64) << 32;
    let mut v = Vec::with_capacity(rounds + 1);
    for i in 0..=rounds {
        if i > 0 {
            lo = lo.wrapping_add(ARS_WEYL[0]);
            hi = hi.wrapping_add(ARS_WEYL[1]);
        }
        v.push([lo as u32, (lo >> 32) as u32, hi as u32, (hi >> 32) as u32]);
    }
    v
}

fn ars_block(w: [u32; 4]) -> aes::Block {
    let mut b = aes::Block::default();
    for (i, x) in w.iter().enumerate() {
        b[4 * i..4 * i + 4].copy_from_slice(&x.to_le_bytes());
    }
    b
}

fn ars_words(b: &aes::Block) -> [u32; 4] {
    std::array::from_fn(|i| {
        u32::from_le_bytes([b[4 * i], b[4 * i + 1], b[4 * i + 2], b[4 * i + 3]])
    })
}

/// ARS (Salmon et al., "Parallel random numbers: as easy as 1, 2, 3", SC 2011) of eight
/// counters with the round keys `keys` ([`ars_round_keys`]): the counter XOR the first key,
/// then one AES round per further key, the last without MixColumns (x86's `aesenc` /
/// `aesenclast`). The AES rounds are the `aes` crate's (AES-NI or ARMv8 instructions where
/// the CPU has them, software otherwise).
pub fn ars8(ctrs: &[[u32; 4]; 8], keys: &[[u32; 4]]) -> [[u32; 4]; 8] {
    assert!(keys.len() >= 2, "ARS has at least one round");
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("aes") {
        // SAFETY: AES-NI was detected.
        return unsafe { ars8_aesni(ctrs, keys) };
    }
    ars8_crate(ctrs, keys)
}

/// [`ars8`] with AES-NI: `aesenc` and `aesenclast` themselves, eight counters in flight
/// (the crate's round functions pass every block and key through memory, which made the
/// portable path's noise 1.5x slower than Philox's).
///
/// # Safety
/// The CPU must have AES-NI.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "aes,sse2")]
unsafe fn ars8_aesni(ctrs: &[[u32; 4]; 8], keys: &[[u32; 4]]) -> [[u32; 4]; 8] {
    use std::arch::x86_64::*;
    // SAFETY: every [u32; 4] is 16 readable or writable bytes (unaligned loads and stores).
    unsafe {
        let load = |w: &[u32; 4]| _mm_loadu_si128(w.as_ptr().cast());
        let k0 = load(&keys[0]);
        let mut v: [__m128i; 8] = std::array::from_fn(|j| _mm_xor_si128(load(&ctrs[j]), k0));
        let (last, mid) = keys[1..].split_last().expect("checked above");
        for k in mid {
            let k = load(k);
            for x in v.iter_mut() {
                *x = _mm_aesenc_si128(*x, k);
            }
        }
        let kl = load(last);
        let mut out = [[0u32; 4]; 8];
        for (o, x) in out.iter_mut().zip(v) {
            _mm_storeu_si128(o.as_mut_ptr().cast(), _mm_aesenclast_si128(x, kl));
        }
        out
    }
}

/// [`ars8`] with the `aes` crate's round functions (ARMv8 instructions or constant-time
/// software).
fn ars8_crate(ctrs: &[[u32; 4]; 8], keys: &[[u32; 4]]) -> [[u32; 4]; 8] {
    use aes::hazmat::{cipher_round_par, inv_mix_columns};
    let (last, mid) = keys[1..].split_last().expect("ARS has at least one round");
    let mut v: aes::Block8 = Default::default();
    for (b, c) in v.iter_mut().zip(ctrs) {
        *b = ars_block(std::array::from_fn(|i| c[i] ^ keys[0][i]));
    }
    for k in mid {
        let kb = ars_block(*k);
        let ks: aes::Block8 = std::array::from_fn(|_| kb).into();
        cipher_round_par(&mut v, &ks);
    }
    // aesenclast = ShiftRows and SubBytes then the key: a full round with a zero key, its
    // MixColumns undone.
    let zero: aes::Block8 = Default::default();
    cipher_round_par(&mut v, &zero);
    let lw = *last;
    std::array::from_fn(|j| {
        let mut b = v[j];
        inv_mix_columns(&mut b);
        let w = ars_words(&b);
        std::array::from_fn(|i| w[i] ^ lw[i])
    })
}

/// ARS-`rounds` of one counter (`ars4x32` of Random123 with R = `rounds`): four 32-bit
/// outputs from a 128-bit counter and a 128-bit key.
///
/// # Panics
/// If `rounds` is 0.
pub fn ars4x32_rounds(ctr: [u32; 4], key: [u32; 4], rounds: usize) -> [u32; 4] {
    assert!(rounds > 0, "ARS needs at least one round");
    let keys = ars_round_keys(key, rounds);
    ars8(&[ctr; 8], &keys)[0]
}

/// ARS-7 ([`ARS_ROUNDS`]) of one counter.
pub fn ars4x32(ctr: [u32; 4], key: [u32; 4]) -> [u32; 4] {
    ars4x32_rounds(ctr, key, ARS_ROUNDS)
}

/// The ARS key of a noise seed (its two halves, then zeros).
pub fn ars_key(seed: u64) -> [u32; 4] {
    [seed as u32, (seed >> 32) as u32, 0, 0]
}

/// Natural log of a positive normal f32 (Cephes `logf`: exponent split and a degree-9
/// polynomial; max error about 1 ulp over the range the transform uses). No libm call, so it
/// vectorises.
#[inline(always)]
pub fn ln_f32(x: f32) -> f32 {
    let bits = x.to_bits();
    let mut e = ((bits >> 23) & 0xff) as i32 - 126;
    let mut m = f32::from_bits((bits & 0x007f_ffff) | 0x3f00_0000); // [0.5, 1)
    let small = m < std::f32::consts::FRAC_1_SQRT_2;
    e -= i32::from(small);
    m = if small { m + m - 1.0 } else { m - 1.0 };
    let z = m * m;
    let mut y = crate::simd::horner(m, &LN_POLY);
    y = y * m * z;
    let ef = e as f32;
    y += LN2_LO * ef;
    y += -0.5 * z;
    m + y + LN2_HI * ef
}

/// Polynomial of Cephes `logf` in the reduced mantissa m, lowest order first (ln(1 + m) = m
/// - m^2 / 2 + m^3 (p0 + p1 m + ...)): [`ln_f32`] and the AVX2 kernels' `ln`.
pub const LN_POLY: [f32; 9] = [
    3.333_333e-1,
    -2.499_999_4e-1,
    2.000_071_4e-1,
    -1.666_805_8e-1,
    1.424_932_3e-1,
    -1.242_014_1e-1,
    1.167_699_9e-1,
    -1.151_461e-1,
    7.037_683_6e-2,
];

/// Two standard normals from two Philox words (Box-Muller). `a` gives the radius (its top
/// 31 bits, `u1` in (0, 1], so the largest |z| is sqrt(-2 ln 2^-32) = 6.66) and, in its lowest
/// bit, the sign of the cosine; `b` gives the angle (top 24 bits, uniform on [-pi/2, pi/2)).
/// A uniform half-circle angle with an independent random mirror is a uniform angle.
#[inline(always)]
pub fn box_muller(a: u32, b: u32) -> (f32, f32) {
    let u1 = ((a >> 1) as i32 as f32 + 0.5) * (1.0 / 2_147_483_648.0);
    let r = (-2.0 * ln_f32(u1)).sqrt();
    let phi = ((b >> 8) as i32 as f32 * (1.0 / 16_777_216.0) - 0.5) * std::f32::consts::PI;
    let (s, c) = crate::simd::sincos_small(phi);
    let c = if a & 1 == 1 { -c } else { c };
    (r * c, r * s)
}

/// Counters per lane group of [`philox_normals`] (each gives four normals).
const PHILOX_GROUP: usize = crate::simd::LANES;

#[inline(always)]
#[allow(clippy::needless_range_loop)] // lane loops index several arrays in lock-step
fn philox_normals_body(key: [u32; 2], block: u64, stream: u32, out: &mut [f32]) {
    let (b0, b1) = (block as u32, (block >> 32) as u32);
    let per_group = 4 * PHILOX_GROUP;
    let mut chunks = out.chunks_exact_mut(per_group);
    let mut g = 0u32;
    for chunk in &mut chunks {
        let mut w = [[0u32; PHILOX_GROUP]; 4];
        for l in 0..PHILOX_GROUP {
            let ctr = [g * PHILOX_GROUP as u32 + l as u32, b0, b1, stream];
            let r = philox4x32(ctr, key);
            w[0][l] = r[0];
            w[1][l] = r[1];
            w[2][l] = r[2];
            w[3][l] = r[3];
        }
        let mut z = [[0f32; PHILOX_GROUP]; 4];
        for l in 0..PHILOX_GROUP {
            let (z0, z1) = box_muller(w[0][l], w[1][l]);
            let (z2, z3) = box_muller(w[2][l], w[3][l]);
            z[0][l] = z0;
            z[1][l] = z1;
            z[2][l] = z2;
            z[3][l] = z3;
        }
        // Counter i's four normals are samples 4i..4i+4 of the block.
        for l in 0..PHILOX_GROUP {
            for (q, zq) in z.iter().enumerate() {
                chunk[4 * l + q] = zq[l];
            }
        }
        g += 1;
    }
    let rest = chunks.into_remainder();
    let base = g * PHILOX_GROUP as u32;
    for (i, quad) in rest.chunks_mut(4).enumerate() {
        let r = philox4x32([base + i as u32, b0, b1, stream], key);
        let (z0, z1) = box_muller(r[0], r[1]);
        let (z2, z3) = box_muller(r[2], r[3]);
        for (o, z) in quad.iter_mut().zip([z0, z1, z2, z3]) {
            *o = z;
        }
    }
}

crate::simd_dispatch!(
    fn philox_dispatch(key: [u32; 2], block: u64, stream: u32, out: &mut [f32]) => philox_normals_body
);

/// Fill `out` with standard normals: entry `i` is a pure function of `(seed, block, stream,
/// i)` (Philox counter `[i / 4, block, stream]`, key `seed`), so a block's samples do not
/// depend on thread counts, on the SIMD level (every level performs the same f32 operations)
/// or on which other blocks were drawn. `stream` separates independent draws of one block
/// (e.g. the two factors of normal x log-normal noise).
pub fn philox_normals(
    level: crate::simd::SimdLevel,
    seed: u64,
    block: u64,
    stream: u32,
    out: &mut [f32],
) {
    assert!(
        out.len() <= 4 * u32::MAX as usize,
        "philox_normals: block too large"
    );
    philox_dispatch(
        level,
        [seed as u32, (seed >> 32) as u32],
        block,
        stream,
        out,
    );
}

/// Where ARS's lane-major stream puts lane `l` of an 8-sample group: (counter offset, word
/// pair) of the four counters of one entry pair. It is the order in which two AVX2 vectors of
/// two counters each, split into their even and odd words, hold the pairs (see
/// [`ars_rows`]).
pub const ARS_LANE: [(usize, usize); 8] = [
    (0, 0),
    (0, 1),
    (2, 0),
    (2, 1),
    (1, 0),
    (1, 1),
    (3, 0),
    (3, 1),
];

/// ARS normals of one block of samples with `row` entries each, sample-major in `out`
/// (`out.len() / row` samples): sample `i`'s entries `2 p` and `2 p + 1` come from the group
/// `g = i / 8` and entry pair `p`, whose four counters are `[4 (g ceil(row / 2) + p) + c,
/// block lo, block hi, stream]`, `c < 4`; lane `i % 8` takes the word pair [`ARS_LANE`] names
/// and [`box_muller`] gives its cosine normal to entry `2 p` and its sine normal to `2 p + 1`.
/// So eight samples' normals of an entry come from one pass of the AES rounds over four
/// counters, in the lanes the fast path's rollout wants them, with no transpose.
///
/// # Panics
/// If `row` is 0, `out.len()` is not a multiple of it, or the block is too large.
pub fn ars_rows(
    level: crate::simd::SimdLevel,
    keys: &[[u32; 4]],
    block: u64,
    stream: u32,
    row: usize,
    out: &mut [f32],
) {
    assert!(
        row > 0 && out.len().is_multiple_of(row),
        "ars_rows: bad row"
    );
    let n = out.len() / row;
    assert!(
        n.div_ceil(8) * row.div_ceil(2) * 4 <= u32::MAX as usize,
        "ars_rows: block too large"
    );
    assert!(keys.len() >= 2, "ARS has at least one round");
    ars_rows_dispatch(level, keys, block, stream, row, out);
}

#[inline(always)]
fn ars_rows_body(keys: &[[u32; 4]], block: u64, stream: u32, row: usize, out: &mut [f32]) {
    let n = out.len() / row;
    let mut zl = vec![[0f32; 8]; row];
    for g in 0..n.div_ceil(8) {
        ars_group_lanes(keys, block, stream, g, row, &mut zl);
        for (l, o) in out[8 * g * row..].chunks_exact_mut(row).take(8).enumerate() {
            for (v, z) in o.iter_mut().zip(&zl) {
                *v = z[l];
            }
        }
    }
}

/// The [`ars_rows`] normals of group `g` (samples `8 g .. 8 g + 8`) lane-major: `out[j][l]` is
/// entry `j` of sample `8 g + l` (`out` holds `row` arrays).
#[inline(always)]
#[allow(clippy::needless_range_loop)] // lane loops index several arrays in lock-step
pub fn ars_group_lanes(
    keys: &[[u32; 4]],
    block: u64,
    stream: u32,
    g: usize,
    row: usize,
    out: &mut [[f32; 8]],
) {
    let half = row.div_ceil(2);
    let (b0, b1) = (block as u32, (block >> 32) as u32);
    // Two entry pairs (eight counters) per pass of the AES rounds.
    for p0 in (0..half).step_by(2) {
        let ctrs =
            std::array::from_fn(|q| [(4 * (g * half + p0 + q / 4) + q % 4) as u32, b0, b1, stream]);
        let w = ars8(&ctrs, keys);
        for h in 0..2.min(half - p0) {
            let (mut a, mut b) = ([0u32; 8], [0u32; 8]);
            for l in 0..8 {
                let (c, pair) = ARS_LANE[l];
                a[l] = w[4 * h + c][2 * pair];
                b[l] = w[4 * h + c][2 * pair + 1];
            }
            // A lane loop, vectorised at each SIMD level (the same f32 operations).
            let (mut zc, mut zs) = ([0f32; 8], [0f32; 8]);
            for l in 0..8 {
                (zc[l], zs[l]) = box_muller(a[l], b[l]);
            }
            let j = 2 * (p0 + h);
            out[j] = zc;
            if j + 1 < row {
                out[j + 1] = zs;
            }
        }
    }
}

crate::simd_dispatch!(
    fn ars_rows_dispatch(
        keys: &[[u32; 4]],
        block: u64,
        stream: u32,
        row: usize,
        out: &mut [f32],
    ) => ars_rows_body
);

/// Fill `out` (samples of `row` entries, sample-major) with standard normals from the
/// counter-based generator `gen`: Philox's stream is [`philox_normals`] (entry `i` from
/// counter `i / 4`, whatever `row` is); ARS's is [`ars_rows`] (laid out for eight-sample
/// groups). Either is a pure function of `(gen, seed, block, stream, row)` and the entry's
/// place, the same on every SIMD level and thread count.
pub fn counter_normals(
    gen: CounterRng,
    level: crate::simd::SimdLevel,
    seed: u64,
    block: u64,
    stream: u32,
    row: usize,
    out: &mut [f32],
) {
    match gen {
        CounterRng::Philox => philox_normals(level, seed, block, stream, out),
        CounterRng::Ars => {
            let keys = ars_round_keys(ars_key(seed), ARS_ROUNDS);
            ars_rows(level, &keys, block, stream, row, out)
        }
    }
}

/// Which log-normal parameterisation log-MPPI noise uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum LogNormalKind {
    /// log-MPPI_ros / CU-MPPI release: `exp(N(mu, s^2))` with the double transform.
    #[default]
    Ros,
    /// MPPI-Generic: `exp(N(0, sigma^2))`.
    Generic,
}

/// A steering-noise distribution with its std already applied.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Noise {
    /// `sigma X`.
    Gaussian {
        /// Std (rad).
        sigma: f32,
    },
    /// `sigma X exp(mu + s Z)`.
    NormalLogNormal {
        /// Std of the normal factor (rad).
        sigma: f32,
        /// Mean of the log of the multiplier.
        mu: f32,
        /// Std of the log of the multiplier.
        s: f32,
    },
}

impl Noise {
    /// Gaussian noise of std `sigma`.
    pub fn gaussian(sigma: f64) -> Self {
        Noise::Gaussian {
            sigma: sigma as f32,
        }
    }

    /// Normal x log-normal noise of normal std `sigma` in parameterisation `kind`.
    pub fn log_normal(sigma: f64, kind: LogNormalKind) -> Self {
        let (mu, s) = match kind {
            LogNormalKind::Ros => {
                let v = sigma;
                ((v / 2.0).exp(), (v.exp() * (v.exp() - 1.0)).max(0.0).sqrt())
            }
            LogNormalKind::Generic => (0.0, sigma),
        };
        Noise::NormalLogNormal {
            sigma: sigma as f32,
            mu: mu as f32,
            s: s as f32,
        }
    }

    /// Root-mean-square of the perturbation (its std, since it is zero-mean).
    pub fn effective_std(&self) -> f64 {
        match *self {
            Noise::Gaussian { sigma } => sigma as f64,
            Noise::NormalLogNormal { sigma, mu, s } => {
                // E[(X e^{mu + sZ})^2] = e^{2 mu + 2 s^2}.
                sigma as f64 * (mu as f64 + (s as f64).powi(2)).exp()
            }
        }
    }

    /// The perturbation from standard normals `x` and `z` (`z` unused by Gaussian noise):
    /// what [`Noise::sample`] computes from its two draws.
    #[inline(always)]
    pub fn from_normals(&self, x: f32, z: f32) -> f32 {
        match *self {
            Noise::Gaussian { sigma } => sigma * x,
            Noise::NormalLogNormal { sigma, mu, s } => sigma * x * (mu + s * z).exp(),
        }
    }

    /// Whether a draw needs the second normal `z` of [`Noise::from_normals`].
    pub fn needs_two_normals(&self) -> bool {
        matches!(self, Noise::NormalLogNormal { .. })
    }

    /// One draw.
    #[inline]
    pub fn sample<R: Rng + ?Sized>(&self, rng: &mut R) -> f32 {
        match *self {
            Noise::Gaussian { sigma } => {
                let x: f32 = StandardNormal.sample(rng);
                sigma * x
            }
            Noise::NormalLogNormal { sigma, mu, s } => {
                let x: f32 = StandardNormal.sample(rng);
                let z: f32 = StandardNormal.sample(rng);
                sigma * x * (mu + s * z).exp()
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sampler::block_rng;
    use crate::simd::SimdLevel;

    #[test]
    fn effective_std_matches_samples() {
        for noise in [
            Noise::gaussian(0.1),
            Noise::log_normal(0.1, LogNormalKind::Ros),
            Noise::log_normal(0.1, LogNormalKind::Generic),
        ] {
            let mut rng = block_rng(3, 0);
            let n = 400_000;
            let ms: f64 = (0..n)
                .map(|_| (noise.sample(&mut rng) as f64).powi(2))
                .sum::<f64>()
                / n as f64;
            let rel = (ms.sqrt() - noise.effective_std()).abs() / noise.effective_std();
            assert!(
                rel < 0.02,
                "{noise:?}: {} vs {}",
                ms.sqrt(),
                noise.effective_std()
            );
        }
        // The documented ROS figure: about 0.32 rad at sigma = 0.1.
        let e = Noise::log_normal(0.1, LogNormalKind::Ros).effective_std();
        assert!((e - 0.321).abs() < 0.002, "{e}");
    }

    #[test]
    fn philox_known_answers() {
        // Random123 kat_vectors, philox4x32 with 10 rounds.
        assert_eq!(
            philox4x32([0; 4], [0; 2]),
            [0x6627_e8d5, 0xe169_c58d, 0xbc57_ac4c, 0x9b00_dbd8]
        );
        assert_eq!(
            philox4x32([u32::MAX; 4], [u32::MAX; 2]),
            [0x408f_276d, 0x41c8_3b0e, 0xa20b_c7c6, 0x6d54_51fd]
        );
        assert_eq!(
            philox4x32(
                [0x243f_6a88, 0x85a3_08d3, 0x1319_8a2e, 0x0370_7344],
                [0xa409_3822, 0x299f_31d0]
            ),
            [0xd16c_fe09, 0x94fd_cceb, 0x5001_e420, 0x2412_6ea1]
        );
    }

    #[test]
    fn ars_known_answers() {
        // The AES-NI and the crate's round functions agree.
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("aes") {
            let keys = ars_round_keys([5, 6, 7, 8], 10);
            let ctrs: [[u32; 4]; 8] = std::array::from_fn(|l| [l as u32, 9, u32::MAX, 3]);
            // SAFETY: AES-NI was detected.
            assert_eq!(
                unsafe { ars8_aesni(&ctrs, &keys) },
                ars8_crate(&ctrs, &keys)
            );
        }
        // Random123 kat_vectors, ars4x32 with 10 rounds.
        assert_eq!(
            ars4x32_rounds([0; 4], [0; 4], 10),
            [0x8d73_ee19, 0x5064_01ef, 0x13c2_dbe4, 0x0cbe_9c0d]
        );
        assert_eq!(
            ars4x32_rounds(
                [0x243f_6a88, 0x85a3_08d3, 0x1319_8a2e, 0x0370_7344],
                [0xa409_3822, 0x299f_31d0, 0x082e_fa98, 0xec4e_6c89],
                10
            ),
            [0xa516_e7d6, 0x8357_ad74, 0x5b59_b3ec, 0x8763_fff3]
        );
        assert_eq!(
            ars4x32_rounds([u32::MAX; 4], [u32::MAX, u32::MAX, 0, 0], 10),
            [0xbb37_43b1, 0x9f63_5551, 0xecbc_87fc, 0xa194_78a9]
        );
        // The eight-counter form is eight single counters.
        let keys = ars_round_keys(ars_key(99), ARS_ROUNDS);
        let ctrs: [[u32; 4]; 8] = std::array::from_fn(|l| [l as u32 * 77, 1, 2, 3]);
        let r = ars8(&ctrs, &keys);
        for (c, w) in ctrs.iter().zip(r) {
            assert_eq!(ars4x32(*c, ars_key(99)), w);
        }
    }

    #[test]
    fn ln_is_accurate() {
        let mut worst = 0.0f64;
        for i in 0..200_000u32 {
            let x = ((i.wrapping_mul(2_654_435_761) >> 1) as f32 + 0.5) / 2_147_483_648.0;
            let e = (ln_f32(x) as f64 - (x as f64).ln()).abs();
            worst = worst.max(e / (x as f64).ln().abs().max(1e-3));
        }
        assert!(worst < 1e-6, "{worst}");
        assert!(ln_f32(1.0).abs() < 1e-7);
    }

    fn gen_normals(
        gen: CounterRng,
        level: SimdLevel,
        seed: u64,
        block: u64,
        stream: u32,
        n: usize,
    ) -> Vec<f32> {
        // Samples of 16 entries (`n` is a multiple of 16).
        let mut v = vec![0.0; n];
        counter_normals(gen, level, seed, block, stream, 16, &mut v);
        v
    }

    const GENS: [CounterRng; 2] = [CounterRng::Philox, CounterRng::Ars];

    #[test]
    fn counter_normals_are_standard_normal() {
        for gen in GENS {
            standard_normal(gen);
        }
    }

    fn standard_normal(gen: CounterRng) {
        let n = 1 << 21;
        let z = gen_normals(gen, SimdLevel::current(), 7, 3, 0, n);
        let mean = z.iter().map(|&v| v as f64).sum::<f64>() / n as f64;
        let var = z.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / n as f64;
        let kurt = z.iter().map(|&v| (v as f64 - mean).powi(4)).sum::<f64>() / n as f64;
        // Standard errors: mean 1/sqrt(n) = 7e-4, variance sqrt(2/n) = 1e-3, 4th moment 0.007.
        assert!(mean.abs() < 4e-3, "{gen:?} mean {mean}");
        assert!((var - 1.0).abs() < 5e-3, "{gen:?} var {var}");
        assert!((kurt - 3.0).abs() < 0.05, "{gen:?} kurtosis {kurt}");
        // Tail mass beyond 2 and 3 sigma.
        let p2 = z.iter().filter(|v| v.abs() > 2.0).count() as f64 / n as f64;
        let p3 = z.iter().filter(|v| v.abs() > 3.0).count() as f64 / n as f64;
        assert!((p2 - 0.0455).abs() < 1.5e-3, "{p2}");
        assert!((p3 - 0.0027).abs() < 3e-4, "{p3}");
        assert!(z.iter().all(|v| v.is_finite() && v.abs() < 6.7));
    }

    /// Sample correlation of two equally long sequences.
    fn corr(a: &[f32], b: &[f32]) -> f64 {
        let n = a.len() as f64;
        let (ma, mb) = (
            a.iter().map(|&v| v as f64).sum::<f64>() / n,
            b.iter().map(|&v| v as f64).sum::<f64>() / n,
        );
        let mut sab = 0.0;
        let mut saa = 0.0;
        let mut sbb = 0.0;
        for (&x, &y) in a.iter().zip(b) {
            let (x, y) = (x as f64 - ma, y as f64 - mb);
            sab += x * y;
            saa += x * x;
            sbb += y * y;
        }
        sab / (saa * sbb).sqrt()
    }

    #[test]
    fn counter_normals_are_independent_across_lanes_blocks_streams_and_seeds() {
        for gen in GENS {
            independent(gen);
        }
    }

    fn independent(gen: CounterRng) {
        let n = 1 << 18;
        // 5 standard errors of a correlation estimate from n pairs.
        let tol = 5.0 / (n as f64).sqrt();
        let normals =
            |level, seed, block, stream, n| gen_normals(gen, level, seed, block, stream, n);
        let a = normals(SimdLevel::current(), 1, 0, 0, n);
        for (what, b) in [
            ("block", normals(SimdLevel::current(), 1, 1, 0, n)),
            ("stream", normals(SimdLevel::current(), 1, 0, 1, n)),
            ("seed", normals(SimdLevel::current(), 2, 0, 0, n)),
        ] {
            let r = corr(&a, &b);
            assert!(r.abs() < tol, "{gen:?} {what}: {r}");
        }
        // Within one block: neighbours (the two outputs of one Box-Muller pair, the four of
        // one counter, adjacent counters = adjacent SIMD lanes) and one group apart.
        for lag in [1, 2, 3, 4, 5, 63, 64, 65] {
            let r = corr(&a[..n - lag], &a[lag..]);
            assert!(r.abs() < tol, "{gen:?} lag {lag}: {r}");
            // Squares too: Box-Muller pairs share a radius, which would show here.
            let sq = |v: &[f32]| v.iter().map(|x| x * x).collect::<Vec<_>>();
            let r2 = corr(&sq(&a[..n - lag]), &sq(&a[lag..]));
            assert!(r2.abs() < tol, "lag {lag} squares: {r2}");
        }
        assert_eq!(a, normals(SimdLevel::current(), 1, 0, 0, n));
    }

    #[test]
    fn counter_normals_agree_on_every_level_and_any_split() {
        for gen in GENS {
            agree_on_every_level(gen);
        }
    }

    fn agree_on_every_level(gen: CounterRng) {
        let normals =
            |level, seed, block, stream, n| gen_normals(gen, level, seed, block, stream, n);
        // 63 samples of 16: not a multiple of Philox's 64-normal group or ARS's 8 samples.
        let n = 1008;
        let reference = normals(SimdLevel::Scalar, 11, 5, 0, n);
        for level in SimdLevel::ALL {
            assert_eq!(normals(level, 11, 5, 0, n), reference, "{gen:?} {level:?}");
        }
        // A prefix of samples is the same samples (an entry depends on its place only).
        assert_eq!(
            normals(SimdLevel::current(), 11, 5, 0, 80)[..],
            reference[..80]
        );
    }

    #[test]
    fn ars_rows_follow_their_layout() {
        // Entries 2p, 2p + 1 of sample i are the Box-Muller pair ARS_LANE names of the four
        // counters of group i / 8 and pair p; an odd row drops the last sine.
        let keys = ars_round_keys(ars_key(5), ARS_ROUNDS);
        for row in [1usize, 2, 7, 16] {
            let n = 19;
            let mut out = vec![0f32; n * row];
            ars_rows(SimdLevel::Scalar, &keys, 3, 2, row, &mut out);
            let half = row.div_ceil(2);
            for i in 0..n {
                for j in 0..row {
                    let (g, p) = (i / 8, j / 2);
                    let (c, pair) = ARS_LANE[i % 8];
                    let w = ars4x32([(4 * (g * half + p) + c) as u32, 3, 0, 2], ars_key(5));
                    let (zc, zs) = box_muller(w[2 * pair], w[2 * pair + 1]);
                    let want = if j % 2 == 0 { zc } else { zs };
                    assert_eq!(out[i * row + j], want, "row {row} sample {i} entry {j}");
                }
            }
        }
        // Philox ignores the row.
        let mut a = vec![0f32; 60];
        let mut b = vec![0f32; 60];
        counter_normals(CounterRng::Philox, SimdLevel::Scalar, 1, 2, 0, 6, &mut a);
        philox_normals(SimdLevel::Scalar, 1, 2, 0, &mut b);
        assert_eq!(a, b);
    }
}
