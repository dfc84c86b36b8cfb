//! Vehicles other than the paper's car: the bicycle with speed control (reverse included) and
//! the differential drive, driven closed loop by MPPI and CU-MPPI to goals that need reversing
//! or turning on the spot; banks refuse other vehicles.

use cuniform::config::{resolve, System};
use cuniform::control::{ControllerConfig, ControllerKind};
use cuniform::cost::PathCostParams;
use cuniform::sampler::{Sampler, TrajectoryBank, UniformSampler};
use cuniform::scenario::{self, Scenario};
use cuniform::sim::{run_episode, SimParams};
use cuniform::Error;
use std::sync::Arc;

fn task(name: &str, goal: [f64; 3], min_travel: f64) -> Scenario {
    let mut s = scenario::c2c(name, goal);
    s.name = format!("vehicle/{name}");
    s.goal_tolerance = 0.2;
    s.heading_tolerance_deg = Some(20.0);
    s.min_travel = min_travel;
    s.time_limit = 15.0;
    s
}

fn drive(sys: &System, kind: ControllerKind, sc: &Scenario) -> cuniform::sim::Episode {
    let mut cfg = ControllerConfig::for_system(kind, sys).unwrap();
    cfg.mppi.samples = 512;
    cfg.cu.samples = 512;
    let bank = matches!(kind, ControllerKind::CuMppi).then(|| {
        let tr = UniformSampler::new(sys).sample(4000, sys.steps, 5).unwrap();
        Arc::new(TrajectoryBank::new(&tr, sys).unwrap())
    });
    let mut ctl = cfg.build(bank).unwrap();
    let cost = PathCostParams {
        goal_tolerance: 0.1,
        heading_tolerance_deg: sc.heading_tolerance_deg.unwrap_or(-1.0),
        ..*cfg.cost.paper().unwrap()
    };
    run_episode(
        ctl.as_mut(),
        sc,
        &SimParams::default(),
        &cost.into(),
        0,
        true,
        None,
    )
    .unwrap()
}

#[test]
fn speed_controlled_bicycle_reverses_to_a_goal_behind_it() {
    let sys = resolve("ks-speed").unwrap();
    let sc = task("behind", [-1.5, 0.0, 0.0], 0.5);
    for kind in [ControllerKind::Mppi, ControllerKind::CuMppi] {
        let ep = drive(&sys, kind, &sc);
        assert!(
            ep.success(),
            "{kind:?}: {:?} after {} s",
            ep.outcome,
            ep.time
        );
        // It got there backwards: no point of the path went far ahead of the start.
        let ahead = ep.path.iter().map(|s| s[0]).fold(f64::MIN, f64::max);
        assert!(ahead < 0.6, "{kind:?} drove {ahead} m forward first");
    }
}

#[test]
fn differential_drive_turns_on_the_spot() {
    let sys = resolve("diff-drive").unwrap();
    let sc = task("spin", [0.0, 0.0, std::f64::consts::PI], 0.0);
    for kind in [ControllerKind::Mppi, ControllerKind::CuMppi] {
        let ep = drive(&sys, kind, &sc);
        assert!(
            ep.success(),
            "{kind:?}: {:?} after {} s",
            ep.outcome,
            ep.time
        );
        let far = ep.path.iter().map(|s| s[0].hypot(s[1])).fold(0.0, f64::max);
        assert!(far < 0.5, "{kind:?} wandered {far} m");
    }
}

#[test]
fn a_bank_for_one_vehicle_is_refused_by_another() {
    let ks = resolve("ks-coarse").unwrap();
    let tr = UniformSampler::new(&ks).sample(300, ks.steps, 1).unwrap();
    let bank = Arc::new(TrajectoryBank::new(&tr, &ks).unwrap());
    for other in ["ks-speed", "diff-drive"] {
        let sys = resolve(other).unwrap();
        let cfg = ControllerConfig::for_system(ControllerKind::CuMppi, &sys).unwrap();
        match cfg.build(Some(bank.clone())) {
            Err(Error::Mismatch(m)) => assert!(m.contains("bicycle"), "{m}"),
            Err(e) => panic!("{other}: wrong error {e}"),
            Ok(_) => panic!("{other}: accepted a bicycle bank"),
        }
    }
    // Same car, other speed: also refused.
    let mut fast = ControllerConfig::new(ControllerKind::CuMppi);
    fast.vehicle.dynamics.speed = Some(2.0);
    let e = fast.build(Some(bank.clone())).err().expect("refused");
    assert!(e.to_string().contains("speed 2"), "{e}");
    // Another time step: refused.
    let mut slow_dt = ControllerConfig::new(ControllerKind::CuMppi);
    slow_dt.model.dt = 0.1;
    assert!(matches!(
        slow_dt.build(Some(bank.clone())),
        Err(Error::Mismatch(_))
    ));
    // The paper's config accepts it.
    assert!(ControllerConfig::new(ControllerKind::CuMppi)
        .build(Some(bank))
        .is_ok());
}

#[test]
fn legacy_model_fields_must_agree_with_the_vehicle() {
    let text = "kind = \"mppi\"\n[model]\nspeed = 2.0\n";
    let cfg = ControllerConfig::from_toml(text, std::path::Path::new("x.toml")).unwrap();
    match cfg.build(None) {
        Err(Error::Config { field, .. }) => assert_eq!(field, "model.speed"),
        other => panic!("expected a model.speed error, got {:?}", other.err()),
    }
    let same = "kind = \"mppi\"\n[model]\nspeed = 1.0\nwheelbase = 0.324\nmax_steer_deg = 30.0\n";
    let cfg = ControllerConfig::from_toml(same, std::path::Path::new("x.toml")).unwrap();
    assert!(cfg.build(None).is_ok());
}
