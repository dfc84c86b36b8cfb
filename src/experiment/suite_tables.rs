//! Markdown tables of closed-loop experiment results: per (group, method) figures and the
//! paper's Table I / Table II layouts.

use super::episodes::{EpisodeRow, Results};
use super::stats::{differ, rate_with_interval, wilson, Z95};
use crate::scenario::barn;
use std::collections::BTreeMap;
use std::fmt::Write;

#[derive(Default)]
struct Agg {
    n: usize,
    ok: usize,
    collisions: usize,
    time: f64,
    length: f64,
    score: f64,
    ctrl_ms: f64,
}

/// The paper's layouts: Table I (sudden obstacles: success rate averaged over every environment
/// and threshold, and at the 0.5 m threshold, per method and K) and Table II (BARN: success
/// rate and mean path length of successes per difficulty group, and over all worlds).
pub fn paper_layout(res: &Results) -> Option<String> {
    let mut by: BTreeMap<String, Vec<&EpisodeRow>> = BTreeMap::new();
    for r in &res.rows {
        by.entry(r.method.clone()).or_default().push(r);
    }
    let rate = |rows: &[&EpisodeRow]| -> String {
        rate_with_interval(rows.iter().filter(|r| r.success()).count(), rows.len())
    };
    let mut s = String::new();
    match res.experiment.as_str() {
        "dynamic" => {
            s.push_str("| method | success (all environments and thresholds) | success at threshold 0.5 m | episodes |\n|---|---|---|---|\n");
            for (m, rows) in &by {
                let half: Vec<&EpisodeRow> = rows
                    .iter()
                    .copied()
                    .filter(|r| r.scenario.ends_with("-t0.50"))
                    .collect();
                let _ = writeln!(
                    s,
                    "| {m} | {} | {} | {} |",
                    rate(rows),
                    rate(&half),
                    rows.len()
                );
            }
        }
        "barn" => {
            s.push_str("| method | SR easy | SR medium | SR hard | length easy (m) | length medium (m) | length hard (m) | SR all |\n|---|---|---|---|---|---|---|---|\n");
            for (m, rows) in &by {
                let group = |g: &str| -> Vec<&EpisodeRow> {
                    rows.iter()
                        .copied()
                        .filter(|r| barn::world_index(&r.scenario).map(barn::difficulty) == Some(g))
                        .collect()
                };
                let length = |rows: &[&EpisodeRow]| -> String {
                    let ok: Vec<f64> = rows
                        .iter()
                        .filter(|r| r.success())
                        .map(|r| r.path_length)
                        .collect();
                    if ok.is_empty() {
                        "-".into()
                    } else {
                        format!("{:.1}", ok.iter().sum::<f64>() / ok.len() as f64)
                    }
                };
                let (e, md, h) = (group("easy"), group("medium"), group("hard"));
                let _ = writeln!(
                    s,
                    "| {m} | {} | {} | {} | {} | {} | {} | {} |",
                    rate(&e),
                    rate(&md),
                    rate(&h),
                    length(&e),
                    length(&md),
                    length(&h),
                    rate(rows)
                );
            }
        }
        "c2c" => {
            let mut goals: Vec<String> = res
                .rows
                .iter()
                .map(|r| r.scenario.clone())
                .collect::<std::collections::BTreeSet<_>>()
                .into_iter()
                .collect();
            // The paper's order: full circle first.
            goals.sort_by_key(|g| (!g.ends_with("full_circle"), g.clone()));
            let _ = writeln!(
                s,
                "Successes out of the trials (mean time to goal of the successes, s).\n\n| method | {} |\n|---|{}",
                goals.join(" | "),
                "---|".repeat(goals.len())
            );
            for (m, rows) in &by {
                let cells: Vec<String> = goals
                    .iter()
                    .map(|g| {
                        let rs: Vec<&&EpisodeRow> =
                            rows.iter().filter(|r| &r.scenario == g).collect();
                        let ok: Vec<f64> =
                            rs.iter().filter(|r| r.success()).map(|r| r.time).collect();
                        if ok.is_empty() {
                            format!("0/{}", rs.len())
                        } else {
                            format!(
                                "{}/{} ({:.1})",
                                ok.len(),
                                rs.len(),
                                ok.iter().sum::<f64>() / ok.len() as f64
                            )
                        }
                    })
                    .collect();
                let _ = writeln!(s, "| {m} | {} |", cells.join(" | "));
            }
        }
        _ => return None,
    }
    Some(s)
}

/// Markdown tables of an experiment's rows: per (group, method) success counts or rates, mean
/// time and path length of successes, and (BARN) the mean challenge score; then the paper's
/// layout where there is one.
pub fn table(res: &Results) -> String {
    let mut s = detail_table(res);
    if let Some(p) = paper_layout(res) {
        let _ = write!(s, "\n## In the paper's layout\n\n{p}");
    }
    if let Some(a) = ablation_table(res) {
        let _ = write!(s, "\n## Bank ablation\n\n{a}");
    }
    if let Some(p) = passage_table(res) {
        let _ = write!(s, "\n## By narrowest passage\n\n{p}");
    }
    s
}

/// Layouts whose narrowest passage is below this (m) count as narrow in [`passage_table`]:
/// about three widths of the paper's car, which needs more than its width to turn.
pub const NARROW_PASSAGE: f64 = 1.0;

/// Sudden obstacles by layout difficulty: per method, the success rate (95 % Wilson interval)
/// over the layouts whose narrowest passage ([`crate::scenario::dynamic::narrowest_passage`])
/// is below [`NARROW_PASSAGE`] and over the others, with the narrow layouts listed. `None`
/// for other experiments.
pub fn passage_table(res: &Results) -> Option<String> {
    use crate::scenario::dynamic::passage_of;
    if res.experiment != "dynamic" {
        return None;
    }
    let mut widths: BTreeMap<String, f64> = BTreeMap::new();
    let mut by: BTreeMap<&str, [(usize, usize); 2]> = BTreeMap::new();
    for r in &res.rows {
        let layout = r
            .scenario
            .rsplit_once("-t")
            .map_or(&r.scenario[..], |(l, _)| l);
        let Some(w) = passage_of(&r.scenario) else {
            continue;
        };
        widths.insert(layout.to_string(), w);
        let e = &mut by.entry(&r.method).or_default()[usize::from(w >= NARROW_PASSAGE)];
        e.0 += usize::from(r.success());
        e.1 += 1;
    }
    if by.is_empty() {
        return None;
    }
    let narrow: Vec<String> = widths
        .iter()
        .filter(|(_, &w)| w < NARROW_PASSAGE)
        .map(|(l, w)| format!("{} {w:.2} m", l.trim_start_matches("dynamic/")))
        .collect();
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{} of {} layouts have a narrowest passage below {NARROW_PASSAGE} m (the widest disc that \
         fits between the obstacles and the walls on the best route; the car is 0.30 m wide): {}.\n",
        narrow.len(),
        widths.len(),
        narrow.join(", ")
    );
    let _ = writeln!(
        s,
        "| method | narrowest passage < {NARROW_PASSAGE} m | >= {NARROW_PASSAGE} m |\n|---|---|---|"
    );
    for (m, [a, b]) in &by {
        let _ = writeln!(
            s,
            "| {m} | {} | {} |",
            rate_with_interval(a.0, a.1),
            rate_with_interval(b.0, b.1)
        );
    }
    Some(s)
}

/// The report group of a row: the BARN difficulty, the sudden-obstacle threshold, or the
/// scenario (C2C goals).
fn group_of(experiment: &str, r: &EpisodeRow) -> String {
    match experiment {
        "barn" => barn::world_index(&r.scenario)
            .map_or("unknown world", barn::difficulty)
            .to_string(),
        "dynamic" => r
            .scenario
            .rsplit_once("-t")
            .map(|(_, t)| format!("threshold {t} m"))
            .unwrap_or_default(),
        _ => r.scenario.clone(),
    }
}

/// The order of report groups: BARN difficulties easy, medium, hard, then the others
/// (thresholds, C2C goals) by name.
fn group_rank(g: &str) -> u8 {
    match g {
        "easy" => 0,
        "medium" => 1,
        "hard" => 2,
        _ => 3,
    }
}

/// The bank sources of the ablation table's columns after the run's own bank.
const ABLATION_COLUMNS: [&str; 4] = ["flow", "flow-balanced", "uniform", "none"];

/// The bank ablation (methods named `KIND+SOURCE/...`, see
/// [`super::suite::ablation_methods`]): per CU method and group (and over all groups), the
/// success rate with its 95 % Wilson interval for the run's own bank (`KIND/...`) and each
/// ablation source; `*` marks a rate significantly different from the own bank's
/// (Newcombe). `None` without ablation rows.
pub fn ablation_table(res: &Results) -> Option<String> {
    if !res.rows.iter().any(|r| r.method.contains('+')) {
        return None;
    }
    // (kind, rest of the name) -> source -> group -> (successes, episodes).
    type Cells = BTreeMap<String, BTreeMap<String, (usize, usize)>>;
    let mut by: BTreeMap<(String, String), Cells> = BTreeMap::new();
    for r in &res.rows {
        let (head, rest) = r.method.split_once('/').unwrap_or((r.method.as_str(), ""));
        let (kind, src) = head.split_once('+').unwrap_or((head, ""));
        if !kind.starts_with("cu_") {
            continue;
        }
        let cells = by
            .entry((kind.to_string(), rest.to_string()))
            .or_default()
            .entry(src.to_string())
            .or_default();
        for g in [group_of(&res.experiment, r), "all".to_string()] {
            let c = cells.entry(g).or_default();
            c.0 += usize::from(r.success());
            c.1 += 1;
        }
    }
    let mut s = String::from(
        "Success rate [95 % Wilson interval] of each CU method with its bank from the run's \
         `--bank` (the shipped Neural C-Uniform model by default), from flow C-Uniform, from \
         the balanced flow, from uniformly random actions (no C-Uniform), and with no bank \
         (`none`: plain MPPI or log-MPPI with all K samples). `*`: significantly different \
         from the own bank's rate (Newcombe's 95 % interval for the difference excludes 0).\n\n",
    );
    let _ = writeln!(
        s,
        "| method | group | own bank | {} |\n|---|---|---|{}",
        ABLATION_COLUMNS.join(" | "),
        "---|".repeat(ABLATION_COLUMNS.len())
    );
    for ((kind, rest), cells) in &by {
        let Some(own) = cells.get("") else { continue };
        let mut groups: Vec<&String> = own.keys().collect();
        // In the detail table's order, "all" last.
        groups.sort_by_key(|g| (g.as_str() == "all", group_rank(g), g.to_string()));
        for g in groups {
            let (bo, bn) = own[g];
            let cell = |src: &str| -> String {
                match cells.get(src).and_then(|c| c.get(g)) {
                    Some(&(ok, n)) => {
                        let mark = if !src.is_empty() && differ(bo, bn, ok, n) {
                            " *"
                        } else {
                            ""
                        };
                        format!("{}{mark}", rate_with_interval(ok, n))
                    }
                    None => "-".into(),
                }
            };
            let cols: Vec<String> = ABLATION_COLUMNS.iter().map(|c| cell(c)).collect();
            let _ = writeln!(
                s,
                "| {kind}/{rest} | {g} | {} | {} |",
                cell(""),
                cols.join(" | ")
            );
        }
    }
    s.push_str(&paired_ablation(res));
    Some(s)
}

/// The ablation's paired comparison: every episode of a CU method with the run's own bank
/// against the same scenario, trial and settings with each other source, pooled over the CU
/// methods, with the exact McNemar p-value (more power than comparing two rates per method).
fn paired_ablation(res: &Results) -> String {
    // (scenario, trial, kind, rest) -> source -> success.
    let mut by: BTreeMap<(&str, usize, &str, &str), BTreeMap<&str, bool>> = BTreeMap::new();
    for r in &res.rows {
        let (head, rest) = r.method.split_once('/').unwrap_or((r.method.as_str(), ""));
        let (kind, src) = head.split_once('+').unwrap_or((head, ""));
        if kind.starts_with("cu_") {
            by.entry((r.scenario.as_str(), r.trial, kind, rest))
                .or_default()
                .insert(src, r.success());
        }
    }
    let mut s = String::from(
        "\nPaired over every CU method: each episode with the own bank against the same \
         scenario, trial and settings with the other source. Pairs where only one of the two \
         succeeded decide; p is the two-sided exact McNemar test. The pairs of one scenario \
         share its difficulty across methods, so p is a guide, not a strict test.\n\n\
         | source | pairs | own bank only | source only | p |\n|---|---|---|---|---|\n",
    );
    for src in ABLATION_COLUMNS {
        let (mut pairs, mut own_only, mut src_only) = (0, 0, 0);
        for cells in by.values() {
            if let (Some(&a), Some(&b)) = (cells.get(""), cells.get(src)) {
                pairs += 1;
                own_only += usize::from(a && !b);
                src_only += usize::from(b && !a);
            }
        }
        if pairs > 0 {
            let p = super::stats::mcnemar_exact(own_only, src_only);
            let p = if p < 1e-4 {
                "< 0.0001".to_string()
            } else {
                format!("{p:.4}")
            };
            let _ = writeln!(s, "| {src} | {pairs} | {own_only} | {src_only} | {p} |");
        }
    }
    s
}

fn detail_table(res: &Results) -> String {
    let barn_data = if res.experiment == "barn" {
        barn::Barn::shipped().ok()
    } else {
        None
    };
    let group_of = |r: &EpisodeRow| group_of(&res.experiment, r);
    // BARN groups in difficulty order; other groups alphabetically.
    let rank = group_rank;
    let mut agg: BTreeMap<(u8, String, String), Agg> = BTreeMap::new();
    for r in &res.rows {
        let g = group_of(r);
        let a = agg.entry((rank(&g), g, r.method.clone())).or_default();
        a.n += 1;
        a.ctrl_ms += r.control_median_ms;
        if r.outcome == crate::sim::Outcome::Collision {
            a.collisions += 1;
        }
        if r.success() {
            a.ok += 1;
            a.time += r.time;
            a.length += r.path_length;
        }
        if let Some(b) = &barn_data {
            if let Some(w) = barn::world_index(&r.scenario).and_then(|i| b.worlds.get(i)) {
                a.score += barn::score(r.success(), r.time, w.optimal_time);
            }
        }
    }
    let mut s = String::new();
    let _ = writeln!(
        s,
        "# {} ({} episodes, shard {})\n",
        res.experiment,
        res.rows.len(),
        res.shard
    );
    let score_col = barn_data.is_some();
    let _ = write!(s, "| group | method | success | rate | 95 % interval | collisions | mean time of successes (s) | mean path length (m) | median control step (ms) |");
    if score_col {
        s.push_str(" BARN score |");
    }
    s.push('\n');
    s.push_str("|---|---|---|---|---|---|---|---|---|");
    if score_col {
        s.push_str("---|");
    }
    s.push('\n');
    for ((_, g, m), a) in &agg {
        let mean = |v: f64, n: usize| {
            if n > 0 {
                format!("{:.2}", v / n as f64)
            } else {
                "-".into()
            }
        };
        let (lo, hi) = wilson(a.ok, a.n, Z95);
        let _ = write!(
            s,
            "| {g} | {m} | {}/{} | {:.2} | {lo:.2}-{hi:.2} | {} | {} | {} | {:.2} |",
            a.ok,
            a.n,
            a.ok as f64 / a.n as f64,
            a.collisions,
            mean(a.time, a.ok),
            mean(a.length, a.ok),
            a.ctrl_ms / a.n as f64
        );
        if score_col {
            let _ = write!(s, " {:.3} |", a.score / a.n as f64);
        }
        s.push('\n');
    }
    s.push_str(&significance(&agg));
    s
}

/// Per group, the best success rate, the methods that reach it, and the methods significantly
/// below it at the 95 % level (Newcombe's interval for the difference excludes 0); the others
/// cannot be ranked below the best with this many episodes.
fn significance(agg: &BTreeMap<(u8, String, String), Agg>) -> String {
    /// A method's name, successes and episodes in one group.
    type Tally<'a> = (&'a str, usize, usize);
    let mut groups: BTreeMap<(u8, &str), Vec<Tally<'_>>> = BTreeMap::new();
    for ((rank, g, m), a) in agg {
        groups
            .entry((*rank, g.as_str()))
            .or_default()
            .push((m.as_str(), a.ok, a.n));
    }
    let mut s = String::from(
        "\nIntervals are 95 % Wilson score intervals. Per group: the best success rate, and the \
         methods significantly below it (Newcombe's 95 % interval for the difference excludes \
         0); every other method is within the noise of the best.\n\n",
    );
    for ((_, g), ms) in &groups {
        let rate = |&(_, ok, n): &Tally<'_>| ok as f64 / n.max(1) as f64;
        let best = ms.iter().map(rate).fold(f64::NEG_INFINITY, f64::max);
        let top: Vec<&Tally<'_>> = ms.iter().filter(|m| rate(m) == best).collect();
        let (_, bo, bn) = *top[0];
        let below: Vec<String> = ms
            .iter()
            .filter(|m| rate(m) < best && differ(bo, bn, m.1, m.2))
            .map(|m| format!("{} ({}/{})", m.0, m.1, m.2))
            .collect();
        let label = if g.is_empty() { "all" } else { g };
        let _ = writeln!(
            s,
            "- {label}: best {bo}/{bn} ({}); significantly below: {}",
            top.iter().map(|m| m.0).collect::<Vec<_>>().join(", "),
            if below.is_empty() {
                "none".to_string()
            } else {
                below.join(", ")
            }
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::Outcome;

    fn rows(method: &str, ok: usize, n: usize) -> Vec<EpisodeRow> {
        (0..n)
            .map(|t| EpisodeRow {
                experiment: "c2c".into(),
                scenario: "c2c/u_turn".into(),
                method: method.into(),
                trial: t,
                seed: 0,
                outcome: if t < ok {
                    Outcome::Success
                } else {
                    Outcome::Timeout
                },
                time: 1.0,
                path_length: 1.0,
                control_median_ms: 0.0,
                control_max_ms: 0.0,
                all_collided_ticks: 0,
            })
            .collect()
    }

    #[test]
    fn passage_table_splits_layouts_by_their_narrowest_passage() {
        use crate::scenario::dynamic::{environment, narrowest_passage};
        let at = |name: &str, ok: bool| {
            let mut r = rows("cu_mppi/s0.10/k5000/std", usize::from(ok), 1).remove(0);
            r.experiment = "dynamic".into();
            r.scenario = name.into();
            r
        };
        // n30-l8 is the narrowest layout of the 50 (0.44 m), n10-l0 a wide one.
        let narrow = environment(30, 8, 1.5);
        let wide = environment(10, 0, 0.5);
        assert!(narrowest_passage(&narrow.circles) < NARROW_PASSAGE);
        assert!(narrowest_passage(&wide.circles) >= NARROW_PASSAGE);
        let res = Results {
            experiment: "dynamic".into(),
            shard: "1/1".into(),
            rows: vec![
                at(&narrow.name, false),
                at(&wide.name, true),
                at(&wide.name, true),
            ],
        };
        let t = passage_table(&res).unwrap();
        assert!(t.starts_with("1 of 2 layouts"), "{t}");
        assert!(t.contains("n30-l8 0.44 m"), "{t}");
        assert!(
            t.contains("| cu_mppi/s0.10/k5000/std | 0.00 [0.00, 0.79] | 1.00 [0.34, 1.00] |"),
            "{t}"
        );
        assert!(passage_table(&Results {
            experiment: "c2c".into(),
            ..res
        })
        .is_none());
    }

    #[test]
    fn ablation_table_compares_each_bank_with_the_own_one() {
        let plain = Results {
            experiment: "c2c".into(),
            shard: "1/1".into(),
            rows: rows("cu_mppi/s0.10/k2500/std", 10, 10),
        };
        assert!(ablation_table(&plain).is_none());
        let mut all = plain.rows.clone();
        all.extend(rows("cu_mppi+uniform/s0.10/k2500/std", 2, 10));
        all.extend(rows("cu_mppi+none/s0.10/k2500/std", 9, 10));
        all.extend(rows("mppi/s0.10/k2500/std", 3, 10));
        let res = Results { rows: all, ..plain };
        let t = ablation_table(&res).unwrap();
        // 10/10 against 2/10 differs significantly, against 9/10 not; flow runs are absent.
        let want = "| cu_mppi/s0.10/k2500/std | all | 1.00 [0.72, 1.00] | - | - | \
                    0.20 [0.06, 0.51] * | 0.90 [0.60, 0.98] |";
        assert!(t.contains(want), "{t}");
        assert!(
            t.contains("| cu_mppi/s0.10/k2500/std | c2c/u_turn | 1.00"),
            "{t}"
        );
        assert!(!t.contains("| mppi/"), "{t}");
        assert!(table(&res).contains("## Bank ablation"));
    }
}
