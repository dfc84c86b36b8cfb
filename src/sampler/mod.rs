//! Trajectory samplers and the common trajectory container.
//!
//! A [`Sampler`] draws N trajectories of T steps from the origin. A [`Policy`] exposes the action
//! distribution p(u|x) that the one-step uniformity metric weights actions by. The uniform-action
//! baseline lives here; the flow-network sampler is in [`crate::flow`].
//!
//! CU-MPPI's [`TrajectoryBank`] holds robot-frame trajectories; [`BankSource`] builds one from a
//! sampler, a trained model or a `cuniform bank` file (this sits above the flow and neural
//! samplers, which use the traits here).

mod bank;
mod build;
mod io;
pub mod noise;
mod perturbed;
mod uniform;

pub use bank::TrajectoryBank;
pub use build::{bank_file, reroll, shipped_model, BankSource, Rerolled};
pub use io::{read_trajectories, write_trajectories, TrajectoryFile};
pub use perturbed::NoiseSampler;
pub use uniform::UniformSampler;

use crate::dynamics::State;
use crate::error::Result;

/// N trajectories of T steps, stored flat (trajectory-major) for cache-friendly access.
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectories {
    /// Number of trajectories N.
    pub n: usize,
    /// Number of steps T (each trajectory has T + 1 states and T actions).
    pub steps: usize,
    /// `states[i * (T + 1) + t]` is the state of trajectory i at step t.
    pub states: Vec<State>,
    /// `actions[(i * T + t) * dims + d]` is control entry d (internal units) applied at step t.
    pub actions: Vec<f64>,
    /// Control entries per step (1, or 2 for vehicles with speed as a control).
    pub dims: usize,
}

impl Trajectories {
    /// An all-zero container for `n` trajectories of `steps` steps of one control.
    pub fn zeros(n: usize, steps: usize) -> Self {
        Self::zeros_dims(n, steps, 1)
    }

    /// An all-zero container for `n` trajectories of `steps` steps of `dims` controls.
    pub fn zeros_dims(n: usize, steps: usize, dims: usize) -> Self {
        Self {
            n,
            steps,
            states: vec![[0.0; 3]; n * (steps + 1)],
            actions: vec![0.0; n * steps * dims],
            dims,
        }
    }

    /// The T + 1 states of trajectory `i`.
    pub fn states_of(&self, i: usize) -> &[State] {
        let w = self.steps + 1;
        &self.states[i * w..(i + 1) * w]
    }

    /// The T actions of trajectory `i` (`T x dims` entries).
    pub fn actions_of(&self, i: usize) -> &[f64] {
        let r = self.steps * self.dims;
        &self.actions[i * r..(i + 1) * r]
    }

    /// State of trajectory `i` at step `t`.
    #[inline]
    pub fn state(&self, i: usize, t: usize) -> State {
        self.states[i * (self.steps + 1) + t]
    }
}

/// Something that draws trajectories from the origin.
pub trait Sampler: Sync {
    /// Short name used in reports (`uniform`, `flow`, `neural`, ...).
    fn name(&self) -> &str;

    /// Draw `n` trajectories of `steps` steps, reproducibly from `seed`.
    fn sample(&self, n: usize, steps: usize, seed: u64) -> Result<Trajectories>;
}

impl<S: Sampler + ?Sized> Sampler for &S {
    fn name(&self) -> &str {
        (**self).name()
    }

    fn sample(&self, n: usize, steps: usize, seed: u64) -> Result<Trajectories> {
        (**self).sample(n, steps, seed)
    }
}

/// A state-feedback action distribution p(u|x) over a discrete action set.
pub trait Policy: Sync {
    /// The policy's own angles (internal units), if they differ from the system's (the
    /// neural policy uses 45 steering values where the level sets use 13). With speed as a
    /// control the policy's actions are these angles times the system's speeds, angle-major.
    fn actions(&self) -> Option<&[f64]> {
        None
    }

    /// Write p(u_a | state) for every action a into `out` (which sums to one). `level` is the
    /// level set `state` belongs to, for policies that depend on it.
    fn probs(&self, level: usize, state: &State, out: &mut [f64]);

    /// p(u | state) for many states at once, row-major into `out` (`states.len()` rows of A).
    /// The default calls [`Policy::probs`] per state; network policies batch the inference.
    fn probs_batch(&self, level: usize, states: &[State], out: &mut [f64]) {
        let na = out.len() / states.len().max(1);
        for (s, row) in states.iter().zip(out.chunks_mut(na.max(1))) {
            self.probs(level, s, row);
        }
    }
}

/// Number of trajectories per seeded block: each block gets its own RNG stream, so results do
/// not depend on how rayon splits the work.
pub const BLOCK: usize = 1024;

/// Roll `n` open-loop trajectories of `steps` steps from the origin through `system`'s
/// dynamics, drawing each action with `draw(rng)` (see [`open_loop_with`]). Shared by the
/// uniform-action and noise samplers.
pub fn open_loop(
    system: &crate::config::System,
    n: usize,
    steps: usize,
    seed: u64,
    draw: &(dyn Fn(&mut rand_chacha::ChaCha8Rng) -> f64 + Sync),
) -> Result<Trajectories> {
    use crate::dynamics::Dynamics;
    system.require_constant_speed("open-loop scalar-action samplers")?;
    open_loop_with(n, steps, 1, seed, |rng, s, u| {
        u[0] = draw(rng);
        system.model.step(s, u[0], system.dt)
    })
}

/// The block-parallel core of the open-loop samplers: `n` trajectories of `steps` steps of
/// `dims` control entries from the origin, where `step(rng, state, u)` writes the drawn
/// control into `u` and returns the next state. Blocks of [`BLOCK`] trajectories run in
/// parallel, each from its own [`block_rng`] stream, so results do not depend on the thread
/// count.
pub fn open_loop_with<F>(
    n: usize,
    steps: usize,
    dims: usize,
    seed: u64,
    step: F,
) -> Result<Trajectories>
where
    F: Fn(&mut rand_chacha::ChaCha8Rng, &State, &mut [f64]) -> State + Sync,
{
    use rayon::prelude::*;
    if n == 0 {
        return Err(crate::error::Error::Input(
            "cannot sample zero trajectories".into(),
        ));
    }
    crate::limits::trajectories("the number of trajectories", n, steps)?;
    let mut out = Trajectories::zeros_dims(n, steps, dims);
    let w = steps + 1;
    let row = steps * dims;
    out.states
        .par_chunks_mut(BLOCK * w)
        .zip(out.actions.par_chunks_mut((BLOCK * row).max(1)))
        .enumerate()
        .for_each(|(b, (states, actions))| {
            let mut rng = block_rng(seed, b);
            for (traj, u) in states.chunks_mut(w).zip(actions.chunks_mut(row.max(1))) {
                let mut s: State = [0.0; 3];
                traj[0] = s;
                for (t, ut) in u.chunks_mut(dims).take(steps).enumerate() {
                    s = step(&mut rng, &s, ut);
                    traj[t + 1] = s;
                }
            }
        });
    Ok(out)
}

/// A ChaCha8 stream for block `block` of a run seeded with `seed`.
pub fn block_rng(seed: u64, block: usize) -> rand_chacha::ChaCha8Rng {
    use rand::SeedableRng;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(block as u64);
    rng
}
