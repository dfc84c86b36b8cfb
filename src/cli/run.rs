//! `cuniform run`: one closed-loop episode with a picture, on a paper scenario or on the user's
//! own vehicle, goal and world.

use super::common::ControllerParser;
use clap::Args;
use cuniform::config;
use cuniform::control::{ControllerConfig, ControllerKind};
use cuniform::dynamics::State;
use cuniform::error::{Error, Result};
use cuniform::experiment::single;
use cuniform::sampler::BankSource;
use cuniform::scenario::{self, barn, dynamic, Scenario};
use cuniform::world::World;
use std::path::PathBuf;

/// Arguments of `cuniform run`.
#[derive(Args, Debug)]
pub struct RunArgs {
    /// Paper scenario: `c2c/full_circle|left_turn|u_turn|right_turn`, `barn/N` (0-299) or
    /// `dynamic/COUNT/LAYOUT/THRESHOLD` (e.g. `dynamic/20/3/1.0`). Ignored with `--goal`.
    #[arg(long, default_value = "c2c/full_circle")]
    pub scenario: String,
    /// Drive to this pose instead of a paper scenario: `X,Y,YAW_DEG` (metres, degrees).
    #[arg(long, allow_hyphen_values = true)]
    pub goal: Option<String>,
    /// Start pose with `--goal`: `X,Y,YAW_DEG`.
    #[arg(long, default_value = "0,0,0", allow_hyphen_values = true)]
    pub start: String,
    /// Success radius around the goal with `--goal` (m).
    #[arg(long, default_value_t = 0.2)]
    pub goal_tolerance: f64,
    /// Success heading tolerance with `--goal` (degrees; negative ignores the heading).
    #[arg(long, default_value_t = 20.0, allow_hyphen_values = true)]
    pub heading_tolerance: f64,
    /// Time limit with `--goal` (s).
    #[arg(long, default_value_t = 30.0)]
    pub time_limit: f64,
    /// World with `--goal`: a CSV of circles (`x,y,r`) or a ROS map_server map (`.yaml` + PGM).
    #[arg(long)]
    pub world: Option<PathBuf>,
    /// Vehicle file (or built-in name): the controller plans with, and the simulator drives,
    /// this vehicle at its time step and horizon. Default: the controller config's vehicle
    /// (the paper's car).
    #[arg(long)]
    pub config: Option<String>,
    /// Controller.
    #[arg(long, default_value = "cu_mppi", value_parser = ControllerParser)]
    pub controller: ControllerKind,
    /// Controller config TOML (overrides --controller); see configs/controllers/. Its values
    /// (horizon, cost terms) are used as written, never replaced by a scenario's.
    #[arg(long)]
    pub controller_config: Option<PathBuf>,
    /// Source of the CU bank: a bank file from `cuniform prepare` / `cuniform bank`
    /// (`.cuntraj`), `neural` (the shipped model), `uniform`, `flow`, `flow-balanced`, or a
    /// `.safetensors` model. The bank must have been made for the vehicle.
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
            // Bounded: at most 1000 obstacles and 1000 layouts, a threshold up to 100 m.
            if c == 0 || c > 1000 || l > 1000 || !(t.is_finite() && t > 0.0 && t <= 100.0) {
                return Err(bad());
            }
            Ok(dynamic::environment(c, l, t))
        }
        _ => Err(bad()),
    }
}

/// Parse `X,Y,YAW_DEG` into a pose (heading in radians).
pub fn parse_pose(flag: &str, s: &str) -> Result<State> {
    let v: Vec<f64> = s
        .split(',')
        .map(|p| p.trim().parse::<f64>())
        .collect::<std::result::Result<_, _>>()
        .map_err(|_| Error::Input(format!("--{flag} `{s}`: expected X,Y,YAW_DEG")))?;
    match v.as_slice() {
        [x, y, yaw] if v.iter().all(|c| c.is_finite() && c.abs() <= 1e6) => {
            Ok([*x, *y, yaw.to_radians()])
        }
        _ => Err(Error::Input(format!(
            "--{flag} `{s}`: expected three finite numbers X,Y,YAW_DEG"
        ))),
    }
}

/// The task of this run: `--goal` (with `--start` and `--world`) or a paper scenario.
fn task(a: &RunArgs) -> Result<Scenario> {
    let Some(goal) = &a.goal else {
        if a.world.is_some() {
            return Err(Error::Input("--world needs --goal".into()));
        }
        return scenario_by_name(&a.scenario);
    };
    let goal = parse_pose("goal", goal)?;
    let start = parse_pose("start", &a.start)?;
    if !(a.goal_tolerance.is_finite() && a.goal_tolerance > 0.0 && a.goal_tolerance <= 1000.0) {
        return Err(Error::Input(format!(
            "--goal-tolerance must be in (0, 1000] m, got {}",
            a.goal_tolerance
        )));
    }
    if !(a.time_limit.is_finite() && a.time_limit > 0.0 && a.time_limit <= 3600.0) {
        return Err(Error::Input("--time-limit must be in (0, 3600] s".into()));
    }
    if !(a.heading_tolerance.is_finite() && a.heading_tolerance <= 180.0) {
        return Err(Error::Input(format!(
            "--heading-tolerance must be at most 180 degrees (negative ignores the heading), got {}",
            a.heading_tolerance
        )));
    }
    let heading = (a.heading_tolerance >= 0.0).then_some(a.heading_tolerance);
    let mut sc = scenario::goal_task(start, goal, a.goal_tolerance, heading, a.time_limit);
    if let Some(w) = &a.world {
        let extent = sc.extent;
        sc.set_world(World::load(w)?);
        // Show the task even where it lies outside the map's bounds.
        sc.extent = [
            sc.extent[0].min(extent[0] + 1.0),
            sc.extent[1].min(extent[1] + 1.0),
            sc.extent[2].max(extent[2] - 1.0),
            sc.extent[3].max(extent[3] - 1.0),
        ];
    }
    Ok(sc)
}

/// Run `cuniform run`.
pub fn run(a: &RunArgs) -> Result<()> {
    let sc = task(a)?;
    let mut config = match &a.controller_config {
        Some(p) => ControllerConfig::load(p)?,
        None => ControllerConfig::new(a.controller),
    };
    let system = match &a.config {
        Some(c) => {
            let sys = config::resolve(c)?;
            config.use_system(&sys)?;
            Some(sys)
        }
        None => None,
    };
    // The user's own controller config: the scenario must not rewrite its horizon or cost
    // terms. Without one, the planner's goal tolerances follow the task's success rule.
    let user_config = a.controller_config.is_some();
    let source = BankSource::parse(&a.bank)?;
    // The user's vehicle: uniform actions and the flow for it, and a model or bank file
    // checked against it before anything else.
    let bank = |steps: usize| source.build_for(system.as_ref(), 100_000, steps, 2025);
    let anim = a.gif.as_ref().map(|p| single::Animation {
        path: p.clone(),
        every: a.gif_every,
        delay_ms: 100,
    });
    let (title, mut ep) = single::run_with_picture(
        config,
        user_config,
        &sc,
        &bank,
        a.seed,
        &a.out,
        anim.as_ref(),
    )?;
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
