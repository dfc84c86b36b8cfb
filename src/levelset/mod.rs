//! Reachable level sets L_0..L_T on a [`Grid`].
//!
//! L_0 is the origin's cell. L_t is built by propagating every cell of the frontier by every action
//! and collecting the cells the results land in:
//! - [`LevelSetMode::Overlapping`]: the frontier is all of L_{t-1}, and L_t is every cell reached;
//! - [`LevelSetMode::Disjoint`] (first hitting): cells already in L_0..L_{t-1} are removed, and
//!   only the new cells are propagated further.
//!
//! What is propagated is the system's [`Propagation`]:
//! - `cells` (the paper's): each frontier cell is propagated from its centre, or from `3^dims`
//!   sub-cell samples when the system's `subcell_divisor` is non-zero;
//! - `states`: the exact continuous states reached so far are propagated, starting from the
//!   origin state, and never re-gridded; a cell keeps at most one state per sub-cell third, so a
//!   cell holds at most `3^dims` states, as in the `cells` mode. The sets then never run ahead of
//!   the vehicle ([`LevelSets::max_radius`]).
//!
//! Levels are stored as sorted `Vec<CellKey>`, which makes results independent of thread count
//! and hash order, and membership a binary search.

mod io;
mod validate;

pub(crate) use io::{read_levels, write_levels};
pub use io::{read_levelsets, write_levelsets};
pub(crate) use validate::check_levels;

use crate::config::{LevelSetMode, Propagation, System};
use crate::dynamics::State;
use crate::error::{Error, Result};
use crate::grid::{CellKey, Grid};
use crate::progress;
use rayon::prelude::*;
use rustc_hash::FxHashSet;

/// The level sets of one system.
#[derive(Debug, Clone)]
pub struct LevelSets {
    /// The system (dynamics, actions, grid, mode) the sets were computed for.
    pub system: System,
    /// `levels[t]` holds the sorted cell keys of L_t, t = 0..=T.
    pub levels: Vec<Vec<CellKey>>,
}

impl LevelSets {
    /// Compute the level sets of `system` (in parallel), showing a progress bar if `show`.
    pub fn compute(system: &System, show: bool) -> Result<Self> {
        Self::compute_on(system, &system.grid, show)
    }

    /// Compute the level sets of `system` on another grid (the metrics' analysis grid).
    pub fn compute_on(system: &System, grid: &Grid, show: bool) -> Result<Self> {
        let (levels, _) = build(system, grid, show, false)?;
        let mut system = system.clone();
        system.grid = grid.clone();
        Ok(Self { system, levels })
    }

    /// The exact continuous states of every level of `states`-propagated sets (at most
    /// `3^dims` per cell, sorted by cell, from the exact origin): what real trajectories of
    /// the level-set actions reach, for training on them instead of on cell centres
    /// (`TrainConfig::exact_sources`). They are recomputed (the sets store cells only), and
    /// an error names a `cells`-mode system or sets that are not what their system gives.
    pub fn exact_states(&self) -> Result<Vec<Vec<State>>> {
        if self.system.propagation != Propagation::States {
            return Err(Error::Input(
                "exact level-set states exist only with [levelset] propagation = \"states\"".into(),
            ));
        }
        let (levels, states) = build(&self.system, &self.system.grid, false, true)?;
        if levels != self.levels {
            return Err(Error::Input(
                "the level sets are not those their system computes, so their exact states \
                 cannot be recovered"
                    .into(),
            ));
        }
        Ok(states)
    }

    /// Number of steps T (there are T + 1 levels).
    pub fn steps(&self) -> usize {
        self.levels.len() - 1
    }

    /// Sizes |L_0|, ..., |L_T|.
    pub fn sizes(&self) -> Vec<usize> {
        self.levels.iter().map(Vec::len).collect()
    }

    /// Position of `key` within L_t, if it belongs to it.
    #[inline]
    pub fn position(&self, t: usize, key: CellKey) -> Option<usize> {
        self.levels.get(t)?.binary_search(&key).ok()
    }

    /// Cell centres of L_t, in key order.
    pub fn centers(&self, t: usize) -> Vec<State> {
        self.levels[t]
            .iter()
            .map(|&k| self.system.grid.center(k))
            .collect()
    }

    /// Largest planar distance from the start of a cell centre of L_t (m). With `states`
    /// propagation it is at most the farthest the vehicle can travel in t steps plus half a
    /// cell diagonal.
    pub fn max_radius(&self, t: usize) -> f64 {
        self.levels[t]
            .iter()
            .map(|&k| {
                let c = self.system.grid.center(k);
                c[0].hypot(c[1])
            })
            .fold(0.0, f64::max)
    }

    /// The farthest a true t-step state can be from the start, plus half a cell diagonal: the
    /// bound [`LevelSets::max_radius`] keeps under `states` propagation. One step moves the
    /// vehicle at most the longest one-step displacement from the origin over every action
    /// (the models are invariant under translation and rotation), so t steps move it at most
    /// t times that.
    pub fn reach_bound(&self, t: usize) -> f64 {
        let prop = self.system.propagator();
        let mut next = vec![[0.0; 3]; prop.len()];
        prop.step_all(&[0.0; 3], &mut next);
        let step = next.iter().map(|s| s[0].hypot(s[1])).fold(0.0, f64::max);
        let grid = &self.system.grid;
        t as f64 * step + 0.5 * grid.cell_x.hypot(grid.cell_y)
    }

    /// [`LevelSets::max_radius`] of every level, L_0 first.
    pub fn max_radii(&self) -> Vec<f64> {
        (0..self.levels.len()).map(|t| self.max_radius(t)).collect()
    }

    /// The propagation samples of a cell: its centre or its sub-cell samples.
    pub fn samples_of(&self, key: CellKey) -> Vec<State> {
        self.system
            .grid
            .subcell_samples(&self.system.grid.center(key), self.system.subcell_divisor)
    }
}

/// All distinct cells reached from `frontier` in one step, sorted.
fn propagate(system: &System, grid: &Grid, frontier: &[CellKey]) -> Result<Vec<CellKey>> {
    let prop = system.propagator();
    let na = prop.len();
    let chunks: Vec<Vec<CellKey>> = frontier
        .par_chunks(256)
        .map(|chunk| {
            let mut out = Vec::with_capacity(chunk.len() * 32);
            let mut next = vec![[0.0; 3]; na];
            let mut local = Vec::with_capacity(27 * na);
            for &cell in chunk {
                local.clear();
                for s in grid.subcell_samples(&grid.center(cell), system.subcell_divisor) {
                    prop.step_all(&s, &mut next);
                    if !grid.push_keys(&next, &mut local) {
                        return Err(Error::Input(
                            "a reachable state lies outside the grid's index range".into(),
                        ));
                    }
                }
                local.sort_unstable();
                local.dedup();
                out.extend_from_slice(&local);
            }
            Ok(out)
        })
        .collect::<Result<_>>()?;
    let mut all: Vec<CellKey> = chunks.concat();
    all.par_sort_unstable();
    all.dedup();
    Ok(all)
}

/// Which third of its cell a state lies in, per dimension (`0..3^dims`): the `states`
/// propagation keeps one state per third, so a cell's states stay spread over the cell.
fn subcell_third(grid: &Grid, key: CellKey, s: &State) -> u8 {
    let c = grid.center(key);
    let third =
        |offset: f64, size: f64| ((offset / size + 0.5) * 3.0).floor().clamp(0.0, 2.0) as u8;
    let x = third(s[0] - c[0], grid.cell_x);
    let y = third(s[1] - c[1], grid.cell_y);
    let h = grid
        .cell_heading()
        .map_or(0, |h| third(crate::grid::wrap_angle(s[2] - c[2]), h));
    (x * 3 + y) * 3 + h
}

/// A total order on `(cell, third, state)`: by cell and third, then by the state's bits.
fn state_order(a: &(CellKey, u8, State), b: &(CellKey, u8, State)) -> std::cmp::Ordering {
    (a.0, a.1)
        .cmp(&(b.0, b.1))
        .then_with(|| a.2[0].total_cmp(&b.2[0]))
        .then_with(|| a.2[1].total_cmp(&b.2[1]))
        .then_with(|| a.2[2].total_cmp(&b.2[2]))
}

/// Each level's cell keys (L_0..L_T).
type Levels = Vec<Vec<CellKey>>;

/// L_0..L_T of `system` on `grid` and, when `keep` (`states` propagation only), each
/// level's exact states.
fn build(
    system: &System,
    grid: &Grid,
    show: bool,
    keep: bool,
) -> Result<(Levels, Vec<Vec<State>>)> {
    crate::limits::check_levelset_job(system, grid)?;
    let origin: State = [0.0; 3];
    let mut levels = vec![vec![grid.key(&origin)]];
    let mut visited: FxHashSet<CellKey> = levels[0].iter().copied().collect();
    // The exact states of the last level (`states` propagation only), sorted by cell.
    let mut states = vec![(grid.key(&origin), origin)];
    let mut exact: Vec<Vec<State>> = if keep { vec![vec![origin]] } else { Vec::new() };
    let bar = progress::bar(system.steps as u64, "level sets", show);
    for t in 1..=system.steps {
        let mut next = match system.propagation {
            Propagation::Cells => propagate(system, grid, &levels[t - 1])?,
            Propagation::States => {
                states = propagate_states(system, grid, &states)?;
                if system.mode == LevelSetMode::Disjoint {
                    states.retain(|(k, _)| !visited.contains(k));
                }
                if keep {
                    exact.push(states.iter().map(|&(_, st)| st).collect());
                }
                let mut keys: Vec<CellKey> = states.iter().map(|&(k, _)| k).collect();
                keys.dedup();
                keys
            }
        };
        if system.mode == LevelSetMode::Disjoint {
            next.retain(|k| !visited.contains(k));
            visited.extend(next.iter().copied());
        }
        if next.is_empty() {
            return Err(Error::Input(format!(
                "level set L_{t} is empty: every reachable cell was reached earlier"
            )));
        }
        levels.push(next);
        bar.inc(1);
    }
    bar.finish_and_clear();
    Ok((levels, exact))
}

/// One `states` step: every state of `frontier` under every action, keyed by its cell, with one
/// state kept per sub-cell third (the smallest in a total order, so the result does not depend
/// on thread count), sorted by cell.
fn propagate_states(
    system: &System,
    grid: &Grid,
    frontier: &[(CellKey, State)],
) -> Result<Vec<(CellKey, State)>> {
    let prop = system.propagator();
    let na = prop.len();
    let chunks: Vec<Vec<(CellKey, u8, State)>> = frontier
        .par_chunks(1024)
        .map(|chunk| {
            let mut out = Vec::with_capacity(chunk.len() * na);
            let mut next = vec![[0.0; 3]; na];
            for (_, s) in chunk {
                prop.step_all(s, &mut next);
                for n in &next {
                    let key = grid.try_key(n).ok_or_else(|| {
                        Error::Input("a reachable state lies outside the grid's index range".into())
                    })?;
                    out.push((key, subcell_third(grid, key, n), *n));
                }
            }
            // Thin each chunk first: the kept state of a third is the smallest overall, so it
            // is also the smallest of its chunk.
            out.sort_unstable_by(state_order);
            out.dedup_by(|b, a| (a.0, a.1) == (b.0, b.1));
            Ok(out)
        })
        .collect::<Result<_>>()?;
    let mut all: Vec<(CellKey, u8, State)> = chunks.concat();
    all.par_sort_unstable_by(state_order);
    all.dedup_by(|b, a| (a.0, a.1) == (b.0, b.1));
    Ok(all.into_iter().map(|(k, _, s)| (k, s)).collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::resolve;

    #[test]
    fn random_walk_sizes_are_exact() {
        let ls = LevelSets::compute(&resolve("random-walk").unwrap(), false).unwrap();
        let expected: Vec<usize> = (0..=10).map(|t| 100 * t + 1).collect();
        assert_eq!(ls.sizes(), expected);
    }

    #[test]
    fn dubins_overlapping_centre_only_matches_reference() {
        let ls = LevelSets::compute(&resolve("dubins").unwrap(), false).unwrap();
        // Exact: the reference's scalar float64 path (reference doc sec. 2.2 and the table).
        assert_eq!(
            ls.sizes(),
            [1, 5, 13, 25, 47, 89, 173, 333, 607, 1045, 1689]
        );
    }

    #[test]
    fn dubins_disjoint_matches_reference() {
        let ls = LevelSets::compute(&resolve("dubins-disjoint").unwrap(), false).unwrap();
        assert_eq!(
            ls.sizes(),
            [1, 14, 63, 188, 388, 700, 1128, 1698, 2418, 3280, 4322]
        );
    }

    #[test]
    fn disjoint_levels_do_not_intersect() {
        let ls = LevelSets::compute(&resolve("dubins-disjoint").unwrap(), false).unwrap();
        let mut seen = FxHashSet::default();
        for level in &ls.levels {
            assert!(level.windows(2).all(|w| w[0] < w[1]), "sorted and unique");
            for k in level {
                assert!(seen.insert(*k), "a cell appears in two level sets");
            }
        }
    }

    #[test]
    fn ks_coarse_first_levels() {
        let sys = resolve("ks-coarse").unwrap().with_steps(4);
        let ls = LevelSets::compute(&sys, false).unwrap();
        let sizes = ls.sizes();
        assert_eq!(sizes[0], 1);
        assert!(sizes.windows(2).all(|w| w[1] > w[0]), "{sizes:?}");
    }

    /// L_1 of a speed-controlled vehicle is exactly the cells its true steps reach from the
    /// origin's sub-cell samples over the product of angles and speeds.
    fn first_level_is_the_vehicles_reach(name: &str) -> LevelSets {
        let sys = resolve(name).unwrap().with_steps(3);
        let ls = LevelSets::compute(&sys, false).unwrap();
        let v = sys.vehicle.unwrap();
        let (d, set) = sys.control_set();
        let mut want: Vec<CellKey> = sys
            .grid
            .subcell_samples(&[0.0; 3], sys.subcell_divisor)
            .iter()
            .flat_map(|s| set.chunks(d).map(|u| sys.grid.key(&v.step(s, u, sys.dt))))
            .filter(|&k| k != ls.levels[0][0])
            .collect();
        want.sort_unstable();
        want.dedup();
        assert_eq!(ls.levels[1], want, "{name}");
        ls
    }

    #[test]
    fn speed_controlled_level_sets_reverse_and_turn_on_the_spot() {
        // The bicycle with reverse speeds reaches cells behind the start as well as ahead.
        let ls = first_level_is_the_vehicles_reach("ks-speed");
        let xs: Vec<f64> = ls.centers(1).iter().map(|c| c[0]).collect();
        assert!(xs.iter().any(|&x| x < -0.15) && xs.iter().any(|&x| x > 0.15));
        // The differential drive turns on the spot: L_1 holds the origin's position under
        // other headings.
        let ls = first_level_is_the_vehicles_reach("diff-drive");
        let spot = ls
            .centers(1)
            .iter()
            .filter(|c| c[0].abs() < 0.05 && c[1].abs() < 0.05)
            .count();
        assert!(spot >= 2, "{spot} on-the-spot cells");
    }

    /// `states` propagation of `name`, `steps` steps.
    fn states_of(name: &str, steps: usize) -> LevelSets {
        let mut c = resolve(name).unwrap().config;
        c.levelset.propagation = Propagation::States;
        let sys = c.build().unwrap().with_steps(steps);
        LevelSets::compute(&sys, false).unwrap()
    }

    #[test]
    fn state_level_sets_stay_within_the_vehicles_reach() {
        for name in [
            "ks-coarse",
            "ks-speed",
            "diff-drive",
            "dubins-disjoint",
            "dubins",
        ] {
            let ls = states_of(name, 8);
            for t in 0..=ls.steps() {
                assert!(
                    ls.max_radius(t) <= ls.reach_bound(t) + 1e-12,
                    "{name} L_{t}: {} > {}",
                    ls.max_radius(t),
                    ls.reach_bound(t)
                );
            }
            check_levels(&ls.system, &ls.levels).unwrap_or_else(|e| panic!("{name}: {e}"));
        }
        // The paper's cell propagation runs ahead of the car (the finding the mode fixes):
        // at 1 m/s, L_10 holds a cell centre beyond 2.0 m + half a cell.
        let cells =
            LevelSets::compute(&resolve("ks-coarse").unwrap().with_steps(10), false).unwrap();
        assert!(cells.max_radius(10) > cells.reach_bound(10) + 0.1);
        assert!((cells.reach_bound(10) - (2.0 + 0.05 * 2f64.sqrt())).abs() < 1e-9);
    }

    #[test]
    fn state_level_sets_start_from_the_exact_origin() {
        let ls = states_of("ks-coarse", 3);
        let sys = &ls.system;
        let v = sys.vehicle.unwrap();
        let (d, set) = sys.control_set();
        let mut want: Vec<CellKey> = set
            .chunks(d)
            .map(|u| sys.grid.key(&v.step(&[0.0; 3], u, sys.dt)))
            .filter(|&k| k != ls.levels[0][0])
            .collect();
        want.sort_unstable();
        want.dedup();
        assert_eq!(ls.levels[1], want);
    }

    /// `exact_states` gives, per level, states that lie in that level's cells and cover every
    /// one of them, at most one per sub-cell third, L_0 the origin alone; a `cells` system or
    /// sets edited away from their system are refused.
    #[test]
    fn exact_states_cover_each_level_and_are_checked() {
        let ls = states_of("ks-coarse", 5);
        let grid = &ls.system.grid;
        let ex = ls.exact_states().unwrap();
        assert_eq!(ex.len(), ls.levels.len());
        assert_eq!(ex[0], vec![[0.0; 3]]);
        for (t, (states, cells)) in ex.iter().zip(&ls.levels).enumerate() {
            let mut keys: Vec<CellKey> = states.iter().map(|s| grid.key(s)).collect();
            let mut thirds = FxHashSet::default();
            for (s, k) in states.iter().zip(&keys) {
                assert!(thirds.insert((*k, subcell_third(grid, *k, s))), "level {t}");
            }
            keys.dedup();
            assert_eq!(&keys, cells, "level {t}: the states' cells are the level's");
            assert!(states.len() >= cells.len() && states.len() <= 27 * cells.len());
        }
        assert!(ex[4].len() > ls.levels[4].len(), "several states per cell");
        let mut edited = ls.clone();
        edited.levels[3].pop();
        assert!(edited.exact_states().is_err());
        let cells =
            LevelSets::compute(&resolve("ks-coarse").unwrap().with_steps(2), false).unwrap();
        assert!(cells.exact_states().is_err());
    }

    #[test]
    fn state_propagation_keeps_one_state_per_third_and_ignores_threads() {
        let sys = resolve("ks-coarse-states").unwrap().with_steps(5);
        let grid = &sys.grid;
        let mut states = vec![(grid.key(&[0.0; 3]), [0.0; 3])];
        for _ in 0..4 {
            states = propagate_states(&sys, grid, &states).unwrap();
        }
        let mut per_third = FxHashSet::default();
        for (k, s) in &states {
            assert_eq!(grid.key(s), *k, "a kept state lies in its own cell");
            assert!(
                per_third.insert((*k, subcell_third(grid, *k, s))),
                "two states in one third"
            );
        }
        let one = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        let single = one.install(|| LevelSets::compute(&sys, false).unwrap());
        assert_eq!(
            single.levels,
            LevelSets::compute(&sys, false).unwrap().levels
        );
    }

    #[test]
    fn deterministic_across_runs() {
        let sys = resolve("dubins-disjoint").unwrap();
        let a = LevelSets::compute(&sys, false).unwrap();
        let b = LevelSets::compute(&sys, false).unwrap();
        assert_eq!(a.levels, b.levels);
    }
}
