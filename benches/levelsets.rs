//! Level-set construction and uniformity metrics on the bicycle's coarse grid.
//! The paper-grid figure (`configs/ks.toml`) is measured with `cuniform levelsets --json`.

use criterion::{criterion_group, criterion_main, Criterion};
use cuniform::config::resolve;
use cuniform::levelset::LevelSets;
use cuniform::metrics;
use cuniform::sampler::{Sampler, UniformSampler};

fn bench(c: &mut Criterion) {
    let sys = resolve("ks-coarse").unwrap();
    c.bench_function("levelsets ks-coarse (16 disjoint levels)", |b| {
        b.iter(|| LevelSets::compute(&sys, false).unwrap())
    });
    let ls = LevelSets::compute(&sys, false).unwrap();
    let uniform = UniformSampler::new(&sys);
    c.bench_function("one-step metric ks-coarse", |b| {
        b.iter(|| metrics::one_step(&ls, &uniform))
    });
    let trajs = uniform.sample(100_000, 15, 1).unwrap();
    c.bench_function("trajectory metric ks-coarse, 100k", |b| {
        b.iter(|| metrics::trajectory(&trajs, &ls))
    });
    c.bench_function("uniform sampler 100k x 15", |b| {
        b.iter(|| uniform.sample(100_000, 15, 1).unwrap())
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(10);
    targets = bench
}
criterion_main!(benches);
