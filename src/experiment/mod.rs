//! Experiments: end-to-end evaluations that combine samplers, metrics, reports and plots.

pub mod uniformity;
