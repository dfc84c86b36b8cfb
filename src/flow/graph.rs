//! Graph building: the arcs of each transition L_t -> L_{t+1} (every sub-cell sample stepped by
//! every action, counted per target cell and action) and the pruning of dead ends.

use crate::dynamics::State;
use crate::error::{Error, Result};
use crate::grid::CellKey;
use crate::levelset::LevelSets;
use crate::sampler::Policy;
use rayon::prelude::*;
use rustc_hash::FxHashMap;

/// One transition L_t -> L_{t+1}: the arcs, their action counts and their flows.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Transition {
    /// CSR offsets: the arcs of cell u of L_t are `offsets[u]..offsets[u + 1]` (length |L_t| + 1).
    pub offsets: Vec<u32>,
    /// Arc targets, as positions in L_{t+1}. Sorted and unique per cell.
    pub targets: Vec<u32>,
    /// Flow on each arc: the maximum flow (integral), or its spread ([`SpreadMode`]). The
    /// sampler takes arcs with probability proportional to it.
    ///
    /// [`SpreadMode`]: super::SpreadMode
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
    pub(super) fn refresh(&mut self, n_to: usize) {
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

/// Arcs of transition t under the system's actions: flows zero, or with `policy` the summed
/// probability `sum p(a | s)` of the (sub-cell sample s, action a) pairs that land on the arc
/// ([`FlowNetwork::from_policy`] sets the system's actions to the policy's own). With `exact`
/// (L_t's exact states, sorted by cell; no policy) the arcs leave from those states instead
/// of the sub-cell samples ([`ArcSource::ExactStates`]).
///
/// [`ArcSource::ExactStates`]: super::ArcSource::ExactStates
///
/// [`FlowNetwork::from_policy`]: super::FlowNetwork::from_policy
pub(super) fn build_arcs(
    ls: &LevelSets,
    t: usize,
    policy: Option<&dyn Policy>,
    exact: Option<&[State]>,
) -> Result<Transition> {
    let sys = &ls.system;
    let prop = sys.batched_propagator_with(&sys.actions);
    let na = prop.len();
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
    // With exact states (sorted by cell, as L_t), cell i of L_t owns
    // exact[starts[i]..starts[i + 1]].
    let mut starts = Vec::new();
    if let Some(ex) = exact {
        assert!(policy.is_none(), "policy graphs use sub-cell samples");
        starts.reserve(from.len() + 1);
        starts.push(0);
        let mut cells = from.iter();
        for g in ex.chunk_by(|a, b| sys.grid.key(a) == sys.grid.key(b)) {
            if cells.next() != Some(&sys.grid.key(&g[0])) {
                return Err(Error::Input(format!(
                    "the exact states of L_{t} are not those of its cells"
                )));
            }
            starts.push(starts[starts.len() - 1] + g.len());
        }
        if starts.len() != from.len() + 1 {
            return Err(Error::Input(format!(
                "some cells of L_{t} have no exact state"
            )));
        }
    }
    let starts = &starts;
    let max_samples = match exact {
        Some(_) => starts.windows(2).map(|w| w[1] - w[0]).max().unwrap_or(1),
        None => samples,
    };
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
            let mut counter = Counter::new(max_samples * na, na);
            let mut row = ci * 512 * samples;
            for (j, &cell) in cells.iter().enumerate() {
                counter.clear();
                let sub;
                let own: &[State] = match exact {
                    // Without a policy there is one block, so this is the cell's place in L_t.
                    Some(ex) => &ex[starts[ci * 512 + j]..starts[ci * 512 + j + 1]],
                    None => {
                        sub = ls.samples_of(cell);
                        &sub
                    }
                };
                for s in own {
                    prop.step_all(s, &mut next);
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
pub(super) fn prune(transitions: &mut [Transition], sizes: &[usize]) {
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
