//! The `cuniform` command line: argument parsing and dispatch only; the work is in the library.
//!
//! Every subcommand has `--help`. With `--json` a subcommand prints exactly one JSON object on
//! stdout. Errors print `error: ...` on stderr and exit with code 2.

pub mod bank;
pub mod bench;
mod common;
pub mod demo;
pub mod experiment;
pub mod flow;
pub mod levelsets;
pub mod plot;
pub mod prepare;
pub mod report;
pub mod run;
pub mod sample;
pub mod train;
pub mod uniformity;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

/// C-Uniform trajectory sampling and CU-MPPI controllers.
#[derive(Parser, Debug)]
#[command(name = "cuniform", version, about, long_about = None)]
pub struct Cli {
    /// The subcommand to run.
    #[command(subcommand)]
    pub command: Command,
}

/// All subcommands.
#[derive(Subcommand, Debug)]
pub enum Command {
    /// The main job on built-in defaults: level sets, flow C-Uniform and uniformity, with pictures.
    Demo(demo::DemoArgs),
    /// Compute reachable level sets and save them.
    Levelsets(levelsets::LevelsetsArgs),
    /// Build the flow-network C-Uniform sampler from level sets and save it.
    Flow(flow::FlowArgs),
    /// Sample trajectories and write them as CSV.
    Sample(sample::SampleArgs),
    /// One-step and trajectory-based uniformity of a sampler.
    Uniformity(uniformity::UniformityArgs),
    /// Figures.
    #[command(subcommand)]
    Plot(plot::PlotCommand),
    /// Pre-sample the robot-frame trajectory bank CU-MPPI draws from.
    Bank(bank::BankArgs),
    /// Train a Neural C-Uniform policy on a system's level sets.
    Train(train::TrainArgs),
    /// Level sets, Neural C-Uniform (or flow, or uniform) and the bank for one vehicle file.
    Prepare(prepare::PrepareArgs),
    /// Time the control step of a controller on a fixed costmap scene.
    Bench(bench::BenchArgs),
    /// One closed-loop episode with a picture.
    Run(run::RunArgs),
    /// The paper's experiments.
    #[command(subcommand)]
    Experiment(experiment::ExperimentCommand),
    /// Reports over experiment results.
    #[command(subcommand)]
    Report(report::ReportCommand),
}

/// Parse the process arguments, run, and map errors to exit code 2.
pub fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match &cli.command {
        Command::Demo(a) => demo::run(a),
        Command::Levelsets(a) => levelsets::run(a),
        Command::Flow(a) => flow::run(a),
        Command::Sample(a) => sample::run(a),
        Command::Uniformity(a) => uniformity::run(a),
        Command::Plot(p) => plot::run(p),
        Command::Bank(a) => bank::run(a),
        Command::Bench(a) => bench::run(a),
        Command::Train(a) => train::run(a),
        Command::Prepare(a) => prepare::run(a),
        Command::Run(a) => run::run(a),
        Command::Experiment(c) => experiment::run(c),
        Command::Report(c) => report::run(c),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(2)
        }
    }
}
