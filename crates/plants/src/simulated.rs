//! A simulated gripper: object, fingertip, actuator and sensor behind the [`Plant`] trait.

use adaptigrip_core::lag::{low_pass_step, time_constant_s};
use adaptigrip_core::{Plant, PlantError, Sample};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::actuator::MAX_INNER_STEPS;
use crate::error::{check_finite, check_positive, invalid};
use crate::{
    Actuator, ActuatorSettings, ObjectModel, PlantsError, SensorSettings, VelocityLoopModel,
};
use adaptigrip_core::velocity_loop::{VelocityLoop, VelocityLoopSettings};

/// Displacement by which the object's step is perturbed to probe its stiffness, in mm.
pub const PROBE_DELTA_MM: f64 = 1e-6;

/// The smallest stiffness a [`SimulatedPlant`] reports, in N/mm (for objects that do not push
/// back at all, or push back on a plateau): reported stiffness is never 0 or NaN.
pub const MIN_REPORTED_STIFFNESS_N_PER_MM: f64 = 1e-9;

/// Most iterations of the series-fingertip solve and of the contact search.
const MAX_ITERATIONS: usize = 200;

/// A slow sinusoidal shift of the object's contact point (breathing, swelling):
/// drift(t) = amplitude * sin(2 pi t / period), so drift(0) = 0. Positive drift moves the
/// contact point away from the finger (less compression for the same finger position).
///
/// ```
/// use adaptigrip_plants::ZeroForceDrift;
/// let d = ZeroForceDrift { amplitude_mm: 0.2, period_s: 4.0 };
/// assert!((d.at_mm(1.0) - 0.2).abs() < 1e-12);
/// assert_eq!(d.at_mm(0.0), 0.0);
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ZeroForceDrift {
    /// Amplitude of the contact-point shift, in mm.
    pub amplitude_mm: f64,
    /// Period of the shift, in seconds.
    pub period_s: f64,
}

impl ZeroForceDrift {
    /// The contact-point shift at `time_s`, in mm.
    pub fn at_mm(&self, time_s: f64) -> f64 {
        let shift = self.amplitude_mm * (std::f64::consts::TAU * time_s / self.period_s).sin();
        if shift.is_finite() {
            shift
        } else {
            0.0
        }
    }

    /// Checks both fields; the error names the wrong one (as `zero_force_drift.*`).
    pub fn validate(&self) -> Result<(), PlantsError> {
        check_finite("zero_force_drift.amplitude_mm", self.amplitude_mm)?;
        check_positive("zero_force_drift.period_s", self.period_s)?;
        Ok(())
    }
}

/// Everything about a simulated gripper except the object. `Default` is the benchmark
/// condition on the ideal servo: T = 0.01 s, the default actuator (1 kHz, 5 ms first-order
/// lag, 100 mm/s) and sensor (0.02 N, 0.001 mm), an 8 N/mm fingertip, no drift, finger
/// touching the object. (The benchmark's `Conditions::default()` closes the velocity loop
/// with the firmware's instead, [`VelocityLoopModel::Firmware`].)
///
/// ```
/// use adaptigrip_plants::SimulationSettings;
/// let s = SimulationSettings::default();
/// assert_eq!(s.fingertip_n_per_mm, Some(8.0));
/// assert!(s.validate().is_ok());
/// let bad = SimulationSettings { fingertip_n_per_mm: Some(-8.0), ..s };
/// assert!(bad.validate().unwrap_err().to_string().contains("fingertip_n_per_mm"));
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SimulationSettings {
    /// Control period T, in seconds.
    pub period_s: f64,
    /// The inner velocity loop.
    pub actuator: ActuatorSettings,
    /// Force sensor and encoder.
    pub sensor: SensorSettings,
    /// Stiffness k_m of the fingertip spring in series with the object, in N/mm (`None`: rigid
    /// fingertip).
    pub fingertip_n_per_mm: Option<f64>,
    /// Plant-level shift of the object's contact point (`None`: none).
    pub zero_force_drift: Option<ZeroForceDrift>,
    /// Finger distance from the object at t = 0, in mm (negative: pressed in already).
    pub initial_gap_mm: f64,
    /// Standard deviation of the host's period around `period_s`, in seconds (0: every
    /// period lasts exactly `period_s`): each command is held for a period drawn from
    /// N(period_s, jitter²) clipped to [period_s / 2, 3 period_s / 2].
    pub period_jitter_s: f64,
    /// Seed of the actuator and sensor noise.
    pub seed: u64,
}

impl Default for SimulationSettings {
    fn default() -> Self {
        Self {
            period_s: 0.01,
            actuator: ActuatorSettings::default(),
            sensor: SensorSettings::default(),
            fingertip_n_per_mm: Some(8.0),
            zero_force_drift: None,
            initial_gap_mm: 0.0,
            period_jitter_s: 0.0,
            seed: 0,
        }
    }
}

impl SimulationSettings {
    /// Ideal actuator and sensor, rigid fingertip, no drift, no gap: the plant is exactly the
    /// object driven by position.
    ///
    /// ```
    /// let s = adaptigrip_plants::SimulationSettings::ideal(0.01);
    /// assert_eq!(s.fingertip_n_per_mm, None);
    /// assert_eq!(s.sensor.force_noise_n, 0.0);
    /// ```
    pub fn ideal(period_s: f64) -> Self {
        Self {
            period_s,
            actuator: ActuatorSettings::ideal(),
            sensor: SensorSettings::ideal(),
            fingertip_n_per_mm: None,
            zero_force_drift: None,
            initial_gap_mm: 0.0,
            period_jitter_s: 0.0,
            seed: 0,
        }
    }

    /// Checks every field; the error names the first one that is wrong.
    pub fn validate(&self) -> Result<(), PlantsError> {
        check_positive("period_s", self.period_s)?;
        self.actuator.validate()?;
        if self.period_s * self.actuator.inner_rate_hz > MAX_INNER_STEPS as f64 {
            return Err(invalid(
                "actuator.inner_rate_hz",
                self.actuator.inner_rate_hz,
                "more than 1e6 inner steps per period",
            ));
        }
        self.sensor.validate()?;
        if let Some(k) = self.fingertip_n_per_mm {
            check_positive("fingertip_n_per_mm", k)?;
        }
        if let Some(drift) = self.zero_force_drift {
            drift.validate()?;
        }
        check_finite("initial_gap_mm", self.initial_gap_mm)?;
        crate::error::check_non_negative("period_jitter_s", self.period_jitter_s)?;
        Ok(())
    }
}

/// A simulated gripper finger pressing an [`ObjectModel`], as a [`Plant`].
///
/// The chain, each period: the actuator's inner loop moves the finger
/// ([`Actuator`]); the finger position x (travel since t = 0 minus the initial gap) is shared
/// by the fingertip spring and the object, x = x_o + F / k_m + drift(t), solved for the
/// object's compression x_o (bracketed Illinois regula falsi on the object's
/// [`probe`](ObjectModel::probe), to 1e-13 mm relative); the object is advanced once with x_o
/// at the period end; the sensor reads F with noise and x quantized.
///
/// The ground-truth stiffness is the incremental one-period stiffness of the equivalent
/// object (object in series with the fingertip): the object's analytic
/// [`stiffness_n_per_mm`](ObjectModel::stiffness_n_per_mm) when it has one, else
/// (F(x_o + d) - F(x_o)) / d from the state before the step, d = [`PROBE_DELTA_MM`] in the
/// direction of motion; then 1 / (1/k_o + 1/k_m). Out of contact it is the stiffness just
/// past the contact point (found by a doubling search and bisection on probes); it is never 0
/// or NaN (floor [`MIN_REPORTED_STIFFNESS_N_PER_MM`]).
///
/// ```
/// use adaptigrip_core::Plant;
/// use adaptigrip_plants::{LinearObject, SimulatedPlant, SimulationSettings};
///
/// let object = Box::new(LinearObject::new(2.0).unwrap());
/// let settings = SimulationSettings { sensor: Default::default(), ..SimulationSettings::ideal(0.01) };
/// let mut plant = SimulatedPlant::new(object, settings).unwrap();
/// plant.actuate(50.0).unwrap(); // 0.5 mm in one period
/// assert!((plant.true_force_n() - 1.0).abs() < 1e-12);
/// assert_eq!(plant.read().unwrap().position_mm, 0.5);
/// ```
pub struct SimulatedPlant {
    object: Box<dyn ObjectModel>,
    settings: SimulationSettings,
    actuator: Actuator,
    /// The firmware's velocity loop, when it closes the actuator's
    /// ([`VelocityLoopModel::Firmware`]).
    velocity_loop: VelocityLoop,
    actuator_rng: ChaCha8Rng,
    sensor_rng: ChaCha8Rng,
    /// The period jitter's and the bias drift's draws (streams of their own, so the default
    /// conditions, which draw none, are unchanged by them).
    timing_rng: ChaCha8Rng,
    drift_rng: ChaCha8Rng,
    steps: u64,
    time_s: f64,
    /// The finger's travel since t = 0.
    travel_mm: f64,
    /// The motor's travel since t = 0 (the finger's, plus the play taken up).
    motor_mm: f64,
    /// The force sensor's state: low-passed force, recent (time, low-passed force) pairs
    /// for the delay, bias.
    sensed: SensedForce,
    compression_mm: f64,
    force_n: f64,
    stiffness_n_per_mm: f64,
}

impl std::fmt::Debug for SimulatedPlant {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SimulatedPlant")
            .field("settings", &self.settings)
            .field("time_s", &self.time_s)
            .field("finger_position_mm", &self.finger_position_mm())
            .field("compression_mm", &self.compression_mm)
            .field("force_n", &self.force_n)
            .field("stiffness_n_per_mm", &self.stiffness_n_per_mm)
            .finish_non_exhaustive()
    }
}

impl SimulatedPlant {
    /// A plant at t = 0 with the finger at rest `initial_gap_mm` from the object, after
    /// validating `settings`. The object is reset and advanced once (time 0, one period) to
    /// the initial finger position, so a negative gap starts preloaded.
    ///
    /// ```
    /// use adaptigrip_plants::{LinearObject, SimulatedPlant, SimulationSettings};
    /// let object = Box::new(LinearObject::new(2.0).unwrap());
    /// let bad = SimulationSettings { period_s: 0.0, ..Default::default() };
    /// let err = SimulatedPlant::new(object, bad).unwrap_err();
    /// assert!(err.to_string().contains("period_s"));
    /// ```
    pub fn new(
        object: Box<dyn ObjectModel>,
        settings: SimulationSettings,
    ) -> Result<Self, PlantsError> {
        settings.validate()?;
        let actuator = Actuator::new(settings.actuator)?;
        let (actuator_rng, sensor_rng) = noise_rngs(settings.seed);
        let (timing_rng, drift_rng) = rig_rngs(settings.seed);
        let mut plant = Self {
            object,
            settings,
            actuator,
            velocity_loop: VelocityLoop::new(VelocityLoopSettings::default()),
            actuator_rng,
            sensor_rng,
            timing_rng,
            drift_rng,
            steps: 0,
            time_s: 0.0,
            travel_mm: 0.0,
            motor_mm: 0.0,
            sensed: SensedForce::default(),
            compression_mm: 0.0,
            force_n: 0.0,
            stiffness_n_per_mm: MIN_REPORTED_STIFFNESS_N_PER_MM,
        };
        plant.reset();
        Ok(plant)
    }

    /// Back to t = 0: object untouched, finger at rest at the initial gap, noise reseeded.
    pub fn reset(&mut self) {
        self.object.reset();
        self.actuator.reset();
        self.velocity_loop.reset();
        (self.actuator_rng, self.sensor_rng) = noise_rngs(self.settings.seed);
        (self.timing_rng, self.drift_rng) = rig_rngs(self.settings.seed);
        self.steps = 0;
        self.time_s = 0.0;
        self.travel_mm = 0.0;
        self.motor_mm = 0.0;
        self.compression_mm = self.finger_position_mm();
        self.settle(0.0, self.settings.period_s, 1.0);
        self.sensed = SensedForce::default();
        self.sensed.start(self.force_n);
    }

    /// The encoder's position before quantization, in mm: the finger's, or with backlash
    /// the motor side's (which moves while the play is taken up and the finger does not).
    fn encoder_mm(&self) -> f64 {
        if self.settings.actuator.backlash_mm > 0.0 {
            self.motor_mm - self.settings.initial_gap_mm
        } else {
            self.finger_position_mm()
        }
    }

    /// The force the sensor reports before its white noise: the true force low-passed,
    /// delayed and biased (the true force itself under the default conditions).
    pub fn sensed_force_n(&self) -> f64 {
        let sensor = &self.settings.sensor;
        if sensor.force_delay_s <= 0.0
            && sensor.force_bandwidth_hz <= 0.0
            && sensor.force_bias_drift_n_per_sqrt_s <= 0.0
        {
            return self.force_n;
        }
        self.sensed.at(self.time_s - sensor.force_delay_s) + self.sensed.bias_n
    }

    /// Ground-truth generalized stiffness of the equivalent object (object in series with the
    /// fingertip) at the current state, in N/mm (finite, > 0).
    pub fn true_stiffness_n_per_mm(&self) -> f64 {
        self.stiffness_n_per_mm
    }

    /// The true contact force, without sensor noise, in N.
    pub fn true_force_n(&self) -> f64 {
        self.force_n
    }

    /// Simulated time, in seconds (a whole number of periods).
    pub fn time_s(&self) -> f64 {
        self.time_s
    }

    /// The true finger position, unquantized, in mm: travel since t = 0 minus the initial gap
    /// (0 at first touch of the undrifted contact point).
    pub fn finger_position_mm(&self) -> f64 {
        self.travel_mm - self.settings.initial_gap_mm
    }

    /// How far the object itself is squeezed past its contact point, in mm (the finger
    /// position less the fingertip's deflection and the plant-level drift).
    pub fn object_compression_mm(&self) -> f64 {
        self.compression_mm
    }

    /// The finger velocity at the end of the last period (the actuator's lag state), in mm/s.
    pub fn velocity_mm_s(&self) -> f64 {
        self.actuator.velocity_mm_s()
    }

    /// The settings the plant was built with.
    pub fn settings(&self) -> &SimulationSettings {
        &self.settings
    }

    /// The object, e.g. to inspect its state.
    pub fn object(&self) -> &dyn ObjectModel {
        self.object.as_ref()
    }

    /// Whether the grasp has damaged the object so far ([`ObjectModel::damaged`], e.g. a
    /// [`BreakableObject`](crate::BreakableObject) squeezed past its break force); cleared by
    /// [`reset`](Self::reset).
    pub fn object_damaged(&self) -> bool {
        self.object.damaged()
    }

    /// Solves the fingertip equation at `time_s`, advances the object and updates force and
    /// stiffness. `direction` is the sign of the finger motion over the step.
    fn settle(&mut self, time_s: f64, dt_s: f64, direction: f64) {
        let drift = self
            .settings
            .zero_force_drift
            .map_or(0.0, |d| d.at_mm(time_s));
        let target_mm = self.finger_position_mm() - drift;
        let compression = match self.settings.fingertip_n_per_mm {
            Some(k_m) => solve_series(self.object.as_ref(), time_s, dt_s, target_mm, k_m),
            None => target_mm,
        };
        let probed = if self.object.stiffness_n_per_mm().is_none() {
            Some(probe_stiffness(
                self.object.as_ref(),
                time_s,
                dt_s,
                compression,
                direction,
            ))
        } else {
            None
        };
        let force = self.object.advance(time_s, dt_s, compression);
        let force = if force.is_finite() {
            force.max(0.0)
        } else {
            0.0
        };
        let object_stiffness = self
            .object
            .stiffness_n_per_mm()
            .or(probed)
            .unwrap_or_else(|| {
                // The object stopped reporting an analytic stiffness: probe the new state.
                probe_stiffness(self.object.as_ref(), time_s, dt_s, compression, direction)
            });
        let object_stiffness = sanitize_stiffness(object_stiffness);
        let stiffness = self.with_fingertip(object_stiffness);
        self.compression_mm = compression;
        self.force_n = force;
        self.stiffness_n_per_mm = sanitize_stiffness(stiffness);
    }
    /// The stiffness of the object in series with the fingertip, in N/mm.
    fn with_fingertip(&self, object_stiffness_n_per_mm: f64) -> f64 {
        match self.settings.fingertip_n_per_mm {
            Some(k_m) => 1.0 / (1.0 / object_stiffness_n_per_mm + 1.0 / k_m),
            None => object_stiffness_n_per_mm,
        }
    }

    /// Moves the motor by `displacement_mm`, and the finger with it once the drive's play is
    /// taken up: the play operator, the finger stays until the motor has crossed the play,
    /// closing pushes it at the motor's position, opening at the motor plus the play.
    fn drive_mm(&mut self, displacement_mm: f64) {
        let backlash_mm = self.settings.actuator.backlash_mm;
        if backlash_mm > 0.0 {
            self.motor_mm += displacement_mm;
            self.travel_mm = self
                .travel_mm
                .clamp(self.motor_mm, self.motor_mm + backlash_mm);
        } else {
            self.travel_mm += displacement_mm;
            self.motor_mm = self.travel_mm;
        }
    }

    /// One period of `period_s` of the firmware's velocity loop toward `setpoint_mm_s`, one
    /// tick per inner step as the device runs it: the loop reads the quantized encoder and
    /// sets the duty, the motor moves for the tick at duty x its no-load speed through the
    /// actuator's lag, and the object and the sensor advance by the tick (as they do under
    /// a device, whose force at a sample is the last tick's, not the period's average:
    /// a damped object's force follows the velocity's ripple within the period). The clock
    /// ends at `end_s`.
    fn firmware_velocity_loop(&mut self, setpoint_mm_s: f64, period_s: f64, end_s: f64) {
        let steps = self.settings.actuator.inner_steps(period_s);
        let tick_s = period_s / steps as f64;
        let start_s = end_s - period_s;
        let motor_speed_mm_s = f64::from(self.velocity_loop.settings().motor_speed_mm_s());
        // The ground truth stays the one-period stiffness (the loop's), probed from the
        // state at the period's start: the ticks' own is the stiffness over 1 ms, which for a
        // damped object is c / 1 ms stiffer.
        let start = self
            .object
            .stiffness_n_per_mm()
            .is_none()
            .then(|| self.object.boxed_clone());
        let travel_before_mm = self.travel_mm;
        let mut motor_moved_mm = 0.0;
        for tick in 1..=steps {
            let encoder_mm = self.settings.sensor.quantize_mm(self.encoder_mm());
            // The device's arithmetic is f32: so is the shared loop's.
            self.velocity_loop.observe(encoder_mm as f32, tick_s as f32);
            let duty = self
                .velocity_loop
                .duty(setpoint_mm_s as f32, tick_s as f32)
                .clamp(-1.0, 1.0);
            let moved_mm = self.actuator.step(
                f64::from(duty) * motor_speed_mm_s,
                tick_s,
                &mut self.actuator_rng,
            );
            let time_s = if tick == steps {
                end_s
            } else {
                start_s + tick as f64 * tick_s
            };
            self.advance(moved_mm, time_s, tick_s, tick_s);
            motor_moved_mm += moved_mm;
        }
        if let (Some(start), None) = (start, self.object.stiffness_n_per_mm()) {
            let moved_mm = self.travel_mm - travel_before_mm;
            let direction = if moved_mm < 0.0 || (moved_mm == 0.0 && motor_moved_mm < 0.0) {
                -1.0
            } else {
                1.0
            };
            let object_stiffness = sanitize_stiffness(probe_stiffness(
                start.as_ref(),
                end_s,
                period_s,
                self.compression_mm,
                direction,
            ));
            self.stiffness_n_per_mm = sanitize_stiffness(self.with_fingertip(object_stiffness));
        }
    }

    /// Drives the motor by `displacement_mm` ([`Self::drive_mm`]), then advances the object
    /// to `time_s` over `dt_s` and the force sensor with it (its delay line kept for steps of
    /// at least half of `nominal_s`).
    fn advance(&mut self, displacement_mm: f64, time_s: f64, dt_s: f64, nominal_s: f64) {
        let before_mm = self.travel_mm;
        self.drive_mm(displacement_mm);
        let moved_mm = self.travel_mm - before_mm;
        let direction = if moved_mm < 0.0 || (moved_mm == 0.0 && displacement_mm < 0.0) {
            -1.0
        } else {
            1.0
        };
        self.settle(time_s, dt_s, direction);
        let sensor = self.settings.sensor;
        if sensor.force_delay_s > 0.0
            || sensor.force_bandwidth_hz > 0.0
            || sensor.force_bias_drift_n_per_sqrt_s > 0.0
        {
            let z: f64 = if sensor.force_bias_drift_n_per_sqrt_s > 0.0 {
                StandardNormal.sample(&mut self.drift_rng)
            } else {
                0.0
            };
            self.sensed.advance(
                time_s,
                dt_s,
                self.force_n,
                &sensor,
                z * sensor.force_bias_drift_n_per_sqrt_s * dt_s.sqrt(),
                nominal_s,
            );
        }
    }
}

impl Plant for SimulatedPlant {
    fn period_s(&self) -> f64 {
        self.settings.period_s
    }

    /// The sample of the current state: true force plus noise, quantized finger position, no
    /// tangential force, and the true stiffness. Does not advance time; each call draws fresh
    /// force noise.
    fn read(&mut self) -> Result<Sample, PlantError> {
        let sensor = &self.settings.sensor;
        let sensed = self.sensed_force_n();
        let position_mm = sensor.quantize_mm(self.encoder_mm());
        let sensor = &self.settings.sensor;
        Ok(Sample {
            time_s: self.time_s,
            force_n: sensor.measure_force_n(sensed, &mut self.sensor_rng),
            position_mm,
            tangential_force_n: 0.0,
            true_stiffness_n_per_mm: Some(self.stiffness_n_per_mm),
        })
    }

    /// Holds `velocity_mm_s` for one period through the inner loop, then advances the object
    /// and the clock. A NaN or infinite command is rejected and changes nothing.
    fn actuate(&mut self, velocity_mm_s: f64) -> Result<(), PlantError> {
        if !velocity_mm_s.is_finite() {
            return Err(PlantError::InvalidCommand { velocity_mm_s });
        }
        let nominal_s = self.settings.period_s;
        let jitter_s = self.settings.period_jitter_s;
        let period_s = if jitter_s > 0.0 {
            let z: f64 = StandardNormal.sample(&mut self.timing_rng);
            (nominal_s + z * jitter_s).clamp(0.5 * nominal_s, 1.5 * nominal_s)
        } else {
            nominal_s
        };
        self.steps += 1;
        self.time_s = if jitter_s > 0.0 {
            self.time_s + period_s
        } else {
            self.steps as f64 * nominal_s
        };
        match self.settings.actuator.velocity_loop {
            VelocityLoopModel::FirstOrder => {
                let displacement_mm =
                    self.actuator
                        .step(velocity_mm_s, period_s, &mut self.actuator_rng);
                self.advance(displacement_mm, self.time_s, period_s, nominal_s);
            }
            VelocityLoopModel::Firmware => {
                self.firmware_velocity_loop(velocity_mm_s, period_s, self.time_s)
            }
        }
        Ok(())
    }
}

/// The actuator's and the sensor's noise generators: two streams of one seed, so reading more
/// or less often does not change the actuator noise.
fn noise_rngs(seed: u64) -> (ChaCha8Rng, ChaCha8Rng) {
    let actuator = ChaCha8Rng::seed_from_u64(seed);
    let mut sensor = actuator.clone();
    sensor.set_stream(1);
    (actuator, sensor)
}

/// The jitter's and the bias drift's generators: streams 2 and 3 of the seed.
fn rig_rngs(seed: u64) -> (ChaCha8Rng, ChaCha8Rng) {
    let mut timing = ChaCha8Rng::seed_from_u64(seed);
    timing.set_stream(2);
    let mut drift = timing.clone();
    drift.set_stream(3);
    (timing, drift)
}

/// The force sensor's state under the rig effects: the low-pass output, a short history
/// of it for the delay, and the bias.
#[derive(Clone, Debug, Default)]
struct SensedForce {
    /// The true force at the last update (the low-pass's input).
    input_n: f64,
    /// The low-pass's output at the last update.
    filtered_n: f64,
    /// (time, filtered force) at the ends of the recent periods, oldest first.
    history: std::collections::VecDeque<(f64, f64)>,
    /// The bias of the reading, in N.
    bias_n: f64,
}

impl SensedForce {
    /// The state at t = 0 with the sensor settled on `force_n`.
    fn start(&mut self, force_n: f64) {
        self.input_n = force_n;
        self.filtered_n = force_n;
        self.history.clear();
        self.history.push_back((0.0, force_n));
        self.bias_n = 0.0;
    }

    /// One period of `dt_s` ending at `time_s` with the true force `force_n`: the low-pass
    /// (exact for an input linear over the period), the history kept for the delay, the
    /// bias moved by `bias_step_n`.
    fn advance(
        &mut self,
        time_s: f64,
        dt_s: f64,
        force_n: f64,
        sensor: &SensorSettings,
        bias_step_n: f64,
        nominal_period_s: f64,
    ) {
        // y' = (u - y) / tau with u linear from input_n to force_n over dt.
        self.filtered_n = low_pass_step(
            time_constant_s(sensor.force_bandwidth_hz),
            dt_s,
            self.input_n,
            force_n,
            self.filtered_n,
        );
        self.input_n = force_n;
        if !self.filtered_n.is_finite() {
            self.filtered_n = force_n;
        }
        self.history.push_back((time_s, self.filtered_n));
        // Keep what a reading `force_delay_s` back needs (periods are at least T/2 long).
        let keep = (sensor.force_delay_s / (0.5 * nominal_period_s)).ceil() as usize + 2;
        while self.history.len() > keep.max(2) {
            self.history.pop_front();
        }
        self.bias_n += bias_step_n;
    }

    /// The filtered force at `time_s`, linearly interpolated in the history (its oldest
    /// value before it).
    fn at(&self, time_s: f64) -> f64 {
        let Some(&(t_last, f_last)) = self.history.back() else {
            return self.filtered_n;
        };
        if time_s >= t_last {
            return f_last;
        }
        let mut later = (t_last, f_last);
        for &(t, f) in self.history.iter().rev().skip(1) {
            if t <= time_s {
                let w = (time_s - t) / (later.0 - t);
                return f + w * (later.1 - f);
            }
            later = (t, f);
        }
        later.1
    }
}

/// A finite stiffness >= the floor.
fn sanitize_stiffness(k: f64) -> f64 {
    if k.is_nan() {
        MIN_REPORTED_STIFFNESS_N_PER_MM
    } else {
        k.clamp(MIN_REPORTED_STIFFNESS_N_PER_MM, f64::MAX)
    }
}

/// A force reading of a probe: finite and >= 0 whatever the object returns.
fn probe_force(object: &dyn ObjectModel, time_s: f64, dt_s: f64, compression_mm: f64) -> f64 {
    let f = object.probe(time_s, dt_s, compression_mm);
    if f.is_finite() {
        f.max(0.0)
    } else if f > 0.0 {
        f64::MAX
    } else {
        0.0
    }
}

/// The object's compression x_o with x_o + F(x_o) / k_m = `target_mm`.
///
/// h(x_o) = x_o + F(x_o)/k_m - target is increasing (slope at least 1), h(target) =
/// F(target)/k_m is nonnegative and h(target - F(target)/k_m) is not positive, so the root is
/// bracketed; Illinois regula falsi with bisection fallback refines it to 1e-13 mm relative.
fn solve_series(object: &dyn ObjectModel, time_s: f64, dt_s: f64, target_mm: f64, k_m: f64) -> f64 {
    let h = |x: f64| x + probe_force(object, time_s, dt_s, x) / k_m - target_mm;
    let mut hi = target_mm;
    let mut h_hi = h(hi);
    if h_hi.is_nan() || h_hi <= 0.0 {
        return hi;
    }
    let mut lo = target_mm - h_hi;
    if !lo.is_finite() {
        lo = -f64::MAX;
    }
    let mut h_lo = h(lo);
    if h_lo >= 0.0 {
        return lo;
    }
    let tolerance_mm = 1e-13 * (1.0 + target_mm.abs());
    let mut side = 0_i8;
    for _ in 0..MAX_ITERATIONS {
        let mid = lo + 0.5 * (hi - lo);
        let secant = hi - h_hi * (hi - lo) / (h_hi - h_lo);
        let x = if secant > lo && secant < hi {
            secant
        } else {
            mid
        };
        let hx = h(x);
        if hx == 0.0 {
            return x;
        }
        if hx > 0.0 {
            hi = x;
            h_hi = hx;
            if side == 1 {
                h_lo *= 0.5;
            }
            side = 1;
        } else {
            lo = x;
            h_lo = hx;
            if side == -1 {
                h_hi *= 0.5;
            }
            side = -1;
        }
        if hi - lo <= tolerance_mm || hx.abs() <= tolerance_mm {
            break;
        }
    }
    // Prefer the side in contact with the smaller residual.
    if h_hi.abs() <= h_lo.abs() {
        hi
    } else {
        lo
    }
}

/// The object's incremental one-period stiffness at compression `compression_mm` from its
/// current (pre-step) state, by perturbation in the direction of motion; out of contact, the
/// stiffness just past the contact point.
fn probe_stiffness(
    object: &dyn ObjectModel,
    time_s: f64,
    dt_s: f64,
    compression_mm: f64,
    direction: f64,
) -> f64 {
    let f = |x: f64| probe_force(object, time_s, dt_s, x);
    let force = f(compression_mm);
    if force > 0.0 {
        let delta = PROBE_DELTA_MM * direction;
        return sanitize_stiffness((f(compression_mm + delta) - force) / delta);
    }
    // Out of contact: find the contact point ahead (doubling steps), then bisect to it.
    let mut lo = compression_mm;
    let mut step = PROBE_DELTA_MM;
    let mut hi = None;
    for _ in 0..MAX_ITERATIONS {
        let x = compression_mm + step;
        if !x.is_finite() {
            break;
        }
        if f(x) > 0.0 {
            hi = Some(x);
            break;
        }
        lo = x;
        step *= 2.0;
    }
    let Some(mut hi) = hi else {
        return MIN_REPORTED_STIFFNESS_N_PER_MM;
    };
    for _ in 0..MAX_ITERATIONS {
        if hi - lo <= 1e-3 * PROBE_DELTA_MM {
            break;
        }
        let mid = lo + 0.5 * (hi - lo);
        if f(mid) > 0.0 {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    sanitize_stiffness((f(hi + PROBE_DELTA_MM) - f(hi)) / PROBE_DELTA_MM)
}
