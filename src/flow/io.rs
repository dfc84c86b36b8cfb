//! The flow file (`CUNFLOW\0`, version 1); the layout is documented in [`crate::flow`].

use super::{ArcSource, FlowNetwork, SpreadMode, Transition};
use crate::error::Result;
use crate::fileio::{Reader, Writer};
use crate::levelset::LevelSets;
use std::path::Path;

const MAGIC: &[u8; 8] = b"CUNFLOW\0";
const VERSION: u32 = 1;
/// Added to the stored spread code for [`ArcSource::ExactStates`].
const ARC_CODE: u32 = 16;

/// Write a solved flow network, level sets included, to `path` (atomically).
pub fn write_flow(net: &FlowNetwork, path: &Path) -> Result<()> {
    let ls = &net.levelsets;
    let mut w = Writer::new(MAGIC, VERSION, &ls.system.config);
    // The spread's code, plus ARC_CODE for exact-state arcs (files from before the arc
    // source have sub-cell arcs and read unchanged).
    let arcs = match net.arcs {
        ArcSource::SubCells => 0,
        ArcSource::ExactStates => ARC_CODE,
    };
    let (code, param) = match net.spread {
        SpreadMode::None => (0, 0),
        SpreadMode::Proportional { iters } => (1, iters),
        SpreadMode::Balanced { sweeps } => (2, sweeps),
    };
    w.u32(code + arcs);
    w.u32(param);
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

/// Check a transition's flows against the capacities of the network they were solved on
/// (see [`crate::flow`]: source -> u carries at most n_{t+1} = `live_to`, v -> sink at most
/// n_t = `live_from`, so the unbounded middle arc u -> v at most the smaller of the two):
///
/// - a maximum flow ([`SpreadMode::None`]): every arc within `min(n_t, n_{t+1})`, every cell
///   of L_t sends at most n_{t+1} and every cell of L_{t+1} receives at most n_t;
/// - proportional spreading keeps the max flow's value and outflows (up to rounding): the sum
///   equals the value and every cell of L_t sends at most n_{t+1};
/// - balanced spreading routes n_t * n_{t+1} units in all, plus one unit on some arcs of each
///   cell the sampler never reaches: no cell and no transition carries more than that plus
///   one unit per arc.
///
/// Rounding is allowed a relative 1e-9 (the spread flows are sums of many scaled terms).
fn check_capacities(
    tr: &Transition,
    spread: SpreadMode,
    n_to: usize,
) -> std::result::Result<(), String> {
    let (n_t, n_t1) = (tr.live_from as f64, tr.live_to as f64);
    let slack = |cap: f64| cap * (1.0 + 1e-9) + 1e-9;
    let total: f64 = tr.flow.iter().sum();
    let outflow_cap = match spread {
        SpreadMode::None => {
            let cap = n_t.min(n_t1);
            if let Some((e, f)) = tr.flow.iter().enumerate().find(|(_, &f)| f > cap) {
                return Err(format!(
                    "arc {e} carries {f}, above its capacity min(n_t, n_t+1) = {cap}"
                ));
            }
            let mut inflow = vec![0.0; n_to];
            for (&v, &f) in tr.targets.iter().zip(&tr.flow) {
                inflow[v as usize] += f;
            }
            if let Some((v, f)) = inflow.iter().enumerate().find(|(_, &f)| f > n_t) {
                return Err(format!(
                    "cell {v} of the next level receives {f}, above its capacity n_t = {n_t}"
                ));
            }
            n_t1
        }
        SpreadMode::Proportional { .. } => {
            if (total - tr.value).abs() > 1e-9 * tr.value.max(1.0) {
                return Err(format!(
                    "the spread flows sum to {total}, not the stored value {}",
                    tr.value
                ));
            }
            slack(n_t1)
        }
        SpreadMode::Balanced { .. } => {
            // n_t * n_{t+1} units routed, plus one unit per arc of the cells the sampler
            // never reaches (see `spread::balanced`).
            let cap = slack(n_t * n_t1 + tr.arcs() as f64);
            if total > cap {
                return Err(format!(
                    "the balanced flows sum to {total}, above n_t * n_t+1 + arcs = {cap}"
                ));
            }
            cap
        }
    };
    for u in 0..tr.cells() {
        let out: f64 = tr.flow[tr.arcs_of(u)].iter().sum();
        if out > outflow_cap {
            return Err(format!(
                "cell {u} sends {out}, above its capacity {outflow_cap}"
            ));
        }
    }
    Ok(())
}

/// Read a flow network from `path`, validating the header, checksum and every array.
pub fn read_flow(path: &Path) -> Result<FlowNetwork> {
    let mut r = Reader::open(path, MAGIC, VERSION, "flow")?;
    let system = r.config.build()?;
    let (code, param) = (r.u32()?, r.u32()?);
    let arcs = match code / ARC_CODE {
        0 => ArcSource::SubCells,
        1 => ArcSource::ExactStates,
        _ => return Err(r.error(format!("unknown spread mode {code}"))),
    };
    let spread = match code % ARC_CODE {
        0 => SpreadMode::None,
        1 => SpreadMode::Proportional { iters: param },
        2 => SpreadMode::Balanced { sweeps: param },
        _ => return Err(r.error(format!("unknown spread mode {code}"))),
    };
    if arcs == ArcSource::ExactStates && system.propagation != crate::config::Propagation::States {
        return Err(r.error("exact-state arcs on level sets without exact states"));
    }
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
        check_capacities(&tr, spread, n_to).map_err(|m| r.error(format!("transition {t}: {m}")))?;
        transitions.push(tr);
    }
    r.done()?;
    Ok(FlowNetwork {
        levelsets,
        transitions,
        spread,
        arcs,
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
            ..Default::default()
        };
        let balanced = FlowNetwork::build(&ls, &options, false).unwrap();
        write_flow(&balanced, &p).unwrap();
        assert_eq!(read_flow(&p).unwrap(), balanced);
        let options = FlowOptions {
            spread: crate::flow::SpreadMode::Proportional { iters: 5 },
            ..Default::default()
        };
        let proportional = FlowNetwork::build(&ls, &options, false).unwrap();
        write_flow(&proportional, &p).unwrap();
        assert_eq!(read_flow(&p).unwrap(), proportional);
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
        // Every flow of a transition moved onto one arc: the sum (the stored value) is kept,
        // every flow is finite and non-negative, but the arc carries more than its capacity.
        let mut bad = net.clone();
        let tr = &mut bad.transitions[2];
        let all: f64 = tr.flow.iter().sum();
        tr.flow.iter_mut().for_each(|f| *f = 0.0);
        tr.flow[0] = all;
        assert_eq!(tr.flow.iter().sum::<f64>(), tr.value);
        write_flow(&bad, &p).unwrap();
        let e = read_flow(&p).unwrap_err().to_string();
        assert!(
            e.contains("transition 2: arc 0 carries") && e.contains("capacity"),
            "{e}"
        );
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

    /// The arc source is stored with the spread: exact-state arcs read back as such, and a
    /// file that claims them for `cells` level sets, or an unknown code, is refused.
    #[test]
    fn arc_source_roundtrip() {
        let mut c = resolve("ks-coarse").unwrap().config;
        c.levelset.propagation = crate::config::Propagation::States;
        let ls = LevelSets::compute(&c.build().unwrap().with_steps(3), false).unwrap();
        let options = FlowOptions {
            spread: crate::flow::SpreadMode::Balanced { sweeps: 3 },
            arcs: ArcSource::ExactStates,
        };
        let net = FlowNetwork::build(&ls, &options, false).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("net.flow");
        write_flow(&net, &p).unwrap();
        assert_eq!(read_flow(&p).unwrap(), net);

        let cells =
            LevelSets::compute(&resolve("ks-coarse").unwrap().with_steps(3), false).unwrap();
        let mut bad = FlowNetwork::build(&cells, &FlowOptions::default(), false).unwrap();
        bad.arcs = ArcSource::ExactStates;
        write_flow(&bad, &p).unwrap();
        let e = read_flow(&p).unwrap_err().to_string();
        assert!(e.contains("exact-state arcs"), "{e}");

        // The spread code is the first word after the header (magic, version, config).
        bad.arcs = ArcSource::SubCells;
        write_flow(&bad, &p).unwrap();
        let mut bytes = std::fs::read(&p).unwrap();
        let at = 16 + u32::from_le_bytes(bytes[12..16].try_into().unwrap()) as usize;
        assert_eq!(bytes[at..at + 4], 0u32.to_le_bytes());
        bytes[at..at + 4].copy_from_slice(&(2 * ARC_CODE).to_le_bytes());
        let end = bytes.len() - 8;
        let h = crate::fileio::fnv1a(&bytes[..end]);
        bytes[end..].copy_from_slice(&h.to_le_bytes());
        std::fs::write(&p, &bytes).unwrap();
        let e = read_flow(&p).unwrap_err().to_string();
        assert!(e.contains("unknown spread mode 32"), "{e}");
    }
}
