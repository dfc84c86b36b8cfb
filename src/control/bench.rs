//! Timing of the control step on a fixed costmap scene (used by `cuniform bench` and for the
//! figures in the docs).
//!
//! The scene is a 12 m x 12 m costmap at 0.05 m with a field of circular obstacles and a goal
//! 9 m ahead; the robot runs in closed loop (bicycle stepped at 0.1 s with each command) and
//! restarts from the start pose when it reaches the goal or collides, so warm starts and bank
//! placements are realistic. Only [`Controller::step`] is timed.
//!
//! Every per-sample-step figure divides by the same count, `rollouts_per_step x T`, where
//! `rollouts_per_step` counts trajectories rolled out through the dynamics: for the CU
//! variants the MPPI samples and the previous optimum, not the placed bank candidates (those
//! are `placed_per_step`); for SVG-MPPI every stage (guides, their gradient samples and the
//! final batch). The parts (noise, rollout + cost, weights + update, candidate placement /
//! guide transport, and the rest) add up to the full step.
//!
//! The CU variants use a real C-Uniform bank by default: the shipped Neural C-Uniform model
//! (`models/neural-ks-coarse.safetensors`) when the `neural` feature is on, a uniform-action
//! bank otherwise; `bank` in the report names it.
use super::noise::NoiseRng;
use super::{CandidateDraw, Controller, ControllerConfig, ControllerKind, Problem};
use crate::cost::Cost;
use crate::dynamics::State;
use crate::error::{Error, Result};
use crate::sampler::BankSource;
use crate::simd::SimdLevel;
use crate::world::{Circle, Costmap, InflationParams};
use serde::Serialize;
use std::time::Instant;

/// What to time.
#[derive(Debug, Clone, PartialEq)]
pub struct BenchSpec {
    /// Controller kind.
    pub controller: ControllerKind,
    /// MPPI-stage samples K (SVG-MPPI: its final-stage samples).
    pub samples: usize,
    /// CU candidates N drawn from the bank (CU variants only).
    pub cu_samples: usize,
    /// Horizon T.
    pub steps: usize,
    /// Timed control steps.
    pub iters: usize,
    /// Untimed warm-up steps.
    pub warmup: usize,
    /// Trajectories in the bank (CU variants).
    pub bank_size: usize,
    /// Where the CU variants' bank comes from.
    pub bank: BankSource,
    /// Seed.
    pub seed: u64,
    /// Noise generator of the MPPI stage.
    pub noise_rng: NoiseRng,
    /// SIMD level (`None` = [`SimdLevel::current`]).
    pub simd: Option<SimdLevel>,
    /// How the CU variants draw their candidates from the bank.
    pub draw: CandidateDraw,
    /// `cu.packed`: CU variants on the fast path score from the packed bank.
    pub packed: bool,
}

/// The default bank of the benchmark: the shipped Neural C-Uniform model with the `neural`
/// feature, else uniform actions.
pub fn default_bank() -> BankSource {
    if cfg!(feature = "neural") {
        BankSource::Neural(crate::sampler::shipped_model())
    } else {
        BankSource::Uniform
    }
}

/// A short name of a bank source for reports.
pub fn bank_name(b: &BankSource) -> String {
    match b {
        BankSource::Uniform => "uniform".into(),
        BankSource::Flow { spread } => format!("flow ({spread:?})"),
        BankSource::Neural(p) => format!("neural ({})", p.display()),
        BankSource::File(p) => format!("file ({})", p.display()),
    }
}

impl Default for BenchSpec {
    /// CU-MPPI, 2500 C-Uniform + 2500 MPPI samples x 15 steps, 200 timed steps.
    fn default() -> Self {
        Self {
            controller: ControllerKind::CuMppi,
            samples: 2500,
            cu_samples: 2500,
            steps: 15,
            iters: 200,
            warmup: 10,
            bank_size: 5000,
            bank: default_bank(),
            seed: 0,
            noise_rng: NoiseRng::default(),
            simd: None,
            draw: CandidateDraw::Random,
            packed: true,
        }
    }
}

/// Timing summary (JSON keys as documented for the CLI).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BenchReport {
    /// Controller name.
    pub controller: String,
    /// Median step time (ms).
    pub median_ms: f64,
    /// 99th-percentile step time (ms).
    pub p99_ms: f64,
    /// Slowest step (ms).
    pub max_ms: f64,
    /// Mean step time (ms).
    pub mean_ms: f64,
    /// Median step time divided by (rollouts per step x T), ns: the whole controller.
    pub ns_per_sample_step: f64,
    /// Median of the main batch's noise + rollout + cost time per sample-step, ns (per main
    /// batch sample).
    pub rollout_ns_per_sample_step: f64,
    /// Parts of the median step, ns per (rollouts per step x T): they add up to
    /// `ns_per_sample_step` (each is the median over steps, so the sum is close, not exact).
    pub parts: BenchParts,
    /// Median nominal-selection time (CU bank stage / SVG guides), ms.
    pub select_median_ms: f64,
    /// Trajectories rolled out through the dynamics per step (all stages; CU: MPPI samples
    /// and the previous optimum; SVG: guides, gradient samples and the final batch).
    pub rollouts_per_step: usize,
    /// CU variants: bank trajectories placed and scored per step (not rolled out).
    pub placed_per_step: usize,
    /// Horizon T.
    pub steps: usize,
    /// Timed steps.
    pub iters: usize,
    /// Mean CPU time per step (ms, process user + system, Linux only, 10 ms tick resolution
    /// over the whole run): on a loaded machine this is the figure that is not inflated by
    /// preemption.
    pub cpu_mean_ms: Option<f64>,
    /// Load average (1 min) when the run ended, Linux only.
    pub load_avg: Option<f64>,
    /// rayon threads used.
    pub threads: usize,
    /// SIMD level of the rollout engine.
    pub simd: String,
    /// Whether the main batch ran the fused SIMD rollout + cost (the cost is the paper's J
    /// and the level is not `reference`).
    pub fused: bool,
    /// Noise generator.
    pub noise_rng: NoiseRng,
    /// Whether the noise was drawn inside the fused rollout (ARS on the AES kernels): its
    /// time is then part of `parts.rollout_cost` and `parts.noise` is 0.
    pub noise_in_rollout: bool,
    /// The CU bank's source (`None` for the other controllers).
    pub bank: Option<String>,
    /// How the CU candidates were drawn (`None` for the other controllers).
    pub draw: Option<CandidateDraw>,
    /// Whether the CU candidates were scored from the packed bank (the fast path with
    /// `cu.packed`; `None` for the other controllers).
    pub packed: Option<bool>,
}

/// The parts of a step, ns per sample-step (see [`BenchReport::parts`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Default)]
pub struct BenchParts {
    /// Noise and clamped controls of the main batch.
    pub noise: f64,
    /// Rollout and cost of the main batch.
    pub rollout_cost: f64,
    /// Softmax weights and the control update.
    pub update: f64,
    /// CU: bank draw, candidate placement and scoring, argmin; SVG: guide transport.
    pub select: f64,
    /// Everything else in the step (recording the solution, warm start).
    pub other: f64,
}

/// Process CPU time (user + system) in seconds from `/proc/self/stat`.
fn process_cpu_s() -> Option<f64> {
    let t = std::fs::read_to_string("/proc/self/stat").ok()?;
    let f: Vec<&str> = t.rsplit(')').next()?.split_whitespace().collect();
    let u: f64 = f.get(11)?.parse().ok()?;
    let s: f64 = f.get(12)?.parse().ok()?;
    Some((u + s) / 100.0)
}

fn load_avg() -> Option<f64> {
    std::fs::read_to_string("/proc/loadavg")
        .ok()?
        .split_whitespace()
        .next()?
        .parse()
        .ok()
}

/// The benchmark scene: costmap, start pose and goal.
pub fn scene() -> Result<(Costmap, State, State)> {
    let mut circles = Vec::new();
    for (i, &(x, y)) in [
        (2.0, 0.3),
        (3.5, -1.2),
        (4.2, 1.4),
        (5.5, 0.0),
        (6.8, -1.6),
        (7.2, 1.2),
        (3.0, 2.8),
        (6.0, -3.0),
    ]
    .iter()
    .enumerate()
    {
        circles.push(Circle {
            x,
            y,
            r: 0.35 + 0.05 * (i % 3) as f64,
        });
    }
    let cm = Costmap::from_circles(
        &circles,
        -2.0,
        -6.0,
        0.05,
        240,
        240,
        &InflationParams::default(),
    )?;
    Ok((cm, [0.0, 0.0, 0.0], [9.0, 0.0, 0.0]))
}

/// The benchmark scene and problem as JSON, for peer implementations (`benches/peers/`): the
/// costmap (origin, resolution, size, outside cost, row-major cells), start, goal, the MPPI
/// parameters, the vehicle and J's parameters of the default configuration at horizon `steps`.
pub fn scene_json(steps: usize) -> Result<serde_json::Value> {
    let (cm, start, goal) = scene()?;
    let cfg = ControllerConfig::new(ControllerKind::Mppi);
    let (w, h) = cm.size();
    let (ox, oy) = cm.origin();
    Ok(serde_json::json!({
        "costmap": {
            "origin": [ox, oy],
            "resolution": cm.resolution(),
            "width": w,
            "height": h,
            "outside_cost": cm.outside_cost(),
            "cells": cm.cells(),
        },
        "start": start,
        "goal": goal,
        "steps": steps,
        "dt": cfg.model.dt,
        "control_period": cfg.model.control_period,
        "vehicle": cfg.rollout_model()?.vehicle,
        "mppi": cfg.mppi,
        "cost": cfg.cost,
    }))
}

fn quantile(sorted: &[f64], q: f64) -> f64 {
    let i = ((sorted.len() as f64 - 1.0) * q).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

/// Run the benchmark.
pub fn run(spec: &BenchSpec) -> Result<BenchReport> {
    crate::limits::count("bench --iters", spec.iters, crate::limits::MAX_BENCH_ITERS)?;
    crate::limits::count("bench --steps", spec.steps, super::config::MAX_STEPS)?;
    crate::limits::count("bench --samples", spec.samples, super::config::MAX_SAMPLES)?;
    if spec.cu_samples > super::config::MAX_SAMPLES || spec.bank_size > super::config::MAX_SAMPLES {
        return Err(Error::Input(format!(
            "bench --cu-samples ({}) and the bank size ({}) must be at most {}",
            spec.cu_samples,
            spec.bank_size,
            super::config::MAX_SAMPLES
        )));
    }
    let mut cfg = ControllerConfig::new(spec.controller);
    cfg.seed = spec.seed;
    cfg.model.steps = spec.steps;
    cfg.mppi.samples = spec.samples;
    cfg.svg.samples = spec.samples;
    cfg.cu.samples = spec.cu_samples;
    cfg.mppi.noise_rng = spec.noise_rng;
    cfg.mppi.simd = spec.simd;
    cfg.cu.draw = spec.draw;
    cfg.cu.packed = spec.packed;
    let cu = matches!(
        spec.controller,
        ControllerKind::CuMppi | ControllerKind::CuLogMppi
    );
    let bank = if cu {
        Some(spec.bank.build(
            spec.bank_size.max(spec.cu_samples).max(1),
            spec.steps,
            spec.seed,
        )?)
    } else {
        None
    };
    let mut ctl: Box<dyn Controller> = cfg.build(bank)?;
    let (cm, start, goal) = scene()?;
    let plan = cfg.cost.prepare()?;
    let cost = plan.build(&cm, &goal)?;
    let problem = Problem::new(&cost);
    let plant = ctl.model().vehicle;
    let mut state = start;
    let mut times = Vec::with_capacity(spec.iters);
    let mut rollout = Vec::with_capacity(spec.iters);
    let mut select = Vec::with_capacity(spec.iters);
    let mut part: Vec<Vec<f64>> = (0..5).map(|_| Vec::with_capacity(spec.iters)).collect();
    let mut rollouts = 0;
    let mut placed = 0;
    let mut packed = false;
    let mut noise_in_rollout = false;
    let mut cpu0 = None;
    for i in 0..spec.warmup + spec.iters {
        if i == spec.warmup {
            cpu0 = process_cpu_s();
        }
        let t0 = Instant::now();
        let cmd = ctl.step(&state, &problem)?;
        let dt = t0.elapsed().as_secs_f64() * 1e3;
        let d = ctl.diagnostics();
        if i >= spec.warmup {
            times.push(dt);
            // The main batch's K (not `samples().len()`: the fast path fills those on demand).
            let k = spec.samples.max(1);
            rollout.push(d.timing.rollout_ns as f64 / (k * spec.steps) as f64);
            select.push(d.timing.select_ns as f64 * 1e-6);
            rollouts = d.rollouts;
            placed = d.placed;
            packed = d.packed;
            noise_in_rollout = d.timing.noise_in_rollout;
            let per = 1.0 / (d.rollouts.max(1) * spec.steps) as f64;
            let tm = &d.timing;
            let noise = tm.noise_ns as f64;
            let roll = tm.rollout_ns.saturating_sub(tm.noise_ns) as f64;
            let upd = tm.update_ns as f64;
            let sel = tm.select_ns as f64;
            let other = (dt * 1e6 - noise - roll - upd - sel).max(0.0);
            for (v, x) in part.iter_mut().zip([noise, roll, upd, sel, other]) {
                v.push(x * per);
            }
        }
        state = plant.step(&state, &cmd.controls, 0.1);
        let done = (state[0] - goal[0]).hypot(state[1] - goal[1]) < 0.4;
        if done || cm.collides(state[0] as f32, state[1] as f32) {
            state = start;
            ctl.reset();
        }
    }
    let cpu_mean_ms = match (cpu0, process_cpu_s()) {
        (Some(a), Some(b)) => Some((b - a) * 1e3 / spec.iters as f64),
        _ => None,
    };
    let sort = |v: &mut Vec<f64>| v.sort_by(|a, b| a.total_cmp(b));
    sort(&mut times);
    sort(&mut rollout);
    sort(&mut select);
    let median = quantile(&times, 0.5);
    let mut pm = [0.0; 5];
    for (m, v) in pm.iter_mut().zip(part.iter_mut()) {
        sort(v);
        *m = quantile(v, 0.5);
    }
    let level = spec.simd.unwrap_or_else(SimdLevel::current).or_supported();
    Ok(BenchReport {
        controller: ctl.name().to_string(),
        median_ms: median,
        p99_ms: quantile(&times, 0.99),
        max_ms: *times.last().unwrap(),
        mean_ms: times.iter().sum::<f64>() / times.len() as f64,
        ns_per_sample_step: median * 1e6 / (rollouts.max(1) * spec.steps) as f64,
        rollout_ns_per_sample_step: quantile(&rollout, 0.5),
        parts: BenchParts {
            noise: pm[0],
            rollout_cost: pm[1],
            update: pm[2],
            select: pm[3],
            other: pm[4],
        },
        select_median_ms: quantile(&select, 0.5),
        rollouts_per_step: rollouts,
        placed_per_step: placed,
        steps: spec.steps,
        iters: spec.iters,
        cpu_mean_ms,
        load_avg: load_avg(),
        threads: rayon::current_num_threads(),
        simd: level.name().to_string(),
        fused: level != SimdLevel::Reference && cost.lanes().is_some(),
        noise_rng: spec.noise_rng,
        // As the controller reported it.
        noise_in_rollout,
        bank: cu.then(|| bank_name(&spec.bank)),
        draw: cu.then_some(spec.draw),
        // As the controller reported it (CU variants only).
        packed: cu.then_some(packed),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bench_runs_and_reports() {
        let spec = BenchSpec {
            samples: 200,
            cu_samples: 100,
            iters: 5,
            warmup: 1,
            bank_size: 300,
            bank: BankSource::Uniform,
            ..BenchSpec::default()
        };
        let r = run(&spec).unwrap();
        assert!(r.median_ms > 0.0 && r.p99_ms >= r.median_ms && r.max_ms >= r.p99_ms);
        // 200 MPPI samples and the previous optimum are rolled out; 100 candidates placed.
        assert_eq!(r.rollouts_per_step, 201);
        assert_eq!(r.placed_per_step, 100);
        assert_eq!(r.bank.as_deref(), Some("uniform"));
        let sum = r.parts.noise + r.parts.rollout_cost + r.parts.update + r.parts.select;
        assert!(
            sum > 0.0 && sum <= 1.5 * r.ns_per_sample_step + 1.0,
            "{r:?}"
        );
        let json = serde_json::to_value(&r).unwrap();
        for key in ["median_ms", "p99_ms", "max_ms", "ns_per_sample_step"] {
            assert!(json.get(key).is_some(), "{key}");
        }
    }
}
