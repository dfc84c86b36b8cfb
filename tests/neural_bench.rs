//! Long runs, ignored by default: the shipped ks-coarse model and its uniformity figures.
//!
//! `NEURAL_EPOCHS=5 cargo test --release --test neural_bench -- --ignored --nocapture ship`

use cuniform::config::resolve;
use cuniform::dynamics::State;
use cuniform::levelset::LevelSets;
use cuniform::neural::{self, one_step_uniformity, Model, NeuralSampler, TrainConfig};
use cuniform::sampler::{Sampler, Trajectories, UniformSampler};
use std::path::Path;

/// Trajectory-based uniformity at every step: states hard-assigned to the cells of L_t, counted
/// per cell, `H / ln |L_t|` (states outside L_t dropped).
fn trajectory_uniformity(ls: &LevelSets, tr: &Trajectories) -> Vec<f64> {
    (1..=ls.steps().min(tr.steps))
        .map(|t| {
            let mut c = vec![0.0f64; ls.levels[t].len()];
            for i in 0..tr.n {
                let s = tr.state(i, t);
                if let Some(p) = ls.position(t, ls.system.grid.key(&s)) {
                    c[p] += 1.0;
                }
            }
            let total: f64 = c.iter().sum();
            let h: f64 = c
                .iter()
                .filter(|&&v| v > 0.0)
                .map(|&v| -(v / total) * (v / total).ln())
                .sum();
            h / (c.len() as f64).ln()
        })
        .collect()
}

#[test]
#[ignore]
fn ship_ks_coarse_model() {
    let epochs: usize = std::env::var("NEURAL_EPOCHS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(5);
    let sys = resolve("ks-coarse").unwrap();
    let ls = LevelSets::compute(&sys, true).unwrap();
    eprintln!("|L_t| = {:?}", ls.sizes());
    let cfg = TrainConfig {
        epochs,
        seed: 0,
        log: Some("models/neural-ks-coarse.log.jsonl".into()),
        ..TrainConfig::default()
    };
    let (model, report) = neural::train(&cfg, &ls, true).unwrap();
    let out = Path::new("models/neural-ks-coarse.safetensors");
    model.save(out).unwrap();
    for e in &report.epochs {
        eprintln!(
            "epoch {} loss {:.4} {:.1} s",
            e.epoch, e.total_loss, e.seconds
        );
    }
    let back = Model::load_for(out, &sys).unwrap();
    evaluate(&back, 20);
}

fn evaluate(model: &Model, steps: usize) {
    let sys = model.build_system().unwrap().with_steps(steps);
    let ls = LevelSets::compute(&sys, true).unwrap();
    let s = NeuralSampler::for_system(model.clone(), &sys).unwrap();
    let na = s.actions().len();
    let n = 20_000;
    let tn = s.sample(n, steps, 1).unwrap();
    let baseline_sys = {
        let mut c = sys.config.clone();
        c.actions.count = na;
        c.build().unwrap().with_steps(steps)
    };
    let tu = UniformSampler::new(&baseline_sys)
        .sample(n, steps, 1)
        .unwrap();
    let un = trajectory_uniformity(&ls, &tn);
    let uu = trajectory_uniformity(&ls, &tu);
    eprintln!("k   one-step(model) one-step(uniform)  traj(model) traj(uniform)  [N = {n}]");
    for k in 0..steps {
        let m = one_step_uniformity(&ls, k, s.actions(), &|st: &[State]| s.probs_batch(st));
        let u = one_step_uniformity(&ls, k, s.actions(), &|st: &[State]| {
            vec![1.0 / na as f32; st.len() * na]
        });
        eprintln!(
            "{:>2}->{:<2} {m:.4}          {u:.4}             {:.4}      {:.4}",
            k,
            k + 1,
            un[k],
            uu[k]
        );
    }
}

#[test]
#[ignore]
fn evaluate_shipped_model() {
    let m = Model::load(Path::new("models/neural-ks-coarse.safetensors")).unwrap();
    evaluate(&m, 20);
}
