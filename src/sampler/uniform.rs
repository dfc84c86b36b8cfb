//! The uniform-random-action baseline: every action with probability 1/A at every step.

use super::{open_loop, open_loop_with, Policy, Sampler, Trajectories};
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
        if !self.system.speeds.is_empty() {
            return self.sample_controls(n, steps, seed);
        }
        let actions = &self.system.actions;
        open_loop(&self.system, n, steps, seed, &|rng| {
            actions[rng.random_range(0..actions.len())]
        })
    }
}

impl UniformSampler {
    /// Vehicles with speed as a control: every (angle, speed) pair of the product action set
    /// with probability 1/A, rolled through [`crate::dynamics::Vehicle::step`]. Blocks of
    /// [`super::BLOCK`] trajectories have their own seeded stream, as [`open_loop`].
    fn sample_controls(&self, n: usize, steps: usize, seed: u64) -> Result<Trajectories> {
        let vehicle = self.system.require_vehicle()?;
        let (dims, set) = self.system.control_set();
        let count = set.len() / dims;
        let dt = self.system.dt;
        open_loop_with(n, steps, dims, seed, |rng, s, u| {
            let a = rng.random_range(0..count);
            u.copy_from_slice(&set[a * dims..(a + 1) * dims]);
            vehicle.step(s, u, dt)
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

    #[test]
    fn speed_controls_come_from_the_product_set() {
        for name in ["ks-speed", "diff-drive"] {
            let sys = resolve(name).unwrap();
            let v = sys.require_vehicle().unwrap();
            let a = UniformSampler::new(&sys).sample(2000, 10, 3).unwrap();
            assert_eq!(a, UniformSampler::new(&sys).sample(2000, 10, 3).unwrap());
            assert_eq!(a.dims, 2);
            let mut reversed = 0;
            for i in 0..a.n {
                let st = a.states_of(i);
                for (t, u) in a.actions_of(i).chunks(2).enumerate() {
                    assert_eq!(v.step(&st[t], u, sys.dt), st[t + 1]);
                    assert!(sys.actions.contains(&u[0]) && sys.speeds.contains(&u[1]));
                    reversed += usize::from(u[1] < 0.0);
                }
            }
            assert!(reversed > 0, "{name}: reverse speeds are drawn");
        }
    }
}
