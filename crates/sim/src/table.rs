//! The reports as text: the benchmark in the layout of the paper's Table I, the grasp rows.

use crate::{BenchReport, GraspRow};
use std::fmt::Write as _;

/// A mean with its 95 % half-width (`0.048±0.003`), or the mean alone without one.
fn with_ci(mean: f64, half: Option<f64>, decimals: usize) -> String {
    match half {
        Some(h) => format!("{mean:.decimals$}±{h:.decimals$}"),
        None => format!("{mean:.decimals$}"),
    }
}

/// The benchmark as a text table in the layout of the paper's Table I: one row per object,
/// asymptotic error and probing time per combination, the average row, and the average
/// error as a multiple of the noise floor. With more than one seed every value is the mean
/// over seeds with the half-width of its 95 % confidence interval (`0.048±0.003`; see
/// [`bench()`](crate::bench()) for how the average row's is computed).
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
    // The two columns of a cell: error (3 decimals) and probing time (2 decimals), each
    // with its interval when there is one, then the unsettled mark.
    let error_cells = report
        .rows
        .iter()
        .map(|r| with_ci(r.asymptotic_error_n, r.asymptotic_error_ci95_n, 3))
        .chain(
            report
                .averages
                .iter()
                .map(|a| with_ci(a.asymptotic_error_n, a.asymptotic_error_ci95_n, 3)),
        );
    let probe_cells = report
        .rows
        .iter()
        .map(|r| with_ci(r.probing_time_s, r.probing_time_ci95_s, 2))
        .chain(
            report
                .averages
                .iter()
                .map(|a| with_ci(a.probing_time_s, a.probing_time_ci95_s, 2)),
        );
    let ew = error_cells
        .map(|c| c.chars().count())
        .max()
        .unwrap_or(0)
        .max(8);
    let pw = probe_cells
        .map(|c| c.chars().count())
        .max()
        .unwrap_or(0)
        .max(7);
    let cell = ew + 1 + pw + 1;
    let mut out = String::new();
    let _ = write!(out, "{:name_width$}", "");
    for c in &combos {
        let _ = write!(out, " | {c:^cell$}");
    }
    out.push('\n');
    let _ = write!(out, "{:name_width$}", "object");
    for _ in &combos {
        let _ = write!(out, " | {:>ew$} {:>pw$} ", "error N", "probe s");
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
                        " | {:>ew$} {:>pw$}{mark}",
                        with_ci(r.asymptotic_error_n, r.asymptotic_error_ci95_n, 3),
                        with_ci(r.probing_time_s, r.probing_time_ci95_s, 2),
                    );
                }
                None => {
                    let _ = write!(out, " | {:>cell$}", "-");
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
            " | {:>ew$} {:>pw$} ",
            with_ci(a.asymptotic_error_n, a.asymptotic_error_ci95_n, 3),
            with_ci(a.probing_time_s, a.probing_time_ci95_s, 2),
        );
    }
    out.push('\n');
    if report.averages.iter().any(|a| a.unsettled_runs > 0) {
        let _ = write!(out, "{:name_width$}", "unsettled");
        for a in &report.averages {
            let count = format!("{} of {} runs", a.unsettled_runs, a.runs);
            let _ = write!(out, " | {count:>w$} ", w = ew + 1 + pw);
        }
        out.push('\n');
    }
    if report.noise_floor_n > 0.0 {
        let _ = write!(out, "{:name_width$}", "vs floor");
        for a in &report.averages {
            let multiple = a
                .asymptotic_error_floor_multiple
                .map_or_else(|| "-".to_string(), |m| format!("{m:.1}× floor"));
            let _ = write!(out, " | {multiple:>w$} ", w = ew + 1 + pw);
        }
        out.push('\n');
    }
    let _ = writeln!(
        out,
        "noise floor {} N: the force sensor's noise standard deviation, the asymptotic error of a perfect tracker (the metrics are on the measured force)",
        report.noise_floor_n
    );
    if report.seeds > 1 {
        let _ = writeln!(
            out,
            "± half-width of the 95 % confidence interval (Student t, {} seeds; the average row's over the seeds' averages over objects)",
            report.seeds
        );
    }
    if report.rows.iter().any(|r| r.unsettled_runs > 0) {
        out.push_str("* did not settle in at least one seed (it oscillates above the noise floor, or its sliding RMSE ended outside the 70 % band): its probing time is the run's length\n");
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
