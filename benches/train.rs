//! Criterion benchmarks of one Neural C-Uniform training step (B = 64, 45 actions): the sparse
//! soft assignment (the target is <= 3 ms at 20 000 representatives on one core) and
//! the lattice one on the paper grid (FFT refreshes amortised at the training rate). Run with
//! `RAYON_NUM_THREADS=1 cargo bench --bench train` for single-core figures.

use criterion::{criterion_group, criterion_main, Criterion};
use cuniform::neural::bench::{GridStepBench, StepBench};

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("train_step");
    for reps in [20_000, 100_000] {
        let mut b = StepBench::new(reps, 64, 0).expect("bench workload");
        b.step();
        eprintln!(
            "{reps} representatives: {:.1} neighbours per image",
            b.mean_neighbours()
        );
        g.bench_function(format!("sparse_b64_a45_m{reps}"), |bch| {
            bch.iter(|| b.step())
        });
    }
    for reps in [20_000, 200_000] {
        let mut b = GridStepBench::new(reps, 64, 0).expect("bench workload");
        b.step();
        eprintln!(
            "{reps} representatives: lattice of {} values",
            b.lattice_nodes()
        );
        g.bench_function(format!("grid_b64_a45_m{reps}"), |bch| bch.iter(|| b.step()));
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
