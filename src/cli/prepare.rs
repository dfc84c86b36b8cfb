//! `cuniform prepare`: level sets, Neural C-Uniform training (or the flow, or uniform actions)
//! and the trajectory bank for one vehicle file, into one folder.

use super::common::{print_json, show_progress};
use clap::Args;
use cuniform::config;
use cuniform::error::{Error, Result};
use cuniform::neural::TrainConfig;
use cuniform::prepare::{prepare, PrepareOptions, PrepareSampler, MAX_BANK};
use std::path::PathBuf;

/// Arguments of `cuniform prepare`.
#[derive(Args, Debug)]
pub struct PrepareArgs {
    /// Vehicle file (a system config: `[dynamics]`, `[actions]`, `[time]`, `[grid]`) or a
    /// built-in name (`ks-coarse`, `ks-speed`, `diff-drive`, ...).
    #[arg(long)]
    pub config: String,
    /// Output folder (created): levelsets.cunls, model.safetensors or flow.cunflow,
    /// bank.cuntraj, prepare.json.
    #[arg(long)]
    pub out: PathBuf,
    /// Bank source: neural (train Neural C-Uniform), flow, or uniform (no training).
    #[arg(long, default_value = "neural")]
    pub sampler: String,
    /// Trajectories in the bank.
    #[arg(long, default_value_t = 100_000)]
    pub bank_size: usize,
    /// Horizon of the bank's trajectories in seconds (default: the vehicle file's horizon).
    #[arg(long)]
    pub bank_horizon: Option<f64>,
    /// Training epochs (neural).
    #[arg(long, default_value_t = 5)]
    pub epochs: usize,
    /// Training config TOML (neural; `--epochs` still applies).
    #[arg(long)]
    pub train_config: Option<PathBuf>,
    /// Seed of training and of the bank draw.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Print the report as one JSON object.
    #[arg(long)]
    pub json: bool,
}

/// Run `cuniform prepare`.
pub fn run(a: &PrepareArgs) -> Result<()> {
    let system = config::resolve(&a.config)?;
    if a.bank_size == 0 || a.bank_size > MAX_BANK {
        return Err(Error::Input(format!(
            "--bank-size must be 1 to {MAX_BANK}, got {}",
            a.bank_size
        )));
    }
    if a.epochs == 0 || a.epochs > 1000 {
        return Err(Error::Input(format!(
            "--epochs must be 1 to 1000, got {}",
            a.epochs
        )));
    }
    let bank_steps = match a.bank_horizon {
        None => None,
        Some(h) if h.is_finite() && h > 0.0 && h <= 1000.0 * system.dt => {
            match config::steps_for(h, system.dt) {
                0 => {
                    return Err(Error::Input(format!(
                        "--bank-horizon {h} s is shorter than one step"
                    )))
                }
                s => Some(s),
            }
        }
        Some(h) => {
            return Err(Error::Input(format!(
                "--bank-horizon must be positive and at most 1000 steps, got {h}"
            )))
        }
    };
    let mut train = match &a.train_config {
        Some(p) => {
            let text = std::fs::read_to_string(p).map_err(|e| Error::io(p, e))?;
            toml::from_str::<TrainConfig>(&text).map_err(|e| Error::Parse {
                path: p.clone(),
                message: e.to_string(),
            })?
        }
        None => TrainConfig::default(),
    };
    train.epochs = a.epochs;
    train.seed = a.seed;
    let opts = PrepareOptions {
        sampler: PrepareSampler::parse(&a.sampler)?,
        bank_size: a.bank_size,
        bank_steps,
        seed: a.seed,
        train,
        show: show_progress() && !a.json,
    };
    let r = prepare(&system, &opts, &a.out)?;
    if a.json {
        print_json(&r)
    } else {
        println!("vehicle: {}", r.vehicle);
        if !r.level_set_sizes.is_empty() {
            println!(
                "level sets L_0..L_{}: {} cells in {:.1} s",
                r.steps,
                r.level_set_sizes.iter().sum::<usize>(),
                r.times.levelsets_s
            );
        }
        if r.sampler != PrepareSampler::Uniform {
            println!("{:?} sampler in {:.1} s", r.sampler, r.times.sampler_s);
        }
        println!(
            "bank: {} trajectories of {} steps in {:.1} s -> {}",
            r.bank_size,
            r.bank_steps,
            r.times.bank_s,
            r.bank.display()
        );
        println!(
            "total {:.1} s; report in {}",
            r.times.total_s,
            a.out.join("prepare.json").display()
        );
        Ok(())
    }
}
