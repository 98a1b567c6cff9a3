//! The LSTM's inputs, computed online from each [`Sample`]: one definition for every LSTM
//! estimator (ONNX Runtime's [`LstmEstimator`](crate::LstmEstimator) with the feature
//! `lstm`, and the `no_std` [`NativeLstmEstimator`](crate::NativeLstmEstimator)), so that the
//! two cannot drift apart, and both match the training side (`training/common.py`).
//!
//! Per period, from the sample's F and x and the estimator's own [`Lsm`] estimate k̂_E
//! (feature version [`FEATURE_VERSION`]; the differences are 0 at the first sample):
//!
//! | i | name ([`FEATURES`]) | raw value |
//! | --- | --- | --- |
//! | 0 | `force_n/10` | F_t / 10 |
//! | 1 | `asinh(dforce_n/0.01)` | asinh((F_t − F_{t−1}) / 0.01) |
//! | 2 | `asinh(dposition_mm/0.01)` | asinh((x_t − x_{t−1}) / 0.01) |
//! | 3 | `ln(lsm_n_per_mm)` | ln k̂_E,t |
//!
//! computed in `f64`, then standardized, z_i = (raw_i − mean_i) / std_i, and cast to `f32`.
//! The raw k̂_E is also an input of the network's output head.
//!
//! The math is `libm`'s on every target, so the host and a microcontroller compute the same
//! features.

use crate::{Lsm, LsmSettings};
use adaptigrip_core::{Sample, StiffnessEstimator};

/// The feature definition the LSTM estimators compute.
pub const FEATURE_VERSION: &str = "adaptigrip-features-v1";
/// The features, in input order (a model's metadata must list exactly these).
pub const FEATURES: [&str; 4] = [
    "force_n/10",
    "asinh(dforce_n/0.01)",
    "asinh(dposition_mm/0.01)",
    "ln(lsm_n_per_mm)",
];
/// How many features the network reads per step.
pub const N_FEATURES: usize = FEATURES.len();

/// The per-feature standardization the network was trained with (mean and population
/// standard deviation over the training split).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FeatureNormalization {
    /// Subtracted from each raw feature.
    pub mean: [f64; N_FEATURES],
    /// Each centred feature is divided by this.
    pub std: [f64; N_FEATURES],
}

/// The largest |mean| a feature's standardization may have: every raw feature is of order
/// 1 to 10 (see the table above), so a mean beyond this is a corrupt file, not a training run.
pub const FEATURE_MEAN_LIMIT: f64 = 1e3;
/// The range a feature's standard deviation must lie in. Training replaces a standard
/// deviation below the lower end by 1 (a constant feature); one beyond either end would turn
/// every input into 0 or into values the network has never seen.
pub const FEATURE_STD_RANGE: [f64; 2] = [1e-6, 1e3];

impl FeatureNormalization {
    /// Checks that every mean is finite with |mean| <= [`FEATURE_MEAN_LIMIT`] and every
    /// standard deviation finite and within [`FEATURE_STD_RANGE`] (the error names
    /// `feature_mean` or `feature_std`).
    pub fn validate(&self) -> Result<(), crate::EstimatorError> {
        self.check().map_err(
            |(setting, _, value, rule)| crate::EstimatorError::InvalidSetting {
                setting,
                value,
                rule,
            },
        )
    }

    /// The first value out of range: its field, index, value and the rule it breaks.
    pub(crate) fn check(&self) -> Result<(), (&'static str, usize, f64, &'static str)> {
        for (i, &m) in self.mean.iter().enumerate() {
            if !(-FEATURE_MEAN_LIMIT..=FEATURE_MEAN_LIMIT).contains(&m) {
                return Err((
                    "feature_mean",
                    i,
                    m,
                    "must be finite and within [-1e3, 1e3]",
                ));
            }
        }
        let [lo, hi] = FEATURE_STD_RANGE;
        for (i, &s) in self.std.iter().enumerate() {
            if !(s.is_finite() && (lo..=hi).contains(&s)) {
                return Err(("feature_std", i, s, "must be finite and within [1e-6, 1e3]"));
            }
        }
        Ok(())
    }
}

/// What the network is fed for one step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LstmInputs {
    /// The standardized features z, in the order of [`FEATURES`].
    pub features: [f32; N_FEATURES],
    /// The LSM estimate k̂_E of this step, in N/mm (finite, within the LSM's bounds).
    pub lsm_n_per_mm: f64,
}

/// The LSTM estimators' front end: their own [`Lsm`] and the feature computation, one step
/// per sample. Allocation-free and `no_std`.
///
/// ```
/// use adaptigrip_core::Sample;
/// use adaptigrip_estimators::{FeatureNormalization, LsmSettings, LstmFrontEnd};
/// let norm = FeatureNormalization { mean: [0.0; 4], std: [1.0; 4] };
/// let mut front = LstmFrontEnd::new(LsmSettings::default(), norm).unwrap();
/// let first = front.step(&Sample::new(0.0, 2.0, 1.0)).unwrap();
/// assert_eq!(first.features, [0.2, 0.0, 0.0, 0.0]); // no difference at the first sample
/// assert!(front.step(&Sample::new(0.01, f64::NAN, 1.0)).is_none());
/// ```
#[derive(Clone, Debug)]
pub struct LstmFrontEnd {
    lsm: Lsm,
    normalization: FeatureNormalization,
    previous: Option<(f64, f64)>,
}

impl LstmFrontEnd {
    /// A front end with its own LSM (the settings the model was trained with). Fails if the
    /// LSM settings are invalid or the normalization is not (`feature_std` names it).
    pub fn new(
        lsm: LsmSettings,
        normalization: FeatureNormalization,
    ) -> Result<Self, crate::EstimatorError> {
        normalization.validate()?;
        Ok(Self {
            lsm: Lsm::new(lsm)?,
            normalization,
            previous: None,
        })
    }

    /// The inputs of the step for `sample`, or `None` for a sample whose F or x is not
    /// finite (the estimator then holds its estimate; nothing is updated).
    pub fn step(&mut self, sample: &Sample) -> Option<LstmInputs> {
        if !(sample.force_n.is_finite() && sample.position_mm.is_finite()) {
            return None;
        }
        let lsm_n_per_mm = self.lsm.update(sample);
        let (d_force, d_position) = match self.previous {
            Some((f, x)) => (sample.force_n - f, sample.position_mm - x),
            None => (0.0, 0.0),
        };
        self.previous = Some((sample.force_n, sample.position_mm));
        let raw = [
            sample.force_n / 10.0,
            libm::asinh(d_force / 0.01),
            libm::asinh(d_position / 0.01),
            libm::log(lsm_n_per_mm),
        ];
        let FeatureNormalization { mean, std } = &self.normalization;
        let mut features = [0.0f32; N_FEATURES];
        for (i, z) in features.iter_mut().enumerate() {
            *z = ((raw[i] - mean[i]) / std[i]) as f32;
        }
        Some(LstmInputs {
            features,
            lsm_n_per_mm,
        })
    }

    /// Forgets every sample: the LSM restarts and the next sample has no difference.
    pub fn reset(&mut self) {
        self.lsm.reset();
        self.previous = None;
    }

    /// The LSM estimate before any sample (and after [`reset`](Self::reset)), in N/mm.
    pub fn initial_estimate_n_per_mm(&self) -> f64 {
        self.lsm.estimate_n_per_mm()
    }

    /// The settings of the front end's LSM.
    pub fn lsm_settings(&self) -> &LsmSettings {
        self.lsm.settings()
    }

    /// The standardization in use.
    pub fn normalization(&self) -> &FeatureNormalization {
        &self.normalization
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn front() -> LstmFrontEnd {
        let norm = FeatureNormalization {
            mean: [0.5, 0.1, 0.2, -0.4],
            std: [0.3, 1.4, 2.0, 1.2],
        };
        LstmFrontEnd::new(LsmSettings::default(), norm).unwrap()
    }

    #[test]
    fn features_follow_the_contract() {
        let mut f = front();
        f.step(&Sample::new(0.0, 1.0, 2.0)).unwrap();
        let s = f.step(&Sample::new(0.01, 1.02, 2.05)).unwrap();
        let raw = [
            0.102,
            libm::asinh(0.02 / 0.01),
            libm::asinh(0.05 / 0.01),
            libm::log(s.lsm_n_per_mm),
        ];
        let n = f.normalization();
        for (i, r) in raw.iter().enumerate() {
            let want = ((r - n.mean[i]) / n.std[i]) as f32;
            assert!((s.features[i] - want).abs() < 1e-6, "{i}: {s:?}");
        }
    }

    #[test]
    fn non_finite_samples_change_nothing_and_reset_forgets() {
        let mut f = front();
        let a = f.step(&Sample::new(0.0, 1.0, 2.0)).unwrap();
        assert!(f.step(&Sample::new(0.01, f64::INFINITY, 2.0)).is_none());
        let b = f.step(&Sample::new(0.02, 1.5, 2.5)).unwrap();
        f.reset();
        assert_eq!(f.step(&Sample::new(0.0, 1.0, 2.0)).unwrap(), a);
        assert_ne!(a, b);
    }

    #[test]
    fn invalid_normalization_is_refused() {
        let norm = FeatureNormalization {
            mean: [0.0; 4],
            std: [1.0, 0.0, 1.0, 1.0],
        };
        let e = LstmFrontEnd::new(LsmSettings::default(), norm).unwrap_err();
        assert!(e.to_string().contains("feature_std"), "{e}");
    }
}
