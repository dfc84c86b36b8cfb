//! What a program needs to run a controller on its own robot, in one import:
//!
//! ```
//! use cuniform::prelude::*;
//! use std::sync::Arc;
//!
//! // A uniform-action bank stands in for C-Uniform trajectories.
//! let sys = resolve("ks-coarse")?;
//! let bank = TrajectoryBank::new(&UniformSampler::new(&sys).sample(500, 15, 1)?)?;
//! let mut cfg = ControllerConfig::new(ControllerKind::CuMppi);
//! cfg.mppi.samples = 200;
//! let mut ctl = cfg.build(Some(Arc::new(bank)))?;
//!
//! let obstacles = [Circle { x: 2.0, y: 0.0, r: 0.5 }];
//! let map = Costmap::from_circles(&obstacles, -2.0, -4.0, 0.05, 160, 160, &InflationParams::default())?;
//! let cost = PathCost::new(&map, &[4.0, 0.0, 0.0], &cfg.cost)?;
//! let state: State = [0.0, 0.0, 0.0];
//! let cmd: Command = ctl.step(&state, &Problem::new(&cost))?;
//! assert!(cmd.steering.abs() <= 30f64.to_radians());
//! # Ok::<(), Error>(())
//! ```

pub use crate::config::{resolve, System, SystemConfig};
pub use crate::control::{Command, Controller, ControllerConfig, ControllerKind, Problem};
pub use crate::cost::{Cost, Eval, PathCost, PathCostParams, TrajView};
pub use crate::dynamics::State;
pub use crate::error::{Error, Result};
pub use crate::flow::{FlowNetwork, FlowSampler};
#[cfg(feature = "neural")]
pub use crate::neural::NeuralSampler;
pub use crate::sampler::{BankSource, Sampler, TrajectoryBank, UniformSampler};
pub use crate::world::{Circle, Costmap, InflationParams, OccupancyGrid};
