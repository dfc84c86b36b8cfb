//! The vehicle every controller rolls out and the simulator drives: one definition of the
//! motion model and its control bounds, built from a system config's `[dynamics]` and
//! `[actions]` sections (see [`crate::config::SystemConfig::vehicle`]).
//!
//! Controls are vectors of [`Vehicle::dims`] entries in a fixed order: entry 0 is the angular
//! control (steering angle in rad for the bicycle, turn rate in rad/s for Dubins and the
//! unicycle), entry 1, when present, the signed forward speed in m/s (negative = reverse).
//! Constant-speed models (the paper's bicycle, Dubins) have one control.

use super::State;
use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};

/// Largest magnitude of a vehicle parameter (wheelbase in m, speeds in m/s, turn rates in
/// rad/s) accepted by [`Vehicle::validate`].
pub const MAX_PHYSICAL: f64 = 1e6;
/// Most control entries any vehicle has.
pub const MAX_CONTROLS: usize = 2;

/// A car-like motion model with its control bounds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "model", rename_all = "snake_case")]
pub enum Vehicle {
    /// The paper's kinematic bicycle at constant speed (eq. 1): control = steering angle.
    /// Euler step with the position advanced along the *old* heading.
    Bicycle {
        /// Forward speed (m/s).
        speed: f64,
        /// Wheelbase (m).
        wheelbase: f64,
        /// Steering limit (rad); steering is clamped to `[-max_steer, max_steer]`.
        max_steer: f64,
    },
    /// Kinematic bicycle with speed as a second control: `(steering, speed)`; negative speeds
    /// drive in reverse.
    BicycleSpeed {
        /// Wheelbase (m).
        wheelbase: f64,
        /// Steering limit (rad).
        max_steer: f64,
        /// Slowest speed (m/s, negative for reverse).
        min_speed: f64,
        /// Fastest speed (m/s).
        max_speed: f64,
    },
    /// Differential drive: `(turn rate, speed)`; turns on the spot at speed 0.
    Unicycle {
        /// Largest turn rate magnitude (rad/s).
        max_turn_rate: f64,
        /// Slowest speed (m/s, negative for reverse).
        min_speed: f64,
        /// Fastest speed (m/s).
        max_speed: f64,
    },
    /// Dubins car at constant speed: control = turn rate; the heading is updated first.
    Dubins {
        /// Forward speed (m/s).
        speed: f64,
        /// Largest turn rate magnitude (rad/s).
        max_turn_rate: f64,
    },
}

impl Vehicle {
    /// The paper's F1Tenth car: 1 m/s, wheelbase 0.324 m, +-30 degrees.
    pub fn paper() -> Self {
        Vehicle::Bicycle {
            speed: 1.0,
            wheelbase: 0.324,
            max_steer: 30f64.to_radians(),
        }
    }

    /// Short name (`bicycle`, `bicycle_speed`, `unicycle`, `dubins`).
    pub fn name(&self) -> &'static str {
        match self {
            Vehicle::Bicycle { .. } => "bicycle",
            Vehicle::BicycleSpeed { .. } => "bicycle_speed",
            Vehicle::Unicycle { .. } => "unicycle",
            Vehicle::Dubins { .. } => "dubins",
        }
    }

    /// Number of control entries (1 or 2).
    pub fn dims(&self) -> usize {
        match self {
            Vehicle::Bicycle { .. } | Vehicle::Dubins { .. } => 1,
            Vehicle::BicycleSpeed { .. } | Vehicle::Unicycle { .. } => 2,
        }
    }

    /// Lower and upper bound of each control entry (unused entries are 0).
    pub fn bounds(&self) -> ([f64; MAX_CONTROLS], [f64; MAX_CONTROLS]) {
        match *self {
            Vehicle::Bicycle { max_steer, .. } => ([-max_steer, 0.0], [max_steer, 0.0]),
            Vehicle::BicycleSpeed {
                max_steer,
                min_speed,
                max_speed,
                ..
            } => ([-max_steer, min_speed], [max_steer, max_speed]),
            Vehicle::Unicycle {
                max_turn_rate,
                min_speed,
                max_speed,
            } => ([-max_turn_rate, min_speed], [max_turn_rate, max_speed]),
            Vehicle::Dubins { max_turn_rate, .. } => ([-max_turn_rate, 0.0], [max_turn_rate, 0.0]),
        }
    }

    /// The largest speed magnitude the vehicle can reach (m/s).
    pub fn max_abs_speed(&self) -> f64 {
        match *self {
            Vehicle::Bicycle { speed, .. } | Vehicle::Dubins { speed, .. } => speed.abs(),
            Vehicle::BicycleSpeed {
                min_speed,
                max_speed,
                ..
            }
            | Vehicle::Unicycle {
                min_speed,
                max_speed,
                ..
            } => min_speed.abs().max(max_speed.abs()),
        }
    }

    /// Whether some admissible speed is negative (the vehicle can reverse).
    pub fn can_reverse(&self) -> bool {
        self.bounds().0[1] < 0.0 && self.dims() == 2
    }

    /// Clamp `u` (at least [`Vehicle::dims`] entries) to the bounds in place.
    pub fn clamp(&self, u: &mut [f64]) {
        let (lo, hi) = self.bounds();
        for (d, v) in u.iter_mut().take(self.dims()).enumerate() {
            *v = v.clamp(lo[d], hi[d]);
        }
    }

    /// Forward speed under control `u` (the fixed speed of constant-speed models).
    pub fn speed_of(&self, u: &[f64]) -> f64 {
        match *self {
            Vehicle::Bicycle { speed, .. } | Vehicle::Dubins { speed, .. } => speed,
            _ => u[1],
        }
    }

    /// One explicit-Euler step of length `dt` under control `u` (clamped to the bounds first),
    /// in f64: the simulator's plant and the reference of the f32 rollout engine.
    pub fn step(&self, s: &State, u: &[f64], dt: f64) -> State {
        let mut c = [0.0; MAX_CONTROLS];
        c[..self.dims()].copy_from_slice(&u[..self.dims()]);
        self.clamp(&mut c);
        match *self {
            Vehicle::Bicycle {
                speed, wheelbase, ..
            } => bicycle_step(s, c[0], speed, wheelbase, dt),
            Vehicle::BicycleSpeed { wheelbase, .. } => bicycle_step(s, c[0], c[1], wheelbase, dt),
            Vehicle::Unicycle { .. } => {
                let (sin, cos) = s[2].sin_cos();
                [
                    s[0] + c[1] * cos * dt,
                    s[1] + c[1] * sin * dt,
                    s[2] + c[0] * dt,
                ]
            }
            Vehicle::Dubins { speed, .. } => {
                let th = s[2] + c[0] * dt;
                [
                    s[0] + speed * th.cos() * dt,
                    s[1] + speed * th.sin() * dt,
                    th,
                ]
            }
        }
    }

    /// Largest heading change in one step of `dt` over the admissible controls (rad).
    pub fn max_heading_step(&self, dt: f64) -> f64 {
        match *self {
            Vehicle::Bicycle {
                speed,
                wheelbase,
                max_steer,
            } => speed.abs() * dt / wheelbase * max_steer.tan(),
            Vehicle::BicycleSpeed {
                wheelbase,
                max_steer,
                ..
            } => self.max_abs_speed() * dt / wheelbase * max_steer.tan(),
            Vehicle::Unicycle { max_turn_rate, .. } | Vehicle::Dubins { max_turn_rate, .. } => {
                max_turn_rate * dt
            }
        }
    }

    /// Check every parameter: finite, positive lengths, steering within +-86 degrees, a
    /// non-empty speed range, and at most pi/2 of heading change per step of `dt` (the range
    /// where the rollout engine's polynomial sin/cos is exact to f32 precision).
    pub fn validate(&self, dt: f64) -> Result<()> {
        // Lengths (m), speeds (m/s) and rates (rad/s) above 1e6 are typos, and the f32
        // rollout would lose them to overflow or rounding.
        let check = |name: &str, v: f64, positive: bool| -> Result<()> {
            if !v.is_finite() || (positive && v <= 0.0) || v.abs() > MAX_PHYSICAL {
                return Err(Error::config(
                    name,
                    format!(
                        "must be finite{} with magnitude at most {MAX_PHYSICAL:e}, got {v}",
                        if positive { " and > 0" } else { "" }
                    ),
                ));
            }
            Ok(())
        };
        match *self {
            Vehicle::Bicycle {
                speed,
                wheelbase,
                max_steer,
            } => {
                check("dynamics.speed", speed, true)?;
                check("dynamics.wheelbase", wheelbase, true)?;
                check("actions.max", max_steer, true)?;
            }
            Vehicle::BicycleSpeed {
                wheelbase,
                max_steer,
                min_speed,
                max_speed,
            } => {
                check("dynamics.wheelbase", wheelbase, true)?;
                check("actions.max", max_steer, true)?;
                check("actions.speeds", min_speed, false)?;
                check("actions.speeds", max_speed, false)?;
            }
            Vehicle::Unicycle {
                max_turn_rate,
                min_speed,
                max_speed,
            } => {
                check("actions.max", max_turn_rate, true)?;
                check("actions.speeds", min_speed, false)?;
                check("actions.speeds", max_speed, false)?;
            }
            Vehicle::Dubins {
                speed,
                max_turn_rate,
            } => {
                check("dynamics.speed", speed, true)?;
                check("actions.max", max_turn_rate, true)?;
            }
        }
        if let Vehicle::Bicycle { max_steer, .. } | Vehicle::BicycleSpeed { max_steer, .. } = *self
        {
            if max_steer >= 1.5 {
                return Err(Error::config(
                    "actions.max",
                    "steering limit must be below 86 degrees",
                ));
            }
        }
        if self.dims() == 2 {
            let (lo, hi) = self.bounds();
            if lo[1] > hi[1] {
                return Err(Error::config(
                    "actions.speeds",
                    "the slowest speed exceeds the fastest",
                ));
            }
            if lo[1] == 0.0 && hi[1] == 0.0 {
                return Err(Error::config(
                    "actions.speeds",
                    "at least one speed must be non-zero",
                ));
            }
        }
        if !(dt.is_finite() && dt > 0.0) {
            return Err(Error::config("time.dt", format!("must be > 0, got {dt}")));
        }
        if self.max_heading_step(dt) > std::f64::consts::FRAC_PI_2 {
            return Err(Error::config(
                "time.dt",
                format!(
                    "the {} vehicle turns more than pi/2 in one step of {dt} s; shorten dt or the \
                     steering / turn-rate limit",
                    self.name()
                ),
            ));
        }
        Ok(())
    }

    /// One line naming the model and its parameters, for error messages.
    pub fn describe(&self) -> String {
        match *self {
            Vehicle::Bicycle {
                speed,
                wheelbase,
                max_steer,
            } => format!(
                "bicycle (speed {speed} m/s, wheelbase {wheelbase} m, steering +-{:.4} deg)",
                max_steer.to_degrees()
            ),
            Vehicle::BicycleSpeed {
                wheelbase,
                max_steer,
                min_speed,
                max_speed,
            } => format!(
                "bicycle with speed control (wheelbase {wheelbase} m, steering +-{:.4} deg, \
                 speeds {min_speed}..{max_speed} m/s)",
                max_steer.to_degrees()
            ),
            Vehicle::Unicycle {
                max_turn_rate,
                min_speed,
                max_speed,
            } => format!(
                "unicycle (turn rate +-{:.4} deg/s, speeds {min_speed}..{max_speed} m/s)",
                max_turn_rate.to_degrees()
            ),
            Vehicle::Dubins {
                speed,
                max_turn_rate,
            } => format!(
                "dubins (speed {speed} m/s, turn rate +-{:.4} deg/s)",
                max_turn_rate.to_degrees()
            ),
        }
    }

    /// Whether two vehicles are the same up to float noise (relative 1e-9), so a bank made
    /// from a config read back from text still matches.
    pub fn same_as(&self, other: &Vehicle) -> bool {
        if std::mem::discriminant(self) != std::mem::discriminant(other) {
            return false;
        }
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-9 * a.abs().max(b.abs()).max(1.0);
        let (la, ha) = self.bounds();
        let (lb, hb) = other.bounds();
        let params = |v: &Vehicle| match *v {
            Vehicle::Bicycle {
                speed, wheelbase, ..
            } => [speed, wheelbase],
            Vehicle::BicycleSpeed { wheelbase, .. } => [0.0, wheelbase],
            Vehicle::Dubins { speed, .. } => [speed, 0.0],
            Vehicle::Unicycle { .. } => [0.0, 0.0],
        };
        let (pa, pb) = (params(self), params(other));
        (0..MAX_CONTROLS).all(|d| close(la[d], lb[d]) && close(ha[d], hb[d]))
            && (0..2).all(|i| close(pa[i], pb[i]))
    }
}

/// The bicycle step in exactly the operation order of [`crate::dynamics::KinematicBicycle`],
/// so the simulator's plant is bit-identical to the level-set model.
#[inline]
fn bicycle_step(s: &State, delta: f64, v: f64, wheelbase: f64, dt: f64) -> State {
    let (sin, cos) = s[2].sin_cos();
    [
        s[0] + v * cos * dt,
        s[1] + v * sin * dt,
        s[2] + v / wheelbase * delta.tan() * dt,
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dynamics::{Dynamics, KinematicBicycle};

    #[test]
    fn paper_bicycle_matches_the_level_set_model() {
        let v = Vehicle::paper();
        let m = KinematicBicycle::new(1.0, 0.324);
        let s = [0.3, -0.2, 1.1];
        for d in [-0.5, -0.1, 0.0, 0.3, 0.52] {
            assert_eq!(v.step(&s, &[d], 0.2), m.step(&s, d, 0.2));
        }
    }

    #[test]
    fn reverse_and_turn_on_the_spot() {
        let b = Vehicle::BicycleSpeed {
            wheelbase: 0.5,
            max_steer: 0.4,
            min_speed: -1.0,
            max_speed: 2.0,
        };
        let s = b.step(&[0.0, 0.0, 0.0], &[0.0, -1.0], 0.1);
        assert!((s[0] + 0.1).abs() < 1e-12 && s[1] == 0.0);
        assert!(b.can_reverse());
        let u = Vehicle::Unicycle {
            max_turn_rate: 1.0,
            min_speed: 0.0,
            max_speed: 1.0,
        };
        let s = u.step(&[1.0, 2.0, 0.5], &[5.0, 0.0], 0.1);
        assert_eq!([s[0], s[1]], [1.0, 2.0]);
        assert!(
            (s[2] - 0.6).abs() < 1e-12,
            "turn rate is clamped to 1 rad/s"
        );
        assert!(!u.can_reverse());
    }

    #[test]
    fn validation_names_the_field() {
        let v = Vehicle::Bicycle {
            speed: 20.0,
            wheelbase: 0.324,
            max_steer: 0.5,
        };
        let e = v.validate(0.2).unwrap_err();
        assert!(
            matches!(e, Error::Config { ref field, .. } if field == "time.dt"),
            "{e}"
        );
        let v = Vehicle::Unicycle {
            max_turn_rate: 1.0,
            min_speed: 1.0,
            max_speed: -1.0,
        };
        assert!(v.validate(0.1).is_err());
        assert!(Vehicle::paper().validate(0.2).is_ok());
    }

    proptest::proptest! {
        /// Any control, in bounds or not, gives a finite next state whose heading moved by at
        /// most the vehicle's largest per-step change, and whose position moved by at most
        /// the top speed times dt.
        #[test]
        fn steps_respect_the_bounds(
            x in -50.0f64..50.0, y in -50.0f64..50.0, th in -7.0f64..7.0,
            u0 in -10.0f64..10.0, u1 in -10.0f64..10.0, which in 0usize..4,
        ) {
            let v = [
                Vehicle::paper(),
                Vehicle::BicycleSpeed { wheelbase: 0.5, max_steer: 0.45, min_speed: -1.0, max_speed: 2.0 },
                Vehicle::Unicycle { max_turn_rate: 1.5, min_speed: -0.5, max_speed: 1.0 },
                Vehicle::Dubins { speed: 1.0, max_turn_rate: 1.0 },
            ][which];
            let dt = 0.2;
            let s = v.step(&[x, y, th], &[u0, u1], dt);
            proptest::prop_assert!(s.iter().all(|c| c.is_finite()));
            proptest::prop_assert!((s[2] - th).abs() <= v.max_heading_step(dt) + 1e-12);
            let moved = (s[0] - x).hypot(s[1] - y);
            proptest::prop_assert!(moved <= v.max_abs_speed() * dt + 1e-12);
            let mut c = [u0, u1];
            v.clamp(&mut c);
            let (lo, hi) = v.bounds();
            for d in 0..v.dims() {
                proptest::prop_assert!(lo[d] <= c[d] && c[d] <= hi[d]);
            }
        }
    }

    #[test]
    fn same_as_tolerates_rounding_only() {
        let a = Vehicle::paper();
        let b = Vehicle::Bicycle {
            speed: 1.0 + 1e-12,
            wheelbase: 0.324,
            max_steer: 30f64.to_radians(),
        };
        assert!(a.same_as(&b));
        let c = Vehicle::Bicycle {
            speed: 2.0,
            wheelbase: 0.324,
            max_steer: 30f64.to_radians(),
        };
        assert!(!a.same_as(&c));
    }
}
