//! `path`: following a reference polyline (distance of each state to it) with an optional
//! progress reward along it.

use super::{check_weight, load_polyline, rebase};
use crate::cost::term::{states_after, Term};
use crate::cost::{Cost, Eval, Polyline, TrajView};
use crate::error::Result;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// TOML of a `path` term: the reference polyline as a CSV `file` of `x,y` rows (relative to
/// the config file when loaded through [`crate::cost::CostConfig::load`]) or as inline
/// `points = [[x, y], ...]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PathTermConfig {
    /// CSV file of the reference polyline.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub file: Option<PathBuf>,
    /// Inline reference polyline (instead of `file`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub points: Option<Vec<[f64; 2]>>,
    /// Weight of the distance (m) of each scored state to the polyline.
    pub weight: f64,
    /// Weight of the remaining length (m) along the polyline from the last scored state's
    /// projection to its end: a progress reward that keeps every cost >= 0. 0 = off.
    pub progress_weight: f64,
    /// Also score state 0 (the current pose).
    pub include_initial: bool,
}

impl Default for PathTermConfig {
    fn default() -> Self {
        Self {
            file: None,
            points: None,
            weight: 1.0,
            progress_weight: 0.0,
            include_initial: false,
        }
    }
}

impl PathTermConfig {
    /// Check the weights (the polyline is checked when loaded); `field` prefixes the names.
    pub fn validate(&self, field: &str) -> Result<()> {
        check_weight(field, "weight", self.weight)?;
        check_weight(field, "progress_weight", self.progress_weight)
    }

    /// Load and validate the polyline.
    pub fn polyline(&self, field: &str) -> Result<Polyline> {
        load_polyline(field, &self.file, &self.points)
    }

    /// Resolve a relative `file` against `base`.
    pub fn rebase(&mut self, base: &Path) {
        rebase(&mut self.file, base);
    }
}

/// The path term: `weight * sum_t dist(x_t, P) + progress_weight * (length(P) - s(x_last))`,
/// with `s` the arc length of the nearest point of `P` and `x_last` the last scored state.
/// No event; after a collision at `c` it freezes like the goal term (later states repeat the
/// distance of state `c`, and `x_last` is state `c`). Each query is linear in the number of
/// segments.
#[derive(Debug, Clone)]
pub struct PathTerm {
    line: Arc<Polyline>,
    weight: f32,
    progress: f32,
    start: usize,
}

impl PathTerm {
    /// The term following `line`; errors on invalid config.
    pub fn new(line: Arc<Polyline>, cfg: &PathTermConfig) -> Result<Self> {
        cfg.validate("path")?;
        Ok(Self {
            line,
            weight: cfg.weight as f32,
            progress: cfg.progress_weight as f32,
            start: usize::from(!cfg.include_initial),
        })
    }

    /// The reference polyline.
    pub fn polyline(&self) -> &Polyline {
        &self.line
    }
}

impl Term for PathTerm {
    fn name(&self) -> &'static str {
        "path"
    }

    fn score(&self, t: &TrajView<'_>, collision: Option<usize>) -> f32 {
        let n = t.len();
        let end = collision.map_or(n, |c| c + 1).min(n);
        if self.start >= end {
            return 0.0;
        }
        let mut sum = 0.0f32;
        if self.weight > 0.0 {
            for k in self.start..end {
                sum += self.line.distance(t.x[k], t.y[k]);
            }
        }
        let last = end - 1;
        let (d_last, s_last) = self.line.project(t.x[last], t.y[last]);
        if let Some(c) = collision {
            sum += states_after(n, c, self.start) * d_last;
        }
        let remaining = (self.line.length() - s_last).max(0.0);
        self.weight * sum + self.progress * remaining
    }
}

impl Cost for PathTerm {
    fn evaluate(&self, t: &TrajView<'_>) -> Eval {
        self.evaluate_alone(t)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cost::terms::test_util::Traj;

    fn term(weight: f64, progress: f64) -> PathTerm {
        let cfg = PathTermConfig {
            points: Some(vec![[0.0, 1.0], [4.0, 1.0], [4.0, 3.0]]),
            weight,
            progress_weight: progress,
            ..PathTermConfig::default()
        };
        PathTerm::new(Arc::new(cfg.polyline("path").unwrap()), &cfg).unwrap()
    }

    #[test]
    fn distance_to_a_known_polyline() {
        // States along y = 0 at x = 0, 1, 2, 3: each 1 m below the first segment.
        let tr = Traj::line(4, 1.0, 0.0);
        let e = term(2.0, 0.0).evaluate(&tr.view());
        assert!((e.cost - 2.0 * 3.0).abs() < 1e-5, "{}", e.cost);
        assert!(!e.collided);
        // Progress only: the last state projects to s = 3 of the 6 m polyline.
        let e = term(0.0, 0.5).evaluate(&tr.view());
        assert!((e.cost - 0.5 * 3.0).abs() < 1e-5, "{}", e.cost);
        // Beyond the corner, next to the second segment at (5, 2): distance 1, s = 5.
        let tr = Traj::new(&[(0.0, 0.0, 0.0), (5.0, 2.0, 0.0)]);
        let e = term(1.0, 1.0).evaluate(&tr.view());
        assert!((e.cost - (1.0 + 1.0)).abs() < 1e-5, "{}", e.cost);
    }

    #[test]
    fn freezes_after_a_collision() {
        let tr = Traj::line(5, 1.0, 0.0);
        let t = term(1.0, 1.0);
        // Collision at state 2: states 1, 2 (distance 1 each) + 2 frozen states; s = 2.
        let c = t.score(&tr.view(), Some(2));
        assert!((c - (4.0 + 4.0)).abs() < 1e-5, "{c}");
    }

    #[test]
    fn needs_exactly_one_polyline_source() {
        let cfg = PathTermConfig::default();
        let e = cfg.polyline("cost[2]").unwrap_err();
        assert!(e.to_string().contains("cost[2]"), "{e}");
        let both = PathTermConfig {
            file: Some("a.csv".into()),
            points: Some(vec![[0.0, 0.0], [1.0, 0.0]]),
            ..PathTermConfig::default()
        };
        assert!(both.polyline("p").is_err());
        let mut rel = PathTermConfig {
            file: Some("ref.csv".into()),
            ..PathTermConfig::default()
        };
        rel.rebase(Path::new("/cfg"));
        assert_eq!(rel.file.as_deref(), Some(Path::new("/cfg/ref.csv")));
        let e = rel.polyline("p").unwrap_err();
        assert!(e.to_string().contains("/cfg/ref.csv"), "{e}");
    }
}
