//! The paper's closed-loop experiments: C2C (Sec. VI-C), sudden obstacles (Sec. VI-D) and BARN
//! (Sec. VI-E). Each writes `rows.json` (one row per episode), `table.md` and figures into its
//! output folder; `--quick` runs a few scenarios and trials for tests and smoke runs.
//!
//! This file holds the method grid and the runner; the markdown tables are in `suite_tables`
//! (re-exported here).

pub use super::episodes::Results;
pub use super::suite_tables::{paper_layout, table};

use super::episodes::{run_jobs, run_recorded, EpisodeRow, Job, Method, Shard};
use crate::control::{registry, ControllerConfig, ControllerKind};
use crate::error::{Error, Result};
use crate::fileio::write_atomic;
use crate::sampler::TrajectoryBank;
use crate::scenario::{self, barn, dynamic, Scenario};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Builds the C-Uniform trajectory bank for a horizon of `steps` steps (shared by every CU
/// method of a run).
pub type BankBuilder<'a> = dyn Fn(usize) -> Result<Arc<TrajectoryBank>> + Sync + 'a;

/// Options shared by every experiment.
pub struct SuiteOptions<'a> {
    /// Few scenarios and trials (smoke runs, tests).
    pub quick: bool,
    /// Which part of the job list to run.
    pub shard: Shard,
    /// Output folder.
    pub out: PathBuf,
    /// Show progress bars.
    pub show: bool,
    /// Bank source for CU methods.
    pub bank: &'a BankBuilder<'a>,
    /// Override the trial count (`None`: the paper's).
    pub trials: Option<usize>,
    /// Restrict the controller kinds (`None`: every kind the experiment runs).
    pub kinds: Option<Vec<ControllerKind>>,
    /// Sudden-obstacle experiment: layouts per obstacle count (`None`: the paper's 10).
    pub layouts: Option<usize>,
    /// Restrict the Sigma values (`None`: the experiment's).
    pub sigmas: Option<Vec<f64>>,
    /// Run every method on this vehicle (its dynamics, action bounds and dt) instead of the
    /// paper's car; the bank builder must then build banks for it.
    pub system: Option<crate::config::System>,
}

impl SuiteOptions<'_> {
    fn kinds<'k>(&'k self, default: &'k [ControllerKind]) -> &'k [ControllerKind] {
        self.kinds.as_deref().unwrap_or(default)
    }

    fn sigmas<'k>(&'k self, default: &'k [f64]) -> &'k [f64] {
        self.sigmas.as_deref().unwrap_or(default)
    }
}

/// The methods of the paper: every kind, for each Sigma and sample count given.
fn methods(
    kinds: &[ControllerKind],
    sigmas: &[f64],
    samples: &[usize],
    readings: &[bool],
    steps: usize,
    bank: &BankBuilder<'_>,
    system: Option<&crate::config::System>,
) -> Result<Vec<Method>> {
    // The experiments' horizons are given in the paper's 0.2 s steps.
    let steps = match system {
        Some(s) => crate::config::steps_for(steps as f64 * 0.2, s.dt).max(1),
        None => steps,
    };
    let mut out = Vec::new();
    let mut shared: Option<Arc<TrajectoryBank>> = None;
    for &kind in kinds {
        for &variance in readings {
            for &sigma in sigmas {
                for &k in samples {
                    let mut c = ControllerConfig::new(kind);
                    if let Some(s) = system {
                        c.use_system(s)?;
                    }
                    c.model.steps = steps;
                    c.mppi.sigma = sigma;
                    c.mppi.sigma_is_variance = variance;
                    let b = if registry::info(kind).needs_bank {
                        // K trajectories in all: half C-Uniform candidates, half MPPI samples.
                        c.cu.samples = k / 2;
                        c.mppi.samples = k - k / 2;
                        if shared.is_none() {
                            shared = Some(bank(steps)?);
                        }
                        shared.clone()
                    } else if kind == ControllerKind::SvgMppi {
                        c.svg.samples = k;
                        None
                    } else {
                        c.mppi.samples = k;
                        None
                    };
                    let reading = if variance { "var" } else { "std" };
                    let name = if kind == ControllerKind::SvgMppi {
                        format!("{}/k{k}", registry::info(kind).name)
                    } else {
                        format!("{}/s{sigma:.2}/k{k}/{reading}", registry::info(kind).name)
                    };
                    if out.iter().any(|m: &Method| m.name == name) {
                        continue; // SVG-MPPI has its own covariance: one entry per K.
                    }
                    out.push(Method {
                        name,
                        config: c,
                        bank: b,
                    });
                }
            }
        }
    }
    Ok(out)
}

fn jobs(scenarios: usize, methods: usize, trials: usize) -> Vec<Job> {
    let mut v = Vec::new();
    for s in 0..scenarios {
        for m in 0..methods {
            for trial in 0..trials {
                v.push(Job {
                    scenario: s,
                    method: m,
                    trial,
                });
            }
        }
    }
    v
}

/// The C2C experiment: 4 goals, every method, Sigma 0.05/0.1 read both as a std and as a
/// variance, 10 trials, 4.5 s horizons.
pub fn c2c(o: &SuiteOptions<'_>) -> Result<Results> {
    let goals: Vec<_> = if o.quick {
        scenario::C2C_GOALS[2..3].to_vec()
    } else {
        scenario::C2C_GOALS.to_vec()
    };
    let scenarios: Vec<Scenario> = goals.iter().map(|(n, g)| scenario::c2c(n, *g)).collect();
    let steps = crate::config::steps_for(4.5, 0.2);
    let kinds = default_kinds(o);
    let sigmas: &[f64] = if o.quick { &[0.1] } else { &[0.05, 0.1] };
    let readings: &[bool] = if o.quick { &[false] } else { &[false, true] };
    let ms = methods(
        o.kinds(&kinds),
        o.sigmas(sigmas),
        &[2500],
        readings,
        steps,
        o.bank,
        o.system.as_ref(),
    )?;
    let trials = o.trials.unwrap_or(if o.quick { 1 } else { 10 });
    let rows = run_all(o, "c2c", &scenarios, &ms, trials)?;
    if o.shard.index == 1 {
        // Figures: trial 0 of every Sigma-as-std method, one picture per goal.
        for sc in &scenarios {
            let paths = ms
                .iter()
                .filter(|m| !m.name.ends_with("/var"))
                .map(|m| {
                    let ep = run_recorded("c2c", sc, m, 0)?;
                    Ok((format!("{} ({:?})", m.name, ep.outcome), ep.path))
                })
                .collect::<Result<Vec<_>>>()?;
            let file = o.out.join(format!("{}.png", sc.name.replace('/', "_")));
            crate::plot::episodes(&file, &format!("{} (trial 0)", sc.name), sc, &paths, &[])?;
        }
    }
    finish(o, "c2c", rows)
}

/// The sudden-obstacle experiment: 50 environments x 4 reveal thresholds, every method with
/// Sigma 0.05/0.1 and 5000/2500 trajectories, small localisation noise.
pub fn dynamic(o: &SuiteOptions<'_>) -> Result<Results> {
    let scenarios: Vec<Scenario> = if o.quick {
        vec![dynamic::environment(10, 0, 1.0)]
    } else {
        dynamic::with_layouts(o.layouts.unwrap_or(dynamic::LAYOUTS))
    };
    let kinds = default_kinds(o);
    let sigmas: &[f64] = if o.quick { &[0.1] } else { &[0.05, 0.1] };
    let samples: &[usize] = if o.quick { &[1000] } else { &[5000, 2500] };
    let ms = methods(
        o.kinds(&kinds),
        o.sigmas(sigmas),
        samples,
        &[false],
        15,
        o.bank,
        o.system.as_ref(),
    )?;
    let trials = o.trials.unwrap_or(1);
    let rows = run_all(o, "dynamic", &scenarios, &ms, trials)?;
    finish(o, "dynamic", rows)
}

/// The BARN experiment: the 300 worlds, every method with 1500 trajectories, Sigma 0.05 and 0.1
/// (the paper's Table II).
pub fn barn(o: &SuiteOptions<'_>) -> Result<Results> {
    let data = barn::Barn::shipped()?;
    let worlds: Vec<usize> = if o.quick {
        vec![0, 150, 299]
    } else {
        (0..data.worlds.len()).collect()
    };
    let scenarios: Vec<Scenario> = worlds.iter().map(|&w| data.worlds[w].scenario()).collect();
    let kinds = default_kinds(o);
    let sigmas: &[f64] = if o.quick { &[0.1] } else { &[0.05, 0.1] };
    let ms = methods(
        o.kinds(&kinds),
        o.sigmas(sigmas),
        &[1500],
        &[false],
        15,
        o.bank,
        o.system.as_ref(),
    )?;
    let trials = o.trials.unwrap_or(1);
    let rows = run_all(o, "barn", &scenarios, &ms, trials)?;
    finish(o, "barn", rows)
}

/// The controllers an experiment runs unless `--controllers` says otherwise: every registered
/// one ([`registry::CONTROLLERS`]), or MPPI and CU-MPPI in a `--quick` run.
fn default_kinds(o: &SuiteOptions<'_>) -> Vec<ControllerKind> {
    if o.quick {
        vec![ControllerKind::Mppi, ControllerKind::CuMppi]
    } else {
        registry::kinds().collect()
    }
}

/// Run this shard's (scenario, method, trial) jobs.
fn run_all(
    o: &SuiteOptions<'_>,
    experiment: &str,
    scenarios: &[Scenario],
    ms: &[Method],
    trials: usize,
) -> Result<Vec<EpisodeRow>> {
    let jobs = jobs(scenarios.len(), ms.len(), trials);
    run_jobs(experiment, scenarios, ms, &jobs, o.shard, o.show)
}

fn finish(o: &SuiteOptions<'_>, experiment: &str, rows: Vec<EpisodeRow>) -> Result<Results> {
    let res = Results {
        experiment: experiment.to_string(),
        shard: format!("{}/{}", o.shard.index, o.shard.count),
        rows,
    };
    write_results(&res, &o.out)?;
    Ok(res)
}

/// Write `rows.json` (or `rows-shard-i-of-n.json` for a shard) and `table.md` into `dir`.
pub fn write_results(res: &Results, dir: &Path) -> Result<()> {
    let json = serde_json::to_string_pretty(res).expect("results serialise");
    let name = match res.shard.split_once('/') {
        Some((i, n)) if n != "1" => format!("rows-shard-{i}-of-{n}.json"),
        _ => "rows.json".to_string(),
    };
    write_atomic(&dir.join(name), json.as_bytes())?;
    write_atomic(&dir.join("table.md"), table(res).as_bytes())
}

/// Merge shard results of one experiment (rows deduplicated by identity, sorted).
pub fn merge(parts: &[Results]) -> Result<Results> {
    let first = parts
        .first()
        .ok_or_else(|| Error::Input("nothing to merge".into()))?;
    if let Some(p) = parts.iter().find(|p| p.experiment != first.experiment) {
        return Err(Error::Input(format!(
            "cannot merge `{}` with `{}` results",
            first.experiment, p.experiment
        )));
    }
    let mut map = BTreeMap::new();
    for p in parts {
        for r in &p.rows {
            map.insert((r.scenario.clone(), r.method.clone(), r.trial), r.clone());
        }
    }
    Ok(Results {
        experiment: first.experiment.clone(),
        shard: "merged".into(),
        rows: map.into_values().collect(),
    })
}
