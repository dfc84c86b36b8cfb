//! Steering-noise distributions: Gaussian (MPPI) and normal x log-normal (log-MPPI), the latter
//! in both published parameterisations.
//!
//! With steering std `sigma` (rad) and X, Z ~ N(0, 1) independent:
//!
//! | kind | perturbation | effective std (RMS) |
//! |---|---|---|
//! | `gaussian` | `sigma X` | `sigma` |
//! | `log_normal_ros` (log-MPPI_ros, CU-MPPI release) | `sigma X exp(mu + s Z)`, `mu = exp(v/2)`, `s = sqrt(e^v (e^v - 1))`, `v = sigma` | `sigma exp(mu + s^2)` |
//! | `log_normal_generic` (MPPI-Generic) | `sigma X exp(sigma Z)` | `sigma exp(sigma^2)` |
//!
//! The ROS form passes the std where a variance is expected and then feeds the mean and std of
//! LN(0, v) to a sampler that wants the underlying normal's parameters (a "double transform"),
//! so at sigma = 0.1 its effective std is about 0.32 rad. It is kept as the default for
//! log-MPPI because it is what the log-MPPI paper and the CU-MPPI authors ran.

use rand::Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

/// Which log-normal parameterisation log-MPPI noise uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum LogNormalKind {
    /// log-MPPI_ros / CU-MPPI release: `exp(N(mu, s^2))` with the double transform.
    #[default]
    Ros,
    /// MPPI-Generic: `exp(N(0, sigma^2))`.
    Generic,
}

/// A steering-noise distribution with its std already applied.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Noise {
    /// `sigma X`.
    Gaussian {
        /// Std (rad).
        sigma: f32,
    },
    /// `sigma X exp(mu + s Z)`.
    NormalLogNormal {
        /// Std of the normal factor (rad).
        sigma: f32,
        /// Mean of the log of the multiplier.
        mu: f32,
        /// Std of the log of the multiplier.
        s: f32,
    },
}

impl Noise {
    /// Gaussian noise of std `sigma`.
    pub fn gaussian(sigma: f64) -> Self {
        Noise::Gaussian {
            sigma: sigma as f32,
        }
    }

    /// Normal x log-normal noise of normal std `sigma` in parameterisation `kind`.
    pub fn log_normal(sigma: f64, kind: LogNormalKind) -> Self {
        let (mu, s) = match kind {
            LogNormalKind::Ros => {
                let v = sigma;
                ((v / 2.0).exp(), (v.exp() * (v.exp() - 1.0)).max(0.0).sqrt())
            }
            LogNormalKind::Generic => (0.0, sigma),
        };
        Noise::NormalLogNormal {
            sigma: sigma as f32,
            mu: mu as f32,
            s: s as f32,
        }
    }

    /// Root-mean-square of the perturbation (its std, since it is zero-mean).
    pub fn effective_std(&self) -> f64 {
        match *self {
            Noise::Gaussian { sigma } => sigma as f64,
            Noise::NormalLogNormal { sigma, mu, s } => {
                // E[(X e^{mu + sZ})^2] = e^{2 mu + 2 s^2}.
                sigma as f64 * (mu as f64 + (s as f64).powi(2)).exp()
            }
        }
    }

    /// One draw.
    #[inline]
    pub fn sample<R: Rng + ?Sized>(&self, rng: &mut R) -> f32 {
        match *self {
            Noise::Gaussian { sigma } => {
                let x: f32 = StandardNormal.sample(rng);
                sigma * x
            }
            Noise::NormalLogNormal { sigma, mu, s } => {
                let x: f32 = StandardNormal.sample(rng);
                let z: f32 = StandardNormal.sample(rng);
                sigma * x * (mu + s * z).exp()
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sampler::block_rng;

    #[test]
    fn effective_std_matches_samples() {
        for noise in [
            Noise::gaussian(0.1),
            Noise::log_normal(0.1, LogNormalKind::Ros),
            Noise::log_normal(0.1, LogNormalKind::Generic),
        ] {
            let mut rng = block_rng(3, 0);
            let n = 400_000;
            let ms: f64 = (0..n)
                .map(|_| (noise.sample(&mut rng) as f64).powi(2))
                .sum::<f64>()
                / n as f64;
            let rel = (ms.sqrt() - noise.effective_std()).abs() / noise.effective_std();
            assert!(
                rel < 0.02,
                "{noise:?}: {} vs {}",
                ms.sqrt(),
                noise.effective_std()
            );
        }
        // The documented ROS figure: about 0.32 rad at sigma = 0.1.
        let e = Noise::log_normal(0.1, LogNormalKind::Ros).effective_std();
        assert!((e - 0.321).abs() < 0.002, "{e}");
    }
}
