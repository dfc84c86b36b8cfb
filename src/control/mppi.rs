//! MPPI (Williams et al.): Gaussian steering noise around a nominal, softmax weights with
//! temperature lambda, weighted-average update, clamping to the steering limit, warm start by
//! shifting. [`MppiCore`] is the MPPI stage that log-MPPI and the CU variants reuse.

use super::fast::{self, FastBatch};
use super::noise::{counter_normals, FastRng, Noise, NoiseRng};
use super::rollout::{softmax_weights, RolloutModel, Rollouts, TrajBuffer};
use super::{
    check_state, mix_seed, shift_by_dims, Command, Controller, ControllerConfig, Diagnostics,
    Fallback, Problem, UpdateRule,
};
use crate::cost::Cost;
use crate::dynamics::{State, MAX_CONTROLS};
use crate::error::Result;
use std::sync::OnceLock;
use std::time::Instant;

/// Outcome of one [`MppiCore::solve`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolveInfo {
    /// Lowest sampled cost (last iteration).
    pub min_cost: f64,
    /// Effective sample size of the last weights.
    pub effective_samples: f64,
    /// Fraction of samples that collided (last iteration).
    pub collision_fraction: f64,
    /// Time in noise + rollout + cost (ns).
    pub rollout_ns: u64,
    /// Time in weights + update (ns).
    pub update_ns: u64,
    /// The noise part of `rollout_ns` (summed over sample blocks), ns.
    pub noise_ns: u64,
    /// The last batch drew its noise inside the fused rollout ([`fast::noise_fused`]).
    pub noise_in_rollout: bool,
}

/// What [`MppiCore::sample_states`] needs to replay the last fast batch's sample states: its
/// start, noise std and SIMD level, and the generator and seed to draw its normals again
/// when they were drawn inside the rollout (ARS) rather than into the noise buffer.
#[derive(Debug, Clone, Copy)]
struct FastBatchInfo {
    x0: State,
    sigma: [f32; 2],
    level: crate::simd::SimdLevel,
    redraw: Option<(crate::sampler::noise::CounterRng, u64)>,
}

/// The MPPI stage: sample around `u`, roll out, weight, update `u` in place.
#[derive(Debug, Clone)]
pub struct MppiCore {
    /// Rollout model (also the steering limit).
    pub model: RolloutModel,
    /// Samples K.
    pub samples: usize,
    /// Temperature.
    pub lambda: f64,
    /// Noise distribution of each control entry (entry 1 unused by one-control vehicles).
    pub noise: [Noise; MAX_CONTROLS],
    /// Iterations per solve.
    pub iterations: usize,
    /// Sample 0 is noise-free.
    pub zero_noise_sample: bool,
    /// Update rule.
    pub update: UpdateRule,
    /// gamma of the control cost (0 = off).
    pub control_cost: f64,
    /// The control sequence (nominal before, solution after a solve), flattened
    /// `u[t * dims + d]`.
    pub u: Vec<f64>,
    /// Control entries per step.
    pub dims: usize,
    /// What to command when every sample collides or the solution is not finite.
    pub fallback: Fallback,
    /// The sample workspace (its `simd` field picks the SIMD level).
    pub rollouts: Rollouts,
    /// The noise generator.
    pub noise_rng: NoiseRng,
    weights: Vec<f64>,
    acc: Vec<f64>,
    uf: Vec<f32>,
    /// Per-entry noise std and control bounds of one sample row (the Philox fill).
    sig_row: Vec<f32>,
    lo_row: Vec<f32>,
    hi_row: Vec<f32>,
    /// Lane-major deviations and f32 weights of the AVX2 fast path ([`super::fast`]).
    dev: Vec<f32>,
    costs32: Vec<f32>,
    /// Start state and noise std of the last batch when it ran on the fast path, which does
    /// not write the sample states ([`MppiCore::sample_states`] replays them on demand).
    fast_batch: Option<FastBatchInfo>,
    /// The replayed sample states of the last fast batch.
    replayed: OnceLock<TrajBuffer>,
}

impl MppiCore {
    /// A core from `cfg`'s vehicle, model and MPPI sections with the given noise per control
    /// entry.
    pub fn new(cfg: &ControllerConfig, noise: [Noise; MAX_CONTROLS]) -> Result<Self> {
        cfg.mppi.validate()?;
        let model = cfg.rollout_model()?;
        let dims = model.dims();
        let t = cfg.model.steps;
        let k = cfg.mppi.samples;
        let n = t * dims;
        let mut u = vec![0.0; n];
        initial_controls(&model, &mut u);
        Ok(Self {
            model,
            samples: k,
            lambda: cfg.mppi.lambda,
            noise,
            iterations: cfg.mppi.iterations,
            zero_noise_sample: cfg.mppi.zero_noise_sample,
            update: cfg.mppi.update,
            control_cost: cfg.mppi.control_cost,
            u,
            dims,
            fallback: cfg.mppi.fallback,
            rollouts: {
                let mut r = Rollouts::new(k, t, dims);
                if let Some(level) = cfg.mppi.simd {
                    r.simd = level.or_supported();
                }
                r
            },
            noise_rng: cfg.mppi.noise_rng,
            weights: Vec::with_capacity(k),
            acc: vec![0.0; n],
            uf: vec![0.0; n],
            sig_row: Vec::new(),
            lo_row: Vec::new(),
            hi_row: Vec::new(),
            dev: Vec::new(),
            costs32: Vec::new(),
            fast_batch: None,
            replayed: OnceLock::new(),
        })
    }

    /// Horizon T.
    pub fn steps(&self) -> usize {
        self.u.len() / self.dims
    }

    /// Reset the control sequence to the initial nominal (zero steering, and for speed
    /// controls the admissible speed closest to zero... see [`initial_controls`]).
    pub fn reset_controls(&mut self) {
        initial_controls(&self.model, &mut self.u);
    }

    /// The states of the last iteration's samples (`K` trajectories of `T + 1` states). On
    /// the fast path ([`super::fast`]) they are not written by the step and are rebuilt here
    /// from the noise the first time they are asked for after a solve.
    pub fn sample_states(&self) -> &TrajBuffer {
        match self.fast_batch {
            None => &self.rollouts.states,
            Some(f) => self.replayed.get_or_init(|| {
                let mut b = TrajBuffer::new(self.samples, self.steps());
                // ARS drawn inside the rollout left no noise buffer: draw it again.
                let redrawn = f.redraw.map(|(gen, seed)| {
                    fast::redraw_normals(gen, seed, self.samples, self.steps() * self.dims)
                });
                fast::replay_states(
                    f.level,
                    &self.model,
                    f.x0,
                    &self.uf,
                    f.sigma,
                    self.zero_noise_sample,
                    redrawn.as_deref().unwrap_or(&self.rollouts.noise),
                    &mut b,
                );
                b
            }),
        }
    }

    /// Run `iterations` MPPI updates of `self.u` from `x0`, noise seeded by `seed`.
    pub fn solve(&mut self, x0: &State, cost: &dyn Cost, seed: u64) -> SolveInfo {
        let dims = self.dims;
        let t_n = self.steps();
        let row = t_n * dims;
        let mut info = SolveInfo {
            min_cost: f64::INFINITY,
            effective_samples: 0.0,
            collision_fraction: 0.0,
            rollout_ns: 0,
            update_ns: 0,
            noise_ns: 0,
            noise_in_rollout: false,
        };
        self.rollouts.resize(self.samples, t_n, dims);
        self.fast_batch = None;
        self.replayed = OnceLock::new();
        for it in 0..self.iterations {
            let t0 = Instant::now();
            for (f, &u) in self.uf.iter_mut().zip(&self.u) {
                *f = u as f32;
            }
            let uf = &self.uf;
            let noise = self.noise;
            let zero = self.zero_noise_sample;
            let model = &self.model;
            let s = mix_seed(seed, it as u64, 1);
            let level = self.rollouts.simd;
            let two = noise[..dims].iter().any(|n| n.needs_two_normals());
            let rng_kind = self.noise_rng;
            if rng_kind.counter().is_some() {
                self.sig_row.clear();
                self.lo_row.clear();
                self.hi_row.clear();
                for j in 0..row {
                    let d = if dims == 1 { 0 } else { j % dims };
                    self.sig_row.push(match self.noise[d] {
                        Noise::Gaussian { sigma } => sigma,
                        Noise::NormalLogNormal { sigma, .. } => sigma,
                    });
                    self.lo_row.push(self.model.lo[d]);
                    self.hi_row.push(self.model.hi[d]);
                }
            }
            let lanes_cost = cost.lanes();
            let fast_cost = match rng_kind.counter() {
                Some(gen) if !two && self.control_cost <= 0.0 && fast::runs(level) => {
                    lanes_cost.map(|j| (gen, j))
                }
                _ => None,
            };
            if let Some((rng, j)) = fast_cost {
                // The AVX2 fast path: fused noise, rollout and J, then vectorised weights and
                // update (same results to a tolerance, see `control::fast`).
                let sigma = |d: usize| match noise[d] {
                    Noise::Gaussian { sigma } => sigma,
                    Noise::NormalLogNormal { sigma, .. } => sigma,
                };
                let p = FastBatch {
                    model: &self.model,
                    x0: *x0,
                    steps: t_n,
                    uf: &self.uf,
                    sigma: [sigma(0), sigma(1)],
                    clipped: matches!(self.update, UpdateRule::Clipped),
                    zero_first: zero,
                    seed: s,
                    rng,
                    cost: &j,
                    level,
                };
                fast::run(&mut self.rollouts, &p, &mut self.dev);
                let in_rollout = fast::noise_fused(rng, level);
                self.fast_batch = Some(FastBatchInfo {
                    x0: *x0,
                    sigma: p.sigma,
                    level,
                    redraw: in_rollout.then_some((rng, s)),
                });
                info.noise_in_rollout = in_rollout;
                let t1 = Instant::now();
                let k = self.samples;
                let evals = self.rollouts.evals();
                let collided = evals.iter().filter(|e| e.collided).count();
                self.acc.fill(0.0);
                let (min, ess) = match fast::weights_update(
                    level,
                    evals,
                    self.lambda,
                    row,
                    &self.dev,
                    &mut self.costs32,
                    &mut self.acc,
                ) {
                    Some(r) => r,
                    None => {
                        // No finite cost: the reference weights (uniform).
                        let r = softmax_weights(evals, self.lambda, &mut self.weights);
                        for (i, w) in self.weights.iter().enumerate() {
                            let base = (i / fast::GROUP) * row * fast::GROUP + i % fast::GROUP;
                            for (j, a) in self.acc.iter_mut().enumerate() {
                                *a += w * self.dev[base + j * fast::GROUP] as f64;
                            }
                        }
                        r
                    }
                };
                for (j, (u, a)) in self.u.iter_mut().zip(&self.acc).enumerate() {
                    *u = self.model.clamp_f64(j, *u + a);
                }
                info.min_cost = min;
                info.effective_samples = ess;
                info.collision_fraction = collided as f64 / k as f64;
                info.rollout_ns += (t1 - t0).as_nanos() as u64;
                info.noise_ns += self.rollouts.timing.fill_ns;
                info.update_ns += t1.elapsed().as_nanos() as u64;
                continue;
            }
            self.fast_batch = None;
            let (sig_row, lo_row, hi_row) = (&self.sig_row, &self.lo_row, &self.hi_row);
            self.rollouts
                .run(&self.model, x0, cost, |b, first, eps, ctl| {
                    match rng_kind.counter() {
                        None => {
                            let mut rng = FastRng::for_block(s, b);
                            for (i, (e, c)) in
                                eps.chunks_mut(row).zip(ctl.chunks_mut(row)).enumerate()
                            {
                                let z = zero && first + i == 0;
                                for j in 0..row {
                                    let d = if dims == 1 { 0 } else { j % dims };
                                    let n = if z { 0.0 } else { noise[d].sample(&mut rng) };
                                    e[j] = n;
                                    c[j] = model.clamp_f32(j, uf[j] + n);
                                }
                            }
                        }
                        Some(gen) => {
                            // Block b's normals (stream 0), and for log-normal noise the
                            // multipliers' normals (stream 1) parked in `ctl` until combined.
                            counter_normals(gen, level, s, b as u64, 0, row, eps);
                            if two {
                                counter_normals(gen, level, s, b as u64, 1, row, ctl);
                            }
                            for (i, (e, c)) in
                                eps.chunks_mut(row).zip(ctl.chunks_mut(row)).enumerate()
                            {
                                let z = zero && first + i == 0;
                                if z {
                                    e.fill(0.0);
                                } else if two {
                                    for j in 0..row {
                                        let d = if dims == 1 { 0 } else { j % dims };
                                        e[j] = noise[d].from_normals(e[j], c[j]);
                                    }
                                } else {
                                    // Gaussian: a plain vectorisable loop over per-entry stds.
                                    for (e, &sig) in e.iter_mut().zip(sig_row) {
                                        *e *= sig;
                                    }
                                }
                                // clamp as max / min (the same for the finite values here);
                                // zipped, so no bounds checks and the loop vectorises.
                                let bounds = lo_row.iter().zip(hi_row);
                                for (((c, &e), &u), (&lo, &hi)) in
                                    c.iter_mut().zip(e.iter()).zip(uf).zip(bounds)
                                {
                                    *c = (u + e).max(lo).min(hi);
                                }
                            }
                        }
                    }
                });
            let t1 = Instant::now();
            if self.control_cost > 0.0 {
                let mut coef = [0.0f64; MAX_CONTROLS];
                for (d, c) in coef.iter_mut().enumerate().take(dims) {
                    let var = self.noise[d].effective_std().powi(2).max(1e-12);
                    *c = self.control_cost * self.lambda / var;
                }
                let k = self.samples;
                let eps = &self.rollouts.noise[..k * row];
                for (e, r) in self.rollouts.evals[..k].iter_mut().zip(eps.chunks(row)) {
                    let mut dot = [0.0f64; MAX_CONTROLS];
                    for (j, (&n, &u)) in r.iter().zip(uf).enumerate() {
                        dot[if dims == 1 { 0 } else { j % dims }] += n as f64 * u as f64;
                    }
                    let total: f64 = if dims == 1 {
                        coef[0] * dot[0]
                    } else {
                        (0..dims).map(|d| coef[d] * dot[d]).sum()
                    };
                    e.cost += total as f32;
                }
            }
            let evals = self.rollouts.evals();
            let (min, ess) = softmax_weights(evals, self.lambda, &mut self.weights);
            let collided = evals.iter().filter(|e| e.collided).count();
            self.acc.fill(0.0);
            let k = self.samples;
            let (eps, ctl) = match self.update {
                UpdateRule::Raw => (&self.rollouts.noise[..k * row], None),
                UpdateRule::Clipped => (&self.rollouts.controls[..k * row], Some(uf)),
            };
            for (w, r) in self.weights.iter().zip(eps.chunks(row)) {
                // Negligible weights (their total effect is below K * 1e-12) are skipped.
                if *w < 1e-12 {
                    continue;
                }
                for j in 0..row {
                    let d = match ctl {
                        Some(uf) => r[j] - uf[j],
                        None => r[j],
                    };
                    self.acc[j] += w * d as f64;
                }
            }
            for (j, (u, a)) in self.u.iter_mut().zip(&self.acc).enumerate() {
                *u = self.model.clamp_f64(j, *u + a);
            }
            info.min_cost = min;
            info.effective_samples = ess;
            info.collision_fraction = collided as f64 / k as f64;
            info.rollout_ns += (t1 - t0).as_nanos() as u64;
            info.noise_ns += self.rollouts.timing.fill_ns;
            info.update_ns += t1.elapsed().as_nanos() as u64;
        }
        info
    }

    /// Fill the solution part of `diag` (optimal controls, predicted states, weights summary).
    pub fn record(&self, x0: &State, info: &SolveInfo, diag: &mut Diagnostics) {
        diag.optimal.clear();
        diag.optimal.extend_from_slice(&self.u);
        diag.optimal_states.clear();
        let mut s = *x0;
        diag.optimal_states.push(s);
        for u in self.u.chunks(self.dims) {
            s = self.model.step(&s, u);
            diag.optimal_states.push(s);
        }
        diag.min_cost = info.min_cost;
        diag.effective_samples = info.effective_samples;
        diag.collision_fraction = info.collision_fraction;
        diag.all_collided = info.collision_fraction >= 1.0;
        diag.timing.rollout_ns = info.rollout_ns;
        diag.timing.update_ns = info.update_ns;
        diag.timing.noise_ns = info.noise_ns;
        diag.timing.noise_in_rollout = info.noise_in_rollout;
    }

    /// The command for the current solution: its first control, or the configured
    /// [`Fallback`] when every sample of the last solve collided (`all_collided`) or the
    /// solution is not finite.
    pub fn command(&self, all_collided: bool) -> Command {
        Command::from_solution(
            &self.model.vehicle,
            &self.u[..self.dims],
            all_collided,
            self.fallback,
        )
    }
}

/// The nominal a controller starts from: zero angular control and, for a speed control, the
/// fastest forward speed (the vehicle must move to be steered).
pub fn initial_controls(model: &RolloutModel, u: &mut [f64]) {
    let dims = model.dims();
    let (lo, hi) = model.vehicle.bounds();
    for (j, v) in u.iter_mut().enumerate() {
        *v = if dims == 2 && j % 2 == 1 {
            if hi[1] > 0.0 {
                hi[1]
            } else {
                lo[1]
            }
        } else {
            0.0
        };
    }
}

/// MPPI with a warm-started nominal; with log-normal noise this is log-MPPI ([`super::LogMppi`]).
#[derive(Debug, Clone)]
pub struct Mppi {
    core: MppiCore,
    name: &'static str,
    seed: u64,
    warm_start: bool,
    shift: f64,
    tick: u64,
    diag: Diagnostics,
}

impl Mppi {
    /// Gaussian MPPI from `cfg` (`model` and `mppi` sections).
    pub fn new(cfg: &ControllerConfig) -> Result<Self> {
        Self::with_noise(cfg, cfg.mppi.gaussian_noise(), "mppi")
    }

    /// MPPI with an arbitrary noise distribution per control entry and report name.
    pub fn with_noise(
        cfg: &ControllerConfig,
        noise: [Noise; MAX_CONTROLS],
        name: &'static str,
    ) -> Result<Self> {
        Ok(Self {
            core: MppiCore::new(cfg, noise)?,
            name,
            seed: cfg.seed,
            warm_start: cfg.mppi.warm_start,
            shift: cfg.model.shift(),
            tick: 0,
            diag: Diagnostics::default(),
        })
    }

    /// The MPPI stage (nominal, workspace).
    pub fn core(&self) -> &MppiCore {
        &self.core
    }
}

impl Controller for Mppi {
    fn name(&self) -> &'static str {
        self.name
    }

    fn step(&mut self, state: &State, problem: &Problem<'_>) -> Result<Command> {
        check_state(state)?;
        let t0 = Instant::now();
        self.diag.nominal.clear();
        self.diag.nominal.extend_from_slice(&self.core.u);
        let info = self
            .core
            .solve(state, problem.cost, mix_seed(self.seed, self.tick, 0));
        self.core.record(state, &info, &mut self.diag);
        let cmd = self.core.command(self.diag.all_collided);
        if self.warm_start {
            shift_by_dims(&mut self.core.u, self.core.dims, self.shift);
        }
        self.tick += 1;
        self.diag.rollouts = self.core.samples * self.core.iterations;
        self.diag.selected = None;
        self.diag.timing.select_ns = 0;
        self.diag.timing.total_ns = t0.elapsed().as_nanos() as u64;
        Ok(cmd)
    }

    fn diagnostics(&self) -> &Diagnostics {
        &self.diag
    }

    fn samples(&self) -> &TrajBuffer {
        self.core.sample_states()
    }

    fn reset(&mut self) {
        self.core.reset_controls();
        self.tick = 0;
    }

    fn model(&self) -> &RolloutModel {
        &self.core.model
    }
}
