//! The paper's closed-loop experiments: C2C (Sec. VI-C), sudden obstacles (Sec. VI-D) and BARN
//! (Sec. VI-E). Each writes `rows.json` (one row per episode), `table.md` and figures into its
//! output folder; `--quick` runs a few scenarios and trials for tests and smoke runs.
//!
//! This file holds the method grid and the runner; the markdown tables are in `suite_tables`
//! (re-exported here).

pub use super::episodes::Results;
pub use super::suite_tables::{paper_layout, table};

use super::episodes::{journal_path, run_jobs, run_recorded, EpisodeRow, Job, Method, Shard};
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
    /// Restrict the sample counts K (`None`: the experiment's, e.g. 5000 and 2500 in the
    /// sudden-obstacle experiment).
    pub samples: Option<Vec<usize>>,
    /// Run every method on this vehicle (its dynamics, action bounds and dt) instead of the
    /// paper's car; the bank builder must then build banks for it.
    pub system: Option<crate::config::System>,
    /// Bank ablation: also run every CU method with each bank of [`ABLATION_BANKS`] and with
    /// no bank at all ([`ablation_methods`]).
    pub ablation: bool,
    /// Score every method's goal along the route over the costmap
    /// ([`crate::experiment::single::route_goal`]); method names end in `/route`.
    pub route: bool,
}

/// The bank sources of the bank ablation, besides the run's own `--bank` (the shipped neural
/// model by default): flow C-Uniform, flow C-Uniform with balanced spreading, and uniformly
/// random actions (not C-Uniform). `none` (no bank: plain MPPI or log-MPPI with all K
/// samples) is added to them.
pub const ABLATION_BANKS: [&str; 3] = ["flow", "flow-balanced", "uniform"];

/// Trajectories in each ablation bank (the CLI's default `--bank-size`), drawn with the
/// CLI's bank seed.
pub const ABLATION_BANK_SIZE: usize = 100_000;

/// The ablation variants of `base`'s CU methods: for each source of [`ABLATION_BANKS`] the
/// same controller with a bank of [`ABLATION_BANK_SIZE`] trajectories from it, named
/// `KIND+SOURCE/...` (`cu_mppi+flow-balanced/s0.10/k2500/std`), and `KIND+none/...`: the
/// controller without its C-Uniform stage, i.e. MPPI (for CU-MPPI) or log-MPPI (for
/// CU-LogMPPI) with all K samples. Banks are built once per (source, horizon).
pub fn ablation_methods(
    base: &[Method],
    system: Option<&crate::config::System>,
) -> Result<Vec<Method>> {
    use crate::sampler::BankSource;
    let mut banks: BTreeMap<(&str, usize), Arc<TrajectoryBank>> = BTreeMap::new();
    let mut out = Vec::new();
    for m in base
        .iter()
        .filter(|m| registry::info(m.config.kind).needs_bank)
    {
        let (kind, rest) = m.name.split_once('/').unwrap_or((m.name.as_str(), ""));
        let steps = m.config.model.steps;
        for src in ABLATION_BANKS {
            let bank = match banks.get(&(src, steps)) {
                Some(b) => b.clone(),
                None => {
                    let b = BankSource::parse(src)?.build_for(
                        system,
                        ABLATION_BANK_SIZE,
                        steps,
                        2025,
                    )?;
                    banks.insert((src, steps), b.clone());
                    b
                }
            };
            out.push(Method {
                name: format!("{kind}+{src}/{rest}"),
                config: m.config.clone(),
                bank: Some(bank),
                route: m.route,
            });
        }
        let mut plain = m.config.clone();
        plain.kind = match m.config.kind {
            ControllerKind::CuLogMppi => ControllerKind::LogMppi,
            _ => ControllerKind::Mppi,
        };
        plain.mppi.samples = m.config.mppi.samples + m.config.cu.samples;
        out.push(Method {
            name: format!("{kind}+none/{rest}"),
            config: plain,
            bank: None,
            route: m.route,
        });
    }
    Ok(out)
}

/// `ms` followed by their ablation variants when the options ask for them, all with the
/// route goal when they ask for it.
fn with_ablation(o: &SuiteOptions<'_>, mut ms: Vec<Method>) -> Result<Vec<Method>> {
    if o.ablation {
        let extra = ablation_methods(&ms, o.system.as_ref())?;
        ms.extend(extra);
    }
    if o.route {
        for m in &mut ms {
            m.name.push_str("/route");
            m.route = true;
        }
    }
    Ok(ms)
}

impl<'a> SuiteOptions<'a> {
    /// The paper's full experiment into `out` with CU banks from `bank`: every method, Sigma,
    /// sample count and trial, one shard, no progress bars, no ablation. Change fields with
    /// struct-update syntax (`SuiteOptions { quick: true, ..SuiteOptions::new(out, &bank) }`).
    pub fn new(out: impl Into<PathBuf>, bank: &'a BankBuilder<'a>) -> Self {
        SuiteOptions {
            quick: false,
            shard: Shard::ALL,
            out: out.into(),
            show: false,
            bank,
            trials: None,
            kinds: None,
            layouts: None,
            sigmas: None,
            samples: None,
            system: None,
            ablation: false,
            route: false,
        }
    }

    fn samples<'k>(&'k self, default: &'k [usize]) -> &'k [usize] {
        self.samples.as_deref().unwrap_or(default)
    }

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
    if sigmas.is_empty() || samples.is_empty() {
        return Err(Error::Input(
            "the Sigma and sample-count lists must not be empty".into(),
        ));
    }
    if let Some(&k) = samples
        .iter()
        .find(|&&k| !(2..=crate::control::MAX_SAMPLES).contains(&k))
    {
        return Err(Error::Input(format!(
            "a sample count K must be 2 to {} (a CU method splits it in two), got {k}",
            crate::control::MAX_SAMPLES
        )));
    }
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
                    if registry::info(kind).needs_bank {
                        c.cu.samples = k / 2;
                        c.mppi.samples = k - k / 2;
                    } else if kind == ControllerKind::SvgMppi {
                        c.svg.samples = k;
                    } else {
                        c.mppi.samples = k;
                    }
                    // Every value is checked before a bank is built or an episode runs.
                    c.validate()?;
                    let b = if registry::info(kind).needs_bank {
                        // K trajectories in all: half C-Uniform candidates, half MPPI samples.
                        if shared.is_none() {
                            shared = Some(bank(steps)?);
                        }
                        shared.clone()
                    } else {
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
                        route: false,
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
        o.samples(&[2500]),
        readings,
        steps,
        o.bank,
        o.system.as_ref(),
    )?;
    let ms = with_ablation(o, ms)?;
    let trials = o.trials.unwrap_or(if o.quick { 1 } else { 10 });
    let rows = run_all(o, "c2c", &scenarios, &ms, trials)?;
    if o.shard.index == 1 {
        // Figures: trial 0 of every Sigma-as-std method, one picture per goal.
        for sc in &scenarios {
            let paths = ms
                .iter()
                .filter(|m| !m.name.ends_with("/var") && !m.name.contains('+'))
                .map(|m| {
                    let ep = run_recorded("c2c", sc, m, 0)?;
                    Ok((format!("{} ({:?})", m.name, ep.outcome), ep.path))
                })
                .collect::<Result<Vec<_>>>()?;
            let file = o.out.join(format!("{}.png", sc.name.replace('/', "_")));
            crate::plot::episode_panels(&file, &format!("{} (trial 0)", sc.name), sc, &paths)?;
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
        o.samples(samples),
        &[false],
        15,
        o.bank,
        o.system.as_ref(),
    )?;
    let ms = with_ablation(o, ms)?;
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
        o.samples(&[1500]),
        &[false],
        15,
        o.bank,
        o.system.as_ref(),
    )?;
    let ms = with_ablation(o, ms)?;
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

/// Run this shard's (scenario, method, trial) jobs, journalled in the output folder so that
/// a killed run resumes from its completed rows ([`journal_path`]; removed by [`finish`]).
fn run_all(
    o: &SuiteOptions<'_>,
    experiment: &str,
    scenarios: &[Scenario],
    ms: &[Method],
    trials: usize,
) -> Result<Vec<EpisodeRow>> {
    let jobs = jobs(scenarios.len(), ms.len(), trials);
    std::fs::create_dir_all(&o.out).map_err(|e| Error::io(&o.out, e))?;
    let journal = journal_path(&o.out, o.shard);
    run_jobs(
        experiment,
        scenarios,
        ms,
        &jobs,
        o.shard,
        o.show,
        Some(&journal),
    )
}

fn finish(o: &SuiteOptions<'_>, experiment: &str, rows: Vec<EpisodeRow>) -> Result<Results> {
    let res = Results {
        experiment: experiment.to_string(),
        shard: format!("{}/{}", o.shard.index, o.shard.count),
        rows,
    };
    write_results(&res, &o.out)?;
    // The rows are safely written: the journal of this run is no longer needed.
    let journal = journal_path(&o.out, o.shard);
    std::fs::remove_file(&journal).map_err(|e| Error::io(&journal, e))?;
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

/// Merge shard results of one experiment into the rows, in the order, of the unsharded run.
/// The set must be complete and consistent (see [`merge_checked`]).
pub fn merge(parts: &[Results]) -> Result<Results> {
    merge_checked(parts, false).map(|(r, _)| r)
}

/// Merge shard results, checking that every part is a shard `i/n` of one experiment with the
/// same `n`, that no shard appears twice and that every row is valid (its experiment, finite
/// non-negative figures) and never contradicts another row of the same (scenario, method,
/// trial). A complete set gives the unsharded run's rows in its job order (so its
/// `rows.json` differs from the unsharded one only in the wall-clock timing fields and the
/// `shard` label); a shard with the wrong number of rows for the split is refused. A set
/// missing shards is refused, or with `allow_partial` merged (rows deduplicated and sorted
/// by scenario, method and trial) with a warning (returned, one line per problem).
pub fn merge_checked(parts: &[Results], allow_partial: bool) -> Result<(Results, Vec<String>)> {
    let first = parts
        .first()
        .ok_or_else(|| Error::Input("nothing to merge".into()))?;
    if let Some(p) = parts.iter().find(|p| p.experiment != first.experiment) {
        return Err(Error::Input(format!(
            "cannot merge `{}` with `{}` results",
            first.experiment, p.experiment
        )));
    }
    let mut shards = Vec::with_capacity(parts.len());
    for p in parts {
        let s = Shard::parse(&p.shard).map_err(|_| {
            Error::Input(format!(
                "shard `{}` is not i/n with 1 <= i <= n (merged results cannot be merged again)",
                p.shard
            ))
        })?;
        shards.push(s);
    }
    let count = shards[0].count;
    if let Some(s) = shards.iter().find(|s| s.count != count) {
        return Err(Error::Input(format!(
            "mixed shard counts: {}/{} and {}/{count} come from different splits",
            s.index, s.count, shards[0].index
        )));
    }
    let mut seen = vec![false; count];
    for s in &shards {
        if std::mem::replace(&mut seen[s.index - 1], true) {
            return Err(Error::Input(format!(
                "shard {}/{count} is given twice",
                s.index
            )));
        }
    }
    let missing: Vec<String> = (1..=count)
        .filter(|&i| !seen[i - 1])
        .map(|i| format!("{i}/{count}"))
        .collect();
    let mut warnings = Vec::new();
    if !missing.is_empty() {
        let msg = format!(
            "incomplete shard set: {} of {count} shards, missing {}",
            count - missing.len(),
            missing.join(", ")
        );
        if !allow_partial {
            return Err(Error::Input(format!(
                "{msg} (pass --allow-partial to merge anyway)"
            )));
        }
        warnings.push(msg);
    }
    let mut map: BTreeMap<(String, String, usize), EpisodeRow> = BTreeMap::new();
    for p in parts {
        for r in &p.rows {
            check_row(r, &first.experiment, &p.shard)?;
            let key = (r.scenario.clone(), r.method.clone(), r.trial);
            if let Some(old) = map.get(&key) {
                if old != r {
                    return Err(Error::Input(format!(
                        "two different rows for {} / {} / trial {}",
                        r.scenario, r.method, r.trial
                    )));
                }
                if missing.is_empty() {
                    return Err(Error::Input(format!(
                        "the row {} / {} / trial {} is in two shards",
                        r.scenario, r.method, r.trial
                    )));
                }
            }
            map.insert(key, r.clone());
        }
    }
    let rows = if missing.is_empty() {
        job_order(parts, &shards)?
    } else {
        map.into_values().collect()
    };
    Ok((
        Results {
            experiment: first.experiment.clone(),
            shard: "merged".into(),
            rows,
        },
        warnings,
    ))
}

/// The rows of a complete shard set in the full run's job order. Shard `i/n` holds jobs
/// `i - 1, i - 1 + n, ...` in order ([`Shard::owns`]), so job `j` is row `j / n` of shard
/// `j % n + 1`; a shard with more or fewer rows than that split gives it is refused (a
/// truncated file, or shards of different runs).
fn job_order(parts: &[Results], shards: &[Shard]) -> Result<Vec<EpisodeRow>> {
    let count = shards[0].count;
    let mut by_index: Vec<&Results> = vec![&parts[0]; count];
    for (p, s) in parts.iter().zip(shards) {
        by_index[s.index - 1] = p;
    }
    let total: usize = parts.iter().map(|p| p.rows.len()).sum();
    for (i, p) in by_index.iter().enumerate() {
        let expected = (total + count - 1 - i) / count;
        if p.rows.len() != expected {
            return Err(Error::Input(format!(
                "shard {}/{count} has {} rows, but {total} rows split {count} ways give it \
                 {expected} (a truncated shard, or shards of different runs)",
                i + 1,
                p.rows.len()
            )));
        }
    }
    Ok((0..total)
        .map(|j| by_index[j % count].rows[j / count].clone())
        .collect())
}

/// A row belongs to `experiment` and its figures are finite and non-negative.
fn check_row(r: &EpisodeRow, experiment: &str, shard: &str) -> Result<()> {
    let what = || {
        format!(
            "shard {shard}, row {} / {} / trial {}",
            r.scenario, r.method, r.trial
        )
    };
    if r.experiment != experiment {
        return Err(Error::Input(format!(
            "{}: belongs to experiment `{}`, not `{experiment}`",
            what(),
            r.experiment
        )));
    }
    if experiment == "barn" && crate::scenario::barn::world_index(&r.scenario).is_none() {
        return Err(Error::Input(format!(
            "{}: `{}` is not a BARN world (barn/0 to barn/{})",
            what(),
            r.scenario,
            crate::scenario::barn::WORLD_COUNT - 1
        )));
    }
    if let Some(why) = r.bad_figure() {
        return Err(Error::Input(format!("{}: {why}", what())));
    }
    Ok(())
}

#[cfg(test)]
mod merge_tests {
    use super::*;
    use crate::sim::Outcome;

    fn row(scenario: &str, trial: usize) -> EpisodeRow {
        EpisodeRow {
            experiment: "barn".into(),
            scenario: scenario.into(),
            method: "mppi".into(),
            trial,
            seed: 7,
            outcome: Outcome::Success,
            // Values whose shortest decimal form needs 17 digits.
            time: 0.1 + 0.2,
            path_length: 1.0 / 3.0,
            control_median_ms: 2.0f64.sqrt(),
            control_max_ms: std::f64::consts::PI,
            all_collided_ticks: 0,
        }
    }

    fn part(shard: &str, rows: Vec<EpisodeRow>) -> Results {
        Results {
            experiment: "barn".into(),
            shard: shard.into(),
            rows,
        }
    }

    fn err(parts: &[Results]) -> String {
        merge(parts).unwrap_err().to_string()
    }

    #[test]
    fn complete_sets_merge_and_bad_sets_are_refused() {
        let a = part("1/3", vec![row("barn/000", 0)]);
        let b = part("2/3", vec![row("barn/001", 0)]);
        let c = part("3/3", vec![row("barn/002", 0)]);
        let all = merge(&[c.clone(), a.clone(), b.clone()]).unwrap();
        assert_eq!(all.rows.len(), 3);
        assert_eq!(all.shard, "merged");
        assert!(err(std::slice::from_ref(&a)).contains("missing 2/3, 3/3"));
        let (partial, warnings) = merge_checked(std::slice::from_ref(&a), true).unwrap();
        assert_eq!(partial.rows.len(), 1);
        assert!(warnings[0].contains("1 of 3 shards"), "{warnings:?}");
        assert!(err(&[a.clone(), part("2/2", vec![])]).contains("mixed shard counts"));
        assert!(err(&[part("7/3", vec![])]).contains("7/3"));
        assert!(err(std::slice::from_ref(&all)).contains("merged"));
        assert!(err(&[a.clone(), a.clone(), b.clone(), c.clone()]).contains("twice"));
        let mut neg = row("barn/001", 0);
        neg.time = -1.0;
        assert!(err(&[a.clone(), part("2/3", vec![neg]), c.clone()]).contains("time -1"));
        let mut other = row("barn/001", 0);
        other.experiment = "c2c".into();
        assert!(err(&[a.clone(), part("2/3", vec![other]), c.clone()]).contains("`c2c`"));
        for bad in ["barn/x1", "barn/300", "world-1", "barn/", "barn/-1"] {
            let e = err(&[a.clone(), part("2/3", vec![row(bad, 0)]), c.clone()]);
            assert!(e.contains("is not a BARN world"), "{bad}: {e}");
        }
        let mut clash = row("barn/000", 0);
        clash.seed = 8;
        assert!(err(&[a, part("2/3", vec![clash]), c]).contains("two different rows"));
    }

    #[test]
    fn complete_sets_merge_into_job_order() {
        // Five jobs split 2 ways: shard 1/2 ran jobs 0, 2, 4 and shard 2/2 jobs 1, 3.
        let names = ["barn/004", "barn/000", "barn/003", "barn/001", "barn/002"];
        let jobs: Vec<EpisodeRow> = names.iter().map(|n| row(n, 0)).collect();
        let a = part(
            "1/2",
            vec![jobs[0].clone(), jobs[2].clone(), jobs[4].clone()],
        );
        let b = part("2/2", vec![jobs[1].clone(), jobs[3].clone()]);
        assert_eq!(merge(&[b.clone(), a.clone()]).unwrap().rows, jobs);
        // Shard 1/2 lost its last rows: 3 rows split 2 ways give it 2, not 1.
        let e = err(&[part("1/2", vec![jobs[0].clone()]), b.clone()]);
        assert!(
            e.contains("shard 1/2 has 1 rows") && e.contains("give it 2"),
            "{e}"
        );
        let e = err(&[
            a.clone(),
            part("2/2", vec![jobs[1].clone(), jobs[0].clone()]),
        ]);
        assert!(e.contains("in two shards"), "{e}");
        // A partial merge cannot know the job order: sorted by identity.
        let (p, _) = merge_checked(&[part("1/3", jobs[..2].to_vec())], true).unwrap();
        assert_eq!(p.rows[0].scenario, "barn/000");
    }

    #[test]
    fn floats_round_trip_exactly_through_json() {
        let r = part("1/1", vec![row("barn/000", 0)]);
        let text = serde_json::to_string(&r).unwrap();
        let back: Results = serde_json::from_str(&text).unwrap();
        assert_eq!(back.rows, r.rows);
        for v in [0.1 + 0.2, 1.0 / 3.0, 2.0f64.sqrt(), 1e-310, 123456.789e-7] {
            let b: f64 = serde_json::from_str(&serde_json::to_string(&v).unwrap()).unwrap();
            assert_eq!(b.to_bits(), v.to_bits(), "{v}");
        }
    }
}
