//! System models: a [`Dynamics`] trait and the three models C-Uniform is defined on.
//!
//! States are always `[f64; 3]`. Planar systems (the random walk) use the first two entries and
//! keep the third at zero; [`Dynamics::dims`] says how many entries are meaningful, which is what
//! the grid uses to decide whether a heading dimension (with wrap-around) exists.

mod bicycle;
mod dubins;
mod random_walk;

pub use bicycle::KinematicBicycle;
pub use dubins::Dubins;
pub use random_walk::RandomWalk;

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
