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
    Ok(TrajectoryFile {
        config,
        sampler,
        seed,
        trajectories: t,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::resolve;
    use crate::sampler::{Sampler, UniformSampler};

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
