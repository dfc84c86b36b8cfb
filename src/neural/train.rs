//! Algorithm 1: level-by-level entropy maximisation with accumulated, detached soft counts.

use super::assign::{
    feature_count, psi, push_features, Assignment, Counts, Objective, Pairs, RepIndex,
};
use super::engine::{Net, Trainer};
use super::lattice::{adaptive_refine, GridCounts, Lattice, Refresh, Stencil};
use super::model::{Model, ModelMeta};
use super::net::{NetSpec, Weights};
use super::{Sources, TrainConfig};
use crate::dynamics::{Dynamics, State};
use crate::error::{Error, Result};
use crate::grid::Grid;
use crate::levelset::LevelSets;
use crate::progress;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::time::Instant;

/// One level of one epoch.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LevelRecord {
    /// Epoch (0-based).
    pub epoch: usize,
    /// Transition k: L_k -> L_{k+1}.
    pub level: usize,
    /// Loss of the level's last batch: `w_k * sum_r p_r ln p_r` on the epoch's accumulated counts.
    pub loss: f64,
    /// Soft-count entropy over `ln |L_{k+1}|` (the loss without its weight, as a ratio).
    pub soft_uniformity: f64,
    /// One-step uniformity of L_{k+1} under the policy after this level (if evaluated).
    pub one_step: Option<f64>,
    /// Batches (optimizer steps).
    pub batches: usize,
    /// Mean number of representatives soft-assigned to one next state.
    pub mean_neighbours: f64,
    /// Seconds spent building kernel pairs.
    pub pairs_seconds: f64,
    /// Seconds spent in the network (forward, loss, backward, Adam).
    pub step_seconds: f64,
    /// [`super::Assignment::Grid`]: lattice refreshes (FFT convolutions) of the level.
    #[serde(default)]
    pub refreshes: usize,
    /// [`super::Assignment::Grid`]: seconds spent in refreshes (part of `step_seconds`) and in
    /// building the lattice (part of `pairs_seconds`).
    #[serde(default)]
    pub refresh_seconds: f64,
    /// [`super::Assignment::Grid`]: lattice values (FFT extent) of the level.
    #[serde(default)]
    pub lattice_nodes: usize,
    /// [`super::Assignment::Grid`]: the level's lattice refinement (x/y, heading).
    #[serde(default)]
    pub lattice_refine: (usize, usize),
}

/// One epoch.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpochRecord {
    /// Epoch (0-based).
    pub epoch: usize,
    /// Sum of the levels' losses (the best-model criterion).
    pub total_loss: f64,
    /// Whether this epoch's weights became the kept model.
    pub best: bool,
    /// Wall time of the epoch.
    pub seconds: f64,
}

/// Everything measured during training.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct TrainReport {
    /// Per level and epoch.
    pub levels: Vec<LevelRecord>,
    /// Per epoch.
    pub epochs: Vec<EpochRecord>,
    /// The epoch whose weights were kept.
    pub best_epoch: usize,
    /// Trained transitions k.
    pub transitions: Vec<usize>,
    /// One-step uniformity of the uniform-action policy (same actions), per trained transition.
    pub baseline_one_step: Vec<f64>,
    /// One-step uniformity of the kept model, per trained transition.
    pub final_one_step: Vec<f64>,
    /// Total wall time.
    pub seconds: f64,
}

/// One-step uniformity of L_{k+1}: every cell centre of L_k has weight 1, its actions are
/// weighted by `probs` (one row per state: `actions` times the system's speeds), next states are
/// hard-assigned to the cells of L_{k+1}, mass landing elsewhere is dropped, and the result is
/// `H(p) / ln |L_{k+1}|` (1 when |L_{k+1}| = 1, 0 when nothing lands).
pub fn one_step_uniformity(
    ls: &LevelSets,
    k: usize,
    actions: &[f64],
    probs: &(dyn Fn(&[State]) -> Vec<f32> + Sync),
) -> f64 {
    /// Adapts a batched probability function to [`crate::sampler::Policy`].
    struct FnPolicy<'a> {
        actions: &'a [f64],
        probs: &'a (dyn Fn(&[State]) -> Vec<f32> + Sync),
    }
    impl crate::sampler::Policy for FnPolicy<'_> {
        fn actions(&self) -> Option<&[f64]> {
            Some(self.actions)
        }
        fn probs(&self, level: usize, state: &State, out: &mut [f64]) {
            self.probs_batch(level, std::slice::from_ref(state), out);
        }
        fn probs_batch(&self, _level: usize, states: &[State], out: &mut [f64]) {
            for (o, v) in out.iter_mut().zip((self.probs)(states)) {
                *o = v as f64;
            }
        }
    }
    let (mass, _) = crate::metrics::policy_mass(ls, &FnPolicy { actions, probs }, k);
    crate::metrics::entropy_ratio(&mass, mass.len())
}

/// Source states of transition k: the centres of L_k, plus [`pad_copies`] jittered copies of
/// each.
fn sources(ls: &LevelSets, k: usize, target: usize, pad: bool, rng: &mut ChaCha8Rng) -> Vec<State> {
    let centers = ls.centers(k);
    let n = centers.len();
    let mut out = centers.clone();
    let r = pad_copies(n, target, pad);
    if r > 0 {
        let g = &ls.system.grid;
        let hx = g.cell_x / 2.01;
        let hy = g.cell_y / 2.01;
        let hh = g.cell_heading().map_or(0.0, |h| h / 2.01);
        for c in &centers {
            for _ in 0..r {
                let mut s = *c;
                s[0] += rng.random_range(-hx..=hx);
                s[1] += rng.random_range(-hy..=hy);
                if hh > 0.0 {
                    s[2] += rng.random_range(-hh..=hh);
                }
                out.push(s);
            }
        }
    }
    out
}

/// Source states of transition k from its level's exact states (sorted by cell, as
/// [`LevelSets::exact_states`] gives them): each once, or, when `per_cell`
/// ([`Sources::ExactCells`]), every cell contributing the same number of sources, the most
/// states any cell of the level holds, cycling through its own states (a C-Uniform policy's
/// states at step k are uniform over the level's cells, not over the exact states, which crowd
/// some cells more than others). Then [`pad_copies`] exact copies of each.
fn exact_sources(
    grid: &Grid,
    states: &[State],
    per_cell: bool,
    target: usize,
    pad: bool,
) -> Vec<State> {
    if !per_cell {
        return repeat_to(states.to_vec(), target, pad);
    }
    let cells: Vec<&[State]> = states.chunk_by(|a, b| grid.key(a) == grid.key(b)).collect();
    let per_cell = cells.iter().map(|c| c.len()).max().unwrap_or(0);
    let mut out: Vec<State> = Vec::with_capacity(per_cell * cells.len());
    for c in &cells {
        out.extend((0..per_cell).map(|i| c[i % c.len()]));
    }
    repeat_to(out, target, pad)
}

/// Padding copies per source state for a level of `n` states and a `target`:
/// `round_half_even((target - n) / n)` when padding and below the target, else 0.
fn pad_copies(n: usize, target: usize, pad: bool) -> usize {
    if pad && target > n && n > 0 {
        ((target - n) as f64 / n as f64).round_ties_even() as usize
    } else {
        0
    }
}

/// `out` plus [`pad_copies`] exact copies of each of its states.
fn repeat_to(mut out: Vec<State>, target: usize, pad: bool) -> Vec<State> {
    let n = out.len();
    let r = pad_copies(n, target, pad);
    if r > 0 {
        let base = out.clone();
        out.reserve(n * r);
        for s in &base {
            out.extend(std::iter::repeat_n(*s, r));
        }
    }
    out
}

fn rng_for(seed: u64, stream: u64) -> ChaCha8Rng {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    r.set_stream(stream);
    r
}

struct Transition {
    k: usize,
    sources: Vec<State>,
    /// Sparse or dense index; `None` for [`Assignment::Grid`] (the lattice is built per level
    /// and epoch, to hold one lattice at a time).
    index: Option<RepIndex>,
    /// Counts of the current batch only ([`TrainConfig::batch_counts_below`]).
    local: bool,
    reps: usize,
    weight: f64,
    log_size: f64,
}

/// Train a Neural C-Uniform policy on `ls` (Algorithm 1), showing progress bars if `show`.
///
/// For every epoch and every trained transition L_k -> L_{k+1}: the (padded, shuffled) states of
/// L_k are taken in batches; each state's next states under every action are soft-assigned to
/// the cells of L_{k+1} with weight `pi(a|s) K(y_sa, r)`; the counts accumulate over the level's
/// batches (earlier batches detached); the loss `w_k sum_r p_r ln(p_r + eps)`, with
/// `w_k = ln |L_T| / ln |L_{k+1}|`, is minimised with Adam after every batch. The weights of the
/// epoch with the lowest total loss are kept.
pub fn train(cfg: &TrainConfig, ls: &LevelSets, show: bool) -> Result<(Model, TrainReport)> {
    cfg.validate()?;
    let start = Instant::now();
    let sys = &ls.system;
    let dims = sys.model.dims();
    let actions = cfg.actions.values(sys)?;
    // The policy's actions: its angles, times the system's speeds when speed is a control.
    let prop = sys.batched_propagator_with(&actions);
    let na = prop.len();
    let big_t = ls.steps();
    let spec = NetSpec {
        inputs: feature_count(dims),
        hidden: cfg.hidden,
        outputs: na,
        norm: cfg.norm,
    };
    let first = if cfg.train_first { 0 } else { 1 };
    let mut ks: Vec<usize> = (first..big_t).collect();
    if let Some(only) = &cfg.levels {
        if let Some(&bad) = only.iter().find(|&&k| k >= big_t) {
            return Err(Error::config(
                "levels",
                format!("transition {bad} does not exist (T = {big_t})"),
            ));
        }
        ks.retain(|k| only.contains(k));
    }
    // A single-cell next level has nothing to learn (and ln 1 = 0 would divide by zero).
    ks.retain(|&k| ls.levels[k + 1].len() > 1);
    if ks.is_empty() {
        return Err(Error::Input("no level-set transition to train".into()));
    }
    // The exact states of every level when training on them (recomputed from the system).
    let exact = (cfg.sources != Sources::Centres)
        .then(|| ls.exact_states())
        .transpose()?;
    let source_len = |k: usize| exact.as_ref().map_or(ls.levels[k].len(), |e| e[k].len());
    let target = cfg
        .level_states
        .or(cfg.pad_to)
        .unwrap_or_else(|| ks.iter().map(|&k| source_len(k)).max().unwrap_or(1));
    let log_last = (ls.levels[big_t].len() as f64).ln();
    let transitions: Vec<Transition> = ks
        .iter()
        .map(|&k| {
            let mut rng = rng_for(cfg.seed, 1 + k as u64);
            let n = ls.levels[k + 1].len();
            let log_size = (n as f64).ln();
            // Levels trained on per-batch counts use the exact sparse assignment (a lattice
            // would need an FFT refresh after every batch).
            let local = ls.levels[k].len() <= cfg.batch_counts_below;
            let mode = match cfg.assignment {
                Assignment::Grid if local => Assignment::Sparse,
                m => m,
            };
            let index = (mode != Assignment::Grid).then(|| {
                let reps: Vec<[f32; 4]> = ls.centers(k + 1).iter().map(|c| psi(c, dims)).collect();
                RepIndex::new(reps, mode, cfg.beta, cfg.cutoff)
            });
            Transition {
                k,
                sources: match &exact {
                    Some(e) => exact_sources(
                        &sys.grid,
                        &e[k],
                        cfg.sources == Sources::ExactCells,
                        target,
                        cfg.pad,
                    ),
                    None => sources(ls, k, target, cfg.pad, &mut rng),
                },
                index,
                local,
                reps: n,
                weight: log_last.max(log_size) / log_size,
                log_size,
            }
        })
        .collect();

    let mut init_rng = rng_for(cfg.seed, 0);
    let init = Weights::init(&spec, &mut init_rng);
    let mut trainer = Trainer::new(&spec, &init, cfg.lr, cfg.adam_epsilon, cfg.engine);
    let mut log = match &cfg.log {
        Some(p) => {
            if let Some(d) = p.parent().filter(|d| !d.as_os_str().is_empty()) {
                std::fs::create_dir_all(d).map_err(|e| Error::io(d, e))?;
            }
            Some((
                std::fs::File::create(p).map_err(|e| Error::io(p, e))?,
                p.clone(),
            ))
        }
        None => None,
    };
    let mut write_log = |v: serde_json::Value| -> Result<()> {
        if let Some((f, p)) = log.as_mut() {
            writeln!(f, "{v}").map_err(|e| Error::io(p.as_path(), e))?;
        }
        Ok(())
    };

    let eval = |w: &Weights, k: usize| {
        let infer = Net::new(&spec, w, cfg.engine);
        one_step_uniformity(ls, k, &actions, &|states: &[State]| {
            infer.probs(&features(states, dims), states.len())
        })
    };
    let uniform = |states: &[State]| vec![1.0 / na as f32; states.len() * na];
    let mut report = TrainReport {
        transitions: ks.clone(),
        ..Default::default()
    };
    if cfg.evaluate {
        report.baseline_one_step = ks
            .iter()
            .map(|&k| one_step_uniformity(ls, k, &actions, &uniform))
            .collect();
    }

    let mut best: Option<(f64, Weights, usize)> = None;
    let total_batches: u64 = transitions
        .iter()
        .map(|t| {
            let n = cfg
                .level_states
                .map_or(t.sources.len(), |m| t.sources.len().min(m))
                .div_ceil(cfg.batch);
            cfg.max_batches.map_or(n, |m| n.min(m.max(1))) as u64
        })
        .sum();
    let mut next_states = vec![[0.0; 3]; na];
    for epoch in 0..cfg.epochs {
        let t0 = Instant::now();
        let bar = progress::bar(total_batches, &format!("epoch {}", epoch + 1), show);
        let mut total = 0.0;
        for tr in &transitions {
            bar.set_message(format!("L_{} -> L_{}", tr.k, tr.k + 1));
            let mut order: Vec<usize> = (0..tr.sources.len()).collect();
            order.shuffle(&mut rng_for(
                cfg.seed,
                (1 << 32) + (epoch as u64) * 65_536 + tr.k as u64,
            ));
            // A fixed number of states per level: this epoch's subset of a larger level.
            if let Some(m) = cfg.level_states {
                order.truncate(m);
            }
            let mut bounds: Vec<(usize, usize)> = (0..order.len())
                .step_by(cfg.batch)
                .map(|s| (s, (s + cfg.batch).min(order.len())))
                .collect();
            // A batch of one breaks BatchNorm: fold it into the previous batch.
            if bounds.len() >= 2 && bounds[bounds.len() - 1].1 - bounds[bounds.len() - 1].0 == 1 {
                let last = bounds.pop().expect("two");
                bounds.last_mut().expect("one").1 = last.1;
            }
            if let Some(m) = cfg.max_batches {
                bounds.truncate(m.max(1));
            }
            let mut counts = Counts::new(tr.reps, tr.weight, cfg.objective);
            let (mut loss, mut pairs_s, mut step_s, mut npairs) = (0.0, 0.0, 0.0, 0usize);
            let mut refresh_s = 0.0;
            let tl = Instant::now();
            let mut refine = (0, 0);
            let mut grid = match &tr.index {
                Some(_) => None,
                None => {
                    let keys = &ls.levels[tr.k + 1];
                    refine = adaptive_refine(
                        &sys.grid,
                        keys,
                        cfg.refine,
                        cfg.heading_refine(),
                        cfg.cutoff,
                        cfg.lattice_budget,
                    );
                    Some(GridCounts::new(
                        Lattice::new(&sys.grid, keys, refine.0, refine.1, cfg.beta, cfg.cutoff)?,
                        tr.weight,
                        cfg.objective,
                        Refresh {
                            fraction: cfg.refresh_fraction,
                            every: cfg.refresh_every,
                        },
                    ))
                }
            };
            refresh_s += tl.elapsed().as_secs_f64();
            pairs_s += refresh_s;
            let mut x = Vec::new();
            let mut psis = Vec::new();
            let mut inside = Vec::new();
            let mut stencils: Vec<Stencil> = Vec::new();
            for &(a, b) in &bounds {
                let tp = Instant::now();
                x.clear();
                psis.clear();
                inside.clear();
                stencils.clear();
                for &i in &order[a..b] {
                    let s = &tr.sources[i];
                    push_features(s, dims, &mut x);
                    prop.step_all(s, &mut next_states);
                    match &grid {
                        Some(g) => {
                            stencils.extend(next_states.iter().map(|y| g.lattice().stencil(y)))
                        }
                        None => psis.extend(next_states.iter().map(|y| psi(y, dims))),
                    }
                    if cfg.objective == Objective::Mass {
                        inside.extend(next_states.iter().map(|y| {
                            sys.grid
                                .try_key(y)
                                .is_some_and(|key| ls.position(tr.k + 1, key).is_some())
                        }));
                    }
                }
                match (&tr.index, &mut grid) {
                    (Some(index), _) => {
                        let mut pairs = Pairs::build(index, &psis, na);
                        if cfg.objective == Objective::Mass {
                            pairs.normalise(&inside);
                        }
                        npairs += pairs.entries.len();
                        let ts = Instant::now();
                        pairs_s += (ts - tp).as_secs_f64();
                        if tr.local {
                            counts = Counts::new(tr.reps, tr.weight, cfg.objective);
                        }
                        trainer.step(&x, b - a, |pi| {
                            let (l, g) = counts.accumulate(pi, &pairs, b - a);
                            loss = l;
                            g
                        });
                        step_s += ts.elapsed().as_secs_f64();
                    }
                    (None, Some(g)) => {
                        let scales = g.row_scales(&stencils, &inside);
                        let nodes = if dims == 3 { 8 } else { 4 };
                        npairs += nodes * stencils.iter().filter(|s| s.is_some()).count();
                        let ts = Instant::now();
                        pairs_s += (ts - tp).as_secs_f64();
                        trainer.step(&x, b - a, |pi| {
                            let (l, grad) = g.accumulate(pi, &stencils, &scales, b - a);
                            loss = l;
                            grad
                        });
                        step_s += ts.elapsed().as_secs_f64();
                    }
                    (None, None) => unreachable!("an index or a lattice"),
                }
                bar.inc(1);
            }
            let (mut refreshes, mut lattice_nodes) = (0, 0);
            if let Some(g) = &mut grid {
                lattice_nodes = g.lattice().total();
                loss = g.finish();
                refreshes = g.refreshes;
                refresh_s += g.refresh_seconds;
            }
            drop(grid);
            total += loss;
            let one_step = cfg.evaluate.then(|| eval(&trainer.weights(), tr.k));
            let rec = LevelRecord {
                epoch,
                level: tr.k,
                loss,
                soft_uniformity: -loss / tr.weight / tr.log_size,
                one_step,
                batches: bounds.len(),
                mean_neighbours: npairs as f64 / ((bounds.last().map_or(0, |b| b.1)) * na) as f64,
                pairs_seconds: pairs_s,
                step_seconds: step_s,
                refreshes,
                refresh_seconds: refresh_s,
                lattice_nodes,
                lattice_refine: refine,
            };
            let mut v = serde_json::to_value(&rec).expect("serialises");
            v["kind"] = "level".into();
            write_log(v)?;
            report.levels.push(rec);
        }
        bar.finish_and_clear();
        let is_best = best.as_ref().is_none_or(|b| total < b.0);
        if is_best {
            best = Some((total, trainer.weights(), epoch));
        }
        let rec = EpochRecord {
            epoch,
            total_loss: total,
            best: is_best,
            seconds: t0.elapsed().as_secs_f64(),
        };
        let mut v = serde_json::to_value(&rec).expect("serialises");
        v["kind"] = "epoch".into();
        write_log(v)?;
        report.epochs.push(rec);
    }
    let (weights, best_epoch) = match best {
        Some((_, w, e)) => (w, e),
        None => (trainer.weights(), 0),
    };
    if cfg.evaluate {
        report.final_one_step = ks.iter().map(|&k| eval(&weights, k)).collect();
    }
    report.best_epoch = best_epoch;
    report.seconds = start.elapsed().as_secs_f64();
    let model = Model {
        system: sys.config.clone(),
        meta: ModelMeta {
            actions,
            speeds: sys.speeds.clone(),
            dt: sys.dt,
            trained_steps: big_t,
            hidden: cfg.hidden,
            inputs: spec.inputs,
            norm: cfg.norm,
            uniform_first: !cfg.train_first,
            train: TrainConfig {
                log: None,
                ..cfg.clone()
            },
            best_epoch,
        },
        weights,
    };
    Ok((model, report))
}

/// Row-major network features of `states`.
pub(crate) fn features(states: &[State], dims: usize) -> Vec<f32> {
    let mut x = Vec::with_capacity(states.len() * feature_count(dims));
    for s in states {
        push_features(s, dims, &mut x);
    }
    x
}

#[cfg(test)]
mod tests {
    use super::super::assign::Assignment;
    use super::*;
    use crate::config::resolve;

    /// Counts and loss of one whole level under a uniform policy, sparse vs dense.
    #[test]
    fn sparse_matches_dense_on_a_small_level() {
        let sys = resolve("ks-coarse").unwrap().with_steps(4);
        let ls = LevelSets::compute(&sys, false).unwrap();
        let k = 2;
        let actions = super::super::PolicyActions::default().values(&sys).unwrap();
        let na = actions.len();
        let reps: Vec<[f32; 4]> = ls.centers(k + 1).iter().map(|c| psi(c, 3)).collect();
        let mut rng = rng_for(0, 1);
        let src = sources(&ls, k, 2 * ls.levels[k].len(), true, &mut rng);
        assert!(src.len() > ls.levels[k].len());
        let mut psis = Vec::new();
        let mut ys = vec![[0.0; 3]; na];
        for s in &src {
            sys.model.step_all(s, &actions, sys.dt, &mut ys);
            psis.extend(ys.iter().map(|y| psi(y, 3)));
        }
        let pi = vec![1.0 / na as f32; psis.len()];
        let run = |mode, cutoff| {
            let index = RepIndex::new(reps.clone(), mode, 20.0, cutoff);
            let pairs = Pairs::build(&index, &psis, na);
            let mut c = Counts::new(reps.len(), 1.3, Objective::Paper);
            let (loss, g) = c.accumulate(&pi, &pairs, src.len());
            (c.c, loss, g, pairs.entries.len())
        };
        let (cd, ld, gd, nd) = run(Assignment::Dense, 0.0);
        // At the default cutoff 0.5 the loss and the counts (relative to the largest) agree to
        // 1e-3; every single count does so at 0.8 (1.1e-3 at 0.7) (edge cells collect relatively more tail).
        for cutoff in [0.5, 0.8] {
            let (cs, ls_, gs, ns) = run(Assignment::Sparse, cutoff);
            assert!(ns * 2 < nd, "sparse keeps {ns} of {nd} pairs");
            let cmax = cd.iter().cloned().fold(0.0, f64::max);
            let worst = cs
                .iter()
                .zip(&cd)
                .map(|(a, b)| (a - b).abs() / b.abs())
                .fold(0.0, f64::max);
            let worst_norm = cs
                .iter()
                .zip(&cd)
                .map(|(a, b)| (a - b).abs() / cmax)
                .fold(0.0, f64::max);
            let lrel = (ls_ - ld).abs() / ld.abs();
            eprintln!(
                "cutoff {cutoff}: pairs {ns}/{nd}, loss rel {lrel:.2e}, worst count rel \
                 {worst:.2e}, worst count / max {worst_norm:.2e}"
            );
            assert!(lrel <= 1e-3, "loss {ls_} vs {ld}");
            assert!(worst_norm <= 1e-3);
            if cutoff >= 0.8 {
                assert!(worst <= 1e-3);
            }
            // The gradient agrees in norm (it is only used through Adam's normalised step).
            let norm = |v: &[f32]| v.iter().map(|&x| (x as f64).powi(2)).sum::<f64>().sqrt();
            let diff: Vec<f32> = gs.iter().zip(&gd).map(|(a, b)| a - b).collect();
            let grel = norm(&diff) / norm(&gd);
            eprintln!("cutoff {cutoff}: gradient relative L2 error {grel:.2e}");
            assert!(grel <= 1e-2, "gradient error {grel}");
        }
    }

    /// Errors of the lattice assignment against the dense one on one whole level of `system`
    /// (4 steps, transition `k`) under a fixed non-uniform policy, for each `(refine,
    /// refine_heading)`: (loss rel, max count rel, mean count rel, max p rel, gradient L2 rel).
    fn grid_vs_dense(system: &str, k: usize, refines: &[(usize, usize)]) -> Vec<[f64; 5]> {
        let sys = resolve(system).unwrap().with_steps(4);
        let ls = LevelSets::compute(&sys, false).unwrap();
        let actions = super::super::PolicyActions::default().values(&sys).unwrap();
        let na = actions.len();
        let reps: Vec<[f32; 4]> = ls.centers(k + 1).iter().map(|c| psi(c, 3)).collect();
        let mut rng = rng_for(0, 1);
        let src = sources(&ls, k, 2 * ls.levels[k].len(), true, &mut rng);
        let mut psis = Vec::new();
        let mut next = Vec::new();
        let mut ys = vec![[0.0; 3]; na];
        for s in &src {
            sys.model.step_all(s, &actions, sys.dt, &mut ys);
            psis.extend(ys.iter().map(|y| psi(y, 3)));
            next.extend_from_slice(&ys);
        }
        // A non-uniform policy, so that the comparison is not helped by symmetry.
        let pi: Vec<f32> = (0..psis.len())
            .map(|j| (1.0 + 0.5 * ((j % na) as f32 * 0.3).sin()) / na as f32)
            .collect();
        let index = RepIndex::new(reps.clone(), Assignment::Dense, 20.0, 0.0);
        let pairs = Pairs::build(&index, &psis, na);
        let mut dense = Counts::new(reps.len(), 1.3, Objective::Paper);
        let (ld, gd) = dense.accumulate(&pi, &pairs, src.len());
        let cd = dense.c;
        let sd: f64 = cd.iter().sum();
        let norm = |v: &[f32]| v.iter().map(|&x| (x as f64).powi(2)).sum::<f64>().sqrt();
        let mut out = Vec::new();
        for &(refine, rh) in refines {
            let lat = Lattice::new(&sys.grid, &ls.levels[k + 1], refine, rh, 20.0, 0.5).unwrap();
            let mut g = GridCounts::new(
                lat,
                1.3,
                Objective::Paper,
                Refresh {
                    fraction: 0.0,
                    every: 0,
                },
            );
            let st: Vec<Stencil> = next.iter().map(|y| g.lattice().stencil(y)).collect();
            let sc = g.row_scales(&st, &[]);
            let (lg, gg) = g.accumulate(&pi, &st, &sc, src.len());
            let cg = &g.counts.c;
            let sg: f64 = cg.iter().sum();
            let rel: Vec<f64> = cg.iter().zip(&cd).map(|(a, b)| (a - b).abs() / b).collect();
            let worst = rel.iter().cloned().fold(0.0, f64::max);
            let mean = rel.iter().sum::<f64>() / rel.len() as f64;
            // The loss only sees p = c / sum c.
            let worst_p = cg
                .iter()
                .zip(&cd)
                .map(|(a, b)| (a / sg - b / sd).abs() / (b / sd))
                .fold(0.0, f64::max);
            let lrel = (lg - ld).abs() / ld.abs();
            let diff: Vec<f32> = gg.iter().zip(&gd).map(|(a, b)| a - b).collect();
            let grel = norm(&diff) / norm(&gd);
            eprintln!(
                "{system} |L_{}| = {}: refine {refine}/{rh}: loss rel {lrel:.2e}, count rel max \
                 {worst:.2e} mean {mean:.2e}, p rel max {worst_p:.2e}, gradient L2 rel \
                 {grel:.2e}",
                k + 1,
                reps.len()
            );
            out.push([lrel, worst, mean, worst_p, grel]);
        }
        out
    }

    /// Measured (loss rel, max count rel, mean count rel, max p rel, gradient rel):
    /// ks-coarse |L_3| = 434 (cells 0.1 m / 9 deg, `beta h` = 2 / 3.1): refine 1/1: 1.5e-3,
    /// 0.56, 0.32, 0.18, 0.096; refine 2/6: 5.8e-4, 0.040, 0.010, 0.042, 0.019.
    /// ks (paper grid, 0.03 m / 6 deg) |L_3| = 1488: refine 1/1: 2.7e-5, 0.24, 0.037, 0.20,
    /// 0.035; 1/3: 2.5e-4, 0.020, 6.9e-3, 0.021, 0.013; 3/6: 2.5e-5, 5.2e-3, 1.0e-3, 6.2e-3,
    /// 3.4e-3. The loss is within 1e-3 everywhere; single counts reach 1e-3 only on average
    /// and only at refine 3/6 (the interpolated kernel's error is second order in `beta h`).
    #[test]
    fn grid_matches_dense_on_a_small_level() {
        let e = grid_vs_dense("ks-coarse", 2, &[(1, 1), (2, 6)]);
        assert!(e[0][0] < 3e-3 && e[0][2] < 0.4 && e[0][4] < 0.15, "{e:?}");
        assert!(e[1][0] < 1e-3 && e[1][2] < 0.02 && e[1][4] < 0.03, "{e:?}");
        let e = grid_vs_dense("ks", 2, &[(1, 1), (1, 3), (3, 6)]);
        for v in &e {
            assert!(v[0] < 1e-3, "loss {e:?}");
        }
        assert!(e[0][2] < 0.05 && e[0][4] < 0.05, "{e:?}");
        assert!(e[1][1] < 0.03 && e[1][2] < 0.01 && e[1][4] < 0.02, "{e:?}");
        assert!(e[2][1] < 0.01 && e[2][2] < 2e-3 && e[2][4] < 5e-3, "{e:?}");
    }

    /// A small fused-engine training setup: 256 states per level and epoch, 9 actions, no
    /// evaluation.
    fn small_fused() -> TrainConfig {
        TrainConfig {
            level_states: Some(256),
            engine: super::super::Engine::Fused,
            evaluate: false,
            actions: super::super::PolicyActions {
                count: 9,
                min: None,
                max: None,
            },
            ..TrainConfig::default()
        }
    }

    /// `level_states`: every level trains on about the same number of states per epoch, the
    /// large ones on a subset; the fused engine trains deterministically from the seed.
    #[test]
    fn level_states_even_out_the_batches_and_fused_is_deterministic() {
        let sys = resolve("ks-coarse").unwrap().with_steps(4);
        let ls = LevelSets::compute(&sys, false).unwrap();
        let cfg = TrainConfig {
            epochs: 2,
            hidden: 32,
            ..small_fused()
        };
        let (m, r) = train(&cfg, &ls, false).unwrap();
        assert!(ls.levels[3].len() > 256, "{:?}", ls.sizes());
        for rec in &r.levels {
            let n = ls.levels[rec.level].len();
            if n >= 256 {
                assert_eq!(rec.batches, 4, "level {} ({n} cells)", rec.level);
            } else {
                // Padded to n (1 + r) states, r = round((256 - n) / n).
                assert!(
                    rec.batches <= 6,
                    "level {} ({n} cells): {}",
                    rec.level,
                    rec.batches
                );
            }
        }
        let (m2, r2) = train(&cfg, &ls, false).unwrap();
        assert_eq!(m.weights, m2.weights);
        let losses = |r: &TrainReport| r.levels.iter().map(|l| l.loss).collect::<Vec<_>>();
        assert_eq!(losses(&r), losses(&r2));
        // A different seed draws other subsets and another start.
        let (m3, _) = train(&TrainConfig { seed: 1, ..cfg }, &ls, false).unwrap();
        assert_ne!(m.weights, m3.weights);
    }

    #[test]
    fn padding_is_seeded_and_stays_in_the_cell() {
        let sys = resolve("ks-coarse").unwrap().with_steps(3);
        let ls = LevelSets::compute(&sys, false).unwrap();
        let a = sources(&ls, 1, 100, true, &mut rng_for(5, 2));
        let b = sources(&ls, 1, 100, true, &mut rng_for(5, 2));
        assert_eq!(a, b);
        let n = ls.levels[1].len();
        let r = ((100 - n) as f64 / n as f64).round_ties_even() as usize;
        assert_eq!(a.len(), n * (1 + r));
        for s in &a {
            assert!(ls.position(1, sys.grid.key(s)).is_some());
        }
    }

    /// `exact_sources`: a transition's sources are its level's exact states, padded by exact
    /// repetition (no jitter), and training on them runs deterministically; a `cells` system
    /// is refused.
    #[test]
    fn exact_sources_repeat_the_exact_states() {
        let sys = resolve("ks-coarse-states").unwrap().with_steps(4);
        let ls = LevelSets::compute(&sys, false).unwrap();
        let ex = ls.exact_states().unwrap();
        // Every cell of L_2 gets as many sources as its most crowded one, from its own states.
        let grid = &sys.grid;
        let per_cell = |states: &[State]| {
            let mut m: std::collections::BTreeMap<_, usize> = Default::default();
            for s in states {
                *m.entry(grid.key(s)).or_default() += 1;
            }
            m
        };
        let crowd = per_cell(&ex[2]);
        let most = *crowd.values().max().unwrap();
        assert!(most > *crowd.values().min().unwrap(), "{crowd:?}");
        let src = exact_sources(grid, &ex[2], true, 0, false);
        let got = per_cell(&src);
        assert_eq!(got.len(), crowd.len());
        assert!(got.values().all(|&c| c == most), "{got:?}");
        for s in &src {
            assert!(ex[2].contains(s), "{s:?} is one of L_2's exact states");
        }
        // Padding repeats them exactly.
        let n = src.len();
        let padded = exact_sources(grid, &ex[2], true, 4 * n, true);
        assert_eq!(padded.len(), 4 * n);
        assert_eq!(per_cell(&padded).values().max(), Some(&(4 * most)));
        let cfg = TrainConfig {
            epochs: 1,
            sources: Sources::ExactCells,
            hidden: 16,
            ..small_fused()
        };
        let (a, _) = train(&cfg, &ls, false).unwrap();
        let (b, _) = train(&cfg, &ls, false).unwrap();
        assert_eq!(a.weights, b.weights);
        for other in [Sources::Centres, Sources::ExactStates] {
            let (c, _) = train(
                &TrainConfig {
                    sources: other,
                    ..cfg.clone()
                },
                &ls,
                false,
            )
            .unwrap();
            assert_ne!(a.weights, c.weights, "{other:?} trains from other sources");
        }
        // Each exact state once, padded by repetition.
        assert_eq!(exact_sources(grid, &ex[2], false, 0, false), ex[2]);
        let once = exact_sources(grid, &ex[2], false, 3 * ex[2].len(), true);
        assert_eq!(once.len(), 3 * ex[2].len());
        let cells =
            LevelSets::compute(&resolve("ks-coarse").unwrap().with_steps(3), false).unwrap();
        assert!(train(&cfg, &cells, false).is_err());
    }

    #[test]
    fn one_step_uniformity_of_the_random_walk() {
        let sys = resolve("random-walk").unwrap().with_steps(2);
        let ls = LevelSets::compute(&sys, false).unwrap();
        // From the origin, the 101 actions reach the 101 cells of L_1 exactly once.
        let u = one_step_uniformity(&ls, 0, &sys.actions, &|s: &[State]| {
            vec![1.0 / 101.0; s.len() * 101]
        });
        assert!((u - 1.0).abs() < 1e-9, "{u}");
        let u1 = one_step_uniformity(&ls, 1, &sys.actions, &|s: &[State]| {
            vec![1.0 / 101.0; s.len() * 101]
        });
        assert!(u1 < 0.99 && u1 > 0.8, "{u1}");
    }
}
