//! End-to-end tests of the commands and flags for the user's own vehicle: `prepare`,
//! `bank --config`, `run --config/--goal/--start/--world`, and the vehicle-mismatch errors of
//! every artefact kind (level sets, flow, model, bank), each exit code 2 naming both vehicles.

use std::path::Path;
use std::process::Output;

mod common;

use common::{cuniform, json};

/// Exit code 2 with a mismatch message naming the artefact's vehicle and the requested one.
fn mismatch(out: &Output, made_for: &str, used_with: &str) {
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("vehicle mismatch"), "{err}");
    assert!(err.contains(made_for) && err.contains(used_with), "{err}");
}

const FAST_CAR: &str = r#"
[dynamics]
model = "bicycle"
speed = 2.0
wheelbase = 0.5
[actions]
min = -25.0
max = 25.0
count = 7
[time]
dt = 0.2
horizon = 2.0
[grid]
cell_x = 0.2
cell_y = 0.2
heading_bins = 20
"#;

fn write(dir: &Path, name: &str, text: &str) -> String {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p.to_str().unwrap().to_string()
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// `cuniform prepare` of `car` into `out` with one epoch and a 3000-trajectory bank; its report.
fn quick_prepare(car: &str, out: &Path) -> serde_json::Value {
    json(&cuniform(&[
        "prepare",
        "--config",
        car,
        "--out",
        s(out),
        "--epochs",
        "1",
        "--bank-size",
        "3000",
        "--json",
    ]))
}

/// A car with speed as a control (reverse included) on a coarse grid, so training is quick.
const SPEED_CAR: &str = r#"
[dynamics]
model = "bicycle"
wheelbase = 0.324
[actions]
min = -30.0
max = 30.0
count = 7
speeds = [-1.0, 1.0]
[time]
dt = 0.2
horizon = 2.0
[grid]
cell_x = 0.2
cell_y = 0.2
heading_bins = 20
"#;

#[test]
fn prepare_a_speed_controlled_car_and_reverse_to_a_goal_with_its_neural_bank() {
    let dir = tempfile::tempdir().unwrap();
    let car = write(dir.path(), "speed-car.toml", SPEED_CAR);
    let out = dir.path().join("prep");
    let v = quick_prepare(&car, &out);
    assert_eq!(v["sampler"], "neural", "{v}");
    assert_eq!(v["level_set_sizes"].as_array().unwrap().len(), 11);
    let bank = out.join("bank.cuntraj");
    let v = json(&cuniform(&[
        "run",
        "--config",
        &car,
        "--bank",
        s(&bank),
        "--controller",
        "cu_mppi",
        "--goal=-1.5,0,0",
        "--goal-tolerance",
        "0.3",
        "--heading-tolerance",
        "20",
        "--out",
        s(&dir.path().join("rev.png")),
        "--json",
    ]));
    assert_eq!(v["outcome"], "success", "{v}");
    // The model refuses the same car with another speed set.
    let slow = write(
        dir.path(),
        "slow.toml",
        &SPEED_CAR.replace("[-1.0, 1.0]", "[-0.5, 1.0]"),
    );
    let o = cuniform(&[
        "bank",
        "--config",
        &slow,
        "--model",
        s(&out.join("model.safetensors")),
        "--n",
        "10",
        "--out",
        s(&dir.path().join("b.cuntraj")),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("speeds"), "{err}");
}

#[test]
fn prepare_then_run_to_a_goal_behind_and_refuse_other_vehicles() {
    let dir = tempfile::tempdir().unwrap();
    let car = write(dir.path(), "car.toml", FAST_CAR);
    let out = dir.path().join("prep");
    let v = quick_prepare(&car, &out);
    assert_eq!(v["level_set_sizes"].as_array().unwrap().len(), 11);
    assert!(v["times"]["total_s"].as_f64().unwrap() > 0.0);
    for f in [
        "levelsets.cunls",
        "model.safetensors",
        "bank.cuntraj",
        "prepare.json",
    ] {
        assert!(out.join(f).exists(), "{f}");
    }
    let bank = out.join("bank.cuntraj");

    // The prepared bank drives CU-MPPI to a goal behind the start.
    let v = json(&cuniform(&[
        "run",
        "--config",
        &car,
        "--bank",
        s(&bank),
        "--controller",
        "cu_mppi",
        "--goal=-3,0,180",
        "--goal-tolerance",
        "0.4",
        "--out",
        s(&dir.path().join("run.png")),
        "--json",
    ]));
    assert_eq!(v["outcome"], "success", "{v}");

    // The same bank with the paper's car (1 m/s): refused, naming both.
    let o = cuniform(&[
        "run",
        "--config",
        "ks-coarse",
        "--bank",
        s(&bank),
        "--goal",
        "2,0,0",
        "--out",
        s(&dir.path().join("x.png")),
    ]);
    mismatch(&o, "speed 2 m/s", "speed 1 m/s");

    // Model file: trained for the fast car, asked to sample for ks-coarse.
    let o = cuniform(&[
        "bank",
        "--config",
        "ks-coarse",
        "--model",
        s(&out.join("model.safetensors")),
        "--n",
        "10",
        "--out",
        s(&dir.path().join("b.cuntraj")),
    ]);
    mismatch(&o, "speed: 2.0", "speed 1 m/s");

    // Level-set file with a --config of another vehicle.
    let o = cuniform(&[
        "uniformity",
        "--levelsets",
        s(&out.join("levelsets.cunls")),
        "--config",
        "ks-coarse",
        "--n",
        "100",
    ]);
    mismatch(&o, "speed 2 m/s", "speed 1 m/s");
    // ... and with its own vehicle file it is accepted.
    json(&cuniform(&[
        "uniformity",
        "--levelsets",
        s(&out.join("levelsets.cunls")),
        "--config",
        &car,
        "--n",
        "200",
        "--json",
    ]));

    // Flow file for the fast car, used with another vehicle.
    let flow = dir.path().join("car.cunflow");
    assert!(cuniform(&[
        "flow",
        "--levelsets",
        s(&out.join("levelsets.cunls")),
        "--out",
        s(&flow)
    ])
    .status
    .success());
    let o = cuniform(&[
        "sample",
        "--sampler",
        "flow",
        "--flow",
        s(&flow),
        "--config",
        "ks-coarse",
        "--n",
        "10",
        "--out",
        s(&dir.path().join("t.csv")),
    ]);
    mismatch(&o, "speed 2 m/s", "speed 1 m/s");
}

#[test]
fn uniform_bank_for_a_speed_vehicle_and_world_files() {
    let dir = tempfile::tempdir().unwrap();
    // `bank --config` builds for the named vehicle at its time step.
    let bank = dir.path().join("speed.cuntraj");
    let v = json(&cuniform(&[
        "bank",
        "--config",
        "ks-speed",
        "--sampler",
        "uniform",
        "--n",
        "2000",
        "--horizon",
        "3",
        "--out",
        s(&bank),
        "--json",
    ]));
    assert_eq!(v["steps"], 15);
    // Reverse to a goal behind, in a world of circles from a CSV file.
    let world = write(
        dir.path(),
        "world.csv",
        "x,y,r\n# a post to the side\n-1.5,1.5,0.3\n",
    );
    let v = json(&cuniform(&[
        "run",
        "--config",
        "ks-speed",
        "--bank",
        s(&bank),
        "--controller",
        "cu_mppi",
        "--goal=-1.5,0,0",
        "--world",
        &world,
        "--out",
        s(&dir.path().join("r.png")),
        "--json",
    ]));
    assert_eq!(v["outcome"], "success", "{v}");
    // A differential drive turns on the spot with plain MPPI (no bank), start elsewhere.
    let v = json(&cuniform(&[
        "run",
        "--config",
        "diff-drive",
        "--controller",
        "mppi",
        "--start",
        "1,1,0",
        "--goal",
        "1,1,180",
        "--out",
        s(&dir.path().join("d.png")),
        "--json",
    ]));
    assert_eq!(v["outcome"], "success", "{v}");
    // A map_server world: a wall across the way is never crossed.
    let pgm = dir.path().join("wall.pgm");
    let (w, h) = (60usize, 40usize);
    let mut bytes = format!("P5\n{w} {h}\n255\n").into_bytes();
    for _ in 0..h {
        for i in 0..w {
            bytes.push(if (38..40).contains(&i) { 0 } else { 254 });
        }
    }
    std::fs::write(&pgm, bytes).unwrap();
    let yaml = write(
        dir.path(),
        "wall.yaml",
        "image: wall.pgm\nresolution: 0.1\norigin: [-1.0, -2.0, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n",
    );
    let o = cuniform(&[
        "run",
        "--controller",
        "mppi",
        "--goal",
        "4,0,0",
        "--world",
        &yaml,
        "--time-limit",
        "8",
        "--out",
        s(&dir.path().join("w.png")),
        "--json",
    ]);
    let v = json(&o);
    assert_ne!(v["outcome"], "success", "crossed the wall: {v}");

    // Bad flags: exit 2 with the flag named.
    for (args, needle) in [
        (vec!["run", "--goal", "1,2"], "--goal"),
        (vec!["run", "--goal", "1,nan,0"], "--goal"),
        (vec!["run", "--world", s(&bank)], "--world needs --goal"),
        (
            vec!["run", "--goal", "1,0,0", "--time-limit", "1e9"],
            "--time-limit",
        ),
        (
            vec![
                "prepare",
                "--config",
                "ks-coarse",
                "--out",
                "x",
                "--bank-size",
                "0",
            ],
            "--bank-size",
        ),
        (vec!["bank", "--n", "99999999", "--out", "b.cuntraj"], "--n"),
        (
            vec!["run", "--scenario", "dynamic/99999999999/0/1.0"],
            "unknown scenario",
        ),
    ] {
        let o = cuniform(&args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(needle), "{args:?}: {err}");
    }
}
