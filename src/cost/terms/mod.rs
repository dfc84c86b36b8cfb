//! The terms a [`super::CostStack`] is made of, one file each, with their TOML configs.
//!
//! | kind         | term                 | event     |
//! |--------------|----------------------|-----------|
//! | `paper`      | [`PaperTerm`]        | stop / collision (J's own rules) |
//! | `goal`       | [`GoalTerm`]         | stop      |
//! | `obstacle`   | [`ObstacleTerm`]     | collision |
//! | `footprint`  | [`FootprintTerm`]    | collision |
//! | `path`       | [`PathTerm`]         | none      |
//! | `effort`     | [`EffortTerm`]       | none      |
//! | `smoothness` | [`SmoothnessTerm`]   | none      |
//! | `corridor`   | [`CorridorTerm`]     | collision (with a hard limit) |

mod control;
mod corridor;
mod footprint;
mod goal;
mod obstacle;
mod paper;
mod reference;

pub use control::{ControlTermConfig, EffortTerm, SmoothnessTerm, MAX_CONTROL_DIMS};
pub use corridor::{CorridorCentre, CorridorTerm, CorridorTermConfig};
pub use footprint::{FootprintTerm, FootprintTermConfig, MAX_FOOTPRINT_CIRCLES};
pub use goal::{GoalTerm, GoalTermConfig};
pub use obstacle::{ObstacleTerm, ObstacleTermConfig};
pub use paper::PaperTerm;
pub use reference::{PathTerm, PathTermConfig};

use super::Polyline;
use crate::error::{Error, Result};
use std::path::{Path, PathBuf};

/// Largest weight or cost accepted by the terms' configs (keeps f32 sums finite).
pub const MAX_WEIGHT: f64 = 1.0e12;

/// Whether `v` is a valid weight: finite, >= 0 and at most [`MAX_WEIGHT`].
pub(crate) fn weight_ok(v: f64) -> bool {
    v.is_finite() && (0.0..=MAX_WEIGHT).contains(&v)
}

/// Check field `prefix.name` is a valid weight (see [`weight_ok`]).
pub(crate) fn check_weight(prefix: &str, name: &str, v: f64) -> Result<()> {
    if weight_ok(v) {
        Ok(())
    } else {
        Err(Error::config(
            format!("{prefix}.{name}"),
            format!("must be finite, >= 0 and <= {MAX_WEIGHT:e} (got {v})"),
        ))
    }
}

/// Check field `prefix.name` is a length in metres: finite, >= 0 and at most 1000 m.
pub(crate) fn check_length(prefix: &str, name: &str, v: f64) -> Result<()> {
    if v.is_finite() && (0.0..=1000.0).contains(&v) {
        Ok(())
    } else {
        Err(Error::config(
            format!("{prefix}.{name}"),
            format!("must be a finite length in [0, 1000] m (got {v})"),
        ))
    }
}

/// A polyline given either as a CSV `file` or inline `points` (exactly one of them).
pub(crate) fn load_polyline(
    field: &str,
    file: &Option<PathBuf>,
    points: &Option<Vec<[f64; 2]>>,
) -> Result<Polyline> {
    match (file, points) {
        (Some(f), None) => Polyline::load(f),
        (None, Some(p)) => Polyline::new(p, &format!("{field}.points")),
        _ => Err(Error::config(
            field,
            "give exactly one of `file` (an x,y CSV) or `points`",
        )),
    }
}

/// Make a relative `file` relative to `base` instead of the working directory.
pub(crate) fn rebase(file: &mut Option<PathBuf>, base: &Path) {
    if let Some(f) = file {
        if f.is_relative() {
            *f = base.join(&*f);
        }
    }
}

#[cfg(test)]
pub(crate) mod test_util {
    use crate::cost::TrajView;

    /// A trajectory's SoA storage, owned.
    pub struct Traj {
        pub x: Vec<f32>,
        pub y: Vec<f32>,
        pub th: Vec<f32>,
        pub c: Vec<f32>,
        pub s: Vec<f32>,
        pub u: Vec<f32>,
        pub dims: usize,
    }

    impl Traj {
        /// From (x, y, heading) states, no controls.
        pub fn new(states: &[(f32, f32, f32)]) -> Self {
            Self {
                x: states.iter().map(|p| p.0).collect(),
                y: states.iter().map(|p| p.1).collect(),
                th: states.iter().map(|p| p.2).collect(),
                c: states.iter().map(|p| p.2.cos()).collect(),
                s: states.iter().map(|p| p.2.sin()).collect(),
                u: Vec::new(),
                dims: 1,
            }
        }

        /// `n` states along y = `y0` from x = 0, step `dx`, heading 0.
        pub fn line(n: usize, dx: f32, y0: f32) -> Self {
            let pts: Vec<_> = (0..n).map(|k| (k as f32 * dx, y0, 0.0)).collect();
            Self::new(&pts)
        }

        /// Attach controls.
        pub fn controls(mut self, u: Vec<f32>, dims: usize) -> Self {
            self.u = u;
            self.dims = dims;
            self
        }

        /// The view.
        pub fn view(&self) -> TrajView<'_> {
            TrajView::states(&self.x, &self.y, &self.th, &self.c, &self.s)
                .with_controls(&self.u, self.dims)
        }
    }
}
