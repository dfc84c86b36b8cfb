//! World geometry and the local costmap the controllers score states against.
//!
//! Obstacles come as [`Circle`]s or as an [`OccupancyGrid`]; both are turned into a signed
//! distance field on a regular grid, and the distance is mapped to a cost in `[0, 1]` by an
//! inflation rule ([`InflationParams`]). A [`Costmap`] lookup is O(1): one bounds test and one
//! load. Cost 1.0 means "the robot footprint (a disc of `robot_radius`) touches an obstacle",
//! i.e. a collision. What a lookup off the map returns is an explicit [`OutsidePolicy`].
//!
//! A user's world loads from a file with [`World::load`]: a CSV of circles or a ROS
//! `map_server` map (YAML + PGM) as a [`GridMap`]. [`OccupancyGrid::rect_hits`] tests a car's
//! rectangle ([`RectFootprint`]) against a grid exactly.

mod collision;
mod file;
mod route;

pub use collision::RectFootprint;
pub use file::{
    load_circles_csv, load_map_yaml, parse_circles_csv, GridMap, MapMode, MapOptions, World,
    MAX_CIRCLES, MAX_MAP_CELLS, MAX_WINDOW_CELLS,
};
pub use route::RouteField;

use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};

/// What a [`Costmap`] lookup returns for points off the map (and for NaN coordinates).
///
/// The default, [`OutsidePolicy::Lethal`], matches [`InflationParams::default`]
/// (`outside_cost = 1.0`): a rollout that leaves the map collides. A rolling local window
/// whose surroundings are simply unseen wants [`OutsidePolicy::Free`] instead (the simulator's
/// default, see `SimParams`). In TOML / JSON: `"lethal"`, `"free"` or `{ cost = 0.5 }`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OutsidePolicy {
    /// Off-map points collide (cost 1): unknown space is an obstacle.
    #[default]
    Lethal,
    /// Off-map points are free (cost 0).
    Free,
    /// Off-map points cost this value, in `[0, 1]` (1 collides, as [`OutsidePolicy::Lethal`]).
    Cost(f32),
}

impl OutsidePolicy {
    /// The policy of an `outside_cost` value: 1 is [`OutsidePolicy::Lethal`], 0
    /// [`OutsidePolicy::Free`], anything else [`OutsidePolicy::Cost`].
    pub fn from_cost(cost: f64) -> Self {
        if cost == 1.0 {
            Self::Lethal
        } else if cost == 0.0 {
            Self::Free
        } else {
            Self::Cost(cost as f32)
        }
    }

    /// The cost an off-map lookup returns.
    pub fn cost(&self) -> f32 {
        match *self {
            Self::Lethal => 1.0,
            Self::Free => 0.0,
            Self::Cost(c) => c,
        }
    }

    /// Whether off-map space collides (cost 1).
    pub fn is_lethal(&self) -> bool {
        self.cost() >= 1.0
    }

    /// Error unless a [`OutsidePolicy::Cost`] lies in `[0, 1]`.
    pub fn validate(&self) -> Result<()> {
        let c = self.cost();
        if !(0.0..=1.0).contains(&c) {
            return Err(Error::config(
                "outside",
                format!("outside cost must lie in [0, 1], got {c}"),
            ));
        }
        Ok(())
    }
}

/// A circular obstacle (centre and radius in metres).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Circle {
    /// Centre x (m).
    pub x: f64,
    /// Centre y (m).
    pub y: f64,
    /// Radius (m).
    pub r: f64,
}

/// A boolean occupancy grid (row-major, row = y index), e.g. a thresholded Nav2 costmap or a
/// BARN map.
#[derive(Debug, Clone, PartialEq)]
pub struct OccupancyGrid {
    /// World x of the lower-left corner of cell (0, 0) (m).
    pub origin_x: f64,
    /// World y of the lower-left corner of cell (0, 0) (m).
    pub origin_y: f64,
    /// Cell size (m).
    pub resolution: f64,
    /// Number of columns.
    pub width: usize,
    /// Number of rows.
    pub height: usize,
    /// `occupied[j * width + i]` for column i, row j.
    pub occupied: Vec<bool>,
}

impl OccupancyGrid {
    /// An all-free grid.
    pub fn free(
        origin_x: f64,
        origin_y: f64,
        resolution: f64,
        width: usize,
        height: usize,
    ) -> Self {
        Self {
            origin_x,
            origin_y,
            resolution,
            width,
            height,
            occupied: vec![false; width * height],
        }
    }

    /// Rasterise circles into a grid (cells whose centre lies inside a circle are occupied).
    pub fn from_circles(
        circles: &[Circle],
        origin_x: f64,
        origin_y: f64,
        resolution: f64,
        width: usize,
        height: usize,
    ) -> Self {
        let mut g = Self::free(origin_x, origin_y, resolution, width, height);
        for j in 0..height {
            for i in 0..width {
                let (x, y) = g.center(i, j);
                g.occupied[j * width + i] = circles.iter().any(|c| (x - c.x).hypot(y - c.y) <= c.r);
            }
        }
        g
    }

    /// From Nav2 / ROS `OccupancyGrid` values (row-major, 0..100, -1 unknown): cells with a value
    /// above `threshold` are occupied; unknown cells are occupied if `unknown_occupied` (the
    /// released CU-MPPI code maps unknown to 100).
    #[allow(clippy::too_many_arguments)]
    pub fn from_values(
        values: &[i8],
        threshold: i8,
        unknown_occupied: bool,
        origin_x: f64,
        origin_y: f64,
        resolution: f64,
        width: usize,
        height: usize,
    ) -> Result<Self> {
        if values.len() != width * height {
            return Err(Error::Input(format!(
                "{} costmap values for a {width} x {height} grid",
                values.len()
            )));
        }
        let g = Self {
            origin_x,
            origin_y,
            resolution,
            width,
            height,
            occupied: values
                .iter()
                .map(|&v| {
                    if v < 0 {
                        unknown_occupied
                    } else {
                        v > threshold
                    }
                })
                .collect(),
        };
        g.validate()?;
        Ok(g)
    }

    /// World coordinates of the centre of cell (i, j).
    pub fn center(&self, i: usize, j: usize) -> (f64, f64) {
        (
            self.origin_x + (i as f64 + 0.5) * self.resolution,
            self.origin_y + (j as f64 + 0.5) * self.resolution,
        )
    }

    fn validate(&self) -> Result<()> {
        if self.width == 0 || self.height == 0 {
            return Err(Error::Input("occupancy grid has no cells".into()));
        }
        check_size("occupancy grid", self.width, self.height)?;
        if self.occupied.len() != self.width * self.height {
            return Err(Error::Input(format!(
                "occupancy grid holds {} cells, expected {} x {}",
                self.occupied.len(),
                self.width,
                self.height
            )));
        }
        check_frame(self.origin_x, self.origin_y, self.resolution)
    }
}

fn check_frame(ox: f64, oy: f64, res: f64) -> Result<()> {
    if !(ox.is_finite() && oy.is_finite()) {
        return Err(Error::Input("costmap origin must be finite".into()));
    }
    if !(res.is_finite() && res > 0.0) {
        return Err(Error::Input(
            "costmap resolution must be positive and finite".into(),
        ));
    }
    Ok(())
}

/// How signed distance maps to cost (Nav2-style inflation, normalised to `[0, 1]`).
///
/// `d <= robot_radius` is a collision (cost 1); `robot_radius < d <= inflation_radius` costs
/// `max_inflated * exp(-cost_scaling * (d - robot_radius))`; farther is free (0).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct InflationParams {
    /// Radius of the disc footprint (m); states closer than this to an obstacle collide.
    pub robot_radius: f64,
    /// Distance (m) from an obstacle beyond which the cost is zero.
    pub inflation_radius: f64,
    /// Exponential decay rate of the inflated cost (1/m).
    pub cost_scaling: f64,
    /// Cost just outside the footprint radius (< 1 so it never reads as a collision).
    pub max_inflated: f64,
    /// Cost of states outside the map: 1.0 treats unknown space as lethal, 0.0 as free (see
    /// [`OutsidePolicy`]; [`Costmap::with_outside`] overrides it on a built map).
    pub outside_cost: f64,
}

impl Default for InflationParams {
    /// Nav2 values of the released CU-MPPI setup: robot radius 0.2 m, inflation 0.3 m, scaling 2.
    fn default() -> Self {
        Self {
            robot_radius: 0.2,
            inflation_radius: 0.3,
            cost_scaling: 2.0,
            max_inflated: 0.99,
            outside_cost: 1.0,
        }
    }
}

impl InflationParams {
    /// The [`OutsidePolicy`] that `outside_cost` stands for.
    pub fn outside_policy(&self) -> OutsidePolicy {
        OutsidePolicy::from_cost(self.outside_cost)
    }

    /// Cost of a state at signed distance `d` (m) from the nearest obstacle.
    pub fn cost(&self, d: f64) -> f32 {
        if d <= self.robot_radius {
            1.0
        } else if d <= self.inflation_radius {
            (self.max_inflated * (-self.cost_scaling * (d - self.robot_radius)).exp()) as f32
        } else {
            0.0
        }
    }

    fn validate(&self) -> Result<()> {
        let ok = |v: f64| v.is_finite() && v >= 0.0;
        if !(ok(self.robot_radius)
            && ok(self.inflation_radius)
            && ok(self.cost_scaling)
            && (0.0..1.0).contains(&self.max_inflated)
            && (0.0..=1.0).contains(&self.outside_cost))
        {
            return Err(Error::config(
                "inflation",
                "radii and scaling must be finite and >= 0, max_inflated in [0, 1), outside_cost in [0, 1]",
            ));
        }
        Ok(())
    }
}

/// The largest side of a costmap or occupancy grid in cells: below 2^24, every shifted
/// coordinate bound (`side + 1`) is an exact f32, which the clamped lookups of
/// [`Costmap::padded_cells`] rely on.
pub const MAX_SIDE: usize = (1 << 24) - 1;

/// Error unless a `width x height` grid (`what`) fits the lookups: each side at most
/// [`MAX_SIDE`], and the cells with a one-cell border at most `i32::MAX` (the SIMD gathers'
/// indices).
fn check_size(what: &str, width: usize, height: usize) -> Result<()> {
    let padded = (width as u64 + 2) * (height as u64 + 2);
    if width > MAX_SIDE || height > MAX_SIDE || padded > i32::MAX as u64 {
        return Err(Error::Input(format!(
            "{what} of {width} x {height} cells is too large: at most {MAX_SIDE} cells a side \
             and 2^31 - 1 cells with a one-cell border"
        )));
    }
    Ok(())
}

/// `v` clamped to `[0, top]` (NaN to 0: both comparisons are false for NaN, and each
/// compiles to one min / max instruction) and truncated. With the clamp first the cast needs no
/// saturation check, whose NaN test and conditional moves per coordinate kept lane loops scalar
/// at the SSE2 baseline. `top` must be below 2^31.
#[inline(always)]
fn clamp_trunc(v: f32, top: f32) -> i32 {
    let v = if v > 0.0 { v } else { 0.0 };
    let v = if v < top { v } else { top };
    // SAFETY: v is finite and within [0, top], top < 2^31, so its truncation fits an i32.
    unsafe { v.to_int_unchecked::<i32>() }
}

/// `cost` (`width x height`, row-major) inside a one-cell border of `outside`.
fn pad_cells(cost: &[f32], width: usize, height: usize, outside: f32) -> Vec<f32> {
    let pw = width + 2;
    let mut padded = vec![outside; pw * (height + 2)];
    if width > 0 {
        for (row, out) in cost
            .chunks_exact(width)
            .zip(padded.chunks_exact_mut(pw).skip(1))
        {
            out[1..=width].copy_from_slice(row);
        }
    }
    padded
}

/// A local costmap: per-cell cost in `[0, 1]` (1 = collision), O(1) lookups in f32.
#[derive(Debug, Clone, PartialEq)]
pub struct Costmap {
    origin_x: f32,
    origin_y: f32,
    inv_res: f32,
    resolution: f64,
    width: usize,
    height: usize,
    /// `1 - origin / resolution`, see [`Costmap::cost_at`].
    off_x: f32,
    off_y: f32,
    /// `outside_policy.cost()`, cached for the lookup.
    outside: f32,
    outside_policy: OutsidePolicy,
    cost: Vec<f32>,
    /// `cost` inside a one-cell border of the outside cost, see [`Costmap::padded_cells`].
    padded: Vec<f32>,
    /// Signed distance per cell (m), kept for inspection and plotting.
    sdf: Vec<f32>,
}

impl Costmap {
    /// Build from circles: the signed distance of each cell centre is exact
    /// (`min_i |p - c_i| - r_i`, negative inside an obstacle).
    #[allow(clippy::too_many_arguments)]
    pub fn from_circles(
        circles: &[Circle],
        origin_x: f64,
        origin_y: f64,
        resolution: f64,
        width: usize,
        height: usize,
        inflation: &InflationParams,
    ) -> Result<Self> {
        check_frame(origin_x, origin_y, resolution)?;
        inflation.validate()?;
        if width == 0 || height == 0 {
            return Err(Error::Input("costmap has no cells".into()));
        }
        check_size("costmap", width, height)?;
        if circles
            .iter()
            .any(|c| !(c.x.is_finite() && c.y.is_finite() && c.r.is_finite() && c.r >= 0.0))
        {
            return Err(Error::Input(
                "circle with non-finite centre or radius".into(),
            ));
        }
        let mut sdf = vec![f32::INFINITY; width * height];
        for j in 0..height {
            let y = origin_y + (j as f64 + 0.5) * resolution;
            for i in 0..width {
                let x = origin_x + (i as f64 + 0.5) * resolution;
                let d = circles
                    .iter()
                    .map(|c| (x - c.x).hypot(y - c.y) - c.r)
                    .fold(f64::INFINITY, f64::min);
                sdf[j * width + i] = d as f32;
            }
        }
        Ok(Self::from_sdf(
            sdf, origin_x, origin_y, resolution, width, height, inflation,
        ))
    }

    /// Build from an occupancy grid through an exact Euclidean distance transform
    /// (Felzenszwalb–Huttenlocher), signed: inside obstacles the distance to free space is
    /// negated. Distances are between cell centres.
    pub fn from_occupancy(grid: &OccupancyGrid, inflation: &InflationParams) -> Result<Self> {
        grid.validate()?;
        inflation.validate()?;
        let (w, h) = (grid.width, grid.height);
        let outside = edt(&grid.occupied, w, h); // distance to nearest occupied cell
        let free: Vec<bool> = grid.occupied.iter().map(|o| !o).collect();
        let inside = edt(&free, w, h); // distance to nearest free cell
        let res = grid.resolution;
        let sdf: Vec<f32> = grid
            .occupied
            .iter()
            .zip(outside.iter().zip(&inside))
            .map(|(&occ, (&o, &i))| {
                if occ {
                    // The obstacle boundary is half a cell from a cell centre next to free space.
                    (-(i.sqrt() - 0.5) * res) as f32
                } else {
                    ((o.sqrt() - 0.5) * res) as f32
                }
            })
            .collect();
        Ok(Self::from_sdf(
            sdf,
            grid.origin_x,
            grid.origin_y,
            res,
            w,
            h,
            inflation,
        ))
    }

    fn from_sdf(
        sdf: Vec<f32>,
        origin_x: f64,
        origin_y: f64,
        resolution: f64,
        width: usize,
        height: usize,
        inflation: &InflationParams,
    ) -> Self {
        let cost: Vec<f32> = sdf.iter().map(|&d| inflation.cost(d as f64)).collect();
        let outside = inflation.outside_cost as f32;
        let padded = pad_cells(&cost, width, height, outside);
        Self {
            origin_x: origin_x as f32,
            origin_y: origin_y as f32,
            inv_res: (1.0 / resolution) as f32,
            resolution,
            width,
            height,
            off_x: (1.0 - origin_x / resolution) as f32,
            off_y: (1.0 - origin_y / resolution) as f32,
            outside,
            outside_policy: inflation.outside_policy(),
            cost,
            padded,
            sdf,
        }
    }

    /// An obstacle-free costmap of the given extent (everything inside costs 0).
    pub fn empty(
        origin_x: f64,
        origin_y: f64,
        resolution: f64,
        width: usize,
        height: usize,
    ) -> Result<Self> {
        Self::from_circles(
            &[],
            origin_x,
            origin_y,
            resolution,
            width,
            height,
            &InflationParams::default(),
        )
    }

    /// The same map with off-map lookups answering per `policy` instead of the inflation's
    /// `outside_cost`. Errors on a [`OutsidePolicy::Cost`] outside `[0, 1]`.
    pub fn with_outside(mut self, policy: OutsidePolicy) -> Result<Self> {
        policy.validate()?;
        self.outside = policy.cost();
        self.outside_policy = policy;
        self.repad();
        Ok(self)
    }

    /// What off-map lookups return.
    pub fn outside(&self) -> OutsidePolicy {
        self.outside_policy
    }

    /// Cell index of world point `(x, y)` (`u32::MAX` off the map). Branch-free, so loops
    /// over many points vectorise; pair with [`Costmap::cost_of`].
    #[inline(always)]
    pub fn index_of(&self, x: f32, y: f32) -> u32 {
        /// The largest f32 below 2^31: every clamped coordinate fits an i32.
        const TOP: f32 = 2_147_483_520.0;
        // Shifted by one cell so that truncation toward zero acts as floor for every in-map
        // point, and clamped to [0, TOP] first (`clamp_trunc`). A clamped point was off the
        // map before and stays off it (0 - 1 and TOP - 1 are out of range): same indices.
        let ix = (clamp_trunc(x * self.inv_res + self.off_x, TOP) - 1) as u32;
        let iy = (clamp_trunc(y * self.inv_res + self.off_y, TOP) - 1) as u32;
        let w = self.width as u32;
        let inside = (ix < w) & (iy < self.height as u32);
        let m = (inside as u32).wrapping_neg();
        (iy.wrapping_mul(w).wrapping_add(ix) & m) | !m
    }

    /// Index into [`Costmap::padded_cells`] of world point `(x, y)`: the shifted coordinate
    /// of [`Costmap::index_of`] clamped to the border (`[0, width + 1]`, NaN to 0), so
    /// `padded_cells()[padded_index(x, y)]` is exactly [`Costmap::cost_at`]. Branch-free and
    /// with no bounds test, for lane loops.
    #[inline(always)]
    pub fn padded_index(&self, x: f32, y: f32) -> u32 {
        // Exact f32 bounds: sides are at most MAX_SIDE < 2^24 (check_size).
        let px = clamp_trunc(x * self.inv_res + self.off_x, self.width as f32 + 1.0);
        let py = clamp_trunc(y * self.inv_res + self.off_y, self.height as f32 + 1.0);
        py as u32 * (self.width as u32 + 2) + px as u32
    }

    /// The constants of [`Costmap::index_of`]: `(1 / resolution, x offset, y offset, width,
    /// height)`, for SIMD kernels that compute the same index (`ix = (x * inv_res + off_x) as
    /// i32 - 1`, unfused multiply then add; in the map when `ix < width` and `iy < height`).
    pub fn index_consts(&self) -> (f32, f32, f32, u32, u32) {
        (
            self.inv_res,
            self.off_x,
            self.off_y,
            self.width as u32,
            self.height as u32,
        )
    }

    /// Cost of cell `idx` from [`Costmap::index_of`] (the outside cost for `u32::MAX`).
    #[inline(always)]
    pub fn cost_of(&self, idx: u32) -> f32 {
        self.cost.get(idx as usize).copied().unwrap_or(self.outside)
    }

    /// [`Costmap::cost_of`] written for SIMD lanes: an unconditional (clamped) load and a
    /// select, which LLVM turns into a gather. Same result as `cost_of`.
    #[inline(always)]
    pub fn cost_of_lane(&self, idx: u32) -> f32 {
        let n = self.cost.len();
        if n == 0 {
            return self.outside;
        }
        let ok = (idx as usize) < n;
        let i = if ok { idx as usize } else { 0 };
        // SAFETY: i < n (i is idx when idx < n, else 0, and n > 0).
        let v = unsafe { *self.cost.get_unchecked(i) };
        if ok {
            v
        } else {
            self.outside
        }
    }

    /// The cell costs, row-major (`iy * width + ix`, the index [`Costmap::index_of`] gives).
    pub fn cells(&self) -> &[f32] {
        &self.cost
    }

    /// The cell costs inside a one-cell border of the outside cost: `(width + 2) x (height +
    /// 2)` row-major, cell `(ix, iy)` at `(iy + 1) (width + 2) + ix + 1`. A SIMD kernel reads
    /// it without a bounds mask: with `fx = x * inv_res + off_x` (from
    /// [`Costmap::index_consts`], unfused), `px = trunc(min(max(fx, 0), width + 1))` is
    /// `ix + 1` on the map and a border column off it (NaN goes to 0), and likewise `py`; so
    /// `padded[py (width + 2) + px]` is exactly [`Costmap::cost_at`].
    pub fn padded_cells(&self) -> &[f32] {
        &self.padded
    }

    /// Rebuild [`Costmap::padded_cells`] after `cost` or `outside` changed; every change to
    /// either must call this.
    fn repad(&mut self) {
        self.padded = pad_cells(&self.cost, self.width, self.height, self.outside);
    }

    /// The cost off-map lookups return.
    pub fn outside_cost(&self) -> f32 {
        self.outside
    }

    /// Cost at world point `(x, y)`: the cell's cost, or the outside cost off the map.
    #[inline(always)]
    pub fn cost_at(&self, x: f32, y: f32) -> f32 {
        self.cost_of(self.index_of(x, y))
    }

    /// Whether a state at `(x, y)` collides (cost 1).
    #[inline]
    pub fn collides(&self, x: f32, y: f32) -> bool {
        self.cost_at(x, y) >= 1.0
    }

    /// Signed distance (m) of the cell containing `(x, y)`; `None` off the map.
    pub fn distance_at(&self, x: f64, y: f64) -> Option<f64> {
        let fx = (x - self.origin_x as f64) / self.resolution;
        let fy = (y - self.origin_y as f64) / self.resolution;
        if fx >= 0.0 && fy >= 0.0 && (fx as usize) < self.width && (fy as usize) < self.height {
            Some(self.sdf[fy as usize * self.width + fx as usize] as f64)
        } else {
            None
        }
    }

    /// Signed distance (m, negative inside obstacles) of cell `idx` from
    /// [`Costmap::index_of`]; off the map (`u32::MAX`) `-inf` when outside space is lethal
    /// (outside cost 1) and `+inf` otherwise.
    #[inline(always)]
    pub fn sdf_of(&self, idx: u32) -> f32 {
        match self.sdf.get(idx as usize) {
            Some(&d) => d,
            None if self.outside >= 1.0 => f32::NEG_INFINITY,
            None => f32::INFINITY,
        }
    }

    /// Signed distance (m) of the cell containing world point `(x, y)`, f32 and O(1); see
    /// [`Costmap::sdf_of`] for points off the map.
    #[inline(always)]
    pub fn sdf_at(&self, x: f32, y: f32) -> f32 {
        self.sdf_of(self.index_of(x, y))
    }

    /// Grid size `(width, height)` in cells.
    pub fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }

    /// Cell size (m).
    pub fn resolution(&self) -> f64 {
        self.resolution
    }

    /// World coordinates of the lower-left corner of cell (0, 0) (m).
    pub fn origin(&self) -> (f64, f64) {
        (self.origin_x as f64, self.origin_y as f64)
    }

    /// Per-cell costs, row-major (row = y index), for plotting.
    pub fn costs(&self) -> &[f32] {
        &self.cost
    }
}

/// Squared Euclidean distance (in cells) from every cell to the nearest `true` cell;
/// `f64::INFINITY`-like (1e20) when there is none.
fn edt(target: &[bool], w: usize, h: usize) -> Vec<f64> {
    const BIG: f64 = 1e20;
    let mut f: Vec<f64> = target.iter().map(|&t| if t { 0.0 } else { BIG }).collect();
    let n = w.max(h);
    let mut buf_in = vec![0.0; n];
    let mut buf_out = vec![0.0; n];
    let mut v = vec![0usize; n];
    let mut z = vec![0.0; n + 1];
    // Columns, then rows.
    for i in 0..w {
        for j in 0..h {
            buf_in[j] = f[j * w + i];
        }
        edt_1d(&buf_in[..h], &mut buf_out[..h], &mut v, &mut z);
        for j in 0..h {
            f[j * w + i] = buf_out[j];
        }
    }
    for j in 0..h {
        buf_in[..w].copy_from_slice(&f[j * w..(j + 1) * w]);
        edt_1d(&buf_in[..w], &mut buf_out[..w], &mut v, &mut z);
        f[j * w..(j + 1) * w].copy_from_slice(&buf_out[..w]);
    }
    f
}

/// 1-D squared distance transform of sampled function `f` (lower envelope of parabolas).
fn edt_1d(f: &[f64], d: &mut [f64], v: &mut [usize], z: &mut [f64]) {
    let n = f.len();
    if n == 0 {
        return;
    }
    let mut k = 0usize;
    v[0] = 0;
    z[0] = f64::NEG_INFINITY;
    z[1] = f64::INFINITY;
    for q in 1..n {
        let mut s;
        loop {
            let p = v[k];
            s = ((f[q] + (q * q) as f64) - (f[p] + (p * p) as f64)) / (2.0 * (q - p) as f64);
            // z[0] = -inf, so this stops at k = 0 at the latest.
            if s <= z[k] {
                k -= 1;
            } else {
                break;
            }
        }
        k += 1;
        v[k] = q;
        z[k] = s;
        z[k + 1] = f64::INFINITY;
    }
    k = 0;
    for (q, dq) in d.iter_mut().enumerate() {
        while z[k + 1] < q as f64 {
            k += 1;
        }
        let p = v[k];
        let dx = q as f64 - p as f64;
        *dq = dx * dx + f[p];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Coordinates that test a lookup's edges: NaN, infinities, huge values, and points on
    /// and next to the test maps' origin (-1.25, 0.5).
    const SPECIAL_COORDS: [f32; 12] = [
        f32::NAN,
        f32::INFINITY,
        f32::NEG_INFINITY,
        f32::MAX,
        f32::MIN,
        3e9,
        -3e9,
        -1.25,
        -1.25 - 1e-6,
        0.5,
        0.6,
        1.6,
    ];

    /// `index_of` gives the same cell as the saturating-cast formula it replaced (truncation
    /// of the one-cell-shifted coordinate, `u32::MAX` off the map), NaN, infinities and huge
    /// values included.
    #[test]
    fn index_of_matches_the_saturating_formula() {
        let cm = Costmap::empty(-1.25, 0.5, 0.05, 37, 23).unwrap();
        let (inv, ox, oy, w, h) = cm.index_consts();
        let old = |x: f32, y: f32| {
            let ix = ((x * inv + ox) as i32).wrapping_sub(1) as u32;
            let iy = ((y * inv + oy) as i32).wrapping_sub(1) as u32;
            if ix < w && iy < h {
                iy * w + ix
            } else {
                u32::MAX
            }
        };
        let special = SPECIAL_COORDS;
        let mut checked = 0;
        let mut inside = 0;
        let mut v = -3.0f32;
        let mut grid = Vec::new();
        while v < 3.5 {
            grid.push(v);
            v += 0.0123;
        }
        for &x in special.iter().chain(&grid) {
            for &y in special.iter().chain(&grid) {
                let i = cm.index_of(x, y);
                assert_eq!(i, old(x, y), "({x}, {y})");
                inside += usize::from(i != u32::MAX);
                checked += 1;
            }
        }
        assert!(
            inside > 10_000 && checked - inside > 10_000,
            "{inside} of {checked}"
        );
    }

    /// The padded map's clamped lookup (the AVX2 kernels' formula, `padded_cells`' doc)
    /// gives exactly `cost_at` on and off the map, NaN, infinities and huge values included,
    /// and `with_outside` rebuilds the border.
    #[test]
    fn padded_cells_lookup_matches_cost_at() {
        let circles = [
            Circle {
                x: 0.3,
                y: 1.1,
                r: 0.2,
            },
            Circle {
                x: -0.6,
                y: 0.7,
                r: 0.15,
            },
        ];
        let base = Costmap::from_circles(
            &circles,
            -1.25,
            0.5,
            0.05,
            37,
            23,
            &InflationParams::default(),
        )
        .unwrap();
        let free = base.clone().with_outside(OutsidePolicy::Free).unwrap();
        let special = SPECIAL_COORDS;
        let grid: Vec<f32> = (0..530).map(|i| -3.0 + 0.0123 * i as f32).collect();
        for cm in [&base, &free] {
            let (inv, ox, oy, w, h) = cm.index_consts();
            let padded = cm.padded_cells();
            assert_eq!(padded.len(), (w as usize + 2) * (h as usize + 2));
            let clamp = |v: f32, top: f32| {
                // max_ps(v, 0) answers 0 for NaN; min_ps keeps a number.
                let v = if v > 0.0 { v } else { 0.0 };
                (if v < top { v } else { top }) as usize
            };
            let mut obstacle = 0;
            for &x in special.iter().chain(&grid) {
                for &y in special.iter().chain(&grid) {
                    let px = clamp(x * inv + ox, w as f32 + 1.0);
                    let py = clamp(y * inv + oy, h as f32 + 1.0);
                    let i = py * (w as usize + 2) + px;
                    assert_eq!(cm.padded_index(x, y) as usize, i, "({x}, {y})");
                    let c = padded[i];
                    assert_eq!(c.to_bits(), cm.cost_at(x, y).to_bits(), "({x}, {y})");
                    obstacle += usize::from(c > 0.0 && c < 1.0);
                }
            }
            assert!(obstacle > 100, "{obstacle} inflated cells seen");
        }
        assert_ne!(base.outside_cost(), free.outside_cost());
        // Sizes the clamped lookup cannot serve are refused before anything is allocated.
        let inf = InflationParams::default();
        for (w, h) in [(MAX_SIDE + 1, 1), (1, MAX_SIDE + 1), (50_000, 50_000)] {
            let e = Costmap::from_circles(&circles, 0.0, 0.0, 0.05, w, h, &inf).unwrap_err();
            assert!(e.to_string().contains("too large"), "{e}");
        }
    }

    #[test]
    fn edt_matches_brute_force() {
        let (w, h) = (13, 9);
        let occ: Vec<bool> = (0..w * h).map(|k| (k * 7919) % 23 == 0).collect();
        let d = edt(&occ, w, h);
        for j in 0..h {
            for i in 0..w {
                let mut best = f64::INFINITY;
                for jj in 0..h {
                    for ii in 0..w {
                        if occ[jj * w + ii] {
                            let dx = i as f64 - ii as f64;
                            let dy = j as f64 - jj as f64;
                            best = best.min(dx * dx + dy * dy);
                        }
                    }
                }
                assert!((d[j * w + i] - best).abs() < 1e-9, "cell {i},{j}");
            }
        }
    }

    #[test]
    fn circles_and_grid_agree_roughly() {
        let circles = [Circle {
            x: 2.0,
            y: 1.0,
            r: 0.5,
        }];
        let inf = InflationParams::default();
        let a = Costmap::from_circles(&circles, 0.0, -1.0, 0.05, 80, 60, &inf).unwrap();
        let g = OccupancyGrid::from_circles(&circles, 0.0, -1.0, 0.05, 80, 60);
        let b = Costmap::from_occupancy(&g, &inf).unwrap();
        assert!(a.collides(2.0, 1.0) && b.collides(2.0, 1.0));
        assert!(a.collides(2.65, 1.0) && b.collides(2.65, 1.0));
        assert!(!a.collides(2.8, 1.0) && !b.collides(2.8, 1.0));
        assert!(a.cost_at(2.76, 1.0) > 0.0 && a.cost_at(2.76, 1.0) < 1.0);
        assert_eq!(a.cost_at(3.5, 1.0), 0.0);
        for (x, y) in [(2.3, 1.6), (1.0, 0.0), (2.75, 1.0)] {
            let da = a.distance_at(x, y).unwrap();
            let db = b.distance_at(x, y).unwrap();
            assert!((da - db).abs() < 0.06, "{da} vs {db}");
        }
        // Off the map is lethal by default; NaN too.
        assert!(a.collides(-0.1, 0.0));
        assert!(a.collides(f32::NAN, 0.0));
    }

    #[test]
    fn lookup_matches_floor_indexing() {
        let inf = InflationParams::default();
        let circles = [Circle {
            x: 0.3,
            y: -0.2,
            r: 0.4,
        }];
        let cm = Costmap::from_circles(&circles, -1.3, -0.7, 0.05, 37, 29, &inf).unwrap();
        let (w, h) = cm.size();
        for k in 0..4000 {
            let x = -1.6 + (k % 67) as f64 * 0.0371;
            let y = -1.0 + (k / 67) as f64 * 0.0377;
            let fx = ((x - -1.3) / 0.05).floor();
            let fy = ((y - -0.7) / 0.05).floor();
            let expect = if fx >= 0.0 && fy >= 0.0 && (fx as usize) < w && (fy as usize) < h {
                cm.costs()[fy as usize * w + fx as usize]
            } else {
                1.0
            };
            assert_eq!(cm.cost_at(x as f32, y as f32), expect, "{x} {y}");
        }
        assert_eq!(cm.cost_at(f32::INFINITY, 0.0), 1.0);
        assert_eq!(cm.cost_at(f32::NEG_INFINITY, 0.0), 1.0);
        assert_eq!(cm.cost_at(-1e30, -1e30), 1.0);
    }

    #[test]
    fn nav2_values_threshold() {
        let v = [0i8, 50, 95, -1, 100, 10];
        let g = OccupancyGrid::from_values(&v, 90, true, 0.0, 0.0, 0.05, 3, 2).unwrap();
        assert_eq!(g.occupied, vec![false, false, true, true, true, false]);
        let g = OccupancyGrid::from_values(&v, 90, false, 0.0, 0.0, 0.05, 3, 2).unwrap();
        assert!(!g.occupied[3]);
        assert!(OccupancyGrid::from_values(&v, 90, true, 0.0, 0.0, 0.05, 2, 2).is_err());
        let cm = Costmap::from_occupancy(&g, &InflationParams::default()).unwrap();
        assert!(cm.collides(0.11, 0.01));
    }

    #[test]
    fn outside_policy_is_explicit() {
        let cm = Costmap::empty(0.0, 0.0, 0.1, 10, 10).unwrap();
        // Today's default: the inflation's outside_cost 1.0, lethal.
        assert_eq!(cm.outside(), OutsidePolicy::Lethal);
        assert_eq!(OutsidePolicy::default(), OutsidePolicy::Lethal);
        assert_eq!(
            InflationParams::default().outside_policy(),
            OutsidePolicy::Lethal
        );
        assert!(cm.collides(-1.0, 0.5) && cm.collides(f32::NAN, 0.5));
        let free = cm.clone().with_outside(OutsidePolicy::Free).unwrap();
        assert_eq!(free.outside(), OutsidePolicy::Free);
        assert_eq!(free.cost_at(-1.0, 0.5), 0.0);
        assert_eq!(free.cost_at(f32::NAN, 0.5), 0.0);
        assert_eq!(free.costs(), cm.costs(), "inside the map nothing changes");
        let some = cm.clone().with_outside(OutsidePolicy::Cost(0.25)).unwrap();
        assert_eq!(some.cost_at(5.0, 0.5), 0.25);
        let back = some.with_outside(OutsidePolicy::Lethal).unwrap();
        assert_eq!(back, cm);
        for bad in [1.5, -0.1, f32::NAN] {
            assert!(cm.clone().with_outside(OutsidePolicy::Cost(bad)).is_err());
        }
        // outside_cost maps onto the policy.
        for (c, p) in [
            (0.0, OutsidePolicy::Free),
            (1.0, OutsidePolicy::Lethal),
            (0.5, OutsidePolicy::Cost(0.5)),
        ] {
            let inf = InflationParams {
                outside_cost: c,
                ..InflationParams::default()
            };
            let m = Costmap::from_circles(&[], 0.0, 0.0, 0.1, 4, 4, &inf).unwrap();
            assert_eq!(m.outside(), p);
            assert_eq!(m.cost_at(-1.0, 0.0), c as f32);
        }
        assert!(OutsidePolicy::Cost(1.0).is_lethal() && !OutsidePolicy::Cost(0.9).is_lethal());
        // Serde: snake_case names, a cost as a one-key table.
        assert_eq!(
            serde_json::to_string(&OutsidePolicy::Lethal).unwrap(),
            "\"lethal\""
        );
        assert_eq!(
            serde_json::to_string(&OutsidePolicy::Cost(0.5)).unwrap(),
            "{\"cost\":0.5}"
        );
        #[derive(Deserialize)]
        struct T {
            outside: OutsidePolicy,
        }
        let t: T = toml::from_str("outside = \"free\"").unwrap();
        assert_eq!(t.outside, OutsidePolicy::Free);
        let t: T = toml::from_str("outside = { cost = 0.5 }").unwrap();
        assert_eq!(t.outside, OutsidePolicy::Cost(0.5));
        assert!(toml::from_str::<T>("outside = \"maybe\"").is_err());
    }

    #[test]
    fn rejects_bad_input() {
        let inf = InflationParams::default();
        assert!(Costmap::from_circles(&[], 0.0, 0.0, 0.0, 10, 10, &inf).is_err());
        assert!(Costmap::from_circles(&[], f64::NAN, 0.0, 0.1, 10, 10, &inf).is_err());
        assert!(Costmap::from_circles(&[], 0.0, 0.0, 0.1, 0, 10, &inf).is_err());
        let mut g = OccupancyGrid::free(0.0, 0.0, 0.1, 4, 4);
        g.occupied.pop();
        assert!(Costmap::from_occupancy(&g, &inf).is_err());
    }
}
