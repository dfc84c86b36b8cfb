//! SVG-MPPI (Honda et al.), following the reference C++ controller (peers.md sec. 6):
//!
//! 1. Guide particles (1 by default, persistent across ticks) are transported by
//!    `iterations` SVGD steps. Each step estimates the gradient of the log posterior at a guide
//!    from `grad_samples` MPPI samples around it (cost plus `grad_lambda` times a quadratic
//!    pull towards the previous solution), and moves the guide by `step_size` times the kernel-
//!    weighted gradient (with one guide the kernel terms vanish). Every iterate and its cost is
//!    recorded.
//! 2. Covariance adaptation: per step t, a Gaussian is fitted (Guo's weighted log-quadratic
//!    least squares) to the recorded guide values weighted by softmax(-cost / fitting_lambda);
//!    the result is clamped to `[min_cov, max_cov]`. Quirk (on by default): the fitted *std* is
//!    used as the variance.
//! 3. The final MPPI stage samples `samples` sequences around the previous solution with those
//!    variances (a `non_biased_rate` fraction around zero), adds the control-cost term
//!    `lambda (1 - alpha) (U_prev - U_guide)^T Sigma^-1 V`, and takes the softmax-weighted mean.
//!    Quirk (on by default): the solution is not shifted between ticks.

use super::noise::FastRng;
use super::rollout::{softmax_costs, RolloutModel, Rollouts, TrajBuffer};
use super::{
    check_state, initial_controls, mix_seed, shift_by_dims, Command, Controller, ControllerConfig,
    Diagnostics, Fallback, Problem, SvgParams,
};
use crate::cost::Cost;
use crate::dynamics::State;
use crate::error::Result;
use crate::sampler::block_rng;
use rand_distr::{Distribution, StandardNormal};
use std::time::Instant;

/// SVG-MPPI controller.
#[derive(Debug, Clone)]
pub struct SvgMppi {
    p: SvgParams,
    model: RolloutModel,
    fallback: Fallback,
    seed: u64,
    shift: f64,
    tick: u64,
    steps: usize,
    dims: usize,
    /// The initial nominal (zero steering, top speed), the guides' first centre.
    init: Vec<f64>,
    /// Initial per-entry variance (`steer_cov`, `speed_cov`).
    base_var: Vec<f64>,
    /// Per-entry std and inverse variance of the gradient-estimate samples.
    grad_std: Vec<f64>,
    inv_grad_cov: Vec<f64>,
    u_prev: Vec<f64>,
    /// Guides, `guides[m * T + t]`.
    guides: Vec<f64>,
    guides_ready: bool,
    grads: Vec<f64>,
    guide_costs: Vec<f64>,
    hist_u: Vec<f64>,
    hist_cost: Vec<f64>,
    var: Vec<f64>,
    grad_ro: Rollouts,
    guide_ro: Rollouts,
    main: Rollouts,
    costs: Vec<f64>,
    weights: Vec<f64>,
    phi: Vec<f64>,
    std: Vec<f64>,
    coef: Vec<f64>,
    u: Vec<f64>,
    diag: Diagnostics,
}

impl SvgMppi {
    /// SVG-MPPI from `cfg` (`model` and `svg` sections).
    pub fn new(cfg: &ControllerConfig) -> Result<Self> {
        cfg.svg.validate()?;
        let model = cfg.rollout_model()?;
        let p = cfg.svg;
        let t = cfg.model.steps;
        let dims = model.dims();
        let n = t * dims;
        let m = p.guides;
        let mut init = vec![0.0; n];
        initial_controls(&model, &mut init);
        let per_dim = |a: f64, b: f64| -> Vec<f64> {
            (0..n).map(|j| if j % dims == 0 { a } else { b }).collect()
        };
        let base_var = per_dim(p.steer_cov, p.speed_cov);
        Ok(Self {
            p,
            model,
            fallback: cfg.mppi.fallback,
            seed: cfg.seed,
            shift: cfg.model.shift(),
            tick: 0,
            steps: t,
            dims,
            grad_std: per_dim(p.grad_cov.sqrt(), p.speed_cov.sqrt()),
            inv_grad_cov: per_dim(1.0 / p.grad_cov, 1.0 / p.speed_cov),
            u_prev: init.clone(),
            guides: vec![0.0; m * n],
            guides_ready: false,
            grads: vec![0.0; m * n],
            guide_costs: vec![0.0; m],
            hist_u: Vec::with_capacity(p.iterations * m * n),
            hist_cost: Vec::with_capacity(p.iterations * m),
            var: base_var.clone(),
            base_var,
            init,
            grad_ro: Rollouts::new(p.grad_samples, t, dims),
            guide_ro: Rollouts::new(m, t, dims),
            main: Rollouts::new(p.samples, t, dims),
            costs: Vec::with_capacity(p.samples.max(p.grad_samples)),
            weights: Vec::with_capacity(p.samples.max(p.grad_samples)),
            phi: vec![0.0; m * n],
            std: vec![0.0; n],
            coef: vec![0.0; n],
            u: vec![0.0; n],
            diag: Diagnostics::default(),
        })
    }

    /// Per-step variances used by the last final stage.
    pub fn variances(&self) -> &[f64] {
        &self.var
    }

    /// Sample `ro` around `mean` with per-step std `std` (the last `rate` fraction around 0).
    #[allow(clippy::too_many_arguments)]
    fn sample(
        model: &RolloutModel,
        ro: &mut Rollouts,
        x0: &State,
        cost: &dyn Cost,
        mean: &[f64],
        std: &[f64],
        rate: f64,
        seed: u64,
    ) {
        let n_u = mean.len();
        let k = ro.len();
        let biased = k - ((k as f64 * rate).floor() as usize).min(k);
        ro.run(model, x0, cost, |b, first, eps, ctl| {
            let mut rng = FastRng::for_block(seed, b);
            for (i, (e, c)) in eps.chunks_mut(n_u).zip(ctl.chunks_mut(n_u)).enumerate() {
                let around = first + i < biased;
                for j in 0..n_u {
                    let z: f32 = StandardNormal.sample(&mut rng);
                    let n = z * std[j] as f32;
                    e[j] = n;
                    let m = if around { mean[j] as f32 } else { 0.0 };
                    c[j] = model.clamp_f32(j, m + n);
                }
            }
        });
    }

    /// Guide transport (step 1); fills the history. Returns the index of the best guide.
    fn transport(&mut self, x0: &State, cost: &dyn Cost) -> usize {
        let (t_n, m_n) = (self.steps * self.dims, self.p.guides);
        let dims = self.dims;
        if !self.guides_ready || !self.p.persistent_guides {
            let mut rng = block_rng(mix_seed(self.seed, self.tick, 3), 0);
            for m in 0..m_n {
                for t in 0..t_n {
                    let z: f64 = StandardNormal.sample(&mut rng);
                    let base = if self.guides_ready {
                        self.u_prev[t]
                    } else {
                        self.init[t]
                    };
                    // With one guide restarted at the previous solution, no jitter is needed.
                    let jitter = if self.guides_ready && m_n == 1 {
                        0.0
                    } else {
                        self.base_var[t].sqrt() * z
                    };
                    self.guides[m * t_n + t] = base + jitter;
                }
            }
            self.guides_ready = true;
        }
        self.hist_u.clear();
        self.hist_cost.clear();
        self.std.copy_from_slice(&self.grad_std);
        let inv_gc = 1.0 / self.p.grad_cov;
        self.grad_ro.resize(self.p.grad_samples, self.steps, dims);
        for it in 0..self.p.iterations {
            for m in 0..m_n {
                let seed = mix_seed(self.seed, self.tick, 100 + (it * m_n + m) as u64);
                let guide = &self.guides[m * t_n..(m + 1) * t_n];
                Self::sample(
                    &self.model,
                    &mut self.grad_ro,
                    x0,
                    cost,
                    guide,
                    &self.std,
                    self.p.non_biased_rate,
                    seed,
                );
                let k = self.grad_ro.len();
                self.costs.clear();
                for (e, v) in self
                    .grad_ro
                    .evals()
                    .iter()
                    .zip(self.grad_ro.controls.chunks(t_n))
                    .take(k)
                {
                    // One control: the reference's operation order (bit-identical results).
                    let c = if dims == 1 {
                        let pull: f64 = v
                            .iter()
                            .zip(&self.u_prev)
                            .map(|(&vj, &u)| (u - vj as f64).powi(2))
                            .sum();
                        e.cost as f64 + self.p.grad_lambda * pull * inv_gc
                    } else {
                        let pull: f64 = v
                            .iter()
                            .zip(&self.u_prev)
                            .zip(&self.inv_grad_cov)
                            .map(|((&vj, &u), &ic)| (u - vj as f64).powi(2) * ic)
                            .sum();
                        e.cost as f64 + self.p.grad_lambda * pull
                    };
                    self.costs.push(c);
                }
                softmax_costs(&self.costs, self.p.grad_lambda, &mut self.weights);
                let grad = &mut self.grads[m * t_n..(m + 1) * t_n];
                grad.fill(0.0);
                for (w, v) in self.weights.iter().zip(self.grad_ro.controls.chunks(t_n)) {
                    for t in 0..t_n {
                        grad[t] += w * (v[t] as f64 - guide[t]) * self.inv_grad_cov[t];
                    }
                }
            }
            svgd_direction(&self.guides, &self.grads, m_n, t_n, &mut self.phi);
            for (g, d) in self.guides.iter_mut().zip(&self.phi) {
                *g += self.p.step_size * d;
            }
            // Score the moved guides and record them.
            self.guide_ro.resize(m_n, self.steps, dims);
            let guides = &self.guides;
            let model = &self.model;
            self.guide_ro.run(model, x0, cost, |_, first, eps, ctl| {
                eps.fill(0.0);
                let n = ctl.len();
                let src = &guides[first * t_n..first * t_n + n];
                for (j, (c, &g)) in ctl.iter_mut().zip(src).enumerate() {
                    *c = model.clamp_f32(j, g as f32);
                }
            });
            for m in 0..m_n {
                let c = self.guide_ro.evals()[m].cost as f64;
                self.guide_costs[m] = c;
                self.hist_cost.push(c);
                self.hist_u
                    .extend_from_slice(&self.guides[m * t_n..(m + 1) * t_n]);
            }
        }
        (0..m_n)
            .min_by(|&a, &b| self.guide_costs[a].total_cmp(&self.guide_costs[b]))
            .unwrap_or(0)
    }

    /// Covariance adaptation (step 2).
    fn adapt(&mut self) {
        let t_n = self.steps * self.dims;
        if !self.p.covariance_adaptation || self.hist_cost.is_empty() {
            self.var.copy_from_slice(&self.base_var);
            return;
        }
        softmax_costs(&self.hist_cost, self.p.fitting_lambda, &mut self.weights);
        let n = self.hist_cost.len();
        // The steering entries are fitted; a speed control keeps its fixed variance.
        for t in (0..t_n).step_by(self.dims) {
            let fit = guo_gaussian_std((0..n).map(|i| (self.hist_u[i * t_n + t], self.weights[i])));
            let v = match fit {
                Some(s) if self.p.fitted_std_as_variance => s,
                Some(s) => s * s,
                None => self.p.max_cov,
            };
            self.var[t] = v.clamp(self.p.min_cov, self.p.max_cov);
        }
    }
}

/// SVGD direction `phi_i = 1/M sum_j [k(x_j, x_i) grad_j + grad_{x_j} k(x_j, x_i)]` with an RBF
/// kernel and the median bandwidth heuristic; with one particle it is the gradient itself.
fn svgd_direction(x: &[f64], grad: &[f64], m_n: usize, t_n: usize, phi: &mut [f64]) {
    if m_n == 1 {
        phi.copy_from_slice(grad);
        return;
    }
    let d2 = |i: usize, j: usize| -> f64 {
        (0..t_n)
            .map(|t| (x[i * t_n + t] - x[j * t_n + t]).powi(2))
            .sum()
    };
    let mut pair: Vec<f64> = Vec::with_capacity(m_n * (m_n - 1) / 2);
    for i in 0..m_n {
        for j in i + 1..m_n {
            pair.push(d2(i, j));
        }
    }
    pair.sort_by(|a, b| a.total_cmp(b));
    let med = pair[pair.len() / 2];
    let h = if med > 1e-12 {
        med / ((m_n as f64 + 1.0).ln())
    } else {
        1.0
    };
    phi.fill(0.0);
    for i in 0..m_n {
        for j in 0..m_n {
            let k = (-d2(i, j) / h).exp();
            for t in 0..t_n {
                let dk = -2.0 / h * (x[j * t_n + t] - x[i * t_n + t]) * k;
                phi[i * t_n + t] += (k * grad[j * t_n + t] + dk) / m_n as f64;
            }
        }
    }
}

/// Guo's Gaussian fit: minimise `sum y^2 (ln y - a - b x - c x^2)^2` and return
/// `sqrt(1 / (2 |c|))`. `y` is floored at 1e-10. `None` when the system is singular.
fn guo_gaussian_std(points: impl Iterator<Item = (f64, f64)>) -> Option<f64> {
    // Normal equations A^T W A p = A^T W ln y with rows (1, x, x^2), weights y^2.
    let mut m = [[0.0f64; 3]; 3];
    let mut r = [0.0f64; 3];
    for (x, y) in points {
        let y = y.max(1e-10);
        let w = y * y;
        let ly = y.ln();
        let a = [1.0, x, x * x];
        for i in 0..3 {
            for j in 0..3 {
                m[i][j] += w * a[i] * a[j];
            }
            r[i] += w * a[i] * ly;
        }
    }
    let p = solve3(m, r)?;
    let c = p[2];
    if !c.is_finite() || c.abs() < 1e-300 {
        return None;
    }
    let s = (1.0 / (2.0 * c.abs())).sqrt();
    s.is_finite().then_some(s)
}

/// Solve a 3x3 system by Cramer's rule; `None` if (near) singular.
fn solve3(m: [[f64; 3]; 3], r: [f64; 3]) -> Option<[f64; 3]> {
    let det = |a: &[[f64; 3]; 3]| {
        a[0][0] * (a[1][1] * a[2][2] - a[1][2] * a[2][1])
            - a[0][1] * (a[1][0] * a[2][2] - a[1][2] * a[2][0])
            + a[0][2] * (a[1][0] * a[2][1] - a[1][1] * a[2][0])
    };
    let d = det(&m);
    let scale = m.iter().flatten().map(|v| v.abs()).fold(0.0, f64::max);
    if !d.is_finite() || d.abs() <= 1e-14 * scale.powi(3) || scale == 0.0 {
        return None;
    }
    let mut out = [0.0; 3];
    for (k, o) in out.iter_mut().enumerate() {
        let mut a = m;
        for i in 0..3 {
            a[i][k] = r[i];
        }
        *o = det(&a) / d;
    }
    Some(out)
}

impl Controller for SvgMppi {
    fn name(&self) -> &'static str {
        "svg_mppi"
    }

    fn step(&mut self, state: &State, problem: &Problem<'_>) -> Result<Command> {
        check_state(state)?;
        let t0 = Instant::now();
        let cost = problem.cost;
        let t_n = self.steps * self.dims;
        let best = self.transport(state, cost);
        self.adapt();
        let t_sel = t0.elapsed().as_nanos() as u64;

        // Final MPPI stage around the previous solution.
        for (sd, v) in self.std.iter_mut().zip(&self.var) {
            *sd = v.sqrt();
        }
        let seed = mix_seed(self.seed, self.tick, 0);
        Self::sample(
            &self.model,
            &mut self.main,
            state,
            cost,
            &self.u_prev,
            &self.std,
            self.p.non_biased_rate,
            seed,
        );
        let t_roll = Instant::now();
        let nominal = &self.guides[best * t_n..(best + 1) * t_n];
        let scale = self.p.lambda * (1.0 - self.p.alpha);
        for (((c, &up), &g), &v) in self
            .coef
            .iter_mut()
            .zip(&self.u_prev)
            .zip(nominal)
            .zip(&self.var)
        {
            let u_hat = if self.p.use_nominal_solution { g } else { 0.0 };
            *c = scale * (up - u_hat) / v;
        }
        let coef = &self.coef;
        let k = self.main.len();
        self.costs.clear();
        for (e, v) in self
            .main
            .evals()
            .iter()
            .zip(self.main.controls.chunks(t_n))
            .take(k)
        {
            let ctl: f64 = coef.iter().zip(v).map(|(c, &x)| c * x as f64).sum();
            self.costs.push(e.cost as f64 + ctl);
        }
        let (min, ess) = softmax_costs(&self.costs, self.p.lambda, &mut self.weights);
        let u = &mut self.u;
        u.fill(0.0);
        for (w, v) in self.weights.iter().zip(self.main.controls.chunks(t_n)) {
            for t in 0..t_n {
                u[t] += w * v[t] as f64;
            }
        }
        let finite = u.iter().all(|x| x.is_finite());
        for (j, x) in u.iter_mut().enumerate() {
            *x = if x.is_finite() {
                self.model.clamp_f64(j, *x)
            } else {
                self.init[j]
            };
        }
        let collided = self.main.evals().iter().filter(|e| e.collided).count();

        let d = &mut self.diag;
        d.nominal.clear();
        let model = &self.model;
        d.nominal.extend(
            nominal
                .iter()
                .enumerate()
                .map(|(j, &g)| model.clamp_f64(j, g)),
        );
        d.optimal.clear();
        d.optimal.extend_from_slice(u);
        d.optimal_states.clear();
        let mut s = *state;
        d.optimal_states.push(s);
        for c in u.chunks(self.dims) {
            s = self.model.step(&s, c);
            d.optimal_states.push(s);
        }
        d.min_cost = min;
        d.effective_samples = ess;
        d.collision_fraction = collided as f64 / k.max(1) as f64;
        d.all_collided = collided == k;
        d.selected = Some(best);
        d.selected_cost = self.guide_costs[best];
        d.rollouts = self.p.iterations * self.p.guides * (self.p.grad_samples + 1) + k;
        let first = if finite {
            &u[..self.dims]
        } else {
            &[f64::NAN; 2][..self.dims]
        };
        let cmd = Command::from_solution(&self.model.vehicle, first, d.all_collided, self.fallback);
        self.u_prev.copy_from_slice(u);
        if !self.p.no_shift {
            shift_by_dims(&mut self.u_prev, self.dims, self.shift);
        }
        self.tick += 1;
        d.timing.select_ns = t_sel;
        d.timing.rollout_ns = (t_roll - t0).as_nanos() as u64 - t_sel;
        d.timing.update_ns = t_roll.elapsed().as_nanos() as u64;
        d.timing.total_ns = t0.elapsed().as_nanos() as u64;
        Ok(cmd)
    }

    fn diagnostics(&self) -> &Diagnostics {
        &self.diag
    }

    fn samples(&self) -> &TrajBuffer {
        &self.main.states
    }

    fn reset(&mut self) {
        self.u_prev.copy_from_slice(&self.init);
        self.guides_ready = false;
        self.var.copy_from_slice(&self.base_var);
        self.tick = 0;
    }

    fn model(&self) -> &RolloutModel {
        &self.model
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn guo_fit_recovers_a_gaussian() {
        let sigma = 0.07;
        let pts: Vec<(f64, f64)> = (0..21)
            .map(|i| {
                let x = 0.1 + (i as f64 - 10.0) * 0.01;
                (x, (-(x - 0.1f64).powi(2) / (2.0 * sigma * sigma)).exp())
            })
            .collect();
        let s = guo_gaussian_std(pts.into_iter()).unwrap();
        assert!((s - sigma).abs() < 1e-6, "{s}");
        // Degenerate history (all guides equal) gives no fit rather than NaN.
        assert!(guo_gaussian_std([(0.1, 0.5), (0.1, 0.5)].into_iter()).is_none());
    }

    #[test]
    fn svgd_with_one_particle_is_the_gradient() {
        let x = [0.1, 0.2];
        let g = [1.0, -1.0];
        let mut phi = [0.0; 2];
        svgd_direction(&x, &g, 1, 2, &mut phi);
        assert_eq!(phi, g);
        // Two particles: repulsion pushes them apart when the gradient is zero.
        let x = [0.0, 1.0];
        let mut phi = [0.0; 2];
        svgd_direction(&x, &[0.0, 0.0], 2, 1, &mut phi);
        assert!(phi[0] < 0.0 && phi[1] > 0.0);
    }
}
