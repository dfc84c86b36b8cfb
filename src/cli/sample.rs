//! `cuniform sample`: draw trajectories and write them as CSV.

use super::common::{print_json, SamplerArgs};
use clap::Args;
use cuniform::error::Result;
use cuniform::fileio::write_atomic;
use cuniform::limits;
use serde::Serialize;
use std::fmt::Write;
use std::path::PathBuf;

/// Arguments of `cuniform sample`.
#[derive(Args, Debug)]
pub struct SampleArgs {
    /// Sampler, system and seed.
    #[command(flatten)]
    pub sampler: SamplerArgs,
    /// Number of trajectories.
    #[arg(long, default_value_t = 10_000)]
    pub n: usize,
    /// Output CSV: `trajectory,step,x,y,heading,action` (action empty on the last state).
    #[arg(long)]
    pub out: PathBuf,
    /// Print one JSON summary object on stdout.
    #[arg(long)]
    pub json: bool,
}

#[derive(Serialize)]
struct Summary {
    sampler: String,
    n: usize,
    steps: usize,
    out: PathBuf,
}

/// Run `cuniform sample`.
pub fn run(a: &SampleArgs) -> Result<()> {
    limits::count("--n", a.n, limits::MAX_TRAJECTORIES)?;
    let p = a.sampler.prepare()?;
    let steps = p.levelsets.steps();
    limits::trajectories("--n", a.n, steps)?;
    let trajs = p.sampler().sample(a.n, steps, a.sampler.seed)?;
    let mut csv = String::with_capacity(trajs.n * (steps + 1) * 48);
    csv.push_str("trajectory,step,x,y,heading,action\n");
    for i in 0..trajs.n {
        let states = trajs.states_of(i);
        let actions = trajs.actions_of(i);
        for (t, s) in states.iter().enumerate() {
            let _ = write!(csv, "{i},{t},{},{},{},", s[0], s[1], s[2]);
            if let Some(u) = actions.get(t) {
                let _ = write!(csv, "{u}");
            }
            csv.push('\n');
        }
    }
    write_atomic(&a.out, csv.as_bytes())?;
    let s = Summary {
        sampler: p.sampler().name().to_string(),
        n: trajs.n,
        steps,
        out: a.out.clone(),
    };
    if a.json {
        print_json(&s)
    } else {
        println!(
            "{} trajectories of {} steps from `{}` written to {}",
            s.n,
            s.steps,
            s.sampler,
            a.out.display()
        );
        Ok(())
    }
}
