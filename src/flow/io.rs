//! The flow file (`CUNFLOW\0`, version 1); the layout is documented in [`crate::flow`].

use super::{FlowNetwork, SpreadMode, Transition};
use crate::error::Result;
use crate::fileio::{Reader, Writer};
use crate::levelset::LevelSets;
use std::path::Path;

const MAGIC: &[u8; 8] = b"CUNFLOW\0";
const VERSION: u32 = 1;

/// Write a solved flow network, level sets included, to `path` (atomically).
pub fn write_flow(net: &FlowNetwork, path: &Path) -> Result<()> {
    let ls = &net.levelsets;
    let mut w = Writer::new(MAGIC, VERSION, &ls.system.config);
    match net.spread {
        SpreadMode::None => {
            w.u32(0);
            w.u32(0);
        }
        SpreadMode::Proportional { iters } => {
            w.u32(1);
            w.u32(iters);
        }
        SpreadMode::Balanced { sweeps } => {
            w.u32(2);
            w.u32(sweeps);
        }
    }
    crate::levelset::write_levels(&mut w, &ls.levels);
    w.u64(net.transitions.len() as u64);
    let mut buf = Vec::new();
    for tr in &net.transitions {
        w.u64(tr.cells() as u64);
        w.u64(tr.arcs() as u64);
        w.u64(tr.action_ids.len() as u64);
        buf.clear();
        for &x in tr.offsets.iter().chain(&tr.targets) {
            buf.extend_from_slice(&x.to_le_bytes());
        }
        for &f in &tr.flow {
            buf.extend_from_slice(&f.to_le_bytes());
        }
        for &x in &tr.action_offsets {
            buf.extend_from_slice(&x.to_le_bytes());
        }
        for &x in tr.action_ids.iter().chain(&tr.action_counts) {
            buf.extend_from_slice(&x.to_le_bytes());
        }
        w.bytes(&buf);
        w.f64(tr.value);
    }
    w.finish(path)
}

fn u32s(r: &mut Reader, n: usize) -> Result<Vec<u32>> {
    let b = r.bytes(n.checked_mul(4).ok_or_else(|| r.error("length overflow"))?)?;
    Ok(b.chunks_exact(4)
        .map(|c| u32::from_le_bytes(c.try_into().expect("4 bytes")))
        .collect())
}

fn u16s(r: &mut Reader, n: usize) -> Result<Vec<u16>> {
    let b = r.bytes(n.checked_mul(2).ok_or_else(|| r.error("length overflow"))?)?;
    Ok(b.chunks_exact(2)
        .map(|c| u16::from_le_bytes(c.try_into().expect("2 bytes")))
        .collect())
}

fn f64s(r: &mut Reader, n: usize) -> Result<Vec<f64>> {
    let b = r.bytes(n.checked_mul(8).ok_or_else(|| r.error("length overflow"))?)?;
    Ok(b.chunks_exact(8)
        .map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes")))
        .collect())
}

/// Check CSR offsets: start at 0, never decrease, end at `len`.
fn valid_offsets(offsets: &[u32], len: usize) -> bool {
    offsets.first() == Some(&0)
        && offsets.windows(2).all(|w| w[0] <= w[1])
        && *offsets.last().unwrap() as usize == len
}

/// Read a flow network from `path`, validating the header, checksum and every array.
pub fn read_flow(path: &Path) -> Result<FlowNetwork> {
    let mut r = Reader::open(path, MAGIC, VERSION, "flow")?;
    let system = r.config.build()?;
    let spread = match (r.u32()?, r.u32()?) {
        (0, _) => SpreadMode::None,
        (1, iters) => SpreadMode::Proportional { iters },
        (2, sweeps) => SpreadMode::Balanced { sweeps },
        (m, _) => return Err(r.error(format!("unknown spread mode {m}"))),
    };
    let levels = crate::levelset::read_levels(&mut r, system.steps)?;
    crate::levelset::check_levels(&system, &levels).map_err(|m| r.error(m))?;
    let levelsets = LevelSets { system, levels };
    let nt = r.count(1)?;
    if nt != levelsets.steps() {
        return Err(r.error(format!(
            "{nt} transitions stored for {} levels",
            levelsets.levels.len()
        )));
    }
    let na = levelsets.system.action_count();
    let mut transitions = Vec::with_capacity(nt);
    for t in 0..nt {
        let n = r.count(4)?;
        let m = r.count(8)?;
        let k = r.count(4)?;
        if n != levelsets.levels[t].len() {
            return Err(r.error(format!(
                "transition {t}: {n} cells, L_{t} has a different size"
            )));
        }
        let offsets = u32s(&mut r, n + 1)?;
        let targets = u32s(&mut r, m)?;
        let flow = f64s(&mut r, m)?;
        let action_offsets = u32s(&mut r, m + 1)?;
        let action_ids = u16s(&mut r, k)?;
        let action_counts = u16s(&mut r, k)?;
        let value = r.f64()?;
        let n_to = levelsets.levels[t + 1].len();
        let bad = if !valid_offsets(&offsets, m) || !valid_offsets(&action_offsets, k) {
            Some("inconsistent offsets")
        } else if targets.iter().any(|&v| v as usize >= n_to) {
            Some("an arc target lies outside the next level")
        } else if action_ids.iter().any(|&a| a as usize >= na) {
            Some("an action index exceeds the action count")
        } else if action_counts.contains(&0) {
            Some("an action count is zero")
        } else if action_offsets.windows(2).any(|w| w[0] == w[1]) {
            Some("an arc has no actions")
        } else if flow.iter().any(|f| !f.is_finite() || *f < 0.0) {
            Some("a flow is negative or not finite")
        } else {
            None
        };
        if let Some(msg) = bad {
            return Err(r.error(format!("transition {t}: {msg}")));
        }
        let mut tr = Transition {
            offsets,
            targets,
            flow,
            action_offsets,
            action_ids,
            action_counts,
            value,
            ..Default::default()
        };
        tr.refresh(n_to);
        let sum: f64 = tr.flow.iter().sum();
        if !value.is_finite()
            || value < 0.0
            || value > tr.live_from as f64 * tr.live_to as f64
            || (spread == SpreadMode::None && sum != value)
        {
            return Err(r.error(format!(
                "transition {t}: stored flow value {value} does not fit the arcs (sum {sum})"
            )));
        }
        transitions.push(tr);
    }
    r.done()?;
    Ok(FlowNetwork {
        levelsets,
        transitions,
        spread,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::resolve;
    use crate::flow::FlowOptions;

    #[test]
    fn roundtrip_and_corruption() {
        let sys = resolve("ks-coarse").unwrap().with_steps(4);
        let ls = LevelSets::compute(&sys, false).unwrap();
        let net = FlowNetwork::build(&ls, &FlowOptions::default(), false).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("net.flow");
        write_flow(&net, &p).unwrap();
        let back = read_flow(&p).unwrap();
        assert_eq!(back, net);
        // Self-contained: the read network samples exactly like the original.
        use crate::sampler::Sampler;
        let a = crate::flow::FlowSampler::new(&net)
            .sample(500, 4, 5)
            .unwrap();
        let b = crate::flow::FlowSampler::new(&back)
            .sample(500, 4, 5)
            .unwrap();
        assert_eq!(a, b);
        let options = FlowOptions {
            spread: crate::flow::SpreadMode::Balanced { sweeps: 3 },
        };
        let balanced = FlowNetwork::build(&ls, &options, false).unwrap();
        write_flow(&balanced, &p).unwrap();
        assert_eq!(read_flow(&p).unwrap(), balanced);
        write_flow(&net, &p).unwrap();

        let good = std::fs::read(&p).unwrap();
        let mut bytes = good.clone();
        let mid = bytes.len() / 2;
        bytes[mid] ^= 0xff;
        std::fs::write(&p, &bytes).unwrap();
        let e = read_flow(&p).unwrap_err().to_string();
        assert!(e.contains("checksum"), "{e}");

        std::fs::write(&p, &good[..good.len() - 100]).unwrap();
        assert!(read_flow(&p).is_err());

        std::fs::write(&p, b"not a flow file at all, really not").unwrap();
        let e = read_flow(&p).unwrap_err().to_string();
        assert!(e.contains("not a cuniform flow"), "{e}");

        // A level-set file is not a flow file.
        let lp = dir.path().join("ls.bin");
        crate::levelset::write_levelsets(&ls, &lp).unwrap();
        assert!(read_flow(&lp)
            .unwrap_err()
            .to_string()
            .contains("not a cuniform flow"));

        // Well-formed files with inconsistent contents are rejected by name.
        let mut bad = net.clone();
        bad.transitions[1].targets[0] = 1_000_000;
        write_flow(&bad, &p).unwrap();
        let e = read_flow(&p).unwrap_err().to_string();
        assert!(e.contains("outside the next level"), "{e}");
        let mut bad = net.clone();
        bad.transitions[2].action_ids[0] = 500;
        write_flow(&bad, &p).unwrap();
        let e = read_flow(&p).unwrap_err().to_string();
        assert!(e.contains("action index"), "{e}");
        let mut bad = net.clone();
        bad.transitions[2].value += 1.0;
        write_flow(&bad, &p).unwrap();
        let e = read_flow(&p).unwrap_err().to_string();
        assert!(e.contains("flow value"), "{e}");

        // A wrong version is named.
        let mut bytes = good.clone();
        bytes[8] = 9;
        let end = bytes.len() - 8;
        let h = crate::fileio::fnv1a(&bytes[..end]);
        bytes[end..].copy_from_slice(&h.to_le_bytes());
        std::fs::write(&p, &bytes).unwrap();
        assert!(read_flow(&p).unwrap_err().to_string().contains("version 9"));
    }
}
