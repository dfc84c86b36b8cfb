//! placeholder

pub mod train;
