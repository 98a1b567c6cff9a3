//! A linear Kalman filter on the object's compliance and drift.

use crate::{EstimatorError, SettingError};
use adaptigrip_core::{Sample, StiffnessEstimator};
use nalgebra::{Matrix2, RowVector2, Vector2};

/// Raw increments are implausible only if no compliance in [c_lo / 2, 2 c_hi] explains them:
/// the factor keeps a mild violation of the clamp range (a momentarily stiffer object) from
/// being taken for a sensor spike.
const PLAUSIBILITY_MARGIN: f64 = 2.0;
/// Floor on the standard deviation of c, relative to ĉ (keeps P positive definite).
const MIN_RELATIVE_COMPLIANCE_STD: f64 = 1e-6;
/// Floor on the variance of d, in (mm per period)².
const MIN_DRIFT_VARIANCE: f64 = 1e-24;
/// Floor on the measurement variance R, in mm².
const MIN_MEASUREMENT_VARIANCE: f64 = 1e-24;
/// |d̂| is clamped to this many prior standard deviations of d.
const MAX_DRIFT_SIGMAS: f64 = 100.0;
/// Largest correlation between c and d that P may carry (keeps P positive definite).
const MAX_CORRELATION: f64 = 0.999;

/// Settings of [`Kalman`]. `validate` is called by [`Kalman::new`].
///
/// ```
/// let s = adaptigrip_estimators::KalmanSettings::default();
/// assert_eq!(s.max_stiffness_n_per_mm, 8.0);
/// assert!(s.validate().is_ok());
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct KalmanSettings {
    /// k̂ before the first update, in N/mm (the prior compliance is its inverse).
    pub initial_stiffness_n_per_mm: f64,
    /// Prior standard deviation of the compliance, relative to the prior compliance (the
    /// default 10 puts every compliance of the default clamp range within 2σ of the prior).
    pub initial_relative_uncertainty: f64,
    /// Standard deviation of the random-walk step of c per period, relative to ĉ: how fast
    /// the filter lets k change (0.005: about 5 % per √s at 100 Hz).
    pub compliance_process_noise_per_period: f64,
    /// Standard deviation of the random-walk step of c per newton of smoothed force change,
    /// relative to ĉ: how fast the filter lets k vary with F on a nonlinear object.
    pub compliance_process_noise_per_n: f64,
    /// Prior standard deviation of the drift d, in mm per period (small on purpose: at a
    /// constant loading rate c ΔF and d cannot be told apart, and force noise pushes a loose
    /// d along that ridge; d̂ is also clamped to ±100 times this).
    pub initial_drift_uncertainty_mm_per_period: f64,
    /// Standard deviation of the random-walk step of d per period, in mm per period.
    pub drift_process_noise_mm_per_period: f64,
    /// Standard deviation of the noise on one raw position increment, in mm (about the
    /// encoder quantum).
    pub position_noise_mm: f64,
    /// Standard deviation of the force sensor's white noise, in N.
    pub force_noise_n: f64,
    /// Lower clamp on k̂, in N/mm (the compliance is clamped to at most its inverse).
    pub min_stiffness_n_per_mm: f64,
    /// Upper clamp on k̂, in N/mm (the fingertip stiffness bounds the equivalent object).
    pub max_stiffness_n_per_mm: f64,
    /// Smoothed force change per period below which the period carries no information on
    /// c, in N: the filter then only predicts (no measurement update at all).
    pub min_force_change_n: f64,
    /// Weight α in (0, 1] of the exponential smoothing applied alike to F and x before
    /// differencing (1: raw samples); it cuts the force noise in ΔF, which biases c low.
    pub smoothing: f64,
    /// Threshold on the normalized innovation squared ν²/S above which a measurement is
    /// rejected (16: a 4σ gate); also the threshold of the raw-spike check.
    pub innovation_gate: f64,
    /// After this many rejected periods in a row the filter blames itself, not the data: it
    /// lets implausible increments through, or widens P and takes the gated measurement.
    pub max_rejected_periods: u32,
}

impl Default for KalmanSettings {
    fn default() -> Self {
        Self {
            initial_stiffness_n_per_mm: 1.0,
            initial_relative_uncertainty: 10.0,
            compliance_process_noise_per_period: 0.005,
            compliance_process_noise_per_n: 1.0,
            initial_drift_uncertainty_mm_per_period: 0.0002,
            drift_process_noise_mm_per_period: 1e-6,
            position_noise_mm: 0.001,
            force_noise_n: 0.02,
            min_stiffness_n_per_mm: 0.05,
            max_stiffness_n_per_mm: 8.0,
            min_force_change_n: 0.01,
            smoothing: 0.1,
            innovation_gate: 16.0,
            max_rejected_periods: 20,
        }
    }
}

impl KalmanSettings {
    /// Checks every field; the error names the one that is wrong.
    ///
    /// ```
    /// let s = adaptigrip_estimators::KalmanSettings { smoothing: 0.0, ..Default::default() };
    /// assert!(s.validate().unwrap_err().to_string().contains("smoothing"));
    /// ```
    pub fn validate(&self) -> Result<(), EstimatorError> {
        SettingError::require_positive("min_stiffness_n_per_mm", self.min_stiffness_n_per_mm)?;
        SettingError::require(
            self.max_stiffness_n_per_mm.is_finite()
                && self.max_stiffness_n_per_mm > self.min_stiffness_n_per_mm,
            "max_stiffness_n_per_mm",
            self.max_stiffness_n_per_mm,
            "must be finite and > min_stiffness_n_per_mm",
        )?;
        SettingError::require(
            self.initial_stiffness_n_per_mm >= self.min_stiffness_n_per_mm
                && self.initial_stiffness_n_per_mm <= self.max_stiffness_n_per_mm,
            "initial_stiffness_n_per_mm",
            self.initial_stiffness_n_per_mm,
            "must lie within [min_stiffness_n_per_mm, max_stiffness_n_per_mm]",
        )?;
        SettingError::require(
            self.initial_relative_uncertainty.is_finite()
                && self.initial_relative_uncertainty > 0.0,
            "initial_relative_uncertainty",
            self.initial_relative_uncertainty,
            "must be finite and > 0",
        )?;
        let non_negative = [
            (
                "compliance_process_noise_per_period",
                self.compliance_process_noise_per_period,
            ),
            (
                "compliance_process_noise_per_n",
                self.compliance_process_noise_per_n,
            ),
            (
                "initial_drift_uncertainty_mm_per_period",
                self.initial_drift_uncertainty_mm_per_period,
            ),
            (
                "drift_process_noise_mm_per_period",
                self.drift_process_noise_mm_per_period,
            ),
            ("position_noise_mm", self.position_noise_mm),
            ("force_noise_n", self.force_noise_n),
            ("min_force_change_n", self.min_force_change_n),
        ];
        for (setting, value) in non_negative {
            SettingError::require(
                value.is_finite() && value >= 0.0,
                setting,
                value,
                "must be finite and >= 0",
            )?;
        }
        SettingError::require(
            self.smoothing > 0.0 && self.smoothing <= 1.0,
            "smoothing",
            self.smoothing,
            "must be in (0, 1]",
        )?;
        SettingError::require_positive("innovation_gate", self.innovation_gate)?;
        SettingError::require(
            self.max_rejected_periods >= 1,
            "max_rejected_periods",
            f64::from(self.max_rejected_periods),
            "must be >= 1",
        )?;
        Ok(())
    }

    /// Smallest compliance, 1 / max stiffness, in mm/N.
    fn min_compliance(&self) -> f64 {
        1.0 / self.max_stiffness_n_per_mm
    }

    /// Largest compliance, 1 / min stiffness, in mm/N.
    fn max_compliance(&self) -> f64 {
        1.0 / self.min_stiffness_n_per_mm
    }
}

/// A linear Kalman filter on the compliance c = 1/k (mm/N) and the drift d (mm per period)
/// of the paper's model x = ∫ dF / k + C(t), written out on nalgebra's static 2×2 types
/// (allocation-free, `no_std`). State x̂ = [ĉ, d̂]ᵀ, covariance P.
///
/// **Measurement.** F and x are smoothed alike, F̃ ← F̃ + α (F - F̃), x̃ ← x̃ + α (x - x̃)
/// (α = `smoothing`; one linear filter on both sides keeps Δx = c ΔF + d), and each period's
/// increments give z = Δx̃ = H [c, d]ᵀ + v, H = [ΔF̃, 1], with
/// R = α²/(2 - α) · (σ_x² + ĉ² · 2σ_F²): σ_x the position-increment noise, 2σ_F² the
/// variance of a raw force difference, propagated through ĉ, and α²/(2 - α) the variance
/// ratio of smoothed to raw increments of white noise (1 for α = 1). The smoothing matters:
/// noise in ΔF (the regressor) biases ĉ low, by 2σ_F²/ΔF² on raw increments (a factor 2 at
/// the benchmark's 2.5 N/s ramp), by 1 % after smoothing with α = 0.1.
///
/// **Prediction.** A random walk: x̂ unchanged, P ← P + Q,
/// Q = diag(ĉ² (q_t² + (q_F ΔF̃)²), q_d²) with q_t = `compliance_process_noise_per_period`,
/// q_F = `compliance_process_noise_per_n`, q_d = `drift_process_noise_mm_per_period`: the
/// compliance noise is relative to ĉ (k is tracked in relative terms at any stiffness) and
/// grows with the force change (the stiffness of a nonlinear object changes with F).
///
/// **Update**, only when |ΔF̃| ≥ `min_force_change_n`; below it the period only predicts
/// (the c-row carries no information, and updating d alone would learn the finger's motion
/// out of contact as drift): ν = z - H x̂, S = H P Hᵀ + R, K = P Hᵀ / S, x̂ ← x̂ + K ν,
/// P ← (I - K H) P (I - K H)ᵀ + K R Kᵀ (Joseph form). Then P is symmetrized, its variances
/// floored (and capped at the widened values below) and the c–d correlation kept under 1, ĉ
/// is clamped to [1/k_max, 1/k_min] and d̂ to ±100 prior σ of d. Output k̂ = 1/ĉ.
///
/// **Robustness.** A sample with a non-finite F or x is ignored (state untouched). A raw
/// increment that no compliance in [1/(2 k_max), 2/k_min] explains within the gate (a
/// spike, or the jump back from one) is kept out of the smoother, which restarts at the next
/// plausible sample. A measurement with ν²/S > `innovation_gate` is rejected. Either kind of
/// rejection, `max_rejected_periods` times in a row, makes the filter blame itself rather
/// than the data: implausible increments are let through (an object stiffer than the clamp
/// range; the clamp then holds k̂ at k_max), and for gated innovations P is widened (σ_c to
/// half the clamp range, d to its prior) and the measurement taken. If the state ever
/// becomes non-finite the filter returns to its prior. The sample's time is not used: the
/// filter assumes one sample per control period.
///
/// ```
/// use adaptigrip_core::{Sample, StiffnessEstimator};
/// use adaptigrip_estimators::{Kalman, KalmanSettings};
/// let mut kalman = Kalman::new(KalmanSettings::default()).unwrap();
/// let mut k = 0.0;
/// for i in 0..300 {
///     // A spring of 2.5 N/mm pressed at a varying speed.
///     let x = 0.01 * i as f64 + 0.1 * (0.05 * i as f64).sin();
///     k = kalman.update(&Sample::new(0.01 * i as f64, 2.5 * x, x));
/// }
/// assert!((k - 2.5).abs() < 0.025);
/// ```
#[derive(Clone, Debug)]
pub struct Kalman {
    settings: KalmanSettings,
    /// [c in mm/N, d in mm per period].
    state: Vector2<f64>,
    covariance: Matrix2<f64>,
    /// The last finite raw sample (F in N, x in mm).
    last_raw: Option<(f64, f64)>,
    /// The smoothed (F̃ in N, x̃ in mm); `None` restarts the smoother at the next sample.
    smoothed: Option<(f64, f64)>,
    rejected_periods: u32,
    implausible_periods: u32,
    /// Σ ν²/S and the count, over every measurement update tried since the last reset.
    nis_sum: f64,
    nis_count: u64,
}

impl Kalman {
    /// An estimator with validated settings.
    pub fn new(settings: KalmanSettings) -> Result<Self, EstimatorError> {
        settings.validate()?;
        Ok(Self {
            settings,
            state: Self::prior_state(&settings),
            covariance: Self::prior_covariance(&settings),
            last_raw: None,
            smoothed: None,
            rejected_periods: 0,
            implausible_periods: 0,
            nis_sum: 0.0,
            nis_count: 0,
        })
    }

    /// The mean normalized innovation squared ν²/S over every measurement update tried
    /// since the last reset (gated ones included), and how many: 1 when the filter's model
    /// of its own uncertainty is right, above 1 when it is overconfident. `None` before the
    /// first update.
    ///
    /// ```
    /// use adaptigrip_core::{Sample, StiffnessEstimator};
    /// use adaptigrip_estimators::{Kalman, KalmanSettings};
    /// let mut kalman = Kalman::new(KalmanSettings::default()).unwrap();
    /// assert_eq!(kalman.mean_nis(), None);
    /// for i in 0..300 {
    ///     let x = 0.01 * i as f64;
    ///     kalman.update(&Sample::new(0.01 * i as f64, 2.5 * x, x));
    /// }
    /// let (nis, updates) = kalman.mean_nis().unwrap();
    /// assert!(updates > 100 && nis.is_finite());
    /// ```
    pub fn mean_nis(&self) -> Option<(f64, u64)> {
        (self.nis_count > 0).then(|| (self.nis_sum / self.nis_count as f64, self.nis_count))
    }

    /// The settings in use.
    pub fn settings(&self) -> &KalmanSettings {
        &self.settings
    }

    /// The current estimate k̂ = 1/ĉ, in N/mm, without taking a sample.
    pub fn estimate_n_per_mm(&self) -> f64 {
        let k = 1.0 / self.state[0];
        let (lo, hi) = (
            self.settings.min_stiffness_n_per_mm,
            self.settings.max_stiffness_n_per_mm,
        );
        if k.is_finite() {
            k.clamp(lo, hi)
        } else {
            self.settings.initial_stiffness_n_per_mm
        }
    }

    /// The current compliance estimate ĉ, in mm/N.
    pub fn compliance_mm_per_n(&self) -> f64 {
        self.state[0]
    }

    /// The current drift estimate d̂, in mm per period.
    pub fn drift_mm_per_period(&self) -> f64 {
        self.state[1]
    }

    /// The state covariance P, rows and columns [c (mm/N), d (mm per period)].
    pub fn covariance(&self) -> [[f64; 2]; 2] {
        let p = &self.covariance;
        [[p[(0, 0)], p[(0, 1)]], [p[(1, 0)], p[(1, 1)]]]
    }

    fn prior_state(settings: &KalmanSettings) -> Vector2<f64> {
        Vector2::new(1.0 / settings.initial_stiffness_n_per_mm, 0.0)
    }

    fn prior_covariance(settings: &KalmanSettings) -> Matrix2<f64> {
        let sigma_c = settings.initial_relative_uncertainty / settings.initial_stiffness_n_per_mm;
        let sigma_d = settings.initial_drift_uncertainty_mm_per_period;
        Matrix2::new(
            sigma_c * sigma_c,
            0.0,
            0.0,
            (sigma_d * sigma_d).max(MIN_DRIFT_VARIANCE),
        )
    }

    /// The variance of c after too many rejections (and its cap): at least the prior's, and
    /// wide enough that every compliance of the clamp range lies within 2σ of any ĉ.
    fn wide_compliance_variance(&self) -> f64 {
        let s = &self.settings;
        let half_range = 0.5 * (s.max_compliance() - s.min_compliance());
        let prior = Self::prior_covariance(s)[(0, 0)];
        prior.max(half_range * half_range)
    }

    fn reset_to_prior(&mut self) {
        self.state = Self::prior_state(&self.settings);
        self.covariance = Self::prior_covariance(&self.settings);
        self.smoothed = None;
        self.rejected_periods = 0;
        self.implausible_periods = 0;
    }

    /// Whether some compliance in the widened clamp range explains a raw increment within
    /// the gate. NaN anywhere counts as implausible.
    fn plausible(&self, force_change_n: f64, position_change_mm: f64) -> bool {
        let s = &self.settings;
        let residual_mm = position_change_mm - self.state[1];
        let c_lo = s.min_compliance() / PLAUSIBILITY_MARGIN;
        let c_hi = s.max_compliance() * PLAUSIBILITY_MARGIN;
        let implied = residual_mm / force_change_n;
        if implied >= c_lo && implied <= c_hi {
            return true;
        }
        let nis = |c: f64| {
            let e = residual_mm - c * force_change_n;
            let variance = s.position_noise_mm * s.position_noise_mm
                + 2.0 * c * c * s.force_noise_n * s.force_noise_n
                + MIN_MEASUREMENT_VARIANCE;
            e * e / variance
        };
        let best = libm::fmin(nis(c_lo), nis(c_hi));
        best <= s.innovation_gate
    }

    /// R for compliance `c`, in mm² (see the type's documentation).
    fn measurement_variance(&self, c: f64) -> f64 {
        let s = &self.settings;
        let a = s.smoothing;
        let raw = s.position_noise_mm * s.position_noise_mm
            + c * c * 2.0 * s.force_noise_n * s.force_noise_n;
        (a * a / (2.0 - a) * raw).max(MIN_MEASUREMENT_VARIANCE)
    }

    /// Symmetrizes P, floors and caps its variances, bounds the correlation, clamps ĉ.
    fn condition(&mut self) {
        let s = &self.settings;
        let c = self.state[0].clamp(s.min_compliance(), s.max_compliance());
        self.state[0] = c;
        let max_drift = MAX_DRIFT_SIGMAS * s.initial_drift_uncertainty_mm_per_period;
        self.state[1] = self.state[1].clamp(-max_drift, max_drift);
        let c_floor = MIN_RELATIVE_COMPLIANCE_STD * c;
        let p_cc_floor = c_floor * c_floor;
        // max/min rather than clamp: with extreme settings the cap may fall below the floor.
        let p_cc = self.covariance[(0, 0)]
            .min(self.wide_compliance_variance())
            .max(p_cc_floor);
        let d_cap = Self::prior_covariance(s)[(1, 1)];
        let p_dd = self.covariance[(1, 1)].clamp(MIN_DRIFT_VARIANCE, d_cap);
        let bound = MAX_CORRELATION * libm::sqrt(p_cc * p_dd);
        let p_cd = (0.5 * (self.covariance[(0, 1)] + self.covariance[(1, 0)])).clamp(-bound, bound);
        self.covariance = Matrix2::new(p_cc, p_cd, p_cd, p_dd);
    }

    fn is_finite(&self) -> bool {
        self.state
            .iter()
            .chain(self.covariance.iter())
            .all(|v| v.is_finite())
    }

    /// Widens P after too many gated periods in a row: c to cover the clamp range, d to its
    /// prior, no correlation.
    fn widen(&mut self) {
        let p_dd = Self::prior_covariance(&self.settings)[(1, 1)];
        self.covariance = Matrix2::new(self.wide_compliance_variance(), 0.0, 0.0, p_dd);
    }

    /// Prediction and (gated) measurement update for smoothed increments.
    fn filter(&mut self, force_change_n: f64, position_change_mm: f64) {
        let s = self.settings;
        let c = self.state[0];
        let q_t = s.compliance_process_noise_per_period;
        let q_f = s.compliance_process_noise_per_n * force_change_n;
        let q_d = s.drift_process_noise_mm_per_period;
        self.covariance += Matrix2::new((q_t * q_t + q_f * q_f) * c * c, 0.0, 0.0, q_d * q_d);
        if libm::fabs(force_change_n) < s.min_force_change_n {
            return;
        }
        let h = RowVector2::new(force_change_n, 1.0);
        let r = self.measurement_variance(c);
        let innovation = position_change_mm - (h * self.state)[0];
        let mut ph = self.covariance * h.transpose();
        let mut innovation_variance = (h * ph)[0] + r;
        let nis = innovation * innovation / innovation_variance;
        if nis.is_finite() {
            self.nis_sum += nis;
            self.nis_count += 1;
        }
        if !(innovation_variance > 0.0 && nis <= s.innovation_gate) {
            self.rejected_periods += 1;
            if self.rejected_periods < s.max_rejected_periods {
                return;
            }
            // So many in a row that P, not the data, is to blame: widen it and take this
            // measurement after all (the clamps bound what it can do).
            self.widen();
            ph = self.covariance * h.transpose();
            innovation_variance = (h * ph)[0] + r;
            if !(innovation_variance > 0.0 && innovation_variance.is_finite()) {
                return;
            }
        }
        self.rejected_periods = 0;
        let gain = ph / innovation_variance;
        self.state += gain * innovation;
        let i_kh = Matrix2::identity() - gain * h;
        self.covariance = i_kh * self.covariance * i_kh.transpose() + gain * gain.transpose() * r;
    }
}

impl StiffnessEstimator for Kalman {
    fn update(&mut self, sample: &Sample) -> f64 {
        let (force_n, position_mm) = (sample.force_n, sample.position_mm);
        if !(force_n.is_finite() && position_mm.is_finite()) {
            return self.estimate_n_per_mm();
        }
        let previous = self.last_raw.replace((force_n, position_mm));
        if let Some((last_force_n, last_position_mm)) = previous {
            if self.plausible(force_n - last_force_n, position_mm - last_position_mm) {
                self.implausible_periods = 0;
            } else if self.implausible_periods < self.settings.max_rejected_periods {
                // A spike, or the jump back from one: keep it out of the smoother. (Once
                // the streak is this long it is an object stiffer than the clamp range, or
                // garbage for good: let it through to the gate and the clamp.)
                self.implausible_periods += 1;
                self.smoothed = None;
                return self.estimate_n_per_mm();
            }
        }
        let Some((smoothed_force_n, smoothed_position_mm)) = self.smoothed else {
            self.smoothed = Some((force_n, position_mm));
            return self.estimate_n_per_mm();
        };
        let a = self.settings.smoothing;
        let force_change_n = a * (force_n - smoothed_force_n);
        let position_change_mm = a * (position_mm - smoothed_position_mm);
        if !(force_change_n.is_finite() && position_change_mm.is_finite()) {
            self.smoothed = None;
            return self.estimate_n_per_mm();
        }
        self.smoothed = Some((
            smoothed_force_n + force_change_n,
            smoothed_position_mm + position_change_mm,
        ));
        self.filter(force_change_n, position_change_mm);
        if self.is_finite() {
            self.condition();
        }
        if !self.is_finite() {
            self.reset_to_prior();
        }
        self.estimate_n_per_mm()
    }

    fn reset(&mut self) {
        self.reset_to_prior();
        self.last_raw = None;
        self.nis_sum = 0.0;
        self.nis_count = 0;
    }
}
