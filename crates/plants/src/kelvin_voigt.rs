//! The Kelvin-Voigt solid: a spring and a dashpot in parallel.

use crate::physical::{
    check_parameter, sanitize_compression, sanitize_output, sanitize_step, MIN_STEP_S,
};
use crate::{ObjectModel, PlantsError};

/// A Kelvin-Voigt solid: a spring k in parallel with a dashpot c,
/// F = k x + c (x - u_prev) / dt, clamped to F >= 0, 0 out of contact.
///
/// The rate is the backward difference over the step: u_prev is the object's own surface
/// deformation at the end of the previous step (the previous compression while in contact).
/// Contact is unilateral ([`physical`](crate::physical)): when the finger retracts faster than
/// the object recovers, the formula would pull; the object separates instead, F = 0, and its
/// surface recovers freely by the same backward-Euler step of k u + c u' = 0,
/// u = u_prev c / (c + k dt), so F is continuous and nondecreasing in x (slope k + c / dt in
/// contact, 0 out of it). Steps shorter than [`MIN_STEP_S`] (zero
/// included) are evaluated as that long.
///
/// Its incremental one-period stiffness (what the plant probes) is k + c / dt in contact.
///
/// ```
/// use adaptigrip_plants::{KelvinVoigtObject, ObjectModel};
/// let mut o = KelvinVoigtObject::new(2.0, 0.05).unwrap();
/// // Pressing at 10 mm/s: F = k x + c v.
/// assert!((o.advance(0.01, 0.01, 0.1) - (2.0 * 0.1 + 0.05 * 10.0)).abs() < 1e-12);
/// assert!((o.advance(0.02, 0.01, 0.2) - (2.0 * 0.2 + 0.05 * 10.0)).abs() < 1e-12);
/// // Retracting fast: the surface lags behind, no pull.
/// assert_eq!(o.advance(0.03, 0.01, 0.0), 0.0);
/// assert!(o.surface_deformation_mm() > 0.0);
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct KelvinVoigtObject {
    stiffness_n_per_mm: f64,
    damping_n_s_per_mm: f64,
    /// The object's surface deformation u at the end of the last step, in mm (>= 0).
    surface_mm: f64,
}

impl KelvinVoigtObject {
    /// A Kelvin-Voigt solid of spring `stiffness_n_per_mm` (N/mm) and dashpot
    /// `damping_n_s_per_mm` (N s/mm), both finite and in [1e-9, 1e9], untouched.
    pub fn new(stiffness_n_per_mm: f64, damping_n_s_per_mm: f64) -> Result<Self, PlantsError> {
        check_parameter("stiffness_n_per_mm", stiffness_n_per_mm)?;
        check_parameter("damping_n_s_per_mm", damping_n_s_per_mm)?;
        Ok(Self {
            stiffness_n_per_mm,
            damping_n_s_per_mm,
            surface_mm: 0.0,
        })
    }

    /// The spring constant k, in N/mm.
    pub fn stiffness(&self) -> f64 {
        self.stiffness_n_per_mm
    }

    /// The damping coefficient c, in N s/mm.
    pub fn damping(&self) -> f64 {
        self.damping_n_s_per_mm
    }

    /// The object's surface deformation u at the end of the last step, in mm (the last
    /// compression while in contact; the freely recovering surface after separation).
    pub fn surface_deformation_mm(&self) -> f64 {
        self.surface_mm
    }

    /// One step from the current state: the force, in N, and the new surface deformation.
    fn step(&self, dt_s: f64, compression_mm: f64) -> (f64, f64) {
        let dt = sanitize_step(dt_s).max(MIN_STEP_S);
        let x = sanitize_compression(compression_mm);
        let (k, c) = (self.stiffness_n_per_mm, self.damping_n_s_per_mm);
        let force = k * x + c * (x - self.surface_mm) / dt;
        if x > 0.0 && force > 0.0 {
            (sanitize_output(force), x)
        } else {
            (0.0, self.surface_mm * (c / (c + k * dt)))
        }
    }
}

impl ObjectModel for KelvinVoigtObject {
    fn advance(&mut self, _time_s: f64, dt_s: f64, compression_mm: f64) -> f64 {
        let (force, surface) = self.step(dt_s, compression_mm);
        self.surface_mm = surface;
        force
    }

    fn boxed_clone(&self) -> Box<dyn ObjectModel> {
        Box::new(*self)
    }

    fn reset(&mut self) {
        self.surface_mm = 0.0;
    }

    fn probe(&self, _time_s: f64, dt_s: f64, compression_mm: f64) -> f64 {
        self.step(dt_s, compression_mm).0
    }
}
