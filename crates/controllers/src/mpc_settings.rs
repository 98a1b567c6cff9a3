//! The MPC's settings and the rules both of its solvers share: clarabel's on the host
//! ([`crate::Mpc`]) and the active-set one that also runs on the device
//! ([`crate::ActiveSetMpc`]).

use crate::{ControllerError, SettingError};

/// A measured force beyond this many times `max_force_n` (either sign) is clipped to it for the
/// prediction; the command is the fastest opening (or closing) either way, and the QP stays
/// well scaled.
pub(crate) const FORCE_CLIP_FACTOR: f64 = 10.0;

/// Settings of the MPC ([`crate::Mpc`], [`crate::ActiveSetMpc`]); `validate` is called by
/// their `new`.
///
/// The cost is dimensionless: each weight carries the inverse unit of the squared quantity it
/// weighs. With the defaults, a 1 N force error costs as much as a 1000 mm/s velocity or a
/// 316 mm/s velocity change per period, so the controller is close to deadbeat on stiff
/// objects and limited by `max_velocity_mm_s` on soft ones.
///
/// ```
/// let s = adaptigrip_controllers::MpcSettings::default();
/// assert_eq!(s.horizon_steps, 20);
/// assert_eq!(s.max_velocity_mm_s, 100.0);
/// assert!(s.validate().is_ok());
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MpcSettings {
    /// Control period T, in seconds.
    pub period_s: f64,
    /// Prediction horizon N, in periods (also the preview the controller asks for).
    pub horizon_steps: usize,
    /// Weight w_F on each squared force error (F_{i+1} - F_d,i+1)², in 1/N².
    pub force_weight_per_n2: f64,
    /// Weight w_v on each squared velocity v_i², in s²/mm².
    pub velocity_weight_s2_per_mm2: f64,
    /// Weight w_dv on each squared velocity change (v_i - v_{i-1})², in s²/mm².
    pub velocity_change_weight_s2_per_mm2: f64,
    /// Velocity command limit v_max, in mm/s (the actuator's saturation).
    pub max_velocity_mm_s: f64,
    /// Largest velocity change from one period to the next, dv_max, in mm/s per period.
    pub max_velocity_change_mm_s: f64,
    /// Force limit F_max on the predicted force, in N; targets above it are clipped to it.
    pub max_force_n: f64,
    /// Linear penalty on the predicted force's excess over `max_force_n`, per N of excess.
    /// Large enough that the soft limit is exact whenever it can be met.
    pub force_limit_penalty_per_n: f64,
    /// Smallest stiffness estimate used in the prediction, in N/mm (smaller ones are raised).
    pub min_stiffness_n_per_mm: f64,
    /// Largest stiffness estimate used in the prediction, in N/mm (larger ones are lowered).
    pub max_stiffness_n_per_mm: f64,
    /// Interior-point iteration limit of one solve.
    pub max_solver_iterations: u32,
    /// Wall-clock limit of one solve, in seconds (infinity for none).
    pub solver_time_limit_s: f64,
}

impl Default for MpcSettings {
    fn default() -> Self {
        Self {
            period_s: 0.01,
            horizon_steps: 20,
            force_weight_per_n2: 1.0,
            velocity_weight_s2_per_mm2: 1e-6,
            velocity_change_weight_s2_per_mm2: 1e-5,
            max_velocity_mm_s: 100.0,
            max_velocity_change_mm_s: 50.0,
            max_force_n: 20.0,
            force_limit_penalty_per_n: 1e3,
            min_stiffness_n_per_mm: 1e-3,
            max_stiffness_n_per_mm: 1e3,
            max_solver_iterations: 50,
            solver_time_limit_s: 0.01,
        }
    }
}

impl MpcSettings {
    /// Checks every field; the error names the one that is wrong.
    ///
    /// ```
    /// let s = adaptigrip_controllers::MpcSettings { horizon_steps: 0, ..Default::default() };
    /// assert!(s.validate().unwrap_err().to_string().contains("horizon_steps"));
    /// ```
    pub fn validate(&self) -> Result<(), ControllerError> {
        let non_negative = |v: f64| v.is_finite() && v >= 0.0;
        SettingError::require_positive("period_s", self.period_s)?;
        SettingError::require(
            (1..=1000).contains(&self.horizon_steps),
            "horizon_steps",
            self.horizon_steps as f64,
            "must be in 1..=1000",
        )?;
        SettingError::require_positive("force_weight_per_n2", self.force_weight_per_n2)?;
        SettingError::require(
            non_negative(self.velocity_weight_s2_per_mm2),
            "velocity_weight_s2_per_mm2",
            self.velocity_weight_s2_per_mm2,
            "must be finite and >= 0",
        )?;
        SettingError::require(
            non_negative(self.velocity_change_weight_s2_per_mm2),
            "velocity_change_weight_s2_per_mm2",
            self.velocity_change_weight_s2_per_mm2,
            "must be finite and >= 0",
        )?;
        SettingError::require_positive("max_velocity_mm_s", self.max_velocity_mm_s)?;
        SettingError::require_positive("max_velocity_change_mm_s", self.max_velocity_change_mm_s)?;
        SettingError::require_positive("max_force_n", self.max_force_n)?;
        SettingError::require_positive(
            "force_limit_penalty_per_n",
            self.force_limit_penalty_per_n,
        )?;
        SettingError::require_positive("min_stiffness_n_per_mm", self.min_stiffness_n_per_mm)?;
        SettingError::require(
            self.max_stiffness_n_per_mm.is_finite()
                && self.max_stiffness_n_per_mm >= self.min_stiffness_n_per_mm,
            "max_stiffness_n_per_mm",
            self.max_stiffness_n_per_mm,
            "must be finite and >= min_stiffness_n_per_mm",
        )?;
        SettingError::require(
            self.max_solver_iterations >= 1,
            "max_solver_iterations",
            f64::from(self.max_solver_iterations),
            "must be >= 1",
        )?;
        SettingError::require(
            self.solver_time_limit_s > 0.0,
            "solver_time_limit_s",
            self.solver_time_limit_s,
            "must be > 0 (infinity for none)",
        )?;
        Ok(())
    }
}

impl MpcSettings {
    /// The command of a period whose plan is unusable: the previous command moved by at
    /// most dv_max toward 0, or toward -v_max (opening) when the measured force is at or
    /// above F_max.
    ///
    /// ```
    /// let s = adaptigrip_controllers::MpcSettings::default();
    /// assert_eq!(s.safe_command_mm_s(80.0, 1.0), 30.0); // 50 mm/s per period toward rest
    /// assert_eq!(s.safe_command_mm_s(0.0, 25.0), -50.0); // over F_max: open
    /// ```
    pub fn safe_command_mm_s(&self, previous_command_mm_s: f64, force_n: f64) -> f64 {
        let goal = if force_n >= self.max_force_n {
            -self.max_velocity_mm_s
        } else {
            0.0
        };
        self.bounded_command_mm_s(previous_command_mm_s, goal)
    }

    /// `planned_mm_s` moved into the bounds: within dv_max of the previous command and
    /// within ±v_max (a solver meets them to its tolerance; the command meets them exactly).
    ///
    /// ```
    /// let s = adaptigrip_controllers::MpcSettings::default();
    /// assert_eq!(s.bounded_command_mm_s(10.0, 70.0), 60.0);
    /// assert_eq!(s.bounded_command_mm_s(90.0, 140.0), 100.0);
    /// ```
    pub fn bounded_command_mm_s(&self, previous_command_mm_s: f64, planned_mm_s: f64) -> f64 {
        let step = self.max_velocity_change_mm_s;
        planned_mm_s
            .clamp(previous_command_mm_s - step, previous_command_mm_s + step)
            .clamp(-self.max_velocity_mm_s, self.max_velocity_mm_s)
    }

    /// Whether a period's inputs can be planned on: a finite force, a finite positive k̂ and
    /// a finite target over the horizon.
    pub(crate) fn usable(
        &self,
        force_n: f64,
        target: &adaptigrip_core::Target<'_>,
        k: f64,
    ) -> bool {
        force_n.is_finite()
            && k.is_finite()
            && k > 0.0
            && (0..=self.horizon_steps).all(|i| target.force_at_step_n(i).is_finite())
    }
}
