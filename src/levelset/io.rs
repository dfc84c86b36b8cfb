//! The level-set file (`CUNLSET\0`, version 1).
//!
//! After the common header of [`crate::fileio`] (magic, version, embedded config):
//! `u64` number of levels, then per level a `u64` count followed by that many `u64` cell keys
//! (sorted ascending; see [`crate::grid`] for the key packing), then the checksum.

use super::LevelSets;
use crate::error::Result;
use crate::fileio::{Reader, Writer};
use crate::grid::CellKey;
use std::path::Path;

const MAGIC: &[u8; 8] = b"CUNLSET\0";
const VERSION: u32 = 1;

/// Write level sets to `path` (atomically).
pub fn write_levelsets(ls: &LevelSets, path: &Path) -> Result<()> {
    let mut w = Writer::new(MAGIC, VERSION, &ls.system.config);
    write_levels(&mut w, &ls.levels);
    w.finish(path)
}

/// Append the levels (a u64 level count, then per level a u64 count and its sorted keys); shared
/// with the flow file, which embeds its level sets.
pub(crate) fn write_levels(w: &mut Writer, levels: &[Vec<CellKey>]) {
    w.u64(levels.len() as u64);
    for level in levels {
        w.u64(level.len() as u64);
        for &k in level {
            w.u64(k);
        }
    }
}

/// Read levels written by [`write_levels`], checking there are `steps + 1` of them and that each
/// is strictly increasing.
pub(crate) fn read_levels(r: &mut Reader<'_>, steps: usize) -> Result<Vec<Vec<CellKey>>> {
    let n = r.count(8)?;
    if n != steps + 1 {
        return Err(r.error(format!(
            "{n} levels stored but the embedded config has {steps} steps"
        )));
    }
    let mut levels = Vec::with_capacity(n);
    for _ in 0..n {
        let m = r.count(8)?;
        let mut level = Vec::with_capacity(m);
        for _ in 0..m {
            level.push(r.u64()?);
        }
        if !level.windows(2).all(|w| w[0] < w[1]) {
            return Err(r.error("level keys are not strictly increasing"));
        }
        levels.push(level);
    }
    Ok(levels)
}

/// Read level sets from `path`, validating the header, config, ordering and checksum.
pub fn read_levelsets(path: &Path) -> Result<LevelSets> {
    let mut r = Reader::open(path, MAGIC, VERSION, "level-set")?;
    let system = r.config.build()?;
    let levels = read_levels(&mut r, system.steps)?;
    r.done()?;
    super::check_levels(&system, &levels).map_err(|m| r.error(m))?;
    Ok(LevelSets { system, levels })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::resolve;

    #[test]
    fn a_valid_checksum_over_a_bad_body_is_refused() {
        let ls = LevelSets::compute(&resolve("dubins").unwrap(), false).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("ls.bin");
        let refused = |edit: &dyn Fn(&mut LevelSets)| {
            let mut bad = ls.clone();
            edit(&mut bad);
            write_levelsets(&bad, &p).unwrap();
            read_levelsets(&p).unwrap_err().to_string()
        };
        assert!(refused(&|l| l.levels[4].clear()).contains("L_4 is empty"));
        assert!(refused(&|l| l.levels[2].push(u64::MAX)).contains("not a packed"));
        assert!(refused(&|l| l.levels[0] = vec![l.levels[1][0]]).contains("L_0"));
        // An edited embedded config (another speed) over the original body.
        assert!(refused(&|l| l.system.config.dynamics.speed = Some(2.0)).contains("belong"));
    }

    #[test]
    fn roundtrip_and_corruption() {
        let ls = LevelSets::compute(&resolve("dubins").unwrap(), false).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("ls.bin");
        write_levelsets(&ls, &p).unwrap();
        let back = read_levelsets(&p).unwrap();
        assert_eq!(back.levels, ls.levels);
        assert_eq!(back.system, ls.system);

        let mut bytes = std::fs::read(&p).unwrap();
        let mid = bytes.len() / 2;
        bytes[mid] ^= 0xff;
        std::fs::write(&p, &bytes).unwrap();
        assert!(read_levelsets(&p)
            .unwrap_err()
            .to_string()
            .contains("checksum"));

        std::fs::write(&p, b"hello world, not a level set file").unwrap();
        assert!(read_levelsets(&p)
            .unwrap_err()
            .to_string()
            .contains("not a cuniform"));
    }
}
