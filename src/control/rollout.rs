//! The rollout and cost engine: K steering sequences x T steps of the kinematic bicycle, in
//! f32, structure-of-arrays, sixteen samples in lock-step, a persistent worker team
//! ([`super::team`]) over fixed blocks of
//! [`SAMPLE_BLOCK`] samples, all buffers preallocated in a reusable [`Rollouts`] workspace.
//!
//! When the cost is the paper's J ([`Cost::lanes`]), the rollout and the cost run fused in one
//! lane kernel ([`rollout_cost_block`]) compiled for AVX-512, AVX2 + FMA and the baseline and
//! chosen at run time ([`crate::simd`]); it is bit-identical to the reference path (rollout,
//! then one `Cost::evaluate` per trajectory), which every other cost uses.
//!
//! The heading is carried as a unit vector `(cos, sin)` and rotated by the per-step heading
//! increment, so no libm call happens in the hot loop: `tan(delta)` and the rotation use a
//! Taylor `sin_cos` that is exact to f32 precision for |angle| <= pi/2 (enforced when the model
//! is built). Positions use the *old* heading, exactly like [`crate::dynamics::KinematicBicycle`].

use super::team::{SendPtr, Team};
use crate::cost::{Cost, Eval, PathCost, PathLanes, TrajView};
use crate::dynamics::{State, Vehicle, MAX_CONTROLS};
use crate::error::{Error, Result};
use crate::sampler::TrajectoryBank;
use crate::simd::SimdLevel;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

/// Samples per parallel block. Fixed, so RNG streams (one per block) and results do not depend
/// on the number of threads.
pub const SAMPLE_BLOCK: usize = 256;
const LANES: usize = crate::simd::LANES;

pub use crate::simd::sincos_small;

/// A [`Vehicle`] bound to the rollout step `dt`, with the f32 constants the engine integrates
/// (the paper's bicycle keeps its precomputed `v dt` and `v dt / L`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RolloutModel {
    /// Step length (s).
    pub dt: f64,
    /// The vehicle (motion model and control bounds).
    pub vehicle: Vehicle,
    /// Lower bound of each control entry, f32 (unused entries 0).
    pub lo: [f32; MAX_CONTROLS],
    /// Upper bound of each control entry, f32.
    pub hi: [f32; MAX_CONTROLS],
    lo64: [f64; MAX_CONTROLS],
    hi64: [f64; MAX_CONTROLS],
    dims: usize,
    v_dt: f32,
    k: f32,
    dt32: f32,
}

impl RolloutModel {
    /// The paper's constant-speed bicycle: validate and build. Requires `0 < max_steer < 1.5
    /// rad` and a per-step heading change of at most pi/2, the range where the fast `sin_cos`
    /// is exact.
    pub fn new(dt: f64, speed: f64, wheelbase: f64, max_steer: f64) -> Result<Self> {
        for (name, v) in [
            ("model.dt", dt),
            ("dynamics.speed", speed),
            ("dynamics.wheelbase", wheelbase),
            ("actions.max", max_steer),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(Error::config(name, "must be finite and > 0"));
            }
        }
        Self::for_vehicle(
            &Vehicle::Bicycle {
                speed,
                wheelbase,
                max_steer,
            },
            dt,
        )
    }

    /// Any vehicle at rollout step `dt` (validated by [`Vehicle::validate`]).
    pub fn for_vehicle(vehicle: &Vehicle, dt: f64) -> Result<Self> {
        vehicle.validate(dt)?;
        let (lo, hi) = vehicle.bounds();
        let (v_dt, k) = match *vehicle {
            Vehicle::Bicycle {
                speed, wheelbase, ..
            } => (speed * dt, speed * dt / wheelbase),
            Vehicle::BicycleSpeed { wheelbase, .. } => (0.0, dt / wheelbase),
            Vehicle::Dubins { speed, .. } => (speed * dt, 0.0),
            Vehicle::Unicycle { .. } => (0.0, 0.0),
        };
        Ok(Self {
            dt,
            vehicle: *vehicle,
            lo: [lo[0] as f32, lo[1] as f32],
            hi: [hi[0] as f32, hi[1] as f32],
            lo64: lo,
            hi64: hi,
            dims: vehicle.dims(),
            v_dt: v_dt as f32,
            k: k as f32,
            dt32: dt as f32,
        })
    }

    /// Control entries per step (1 or 2).
    #[inline]
    pub fn dims(&self) -> usize {
        self.dims
    }

    /// The f32 constants the lane kernels integrate with: `(v dt, v dt / L or dt / L, dt)`
    /// (unused ones 0; see [`RolloutModel::for_vehicle`]).
    pub(crate) fn lane_consts(&self) -> (f32, f32, f32) {
        (self.v_dt, self.k, self.dt32)
    }

    /// Clamp control entry `j` of a flattened `[t * dims + d]` sequence (f32).
    #[inline(always)]
    pub fn clamp_f32(&self, j: usize, v: f32) -> f32 {
        let d = if self.dims == 1 { 0 } else { j % self.dims };
        v.clamp(self.lo[d], self.hi[d])
    }

    /// Clamp control entry `j` of a flattened sequence (f64).
    #[inline(always)]
    pub fn clamp_f64(&self, j: usize, v: f64) -> f64 {
        let d = if self.dims == 1 { 0 } else { j % self.dims };
        v.clamp(self.lo64[d], self.hi64[d])
    }

    /// One f64 step under control `u` (`dims` entries), for predicted states and tests.
    pub fn step(&self, s: &State, u: &[f64]) -> State {
        match self.vehicle {
            // The operation order the engine's f32 constants use (`v dt`, `v dt / L`).
            Vehicle::Bicycle {
                speed,
                wheelbase,
                max_steer,
            } => {
                let d = u[0].clamp(-max_steer, max_steer);
                [
                    s[0] + speed * self.dt * s[2].cos(),
                    s[1] + speed * self.dt * s[2].sin(),
                    s[2] + speed * self.dt / wheelbase * d.tan(),
                ]
            }
            _ => self.vehicle.step(s, u, self.dt),
        }
    }
}

pub use crate::trajectory::TrajBuffer;

const MAX_GATHER: usize = 32;

/// One Euler step of `LANES` vehicles of one model. Implemented per model so that
/// [`rollout_block`] dispatches once per block and the lane loop is monomorphic (no per-sample
/// dynamic dispatch). `u0` is the angular control, `u1` the speed (ignored by constant-speed
/// models).
trait LaneModel {
    /// Control entries per step.
    const DIMS: usize;

    #[allow(clippy::too_many_arguments)]
    fn step(
        &self,
        u0: &[f32; LANES],
        u1: &[f32; LANES],
        x: &mut [f32; LANES],
        y: &mut [f32; LANES],
        th: &mut [f32; LANES],
        c: &mut [f32; LANES],
        s: &mut [f32; LANES],
    );
}

/// Rotate the heading vectors by `dth` (fast `sin_cos`, exact for |dth| <= pi/2).
#[inline(always)]
fn rotate(dth: f32, th: &mut f32, c: &mut f32, s: &mut f32) {
    *th += dth;
    let (sa, ca) = sincos_small(dth);
    let nc = *c * ca - *s * sa;
    let ns = *s * ca + *c * sa;
    *c = nc;
    *s = ns;
}

/// The paper's constant-speed bicycle: position with the old heading, then
/// `th += v dt / L tan(delta)`.
struct BicycleLanes {
    vdt: f32,
    k: f32,
}

impl LaneModel for BicycleLanes {
    const DIMS: usize = 1;

    #[inline(always)]
    fn step(
        &self,
        d: &[f32; LANES],
        _: &[f32; LANES],
        x: &mut [f32; LANES],
        y: &mut [f32; LANES],
        th: &mut [f32; LANES],
        c: &mut [f32; LANES],
        s: &mut [f32; LANES],
    ) {
        for l in 0..LANES {
            x[l] += self.vdt * c[l];
            y[l] += self.vdt * s[l];
            let (sd, cd) = sincos_small(d[l]);
            let dth = self.k * sd / cd;
            rotate(dth, &mut th[l], &mut c[l], &mut s[l]);
        }
    }
}

/// The bicycle with speed as a control: `th += v dt / L tan(delta)` with the sampled `v`.
struct BicycleSpeedLanes {
    dt: f32,
    dt_over_l: f32,
}

impl LaneModel for BicycleSpeedLanes {
    const DIMS: usize = 2;

    #[inline(always)]
    fn step(
        &self,
        d: &[f32; LANES],
        v: &[f32; LANES],
        x: &mut [f32; LANES],
        y: &mut [f32; LANES],
        th: &mut [f32; LANES],
        c: &mut [f32; LANES],
        s: &mut [f32; LANES],
    ) {
        for l in 0..LANES {
            let vdt = v[l] * self.dt;
            x[l] += vdt * c[l];
            y[l] += vdt * s[l];
            let (sd, cd) = sincos_small(d[l]);
            let dth = v[l] * self.dt_over_l * sd / cd;
            rotate(dth, &mut th[l], &mut c[l], &mut s[l]);
        }
    }
}

/// Differential drive: position with the old heading, then `th += omega dt`.
struct UnicycleLanes {
    dt: f32,
}

impl LaneModel for UnicycleLanes {
    const DIMS: usize = 2;

    #[inline(always)]
    fn step(
        &self,
        w: &[f32; LANES],
        v: &[f32; LANES],
        x: &mut [f32; LANES],
        y: &mut [f32; LANES],
        th: &mut [f32; LANES],
        c: &mut [f32; LANES],
        s: &mut [f32; LANES],
    ) {
        for l in 0..LANES {
            let vdt = v[l] * self.dt;
            x[l] += vdt * c[l];
            y[l] += vdt * s[l];
            rotate(w[l] * self.dt, &mut th[l], &mut c[l], &mut s[l]);
        }
    }
}

/// Dubins: heading first (`th += omega dt`), then position along the new heading.
struct DubinsLanes {
    vdt: f32,
    dt: f32,
}

impl LaneModel for DubinsLanes {
    const DIMS: usize = 1;

    #[inline(always)]
    fn step(
        &self,
        w: &[f32; LANES],
        _: &[f32; LANES],
        x: &mut [f32; LANES],
        y: &mut [f32; LANES],
        th: &mut [f32; LANES],
        c: &mut [f32; LANES],
        s: &mut [f32; LANES],
    ) {
        for l in 0..LANES {
            rotate(w[l] * self.dt, &mut th[l], &mut c[l], &mut s[l]);
            x[l] += self.vdt * c[l];
            y[l] += self.vdt * s[l];
        }
    }
}

/// Roll out `controls` (nb x T x dims, already clamped, `[(i * T + t) * dims + d]`) from `x0`
/// into `states` (nb trajectories).
pub fn rollout_block(
    model: &RolloutModel,
    x0: &State,
    steps: usize,
    controls: &[f32],
    states: &mut [f32],
) {
    match model.vehicle {
        Vehicle::Bicycle { .. } => rollout_lanes(
            &BicycleLanes {
                vdt: model.v_dt,
                k: model.k,
            },
            x0,
            steps,
            controls,
            states,
        ),
        Vehicle::BicycleSpeed { .. } => rollout_lanes(
            &BicycleSpeedLanes {
                dt: model.dt32,
                dt_over_l: model.k,
            },
            x0,
            steps,
            controls,
            states,
        ),
        Vehicle::Unicycle { .. } => rollout_lanes(
            &UnicycleLanes { dt: model.dt32 },
            x0,
            steps,
            controls,
            states,
        ),
        Vehicle::Dubins { .. } => rollout_lanes(
            &DubinsLanes {
                vdt: model.v_dt,
                dt: model.dt32,
            },
            x0,
            steps,
            controls,
            states,
        ),
    }
}

#[inline(always)]
fn rollout_lanes<M: LaneModel>(
    m: &M,
    x0: &State,
    steps: usize,
    controls: &[f32],
    states: &mut [f32],
) {
    lanes_kernel::<M, false>(m, x0, steps, controls, states, None)
}

/// The lane rollout; with `cost`, each state is also scored by J in the same pass
/// ([`PathCost::lanes_state`]) and the results written to `evals`.
#[inline(always)]
fn lanes_kernel<M: LaneModel, const HW: bool>(
    m: &M,
    x0: &State,
    steps: usize,
    controls: &[f32],
    states: &mut [f32],
    mut cost: Option<(&PathCost<'_>, &mut [Eval])>,
) {
    let t_n = steps;
    let dims = M::DIMS;
    let row_len = t_n * dims;
    let w = t_n + 1;
    let stride = 5 * w;
    let nb = controls.len() / row_len.max(1);
    debug_assert!(states.len() >= nb * stride);
    let (x0f, y0f, th0) = (x0[0] as f32, x0[1] as f32, x0[2] as f32);
    let (s0, c0) = x0[2].sin_cos();
    let (s0, c0) = (s0 as f32, c0 as f32);
    // Per-chunk transposition buffers, reused by every group (lanes past a partial group's
    // end hold stale values that are never written out).
    let mut d0 = [[0.0f32; LANES]; MAX_GATHER];
    let mut d1 = [[0.0f32; LANES]; MAX_GATHER];
    let mut out = [[[0.0f32; LANES]; MAX_GATHER]; 5];
    let mut g = 0;
    while g < nb {
        let lanes = LANES.min(nb - g);
        let mut x = [x0f; LANES];
        let mut y = [y0f; LANES];
        let mut th = [th0; LANES];
        let mut c = [c0; LANES];
        let mut s = [s0; LANES];
        for l in 0..lanes {
            let b = (g + l) * stride;
            states[b] = x0f;
            states[b + w] = y0f;
            states[b + 2 * w] = th0;
            states[b + 3 * w] = c0;
            states[b + 4 * w] = s0;
        }
        let mut acc = PathLanes::default();
        if let Some((j, _)) = &cost {
            if j.start() == 0 {
                j.lanes_state::<HW, LANES>(&mut acc, t_n as f32, &x, &y, &c, &s);
            }
        }
        let mut t_base = 0;
        while t_base < t_n {
            let tc = MAX_GATHER.min(t_n - t_base);
            for l in 0..lanes {
                let base = (g + l) * row_len + t_base * dims;
                let row = &controls[base..base + tc * dims];
                if dims == 1 {
                    for (dt, &u) in d0.iter_mut().zip(row) {
                        dt[l] = u;
                    }
                } else {
                    for (ti, u) in row.chunks_exact(2).enumerate() {
                        d0[ti][l] = u[0];
                        d1[ti][l] = u[1];
                    }
                }
            }
            for ti in 0..tc {
                m.step(&d0[ti], &d1[ti], &mut x, &mut y, &mut th, &mut c, &mut s);
                if let Some((j, _)) = &cost {
                    let later = (t_n - (t_base + ti + 1)) as f32;
                    j.lanes_state::<HW, LANES>(&mut acc, later, &x, &y, &c, &s);
                }
                out[0][ti] = x;
                out[1][ti] = y;
                out[2][ti] = th;
                out[3][ti] = c;
                out[4][ti] = s;
            }
            // Transpose the chunk into each lane's trajectory (contiguous writes).
            for l in 0..lanes {
                let r = &mut states[(g + l) * stride..(g + l + 1) * stride];
                for (comp, o) in out.iter().enumerate() {
                    let dst = &mut r[comp * w + t_base + 1..comp * w + t_base + 1 + tc];
                    for (v, src) in dst.iter_mut().zip(o) {
                        *v = src[l];
                    }
                }
            }
            t_base += tc;
        }
        if let Some((j, evals)) = &mut cost {
            j.lanes_finish(&acc, &mut evals[g..g + lanes]);
        }
        g += lanes;
    }
}

/// [`rollout_block`] and [`cost_block`] fused for the paper's J (`cost`), on the given SIMD
/// level: each group of 16 samples is rolled out and scored while its states are in
/// registers. Bit-identical to the two separate calls.
#[allow(clippy::too_many_arguments)]
pub fn rollout_cost_block(
    level: SimdLevel,
    model: &RolloutModel,
    x0: &State,
    steps: usize,
    controls: &[f32],
    states: &mut [f32],
    cost: &PathCost<'_>,
    evals: &mut [Eval],
) {
    if level == SimdLevel::Reference {
        rollout_block(model, x0, steps, controls, states);
        cost_block(cost, steps, states, controls, model.dims(), evals);
        return;
    }
    fused_dispatch(level, model, x0, steps, controls, states, cost, evals);
}

crate::simd_dispatch!(
    fn fused_dispatch(
        model: &RolloutModel,
        x0: &State,
        steps: usize,
        controls: &[f32],
        states: &mut [f32],
        cost: &PathCost<'_>,
        evals: &mut [Eval],
    ) => gather fused_body
);

#[inline(always)]
fn fused_body<const HW: bool>(
    model: &RolloutModel,
    x0: &State,
    steps: usize,
    controls: &[f32],
    states: &mut [f32],
    cost: &PathCost<'_>,
    evals: &mut [Eval],
) {
    let c = Some((cost, evals));
    match model.vehicle {
        Vehicle::Bicycle { .. } => lanes_kernel::<_, HW>(
            &BicycleLanes {
                vdt: model.v_dt,
                k: model.k,
            },
            x0,
            steps,
            controls,
            states,
            c,
        ),
        Vehicle::BicycleSpeed { .. } => lanes_kernel::<_, HW>(
            &BicycleSpeedLanes {
                dt: model.dt32,
                dt_over_l: model.k,
            },
            x0,
            steps,
            controls,
            states,
            c,
        ),
        Vehicle::Unicycle { .. } => lanes_kernel::<_, HW>(
            &UnicycleLanes { dt: model.dt32 },
            x0,
            steps,
            controls,
            states,
            c,
        ),
        Vehicle::Dubins { .. } => lanes_kernel::<_, HW>(
            &DubinsLanes {
                vdt: model.v_dt,
                dt: model.dt32,
            },
            x0,
            steps,
            controls,
            states,
            c,
        ),
    }
}

/// [`cost_block`] for the paper's J on the given SIMD level: the stored trajectories are
/// scored sixteen at a time ([`PathCost::lanes_state`]); bit-identical to `cost_block`.
pub fn cost_lanes_block(
    level: SimdLevel,
    cost: &PathCost<'_>,
    steps: usize,
    states: &[f32],
    evals: &mut [Eval],
) {
    if level == SimdLevel::Reference {
        cost_block(cost, steps, states, &[], 1, evals);
        return;
    }
    cost_lanes_dispatch(level, cost, steps, states, evals);
}

crate::simd_dispatch!(
    fn cost_lanes_dispatch(
        cost: &PathCost<'_>,
        steps: usize,
        states: &[f32],
        evals: &mut [Eval],
    ) => gather cost_lanes_body
);

/// The loop both lane scorers share: groups of [`LANES`] of the first `evals.len()`
/// trajectories, each scored state by state through [`PathCost::lanes_state`] until every
/// lane has stopped. `group(g, lanes)` prepares group `g` (its first trajectory's index) and
/// returns what `fill(&ctx, lanes, k, st)` needs to write x, y, cos and sin of state `k` of
/// its live lanes into `st[0..4]`; lanes past a partial group's end stay at the origin.
#[inline(always)]
fn score_lane_groups<const HW: bool, G>(
    cost: &PathCost<'_>,
    steps: usize,
    evals: &mut [Eval],
    mut group: impl FnMut(usize, usize) -> G,
    mut fill: impl FnMut(&G, usize, usize, &mut [[f32; LANES]; 4]),
) {
    let w = steps + 1;
    let nb = evals.len();
    let mut g = 0;
    while g < nb {
        let lanes = LANES.min(nb - g);
        let ctx = group(g, lanes);
        let mut acc = PathLanes::default();
        // x, y, cos, sin of the current state of every lane.
        let mut st = [[0.0f32; LANES], [0.0; LANES], [1.0; LANES], [0.0; LANES]];
        for k in cost.start().min(w)..w {
            fill(&ctx, lanes, k, &mut st);
            let [x, y, c, s] = &st;
            cost.lanes_state::<HW, LANES>(&mut acc, (steps - k) as f32, x, y, c, s);
            if acc.all_done() {
                break;
            }
        }
        cost.lanes_finish(&acc, &mut evals[g..g + lanes]);
        g += lanes;
    }
}

#[inline(always)]
#[allow(clippy::needless_range_loop)] // lane loops index several arrays in lock-step
fn cost_lanes_body<const HW: bool>(
    cost: &PathCost<'_>,
    steps: usize,
    states: &[f32],
    evals: &mut [Eval],
) {
    let w = steps + 1;
    let stride = 5 * w;
    score_lane_groups::<HW, usize>(
        cost,
        steps,
        evals,
        |g, _| g,
        |&g, lanes, k, st| {
            for l in 0..lanes {
                let b = (g + l) * stride + k;
                st[0][l] = states[b];
                st[1][l] = states[b + w];
                st[2][l] = states[b + 3 * w];
                st[3][l] = states[b + 4 * w];
            }
        },
    );
}

/// Score bank trajectories `idx` as if placed at `pose` by [`TrajectoryBank::place`], over
/// their first `steps` steps (at most the bank's), without writing the placed states: each
/// lane's state is transformed in registers and scored at once. Bit-identical to placing them
/// and then [`cost_lanes_block`] (at `Reference` it does exactly that). `idx` must be in range
/// (checked by [`TrajectoryBank::check_place`]).
pub fn cost_placed_lanes_block(
    level: SimdLevel,
    cost: &PathCost<'_>,
    bank: &TrajectoryBank,
    idx: &[usize],
    pose: &State,
    steps: usize,
    evals: &mut [Eval],
) {
    let steps = steps.min(bank.steps());
    if level == SimdLevel::Reference {
        // The reference path: place, then score trajectory by trajectory.
        let mut buf = TrajBuffer::new(idx.len(), steps);
        bank.place_rows(idx, pose, steps, buf.data_mut());
        cost_block(cost, steps, buf.data_mut(), &[], 1, evals);
        return;
    }
    let (ps, pc) = pose[2].sin_cos();
    let frame = [pose[0] as f32, pose[1] as f32, ps as f32, pc as f32];
    let local = bank.local_states();
    cost_placed_dispatch(level, cost, local, bank.steps(), idx, &frame, steps, evals);
}

crate::simd_dispatch!(
    fn cost_placed_dispatch(
        cost: &PathCost<'_>,
        local: &[f32],
        bank_steps: usize,
        idx: &[usize],
        frame: &[f32; 4],
        steps: usize,
        evals: &mut [Eval],
    ) => gather cost_placed_body
);

#[inline(always)]
fn cost_placed_body<const HW: bool>(
    cost: &PathCost<'_>,
    local: &[f32],
    bank_steps: usize,
    idx: &[usize],
    frame: &[f32; 4],
    steps: usize,
    evals: &mut [Eval],
) {
    let sw = bank_steps + 1;
    let src = TrajBuffer::stride(bank_steps);
    let nb = evals.len().min(idx.len());
    let [px, py, ps, pc] = *frame;
    // Groups this far ahead have their trajectories' cache lines requested early: the bank
    // is tens of MB and the draws are random.
    const AHEAD: usize = 2;
    score_lane_groups::<HW, [&[f32]; LANES]>(
        cost,
        steps,
        &mut evals[..nb],
        |g, lanes| {
            for &i in idx.iter().skip(g + AHEAD * LANES).take(LANES) {
                crate::simd::prefetch(&local[i * src..(i + 1) * src]);
            }
            let mut rows: [&[f32]; LANES] = [&[]; LANES];
            for (l, r) in rows.iter_mut().enumerate().take(lanes) {
                let i = idx[g + l];
                *r = &local[i * src..(i + 1) * src];
            }
            rows
        },
        |rows, lanes, k, st| {
            for (l, r) in rows.iter().enumerate().take(lanes) {
                let (a, b) = (r[k], r[sw + k]);
                let (lc, ls) = (r[3 * sw + k], r[4 * sw + k]);
                // The arithmetic of `TrajectoryBank::place`, operation for operation.
                st[0][l] = px + pc * a - ps * b;
                st[1][l] = py + ps * a + pc * b;
                st[2][l] = pc * lc - ps * ls;
                st[3][l] = ps * lc + pc * ls;
            }
        },
    );
}

/// Score `nb` trajectories stored in `states` (layout of [`TrajBuffer`]); `controls` holds
/// their `T x dims` controls (`[(i * T + t) * dims + d]`), or is empty when not known.
pub fn cost_block(
    cost: &dyn Cost,
    steps: usize,
    states: &[f32],
    controls: &[f32],
    dims: usize,
    evals: &mut [Eval],
) {
    let w = steps + 1;
    let row = steps * dims;
    for (i, e) in evals.iter_mut().enumerate() {
        let r = &states[i * 5 * w..(i + 1) * 5 * w];
        let u = controls.get(i * row..(i + 1) * row).unwrap_or(&[]);
        let v = TrajView {
            x: &r[..w],
            y: &r[w..2 * w],
            th: &r[2 * w..3 * w],
            cos: &r[3 * w..4 * w],
            sin: &r[4 * w..5 * w],
            u,
            dims,
        };
        *e = cost.evaluate(&v);
    }
}

/// The preallocated workspace of one batch of sampled rollouts.
#[derive(Debug, Clone, Default)]
pub struct Rollouts {
    k: usize,
    steps: usize,
    dims: usize,
    /// `noise[(k * T + t) * dims + d]`: perturbation drawn for sample k at step t (before
    /// clamping).
    pub noise: Vec<f32>,
    /// `controls[(k * T + t) * dims + d]`: the clamped controls actually rolled out.
    pub controls: Vec<f32>,
    /// The rolled-out states.
    pub states: TrajBuffer,
    /// Per-sample cost and collision flag.
    pub evals: Vec<Eval>,
    /// The SIMD level of the rollout + cost (and of noise fills that ask for it).
    pub simd: SimdLevel,
    /// Where the last [`Rollouts::run`] spent its time.
    pub timing: RunTiming,
    /// Threads the blocks run on (`None`: [`Team::auto_threads`]). Results do not depend on it.
    pub threads: Option<usize>,
}

/// Time of one [`Rollouts::run`], summed over its blocks (so CPU time when blocks run in
/// parallel).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RunTiming {
    /// In the fill callback (noise and clamped controls), ns.
    pub fill_ns: u64,
    /// In the rollout and the cost, ns.
    pub rollout_cost_ns: u64,
    /// Whether the fused SIMD kernel ran (the cost is J and the level is not `Reference`).
    pub fused: bool,
}

impl Rollouts {
    /// A workspace for up to `k` samples of `steps` steps of `dims` controls.
    pub fn new(k: usize, steps: usize, dims: usize) -> Self {
        let mut r = Self::default();
        r.resize(k, steps, dims);
        r
    }

    /// Set the batch size (allocates only when growing past any earlier size).
    pub fn resize(&mut self, k: usize, steps: usize, dims: usize) {
        self.k = k;
        self.steps = steps;
        self.dims = dims.max(1);
        let n = k * steps * self.dims;
        if self.noise.len() < n {
            self.noise.resize(n, 0.0);
            self.controls.resize(n, 0.0);
        }
        if self.evals.len() < k {
            self.evals.resize(k, Eval::default());
        }
        self.states.resize(k, steps);
    }

    /// Current batch size.
    pub fn len(&self) -> usize {
        self.k
    }

    /// Whether the batch is empty.
    pub fn is_empty(&self) -> bool {
        self.k == 0
    }

    /// Steps per sample.
    pub fn steps(&self) -> usize {
        self.steps
    }

    /// Control entries per step.
    pub fn dims(&self) -> usize {
        self.dims
    }

    /// Costs of the current batch.
    pub fn evals(&self) -> &[Eval] {
        &self.evals[..self.k]
    }

    /// Fill, roll out and score the batch. `fill(block, first_sample, noise, controls)` writes
    /// the noise and clamped controls of one block of up to [`SAMPLE_BLOCK`] samples; blocks run
    /// in parallel, each then rolled out from `x0` and scored with `cost` while hot in cache.
    pub fn run<F>(&mut self, model: &RolloutModel, x0: &State, cost: &dyn Cost, fill: F)
    where
        F: Fn(usize, usize, &mut [f32], &mut [f32]) + Sync,
    {
        let t_n = self.steps;
        let k = self.k;
        let dims = self.dims;
        if k == 0 {
            return;
        }
        debug_assert_eq!(dims, model.dims());
        let stride = TrajBuffer::stride(t_n);
        let threads = self.threads();
        let noise = &mut self.noise[..k * t_n * dims];
        let controls = &mut self.controls[..k * t_n * dims];
        let evals = &mut self.evals[..k];
        let states = self.states.data_mut();
        let level = self.simd;
        let lanes = if level == SimdLevel::Reference {
            None
        } else {
            cost.lanes()
        };
        let fill_ns = AtomicU64::new(0);
        let roll_ns = AtomicU64::new(0);
        let row = t_n * dims;
        let (np, up) = (SendPtr(noise.as_mut_ptr()), SendPtr(controls.as_mut_ptr()));
        let (sp, ep) = (SendPtr(states.as_mut_ptr()), SendPtr(evals.as_mut_ptr()));
        let work = |b: usize| {
            let first = b * SAMPLE_BLOCK;
            let m = SAMPLE_BLOCK.min(k - first);
            // SAFETY: block b's ranges of the four buffers are in bounds and disjoint from
            // every other block's; each block index runs once.
            let (n, u, s, e) = unsafe {
                (
                    np.slice(first * row, m * row),
                    up.slice(first * row, m * row),
                    sp.slice(first * stride, m * stride),
                    ep.slice(first, m),
                )
            };
            let t0 = Instant::now();
            fill(b, first, n, u);
            let t1 = Instant::now();
            match &lanes {
                Some(j) => rollout_cost_block(level, model, x0, t_n, u, s, j, e),
                None => {
                    rollout_block(model, x0, t_n, u, s);
                    cost_block(cost, t_n, s, u, dims, e);
                }
            }
            fill_ns.fetch_add((t1 - t0).as_nanos() as u64, Ordering::Relaxed);
            roll_ns.fetch_add(t1.elapsed().as_nanos() as u64, Ordering::Relaxed);
        };
        Team::of(threads).run(k.div_ceil(SAMPLE_BLOCK), &work);
        self.timing = RunTiming {
            fill_ns: fill_ns.into_inner(),
            rollout_cost_ns: roll_ns.into_inner(),
            fused: lanes.is_some(),
        };
    }

    /// Threads a batch runs on: [`Rollouts::threads`] if set, else [`Team::auto_threads`].
    pub fn threads(&self) -> usize {
        self.threads.unwrap_or_else(Team::auto_threads).max(1)
    }

    /// Run one batch through a fused block kernel that writes lane-major deviations (used by
    /// the AVX2 fast path, `control::fast`): `block(b, noise, dev, evals)` fills block `b`'s
    /// unit normals, deviations (`ceil(m / group)` groups of `group` lanes per row) and
    /// evaluations, and returns the nanoseconds it spent on noise. `dev` grows to
    /// `ceil(k / group) * T * dims * group`; neither `controls` nor `states` is written (the
    /// fast path replays the states from the noise when they are asked for,
    /// `control::fast::replay_states`). `group` must divide [`SAMPLE_BLOCK`].
    pub fn run_lane_major(
        &mut self,
        group: usize,
        dev: &mut Vec<f32>,
        block: &LaneBlockKernel<'_>,
    ) {
        let t_n = self.steps;
        let k = self.k;
        let dims = self.dims;
        let row = t_n * dims;
        if k == 0 {
            return;
        }
        assert!(group > 0 && SAMPLE_BLOCK.is_multiple_of(group));
        let dev_len = k.div_ceil(group) * row * group;
        if dev.len() < dev_len {
            dev.resize(dev_len, 0.0);
        }
        let (zp, dp) = (SendPtr(self.noise.as_mut_ptr()), SendPtr(dev.as_mut_ptr()));
        let ep = SendPtr(self.evals.as_mut_ptr());
        assert!(self.noise.len() >= k * row && self.evals.len() >= k);
        let fill_ns = AtomicU64::new(0);
        let roll_ns = AtomicU64::new(0);
        let work = |b: usize| {
            let first = b * SAMPLE_BLOCK;
            let m = SAMPLE_BLOCK.min(k - first);
            let t0 = Instant::now();
            // SAFETY: block b's ranges are in bounds (the buffers hold k samples, dev
            // ceil(k / group) groups; SAMPLE_BLOCK is a multiple of group) and disjoint from
            // every other block's; each block index runs once.
            let (z, d, e) = unsafe {
                (
                    zp.slice(first * row, m * row),
                    dp.slice(first * row, m.div_ceil(group) * row * group),
                    ep.slice(first, m),
                )
            };
            let noise_ns = block(b, z, d, e);
            fill_ns.fetch_add(noise_ns, Ordering::Relaxed);
            roll_ns.fetch_add(
                (t0.elapsed().as_nanos() as u64).saturating_sub(noise_ns),
                Ordering::Relaxed,
            );
        };
        Team::of(self.threads()).run(k.div_ceil(SAMPLE_BLOCK), &work);
        self.timing = RunTiming {
            fill_ns: fill_ns.into_inner(),
            rollout_cost_ns: roll_ns.into_inner(),
            fused: true,
        };
    }
}

/// A fused block kernel for [`Rollouts::run_lane_major`]: `(block, noise, dev, evals)` to
/// nanoseconds spent on noise.
pub type LaneBlockKernel<'a> =
    dyn Fn(usize, &mut [f32], &mut [f32], &mut [Eval]) -> u64 + Sync + 'a;

/// Whether a batch of `k` samples should run on the calling thread (for callers that use
/// rayon directly): a single block, or a single thread ([`Team::auto_threads`]).
pub fn run_inline(k: usize) -> bool {
    k <= SAMPLE_BLOCK || Team::auto_threads() == 1
}

/// Softmax weights `w_k = exp(-(S_k - min S) / lambda) / sum` in f64 (log-sum-exp stable).
/// Non-finite costs get weight 0; if every cost is non-finite the weights are uniform.
/// Returns `(min cost, effective sample size)`.
pub fn softmax_weights(evals: &[Eval], lambda: f64, out: &mut Vec<f64>) -> (f64, f64) {
    softmax_iter(evals.iter().map(|e| e.cost as f64), lambda, out)
}

/// [`softmax_weights`] over plain f64 costs.
pub fn softmax_costs(costs: &[f64], lambda: f64, out: &mut Vec<f64>) -> (f64, f64) {
    softmax_iter(costs.iter().copied(), lambda, out)
}

fn softmax_iter<I>(costs: I, lambda: f64, out: &mut Vec<f64>) -> (f64, f64)
where
    I: Iterator<Item = f64> + Clone,
{
    out.clear();
    let n = costs.clone().count();
    let min = costs
        .clone()
        .filter(|c| c.is_finite())
        .fold(f64::INFINITY, f64::min);
    if !min.is_finite() || n == 0 {
        out.extend((0..n).map(|_| 1.0 / n as f64));
        return (f64::INFINITY, n as f64);
    }
    let inv = 1.0 / lambda;
    let mut sum = 0.0;
    for c in costs {
        let w = if c.is_finite() {
            (-(c - min) * inv).exp()
        } else {
            0.0
        };
        sum += w;
        out.push(w);
    }
    // sum >= 1 (the minimum contributes exp(0)), so this never divides by zero.
    let mut sq = 0.0;
    for w in out.iter_mut() {
        *w /= sum;
        sq += *w * *w;
    }
    (min, 1.0 / sq)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dynamics::{Dynamics, KinematicBicycle};

    #[test]
    fn sincos_is_accurate() {
        for i in -1000..=1000 {
            let x = i as f32 * 1.5 / 1000.0;
            let (s, c) = sincos_small(x);
            assert!(
                (s - x.sin()).abs() < 2e-7 && (c - x.cos()).abs() < 2e-7,
                "{x}"
            );
        }
    }

    #[test]
    fn engine_matches_f64_bicycle() {
        let m = RolloutModel::new(0.2, 1.0, 0.324, 30f64.to_radians()).unwrap();
        let bike = KinematicBicycle::new(1.0, 0.324);
        let t_n = 15;
        let k = 19; // not a multiple of the lane count
        let controls: Vec<f32> = (0..k * t_n)
            .map(|i| ((i * 37 % 23) as f32 / 11.0 - 1.0) * 0.5)
            .collect();
        let x0 = [1.0, -2.0, 2.5];
        let mut states = TrajBuffer::new(k, t_n);
        rollout_block(&m, &x0, t_n, &controls, states.data_mut());
        for i in 0..k {
            let mut s = x0;
            for t in 0..t_n {
                s = bike.step(&s, controls[i * t_n + t] as f64, 0.2);
                let e = states.state(i, t + 1);
                for d in 0..3 {
                    assert!((s[d] - e[d]).abs() < 1e-4, "{i} {t} {d}");
                }
                let v = states.view(i);
                assert!((v.cos[t + 1] as f64 - s[2].cos()).abs() < 1e-4);
                assert!((v.sin[t + 1] as f64 - s[2].sin()).abs() < 1e-4);
            }
        }
    }

    /// One vehicle of each model, with reverse and on-the-spot speeds where the model has them.
    fn every_vehicle() -> [Vehicle; 4] {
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
        ]
    }

    #[test]
    fn engine_matches_f64_vehicle_for_every_model() {
        let vehicles = every_vehicle();
        for v in vehicles {
            let m = RolloutModel::for_vehicle(&v, 0.2).unwrap();
            let d = m.dims();
            let (t_n, k) = (15, 19);
            let controls: Vec<f32> = (0..k * t_n * d)
                .map(|i| {
                    let raw = ((i * 37 % 23) as f32 / 11.0 - 1.0) * 2.0;
                    m.clamp_f32(i % (t_n * d), raw)
                })
                .collect();
            let x0 = [1.0, -2.0, 2.5];
            let mut states = TrajBuffer::new(k, t_n);
            rollout_block(&m, &x0, t_n, &controls, states.data_mut());
            for i in 0..k {
                let mut s = x0;
                for t in 0..t_n {
                    let u: Vec<f64> = controls[(i * t_n + t) * d..(i * t_n + t + 1) * d]
                        .iter()
                        .map(|&c| c as f64)
                        .collect();
                    s = v.step(&s, &u, 0.2);
                    let e = states.state(i, t + 1);
                    for j in 0..3 {
                        assert!((s[j] - e[j]).abs() < 2e-4, "{} {i} {t} {j}", v.name());
                    }
                }
            }
        }
    }

    /// Every SIMD level's fused rollout + J against the reference path (rollout, then
    /// `PathCost::evaluate` per trajectory), for every vehicle model, on a costmap with
    /// obstacles (collisions), a goal inside the reach (stops) and `include_initial` both ways.
    #[test]
    fn fused_levels_match_the_reference_for_every_model() {
        use crate::cost::{PathCost, PathCostParams};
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
        let vehicles = every_vehicle();
        let mut checked = 0;
        for include_initial in [false, true] {
            let params = PathCostParams {
                include_initial,
                ..PathCostParams::default()
            };
            let cost = PathCost::new(&cm, &[1.5, -0.5, 0.3], &params).unwrap();
            for v in vehicles {
                let m = RolloutModel::for_vehicle(&v, 0.2).unwrap();
                let d = m.dims();
                // 37 samples: two full lane groups and a partial one; T = 40 > MAX_GATHER.
                let (t_n, k) = (40, 37);
                let controls: Vec<f32> = (0..k * t_n * d)
                    .map(|i| {
                        let raw = ((i * 7919 % 101) as f32 / 50.0 - 1.0) * 1.5;
                        m.clamp_f32(i % (t_n * d), raw)
                    })
                    .collect();
                let x0 = [0.0, 0.0, 0.1];
                let mut ref_states = TrajBuffer::new(k, t_n);
                let mut ref_evals = vec![Eval::default(); k];
                rollout_block(&m, &x0, t_n, &controls, ref_states.data_mut());
                cost_block(
                    &cost,
                    t_n,
                    ref_states.data_mut(),
                    &controls,
                    d,
                    &mut ref_evals,
                );
                assert!(ref_evals.iter().any(|e| e.collided), "{}", v.name());
                for level in SimdLevel::ALL.into_iter().filter(|l| l.supported()) {
                    let mut states = TrajBuffer::new(k, t_n);
                    let mut evals = vec![Eval::default(); k];
                    rollout_cost_block(
                        level,
                        &m,
                        &x0,
                        t_n,
                        &controls,
                        states.data_mut(),
                        &cost,
                        &mut evals,
                    );
                    // Tolerance: 1e-6 relative on costs, 1e-6 on states (the paths are in
                    // fact bit-identical; see crate::simd).
                    for (a, b) in states.data_mut().iter().zip(ref_states.data_mut().iter()) {
                        assert!((a - b).abs() <= 1e-6 * b.abs().max(1.0), "{level:?}");
                    }
                    let what = format!("{level:?} {}", v.name());
                    crate::control::tests::assert_evals_close(&evals, &ref_evals, 1e-6, &what);
                    // Bit-identical in fact (no FMA contraction, same operation order):
                    // the committed results do not depend on the level.
                    assert_eq!(evals, ref_evals, "{level:?} {}", v.name());
                    // J alone in lanes over stored trajectories (CU candidates).
                    let mut cand = vec![Eval::default(); k];
                    cost_lanes_block(level, &cost, t_n, ref_states.data_mut(), &mut cand);
                    assert_eq!(cand, ref_evals, "candidates {level:?} {}", v.name());
                    checked += 1;
                }
            }
        }
        assert!(checked >= 2 * 4 * 2);
    }

    #[test]
    fn weights_survive_underflow() {
        let evals: Vec<Eval> = [1e6f32, 1e6 + 1.0, 3e7, f32::INFINITY]
            .iter()
            .map(|&c| Eval {
                cost: c,
                collided: false,
            })
            .collect();
        let mut w = Vec::new();
        let (min, ess) = softmax_weights(&evals, 0.01, &mut w);
        assert_eq!(min, 1e6);
        assert!((w.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        assert!(w[0] > 0.99 && w[3] == 0.0 && ess >= 1.0);
        let bad = [Eval {
            cost: f32::NAN,
            collided: true,
        }; 4];
        softmax_weights(&bad, 0.5, &mut w);
        assert!(w.iter().all(|&x| x == 0.25));
    }
}

#[cfg(test)]
mod perf {
    use super::*;
    use crate::control::noise::Noise;
    use crate::cost::{PathCost, PathCostParams};
    use std::time::Instant;

    /// This thread's CPU time in ns (Linux /proc, 10 ms ticks), or wall time elsewhere.
    fn cpu_ns(wall: Instant) -> f64 {
        std::fs::read_to_string("/proc/thread-self/stat")
            .ok()
            .and_then(|t| {
                let f: Vec<&str> = t.rsplit(')').next()?.split_whitespace().collect();
                let u: f64 = f.get(11)?.parse().ok()?;
                let s: f64 = f.get(12)?.parse().ok()?;
                Some((u + s) * 1e7)
            })
            .unwrap_or_else(|| wall.elapsed().as_nanos() as f64)
    }

    /// Manual per-component figures (CPU time):
    /// `RAYON_NUM_THREADS=1 cargo test --release --lib breakdown -- --ignored --nocapture`.
    #[test]
    #[ignore]
    fn breakdown() {
        let (cm, _, goal) = crate::control::bench::scene().unwrap();
        let cost = PathCost::new(&cm, &goal, &PathCostParams::default()).unwrap();
        let m = RolloutModel::new(0.2, 1.0, 0.324, std::f64::consts::FRAC_PI_6).unwrap();
        let k: usize = std::env::var("BK")
            .map(|v| v.parse().unwrap())
            .unwrap_or(2560);
        let t = 15;
        let mut ro = Rollouts::new(k, t, 1);
        let reps = std::env::var("BREPS")
            .map(|v| v.parse().unwrap())
            .unwrap_or(7_680_000 / k);
        let noise = Noise::gaussian(0.1);
        let w = Instant::now();
        let t0 = cpu_ns(w);
        for r in 0..reps {
            let mut rng = crate::control::noise::FastRng::for_block(r as u64, 0);
            for v in ro.noise.iter_mut() {
                *v = noise.sample(&mut rng);
            }
        }
        let per = (cpu_ns(w) - t0) / (reps as f64 * (k * t) as f64);
        println!("noise {per:.2} ns");
        for (i, c) in ro.controls.iter_mut().enumerate() {
            *c = ((i * 7919 % 101) as f32 / 50.0 - 1.0) * 0.5;
        }
        let t0 = cpu_ns(w);
        for _ in 0..reps {
            rollout_block(&m, &[0.0, 0.0, 0.1], t, &ro.controls, ro.states.data_mut());
        }
        let per = (cpu_ns(w) - t0) / (reps as f64 * (k * t) as f64);
        println!("rollout {per:.2} ns");
        let t0 = cpu_ns(w);
        for _ in 0..reps {
            cost_block(
                &cost,
                t,
                ro.states.data_mut(),
                &ro.controls,
                1,
                &mut ro.evals[..k],
            );
        }
        let per = (cpu_ns(w) - t0) / (reps as f64 * (k * t) as f64);
        println!("cost {per:.2} ns");
        let sys = crate::config::resolve("ks-coarse").unwrap();
        use crate::sampler::Sampler;
        let tr = crate::sampler::UniformSampler::new(&sys)
            .sample(5000, 15, 1)
            .unwrap();
        let bank = crate::sampler::TrajectoryBank::new(&tr, &sys).unwrap();
        let mut scratch = Vec::new();
        let mut rng = crate::sampler::block_rng(0, 0);
        let idx: Vec<usize> = bank
            .draw(2500, &mut rng, &mut scratch)
            .iter()
            .map(|&i| i as usize)
            .collect();
        let mut out = TrajBuffer::default();
        let reps = 2000;
        let t0 = cpu_ns(w);
        for _ in 0..reps {
            bank.place(&idx, &[1.0, 2.0, 0.5], &mut out).unwrap();
        }
        println!(
            "place 2500x16 {:.1} us",
            (cpu_ns(w) - t0) / reps as f64 / 1e3
        );
    }
}
