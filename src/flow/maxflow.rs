//! Maximum flow on one transition's bipartite network.
//!
//! The network is `source -> u` (capacity `src_cap[u]`), `u -> v` for every arc (unbounded) and
//! `v -> sink` (capacity `sink_cap[v]`). The solver is Dinic's algorithm specialised to this shape:
//! the residual graph is never materialised. A left node's residual arcs are its CSR arcs (always
//! open, the middle capacity being unbounded); a right node's are the sink (if it has spare
//! capacity) and the reverse of every incoming arc that carries flow. Each phase runs a BFS from
//! all left nodes with spare source capacity to label levels, then an iterative DFS with
//! current-arc pointers pushes a blocking flow. A greedy pass seeds the flow first, so the phases
//! only have to repair what it got wrong.
//!
//! Why hand-written: no maintained crate scales to these graphs. `petgraph::algo::dinics` took
//! 13.5 s on a 40k-node / 240k-edge layered graph, `pathfinding`'s Edmonds-Karp more than ten
//! minutes, and `rs-graph` is GPL and unmaintained. The KS paper grid has transitions with
//! ~250k right nodes and millions of arcs. Specialising also avoids storing a general residual
//! graph (an edge, its reverse and a capacity per arc): the only per-arc state is the flow.

/// A max-flow solution: the flow on every arc and the total flow value.
#[derive(Debug, Clone, PartialEq)]
pub struct MaxFlow {
    /// Flow on each arc, in CSR order.
    pub flow: Vec<u32>,
    /// Total flow from source to sink.
    pub value: u64,
    /// Flow value after the greedy seed, before any Dinic phase.
    pub greedy_value: u64,
    /// Number of Dinic phases (BFS + blocking flow) run.
    pub phases: u32,
}

const INF: u32 = u32::MAX;

/// Maximum flow of the bipartite network described in the module docs.
///
/// `offsets` (length `src_cap.len() + 1`) and `targets` are the arcs in CSR form; every target
/// must be `< sink_cap.len()`. Parallel arcs are allowed.
pub fn max_flow(offsets: &[u32], targets: &[u32], src_cap: &[u32], sink_cap: &[u32]) -> MaxFlow {
    let nl = src_cap.len();
    let nr = sink_cap.len();
    assert_eq!(offsets.len(), nl + 1, "offsets length");
    assert_eq!(
        *offsets.last().unwrap() as usize,
        targets.len(),
        "offsets end"
    );
    let ne = targets.len();
    let mut flow = vec![0u32; ne];
    let mut out_l = vec![0u32; nl];
    let mut in_r = vec![0u32; nr];

    // Greedy seed: each left node splits its capacity evenly over the arcs whose sinks still
    // have room (repeating while both remain), so that sinks fill gradually and few sources are
    // stranded behind full sinks.
    // (Measured on the KS paper grid: a little less greedy flow than first-fit, but fewer Dinic
    // phases and ~15 % less time.)
    for u in 0..nl {
        let mut rem = src_cap[u];
        let arcs = offsets[u] as usize..offsets[u + 1] as usize;
        while rem > 0 {
            let open = targets[arcs.clone()]
                .iter()
                .filter(|&&v| in_r[v as usize] < sink_cap[v as usize])
                .count() as u32;
            if open == 0 {
                break;
            }
            let share = rem.div_ceil(open);
            for e in arcs.clone() {
                let v = targets[e] as usize;
                let take = share.min(rem).min(sink_cap[v] - in_r[v]);
                flow[e] += take;
                in_r[v] += take;
                rem -= take;
            }
        }
        out_l[u] = src_cap[u] - rem;
    }

    // From here on the flow lives in incoming order: the arcs into each right node are a
    // contiguous CSR slice holding their source and flow, so the reverse scans (the hot loop)
    // read memory sequentially. Forward arcs need no flow lookup (they are unbounded); `pos_in`
    // maps an arc to its incoming slot for augmentation.
    let mut in_off = vec![0u32; nr + 1];
    for &v in targets {
        in_off[v as usize + 1] += 1;
    }
    for j in 0..nr {
        in_off[j + 1] += in_off[j];
    }
    let mut fill = in_off.clone();
    let mut in_src = vec![0u32; ne];
    let mut pos_in = vec![0u32; ne];
    let mut flow_in = vec![0u32; ne];
    for u in 0..nl {
        for e in offsets[u] as usize..offsets[u + 1] as usize {
            let v = targets[e] as usize;
            let k = fill[v] as usize;
            fill[v] += 1;
            in_src[k] = u as u32;
            pos_in[e] = k as u32;
            flow_in[k] = flow[e];
        }
    }
    drop(fill);
    drop(flow);
    let greedy_value = in_r.iter().map(|&x| x as u64).sum();
    let mut phases = 0;

    // Levels: left node u is index u, right node v is nl + v.
    let mut level = vec![INF; nl + nr];
    let mut cur = vec![0u32; nl + nr];
    let mut queue: Vec<u32> = Vec::with_capacity(nl + nr);
    // DFS path: the nodes visited and the incoming slot of the arc taken into each.
    let mut path_nodes: Vec<u32> = Vec::new();
    let mut path_arcs: Vec<u32> = Vec::new();

    loop {
        // BFS from every left node with spare source capacity.
        level.fill(INF);
        queue.clear();
        for u in 0..nl {
            if out_l[u] < src_cap[u] {
                level[u] = 0;
                queue.push(u as u32);
            }
        }
        let mut sink_level = INF;
        let mut head = 0;
        while head < queue.len() {
            let x = queue[head] as usize;
            head += 1;
            let lx = level[x];
            if lx >= sink_level {
                continue;
            }
            if x < nl {
                for &t in &targets[offsets[x] as usize..offsets[x + 1] as usize] {
                    let y = nl + t as usize;
                    if level[y] == INF {
                        level[y] = lx + 1;
                        let v = y - nl;
                        if in_r[v] < sink_cap[v] && sink_level == INF {
                            sink_level = lx + 1;
                        }
                        queue.push(y as u32);
                    }
                }
            } else {
                let v = x - nl;
                let r = in_off[v] as usize..in_off[v + 1] as usize;
                for (&u, &f) in in_src[r.clone()].iter().zip(&flow_in[r]) {
                    if f > 0 {
                        let u = u as usize;
                        if level[u] == INF {
                            level[u] = lx + 1;
                            queue.push(u as u32);
                        }
                    }
                }
            }
        }
        if sink_level == INF {
            break;
        }
        phases += 1;

        // Blocking flow by DFS with current-arc pointers, restarting from the root after each
        // augmentation.
        cur[..nl].copy_from_slice(&offsets[..nl]);
        cur[nl..].copy_from_slice(&in_off[..nr]);
        for root in 0..nl {
            if level[root] != 0 {
                continue;
            }
            while out_l[root] < src_cap[root] && level[root] != INF {
                path_nodes.clear();
                path_arcs.clear();
                path_nodes.push(root as u32);
                // Advance until the sink is reached or the root is exhausted.
                let reached = loop {
                    let x = *path_nodes.last().unwrap() as usize;
                    let lx = level[x];
                    if x >= nl && lx == sink_level {
                        let v = x - nl;
                        if in_r[v] < sink_cap[v] {
                            break true;
                        }
                    }
                    let mut next = None;
                    if lx < sink_level {
                        if x < nl {
                            let end = offsets[x + 1];
                            while cur[x] < end {
                                let e = cur[x] as usize;
                                let y = nl + targets[e] as usize;
                                if level[y] == lx + 1 {
                                    next = Some((y, pos_in[e] as usize));
                                    break;
                                }
                                cur[x] += 1;
                            }
                        } else {
                            let v = x - nl;
                            let end = in_off[v + 1];
                            while cur[x] < end {
                                let k = cur[x] as usize;
                                let y = in_src[k] as usize;
                                if flow_in[k] > 0 && level[y] == lx + 1 {
                                    next = Some((y, k));
                                    break;
                                }
                                cur[x] += 1;
                            }
                        }
                    }
                    match next {
                        Some((y, e)) => {
                            path_nodes.push(y as u32);
                            path_arcs.push(e as u32);
                        }
                        None => {
                            // Dead end: remove it from this phase's level graph and retreat.
                            level[x] = INF;
                            path_nodes.pop();
                            if path_arcs.pop().is_none() {
                                break false;
                            }
                            // The parent's current arc pointed here; skip it.
                            let p = *path_nodes.last().unwrap() as usize;
                            cur[p] += 1;
                        }
                    }
                };
                if !reached {
                    break;
                }
                // Bottleneck: source residual, reverse arcs' flow, sink residual.
                let last = *path_nodes.last().unwrap() as usize - nl;
                let mut d = (src_cap[root] - out_l[root]).min(sink_cap[last] - in_r[last]);
                for (i, &e) in path_arcs.iter().enumerate() {
                    if i % 2 == 1 {
                        d = d.min(flow_in[e as usize]);
                    }
                }
                out_l[root] += d;
                in_r[last] += d;
                for (i, &e) in path_arcs.iter().enumerate() {
                    if i % 2 == 0 {
                        flow_in[e as usize] += d;
                    } else {
                        flow_in[e as usize] -= d;
                    }
                }
            }
        }
    }

    let value = in_r.iter().map(|&x| x as u64).sum();
    let flow = pos_in.iter().map(|&k| flow_in[k as usize]).collect();
    MaxFlow {
        flow,
        value,
        greedy_value,
        phases,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Edmonds-Karp on a dense capacity matrix: the brute-force reference.
    fn edmonds_karp(cap: &mut [Vec<i64>], s: usize, t: usize) -> i64 {
        let n = cap.len();
        let mut total = 0;
        loop {
            let mut prev = vec![usize::MAX; n];
            prev[s] = s;
            let mut q = std::collections::VecDeque::from([s]);
            while let Some(x) = q.pop_front() {
                for y in 0..n {
                    if prev[y] == usize::MAX && cap[x][y] > 0 {
                        prev[y] = x;
                        q.push_back(y);
                    }
                }
            }
            if prev[t] == usize::MAX {
                return total;
            }
            let mut d = i64::MAX;
            let mut y = t;
            while y != s {
                d = d.min(cap[prev[y]][y]);
                y = prev[y];
            }
            let mut y = t;
            while y != s {
                cap[prev[y]][y] -= d;
                cap[y][prev[y]] += d;
                y = prev[y];
            }
            total += d;
        }
    }

    fn csr(nl: usize, arcs: &[(usize, usize)]) -> (Vec<u32>, Vec<u32>) {
        let mut offsets = vec![0u32; nl + 1];
        let mut sorted = arcs.to_vec();
        sorted.sort_by_key(|a| a.0);
        for &(u, _) in &sorted {
            offsets[u + 1] += 1;
        }
        for i in 0..nl {
            offsets[i + 1] += offsets[i];
        }
        (offsets, sorted.iter().map(|a| a.1 as u32).collect())
    }

    fn check(nl: usize, nr: usize, arcs: &[(usize, usize)], src: &[u32], sink: &[u32]) {
        let (offsets, targets) = csr(nl, arcs);
        let mf = max_flow(&offsets, &targets, src, sink);
        // Feasibility and conservation.
        let mut in_r = vec![0u64; nr];
        for u in 0..nl {
            let range = offsets[u] as usize..offsets[u + 1] as usize;
            let out: u64 = mf.flow[range.clone()].iter().map(|&f| f as u64).sum();
            assert!(out <= src[u] as u64);
            for e in range {
                in_r[targets[e] as usize] += mf.flow[e] as u64;
            }
        }
        for v in 0..nr {
            assert!(in_r[v] <= sink[v] as u64);
        }
        assert_eq!(in_r.iter().sum::<u64>(), mf.value);
        // Optimality against Edmonds-Karp.
        let n = nl + nr + 2;
        let (s, t) = (nl + nr, nl + nr + 1);
        let mut cap = vec![vec![0i64; n]; n];
        let big: i64 = src.iter().map(|&c| c as i64).sum::<i64>() + 1;
        for u in 0..nl {
            cap[s][u] = src[u] as i64;
        }
        for v in 0..nr {
            cap[nl + v][t] = sink[v] as i64;
        }
        for &(u, v) in arcs {
            cap[u][nl + v] = big;
        }
        assert_eq!(edmonds_karp(&mut cap, s, t) as u64, mf.value);
    }

    #[test]
    fn small_cases() {
        check(1, 1, &[(0, 0)], &[5], &[3]);
        check(2, 2, &[(0, 0), (0, 1), (1, 0)], &[2, 2], &[2, 2]);
        check(3, 2, &[], &[1, 1, 1], &[1, 1]);
        // Greedy sends u0 to v0; the optimum reroutes it through v1.
        check(2, 2, &[(0, 0), (0, 1), (1, 0)], &[1, 1], &[1, 1]);
    }

    proptest! {
        #[test]
        fn matches_edmonds_karp(
            nl in 1usize..7,
            nr in 1usize..7,
            raw in proptest::collection::vec((0usize..7, 0usize..7), 0..25),
            src in proptest::collection::vec(0u32..12, 7),
            sink in proptest::collection::vec(0u32..12, 7),
        ) {
            let arcs: Vec<(usize, usize)> =
                raw.into_iter().map(|(u, v)| (u % nl, v % nr)).collect();
            check(nl, nr, &arcs, &src[..nl], &sink[..nr]);
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        #[test]
        fn matches_edmonds_karp_larger(
            nl in 5usize..30,
            nr in 5usize..30,
            raw in proptest::collection::vec((0usize..30, 0usize..30), 10..150),
            src in proptest::collection::vec(0u32..1000, 30),
            sink in proptest::collection::vec(0u32..1000, 30),
        ) {
            let arcs: Vec<(usize, usize)> =
                raw.into_iter().map(|(u, v)| (u % nl, v % nr)).collect();
            check(nl, nr, &arcs, &src[..nl], &sink[..nr]);
        }
    }
}
