//! Running many closed-loop episodes: methods, seeding, sharding, parallel execution, rows.
//!
//! Every episode is seeded by (experiment, scenario, trial, method) alone, so any subset of the
//! jobs (a shard `i/n`) reproduces exactly the rows the full run would produce, and shards can
//! run on different machines and be merged afterwards (`cuniform report merge`).

use super::single::{scenario_cost_config, scenario_sim};
use crate::control::ControllerConfig;
use crate::cost::{CostConfig, PathCostParams};
use crate::error::{Error, Result};
use crate::fileio::fnv1a;
use crate::progress;
use crate::sampler::TrajectoryBank;
use crate::scenario::Scenario;
use crate::sim::{run_episode, Outcome};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// A named controller configuration taking part in an experiment.
#[derive(Debug, Clone)]
pub struct Method {
    /// Name in tables (`cu_mppi/s0.10/k2500/std`).
    pub name: String,
    /// Controller config (its seed is replaced per episode).
    pub config: ControllerConfig,
    /// The C-Uniform bank for CU variants.
    pub bank: Option<Arc<TrajectoryBank>>,
}

/// One episode to run.
#[derive(Debug, Clone)]
pub struct Job {
    /// Index into the scenario list.
    pub scenario: usize,
    /// Index into the method list.
    pub method: usize,
    /// Trial number.
    pub trial: usize,
}

/// The result row of one episode (what the JSON results hold).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct EpisodeRow {
    /// Experiment name.
    pub experiment: String,
    /// Scenario name.
    pub scenario: String,
    /// Method name.
    pub method: String,
    /// Trial number.
    pub trial: usize,
    /// The episode's seed.
    pub seed: u64,
    /// How it ended.
    pub outcome: Outcome,
    /// Simulated time (s).
    pub time: f64,
    /// Path length (m).
    pub path_length: f64,
    /// Median control-step time (ms).
    pub control_median_ms: f64,
    /// Largest control-step time (ms).
    pub control_max_ms: f64,
    /// Ticks where every sample collided.
    pub all_collided_ticks: usize,
}

impl EpisodeRow {
    /// Whether the episode succeeded.
    pub fn success(&self) -> bool {
        self.outcome == Outcome::Success
    }
}

/// Results of one experiment run (possibly one shard).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Results {
    /// Experiment name (`c2c`, `dynamic`, `barn`).
    pub experiment: String,
    /// Shard `i/n` these rows come from (`1/1` for a full run; `merged` after merging).
    pub shard: String,
    /// One row per episode.
    pub rows: Vec<EpisodeRow>,
}

/// A shard `index/count` of a job list (1-based index, as in `--shard 3/8`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    /// 1-based shard index.
    pub index: usize,
    /// Number of shards.
    pub count: usize,
}

impl Shard {
    /// The whole job list.
    pub const ALL: Shard = Shard { index: 1, count: 1 };

    /// Parse `i/n` with 1 <= i <= n.
    pub fn parse(s: &str) -> Result<Self> {
        let bad = || Error::Input(format!("--shard `{s}`: expected i/n with 1 <= i <= n"));
        let (i, n) = s.split_once('/').ok_or_else(bad)?;
        let index: usize = i.trim().parse().map_err(|_| bad())?;
        let count: usize = n.trim().parse().map_err(|_| bad())?;
        if index == 0 || count == 0 || index > count {
            return Err(bad());
        }
        Ok(Self { index, count })
    }

    /// Whether job number `j` (in the full list's order) belongs to this shard.
    pub fn owns(&self, j: usize) -> bool {
        j % self.count == self.index - 1
    }
}

/// The seed of an episode: a hash of its identity.
pub fn episode_seed(experiment: &str, scenario: &str, trial: usize, method: &str) -> u64 {
    fnv1a(format!("{experiment}|{scenario}|{trial}|{method}").as_bytes())
}

/// Run this shard's jobs in parallel and return their rows in job order. Each episode runs
/// with its scenario's cost ([`scenario_cost_config`]) and simulator settings ([`scenario_sim`]).
pub fn run_jobs(
    experiment: &str,
    scenarios: &[Scenario],
    methods: &[Method],
    jobs: &[Job],
    shard: Shard,
    show: bool,
) -> Result<Vec<EpisodeRow>> {
    let mine: Vec<&Job> = jobs
        .iter()
        .enumerate()
        .filter(|(j, _)| shard.owns(*j))
        .map(|(_, job)| job)
        .collect();
    let bar = progress::bar(mine.len() as u64, experiment, show);
    let rows = mine
        .par_iter()
        .map(|job| {
            let sc = &scenarios[job.scenario];
            let m = &methods[job.method];
            let (seed, ep) = run_one(experiment, sc, m, job.trial, false)?;
            bar.inc(1);
            Ok(EpisodeRow {
                experiment: experiment.to_string(),
                scenario: sc.name.clone(),
                method: m.name.clone(),
                trial: job.trial,
                seed,
                outcome: ep.outcome,
                time: ep.time,
                path_length: ep.path_length,
                control_median_ms: ep.control_median_ms,
                control_max_ms: ep.control_max_ms,
                all_collided_ticks: ep.all_collided_ticks,
            })
        })
        .collect::<Result<Vec<_>>>()?;
    bar.finish_and_clear();
    Ok(rows)
}

/// Re-run one episode with its path recorded (for figures); identical to the row's episode.
pub fn run_recorded(
    experiment: &str,
    scenario: &Scenario,
    method: &Method,
    trial: usize,
) -> Result<crate::sim::Episode> {
    run_one(experiment, scenario, method, trial, true).map(|(_, ep)| ep)
}

/// One episode of `method` on `scenario`, seeded by its identity: the seed and the episode.
fn run_one(
    experiment: &str,
    scenario: &Scenario,
    method: &Method,
    trial: usize,
    record_path: bool,
) -> Result<(u64, crate::sim::Episode)> {
    let seed = episode_seed(experiment, &scenario.name, trial, &method.name);
    let cost: CostConfig = scenario_cost_config(scenario, PathCostParams::default());
    let mut config = method.config.clone();
    config.seed = seed;
    config.cost = cost.clone();
    let mut ctrl = config.build(method.bank.clone())?;
    let sim = scenario_sim(scenario);
    let ep = run_episode(
        ctrl.as_mut(),
        scenario,
        &sim,
        &cost,
        seed,
        record_path,
        None,
    )?;
    Ok((seed, ep))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_partition_the_jobs() {
        let shards: Vec<Shard> = (1..=3)
            .map(|i| Shard::parse(&format!("{i}/3")).unwrap())
            .collect();
        for j in 0..20 {
            assert_eq!(shards.iter().filter(|s| s.owns(j)).count(), 1);
        }
        assert!(Shard::parse("0/3").is_err());
        assert!(Shard::parse("4/3").is_err());
        assert!(Shard::parse("x").is_err());
        assert!(Shard::ALL.owns(7));
    }

    #[test]
    fn seeds_depend_on_identity_only() {
        let a = episode_seed("c2c", "c2c/u_turn", 3, "mppi");
        assert_eq!(a, episode_seed("c2c", "c2c/u_turn", 3, "mppi"));
        assert_ne!(a, episode_seed("c2c", "c2c/u_turn", 4, "mppi"));
        assert_ne!(a, episode_seed("c2c", "c2c/u_turn", 3, "cu_mppi"));
    }
}
