//! The finger's inner velocity loop: what the motor does with a velocity command.

use rand::Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::error::{check_non_negative, check_positive, invalid};
use crate::PlantsError;

/// Most inner-loop steps per control period (a guard against absurd rates).
pub const MAX_INNER_STEPS: usize = 1_000_000;

/// What closes the finger's inner velocity loop.
///
/// ```
/// use adaptigrip_plants::VelocityLoopModel;
/// assert_eq!(VelocityLoopModel::default(), VelocityLoopModel::FirstOrder);
/// assert_eq!(VelocityLoopModel::Firmware.to_string(), "firmware");
/// assert_eq!("first-order".parse::<VelocityLoopModel>(), Ok(VelocityLoopModel::FirstOrder));
/// ```
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum VelocityLoopModel {
    /// An ideal velocity servo: the finger follows the command through the first-order lag
    /// (the paper's model).
    #[default]
    FirstOrder,
    /// The firmware's own loop, the same code ([`adaptigrip_core::velocity_loop`], with the
    /// firmware's default settings): each inner step it reads the quantized encoder and sets
    /// a duty by feed-forward and PI; the motor's speed follows duty x its no-load speed
    /// through the first-order lag, saturated, as on a board whose motor the firmware's
    /// feed-forward was set for.
    Firmware,
}

impl VelocityLoopModel {
    /// The names, as scenario files and the CLI spell them.
    pub const NAMES: [&'static str; 2] = ["first-order", "firmware"];
}

impl std::fmt::Display for VelocityLoopModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::FirstOrder => "first-order",
            Self::Firmware => "firmware",
        })
    }
}

impl std::str::FromStr for VelocityLoopModel {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "first-order" => Ok(Self::FirstOrder),
            "firmware" => Ok(Self::Firmware),
            other => Err(format!(
                "unknown velocity loop \"{other}\" (valid: {})",
                Self::NAMES.join(", ")
            )),
        }
    }
}

/// The inner velocity loop that turns the commanded velocity v_d into finger motion. `Default`
/// is the ideal servo of the paper's model (and of the dataset generator): a 1 kHz loop,
/// 5 ms first-order lag, 100 mm/s saturation, no gain error, no velocity noise. The
/// benchmark's conditions (`Conditions::default()`) use the firmware's loop on the same
/// motor lag instead ([`VelocityLoopModel::Firmware`]).
///
/// ```
/// use adaptigrip_plants::ActuatorSettings;
/// let a = ActuatorSettings::default();
/// assert_eq!((a.lag_s, a.inner_rate_hz, a.max_velocity_mm_s), (0.005, 1000.0, 100.0));
/// assert!(ActuatorSettings::ideal().max_velocity_mm_s.is_infinite());
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ActuatorSettings {
    /// Time constant of the first-order velocity lag, in seconds (0: the velocity follows
    /// instantly).
    pub lag_s: f64,
    /// Rate of the inner velocity loop, in Hz (the control period is split into
    /// round(period * rate) inner steps, at least one).
    pub inner_rate_hz: f64,
    /// Velocity saturation, in mm/s (`f64::INFINITY`: none).
    pub max_velocity_mm_s: f64,
    /// Relative gain error of the velocity loop: the finger follows (1 + gain_error) v_d.
    pub gain_error: f64,
    /// Standard deviation of white velocity noise added every inner step, in mm/s.
    pub velocity_noise_mm_s: f64,
    /// Lost motion between the motor and the finger at a direction reversal, in mm (0:
    /// none): the [`SimulatedPlant`](crate::SimulatedPlant) moves the finger only once the
    /// motor has taken up this play, and its encoder reads the motor side.
    pub backlash_mm: f64,
    /// What closes the loop: an ideal servo, or the firmware's velocity loop on a motor of
    /// `lag_s` time constant (then `gain_error` scales the motor's speed).
    #[serde(default)]
    pub velocity_loop: VelocityLoopModel,
}

impl Default for ActuatorSettings {
    fn default() -> Self {
        Self {
            lag_s: 0.005,
            inner_rate_hz: 1000.0,
            max_velocity_mm_s: 100.0,
            gain_error: 0.0,
            velocity_noise_mm_s: 0.0,
            backlash_mm: 0.0,
            velocity_loop: VelocityLoopModel::FirstOrder,
        }
    }
}

impl ActuatorSettings {
    /// An ideal actuator: no lag, no saturation, no gain error, no noise. The finger moves
    /// exactly v_d * period each period.
    pub fn ideal() -> Self {
        Self {
            lag_s: 0.0,
            inner_rate_hz: 1000.0,
            max_velocity_mm_s: f64::INFINITY,
            gain_error: 0.0,
            velocity_noise_mm_s: 0.0,
            backlash_mm: 0.0,
            velocity_loop: VelocityLoopModel::FirstOrder,
        }
    }

    /// Checks every field; the error names the first one that is wrong (as `actuator.*`).
    ///
    /// ```
    /// use adaptigrip_plants::ActuatorSettings;
    /// let bad = ActuatorSettings { lag_s: -1.0, ..Default::default() };
    /// assert!(bad.validate().unwrap_err().to_string().contains("actuator.lag_s"));
    /// ```
    pub fn validate(&self) -> Result<(), PlantsError> {
        check_non_negative("actuator.lag_s", self.lag_s)?;
        check_positive("actuator.inner_rate_hz", self.inner_rate_hz)?;
        if self.max_velocity_mm_s.is_nan() || self.max_velocity_mm_s <= 0.0 {
            return Err(invalid(
                "actuator.max_velocity_mm_s",
                self.max_velocity_mm_s,
                "must be > 0 (infinity for no saturation)",
            ));
        }
        if !(self.gain_error.is_finite() && self.gain_error > -1.0) {
            return Err(invalid(
                "actuator.gain_error",
                self.gain_error,
                "must be finite and > -1",
            ));
        }
        check_non_negative("actuator.velocity_noise_mm_s", self.velocity_noise_mm_s)?;
        check_non_negative("actuator.backlash_mm", self.backlash_mm)?;
        Ok(())
    }

    /// Inner steps per control period of `period_s`: round(period * rate), at least 1.
    ///
    /// ```
    /// assert_eq!(adaptigrip_plants::ActuatorSettings::default().inner_steps(0.01), 10);
    /// ```
    pub fn inner_steps(&self, period_s: f64) -> usize {
        let n = (period_s * self.inner_rate_hz).round();
        if n.is_finite() && n >= 1.0 {
            (n as usize).min(MAX_INNER_STEPS)
        } else {
            1
        }
    }
}

/// The inner-loop model: its state is the finger velocity.
///
/// Each inner step of dt the reference v_r = clamp((1 + gain_error) v_d, ±v_max) is held, the
/// lag state follows it exactly (v <- v_r + (v - v_r) e^{-dt/lag}), and the finger moves by
/// the exact integral of the lag over the step plus the step's velocity noise, the total
/// velocity of the step saturated at ±v_max. Displacements are accumulated as
/// v_r * period + sum of deviations from v_r, so an ideal actuator moves exactly
/// v_d * period (one rounding) each period.
///
/// ```
/// use adaptigrip_plants::{Actuator, ActuatorSettings};
/// let mut a = Actuator::new(ActuatorSettings::ideal()).unwrap();
/// use rand::SeedableRng;
/// let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
/// assert_eq!(a.step(0.7, 0.01, &mut rng), 0.7 * 0.01);
/// ```
#[derive(Clone, Debug, PartialEq)]
pub struct Actuator {
    settings: ActuatorSettings,
    velocity_mm_s: f64,
}

impl Actuator {
    /// An actuator at rest, after validating `settings`.
    pub fn new(settings: ActuatorSettings) -> Result<Self, PlantsError> {
        settings.validate()?;
        Ok(Self {
            settings,
            velocity_mm_s: 0.0,
        })
    }

    /// The settings.
    pub fn settings(&self) -> &ActuatorSettings {
        &self.settings
    }

    /// The finger velocity (the lag state, without noise) at the end of the last step, in mm/s.
    pub fn velocity_mm_s(&self) -> f64 {
        self.velocity_mm_s
    }

    /// Back to rest.
    pub fn reset(&mut self) {
        self.velocity_mm_s = 0.0;
    }

    /// Runs the inner loop for one control period of `period_s` with command
    /// `velocity_mm_s` and returns the finger displacement, in mm. A non-finite command is
    /// treated as 0 (the plant rejects those before they get here).
    pub fn step<R: Rng + ?Sized>(&mut self, velocity_mm_s: f64, period_s: f64, rng: &mut R) -> f64 {
        let s = &self.settings;
        let v_max = s.max_velocity_mm_s;
        let command = if velocity_mm_s.is_finite() {
            velocity_mm_s
        } else {
            0.0
        };
        let reference = ((1.0 + s.gain_error) * command).clamp(-v_max, v_max);
        let n = s.inner_steps(period_s);
        let dt = period_s / n as f64;
        // Decay factor and the average of the decaying part over one step (both 0 without lag).
        let (decay, mean_decay) = if s.lag_s > 0.0 {
            let decay = (-dt / s.lag_s).exp();
            (decay, -(-dt / s.lag_s).exp_m1() * s.lag_s / dt)
        } else {
            (0.0, 0.0)
        };
        let mut deviation_mm = 0.0;
        let mut v = self.velocity_mm_s;
        for _ in 0..n {
            let noise = if s.velocity_noise_mm_s > 0.0 {
                let z: f64 = StandardNormal.sample(rng);
                z * s.velocity_noise_mm_s
            } else {
                0.0
            };
            let mean_velocity = reference + (v - reference) * mean_decay;
            let actual = (mean_velocity + noise).clamp(-v_max, v_max);
            deviation_mm += (actual - reference) * dt;
            v = reference + (v - reference) * decay;
        }
        self.velocity_mm_s = v;
        reference * period_s + deviation_mm
    }
}
