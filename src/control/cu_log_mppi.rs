//! CU-LogMPPI: CU-MPPI whose MPPI stage uses log-MPPI's normal x log-normal noise (the
//! variant the released CU-MPPI code actually runs).

use super::cu_mppi::CuMppi;
use super::rollout::{RolloutModel, TrajBuffer};
use super::{Command, Controller, ControllerConfig, Diagnostics, Problem};
use crate::dynamics::State;
use crate::error::Result;
use crate::sampler::TrajectoryBank;
use std::sync::Arc;

/// CU-LogMPPI: [`CuMppi`] with [`super::noise::Noise::NormalLogNormal`] noise.
#[derive(Debug, Clone)]
pub struct CuLogMppi(CuMppi);

impl CuLogMppi {
    /// CU-LogMPPI from `cfg` and a trajectory bank.
    pub fn new(cfg: &ControllerConfig, bank: Arc<TrajectoryBank>) -> Result<Self> {
        let noise = cfg.mppi.log_normal_noise();
        Ok(Self(CuMppi::with_noise(cfg, bank, noise, "cu_log_mppi")?))
    }
}

impl Controller for CuLogMppi {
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
    fn candidates(&self) -> Option<&TrajBuffer> {
        self.0.candidates()
    }
    fn reset(&mut self) {
        self.0.reset()
    }
    fn model(&self) -> &RolloutModel {
        self.0.model()
    }
}
