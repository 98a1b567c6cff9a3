//! The grasp application of the paper's section 5: close slowly until 1 N, lift the object,
//! plan the target force from the measured tangential load by Coulomb's law
//! (`F_d = max(1.2 F_T / mu, 1 N)`) and track it. A grasp fails when the object slips
//! (`F < F_T / mu`) or is damaged (`F > break_force_n`).

use crate::combo::Combo;
use crate::scenario::{Conditions, ObjectSpec};
use crate::sim::simulated_plant;
use adaptigrip_core::{ApproachSettings, ClosedLoop, CoulombPlanner, LoopSettings, Trace};
use adaptigrip_plants::{GraspOutcome, LiftProfile, LiftedPlant};
use anyhow::Context;
use rayon::prelude::*;
use serde::Serialize;

/// How a grasp is run; the object supplies its mass, friction and break force.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct GraspSettings {
    /// The arm's lift.
    pub lift: LiftProfile,
    /// The normal force that counts as contact and ends the slow closing (the paper: 1 N).
    pub contact_force_n: f64,
    /// Time tracked after contact, in s.
    pub duration_s: f64,
    /// The planner's margin over the Coulomb bound (the paper: 1.2).
    pub safety_factor: f64,
    /// The planner's smallest target (the paper: 1 N).
    pub min_force_n: f64,
    /// Slide of the object relative to the fingers above which the grasp counts as slipped,
    /// in mm: below it, the slip is incipient (what a tactile sensor registers as the
    /// contact's edge letting go), above it the object visibly moves in the hand.
    pub slip_tolerance_mm: f64,
}

impl Default for GraspSettings {
    fn default() -> Self {
        Self {
            lift: LiftProfile::default(),
            contact_force_n: 1.0,
            duration_s: 8.0,
            safety_factor: 1.2,
            min_force_n: 1.0,
            slip_tolerance_mm: 1.0,
        }
    }
}

/// One grasp's verdict.
#[derive(Debug, Clone, Serialize)]
pub struct GraspRow {
    /// Object name.
    pub object: String,
    /// Combination name.
    pub combo: String,
    /// Whether the object slid more than the slip tolerance (1 mm) against the fingers.
    pub slipped: bool,
    /// Whether the force ever exceeded the object's `break_force_n`.
    pub damaged: bool,
    /// Largest true normal force, in N.
    pub peak_force_n: f64,
    /// RMSE of the measured force against the planned target over the tracked part, in N.
    pub rmse_n: f64,
    /// Distance the object slid relative to the fingers, in mm.
    pub slip_mm: f64,
    /// Total time the true force was below the Coulomb bound `F_T / mu`, in s.
    pub slip_s: f64,
    /// First instant below the Coulomb bound, in s.
    pub first_slip_s: Option<f64>,
    /// Largest tangential load per contact, in N.
    pub peak_tangential_force_n: f64,
}

/// One grasp with its trace.
#[derive(Debug, Clone)]
pub struct GraspResult {
    /// The verdict.
    pub row: GraspRow,
    /// What the plant reported about slip and the lift.
    pub outcome: GraspOutcome,
    /// Per-period records (after contact).
    pub trace: Trace,
}

/// Why an object cannot be grasped: `grasp` needs its mass and friction.
fn grasp_parameters(object: &ObjectSpec) -> anyhow::Result<(f64, f64)> {
    let mass = object.mass_kg.with_context(|| {
        format!(
            "object \"{}\" has no `mass_kg`: grasp needs the object's mass",
            object.name
        )
    })?;
    let mu = object.friction_mu.with_context(|| {
        format!(
            "object \"{}\" has no `friction_mu`: grasp needs the fingertip friction",
            object.name
        )
    })?;
    Ok((mass, mu))
}

/// Grasps and lifts `object` with `combo` under `conditions` (its noise, actuator, fingertip
/// and period; its tracking duration and reference are replaced by `settings`).
pub fn grasp(
    object: &ObjectSpec,
    combo: &Combo,
    conditions: &Conditions,
    settings: &GraspSettings,
) -> anyhow::Result<GraspResult> {
    let (mass_kg, friction_mu) = grasp_parameters(object)?;
    anyhow::ensure!(
        settings.duration_s.is_finite() && settings.duration_s > 0.0,
        "grasp duration must be a finite number of seconds > 0, got {}",
        settings.duration_s
    );
    let plant = LiftedPlant::new(
        simulated_plant(object, conditions)?,
        mass_kg,
        friction_mu,
        settings.contact_force_n,
        settings.lift,
    )
    .with_context(|| format!("object \"{}\"", object.name))?;
    let planner = CoulombPlanner {
        friction_mu,
        safety_factor: settings.safety_factor,
        min_force_n: settings.min_force_n,
    };
    let loop_settings = LoopSettings {
        duration_s: settings.duration_s,
        approach: Some(ApproachSettings {
            velocity_mm_s: conditions.approach_velocity_mm_s,
            contact_force_n: settings.contact_force_n,
            ..ApproachSettings::default()
        }),
    };
    let estimator = combo.build_estimator(conditions)?;
    let controller = combo.build_controller(conditions)?;
    let mut closed_loop = ClosedLoop::new(plant, estimator, controller, planner, loop_settings);
    let trace = closed_loop
        .run()
        .with_context(|| format!("{combo} grasping \"{}\"", object.name))?;
    let plant = closed_loop.plant();
    let outcome = plant.outcome();
    let n = trace.records.len().max(1) as f64;
    let rmse_n = (trace
        .records
        .iter()
        .map(|r| r.error_n() * r.error_n())
        .sum::<f64>()
        / n)
        .sqrt();
    let row = GraspRow {
        object: object.name.clone(),
        combo: combo.to_string(),
        slipped: outcome.slipped(settings.slip_tolerance_mm),
        damaged: plant.plant().object_damaged(),
        peak_force_n: outcome.peak_force_n,
        rmse_n,
        slip_mm: outcome.slip_mm,
        slip_s: outcome.slip_s,
        first_slip_s: outcome.first_slip_s,
        peak_tangential_force_n: outcome.peak_tangential_force_n,
    };
    Ok(GraspResult {
        row,
        outcome,
        trace,
    })
}

/// Every object x combination in parallel, rows in object order then combination order.
/// `keep` receives every result (for plots).
pub fn grasp_all(
    objects: &[ObjectSpec],
    combos: &[Combo],
    conditions: &Conditions,
    settings: &GraspSettings,
    keep: &(dyn Fn(&GraspResult) + Sync),
) -> anyhow::Result<Vec<GraspRow>> {
    for object in objects {
        grasp_parameters(object)?;
    }
    let jobs: Vec<(usize, usize)> = (0..objects.len())
        .flat_map(|o| (0..combos.len()).map(move |c| (o, c)))
        .collect();
    jobs.par_iter()
        .map(|&(o, c)| {
            let result = grasp(&objects[o], &combos[c], conditions, settings)?;
            keep(&result);
            Ok(result.row)
        })
        .collect()
}

/// The rows as a fixed-width table.
pub fn grasp_table(rows: &[GraspRow]) -> String {
    use std::fmt::Write as _;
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
