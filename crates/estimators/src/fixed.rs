//! Constant and ground-truth estimators.

use crate::{EstimatorError, SettingError};
use adaptigrip_core::{Sample, StiffnessEstimator};

/// A constant stiffness estimate: the paper's ablation, equivalent to hand-tuned PI gains.
///
/// ```
/// use adaptigrip_core::{Sample, StiffnessEstimator};
/// let mut e = adaptigrip_estimators::Fixed::new(5.0).unwrap();
/// assert_eq!(e.update(&Sample::new(0.0, f64::NAN, 0.0)), 5.0);
/// assert!(adaptigrip_estimators::Fixed::new(0.0).is_err());
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Fixed {
    stiffness_n_per_mm: f64,
}

impl Fixed {
    /// k̂ = `stiffness_n_per_mm` for ever; it must be finite and > 0.
    pub fn new(stiffness_n_per_mm: f64) -> Result<Self, EstimatorError> {
        SettingError::require(
            stiffness_n_per_mm.is_finite() && stiffness_n_per_mm > 0.0,
            "stiffness_n_per_mm",
            stiffness_n_per_mm,
            "must be finite and > 0",
        )?;
        Ok(Self { stiffness_n_per_mm })
    }
}

impl StiffnessEstimator for Fixed {
    fn update(&mut self, _sample: &Sample) -> f64 {
        self.stiffness_n_per_mm
    }
    fn reset(&mut self) {}
}

/// η times the true generalized stiffness that a simulated plant puts in each sample.
///
/// It exists to test the loop with a known estimate ratio η = k̂/k, the quantity the
/// stability analysis is about. On a sample without ground truth (or a non-finite one) it
/// holds its last estimate (initially `fallback_n_per_mm`). The ratio may vary in time:
/// [`set_ratio`](Oracle::set_ratio) changes it between updates.
///
/// ```
/// use adaptigrip_core::{Sample, StiffnessEstimator};
/// let mut e = adaptigrip_estimators::Oracle::new(1.5).unwrap();
/// assert_eq!(e.update(&Sample::new(0.0, 1.0, 0.0).with_true_stiffness(2.0)), 3.0);
/// assert_eq!(e.update(&Sample::new(0.0, 1.0, 0.0)), 3.0); // no truth: hold
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Oracle {
    ratio: f64,
    fallback_n_per_mm: f64,
    last_n_per_mm: f64,
}

impl Oracle {
    /// k̂ = `ratio` x true k; `ratio` must be finite and > 0.
    pub fn new(ratio: f64) -> Result<Self, EstimatorError> {
        SettingError::require(
            ratio.is_finite() && ratio > 0.0,
            "ratio",
            ratio,
            "must be finite and > 0",
        )?;
        Ok(Self {
            ratio,
            fallback_n_per_mm: 1.0,
            last_n_per_mm: 1.0,
        })
    }

    /// Changes η for the following updates (ignored unless finite and > 0).
    ///
    /// ```
    /// use adaptigrip_core::{Sample, StiffnessEstimator};
    /// let mut e = adaptigrip_estimators::Oracle::new(1.0).unwrap();
    /// e.set_ratio(2.0);
    /// assert_eq!(e.update(&Sample::new(0.0, 1.0, 0.0).with_true_stiffness(1.0)), 2.0);
    /// ```
    pub fn set_ratio(&mut self, ratio: f64) {
        if ratio.is_finite() && ratio > 0.0 {
            self.ratio = ratio;
        }
    }

    /// The current η.
    pub fn ratio(&self) -> f64 {
        self.ratio
    }
}

impl StiffnessEstimator for Oracle {
    fn update(&mut self, sample: &Sample) -> f64 {
        if let Some(k) = sample.true_stiffness_n_per_mm {
            let estimate = self.ratio * k;
            if estimate.is_finite() && estimate > 0.0 {
                self.last_n_per_mm = estimate;
            }
        }
        self.last_n_per_mm
    }
    fn reset(&mut self) {
        self.last_n_per_mm = self.fallback_n_per_mm;
    }
}
