//! Any estimator, fed positions that are as late as the force reading.

use crate::{require_non_negative, EstimatorError};
use adaptigrip_core::lag::{low_pass_step, time_constant_s};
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
pub const MAX_ALIGNED_DELAY_SAMPLES: usize = 60;

impl SensorLag {
    /// Checks both fields; the error names the wrong one.
    pub fn validate(&self) -> Result<(), EstimatorError> {
        require_non_negative("force_delay_s", self.force_delay_s)?;
        require_non_negative("force_bandwidth_hz", self.force_bandwidth_hz)?;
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
/// The low-pass is the sensor's own update ([`adaptigrip_core::lag::low_pass_step`]) with
/// each sample's own period (so jitter is followed), and the delay is read by linear
/// interpolation in a fixed ring of recent samples, as the simulated sensor reads its
/// history; no heap, so it runs on the device.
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
    /// The low-pass's last input and output, and the time of the last sample.
    last: Option<(f64, f64, f64)>,
    /// (time, filtered position) of recent samples, a ring of `len` entries ending at `head`.
    history: [(f64, f64); MAX_ALIGNED_DELAY_SAMPLES + 2],
    head: usize,
    len: usize,
}

impl<E: StiffnessEstimator> LagAligned<E> {
    /// `inner`, fed positions with `lag`; an invalid lag is refused, naming the field.
    pub fn new(inner: E, lag: SensorLag) -> Result<Self, EstimatorError> {
        lag.validate()?;
        Ok(Self {
            inner,
            lag,
            last: None,
            history: [(0.0, 0.0); MAX_ALIGNED_DELAY_SAMPLES + 2],
            head: 0,
            len: 0,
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

    /// The position the force reading of `sample` belongs to: `sample.position_mm` through
    /// the low-pass, `force_delay_s` back (the oldest kept value before the history).
    fn aligned_position_mm(&mut self, sample: &Sample) -> f64 {
        let (t, x) = (sample.time_s, sample.position_mm);
        let filtered = match self.last {
            // The sensor's own update, on the positions.
            Some((t0, x0, y0)) if t > t0 => low_pass_step(
                time_constant_s(self.lag.force_bandwidth_hz),
                t - t0,
                x0,
                x,
                y0,
            ),
            Some((_, _, y0)) if self.lag.force_bandwidth_hz > 0.0 => y0,
            _ => x,
        };
        let filtered = if filtered.is_finite() { filtered } else { x };
        self.last = Some((t, x, filtered));
        let capacity = self.history.len();
        self.head = (self.head + 1) % capacity;
        self.history[self.head] = (t, filtered);
        self.len = (self.len + 1).min(capacity);
        if self.lag.force_delay_s <= 0.0 {
            return filtered;
        }
        let wanted = t - self.lag.force_delay_s;
        let mut later = self.history[self.head];
        for back in 1..self.len {
            let entry = self.history[(self.head + capacity - back) % capacity];
            if entry.0 <= wanted {
                let span = later.0 - entry.0;
                if span <= 0.0 {
                    return entry.1;
                }
                let w = (wanted - entry.0) / span;
                return entry.1 + w * (later.1 - entry.1);
            }
            later = entry;
        }
        later.1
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
            position_mm: self.aligned_position_mm(sample),
            ..*sample
        };
        self.inner.update(&aligned)
    }

    fn reset(&mut self) {
        self.inner.reset();
        self.last = None;
        self.head = 0;
        self.len = 0;
    }

    fn period_s(&self) -> Option<f64> {
        self.inner.period_s()
    }
}
