//! `goal`: the weighted goal norm per state, a terminal min-over-t term and the
//! goal-tolerance stop (J's goal part, eqs. 11-13).

use super::{check_length, check_weight};
use crate::cost::term::{states_after, Event, Term};
use crate::cost::{Cost, Eval, GoalCost, GoalWeights, PathCostParams, TrajView};
use crate::dynamics::State;
use crate::error::{Error, Result};
use crate::world::{Costmap, RouteField};
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// TOML of a `goal` term. The defaults are J's goal part.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GoalTermConfig {
    /// lambda_goal: weight of the per-state goal cost.
    pub weight: f64,
    /// Per-element weights of the goal norm.
    pub weights: GoalWeights,
    /// lambda_phi: weight of the terminal cost min_t C_goal over the scored states.
    pub terminal_weight: f64,
    /// Position tolerance (m) of "reached the goal".
    pub tolerance: f64,
    /// Heading tolerance (deg) of "reached"; negative = heading ignored.
    pub heading_tolerance_deg: f64,
    /// Stop scoring (every term) at the first state that reaches the goal.
    pub stop_at_goal: bool,
    /// Also score state 0 (the current pose).
    pub include_initial: bool,
    /// Measure the position part of the goal norm along the route over the costmap
    /// ([`RouteField`]: round the obstacles it shows) instead of in a straight line; needs
    /// `weights.x == weights.y`. Off by default (the paper's J).
    pub route: bool,
}

impl Default for GoalTermConfig {
    fn default() -> Self {
        Self::of_paper(&PathCostParams::default())
    }
}

impl GoalTermConfig {
    /// J's goal part with `p`'s weights and tolerances (a negative position tolerance, J's
    /// "off", as 0), stopping at the goal, straight-line: with [`ObstacleTermConfig::of_paper`]
    /// the same cost as J.
    ///
    /// [`ObstacleTermConfig::of_paper`]: super::ObstacleTermConfig::of_paper
    pub fn of_paper(p: &PathCostParams) -> Self {
        Self {
            weight: p.goal_weight,
            weights: p.goal_weights,
            terminal_weight: p.terminal_weight,
            tolerance: p.goal_tolerance.max(0.0),
            heading_tolerance_deg: p.heading_tolerance_deg,
            stop_at_goal: true,
            include_initial: p.include_initial,
            route: false,
        }
    }
}

impl GoalTermConfig {
    /// Check every field; `field` prefixes the names in errors (e.g. `cost[0]`).
    pub fn validate(&self, field: &str) -> Result<()> {
        check_weight(field, "weight", self.weight)?;
        check_weight(field, "weights.x", self.weights.x)?;
        check_weight(field, "weights.y", self.weights.y)?;
        check_weight(field, "weights.heading", self.weights.heading)?;
        check_weight(field, "terminal_weight", self.terminal_weight)?;
        check_length(field, "tolerance", self.tolerance)?;
        if !self.heading_tolerance_deg.is_finite() || self.heading_tolerance_deg > 180.0 {
            return Err(Error::config(
                format!("{field}.heading_tolerance_deg"),
                "must be finite and <= 180 (negative = ignore the heading)",
            ));
        }
        if self.route && self.weights.x != self.weights.y {
            return Err(Error::config(
                format!("{field}.route"),
                "a route distance has no x and y parts: needs weights.x == weights.y",
            ));
        }
        Ok(())
    }
}

/// The goal term: `weight * sum_t C_goal(x_t) + terminal_weight * min_t C_goal(x_t)` over the
/// scored states, with `C_goal` the weighted norm of [`GoalCost`] (its position part along
/// the route with `route`). Event: a stop at the first state within tolerance (if
/// `stop_at_goal`; a straight-line test either way). After a collision at `c` the goal cost
/// freezes: every later state pays `C_goal(x_c)`, and the terminal minimum runs over states
/// up to `c`.
#[derive(Debug, Clone)]
pub struct GoalTerm {
    goal: GoalCost,
    route: Option<Arc<RouteField>>,
    weight: f32,
    terminal: f32,
    stop: bool,
    start: usize,
}

impl GoalTerm {
    /// The term for `goal` (x, y, heading); errors on invalid config, a non-finite goal or
    /// `route` (which needs the costmap: [`GoalTerm::on_map`]).
    pub fn new(goal: &State, cfg: &GoalTermConfig) -> Result<Self> {
        if cfg.route {
            return Err(Error::config(
                "goal.route",
                "a route goal needs the costmap (GoalTerm::on_map)",
            ));
        }
        Self::build(goal, cfg)
    }

    /// The term for `goal` on `costmap`: with `route`, the route field toward the goal is
    /// `field` when given (a map larger than the costmap, e.g. every obstacle seen so far,
    /// computed for this goal), else computed here from `costmap` (once per costmap); without
    /// `route` as [`GoalTerm::new`].
    pub fn on_map(
        costmap: &Costmap,
        goal: &State,
        cfg: &GoalTermConfig,
        field: Option<&Arc<RouteField>>,
    ) -> Result<Self> {
        // The config and the goal are checked before the field is computed.
        let mut term = Self::build(goal, cfg)?;
        term.route = cfg.route.then(|| match field {
            Some(f) => f.clone(),
            None => Arc::new(RouteField::new(costmap, [goal[0], goal[1]])),
        });
        Ok(term)
    }

    /// The straight-line term (`route` is attached by [`GoalTerm::on_map`]).
    fn build(goal: &State, cfg: &GoalTermConfig) -> Result<Self> {
        cfg.validate("goal")?;
        let params = PathCostParams {
            goal_weights: cfg.weights,
            goal_tolerance: cfg.tolerance,
            heading_tolerance_deg: cfg.heading_tolerance_deg,
            ..PathCostParams::default()
        };
        Ok(Self {
            goal: GoalCost::new(goal, &params)?,
            route: None,
            weight: cfg.weight as f32,
            terminal: cfg.terminal_weight as f32,
            stop: cfg.stop_at_goal,
            start: usize::from(!cfg.include_initial),
        })
    }

    /// The goal norm and "reached" test.
    pub fn goal(&self) -> &GoalCost {
        &self.goal
    }

    /// `C_goal` of state `k` and whether it reached the goal.
    #[inline]
    fn eval(&self, t: &TrajView<'_>, k: usize) -> (f32, bool) {
        let (x, y, c, s) = (t.x[k], t.y[k], t.cos[k], t.sin[k]);
        match &self.route {
            None => self.goal.eval(x, y, c, s),
            Some(f) => self.goal.eval_at_distance(f.distance(x, y), x, y, c, s),
        }
    }
}

impl Term for GoalTerm {
    fn name(&self) -> &'static str {
        "goal"
    }

    fn event(&self, t: &TrajView<'_>) -> Option<Event> {
        if !self.stop {
            return None;
        }
        // The reached test is the goal norm's, straight-line, with or without a route.
        (self.start..t.len())
            .find(|&k| self.goal.eval(t.x[k], t.y[k], t.cos[k], t.sin[k]).1)
            .map(Event::Stop)
    }

    fn score(&self, t: &TrajView<'_>, collision: Option<usize>) -> f32 {
        let n = t.len();
        let end = collision.map_or(n, |c| c + 1).min(n);
        let mut sum = 0.0f32;
        let mut min = f32::INFINITY;
        for k in self.start..end {
            let g = self.eval(t, k).0;
            sum += g;
            min = min.min(g);
        }
        if let Some(c) = collision.filter(|&c| c < n) {
            let g = self.eval(t, c).0;
            sum += states_after(n, c, self.start) * g;
        }
        let term = if min.is_finite() { min } else { 0.0 };
        self.weight * sum + self.terminal * term
    }
}

impl Cost for GoalTerm {
    fn evaluate(&self, t: &TrajView<'_>) -> Eval {
        self.evaluate_alone(t)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cost::terms::test_util::Traj;

    #[test]
    fn hand_computed_goal_cost_with_stop() {
        let term = GoalTerm::new(&[1.0, 0.0, 0.0], &GoalTermConfig::default()).unwrap();
        let tr = Traj::line(16, 0.2, 0.0);
        let e = term.evaluate(&tr.view());
        // States 1..=3 (x = 0.2, 0.4, 0.6; the last is within 0.4 m) are scored.
        let r = 1.5f32.sqrt();
        let expect = r * (0.8 + 0.6 + 0.4) + 20.0 * r * 0.4;
        assert!((e.cost - expect).abs() < 1e-4, "{} vs {expect}", e.cost);
        assert!(!e.collided);
        assert_eq!(term.event(&tr.view()), Some(Event::Stop(3)));
        // Without the stop every state 1..=15 counts; the minimum is 0 at x = 1.
        let cfg = GoalTermConfig {
            stop_at_goal: false,
            terminal_weight: 0.0,
            ..GoalTermConfig::default()
        };
        let term = GoalTerm::new(&[1.0, 0.0, 0.0], &cfg).unwrap();
        let expect: f32 = (1..16).map(|k| r * (k as f32 * 0.2 - 1.0).abs()).sum();
        assert!((term.evaluate(&tr.view()).cost - expect).abs() < 1e-4);
    }

    #[test]
    fn freezes_after_a_collision() {
        let cfg = GoalTermConfig {
            weights: GoalWeights {
                x: 1.0,
                y: 1.0,
                heading: 0.0,
            },
            terminal_weight: 2.0,
            ..GoalTermConfig::default()
        };
        let term = GoalTerm::new(&[10.0, 0.0, 0.0], &cfg).unwrap();
        let tr = Traj::line(6, 1.0, 0.0);
        // Collision at state 2: states 1, 2 scored (9 + 8), states 3..=5 pay 8 each; min 8.
        let c = term.score(&tr.view(), Some(2));
        assert!(
            (c - (9.0 + 8.0 + 3.0 * 8.0 + 2.0 * 8.0)).abs() < 1e-4,
            "{c}"
        );
    }

    /// With `route` the position part is the route distance: on an empty map it is about
    /// the straight-line cost, behind a wall it is larger, and the stop is unchanged.
    #[test]
    fn route_goal_goes_round_the_map() {
        let cfg = GoalTermConfig {
            route: true,
            ..GoalTermConfig::default()
        };
        let goal = [3.5, 0.5, 0.0];
        let empty = Costmap::empty(0.0, 0.0, 0.05, 80, 60)
            .unwrap()
            .with_outside(crate::world::OutsidePolicy::Free)
            .unwrap();
        let wall: Vec<crate::world::Circle> = (0..40)
            .map(|k| crate::world::Circle {
                x: 2.0,
                y: 0.05 * k as f64,
                r: 0.05,
            })
            .collect();
        let walled = Costmap::from_circles(
            &wall,
            0.0,
            0.0,
            0.05,
            80,
            60,
            &crate::world::InflationParams::default(),
        )
        .unwrap();
        let tr = Traj::line(8, 0.1, 0.5);
        let plain = GoalTerm::new(&goal, &GoalTermConfig::default()).unwrap();
        let open = GoalTerm::on_map(&empty, &goal, &cfg, None).unwrap();
        let round = GoalTerm::on_map(&walled, &goal, &cfg, None).unwrap();
        // A field given from outside replaces the costmap's own.
        let field = Arc::new(RouteField::new(&walled, [goal[0], goal[1]]));
        let given = GoalTerm::on_map(&empty, &goal, &cfg, Some(&field)).unwrap();
        assert_eq!(
            given.evaluate(&tr.view()).cost,
            round.evaluate(&tr.view()).cost
        );
        let (p, o, r) = (
            plain.evaluate(&tr.view()).cost,
            open.evaluate(&tr.view()).cost,
            round.evaluate(&tr.view()).cost,
        );
        assert!(o >= p * 0.98 && o <= p * 1.09, "{o} vs {p}");
        assert!(r > 1.5 * p, "{r} vs {p}");
        let pts: Vec<_> = (0..16).map(|k| (1.0 + 0.25 * k as f32, 0.5, 0.0)).collect();
        let near = Traj::new(&pts);
        // The route goal stops where the straight-line goal does.
        let none = GoalTerm::on_map(&empty, &goal, &GoalTermConfig::default(), None).unwrap();
        assert_eq!(open.event(&near.view()), none.event(&near.view()));
        assert!(open.event(&near.view()).is_some());
        // A route needs the map, and equal x and y weights.
        assert!(GoalTerm::new(&goal, &cfg).is_err());
        let bad = GoalTermConfig {
            weights: GoalWeights {
                x: 1.0,
                y: 2.0,
                heading: 0.0,
            },
            ..cfg
        };
        let e = GoalTerm::on_map(&empty, &goal, &bad, None)
            .unwrap_err()
            .to_string();
        assert!(e.contains("goal.route"), "{e}");
    }

    #[test]
    fn config_errors_name_the_field() {
        let bad = GoalTermConfig {
            weight: -1.0,
            ..GoalTermConfig::default()
        };
        let e = bad.validate("cost[1]").unwrap_err();
        assert!(e.to_string().contains("cost[1].weight"), "{e}");
        let bad = GoalTermConfig {
            tolerance: f64::NAN,
            ..GoalTermConfig::default()
        };
        assert!(bad
            .validate("g")
            .unwrap_err()
            .to_string()
            .contains("g.tolerance"));
        assert!(GoalTerm::new(&[f64::NAN, 0.0, 0.0], &GoalTermConfig::default()).is_err());
    }
}
