//! `cuniform train`: compute the level sets of a system, train a Neural C-Uniform policy on them
//! and write the model (safetensors) and, optionally, a JSON-lines training log.

use cuniform::config;
use cuniform::error::{Error, Result};
use cuniform::levelset::LevelSets;
use cuniform::neural::{self, Assignment, Engine, Norm, Sources, TrainConfig};
use std::io::IsTerminal;
use std::path::PathBuf;

/// Arguments of `cuniform train`.
#[derive(clap::Args, Debug)]
pub struct TrainArgs {
    /// System: a built-in name (`ks`, `ks-coarse`, `dubins`, `random-walk`, ...) or a `.toml` file.
    #[arg(long, default_value = "ks")]
    pub config: String,
    /// Training options as a TOML file (fields of `TrainConfig`); flags below override it.
    #[arg(long)]
    pub train_config: Option<PathBuf>,
    /// Output model file (safetensors).
    #[arg(long)]
    pub out: PathBuf,
    /// JSON-lines training log (one object per level and epoch).
    #[arg(long)]
    pub log: Option<PathBuf>,
    /// Epochs (default 20).
    #[arg(long)]
    pub epochs: Option<usize>,
    /// Seed of weights, padding jitter and batch order (default 0).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Number of policy actions (default 45).
    #[arg(long)]
    pub actions: Option<usize>,
    /// Kernel sharpness beta (default 20).
    #[arg(long)]
    pub beta: Option<f64>,
    /// Sparse soft-assignment radius (default 0.5).
    #[arg(long)]
    pub cutoff: Option<f64>,
    /// Adam learning rate (default 1e-4).
    #[arg(long)]
    pub lr: Option<f64>,
    /// Dense soft assignment (slow; for checking); same as `--assignment dense`.
    #[arg(long)]
    pub dense: bool,
    /// Soft assignment: `sparse` (k-d tree radius search, default), `dense` (checking) or
    /// `grid` (lattice deposit and FFT convolution; fast on fine grids).
    #[arg(long, value_parser = parse_assignment)]
    pub assignment: Option<Assignment>,
    /// Grid assignment: lattice nodes per level-set cell and dimension (default 1).
    #[arg(long)]
    pub refine: Option<usize>,
    /// Grid assignment: lattice nodes per heading bin (default: same as `--refine`).
    #[arg(long)]
    pub refine_heading: Option<usize>,
    /// Grid assignment: refine each level further while its lattice holds at most this many
    /// values (default 500000; 0: off).
    #[arg(long)]
    pub lattice_budget: Option<usize>,
    /// Grid assignment: refresh when the mass deposited since the last refresh exceeds this
    /// fraction of the level's total (default 0.25; 0: every batch).
    #[arg(long)]
    pub refresh_fraction: Option<f64>,
    /// Grid assignment: also refresh every this many batches (default 0: off).
    #[arg(long)]
    pub refresh_every: Option<usize>,
    /// Levels whose source level has at most this many cells count only the current batch
    /// (default 0: accumulate over the level everywhere, as Algorithm 1 does).
    #[arg(long)]
    pub batch_counts_below: Option<usize>,
    /// Pad each source level with jittered copies to about this many states (default: the
    /// largest source level, as the release does).
    #[arg(long)]
    pub pad_to: Option<usize>,
    /// Train every level on about this many states per epoch: smaller levels are padded to it
    /// (replacing `--pad-to`), larger ones use a fresh seeded subset each epoch (default: off).
    #[arg(long)]
    pub level_states: Option<usize>,
    /// What each transition trains from: `centres` (default: cell centres with jittered
    /// copies), `exact-cells` (the exact states of `[levelset] propagation = "states"` sets,
    /// balanced per cell) or `exact-states` (each exact state once).
    #[arg(long, value_parser = parse_sources)]
    pub sources: Option<Sources>,
    /// Network implementation: `burn` (default; reproduces the shipped models bit for bit) or
    /// `fused` (plain-Rust fused forward/backward and Adam: the same network and model format,
    /// several times faster per batch, deterministic but not bit-identical to burn).
    #[arg(long, value_parser = parse_engine)]
    pub engine: Option<Engine>,
    /// Stop each level after this many batches (timing estimates on big grids).
    #[arg(long)]
    pub max_batches: Option<usize>,
    /// The reference's behaviour: BatchNorm and an untrained (uniform) first step.
    #[arg(long)]
    pub faithful: bool,
    /// Train only these transitions k (L_k -> L_{k+1}), comma separated.
    #[arg(long, value_delimiter = ',')]
    pub levels: Option<Vec<usize>>,
    /// Skip the per-level one-step uniformity evaluation.
    #[arg(long)]
    pub no_eval: bool,
    /// No progress bars.
    #[arg(long)]
    pub quiet: bool,
}

impl TrainArgs {
    /// The training configuration these arguments describe.
    pub fn train_config(&self) -> Result<TrainConfig> {
        let mut cfg = match &self.train_config {
            Some(p) => {
                let text = std::fs::read_to_string(p).map_err(|e| Error::io(p, e))?;
                toml::from_str(&text).map_err(|e| Error::Parse {
                    path: p.clone(),
                    message: e.to_string(),
                })?
            }
            None if self.faithful => TrainConfig::faithful(),
            None => TrainConfig::default(),
        };
        if self.faithful {
            cfg.norm = Norm::Batch;
            cfg.train_first = false;
        }
        if let Some(v) = self.epochs {
            cfg.epochs = v;
        }
        if let Some(v) = self.seed {
            cfg.seed = v;
        }
        if let Some(v) = self.actions {
            cfg.actions.count = v;
        }
        if let Some(v) = self.beta {
            cfg.beta = v;
        }
        if let Some(v) = self.cutoff {
            cfg.cutoff = v;
        }
        if let Some(v) = self.lr {
            cfg.lr = v;
        }
        if let Some(a) = self.assignment {
            if self.dense && a != Assignment::Dense {
                return Err(Error::config(
                    "assignment",
                    "--dense contradicts --assignment",
                ));
            }
            cfg.assignment = a;
        }
        if self.dense {
            cfg.assignment = Assignment::Dense;
        }
        if let Some(v) = self.refine {
            cfg.refine = v;
        }
        if let Some(v) = self.refine_heading {
            cfg.refine_heading = v;
        }
        if let Some(v) = self.lattice_budget {
            cfg.lattice_budget = v;
        }
        if let Some(v) = self.refresh_fraction {
            cfg.refresh_fraction = v;
        }
        if let Some(v) = self.refresh_every {
            cfg.refresh_every = v;
        }
        if let Some(v) = self.batch_counts_below {
            cfg.batch_counts_below = v;
        }
        if self.pad_to.is_some() {
            cfg.pad_to = self.pad_to;
        }
        if self.level_states.is_some() {
            cfg.level_states = self.level_states;
        }
        if let Some(e) = self.engine {
            cfg.engine = e;
        }
        if let Some(v) = self.sources {
            cfg.sources = v;
        }
        if self.max_batches.is_some() {
            cfg.max_batches = self.max_batches;
        }
        if self.levels.is_some() {
            cfg.levels = self.levels.clone();
        }
        if self.no_eval {
            cfg.evaluate = false;
        }
        if self.log.is_some() {
            cfg.log = self.log.clone();
        }
        cfg.validate()?;
        Ok(cfg)
    }
}

/// Parse an `--assignment` value.
fn parse_assignment(s: &str) -> std::result::Result<Assignment, String> {
    match s {
        "sparse" => Ok(Assignment::Sparse),
        "dense" => Ok(Assignment::Dense),
        "grid" => Ok(Assignment::Grid),
        other => Err(format!(
            "unknown assignment `{other}` (expected sparse, dense or grid)"
        )),
    }
}

/// Parse an `--engine` value.
fn parse_engine(s: &str) -> std::result::Result<Engine, String> {
    match s {
        "burn" => Ok(Engine::Burn),
        "fused" => Ok(Engine::Fused),
        other => Err(format!("unknown engine `{other}` (expected burn or fused)")),
    }
}

fn parse_sources(s: &str) -> std::result::Result<Sources, String> {
    match s {
        "centres" => Ok(Sources::Centres),
        "exact-cells" => Ok(Sources::ExactCells),
        "exact-states" => Ok(Sources::ExactStates),
        other => Err(format!(
            "unknown sources `{other}` (expected centres, exact-cells or exact-states)"
        )),
    }
}

/// Run `cuniform train`.
pub fn run(args: &TrainArgs) -> Result<()> {
    let show = !args.quiet && std::io::stderr().is_terminal();
    let system = config::resolve(&args.config)?;
    let cfg = args.train_config()?;
    let ls = LevelSets::compute(&system, show)?;
    eprintln!("level sets |L_t|: {:?}", ls.sizes());
    let (model, report) = neural::train(&cfg, &ls, show)?;
    model.save(&args.out)?;
    let per_epoch = report.seconds / report.epochs.len().max(1) as f64;
    eprintln!(
        "trained {} epochs in {:.1} s ({per_epoch:.1} s/epoch), kept epoch {}; wrote {}",
        report.epochs.len(),
        report.seconds,
        report.best_epoch,
        args.out.display()
    );
    if !report.final_one_step.is_empty() {
        eprintln!("transition  one-step(model)  one-step(uniform actions)");
        for ((k, m), b) in report
            .transitions
            .iter()
            .zip(&report.final_one_step)
            .zip(&report.baseline_one_step)
        {
            eprintln!("L{k:>2}->L{:<2}   {m:.4}           {b:.4}", k + 1);
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;
    use cuniform::neural::Model;

    #[test]
    fn cli_trains_and_writes_model_and_log() {
        #[derive(Parser)]
        struct W {
            #[command(flatten)]
            a: TrainArgs,
        }
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("m.safetensors");
        let log = dir.path().join("log.jsonl");
        let toml = dir.path().join("sys.toml");
        let text = cuniform::config::builtin("ks-coarse")
            .unwrap()
            .replace("horizon = 3.0", "horizon = 0.4");
        std::fs::write(&toml, text).unwrap();
        let w = W::parse_from([
            "x",
            "--config",
            toml.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--log",
            log.to_str().unwrap(),
            "--epochs",
            "2",
            "--actions",
            "5",
            "--seed",
            "9",
            "--quiet",
        ]);
        run(&w.a).unwrap();
        let m = Model::load(&out).unwrap();
        assert_eq!(m.meta.train.seed, 9);
        assert_eq!(m.action_count(), 5);
        let lines: Vec<serde_json::Value> = std::fs::read_to_string(&log)
            .unwrap()
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        // 2 epochs x (2 levels + 1 epoch line).
        assert_eq!(lines.len(), 6);
        assert!(lines.iter().any(|l| l["kind"] == "epoch"));
        assert!(lines
            .iter()
            .filter(|l| l["kind"] == "level")
            .all(|l| l["one_step"].as_f64().is_some() && l["loss"].as_f64().is_some()));
    }

    #[test]
    fn cli_grid_options_are_checked() {
        #[derive(Parser)]
        struct W {
            #[command(flatten)]
            a: TrainArgs,
        }
        let parse = |extra: &[&str]| {
            let mut v = vec!["x", "--out", "m.safetensors"];
            v.extend_from_slice(extra);
            W::try_parse_from(v).map(|w| w.a.train_config())
        };
        let cfg = parse(&[
            "--assignment",
            "grid",
            "--refine",
            "2",
            "--refresh-fraction",
            "0.1",
        ])
        .unwrap()
        .unwrap();
        assert_eq!(cfg.assignment, Assignment::Grid);
        assert_eq!((cfg.refine, cfg.refresh_fraction), (2, 0.1));
        assert_eq!(
            parse(&["--dense"]).unwrap().unwrap().assignment,
            Assignment::Dense
        );
        assert!(parse(&["--assignment", "bogus"]).is_err());
        assert!(parse(&["--engine", "bogus"]).is_err());
        assert_eq!(parse(&[]).unwrap().unwrap().engine, Engine::Burn);
        assert_eq!(
            parse(&["--engine", "fused"]).unwrap().unwrap().engine,
            Engine::Fused
        );
        assert_eq!(
            parse(&["--pad-to", "500"]).unwrap().unwrap().pad_to,
            Some(500)
        );
        for bad in [
            &["--refine", "0"][..],
            &["--refresh-fraction", "NaN"],
            &["--refresh-fraction", "2"],
            &["--dense", "--assignment", "grid"],
            &["--pad-to", "0"],
            &["--level-states", "10"],
        ] {
            match parse(bad).unwrap() {
                Err(Error::Config { .. }) => {}
                other => panic!("{bad:?}: {other:?}"),
            }
        }
    }
}
