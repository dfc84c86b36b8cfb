//! # cuniform
//!
//! C-Uniform trajectory sampling and the CU-MPPI family of sampling-based model predictive
//! controllers for car-like robots.
//!
//! Data flows through the modules in this order:
//!
//! [`dynamics`] → [`grid`] → [`levelset`] → samplers ([`flow`], [`sampler`]) → [`metrics`] →
//! [`plot`] / [`report`], with [`config`] describing a system and [`cli`] wiring it to the
//! command line.

pub mod cli;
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
pub mod prepare;
pub mod progress;
pub mod report;
pub mod sampler;
pub mod scenario;
pub mod sim;
pub mod world;

pub use error::{Error, Result};
