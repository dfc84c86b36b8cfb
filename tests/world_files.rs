//! User worlds from files in closed loop: a ROS map_server map (YAML + PGM) with a wall across
//! the whole corridor; the simulator must stop the car at the wall, never let it through.

use cuniform::control::rollout::{RolloutModel, TrajBuffer};
use cuniform::control::{
    Command, Controller, ControllerConfig, ControllerKind, Diagnostics, Problem,
};
use cuniform::dynamics::{State, Vehicle};
use cuniform::scenario::{c2c, Scenario};
use cuniform::sim::{run_episode, Outcome, SimParams};
use cuniform::world::{Costmap, World};
use cuniform::Result;
use std::path::Path;

/// Map: 10 m x 4 m at 0.05 m (200 x 80 pixels), origin (0, 0); a wall at x in [5.0, 5.3]
/// over the full height. The image's top row is the map's top (y = 4).
const WALL_X: f64 = 5.0;

fn write_map(dir: &Path) -> std::path::PathBuf {
    let (w, h) = (200usize, 80usize);
    let mut pgm = format!("P5\n# corridor with a wall\n{w} {h}\n255\n").into_bytes();
    for _row in 0..h {
        for col in 0..w {
            pgm.push(if (100..106).contains(&col) { 0 } else { 254 });
        }
    }
    std::fs::write(dir.join("corridor.pgm"), pgm).unwrap();
    let yaml = "image: corridor.pgm\nmode: trinary\nresolution: 0.05\norigin: [0.0, 0.0, 0.0]\n\
                negate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n";
    let path = dir.join("corridor.yaml");
    std::fs::write(&path, yaml).unwrap();
    path
}

/// The corridor task: start at (1.5, 2) heading +x, goal (8, 2) behind the wall.
fn scenario(world: Option<World>) -> Scenario {
    let mut s = c2c("corridor", [8.0, 2.0, 0.0]);
    s.name = "file/corridor".into();
    s.start = [1.5, 2.0, 0.0];
    s.goal_tolerance = 0.5;
    s.heading_tolerance_deg = None;
    s.min_travel = 0.0;
    s.time_limit = 12.0;
    if let Some(w) = world {
        s.set_world(w);
    }
    s
}

/// Drives straight ahead whatever it sees.
struct Straight {
    diag: Diagnostics,
    samples: TrajBuffer,
    model: RolloutModel,
}

impl Default for Straight {
    fn default() -> Self {
        Self {
            diag: Diagnostics::default(),
            samples: TrajBuffer::default(),
            model: RolloutModel::for_vehicle(&Vehicle::paper(), 0.2).unwrap(),
        }
    }
}

impl Controller for Straight {
    fn name(&self) -> &'static str {
        "straight"
    }
    fn step(&mut self, _state: &State, _problem: &Problem<'_>) -> Result<Command> {
        Ok(Command {
            steering: 0.0,
            speed: 1.0,
            ..Command::default()
        })
    }
    fn diagnostics(&self) -> &Diagnostics {
        &self.diag
    }
    fn samples(&self) -> &TrajBuffer {
        &self.samples
    }
    fn reset(&mut self) {}
    fn model(&self) -> &RolloutModel {
        &self.model
    }
}

#[test]
fn driving_straight_into_the_wall_collides_before_it() {
    let dir = tempfile::tempdir().unwrap();
    let world = World::load(&write_map(dir.path())).unwrap();
    assert_eq!(world.bounds(), Some([0.0, 0.0, 10.0, 4.0]));
    let s = scenario(Some(world));
    let params = SimParams::default();
    let cost = ControllerConfig::new(ControllerKind::Mppi).cost;
    let ep = run_episode(&mut Straight::default(), &s, &params, &cost, 0, true, None).unwrap();
    assert_eq!(ep.outcome, Outcome::Collision, "{ep:?}");
    // The 0.57 m footprint's front (0.285 m ahead) reaches the wall at x = 5.
    let end = ep.path.last().unwrap();
    let front = end[0] + params.footprint.length / 2.0;
    assert!(
        front > WALL_X && front < WALL_X + 0.02,
        "stopped at {end:?}"
    );
    assert!(ep.path.iter().all(|p| p[0] < WALL_X));

    // Without the map the same car reaches the goal: the grid is what stopped it.
    let open = run_episode(
        &mut Straight::default(),
        &scenario(None),
        &params,
        &cost,
        0,
        false,
        None,
    )
    .unwrap();
    assert_eq!(open.outcome, Outcome::Success, "{open:?}");
}

#[test]
fn mppi_does_not_pass_through_the_wall() {
    let dir = tempfile::tempdir().unwrap();
    let s = scenario(Some(World::load(&write_map(dir.path())).unwrap()));
    let mut cfg = ControllerConfig::new(ControllerKind::Mppi);
    cfg.mppi.samples = 200;
    cfg.cost.paper_mut().unwrap().goal_weights.heading = 0.0;
    let mut ctl = cfg.build(None).unwrap();
    let mut saw_wall = false;
    let mut observe = |_tick: usize, st: &State, _c: &dyn Controller, cm: &Costmap| {
        // Once the wall is inside the 3 m window, the local costmap shows it.
        if st[0] > WALL_X - 1.2 {
            saw_wall |= cm.collides(WALL_X as f32 + 0.1, st[1] as f32);
        }
    };
    let ep = run_episode(
        ctl.as_mut(),
        &s,
        &SimParams::default(),
        &cfg.cost,
        1,
        true,
        Some(&mut observe),
    )
    .unwrap();
    assert_ne!(
        ep.outcome,
        Outcome::Success,
        "the goal lies behind the wall"
    );
    assert!(ep.ticks > 0);
    assert!(
        ep.path
            .iter()
            .all(|p| p[0] < WALL_X && p[1] > 0.0 && p[1] < 4.0),
        "left the corridor or crossed the wall: {:?}",
        ep.path.iter().map(|p| p[0]).fold(f64::MIN, f64::max)
    );
    assert!(saw_wall, "the local costmap never showed the wall");
}
