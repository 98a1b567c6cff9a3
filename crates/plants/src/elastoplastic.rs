//! An elasto-plastic object with linear isotropic hardening and a permanent set.

use crate::error::invalid;
use crate::physical::{
    check_force, check_parameter, sanitize_compression, sanitize_output, MAX_PARAMETER,
};
use crate::{ObjectModel, PlantsError};

/// An elasto-plastic object (rate independent): elastic with slope k up to the current yield
/// force, plastic flow with linear hardening beyond it, a permanent set after unloading.
///
/// State: the plastic set x_p >= 0 (where the force returns to 0 on unloading) and with it the
/// current yield force F_y + h x_p (the yield force grows by the hardening h per mm of plastic
/// set). Each step, with compression x:
///
/// - trial (elastic) force F_tr = k (x - x_p);
/// - if F_tr <= F_y + h x_p: elastic, F = max(0, F_tr) (unloading and reloading follow slope
///   k; below the set, x < x_p, the finger has left the surface: F = 0);
/// - else plastic: the set grows by dx_p = (F_tr - F_y - h x_p) / (k + h) and
///   F = F_y + h x_p,new, so the loading slope beyond yield is the tangent k h / (k + h).
///
/// Monotonic loading from rest to x_max > F_y / k leaves the set
/// x_p = (k x_max - F_y) / (k + h) and the yield force F_y + h x_p (= the force at x_max), so
/// reloading is elastic up to x_max. With h = 0 the object is perfectly plastic (a force
/// plateau at F_y). The incremental one-period stiffness the plant probes, in the direction of
/// motion, is k h / (k + h) while yielding and k while unloading or reloading below yield.
///
/// ```
/// use adaptigrip_plants::{ElastoplasticObject, ObjectModel};
/// let (k, f_y, h) = (2.0, 1.0, 0.5);
/// let mut o = ElastoplasticObject::new(k, f_y, h).unwrap();
/// o.advance(0.0, 0.01, 1.5); // past yield (at 0.5 mm)
/// let set = (k * 1.5 - f_y) / (k + h);
/// assert!((o.plastic_set_mm() - set).abs() < 1e-12);
/// assert_eq!(o.advance(0.0, 0.01, set), 0.0); // unloaded to zero force at the set
/// assert!((o.advance(0.0, 0.01, set + 0.1) - k * 0.1).abs() < 1e-12); // elastic reload
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ElastoplasticObject {
    stiffness_n_per_mm: f64,
    yield_force_n: f64,
    hardening_n_per_mm: f64,
    /// The plastic set x_p, in mm (>= 0, nondecreasing).
    plastic_set_mm: f64,
}

impl ElastoplasticObject {
    /// An untouched elasto-plastic object of elastic stiffness `stiffness_n_per_mm` (N/mm;
    /// finite, in [1e-9, 1e9]), initial yield force `yield_force_n` (N; finite, > 0, <= 1e9)
    /// and hardening `hardening_n_per_mm` (N/mm of plastic set; finite, in [0, 1e9], 0:
    /// perfectly plastic).
    pub fn new(
        stiffness_n_per_mm: f64,
        yield_force_n: f64,
        hardening_n_per_mm: f64,
    ) -> Result<Self, PlantsError> {
        check_parameter("stiffness_n_per_mm", stiffness_n_per_mm)?;
        check_force("yield_force_n", yield_force_n)?;
        if !(hardening_n_per_mm.is_finite() && (0.0..=MAX_PARAMETER).contains(&hardening_n_per_mm))
        {
            return Err(invalid(
                "hardening_n_per_mm",
                hardening_n_per_mm,
                "must be finite and in [0, 1e9]",
            ));
        }
        Ok(Self {
            stiffness_n_per_mm,
            yield_force_n,
            hardening_n_per_mm,
            plastic_set_mm: 0.0,
        })
    }

    /// The elastic stiffness k, in N/mm.
    pub fn stiffness(&self) -> f64 {
        self.stiffness_n_per_mm
    }

    /// The tangent stiffness while yielding, k h / (k + h), in N/mm.
    pub fn plastic_tangent_n_per_mm(&self) -> f64 {
        let (k, h) = (self.stiffness_n_per_mm, self.hardening_n_per_mm);
        k * h / (k + h)
    }

    /// The permanent set x_p: the compression at which the unloaded force returns to 0, in mm.
    pub fn plastic_set_mm(&self) -> f64 {
        self.plastic_set_mm
    }

    /// The current yield force F_y + h x_p, in N.
    pub fn current_yield_force_n(&self) -> f64 {
        self.yield_force_n + self.hardening_n_per_mm * self.plastic_set_mm
    }

    /// One step from the current state: the force, in N, and the new plastic set.
    fn step(&self, compression_mm: f64) -> (f64, f64) {
        let x = sanitize_compression(compression_mm);
        let (k, h) = (self.stiffness_n_per_mm, self.hardening_n_per_mm);
        let trial = k * (x - self.plastic_set_mm);
        let yield_n = self.current_yield_force_n();
        if trial > yield_n {
            let flow_mm = (trial - yield_n) / (k + h);
            (
                sanitize_output(yield_n + h * flow_mm),
                self.plastic_set_mm + flow_mm,
            )
        } else {
            (sanitize_output(trial), self.plastic_set_mm)
        }
    }
}

impl ObjectModel for ElastoplasticObject {
    fn advance(&mut self, _time_s: f64, _dt_s: f64, compression_mm: f64) -> f64 {
        let (force, set) = self.step(compression_mm);
        self.plastic_set_mm = set;
        force
    }

    fn boxed_clone(&self) -> Box<dyn ObjectModel> {
        Box::new(*self)
    }

    fn reset(&mut self) {
        self.plastic_set_mm = 0.0;
    }

    fn probe(&self, _time_s: f64, _dt_s: f64, compression_mm: f64) -> f64 {
        self.step(compression_mm).0
    }
}
