//! `cuniform demo`: the README's main job on built-in defaults.
//!
//! Computes the level sets of the default system, evaluates every sampler's uniformity (uniform
//! actions, flow C-Uniform plain and balanced, and the shipped Neural C-Uniform model), prints a
//! summary table and writes `report.json`, `report.md`, `uniformity.png` and one Fig. 1 view per
//! sampler into the output folder; then runs CU-MPPI and MPPI on the full-circle C2C task and
//! on one BARN world, prints their outcomes and writes `closed_loop.md` and one picture each.

use super::common::{SamplerArgs, SamplerKind};
use clap::Args;
use cuniform::control::{registry, ControllerConfig, ControllerKind};
use cuniform::error::Result;
use cuniform::experiment::single;
use cuniform::fileio::write_atomic;
use cuniform::report;
use cuniform::sampler::BankSource;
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
    /// Source of CU-MPPI's trajectory bank.
    #[arg(long, default_value = "neural")]
    pub bank: String,
    /// BARN world of the closed-loop part (152, medium difficulty: one where MPPI collides
    /// and the CU variants get through in the full BARN run, as in about 17 % of the worlds).
    #[arg(long, default_value_t = 152)]
    pub barn_world: usize,
}

/// Run `cuniform demo`.
pub fn run(a: &DemoArgs) -> Result<()> {
    // Every argument is checked before any work, so a bad one leaves no partial output folder.
    cuniform::limits::count("--n", a.n, cuniform::limits::MAX_TRAJECTORIES)?;
    super::run::scenario_by_name(&format!("barn/{}", a.barn_world))?;
    BankSource::parse(&a.bank)?;
    let mut reports = Vec::new();
    let variants = [
        (SamplerKind::Uniform, "none", "uniform"),
        (SamplerKind::Flow, "none", "flow"),
        (SamplerKind::Flow, "balanced", "flow-balanced"),
        (SamplerKind::Neural, "none", "neural"),
    ];
    for (kind, spread, label) in variants {
        let args = SamplerArgs {
            sampler: kind,
            config: Some(a.config.clone()),
            levelsets: None,
            flow: None,
            spread: spread.into(),
            horizon: None,
            seed: a.seed,
            model: None,
        };
        // The shipped model fits the default system only; another --config skips it.
        let p = match args.prepare() {
            Ok(p) => p,
            Err(e) if kind == SamplerKind::Neural => {
                eprintln!("demo: skipping the neural sampler: {e}");
                continue;
            }
            Err(e) => return Err(e),
        };
        let mut r = p.evaluate(a.n, a.seed)?;
        r.sampler = label.to_string();
        let ls = &p.levelsets;
        let trajs = p.sampler().sample(10_000.min(a.n), ls.steps(), a.seed)?;
        let reachable: Vec<_> = (0..=ls.steps()).flat_map(|t| ls.centers(t)).collect();
        let png = a.out.join(format!("samples_{}.png", r.sampler));
        cuniform::plot::samples(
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
    cuniform::plot::bars(
        &a.out.join("uniformity.png"),
        "Trajectory-based uniformity per level",
        "H / ln min(N, n_t)",
        &levels,
        &series,
    )?;
    println!("{md}");

    // Closed loop: CU-MPPI against MPPI on the full-circle C2C task and one BARN world.
    let source = BankSource::parse(&a.bank)?;
    let bank = |steps: usize| source.build(20_000, steps, a.seed);
    let barn_world = format!("barn/{}", a.barn_world);
    let mut table = String::from(
        "| scenario | controller | outcome | time (s) | path (m) | median control step (ms) |\n|---|---|---|---|---|---|\n",
    );
    for name in ["c2c/full_circle", barn_world.as_str()] {
        let sc = super::run::scenario_by_name(name)?;
        for kind in [ControllerKind::CuMppi, ControllerKind::Mppi] {
            let png = a.out.join(format!(
                "{}_{}.png",
                name.replace('/', "_"),
                registry::info(kind).name
            ));
            let (_, ep) = single::run_with_picture(
                ControllerConfig::new(kind),
                false,
                &sc,
                &bank,
                a.seed,
                &png,
                None,
            )?;
            table.push_str(&format!(
                "| {name} | {} | {:?} | {:.1} | {:.1} | {:.2} |\n",
                registry::info(kind).name,
                ep.outcome,
                ep.time,
                ep.path_length,
                ep.control_median_ms
            ));
        }
    }
    write_atomic(&a.out.join("closed_loop.md"), table.as_bytes())?;
    println!("{table}");
    println!("wrote {}", a.out.display());
    Ok(())
}
