//! Hostile input against the binary: every case ends in exit 2 with an error that names the
//! problem, never a panic (101), an abort (134) or a hang, and leaves no partial output.

#[allow(dead_code)]
mod common;

use common::cuniform;
use std::process::Output;

const HUGE: &str = "18446744073709551615";

/// Assert `out` is a clean refusal (exit 2) whose stderr contains every one of `words`.
fn refused(out: &Output, words: &[&str]) {
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "stderr: {err}");
    assert!(!err.contains("panicked"), "{err}");
    for w in words {
        assert!(err.contains(w), "`{w}` missing from: {err}");
    }
}

#[test]
fn huge_counts_from_flags_are_refused_before_allocating() {
    refused(
        &cuniform(&["bench", "--iters", HUGE]),
        &["--iters", HUGE, "1000000"],
    );
    refused(&cuniform(&["bench", "--steps", HUGE]), &["--steps", HUGE]);
    refused(
        &cuniform(&["bench", "--cu-samples", HUGE]),
        &["--cu-samples", HUGE],
    );
    refused(&cuniform(&["bench", "--samples", HUGE]), &["samples", HUGE]);
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("s.csv");
    let csv = csv.to_str().unwrap();
    refused(
        &cuniform(&["sample", "--n", HUGE, "--out", csv]),
        &["--n", HUGE],
    );
    refused(&cuniform(&["uniformity", "--n", HUGE]), &["--n", HUGE]);
    refused(
        &cuniform(&[
            "flow",
            "--levelsets",
            "x.cunls",
            "--spread",
            "balanced",
            "--sweeps",
            "4294967295",
            "--out",
            csv,
        ]),
        &["--sweeps", "4294967295", "10000"],
    );
    assert!(!std::path::Path::new(csv).exists());
}

#[test]
fn level_set_jobs_beyond_memory_or_work_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let ks = include_str!("../configs/ks.toml");
    let cases = [
        ks.replace("cell_x = 0.03", "cell_x = 0.0001")
            .replace("cell_y = 0.03", "cell_y = 0.0001"),
        ks.replace("count = 13", "count = 1000")
            .replace("heading_bins = 60", "heading_bins = 1000"),
        ks.replace("horizon = 3.0", "horizon = 2000.0"),
    ];
    for (i, text) in cases.iter().enumerate() {
        let cfg = dir.path().join(format!("c{i}.toml"));
        std::fs::write(&cfg, text).unwrap();
        let out = dir.path().join(format!("l{i}.cunls"));
        let o = cuniform(&[
            "levelsets",
            "--config",
            cfg.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ]);
        refused(&o, &["level sets of this config"]);
        assert!(!out.exists());
    }
    // The uniform sampler's level sets at a 200 s horizon: refused, not computed.
    let csv = dir.path().join("s.csv");
    refused(
        &cuniform(&[
            "sample",
            "--horizon",
            "200",
            "--n",
            "10",
            "--out",
            csv.to_str().unwrap(),
        ]),
        &["level sets of this config"],
    );
}

#[test]
fn heading_bins_beyond_the_cell_key_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("bins.toml");
    let text = include_str!("../configs/ks-coarse.toml");
    let bins = text
        .lines()
        .find(|l| l.starts_with("heading_bins"))
        .unwrap();
    std::fs::write(&cfg, text.replacen(bins, "heading_bins = 4000000", 1)).unwrap();
    let out = dir.path().join("l.cunls");
    let o = cuniform(&[
        "levelsets",
        "--config",
        cfg.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    refused(&o, &["grid.heading_bins", "4000000"]);
}

#[test]
fn demo_checks_its_arguments_before_any_work() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("demo");
    let t = std::time::Instant::now();
    let o = cuniform(&[
        "demo",
        "--barn-world",
        "300",
        "--out",
        out.to_str().unwrap(),
    ]);
    refused(&o, &["barn/300"]);
    assert!(t.elapsed().as_secs() < 5, "took {:?}", t.elapsed());
    assert!(!out.exists(), "a partial output folder was left");
}

/// Finite values far past any physical meaning (found by `tools/fuzz-cli.py` accepted with
/// exit 0) are refused, naming the field and its bound: temperatures, periods, covariances,
/// tolerances and vehicle parameters.
#[test]
fn absurd_magnitudes_in_configs_and_flags_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let base = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/configs/controllers/cu-mppi.toml"
    ))
    .unwrap();
    let png = dir.path().join("o.png");
    let png = png.to_str().unwrap();
    // (line as in the file, its replacement, words the error must hold)
    let cases: [(&str, &str, &[&str]); 6] = [
        ("lambda = 0.5", "lambda = 1e308", &["mppi.lambda", "1e9"]),
        (
            "control_period = 0.1",
            "control_period = 1e19",
            &["model.control_period", "3600"],
        ),
        ("max_cov = 0.1", "max_cov = 1e38", &["svg.max_cov", "1e6"]),
        ("lambda = 3.0", "lambda = 1e38", &["svg.lambda"]),
        (
            "tie_tolerance = 0.0",
            "tie_tolerance = 1e38",
            &["cu.tie_tolerance"],
        ),
        (
            "wheelbase = 0.324",
            "wheelbase = 1e38",
            &["wheelbase", "1e6"],
        ),
    ];
    for (i, (old, new, words)) in cases.iter().enumerate() {
        assert!(base.contains(old), "{old}");
        let text = base.replacen(old, new, 1);
        let cfg = dir.path().join(format!("c{i}.toml"));
        std::fs::write(&cfg, text).unwrap();
        let out = cuniform(&[
            "run",
            "--goal",
            "1,0,0",
            "--time-limit",
            "1",
            "--controller-config",
            cfg.to_str().unwrap(),
            "--bank",
            "uniform",
            "--out",
            png,
        ]);
        refused(&out, words);
        assert!(!std::path::Path::new(png).exists(), "{new} wrote a picture");
    }
    let sys = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/configs/ks-coarse.toml"
    ))
    .unwrap()
    .replacen("subcell_divisor = 2.01", "subcell_divisor = 1e308", 1);
    let cfg = dir.path().join("sys.toml");
    std::fs::write(&cfg, sys).unwrap();
    let ls = dir.path().join("o.cunls");
    refused(
        &cuniform(&[
            "levelsets",
            "--config",
            cfg.to_str().unwrap(),
            "--out",
            ls.to_str().unwrap(),
        ]),
        &["subcell_divisor", "1000"],
    );
    for (flag, v) in [
        ("--heading-tolerance", "1e308"),
        ("--heading-tolerance", "99999999999"),
        ("--goal-tolerance", "18446744073709551615"),
        ("--goal-tolerance", "1e308"),
    ] {
        refused(
            &cuniform(&["run", "--goal", "1,0,0", flag, v, "--out", png]),
            &[flag],
        );
    }
}
