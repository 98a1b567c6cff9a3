//! The finger's inner velocity loop, as the firmware closes it: a velocity estimate from
//! encoder differences, and feed-forward plus PI on it to the motor's duty, once per tick.
//!
//! This one piece of code runs in two places: inside the `no_std` firmware, every tick of
//! its 1 kHz loop, and inside the simulated plant (`adaptigrip-plants`), where it drives the
//! motor model, so that a simulated bench closes the loop the device closes. It computes in
//! `f32`, as the device does, so both give the same duty on the same readings.

/// The velocity loop's gains and filter.
///
/// ```
/// use adaptigrip_core::velocity_loop::VelocityLoopSettings;
/// let s = VelocityLoopSettings::default();
/// assert_eq!(s.duty_per_mm_s, 1.0 / 125.0); // a 125 mm/s motor
/// assert!((s.motor_speed_mm_s() - 125.0).abs() < 1e-3);
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct VelocityLoopSettings {
    /// Feed-forward: duty per mm/s of setpoint (1 / the motor's no-load speed at full duty).
    pub duty_per_mm_s: f32,
    /// Proportional gain: duty per mm/s of velocity error.
    pub kp_duty_per_mm_s: f32,
    /// Integral gain: duty per mm of accumulated velocity error (the position the finger is
    /// behind the integrated setpoint).
    pub ki_duty_per_mm: f32,
    /// Bound of the accumulated error, in mm (anti-windup).
    pub integral_limit_mm: f32,
    /// Share of each new encoder difference taken into the velocity estimate (1: none
    /// filtered; 0.5 at 1 kHz is a time constant of about 1.4 ms).
    pub filter_gain: f32,
}

impl Default for VelocityLoopSettings {
    /// The firmware's loop for a 125 mm/s motor with a 5 ms time constant.
    fn default() -> Self {
        Self {
            duty_per_mm_s: 1.0 / 125.0,
            kp_duty_per_mm_s: 0.004,
            ki_duty_per_mm: 0.2,
            integral_limit_mm: 5.0,
            filter_gain: 0.5,
        }
    }
}

impl VelocityLoopSettings {
    /// The motor's no-load speed at full duty the feed-forward assumes, in mm/s.
    pub fn motor_speed_mm_s(&self) -> f32 {
        1.0 / self.duty_per_mm_s
    }
}

/// The loop's state: the velocity estimate and the accumulated error.
///
/// Each tick, [`observe`](Self::observe) takes the encoder reading and
/// [`duty`](Self::duty) gives the motor's duty toward a setpoint.
///
/// ```
/// use adaptigrip_core::velocity_loop::{VelocityLoop, VelocityLoopSettings};
/// let mut velocity_loop = VelocityLoop::new(VelocityLoopSettings::default());
/// velocity_loop.observe(0.0, 0.001);
/// velocity_loop.observe(0.01, 0.001); // 10 mm/s between the two readings
/// assert!((velocity_loop.raw_velocity_mm_s() - 10.0).abs() < 1e-3);
/// assert!((velocity_loop.velocity_mm_s() - 5.0).abs() < 1e-3); // half of it, filtered
/// // At the estimate, the duty is the feed-forward plus the integral's first step.
/// let duty = velocity_loop.duty(5.0, 0.001);
/// assert!((duty - 5.0 / 125.0).abs() < 1e-6);
/// ```
#[derive(Clone, Debug, PartialEq)]
pub struct VelocityLoop {
    settings: VelocityLoopSettings,
    ticks: u64,
    /// The newest finite position reading, and the tick it was read at.
    previous_position_mm: Option<(f32, u64)>,
    raw_velocity_mm_s: f32,
    velocity_mm_s: f32,
    error_sum_mm: f32,
}

impl VelocityLoop {
    /// A loop at rest, with no reading yet.
    pub fn new(settings: VelocityLoopSettings) -> Self {
        Self {
            settings,
            ticks: 0,
            previous_position_mm: None,
            raw_velocity_mm_s: 0.0,
            velocity_mm_s: 0.0,
            error_sum_mm: 0.0,
        }
    }

    /// The settings.
    pub fn settings(&self) -> &VelocityLoopSettings {
        &self.settings
    }

    /// Back to rest, with no reading.
    pub fn reset(&mut self) {
        *self = Self::new(self.settings);
    }

    /// Takes one tick's encoder reading, in mm (a non-finite one is skipped: the next finite
    /// reading's difference spans the ticks since the last finite one, not one tick, so a
    /// gap's travel does not read as a speed).
    pub fn observe(&mut self, position_mm: f32, dt_s: f32) {
        let finite = position_mm.is_finite();
        if let (Some((previous_mm, at)), true) = (self.previous_position_mm, finite) {
            let ticks = self.ticks.wrapping_add(1).saturating_sub(at).max(1) as f32;
            let raw = (position_mm - previous_mm) / (dt_s * ticks);
            self.raw_velocity_mm_s = raw;
            self.velocity_mm_s += (raw - self.velocity_mm_s) * self.settings.filter_gain;
        }
        if finite {
            self.previous_position_mm = Some((position_mm, self.ticks.wrapping_add(1)));
        }
        self.ticks = self.ticks.wrapping_add(1);
    }

    /// The duty toward `setpoint_mm_s` over a tick of `dt_s`: feed-forward and PI on the
    /// velocity estimate (not clamped: the caller bounds it to the drive's range).
    pub fn duty(&mut self, setpoint_mm_s: f32, dt_s: f32) -> f32 {
        let s = &self.settings;
        let error = setpoint_mm_s - self.velocity_mm_s;
        self.error_sum_mm =
            (self.error_sum_mm + error * dt_s).clamp(-s.integral_limit_mm, s.integral_limit_mm);
        setpoint_mm_s * s.duty_per_mm_s
            + s.kp_duty_per_mm_s * error
            + s.ki_duty_per_mm * self.error_sum_mm
    }

    /// Clears the accumulated error (a tick that drives no velocity setpoint: a stop, a
    /// brake, a back-off at full duty).
    pub fn reset_integrator(&mut self) {
        self.error_sum_mm = 0.0;
    }

    /// The filtered velocity estimate, in mm/s.
    pub fn velocity_mm_s(&self) -> f32 {
        self.velocity_mm_s
    }

    /// The newest encoder difference, in mm/s (unfiltered).
    pub fn raw_velocity_mm_s(&self) -> f32 {
        self.raw_velocity_mm_s
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn a_gap_in_the_readings_is_not_read_as_a_speed() {
        let mut l = VelocityLoop::new(VelocityLoopSettings::default());
        l.observe(0.0, 0.001);
        l.observe(f32::NAN, 0.001);
        l.observe(f32::NAN, 0.001);
        l.observe(0.03, 0.001); // 0.03 mm over three ticks
        assert!((l.raw_velocity_mm_s() - 10.0).abs() < 1e-4);
    }

    proptest! {
        /// The accumulated error stays within its bound, and the duty is finite, on any
        /// finite readings and setpoints.
        #[test]
        fn the_integral_stays_bounded(
            steps in proptest::collection::vec((-100.0f32..100.0, -200.0f32..200.0), 1..300)
        ) {
            let mut l = VelocityLoop::new(VelocityLoopSettings::default());
            for (position_mm, setpoint_mm_s) in steps {
                l.observe(position_mm, 0.001);
                let duty = l.duty(setpoint_mm_s, 0.001);
                prop_assert!(duty.is_finite());
                prop_assert!(l.error_sum_mm.abs() <= l.settings.integral_limit_mm);
            }
        }
    }
}
