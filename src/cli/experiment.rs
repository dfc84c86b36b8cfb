//! `cuniform experiment ...`: the paper's experiments, one command each.

use super::common::{show_progress, ControllerParser};
use clap::{Args, Subcommand};
use cuniform::control::ControllerKind;
use cuniform::error::Result;
use cuniform::experiment::episodes::Shard;
use cuniform::experiment::suite::{self, SuiteOptions};
use cuniform::sampler::BankSource;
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
    /// Uniformity of Neural C-Uniform, flow C-Uniform and uniform actions: trained on 3 s,
    /// evaluated on 4 s (paper Fig. 4), plus the Fig. 1 sample comparison.
    Uniformity(UniformityArgs),
}

/// Options of `cuniform experiment uniformity`.
#[derive(Args, Debug)]
pub struct UniformityArgs {
    /// Neural C-Uniform model (default: the shipped `models/neural-ks-coarse.safetensors`).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Train a fresh model (paper defaults) on `--config` before evaluating.
    #[arg(long)]
    pub train: bool,
    /// Epochs when training.
    #[arg(long, default_value_t = 20)]
    pub epochs: usize,
    /// System to train on.
    #[arg(long, default_value = "ks-coarse")]
    pub config: String,
    /// Evaluation horizon in seconds.
    #[arg(long, default_value_t = 4.0)]
    pub horizon: f64,
    /// Trajectories per sampler.
    #[arg(long, default_value_t = 100_000)]
    pub n: usize,
    /// Seed.
    #[arg(long, default_value_t = 2025)]
    pub seed: u64,
    /// Output folder.
    #[arg(long, default_value = "results/uniformity")]
    pub out: PathBuf,
    /// The states the flow samplers' arcs leave from: `sub-cells` (the paper's graph) or
    /// `exact-states` (the exact states of `states`-propagated level sets).
    #[arg(long, default_value = "sub-cells")]
    pub flow_arcs: String,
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
    #[arg(long, default_value = "neural")]
    pub bank: String,
    /// Trajectories in the bank.
    #[arg(long, default_value_t = 100_000)]
    pub bank_size: usize,
    /// Sudden-obstacle experiment: layouts per obstacle count (paper: 10).
    #[arg(long)]
    pub layouts: Option<usize>,
    /// Only these Sigma values (comma-separated), instead of the experiment's.
    #[arg(long, value_delimiter = ',')]
    pub sigmas: Option<Vec<f64>>,
    /// Only these sample counts K (comma-separated, each 2 to 4 194 304), instead of the
    /// experiment's (C2C 2500, sudden obstacles 5000 and 2500, BARN 1500). A CU method
    /// gives half of K to its C-Uniform candidates and half to MPPI.
    #[arg(long, value_delimiter = ',')]
    pub samples: Option<Vec<usize>>,
    /// Only these controllers (comma-separated).
    #[arg(long, value_delimiter = ',', value_parser = ControllerParser)]
    pub controllers: Option<Vec<ControllerKind>>,
    /// Run on this vehicle file (or built-in name) instead of the paper's car; CU banks are
    /// built for it from `--bank` (uniform, flow, or a model / bank file made for it).
    #[arg(long)]
    pub config: Option<String>,
    /// Bank ablation: also run every CU method with banks from flow C-Uniform, the balanced
    /// flow and uniform actions (`KIND+flow/...`, `+flow-balanced`, `+uniform`) and with no
    /// bank (`KIND+none/...`: MPPI or log-MPPI with all K samples); the table gains a
    /// "Bank ablation" section.
    #[arg(long)]
    pub ablation: bool,
    /// Score the goal by its route over the costmap (round the obstacles it shows) instead of
    /// the paper's straight-line distance: J split into `goal` (with `route = true`) and
    /// `obstacle` terms; method names end in `/route`.
    #[arg(long)]
    pub route: bool,
}

/// Run `cuniform experiment uniformity`.
fn uniformity(a: &UniformityArgs) -> Result<()> {
    if a.n == 0 {
        return Err(cuniform::error::Error::Input(
            "--n must be at least 1".into(),
        ));
    }
    let train = if a.train {
        Some(cuniform::neural::TrainConfig {
            epochs: a.epochs,
            ..cuniform::neural::TrainConfig::default()
        })
    } else {
        None
    };
    let o = cuniform::experiment::uniformity::UniformityOptions {
        model: a
            .model
            .clone()
            .unwrap_or_else(cuniform::sampler::shipped_model),
        train,
        system: a.config.clone(),
        horizon: a.horizon,
        n: a.n,
        seed: a.seed,
        out: a.out.clone(),
        flow_arcs: cuniform::flow::ArcSource::from_name(&a.flow_arcs)?,
        show: show_progress(),
    };
    let reports = cuniform::experiment::uniformity::experiment(&o)?;
    print!("{}", cuniform::report::uniformity_markdown(&reports));
    println!("wrote {}", a.out.display());
    Ok(())
}

/// Run an experiment subcommand.
pub fn run(c: &ExperimentCommand) -> Result<()> {
    let (name, a) = match c {
        ExperimentCommand::C2c(a) => ("c2c", a),
        ExperimentCommand::Dynamic(a) => ("dynamic", a),
        ExperimentCommand::Barn(a) => ("barn", a),
        ExperimentCommand::Uniformity(u) => return uniformity(u),
    };
    let shard = Shard::parse(&a.shard)?;
    let source = BankSource::parse(&a.bank)?;
    let size = a.bank_size;
    let system = a
        .config
        .as_deref()
        .map(cuniform::config::resolve)
        .transpose()?;
    let for_bank = system.clone();
    let bank = move |steps: usize| source.build_for(for_bank.as_ref(), size, steps, 2025);
    let out = a
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from(format!("results/{name}")));
    let o = SuiteOptions {
        quick: a.quick,
        shard,
        out: out.clone(),
        show: show_progress(),
        bank: &bank,
        trials: a.trials,
        kinds: a.controllers.clone(),
        layouts: a.layouts,
        sigmas: a.sigmas.clone(),
        samples: a.samples.clone(),
        system,
        ablation: a.ablation,
        route: a.route,
    };
    let res = match c {
        ExperimentCommand::C2c(_) => suite::c2c(&o)?,
        ExperimentCommand::Dynamic(_) => suite::dynamic(&o)?,
        ExperimentCommand::Barn(_) => suite::barn(&o)?,
        ExperimentCommand::Uniformity(_) => unreachable!("handled above"),
    };
    print!("{}", suite::table(&res));
    println!("wrote {}", out.display());
    Ok(())
}
