//! Where CU-MPPI's trajectory bank comes from.

use crate::config;
use crate::error::{Error, Result};
use crate::sampler::{Sampler, TrajectoryBank, UniformSampler};
use std::sync::Arc;

/// Sources of robot-frame trajectories for the CU variants' bank.
#[derive(Debug, Clone, PartialEq)]
pub enum BankSource {
    /// Uniformly random actions (a baseline bank, not C-Uniform).
    Uniform,
}

impl BankSource {
    /// Parse a `--bank` argument.
    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "uniform" => Ok(Self::Uniform),
            other => Err(Error::Input(format!("--bank `{other}`: expected uniform"))),
        }
    }

    /// Build a bank of `n` trajectories of `steps` steps for the paper's bicycle.
    pub fn build(&self, n: usize, steps: usize, seed: u64) -> Result<Arc<TrajectoryBank>> {
        let sys = config::resolve("ks")?.with_steps(steps);
        let trajs = match self {
            Self::Uniform => UniformSampler::new(&sys).sample(n, steps, seed)?,
        };
        Ok(Arc::new(TrajectoryBank::new(&trajs)?))
    }
}
