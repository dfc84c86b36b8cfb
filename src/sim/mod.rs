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
use crate::world::{Circle, Costmap, InflationParams, RectFootprint};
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
    /// Whether the footprint at `pose` overlaps `circle`.
    pub fn hits(&self, pose: &State, c: &Circle) -> bool {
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
        (lx - qx).powi(2) + (ly - qy).powi(2) < c.r * c.r
    }

    /// Radius of the smallest disc around the reference point that holds the footprint.
    pub fn reach(&self) -> f64 {
        (self.center_offset.abs() + self.length / 2.0).hypot(self.width / 2.0)
    }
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
        // Sense: reveal obstacles within the threshold, keep those inside the window.
        if let Some(th) = scenario.reveal_distance {
            for (c, r) in scenario.circles.iter().zip(revealed.iter_mut()) {
                if !*r && (c.x - state[0]).hypot(c.y - state[1]) - c.r <= th {
                    *r = true;
                }
            }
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
        let goal_cost = plan.build(&costmap, &scenario.goal)?;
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
