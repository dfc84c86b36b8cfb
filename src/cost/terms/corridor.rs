//! `corridor`: a lane band around a centre polyline or a straight line, soft inside a
//! half-width and optionally lethal beyond a hard limit.

use super::{check_length, check_weight, load_polyline, rebase};
use crate::cost::term::{stage_sum, Event, Term};
use crate::cost::{Cost, Eval, Polyline, TrajView};
use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// TOML of a `corridor` term. The centre is exactly one of: a CSV `file` of `x,y` rows,
/// inline `points = [[x, y], ...]`, or a straight line through `origin = [x, y]` with
/// heading `heading_deg`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CorridorTermConfig {
    /// CSV file of the centre polyline.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub file: Option<PathBuf>,
    /// Inline centre polyline.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub points: Option<Vec<[f64; 2]>>,
    /// A point of the straight centre line.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub origin: Option<[f64; 2]>,
    /// Heading of the straight centre line (deg), with `origin`.
    pub heading_deg: f64,
    /// Half-width of the band (m): states closer to the centre cost nothing.
    pub half_width: f64,
    /// Distance from the centre (m, >= half_width) beyond which a state collides; none = no
    /// hard limit.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub hard_limit: Option<f64>,
    /// Weight of the squared excess distance beyond the half-width (1/m^2).
    pub weight: f64,
    /// Cost (times `weight`) of every state after the first collision.
    pub collision_cost: f64,
    /// Also score state 0 (the current pose).
    pub include_initial: bool,
}

impl Default for CorridorTermConfig {
    fn default() -> Self {
        Self {
            file: None,
            points: None,
            origin: None,
            heading_deg: 0.0,
            half_width: 0.5,
            hard_limit: None,
            weight: 10.0,
            collision_cost: 1000.0,
            include_initial: false,
        }
    }
}

impl CorridorTermConfig {
    /// Check every field except the polyline (checked when loaded); `field` prefixes names.
    pub fn validate(&self, field: &str) -> Result<()> {
        check_weight(field, "weight", self.weight)?;
        check_weight(field, "collision_cost", self.collision_cost)?;
        check_length(field, "half_width", self.half_width)?;
        if let Some(h) = self.hard_limit {
            check_length(field, "hard_limit", h)?;
            if h < self.half_width {
                return Err(Error::config(
                    format!("{field}.hard_limit"),
                    "must be >= half_width",
                ));
            }
        }
        if !self.heading_deg.is_finite() {
            return Err(Error::config(
                format!("{field}.heading_deg"),
                "must be finite",
            ));
        }
        if let Some(o) = self.origin {
            if !o
                .iter()
                .all(|v| v.is_finite() && v.abs() <= crate::cost::MAX_COORDINATE)
            {
                return Err(Error::config(
                    format!("{field}.origin"),
                    "must be finite and within the coordinate limit",
                ));
            }
        }
        Ok(())
    }

    /// The centre: the straight line, or the loaded and validated polyline.
    pub fn centre(&self, field: &str) -> Result<CorridorCentre> {
        match (self.origin, &self.file, &self.points) {
            (Some(o), None, None) => {
                let (s, c) = self.heading_deg.to_radians().sin_cos();
                Ok(CorridorCentre::Line {
                    x: o[0] as f32,
                    y: o[1] as f32,
                    cos: c as f32,
                    sin: s as f32,
                })
            }
            (None, f, p) if f.is_some() || p.is_some() => Ok(CorridorCentre::Polyline(Arc::new(
                load_polyline(field, f, p)?,
            ))),
            _ => Err(Error::config(
                field,
                "give exactly one of `file`, `points` or `origin` (with `heading_deg`)",
            )),
        }
    }

    /// Resolve a relative `file` against `base`.
    pub fn rebase(&mut self, base: &Path) {
        rebase(&mut self.file, base);
    }
}

/// The centre of a corridor.
#[derive(Debug, Clone, PartialEq)]
pub enum CorridorCentre {
    /// The infinite straight line through `(x, y)` with direction `(cos, sin)`.
    Line {
        /// x of a point on the line (m).
        x: f32,
        /// y of a point on the line (m).
        y: f32,
        /// cos of the line's heading.
        cos: f32,
        /// sin of the line's heading.
        sin: f32,
    },
    /// A polyline (distance to its nearest point).
    Polyline(Arc<Polyline>),
}

impl CorridorCentre {
    /// Distance (m) of `(x, y)` from the centre.
    #[inline]
    pub fn distance(&self, px: f32, py: f32) -> f32 {
        match self {
            CorridorCentre::Line { x, y, cos, sin } => ((py - y) * cos - (px - x) * sin).abs(),
            CorridorCentre::Polyline(p) => p.distance(px, py),
        }
    }
}

/// The corridor term: `weight * sum_t max(0, d_t - half_width)^2` with `d_t` the distance of
/// state t from the centre. With a hard limit, event: a collision at the first state with
/// `d_t > hard_limit`, and every later state pays `collision_cost` (times `weight`).
#[derive(Debug, Clone)]
pub struct CorridorTerm {
    centre: CorridorCentre,
    half_width: f32,
    hard: f32,
    weight: f32,
    collision_cost: f32,
    start: usize,
}

impl CorridorTerm {
    /// The term around `centre`; errors on invalid config.
    pub fn new(centre: CorridorCentre, cfg: &CorridorTermConfig) -> Result<Self> {
        cfg.validate("corridor")?;
        Ok(Self {
            centre,
            half_width: cfg.half_width as f32,
            hard: cfg.hard_limit.map_or(f32::INFINITY, |h| h as f32),
            weight: cfg.weight as f32,
            collision_cost: cfg.collision_cost as f32,
            start: usize::from(!cfg.include_initial),
        })
    }

    /// The centre.
    pub fn centre(&self) -> &CorridorCentre {
        &self.centre
    }
}

impl Term for CorridorTerm {
    fn name(&self) -> &'static str {
        "corridor"
    }

    fn event(&self, t: &TrajView<'_>) -> Option<Event> {
        if self.hard.is_infinite() {
            return None;
        }
        (self.start..t.len())
            .find(|&k| self.centre.distance(t.x[k], t.y[k]) > self.hard)
            .map(Event::Collision)
    }

    fn score(&self, t: &TrajView<'_>, collision: Option<usize>) -> f32 {
        self.weight
            * stage_sum(t.len(), self.start, collision, self.collision_cost, |k| {
                let e = (self.centre.distance(t.x[k], t.y[k]) - self.half_width).max(0.0);
                e * e
            })
    }
}

impl Cost for CorridorTerm {
    fn evaluate(&self, t: &TrajView<'_>) -> Eval {
        self.evaluate_alone(t)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cost::terms::test_util::Traj;

    fn line(half: f64, hard: Option<f64>) -> CorridorTerm {
        // The line y = x (heading 45 deg) through (1, 1).
        let cfg = CorridorTermConfig {
            origin: Some([1.0, 1.0]),
            heading_deg: 45.0,
            half_width: half,
            hard_limit: hard,
            weight: 2.0,
            collision_cost: 50.0,
            ..CorridorTermConfig::default()
        };
        CorridorTerm::new(cfg.centre("c").unwrap(), &cfg).unwrap()
    }

    #[test]
    fn band_boundaries_of_a_straight_line() {
        let t = line(0.5, None);
        let h = std::f32::consts::FRAC_1_SQRT_2;
        assert!((t.centre().distance(0.0, 1.0) - h).abs() < 1e-6);
        // Inside (0.3), on the boundary (0.5), outside (0.9) of the band along the normal.
        let n = (-h, h);
        let at = |d: f32| (2.0 + d * n.0, 2.0 + d * n.1, 0.0);
        let tr = Traj::new(&[(9.0, -9.0, 0.0), at(0.3), at(-0.5), at(0.9), at(-1.5)]);
        let e = t.evaluate(&tr.view());
        let want = 2.0 * (0.4f32 * 0.4 + 1.0);
        assert!(!e.collided);
        assert!((e.cost - want).abs() < 1e-4, "{} vs {want}", e.cost);
        // A hard limit at 1.0: the last state collides (no later state to pay for).
        let t = line(0.5, Some(1.0));
        assert_eq!(t.event(&tr.view()), Some(Event::Collision(4)));
        let e = t.evaluate(&tr.view());
        assert!(e.collided && (e.cost - want).abs() < 1e-4);
        // Hard limit 0.8: state 3 collides, state 4 pays the collision cost.
        let t = line(0.5, Some(0.8));
        let e = t.evaluate(&tr.view());
        assert!(e.collided);
        assert!((e.cost - 2.0 * (0.16 + 50.0)).abs() < 1e-3, "{}", e.cost);
    }

    #[test]
    fn polyline_centre_and_config_errors() {
        let cfg = CorridorTermConfig {
            points: Some(vec![[0.0, 0.0], [10.0, 0.0]]),
            half_width: 1.0,
            weight: 1.0,
            ..CorridorTermConfig::default()
        };
        let t = CorridorTerm::new(cfg.centre("c").unwrap(), &cfg).unwrap();
        let tr = Traj::new(&[(0.0, 0.0, 0.0), (1.0, 3.0, 0.0), (12.0, 0.0, 0.0)]);
        assert!((t.evaluate(&tr.view()).cost - (4.0 + 1.0)).abs() < 1e-5);
        let none = CorridorTermConfig::default();
        assert!(none
            .centre("cost[0]")
            .unwrap_err()
            .to_string()
            .contains("cost[0]"));
        let both = CorridorTermConfig {
            origin: Some([0.0, 0.0]),
            ..cfg.clone()
        };
        assert!(both.centre("c").is_err());
        let bad = CorridorTermConfig {
            hard_limit: Some(0.5),
            ..cfg.clone()
        };
        let e = bad.validate("c").unwrap_err();
        assert!(e.to_string().contains("c.hard_limit"), "{e}");
        let bad = CorridorTermConfig {
            half_width: f64::NAN,
            ..cfg
        };
        assert!(bad
            .validate("c")
            .unwrap_err()
            .to_string()
            .contains("c.half_width"));
    }
}
