//! Alternatives to the arbitrary maximum flow (the optional [`super::SpreadMode`]s).
//!
//! **Proportional.** A maximum flow is far from unique, and a solver returns whichever one its search order finds:
//! typically a cell sends all its flow down a few arcs and leaves the rest empty. Sampling then
//! follows few paths and trajectory uniformity decays with the horizon. Here the flow is
//! replaced by the maximum-entropy flow with the same per-cell totals: iterative proportional
//! fitting (Sinkhorn scaling) on the arc support, starting from one unit per arc, alternately
//! scales each source cell's arcs to its max-flow outflow F_u and each target cell's arcs to its
//! inflow G_v. The marginals come from a feasible flow, so the iteration converges; it ends with
//! a row step, so the flow value and every outflow are kept exactly (up to rounding) while the
//! inflows are matched approximately.
//!
//! **Balanced.** Proportional spreading keeps the max flow's per-cell totals, and with them its
//! blind spot: each transition assumes L_t is reached uniformly, while the sampler reaches it with
//! whatever distribution the earlier transitions produced, and the errors compound over the
//! horizon. The balanced allocation follows the sampler instead. With pi_0 = the root, for each
//! transition in turn it routes the mass pi_t(u) of every cell over its arcs so that the arrival
//! mass pi_{t+1} over L_{t+1} is as uniform as possible, then continues from pi_{t+1}. "As uniform
//! as possible" is the minimiser of sum_v phi(pi_{t+1}(v)) for a strictly convex phi; the arrival
//! vectors reachable with fixed row sums form the base polytope of a polymatroid (a
//! transportation polytope), whose lexicographically optimal base minimises every such phi at
//! once, so it is also the maximum-entropy arrival. It is found by block-coordinate descent: a
//! sweep visits every cell and re-routes its mass by water-filling (its arcs' other arrivals are
//! levelled up to a common height). The rows are scaled so that a uniform pi_t gives each cell
//! n_{t+1} units, like the max flow. Cells the sampler never reaches (pi_t(u) = 0) get one unit on
//! each of their least-filled arcs, the limit of water-filling an infinitesimal mass, so their
//! action probabilities stay meaningful. The transitions are solved one after the other.

use super::Transition;
use crate::progress::Bar;

/// Replace every transition's flow by the balanced allocation of the module docs, with
/// `sweeps` block-coordinate sweeps per transition. `sizes` are the level sizes |L_0|..|L_T|.
pub fn balanced(transitions: &mut [Transition], sizes: &[usize], sweeps: u32, bar: &Bar) {
    let mut mass = vec![0.0; sizes[0]];
    mass.iter_mut().for_each(|m| *m = 1.0);
    let mut order: Vec<usize> = Vec::new();
    let mut other: Vec<f64> = Vec::new();
    for (t, tr) in transitions.iter_mut().enumerate() {
        let n_to = sizes[t + 1];
        let total: f64 = (0..tr.cells())
            .filter(|&u| !tr.arcs_of(u).is_empty())
            .map(|u| mass[u])
            .sum();
        let scale = if total > 0.0 {
            tr.live_from as f64 * tr.live_to as f64 / total
        } else {
            0.0
        };
        let rows: Vec<f64> = mass.iter().map(|m| m * scale).collect();
        let mut f = vec![0.0; tr.arcs()];
        let mut col: Vec<f64> = vec![0.0; n_to];
        for _ in 0..sweeps.max(1) {
            for (u, &m) in rows.iter().enumerate() {
                let r = tr.arcs_of(u);
                if m <= 0.0 || r.is_empty() {
                    continue;
                }
                other.clear();
                for e in r.clone() {
                    let v = tr.targets[e] as usize;
                    col[v] -= f[e];
                    other.push(col[v].max(0.0));
                }
                water_fill(m, &other, &mut order, &mut f[r.clone()]);
                for e in r {
                    col[tr.targets[e] as usize] += f[e];
                }
            }
        }
        for (u, &m) in rows.iter().enumerate() {
            let r = tr.arcs_of(u);
            if m > 0.0 || r.is_empty() {
                continue;
            }
            let low = r
                .clone()
                .map(|e| col[tr.targets[e] as usize])
                .fold(f64::INFINITY, f64::min);
            let tol = 1e-9 * low.abs().max(1.0);
            for e in r {
                f[e] = if col[tr.targets[e] as usize] <= low + tol {
                    1.0
                } else {
                    0.0
                };
            }
        }
        tr.flow = f;
        mass = col;
        bar.inc(1);
    }
}

/// Split `m` over arcs whose targets already hold `other[i]` so that the filled targets reach a
/// common level: `out[i] = max(0, level - other[i])`, summing to `m`.
fn water_fill(m: f64, other: &[f64], order: &mut Vec<usize>, out: &mut [f64]) {
    order.clear();
    order.extend(0..other.len());
    order.sort_unstable_by(|&a, &b| other[a].total_cmp(&other[b]));
    let mut acc = 0.0;
    let mut level = 0.0;
    for (k, &i) in order.iter().enumerate() {
        acc += other[i];
        let l = (m + acc) / (k + 1) as f64;
        level = l;
        if let Some(&j) = order.get(k + 1) {
            if l <= other[j] {
                break;
            }
        }
    }
    for (o, &c) in out.iter_mut().zip(other) {
        *o = (level - c).max(0.0);
    }
}

/// Replace `tr.flow` by its proportional (maximum-entropy) spread, `iters` fitting rounds.
pub fn proportional(tr: &mut Transition, iters: u32) {
    let n = tr.cells();
    let nr = tr
        .targets
        .iter()
        .map(|&v| v as usize + 1)
        .max()
        .unwrap_or(0);
    let row: Vec<f64> = (0..n).map(|u| tr.outflow(u)).collect();
    let mut col = vec![0.0; nr];
    for (e, &v) in tr.targets.iter().enumerate() {
        col[v as usize] += tr.flow[e];
    }
    let mut w = vec![1.0; tr.arcs()];
    let mut sum = vec![0.0; nr];
    for _ in 0..iters {
        row_step(tr, &row, &mut w);
        sum.fill(0.0);
        for (e, &v) in tr.targets.iter().enumerate() {
            sum[v as usize] += w[e];
        }
        for (e, &v) in tr.targets.iter().enumerate() {
            let s = sum[v as usize];
            w[e] = if s > 0.0 {
                w[e] * col[v as usize] / s
            } else {
                0.0
            };
        }
    }
    row_step(tr, &row, &mut w);
    tr.flow = w;
}

/// Scale every cell's arcs to sum to `row[u]`.
fn row_step(tr: &Transition, row: &[f64], w: &mut [f64]) {
    for (u, &target) in row.iter().enumerate() {
        let r = tr.arcs_of(u);
        let s: f64 = w[r.clone()].iter().sum();
        for x in &mut w[r] {
            *x = if s > 0.0 { *x * target / s } else { 0.0 };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::resolve;
    use crate::flow::{FlowNetwork, FlowOptions, SpreadMode};
    use crate::levelset::LevelSets;

    #[test]
    fn water_fill_levels_the_lowest() {
        let mut order = Vec::new();
        let mut out = vec![0.0; 3];
        water_fill(3.0, &[0.0, 1.0, 5.0], &mut order, &mut out);
        assert_eq!(out, vec![2.0, 1.0, 0.0]);
        water_fill(10.0, &[0.0, 1.0, 5.0], &mut order, &mut out);
        for (a, b) in out.iter().zip([16.0 / 3.0, 13.0 / 3.0, 1.0 / 3.0]) {
            assert!((a - b).abs() < 1e-12, "{out:?}");
        }
        water_fill(1.0, &[2.0, 2.0, 2.0], &mut order, &mut out);
        assert!(out.iter().all(|&x| (x - 1.0 / 3.0).abs() < 1e-15));
    }

    #[test]
    fn spreading_keeps_totals() {
        let sys = resolve("ks-coarse").unwrap().with_steps(5);
        let ls = LevelSets::compute(&sys, false).unwrap();
        let plain = FlowNetwork::build(&ls, &FlowOptions::default(), false).unwrap();
        let prop = FlowNetwork::build(
            &ls,
            &FlowOptions {
                spread: SpreadMode::Proportional { iters: 20 },
                ..Default::default()
            },
            false,
        )
        .unwrap();
        let bal = FlowNetwork::build(
            &ls,
            &FlowOptions {
                spread: SpreadMode::Balanced { sweeps: 10 },
                ..Default::default()
            },
            false,
        )
        .unwrap();
        assert_eq!(prop.flow_ratios(), plain.flow_ratios());
        assert_eq!(bal.flow_ratios(), plain.flow_ratios());
        for t in 0..5 {
            let (p, q) = (&plain.transitions[t], &prop.transitions[t]);
            for u in 0..p.cells() {
                let (a, b) = (p.outflow(u), q.outflow(u));
                assert!((a - b).abs() <= 1e-9 * a.max(1.0), "outflow {a} vs {b}");
            }
            let b = &bal.transitions[t];
            assert_eq!(b.zero_outflow_cells(), 0);
            assert!(b.flow.iter().all(|f| f.is_finite() && *f >= 0.0));
        }
        // Balanced arrival at L_1 from the root: the root's mass is split as evenly as the
        // arcs allow, and at least as evenly as the max flow's.
        let spread = |net: &FlowNetwork| {
            let tr = &net.transitions[0];
            let f = &tr.flow;
            f.iter().cloned().fold(0.0, f64::max) / tr.outflow(0)
        };
        assert!(spread(&bal) <= spread(&plain) + 1e-12);
    }
}
