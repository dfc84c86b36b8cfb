//! The 300 BARN worlds (`data/barn/`, MIT licence) and the BARN Challenge task and score.
//!
//! Obstacles are cylinders of radius 0.075 m; start (-2.25, 3.0) heading +y, goal (-2.25, 13.0),
//! success within 1 m of the goal without contact in under 100 s. The score of a trial is
//! `success * OT / clip(AT, 2 OT, 8 OT)` with `OT` the challenge's optimal time (path length at
//! 2 m/s) and `AT` the time taken.

use super::Scenario;
use crate::error::{Error, Result};
use crate::world::Circle;
use std::path::{Path, PathBuf};

/// Radius of every BARN cylinder (m).
pub const CYLINDER_RADIUS: f64 = 0.075;

/// One BARN world.
#[derive(Debug, Clone, PartialEq)]
pub struct BarnWorld {
    /// World index 0..=299 (easiest to hardest).
    pub index: usize,
    /// Cylinder centres.
    pub cylinders: Vec<(f64, f64)>,
    /// The challenge's reference path length (m).
    pub path_length: f64,
    /// The challenge's optimal time OT (s).
    pub optimal_time: f64,
}

/// The BARN data set as shipped in `data/barn`.
#[derive(Debug, Clone)]
pub struct Barn {
    /// All worlds, by index.
    pub worlds: Vec<BarnWorld>,
}

/// Default location of the data set: `data/barn` in the repository.
pub fn default_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("data/barn")
}

impl Barn {
    /// Load `cylinders.txt` and `index.csv` from `dir`.
    pub fn load(dir: &Path) -> Result<Self> {
        let cyl_path = dir.join("cylinders.txt");
        let idx_path = dir.join("index.csv");
        let cyl = std::fs::read_to_string(&cyl_path).map_err(|e| Error::io(&cyl_path, e))?;
        let idx = std::fs::read_to_string(&idx_path).map_err(|e| Error::io(&idx_path, e))?;
        let mut worlds = Vec::new();
        for (n, line) in cyl.lines().enumerate() {
            let mut cylinders = Vec::new();
            for tok in line.split_whitespace() {
                let (x, y) = tok
                    .split_once(',')
                    .and_then(|(x, y)| Some((x.parse::<f64>().ok()?, y.parse::<f64>().ok()?)))
                    .filter(|(x, y)| x.is_finite() && y.is_finite())
                    .ok_or_else(|| {
                        Error::format(&cyl_path, format!("line {}: bad point `{tok}`", n + 1))
                    })?;
                cylinders.push((x, y));
            }
            worlds.push(BarnWorld {
                index: n,
                cylinders,
                path_length: 0.0,
                optimal_time: 0.0,
            });
        }
        let mut rows = idx.lines();
        if rows.next().map(|h| h.starts_with("world,")) != Some(true) {
            return Err(Error::format(&idx_path, "missing header `world,...`"));
        }
        let mut seen = 0;
        for (n, row) in rows.enumerate() {
            let f: Vec<&str> = row.split(',').collect();
            let parse = |i: usize| -> Result<f64> {
                f.get(i)
                    .and_then(|v| v.trim().parse::<f64>().ok())
                    .ok_or_else(|| {
                        Error::format(&idx_path, format!("row {}: bad field {i}", n + 2))
                    })
            };
            let w = f
                .first()
                .and_then(|v| v.trim().parse::<usize>().ok())
                .ok_or_else(|| {
                    Error::format(
                        &idx_path,
                        format!("row {}: the world index is not a whole number >= 0", n + 2),
                    )
                })?;
            let world = worlds.get_mut(w).ok_or_else(|| {
                Error::format(
                    &idx_path,
                    format!("row {}: world {w} has no cylinders line", n + 2),
                )
            })?;
            if world.optimal_time != 0.0 {
                return Err(Error::format(
                    &idx_path,
                    format!("row {}: world {w} appears twice", n + 2),
                ));
            }
            world.path_length = parse(3)?;
            world.optimal_time = parse(4)?;
            for (name, v) in [
                ("path length", world.path_length),
                ("optimal time", world.optimal_time),
            ] {
                if !(v.is_finite() && v > 0.0) {
                    return Err(Error::format(
                        &idx_path,
                        format!("row {}: the {name} {v} must be finite and > 0", n + 2),
                    ));
                }
            }
            seen += 1;
        }
        if seen != worlds.len() || worlds.is_empty() {
            return Err(Error::format(
                &idx_path,
                format!("{seen} index rows for {} worlds", worlds.len()),
            ));
        }
        Ok(Self { worlds })
    }

    /// Load the shipped data set.
    pub fn shipped() -> Result<Self> {
        Self::load(&default_dir())
    }
}

/// Number of worlds in the BARN data set (indices 0 to 299).
pub const WORLD_COUNT: usize = 300;

/// The world index of a BARN scenario name (`barn/NNN`), or `None` when the name is not one
/// (no prefix, not a number, or past the last world), so a malformed row is never counted as
/// world 0.
pub fn world_index(scenario: &str) -> Option<usize> {
    let digits = scenario.strip_prefix("barn/")?;
    if digits.is_empty() || !digits.bytes().all(|b| b.is_ascii_digit()) || digits.len() > 6 {
        return None;
    }
    let i: usize = digits.parse().ok()?;
    (i < WORLD_COUNT).then_some(i)
}

/// Difficulty group of a world index: easy 0-99, medium 100-199, hard 200-299.
pub fn difficulty(index: usize) -> &'static str {
    match index {
        0..=99 => "easy",
        100..=199 => "medium",
        _ => "hard",
    }
}

/// The BARN Challenge score of one trial.
pub fn score(success: bool, time: f64, optimal_time: f64) -> f64 {
    if !success {
        return 0.0;
    }
    // `max`/`min` instead of `clamp`, which panics on a NaN or inverted range: a bad optimal
    // time (refused by `Barn::load`) scores 0 instead of aborting a whole experiment.
    if !(optimal_time.is_finite() && optimal_time > 0.0) {
        return 0.0;
    }
    optimal_time / time.max(2.0 * optimal_time).min(8.0 * optimal_time)
}

impl BarnWorld {
    /// The BARN Challenge task in this world.
    pub fn scenario(&self) -> Scenario {
        Scenario {
            name: format!("barn/{:03}", self.index),
            circles: self
                .cylinders
                .iter()
                .map(|&(x, y)| Circle {
                    x,
                    y,
                    r: CYLINDER_RADIUS,
                })
                .collect(),
            start: [-2.25, 3.0, std::f64::consts::FRAC_PI_2],
            goal: [-2.25, 13.0, std::f64::consts::FRAC_PI_2],
            goal_tolerance: 1.0,
            heading_tolerance_deg: None,
            min_travel: 0.0,
            time_limit: 100.0,
            reveal_distance: None,
            extent: [-5.0, -0.5, 0.5, 14.0],
            grid: None,
            horizon: None,
            profile: super::SimProfile::Barn,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn world_names_parse_strictly() {
        assert_eq!(world_index("barn/000"), Some(0));
        assert_eq!(world_index("barn/7"), Some(7));
        assert_eq!(world_index("barn/299"), Some(299));
        for bad in [
            "barn/300", "barn/", "barn/x", "barn/-1", "barn/+1", "c2c/1", "barn/1 ", "000",
        ] {
            assert_eq!(world_index(bad), None, "{bad}");
        }
    }

    #[test]
    fn loads_the_shipped_worlds() {
        let b = Barn::shipped().unwrap();
        assert_eq!(b.worlds.len(), 300);
        assert_eq!(b.worlds[0].cylinders.len(), 209);
        assert!((b.worlds[0].optimal_time - 6.7961).abs() < 1e-9);
        assert!(b.worlds.iter().all(|w| w.optimal_time > 0.0));
        assert_eq!(difficulty(150), "medium");
    }

    #[test]
    fn score_range() {
        assert_eq!(score(false, 10.0, 6.0), 0.0);
        assert!((score(true, 1.0, 6.0) - 0.5).abs() < 1e-12);
        assert!((score(true, 100.0, 6.0) - 0.125).abs() < 1e-12);
    }

    #[test]
    fn bad_optimal_times_never_panic() {
        for ot in [-1.0, f64::NAN, 0.0, f64::INFINITY] {
            assert_eq!(score(true, 10.0, ot), 0.0);
        }
    }

    #[test]
    fn bad_index_rows_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("cylinders.txt"), "1,2\n3,4\n").unwrap();
        for (rows, want) in [
            ("0,2,1,1.0,-1\n1,2,1,1.0,5\n", "optimal time"),
            ("0,2,1,1.0,NaN\n1,2,1,1.0,5\n", "optimal time"),
            ("0,2,1,-3,5\n1,2,1,1.0,5\n", "path length"),
            ("-1,2,1,1.0,5\n1,2,1,1.0,5\n", "world index"),
            ("x,2,1,1.0,5\n1,2,1,1.0,5\n", "world index"),
            ("1,2,1,1.0,5\n1,2,1,1.0,5\n", "twice"),
        ] {
            std::fs::write(
                dir.path().join("index.csv"),
                format!("world,c,p,l,t\n{rows}"),
            )
            .unwrap();
            let e = Barn::load(dir.path()).unwrap_err().to_string();
            assert!(e.contains(want), "{rows}: {e}");
        }
        std::fs::write(
            dir.path().join("index.csv"),
            "world,c,p,l,t\n0,2,1,1.0,5\n1,2,1,1.0,5\n",
        )
        .unwrap();
        Barn::load(dir.path()).unwrap();
    }

    #[test]
    fn malformed_files_are_errors() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("cylinders.txt"), "1,2 3,x\n").unwrap();
        std::fs::write(
            dir.path().join("index.csv"),
            "world,c,p,l,t\n0,2,1,1.0,0.5\n",
        )
        .unwrap();
        let e = Barn::load(dir.path()).unwrap_err().to_string();
        assert!(e.contains("bad point"), "{e}");
    }
}
