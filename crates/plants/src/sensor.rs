//! What the gripper measures: force with noise, position quantized by the encoder.

use rand::Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::error::check_non_negative;
use crate::PlantsError;

/// The force sensor and the position encoder. `Default` is the benchmark condition of
/// The benchmark condition: 0.02 N force noise, 0.001 mm position quantum.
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
}

impl Default for SensorSettings {
    fn default() -> Self {
        Self {
            force_noise_n: 0.02,
            position_quantum_mm: 0.001,
        }
    }
}

impl SensorSettings {
    /// Exact sensors: no force noise, no position quantization.
    pub fn ideal() -> Self {
        Self {
            force_noise_n: 0.0,
            position_quantum_mm: 0.0,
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
