//! The uniformity experiment (paper Figs. 1 and 4); the evaluation of one sampler is
//! [`crate::metrics::evaluate`], re-exported here.

pub use crate::metrics::{evaluate, UniformityReport};

use crate::error::{Error, Result};
use crate::levelset::LevelSets;
use crate::metrics::{self, OneStep};
use crate::sampler::Sampler;

/// Options of the uniformity experiment (the paper's Figs. 1 and 4).
#[derive(Debug, Clone)]
pub struct UniformityOptions {
    /// The Neural C-Uniform model to evaluate; trained first when `train` is set.
    pub model: std::path::PathBuf,
    /// Train a model on the model's system (3 s) before evaluating (written to `out/model.safetensors`).
    pub train: Option<crate::neural::TrainConfig>,
    /// System to train on when `train` is set (built-in name or path).
    pub system: String,
    /// Evaluation horizon (s); the paper evaluates a 3 s model on 4 s (20 steps, 21 level sets).
    pub horizon: f64,
    /// Trajectories per sampler for the trajectory metric.
    pub n: usize,
    /// Seed of every sample.
    pub seed: u64,
    /// Output folder.
    pub out: std::path::PathBuf,
    /// The states the flow samplers' arcs leave from ([`crate::flow::ArcSource`]; exact
    /// states need `states`-propagated level sets).
    pub flow_arcs: crate::flow::ArcSource,
    /// Show progress bars.
    pub show: bool,
}

/// Run the uniformity experiment: one-step and trajectory-based uniformity per level for the
/// neural sampler (continuous rollouts, and its graph variant: cell-to-cell walks with the
/// network's probabilities, [`crate::flow::FlowNetwork::from_policy`]), flow (plain and
/// balanced; the balanced one also with its actions re-executed on the continuous dynamics)
/// and uniform-action samplers at the evaluation horizon, as
/// a JSON and markdown table and two bar charts; plus the Fig. 1 comparison (10 000 samples of
/// MPPI with Sigma 0.05 and 0.1, log-MPPI, Neural C-Uniform and C-Uniform over the reachable
/// area).
pub fn experiment(o: &UniformityOptions) -> Result<Vec<UniformityReport>> {
    use crate::control::noise::{LogNormalKind, Noise};
    use crate::flow::{FlowNetwork, FlowOptions, FlowSampler, SpreadMode};
    use crate::neural::{Model, NeuralSampler};
    use crate::sampler::{NoiseSampler, UniformSampler};

    let model_path = if let Some(cfg) = &o.train {
        let sys = crate::config::resolve(&o.system)?;
        let train_ls = LevelSets::compute(&sys, o.show)?;
        let (model, _) = crate::neural::train(cfg, &train_ls, o.show)?;
        let p = o.out.join("model.safetensors");
        std::fs::create_dir_all(&o.out).map_err(|e| Error::io(&o.out, e))?;
        model.save(&p)?;
        p
    } else {
        o.model.clone()
    };
    let model = Model::load(&model_path)?;
    let trained_steps = model.meta.trained_steps;
    let base = model.build_system()?;
    let steps = crate::config::steps_for(o.horizon, base.dt);
    if steps == 0 {
        return Err(Error::Input(format!(
            "horizon {} s is shorter than a step",
            o.horizon
        )));
    }
    let sys = base.with_steps(steps);
    let ls = LevelSets::compute(&sys, o.show)?;
    let analysis = if sys.analysis_grid == sys.grid {
        ls.clone()
    } else {
        LevelSets::compute_on(&sys, &sys.analysis_grid, o.show)?
    };
    // The same analysis grid with overlapping level sets: a second reading of the trajectory
    // metric in which re-entering earlier ground is not leaving the level set.
    let overlapping = {
        let mut osys = sys.clone();
        osys.mode = crate::config::LevelSetMode::Overlapping;
        LevelSets::compute_on(&osys, &sys.analysis_grid, o.show)?
    };
    let neural = NeuralSampler::for_system(model, &sys)?;
    let graph = FlowNetwork::from_policy(&ls, &neural, o.show)?;
    let uniform = UniformSampler::new(&sys);
    let plain = FlowNetwork::build(
        &ls,
        &FlowOptions {
            arcs: o.flow_arcs,
            ..Default::default()
        },
        o.show,
    )?;
    let balanced = FlowNetwork::build(
        &ls,
        &FlowOptions {
            spread: SpreadMode::Balanced { sweeps: 30 },
            arcs: o.flow_arcs,
        },
        o.show,
    )?;
    let continuous = crate::sampler::Rerolled {
        inner: FlowSampler::new(&balanced),
        system: &sys,
        name: "flow-balanced-continuous".into(),
    };
    let graph_sampler = FlowSampler::new(&graph).named("neural-graph");
    let plain_sampler = FlowSampler::new(&plain);
    let balanced_sampler = FlowSampler::new(&balanced).named("flow-balanced");
    let runs: Vec<(&dyn Sampler, OneStep)> = vec![
        (&neural, metrics::one_step(&ls, &neural)),
        (&graph_sampler, graph.one_step()),
        (&plain_sampler, plain.one_step()),
        (&balanced_sampler, balanced.one_step()),
        (&continuous, balanced.one_step()),
        (&uniform, metrics::one_step(&ls, &uniform)),
    ];
    let reports = runs
        .into_iter()
        .map(|(sampler, one_step)| {
            evaluate(
                sampler,
                one_step,
                &ls,
                &analysis,
                Some(&overlapping),
                o.n,
                o.seed,
            )
        })
        .collect::<Result<Vec<_>>>()?;

    let json = serde_json::to_string_pretty(&reports).expect("reports serialise");
    crate::fileio::write_atomic(&o.out.join("uniformity.json"), json.as_bytes())?;
    let md = format!(
        "# Uniformity: model trained on {trained_steps} steps ({:.1} s), evaluated on {steps} steps ({:.1} s), {} trajectories per sampler\n\n{}",
        trained_steps as f64 * sys.dt,
        steps as f64 * sys.dt,
        o.n,
        crate::report::uniformity_markdown(&reports)
    );
    let md = format!(
        "{md}\n## Trajectory-based uniformity on overlapping analysis level sets\n\nThe same \
         trajectories, hard-assigned to the cells reachable at exactly step t (not only those \
         first reached then), H / ln min(N, n_t):\n\n{}",
        crate::report::overlapping_markdown(&reports, &overlapping.sizes())
    );
    crate::fileio::write_atomic(&o.out.join("uniformity.md"), md.as_bytes())?;
    uniformity_figures(&o.out, &reports)?;

    // Fig. 1: 10 000 samples each over the reachable area of the trained horizon.
    let fig_sys = sys.with_steps(trained_steps.min(steps));
    let fig_steps = fig_sys.steps;
    let reachable: Vec<_> = (0..=fig_steps).flat_map(|t| ls.centers(t)).collect();
    let samplers: Vec<(String, Box<dyn Sampler + '_>)> = vec![
        (
            "mppi_sigma0.05".into(),
            Box::new(NoiseSampler::new(
                &fig_sys,
                Noise::gaussian(0.05),
                "MPPI, Sigma 0.05",
            )?),
        ),
        (
            "mppi_sigma0.10".into(),
            Box::new(NoiseSampler::new(
                &fig_sys,
                Noise::gaussian(0.10),
                "MPPI, Sigma 0.1",
            )?),
        ),
        (
            "log_mppi".into(),
            Box::new(NoiseSampler::new(
                &fig_sys,
                Noise::log_normal(0.1, LogNormalKind::default()),
                "log-MPPI, Sigma 0.1",
            )?),
        ),
        ("neural_cuniform".into(), Box::new(&neural)),
        ("cuniform_flow".into(), Box::new(FlowSampler::new(&plain))),
    ];
    for (file, s) in &samplers {
        let t = s.sample(10_000, fig_steps, o.seed)?;
        let title = format!(
            "{} ({} samples, {:.1} s)",
            s.name(),
            t.n,
            fig_steps as f64 * sys.dt
        );
        crate::plot::samples(
            &o.out.join(format!("fig1_{file}.png")),
            &title,
            &reachable,
            &t,
            10_000,
        )?;
    }
    Ok(reports)
}

/// The three uniformity bar charts (one-step, trajectory, trajectory on overlapping sets) of
/// `reports` into `out`: written by the experiment, and redrawn from a stored
/// `uniformity.json` by `cuniform plot uniformity`.
pub fn uniformity_figures(out: &std::path::Path, reports: &[UniformityReport]) -> Result<()> {
    let Some(first) = reports.first() else {
        return Err(Error::Input("no sampler reports to draw".into()));
    };
    for r in reports {
        let n = r.levels.len();
        let overlapping = r.trajectory_overlapping.as_ref().map_or(n, Vec::len);
        if r.levels != first.levels
            || r.one_step.len() != n
            || r.trajectory.len() != n
            || overlapping != n
        {
            return Err(Error::Input(format!(
                "sampler {:?}: its per-level arrays do not match the {} levels of {:?}",
                r.sampler,
                first.levels.len(),
                first.sampler
            )));
        }
    }
    let levels = first.levels.clone();
    for (file, title, label, pick) in [
        (
            "uniformity_one_step.png",
            "One-step uniformity per level",
            "H(p) / ln |L_t|",
            0,
        ),
        (
            "uniformity_trajectory.png",
            "Trajectory-based uniformity per level",
            "H / ln min(N, n_t)",
            1,
        ),
        (
            "uniformity_trajectory_overlapping.png",
            "Trajectory-based uniformity on overlapping level sets",
            "H / ln min(N, n_t)",
            2,
        ),
    ] {
        let series: Vec<(String, Vec<f64>)> = reports
            .iter()
            .map(|r| {
                let v = match pick {
                    0 => r.one_step.clone(),
                    1 => r.trajectory.clone(),
                    _ => r.trajectory_overlapping.clone().unwrap_or_default(),
                };
                (r.sampler.clone(), v)
            })
            .collect();
        if pick == 2 && reports.iter().all(|r| r.trajectory_overlapping.is_none()) {
            continue;
        }
        crate::plot::bars(&out.join(file), title, label, &levels, &series)?;
    }
    Ok(())
}

/// Largest `uniformity.json` [`read_reports`] reads (bytes): a full run's file is about 25 kB.
pub const MAX_REPORTS_BYTES: u64 = 64 << 20;

/// Read the sampler reports a uniformity run wrote (`uniformity.json`), for redrawing its
/// figures. The file size is bounded before it is read; a malformed file is an error naming it.
pub fn read_reports(path: &std::path::Path) -> Result<Vec<UniformityReport>> {
    let len = std::fs::metadata(path)
        .map_err(|e| Error::io(path, e))?
        .len();
    if len > MAX_REPORTS_BYTES {
        return Err(Error::format(
            path,
            format!("{len} bytes, more than the {MAX_REPORTS_BYTES} a uniformity.json may hold"),
        ));
    }
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let reports: Vec<UniformityReport> = serde_json::from_str(&text).map_err(|e| Error::Parse {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    if reports.is_empty() {
        return Err(Error::format(path, "holds no sampler reports"));
    }
    Ok(reports)
}
