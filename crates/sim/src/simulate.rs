//! One simulated run, and the benchmark: every object x combination x seed.

use crate::stats::mean_ci95;
use crate::{run_jobs, Combination, SimError};
use adaptigrip_core::metrics::{evaluate, MetricsSettings, TrackingMetrics};
use adaptigrip_core::{
    ApproachSettings, ClosedLoop, Controller, LoopSettings, StiffnessEstimator, Trace,
};
use adaptigrip_plants::{
    ranges, ActuatorSettings, Conditions, ObjectSpec, ReferenceSpec, Scenario, SensorSettings,
    SimulatedPlant, SimulationSettings,
};
use serde::Serialize;

/// One simulated run and its metrics.
#[derive(Debug, Clone)]
pub struct SimulationResult {
    /// The object's name.
    pub object: String,
    /// The combination's name.
    pub combo: String,
    /// Per-period records.
    pub trace: Trace,
    /// The paper's metrics of the trace.
    pub metrics: TrackingMetrics,
}

/// What `adaptigrip simulate --json` prints of a run (and Python's `simulate()` returns, with
/// the trace): its metrics, the approach's duration, and the conditions and reference it ran
/// under.
///
/// ```
/// use adaptigrip_plants::library::library_scenario;
/// use adaptigrip_sim::{simulate, SimulationSummary};
/// let scenario = library_scenario();
/// let mut conditions = scenario.conditions;
/// conditions.duration_s = 3.0;
/// let run = simulate(scenario.object("tofu").unwrap(), &"lsm+pi".parse().unwrap(), &conditions, &scenario.reference).unwrap();
/// let summary = SimulationSummary::of(&run, &conditions, &scenario.reference);
/// assert_eq!(summary.asymptotic_error_n, run.metrics.asymptotic_error_n);
/// ```
#[derive(Debug, Clone, Serialize)]
pub struct SimulationSummary {
    /// The object's name.
    pub object: String,
    /// The combination's name.
    pub combo: String,
    /// Mean |F_d − F| after the probing time, in N.
    pub asymptotic_error_n: f64,
    /// Time to settle after contact, in s.
    pub probing_time_s: f64,
    /// Whether the error settled.
    pub settled: bool,
    /// The largest force, in N.
    pub max_force_n: f64,
    /// The largest overshoot above the target, in N.
    pub overshoot_n: f64,
    /// RMSE of the error over the whole run, in N.
    pub rmse_n: f64,
    /// The approach's duration, in s.
    pub approach_s: f64,
    /// The conditions it ran under.
    pub conditions: Conditions,
    /// The target it tracked.
    pub reference: ReferenceSpec,
}

impl SimulationSummary {
    /// The summary of `result`, run under `conditions` tracking `reference`.
    pub fn of(
        result: &SimulationResult,
        conditions: &Conditions,
        reference: &ReferenceSpec,
    ) -> Self {
        let m = &result.metrics;
        Self {
            object: result.object.clone(),
            combo: result.combo.clone(),
            asymptotic_error_n: m.asymptotic_error_n,
            probing_time_s: m.probing_time_s,
            settled: m.settled,
            max_force_n: m.max_force_n,
            overshoot_n: m.overshoot_n,
            rmse_n: m.rmse_n,
            approach_s: result.trace.summary.approach_s,
            conditions: *conditions,
            reference: *reference,
        }
    }
}

/// The simulated plant's settings for `conditions` and `object`.
///
/// ```
/// use adaptigrip_plants::{library, Conditions};
/// let tofu = library::paper_objects().into_iter().find(|o| o.name == "tofu").unwrap();
/// let s = adaptigrip_sim::simulation_settings(&Conditions::default(), &tofu);
/// assert_eq!(s.period_s, 0.01);
/// ```
pub fn simulation_settings(conditions: &Conditions, object: &ObjectSpec) -> SimulationSettings {
    SimulationSettings {
        period_s: conditions.period_s,
        actuator: ActuatorSettings {
            lag_s: conditions.velocity_lag_s,
            max_velocity_mm_s: conditions.max_velocity_mm_s,
            backlash_mm: conditions.backlash_mm,
            velocity_loop: conditions.velocity_loop,
            ..ActuatorSettings::default()
        },
        sensor: SensorSettings {
            force_noise_n: conditions.force_noise_n,
            position_quantum_mm: conditions.position_quantum_mm,
            force_delay_s: conditions.force_delay_s,
            force_bandwidth_hz: conditions.force_bandwidth_hz,
            force_bias_drift_n_per_sqrt_s: conditions.force_bias_drift_n_per_sqrt_s,
        },
        fingertip_n_per_mm: Some(
            object
                .fingertip_n_per_mm
                .unwrap_or(conditions.fingertip_n_per_mm),
        ),
        zero_force_drift: object.drift.map(|d| d.to_plant()),
        initial_gap_mm: 0.0,
        period_jitter_s: conditions.period_jitter_s,
        seed: conditions.seed,
    }
}

/// The error of the scenario part `part` (`conditions`, `reference`, `object "name"`).
fn spec_error(part: &str) -> impl FnOnce(adaptigrip_plants::SpecError) -> SimError + '_ {
    move |error| SimError::Spec {
        part: part.to_string(),
        error,
    }
}

/// The simulated plant of `object` under `conditions`, after checking both against their
/// documented ranges ([`adaptigrip_plants::ranges`]); errors name the object.
pub fn simulated_plant(
    object: &ObjectSpec,
    conditions: &Conditions,
) -> Result<SimulatedPlant, SimError> {
    conditions.validate().map_err(spec_error("conditions"))?;
    object
        .validate()
        .map_err(spec_error(&format!("object \"{}\"", object.name)))?;
    let named = |error| SimError::Object {
        object: object.name.clone(),
        error,
    };
    let model = object.build().map_err(named)?;
    SimulatedPlant::new(model, simulation_settings(conditions, object)).map_err(named)
}

/// The metrics settings that go with a reference (its cycle is the sliding-RMSE window)
/// under `conditions` (their force noise is the floor an oscillation is judged on).
pub fn metrics_settings(reference: &ReferenceSpec, conditions: &Conditions) -> MetricsSettings {
    MetricsSettings {
        cycle_s: reference.cycle_s(MetricsSettings::default().cycle_s),
        noise_floor_n: conditions.force_noise_n,
        ..MetricsSettings::default()
    }
}

/// The loop settings of a benchmark run under `conditions`: approach at the conditions'
/// velocity until their contact force, then track for their duration.
pub fn loop_settings(conditions: &Conditions) -> LoopSettings {
    LoopSettings {
        duration_s: conditions.duration_s,
        approach: Some(ApproachSettings {
            velocity_mm_s: conditions.approach_velocity_mm_s,
            contact_force_n: conditions.contact_force_n,
            ..ApproachSettings::default()
        }),
    }
}

/// Runs `estimator` and `controller` (named `name` in the result) on `object` under
/// `conditions`, tracking `reference` after the approach. This is the run every benchmark
/// cell makes; use it directly for parts you build yourself.
pub fn simulate_parts<E: StiffnessEstimator, C: Controller>(
    name: &str,
    object: &ObjectSpec,
    estimator: E,
    controller: C,
    conditions: &Conditions,
    reference: &ReferenceSpec,
) -> Result<SimulationResult, SimError> {
    reference.validate().map_err(spec_error("reference"))?;
    let plant = simulated_plant(object, conditions)?;
    let mut closed_loop = ClosedLoop::new(
        plant,
        estimator,
        controller,
        reference.build(),
        loop_settings(conditions),
    );
    let trace = closed_loop.run().map_err(|error| SimError::Loop {
        combination: name.to_string(),
        object: object.name.clone(),
        error,
    })?;
    let settings = metrics_settings(reference, conditions);
    let metrics = evaluate(&trace.records, trace.period_s, &settings);
    check_finite(
        name,
        &object.name,
        &[
            ("asymptotic error", metrics.asymptotic_error_n),
            ("probing time", metrics.probing_time_s),
            ("max force", metrics.max_force_n),
            ("overshoot", metrics.overshoot_n),
            ("rmse", metrics.rmse_n),
        ],
    )?;
    Ok(SimulationResult {
        object: object.name.clone(),
        combo: name.to_string(),
        trace,
        metrics,
    })
}

/// `Ok` when every metric of the run of `combination` on `object` is finite, else the error
/// naming the run and the first metric that is not.
pub(crate) fn check_finite(
    combination: &str,
    object: &str,
    metrics: &[(&'static str, f64)],
) -> Result<(), SimError> {
    match metrics.iter().find(|(_, v)| !v.is_finite()) {
        Some(&(metric, value)) => Err(SimError::NonFinite {
            combination: combination.to_string(),
            object: object.to_string(),
            metric,
            value,
        }),
        None => Ok(()),
    }
}

/// Runs `combination` (freshly built for `conditions`) on `object`, tracking `reference`.
///
/// ```
/// use adaptigrip_sim::{simulate, Combination, CombinationSpec, Conditions, ReferenceSpec};
/// use adaptigrip_plants::{ModelSpec, ObjectSpec};
///
/// let foam = ObjectSpec::new("foam", ModelSpec::Linear { stiffness_n_per_mm: 0.4 });
/// let combo: Combination = "lsm+pi".parse::<CombinationSpec>().unwrap().into();
/// let conditions = Conditions { duration_s: 16.0, ..Conditions::default() };
/// let r = simulate(&foam, &combo, &conditions, &ReferenceSpec::default()).unwrap();
/// assert!(r.metrics.asymptotic_error_n < 0.1);
/// ```
pub fn simulate(
    object: &ObjectSpec,
    combination: &Combination,
    conditions: &Conditions,
    reference: &ReferenceSpec,
) -> Result<SimulationResult, SimError> {
    let (estimator, controller) = combination.build_for_run(conditions)?;
    simulate_parts(
        combination.name(),
        object,
        estimator,
        controller,
        conditions,
        reference,
    )
}

/// One benchmark cell: an object under a combination, averaged over seeds.
#[derive(Debug, Clone, Serialize)]
pub struct BenchRow {
    /// Object name.
    pub object: String,
    /// Combination name.
    pub combo: String,
    /// Mean asymptotic error over seeds, in newtons.
    pub asymptotic_error_n: f64,
    /// Half-width of the 95 % confidence interval of the mean asymptotic error over seeds
    /// (Student t, n − 1 degrees of freedom), in newtons; left out with one seed.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub asymptotic_error_ci95_n: Option<f64>,
    /// Mean probing time over seeds, in seconds.
    pub probing_time_s: f64,
    /// Half-width of the 95 % confidence interval of the mean probing time over seeds, in
    /// seconds; left out with one seed.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub probing_time_ci95_s: Option<f64>,
    /// Largest force over seeds, in newtons.
    pub max_force_n: f64,
    /// Mean overshoot over seeds, in newtons.
    pub overshoot_n: f64,
    /// Seeds that did not settle (their sliding RMSE ended outside the probing band, or
    /// they oscillate above the floor: [`adaptigrip_core::metrics`]).
    pub unsettled_runs: usize,
    /// Every seed's run, in seed order.
    pub runs: Vec<BenchRun>,
}

/// One run of a benchmark cell.
#[derive(Debug, Clone, Serialize)]
pub struct BenchRun {
    /// The noise seed (`conditions.seed + i` for the cell's i-th run).
    pub seed: u64,
    /// Asymptotic error, in newtons.
    pub asymptotic_error_n: f64,
    /// Probing time, in seconds (the run's length where it did not settle).
    pub probing_time_s: f64,
    /// Whether it settled.
    pub settled: bool,
    /// The rms of the error's largest periodic component above 1 Hz over the last cycles,
    /// in newtons.
    pub oscillation_n: f64,
    /// That component's frequency, in Hz.
    pub oscillation_hz: f64,
}

/// The average of one combination over all objects.
#[derive(Debug, Clone, Serialize)]
pub struct BenchAverage {
    /// Combination name.
    pub combo: String,
    /// Mean asymptotic error over objects and seeds, in newtons.
    pub asymptotic_error_n: f64,
    /// Half-width of the 95 % confidence interval of the average asymptotic error, in
    /// newtons: a Student t interval over the seeds' averages over objects (see [`bench()`]);
    /// left out with one seed.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub asymptotic_error_ci95_n: Option<f64>,
    /// The average asymptotic error as a multiple of the noise floor
    /// ([`BenchReport::noise_floor_n`]); left out when the conditions have no force noise.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub asymptotic_error_floor_multiple: Option<f64>,
    /// Mean probing time over objects and seeds, in seconds.
    pub probing_time_s: f64,
    /// Half-width of the 95 % confidence interval of the average probing time, in seconds
    /// (as for the error); left out with one seed.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub probing_time_ci95_s: Option<f64>,
    /// Runs of this combination, over every object and seed.
    pub runs: usize,
    /// How many of them did not settle.
    pub unsettled_runs: usize,
}

/// A whole benchmark: every object x combination.
#[derive(Debug, Clone, Serialize)]
pub struct BenchReport {
    /// The conditions of every run.
    pub conditions: Conditions,
    /// Noise seeds per cell.
    pub seeds: u64,
    /// The measured-error floor of the conditions, in newtons: the force sensor's noise
    /// standard deviation. The metrics are computed on the measured force, so even a
    /// perfect tracker's asymptotic error (an RMSE of F − F_d) is this.
    pub noise_floor_n: f64,
    /// Cells, objects in scenario order, combinations in the order given.
    pub rows: Vec<BenchRow>,
    /// Per-combination averages over objects.
    pub averages: Vec<BenchAverage>,
}

/// Runs every object x combination x seed (in parallel with the `parallel` feature). Seed i
/// uses noise seed `conditions.seed + i`, the same for every combination, so combinations
/// are compared on the same noise; results do not depend on thread scheduling. `on_done` is
/// called after each run (for a progress bar), `keep` receives the first seed's result of
/// every cell (for plots).
///
/// Statistics: a cell's value is the mean over its seeds, with the half-width of a two-sided
/// 95 % Student t interval over them (n − 1 degrees of freedom, [`mean_ci95`]). A
/// combination's average is the mean over all objects and seeds; its interval is the t
/// interval over the seeds of the per-seed averages over objects (seed s's average is the
/// mean over objects of the runs with noise seed `conditions.seed + s`). The objects are a
/// fixed set, not a sample, so the interval is that of the seeds' noise only: how much the
/// average would move with other noise.
pub fn bench(
    scenario: &Scenario,
    combinations: &[Combination],
    seeds: u64,
    on_done: &(dyn Fn() + Sync),
    keep: &(dyn Fn(&SimulationResult) + Sync),
) -> Result<BenchReport, SimError> {
    let seeds = seeds.max(1);
    if !ranges::BENCH_SEEDS.contains(seeds as f64) {
        return Err(SimError::Invalid(format!(
            "seeds {}",
            ranges::BENCH_SEEDS.message(seeds as f64)
        )));
    }
    scenario
        .conditions
        .validate()
        .map_err(spec_error("conditions"))?;
    scenario
        .reference
        .validate()
        .map_err(spec_error("reference"))?;
    for object in &scenario.objects {
        object
            .validate()
            .map_err(spec_error(&format!("object \"{}\"", object.name)))?;
    }
    distinct_names(combinations)?;
    let jobs: Vec<(usize, usize, u64)> = (0..scenario.objects.len())
        .flat_map(|o| (0..combinations.len()).flat_map(move |c| (0..seeds).map(move |s| (o, c, s))))
        .collect();
    let results: Vec<Result<TrackingMetrics, SimError>> = run_jobs(&jobs, |&(o, c, s)| {
        let conditions = Conditions {
            seed: scenario.conditions.seed.wrapping_add(s),
            ..scenario.conditions
        };
        let result = simulate(
            &scenario.objects[o],
            &combinations[c],
            &conditions,
            &scenario.reference,
        );
        on_done();
        let result = result?;
        if s == 0 {
            keep(&result);
        }
        Ok(result.metrics)
    });
    let metrics = results.into_iter().collect::<Result<Vec<_>, _>>()?;
    let names: Vec<&str> = combinations.iter().map(Combination::name).collect();
    Ok(bench_report(scenario, &names, seeds, &metrics))
}

/// Refuses a list of combinations in which a name comes twice: every column of a bench and
/// every row group of a grasp table is one combination's.
pub(crate) fn distinct_names(combinations: &[Combination]) -> Result<(), SimError> {
    let mut names = std::collections::HashSet::new();
    for c in combinations {
        if !names.insert(c.name()) {
            return Err(SimError::Invalid(format!(
                "combination \"{}\" is named twice: every column needs its own name",
                c.name()
            )));
        }
    }
    Ok(())
}

/// The benchmark's report from the metrics of its runs, given in job order: objects in the
/// scenario's order, then `combinations`, then the seeds (`seeds` of them per cell). The
/// statistics are [`bench()`]'s; a bench of runs made elsewhere (the firmware in the loop)
/// gets the same report and table.
pub fn bench_report(
    scenario: &Scenario,
    combinations: &[&str],
    seeds: u64,
    metrics: &[TrackingMetrics],
) -> BenchReport {
    let mut results = metrics.iter().copied();
    let mut rows = Vec::new();
    // Per cell, the metrics of every seed, in seed order (for the averages' intervals).
    let mut per_seed: Vec<Vec<TrackingMetrics>> = Vec::new();
    for object in &scenario.objects {
        for combination in combinations {
            let mut metrics = Vec::new();
            for result in results.by_ref().take(seeds as usize) {
                metrics.push(result);
            }
            let n = metrics.len() as f64;
            let errors: Vec<f64> = metrics.iter().map(|m| m.asymptotic_error_n).collect();
            let probing: Vec<f64> = metrics.iter().map(|m| m.probing_time_s).collect();
            let (asymptotic_error_n, asymptotic_error_ci95_n) = mean_ci95(&errors);
            let (probing_time_s, probing_time_ci95_s) = mean_ci95(&probing);
            rows.push(BenchRow {
                object: object.name.clone(),
                combo: combination.to_string(),
                asymptotic_error_n,
                asymptotic_error_ci95_n,
                probing_time_s,
                probing_time_ci95_s,
                max_force_n: metrics.iter().map(|m| m.max_force_n).fold(0.0, f64::max),
                overshoot_n: metrics.iter().map(|m| m.overshoot_n).sum::<f64>() / n,
                unsettled_runs: metrics.iter().filter(|m| !m.settled).count(),
                runs: metrics
                    .iter()
                    .enumerate()
                    .map(|(s, m)| BenchRun {
                        seed: scenario.conditions.seed.wrapping_add(s as u64),
                        asymptotic_error_n: m.asymptotic_error_n,
                        probing_time_s: m.probing_time_s,
                        settled: m.settled,
                        oscillation_n: m.oscillation_n,
                        oscillation_hz: m.oscillation_hz,
                    })
                    .collect(),
            });
            per_seed.push(metrics);
        }
    }
    let noise_floor_n = scenario.conditions.force_noise_n;
    let averages = combinations
        .iter()
        .enumerate()
        .map(|(c, combination)| {
            // Seed s's average over objects of this combination, for every seed.
            let cells: Vec<&Vec<TrackingMetrics>> = per_seed
                .iter()
                .skip(c)
                .step_by(combinations.len())
                .collect();
            let over_objects = |metric: fn(&TrackingMetrics) -> f64| -> Vec<f64> {
                (0..seeds as usize)
                    .map(|s| {
                        cells.iter().map(|cell| metric(&cell[s])).sum::<f64>()
                            / cells.len().max(1) as f64
                    })
                    .collect()
            };
            let (asymptotic_error_n, asymptotic_error_ci95_n) =
                mean_ci95(&over_objects(|m| m.asymptotic_error_n));
            let (probing_time_s, probing_time_ci95_s) =
                mean_ci95(&over_objects(|m| m.probing_time_s));
            BenchAverage {
                combo: combination.to_string(),
                asymptotic_error_n,
                asymptotic_error_ci95_n,
                asymptotic_error_floor_multiple: (noise_floor_n > 0.0)
                    .then(|| asymptotic_error_n / noise_floor_n),
                probing_time_s,
                probing_time_ci95_s,
                runs: cells.iter().map(|cell| cell.len()).sum(),
                unsettled_runs: cells
                    .iter()
                    .map(|cell| cell.iter().filter(|m| !m.settled).count())
                    .sum(),
            }
        })
        .collect();
    BenchReport {
        conditions: scenario.conditions,
        seeds,
        noise_floor_n,
        rows,
        averages,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_non_finite_metric_is_an_error_naming_the_run() {
        assert!(check_finite("lsm+pi", "foam", &[("rmse", 0.1)]).is_ok());
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            let err =
                check_finite("lsm+pi", "foam", &[("rmse", 0.1), ("max force", bad)]).unwrap_err();
            assert!(
                matches!(
                    err,
                    SimError::NonFinite {
                        metric: "max force",
                        ..
                    }
                ),
                "{err}"
            );
            let text = err.to_string();
            assert!(
                text.contains("lsm+pi on \"foam\"") && text.contains("max force"),
                "{text}"
            );
        }
    }
}
