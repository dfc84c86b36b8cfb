//! `obstacle`: the costmap cost per state with J's collision rule.

use super::check_weight;
use crate::cost::term::{stage_sum, Event, Term};
use crate::cost::{Cost, Eval, PathCostParams, TrajView};
use crate::error::Result;
use crate::world::Costmap;
use serde::{Deserialize, Serialize};

/// TOML of an `obstacle` term. The defaults are J's obstacle part.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ObstacleTermConfig {
    /// lambda_obs: weight of the costmap cost (cell costs are in [0, 1]).
    pub weight: f64,
    /// C_collision: cost (times `weight`) of every state after the first collision.
    pub collision_cost: f64,
    /// Also score state 0 (the current pose).
    pub include_initial: bool,
}

impl Default for ObstacleTermConfig {
    fn default() -> Self {
        Self::of_paper(&PathCostParams::default())
    }
}

impl ObstacleTermConfig {
    /// J's obstacle part with `p`'s weight and collision cost (see
    /// [`GoalTermConfig::of_paper`](super::GoalTermConfig::of_paper)).
    pub fn of_paper(p: &PathCostParams) -> Self {
        Self {
            weight: p.obstacle_weight,
            collision_cost: p.collision_cost,
            include_initial: p.include_initial,
        }
    }
}

impl ObstacleTermConfig {
    /// Check every field; `field` prefixes the names in errors.
    pub fn validate(&self, field: &str) -> Result<()> {
        check_weight(field, "weight", self.weight)?;
        check_weight(field, "collision_cost", self.collision_cost)
    }
}

/// The obstacle term: `weight * sum_t C_obs(x_t)`, with `C_obs` the costmap cost of the state
/// (its reference point) and `collision_cost` for every state after the first collision.
/// Event: a collision at the first state whose cell cost is 1.
#[derive(Debug, Clone, Copy)]
pub struct ObstacleTerm<'a> {
    costmap: &'a Costmap,
    weight: f32,
    collision_cost: f32,
    start: usize,
}

impl<'a> ObstacleTerm<'a> {
    /// The term on `costmap`; errors on invalid config.
    pub fn new(costmap: &'a Costmap, cfg: &ObstacleTermConfig) -> Result<Self> {
        cfg.validate("obstacle")?;
        Ok(Self {
            costmap,
            weight: cfg.weight as f32,
            collision_cost: cfg.collision_cost as f32,
            start: usize::from(!cfg.include_initial),
        })
    }
}

impl Term for ObstacleTerm<'_> {
    fn name(&self) -> &'static str {
        "obstacle"
    }

    fn event(&self, t: &TrajView<'_>) -> Option<Event> {
        (self.start..t.len())
            .find(|&k| self.costmap.collides(t.x[k], t.y[k]))
            .map(Event::Collision)
    }

    fn score(&self, t: &TrajView<'_>, collision: Option<usize>) -> f32 {
        self.weight
            * stage_sum(t.len(), self.start, collision, self.collision_cost, |k| {
                self.costmap.cost_at(t.x[k], t.y[k])
            })
    }
}

impl Cost for ObstacleTerm<'_> {
    fn evaluate(&self, t: &TrajView<'_>) -> Eval {
        self.evaluate_alone(t)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cost::terms::test_util::Traj;
    use crate::world::{Circle, InflationParams};

    #[test]
    fn cell_costs_then_collision_cost() {
        let inf = InflationParams {
            robot_radius: 0.0,
            inflation_radius: 0.0,
            ..InflationParams::default()
        };
        let circle = Circle {
            x: 2.0,
            y: 0.0,
            r: 0.3,
        };
        let cm = Costmap::from_circles(&[circle], -1.0, -2.0, 0.1, 60, 40, &inf).unwrap();
        let cfg = ObstacleTermConfig {
            weight: 2.0,
            collision_cost: 10.0,
            include_initial: false,
        };
        let term = ObstacleTerm::new(&cm, &cfg).unwrap();
        // States at x = 0, 0.5, ..., 3.5: x = 2.0 (state 4) is the first inside the circle.
        let tr = Traj::line(8, 0.5, 0.05);
        assert_eq!(term.event(&tr.view()), Some(Event::Collision(4)));
        let e = term.evaluate(&tr.view());
        // States 1..=3 free (0), state 4 costs 1, states 5..=7 pay 10 each; times 2.
        assert!(e.collided);
        assert!((e.cost - 2.0 * (1.0 + 30.0)).abs() < 1e-5, "{}", e.cost);
        let free = Traj::line(8, 0.5, 1.5);
        assert_eq!(term.evaluate(&free.view()), Eval::default());
        let bad = ObstacleTermConfig {
            collision_cost: f64::INFINITY,
            ..cfg
        };
        let e = ObstacleTerm::new(&cm, &bad).unwrap_err();
        assert!(e.to_string().contains("obstacle.collision_cost"), "{e}");
    }
}
