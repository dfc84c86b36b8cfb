//! `goal`: the weighted goal norm per state, a terminal min-over-t term and the
//! goal-tolerance stop (J's goal part, eqs. 11-13).

use super::{check_length, check_weight};
use crate::cost::term::{states_after, Event, Term};
use crate::cost::{Cost, Eval, GoalCost, GoalWeights, PathCostParams, TrajView};
use crate::dynamics::State;
use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};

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
}

impl Default for GoalTermConfig {
    fn default() -> Self {
        let p = PathCostParams::default();
        Self {
            weight: p.goal_weight,
            weights: p.goal_weights,
            terminal_weight: p.terminal_weight,
            tolerance: p.goal_tolerance,
            heading_tolerance_deg: p.heading_tolerance_deg,
            stop_at_goal: true,
            include_initial: p.include_initial,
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
        Ok(())
    }
}

/// The goal term: `weight * sum_t C_goal(x_t) + terminal_weight * min_t C_goal(x_t)` over the
/// scored states, with `C_goal` the weighted norm of [`GoalCost`]. Event: a stop at the first
/// state within tolerance (if `stop_at_goal`). After a collision at `c` the goal cost freezes:
/// every later state pays `C_goal(x_c)`, and the terminal minimum runs over states up to `c`.
#[derive(Debug, Clone, Copy)]
pub struct GoalTerm {
    goal: GoalCost,
    weight: f32,
    terminal: f32,
    stop: bool,
    start: usize,
}

impl GoalTerm {
    /// The term for `goal` (x, y, heading); errors on invalid config or a non-finite goal.
    pub fn new(goal: &State, cfg: &GoalTermConfig) -> Result<Self> {
        cfg.validate("goal")?;
        let params = PathCostParams {
            goal_weights: cfg.weights,
            goal_tolerance: cfg.tolerance,
            heading_tolerance_deg: cfg.heading_tolerance_deg,
            ..PathCostParams::default()
        };
        Ok(Self {
            goal: GoalCost::new(goal, &params)?,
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
}

impl Term for GoalTerm {
    fn name(&self) -> &'static str {
        "goal"
    }

    fn event(&self, t: &TrajView<'_>) -> Option<Event> {
        if !self.stop {
            return None;
        }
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
            let g = self.goal.eval(t.x[k], t.y[k], t.cos[k], t.sin[k]).0;
            sum += g;
            min = min.min(g);
        }
        if let Some(c) = collision.filter(|&c| c < n) {
            let g = self.goal.eval(t.x[c], t.y[c], t.cos[c], t.sin[c]).0;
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
