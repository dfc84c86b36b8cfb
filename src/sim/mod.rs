//! Closed-loop simulation: a controller drives the kinematic bicycle through a [`Scenario`].
//!
//! The plant is the constant-speed bicycle integrated finely (default 0.01 s) under a
//! zero-order-hold command; the controller runs at 10 Hz (every 0.1 s) on a possibly noisy state
//! estimate and a local costmap built each tick from what the robot can see (an egocentric window;
//! obstacles optionally revealed only within a threshold distance, the paper's sudden
//! appearance). The car footprint (a rectangle) is checked against every circle, and against
//! the scenario's occupancy grid if it has one, at every fine step. An episode ends at the goal,
//! at a collision or at the time limit.

use crate::control::{CommandStatus, Controller, Problem};
use crate::cost::CostConfig;
use crate::dynamics::State;
use crate::error::{Error, Result};
use crate::scenario::Scenario;
use crate::world::{Circle, Costmap, InflationParams, RectFootprint, RouteField};
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// A rectangular car footprint around the state's reference point.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Footprint {
    /// Length along the heading (m).
    pub length: f64,
    /// Width (m).
    pub width: f64,
    /// Forward offset of the rectangle's centre from the reference point (m).
    pub center_offset: f64,
}

impl Default for Footprint {
    /// F1Tenth-like: 0.57 m x 0.30 m, centred on the state's reference point (the controllers
    /// score that point against a disc-inflated costmap).
    fn default() -> Self {
        Self {
            length: 0.57,
            width: 0.30,
            center_offset: 0.0,
        }
    }
}

impl Footprint {
    /// The vector from the footprint point nearest to `c`'s centre to that centre, in the
    /// rectangle's frame (zero when the centre lies inside the rectangle).
    fn gap_to_centre(&self, pose: &State, c: &Circle) -> (f64, f64) {
        let (s, co) = pose[2].sin_cos();
        let cx = pose[0] + co * self.center_offset;
        let cy = pose[1] + s * self.center_offset;
        // Circle centre in the rectangle's frame.
        let dx = c.x - cx;
        let dy = c.y - cy;
        let lx = co * dx + s * dy;
        let ly = -s * dx + co * dy;
        let qx = lx.clamp(-self.length / 2.0, self.length / 2.0);
        let qy = ly.clamp(-self.width / 2.0, self.width / 2.0);
        (lx - qx, ly - qy)
    }

    /// Whether the footprint at `pose` overlaps `circle`.
    pub fn hits(&self, pose: &State, c: &Circle) -> bool {
        let (gx, gy) = self.gap_to_centre(pose, c);
        gx.powi(2) + gy.powi(2) < c.r * c.r
    }

    /// Distance (m) from the nearest point of the footprint at `pose` to the edge of `circle`:
    /// `|p - q| - r` with `p` the circle's centre and `q` the footprint point nearest to it
    /// (exact for the rectangle). Negative when they overlap; `-r` when the centre lies inside
    /// the rectangle.
    pub fn distance_to_circle(&self, pose: &State, c: &Circle) -> f64 {
        let (gx, gy) = self.gap_to_centre(pose, c);
        gx.hypot(gy) - c.r
    }

    /// Radius of the smallest disc around the reference point that holds the footprint.
    pub fn reach(&self) -> f64 {
        (self.center_offset.abs() + self.length / 2.0).hypot(self.width / 2.0)
    }
}

/// Where the sudden-obstacle reveal distance is measured from, and how often it is checked
/// (a scenario's [`Scenario::reveal_distance`]). TOML / JSON: `"footprint"` or `"reference"`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RevealRule {
    /// The default: an obstacle appears once the distance from the nearest point of the car's
    /// footprint (the rectangle the collision check uses) to the obstacle's edge is at most
    /// the threshold ([`Footprint::distance_to_circle`]), checked at every fine integration
    /// step. The controller sees it from the next control tick on.
    #[default]
    Footprint,
    /// The rule of the earlier results: the distance from the state's reference point to the
    /// obstacle's edge, checked once per control tick (before sensing).
    Reference,
}

/// Plant, timing and sensing parameters of an episode.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SimParams {
    /// Integration step of the plant (s).
    pub sim_dt: f64,
    /// Control period (s): the command is held this long. The plant is the controller's own
    /// vehicle ([`crate::control::Controller::model`]), so plan and plant cannot disagree.
    pub control_period: f64,
    /// Standard deviation of the localisation noise on x and y (m); 0 = none.
    pub position_noise: f64,
    /// Standard deviation of the localisation noise on the heading (rad).
    pub heading_noise: f64,
    /// Car footprint for collision checks.
    pub footprint: Footprint,
    /// Side of the square egocentric sensing window (m).
    pub window: f64,
    /// Costmap cell size (m).
    pub costmap_resolution: f64,
    /// Inflation of the local costmap.
    pub inflation: InflationParams,
    /// How the reveal distance of sudden obstacles is measured ([`RevealRule`]).
    pub reveal: RevealRule,
}

impl Default for SimParams {
    fn default() -> Self {
        Self {
            sim_dt: 0.01,
            control_period: 0.1,
            position_noise: 0.0,
            heading_noise: 0.0,
            footprint: Footprint::default(),
            window: 3.0,
            costmap_resolution: 0.05,
            // A rolling local window: space outside it is unknown and treated as free (as a
            // Nav2 rolling costmap without unknown tracking); the disc radius approximates the
            // car's half-length.
            inflation: InflationParams {
                robot_radius: 0.25,
                inflation_radius: 0.6,
                outside_cost: 0.0,
                ..InflationParams::default()
            },
            reveal: RevealRule::Footprint,
        }
    }
}

impl SimParams {
    /// BARN (paper Sec. VI-E): the released Nav2 costmap's inflation, 0.3 m from obstacle
    /// centres' edges. The default 0.6 m inflates nearly every passage of a BARN world (its
    /// cylinders stand 0.15-1 m apart), so an optimiser that can see alternatives (the CU
    /// variants) prefers circling in the open start area to any way through: 53 of 300 worlds
    /// timed out that way (see the README's BARN section).
    pub fn barn() -> Self {
        let mut p = Self::default();
        p.inflation.inflation_radius = 0.3;
        p
    }

    /// Sudden obstacles (paper Sec. VI-D): the defaults plus the "small state noise"
    /// (0.02 m on x and y, 0.01 rad on the heading).
    pub fn dynamic() -> Self {
        Self {
            position_noise: 0.02,
            heading_noise: 0.01,
            ..Self::default()
        }
    }

    /// Check every field.
    pub fn validate(&self) -> Result<()> {
        let pos = [
            ("sim.sim_dt", self.sim_dt),
            ("sim.control_period", self.control_period),
            ("sim.window", self.window),
            ("sim.costmap_resolution", self.costmap_resolution),
            ("sim.footprint.length", self.footprint.length),
            ("sim.footprint.width", self.footprint.width),
        ];
        for (f, v) in pos {
            if !(v.is_finite() && v > 0.0) {
                return Err(Error::config(f, format!("must be positive, got {v}")));
            }
        }
        for (f, v) in [
            ("sim.position_noise", self.position_noise),
            ("sim.heading_noise", self.heading_noise),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(Error::config(f, format!("must be >= 0, got {v}")));
            }
        }
        if self.control_period < self.sim_dt {
            return Err(Error::config(
                "sim.control_period",
                "must be at least one integration step",
            ));
        }
        // The inflation parameters are validated by `Costmap::from_circles` on the first tick.
        Ok(())
    }
}

/// How an episode ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Outcome {
    /// Reached the goal without collision.
    Success,
    /// The footprint touched an obstacle.
    Collision,
    /// The time limit passed.
    Timeout,
}

/// What one episode recorded.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Episode {
    /// How it ended.
    pub outcome: Outcome,
    /// Simulated time at the end (s).
    pub time: f64,
    /// Distance travelled (m).
    pub path_length: f64,
    /// Control ticks run.
    pub ticks: usize,
    /// Median wall-clock time of a control step (ms).
    pub control_median_ms: f64,
    /// Largest wall-clock time of a control step (ms).
    pub control_max_ms: f64,
    /// Ticks on which every sample collided.
    pub all_collided_ticks: usize,
    /// Ticks whose command was a fallback (no feasible sample, or a non-finite solution).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub fallback_ticks: usize,
    /// Sudden obstacles: `(obstacle index, simulated time)` of each reveal, in reveal order
    /// (obstacles never revealed are absent; empty without a reveal distance).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub reveals: Vec<(usize, f64)>,
    /// The true path, one state per control tick (plus the final state).
    #[serde(skip_serializing_if = "Vec::is_empty", default)]
    pub path: Vec<State>,
}

fn is_zero(v: &usize) -> bool {
    *v == 0
}

impl Episode {
    /// Whether the episode succeeded.
    pub fn success(&self) -> bool {
        self.outcome == Outcome::Success
    }
}

/// Most cells of the map a route goal plans over ([`memory_route`]): a larger scenario gets
/// coarser cells instead of more memory.
pub const MAX_ROUTE_CELLS: usize = 1 << 20;

/// The route field toward `scenario`'s goal over every obstacle revealed so far: a costmap of
/// the scenario's extent grown by half the sensing window (and holding the start and the
/// goal), inflated like the local costmap, with unknown space beyond it free. Its cells are
/// the local costmap's, or coarser where that would exceed [`MAX_ROUTE_CELLS`].
fn memory_route(scenario: &Scenario, revealed: &[bool], params: &SimParams) -> Result<RouteField> {
    let m = params.window / 2.0;
    let [x0, y0, x1, y1] = scenario.extent;
    let (s, g) = (scenario.start, scenario.goal);
    let lo = [x0.min(s[0]).min(g[0]) - m, y0.min(s[1]).min(g[1]) - m];
    let hi = [x1.max(s[0]).max(g[0]) + m, y1.max(s[1]).max(g[1]) + m];
    let (w, h) = (hi[0] - lo[0], hi[1] - lo[1]);
    let res = params
        .costmap_resolution
        .max((w * h / MAX_ROUTE_CELLS as f64).sqrt());
    let (cw, ch) = ((w / res).ceil() as usize, (h / res).ceil() as usize);
    let seen: Vec<Circle> = scenario
        .circles
        .iter()
        .zip(revealed)
        .filter(|(_, &r)| r)
        .map(|(c, _)| *c)
        .collect();
    let map = Costmap::from_circles(
        &seen,
        lo[0],
        lo[1],
        res,
        cw.max(1),
        ch.max(1),
        &params.inflation,
    )?
    .with_outside(crate::world::OutsidePolicy::Free)?;
    Ok(RouteField::new(&map, [g[0], g[1]]))
}

/// Mark the hidden circles of `scenario` whose distance by `dist` is within its reveal
/// threshold, recording `(index, time)` for each.
fn reveal_within(
    scenario: &Scenario,
    time: f64,
    revealed: &mut [bool],
    reveals: &mut Vec<(usize, f64)>,
    dist: impl Fn(&Circle) -> f64,
) {
    let Some(th) = scenario.reveal_distance else {
        return;
    };
    for (i, (c, r)) in scenario.circles.iter().zip(revealed.iter_mut()).enumerate() {
        if !*r && dist(c) <= th {
            *r = true;
            reveals.push((i, time));
        }
    }
}

/// Optional per-tick observer (for pictures): gets the tick, the true state and the controller.
pub type Observer<'a> = dyn FnMut(usize, &State, &dyn Controller, &Costmap) + 'a;

/// Run one episode of `controller` in `scenario`, scoring with the configured `cost` terms
/// (the paper's J by default) for the scenario's goal. `seed` drives the localisation noise.
pub fn run_episode(
    controller: &mut dyn Controller,
    scenario: &Scenario,
    params: &SimParams,
    cost: &CostConfig,
    seed: u64,
    record_path: bool,
    mut observer: Option<&mut Observer<'_>>,
) -> Result<Episode> {
    params.validate()?;
    // The configured cost terms, validated and with their files loaded once.
    let plan = cost.prepare()?;
    scenario.validate()?;
    controller.reset();
    // The plant is the vehicle the controller plans with, integrated at the fine step.
    let plant = controller.model().vehicle;
    let dims = plant.dims();
    let substeps = (params.control_period / params.sim_dt).round().max(1.0) as usize;
    let dt = params.control_period / substeps as f64;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let pos_noise = Normal::new(0.0, params.position_noise)
        .map_err(|e| Error::config("sim.position_noise", e.to_string()))?;
    let head_noise = Normal::new(0.0, params.heading_noise)
        .map_err(|e| Error::config("sim.heading_noise", e.to_string()))?;

    let mut state = scenario.start;
    let mut revealed = vec![scenario.reveal_distance.is_none(); scenario.circles.len()];
    let mut reveals = Vec::new();
    // The route field of the revealed obstacles and how many reveals it saw (see below).
    let mut memory: Option<(usize, std::sync::Arc<RouteField>)> = None;
    let mut path = Vec::new();
    let mut timings = Vec::new();
    let mut path_length = 0.0;
    let mut all_collided_ticks = 0;
    let mut fallback_ticks = 0;
    let mut travelled_since_start = 0.0;
    let reach = params.footprint.reach();
    let f = &params.footprint;
    let rect = RectFootprint::from_center(f.length, f.width, f.center_offset);
    let mut time = 0.0;
    let mut tick = 0;
    let outcome = loop {
        if record_path {
            path.push(state);
        }
        if scenario.reached(&state, travelled_since_start) {
            break Outcome::Success;
        }
        if time >= scenario.time_limit - 1e-9 {
            break Outcome::Timeout;
        }
        // Sense: reveal obstacles within the threshold (the reference rule here, once per
        // tick; the footprint rule at every fine step), keep those inside the window.
        match params.reveal {
            RevealRule::Reference => {
                reveal_within(scenario, time, &mut revealed, &mut reveals, |c| {
                    (c.x - state[0]).hypot(c.y - state[1]) - c.r
                })
            }
            // The start pose (later poses are checked after each fine step).
            RevealRule::Footprint if tick == 0 => {
                reveal_within(scenario, time, &mut revealed, &mut reveals, |c| {
                    f.distance_to_circle(&state, c)
                })
            }
            RevealRule::Footprint => {}
        }
        let half = params.window / 2.0;
        let visible: Vec<Circle> = scenario
            .circles
            .iter()
            .zip(&revealed)
            .filter(|(c, &r)| {
                r && (c.x - state[0]).abs() <= half + c.r && (c.y - state[1]).abs() <= half + c.r
            })
            .map(|(c, _)| *c)
            .collect();
        let cells = (params.window / params.costmap_resolution).ceil() as usize;
        let costmap = match &scenario.grid {
            None => Costmap::from_circles(
                &visible,
                state[0] - half,
                state[1] - half,
                params.costmap_resolution,
                cells,
                cells,
                &params.inflation,
            )?,
            // A grid world: the window at the map's resolution, with the visible circles.
            Some(g) => g.local_costmap(
                &visible,
                state[0] - half,
                state[1] - half,
                params.window,
                &params.inflation,
            )?,
        };
        let measured = if params.position_noise > 0.0 || params.heading_noise > 0.0 {
            [
                state[0] + pos_noise.sample(&mut rng),
                state[1] + pos_noise.sample(&mut rng),
                state[2] + head_noise.sample(&mut rng),
            ]
        } else {
            state
        };
        // A goal measured along the route sees every obstacle revealed so far, not only the
        // window (circle worlds; a grid world's route runs over the window).
        let route = if plan.routes() && scenario.grid.is_none() {
            // Every reveal is one entry of `reveals` (obstacles shown from the start are not).
            let seen = reveals.len();
            if memory.as_ref().is_none_or(|(n, _)| *n != seen) {
                let field = memory_route(scenario, &revealed, params)?;
                memory = Some((seen, std::sync::Arc::new(field)));
            }
            memory.as_ref().map(|(_, f)| f.clone())
        } else {
            None
        };
        let goal_cost = plan.build_routed(&costmap, &scenario.goal, route.as_ref())?;
        let start = Instant::now();
        let command = controller.step(&measured, &Problem::new(&goal_cost))?;
        timings.push(start.elapsed().as_secs_f64() * 1e3);
        if controller.diagnostics().all_collided {
            all_collided_ticks += 1;
        }
        if let Some(obs) = observer.as_deref_mut() {
            obs(tick, &state, &*controller, &costmap);
        }
        if command.controls[..dims].iter().any(|v| !v.is_finite()) {
            return Err(Error::Input(format!(
                "controller {} returned a non-finite command",
                controller.name()
            )));
        }
        if command.status != CommandStatus::Optimal {
            fallback_ticks += 1;
        }
        // `Vehicle::step` clamps the command to the vehicle's bounds.
        let u = command.controls;
        // Apply under zero-order hold, checking the footprint at every fine step.
        let mut hit = false;
        for _ in 0..substeps {
            let next = plant.step(&state, &u[..dims], dt);
            let d = (next[0] - state[0]).hypot(next[1] - state[1]);
            path_length += d;
            travelled_since_start += d;
            state = next;
            time += dt;
            if params.reveal == RevealRule::Footprint {
                let st = state;
                reveal_within(scenario, time, &mut revealed, &mut reveals, |c| {
                    f.distance_to_circle(&st, c)
                });
            }
            if scenario.circles.iter().any(|c| {
                (c.x - state[0]).hypot(c.y - state[1]) <= c.r + reach
                    && params.footprint.hits(&state, c)
            }) || scenario
                .grid
                .as_ref()
                .is_some_and(|g| g.footprint_hits(&state, &rect))
            {
                hit = true;
                break;
            }
            if scenario.reached(&state, travelled_since_start) {
                break;
            }
        }
        tick += 1;
        if hit {
            if record_path {
                path.push(state);
            }
            break Outcome::Collision;
        }
    };
    timings.sort_by(|a, b| a.total_cmp(b));
    Ok(Episode {
        outcome,
        time,
        path_length,
        ticks: tick,
        control_median_ms: timings.get(timings.len() / 2).copied().unwrap_or(0.0),
        control_max_ms: timings.last().copied().unwrap_or(0.0),
        all_collided_ticks,
        fallback_ticks,
        reveals,
        path,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn footprint_hits_circles() {
        let f = Footprint::default();
        let pose = [0.0, 0.0, 0.0];
        // Rectangle spans x in [-0.285, 0.285], y in [-0.15, 0.15].
        assert!(f.hits(
            &pose,
            &Circle {
                x: 0.35,
                y: 0.0,
                r: 0.1
            }
        ));
        assert!(!f.hits(
            &pose,
            &Circle {
                x: 0.4,
                y: 0.0,
                r: 0.1
            }
        ));
        assert!(f.hits(
            &pose,
            &Circle {
                x: 0.0,
                y: 0.2,
                r: 0.1
            }
        ));
        assert!(!f.hits(
            &pose,
            &Circle {
                x: 0.0,
                y: 0.3,
                r: 0.1
            }
        ));
        // Rotated by 90 degrees the long side points along +y.
        let up = [0.0, 0.0, std::f64::consts::FRAC_PI_2];
        assert!(f.hits(
            &up,
            &Circle {
                x: 0.0,
                y: 0.35,
                r: 0.1
            }
        ));
        assert!(!f.hits(
            &up,
            &Circle {
                x: 0.5,
                y: 0.0,
                r: 0.1
            }
        ));
    }

    #[test]
    fn footprint_distance_to_circles_is_exact() {
        let f = Footprint::default();
        let pose = [1.0, 2.0, 0.0];
        let circle = |x: f64, y: f64, r: f64| Circle { x, y, r };
        // Ahead on the axis: from the front edge (x = 1.285).
        let d = f.distance_to_circle(&pose, &circle(2.0, 2.0, 0.2));
        assert!((d - (2.0 - 1.285 - 0.2)).abs() < 1e-12, "{d}");
        // Beside: from the side edge (y = 2.15).
        let d = f.distance_to_circle(&pose, &circle(1.1, 3.0, 0.5));
        assert!((d - (3.0 - 2.15 - 0.5)).abs() < 1e-12, "{d}");
        // Diagonal: from the front-left corner (1.285, 2.15).
        let d = f.distance_to_circle(&pose, &circle(1.585, 2.55, 0.1));
        assert!((d - (0.3f64.hypot(0.4) - 0.1)).abs() < 1e-12, "{d}");
        // Centre inside the rectangle: -r; overlapping the edge: negative.
        assert_eq!(f.distance_to_circle(&pose, &circle(1.2, 2.1, 0.3)), -0.3);
        assert!(f.distance_to_circle(&pose, &circle(1.3, 2.0, 0.1)) < 0.0);
        // Rotated by 90 degrees, the front edge faces +y: the corner (0.85, 2.285) of the
        // turned rectangle is nearest to a circle up and to the left.
        let up = [1.0, 2.0, std::f64::consts::FRAC_PI_2];
        let d = f.distance_to_circle(&up, &circle(0.45, 2.585, 0.1));
        assert!((d - (0.4f64.hypot(0.3) - 0.1)).abs() < 1e-12, "{d}");
        // Offset footprint: the rectangle moves forward with the centre.
        let ahead = Footprint {
            center_offset: 0.1,
            ..f
        };
        let d = ahead.distance_to_circle(&pose, &circle(2.0, 2.0, 0.2));
        assert!((d - (2.0 - 1.385 - 0.2)).abs() < 1e-12, "{d}");
        // Overlap agrees with the collision test.
        for (x, y) in [(1.4, 2.1), (1.5, 2.0), (0.6, 1.8), (1.3, 2.5)] {
            let c = circle(x, y, 0.15);
            assert_eq!(f.hits(&pose, &c), f.distance_to_circle(&pose, &c) < 0.0);
        }
    }

    /// Drives straight ahead at the vehicle's speed whatever it sees.
    struct Straight {
        diag: crate::control::Diagnostics,
        samples: crate::control::rollout::TrajBuffer,
        model: crate::control::rollout::RolloutModel,
    }

    impl Controller for Straight {
        fn name(&self) -> &'static str {
            "straight"
        }
        fn step(&mut self, _s: &State, _p: &Problem<'_>) -> Result<crate::control::Command> {
            Ok(crate::control::Command {
                steering: 0.0,
                speed: 1.0,
                ..Default::default()
            })
        }
        fn diagnostics(&self) -> &crate::control::Diagnostics {
            &self.diag
        }
        fn samples(&self) -> &crate::control::rollout::TrajBuffer {
            &self.samples
        }
        fn reset(&mut self) {}
        fn model(&self) -> &crate::control::rollout::RolloutModel {
            &self.model
        }
    }

    /// The reveal times of a car driving straight along y = 0 from the origin at 1 m/s past
    /// obstacle 0, ahead at (3, 0) with radius 1, and obstacle 1, beside at (1, 1) with
    /// radius 0.5, with a 0.55 m reveal threshold.
    fn reveal_times(rule: RevealRule) -> Vec<(usize, f64)> {
        let mut sc = crate::scenario::goal_task([0.0; 3], [10.0, 0.0, 0.0], 0.5, None, 3.0);
        sc.circles = vec![
            Circle {
                x: 3.0,
                y: 0.0,
                r: 1.0,
            },
            Circle {
                x: 1.0,
                y: 1.0,
                r: 0.5,
            },
        ];
        sc.reveal_distance = Some(0.55);
        let params = SimParams {
            reveal: rule,
            ..SimParams::default()
        };
        let mut car = Straight {
            diag: Default::default(),
            samples: Default::default(),
            model: crate::control::rollout::RolloutModel::for_vehicle(
                &crate::dynamics::Vehicle::paper(),
                0.2,
            )
            .unwrap(),
        };
        let ep = run_episode(
            &mut car,
            &sc,
            &params,
            &CostConfig::default(),
            0,
            false,
            None,
        )
        .unwrap();
        // The front bumper (0.285 m ahead) meets obstacle 0's edge at x = 1.715.
        assert_eq!(ep.outcome, Outcome::Collision);
        assert!((ep.time - 1.72).abs() < 1e-9, "{}", ep.time);
        ep.reveals
    }

    #[test]
    fn reveals_at_the_fine_step_from_the_footprint() {
        let close = |got: &[(usize, f64)], want: &[(usize, f64)]| {
            got.len() == want.len()
                && got
                    .iter()
                    .zip(want)
                    .all(|(a, b)| a.0 == b.0 && (a.1 - b.1).abs() < 1e-9)
        };
        // Footprint rule: the front bumper comes within 0.55 m of obstacle 0's edge at
        // x = 3 - 1 - 0.55 - 0.285 = 1.165 m, first seen at the fine step t = 1.17 s (a
        // per-tick check would see it only at 1.2 s). Obstacle 1 comes within reach of the
        // front-left corner (x + 0.285, 0.15) once hypot(1 - x - 0.285, 0.85) <= 1.05, at
        // x = 0.0986: the fine step t = 0.10 s.
        let got = reveal_times(RevealRule::Footprint);
        assert!(close(&got, &[(1, 0.10), (0, 1.17)]), "{got:?}");
        // Reference rule, per tick: obstacle 1 once hypot(1 - x, 1) <= 1.05 (x >= 0.680,
        // tick 0.7 s), obstacle 0 once 3 - x - 1 <= 0.55 (x >= 1.45, tick 1.5 s).
        let got = reveal_times(RevealRule::Reference);
        assert!(close(&got, &[(1, 0.7), (0, 1.5)]), "{got:?}");
        // The default is the footprint rule; both names parse.
        assert_eq!(SimParams::default().reveal, RevealRule::Footprint);
        let r: RevealRule = serde_json::from_str("\"reference\"").unwrap();
        assert_eq!(r, RevealRule::Reference);
        assert!(serde_json::from_str::<RevealRule>("\"bumper\"").is_err());
    }

    /// The route map of a route goal holds the revealed obstacles only, so the route goes
    /// round a revealed wall and straight through a hidden one; a huge scenario gets coarser
    /// cells, not more of them.
    #[test]
    fn memory_route_sees_revealed_obstacles_only() {
        let wall = |x: f64| -> Vec<Circle> {
            (0..13)
                .map(|k| Circle {
                    x,
                    y: -1.2 + 0.2 * k as f64,
                    r: 0.1,
                })
                .collect()
        };
        let mut sc = crate::scenario::goal_task([0.0, 0.0, 0.0], [6.0, 0.0, 0.0], 0.3, None, 30.0);
        sc.circles = [wall(2.0), wall(4.0)].concat();
        let params = SimParams::default();
        let mut revealed = vec![false; sc.circles.len()];
        let open = memory_route(&sc, &revealed, &params).unwrap();
        assert!(
            (open.distance(1.0, 0.0) - 5.0).abs() < 0.1,
            "{}",
            open.distance(1.0, 0.0)
        );
        // Reveal the first wall: from behind it the route is longer than the straight 5 m.
        for r in revealed.iter_mut().take(13) {
            *r = true;
        }
        let walled = memory_route(&sc, &revealed, &params).unwrap();
        let d = walled.distance(1.0, 0.0);
        assert!(d > 5.5, "{d}");
        // Past the first wall only the hidden second one stands in the way: straight on.
        assert!((walled.distance(3.0, 0.0) - 3.0).abs() < 0.1);
        assert_eq!(walled.resolution(), params.costmap_resolution);

        let mut huge = sc.clone();
        huge.extent = [-5.0e4, -5.0e4, 5.0e4, 5.0e4];
        let f = memory_route(&huge, &revealed, &params).unwrap();
        assert!(f.resolution() >= 1.0e5 / (MAX_ROUTE_CELLS as f64).sqrt());
    }

    #[test]
    fn rejects_bad_params() {
        let p = SimParams {
            sim_dt: -1.0,
            ..SimParams::default()
        };
        assert!(p.validate().is_err());
        let p = SimParams {
            control_period: 0.001,
            ..SimParams::default()
        };
        assert!(p.validate().is_err());
    }
}
