//! The uniformity evaluation of one sampler: one-step and trajectory-based metrics per level.

use crate::error::{Error, Result};
use crate::levelset::LevelSets;
use crate::metrics::{self, OneStep};
use crate::sampler::Sampler;
use serde::Serialize;
use std::time::Instant;

/// Everything `cuniform uniformity` reports for one sampler. Arrays are per level, index `t - 1`
/// for level L_t, t = 1..=T (level 0 is a single cell and trivially uniform).
#[derive(Debug, Clone, Serialize)]
pub struct UniformityReport {
    /// Sampler name.
    pub sampler: String,
    /// Trajectories sampled for the trajectory metric.
    pub n: usize,
    /// Seed of the trajectory sample.
    pub seed: u64,
    /// Number of steps T.
    pub steps: usize,
    /// Level labels 1..=T (for tables and plots).
    pub levels: Vec<usize>,
    /// |L_t| on the level-set grid, t = 0..=T.
    pub sizes: Vec<usize>,
    /// |L_t| on the analysis grid, t = 0..=T.
    pub analysis_sizes: Vec<usize>,
    /// One-step uniformity H(p)/ln|L_t|.
    pub one_step: Vec<f64>,
    /// Fraction of one-step mass that left L_t.
    pub escaped: Vec<f64>,
    /// Trajectory-based entropy ratio H/ln(min(N, n_t)).
    pub trajectory: Vec<f64>,
    /// Fraction of the cells of L_t (analysis grid) hit.
    pub coverage: Vec<f64>,
    /// Fraction of the states at step t that lie in L_t (analysis grid).
    pub in_set: Vec<f64>,
    /// Mean of `one_step`.
    pub mean_one_step: f64,
    /// Mean of `trajectory`.
    pub mean_trajectory: f64,
    /// Wall-clock seconds of the evaluation (sampling and both metrics).
    pub seconds: f64,
}

/// Evaluate `sampler`: `one_step` is its one-step metric on `ls` (computed by the caller, since
/// policies and flows produce it differently); `n` trajectories drawn with `seed` are scored on
/// `analysis` (level sets on the analysis grid, at least as many steps as `ls`).
pub fn evaluate(
    sampler: &dyn Sampler,
    one_step: OneStep,
    ls: &LevelSets,
    analysis: &LevelSets,
    n: usize,
    seed: u64,
) -> Result<UniformityReport> {
    let steps = ls.steps();
    if analysis.steps() < steps {
        return Err(Error::Input(format!(
            "analysis level sets have {} steps, need {steps}",
            analysis.steps()
        )));
    }
    let start = Instant::now();
    let trajs = sampler.sample(n, steps, seed)?;
    let tm = metrics::trajectory(&trajs, analysis);
    Ok(UniformityReport {
        sampler: sampler.name().to_string(),
        n,
        seed,
        steps,
        levels: (1..=steps).collect(),
        sizes: ls.sizes(),
        analysis_sizes: analysis.sizes()[..=steps].to_vec(),
        mean_one_step: metrics::mean(&one_step.uniformity),
        mean_trajectory: metrics::mean(&tm.ratio),
        one_step: one_step.uniformity,
        escaped: one_step.escaped,
        trajectory: tm.ratio,
        coverage: tm.coverage,
        in_set: tm.in_set,
        seconds: start.elapsed().as_secs_f64(),
    })
}
