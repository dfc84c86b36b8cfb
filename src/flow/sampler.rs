//! Drawing trajectories from a solved [`FlowNetwork`].

use super::FlowNetwork;
use crate::dynamics::State;
use crate::error::{Error, Result};
use crate::sampler::{block_rng, Policy, Sampler, Trajectories, BLOCK};
use rand::Rng;
use rayon::prelude::*;

/// Samples trajectories as cell sequences of a [`FlowNetwork`].
///
/// Every trajectory starts at the root cell. At a cell u of L_t the next cell is drawn with
/// probability proportional to the arc's flow (uniform over the arcs when u carries no flow), then
/// the action proportional to that arc's action counts. States are cell centres, actions are the
/// system's control vectors (the angle, and the speed when speed is a control). Trajectories are seeded per block of [`BLOCK`] with [`block_rng`], so
/// results are deterministic and independent of the thread count.
#[derive(Debug, Clone, Copy)]
pub struct FlowSampler<'a> {
    net: &'a FlowNetwork,
    name: &'static str,
}

impl<'a> FlowSampler<'a> {
    /// A sampler over `net`, named `flow`.
    pub fn new(net: &'a FlowNetwork) -> Self {
        Self { net, name: "flow" }
    }

    /// The same sampler under another name (for example `neural-graph` for a
    /// [`FlowNetwork::from_policy`] graph).
    pub fn named(self, name: &'static str) -> Self {
        Self { name, ..self }
    }
}

impl Sampler for FlowSampler<'_> {
    fn name(&self) -> &str {
        self.name
    }

    fn sample(&self, n: usize, steps: usize, seed: u64) -> Result<Trajectories> {
        let net = self.net;
        if n == 0 {
            return Err(Error::Input("cannot sample zero trajectories".into()));
        }
        if steps > net.steps() {
            return Err(Error::Input(format!(
                "{steps} steps requested but the flow network has only {} transitions",
                net.steps()
            )));
        }
        if steps > 0 && net.transitions[0].arcs_of(0).is_empty() {
            return Err(Error::Input(
                "the flow network's root cell has no arcs (everything was pruned)".into(),
            ));
        }
        let ls = &net.levelsets;
        let grid = &ls.system.grid;
        let prop = ls.system.propagator();
        let d = prop.dims();
        crate::limits::trajectories("the number of trajectories", n, steps)?;
        let mut out = Trajectories::zeros_dims(n, steps, d);
        let w = steps + 1;
        let root: State = grid.center(ls.levels[0][0]);
        out.states
            .par_chunks_mut(BLOCK * w)
            .zip(out.actions.par_chunks_mut((BLOCK * steps * d).max(1)))
            .enumerate()
            .for_each(|(b, (states, acts))| {
                let mut rng = block_rng(seed, b);
                for (i, traj) in states.chunks_mut(w).enumerate() {
                    traj[0] = root;
                    let mut u = 0usize;
                    for t in 0..steps {
                        let tr = &net.transitions[t];
                        let range = tr.arcs_of(u);
                        // Pruning guarantees every reachable cell below L_T has arcs.
                        let total = tr.outflow(u);
                        let e = if total > 0.0 {
                            let mut r = rng.random::<f64>() * total;
                            // The last arc with flow, should rounding run past the end.
                            let mut pick = range.clone().rev().find(|&e| tr.flow[e] > 0.0);
                            for e in range.clone() {
                                let f = tr.flow[e];
                                if r < f {
                                    pick = Some(e);
                                    break;
                                }
                                r -= f;
                            }
                            pick.expect("positive total flow")
                        } else {
                            rng.random_range(range)
                        };
                        let ar = tr.actions_of(e);
                        let count: u32 =
                            tr.action_counts[ar.clone()].iter().map(|&c| c as u32).sum();
                        let mut r = rng.random_range(0..count);
                        let mut a = tr.action_ids[ar.end - 1];
                        for k in ar {
                            let c = tr.action_counts[k] as u32;
                            if r < c {
                                a = tr.action_ids[k];
                                break;
                            }
                            r -= c;
                        }
                        u = tr.targets[e] as usize;
                        traj[t + 1] = grid.center(ls.levels[t + 1][u]);
                        let row = (i * steps + t) * d;
                        acts[row..row + d].copy_from_slice(prop.control(a as usize));
                    }
                }
            });
        Ok(out)
    }
}

impl Policy for FlowSampler<'_> {
    /// The flow's p(a | cell of `state` in L_`level`); uniform if the state is not in that level.
    fn probs(&self, level: usize, state: &State, out: &mut [f64]) {
        match self.net.locate(level, state) {
            Some(cell) => self.net.action_probs_into(level, cell, out),
            None => out.fill(1.0 / out.len() as f64),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::resolve;
    use crate::flow::FlowOptions;
    use crate::levelset::LevelSets;

    #[test]
    fn deterministic_consistent_and_checked() {
        let sys = resolve("ks-coarse").unwrap().with_steps(6);
        let ls = LevelSets::compute(&sys, false).unwrap();
        let net = FlowNetwork::build(&ls, &FlowOptions::default(), false).unwrap();
        let s = FlowSampler::new(&net);
        let a = s.sample(2500, 6, 3).unwrap();
        assert_eq!(a, s.sample(2500, 6, 3).unwrap());
        assert_ne!(a, s.sample(2500, 6, 4).unwrap());
        let short = s.sample(10, 2, 3).unwrap();
        assert_eq!(short.steps, 2);
        assert!(matches!(s.sample(10, 7, 3), Err(Error::Input(_))));
        assert!(matches!(s.sample(0, 3, 3), Err(Error::Input(_))));
        // Every step follows an arc whose action set contains the recorded action.
        for i in [0, 1234, 2499] {
            let st = a.states_of(i);
            for t in 0..6 {
                let u = net.locate(t, &st[t]).unwrap();
                let v = net.locate(t + 1, &st[t + 1]).unwrap() as u32;
                let tr = &net.transitions[t];
                let e = tr.arcs_of(u).find(|&e| tr.targets[e] == v).expect("an arc");
                let a_idx = sys
                    .actions
                    .iter()
                    .position(|&x| x == a.actions_of(i)[t])
                    .unwrap();
                assert!(tr.actions_of(e).any(|k| tr.action_ids[k] as usize == a_idx));
            }
        }
        // First actions are drawn with the root's action probabilities.
        let p0 = net.action_probs(0, 0);
        let many = s.sample(40_000, 1, 9).unwrap();
        for (k, &u) in sys.actions.iter().enumerate() {
            let freq = many.actions.iter().filter(|&&x| x == u).count() as f64 / 40_000.0;
            assert!(
                (freq - p0[k]).abs() < 0.01,
                "action {k}: {freq} vs {}",
                p0[k]
            );
        }
        // The policy view agrees with action_probs.
        let mut p = vec![0.0; sys.action_count()];
        s.probs(1, &a.state(0, 1), &mut p);
        let cell = net.locate(1, &a.state(0, 1)).unwrap();
        assert_eq!(p, net.action_probs(1, cell));
    }

    #[test]
    fn speed_controlled_flow_draws_control_vectors_along_its_arcs() {
        let sys = resolve("diff-drive").unwrap().with_steps(4);
        let ls = LevelSets::compute(&sys, false).unwrap();
        let net = FlowNetwork::build(&ls, &FlowOptions::default(), false).unwrap();
        assert!(net.flow_ratios().iter().all(|&r| r > 0.0 && r <= 1.0));
        let t = FlowSampler::new(&net).sample(800, 4, 5).unwrap();
        assert_eq!(t.dims, 2);
        let prop = sys.propagator();
        let mut speeds = std::collections::BTreeSet::new();
        for i in 0..t.n {
            let st = t.states_of(i);
            for (k, u) in t.actions_of(i).chunks(2).enumerate() {
                let a = (0..prop.len())
                    .find(|&a| prop.control(a) == u)
                    .expect("an action");
                let from = net.locate(k, &st[k]).unwrap();
                let to = net.locate(k + 1, &st[k + 1]).unwrap() as u32;
                let tr = &net.transitions[k];
                let e = tr
                    .arcs_of(from)
                    .find(|&e| tr.targets[e] == to)
                    .expect("an arc");
                assert!(tr.actions_of(e).any(|j| tr.action_ids[j] as usize == a));
                speeds.insert((u[1] * 10.0) as i64);
            }
        }
        assert_eq!(speeds.len(), 4, "every speed is drawn: {speeds:?}");
    }
}
