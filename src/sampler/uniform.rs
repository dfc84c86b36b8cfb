//! The uniform-random-action baseline: every action with probability 1/A at every step.

use super::{open_loop, Policy, Sampler, Trajectories};
use crate::config::System;
use crate::dynamics::State;
use crate::error::Result;
use rand::Rng;

/// Rolls the true (continuous) dynamics forward with uniformly random actions.
#[derive(Debug, Clone)]
pub struct UniformSampler {
    system: System,
}

impl UniformSampler {
    /// A uniform-action sampler for `system`.
    pub fn new(system: &System) -> Self {
        Self {
            system: system.clone(),
        }
    }
}

impl Sampler for UniformSampler {
    fn name(&self) -> &str {
        "uniform"
    }

    fn sample(&self, n: usize, steps: usize, seed: u64) -> Result<Trajectories> {
        let actions = &self.system.actions;
        open_loop(&self.system, n, steps, seed, &|rng| {
            actions[rng.random_range(0..actions.len())]
        })
    }
}

impl Policy for UniformSampler {
    fn probs(&self, _level: usize, _state: &State, out: &mut [f64]) {
        let p = 1.0 / out.len() as f64;
        out.fill(p);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::resolve;
    use crate::dynamics::Dynamics;

    #[test]
    fn deterministic_and_consistent() {
        let sys = resolve("ks-coarse").unwrap();
        let s = UniformSampler::new(&sys);
        let a = s.sample(3000, 15, 7).unwrap();
        let b = s.sample(3000, 15, 7).unwrap();
        assert_eq!(a, b);
        let c = s.sample(3000, 15, 8).unwrap();
        assert_ne!(a, c);
        // States follow the dynamics under the recorded actions.
        for i in [0, 1500, 2999] {
            let st = a.states_of(i);
            for (t, &u) in a.actions_of(i).iter().enumerate() {
                assert_eq!(sys.model.step(&st[t], u, sys.dt), st[t + 1]);
                assert!(sys.actions.contains(&u));
            }
        }
    }
}
