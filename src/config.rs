//! TOML configuration of a system: dynamics, action set, time step, horizon, grids.
//!
//! Files use degrees for angles (steering angle for the bicycle, turn rate in deg/s for Dubins)
//! and raw units for the random walk's y velocity; everything inside the crate is radians. A
//! [`SystemConfig`] is the file's literal content (it is embedded verbatim in output files);
//! [`System`] is the validated, ready-to-use form.

use crate::dynamics::{Dubins, KinematicBicycle, Model, Propagator, RandomWalk, Vehicle};
use crate::error::{Error, Result};
use crate::grid::Grid;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The literal content of a system config file. See `configs/*.toml` for documented examples.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SystemConfig {
    /// Which model and its physical parameters.
    pub dynamics: DynamicsConfig,
    /// The discrete action set.
    pub actions: ActionsConfig,
    /// Time step and horizon.
    pub time: TimeConfig,
    /// The level-set grid.
    pub grid: GridConfig,
    /// How level sets are computed.
    #[serde(default)]
    pub levelset: LevelSetConfig,
    /// The grid the trajectory-based uniformity metric assigns states to (defaults to `grid`).
    #[serde(default)]
    pub analysis: Option<GridConfig>,
}

/// Model selection and parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DynamicsConfig {
    /// `bicycle`, `unicycle`, `dubins` or `random_walk`.
    pub model: String,
    /// Constant forward speed (m/s; x velocity for the random walk). With `actions.speeds` the
    /// speed is a control instead and this field is not used (leave it out).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub speed: Option<f64>,
    /// Wheelbase in m (bicycle only).
    #[serde(default)]
    pub wheelbase: Option<f64>,
}

/// A vehicle on its own: the `[dynamics]` and `[actions]` sections of a system config, the
/// one description the level sets, the samplers, every controller and the simulator share.
/// Embedded in controller configs as `[vehicle.dynamics]` / `[vehicle.actions]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VehicleConfig {
    /// Model and physical parameters.
    pub dynamics: DynamicsConfig,
    /// Action set; its bounds are the controllers' control limits.
    pub actions: ActionsConfig,
}

impl Default for VehicleConfig {
    /// The paper's F1Tenth car (the `[dynamics]` and `[actions]` of `configs/ks.toml`).
    fn default() -> Self {
        let c = SystemConfig::from_toml(include_str!("../configs/ks.toml"), Path::new("ks"))
            .expect("the shipped ks config parses");
        c.vehicle_config()
    }
}

impl VehicleConfig {
    /// Validate and build the vehicle for time step `dt`. Errors name the config field.
    pub fn build(&self, dt: f64) -> Result<Vehicle> {
        let sys = SystemConfig {
            dynamics: self.dynamics.clone(),
            actions: self.actions.clone(),
            time: TimeConfig { dt, horizon: dt },
            grid: GridConfig {
                cell_x: 1.0,
                cell_y: 1.0,
                heading_bins: Some(1),
            },
            levelset: LevelSetConfig::default(),
            analysis: None,
        }
        .build()?;
        sys.require_vehicle()
    }
}

/// Evenly spaced actions `linspace(min, max, count)`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActionsConfig {
    /// Smallest action (degrees, deg/s, or raw for the random walk).
    pub min: f64,
    /// Largest action.
    pub max: f64,
    /// Number of actions (>= 1).
    pub count: usize,
    /// Round each action (after the degree conversion) to the nearest `f32`, as the reference
    /// code's float32 action arrays do. This only matters for exact grid ties: with the default
    /// Dubins set, +-22.5 deg/s x 0.2 s is exactly half a 9 degree bin, and the f32 rounding of
    /// pi/8 (slightly larger) sends those transitions to the outer bin, which reproduces the
    /// reference level-set sizes. Off by default.
    #[serde(default)]
    pub single_precision: bool,
    /// Speeds (m/s, negative = reverse) that make speed a second control: the discrete action
    /// set becomes the product of the angular actions and these speeds. Required by the
    /// unicycle; optional for the bicycle (without it the bicycle runs at `dynamics.speed`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub speeds: Option<Vec<f64>>,
}

/// Discrete time.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TimeConfig {
    /// Step length in seconds.
    pub dt: f64,
    /// Horizon in seconds; the number of steps is `floor(horizon / dt)` (with a 1e-9 tolerance),
    /// so 3.0 s at 0.2 s gives 15 steps and 16 level sets L_0..L_15.
    pub horizon: f64,
}

/// A grid: cell sizes and an integer number of heading bins.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GridConfig {
    /// Cell size in x (m).
    pub cell_x: f64,
    /// Cell size in y (m).
    pub cell_y: f64,
    /// Heading bins over 360 degrees (required for the bicycle and Dubins, ignored otherwise).
    #[serde(default)]
    pub heading_bins: Option<u32>,
}

/// Level-set construction mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum LevelSetMode {
    /// L_t = every cell reached at step t (sets may overlap across t).
    Overlapping,
    /// First-hitting sets: L_t holds only cells never reached before step t.
    #[default]
    Disjoint,
}

/// What one level-set step propagates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Propagation {
    /// Whole cells: every frontier cell is re-sampled at its centre or its sub-cell samples,
    /// as the paper and the released code do. Each step re-grids, so the sets grow faster than
    /// the vehicle can move (L_15 of `ks-coarse` reaches 4.2 m against v t = 3 m).
    #[default]
    Cells,
    /// Exact reachable states: L_0 is the origin state itself, and every step propagates the
    /// continuous states reached so far, never re-gridded. Each cell keeps at most one state
    /// per sub-cell third (`3^dims` per cell), which bounds the work like `cells` does. Every
    /// state of L_t is a true t-step state, so L_t lies within `v t` plus half a cell of the
    /// start.
    States,
}

impl Propagation {
    /// Whether this is the default (`cells`), which configs leave out.
    pub fn is_cells(&self) -> bool {
        *self == Propagation::Cells
    }
}

/// How level sets are propagated.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LevelSetConfig {
    /// Overlapping or disjoint (first-hitting) level sets.
    #[serde(default)]
    pub mode: LevelSetMode,
    /// Sub-cell samples at `+-cell / divisor` per dimension (27 in 3-D); 0 propagates centres only.
    /// Used by `propagation = "cells"` and by the flow graph's arcs.
    #[serde(default = "default_divisor")]
    pub subcell_divisor: f64,
    /// Propagate whole cells (the paper's, default) or exact states (`"states"`). Left out of
    /// serialised configs when it is the default, so files made before it existed are unchanged.
    #[serde(default, skip_serializing_if = "Propagation::is_cells")]
    pub propagation: Propagation,
}

fn default_divisor() -> f64 {
    2.01
}

impl Default for LevelSetConfig {
    fn default() -> Self {
        Self {
            mode: LevelSetMode::Disjoint,
            subcell_divisor: default_divisor(),
            propagation: Propagation::Cells,
        }
    }
}

/// A validated system, ready for level sets, samplers and metrics.
#[derive(Debug, Clone, PartialEq)]
pub struct System {
    /// The dynamics model.
    pub model: Model,
    /// Actions in internal units (radians, rad/s, or raw).
    pub actions: Vec<f64>,
    /// Step length (s).
    pub dt: f64,
    /// Number of steps T (level sets L_0..L_T).
    pub steps: usize,
    /// Level-set grid.
    pub grid: Grid,
    /// Grid for the trajectory-based metric.
    pub analysis_grid: Grid,
    /// Level-set mode.
    pub mode: LevelSetMode,
    /// Sub-cell sample divisor (0 = centres only).
    pub subcell_divisor: f64,
    /// Whether level sets propagate whole cells or exact states.
    pub propagation: Propagation,
    /// Speeds of the speed control (m/s), empty for constant-speed models. With speeds the
    /// discrete action set is `actions x speeds`.
    pub speeds: Vec<f64>,
    /// The vehicle the controllers and the simulator use (`None` for the planar random walk).
    pub vehicle: Option<Vehicle>,
    /// The config this system was built from (embedded in output files).
    pub config: SystemConfig,
}

/// Largest number of discrete actions per control a config may ask for.
pub const MAX_ACTIONS: usize = 4096;
/// Largest number of speeds in `actions.speeds`.
pub const MAX_SPEEDS: usize = 64;

impl SystemConfig {
    /// Parse a config from TOML text; `origin` names the source in errors.
    pub fn from_toml(text: &str, origin: &Path) -> Result<Self> {
        toml::from_str(text).map_err(|e| Error::Parse {
            path: origin.to_path_buf(),
            message: e.to_string(),
        })
    }

    /// Read and parse a config file. Files that are not `.toml` are rejected by name.
    pub fn load(path: &Path) -> Result<Self> {
        if path.extension().and_then(|e| e.to_str()) != Some("toml") {
            return Err(Error::format(path, "a system config must be a .toml file"));
        }
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        Self::from_toml(&text, path)
    }

    /// The `[dynamics]` and `[actions]` sections as a [`VehicleConfig`].
    pub fn vehicle_config(&self) -> VehicleConfig {
        VehicleConfig {
            dynamics: self.dynamics.clone(),
            actions: self.actions.clone(),
        }
    }

    /// Serialise back to TOML (used to embed the config in binary files).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("config serialises")
    }

    /// Validate every field and build the [`System`].
    pub fn build(&self) -> Result<System> {
        let d = &self.dynamics;
        let a = &self.actions;
        let speeds = match &a.speeds {
            None => Vec::new(),
            Some(v) => {
                if v.is_empty() || v.len() > MAX_SPEEDS {
                    return Err(Error::config(
                        "actions.speeds",
                        format!("needs 1 to {MAX_SPEEDS} speeds, got {}", v.len()),
                    ));
                }
                for &x in v {
                    finite("actions.speeds", x)?;
                }
                if !matches!(d.model.as_str(), "bicycle" | "unicycle") {
                    return Err(Error::config(
                        "actions.speeds",
                        "only the bicycle and the unicycle take speed as a control",
                    ));
                }
                v.clone()
            }
        };
        if d.model == "unicycle" && speeds.is_empty() {
            return Err(Error::config(
                "actions.speeds",
                "required for the unicycle (its linear speeds, m/s)",
            ));
        }
        // The constant speed: required without a speed control, meaningless with one.
        let speed = if speeds.is_empty() {
            let v = d.speed.ok_or_else(|| {
                Error::config("dynamics.speed", "required (the constant forward speed)")
            })?;
            finite_positive("dynamics.speed", v)?;
            v
        } else {
            if d.speed.is_some() {
                return Err(Error::config(
                    "dynamics.speed",
                    "not used when actions.speeds makes speed a control; remove it",
                ));
            }
            speeds.iter().fold(0.0f64, |m, v| m.max(v.abs()))
        };
        let angular = d.model != "random_walk";
        let model = match d.model.as_str() {
            "bicycle" => {
                let l = d.wheelbase.ok_or_else(|| {
                    Error::config("dynamics.wheelbase", "required for the bicycle model")
                })?;
                finite_positive("dynamics.wheelbase", l)?;
                Model::Bicycle(KinematicBicycle::new(speed, l))
            }
            // With a speed control the actions step through the vehicle
            // (`System::propagator`); the unicycle's model only supplies the state dimensions.
            "dubins" | "unicycle" => Model::Dubins(Dubins::new(speed)),
            "random_walk" => Model::RandomWalk(RandomWalk::new(speed)),
            other => {
                return Err(Error::config(
                    "dynamics.model",
                    format!(
                        "unknown model `{other}` (expected bicycle, unicycle, dubins or \
                         random_walk)"
                    ),
                ))
            }
        };
        if d.wheelbase.is_some() && d.model != "bicycle" {
            return Err(Error::config(
                "dynamics.wheelbase",
                "only the bicycle model has a wheelbase",
            ));
        }

        finite("actions.min", a.min)?;
        finite("actions.max", a.max)?;
        if a.count == 0 || a.count > MAX_ACTIONS {
            return Err(Error::config(
                "actions.count",
                format!("must be 1 to {MAX_ACTIONS}, got {}", a.count),
            ));
        }
        if a.min > a.max {
            return Err(Error::config(
                "actions.min",
                format!("min {} exceeds max {}", a.min, a.max),
            ));
        }
        if d.model == "bicycle" && (a.min <= -90.0 || a.max >= 90.0) {
            return Err(Error::config(
                "actions.max",
                "steering angles must lie strictly within +-90 degrees",
            ));
        }
        let actions: Vec<f64> = linspace(a.min, a.max, a.count)
            .into_iter()
            .map(|v| if angular { v.to_radians() } else { v })
            .map(|v| {
                if a.single_precision {
                    v as f32 as f64
                } else {
                    v
                }
            })
            .collect();

        let t = &self.time;
        finite_positive("time.dt", t.dt)?;
        finite_positive("time.horizon", t.horizon)?;
        let steps = steps_for(t.horizon, t.dt);
        if steps == 0 {
            return Err(Error::config(
                "time.horizon",
                format!(
                    "horizon {} s is shorter than one step of {} s",
                    t.horizon, t.dt
                ),
            ));
        }
        if steps > 10_000 {
            return Err(Error::config("time.horizon", "more than 10 000 steps"));
        }

        let grid = build_grid("grid", &self.grid, angular)?;
        let analysis_grid = match &self.analysis {
            Some(g) => build_grid("analysis", g, angular)?,
            None => grid.clone(),
        };
        let ls = &self.levelset;
        if !ls.subcell_divisor.is_finite()
            || (ls.subcell_divisor != 0.0 && ls.subcell_divisor < 2.0)
            || ls.subcell_divisor > 1000.0
        {
            return Err(Error::config(
                "levelset.subcell_divisor",
                format!(
                    "must be 0 (centres only) or in [2, 1000] (samples inside the cell), got {}",
                    ls.subcell_divisor
                ),
            ));
        }
        let max_angle = a.min.abs().max(a.max.abs());
        // The vehicles' controllers and simulator bound the steering (turn rate) by one limit,
        // +-max; an asymmetric range would be silently widened there while the level sets use
        // it as given, so it is refused.
        if matches!(d.model.as_str(), "bicycle" | "unicycle" | "dubins")
            && (a.min + a.max).abs() > 1e-9 * max_angle.max(1.0)
        {
            return Err(Error::config(
                "actions.min",
                format!(
                    "the {} vehicle needs a symmetric range (min = -max), got [{}, {}]",
                    d.model, a.min, a.max
                ),
            ));
        }
        let vehicle = match d.model.as_str() {
            "bicycle" if speeds.is_empty() => Some(Vehicle::Bicycle {
                speed,
                wheelbase: d.wheelbase.unwrap_or_default(),
                max_steer: max_angle.to_radians(),
            }),
            "bicycle" => Some(Vehicle::BicycleSpeed {
                wheelbase: d.wheelbase.unwrap_or_default(),
                max_steer: max_angle.to_radians(),
                min_speed: speeds.iter().copied().fold(f64::INFINITY, f64::min),
                max_speed: speeds.iter().copied().fold(f64::NEG_INFINITY, f64::max),
            }),
            "unicycle" => Some(Vehicle::Unicycle {
                max_turn_rate: max_angle.to_radians(),
                min_speed: speeds.iter().copied().fold(f64::INFINITY, f64::min),
                max_speed: speeds.iter().copied().fold(f64::NEG_INFINITY, f64::max),
            }),
            "dubins" => Some(Vehicle::Dubins {
                speed,
                max_turn_rate: max_angle.to_radians(),
            }),
            _ => None,
        };
        if let Some(v) = &vehicle {
            if max_angle > 0.0 {
                v.validate(t.dt)?;
            }
        }
        Ok(System {
            model,
            actions,
            speeds,
            vehicle,
            dt: t.dt,
            steps,
            grid,
            analysis_grid,
            mode: ls.mode,
            subcell_divisor: ls.subcell_divisor,
            propagation: ls.propagation,
            config: self.clone(),
        })
    }
}

impl System {
    /// Load and validate a config file in one go.
    pub fn load(path: &Path) -> Result<Self> {
        SystemConfig::load(path)?.build()
    }

    /// Parse and validate TOML text in one go.
    pub fn from_toml(text: &str) -> Result<Self> {
        SystemConfig::from_toml(text, Path::new("<string>"))?.build()
    }

    /// Error unless the system has constant speed (no `actions.speeds`): for the samplers that
    /// draw one scalar action per step (the Gaussian-noise and perturbed samplers). `what`
    /// names the refused operation.
    pub fn require_constant_speed(&self, what: &str) -> Result<()> {
        if self.speeds.is_empty() && self.config.dynamics.model != "unicycle" {
            Ok(())
        } else {
            Err(Error::Input(format!(
                "{what} need a constant-speed system; this {} has speed as a control \
                 (actions.speeds); use the uniform, flow or neural sampler",
                self.config.dynamics.model
            )))
        }
    }

    /// The vehicle and time step in words, for mismatch errors.
    pub fn describe(&self) -> String {
        match &self.vehicle {
            Some(v) => format!("{} at dt {} s", v.describe(), self.dt),
            None => format!(
                "{} (speed {} m/s) at dt {} s",
                self.model.name(),
                self.model.speed(),
                self.dt
            ),
        }
    }

    /// Error ([`Error::Mismatch`], naming both) unless `artefact` (the system an artefact
    /// such as a level-set, flow, model or bank file was made for) has this system's
    /// dynamics, action set and time step. `what` names the artefact.
    pub fn check_same_vehicle(&self, artefact: &System, what: &str) -> Result<()> {
        let dt_ok = (self.dt - artefact.dt).abs() <= 1e-12 * self.dt.max(1.0);
        let vehicle_ok = match (&self.vehicle, &artefact.vehicle) {
            (Some(a), Some(b)) => a.same_as(b),
            (None, None) => true,
            _ => false,
        };
        if dt_ok && vehicle_ok && self.model == artefact.model && self.speeds == artefact.speeds {
            Ok(())
        } else {
            Err(Error::Mismatch(format!(
                "the {what} was made for a {}, but it is used with a {}",
                artefact.describe(),
                self.describe()
            )))
        }
    }

    /// The vehicle, or an error for systems without one (the planar random walk).
    pub fn require_vehicle(&self) -> Result<Vehicle> {
        self.vehicle.ok_or_else(|| {
            Error::Input(format!(
                "the {} system is not a vehicle a controller can drive",
                self.model.name()
            ))
        })
    }

    /// The discrete action set as control vectors (`[angle, speed]` with speeds, `[angle]`
    /// otherwise), flattened `dims` entries per action: the product set in angle-major order.
    pub fn control_set(&self) -> (usize, Vec<f64>) {
        let p = self.propagator();
        (p.dims(), p.controls().to_vec())
    }

    /// Number of discrete actions: the angles, times the speeds when speed is a control.
    pub fn action_count(&self) -> usize {
        self.actions.len() * self.speeds.len().max(1)
    }

    /// Entries per control vector of one action (1 at constant speed, 2 with speeds).
    pub fn control_dims(&self) -> usize {
        if self.speeds.is_empty() {
            1
        } else {
            2
        }
    }

    /// A [`Propagator`] for this system's discrete action set (the product of angles and
    /// speeds when speed is a control) and time step.
    pub fn propagator(&self) -> Propagator {
        self.propagator_with(&self.actions)
    }

    /// A [`Propagator`] for the angles `angles` in place of the system's own (a policy trained
    /// on another angle set), times the system's speeds when speed is a control.
    pub fn propagator_with(&self, angles: &[f64]) -> Propagator {
        match &self.vehicle {
            Some(v) if !self.speeds.is_empty() => {
                Propagator::with_speeds(v, angles, &self.speeds, self.dt)
                    .expect("a validated system with speeds has a speed-controlled vehicle")
            }
            _ => Propagator::new(&self.model, angles, self.dt),
        }
    }

    /// [`System::propagator_with`] with the rounding of [`Propagator::batched`] for
    /// constant-speed models (the flow graph's and the training's).
    pub fn batched_propagator_with(&self, angles: &[f64]) -> Propagator {
        if self.speeds.is_empty() {
            Propagator::batched(&self.model, angles, self.dt)
        } else {
            self.propagator_with(angles)
        }
    }

    /// The same system with a different number of steps (used for horizon extrapolation).
    pub fn with_steps(&self, steps: usize) -> Self {
        let mut s = self.clone();
        s.steps = steps;
        s.config.time.horizon = steps as f64 * self.dt;
        s
    }
}

/// Number of whole steps of `dt` in `horizon` (tolerant to float noise: 3.0 / 0.2 gives 15).
pub fn steps_for(horizon: f64, dt: f64) -> usize {
    (horizon / dt + 1e-9).floor().max(0.0) as usize
}

/// `count` evenly spaced values from `min` to `max` inclusive (the midpoint when `count == 1`).
pub fn linspace(min: f64, max: f64, count: usize) -> Vec<f64> {
    if count == 1 {
        return vec![0.5 * (min + max)];
    }
    let step = (max - min) / (count - 1) as f64;
    (0..count)
        .map(|i| {
            if i + 1 == count {
                max
            } else {
                min + step * i as f64
            }
        })
        .collect()
}

fn build_grid(section: &str, g: &GridConfig, angular: bool) -> Result<Grid> {
    finite_positive(&format!("{section}.cell_x"), g.cell_x)?;
    finite_positive(&format!("{section}.cell_y"), g.cell_y)?;
    let bins = if angular {
        match g.heading_bins {
            Some(0) => {
                return Err(Error::config(
                    format!("{section}.heading_bins"),
                    "must be at least 1",
                ))
            }
            Some(n) => Some(n),
            None => {
                return Err(Error::config(
                    format!("{section}.heading_bins"),
                    "required for models with a heading",
                ))
            }
        }
    } else {
        None
    };
    Grid::new(g.cell_x, g.cell_y, bins)
}

fn finite(field: &str, v: f64) -> Result<()> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(Error::config(field, format!("must be finite, got {v}")))
    }
}

fn finite_positive(field: &str, v: f64) -> Result<()> {
    finite(field, v)?;
    if v > 0.0 {
        Ok(())
    } else {
        Err(Error::config(field, format!("must be positive, got {v}")))
    }
}

/// Built-in configs shipped in `configs/`, usable by name (`ks`, `ks-coarse`, `dubins`,
/// `random-walk`) so the CLI works without a path.
pub fn builtin(name: &str) -> Option<&'static str> {
    match name {
        "ks" => Some(include_str!("../configs/ks.toml")),
        "ks-coarse" => Some(include_str!("../configs/ks-coarse.toml")),
        "ks-coarse-states" => Some(include_str!("../configs/ks-coarse-states.toml")),
        "dubins" => Some(include_str!("../configs/dubins.toml")),
        "dubins-disjoint" => Some(include_str!("../configs/dubins-disjoint.toml")),
        "random-walk" => Some(include_str!("../configs/random-walk.toml")),
        "ks-speed" => Some(include_str!("../configs/ks-speed.toml")),
        "diff-drive" => Some(include_str!("../configs/diff-drive.toml")),
        _ => None,
    }
}

/// Resolve a `--config` argument: a built-in name or a path to a `.toml` file.
pub fn resolve(arg: &str) -> Result<System> {
    match builtin(arg) {
        Some(text) => SystemConfig::from_toml(text, Path::new(arg))?.build(),
        None => System::load(Path::new(arg)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builtins_parse() {
        for name in [
            "ks",
            "ks-coarse",
            "ks-coarse-states",
            "dubins",
            "dubins-disjoint",
            "random-walk",
            "ks-speed",
            "diff-drive",
        ] {
            let s = resolve(name).unwrap_or_else(|e| panic!("{name}: {e}"));
            assert!(s.steps > 0);
        }
        let ks = resolve("ks").unwrap();
        assert_eq!(ks.steps, 15);
        assert_eq!(ks.actions.len(), 13);
        assert!((ks.actions[0] + 30f64.to_radians()).abs() < 1e-12);
        let d = resolve("dubins").unwrap();
        assert_eq!(d.steps, 10);
        assert_eq!(d.actions.len(), 5);
    }

    /// A vehicle's steering range is one limit, +-max: an asymmetric range, which the
    /// controllers would widen, is refused (the planar random walk keeps any range).
    #[test]
    fn vehicles_refuse_an_asymmetric_range() {
        let text =
            include_str!("../configs/ks-coarse.toml").replacen("max = 30.0", "max = -1.0", 1);
        let e = SystemConfig::from_toml(&text, Path::new("x.toml"))
            .unwrap()
            .build()
            .unwrap_err()
            .to_string();
        assert!(e.contains("symmetric range"), "{e}");
        let text =
            include_str!("../configs/random-walk.toml").replacen("max = 1.0", "max = 0.5", 1);
        assert!(SystemConfig::from_toml(&text, Path::new("x.toml"))
            .unwrap()
            .build()
            .is_ok());
    }

    #[test]
    fn steps_tolerate_float_noise() {
        assert_eq!(steps_for(3.0, 0.2), 15);
        assert_eq!(steps_for(3.01, 0.2), 15);
        assert_eq!(steps_for(4.0, 0.2), 20);
        assert_eq!(steps_for(4.5, 0.2), 22);
        assert_eq!(steps_for(10.0, 1.0), 10);
    }

    #[test]
    fn linspace_endpoints() {
        let v = linspace(-1.0, 1.0, 101);
        assert_eq!(v.len(), 101);
        assert_eq!(v[0], -1.0);
        assert_eq!(v[100], 1.0);
        assert!((v[50]).abs() < 1e-15);
        assert_eq!(linspace(2.0, 4.0, 1), vec![3.0]);
    }

    fn with(edit: impl Fn(&mut SystemConfig)) -> Result<System> {
        let mut c = SystemConfig::from_toml(builtin("ks-coarse").unwrap(), Path::new("x")).unwrap();
        edit(&mut c);
        c.build()
    }

    fn field_of(r: Result<System>) -> String {
        match r {
            Err(Error::Config { field, .. }) => field,
            other => panic!("expected a config error, got {other:?}"),
        }
    }

    #[test]
    fn bad_fields_are_named() {
        assert_eq!(field_of(with(|c| c.time.dt = -0.2)), "time.dt");
        assert_eq!(field_of(with(|c| c.time.dt = f64::NAN)), "time.dt");
        assert_eq!(
            field_of(with(|c| c.grid.heading_bins = Some(0))),
            "grid.heading_bins"
        );
        assert_eq!(
            field_of(with(|c| c.grid.heading_bins = None)),
            "grid.heading_bins"
        );
        assert_eq!(field_of(with(|c| c.actions.max = 95.0)), "actions.max");
        assert_eq!(field_of(with(|c| c.actions.count = 0)), "actions.count");
        assert_eq!(
            field_of(with(|c| c.dynamics.model = "tank".into())),
            "dynamics.model"
        );
        assert_eq!(field_of(with(|c| c.grid.cell_x = 0.0)), "grid.cell_x");
        assert_eq!(field_of(with(|c| c.time.horizon = 0.1)), "time.horizon");
        assert_eq!(
            field_of(with(|c| c.levelset.subcell_divisor = 1.0)),
            "levelset.subcell_divisor"
        );
    }

    #[test]
    fn unknown_and_malformed_fields_fail_to_parse() {
        let text = builtin("ks")
            .unwrap()
            .replace("[grid]", "[grid]\nbogus = 1");
        assert!(matches!(
            SystemConfig::from_toml(&text, Path::new("x")),
            Err(Error::Parse { .. })
        ));
        let text = builtin("ks").unwrap().replace("dt = 0.2", "dt = \"fast\"");
        let e = SystemConfig::from_toml(&text, Path::new("x")).unwrap_err();
        assert!(e.to_string().contains("dt"), "{e}");
    }

    #[test]
    fn roundtrip_through_toml() {
        let c = SystemConfig::from_toml(builtin("ks").unwrap(), Path::new("x")).unwrap();
        let back = SystemConfig::from_toml(&c.to_toml(), Path::new("y")).unwrap();
        assert_eq!(c, back);
    }
}
