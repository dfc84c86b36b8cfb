//! `cuniform uniformity`: one-step and trajectory-based uniformity of a sampler.

use super::common::{print_json, SamplerArgs};
use clap::Args;
use cuniform::error::Result;
use cuniform::fileio::write_atomic;
use cuniform::limits;
use cuniform::report;
use std::path::PathBuf;

/// Arguments of `cuniform uniformity`.
#[derive(Args, Debug)]
pub struct UniformityArgs {
    /// Sampler, system, horizon and seed.
    #[command(flatten)]
    pub sampler: SamplerArgs,
    /// Trajectories for the trajectory-based metric.
    #[arg(long, default_value_t = 100_000)]
    pub n: usize,
    /// Print one JSON object (`one_step`, `trajectory`, `mean_one_step`, `mean_trajectory`,
    /// `coverage`, `in_set`, ...) on stdout.
    #[arg(long)]
    pub json: bool,
    /// Also write the JSON report to this file.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// Run `cuniform uniformity`.
pub fn run(a: &UniformityArgs) -> Result<()> {
    limits::count("--n", a.n, limits::MAX_TRAJECTORIES)?;
    let p = a.sampler.prepare()?;
    limits::trajectories("--n", a.n, p.levelsets.steps())?;
    let r = p.evaluate(a.n, a.sampler.seed)?;
    if let Some(out) = &a.out {
        let text = serde_json::to_string_pretty(&r).expect("report serialises");
        write_atomic(out, text.as_bytes())?;
    }
    if a.json {
        print_json(&r)
    } else {
        print!("{}", report::uniformity_markdown(std::slice::from_ref(&r)));
        Ok(())
    }
}
