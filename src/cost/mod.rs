//! Trajectory costs: a [`Cost`] trait over structure-of-arrays trajectory views, the paper's
//! cost J (eqs. 11-13) as [`PathCost`], small building blocks ([`GoalCost`],
//! [`ObstacleCost`], [`CostSum`]), and costs as lists of terms like Nav2's critics
//! ([`CostStack`] of [`terms`], configured by [`CostConfig`] from `[[cost]]` TOML tables).
//!
//! A cost sees a whole trajectory at once (states 0..=T, state 0 being the current pose), so
//! path-dependent rules such as "after a collision every later stage pays C_collision" fit the
//! same interface as plain stage sums. Evaluation is called once per sampled trajectory; the
//! inner loops are monomorphic f32 code.

mod config;
mod path;
mod polyline;
mod stack;
mod term;
pub mod terms;
#[cfg(test)]
mod tests;

pub use config::{CostConfig, CostPlan, CostTermConfig, MAX_COST_TERMS};
pub use path::{
    GoalCost, GoalWeights, PathConsts, PathCost, PathCostParams, PathLanes, PATH_LANES,
};
pub use polyline::{Polyline, MAX_COORDINATE, MAX_POLYLINE_FILE_BYTES, MAX_POLYLINE_POINTS};
pub use stack::CostStack;
pub use term::{Event, Term};

use crate::world::Costmap;

pub use crate::trajectory::TrajView;

/// The result of scoring one trajectory.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Eval {
    /// Total cost (finite for finite inputs).
    pub cost: f32,
    /// Whether any scored state collided.
    pub collided: bool,
}

/// A trajectory cost. Implementations must be pure (same input, same output) and thread-safe:
/// rollouts call them from rayon workers.
pub trait Cost: Send + Sync {
    /// Score one trajectory.
    fn evaluate(&self, traj: &TrajView<'_>) -> Eval;

    /// The paper's J this cost is exactly, if it is one: the rollout engine then scores its
    /// samples in SIMD lanes fused with the rollout ([`PathCost::lanes_state`]) instead of one
    /// [`Cost::evaluate`] per trajectory. Default `None` (every other cost keeps the scalar
    /// path). An implementation returning `Some(j)` must evaluate exactly as `j` does.
    fn lanes(&self) -> Option<PathCost<'_>> {
        None
    }
}

impl<C: Cost + ?Sized> Cost for &C {
    fn evaluate(&self, traj: &TrajView<'_>) -> Eval {
        (**self).evaluate(traj)
    }

    fn lanes(&self) -> Option<PathCost<'_>> {
        (**self).lanes()
    }
}

impl<C: Cost + ?Sized> Cost for Box<C> {
    fn evaluate(&self, traj: &TrajView<'_>) -> Eval {
        (**self).evaluate(traj)
    }

    fn lanes(&self) -> Option<PathCost<'_>> {
        (**self).lanes()
    }
}

/// Plain sum of costs (collision flags OR-ed), for composing independent terms.
pub struct CostSum<'a> {
    /// The terms, each with a weight.
    pub terms: Vec<(f32, &'a dyn Cost)>,
}

impl Cost for CostSum<'_> {
    fn evaluate(&self, traj: &TrajView<'_>) -> Eval {
        let mut out = Eval::default();
        for (w, c) in &self.terms {
            let e = c.evaluate(traj);
            out.cost += w * e.cost;
            out.collided |= e.collided;
        }
        out
    }
}

/// Stage-wise costmap cost without the collision rule: sum of cell costs over states 1..=T
/// (plus `penalty` per colliding state). Useful as a composable term; the paper's coupled rule
/// is [`PathCost`].
pub struct ObstacleCost<'a> {
    /// The costmap.
    pub costmap: &'a Costmap,
    /// Weight of the cell cost.
    pub weight: f32,
    /// Extra cost per colliding state.
    pub penalty: f32,
}

impl Cost for ObstacleCost<'_> {
    fn evaluate(&self, t: &TrajView<'_>) -> Eval {
        let mut out = Eval::default();
        for k in 1..t.len() {
            let c = self.costmap.cost_at(t.x[k], t.y[k]);
            out.cost += self.weight * c;
            if c >= 1.0 {
                out.collided = true;
                out.cost += self.penalty;
            }
        }
        out
    }
}
