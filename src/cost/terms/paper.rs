//! `paper`: the paper's J ([`PathCost`]) as one term, bit-identical to it.

use crate::cost::term::{Event, Term};
use crate::cost::{Cost, Eval, GoalCost, PathCost, PathCostParams, TrajView};
use crate::dynamics::State;
use crate::error::Result;
use crate::world::Costmap;

/// [`PathCost`] as a stack term. Its event is J's own outcome (the first state that reaches
/// the goal or collides, "reached" tested first), so other terms stop or see the collision
/// where J does; its score is `PathCost::evaluate` on the (possibly cut) trajectory, J's own
/// rules inside, whatever the other terms report.
#[derive(Debug, Clone, Copy)]
pub struct PaperTerm<'a> {
    cost: PathCost<'a>,
    costmap: &'a Costmap,
    goal: GoalCost,
    start: usize,
}

impl<'a> PaperTerm<'a> {
    /// J for reaching `goal` on `costmap` (errors as [`PathCost::new`]).
    pub fn new(costmap: &'a Costmap, goal: &State, params: &PathCostParams) -> Result<Self> {
        let cost = PathCost::new(costmap, goal, params)?;
        Ok(Self {
            cost,
            costmap,
            goal: *cost.goal(),
            start: usize::from(!params.include_initial),
        })
    }

    /// The wrapped cost.
    pub fn path_cost(&self) -> &PathCost<'a> {
        &self.cost
    }
}

impl Term for PaperTerm<'_> {
    fn name(&self) -> &'static str {
        "paper"
    }

    fn event(&self, t: &TrajView<'_>) -> Option<Event> {
        for k in self.start..t.len() {
            if self.goal.eval(t.x[k], t.y[k], t.cos[k], t.sin[k]).1 {
                return Some(Event::Stop(k));
            }
            if self.costmap.collides(t.x[k], t.y[k]) {
                return Some(Event::Collision(k));
            }
        }
        None
    }

    fn score(&self, t: &TrajView<'_>, _collision: Option<usize>) -> f32 {
        self.cost.evaluate(t).cost
    }

    fn evaluate_alone(&self, t: &TrajView<'_>) -> Eval {
        self.cost.evaluate(t)
    }
}

impl Cost for PaperTerm<'_> {
    fn evaluate(&self, t: &TrajView<'_>) -> Eval {
        self.cost.evaluate(t)
    }

    fn lanes(&self) -> Option<PathCost<'_>> {
        Some(self.cost)
    }
}
