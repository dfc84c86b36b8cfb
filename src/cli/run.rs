//! `cuniform run`: one episode with a picture.

use super::common::ControllerParser;
use clap::Args;
use cuniform::control::{ControllerConfig, ControllerKind};
use cuniform::error::{Error, Result};
use cuniform::experiment::single;
use cuniform::sampler::BankSource;
use cuniform::scenario::{self, barn, dynamic, Scenario};
use std::path::PathBuf;

/// Arguments of `cuniform run`.
#[derive(Args, Debug)]
pub struct RunArgs {
    /// Scenario: `c2c/full_circle|left_turn|u_turn|right_turn`, `barn/N` (0-299) or
    /// `dynamic/COUNT/LAYOUT/THRESHOLD` (e.g. `dynamic/20/3/1.0`).
    #[arg(long, default_value = "c2c/full_circle")]
    pub scenario: String,
    /// Controller.
    #[arg(long, default_value = "cu_mppi", value_parser = ControllerParser)]
    pub controller: ControllerKind,
    /// Controller config TOML (overrides --controller); see configs/controllers/.
    #[arg(long)]
    pub controller_config: Option<PathBuf>,
    /// Source of the CU bank.
    #[arg(long, default_value = "neural")]
    pub bank: String,
    /// Output PNG.
    #[arg(long, default_value = "out/run.png")]
    pub out: PathBuf,
    /// Seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Also write an animated GIF of the run (path growing, samples per frame).
    #[arg(long)]
    pub gif: Option<PathBuf>,
    /// Control ticks per GIF frame (10 Hz control: 5 = one frame per 0.5 s).
    #[arg(long, default_value_t = 5)]
    pub gif_every: usize,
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

/// Run `cuniform run`.
pub fn run(a: &RunArgs) -> Result<()> {
    let sc = scenario_by_name(&a.scenario)?;
    let config = match &a.controller_config {
        Some(p) => ControllerConfig::load(p)?,
        None => ControllerConfig::new(a.controller),
    };
    let source = BankSource::parse(&a.bank)?;
    let bank = |steps: usize| source.build(100_000, steps, 2025);
    let anim = a.gif.as_ref().map(|p| single::Animation {
        path: p.clone(),
        every: a.gif_every,
        delay_ms: 100,
    });
    let (title, mut ep) =
        single::run_with_picture(config, &sc, &bank, a.seed, &a.out, anim.as_ref())?;
    if a.json {
        ep.path.clear();
        super::common::print_json(&ep)
    } else {
        println!("{title}");
        println!("wrote {}", a.out.display());
        if let Some(g) = &a.gif {
            println!("wrote {}", g.display());
        }
        Ok(())
    }
}
