//! The uniform-random-action baseline: every action with probability 1/A at every step.

use super::{block_rng, Policy, Sampler, Trajectories, BLOCK};
use crate::config::System;
use crate::dynamics::{Dynamics, State};
use crate::error::{Error, Result};
use rand::Rng;
use rayon::prelude::*;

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
        if n == 0 {
            return Err(Error::Input("cannot sample zero trajectories".into()));
        }
        let sys = &self.system;
        let na = sys.actions.len();
        let mut out = Trajectories::zeros(n, steps);
        let w = steps + 1;
        out.states
            .par_chunks_mut(BLOCK * w)
            .zip(out.actions.par_chunks_mut((BLOCK * steps).max(1)))
            .enumerate()
            .for_each(|(b, (states, actions))| {
                let mut rng = block_rng(seed, b);
                for (i, traj) in states.chunks_mut(w).enumerate() {
                    let mut s: State = [0.0; 3];
                    traj[0] = s;
                    for t in 0..steps {
                        let u = sys.actions[rng.random_range(0..na)];
                        s = sys.model.step(&s, u, sys.dt);
                        traj[t + 1] = s;
                        actions[i * steps + t] = u;
                    }
                }
            });
        Ok(out)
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
