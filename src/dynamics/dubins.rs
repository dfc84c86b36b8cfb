//! Dubins car, the system of the original (flow-network) C-Uniform paper.

use super::{Dynamics, State};

/// Constant-speed Dubins car: the heading is updated first (`theta += u * dt`) and the position
/// then advances along the *new* heading. The action `u` is a turn rate in rad/s.
#[derive(Debug, Clone, PartialEq)]
pub struct Dubins {
    /// Forward speed in m/s (original default: 1.0).
    pub speed: f64,
}

impl Dubins {
    /// A Dubins car with the given speed (m/s).
    pub fn new(speed: f64) -> Self {
        Self { speed }
    }
}

impl Dynamics for Dubins {
    fn dims(&self) -> usize {
        3
    }

    #[inline]
    fn step(&self, s: &State, u: f64, dt: f64) -> State {
        let th = s[2] + u * dt;
        let (sin, cos) = th.sin_cos();
        [
            s[0] + self.speed * cos * dt,
            s[1] + self.speed * sin * dt,
            th,
        ]
    }
}
