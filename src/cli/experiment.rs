//! `cuniform experiment ...`: the paper's experiments, one command each.

use super::common::show_progress;
use crate::error::Result;
use crate::experiment::bank::BankSource;
use crate::experiment::episodes::Shard;
use crate::experiment::suite::{self, SuiteOptions};
use clap::{Args, Subcommand};
use std::path::PathBuf;

/// Experiment subcommands.
#[derive(Subcommand, Debug)]
pub enum ExperimentCommand {
    /// Configuration-to-configuration tasks in open space (paper Sec. VI-C, Figs. 5-6).
    C2c(SuiteArgs),
    /// Sudden-obstacle corridors (paper Sec. VI-D, Table I).
    Dynamic(SuiteArgs),
    /// The 300 BARN worlds (paper Sec. VI-E, Table II).
    Barn(SuiteArgs),
}

/// Options of a closed-loop experiment.
#[derive(Args, Debug)]
pub struct SuiteArgs {
    /// Output folder (rows JSON, markdown table).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// A few scenarios and trials only (smoke runs).
    #[arg(long)]
    pub quick: bool,
    /// Run only shard i of n (1-based), e.g. `--shard 3/8`; merge with `cuniform report merge`.
    #[arg(long, default_value = "1/1")]
    pub shard: String,
    /// Trials per scenario and method (default: the paper's).
    #[arg(long)]
    pub trials: Option<usize>,
    /// Source of the CU variants' trajectory bank.
    #[arg(long, default_value = "uniform")]
    pub bank: String,
    /// Trajectories in the bank.
    #[arg(long, default_value_t = 100_000)]
    pub bank_size: usize,
    /// Sudden-obstacle experiment: layouts per obstacle count (paper: 10).
    #[arg(long)]
    pub layouts: Option<usize>,
    /// Only these controllers (comma-separated: mppi,log_mppi,svg_mppi,cu_mppi,cu_log_mppi).
    #[arg(long, value_delimiter = ',')]
    pub controllers: Option<Vec<String>>,
}

/// Run an experiment subcommand.
pub fn run(c: &ExperimentCommand) -> Result<()> {
    let (name, a) = match c {
        ExperimentCommand::C2c(a) => ("c2c", a),
        ExperimentCommand::Dynamic(a) => ("dynamic", a),
        ExperimentCommand::Barn(a) => ("barn", a),
    };
    let shard = Shard::parse(&a.shard)?;
    let source = BankSource::parse(&a.bank)?;
    let size = a.bank_size;
    let bank = move |steps: usize| source.build(size, steps, 2025);
    let out = a
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from(format!("results/{name}")));
    let kinds = match &a.controllers {
        Some(names) => Some(
            names
                .iter()
                .map(|n| super::run::kind_by_name(n))
                .collect::<Result<Vec<_>>>()?,
        ),
        None => None,
    };
    let o = SuiteOptions {
        quick: a.quick,
        shard,
        out: out.clone(),
        show: show_progress(),
        bank: &bank,
        trials: a.trials,
        kinds,
        layouts: a.layouts,
    };
    let res = match c {
        ExperimentCommand::C2c(_) => suite::c2c(&o)?,
        ExperimentCommand::Dynamic(_) => suite::dynamic(&o)?,
        ExperimentCommand::Barn(_) => suite::barn(&o)?,
    };
    print!("{}", suite::table(&res));
    println!("wrote {}", out.display());
    Ok(())
}
