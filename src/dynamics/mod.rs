//! System models: a [`Dynamics`] trait and the three models C-Uniform is defined on.
//!
//! States are always `[f64; 3]`. Planar systems (the random walk) use the first two entries and
//! keep the third at zero; [`Dynamics::dims`] says how many entries are meaningful, which is what
//! the grid uses to decide whether a heading dimension (with wrap-around) exists.

mod bicycle;
mod dubins;
mod random_walk;
mod vehicle;

pub use bicycle::KinematicBicycle;
pub use dubins::Dubins;
pub use random_walk::RandomWalk;
pub use vehicle::{Vehicle, MAX_CONTROLS};

/// A state: `(x, y, heading)` for cars, `(x, y, 0)` for the planar random walk.
pub type State = [f64; 3];

/// A discrete-time, constant-speed system with a scalar action (the level-set models; vehicles
/// with speed as a control step through [`Vehicle`] and [`Propagator::with_speeds`]).
pub trait Dynamics: Send + Sync {
    /// Number of meaningful state dimensions (2 or 3). Dimension 2, when present, is a heading.
    fn dims(&self) -> usize;

    /// Advance `state` by one step of length `dt` under action `u`.
    fn step(&self, state: &State, u: f64, dt: f64) -> State;

    /// Advance `state` under every action of `actions`, writing one next state per action.
    ///
    /// The default calls [`Dynamics::step`]; models override it to share per-state work
    /// (the bicycle computes one `sin_cos` for all actions).
    fn step_all(&self, state: &State, actions: &[f64], dt: f64, out: &mut [State]) {
        for (o, &u) in out.iter_mut().zip(actions) {
            *o = self.step(state, u, dt);
        }
    }

    /// Move a robot-frame state to the world frame of `pose` (SE(2) for cars, translation for
    /// the random walk). Used to place pre-sampled trajectories at the current pose.
    fn transform(&self, pose: &State, local: &State) -> State {
        let (s, c) = pose[2].sin_cos();
        [
            pose[0] + c * local[0] - s * local[1],
            pose[1] + s * local[0] + c * local[1],
            pose[2] + local[2],
        ]
    }
}

/// A model bound to a discrete action set and a time step, with the per-action constants
/// precomputed (the bicycle's `v / L * tan(delta) * dt`), for the hot loops that propagate many
/// states by every action (level sets, the flow graph, training, the samplers). Action `k` is
/// one control vector ([`Propagator::control`]): the angle alone for constant-speed models,
/// `(angle, speed)` for vehicles with speed as a control (the product set in angle-major
/// order). Results are bit-identical to [`Dynamics::step`] and [`Vehicle::step`].
#[derive(Debug, Clone)]
pub struct Propagator {
    law: Law,
    dt: f64,
    /// Per-action heading (or y) increment.
    incs: Vec<f64>,
    /// Per-action forward speed, for [`Law::SpeedControl`] only.
    speeds: Vec<f64>,
    /// Control vectors, `dims` entries per action.
    controls: Vec<f64>,
    dims: usize,
}

/// How a propagator advances a state (the step of each model, with its constants).
#[derive(Debug, Clone, Copy)]
enum Law {
    /// The paper's bicycle at constant speed: position along the old heading.
    Bicycle { speed: f64 },
    /// Dubins: heading first, then the position along the new heading.
    Dubins { speed: f64 },
    /// The planar random walk.
    RandomWalk { speed: f64 },
    /// The bicycle with speed control and the unicycle: position along the old heading at the
    /// action's own speed, then the heading increment.
    SpeedControl,
}

impl Propagator {
    /// Bind a constant-speed `model` to `actions` and `dt`.
    pub fn new(model: &Model, actions: &[f64], dt: f64) -> Self {
        let (law, incs) = match model {
            Model::Bicycle(m) => (
                Law::Bicycle { speed: m.speed },
                actions
                    .iter()
                    .map(|&u| m.speed / m.wheelbase * u.tan() * dt)
                    .collect(),
            ),
            Model::Dubins(m) => (
                Law::Dubins { speed: m.speed },
                actions.iter().map(|&u| u * dt).collect(),
            ),
            Model::RandomWalk(m) => (
                Law::RandomWalk { speed: m.speed },
                actions.iter().map(|&u| u * dt).collect(),
            ),
        };
        Self {
            law,
            dt,
            incs,
            speeds: Vec::new(),
            controls: actions.to_vec(),
            dims: 1,
        }
    }

    /// [`Propagator::new`] with the rounding of [`Dynamics::step_all`] instead of
    /// [`Dynamics::step`]: the bicycle's heading increment is `(v / L * dt) * tan(delta)`.
    /// The flow graph and the training propagate this way and the level sets the other way;
    /// both are kept so the committed artefacts reproduce bit for bit.
    pub fn batched(model: &Model, actions: &[f64], dt: f64) -> Self {
        let mut p = Self::new(model, actions, dt);
        if let Model::Bicycle(m) = model {
            let k = m.speed / m.wheelbase * dt;
            p.incs = actions.iter().map(|&u| k * u.tan()).collect();
        }
        p
    }

    /// Bind a speed-controlled `vehicle` ([`Vehicle::BicycleSpeed`] or [`Vehicle::Unicycle`])
    /// to the product of `angles` (steering angles or turn rates, rad) and `speeds` (m/s) at
    /// `dt`; action `k` is `(angles[k / speeds.len()], speeds[k % speeds.len()])`. Constant-speed
    /// vehicles take [`Propagator::new`] and are refused here.
    pub fn with_speeds(
        vehicle: &Vehicle,
        angles: &[f64],
        speeds: &[f64],
        dt: f64,
    ) -> crate::error::Result<Self> {
        let wheelbase = match *vehicle {
            Vehicle::BicycleSpeed { wheelbase, .. } => Some(wheelbase),
            Vehicle::Unicycle { .. } => None,
            _ => {
                return Err(crate::error::Error::Input(format!(
                    "{} has no speed control",
                    vehicle.describe()
                )))
            }
        };
        let n = angles.len() * speeds.len();
        let (mut incs, mut vs, mut controls) = (
            Vec::with_capacity(n),
            Vec::with_capacity(n),
            Vec::with_capacity(2 * n),
        );
        for &a in angles {
            for &v in speeds {
                incs.push(match wheelbase {
                    Some(l) => v / l * a.tan() * dt,
                    None => a * dt,
                });
                vs.push(v);
                controls.extend_from_slice(&[a, v]);
            }
        }
        Ok(Self {
            law: Law::SpeedControl,
            dt,
            incs,
            speeds: vs,
            controls,
            dims: 2,
        })
    }

    /// Number of actions.
    pub fn len(&self) -> usize {
        self.incs.len()
    }

    /// Whether the action set is empty.
    pub fn is_empty(&self) -> bool {
        self.incs.is_empty()
    }

    /// Entries per control vector (1 for constant-speed models, 2 with a speed control).
    pub fn dims(&self) -> usize {
        self.dims
    }

    /// Every action's control vector, [`Propagator::dims`] entries each, in action order.
    pub fn controls(&self) -> &[f64] {
        &self.controls
    }

    /// The control vector of action `k` ([`Propagator::dims`] entries).
    #[inline]
    pub fn control(&self, k: usize) -> &[f64] {
        &self.controls[k * self.dims..(k + 1) * self.dims]
    }

    /// Next state under every action (`out.len()` must equal [`Propagator::len`]).
    #[inline]
    pub fn step_all(&self, s: &State, out: &mut [State]) {
        let dt = self.dt;
        match self.law {
            Law::Bicycle { speed } => {
                let (sin, cos) = s[2].sin_cos();
                let x = s[0] + speed * cos * dt;
                let y = s[1] + speed * sin * dt;
                for (o, &inc) in out.iter_mut().zip(&self.incs) {
                    *o = [x, y, s[2] + inc];
                }
            }
            Law::Dubins { speed } => {
                for (o, &inc) in out.iter_mut().zip(&self.incs) {
                    let th = s[2] + inc;
                    let (sin, cos) = th.sin_cos();
                    *o = [s[0] + speed * cos * dt, s[1] + speed * sin * dt, th];
                }
            }
            Law::RandomWalk { speed } => {
                let x = s[0] + speed * dt;
                for (o, &inc) in out.iter_mut().zip(&self.incs) {
                    *o = [x, s[1] + inc, 0.0];
                }
            }
            Law::SpeedControl => {
                let (sin, cos) = s[2].sin_cos();
                for ((o, &inc), &v) in out.iter_mut().zip(&self.incs).zip(&self.speeds) {
                    *o = [s[0] + v * cos * dt, s[1] + v * sin * dt, s[2] + inc];
                }
            }
        }
    }

    /// Next state under action `k` alone.
    #[inline]
    pub fn step(&self, s: &State, k: usize) -> State {
        let dt = self.dt;
        let inc = self.incs[k];
        match self.law {
            Law::Bicycle { speed } => {
                let (sin, cos) = s[2].sin_cos();
                [s[0] + speed * cos * dt, s[1] + speed * sin * dt, s[2] + inc]
            }
            Law::Dubins { speed } => {
                let th = s[2] + inc;
                let (sin, cos) = th.sin_cos();
                [s[0] + speed * cos * dt, s[1] + speed * sin * dt, th]
            }
            Law::RandomWalk { speed } => [s[0] + speed * dt, s[1] + inc, 0.0],
            Law::SpeedControl => {
                let v = self.speeds[k];
                let (sin, cos) = s[2].sin_cos();
                [s[0] + v * cos * dt, s[1] + v * sin * dt, s[2] + inc]
            }
        }
    }
}

/// The closed set of models, so configs and files can name one and the hot loops stay static.
#[derive(Debug, Clone, PartialEq)]
pub enum Model {
    /// Kinematic single-track (bicycle) model, the paper's eq. (1).
    Bicycle(KinematicBicycle),
    /// Dubins car with the turn rate as the action (the original C-Uniform system).
    Dubins(Dubins),
    /// 2-D random walk: constant x speed, the action is the y velocity.
    RandomWalk(RandomWalk),
}

impl Model {
    /// Short machine-readable name (`bicycle`, `dubins`, `random_walk`).
    pub fn name(&self) -> &'static str {
        match self {
            Model::Bicycle(_) => "bicycle",
            Model::Dubins(_) => "dubins",
            Model::RandomWalk(_) => "random_walk",
        }
    }

    /// Constant forward speed of the model in m/s.
    pub fn speed(&self) -> f64 {
        match self {
            Model::Bicycle(m) => m.speed,
            Model::Dubins(m) => m.speed,
            Model::RandomWalk(m) => m.speed,
        }
    }
}

impl Dynamics for Model {
    fn dims(&self) -> usize {
        match self {
            Model::Bicycle(m) => m.dims(),
            Model::Dubins(m) => m.dims(),
            Model::RandomWalk(m) => m.dims(),
        }
    }

    #[inline]
    fn step(&self, state: &State, u: f64, dt: f64) -> State {
        match self {
            Model::Bicycle(m) => m.step(state, u, dt),
            Model::Dubins(m) => m.step(state, u, dt),
            Model::RandomWalk(m) => m.step(state, u, dt),
        }
    }

    fn step_all(&self, state: &State, actions: &[f64], dt: f64, out: &mut [State]) {
        match self {
            Model::Bicycle(m) => m.step_all(state, actions, dt, out),
            Model::Dubins(m) => m.step_all(state, actions, dt, out),
            Model::RandomWalk(m) => m.step_all(state, actions, dt, out),
        }
    }

    fn transform(&self, pose: &State, local: &State) -> State {
        match self {
            Model::RandomWalk(m) => m.transform(pose, local),
            _ => {
                let (s, c) = pose[2].sin_cos();
                [
                    pose[0] + c * local[0] - s * local[1],
                    pose[1] + s * local[0] + c * local[1],
                    pose[2] + local[2],
                ]
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bicycle_uses_old_heading_for_position() {
        let m = KinematicBicycle::new(1.0, 0.324);
        let s = m.step(&[0.0, 0.0, 0.0], 0.5, 0.2);
        assert!((s[0] - 0.2).abs() < 1e-12);
        assert_eq!(s[1], 0.0);
        assert!((s[2] - 0.2 / 0.324 * 0.5f64.tan()).abs() < 1e-12);
    }

    #[test]
    fn dubins_updates_heading_first() {
        let m = Dubins::new(1.0);
        let s = m.step(&[0.0, 0.0, 0.0], 1.0, 0.2);
        assert!((s[2] - 0.2).abs() < 1e-12);
        assert!((s[0] - 0.2 * 0.2f64.cos()).abs() < 1e-12);
        assert!((s[1] - 0.2 * 0.2f64.sin()).abs() < 1e-12);
    }

    #[test]
    fn step_all_matches_step() {
        let actions = [-0.5, -0.1, 0.0, 0.3];
        let s0 = [0.3, -0.2, 1.1];
        for model in [
            Model::Bicycle(KinematicBicycle::new(1.0, 0.324)),
            Model::Dubins(Dubins::new(1.0)),
            Model::RandomWalk(RandomWalk::new(1.0)),
        ] {
            let mut out = [[0.0; 3]; 4];
            model.step_all(&s0, &actions, 0.2, &mut out);
            for (o, &u) in out.iter().zip(&actions) {
                let e = model.step(&s0, u, 0.2);
                for d in 0..3 {
                    assert!((o[d] - e[d]).abs() < 1e-12, "{}", model.name());
                }
            }
        }
    }

    #[test]
    fn propagator_is_bit_identical_to_step() {
        let actions = [-0.5, -0.123, 0.0, 0.3, 0.52];
        for model in [
            Model::Bicycle(KinematicBicycle::new(1.0, 0.324)),
            Model::Dubins(Dubins::new(1.0)),
            Model::RandomWalk(RandomWalk::new(1.0)),
        ] {
            let p = Propagator::new(&model, &actions, 0.2);
            let mut out = [[0.0; 3]; 5];
            for s0 in [[0.3, -0.2, 1.1], [0.0; 3], [-4.0, 2.0, -3.0]] {
                p.step_all(&s0, &mut out);
                for (o, &u) in out.iter().zip(&actions) {
                    let mut e = model.step(&s0, u, 0.2);
                    if model.dims() == 2 {
                        e[2] = 0.0;
                    }
                    assert_eq!(*o, e, "{}", model.name());
                }
            }
        }
    }

    #[test]
    fn batched_propagator_is_bit_identical_to_step_all() {
        let actions = [-0.5, -0.123, 0.0, 0.3, 0.52];
        for model in [
            Model::Bicycle(KinematicBicycle::new(1.0, 0.324)),
            Model::Dubins(Dubins::new(1.0)),
            Model::RandomWalk(RandomWalk::new(1.0)),
        ] {
            let p = Propagator::batched(&model, &actions, 0.2);
            let (mut a, mut b) = ([[0.0; 3]; 5], [[0.0; 3]; 5]);
            for s0 in [[0.3, -0.2, 1.1], [0.0; 3], [-4.0, 2.0, -3.0]] {
                p.step_all(&s0, &mut a);
                model.step_all(&s0, &actions, 0.2, &mut b);
                if model.dims() == 2 {
                    b.iter_mut().for_each(|s| s[2] = 0.0);
                }
                assert_eq!(a, b, "{}", model.name());
            }
        }
    }

    #[test]
    fn speed_propagator_is_the_vehicles_step_over_the_product_set() {
        let angles = [-0.4, -0.1, 0.0, 0.25];
        let speeds = [-1.0, 0.0, 0.5, 2.0];
        for v in [
            Vehicle::BicycleSpeed {
                wheelbase: 0.324,
                max_steer: 0.5,
                min_speed: -1.0,
                max_speed: 2.0,
            },
            Vehicle::Unicycle {
                max_turn_rate: 0.5,
                min_speed: -1.0,
                max_speed: 2.0,
            },
        ] {
            let p = Propagator::with_speeds(&v, &angles, &speeds, 0.2).unwrap();
            assert_eq!((p.len(), p.dims()), (16, 2));
            let mut out = [[0.0; 3]; 16];
            for s0 in [[0.3, -0.2, 1.1], [0.0; 3], [-4.0, 2.0, -3.0]] {
                p.step_all(&s0, &mut out);
                for (k, o) in out.iter().enumerate() {
                    let u = [angles[k / 4], speeds[k % 4]];
                    assert_eq!(p.control(k), &u[..]);
                    let e = v.step(&s0, &u, 0.2);
                    assert_eq!(*o, e, "{} action {k}", v.name());
                    assert_eq!(p.step(&s0, k), e);
                }
            }
        }
        let constant = Vehicle::Dubins {
            speed: 1.0,
            max_turn_rate: 1.0,
        };
        assert!(Propagator::with_speeds(&constant, &angles, &speeds, 0.2).is_err());
    }

    #[test]
    fn bicycle_is_se2_equivariant() {
        let m = KinematicBicycle::new(1.0, 0.324);
        let pose = [1.5, -0.7, 2.2];
        let local = [0.0, 0.0, 0.0];
        let mut a = local;
        let mut b = m.transform(&pose, &local);
        for u in [0.3, -0.2, 0.5, 0.0] {
            a = m.step(&a, u, 0.2);
            b = m.step(&b, u, 0.2);
            let moved = m.transform(&pose, &a);
            for d in 0..3 {
                assert!((moved[d] - b[d]).abs() < 1e-9);
            }
        }
    }
}
