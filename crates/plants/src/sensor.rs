//! What the gripper measures: force with noise, position quantized by the encoder.

use rand::Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::error::check_non_negative;
use crate::PlantsError;

/// The force sensor and the position encoder. `Default` is the benchmark condition:
/// 0.02 N force noise, 0.001 mm position quantum, and none of the rig effects (no delay,
/// unlimited bandwidth, no bias drift).
///
/// The reading chain of the force, in the [`SimulatedPlant`](crate::SimulatedPlant): the
/// true force through a first-order low-pass of corner `force_bandwidth_hz` (updated once a
/// period, exact for a force linear over the period), delayed by `force_delay_s` (linear
/// interpolation between period ends), plus the bias (a random walk of
/// `force_bias_drift_n_per_sqrt_s`), plus white noise of `force_noise_n`.
///
/// ```
/// use adaptigrip_plants::SensorSettings;
/// let s = SensorSettings::default();
/// assert_eq!(s.quantize_mm(0.0123456), 0.012);
/// assert_eq!(SensorSettings::ideal().quantize_mm(0.0123456), 0.0123456);
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SensorSettings {
    /// Standard deviation of white Gaussian force noise, in N (0: exact).
    pub force_noise_n: f64,
    /// Position resolution: readings are rounded to a multiple of this, in mm (0: exact).
    pub position_quantum_mm: f64,
    /// Delay of the force reading, in seconds (0: none).
    pub force_delay_s: f64,
    /// Corner frequency of the sensor's first-order low-pass, in Hz (0: unfiltered).
    pub force_bandwidth_hz: f64,
    /// Bias drift of the force reading, a random walk: its standard deviation grows as
    /// this times √t, in N/√s (0: none).
    pub force_bias_drift_n_per_sqrt_s: f64,
}

impl Default for SensorSettings {
    fn default() -> Self {
        Self {
            force_noise_n: 0.02,
            position_quantum_mm: 0.001,
            force_delay_s: 0.0,
            force_bandwidth_hz: 0.0,
            force_bias_drift_n_per_sqrt_s: 0.0,
        }
    }
}

impl SensorSettings {
    /// Exact sensors: no force noise, no position quantization.
    pub fn ideal() -> Self {
        Self {
            force_noise_n: 0.0,
            position_quantum_mm: 0.0,
            force_delay_s: 0.0,
            force_bandwidth_hz: 0.0,
            force_bias_drift_n_per_sqrt_s: 0.0,
        }
    }

    /// Checks every field; the error names the first one that is wrong (as `sensor.*`).
    ///
    /// ```
    /// use adaptigrip_plants::SensorSettings;
    /// let bad = SensorSettings { force_noise_n: f64::NAN, ..Default::default() };
    /// assert!(bad.validate().unwrap_err().to_string().contains("sensor.force_noise_n"));
    /// ```
    pub fn validate(&self) -> Result<(), PlantsError> {
        check_non_negative("sensor.force_noise_n", self.force_noise_n)?;
        check_non_negative("sensor.position_quantum_mm", self.position_quantum_mm)?;
        check_non_negative("sensor.force_delay_s", self.force_delay_s)?;
        check_non_negative("sensor.force_bandwidth_hz", self.force_bandwidth_hz)?;
        check_non_negative(
            "sensor.force_bias_drift_n_per_sqrt_s",
            self.force_bias_drift_n_per_sqrt_s,
        )?;
        Ok(())
    }

    /// The encoder reading of `position_mm`: the nearest multiple of the quantum, in mm.
    pub fn quantize_mm(&self, position_mm: f64) -> f64 {
        let q = self.position_quantum_mm;
        if q > 0.0 {
            let quantized = (position_mm / q).round() * q;
            if quantized.is_finite() {
                quantized
            } else {
                position_mm
            }
        } else {
            position_mm
        }
    }

    /// A force reading of `force_n`: plus N(0, force_noise_n^2) noise, in N (may be negative,
    /// as a real sensor's).
    pub fn measure_force_n<R: Rng + ?Sized>(&self, force_n: f64, rng: &mut R) -> f64 {
        if self.force_noise_n > 0.0 {
            let z: f64 = StandardNormal.sample(rng);
            force_n + z * self.force_noise_n
        } else {
            force_n
        }
    }
}
