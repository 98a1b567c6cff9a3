//! The benchmark's files: per-run CSVs, per-object comparisons, the summary chart and the
//! report as JSON.

use crate::plot::grouped_bars;
use crate::report::{create_dir, write_object_comparison, write_trace_csv};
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
///   sliding RMSE of its runs, one line per combination (see [`write_object_comparison`]);
/// - `summary.svg`: the average asymptotic error and probing time / 10 of each combination,
///   as grouped bars;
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
    let cycle_s = metrics_settings(&scenario.reference).cycle_s;
    let order = |combo: &str| report.averages.iter().position(|a| a.combo == combo);
    for object in &scenario.objects {
        let mut object_runs: Vec<&SimulationResult> =
            runs.iter().filter(|r| r.object == object.name).collect();
        object_runs.sort_by_key(|r| order(&r.combo));
        for r in &object_runs {
            write_trace_csv(&dir.join(bench_csv_name(&r.object, &r.combo)), &r.trace)?;
        }
        write_object_comparison(
            &dir.join(format!("{}.svg", object.name)),
            &object.name,
            &object_runs,
            cycle_s,
        )?;
    }
    let labels: Vec<String> = report.averages.iter().map(|a| a.combo.clone()).collect();
    grouped_bars(
        &dir.join("summary.svg"),
        "Average over objects",
        "value",
        &[
            "asymptotic error (N)".to_string(),
            "probing time / 10 (s)".to_string(),
        ],
        &labels,
        &report
            .averages
            .iter()
            .map(|a| vec![a.asymptotic_error_n, a.probing_time_s / 10.0])
            .collect::<Vec<_>>(),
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
