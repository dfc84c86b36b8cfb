//! Pieces shared by several subcommands: sampler selection and output helpers.

use crate::config::{self, System};
use crate::error::{Error, Result};
use crate::experiment::uniformity::{self, UniformityReport};
use crate::levelset::{read_levelsets, LevelSets};
use crate::metrics;
use crate::sampler::{Sampler, UniformSampler};
use clap::{Args, ValueEnum};
use std::io::IsTerminal;
use std::path::PathBuf;

/// Which sampler to use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum SamplerKind {
    /// Uniformly random actions (the baseline).
    Uniform,
}

/// Where the system and level sets come from, and which sampler draws.
#[derive(Args, Debug, Clone)]
pub struct SamplerArgs {
    /// Sampler.
    #[arg(long, value_enum, default_value = "uniform")]
    pub sampler: SamplerKind,
    /// System config: a built-in name (ks, ks-coarse, dubins, dubins-disjoint, random-walk) or a
    /// .toml path. Ignored when --levelsets gives a file (its embedded config is used).
    #[arg(long, default_value = "ks-coarse")]
    pub config: String,
    /// Level sets computed earlier by `cuniform levelsets`.
    #[arg(long)]
    pub levelsets: Option<PathBuf>,
    /// Horizon in seconds (default: the config's). Level sets are recomputed if it differs.
    #[arg(long)]
    pub horizon: Option<f64>,
    /// Random seed.
    #[arg(long, default_value_t = 2025)]
    pub seed: u64,
}

/// A sampler together with the level sets it is judged on.
pub struct Prepared {
    /// Level sets on the level-set grid, at the requested horizon.
    pub levelsets: LevelSets,
    /// The sampler.
    pub sampler: Box<dyn Sampler>,
    /// Its one-step metric source.
    kind: SamplerKind,
}

/// Whether progress bars should be drawn (stderr is a terminal).
pub fn show_progress() -> bool {
    std::io::stderr().is_terminal()
}

fn system_at(base: &System, horizon: Option<f64>) -> Result<System> {
    match horizon {
        None => Ok(base.clone()),
        Some(h) => {
            if !h.is_finite() || h <= 0.0 {
                return Err(Error::Input(format!("--horizon must be positive, got {h}")));
            }
            let steps = config::steps_for(h, base.dt);
            if steps == 0 {
                return Err(Error::Input(format!(
                    "--horizon {h} s is shorter than one step of {} s",
                    base.dt
                )));
            }
            Ok(base.with_steps(steps))
        }
    }
}

impl SamplerArgs {
    /// Build the level sets and the sampler.
    pub fn prepare(&self) -> Result<Prepared> {
        let show = show_progress();
        let (base, stored) = match &self.levelsets {
            Some(p) => {
                let ls = read_levelsets(p)?;
                (ls.system.clone(), Some(ls))
            }
            None => (config::resolve(&self.config)?, None),
        };
        let system = system_at(&base, self.horizon)?;
        let levelsets = match stored {
            Some(ls) if ls.steps() == system.steps => ls,
            _ => LevelSets::compute(&system, show)?,
        };
        let sampler: Box<dyn Sampler> = match self.sampler {
            SamplerKind::Uniform => Box::new(UniformSampler::new(&system)),
        };
        Ok(Prepared {
            levelsets,
            sampler,
            kind: self.sampler,
        })
    }
}

impl Prepared {
    /// The system being sampled.
    pub fn system(&self) -> &System {
        &self.levelsets.system
    }

    /// Run the uniformity evaluation with `n` trajectories.
    pub fn evaluate(&self, n: usize, seed: u64) -> Result<UniformityReport> {
        if n == 0 {
            return Err(Error::Input("--n must be at least 1".into()));
        }
        let ls = &self.levelsets;
        let one_step = match self.kind {
            SamplerKind::Uniform => metrics::one_step(ls, &UniformSampler::new(&ls.system)),
        };
        let analysis = if ls.system.analysis_grid == ls.system.grid {
            ls.clone()
        } else {
            LevelSets::compute_on(&ls.system, &ls.system.analysis_grid, show_progress())?
        };
        uniformity::evaluate(self.sampler.as_ref(), one_step, ls, &analysis, n, seed)
    }
}

/// Print `value` as one JSON object on stdout.
pub fn print_json(value: &impl serde::Serialize) -> Result<()> {
    let s = serde_json::to_string(value)
        .map_err(|e| Error::Input(format!("cannot serialise the result: {e}")))?;
    println!("{s}");
    Ok(())
}
