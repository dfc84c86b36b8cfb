//! Kinematic single-track ("bicycle") model of the paper, eq. (1).

use super::{Dynamics, State};

/// Constant-speed kinematic bicycle: explicit Euler, position advanced with the *old* heading,
/// then `psi += v / L * tan(delta) * dt`. The action is the steering angle `delta` in radians.
#[derive(Debug, Clone, PartialEq)]
pub struct KinematicBicycle {
    /// Forward speed in m/s (paper: 1.0).
    pub speed: f64,
    /// Wheelbase in m (paper: 0.324, F1Tenth).
    pub wheelbase: f64,
}

impl KinematicBicycle {
    /// A bicycle with the given speed (m/s) and wheelbase (m).
    pub fn new(speed: f64, wheelbase: f64) -> Self {
        Self { speed, wheelbase }
    }
}

impl Dynamics for KinematicBicycle {
    fn dims(&self) -> usize {
        3
    }

    #[inline]
    fn step(&self, s: &State, delta: f64, dt: f64) -> State {
        let (sin, cos) = s[2].sin_cos();
        [
            s[0] + self.speed * cos * dt,
            s[1] + self.speed * sin * dt,
            s[2] + self.speed / self.wheelbase * delta.tan() * dt,
        ]
    }

    fn step_all(&self, s: &State, actions: &[f64], dt: f64, out: &mut [State]) {
        // Position does not depend on the action: one sin_cos serves every action.
        let (sin, cos) = s[2].sin_cos();
        let x = s[0] + self.speed * cos * dt;
        let y = s[1] + self.speed * sin * dt;
        let k = self.speed / self.wheelbase * dt;
        for (o, &delta) in out.iter_mut().zip(actions) {
            *o = [x, y, s[2] + k * delta.tan()];
        }
    }
}
