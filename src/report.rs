//! Writing results: trace CSVs, per-run plots, the benchmark table.

use crate::plot::{line_chart, stacked_line_charts, Series};
use adaptigrip::core::metrics::sliding_rmse;
use adaptigrip::core::Trace;
use adaptigrip::sim::{BenchReport, SimulationResult};
use anyhow::Context;
use std::fmt::Write as _;
use std::path::Path;

/// Writes a trace as CSV with one row per control period and a header naming units.
pub fn write_trace_csv(path: &Path, trace: &Trace) -> anyhow::Result<()> {
    let mut w = csv::Writer::from_path(path)
        .with_context(|| format!("cannot create {}", path.display()))?;
    w.write_record([
        "time_s",
        "force_n",
        "target_force_n",
        "position_mm",
        "tangential_force_n",
        "stiffness_estimate_n_per_mm",
        "true_stiffness_n_per_mm",
        "velocity_command_mm_s",
    ])?;
    for r in &trace.records {
        w.write_record([
            r.time_s.to_string(),
            r.force_n.to_string(),
            r.target_force_n.to_string(),
            r.position_mm.to_string(),
            r.tangential_force_n.to_string(),
            r.stiffness_estimate_n_per_mm.to_string(),
            r.true_stiffness_n_per_mm
                .map(|k| k.to_string())
                .unwrap_or_default(),
            r.velocity_command_mm_s.to_string(),
        ])?;
    }
    w.flush()
        .with_context(|| format!("cannot write {}", path.display()))?;
    Ok(())
}

/// The sliding RMSE of a trace as (t, RMSE) points.
pub fn sliding_rmse_points(trace: &Trace, cycle_s: f64) -> Vec<(f64, f64)> {
    let errors: Vec<f64> = trace.records.iter().map(|r| r.error_n()).collect();
    let window = (cycle_s / trace.period_s).round().max(1.0) as usize;
    trace
        .records
        .iter()
        .zip(sliding_rmse(&errors, window))
        .map(|(r, e)| (r.time_s, e))
        .collect()
}

/// Writes `trace.csv`, `force.svg`, `stiffness.svg` and `rmse.svg` of one run into `dir`.
pub fn write_run(dir: &Path, result: &SimulationResult, cycle_s: f64) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    write_trace_csv(&dir.join("trace.csv"), &result.trace)?;
    let title = format!("{} on {}", result.combo, result.object);
    let records = &result.trace.records;
    let pick = |f: fn(&adaptigrip::core::StepRecord) -> f64| -> Vec<(f64, f64)> {
        records.iter().map(|r| (r.time_s, f(r))).collect()
    };
    line_chart(
        &dir.join("force.svg"),
        &format!("Force tracking: {title}"),
        "time (s)",
        "force (N)",
        &[
            Series {
                label: "target F_d",
                points: pick(|r| r.target_force_n),
                dashed: true,
            },
            Series {
                label: "force F",
                points: pick(|r| r.force_n),
                dashed: false,
            },
        ],
    )?;
    line_chart(
        &dir.join("stiffness.svg"),
        &format!("Stiffness estimate: {title}"),
        "time (s)",
        "stiffness (N/mm)",
        &[
            Series {
                label: "true k",
                points: pick(|r| r.true_stiffness_n_per_mm.unwrap_or(f64::NAN)),
                dashed: true,
            },
            Series {
                label: "estimate k̂",
                points: pick(|r| r.stiffness_estimate_n_per_mm),
                dashed: false,
            },
        ],
    )?;
    line_chart(
        &dir.join("rmse.svg"),
        &format!("Sliding RMSE: {title}"),
        "time (s)",
        "sliding RMSE (N)",
        &[Series {
            label: "sliding RMSE",
            points: sliding_rmse_points(&result.trace, cycle_s),
            dashed: false,
        }],
    )?;
    Ok(())
}

/// Writes one object's comparison across combinations: force tracking, k̂ against the truth
/// and sliding RMSE, one panel each (the paper's Figs. 7-10).
pub fn write_object_comparison(
    path: &Path,
    object: &str,
    runs: &[&SimulationResult],
    cycle_s: f64,
) -> anyhow::Result<()> {
    let mut force = Vec::new();
    let mut stiffness = Vec::new();
    let mut rmse = Vec::new();
    if let Some(first) = runs.first() {
        force.push(Series {
            label: "target F_d",
            points: first
                .trace
                .records
                .iter()
                .map(|r| (r.time_s, r.target_force_n))
                .collect(),
            dashed: true,
        });
        stiffness.push(Series {
            label: "true k",
            points: first
                .trace
                .records
                .iter()
                .map(|r| (r.time_s, r.true_stiffness_n_per_mm.unwrap_or(f64::NAN)))
                .collect(),
            dashed: true,
        });
    }
    let labels: Vec<String> = runs.iter().map(|r| r.combo.to_string()).collect();
    for (run, label) in runs.iter().zip(&labels) {
        force.push(Series {
            label,
            points: run
                .trace
                .records
                .iter()
                .map(|r| (r.time_s, r.force_n))
                .collect(),
            dashed: false,
        });
        stiffness.push(Series {
            label,
            points: run
                .trace
                .records
                .iter()
                .map(|r| (r.time_s, r.stiffness_estimate_n_per_mm))
                .collect(),
            dashed: false,
        });
        rmse.push(Series {
            label,
            points: sliding_rmse_points(&run.trace, cycle_s),
            dashed: false,
        });
    }
    stacked_line_charts(
        path,
        "time (s)",
        &[
            (
                &format!("{object}: force tracking") as &str,
                "force (N)",
                force,
            ),
            (
                &format!("{object}: stiffness estimate") as &str,
                "stiffness (N/mm)",
                stiffness,
            ),
            (&format!("{object}: sliding RMSE") as &str, "RMSE (N)", rmse),
        ],
    )
}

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
