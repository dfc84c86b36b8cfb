//! The trajectory file (`CUNTRAJ\0`, version 1): a pre-sampled set of robot-frame trajectories,
//! e.g. the C-Uniform bank that CU-MPPI draws from at run time.
//!
//! After the common header of [`crate::fileio`] (magic, version, embedded system config):
//! a u32 length and UTF-8 name of the sampler that drew them, u64 seed, u64 N, u64 T, then
//! N x (T + 1) states as 3 f64 each (x, y, heading; trajectory-major) and N x T actions as f64,
//! then the checksum.

use super::Trajectories;
use crate::config::SystemConfig;
use crate::error::Result;
use crate::fileio::{Reader, Writer};
use std::path::Path;

const MAGIC: &[u8; 8] = b"CUNTRAJ\0";
const VERSION: u32 = 1;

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
    let mut r = Reader::open(path, MAGIC, VERSION, "trajectory")?;
    let config = r.config.clone();
    config.build()?;
    let len = r.u32()? as usize;
    let name = r.bytes(len)?.to_vec();
    let sampler = String::from_utf8(name).map_err(|_| r.error("sampler name is not UTF-8"))?;
    let seed = r.u64()?;
    let n = r.count(8)?;
    let steps = r.u64()? as usize;
    let want = n
        .checked_mul(steps + 1)
        .and_then(|s| s.checked_mul(24))
        .and_then(|s| s.checked_add(n.checked_mul(steps)?.checked_mul(8)?));
    if want.is_none() {
        return Err(r.error("trajectory counts overflow"));
    }
    let mut t = Trajectories::zeros(n, steps);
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
