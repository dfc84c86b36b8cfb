//! A trajectory bank: robot-frame trajectories (controls + states from the origin) that
//! CU-MPPI draws from and places at the current pose every tick.
//!
//! The bank is built once from any [`Trajectories`] (uniform-action, flow-network or Neural
//! C-Uniform output) and stored as f32 structure-of-arrays with the heading's cos/sin
//! precomputed, so placing a trajectory at a pose is a rotation + translation per state written
//! into a preallocated [`TrajBuffer`].

use super::io::{read_trajectories, TrajectoryFile};
use super::Trajectories;
use crate::config::System;
use crate::dynamics::{State, Vehicle};
use crate::error::{Error, Result};
use crate::largebuf::LargeBuf;
use crate::trajectory::TrajBuffer;
use rand::Rng;
use std::path::Path;

/// Robot-frame trajectories ready to be drawn and placed, with the vehicle and time step they
/// were made for (a controller of another vehicle refuses them).
#[derive(Debug, Clone, PartialEq)]
pub struct TrajectoryBank {
    n: usize,
    steps: usize,
    dims: usize,
    vehicle: Vehicle,
    dt: f64,
    /// Per trajectory `[x; T+1] [y] [th] [cos] [sin]`, the [`TrajBuffer`] layout, in a
    /// huge-page backed buffer (rows are read at random every tick, see [`LargeBuf`]).
    local: LargeBuf,
    /// `actions[(i * T + t) * dims + d]`, the controls (rad, m/s).
    actions: Vec<f32>,
}

impl TrajectoryBank {
    /// Build from robot-frame trajectories (state 0 should be the origin) sampled for
    /// `system`, whose vehicle and time step the bank records. Errors on an empty set, zero
    /// steps, non-finite values, or controls that do not fit the vehicle.
    pub fn new(traj: &Trajectories, system: &System) -> Result<Self> {
        Self::for_vehicle(traj, &system.require_vehicle()?, system.dt)
    }

    /// Build from a trajectory file: the vehicle and time step come from its embedded config.
    pub fn from_file(file: &TrajectoryFile) -> Result<Self> {
        Self::new(&file.trajectories, &file.config.build()?)
    }

    /// Read a bank file (`cuniform bank --out FILE`).
    pub fn load(path: &Path) -> Result<Self> {
        Self::from_file(&read_trajectories(path)?)
    }

    /// [`TrajectoryBank::new`] for an explicit vehicle and time step.
    pub fn for_vehicle(traj: &Trajectories, vehicle: &Vehicle, dt: f64) -> Result<Self> {
        if traj.n == 0 || traj.steps == 0 {
            return Err(Error::Input("trajectory bank is empty".into()));
        }
        if traj.n > u32::MAX as usize {
            return Err(Error::Input(format!(
                "a trajectory bank holds at most {} trajectories, got {}",
                u32::MAX,
                traj.n
            )));
        }
        if traj.dims != vehicle.dims() {
            return Err(Error::Input(format!(
                "trajectories have {} control entries per step, the {} vehicle {}",
                traj.dims,
                vehicle.name(),
                vehicle.dims()
            )));
        }
        let w = traj.steps + 1;
        if traj.states.len() != traj.n * w || traj.actions.len() != traj.n * traj.steps * traj.dims
        {
            return Err(Error::Input(
                "trajectory container has inconsistent sizes".into(),
            ));
        }
        if traj.states.iter().flatten().any(|v| !v.is_finite())
            || traj.actions.iter().any(|v| !v.is_finite())
        {
            return Err(Error::Input(
                "trajectory bank holds non-finite values".into(),
            ));
        }
        let stride = TrajBuffer::stride(traj.steps);
        let mut local = LargeBuf::zeroed(traj.n * stride);
        for i in 0..traj.n {
            let r = &mut local[i * stride..(i + 1) * stride];
            for (t, s) in traj.states_of(i).iter().enumerate() {
                r[t] = s[0] as f32;
                r[w + t] = s[1] as f32;
                r[2 * w + t] = s[2] as f32;
                r[3 * w + t] = s[2].cos() as f32;
                r[4 * w + t] = s[2].sin() as f32;
            }
        }
        Ok(Self {
            n: traj.n,
            steps: traj.steps,
            dims: traj.dims,
            vehicle: *vehicle,
            dt,
            local,
            actions: traj.actions.iter().map(|&a| a as f32).collect(),
        })
    }

    /// Number of trajectories.
    pub fn len(&self) -> usize {
        self.n
    }

    /// Always false: an empty bank cannot be built.
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// Steps T per trajectory.
    pub fn steps(&self) -> usize {
        self.steps
    }

    /// The T controls of trajectory `i` (`T x dims` entries, `[t * dims + d]`).
    pub fn actions_of(&self, i: usize) -> &[f32] {
        let r = self.steps * self.dims;
        &self.actions[i * r..(i + 1) * r]
    }

    /// Control entries per step.
    pub fn dims(&self) -> usize {
        self.dims
    }

    /// The vehicle the bank was made for.
    pub fn vehicle(&self) -> &Vehicle {
        &self.vehicle
    }

    /// The time step the bank was made for (s).
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// Error (naming both) unless the bank was made for `vehicle` at time step `dt`.
    pub fn check_vehicle(&self, vehicle: &Vehicle, dt: f64) -> Result<()> {
        let dt_ok = (self.dt - dt).abs() <= 1e-9 * dt.abs().max(1.0);
        if self.vehicle.same_as(vehicle) && dt_ok {
            return Ok(());
        }
        Err(Error::Mismatch(format!(
            "the trajectory bank was made for a {} at dt {} s, but the controller drives a {} \
             at dt {} s; build a bank for this vehicle (`cuniform prepare --config VEHICLE.toml`)",
            self.vehicle.describe(),
            self.dt,
            vehicle.describe(),
            dt
        )))
    }

    /// Prefetch the candidate this many places ahead of the one being placed or copied.
    pub const PREFETCH_AHEAD: usize = 8;

    /// Draw `min(k, len)` distinct indices uniformly at random. `scratch` holds a permutation of
    /// `0..len` between calls (initialised on first use) and is partially shuffled in place, so
    /// drawing allocates nothing after the first call; the drawn indices are `&scratch[..k]`.
    /// The scratch is u32 (a bank holds at most `u32::MAX` trajectories, checked when it is
    /// built): its random swaps touch half the memory of usize entries, 0.4 MB instead of
    /// 0.8 MB for 100 000 trajectories.
    pub fn draw<'s, R: Rng + ?Sized>(
        &self,
        k: usize,
        rng: &mut R,
        scratch: &'s mut Vec<u32>,
    ) -> &'s [u32] {
        // A permutation of 0..n stays one under the swaps below, so only a scratch of another
        // length needs refilling (checking every entry cost a pass over the whole bank per
        // draw); `place` refuses any index out of range anyway.
        if scratch.len() != self.n {
            scratch.clear();
            // n <= u32::MAX (checked in `for_vehicle`).
            scratch.extend(0..self.n as u32);
        }
        let k = k.min(self.n);
        if k < self.n {
            // The swap targets are random places of a large array, so each is a cache miss:
            // draw them a chunk ahead (the same random numbers in the same order) and request
            // their lines before swapping.
            const AHEAD: usize = 16;
            let mut r = [0usize; AHEAD];
            for j0 in (0..k).step_by(AHEAD) {
                let m = AHEAD.min(k - j0);
                for (i, ri) in r.iter_mut().enumerate().take(m) {
                    *ri = rng.random_range(j0 + i..self.n);
                    crate::simd::prefetch(&scratch[*ri..=*ri]);
                }
                for (i, &ri) in r.iter().enumerate().take(m) {
                    scratch.swap(j0 + i, ri);
                }
            }
        }
        &scratch[..k]
    }

    /// Place trajectories `idx` at `pose` by the SE(2) transform (rotate, add heading without
    /// wrapping, translate) into `out` (resized to `idx.len()` trajectories).
    pub fn place(&self, idx: &[usize], pose: &State, out: &mut TrajBuffer) -> Result<()> {
        self.place_prefix(idx, pose, self.steps, out)
    }

    /// [`TrajectoryBank::place`] of only the first `steps` steps (at most the bank's), so bank
    /// candidates can be scored over a controller's shorter horizon.
    pub fn place_prefix(
        &self,
        idx: &[usize],
        pose: &State,
        steps: usize,
        out: &mut TrajBuffer,
    ) -> Result<()> {
        self.check_place(idx, pose)?;
        let steps = steps.min(self.steps);
        out.resize(idx.len(), steps);
        self.place_rows(idx, pose, steps, out.data_mut());
        Ok(())
    }

    /// The checks of [`TrajectoryBank::place`]: a finite pose and indices in range.
    pub fn check_place(&self, idx: &[usize], pose: &State) -> Result<()> {
        if pose.iter().any(|v| !v.is_finite()) {
            return Err(Error::Input(format!("pose {pose:?} is not finite")));
        }
        if let Some(&bad) = idx.iter().find(|&&i| i >= self.n) {
            return Err(Error::Input(format!(
                "bank index {bad} out of range ({} trajectories)",
                self.n
            )));
        }
        Ok(())
    }

    /// Place trajectories `idx` (checked by [`TrajectoryBank::check_place`]) over their first
    /// `steps` steps (at most the bank's) into `data`, laid out as a [`TrajBuffer`] of
    /// `idx.len()` trajectories. Lets a controller place and score block by block while the
    /// block is still in cache.
    pub(crate) fn place_rows(&self, idx: &[usize], pose: &State, steps: usize, data: &mut [f32]) {
        let w = steps + 1;
        let sw = self.steps + 1;
        let src_stride = TrajBuffer::stride(self.steps);
        let stride = TrajBuffer::stride(steps);
        let (ps, pc) = pose[2].sin_cos();
        let (px, py, pth, ps, pc) = (
            pose[0] as f32,
            pose[1] as f32,
            pose[2] as f32,
            ps as f32,
            pc as f32,
        );
        for (j, &i) in idx.iter().enumerate() {
            if let Some(&next) = idx.get(j + Self::PREFETCH_AHEAD) {
                crate::simd::prefetch(&self.local[next * src_stride..(next + 1) * src_stride]);
            }
            let src = &self.local[i * src_stride..(i + 1) * src_stride];
            let dst = &mut data[j * stride..(j + 1) * stride];
            let lx = &src[..w];
            let ly = &src[sw..sw + w];
            let lth = &src[2 * sw..2 * sw + w];
            let lc = &src[3 * sw..3 * sw + w];
            let ls = &src[4 * sw..4 * sw + w];
            let (dx, r) = dst.split_at_mut(w);
            let (dy, r) = r.split_at_mut(w);
            let (dth, r) = r.split_at_mut(w);
            let (dc, ds) = r.split_at_mut(w);
            let ds = &mut ds[..w];
            // One simple loop per output so each vectorises.
            for ((d, &a), &b) in dx.iter_mut().zip(lx).zip(ly) {
                *d = px + pc * a - ps * b;
            }
            for ((d, &a), &b) in dy.iter_mut().zip(lx).zip(ly) {
                *d = py + ps * a + pc * b;
            }
            for (d, &a) in dth.iter_mut().zip(lth) {
                *d = pth + a;
            }
            for ((d, &a), &b) in dc.iter_mut().zip(lc).zip(ls) {
                *d = pc * a - ps * b;
            }
            for ((d, &a), &b) in ds.iter_mut().zip(lc).zip(ls) {
                *d = ps * a + pc * b;
            }
        }
    }

    /// Every trajectory's robot-frame states, one after another in the [`TrajBuffer`] layout
    /// of [`TrajectoryBank::steps`] steps (for kernels that place and score at once).
    pub fn local_states(&self) -> &[f32] {
        &self.local[..]
    }

    /// The first `len` control entries of each trajectory `idx` (checked), one after another,
    /// into `out` (`idx.len() * len` entries).
    pub(crate) fn copy_actions(&self, idx: &[usize], len: usize, out: &mut [f32]) {
        for ((j, &i), dst) in idx.iter().enumerate().zip(out.chunks_mut(len)) {
            if let Some(&next) = idx.get(j + Self::PREFETCH_AHEAD) {
                crate::simd::prefetch(self.actions_of(next));
            }
            dst.copy_from_slice(&self.actions_of(i)[..len]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::resolve;
    use crate::dynamics::Dynamics;
    use crate::sampler::{block_rng, Sampler, UniformSampler};

    #[test]
    fn place_matches_dynamics_transform() {
        let sys = resolve("ks-coarse").unwrap();
        let tr = UniformSampler::new(&sys).sample(50, 15, 1).unwrap();
        let bank = TrajectoryBank::new(&tr, &sys).unwrap();
        let mut rng = block_rng(9, 0);
        let mut scratch = Vec::new();
        let idx: Vec<usize> = bank
            .draw(20, &mut rng, &mut scratch)
            .iter()
            .map(|&i| i as usize)
            .collect();
        let mut sorted = idx.clone();
        sorted.sort();
        sorted.dedup();
        assert_eq!(sorted.len(), 20);
        let pose = [3.0, -1.0, 2.0];
        let mut out = TrajBuffer::default();
        bank.place(&idx, &pose, &mut out).unwrap();
        for (j, &i) in idx.iter().enumerate() {
            for t in 0..=15 {
                let e = sys.model.transform(&pose, &tr.state(i, t));
                let got = out.state(j, t);
                for d in 0..3 {
                    assert!((e[d] - got[d]).abs() < 1e-4);
                }
                let v = out.view(j);
                assert!((v.cos[t] as f64 - e[2].cos()).abs() < 1e-5);
            }
        }
        assert!(bank.place(&[50], &pose, &mut out).is_err());
        assert!(bank.place(&[0], &[f64::NAN, 0.0, 0.0], &mut out).is_err());
        // A prefix matches the full placement.
        let mut pre = TrajBuffer::default();
        bank.place_prefix(&idx, &pose, 4, &mut pre).unwrap();
        assert_eq!(pre.steps(), 4);
        for j in [0, 7] {
            for t in 0..=4 {
                assert_eq!(pre.state(j, t), out.state(j, t));
            }
        }
        // Drawing more than the bank holds returns every trajectory once.
        assert_eq!(bank.draw(500, &mut rng, &mut scratch).len(), 50);
    }

    #[test]
    fn empty_bank_is_an_error() {
        let t = Trajectories::zeros(0, 15);
        let sys = resolve("ks-coarse").unwrap();
        assert!(TrajectoryBank::new(&t, &sys).is_err());
    }
}
