//! Running simulations: one object with one combination, or a whole benchmark.

use crate::combo::Combo;
use crate::scenario::{Conditions, ObjectSpec, ReferenceSpec, Scenario};
use adaptigrip_core::metrics::{evaluate, MetricsSettings, TrackingMetrics};
use adaptigrip_core::{ApproachSettings, ClosedLoop, LoopSettings, Trace};
use adaptigrip_plants::{ActuatorSettings, SensorSettings, SimulatedPlant, SimulationSettings};
use anyhow::Context;
use rayon::prelude::*;
use serde::Serialize;

/// One simulated run and its metrics.
#[derive(Debug, Clone)]
pub struct SimulationResult {
    /// The object's name.
    pub object: String,
    /// The combination.
    pub combo: Combo,
    /// Per-period records.
    pub trace: Trace,
    /// The paper's metrics of the trace.
    pub metrics: TrackingMetrics,
}

/// The simulated plant's settings for `conditions` and `object`.
pub fn simulation_settings(conditions: &Conditions, object: &ObjectSpec) -> SimulationSettings {
    SimulationSettings {
        period_s: conditions.period_s,
        actuator: ActuatorSettings {
            lag_s: conditions.velocity_lag_s,
            max_velocity_mm_s: conditions.max_velocity_mm_s,
            ..ActuatorSettings::default()
        },
        sensor: SensorSettings {
            force_noise_n: conditions.force_noise_n,
            position_quantum_mm: conditions.position_quantum_mm,
        },
        fingertip_n_per_mm: Some(
            object
                .fingertip_n_per_mm
                .unwrap_or(conditions.fingertip_n_per_mm),
        ),
        zero_force_drift: object.drift.map(|d| d.to_plant()),
        initial_gap_mm: 0.0,
        seed: conditions.seed,
    }
}

/// The simulated plant of `object` under `conditions`; errors name the object.
pub fn simulated_plant(
    object: &ObjectSpec,
    conditions: &Conditions,
) -> anyhow::Result<SimulatedPlant> {
    let model = object
        .build()
        .with_context(|| format!("object \"{}\"", object.name))?;
    SimulatedPlant::new(model, simulation_settings(conditions, object))
        .with_context(|| format!("object \"{}\"", object.name))
}

/// The metrics settings that go with a reference.
pub fn metrics_settings(reference: &ReferenceSpec) -> MetricsSettings {
    MetricsSettings {
        cycle_s: reference.cycle_s(MetricsSettings::default().cycle_s),
        ..MetricsSettings::default()
    }
}

/// Runs `combo` on `object` under `conditions`, tracking `reference` after the approach.
pub fn simulate(
    object: &ObjectSpec,
    combo: &Combo,
    conditions: &Conditions,
    reference: &ReferenceSpec,
) -> anyhow::Result<SimulationResult> {
    let plant = simulated_plant(object, conditions)?;
    let estimator = combo.build_estimator(conditions)?;
    let controller = combo.build_controller(conditions)?;
    let settings = LoopSettings {
        duration_s: conditions.duration_s,
        approach: Some(ApproachSettings {
            velocity_mm_s: conditions.approach_velocity_mm_s,
            contact_force_n: conditions.contact_force_n,
            ..ApproachSettings::default()
        }),
    };
    let mut closed_loop =
        ClosedLoop::new(plant, estimator, controller, reference.build(), settings);
    let trace = closed_loop
        .run()
        .with_context(|| format!("{combo} on \"{}\"", object.name))?;
    let metrics = evaluate(&trace.records, trace.period_s, &metrics_settings(reference));
    Ok(SimulationResult {
        object: object.name.clone(),
        combo: combo.clone(),
        trace,
        metrics,
    })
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
    /// Mean probing time over seeds, in seconds.
    pub probing_time_s: f64,
    /// Largest force over seeds, in newtons.
    pub max_force_n: f64,
    /// Mean overshoot over seeds, in newtons.
    pub overshoot_n: f64,
    /// Seeds whose sliding RMSE had not settled at the end.
    pub unsettled_runs: usize,
}

/// The average of one combination over all objects.
#[derive(Debug, Clone, Serialize)]
pub struct BenchAverage {
    /// Combination name.
    pub combo: String,
    /// Mean asymptotic error, in newtons.
    pub asymptotic_error_n: f64,
    /// Mean probing time, in seconds.
    pub probing_time_s: f64,
}

/// A whole benchmark: every object x combination.
#[derive(Debug, Clone, Serialize)]
pub struct BenchReport {
    /// The conditions of every run.
    pub conditions: Conditions,
    /// Noise seeds per cell.
    pub seeds: u64,
    /// Cells, objects in scenario order, combinations in the order given.
    pub rows: Vec<BenchRow>,
    /// Per-combination averages over objects.
    pub averages: Vec<BenchAverage>,
}

/// Runs every object x combo x seed in parallel. Seed i uses noise seed
/// `conditions.seed + i`, the same for every combination, so combinations are compared on
/// the same noise; results do not depend on thread scheduling. `on_done` is called after
/// each run (for a progress bar), `keep` receives every run's result (for plots).
pub fn bench(
    scenario: &Scenario,
    combos: &[Combo],
    seeds: u64,
    on_done: &(dyn Fn() + Sync),
    keep: &(dyn Fn(&SimulationResult) + Sync),
) -> anyhow::Result<BenchReport> {
    let seeds = seeds.max(1);
    let jobs: Vec<(usize, usize, u64)> = (0..scenario.objects.len())
        .flat_map(|o| (0..combos.len()).flat_map(move |c| (0..seeds).map(move |s| (o, c, s))))
        .collect();
    let results: Vec<anyhow::Result<TrackingMetrics>> = jobs
        .par_iter()
        .map(|&(o, c, s)| {
            let conditions = Conditions {
                seed: scenario.conditions.seed.wrapping_add(s),
                ..scenario.conditions
            };
            let result = simulate(
                &scenario.objects[o],
                &combos[c],
                &conditions,
                &scenario.reference,
            );
            on_done();
            let result = result?;
            if s == 0 {
                keep(&result);
            }
            Ok(result.metrics)
        })
        .collect();
    let mut rows = Vec::new();
    let mut results = results.into_iter();
    for object in &scenario.objects {
        for combo in combos {
            let mut metrics = Vec::new();
            for _ in 0..seeds {
                metrics.push(results.next().expect("one result per job")?);
            }
            let n = metrics.len() as f64;
            rows.push(BenchRow {
                object: object.name.clone(),
                combo: combo.to_string(),
                asymptotic_error_n: metrics.iter().map(|m| m.asymptotic_error_n).sum::<f64>() / n,
                probing_time_s: metrics.iter().map(|m| m.probing_time_s).sum::<f64>() / n,
                max_force_n: metrics.iter().map(|m| m.max_force_n).fold(0.0, f64::max),
                overshoot_n: metrics.iter().map(|m| m.overshoot_n).sum::<f64>() / n,
                unsettled_runs: metrics.iter().filter(|m| !m.settled).count(),
            });
        }
    }
    let averages = combos
        .iter()
        .map(|combo| {
            let name = combo.to_string();
            let cells: Vec<&BenchRow> = rows.iter().filter(|r| r.combo == name).collect();
            let n = cells.len().max(1) as f64;
            BenchAverage {
                combo: name,
                asymptotic_error_n: cells.iter().map(|r| r.asymptotic_error_n).sum::<f64>() / n,
                probing_time_s: cells.iter().map(|r| r.probing_time_s).sum::<f64>() / n,
            }
        })
        .collect();
    Ok(BenchReport {
        conditions: scenario.conditions,
        seeds,
        rows,
        averages,
    })
}
