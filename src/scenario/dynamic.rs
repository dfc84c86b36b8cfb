//! The sudden-obstacle corridors of the paper's Sec. VI-D.
//!
//! 50 environments of 35 m x 10 m, holding 10, 15, 20, 25 or 30 circular obstacles of radius
//! 1 m (10 seeded layouts per count). The robot starts at (1, 5) heading +x and must reach
//! (34, 5); each obstacle becomes visible only when the robot is within the reveal threshold of
//! it. Layouts keep 2.5 m of clearance around the start and the goal, and are otherwise uniform
//! over the corridor (obstacles may overlap, as random layouts do).

use super::Scenario;
use crate::world::Circle;
use rand::{Rng, SeedableRng};

/// Obstacle counts of the paper.
pub const COUNTS: [usize; 5] = [10, 15, 20, 25, 30];
/// Reveal thresholds of the paper (m).
pub const THRESHOLDS: [f64; 4] = [1.5, 1.25, 1.0, 0.5];
/// Layouts per obstacle count.
pub const LAYOUTS: usize = 10;

/// Corridor length (m).
pub const LENGTH: f64 = 35.0;
/// Corridor width (m).
pub const WIDTH: f64 = 10.0;

/// The environment with `count` obstacles, layout `layout`, and reveal threshold `threshold`.
pub fn environment(count: usize, layout: usize, threshold: f64) -> Scenario {
    let start = [1.0, WIDTH / 2.0, 0.0];
    let goal = [LENGTH - 1.0, WIDTH / 2.0, 0.0];
    let mut rng =
        rand_chacha::ChaCha8Rng::seed_from_u64(0x0D1A_u64 ^ ((count as u64) << 32) ^ layout as u64);
    let mut circles = Vec::with_capacity(count);
    while circles.len() < count {
        let x = rng.random_range(0.0..LENGTH);
        let y = rng.random_range(0.0..WIDTH);
        let clear = |p: [f64; 3]| (x - p[0]).hypot(y - p[1]) > 2.5;
        if clear(start) && clear(goal) {
            circles.push(Circle { x, y, r: 1.0 });
        }
    }
    Scenario {
        name: format!("dynamic/n{count:02}-l{layout}-t{threshold:.2}"),
        circles,
        start,
        goal,
        goal_tolerance: 0.5,
        heading_tolerance_deg: None,
        min_travel: 0.0,
        time_limit: 90.0,
        reveal_distance: Some(threshold),
        extent: [0.0, 0.0, LENGTH, WIDTH],
        grid: None,
        horizon: None,
        profile: super::SimProfile::Dynamic,
    }
}

/// All 50 x 4 environments, in a fixed order.
pub fn all() -> Vec<Scenario> {
    with_layouts(LAYOUTS)
}

/// The environments of the first `layouts` layouts per obstacle count (x 4 thresholds).
pub fn with_layouts(layouts: usize) -> Vec<Scenario> {
    let mut v = Vec::new();
    for &c in &COUNTS {
        for l in 0..layouts.min(LAYOUTS) {
            for &t in &THRESHOLDS {
                v.push(environment(c, l, t));
            }
        }
    }
    v
}

/// The narrowest passage (m) of the corridor with obstacles `circles` on the best route from
/// its start to its goal end: the largest diameter of a disc that can travel the corridor's
/// length between the obstacles and the side walls (y = 0 and y = [`WIDTH`]). A disc passes
/// unless a chain of obstacles joins the two walls with every gap in it narrower than the
/// disc, so this is the smallest, over all wall-to-wall chains, of the chain's widest gap (a
/// minimax path from one wall to the other over the gaps, Dijkstra's algorithm). The robot
/// needs at least its width (0.30 m for the paper's car) and more to turn in it; whether a
/// passage is reachable before the robot commits to another one is not considered.
pub fn narrowest_passage(circles: &[Circle]) -> f64 {
    let n = circles.len();
    // Nodes 0..n are the obstacles, n the bottom wall, n + 1 the top wall.
    let gap = |a: usize, b: usize| -> f64 {
        let wall = |w: usize, c: &Circle| {
            if w == n {
                (c.y - c.r).max(0.0)
            } else {
                (WIDTH - c.y - c.r).max(0.0)
            }
        };
        match (a < n, b < n) {
            (true, true) => {
                let (p, q) = (&circles[a], &circles[b]);
                ((p.x - q.x).hypot(p.y - q.y) - p.r - q.r).max(0.0)
            }
            (true, false) => wall(b, &circles[a]),
            (false, true) => wall(a, &circles[b]),
            (false, false) => WIDTH,
        }
    };
    // Minimax distances from the bottom wall (dense graph: the O(n^2) form of Dijkstra).
    let mut best = vec![f64::INFINITY; n + 2];
    let mut done = vec![false; n + 2];
    best[n] = 0.0;
    for _ in 0..n + 2 {
        let Some(u) = (0..n + 2)
            .filter(|&v| !done[v])
            .min_by(|&a, &b| best[a].total_cmp(&best[b]))
        else {
            break;
        };
        done[u] = true;
        if u == n + 1 {
            break;
        }
        for v in 0..n + 2 {
            if !done[v] {
                best[v] = best[v].min(best[u].max(gap(u, v)));
            }
        }
    }
    best[n + 1]
}

/// The narrowest passage ([`narrowest_passage`]) of the environment named `name`
/// (`dynamic/nCC-lL-tT.TT`, as [`environment`] names them), or `None` for another name.
pub fn passage_of(name: &str) -> Option<f64> {
    let rest = name.strip_prefix("dynamic/n")?;
    let (count, rest) = rest.split_once("-l")?;
    let (layout, _) = rest.split_once("-t")?;
    let (count, layout) = (count.parse().ok()?, layout.parse().ok()?);
    if !COUNTS.contains(&count) || layout >= LAYOUTS {
        return None;
    }
    Some(narrowest_passage(&environment(count, layout, 1.0).circles))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn narrowest_passage_of_known_layouts() {
        let c = |x, y, r| Circle { x, y, r };
        // An empty corridor is its width.
        assert_eq!(narrowest_passage(&[]), WIDTH);
        // One obstacle in the middle: the wider side, 4 m.
        assert!((narrowest_passage(&[c(10.0, 5.0, 1.0)]) - 4.0).abs() < 1e-12);
        // A wall of three touching obstacles leaves 1 m and 2 m at the sides, 0 between.
        let wall = [c(5.0, 2.0, 1.0), c(5.0, 4.0, 1.0), c(5.0, 6.0, 1.0)];
        assert!((narrowest_passage(&wall) - 3.0).abs() < 1e-12);
        // Closing the top side leaves the 1 m bottom gap.
        let mut closed = wall.to_vec();
        closed.push(c(5.0, 8.5, 1.5));
        assert!((narrowest_passage(&closed) - 1.0).abs() < 1e-12);
        // Two staggered barriers: the passage is the narrower barrier's widest gap.
        let two = [
            c(5.0, 1.0, 1.0),
            c(5.0, 5.6, 3.0), // gap to the first: 0.6, to the top: 1.4
            c(15.0, 9.0, 1.0),
            c(15.0, 4.5, 3.0), // gap to the third: 0.5, to the bottom: 1.5
        ];
        assert!((narrowest_passage(&two) - 1.4).abs() < 1e-9);
        // Named environments.
        let e = environment(30, 8, 0.5);
        assert_eq!(passage_of(&e.name), Some(narrowest_passage(&e.circles)));
        assert_eq!(passage_of("dynamic/n31-l0-t1.00"), None);
        assert_eq!(passage_of("barn/007"), None);
    }

    #[test]
    fn layouts_are_seeded_and_clear_of_start_and_goal() {
        let a = environment(20, 3, 1.0);
        let b = environment(20, 3, 0.5);
        assert_eq!(a.circles, b.circles, "threshold does not change the layout");
        assert_ne!(a.circles, environment(20, 4, 1.0).circles);
        assert_eq!(a.circles.len(), 20);
        for c in &a.circles {
            assert!((c.x - a.start[0]).hypot(c.y - a.start[1]) > 2.5);
        }
        assert_eq!(all().len(), 200);
    }
}
