//! The least-squares stiffness estimator with the paper's hold rule.

use crate::{EstimatorError, SettingError};
use adaptigrip_core::{Sample, StiffnessEstimator};

/// Largest window the allocation-free ring buffer holds.
pub const MAX_LSM_WINDOW: usize = 64;

/// Settings of [`Lsm`]. `validate` is called by [`Lsm::new`].
///
/// ```
/// let s = adaptigrip_estimators::LsmSettings::default();
/// assert_eq!(s.window, 10);
/// assert!(s.validate().is_ok());
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LsmSettings {
    /// n: how many of the latest (x, F) points the slope is fitted to (2..=64).
    pub window: usize,
    /// Hold the previous estimate while |F(t) - F(t-T)| is below this, in newtons (the
    /// paper's rule: at slow loading, drift dominates x and the slope means nothing).
    pub hold_threshold_n: f64,
    /// Also hold while the window spans less force than this, in newtons. Not in the paper:
    /// with 0.02 N sensor noise a one-step change alone cannot tell loading from noise, so a
    /// fit over a window that spans almost no force is a fit to noise. 0 gives the paper's
    /// rule exactly.
    pub min_force_span_n: f64,
    /// Lower clamp on k̂, in N/mm.
    pub min_stiffness_n_per_mm: f64,
    /// Upper clamp on k̂, in N/mm (the fingertip stiffness bounds the equivalent object).
    pub max_stiffness_n_per_mm: f64,
    /// k̂ before the first fit, in N/mm.
    pub initial_stiffness_n_per_mm: f64,
}

impl Default for LsmSettings {
    fn default() -> Self {
        Self {
            window: 10,
            hold_threshold_n: 0.005,
            min_force_span_n: 0.15,
            min_stiffness_n_per_mm: 0.05,
            max_stiffness_n_per_mm: 8.0,
            initial_stiffness_n_per_mm: 1.0,
        }
    }
}

impl LsmSettings {
    /// Checks every field; the error names the one that is wrong.
    ///
    /// ```
    /// let s = adaptigrip_estimators::LsmSettings { window: 1, ..Default::default() };
    /// assert!(s.validate().unwrap_err().to_string().contains("window"));
    /// ```
    pub fn validate(&self) -> Result<(), EstimatorError> {
        SettingError::require(
            (2..=MAX_LSM_WINDOW).contains(&self.window),
            "window",
            self.window as f64,
            "must be in 2..=64",
        )?;
        SettingError::require_non_negative("hold_threshold_n", self.hold_threshold_n)?;
        SettingError::require_non_negative("min_force_span_n", self.min_force_span_n)?;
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
        Ok(())
    }
}

/// LSM: the least-squares slope dF/dx of the last n (x, F) points, held while the force
/// barely changes, clamped to [k_min, k_max] (paper, section 3).
///
/// The slope is that of F regressed on x (sensor noise is in F; x is an encoder). A fit is
/// skipped, and the previous estimate held, when the one-step force change is below the
/// hold threshold, when the window spans too little force, or when the slope is not
/// positive. Non-finite samples are ignored entirely.
///
/// ```
/// use adaptigrip_core::{Sample, StiffnessEstimator};
/// use adaptigrip_estimators::{Lsm, LsmSettings};
/// let mut lsm = Lsm::new(LsmSettings::default()).unwrap();
/// let mut k = 0.0;
/// for i in 0..30 {
///     let x = 0.01 * i as f64;
///     k = lsm.update(&Sample::new(0.01 * i as f64, 2.5 * x, x));
/// }
/// assert!((k - 2.5).abs() < 1e-9);
/// ```
#[derive(Clone, Debug)]
pub struct Lsm {
    settings: LsmSettings,
    positions_mm: [f64; MAX_LSM_WINDOW],
    forces_n: [f64; MAX_LSM_WINDOW],
    len: usize,
    next: usize,
    last_force_n: Option<f64>,
    estimate_n_per_mm: f64,
    fitted: bool,
}

impl Lsm {
    /// An estimator with validated settings.
    pub fn new(settings: LsmSettings) -> Result<Self, EstimatorError> {
        settings.validate()?;
        Ok(Self {
            settings,
            positions_mm: [0.0; MAX_LSM_WINDOW],
            forces_n: [0.0; MAX_LSM_WINDOW],
            len: 0,
            next: 0,
            last_force_n: None,
            estimate_n_per_mm: settings.initial_stiffness_n_per_mm,
            fitted: false,
        })
    }

    /// The settings in use.
    pub fn settings(&self) -> &LsmSettings {
        &self.settings
    }

    /// The current estimate, in N/mm, without taking a sample.
    pub fn estimate_n_per_mm(&self) -> f64 {
        self.estimate_n_per_mm
    }

    /// Whether the last [`update`](StiffnessEstimator::update) fitted a new slope (false
    /// while the estimate is held, before the first fit and after a non-finite sample).
    /// The LSTM's features count the steps since the last fit.
    ///
    /// ```
    /// use adaptigrip_core::{Sample, StiffnessEstimator};
    /// use adaptigrip_estimators::{Lsm, LsmSettings};
    /// let mut lsm = Lsm::new(LsmSettings::default()).unwrap();
    /// lsm.update(&Sample::new(0.0, 0.0, 0.0));
    /// assert!(!lsm.fitted());
    /// ```
    pub fn fitted(&self) -> bool {
        self.fitted
    }

    fn push(&mut self, position_mm: f64, force_n: f64) {
        self.positions_mm[self.next] = position_mm;
        self.forces_n[self.next] = force_n;
        self.next = (self.next + 1) % self.settings.window;
        self.len = (self.len + 1).min(self.settings.window);
    }

    /// The least-squares slope of the window, if it is meaningful.
    fn fit(&self) -> Option<f64> {
        if self.len < self.settings.window {
            return None;
        }
        let n = self.len as f64;
        let xs = &self.positions_mm[..self.len];
        let fs = &self.forces_n[..self.len];
        let (f_min, f_max) = fs
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &f| {
                (lo.min(f), hi.max(f))
            });
        if f_max - f_min < self.settings.min_force_span_n {
            return None;
        }
        let x_mean = xs.iter().sum::<f64>() / n;
        let f_mean = fs.iter().sum::<f64>() / n;
        let (mut sxx, mut sxf) = (0.0, 0.0);
        for (x, f) in xs.iter().zip(fs) {
            let dx = x - x_mean;
            sxx += dx * dx;
            sxf += dx * (f - f_mean);
        }
        let slope = sxf / sxx;
        (slope.is_finite() && slope > 0.0).then_some(slope)
    }
}

impl StiffnessEstimator for Lsm {
    fn update(&mut self, sample: &Sample) -> f64 {
        self.fitted = false;
        if !(sample.force_n.is_finite() && sample.position_mm.is_finite()) {
            return self.estimate_n_per_mm;
        }
        self.push(sample.position_mm, sample.force_n);
        let change_n = self
            .last_force_n
            .map(|f| libm::fabs(sample.force_n - f))
            .unwrap_or(0.0);
        self.last_force_n = Some(sample.force_n);
        if change_n < self.settings.hold_threshold_n {
            return self.estimate_n_per_mm;
        }
        if let Some(slope) = self.fit() {
            self.fitted = true;
            self.estimate_n_per_mm = slope.clamp(
                self.settings.min_stiffness_n_per_mm,
                self.settings.max_stiffness_n_per_mm,
            );
        }
        self.estimate_n_per_mm
    }

    fn reset(&mut self) {
        self.len = 0;
        self.next = 0;
        self.last_force_n = None;
        self.estimate_n_per_mm = self.settings.initial_stiffness_n_per_mm;
        self.fitted = false;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lsm() -> Lsm {
        Lsm::new(LsmSettings::default()).unwrap()
    }

    #[test]
    fn holds_while_force_is_constant() {
        let mut e = lsm();
        for i in 0..20 {
            let x = 0.01 * i as f64;
            e.update(&Sample::new(0.0, 3.0 * x, x));
        }
        let before = e.estimate_n_per_mm();
        // Constant force while x creeps: drift, not stiffness.
        for i in 0..20 {
            let k = e.update(&Sample::new(0.0, 0.57, 0.2 + 0.01 * i as f64));
            assert_eq!(k, before);
        }
    }

    #[test]
    fn clamps_to_bounds() {
        let mut e = lsm();
        let mut k = 0.0;
        for i in 0..20 {
            let x = 1e-4 * i as f64;
            k = e.update(&Sample::new(0.0, 1000.0 * x, x));
        }
        assert_eq!(k, 8.0);
    }

    #[test]
    fn ignores_non_finite_samples() {
        let mut e = lsm();
        for i in 0..20 {
            let x = 0.01 * i as f64;
            e.update(&Sample::new(0.0, 2.0 * x, x));
        }
        let k = e.update(&Sample::new(0.0, f64::NAN, 1.0));
        assert!((k - 2.0).abs() < 1e-9);
        let k = e.update(&Sample::new(0.0, 1.0, f64::INFINITY));
        assert!((k - 2.0).abs() < 1e-9);
    }

    #[test]
    fn reset_forgets() {
        let mut e = lsm();
        for i in 0..20 {
            let x = 0.01 * i as f64;
            e.update(&Sample::new(0.0, 4.0 * x, x));
        }
        e.reset();
        assert_eq!(e.estimate_n_per_mm(), 1.0);
    }
}
