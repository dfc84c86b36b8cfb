//! Mutation fuzzing of the file readers and config parsers, shared by the property test
//! (`tests/fuzz_readers.rs`, a few hundred cases in the normal suite) and the long runner
//! (`cargo run --release --example fuzz_readers`, 10^6 cases by default).
//!
//! Each case takes a valid seed input (a level-set, flow, bank or model file, a system or a
//! controller config), mutates it (bit flips, hostile integers and floats written over fields,
//! truncation, duplication, deletion; for TOML, hostile values in place of numbers), often
//! re-seals the checksum so the body checks are reached, and feeds it to the reader; what
//! reads successfully is then used (sampled, built). A case passes if nothing panics.

#![allow(dead_code)]

use cuniform::config::{builtin, SystemConfig};
use cuniform::flow::{read_flow, write_flow, FlowNetwork, FlowOptions, FlowSampler};
use cuniform::levelset::{read_levelsets, write_levelsets, LevelSets};
use cuniform::neural::{Model, NeuralSampler};
use cuniform::sampler::{
    read_trajectories, write_trajectories, Sampler, TrajectoryBank, TrajectoryFile, UniformSampler,
};
use cuniform::ControllerConfig;
use rand::{Rng, RngCore};
use std::path::{Path, PathBuf};

/// What a case feeds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Target {
    LevelSets,
    Flow,
    Bank,
    Model,
    System,
    Controller,
}

pub const TARGETS: [Target; 6] = [
    Target::LevelSets,
    Target::Flow,
    Target::Bank,
    Target::Model,
    Target::System,
    Target::Controller,
];

/// The valid inputs every case starts from.
pub struct Seeds {
    pub levelsets: Vec<u8>,
    pub flow: Vec<u8>,
    pub bank: Vec<u8>,
    pub model: Vec<u8>,
    pub systems: Vec<String>,
    pub controllers: Vec<String>,
}

impl Seeds {
    /// Build small valid files in `dir`.
    pub fn new(dir: &Path) -> Self {
        let sys = cuniform::resolve("dubins-disjoint").unwrap().with_steps(4);
        let ls = LevelSets::compute(&sys, false).unwrap();
        let p = dir.join("seed.cunls");
        write_levelsets(&ls, &p).unwrap();
        let levelsets = std::fs::read(&p).unwrap();
        let net = FlowNetwork::build(&ls, &FlowOptions::default(), false).unwrap();
        let p = dir.join("seed.cunflow");
        write_flow(&net, &p).unwrap();
        let flow = std::fs::read(&p).unwrap();
        let ks = cuniform::resolve("ks-coarse").unwrap();
        let tr = UniformSampler::new(&ks).sample(8, 5, 1).unwrap();
        let p = dir.join("seed.cuntraj");
        write_trajectories(
            &TrajectoryFile {
                config: ks.config.clone(),
                sampler: "uniform".into(),
                seed: 1,
                trajectories: tr,
            },
            &p,
        )
        .unwrap();
        let bank = std::fs::read(&p).unwrap();
        let root = Path::new(env!("CARGO_MANIFEST_DIR"));
        let model = std::fs::read(root.join("models/neural-ks-coarse.safetensors")).unwrap();
        let systems = [
            "ks",
            "ks-coarse",
            "dubins",
            "random-walk",
            "ks-speed",
            "diff-drive",
        ]
        .iter()
        .map(|n| builtin(n).unwrap().to_string())
        .collect();
        let controllers = ["mppi", "log-mppi", "svg-mppi", "cu-mppi", "cu-log-mppi"]
            .iter()
            .map(|n| {
                std::fs::read_to_string(root.join(format!("configs/controllers/{n}.toml"))).unwrap()
            })
            .collect();
        Self {
            levelsets,
            flow,
            bank,
            model,
            systems,
            controllers,
        }
    }
}

/// Integers and floats that break naive size and range checks.
fn hostile_u64(rng: &mut impl Rng) -> u64 {
    const V: [u64; 12] = [
        0,
        1,
        2,
        255,
        65_535,
        1 << 31,
        1 << 32,
        (1 << 32) + 1,
        1 << 62,
        u64::MAX,
        u64::MAX - 1,
        0x7ff8_0000_0000_0000, // f64 NaN bits
    ];
    let f: [f64; 8] = [
        f64::NAN,
        f64::INFINITY,
        -f64::INFINITY,
        1e308,
        -1e308,
        5e-324,
        -0.0,
        1e38,
    ];
    if rng.random_bool(0.6) {
        V[rng.random_range(0..V.len())]
    } else {
        f[rng.random_range(0..f.len())].to_bits()
    }
}

/// One random byte-level mutation of `b` (never empty input in, possibly empty out).
pub fn mutate_bytes(rng: &mut impl Rng, b: &mut Vec<u8>) {
    if b.is_empty() {
        b.push(rng.random());
        return;
    }
    match rng.random_range(0..7) {
        0 => {
            for _ in 0..rng.random_range(1..=8) {
                let i = rng.random_range(0..b.len());
                b[i] ^= 1 << rng.random_range(0..8);
            }
        }
        1 | 2 => {
            // A hostile 8-, 4- or 2-byte value over a field.
            let v = hostile_u64(rng).to_le_bytes();
            let w = [8, 4, 2][rng.random_range(0..3)];
            if b.len() >= w {
                let i = rng.random_range(0..=b.len() - w);
                b[i..i + w].copy_from_slice(&v[..w]);
            }
        }
        3 => {
            let n = rng.random_range(0..b.len());
            b.truncate(n);
        }
        4 => {
            let i = rng.random_range(0..b.len());
            let n = rng.random_range(1..=64.min(b.len() - i));
            let chunk = b[i..i + n].to_vec();
            let at = rng.random_range(0..=b.len());
            b.splice(at..at, chunk);
        }
        5 => {
            let i = rng.random_range(0..b.len());
            let n = rng.random_range(1..=64.min(b.len() - i));
            b.drain(i..i + n);
        }
        _ => {
            let i = rng.random_range(0..b.len());
            b[i] = rng.random();
        }
    }
}

/// Recompute the trailing FNV-1a checksum of a cuniform binary file.
pub fn reseal(b: &mut [u8]) {
    if b.len() >= 24 {
        let end = b.len() - 8;
        let h = cuniform::fileio::fnv1a(&b[..end]);
        b[end..].copy_from_slice(&h.to_le_bytes());
    }
}

const HOSTILE_TOML: [&str; 16] = [
    "nan",
    "inf",
    "-inf",
    "-1",
    "0",
    "1e308",
    "-1e308",
    "5e-324",
    "1e38",
    "18446744073709551615",
    "4294967296",
    "9223372036854775807",
    "1e-9",
    "\"x\"",
    "true",
    "[]",
];

/// One random mutation of TOML text: a hostile value in place of a number, or a line deleted,
/// duplicated or byte-mutated.
pub fn mutate_toml(rng: &mut impl Rng, text: &str) -> String {
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    if lines.is_empty() {
        return String::new();
    }
    let values: Vec<usize> = (0..lines.len())
        .filter(|&i| {
            let l = lines[i].trim_start();
            !l.starts_with('#') && l.contains(" = ")
        })
        .collect();
    match rng.random_range(0..10) {
        0..=6 if !values.is_empty() => {
            let i = values[rng.random_range(0..values.len())];
            let key = lines[i].split(" = ").next().unwrap_or("").to_string();
            let v = HOSTILE_TOML[rng.random_range(0..HOSTILE_TOML.len())];
            lines[i] = format!("{key} = {v}");
        }
        7 => {
            let i = rng.random_range(0..lines.len());
            lines.remove(i);
        }
        8 => {
            let i = rng.random_range(0..lines.len());
            let l = lines[i].clone();
            lines.insert(i, l);
        }
        _ => {
            let mut b = text.as_bytes().to_vec();
            mutate_bytes(rng, &mut b);
            return String::from_utf8_lossy(&b).into_owned();
        }
    }
    lines.join("\n")
}

/// Run one case of `target` with randomness from `rng`, writing scratch files under `scratch`
/// (a per-thread path stem). Returns whether the input was accepted; panics propagate.
pub fn run_case(seeds: &Seeds, target: Target, rng: &mut impl RngCore, scratch: &Path) -> bool {
    let rounds = 1 + (rng.next_u32() % 3) as usize;
    let bin = |seed: &[u8], rng: &mut dyn RngCore| {
        let mut b = seed.to_vec();
        let mut r = RngAdapter(rng);
        for _ in 0..rounds {
            mutate_bytes(&mut r, &mut b);
        }
        if r.random_bool(0.7) {
            reseal(&mut b);
        }
        b
    };
    let file = |ext: &str, bytes: &[u8]| -> PathBuf {
        let p = scratch.with_extension(ext);
        std::fs::write(&p, bytes).unwrap();
        p
    };
    match target {
        Target::LevelSets => {
            let p = file("cunls", &bin(&seeds.levelsets, rng));
            match read_levelsets(&p) {
                Ok(ls) => {
                    let _ = UniformSampler::new(&ls.system).sample(4, ls.steps().min(8), 0);
                    true
                }
                Err(_) => false,
            }
        }
        Target::Flow => {
            let p = file("cunflow", &bin(&seeds.flow, rng));
            match read_flow(&p) {
                Ok(net) => {
                    let _ = FlowSampler::new(&net).sample(16, net.steps(), 0);
                    true
                }
                Err(_) => false,
            }
        }
        Target::Bank => {
            let p = file("cuntraj", &bin(&seeds.bank, rng));
            match read_trajectories(&p) {
                Ok(f) => {
                    if let Ok(sys) = f.config.build() {
                        let _ = TrajectoryBank::new(&f.trajectories, &sys);
                    }
                    true
                }
                Err(_) => false,
            }
        }
        Target::Model => {
            // No checksum to reseal here: the content hash is the model's own.
            let mut b = seeds.model.clone();
            let mut r = RngAdapter(rng);
            for _ in 0..rounds {
                mutate_bytes(&mut r, &mut b);
            }
            match Model::from_bytes(&b, Path::new("fuzz.safetensors")) {
                Ok(m) => {
                    if let Ok(s) = NeuralSampler::new(m) {
                        let _ = s.sample(4, 3, 0);
                    }
                    true
                }
                Err(_) => false,
            }
        }
        Target::System => {
            let mut r = RngAdapter(rng);
            let text = &seeds.systems[r.random_range(0..seeds.systems.len())];
            let mut t = text.clone();
            for _ in 0..rounds {
                t = mutate_toml(&mut r, &t);
            }
            match SystemConfig::from_toml(&t, Path::new("fuzz.toml")).and_then(|c| c.build()) {
                Ok(sys) => {
                    let _ = cuniform::limits::check_levelset_job(&sys, &sys.grid);
                    let _ = sys.control_set();
                    true
                }
                Err(_) => false,
            }
        }
        Target::Controller => {
            let mut r = RngAdapter(rng);
            let text = &seeds.controllers[r.random_range(0..seeds.controllers.len())];
            let mut t = text.clone();
            for _ in 0..rounds {
                t = mutate_toml(&mut r, &t);
            }
            match ControllerConfig::from_toml(&t, Path::new("fuzz.toml")) {
                Ok(c) => c.validate().is_ok() && c.cost.prepare().is_ok(),
                Err(_) => false,
            }
        }
    }
}

/// `&mut dyn RngCore` as an `Rng` (`rand`'s blanket impl wants a sized type).
pub struct RngAdapter<'a>(pub &'a mut dyn RngCore);

impl RngCore for RngAdapter<'_> {
    fn next_u32(&mut self) -> u32 {
        self.0.next_u32()
    }
    fn next_u64(&mut self) -> u64 {
        self.0.next_u64()
    }
    fn fill_bytes(&mut self, dst: &mut [u8]) {
        self.0.fill_bytes(dst)
    }
}
