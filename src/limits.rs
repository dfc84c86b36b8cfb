//! Limits as data: the largest sizes a config, a flag or a file header may ask for.
//!
//! Every count that decides an allocation is checked here (or against one of the constants
//! here) before anything is allocated, so a hostile value ends in an [`Error`] that names the
//! field, its value and the bound, never in a capacity-overflow panic or an allocation abort.
//! The bounds are far above every configuration the paper or the shipped files use.

use crate::config::{LevelSetMode, System};
use crate::error::{Error, Result};
use crate::grid::Grid;

/// Most trajectories one sampling call may draw (`sample --n`, `uniformity --n`, banks).
pub const MAX_TRAJECTORIES: usize = 5_000_000;
/// Most stored states (`n x (steps + 1)`) one sampling call may allocate (about 2.4 GB of f64
/// states); the paper's largest bank is 20 000 x 16.
pub const MAX_STATES: usize = 100_000_000;
/// Most timed iterations of `cuniform bench`.
pub const MAX_BENCH_ITERS: usize = 1_000_000;
/// Most single-state propagations (`cells x actions x sub-cell samples`, summed over levels)
/// a level-set job may be estimated to need; the paper's car is below 10^9.
pub const MAX_PROPAGATIONS: f64 = 2e10;
/// Memory assumed when the machine's cannot be read (`/proc/meminfo`).
pub const FALLBACK_MEMORY: u64 = 8 << 30;
/// Bytes a level-set cell costs while it is computed (key, hash-set entry, sort buffer).
const BYTES_PER_CELL: f64 = 48.0;
/// Bytes an exact state of `states` propagation costs (cell, third, state; twice for sorting).
const BYTES_PER_STATE: f64 = 80.0;

/// Error unless `1 <= value <= max`, naming `field`, the value and the bound.
pub fn count(field: &str, value: usize, max: usize) -> Result<usize> {
    if value == 0 || value > max {
        Err(Error::Input(format!(
            "{field} must be 1 to {max}, got {value}"
        )))
    } else {
        Ok(value)
    }
}

/// Error unless `n` trajectories of `steps` steps fit [`MAX_TRAJECTORIES`] and [`MAX_STATES`].
pub fn trajectories(field: &str, n: usize, steps: usize) -> Result<()> {
    count(field, n, MAX_TRAJECTORIES)?;
    let states = (n as u128) * (steps as u128 + 1);
    if states > MAX_STATES as u128 {
        return Err(Error::Input(format!(
            "{field} = {n} trajectories of {steps} steps are {states} states, more than the \
             bound of {MAX_STATES}"
        )));
    }
    Ok(())
}

/// Physical memory of this machine in bytes (`MemTotal` of `/proc/meminfo`), or
/// [`FALLBACK_MEMORY`].
pub fn machine_memory() -> u64 {
    std::fs::read_to_string("/proc/meminfo")
        .ok()
        .and_then(|t| {
            t.lines()
                .find(|l| l.starts_with("MemTotal:"))
                .and_then(|l| l.split_whitespace().nth(1))
                .and_then(|kb| kb.parse::<u64>().ok())
        })
        .map_or(FALLBACK_MEMORY, |kb| kb.saturating_mul(1024))
}

/// An upper estimate of a level-set job on `grid`: `(cells, propagations)`. The cells are
/// those of the box the vehicle can reach in the horizon (`speed x horizon` in every
/// direction, all heading bins); in overlapping mode every level may hold all of them.
pub fn levelset_estimate(system: &System, grid: &Grid) -> (f64, f64) {
    let reach = system.model.speed().abs() * system.dt * system.steps as f64;
    let side = |cell: f64| (2.0 * reach / cell).floor() + 1.0;
    let bins = grid.heading_bins.unwrap_or(1) as f64;
    let box_cells = side(grid.cell_x) * side(grid.cell_y) * bins;
    let visits = match system.mode {
        LevelSetMode::Disjoint => box_cells,
        LevelSetMode::Overlapping => box_cells * system.steps as f64,
    };
    let samples = if system.subcell_divisor == 0.0 {
        1.0
    } else {
        3f64.powi(grid.dims() as i32)
    };
    let actions = (system.actions.len() * system.speeds.len().max(1)) as f64;
    (box_cells, visits * samples * actions)
}

/// Error unless the level sets of `system` on `grid` fit the machine's memory and
/// [`MAX_PROPAGATIONS`], by [`levelset_estimate`].
pub fn check_levelset_job(system: &System, grid: &Grid) -> Result<()> {
    let (cells, work) = levelset_estimate(system, grid);
    let memory = machine_memory() as f64;
    // `states` propagation also holds up to `3^dims` exact states per cell (with its sort
    // buffer).
    let per_cell = match system.propagation {
        crate::config::Propagation::Cells => BYTES_PER_CELL,
        crate::config::Propagation::States => {
            BYTES_PER_CELL + 3f64.powi(grid.dims() as i32) * BYTES_PER_STATE
        }
    };
    let need = cells * per_cell;
    if need > memory / 2.0 {
        return Err(Error::Input(format!(
            "the level sets of this config may hold up to {cells:.3e} cells ({:.1} GB with \
             cells of {} x {} m, {} heading bins and a reach of {:.2} m), more than half of \
             this machine's {:.1} GB; use larger cells, fewer heading bins or a shorter horizon",
            need / 1e9,
            grid.cell_x,
            grid.cell_y,
            grid.heading_bins.unwrap_or(1),
            system.model.speed().abs() * system.dt * system.steps as f64,
            memory / 1e9,
        )));
    }
    if work > MAX_PROPAGATIONS {
        return Err(Error::Input(format!(
            "the level sets of this config may need up to {work:.3e} state propagations \
             (cells x actions x sub-cell samples), more than the bound of \
             {MAX_PROPAGATIONS:.0e}; use larger cells, fewer heading bins, fewer actions or a \
             shorter horizon"
        )));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{resolve, SystemConfig};

    fn ks_with(edit: impl Fn(&mut SystemConfig)) -> System {
        let mut c = resolve("ks").unwrap().config;
        edit(&mut c);
        c.build().unwrap()
    }

    #[test]
    fn counts_name_field_value_and_bound() {
        let e = count("--n", usize::MAX, 10).unwrap_err().to_string();
        assert!(e.contains("--n") && e.contains("18446744073709551615") && e.contains("10"));
        assert!(count("--n", 0, 10).is_err());
        assert_eq!(count("--n", 10, 10).unwrap(), 10);
        assert!(trajectories("--n", 20_000, 15).is_ok());
        assert!(trajectories("--n", 5_000_000, 1000).is_err());
        assert!(trajectories("--n", usize::MAX, usize::MAX).is_err());
    }

    #[test]
    fn shipped_configs_fit_and_hostile_grids_do_not() {
        for name in [
            "ks",
            "ks-coarse",
            "dubins",
            "dubins-disjoint",
            "random-walk",
        ] {
            let s = resolve(name).unwrap();
            check_levelset_job(&s, &s.grid).unwrap_or_else(|e| panic!("{name}: {e}"));
        }
        let tiny = ks_with(|c| {
            c.grid.cell_x = 1e-4;
            c.grid.cell_y = 1e-4;
        });
        assert!(check_levelset_job(&tiny, &tiny.grid).is_err());
        let wide = ks_with(|c| {
            c.actions.count = 1000;
            c.grid.heading_bins = Some(1000);
        });
        assert!(check_levelset_job(&wide, &wide.grid).is_err());
        let long = ks_with(|c| c.time.horizon = 2000.0);
        assert!(check_levelset_job(&long, &long.grid).is_err());
    }
}
