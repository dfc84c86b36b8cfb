//! Long runs by hand (they print figures and check nothing, so they are not tests): training the
//! shipped ks-coarse model and its uniformity figures.
//!
//! `NEURAL_EPOCHS=5 cargo run --release --example neural_measure -- ship` writes the model and
//! its log to `NEURAL_OUT` (default `target/models`, never the committed `models/`; set
//! `NEURAL_OUT=models` to replace the shipped files on purpose).

use cuniform::config::resolve;
use cuniform::dynamics::State;
use cuniform::levelset::LevelSets;
use cuniform::neural::{self, one_step_uniformity, Model, NeuralSampler, Objective, TrainConfig};
use cuniform::sampler::{Sampler, Trajectories, UniformSampler};
use std::path::Path;

/// Trajectory-based uniformity at every step: states hard-assigned to the cells of L_t, counted
/// per cell, `H / ln |L_t|` (states outside L_t dropped).
fn trajectory_uniformity(ls: &LevelSets, tr: &Trajectories) -> Vec<(f64, f64)> {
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
            (h / (c.len() as f64).ln(), total / tr.n as f64)
        })
        .collect()
}

/// `ln(#cells of L_{k+1} reachable from the centres of L_k with `actions`) / ln |L_{k+1}|`: the
/// best one-step uniformity any policy can reach on the centre-based metric.
fn one_step_cap(ls: &LevelSets, k: usize, actions: &[f64]) -> f64 {
    use cuniform::dynamics::Dynamics;
    let sys = &ls.system;
    let mut hit = vec![false; ls.levels[k + 1].len()];
    let mut ys = vec![[0.0; 3]; actions.len()];
    for c in ls.centers(k) {
        sys.model.step_all(&c, actions, sys.dt, &mut ys);
        for y in &ys {
            if let Some(p) = ls.position(k + 1, sys.grid.key(y)) {
                hit[p] = true;
            }
        }
    }
    let n = hit.iter().filter(|&&h| h).count() as f64;
    n.ln() / (hit.len() as f64).ln()
}

fn ship_ks_coarse_model() {
    let epochs: usize = std::env::var("NEURAL_EPOCHS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(5);
    let name = std::env::var("NEURAL_NAME").unwrap_or_else(|_| "neural-ks-coarse".into());
    let objective = match std::env::var("NEURAL_OBJECTIVE").as_deref() {
        Ok("mass") => Objective::Mass,
        _ => Objective::Paper,
    };
    let dir = std::env::var("NEURAL_OUT").unwrap_or_else(|_| "target/models".into());
    std::fs::create_dir_all(&dir).unwrap();
    let sys = resolve("ks-coarse").unwrap();
    let ls = LevelSets::compute(&sys, true).unwrap();
    eprintln!("|L_t| = {:?}", ls.sizes());
    // NEURAL_FAITHFUL=1: the reference's BatchNorm and uniform first action.
    let base = if std::env::var("NEURAL_FAITHFUL").is_ok_and(|v| v == "1") {
        TrainConfig::faithful()
    } else {
        TrainConfig::default()
    };
    let cfg = TrainConfig {
        epochs,
        seed: 0,
        objective,
        log: Some(format!("{dir}/{name}.log.jsonl").into()),
        ..base
    };
    let (model, report) = neural::train(&cfg, &ls, true).unwrap();
    let out = format!("{dir}/{name}.safetensors");
    let out = Path::new(&out);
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
    let t0 = std::time::Instant::now();
    let tn = s.sample(n, steps, 1).unwrap();
    eprintln!(
        "sampled {n} x {steps} steps in {:.3} s",
        t0.elapsed().as_secs_f64()
    );
    let t0 = std::time::Instant::now();
    s.sample(1000, 15, 2).unwrap();
    eprintln!(
        "sampled 1000 x 15 steps in {:.4} s",
        t0.elapsed().as_secs_f64()
    );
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
    eprintln!(
        "k      one-step: model  uniform  cap    trajectory: model  uniform   in L_t: model  uniform  [N = {n}]"
    );
    for k in 0..steps {
        let m = one_step_uniformity(&ls, k, s.actions(), &|st: &[State]| s.probs_batch(st));
        let u = one_step_uniformity(&ls, k, s.actions(), &|st: &[State]| {
            vec![1.0 / na as f32; st.len() * na]
        });
        let cap = one_step_cap(&ls, k, s.actions());
        eprintln!(
            "{:>2}->{:<2}          {m:.4}  {u:.4}  {cap:.4}             {:.4}  {:.4}           {:.3}    {:.3}",
            k,
            k + 1,
            un[k].0,
            uu[k].0,
            un[k].1,
            uu[k].1
        );
    }
}

fn evaluate_shipped_model() {
    let name = std::env::var("NEURAL_NAME").unwrap_or_else(|_| "neural-ks-coarse".into());
    let m = Model::load(Path::new(&format!("models/{name}.safetensors"))).unwrap();
    evaluate(&m, 20);
}

/// Per-batch cost at the paper grid (0.03 m, 60 bins) on its largest transition, L_14 -> L_15:
/// `cargo run --release --example neural_measure -- paper-grid`.
fn paper_grid_batch_timing() {
    let sys = resolve("ks").unwrap();
    let t0 = std::time::Instant::now();
    let ls = LevelSets::compute(&sys, true).unwrap();
    eprintln!(
        "level sets in {:.1} s: {:?}",
        t0.elapsed().as_secs_f64(),
        ls.sizes()
    );
    let batches = 20;
    for k in [13, 14] {
        let cfg = TrainConfig {
            epochs: 1,
            levels: Some(vec![k]),
            max_batches: Some(batches),
            evaluate: false,
            ..TrainConfig::default()
        };
        let (_, report) = neural::train(&cfg, &ls, false).unwrap();
        let r = &report.levels[0];
        let per_batch = (r.pairs_seconds + r.step_seconds) / r.batches as f64;
        let full = ls.levels[14].len().div_ceil(64);
        eprintln!(
            "L_{k} -> L_{}: {} batches, {:.1} neighbours per next state, pairs {:.3} s/batch, \
             network {:.4} s/batch; a full level is {full} batches = {:.0} s, \
             an epoch of 15 levels about {:.0} s",
            k + 1,
            r.batches,
            r.mean_neighbours,
            r.pairs_seconds / r.batches as f64,
            r.step_seconds / r.batches as f64,
            per_batch * full as f64,
            per_batch * full as f64 * 15.0
        );
    }
}

fn main() {
    let which = std::env::args().nth(1).unwrap_or_default();
    match which.as_str() {
        "ship" => ship_ks_coarse_model(),
        "evaluate" => evaluate_shipped_model(),
        "paper-grid" => paper_grid_batch_timing(),
        _ => {
            eprintln!(
                "usage: cargo run --release --example neural_measure -- <ship|evaluate|paper-grid>"
            );
            std::process::exit(2);
        }
    }
}
