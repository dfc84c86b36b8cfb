//! SVG-MPPI (placeholder).
use super::rollout::TrajBuffer;
use super::{Command, Controller, ControllerConfig, Diagnostics, Problem};
use crate::dynamics::State;
use crate::error::{Error, Result};

/// SVG-MPPI.
#[derive(Debug, Clone)]
pub struct SvgMppi {
    diag: Diagnostics,
    buf: TrajBuffer,
}

impl SvgMppi {
    /// Build.
    pub fn new(_cfg: &ControllerConfig) -> Result<Self> {
        Err(Error::Input("svg_mppi not implemented yet".into()))
    }
}

impl Controller for SvgMppi {
    fn name(&self) -> &'static str {
        "svg_mppi"
    }
    fn step(&mut self, _state: &State, _problem: &Problem<'_>) -> Result<Command> {
        Err(Error::Input("no".into()))
    }
    fn diagnostics(&self) -> &Diagnostics {
        &self.diag
    }
    fn samples(&self) -> &TrajBuffer {
        &self.buf
    }
    fn reset(&mut self) {}
}
