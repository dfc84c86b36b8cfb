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
//!   level vectors); there is no per-node heap object.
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
//! | `u32` | spread mode (0 = none, 1 = proportional, 2 = balanced), then `u32` iterations |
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

mod io;
pub mod maxflow;
mod sampler;
pub mod spread;

pub use io::{read_flow, write_flow};
pub use sampler::FlowSampler;

use crate::dynamics::{Dynamics, State};
use crate::error::{Error, Result};
use crate::grid::CellKey;
use crate::levelset::LevelSets;
use crate::progress;
use crate::sampler::Policy;
use rayon::prelude::*;
use rustc_hash::FxHashMap;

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
}

/// One transition L_t -> L_{t+1}: the arcs, their action counts and their flows.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Transition {
    /// CSR offsets: the arcs of cell u of L_t are `offsets[u]..offsets[u + 1]` (length |L_t| + 1).
    pub offsets: Vec<u32>,
    /// Arc targets, as positions in L_{t+1}. Sorted and unique per cell.
    pub targets: Vec<u32>,
    /// Flow on each arc: the maximum flow (integral), or its spread ([`SpreadMode`]). The
    /// sampler takes arcs with probability proportional to it.
    pub flow: Vec<f64>,
    /// CSR offsets into the action entries: arc e owns `action_offsets[e]..action_offsets[e + 1]`.
    pub action_offsets: Vec<u32>,
    /// Action index of each entry, increasing within an arc.
    pub action_ids: Vec<u16>,
    /// Number of (sample, action) pairs of that action that land on the arc (> 0).
    pub action_counts: Vec<u16>,
    /// The maximum-flow value (the sum of `flow` unless spread).
    pub value: f64,
    /// Live cells of L_t (cells with arcs): n_t.
    pub live_from: usize,
    /// Live cells of L_{t+1} (cells with incoming arcs): n_{t+1}.
    pub live_to: usize,
}

impl Transition {
    /// Number of cells of L_t.
    pub fn cells(&self) -> usize {
        self.offsets.len() - 1
    }

    /// Number of arcs.
    pub fn arcs(&self) -> usize {
        self.targets.len()
    }

    /// The arc range of cell `u` of L_t.
    #[inline]
    pub fn arcs_of(&self, u: usize) -> std::ops::Range<usize> {
        self.offsets[u] as usize..self.offsets[u + 1] as usize
    }

    /// The action-entry range of arc `e`.
    #[inline]
    pub fn actions_of(&self, e: usize) -> std::ops::Range<usize> {
        self.action_offsets[e] as usize..self.action_offsets[e + 1] as usize
    }

    /// Total flow out of cell `u`.
    pub fn outflow(&self, u: usize) -> f64 {
        self.flow[self.arcs_of(u)].iter().sum()
    }

    /// `value / (n_t * n_{t+1})` for the maximum flow: 1.0 means the transition is exactly
    /// C-uniform.
    pub fn flow_ratio(&self) -> f64 {
        let denom = self.live_from as f64 * self.live_to as f64;
        if denom == 0.0 {
            0.0
        } else {
            self.value / denom
        }
    }

    /// Live cells of L_t that carry no flow (sampling falls back to uniform over their arcs).
    pub fn zero_outflow_cells(&self) -> usize {
        (0..self.cells())
            .filter(|&u| !self.arcs_of(u).is_empty() && self.outflow(u) == 0.0)
            .count()
    }

    /// The probability of each arc of `u` being taken: flow-proportional, or uniform over the
    /// arcs when `u` carries no flow. Empty for a dead cell.
    pub fn arc_probs(&self, u: usize) -> impl Iterator<Item = (usize, f64)> + '_ {
        let range = self.arcs_of(u);
        let total = self.outflow(u);
        let deg = range.len() as f64;
        range.map(move |e| {
            let p = if total > 0.0 {
                self.flow[e] / total
            } else {
                1.0 / deg
            };
            (e, p)
        })
    }

    /// Recompute `live_from` and `live_to` from the arrays.
    fn refresh(&mut self, n_to: usize) {
        self.live_from = (0..self.cells())
            .filter(|&u| !self.arcs_of(u).is_empty())
            .count();
        let mut hit = vec![false; n_to];
        for &v in &self.targets {
            hit[v as usize] = true;
        }
        self.live_to = hit.iter().filter(|&&h| h).count();
    }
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
}

impl PartialEq for FlowNetwork {
    fn eq(&self, other: &Self) -> bool {
        self.levelsets.system == other.levelsets.system
            && self.levelsets.levels == other.levelsets.levels
            && self.transitions == other.transitions
            && self.spread == other.spread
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
        if ls.system.actions.len() > u16::MAX as usize {
            return Err(Error::Input("more than 65535 actions".into()));
        }
        if ls.levels.iter().any(|l| l.len() >= u32::MAX as usize) {
            return Err(Error::Input("a level set has 2^32 cells or more".into()));
        }
        let bar = progress::bar(steps as u64, "flow graph", show);
        let mut transitions = Vec::with_capacity(steps);
        for t in 0..steps {
            transitions.push(build_arcs(ls, t, None)?);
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
        };
        Ok((net, times))
    }

    /// The level-set graph weighted by a state-feedback policy instead of a maximum flow: the
    /// "graph variant" of Neural C-Uniform in the reference code. Every sub-cell sample of a
    /// cell u of L_t is stepped under each of the policy's actions; the weight of arc (u, v) is
    /// the summed probability `p(a | s)` of the pairs that land in v, and pairs leaving L_{t+1}
    /// are dropped (so [`FlowSampler`] renormalises over the arcs that stay in the level
    /// sets). Dead ends are pruned as for the flow. The network's actions become the
    /// sampler's; `spread` is recorded as [`SpreadMode::None`].
    pub fn from_policy(ls: &LevelSets, policy: &dyn Policy, show: bool) -> Result<Self> {
        let steps = ls.steps();
        let mut ls = ls.clone();
        if let Some(a) = policy.actions() {
            if a.len() > u16::MAX as usize {
                return Err(Error::Input("more than 65535 actions".into()));
            }
            ls.system.actions = a.to_vec();
        }
        let bar = progress::bar(steps as u64, "policy graph", show);
        let mut transitions = Vec::with_capacity(steps);
        for t in 0..steps {
            transitions.push(build_arcs(&ls, t, Some(policy))?);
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
        let na = self.levelsets.system.actions.len();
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

/// Arcs of transition t under the system's actions: flows zero, or with `policy` the summed
/// probability `sum p(a | s)` of the (sub-cell sample s, action a) pairs that land on the arc
/// ([`FlowNetwork::from_policy`] sets the system's actions to the policy's own).
fn build_arcs(ls: &LevelSets, t: usize, policy: Option<&dyn Policy>) -> Result<Transition> {
    let sys = &ls.system;
    let actions = &sys.actions;
    let na = actions.len();
    let from = &ls.levels[t];
    let to = &ls.levels[t + 1];
    // Hash lookup of L_{t+1} positions: one probe instead of a cache-missing binary search
    // over a level of up to ~250k keys (the dominant cost of graph building otherwise).
    let index: FxHashMap<CellKey, u32> =
        to.iter().enumerate().map(|(i, &k)| (k, i as u32)).collect();

    struct Chunk {
        degree: Vec<u32>,
        targets: Vec<u32>,
        weights: Vec<f64>,
        entries: Vec<u32>,
        ids: Vec<u16>,
        counts: Vec<u16>,
    }
    let samples = ls.samples_of(from[0]).len();
    // With a policy, its probabilities are computed per block of cells before the parallel
    // part: network policies serialise inference behind a lock, which a rayon worker must
    // not take (work stealing could re-enter it on the same thread).
    let block = if policy.is_some() {
        8192
    } else {
        from.len().max(1)
    };
    let mut chunks: Vec<Chunk> = Vec::new();
    for cells_block in from.chunks(block) {
        let mut probs = Vec::new();
        if let Some(p) = policy {
            let states: Vec<State> = cells_block.iter().flat_map(|&k| ls.samples_of(k)).collect();
            debug_assert_eq!(states.len(), cells_block.len() * samples);
            probs = vec![0.0; states.len() * na];
            p.probs_batch(t, &states, &mut probs);
        }
        let probs = &probs;
        chunks.par_extend(cells_block.par_chunks(512).enumerate().map(|(ci, cells)| {
            let mut c = Chunk {
                degree: Vec::with_capacity(cells.len()),
                targets: Vec::new(),
                weights: Vec::new(),
                entries: Vec::new(),
                ids: Vec::new(),
                counts: Vec::new(),
            };
            let mut next = vec![[0.0; 3]; na];
            let mut counter = Counter::new(samples * na, na);
            let mut row = ci * 512 * samples;
            for &cell in cells {
                counter.clear();
                for s in ls.samples_of(cell) {
                    sys.model.step_all(&s, actions, sys.dt, &mut next);
                    for (a, y) in next.iter().enumerate() {
                        let w = probs.get(row * na + a).copied().unwrap_or(0.0);
                        counter.add(sys.grid.key(y), a, w);
                    }
                    row += 1;
                }
                let mut deg = 0u32;
                for (key, counts, w) in counter.sorted() {
                    if let Some(&v) = index.get(&key) {
                        deg += 1;
                        c.targets.push(v);
                        c.weights.push(w);
                        let mut n = 0u32;
                        for (a, &k) in counts.iter().enumerate() {
                            if k > 0 {
                                c.ids.push(a as u16);
                                c.counts.push(k);
                                n += 1;
                            }
                        }
                        c.entries.push(n);
                    }
                }
                c.degree.push(deg);
            }
            c
        }));
    }

    let arcs: usize = chunks.iter().map(|c| c.targets.len()).sum();
    let entries: usize = chunks.iter().map(|c| c.ids.len()).sum();
    if arcs >= u32::MAX as usize || entries >= u32::MAX as usize {
        return Err(Error::Input(format!(
            "transition {t} has too many arcs for u32 offsets"
        )));
    }
    let mut tr = Transition {
        offsets: Vec::with_capacity(from.len() + 1),
        targets: Vec::with_capacity(arcs),
        flow: Vec::with_capacity(arcs),
        action_offsets: Vec::with_capacity(arcs + 1),
        action_ids: Vec::with_capacity(entries),
        action_counts: Vec::with_capacity(entries),
        ..Default::default()
    };
    tr.offsets.push(0);
    tr.action_offsets.push(0);
    let (mut off, mut aoff) = (0u32, 0u32);
    for c in chunks {
        for d in c.degree {
            off += d;
            tr.offsets.push(off);
        }
        for n in c.entries {
            aoff += n;
            tr.action_offsets.push(aoff);
        }
        tr.targets.extend_from_slice(&c.targets);
        tr.flow.extend_from_slice(&c.weights);
        tr.action_ids.extend_from_slice(&c.ids);
        tr.action_counts.extend_from_slice(&c.counts);
    }
    tr.refresh(to.len());
    Ok(tr)
}

/// Per-cell tally of (target cell, action) pairs: a small open-addressing table keyed by cell,
/// with a dense count row per distinct cell. Much cheaper than sorting every pair.
struct Counter {
    na: usize,
    mask: usize,
    slots: Vec<u32>,
    used: Vec<usize>,
    keys: Vec<CellKey>,
    counts: Vec<u16>,
    /// Summed pair weight per distinct cell.
    weights: Vec<f64>,
    order: Vec<u32>,
}

const EMPTY: u32 = u32::MAX;

impl Counter {
    /// A tally for at most `pairs` distinct cells and `na` actions.
    fn new(pairs: usize, na: usize) -> Self {
        let size = (2 * pairs.max(1)).next_power_of_two();
        Self {
            na,
            mask: size - 1,
            slots: vec![EMPTY; size],
            used: Vec::with_capacity(pairs),
            keys: Vec::with_capacity(pairs),
            counts: Vec::with_capacity(pairs * na),
            weights: Vec::with_capacity(pairs),
            order: Vec::with_capacity(pairs),
        }
    }

    fn clear(&mut self) {
        for &i in &self.used {
            self.slots[i] = EMPTY;
        }
        self.used.clear();
        self.keys.clear();
        self.counts.clear();
        self.weights.clear();
    }

    /// Count one (key, action) pair of weight `w`.
    #[inline]
    fn add(&mut self, key: CellKey, action: usize, w: f64) {
        let mut i = (key.wrapping_mul(0x9E37_79B9_7F4A_7C15) >> 40) as usize & self.mask;
        loop {
            let s = self.slots[i];
            if s == EMPTY {
                let idx = self.keys.len();
                self.slots[i] = idx as u32;
                self.used.push(i);
                self.keys.push(key);
                self.counts.resize(self.counts.len() + self.na, 0);
                self.counts[idx * self.na + action] += 1;
                self.weights.push(w);
                return;
            }
            if self.keys[s as usize] == key {
                self.counts[s as usize * self.na + action] += 1;
                self.weights[s as usize] += w;
                return;
            }
            i = (i + 1) & self.mask;
        }
    }

    /// The distinct cells in key order, each with its per-action counts and summed weight.
    fn sorted(&mut self) -> impl Iterator<Item = (CellKey, &[u16], f64)> + '_ {
        self.order.clear();
        self.order.extend(0..self.keys.len() as u32);
        let keys = &self.keys;
        self.order.sort_unstable_by_key(|&i| keys[i as usize]);
        let (na, keys, counts, weights) = (self.na, &self.keys, &self.counts, &self.weights);
        self.order.iter().map(move |&i| {
            let i = i as usize;
            (keys[i], &counts[i * na..(i + 1) * na], weights[i])
        })
    }
}

/// Remove dead ends (reference section 3.2), then refresh the live counts.
fn prune(transitions: &mut [Transition], sizes: &[usize]) {
    let steps = transitions.len();
    // alive[t][i]: cell i of L_t.
    let mut alive: Vec<Vec<bool>> = sizes.iter().map(|&n| vec![true; n]).collect();
    // Backward: a cell dies when none of its arcs reach a live cell.
    for t in (0..steps).rev() {
        let tr = &transitions[t];
        let (below, above) = alive.split_at_mut(t + 1);
        let next = &above[0];
        for (u, a) in below[t].iter_mut().enumerate() {
            *a = tr.arcs_of(u).any(|e| next[tr.targets[e] as usize]);
        }
    }
    // Forward: a cell above the root dies when no live cell has an arc to it.
    for t in 0..steps {
        let tr = &transitions[t];
        let mut reached = vec![false; sizes[t + 1]];
        for (u, _) in alive[t].iter().enumerate().filter(|a| *a.1) {
            for e in tr.arcs_of(u) {
                reached[tr.targets[e] as usize] = true;
            }
        }
        for (a, r) in alive[t + 1].iter_mut().zip(reached) {
            *a &= r;
        }
    }
    // Keep only arcs between live cells.
    for t in 0..steps {
        let tr = &transitions[t];
        let keep = |u: usize, e: usize| alive[t][u] && alive[t + 1][tr.targets[e] as usize];
        let all = (0..tr.cells()).all(|u| tr.arcs_of(u).all(|e| keep(u, e)));
        if all {
            continue;
        }
        let mut out = Transition {
            offsets: vec![0],
            action_offsets: vec![0],
            ..Default::default()
        };
        for u in 0..tr.cells() {
            for e in tr.arcs_of(u) {
                if keep(u, e) {
                    out.targets.push(tr.targets[e]);
                    out.flow.push(tr.flow[e]);
                    let r = tr.actions_of(e);
                    out.action_ids.extend_from_slice(&tr.action_ids[r.clone()]);
                    out.action_counts.extend_from_slice(&tr.action_counts[r]);
                    out.action_offsets.push(out.action_ids.len() as u32);
                }
            }
            out.offsets.push(out.targets.len() as u32);
        }
        out.refresh(sizes[t + 1]);
        transitions[t] = out;
    }
}

/// Solve the maximum flow of one transition into its `flow` and `value`.
fn solve(tr: &mut Transition) {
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::resolve;
    use crate::sampler::Sampler;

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
            assert!(
                (r - e).abs() <= 0.01,
                "transition {t}: {r} vs {e} ({ratios:?})"
            );
            assert!(r >= 0.94, "transition {t}: {r}");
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
            let na = net.levelsets.system.actions.len();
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
}
