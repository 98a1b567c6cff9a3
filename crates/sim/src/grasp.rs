//! The grasp application of the paper's section 5: close slowly until 1 N, lift the object,
//! plan the target force from the measured tangential load by Coulomb's law
//! (`F_d = max(1.2 F_T / mu, 1 N)`) and track it. A grasp fails when the object slips
//! (`F < F_T / mu`) or is damaged (`F > break_force_n`).

use crate::{run_jobs, simulated_plant, Combination, SimError};
use adaptigrip_core::{
    ApproachSettings, ClosedLoop, Controller, CoulombPlanner, LoopSettings, StiffnessEstimator,
    Trace,
};
use adaptigrip_plants::{ranges, Conditions, GraspOutcome, LiftProfile, LiftedPlant, ObjectSpec};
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

/// The object's mass (kg) and friction coefficient, which a grasp needs; the error names
/// the object and the missing key.
pub fn grasp_parameters(object: &ObjectSpec) -> Result<(f64, f64), SimError> {
    let missing = |key: &str, what: &str| {
        SimError::Invalid(format!(
            "object \"{}\" has no `{key}`: grasp needs the {what}",
            object.name
        ))
    };
    let mass = object
        .mass_kg
        .ok_or_else(|| missing("mass_kg", "object's mass"))?;
    let mu = object
        .friction_mu
        .ok_or_else(|| missing("friction_mu", "fingertip friction"))?;
    Ok((mass, mu))
}

/// Grasps and lifts `object` with `combination` (freshly built for `conditions`) under
/// `conditions` (its noise, actuator, fingertip and period; its tracking duration and
/// reference are replaced by `settings`).
pub fn grasp(
    object: &ObjectSpec,
    combination: &Combination,
    conditions: &Conditions,
    settings: &GraspSettings,
) -> Result<GraspResult, SimError> {
    let (estimator, controller) = combination.build_for_run(conditions)?;
    grasp_parts(
        combination.name(),
        object,
        estimator,
        controller,
        conditions,
        settings,
    )
}

/// [`grasp`] with parts you built yourself, named `name` in the result.
pub fn grasp_parts<E: StiffnessEstimator, C: Controller>(
    name: &str,
    object: &ObjectSpec,
    estimator: E,
    controller: C,
    conditions: &Conditions,
    settings: &GraspSettings,
) -> Result<GraspResult, SimError> {
    let (mass_kg, friction_mu) = grasp_parameters(object)?;
    if !ranges::DURATION_S.contains(settings.duration_s) {
        return Err(SimError::Invalid(format!(
            "grasp duration {}",
            ranges::DURATION_S.message(settings.duration_s)
        )));
    }
    ranges::check_steps("grasp duration", settings.duration_s, conditions.period_s)
        .map_err(|e| SimError::Invalid(e.to_string()))?;
    let plant = LiftedPlant::new(
        simulated_plant(object, conditions)?,
        mass_kg,
        friction_mu,
        settings.contact_force_n,
        settings.lift,
    )
    .map_err(|error| SimError::Object {
        object: object.name.clone(),
        error,
    })?;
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
    let mut closed_loop = ClosedLoop::new(plant, estimator, controller, planner, loop_settings);
    let trace = closed_loop.run().map_err(|error| SimError::Loop {
        combination: name.to_string(),
        object: object.name.clone(),
        error,
    })?;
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
    crate::simulate::check_finite(
        name,
        &object.name,
        &[
            ("peak force", outcome.peak_force_n),
            ("rmse", rmse_n),
            ("slip", outcome.slip_mm),
            ("slip time", outcome.slip_s),
            ("peak tangential force", outcome.peak_tangential_force_n),
        ],
    )?;
    let row = GraspRow {
        object: object.name.clone(),
        combo: name.to_string(),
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

/// Every object x combination (in parallel with the `parallel` feature), rows in object
/// order then combination order. `keep` receives every result (for plots).
pub fn grasp_all(
    objects: &[ObjectSpec],
    combinations: &[Combination],
    conditions: &Conditions,
    settings: &GraspSettings,
    keep: &(dyn Fn(&GraspResult) + Sync),
) -> Result<Vec<GraspRow>, SimError> {
    crate::simulate::distinct_names(combinations)?;
    for object in objects {
        grasp_parameters(object)?;
    }
    let jobs: Vec<(usize, usize)> = (0..objects.len())
        .flat_map(|o| (0..combinations.len()).map(move |c| (o, c)))
        .collect();
    run_jobs(&jobs, |&(o, c)| {
        let result = grasp(&objects[o], &combinations[c], conditions, settings)?;
        keep(&result);
        Ok(result.row)
    })
    .into_iter()
    .collect()
}
