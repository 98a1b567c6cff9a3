//! The MiFREN baseline: a model-free fuzzy-rules emulated network adapted online
//! (Treesatayapun), the method the paper compares against.

use crate::{ControllerError, SettingError};
use adaptigrip_core::{Controller, Sample, Target};

/// Membership-function centres, in units of the input scale: NL, NS, Z, PS, PL.
const CENTRES: [f64; 5] = [-1.0, -0.5, 0.0, 0.5, 1.0];

/// Settings of [`Mifren`]; one set for every object (the baseline must not be tuned per
/// object). `validate` is called by [`Mifren::new`].
///
/// ```
/// let s = adaptigrip_controllers::MifrenSettings::default();
/// assert!(s.validate().is_ok());
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MifrenSettings {
    /// Control period T, in seconds.
    pub period_s: f64,
    /// Scale of the error input e, in newtons: the centres of NL..PL sit at
    /// -1, -0.5, 0, 0.5, 1 times this (the benchmark's force range is 1..6 N).
    pub error_scale_n: f64,
    /// Scale of the error change Δe = e(t) - e(t-T), in newtons.
    pub error_change_scale_n: f64,
    /// Velocity that the initial rule table commands for a full-scale error, in mm/s.
    pub initial_velocity_mm_s: f64,
    /// Learning rate γ of the consequent update, in (mm/s) per newton.
    pub learning_rate_mm_s_per_n: f64,
    /// Velocity command limit, in mm/s.
    pub max_velocity_mm_s: f64,
    /// Bound on every consequent parameter, in mm/s (keeps the adaptation bounded).
    pub max_consequent_mm_s: f64,
}

impl Default for MifrenSettings {
    fn default() -> Self {
        Self {
            period_s: 0.01,
            error_scale_n: 5.0,
            error_change_scale_n: 0.5,
            initial_velocity_mm_s: 10.0,
            learning_rate_mm_s_per_n: 5.0,
            max_velocity_mm_s: 100.0,
            max_consequent_mm_s: 200.0,
        }
    }
}

impl MifrenSettings {
    /// Checks every field; the error names the one that is wrong.
    ///
    /// ```
    /// let s = adaptigrip_controllers::MifrenSettings { error_scale_n: 0.0, ..Default::default() };
    /// assert!(s.validate().unwrap_err().to_string().contains("error_scale_n"));
    /// ```
    pub fn validate(&self) -> Result<(), ControllerError> {
        SettingError::require_positive("period_s", self.period_s)?;
        SettingError::require_positive("error_scale_n", self.error_scale_n)?;
        SettingError::require_positive("error_change_scale_n", self.error_change_scale_n)?;
        SettingError::require_non_negative("initial_velocity_mm_s", self.initial_velocity_mm_s)?;
        SettingError::require_non_negative(
            "learning_rate_mm_s_per_n",
            self.learning_rate_mm_s_per_n,
        )?;
        SettingError::require_positive("max_velocity_mm_s", self.max_velocity_mm_s)?;
        SettingError::require_positive("max_consequent_mm_s", self.max_consequent_mm_s)?;
        Ok(())
    }
}

/// MiFREN: a fuzzy-rules emulated network with 2 inputs × 5 membership functions = 25
/// rules whose consequents β_ij are adapted online. It ignores the stiffness estimate.
///
/// The reconstruction (the paper cites Treesatayapun and gives no equations):
/// - inputs e(t) = F_d - F and Δe(t) = e(t) - e(t-T), each normalised by its scale;
/// - five Gaussian membership functions per input (NL, NS, Z, PS, PL) centred at
///   -1, -0.5, 0, 0.5, 1 with width 0.25 (neighbours cross at 0.6), inputs saturated at ±1.5
///   so that an outer function always fires;
/// - normalised rule firing φ_ij = μ_i(e) μ_j(Δe) / Σ μ μ, so Σ φ = 1;
/// - output v_d = Σ β_ij φ_ij, limited to ±v_max;
/// - initial consequents from the human rule table "error positive → close, error growing →
///   close faster": β_ij = v_0 (c_i + 0.5 c_j);
/// - adaptation by the gradient law β ← β + γ e(t) φ(t-T): the error now is the
///   consequence of the rule firing that produced the previous command; the sign of the
///   plant gain is known (closing raises the force). Convergence of the law needs
///   γ ||φ||² k T < 2; with Σφ = 1, ||φ||² <= 1, and the stiffness bounded by the fingertip
///   (k < 8 N/mm), the default γ = 5 (mm/s)/N gives at most 0.4;
/// - consequents bounded to ±`max_consequent_mm_s`, and no adaptation on a step whose
///   command saturated (the projection keeps the parameters bounded).
///
/// One γ and one set of scales serve every object: the baseline is not tuned per object.
///
/// ```
/// use adaptigrip_core::{Controller, Sample, Target};
/// let mut m = adaptigrip_controllers::Mifren::new(Default::default()).unwrap();
/// let v = m.update(&Sample::new(0.0, 0.5, 0.0), &Target::now(1.0), 1.0);
/// assert!(v > 0.0); // force too low: close
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Mifren {
    settings: MifrenSettings,
    consequents_mm_s: [[f64; 5]; 5],
    previous_error_n: Option<f64>,
    previous_firing: Option<[[f64; 5]; 5]>,
    previous_saturated: bool,
}

impl Mifren {
    /// A controller with validated settings and the initial rule table.
    pub fn new(settings: MifrenSettings) -> Result<Self, ControllerError> {
        settings.validate()?;
        Ok(Self {
            settings,
            consequents_mm_s: Self::initial_table(&settings),
            previous_error_n: None,
            previous_firing: None,
            previous_saturated: false,
        })
    }

    fn initial_table(s: &MifrenSettings) -> [[f64; 5]; 5] {
        let mut table = [[0.0; 5]; 5];
        for (i, row) in table.iter_mut().enumerate() {
            for (j, beta) in row.iter_mut().enumerate() {
                *beta = s.initial_velocity_mm_s * (CENTRES[i] + 0.5 * CENTRES[j]);
            }
        }
        table
    }

    /// The 25 consequent parameters β_ij (row: error MF, column: error-change MF), in mm/s.
    pub fn consequents_mm_s(&self) -> &[[f64; 5]; 5] {
        &self.consequents_mm_s
    }

    /// Normalised rule firing for the (scaled, saturated) inputs.
    fn firing(e: f64, de: f64) -> [[f64; 5]; 5] {
        let membership = |x: f64| -> [f64; 5] {
            let x = x.clamp(-1.5, 1.5);
            let mut m = [0.0; 5];
            for (k, c) in CENTRES.iter().enumerate() {
                let d = (x - c) / 0.25;
                m[k] = libm::exp(-0.5 * d * d);
            }
            m
        };
        let (me, mde) = (membership(e), membership(de));
        let mut phi = [[0.0; 5]; 5];
        let mut total = 0.0;
        for i in 0..5 {
            for j in 0..5 {
                phi[i][j] = me[i] * mde[j];
                total += phi[i][j];
            }
        }
        // total > 0: inputs are saturated at ±1.5, where the outer function is exp(-2).
        for row in phi.iter_mut() {
            for p in row.iter_mut() {
                *p /= total;
            }
        }
        phi
    }
}

impl Controller for Mifren {
    fn update(&mut self, sample: &Sample, target: &Target<'_>, _stiffness_n_per_mm: f64) -> f64 {
        let error_n = target.force_n - sample.force_n;
        if !error_n.is_finite() {
            return 0.0;
        }
        let s = self.settings;
        // Adapt the rules that produced the previous command by the error they left.
        if let Some(phi) = self.previous_firing {
            if !self.previous_saturated {
                for (row, phi_row) in self.consequents_mm_s.iter_mut().zip(&phi) {
                    for (beta, p) in row.iter_mut().zip(phi_row) {
                        *beta = (*beta + s.learning_rate_mm_s_per_n * error_n * p)
                            .clamp(-s.max_consequent_mm_s, s.max_consequent_mm_s);
                    }
                }
            }
        }
        let change_n = self.previous_error_n.map(|e| error_n - e).unwrap_or(0.0);
        let phi = Self::firing(error_n / s.error_scale_n, change_n / s.error_change_scale_n);
        let mut command = 0.0;
        for (row, phi_row) in self.consequents_mm_s.iter().zip(&phi) {
            for (beta, p) in row.iter().zip(phi_row) {
                command += beta * p;
            }
        }
        self.previous_error_n = Some(error_n);
        self.previous_firing = Some(phi);
        self.previous_saturated = command.abs() >= s.max_velocity_mm_s;
        command.clamp(-s.max_velocity_mm_s, s.max_velocity_mm_s)
    }

    fn period_s(&self) -> Option<f64> {
        Some(self.settings.period_s)
    }

    fn reset(&mut self) {
        *self = Self {
            consequents_mm_s: Self::initial_table(&self.settings),
            previous_error_n: None,
            previous_firing: None,
            previous_saturated: false,
            ..*self
        };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn firing_is_normalised_and_peaks_at_the_centre() {
        let phi = Mifren::firing(0.0, 0.0);
        let total: f64 = phi.iter().flatten().sum();
        assert!((total - 1.0).abs() < 1e-12);
        let max = phi.iter().flatten().cloned().fold(0.0, f64::max);
        assert_eq!(phi[2][2], max); // Z x Z fires most at the origin
        let far = Mifren::firing(f64::MAX, -1e9);
        assert!((far.iter().flatten().sum::<f64>() - 1.0).abs() < 1e-12);
        assert!(far[4][0] > 0.9);
    }

    #[test]
    fn adapts_toward_closing_when_force_stays_low() {
        let mut m = Mifren::new(MifrenSettings::default()).unwrap();
        let s = Sample::new(0.0, 0.0, 0.0);
        let first = m.update(&s, &Target::now(0.5), 1.0);
        let mut last = first;
        for _ in 0..100 {
            last = m.update(&s, &Target::now(0.5), 1.0);
        }
        assert!(last > first, "{first} -> {last}");
    }

    #[test]
    fn command_is_bounded_and_nan_safe() {
        let mut m = Mifren::new(MifrenSettings::default()).unwrap();
        for i in 0..10_000 {
            let f = if i % 7 == 0 {
                f64::NAN
            } else {
                (i % 13) as f64 * 1e6
            };
            let v = m.update(&Sample::new(0.0, f, 0.0), &Target::now(1.0), 1.0);
            assert!(v.is_finite() && v.abs() <= 100.0);
        }
        assert!(m
            .consequents_mm_s()
            .iter()
            .flatten()
            .all(|b| b.abs() <= 200.0));
    }
}
