//! The paper's protocol on the gripper in split mode: the host estimates k̂ at 100 Hz and sends
//! it with the target; the firmware closes the force loop at 1 kHz. (Host mode needs nothing
//! here: [`Stm32Gripper`] is a `Plant`, so `adaptigrip_core::ClosedLoop` runs it.)

use crate::host::Stm32Gripper;
use crate::link::ByteLink;
use adaptigrip_core::{
    LoopError, LoopSettings, Plant, Reference, RunSummary, Sample, StepRecord, StiffnessEstimator,
    Trace,
};

fn read(gripper: &mut Stm32Gripper<impl ByteLink>, time_s: f64) -> Result<Sample, LoopError> {
    let sample = gripper
        .read()
        .map_err(|source| LoopError::Plant { time_s, source })?;
    if let Some((quantity, value)) = sample.first_non_finite() {
        let _ = gripper.stop();
        return Err(LoopError::InvalidSample {
            time_s,
            quantity,
            value,
        });
    }
    Ok(sample)
}

/// Approaches as `ClosedLoop` does (velocity commands until the contact force), then for
/// `settings.duration_s` sends `(F_d, k̂)` every period and records what the gripper reports.
/// `on_step` sees each record as it is made (e.g. to go silent at a given time). The gripper
/// is stopped at the end and on every error. The records' `velocity_command_mm_s` is the
/// finger velocity the gripper reports, since its own PI makes the command.
pub fn run_split<L, E, R>(
    gripper: &mut Stm32Gripper<L>,
    estimator: &mut E,
    reference: &R,
    settings: &LoopSettings,
    mut on_step: impl FnMut(&StepRecord, &mut Stm32Gripper<L>),
) -> Result<Trace, LoopError>
where
    L: ByteLink,
    E: StiffnessEstimator + ?Sized,
    R: Reference + ?Sized,
{
    settings.validate()?;
    let result = (|| {
        let period_s = gripper.period_s();
        let start = read(gripper, 0.0)?;
        let mut sample = start;
        if let Some(approach) = settings.approach {
            let mut max_force_n = sample.force_n;
            while sample.force_n < approach.contact_force_n {
                let elapsed_s = sample.time_s - start.time_s;
                estimator.update(&sample);
                if elapsed_s >= approach.timeout_s {
                    return Err(LoopError::ContactNotReached {
                        timeout_s: approach.timeout_s,
                        force_n: max_force_n,
                    });
                }
                gripper
                    .actuate(approach.velocity_mm_s)
                    .map_err(|source| LoopError::Plant {
                        time_s: elapsed_s,
                        source,
                    })?;
                sample = read(gripper, elapsed_s)?;
                max_force_n = max_force_n.max(sample.force_n);
            }
        }
        let contact_time_s = sample.time_s;
        let steps = (settings.duration_s / period_s).round() as usize;
        let mut records = Vec::with_capacity(steps);
        for step in 0..steps {
            let time_s = step as f64 * period_s;
            if step > 0 {
                sample = read(gripper, time_s)?;
            }
            let target_force_n = reference.target_force_n(time_s, &sample);
            let stiffness = estimator.update(&sample);
            gripper
                .send_split(target_force_n, stiffness)
                .map_err(|source| LoopError::Plant { time_s, source })?;
            let record = StepRecord {
                time_s,
                force_n: sample.force_n,
                target_force_n,
                position_mm: sample.position_mm,
                tangential_force_n: sample.tangential_force_n,
                stiffness_estimate_n_per_mm: stiffness,
                true_stiffness_n_per_mm: None,
                velocity_command_mm_s: gripper
                    .latest()
                    .map_or(f64::NAN, |t| t.velocity_mm_s as f64),
            };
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
    let stopped = gripper.stop();
    match (result, stopped) {
        (Err(e), _) => Err(e),
        (Ok(_), Err(source)) => Err(LoopError::Plant {
            time_s: settings.duration_s,
            source,
        }),
        (Ok(trace), Ok(())) => Ok(trace),
    }
}
