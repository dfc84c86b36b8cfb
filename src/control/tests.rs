//! Unit and property tests of the controllers.

use super::rollout::softmax_weights;
use super::*;
use crate::config::resolve;
use crate::cost::{Eval, PathCost, PathCostParams};
use crate::sampler::{Sampler, TrajectoryBank, UniformSampler};
use crate::world::{Circle, Costmap, InflationParams};
use proptest::prelude::*;
use std::sync::Arc;

fn bank() -> Arc<TrajectoryBank> {
    let sys = resolve("ks-coarse").unwrap();
    let tr = UniformSampler::new(&sys).sample(600, 15, 11).unwrap();
    Arc::new(TrajectoryBank::new(&tr, &sys).unwrap())
}

fn scene() -> Costmap {
    let circles = [
        Circle {
            x: 2.0,
            y: 0.0,
            r: 0.5,
        },
        Circle {
            x: 3.5,
            y: 1.5,
            r: 0.4,
        },
    ];
    Costmap::from_circles(
        &circles,
        -2.0,
        -4.0,
        0.05,
        160,
        160,
        &InflationParams::default(),
    )
    .unwrap()
}

const KINDS: [ControllerKind; 5] = [
    ControllerKind::Mppi,
    ControllerKind::LogMppi,
    ControllerKind::SvgMppi,
    ControllerKind::CuMppi,
    ControllerKind::CuLogMppi,
];

fn small(kind: ControllerKind, seed: u64) -> ControllerConfig {
    let mut c = ControllerConfig::new(kind);
    c.seed = seed;
    c.mppi.samples = 300;
    c.cu.samples = 200;
    c.svg.samples = 400;
    c.svg.grad_samples = 30;
    c.svg.iterations = 3;
    c
}

fn build(c: &ControllerConfig) -> Box<dyn Controller> {
    c.build(Some(bank())).unwrap()
}

#[test]
fn deterministic_per_seed_and_thread_count() {
    let cm = scene();
    let cost = PathCost::new(&cm, &[5.0, 0.5, 0.0], &PathCostParams::default()).unwrap();
    let p = Problem::new(&cost);
    for kind in KINDS {
        let run = |seed: u64, threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            pool.install(|| {
                let mut c = build(&small(kind, seed));
                let mut out = Vec::new();
                let mut s = [0.0, 0.0, 0.1];
                for _ in 0..3 {
                    let cmd = c.step(&s, &p).unwrap();
                    out.push(cmd.steering);
                    s = c.diagnostics().optimal_states[1];
                }
                out
            })
        };
        let a = run(5, 1);
        assert_eq!(a, run(5, 2), "{kind:?} depends on the thread count");
        assert_eq!(a, run(5, 1), "{kind:?} not deterministic");
        assert_ne!(a, run(6, 1), "{kind:?} ignores the seed");
    }
}

/// A 10 m costmap entirely inside one obstacle: every sample collides.
fn inside_an_obstacle() -> Costmap {
    Costmap::from_circles(
        &[Circle {
            x: 0.0,
            y: 0.0,
            r: 50.0,
        }],
        -5.0,
        -5.0,
        0.1,
        100,
        100,
        &InflationParams::default(),
    )
    .unwrap()
}

#[test]
fn all_colliding_scene_gives_finite_command() {
    let cm = inside_an_obstacle();
    let cost = PathCost::new(&cm, &[3.0, 0.0, 0.0], &PathCostParams::default()).unwrap();
    for kind in KINDS {
        let mut c = build(&small(kind, 1));
        for _ in 0..2 {
            let cmd = c.step(&[0.0, 0.0, 0.0], &Problem::new(&cost)).unwrap();
            assert!(
                cmd.steering.is_finite() && cmd.speed.is_finite(),
                "{kind:?}"
            );
            let d = c.diagnostics();
            assert!(d.all_collided, "{kind:?}");
            assert!(d.optimal.iter().all(|u| u.is_finite()));
        }
    }
}

#[test]
fn bad_inputs_are_errors() {
    let cm = scene();
    let p = PathCostParams::default();
    assert!(PathCost::new(&cm, &[f64::INFINITY, 0.0, 0.0], &p).is_err());
    let cost = PathCost::new(&cm, &[3.0, 0.0, 0.0], &p).unwrap();
    for kind in KINDS {
        let mut c = build(&small(kind, 1));
        assert!(c.step(&[f64::NAN, 0.0, 0.0], &Problem::new(&cost)).is_err());
        assert!(c
            .step(&[0.0, 0.0, f64::INFINITY], &Problem::new(&cost))
            .is_err());
    }
    assert!(ControllerConfig::new(ControllerKind::CuMppi)
        .build(None)
        .is_err());
    let mut bad = ControllerConfig::new(ControllerKind::Mppi);
    bad.mppi.lambda = 0.0;
    assert!(bad.build(None).is_err());
}

#[test]
fn example_configs_parse() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/controllers");
    let mut seen = 0;
    for e in std::fs::read_dir(&dir).unwrap() {
        let path = e.unwrap().path();
        let cfg = ControllerConfig::load(&path).unwrap();
        cfg.build(Some(bank())).unwrap();
        seen += 1;
    }
    assert!(seen >= 5);
    // Defaults round-trip through TOML.
    let c = ControllerConfig::new(ControllerKind::SvgMppi);
    let text = toml::to_string(&c).unwrap();
    assert_eq!(
        ControllerConfig::from_toml(&text, std::path::Path::new("x")).unwrap(),
        c
    );
}

#[test]
fn cu_mppi_prefers_the_free_candidate() {
    // A wall straight ahead: the selected nominal must avoid it.
    let cm = Costmap::from_circles(
        &[Circle {
            x: 1.6,
            y: 0.0,
            r: 0.6,
        }],
        -3.0,
        -3.0,
        0.05,
        140,
        120,
        &InflationParams::default(),
    )
    .unwrap();
    let cost = PathCost::new(&cm, &[4.0, 0.0, 0.0], &PathCostParams::default()).unwrap();
    let mut c = build(&small(ControllerKind::CuMppi, 3));
    c.step(&[0.0, 0.0, 0.0], &Problem::new(&cost)).unwrap();
    let d = c.diagnostics();
    assert!(d.selected.is_some());
    assert!(
        d.selected_cost < 1000.0,
        "selected a colliding candidate: {}",
        d.selected_cost
    );
    assert!(!d.all_collided);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    #[test]
    fn weights_sum_to_one(costs in proptest::collection::vec(-1e6f32..1e9, 1..200), lambda in 1e-3f64..10.0) {
        let evals: Vec<Eval> = costs.iter().map(|&c| Eval { cost: c, collided: false }).collect();
        let mut w = Vec::new();
        let (_, ess) = softmax_weights(&evals, lambda, &mut w);
        let sum: f64 = w.iter().sum();
        prop_assert!((sum - 1.0).abs() < 1e-9);
        prop_assert!(w.iter().all(|&x| (0.0..=1.0).contains(&x)));
        prop_assert!(ess >= 1.0 - 1e-9 && ess <= evals.len() as f64 + 1e-6);
    }

    #[test]
    fn commands_respect_bounds(
        x in -1.0f64..1.0, y in -1.0f64..1.0, th in -3.2f64..3.2,
        sigma in 0.01f64..2.0, seed in 0u64..1000, k in 0usize..5,
    ) {
        let cm = scene();
        let cost = PathCost::new(&cm, &[4.0, -1.0, 1.0], &PathCostParams::default()).unwrap();
        let mut cfg = small(KINDS[k % KINDS.len()], seed);
        cfg.mppi.samples = 64;
        cfg.cu.samples = 64;
        cfg.svg.samples = 64;
        cfg.mppi.sigma = sigma;
        cfg.mppi.control_cost = (seed % 2) as f64;
        let mut c = build(&cfg);
        let max = 30f64.to_radians() + 1e-9;
        for _ in 0..2 {
            let cmd = c.step(&[x, y, th], &Problem::new(&cost)).unwrap();
            prop_assert!(cmd.steering.abs() <= max);
            let d = c.diagnostics();
            prop_assert!(d.optimal.iter().all(|u| u.abs() <= max));
            prop_assert!(d.nominal.iter().all(|u| u.abs() <= max));
            prop_assert!(d.min_cost.is_finite());
        }
    }
}

#[test]
fn fractional_shift_interpolates() {
    let mut u = [0.0, 1.0, 2.0, 3.0];
    shift_by(&mut u, 0.5);
    assert_eq!(u, [0.5, 1.5, 2.5, 3.0]);
    let mut v = [0.0, 1.0, 2.0, 3.0];
    shift_left(&mut v);
    assert_eq!(v, [1.0, 2.0, 3.0, 3.0]);
}

#[test]
fn cu_mppi_keeps_the_previous_optimum_when_it_is_best() {
    // Open space, goal straight ahead: after the first tick the shifted MPPI optimum is at
    // least as good as a random uniform-bank trajectory, so it is selected at some tick.
    let cm = Costmap::empty(-10.0, -10.0, 0.1, 200, 200).unwrap();
    let cost = PathCost::new(&cm, &[6.0, 0.0, 0.0], &PathCostParams::default()).unwrap();
    let mut cfg = small(ControllerKind::CuMppi, 8);
    cfg.cu.samples = 20;
    let mut c = build(&cfg);
    let mut picked_prev = false;
    let mut s = [0.0, 0.0, 0.0];
    for _ in 0..5 {
        c.step(&s, &Problem::new(&cost)).unwrap();
        let d = c.diagnostics();
        picked_prev |= d.selected == Some(20);
        assert!(d.rollouts >= 300 && d.placed == 20);
        s = d.optimal_states[1];
    }
    assert!(picked_prev);
}

#[test]
fn sampled_trajectories_are_finite_and_within_bounds() {
    let cm = scene();
    let cost = PathCost::new(&cm, &[4.0, 1.0, 0.0], &PathCostParams::default()).unwrap();
    for kind in KINDS {
        let mut cfg = small(kind, 2);
        cfg.mppi.sigma = 3.0; // far wider than the steering range
        let mut c = build(&cfg);
        c.step(&[0.0, 0.0, 0.0], &Problem::new(&cost)).unwrap();
        let buf = c.samples();
        assert!(!buf.is_empty());
        let max_turn = 0.2 / 0.324 * 30f64.to_radians().tan() + 1e-4;
        for i in 0..buf.len() {
            let v = buf.view(i);
            assert!(v.x.iter().chain(v.y).chain(v.th).all(|a| a.is_finite()));
            for t in 1..v.th.len() {
                assert!(
                    ((v.th[t] - v.th[t - 1]) as f64).abs() <= max_turn,
                    "{kind:?}"
                );
            }
        }
    }
}

#[test]
fn svg_variances_stay_in_range() {
    let cm = scene();
    let cost = PathCost::new(&cm, &[4.0, 1.0, 0.0], &PathCostParams::default()).unwrap();
    let cfg = small(ControllerKind::SvgMppi, 4);
    let mut c = SvgMppi::new(&cfg).unwrap();
    for _ in 0..3 {
        c.step(&[0.0, 0.0, 0.0], &Problem::new(&cost)).unwrap();
        assert!(c
            .variances()
            .iter()
            .all(|&v| (cfg.svg.min_cov..=cfg.svg.max_cov).contains(&v)));
    }
}

#[test]
fn tiny_configurations_work() {
    let cm = scene();
    let cost = PathCost::new(&cm, &[4.0, 1.0, 0.0], &PathCostParams::default()).unwrap();
    for kind in KINDS {
        for (steps, samples, cu) in [(1, 1, 1), (2, 3, 0), (15, 1, 5000)] {
            let mut cfg = small(kind, 1);
            cfg.model.steps = steps;
            cfg.mppi.samples = samples;
            cfg.svg.samples = samples;
            cfg.svg.grad_samples = samples;
            cfg.cu.samples = cu;
            let mut c = build(&cfg);
            for _ in 0..3 {
                let cmd = c.step(&[0.0, 0.0, 0.0], &Problem::new(&cost)).unwrap();
                assert!(cmd.steering.is_finite(), "{kind:?} {steps} {samples} {cu}");
                assert_eq!(c.diagnostics().optimal.len(), steps);
            }
        }
    }
}

#[test]
fn shift_by_dims_shifts_each_entry() {
    let mut u = [0.0, 10.0, 1.0, 11.0, 2.0, 12.0];
    shift_by_dims(&mut u, 2, 1.0);
    assert_eq!(u, [1.0, 11.0, 2.0, 12.0, 2.0, 12.0]);
    let mut a = [0.0, 1.0, 2.0, 3.0];
    let mut b = a;
    shift_by_dims(&mut a, 1, 0.5);
    shift_by(&mut b, 0.5);
    assert_eq!(a, b);
}

#[test]
fn fallback_commands() {
    let speed = Vehicle::BicycleSpeed {
        wheelbase: 0.324,
        max_steer: 0.5,
        min_speed: -1.0,
        max_speed: 2.0,
    };
    let u = [0.3, 1.5];
    let ok = Command::from_solution(&speed, &u, false, Fallback::Brake);
    assert_eq!(
        (ok.status, ok.controls),
        (CommandStatus::Optimal, [0.3, 1.5])
    );
    let hold = Command::from_solution(&speed, &u, true, Fallback::Hold);
    assert_eq!(
        (hold.status, hold.controls),
        (CommandStatus::Infeasible, [0.3, 1.5])
    );
    let brake = Command::from_solution(&speed, &u, true, Fallback::Brake);
    assert_eq!(brake.controls, [0.0, 0.0]);
    assert_eq!(brake.speed, 0.0);
    let back = Command::from_solution(&speed, &u, true, Fallback::Reverse);
    assert_eq!(back.controls, [0.0, -1.0]);
    let nan = Command::from_solution(&speed, &[f64::NAN, 1.0], false, Fallback::Hold);
    assert_eq!(nan.status, CommandStatus::NonFinite);
    assert!(nan.controls.iter().all(|v| v.is_finite()));
    // A constant-speed car cannot brake: zero steering at its speed, flagged.
    let car = Vehicle::paper();
    let c = Command::from_solution(&car, &[0.4], true, Fallback::Reverse);
    assert_eq!(
        (c.status, c.steering, c.speed),
        (CommandStatus::Infeasible, 0.0, 1.0)
    );
    // Out-of-bound solutions are clamped.
    let c = Command::from_solution(&speed, &[3.0, 9.0], false, Fallback::Hold);
    assert_eq!(c.controls, [0.5, 2.0]);
}

#[test]
fn all_colliding_samples_give_the_configured_fallback() {
    let cm = inside_an_obstacle();
    let cost = PathCost::new(&cm, &[3.0, 0.0, 0.0], &PathCostParams::default()).unwrap();
    let sys = resolve("ks-speed").unwrap();
    let mut cfg = ControllerConfig::for_system(ControllerKind::Mppi, &sys).unwrap();
    cfg.mppi.samples = 64;
    cfg.mppi.fallback = Fallback::Brake;
    let mut c = cfg.build(None).unwrap();
    let cmd = c.step(&[0.0, 0.0, 0.0], &Problem::new(&cost)).unwrap();
    assert_eq!(cmd.status, CommandStatus::Infeasible);
    assert_eq!(cmd.controls, [0.0, 0.0]);
}

/// The same seed gives the same commands on every SIMD level (fused lane kernels on AVX-512,
/// AVX2, the baseline, and the per-trajectory reference path), for every vehicle model and both
/// noise generators. Tolerance 1e-6 rad (or m/s) per command (the lane paths are in fact
/// bit-identical: no FMA contraction, same operation order), 2e-3 for the fast path.
#[test]
fn every_simd_level_gives_the_same_commands() {
    use crate::control::noise::NoiseRng;
    use crate::simd::SimdLevel;
    let cm = scene();
    let cost = PathCost::new(&cm, &[4.0, 0.5, 0.0], &PathCostParams::default()).unwrap();
    for sys in ["ks", "ks-speed", "diff-drive", "dubins"] {
        let system = resolve(sys).unwrap();
        for kind in [ControllerKind::Mppi, ControllerKind::LogMppi] {
            for rng in [NoiseRng::Xoshiro, NoiseRng::Philox, NoiseRng::Ars] {
                let run = |level: SimdLevel| {
                    let mut cfg = ControllerConfig::for_system(kind, &system).unwrap();
                    cfg.seed = 5;
                    cfg.mppi.samples = 300;
                    cfg.mppi.noise_rng = rng;
                    cfg.mppi.simd = Some(level);
                    let mut c = cfg.build(None).unwrap();
                    let mut s = [0.0, 0.0, 0.0];
                    let mut out = Vec::new();
                    for _ in 0..4 {
                        let cmd = c.step(&s, &Problem::new(&cost)).unwrap();
                        out.push(cmd.controls);
                        s = c.diagnostics().optimal_states[1];
                    }
                    out
                };
                let reference = run(SimdLevel::Reference);
                for level in SimdLevel::ALL.into_iter().filter(|l| l.supported()) {
                    // The fast path (Philox or ARS, Gaussian noise, any level but the reference) uses
                    // f32 weights (and FMA on AVX2): the same commands to 2e-3 over four
                    // closed-loop ticks at K = 300 (control::fast); every other path is
                    // bit-identical.
                    let fast = rng.counter().is_some()
                        && kind == ControllerKind::Mppi
                        && crate::control::fast::runs(level);
                    let tol = if fast { 2e-3 } else { 1e-6 };
                    for (a, b) in run(level).iter().zip(&reference) {
                        for d in 0..2 {
                            assert!(
                                (a[d] - b[d]).abs() <= tol,
                                "{sys} {kind:?} {rng:?} {level:?}: {a:?} vs {b:?}"
                            );
                        }
                    }
                }
            }
        }
    }
}

/// Philox and ARS noise are different streams from xoshiro: the same seed gives the same
/// command on 1 and 2 threads.
#[test]
fn counter_noise_is_thread_count_independent() {
    use crate::control::noise::NoiseRng;
    for rng in [NoiseRng::Philox, NoiseRng::Ars] {
        counter_noise_threads(rng);
    }
}

fn counter_noise_threads(rng: crate::control::noise::NoiseRng) {
    let cm = scene();
    let cost = PathCost::new(&cm, &[4.0, 0.5, 0.0], &PathCostParams::default()).unwrap();
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let mut cfg = small(ControllerKind::Mppi, 9);
            cfg.mppi.samples = 2000; // several sample blocks
            cfg.mppi.noise_rng = rng;
            let mut c = build(&cfg);
            c.step(&[0.0, 0.0, 0.0], &Problem::new(&cost)).unwrap()
        })
    };
    assert_eq!(run(1), run(2));
}

/// CU-MPPI's candidate scoring without placed states in memory: at every SIMD level the
/// lane kernel gives the very costs of placing the candidates and then scoring them, and the
/// fast path's FMA kernel the same to 1e-4 relative with the same collision flags; for bank
/// prefixes, partial lane groups, repeated indices and both settings of `include_initial`.
#[test]
fn placed_candidate_scoring_matches_placing_then_scoring() {
    use super::rollout::{cost_block, cost_placed_lanes_block, TrajBuffer};
    use crate::simd::SimdLevel;
    let sys = resolve("ks-coarse").unwrap().with_steps(20);
    let tr = UniformSampler::new(&sys).sample(45, 20, 3).unwrap();
    let bank = TrajectoryBank::new(&tr, &sys).unwrap();
    let cm = Costmap::from_circles(
        &[Circle {
            x: -0.955,
            y: 1.224,
            r: 0.6,
        }],
        -5.0,
        -5.0,
        0.05,
        200,
        200,
        &InflationParams::default(),
    )
    .unwrap();
    let idx: Vec<usize> = (0..37).map(|i| (i * 13 + i / 5) % 45).collect();
    let pose = [0.4, -0.3, 2.1];
    let mut checked = 0;
    for include_initial in [false, true] {
        let params = PathCostParams {
            include_initial,
            ..PathCostParams::default()
        };
        let cost = PathCost::new(&cm, &[-1.0, 2.0, 1.0], &params).unwrap();
        for steps in [20, 15, 7] {
            let mut buf = TrajBuffer::new(0, steps);
            bank.place_prefix(&idx, &pose, steps, &mut buf).unwrap();
            let mut want = vec![Eval::default(); idx.len()];
            cost_block(&cost, steps, buf.data_mut(), &[], 1, &mut want);
            let hits = want.iter().filter(|e| e.collided).count();
            assert!(
                hits > 0 && hits < want.len(),
                "{hits} of {} collided",
                want.len()
            );
            for level in SimdLevel::ALL.into_iter().filter(|l| l.supported()) {
                let mut got = vec![Eval::default(); idx.len()];
                cost_placed_lanes_block(level, &cost, &bank, &idx, &pose, steps, &mut got);
                for (i, (a, b)) in got.iter().zip(&want).enumerate() {
                    assert_eq!(a.collided, b.collided, "{level:?} {steps} {i}");
                    assert_eq!(a.cost.to_bits(), b.cost.to_bits(), "{level:?} {steps} {i}");
                }
                checked += 1;
            }
            if fast::available(SimdLevel::Avx2) {
                let mut got = vec![Eval::default(); idx.len()];
                let rows = fast::CandidateRows::Bank(&bank);
                fast::score_candidates(&cost, rows, &idx, &pose, steps, &mut got);
                assert_evals_close(&got, &want, 1e-4, &format!("fast {steps}"));
                check_packed(&cost, &bank, &idx, &pose, steps, &want);
            }
        }
    }
    assert!(checked >= 6);
}

/// The packed bank against its source: every kept value within half a unit of the bank's;
/// scoring the packed rows is bit for bit the fast kernel scoring the dequantised values; and
/// against the f32 bank's scores (`want`), the same collision flags and costs within 1e-3
/// relative (the rounding moves a state by at most 0.06 mm here).
fn check_packed(
    cost: &PathCost<'_>,
    bank: &TrajectoryBank,
    idx: &[usize],
    pose: &State,
    steps: usize,
    want: &[Eval],
) {
    let pb = fast::PackedBank::new(bank, steps);
    assert_eq!((pb.len(), pb.steps()), (bank.len(), steps));
    assert_eq!(pb.channel_stride() % fast::packed::PACK_STEPS, 0);
    let (pu, cu) = pb.units();
    // This bank reaches about 4 m: units of 0.12 mm.
    assert!(pu < 1.3e-4, "{pu}");
    let deq = pb.dequantised();
    let (sw, w) = (bank.steps() + 1, steps + 1);
    let local = bank.local_states();
    for i in 0..bank.len() {
        for (c, unit) in [(0, pu), (1, pu), (3, cu), (4, cu)] {
            for t in 0..w {
                let a = local[i * 5 * sw + c * sw + t];
                let b = deq[i * 5 * w + c * w + t];
                assert!((a - b).abs() <= 0.5001 * unit, "{i} {c} {t}: {a} vs {b}");
            }
        }
    }
    let mut got = vec![Eval::default(); idx.len()];
    let rows = fast::CandidateRows::Packed(&pb);
    fast::score_candidates(cost, rows, idx, pose, steps, &mut got);
    #[cfg(target_arch = "x86_64")]
    {
        let rows = fast::avx2::BankRows {
            local: &deq,
            bank_steps: steps,
        };
        let mut exact = vec![Eval::default(); idx.len()];
        // SAFETY: AVX2 + FMA are available (the caller checked); the indices are the bank's
        // and `steps` is the dequantised rows' horizon.
        unsafe { fast::avx2::score_rows(cost, &rows, idx, *pose, steps, &mut exact) };
        for (i, (a, b)) in got.iter().zip(&exact).enumerate() {
            assert_eq!(a.collided, b.collided, "packed {steps} {i}");
            assert_eq!(a.cost.to_bits(), b.cost.to_bits(), "packed {steps} {i}");
        }
    }
    assert_evals_close(&got, want, 1e-3, &format!("packed vs f32 {steps}"));
}

/// The same collision flags and costs within `rel` relative (absolute below 1).
pub(crate) fn assert_evals_close(got: &[Eval], want: &[Eval], rel: f32, what: &str) {
    assert_eq!(got.len(), want.len(), "{what}");
    for (i, (a, b)) in got.iter().zip(want).enumerate() {
        assert_eq!(a.collided, b.collided, "{what} {i}");
        assert!(
            (a.cost - b.cost).abs() <= rel * b.cost.abs().max(1.0),
            "{what} {i}: {} vs {}",
            a.cost,
            b.cost
        );
    }
}

/// The candidates a CU-MPPI tick reports are its draws placed at the tick's pose, whether
/// the scoring wrote them (a cost that sees controls) or they are placed when asked for.
#[test]
fn reported_candidates_are_the_draws_placed_at_the_pose() {
    let cm = scene();
    let cost = PathCost::new(&cm, &[4.0, 0.5, 0.0], &PathCostParams::default()).unwrap();
    let mut cfg = ControllerConfig::new(ControllerKind::CuMppi);
    cfg.cu.samples = 300;
    cfg.mppi.samples = 64;
    let b = bank();
    let mut c = cfg.build(Some(b.clone())).unwrap();
    let state = [0.3, -0.2, 0.4];
    let problem = Problem::new(&cost);
    c.step(&state, &problem).unwrap();
    let got = c.candidates().unwrap();
    assert_eq!(got.len(), 300);
    // Re-place every reported candidate from the bank: one of the bank's trajectories must
    // match it exactly, rotated and moved to the pose.
    let mut all = super::rollout::TrajBuffer::new(0, 15);
    let every: Vec<usize> = (0..b.len()).collect();
    b.place_prefix(&every, &state, 15, &mut all).unwrap();
    for i in 0..got.len() {
        let s = got.state(i, 15);
        assert!(
            (0..all.len()).any(|j| all.state(j, 15) == s && all.state(j, 1) == got.state(i, 1)),
            "candidate {i}"
        );
        let s0 = got.state(i, 0);
        assert!((0..3).all(|d| (s0[d] - state[d]).abs() < 1e-6), "{s0:?}");
    }
}

/// `cu.draw = "window"`: each tick's candidates are N consecutive bank entries (wrapping)
/// from a seeded random start, the same for the same seed; an unknown draw is refused.
#[test]
fn window_draw_takes_consecutive_bank_entries() {
    let cm = scene();
    let cost = PathCost::new(&cm, &[4.0, 0.5, 0.0], &PathCostParams::default()).unwrap();
    let b = bank();
    let mut cfg = ControllerConfig::new(ControllerKind::CuMppi);
    cfg.cu.samples = 250;
    cfg.cu.draw = CandidateDraw::Window;
    cfg.mppi.samples = 64;
    let state = [0.3, -0.2, 0.4];
    let mut all = super::rollout::TrajBuffer::new(0, 15);
    let every: Vec<usize> = (0..b.len()).collect();
    b.place_prefix(&every, &state, 15, &mut all).unwrap();
    let entry = |got: &super::rollout::TrajBuffer, i: usize| {
        (0..all.len())
            .find(|&j| (1..=15).all(|t| all.state(j, t) == got.state(i, t)))
            .unwrap_or_else(|| panic!("candidate {i} is no bank entry"))
    };
    let mut starts = Vec::new();
    for _ in 0..2 {
        let mut c = cfg.build(Some(b.clone())).unwrap();
        let mut first = Vec::new();
        for _tick in 0..3 {
            c.step(&state, &Problem::new(&cost)).unwrap();
            let got = c.candidates().unwrap();
            assert_eq!(got.len(), 250);
            let s0 = entry(got, 0);
            for i in [1, 100, 249] {
                assert_eq!(entry(got, i), (s0 + i) % b.len(), "candidate {i}");
            }
            first.push(s0);
        }
        starts.push(first);
    }
    assert_eq!(starts[0], starts[1], "same seed, same windows");
    assert!(
        starts[0].windows(2).any(|w| w[0] != w[1]),
        "{:?}",
        starts[0]
    );
    let e = ControllerConfig::from_toml(
        "kind = \"cu_mppi\"\n[cu]\ndraw = \"sideways\"\n",
        std::path::Path::new("x.toml"),
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("sideways") && e.contains("window"), "{e}");
}
