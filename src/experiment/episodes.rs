//! Running many closed-loop episodes: methods, seeding, sharding, parallel execution, rows.
//!
//! Every episode is seeded by (experiment, scenario, trial, method) alone, so any subset of the
//! jobs (a shard `i/n`) reproduces exactly the rows the full run would produce, and shards can
//! run on different machines and be merged afterwards (`cuniform report merge`).
//!
//! A run given a journal file ([`journal_path`]) appends each completed row to it as soon as
//! the episode ends; run again with the same arguments after a kill, it checks that the
//! journal comes from the same experiment, shard, scenarios, methods (configs and bank) and
//! jobs, keeps its rows and runs only the missing jobs. The rows come back in job order, so
//! the result equals an uninterrupted run's (the journalled rows keep their own wall-clock
//! timings).

use super::single::{scenario_cost_config, scenario_sim};
use crate::control::ControllerConfig;
use crate::cost::{CostConfig, PathCostParams};
use crate::error::{Error, Result};
use crate::experiment::single::route_goal;
use crate::fileio::fnv1a;
use crate::progress;
use crate::sampler::TrajectoryBank;
use crate::scenario::Scenario;
use crate::sim::{run_episode, Outcome};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

/// A named controller configuration taking part in an experiment.
#[derive(Debug, Clone)]
pub struct Method {
    /// Name in tables (`cu_mppi/s0.10/k2500/std`).
    pub name: String,
    /// Controller config (its seed is replaced per episode).
    pub config: ControllerConfig,
    /// The C-Uniform bank for CU variants.
    pub bank: Option<Arc<TrajectoryBank>>,
    /// Score the goal by its route over the costmap ([`route_goal`]) instead of J's straight
    /// line (the name ends in `/route`).
    pub route: bool,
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
    /// The first measured figure (time, path length, control times) that is not finite and
    /// non-negative, as a message; `None` for a valid row. Journals and `report merge` both
    /// refuse such rows.
    pub fn bad_figure(&self) -> Option<String> {
        [
            ("time", self.time),
            ("path_length", self.path_length),
            ("control_median_ms", self.control_median_ms),
            ("control_max_ms", self.control_max_ms),
        ]
        .into_iter()
        .find(|(_, v)| !(v.is_finite() && *v >= 0.0))
        .map(|(name, v)| format!("{name} {v} is not finite and >= 0"))
    }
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

/// The journal of a run's completed rows in `dir`: `rows.journal.jsonl` for a full run,
/// `rows-shard-i-of-n.journal.jsonl` for a shard (beside the `rows*.json` it becomes).
pub fn journal_path(dir: &Path, shard: Shard) -> PathBuf {
    if shard.count == 1 {
        dir.join("rows.journal.jsonl")
    } else {
        dir.join(format!(
            "rows-shard-{}-of-{}.journal.jsonl",
            shard.index, shard.count
        ))
    }
}

/// The first line of a journal: which run its rows belong to.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct JournalHeader {
    /// Always [`JOURNAL_FORMAT`].
    format: String,
    experiment: String,
    shard: String,
    /// Jobs in the full list.
    jobs: usize,
    /// Hash of the scenarios, methods (name, config, bank) and job list, hex.
    fingerprint: String,
}

/// One completed job of a journal.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct JournalLine {
    /// Index in the full job list.
    job: usize,
    row: EpisodeRow,
}

const JOURNAL_FORMAT: &str = "cuniform-rows-journal-1";

/// A hash of everything that decides a run's rows: experiment, scenarios, methods (name,
/// controller config and the bank's vehicle, time step and controls) and the job list.
fn fingerprint(experiment: &str, scenarios: &[Scenario], methods: &[Method], jobs: &[Job]) -> u64 {
    let mut bytes = experiment.as_bytes().to_vec();
    for sc in scenarios {
        bytes.extend(serde_json::to_vec(sc).expect("scenarios serialise"));
    }
    for m in methods {
        bytes.extend(m.name.as_bytes());
        bytes.extend(serde_json::to_vec(&m.config).expect("configs serialise"));
        if let Some(b) = &m.bank {
            bytes.extend(format!("{:?}|{}|{}|{}", b.vehicle(), b.dt(), b.len(), b.steps()).bytes());
            for i in 0..b.len() {
                for a in b.actions_of(i) {
                    bytes.extend(a.to_le_bytes());
                }
            }
        }
    }
    for j in jobs {
        bytes.extend(format!("{},{},{};", j.scenario, j.method, j.trial).bytes());
    }
    fnv1a(&bytes)
}

/// Read a journal's completed rows, each checked against the job it names. A last line
/// without its newline (the run was killed while writing it) is dropped; anything else that
/// does not fit this run is an error.
fn read_journal(
    path: &Path,
    header: &JournalHeader,
    experiment: &str,
    scenarios: &[Scenario],
    methods: &[Method],
    jobs: &[Job],
    shard: Shard,
) -> Result<BTreeMap<usize, EpisodeRow>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let complete = match text.rfind('\n') {
        Some(end) => &text[..=end],
        None => "",
    };
    let mut lines = complete.lines();
    let bad = |n: usize, m: String| Error::format(path, format!("line {n}: {m}"));
    let Some(first) = lines.next() else {
        return Ok(BTreeMap::new()); // killed before the header was written
    };
    let found: JournalHeader = serde_json::from_str(first)
        .map_err(|e| bad(1, format!("not a rows journal header: {e}")))?;
    if &found != header {
        return Err(Error::Input(format!(
            "{} is the journal of another run (experiment {}, shard {}, {} jobs, fingerprint \
             {}; this run: {}, {}, {}, {}): run with the same arguments to resume it, or \
             delete it to start over",
            path.display(),
            found.experiment,
            found.shard,
            found.jobs,
            found.fingerprint,
            header.experiment,
            header.shard,
            header.jobs,
            header.fingerprint
        )));
    }
    let mut done = BTreeMap::new();
    for (i, line) in lines.enumerate() {
        let n = i + 2;
        let l: JournalLine =
            serde_json::from_str(line).map_err(|e| bad(n, format!("not a journal row: {e}")))?;
        let job = jobs
            .get(l.job)
            .filter(|_| shard.owns(l.job))
            .ok_or_else(|| bad(n, format!("job {} is not one of this shard's", l.job)))?;
        let sc = &scenarios[job.scenario].name;
        let m = &methods[job.method].name;
        let r = &l.row;
        let seed = episode_seed(experiment, sc, job.trial, m);
        if r.experiment != experiment
            || &r.scenario != sc
            || &r.method != m
            || r.trial != job.trial
            || r.seed != seed
        {
            return Err(bad(
                n,
                format!(
                    "the row ({} / {} / {} / trial {} / seed {}) is not job {} ({experiment} \
                     / {sc} / {m} / trial {} / seed {seed})",
                    r.experiment, r.scenario, r.method, r.trial, r.seed, l.job, job.trial
                ),
            ));
        }
        if let Some(why) = r.bad_figure() {
            return Err(bad(n, why));
        }
        if done.insert(l.job, l.row).is_some() {
            return Err(bad(n, format!("job {} appears twice", l.job)));
        }
    }
    Ok(done)
}

/// Run this shard's jobs in parallel and return their rows in job order. Each episode runs
/// with its scenario's cost ([`scenario_cost_config`]) and simulator settings ([`scenario_sim`]).
///
/// With a `journal` file, the rows already in it (from an earlier run of the same jobs that
/// was killed) are kept and only the other jobs run; every completed row is appended to it
/// (one JSON line, written whole as soon as the episode ends). A journal of another run is
/// refused. The caller removes the journal once the rows are safely written.
pub fn run_jobs(
    experiment: &str,
    scenarios: &[Scenario],
    methods: &[Method],
    jobs: &[Job],
    shard: Shard,
    show: bool,
    journal: Option<&Path>,
) -> Result<Vec<EpisodeRow>> {
    let header = JournalHeader {
        format: JOURNAL_FORMAT.into(),
        experiment: experiment.into(),
        shard: format!("{}/{}", shard.index, shard.count),
        jobs: jobs.len(),
        fingerprint: format!("{:016x}", fingerprint(experiment, scenarios, methods, jobs)),
    };
    let mut done = BTreeMap::new();
    let mut file = None;
    if let Some(path) = journal {
        if path.exists() {
            done = read_journal(path, &header, experiment, scenarios, methods, jobs, shard)?;
            if !done.is_empty() {
                eprintln!(
                    "resuming from {}: {} of this shard's {} rows already done",
                    path.display(),
                    done.len(),
                    (0..jobs.len()).filter(|&j| shard.owns(j)).count()
                );
            }
        }
        // Rewrite it whole (dropping a torn last line), then append.
        let mut text = serde_json::to_string(&header).expect("header serialises");
        text.push('\n');
        for (&job, row) in &done {
            let line = JournalLine {
                job,
                row: row.clone(),
            };
            text.push_str(&serde_json::to_string(&line).expect("rows serialise"));
            text.push('\n');
        }
        crate::fileio::write_atomic(path, text.as_bytes())?;
        let f = std::fs::OpenOptions::new()
            .append(true)
            .open(path)
            .map_err(|e| Error::io(path, e))?;
        file = Some((path, Mutex::new(f)));
    }
    let mine: Vec<(usize, &Job)> = jobs
        .iter()
        .enumerate()
        .filter(|(j, _)| shard.owns(*j))
        .collect();
    let bar = progress::bar(mine.len() as u64, experiment, show);
    bar.inc(done.len() as u64);
    let todo: Vec<&(usize, &Job)> = mine.iter().filter(|(j, _)| !done.contains_key(j)).collect();
    let new = todo
        .par_iter()
        .map(|&&(j, job)| {
            let sc = &scenarios[job.scenario];
            let m = &methods[job.method];
            let (seed, ep) = run_one(experiment, sc, m, job.trial, false)?;
            let row = EpisodeRow {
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
            };
            if let Some((path, f)) = &file {
                let line = JournalLine {
                    job: j,
                    row: row.clone(),
                };
                let mut text = serde_json::to_string(&line).expect("rows serialise");
                text.push('\n');
                let mut f = f.lock().unwrap_or_else(|p| p.into_inner());
                f.write_all(text.as_bytes())
                    .map_err(|e| Error::io(*path, e))?;
            }
            bar.inc(1);
            Ok((j, row))
        })
        .collect::<Result<Vec<_>>>()?;
    bar.finish_and_clear();
    done.extend(new);
    Ok(done.into_values().collect())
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
    let mut cost: CostConfig = scenario_cost_config(scenario, PathCostParams::default());
    if method.route {
        cost = route_goal(&cost);
    }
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

    /// A cheap run: one short C2C task, a small MPPI, `trials` trials.
    fn small_run(trials: usize) -> (Vec<Scenario>, Vec<Method>, Vec<Job>) {
        let mut sc = crate::scenario::c2c("left_turn", [-2.0, 0.0, std::f64::consts::PI]);
        sc.time_limit = 0.6;
        let mut config = ControllerConfig::new(crate::control::ControllerKind::Mppi);
        config.mppi.samples = 16;
        config.model.steps = 4;
        let m = Method {
            name: "mppi/small".into(),
            config,
            bank: None,
            route: false,
        };
        let jobs = (0..trials)
            .map(|trial| Job {
                scenario: 0,
                method: 0,
                trial,
            })
            .collect();
        (vec![sc], vec![m], jobs)
    }

    fn untimed(rows: &[EpisodeRow]) -> Vec<EpisodeRow> {
        rows.iter()
            .cloned()
            .map(|mut r| {
                r.control_median_ms = 0.0;
                r.control_max_ms = 0.0;
                r
            })
            .collect()
    }

    #[test]
    fn a_killed_run_resumes_from_its_journal() {
        let dir = tempfile::tempdir().unwrap();
        let (sc, ms, jobs) = small_run(5);
        let shard = Shard { index: 1, count: 1 };
        let path = journal_path(dir.path(), shard);
        let full = run_jobs("c2c", &sc, &ms, &jobs, shard, false, Some(&path)).unwrap();
        assert_eq!(full.len(), 5);
        let text = std::fs::read_to_string(&path).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 6, "header and five rows");
        // Killed after two rows, in the middle of writing a third.
        let torn = format!(
            "{}\n{}\n{}\n{}",
            lines[0],
            lines[1],
            lines[2],
            &lines[3][..20]
        );
        std::fs::write(&path, &torn).unwrap();
        let kept: Vec<JournalLine> = lines[1..3]
            .iter()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        let resumed = run_jobs("c2c", &sc, &ms, &jobs, shard, false, Some(&path)).unwrap();
        assert_eq!(untimed(&resumed), untimed(&full), "same rows, in job order");
        // The journalled rows were kept, timings included, not run again.
        for k in &kept {
            assert_eq!(resumed[k.job], k.row);
        }
        assert_eq!(std::fs::read_to_string(&path).unwrap().lines().count(), 6);

        // A journal of another run (more trials) is refused, naming the file.
        let (sc2, ms2, jobs2) = small_run(6);
        let e = run_jobs("c2c", &sc2, &ms2, &jobs2, shard, false, Some(&path))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("another run") && e.contains("rows.journal.jsonl"),
            "{e}"
        );
        // So is one of another shard, and a row that is not the job it names.
        let half = Shard { index: 1, count: 2 };
        let e = run_jobs("c2c", &sc, &ms, &jobs, half, false, Some(&path))
            .unwrap_err()
            .to_string();
        assert!(e.contains("another run") && e.contains("shard 1/1"), "{e}");
        let mut bad: JournalLine = serde_json::from_str(lines[1]).unwrap();
        bad.row.seed ^= 1;
        let text = format!("{}\n{}\n", lines[0], serde_json::to_string(&bad).unwrap());
        std::fs::write(&path, text).unwrap();
        let e = run_jobs("c2c", &sc, &ms, &jobs, shard, false, Some(&path))
            .unwrap_err()
            .to_string();
        assert!(e.contains("line 2") && e.contains("is not job"), "{e}");
        std::fs::write(&path, format!("{}\nnot json\n", lines[0])).unwrap();
        let e = run_jobs("c2c", &sc, &ms, &jobs, shard, false, Some(&path))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("line 2") && e.contains("not a journal row"),
            "{e}"
        );
    }

    #[test]
    fn seeds_depend_on_identity_only() {
        let a = episode_seed("c2c", "c2c/u_turn", 3, "mppi");
        assert_eq!(a, episode_seed("c2c", "c2c/u_turn", 3, "mppi"));
        assert_ne!(a, episode_seed("c2c", "c2c/u_turn", 4, "mppi"));
        assert_ne!(a, episode_seed("c2c", "c2c/u_turn", 3, "cu_mppi"));
    }
}
