//! Pieces shared by several subcommands: sampler selection and output helpers.

use clap::builder::{PossibleValue, TypedValueParser};
use clap::{Args, ValueEnum};
use cuniform::config::{self, System};
use cuniform::control::{registry, ControllerKind};
use cuniform::error::{Error, Result};
use cuniform::experiment::uniformity::{self, UniformityReport};
use cuniform::flow::{read_flow, FlowNetwork, FlowOptions, FlowSampler, SpreadMode};
use cuniform::levelset::{read_levelsets, LevelSets};
use cuniform::metrics;
use cuniform::neural::{Model, NeuralSampler};
use cuniform::sampler::shipped_model;
use cuniform::sampler::{Sampler, UniformSampler};
use std::ffi::OsStr;
use std::io::IsTerminal;
use std::path::PathBuf;

/// Which sampler to use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum SamplerKind {
    /// Uniformly random actions (the baseline).
    Uniform,
    /// Flow-network C-Uniform (the original method).
    Flow,
    /// Neural C-Uniform: a trained policy (`--model`, default the shipped one).
    Neural,
    /// Neural C-Uniform's graph variant: cell-to-cell walks on the level-set graph, arcs
    /// weighted by the policy's probabilities (`--model`, default the shipped one).
    NeuralGraph,
}

/// Where the system and level sets come from, and which sampler draws.
#[derive(Args, Debug, Clone)]
pub struct SamplerArgs {
    /// Sampler.
    #[arg(long, value_enum, default_value = "uniform")]
    pub sampler: SamplerKind,
    /// System config: a built-in name (ks, ks-coarse, dubins, dubins-disjoint, random-walk) or a
    /// .toml path (default ks-coarse). With --levelsets or --flow the file's embedded config is
    /// used, and a --config for another vehicle or time step is an error.
    #[arg(long)]
    pub config: Option<String>,
    /// Level sets computed earlier by `cuniform levelsets`.
    #[arg(long)]
    pub levelsets: Option<PathBuf>,
    /// Flow network written by `cuniform flow` (flow sampler; built on the fly if absent).
    #[arg(long)]
    pub flow: Option<PathBuf>,
    /// Neural C-Uniform model (neural sampler); default: the shipped
    /// `models/neural-ks-coarse.safetensors`. It must match the system's dynamics and dt; its
    /// horizon may be exceeded (the policy extrapolates).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Flow spreading when the network is built on the fly: none, proportional or balanced.
    #[arg(long, default_value = "none")]
    pub spread: String,
    /// Horizon in seconds (default: the config's). Level sets are recomputed if it differs.
    #[arg(long)]
    pub horizon: Option<f64>,
    /// Random seed.
    #[arg(long, default_value_t = 2025)]
    pub seed: u64,
}

/// The sampler behind a [`Prepared`].
enum Source {
    Uniform(Box<UniformSampler>),
    Flow(Box<FlowNetwork>),
    Neural(Box<NeuralSampler>),
    /// A [`FlowNetwork::from_policy`] graph (sampled like a flow, named apart).
    NeuralGraph(Box<FlowNetwork>),
}

/// A sampler together with the level sets it is judged on.
pub struct Prepared {
    /// Level sets on the level-set grid, at the requested horizon.
    pub levelsets: LevelSets,
    source: Source,
}

/// Whether progress bars should be drawn (stderr is a terminal).
pub fn show_progress() -> bool {
    std::io::stderr().is_terminal()
}

fn system_at(base: &System, horizon: Option<f64>) -> Result<System> {
    match horizon {
        None => Ok(base.clone()),
        Some(h) => {
            if !h.is_finite() || h <= 0.0 {
                return Err(Error::Input(format!("--horizon must be positive, got {h}")));
            }
            let steps = config::steps_for(h, base.dt);
            if steps == 0 {
                return Err(Error::Input(format!(
                    "--horizon {h} s is shorter than one step of {} s",
                    base.dt
                )));
            }
            Ok(base.with_steps(steps))
        }
    }
}

impl SamplerArgs {
    /// Build the level sets and the sampler.
    pub fn prepare(&self) -> Result<Prepared> {
        let show = show_progress();
        let neural = matches!(self.sampler, SamplerKind::Neural | SamplerKind::NeuralGraph);
        if self.model.is_some() && !neural {
            return Err(Error::Input(
                "--model needs --sampler neural or neural-graph".into(),
            ));
        }
        if let Some(path) = &self.flow {
            if self.sampler != SamplerKind::Flow {
                return Err(Error::Input("--flow needs --sampler flow".into()));
            }
            let net = read_flow(path)?;
            self.check_config(&net.levelsets.system, "flow network")?;
            if let Some(h) = self.horizon {
                let steps = config::steps_for(h, net.levelsets.system.dt);
                if steps != net.steps() {
                    return Err(Error::Input(format!(
                        "the flow network covers {} steps; --horizon {h} s needs {steps} (flow \
                         C-Uniform cannot extrapolate: build level sets and flow for that horizon)",
                        net.steps()
                    )));
                }
            }
            return Ok(Prepared {
                levelsets: net.levelsets.clone(),
                source: Source::Flow(Box::new(net)),
            });
        }
        let (base, stored) = match &self.levelsets {
            Some(p) => {
                let ls = read_levelsets(p)?;
                self.check_config(&ls.system, "level-set file")?;
                (ls.system.clone(), Some(ls))
            }
            None => (
                config::resolve(self.config.as_deref().unwrap_or("ks-coarse"))?,
                None,
            ),
        };
        let system = system_at(&base, self.horizon)?;
        let levelsets = match stored {
            Some(ls) if ls.steps() == system.steps => ls,
            _ => LevelSets::compute(&system, show)?,
        };
        let source =
            match self.sampler {
                SamplerKind::Uniform => Source::Uniform(Box::new(UniformSampler::new(&system))),
                SamplerKind::Flow => {
                    let options = FlowOptions {
                        spread: SpreadMode::from_name(&self.spread, 30)?,
                        ..Default::default()
                    };
                    Source::Flow(Box::new(FlowNetwork::build(&levelsets, &options, show)?))
                }
                SamplerKind::Neural => Source::Neural(Box::new(self.neural_sampler(&system)?)),
                SamplerKind::NeuralGraph => Source::NeuralGraph(Box::new(
                    FlowNetwork::from_policy(&levelsets, &self.neural_sampler(&system)?, show)?,
                )),
            };
        Ok(Prepared { levelsets, source })
    }

    /// With an explicit --config, error unless the artefact's system is that vehicle.
    fn check_config(&self, artefact: &System, what: &str) -> Result<()> {
        match &self.config {
            Some(c) => config::resolve(c)?.check_same_vehicle(artefact, what),
            None => Ok(()),
        }
    }

    /// The `--model` policy (default the shipped model) as a sampler for `system`.
    fn neural_sampler(&self, system: &System) -> Result<NeuralSampler> {
        let path = self.model.clone().unwrap_or_else(shipped_model);
        NeuralSampler::for_system(Model::load_for(&path, system)?, system)
    }
}

impl Prepared {
    /// The sampler.
    pub fn sampler(&self) -> Box<dyn Sampler + '_> {
        match &self.source {
            Source::Uniform(u) => Box::new(u.as_ref().clone()),
            Source::Flow(net) => Box::new(FlowSampler::new(net)),
            Source::Neural(n) => Box::new(n.as_ref()),
            Source::NeuralGraph(net) => Box::new(FlowSampler::new(net).named("neural-graph")),
        }
    }

    /// Run the uniformity evaluation with `n` trajectories.
    pub fn evaluate(&self, n: usize, seed: u64) -> Result<UniformityReport> {
        if n == 0 {
            return Err(Error::Input("--n must be at least 1".into()));
        }
        let ls = &self.levelsets;
        let one_step = match &self.source {
            Source::Uniform(u) => metrics::one_step(ls, u.as_ref()),
            Source::Flow(net) | Source::NeuralGraph(net) => net.one_step(),
            Source::Neural(n) => metrics::one_step(ls, n.as_ref()),
        };
        let analysis = if ls.system.analysis_grid == ls.system.grid {
            ls.clone()
        } else {
            LevelSets::compute_on(&ls.system, &ls.system.analysis_grid, show_progress())?
        };
        uniformity::evaluate(
            self.sampler().as_ref(),
            one_step,
            ls,
            &analysis,
            None,
            n,
            seed,
        )
    }
}

/// Parses `--controller` values into a [`ControllerKind`] by the names of
/// [`registry::CONTROLLERS`] (`-` and `_` are interchangeable); `--help` lists them.
#[derive(Debug, Clone, Copy)]
pub struct ControllerParser;

impl TypedValueParser for ControllerParser {
    type Value = ControllerKind;

    fn parse_ref(
        &self,
        cmd: &clap::Command,
        arg: Option<&clap::Arg>,
        value: &OsStr,
    ) -> std::result::Result<ControllerKind, clap::Error> {
        let name = value.to_string_lossy();
        registry::lookup(&name).map(|c| c.kind).ok_or_else(|| {
            let arg = arg.map_or_else(|| "--controller".to_string(), |a| a.to_string());
            let names: Vec<&str> = registry::names().collect();
            clap::Error::raw(
                clap::error::ErrorKind::InvalidValue,
                format!(
                    "invalid value '{name}' for '{arg}' (possible values: {})\n",
                    names.join(", ")
                ),
            )
            .with_cmd(cmd)
        })
    }

    fn possible_values(&self) -> Option<Box<dyn Iterator<Item = PossibleValue> + '_>> {
        Some(Box::new(
            registry::CONTROLLERS
                .iter()
                .map(|c| PossibleValue::new(c.name).help(c.summary)),
        ))
    }
}

/// Print `value` as one JSON object on stdout.
pub fn print_json(value: &impl serde::Serialize) -> Result<()> {
    let s = serde_json::to_string(value)
        .map_err(|e| Error::Input(format!("cannot serialise the result: {e}")))?;
    println!("{s}");
    Ok(())
}
