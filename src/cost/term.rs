//! One term of a [`super::CostStack`]: the [`Term`] trait, the [`Event`]s (goal reached,
//! collision) by which terms agree where a trajectory's scoring stops, and helpers the terms
//! share. Kept apart from the stack so the terms and the stack do not import each other.

use super::{Eval, TrajView};

/// The first event of a trajectory under one term (state indices).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Event {
    /// State `k` reached the goal: it is scored, later states are not.
    Stop(usize),
    /// State `k` collided: later states pay collision costs.
    Collision(usize),
}

impl Event {
    /// The state index of the event.
    #[inline]
    pub fn index(&self) -> usize {
        match *self {
            Event::Stop(k) | Event::Collision(k) => k,
        }
    }

    /// The earlier of two events (a stop wins a tie).
    #[inline]
    pub fn earliest(a: Option<Event>, b: Option<Event>) -> Option<Event> {
        match (a, b) {
            (None, e) | (e, None) => e,
            (Some(a), Some(b)) => Some(match a.index().cmp(&b.index()) {
                std::cmp::Ordering::Less => a,
                std::cmp::Ordering::Greater => b,
                std::cmp::Ordering::Equal if matches!(a, Event::Stop(_)) => a,
                std::cmp::Ordering::Equal => b,
            }),
        }
    }
}

/// One term of a [`CostStack`]. Implementations must be pure and thread-safe, and must not
/// allocate per call.
pub trait Term: Send + Sync {
    /// Short name, e.g. `"goal"` (the config's `kind`).
    fn name(&self) -> &'static str;

    /// The first event of this term on `traj`, if any (default: none).
    fn event(&self, _traj: &TrajView<'_>) -> Option<Event> {
        None
    }

    /// The term's (weighted) cost given the stack's outcome: `traj` is already cut after a
    /// stop state; `collision` is the stack's first colliding state, if any.
    fn score(&self, traj: &TrajView<'_>, collision: Option<usize>) -> f32;

    /// The term alone, as a one-term stack. Override only for a faster equivalent.
    fn evaluate_alone(&self, traj: &TrajView<'_>) -> Eval {
        resolve(self.event(traj), traj, |v, c| self.score(v, c))
    }
}

/// Apply the stack rules for outcome `event`: cut at a stop, flag a collision.
#[inline]
pub(crate) fn resolve(
    event: Option<Event>,
    traj: &TrajView<'_>,
    score: impl FnOnce(&TrajView<'_>, Option<usize>) -> f32,
) -> Eval {
    match event {
        Some(Event::Stop(k)) => Eval {
            cost: score(&traj.truncated(k + 1), None),
            collided: false,
        },
        Some(Event::Collision(k)) => Eval {
            cost: score(traj, Some(k)),
            collided: true,
        },
        None => Eval {
            cost: score(traj, None),
            collided: false,
        },
    }
}

/// The collision rule of the per-state terms: `stage(k)` summed over the scored states
/// `start..` up to and including collision state `collision` (all states without one), then
/// `collision_cost` for every later state (unweighted; the term applies its weight).
#[inline]
pub(crate) fn stage_sum(
    n: usize,
    start: usize,
    collision: Option<usize>,
    collision_cost: f32,
    mut stage: impl FnMut(usize) -> f32,
) -> f32 {
    let end = collision.map_or(n, |c| c + 1).min(n);
    let mut sum = 0.0f32;
    for k in start..end {
        sum += stage(k);
    }
    if let Some(c) = collision {
        sum += states_after(n, c, start) * collision_cost;
    }
    sum
}

/// Number of states after collision state `c` that pay a collision cost, for terms that
/// score from state `start` on, in a trajectory of `n` states.
#[inline]
pub(crate) fn states_after(n: usize, c: usize, start: usize) -> f32 {
    n.saturating_sub((c + 1).max(start)) as f32
}
