//! `cuniform plot ...`: figures.

use super::common::SamplerArgs;
use clap::{Args, Subcommand};
use cuniform::error::{Error, Result};
use std::path::PathBuf;

/// Plot subcommands.
#[derive(Subcommand, Debug)]
pub enum PlotCommand {
    /// The paper's Fig. 1 view: reachable area, sampled states, heading as colour.
    Samples(PlotSamplesArgs),
    /// Redraw the uniformity bar charts of a stored `uniformity.json` (no sampling).
    Uniformity(PlotUniformityArgs),
}

/// Arguments of `cuniform plot uniformity`.
#[derive(Args, Debug)]
pub struct PlotUniformityArgs {
    /// The `uniformity.json` of `cuniform experiment uniformity`.
    #[arg(long)]
    pub from: PathBuf,
    /// Folder for `uniformity_one_step.png`, `uniformity_trajectory.png` and (when the file
    /// has the overlapping reading) `uniformity_trajectory_overlapping.png`.
    #[arg(long)]
    pub out: PathBuf,
}

/// Arguments of `cuniform plot samples`.
#[derive(Args, Debug)]
pub struct PlotSamplesArgs {
    /// Sampler, system, horizon and seed.
    #[command(flatten)]
    pub sampler: SamplerArgs,
    /// Number of trajectories drawn.
    #[arg(long, default_value_t = 10_000)]
    pub n: usize,
    /// Output PNG.
    #[arg(long)]
    pub out: PathBuf,
}

/// Run a plot subcommand.
pub fn run(c: &PlotCommand) -> Result<()> {
    match c {
        PlotCommand::Samples(a) => {
            if a.n == 0 {
                return Err(Error::Input("--n must be at least 1".into()));
            }
            let p = a.sampler.prepare()?;
            let ls = &p.levelsets;
            let trajs = p.sampler().sample(a.n, ls.steps(), a.sampler.seed)?;
            let reachable: Vec<_> = (0..=ls.steps()).flat_map(|t| ls.centers(t)).collect();
            let title = format!(
                "{} samples ({}, {} s)",
                p.sampler().name(),
                ls.system.model.name(),
                ls.steps() as f64 * ls.system.dt
            );
            cuniform::plot::samples(&a.out, &title, &reachable, &trajs, a.n)?;
            println!("wrote {}", a.out.display());
            Ok(())
        }
        PlotCommand::Uniformity(a) => {
            let reports = cuniform::experiment::uniformity::read_reports(&a.from)?;
            cuniform::experiment::uniformity::uniformity_figures(&a.out, &reports)?;
            println!("wrote the uniformity figures to {}", a.out.display());
            Ok(())
        }
    }
}
