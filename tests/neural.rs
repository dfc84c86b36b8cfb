//! Neural C-Uniform on tiny configs: training improves uniformity, models round-trip, the
//! sampler is reproducible and follows the dynamics.

use cuniform::config::{resolve, System};
use cuniform::dynamics::Dynamics;
use cuniform::levelset::LevelSets;
use cuniform::neural::{self, Model, NeuralSampler, Norm, PolicyActions, TrainConfig};
use cuniform::sampler::{Policy, Sampler};
use cuniform::Error;

fn quick(epochs: usize) -> TrainConfig {
    TrainConfig {
        epochs,
        lr: 2e-3,
        hidden: 64,
        ..TrainConfig::default()
    }
}

/// [`quick`] for the random walk: its cells are 0.02 apart, so a sharper kernel than the car's,
/// a matching cutoff, and 21 actions.
fn walk_config(epochs: usize) -> TrainConfig {
    TrainConfig {
        beta: 100.0,
        cutoff: 0.12,
        actions: PolicyActions {
            count: 21,
            min: None,
            max: None,
        },
        ..quick(epochs)
    }
}

fn random_walk() -> (System, LevelSets) {
    let sys = resolve("random-walk").unwrap().with_steps(3);
    let ls = LevelSets::compute(&sys, false).unwrap();
    (sys, ls)
}

#[test]
fn random_walk_training_raises_entropy_and_beats_uniform_actions() {
    let (_, ls) = random_walk();
    let cfg = walk_config(6);
    let (_, report) = neural::train(&cfg, &ls, false).unwrap();
    eprintln!("{report:#?}");
    let first = report.epochs.first().unwrap().total_loss;
    let best = report
        .epochs
        .iter()
        .map(|e| e.total_loss)
        .fold(f64::MAX, f64::min);
    assert!(best < first, "loss {first} -> {best}");
    // Transition 0 is already uniform under uniform actions; the later ones must improve.
    for (i, &k) in report.transitions.iter().enumerate() {
        let (m, b) = (report.final_one_step[i], report.baseline_one_step[i]);
        if k > 0 {
            assert!(m > b, "L{k}->L{}: model {m} vs uniform {b}", k + 1);
        }
    }
}

#[test]
fn coarse_bicycle_training_beats_uniform_actions() {
    let sys = resolve("ks-coarse").unwrap().with_steps(4);
    let ls = LevelSets::compute(&sys, false).unwrap();
    let cfg = TrainConfig {
        actions: PolicyActions {
            count: 13,
            min: None,
            max: None,
        },
        ..quick(4)
    };
    let (model, report) = neural::train(&cfg, &ls, false).unwrap();
    eprintln!(
        "final {:?}\nbaseline {:?}",
        report.final_one_step, report.baseline_one_step
    );
    assert_eq!(report.transitions, vec![0, 1, 2, 3]);
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let (m, b) = (
        mean(&report.final_one_step),
        mean(&report.baseline_one_step),
    );
    assert!(m > b, "mean one-step uniformity: model {m} vs uniform {b}");
    let soft_first: f64 = report
        .levels
        .iter()
        .filter(|r| r.epoch == 0)
        .map(|r| r.soft_uniformity)
        .sum();
    let soft_best: f64 = report
        .levels
        .iter()
        .filter(|r| r.epoch == report.best_epoch)
        .map(|r| r.soft_uniformity)
        .sum();
    assert!(
        soft_best >= soft_first,
        "soft entropy {soft_first} -> {soft_best}"
    );
    assert_eq!(model.meta.trained_steps, 4);
    assert!(!model.meta.uniform_first);
}

fn tiny_model(norm: Norm) -> Model {
    let sys = resolve("ks-coarse").unwrap().with_steps(2);
    let ls = LevelSets::compute(&sys, false).unwrap();
    let cfg = TrainConfig {
        norm,
        train_first: norm == Norm::Layer,
        evaluate: false,
        hidden: 16,
        actions: PolicyActions {
            count: 7,
            min: None,
            max: None,
        },
        ..quick(1)
    };
    neural::train(&cfg, &ls, false).unwrap().0
}

#[test]
fn model_round_trips_and_rejects_mismatches() {
    let dir = tempfile::tempdir().unwrap();
    for norm in [Norm::Layer, Norm::Batch] {
        let model = tiny_model(norm);
        let path = dir.path().join("m.safetensors");
        model.save(&path).unwrap();
        let back = Model::load(&path).unwrap();
        assert_eq!(back, model);
        let a = NeuralSampler::new(model).unwrap();
        let b = NeuralSampler::new(back).unwrap();
        let states = [[0.1, -0.2, 0.3], [0.5, 0.4, -1.0]];
        assert_eq!(a.probs_batch(&states), b.probs_batch(&states));
    }
    let model = tiny_model(Norm::Layer);
    let path = dir.path().join("m.safetensors");
    model.save(&path).unwrap();

    // Different dynamics than requested.
    let rw = resolve("random-walk").unwrap();
    let e = Model::load_for(&path, &rw).unwrap_err();
    assert!(
        matches!(e, Error::Mismatch(_)) && e.to_string().contains("dynamics"),
        "{e}"
    );
    // Same dynamics: fine (grid and horizon may differ).
    Model::load_for(&path, &resolve("ks").unwrap()).unwrap();

    // Wrong version.
    let bytes = std::fs::read(&path).unwrap();
    let text = String::from_utf8_lossy(&bytes).into_owned();
    assert!(text.contains("\"format_version\":\"1\""));
    let bad = dir.path().join("v.safetensors");
    let swapped: Vec<u8> = replace(
        &bytes,
        b"\"format_version\":\"1\"",
        b"\"format_version\":\"9\"",
    );
    std::fs::write(&bad, swapped).unwrap();
    let e = Model::load(&bad).unwrap_err();
    assert!(e.to_string().contains("version 9"), "{e}");

    // Wrong shapes: metadata claims another hidden width.
    let swapped = replace(&bytes, b"\\\"hidden\\\":16", b"\\\"hidden\\\":17");
    assert_ne!(swapped, bytes, "metadata holds the hidden width");
    std::fs::write(&bad, swapped).unwrap();
    let e = Model::load(&bad).unwrap_err();
    assert!(e.to_string().contains("shape"), "{e}");

    // Not a model at all.
    std::fs::write(&bad, b"hello").unwrap();
    assert!(matches!(Model::load(&bad), Err(Error::Format { .. })));
}

fn replace(hay: &[u8], from: &[u8], to: &[u8]) -> Vec<u8> {
    assert_eq!(from.len(), to.len());
    let mut out = hay.to_vec();
    if let Some(i) = hay.windows(from.len()).position(|w| w == from) {
        out[i..i + from.len()].copy_from_slice(to);
    }
    out
}

#[test]
fn sampler_is_reproducible_follows_dynamics_and_extrapolates() {
    let model = tiny_model(Norm::Layer);
    let sys = model.build_system().unwrap();
    let s = NeuralSampler::new(model).unwrap();
    assert_eq!(s.name(), "neural");
    let steps = 6; // trained on 2
    let a = s.sample(1500, steps, 3).unwrap();
    assert_eq!(a, s.sample(1500, steps, 3).unwrap());
    assert_ne!(a, s.sample(1500, steps, 4).unwrap());
    for i in [0, 777, 1499] {
        let st = a.states_of(i);
        assert_eq!(st[0], [0.0; 3]);
        for (t, &u) in a.actions_of(i).iter().enumerate() {
            assert!(s.actions().contains(&u));
            assert_eq!(sys.model.step(&st[t], u, sys.dt), st[t + 1]);
        }
    }
    let mut p = vec![0.0; s.actions().len()];
    s.probs(3, &[0.2, 0.1, 0.4], &mut p);
    assert!((p.iter().sum::<f64>() - 1.0).abs() < 1e-5);
    assert!(s.sample(0, 3, 0).is_err());
}

#[test]
fn faithful_model_draws_the_first_action_uniformly() {
    let model = tiny_model(Norm::Batch);
    assert!(model.meta.uniform_first);
    let s = NeuralSampler::new(model).unwrap();
    let mut p = vec![0.0; 7];
    s.probs(0, &[0.0; 3], &mut p);
    assert!(p.iter().all(|&v| (v - 1.0 / 7.0).abs() < 1e-12));
    let t = s.sample(7000, 1, 0).unwrap();
    for &u in s.actions() {
        let n = t.actions.iter().filter(|&&a| a == u).count();
        assert!((800..1200).contains(&n), "{n}");
    }
}

#[test]
fn grid_assignment_trains_the_car_and_the_planar_walk() {
    use cuniform::neural::{Assignment, Objective};
    let sys = resolve("ks-coarse").unwrap().with_steps(4);
    let ls = LevelSets::compute(&sys, false).unwrap();
    let cfg = TrainConfig {
        assignment: Assignment::Grid,
        lattice_budget: 100_000,
        actions: PolicyActions {
            count: 13,
            min: None,
            max: None,
        },
        ..quick(4)
    };
    let (_, report) = neural::train(&cfg, &ls, false).unwrap();
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let (m, b) = (
        mean(&report.final_one_step),
        mean(&report.baseline_one_step),
    );
    eprintln!("grid: model {m} vs uniform {b}");
    assert!(m > b, "mean one-step uniformity: model {m} vs uniform {b}");
    for r in &report.levels {
        assert!(r.refreshes >= 2 && r.lattice_nodes > 0, "{r:?}");
        assert!(r.loss.is_finite() && r.loss < 0.0);
    }
    // The mass-conserving objective runs on the lattice too.
    let mass = TrainConfig {
        objective: Objective::Mass,
        ..cfg.clone()
    };
    let (_, report) = neural::train(&mass, &ls, false).unwrap();
    assert!(report.levels.iter().all(|r| r.loss.is_finite()));
    // Planar system: a 2-D lattice.
    let (_, ls) = random_walk();
    let walk = TrainConfig {
        assignment: Assignment::Grid,
        ..walk_config(3)
    };
    let (_, report) = neural::train(&walk, &ls, false).unwrap();
    assert!(report
        .levels
        .iter()
        .all(|r| r.loss.is_finite() && r.loss < 0.0));
}

#[test]
fn shipped_models_load_for_both_bicycle_grids_and_sample() {
    for (file, system) in [
        ("models/neural-ks-coarse.safetensors", "ks-coarse"),
        ("models/neural-ks.safetensors", "ks"),
        (
            "models/neural-ks-coarse-states.safetensors",
            "ks-coarse-states",
        ),
    ] {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(file);
        let sys = resolve(system).unwrap();
        let model = Model::load_for(&path, &sys).unwrap();
        assert_eq!(model.meta.trained_steps, 15, "{file}");
        assert_eq!(model.meta.actions.len(), 45, "{file}");
        // The policy extrapolates to 4 s; every probability row is a distribution.
        let sampler = NeuralSampler::for_system(model, &sys.with_steps(20)).unwrap();
        let t = sampler.sample(8, 20, 3).unwrap();
        assert_eq!((t.n, t.steps), (8, 20));
        assert!(t.states.iter().flatten().all(|v| v.is_finite()));
        let probs = sampler.probs_batch(&[[0.0; 3], [1.0, 0.5, 0.3]]);
        for row in probs.chunks(45) {
            assert!((row.iter().sum::<f32>() - 1.0).abs() < 1e-4, "{file}");
        }
    }
    // The paper-grid model was trained with the grid assignment; its metadata says so.
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("models/neural-ks.safetensors");
    let m = Model::load(&path).unwrap();
    assert_eq!(m.meta.train.assignment, neural::Assignment::Grid);
}

#[test]
fn batch_local_counts_train_the_first_level_and_are_recorded() {
    // ks-coarse cut to 3 steps, two epochs: L_0 -> L_1 on per-batch counts (its source level is
    // one cell) uses the exact sparse assignment even in a grid run, and trains.
    let sys = resolve("ks-coarse").unwrap().with_steps(3);
    let ls = LevelSets::compute(&sys, false).unwrap();
    let cfg = TrainConfig {
        batch_counts_below: 1,
        assignment: neural::Assignment::Grid,
        max_batches: Some(40),
        ..quick(2)
    };
    let (model, report) = neural::train(&cfg, &ls, false).unwrap();
    assert_eq!(model.meta.train.batch_counts_below, 1);
    let first = report.levels.iter().find(|l| l.level == 0).unwrap();
    // The per-batch level ran on the sparse index (no lattice), the later ones on lattices.
    assert_eq!(first.lattice_nodes, 0);
    assert!(report
        .levels
        .iter()
        .any(|l| l.level > 0 && l.lattice_nodes > 0));
    let (m, b) = (report.final_one_step[0], report.baseline_one_step[0]);
    eprintln!("L0->L1: model {m} vs uniform {b}");
    assert!(
        m.is_finite() && m > 0.8 * b,
        "L0->L1: model {m} vs uniform {b}"
    );
}

#[test]
fn padding_target_sets_the_samples_per_level() {
    // ks-coarse cut to 6 steps: |L_k| = 1, then tens to thousands. The release pads every
    // source level to the largest one; `pad_to` pads to a fixed target and leaves bigger levels
    // whole.
    let sys = resolve("ks-coarse").unwrap().with_steps(6);
    let ls = LevelSets::compute(&sys, false).unwrap();
    let batches = |pad_to: Option<usize>| {
        let cfg = TrainConfig {
            pad_to,
            evaluate: false,
            ..quick(1)
        };
        let (model, report) = neural::train(&cfg, &ls, false).unwrap();
        assert_eq!(model.meta.train.pad_to, pad_to);
        report
            .levels
            .iter()
            .map(|l| (l.level, l.batches))
            .collect::<Vec<_>>()
    };
    let largest = (0..6).map(|k| ls.levels[k].len()).max().unwrap();
    let target = largest / 4;
    assert!(target > 2 * 64, "{target}");
    let full = batches(None);
    let small = batches(Some(target));
    for (&(k, b_full), &(_, b_small)) in full.iter().zip(&small) {
        let n = ls.levels[k].len();
        // Padded levels hold |L_k| (1 + round((P - |L_k|) / |L_k|)) states, within |L_k| / 2
        // of P; bigger ones hold themselves.
        let expect = |p: usize| {
            if p > n {
                n * (1 + ((p - n) as f64 / n as f64).round_ties_even() as usize)
            } else {
                n
            }
        };
        let want_full = expect(largest).div_ceil(64);
        assert!(
            b_full.abs_diff(want_full) <= 1,
            "L_{k}: {b_full} vs {want_full}"
        );
        let want = expect(target).div_ceil(64);
        assert!(
            b_small.abs_diff(want) <= 1,
            "L_{k}: {b_small} batches vs {want}"
        );
    }
    let total = |v: &[(usize, usize)]| v.iter().map(|x| x.1).sum::<usize>();
    assert!(total(&small) * 2 < total(&full));
}

/// A small car with speed as a control, reverse included (7 steering angles x 3 speeds).
const SPEED_CAR: &str = "[dynamics]\nmodel = \"bicycle\"\nwheelbase = 0.324\n\
     [actions]\nmin = -30.0\nmax = 30.0\ncount = 7\nspeeds = [-1.0, 0.5, 1.0]\n\
     [time]\ndt = 0.2\nhorizon = 0.8\n\
     [grid]\ncell_x = 0.1\ncell_y = 0.1\nheading_bins = 40\n";

#[test]
fn speed_controlled_policy_covers_the_product_set_and_beats_uniform_actions() {
    let sys = System::from_toml(SPEED_CAR).unwrap();
    let ls = LevelSets::compute(&sys, false).unwrap();
    let cfg = TrainConfig {
        actions: PolicyActions {
            count: 7,
            min: None,
            max: None,
        },
        ..quick(4)
    };
    let (model, report) = neural::train(&cfg, &ls, false).unwrap();
    assert_eq!(model.action_count(), 21);
    assert_eq!(model.meta.speeds, sys.speeds);
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let (m, b) = (
        mean(&report.final_one_step),
        mean(&report.baseline_one_step),
    );
    eprintln!(
        "final {:?}\nbaseline {:?}",
        report.final_one_step, report.baseline_one_step
    );
    assert!(m > b, "mean one-step uniformity: model {m} vs uniform {b}");

    // The file round-trips with its speeds; the sampler draws control vectors of the product
    // set and its states are the vehicle's own steps.
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("speed.safetensors");
    model.save(&path).unwrap();
    let back = Model::load_for(&path, &sys).unwrap();
    assert_eq!(back, model);
    let s = NeuralSampler::for_system(back, &sys).unwrap();
    let t = s.sample(600, 4, 1).unwrap();
    assert_eq!(t.dims, 2);
    let (_, set) = sys.control_set();
    let vehicle = sys.vehicle.unwrap();
    let mut reversed = 0;
    for i in 0..t.n {
        let st = t.states_of(i);
        for (k, u) in t.actions_of(i).chunks(2).enumerate() {
            assert!(set.chunks(2).any(|c| c == u), "{u:?} is not an action");
            assert_eq!(vehicle.step(&st[k], u, sys.dt), st[k + 1]);
            reversed += (u[1] < 0.0) as usize;
        }
    }
    assert!(reversed > 0, "the policy never reverses");

    // Another speed set, or the constant-speed car, is a mismatch naming both.
    let other = System::from_toml(&SPEED_CAR.replace("-1.0, 0.5, 1.0", "-1.0, 1.0")).unwrap();
    let e = Model::load_for(&path, &other).unwrap_err();
    assert!(
        matches!(e, Error::Mismatch(_)) && e.to_string().contains("speeds"),
        "{e}"
    );
    let e = Model::load_for(&path, &resolve("ks").unwrap()).unwrap_err();
    assert!(matches!(e, Error::Mismatch(_)), "{e}");
}

#[test]
fn corrupted_models_are_refused_by_content() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("m.safetensors");
    let model = tiny_model(Norm::Layer);
    model.save(&path).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let bad = dir.path().join("bad.safetensors");
    let load = |b: &[u8]| {
        std::fs::write(&bad, b).unwrap();
        Model::load(&bad).unwrap_err().to_string()
    };
    // One NaN weight (the last f32 of the data section).
    let mut nan = bytes.clone();
    let n = nan.len();
    nan[n - 4..].copy_from_slice(&f32::NAN.to_le_bytes());
    assert!(load(&nan).contains("non-finite weight"), "{}", load(&nan));
    // One flipped bit in a weight: finite, but the hash no longer matches.
    let mut flip = bytes.clone();
    flip[n - 3] ^= 0x01;
    assert!(load(&flip).contains("content hash"), "{}", load(&flip));
    // No hash at all.
    let unhashed = replace(&bytes, b"\"content_hash\"", b"\"content_hasx\"");
    assert_ne!(unhashed, bytes);
    assert!(load(&unhashed).contains("no `content_hash`"));
    // Policy actions beyond the steering limits, saved with a valid hash.
    for a in [100.0, 1e308, -0.6] {
        let mut wide = model.clone();
        wide.meta.actions[0] = a;
        wide.save(&bad).unwrap();
        let e = Model::load(&bad).unwrap_err().to_string();
        assert!(e.contains("meta.actions"), "{a}: {e}");
    }
}

#[test]
fn shipped_models_carry_a_valid_content_hash() {
    for name in ["neural-ks-coarse", "neural-ks-coarse-faithful", "neural-ks"] {
        let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("models")
            .join(format!("{name}.safetensors"));
        let text = String::from_utf8_lossy(&std::fs::read(&p).unwrap()).into_owned();
        assert!(text.contains("content_hash"), "{name}");
        Model::load(&p).unwrap_or_else(|e| panic!("{name}: {e}"));
    }
}
