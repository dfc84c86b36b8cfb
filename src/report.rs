//! Human-readable reports: markdown tables of the uniformity results.

use crate::metrics::UniformityReport;
use std::fmt::Write;

/// A markdown table with one row per level and, per sampler, the one-step uniformity, the
/// trajectory ratio and the in-set fraction.
pub fn uniformity_markdown(reports: &[UniformityReport]) -> String {
    let mut s = String::new();
    let steps = reports.iter().map(|r| r.steps).max().unwrap_or(0);
    s.push_str("| level | n_t |");
    for r in reports {
        let _ = write!(
            s,
            " {0} one-step | {0} trajectory | {0} in-set |",
            r.sampler
        );
    }
    s.push('\n');
    s.push_str("|---|---|");
    for _ in reports {
        s.push_str("---|---|---|");
    }
    s.push('\n');
    for t in 1..=steps {
        let n_t = reports
            .first()
            .and_then(|r| r.sizes.get(t))
            .copied()
            .unwrap_or(0);
        let _ = write!(s, "| {t} | {n_t} |");
        for r in reports {
            let cell = |v: &Vec<f64>| v.get(t - 1).map_or("-".into(), |x| format!("{x:.3}"));
            let _ = write!(
                s,
                " {} | {} | {} |",
                cell(&r.one_step),
                cell(&r.trajectory),
                cell(&r.in_set)
            );
        }
        s.push('\n');
    }
    let _ = write!(s, "| **mean** | |");
    for r in reports {
        let _ = write!(
            s,
            " **{:.3}** | **{:.3}** | {:.3} |",
            r.mean_one_step,
            r.mean_trajectory,
            crate::metrics::mean(&r.in_set)
        );
    }
    s.push('\n');
    s
}

/// A markdown table of the trajectory ratio and in-set fraction on overlapping analysis level
/// sets (sizes `sizes[t]`), per level and sampler; samplers without those figures are left out.
pub fn overlapping_markdown(reports: &[UniformityReport], sizes: &[usize]) -> String {
    let rows: Vec<(&str, &[f64], &[f64])> = reports
        .iter()
        .filter_map(|r| {
            Some((
                r.sampler.as_str(),
                r.trajectory_overlapping.as_deref()?,
                r.in_set_overlapping.as_deref()?,
            ))
        })
        .collect();
    let mut s = String::from("| level | n_t |");
    for (name, _, _) in &rows {
        let _ = write!(s, " {name} trajectory | {name} in-set |");
    }
    s.push_str("\n|---|---|");
    for _ in &rows {
        s.push_str("---|---|");
    }
    s.push('\n');
    let steps = rows.iter().map(|r| r.1.len()).max().unwrap_or(0);
    for t in 1..=steps {
        let _ = write!(s, "| {t} | {} |", sizes.get(t).copied().unwrap_or(0));
        for (_, ratio, in_set) in &rows {
            let cell = |v: &[f64]| v.get(t - 1).map_or("-".into(), |x| format!("{x:.3}"));
            let _ = write!(s, " {} | {} |", cell(ratio), cell(in_set));
        }
        s.push('\n');
    }
    s.push_str("| **mean** | |");
    for (_, ratio, in_set) in &rows {
        let _ = write!(
            s,
            " **{:.3}** | {:.3} |",
            crate::metrics::mean(ratio),
            crate::metrics::mean(in_set)
        );
    }
    s.push('\n');
    s
}
