//! `footprint`: the vehicle's rectangle as a few circles along the body, scored against the
//! costmap's signed distance field.

use super::{check_length, check_weight};
use crate::cost::term::{stage_sum, Event, Term};
use crate::cost::{Cost, Eval, TrajView};
use crate::error::{Error, Result};
use crate::world::Costmap;
use serde::{Deserialize, Serialize};

/// Most circles a footprint may be covered with.
pub const MAX_FOOTPRINT_CIRCLES: usize = 16;

/// TOML of a `footprint` term. The default rectangle is the simulator's car
/// ([`crate::sim::Footprint`]: 0.57 m x 0.30 m centred on the reference point).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FootprintTermConfig {
    /// Weight of the per-state cost (in [0, 1]).
    pub weight: f64,
    /// Cost (times `weight`) of every state after the first collision.
    pub collision_cost: f64,
    /// Length along the heading (m).
    pub length: f64,
    /// Width (m).
    pub width: f64,
    /// Forward offset of the rectangle's centre from the reference point (m).
    pub center_offset: f64,
    /// Number of circles covering the rectangle (1..=16), evenly spaced along its length.
    pub circles: usize,
    /// Extra radius (m) added to every circle, as Nav2's `footprint_padding`: a margin for
    /// the costmap's cell-centre distances (up to half a cell diagonal off) and for motion
    /// between the sampled states.
    pub padding: f64,
    /// Clearance (m, between a circle and the nearest obstacle) beyond which a state costs 0.
    pub clearance: f64,
    /// Exponential decay rate of the cost with clearance (1/m).
    pub cost_scaling: f64,
    /// Cost at zero clearance just outside a collision (< 1).
    pub max_inflated: f64,
    /// Also score state 0 (the current pose).
    pub include_initial: bool,
}

impl Default for FootprintTermConfig {
    fn default() -> Self {
        Self {
            weight: 100.0,
            collision_cost: 1000.0,
            length: 0.57,
            width: 0.30,
            center_offset: 0.0,
            circles: 3,
            padding: 0.0,
            clearance: 0.3,
            cost_scaling: 2.0,
            max_inflated: 0.99,
            include_initial: false,
        }
    }
}

impl FootprintTermConfig {
    /// The defaults with a `length` x `width` rectangle whose centre lies `center_offset`
    /// ahead of the reference point (the simulator's `Footprint` fields).
    pub fn for_rectangle(length: f64, width: f64, center_offset: f64) -> Self {
        Self {
            length,
            width,
            center_offset,
            ..Self::default()
        }
    }

    /// Check every field; `field` prefixes the names in errors.
    pub fn validate(&self, field: &str) -> Result<()> {
        check_weight(field, "weight", self.weight)?;
        check_weight(field, "collision_cost", self.collision_cost)?;
        check_weight(field, "cost_scaling", self.cost_scaling)?;
        check_length(field, "clearance", self.clearance)?;
        if !(self.padding.is_finite() && (0.0..=1.0).contains(&self.padding)) {
            return Err(Error::config(
                format!("{field}.padding"),
                format!("must be in [0, 1] m (got {})", self.padding),
            ));
        }
        for (name, v) in [("length", self.length), ("width", self.width)] {
            if !(v.is_finite() && v > 0.0 && v <= 20.0) {
                return Err(Error::config(
                    format!("{field}.{name}"),
                    format!("must be in (0, 20] m (got {v})"),
                ));
            }
        }
        if !(self.center_offset.is_finite() && self.center_offset.abs() <= 20.0) {
            return Err(Error::config(
                format!("{field}.center_offset"),
                "must be finite and within +-20 m",
            ));
        }
        if !(1..=MAX_FOOTPRINT_CIRCLES).contains(&self.circles) {
            return Err(Error::config(
                format!("{field}.circles"),
                format!("must be in 1..={MAX_FOOTPRINT_CIRCLES}"),
            ));
        }
        if !(0.0..1.0).contains(&self.max_inflated) {
            return Err(Error::config(
                format!("{field}.max_inflated"),
                "must be in [0, 1)",
            ));
        }
        Ok(())
    }
}

/// The footprint term. The rectangle is split into `circles` equal slices along its length,
/// each covered by the circle through its corners (centre on the centreline, radius
/// `hypot(length / (2 n), width / 2) + padding`, so the union holds the rectangle). A state's
/// clearance
/// is `min_i (sdf(centre_i) - radius)` with the costmap's cell signed distance
/// ([`Costmap::sdf_at`]); it collides when the clearance is <= 0 (cost 1), and otherwise costs
/// `max_inflated * exp(-cost_scaling * clearance)` while the clearance is below `clearance`,
/// 0 beyond. Total: `weight * (sum of state costs, collision_cost after a collision)`. Event:
/// a collision at the first colliding state.
#[derive(Debug, Clone, Copy)]
pub struct FootprintTerm<'a> {
    costmap: &'a Costmap,
    offsets: [f32; MAX_FOOTPRINT_CIRCLES],
    n: usize,
    radius: f32,
    weight: f32,
    collision_cost: f32,
    clearance: f32,
    scaling: f32,
    max_inflated: f32,
    start: usize,
}

impl<'a> FootprintTerm<'a> {
    /// The term on `costmap`; errors on invalid config.
    pub fn new(costmap: &'a Costmap, cfg: &FootprintTermConfig) -> Result<Self> {
        cfg.validate("footprint")?;
        let n = cfg.circles;
        let slice = cfg.length / n as f64;
        let mut offsets = [0.0f32; MAX_FOOTPRINT_CIRCLES];
        for (i, o) in offsets.iter_mut().enumerate().take(n) {
            *o = (cfg.center_offset - cfg.length / 2.0 + (i as f64 + 0.5) * slice) as f32;
        }
        Ok(Self {
            costmap,
            offsets,
            n,
            radius: ((slice / 2.0).hypot(cfg.width / 2.0) + cfg.padding) as f32,
            weight: cfg.weight as f32,
            collision_cost: cfg.collision_cost as f32,
            clearance: cfg.clearance as f32,
            scaling: cfg.cost_scaling as f32,
            max_inflated: cfg.max_inflated as f32,
            start: usize::from(!cfg.include_initial),
        })
    }

    /// The circles as (forward offset from the reference point, radius), in metres.
    pub fn circles(&self) -> impl Iterator<Item = (f32, f32)> + '_ {
        self.offsets[..self.n].iter().map(|&o| (o, self.radius))
    }

    /// Clearance (m) of the footprint at pose `(x, y)` with heading `(c, s)` = (cos, sin).
    #[inline]
    pub fn clearance(&self, x: f32, y: f32, c: f32, s: f32) -> f32 {
        let mut d = f32::INFINITY;
        for &o in &self.offsets[..self.n] {
            d = d.min(self.costmap.sdf_at(x + o * c, y + o * s));
        }
        d - self.radius
    }

    /// Cost in [0, 1] of a state with clearance `d` (1 = collision).
    #[inline]
    pub fn stage_cost(&self, d: f32) -> f32 {
        if d <= 0.0 {
            1.0
        } else if d < self.clearance {
            self.max_inflated * (-self.scaling * d).exp()
        } else {
            0.0
        }
    }
}

impl Term for FootprintTerm<'_> {
    fn name(&self) -> &'static str {
        "footprint"
    }

    fn event(&self, t: &TrajView<'_>) -> Option<Event> {
        (self.start..t.len())
            .find(|&k| self.clearance(t.x[k], t.y[k], t.cos[k], t.sin[k]) <= 0.0)
            .map(Event::Collision)
    }

    fn score(&self, t: &TrajView<'_>, collision: Option<usize>) -> f32 {
        self.weight
            * stage_sum(t.len(), self.start, collision, self.collision_cost, |k| {
                self.stage_cost(self.clearance(t.x[k], t.y[k], t.cos[k], t.sin[k]))
            })
    }
}

impl Cost for FootprintTerm<'_> {
    fn evaluate(&self, t: &TrajView<'_>) -> Eval {
        self.evaluate_alone(t)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cost::terms::test_util::Traj;
    use crate::world::{Circle, InflationParams};

    fn map(circles: &[Circle], outside: f64) -> Costmap {
        let inf = InflationParams {
            robot_radius: 0.0,
            inflation_radius: 0.0,
            outside_cost: outside,
            ..InflationParams::default()
        };
        Costmap::from_circles(circles, -2.0, -2.0, 0.01, 400, 400, &inf).unwrap()
    }

    #[test]
    fn circles_cover_the_rectangle() {
        let cm = map(&[], 0.0);
        let term = FootprintTerm::new(&cm, &FootprintTermConfig::default()).unwrap();
        // The simulator's default footprint: 0.57 x 0.30 m centred on the reference point.
        assert_eq!(
            FootprintTermConfig::for_rectangle(0.57, 0.30, 0.0),
            FootprintTermConfig::default()
        );
        let c: Vec<_> = term.circles().collect();
        assert_eq!(c.len(), 3);
        assert!((c[0].0 + 0.19).abs() < 1e-6 && c[1].0.abs() < 1e-6);
        assert!((c[2].0 - 0.19).abs() < 1e-6);
        assert!((c[0].1 - 0.095f32.hypot(0.15)).abs() < 1e-6);
        // Free map: clearance infinite, cost 0.
        let tr = Traj::line(5, 0.1, 0.0);
        assert_eq!(term.evaluate(&tr.view()), Eval::default());
    }

    #[test]
    fn front_circle_hits_an_obstacle_the_centre_point_misses() {
        // A small post 0.30 m ahead of the reference point: 0.28 m from the centre point
        // (free for a point robot), but inside the front circle (centre 0.19, radius 0.178).
        let post = Circle {
            x: 0.3,
            y: 0.0,
            r: 0.02,
        };
        let cm = map(&[post], 0.0);
        assert!(!cm.collides(0.0, 0.0));
        let sdf = cm.sdf_at(0.19, 0.0) as f64;
        assert_eq!(Some(sdf), cm.distance_at(0.19, 0.0));
        assert!((sdf - 0.09).abs() < 0.01, "{sdf}");
        let term = FootprintTerm::new(&cm, &FootprintTermConfig::default()).unwrap();
        let d = term.clearance(0.0, 0.0, 1.0, 0.0);
        assert!(
            (d - (0.11 - 0.02 - 0.095f32.hypot(0.15))).abs() < 0.01,
            "{d}"
        );
        // Trajectory: start far behind, then reach the pose at state 2.
        let tr = Traj::new(&[
            (-1.0, 0.0, 0.0),
            (-0.5, 0.0, 0.0),
            (0.0, 0.0, 0.0),
            (0.0, 0.0, 0.0),
        ]);
        assert_eq!(term.event(&tr.view()), Some(Event::Collision(2)));
        let e = term.evaluate(&tr.view());
        assert!(e.collided);
        // State 1: clearance 0.61 - 0.178 >= 0.3: free; state 2 costs 1; state 3 pays 1000.
        let d1 = term.clearance(-0.5, 0.0, 1.0, 0.0);
        assert!(d1 > 0.3, "{d1}");
        assert!((e.cost - 100.0 * (1.0 + 1000.0)).abs() < 1e-2, "{}", e.cost);
        // Turned 90 degrees the middle circle clears the post by about 0.28 - 0.178: inflated.
        let d = term.clearance(0.0, 0.0, 0.0, 1.0);
        assert!(d > 0.0 && d < 0.3, "{d}");
        let want = 0.99 * (-2.0 * d).exp();
        assert!((term.stage_cost(d) - want).abs() < 1e-6);
    }

    #[test]
    fn padding_grows_the_circles() {
        let post = Circle {
            x: 0.45,
            y: 0.0,
            r: 0.02,
        };
        let cm = map(&[post], 0.0);
        let plain = FootprintTerm::new(&cm, &FootprintTermConfig::default()).unwrap();
        let cfg = FootprintTermConfig {
            padding: 0.05,
            ..FootprintTermConfig::default()
        };
        let padded = FootprintTerm::new(&cm, &cfg).unwrap();
        let (r0, r1) = (
            plain.circles().next().unwrap().1,
            padded.circles().next().unwrap().1,
        );
        assert!((r1 - r0 - 0.05).abs() < 1e-6);
        // The post is 0.26 m ahead of the front circle's centre (0.19): clear by about
        // 0.26 - 0.02 - 0.178 = 0.062 m unpadded, 0.012 m padded.
        let d0 = plain.clearance(0.0, 0.0, 1.0, 0.0);
        let d1 = padded.clearance(0.0, 0.0, 1.0, 0.0);
        assert!(
            (d0 - d1 - 0.05).abs() < 1e-6 && d1 > 0.0 && d1 < 0.03,
            "{d0} {d1}"
        );
        assert!(padded.stage_cost(d1) > plain.stage_cost(d0));
        let bad = FootprintTermConfig {
            padding: -0.1,
            ..cfg
        };
        let e = FootprintTerm::new(&cm, &bad).unwrap_err();
        assert!(e.to_string().contains("footprint.padding"), "{e}");
    }

    #[test]
    fn off_map_follows_the_outside_cost() {
        let lethal = map(&[], 1.0);
        let term = FootprintTerm::new(&lethal, &FootprintTermConfig::default()).unwrap();
        assert_eq!(term.clearance(5.0, 5.0, 1.0, 0.0), f32::NEG_INFINITY);
        let free = map(&[], 0.0);
        let term = FootprintTerm::new(&free, &FootprintTermConfig::default()).unwrap();
        assert_eq!(term.clearance(5.0, 5.0, 1.0, 0.0), f32::INFINITY);
    }

    #[test]
    fn config_errors() {
        let cm = map(&[], 0.0);
        for (cfg, field) in [
            (
                FootprintTermConfig {
                    circles: 0,
                    ..Default::default()
                },
                "footprint.circles",
            ),
            (
                FootprintTermConfig {
                    width: -0.1,
                    ..Default::default()
                },
                "footprint.width",
            ),
            (
                FootprintTermConfig {
                    max_inflated: 1.0,
                    ..Default::default()
                },
                "footprint.max_inflated",
            ),
            (
                FootprintTermConfig {
                    weight: f64::NAN,
                    ..Default::default()
                },
                "footprint.weight",
            ),
        ] {
            let e = FootprintTerm::new(&cm, &cfg).unwrap_err();
            assert!(e.to_string().contains(field), "{e}");
        }
    }
}
