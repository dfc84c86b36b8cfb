//! `cuniform bench`: time the control step of one controller on the fixed costmap scene.

use super::common::ControllerParser;
use cuniform::control::bench::{run as run_bench, BenchSpec};
use cuniform::control::ControllerKind;
use cuniform::error::Result;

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
}

/// Run the benchmark and print the report (JSON with `--json`, else one line per figure).
pub fn run(args: &BenchArgs) -> Result<()> {
    let spec = BenchSpec {
        controller: args.controller,
        samples: args.samples,
        cu_samples: args.cu_samples,
        steps: args.steps,
        iters: args.iters,
        ..BenchSpec::default()
    };
    let r = run_bench(&spec)?;
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&r).expect("report serialises")
        );
    } else {
        println!(
            "{}: median {:.3} ms, p99 {:.3} ms, max {:.3} ms, {:.2} ns/sample-step \
             (rollout {:.2}), {} rollouts x {} steps, {} threads",
            r.controller,
            r.median_ms,
            r.p99_ms,
            r.max_ms,
            r.ns_per_sample_step,
            r.rollout_ns_per_sample_step,
            r.rollouts_per_step,
            r.steps,
            r.threads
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
        ])
        .unwrap();
        assert!(cli.args.json);
        assert_eq!(cli.args.cu_samples, 40);
        assert_eq!(cli.args.controller, ControllerKind::CuLogMppi);
        run(&cli.args).unwrap();
        assert!(Cli::try_parse_from(["bench", "--controller", "nope"]).is_err());
    }
}
