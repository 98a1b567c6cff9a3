//! The LSTM's inputs, computed online from each [`Sample`]: one definition for every LSTM
//! estimator (ONNX Runtime's [`LstmEstimator`](crate::LstmEstimator) with the feature
//! `lstm`, and the `no_std` [`NativeLstmEstimator`](crate::NativeLstmEstimator)), so that the
//! two cannot drift apart. The training data are computed by this same code (`adaptigrip
//! gen-data` writes the raw features of every step beside the samples), so training and
//! deployment cannot drift apart either.
//!
//! Two feature sets exist ([`FeatureSet`]); a model's metadata names the one it was trained
//! on, and a model naming any other is refused.
//!
//! **`adaptigrip-features-v1`** (4 features; the first shipped model):
//!
//! | i | name | raw value |
//! | --- | --- | --- |
//! | 0 | `force_n/10` | F_t / 10 |
//! | 1 | `asinh(dforce_n/0.01)` | asinh((F_t − F_{t−1}) / 0.01) |
//! | 2 | `asinh(dposition_mm/0.01)` | asinh((x_t − x_{t−1}) / 0.01) |
//! | 3 | `ln(lsm_n_per_mm)` | ln k̂_E,t |
//!
//! **`adaptigrip-features-v2`** (13 features: v1's, then the ones that tell the network what
//! the LSM cannot — at contact, before the LSM's first fit, while its fit is stale, and under
//! sensor noise):
//!
//! | i | name | raw value | why |
//! | --- | --- | --- | --- |
//! | 4 | `asinh(dforce10_n/0.01)` | asinh((F_t − F_{t−10}) / 0.01) | a difference noise cannot fake |
//! | 5 | `asinh(dposition10_mm/0.01)` | asinh((x_t − x_{t−10}) / 0.01) | its displacement |
//! | 6 | `asinh(contact_displacement_mm/0.1)` | asinh((x_t − x_ref) / 0.1) | how far the object is pressed |
//! | 7 | `ln(secant_n_per_mm)` | ln clamp((F_t − F_ref) / max(x_t − x_ref, 1e-3), 1e-2, 1e2) | k at contact, before any fit |
//! | 8 | `ln(1+steps_since_fit)` | ln(1 + steps since the LSM last fitted) | how stale k̂_E is |
//! | 9 | `asinh(dforce_since_fit_n/0.1)` | asinh((F_t − F_fit) / 0.1) | how far the force moved since |
//! | 10 | `ln(slope100_n_per_mm)` | ln clamp(C_xF / C_xx, 1e-2, 1e2) | a slope over ~100 steps without the span rule |
//! | 11 | `asinh(spread100_mm/0.01)` | asinh(√(C_xx / W) / 0.01) | how much x that slope spans |
//! | 12 | `ln(noise_n+1e-3)` | ln(σ̂_F + 10⁻³) | the sensor's noise, measured |
//!
//! with the differences taken to the oldest sample seen while fewer than 10 exist, and
//! - the reference (F_ref, x_ref): the latest sample whose force is below
//!   [`CONTACT_FORCE_N`] (no contact yet), and (0 N, 0 mm) before any such sample: a
//!   sequence that starts in contact measures x from the contact point (the training
//!   protocol's convention), one that approaches sets its own reference;
//! - F_fit: the force at the LSM's last fit (the first sample's force before any fit);
//! - C_xF, C_xx, W: the exponentially weighted (forgetting factor 0.99, ~100 steps)
//!   co-moments of (x, F) and the weight sum (West's update), the slope 1 when C_xx is 0;
//! - σ̂_F = √(m / 6), m the exponentially weighted (0.98) mean of the squared second
//!   difference of F, whose expectation is 6σ² for white noise of deviation σ and near 0 on
//!   the smooth force profiles a grasp follows.
//!
//! Every raw value is computed in `f64`, then standardized, z_i = (raw_i − mean_i) / std_i,
//! and cast to `f32`. The raw k̂_E is also an input of the network's output head. The math is
//! `libm`'s on every target, so the host and a microcontroller compute the same features.

use crate::{Lsm, LsmSettings};
use adaptigrip_core::{Sample, StiffnessEstimator};

/// The feature set new models are trained on (what `gen-data` writes).
pub const FEATURE_VERSION: &str = FeatureSet::V2.version();
/// The most features any feature set has: the capacity of [`LstmInputs`] and
/// [`FeatureNormalization`].
pub const MAX_FEATURES: usize = 16;
/// The features of `adaptigrip-features-v1`, in input order.
pub const FEATURES_V1: [&str; 4] = [
    "force_n/10",
    "asinh(dforce_n/0.01)",
    "asinh(dposition_mm/0.01)",
    "ln(lsm_n_per_mm)",
];
/// The features of `adaptigrip-features-v2`, in input order.
pub const FEATURES_V2: [&str; 13] = [
    "force_n/10",
    "asinh(dforce_n/0.01)",
    "asinh(dposition_mm/0.01)",
    "ln(lsm_n_per_mm)",
    "asinh(dforce10_n/0.01)",
    "asinh(dposition10_mm/0.01)",
    "asinh(contact_displacement_mm/0.1)",
    "ln(secant_n_per_mm)",
    "ln(1+steps_since_fit)",
    "asinh(dforce_since_fit_n/0.1)",
    "ln(slope100_n_per_mm)",
    "asinh(spread100_mm/0.01)",
    "ln(noise_n+1e-3)",
];
/// Below this measured force the fingers are taken as not in contact: the reference of the
/// secant and the contact displacement moves with them, in N. Five standard deviations of
/// the bench's 0.02 N sensor noise would be 0.1 N; half of that keeps the reference within
/// 0.05 N of the true contact on the softest object, and a noise spike above it only delays
/// the reference's update by a sample.
pub const CONTACT_FORCE_N: f64 = 0.05;
/// How many samples back the long differences reach.
const LONG_DIFFERENCE_STEPS: usize = 10;
/// Forgetting factor of the long-window regression (a time constant of 100 samples).
const SLOPE_FORGETTING: f64 = 0.99;
/// Forgetting factor of the noise estimate (a time constant of 50 samples).
const NOISE_FORGETTING: f64 = 0.98;

/// Which features a model reads. A model's metadata (and a native blob's header) names its
/// set by its version string.
///
/// ```
/// use adaptigrip_estimators::FeatureSet;
/// let set = FeatureSet::from_version("adaptigrip-features-v2").unwrap();
/// assert_eq!(set.len(), 13);
/// assert_eq!(set.names()[7], "ln(secant_n_per_mm)");
/// assert!(FeatureSet::from_version("adaptigrip-features-v9").is_none());
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FeatureSet {
    /// `adaptigrip-features-v1`: force, the one-step differences and ln k̂_E.
    V1,
    /// `adaptigrip-features-v2`: v1 and nine features for contact, stale fits and noise.
    V2,
}

impl FeatureSet {
    /// Every set this build computes.
    pub const ALL: [FeatureSet; 2] = [FeatureSet::V1, FeatureSet::V2];

    /// The set named `version`, if this build computes it.
    pub fn from_version(version: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|s| s.version() == version)
    }

    /// Its version string, as written in model metadata.
    pub const fn version(self) -> &'static str {
        match self {
            FeatureSet::V1 => "adaptigrip-features-v1",
            FeatureSet::V2 => "adaptigrip-features-v2",
        }
    }

    /// Its features' names, in input order.
    pub const fn names(self) -> &'static [&'static str] {
        match self {
            FeatureSet::V1 => &FEATURES_V1,
            FeatureSet::V2 => &FEATURES_V2,
        }
    }

    /// How many features it has.
    pub const fn len(self) -> usize {
        self.names().len()
    }

    /// Never true (every set has features); for API completeness beside [`len`](Self::len).
    pub const fn is_empty(self) -> bool {
        self.len() == 0
    }
}

/// The per-feature standardization the network was trained with (mean and population
/// standard deviation over the training split), for the features of one [`FeatureSet`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FeatureNormalization {
    features: FeatureSet,
    mean: [f64; MAX_FEATURES],
    std: [f64; MAX_FEATURES],
}

/// The largest |mean| a feature's standardization may have: every raw feature is of order
/// 1 to 10 (see the tables above), so a mean beyond this is a corrupt file, not a training
/// run.
pub const FEATURE_MEAN_LIMIT: f64 = 1e3;
/// The range a feature's standard deviation must lie in. Training replaces a standard
/// deviation below the lower end by 1 (a constant feature); one beyond either end would turn
/// every input into 0 or into values the network has never seen.
pub const FEATURE_STD_RANGE: [f64; 2] = [1e-6, 1e3];

impl FeatureNormalization {
    /// The standardization of `features` with these means and standard deviations, one per
    /// feature. Fails if a slice has another length than the set (the error names
    /// `feature_mean` or `feature_std`) or a value is out of range ([`validate`](Self::validate)).
    ///
    /// ```
    /// use adaptigrip_estimators::{FeatureNormalization, FeatureSet};
    /// let n = FeatureNormalization::new(FeatureSet::V1, &[0.0; 4], &[1.0; 4]).unwrap();
    /// assert_eq!(n.mean(), &[0.0; 4]);
    /// assert!(FeatureNormalization::new(FeatureSet::V2, &[0.0; 4], &[1.0; 4]).is_err());
    /// ```
    pub fn new(
        features: FeatureSet,
        mean: &[f64],
        std: &[f64],
    ) -> Result<Self, crate::EstimatorError> {
        let n = features.len();
        for (setting, values) in [("feature_mean", mean), ("feature_std", std)] {
            crate::SettingError::require(
                values.len() == n,
                setting,
                values.len() as f64,
                "must have one value per feature of the model's feature set",
            )?;
        }
        let mut out = Self {
            features,
            mean: [0.0; MAX_FEATURES],
            std: [1.0; MAX_FEATURES],
        };
        out.mean[..n].copy_from_slice(mean);
        out.std[..n].copy_from_slice(std);
        out.validate()?;
        Ok(out)
    }

    /// The identity standardization (mean 0, deviation 1): the front end then returns the
    /// raw features, which is what a dataset stores.
    pub fn identity(features: FeatureSet) -> Self {
        Self {
            features,
            mean: [0.0; MAX_FEATURES],
            std: [1.0; MAX_FEATURES],
        }
    }

    /// The feature set.
    pub fn features(&self) -> FeatureSet {
        self.features
    }

    /// The means, one per feature.
    pub fn mean(&self) -> &[f64] {
        &self.mean[..self.features.len()]
    }

    /// The standard deviations, one per feature.
    pub fn std(&self) -> &[f64] {
        &self.std[..self.features.len()]
    }

    /// Checks that every mean is finite with |mean| <= [`FEATURE_MEAN_LIMIT`] and every
    /// standard deviation finite and within [`FEATURE_STD_RANGE`] (the error names
    /// `feature_mean` or `feature_std`).
    pub fn validate(&self) -> Result<(), crate::EstimatorError> {
        self.check()
            .map_err(|(setting, _, value, rule)| crate::SettingError {
                setting,
                value,
                rule,
            })
    }

    /// The first value out of range: its field, index, value and the rule it breaks.
    pub(crate) fn check(&self) -> Result<(), (&'static str, usize, f64, &'static str)> {
        check_values(self.mean(), self.std())
    }
}

/// The first mean or standard deviation out of range: its field, index, value and the rule
/// it breaks.
pub(crate) fn check_values(
    mean: &[f64],
    std: &[f64],
) -> Result<(), (&'static str, usize, f64, &'static str)> {
    for (i, &m) in mean.iter().enumerate() {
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
    for (i, &s) in std.iter().enumerate() {
        if !(s.is_finite() && (lo..=hi).contains(&s)) {
            return Err(("feature_std", i, s, "must be finite and within [1e-6, 1e3]"));
        }
    }
    Ok(())
}

/// What the network is fed for one step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LstmInputs {
    values: [f32; MAX_FEATURES],
    len: usize,
    /// The LSM estimate k̂_E of this step, in N/mm (finite, within the LSM's bounds).
    pub lsm_n_per_mm: f64,
}

impl LstmInputs {
    /// The standardized features z, in the order of the model's [`FeatureSet`].
    pub fn features(&self) -> &[f32] {
        &self.values[..self.len]
    }
}

/// The online state the v2 features need (all of it fixed-size).
#[derive(Clone, Debug)]
struct History {
    /// The last [`LONG_DIFFERENCE_STEPS`] samples (F, x), oldest first once full.
    ring: [(f64, f64); LONG_DIFFERENCE_STEPS],
    seen: usize,
    reference: (f64, f64),
    steps_since_fit: u64,
    force_at_fit_n: Option<f64>,
    weight: f64,
    mean_position_mm: f64,
    mean_force_n: f64,
    c_xx: f64,
    c_xf: f64,
    previous_difference_n: Option<f64>,
    second_difference_sq: f64,
    noise_weight: f64,
}

impl History {
    const fn new() -> Self {
        Self {
            ring: [(0.0, 0.0); LONG_DIFFERENCE_STEPS],
            seen: 0,
            reference: (0.0, 0.0),
            steps_since_fit: 0,
            force_at_fit_n: None,
            weight: 0.0,
            mean_position_mm: 0.0,
            mean_force_n: 0.0,
            c_xx: 0.0,
            c_xf: 0.0,
            previous_difference_n: None,
            second_difference_sq: 0.0,
            noise_weight: 0.0,
        }
    }

    /// Takes a sample (F, x, whether the LSM fitted on it, the one-step force difference)
    /// and writes features 4..13 into `raw`.
    fn step(
        &mut self,
        force_n: f64,
        position_mm: f64,
        fitted: bool,
        d_force_n: f64,
        raw: &mut [f64],
    ) {
        // Long differences: to the sample LONG_DIFFERENCE_STEPS back, or the oldest seen.
        let slot = self.seen % LONG_DIFFERENCE_STEPS;
        let (f_old, x_old) = if self.seen >= LONG_DIFFERENCE_STEPS {
            self.ring[slot]
        } else if self.seen == 0 {
            (force_n, position_mm)
        } else {
            self.ring[0]
        };
        self.ring[slot] = (force_n, position_mm);
        self.seen += 1;
        // The contact reference.
        if force_n < CONTACT_FORCE_N {
            self.reference = (force_n, position_mm);
        }
        let (f_ref, x_ref) = self.reference;
        let displacement_mm = position_mm - x_ref;
        let secant = ((force_n - f_ref) / displacement_mm.max(1e-3)).clamp(1e-2, 1e2);
        // The LSM's staleness.
        if fitted || self.force_at_fit_n.is_none() {
            self.force_at_fit_n = Some(force_n);
        }
        if fitted {
            self.steps_since_fit = 0;
        } else {
            self.steps_since_fit = self.steps_since_fit.saturating_add(1);
        }
        let f_fit = self.force_at_fit_n.unwrap_or(force_n);
        // Exponentially weighted regression of F on x (West's weighted update).
        self.weight = SLOPE_FORGETTING * self.weight + 1.0;
        let dx = position_mm - self.mean_position_mm;
        self.mean_position_mm += dx / self.weight;
        self.mean_force_n += (force_n - self.mean_force_n) / self.weight;
        self.c_xx = SLOPE_FORGETTING * self.c_xx + dx * (position_mm - self.mean_position_mm);
        self.c_xf = SLOPE_FORGETTING * self.c_xf + dx * (force_n - self.mean_force_n);
        let slope = if self.c_xx > 0.0 {
            (self.c_xf / self.c_xx).clamp(1e-2, 1e2)
        } else {
            1.0
        };
        let spread_mm = libm::sqrt(self.c_xx.max(0.0) / self.weight);
        // Noise: the second difference of F.
        if let Some(previous) = self.previous_difference_n {
            let d2 = d_force_n - previous;
            self.noise_weight = NOISE_FORGETTING * self.noise_weight + 1.0;
            self.second_difference_sq += (d2 * d2 - self.second_difference_sq) / self.noise_weight;
        }
        if self.seen > 1 {
            self.previous_difference_n = Some(d_force_n);
        }
        let noise_n = libm::sqrt(self.second_difference_sq / 6.0);
        let values = [
            libm::asinh((force_n - f_old) / 0.01),
            libm::asinh((position_mm - x_old) / 0.01),
            libm::asinh(displacement_mm / 0.1),
            libm::log(secant),
            libm::log1p(self.steps_since_fit as f64),
            libm::asinh((force_n - f_fit) / 0.1),
            libm::log(slope),
            libm::asinh(spread_mm / 0.01),
            libm::log(noise_n + 1e-3),
        ];
        for (r, v) in raw.iter_mut().zip(values) {
            *r = v;
        }
    }
}

/// The LSTM estimators' front end: their own [`Lsm`] and the feature computation, one step
/// per sample. Allocation-free and `no_std`.
///
/// ```
/// use adaptigrip_core::Sample;
/// use adaptigrip_estimators::{FeatureNormalization, FeatureSet, LsmSettings, LstmFrontEnd};
/// let norm = FeatureNormalization::identity(FeatureSet::V1);
/// let mut front = LstmFrontEnd::new(LsmSettings::default(), norm).unwrap();
/// let first = front.step(&Sample::new(0.0, 2.0, 1.0)).unwrap();
/// assert_eq!(first.features(), [0.2, 0.0, 0.0, 0.0]); // no difference at the first sample
/// assert!(front.step(&Sample::new(0.01, f64::NAN, 1.0)).is_none());
/// ```
#[derive(Clone, Debug)]
pub struct LstmFrontEnd {
    lsm: Lsm,
    normalization: FeatureNormalization,
    previous: Option<(f64, f64)>,
    history: History,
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
            history: History::new(),
        })
    }

    /// The inputs of the step for `sample`, or `None` for a sample whose F or x is not
    /// finite (the estimator then holds its estimate; nothing is updated).
    pub fn step(&mut self, sample: &Sample) -> Option<LstmInputs> {
        if !(sample.force_n.is_finite() && sample.position_mm.is_finite()) {
            return None;
        }
        let lsm_n_per_mm = self.lsm.update(sample);
        let (force_n, position_mm) = (sample.force_n, sample.position_mm);
        let (d_force, d_position) = match self.previous {
            Some((f, x)) => (force_n - f, position_mm - x),
            None => (0.0, 0.0),
        };
        self.previous = Some((force_n, position_mm));
        let mut raw = [0.0f64; MAX_FEATURES];
        raw[0] = force_n / 10.0;
        raw[1] = libm::asinh(d_force / 0.01);
        raw[2] = libm::asinh(d_position / 0.01);
        raw[3] = libm::log(lsm_n_per_mm);
        let set = self.normalization.features();
        if set == FeatureSet::V2 {
            let fitted = self.lsm.fitted();
            self.history.step(
                force_n,
                position_mm,
                fitted,
                d_force,
                &mut raw[4..set.len()],
            );
        }
        let n = set.len();
        let (mean, std) = (self.normalization.mean(), self.normalization.std());
        let mut values = [0.0f32; MAX_FEATURES];
        for i in 0..n {
            values[i] = ((raw[i] - mean[i]) / std[i]) as f32;
        }
        Some(LstmInputs {
            values,
            len: n,
            lsm_n_per_mm,
        })
    }

    /// Forgets every sample: the LSM restarts and the next sample has no difference.
    pub fn reset(&mut self) {
        self.lsm.reset();
        self.previous = None;
        self.history = History::new();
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

    fn front(set: FeatureSet) -> LstmFrontEnd {
        let n = set.len();
        let mean: [f64; MAX_FEATURES] = core::array::from_fn(|i| 0.1 * i as f64 - 0.4);
        let std: [f64; MAX_FEATURES] = core::array::from_fn(|i| 0.3 + 0.2 * i as f64);
        let norm = FeatureNormalization::new(set, &mean[..n], &std[..n]).unwrap();
        LstmFrontEnd::new(LsmSettings::default(), norm).unwrap()
    }

    fn raw_front(set: FeatureSet) -> LstmFrontEnd {
        LstmFrontEnd::new(LsmSettings::default(), FeatureNormalization::identity(set)).unwrap()
    }

    #[test]
    fn features_follow_the_contract() {
        for set in FeatureSet::ALL {
            let mut f = front(set);
            f.step(&Sample::new(0.0, 1.0, 2.0)).unwrap();
            let s = f.step(&Sample::new(0.01, 1.02, 2.05)).unwrap();
            assert_eq!(s.features().len(), set.len());
            let raw = [
                0.102,
                libm::asinh(0.02 / 0.01),
                libm::asinh(0.05 / 0.01),
                libm::log(s.lsm_n_per_mm),
            ];
            let n = f.normalization();
            for (i, r) in raw.iter().enumerate() {
                let want = ((r - n.mean()[i]) / n.std()[i]) as f32;
                assert!((s.features()[i] - want).abs() < 1e-6, "{i}: {s:?}");
            }
        }
    }

    #[test]
    fn the_secant_reads_stiffness_at_the_first_contact_sample() {
        // The protocol's convention: a sequence that starts in contact measures x from it.
        let mut f = raw_front(FeatureSet::V2);
        let s = f.step(&Sample::new(0.0, 0.3, 0.1)).unwrap();
        assert!(
            (f64::from(s.features()[7]) - 3.0f64.ln()).abs() < 1e-6,
            "{s:?}"
        );
        // An approach sets its own reference: contact at x = 5 mm, k = 0.5 N/mm.
        let mut f = raw_front(FeatureSet::V2);
        let mut last = None;
        for i in 0..400 {
            let x = 4.0 + 0.01 * i as f64;
            let force = (0.5 * (x - 5.0)).max(0.0);
            last = f.step(&Sample::new(0.01 * i as f64, force, x));
        }
        let s = last.unwrap();
        let secant = f64::from(s.features()[7]).exp();
        assert!((secant - 0.5).abs() < 0.01, "secant {secant}");
        // Displacement since the reference: about 3 mm (x = 7.99, reference near 5.1).
        let d = 0.1 * f64::from(s.features()[6]).sinh();
        assert!((d - 2.89).abs() < 0.05, "displacement {d}");
    }

    #[test]
    fn staleness_counts_steps_since_the_lsm_fitted() {
        let mut f = raw_front(FeatureSet::V2);
        // A hold at 0.1 N: the LSM never fits.
        let mut s = None;
        for i in 0..50 {
            s = f.step(&Sample::new(0.01 * i as f64, 0.1, 0.05));
        }
        let s = s.unwrap();
        assert!(
            (f64::from(s.features()[8]) - 51f64.ln()).abs() < 1e-5,
            "{s:?}"
        );
        // A ramp: the LSM fits and the count restarts.
        let mut s = None;
        for i in 0..30 {
            let x = 0.05 + 0.01 * i as f64;
            s = f.step(&Sample::new(0.5 + 0.01 * i as f64, 2.0 * x, x));
        }
        let s = s.unwrap();
        assert_eq!(s.features()[8], 0.0);
        assert!(
            (f64::from(s.features()[10]).exp() - 2.0).abs() < 1e-3,
            "slope {s:?}"
        );
    }

    #[test]
    fn the_noise_feature_measures_the_sensor_noise() {
        // A hold with 0.02 N white noise (a fixed pseudo-random sequence).
        let mut f = raw_front(FeatureSet::V2);
        let mut state = 0x2545_F491_4F6C_DD1Du64;
        let mut normal = || {
            // Sum of 12 uniforms − 6: mean 0, variance 1.
            (0..12)
                .map(|_| {
                    state ^= state << 13;
                    state ^= state >> 7;
                    state ^= state << 17;
                    (state >> 11) as f64 / (1u64 << 53) as f64
                })
                .sum::<f64>()
                - 6.0
        };
        let mut s = None;
        for i in 0..2000 {
            s = f.step(&Sample::new(0.01 * i as f64, 2.0 + 0.02 * normal(), 1.0));
        }
        let sigma = f64::from(s.unwrap().features()[12]).exp() - 1e-3;
        assert!((sigma - 0.02).abs() < 0.006, "sigma {sigma}");
        // Noise-free: near zero.
        let mut f = raw_front(FeatureSet::V2);
        let mut s = None;
        for i in 0..200 {
            s = f.step(&Sample::new(0.01 * i as f64, 2.0, 1.0));
        }
        assert!(f64::from(s.unwrap().features()[12]).exp() - 1e-3 < 1e-9);
    }

    #[test]
    fn non_finite_samples_change_nothing_and_reset_forgets() {
        for set in FeatureSet::ALL {
            let mut f = front(set);
            let a = f.step(&Sample::new(0.0, 1.0, 2.0)).unwrap();
            assert!(f.step(&Sample::new(0.01, f64::INFINITY, 2.0)).is_none());
            let b = f.step(&Sample::new(0.02, 1.5, 2.5)).unwrap();
            f.reset();
            assert_eq!(f.step(&Sample::new(0.0, 1.0, 2.0)).unwrap(), a);
            assert_ne!(a, b);
        }
    }

    #[test]
    fn invalid_normalization_is_refused() {
        let e = FeatureNormalization::new(FeatureSet::V1, &[0.0; 4], &[1.0, 0.0, 1.0, 1.0])
            .unwrap_err();
        assert!(e.to_string().contains("feature_std"), "{e}");
        let e = FeatureNormalization::new(FeatureSet::V2, &[0.0; 12], &[1.0; 13]).unwrap_err();
        assert!(e.to_string().contains("feature_mean"), "{e}");
    }

    #[test]
    fn every_set_fits_the_capacity() {
        for set in FeatureSet::ALL {
            assert!(set.len() <= MAX_FEATURES && !set.is_empty());
            assert_eq!(FeatureSet::from_version(set.version()), Some(set));
        }
    }
}
