//! Spreading a maximum flow over the arcs (the optional [`super::SpreadMode::Proportional`]).
//!
//! A maximum flow is far from unique, and a solver returns whichever one its search order finds:
//! typically a cell sends all its flow down a few arcs and leaves the rest empty. Sampling then
//! follows few paths and trajectory uniformity decays with the horizon. Here the flow is
//! replaced by the maximum-entropy flow with the same per-cell totals: iterative proportional
//! fitting (Sinkhorn scaling) on the arc support, starting from one unit per arc, alternately
//! scales each source cell's arcs to its max-flow outflow F_u and each target cell's arcs to its
//! inflow G_v. The marginals come from a feasible flow, so the iteration converges; it ends with
//! a row step, so the flow value and every outflow are kept exactly (up to rounding) while the
//! inflows are matched approximately.

use super::Transition;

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
    tr.value = tr.flow.iter().sum();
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
