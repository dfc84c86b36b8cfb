//! Merged shards reproduce the unsharded run: for the quick modes of the three sharded
//! experiments (c2c, dynamic, barn; `experiment uniformity` has no shards), the merged
//! `rows.json` is byte-identical to the unsharded one apart from the two wall-clock fields of
//! each row and the `shard` label.

use cuniform::config::resolve;
use cuniform::experiment::episodes::Shard;
use cuniform::experiment::suite::{self, Results, SuiteOptions};
use cuniform::sampler::{Sampler, TrajectoryBank, UniformSampler};
use std::path::Path;
use std::sync::Arc;

fn bank(steps: usize) -> cuniform::Result<Arc<TrajectoryBank>> {
    let sys = resolve("ks-coarse")?;
    let t = UniformSampler::new(&sys).sample(3000, steps, 1)?;
    Ok(Arc::new(TrajectoryBank::new(&t, &sys)?))
}

fn opts(out: &Path, shard: Shard) -> SuiteOptions<'static> {
    SuiteOptions {
        quick: true,
        shard,
        ..SuiteOptions::new(out, &bank)
    }
}

/// A rows file with the measured fields and the shard label blanked, line by line (the
/// rest is compared byte for byte).
fn untimed(path: &Path) -> String {
    let text = std::fs::read_to_string(path).unwrap();
    text.lines()
        .map(|l| {
            let key = l.trim_start();
            if key.starts_with("\"control_median_ms\"")
                || key.starts_with("\"control_max_ms\"")
                || key.starts_with("\"shard\"")
            {
                l.split(':').next().unwrap().to_string()
            } else {
                l.to_string()
            }
        })
        .collect::<Vec<_>>()
        .join("\n")
}

fn check(name: &str, run: fn(&SuiteOptions<'_>) -> cuniform::Result<Results>, shards: usize) {
    let dir = tempfile::tempdir().unwrap();
    let full_dir = dir.path().join("full");
    let full = run(&opts(&full_dir, Shard::ALL)).unwrap();
    assert!(full.rows.len() >= 2, "{name}: {} rows", full.rows.len());
    let shard_dir = dir.path().join("shards");
    let mut parts = Vec::new();
    for index in 1..=shards {
        run(&opts(
            &shard_dir,
            Shard {
                index,
                count: shards,
            },
        ))
        .unwrap();
        let f = shard_dir.join(format!("rows-shard-{index}-of-{shards}.json"));
        parts.push(serde_json::from_str(&std::fs::read_to_string(f).unwrap()).unwrap());
    }
    // No journal is left behind once the rows are written.
    for d in [&full_dir, &shard_dir] {
        for e in std::fs::read_dir(d).unwrap() {
            let n = e.unwrap().file_name().into_string().unwrap();
            assert!(
                !n.contains("journal"),
                "{name}: {n} left in {}",
                d.display()
            );
        }
    }
    // Shards written in any order merge to the same file.
    parts.reverse();
    let merged = suite::merge(&parts).unwrap();
    let merged_dir = dir.path().join("merged");
    suite::write_results(&merged, &merged_dir).unwrap();
    let (a, b) = (
        untimed(&full_dir.join("rows.json")),
        untimed(&merged_dir.join("rows.json")),
    );
    assert_eq!(a, b, "{name}: merged shards differ from the unsharded run");
    assert!(a.contains("\"seed\""), "{name}: no rows compared");
}

#[test]
fn c2c_quick_shards_merge_to_the_unsharded_rows() {
    check("c2c", suite::c2c, 2);
}

#[test]
fn dynamic_quick_shards_merge_to_the_unsharded_rows() {
    check("dynamic", suite::dynamic, 2);
}

#[test]
fn barn_quick_shards_merge_to_the_unsharded_rows() {
    check("barn", suite::barn, 4);
}
