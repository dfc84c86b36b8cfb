//! Criterion benchmarks of the rollout engine, the paper cost, bank placement and one CU-MPPI
//! step. Run with `RAYON_NUM_THREADS=1 cargo bench --bench rollout` for single-core figures.

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use cuniform::config::resolve;
use cuniform::control::bench::scene;
use cuniform::control::rollout::{cost_block, rollout_block, RolloutModel, TrajBuffer};
use cuniform::control::{ControllerConfig, ControllerKind, Problem};
use cuniform::cost::{PathCost, PathCostParams};
use cuniform::sampler::{block_rng, Sampler, TrajectoryBank, UniformSampler};
use std::hint::black_box;
use std::sync::Arc;

const K: usize = 2560;
const T: usize = 15;

fn controls() -> Vec<f32> {
    (0..K * T)
        .map(|i| ((i * 7919 % 101) as f32 / 50.0 - 1.0) * 0.5)
        .collect()
}

fn bench(c: &mut Criterion) {
    let (cm, start, goal) = scene().unwrap();
    let cost = PathCost::new(&cm, &goal, &PathCostParams::default()).unwrap();
    let model = RolloutModel::new(0.2, 1.0, 0.324, 30f64.to_radians()).unwrap();
    let u = controls();
    let mut states = TrajBuffer::new(K, T);
    let mut evals = vec![Default::default(); K];

    let mut g = c.benchmark_group("engine");
    g.throughput(Throughput::Elements((K * T) as u64));
    g.bench_function("rollout_2560x15", |b| {
        b.iter(|| rollout_block(&model, black_box(&start), T, &u, states.data_mut()))
    });
    rollout_block(&model, &start, T, &u, states.data_mut());
    g.bench_function("cost_2560x15", |b| {
        b.iter(|| cost_block(&cost, T, black_box(states.data_mut()), &u, 1, &mut evals))
    });
    g.bench_function("rollout_and_cost_2560x15", |b| {
        b.iter(|| {
            rollout_block(&model, black_box(&start), T, &u, states.data_mut());
            cost_block(&cost, T, states.data_mut(), &u, 1, &mut evals);
        })
    });
    g.finish();

    let sys = resolve("ks-coarse").unwrap();
    let tr = UniformSampler::new(&sys).sample(5000, T, 1).unwrap();
    let bank = Arc::new(TrajectoryBank::new(&tr, &sys).unwrap());
    let mut scratch = Vec::new();
    let mut rng = block_rng(0, 0);
    let as_usize = |d: &[u32]| -> Vec<usize> { d.iter().map(|&i| i as usize).collect() };
    let idx = as_usize(bank.draw(2500, &mut rng, &mut scratch));
    let mut placed = TrajBuffer::default();
    c.bench_function("bank_draw_place_2500x16", |b| {
        b.iter(|| {
            let idx = as_usize(bank.draw(2500, &mut rng, &mut scratch));
            bank.place(&idx, black_box(&[1.0, 2.0, 0.5]), &mut placed)
                .unwrap();
        })
    });
    c.bench_function("bank_place_2500x16", |b| {
        b.iter(|| {
            bank.place(&idx, black_box(&[1.0, 2.0, 0.5]), &mut placed)
                .unwrap()
        })
    });

    let mut cfg = ControllerConfig::new(ControllerKind::CuMppi);
    cfg.mppi.samples = 2500;
    cfg.cu.samples = 2500;
    let mut ctl = cfg.build(Some(bank)).unwrap();
    let problem = Problem::new(&cost);
    c.bench_function("cu_mppi_step_2500+2500x15", |b| {
        b.iter(|| ctl.step(black_box(&start), &problem).unwrap())
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30);
    targets = bench
}
criterion_main!(benches);
