//! # cuniform
//!
//! C-Uniform trajectory sampling and the CU-MPPI family of sampling-based model predictive
//! controllers for car-like robots.
//!
//! Data flows through the modules in this order:
//!
//! [`dynamics`] → [`grid`] → [`levelset`] → samplers ([`flow`], [`sampler`]) → [`metrics`] →
//! [`plot`] / [`report`], with [`config`] describing a system. The `cuniform` binary wires it to
//! the command line; its `cli` module lives under `src/main.rs`, not in the library.

pub mod config;
pub mod control;
pub mod cost;
pub mod dynamics;
pub mod error;
pub mod experiment;
pub mod fileio;
pub mod flow;
pub mod grid;
pub mod levelset;
pub mod metrics;
pub mod neural;
pub mod plot;
pub mod progress;
pub mod report;
pub mod sampler;
pub mod scenario;
pub mod sim;
pub mod world;

pub use error::{Error, Result};
