//! Content checks of stored level sets, run by every reader after the checksum: a file whose
//! checksum is valid but whose body does not belong to its embedded config is refused.

use super::{propagate, propagate_states};
use crate::config::{LevelSetMode, Propagation, System};
use crate::grid::{pack, unpack, wrap_index, CellKey, Grid, MAX_INDEX};
use rustc_hash::FxHashSet;

/// Why `key` is not a cell of `grid`, if it is not.
fn bad_key(grid: &Grid, key: CellKey) -> Option<String> {
    let i = unpack(key);
    if pack(i) != key || i[0].abs() > MAX_INDEX || i[1].abs() > MAX_INDEX {
        return Some(format!("key {key:#x} is not a packed cell index"));
    }
    let heading_ok = match grid.heading_bins {
        Some(n) => wrap_index(i[2], n as i64) == i[2],
        None => i[2] == 0,
    };
    if heading_ok {
        None
    } else {
        Some(format!(
            "key {key:#x} has heading index {} outside the grid's {:?} bins",
            i[2], grid.heading_bins
        ))
    }
}

/// Check `levels` (already known to be sorted, one per step) against `system`: every level
/// non-empty, every key a cell of the grid, L_0 the origin's cell, disjoint levels disjoint,
/// and L_1 exactly what one propagation of L_0 under the embedded config gives (so an edited
/// config, another vehicle's body or a shifted grid is caught). Returns the problem in words.
pub(crate) fn check_levels(system: &System, levels: &[Vec<CellKey>]) -> Result<(), String> {
    let grid = &system.grid;
    if let Some(t) = levels.iter().position(Vec::is_empty) {
        return Err(format!("level L_{t} is empty"));
    }
    for (t, level) in levels.iter().enumerate() {
        if let Some(msg) = level.iter().find_map(|&k| bad_key(grid, k)) {
            return Err(format!("L_{t}: {msg}"));
        }
    }
    let origin = grid.key(&[0.0; 3]);
    if levels.first().map(Vec::as_slice) != Some(&[origin][..]) {
        return Err("L_0 is not the origin's cell alone".into());
    }
    if system.mode == LevelSetMode::Disjoint {
        let total: usize = levels.iter().map(Vec::len).sum();
        let mut seen = FxHashSet::with_capacity_and_hasher(total, Default::default());
        for (t, level) in levels.iter().enumerate() {
            if level.iter().any(|&k| !seen.insert(k)) {
                return Err(format!(
                    "L_{t} shares a cell with an earlier level, but the config says disjoint"
                ));
            }
        }
    }
    if levels.len() > 1 {
        let mut expected = match system.propagation {
            Propagation::Cells => propagate(system, grid, &levels[0]),
            Propagation::States => propagate_states(system, grid, &[(origin, [0.0; 3])]).map(|s| {
                let mut keys: Vec<CellKey> = s.into_iter().map(|(k, _)| k).collect();
                keys.dedup();
                keys
            }),
        }
        .map_err(|e| e.to_string())?;
        if system.mode == LevelSetMode::Disjoint {
            expected.retain(|&k| k != origin);
        }
        if expected != levels[1] {
            return Err(format!(
                "L_1 holds {} cells but one step of the embedded config reaches {}: the body \
                 does not belong to this config",
                levels[1].len(),
                expected.len()
            ));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::resolve;
    use crate::levelset::LevelSets;

    fn dubins() -> LevelSets {
        LevelSets::compute(&resolve("dubins-disjoint").unwrap(), false).unwrap()
    }

    #[test]
    fn computed_level_sets_pass() {
        for name in ["dubins", "dubins-disjoint", "random-walk"] {
            let ls = LevelSets::compute(&resolve(name).unwrap(), false).unwrap();
            check_levels(&ls.system, &ls.levels).unwrap_or_else(|e| panic!("{name}: {e}"));
        }
    }

    #[test]
    fn bad_bodies_are_named() {
        let ls = dubins();
        let check = |edit: &dyn Fn(&mut Vec<Vec<CellKey>>)| {
            let mut levels = ls.levels.clone();
            edit(&mut levels);
            check_levels(&ls.system, &levels).unwrap_err()
        };
        assert!(check(&|l| l[3].clear()).contains("L_3 is empty"));
        assert!(check(&|l| l[2].push(u64::MAX)).contains("not a packed cell index"));
        assert!(check(&|l| l[0] = vec![l[1][0]]).contains("L_0"));
        assert!(check(&|l| {
            let k = l[1][0];
            l[2].push(k);
            l[2].sort_unstable();
        })
        .contains("shares a cell"));
        assert!(check(&|l| {
            l[1].pop();
        })
        .contains("does not belong"));
        // Another config's body under this config's header.
        let mut other = resolve("dubins-disjoint").unwrap().config;
        other.time.dt *= 2.0;
        let sys = other.build().unwrap();
        assert!(check_levels(&sys, &ls.levels)
            .unwrap_err()
            .contains("does not belong"));
    }
}
