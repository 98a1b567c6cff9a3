//! The linear spring: the simplest object, with a known answer.

use crate::physical::check_parameter;
use crate::{ObjectModel, PlantsError};

/// A linear spring: F = k x for compression x > 0, 0 otherwise. Stateless and time-invariant;
/// its generalized stiffness is k everywhere (also reported out of contact, as the stiffness
/// the object has at F = 0+).
///
/// ```
/// use adaptigrip_plants::{LinearObject, ObjectModel};
/// let spring = LinearObject::new(0.5).unwrap();
/// assert_eq!(spring.probe(0.0, 0.01, 4.0), 2.0);
/// assert_eq!(spring.stiffness_n_per_mm(), Some(0.5));
/// assert!(LinearObject::new(0.0).is_err());
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LinearObject {
    stiffness_n_per_mm: f64,
}

impl LinearObject {
    /// A spring of `stiffness_n_per_mm` (finite, in [`MIN_PARAMETER`](crate::MIN_PARAMETER), [`MAX_PARAMETER`](crate::MAX_PARAMETER)]), in N/mm.
    pub fn new(stiffness_n_per_mm: f64) -> Result<Self, PlantsError> {
        check_parameter("stiffness_n_per_mm", stiffness_n_per_mm)?;
        Ok(Self { stiffness_n_per_mm })
    }

    /// The spring constant, in N/mm.
    pub fn stiffness(&self) -> f64 {
        self.stiffness_n_per_mm
    }

    /// The force at compression `compression_mm`, in N: k x for x > 0, else 0 (also 0 for
    /// NaN; infinite compression gives `f64::MAX`, never infinity).
    pub fn force_at(&self, compression_mm: f64) -> f64 {
        if compression_mm > 0.0 {
            (self.stiffness_n_per_mm * compression_mm).min(f64::MAX)
        } else {
            0.0
        }
    }
}

impl ObjectModel for LinearObject {
    fn advance(&mut self, _time_s: f64, _dt_s: f64, compression_mm: f64) -> f64 {
        self.force_at(compression_mm)
    }

    fn boxed_clone(&self) -> Box<dyn ObjectModel> {
        Box::new(*self)
    }

    fn reset(&mut self) {}

    fn stiffness_n_per_mm(&self) -> Option<f64> {
        Some(self.stiffness_n_per_mm)
    }

    fn probe(&self, _time_s: f64, _dt_s: f64, compression_mm: f64) -> f64 {
        self.force_at(compression_mm)
    }
}
