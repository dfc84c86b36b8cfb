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
    /// Print one JSON object (`sizes`, `seconds`, `total`) on stdout.
    #[arg(long)]
    pub json: bool,
}

#[derive(Serialize)]
struct Summary {
    sizes: Vec<usize>,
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
        println!("written to {}", a.out.display());
        Ok(())
    }
}
