//! Sampling-based MPC for the kinematic bicycle: MPPI, log-MPPI, SVG-MPPI, CU-MPPI and
//! CU-LogMPPI behind one [`Controller`] trait, on a shared rollout and cost engine
//! ([`rollout`]).
//!
//! A controller takes the current state and a [`Problem`] (the trajectory cost to minimise)
//! and returns a [`Command`]; [`Controller::diagnostics`] then describes the tick (nominal,
//! solution, its predicted states, per-stage timing, collision flags) and
//! [`Controller::samples`] exposes the sampled trajectories for plotting. Nothing allocates per
//! tick once the first tick has sized the workspaces.
//!
//! Hyperparameters live in [`ControllerConfig`] (TOML, see `configs/controllers/*.toml`);
//! [`ControllerConfig::build`] makes the controller it names.
//!
//! ```
//! use cuniform::config::resolve;
//! use cuniform::control::{ControllerConfig, ControllerKind, Problem};
//! use cuniform::sampler::{Sampler, TrajectoryBank, UniformSampler};
//! use cuniform::world::{Circle, Costmap, InflationParams};
//! use std::sync::Arc;
//!
//! // A uniform-action bank stands in for Neural C-Uniform trajectories.
//! let sys = resolve("ks-coarse")?;
//! let bank = TrajectoryBank::new(&UniformSampler::new(&sys).sample(500, 15, 1)?, &sys)?;
//! let mut cfg = ControllerConfig::new(ControllerKind::CuMppi);
//! cfg.mppi.samples = 200;
//! let mut ctl = cfg.build(Some(Arc::new(bank)))?;
//!
//! let obstacles = [Circle { x: 2.0, y: 0.0, r: 0.5 }];
//! let map = Costmap::from_circles(&obstacles, -2.0, -4.0, 0.05, 160, 160, &InflationParams::default())?;
//! let cost = cfg.cost.build(&map, &[4.0, 0.0, 0.0])?;
//! let cmd = ctl.step(&[0.0, 0.0, 0.0], &Problem::new(&cost))?;
//! assert!(cmd.steering.abs() <= 30f64.to_radians());
//! println!("{:?}", ctl.diagnostics().timing);
//! # Ok::<(), cuniform::Error>(())
//! ```

pub mod bench;
mod config;
mod cu_log_mppi;
mod cu_mppi;
pub mod fast;
mod log_mppi;
mod mppi;
/// The noise distributions (they live with the samplers, which share them).
pub use crate::sampler::noise;
pub mod registry;
pub mod rollout;
mod svg_mppi;
pub mod team;

pub use config::{
    CandidateDraw, ControllerConfig, ControllerKind, CuParams, ModelParams, MppiParams, SvgParams,
    UpdateRule, MAX_SAMPLES,
};
pub use cu_log_mppi::CuLogMppi;
pub use cu_mppi::CuMppi;
pub use log_mppi::LogMppi;
pub use mppi::{initial_controls, Mppi, MppiCore, SolveInfo};
pub use svg_mppi::SvgMppi;

use crate::cost::Cost;
use crate::dynamics::{State, Vehicle, MAX_CONTROLS};
use crate::error::{Error, Result};
use rollout::{RolloutModel, TrajBuffer};

/// What to optimise: the trajectory cost (it carries the goal and the costmap).
#[derive(Clone, Copy)]
pub struct Problem<'a> {
    /// Cost of a world-frame trajectory; lower is better.
    pub cost: &'a dyn Cost,
}

impl<'a> Problem<'a> {
    /// A problem minimising `cost`.
    pub fn new(cost: &'a dyn Cost) -> Self {
        Self { cost }
    }
}

/// Whether a command is the optimiser's or a fallback.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CommandStatus {
    /// The first control of the optimised sequence.
    #[default]
    Optimal,
    /// Every sample of the last solve collided: the command is the configured [`Fallback`].
    Infeasible,
    /// The optimised sequence was not finite (overflow): the command is the [`Fallback`].
    NonFinite,
}

/// What a controller commands when no sampled trajectory is collision-free (as Nav2's MPPI
/// optimizer's fallback), or when the solution is not finite.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Fallback {
    /// Apply the optimiser's command anyway (today's behaviour), flagged as infeasible. A
    /// non-finite solution becomes zero steering at the slowest-magnitude speed.
    #[default]
    Hold,
    /// Zero steering at the admissible speed closest to zero (a full stop where 0 is allowed;
    /// constant-speed vehicles cannot slow down, so this is zero steering at their speed).
    Brake,
    /// Zero steering at the most negative admissible speed (falls back to `brake` for
    /// vehicles that cannot reverse).
    Reverse,
}

/// The command to apply now.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Command {
    /// Angular control: the steering angle (rad, bicycle) or the turn rate (rad/s, unicycle and
    /// Dubins), within the vehicle's bounds.
    pub steering: f64,
    /// Forward speed (m/s; negative = reverse).
    pub speed: f64,
    /// The control vector to apply (`[steering, speed]`, or `[steering, 0]` for constant-speed
    /// vehicles, whose speed is fixed).
    pub controls: [f64; MAX_CONTROLS],
    /// Whether this is the optimiser's command or a fallback.
    pub status: CommandStatus,
}

impl Command {
    /// The command for the first control `u0` of a solution (`dims` entries), applying
    /// `fallback` when `all_collided` or when `u0` is not finite.
    pub fn from_solution(
        vehicle: &Vehicle,
        u0: &[f64],
        all_collided: bool,
        fallback: Fallback,
    ) -> Self {
        let dims = vehicle.dims();
        let finite = u0.iter().take(dims).all(|v| v.is_finite());
        let status = if !finite {
            CommandStatus::NonFinite
        } else if all_collided {
            CommandStatus::Infeasible
        } else {
            CommandStatus::Optimal
        };
        let mut controls = [0.0; MAX_CONTROLS];
        let (lo, hi) = vehicle.bounds();
        let slowest = || 0.0f64.clamp(lo[1], hi[1]);
        match (status, fallback) {
            (CommandStatus::Optimal, _) | (CommandStatus::Infeasible, Fallback::Hold) => {
                controls[..dims].copy_from_slice(&u0[..dims]);
                vehicle.clamp(&mut controls);
            }
            (_, Fallback::Reverse) if vehicle.can_reverse() => controls[1] = lo[1],
            _ => {
                if dims == 2 {
                    controls[1] = slowest();
                }
            }
        }
        Command {
            steering: controls[0],
            speed: vehicle.speed_of(&controls),
            controls,
            status,
        }
    }
}

/// Wall-clock time of each stage of the last tick, in nanoseconds.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct StageTiming {
    /// Nominal selection: CU bank draw + placement + scoring, or SVG guide transport.
    pub select_ns: u64,
    /// Noise, rollout and cost of the main sample batch (all iterations).
    pub rollout_ns: u64,
    /// The noise (and clamped controls) part of `rollout_ns`, summed over sample blocks.
    pub noise_ns: u64,
    /// The noise was drawn inside the fused rollout (ARS on the fast path): its time is in
    /// `rollout_ns`, and `noise_ns` is about 0.
    pub noise_in_rollout: bool,
    /// Weights and the control update (all iterations).
    pub update_ns: u64,
    /// The whole tick.
    pub total_ns: u64,
}

/// What happened in the last tick.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Diagnostics {
    /// The nominal control sequence the final MPPI stage sampled around (rad).
    pub nominal: Vec<f64>,
    /// The optimised control sequence; the command is its first element (rad).
    pub optimal: Vec<f64>,
    /// States predicted under `optimal` from the current state (T + 1 states).
    pub optimal_states: Vec<State>,
    /// Lowest sampled cost in the final MPPI stage.
    pub min_cost: f64,
    /// Effective sample size 1 / sum w^2 of the final weights.
    pub effective_samples: f64,
    /// Fraction of main-batch samples that collided.
    pub collision_fraction: f64,
    /// Every main-batch sample collided (the command is still finite, but unreliable).
    pub all_collided: bool,
    /// CU variants: which candidate became the nominal (`bank_draws` = the previous optimum).
    pub selected: Option<usize>,
    /// CU variants: cost of the selected candidate.
    pub selected_cost: f64,
    /// Trajectories rolled out through the dynamics this tick (all stages; CU variants: the
    /// MPPI samples and the previous optimum, not the placed bank candidates).
    pub rollouts: usize,
    /// CU variants: bank trajectories placed at the state and scored this tick (not rolled
    /// out); 0 for the others.
    pub placed: usize,
    /// CU variants: the candidates were scored from the bank's 16-bit packed copy (the fast
    /// path with `cu.packed`) rather than its f32 rows.
    pub packed: bool,
    /// Per-stage timing.
    pub timing: StageTiming,
}

/// A receding-horizon controller.
pub trait Controller: Send {
    /// Short name (`mppi`, `log_mppi`, `svg_mppi`, `cu_mppi`, `cu_log_mppi`).
    fn name(&self) -> &'static str;

    /// Plan from `state` and return the command to apply now. Errors on a non-finite state.
    fn step(&mut self, state: &State, problem: &Problem<'_>) -> Result<Command>;

    /// Diagnostics of the last [`Controller::step`].
    fn diagnostics(&self) -> &Diagnostics;

    /// The main batch of sampled trajectories of the last step (world frame), for plotting.
    fn samples(&self) -> &TrajBuffer;

    /// CU variants: the C-Uniform candidates placed at the last pose (world frame).
    fn candidates(&self) -> Option<&TrajBuffer> {
        None
    }

    /// Forget the warm start and the tick counter (the RNG restarts from the seed).
    fn reset(&mut self);

    /// The vehicle model and rollout step this controller plans with; the simulator drives
    /// this same vehicle, so the plan and the plant cannot disagree.
    fn model(&self) -> &RolloutModel;
}

/// Error unless every entry of `state` is finite.
pub fn check_state(state: &State) -> Result<()> {
    if state.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(Error::Input(format!("state {state:?} is not finite")))
    }
}

/// SplitMix64 finaliser: derives per-tick, per-stage seeds from the config seed.
pub fn mix_seed(seed: u64, tick: u64, stage: u64) -> u64 {
    let mut z =
        seed ^ tick.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ stage.wrapping_mul(0xD1B5_4A32_D192_ED03);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Shift a control sequence left by one step, repeating the last element (warm start).
pub fn shift_left(u: &mut [f64]) {
    shift_by(u, 1.0);
}

/// Shift a control sequence left by `s` steps (fractional: linear interpolation), holding the
/// last element. `s` = control period / model dt keeps the warm start in step with real time
/// (0.5 for a 10 Hz loop on 0.2 s steps; the released code shifts by 1).
pub fn shift_by(u: &mut [f64], s: f64) {
    shift_by_dims(u, 1, s);
}

/// [`shift_by`] for a flattened sequence of `dims` control entries per step (`u[t * dims + d]`):
/// each entry's sequence is shifted on its own.
pub fn shift_by_dims(u: &mut [f64], dims: usize, s: f64) {
    let dims = dims.max(1);
    let n = u.len() / dims;
    if n < 2 || s.is_nan() || s <= 0.0 {
        return;
    }
    let last = (n - 1) as f64;
    for d in 0..dims {
        for t in 0..n {
            let x = (t as f64 + s).min(last);
            let i = x.floor() as usize;
            let f = x - i as f64;
            let j = (i + 1).min(n - 1);
            // Reads at steps >= t only, so the in-place forward sweep is safe.
            u[t * dims + d] = u[i * dims + d] * (1.0 - f) + u[j * dims + d] * f;
        }
    }
}

#[cfg(test)]
mod tests;
