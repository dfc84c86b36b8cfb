//! `cuniform bench`: time the control step of one controller on the fixed costmap scene.

use super::common::ControllerParser;
use cuniform::control::bench::{run as run_bench, BenchSpec};
use cuniform::control::noise::NoiseRng;
use cuniform::control::ControllerKind;
use cuniform::error::{Error, Result};
use cuniform::sampler::BankSource;
use cuniform::simd::SimdLevel;

/// Arguments of `cuniform bench`.
#[derive(clap::Args, Debug)]
pub struct BenchArgs {
    /// Controller.
    #[arg(long, default_value = "cu_mppi", value_parser = ControllerParser)]
    pub controller: ControllerKind,
    /// MPPI-stage samples K (SVG-MPPI: final-stage samples).
    #[arg(long, default_value_t = 2500)]
    pub samples: usize,
    /// C-Uniform candidates N per tick (CU variants).
    #[arg(long = "cu-samples", default_value_t = 2500)]
    pub cu_samples: usize,
    /// Horizon T in steps.
    #[arg(long, default_value_t = 15)]
    pub steps: usize,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
    /// Timed control steps.
    #[arg(long, default_value_t = 200)]
    pub iters: usize,
    /// CU variants' bank: `neural` (the shipped model), `uniform`, `flow`, a `.safetensors`
    /// model or a `.traj` file.
    #[arg(long, default_value = "neural")]
    pub bank: String,
    /// Trajectories in the CU bank.
    #[arg(long = "bank-size", default_value_t = 5000)]
    pub bank_size: usize,
    /// Draw the MPPI noise with the counter-based Philox generator and the vectorised
    /// Box-Muller transform (`mppi.noise_rng = "philox"`) instead of the default xoshiro.
    #[arg(long = "fast-noise", conflicts_with = "noise_rng")]
    pub fast_noise: bool,
    /// The MPPI noise generator (`mppi.noise_rng`): `xoshiro` (the default), or the
    /// counter-based `philox` (as `--fast-noise`) or `ars` (AES rounds; the fastest on CPUs
    /// with AES instructions).
    #[arg(long = "noise-rng", value_parser = ["xoshiro", "philox", "ars"])]
    pub noise_rng: Option<String>,
    /// How CU variants draw their candidates: `random` (N distinct, the paper) or `window`
    /// (N consecutive bank entries from a random start; `cu.draw` in a config).
    #[arg(long, default_value = "random", value_parser = ["random", "window"])]
    pub draw: String,
    /// CU variants on the fast path score their candidates from the f32 bank instead of its
    /// packed 16-bit copy (`cu.packed = false`).
    #[arg(long)]
    pub unpacked: bool,
    /// SIMD level of the rollout engine: avx512, avx2, scalar, reference (default: the best
    /// the CPU has, or `CUNIFORM_SIMD`).
    #[arg(long)]
    pub simd: Option<String>,
    /// Write the scene (costmap, start, goal, vehicle, MPPI and cost parameters) as JSON to
    /// this file and exit without timing (for `benches/peers/`).
    #[arg(long = "write-scene")]
    pub write_scene: Option<std::path::PathBuf>,
}

/// Run the benchmark and print the report (JSON with `--json`, else one line per figure).
pub fn run(args: &BenchArgs) -> Result<()> {
    if let Some(path) = &args.write_scene {
        let v = cuniform::control::bench::scene_json(args.steps)?;
        let text = serde_json::to_string(&v).expect("scene serialises");
        std::fs::write(path, text)
            .map_err(|e| Error::Input(format!("--write-scene {}: {e}", path.display())))?;
        return Ok(());
    }
    let spec = BenchSpec {
        controller: args.controller,
        samples: args.samples,
        cu_samples: args.cu_samples,
        steps: args.steps,
        iters: args.iters,
        bank: BankSource::parse(&args.bank)?,
        bank_size: args.bank_size,
        noise_rng: match (args.fast_noise, args.noise_rng.as_deref()) {
            (true, _) | (_, Some("philox")) => NoiseRng::Philox,
            (_, Some("ars")) => NoiseRng::Ars,
            _ => NoiseRng::Xoshiro,
        },
        simd: match &args.simd {
            None => None,
            Some(s) => Some(SimdLevel::parse(s).ok_or_else(|| {
                Error::Input(format!(
                    "--simd {s}: expected avx512, avx2, scalar or reference"
                ))
            })?),
        },
        draw: if args.draw == "window" {
            cuniform::control::CandidateDraw::Window
        } else {
            cuniform::control::CandidateDraw::Random
        },
        packed: !args.unpacked,
        ..BenchSpec::default()
    };
    let r = run_bench(&spec)?;
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&r).expect("report serialises")
        );
    } else {
        let p = &r.parts;
        println!(
            "{}: median {:.3} ms, p99 {:.3} ms, max {:.3} ms, {:.2} ns/sample-step \
             (noise {:.2}, rollout + cost {:.2}, update {:.2}, select {:.2}, other {:.2}), \
             {} rollouts x {} steps (all stages){}, simd {}{}, noise {:?}, {} threads{}",
            r.controller,
            r.median_ms,
            r.p99_ms,
            r.max_ms,
            r.ns_per_sample_step,
            p.noise,
            p.rollout_cost,
            p.update,
            p.select,
            p.other,
            r.rollouts_per_step,
            r.steps,
            if r.placed_per_step > 0 {
                format!(" + {} placed bank candidates", r.placed_per_step)
            } else {
                String::new()
            },
            r.simd,
            if r.fused { " (fused)" } else { "" },
            r.noise_rng,
            r.threads,
            r.bank
                .as_ref()
                .map(|b| format!(
                    ", bank {b}, draw {:?}{}",
                    r.draw.unwrap_or_default(),
                    if r.packed == Some(true) {
                        ", packed"
                    } else {
                        ""
                    }
                ))
                .unwrap_or_default(),
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        args: BenchArgs,
    }

    #[test]
    fn parses_and_runs() {
        let cli = Cli::try_parse_from([
            "bench",
            "--controller",
            "cu-log-mppi",
            "--samples",
            "50",
            "--cu-samples",
            "40",
            "--steps",
            "10",
            "--json",
            "--iters",
            "3",
            "--bank",
            "uniform",
            "--bank-size",
            "100",
            "--fast-noise",
            "--simd",
            "scalar",
        ])
        .unwrap();
        assert!(cli.args.json);
        assert_eq!(cli.args.cu_samples, 40);
        assert_eq!(cli.args.controller, ControllerKind::CuLogMppi);
        run(&cli.args).unwrap();
        assert!(Cli::try_parse_from(["bench", "--controller", "nope"]).is_err());
    }
}
