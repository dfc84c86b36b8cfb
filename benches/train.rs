//! Criterion benchmarks of one Neural C-Uniform training step (B = 64, 45 actions): the sparse
//! soft assignment (the target is <= 3 ms at 20 000 representatives on one core), the
//! lattice one on the paper grid (FFT refreshes amortised at the training rate), and the
//! network step alone (forward, backward, Adam of the 4-256-256-45 MLP), each on both network
//! engines (`burn` autodiff and the plain-Rust `fused` pass). Run with
//! `RAYON_NUM_THREADS=1 cargo bench --bench train` for single-core figures.

use criterion::{criterion_group, criterion_main, Criterion};
use cuniform::neural::bench::{GridStepBench, NetStepBench, StepBench};
use cuniform::neural::Engine;

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("train_step");
    for (engine, name) in [(Engine::Burn, "burn"), (Engine::Fused, "fused")] {
        let mut b = NetStepBench::new(64, engine, 0).expect("bench workload");
        g.bench_function(format!("net_b64_a45_{name}"), |bch| bch.iter(|| b.step()));
    }
    for reps in [20_000, 100_000] {
        let mut b = StepBench::new(reps, 64, Engine::Fused, 0).expect("bench workload");
        b.step();
        eprintln!(
            "{reps} representatives: {:.1} neighbours per image",
            b.mean_neighbours()
        );
        g.bench_function(format!("sparse_b64_a45_m{reps}_fused"), |bch| {
            bch.iter(|| b.step())
        });
    }
    for (engine, name) in [(Engine::Burn, "burn"), (Engine::Fused, "fused")] {
        for reps in [20_000, 200_000] {
            let mut b = GridStepBench::new(reps, 64, engine, 0).expect("bench workload");
            b.step();
            eprintln!(
                "{reps} representatives: lattice of {} values",
                b.lattice_nodes()
            );
            g.bench_function(format!("grid_b64_a45_m{reps}_{name}"), |bch| {
                bch.iter(|| b.step())
            });
        }
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
