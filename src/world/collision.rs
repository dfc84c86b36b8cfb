//! Exact collision test of an oriented rectangle (a car footprint) against an occupancy grid.
//!
//! The test is exact up to floating point, by separating axes: every occupied cell whose square
//! meets the rectangle's bounding box is tested on the four candidate axes (the grid's x and y,
//! the rectangle's heading and its normal). Two convex polygons overlap iff no axis separates
//! them, so no cell is missed however thin the overlap, and none is reported that only lies
//! near the rectangle. Touching (an overlap of zero area) does not count as a hit.

use super::{Circle, OccupancyGrid};
use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};

/// A rectangle around a pose's reference point, in the pose's frame: it spans `[-rear, front]`
/// along the heading and `[-half_width, half_width]` across it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RectFootprint {
    /// Extent ahead of the reference point (m).
    pub front: f64,
    /// Extent behind the reference point (m).
    pub rear: f64,
    /// Half the width (m).
    pub half_width: f64,
}

impl RectFootprint {
    /// The rectangle of a `length` x `width` footprint whose centre lies `center_offset` ahead
    /// of the reference point (the fields of `sim::Footprint`).
    pub fn from_center(length: f64, width: f64, center_offset: f64) -> Self {
        Self {
            front: center_offset + length / 2.0,
            rear: length / 2.0 - center_offset,
            half_width: width / 2.0,
        }
    }

    /// Error unless the extents are finite and describe a rectangle (`front + rear >= 0`,
    /// `half_width >= 0`).
    pub fn validate(&self) -> Result<()> {
        let finite = self.front.is_finite() && self.rear.is_finite() && self.half_width.is_finite();
        if !(finite && self.front + self.rear >= 0.0 && self.half_width >= 0.0) {
            return Err(Error::Input(format!(
                "footprint rectangle {self:?} must be finite, with front + rear >= 0 and \
                 half_width >= 0"
            )));
        }
        Ok(())
    }

    /// Whether the rectangle at `pose` (x, y, heading) overlaps circle `c` (touching is no
    /// hit).
    pub fn hits_circle(&self, pose: &[f64; 3], c: &Circle) -> bool {
        let (s, co) = pose[2].sin_cos();
        let (dx, dy) = (c.x - pose[0], c.y - pose[1]);
        let u = co * dx + s * dy;
        let v = -s * dx + co * dy;
        let qu = u.clamp(-self.rear, self.front.max(-self.rear));
        let qv = v.clamp(-self.half_width, self.half_width.max(-self.half_width));
        (u - qu).powi(2) + (v - qv).powi(2) < c.r * c.r
    }

    /// The four corners in the world frame at `pose` (x, y, heading).
    pub fn corners(&self, pose: &[f64; 3]) -> [(f64, f64); 4] {
        let (s, c) = pose[2].sin_cos();
        let at = |a: f64, b: f64| (pose[0] + a * c - b * s, pose[1] + a * s + b * c);
        let hw = self.half_width;
        [
            at(self.front, hw),
            at(-self.rear, hw),
            at(-self.rear, -hw),
            at(self.front, -hw),
        ]
    }
}

impl OccupancyGrid {
    /// Whether `rect` at `pose` (x, y, heading) overlaps an occupied cell, with space beyond
    /// the grid's edges counting as occupied iff `outside_occupied`. A non-finite pose counts
    /// as a hit (it cannot be placed anywhere safe).
    ///
    /// Exact (separating axes, see the module docs); the work is one test per occupied cell in
    /// the rectangle's bounding box, no allocation.
    pub fn rect_hits(&self, pose: &[f64; 3], rect: &RectFootprint, outside_occupied: bool) -> bool {
        if !pose.iter().all(|v| v.is_finite()) {
            return true;
        }
        let corners = rect.corners(pose);
        let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
        for &(x, y) in &corners {
            x0 = x0.min(x);
            y0 = y0.min(y);
            x1 = x1.max(x);
            y1 = y1.max(y);
        }
        let res = self.resolution;
        // Bounding box in (fractional) cell coordinates.
        let (fx0, fx1) = ((x0 - self.origin_x) / res, (x1 - self.origin_x) / res);
        let (fy0, fy1) = ((y0 - self.origin_y) / res, (y1 - self.origin_y) / res);
        let (w, h) = (self.width as f64, self.height as f64);
        // The rectangle is convex, so it leaves the map iff its bounding box does.
        if outside_occupied && (fx0 < 0.0 || fy0 < 0.0 || fx1 > w || fy1 > h) {
            return true;
        }
        if fx1 <= 0.0 || fy1 <= 0.0 || fx0 >= w || fy0 >= h {
            return false;
        }
        // Cells [i, i + 1) that meet the open interval (fx0, fx1); clamped, so casts are safe.
        let i0 = fx0.floor().max(0.0) as usize;
        let i1 = (fx1.ceil().min(w) as usize).max(i0);
        let j0 = fy0.floor().max(0.0) as usize;
        let j1 = (fy1.ceil().min(h) as usize).max(j0);
        let (s, c) = pose[2].sin_cos();
        let half = res / 2.0;
        // Half extent of a cell's projection on the heading axis and on its normal.
        let r_u = half * (c.abs() + s.abs());
        let (u_lo, u_hi) = (-rect.rear, rect.front);
        let (v_lo, v_hi) = (-rect.half_width, rect.half_width);
        for j in j0..j1 {
            let row = &self.occupied[j * self.width..(j + 1) * self.width];
            let cy = self.origin_y + (j as f64 + 0.5) * res;
            if cy + half <= y0 || cy - half >= y1 {
                continue;
            }
            for (i, _) in row.iter().enumerate().take(i1).skip(i0).filter(|(_, &o)| o) {
                let cx = self.origin_x + (i as f64 + 0.5) * res;
                if cx + half <= x0 || cx - half >= x1 {
                    continue;
                }
                // Cell centre in the rectangle's frame; a square projects to the same half
                // extent on both rectangle axes.
                let (dx, dy) = (cx - pose[0], cy - pose[1]);
                let u = c * dx + s * dy;
                let v = -s * dx + c * dy;
                if u + r_u <= u_lo || u - r_u >= u_hi || v + r_u <= v_lo || v - r_u >= v_hi {
                    continue;
                }
                return true;
            }
        }
        false
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn grid_from(cells: &[bool], w: usize, h: usize, res: f64) -> OccupancyGrid {
        OccupancyGrid {
            origin_x: -0.3,
            origin_y: -0.2,
            resolution: res,
            width: w,
            height: h,
            occupied: cells.to_vec(),
        }
    }

    #[test]
    fn single_cell_axis_aligned_and_rotated() {
        // One occupied cell [0.5, 0.6] x [0.0, 0.1] in a 0.1 m grid from the origin.
        let mut g = OccupancyGrid::free(0.0, 0.0, 0.1, 10, 10);
        g.occupied[5] = true;
        let r = RectFootprint::from_center(0.4, 0.2, 0.0);
        assert_eq!((r.front, r.rear, r.half_width), (0.2, 0.2, 0.1));
        assert!(
            g.rect_hits(&[0.4, 0.05, 0.0], &r, false),
            "front edge at 0.6 overlaps"
        );
        assert!(
            !g.rect_hits(&[0.29, 0.05, 0.0], &r, false),
            "front edge at 0.49 misses"
        );
        assert!(
            !g.rect_hits(&[0.3, 0.05, 0.0], &r, false),
            "touching is no hit"
        );
        // Pointing up, the long side runs along y: the cell at x 0.5..0.6 is 0.1 away.
        let up = [0.4, 0.3, std::f64::consts::FRAC_PI_2];
        assert!(!g.rect_hits(&up, &r, false));
        assert!(g.rect_hits(&[0.45, 0.25, std::f64::consts::FRAC_PI_2], &r, false));
        // A thin 45 degree rectangle along x - y = 0.3: its bounding box covers the cell
        // (x - y in [0.4, 0.6]) but its body does not.
        let diag = [0.5, 0.2, std::f64::consts::FRAC_PI_4];
        let thin = RectFootprint {
            front: 0.2,
            rear: 0.2,
            half_width: 0.01,
        };
        assert!(!g.rect_hits(&diag, &thin, false));
        let wide = RectFootprint {
            half_width: 0.1,
            ..thin
        };
        assert!(g.rect_hits(&diag, &wide, false));
    }

    #[test]
    fn outside_and_bad_poses() {
        let g = OccupancyGrid::free(0.0, 0.0, 0.1, 10, 10);
        let r = RectFootprint::from_center(0.4, 0.2, 0.1);
        assert!(!g.rect_hits(&[0.5, 0.5, 0.0], &r, true));
        // Front at 0.95 + 0.3 = 1.25 leaves the 1 m map.
        assert!(g.rect_hits(&[0.95, 0.5, 0.0], &r, true));
        assert!(!g.rect_hits(&[0.95, 0.5, 0.0], &r, false));
        assert!(!g.rect_hits(&[50.0, 50.0, 0.0], &r, false));
        assert!(g.rect_hits(&[50.0, 50.0, 0.0], &r, true));
        assert!(g.rect_hits(&[f64::NAN, 0.5, 0.0], &r, false));
        assert!(r.validate().is_ok());
        assert!(RectFootprint {
            half_width: -1.0,
            ..r
        }
        .validate()
        .is_err());
        assert!(RectFootprint {
            front: f64::INFINITY,
            ..r
        }
        .validate()
        .is_err());
    }

    /// Whether point (x, y) lies in an occupied cell (half-open cells), or off the map.
    fn occupied_at(g: &OccupancyGrid, x: f64, y: f64, outside: bool) -> bool {
        let fx = ((x - g.origin_x) / g.resolution).floor();
        let fy = ((y - g.origin_y) / g.resolution).floor();
        if fx < 0.0 || fy < 0.0 || fx >= g.width as f64 || fy >= g.height as f64 {
            return outside;
        }
        g.occupied[fy as usize * g.width + fx as usize]
    }

    /// Dense sampling of the rectangle shrunk (`grow < 0`) or grown by `|grow|` on each side.
    fn sampled_hit(g: &OccupancyGrid, pose: &[f64; 3], r: &RectFootprint, grow: f64) -> bool {
        let (s, c) = pose[2].sin_cos();
        let (lo_u, hi_u) = (-r.rear - grow, r.front + grow);
        let (lo_v, hi_v) = (-r.half_width - grow, r.half_width + grow);
        if hi_u < lo_u || hi_v < lo_v {
            return false;
        }
        let step = g.resolution / 40.0;
        let nu = ((hi_u - lo_u) / step).ceil() as usize;
        let nv = ((hi_v - lo_v) / step).ceil() as usize;
        (0..=nu).any(|a| {
            let u = lo_u + (hi_u - lo_u) * a as f64 / nu.max(1) as f64;
            (0..=nv).any(|b| {
                let v = lo_v + (hi_v - lo_v) * b as f64 / nv.max(1) as f64;
                occupied_at(g, pose[0] + u * c - v * s, pose[1] + u * s + v * c, false)
            })
        })
    }

    /// Whether some point of an occupied cell (sampled densely, edges included) lies in the
    /// rectangle grown by `grow`.
    fn cell_sampled_hit(g: &OccupancyGrid, pose: &[f64; 3], r: &RectFootprint, grow: f64) -> bool {
        let (s, c) = pose[2].sin_cos();
        let n = 40;
        (0..g.height).any(|j| {
            (0..g.width).any(|i| {
                g.occupied[j * g.width + i]
                    && (0..=n).any(|a| {
                        (0..=n).any(|b| {
                            let x = g.origin_x + (i as f64 + a as f64 / n as f64) * g.resolution;
                            let y = g.origin_y + (j as f64 + b as f64 / n as f64) * g.resolution;
                            let (dx, dy) = (x - pose[0], y - pose[1]);
                            let u = c * dx + s * dy;
                            let v = -s * dx + c * dy;
                            u >= -r.rear - grow
                                && u <= r.front + grow
                                && v.abs() <= r.half_width + grow
                        })
                    })
            })
        })
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(200))]

        /// Sandwich against brute force: a sample of the slightly shrunk rectangle in an
        /// occupied cell forces a hit, and a hit implies a sample of an occupied cell lies in
        /// the slightly grown rectangle (sampling step res/40, margin res/10).
        #[test]
        fn agrees_with_dense_sampling(
            cells in proptest::collection::vec(proptest::bool::weighted(0.15), 36),
            x in -0.4f64..0.5, y in -0.3f64..0.5, th in -3.2f64..3.2,
            front in 0.0f64..0.3, rear in 0.0f64..0.3, hw in 0.0f64..0.15,
            outside in any::<bool>(),
        ) {
            let g = grid_from(&cells, 6, 6, 0.1);
            let r = RectFootprint { front, rear, half_width: hw };
            let pose = [x, y, th];
            let hit = g.rect_hits(&pose, &r, outside);
            let margin = g.resolution / 10.0;
            if sampled_hit(&g, &pose, &r, -margin) {
                prop_assert!(hit, "dense samples hit but the exact test did not");
            }
            let leaves = r.corners(&pose).iter().any(|&(px, py)| {
                px < g.origin_x || py < g.origin_y
                    || px > g.origin_x + 0.6 || py > g.origin_y + 0.6
            });
            if hit && !(outside && leaves) {
                prop_assert!(
                    cell_sampled_hit(&g, &pose, &r, margin),
                    "exact test hit but no occupied cell comes near the rectangle"
                );
            }
            if outside && leaves {
                prop_assert!(hit, "leaving the map with outside occupied must hit");
            }
        }
    }
}
