//! The standard linear solid (Zener model, Maxwell form): stress relaxation to a finite
//! stiffness.

use crate::physical::{
    check_parameter, mean_decay, sanitize_compression, sanitize_output, sanitize_step,
};
use crate::{ObjectModel, PlantsError};

/// The standard linear solid in Maxwell form: a spring k_inf in parallel with a Maxwell arm
/// (spring k_m in series with a dashpot c), relaxation time tau = c / k_m.
///
/// With u the surface deformation and s the Maxwell spring's elongation,
/// F = k_inf u + k_m s and s' = u' - s / tau. The step integrates s **exactly** for a
/// deformation linear in time over the step (from u_prev to x): with a = e^{-dt/tau} and
/// g = (1 - a) tau / dt (g = 1 for dt = 0),
///
/// s = s_prev a + (x - u_prev) g,    F = k_inf x + k_m s,
///
/// so the result does not depend on dt beyond that linear-interpolation assumption: a step
/// held for n steps relaxes as F = (k_inf + k_m e^{-t/tau}) x0, and a constant rate r from
/// rest gives F = k_inf r t + c r (1 - e^{-t/tau}), for any dt. A step with `dt_s` = 0 is an
/// instantaneous change (F jumps by (k_inf + k_m) dx). dF/dx = k_inf + k_m g > 0, and
/// k_inf + k_m g is also the incremental one-period stiffness the plant probes.
///
/// Contact is unilateral ([`physical`](crate::physical)): when that F would be <= 0 (or
/// x <= 0) the object has separated, F = 0, the springs relax instantly (massless) and the
/// dashpot creeps back exactly under F = 0: its extension x_d = u - s decays as
/// e^{-dt/tau_free} with tau_free = c (k_inf + k_m) / (k_inf k_m), and the free surface is at
/// u = k_m x_d / (k_inf + k_m).
///
/// ```
/// use adaptigrip_plants::{ObjectModel, StandardLinearSolid};
/// let (k_inf, k_m, c) = (1.0, 3.0, 0.3); // tau = 0.1 s
/// let mut o = StandardLinearSolid::new(k_inf, k_m, c).unwrap();
/// assert_eq!(o.advance(0.0, 0.0, 0.5), (k_inf + k_m) * 0.5); // instantaneous step in x
/// let mut f = 0.0;
/// for n in 1..=10 {
///     f = o.advance(n as f64 * 0.01, 0.01, 0.5);
/// }
/// let expected = (k_inf + k_m * (-0.1f64 / 0.1).exp()) * 0.5; // relaxed for 0.1 s
/// assert!((f - expected).abs() < 1e-12);
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StandardLinearSolid {
    k_inf_n_per_mm: f64,
    k_maxwell_n_per_mm: f64,
    damping_n_s_per_mm: f64,
    /// Surface deformation u at the end of the last step, in mm.
    surface_mm: f64,
    /// Elongation s of the Maxwell spring at the end of the last step, in mm.
    maxwell_spring_mm: f64,
}

impl StandardLinearSolid {
    /// A standard linear solid of equilibrium spring `k_inf_n_per_mm` (N/mm), Maxwell spring
    /// `k_maxwell_n_per_mm` (N/mm) and Maxwell dashpot `damping_n_s_per_mm` (N s/mm), each
    /// finite and in [1e-9, 1e9], untouched.
    pub fn new(
        k_inf_n_per_mm: f64,
        k_maxwell_n_per_mm: f64,
        damping_n_s_per_mm: f64,
    ) -> Result<Self, PlantsError> {
        check_parameter("k_inf_n_per_mm", k_inf_n_per_mm)?;
        check_parameter("k_maxwell_n_per_mm", k_maxwell_n_per_mm)?;
        check_parameter("damping_n_s_per_mm", damping_n_s_per_mm)?;
        Ok(Self {
            k_inf_n_per_mm,
            k_maxwell_n_per_mm,
            damping_n_s_per_mm,
            surface_mm: 0.0,
            maxwell_spring_mm: 0.0,
        })
    }

    /// The relaxation time tau = c / k_m, in seconds.
    pub fn relaxation_time_s(&self) -> f64 {
        self.damping_n_s_per_mm / self.k_maxwell_n_per_mm
    }

    /// The creep (retardation) time under constant force, c (k_inf + k_m) / (k_inf k_m), in
    /// seconds: x(t) = F0 / k_inf - F0 k_m / (k_inf (k_inf + k_m)) e^{-t / that}.
    pub fn creep_time_s(&self) -> f64 {
        let (k_inf, k_m) = (self.k_inf_n_per_mm, self.k_maxwell_n_per_mm);
        self.damping_n_s_per_mm * (k_inf + k_m) / (k_inf * k_m)
    }

    /// The instantaneous stiffness k_inf + k_m, in N/mm.
    pub fn instantaneous_stiffness(&self) -> f64 {
        self.k_inf_n_per_mm + self.k_maxwell_n_per_mm
    }

    /// The relaxed (equilibrium) stiffness k_inf, in N/mm.
    pub fn relaxed_stiffness(&self) -> f64 {
        self.k_inf_n_per_mm
    }

    /// The surface deformation u at the end of the last step, in mm.
    pub fn surface_deformation_mm(&self) -> f64 {
        self.surface_mm
    }

    /// The force carried by the Maxwell arm at the end of the last step, k_m s, in N.
    pub fn maxwell_force_n(&self) -> f64 {
        self.k_maxwell_n_per_mm * self.maxwell_spring_mm
    }

    /// One step from the current state: the force, in N, and the new (u, s).
    fn step(&self, dt_s: f64, compression_mm: f64) -> (f64, f64, f64) {
        let dt = sanitize_step(dt_s);
        let x = sanitize_compression(compression_mm);
        let (k_inf, k_m, c) = (
            self.k_inf_n_per_mm,
            self.k_maxwell_n_per_mm,
            self.damping_n_s_per_mm,
        );
        let y = dt * k_m / c;
        let a = (-y).exp();
        let g = mean_decay(y);
        let s = self.maxwell_spring_mm * a + (x - self.surface_mm) * g;
        let force = k_inf * x + k_m * s;
        if x > 0.0 && force > 0.0 {
            return (sanitize_output(force), x, s);
        }
        // Separated: springs relax at once, the dashpot creeps back under F = 0.
        let dashpot_mm = self.surface_mm - self.maxwell_spring_mm;
        let dashpot_mm = dashpot_mm * (-dt * k_inf * k_m / (c * (k_inf + k_m))).exp();
        let surface_mm = k_m * dashpot_mm / (k_inf + k_m);
        (0.0, surface_mm, surface_mm - dashpot_mm)
    }
}

impl ObjectModel for StandardLinearSolid {
    fn advance(&mut self, _time_s: f64, dt_s: f64, compression_mm: f64) -> f64 {
        let (force, surface, spring) = self.step(dt_s, compression_mm);
        self.surface_mm = surface;
        self.maxwell_spring_mm = spring;
        force
    }

    fn boxed_clone(&self) -> Box<dyn ObjectModel> {
        Box::new(*self)
    }

    fn reset(&mut self) {
        self.surface_mm = 0.0;
        self.maxwell_spring_mm = 0.0;
    }

    fn probe(&self, _time_s: f64, dt_s: f64, compression_mm: f64) -> f64 {
        self.step(dt_s, compression_mm).0
    }
}
