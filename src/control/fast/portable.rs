//! The fast path's kernels in plain Rust, for CPUs without AVX2 + FMA (aarch64, older x86-64)
//! and for a forced `scalar` level: the same two passes per group as the AVX2 kernels (the
//! state-independent terms of every step, then the state recurrence with J), the same
//! lane-major deviations and weighted update, and no sample states written by the step.
//!
//! Groups are [`L`] = [`GROUP`] samples wide, half the AVX2 kernels' [`PATH_LANES`]: at
//! SSE2 or NEON an 8-lane array is two registers, so the five state arrays and the step terms
//! of a group fit the register file where 16-lane ones spilled. J is
//! [`PathCost::lanes_state`] at that width, the lane form of the paper's cost shared with the
//! bit-identical lane kernels; every loop runs over
//! fixed-size lane arrays with no libm call, so LLVM vectorises them for the build's baseline
//! (SSE2 on x86-64, NEON on aarch64). There is no FMA here, so results match the AVX2 kernels
//! to a tolerance, not bit for bit.

use super::batch::{model_code, short_trig, with_lane_model, DriveConsts, FastBatch, GROUP};
use crate::control::rollout::RolloutModel;
use crate::cost::{Eval, PathCost, PathLanes};
use crate::dynamics::State;
use crate::simd::{
    horner, lane_mask, lane_pick, sincos_short, sincos_small, EXP_POLY, LN2_HI, LN2_LO,
};

/// Lanes per group of the portable kernels (see the module's comment).
const L: usize = GROUP;

/// A group's unit normals for [`Drive::terms`]: sample-major rows of the batch, or the
/// group's own lane arrays (`row` of them).
#[derive(Clone, Copy)]
enum Source<'a> {
    Rows(&'a [f32]),
    Lanes(&'a [[f32; L]]),
}
type Lanes = [f32; L];

/// sin and cos of the rollout's angles: [`sincos_short`] when `S` (see [`short_trig`]), else
/// [`sincos_small`].
#[inline(always)]
fn sincos_step<const S: bool>(x: f32) -> (f32, f32) {
    if S {
        sincos_short(x)
    } else {
        sincos_small(x)
    }
}

/// The state-independent terms of one step of every lane ([`super::avx2`]'s `step_terms`
/// without FMA): distance moved, heading change, its sine and cosine.
#[inline(always)]
fn step_terms<const M: u8, const S: bool>(
    kc: (f32, f32, f32),
    u0: &Lanes,
    u1: &Lanes,
    out: &mut [Lanes; 4],
) {
    let (vdt_c, k_c, dt_c) = kc;
    for l in 0..L {
        let (vdt, dth) = match M {
            0 | 1 => {
                let (sd, cd) = sincos_step::<S>(u0[l]);
                let t = sd / cd;
                if M == 0 {
                    (vdt_c, k_c * t)
                } else {
                    (u1[l] * dt_c, u1[l] * k_c * t)
                }
            }
            2 => (u1[l] * dt_c, u0[l] * dt_c),
            _ => (vdt_c, u0[l] * dt_c),
        };
        let (sa, ca) = sincos_step::<S>(dth);
        out[0][l] = vdt;
        out[1][l] = dth;
        out[2][l] = sa;
        out[3][l] = ca;
    }
}

/// One Euler step of every lane from its [`step_terms`].
#[inline(always)]
fn advance<const M: u8>(tm: &[Lanes; 4], st: &mut [Lanes; 5]) {
    let [x, y, th, c, s] = st;
    for l in 0..L {
        let (vdt, dth, sa, ca) = (tm[0][l], tm[1][l], tm[2][l], tm[3][l]);
        if M != 3 {
            x[l] += vdt * c[l];
            y[l] += vdt * s[l];
        }
        th[l] += dth;
        let nc = c[l] * ca - s[l] * sa;
        let ns = s[l] * ca + c[l] * sa;
        c[l] = nc;
        s[l] = ns;
        if M == 3 {
            x[l] += vdt * nc;
            y[l] += vdt * ns;
        }
    }
}

/// The control side of a batch.
struct Drive<'u> {
    c: DriveConsts,
    uf: &'u [f32],
    clipped: bool,
}

impl<'u> Drive<'u> {
    fn new(model: &RolloutModel, x0: State, uf: &'u [f32], sigma: [f32; 2], clipped: bool) -> Self {
        Drive {
            c: DriveConsts::new(model, x0, sigma),
            uf,
            clipped,
        }
    }

    /// Pass 1 of the group of samples `first .. first + lanes` of a batch of unit normals `z`
    /// (`row` entries each; lanes past `lanes` repeat the last sample): the controls, the
    /// deviations into `dev` (lane-major in groups of [`GROUP`], when given) and the terms of
    /// every step. `zero` makes lane 0 noise-free.
    #[inline(always)]
    fn terms<const M: u8, const S: bool>(
        &self,
        z: Source<'_>,
        first: usize,
        lanes: usize,
        zero: bool,
        mut dev: Option<&mut [f32]>,
        terms: &mut [[Lanes; 4]],
    ) {
        // Constant per model, so the entry loop unrolls.
        let dims = if M == 1 || M == 2 { 2 } else { 1 };
        let row = terms.len() * dims;
        debug_assert_eq!(first % L, 0);
        // Row offset of each lane's sample (lanes past the end repeat the last one).
        let mut base = [0usize; L];
        for (l, b) in base.iter_mut().enumerate() {
            *b = (first + l.min(lanes - 1)) * row;
        }
        let mut mask = [1.0f32; L];
        if zero {
            mask[0] = 0.0;
        }
        for (t, tm) in terms.iter_mut().enumerate() {
            let mut u = [[0.0f32; L]; 2];
            for (d, ud) in u.iter_mut().enumerate().take(dims) {
                let j = t * dims + d;
                let ufj = self.uf[j];
                let zl = match z {
                    Source::Rows(z) => {
                        let mut zl = [0.0f32; L];
                        for (v, &b) in zl.iter_mut().zip(&base) {
                            *v = z[b + j];
                        }
                        zl
                    }
                    Source::Lanes(v) => v[j],
                };
                let mut e = [0.0f32; L];
                for l in 0..L {
                    e[l] = self.c.sigma[d] * zl[l] * mask[l];
                    ud[l] = (ufj + e[l]).max(self.c.lo[d]).min(self.c.hi[d]);
                }
                if let Some(dev) = dev.as_deref_mut() {
                    let mut v = [0.0f32; L];
                    for l in 0..L {
                        v[l] = if self.clipped { ud[l] - ufj } else { e[l] };
                    }
                    // The group is one lane-major run of GROUP entries (L = GROUP and the
                    // group starts on a multiple of it), written whole as the AVX2 kernel
                    // does: lanes past `lanes` repeat the last sample, whose +inf-padded cost
                    // gives them weight 0; `run_block` checks that `dev` has room. A copy of
                    // fixed length is two stores, one of variable length a call to memmove.
                    let at = ((first / GROUP) * row + j) * GROUP;
                    let to: &mut [f32; GROUP] = (&mut dev[at..at + GROUP])
                        .try_into()
                        .expect("GROUP entries");
                    *to = v;
                }
            }
            step_terms::<M, S>(self.c.kc, &u[0], &u[1], tm);
        }
    }
}

/// The portable [`super::run_block`] after the noise: deviations and evaluations of the `n`
/// samples whose unit normals are `z` (`dev` is the block's part, indexed from its first
/// sample).
pub fn rollout_block(
    p: &FastBatch<'_>,
    zero_first: bool,
    z: Normals<'_>,
    dev: &mut [f32],
    evals: &mut [Eval],
) {
    with_lane_model!(
        model_code(&p.model.vehicle),
        short_trig(p.model),
        rollout_model(p, zero_first, &z, dev, evals)
    )
}

/// Where the portable rollout reads its unit normals from.
pub enum Normals<'a> {
    /// A sample-major block (`n * row`).
    Buffer(&'a [f32]),
    /// ARS drawn per group in the rollout's lane layout
    /// ([`crate::sampler::noise::ars_group_lanes`]): the round keys and the block index.
    Ars(&'a [[u32; 4]], u64),
}

/// [`rollout_block`] for lane model `M`, short series when `S`.
fn rollout_model<const M: u8, const S: bool>(
    p: &FastBatch<'_>,
    zero_first: bool,
    z: &Normals<'_>,
    dev: &mut [f32],
    evals: &mut [Eval],
) {
    let n = evals.len();
    let t_n = p.steps;
    let cost: &PathCost<'_> = p.cost;
    let d = Drive::new(p.model, p.x0, p.uf, p.sigma, p.clipped);
    let start = cost.start();
    let mut terms = vec![[[0.0f32; L]; 4]; t_n];
    let row = t_n * p.model.dims();
    let mut zl = vec![[0.0f32; L]; row];
    let mut g = 0;
    while g < n {
        let lanes = L.min(n - g);
        let src = match *z {
            Normals::Buffer(z) => Source::Rows(z),
            Normals::Ars(keys, block) => {
                crate::sampler::noise::ars_group_lanes(keys, block, 0, g / L, row, &mut zl);
                Source::Lanes(&zl)
            }
        };
        d.terms::<M, S>(
            src,
            g,
            lanes,
            zero_first && g == 0,
            Some(&mut *dev),
            &mut terms,
        );
        let mut st = d.c.x0.map(|v| [v; L]);
        let mut acc = PathLanes::default();
        if start == 0 {
            cost.lanes_state::<false, L>(&mut acc, t_n as f32, &st[0], &st[1], &st[3], &st[4]);
        }
        for (t, tm) in terms.iter().enumerate() {
            advance::<M>(tm, &mut st);
            if t + 1 >= start {
                let later = (t_n - (t + 1)) as f32;
                cost.lanes_state::<false, L>(&mut acc, later, &st[0], &st[1], &st[3], &st[4]);
            }
        }
        cost.lanes_finish(&acc, &mut evals[g..g + lanes]);
        g += lanes;
    }
}

/// The portable [`super::replay_states`]: the states of a batch's samples from their unit
/// normals, into `states` (the [`crate::trajectory::TrajBuffer`] layout, `T + 1` states each).
#[allow(clippy::too_many_arguments)]
pub fn replay(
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
    with_lane_model!(
        model_code(&model.vehicle),
        short_trig(model),
        replay_model(&d, zero_first, z, t_n, states)
    )
}

/// [`replay`] for lane model `M`, short series when `S`.
fn replay_model<const M: u8, const S: bool>(
    d: &Drive<'_>,
    zero_first: bool,
    z: &[f32],
    t_n: usize,
    states: &mut [f32],
) {
    let w = t_n + 1;
    let stride = 5 * w;
    let n = states.len() / stride;
    let mut terms = vec![[[0.0f32; L]; 4]; t_n];
    let mut g = 0;
    while g < n {
        let lanes = L.min(n - g);
        d.terms::<M, S>(
            Source::Rows(z),
            g,
            lanes,
            zero_first && g == 0,
            None,
            &mut terms,
        );
        let mut st = d.c.x0.map(|v| [v; L]);
        let put = |st: &[Lanes; 5], t: usize, states: &mut [f32]| {
            for (l, i) in (g..g + lanes).enumerate() {
                for (comp, v) in st.iter().enumerate() {
                    states[i * stride + comp * w + t] = v[l];
                }
            }
        };
        put(&st, 0, states);
        for (t, tm) in terms.iter().enumerate() {
            advance::<M>(tm, &mut st);
            put(&st, t + 1, states);
        }
        g += lanes;
    }
}

/// e^x for x <= 0 ([`super::avx2`]'s `exp_neg` without FMA: 2^n split and a degree-5
/// polynomial, about 2e-7 relative); x below -87 gives 0. Branch-free and without a
/// saturating float-to-int cast (which compiles to scalar code at SSE2), so lane loops that
/// call it vectorise.
#[inline(always)]
fn exp_neg(x: f32) -> f32 {
    let under = lane_mask(x < -87.0);
    let xc = x.max(-87.0);
    // Nearest integer to x log2 e by the 1.5 x 2^23 shift: the sum's low mantissa bits hold
    // it, the subtraction gives it as a float (|x log2 e| < 126, far inside the trick's range).
    const SHIFT: f32 = 12_582_912.0;
    let t = xc * std::f32::consts::LOG2_E + SHIFT;
    let n = t - SHIFT;
    let ni = t.to_bits() as i32 - SHIFT.to_bits() as i32;
    let r = xc - n * LN2_HI;
    let r = r - n * LN2_LO;
    let p = horner(r, &EXP_POLY);
    let y = p * (r * r) + r + 1.0;
    // n >= -126 (x >= -87), so the biased exponent is at least 1.
    lane_pick(!under, y * f32::from_bits(((ni + 127) as u32) << 23), 0.0)
}

/// The portable [`super::weights_update`]; `costs` is padded with +inf to a multiple of
/// [`GROUP`]. Every loop is branch-free over [`GROUP`] lanes, so it vectorises.
pub fn weights_update(
    costs: &mut [f32],
    inv_lambda: f32,
    row: usize,
    dev: &[f32],
    acc: &mut [f64],
) -> Option<(f64, f64)> {
    // Non-finite (inf, NaN) costs do not take part in the minimum.
    let mut mn = [f32::INFINITY; GROUP];
    for ch in costs.chunks_exact(GROUP) {
        for (m, &c) in mn.iter_mut().zip(ch) {
            *m = m.min(lane_pick(lane_mask(c.is_finite()), c, f32::INFINITY));
        }
    }
    let min = mn.iter().copied().fold(f32::INFINITY, f32::min);
    if !min.is_finite() {
        return None;
    }
    // exp(-27.63) = 1e-12: smaller weights are dropped (as the AVX2 kernel).
    let cut = -27.631_021f32;
    let mut sum = [0.0f32; GROUP];
    let mut sq = [0.0f32; GROUP];
    for ch in costs.chunks_exact_mut(GROUP) {
        for l in 0..GROUP {
            let c = ch[l];
            let a = (min - c) * inv_lambda;
            let ok = lane_mask(c.is_finite()) & lane_mask(a >= cut);
            let wv = lane_pick(ok, exp_neg(a.max(cut)), 0.0);
            sum[l] += wv;
            sq[l] += wv * wv;
            ch[l] = wv;
        }
    }
    let total: f64 = sum.iter().map(|&v| v as f64).sum();
    let sqs: f64 = sq.iter().map(|&v| v as f64).sum();
    // Lane-wise partial sums of w * dev per control entry. The entry loop is outside and the
    // group loop inside, so the partial sums stay in registers and the only loop LLVM may
    // vectorise is the lane loop (with the loops the other way round it vectorised across
    // entries, with strided single-float loads). Each lane's additions run in group order.
    for (j, o) in acc.iter_mut().enumerate().take(row) {
        let mut s = [0.0f32; GROUP];
        for (gi, w) in costs.chunks_exact(GROUP).enumerate() {
            let at = (gi * row + j) * GROUP;
            let dj = &dev[at..at + GROUP];
            for l in 0..GROUP {
                s[l] += w[l] * dj[l];
            }
        }
        *o = s.iter().map(|&v| v as f64).sum::<f64>() / total;
    }
    Some((min as f64, total * total / sqs))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exp_neg_is_accurate() {
        let mut worst = 0.0f64;
        let mut x = -87.0f32;
        while x <= 0.0 {
            let want = (x as f64).exp();
            let got = exp_neg(x) as f64;
            worst = worst.max((got - want).abs() / want);
            x += 0.0137;
        }
        assert!(worst < 5e-7, "{worst}");
        assert_eq!(exp_neg(-100.0), 0.0);
        assert_eq!(exp_neg(0.0), 1.0);
    }
}
