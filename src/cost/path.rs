//! The paper's trajectory cost J (Sec. VI-A, eqs. 11-13).
//!
//! ```text
//! J = lambda_phi * min_t C_goal(x_t) + sum_t ( lambda_obs * C_obs(x_t) + lambda_goal * C_goal(x_t) )
//! C_obs(x_t)  = C_collision      if some earlier state collided, else costmap cost of x_t
//! C_goal(x_t) = C_distance       if some earlier state collided (goal cost frozen at the
//!                                 collision state), else ||x_t - x_G||_W
//! ```
//! Accumulation stops at the first state within the goal tolerance (that state is scored).
//! `||.||_W` is `sqrt(w_x dx^2 + w_y dy^2 + w_h |(cos, sin)(psi) - (cos, sin)(psi_G)|^2)`,
//! the C2C weighting (1.5, 1.5, 1.0) by default.

use super::{Cost, Eval, TrajView};
use crate::dynamics::State;
use crate::error::{Error, Result};
use crate::world::Costmap;
use serde::{Deserialize, Serialize};

/// Per-element weights of the goal norm.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GoalWeights {
    /// Weight of dx^2.
    pub x: f64,
    /// Weight of dy^2.
    pub y: f64,
    /// Weight of the heading error |(cos, sin) - (cos_G, sin_G)|^2 = 2 (1 - cos dpsi).
    /// Set 0 for position-only goals.
    pub heading: f64,
}

impl Default for GoalWeights {
    /// The C2C values: 1.5, 1.5, 1.0.
    fn default() -> Self {
        Self {
            x: 1.5,
            y: 1.5,
            heading: 1.0,
        }
    }
}

/// Hyperparameters of [`PathCost`], loadable from TOML (`[cost]` section).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PathCostParams {
    /// lambda_obs: weight of the costmap cost (cell costs are in [0, 1]).
    pub obstacle_weight: f64,
    /// C_collision: obstacle cost of every stage after the first collision.
    pub collision_cost: f64,
    /// lambda_goal: weight of the goal cost.
    pub goal_weight: f64,
    /// Per-element weights of the goal norm.
    pub goal_weights: GoalWeights,
    /// lambda_phi: weight of the terminal cost min_t C_goal.
    pub terminal_weight: f64,
    /// Position tolerance (m) of "reached the goal" (stops accumulation).
    pub goal_tolerance: f64,
    /// Heading tolerance (deg) of "reached"; negative = heading ignored.
    pub heading_tolerance_deg: f64,
    /// Also score state 0 (the current pose). Off by default: every candidate shares it.
    pub include_initial: bool,
}

impl Default for PathCostParams {
    fn default() -> Self {
        Self {
            obstacle_weight: 100.0,
            collision_cost: 1000.0,
            goal_weight: 1.0,
            goal_weights: GoalWeights::default(),
            terminal_weight: 20.0,
            goal_tolerance: 0.4,
            heading_tolerance_deg: -1.0,
            include_initial: false,
        }
    }
}

impl PathCostParams {
    /// Check every field is finite and non-negative (tolerances may be negative = off).
    pub fn validate(&self) -> Result<()> {
        let fields = [
            ("cost.obstacle_weight", self.obstacle_weight),
            ("cost.collision_cost", self.collision_cost),
            ("cost.goal_weight", self.goal_weight),
            ("cost.goal_weights.x", self.goal_weights.x),
            ("cost.goal_weights.y", self.goal_weights.y),
            ("cost.goal_weights.heading", self.goal_weights.heading),
            ("cost.terminal_weight", self.terminal_weight),
        ];
        // Bounded like every cost term's weight, so the f32 rollout costs stay finite.
        let max = crate::cost::terms::MAX_WEIGHT;
        for (name, v) in fields {
            if !(v.is_finite() && (0.0..=max).contains(&v)) {
                return Err(Error::config(
                    name,
                    format!("must be finite, >= 0 and <= {max:e} (got {v})"),
                ));
            }
        }
        if !(self.goal_tolerance.is_finite() && self.goal_tolerance <= 1000.0) {
            return Err(Error::config(
                "cost.goal_tolerance",
                format!(
                    "must be finite and at most 1000 m (negative = off), got {}",
                    self.goal_tolerance
                ),
            ));
        }
        if !(self.heading_tolerance_deg.is_finite() && self.heading_tolerance_deg <= 180.0) {
            return Err(Error::config(
                "cost.heading_tolerance_deg",
                format!(
                    "must be finite and at most 180 (negative = off), got {}",
                    self.heading_tolerance_deg
                ),
            ));
        }
        Ok(())
    }
}

/// The weighted goal norm ||x - x_G||_W and the "reached" test.
#[derive(Debug, Clone, Copy)]
pub struct GoalCost {
    gx: f32,
    gy: f32,
    gc: f32,
    gs: f32,
    wx: f32,
    wy: f32,
    wh: f32,
    tol2: f32,
    /// cos of the heading tolerance; -2 disables the heading test.
    cos_tol: f32,
}

impl GoalCost {
    /// Goal `goal` (x, y, heading) with `params`' weights and tolerances. Errors on a
    /// non-finite goal.
    pub fn new(goal: &State, params: &PathCostParams) -> Result<Self> {
        if goal.iter().any(|v| !v.is_finite()) {
            return Err(Error::Input(format!("goal {goal:?} is not finite")));
        }
        let w = params.goal_weights;
        let tol = params.goal_tolerance.max(0.0);
        Ok(Self {
            gx: goal[0] as f32,
            gy: goal[1] as f32,
            gc: goal[2].cos() as f32,
            gs: goal[2].sin() as f32,
            wx: w.x as f32,
            wy: w.y as f32,
            wh: w.heading as f32,
            tol2: (tol * tol) as f32,
            cos_tol: if params.heading_tolerance_deg < 0.0 {
                -2.0
            } else {
                params.heading_tolerance_deg.to_radians().cos() as f32
            },
        })
    }

    /// [`GoalCost::eval`] with the position part measured as `dist` (m) instead of the
    /// straight line (`wx dist^2`; the weights must have `wx == wy`, which the `goal` term's
    /// `route` option checks); the reached test is still the straight-line one.
    #[inline]
    pub fn eval_at_distance(&self, dist: f32, x: f32, y: f32, c: f32, s: f32) -> (f32, bool) {
        let (_, reached) = self.eval(x, y, c, s);
        let dc = c - self.gc;
        let ds = s - self.gs;
        let e = self.wx * dist * dist + self.wh * (dc * dc + ds * ds);
        (e.sqrt(), reached)
    }

    /// Goal cost of one state and whether it counts as reached.
    #[inline(always)]
    pub fn eval(&self, x: f32, y: f32, c: f32, s: f32) -> (f32, bool) {
        let dx = x - self.gx;
        let dy = y - self.gy;
        let dc = c - self.gc;
        let ds = s - self.gs;
        let e = self.wx * dx * dx + self.wy * dy * dy + self.wh * (dc * dc + ds * ds);
        let d2 = dx * dx + dy * dy;
        let cos_err = c * self.gc + s * self.gs;
        // `&`, not `&&`: no branch, so lane loops vectorise.
        (e.sqrt(), (d2 <= self.tol2) & (cos_err >= self.cos_tol))
    }
}

impl Cost for GoalCost {
    /// Sum of goal costs over states 1..=T (no stopping, no terminal term).
    fn evaluate(&self, t: &TrajView<'_>) -> Eval {
        let mut cost = 0.0;
        for k in 1..t.len() {
            cost += self.eval(t.x[k], t.y[k], t.cos[k], t.sin[k]).0;
        }
        Eval {
            cost,
            collided: false,
        }
    }
}

/// The paper's J over a costmap and a goal. Cheap to build (no allocation): controllers get one
/// per problem.
#[derive(Debug, Clone, Copy)]
pub struct PathCost<'a> {
    costmap: &'a Costmap,
    goal: GoalCost,
    w_obs: f32,
    c_coll: f32,
    w_goal: f32,
    w_term: f32,
    start: usize,
}

impl<'a> PathCost<'a> {
    /// J for reaching `goal` on `costmap`. Errors on a non-finite goal or invalid params.
    pub fn new(costmap: &'a Costmap, goal: &State, params: &PathCostParams) -> Result<Self> {
        params.validate()?;
        Ok(Self {
            costmap,
            goal: GoalCost::new(goal, params)?,
            w_obs: params.obstacle_weight as f32,
            c_coll: params.collision_cost as f32,
            w_goal: params.goal_weight as f32,
            w_term: params.terminal_weight as f32,
            start: usize::from(!params.include_initial),
        })
    }

    /// The goal term.
    pub fn goal(&self) -> &GoalCost {
        &self.goal
    }
}

/// The f32 constants of J, for SIMD kernels that follow [`PathCost::lanes_state`] exactly
/// (see `control::fast`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PathConsts {
    /// Goal x, y, cos and sin of the goal heading.
    pub goal: [f32; 4],
    /// Goal-norm weights of dx^2, dy^2 and the heading term.
    pub goal_w: [f32; 3],
    /// Squared position tolerance of "reached".
    pub tol2: f32,
    /// cos of the heading tolerance (-2: heading ignored).
    pub cos_tol: f32,
    /// lambda_obs.
    pub w_obs: f32,
    /// C_collision.
    pub c_coll: f32,
    /// lambda_goal.
    pub w_goal: f32,
    /// lambda_phi.
    pub w_term: f32,
    /// First scored state (0 with `include_initial`).
    pub start: usize,
}

impl<'a> PathCost<'a> {
    /// The costmap J reads.
    pub fn costmap(&self) -> &'a Costmap {
        self.costmap
    }

    /// J's constants ([`PathConsts`]).
    pub fn consts(&self) -> PathConsts {
        let g = &self.goal;
        PathConsts {
            goal: [g.gx, g.gy, g.gc, g.gs],
            goal_w: [g.wx, g.wy, g.wh],
            tol2: g.tol2,
            cos_tol: g.cos_tol,
            w_obs: self.w_obs,
            c_coll: self.c_coll,
            w_goal: self.w_goal,
            w_term: self.w_term,
            start: self.start,
        }
    }
}

/// Lanes of [`PathLanes`] by default: two AVX2 registers per lane array.
pub const PATH_LANES: usize = crate::simd::LANES;

/// The running state of J over `N` ([`PATH_LANES`] unless a kernel picks another width)
/// trajectories scored in lock-step, one state at a time ([`PathCost::lanes_state`]); each
/// lane follows exactly the operations of [`PathCost::evaluate`], so results are
/// bit-identical to it. Flags are f32 (1 or 0) so that the lane loops vectorise with plain
/// compares and blends.
#[derive(Debug, Clone, Copy)]
pub struct PathLanes<const N: usize = PATH_LANES> {
    j: [f32; N],
    min_goal: [f32; N],
    cost: [f32; N],
    active: [f32; N],
    collided: [f32; N],
}

impl<const N: usize> Default for PathLanes<N> {
    fn default() -> Self {
        Self {
            j: [0.0; N],
            min_goal: [f32::INFINITY; N],
            cost: [0.0; N],
            active: [1.0; N],
            collided: [0.0; N],
        }
    }
}

impl<const N: usize> PathLanes<N> {
    /// Whether every lane has stopped (reached the goal or collided).
    #[inline(always)]
    pub fn all_done(&self) -> bool {
        self.active.iter().sum::<f32>() == 0.0
    }
}

impl PathCost<'_> {
    /// First scored state index (0 with `include_initial`, else 1).
    #[inline]
    pub fn start(&self) -> usize {
        self.start
    }

    /// Score one state of each lane: `later` is the number of states after it in the
    /// trajectory (`T - k` for state k of T + 1). Call for states `start()..=T` in order.
    /// `HW`: use the AVX2 hardware gather for the costmap ([`crate::simd::gather_f32`]); only
    /// inside code compiled with AVX2. `L` lanes: [`PATH_LANES`] for the AVX2 kernels, fewer
    /// where a narrower baseline would spill 16-lane arrays out of its registers.
    #[inline(always)]
    #[allow(clippy::needless_range_loop)] // lane loops index several arrays in lock-step
    pub fn lanes_state<const HW: bool, const L: usize>(
        &self,
        acc: &mut PathLanes<L>,
        later: f32,
        x: &[f32; L],
        y: &[f32; L],
        c: &[f32; L],
        s: &[f32; L],
    ) {
        // The cell of Costmap::index_of read from the padded map (Costmap::padded_index): a
        // clamp to its border instead of a bounds test and an outside-cost select.
        let cells = self.costmap.padded_cells();
        let mut g = [0.0f32; L];
        let mut reached = [0.0f32; L];
        let mut idx = [0u32; L];
        for l in 0..L {
            let (gl, rl) = self.goal.eval(x[l], y[l], c[l], s[l]);
            g[l] = gl;
            reached[l] = if rl { 1.0 } else { 0.0 };
            idx[l] = self.costmap.padded_index(x[l], y[l]);
        }
        let mut obs = [0.0f32; L];
        // SAFETY: padded_index is < cells.len() = (w + 2) (h + 2) <= i32::MAX (check_size); HW
        // only inside AVX2 code (the caller's contract).
        unsafe { crate::simd::gather_f32::<HW, L>(cells, &idx, &mut obs) };
        // Selects as bit masks (all ones or zero), which vectorise on every baseline; the
        // values are exactly those of the branches.
        use crate::simd::{lane_mask as mask, lane_pick as pick};
        for l in 0..L {
            let obs = obs[l];
            let g = g[l];
            let a = mask(acc.active[l] != 0.0);
            let r = mask(reached[l] != 0.0);
            let jn = acc.j[l] + (self.w_obs * obs + self.w_goal * g);
            let mg = acc.min_goal[l].min(g);
            let coll = !r & mask(obs >= 1.0);
            // As evaluate: j += later * (w_obs * c_coll + w_goal * g).
            let jc = jn + later * (self.w_obs * self.c_coll + self.w_goal * g);
            let jf = pick(coll, jc, jn);
            let stop = r | coll;
            acc.cost[l] = pick(a & stop, jf + self.w_term * mg, acc.cost[l]);
            acc.j[l] = pick(a, jf, acc.j[l]);
            acc.min_goal[l] = pick(a, mg, acc.min_goal[l]);
            acc.collided[l] = pick(a & coll, 1.0, acc.collided[l]);
            acc.active[l] = pick(a & !stop, 1.0, 0.0);
        }
    }

    /// The costs of the first `out.len()` lanes after their last state.
    #[inline(always)]
    pub fn lanes_finish<const L: usize>(&self, acc: &PathLanes<L>, out: &mut [Eval]) {
        for (l, e) in out.iter_mut().enumerate().take(L) {
            let cost = if acc.active[l] != 0.0 {
                let mg = acc.min_goal[l];
                let term = if mg.is_finite() { mg } else { 0.0 };
                acc.j[l] + self.w_term * term
            } else {
                acc.cost[l]
            };
            *e = Eval {
                cost,
                collided: acc.collided[l] != 0.0,
            };
        }
    }
}

/// States per chunk: the goal terms of a chunk are computed in one vectorisable pass, then
/// scanned for the collision / goal rules.
const CHUNK: usize = 16;

impl Cost for PathCost<'_> {
    fn lanes(&self) -> Option<PathCost<'_>> {
        Some(*self)
    }

    #[inline]
    fn evaluate(&self, t: &TrajView<'_>) -> Eval {
        let n = t.len();
        let mut j = 0.0f32;
        let mut min_goal = f32::INFINITY;
        let mut k = self.start.min(n);
        let mut g = [0.0f32; CHUNK];
        let mut reached = [false; CHUNK];
        while k < n {
            let m = CHUNK.min(n - k);
            let x = &t.x[k..k + m];
            let y = &t.y[k..k + m];
            let c = &t.cos[k..k + m];
            let s = &t.sin[k..k + m];
            for i in 0..m {
                let (gi, ri) = self.goal.eval(x[i], y[i], c[i], s[i]);
                g[i] = gi;
                reached[i] = ri;
            }
            for i in 0..m {
                let obs = self.costmap.cost_at(x[i], y[i]);
                j += self.w_obs * obs + self.w_goal * g[i];
                min_goal = min_goal.min(g[i]);
                if reached[i] {
                    return Eval {
                        cost: j + self.w_term * min_goal,
                        collided: false,
                    };
                }
                if obs >= 1.0 {
                    // Every later stage pays C_collision and the frozen goal cost.
                    let later = (n - (k + i + 1)) as f32;
                    j += later * (self.w_obs * self.c_coll + self.w_goal * g[i]);
                    return Eval {
                        cost: j + self.w_term * min_goal,
                        collided: true,
                    };
                }
            }
            k += m;
        }
        let term = if min_goal.is_finite() { min_goal } else { 0.0 };
        Eval {
            cost: j + self.w_term * term,
            collided: false,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::{Circle, InflationParams};

    #[test]
    fn weights_that_overflow_f32_are_refused() {
        for edit in [
            (|p: &mut PathCostParams| p.obstacle_weight = 1e38) as fn(&mut PathCostParams),
            |p| p.goal_weight = 1e38,
            |p| p.terminal_weight = 1e300,
            |p| p.goal_weights.heading = 1e20,
        ] {
            let mut p = PathCostParams::default();
            edit(&mut p);
            let e = p.validate().unwrap_err().to_string();
            assert!(e.contains("cost.") && e.contains("1e12"), "{e}");
        }
        PathCostParams::default().validate().unwrap();
    }

    fn view<'a>(
        x: &'a [f32],
        y: &'a [f32],
        th: &'a [f32],
        c: &'a [f32],
        s: &'a [f32],
    ) -> TrajView<'a> {
        TrajView::states(x, y, th, c, s)
    }

    type Soa = (Vec<f32>, Vec<f32>, Vec<f32>, Vec<f32>, Vec<f32>);

    fn straight(n: usize, y0: f32) -> Soa {
        let x: Vec<f32> = (0..n).map(|k| k as f32 * 0.2).collect();
        (x, vec![y0; n], vec![0.0; n], vec![1.0; n], vec![0.0; n])
    }

    #[test]
    fn collision_freezes_goal_and_pays_penalty() {
        let cm = Costmap::from_circles(
            &[Circle {
                x: 1.0,
                y: 0.0,
                r: 0.1,
            }],
            -1.0,
            -2.0,
            0.05,
            100,
            80,
            &InflationParams::default(),
        )
        .unwrap();
        let p = PathCostParams::default();
        let cost = PathCost::new(&cm, &[3.0, 0.0, 0.0], &p).unwrap();
        let (x, y, th, c, s) = straight(16, 0.0);
        let e = cost.evaluate(&view(&x, &y, &th, &c, &s));
        assert!(e.collided);
        // Hand computation: states 1.. until the first collision at x >= 1 - 0.3.
        let g = cost.goal;
        let mut j = 0.0;
        let mut mg = f32::INFINITY;
        let mut k = 1;
        loop {
            let o = cm.cost_at(x[k], 0.0);
            let gk = g.eval(x[k], 0.0, 1.0, 0.0).0;
            j += 100.0 * o + gk;
            mg = mg.min(gk);
            k += 1;
            if o >= 1.0 {
                j += (16 - k) as f32 * (100.0 * 1000.0 + gk);
                break;
            }
        }
        assert!((e.cost - (j + 20.0 * mg)).abs() < 1e-2 * j.abs().max(1.0));
        // A free parallel path is cheaper.
        let (x2, y2, ..) = straight(16, 1.5);
        let free = cost.evaluate(&view(&x2, &y2, &th, &c, &s));
        assert!(!free.collided && free.cost < e.cost);
    }

    #[test]
    fn stops_at_goal() {
        let cm = Costmap::empty(-5.0, -5.0, 0.1, 100, 100).unwrap();
        let p = PathCostParams::default();
        let cost = PathCost::new(&cm, &[1.0, 0.0, 0.0], &p).unwrap();
        let (x, y, th, c, s) = straight(16, 0.0);
        let e = cost.evaluate(&view(&x, &y, &th, &c, &s));
        // States 1..=3 are scored (x = 0.2, 0.4, 0.6 reaches within 0.4 m of x = 1).
        let expect = 1.5f32.sqrt() * (0.8 + 0.6 + 0.4) + 20.0 * 1.5f32.sqrt() * 0.4;
        assert!((e.cost - expect).abs() < 1e-4, "{} vs {expect}", e.cost);
        assert!(PathCost::new(&cm, &[f64::NAN, 0.0, 0.0], &p).is_err());
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(64))]

        #[test]
        fn finite_nonnegative_and_flags_collisions(
            pts in proptest::collection::vec((-6.0f32..6.0, -6.0f32..6.0, -7.0f32..7.0), 2..30),
            gx in -3.0f64..3.0,
            gy in -3.0f64..3.0,
        ) {
            let cm = Costmap::from_circles(
                &[Circle { x: 1.0, y: 1.0, r: 0.8 }],
                -4.0,
                -4.0,
                0.1,
                80,
                80,
                &InflationParams::default(),
            )
            .unwrap();
            let p = PathCostParams::default();
            let cost = PathCost::new(&cm, &[gx, gy, 0.3], &p).unwrap();
            let x: Vec<f32> = pts.iter().map(|p| p.0).collect();
            let y: Vec<f32> = pts.iter().map(|p| p.1).collect();
            let th: Vec<f32> = pts.iter().map(|p| p.2).collect();
            let c: Vec<f32> = th.iter().map(|t| t.cos()).collect();
            let s: Vec<f32> = th.iter().map(|t| t.sin()).collect();
            let e = cost.evaluate(&view(&x, &y, &th, &c, &s));
            proptest::prop_assert!(e.cost.is_finite() && e.cost >= 0.0);
            // Reference scan of the rules.
            let mut collided = false;
            for k in 1..x.len() {
                if cost.goal().eval(x[k], y[k], c[k], s[k]).1 {
                    break;
                }
                if cm.collides(x[k], y[k]) {
                    collided = true;
                    break;
                }
            }
            proptest::prop_assert_eq!(e.collided, collided);
        }
    }
}
