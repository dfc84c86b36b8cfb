//! `cuniform run`: one episode with a picture.

use crate::control::{ControllerConfig, ControllerKind};
use crate::cost::PathCostParams;
use crate::error::{Error, Result};
use crate::experiment::bank::BankSource;
use crate::experiment::episodes::needs_bank;
use crate::scenario::{self, barn, dynamic, Scenario};
use crate::sim::{run_episode, SimParams};
use clap::Args;
use std::path::PathBuf;

/// Arguments of `cuniform run`.
#[derive(Args, Debug)]
pub struct RunArgs {
    /// Scenario: `c2c/full_circle|left_turn|u_turn|right_turn`, `barn/N` (0-299) or
    /// `dynamic/COUNT/LAYOUT/THRESHOLD` (e.g. `dynamic/20/3/1.0`).
    #[arg(long, default_value = "c2c/full_circle")]
    pub scenario: String,
    /// Controller: mppi, log_mppi, svg_mppi, cu_mppi, cu_log_mppi.
    #[arg(long, default_value = "cu_mppi")]
    pub controller: String,
    /// Controller config TOML (overrides --controller); see configs/controllers/.
    #[arg(long)]
    pub controller_config: Option<PathBuf>,
    /// Source of the CU bank.
    #[arg(long, default_value = "uniform")]
    pub bank: String,
    /// Output PNG.
    #[arg(long, default_value = "out/run.png")]
    pub out: PathBuf,
    /// Seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Print the episode as one JSON object.
    #[arg(long)]
    pub json: bool,
}

/// Parse a scenario name.
pub fn scenario_by_name(name: &str) -> Result<Scenario> {
    let bad = || {
        Error::Input(format!(
            "unknown scenario `{name}` (c2c/<goal>, barn/<0-299>, dynamic/<count>/<layout>/<threshold>)"
        ))
    };
    let parts: Vec<&str> = name.split('/').collect();
    match parts.as_slice() {
        ["c2c", goal] => scenario::C2C_GOALS
            .iter()
            .find(|(n, _)| n == goal)
            .map(|(n, g)| scenario::c2c(n, *g))
            .ok_or_else(bad),
        ["barn", n] => {
            let i: usize = n.parse().map_err(|_| bad())?;
            let b = barn::Barn::shipped()?;
            b.worlds.get(i).map(|w| w.scenario()).ok_or_else(bad)
        }
        ["dynamic", c, l, t] => {
            let c: usize = c.parse().map_err(|_| bad())?;
            let l: usize = l.parse().map_err(|_| bad())?;
            let t: f64 = t.parse().map_err(|_| bad())?;
            if c == 0 || !(t.is_finite() && t > 0.0) {
                return Err(bad());
            }
            Ok(dynamic::environment(c, l, t))
        }
        _ => Err(bad()),
    }
}

/// Parse a controller kind name.
pub fn kind_by_name(name: &str) -> Result<ControllerKind> {
    Ok(match name {
        "mppi" => ControllerKind::Mppi,
        "log_mppi" => ControllerKind::LogMppi,
        "svg_mppi" => ControllerKind::SvgMppi,
        "cu_mppi" => ControllerKind::CuMppi,
        "cu_log_mppi" => ControllerKind::CuLogMppi,
        other => {
            return Err(Error::Input(format!(
                "unknown controller `{other}` (mppi, log_mppi, svg_mppi, cu_mppi, cu_log_mppi)"
            )))
        }
    })
}

/// Run `cuniform run`.
pub fn run(a: &RunArgs) -> Result<()> {
    let sc = scenario_by_name(&a.scenario)?;
    let mut config = match &a.controller_config {
        Some(p) => ControllerConfig::load(p)?,
        None => ControllerConfig::new(kind_by_name(&a.controller)?),
    };
    config.seed = a.seed;
    let is_c2c = sc.name.starts_with("c2c/");
    if is_c2c {
        config.model.steps = crate::config::steps_for(4.5, config.model.dt);
    }
    let mut cost = PathCostParams {
        goal_tolerance: sc.goal_tolerance,
        heading_tolerance_deg: sc.heading_tolerance_deg.unwrap_or(-1.0),
        ..config.cost
    };
    if !is_c2c {
        cost.goal_weights.heading = 0.0;
    }
    config.cost = cost;
    let bank = if needs_bank(config.kind) {
        Some(BankSource::parse(&a.bank)?.build(100_000, config.model.steps, 2025)?)
    } else {
        None
    };
    let mut ctrl = config.build(bank)?;
    let mut samples: Vec<Vec<(f64, f64)>> = Vec::new();
    let mut observe = |_tick: usize,
                       _s: &crate::dynamics::State,
                       c: &dyn crate::control::Controller,
                       _m: &crate::world::Costmap| {
        let buf = c.samples();
        samples.clear();
        let shown = buf.len().min(200);
        for i in 0..shown {
            samples.push(
                (0..=buf.steps())
                    .map(|t| {
                        let s = buf.state(i, t);
                        (s[0], s[1])
                    })
                    .collect(),
            );
        }
    };
    let ep = run_episode(
        ctrl.as_mut(),
        &sc,
        &SimParams::default(),
        &cost,
        a.seed,
        true,
        Some(&mut observe),
    )?;
    let title = format!(
        "{} on {}: {:?} after {:.1} s, {:.1} m",
        ctrl.name(),
        sc.name,
        ep.outcome,
        ep.time,
        ep.path_length
    );
    crate::plot::episodes(
        &a.out,
        &title,
        &sc,
        &[(ctrl.name().to_string(), ep.path.clone())],
        &samples,
    )?;
    if a.json {
        let mut ep = ep;
        ep.path.clear();
        super::common::print_json(&ep)
    } else {
        println!("{title}");
        println!("wrote {}", a.out.display());
        Ok(())
    }
}
