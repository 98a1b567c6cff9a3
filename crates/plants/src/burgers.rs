//! The Burgers model: a Maxwell element in series with a Kelvin-Voigt element (instantaneous
//! elasticity, delayed elasticity and unbounded creep).

use crate::physical::{
    check_parameter, mean_decay, sanitize_compression, sanitize_output, sanitize_step,
};
use crate::{ObjectModel, PlantsError};

/// The Burgers model: a Maxwell element (spring k_M, dashpot c_M) in series with a
/// Kelvin-Voigt element (spring k_K parallel to dashpot c_K). All three carry the same force
/// F; their deformations add up to the surface deformation:
///
/// u = F / k_M + x_D + x_K,   c_M x_D' = F,   k_K x_K + c_K x_K' = F.
///
/// Under a constant force F0 from rest it creeps as
/// x(t) = F0 / k_M + F0 t / c_M + F0 / k_K (1 - e^{-t k_K / c_K}); the Maxwell dashpot's
/// flow x_D is permanent (it never recovers).
///
/// **The position-driven step, in closed form.** Given the compression x at the end of the
/// step, the step finds F such that the deformations add up to x, integrating both internal
/// states exactly for a force linear in time over the step (from F_prev to F). With
/// lambda = k_K / c_K, b = e^{-lambda dt} and p = (1 - b) / (lambda dt) (p = 1 for dt = 0):
///
/// - Maxwell dashpot (trapezoid, exact for linear F): x_D = x_D,prev + dt (F_prev + F) / (2 c_M)
/// - Kelvin element (exact): x_K = x_K,prev b + (F_prev (p - b) + F (1 - p)) / k_K
/// - Maxwell spring: F / k_M
///
/// Their sum is linear in F, x = C F + R, with compliance
/// C = 1 / k_M + dt / (2 c_M) + (1 - p) / k_K > 0 and
/// R = x_D,prev + dt F_prev / (2 c_M) + x_K,prev b + F_prev (p - b) / k_K, so
///
/// F = (x - R) / C.
///
/// It is increasing in x (1 / C is also the incremental one-period stiffness the plant
/// probes), exact under constant force for any dt, and second-order accurate in dt along a
/// prescribed x(t). A step with `dt_s` = 0 is an instantaneous change (F jumps by k_M dx).
///
/// Contact is unilateral ([`physical`](crate::physical)): when x <= R the finger has left the
/// surface; F = 0 and the internal states take the same step with F = 0 at its end (the force
/// released linearly over the step), R being the free surface position at the end of the step.
///
/// ```
/// use adaptigrip_plants::{BurgersObject, ObjectModel};
/// let (k_m, c_m, k_k, c_k) = (4.0, 2.0, 1.0, 0.5);
/// let mut o = BurgersObject::new(k_m, c_m, k_k, c_k).unwrap();
/// let f0 = 1.0;
/// assert_eq!(o.advance(0.0, 0.0, f0 / k_m), f0); // instantaneous elasticity
/// // Holding F0 for 1 s needs the creep law's compression.
/// for n in 1..=100 {
///     let t = n as f64 * 0.01;
///     let x = f0 / k_m + f0 * t / c_m + f0 / k_k * (1.0 - (-t * k_k / c_k).exp());
///     assert!((o.advance(t, 0.01, x) - f0).abs() < 1e-9);
/// }
/// assert!((o.dashpot_flow_mm() - f0 * 1.0 / c_m).abs() < 1e-12);
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BurgersObject {
    k_maxwell_n_per_mm: f64,
    c_maxwell_n_s_per_mm: f64,
    k_kelvin_n_per_mm: f64,
    c_kelvin_n_s_per_mm: f64,
    /// The force at the end of the last step, in N.
    force_n: f64,
    /// The Maxwell dashpot's flow x_D, in mm.
    dashpot_mm: f64,
    /// The Kelvin element's deformation x_K, in mm.
    kelvin_mm: f64,
}

impl BurgersObject {
    /// A Burgers body of Maxwell spring `k_maxwell_n_per_mm` (N/mm), Maxwell dashpot
    /// `c_maxwell_n_s_per_mm` (N s/mm), Kelvin spring `k_kelvin_n_per_mm` (N/mm) and Kelvin
    /// dashpot `c_kelvin_n_s_per_mm` (N s/mm), each finite and in [1e-9, 1e9], untouched.
    pub fn new(
        k_maxwell_n_per_mm: f64,
        c_maxwell_n_s_per_mm: f64,
        k_kelvin_n_per_mm: f64,
        c_kelvin_n_s_per_mm: f64,
    ) -> Result<Self, PlantsError> {
        check_parameter("k_maxwell_n_per_mm", k_maxwell_n_per_mm)?;
        check_parameter("c_maxwell_n_s_per_mm", c_maxwell_n_s_per_mm)?;
        check_parameter("k_kelvin_n_per_mm", k_kelvin_n_per_mm)?;
        check_parameter("c_kelvin_n_s_per_mm", c_kelvin_n_s_per_mm)?;
        Ok(Self {
            k_maxwell_n_per_mm,
            c_maxwell_n_s_per_mm,
            k_kelvin_n_per_mm,
            c_kelvin_n_s_per_mm,
            force_n: 0.0,
            dashpot_mm: 0.0,
            kelvin_mm: 0.0,
        })
    }

    /// The Kelvin element's retardation time c_K / k_K, in seconds.
    pub fn retardation_time_s(&self) -> f64 {
        self.c_kelvin_n_s_per_mm / self.k_kelvin_n_per_mm
    }

    /// The Maxwell dashpot's accumulated flow x_D (permanent deformation), in mm.
    pub fn dashpot_flow_mm(&self) -> f64 {
        self.dashpot_mm
    }

    /// The Kelvin element's deformation x_K at the end of the last step, in mm.
    pub fn kelvin_deformation_mm(&self) -> f64 {
        self.kelvin_mm
    }

    /// The surface deformation F / k_M + x_D + x_K at the end of the last step, in mm.
    pub fn surface_deformation_mm(&self) -> f64 {
        self.force_n / self.k_maxwell_n_per_mm + self.dashpot_mm + self.kelvin_mm
    }

    /// One step from the current state: the new (F, x_D, x_K).
    fn step(&self, dt_s: f64, compression_mm: f64) -> (f64, f64, f64) {
        let dt = sanitize_step(dt_s);
        let x = sanitize_compression(compression_mm);
        let (k_m, c_m) = (self.k_maxwell_n_per_mm, self.c_maxwell_n_s_per_mm);
        let (k_k, c_k) = (self.k_kelvin_n_per_mm, self.c_kelvin_n_s_per_mm);
        let f_prev = self.force_n;
        let y = dt * k_k / c_k;
        let b = (-y).exp();
        let p = mean_decay(y);
        let p_minus_b = (p - b).max(0.0);
        let one_minus_p = (1.0 - p).max(0.0);
        let half_step = 0.5 * dt / c_m;
        let compliance = 1.0 / k_m + half_step + one_minus_p / k_k;
        let rest_mm =
            self.dashpot_mm + half_step * f_prev + self.kelvin_mm * b + f_prev * p_minus_b / k_k;
        let force = (x - rest_mm) / compliance;
        let force = if x > 0.0 && force > 0.0 {
            sanitize_output(force)
        } else {
            0.0
        };
        let dashpot_mm = self.dashpot_mm + half_step * (f_prev + force);
        let kelvin_mm = self.kelvin_mm * b + (f_prev * p_minus_b + force * one_minus_p) / k_k;
        (force, dashpot_mm, kelvin_mm)
    }
}

impl ObjectModel for BurgersObject {
    fn advance(&mut self, _time_s: f64, dt_s: f64, compression_mm: f64) -> f64 {
        let (force, dashpot, kelvin) = self.step(dt_s, compression_mm);
        self.force_n = force;
        self.dashpot_mm = dashpot;
        self.kelvin_mm = kelvin;
        force
    }

    fn boxed_clone(&self) -> Box<dyn ObjectModel> {
        Box::new(*self)
    }

    fn reset(&mut self) {
        self.force_n = 0.0;
        self.dashpot_mm = 0.0;
        self.kelvin_mm = 0.0;
    }

    fn probe(&self, _time_s: f64, dt_s: f64, compression_mm: f64) -> f64 {
        self.step(dt_s, compression_mm).0
    }
}
