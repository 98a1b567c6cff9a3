//! The stiffness-scaled PI controller.

use crate::{ControllerError, SettingError};
use adaptigrip_core::{Controller, Sample, Target};

/// P = K_P T of the noise-optimal PI (`pi:h2`): the gains that minimise the steady-state
/// variance of the true force under white noise on the measured force (the H2 norm from
/// measurement noise to force) at η = k̂/k = 1, subject to a spectral radius <= 0.85 for
/// every constant η in [0.5, 2.5], with no measurement delay
/// (`adaptigrip_stability::H2Design::DEFAULT`, solved by
/// `adaptigrip_stability::h2_gains`; a test checks that these constants are its answer).
///
/// The interval [0.5, 2.5] holds the paper's admissible range (0.634, 2.366) and the LSTM's
/// underestimates on the benchmark objects (its 1st percentile of η is 0.51); a radius of
/// 0.85 per 10 ms period keeps the slowest mode's time constant under 62 ms anywhere in it.
/// The result passes about half the sensor noise the paper's gains do (noise gain 0.85
/// against 1.53, std of the true force per std of the noise) and is slower: spectral radius
/// 0.83 at η = 1 against 0.5. The design's trade-off is in `H2Design::DEFAULT`.
pub const H2_P: f64 = 0.693_750_000_000_000_1;

/// I = K_I T of the noise-optimal PI (`pi:h2`); see [`H2_P`].
pub const H2_I: f64 = 0.109_191_284_179_687_5;

/// Settings of [`StiffnessScaledPi`]; `validate` is called by [`StiffnessScaledPi::new`].
///
/// ```
/// let s = adaptigrip_controllers::PiSettings::for_period(0.01);
/// assert_eq!(s.proportional_gain_per_s, 100.0); // K_P = 1/T
/// assert_eq!(s.integral_gain_per_s, 50.0);      // K_I = 1/(2T)
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PiSettings {
    /// Control period T, in seconds.
    pub period_s: f64,
    /// K_P, in 1/s (default 1/T: P = K_P T = 1, the centre of the stable region).
    pub proportional_gain_per_s: f64,
    /// K_I, in 1/s (default 1/(2T): I = K_I T = 0.5, where ||A|| is smallest).
    pub integral_gain_per_s: f64,
    /// Velocity command limit, in mm/s (the actuator's v_max).
    pub max_velocity_mm_s: f64,
    /// Feed-forward of the planned target, `lead_s` ahead (`None`: the paper's law, no
    /// feed-forward). See [`StiffnessScaledPi`].
    pub feedforward_lead_s: Option<f64>,
}

impl Default for PiSettings {
    fn default() -> Self {
        Self::for_period(0.01)
    }
}

impl PiSettings {
    /// The paper's gains K_P = 1/T, K_I = 1/(2T) for period `period_s`, limited to 100 mm/s.
    pub fn for_period(period_s: f64) -> Self {
        Self {
            period_s,
            proportional_gain_per_s: 1.0 / period_s,
            integral_gain_per_s: 0.5 / period_s,
            max_velocity_mm_s: 100.0,
            feedforward_lead_s: None,
        }
    }

    /// The noise-optimal gains of controller `pi:h2` for period `period_s`, limited to
    /// 100 mm/s: K_P = [`H2_P`]/T, K_I = [`H2_I`]/T.
    ///
    /// ```
    /// let s = adaptigrip_controllers::PiSettings::h2_for_period(0.01);
    /// assert!((s.proportional_gain_per_s - 69.375).abs() < 1e-3);
    /// ```
    pub fn h2_for_period(period_s: f64) -> Self {
        Self {
            proportional_gain_per_s: H2_P / period_s,
            integral_gain_per_s: H2_I / period_s,
            ..Self::for_period(period_s)
        }
    }

    /// Checks every field; the error names the one that is wrong.
    ///
    /// ```
    /// let s = adaptigrip_controllers::PiSettings { max_velocity_mm_s: -1.0, ..Default::default() };
    /// assert!(s.validate().unwrap_err().to_string().contains("max_velocity_mm_s"));
    /// ```
    pub fn validate(&self) -> Result<(), ControllerError> {
        SettingError::require_positive("period_s", self.period_s)?;
        SettingError::require_positive("proportional_gain_per_s", self.proportional_gain_per_s)?;
        SettingError::require_non_negative("integral_gain_per_s", self.integral_gain_per_s)?;
        SettingError::require_positive("max_velocity_mm_s", self.max_velocity_mm_s)?;
        if let Some(lead_s) = self.feedforward_lead_s {
            SettingError::require_non_negative("feedforward_lead_s", lead_s)?;
        }
        Ok(())
    }
}

/// The paper's force controller (section 4, eq. control law):
///
/// v_d(t+T) = (K_P e(t) + K_I sum_{q<=t} e(q)) / k̂(t),   e = F_d - F.
///
/// Inputs: the measured force F (N), the target F_d (N), the stiffness estimate k̂ (N/mm).
/// Output: the velocity command v_d (mm/s), limited to ±`max_velocity_mm_s`.
///
/// Dividing the gains by k̂ makes the loop's error dynamics depend only on η = k̂/k; with the
/// default gains they contract for every η(t) in (0.634, 2.366).
///
/// With `feedforward_lead_s = Some(L)` the command also carries the planned target's change,
/// read L ahead in the preview: v_ff = (F_d(t + L + T) − F_d(t + L)) / (k̂ T). On a rig whose
/// reading is L late (the sensor's delay and filter and the drive's lag, summed), the true
/// force then runs L ahead of the plan, so the *reading* follows the plan instead of
/// trailing every ramp by L; the PI corrects what is left. The feed-forward is outside the
/// feedback loop, so it changes no stability interval. The preview the controller asks for
/// is ⌈L/T⌉ + 2 periods (at most the loop's 64).
///
/// Anti-windup by conditional integration: while the command is saturated, an error that
/// would push it further into saturation is not accumulated. Robustness: a non-finite force
/// or target leaves the state untouched and commands 0 mm/s (hold position); a non-finite
/// or non-positive k̂ is replaced by the last valid one (or 1 N/mm before any).
///
/// ```
/// use adaptigrip_core::{Controller, Sample, Target};
/// use adaptigrip_controllers::{PiSettings, StiffnessScaledPi};
/// let mut pi = StiffnessScaledPi::new(PiSettings::for_period(0.01)).unwrap();
/// // e = 0.1 N, k̂ = 2 N/mm: (100 * 0.1 + 50 * 0.1) / 2 = 7.5 mm/s
/// let v = pi.update(&Sample::new(0.0, 0.9, 0.0), &Target::now(1.0), 2.0);
/// assert!((v - 7.5).abs() < 1e-12);
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StiffnessScaledPi {
    settings: PiSettings,
    error_sum_n: f64,
    last_stiffness_n_per_mm: f64,
}

impl StiffnessScaledPi {
    /// A controller with validated settings and an empty integrator.
    pub fn new(settings: PiSettings) -> Result<Self, ControllerError> {
        settings.validate()?;
        Ok(Self {
            settings,
            error_sum_n: 0.0,
            last_stiffness_n_per_mm: 1.0,
        })
    }

    /// The settings in use.
    pub fn settings(&self) -> &PiSettings {
        &self.settings
    }

    /// The accumulated error sum e, in N (the integrator state s of the paper).
    pub fn error_sum_n(&self) -> f64 {
        self.error_sum_n
    }

    /// The planned force rate `feedforward_lead_s` ahead, in N/s (0 without feed-forward or
    /// with a non-finite preview): the change of F_d over the period starting L ahead,
    /// linearly interpolated between preview steps.
    fn feedforward_n_per_s(&self, target: &Target<'_>) -> f64 {
        let Some(lead_s) = self.settings.feedforward_lead_s else {
            return 0.0;
        };
        let period_s = self.settings.period_s;
        let steps = lead_s / period_s;
        let rate = (target.force_at_step(steps + 1.0) - target.force_at_step(steps)) / period_s;
        if rate.is_finite() {
            rate
        } else {
            0.0
        }
    }
}

impl Controller for StiffnessScaledPi {
    fn update(&mut self, sample: &Sample, target: &Target<'_>, stiffness_n_per_mm: f64) -> f64 {
        let error_n = target.force_n - sample.force_n;
        if !error_n.is_finite() {
            return 0.0;
        }
        if stiffness_n_per_mm.is_finite() && stiffness_n_per_mm > 0.0 {
            self.last_stiffness_n_per_mm = stiffness_n_per_mm;
        }
        let k = self.last_stiffness_n_per_mm;
        let s = &self.settings;
        let sum_with = self.error_sum_n + error_n;
        let feedforward_n_per_s = self.feedforward_n_per_s(target);
        let unsaturated = (s.proportional_gain_per_s * error_n
            + s.integral_gain_per_s * sum_with
            + feedforward_n_per_s)
            / k;
        let limit = s.max_velocity_mm_s;
        if unsaturated.abs() <= limit {
            self.error_sum_n = sum_with;
            return unsaturated;
        }
        // Saturated: integrate only an error that pulls the command back toward the limits.
        if error_n.signum() != unsaturated.signum() {
            self.error_sum_n = sum_with;
        }
        let command = (s.proportional_gain_per_s * error_n
            + s.integral_gain_per_s * self.error_sum_n
            + feedforward_n_per_s)
            / k;
        if command.is_finite() {
            command.clamp(-limit, limit)
        } else {
            0.0
        }
    }

    fn period_s(&self) -> Option<f64> {
        Some(self.settings.period_s)
    }

    fn preview_steps(&self) -> usize {
        match self.settings.feedforward_lead_s {
            Some(lead_s) => (libm::ceil(lead_s / self.settings.period_s) as usize)
                .saturating_add(2)
                .min(adaptigrip_core::MAX_PREVIEW_STEPS),
            None => 0,
        }
    }

    fn reset(&mut self) {
        self.error_sum_n = 0.0;
        self.last_stiffness_n_per_mm = 1.0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pi() -> StiffnessScaledPi {
        StiffnessScaledPi::new(PiSettings::for_period(0.01)).unwrap()
    }

    #[test]
    fn integrates_error() {
        let mut c = pi();
        let s = Sample::new(0.0, 0.0, 0.0);
        let v1 = c.update(&s, &Target::now(0.1), 1.0);
        let v2 = c.update(&s, &Target::now(0.1), 1.0);
        assert!((v1 - 15.0).abs() < 1e-12);
        assert!((v2 - 20.0).abs() < 1e-12);
    }

    #[test]
    fn saturates_and_does_not_wind_up() {
        let mut c = pi();
        let s = Sample::new(0.0, 0.0, 0.0);
        for _ in 0..1000 {
            let v = c.update(&s, &Target::now(10.0), 0.1);
            assert_eq!(v, 100.0);
        }
        assert_eq!(c.error_sum_n(), 0.0);
    }

    #[test]
    fn nan_force_commands_zero_and_keeps_state() {
        let mut c = pi();
        c.update(&Sample::new(0.0, 0.9, 0.0), &Target::now(1.0), 1.0);
        let sum = c.error_sum_n();
        assert_eq!(
            c.update(&Sample::new(0.0, f64::NAN, 0.0), &Target::now(1.0), 1.0),
            0.0
        );
        assert_eq!(c.error_sum_n(), sum);
    }

    #[test]
    fn bad_stiffness_uses_last_valid() {
        let mut c = pi();
        let s = Sample::new(0.0, 0.9, 0.0);
        c.update(&s, &Target::now(1.0), 2.0);
        c.reset();
        c.update(&s, &Target::now(1.0), 2.0);
        let v = c.update(&s, &Target::now(1.0), f64::NAN);
        // e = 0.1, sum = 0.2, k = 2 -> (10 + 10) / 2
        assert!((v - 10.0).abs() < 1e-12);
    }
}
