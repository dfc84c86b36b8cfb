//! The inputs the fast path's kernels share: the batch description, the lane group and the
//! lane model of a vehicle. A file of its own so that the AVX2 kernels (in `fast.rs`) and
//! the portable ones (`portable.rs`) both read it without importing each other.

use crate::control::rollout::RolloutModel;
use crate::cost::PathCost;
use crate::dynamics::{State, Vehicle};
use crate::simd::SimdLevel;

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
    /// Philox seed of this iteration.
    pub seed: u64,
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
