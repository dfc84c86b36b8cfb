//! Which implementation trains the policy network: burn ([`super::net`]) or the fused
//! plain-Rust pass ([`super::fused`]), behind one trainer and one inference type, so the
//! training loop does not care (and neither implementation imports the other).

use super::fused::{FusedNet, FusedTrainer};
use super::net::{BurnTrainer, Infer, NetSpec, Weights};
use serde::{Deserialize, Serialize};

/// Which implementation trains the network (both compute the same function and save the same
/// tensors; see [`super::TrainConfig::engine`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Engine {
    /// burn's autodiff on its flex CPU backend (the shipped models were trained with it, so it
    /// reproduces them bit for bit).
    #[default]
    Burn,
    /// The plain-Rust fused forward and backward pass and Adam of the `fused` module (same
    /// formulas, several times faster per batch; rounding differs from burn in the last bits,
    /// so its runs are deterministic but not bit-identical to burn's).
    Fused,
}

/// A network under training with Adam, driven by an externally computed gradient, on either
/// engine.
pub(crate) enum Trainer {
    /// burn autodiff.
    Burn(Box<BurnTrainer>),
    /// The fused plain-Rust pass.
    Fused(Box<FusedTrainer>),
}

impl Trainer {
    /// Start from `w` with Adam (`lr`, `epsilon`, default betas, no weight decay) on `engine`.
    pub fn new(spec: &NetSpec, w: &Weights, lr: f64, epsilon: f64, engine: Engine) -> Self {
        match engine {
            Engine::Burn => Self::Burn(Box::new(BurnTrainer::new(spec, w, lr, epsilon))),
            Engine::Fused => Self::Fused(Box::new(FusedTrainer::new(spec, w, lr, epsilon))),
        }
    }

    /// One optimisation step (see [`BurnTrainer::step`]). Returns `pi`.
    pub fn step(
        &mut self,
        x: &[f32],
        n: usize,
        grad: impl FnOnce(&[f32]) -> Vec<f32> + Send,
    ) -> Vec<f32> {
        match self {
            Self::Burn(t) => t.step(x, n, grad),
            Self::Fused(t) => t.step(x, n, grad),
        }
    }

    /// The current parameters (and running statistics) as plain tensors.
    pub fn weights(&self) -> Weights {
        match self {
            Self::Burn(t) => t.weights(),
            Self::Fused(t) => t.net().weights(),
        }
    }
}

/// An inference network on either engine (the training loop's evaluation uses the engine it
/// trains with; the sampler always uses [`Infer`]).
pub(crate) enum Net {
    /// burn.
    Burn(Box<Infer>),
    /// The fused plain-Rust pass (parallel over row chunks).
    Fused(Box<FusedNet>),
}

impl Net {
    /// A network evaluating `w` (checked against `spec`) on `engine`.
    pub fn new(spec: &NetSpec, w: &Weights, engine: Engine) -> Self {
        match engine {
            Engine::Burn => Self::Burn(Box::new(Infer::new(spec, w))),
            Engine::Fused => Self::Fused(Box::new(FusedNet::new(spec, w))),
        }
    }

    /// Probabilities for `n` rows of features, `n * A` values.
    pub fn probs(&self, x: &[f32], n: usize) -> Vec<f32> {
        match self {
            Self::Burn(i) => i.probs(x, n),
            Self::Fused(f) => f.probs(x, n),
        }
    }
}
