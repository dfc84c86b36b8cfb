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
//! log-MPPI because it is what the log-MPPI paper and the CU-MPPI authors ran. Here `v` is tied
//! to the steering std (`v = sigma`); the released code derives it from the mean of its std
//! vector (0.1), and whether its 0.05 runs changed `v` too is not known.

use rand::{Rng, RngCore};
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

/// xoshiro256++: a small, fast generator for the noise hot loop (about 4x cheaper per draw
/// than ChaCha8 here). Each sample block seeds one from its ChaCha8 [`crate::sampler::block_rng`]
/// stream, so results stay reproducible and independent of the thread count.
#[derive(Debug, Clone)]
pub struct FastRng {
    s: [u64; 4],
}

impl FastRng {
    /// Seed from another generator (four words; an all-zero state is avoided).
    pub fn from_rng<R: RngCore + ?Sized>(rng: &mut R) -> Self {
        let mut s = [0u64; 4];
        for w in s.iter_mut() {
            *w = rng.next_u64();
        }
        if s == [0; 4] {
            s[0] = 0x9E37_79B9_7F4A_7C15;
        }
        Self { s }
    }

    /// The generator for block `block` of a run seeded with `seed`.
    pub fn for_block(seed: u64, block: usize) -> Self {
        Self::from_rng(&mut crate::sampler::block_rng(seed, block))
    }
}

impl RngCore for FastRng {
    #[inline]
    fn next_u32(&mut self) -> u32 {
        (self.next_u64() >> 32) as u32
    }

    #[inline]
    fn next_u64(&mut self) -> u64 {
        let s = &mut self.s;
        let r = s[0].wrapping_add(s[3]).rotate_left(23).wrapping_add(s[0]);
        let t = s[1] << 17;
        s[2] ^= s[0];
        s[3] ^= s[1];
        s[1] ^= s[2];
        s[0] ^= s[3];
        s[2] ^= t;
        s[3] = s[3].rotate_left(45);
        r
    }

    fn fill_bytes(&mut self, dst: &mut [u8]) {
        for chunk in dst.chunks_mut(8) {
            let v = self.next_u64().to_le_bytes();
            chunk.copy_from_slice(&v[..chunk.len()]);
        }
    }
}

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
