//! The one list of controllers: each [`ControllerKind`] with its name (as in configs, command
//! lines and result tables), whether it needs a C-Uniform trajectory bank, and a summary.
//!
//! ```
//! use cuniform::control::registry::{self, CONTROLLERS};
//! use cuniform::control::ControllerKind;
//!
//! assert_eq!(registry::parse_kind("cu-log-mppi")?, ControllerKind::CuLogMppi);
//! assert!(registry::info(ControllerKind::CuMppi).needs_bank);
//! assert_eq!(CONTROLLERS.len(), 5);
//! # Ok::<(), cuniform::Error>(())
//! ```

use super::ControllerKind;
use crate::error::{Error, Result};

/// What the crate knows about one controller kind.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ControllerInfo {
    /// The kind [`super::ControllerConfig::build`] builds.
    pub kind: ControllerKind,
    /// Its name: the TOML `kind` value, the `--controller` value and the first part of
    /// experiment method names.
    pub name: &'static str,
    /// Whether it draws nominals from a C-Uniform [`crate::sampler::TrajectoryBank`].
    pub needs_bank: bool,
    /// One line for help texts.
    pub summary: &'static str,
}

/// Every controller, in the paper's order (baselines first).
pub const CONTROLLERS: &[ControllerInfo] = &[
    ControllerInfo {
        kind: ControllerKind::Mppi,
        name: "mppi",
        needs_bank: false,
        summary: "MPPI with Gaussian steering noise",
    },
    ControllerInfo {
        kind: ControllerKind::LogMppi,
        name: "log_mppi",
        needs_bank: false,
        summary: "log-MPPI: normal x log-normal noise",
    },
    ControllerInfo {
        kind: ControllerKind::SvgMppi,
        name: "svg_mppi",
        needs_bank: false,
        summary: "SVG-MPPI: SVGD-guided MPPI with covariance adaptation",
    },
    ControllerInfo {
        kind: ControllerKind::CuMppi,
        name: "cu_mppi",
        needs_bank: true,
        summary: "CU-MPPI: the best C-Uniform bank trajectory as the MPPI nominal",
    },
    ControllerInfo {
        kind: ControllerKind::CuLogMppi,
        name: "cu_log_mppi",
        needs_bank: true,
        summary: "CU-LogMPPI: CU-MPPI with log-MPPI noise",
    },
];

/// Every kind, in [`CONTROLLERS`] order.
pub fn kinds() -> impl Iterator<Item = ControllerKind> {
    CONTROLLERS.iter().map(|c| c.kind)
}

/// The entry of `kind`.
pub fn info(kind: ControllerKind) -> &'static ControllerInfo {
    CONTROLLERS
        .iter()
        .find(|c| c.kind == kind)
        .expect("every ControllerKind is registered")
}

/// The entry named `name` (`-` and `_` are interchangeable).
pub fn lookup(name: &str) -> Option<&'static ControllerInfo> {
    let name = name.replace('-', "_");
    CONTROLLERS.iter().find(|c| c.name == name)
}

/// The kind named `name`, or an input error listing the names.
pub fn parse_kind(name: &str) -> Result<ControllerKind> {
    lookup(name).map(|c| c.kind).ok_or_else(|| {
        Error::Input(format!(
            "unknown controller `{}` ({})",
            name.replace('-', "_"),
            names().collect::<Vec<_>>().join(", ")
        ))
    })
}

/// Every controller name, in [`CONTROLLERS`] order.
pub fn names() -> impl Iterator<Item = &'static str> {
    CONTROLLERS.iter().map(|c| c.name)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::ControllerConfig;
    use crate::sampler::{Sampler, TrajectoryBank, UniformSampler};
    use std::sync::Arc;

    #[test]
    fn names_match_the_config_spelling_and_every_kind_is_listed_once() {
        for c in CONTROLLERS {
            // The TOML spelling of the kind is the registry name.
            let toml = format!("kind = \"{}\"", c.name);
            let cfg = ControllerConfig::from_toml(&toml, std::path::Path::new("x")).unwrap();
            assert_eq!(cfg.kind, c.kind);
            assert_eq!(info(c.kind), c);
            assert_eq!(CONTROLLERS.iter().filter(|d| d.kind == c.kind).count(), 1);
        }
        assert_eq!(parse_kind("log-mppi").unwrap(), ControllerKind::LogMppi);
        let e = parse_kind("pid").unwrap_err().to_string();
        assert!(e.contains("pid") && e.contains("cu_log_mppi"), "{e}");
    }

    #[test]
    fn bank_kinds_are_refused_without_a_bank_and_controllers_carry_their_names() {
        let sys = crate::config::resolve("ks-coarse").unwrap();
        let tr = UniformSampler::new(&sys).sample(50, 15, 1).unwrap();
        let bank = Arc::new(TrajectoryBank::new(&tr, &sys).unwrap());
        for c in CONTROLLERS {
            let mut cfg = ControllerConfig::new(c.kind);
            cfg.cu.samples = 50;
            assert_eq!(cfg.build(None).is_err(), c.needs_bank, "{}", c.name);
            assert_eq!(cfg.build(Some(bank.clone())).unwrap().name(), c.name);
        }
    }
}
