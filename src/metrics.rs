//! Uniformity metrics: how evenly a sampler covers each level set.
//!
//! - **One-step** ([`one_step`]): every cell of L_k gets weight 1, its centre is propagated by
//!   every action weighted by the sampler's p(u|x), and the mass is hard-assigned to the cells of
//!   L_{k+1}. `uniformity_k+1 = H(p) / ln |L_{k+1}|`. Mass that lands outside L_{k+1} is dropped and
//!   reported as `escaped`. This is the reference's metric (as a fraction, not a percentage).
//! - **Trajectory-based** ([`trajectory`]): N sampled trajectories, the state at step t
//!   hard-assigned to the cells of L_t on an analysis grid. `ratio_t = H / ln(min(N, n_t))`,
//!   `coverage_t = cells hit / n_t`, and `in_set_t` = fraction of the N states that lie in L_t at
//!   all (with disjoint sets, a state may sit in a cell first reached earlier). This is what proves
//!   a sampler keeps long trajectories uniform.
//!
//! Entropies are in nats; ratios are scale-free.

use crate::levelset::LevelSets;
use crate::sampler::{Policy, Trajectories};
use rayon::prelude::*;
use serde::Serialize;

/// Shannon entropy (nats) of non-negative weights, normalised internally; zero weights add 0.
pub fn entropy(weights: &[f64]) -> f64 {
    let total: f64 = weights.iter().sum();
    if total <= 0.0 {
        return 0.0;
    }
    -weights
        .iter()
        .filter(|&&w| w > 0.0)
        .map(|&w| {
            let p = w / total;
            p * p.ln()
        })
        .sum::<f64>()
}

/// Entropy ratio `H(w) / ln(n)`, defined as 1 when `n <= 1` (a single cell is trivially uniform).
pub fn entropy_ratio(weights: &[f64], n: usize) -> f64 {
    if n <= 1 {
        1.0
    } else {
        entropy(weights) / (n as f64).ln()
    }
}

/// One-step metric results; index `k - 1` describes level L_k, k = 1..=T.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct OneStep {
    /// `H(p) / ln |L_k|` per level.
    pub uniformity: Vec<f64>,
    /// Fraction of the propagated mass that left L_k (dropped before normalising).
    pub escaped: Vec<f64>,
}

impl OneStep {
    /// Build from per-level `(mass over the cells of L_{k+1}, escaped mass)` pairs, k = 0..T-1.
    pub fn from_masses(ls: &LevelSets, masses: &[(Vec<f64>, f64)]) -> Self {
        let mut uniformity = Vec::with_capacity(masses.len());
        let mut escaped = Vec::with_capacity(masses.len());
        for (k, (mass, esc)) in masses.iter().enumerate() {
            let kept: f64 = mass.iter().sum();
            uniformity.push(entropy_ratio(mass, ls.levels[k + 1].len()));
            let total = kept + esc;
            escaped.push(if total > 0.0 { esc / total } else { 0.0 });
        }
        Self {
            uniformity,
            escaped,
        }
    }
}

/// Mass over the cells of L_{k+1} (and the escaped mass) when each centre of L_k has weight 1 and
/// moves by every action weighted by `policy`.
pub fn policy_mass(ls: &LevelSets, policy: &dyn Policy, k: usize) -> (Vec<f64>, f64) {
    let sys = &ls.system;
    let n_next = ls.levels[k + 1].len();
    let prop = match policy.actions() {
        Some(actions) => crate::dynamics::Propagator::new(&sys.model, actions, sys.dt),
        None => sys.propagator(),
    };
    let na = prop.len();
    // Probabilities are computed sequentially in large batches (a network policy batches its
    // inference and may hold a lock; calling it from rayon workers could re-enter that lock
    // through work stealing), then the propagation and assignment run in parallel.
    let centers = ls.centers(k);
    let mut mass = vec![0.0; n_next];
    let mut esc = 0.0;
    let mut probs = Vec::new();
    for batch in centers.chunks(16_384) {
        probs.resize(batch.len() * na, 0.0);
        policy.probs_batch(k, batch, &mut probs);
        // Each chunk lists its (cell, mass) hits; they are summed in chunk order, so the
        // result does not depend on how rayon schedules the chunks.
        let parts: Vec<(Vec<(usize, f64)>, f64)> = batch
            .par_chunks(512)
            .zip(probs.par_chunks(512 * na))
            .map(|(cells, p)| {
                let mut next = vec![[0.0; 3]; na];
                let mut hits = Vec::with_capacity(cells.len() * na);
                let mut esc = 0.0;
                for (c, p) in cells.iter().zip(p.chunks(na)) {
                    prop.step_all(c, &mut next);
                    for (y, &p) in next.iter().zip(p) {
                        match sys.grid.try_key(y).and_then(|key| ls.position(k + 1, key)) {
                            Some(i) => hits.push((i, p)),
                            None => esc += p,
                        }
                    }
                }
                (hits, esc)
            })
            .collect();
        for (hits, e) in parts {
            for (i, p) in hits {
                mass[i] += p;
            }
            esc += e;
        }
    }
    (mass, esc)
}

/// The one-step metric of a state-feedback policy on every transition of `ls`.
pub fn one_step(ls: &LevelSets, policy: &dyn Policy) -> OneStep {
    let masses: Vec<_> = (0..ls.steps())
        .map(|k| policy_mass(ls, policy, k))
        .collect();
    OneStep::from_masses(ls, &masses)
}

/// Trajectory-based metric results; index `t - 1` describes step t, t = 1..=T.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct TrajectoryMetric {
    /// `H(counts over the cells of L_t) / ln(min(N, n_t))`.
    pub ratio: Vec<f64>,
    /// Fraction of the cells of L_t hit by at least one trajectory.
    pub coverage: Vec<f64>,
    /// Fraction of the N states at step t that lie in L_t.
    pub in_set: Vec<f64>,
}

/// Hard-assign the states of `trajs` at each step t = 1..=T to the cells of `analysis.levels[t]`.
/// Steps beyond the analysis level sets are an error of the caller; they are skipped here.
pub fn trajectory(trajs: &Trajectories, analysis: &LevelSets) -> TrajectoryMetric {
    let grid = &analysis.system.grid;
    let steps = trajs.steps.min(analysis.steps());
    let per_step: Vec<(f64, f64, f64)> = (1..=steps)
        .into_par_iter()
        .map(|t| {
            let n_t = analysis.levels[t].len();
            let mut counts = vec![0.0f64; n_t];
            let mut inside = 0usize;
            for i in 0..trajs.n {
                if let Some(j) = analysis.position(t, grid.key(&trajs.state(i, t))) {
                    counts[j] += 1.0;
                    inside += 1;
                }
            }
            let hit = counts.iter().filter(|&&c| c > 0.0).count();
            (
                entropy_ratio(&counts, trajs.n.min(n_t)),
                hit as f64 / n_t as f64,
                inside as f64 / trajs.n as f64,
            )
        })
        .collect();
    TrajectoryMetric {
        ratio: per_step.iter().map(|r| r.0).collect(),
        coverage: per_step.iter().map(|r| r.1).collect(),
        in_set: per_step.iter().map(|r| r.2).collect(),
    }
}

/// Mean of a slice (0 when empty).
pub fn mean(v: &[f64]) -> f64 {
    if v.is_empty() {
        0.0
    } else {
        v.iter().sum::<f64>() / v.len() as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::resolve;
    use crate::sampler::{Sampler, UniformSampler};
    use proptest::prelude::*;

    /// Closed form: on the random walk, L_k has 100k + 1 cells at y = j * 0.02, |j| <= 50k, and
    /// the 101 actions move y by -50..=50 cells. With uniform actions from uniform L_k, cell j of
    /// L_{k+1} receives (number of i in [-50k, 50k] with |j - i| <= 50) / 101.
    #[test]
    fn random_walk_one_step_matches_closed_form() {
        let sys = resolve("random-walk").unwrap();
        let ls = LevelSets::compute(&sys, false).unwrap();
        let m = one_step(&ls, &UniformSampler::new(&sys));
        for k in 0..ls.steps() {
            let half = 50 * k as i64;
            let counts: Vec<f64> = (-(half + 50)..=(half + 50))
                .map(|j: i64| {
                    let lo = (j - 50).max(-half);
                    let hi = (j + 50).min(half);
                    (hi - lo + 1).max(0) as f64
                })
                .collect();
            let expected = entropy_ratio(&counts, counts.len());
            assert!(
                (m.uniformity[k] - expected).abs() < 1e-12,
                "level {}: {} vs {}",
                k + 1,
                m.uniformity[k],
                expected
            );
            assert_eq!(m.escaped[k], 0.0);
        }
        // L_1 is exactly uniform: each of the 101 cells receives one action from the origin.
        assert!((m.uniformity[0] - 1.0).abs() < 1e-12);
    }

    #[test]
    fn random_walk_trajectory_metric_closed_form() {
        // After t uniform steps, y/0.02 is a sum of t uniform integers in [-50, 50]: at t = 1
        // every one of the 101 cells is equally likely, so the ratio tends to 1.
        let sys = resolve("random-walk").unwrap();
        let ls = LevelSets::compute(&sys, false).unwrap();
        let tr = UniformSampler::new(&sys).sample(200_000, 10, 3).unwrap();
        let m = trajectory(&tr, &ls);
        assert!(m.ratio[0] > 0.999, "{:?}", m.ratio);
        assert!(m.in_set.iter().all(|&f| f == 1.0));
        assert_eq!(m.coverage[0], 1.0);
        // Later steps concentrate (a discrete bell curve) and lose uniformity.
        assert!(m.ratio[9] < m.ratio[1]);
    }

    #[test]
    fn entropy_basics() {
        assert_eq!(entropy(&[]), 0.0);
        assert_eq!(entropy(&[0.0, 0.0]), 0.0);
        assert!((entropy(&[1.0, 1.0, 1.0, 1.0]) - 4f64.ln()).abs() < 1e-12);
        assert_eq!(entropy_ratio(&[5.0], 1), 1.0);
    }

    proptest! {
        #[test]
        fn entropy_ratio_in_unit_interval(w in proptest::collection::vec(0.0f64..10.0, 2..50)) {
            let r = entropy_ratio(&w, w.len());
            prop_assert!(r.is_finite());
            prop_assert!((-1e-12..=1.0 + 1e-12).contains(&r));
        }
    }
}
