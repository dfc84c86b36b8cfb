//! Soft assignment of next states to representatives, and the entropy loss with its analytic
//! gradient (plain Rust; the network only ever sees the resulting dLoss/dpi).
//!
//! The kernel is `K(y, r) = exp(-beta * ||psi(y) - psi(r)||_2)` with `psi = [x, y, sin, cos]`
//! (`[x, y, 0, 0]` for planar systems), the Laplacian kernel of the reference. The sparse index
//! keeps only representatives with `||psi(y) - psi(r)|| < cutoff` (a kiddo k-d tree radius query);
//! the dense index keeps all of them and exists to check the sparse one. The lattice mode,
//! [`Assignment::Grid`], lives in `super::lattice`.

use crate::dynamics::State;
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use serde::{Deserialize, Serialize};

/// `ln(p + EPS)` guards empty representatives, as in the reference.
pub(crate) const EPS: f64 = 1e-8;

/// How next states are soft-assigned to representatives.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Assignment {
    /// Only representatives within the cutoff radius (k-d tree radius search).
    #[default]
    Sparse,
    /// Every representative (O(B * A * |L_{k+1}|) per batch; for checking only).
    Dense,
    /// Particle-mesh approximation on the level-set lattice: trilinear deposit, FFT kernel
    /// convolution at scheduled refreshes (see [`super::TrainConfig::refine`] and the
    /// `refresh_*` fields); per batch only a deposit and an interpolation.
    Grid,
}

/// The quantity whose entropy is maximised.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Objective {
    /// The paper's: counts `c_r = sum pi K(y, r)`, entropy of `c / sum c`. Mass landing outside
    /// L_{k+1} still feeds the boundary cells through kernel tails and is never penalised, so
    /// rolled-out trajectories drift out of the level sets.
    #[default]
    Paper,
    /// Mass-conserving: every next state carries its probability `pi(a|s)`, spread over the
    /// representatives in proportion to `K` (normalised per next state), or into an escape sink
    /// when its cell is not in L_{k+1} (or no representative is within the cutoff); the loss is
    /// `w sum_r p_r ln p_r` with `p_r = c_r / (states counted)`, so escaping mass lowers the
    /// entropy and is driven out.
    Mass,
}

/// Kernel coordinates `psi` of a state.
#[inline]
pub(crate) fn psi(s: &State, dims: usize) -> [f32; 4] {
    if dims == 3 {
        let (sin, cos) = s[2].sin_cos();
        [s[0] as f32, s[1] as f32, sin as f32, cos as f32]
    } else {
        [s[0] as f32, s[1] as f32, 0.0, 0.0]
    }
}

/// Network input features: `[x, y, cos psi, sin psi]`, or `[x, y]` for planar systems.
#[inline]
pub(crate) fn push_features(s: &State, dims: usize, out: &mut Vec<f32>) {
    out.push(s[0] as f32);
    out.push(s[1] as f32);
    if dims == 3 {
        let (sin, cos) = s[2].sin_cos();
        out.push(cos as f32);
        out.push(sin as f32);
    }
}

/// Number of input features for a system of `dims` dimensions.
pub(crate) fn feature_count(dims: usize) -> usize {
    if dims == 3 {
        4
    } else {
        2
    }
}

/// The representatives of one level set, indexed for kernel queries.
pub(crate) struct RepIndex {
    reps: Vec<[f32; 4]>,
    tree: Option<ImmutableKdTree<f32, 4>>,
    beta: f32,
    cutoff: f32,
}

impl RepIndex {
    /// Index `reps` for `mode`, kernel sharpness `beta` and (sparse) radius `cutoff`.
    pub fn new(reps: Vec<[f32; 4]>, mode: Assignment, beta: f64, cutoff: f64) -> Self {
        let tree = match mode {
            Assignment::Sparse => {
                Some(ImmutableKdTree::new_from_slice(&reps).expect("finite representatives"))
            }
            Assignment::Dense | Assignment::Grid => None,
        };
        Self {
            reps,
            tree,
            beta: beta as f32,
            cutoff: cutoff as f32,
        }
    }

    /// Append `(r, K(y, r))` for the representatives assigned to `y`.
    pub fn neighbours(&self, y: &[f32; 4], out: &mut Vec<(u32, f32)>) {
        let dist = |r: &[f32; 4]| {
            let mut d2 = 0.0f32;
            for i in 0..4 {
                let d = y[i] - r[i];
                d2 += d * d;
            }
            d2.sqrt()
        };
        match &self.tree {
            Some(tree) => {
                let found = tree
                    .query(y)
                    .within::<SquaredEuclidean<f32>>(self.cutoff * self.cutoff)
                    .unsorted()
                    .execute();
                for hit in found {
                    let r = hit.item;
                    let d = dist(&self.reps[r as usize]);
                    out.push((r, (-self.beta * d).exp()));
                }
            }
            None => {
                for (r, rep) in self.reps.iter().enumerate() {
                    out.push((r as u32, (-self.beta * dist(rep)).exp()));
                }
            }
        }
    }
}

impl RepIndex {
    /// Neighbours of a group of next states (the images of one source under every action): when
    /// the group is tight (spread below the cutoff), one radius query around its centroid with
    /// radius `cutoff + spread` finds a superset of every member's neighbours (triangle
    /// inequality), and each member then keeps the candidates within the cutoff. Otherwise one
    /// query per member. Appends to `entries` and one length per member to `lens`.
    pub fn neighbours_group(
        &self,
        ys: &[[f32; 4]],
        lens: &mut Vec<usize>,
        entries: &mut Vec<(u32, f32)>,
    ) {
        let single = |entries: &mut Vec<(u32, f32)>, lens: &mut Vec<usize>| {
            for y in ys {
                let before = entries.len();
                self.neighbours(y, entries);
                lens.push(entries.len() - before);
            }
        };
        let Some(tree) = &self.tree else {
            return single(entries, lens);
        };
        let n = ys.len() as f32;
        let mut c = [0.0f32; 4];
        for y in ys {
            for i in 0..4 {
                c[i] += y[i] / n;
            }
        }
        let d = |a: &[f32; 4], b: &[f32; 4]| {
            let mut d2 = 0.0f32;
            for i in 0..4 {
                let v = a[i] - b[i];
                d2 += v * v;
            }
            d2
        };
        let spread = ys.iter().map(|y| d(y, &c)).fold(0.0f32, f32::max).sqrt();
        if ys.len() < 4 || spread >= self.cutoff {
            return single(entries, lens);
        }
        let radius = self.cutoff + spread * 1.0001 + 1e-6;
        let cands: Vec<(u32, [f32; 4])> = tree
            .query(&c)
            .within::<SquaredEuclidean<f32>>(radius * radius)
            .unsorted()
            .execute()
            .into_iter()
            .map(|hit| (hit.item, self.reps[hit.item as usize]))
            .collect();
        let r2 = self.cutoff * self.cutoff;
        for y in ys {
            let before = entries.len();
            for (r, rep) in &cands {
                let d2 = d(y, rep);
                if d2 <= r2 {
                    entries.push((*r, (-self.beta * d2.sqrt()).exp()));
                }
            }
            lens.push(entries.len() - before);
        }
    }
}

/// Pairs of one batch in CSR form: row `j = state * A + action` owns
/// `entries[offsets[j]..offsets[j + 1]]`.
#[derive(Debug, Default)]
pub(crate) struct Pairs {
    /// Row starts (`rows + 1` values).
    ///
    /// (For [`Objective::Mass`] the rows are normalised and escaped rows emptied by
    /// [`Pairs::normalise`].)
    pub offsets: Vec<usize>,
    /// `(representative, kernel weight)`.
    pub entries: Vec<(u32, f32)>,
}

impl Pairs {
    /// Kernel pairs of the next states `psis` (one per row), computed in parallel; rows come in
    /// groups of `group` (the actions of one source, see [`RepIndex::neighbours_group`]).
    pub fn build(index: &RepIndex, psis: &[[f32; 4]], group: usize) -> Self {
        use rayon::prelude::*;
        let group = group.max(1);
        // Per chunk: row lengths and entries.
        type Chunk = (Vec<usize>, Vec<(u32, f32)>);
        let chunks: Vec<Chunk> = psis
            .par_chunks(8 * group)
            .map(|rows| {
                let mut lens = Vec::with_capacity(rows.len());
                let mut entries = Vec::new();
                for g in rows.chunks(group) {
                    index.neighbours_group(g, &mut lens, &mut entries);
                }
                (lens, entries)
            })
            .collect();
        let mut offsets = Vec::with_capacity(psis.len() + 1);
        offsets.push(0);
        let total: usize = chunks.iter().map(|c| c.1.len()).sum();
        let mut entries = Vec::with_capacity(total);
        for (lens, e) in chunks {
            for l in lens {
                offsets.push(offsets.last().expect("non-empty") + l);
            }
            entries.extend_from_slice(&e);
        }
        Self { offsets, entries }
    }

    /// Normalise every row's kernel weights to sum to one, and empty the rows with
    /// `inside[j] == false` (their mass escapes).
    pub fn normalise(&mut self, inside: &[bool]) {
        for (j, &keep) in inside.iter().enumerate() {
            let row = &mut self.entries[self.offsets[j]..self.offsets[j + 1]];
            let total: f32 = row.iter().map(|e| e.1).sum();
            for e in row.iter_mut() {
                e.1 = if keep && total > 0.0 {
                    e.1 / total
                } else {
                    0.0
                };
            }
        }
    }

    /// The entries of row `j`.
    #[inline]
    pub fn row(&self, j: usize) -> &[(u32, f32)] {
        &self.entries[self.offsets[j]..self.offsets[j + 1]]
    }
}

/// Soft counts of one level, accumulated over its batches (detached between batches).
#[derive(Debug, Clone)]
pub(crate) struct Counts {
    /// `c_r` for every representative.
    pub c: Vec<f64>,
    /// Level weight `w`.
    pub weight: f64,
    /// States counted so far (the normaliser of [`Objective::Mass`]).
    pub states: f64,
    /// The objective.
    pub objective: Objective,
}

impl Counts {
    /// Zero counts for `n` representatives with loss weight `weight`.
    pub fn new(n: usize, weight: f64, objective: Objective) -> Self {
        Self {
            c: vec![0.0; n],
            weight,
            states: 0.0,
            objective,
        }
    }

    /// Add the batch's mass `sum_sa pi(a|s) K(y_sa, r)`, then return the loss
    /// `w * sum_r p_r ln(p_r + eps)` on the accumulated counts and dLoss/dpi for the batch
    /// (one value per row of `pairs`, aligned with `pi`).
    pub fn accumulate(&mut self, pi: &[f32], pairs: &Pairs, states: usize) -> (f64, Vec<f32>) {
        self.states += states as f64;
        for (j, &p) in pi.iter().enumerate() {
            let p = p as f64;
            for &(r, k) in pairs.row(j) {
                self.c[r as usize] += p * k as f64;
            }
        }
        let (loss, dl_dc) = self.loss_and_grad();
        let g = (0..pi.len())
            .map(|j| {
                pairs
                    .row(j)
                    .iter()
                    .map(|&(r, k)| k as f64 * dl_dc[r as usize])
                    .sum::<f64>() as f32
            })
            .collect();
        (loss, g)
    }

    /// Loss and dLoss/dc_r = (w / S) (g_r - sum_q p_q g_q), g_q = ln(p_q + eps) + p_q/(p_q + eps).
    pub fn loss_and_grad(&self) -> (f64, Vec<f64>) {
        if self.objective == Objective::Mass {
            // p_r = c_r / n with n fixed: dL/dc_r = (w / n) (ln(p_r + eps) + p_r / (p_r + eps)).
            let n = self.states.max(1.0);
            let mut loss = 0.0;
            let f = self.weight / n;
            let g = self
                .c
                .iter()
                .map(|&c| {
                    let p = c / n;
                    let l = (p + EPS).ln();
                    loss += p * l;
                    f * (l + p / (p + EPS))
                })
                .collect();
            return (self.weight * loss, g);
        }
        let s: f64 = self.c.iter().sum();
        if s <= 0.0 {
            return (0.0, vec![0.0; self.c.len()]);
        }
        let mut loss = 0.0;
        let mut mean = 0.0;
        let g: Vec<f64> = self
            .c
            .iter()
            .map(|&c| {
                let p = c / s;
                let l = (p + EPS).ln();
                loss += p * l;
                let g = l + p / (p + EPS);
                mean += p * g;
                g
            })
            .collect();
        let f = self.weight / s;
        (
            self.weight * loss,
            g.into_iter().map(|g| f * (g - mean)).collect(),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn analytic_gradient_matches_finite_differences() {
        let reps: Vec<[f32; 4]> = (0..7)
            .map(|i| [i as f32 * 0.05, 0.01 * i as f32, 0.0, 1.0])
            .collect();
        let index = RepIndex::new(reps, Assignment::Dense, 20.0, 0.5);
        let ys: Vec<[f32; 4]> = (0..6).map(|i| [0.03 * i as f32, 0.02, 0.1, 0.99]).collect();
        let pairs = Pairs::build(&index, &ys, 1);
        let pi: Vec<f32> = vec![0.1, 0.3, 0.05, 0.2, 0.25, 0.1];
        let mut normalised = Pairs::build(&index, &ys, 1);
        normalised.normalise(&[true, true, false, true, true, true]);
        for (objective, pairs) in [(Objective::Paper, &pairs), (Objective::Mass, &normalised)] {
            let mut base = Counts::new(7, 1.7, objective);
            base.c[3] = 0.4; // earlier (detached) batches
            base.states = 2.0;
            let (_, g) = base.clone().accumulate(&pi, pairs, 2);
            for j in 0..pi.len() {
                let h = 1e-3f32;
                let mut up = pi.clone();
                up[j] += h;
                let mut dn = pi.clone();
                dn[j] -= h;
                let lu = base.clone().accumulate(&up, pairs, 2).0;
                let ld = base.clone().accumulate(&dn, pairs, 2).0;
                let fd = (lu - ld) / (2.0 * h as f64);
                assert!(
                    (fd - g[j] as f64).abs() < 1e-3 * (1.0 + fd.abs()),
                    "{objective:?} {j}: {fd} vs {}",
                    g[j]
                );
            }
        }
        // Escaped rows carry no mass and no gradient.
        let (_, g) = Counts::new(7, 1.0, Objective::Mass).accumulate(&pi, &normalised, 2);
        assert_eq!(g[2], 0.0);
    }

    #[test]
    fn grouped_queries_find_the_same_pairs() {
        let reps: Vec<[f32; 4]> = (0..3000)
            .map(|i| {
                let a = (i % 37) as f32 * 0.17;
                [
                    (i % 50) as f32 * 0.05,
                    (i / 50) as f32 * 0.05,
                    a.sin(),
                    a.cos(),
                ]
            })
            .collect();
        let index = RepIndex::new(reps, Assignment::Sparse, 20.0, 0.5);
        let ys: Vec<[f32; 4]> = (0..90)
            .map(|i| {
                let h = 0.3 + (i % 45) as f32 * 0.016;
                [1.0 + (i / 45) as f32 * 0.3, 1.2, h.sin(), h.cos()]
            })
            .collect();
        let one = Pairs::build(&index, &ys, 1);
        let grouped = Pairs::build(&index, &ys, 45);
        assert_eq!(one.offsets, grouped.offsets);
        for j in 0..ys.len() {
            let mut a = one.row(j).to_vec();
            let mut b = grouped.row(j).to_vec();
            a.sort_by_key(|e| e.0);
            b.sort_by_key(|e| e.0);
            assert_eq!(a.len(), b.len());
            for (x, y) in a.iter().zip(&b) {
                assert_eq!(x.0, y.0);
                assert!((x.1 - y.1).abs() < 1e-6);
            }
        }
        assert!(!one.entries.is_empty());
    }

    #[test]
    fn sparse_pairs_are_the_dense_pairs_within_the_cutoff() {
        let reps: Vec<[f32; 4]> = (0..200)
            .map(|i| {
                let a = i as f32 * 0.1;
                [
                    (i % 20) as f32 * 0.07,
                    (i / 20) as f32 * 0.07,
                    a.sin(),
                    a.cos(),
                ]
            })
            .collect();
        let dense = RepIndex::new(reps.clone(), Assignment::Dense, 20.0, 0.5);
        let sparse = RepIndex::new(reps, Assignment::Sparse, 20.0, 0.5);
        let y = [0.5, 0.3, 0.6f32.sin(), 0.6f32.cos()];
        let mut d = Vec::new();
        dense.neighbours(&y, &mut d);
        d.retain(|&(_, k)| k > (-20.0f32 * 0.5).exp() * 1.0001);
        let mut s = Vec::new();
        sparse.neighbours(&y, &mut s);
        s.sort_by_key(|e| e.0);
        s.retain(|&(_, k)| k > (-20.0f32 * 0.5).exp() * 1.0001);
        assert!(!s.is_empty());
        assert_eq!(d, s);
    }
}
