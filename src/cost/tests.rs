//! Cross-term tests: the default stack against [`PathCost`], goal + obstacle against J, and
//! config parsing and errors.

use super::terms::test_util::Traj;
use super::*;
use crate::error::Error;
use crate::world::{Circle, InflationParams};
use proptest::prelude::*;
use std::path::Path;

fn scene() -> Costmap {
    let circles = [
        Circle {
            x: 1.0,
            y: 1.0,
            r: 0.6,
        },
        Circle {
            x: -1.5,
            y: 0.5,
            r: 0.4,
        },
        Circle {
            x: 0.5,
            y: -1.5,
            r: 0.5,
        },
    ];
    Costmap::from_circles(
        &circles,
        -4.0,
        -4.0,
        0.1,
        80,
        80,
        &InflationParams::default(),
    )
    .unwrap()
}

/// A random-walk trajectory: `turns` are heading changes per 0.25 m step.
fn walk(x0: f32, y0: f32, th0: f32, turns: &[f32]) -> Traj {
    let mut pts = vec![(x0, y0, th0)];
    for &d in turns {
        let (x, y, th) = *pts.last().unwrap();
        pts.push((x + 0.25 * th.cos(), y + 0.25 * th.sin(), th + d));
    }
    Traj::new(&pts)
}

fn params_strategy() -> impl Strategy<Value = PathCostParams> {
    (
        0.0f64..200.0,
        0.0f64..2000.0,
        0.0f64..3.0,
        (0.0f64..3.0, 0.0f64..3.0, 0.0f64..3.0),
        0.0f64..40.0,
        -0.2f64..1.0,
        prop_oneof![Just(-1.0f64), 0.0f64..90.0],
        any::<bool>(),
    )
        .prop_map(
            |(wo, cc, wg, (x, y, h), wt, tol, htol, init)| PathCostParams {
                obstacle_weight: wo,
                collision_cost: cc,
                goal_weight: wg,
                goal_weights: GoalWeights { x, y, heading: h },
                terminal_weight: wt,
                goal_tolerance: tol,
                heading_tolerance_deg: htol,
                include_initial: init,
            },
        )
}

/// Goal and obstacle term configs equivalent to J with `p`.
fn split(p: &PathCostParams) -> CostConfig {
    CostConfig {
        terms: vec![
            CostTermConfig::Goal(terms::GoalTermConfig::of_paper(p)),
            CostTermConfig::Obstacle(terms::ObstacleTermConfig::of_paper(p)),
        ],
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn default_stack_is_bit_identical_to_path_cost(
        start in (-3.5f32..3.5, -3.5f32..3.5, -3.2f32..3.2),
        turns in proptest::collection::vec(-0.6f32..0.6, 0..40),
        goal_at in proptest::option::of((0usize..40, -0.3f64..0.3, -0.3f64..0.3)),
        goal in (-3.0f64..3.0, -3.0f64..3.0, -3.2f64..3.2),
        params in params_strategy(),
        u in proptest::collection::vec(-0.5f32..0.5, 40),
    ) {
        let cm = scene();
        let tr = walk(start.0, start.1, start.2, &turns);
        let n = tr.x.len();
        let u = u[..n - 1].to_vec();
        let tr = tr.controls(u, 1);
        // Goals on or next to the trajectory make early stops likely.
        let g = match goal_at {
            Some((k, dx, dy)) => {
                let k = k % n;
                [tr.x[k] as f64 + dx, tr.y[k] as f64 + dy, tr.th[k] as f64]
            }
            None => [goal.0, goal.1, goal.2],
        };
        let v = tr.view();
        for p in [PathCostParams::default(), params] {
            let reference = PathCost::new(&cm, &g, &p).unwrap().evaluate(&v);
            let stack = CostConfig::from(p).build(&cm, &g).unwrap();
            let got = stack.evaluate(&v);
            prop_assert_eq!(got.cost.to_bits(), reference.cost.to_bits());
            prop_assert_eq!(got.collided, reference.collided);
            // The same through the generic one-term path (no fast path).
            let paper = terms::PaperTerm::new(&cm, &g, &p).unwrap();
            let got = CostStack::new().with(paper).evaluate(&v);
            prop_assert_eq!(got.cost.to_bits(), reference.cost.to_bits());
            prop_assert_eq!(got.collided, reference.collided);
            prop_assert_eq!(paper.evaluate(&v), reference);
            // A term pushed after `CostStack::paper` leaves the fast path.
            let zero = terms::ControlTermConfig { weights: vec![0.0] };
            let mut two = CostStack::paper(paper);
            two.push(terms::EffortTerm::new(&zero).unwrap());
            let got = two.evaluate(&v);
            prop_assert_eq!(got.cost.to_bits(), reference.cost.to_bits());
            prop_assert_eq!(got.collided, reference.collided);
            prop_assert_eq!(two.names(), ["paper", "effort"]);
            // With a zero-weight extra term the paper term scores the cut trajectory: still
            // the same bits.
            let mut cfg = CostConfig::from(p);
            cfg.terms.push(CostTermConfig::Effort(terms::ControlTermConfig { weights: vec![0.0] }));
            let got = cfg.build(&cm, &g).unwrap().evaluate(&v);
            prop_assert_eq!(got.cost.to_bits(), reference.cost.to_bits());
            prop_assert_eq!(got.collided, reference.collided);
            // Goal + obstacle terms: J's rules, summed per term (f32 rounding differs).
            let got = split(&p).build(&cm, &g).unwrap().evaluate(&v);
            prop_assert_eq!(got.collided, reference.collided);
            let tol = 1e-5 * reference.cost.abs() + 1e-3;
            prop_assert!((got.cost - reference.cost).abs() <= tol,
                "split {} vs J {}", got.cost, reference.cost);
        }
        let default = CostConfig::default().build(&cm, &g).unwrap().evaluate(&v);
        let reference = PathCost::new(&cm, &g, &PathCostParams::default()).unwrap().evaluate(&v);
        prop_assert_eq!(default.cost.to_bits(), reference.cost.to_bits());
    }
}

#[test]
fn split_terms_see_collisions_and_stops_like_j() {
    let cm = scene();
    let p = PathCostParams::default();
    let split = split(&p).build(&cm, &[3.0, 1.0, 0.0]).unwrap();
    assert_eq!(split.names(), ["goal", "obstacle"]);
    // Straight through the obstacle at (1, 1): collides, J pays C_collision afterwards.
    let through = Traj::new(
        &(0..16)
            .map(|k| (k as f32 * 0.2, 1.0, 0.0))
            .collect::<Vec<_>>(),
    );
    let j = PathCost::new(&cm, &[3.0, 1.0, 0.0], &p).unwrap();
    let (a, b) = (split.evaluate(&through.view()), j.evaluate(&through.view()));
    assert!(a.collided && b.collided);
    assert!((a.cost - b.cost).abs() < 1e-5 * b.cost);
    assert!(matches!(
        split.event(&through.view()),
        Some(Event::Collision(_))
    ));
    // Below the obstacles, ending at the goal: stops there.
    let j = PathCost::new(&cm, &[2.0, -3.0, 0.0], &p).unwrap();
    let split = self::split(&p).build(&cm, &[2.0, -3.0, 0.0]).unwrap();
    let below = Traj::new(
        &(0..16)
            .map(|k| (k as f32 * 0.2, -3.0, 0.0))
            .collect::<Vec<_>>(),
    );
    assert!(matches!(
        split.event(&below.view()),
        Some(Event::Stop(8 | 9))
    ));
    let (a, b) = (split.evaluate(&below.view()), j.evaluate(&below.view()));
    assert!(!a.collided && !b.collided);
    assert!(
        (a.cost - b.cost).abs() < 1e-5 * b.cost,
        "{} vs {}",
        a.cost,
        b.cost
    );
}

const FULL: &str = r#"
[[cost]]
kind = "goal"
weight = 2.0
weights = { x = 1.0, y = 1.0, heading = 0.0 }
tolerance = 0.3

[[cost]]
kind = "obstacle"
collision_cost = 500

[[cost]]
kind = "footprint"
circles = 2

[[cost]]
kind = "path"
points = [[0.0, -3.0], [3.0, -3.0]]
progress_weight = 1.0

[[cost]]
kind = "effort"
weights = [0.5, 0.1]

[[cost]]
kind = "smoothness"
weights = [2.0]

[[cost]]
kind = "corridor"
origin = [0.0, -3.0]
heading_deg = 0.0
half_width = 0.5
hard_limit = 1.0

[[cost]]
kind = "paper"
goal_tolerance = 0.2
"#;

#[test]
fn every_kind_parses_builds_and_round_trips() {
    let cfg = CostConfig::from_toml_str(FULL, Path::new("<test>")).unwrap();
    let kinds: Vec<_> = cfg.terms.iter().map(|t| t.kind()).collect();
    let names = [
        "goal",
        "obstacle",
        "footprint",
        "path",
        "effort",
        "smoothness",
        "corridor",
        "paper",
    ];
    assert_eq!(kinds, names);
    let cm = scene();
    let stack = cfg.build(&cm, &[3.0, -3.0, 0.0]).unwrap();
    assert_eq!(stack.names(), names);
    let tr = Traj::line(12, 0.2, -3.0).controls(vec![0.1; 11], 1);
    let e = stack.evaluate(&tr.view());
    assert!(e.cost.is_finite() && e.cost > 0.0 && !e.collided);
    // Leaving the corridor's hard limit is a collision.
    let off = Traj::new(&[(0.0, -3.0, 0.0), (0.2, -2.5, 0.0), (0.4, -1.9, 0.0)]);
    assert!(stack.evaluate(&off.view()).collided);
    // Serialise (as a `cost` list) and parse back.
    #[derive(serde::Serialize)]
    struct Doc<'a> {
        cost: &'a CostConfig,
    }
    let text = toml::to_string(&Doc { cost: &cfg }).unwrap();
    let back = CostConfig::from_toml_str(&text, Path::new("<re>")).unwrap();
    assert_eq!(back, cfg);
}

#[test]
fn defaults_and_legacy_table() {
    let none = CostConfig::from_toml_str("", Path::new("<empty>")).unwrap();
    assert_eq!(none, CostConfig::default());
    assert_eq!(
        none.terms,
        [CostTermConfig::Paper(PathCostParams::default())]
    );
    let legacy = CostConfig::from_toml_str(
        "[cost]\nobstacle_weight = 50.0\ninclude_initial = true\n",
        Path::new("<legacy>"),
    )
    .unwrap();
    let want = PathCostParams {
        obstacle_weight: 50.0,
        include_initial: true,
        ..PathCostParams::default()
    };
    assert_eq!(legacy, CostConfig::from(want));
    // A `paper` entry with no fields is the default J.
    let paper = CostConfig::from_toml_str("[[cost]]\nkind = \"paper\"\n", Path::new("<p>"));
    assert_eq!(paper.unwrap(), CostConfig::default());
}

fn err(text: &str) -> Error {
    CostConfig::from_toml_str(text, Path::new("<bad>")).unwrap_err()
}

#[test]
fn config_errors_name_the_problem() {
    let e = err("[[cost]]\nkind = \"magic\"\n");
    assert!(
        matches!(e, Error::Parse { .. }) && e.to_string().contains("magic"),
        "{e}"
    );
    let e = err("[[cost]]\nweight = 1.0\n");
    assert!(e.to_string().contains("kind"), "{e}");
    let e = err("[[cost]]\nkind = \"goal\"\nwieght = 1.0\n");
    assert!(e.to_string().contains("wieght"), "{e}");
    let e = err("[[cost]]\nkind = \"paper\"\nbogus = 1\n");
    assert!(e.to_string().contains("bogus"), "{e}");
    let e = err("[[cost]]\nkind = \"obstacle\"\n[[cost]]\nkind = \"goal\"\nweight = -1.0\n");
    assert!(e.to_string().contains("cost[1].weight"), "{e}");
    let e = err("[[cost]]\nkind = \"footprint\"\nclearance = nan\n");
    assert!(e.to_string().contains("cost[0].clearance"), "{e}");
    let e = err("[[cost]]\nkind = \"paper\"\nterminal_weight = -2.0\n");
    assert!(e.to_string().contains("cost[0].terminal_weight"), "{e}");
    let e = err("[[cost]]\nkind = \"effort\"\nweights = [1.0, inf]\n");
    assert!(e.to_string().contains("cost[0].weights[1]"), "{e}");
    let e = err("cost = []\n");
    assert!(e.to_string().contains("at least one"), "{e}");
    let many = "[[cost]]\nkind = \"effort\"\n".repeat(MAX_COST_TERMS + 1);
    assert!(err(&many).to_string().contains("limit"));
    let e = err("[model]\ndt = 0.1\n");
    assert!(matches!(e, Error::Parse { .. }), "{e}");
    // Polylines are checked when prepared.
    let one = "[[cost]]\nkind = \"path\"\npoints = [[0.0, 0.0]]\n";
    let cfg = CostConfig::from_toml_str(one, Path::new("<p>")).unwrap();
    let e = cfg.prepare().unwrap_err();
    assert!(
        e.to_string().contains("cost[0].points") && e.to_string().contains("distinct"),
        "{e}"
    );
}

#[test]
fn polyline_files_missing_oversized_and_relative() {
    let dir = tempfile::tempdir().unwrap();
    let cfg_path = dir.path().join("cost.toml");
    std::fs::write(&cfg_path, "[[cost]]\nkind = \"path\"\nfile = \"ref.csv\"\n").unwrap();
    // Missing file: an I/O error naming it, at prepare time.
    let cfg = CostConfig::load(&cfg_path).unwrap();
    let e = cfg.prepare().unwrap_err();
    assert!(matches!(e, Error::Io { .. }), "{e}");
    assert!(e.to_string().contains("ref.csv"), "{e}");
    // Relative to the config's directory once present.
    std::fs::write(dir.path().join("ref.csv"), "x,y\n0,0\n3,4\n").unwrap();
    let plan = cfg.prepare().unwrap();
    let cm = scene();
    let stack = plan.build(&cm, &[0.0, 0.0, 0.0]).unwrap();
    let tr = Traj::new(&[(0.0, 0.0, 0.0), (4.0, 0.0, 0.0)]);
    // Distance of (4, 0) to the segment (0,0)-(3,4): 4 * 4 / 5 = 3.2.
    assert!((stack.evaluate(&tr.view()).cost - 3.2).abs() < 1e-5);
    assert!(plan.build(&cm, &[f64::NAN, 0.0, 0.0]).is_err());
    // Oversized file.
    let big = "0.0,0.0\n".repeat((MAX_POLYLINE_FILE_BYTES as usize) / 8 + 1);
    std::fs::write(dir.path().join("ref.csv"), big).unwrap();
    let e = cfg.prepare().unwrap_err();
    assert!(
        matches!(e, Error::Format { .. }) && e.to_string().contains("limit"),
        "{e}"
    );
    // Too many points in a small-enough file.
    let many: String = (0..=MAX_POLYLINE_POINTS)
        .map(|i| format!("{i},0\n"))
        .collect();
    std::fs::write(dir.path().join("ref.csv"), many).unwrap();
    assert!(cfg.prepare().is_err());
    // A corridor file, absolute path.
    let lane = dir.path().join("lane.csv");
    std::fs::write(&lane, "0,0\n10,0\n").unwrap();
    let text = format!(
        "[[cost]]\nkind = \"corridor\"\nfile = {:?}\nhalf_width = 1.0\nweight = 1.0\n",
        lane.display().to_string()
    );
    let stack = CostConfig::from_toml_str(&text, Path::new("<c>"))
        .unwrap()
        .build(&cm, &[0.0, 0.0, 0.0])
        .unwrap();
    let tr = Traj::new(&[(0.0, 0.0, 0.0), (5.0, 3.0, 0.0)]);
    assert!((stack.evaluate(&tr.view()).cost - 4.0).abs() < 1e-5);
}

#[test]
fn rollouts_hand_the_clamped_controls_to_the_cost() {
    use crate::control::rollout::{RolloutModel, Rollouts};
    let model = RolloutModel::new(0.1, 1.0, 0.324, 0.5).unwrap();
    let effort = terms::EffortTerm::new(&terms::ControlTermConfig { weights: vec![2.0] }).unwrap();
    let (k, steps) = (300, 7);
    let mut ro = Rollouts::new(k, steps, 1);
    ro.run(&model, &[0.0, 0.0, 0.0], &effort, |_, first, _noise, u| {
        for (j, row) in u.chunks_mut(steps).enumerate() {
            row.fill(if (first + j) % 2 == 0 { 0.3 } else { -0.1 });
        }
    });
    for (i, e) in ro.evals().iter().enumerate() {
        let u = if i % 2 == 0 { 0.3f32 } else { -0.1 };
        assert!(
            (e.cost - 2.0 * steps as f32 * u * u).abs() < 1e-5,
            "{i}: {}",
            e.cost
        );
    }
}

/// A BARN-like costmap (0.05 m cells, lethal radius 0.25 m, inflation 0.3 m) with one
/// cylinder of radius 0.075 m off the front-left corner of the 0.57 m x 0.30 m car at the
/// origin heading +x: its centre lies 0.372 m from the reference point along the corner's
/// direction, so it overlaps the rectangle by 0.025 m while the reference point is 0.297 m
/// from its edge (outside J's lethal radius).
fn corner_post() -> (Costmap, Circle) {
    let corner = 0.285f64.hypot(0.15);
    let (ux, uy) = (0.285 / corner, 0.15 / corner);
    let post = Circle {
        x: 0.372 * ux,
        y: 0.372 * uy,
        r: 0.075,
    };
    let inf = InflationParams {
        robot_radius: 0.25,
        inflation_radius: 0.3,
        outside_cost: 0.0,
        ..InflationParams::default()
    };
    let cm = Costmap::from_circles(&[post], -2.0, -2.0, 0.05, 80, 80, &inf).unwrap();
    (cm, post)
}

/// J followed by the footprint term (the BARN experiments' list).
fn with_footprint(padding: f64) -> CostConfig {
    let mut cfg = CostConfig::default();
    cfg.terms
        .push(CostTermConfig::Footprint(terms::FootprintTermConfig {
            padding,
            clearance: 0.0,
            ..Default::default()
        }));
    cfg
}

#[test]
fn footprint_term_sees_a_post_the_reference_point_misses() {
    let (cm, post) = corner_post();
    // Exact geometry: the rectangle overlaps the post, the point is outside the lethal disc.
    let rect = crate::world::RectFootprint::from_center(0.57, 0.30, 0.0);
    assert!(rect.hits_circle(&[0.0, 0.0, 0.0], &post));
    assert!(!cm.collides(0.0, 0.0) && cm.cost_at(0.0, 0.0) > 0.0);
    let goal = [5.0, 0.0, 0.0];
    let point = CostConfig::default().build(&cm, &goal).unwrap();
    // Approach along the x axis and stop at the origin.
    let tr = Traj::new(&[
        (-1.5, 0.0, 0.0),
        (-1.0, 0.0, 0.0),
        (-0.5, 0.0, 0.0),
        (0.0, 0.0, 0.0),
        (0.0, 0.0, 0.0),
    ]);
    let j = point.evaluate(&tr.view());
    assert!(!j.collided);
    for padding in [0.0, 0.05 * std::f64::consts::FRAC_1_SQRT_2] {
        let stack = with_footprint(padding).build(&cm, &goal).unwrap();
        assert_eq!(stack.names(), ["paper", "footprint"]);
        let e = stack.evaluate(&tr.view());
        assert!(e.collided, "padding {padding}");
        // J's own cost plus 100 x (1 at state 3 + 1000 for state 4).
        assert!(
            (e.cost - j.cost - 100.0 * 1001.0).abs() < 1.0,
            "{} vs {}",
            e.cost,
            j.cost
        );
        // Far from the post both agree exactly.
        let far = Traj::line(6, 0.3, -1.5);
        assert_eq!(stack.evaluate(&far.view()), point.evaluate(&far.view()));
    }
}

#[test]
fn a_footprint_stack_leaves_the_fused_lanes_and_scores_like_evaluate() {
    use crate::control::rollout::{RolloutModel, Rollouts};
    use crate::simd::SimdLevel;
    let (cm, _) = corner_post();
    let goal = [2.0, 0.5, 0.0];
    let paper = CostConfig::default().build(&cm, &goal).unwrap();
    let stack = with_footprint(0.035).build(&cm, &goal).unwrap();
    assert!(paper.lanes().is_some());
    assert!(
        stack.lanes().is_none(),
        "the fused J kernel must not score the footprint"
    );
    let model = RolloutModel::new(0.2, 1.0, 0.324, 0.5).unwrap();
    let (k, steps) = (200, 15);
    let fill = |_: usize, first: usize, _noise: &mut [f32], u: &mut [f32]| {
        for (j, row) in u.chunks_mut(steps).enumerate() {
            let a = ((first + j) as f32 / k as f32 - 0.5) * 0.9;
            row.fill(a);
        }
    };
    let x0 = [-1.0, 0.0, 0.0];
    let mut collided = Vec::new();
    for (cost, fused) in [(&paper as &dyn Cost, true), (&stack, false)] {
        let mut ro = Rollouts::new(k, steps, 1);
        ro.run(&model, &x0, cost, fill);
        assert_eq!(
            ro.timing.fused,
            fused && ro.simd != SimdLevel::Reference,
            "fused lanes"
        );
        for (i, e) in ro.evals().iter().enumerate() {
            assert_eq!(*e, cost.evaluate(&ro.states.view(i)), "sample {i}");
        }
        collided.push(ro.evals().iter().filter(|e| e.collided).count());
    }
    // The footprint flags samples J lets through (the corner post).
    assert!(collided[1] > collided[0], "{collided:?}");
}
