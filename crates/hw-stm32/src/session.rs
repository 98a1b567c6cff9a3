//! The paper's protocol on the gripper in split mode: the host estimates k̂ every period and
//! sends it with the target; the firmware's controller closes the force loop on the newest
//! sample. (Host mode needs nothing
//! here: [`Stm32Gripper`] is a `Plant`, so `adaptigrip_core::ClosedLoop` runs it.)
//!
//! Built on core's `ClosedLoop::run_periods`, so the checks, the approach, the stop on every
//! path and the estimator half of every period are the very code a host-mode or simulated
//! run executes; only what a period commands differs.

use crate::host::Stm32Gripper;
use crate::link::ByteLink;
use adaptigrip_core::{
    ClosedLoop, LoopError, LoopSettings, Plant, Reference, RemoteController, RunSummary, Sample,
    StepRecord, StiffnessEstimator, Trace,
};

/// Approaches as `ClosedLoop` does (velocity commands until the contact force), then for
/// `settings.duration_s` sends `(F_d, k̂)` every period and records what the gripper reports.
/// The gripper is stopped at the end and on every error. The records' `velocity_command_mm_s`
/// is the command the device's controller made, as its telemetry reports it.
pub fn run_split<L, E, R>(
    gripper: &mut Stm32Gripper<L>,
    estimator: E,
    reference: R,
    settings: &LoopSettings,
) -> Result<Trace, LoopError>
where
    L: ByteLink,
    E: StiffnessEstimator,
    R: Reference,
{
    let period_s = gripper.period_s();
    let mut records = Vec::new();
    let mut approach = Vec::new();
    let summary = run_split_with(
        gripper,
        estimator,
        reference,
        settings,
        |record| records.push(*record),
        |record| approach.push(*record),
    )?;
    Ok(Trace {
        period_s,
        records,
        summary,
        approach,
    })
}

/// [`run_split`], handing each tracking period's record to `sink` and each approach
/// period's to `approach_sink` as it is made: a caller keeps what was recorded when the run
/// fails.
pub fn run_split_with<L, E, R>(
    gripper: &mut Stm32Gripper<L>,
    estimator: E,
    reference: R,
    settings: &LoopSettings,
    sink: impl FnMut(&StepRecord),
    approach_sink: impl FnMut(&StepRecord),
) -> Result<RunSummary, LoopError>
where
    L: ByteLink,
    E: StiffnessEstimator,
    R: Reference,
{
    let mut closed_loop =
        ClosedLoop::new(gripper, estimator, RemoteController, reference, *settings);
    let mut clock = DeviceClock::default();
    closed_loop.run_periods_with_approach(
        |lp, time_s, period_s, sample| {
            let time_s = clock.since_contact(time_s, sample);
            let estimate = lp.estimate(time_s, period_s, sample);
            let device_command_mm_s = lp
                .plant()
                .latest()
                .map_or(0.0, |t| t.velocity_command_mm_s as f64);
            StepRecord::of_period(time_s, sample, &estimate, device_command_mm_s)
        },
        |lp, record| {
            lp.plant_mut()
                .send_split(record.target_force_n, record.stiffness_estimate_n_per_mm)
                .map_err(|error| LoopError::Plant {
                    time_s: record.time_s,
                    error,
                })
        },
        sink,
        approach_sink,
    )
}

/// A run's time on the device's clock: a tracking period's record and its reference are
/// stamped with the device time since contact, not with the period's count times the
/// period, so that a lost telemetry record is a gap in the trace instead of shifting every
/// later row (the loop runs one period per record the host receives).
#[derive(Clone, Copy, Debug, Default)]
pub struct DeviceClock {
    contact_s: Option<f64>,
}

impl DeviceClock {
    /// The device time since contact of `sample`, the record of the tracking period the
    /// loop counts as `time_s` (the first one, at 0, is the contact).
    ///
    /// ```
    /// use adaptigrip_core::Sample;
    /// use adaptigrip_hw_stm32::session::DeviceClock;
    /// let mut clock = DeviceClock::default();
    /// assert_eq!(clock.since_contact(0.0, &Sample::new(3.0, 0.5, 2.0)), 0.0);
    /// // Two records lost: the loop's third period is the device's fifth.
    /// let t = clock.since_contact(0.02, &Sample::new(3.05, 0.6, 2.0));
    /// assert!((t - 0.05).abs() < 1e-9);
    /// ```
    pub fn since_contact(&mut self, time_s: f64, sample: &Sample) -> f64 {
        let contact_s = *self.contact_s.get_or_insert(sample.time_s - time_s);
        sample.time_s - contact_s
    }
}
