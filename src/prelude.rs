//! What a program needs to run a controller on its own robot, in one import. The example
//! drives a car with speed as a control (reverse included) and a cost of two terms:
//!
//! ```
//! use cuniform::prelude::*;
//! use std::sync::Arc;
//!
//! // The vehicle: one description for level sets, banks, controllers and the simulator.
//! let car = System::from_toml(r#"
//!     [dynamics]
//!     model = "bicycle"
//!     wheelbase = 0.5
//!     [actions]
//!     min = -25.0            # steering, degrees
//!     max = 25.0
//!     count = 11
//!     speeds = [-1.0, 1.0, 2.0]   # m/s; speed becomes a second control
//!     [time]
//!     dt = 0.2
//!     horizon = 3.0
//!     [grid]
//!     cell_x = 0.2
//!     cell_y = 0.2
//!     heading_bins = 40
//! "#)?;
//!
//! // Candidate trajectories for this vehicle (uniform actions here, to keep the example
//! // quick; `cuniform prepare` writes its Neural C-Uniform bank file).
//! let bank = TrajectoryBank::new(&UniformSampler::new(&car).sample(2000, car.steps, 1)?, &car)?;
//!
//! // CU-MPPI on this vehicle, with the paper's cost J plus a steering-effort term.
//! let mut cfg = ControllerConfig::for_system(ControllerKind::CuMppi, &car)?;
//! cfg.mppi.samples = 500;
//! cfg.cost = CostConfig::from_toml_str(r#"
//!     [[cost]]
//!     kind = "paper"
//!     [[cost]]
//!     kind = "effort"
//!     weights = [0.5, 0.0]
//! "#, "cost.toml".as_ref())?;
//! let mut ctl = cfg.build(Some(Arc::new(bank)))?;
//!
//! // One control tick: the local costmap, the goal, the current state.
//! let obstacles = [Circle { x: 2.0, y: 0.0, r: 0.5 }];
//! let map = Costmap::from_circles(&obstacles, -5.0, -5.0, 0.05, 200, 200, &InflationParams::default())?;
//! let cost = cfg.cost.build(&map, &[4.0, 1.0, 0.0])?;
//! let state: State = [0.0, 0.0, 0.0];
//! let cmd: Command = ctl.step(&state, &Problem::new(&cost))?;
//! assert!(cmd.steering.abs() <= 25f64.to_radians() + 1e-9);
//! assert!((-1.0..=2.0).contains(&cmd.speed));
//! assert_eq!(cmd.status, CommandStatus::Optimal);
//! # Ok::<(), Error>(())
//! ```

pub use crate::config::{resolve, System, SystemConfig};
pub use crate::control::{
    Command, CommandStatus, Controller, ControllerConfig, ControllerKind, Fallback, Problem,
};
pub use crate::cost::{Cost, CostConfig, CostStack, Eval, PathCost, PathCostParams, TrajView};
pub use crate::dynamics::{State, Vehicle};
pub use crate::error::{Error, Result};
pub use crate::flow::{FlowNetwork, FlowSampler};
#[cfg(feature = "neural")]
pub use crate::neural::NeuralSampler;
pub use crate::sampler::{BankSource, Sampler, TrajectoryBank, UniformSampler};
pub use crate::world::{Circle, Costmap, InflationParams, OccupancyGrid, World};
