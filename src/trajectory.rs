//! Trajectories in structure-of-arrays form, shared by the samplers (bank placement), the costs
//! (which score a [`TrajView`]) and the controllers (whose rollouts fill a [`TrajBuffer`]).
//! It sits below all three in the data flow, so none of them imports another for it.

use crate::dynamics::State;

/// One trajectory of `T + 1` states in structure-of-arrays form (f32, world frame).
///
/// `cos`/`sin` are the cosine and sine of the heading, precomputed by the rollout so that
/// heading costs need no trigonometry.
#[derive(Debug, Clone, Copy)]
pub struct TrajView<'a> {
    /// x positions (m).
    pub x: &'a [f32],
    /// y positions (m).
    pub y: &'a [f32],
    /// Headings (rad, not wrapped).
    pub th: &'a [f32],
    /// cos(heading).
    pub cos: &'a [f32],
    /// sin(heading).
    pub sin: &'a [f32],
    /// The T controls applied from state t to t + 1, flattened `u[t * dims + d]` (control 0 =
    /// steering angle or turn rate, control 1 = speed where speed is a control). Empty when the
    /// trajectory's controls are not at hand (e.g. bank trajectories); control terms then
    /// score nothing.
    pub u: &'a [f32],
    /// Controls per step (at least 1 whenever `u` is non-empty).
    pub dims: usize,
}

impl<'a> TrajView<'a> {
    /// A view without controls (`u` empty, `dims` 1).
    #[inline]
    pub fn states(
        x: &'a [f32],
        y: &'a [f32],
        th: &'a [f32],
        cos: &'a [f32],
        sin: &'a [f32],
    ) -> Self {
        Self {
            x,
            y,
            th,
            cos,
            sin,
            u: &[],
            dims: 1,
        }
    }

    /// The same trajectory with controls `u` of `dims` per step.
    #[inline]
    pub fn with_controls(self, u: &'a [f32], dims: usize) -> Self {
        Self { u, dims, ..self }
    }

    /// Number of control steps held (`u.len() / dims`, 0 when `dims` is 0).
    #[inline]
    pub fn control_steps(&self) -> usize {
        self.u.len().checked_div(self.dims).unwrap_or(0)
    }

    /// The first `states` states (clamped to `len()`) and the controls leading to them
    /// (`states - 1` steps, as far as `u` holds them).
    #[inline]
    pub fn truncated(&self, states: usize) -> Self {
        let n = states.min(self.len());
        let nu = (n.saturating_sub(1) * self.dims).min(self.u.len());
        Self {
            x: &self.x[..n],
            y: &self.y[..n.min(self.y.len())],
            th: &self.th[..n.min(self.th.len())],
            cos: &self.cos[..n.min(self.cos.len())],
            sin: &self.sin[..n.min(self.sin.len())],
            u: &self.u[..nu],
            dims: self.dims,
        }
    }

    /// Number of states (T + 1).
    #[inline]
    pub fn len(&self) -> usize {
        self.x.len()
    }

    /// Whether the view holds no state.
    #[inline]
    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }
}

/// K trajectories of T + 1 states, SoA per trajectory: `[x; T+1] [y] [th] [cos] [sin]`.
#[derive(Debug, Clone, Default)]
pub struct TrajBuffer {
    n: usize,
    steps: usize,
    data: Vec<f32>,
}

impl TrajBuffer {
    /// Floats per trajectory.
    #[inline]
    pub fn stride(steps: usize) -> usize {
        5 * (steps + 1)
    }

    /// A buffer for `n` trajectories of `steps` steps.
    pub fn new(n: usize, steps: usize) -> Self {
        let mut b = Self::default();
        b.resize(n, steps);
        b
    }

    /// Make room for `n` trajectories of `steps` steps (allocates only when growing).
    pub fn resize(&mut self, n: usize, steps: usize) {
        self.n = n;
        self.steps = steps;
        let len = n * Self::stride(steps);
        if self.data.len() < len {
            self.data.resize(len, 0.0);
        }
    }

    /// Number of trajectories.
    pub fn len(&self) -> usize {
        self.n
    }

    /// Whether it holds no trajectory.
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// Steps T per trajectory.
    pub fn steps(&self) -> usize {
        self.steps
    }

    /// Trajectory `i` as a cost view.
    #[inline]
    pub fn view(&self, i: usize) -> TrajView<'_> {
        let w = self.steps + 1;
        let r = &self.data[i * 5 * w..(i + 1) * 5 * w];
        let (x, r) = r.split_at(w);
        let (y, r) = r.split_at(w);
        let (th, r) = r.split_at(w);
        let (cos, sin) = r.split_at(w);
        TrajView::states(x, y, th, cos, sin)
    }

    /// State `t` of trajectory `i` in f64 `(x, y, heading)`.
    pub fn state(&self, i: usize, t: usize) -> State {
        let v = self.view(i);
        [v.x[t] as f64, v.y[t] as f64, v.th[t] as f64]
    }

    /// Raw storage of the first `len()` trajectories.
    pub fn data_mut(&mut self) -> &mut [f32] {
        let len = self.n * Self::stride(self.steps);
        &mut self.data[..len]
    }
}
