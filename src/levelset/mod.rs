//! Reachable level sets L_0..L_T on a [`Grid`].
//!
//! L_0 is the origin's cell. L_t is built by propagating every cell of the frontier by every action
//! and collecting the cells the results land in:
//! - [`LevelSetMode::Overlapping`]: the frontier is all of L_{t-1}, and L_t is every cell reached;
//! - [`LevelSetMode::Disjoint`] (first hitting): cells already in L_0..L_{t-1} are removed, and
//!   only the new cells are propagated further.
//!
//! Each frontier cell is propagated from its centre, or from `3^dims` sub-cell samples when the
//! system's `subcell_divisor` is non-zero. Levels are stored as sorted `Vec<CellKey>`, which
//! makes results independent of thread count and hash order, and membership a binary search.

mod io;
mod validate;

pub(crate) use io::{read_levels, write_levels};
pub use io::{read_levelsets, write_levelsets};
pub(crate) use validate::check_levels;

use crate::config::{LevelSetMode, System};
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
        crate::limits::check_levelset_job(system, grid)?;
        let origin: State = [0.0; 3];
        let mut levels = vec![vec![grid.key(&origin)]];
        let mut visited: FxHashSet<CellKey> = levels[0].iter().copied().collect();
        let bar = progress::bar(system.steps as u64, "level sets", show);
        for t in 1..=system.steps {
            let frontier = &levels[t - 1];
            let mut next = propagate(system, grid, frontier)?;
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
        let mut system = system.clone();
        system.grid = grid.clone();
        Ok(Self { system, levels })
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

    #[test]
    fn deterministic_across_runs() {
        let sys = resolve("dubins-disjoint").unwrap();
        let a = LevelSets::compute(&sys, false).unwrap();
        let b = LevelSets::compute(&sys, false).unwrap();
        assert_eq!(a.levels, b.levels);
    }
}
