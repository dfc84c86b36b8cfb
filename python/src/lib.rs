//! Python bindings of `cuniform` (module `cuniform._core`; the package `cuniform` re-exports it).
//!
//! Every fallible call maps the library's error to a Python `ValueError` carrying the same
//! message the CLI prints; wrong array dtypes or shapes are `TypeError`/`ValueError` raised
//! before anything is allocated for them. Objects are `frozen` and keep their mutable state
//! behind a `Mutex`, so they may be shared between Python threads; the long calls (`command`,
//! `simulate`, `prepare`, `bench`, map building) release the GIL.

use cuniform::control::bench::{run as run_bench, scene as bench_scene_rs, BenchSpec};
use cuniform::control::registry::parse_kind;
use cuniform::control::{Command, CommandStatus, Controller as RsController, ControllerConfig};
use cuniform::cost::terms::PathTermConfig;
use cuniform::cost::{CostConfig, CostPlan, CostTermConfig};
use cuniform::dynamics::State;
use cuniform::prepare::{prepare as prepare_rs, PrepareOptions, PrepareSampler};
use cuniform::sampler::{Sampler, TrajectoryBank, UniformSampler};
use cuniform::scenario::goal_task;
use cuniform::sim::{run_episode, Outcome, SimParams};
use cuniform::world::{Circle, Costmap as RsCostmap, InflationParams, OccupancyGrid};
use cuniform::{config::System, Error};
use numpy::{PyArray1, PyArray2, PyArray3, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::exceptions::{PyRuntimeError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, MutexGuard};

/// Largest costmap a Python caller may hand over (cells), checked before any copy.
const MAX_CELLS: usize = 1 << 26;
/// Most circles one call may pass.
const MAX_CIRCLES: usize = 1 << 20;
/// Most polyline points one call may pass.
const MAX_POINTS: usize = 1 << 20;
/// Longest simulated episode (control ticks), so a recorded path stays bounded.
const MAX_TICKS: f64 = 1e6;

fn err(e: Error) -> PyErr {
    PyValueError::new_err(e.to_string())
}

trait OrPy<T> {
    fn py(self) -> PyResult<T>;
}

impl<T> OrPy<T> for cuniform::Result<T> {
    fn py(self) -> PyResult<T> {
        self.map_err(err)
    }
}

/// `what` as a list of floats: a 1-D float64 array or a sequence of numbers, at most `max`.
fn floats(obj: &Bound<'_, PyAny>, what: &str, max: usize) -> PyResult<Vec<f64>> {
    if let Ok(a) = obj.extract::<PyReadonlyArray1<'_, f64>>() {
        let a = a.as_array();
        if a.len() > max {
            return Err(PyValueError::new_err(format!(
                "{what}: at most {max} entries, got {}",
                a.len()
            )));
        }
        return Ok(a.to_vec());
    }
    if obj.hasattr("dtype")? && obj.hasattr("ndim")? {
        return Err(PyTypeError::new_err(format!(
            "{what}: expected a 1-D float64 array, got a {}-D {} array",
            obj.getattr("ndim")?,
            obj.getattr("dtype")?.str()?
        )));
    }
    let n = obj
        .len()
        .map_err(|_| PyTypeError::new_err(format!("{what}: expected a sequence of floats")))?;
    if n > max || obj.is_instance_of::<pyo3::types::PyString>() {
        return Err(if n > max {
            PyValueError::new_err(format!("{what}: at most {max} entries, got {n}"))
        } else {
            PyTypeError::new_err(format!("{what}: expected a sequence of floats"))
        });
    }
    obj.extract::<Vec<f64>>()
        .map_err(|_| PyTypeError::new_err(format!("{what}: expected a sequence of floats")))
}

/// Exactly `n` finite floats.
fn fixed(obj: &Bound<'_, PyAny>, what: &str, n: usize) -> PyResult<Vec<f64>> {
    let v = floats(obj, what, n.max(16))?;
    if v.len() != n {
        return Err(PyValueError::new_err(format!(
            "{what} must have {n} entries, got {}",
            v.len()
        )));
    }
    if v.iter().any(|x| !x.is_finite()) {
        return Err(PyValueError::new_err(format!("{what} {v:?} is not finite")));
    }
    Ok(v)
}

fn pose(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<State> {
    let v = fixed(obj, &format!("{what} (x, y, heading)"), 3)?;
    Ok([v[0], v[1], v[2]])
}

fn pair(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<(f64, f64)> {
    let v = fixed(obj, what, 2)?;
    Ok((v[0], v[1]))
}

/// An `(n, cols)` float array (float64 ndarray or a sequence of rows), `n <= max`.
fn rows(obj: &Bound<'_, PyAny>, what: &str, cols: usize, max: usize) -> PyResult<Vec<Vec<f64>>> {
    if let Ok(a) = obj.extract::<PyReadonlyArray2<'_, f64>>() {
        let a = a.as_array();
        let (n, c) = a.dim();
        if c != cols {
            return Err(PyValueError::new_err(format!(
                "{what}: expected shape (n, {cols}), got ({n}, {c})"
            )));
        }
        if n > max {
            return Err(PyValueError::new_err(format!(
                "{what}: at most {max} rows, got {n}"
            )));
        }
        return Ok(a.rows().into_iter().map(|r| r.to_vec()).collect());
    }
    if obj.hasattr("dtype")? && obj.hasattr("ndim")? {
        let nd: usize = obj.getattr("ndim")?.extract()?;
        let dt = obj.getattr("dtype")?.str()?.to_string();
        if nd == 2 {
            return Err(PyTypeError::new_err(format!(
                "{what}: expected a float64 array, got {dt}"
            )));
        }
        return Err(PyValueError::new_err(format!(
            "{what}: expected shape (n, {cols}), got a {nd}-D array"
        )));
    }
    let n = obj
        .len()
        .map_err(|_| PyTypeError::new_err(format!("{what}: expected an (n, {cols}) array")))?;
    if n > max {
        return Err(PyValueError::new_err(format!(
            "{what}: at most {max} rows, got {n}"
        )));
    }
    let mut out = Vec::with_capacity(n);
    for (i, r) in obj.try_iter()?.enumerate() {
        let r = floats(&r?, &format!("{what}[{i}]"), cols)?;
        if r.len() != cols {
            return Err(PyValueError::new_err(format!(
                "{what}[{i}]: expected {cols} entries, got {}",
                r.len()
            )));
        }
        out.push(r);
    }
    Ok(out)
}

fn circles(obj: &Bound<'_, PyAny>) -> PyResult<Vec<Circle>> {
    Ok(rows(obj, "circles (x, y, r)", 3, MAX_CIRCLES)?
        .into_iter()
        .map(|r| Circle {
            x: r[0],
            y: r[1],
            r: r[2],
        })
        .collect())
}

fn inflation(
    robot_radius: f64,
    inflation_radius: f64,
    cost_scaling: f64,
    outside_cost: f64,
) -> InflationParams {
    InflationParams {
        robot_radius,
        inflation_radius,
        cost_scaling,
        outside_cost,
        ..InflationParams::default()
    }
}

/// Row-major occupancy from a 2-D bool or float64 grid (rows = y).
fn occupancy(
    grid: &Bound<'_, PyAny>,
    threshold: f64,
    unknown_occupied: bool,
) -> PyResult<(Vec<bool>, usize, usize)> {
    let check = |h: usize, w: usize| -> PyResult<()> {
        if h.checked_mul(w).is_none_or(|n| n > MAX_CELLS) {
            return Err(PyValueError::new_err(format!(
                "grid: at most {MAX_CELLS} cells, got {h} x {w}"
            )));
        }
        Ok(())
    };
    if let Ok(a) = grid.extract::<PyReadonlyArray2<'_, bool>>() {
        let a = a.as_array();
        let (h, w) = a.dim();
        check(h, w)?;
        return Ok((a.iter().copied().collect(), w, h));
    }
    if let Ok(a) = grid.extract::<PyReadonlyArray2<'_, f64>>() {
        let a = a.as_array();
        let (h, w) = a.dim();
        check(h, w)?;
        if !threshold.is_finite() {
            return Err(PyValueError::new_err("threshold must be finite"));
        }
        let occ = a
            .iter()
            .map(|&v| {
                if v.is_nan() {
                    unknown_occupied
                } else {
                    v >= threshold
                }
            })
            .collect();
        return Ok((occ, w, h));
    }
    if grid.hasattr("dtype")? {
        return Err(PyTypeError::new_err(format!(
            "grid: expected a 2-D bool or float64 array, got a {}-D {} array",
            grid.getattr("ndim")?,
            grid.getattr("dtype")?.str()?
        )));
    }
    Err(PyTypeError::new_err(
        "grid: expected a 2-D bool or float64 NumPy array",
    ))
}

/// A pose as a new `(3,)` array.
type Pose<'py> = Bound<'py, PyArray1<f64>>;

fn states_array<'py>(py: Python<'py>, states: &[State]) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let n = states.len();
    let flat: Vec<f64> = states.iter().flat_map(|s| s.iter().copied()).collect();
    PyArray1::from_vec(py, flat).reshape([n, 3])
}

fn buffer_array<'py>(
    py: Python<'py>,
    buf: &cuniform::trajectory::TrajBuffer,
) -> PyResult<Bound<'py, PyArray3<f64>>> {
    let (n, w) = (buf.len(), buf.steps() + 1);
    let mut flat = Vec::with_capacity(n * w * 3);
    for i in 0..n {
        let v = buf.view(i);
        for t in 0..w {
            flat.extend_from_slice(&[v.x[t] as f64, v.y[t] as f64, v.th[t] as f64]);
        }
    }
    PyArray1::from_vec(py, flat).reshape([n, w, 3])
}

fn json_to_py<'py>(py: Python<'py>, v: &impl serde::Serialize) -> PyResult<Bound<'py, PyAny>> {
    let s = serde_json::to_string(v).map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
    py.import("json")?.call_method1("loads", (s,))
}

fn status_name(s: CommandStatus) -> &'static str {
    match s {
        CommandStatus::Optimal => "optimal",
        CommandStatus::Infeasible => "infeasible",
        CommandStatus::NonFinite => "non_finite",
    }
}

// ---------------------------------------------------------------------------------------------
// Vehicle

/// A vehicle description: dynamics, control bounds, time step, horizon and level-set grid —
/// the same TOML file the CLI reads (`cuniform prepare --config VEHICLE.toml`).
#[pyclass(frozen, module = "cuniform._core")]
struct Vehicle {
    sys: System,
}

#[pymethods]
impl Vehicle {
    /// Build from keyword arguments (the TOML fields): `model` ("bicycle", "unicycle",
    /// "dubins", ...), `min`/`max` steering in degrees (turn rate in deg/s for unicycle and
    /// Dubins), `count` discrete actions, `speed` or `speeds`, `wheelbase`, `dt`, `horizon`,
    /// `cell_x`, `cell_y`, `heading_bins`.
    #[new]
    #[pyo3(signature = (model="bicycle", *, wheelbase=None, speed=None, speeds=None, min=-30.0, max=30.0, count=21, dt=0.2, horizon=3.0, cell_x=0.2, cell_y=0.2, heading_bins=36))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        model: &str,
        wheelbase: Option<f64>,
        speed: Option<f64>,
        speeds: Option<Vec<f64>>,
        min: f64,
        max: f64,
        count: usize,
        dt: f64,
        horizon: f64,
        cell_x: f64,
        cell_y: f64,
        heading_bins: Option<u32>,
    ) -> PyResult<Self> {
        let mut root = toml::Table::new();
        let mut dynamics = toml::Table::new();
        dynamics.insert("model".into(), model.into());
        if let Some(w) = wheelbase {
            dynamics.insert("wheelbase".into(), w.into());
        }
        if let Some(v) = speed {
            dynamics.insert("speed".into(), v.into());
        }
        let mut actions = toml::Table::new();
        actions.insert("min".into(), min.into());
        actions.insert("max".into(), max.into());
        actions.insert("count".into(), (count.min(i64::MAX as usize) as i64).into());
        if let Some(s) = speeds {
            if s.len() > 1024 {
                return Err(PyValueError::new_err("speeds: at most 1024 entries"));
            }
            actions.insert("speeds".into(), s.into());
        }
        let mut time = toml::Table::new();
        time.insert("dt".into(), dt.into());
        time.insert("horizon".into(), horizon.into());
        let mut grid = toml::Table::new();
        grid.insert("cell_x".into(), cell_x.into());
        grid.insert("cell_y".into(), cell_y.into());
        if let Some(b) = heading_bins {
            grid.insert("heading_bins".into(), i64::from(b).into());
        }
        root.insert("dynamics".into(), dynamics.into());
        root.insert("actions".into(), actions.into());
        root.insert("time".into(), time.into());
        root.insert("grid".into(), grid.into());
        let text = toml::to_string(&root).map_err(|e| PyValueError::new_err(e.to_string()))?;
        Ok(Self {
            sys: System::from_toml(&text).py()?,
        })
    }

    /// Load a vehicle TOML file.
    #[staticmethod]
    fn from_toml(path: PathBuf) -> PyResult<Self> {
        Ok(Self {
            sys: System::load(&path).py()?,
        })
    }

    /// Parse vehicle TOML text.
    #[staticmethod]
    fn from_toml_str(text: &str) -> PyResult<Self> {
        Ok(Self {
            sys: System::from_toml(text).py()?,
        })
    }

    /// A built-in system by name (`ks`, `ks-coarse`, `ks-speed`, `dubins`, `diff-drive`, ...).
    #[staticmethod]
    fn builtin(name: &str) -> PyResult<Self> {
        if cuniform::config::builtin(name).is_none() {
            return Err(PyValueError::new_err(format!(
                "no built-in system `{name}`"
            )));
        }
        Ok(Self {
            sys: cuniform::config::resolve(name).py()?,
        })
    }

    /// Time step (s).
    #[getter]
    fn dt(&self) -> f64 {
        self.sys.dt
    }

    /// Horizon in steps.
    #[getter]
    fn steps(&self) -> usize {
        self.sys.steps
    }

    /// Control dimensions (1 for constant-speed vehicles, 2 with speed as a control).
    #[getter]
    fn dims(&self) -> PyResult<usize> {
        Ok(self.sys.require_vehicle().py()?.dims())
    }

    /// The vehicle in words.
    fn describe(&self) -> String {
        self.sys.describe()
    }

    /// The TOML this vehicle was built from.
    fn to_toml(&self) -> String {
        self.sys.config.to_toml()
    }

    fn __repr__(&self) -> String {
        format!("Vehicle({})", self.sys.describe())
    }
}

// ---------------------------------------------------------------------------------------------
// Bank

/// A trajectory bank (C-Uniform candidates for CU-MPPI), read-only and shareable.
#[pyclass(frozen, module = "cuniform._core")]
struct Bank {
    bank: Arc<TrajectoryBank>,
}

#[pymethods]
impl Bank {
    /// Load a `.cuntraj` bank file (as written by `prepare`).
    #[staticmethod]
    fn load(py: Python<'_>, path: PathBuf) -> PyResult<Self> {
        let bank = py.detach(|| TrajectoryBank::load(&path)).py()?;
        Ok(Self {
            bank: Arc::new(bank),
        })
    }

    /// A bank of `size` uniformly random action sequences of `steps` steps (default: the
    /// vehicle's horizon) for `vehicle`: a baseline that needs no training.
    #[staticmethod]
    #[pyo3(signature = (vehicle, size, steps=None, seed=0))]
    fn uniform(
        py: Python<'_>,
        vehicle: &Bound<'_, Vehicle>,
        size: usize,
        steps: Option<usize>,
        seed: u64,
    ) -> PyResult<Self> {
        let sys = &vehicle.get().sys;
        let steps = steps.unwrap_or(sys.steps);
        if size == 0 || size > cuniform::prepare::MAX_BANK {
            return Err(PyValueError::new_err(format!(
                "bank size must be in 1..={}, got {size}",
                cuniform::prepare::MAX_BANK
            )));
        }
        if steps == 0 || steps > 1000 {
            return Err(PyValueError::new_err(format!(
                "bank steps must be in 1..=1000, got {steps}"
            )));
        }
        let bank = py
            .detach(|| {
                let tr = UniformSampler::new(sys).sample(size, steps, seed)?;
                TrajectoryBank::new(&tr, sys)
            })
            .py()?;
        Ok(Self {
            bank: Arc::new(bank),
        })
    }

    fn __len__(&self) -> usize {
        self.bank.len()
    }

    /// Steps per trajectory.
    #[getter]
    fn steps(&self) -> usize {
        self.bank.steps()
    }

    /// Control dimensions of its actions.
    #[getter]
    fn dims(&self) -> usize {
        self.bank.dims()
    }

    /// Time step of its trajectories (s).
    #[getter]
    fn dt(&self) -> f64 {
        self.bank.dt()
    }

    fn __repr__(&self) -> String {
        format!(
            "Bank({} trajectories x {} steps, {})",
            self.bank.len(),
            self.bank.steps(),
            self.bank.vehicle().describe()
        )
    }
}

// ---------------------------------------------------------------------------------------------
// Costmap

/// A local costmap (cell costs in [0, 1], 1 = collision), built from an occupancy grid or
/// circles with Nav2-style inflation.
#[pyclass(frozen, module = "cuniform._core")]
struct Costmap {
    map: Arc<RsCostmap>,
}

fn map_from_grid(
    py: Python<'_>,
    grid: &Bound<'_, PyAny>,
    origin: &Bound<'_, PyAny>,
    resolution: f64,
    threshold: f64,
    unknown_occupied: bool,
    infl: InflationParams,
) -> PyResult<RsCostmap> {
    let (ox, oy) = pair(origin, "origin (x, y)")?;
    let (occupied, width, height) = occupancy(grid, threshold, unknown_occupied)?;
    let g = OccupancyGrid {
        origin_x: ox,
        origin_y: oy,
        resolution,
        width,
        height,
        occupied,
    };
    py.detach(|| RsCostmap::from_occupancy(&g, &infl)).py()
}

fn map_from_circles(
    py: Python<'_>,
    circ: &Bound<'_, PyAny>,
    origin: &Bound<'_, PyAny>,
    size: &Bound<'_, PyAny>,
    resolution: f64,
    infl: InflationParams,
) -> PyResult<RsCostmap> {
    let (ox, oy) = pair(origin, "origin (x, y)")?;
    let (sx, sy) = pair(size, "size (width, height) in m")?;
    if !(resolution.is_finite() && resolution > 0.0) {
        return Err(PyValueError::new_err(
            "costmap resolution must be positive and finite",
        ));
    }
    if sx <= 0.0 || sy <= 0.0 {
        return Err(PyValueError::new_err("size must be positive"));
    }
    let (w, h) = ((sx / resolution).ceil(), (sy / resolution).ceil());
    if w * h > MAX_CELLS as f64 {
        return Err(PyValueError::new_err(format!(
            "costmap: at most {MAX_CELLS} cells, got {w} x {h}"
        )));
    }
    let c = circles(circ)?;
    py.detach(|| RsCostmap::from_circles(&c, ox, oy, resolution, w as usize, h as usize, &infl))
        .py()
}

#[pymethods]
impl Costmap {
    /// From a 2-D occupancy grid (rows = y, row 0 at `origin`): a bool array, or float64 where
    /// `value >= threshold` is occupied and NaN is unknown.
    #[staticmethod]
    #[pyo3(signature = (grid, origin, resolution, *, threshold=0.5, unknown_occupied=true, robot_radius=0.2, inflation_radius=0.3, cost_scaling=2.0, outside_cost=1.0))]
    #[allow(clippy::too_many_arguments)]
    fn from_occupancy(
        py: Python<'_>,
        grid: &Bound<'_, PyAny>,
        origin: &Bound<'_, PyAny>,
        resolution: f64,
        threshold: f64,
        unknown_occupied: bool,
        robot_radius: f64,
        inflation_radius: f64,
        cost_scaling: f64,
        outside_cost: f64,
    ) -> PyResult<Self> {
        let infl = inflation(robot_radius, inflation_radius, cost_scaling, outside_cost);
        Ok(Self {
            map: Arc::new(map_from_grid(
                py,
                grid,
                origin,
                resolution,
                threshold,
                unknown_occupied,
                infl,
            )?),
        })
    }

    /// From circles `(n, 3)` = (x, y, r) over `size` = (width, height) metres from `origin`.
    #[staticmethod]
    #[pyo3(signature = (circles, origin, size, resolution=0.05, *, robot_radius=0.2, inflation_radius=0.3, cost_scaling=2.0, outside_cost=1.0))]
    #[allow(clippy::too_many_arguments)]
    fn from_circles(
        py: Python<'_>,
        circles: &Bound<'_, PyAny>,
        origin: &Bound<'_, PyAny>,
        size: &Bound<'_, PyAny>,
        resolution: f64,
        robot_radius: f64,
        inflation_radius: f64,
        cost_scaling: f64,
        outside_cost: f64,
    ) -> PyResult<Self> {
        let infl = inflation(robot_radius, inflation_radius, cost_scaling, outside_cost);
        Ok(Self {
            map: Arc::new(map_from_circles(
                py, circles, origin, size, resolution, infl,
            )?),
        })
    }

    /// The `cuniform bench` scene: `(costmap, start, goal)`.
    #[staticmethod]
    fn bench_scene<'py>(py: Python<'py>) -> PyResult<(Self, Pose<'py>, Pose<'py>)> {
        let (cm, start, goal) = bench_scene_rs().py()?;
        Ok((
            Self { map: Arc::new(cm) },
            PyArray1::from_slice(py, &start),
            PyArray1::from_slice(py, &goal),
        ))
    }

    /// Cell costs as a `(height, width)` float32 array (row = y).
    fn costs<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let (w, h) = self.map.size();
        PyArray1::from_slice(py, self.map.costs()).reshape([h, w])
    }

    /// Cost at world point (x, y) (outside the map: its outside cost).
    fn cost_at(&self, x: f64, y: f64) -> f32 {
        self.map.cost_at(x as f32, y as f32)
    }

    /// Lower-left corner of cell (0, 0).
    #[getter]
    fn origin(&self) -> (f64, f64) {
        self.map.origin()
    }

    /// Cell size (m).
    #[getter]
    fn resolution(&self) -> f64 {
        self.map.resolution()
    }

    /// `(height, width)` in cells.
    #[getter]
    fn shape(&self) -> (usize, usize) {
        let (w, h) = self.map.size();
        (h, w)
    }
}

// ---------------------------------------------------------------------------------------------
// Controller

struct Inner {
    ctl: Box<dyn RsController>,
    cfg: ControllerConfig,
    plan: CostPlan,
    map: Option<Arc<RsCostmap>>,
    goal: Option<State>,
    last: Option<Command>,
}

/// A receding-horizon controller (MPPI, log-MPPI, SVG-MPPI, CU-MPPI, CU-LogMPPI).
#[pyclass(frozen, module = "cuniform._core")]
struct Controller {
    inner: Mutex<Inner>,
    name: &'static str,
    dims: usize,
}

impl Controller {
    fn lock(&self) -> PyResult<MutexGuard<'_, Inner>> {
        self.inner.lock().map_err(|_| {
            PyRuntimeError::new_err("controller is unusable: an earlier call panicked")
        })
    }
}

fn load_cost(path: &Path) -> cuniform::Result<CostConfig> {
    CostConfig::load(path)
}

#[pymethods]
impl Controller {
    /// `kind`: mppi, log_mppi, svg_mppi, cu_mppi (default), cu_log_mppi. `config`: a
    /// controller TOML file (`configs/controllers/*.toml`); `vehicle` replaces its vehicle,
    /// time step and horizon; CU kinds need a `bank` for the same vehicle. `samples`,
    /// `cu_samples`, `steps` and `seed` override the config; `cost` is a cost TOML file
    /// (`[[cost]]` terms).
    #[new]
    #[pyo3(signature = (kind=None, config=None, vehicle=None, bank=None, *, samples=None, cu_samples=None, steps=None, seed=None, cost=None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        kind: Option<&str>,
        config: Option<PathBuf>,
        vehicle: Option<&Bound<'_, Vehicle>>,
        bank: Option<&Bound<'_, Bank>>,
        samples: Option<usize>,
        cu_samples: Option<usize>,
        steps: Option<usize>,
        seed: Option<u64>,
        cost: Option<PathBuf>,
    ) -> PyResult<Self> {
        let mut cfg = match &config {
            Some(p) => {
                let mut c = ControllerConfig::load(p).py()?;
                c.cost.rebase(p.parent().unwrap_or(Path::new(".")));
                c
            }
            None => ControllerConfig::default(),
        };
        match kind {
            Some(k) => cfg.kind = parse_kind(k).py()?,
            None if config.is_none() => cfg.kind = cuniform::control::ControllerKind::CuMppi,
            None => {}
        }
        if let Some(v) = vehicle {
            cfg.use_system(&v.get().sys).py()?;
        }
        if let Some(n) = samples {
            cfg.mppi.samples = n;
            cfg.svg.samples = n;
        }
        if let Some(n) = cu_samples {
            cfg.cu.samples = n;
        }
        if let Some(t) = steps {
            cfg.model.steps = t;
        }
        if let Some(s) = seed {
            cfg.seed = s;
        }
        if let Some(p) = cost {
            cfg.cost = load_cost(&p).py()?;
        }
        let bank = bank.map(|b| b.get().bank.clone());
        let (ctl, plan) = py
            .detach(|| -> cuniform::Result<_> {
                let ctl = cfg.build(bank)?;
                let plan = cfg.cost.prepare()?;
                Ok((ctl, plan))
            })
            .py()?;
        let name = ctl.name();
        let dims = ctl.model().vehicle.dims();
        Ok(Self {
            inner: Mutex::new(Inner {
                ctl,
                cfg,
                plan,
                map: None,
                goal: None,
                last: None,
            }),
            name,
            dims,
        })
    }

    /// Controller name (`cu_mppi`, ...).
    #[getter]
    fn kind(&self) -> &'static str {
        self.name
    }

    /// Control dimensions of `command`'s result.
    #[getter]
    fn dims(&self) -> usize {
        self.dims
    }

    /// Horizon in steps.
    #[getter]
    fn steps(&self) -> PyResult<usize> {
        Ok(self.lock()?.cfg.model.steps)
    }

    /// Planning time step (s).
    #[getter]
    fn dt(&self) -> PyResult<f64> {
        Ok(self.lock()?.cfg.model.dt)
    }

    /// Control period the warm start shifts by (s).
    #[getter]
    fn control_period(&self) -> PyResult<f64> {
        Ok(self.lock()?.cfg.model.control_period)
    }

    /// The goal pose (x, y, heading).
    fn set_goal(&self, pose_: &Bound<'_, PyAny>) -> PyResult<()> {
        let g = pose(pose_, "goal")?;
        self.lock()?.goal = Some(g);
        Ok(())
    }

    /// Plan on this costmap from now on.
    fn set_map(&self, costmap: &Bound<'_, Costmap>) -> PyResult<()> {
        self.lock()?.map = Some(costmap.get().map.clone());
        Ok(())
    }

    /// Plan on an occupancy grid (see `Costmap.from_occupancy`).
    #[pyo3(signature = (grid, origin, resolution, *, threshold=0.5, unknown_occupied=true, robot_radius=0.2, inflation_radius=0.3, cost_scaling=2.0, outside_cost=1.0))]
    #[allow(clippy::too_many_arguments)]
    fn set_costmap(
        &self,
        py: Python<'_>,
        grid: &Bound<'_, PyAny>,
        origin: &Bound<'_, PyAny>,
        resolution: f64,
        threshold: f64,
        unknown_occupied: bool,
        robot_radius: f64,
        inflation_radius: f64,
        cost_scaling: f64,
        outside_cost: f64,
    ) -> PyResult<()> {
        let infl = inflation(robot_radius, inflation_radius, cost_scaling, outside_cost);
        let m = map_from_grid(
            py,
            grid,
            origin,
            resolution,
            threshold,
            unknown_occupied,
            infl,
        )?;
        self.lock()?.map = Some(Arc::new(m));
        Ok(())
    }

    /// Plan among circles `(n, 3)` = (x, y, r) in a map of `size` metres from `origin`.
    #[pyo3(signature = (circles, origin, size, resolution=0.05, *, robot_radius=0.2, inflation_radius=0.3, cost_scaling=2.0, outside_cost=1.0))]
    #[allow(clippy::too_many_arguments)]
    fn set_obstacles(
        &self,
        py: Python<'_>,
        circles: &Bound<'_, PyAny>,
        origin: &Bound<'_, PyAny>,
        size: &Bound<'_, PyAny>,
        resolution: f64,
        robot_radius: f64,
        inflation_radius: f64,
        cost_scaling: f64,
        outside_cost: f64,
    ) -> PyResult<()> {
        let infl = inflation(robot_radius, inflation_radius, cost_scaling, outside_cost);
        let m = map_from_circles(py, circles, origin, size, resolution, infl)?;
        self.lock()?.map = Some(Arc::new(m));
        Ok(())
    }

    /// Follow a reference polyline `(n, 2)` besides the other cost terms (replaces an earlier
    /// path term); `None` removes it.
    #[pyo3(signature = (polyline, weight=1.0, progress_weight=0.0))]
    fn set_path(
        &self,
        polyline: Option<&Bound<'_, PyAny>>,
        weight: f64,
        progress_weight: f64,
    ) -> PyResult<()> {
        let points = match polyline {
            Some(p) => Some(
                rows(p, "polyline (x, y)", 2, MAX_POINTS)?
                    .into_iter()
                    .map(|r| [r[0], r[1]])
                    .collect::<Vec<_>>(),
            ),
            None => None,
        };
        let mut g = self.lock()?;
        let mut cost = g.cfg.cost.clone();
        cost.terms.retain(|t| !matches!(t, CostTermConfig::Path(_)));
        if let Some(points) = points {
            cost.terms.push(CostTermConfig::Path(PathTermConfig {
                points: Some(points),
                weight,
                progress_weight,
                ..PathTermConfig::default()
            }));
        }
        let plan = cost.prepare().py()?;
        g.cfg.cost = cost;
        g.plan = plan;
        Ok(())
    }

    /// Plan from `state` (x, y, heading) and return the control to apply now, one entry per
    /// dimension (`[steering]` or `[steering, speed]`). The GIL is released while planning.
    fn command<'py>(
        &self,
        py: Python<'py>,
        state: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let s = pose(state, "state")?;
        let u = py.detach(|| -> PyResult<Vec<f64>> {
            let mut g = self.lock()?;
            let Inner {
                ctl,
                plan,
                map,
                goal,
                last,
                ..
            } = &mut *g;
            let map = map.as_ref().ok_or_else(|| {
                PyValueError::new_err(
                    "no costmap: call set_costmap, set_obstacles or set_map first",
                )
            })?;
            let goal = goal.ok_or_else(|| PyValueError::new_err("no goal: call set_goal first"))?;
            let stack = plan.build(map, &goal).py()?;
            let cmd = ctl
                .step(&s, &cuniform::control::Problem::new(&stack))
                .py()?;
            *last = Some(cmd);
            Ok(cmd.controls[..self.dims].to_vec())
        })?;
        Ok(PyArray1::from_vec(py, u))
    }

    /// Status of the last command: "optimal", "infeasible" (every sample collided, the
    /// configured fallback was applied) or "non_finite"; None before the first command.
    #[getter]
    fn status(&self) -> PyResult<Option<&'static str>> {
        Ok(self.lock()?.last.map(|c| status_name(c.status)))
    }

    /// Forward speed of the last command (m/s).
    #[getter]
    fn speed(&self) -> PyResult<Option<f64>> {
        Ok(self.lock()?.last.map(|c| c.speed))
    }

    /// The predicted states `(T + 1, 3)` under the optimised controls of the last command.
    fn optimal_trajectory<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let g = self.lock()?;
        states_array(py, &g.ctl.diagnostics().optimal_states)
    }

    /// The optimised control sequence `(T, dims)` of the last command.
    fn optimal_controls<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let g = self.lock()?;
        let u = g.ctl.diagnostics().optimal.clone();
        let n = u.len() / self.dims.max(1);
        PyArray1::from_vec(py, u[..n * self.dims].to_vec()).reshape([n, self.dims])
    }

    /// The sampled trajectories `(K, T + 1, 3)` of the last command's final stage.
    fn samples<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray3<f64>>> {
        let g = self.lock()?;
        buffer_array(py, g.ctl.samples())
    }

    /// CU kinds: the C-Uniform candidates `(N, T + 1, 3)` placed at the last pose; None for
    /// the others.
    fn candidates<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyArray3<f64>>>> {
        let g = self.lock()?;
        g.ctl.candidates().map(|b| buffer_array(py, b)).transpose()
    }

    /// The last command's diagnostics as a dict (costs, effective samples, collision fraction,
    /// stage timings in ns).
    fn diagnostics<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let g = self.lock()?;
        let d = g.ctl.diagnostics();
        let out = PyDict::new(py);
        out.set_item("min_cost", d.min_cost)?;
        out.set_item("effective_samples", d.effective_samples)?;
        out.set_item("collision_fraction", d.collision_fraction)?;
        out.set_item("all_collided", d.all_collided)?;
        out.set_item("selected", d.selected)?;
        out.set_item("selected_cost", d.selected_cost)?;
        out.set_item("rollouts", d.rollouts)?;
        out.set_item("timing", json_to_py(py, &d.timing)?)?;
        Ok(out)
    }

    /// Forget the warm start (the random streams restart from the seed).
    fn reset(&self) -> PyResult<()> {
        self.lock()?.ctl.reset();
        Ok(())
    }

    /// Integrate the controller's vehicle from `state` under `controls` for `dt` seconds.
    fn plant_step<'py>(
        &self,
        py: Python<'py>,
        state: &Bound<'py, PyAny>,
        controls: &Bound<'py, PyAny>,
        dt: f64,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let s = pose(state, "state")?;
        let u = fixed(controls, "controls", self.dims)?;
        if !(dt.is_finite() && dt > 0.0 && dt <= 10.0) {
            return Err(PyValueError::new_err(format!(
                "dt must be in (0, 10] s, got {dt}"
            )));
        }
        let v = self.lock()?.ctl.model().vehicle;
        Ok(PyArray1::from_slice(py, &v.step(&s, &u, dt)))
    }

    fn __repr__(&self) -> String {
        format!("Controller(kind={:?}, dims={})", self.name, self.dims)
    }
}

// ---------------------------------------------------------------------------------------------
// Functions

/// Run one closed-loop episode of `controller` from `start` to `goal` among `obstacles`
/// (circles `(n, 3)`), scored with the controller's cost terms. Returns a dict with
/// `outcome` ("success", "collision", "timeout"), `time`, `path_length`, `ticks`,
/// `control_median_ms`, `control_max_ms`, `fallback_ticks` and `path` `(ticks + 1, 3)`.
#[pyfunction]
#[pyo3(signature = (controller, start, goal, obstacles=None, *, time_limit=30.0, goal_tolerance=0.4, heading_tolerance_deg=None, seed=0, control_period=None, window=3.0, costmap_resolution=0.05, position_noise=0.0, heading_noise=0.0))]
#[allow(clippy::too_many_arguments)]
fn simulate<'py>(
    py: Python<'py>,
    controller: &Bound<'py, Controller>,
    start: &Bound<'py, PyAny>,
    goal: &Bound<'py, PyAny>,
    obstacles: Option<&Bound<'py, PyAny>>,
    time_limit: f64,
    goal_tolerance: f64,
    heading_tolerance_deg: Option<f64>,
    seed: u64,
    control_period: Option<f64>,
    window: f64,
    costmap_resolution: f64,
    position_noise: f64,
    heading_noise: f64,
) -> PyResult<Bound<'py, PyDict>> {
    let start = pose(start, "start")?;
    let goal = pose(goal, "goal")?;
    let circ = match obstacles {
        Some(o) => circles(o)?,
        None => Vec::new(),
    };
    let ctl = controller.get();
    let period = match control_period {
        Some(p) => p,
        None => ctl.lock()?.cfg.model.control_period,
    };
    if !(time_limit.is_finite() && time_limit > 0.0) {
        return Err(PyValueError::new_err(format!(
            "time_limit must be positive, got {time_limit}"
        )));
    }
    if !(period.is_finite() && period > 0.0) || time_limit / period > MAX_TICKS {
        return Err(PyValueError::new_err(format!(
            "time_limit / control_period must be at most {MAX_TICKS} ticks"
        )));
    }
    if !(window.is_finite() && costmap_resolution.is_finite() && costmap_resolution > 0.0)
        || (window / costmap_resolution).powi(2) > MAX_CELLS as f64
    {
        return Err(PyValueError::new_err(format!(
            "window / costmap_resolution: at most {MAX_CELLS} cells"
        )));
    }
    let mut scenario = goal_task(
        start,
        goal,
        goal_tolerance,
        heading_tolerance_deg,
        time_limit,
    );
    scenario.circles = circ;
    let params = SimParams {
        control_period: period,
        window,
        costmap_resolution,
        position_noise,
        heading_noise,
        ..SimParams::default()
    };
    let ep = py.detach(|| -> PyResult<_> {
        let mut g = ctl.lock()?;
        let Inner { ctl, cfg, .. } = &mut *g;
        run_episode(
            ctl.as_mut(),
            &scenario,
            &params,
            &cfg.cost,
            seed,
            true,
            None,
        )
        .py()
    })?;
    let out = PyDict::new(py);
    let outcome = match ep.outcome {
        Outcome::Success => "success",
        Outcome::Collision => "collision",
        Outcome::Timeout => "timeout",
    };
    out.set_item("outcome", outcome)?;
    out.set_item("success", ep.success())?;
    out.set_item("time", ep.time)?;
    out.set_item("path_length", ep.path_length)?;
    out.set_item("ticks", ep.ticks)?;
    out.set_item("control_median_ms", ep.control_median_ms)?;
    out.set_item("control_max_ms", ep.control_max_ms)?;
    out.set_item("all_collided_ticks", ep.all_collided_ticks)?;
    out.set_item("fallback_ticks", ep.fallback_ticks)?;
    out.set_item("path", states_array(py, &ep.path)?)?;
    Ok(out)
}

/// Build the level sets, the sampler and the bank of `vehicle` into `out_dir` (as
/// `cuniform prepare`). `sampler`: "neural" (default), "flow" or "uniform". Returns the
/// report (`prepare.json`) as a dict; its `bank` entry is the file for `Bank.load`.
#[pyfunction]
#[allow(clippy::too_many_arguments)]
#[pyo3(signature = (vehicle, out_dir, *, sampler="neural", bank_size=100_000, bank_steps=None, seed=0, epochs=5))]
fn prepare<'py>(
    py: Python<'py>,
    vehicle: &Bound<'py, Vehicle>,
    out_dir: PathBuf,
    sampler: &str,
    bank_size: usize,
    bank_steps: Option<usize>,
    seed: u64,
    epochs: usize,
) -> PyResult<Bound<'py, PyAny>> {
    let max = cuniform::prepare::MAX_BANK;
    if bank_size == 0 || bank_size > max {
        return Err(PyValueError::new_err(format!(
            "bank_size must be 1 to {max}, got {bank_size}"
        )));
    }
    if epochs == 0 || epochs > 1000 {
        return Err(PyValueError::new_err(format!(
            "epochs must be 1 to 1000, got {epochs}"
        )));
    }
    if bank_steps.is_some_and(|s| s == 0 || s > 1000) {
        return Err(PyValueError::new_err(format!(
            "bank_steps must be 1 to 1000, got {}",
            bank_steps.unwrap_or(0)
        )));
    }
    let mut opts = PrepareOptions {
        sampler: PrepareSampler::parse(sampler).py()?,
        bank_size,
        bank_steps,
        seed,
        show: false,
        ..PrepareOptions::default()
    };
    opts.train.epochs = epochs;
    opts.train.seed = seed;
    let sys = &vehicle.get().sys;
    let report = py.detach(|| prepare_rs(sys, &opts, &out_dir)).py()?;
    json_to_py(py, &report)
}

/// The Rust `cuniform bench` loop (closed loop on the bench scene, only the step timed) for
/// comparisons in the same process. Returns its report as a dict (`median_ms`, `p99_ms`,
/// `cpu_mean_ms`, ...).
#[pyfunction(name = "bench")]
#[pyo3(signature = (kind="cu_mppi", *, samples=2500, cu_samples=2500, steps=15, iters=200, warmup=10, seed=0))]
#[allow(clippy::too_many_arguments)]
fn run_bench_py<'py>(
    py: Python<'py>,
    kind: &str,
    samples: usize,
    cu_samples: usize,
    steps: usize,
    iters: usize,
    warmup: usize,
    seed: u64,
) -> PyResult<Bound<'py, PyAny>> {
    if iters > 1_000_000 || warmup > 1_000_000 {
        return Err(PyValueError::new_err("iters and warmup: at most 1000000"));
    }
    let spec = BenchSpec {
        controller: parse_kind(kind).py()?,
        samples,
        cu_samples,
        steps,
        iters,
        warmup,
        seed,
        ..BenchSpec::default()
    };
    let r = py.detach(|| run_bench(&spec)).py()?;
    json_to_py(py, &r)
}

/// The controller kinds `Controller(kind=...)` accepts.
#[pyfunction]
fn controller_kinds() -> Vec<&'static str> {
    cuniform::control::registry::names().collect()
}

/// C-Uniform trajectory sampling and the CU-MPPI family of MPPI controllers (Rust core).
#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Vehicle>()?;
    m.add_class::<Bank>()?;
    m.add_class::<Costmap>()?;
    m.add_class::<Controller>()?;
    m.add_function(wrap_pyfunction!(simulate, m)?)?;
    m.add_function(wrap_pyfunction!(prepare, m)?)?;
    m.add_function(wrap_pyfunction!(run_bench_py, m)?)?;
    m.add_function(wrap_pyfunction!(controller_kinds, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
