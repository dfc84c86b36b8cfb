//! Closed loop: each controller drives the kinematic bicycle (stepped at dt 0.1 s with its
//! command) to a reachable goal in open space, and around an obstacle.

use cuniform::config::resolve;
use cuniform::control::{registry, Controller, ControllerConfig, ControllerKind, Problem};
use cuniform::cost::PathCost;
use cuniform::dynamics::{Dynamics, KinematicBicycle, State};
use cuniform::sampler::{Sampler, TrajectoryBank, UniformSampler};
use cuniform::world::{Circle, Costmap, InflationParams};
use std::sync::Arc;

fn controller(kind: ControllerKind) -> Box<dyn Controller> {
    let mut cfg = ControllerConfig::new(kind);
    cfg.seed = std::env::var("SEED").map_or(42, |v| v.parse().unwrap());
    cfg.mppi.samples = 400;
    cfg.cu.samples = 400;
    cfg.svg.samples = 800;
    cfg.svg.grad_samples = 50;
    // Position-only goal: the heading is free.
    cfg.cost.paper_mut().unwrap().goal_weights.heading = 0.0;
    let sys = resolve("ks-coarse").unwrap();
    let tr = UniformSampler::new(&sys).sample(2000, 15, 7).unwrap();
    cfg.build(Some(Arc::new(TrajectoryBank::new(&tr, &sys).unwrap())))
        .unwrap()
}

/// Run the closed loop; returns the number of ticks to reach the goal, or None.
fn drive(kind: ControllerKind, cm: &Costmap, start: State, goal: State) -> Option<usize> {
    let mut ctl = controller(kind);
    let mut params = *ControllerConfig::new(kind).cost.paper().unwrap();
    // The planner aims tighter than the 0.4 m success radius, so replanning drift does not
    // leave the car passing just outside it.
    params.goal_tolerance = 0.2;
    let cost = PathCost::new(cm, &goal, &params).unwrap();
    let problem = Problem::new(&cost);
    let bike = KinematicBicycle::new(1.0, 0.324);
    let mut s = start;
    for tick in 0..300 {
        let cmd = ctl.step(&s, &problem).unwrap();
        assert!(cmd.steering.abs() <= 30f64.to_radians() + 1e-9);
        s = bike.step(&s, cmd.steering, 0.1);
        assert!(
            !cm.collides(s[0] as f32, s[1] as f32),
            "{kind:?} collided at {s:?} (tick {tick})"
        );
        if (s[0] - goal[0]).hypot(s[1] - goal[1]) < 0.4 {
            return Some(tick);
        }
    }
    None
}

#[test]
fn every_controller_reaches_a_goal_in_open_space() {
    let cm = Costmap::empty(-10.0, -10.0, 0.1, 200, 200).unwrap();
    for goal in [
        [4.0, 2.0, 0.0],
        [5.0, 0.0, 0.0],
        [2.5, -3.0, 0.0],
        [3.0, 3.5, 0.0],
    ] {
        let failed: Vec<_> = registry::kinds()
            .filter(|&kind| drive(kind, &cm, [0.0, 0.0, 0.0], goal).is_none())
            .collect();
        assert!(failed.is_empty(), "{failed:?} did not reach {goal:?}");
    }
}

/// Goals close behind or beside the car (the paper's high-curvature case). With the planner's
/// goal tolerance equal to the success radius, sampling MPC can settle into an orbit passing
/// just outside it; the tighter planner tolerance above avoids that.
#[test]
fn every_controller_reaches_high_curvature_goals() {
    let cm = Costmap::empty(-10.0, -10.0, 0.1, 200, 200).unwrap();
    for goal in [[-2.0, 1.5, 0.0], [0.5, 3.0, 0.0], [-1.0, -3.0, 0.0]] {
        let failed: Vec<_> = registry::kinds()
            .filter(|&kind| drive(kind, &cm, [0.0, 0.0, 0.0], goal).is_none())
            .collect();
        assert!(failed.is_empty(), "{failed:?} did not reach {goal:?}");
    }
}

#[test]
fn every_controller_avoids_an_obstacle() {
    let cm = Costmap::from_circles(
        &[Circle {
            x: 2.5,
            y: 0.1,
            r: 0.6,
        }],
        -3.0,
        -5.0,
        0.05,
        240,
        200,
        &InflationParams::default(),
    )
    .unwrap();
    for kind in registry::kinds() {
        let ticks = drive(kind, &cm, [0.0, 0.0, 0.0], [5.5, 0.0, 0.0]);
        assert!(ticks.is_some(), "{kind:?} did not get around the obstacle");
    }
}
