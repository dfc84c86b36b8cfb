//! One closed-loop episode with a picture (what `cuniform run` and the demo show).

use crate::control::{registry, Controller, ControllerConfig};
use crate::cost::terms::FootprintTermConfig;
use crate::cost::{CostConfig, CostTermConfig, PathCostParams};
use crate::dynamics::State;
use crate::error::Result;
use crate::sampler::TrajectoryBank;
use crate::scenario::{Scenario, SimProfile};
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

/// The footprint cost term the experiments add on BARN worlds (Nav2's `consider_footprint`):
/// the simulator's car rectangle `f` as 3 circles, padded by half the diagonal of a costmap
/// cell of `resolution` m (the most a cell-centre distance can be off), scored as a collision
/// only (`clearance` 0: the inflation gradient stays J's costmap cost of the reference point),
/// with J's weight and collision cost. Chosen from the geometry, not tuned on the worlds.
pub fn footprint_cost(f: &crate::sim::Footprint, resolution: f64) -> FootprintTermConfig {
    FootprintTermConfig {
        circles: 3,
        padding: resolution * std::f64::consts::FRAC_1_SQRT_2,
        clearance: 0.0,
        ..FootprintTermConfig::for_rectangle(f.length, f.width, f.center_offset)
    }
}

/// The cost list the experiments score `scenario` with: the paper's J on `base` with the
/// scenario's goal rules ([`scenario_cost`]), followed on BARN worlds by the footprint term
/// ([`footprint_cost`] for [`scenario_sim`]'s car and costmap).
pub fn scenario_cost_config(scenario: &Scenario, base: PathCostParams) -> CostConfig {
    let mut cost: CostConfig = scenario_cost(scenario, base).into();
    add_footprint(&mut cost, scenario);
    cost
}

/// `cost` with every paper term J split into its goal and obstacle parts (the same J, see
/// the cost tests) and the goal measured along the route over the costmap (the `goal`
/// term's `route`): J without the local minima a straight-line goal distance has behind
/// obstacles. Other terms are kept as they are.
pub fn route_goal(cost: &CostConfig) -> CostConfig {
    use crate::cost::terms::{GoalTermConfig, ObstacleTermConfig};
    let mut terms = Vec::with_capacity(cost.terms.len() + 1);
    for t in &cost.terms {
        match t {
            CostTermConfig::Paper(p) => {
                terms.push(CostTermConfig::Goal(GoalTermConfig {
                    route: true,
                    ..GoalTermConfig::of_paper(p)
                }));
                terms.push(CostTermConfig::Obstacle(ObstacleTermConfig::of_paper(p)));
            }
            other => terms.push(other.clone()),
        }
    }
    CostConfig { terms }
}

/// Append the footprint term to `cost` on BARN worlds (unless it already has one).
fn add_footprint(cost: &mut CostConfig, scenario: &Scenario) {
    let has = cost
        .terms
        .iter()
        .any(|t| matches!(t, CostTermConfig::Footprint(_)));
    if scenario.profile == SimProfile::Barn && !has {
        let sim = scenario_sim(scenario);
        cost.terms.push(CostTermConfig::Footprint(footprint_cost(
            &sim.footprint,
            sim.costmap_resolution,
        )));
    }
}

/// The simulator settings the experiments use for `scenario`: [`SimParams::barn`] for BARN
/// worlds, [`SimParams::dynamic`] for the sudden-obstacle corridors, the defaults otherwise.
pub fn scenario_sim(scenario: &Scenario) -> SimParams {
    match scenario.profile {
        SimProfile::Barn => SimParams::barn(),
        SimProfile::Dynamic => SimParams::dynamic(),
        SimProfile::Default => SimParams::default(),
    }
}

/// The controller config the experiments use for `scenario`: the scenario's planning horizon
/// ([`Scenario::horizon`], 4.5 s for C2C) and, for the paper's J, the scenario's goal
/// tolerances ([`scenario_cost`]) and on BARN worlds the footprint term
/// ([`scenario_cost_config`]). With `user_config` (a config the user wrote) nothing the
/// user set is overwritten: their horizon and cost terms are used as they are.
pub fn configure(
    mut config: ControllerConfig,
    scenario: &Scenario,
    user_config: bool,
) -> ControllerConfig {
    if user_config {
        return config;
    }
    if let Some(h) = scenario.horizon {
        config.model.steps = crate::config::steps_for(h, config.model.dt).max(1);
    }
    if let Some(p) = config.cost.paper_mut() {
        *p = scenario_cost(scenario, *p);
        add_footprint(&mut config.cost, scenario);
    }
    config
}

/// Optional animation of a single run: every `every`-th control tick becomes a GIF frame.
#[derive(Debug, Clone)]
pub struct Animation {
    /// Output `.gif`.
    pub path: std::path::PathBuf,
    /// Control ticks per frame (>= 1; 5 = one frame per 0.5 s at 10 Hz).
    pub every: usize,
    /// Delay between frames (ms).
    pub delay_ms: u32,
}

/// Keep at most this many sampled trajectories per drawn tick (a picture, not a dataset).
const DRAWN_SAMPLES: usize = 200;

/// The (x, y) polylines of the first [`DRAWN_SAMPLES`] sampled trajectories of `c`.
fn sample_lines(c: &dyn Controller) -> Vec<Vec<(f64, f64)>> {
    let buf = c.samples();
    (0..buf.len().min(DRAWN_SAMPLES))
        .map(|i| {
            (0..=buf.steps())
                .map(|t| {
                    let s = buf.state(i, t);
                    (s[0], s[1])
                })
                .collect()
        })
        .collect()
}

/// The sensing window of a tick (the extent of the local costmap the controller saw) and the
/// nominal it chose: for CU variants the selected bank candidate (none when the previous
/// optimum won or nothing was selected), for the others nothing.
fn tick_overlay(c: &dyn Controller, m: &Costmap) -> crate::plot::Overlay {
    let (ox, oy) = m.origin();
    let (w, h) = m.size();
    let r = m.resolution();
    let nominal = match (c.candidates(), c.diagnostics().selected) {
        (Some(buf), Some(i)) if i < buf.len() => (0..=buf.steps())
            .map(|t| {
                let s = buf.state(i, t);
                (s[0], s[1])
            })
            .collect(),
        _ => Vec::new(),
    };
    crate::plot::Overlay {
        window: Some([ox, oy, ox + w as f64 * r, oy + h as f64 * r]),
        nominal,
    }
}

/// Run `config` on `scenario` with path recording and draw the path, the last tick's sampled
/// trajectories, sensing window and chosen nominal, and the obstacles into `png` (and, with `gif`, an animation of the run).
/// `bank` builds the C-Uniform bank for CU variants.
#[allow(clippy::too_many_arguments)]
pub fn run_with_picture(
    config: ControllerConfig,
    user_config: bool,
    scenario: &Scenario,
    bank: &dyn Fn(usize) -> Result<Arc<TrajectoryBank>>,
    seed: u64,
    png: &Path,
    gif: Option<&Animation>,
) -> Result<(String, Episode)> {
    if let Some(a) = gif {
        if a.every == 0 {
            return Err(crate::error::Error::config(
                "gif-every",
                "must be at least 1",
            ));
        }
        crate::plot::check_gif_path(&a.path)?;
    }
    let mut config = configure(config, scenario, user_config);
    config.seed = seed;
    // Validate (sizes included) before anything is allocated for the bank.
    config.validate()?;
    let cost = config.cost.clone();
    let bank = if registry::info(config.kind).needs_bank {
        Some(bank(config.model.steps)?)
    } else {
        None
    };
    let mut ctrl = config.build(bank)?;
    let mut samples: Vec<Vec<(f64, f64)>> = Vec::new();
    let mut driven: Vec<State> = Vec::new();
    let mut frames: Vec<crate::plot::Frame> = Vec::new();
    let sim = scenario_sim(scenario);
    let period = sim.control_period;
    let mut overlay = crate::plot::Overlay::default();
    let mut observe = |tick: usize, s: &State, c: &dyn Controller, m: &Costmap| {
        samples = sample_lines(c);
        overlay = tick_overlay(c, m);
        driven.push(*s);
        if let Some(a) = gif {
            if tick.is_multiple_of(a.every) {
                frames.push(crate::plot::Frame {
                    time: tick as f64 * period,
                    path_len: driven.len(),
                    samples: samples[..samples.len().min(DRAWN_SAMPLES / 2)].to_vec(),
                    overlay: overlay.clone(),
                });
            }
        }
    };
    let ep = run_episode(
        ctrl.as_mut(),
        scenario,
        &sim,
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
    crate::plot::episodes_with(
        png,
        &title,
        scenario,
        &[(ctrl.name().to_string(), ep.path.clone())],
        &samples,
        &overlay,
    )?;
    if let Some(a) = gif {
        // The final frame shows the whole driven path.
        frames.push(crate::plot::Frame {
            time: ep.time,
            path_len: driven.len(),
            samples: Vec::new(),
            overlay: crate::plot::Overlay::default(),
        });
        let heading = format!("{} on {}", ctrl.name(), scenario.name);
        crate::plot::episode_gif(
            &a.path,
            &heading,
            scenario,
            ctrl.name(),
            &driven,
            &frames,
            a.delay_ms,
        )?;
    }
    Ok((title, ep))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cost::Cost;

    /// The route cost is J split into goal (with `route`) and obstacle terms with J's
    /// weights, other terms kept; on a map without obstacles it scores a trajectory like J
    /// (within the grid's stretch of straight lines).
    #[test]
    fn route_goal_splits_j_and_routes_its_goal() {
        let sc = crate::scenario::dynamic::environment(10, 2, 1.5);
        let mut cost = scenario_cost_config(&sc, PathCostParams::default());
        cost.terms
            .push(CostTermConfig::Footprint(FootprintTermConfig::default()));
        let routed = route_goal(&cost);
        let CostTermConfig::Paper(p) = cost.terms[0] else {
            panic!("J first")
        };
        match &routed.terms[..] {
            [CostTermConfig::Goal(g), CostTermConfig::Obstacle(o), CostTermConfig::Footprint(_)] => {
                assert!(g.route && g.stop_at_goal);
                assert_eq!(
                    (g.weight, g.weights, g.terminal_weight),
                    (p.goal_weight, p.goal_weights, p.terminal_weight)
                );
                assert_eq!((g.tolerance, g.heading_tolerance_deg), (0.5, -1.0));
                assert_eq!(
                    (o.weight, o.collision_cost),
                    (p.obstacle_weight, p.collision_cost)
                );
            }
            other => panic!("{other:?}"),
        }
        let cm = Costmap::empty(0.0, 0.0, 0.05, 60, 60)
            .unwrap()
            .with_outside(crate::world::OutsidePolicy::Free)
            .unwrap();
        let plain = CostConfig::from(p);
        let goal = [10.0, 1.0, 0.0];
        let j = plain.build(&cm, &goal).unwrap();
        let r = route_goal(&plain).build(&cm, &goal).unwrap();
        assert_eq!(r.names(), ["goal", "obstacle"]);
        let pts: Vec<_> = (0..16).map(|k| (0.5 + 0.1 * k as f32, 1.0, 0.0)).collect();
        let tr = crate::cost::terms::test_util::Traj::new(&pts);
        let (a, b) = (j.evaluate(&tr.view()).cost, r.evaluate(&tr.view()).cost);
        assert!((b - a).abs() <= 0.08 * a, "{b} vs {a}");
    }
}
