//! Fixed training-step workloads for benchmarks (`benches/train.rs`): one step of Algorithm 1
//! with the sparse soft assignment ([`StepBench`]) or the lattice one ([`GridStepBench`]), at a
//! chosen batch size and number of representatives.
//!
//! The level set is a toy one, as in the stack measurements: `M` seeded random states in a
//! 4.8 m x 4.8 m box with any heading. A batch of source states from the same box is stepped
//! under every policy action of the kinematic bicycle (`ks` config, 45 steering values by
//! default); the step is the radius search of the images ([`Pairs::build`]), the kernel counts
//! and their gradient, and the network's forward pass, backward pass and Adam update. The
//! sources cycle over a fixed set of batches so repeated calls see different states.

use super::assign::{
    feature_count, psi, push_features, Assignment, Counts, Objective, Pairs, RepIndex,
};
use super::engine::{Engine, Trainer};
use super::lattice::{GridCounts, Lattice, Refresh, Stencil};
use super::net::{NetSpec, Weights};
use super::{PolicyActions, TrainConfig};
use crate::config::{resolve, System};
use crate::dynamics::{Dynamics, State};
use crate::error::Result;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Half side of the sparse workload's box (m); the grid workload uses half of it.
const HALF: f64 = 2.4;

/// Batches of source states cycled through by the steps.
const BATCHES: usize = 16;

/// What both workloads share: the system, the policy's actions, the network under training and
/// the cycled batches of source states (uniform in a square of half side `half`, any heading).
struct Workload {
    system: System,
    actions: Vec<f64>,
    trainer: Trainer,
    sources: Vec<Vec<State>>,
    next: usize,
    half: f64,
}

impl Workload {
    fn new(
        config: &str,
        half: f64,
        batch: usize,
        engine: Engine,
        rng: &mut ChaCha8Rng,
    ) -> Result<Self> {
        let system = resolve(config)?;
        let cfg = TrainConfig::default();
        let actions = PolicyActions::default().values(&system)?;
        let spec = NetSpec {
            inputs: feature_count(system.model.dims()),
            hidden: cfg.hidden,
            outputs: actions.len(),
            norm: cfg.norm,
        };
        let init = Weights::init(&spec, rng);
        let mut w = Self {
            trainer: Trainer::new(&spec, &init, cfg.lr, cfg.adam_epsilon, engine),
            system,
            actions,
            sources: Vec::new(),
            next: 0,
            half,
        };
        w.sources = (0..BATCHES)
            .map(|_| (0..batch.max(2)).map(|_| w.state(rng)).collect())
            .collect();
        Ok(w)
    }

    fn state(&self, rng: &mut ChaCha8Rng) -> State {
        [
            rng.random_range(-self.half..self.half),
            rng.random_range(-self.half..self.half),
            rng.random_range(-std::f64::consts::PI..std::f64::consts::PI),
        ]
    }

    /// The next batch: its network features, its size, and every source's image under every
    /// action (source-major).
    fn batch(&mut self) -> (Vec<f32>, usize, Vec<State>) {
        let batch = &self.sources[self.next];
        self.next = (self.next + 1) % self.sources.len();
        let dims = self.system.model.dims();
        let na = self.actions.len();
        let mut x = Vec::with_capacity(batch.len() * feature_count(dims));
        let mut images = vec![[0.0; 3]; batch.len() * na];
        for (s, out) in batch.iter().zip(images.chunks_mut(na)) {
            push_features(s, dims, &mut x);
            self.system
                .model
                .step_all(s, &self.actions, self.system.dt, out);
        }
        (x, batch.len(), images)
    }
}

/// One sparse training step of a policy network on a toy level set (see the module docs).
pub struct StepBench {
    work: Workload,
    index: RepIndex,
    counts: Counts,
    /// Kernel pairs of the last step (for reporting neighbour counts).
    pairs: usize,
}

impl StepBench {
    /// `reps` representatives, batches of `batch` states, the default action set (45 values)
    /// and network (256 hidden, LayerNorm) trained on `engine`, everything drawn from `seed`.
    pub fn new(reps: usize, batch: usize, engine: Engine, seed: u64) -> Result<Self> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let work = Workload::new("ks", HALF, batch, engine, &mut rng)?;
        let cfg = TrainConfig::default();
        let dims = work.system.model.dims();
        let points: Vec<[f32; 4]> = (0..reps.max(1))
            .map(|_| psi(&work.state(&mut rng), dims))
            .collect();
        Ok(Self {
            index: RepIndex::new(points, Assignment::Sparse, cfg.beta, cfg.cutoff),
            counts: Counts::new(reps.max(1), 1.0, Objective::Paper),
            work,
            pairs: 0,
        })
    }

    /// One training step on the next batch; returns the level's loss so far.
    pub fn step(&mut self) -> f64 {
        let (x, n, images) = self.work.batch();
        let dims = self.work.system.model.dims();
        let psis: Vec<[f32; 4]> = images.iter().map(|y| psi(y, dims)).collect();
        let pairs = Pairs::build(&self.index, &psis, self.work.actions.len());
        self.pairs = pairs.entries.len();
        let counts = &mut self.counts;
        let mut loss = 0.0;
        self.work.trainer.step(&x, n, |pi| {
            let (l, g) = counts.accumulate(pi, &pairs, n);
            loss = l;
            g
        });
        loss
    }

    /// Mean representatives within the cutoff per image, in the last step.
    pub fn mean_neighbours(&self) -> f64 {
        let images = self.work.sources[0].len() * self.work.actions.len();
        self.pairs as f64 / images as f64
    }
}

/// One lattice-assignment training step on a toy level set of the paper grid (`ks`: 0.03 m
/// cells, 60 heading bins): `reps` distinct random cells of a 2.4 m square, any heading, as the
/// representatives; sources and images as in [`StepBench`]. Each step deposits the images on
/// the lattice, reads the gradient field back and runs the network step; the FFT refresh runs
/// every 125 batches, about the rate of a paper-grid training level (26 refreshes in 3 268
/// batches), so its cost is amortised as in training.
pub struct GridStepBench {
    work: Workload,
    counts: GridCounts,
}

impl GridStepBench {
    /// `reps` representatives (at most the square's 384 000 cells), batches of `batch`, the
    /// network trained on `engine`.
    pub fn new(reps: usize, batch: usize, engine: Engine, seed: u64) -> Result<Self> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let work = Workload::new("ks", HALF / 2.0, batch, engine, &mut rng)?;
        let cfg = TrainConfig::default();
        let grid = &work.system.grid;
        let mut keys = std::collections::BTreeSet::new();
        while keys.len() < reps.max(1) {
            keys.insert(grid.key(&work.state(&mut rng)));
        }
        let keys: Vec<_> = keys.into_iter().collect();
        let lattice = Lattice::new(grid, &keys, 1, 1, cfg.beta, cfg.cutoff)?;
        let counts = GridCounts::new(
            lattice,
            1.0,
            Objective::Paper,
            Refresh {
                fraction: 1.0,
                every: 125,
            },
        );
        Ok(Self { work, counts })
    }

    /// One training step on the next batch; returns the loss as of the last refresh.
    pub fn step(&mut self) -> f64 {
        let (x, n, images) = self.work.batch();
        let stencils: Vec<Stencil> = images
            .iter()
            .map(|y| self.counts.lattice().stencil(y))
            .collect();
        let scales = self.counts.row_scales(&stencils, &[]);
        let counts = &mut self.counts;
        let mut loss = 0.0;
        self.work.trainer.step(&x, n, |pi| {
            let (l, g) = counts.accumulate(pi, &stencils, &scales, n);
            loss = l;
            g
        });
        loss
    }

    /// Lattice values (FFT extent).
    pub fn lattice_nodes(&self) -> usize {
        self.counts.lattice().total()
    }
}

/// The network step alone (forward, backward of `sum(pi * G)` with a fixed `G`, Adam) on a
/// batch of `batch` random states, 45 actions, 256 hidden units: what the training loop spends
/// per batch outside the soft assignment.
pub struct NetStepBench {
    work: Workload,
}

impl NetStepBench {
    /// Batches of `batch` states, the network trained on `engine`, drawn from `seed`.
    pub fn new(batch: usize, engine: Engine, seed: u64) -> Result<Self> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        Ok(Self {
            work: Workload::new("ks", HALF, batch, engine, &mut rng)?,
        })
    }

    /// One step; returns `sum(pi * G)`.
    pub fn step(&mut self) -> f64 {
        let (x, n, _) = self.work.batch();
        let g: Vec<f32> = (0..n * self.work.actions.len())
            .map(|j| ((j % 13) as f32 - 6.0) * 0.01)
            .collect();
        let pi = self.work.trainer.step(&x, n, |_| g.clone());
        pi.iter().zip(&g).map(|(&p, &g)| (p * g) as f64).sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn steps_run_and_stay_finite() {
        let mut b = StepBench::new(2_000, 8, Engine::Burn, 1).unwrap();
        for _ in 0..3 {
            assert!(b.step().is_finite());
        }
        assert!(b.mean_neighbours() > 0.0);
        for engine in [Engine::Burn, Engine::Fused] {
            let mut g = GridStepBench::new(500, 8, engine, 1).unwrap();
            for _ in 0..3 {
                assert!(g.step().is_finite());
            }
            assert!(g.lattice_nodes() > 500);
            let mut n = NetStepBench::new(8, engine, 1).unwrap();
            let first = n.step();
            // The fixed upstream gradient is descended: the surrogate falls.
            let mut last = first;
            for _ in 0..40 {
                last = n.step();
            }
            assert!(
                first.is_finite() && last < first,
                "{engine:?}: {first} -> {last}"
            );
        }
    }
}
