//! The three roles of a force-tracking loop.

use crate::{PlantError, Sample, Target};

/// The thing whose force is controlled: a simulated object, or a gripper over a link.
///
/// Each control period the loop calls [`read`](Plant::read) once, then
/// [`actuate`](Plant::actuate) once; `actuate` holds the finger velocity for one period (a
/// simulation advances its clock by [`period_s`](Plant::period_s)). Hardware plants own the
/// device uniquely: they are not `Clone`, and [`stop`](Plant::stop) leaves the motor
/// stopped.
///
/// ```
/// use adaptigrip_core::{Plant, PlantError, Sample};
///
/// /// A spring of 1 N/mm pressed by an ideal finger.
/// struct Spring { t_s: f64, x_mm: f64 }
/// impl Plant for Spring {
///     fn period_s(&self) -> f64 { 0.01 }
///     fn read(&mut self) -> Result<Sample, PlantError> {
///         Ok(Sample::new(self.t_s, self.x_mm.max(0.0) * 1.0, self.x_mm))
///     }
///     fn actuate(&mut self, velocity_mm_s: f64) -> Result<(), PlantError> {
///         self.x_mm += velocity_mm_s * 0.01;
///         self.t_s += 0.01;
///         Ok(())
///     }
/// }
/// let mut p = Spring { t_s: 0.0, x_mm: 0.0 };
/// p.actuate(100.0).unwrap();
/// assert!((p.read().unwrap().force_n - 1.0).abs() < 1e-12);
/// ```
pub trait Plant {
    /// Control period, in seconds.
    fn period_s(&self) -> f64;

    /// The latest measurement. Called once per period, before `actuate`.
    fn read(&mut self) -> Result<Sample, PlantError>;

    /// Commands the finger velocity (closing positive), in mm/s, for the next period.
    fn actuate(&mut self, velocity_mm_s: f64) -> Result<(), PlantError>;

    /// Stops the finger. The loop calls it at the end of a run and on every error path.
    ///
    /// ```
    /// # use adaptigrip_core::{Plant, PlantError, Sample};
    /// # struct Still;
    /// # impl Plant for Still {
    /// #     fn period_s(&self) -> f64 { 0.01 }
    /// #     fn read(&mut self) -> Result<Sample, PlantError> { Ok(Sample::new(0.0, 0.0, 0.0)) }
    /// #     fn actuate(&mut self, _v: f64) -> Result<(), PlantError> { Ok(()) }
    /// # }
    /// assert!(Still.stop().is_ok()); // by default: actuate(0.0)
    /// ```
    fn stop(&mut self) -> Result<(), PlantError> {
        self.actuate(0.0)
    }
}

/// Estimates the object's generalized stiffness k = 1 / (dx/dF) online.
///
/// [`update`](StiffnessEstimator::update) is the real-time call: once per period, with the
/// latest sample, returning k̂ in N/mm. Implementations must always return a finite, positive
/// value within their configured bounds, whatever the sample holds (NaN, spikes, no contact):
/// any other value is a fault of the part, and [`ClosedLoop`](crate::ClosedLoop) stops the
/// run in that period with [`LoopError::InvalidEstimate`](crate::LoopError::InvalidEstimate)
/// (the firmware, onboard, with its `estimate_invalid` fault).
///
/// ```
/// use adaptigrip_core::{Sample, StiffnessEstimator};
///
/// /// Force over position since contact: a secant estimate.
/// struct Secant;
/// impl StiffnessEstimator for Secant {
///     fn update(&mut self, s: &Sample) -> f64 {
///         let k = s.force_n / s.position_mm;
///         if k.is_finite() && k > 0.0 { k.clamp(0.01, 10.0) } else { 1.0 }
///     }
///     fn reset(&mut self) {}
/// }
/// assert_eq!(Secant.update(&Sample::new(0.0, 2.0, 4.0)), 0.5);
/// assert_eq!(Secant.update(&Sample::new(0.0, f64::NAN, 4.0)), 1.0);
/// ```
pub trait StiffnessEstimator {
    /// Takes one sample and returns the stiffness estimate k̂, in N/mm (finite, > 0).
    fn update(&mut self, sample: &Sample) -> f64;

    /// Forgets everything learnt: the next `update` starts as on a new object.
    fn reset(&mut self);

    /// The control period this estimator was built or trained for, in seconds, if it
    /// depends on one. [`ClosedLoop`](crate::ClosedLoop) refuses to run it on a plant with
    /// another period.
    ///
    /// ```
    /// # use adaptigrip_core::{Sample, StiffnessEstimator};
    /// struct Constant;
    /// impl StiffnessEstimator for Constant {
    ///     fn update(&mut self, _: &Sample) -> f64 { 1.0 }
    ///     fn reset(&mut self) {}
    /// }
    /// assert_eq!(Constant.period_s(), None); // works at any period
    /// ```
    fn period_s(&self) -> Option<f64> {
        None
    }
}

/// Turns the force error into a finger-velocity command.
///
/// [`update`](Controller::update) is the real-time call: once per period with the sample,
/// the target and the current stiffness estimate k̂ (N/mm; a model-free controller ignores
/// it), returning the commanded velocity v_d in mm/s for the next period.
///
/// ```
/// use adaptigrip_core::{Controller, Sample, Target};
///
/// /// Proportional control scaled by the stiffness estimate: v = e / (k̂ T).
/// struct Deadbeat;
/// impl Controller for Deadbeat {
///     fn update(&mut self, s: &Sample, target: &Target, k: f64) -> f64 {
///         (target.force_n - s.force_n) / (k * 0.01)
///     }
///     fn reset(&mut self) {}
/// }
/// let v = Deadbeat.update(&Sample::new(0.0, 1.0, 0.0), &Target::now(2.0), 2.0);
/// assert!((v - 50.0).abs() < 1e-12);
/// ```
pub trait Controller {
    /// Returns the velocity command v_d, in mm/s (finite).
    fn update(&mut self, sample: &Sample, target: &Target<'_>, stiffness_n_per_mm: f64) -> f64;

    /// Clears integrators and any adapted state.
    fn reset(&mut self);

    /// How many periods of target preview this controller wants (0 for none).
    ///
    /// ```
    /// # use adaptigrip_core::{Controller, Sample, Target};
    /// # struct Zero;
    /// # impl Controller for Zero {
    /// #     fn update(&mut self, _: &Sample, _: &Target, _: f64) -> f64 { 0.0 }
    /// #     fn reset(&mut self) {}
    /// # }
    /// assert_eq!(Zero.preview_steps(), 0);
    /// ```
    fn preview_steps(&self) -> usize {
        0
    }

    /// The control period this controller's gains or model were built for, in seconds, if
    /// it depends on one (a PI's gains, an MPC's prediction model do). [`ClosedLoop`](crate::ClosedLoop)
    /// refuses to run it on a plant with another period.
    ///
    /// ```
    /// # use adaptigrip_core::{Controller, Sample, Target};
    /// struct Deadbeat { period_s: f64 }
    /// impl Controller for Deadbeat {
    ///     fn update(&mut self, s: &Sample, t: &Target, k: f64) -> f64 {
    ///         (t.force_n - s.force_n) / (k * self.period_s)
    ///     }
    ///     fn reset(&mut self) {}
    ///     fn period_s(&self) -> Option<f64> { Some(self.period_s) }
    /// }
    /// assert_eq!(Deadbeat { period_s: 0.01 }.period_s(), Some(0.01));
    /// ```
    fn period_s(&self) -> Option<f64> {
        None
    }
}

/// The host side of a loop whose force controller runs elsewhere (split mode: on the
/// gripper's microcontroller). It commands nothing: a [`ClosedLoop`](crate::ClosedLoop) with
/// it is used through [`ClosedLoop::estimate`](crate::ClosedLoop::estimate), which hands the
/// target and k̂ to whoever closes the loop.
///
/// ```
/// use adaptigrip_core::{Controller, RemoteController, Sample, Target};
/// assert_eq!(RemoteController.update(&Sample::new(0.0, 1.0, 0.0), &Target::now(2.0), 1.0), 0.0);
/// ```
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RemoteController;

impl Controller for RemoteController {
    fn update(&mut self, _: &Sample, _: &Target<'_>, _: f64) -> f64 {
        0.0
    }
    fn reset(&mut self) {}
}

macro_rules! forward_plant {
    ($($ty:ty),*) => {$(
        impl<P: Plant + ?Sized> Plant for $ty {
            fn period_s(&self) -> f64 { (**self).period_s() }
            fn read(&mut self) -> Result<Sample, PlantError> { (**self).read() }
            fn actuate(&mut self, velocity_mm_s: f64) -> Result<(), PlantError> {
                (**self).actuate(velocity_mm_s)
            }
            fn stop(&mut self) -> Result<(), PlantError> { (**self).stop() }
        }
    )*};
}

macro_rules! forward_estimator {
    ($($ty:ty),*) => {$(
        impl<E: StiffnessEstimator + ?Sized> StiffnessEstimator for $ty {
            fn update(&mut self, sample: &Sample) -> f64 { (**self).update(sample) }
            fn reset(&mut self) { (**self).reset() }
            fn period_s(&self) -> Option<f64> { (**self).period_s() }
        }
    )*};
}

macro_rules! forward_controller {
    ($($ty:ty),*) => {$(
        impl<C: Controller + ?Sized> Controller for $ty {
            fn update(&mut self, sample: &Sample, target: &Target<'_>, k: f64) -> f64 {
                (**self).update(sample, target, k)
            }
            fn reset(&mut self) { (**self).reset() }
            fn preview_steps(&self) -> usize { (**self).preview_steps() }
            fn period_s(&self) -> Option<f64> { (**self).period_s() }
        }
    )*};
}

forward_plant!(&mut P);
forward_estimator!(&mut E);
forward_controller!(&mut C);
#[cfg(feature = "alloc")]
forward_plant!(alloc::boxed::Box<P>);
#[cfg(feature = "alloc")]
forward_estimator!(alloc::boxed::Box<E>);
#[cfg(feature = "alloc")]
forward_controller!(alloc::boxed::Box<C>);
