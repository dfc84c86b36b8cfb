//! The long fuzz run of the file readers and config parsers (the same cases as
//! `tests/fuzz_readers.rs`, many more of them), counting per target how many mutated inputs
//! were accepted, refused, or panicked. Exits 1 if any case panicked, printing its seed.
//!
//! `FUZZ_CASES=1000000 FUZZ_SEED=0 cargo run --release --example fuzz_readers`

#[path = "../tests/common/fuzz.rs"]
mod fuzz;

use rand::SeedableRng;
use rayon::prelude::*;
use std::sync::atomic::{AtomicUsize, Ordering};

fn main() {
    let env = |k: &str, d: u64| {
        std::env::var(k)
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(d)
    };
    let cases = env("FUZZ_CASES", 1_000_000);
    let base = env("FUZZ_SEED", 0);
    let dir = tempfile::tempdir().unwrap();
    let seeds = fuzz::Seeds::new(dir.path());
    let n = fuzz::TARGETS.len();
    let counts: Vec<[AtomicUsize; 3]> = (0..n).map(|_| Default::default()).collect();
    let panicked = std::sync::Mutex::new(Vec::new());
    std::panic::set_hook(Box::new(|_| {}));
    let t0 = std::time::Instant::now();
    (0..cases).into_par_iter().for_each(|i| {
        let seed = base.wrapping_mul(0x9e37_79b9_7f4a_7c15).wrapping_add(i);
        let t = (i % n as u64) as usize;
        let thread = rayon::current_thread_index().unwrap_or(0);
        let scratch = dir.path().join(format!("case-{thread}"));
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            fuzz::run_case(&seeds, fuzz::TARGETS[t], &mut rng, &scratch)
        }));
        let k = match r {
            Ok(true) => 0,
            Ok(false) => 1,
            Err(_) => {
                panicked.lock().unwrap().push((fuzz::TARGETS[t], seed));
                2
            }
        };
        counts[t][k].fetch_add(1, Ordering::Relaxed);
    });
    println!("{cases} cases in {:.1} s", t0.elapsed().as_secs_f64());
    println!("| target | accepted | refused | panicked |\n|---|---|---|---|");
    for (t, c) in fuzz::TARGETS.iter().zip(&counts) {
        let [a, r, p] = [0, 1, 2].map(|k| c[k].load(Ordering::Relaxed));
        println!("| {t:?} | {a} | {r} | {p} |");
    }
    let p = panicked.into_inner().unwrap();
    if !p.is_empty() {
        for (t, s) in p.iter().take(20) {
            println!("panic: target {t:?}, case seed {s}");
        }
        std::process::exit(1);
    }
}
