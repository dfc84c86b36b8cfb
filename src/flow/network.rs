//! The network: maximum flows on the transition graphs ([`FlowNetwork::build`]), the policy
//! graph ([`FlowNetwork::from_policy`]), and what the sampler and the metrics read from them.

use super::graph::{build_arcs, prune, Transition};
use super::{maxflow, spread};
use crate::dynamics::State;
use crate::error::{Error, Result};
use crate::grid::CellKey;
use crate::levelset::LevelSets;
use crate::progress;
use crate::sampler::Policy;
use rayon::prelude::*;

/// Which states of each cell of L_t the graph steps by every action to find the cell's arcs
/// into L_{t+1}.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ArcSource {
    /// The cell's sub-cell samples, 3 per dimension (the paper's and the released code's
    /// graph): points spread over the whole cell volume, reachable or not.
    #[default]
    SubCells,
    /// The exact reachable states `states`-propagated level sets keep in the cell
    /// ([`LevelSets::exact_states`], 1 to `3^dims` per cell): an arc exists only where a real
    /// trajectory of the level-set actions goes, so the flow's actions, executed on the
    /// continuous dynamics, stay in the level sets longer. `cells`-mode sets have no exact
    /// states and are refused.
    ExactStates,
}

impl ArcSource {
    /// Parse a source by name (`sub-cells`, `exact-states`), for command lines.
    pub fn from_name(name: &str) -> Result<Self> {
        match name {
            "sub-cells" => Ok(ArcSource::SubCells),
            "exact-states" => Ok(ArcSource::ExactStates),
            other => Err(Error::Input(format!(
                "unknown arc source `{other}` (expected sub-cells or exact-states)"
            ))),
        }
    }

    /// The source's name, as accepted by [`ArcSource::from_name`].
    pub fn name(&self) -> &'static str {
        match self {
            ArcSource::SubCells => "sub-cells",
            ArcSource::ExactStates => "exact-states",
        }
    }
}

/// How the flow of each cell is distributed over its arcs once the maximum flow is known.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum SpreadMode {
    /// Keep the arbitrary maximum flow the solver returns (the reference behaviour).
    #[default]
    None,
    /// Rebalance the maximum flow by iterative proportional fitting, `iters` rounds
    /// ([`spread::proportional`]): the maximum-entropy flow with the same per-cell totals.
    Proportional {
        /// Number of fitting rounds.
        iters: u32,
    },
    /// Route, level by level, the mass the sampler actually brings to each cell of L_t so that
    /// the arrival distribution over L_{t+1} is as uniform as possible
    /// ([`spread::balanced`], `sweeps` water-filling sweeps per transition).
    Balanced {
        /// Number of block-coordinate sweeps per transition.
        sweeps: u32,
    },
}

impl SpreadMode {
    /// Parse a mode by name (`none`, `proportional`, `balanced`), with `iters` rounds or
    /// sweeps for the latter two (for command lines and configs).
    pub fn from_name(name: &str, iters: u32) -> Result<Self> {
        match name {
            "none" => Ok(SpreadMode::None),
            "proportional" => Ok(SpreadMode::Proportional { iters }),
            "balanced" => Ok(SpreadMode::Balanced { sweeps: iters }),
            other => Err(Error::Input(format!(
                "unknown spread mode `{other}` (expected none, proportional or balanced)"
            ))),
        }
    }

    /// The mode's name, as accepted by [`SpreadMode::from_name`].
    pub fn name(&self) -> &'static str {
        match self {
            SpreadMode::None => "none",
            SpreadMode::Proportional { .. } => "proportional",
            SpreadMode::Balanced { .. } => "balanced",
        }
    }
}

/// Options of [`FlowNetwork::build`].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FlowOptions {
    /// Post-processing of the maximum flow.
    pub spread: SpreadMode,
    /// The states the arcs leave from.
    pub arcs: ArcSource,
}

/// Level sets plus one solved [`Transition`] per step: everything the flow sampler needs.
#[derive(Debug, Clone)]
pub struct FlowNetwork {
    /// The level sets the network was built on (L_0..L_T).
    pub levelsets: LevelSets,
    /// `transitions[t]` connects L_t to L_{t+1}, t = 0..T-1.
    pub transitions: Vec<Transition>,
    /// The spreading applied after the maximum flow.
    pub spread: SpreadMode,
    /// The states the arcs were found from.
    pub arcs: ArcSource,
}

impl PartialEq for FlowNetwork {
    fn eq(&self, other: &Self) -> bool {
        self.levelsets.system == other.levelsets.system
            && self.levelsets.levels == other.levelsets.levels
            && self.transitions == other.transitions
            && self.spread == other.spread
            && self.arcs == other.arcs
    }
}

/// Wall-clock seconds of the stages of [`FlowNetwork::build_timed`].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BuildTimes {
    /// Building the arcs (propagating every sample by every action) and pruning.
    pub graph: f64,
    /// Solving the maximum flows (all transitions, in parallel).
    pub max_flow: f64,
    /// The optional spreading.
    pub spread: f64,
}

impl FlowNetwork {
    /// Build the graphs, prune dead ends and solve every transition's maximum flow.
    pub fn build(ls: &LevelSets, options: &FlowOptions, show: bool) -> Result<Self> {
        Ok(Self::build_timed(ls, options, show)?.0)
    }

    /// [`FlowNetwork::build`], also returning how long each stage took.
    pub fn build_timed(
        ls: &LevelSets,
        options: &FlowOptions,
        show: bool,
    ) -> Result<(Self, BuildTimes)> {
        let mut times = BuildTimes::default();
        let clock = std::time::Instant::now();
        let steps = ls.steps();
        if ls.system.action_count() > u16::MAX as usize {
            return Err(Error::Input("more than 65535 actions".into()));
        }
        if ls.levels.iter().any(|l| l.len() >= u32::MAX as usize) {
            return Err(Error::Input("a level set has 2^32 cells or more".into()));
        }
        let bar = progress::bar(steps as u64, "flow graph", show);
        let mut transitions = Vec::with_capacity(steps);
        // The exact states of every level, when the arcs leave from them (one recomputation
        // of the sets; an error for `cells`-mode sets).
        let exact = match options.arcs {
            ArcSource::SubCells => None,
            ArcSource::ExactStates => Some(ls.exact_states()?),
        };
        for t in 0..steps {
            let from = exact.as_ref().map(|e| e[t].as_slice());
            transitions.push(build_arcs(ls, t, None, from)?);
            bar.inc(1);
        }
        bar.finish_and_clear();
        prune(&mut transitions, &ls.sizes());
        times.graph = clock.elapsed().as_secs_f64();

        let bar = progress::bar(steps as u64, "max flow", show);
        transitions.par_iter_mut().for_each(|tr| {
            solve(tr);
            if let SpreadMode::Proportional { iters } = options.spread {
                spread::proportional(tr, iters);
            }
            bar.inc(1);
        });
        bar.finish_and_clear();
        times.max_flow = clock.elapsed().as_secs_f64() - times.graph;
        if let SpreadMode::Balanced { sweeps } = options.spread {
            let bar = progress::bar(steps as u64, "balance", show);
            spread::balanced(&mut transitions, &ls.sizes(), sweeps, &bar);
            bar.finish_and_clear();
        }
        times.spread = clock.elapsed().as_secs_f64() - times.graph - times.max_flow;
        let net = Self {
            levelsets: ls.clone(),
            transitions,
            spread: options.spread,
            arcs: options.arcs,
        };
        Ok((net, times))
    }

    /// The level-set graph weighted by a state-feedback policy instead of a maximum flow: the
    /// "graph variant" of Neural C-Uniform in the reference code ([`ArcSource::SubCells`]
    /// arcs). Every sub-cell sample of a
    /// cell u of L_t is stepped under each of the policy's actions; the weight of arc (u, v) is
    /// the summed probability `p(a | s)` of the pairs that land in v, and pairs leaving L_{t+1}
    /// are dropped (so [`FlowSampler`] renormalises over the arcs that stay in the level
    /// sets). Dead ends are pruned as for the flow. The network's actions become the
    /// sampler's; `spread` is recorded as [`SpreadMode::None`].
    ///
    /// [`FlowSampler`]: super::FlowSampler
    pub fn from_policy(ls: &LevelSets, policy: &dyn Policy, show: bool) -> Result<Self> {
        let steps = ls.steps();
        let mut ls = ls.clone();
        if let Some(a) = policy.actions() {
            ls.system.actions = a.to_vec();
            if ls.system.action_count() > u16::MAX as usize {
                return Err(Error::Input("more than 65535 actions".into()));
            }
        }
        let bar = progress::bar(steps as u64, "policy graph", show);
        let mut transitions = Vec::with_capacity(steps);
        for t in 0..steps {
            transitions.push(build_arcs(&ls, t, Some(policy), None)?);
            bar.inc(1);
        }
        bar.finish_and_clear();
        prune(&mut transitions, &ls.sizes());
        for tr in &mut transitions {
            tr.value = tr.flow.iter().sum();
        }
        Ok(Self {
            levelsets: ls,
            transitions,
            spread: SpreadMode::None,
            arcs: ArcSource::SubCells,
        })
    }

    /// Number of steps T.
    pub fn steps(&self) -> usize {
        self.transitions.len()
    }

    /// The flow ratio of every transition.
    pub fn flow_ratios(&self) -> Vec<f64> {
        self.transitions
            .iter()
            .map(Transition::flow_ratio)
            .collect()
    }

    /// Per transition, how many live cells carry no flow.
    pub fn zero_outflow_counts(&self) -> Vec<usize> {
        self.transitions
            .iter()
            .map(Transition::zero_outflow_cells)
            .collect()
    }

    /// p(a | u) for cell `cell` (position in L_t) over the system's actions:
    /// `sum_v f(u,v)/F_u * count_a(u,v)/count(u,v)`, with the arc probabilities of
    /// [`Transition::arc_probs`]. A dead cell, or any cell of the last level, gets uniform actions.
    pub fn action_probs(&self, t: usize, cell: usize) -> Vec<f64> {
        let na = self.levelsets.system.action_count();
        let mut out = vec![0.0; na];
        self.action_probs_into(t, cell, &mut out);
        out
    }

    /// [`FlowNetwork::action_probs`] written into `out` (length = number of actions).
    pub fn action_probs_into(&self, t: usize, cell: usize, out: &mut [f64]) {
        out.fill(0.0);
        let tr = match self.transitions.get(t) {
            Some(tr) if !tr.arcs_of(cell).is_empty() => tr,
            _ => {
                out.fill(1.0 / out.len() as f64);
                return;
            }
        };
        for (e, p) in tr.arc_probs(cell) {
            let r = tr.actions_of(e);
            let total: f64 = tr.action_counts[r.clone()].iter().map(|&c| c as f64).sum();
            for i in r {
                out[tr.action_ids[i] as usize] += p * tr.action_counts[i] as f64 / total;
            }
        }
    }

    /// One-step mass over the cells of L_{k+1} when every cell of L_k has weight 1 and moves
    /// along the arcs with the probabilities of [`Transition::arc_probs`]. Returns the mass per
    /// cell of L_{k+1} (in key order) and the mass dropped (the weight of dead cells of L_k).
    /// The input of the flow sampler's one-step uniformity metric.
    ///
    /// # Panics
    /// If `k >= T`.
    pub fn next_level_mass(&self, k: usize) -> (Vec<f64>, f64) {
        let tr = &self.transitions[k];
        let mut mass = vec![0.0; self.levelsets.levels[k + 1].len()];
        let mut dropped = 0.0;
        for u in 0..tr.cells() {
            if tr.arcs_of(u).is_empty() {
                dropped += 1.0;
            }
            for (e, p) in tr.arc_probs(u) {
                mass[tr.targets[e] as usize] += p;
            }
        }
        (mass, dropped)
    }

    /// The exact distribution of the sampler's cell at every level: `out[t][u]` is the
    /// probability that a [`FlowSampler`] trajectory is in cell u of L_t (exact propagation of
    /// the root's unit mass along the arc probabilities, no sampling noise). The multi-step
    /// counterpart of [`FlowNetwork::next_level_mass`].
    ///
    /// [`FlowSampler`]: super::FlowSampler
    pub fn arrival_distributions(&self) -> Vec<Vec<f64>> {
        let mut out = Vec::with_capacity(self.steps() + 1);
        let mut mass = vec![0.0; self.levelsets.levels[0].len()];
        mass[0] = 1.0;
        for (t, tr) in self.transitions.iter().enumerate() {
            let mut next = vec![0.0; self.levelsets.levels[t + 1].len()];
            for (u, &m) in mass.iter().enumerate() {
                if m > 0.0 {
                    for (e, p) in tr.arc_probs(u) {
                        next[tr.targets[e] as usize] += m * p;
                    }
                }
            }
            out.push(mass);
            mass = next;
        }
        out.push(mass);
        out
    }

    /// The one-step metric of the sampler on every transition, from
    /// [`FlowNetwork::next_level_mass`].
    pub fn one_step(&self) -> crate::metrics::OneStep {
        let masses: Vec<_> = (0..self.steps()).map(|k| self.next_level_mass(k)).collect();
        crate::metrics::OneStep::from_masses(&self.levelsets, &masses)
    }

    /// Position of `state`'s cell in L_t, if it is there.
    pub fn locate(&self, t: usize, state: &State) -> Option<usize> {
        let key: CellKey = self.levelsets.system.grid.key(state);
        self.levelsets.position(t, key)
    }
}

/// Solve the maximum flow of one transition into its `flow` and `value`.
pub(super) fn solve(tr: &mut Transition) {
    let nl = tr.cells();
    let nr_len = tr
        .targets
        .iter()
        .map(|&v| v as usize + 1)
        .max()
        .unwrap_or(0);
    let src_cap: Vec<u32> = (0..nl)
        .map(|u| {
            if tr.arcs_of(u).is_empty() {
                0
            } else {
                tr.live_to as u32
            }
        })
        .collect();
    let sink_cap = vec![tr.live_from as u32; nr_len];
    let mf = maxflow::max_flow(&tr.offsets, &tr.targets, &src_cap, &sink_cap);
    tr.flow = mf.flow.into_iter().map(|f| f as f64).collect();
    tr.value = mf.value as f64;
}
