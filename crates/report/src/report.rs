//! One run's files: the trace as CSV, its force, stiffness and sliding-RMSE plots, and one
//! object's comparison across combinations.

use crate::plot::{
    combination_colour, line_chart, spans_decades, stacked_panels, Panel, Rgb, Series,
};
use crate::ReportError;
use adaptigrip_core::metrics::sliding_rmse;
use adaptigrip_core::{StepRecord, Trace};
use adaptigrip_sim::SimulationResult;
use std::path::Path;

/// Writes a trace as CSV with one row per control period, the approach's first, and a header
/// naming units: `time_s` (since contact: negative in the approach), `force_n`,
/// `target_force_n` (in the approach, the contact force it closes until), `position_mm`,
/// `tangential_force_n`, `stiffness_estimate_n_per_mm`, `true_stiffness_n_per_mm` (empty
/// where the plant does not know it), `velocity_command_mm_s`, `sample_time_s` (the
/// sample's own clock, what the estimator saw) and `phase` (`approach` or `tracking`).
/// With the approach rows, the file holds every sample the estimator saw, so `replay`
/// gives its k̂ again, bit for bit (every number is written in its shortest form that
/// reads back to the same value).
pub fn write_trace_csv(path: &Path, trace: &Trace) -> Result<(), ReportError> {
    write_trace_csv_with_gaps(path, trace, None)
}

/// [`write_trace_csv`] with a last column `telemetry_gap`: for each row, the records lost
/// just before it (a gripper run's trace, whose rows are on the device's clock: a lost
/// record is a gap in `time_s`, and this says how many). `gaps` has one entry per record.
pub fn write_trace_csv_with_gaps(
    path: &Path,
    trace: &Trace,
    gaps: Option<&[u32]>,
) -> Result<(), ReportError> {
    let named = |error| ReportError::Csv {
        path: path.to_path_buf(),
        error,
    };
    let mut w = csv::Writer::from_path(path).map_err(named)?;
    let mut header = vec![
        "time_s",
        "force_n",
        "target_force_n",
        "position_mm",
        "tangential_force_n",
        "stiffness_estimate_n_per_mm",
        "true_stiffness_n_per_mm",
        "velocity_command_mm_s",
        "sample_time_s",
        "phase",
    ];
    if gaps.is_some() {
        header.push("telemetry_gap");
    }
    w.write_record(&header).map_err(named)?;
    // Approach records count time from the approach's start; the file counts it from contact.
    let approach_s = trace.summary.approach_s;
    let approach = trace
        .approach
        .iter()
        .map(|r| (r.time_s - approach_s, r, "approach", None));
    let tracking = trace
        .records
        .iter()
        .enumerate()
        .map(|(i, r)| (r.time_s, r, "tracking", Some(i)));
    for (time_s, r, phase, index) in approach.chain(tracking) {
        let mut row = vec![
            time_s.to_string(),
            r.force_n.to_string(),
            r.target_force_n.to_string(),
            r.position_mm.to_string(),
            r.tangential_force_n.to_string(),
            r.stiffness_estimate_n_per_mm.to_string(),
            r.true_stiffness_n_per_mm
                .map(|k| k.to_string())
                .unwrap_or_default(),
            r.velocity_command_mm_s.to_string(),
            r.sample_time_s.to_string(),
            phase.to_string(),
        ];
        if let Some(gaps) = gaps {
            let gap = index.and_then(|i| gaps.get(i)).copied().unwrap_or(0);
            row.push(gap.to_string());
        }
        w.write_record(&row).map_err(named)?;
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
            colour: None,
        },
        Series {
            label: "estimate k̂",
            points: pick(|r| r.stiffness_estimate_n_per_mm),
            dashed: false,
            colour: None,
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
                colour: None,
            },
            Series {
                label: "force F",
                points: pick(|r| r.force_n),
                dashed: false,
                colour: None,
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
            colour: None,
        }],
    )?;
    Ok(())
}

/// Writes one object's comparison across combinations: force tracking, k̂ against the truth
/// and sliding RMSE, one line per run, the run's combination in the palette's colour of its
/// position in `runs` ([`write_object_comparison_coloured`] takes the colours).
pub fn write_object_comparison(
    path: &Path,
    object: &str,
    runs: &[&SimulationResult],
    cycle_s: f64,
) -> Result<(), ReportError> {
    let colours: Vec<Rgb> = (0..runs.len()).map(combination_colour).collect();
    write_object_comparison_coloured(path, object, runs, cycle_s, &colours)
}

/// [`write_object_comparison`] with `colours[i]` for `runs[i]` in all three panels (the
/// palette's where `colours` is short); the target F_d is drawn black and dashed, the true
/// k gray and dashed. The stiffness panel has a logarithmic axis when its values span more
/// than a decade ([`spans_decades`]).
pub fn write_object_comparison_coloured(
    path: &Path,
    object: &str,
    runs: &[&SimulationResult],
    cycle_s: f64,
    colours: &[Rgb],
) -> Result<(), ReportError> {
    let panels = object_comparison_panels(object, runs, cycle_s, colours);
    stacked_panels(path, "time (s)", &panels)
}

/// The three panels of [`write_object_comparison_coloured`], its plot model: force
/// (target first, then one line per run), stiffness (true k first, then one k̂ per run) and
/// sliding RMSE (one line per run).
pub fn object_comparison_panels<'r>(
    object: &str,
    runs: &[&'r SimulationResult],
    cycle_s: f64,
    colours: &[Rgb],
) -> [Panel<'r>; 3] {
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
            colour: Some(Rgb::BLACK),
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
            colour: Some(Rgb::GRAY),
        });
    }
    for (i, run) in runs.iter().enumerate() {
        let colour = Some(
            colours
                .get(i)
                .copied()
                .unwrap_or_else(|| combination_colour(i)),
        );
        let label = run.combo.as_str();
        force.push(Series {
            label,
            points: run
                .trace
                .records
                .iter()
                .map(|r| (r.time_s, r.force_n))
                .collect(),
            dashed: false,
            colour,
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
            colour,
        });
        rmse.push(Series {
            label,
            points: sliding_rmse_points(&run.trace, cycle_s),
            dashed: false,
            colour,
        });
    }
    let log_stiffness = spans_decades(stiffness.iter().flat_map(|s| s.points.iter().map(|p| p.1)));
    let title = |what: &str| format!("{object}: {what}");
    [
        Panel {
            title: title("force tracking"),
            y_label: "force (N)".into(),
            series: force,
            log_y: false,
        },
        Panel {
            title: title(if log_stiffness {
                "stiffness estimate (log axis)"
            } else {
                "stiffness estimate"
            }),
            y_label: "stiffness (N/mm)".into(),
            series: stiffness,
            log_y: log_stiffness,
        },
        Panel {
            title: title("sliding RMSE"),
            y_label: "RMSE (N)".into(),
            series: rmse,
            log_y: false,
        },
    ]
}

/// Creates `dir` and its parents if missing.
pub(crate) fn create_dir(dir: &Path) -> Result<(), ReportError> {
    std::fs::create_dir_all(dir).map_err(|error| ReportError::CreateDir {
        path: dir.to_path_buf(),
        error,
    })
}
