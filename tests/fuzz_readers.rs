//! Property test: mutated level-set, flow, bank and model files and mutated system and
//! controller configs are read (and, when accepted, used) without a panic. A few hundred
//! cases here; `cargo run --release --example fuzz_readers` runs 10^6.

#[path = "common/fuzz.rs"]
mod fuzz;

use proptest::prelude::*;
use rand::SeedableRng;
use std::sync::OnceLock;

struct Shared {
    seeds: fuzz::Seeds,
    dir: tempfile::TempDir,
}

fn shared() -> &'static Shared {
    static S: OnceLock<Shared> = OnceLock::new();
    S.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        Shared {
            seeds: fuzz::Seeds::new(dir.path()),
            dir,
        }
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(600))]
    #[test]
    fn mutated_inputs_never_panic(seed in any::<u64>(), t in 0usize..fuzz::TARGETS.len()) {
        let s = shared();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let scratch = s.dir.path().join(format!("case-{t}"));
        fuzz::run_case(&s.seeds, fuzz::TARGETS[t], &mut rng, &scratch);
    }
}

#[test]
fn unmutated_seeds_are_accepted() {
    let s = shared();
    let dir = s.dir.path();
    assert!(cuniform::levelset::read_levelsets(&dir.join("seed.cunls")).is_ok());
    assert!(cuniform::flow::read_flow(&dir.join("seed.cunflow")).is_ok());
    assert!(cuniform::sampler::read_trajectories(&dir.join("seed.cuntraj")).is_ok());
    let mut b = s.seeds.levelsets.clone();
    fuzz::reseal(&mut b);
    assert_eq!(
        b, s.seeds.levelsets,
        "resealing an intact file changes nothing"
    );
}
