//! One run's files: the trace as CSV, its force, stiffness and sliding-RMSE plots, and one
//! object's comparison across combinations.

use crate::plot::{line_chart, stacked_line_charts, Series};
use crate::ReportError;
use adaptigrip_core::metrics::sliding_rmse;
use adaptigrip_core::{StepRecord, Trace};
use adaptigrip_sim::SimulationResult;
use std::path::Path;

/// Writes a trace as CSV with one row per control period and a header naming units:
/// `time_s`, `force_n`, `target_force_n`, `position_mm`, `tangential_force_n`,
/// `stiffness_estimate_n_per_mm`, `true_stiffness_n_per_mm` (empty where the plant does not
/// know it) and `velocity_command_mm_s`.
pub fn write_trace_csv(path: &Path, trace: &Trace) -> Result<(), ReportError> {
    let named = |error| ReportError::Csv {
        path: path.to_path_buf(),
        error,
    };
    let mut w = csv::Writer::from_path(path).map_err(named)?;
    w.write_record([
        "time_s",
        "force_n",
        "target_force_n",
        "position_mm",
        "tangential_force_n",
        "stiffness_estimate_n_per_mm",
        "true_stiffness_n_per_mm",
        "velocity_command_mm_s",
    ])
    .map_err(named)?;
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
        ])
        .map_err(named)?;
    }
    w.flush().map_err(|error| ReportError::Write {
        path: path.to_path_buf(),
        error,
    })
}

/// The two lines of a stiffness panel: the true k (dashed; NaN where the plant does not
/// know it) and the estimate k̂, against time.
pub fn stiffness_series(records: &[StepRecord]) -> [Series<'static>; 2] {
    let pick = |f: fn(&StepRecord) -> f64| -> Vec<(f64, f64)> {
        records.iter().map(|r| (r.time_s, f(r))).collect()
    };
    [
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
    ]
}

/// The sliding RMSE of a trace over windows of `cycle_s` seconds, as (t, RMSE) points (the
/// curve the probing time is read from; see `adaptigrip_sim::metrics_settings` for the
/// cycle that goes with a reference).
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

/// Writes `trace.csv`, `force.svg`, `stiffness.svg` and `rmse.svg` of one run into `dir`
/// (created if missing); `cycle_s` is the sliding-RMSE window.
pub fn write_run(dir: &Path, result: &SimulationResult, cycle_s: f64) -> Result<(), ReportError> {
    create_dir(dir)?;
    write_trace_csv(&dir.join("trace.csv"), &result.trace)?;
    let title = format!("{} on {}", result.combo, result.object);
    let records = &result.trace.records;
    let pick = |f: fn(&StepRecord) -> f64| -> Vec<(f64, f64)> {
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
        &stiffness_series(records),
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
/// and sliding RMSE, one panel each (the paper's Figs. 7-10), into the SVG file `path`.
///
/// `runs` are the object's runs, one per combination, in legend order; the target and the
/// true stiffness are taken from the first. `cycle_s` is the sliding-RMSE window.
pub fn write_object_comparison(
    path: &Path,
    object: &str,
    runs: &[&SimulationResult],
    cycle_s: f64,
) -> Result<(), ReportError> {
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

/// Creates `dir` and its parents if missing.
pub(crate) fn create_dir(dir: &Path) -> Result<(), ReportError> {
    std::fs::create_dir_all(dir).map_err(|error| ReportError::CreateDir {
        path: dir.to_path_buf(),
        error,
    })
}
