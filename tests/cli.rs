//! End-to-end tests of the `cuniform` binary: JSON outputs, files, and bad-input handling.

use std::path::Path;
use std::process::Output;

mod common;

use common::{cuniform, json};

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[test]
fn levelsets_json_and_file() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("rw.bin");
    let o = cuniform(&[
        "levelsets",
        "--config",
        "random-walk",
        "--out",
        out.to_str().unwrap(),
        "--json",
    ]);
    let v = json(&o);
    let sizes: Vec<u64> = serde_json::from_value(v["sizes"].clone()).unwrap();
    assert_eq!(sizes, (0..=10).map(|t| 100 * t + 1).collect::<Vec<_>>());
    assert!(v["seconds"].as_f64().unwrap() >= 0.0);
    assert!(out.exists());

    // The saved file feeds the uniformity command.
    let o = cuniform(&[
        "uniformity",
        "--levelsets",
        out.to_str().unwrap(),
        "--n",
        "2000",
        "--json",
    ]);
    let v = json(&o);
    for key in [
        "one_step",
        "trajectory",
        "mean_one_step",
        "mean_trajectory",
        "coverage",
        "in_set",
    ] {
        assert!(!v[key].is_null(), "missing {key}");
    }
    assert_eq!(v["one_step"].as_array().unwrap().len(), 10);
}

#[test]
fn bad_config_names_the_field_and_keeps_existing_output() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("bad.toml");
    let text = include_str!("../configs/ks-coarse.toml").replace("dt = 0.2", "dt = -0.2");
    std::fs::write(&cfg, text).unwrap();
    let out = dir.path().join("ls.bin");
    std::fs::write(&out, b"previous result").unwrap();
    let o = cuniform(&[
        "levelsets",
        "--config",
        cfg.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("time.dt"), "{}", stderr(&o));
    assert_eq!(std::fs::read(&out).unwrap(), b"previous result");
    // No temporary files are left behind.
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 2);
}

#[test]
fn bad_inputs_exit_with_code_2() {
    let dir = tempfile::tempdir().unwrap();
    let p = |name: &str| dir.path().join(name);
    let write = |name: &str, body: &str| {
        std::fs::write(p(name), body).unwrap();
        p(name).to_str().unwrap().to_string()
    };
    let base = include_str!("../configs/ks-coarse.toml");
    let cases: Vec<(String, &str)> = vec![
        (
            write(
                "zero.toml",
                &base.replace(
                    "heading_bins = 40\n\n[levelset]",
                    "heading_bins = 0\n\n[levelset]",
                ),
            ),
            "grid.heading_bins",
        ),
        (
            write("nan.toml", &base.replace("speed = 1.0", "speed = nan")),
            "dynamics.speed",
        ),
        (
            write("steer.toml", &base.replace("max = 30.0", "max = 95.0")),
            "actions.max",
        ),
        (write("cfg.json", "{}"), ".toml"),
        (
            write("garbage.toml", "this is = = not toml"),
            "cannot parse",
        ),
        ("no-such-config.toml".to_string(), "no-such-config"),
    ];
    for (cfg, needle) in cases {
        let out = p("out.bin");
        let o = cuniform(&[
            "levelsets",
            "--config",
            &cfg,
            "--out",
            out.to_str().unwrap(),
        ]);
        assert_eq!(o.status.code(), Some(2), "{cfg}");
        assert!(stderr(&o).contains(needle), "{cfg}: {}", stderr(&o));
        assert!(!out.exists(), "{cfg} left an output file");
    }

    // A file that is not a level-set file.
    let fake = write("fake.bin", "definitely not level sets");
    let o = cuniform(&["uniformity", "--levelsets", &fake, "--n", "10"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("not a cuniform level-set file"),
        "{}",
        stderr(&o)
    );

    // Impossible parameters.
    let o = cuniform(&["uniformity", "--config", "dubins", "--n", "0"]);
    assert_eq!(o.status.code(), Some(2));
    let o = cuniform(&["uniformity", "--config", "dubins", "--horizon", "-1"]);
    assert_eq!(o.status.code(), Some(2));
    let o = cuniform(&[
        "plot",
        "samples",
        "--config",
        "dubins",
        "--out",
        p("x.jpg").to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
}

#[test]
fn sample_and_plot_write_files() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("s.csv");
    let o = cuniform(&[
        "sample",
        "--config",
        "dubins",
        "--n",
        "50",
        "--out",
        csv.to_str().unwrap(),
        "--json",
    ]);
    let v = json(&o);
    assert_eq!(v["n"], 50);
    let text = std::fs::read_to_string(&csv).unwrap();
    assert_eq!(text.lines().count(), 1 + 50 * 11);
    assert!(text.starts_with("trajectory,step,x,y,heading,action"));

    let png = dir.path().join("fig.png");
    let o = cuniform(&[
        "plot",
        "samples",
        "--config",
        "dubins",
        "--n",
        "200",
        "--out",
        png.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(std::fs::read(&png).unwrap().starts_with(b"\x89PNG"));

    // The neural sampler (shipped model) extrapolates past its 3 s training horizon...
    let o = cuniform(&[
        "sample",
        "--sampler",
        "neural",
        "--horizon",
        "4",
        "--n",
        "20",
        "--out",
        csv.to_str().unwrap(),
        "--json",
    ]);
    assert_eq!(json(&o)["n"], 20);
    let text = std::fs::read_to_string(&csv).unwrap();
    assert_eq!(text.lines().count(), 1 + 20 * 21);
    // ...and refuses a system it was not trained for, keeping the earlier output.
    let o = cuniform(&[
        "sample",
        "--sampler",
        "neural",
        "--config",
        "dubins",
        "--out",
        csv.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("model trained for dynamics"));
    assert_eq!(std::fs::read_to_string(&csv).unwrap(), text);
}

#[test]
fn run_writes_an_animated_gif() {
    let dir = tempfile::tempdir().unwrap();
    let png = dir.path().join("run.png");
    let gif = dir.path().join("run.gif");
    let o = cuniform(&[
        "run",
        "--scenario",
        "c2c/left_turn",
        "--controller",
        "mppi",
        "--out",
        png.to_str().unwrap(),
        "--gif",
        gif.to_str().unwrap(),
        "--gif-every",
        "10",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let bytes = std::fs::read(&gif).unwrap();
    assert!(bytes.starts_with(b"GIF89a"));
    // One graphic-control extension per frame: several frames, not a still.
    let frames = bytes.windows(2).filter(|w| w == b"\x21\xf9").count();
    assert!(frames >= 3, "{frames} frames");
}

#[test]
fn demo_writes_report_and_figures() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("demo");
    let o = cuniform(&[
        "demo",
        "--config",
        "dubins-disjoint",
        "--n",
        "5000",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    for f in ["report.json", "report.md", "uniformity.png"] {
        assert!(Path::new(&out.join(f)).exists(), "{f}");
    }
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(md.contains("| 10 |"));
    // The shipped model is for the bicycle: on Dubins the demo says it skips it.
    assert!(stderr(&o).contains("skipping the neural sampler"));
    assert!(!out.join("samples_neural.png").exists());
}

#[test]
fn every_subcommand_has_help() {
    for sub in [
        vec!["--help"],
        vec!["demo", "--help"],
        vec!["levelsets", "--help"],
        vec!["flow", "--help"],
        vec!["sample", "--help"],
        vec!["uniformity", "--help"],
        vec!["plot", "samples", "--help"],
    ] {
        let o = cuniform(&sub);
        assert!(o.status.success(), "{sub:?}");
        assert!(String::from_utf8_lossy(&o.stdout).contains("Usage"));
    }
}

#[test]
fn run_and_report_merge() {
    let dir = tempfile::tempdir().unwrap();
    let png = dir.path().join("run.png");
    let o = cuniform(&[
        "run",
        "--scenario",
        "barn/3",
        "--controller",
        "mppi",
        "--out",
        png.to_str().unwrap(),
        "--json",
    ]);
    let v = json(&o);
    assert!(v["outcome"].is_string());
    assert!(std::fs::read(&png).unwrap().starts_with(b"\x89PNG"));

    // Two shards of the quick BARN run, merged.
    let out = dir.path().join("barn");
    for s in ["1/2", "2/2"] {
        let o = cuniform(&[
            "experiment",
            "barn",
            "--quick",
            "--controllers",
            "mppi",
            "--shard",
            s,
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
    }
    let merged = dir.path().join("merged");
    let o = cuniform(&[
        "report",
        "merge",
        out.to_str().unwrap(),
        "--out",
        merged.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let rows: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(merged.join("rows.json")).unwrap()).unwrap();
    assert_eq!(rows["rows"].as_array().unwrap().len(), 3);
    assert_eq!(rows["shard"], "merged");
}

#[test]
fn closed_loop_bad_inputs() {
    let dir = tempfile::tempdir().unwrap();
    let png = dir.path().join("x.png");
    let p = png.to_str().unwrap();
    for args in [
        vec!["run", "--scenario", "barn/999", "--out", p],
        vec!["run", "--scenario", "moon/1", "--out", p],
        vec!["run", "--controller", "pid", "--out", p],
        vec!["run", "--gif", "x.png", "--out", p],
        vec!["run", "--gif", "x.gif", "--gif-every", "0", "--out", p],
        vec![
            "experiment",
            "barn",
            "--quick",
            "--shard",
            "0/2",
            "--out",
            p,
        ],
        vec![
            "experiment",
            "barn",
            "--quick",
            "--bank",
            "magic",
            "--out",
            p,
        ],
    ] {
        let o = cuniform(&args);
        assert_eq!(o.status.code(), Some(2), "{args:?}");
        assert!(stderr(&o).starts_with("error:"), "{args:?}: {}", stderr(&o));
    }
    assert!(!png.exists());
    let bad = dir.path().join("bad.json");
    std::fs::write(&bad, "{\"not\": \"results\"}").unwrap();
    let o = cuniform(&["report", "merge", bad.to_str().unwrap(), "--out", p]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("not an experiment results file"));
}

#[test]
fn flow_pipeline_beats_uniform_on_the_trajectory_metric() {
    let dir = tempfile::tempdir().unwrap();
    let ls = dir.path().join("d.ls");
    let flow = dir.path().join("d.flow");
    json(&cuniform(&[
        "levelsets",
        "--config",
        "dubins-disjoint",
        "--out",
        ls.to_str().unwrap(),
        "--json",
    ]));
    let v = json(&cuniform(&[
        "flow",
        "--levelsets",
        ls.to_str().unwrap(),
        "--out",
        flow.to_str().unwrap(),
        "--json",
    ]));
    let ratios: Vec<f64> = serde_json::from_value(v["flow_ratio"].clone()).unwrap();
    assert_eq!(ratios.len(), 10);
    assert!(ratios.iter().all(|&r| r >= 0.94), "{ratios:?}");
    assert!(v["seconds"].as_f64().is_some());

    let flow_u = json(&cuniform(&[
        "uniformity",
        "--sampler",
        "flow",
        "--flow",
        flow.to_str().unwrap(),
        "--n",
        "20000",
        "--json",
    ]));
    let unif = json(&cuniform(&[
        "uniformity",
        "--sampler",
        "uniform",
        "--levelsets",
        ls.to_str().unwrap(),
        "--n",
        "20000",
        "--json",
    ]));
    let f: Vec<f64> = serde_json::from_value(flow_u["trajectory"].clone()).unwrap();
    let u: Vec<f64> = serde_json::from_value(unif["trajectory"].clone()).unwrap();
    for t in 1..f.len() {
        assert!(
            f[t] > u[t] + 0.05,
            "level {}: flow {} vs uniform {}",
            t + 1,
            f[t],
            u[t]
        );
    }

    // Exact-state arcs need `states` level sets, and the source must be known; the flow
    // file already written is kept.
    let before = std::fs::read(&flow).unwrap();
    for (arcs, msg) in [
        ("exact-states", "propagation = \"states\""),
        ("centres", "unknown arc source"),
    ] {
        let o = cuniform(&[
            "flow",
            "--levelsets",
            ls.to_str().unwrap(),
            "--out",
            flow.to_str().unwrap(),
            "--arcs",
            arcs,
        ]);
        assert_eq!(o.status.code(), Some(2), "{arcs}");
        assert!(stderr(&o).contains(msg), "{}", stderr(&o));
    }
    assert_eq!(std::fs::read(&flow).unwrap(), before);

    // The flow cannot extrapolate beyond its level sets.
    let o = cuniform(&[
        "uniformity",
        "--sampler",
        "flow",
        "--flow",
        flow.to_str().unwrap(),
        "--horizon",
        "4",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("cannot extrapolate"), "{}", stderr(&o));
    // A level-set file is not a flow file.
    let o = cuniform(&[
        "uniformity",
        "--sampler",
        "flow",
        "--flow",
        ls.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
}

#[test]
fn neural_graph_sampler_walks_inside_the_level_sets() {
    // ks-coarse at 1 s with the shipped model: cell-to-cell walks never leave L_t.
    let o = cuniform(&[
        "uniformity",
        "--sampler",
        "neural-graph",
        "--config",
        "ks-coarse",
        "--horizon",
        "1",
        "--n",
        "5000",
        "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["sampler"], "neural-graph");
    let in_set: Vec<f64> = serde_json::from_value(v["in_set"].clone()).unwrap();
    assert_eq!(in_set, vec![1.0; 5]);
    let one: Vec<f64> = serde_json::from_value(v["one_step"].clone()).unwrap();
    assert!(one.iter().all(|&x| x > 0.5 && x <= 1.0 + 1e-12), "{one:?}");
    // --model belongs to the neural samplers only.
    let o = cuniform(&[
        "uniformity",
        "--sampler",
        "uniform",
        "--model",
        "m.safetensors",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("neural-graph"), "{}", stderr(&o));
}

#[test]
fn uniformity_experiment_writes_tables_and_figures() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("u");
    let o = cuniform(&[
        "experiment",
        "uniformity",
        "--n",
        "2000",
        "--horizon",
        "3.2",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    for f in [
        "uniformity.json",
        "uniformity.md",
        "uniformity_one_step.png",
        "uniformity_trajectory.png",
        "uniformity_trajectory_overlapping.png",
        "fig1_neural_cuniform.png",
        "fig1_mppi_sigma0.05.png",
        "fig1_cuniform_flow.png",
    ] {
        assert!(out.join(f).exists(), "{f}");
    }
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("uniformity.json")).unwrap())
            .unwrap();
    let names: Vec<&str> = v
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["sampler"].as_str().unwrap())
        .collect();
    assert_eq!(
        names,
        [
            "neural",
            "neural-graph",
            "flow",
            "flow-balanced",
            "flow-balanced-continuous",
            "uniform"
        ]
    );
    assert_eq!(v[0]["one_step"].as_array().unwrap().len(), 16);
    // Every sampler is also read on overlapping level sets, which contain the disjoint ones.
    for r in v.as_array().unwrap() {
        let over: Vec<f64> = serde_json::from_value(r["in_set_overlapping"].clone()).unwrap();
        let disjoint: Vec<f64> = serde_json::from_value(r["in_set"].clone()).unwrap();
        assert_eq!(over.len(), disjoint.len());
        assert!(
            over.iter().zip(&disjoint).all(|(o, d)| o >= d),
            "{}",
            r["sampler"]
        );
        assert!(r["trajectory_overlapping"].as_array().is_some());
    }
    // The graph variant walks from cell to cell, so on the level-set grid it never leaves them.
    if v[1]["sizes"] == v[1]["analysis_sizes"] {
        for x in v[1]["in_set"].as_array().unwrap() {
            assert_eq!(x.as_f64().unwrap(), 1.0);
        }
    }
}

/// `plot uniformity --from` redraws a run's bar charts from its `uniformity.json` (the
/// committed one here) and refuses a malformed or empty file with exit 2, writing nothing.
#[test]
fn plot_uniformity_redraws_a_runs_bars() {
    let dir = tempfile::tempdir().unwrap();
    let src = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/results/uniformity/uniformity.json"
    );
    let out = dir.path().join("figs");
    let o = cuniform(&[
        "plot",
        "uniformity",
        "--from",
        src,
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    for f in ["uniformity_one_step.png", "uniformity_trajectory.png"] {
        assert!(
            std::fs::read(out.join(f)).unwrap().starts_with(b"\x89PNG"),
            "{f}"
        );
    }
    for (name, body) in [("bad.json", "{\"x\": 1"), ("empty.json", "[]")] {
        let bad = dir.path().join(name);
        std::fs::write(&bad, body).unwrap();
        let out2 = dir.path().join(format!("out-{name}"));
        let o = cuniform(&[
            "plot",
            "uniformity",
            "--from",
            bad.to_str().unwrap(),
            "--out",
            out2.to_str().unwrap(),
        ]);
        assert_eq!(o.status.code(), Some(2), "{name}: {}", stderr(&o));
        assert!(stderr(&o).contains(name), "{}", stderr(&o));
        assert!(!out2.join("uniformity_one_step.png").exists());
    }
}
