//! Building CU-MPPI's trajectory bank from a sampler or a trained model, and `cuniform bank`
//! files.
//!
//! A bank holds robot-frame trajectories from the origin: control sequences and the states they
//! produce under the true bicycle dynamics. Because the kinematic bicycle is SE(2)-equivariant,
//! a trajectory sampled from the origin and moved to the current pose has the distribution the
//! sampler gives from that pose, so the bank is sampled once and only transformed at run time.

use super::{
    read_trajectories, Sampler, Trajectories, TrajectoryBank, TrajectoryFile, UniformSampler,
};
use crate::config::{self, System};
use crate::dynamics::Dynamics;
use crate::error::{Error, Result};
use crate::flow::{FlowNetwork, FlowOptions, FlowSampler, SpreadMode};
use crate::levelset::LevelSets;
#[cfg(feature = "neural")]
use crate::neural::{Model, NeuralSampler};
use std::path::PathBuf;
use std::sync::Arc;

/// Sources of robot-frame trajectories for the CU variants' bank.
#[derive(Debug, Clone, PartialEq)]
pub enum BankSource {
    /// Uniformly random actions (a baseline bank, not C-Uniform).
    Uniform,
    /// Flow-network C-Uniform on the bicycle's coarse grid, built for the requested horizon;
    /// its action sequences are re-rolled through the true dynamics.
    Flow {
        /// Spreading of the flow.
        spread: SpreadMode,
    },
    /// Neural C-Uniform: trajectories sampled from a trained policy (any horizon, extrapolating
    /// beyond the trained one). Building it needs the `neural` feature.
    Neural(PathBuf),
    /// A trajectory file written by `cuniform bank` (truncated to the requested horizon).
    File(PathBuf),
}

/// The shipped Neural C-Uniform model (`models/neural-ks-coarse.safetensors`), looked up in the
/// working directory first, then in the source tree the binary was built from.
pub fn shipped_model() -> PathBuf {
    let rel = PathBuf::from("models/neural-ks-coarse.safetensors");
    if rel.exists() {
        rel
    } else {
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(rel)
    }
}

impl BankSource {
    /// Parse a `--bank` argument: `neural` (the shipped model), `uniform`, `flow`,
    /// `flow-balanced`, a `.safetensors` model or a `.traj` trajectory file.
    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "neural" => Ok(Self::Neural(shipped_model())),
            path if path.ends_with(".safetensors") => Ok(Self::Neural(PathBuf::from(path))),
            "uniform" => Ok(Self::Uniform),
            "flow" => Ok(Self::Flow {
                spread: SpreadMode::None,
            }),
            "flow-balanced" => Ok(Self::Flow {
                spread: SpreadMode::Balanced { sweeps: 30 },
            }),
            path if path.ends_with(".traj") || path.ends_with(".cuntraj") => {
                Ok(Self::File(PathBuf::from(path)))
            }
            other => Err(Error::Input(format!(
                "--bank `{other}`: expected neural, uniform, flow, flow-balanced, a .safetensors \
                 model or a .traj / .cuntraj bank file"
            ))),
        }
    }

    /// Robot-frame trajectories of `steps` steps for the paper's bicycle.
    pub fn trajectories(&self, n: usize, steps: usize, seed: u64) -> Result<Trajectories> {
        Ok(self.sample_with_system(n, steps, seed)?.0)
    }

    /// The trajectories and the system (vehicle, dt) they were sampled for.
    pub fn sample_with_system(
        &self,
        n: usize,
        steps: usize,
        seed: u64,
    ) -> Result<(Trajectories, System)> {
        self.sample_for(None, n, steps, seed)
    }

    /// Sample for the user's own `system` (vehicle, actions, dt): uniform actions and the flow
    /// are built on it, and a model or bank file must have been made for it (else
    /// [`Error::Mismatch`]). With `None`, the source's own system: the paper's car for uniform
    /// actions (`ks`) and the flow (`ks-coarse`), the model's or the file's embedded one.
    pub fn sample_for(
        &self,
        system: Option<&System>,
        n: usize,
        steps: usize,
        seed: u64,
    ) -> Result<(Trajectories, System)> {
        let own = |name: &str| -> Result<System> {
            Ok(match system {
                Some(s) => s.with_steps(steps),
                None => config::resolve(name)?.with_steps(steps),
            })
        };
        match self {
            Self::Uniform => {
                let sys = own("ks")?;
                Ok((UniformSampler::new(&sys).sample(n, steps, seed)?, sys))
            }
            Self::Flow { spread } => {
                let sys = own("ks-coarse")?;
                let ls = LevelSets::compute(&sys, false)?;
                let net = FlowNetwork::build(
                    &ls,
                    &FlowOptions {
                        spread: *spread,
                        ..Default::default()
                    },
                    false,
                )?;
                let mut t = FlowSampler::new(&net).sample(n, steps, seed)?;
                reroll(&sys, &mut t);
                Ok((t, sys))
            }
            #[cfg(feature = "neural")]
            Self::Neural(path) => match system {
                Some(s) => {
                    let sys = s.with_steps(steps);
                    let sampler = NeuralSampler::for_system(Model::load_for(path, s)?, &sys)?;
                    Ok((sampler.sample(n, steps, seed)?, sys))
                }
                None => {
                    let model = Model::load(path)?;
                    let sys = model.system.build()?.with_steps(steps);
                    let sampler = NeuralSampler::new(model)?;
                    Ok((sampler.sample(n, steps, seed)?, sys))
                }
            },
            #[cfg(not(feature = "neural"))]
            Self::Neural(path) => Err(Error::Input(format!(
                "the neural bank {} needs cuniform's `neural` feature",
                path.display()
            ))),
            Self::File(path) => {
                let f = read_trajectories(path)?;
                let made_for = f.config.build()?;
                if let Some(s) = system {
                    s.check_same_vehicle(&made_for, "bank file")?;
                }
                let t = truncate(f.trajectories, steps, n).map_err(|m| Error::format(path, m))?;
                Ok((t, system.unwrap_or(&made_for).with_steps(steps)))
            }
        }
    }

    /// Build a bank of `n` trajectories of `steps` steps (it records the source's vehicle).
    pub fn build(&self, n: usize, steps: usize, seed: u64) -> Result<Arc<TrajectoryBank>> {
        self.build_for(None, n, steps, seed)
    }

    /// [`BankSource::build`] for `system`'s vehicle when given (see [`BankSource::sample_for`]).
    pub fn build_for(
        &self,
        system: Option<&System>,
        n: usize,
        steps: usize,
        seed: u64,
    ) -> Result<Arc<TrajectoryBank>> {
        let (t, sys) = self.sample_for(system, n, steps, seed)?;
        Ok(Arc::new(TrajectoryBank::new(&t, &sys)?))
    }
}

/// A sampler whose action sequences are re-executed on the true (continuous) dynamics from
/// the origin: what a CU bank built from a flow sampler holds. The flow sampler itself moves
/// cell to cell on the level-set graph, so its trajectories never leave the level sets; the
/// re-rolled ones show how uniform its actions keep real trajectories.
pub struct Rerolled<'a, S: Sampler> {
    /// The sampler whose actions are replayed.
    pub inner: S,
    /// The system whose dynamics replay them.
    pub system: &'a System,
    /// Report name.
    pub name: String,
}

impl<S: Sampler> Sampler for Rerolled<'_, S> {
    fn name(&self) -> &str {
        &self.name
    }

    fn sample(&self, n: usize, steps: usize, seed: u64) -> Result<Trajectories> {
        let mut t = self.inner.sample(n, steps, seed)?;
        reroll(self.system, &mut t);
        Ok(t)
    }
}

/// Replace the states of `t` by the true rollout of its actions from the origin: through the
/// system's model for scalar actions, through its vehicle for control vectors (speed as a
/// control).
pub fn reroll(system: &System, t: &mut Trajectories) {
    let w = t.steps + 1;
    let d = t.dims;
    for i in 0..t.n {
        let mut s = [0.0; 3];
        t.states[i * w] = s;
        for k in 0..t.steps {
            let u = &t.actions[(i * t.steps + k) * d..(i * t.steps + k + 1) * d];
            s = match &system.vehicle {
                Some(v) if d > 1 => v.step(&s, u, system.dt),
                _ => system.model.step(&s, u[0], system.dt),
            };
            t.states[i * w + k + 1] = s;
        }
    }
}

/// The first `n` trajectories of `t`, cut to `steps` steps.
fn truncate(t: Trajectories, steps: usize, n: usize) -> std::result::Result<Trajectories, String> {
    if t.steps < steps {
        return Err(format!(
            "the bank holds {} steps, {steps} are needed",
            t.steps
        ));
    }
    let n = n.min(t.n);
    let d = t.dims;
    let mut out = Trajectories::zeros_dims(n, steps, d);
    for i in 0..n {
        out.states[i * (steps + 1)..(i + 1) * (steps + 1)]
            .copy_from_slice(&t.states_of(i)[..=steps]);
        out.actions[i * steps * d..(i + 1) * steps * d]
            .copy_from_slice(&t.actions_of(i)[..steps * d]);
    }
    Ok(out)
}

/// What `cuniform bank` writes: the trajectories with their provenance.
pub fn bank_file(
    source: &BankSource,
    system: Option<&System>,
    name: &str,
    n: usize,
    steps: usize,
    seed: u64,
) -> Result<TrajectoryFile> {
    let (trajectories, sys) = source.sample_for(system, n, steps, seed)?;
    Ok(TrajectoryFile {
        config: sys.config,
        sampler: name.to_string(),
        seed,
        trajectories,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sampler::write_trajectories;

    #[test]
    fn flow_bank_is_dynamically_consistent_and_files_truncate() {
        let src = BankSource::parse("flow").unwrap();
        let t = src.trajectories(500, 6, 1).unwrap();
        let sys = config::resolve("ks-coarse").unwrap();
        for i in [0, 250, 499] {
            let s = t.states_of(i);
            for (k, &u) in t.actions_of(i).iter().enumerate() {
                assert_eq!(sys.model.step(&s[k], u, sys.dt), s[k + 1]);
            }
        }
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("b.traj");
        write_trajectories(&bank_file(&src, None, "flow", 100, 6, 1).unwrap(), &p).unwrap();
        let from_file = BankSource::parse(p.to_str().unwrap()).unwrap();
        let cut = from_file.trajectories(50, 4, 0).unwrap();
        assert_eq!((cut.n, cut.steps), (50, 4));
        assert!(from_file.trajectories(10, 9, 0).is_err());
        assert!(BankSource::parse("nonsense").is_err());
        let neural = BankSource::parse("neural").unwrap();
        #[cfg(feature = "neural")]
        {
            let t = neural.trajectories(200, 22, 5).unwrap();
            assert_eq!((t.n, t.steps), (200, 22));
            assert_eq!(t, neural.trajectories(200, 22, 5).unwrap());
        }
        #[cfg(not(feature = "neural"))]
        assert!(neural.trajectories(200, 22, 5).is_err());
    }
}
