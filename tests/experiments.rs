//! Quick end-to-end runs of the closed-loop experiments.

use cuniform::config::resolve;
use cuniform::experiment::episodes::Shard;
use cuniform::experiment::suite::{self, SuiteOptions};
use cuniform::sampler::{Sampler, TrajectoryBank, UniformSampler};
use std::sync::Arc;

fn bank(steps: usize) -> cuniform::Result<Arc<TrajectoryBank>> {
    let sys = resolve("ks-coarse")?;
    let t = UniformSampler::new(&sys).sample(5000, steps, 1)?;
    Ok(Arc::new(TrajectoryBank::new(&t, &sys)?))
}

fn opts(out: &std::path::Path) -> SuiteOptions<'static> {
    SuiteOptions {
        quick: true,
        ..SuiteOptions::new(out, &bank)
    }
}

fn uniform_bank_for(
    sys: &cuniform::config::System,
    steps: usize,
) -> cuniform::Result<Arc<TrajectoryBank>> {
    let sys = sys.with_steps(steps);
    let t = UniformSampler::new(&sys).sample(3000, steps, 1)?;
    Ok(Arc::new(TrajectoryBank::new(&t, &sys)?))
}

#[test]
fn barn_quick_runs_on_speed_controlled_vehicles() {
    use cuniform::control::ControllerKind;
    for name in ["ks-speed", "diff-drive"] {
        let sys = resolve(name).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let builder = |steps: usize| uniform_bank_for(&sys, steps);
        let o = SuiteOptions {
            quick: true,
            trials: Some(1),
            kinds: Some(vec![ControllerKind::Mppi, ControllerKind::CuMppi]),
            system: Some(sys.clone()),
            ..SuiteOptions::new(dir.path(), &builder)
        };
        let res = suite::barn(&o).unwrap();
        assert!(!res.rows.is_empty(), "{name}");
        assert!(res.rows.iter().all(|r| r.time > 0.0), "{name}");
    }
}

#[test]
fn c2c_quick() {
    let dir = tempfile::tempdir().unwrap();
    let r = suite::c2c(&opts(dir.path())).unwrap();
    assert_eq!(r.rows.len(), 2);
    assert!(dir.path().join("rows.json").exists());
    let md = std::fs::read_to_string(dir.path().join("table.md")).unwrap();
    assert!(md.contains("mppi"), "{md}");
    eprintln!("{md}");
}

#[test]
fn barn_quick_and_shards_merge() {
    let dir = tempfile::tempdir().unwrap();
    let full = suite::barn(&opts(dir.path())).unwrap();
    assert_eq!(full.rows.len(), 6);
    let mut parts = Vec::new();
    for i in 1..=2 {
        let o = SuiteOptions {
            shard: Shard { index: i, count: 2 },
            ..opts(dir.path())
        };
        parts.push(suite::barn(&o).unwrap());
    }
    assert!(dir.path().join("rows-shard-1-of-2.json").exists());
    let merged = suite::merge(&parts).unwrap();
    // Wall-clock timings differ between runs; everything else must be identical.
    let untimed = |rows: &[cuniform::experiment::episodes::EpisodeRow]| {
        let mut v: Vec<_> = rows
            .iter()
            .cloned()
            .map(|mut r| {
                r.control_median_ms = 0.0;
                r.control_max_ms = 0.0;
                r
            })
            .collect();
        v.sort_by(|x, y| (&x.scenario, &x.method).cmp(&(&y.scenario, &y.method)));
        v
    };
    assert_eq!(
        untimed(&merged.rows),
        untimed(&full.rows),
        "shards reproduce the full run"
    );
    eprintln!("{}", suite::table(&merged));
}

#[test]
fn dynamic_quick() {
    let dir = tempfile::tempdir().unwrap();
    let r = suite::dynamic(&opts(dir.path())).unwrap();
    assert_eq!(r.rows.len(), 2);
    eprintln!("{}", suite::table(&r));
}

#[test]
fn sample_and_sigma_filters_pick_the_methods_and_bad_values_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let o = SuiteOptions {
        samples: Some(vec![300, 400]),
        sigmas: Some(vec![0.2]),
        ..opts(dir.path())
    };
    let r = suite::dynamic(&o).unwrap();
    let mut names: Vec<&str> = r.rows.iter().map(|r| r.method.as_str()).collect();
    names.sort();
    assert_eq!(
        names,
        [
            "cu_mppi/s0.20/k300/std",
            "cu_mppi/s0.20/k400/std",
            "mppi/s0.20/k300/std",
            "mppi/s0.20/k400/std",
        ]
    );
    for (samples, sigmas, want) in [
        (vec![1], vec![0.1], "sample count"),
        (vec![usize::MAX], vec![0.1], "sample count"),
        (vec![], vec![0.1], "must not be empty"),
        (vec![300], vec![f64::NAN], "mppi.sigma"),
        (vec![300], vec![-1.0], "mppi.sigma"),
    ] {
        let bad = tempfile::tempdir().unwrap();
        let o = SuiteOptions {
            samples: Some(samples.clone()),
            sigmas: Some(sigmas.clone()),
            ..opts(bad.path())
        };
        let e = suite::dynamic(&o).unwrap_err().to_string();
        assert!(e.contains(want), "{samples:?} {sigmas:?}: {e}");
        // Nothing ran, so nothing was written.
        assert_eq!(std::fs::read_dir(bad.path()).unwrap().count(), 0, "{e}");
    }
}

#[test]
fn c2c_quick_with_the_bank_ablation() {
    let dir = tempfile::tempdir().unwrap();
    let o = SuiteOptions {
        ablation: true,
        ..opts(dir.path())
    };
    let r = suite::c2c(&o).unwrap();
    let mut names: Vec<&str> = r.rows.iter().map(|r| r.method.as_str()).collect();
    names.sort();
    assert_eq!(
        names,
        [
            "cu_mppi+flow-balanced/s0.10/k2500/std",
            "cu_mppi+flow/s0.10/k2500/std",
            "cu_mppi+none/s0.10/k2500/std",
            "cu_mppi+uniform/s0.10/k2500/std",
            "cu_mppi/s0.10/k2500/std",
            "mppi/s0.10/k2500/std",
        ]
    );
    let md = std::fs::read_to_string(dir.path().join("table.md")).unwrap();
    assert!(md.contains("## Bank ablation"), "{md}");
    assert!(md.contains("| cu_mppi/s0.10/k2500/std | all |"), "{md}");
    // The paired comparison: one pair per source (one goal, one trial, one CU method), its
    // discordant counts from the rows.
    let own = r
        .rows
        .iter()
        .find(|x| x.method == "cu_mppi/s0.10/k2500/std")
        .unwrap();
    for src in ["flow", "flow-balanced", "uniform", "none"] {
        let other = r
            .rows
            .iter()
            .find(|x| x.method == format!("cu_mppi+{src}/s0.10/k2500/std"))
            .unwrap();
        let (a, b) = (own.success(), other.success());
        let row = format!(
            "| {src} | 1 | {} | {} |",
            usize::from(a && !b),
            usize::from(b && !a)
        );
        assert!(md.contains(&row), "{row} in {md}");
    }
}

/// `route`: every method is named `/route` and runs; on BARN the footprint term stays.
#[test]
fn barn_quick_with_the_route_goal() {
    use cuniform::control::ControllerKind;
    let dir = tempfile::tempdir().unwrap();
    let o = SuiteOptions {
        trials: Some(1),
        kinds: Some(vec![ControllerKind::Mppi]),
        route: true,
        ..opts(dir.path())
    };
    let res = suite::barn(&o).unwrap();
    assert!(!res.rows.is_empty());
    assert!(
        res.rows.iter().all(|r| r.method.ends_with("/route")),
        "{:?}",
        res.rows[0].method
    );
    assert!(res.rows.iter().all(|r| r.time > 0.0));
}
