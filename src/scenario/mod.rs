//! Scenarios: obstacles, start, goal, success rule and sensing rule of one episode.
//!
//! - [`c2c`]: the paper's configuration-to-configuration tasks in open space (Sec. VI-C).
//! - [`dynamic`]: the sudden-obstacle corridors (35 m x 10 m, circles of radius 1 m revealed only
//!   within a threshold distance; Sec. VI-D).
//! - [`barn`]: the 300 BARN worlds with the BARN Challenge start, goal and score (Sec. VI-E).

pub mod barn;
pub mod dynamic;

use crate::dynamics::State;
use crate::error::{Error, Result};
use crate::grid::wrap_angle;
use crate::world::{Circle, GridMap, World};
use serde::{Deserialize, Serialize};

/// The simulator settings a scenario is meant for (the simulator maps each to its parameters).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SimProfile {
    /// Defaults: noise-free localisation, 3 m sensing window, 0.6 m inflation.
    #[default]
    Default,
    /// BARN: the released Nav2 costmap's 0.3 m inflation.
    Barn,
    /// Sudden obstacles: small localisation noise.
    Dynamic,
}

impl SimProfile {
    /// Whether this is [`SimProfile::Default`].
    pub fn is_default(&self) -> bool {
        *self == SimProfile::Default
    }
}

/// One episode's world and task.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Scenario {
    /// Name used in reports (`c2c/full_circle`, `barn/017`, ...).
    pub name: String,
    /// Circular obstacles (world frame).
    pub circles: Vec<Circle>,
    /// Start pose.
    pub start: State,
    /// Goal pose (the heading matters only if `heading_tolerance_deg` is set).
    pub goal: State,
    /// Success radius around the goal position (m).
    pub goal_tolerance: f64,
    /// Success heading tolerance (degrees); `None` ignores the heading.
    pub heading_tolerance_deg: Option<f64>,
    /// Distance the robot must travel before the goal counts (for goals at the start pose).
    pub min_travel: f64,
    /// Time limit (s).
    pub time_limit: f64,
    /// Obstacles appear only once the robot is within this distance of them (m).
    pub reveal_distance: Option<f64>,
    /// Plot extent `[x_min, y_min, x_max, y_max]`.
    pub extent: [f64; 4],
    /// An occupancy-grid map (a user's `map_server` world, see `World::load`), checked besides
    /// the circles; always visible (`reveal_distance` applies to circles only). Not serialised.
    #[serde(skip)]
    pub grid: Option<GridMap>,
    /// Planning horizon the experiments give controllers here (s); `None` keeps the
    /// controller's own. C2C tasks plan 4.5 s ahead.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub horizon: Option<f64>,
    /// Which simulator settings the task is run with.
    #[serde(default, skip_serializing_if = "SimProfile::is_default")]
    pub profile: SimProfile,
}

impl Scenario {
    /// Whether `state` satisfies the success rule after travelling `travelled` metres.
    pub fn reached(&self, state: &State, travelled: f64) -> bool {
        if travelled < self.min_travel {
            return false;
        }
        if (state[0] - self.goal[0]).hypot(state[1] - self.goal[1]) > self.goal_tolerance {
            return false;
        }
        match self.heading_tolerance_deg {
            Some(tol) => wrap_angle(state[2] - self.goal[2]).abs() <= tol.to_radians(),
            None => true,
        }
    }

    /// Put `world` into this scenario: its circles, or its grid (clearing the circles), and
    /// its bounds as the plot extent.
    pub fn set_world(&mut self, world: World) {
        if let Some(b) = world.bounds() {
            self.extent = b;
        }
        match world {
            World::Circles(cs) => {
                self.circles = cs;
                self.grid = None;
            }
            World::Grid(g) => {
                self.circles = Vec::new();
                self.grid = Some(g);
            }
        }
    }

    /// Check the scenario is well formed (finite poses, positive tolerances and limits).
    pub fn validate(&self) -> Result<()> {
        if self.start.iter().chain(&self.goal).any(|v| !v.is_finite()) {
            return Err(Error::Input(format!(
                "scenario {}: start and goal must be finite",
                self.name
            )));
        }
        if !(self.goal_tolerance > 0.0 && self.time_limit > 0.0) {
            return Err(Error::Input(format!(
                "scenario {}: goal tolerance and time limit must be positive",
                self.name
            )));
        }
        if let Some(g) = &self.grid {
            g.validate()?;
        }
        Ok(())
    }
}

/// The paper's C2C goals from x0 = (0, 0, 0): a full circle back to the start, and three
/// full-turn goals.
pub const C2C_GOALS: [(&str, State); 4] = [
    ("full_circle", [0.0, 0.0, 0.0]),
    ("left_turn", [-2.0, 0.0, std::f64::consts::PI]),
    ("u_turn", [0.0, 0.0, std::f64::consts::PI]),
    ("right_turn", [2.0, 0.0, std::f64::consts::PI]),
];

/// A C2C task in open space: reach `goal` (within 0.1 m and 20 degrees, the only released C2C
/// code's thresholds) from the origin, after travelling at least 0.5 m.
pub fn c2c(name: &str, goal: State) -> Scenario {
    Scenario {
        name: format!("c2c/{name}"),
        circles: Vec::new(),
        start: [0.0; 3],
        goal,
        goal_tolerance: 0.1,
        heading_tolerance_deg: Some(20.0),
        min_travel: 0.5,
        time_limit: 20.0,
        reveal_distance: None,
        extent: [-3.0, -2.5, 3.0, 2.5],
        grid: None,
        horizon: Some(4.5),
        profile: SimProfile::Default,
    }
}

/// A user's task: drive from `start` to `goal` (x, y, heading) in open space (add a world with
/// `World::apply_to`), succeeding within `tolerance` metres and, when given,
/// `heading_tolerance_deg` degrees, inside `time_limit` seconds. The controller's own horizon
/// is kept (`horizon: None`); the plot extent covers start and goal with a 3 m margin.
pub fn goal_task(
    start: State,
    goal: State,
    tolerance: f64,
    heading_tolerance_deg: Option<f64>,
    time_limit: f64,
) -> Scenario {
    let m = 3.0;
    Scenario {
        name: "goal".into(),
        circles: Vec::new(),
        start,
        goal,
        goal_tolerance: tolerance,
        heading_tolerance_deg,
        // A goal at the start pose counts only after moving away (as the C2C full circle).
        min_travel: if (start[0] - goal[0]).hypot(start[1] - goal[1]) < tolerance {
            2.0 * tolerance
        } else {
            0.0
        },
        time_limit,
        reveal_distance: None,
        extent: [
            start[0].min(goal[0]) - m,
            start[1].min(goal[1]) - m,
            start[0].max(goal[0]) + m,
            start[1].max(goal[1]) + m,
        ],
        grid: None,
        horizon: None,
        profile: SimProfile::Default,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reached_rules() {
        let s = c2c("u_turn", [0.0, 0.0, std::f64::consts::PI]);
        assert!(
            !s.reached(&[0.0, 0.0, std::f64::consts::PI], 0.1),
            "min travel"
        );
        assert!(s.reached(&[0.05, 0.0, -std::f64::consts::PI + 0.1], 2.0));
        assert!(!s.reached(&[0.05, 0.0, 0.0], 2.0), "wrong heading");
        assert!(
            !s.reached(&[0.2, 0.0, std::f64::consts::PI], 2.0),
            "too far"
        );
    }

    /// A 4 m x 3 m grid with a wall at x = 1 (and one occupied corner cell).
    fn walled() -> GridMap {
        let mut g = crate::world::OccupancyGrid::free(-1.0, -0.5, 0.1, 40, 30);
        for j in 0..30 {
            for i in 20..22 {
                g.occupied[j * 40 + i] = true;
            }
        }
        g.occupied[0] = true;
        GridMap::new(g, crate::world::OutsidePolicy::Lethal).unwrap()
    }

    #[test]
    fn a_world_goes_into_a_scenario() {
        let mut s = c2c("u_turn", [0.0, 0.0, 0.0]);
        s.set_world(World::Grid(walled()));
        assert!(s.grid.is_some() && s.circles.is_empty());
        assert_eq!(s.extent, [-1.0, -0.5, 3.0, 2.5]);
        assert!(s.validate().is_ok());
        s.set_world(World::Circles(vec![Circle {
            x: 1.0,
            y: 1.0,
            r: 1.0,
        }]));
        assert!(s.grid.is_none());
        assert_eq!(s.extent, [0.0, 0.0, 2.0, 2.0]);
    }
}
