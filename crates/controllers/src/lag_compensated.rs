//! Any controller, told the force as it is now rather than as the late sensor reads it.

use crate::{ControllerError, SettingError};
use adaptigrip_core::lag::LagLine;
use adaptigrip_core::{Controller, Sample, Target, MAX_PREVIEW_STEPS};

/// The lag [`LagCompensated`] compensates: the sensor's (what the reading trails the force
/// by) and how far ahead the plan is read (the whole loop's lag, drive included).
///
/// ```
/// let lag = adaptigrip_controllers::CompensatedLag {
///     period_s: 0.01, force_delay_s: 0.015, force_bandwidth_hz: 20.0, lead_s: 0.028,
/// };
/// assert!(lag.validate().is_ok());
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CompensatedLag {
    /// Control period T, in seconds.
    pub period_s: f64,
    /// How late the force reading is, in seconds.
    pub force_delay_s: f64,
    /// The sensor's low-pass corner, in Hz (0: none).
    pub force_bandwidth_hz: f64,
    /// How far ahead the plan is handed to the inner controller, in seconds.
    pub lead_s: f64,
}

impl CompensatedLag {
    /// Checks every field; the error names the wrong one.
    pub fn validate(&self) -> Result<(), ControllerError> {
        SettingError::require_positive("period_s", self.period_s)?;
        SettingError::require_non_negative("force_delay_s", self.force_delay_s)?;
        SettingError::require_non_negative("force_bandwidth_hz", self.force_bandwidth_hz)?;
        SettingError::require_non_negative("lead_s", self.lead_s)?;
        Ok(())
    }
}

/// A Smith predictor around any controller (`mpc:lag` is the MPC in it).
///
/// The reading is the force low-passed and late; for an object whose force is locally
/// linear in the position, F_now − F_read = k (x_now − x_read), x_read the position through
/// the same lag ([`LagLine`]). So the inner controller is handed the predicted force now,
/// F_read + k̂ (x − x_read), and the plan read `lead_s` ahead (its preview shifted and
/// interpolated): it plans the true force so that the reading, `lead_s` later, follows the
/// plan. What is left of the lag is the model's error: a wrong k̂ mispredicts by
/// (k̂ − k)(x − x_read), which is why the estimator should be aligned too (`@lag`).
///
/// ```
/// use adaptigrip_core::{Controller, Sample, Target};
/// use adaptigrip_controllers::{CompensatedLag, LagCompensated, PiSettings, StiffnessScaledPi};
/// let lag = CompensatedLag { period_s: 0.01, force_delay_s: 0.02, force_bandwidth_hz: 0.0, lead_s: 0.02 };
/// let pi = StiffnessScaledPi::new(PiSettings::for_period(0.01)).unwrap();
/// let mut c = LagCompensated::new(pi, lag).unwrap();
/// // At rest the prediction is the reading itself.
/// let v = c.update(&Sample::new(0.0, 1.0, 0.0), &Target::now(1.0), 2.0);
/// assert_eq!(v, 0.0);
/// ```
#[derive(Clone, Debug)]
pub struct LagCompensated<C> {
    inner: C,
    lag: CompensatedLag,
    positions: LagLine,
    preview: [f64; MAX_PREVIEW_STEPS],
}

impl<C: Controller> LagCompensated<C> {
    /// `inner`, compensated for `lag`; an invalid lag is refused, naming the field.
    pub fn new(inner: C, lag: CompensatedLag) -> Result<Self, ControllerError> {
        lag.validate()?;
        Ok(Self {
            inner,
            lag,
            positions: LagLine::new(lag.force_delay_s, lag.force_bandwidth_hz),
            preview: [0.0; MAX_PREVIEW_STEPS],
        })
    }

    /// The wrapped controller.
    pub fn inner(&self) -> &C {
        &self.inner
    }

    /// The wrapped controller, to change (a replay setting its state, say).
    pub fn inner_mut(&mut self) -> &mut C {
        &mut self.inner
    }

    /// How many periods the plan is read ahead.
    fn lead_periods(&self) -> f64 {
        self.lag.lead_s / self.lag.period_s
    }
}

impl<C: Controller> Controller for LagCompensated<C> {
    fn update(&mut self, sample: &Sample, target: &Target<'_>, stiffness_n_per_mm: f64) -> f64 {
        let predicted_force_n = if sample.position_mm.is_finite() && sample.time_s.is_finite() {
            let read_position_mm = self.positions.push(sample.time_s, sample.position_mm);
            let k = if stiffness_n_per_mm.is_finite() && stiffness_n_per_mm > 0.0 {
                stiffness_n_per_mm
            } else {
                0.0
            };
            sample.force_n + k * (sample.position_mm - read_position_mm)
        } else {
            sample.force_n
        };
        // The plan `lead` ahead: F_d(t + lead + i T), interpolated between preview steps
        // with one weight for all (what `Target::force_at_step` does for each, without its
        // floor per step: this runs in software f64 on the device, over the MPC's horizon).
        let lead = self.lead_periods();
        let steps = self.inner.preview_steps().min(MAX_PREVIEW_STEPS);
        let lead = if lead.is_finite() { lead.max(0.0) } else { 0.0 };
        let whole = libm::floor(lead);
        let (base, weight) = (whole as usize, lead - whole);
        let mut next = target.force_at_step_n(base + 1);
        for (i, slot) in self.preview[..steps].iter_mut().enumerate() {
            let this = next;
            next = target.force_at_step_n(base + i + 2);
            *slot = if weight == 0.0 {
                this
            } else {
                this + weight * (next - this)
            };
        }
        let shifted = Target {
            force_n: target.force_at_step(lead),
            preview_n: &self.preview[..steps],
        };
        let compensated = Sample {
            force_n: predicted_force_n,
            ..*sample
        };
        self.inner
            .update(&compensated, &shifted, stiffness_n_per_mm)
    }

    fn reset(&mut self) {
        self.inner.reset();
        self.positions.reset();
    }

    fn period_s(&self) -> Option<f64> {
        self.inner.period_s()
    }

    fn preview_steps(&self) -> usize {
        (self.inner.preview_steps() + libm::ceil(self.lead_periods()) as usize + 1)
            .min(MAX_PREVIEW_STEPS)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Keeps the plan it is handed.
    struct Recorder {
        seen: [f64; MAX_PREVIEW_STEPS],
        steps: usize,
    }

    impl Controller for Recorder {
        fn update(&mut self, _: &Sample, target: &Target<'_>, _: f64) -> f64 {
            self.seen[..target.preview_n.len()].copy_from_slice(target.preview_n);
            0.0
        }
        fn reset(&mut self) {}
        fn preview_steps(&self) -> usize {
            self.steps
        }
    }

    proptest! {
        /// The plan handed on is the target's, interpolated `lead` ahead
        /// (`Target::force_at_step`), to rounding.
        #[test]
        fn the_plan_is_read_lead_ahead(
            lead_periods in 0.0..30.0_f64,
            steps in 1..20_usize,
            plan in proptest::collection::vec(-5.0..25.0_f64, 1..64),
        ) {
            let lag = CompensatedLag { period_s: 0.01, force_delay_s: 0.0, force_bandwidth_hz: 0.0, lead_s: lead_periods * 0.01 };
            let mut c = LagCompensated::new(Recorder { seen: [0.0; MAX_PREVIEW_STEPS], steps }, lag).unwrap();
            let target = Target { force_n: 1.0, preview_n: &plan };
            c.update(&Sample::new(0.0, 1.0, 0.0), &target, 1.0);
            let lead = c.lead_periods();
            for i in 0..steps {
                let expected = target.force_at_step(lead + (i + 1) as f64);
                prop_assert!((c.inner().seen[i] - expected).abs() <= 1e-9, "{}: {} vs {}", i, c.inner().seen[i], expected);
            }
        }
    }
}
