//! Route distances to a goal over a costmap: how far the goal is for a robot that must go
//! around what the map shows, not through it (the `goal` cost term's `route` option).
//!
//! A straight-line goal distance has local minima wherever an obstacle stands between the
//! robot and the goal: a robot that can stop waits in front of it. Nav2 avoids them with a
//! global planner's path; a local window can do the same with a navigation function, the
//! shortest free-space distance to the goal computed by Dijkstra's algorithm over the cells.

use super::Costmap;
use std::cmp::Reverse;
use std::collections::BinaryHeap;

/// The route distance (m) from every cell of a [`Costmap`] to a goal point.
///
/// Paths run through free cells (cost below 1), 8-connected, a diagonal step only where both
/// cells beside it are free. When the goal lies on the map, paths end at its cell. When it
/// lies off the map, and space off the map is not lethal, a path may leave the map at any
/// free border cell and go on in a straight line (what the map does not show is free); with
/// lethal outside space (or a goal cell inside an obstacle) there is nothing to route
/// through, and the field is the straight-line distance. Lookups off the map are the straight-line distance, so the field is continuous
/// across the border. A cell the goal cannot be reached from (an obstacle, or a pocket it
/// encloses) costs its straight-line distance plus the map's half perimeter, more than any
/// detour on the map.
#[derive(Debug, Clone, PartialEq)]
pub struct RouteField {
    origin: (f64, f64),
    resolution: f64,
    width: usize,
    height: usize,
    goal: [f64; 2],
    /// Route distance per cell, row-major as [`Costmap::cells`].
    dist: Vec<f32>,
}

impl RouteField {
    /// The field of `costmap` toward `goal` (x, y; finite, checked by the caller's goal).
    pub fn new(costmap: &Costmap, goal: [f64; 2]) -> Self {
        let (w, h) = costmap.size();
        let res = costmap.resolution();
        let origin = costmap.origin();
        let cells = costmap.cells();
        let free = |i: usize| cells[i] < 1.0;
        let centre = |i: usize| {
            (
                origin.0 + ((i % w) as f64 + 0.5) * res,
                origin.1 + ((i / w) as f64 + 0.5) * res,
            )
        };
        let euclid = |i: usize| {
            let (x, y) = centre(i);
            (x - goal[0]).hypot(y - goal[1])
        };
        let mut dist = vec![f64::INFINITY; w * h];
        // Dijkstra's heap: non-negative f64 distances order like their bit patterns.
        let mut heap = BinaryHeap::new();
        let mut seed = |i: usize, d: f64, dist: &mut Vec<f64>| {
            if free(i) && d < dist[i] {
                dist[i] = d;
                heap.push(Reverse((d.to_bits(), i)));
            }
        };
        let gx = (goal[0] - origin.0) / res;
        let gy = (goal[1] - origin.1) / res;
        let on_map = gx >= 0.0 && gy >= 0.0 && gx < w as f64 && gy < h as f64;
        if on_map {
            let i = gy as usize * w + gx as usize;
            seed(i, euclid(i), &mut dist);
        } else if costmap.outside_cost() < 1.0 {
            for i in 0..w * h {
                let (ix, iy) = (i % w, i / w);
                if ix == 0 || iy == 0 || ix + 1 == w || iy + 1 == h {
                    seed(i, euclid(i), &mut dist);
                }
            }
        }
        let routed = !heap.is_empty();
        let diag = res * std::f64::consts::SQRT_2;
        while let Some(Reverse((bits, i))) = heap.pop() {
            let d = f64::from_bits(bits);
            if d > dist[i] {
                continue;
            }
            let (ix, iy) = ((i % w) as isize, (i / w) as isize);
            for (dx, dy) in [
                (1, 0),
                (-1, 0),
                (0, 1),
                (0, -1),
                (1, 1),
                (1, -1),
                (-1, 1),
                (-1, -1),
            ] {
                let (nx, ny) = (ix + dx, iy + dy);
                if nx < 0 || ny < 0 || nx >= w as isize || ny >= h as isize {
                    continue;
                }
                let j = ny as usize * w + nx as usize;
                let step = if dx != 0 && dy != 0 {
                    // No corner cutting: both cells beside a diagonal step must be free.
                    let a = iy as usize * w + nx as usize;
                    let b = ny as usize * w + ix as usize;
                    if !(free(a) && free(b)) {
                        continue;
                    }
                    diag
                } else {
                    res
                };
                let nd = d + step;
                if free(j) && nd < dist[j] {
                    dist[j] = nd;
                    heap.push(Reverse((nd.to_bits(), j)));
                }
            }
        }
        // Without any start of a route every cell is unreachable alike: the straight line.
        let penalty = if routed { (w + h) as f64 * res } else { 0.0 };
        let dist = dist
            .iter()
            .enumerate()
            .map(|(i, &d)| {
                if d.is_finite() {
                    d as f32
                } else {
                    (euclid(i) + penalty) as f32
                }
            })
            .collect();
        Self {
            origin,
            resolution: res,
            width: w,
            height: h,
            goal,
            dist,
        }
    }

    /// Cell size (m) of the map the field was computed on.
    pub fn resolution(&self) -> f64 {
        self.resolution
    }

    /// Route distance (m) from world point `(x, y)` to the goal: the field at its cell on the
    /// map, the straight-line distance off it (and for NaN coordinates, which give NaN).
    #[inline]
    pub fn distance(&self, x: f32, y: f32) -> f32 {
        let fx = (x as f64 - self.origin.0) / self.resolution;
        let fy = (y as f64 - self.origin.1) / self.resolution;
        if fx >= 0.0 && fy >= 0.0 && fx < self.width as f64 && fy < self.height as f64 {
            self.dist[fy as usize * self.width + fx as usize]
        } else {
            ((x as f64 - self.goal[0]).hypot(y as f64 - self.goal[1])) as f32
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::{Circle, InflationParams, OutsidePolicy};

    fn map(circles: &[Circle], outside: OutsidePolicy) -> Costmap {
        let inflation = InflationParams {
            robot_radius: 0.1,
            inflation_radius: 0.1,
            ..InflationParams::default()
        };
        Costmap::from_circles(circles, 0.0, 0.0, 0.05, 80, 60, &inflation)
            .unwrap()
            .with_outside(outside)
            .unwrap()
    }

    /// On an empty map the route is the straight line (within the 8-connected grid's
    /// stretch, at most 8 % over the Euclidean distance) and exact off the map.
    #[test]
    fn empty_map_routes_are_nearly_straight() {
        let cm = map(&[], OutsidePolicy::Free);
        for goal in [[2.0, 1.5], [10.0, 1.5], [-3.0, 5.0]] {
            let f = RouteField::new(&cm, goal);
            for (x, y) in [(0.3, 0.3), (3.9, 2.9), (2.0, 0.1), (1.0, 2.5)] {
                let e = ((x - goal[0]).hypot(y - goal[1])) as f32;
                let d = f.distance(x as f32, y as f32);
                assert!(
                    d >= e - 0.04 && d <= e * 1.083 + 0.04,
                    "{goal:?} ({x}, {y}): {d} vs {e}"
                );
            }
            let e = ((5.0f64 - goal[0]).hypot(-1.0 - goal[1])) as f32;
            assert!((f.distance(5.0, -1.0) - e).abs() < 1e-5);
        }
    }

    /// A wall between robot and goal: the route goes round its end, so a point behind the
    /// wall is farther than its straight-line distance and farther than a point beside the
    /// wall's end; a closed pocket pays the penalty.
    #[test]
    fn routes_go_round_walls_and_pockets_pay() {
        let wall: Vec<Circle> = (0..40)
            .map(|k| Circle {
                x: 2.0,
                y: 0.05 * k as f64,
                r: 0.05,
            })
            .collect();
        let goal = [3.5, 0.5];
        let cm = map(&wall, OutsidePolicy::Free);
        let f = RouteField::new(&cm, goal);
        // Behind the wall at (1.5, 0.5): round its top end (lethal up to y = 2.1) and back
        // down, 1.72 + 2.23 = 3.95 m by straight legs, against 2.0 m straight through.
        let behind = f.distance(1.5, 0.5);
        assert!((3.95..3.95 * 1.083).contains(&behind), "{behind}");
        assert!(f.distance(2.0, 2.6) < behind);
        // An obstacle cell pays its straight-line distance plus the half perimeter (7 m).
        assert!(f.distance(2.0, 0.5) > 7.0);

        // With lethal outside space and the goal off the map, there is no route: the
        // straight line (of the cell centre) everywhere.
        let cm = map(&[], OutsidePolicy::Lethal);
        let f = RouteField::new(&cm, [10.0, 1.0]);
        let e = (10.0f64 - 1.025).hypot(1.0 - 1.025) as f32;
        assert!((f.distance(1.01, 1.01) - e).abs() < 1e-3);
    }

    /// The distance is continuous across the border when the goal is off the map, and the
    /// goal's own cell is at most half a cell diagonal from it.
    #[test]
    fn border_and_goal_cell() {
        let cm = map(&[], OutsidePolicy::Free);
        let f = RouteField::new(&cm, [6.0, 1.5]);
        let inside = f.distance(3.99, 1.5);
        let outside = f.distance(4.01, 1.5);
        assert!((inside - outside).abs() < 0.06, "{inside} {outside}");
        let f = RouteField::new(&cm, [2.01, 1.01]);
        assert!(f.distance(2.01, 1.01) < 0.04);
        assert!(f.distance(f32::NAN, 1.0).is_nan());
    }
}
