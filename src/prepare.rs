//! Everything a CU controller needs for a new vehicle, from one vehicle file: level sets, then
//! Neural C-Uniform training (or the flow network, or uniform actions), then the trajectory
//! bank file, with a `prepare.json` of sizes and times. `cuniform prepare` calls [`prepare`].
//!
//! Every file records the vehicle and time step (the embedded system config), so the bank
//! cannot later be used with another vehicle's controller.

use crate::config::System;
use crate::error::{Error, Result};
use crate::flow::{write_flow, FlowNetwork, FlowOptions, FlowSampler, SpreadMode};
use crate::levelset::{write_levelsets, LevelSets};
use crate::neural::{self, NeuralSampler, TrainConfig};
use crate::sampler::{
    reroll, write_trajectories, Sampler, Trajectories, TrajectoryFile, UniformSampler,
};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Largest bank `prepare` builds (about 0.5 GB of f64 states at 15 steps).
pub const MAX_BANK: usize = 2_000_000;

/// Where the bank's trajectories come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum PrepareSampler {
    /// Neural C-Uniform: train a policy on the level sets, sample the bank from it.
    Neural,
    /// Flow-network C-Uniform on the level sets; its action sequences are re-rolled through
    /// the continuous dynamics.
    Flow,
    /// Uniformly random actions (no level sets, no training): a baseline, and the only bank
    /// for vehicles with speed as a control for now.
    Uniform,
}

impl PrepareSampler {
    /// Parse `neural`, `flow` or `uniform`.
    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "neural" => Ok(Self::Neural),
            "flow" => Ok(Self::Flow),
            "uniform" => Ok(Self::Uniform),
            other => Err(Error::Input(format!(
                "sampler `{other}`: expected neural, flow or uniform"
            ))),
        }
    }

    /// The name recorded in the bank file.
    pub fn name(&self) -> &'static str {
        match self {
            Self::Neural => "neural",
            Self::Flow => "flow",
            Self::Uniform => "uniform",
        }
    }
}

/// Options of [`prepare`].
#[derive(Debug, Clone)]
pub struct PrepareOptions {
    /// Bank source.
    pub sampler: PrepareSampler,
    /// Trajectories in the bank.
    pub bank_size: usize,
    /// Steps of the bank's trajectories (default: the vehicle file's horizon). Neural banks
    /// extrapolate beyond the trained horizon; flow banks are built for this horizon.
    pub bank_steps: Option<usize>,
    /// Seed of the bank draw (training has its own seed in `train`).
    pub seed: u64,
    /// Neural C-Uniform training configuration.
    pub train: TrainConfig,
    /// Show progress bars.
    pub show: bool,
}

impl Default for PrepareOptions {
    /// Neural C-Uniform, 100 000 trajectories, 5 training epochs (the shipped models' count).
    fn default() -> Self {
        Self {
            sampler: PrepareSampler::Neural,
            bank_size: 100_000,
            bank_steps: None,
            seed: 2025,
            train: TrainConfig {
                epochs: 5,
                ..TrainConfig::default()
            },
            show: false,
        }
    }
}

/// Wall-clock seconds of each stage.
#[derive(Debug, Clone, Default, Serialize)]
pub struct PrepareTimes {
    /// Level sets.
    pub levelsets_s: f64,
    /// Training (neural) or the flow network (flow).
    pub sampler_s: f64,
    /// Sampling and writing the bank.
    pub bank_s: f64,
    /// Everything.
    pub total_s: f64,
}

/// What [`prepare`] made (written as `prepare.json`).
#[derive(Debug, Clone, Serialize)]
pub struct PrepareReport {
    /// The vehicle, in words.
    pub vehicle: String,
    /// Time step (s).
    pub dt: f64,
    /// Level sets L_0..L_T of the vehicle file's horizon.
    pub steps: usize,
    /// Bank source.
    pub sampler: PrepareSampler,
    /// Cells per level set (empty for a uniform bank).
    pub level_set_sizes: Vec<usize>,
    /// Trajectories in the bank.
    pub bank_size: usize,
    /// Steps of the bank's trajectories.
    pub bank_steps: usize,
    /// Training epochs run (neural).
    pub epochs: Option<usize>,
    /// Stage times.
    pub times: PrepareTimes,
    /// The level-set file (neural, flow).
    pub levelsets: Option<PathBuf>,
    /// The model (neural) or flow (flow) file.
    pub sampler_file: Option<PathBuf>,
    /// The bank file, for `cuniform run --bank`.
    pub bank: PathBuf,
}

/// Build the level sets, the sampler and the bank of `system` into `dir` (created if needed).
/// Files: `levelsets.cunls`, `model.safetensors` or `flow.cunflow`, `bank.cuntraj` and
/// `prepare.json`; each is written atomically, so a failure never leaves a half-written file.
pub fn prepare(system: &System, opts: &PrepareOptions, dir: &Path) -> Result<PrepareReport> {
    let vehicle = system.require_vehicle()?;
    if opts.bank_size == 0 || opts.bank_size > MAX_BANK {
        return Err(Error::config(
            "bank_size",
            format!("must be 1 to {MAX_BANK}, got {}", opts.bank_size),
        ));
    }
    let bank_steps = opts.bank_steps.unwrap_or(system.steps);
    if bank_steps == 0 || bank_steps > 1000 {
        return Err(Error::config(
            "bank_steps",
            format!("must be 1 to 1000, got {bank_steps}"),
        ));
    }
    if opts.sampler == PrepareSampler::Neural {
        opts.train.validate()?;
    }
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let start = Instant::now();
    let mut times = PrepareTimes::default();
    let mut report = PrepareReport {
        vehicle: vehicle.describe(),
        dt: system.dt,
        steps: system.steps,
        sampler: opts.sampler,
        level_set_sizes: Vec::new(),
        bank_size: opts.bank_size,
        bank_steps,
        epochs: None,
        times: PrepareTimes::default(),
        levelsets: None,
        sampler_file: None,
        bank: dir.join("bank.cuntraj"),
    };
    let bank_system = system.with_steps(bank_steps);
    let trajectories: Trajectories = match opts.sampler {
        PrepareSampler::Uniform => {
            let t0 = Instant::now();
            let t =
                UniformSampler::new(&bank_system).sample(opts.bank_size, bank_steps, opts.seed)?;
            times.bank_s = t0.elapsed().as_secs_f64();
            t
        }
        PrepareSampler::Neural | PrepareSampler::Flow => {
            let t0 = Instant::now();
            let ls = LevelSets::compute(system, opts.show)?;
            let path = dir.join("levelsets.cunls");
            write_levelsets(&ls, &path)?;
            report.level_set_sizes = ls.sizes();
            report.levelsets = Some(path);
            times.levelsets_s = t0.elapsed().as_secs_f64();
            let t1 = Instant::now();
            if opts.sampler == PrepareSampler::Neural {
                let (model, _) = neural::train(&opts.train, &ls, opts.show)?;
                let path = dir.join("model.safetensors");
                model.save(&path)?;
                report.sampler_file = Some(path);
                report.epochs = Some(opts.train.epochs);
                times.sampler_s = t1.elapsed().as_secs_f64();
                let t2 = Instant::now();
                let t = NeuralSampler::new(model)?.sample(opts.bank_size, bank_steps, opts.seed)?;
                times.bank_s = t2.elapsed().as_secs_f64();
                t
            } else {
                let ls = if bank_steps == system.steps {
                    ls
                } else {
                    LevelSets::compute(&bank_system, opts.show)?
                };
                let net = FlowNetwork::build(
                    &ls,
                    &FlowOptions {
                        spread: SpreadMode::None,
                        ..Default::default()
                    },
                    opts.show,
                )?;
                let path = dir.join("flow.cunflow");
                write_flow(&net, &path)?;
                report.sampler_file = Some(path);
                times.sampler_s = t1.elapsed().as_secs_f64();
                let t2 = Instant::now();
                let mut t = FlowSampler::new(&net).sample(opts.bank_size, bank_steps, opts.seed)?;
                reroll(&bank_system, &mut t);
                times.bank_s = t2.elapsed().as_secs_f64();
                t
            }
        }
    };
    let t3 = Instant::now();
    write_trajectories(
        &TrajectoryFile {
            config: bank_system.config.clone(),
            sampler: opts.sampler.name().to_string(),
            seed: opts.seed,
            trajectories,
        },
        &report.bank,
    )?;
    times.bank_s += t3.elapsed().as_secs_f64();
    times.total_s = start.elapsed().as_secs_f64();
    report.times = times;
    let json = serde_json::to_string_pretty(&report)
        .map_err(|e| Error::Input(format!("cannot serialise the report: {e}")))?;
    let path = dir.join("prepare.json");
    crate::fileio::write_atomic(&path, json.as_bytes())?;
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::resolve;
    use crate::sampler::TrajectoryBank;

    #[test]
    fn flow_prepare_writes_level_sets_flow_and_a_rerolled_bank() {
        let sys = System::from_toml(
            "[dynamics]\nmodel = \"bicycle\"\nspeed = 2.0\nwheelbase = 0.5\n\
             [actions]\nmin = -25.0\nmax = 25.0\ncount = 5\n\
             [time]\ndt = 0.2\nhorizon = 1.0\n\
             [grid]\ncell_x = 0.2\ncell_y = 0.2\nheading_bins = 20\n",
        )
        .unwrap();
        let dir = tempfile::tempdir().unwrap();
        let opts = PrepareOptions {
            sampler: PrepareSampler::Flow,
            bank_size: 400,
            ..PrepareOptions::default()
        };
        let r = prepare(&sys, &opts, dir.path()).unwrap();
        assert_eq!(r.level_set_sizes.len(), 6);
        assert!(r.sampler_file.as_ref().unwrap().exists());
        let bank = TrajectoryBank::load(&r.bank).unwrap();
        assert_eq!((bank.len(), bank.steps()), (400, 5));
        // The bank's trajectories are the vehicle's true rollouts of their actions.
        let v = sys.vehicle.unwrap();
        let f = crate::sampler::read_trajectories(&r.bank).unwrap();
        let t = &f.trajectories;
        for i in [0, 399] {
            let st = t.states_of(i);
            for (k, &u) in t.actions_of(i).iter().enumerate() {
                let e = v.step(&st[k], &[u], sys.dt);
                for d in 0..3 {
                    assert!((e[d] - st[k + 1][d]).abs() < 1e-12);
                }
            }
        }
    }

    #[test]
    fn uniform_prepare_writes_a_bank_for_the_vehicle() {
        let sys = resolve("ks-speed").unwrap();
        let dir = tempfile::tempdir().unwrap();
        let opts = PrepareOptions {
            sampler: PrepareSampler::Uniform,
            bank_size: 500,
            ..PrepareOptions::default()
        };
        let r = prepare(&sys, &opts, dir.path()).unwrap();
        let bank = TrajectoryBank::load(&r.bank).unwrap();
        assert_eq!((bank.len(), bank.steps(), bank.dims()), (500, 15, 2));
        assert!(bank.vehicle().same_as(&sys.vehicle.unwrap()));
        assert!(dir.path().join("prepare.json").exists());
        // A flow bank for the same vehicle: level sets over the product of steering angles
        // and speeds, and control vectors rolled through the vehicle.
        let short = sys.with_steps(4);
        let flow = tempfile::tempdir().unwrap();
        let r = prepare(
            &short,
            &PrepareOptions {
                sampler: PrepareSampler::Flow,
                bank_size: 300,
                ..PrepareOptions::default()
            },
            flow.path(),
        )
        .unwrap();
        assert_eq!(r.level_set_sizes.len(), 5);
        let f = crate::sampler::read_trajectories(&r.bank).unwrap();
        let t = &f.trajectories;
        assert_eq!((t.n, t.steps, t.dims), (300, 4, 2));
        let v = sys.vehicle.unwrap();
        for i in [0, 150, 299] {
            let st = t.states_of(i);
            for (k, u) in t.actions_of(i).chunks(2).enumerate() {
                assert_eq!(v.step(&st[k], u, sys.dt), st[k + 1]);
            }
        }
        assert!(prepare(
            &sys,
            &PrepareOptions {
                bank_size: 0,
                ..opts
            },
            dir.path()
        )
        .is_err());
    }
}
