//! MPPI-style open-loop samplers for comparisons (the paper's Fig. 1): a zero nominal plus
//! per-step steering noise, Gaussian (MPPI) or normal x log-normal (log-MPPI), clamped to the
//! steering limit and rolled out with the true dynamics.

use super::noise::Noise;
use super::{open_loop, Sampler, Trajectories};
use crate::config::System;
use crate::error::{Error, Result};

/// Samples `u_t = clamp(0 + noise)` independently at every step.
#[derive(Debug, Clone)]
pub struct NoiseSampler {
    system: System,
    noise: Noise,
    name: String,
    max_steer: f64,
}

impl NoiseSampler {
    /// A sampler for `system` with `noise`, clamped to the system's action range; `name`
    /// labels it in reports (e.g. `mppi(0.10)`).
    pub fn new(system: &System, noise: Noise, name: &str) -> Result<Self> {
        let max_steer = system.actions.iter().fold(0.0f64, |m, a| m.max(a.abs()));
        if max_steer <= 0.0 {
            return Err(Error::Input(
                "noise sampler needs a non-zero action range".into(),
            ));
        }
        Ok(Self {
            system: system.clone(),
            noise,
            name: name.to_string(),
            max_steer,
        })
    }
}

impl Sampler for NoiseSampler {
    fn name(&self) -> &str {
        &self.name
    }

    fn sample(&self, n: usize, steps: usize, seed: u64) -> Result<Trajectories> {
        open_loop(&self.system, n, steps, seed, &|rng| {
            (self.noise.sample(rng) as f64).clamp(-self.max_steer, self.max_steer)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::resolve;

    #[test]
    fn gaussian_samples_respect_bounds_and_seed() {
        let sys = resolve("ks-coarse").unwrap();
        let s = NoiseSampler::new(&sys, Noise::gaussian(1.0), "wide").unwrap();
        let a = s.sample(2000, 15, 4).unwrap();
        assert_eq!(a, s.sample(2000, 15, 4).unwrap());
        let lim = 30f64.to_radians() + 1e-12;
        assert!(a.actions.iter().all(|u| u.abs() <= lim));
        assert!(a.states.iter().flatten().all(|v| v.is_finite()));
    }
}
