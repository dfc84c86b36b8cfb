//! Controller hyperparameters (TOML), with the paper's values as defaults.

use super::noise::Noise;
use super::rollout::RolloutModel;
use super::{Controller, CuLogMppi, CuMppi, LogMppi, Mppi, SvgMppi};
use crate::config::{System, VehicleConfig};
use crate::cost::CostConfig;
use crate::dynamics::{Vehicle, MAX_CONTROLS};
use crate::error::{Error, Result};
use crate::sampler::TrajectoryBank;
use serde::{Deserialize, Serialize};
use std::path::Path;
use std::sync::Arc;

/// Largest softmax temperature (`mppi.lambda`, `svg.*lambda`), control-cost weight and tie
/// tolerance accepted: costs are f32 sums of at most a few million, so a larger value only
/// flattens the weights (and one above f32's range would turn into infinity in the f32 paths).
pub const MAX_TEMPERATURE: f64 = 1e9;
/// Largest covariance or step size of SVG-MPPI accepted (rad^2 and rad; steering is bounded
/// by a few radians, so anything larger is a typo).
pub const MAX_COVARIANCE: f64 = 1e6;
/// Which controller a config builds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum ControllerKind {
    /// MPPI with Gaussian noise (Williams et al.).
    #[default]
    Mppi,
    /// log-MPPI: normal x log-normal noise (Mohamed et al.).
    LogMppi,
    /// SVG-MPPI: SVGD-guided MPPI with covariance adaptation (Honda et al.).
    SvgMppi,
    /// CU-MPPI: C-Uniform bank argmin as the MPPI nominal.
    CuMppi,
    /// CU-LogMPPI: CU-MPPI with log-MPPI noise.
    CuLogMppi,
}

/// The rollout horizon and timing. The vehicle itself is [`ControllerConfig::vehicle`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ModelParams {
    /// Step length of the rollout model (s).
    pub dt: f64,
    /// Horizon in steps T.
    pub steps: usize,
    /// Control period (s): warm starts shift by `control_period / dt` steps (fractional).
    /// The paper runs at 10 Hz (0.1 s); set it to `dt` for the released shift-by-one.
    pub control_period: f64,
    /// Old place of the vehicle's speed (m/s). Accepted only when it equals the vehicle's
    /// (`[vehicle.dynamics] speed`), so a config cannot plan with one car and drive another.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub speed: Option<f64>,
    /// Old place of the wheelbase (m); must equal the vehicle's.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub wheelbase: Option<f64>,
    /// Old place of the steering limit (degrees); must equal the vehicle's action bound.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_steer_deg: Option<f64>,
}

impl Default for ModelParams {
    /// dt 0.2 s, T = 15 (3 s), 10 Hz control.
    fn default() -> Self {
        Self {
            dt: 0.2,
            steps: 15,
            control_period: 0.1,
            speed: None,
            wheelbase: None,
            max_steer_deg: None,
        }
    }
}

/// Largest horizon (steps) a controller config may ask for.
pub const MAX_STEPS: usize = 1000;
/// Largest number of samples any stage may ask for.
pub const MAX_SAMPLES: usize = 1 << 22;

impl ModelParams {
    /// Warm-start shift in steps (`control_period / dt`).
    pub fn shift(&self) -> f64 {
        self.control_period / self.dt
    }

    /// Validate the timing fields.
    pub fn validate(&self) -> Result<()> {
        if !(self.control_period.is_finite() && (0.0..=3600.0).contains(&self.control_period)) {
            return Err(Error::config(
                "model.control_period",
                format!("must be in [0, 3600] s, got {}", self.control_period),
            ));
        }
        if !(self.dt.is_finite() && self.dt > 0.0 && self.dt <= 3600.0) {
            return Err(Error::config(
                "model.dt",
                format!("must be in (0, 3600] s, got {}", self.dt),
            ));
        }
        if self.steps == 0 || self.steps > MAX_STEPS {
            return Err(Error::config(
                "model.steps",
                format!("must be 1 to {MAX_STEPS}, got {}", self.steps),
            ));
        }
        Ok(())
    }

    /// Check the legacy vehicle fields against the vehicle.
    fn check_against(&self, vehicle: &Vehicle) -> Result<()> {
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-9 * a.abs().max(b.abs()).max(1.0);
        let mismatch = |field: &str, got: f64, want: String| {
            Err(Error::config(
                field,
                format!(
                    "{got} disagrees with the vehicle, {want}; the vehicle is set once, in \
                     [vehicle.dynamics] / [vehicle.actions] or by --config VEHICLE.toml \
                     (remove this field)"
                ),
            ))
        };
        if let Some(v) = self.speed {
            match *vehicle {
                Vehicle::Bicycle { speed, .. } | Vehicle::Dubins { speed, .. }
                    if close(v, speed) => {}
                _ => return mismatch("model.speed", v, vehicle.describe()),
            }
        }
        if let Some(l) = self.wheelbase {
            match *vehicle {
                Vehicle::Bicycle { wheelbase, .. } | Vehicle::BicycleSpeed { wheelbase, .. }
                    if close(l, wheelbase) => {}
                _ => return mismatch("model.wheelbase", l, vehicle.describe()),
            }
        }
        if let Some(m) = self.max_steer_deg {
            match *vehicle {
                Vehicle::Bicycle { max_steer, .. } | Vehicle::BicycleSpeed { max_steer, .. }
                    if close(m.to_radians(), max_steer) => {}
                _ => return mismatch("model.max_steer_deg", m, vehicle.describe()),
            }
        }
        Ok(())
    }
}

/// How the MPPI update uses the perturbations.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum UpdateRule {
    /// `U += sum_k w_k (clamp(U + eps_k) - U)`: the perturbation actually applied.
    #[default]
    Clipped,
    /// `U += sum_k w_k eps_k` with the raw noise, then clamp (the released CU-MPPI code).
    Raw,
}

/// MPPI stage hyperparameters (shared by MPPI, log-MPPI and the CU variants).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MppiParams {
    /// Number of sampled sequences K.
    pub samples: usize,
    /// Steering noise Sigma: a std in rad (the released code's `u_std`), or a variance if
    /// `sigma_is_variance`. Paper: 0.05 or 0.1.
    pub sigma: f64,
    /// Read `sigma` as a variance (std = sqrt(sigma)).
    pub sigma_is_variance: bool,
    /// Temperature lambda of the softmax weights. Paper: 0.5.
    pub lambda: f64,
    /// MPPI iterations per tick.
    pub iterations: usize,
    /// Log-normal parameterisation of log-MPPI noise (`ros` or `generic`).
    pub log_normal: super::noise::LogNormalKind,
    /// Sample 0 uses zero noise, so the nominal itself is always a candidate.
    pub zero_noise_sample: bool,
    /// Update with the clipped or the raw perturbation.
    pub update: UpdateRule,
    /// Warm start: shift the solution by `model.control_period / model.dt` steps for the next
    /// tick (plain MPPI / log-MPPI).
    pub warm_start: bool,
    /// Noise std of the speed control (m/s), for vehicles with speed as a control; read as a
    /// variance with `sigma_is_variance`.
    pub sigma_speed: f64,
    /// What to command when every sample collides or the solution is not finite.
    pub fallback: super::Fallback,
    /// gamma of the information-theoretic control cost `gamma lambda sum_t U_t eps_t / var`
    /// added to each sample's cost (Williams et al.; `var` is the effective noise variance).
    /// 0 = off, as in the released CU-MPPI code; 1 = the full importance-sampling term.
    pub control_cost: f64,
    /// The noise generator: `xoshiro` (default; the committed results were made with it), or
    /// the counter-based, vectorised `philox` or `ars` (AES rounds, the cheaper of the two
    /// where the CPU has AES instructions); each is a different random stream, and either
    /// counter-based one engages the fast path.
    #[serde(skip_serializing_if = "is_default_rng")]
    pub noise_rng: super::noise::NoiseRng,
    /// Force the SIMD level of the rollout engine (`avx512`, `avx2`, `scalar`, `reference`);
    /// unset = [`crate::simd::SimdLevel::current`] (the best the CPU has, or
    /// `CUNIFORM_SIMD`). Every level gives the same results.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub simd: Option<crate::simd::SimdLevel>,
}

fn is_default_rng(r: &super::noise::NoiseRng) -> bool {
    *r == super::noise::NoiseRng::default()
}

impl Default for MppiParams {
    fn default() -> Self {
        Self {
            samples: 2500,
            sigma: 0.1,
            sigma_is_variance: false,
            lambda: 0.5,
            iterations: 1,
            log_normal: super::noise::LogNormalKind::Ros,
            sigma_speed: 0.2,
            fallback: super::Fallback::Hold,
            zero_noise_sample: true,
            update: UpdateRule::Clipped,
            warm_start: true,
            control_cost: 0.0,
            noise_rng: super::noise::NoiseRng::Xoshiro,
            simd: None,
        }
    }
}

impl MppiParams {
    /// The steering noise std in rad.
    pub fn std(&self) -> f64 {
        if self.sigma_is_variance {
            self.sigma.sqrt()
        } else {
            self.sigma
        }
    }

    /// The speed-noise std (m/s).
    pub fn speed_std(&self) -> f64 {
        if self.sigma_is_variance {
            self.sigma_speed.sqrt()
        } else {
            self.sigma_speed
        }
    }

    /// Gaussian noise of each control entry (steering std, speed std).
    pub fn gaussian_noise(&self) -> [Noise; MAX_CONTROLS] {
        [
            Noise::gaussian(self.std()),
            Noise::gaussian(self.speed_std()),
        ]
    }

    /// log-MPPI's normal x log-normal noise of each control entry.
    pub fn log_normal_noise(&self) -> [Noise; MAX_CONTROLS] {
        [
            Noise::log_normal(self.std(), self.log_normal),
            Noise::log_normal(self.speed_std(), self.log_normal),
        ]
    }

    /// Validate ranges (stds small enough that every f32 draw stays finite).
    pub fn validate(&self) -> Result<()> {
        if self.samples == 0 || self.samples > MAX_SAMPLES {
            return Err(Error::config(
                "mppi.samples",
                format!("must be 1 to {MAX_SAMPLES}, got {}", self.samples),
            ));
        }
        for (name, v) in [
            ("mppi.sigma", self.sigma),
            ("mppi.sigma_speed", self.sigma_speed),
        ] {
            if !(v.is_finite() && (0.0..=1e6).contains(&v)) {
                return Err(Error::config(name, format!("must be in [0, 1e6], got {v}")));
            }
        }
        if !(self.lambda.is_finite() && self.lambda > 0.0 && self.lambda <= MAX_TEMPERATURE) {
            return Err(Error::config(
                "mppi.lambda",
                format!("must be in (0, {MAX_TEMPERATURE:e}], got {}", self.lambda),
            ));
        }
        if self.iterations == 0 || self.iterations > 1000 {
            return Err(Error::config("mppi.iterations", "must be 1 to 1000"));
        }
        if !(self.control_cost.is_finite() && (0.0..=MAX_TEMPERATURE).contains(&self.control_cost))
        {
            return Err(Error::config(
                "mppi.control_cost",
                format!(
                    "must be in [0, {MAX_TEMPERATURE:e}], got {}",
                    self.control_cost
                ),
            ));
        }
        Ok(())
    }
}

/// CU-MPPI nominal-selection hyperparameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CuParams {
    /// C-Uniform trajectories N drawn from the bank per tick (at most the bank size).
    pub samples: usize,
    /// Add the previous MPPI optimum (shifted by one step) as candidate N + 1 (paper V-B).
    pub include_previous: bool,
    /// Break ties among equal-minimum candidates uniformly at random (paper V-A); otherwise
    /// the first wins (released code).
    pub random_tie_break: bool,
    /// Candidates within this absolute cost of the minimum count as tied.
    pub tie_tolerance: f64,
    /// Redraw the N trajectories every tick; otherwise the first N bank entries are used every
    /// tick (released code).
    pub redraw: bool,
    /// How a redraw picks its N trajectories: `random` (N distinct ones uniformly at random,
    /// the paper) or `window` (N consecutive bank entries from a random start, wrapping).
    pub draw: CandidateDraw,
    /// On the fast path (`mppi.noise_rng = "philox"` or `"ars"` on an AVX2 CPU), score the candidates
    /// from a packed 16-bit copy of the bank's first T + 1 states (about 13 MB more for
    /// 100 000 trajectories at T = 15; positions within 0.07 mm of a 4.6 m bank's, see
    /// `control::fast::packed`), which moves a quarter of the memory per candidate; `false`
    /// reads the f32 bank. Ignored off the fast path.
    pub packed: bool,
}

/// How CU-MPPI draws its N candidates from the bank each tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CandidateDraw {
    /// N distinct trajectories uniformly at random (the paper).
    #[default]
    Random,
    /// N consecutive bank entries from a uniformly random start (wrapping at the end). Every
    /// bank cuniform builds holds independent draws in no particular order, so a window is a
    /// random sample of them too; its rows are read in order, which is what a bank of tens of
    /// MB needs to stay out of the memory's latency. Consecutive ticks' windows overlap more
    /// than random draws do, and a seed draws other candidates than with `random`. A bank
    /// whose order means something (sorted by hand) must not use it.
    Window,
}

impl CuParams {
    /// Validate ranges.
    pub fn validate(&self) -> Result<()> {
        if self.samples > MAX_SAMPLES {
            return Err(Error::config(
                "cu.samples",
                format!("must be at most {MAX_SAMPLES}"),
            ));
        }
        if !(self.tie_tolerance.is_finite()
            && (0.0..=MAX_TEMPERATURE).contains(&self.tie_tolerance))
        {
            return Err(Error::config(
                "cu.tie_tolerance",
                format!(
                    "must be in [0, {MAX_TEMPERATURE:e}], got {}",
                    self.tie_tolerance
                ),
            ));
        }
        Ok(())
    }
}

impl Default for CuParams {
    fn default() -> Self {
        Self {
            samples: 2500,
            include_previous: true,
            random_tie_break: true,
            tie_tolerance: 0.0,
            redraw: true,
            draw: CandidateDraw::Random,
            packed: true,
        }
    }
}

/// SVG-MPPI hyperparameters; defaults are the reference `svg_mppi` block (peers.md sec. 6).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SvgParams {
    /// Samples of the final MPPI stage (`sample_batch_num`).
    pub samples: usize,
    /// Temperature of the final stage (`lambda`).
    pub lambda: f64,
    /// Control-cost mixing (`alpha`): the term has weight lambda (1 - alpha).
    pub alpha: f64,
    /// Fraction of samples drawn around zero instead of the mean (`non_biased_sampling_rate`).
    pub non_biased_rate: f64,
    /// Initial / fixed steering variance (`steer_cov`).
    pub steer_cov: f64,
    /// Fixed variance of the speed control (vehicles with speed as a control; the covariance
    /// adaptation fits the steering only).
    pub speed_cov: f64,
    /// Number of guide particles (`guide_sample_num`).
    pub guides: usize,
    /// Temperature of the gradient estimate (`grad_lambda`).
    pub grad_lambda: f64,
    /// Samples per gradient estimate (`sample_num_for_grad_estimation`).
    pub grad_samples: usize,
    /// Variance of the gradient-estimate samples (`steer_cov_for_grad_estimation`).
    pub grad_cov: f64,
    /// SVGD step size (`svgd_step_size`).
    pub step_size: f64,
    /// SVGD iterations per tick (`num_svgd_iteration`).
    pub iterations: usize,
    /// Use the best guide as the nominal of the control-cost term (`is_use_nominal_solution`).
    pub use_nominal_solution: bool,
    /// Fit per-step variances to the guide history (`is_covariance_adaptation`).
    pub covariance_adaptation: bool,
    /// Temperature of the Gaussian fit weights (`gaussian_fitting_lambda`).
    pub fitting_lambda: f64,
    /// Lower clamp of the fitted value (`min_steer_cov`).
    pub min_cov: f64,
    /// Upper clamp of the fitted value (`max_steer_cov`).
    pub max_cov: f64,
    /// Quirk: use the fitted *std* directly as the variance (reference behaviour).
    pub fitted_std_as_variance: bool,
    /// Quirk: keep the guide particles across ticks (reference); otherwise restart them at the
    /// previous solution every tick.
    pub persistent_guides: bool,
    /// Quirk: do not shift the solution between ticks (reference); otherwise shift by one.
    pub no_shift: bool,
}

impl Default for SvgParams {
    fn default() -> Self {
        Self {
            samples: 8000,
            lambda: 3.0,
            alpha: 0.1,
            non_biased_rate: 0.1,
            steer_cov: 0.01,
            speed_cov: 0.04,
            guides: 1,
            grad_lambda: 3.0,
            grad_samples: 100,
            grad_cov: 0.01,
            step_size: 0.005,
            iterations: 10,
            use_nominal_solution: true,
            covariance_adaptation: true,
            fitting_lambda: 0.1,
            min_cov: 0.001,
            max_cov: 0.1,
            fitted_std_as_variance: true,
            persistent_guides: true,
            no_shift: true,
        }
    }
}

impl SvgParams {
    /// Validate ranges.
    pub fn validate(&self) -> Result<()> {
        let pos = [
            ("svg.lambda", self.lambda),
            ("svg.steer_cov", self.steer_cov),
            ("svg.grad_lambda", self.grad_lambda),
            ("svg.grad_cov", self.grad_cov),
            ("svg.fitting_lambda", self.fitting_lambda),
            ("svg.min_cov", self.min_cov),
            ("svg.max_cov", self.max_cov),
        ];
        for (name, v) in pos {
            // Temperatures up to MAX_TEMPERATURE, covariances up to MAX_COVARIANCE.
            let max = if name.ends_with("lambda") {
                MAX_TEMPERATURE
            } else {
                MAX_COVARIANCE
            };
            if !(v.is_finite() && v > 0.0 && v <= max) {
                return Err(Error::config(
                    name,
                    format!("must be in (0, {max:e}], got {v}"),
                ));
            }
        }
        if !(0.0..=1.0).contains(&self.alpha) || !(0.0..1.0).contains(&self.non_biased_rate) {
            return Err(Error::config(
                "svg.alpha",
                "alpha must be in [0, 1] and non_biased_rate in [0, 1)",
            ));
        }
        if !(self.step_size.is_finite() && (0.0..=MAX_COVARIANCE).contains(&self.step_size)) {
            return Err(Error::config(
                "svg.step_size",
                format!("must be in [0, {MAX_COVARIANCE:e}], got {}", self.step_size),
            ));
        }
        if self.samples > MAX_SAMPLES
            || self.grad_samples > MAX_SAMPLES
            || self.guides > 1024
            || self.iterations > 1000
        {
            return Err(Error::config(
                "svg.samples",
                "samples and grad_samples at most 2^22, guides at most 1024, iterations at \
                 most 1000",
            ));
        }
        if !(self.speed_cov.is_finite() && self.speed_cov > 0.0) {
            return Err(Error::config("svg.speed_cov", "must be finite and > 0"));
        }
        if self.samples == 0 || self.guides == 0 || self.grad_samples == 0 {
            return Err(Error::config(
                "svg.samples",
                "samples, guides and grad_samples must be >= 1",
            ));
        }
        if self.min_cov > self.max_cov {
            return Err(Error::config("svg.min_cov", "must not exceed max_cov"));
        }
        Ok(())
    }
}

/// A complete controller config (one TOML file).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct ControllerConfig {
    /// Which controller to build.
    pub kind: ControllerKind,
    /// Seed of every random stream (noise, bank draws, tie-breaks).
    pub seed: u64,
    /// The vehicle (motion model and control bounds): the same `[dynamics]` + `[actions]`
    /// a system config holds. Defaults to the paper's car.
    pub vehicle: VehicleConfig,
    /// Rollout horizon and timing.
    pub model: ModelParams,
    /// MPPI stage (MPPI, log-MPPI, CU-MPPI, CU-LogMPPI).
    pub mppi: MppiParams,
    /// CU nominal selection (CU-MPPI, CU-LogMPPI).
    pub cu: CuParams,
    /// SVG-MPPI.
    pub svg: SvgParams,
    /// The cost terms (`[[cost]] kind = ...`; a `[cost]` table is the paper's J with those
    /// parameters, the default). The simulator and every CLI command score with this list.
    pub cost: CostConfig,
}

impl ControllerConfig {
    /// Defaults for `kind`.
    pub fn new(kind: ControllerKind) -> Self {
        Self {
            kind,
            ..Self::default()
        }
    }

    /// Parse TOML text; `origin` names the source in errors.
    pub fn from_toml(text: &str, origin: &Path) -> Result<Self> {
        toml::from_str(text).map_err(|e| Error::Parse {
            path: origin.to_path_buf(),
            message: e.to_string(),
        })
    }

    /// Read and parse a TOML file.
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        Self::from_toml(&text, path)
    }

    /// Defaults for `kind` on the vehicle, time step and horizon of `system`.
    pub fn for_system(kind: ControllerKind, system: &System) -> Result<Self> {
        let mut c = Self::new(kind);
        c.use_system(system)?;
        Ok(c)
    }

    /// Plan with `system`'s vehicle, time step and horizon (the CLI's `--config VEHICLE.toml`).
    pub fn use_system(&mut self, system: &System) -> Result<()> {
        system.require_vehicle()?;
        self.vehicle = system.config.vehicle_config();
        self.model.dt = system.dt;
        self.model.steps = system.steps;
        self.model.speed = None;
        self.model.wheelbase = None;
        self.model.max_steer_deg = None;
        Ok(())
    }

    /// The validated vehicle this config plans with.
    pub fn vehicle(&self) -> Result<Vehicle> {
        let v = self.vehicle.build(self.model.dt)?;
        self.model.check_against(&v)?;
        Ok(v)
    }

    /// Validate the vehicle and timing and build the rollout model.
    pub fn rollout_model(&self) -> Result<RolloutModel> {
        self.model.validate()?;
        RolloutModel::for_vehicle(&self.vehicle()?, self.model.dt)
    }

    /// Validate every section, including those the configured controller does not use, so
    /// a bad value never hides until another controller is chosen.
    pub fn validate(&self) -> Result<()> {
        self.rollout_model()?;
        self.mppi.validate()?;
        self.cu.validate()?;
        self.svg.validate()?;
        self.cost.validate()
    }

    /// Build the controller. CU variants need a `bank` (else an error).
    pub fn build(&self, bank: Option<Arc<TrajectoryBank>>) -> Result<Box<dyn Controller>> {
        self.validate()?;
        let need_bank = || {
            bank.clone()
                .ok_or_else(|| Error::Input("CU-MPPI needs a trajectory bank".into()))
        };
        Ok(match self.kind {
            ControllerKind::Mppi => Box::new(Mppi::new(self)?),
            ControllerKind::LogMppi => Box::new(LogMppi::new(self)?),
            ControllerKind::SvgMppi => Box::new(SvgMppi::new(self)?),
            ControllerKind::CuMppi => Box::new(CuMppi::new(self, need_bank()?)?),
            ControllerKind::CuLogMppi => Box::new(CuLogMppi::new(self, need_bank()?)?),
        })
    }
}
