//! Hertzian contact: a stiffening, stateless force law F = K x^1.5.

use crate::physical::{check_parameter, sanitize_compression, sanitize_output};
use crate::{ObjectModel, PlantsError};

/// Hertzian contact of a smooth convex tip with an elastic body: F = K x^1.5 for compression
/// x > 0, 0 otherwise (for a sphere of radius R on a half-space of reduced modulus E*,
/// K = 4/3 E* sqrt(R)). Stateless and time-invariant.
///
/// Its tangent stiffness dF/dx = 1.5 K sqrt(x) is 0 at the contact point, so the object
/// reports no analytic stiffness: the plant probes the incremental one-period stiffness
/// (F(x + d) - F(x)) / d with d = [`PROBE_DELTA_MM`](crate::PROBE_DELTA_MM), which at the
/// contact point is K sqrt(d) = 1e-3 K > 0, never 0 or NaN.
///
/// Inputs outside the domain are handled as described in [`physical`](crate::physical) (NaN
/// compression: 0 N; +inf: the force at [`MAX_COMPRESSION_MM`](crate::MAX_COMPRESSION_MM)).
///
/// ```
/// use adaptigrip_plants::{HertzObject, ObjectModel};
/// let ball = HertzObject::new(2.0).unwrap();
/// assert_eq!(ball.probe(0.0, 0.01, 4.0), 16.0); // 2 * 4^1.5
/// assert_eq!(ball.probe(0.0, 0.01, -1.0), 0.0);
/// assert_eq!(ball.tangent_stiffness_at(4.0), 6.0); // 1.5 * 2 * sqrt(4)
/// assert!(HertzObject::new(f64::NAN).unwrap_err().to_string().contains("k_n_per_mm1_5"));
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HertzObject {
    k_n_per_mm1_5: f64,
}

impl HertzObject {
    /// A Hertzian contact of coefficient `k_n_per_mm1_5` = K, in N/mm^1.5 (finite, in
    /// [1e-9, 1e9]).
    pub fn new(k_n_per_mm1_5: f64) -> Result<Self, PlantsError> {
        check_parameter("k_n_per_mm1_5", k_n_per_mm1_5)?;
        Ok(Self { k_n_per_mm1_5 })
    }

    /// The Hertz coefficient K, in N/mm^1.5.
    pub fn coefficient(&self) -> f64 {
        self.k_n_per_mm1_5
    }

    /// The force at compression `compression_mm`, in N: K x^1.5 for x > 0, else 0.
    pub fn force_at(&self, compression_mm: f64) -> f64 {
        let x = sanitize_compression(compression_mm);
        if x > 0.0 {
            sanitize_output(self.k_n_per_mm1_5 * (x * x.sqrt()))
        } else {
            0.0
        }
    }

    /// The tangent stiffness dF/dx = 1.5 K sqrt(x) at compression `compression_mm`, in N/mm
    /// (0 at and below the contact point, and for NaN).
    pub fn tangent_stiffness_at(&self, compression_mm: f64) -> f64 {
        let x = sanitize_compression(compression_mm);
        if x > 0.0 {
            1.5 * self.k_n_per_mm1_5 * x.sqrt()
        } else {
            0.0
        }
    }
}

impl ObjectModel for HertzObject {
    fn advance(&mut self, _time_s: f64, _dt_s: f64, compression_mm: f64) -> f64 {
        self.force_at(compression_mm)
    }

    fn boxed_clone(&self) -> Box<dyn ObjectModel> {
        Box::new(*self)
    }

    fn reset(&mut self) {}

    fn probe(&self, _time_s: f64, _dt_s: f64, compression_mm: f64) -> f64 {
        self.force_at(compression_mm)
    }
}
