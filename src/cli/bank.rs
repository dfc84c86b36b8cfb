//! `cuniform bank`: pre-sample the robot-frame trajectory bank CU-MPPI draws from.

use super::common::print_json;
use clap::Args;
use cuniform::config::steps_for;
use cuniform::error::{Error, Result};
use cuniform::sampler::write_trajectories;
use cuniform::sampler::{bank_file, BankSource};
use serde::Serialize;
use std::path::PathBuf;

/// Arguments of `cuniform bank`.
#[derive(Args, Debug)]
pub struct BankArgs {
    /// Source: `neural`, `flow`, `flow-balanced` or `uniform`.
    #[arg(long, default_value = "neural")]
    pub sampler: String,
    /// Neural C-Uniform model (implies `--sampler neural`; default: the shipped model).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Vehicle file (or built-in name) to build the bank for, at its time step; default the
    /// paper's car. A `--model` must have been trained for it.
    #[arg(long)]
    pub config: Option<String>,
    /// Number of trajectories.
    #[arg(long, default_value_t = 100_000)]
    pub n: usize,
    /// Horizon in seconds (steps = floor(horizon / 0.2)).
    #[arg(long, default_value_t = 4.5)]
    pub horizon: f64,
    /// Seed.
    #[arg(long, default_value_t = 2025)]
    pub seed: u64,
    /// Output trajectory file (`.traj`).
    #[arg(long)]
    pub out: PathBuf,
    /// Print one JSON summary object.
    #[arg(long)]
    pub json: bool,
}

#[derive(Serialize)]
struct Summary {
    sampler: String,
    n: usize,
    steps: usize,
    out: PathBuf,
}

/// Run `cuniform bank`.
pub fn run(a: &BankArgs) -> Result<()> {
    if a.n == 0 {
        return Err(Error::Input("--n must be at least 1".into()));
    }
    if !(a.horizon.is_finite() && a.horizon > 0.0) {
        return Err(Error::Input(format!(
            "--horizon must be positive, got {}",
            a.horizon
        )));
    }
    if !matches!(
        a.out.extension().and_then(|e| e.to_str()),
        Some("traj" | "cuntraj")
    ) {
        return Err(Error::Input("--out must end in .cuntraj or .traj".into()));
    }
    let system = a
        .config
        .as_deref()
        .map(cuniform::config::resolve)
        .transpose()?;
    let dt = system.as_ref().map_or(0.2, |s| s.dt);
    let steps = steps_for(a.horizon, dt);
    if steps == 0 || steps > 1000 {
        return Err(Error::Input(format!(
            "--horizon {} s gives {steps} steps of {dt} s (need 1 to 1000)",
            a.horizon
        )));
    }
    // About 2 GB of f64 states at 15 steps; larger banks are not useful for a controller.
    const MAX_BANK: usize = 5_000_000;
    if a.n > MAX_BANK {
        return Err(Error::Input(format!("--n must be at most {MAX_BANK}")));
    }
    let source = match &a.model {
        Some(m) => BankSource::Neural(m.clone()),
        None => BankSource::parse(&a.sampler)?,
    };
    let f = bank_file(&source, system.as_ref(), &a.sampler, a.n, steps, a.seed)?;
    write_trajectories(&f, &a.out)?;
    let s = Summary {
        sampler: a.sampler.clone(),
        n: a.n,
        steps,
        out: a.out.clone(),
    };
    if a.json {
        print_json(&s)
    } else {
        println!(
            "{} {} trajectories of {} steps written to {}",
            s.n,
            s.sampler,
            s.steps,
            a.out.display()
        );
        Ok(())
    }
}
