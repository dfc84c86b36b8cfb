//! `cuniform report merge`: combine the shards of an experiment into one set of tables.

use clap::{Args, Subcommand};
use cuniform::error::{Error, Result};
use cuniform::experiment::suite::{self, Results};
use std::path::PathBuf;

/// Report subcommands.
#[derive(Subcommand, Debug)]
pub enum ReportCommand {
    /// Merge shard results (`rows*.json`) of one experiment.
    Merge(MergeArgs),
}

/// Arguments of `cuniform report merge`.
#[derive(Args, Debug)]
pub struct MergeArgs {
    /// Shard result files (`rows-shard-i-of-n.json`) or folders holding them.
    #[arg(required = true)]
    pub inputs: Vec<PathBuf>,
    /// Output folder for the merged `rows.json` and `table.md`.
    #[arg(long)]
    pub out: PathBuf,
    /// Merge an incomplete shard set (with a warning) instead of refusing it.
    #[arg(long)]
    pub allow_partial: bool,
}

/// Run a report subcommand.
pub fn run(c: &ReportCommand) -> Result<()> {
    let ReportCommand::Merge(a) = c;
    let mut files = Vec::new();
    for p in &a.inputs {
        if p.is_dir() {
            let rd = std::fs::read_dir(p).map_err(|e| Error::io(p, e))?;
            let mut found: Vec<PathBuf> = rd
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|f| {
                    f.file_name()
                        .and_then(|n| n.to_str())
                        .is_some_and(|n| n.starts_with("rows") && n.ends_with(".json"))
                })
                .collect();
            found.sort();
            files.extend(found);
        } else {
            files.push(p.clone());
        }
    }
    let mut parts = Vec::new();
    for f in &files {
        let text = std::fs::read_to_string(f).map_err(|e| Error::io(f, e))?;
        let r: Results = serde_json::from_str(&text)
            .map_err(|e| Error::format(f, format!("not an experiment results file: {e}")))?;
        parts.push(r);
    }
    let (merged, warnings) = suite::merge_checked(&parts, a.allow_partial)?;
    for w in &warnings {
        eprintln!("warning: {w}");
    }
    suite::write_results(&merged, &a.out)?;
    print!("{}", suite::table(&merged));
    println!("merged {} files into {}", files.len(), a.out.display());
    Ok(())
}
