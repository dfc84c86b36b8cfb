//! Neural C-Uniform (paper Sec. IV): a policy network p_theta(u|x) trained, level set by level
//! set, to maximise the entropy of the next level set's soft-assigned occupancy (Algorithm 1),
//! and a batched trajectory sampler that rolls it out.
//!
//! - [`train`] implements Algorithm 1 with a **sparse** soft assignment (k-d tree radius search)
//!   and an analytic gradient, fed to the network through a surrogate loss `sum(pi * G)`;
//!   [`Assignment::Dense`] keeps the reference's dense assignment for checking, and
//!   [`Assignment::Grid`] approximates the assignment on a lattice (trilinear deposit, FFT kernel
//!   convolution at scheduled refreshes), which is what makes the paper grid affordable: see
//!   the `lattice` module for the approximation and its error.
//! - [`Model`] is the trained network plus its metadata, stored as safetensors.
//! - [`NeuralSampler`] implements [`crate::sampler::Sampler`] and [`crate::sampler::Policy`].
//!
//! burn is confined to the private `net` module; everything here is plain Rust.
//!
//! Deviations from the reference, each behind an option of [`TrainConfig`] whose
//! [`TrainConfig::faithful`] value restores the reference behaviour:
//! - `train_first`: train L_0 -> L_1 too (the reference never does and samples the first action
//!   uniformly);
//! - `norm`: [`Norm::Layer`] instead of BatchNorm, whose batch statistics in training and running
//!   statistics at inference make the deployed function differ from the trained one;
//! - everything is seeded (initial weights, padding jitter, batch order).

mod assign;
pub mod bench;
mod engine;
mod fused;
mod lattice;
mod model;
mod net;
mod sampler;
mod train;

pub use assign::{Assignment, Objective};
pub use engine::Engine;
pub use model::{Model, ModelMeta, MODEL_FORMAT_VERSION};
pub use net::Norm;
pub use sampler::NeuralSampler;
pub use train::{one_step_uniformity, train, EpochRecord, LevelRecord, TrainReport};

use crate::config::{linspace, System};
use crate::dynamics::Model as Dyn;
use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// The policy's action set: `linspace(min, max, count)` in config units (degrees for steering,
/// raw for the random walk). `min`/`max` default to the system's own action range.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PolicyActions {
    /// Number of actions A (paper: 45; the released model: 13).
    pub count: usize,
    /// Smallest action; `None` takes the system config's `actions.min`.
    #[serde(default)]
    pub min: Option<f64>,
    /// Largest action; `None` takes the system config's `actions.max`.
    #[serde(default)]
    pub max: Option<f64>,
}

impl Default for PolicyActions {
    fn default() -> Self {
        Self {
            count: 45,
            min: None,
            max: None,
        }
    }
}

impl PolicyActions {
    /// The actions in internal units (radians for angular systems) for `system`.
    pub fn values(&self, system: &System) -> Result<Vec<f64>> {
        let min = self.min.unwrap_or(system.config.actions.min);
        let max = self.max.unwrap_or(system.config.actions.max);
        if self.count == 0 {
            return Err(Error::config("actions.count", "must be at least 1"));
        }
        if !(min.is_finite() && max.is_finite()) || min > max {
            return Err(Error::config(
                "actions.min",
                format!("need finite min <= max, got [{min}, {max}]"),
            ));
        }
        let angular = !matches!(system.model, Dyn::RandomWalk(_));
        if matches!(system.model, Dyn::Bicycle(_)) && (min <= -90.0 || max >= 90.0) {
            return Err(Error::config(
                "actions.max",
                "steering angles must lie strictly within +-90 degrees",
            ));
        }
        Ok(linspace(min, max, self.count)
            .into_iter()
            .map(|v| if angular { v.to_radians() } else { v })
            .collect())
    }
}

/// The source states a transition L_k -> L_{k+1} trains from ([`TrainConfig::sources`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Sources {
    /// The cell centres of L_k, padded with seeded sub-cell jitter (the paper's and the
    /// release's representatives).
    #[default]
    Centres,
    /// L_k's exact states, every cell contributing as many sources as its most crowded one
    /// (cycling through its own states), so each cell weighs the same, as a C-Uniform state
    /// distribution over L_k's cells; padded by exact repetition.
    ExactCells,
    /// L_k's exact states, each once (at most one per sub-cell third, so crowded cells weigh
    /// more: uniform over the occupied sub-cells); padded by exact repetition.
    ExactStates,
}

/// Training hyper-parameters and options (paper values by default; see the module docs for the
/// options that differ from the reference and [`TrainConfig::faithful`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainConfig {
    /// Passes over all level-set pairs (paper: 20).
    pub epochs: usize,
    /// Adam learning rate (paper: 1e-4).
    pub lr: f64,
    /// Adam epsilon (PyTorch's 1e-8; burn's default would be 1e-5).
    pub adam_epsilon: f64,
    /// States per batch (paper: 64).
    pub batch: usize,
    /// Kernel sharpness beta in `exp(-beta * d)` (paper: 20).
    pub beta: f64,
    /// Sparse-assignment radius in psi space (`exp(-20 * 0.5) = 4.5e-5`).
    pub cutoff: f64,
    /// Sparse (default), dense or lattice ([`Assignment::Grid`]) soft assignment.
    pub assignment: Assignment,
    /// [`Assignment::Grid`]: lattice nodes per level-set cell and dimension (1 = the level-set
    /// lattice itself; finer lattices cut the interpolation error, at `refine^3` memory and FFT
    /// cost).
    pub refine: usize,
    /// [`Assignment::Grid`]: lattice nodes per heading bin (0: same as `refine`). Heading is the
    /// coarsest axis relative to the kernel (`beta * 6 deg = 2.1` vs `beta * 0.03 m = 0.6` at the
    /// paper grid), so refining it alone buys most of the accuracy.
    pub refine_heading: usize,
    /// [`Assignment::Grid`]: refine small levels further: starting from `refine` /
    /// `refine_heading`, each level refines its coarser axis (in kernel units) one node per cell
    /// at a time while its lattice holds at most this many values (0: no refinement). Early
    /// levels are small, so they get fine lattices (and accurate counts) for little cost.
    pub lattice_budget: usize,
    /// [`Assignment::Grid`]: refresh the counts and gradient field when the mass deposited since
    /// the last refresh exceeds this fraction (in `[0, 1]`) of the level's total so far
    /// (0: every batch).
    pub refresh_fraction: f64,
    /// [`Assignment::Grid`]: also refresh every this many batches (0: only by
    /// `refresh_fraction`).
    pub refresh_every: usize,
    /// Levels L_k -> L_{k+1} whose source level has at most this many cells count only the
    /// current batch instead of accumulating over the level (0 = never; Algorithm 1
    /// accumulates everywhere). With few source cells every batch holds the same (jittered)
    /// states, and accumulated counts make the last batches fill whatever the earlier ones
    /// left empty, so the first step's policy swings from epoch to epoch. These levels use the
    /// exact sparse assignment. A missing field in a model file reads as 0.
    #[serde(default)]
    pub batch_counts_below: usize,
    /// The paper's kernel-count entropy, or the mass-conserving variant that penalises escape.
    pub objective: Objective,
    /// The policy's action set.
    pub actions: PolicyActions,
    /// Hidden width (paper: 256).
    pub hidden: usize,
    /// Normalisation layers ([`Norm::Layer`] by default; [`Norm::Batch`] is the paper's).
    pub norm: Norm,
    /// The network implementation that trains: [`Engine::Burn`] (default; reproduces the
    /// shipped models bit for bit) or [`Engine::Fused`] (the plain-Rust fused pass, several
    /// times faster per batch, deterministic from the seed but not bit-identical to burn). A
    /// missing field in a model file reads as `burn`.
    #[serde(default)]
    pub engine: Engine,
    /// Train L_0 -> L_1 as well (the reference does not, and draws the first action uniformly).
    pub train_first: bool,
    /// Pad small level sets with seeded sub-cell jitter up to about |L_{T-1}| states (or
    /// [`TrainConfig::pad_to`]).
    pub pad: bool,
    /// Padding target in states per source level; `None` (the release's rule) pads to the
    /// largest trained source level, about |L_{T-1}|. A smaller target keeps every state of
    /// the big levels but gives the small ones fewer jittered copies, so an epoch takes fewer
    /// batches (at the paper grid 32 768 gives about 16 000 batches instead of 49 000). A
    /// missing field in a model file reads as `None`.
    #[serde(default)]
    pub pad_to: Option<usize>,
    /// Fixed states per level and epoch: source levels with fewer cells are padded to about this
    /// many (as with [`TrainConfig::pad_to`], which this replaces), and larger ones train each
    /// epoch on a fresh seeded subset of this many of their cells (the first states of the
    /// epoch's shuffled order), so every level gets about the same number of batches and the
    /// largest levels no longer take most of them. `None` (default): every state of every level.
    /// A missing field in a model file reads as `None`.
    #[serde(default)]
    pub level_states: Option<usize>,
    /// What each transition trains from: the source level's cell centres with jittered
    /// copies (default), or its exact continuous states
    /// ([`crate::levelset::LevelSets::exact_states`], `states`-propagated sets only), balanced
    /// per cell or taken once each. A missing field in a model file reads as
    /// [`Sources::Centres`].
    #[serde(default)]
    pub sources: Sources,
    /// Seed of the initial weights, the padding jitter and the batch order.
    pub seed: u64,
    /// Train only these transitions k (L_k -> L_{k+1}); `None` trains all of them.
    pub levels: Option<Vec<usize>>,
    /// Stop each level after this many batches (timing runs on big grids); `None`: all.
    pub max_batches: Option<usize>,
    /// Evaluate the one-step uniformity of every level after each epoch (logged).
    pub evaluate: bool,
    /// Append one JSON object per level and epoch to this file.
    pub log: Option<PathBuf>,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            epochs: 20,
            lr: 1e-4,
            adam_epsilon: 1e-8,
            batch: 64,
            beta: 20.0,
            cutoff: 0.5,
            assignment: Assignment::Sparse,
            refine: 1,
            refine_heading: 0,
            lattice_budget: 500_000,
            refresh_fraction: 0.25,
            refresh_every: 0,
            batch_counts_below: 0,
            objective: Objective::Paper,
            actions: PolicyActions::default(),
            hidden: 256,
            norm: Norm::Layer,
            engine: Engine::Burn,
            train_first: true,
            pad: true,
            pad_to: None,
            level_states: None,
            sources: Sources::Centres,
            seed: 0,
            levels: None,
            max_batches: None,
            evaluate: true,
            log: None,
        }
    }
}

impl TrainConfig {
    /// The reference's behaviour: BatchNorm, L_0 -> L_1 untrained (uniform first action).
    pub fn faithful() -> Self {
        Self {
            norm: Norm::Batch,
            train_first: false,
            ..Self::default()
        }
    }

    /// Lattice nodes per heading bin of [`Assignment::Grid`] (`refine_heading`, or `refine`
    /// when 0).
    pub fn heading_refine(&self) -> usize {
        if self.refine_heading == 0 {
            self.refine
        } else {
            self.refine_heading
        }
    }

    /// Check every value; errors name the field.
    pub fn validate(&self) -> Result<()> {
        let pos = |f: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(Error::config(
                    f,
                    format!("must be positive and finite, got {v}"),
                ))
            }
        };
        pos("lr", self.lr)?;
        pos("adam_epsilon", self.adam_epsilon)?;
        pos("beta", self.beta)?;
        pos("cutoff", self.cutoff)?;
        if self.refine == 0 {
            return Err(Error::config("refine", "must be at least 1"));
        }
        if !(self.refresh_fraction.is_finite() && (0.0..=1.0).contains(&self.refresh_fraction)) {
            return Err(Error::config(
                "refresh_fraction",
                format!(
                    "must be finite and within [0, 1], got {}",
                    self.refresh_fraction
                ),
            ));
        }
        if self.batch < 2 {
            return Err(Error::config("batch", "must be at least 2"));
        }
        if self.pad_to == Some(0) {
            return Err(Error::config("pad_to", "must be at least 1"));
        }
        if let Some(n) = self.level_states {
            if n < self.batch {
                return Err(Error::config(
                    "level_states",
                    format!("must be at least the batch size {}, got {n}", self.batch),
                ));
            }
        }
        if self.hidden == 0 {
            return Err(Error::config("hidden", "must be at least 1"));
        }
        if self.actions.count == 0 {
            return Err(Error::config("actions.count", "must be at least 1"));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::resolve;

    #[test]
    fn train_config_parses_from_toml_with_paper_defaults() {
        let cfg: TrainConfig =
            toml::from_str("epochs = 3\nobjective = \"mass\"\n[actions]\ncount = 13\n").unwrap();
        assert_eq!(cfg.epochs, 3);
        assert_eq!(cfg.objective, Objective::Mass);
        assert_eq!(cfg.actions.count, 13);
        assert_eq!(cfg.batch, 64);
        assert_eq!(cfg.beta, 20.0);
        assert_eq!(cfg.lr, 1e-4);
        assert!(toml::from_str::<TrainConfig>("bogus = 1").is_err());
        let back: TrainConfig = toml::from_str(&toml::to_string(&cfg).unwrap()).unwrap();
        assert_eq!(back, cfg);
    }

    #[test]
    fn invalid_values_name_the_field() {
        let bad = |edit: fn(&mut TrainConfig)| {
            let mut c = TrainConfig::default();
            edit(&mut c);
            match c.validate() {
                Err(Error::Config { field, .. }) => field,
                other => panic!("{other:?}"),
            }
        };
        assert_eq!(bad(|c| c.lr = 0.0), "lr");
        assert_eq!(bad(|c| c.cutoff = f64::NAN), "cutoff");
        assert_eq!(bad(|c| c.batch = 1), "batch");
        assert_eq!(bad(|c| c.actions.count = 0), "actions.count");
        assert_eq!(bad(|c| c.refine = 0), "refine");
        assert_eq!(bad(|c| c.refresh_fraction = f64::NAN), "refresh_fraction");
        assert_eq!(bad(|c| c.refresh_fraction = 1.5), "refresh_fraction");
        assert_eq!(bad(|c| c.level_states = Some(10)), "level_states");
    }

    #[test]
    fn default_actions_are_45_over_the_system_range() {
        let sys = resolve("ks").unwrap();
        let a = PolicyActions::default().values(&sys).unwrap();
        assert_eq!(a.len(), 45);
        assert!((a[0] + 30f64.to_radians()).abs() < 1e-12);
        assert!((a[44] - 30f64.to_radians()).abs() < 1e-12);
        let rw = resolve("random-walk").unwrap();
        let a = PolicyActions::default().values(&rw).unwrap();
        assert_eq!((a[0], a[44]), (-1.0, 1.0));
    }
}
