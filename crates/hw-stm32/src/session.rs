//! The paper's protocol on the gripper in split mode: the host estimates k̂ at 100 Hz and sends
//! it with the target; the firmware closes the force loop at 1 kHz. (Host mode needs nothing
//! here: [`Stm32Gripper`] is a `Plant`, so `adaptigrip_core::ClosedLoop` runs it.)
//!
//! Built from core's `ClosedLoop` step API, so the approach, the checks and the estimator
//! half of every period are the very code a host-mode or simulated run executes.

use crate::host::Stm32Gripper;
use crate::link::ByteLink;
use adaptigrip_core::{
    ClosedLoop, LoopError, LoopSettings, Plant, Reference, RemoteController, RunSummary,
    StepRecord, StiffnessEstimator, Trace, MAX_PREVIEW_STEPS,
};

/// Approaches as `ClosedLoop` does (velocity commands until the contact force), then for
/// `settings.duration_s` sends `(F_d, k̂)` every period and records what the gripper reports.
/// `on_step` sees each record as it is made (e.g. to go silent at a given time). The gripper
/// is stopped at the end and on every error. The records' `velocity_command_mm_s` is the
/// finger velocity the gripper reports, since its own PI makes the command.
pub fn run_split<L, E, R>(
    gripper: &mut Stm32Gripper<L>,
    estimator: E,
    reference: R,
    settings: &LoopSettings,
    mut on_step: impl FnMut(&StepRecord, &mut Stm32Gripper<L>),
) -> Result<Trace, LoopError>
where
    L: ByteLink,
    E: StiffnessEstimator,
    R: Reference,
{
    let mut closed_loop = ClosedLoop::new(
        &mut *gripper,
        estimator,
        RemoteController,
        reference,
        *settings,
    );
    let result = (|| {
        let period_s = closed_loop.check()?;
        let start = closed_loop.read(0.0)?;
        let mut sample = closed_loop.approach(start)?;
        let contact_time_s = sample.time_s;
        let steps = closed_loop.tracking_steps(period_s);
        let mut records = Vec::with_capacity(steps);
        let mut preview = [0.0; MAX_PREVIEW_STEPS];
        for step in 0..steps {
            let time_s = step as f64 * period_s;
            if step > 0 {
                sample = closed_loop.read(time_s)?;
            }
            let estimate = closed_loop.estimate(time_s, period_s, &sample, &mut preview);
            let gripper = closed_loop.plant_mut();
            gripper
                .send_split(estimate.target_force_n, estimate.stiffness_n_per_mm)
                .map_err(|error| LoopError::Plant { time_s, error })?;
            let reported_velocity_mm_s = gripper
                .latest()
                .map_or(f64::NAN, |t| t.velocity_mm_s as f64);
            let record = StepRecord::of_period(time_s, &sample, &estimate, reported_velocity_mm_s);
            on_step(&record, gripper);
            records.push(record);
        }
        Ok(Trace {
            period_s,
            records,
            summary: RunSummary {
                steps,
                approach_s: contact_time_s - start.time_s,
                contact_time_s,
            },
        })
    })();
    let stopped = closed_loop.plant_mut().stop();
    match (result, stopped) {
        (Err(e), _) => Err(e),
        (Ok(_), Err(error)) => Err(LoopError::Plant {
            time_s: settings.duration_s,
            error,
        }),
        (Ok(trace), Ok(())) => Ok(trace),
    }
}
