//! # cuniform
//!
//! C-Uniform trajectory sampling and the CU-MPPI family of sampling-based model predictive
//! controllers for car-like robots. [`prelude`] imports what running a controller needs; the
//! most common names are also at the crate root.
//!
//! Data flows through the modules in this order:
//!
//! [`dynamics`] → [`grid`] → [`levelset`] → samplers ([`flow`], `neural`, [`sampler`], with
//! [`metrics`]) → trajectory banks ([`sampler::TrajectoryBank`], [`sampler::BankSource`]) →
//! controllers ([`control`], fed by [`cost`] and [`world`]) → [`sim`] → `experiment`, with
//! [`config`] describing a system and [`report`] / `plot` formatting and drawing results.
//! `tests/architecture.rs` keeps the imports free of cycles.
//!
//! The `cuniform` binary wires the library to the command line; its `cli` module lives under
//! `src/main.rs` and is not part of the library.
//!
//! ## Features
//!
//! `default` builds everything. Without default features only the core library is built (no
//! burn, plotters, clap or indicatif); turn parts back on with:
//!
//! - `neural`: Neural C-Uniform (the `neural` module, neural banks); burn and friends.
//! - `plot`: figures (the `plot` module); plotters.
//! - `progress`: progress bars on stderr; indicatif. Without it [`progress::Bar`] draws
//!   nothing.
//! - `experiments`: the paper's experiments (the `experiment` module); implies `neural` and
//!   `plot`.
//! - `cli`: the `cuniform` binary; implies `experiments` and `progress`, adds clap.

pub mod config;
pub mod control;
pub mod cost;
pub mod dynamics;
pub mod error;
#[cfg(feature = "experiments")]
pub mod experiment;
pub mod fileio;
pub mod flow;
pub mod grid;
pub mod largebuf;
pub mod levelset;
pub mod limits;
pub mod metrics;
#[cfg(feature = "neural")]
pub mod neural;
#[cfg(feature = "plot")]
pub mod plot;
pub mod prelude;
#[cfg(feature = "neural")]
pub mod prepare;
pub mod progress;
pub mod report;
pub mod sampler;
pub mod scenario;
pub mod sim;
pub mod simd;
pub mod trajectory;
pub mod world;

pub use config::{resolve, System};
pub use control::{Command, Controller, ControllerConfig, ControllerKind, Problem};
pub use cost::PathCost;
pub use dynamics::State;
pub use error::{Error, Result};
pub use sampler::{Sampler, TrajectoryBank};
pub use world::Costmap;

/// The README's Rust example, compiled and run as a doctest so it cannot go stale.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
pub struct ReadmeDoctests;
