//! The benchmark's files: per-run CSVs, per-object comparisons, the summary chart and the
//! report as JSON.

use crate::plot::{combination_colour, metric_bars, MetricPanel, Rgb};
use crate::report::{create_dir, write_object_comparison_coloured, write_trace_csv};
use crate::ReportError;
use adaptigrip_plants::Scenario;
use adaptigrip_sim::{metrics_settings, BenchReport, SimulationResult};
use std::path::Path;

/// The file name of a run's trace in [`write_bench`]'s directory: `OBJECT__COMBO.csv`, with
/// the `:` and `+` of the combination's name replaced by `_` (e.g. `tofu__fixed_5_pi.csv`).
///
/// ```
/// assert_eq!(adaptigrip_report::bench_csv_name("tofu", "fixed:5+pi"), "tofu__fixed_5_pi.csv");
/// ```
pub fn bench_csv_name(object: &str, combo: &str) -> String {
    format!("{object}__{}.csv", combo.replace([':', '+'], "_"))
}

/// Writes what `adaptigrip bench --out DIR` writes into `dir` (created if missing):
///
/// - `OBJECT__COMBO.csv` for each run in `runs` (see [`bench_csv_name`] and
///   [`write_trace_csv`]);
/// - `OBJECT.svg` for each object of `scenario`: force tracking, k̂ against the truth and
///   sliding RMSE of its runs, one line per combination (see
///   [`write_object_comparison_coloured`]), each combination in one colour in every panel
///   and every plot;
/// - `summary.svg`: the average asymptotic error and the average probing time of each
///   combination, one panel per metric with its own axis and unit, the 95 % confidence
///   intervals as error bars and the noise floor as a dashed line;
/// - `bench.json`: `report` as pretty-printed JSON.
///
/// `report` and `scenario` are what [`adaptigrip_sim::bench`] was given and returned; `runs`
/// are the runs its `keep` callback was handed (one per object and combination, from the
/// first seed), in any order. The combinations are ordered as in `report.averages`, so
/// user-defined [`Combination`](adaptigrip_sim::Combination)s work as the built-in ones do;
/// an object without runs gets a comparison chart that only says so.
///
/// ```no_run
/// use adaptigrip_sim::{bench, Combination, SimulationResult};
/// use adaptigrip_plants::library::builtin_scenario;
/// use std::sync::Mutex;
///
/// let scenario = builtin_scenario();
/// let combinations = Combination::parse_list("lsm+pi,kalman+pi").unwrap();
/// let kept = Mutex::new(Vec::<SimulationResult>::new());
/// let report = bench(&scenario, &combinations, 1, &|| {}, &|run| {
///     kept.lock().unwrap().push(run.clone())
/// })
/// .unwrap();
/// let runs = kept.into_inner().unwrap();
/// adaptigrip_report::write_bench("bench-out".as_ref(), &scenario, &report, &runs).unwrap();
/// ```
pub fn write_bench(
    dir: &Path,
    scenario: &Scenario,
    report: &BenchReport,
    runs: &[SimulationResult],
) -> Result<(), ReportError> {
    create_dir(dir)?;
    let cycle_s = metrics_settings(&scenario.reference, &scenario.conditions).cycle_s;
    let order = |combo: &str| report.averages.iter().position(|a| a.combo == combo);
    // Each combination's colour is that of its position in the report, in every plot.
    let colour_of = |combo: &str| combination_colour(order(combo).unwrap_or(usize::MAX / 2));
    for object in &scenario.objects {
        let mut object_runs: Vec<&SimulationResult> =
            runs.iter().filter(|r| r.object == object.name).collect();
        object_runs.sort_by_key(|r| order(&r.combo));
        for r in &object_runs {
            write_trace_csv(&dir.join(bench_csv_name(&r.object, &r.combo)), &r.trace)?;
        }
        let colours: Vec<Rgb> = object_runs.iter().map(|r| colour_of(&r.combo)).collect();
        write_object_comparison_coloured(
            &dir.join(format!("{}.svg", object.name)),
            &object.name,
            &object_runs,
            cycle_s,
            &colours,
        )?;
    }
    let labels: Vec<String> = report.averages.iter().map(|a| a.combo.clone()).collect();
    let colours: Vec<Rgb> = (0..labels.len()).map(combination_colour).collect();
    let floor = report.noise_floor_n;
    metric_bars(
        &dir.join("summary.svg"),
        &format!(
            "Average over {} objects ({} seed{}; error bars: 95 % CI)",
            scenario.objects.len(),
            report.seeds,
            if report.seeds == 1 { "" } else { "s" }
        ),
        &labels,
        &colours,
        &[
            MetricPanel {
                title: "asymptotic error".into(),
                y_label: "asymptotic error (N)".into(),
                values: report
                    .averages
                    .iter()
                    .map(|a| a.asymptotic_error_n)
                    .collect(),
                ci95: report
                    .averages
                    .iter()
                    .map(|a| a.asymptotic_error_ci95_n)
                    .collect(),
                reference: (floor > 0.0).then(|| (format!("noise floor {floor} N"), floor)),
            },
            MetricPanel {
                title: "probing time".into(),
                y_label: "probing time (s)".into(),
                values: report.averages.iter().map(|a| a.probing_time_s).collect(),
                ci95: report
                    .averages
                    .iter()
                    .map(|a| a.probing_time_ci95_s)
                    .collect(),
                reference: None,
            },
        ],
    )?;
    let path = dir.join("bench.json");
    let json = serde_json::to_string_pretty(report).map_err(|error| ReportError::Json {
        path: path.clone(),
        error,
    })?;
    std::fs::write(&path, json).map_err(|error| ReportError::Write { path, error })
}

#[cfg(test)]
mod tests {
    use super::*;
    use adaptigrip_controllers::{PiSettings, StiffnessScaledPi};
    use adaptigrip_estimators::Fixed;
    use adaptigrip_plants::library::paper_objects;
    use adaptigrip_sim::{bench, Combination};
    use std::error::Error as _;
    use std::sync::Mutex;

    fn small_bench() -> (Scenario, BenchReport, Vec<SimulationResult>) {
        let mine = Combination::new("two+pi", |c| {
            Ok((
                Fixed::new(2.0)?,
                StiffnessScaledPi::new(PiSettings::for_period(c.period_s))?,
            ))
        });
        let builtin: Combination = "lsm+pi".parse().unwrap();
        let mut scenario = Scenario {
            objects: paper_objects()[..2].to_vec(),
            ..Default::default()
        };
        scenario.conditions.duration_s = 4.0;
        let kept = Mutex::new(Vec::new());
        let report = bench(&scenario, &[mine, builtin], 2, &|| {}, &|r| {
            kept.lock().unwrap().push(r.clone())
        })
        .unwrap();
        (scenario, report, kept.into_inner().unwrap())
    }

    #[test]
    fn writes_the_bench_directory_for_user_combinations() {
        let (scenario, report, runs) = small_bench();
        assert_eq!(runs.len(), 4, "one kept run per object x combination");
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("nested").join("out");
        write_bench(&out, &scenario, &report, &runs).unwrap();
        for object in &scenario.objects {
            for combo in ["two+pi", "lsm+pi"] {
                let csv =
                    std::fs::read_to_string(out.join(bench_csv_name(&object.name, combo))).unwrap();
                assert!(csv.starts_with("time_s,force_n,target_force_n"));
            }
            let svg = std::fs::read_to_string(out.join(format!("{}.svg", object.name))).unwrap();
            assert!(svg.starts_with("<svg") && svg.contains("two+pi"));
        }
        let summary = std::fs::read_to_string(out.join("summary.svg")).unwrap();
        assert!(summary.contains("two+pi") && summary.contains("lsm+pi"));
        let json: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("bench.json")).unwrap())
                .unwrap();
        assert_eq!(json["averages"][0]["combo"], "two+pi");
    }

    #[test]
    fn each_combination_keeps_one_colour_in_every_panel_and_truths_are_black_or_gray() {
        use crate::plot::{combination_colour, Rgb};
        use crate::report::object_comparison_panels;
        let (_, report, runs) = small_bench();
        let colour_of = |combo: &str| {
            combination_colour(
                report
                    .averages
                    .iter()
                    .position(|a| a.combo == combo)
                    .unwrap(),
            )
        };
        let mut seen = std::collections::HashMap::new();
        for object in ["weight", "empty_can"] {
            // Runs in different orders per object: the colour follows the combination.
            let mut object_runs: Vec<&SimulationResult> =
                runs.iter().filter(|r| r.object == object).collect();
            if object == "empty_can" {
                object_runs.reverse();
            }
            let colours: Vec<Rgb> = object_runs.iter().map(|r| colour_of(&r.combo)).collect();
            let panels = object_comparison_panels(object, &object_runs, 1.0, &colours);
            assert_eq!(panels[0].series[0].colour, Some(Rgb::BLACK));
            assert!(panels[0].series[0].dashed);
            assert_eq!(panels[1].series[0].colour, Some(Rgb::GRAY));
            assert!(panels[1].series[0].dashed);
            for panel in &panels {
                for s in panel.series.iter().filter(|s| !s.dashed) {
                    let colour = s.colour.unwrap();
                    assert_ne!(colour, Rgb::BLACK);
                    assert_ne!(colour, Rgb::GRAY);
                    let first = *seen.entry(s.label.to_string()).or_insert(colour);
                    assert_eq!(first, colour, "{} in {}", s.label, panel.title);
                }
            }
        }
        assert_eq!(seen.len(), 2);
        assert_ne!(seen["two+pi"], seen["lsm+pi"]);
    }

    #[test]
    fn errors_name_the_file_and_print_once() {
        let (scenario, report, runs) = small_bench();
        let dir = tempfile::tempdir().unwrap();
        let blocker = dir.path().join("a-file");
        std::fs::write(&blocker, "").unwrap();
        let err = write_bench(&blocker.join("out"), &scenario, &report, &runs).unwrap_err();
        assert!(matches!(err, ReportError::CreateDir { .. }), "{err:?}");
        assert!(err.to_string().contains("a-file"), "{err}");
        assert!(err.source().is_none(), "the cause is in the message only");
        assert_eq!(err.path(), blocker.join("out"));
    }
}
