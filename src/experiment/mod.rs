//! Experiments: end-to-end evaluations that combine samplers, metrics, controllers, the
//! simulator, reports and plots.

pub mod episodes;
pub mod single;
pub mod stats;
pub mod suite;
mod suite_tables;
pub mod uniformity;
