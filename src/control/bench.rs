//! Timing of the control step on a fixed costmap scene (used by `cuniform bench` and for the
//! figures in the docs).
//!
//! The scene is a 12 m x 12 m costmap at 0.05 m with a field of circular obstacles and a goal
//! 9 m ahead; the robot runs in closed loop (bicycle stepped at 0.1 s with each command) and
//! restarts from the start pose when it reaches the goal or collides, so warm starts and bank
//! placements are realistic. Only [`Controller::step`] is timed.
//!
//! Figures measured on the project's shared 2-core AMD EPYC VM, `RAYON_NUM_THREADS=1`, load
//! average 1.6 (other jobs running), 2026-12-14:
//!
//! | what | median | p99 |
//! |---|---|---|
//! | CU-MPPI, 2500 C-Uniform + 2500 MPPI x 15 | 0.89 ms | 1.11 ms |
//! | CU-LogMPPI, same sizes | 1.04 ms | 1.24 ms |
//! | MPPI, 2500 x 15 | 0.60 ms | 0.74 ms |
//! | log-MPPI, 2500 x 15 | 0.74 ms | 0.95 ms |
//! | SVG-MPPI, reference size (9010 rollouts x 15) | 2.5 ms | 4-6.6 ms |
//!
//! criterion (`benches/rollout.rs`, same machine): rollout 4.9 ns and cost 3.8 ns per
//! sample-step (rollout + cost 8.9 ns), bank placement of 2500 x 16 states 65 us.

use super::{Controller, ControllerConfig, ControllerKind, Problem};
use crate::config::resolve;
use crate::dynamics::State;
use crate::error::{Error, Result};
use crate::sampler::{Sampler, TrajectoryBank, UniformSampler};
use crate::world::{Circle, Costmap, InflationParams};
use serde::Serialize;
use std::sync::Arc;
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
    /// Trajectories in the (uniform-action) bank.
    pub bank_size: usize,
    /// Seed.
    pub seed: u64,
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
            seed: 0,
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
    /// Median of the main batch's noise + rollout + cost time per sample-step, ns.
    pub rollout_ns_per_sample_step: f64,
    /// Median nominal-selection time (CU bank stage / SVG guides), ms.
    pub select_median_ms: f64,
    /// Rollouts evaluated per step (all stages).
    pub rollouts_per_step: usize,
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
    let cu = matches!(
        spec.controller,
        ControllerKind::CuMppi | ControllerKind::CuLogMppi
    );
    let bank = if cu {
        let sys = resolve("ks-coarse")?;
        let tr = UniformSampler::new(&sys).sample(
            spec.bank_size.max(spec.cu_samples).max(1),
            spec.steps,
            spec.seed,
        )?;
        Some(Arc::new(TrajectoryBank::new(&tr, &sys)?))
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
    let mut rollouts = 0;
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
            let k = ctl.samples().len().max(1);
            rollout.push(d.timing.rollout_ns as f64 / (k * spec.steps) as f64);
            select.push(d.timing.select_ns as f64 * 1e-6);
            rollouts = d.rollouts;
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
    Ok(BenchReport {
        controller: ctl.name().to_string(),
        median_ms: median,
        p99_ms: quantile(&times, 0.99),
        max_ms: *times.last().unwrap(),
        mean_ms: times.iter().sum::<f64>() / times.len() as f64,
        ns_per_sample_step: median * 1e6 / (rollouts.max(1) * spec.steps) as f64,
        rollout_ns_per_sample_step: quantile(&rollout, 0.5),
        select_median_ms: quantile(&select, 0.5),
        rollouts_per_step: rollouts,
        steps: spec.steps,
        iters: spec.iters,
        cpu_mean_ms,
        load_avg: load_avg(),
        threads: rayon::current_num_threads(),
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
            ..BenchSpec::default()
        };
        let r = run(&spec).unwrap();
        assert!(r.median_ms > 0.0 && r.p99_ms >= r.median_ms && r.max_ms >= r.p99_ms);
        assert_eq!(r.rollouts_per_step, 301);
        let json = serde_json::to_value(&r).unwrap();
        for key in ["median_ms", "p99_ms", "max_ms", "ns_per_sample_step"] {
            assert!(json.get(key).is_some(), "{key}");
        }
    }
}
