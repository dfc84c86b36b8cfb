//! `cuniform demo`: the README's main job on built-in defaults.
//!
//! Computes the level sets of the default system, evaluates every sampler's uniformity, prints a
//! summary table and writes `report.json`, `report.md`, `uniformity.png` and one Fig. 1 view per
//! sampler into the output folder.

use super::common::{SamplerArgs, SamplerKind};
use crate::error::Result;
use crate::fileio::write_atomic;
use crate::report;
use clap::{Args, ValueEnum};
use std::path::PathBuf;

/// Arguments of `cuniform demo`.
#[derive(Args, Debug)]
pub struct DemoArgs {
    /// System config: a built-in name or a .toml path.
    #[arg(long, default_value = "ks-coarse")]
    pub config: String,
    /// Output folder.
    #[arg(long, default_value = "out/demo")]
    pub out: PathBuf,
    /// Trajectories per sampler for the trajectory metric.
    #[arg(long, default_value_t = 100_000)]
    pub n: usize,
    /// Random seed.
    #[arg(long, default_value_t = 2025)]
    pub seed: u64,
}

/// Run `cuniform demo`.
pub fn run(a: &DemoArgs) -> Result<()> {
    let mut reports = Vec::new();
    for &kind in SamplerKind::value_variants() {
        let args = SamplerArgs {
            sampler: kind,
            config: a.config.clone(),
            levelsets: None,
            horizon: None,
            seed: a.seed,
        };
        let p = args.prepare()?;
        let r = p.evaluate(a.n, a.seed)?;
        let ls = &p.levelsets;
        let trajs = p.sampler.sample(10_000.min(a.n), ls.steps(), a.seed)?;
        let reachable: Vec<_> = (0..=ls.steps()).flat_map(|t| ls.centers(t)).collect();
        let png = a.out.join(format!("samples_{}.png", r.sampler));
        crate::plot::samples(
            &png,
            &format!("{} samples", r.sampler),
            &reachable,
            &trajs,
            10_000,
        )?;
        reports.push(r);
    }
    let md = report::uniformity_markdown(&reports);
    let json = serde_json::to_string_pretty(&reports).expect("reports serialise");
    write_atomic(&a.out.join("report.json"), json.as_bytes())?;
    write_atomic(&a.out.join("report.md"), md.as_bytes())?;
    let levels = reports[0].levels.clone();
    let series: Vec<(String, Vec<f64>)> = reports
        .iter()
        .map(|r| (format!("{} (trajectory)", r.sampler), r.trajectory.clone()))
        .collect();
    crate::plot::bars(
        &a.out.join("uniformity.png"),
        "Trajectory-based uniformity per level",
        "H / ln min(N, n_t)",
        &levels,
        &series,
    )?;
    println!("{md}");
    println!("wrote {}", a.out.display());
    Ok(())
}
