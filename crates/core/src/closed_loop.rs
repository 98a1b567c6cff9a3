//! The closed loop: approach until contact, then track the reference.

use crate::{Controller, LoopError, Plant, Reference, Sample, StiffnessEstimator, Target};

/// The longest target preview the loop hands a controller, in periods.
pub const MAX_PREVIEW_STEPS: usize = 64;

/// The most periods a run may take, tracking and approach each (`duration_s / period` and
/// `approach.timeout_s / period`): every run's work is bounded, and a recorded
/// [`Trace`] stays below about 1 GB.
pub const MAX_RUN_STEPS: f64 = 1e7;

/// How the finger finds the object before tracking starts (the paper: close slowly until
/// 0.5 N).
///
/// ```
/// let a = adaptigrip_core::ApproachSettings::default();
/// assert_eq!(a.contact_force_n, 0.5);
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct ApproachSettings {
    /// Closing velocity during the approach, in mm/s.
    pub velocity_mm_s: f64,
    /// Force at which contact counts as made and tracking starts, in newtons.
    pub contact_force_n: f64,
    /// Longest approach before giving up, in seconds.
    pub timeout_s: f64,
}

impl Default for ApproachSettings {
    fn default() -> Self {
        Self {
            velocity_mm_s: 2.0,
            contact_force_n: 0.5,
            timeout_s: 30.0,
        }
    }
}

/// Settings of one closed-loop run.
///
/// ```
/// use adaptigrip_core::LoopSettings;
/// let s = LoopSettings { duration_s: 80.0, approach: None };
/// assert!(s.validate().is_ok());
/// assert!(LoopSettings { duration_s: -1.0, approach: None }.validate().is_err());
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct LoopSettings {
    /// Tracking duration after contact, in seconds.
    pub duration_s: f64,
    /// The approach phase; `None` starts tracking at the first sample.
    pub approach: Option<ApproachSettings>,
}

impl Default for LoopSettings {
    fn default() -> Self {
        Self {
            duration_s: 80.0,
            approach: Some(ApproachSettings::default()),
        }
    }
}

impl LoopSettings {
    /// Checks every field; the message names the one that is wrong.
    ///
    /// ```
    /// use adaptigrip_core::{ApproachSettings, LoopSettings};
    /// let bad = LoopSettings {
    ///     duration_s: 1.0,
    ///     approach: Some(ApproachSettings { velocity_mm_s: 0.0, ..Default::default() }),
    /// };
    /// assert!(bad.validate().unwrap_err().to_string().contains("velocity_mm_s"));
    /// ```
    pub fn validate(&self) -> Result<(), LoopError> {
        if !(self.duration_s.is_finite() && self.duration_s > 0.0) {
            return Err(LoopError::InvalidSettings(
                "duration_s must be finite and > 0",
            ));
        }
        if let Some(a) = self.approach {
            if !(a.velocity_mm_s.is_finite() && a.velocity_mm_s > 0.0) {
                return Err(LoopError::InvalidSettings(
                    "approach.velocity_mm_s must be finite and > 0",
                ));
            }
            if !(a.contact_force_n.is_finite() && a.contact_force_n > 0.0) {
                return Err(LoopError::InvalidSettings(
                    "approach.contact_force_n must be finite and > 0",
                ));
            }
            if !(a.timeout_s.is_finite() && a.timeout_s > 0.0) {
                return Err(LoopError::InvalidSettings(
                    "approach.timeout_s must be finite and > 0",
                ));
            }
        }
        Ok(())
    }
}

/// What happened in one period: a tracking period's record, or an approach period's (see
/// [`Trace::approach`]).
///
/// ```
/// let r = adaptigrip_core::StepRecord::default();
/// assert_eq!(r.error_n(), 0.0);
/// ```
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct StepRecord {
    /// Time since tracking started, in seconds.
    pub time_s: f64,
    /// Measured force, in newtons.
    pub force_n: f64,
    /// Target force, in newtons.
    pub target_force_n: f64,
    /// Finger position, in millimetres.
    pub position_mm: f64,
    /// Measured tangential force, in newtons.
    pub tangential_force_n: f64,
    /// The estimator's k̂, in N/mm.
    pub stiffness_estimate_n_per_mm: f64,
    /// Ground-truth generalized stiffness, in N/mm (simulation only).
    pub true_stiffness_n_per_mm: Option<f64>,
    /// Commanded velocity for the next period, in mm/s.
    pub velocity_command_mm_s: f64,
    /// The sample's own timestamp (the plant's clock), in seconds: what the estimator saw.
    /// `time_s` is the loop's time since contact, which differs from it in the last bits,
    /// and by the contact time; a replay feeds the estimator this one.
    #[cfg_attr(feature = "serde", serde(default))]
    pub sample_time_s: f64,
}

impl StepRecord {
    /// The record of a tracking period `time_s` after contact: what was measured, what the
    /// estimator half decided, and the velocity commanded (or, where the device closes the
    /// loop, the velocity it reported).
    ///
    /// ```
    /// use adaptigrip_core::{Estimate, Sample, StepRecord};
    /// let e = Estimate { target_force_n: 2.0, stiffness_n_per_mm: 0.5, preview_steps: 0 };
    /// let r = StepRecord::of_period(0.1, &Sample::new(5.0, 1.5, 3.0), &e, 10.0);
    /// assert_eq!((r.time_s, r.error_n(), r.velocity_command_mm_s), (0.1, 0.5, 10.0));
    /// ```
    pub fn of_period(
        time_s: f64,
        sample: &Sample,
        estimate: &Estimate,
        velocity_command_mm_s: f64,
    ) -> Self {
        Self {
            time_s,
            force_n: sample.force_n,
            target_force_n: estimate.target_force_n,
            position_mm: sample.position_mm,
            tangential_force_n: sample.tangential_force_n,
            stiffness_estimate_n_per_mm: estimate.stiffness_n_per_mm,
            true_stiffness_n_per_mm: sample.true_stiffness_n_per_mm,
            velocity_command_mm_s,
            sample_time_s: sample.time_s,
        }
    }

    /// The record of an approach period: `sample`, `elapsed_s` after the approach began,
    /// the estimator's k̂ after seeing it, the contact force the approach closes until (as
    /// the target) and the closing velocity commanded.
    ///
    /// ```
    /// use adaptigrip_core::{Sample, StepRecord};
    /// let r = StepRecord::of_approach(0.2, &Sample::new(5.2, 0.1, 1.0), 0.8, 0.5, 2.0);
    /// assert_eq!((r.time_s, r.sample_time_s, r.target_force_n), (0.2, 5.2, 0.5));
    /// ```
    pub fn of_approach(
        elapsed_s: f64,
        sample: &Sample,
        stiffness_estimate_n_per_mm: f64,
        contact_force_n: f64,
        velocity_command_mm_s: f64,
    ) -> Self {
        Self {
            time_s: elapsed_s,
            force_n: sample.force_n,
            target_force_n: contact_force_n,
            position_mm: sample.position_mm,
            tangential_force_n: sample.tangential_force_n,
            stiffness_estimate_n_per_mm,
            true_stiffness_n_per_mm: sample.true_stiffness_n_per_mm,
            velocity_command_mm_s,
            sample_time_s: sample.time_s,
        }
    }

    /// Tracking error F_d - F, in newtons.
    ///
    /// ```
    /// let r = adaptigrip_core::StepRecord { force_n: 1.0, target_force_n: 1.5, ..Default::default() };
    /// assert_eq!(r.error_n(), 0.5);
    /// ```
    pub fn error_n(&self) -> f64 {
        self.target_force_n - self.force_n
    }
}

/// Totals of a run, without the per-step records.
///
/// ```
/// let s = adaptigrip_core::RunSummary::default();
/// assert_eq!(s.steps, 0);
/// ```
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct RunSummary {
    /// Tracking periods run.
    pub steps: usize,
    /// Duration of the approach, in seconds (0 without one).
    pub approach_s: f64,
    /// Plant time at which tracking started, in seconds.
    pub contact_time_s: f64,
}

/// A run's per-period records with the period they were taken at.
///
/// ```
/// use adaptigrip_core::{StepRecord, Trace};
/// let t = Trace { period_s: 0.01, records: vec![StepRecord::default(); 3], ..Default::default() };
/// assert!((t.duration_s() - 0.03).abs() < 1e-12);
/// ```
#[cfg(feature = "alloc")]
#[derive(Clone, Debug, Default, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Trace {
    /// Control period, in seconds.
    pub period_s: f64,
    /// One record per tracking period.
    pub records: alloc::vec::Vec<StepRecord>,
    /// Totals of the run.
    pub summary: RunSummary,
    /// One record per approach period: the samples the estimator saw before contact (and
    /// its k̂ after each), so that the trace holds every sample the estimator saw. Each
    /// record's `time_s` is the time since the approach began (`summary.approach_s` at
    /// contact); empty for a run without an approach, or one recorded without it.
    #[cfg_attr(feature = "serde", serde(default))]
    pub approach: alloc::vec::Vec<StepRecord>,
}

#[cfg(feature = "alloc")]
impl Trace {
    /// Tracked duration, in seconds.
    pub fn duration_s(&self) -> f64 {
        self.records.len() as f64 * self.period_s
    }
}

/// A plant, an estimator, a controller and a reference wired together.
///
/// Works with concrete types (everything monomorphised, no allocation: what a
/// microcontroller wants) and with boxed trait objects chosen at run time alike.
///
/// [`run`](Self::run) and [`run_with`](Self::run_with) do a whole run. The same run is also
/// open as a step API, which every other loop of adaptigrip is built from instead of copying
/// this one: [`check`](Self::check) (settings, periods), [`read`](Self::read),
/// [`approach`](Self::approach) or [`approach_step`](Self::approach_step), then per period
/// [`tracking_step`](Self::tracking_step) (estimator and controller) or only its estimator
/// half, [`estimate`](Self::estimate) (split mode: the device's controller closes the loop),
/// and [`actuate`](Self::actuate).
///
/// A part that declares the period it was built for
/// ([`Controller::period_s`](crate::Controller::period_s),
/// [`StiffnessEstimator::period_s`](crate::StiffnessEstimator::period_s)) must match the
/// plant's, or the run is refused with [`LoopError::PeriodMismatch`] before anything moves.
///
/// Each tracking period: read a sample, ask the reference for F_d (and the preview the
/// controller wants), update the estimator, ask the controller for v_d, actuate. During the
/// approach the estimator already sees the samples (so it has data at contact), the
/// controller does not. Any non-finite sample or plant error stops the plant and ends the
/// run with an error.
///
/// ```
/// use adaptigrip_core::*;
///
/// struct Spring { t_s: f64, x_mm: f64 }
/// impl Plant for Spring {
///     fn period_s(&self) -> f64 { 0.01 }
///     fn read(&mut self) -> Result<Sample, PlantError> {
///         Ok(Sample::new(self.t_s, self.x_mm.max(0.0) * 2.0, self.x_mm))
///     }
///     fn actuate(&mut self, v: f64) -> Result<(), PlantError> {
///         self.x_mm += v * 0.01; self.t_s += 0.01; Ok(())
///     }
/// }
/// struct Known;
/// impl StiffnessEstimator for Known {
///     fn update(&mut self, _: &Sample) -> f64 { 2.0 }
///     fn reset(&mut self) {}
/// }
/// struct Deadbeat;
/// impl Controller for Deadbeat {
///     fn update(&mut self, s: &Sample, t: &Target, k: f64) -> f64 { (t.force_n - s.force_n) / (k * 0.01) }
///     fn reset(&mut self) {}
/// }
/// let settings = LoopSettings { duration_s: 1.0, approach: Some(ApproachSettings::default()) };
/// let step = Step { before_n: 1.0, after_n: 1.0, at_s: 0.0 };
/// let mut lp = ClosedLoop::new(Spring { t_s: 0.0, x_mm: 0.0 }, Known, Deadbeat, step, settings);
/// let trace = lp.run().unwrap();
/// assert!((trace.records.last().unwrap().force_n - 1.0).abs() < 1e-9);
/// ```
pub struct ClosedLoop<P, E, C, R> {
    plant: P,
    estimator: E,
    controller: C,
    reference: R,
    settings: LoopSettings,
    /// The controller's preview length, capped at [`MAX_PREVIEW_STEPS`] (asked once).
    preview_steps: usize,
    /// The target preview of the current period: its first `preview_steps` entries are the
    /// reference's targets 1, 2, ... periods ahead ([`estimate`](Self::estimate) fills it).
    preview: [f64; MAX_PREVIEW_STEPS],
}

impl<P, E, C, R> ClosedLoop<P, E, C, R>
where
    P: Plant,
    E: StiffnessEstimator,
    C: Controller,
    R: Reference,
{
    /// Wires the parts; nothing runs until [`run`](Self::run) or [`run_with`](Self::run_with),
    /// or until the step API ([`check`](Self::check), [`approach`](Self::approach),
    /// [`tracking_step`](Self::tracking_step)) is driven by hand.
    pub fn new(
        plant: P,
        estimator: E,
        controller: C,
        reference: R,
        settings: LoopSettings,
    ) -> Self {
        let preview_steps = controller.preview_steps().min(MAX_PREVIEW_STEPS);
        Self {
            plant,
            estimator,
            controller,
            reference,
            settings,
            preview_steps,
            preview: [0.0; MAX_PREVIEW_STEPS],
        }
    }

    /// The plant, e.g. to read a simulation's state after a run.
    pub fn plant(&self) -> &P {
        &self.plant
    }

    /// The plant, mutably.
    pub fn plant_mut(&mut self) -> &mut P {
        &mut self.plant
    }

    /// The estimator.
    pub fn estimator(&self) -> &E {
        &self.estimator
    }

    /// The controller.
    pub fn controller(&self) -> &C {
        &self.controller
    }

    /// The estimator, mutably (e.g. to reset it after an interruption).
    pub fn estimator_mut(&mut self) -> &mut E {
        &mut self.estimator
    }

    /// The controller, mutably (e.g. to reset its integrator after a force-limit back-off).
    pub fn controller_mut(&mut self) -> &mut C {
        &mut self.controller
    }

    /// Gives the parts back.
    pub fn into_parts(self) -> (P, E, C, R) {
        (self.plant, self.estimator, self.controller, self.reference)
    }

    /// Runs the approach and the tracking, handing every tracking record to `sink`, and
    /// stops the plant at the end and on every error. Allocation-free (the records go to
    /// `sink`, not to a buffer), so a real-time host can record without a heap.
    pub fn run_with(&mut self, sink: impl FnMut(&StepRecord)) -> Result<RunSummary, LoopError> {
        self.run_periods(
            |lp, time_s, period_s, sample| lp.tracking_step(time_s, period_s, sample),
            |lp, record| lp.actuate(record.time_s, record.velocity_command_mm_s),
            sink,
        )
    }

    /// A whole run whose tracking periods the caller shapes: [`check`](Self::check), the
    /// [`approach`](Self::approach), then each period a sample, `decide` (which returns the
    /// period's record), `sink` (which receives it) and `command` (which carries it out);
    /// the plant is stopped at the end and on every error. [`run_with`](Self::run_with) is
    /// this with [`tracking_step`](Self::tracking_step) and [`actuate`](Self::actuate); split
    /// mode decides with [`estimate`](Self::estimate) and commands by sending the target and
    /// k̂ to the device.
    pub fn run_periods(
        &mut self,
        decide: impl FnMut(&mut Self, f64, f64, &Sample) -> StepRecord,
        command: impl FnMut(&mut Self, &StepRecord) -> Result<(), LoopError>,
        sink: impl FnMut(&StepRecord),
    ) -> Result<RunSummary, LoopError> {
        self.run_periods_with_approach(decide, command, sink, |_| {})
    }

    /// [`run_periods`](Self::run_periods), handing `approach_sink` the record of every
    /// approach period ([`StepRecord::of_approach`]) as it happens: with the tracking
    /// records, every sample the estimator saw, so that a recording can be replayed through
    /// the estimator and give its k̂ again, bit for bit.
    pub fn run_periods_with_approach(
        &mut self,
        mut decide: impl FnMut(&mut Self, f64, f64, &Sample) -> StepRecord,
        mut command: impl FnMut(&mut Self, &StepRecord) -> Result<(), LoopError>,
        mut sink: impl FnMut(&StepRecord),
        mut approach_sink: impl FnMut(&StepRecord),
    ) -> Result<RunSummary, LoopError> {
        let result = (|| {
            let period_s = self.check()?;
            let start = self.read(0.0)?;
            let mut sample = self.approach_recorded(start, &mut approach_sink)?;
            let contact_time_s = sample.time_s;
            let steps = libm::round(self.settings.duration_s / period_s) as usize;
            for step in 0..steps {
                let time_s = step as f64 * period_s;
                if step > 0 {
                    sample = self.read(time_s)?;
                }
                let record = decide(self, time_s, period_s, &sample);
                // A broken estimate is the estimator's fault: the run stops here, before the
                // record (and anything downstream) takes it as a stiffness.
                LoopError::check_estimate(time_s, record.stiffness_estimate_n_per_mm)?;
                sink(&record);
                command(self, &record)?;
            }
            Ok(RunSummary {
                steps,
                approach_s: contact_time_s - start.time_s,
                contact_time_s,
            })
        })();
        let stopped = self.plant.stop();
        match (result, stopped) {
            (Err(e), _) => Err(e),
            (Ok(_), Err(error)) => Err(LoopError::Plant {
                time_s: self.settings.duration_s,
                error,
            }),
            (Ok(summary), Ok(())) => Ok(summary),
        }
    }

    /// Runs and collects the records into a [`Trace`].
    #[cfg(feature = "alloc")]
    pub fn run(&mut self) -> Result<Trace, LoopError> {
        let period_s = self.plant.period_s();
        let capacity = libm::ceil(self.settings.duration_s / period_s).max(0.0) as usize;
        let mut records = alloc::vec::Vec::with_capacity(capacity.min(10_000_000));
        let mut approach = alloc::vec::Vec::new();
        let summary = self.run_periods_with_approach(
            |lp, time_s, period_s, sample| lp.tracking_step(time_s, period_s, sample),
            |lp, record| lp.actuate(record.time_s, record.velocity_command_mm_s),
            |r| records.push(*r),
            |r| approach.push(*r),
        )?;
        Ok(Trace {
            period_s,
            records,
            summary,
            approach,
        })
    }

    /// Checks the settings and that the estimator and controller were built for the
    /// plant's period ([`LoopError::PeriodMismatch`] otherwise), and returns that period.
    /// The first step of every run; [`run_with`](Self::run_with) calls it.
    pub fn check(&self) -> Result<f64, LoopError> {
        self.settings.validate()?;
        let plant_period_s = self.plant.period_s();
        if !(plant_period_s.is_finite() && plant_period_s > 0.0) {
            return Err(LoopError::InvalidSettings(
                "plant period must be finite and > 0",
            ));
        }
        if libm::round(self.settings.duration_s / plant_period_s) > MAX_RUN_STEPS {
            return Err(LoopError::InvalidSettings(
                "duration_s must be at most 1e7 plant periods",
            ));
        }
        if let Some(a) = self.settings.approach {
            if a.timeout_s / plant_period_s > MAX_RUN_STEPS {
                return Err(LoopError::InvalidSettings(
                    "approach.timeout_s must be at most 1e7 plant periods",
                ));
            }
        }
        let parts = [
            ("estimator", self.estimator.period_s()),
            ("controller", self.controller.period_s()),
        ];
        for (part, period) in parts {
            if let Some(part_period_s) = period {
                let tolerance = 1e-9 * plant_period_s.max(part_period_s.abs());
                let matches = (part_period_s - plant_period_s).abs() <= tolerance;
                if !matches {
                    return Err(LoopError::PeriodMismatch {
                        part,
                        part_period_s,
                        plant_period_s,
                    });
                }
            }
        }
        Ok(plant_period_s)
    }

    /// Reads a sample from the plant; a plant error or a non-finite value is an error
    /// stamped with `time_s` (the plant is not stopped here: the caller's error path does it).
    pub fn read(&mut self, time_s: f64) -> Result<Sample, LoopError> {
        let sample = self
            .plant
            .read()
            .map_err(|error| LoopError::Plant { time_s, error })?;
        if let Some((quantity, value)) = sample.first_non_finite() {
            return Err(LoopError::InvalidSample {
                time_s,
                quantity,
                value,
            });
        }
        Ok(sample)
    }

    /// Commands `velocity_mm_s` for the next period; errors are stamped with `time_s`.
    pub fn actuate(&mut self, time_s: f64, velocity_mm_s: f64) -> Result<(), LoopError> {
        self.plant
            .actuate(velocity_mm_s)
            .map_err(|error| LoopError::Plant { time_s, error })
    }

    /// One period of the approach: the estimator sees the sample (so it has data at
    /// contact), the controller does not. Returns the closing velocity to command, or `None`
    /// once the contact force is reached. `approach` carries the phase's state from one
    /// period to the next.
    pub fn approach_step(
        &mut self,
        approach: &mut Approach,
        sample: &Sample,
    ) -> Result<Option<f64>, LoopError> {
        Ok(self
            .approach_period(approach, sample)?
            .map(|record| record.velocity_command_mm_s))
    }

    /// [`approach_step`](Self::approach_step), returning the period's record
    /// ([`StepRecord::of_approach`]) instead of only the velocity, or `None` at contact.
    pub fn approach_period(
        &mut self,
        approach: &mut Approach,
        sample: &Sample,
    ) -> Result<Option<StepRecord>, LoopError> {
        if sample.force_n >= approach.settings.contact_force_n {
            return Ok(None);
        }
        let stiffness_n_per_mm = self.estimator.update(sample);
        // Nothing acts on k̂ before contact, but a part that returns a broken one is broken.
        LoopError::check_estimate(sample.time_s - approach.start_time_s, stiffness_n_per_mm)?;
        approach.max_force_n = approach.max_force_n.max(sample.force_n);
        if sample.time_s - approach.start_time_s >= approach.settings.timeout_s {
            return Err(LoopError::ContactNotReached {
                timeout_s: approach.settings.timeout_s,
                force_n: approach.max_force_n,
            });
        }
        Ok(Some(StepRecord::of_approach(
            sample.time_s - approach.start_time_s,
            sample,
            stiffness_n_per_mm,
            approach.settings.contact_force_n,
            approach.settings.velocity_mm_s,
        )))
    }

    /// The estimator half of a tracking period, `time_s` after contact: the reference's
    /// target (and the preview the controller wants, kept in the loop: [`preview`](Self::preview))
    /// and the estimator's k̂. Split mode sends these two to the device, whose controller
    /// closes the loop.
    pub fn estimate(&mut self, time_s: f64, period_s: f64, sample: &Sample) -> Estimate {
        let preview_steps = self.preview_steps;
        let target_force_n = self.reference.target_force_n(time_s, sample);
        self.reference
            .preview_n(time_s, period_s, sample, &mut self.preview[..preview_steps]);
        let stiffness_n_per_mm = self.estimator.update(sample);
        Estimate {
            target_force_n,
            stiffness_n_per_mm,
            preview_steps,
        }
    }

    /// One whole tracking period, `time_s` after contact, without actuating: the
    /// [`estimate`](Self::estimate), then the controller's velocity command. The record holds
    /// everything the period decided; the caller actuates `record.velocity_command_mm_s`.
    pub fn tracking_step(&mut self, time_s: f64, period_s: f64, sample: &Sample) -> StepRecord {
        let estimate = self.estimate(time_s, period_s, sample);
        let velocity_mm_s = self.control(sample, &estimate);
        StepRecord::of_period(time_s, sample, &estimate, velocity_mm_s)
    }

    /// The controller half of a tracking period: the velocity command for `sample` given an
    /// [`Estimate`] (the target, k̂ and how much of the loop's preview holds), made here or
    /// received from elsewhere (then with [`set_preview`](Self::set_preview)). Split mode runs
    /// it on the device with the host's estimate.
    pub fn control(&mut self, sample: &Sample, estimate: &Estimate) -> f64 {
        let steps = estimate.preview_steps.min(self.preview_steps);
        let target = Target {
            force_n: estimate.target_force_n,
            preview_n: &self.preview[..steps],
        };
        self.controller
            .update(sample, &target, estimate.stiffness_n_per_mm)
    }

    /// The controller's preview length (capped at [`MAX_PREVIEW_STEPS`]), as
    /// [`estimate`](Self::estimate) fills it.
    pub fn preview_steps(&self) -> usize {
        self.preview_steps
    }

    /// The preview of the newest [`estimate`](Self::estimate): the targets 1 to
    /// [`preview_steps`](Self::preview_steps) periods ahead, in newtons.
    pub fn preview(&self) -> &[f64] {
        &self.preview[..self.preview_steps]
    }

    /// Sets the preview from targets received from elsewhere (`targets[i]` is i + 1
    /// periods ahead), for a [`control`](Self::control) with an estimate made elsewhere:
    /// past the end of `targets` (at most [`MAX_PREVIEW_STEPS`] are used) the last one holds;
    /// none at all holds 0.
    ///
    /// ```
    /// # use adaptigrip_core::*;
    /// # struct P; impl Plant for P { fn period_s(&self) -> f64 { 0.01 } fn read(&mut self) -> Result<Sample, PlantError> { Ok(Sample::new(0.0, 0.0, 0.0)) } fn actuate(&mut self, _: f64) -> Result<(), PlantError> { Ok(()) } }
    /// # struct E; impl StiffnessEstimator for E { fn update(&mut self, _: &Sample) -> f64 { 1.0 } fn reset(&mut self) {} }
    /// # struct C; impl Controller for C { fn update(&mut self, _: &Sample, t: &Target, _: f64) -> f64 { t.preview_n.iter().sum() } fn reset(&mut self) {} fn preview_steps(&self) -> usize { 3 } }
    /// let mut lp = ClosedLoop::new(P, E, C, Step { before_n: 1.0, after_n: 1.0, at_s: 0.0 }, LoopSettings::default());
    /// lp.set_preview(&[2.0, 3.0]);
    /// assert_eq!(lp.preview(), &[2.0, 3.0, 3.0]);
    /// let estimate = Estimate { target_force_n: 2.0, stiffness_n_per_mm: 1.0, preview_steps: 3 };
    /// assert_eq!(lp.control(&Sample::new(0.0, 0.0, 0.0), &estimate), 8.0);
    /// ```
    pub fn set_preview(&mut self, targets: &[f64]) {
        let last = targets.last().copied().unwrap_or(0.0);
        for (i, slot) in self.preview.iter_mut().enumerate() {
            *slot = targets.get(i).copied().unwrap_or(last);
        }
    }

    /// Puts other parts in the loop (a device whose host sent a new design), and returns the
    /// old ones: the preview follows the new controller's. The plant, reference and settings
    /// stay.
    ///
    /// ```
    /// # use adaptigrip_core::*;
    /// # struct P; impl Plant for P { fn period_s(&self) -> f64 { 0.01 } fn read(&mut self) -> Result<Sample, PlantError> { Ok(Sample::new(0.0, 0.0, 0.0)) } fn actuate(&mut self, _: f64) -> Result<(), PlantError> { Ok(()) } }
    /// # struct E; impl StiffnessEstimator for E { fn update(&mut self, _: &Sample) -> f64 { 1.0 } fn reset(&mut self) {} }
    /// # struct C(usize); impl Controller for C { fn update(&mut self, _: &Sample, _: &Target, _: f64) -> f64 { 0.0 } fn reset(&mut self) {} fn preview_steps(&self) -> usize { self.0 } }
    /// let mut lp = ClosedLoop::new(P, E, C(0), Step { before_n: 1.0, after_n: 1.0, at_s: 0.0 }, LoopSettings::default());
    /// lp.replace_parts(E, C(4));
    /// assert_eq!(lp.preview_steps(), 4);
    /// ```
    pub fn replace_parts(&mut self, estimator: E, controller: C) -> (E, C) {
        self.preview_steps = controller.preview_steps().min(MAX_PREVIEW_STEPS);
        (
            core::mem::replace(&mut self.estimator, estimator),
            core::mem::replace(&mut self.controller, controller),
        )
    }

    /// Prepares a new run with the same parts: a new reference and settings, estimator and
    /// controller reset. A device that runs one combination for many grasps (onboard mode)
    /// keeps one loop and restarts it per grasp.
    pub fn restart(&mut self, reference: R, settings: LoopSettings) {
        self.reference = reference;
        self.settings = settings;
        self.estimator.reset();
        self.controller.reset();
        self.preview_steps = self.controller.preview_steps().min(MAX_PREVIEW_STEPS);
    }

    /// The approach phase over the plant, from the first sample to contact: returns the
    /// contact sample. Used by [`run_with`](Self::run_with) and by loops that track
    /// differently (split mode).
    pub fn approach(&mut self, first: Sample) -> Result<Sample, LoopError> {
        self.approach_recorded(first, &mut |_| {})
    }

    /// [`approach`](Self::approach), handing `sink` each approach period's record.
    fn approach_recorded(
        &mut self,
        first: Sample,
        sink: &mut impl FnMut(&StepRecord),
    ) -> Result<Sample, LoopError> {
        let mut sample = first;
        if let Some(settings) = self.settings.approach {
            let mut approach = Approach::new(settings, &first);
            while let Some(record) = self.approach_period(&mut approach, &sample)? {
                sink(&record);
                let elapsed_s = record.time_s;
                self.actuate(elapsed_s, record.velocity_command_mm_s)?;
                sample = self.read(elapsed_s)?;
            }
        }
        Ok(sample)
    }

    /// The loop's settings.
    pub fn settings(&self) -> &LoopSettings {
        &self.settings
    }
}

/// The state of an approach in progress (see [`ClosedLoop::approach_step`]).
///
/// ```
/// use adaptigrip_core::{Approach, ApproachSettings, Sample};
/// let a = Approach::new(ApproachSettings::default(), &Sample::new(0.0, 0.0, 0.0));
/// assert_eq!(a.max_force_n(), 0.0);
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Approach {
    settings: ApproachSettings,
    start_time_s: f64,
    max_force_n: f64,
}

impl Approach {
    /// An approach under `settings` that starts at `first`.
    pub fn new(settings: ApproachSettings, first: &Sample) -> Self {
        Self {
            settings,
            start_time_s: first.time_s,
            max_force_n: first.force_n,
        }
    }

    /// The largest force seen so far, in newtons.
    pub fn max_force_n(&self) -> f64 {
        self.max_force_n
    }
}

/// The estimator half of a tracking period (see [`ClosedLoop::estimate`]).
///
/// ```
/// let e = adaptigrip_core::Estimate { target_force_n: 2.0, stiffness_n_per_mm: 0.5, preview_steps: 0 };
/// assert_eq!(e.target_force_n, 2.0);
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Estimate {
    /// The reference's target F_d, in newtons.
    pub target_force_n: f64,
    /// The estimator's k̂, in N/mm.
    pub stiffness_n_per_mm: f64,
    /// How many entries of the preview buffer the reference filled.
    pub preview_steps: usize,
}
