//! MPPI (Williams et al.): Gaussian steering noise around a nominal, softmax weights with
//! temperature lambda, weighted-average update, clamping to the steering limit, warm start by
//! shifting. [`MppiCore`] is the MPPI stage that log-MPPI and the CU variants reuse.

use super::noise::{FastRng, Noise};
use super::rollout::{softmax_weights, RolloutModel, Rollouts, TrajBuffer};
use super::{
    check_state, mix_seed, shift_by, Command, Controller, ControllerConfig, Diagnostics, Problem,
    UpdateRule,
};
use crate::cost::Cost;
use crate::dynamics::State;
use crate::error::Result;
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
    /// Noise distribution.
    pub noise: Noise,
    /// Iterations per solve.
    pub iterations: usize,
    /// Sample 0 is noise-free.
    pub zero_noise_sample: bool,
    /// Update rule.
    pub update: UpdateRule,
    /// gamma of the control cost (0 = off).
    pub control_cost: f64,
    /// The control sequence (nominal before, solution after a solve), rad.
    pub u: Vec<f64>,
    /// The sample workspace.
    pub rollouts: Rollouts,
    weights: Vec<f64>,
    acc: Vec<f64>,
    uf: Vec<f32>,
}

impl MppiCore {
    /// A core from `cfg`'s model and MPPI sections with the given noise.
    pub fn new(cfg: &ControllerConfig, noise: Noise) -> Result<Self> {
        cfg.mppi.validate()?;
        let model = cfg.model.build()?;
        let t = cfg.model.steps;
        let k = cfg.mppi.samples;
        Ok(Self {
            model,
            samples: k,
            lambda: cfg.mppi.lambda,
            noise,
            iterations: cfg.mppi.iterations,
            zero_noise_sample: cfg.mppi.zero_noise_sample,
            update: cfg.mppi.update,
            control_cost: cfg.mppi.control_cost,
            u: vec![0.0; t],
            rollouts: Rollouts::new(k, t),
            weights: Vec::with_capacity(k),
            acc: vec![0.0; t],
            uf: vec![0.0; t],
        })
    }

    /// Horizon T.
    pub fn steps(&self) -> usize {
        self.u.len()
    }

    /// Run `iterations` MPPI updates of `self.u` from `x0`, noise seeded by `seed`.
    pub fn solve(&mut self, x0: &State, cost: &dyn Cost, seed: u64) -> SolveInfo {
        let t_n = self.u.len();
        let max = self.model.max_steer as f32;
        let mut info = SolveInfo {
            min_cost: f64::INFINITY,
            effective_samples: 0.0,
            collision_fraction: 0.0,
            rollout_ns: 0,
            update_ns: 0,
        };
        self.rollouts.resize(self.samples, t_n);
        for it in 0..self.iterations {
            let t0 = Instant::now();
            for (f, &u) in self.uf.iter_mut().zip(&self.u) {
                *f = u as f32;
            }
            let uf = &self.uf;
            let noise = self.noise;
            let zero = self.zero_noise_sample;
            let s = mix_seed(seed, it as u64, 1);
            self.rollouts
                .run(&self.model, x0, cost, |b, first, eps, ctl| {
                    let mut rng = FastRng::for_block(s, b);
                    for (i, (e, c)) in eps.chunks_mut(t_n).zip(ctl.chunks_mut(t_n)).enumerate() {
                        let z = zero && first + i == 0;
                        for t in 0..t_n {
                            let n = if z { 0.0 } else { noise.sample(&mut rng) };
                            e[t] = n;
                            c[t] = (uf[t] + n).clamp(-max, max);
                        }
                    }
                });
            let t1 = Instant::now();
            if self.control_cost > 0.0 {
                let var = self.noise.effective_std().powi(2).max(1e-12);
                let coef = self.control_cost * self.lambda / var;
                let k = self.samples;
                let eps = &self.rollouts.noise[..k * t_n];
                for (e, row) in self.rollouts.evals[..k].iter_mut().zip(eps.chunks(t_n)) {
                    let dot: f64 = row.iter().zip(uf).map(|(&n, &u)| n as f64 * u as f64).sum();
                    e.cost += (coef * dot) as f32;
                }
            }
            let evals = self.rollouts.evals();
            let (min, ess) = softmax_weights(evals, self.lambda, &mut self.weights);
            let collided = evals.iter().filter(|e| e.collided).count();
            self.acc.fill(0.0);
            let k = self.samples;
            let (eps, ctl) = match self.update {
                UpdateRule::Raw => (&self.rollouts.noise[..k * t_n], None),
                UpdateRule::Clipped => (&self.rollouts.controls[..k * t_n], Some(uf)),
            };
            for (w, row) in self.weights.iter().zip(eps.chunks(t_n)) {
                // Negligible weights (their total effect is below K * 1e-12 rad) are skipped.
                if *w < 1e-12 {
                    continue;
                }
                for t in 0..t_n {
                    let d = match ctl {
                        Some(uf) => row[t] - uf[t],
                        None => row[t],
                    };
                    self.acc[t] += w * d as f64;
                }
            }
            let m = self.model.max_steer;
            for (u, a) in self.u.iter_mut().zip(&self.acc) {
                *u = (*u + a).clamp(-m, m);
            }
            info.min_cost = min;
            info.effective_samples = ess;
            info.collision_fraction = collided as f64 / k as f64;
            info.rollout_ns += (t1 - t0).as_nanos() as u64;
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
        for &u in &self.u {
            s = self.model.step(&s, u);
            diag.optimal_states.push(s);
        }
        diag.min_cost = info.min_cost;
        diag.effective_samples = info.effective_samples;
        diag.collision_fraction = info.collision_fraction;
        diag.all_collided = info.collision_fraction >= 1.0;
        diag.timing.rollout_ns = info.rollout_ns;
        diag.timing.update_ns = info.update_ns;
    }

    /// The command for the current solution.
    pub fn command(&self) -> Command {
        let steering = self.u.first().copied().unwrap_or(0.0);
        Command {
            steering: if steering.is_finite() { steering } else { 0.0 },
            speed: self.model.speed,
        }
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
        Self::with_noise(cfg, Noise::gaussian(cfg.mppi.std()), "mppi")
    }

    /// MPPI with an arbitrary noise distribution and report name.
    pub fn with_noise(cfg: &ControllerConfig, noise: Noise, name: &'static str) -> Result<Self> {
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
        let cmd = self.core.command();
        if self.warm_start {
            shift_by(&mut self.core.u, self.shift);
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
        &self.core.rollouts.states
    }

    fn reset(&mut self) {
        self.core.u.fill(0.0);
        self.tick = 0;
    }
}
