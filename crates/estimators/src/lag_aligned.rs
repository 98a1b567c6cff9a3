//! Any estimator, fed positions that are as late as the force reading.

use crate::{EstimatorError, SettingError};
use adaptigrip_core::lag::LagLine;
use adaptigrip_core::{Sample, StiffnessEstimator};

/// The force sensor's lag that [`LagAligned`] puts on the positions: the same first-order
/// low-pass and the same delay as the force reading has (the figures `adaptigrip identify`
/// reports, or a scenario's `force_bandwidth_hz` and `force_delay_s`).
///
/// ```
/// let lag = adaptigrip_estimators::SensorLag { force_delay_s: 0.015, force_bandwidth_hz: 20.0 };
/// assert!(lag.validate().is_ok());
/// assert!(adaptigrip_estimators::SensorLag { force_delay_s: -1.0, ..lag }.validate().is_err());
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct SensorLag {
    /// How late the force reading is, in seconds (0: none).
    pub force_delay_s: f64,
    /// Corner of the force sensor's first-order low-pass, in Hz (0: unfiltered).
    pub force_bandwidth_hz: f64,
}

/// Most periods of history [`LagAligned`] keeps: a delay of up to 60 samples (0.6 s at
/// 100 Hz).
pub const MAX_ALIGNED_DELAY_SAMPLES: usize = adaptigrip_core::lag::MAX_LAG_LINE_SAMPLES;

impl SensorLag {
    /// Checks both fields; the error names the wrong one.
    pub fn validate(&self) -> Result<(), EstimatorError> {
        SettingError::require_non_negative("force_delay_s", self.force_delay_s)?;
        SettingError::require_non_negative("force_bandwidth_hz", self.force_bandwidth_hz)?;
        Ok(())
    }

    /// Whether there is any lag to align for.
    pub fn is_none(&self) -> bool {
        self.force_delay_s <= 0.0 && self.force_bandwidth_hz <= 0.0
    }
}

/// Wraps an estimator so that it fits force against positions of the same instant.
///
/// A force reading that is low-passed and late, set against a position read now, looks like
/// a wrong stiffness: while the finger closes, the force lags the position and the fitted
/// slope is low, and while it opens it is high. For an object whose force is linear in the
/// position over the lag, passing the positions through the same low-pass and delay as the
/// force restores the relation F_read = k x_aligned + c exactly (a linear filter commutes
/// with the affine law), so least squares, a Kalman filter or a network see the stiffness
/// and not the lag. Time, force, tangential force and the ground truth pass unchanged.
///
/// The positions go through [`adaptigrip_core::lag::LagLine`], the sensor's own low-pass and
/// interpolated delay; no heap, so it runs on the device.
///
/// ```
/// use adaptigrip_core::{Sample, StiffnessEstimator};
/// use adaptigrip_estimators::{LagAligned, Lsm, LsmSettings, SensorLag};
/// let lag = SensorLag { force_delay_s: 0.02, force_bandwidth_hz: 0.0 };
/// let mut e = LagAligned::new(Lsm::new(LsmSettings::default()).unwrap(), lag).unwrap();
/// // Force 2 N/mm × the position of two periods earlier.
/// let mut k = 0.0;
/// for i in 0..200 {
///     let t = i as f64 * 0.01;
///     let position = |t: f64| 0.5 + 0.3 * (3.0 * t).sin();
///     k = e.update(&Sample::new(t, 2.0 * position(t - 0.02), position(t)));
/// }
/// assert!((k - 2.0).abs() < 1e-6, "{k}");
/// ```
#[derive(Clone, Debug)]
pub struct LagAligned<E> {
    inner: E,
    lag: SensorLag,
    positions: LagLine,
}

impl<E: StiffnessEstimator> LagAligned<E> {
    /// `inner`, fed positions with `lag`; an invalid lag is refused, naming the field.
    pub fn new(inner: E, lag: SensorLag) -> Result<Self, EstimatorError> {
        lag.validate()?;
        Ok(Self {
            inner,
            lag,
            positions: LagLine::new(lag.force_delay_s, lag.force_bandwidth_hz),
        })
    }

    /// The wrapped estimator.
    pub fn inner(&self) -> &E {
        &self.inner
    }

    /// The lag the positions are given.
    pub fn lag(&self) -> SensorLag {
        self.lag
    }
}

impl<E: StiffnessEstimator> StiffnessEstimator for LagAligned<E> {
    fn update(&mut self, sample: &Sample) -> f64 {
        if !(sample.time_s.is_finite() && sample.position_mm.is_finite()) {
            // Nothing to align: the inner estimator's own rule for a bad sample applies.
            return self.inner.update(sample);
        }
        if self.lag.is_none() {
            return self.inner.update(sample);
        }
        let aligned = Sample {
            position_mm: self.positions.push(sample.time_s, sample.position_mm),
            ..*sample
        };
        self.inner.update(&aligned)
    }

    fn reset(&mut self) {
        self.inner.reset();
        self.positions.reset();
    }

    fn period_s(&self) -> Option<f64> {
        self.inner.period_s()
    }
}
