//! log-MPPI (Mohamed et al.): MPPI whose steering noise is normal x log-normal, heavier-tailed
//! than a Gaussian of the same variance. The parameterisation (`mppi.log_normal`) and its
//! effective std are documented in [`super::noise`].

use super::mppi::Mppi;
use super::rollout::{RolloutModel, TrajBuffer};
use super::{Command, Controller, ControllerConfig, Diagnostics, Problem};
use crate::dynamics::State;
use crate::error::Result;

/// log-MPPI: [`Mppi`] with [`super::noise::Noise::NormalLogNormal`] noise.
#[derive(Debug, Clone)]
pub struct LogMppi(Mppi);

impl LogMppi {
    /// log-MPPI from `cfg` (`model` and `mppi` sections; `mppi.sigma` is the normal factor's std).
    pub fn new(cfg: &ControllerConfig) -> Result<Self> {
        let noise = cfg.mppi.log_normal_noise();
        Ok(Self(Mppi::with_noise(cfg, noise, "log_mppi")?))
    }

    /// The effective steering-noise std (rad) of this configuration.
    pub fn effective_std(&self) -> f64 {
        self.0.core().noise[0].effective_std()
    }
}

impl Controller for LogMppi {
    fn name(&self) -> &'static str {
        self.0.name()
    }
    fn step(&mut self, state: &State, problem: &Problem<'_>) -> Result<Command> {
        self.0.step(state, problem)
    }
    fn diagnostics(&self) -> &Diagnostics {
        self.0.diagnostics()
    }
    fn samples(&self) -> &TrajBuffer {
        self.0.samples()
    }
    fn reset(&mut self) {
        self.0.reset()
    }
    fn model(&self) -> &RolloutModel {
        self.0.model()
    }
}
