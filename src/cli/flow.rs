//! `cuniform flow`: build the flow-network C-Uniform sampler from saved level sets.

use super::common::{print_json, show_progress};
use clap::Args;
use cuniform::error::Result;
use cuniform::flow::{write_flow, ArcSource, FlowNetwork, FlowOptions, SpreadMode};
use cuniform::levelset::read_levelsets;
use serde::Serialize;
use std::path::PathBuf;

/// Arguments of `cuniform flow`.
#[derive(Args, Debug)]
pub struct FlowArgs {
    /// Level sets written by `cuniform levelsets`.
    #[arg(long)]
    pub levelsets: PathBuf,
    /// Output file (binary flow-network format, self-contained).
    #[arg(long)]
    pub out: PathBuf,
    /// How each cell's flow is spread: `none` (an arbitrary maximum flow, the original
    /// method), `proportional`, or `balanced` (keeps long trajectories uniform).
    #[arg(long, default_value = "none")]
    pub spread: String,
    /// Iterations / sweeps of the spreading pass.
    #[arg(long, default_value_t = 30)]
    pub sweeps: u32,
    /// The states each cell's arcs leave from: `sub-cells` (its 3-per-dimension sub-cell
    /// samples, the paper's graph) or `exact-states` (the exact reachable states of
    /// `[levelset] propagation = "states"` sets).
    #[arg(long, default_value = "sub-cells")]
    pub arcs: String,
    /// Print one JSON object (`flow_ratio` per transition, `seconds`, ...) on stdout.
    #[arg(long)]
    pub json: bool,
}

#[derive(Serialize)]
struct Summary {
    flow_ratio: Vec<f64>,
    zero_outflow_cells: Vec<usize>,
    seconds: f64,
    graph_seconds: f64,
    max_flow_seconds: f64,
    spread_seconds: f64,
    spread: String,
    arcs: String,
    out: PathBuf,
}

/// Parse `--spread` and `--sweeps`.
pub fn spread_mode(name: &str, sweeps: u32) -> Result<SpreadMode> {
    if sweeps > 10_000 {
        return Err(cuniform::Error::Input(format!(
            "--sweeps must be at most 10000, got {sweeps}"
        )));
    }
    SpreadMode::from_name(name, sweeps)
}

/// Run `cuniform flow`.
pub fn run(a: &FlowArgs) -> Result<()> {
    let options = FlowOptions {
        spread: spread_mode(&a.spread, a.sweeps)?,
        arcs: ArcSource::from_name(&a.arcs)?,
    };
    let ls = read_levelsets(&a.levelsets)?;
    let (net, times) = FlowNetwork::build_timed(&ls, &options, show_progress())?;
    write_flow(&net, &a.out)?;
    let s = Summary {
        flow_ratio: net.flow_ratios(),
        zero_outflow_cells: net.zero_outflow_counts(),
        seconds: times.graph + times.max_flow + times.spread,
        graph_seconds: times.graph,
        max_flow_seconds: times.max_flow,
        spread_seconds: times.spread,
        spread: net.spread.name().to_string(),
        arcs: net.arcs.name().to_string(),
        out: a.out.clone(),
    };
    if a.json {
        print_json(&s)
    } else {
        let r: Vec<String> = s.flow_ratio.iter().map(|r| format!("{r:.3}")).collect();
        println!("flow ratio per transition: {}", r.join(", "));
        println!(
            "graph {:.2} s, max flow {:.2} s, spread {:.2} s; written to {}",
            s.graph_seconds,
            s.max_flow_seconds,
            s.spread_seconds,
            a.out.display()
        );
        Ok(())
    }
}
