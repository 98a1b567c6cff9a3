//! The reports as text: the benchmark in the layout of the paper's Table I, the grasp rows.

use crate::{BenchReport, GraspRow};
use std::fmt::Write as _;

/// The benchmark as a text table in the layout of the paper's Table I: one row per object,
/// asymptotic error and probing time per combination, and the average row.
pub fn bench_table(report: &BenchReport) -> String {
    let combos: Vec<&str> = report.averages.iter().map(|a| a.combo.as_str()).collect();
    let objects: Vec<&str> = {
        let mut seen = Vec::new();
        for r in &report.rows {
            if !seen.contains(&r.object.as_str()) {
                seen.push(r.object.as_str());
            }
        }
        seen
    };
    let name_width = objects.iter().map(|o| o.len()).max().unwrap_or(6).max(7);
    let cell = 17;
    let mut out = String::new();
    let _ = write!(out, "{:name_width$}", "");
    for c in &combos {
        let _ = write!(out, " | {c:^cell$}");
    }
    out.push('\n');
    let _ = write!(out, "{:name_width$}", "object");
    for _ in &combos {
        let _ = write!(out, " | {:>8} {:>8}", "error N", "probe s");
    }
    out.push('\n');
    let rule = "-".repeat(name_width + combos.len() * (cell + 3));
    out.push_str(&rule);
    out.push('\n');
    for object in &objects {
        let _ = write!(out, "{object:name_width$}");
        for combo in &combos {
            match report
                .rows
                .iter()
                .find(|r| &r.object == object && &r.combo == combo)
            {
                Some(r) => {
                    let mark = if r.unsettled_runs > 0 { "*" } else { " " };
                    let _ = write!(
                        out,
                        " | {:>8.3} {:>7.2}{mark}",
                        r.asymptotic_error_n, r.probing_time_s
                    );
                }
                None => {
                    let _ = write!(out, " | {:>17}", "-");
                }
            }
        }
        out.push('\n');
    }
    out.push_str(&rule);
    out.push('\n');
    let _ = write!(out, "{:name_width$}", "Average");
    for a in &report.averages {
        let _ = write!(
            out,
            " | {:>8.3} {:>7.2} ",
            a.asymptotic_error_n, a.probing_time_s
        );
    }
    out.push('\n');
    if report.rows.iter().any(|r| r.unsettled_runs > 0) {
        out.push_str("* sliding RMSE still outside the 70 % band at the end of the run: probing time = run length\n");
    }
    out
}

/// The rows as a fixed-width table.
pub fn grasp_table(rows: &[GraspRow]) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "{:<16} {:<14} {:>7} {:>7} {:>8} {:>8} {:>9} {:>7} {:>7}",
        "object", "combo", "slipped", "damaged", "peak_N", "rmse_N", "slip_mm", "slip_s", "F_T_N"
    );
    for r in rows {
        let _ = writeln!(
            out,
            "{:<16} {:<14} {:>7} {:>7} {:>8.3} {:>8.4} {:>9.3} {:>7.2} {:>7.3}",
            r.object,
            r.combo,
            if r.slipped { "SLIP" } else { "no" },
            if r.damaged { "DAMAGE" } else { "no" },
            r.peak_force_n,
            r.rmse_n,
            r.slip_mm,
            r.slip_s,
            r.peak_tangential_force_n
        );
    }
    out
}
