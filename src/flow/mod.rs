//! The flow-network C-Uniform sampler (the original C-Uniform method).
//!
//! For every transition L_t -> L_{t+1} of a set of [`LevelSets`] this module builds a bipartite
//! graph and solves a maximum flow on it:
//!
//! - **Arcs.** Every cell u of L_t is propagated from its samples ([`LevelSets::samples_of`]: 27
//!   sub-cell samples or the centre) by every action. One arc u -> v is kept per cell v of L_{t+1}
//!   that some (sample, action) pair lands in; pairs landing outside L_{t+1} are dropped. Each arc
//!   remembers how many pairs of each action index land on it, so action probabilities are exact
//!   (no inverse dynamics). Arcs are stored in CSR form with `u32` indices (positions in the sorted
//!   level vectors); there is no per-node heap object. On `states` level sets the arcs can leave
//!   from the exact reachable states kept in each cell instead ([`ArcSource::ExactStates`]).
//! - **Pruning.** Dead ends are removed as in the reference (backward: a cell of L_t with no arc to
//!   a live cell of L_{t+1} dies; forward: a cell of L_t, t >= 1, with no arc from a live cell of
//!   L_{t-1} dies). Afterwards every live cell below the last level has an outgoing arc and every
//!   live cell above the root an incoming one, so liveness is implied by the arcs.
//! - **Max flow.** source -> u has capacity n_{t+1}, u -> v is unbounded, v -> sink has capacity
//!   n_t, where n_t counts live cells. If every source arc saturates, a uniform distribution over
//!   L_t moves to a uniform one over L_{t+1}; `flow_ratio = value / (n_t * n_{t+1})` measures how
//!   close it gets (1.0 is exactly C-uniform). The solver ([`maxflow`]) is our own Dinic. The
//!   transitions are independent and are solved in parallel.
//! - **Spreading (optional, [`SpreadMode`]).** A maximum flow is not unique, and an arbitrary one
//!   does not keep long trajectories uniform: the sampler meets L_t with the distribution the
//!   earlier transitions produced, not the uniform one the flow assumed. [`spread`] offers a
//!   proportional rebalancing of the max flow and a balanced (most-uniform arrival) allocation.
//!   Either way `value` and the flow ratio stay those of the maximum flow.
//!
//! [`FlowSampler`] draws trajectories from the result; [`write_flow`] / [`read_flow`] store it.
//! [`FlowNetwork::arrival_distributions`] gives the sampler's exact per-level cell distribution.
//!
//! # Measured (2-core shared machine, December 2026)
//!
//! - Dubins disjoint (`dubins-disjoint`): flow ratios 1, 1, 0.968, 0.946, 0.944, 0.945, 0.952,
//!   0.956, 0.958, 0.962, the reference's OR-Tools values. Trajectory entropy ratio (20 000
//!   trajectories) at level 10: 0.921 with the max flow, 0.958 balanced.
//! - KS coarse (`ks-coarse`): flow ratios 0.886..0.955; trajectory uniformity decays to 0.779 at
//!   level 15 with the max flow, 0.850 balanced (exact arrival entropy 0.804 / 0.881).
//! - KS paper grid (`ks`, 1.07M cells, 20.5M arcs): graph ~9 s CPU, max flow ~8.5 s CPU
//!   (the largest transition ~4 s), 20-28 s wall on two shared cores, 1.2 GB peak memory.
//!   Flow ratios 0.875..0.939; exact arrival entropy at level 15: 0.778 with the max flow,
//!   0.859 balanced (30 sweeps, +12 s single-threaded).
//!
//! # File format (`CUNFLOW\0`, version 1)
//!
//! After the common header of [`crate::fileio`] (magic, version, embedded system config), all
//! integers little endian:
//!
//! | field | content |
//! |---|---|
//! | `u32` | spread mode (0 = none, 1 = proportional, 2 = balanced; plus 16 for [`ArcSource::ExactStates`] arcs), then `u32` iterations |
//! | `u64` L | number of levels (T + 1), then per level: `u64` count and that many `u64` cell keys (sorted) |
//! | `u64` | number of transitions (T), then per transition t: |
//! | `u64` n, `u64` m, `u64` k | cells of L_t, arcs, action entries |
//! | `u32` x (n + 1) | arc offsets per cell of L_t |
//! | `u32` x m | arc targets (positions in L_{t+1}) |
//! | `f64` x m | arc flows (sampling weights) |
//! | `u32` x (m + 1) | action-entry offsets per arc |
//! | `u16` x k, `u16` x k | action indices, and how many (sample, action) pairs of each land on the arc |
//! | `f64` | the maximum-flow value (without spreading, checked against the sum of the arc flows) |
//!
//! followed by the checksum. Readers validate every offset, index and count.
//!
//! The graph building is in `graph`, the maximum flows and the [`FlowNetwork`] in `network`;
//! everything public is re-exported here.
//!
//! [`LevelSets`]: crate::levelset::LevelSets
//! [`LevelSets::samples_of`]: crate::levelset::LevelSets::samples_of

mod graph;
mod io;
pub mod maxflow;
mod network;
mod sampler;
pub mod spread;

pub use graph::Transition;
pub use io::{read_flow, write_flow};
pub use network::{ArcSource, BuildTimes, FlowNetwork, FlowOptions, SpreadMode};
pub use sampler::FlowSampler;

#[cfg(test)]
mod tests {
    use super::graph::prune;
    use super::network::solve;
    use super::*;
    use crate::config::resolve;
    use crate::dynamics::State;
    use crate::error::Error;
    use crate::levelset::LevelSets;
    use crate::sampler::{Policy, Sampler};

    fn dubins() -> FlowNetwork {
        let ls = LevelSets::compute(&resolve("dubins-disjoint").unwrap(), false).unwrap();
        FlowNetwork::build(&ls, &FlowOptions::default(), false).unwrap()
    }

    /// H(counts) / ln(min(N, n)): trajectory-level entropy ratio of one level.
    fn entropy_ratio(counts: &[usize], n_cells: usize) -> f64 {
        let total: usize = counts.iter().sum();
        let h: f64 = counts
            .iter()
            .filter(|&&c| c > 0)
            .map(|&c| {
                let p = c as f64 / total as f64;
                -p * p.ln()
            })
            .sum();
        let cap = (total.min(n_cells) as f64).ln();
        if cap == 0.0 {
            1.0
        } else {
            h / cap
        }
    }

    fn trajectory_entropy(net: &FlowNetwork, n: usize, steps: usize, seed: u64) -> Vec<f64> {
        let trajs = FlowSampler::new(net).sample(n, steps, seed).unwrap();
        let ls = &net.levelsets;
        (0..=steps)
            .map(|t| {
                let mut counts = vec![0usize; ls.levels[t].len()];
                for i in 0..n {
                    let s = trajs.state(i, t);
                    let pos = ls.position(t, ls.system.grid.key(&s)).unwrap();
                    counts[pos] += 1;
                }
                entropy_ratio(&counts, ls.levels[t].len())
            })
            .collect()
    }

    #[test]
    fn dubins_flow_ratios_match_reference() {
        let net = dubins();
        let reference = [
            1.0, 1.0, 0.968, 0.946, 0.944, 0.945, 0.952, 0.956, 0.958, 0.962,
        ];
        let ratios = net.flow_ratios();
        assert_eq!(ratios.len(), reference.len());
        for (t, (&r, &e)) in ratios.iter().zip(&reference).enumerate() {
            // Exact to the reference's three decimals.
            assert_eq!(
                (r * 1000.0).round() / 1000.0,
                e,
                "transition {t}: {r} vs {e} ({ratios:?})"
            );
        }
    }

    #[test]
    fn dubins_structure_is_consistent() {
        let net = dubins();
        let sizes = net.levelsets.sizes();
        for (t, tr) in net.transitions.iter().enumerate() {
            assert_eq!(tr.cells(), sizes[t]);
            assert_eq!(tr.action_offsets.len(), tr.arcs() + 1);
            // No obstacles: nothing is pruned.
            assert_eq!(tr.live_from, sizes[t]);
            assert_eq!(tr.live_to, sizes[t + 1]);
            let mut inflow = vec![0.0; sizes[t + 1]];
            for u in 0..tr.cells() {
                let out = tr.outflow(u);
                assert!(out <= tr.live_to as f64);
                let r = tr.arcs_of(u);
                assert!(tr.targets[r.clone()].windows(2).all(|w| w[0] < w[1]));
                for e in r {
                    assert_eq!(tr.flow[e].fract(), 0.0);
                    inflow[tr.targets[e] as usize] += tr.flow[e];
                    assert!(tr.actions_of(e).all(|i| tr.action_counts[i] > 0));
                }
            }
            assert!(inflow.iter().all(|&f| f <= tr.live_from as f64));
            assert_eq!(inflow.iter().sum::<f64>(), tr.value);
            let na = net.levelsets.system.action_count();
            for u in [0, tr.cells() / 2, tr.cells() - 1] {
                let p = net.action_probs(t, u);
                assert_eq!(p.len(), na);
                assert!((p.iter().sum::<f64>() - 1.0).abs() < 1e-12);
            }
            let (mass, dropped) = net.next_level_mass(t);
            assert_eq!(dropped, 0.0);
            assert!((mass.iter().sum::<f64>() - sizes[t] as f64).abs() < 1e-6);
        }
        assert_eq!(net, dubins(), "deterministic");
        let pi = net.arrival_distributions();
        assert_eq!(pi.len(), sizes.len());
        for (t, p) in pi.iter().enumerate() {
            assert_eq!(p.len(), sizes[t]);
            assert!((p.iter().sum::<f64>() - 1.0).abs() < 1e-9);
        }
        // The first two transitions have flow ratio 1: exactly uniform arrival.
        for p in &pi[..=2] {
            let n = p.len() as f64;
            assert!(p.iter().all(|&x| (x - 1.0 / n).abs() < 1e-12));
        }
    }

    #[test]
    fn dubins_trajectories_are_uniform() {
        // The arbitrary maximum flow: measured 1.0 .. 0.916 at level 10 (the reference's OR-Tools
        // flow gives 0.931 with 10 000 trajectories), so only >= 0.90 holds.
        let net = dubins();
        let h = trajectory_entropy(&net, 20_000, net.steps(), 11);
        for (t, &r) in h.iter().enumerate() {
            assert!(r >= 0.90, "max flow, level {t}: {r} ({h:?})");
        }
        // The balanced allocation keeps every level >= 0.95 (measured 0.958 at level 10).
        let options = FlowOptions {
            spread: SpreadMode::Balanced { sweeps: 30 },
            ..Default::default()
        };
        let balanced = FlowNetwork::build(&net.levelsets, &options, false).unwrap();
        assert_eq!(balanced.flow_ratios(), net.flow_ratios());
        let h = trajectory_entropy(&balanced, 20_000, net.steps(), 11);
        for (t, &r) in h.iter().enumerate() {
            assert!(r >= 0.95, "balanced, level {t}: {r} ({h:?})");
        }
    }

    #[test]
    fn spread_mode_names() {
        for m in [
            SpreadMode::None,
            SpreadMode::Proportional { iters: 7 },
            SpreadMode::Balanced { sweeps: 7 },
        ] {
            let back = SpreadMode::from_name(m.name(), 7).unwrap();
            assert_eq!(back.name(), m.name());
        }
        assert_eq!(
            SpreadMode::from_name("balanced", 3).unwrap(),
            SpreadMode::Balanced { sweeps: 3 }
        );
        assert!(matches!(
            SpreadMode::from_name("max", 1),
            Err(Error::Input(_))
        ));
    }

    #[test]
    fn random_walk_is_exactly_uniform() {
        // 2-D random walk, centre-only propagation, overlapping levels of 100t + 1 cells.
        let ls = LevelSets::compute(&resolve("random-walk").unwrap(), false).unwrap();
        let net = FlowNetwork::build(&ls, &FlowOptions::default(), false).unwrap();
        let ratios = net.flow_ratios();
        assert!(ratios.iter().all(|&r| r == 1.0), "{ratios:?}");
        for p in net.arrival_distributions() {
            let n = p.len() as f64;
            assert!(p.iter().all(|&x| (x - 1.0 / n).abs() < 1e-9));
        }
    }

    #[test]
    fn pruning_removes_dead_ends() {
        // A 3-level toy: L_1 cell 1 has no arc onward (dies backward), L_2 cell 1 has no incoming
        // arc (dies forward).
        let mk = |offsets: Vec<u32>, targets: Vec<u32>| {
            let m = targets.len();
            let mut tr = Transition {
                offsets,
                targets,
                flow: vec![0.0; m],
                action_offsets: (0..=m as u32).collect(),
                action_ids: vec![0; m],
                action_counts: vec![1; m],
                ..Default::default()
            };
            tr.refresh(3);
            tr
        };
        let mut trs = vec![mk(vec![0, 2], vec![0, 1]), mk(vec![0, 1, 1], vec![0])];
        prune(&mut trs, &[1, 2, 2]);
        assert_eq!(trs[0].targets, vec![0]);
        assert_eq!((trs[0].live_from, trs[0].live_to), (1, 1));
        assert_eq!(trs[1].offsets, vec![0, 1, 1]);
        solve(&mut trs[0]);
        assert_eq!(trs[0].flow_ratio(), 1.0);
    }

    /// A state-feedback policy on its own action set: fixed probabilities skewed to the left.
    struct Skewed(Vec<f64>);
    impl Policy for Skewed {
        fn actions(&self) -> Option<&[f64]> {
            Some(&self.0)
        }
        fn probs(&self, _level: usize, _state: &State, out: &mut [f64]) {
            let n = out.len();
            let total = (n * (n + 1) / 2) as f64;
            for (i, o) in out.iter_mut().enumerate() {
                *o = (n - i) as f64 / total;
            }
        }
    }

    #[test]
    fn policy_graph_weights_arcs_by_the_policy_and_stays_in_the_level_sets() {
        let sys = resolve("ks-coarse").unwrap().with_steps(4);
        let ls = LevelSets::compute(&sys, false).unwrap();
        let actions: Vec<f64> = (0..7).map(|i| (i as f64 - 3.0) * 0.15).collect();
        let policy = Skewed(actions.clone());
        let mut p = vec![0.0; 7];
        policy.probs(0, &[0.0; 3], &mut p);
        let net = FlowNetwork::from_policy(&ls, &policy, false).unwrap();
        assert_eq!(net.steps(), 4);
        assert_eq!(net.levelsets.system.actions, actions);
        for tr in &net.transitions {
            for e in 0..tr.arcs() {
                // Every (sample, action) pair of the arc carries p(a).
                let want: f64 = tr
                    .actions_of(e)
                    .map(|i| p[tr.action_ids[i] as usize] * tr.action_counts[i] as f64)
                    .sum();
                assert!(
                    (tr.flow[e] - want).abs() < 1e-12,
                    "{} vs {want}",
                    tr.flow[e]
                );
            }
        }
        let a = FlowSampler::new(&net).sample(500, 4, 3).unwrap();
        assert_eq!(a, FlowSampler::new(&net).sample(500, 4, 3).unwrap());
        for i in 0..a.n {
            for t in 0..=4 {
                assert!(
                    net.locate(t, &a.state(i, t)).is_some(),
                    "trajectory {i} left L_{t}"
                );
            }
            for t in 0..4 {
                assert!(actions.contains(&a.actions_of(i)[t]));
            }
        }
        // The skew shows: left turns (low indices) dominate the first step.
        let left = (0..a.n).filter(|&i| a.actions_of(i)[0] < 0.0).count();
        assert!(left > a.n / 2, "{left} of {}", a.n);
    }

    /// Exact-state arcs: each cell's arcs are the cells of L_{t+1} that its exact states
    /// reach, every action counted once per (state, action) pair landing there; they differ
    /// from the sub-cell arcs; `cells`-mode sets, which have no exact states, are refused.
    #[test]
    fn exact_state_arcs_follow_the_exact_states() {
        use std::collections::BTreeMap;
        let mut c = resolve("ks-coarse").unwrap().config;
        c.levelset.propagation = crate::config::Propagation::States;
        let ls = LevelSets::compute(&c.build().unwrap().with_steps(4), false).unwrap();
        let ex = ls.exact_states().unwrap();
        let sys = &ls.system;
        let prop = sys.batched_propagator_with(&sys.actions);
        let mut next = vec![[0.0; 3]; prop.len()];
        for (t, states) in ex.iter().enumerate().take(ls.steps()) {
            let tr = super::graph::build_arcs(&ls, t, None, Some(states)).unwrap();
            let mut want: BTreeMap<(usize, u32, u16), u16> = BTreeMap::new();
            for s in states {
                let u = ls.position(t, sys.grid.key(s)).unwrap();
                prop.step_all(s, &mut next);
                for (a, y) in next.iter().enumerate() {
                    if let Some(v) = ls.position(t + 1, sys.grid.key(y)) {
                        *want.entry((u, v as u32, a as u16)).or_default() += 1;
                    }
                }
            }
            let mut got = BTreeMap::new();
            for u in 0..tr.cells() {
                for e in tr.arcs_of(u) {
                    for i in tr.actions_of(e) {
                        got.insert((u, tr.targets[e], tr.action_ids[i]), tr.action_counts[i]);
                    }
                }
            }
            assert!(!want.is_empty());
            assert_eq!(got, want, "transition {t}");
        }
        let exact = FlowOptions {
            arcs: ArcSource::ExactStates,
            ..Default::default()
        };
        let sub = FlowNetwork::build(&ls, &FlowOptions::default(), false).unwrap();
        let net = FlowNetwork::build(&ls, &exact, false).unwrap();
        assert_eq!(
            (sub.arcs, net.arcs),
            (ArcSource::SubCells, ArcSource::ExactStates)
        );
        assert_ne!(sub.transitions, net.transitions);
        assert_ne!(sub, net);
        let cells =
            LevelSets::compute(&resolve("ks-coarse").unwrap().with_steps(2), false).unwrap();
        let e = FlowNetwork::build(&cells, &exact, false)
            .unwrap_err()
            .to_string();
        assert!(e.contains("propagation = \"states\""), "{e}");
        assert_eq!(
            ArcSource::from_name("exact-states").unwrap(),
            ArcSource::ExactStates
        );
        assert_eq!(
            ArcSource::from_name(ArcSource::SubCells.name()).unwrap(),
            ArcSource::SubCells
        );
        assert!(ArcSource::from_name("centres").is_err());
    }
}
