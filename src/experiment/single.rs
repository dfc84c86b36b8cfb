//! One closed-loop episode with a picture (what `cuniform run` and the demo show).

use crate::control::{Controller, ControllerConfig};
use crate::cost::PathCostParams;
use crate::dynamics::State;
use crate::error::Result;
use crate::experiment::episodes::needs_bank;
use crate::sampler::TrajectoryBank;
use crate::scenario::Scenario;
use crate::sim::{run_episode, Episode, SimParams};
use crate::world::Costmap;
use std::path::Path;
use std::sync::Arc;

/// The cost for `scenario` built on `base`: the scenario's goal tolerances, and a position-only
/// goal (no heading weight) when the scenario does not judge the heading.
pub fn scenario_cost(scenario: &Scenario, base: PathCostParams) -> PathCostParams {
    let mut cost = PathCostParams {
        goal_tolerance: scenario.goal_tolerance,
        heading_tolerance_deg: scenario.heading_tolerance_deg.unwrap_or(-1.0),
        ..base
    };
    if scenario.heading_tolerance_deg.is_none() {
        cost.goal_weights.heading = 0.0;
    }
    cost
}

/// The controller config and cost the experiments use for `scenario`: C2C tasks get 4.5 s
/// horizons; the cost is [`scenario_cost`].
pub fn configure(
    mut config: ControllerConfig,
    scenario: &Scenario,
) -> (ControllerConfig, PathCostParams) {
    if scenario.name.starts_with("c2c/") {
        config.model.steps = crate::config::steps_for(4.5, config.model.dt);
    }
    let cost = scenario_cost(scenario, config.cost);
    config.cost = cost;
    (config, cost)
}

/// Run `config` on `scenario` with path recording and draw the path, the last tick's sampled
/// trajectories and the obstacles into `png`. `bank` builds the C-Uniform bank for CU variants.
pub fn run_with_picture(
    config: ControllerConfig,
    scenario: &Scenario,
    bank: &dyn Fn(usize) -> Result<Arc<TrajectoryBank>>,
    seed: u64,
    png: &Path,
) -> Result<(String, Episode)> {
    let (mut config, cost) = configure(config, scenario);
    config.seed = seed;
    let bank = if needs_bank(config.kind) {
        Some(bank(config.model.steps)?)
    } else {
        None
    };
    let mut ctrl = config.build(bank)?;
    let mut samples: Vec<Vec<(f64, f64)>> = Vec::new();
    let mut observe = |_tick: usize, _s: &State, c: &dyn Controller, _m: &Costmap| {
        let buf = c.samples();
        samples.clear();
        for i in 0..buf.len().min(200) {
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
        scenario,
        &SimParams::default(),
        &cost,
        seed,
        true,
        Some(&mut observe),
    )?;
    let title = format!(
        "{} on {}: {:?} after {:.1} s, {:.1} m",
        ctrl.name(),
        scenario.name,
        ep.outcome,
        ep.time,
        ep.path_length
    );
    crate::plot::episodes(
        png,
        &title,
        scenario,
        &[(ctrl.name().to_string(), ep.path.clone())],
        &samples,
    )?;
    Ok((title, ep))
}
