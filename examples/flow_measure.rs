//! Measurements of the flow sampler, run by hand (they print figures and check nothing, so they
//! are not tests): flow ratios, trajectory uniformity per level with and without spreading, and
//! timings. `cargo run --release --example flow_measure -- dubins` (see `main` for the others).

use cuniform::config::resolve;
use cuniform::flow::{FlowNetwork, FlowOptions, FlowSampler, SpreadMode};
use cuniform::levelset::LevelSets;
use cuniform::sampler::Sampler;
use std::time::Instant;

/// H(counts) / ln(min(N, n)).
fn entropy_ratio(counts: &[usize], n_cells: usize) -> f64 {
    let total: usize = counts.iter().sum();
    let h: f64 = counts
        .iter()
        .filter(|&&c| c > 0)
        .map(|&c| {
            let p = c as f64 / total as f64;
            -p * p.ln()
        })
        .sum();
    let cap = (total.min(n_cells) as f64).ln();
    if cap == 0.0 {
        1.0
    } else {
        h / cap
    }
}

fn uniformity(net: &FlowNetwork, n: usize, seed: u64) -> Vec<f64> {
    let steps = net.steps();
    let trajs = FlowSampler::new(net).sample(n, steps, seed).unwrap();
    let ls = &net.levelsets;
    (0..=steps)
        .map(|t| {
            let mut counts = vec![0usize; ls.levels[t].len()];
            for i in 0..n {
                let pos = ls
                    .position(t, ls.system.grid.key(&trajs.state(i, t)))
                    .unwrap();
                counts[pos] += 1;
            }
            entropy_ratio(&counts, ls.levels[t].len())
        })
        .collect()
}

/// CPU seconds (user + system) this process has used so far (Linux), so timings can be
/// compared on a shared, loaded machine.
fn cpu_seconds() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let after = stat.rsplit(')').next().unwrap_or("");
    let f: Vec<&str> = after.split_whitespace().collect();
    let ticks = |i: usize| f.get(i).and_then(|x| x.parse::<f64>().ok()).unwrap_or(0.0);
    // Fields 14 and 15 of /proc/self/stat (utime, stime), counted after the ")".
    (ticks(11) + ticks(12)) / 100.0
}

/// Exact H(pi_t) / ln(n_t) of the sampler's arrival distribution at every level.
fn exact_uniformity(net: &FlowNetwork) -> Vec<f64> {
    net.arrival_distributions()
        .iter()
        .map(|p| {
            let h: f64 = p.iter().filter(|&&x| x > 0.0).map(|&x| -x * x.ln()).sum();
            let cap = (p.len() as f64).ln();
            if cap == 0.0 {
                1.0
            } else {
                h / cap
            }
        })
        .collect()
}

fn fmt(v: &[f64]) -> String {
    v.iter()
        .map(|x| format!("{x:.3}"))
        .collect::<Vec<_>>()
        .join(" ")
}

fn report(name: &str, n: usize) {
    let ls = LevelSets::compute(&resolve(name).unwrap(), false).unwrap();
    println!("{name}: sizes {:?}", ls.sizes());
    for spread in [
        SpreadMode::None,
        SpreadMode::Proportional { iters: 50 },
        SpreadMode::Balanced { sweeps: 1 },
        SpreadMode::Balanced { sweeps: 5 },
        SpreadMode::Balanced { sweeps: 30 },
        SpreadMode::Balanced { sweeps: 100 },
    ] {
        let t0 = Instant::now();
        let net = FlowNetwork::build(
            &ls,
            &FlowOptions {
                spread,
                ..Default::default()
            },
            false,
        )
        .unwrap();
        let secs = t0.elapsed().as_secs_f64();
        println!("  {spread:?}: build {secs:.2} s");
        println!("    flow ratios  {}", fmt(&net.flow_ratios()));
        println!("    zero-outflow {:?}", net.zero_outflow_counts());
        println!("    traj entropy {}", fmt(&uniformity(&net, n, 1)));
        println!("    exact        {}", fmt(&exact_uniformity(&net)));
    }
}

fn measure_dubins() {
    report("dubins-disjoint", 20_000);
}

fn measure_ks_coarse() {
    report("ks-coarse", 20_000);
}

fn bench_ks_paper() {
    let sys = resolve("ks").unwrap();
    let t0 = Instant::now();
    let c0 = cpu_seconds();
    let ls = LevelSets::compute(&sys, false).unwrap();
    let t_ls = t0.elapsed().as_secs_f64();
    println!("ks: level sets cpu {:.2} s", cpu_seconds() - c0);
    let sizes = ls.sizes();
    println!(
        "ks: level sets {t_ls:.2} s, {} cells, sizes {sizes:?}",
        sizes.iter().sum::<usize>()
    );
    let t1 = Instant::now();
    let c1 = cpu_seconds();
    let (net, times) = FlowNetwork::build_timed(&ls, &FlowOptions::default(), false).unwrap();
    let t_flow = t1.elapsed().as_secs_f64();
    println!("ks: {times:?}");
    let arcs: usize = net.transitions.iter().map(|t| t.arcs()).sum();
    println!(
        "ks: graph + max flow {t_flow:.2} s wall, {:.2} s cpu, {arcs} arcs",
        cpu_seconds() - c1
    );
    println!("ks: flow ratios {}", fmt(&net.flow_ratios()));
    println!("ks: zero-outflow {:?}", net.zero_outflow_counts());
    let entries: usize = net.transitions.iter().map(|t| t.action_ids.len()).sum();
    println!("ks: {entries} action entries");
    if std::env::var("KS_IO").is_ok() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("ks.flow");
        let t2 = Instant::now();
        cuniform::flow::write_flow(&net, &p).unwrap();
        let t_w = t2.elapsed().as_secs_f64();
        let size = std::fs::metadata(&p).unwrap().len();
        let t3 = Instant::now();
        let back = cuniform::flow::read_flow(&p).unwrap();
        println!(
            "ks: file {:.0} MB, write {t_w:.2} s, read {:.2} s, equal {}",
            size as f64 / 1e6,
            t3.elapsed().as_secs_f64(),
            back == net
        );
    }
}

fn profile_ks_paper_max_flow() {
    let steps: usize = std::env::var("KS_STEPS").map_or(15, |s| s.parse().unwrap());
    let sys = resolve("ks").unwrap().with_steps(steps);
    let ls = LevelSets::compute(&sys, false).unwrap();
    let net = FlowNetwork::build(&ls, &FlowOptions::default(), false).unwrap();
    let mut total_cpu = 0.0;
    for (t, tr) in net.transitions.iter().enumerate() {
        let src: Vec<u32> = (0..tr.cells())
            .map(|u| {
                if tr.arcs_of(u).is_empty() {
                    0
                } else {
                    tr.live_to as u32
                }
            })
            .collect();
        let sink = vec![tr.live_from as u32; ls.levels[t + 1].len()];
        let t0 = Instant::now();
        let c0 = cpu_seconds();
        let mf = cuniform::flow::maxflow::max_flow(&tr.offsets, &tr.targets, &src, &sink);
        total_cpu += cpu_seconds() - c0;
        println!(
            "t={t} arcs={} secs={:.3} phases={} greedy={:.4} final={:.4}",
            tr.arcs(),
            t0.elapsed().as_secs_f64(),
            mf.phases,
            mf.greedy_value as f64 / mf.value as f64,
            tr.flow_ratio()
        );
    }
    println!("max flow, one thread, all transitions: {total_cpu:.2} s cpu");
}

fn measure_ks_paper_uniformity() {
    let sweeps: u32 = std::env::var("KS_SWEEPS").map_or(5, |s| s.parse().unwrap());
    let ls = LevelSets::compute(&resolve("ks").unwrap(), false).unwrap();
    for spread in [SpreadMode::None, SpreadMode::Balanced { sweeps }] {
        let c0 = cpu_seconds();
        let (net, times) = FlowNetwork::build_timed(
            &ls,
            &FlowOptions {
                spread,
                ..Default::default()
            },
            false,
        )
        .unwrap();
        println!("ks {spread:?}: {times:?}, {:.2} s cpu", cpu_seconds() - c0);
        println!("    traj entropy {}", fmt(&uniformity(&net, 20_000, 1)));
        println!("    exact        {}", fmt(&exact_uniformity(&net)));
    }
}

fn main() {
    let which = std::env::args().nth(1).unwrap_or_default();
    match which.as_str() {
        "dubins" => measure_dubins(),
        "ks-coarse" => measure_ks_coarse(),
        "ks-paper" => bench_ks_paper(),
        "max-flow" => profile_ks_paper_max_flow(),
        "ks-paper-uniformity" => measure_ks_paper_uniformity(),
        _ => {
            eprintln!("usage: cargo run --release --example flow_measure -- <dubins|ks-coarse|ks-paper|max-flow|ks-paper-uniformity>");
            std::process::exit(2);
        }
    }
}
