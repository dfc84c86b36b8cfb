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
pub use path::{GoalCost, GoalWeights, PathCost, PathCostParams};
pub use polyline::{Polyline, MAX_COORDINATE, MAX_POLYLINE_FILE_BYTES, MAX_POLYLINE_POINTS};
pub use stack::CostStack;
pub use term::{Event, Term};

use crate::world::Costmap;

/// One trajectory of `T + 1` states in structure-of-arrays form (f32, world frame).
///
/// `cos`/`sin` are the cosine and sine of the heading, precomputed by the rollout so that
/// heading costs need no trigonometry.
#[derive(Debug, Clone, Copy)]
pub struct TrajView<'a> {
    /// x positions (m).
    pub x: &'a [f32],
    /// y positions (m).
    pub y: &'a [f32],
    /// Headings (rad, not wrapped).
    pub th: &'a [f32],
    /// cos(heading).
    pub cos: &'a [f32],
    /// sin(heading).
    pub sin: &'a [f32],
    /// The T controls applied from state t to t + 1, flattened `u[t * dims + d]` (control 0 =
    /// steering angle or turn rate, control 1 = speed where speed is a control). Empty when the
    /// trajectory's controls are not at hand (e.g. bank trajectories); control terms then
    /// score nothing.
    pub u: &'a [f32],
    /// Controls per step (at least 1 whenever `u` is non-empty).
    pub dims: usize,
}

impl<'a> TrajView<'a> {
    /// A view without controls (`u` empty, `dims` 1).
    #[inline]
    pub fn states(
        x: &'a [f32],
        y: &'a [f32],
        th: &'a [f32],
        cos: &'a [f32],
        sin: &'a [f32],
    ) -> Self {
        Self {
            x,
            y,
            th,
            cos,
            sin,
            u: &[],
            dims: 1,
        }
    }

    /// The same trajectory with controls `u` of `dims` per step.
    #[inline]
    pub fn with_controls(self, u: &'a [f32], dims: usize) -> Self {
        Self { u, dims, ..self }
    }

    /// Number of control steps held (`u.len() / dims`, 0 when `dims` is 0).
    #[inline]
    pub fn control_steps(&self) -> usize {
        self.u.len().checked_div(self.dims).unwrap_or(0)
    }

    /// The first `states` states (clamped to `len()`) and the controls leading to them
    /// (`states - 1` steps, as far as `u` holds them).
    #[inline]
    pub fn truncated(&self, states: usize) -> Self {
        let n = states.min(self.len());
        let nu = (n.saturating_sub(1) * self.dims).min(self.u.len());
        Self {
            x: &self.x[..n],
            y: &self.y[..n.min(self.y.len())],
            th: &self.th[..n.min(self.th.len())],
            cos: &self.cos[..n.min(self.cos.len())],
            sin: &self.sin[..n.min(self.sin.len())],
            u: &self.u[..nu],
            dims: self.dims,
        }
    }

    /// Number of states (T + 1).
    #[inline]
    pub fn len(&self) -> usize {
        self.x.len()
    }

    /// Whether the view holds no state.
    #[inline]
    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }
}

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
}

impl<C: Cost + ?Sized> Cost for &C {
    fn evaluate(&self, traj: &TrajView<'_>) -> Eval {
        (**self).evaluate(traj)
    }
}

impl<C: Cost + ?Sized> Cost for Box<C> {
    fn evaluate(&self, traj: &TrajView<'_>) -> Eval {
        (**self).evaluate(traj)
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
