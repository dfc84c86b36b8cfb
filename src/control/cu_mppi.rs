//! CU-MPPI (paper Sec. V): draw N C-Uniform trajectories from a bank, place them at the current
//! pose, add the previous MPPI optimum (shifted by one step) as a candidate, take the cheapest
//! (ties broken uniformly at random, seeded), and run MPPI with fixed Sigma around its controls.
//! The first control of the MPPI solution is applied.
//!
//! Bank trajectories are scored on their own states (placed by SE(2), as the released code
//! does) over at most the controller's horizon, the previous optimum on a rollout of the
//! controller's model; both skip state 0 by default so the costs are comparable. A bank
//! shorter than the horizon has its last control repeated for the nominal.

use super::fast::{self, PackedBank};
use super::mppi::MppiCore;
use super::noise::{FastRng, Noise};
use super::rollout::{
    cost_block, cost_placed_lanes_block, run_inline, RolloutModel, Rollouts, TrajBuffer,
    SAMPLE_BLOCK,
};
use super::{
    check_state, mix_seed, shift_by_dims, CandidateDraw, Command, Controller, ControllerConfig,
    CuParams, Diagnostics, Problem,
};
use crate::cost::Eval;
use crate::dynamics::{State, MAX_CONTROLS};
use crate::error::{Error, Result};
use crate::sampler::TrajectoryBank;
use rand::Rng;
use rayon::prelude::*;
use std::sync::{Arc, OnceLock};
use std::time::Instant;

/// CU-MPPI with Gaussian noise; [`super::CuLogMppi`] uses the same code with log-MPPI noise.
#[derive(Debug, Clone)]
pub struct CuMppi {
    core: MppiCore,
    bank: Arc<TrajectoryBank>,
    params: CuParams,
    name: &'static str,
    seed: u64,
    shift: f64,
    tick: u64,
    scratch: Vec<u32>,
    idx: Vec<usize>,
    /// The pose the last tick's candidates were drawn at.
    pose: State,
    /// The last tick's candidates placed at `pose`, written when first asked for (the lane
    /// kernels score them without placing them in memory).
    placed: OnceLock<TrajBuffer>,
    placed_u: Vec<f32>,
    /// The bank's packed copy for the fast path's scoring (`cu.packed`), for the controller's
    /// horizon; `None` off the fast path.
    packed: Option<Arc<PackedBank>>,
    evals: Vec<Eval>,
    prev: Vec<f64>,
    has_prev: bool,
    single: Rollouts,
    ties: Vec<usize>,
    diag: Diagnostics,
}

/// Whether `core`'s candidates are scored by the fast path's kernel: a counter-based
/// `mppi.noise_rng` (`"philox"` or `"ars"`) on an AVX2 + FMA CPU (the same to a tolerance as
/// the lane kernels).
fn fast_scoring(core: &MppiCore) -> bool {
    core.noise_rng.counter().is_some() && fast::available(core.rollouts.simd)
}

impl CuMppi {
    /// Gaussian CU-MPPI from `cfg` (`model`, `mppi`, `cu` sections) and a bank.
    pub fn new(cfg: &ControllerConfig, bank: Arc<TrajectoryBank>) -> Result<Self> {
        Self::with_noise(cfg, bank, cfg.mppi.gaussian_noise(), "cu_mppi")
    }

    /// CU-MPPI with an arbitrary MPPI-stage noise per control entry and report name. Errors
    /// when the bank was made for another vehicle or time step than `cfg`'s.
    pub fn with_noise(
        cfg: &ControllerConfig,
        bank: Arc<TrajectoryBank>,
        noise: [Noise; MAX_CONTROLS],
        name: &'static str,
    ) -> Result<Self> {
        if bank.is_empty() {
            return Err(Error::Input("trajectory bank is empty".into()));
        }
        if cfg.cu.samples == 0 && !cfg.cu.include_previous {
            return Err(Error::config(
                "cu.samples",
                "needs at least one candidate (samples >= 1 or include_previous)",
            ));
        }
        cfg.cu.validate()?;
        let core = MppiCore::new(cfg, noise)?;
        bank.check_vehicle(&core.model.vehicle, core.model.dt)?;
        let t = core.steps();
        let dims = core.dims;
        let prev = core.u.clone();
        let n = cfg.cu.samples.min(bank.len());
        // Packed here rather than on the first tick (it reads the whole bank once), so no
        // tick carries that latency.
        let packed = (cfg.cu.packed && fast_scoring(&core))
            .then(|| Arc::new(PackedBank::new(&bank, t.min(bank.steps()))));
        Ok(Self {
            core,
            bank,
            params: cfg.cu,
            name,
            seed: cfg.seed,
            shift: cfg.model.shift(),
            tick: 0,
            scratch: Vec::new(),
            idx: Vec::with_capacity(n),
            pose: [0.0; 3],
            placed: OnceLock::new(),
            placed_u: Vec::with_capacity(n * t * dims),
            packed,
            evals: vec![Eval::default(); n + 1],
            prev,
            has_prev: false,
            single: Rollouts::new(1, t, dims),
            ties: Vec::with_capacity(16),
            diag: Diagnostics::default(),
        })
    }

    /// Copy bank trajectory `i`'s controls into the nominal (clamped; padded with the last
    /// control when the bank is shorter than the horizon).
    fn set_nominal_from_bank(&mut self, i: usize) {
        let a = self.bank.actions_of(i);
        let dims = self.core.dims;
        let last = a.len() / dims - 1;
        let model = &self.core.model;
        for (j, u) in self.core.u.iter_mut().enumerate() {
            let (t, d) = (j / dims, j % dims);
            let v = a[t.min(last) * dims + d] as f64;
            *u = model.clamp_f64(j, v);
        }
    }
}

impl Controller for CuMppi {
    fn name(&self) -> &'static str {
        self.name
    }

    fn step(&mut self, state: &State, problem: &Problem<'_>) -> Result<Command> {
        check_state(state)?;
        let t0 = Instant::now();
        let cost = problem.cost;
        let mut rng = FastRng::for_block(mix_seed(self.seed, self.tick, 2), 0);

        // 1. Draw and place N bank trajectories, score them in parallel blocks.
        let n_req = self.params.samples;
        self.idx.clear();
        if self.params.redraw {
            match self.params.draw {
                CandidateDraw::Random => {
                    let drawn = self.bank.draw(n_req, &mut rng, &mut self.scratch);
                    self.idx.extend(drawn.iter().map(|&i| i as usize));
                }
                CandidateDraw::Window => {
                    let len = self.bank.len();
                    let start = rng.random_range(0..len);
                    self.idx
                        .extend((0..n_req.min(len)).map(|j| (start + j) % len));
                }
            }
        } else {
            self.idx.extend(0..n_req.min(self.bank.len()));
        }
        let n = self.idx.len();
        self.bank.check_place(&self.idx, state)?;
        self.pose = *state;
        let steps = self.core.steps().min(self.bank.steps());
        let dims = self.core.dims;
        self.evals.resize(n + 1, Eval::default());
        let level = self.core.rollouts.simd;
        let inline = run_inline(n);
        // With the fast path on the candidates are scored by its FMA kernel, from the packed
        // bank unless `cu.packed` is off.
        // The packed copy exists only where the fast path runs (see `new`); horizon, noise
        // generator and SIMD level are fixed at construction.
        let rows = match self.packed.as_deref() {
            Some(p) => {
                debug_assert_eq!(p.steps(), steps);
                Some(fast::CandidateRows::Packed(p))
            }
            None if fast_scoring(&self.core) => Some(fast::CandidateRows::Bank(&self.bank)),
            None => None,
        };
        let bank = &*self.bank;
        let idx = &self.idx[..];
        let evals = &mut self.evals[..n];
        let b = SAMPLE_BLOCK;
        match cost.lanes() {
            // J in SIMD lanes, each candidate placed in registers as it is scored
            // (bit-identical to placing, then the per-trajectory path); the placed states
            // are only written if `candidates` asks for them.
            Some(j) => {
                self.placed = OnceLock::new();
                self.diag.packed = matches!(rows, Some(fast::CandidateRows::Packed(_)));
                let work = |(ids, e): (&[usize], &mut [Eval])| {
                    if let Some(r) = rows {
                        fast::score_candidates(&j, r, ids, state, steps, e);
                    } else {
                        cost_placed_lanes_block(level, &j, bank, ids, state, steps, e);
                    }
                };
                if inline {
                    idx.chunks(b).zip(evals.chunks_mut(b)).for_each(work);
                } else {
                    idx.par_chunks(b)
                        .zip(evals.par_chunks_mut(b))
                        .for_each(work);
                }
            }
            // Cost terms that see controls: each block of candidates is placed, its controls
            // copied, and scored while it is still in cache.
            None => {
                self.diag.packed = false;
                // Last tick's buffer, for its allocation.
                let mut placed = self.placed.take().unwrap_or_default();
                placed.resize(n, steps);
                let stride = TrajBuffer::stride(steps);
                let bs = b * stride;
                let row = steps * dims;
                self.placed_u.resize(n * row, 0.0);
                let us = &mut self.placed_u[..];
                let data = placed.data_mut();
                // One block: (indices, placed states, controls), evaluations.
                type Block<'b> = ((&'b [usize], &'b mut [f32]), &'b mut [f32]);
                let work = |((ids_s, u), e): (Block<'_>, &mut [Eval])| {
                    let (ids, s) = ids_s;
                    bank.place_rows(ids, state, steps, s);
                    bank.copy_actions(ids, row, u);
                    cost_block(cost, steps, s, u, dims, e);
                };
                if inline {
                    idx.chunks(b)
                        .zip(data.chunks_mut(bs))
                        .zip(us.chunks_mut(b * row))
                        .zip(evals.chunks_mut(b))
                        .for_each(work);
                } else {
                    idx.par_chunks(b)
                        .zip(data.par_chunks_mut(bs))
                        .zip(us.par_chunks_mut(b * row))
                        .zip(evals.par_chunks_mut(b))
                        .for_each(work);
                }
                self.placed = OnceLock::from(placed);
            }
        }

        // 2. The previous optimum, shifted, as candidate N.
        let t_n = self.core.steps();
        let mut n_cand = n;
        if self.params.include_previous && self.has_prev {
            let prev = &self.prev;
            let model = &self.core.model;
            self.single.resize(1, t_n, dims);
            self.single.run(model, state, cost, |_, _, eps, ctl| {
                eps.fill(0.0);
                for (j, (c, &u)) in ctl.iter_mut().zip(prev).enumerate() {
                    *c = model.clamp_f32(j, u as f32);
                }
            });
            self.evals[n] = self.single.evals()[0];
            n_cand = n + 1;
        }

        // 3. Argmin with (optionally random) tie-breaking.
        let cands = &self.evals[..n_cand];
        let min = cands
            .iter()
            .map(|e| e.cost)
            .filter(|c| c.is_finite())
            .fold(f32::INFINITY, f32::min);
        self.ties.clear();
        if min.is_finite() {
            let tol = self.params.tie_tolerance as f32;
            self.ties.extend(
                cands
                    .iter()
                    .enumerate()
                    .filter(|(_, e)| e.cost <= min + tol)
                    .map(|(i, _)| i),
            );
        } else {
            self.ties.push(0);
        }
        let pick = if self.params.random_tie_break && self.ties.len() > 1 {
            self.ties[rng.random_range(0..self.ties.len())]
        } else {
            self.ties[0]
        };
        // No candidate at all (no bank draws, no previous optimum yet): keep the current
        // nominal (zeros after a reset).
        let selected_cost = cands.get(pick).map_or(f64::INFINITY, |e| e.cost as f64);
        if pick < n {
            self.set_nominal_from_bank(self.idx[pick]);
        } else if n_cand > n {
            self.core.u.copy_from_slice(&self.prev);
        }
        self.diag.selected = (pick < n_cand).then_some(pick);
        self.diag.selected_cost = selected_cost;
        self.diag.nominal.clear();
        self.diag.nominal.extend_from_slice(&self.core.u);
        let t_sel = t0.elapsed().as_nanos() as u64;

        // 4. MPPI around the selected nominal with fixed Sigma.
        let info = self
            .core
            .solve(state, cost, mix_seed(self.seed, self.tick, 0));
        self.core.record(state, &info, &mut self.diag);
        let cmd = self.core.command(self.diag.all_collided);
        self.prev.copy_from_slice(&self.core.u);
        shift_by_dims(&mut self.prev, dims, self.shift);
        self.has_prev = true;
        self.tick += 1;
        self.diag.rollouts = (n_cand - n) + self.core.samples * self.core.iterations;
        self.diag.placed = n;
        self.diag.timing.select_ns = t_sel;
        self.diag.timing.total_ns = t0.elapsed().as_nanos() as u64;
        Ok(cmd)
    }

    fn diagnostics(&self) -> &Diagnostics {
        &self.diag
    }

    fn samples(&self) -> &TrajBuffer {
        self.core.sample_states()
    }

    fn candidates(&self) -> Option<&TrajBuffer> {
        Some(self.placed.get_or_init(|| {
            let mut out = TrajBuffer::new(0, self.core.steps().min(self.bank.steps()));
            // The last tick checked its indices and pose (none before the first tick).
            let placed = self
                .bank
                .place_prefix(&self.idx, &self.pose, self.core.steps(), &mut out);
            debug_assert!(placed.is_ok(), "{placed:?}");
            out
        }))
    }

    fn reset(&mut self) {
        self.core.reset_controls();
        self.prev.copy_from_slice(&self.core.u);
        self.has_prev = false;
        self.tick = 0;
        self.scratch.clear();
    }

    fn model(&self) -> &RolloutModel {
        &self.core.model
    }
}
