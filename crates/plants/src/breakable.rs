//! A wrapper that breaks any object when it is squeezed too hard.

use crate::physical::{check_force, sanitize_output};
use crate::{ObjectModel, PlantsError};

/// The fraction of its force response a [`BreakableObject`] keeps once broken: the object
/// collapses to 20 % of its stiffness (and force).
pub const BROKEN_FORCE_FRACTION: f64 = 0.2;

/// Any object that breaks (cracks, crushes) once its force has exceeded `break_force_n`.
///
/// Intact, it is exactly the wrapped object. The step in which the wrapped force first
/// exceeds the break force still returns that force and marks the object broken; from the
/// next step on every force of the wrapped object is scaled by [`BROKEN_FORCE_FRACTION`]
/// (the wrapped object keeps its own state and dynamics, at a fifth of the force). Breaking
/// takes effect between steps so that, for a given state and step, the force stays
/// nondecreasing in the compression (as the plant's series solve needs); it is permanent
/// until [`reset`](ObjectModel::reset). [`broken`](Self::broken) and
/// [`ObjectModel::damaged`] report it, and so does
/// [`SimulatedPlant::object_damaged`](crate::SimulatedPlant::object_damaged).
///
/// An analytic stiffness of the wrapped object is passed on, scaled by the fraction that
/// applied to the last step; otherwise the plant probes the wrapper.
///
/// ```
/// use adaptigrip_plants::{BreakableObject, LinearObject, ObjectModel, BROKEN_FORCE_FRACTION};
/// let egg = Box::new(LinearObject::new(2.0).unwrap());
/// let mut o = BreakableObject::new(egg, 3.0).unwrap();
/// assert_eq!(o.advance(0.01, 0.01, 1.0), 2.0);
/// assert!(!o.broken());
/// assert_eq!(o.advance(0.02, 0.01, 2.0), 4.0); // exceeds 3 N: breaks, effective next step
/// assert!(o.broken() && o.damaged());
/// assert_eq!(o.advance(0.03, 0.01, 2.0), 4.0 * BROKEN_FORCE_FRACTION);
/// o.reset();
/// assert!(!o.broken());
/// ```
#[derive(Clone)]
pub struct BreakableObject {
    inner: Box<dyn ObjectModel>,
    break_force_n: f64,
    broken: bool,
    /// The scale applied in the last step (1 intact, the fraction once broken).
    last_scale: f64,
}

impl std::fmt::Debug for BreakableObject {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("BreakableObject")
            .field("break_force_n", &self.break_force_n)
            .field("broken", &self.broken)
            .finish_non_exhaustive()
    }
}

impl BreakableObject {
    /// Wraps `inner` (in its current state), breaking once its force exceeds
    /// `break_force_n`, in N (finite, > 0, <= 1e9). Starts intact.
    pub fn new(inner: Box<dyn ObjectModel>, break_force_n: f64) -> Result<Self, PlantsError> {
        check_force("break_force_n", break_force_n)?;
        Ok(Self {
            inner,
            break_force_n,
            broken: false,
            last_scale: 1.0,
        })
    }

    /// Whether the force has exceeded the break force since the last reset.
    pub fn broken(&self) -> bool {
        self.broken
    }

    /// The break force, in N.
    pub fn break_force_n(&self) -> f64 {
        self.break_force_n
    }

    /// The wrapped object.
    pub fn inner(&self) -> &dyn ObjectModel {
        self.inner.as_ref()
    }

    /// The scale of the force response in the current state.
    fn scale(&self) -> f64 {
        if self.broken {
            BROKEN_FORCE_FRACTION
        } else {
            1.0
        }
    }
}

impl ObjectModel for BreakableObject {
    fn advance(&mut self, time_s: f64, dt_s: f64, compression_mm: f64) -> f64 {
        let scale = self.scale();
        let force = sanitize_output(self.inner.advance(time_s, dt_s, compression_mm));
        if force > self.break_force_n {
            self.broken = true;
        }
        self.last_scale = scale;
        scale * force
    }

    fn boxed_clone(&self) -> Box<dyn ObjectModel> {
        Box::new(self.clone())
    }

    fn reset(&mut self) {
        self.inner.reset();
        self.broken = false;
        self.last_scale = 1.0;
    }

    fn stiffness_n_per_mm(&self) -> Option<f64> {
        self.inner.stiffness_n_per_mm().map(|k| k * self.last_scale)
    }

    fn probe(&self, time_s: f64, dt_s: f64, compression_mm: f64) -> f64 {
        self.scale() * sanitize_output(self.inner.probe(time_s, dt_s, compression_mm))
    }

    fn damaged(&self) -> bool {
        self.broken || self.inner.damaged()
    }
}
