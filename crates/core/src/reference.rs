//! Force references: what F_d(t) the loop tracks.
//!
//! Time is measured from the start of tracking (the moment contact was detected), so a
//! trapezoid always begins at its low level whatever the approach took.

use crate::Sample;

/// A target-force generator: F_d as a function of tracking time and, for planners, of the
/// latest sample.
///
/// ```
/// use adaptigrip_core::{Reference, Sample, Step};
/// let r = Step { before_n: 1.0, after_n: 3.0, at_s: 0.5 };
/// let s = Sample::new(0.0, 0.0, 0.0);
/// assert_eq!(r.target_force_n(0.4, &s), 1.0);
/// assert_eq!(r.target_force_n(0.6, &s), 3.0);
/// ```
pub trait Reference {
    /// Target force at tracking time `time_s`, in newtons.
    fn target_force_n(&self, time_s: f64, sample: &Sample) -> f64;

    /// Fills `out[i]` with the target at `time_s + (i + 1) period_s` (the MPC's preview).
    /// A planner that cannot see the future repeats what it knows now.
    ///
    /// ```
    /// use adaptigrip_core::{Reference, Sample, Step};
    /// let r = Step { before_n: 1.0, after_n: 3.0, at_s: 0.015 };
    /// let mut out = [0.0; 2];
    /// r.preview_n(0.0, 0.01, &Sample::new(0.0, 0.0, 0.0), &mut out);
    /// assert_eq!(out, [1.0, 3.0]);
    /// ```
    fn preview_n(&self, time_s: f64, period_s: f64, sample: &Sample, out: &mut [f64]) {
        for (i, f) in out.iter_mut().enumerate() {
            *f = self.target_force_n(time_s + (i + 1) as f64 * period_s, sample);
        }
    }

    /// The reference's cycle, in seconds, if it repeats (the sliding-RMSE window).
    ///
    /// ```
    /// use adaptigrip_core::{Reference, Trapezoid};
    /// assert_eq!(Trapezoid::default().cycle_s(), Some(8.0));
    /// ```
    fn cycle_s(&self) -> Option<f64> {
        None
    }
}

impl<R: Reference + ?Sized> Reference for &R {
    fn target_force_n(&self, time_s: f64, sample: &Sample) -> f64 {
        (**self).target_force_n(time_s, sample)
    }
    fn preview_n(&self, time_s: f64, period_s: f64, sample: &Sample, out: &mut [f64]) {
        (**self).preview_n(time_s, period_s, sample, out)
    }
    fn cycle_s(&self) -> Option<f64> {
        (**self).cycle_s()
    }
}

#[cfg(feature = "alloc")]
impl<R: Reference + ?Sized> Reference for alloc::boxed::Box<R> {
    fn target_force_n(&self, time_s: f64, sample: &Sample) -> f64 {
        (**self).target_force_n(time_s, sample)
    }
    fn preview_n(&self, time_s: f64, period_s: f64, sample: &Sample, out: &mut [f64]) {
        (**self).preview_n(time_s, period_s, sample, out)
    }
    fn cycle_s(&self) -> Option<f64> {
        (**self).cycle_s()
    }
}

/// The paper's periodic trapezoid: hold low, ramp up, hold high, ramp down, repeat.
///
/// One cycle starts with the rise: `rise_s`, `hold_high_s`, `fall_s`, `hold_low_s`.
/// The default is the benchmark's 1 N -> 6 N with 2 s per phase (8 s cycle).
///
/// ```
/// use adaptigrip_core::{Reference, Sample, Trapezoid};
/// let r = Trapezoid::default();
/// let s = Sample::new(0.0, 0.0, 0.0);
/// assert_eq!(r.target_force_n(0.0, &s), 1.0);
/// assert_eq!(r.target_force_n(1.0, &s), 3.5);
/// assert_eq!(r.target_force_n(3.0, &s), 6.0);
/// assert_eq!(r.target_force_n(7.0, &s), 1.0);
/// assert_eq!(r.target_force_n(9.0, &s), 3.5); // second cycle
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Trapezoid {
    /// Low level, in newtons.
    pub low_n: f64,
    /// High level, in newtons.
    pub high_n: f64,
    /// Ramp-up duration, in seconds.
    pub rise_s: f64,
    /// Time at the high level, in seconds.
    pub hold_high_s: f64,
    /// Ramp-down duration, in seconds.
    pub fall_s: f64,
    /// Time at the low level, in seconds.
    pub hold_low_s: f64,
}

impl Default for Trapezoid {
    fn default() -> Self {
        Self {
            low_n: 1.0,
            high_n: 6.0,
            rise_s: 2.0,
            hold_high_s: 2.0,
            fall_s: 2.0,
            hold_low_s: 2.0,
        }
    }
}

impl Trapezoid {
    /// Cycle length, in seconds.
    ///
    /// ```
    /// assert_eq!(adaptigrip_core::Trapezoid::default().period_s(), 8.0);
    /// ```
    pub fn period_s(&self) -> f64 {
        self.rise_s + self.hold_high_s + self.fall_s + self.hold_low_s
    }
}

impl Trapezoid {
    /// The target at `t` seconds into a cycle (0 <= t < the cycle).
    fn at_phase(&self, mut t: f64) -> f64 {
        let span = self.high_n - self.low_n;
        if t < self.rise_s {
            return self.low_n + span * t / self.rise_s;
        }
        t -= self.rise_s;
        if t < self.hold_high_s {
            return self.high_n;
        }
        t -= self.hold_high_s;
        if t < self.fall_s {
            return self.high_n - span * t / self.fall_s;
        }
        self.low_n
    }
}

impl Reference for Trapezoid {
    fn target_force_n(&self, time_s: f64, _sample: &Sample) -> f64 {
        let period = self.period_s();
        if period.is_nan() || period <= 0.0 || !time_s.is_finite() {
            return self.low_n;
        }
        self.at_phase(libm::fmod(time_s.max(0.0), period))
    }

    /// The preview with one `fmod` and then a step of `period_s` per entry: `fmod` in
    /// software `f64` (the device's) costs about a thousand instructions, and the MPC
    /// previews 20 periods every period. Equal to the default (each entry its own `fmod`
    /// and division) to rounding.
    fn preview_n(&self, time_s: f64, period_s: f64, sample: &Sample, out: &mut [f64]) {
        let cycle = self.period_s();
        let first_s = time_s + period_s;
        if out.is_empty() {
            return;
        }
        let incremental = cycle > 0.0
            && period_s > 0.0
            && period_s < cycle
            && first_s >= 0.0
            && first_s.is_finite();
        if !incremental {
            for (i, f) in out.iter_mut().enumerate() {
                *f = self.target_force_n(time_s + (i + 1) as f64 * period_s, sample);
            }
            return;
        }
        // The ramps' slopes once, when first needed (a division in software f64 costs
        // hundreds of instructions).
        let span = self.high_n - self.low_n;
        let (mut rise, mut fall) = (None, None);
        let (high_from, fall_from) = (self.rise_s, self.rise_s + self.hold_high_s);
        let low_from = fall_from + self.fall_s;
        let mut t = libm::fmod(first_s, cycle);
        for f in out.iter_mut() {
            *f = if t < high_from {
                self.low_n + *rise.get_or_insert_with(|| span / self.rise_s) * t
            } else if t < fall_from {
                self.high_n
            } else if t < low_from {
                self.high_n - *fall.get_or_insert_with(|| span / self.fall_s) * (t - fall_from)
            } else {
                self.low_n
            };
            t += period_s;
            if t >= cycle {
                t -= cycle;
            }
        }
    }

    fn cycle_s(&self) -> Option<f64> {
        Some(self.period_s())
    }
}

/// A step from `before_n` to `after_n` at `at_s`.
///
/// ```
/// use adaptigrip_core::{Reference, Sample, Step};
/// let r = Step { before_n: 1.0, after_n: 2.0, at_s: 0.0 };
/// assert_eq!(r.target_force_n(0.0, &Sample::new(0.0, 0.0, 0.0)), 2.0);
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Step {
    /// Target before the step, in newtons.
    pub before_n: f64,
    /// Target from the step on, in newtons.
    pub after_n: f64,
    /// Time of the step, in seconds.
    pub at_s: f64,
}

impl Reference for Step {
    fn target_force_n(&self, time_s: f64, _sample: &Sample) -> f64 {
        if time_s >= self.at_s {
            self.after_n
        } else {
            self.before_n
        }
    }
}

/// A sinusoid `mean_n + amplitude_n sin(2 pi t / period_s)`.
///
/// ```
/// use adaptigrip_core::{Reference, Sample, Sine};
/// let r = Sine { mean_n: 3.0, amplitude_n: 1.0, period_s: 4.0 };
/// assert!((r.target_force_n(1.0, &Sample::new(0.0, 0.0, 0.0)) - 4.0).abs() < 1e-12);
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Sine {
    /// Mean target, in newtons.
    pub mean_n: f64,
    /// Amplitude, in newtons.
    pub amplitude_n: f64,
    /// Period, in seconds.
    pub period_s: f64,
}

impl Reference for Sine {
    fn target_force_n(&self, time_s: f64, _sample: &Sample) -> f64 {
        self.mean_n
            + self.amplitude_n * libm::sin(2.0 * core::f64::consts::PI * time_s / self.period_s)
    }
    fn cycle_s(&self) -> Option<f64> {
        Some(self.period_s)
    }
}

/// The grasp planner of the paper's section 5: F_d = max(safety F_T / mu, F_min), the
/// Coulomb bound on slip with a safety factor (1.2) and a floor (1 N).
///
/// ```
/// use adaptigrip_core::{CoulombPlanner, Reference, Sample};
/// let p = CoulombPlanner::new(0.5);
/// let s = Sample::new(0.0, 0.0, 0.0).with_tangential_force(1.0);
/// assert!((p.target_force_n(0.0, &s) - 2.4).abs() < 1e-12);
/// assert_eq!(p.target_force_n(0.0, &Sample::new(0.0, 0.0, 0.0)), 1.0);
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct CoulombPlanner {
    /// Friction coefficient between fingertip and object.
    pub friction_mu: f64,
    /// Multiplier on the slip bound (the paper: 1.2).
    pub safety_factor: f64,
    /// Smallest target, in newtons (the paper: 1 N).
    pub min_force_n: f64,
}

impl CoulombPlanner {
    /// The paper's planner for friction coefficient `friction_mu`.
    ///
    /// ```
    /// assert_eq!(adaptigrip_core::CoulombPlanner::new(0.4).safety_factor, 1.2);
    /// ```
    pub fn new(friction_mu: f64) -> Self {
        Self {
            friction_mu,
            safety_factor: 1.2,
            min_force_n: 1.0,
        }
    }
}

impl Reference for CoulombPlanner {
    fn target_force_n(&self, _time_s: f64, sample: &Sample) -> f64 {
        let needed = self.safety_factor * sample.tangential_force_n.abs() / self.friction_mu;
        if needed.is_finite() {
            needed.max(self.min_force_n)
        } else {
            self.min_force_n
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        /// The trapezoid's preview (one `fmod`, precomputed slopes) is its target at each
        /// future period, to rounding, for any trapezoid, time and period.
        #[test]
        fn the_trapezoid_preview_is_its_targets_ahead(
            low in -5.0..20.0_f64,
            high in -5.0..20.0_f64,
            phases in proptest::array::uniform4(0.01..5.0_f64),
            time_s in prop_oneof![0.0..1e4_f64, -1.0..0.0_f64],
            period_s in 1e-4..0.5_f64,
            steps in 1..64_usize,
        ) {
            let r = Trapezoid { low_n: low, high_n: high, rise_s: phases[0], hold_high_s: phases[1], fall_s: phases[2], hold_low_s: phases[3] };
            let sample = Sample::new(0.0, 0.0, 0.0);
            let mut preview = [0.0; 64];
            r.preview_n(time_s, period_s, &sample, &mut preview[..steps]);
            for (i, &p) in preview[..steps].iter().enumerate() {
                let at = r.target_force_n(time_s + (i + 1) as f64 * period_s, &sample);
                // A time at a phase boundary may land on either side of it after the
                // incremental steps: the two values then straddle one ramp's period of change.
                let slack = 1e-9 * (1.0 + time_s.abs()) * (high - low).abs() / phases[0].min(phases[2]) + 1e-9;
                let near_boundary = [0.0, phases[0], phases[0] + phases[1], phases[0] + phases[1] + phases[2]]
                    .iter()
                    .any(|b| {
                        let t = libm::fmod((time_s + (i + 1) as f64 * period_s).max(0.0), r.period_s());
                        (t - b).abs() < 1e-6 || (t - r.period_s()).abs() < 1e-6
                    });
                prop_assert!(near_boundary || (p - at).abs() <= slack, "step {}: {} vs {}", i, p, at);
            }
        }
    }
}
