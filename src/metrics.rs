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
//! [`evaluate`] runs both on one sampler into a [`UniformityReport`].
//!
//! Entropies are in nats; ratios are scale-free.

use crate::error::{Error, Result};
use crate::levelset::LevelSets;
use crate::sampler::{Policy, Sampler, Trajectories};
use rayon::prelude::*;
use serde::Serialize;
use std::time::Instant;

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
        Some(actions) => sys.propagator_with(actions),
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

/// The uniformity evaluation of one sampler (what `cuniform uniformity` reports). Arrays are per level, index `t - 1`
/// for level L_t, t = 1..=T (level 0 is a single cell and trivially uniform).
#[derive(Debug, Clone, Serialize, serde::Deserialize)]
pub struct UniformityReport {
    /// Sampler name.
    pub sampler: String,
    /// Trajectories sampled for the trajectory metric.
    pub n: usize,
    /// Seed of the trajectory sample.
    pub seed: u64,
    /// Number of steps T.
    pub steps: usize,
    /// Level labels 1..=T (for tables and plots).
    pub levels: Vec<usize>,
    /// |L_t| on the level-set grid, t = 0..=T.
    pub sizes: Vec<usize>,
    /// |L_t| on the analysis grid, t = 0..=T.
    pub analysis_sizes: Vec<usize>,
    /// One-step uniformity H(p)/ln|L_t|.
    pub one_step: Vec<f64>,
    /// Fraction of one-step mass that left L_t.
    pub escaped: Vec<f64>,
    /// Trajectory-based entropy ratio H/ln(min(N, n_t)).
    pub trajectory: Vec<f64>,
    /// Fraction of the cells of L_t (analysis grid) hit.
    pub coverage: Vec<f64>,
    /// Fraction of the states at step t that lie in L_t (analysis grid).
    pub in_set: Vec<f64>,
    /// The trajectory-based ratio on *overlapping* analysis level sets (every cell reachable
    /// at step t, not only the first-hitting ones), when the caller asked for it: a state
    /// that re-enters ground covered earlier still counts there.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub trajectory_overlapping: Option<Vec<f64>>,
    /// Fraction of the states at step t inside the overlapping L_t, when computed.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub in_set_overlapping: Option<Vec<f64>>,
    /// Mean of `one_step`.
    pub mean_one_step: f64,
    /// Mean of `trajectory`.
    pub mean_trajectory: f64,
    /// Wall-clock seconds of the evaluation (sampling and both metrics).
    pub seconds: f64,
}

/// Evaluate `sampler`: `one_step` is its one-step metric on `ls` (computed by the caller, since
/// policies and flows produce it differently); `n` trajectories drawn with `seed` are scored on
/// `analysis` (level sets on the analysis grid, at least as many steps as `ls`) and, if given,
/// also on `overlapping` (overlapping analysis level sets).
pub fn evaluate(
    sampler: &dyn Sampler,
    one_step: OneStep,
    ls: &LevelSets,
    analysis: &LevelSets,
    overlapping: Option<&LevelSets>,
    n: usize,
    seed: u64,
) -> Result<UniformityReport> {
    let steps = ls.steps();
    for a in std::iter::once(analysis).chain(overlapping) {
        if a.steps() < steps {
            return Err(Error::Input(format!(
                "analysis level sets have {} steps, need {steps}",
                a.steps()
            )));
        }
    }
    let start = Instant::now();
    let trajs = sampler.sample(n, steps, seed)?;
    let tm = trajectory(&trajs, analysis);
    let (trajectory_overlapping, in_set_overlapping) =
        match overlapping.map(|o| trajectory(&trajs, o)) {
            Some(m) => (Some(m.ratio), Some(m.in_set)),
            None => (None, None),
        };
    Ok(UniformityReport {
        sampler: sampler.name().to_string(),
        n,
        seed,
        steps,
        levels: (1..=steps).collect(),
        sizes: ls.sizes(),
        analysis_sizes: analysis.sizes()[..=steps].to_vec(),
        mean_one_step: mean(&one_step.uniformity),
        mean_trajectory: mean(&tm.ratio),
        one_step: one_step.uniformity,
        escaped: one_step.escaped,
        trajectory: tm.ratio,
        coverage: tm.coverage,
        in_set: tm.in_set,
        trajectory_overlapping,
        in_set_overlapping,
        seconds: start.elapsed().as_secs_f64(),
    })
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
