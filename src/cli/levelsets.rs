//! `cuniform levelsets`: compute reachable level sets and save them.

use super::common::{print_json, show_progress};
use clap::Args;
use cuniform::config;
use cuniform::error::Result;
use cuniform::levelset::{write_levelsets, LevelSets};
use serde::Serialize;
use std::path::PathBuf;
use std::time::Instant;

/// Arguments of `cuniform levelsets`.
#[derive(Args, Debug)]
pub struct LevelsetsArgs {
    /// System config: a built-in name or a .toml path.
    #[arg(long, default_value = "ks-coarse")]
    pub config: String,
    /// Output file (binary level-set format).
    #[arg(long)]
    pub out: PathBuf,
    /// Print one JSON object (`sizes`, `max_radius`, `reach_bound`, `seconds`, `total`) on
    /// stdout.
    #[arg(long)]
    pub json: bool,
}

#[derive(Serialize)]
struct Summary {
    sizes: Vec<usize>,
    /// Per level, the largest distance of a cell centre from the start (m).
    max_radius: Vec<f64>,
    /// Per level, how far a true trajectory can get plus half a cell diagonal (m).
    reach_bound: Vec<f64>,
    total: usize,
    seconds: f64,
    out: PathBuf,
}

/// Run `cuniform levelsets`.
pub fn run(a: &LevelsetsArgs) -> Result<()> {
    let system = config::resolve(&a.config)?;
    let start = Instant::now();
    let ls = LevelSets::compute(&system, show_progress())?;
    let seconds = start.elapsed().as_secs_f64();
    write_levelsets(&ls, &a.out)?;
    let sizes = ls.sizes();
    let s = Summary {
        total: sizes.iter().sum(),
        sizes,
        max_radius: ls.max_radii(),
        reach_bound: (0..ls.levels.len()).map(|t| ls.reach_bound(t)).collect(),
        seconds,
        out: a.out.clone(),
    };
    if a.json {
        print_json(&s)
    } else {
        println!(
            "level sets: {} levels, {} cells in {:.2} s",
            s.sizes.len(),
            s.total,
            s.seconds
        );
        println!("sizes: {:?}", s.sizes);
        let ahead: Vec<usize> = (0..s.sizes.len())
            .filter(|&t| s.max_radius[t] > s.reach_bound[t] + 1e-9)
            .collect();
        if !ahead.is_empty() {
            println!(
                "levels {ahead:?} reach farther than the vehicle can travel (plus half a cell): \
                 `[levelset] propagation = \"states\"` keeps them within it"
            );
        }
        println!("written to {}", a.out.display());
        Ok(())
    }
}
