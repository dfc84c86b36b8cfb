//! A packed copy of a trajectory bank for the fast path's candidate scoring: the four channels
//! J reads (x, y, cos, sin) of each trajectory's first `T + 1` states, as 16-bit fixed point.
//!
//! # Why
//!
//! CU-MPPI scores a few thousand random rows of a bank of 100 000 trajectories every tick.
//! The bank itself keeps five f32 channels of every state of a long horizon (480 bytes per
//! trajectory for 4.6 s), 48 MB in all, so each candidate costs about eight cache-line misses
//! to DRAM, and scoring ran at about twice the cost of a rollout (the same scoring from a
//! bank small enough for the cache is as fast as a rollout). The packed rows are 32 bytes
//! per channel for a T = 15 controller (128 bytes, two cache lines, per candidate) and the
//! whole copy is about 13 MB, so a quarter of the lines move and more of them stay in L3.
//!
//! # Layout
//!
//! Each trajectory's states are kept in chunks of [`PACK_STEPS`] = 8: chunk k holds x, y, cos
//! and sin of states `8 k .. 8 k + 8`, eight values each, one after the other (64 bytes, one
//! cache line). So x and y of a chunk are one 256-bit load, as are cos and sin, and the
//! scoring kernel transposes eight trajectories' x and y (or cos and sin) together, one
//! channel in each 128-bit half of the registers.
//!
//! # Accuracy
//!
//! Positions are stored in units of `max |x|, |y| / 32767` over the kept states (0.14 mm for
//! a 4.6 m bank), cos and sin in units of 1 / 32767, rounded to nearest: every value is within
//! half a unit of the bank's. Scoring a packed row is the AVX2 scoring of the dequantised
//! values (tested), so candidate costs differ from the f32 bank's by that rounding; a state
//! within a tenth of a millimetre of a costmap cell's edge may land in the neighbouring cell.
//! Only the fast path (`mppi.noise_rng = "philox"` or `"ars"` on an AVX2 CPU), which already matches the
//! reference to a tolerance, uses it.

use crate::largebuf::LargeBuf;
use crate::sampler::TrajectoryBank;

/// States per packed channel are rounded up to a multiple of this (one 8-lane load).
pub const PACK_STEPS: usize = 8;

/// Largest magnitude of a packed value.
const QMAX: f32 = 32767.0;

/// The packed copy of a bank (see the module docs).
#[derive(Debug, Clone)]
pub struct PackedBank {
    n: usize,
    /// States kept per trajectory (`T + 1`).
    w: usize,
    /// Values per channel and trajectory: `w` rounded up to [`PACK_STEPS`].
    cw: usize,
    /// Metres per position unit.
    pos_unit: f32,
    /// Per trajectory `cw / 8` chunks `[x; 8] [y; 8] [cos; 8] [sin; 8]` (see the module
    /// docs); values past `w` are 0.
    data: LargeBuf<i16>,
}

impl PackedBank {
    /// Pack the first `steps + 1` states of every trajectory of `bank`.
    ///
    /// # Panics
    /// If `steps` exceeds the bank's horizon.
    pub fn new(bank: &TrajectoryBank, steps: usize) -> Self {
        assert!(
            steps <= bank.steps(),
            "PackedBank: horizon beyond the bank's"
        );
        let (n, sw, w) = (bank.len(), bank.steps() + 1, steps + 1);
        let cw = w.div_ceil(PACK_STEPS) * PACK_STEPS;
        let local = bank.local_states();
        let row = |i: usize| &local[i * 5 * sw..(i + 1) * 5 * sw];
        // The largest position magnitude decides the unit (at least 1e-6 m, so an all-zero
        // bank still has one).
        let mut max = 0f32;
        for i in 0..n {
            let r = row(i);
            for c in [0, sw] {
                for &v in &r[c..c + w] {
                    max = max.max(v.abs());
                }
            }
        }
        let pos_unit = (max / QMAX).max(1e-6 / QMAX);
        let mut data = LargeBuf::<i16>::zeroed(n * 4 * cw);
        let q = |v: f32, unit: f32| (v / unit).round().clamp(-QMAX, QMAX) as i16;
        for (i, out) in data.chunks_exact_mut(4 * cw).enumerate() {
            let r = row(i);
            for (k, (off, unit)) in [
                (0, pos_unit),
                (sw, pos_unit),
                (3 * sw, 1.0 / QMAX),
                (4 * sw, 1.0 / QMAX),
            ]
            .into_iter()
            .enumerate()
            {
                for (t, &v) in r[off..off + w].iter().enumerate() {
                    out[Self::place(k, t)] = q(v, unit);
                }
            }
        }
        Self {
            n,
            w,
            cw,
            pos_unit,
            data,
        }
    }

    /// Trajectories.
    pub fn len(&self) -> usize {
        self.n
    }

    /// Whether it holds no trajectory.
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// Steps kept per trajectory (its states are `0..=steps`).
    pub fn steps(&self) -> usize {
        self.w - 1
    }

    /// Values per channel and trajectory (a multiple of [`PACK_STEPS`]); a trajectory's row
    /// is four times as long.
    pub fn channel_stride(&self) -> usize {
        self.cw
    }

    /// Where channel `k` (0 x, 1 y, 2 cos, 3 sin) of state `t` lies in a trajectory's row.
    #[inline]
    pub const fn place(k: usize, t: usize) -> usize {
        (t / PACK_STEPS) * 4 * PACK_STEPS + k * PACK_STEPS + t % PACK_STEPS
    }

    /// Metres per position unit, and the unit of cos and sin.
    pub fn units(&self) -> (f32, f32) {
        (self.pos_unit, 1.0 / QMAX)
    }

    /// The packed values, trajectory after trajectory.
    pub fn data(&self) -> &[i16] {
        &self.data
    }

    /// The values the packed rows stand for, in the bank's layout (`[x] [y] [heading]
    /// [cos] [sin]`, `steps + 1` states each; the heading is left 0, J does not read it):
    /// for tests and for checking a packing.
    pub fn dequantised(&self) -> Vec<f32> {
        let (w, cw) = (self.w, self.cw);
        let (pu, cu) = self.units();
        let mut out = vec![0f32; self.n * 5 * w];
        for (r, o) in self
            .data
            .chunks_exact(4 * cw)
            .zip(out.chunks_exact_mut(5 * w))
        {
            for (k, (dst, unit)) in [(0, pu), (1, pu), (3, cu), (4, cu)].into_iter().enumerate() {
                for (t, d) in o[dst * w..(dst + 1) * w].iter_mut().enumerate() {
                    *d = r[Self::place(k, t)] as f32 * unit;
                }
            }
        }
        out
    }
}
