//! # adaptigrip-testing
//!
//! Property-testing helpers for your own estimators and controllers (the facade's feature
//! `testing`).
//!
//! These are the strategies and the convergence checker adaptigrip's own tests use:
//! random generalized-stiffness objects, linear stiffnesses over the paper's range, estimate
//! ratio sequences η(t), disturbances, and [`check_convergence`], which closes the loop on a
//! simulated object and reports how the force error ended.
//!
//! ```
//! use adaptigrip_testing::{check_convergence, ConvergenceCheck};
//! use adaptigrip_estimators::Oracle;
//! use adaptigrip_controllers::{PiSettings, StiffnessScaledPi};
//! use adaptigrip_plants::LinearObject;
//!
//! let report = check_convergence(
//!     LinearObject::new(0.7).unwrap(),
//!     Oracle::new(1.0).unwrap(),
//!     StiffnessScaledPi::new(PiSettings::for_period(0.01)).unwrap(),
//!     &ConvergenceCheck::default(),
//! ).unwrap();
//! assert!(report.final_error_n.abs() < 1e-6);
//! ```

use adaptigrip_core::{
    ApproachSettings, ClosedLoop, Controller, LoopError, LoopSettings, Sample, Step,
    StiffnessEstimator, Target, Trace,
};
use adaptigrip_plants::{
    GeneralizedObject, GeneratorSettings, LinearObject, ObjectModel, SensorSettings,
    SimulatedPlant, SimulationSettings, ZeroForceDrift,
};
use adaptigrip_stability::{DelayedLoop, PiGains};
use proptest::prelude::*;
use std::collections::VecDeque;

/// The proptest this crate's strategies are written for, so a user's property tests need no
/// second dependency on it (`use adaptigrip_testing::proptest::prelude::*;`).
pub use proptest;

/// Stiffness in the paper's range 0.05..8 N/mm, log-uniform (as the paper samples it).
pub fn stiffness_n_per_mm() -> impl Strategy<Value = f64> {
    (0.05f64.ln()..8.0f64.ln()).prop_map(f64::exp)
}

/// A linear object of [`stiffness_n_per_mm`].
pub fn linear_object() -> impl Strategy<Value = LinearObject> {
    stiffness_n_per_mm().prop_map(|k| LinearObject::new(k).expect("k in range"))
}

/// A random object of the generalized-stiffness model, drawn by seed from the paper's
/// distribution, with or without its stiffness and zero-force drift.
pub fn generalized_object(with_drift: bool) -> impl Strategy<Value = GeneralizedObject> {
    any::<u64>().prop_map(move |seed| {
        let settings = if with_drift {
            GeneratorSettings::default()
        } else {
            GeneratorSettings::default().without_drift()
        };
        GeneralizedObject::random(seed, &settings)
    })
}

/// `len` estimate ratios η(t), each drawn from [lo, hi] (piecewise constant over random
/// stretches, so that both slow and abrupt changes occur).
pub fn eta_sequence(len: usize, lo: f64, hi: f64) -> impl Strategy<Value = Vec<f64>> {
    proptest::collection::vec((lo..=hi, 1usize..50), 1..(len / 10).max(2)).prop_map(move |pieces| {
        let mut etas = Vec::with_capacity(len);
        for (eta, run) in pieces.iter().cycle() {
            if etas.len() >= len {
                break;
            }
            etas.extend(std::iter::repeat_n(*eta, (*run).min(len - etas.len())));
        }
        etas
    })
}

/// The interval of time-varying η = k̂/k in which the stiffness-scaled PI with normalised
/// `gains` (P = K_P T, I = K_I T), whose force measurement is `delay_steps` periods old,
/// contracts the error ([`DelayedLoop::contraction_interval`]; for D = 0 and the paper's gains
/// the paper's (0.634, 2.366)), shrunk by `margin` on both ends (multiplicatively):
/// [lo (1 + margin), hi / (1 + margin)].
///
/// Panics if the loop is not stable for any η (see [`DelayedLoop::new`]); the interval may be
/// empty (lo > hi) after a large margin, since the delayed intervals are narrow.
///
/// ```
/// use adaptigrip_stability::PiGains;
/// let (lo, hi) = adaptigrip_testing::interval_with_margin(0.0, 0, PiGains::PAPER);
/// assert!((lo - 0.634).abs() < 1e-3 && (hi - 2.366).abs() < 1e-3);
/// let (lo, hi) = adaptigrip_testing::interval_with_margin(0.0, 1, PiGains::PAPER);
/// assert!(lo > 2.0 && hi > lo); // one period late, the paper's gains need k̂ > 2 k
/// ```
pub fn interval_with_margin(margin: f64, delay_steps: usize, gains: PiGains) -> (f64, f64) {
    let analysis = DelayedLoop::new(gains, delay_steps)
        .unwrap_or_else(|e| panic!("gains {gains:?} with delay {delay_steps}: {e}"));
    let (lo, hi) = analysis.contraction_interval();
    (lo * (1.0 + margin), hi / (1.0 + margin))
}

/// A controller that sees the force `delay_steps` periods late: it hands `inner` the sample
/// read `delay_steps` periods ago (the first sample until that many have been read), with the
/// current target and k̂. The measurement delay of [`DelayedLoop`], as a part of a loop.
///
/// ```
/// use adaptigrip_core::{Controller, Sample, Target};
/// use adaptigrip_controllers::{PiSettings, StiffnessScaledPi};
/// let pi = StiffnessScaledPi::new(PiSettings::for_period(0.01)).unwrap();
/// let mut late = adaptigrip_testing::MeasurementDelay::new(pi, 1);
/// let first = late.update(&Sample::new(0.0, 0.9, 0.0), &Target::now(1.0), 1.0);
/// let second = late.update(&Sample::new(0.01, 1.0, 0.0), &Target::now(1.0), 1.0);
/// assert!(first > 0.0 && second > first); // still acting on the 0.9 N reading
/// ```
#[derive(Debug, Clone)]
pub struct MeasurementDelay<C> {
    inner: C,
    delay_steps: usize,
    samples: VecDeque<Sample>,
}

impl<C: Controller> MeasurementDelay<C> {
    /// `inner` fed samples `delay_steps` periods old.
    pub fn new(inner: C, delay_steps: usize) -> Self {
        Self {
            inner,
            delay_steps,
            samples: VecDeque::with_capacity(delay_steps + 1),
        }
    }
}

impl<C: Controller> Controller for MeasurementDelay<C> {
    fn update(&mut self, sample: &Sample, target: &Target<'_>, stiffness_n_per_mm: f64) -> f64 {
        if self.samples.is_empty() {
            self.samples
                .extend(std::iter::repeat_n(*sample, self.delay_steps));
        }
        self.samples.push_back(*sample);
        let old = self.samples.pop_front().unwrap_or(*sample);
        self.inner.update(&old, target, stiffness_n_per_mm)
    }

    fn preview_steps(&self) -> usize {
        self.inner.preview_steps()
    }

    fn period_s(&self) -> Option<f64> {
        self.inner.period_s()
    }

    fn reset(&mut self) {
        self.samples.clear();
        self.inner.reset();
    }
}

/// Disturbances of a simulated run: sensor noise and slow zero-force drift.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Disturbance {
    /// Force noise standard deviation, in N.
    pub force_noise_n: f64,
    /// Zero-force drift amplitude, in mm.
    pub drift_amplitude_mm: f64,
    /// Zero-force drift period, in s.
    pub drift_period_s: f64,
}

/// Disturbances up to 0.05 N of noise and 0.2 mm of drift with periods 5..40 s.
pub fn disturbance() -> impl Strategy<Value = Disturbance> {
    (0.0..0.05f64, 0.0..0.2f64, 5.0..40.0f64).prop_map(|(n, a, p)| Disturbance {
        force_noise_n: n,
        drift_amplitude_mm: a,
        drift_period_s: p,
    })
}

/// An oracle whose ratio η follows a schedule, one entry per update (the last one repeats):
/// the "time-varying η(t)" of the stability analysis, as an estimator.
///
/// ```
/// use adaptigrip_core::{Sample, StiffnessEstimator};
/// let mut e = adaptigrip_testing::ScheduledOracle::new(vec![1.0, 2.0]);
/// let s = Sample::new(0.0, 1.0, 0.0).with_true_stiffness(3.0);
/// assert_eq!(e.update(&s), 3.0);
/// assert_eq!(e.update(&s), 6.0);
/// assert_eq!(e.update(&s), 6.0);
/// ```
#[derive(Debug, Clone)]
pub struct ScheduledOracle {
    etas: Vec<f64>,
    step: usize,
    last_n_per_mm: f64,
}

impl ScheduledOracle {
    /// An oracle following `etas` (must be non-empty; an empty schedule means η = 1).
    pub fn new(etas: Vec<f64>) -> Self {
        Self {
            etas,
            step: 0,
            last_n_per_mm: 1.0,
        }
    }
}

impl StiffnessEstimator for ScheduledOracle {
    fn update(&mut self, sample: &Sample) -> f64 {
        let eta = self
            .etas
            .get(self.step)
            .or(self.etas.last())
            .copied()
            .unwrap_or(1.0);
        self.step += 1;
        if let Some(k) = sample.true_stiffness_n_per_mm {
            if (eta * k).is_finite() && eta * k > 0.0 {
                self.last_n_per_mm = eta * k;
            }
        }
        self.last_n_per_mm
    }
    fn reset(&mut self) {
        self.step = 0;
    }
}

/// What [`check_convergence`] runs: approach to contact, then a step of the target.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ConvergenceCheck {
    /// Target after contact, in N.
    pub target_n: f64,
    /// Tracking duration, in s.
    pub duration_s: f64,
    /// The final part of the run whose errors are reported, in s.
    pub tail_s: f64,
    /// The simulated plant (ideal actuator and sensor, no fingertip, by default).
    pub simulation: SimulationSettings,
}

impl Default for ConvergenceCheck {
    fn default() -> Self {
        Self {
            target_n: 3.0,
            duration_s: 20.0,
            tail_s: 2.0,
            simulation: SimulationSettings::ideal(0.01),
        }
    }
}

impl ConvergenceCheck {
    /// The same check with the given disturbance applied to the plant.
    pub fn disturbed(mut self, d: &Disturbance) -> Self {
        self.simulation.sensor = SensorSettings {
            force_noise_n: d.force_noise_n,
            ..self.simulation.sensor
        };
        self.simulation.zero_force_drift = (d.drift_amplitude_mm > 0.0).then_some(ZeroForceDrift {
            amplitude_mm: d.drift_amplitude_mm,
            period_s: d.drift_period_s,
        });
        self
    }
}

/// How a convergence check ended.
#[derive(Debug, Clone, PartialEq)]
pub struct ConvergenceReport {
    /// True error F_d - F at the last step, in N (true force, not the noisy reading).
    pub final_error_n: f64,
    /// Largest |F_d - F| measured over the tail, in N.
    pub max_tail_error_n: f64,
    /// RMSE of the measured error over the tail, in N.
    pub tail_rmse_n: f64,
    /// The whole run.
    pub trace: Trace,
}

impl ConvergenceReport {
    /// Whether the final true error and the whole tail are within `tolerance_n`.
    pub fn converged(&self, tolerance_n: f64) -> bool {
        self.final_error_n.abs() <= tolerance_n && self.max_tail_error_n <= tolerance_n
    }
}

/// Closes the loop of `estimator` and `controller` on `object` and reports the force error
/// at the end: approach at 2 mm/s until 0.5 N, then track a constant `target_n`.
///
/// `object` is any [`ObjectModel`]: a concrete one (`LinearObject::new(k)?`) or a boxed one
/// built at run time (a scenario's, the library's).
pub fn check_convergence<E: StiffnessEstimator, C: Controller>(
    object: impl ObjectModel + 'static,
    estimator: E,
    controller: C,
    check: &ConvergenceCheck,
) -> Result<ConvergenceReport, LoopError> {
    let plant = SimulatedPlant::new(into_box(object), check.simulation)
        .map_err(|_| LoopError::InvalidSettings("simulation settings rejected by the plant"))?;
    let settings = LoopSettings {
        duration_s: check.duration_s,
        approach: Some(ApproachSettings::default()),
    };
    let reference = Step {
        before_n: check.target_n,
        after_n: check.target_n,
        at_s: 0.0,
    };
    let mut closed_loop = ClosedLoop::new(plant, estimator, controller, reference, settings);
    let trace = closed_loop.run()?;
    let final_error_n = check.target_n - closed_loop.plant().true_force_n();
    let tail_steps =
        ((check.tail_s / trace.period_s).round() as usize).clamp(1, trace.records.len().max(1));
    let tail = &trace.records[trace.records.len().saturating_sub(tail_steps)..];
    let max_tail_error_n = tail.iter().map(|r| r.error_n().abs()).fold(0.0, f64::max);
    let tail_rmse_n =
        (tail.iter().map(|r| r.error_n().powi(2)).sum::<f64>() / tail.len().max(1) as f64).sqrt();
    Ok(ConvergenceReport {
        final_error_n,
        max_tail_error_n,
        tail_rmse_n,
        trace,
    })
}

/// `object` boxed once: a box is passed on as it is, anything else is boxed.
fn into_box(object: impl ObjectModel + 'static) -> Box<dyn ObjectModel> {
    let mut slot = Some(object);
    let any: &mut dyn std::any::Any = &mut slot;
    match any.downcast_mut::<Option<Box<dyn ObjectModel>>>() {
        Some(boxed) => boxed.take().expect("filled above"),
        None => Box::new(slot.take().expect("filled above")),
    }
}

/// The README's examples, compiled and run as doc tests.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
pub struct ReadmeDoctests;

#[cfg(test)]
mod tests {
    use super::*;
    use adaptigrip_plants::LinearObject;

    /// A deadbeat controller for a known stiffness: v = e / (k T).
    struct Deadbeat;
    impl Controller for Deadbeat {
        fn update(
            &mut self,
            s: &adaptigrip_core::Sample,
            t: &adaptigrip_core::Target,
            k: f64,
        ) -> f64 {
            (t.force_n - s.force_n) / (k * 0.01)
        }
        fn reset(&mut self) {}
    }
    struct Known(f64);
    impl StiffnessEstimator for Known {
        fn update(&mut self, _: &adaptigrip_core::Sample) -> f64 {
            self.0
        }
        fn reset(&mut self) {}
    }

    /// A concrete object and the same object boxed (as a scenario builds one) give the same
    /// report: the box is passed on, not wrapped in another.
    #[test]
    fn a_boxed_object_checks_as_the_concrete_one() {
        let check = ConvergenceCheck::default();
        let concrete = check_convergence(
            LinearObject::new(0.7).unwrap(),
            Known(0.7),
            Deadbeat,
            &check,
        )
        .unwrap();
        let boxed: Box<dyn ObjectModel> = Box::new(LinearObject::new(0.7).unwrap());
        let from_box = check_convergence(boxed, Known(0.7), Deadbeat, &check).unwrap();
        assert_eq!(concrete, from_box);
        assert!(concrete.converged(1e-3), "{concrete:?}");
    }
}
