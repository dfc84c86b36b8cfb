//! The trajectory file (`CUNTRAJ\0`, version 2): a pre-sampled set of robot-frame trajectories,
//! e.g. the C-Uniform bank that CU-MPPI draws from at run time. The embedded system config
//! names the vehicle and the time step they were made for, so a bank cannot be used with
//! another vehicle ([`crate::sampler::TrajectoryBank::from_file`]).
//!
//! After the common header of [`crate::fileio`] (magic, version, embedded system config):
//! a u32 length and UTF-8 name of the sampler that drew them, u64 seed, u64 N, u64 T,
//! (version 2) u32 control entries per step D, then N x (T + 1) states as 3 f64 each (x, y,
//! heading; trajectory-major) and N x T x D actions as f64, then the checksum. Version 1 files
//! (no D, one control) still load.

use super::Trajectories;
use crate::config::SystemConfig;
use crate::error::Result;
use crate::fileio::{Reader, Writer};
use std::path::Path;

const MAGIC: &[u8; 8] = b"CUNTRAJ\0";
const VERSION: u32 = 2;
/// Most trajectories a file may hold (bounds the allocation before the size check).
pub const MAX_TRAJECTORIES: usize = 50_000_000;

/// A trajectory set with its provenance.
#[derive(Debug, Clone, PartialEq)]
pub struct TrajectoryFile {
    /// The system they were sampled for.
    pub config: SystemConfig,
    /// The sampler's name (`neural`, `flow`, `uniform`, ...).
    pub sampler: String,
    /// The seed they were drawn with.
    pub seed: u64,
    /// The trajectories.
    pub trajectories: Trajectories,
}

/// Write a trajectory file (atomically).
pub fn write_trajectories(f: &TrajectoryFile, path: &Path) -> Result<()> {
    let mut w = Writer::new(MAGIC, VERSION, &f.config);
    w.u32(f.sampler.len() as u32);
    w.bytes(f.sampler.as_bytes());
    w.u64(f.seed);
    let t = &f.trajectories;
    w.u64(t.n as u64);
    w.u64(t.steps as u64);
    w.u32(t.dims as u32);
    for s in &t.states {
        for v in s {
            w.f64(*v);
        }
    }
    for a in &t.actions {
        w.f64(*a);
    }
    w.finish(path)
}

/// Read a trajectory file, validating its header, sizes, values and checksum.
pub fn read_trajectories(path: &Path) -> Result<TrajectoryFile> {
    let mut r = Reader::open_versions(path, MAGIC, &[1, VERSION], "trajectory")?;
    let config = r.config.clone();
    let system = config.build()?;
    let len = r.u32()? as usize;
    let name = r.bytes(len)?.to_vec();
    let sampler = String::from_utf8(name).map_err(|_| r.error("sampler name is not UTF-8"))?;
    let seed = r.u64()?;
    let n = r.count(8)?;
    let steps = r.u64()?;
    let dims = if r.version >= 2 { r.u32()? as usize } else { 1 };
    if n == 0 || n > MAX_TRAJECTORIES || steps == 0 || steps > 100_000 {
        return Err(r.error(format!(
            "{n} trajectories of {steps} steps (need 1 to {MAX_TRAJECTORIES} of 1 to 100000)"
        )));
    }
    let steps = steps as usize;
    let want_dims = if system.speeds.is_empty() { 1 } else { 2 };
    if dims != want_dims {
        return Err(r.error(format!(
            "{dims} control entries per step, but the embedded {} vehicle has {want_dims}",
            config.dynamics.model
        )));
    }
    // The payload must be exactly what the header announces (checked before allocating).
    let want = n
        .checked_mul(steps + 1)
        .and_then(|s| s.checked_mul(24))
        .and_then(|s| s.checked_add(n.checked_mul(steps)?.checked_mul(dims)?.checked_mul(8)?));
    match want {
        Some(w) if w == r.remaining() => {}
        Some(w) => {
            return Err(r.error(format!(
                "header announces {w} bytes of trajectories, the file holds {}",
                r.remaining()
            )))
        }
        None => return Err(r.error("trajectory counts overflow")),
    }
    let mut t = Trajectories::zeros_dims(n, steps, dims);
    for s in t.states.iter_mut() {
        *s = [r.f64()?, r.f64()?, r.f64()?];
    }
    for a in t.actions.iter_mut() {
        *a = r.f64()?;
    }
    r.done()?;
    if t.states
        .iter()
        .flatten()
        .chain(&t.actions)
        .any(|v| !v.is_finite())
    {
        return Err(r.error("non-finite state or action"));
    }
    if let Some(v) = &system.vehicle {
        check_kinematics(&t, v, system.dt).map_err(|m| r.error(m))?;
    }
    Ok(TrajectoryFile {
        config,
        sampler,
        seed,
        trajectories: t,
    })
}

/// Check that trajectories are ones the vehicle can drive: each starts at the origin (banks
/// hold local trajectories), every action lies within the vehicle's bounds, and no step moves
/// farther than the fastest speed times `dt` or turns more than the largest heading change of
/// one step. A file whose checksum was re-sealed over edited values fails here instead of
/// placing impossible candidates in front of the controller.
fn check_kinematics(
    t: &Trajectories,
    v: &crate::dynamics::Vehicle,
    dt: f64,
) -> std::result::Result<(), String> {
    use std::f64::consts::{PI, TAU};
    let slack = |b: f64| b * (1.0 + 1e-6) + 1e-6;
    let (lo, hi) = v.bounds();
    let max_move = slack(v.max_abs_speed() * dt);
    let max_turn = slack(v.max_heading_step(dt));
    let dims = t.dims;
    for i in 0..t.n {
        let s = t.states_of(i);
        if s[0].iter().any(|x| x.abs() > 1e-6) {
            return Err(format!(
                "trajectory {i} starts at {:?}, not at the origin",
                s[0]
            ));
        }
        for (k, u) in t.actions_of(i).chunks(dims).enumerate() {
            for (d, &a) in u.iter().enumerate() {
                let tol = 1e-6 * lo[d].abs().max(hi[d].abs()).max(1.0);
                if !(lo[d] - tol..=hi[d] + tol).contains(&a) {
                    return Err(format!(
                        "trajectory {i}, step {k}: control {d} = {a} is outside the vehicle's \
                         bounds [{}, {}]",
                        lo[d], hi[d]
                    ));
                }
            }
        }
        for (k, w) in s.windows(2).enumerate() {
            let dist = (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]);
            let turn = ((w[1][2] - w[0][2] + PI).rem_euclid(TAU) - PI).abs();
            if dist > max_move || turn > max_turn {
                return Err(format!(
                    "trajectory {i}, step {k}: moves {dist:.6} m and turns {turn:.6} rad, more \
                     than the vehicle can in {dt} s ({max_move:.6} m, {max_turn:.6} rad)"
                ));
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::resolve;
    use crate::sampler::{Sampler, UniformSampler};

    /// Values a vehicle cannot drive are refused even with a valid checksum: a start away
    /// from the origin, an action past the steering limit, a step that teleports.
    #[test]
    fn trajectories_the_vehicle_cannot_drive_are_refused() {
        let sys = resolve("ks-coarse").unwrap();
        let t = UniformSampler::new(&sys).sample(20, 15, 3).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("bank.traj");
        let write = |t: &Trajectories| {
            let f = TrajectoryFile {
                config: sys.config.clone(),
                sampler: "uniform".into(),
                seed: 3,
                trajectories: t.clone(),
            };
            write_trajectories(&f, &p).unwrap();
            read_trajectories(&p)
        };
        assert!(write(&t).is_ok());
        let w = t.steps + 1;
        let mut start = t.clone();
        start.states[3 * w][0] = 0.5;
        let e = write(&start).unwrap_err().to_string();
        assert!(e.contains("not at the origin"), "{e}");
        let mut steer = t.clone();
        steer.actions[5] = 1.0;
        let e = write(&steer).unwrap_err().to_string();
        assert!(e.contains("outside the vehicle's bounds"), "{e}");
        let mut jump = t.clone();
        jump.states[7 * w + 4][1] += 3.0;
        let e = write(&jump).unwrap_err().to_string();
        assert!(e.contains("more than the vehicle can"), "{e}");
    }

    #[test]
    fn roundtrip_and_bad_files() {
        let sys = resolve("ks-coarse").unwrap();
        let t = UniformSampler::new(&sys).sample(100, 15, 3).unwrap();
        let f = TrajectoryFile {
            config: sys.config.clone(),
            sampler: "uniform".into(),
            seed: 3,
            trajectories: t,
        };
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("bank.traj");
        write_trajectories(&f, &p).unwrap();
        assert_eq!(read_trajectories(&p).unwrap(), f);
        let bytes = std::fs::read(&p).unwrap();
        std::fs::write(&p, &bytes[..bytes.len() - 20]).unwrap();
        assert!(read_trajectories(&p).is_err());
        std::fs::write(&p, b"CUNLSET\0 wrong kind of file entirely, 24+ bytes").unwrap();
        assert!(read_trajectories(&p)
            .unwrap_err()
            .to_string()
            .contains("not a cuniform trajectory file"));
    }
}
