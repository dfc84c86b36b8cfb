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

/// A discrete-time, constant-speed system with a scalar action.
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

/// A model bound to an action set and a time step, with the per-action constants precomputed
/// (the bicycle's `v / L * tan(delta) * dt`), for the hot loops that propagate many states by
/// every action. Results are bit-identical to [`Dynamics::step`].
#[derive(Debug, Clone)]
pub struct Propagator {
    model: Model,
    dt: f64,
    /// Per-action heading (or y) increment.
    incs: Vec<f64>,
}

impl Propagator {
    /// Bind `model` to `actions` and `dt`.
    pub fn new(model: &Model, actions: &[f64], dt: f64) -> Self {
        let incs = actions
            .iter()
            .map(|&u| match model {
                Model::Bicycle(m) => m.speed / m.wheelbase * u.tan() * dt,
                Model::Dubins(_) | Model::RandomWalk(_) => u * dt,
            })
            .collect();
        Self {
            model: model.clone(),
            dt,
            incs,
        }
    }

    /// Number of actions.
    pub fn len(&self) -> usize {
        self.incs.len()
    }

    /// Whether the action set is empty.
    pub fn is_empty(&self) -> bool {
        self.incs.is_empty()
    }

    /// Next state under every action (`out.len()` must equal [`Propagator::len`]).
    #[inline]
    pub fn step_all(&self, s: &State, out: &mut [State]) {
        let dt = self.dt;
        match &self.model {
            Model::Bicycle(m) => {
                let (sin, cos) = s[2].sin_cos();
                let x = s[0] + m.speed * cos * dt;
                let y = s[1] + m.speed * sin * dt;
                for (o, &inc) in out.iter_mut().zip(&self.incs) {
                    *o = [x, y, s[2] + inc];
                }
            }
            Model::Dubins(m) => {
                for (o, &inc) in out.iter_mut().zip(&self.incs) {
                    let th = s[2] + inc;
                    let (sin, cos) = th.sin_cos();
                    *o = [s[0] + m.speed * cos * dt, s[1] + m.speed * sin * dt, th];
                }
            }
            Model::RandomWalk(m) => {
                let x = s[0] + m.speed * dt;
                for (o, &inc) in out.iter_mut().zip(&self.incs) {
                    *o = [x, s[1] + inc, 0.0];
                }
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
