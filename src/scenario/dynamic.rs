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

#[cfg(test)]
mod tests {
    use super::*;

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
