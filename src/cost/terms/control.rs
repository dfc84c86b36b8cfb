//! `effort` and `smoothness`: quadratic costs on the controls carried by the view.

use super::{check_weight, weight_ok};
use crate::cost::term::Term;
use crate::cost::{Cost, Eval, TrajView};
use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};

/// Most control dimensions a control term may weight.
pub const MAX_CONTROL_DIMS: usize = 8;

/// TOML of an `effort` or `smoothness` term: one weight per control dimension
/// (`weights[0]`: steering angle or turn rate, `weights[1]`: speed where it is a control).
/// Dimensions beyond the list are not scored.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ControlTermConfig {
    /// Weight per control dimension (1 to 8 entries, each finite and >= 0).
    pub weights: Vec<f64>,
}

impl Default for ControlTermConfig {
    fn default() -> Self {
        Self { weights: vec![1.0] }
    }
}

impl ControlTermConfig {
    /// Check the weights; `field` prefixes the names in errors.
    pub fn validate(&self, field: &str) -> Result<()> {
        if !(1..=MAX_CONTROL_DIMS).contains(&self.weights.len()) {
            return Err(Error::config(
                format!("{field}.weights"),
                format!("needs 1 to {MAX_CONTROL_DIMS} entries"),
            ));
        }
        for (d, &w) in self.weights.iter().enumerate() {
            if !weight_ok(w) {
                return check_weight(field, &format!("weights[{d}]"), w);
            }
        }
        Ok(())
    }

    fn array(&self, field: &str) -> Result<([f32; MAX_CONTROL_DIMS], usize)> {
        self.validate(field)?;
        let mut w = [0.0f32; MAX_CONTROL_DIMS];
        for (o, &v) in w.iter_mut().zip(&self.weights) {
            *o = v as f32;
        }
        Ok((w, self.weights.len()))
    }
}

/// Control effort: `sum_t sum_d weights[d] * u[t, d]^2` over the view's controls (those
/// leading to the scored states; none when the view carries no controls). No event; a
/// collision changes nothing.
#[derive(Debug, Clone, Copy)]
pub struct EffortTerm {
    w: [f32; MAX_CONTROL_DIMS],
    n: usize,
}

impl EffortTerm {
    /// The term; errors on invalid weights.
    pub fn new(cfg: &ControlTermConfig) -> Result<Self> {
        let (w, n) = cfg.array("effort")?;
        Ok(Self { w, n })
    }
}

impl Term for EffortTerm {
    fn name(&self) -> &'static str {
        "effort"
    }

    fn score(&self, t: &TrajView<'_>, _collision: Option<usize>) -> f32 {
        let steps = t.control_steps();
        let dims = t.dims;
        let mut sum = 0.0f32;
        for d in 0..dims.min(self.n) {
            let mut s = 0.0f32;
            for k in 0..steps {
                let u = t.u[k * dims + d];
                s += u * u;
            }
            sum += self.w[d] * s;
        }
        sum
    }
}

impl Cost for EffortTerm {
    fn evaluate(&self, t: &TrajView<'_>) -> Eval {
        self.evaluate_alone(t)
    }
}

/// Control smoothness: `sum_{t >= 1} sum_d weights[d] * (u[t, d] - u[t - 1, d])^2` over the
/// view's controls (the change from the previously applied command is not in the view). No
/// event; a collision changes nothing.
#[derive(Debug, Clone, Copy)]
pub struct SmoothnessTerm {
    w: [f32; MAX_CONTROL_DIMS],
    n: usize,
}

impl SmoothnessTerm {
    /// The term; errors on invalid weights.
    pub fn new(cfg: &ControlTermConfig) -> Result<Self> {
        let (w, n) = cfg.array("smoothness")?;
        Ok(Self { w, n })
    }
}

impl Term for SmoothnessTerm {
    fn name(&self) -> &'static str {
        "smoothness"
    }

    fn score(&self, t: &TrajView<'_>, _collision: Option<usize>) -> f32 {
        let steps = t.control_steps();
        let dims = t.dims;
        let mut sum = 0.0f32;
        for d in 0..dims.min(self.n) {
            let mut s = 0.0f32;
            for k in 1..steps {
                let du = t.u[k * dims + d] - t.u[(k - 1) * dims + d];
                s += du * du;
            }
            sum += self.w[d] * s;
        }
        sum
    }
}

impl Cost for SmoothnessTerm {
    fn evaluate(&self, t: &TrajView<'_>) -> Eval {
        self.evaluate_alone(t)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cost::terms::test_util::Traj;

    fn cfg(w: &[f64]) -> ControlTermConfig {
        ControlTermConfig {
            weights: w.to_vec(),
        }
    }

    #[test]
    fn effort_and_smoothness_of_known_controls() {
        // Three steps of (steer, speed): (0.1, 1), (0.3, 1), (-0.2, 2).
        let tr = Traj::line(4, 0.1, 0.0).controls(vec![0.1, 1.0, 0.3, 1.0, -0.2, 2.0], 2);
        let e = EffortTerm::new(&cfg(&[10.0, 0.5])).unwrap();
        let want = 10.0 * (0.01 + 0.09 + 0.04) + 0.5 * (1.0 + 1.0 + 4.0);
        assert!((e.evaluate(&tr.view()).cost - want).abs() < 1e-5);
        let s = SmoothnessTerm::new(&cfg(&[10.0, 0.5])).unwrap();
        let want = 10.0 * (0.04 + 0.25) + 0.5 * 1.0;
        assert!((s.evaluate(&tr.view()).cost - want).abs() < 1e-5);
        // Steering only: the speed dimension is not scored.
        let want = 10.0 * (0.04 + 0.25);
        assert!(
            (SmoothnessTerm::new(&cfg(&[10.0]))
                .unwrap()
                .evaluate(&tr.view())
                .cost
                - want)
                .abs()
                < 1e-5
        );
        // Cut after state 2: the two controls leading to states 1 and 2.
        let cut = tr.view().truncated(3);
        let want = 10.0 * (0.01 + 0.09) + 0.5 * 2.0;
        assert!((e.score(&cut, None) - want).abs() < 1e-5);
        // No controls: nothing to score.
        let bare = Traj::line(4, 0.1, 0.0);
        assert_eq!(e.evaluate(&bare.view()), Eval::default());
        assert_eq!(s.evaluate(&bare.view()), Eval::default());
        let zero = Traj::line(4, 0.1, 0.0).controls(vec![1.0; 6], 0);
        assert_eq!(e.evaluate(&zero.view()), Eval::default());
    }

    #[test]
    fn weight_errors() {
        let e = EffortTerm::new(&cfg(&[])).unwrap_err();
        assert!(e.to_string().contains("effort.weights"), "{e}");
        let e = SmoothnessTerm::new(&cfg(&[1.0, -2.0])).unwrap_err();
        assert!(e.to_string().contains("smoothness.weights[1]"), "{e}");
        assert!(EffortTerm::new(&cfg(&[f64::NAN])).is_err());
        assert!(EffortTerm::new(&cfg(&[1.0; 9])).is_err());
    }
}
