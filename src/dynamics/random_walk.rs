//! 2-D random walk: a test system whose level sets and uniform distributions are known exactly.

use super::{Dynamics, State};

/// `x += v * dt`, `y += u * dt`: constant progress in x, the action is the y velocity.
/// With 101 actions in [-1, 1], dt = 1 and a 0.02 grid, `|L_t| = 100 t + 1` exactly.
#[derive(Debug, Clone, PartialEq)]
pub struct RandomWalk {
    /// Constant x velocity.
    pub speed: f64,
}

impl RandomWalk {
    /// A random walk advancing `speed` per unit time in x.
    pub fn new(speed: f64) -> Self {
        Self { speed }
    }
}

impl Dynamics for RandomWalk {
    fn dims(&self) -> usize {
        2
    }

    #[inline]
    fn step(&self, s: &State, u: f64, dt: f64) -> State {
        [s[0] + self.speed * dt, s[1] + u * dt, 0.0]
    }

    fn transform(&self, pose: &State, local: &State) -> State {
        [pose[0] + local[0], pose[1] + local[1], 0.0]
    }
}
