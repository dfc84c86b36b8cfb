//! A cost as a list of terms (Nav2's "critics"), with the paper's coupling rules made
//! explicit (see [`CostStack`]).

use super::term::{resolve, Event, Term};
use super::terms::PaperTerm;
use super::{Cost, Eval, PathCost, TrajView};

/// A list of terms scored as one [`Cost`].
///
/// # Semantics
///
/// Each [`Term`] may report the first *event* of a trajectory: a [`Event::Stop`] (the goal
/// term: state `k` is within the goal tolerance) or a [`Event::Collision`] (obstacle,
/// footprint, corridor hard limit: state `k` is lethal). The stack takes the earliest event
/// over all terms; on a tie a stop wins (as in J, where "reached" is tested first).
///
/// * **Stop at `k`**: every term scores the trajectory cut after state `k` (states `0..=k`
///   and the `k` controls leading to them); the result is not a collision.
/// * **Collision at `k`**: every term scores the whole horizon knowing `k`: the lethal terms
///   (obstacle, footprint, corridor) pay their `collision_cost` for every state after `k`,
///   progress terms (goal, reference path) freeze at state `k` (later states repeat its cost),
///   control terms (effort, smoothness) score every control; the result is a collision.
/// * **No event**: every term scores the whole horizon.
///
/// The `paper` term reports J's own outcome as its event but scores with J's own rules
/// inside the (possibly cut) trajectory, whatever the other terms report.
///
/// The total is the sum of the terms' costs (each term carries its own weights), in list
/// order. With the goal and obstacle terms this reproduces the paper's J up to f32 rounding
/// (the sums are accumulated per term instead of per state); the `paper` term wraps
/// [`super::PathCost`] itself and a stack holding only it is bit-identical to it.
///
/// A stack of several terms makes two passes per term (event, then score); a one-term stack
/// calls [`Term::evaluate_alone`] (for `paper`: `PathCost::evaluate` directly).
#[derive(Default)]
pub struct CostStack<'a> {
    terms: Vec<Box<dyn Term + 'a>>,
    /// Set while the stack is exactly one `paper` term: evaluated without indirection.
    paper: Option<PathCost<'a>>,
}

impl std::fmt::Debug for CostStack<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_list()
            .entries(self.terms.iter().map(|t| t.name()))
            .finish()
    }
}

impl<'a> CostStack<'a> {
    /// An empty stack (every trajectory costs 0).
    pub fn new() -> Self {
        Self::default()
    }

    /// The paper's J alone (the default stack), evaluated as `cost.evaluate` itself.
    pub fn paper(term: PaperTerm<'a>) -> Self {
        Self {
            paper: Some(*term.path_cost()),
            terms: vec![Box::new(term)],
        }
    }

    /// Append a term.
    pub fn push(&mut self, term: impl Term + 'a) {
        self.paper = None;
        self.terms.push(Box::new(term));
    }

    /// Append a term (builder form).
    pub fn with(mut self, term: impl Term + 'a) -> Self {
        self.push(term);
        self
    }

    /// The terms' names, in order.
    pub fn names(&self) -> Vec<&'static str> {
        self.terms.iter().map(|t| t.name()).collect()
    }

    /// Number of terms.
    pub fn len(&self) -> usize {
        self.terms.len()
    }

    /// Whether the stack has no term.
    pub fn is_empty(&self) -> bool {
        self.terms.is_empty()
    }

    /// The stack's outcome on `traj`: the earliest event over all terms.
    pub fn event(&self, traj: &TrajView<'_>) -> Option<Event> {
        self.terms
            .iter()
            .fold(None, |acc, t| Event::earliest(acc, t.event(traj)))
    }
}

impl Cost for CostStack<'_> {
    fn lanes(&self) -> Option<PathCost<'_>> {
        self.paper
    }

    #[inline]
    fn evaluate(&self, traj: &TrajView<'_>) -> Eval {
        if let Some(j) = &self.paper {
            return j.evaluate(traj);
        }
        match self.terms.as_slice() {
            [] => Eval::default(),
            [one] => one.evaluate_alone(traj),
            terms => resolve(self.event(traj), traj, |v, c| {
                let mut cost = terms[0].score(v, c);
                for t in &terms[1..] {
                    cost += t.score(v, c);
                }
                cost
            }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cost::term::states_after;

    /// Cost 1 per scored state; an event at a fixed index.
    struct Count(Option<Event>);

    impl Term for Count {
        fn name(&self) -> &'static str {
            "count"
        }
        fn event(&self, _t: &TrajView<'_>) -> Option<Event> {
            self.0
        }
        fn score(&self, t: &TrajView<'_>, c: Option<usize>) -> f32 {
            t.len() as f32 + c.map_or(0.0, |c| 100.0 * c as f32)
        }
    }

    #[test]
    fn earliest_event_wins_and_stop_wins_ties() {
        use Event::*;
        assert_eq!(
            Event::earliest(Some(Stop(3)), Some(Collision(2))),
            Some(Collision(2))
        );
        assert_eq!(
            Event::earliest(Some(Collision(3)), Some(Stop(3))),
            Some(Stop(3))
        );
        assert_eq!(Event::earliest(None, Some(Stop(1))), Some(Stop(1)));
        let z = [0.0f32; 10];
        let v = TrajView::states(&z, &z, &z, &z, &z);
        let s = CostStack::new()
            .with(Count(Some(Stop(4))))
            .with(Count(None))
            .with(Count(Some(Collision(6))));
        assert_eq!(s.names(), ["count", "count", "count"]);
        // Cut after state 4: three terms x 5 states.
        assert_eq!(
            s.evaluate(&v),
            Eval {
                cost: 15.0,
                collided: false
            }
        );
        let s = CostStack::new()
            .with(Count(Some(Stop(7))))
            .with(Count(Some(Collision(2))));
        assert_eq!(
            s.evaluate(&v),
            Eval {
                cost: 420.0,
                collided: true
            }
        );
        assert_eq!(CostStack::new().evaluate(&v), Eval::default());
        assert_eq!(states_after(10, 2, 1), 7.0);
        assert_eq!(states_after(10, 0, 1), 9.0);
        assert_eq!(states_after(10, 9, 1), 0.0);
    }
}
