//! Batched trajectory sampling with a trained policy.

use super::assign::feature_count;
use super::model::Model;
use super::net::Infer;
use super::train::features;
use crate::config::System;
use crate::dynamics::{Dynamics, Propagator, State};
use crate::error::{Error, Result};
use crate::sampler::{block_rng, Policy, Sampler, Trajectories, BLOCK};
use rand::Rng;
use std::sync::Mutex;

/// Rows per network call (bounds the activations' memory for large N).
const CHUNK: usize = 16_384;

/// Rolls out N trajectories at once: per step, one network call for all N states, a categorical
/// draw per trajectory, and one continuous step of the true dynamics. Any horizon works, including
/// beyond the trained one (the network is simply queried outside its training region).
///
/// Randomness: trajectory `i` draws from stream `i / BLOCK` ([`block_rng`]), step by step, so
/// results depend only on the seed, never on batching. The network itself runs single-threaded
/// on burn's CPU backend.
#[derive(Debug)]
pub struct NeuralSampler {
    model: Model,
    system: System,
    /// The policy's actions (its angles, times the speeds when speed is a control).
    prop: Propagator,
    infer: Mutex<Infer>,
}

impl NeuralSampler {
    /// A sampler for the system the model was trained on.
    pub fn new(model: Model) -> Result<Self> {
        let system = model.build_system()?;
        Ok(Self::build(model, system))
    }

    /// A sampler for `system`, which must have the model's dynamics and time step (its grid
    /// and horizon may differ).
    pub fn for_system(model: Model, system: &System) -> Result<Self> {
        model.check_system(system).map_err(Error::Input)?;
        Ok(Self::build(model, system.clone()))
    }

    fn build(model: Model, system: System) -> Self {
        let infer = Mutex::new(Infer::new(&model.spec(), &model.weights));
        let prop = system.propagator_with(&model.meta.actions);
        Self {
            model,
            system,
            prop,
            infer,
        }
    }

    /// The model.
    pub fn model(&self) -> &Model {
        &self.model
    }

    /// The policy's angles (internal units); [`Policy::probs`] writes one value per action,
    /// and with speed as a control the actions are these angles times the system's speeds.
    pub fn actions(&self) -> &[f64] {
        &self.model.meta.actions
    }

    /// p(u|x) for many states: `states.len() * A` values, row-major.
    pub fn probs_batch(&self, states: &[State]) -> Vec<f32> {
        let dims = self.system.model.dims();
        let infer = self.infer.lock().unwrap_or_else(|e| e.into_inner());
        let mut out = Vec::with_capacity(states.len() * self.model.action_count());
        for chunk in states.chunks(CHUNK) {
            out.extend(infer.probs(&features(chunk, dims), chunk.len()));
        }
        out
    }
}

/// Index of the category that `u` in [0, 1) falls into, under weights `p` (renormalised).
fn categorical(p: &[f32], u: f64) -> Option<usize> {
    // A NaN, an infinite or a negative probability, or an all-zero row, has no distribution to
    // draw from: refuse instead of returning the last action.
    if p.iter().any(|v| !(v.is_finite() && *v >= 0.0)) {
        return None;
    }
    let total: f64 = p.iter().map(|&v| v as f64).sum();
    if !(total > 0.0 && total.is_finite()) {
        return None;
    }
    let mut target = u * total;
    for (i, &v) in p.iter().enumerate() {
        target -= v as f64;
        if target < 0.0 {
            return Some(i);
        }
    }
    p.iter().rposition(|&v| v > 0.0)
}

impl Sampler for NeuralSampler {
    fn name(&self) -> &str {
        "neural"
    }

    fn sample(&self, n: usize, steps: usize, seed: u64) -> Result<Trajectories> {
        if n == 0 {
            return Err(Error::Input("cannot sample zero trajectories".into()));
        }
        debug_assert_eq!(
            feature_count(self.system.model.dims()),
            self.model.meta.inputs
        );
        let prop = &self.prop;
        let (na, d) = (prop.len(), prop.dims());
        crate::limits::trajectories("the number of trajectories", n, steps)?;
        let mut rngs: Vec<_> = (0..n.div_ceil(BLOCK)).map(|b| block_rng(seed, b)).collect();
        let mut out = Trajectories::zeros_dims(n, steps, d);
        let mut cur: Vec<State> = vec![[0.0; 3]; n];
        let w = steps + 1;
        for t in 0..steps {
            let uniform = t == 0 && self.model.meta.uniform_first;
            let probs = if uniform {
                Vec::new()
            } else {
                self.probs_batch(&cur)
            };
            for (i, s) in cur.iter_mut().enumerate() {
                let rng = &mut rngs[i / BLOCK];
                let a = if uniform {
                    rng.random_range(0..na)
                } else {
                    categorical(&probs[i * na..(i + 1) * na], rng.random::<f64>()).ok_or_else(
                        || {
                            Error::Input(format!(
                                "the policy's action probabilities at step {t} are not a \
                                 distribution (non-finite, negative or all zero)"
                            ))
                        },
                    )?
                };
                *s = prop.step(s, a);
                let row = (i * steps + t) * d;
                out.actions[row..row + d].copy_from_slice(prop.control(a));
                out.states[i * w + t + 1] = *s;
            }
        }
        Ok(out)
    }
}

impl Policy for NeuralSampler {
    fn actions(&self) -> Option<&[f64]> {
        Some(&self.model.meta.actions)
    }

    fn probs_batch(&self, level: usize, states: &[State], out: &mut [f64]) {
        if level == 0 && self.model.meta.uniform_first {
            out.fill(1.0 / self.model.action_count() as f64);
            return;
        }
        for (o, v) in out.iter_mut().zip(self.probs_batch(states)) {
            *o = v as f64;
        }
    }

    /// Writes the policy's A probabilities (A = [`NeuralSampler::actions`]`.len()`, which may
    /// differ from the system's level-set action count). At level 0 of a model trained without
    /// L_0 -> L_1 the distribution is uniform, as the sampler draws it.
    fn probs(&self, level: usize, state: &State, out: &mut [f64]) {
        if level == 0 && self.model.meta.uniform_first {
            out.fill(1.0 / out.len() as f64);
            return;
        }
        let p = self.probs_batch(std::slice::from_ref(state));
        for (o, v) in out.iter_mut().zip(p) {
            *o = v as f64;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::categorical;

    #[test]
    fn categorical_bins() {
        let p = [0.25f32, 0.0, 0.5, 0.25];
        assert_eq!(categorical(&p, 0.0), Some(0));
        assert_eq!(categorical(&p, 0.2499), Some(0));
        assert_eq!(categorical(&p, 0.25), Some(2));
        assert_eq!(categorical(&p, 0.74), Some(2));
        assert_eq!(categorical(&p, 0.9999), Some(3));
        // The last positive action, never a zero-probability one, at the top end.
        assert_eq!(categorical(&[0.5, 0.5, 0.0], 1.0), Some(1));
    }

    #[test]
    fn categorical_refuses_what_is_not_a_distribution() {
        for p in [
            [f32::NAN, 0.5, 0.5],
            [0.2, f32::INFINITY, 0.1],
            [0.5, -0.1, 0.6],
            [0.0, 0.0, 0.0],
        ] {
            assert_eq!(categorical(&p, 0.3), None, "{p:?}");
        }
    }
}
