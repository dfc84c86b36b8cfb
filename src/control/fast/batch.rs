//! The inputs the fast path's kernels share: the batch description, the lane group and the
//! lane model of a vehicle. A file of its own so that the AVX2 kernels (in `fast.rs`) and
//! the portable ones (`portable.rs`) both read it without importing each other.

use crate::control::rollout::RolloutModel;
use crate::cost::PathCost;
use crate::dynamics::{State, Vehicle};
use crate::sampler::noise::CounterRng;
use crate::simd::{SimdLevel, SHORT_TRIG_MAX};

/// Lanes of one group (one `__m256` of f32), and of the lane-major deviations.
pub const GROUP: usize = 8;

/// Which lane model a vehicle runs.
pub(super) fn model_code(v: &Vehicle) -> u8 {
    match v {
        Vehicle::Bicycle { .. } => 0,
        Vehicle::BicycleSpeed { .. } => 1,
        Vehicle::Unicycle { .. } => 2,
        Vehicle::Dubins { .. } => 3,
    }
}

/// Whether every angle the kernels take a sine and cosine of in a batch of `model` is at most
/// [`SHORT_TRIG_MAX`] in magnitude, so that the shorter [`crate::simd::sincos_short`] is
/// accurate: the steering angle (bicycles) and each step's heading change, bounded from the
/// model's control limits (the kernels clamp every control to them, NaN included). The bound
/// carries a 0.1 % margin for the rounding of the kernels' own tangent.
pub(super) fn short_trig(model: &RolloutModel) -> bool {
    // The larger magnitude of the two limits; NaN when either is NaN (a NaN limit leaves
    // the kernels' clamp open on that side).
    let b = |d: usize| {
        let (l, h) = (model.lo[d].abs(), model.hi[d].abs());
        if l.is_nan() || h.is_nan() {
            f32::NAN
        } else {
            l.max(h)
        }
    };
    let (_, k, dt) = model.lane_consts();
    let max = SHORT_TRIG_MAX / 1.001;
    // Comparisons with NaN are false: no short series.
    match model_code(&model.vehicle) {
        0 => b(0) <= max && k.abs() * b(0).tan() <= max,
        1 => b(0) <= max && k.abs() * b(1) * b(0).tan() <= max,
        _ => b(0) * dt.abs() <= max,
    }
}

/// Calls `f::<M, S>(args)` for lane model code `M` (see [`model_code`]) and short-series flag
/// `S` (see [`short_trig`]): the one place the kernels' monomorphisations are chosen.
macro_rules! with_lane_model {
    ($code:expr, $short:expr, $($f:ident)::+ ($($a:expr),* $(,)?)) => {
        match ($code, $short) {
            (0, false) => $($f)::+::<0, false>($($a),*),
            (0, true) => $($f)::+::<0, true>($($a),*),
            (1, false) => $($f)::+::<1, false>($($a),*),
            (1, true) => $($f)::+::<1, true>($($a),*),
            (2, false) => $($f)::+::<2, false>($($a),*),
            (2, true) => $($f)::+::<2, true>($($a),*),
            (_, false) => $($f)::+::<3, false>($($a),*),
            (_, true) => $($f)::+::<3, true>($($a),*),
        }
    };
}
pub(super) use with_lane_model;

/// The read-only inputs of one batch (shared by every block and thread).
#[derive(Debug, Clone, Copy)]
pub struct FastBatch<'a> {
    /// Rollout model.
    pub model: &'a RolloutModel,
    /// Start state.
    pub x0: State,
    /// Horizon T.
    pub steps: usize,
    /// The f32 nominal, `uf[t * dims + d]`.
    pub uf: &'a [f32],
    /// Noise std of each control entry.
    pub sigma: [f32; 2],
    /// Whether the update uses the clipped perturbation (`u - uf`) or the raw one.
    pub clipped: bool,
    /// Sample 0 is noise-free.
    pub zero_first: bool,
    /// Noise seed of this iteration.
    pub seed: u64,
    /// The counter-based generator of the noise.
    pub rng: CounterRng,
    /// The cost.
    pub cost: &'a PathCost<'a>,
    /// SIMD level: the AVX2 kernels where [`super::available`], else the portable ones.
    pub level: SimdLevel,
}

/// The scalar constants both kernels' control sides start from: the model's lane constants
/// (`RolloutModel::lane_consts`), the noise std and control bounds of each entry, and the start
/// state as `[x, y, heading, cos, sin]` in f32 (the AVX2 kernels broadcast them).
#[derive(Debug, Clone, Copy)]
pub(super) struct DriveConsts {
    pub(super) kc: (f32, f32, f32),
    pub(super) sigma: [f32; 2],
    pub(super) lo: [f32; 2],
    pub(super) hi: [f32; 2],
    pub(super) x0: [f32; 5],
}

impl DriveConsts {
    /// The constants of a batch of `model` from `x0` with noise std `sigma`.
    pub(super) fn new(model: &RolloutModel, x0: State, sigma: [f32; 2]) -> Self {
        let (s0, c0) = x0[2].sin_cos();
        Self {
            kc: model.lane_consts(),
            sigma,
            lo: [model.lo[0], model.lo[1]],
            hi: [model.hi[0], model.hi[1]],
            x0: [
                x0[0] as f32,
                x0[1] as f32,
                x0[2] as f32,
                c0 as f32,
                s0 as f32,
            ],
        }
    }
}
