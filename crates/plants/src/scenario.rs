//! Scenario files: the benchmark conditions, the reference and the objects, in TOML.
//!
//! ```toml
//! [conditions]            # optional: overrides of the benchmark defaults
//! force_noise_n = 0.01
//!
//! [reference]             # optional: the benchmark trapezoid by default
//! kind = "trapezoid"      # or "step" (before_n, after_n, at_s) or "sine" (mean_n, amplitude_n, period_s)
//! low_n = 1.0
//! high_n = 6.0
//!
//! [[object]]
//! name = "foam"
//! model = "linear"
//! stiffness_n_per_mm = 0.4
//!
//! [[object]]
//! name = "random-7"
//! model = "generalized"
//! seed = 7
//! ```
//!
//! The file is read into a TOML table and walked by hand rather than deserialised with
//! serde derive, so that every error names the file, the object and the key (serde's
//! messages name neither the object nor, for tagged enums, the key).

use crate::ranges::{self as r, Range};
use crate::{
    BreakableObject, BurgersObject, ElastoplasticObject, GeneralizedObject, GeneratorSettings,
    HertzObject, KelvinVoigtObject, LinearObject, ObjectModel, PiecewiseObject, PlantsError,
    StandardLinearSolid, VelocityLoopModel, ZeroForceDrift,
};
use adaptigrip_core::{Reference, Sine, Step, Trapezoid};
use serde::Serialize;
use std::fmt;
use std::path::Path;
use toml::{Table, Value};

/// A scenario file that cannot be used, with where and why.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{file}: {place}: {message}")]
pub struct ScenarioError {
    /// The file (or `<builtin>` / `<string>`).
    pub file: String,
    /// Where in it: `[conditions] key`, `object "name" key`, ...
    pub place: String,
    /// What is wrong.
    pub message: String,
}

/// A part of a scenario (its conditions, reference or an object) whose values break their
/// documented ranges ([`crate::ranges`]) or a rule between two of them. The message names the
/// key, the value and the range or rule; the part's name is the caller's to add.
///
/// ```
/// use adaptigrip_plants::{Conditions, SpecError};
/// let slow = Conditions { period_s: 10.0, duration_s: 5.0, ..Conditions::default() };
/// let Err(SpecError::OutOfRange(e)) = slow.validate() else { panic!() };
/// assert_eq!((e.key.as_str(), e.value), ("period_s", 10.0));
/// ```
#[non_exhaustive]
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SpecError {
    /// A value outside its documented range.
    #[error(transparent)]
    OutOfRange(#[from] r::RangeError),
    /// A run of too few or too many control periods.
    #[error(transparent)]
    Steps(#[from] r::StepsError),
    /// A trapezoid whose high force is below its low one.
    #[error("`high_n` = {high_n} must be >= low_n ({low_n})")]
    HighBelowLow {
        /// The trapezoid's low force.
        low_n: f64,
        /// Its high force.
        high_n: f64,
    },
    /// A sinusoid that would ask for a force at or below zero.
    #[error("`amplitude_n` = {amplitude_n} must be below mean_n ({mean_n}): the target force must stay positive")]
    AmplitudeNotBelowMean {
        /// The sinusoid's mean force.
        mean_n: f64,
        /// Its amplitude.
        amplitude_n: f64,
    },
}

/// The conditions a run is simulated under (the benchmark defaults of `docs/architecture.md`), recorded in
/// every result.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Conditions {
    /// Control period T, in seconds.
    pub period_s: f64,
    /// Tracking duration after contact, in seconds.
    pub duration_s: f64,
    /// Standard deviation of the force sensor's noise, in newtons.
    pub force_noise_n: f64,
    /// Position quantization of the encoder, in millimetres.
    pub position_quantum_mm: f64,
    /// Time constant of the actuator's inner velocity loop, in seconds.
    pub velocity_lag_s: f64,
    /// Actuator velocity limit, in mm/s.
    pub max_velocity_mm_s: f64,
    /// Fingertip stiffness in series with every object, in N/mm.
    pub fingertip_n_per_mm: f64,
    /// Force at which contact is detected and tracking starts, in newtons.
    pub contact_force_n: f64,
    /// Closing velocity before contact, in mm/s.
    pub approach_velocity_mm_s: f64,
    /// Delay of the force reading, in seconds (0: none).
    pub force_delay_s: f64,
    /// Corner of the force sensor's first-order low-pass, in Hz (0: unfiltered).
    pub force_bandwidth_hz: f64,
    /// Bias drift of the force reading (a random walk), in N/√s (0: none).
    pub force_bias_drift_n_per_sqrt_s: f64,
    /// Lost motion of the drive at a direction reversal, in mm (0: none).
    pub backlash_mm: f64,
    /// Standard deviation of the host's control period, in seconds (0: none).
    pub period_jitter_s: f64,
    /// What closes the finger's velocity loop: an ideal first-order servo (the paper's
    /// model) or the firmware's own loop on the motor ([`VelocityLoopModel`]).
    pub velocity_loop: VelocityLoopModel,
    /// Seed of the sensor and actuator noise.
    pub seed: u64,
}

/// The names of the condition presets ([`Conditions::preset`]).
pub const CONDITION_PRESETS: &[&str] = &["default", "rig"];

impl Default for Conditions {
    fn default() -> Self {
        Self {
            period_s: 0.01,
            duration_s: 80.0,
            force_noise_n: 0.02,
            position_quantum_mm: 0.001,
            velocity_lag_s: 0.005,
            max_velocity_mm_s: 100.0,
            fingertip_n_per_mm: 8.0,
            contact_force_n: 0.5,
            approach_velocity_mm_s: 2.0,
            force_delay_s: 0.0,
            force_bandwidth_hz: 0.0,
            force_bias_drift_n_per_sqrt_s: 0.0,
            backlash_mm: 0.0,
            period_jitter_s: 0.0,
            velocity_loop: VelocityLoopModel::Firmware,
            seed: 1,
        }
    }
}

impl Conditions {
    /// The conditions of a real lead-screw gripper with a strain-gauge or tactile force
    /// sensor, driven by a host over USB: the effects the default conditions leave out,
    /// each at a typical value (`docs/architecture.md`, "The rig-like conditions", has the
    /// reasons and the datasheet figures they come from):
    ///
    /// | field | rig | default | typical because |
    /// |---|---|---|---|
    /// | `force_noise_n` | 0.05 N | 0.02 N | a 24-bit bridge amplifier on a 20-50 N strain-gauge cell, or a tactile sensor, resolves 0.02-0.1 N rms at 100 Hz |
    /// | `force_bandwidth_hz` | 20 Hz | unfiltered | the anti-alias/averaging filter of a strain-gauge amplifier at 80-100 samples/s, or a tactile sensor's 10-100 Hz bandwidth |
    /// | `force_delay_s` | 0.015 s | 0 | 1.5 periods: an 80 samples/s conversion (12.5 ms) plus the serial/USB transfer |
    /// | `force_bias_drift_n_per_sqrt_s` | 0.002 N/√s | 0 | strain-gauge zero drift of about 0.02 % of full scale per °C as the motor warms: 1σ ≈ 0.018 N over an 80 s run |
    /// | `backlash_mm` | 0.03 mm | 0 | lead-screw nut backlash is 0.01-0.05 mm for standard nuts (below 0.01 mm with anti-backlash nuts) |
    /// | `period_jitter_s` | 0.001 s | 0 | a non-real-time host over full-speed USB (1 ms frames): about 1 ms of period jitter |
    ///
    /// Everything else is as in [`Default`].
    ///
    /// ```
    /// use adaptigrip_plants::Conditions;
    /// let rig = Conditions::rig();
    /// assert_eq!(rig.backlash_mm, 0.03);
    /// assert_eq!(rig.period_s, Conditions::default().period_s);
    /// assert!(rig.validate().is_ok());
    /// ```
    pub fn rig() -> Self {
        Self {
            force_noise_n: 0.05,
            force_bandwidth_hz: 20.0,
            force_delay_s: 0.015,
            force_bias_drift_n_per_sqrt_s: 0.002,
            backlash_mm: 0.03,
            period_jitter_s: 0.001,
            ..Self::default()
        }
    }

    /// The preset called `name` (one of [`CONDITION_PRESETS`]): `default` (the benchmark's
    /// conditions, [`Default`]) or `rig` ([`Conditions::rig`]); an unknown name is an error
    /// that lists the valid ones.
    ///
    /// ```
    /// use adaptigrip_plants::Conditions;
    /// assert_eq!(Conditions::preset("default").unwrap(), Conditions::default());
    /// let err = Conditions::preset("lab").unwrap_err();
    /// assert!(err.contains("default, rig"), "{err}");
    /// ```
    pub fn preset(name: &str) -> Result<Self, String> {
        match name {
            "default" => Ok(Self::default()),
            "rig" => Ok(Self::rig()),
            other => Err(format!(
                "unknown condition preset \"{other}\" (valid: {})",
                CONDITION_PRESETS.join(", ")
            )),
        }
    }
}

impl Conditions {
    /// Checks every field against its documented range ([`crate::ranges`]) and the run's
    /// length in periods ([`ranges::TRACKING_STEPS`](crate::ranges::TRACKING_STEPS)); the
    /// message names the field and the range.
    ///
    /// ```
    /// use adaptigrip_plants::Conditions;
    /// assert!(Conditions::default().validate().is_ok());
    /// let long = Conditions { duration_s: 1e9, ..Conditions::default() };
    /// assert!(long.validate().unwrap_err().to_string().contains("(0, 3600] s"));
    /// let slow = Conditions { period_s: 10.0, duration_s: 5.0, ..Conditions::default() };
    /// assert!(slow.validate().unwrap_err().to_string().contains("[1e-4, 1] s"));
    /// ```
    pub fn validate(&self) -> Result<(), SpecError> {
        let checks = [
            ("period_s", self.period_s, r::PERIOD_S),
            ("duration_s", self.duration_s, r::DURATION_S),
            ("force_noise_n", self.force_noise_n, r::FORCE_NOISE_N),
            (
                "position_quantum_mm",
                self.position_quantum_mm,
                r::POSITION_QUANTUM_MM,
            ),
            ("velocity_lag_s", self.velocity_lag_s, r::VELOCITY_LAG_S),
            (
                "max_velocity_mm_s",
                self.max_velocity_mm_s,
                r::MAX_VELOCITY_MM_S,
            ),
            (
                "fingertip_n_per_mm",
                self.fingertip_n_per_mm,
                r::FINGERTIP_N_PER_MM,
            ),
            ("contact_force_n", self.contact_force_n, r::FORCE_N),
            (
                "approach_velocity_mm_s",
                self.approach_velocity_mm_s,
                r::APPROACH_VELOCITY_MM_S,
            ),
            ("force_delay_s", self.force_delay_s, r::FORCE_DELAY_S),
            (
                "force_bandwidth_hz",
                self.force_bandwidth_hz,
                r::FORCE_BANDWIDTH_HZ,
            ),
            (
                "force_bias_drift_n_per_sqrt_s",
                self.force_bias_drift_n_per_sqrt_s,
                r::FORCE_BIAS_DRIFT,
            ),
            ("backlash_mm", self.backlash_mm, r::BACKLASH_MM),
            ("period_jitter_s", self.period_jitter_s, r::PERIOD_JITTER_S),
        ];
        for (key, value, range) in checks {
            range.check(key, value)?;
        }
        Ok(r::check_steps(
            "duration_s",
            self.duration_s,
            self.period_s,
        )?)
    }
}

/// The target-force profile of a scenario.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum ReferenceSpec {
    /// The periodic trapezoid.
    Trapezoid(Trapezoid),
    /// A single step.
    Step(Step),
    /// A sinusoid.
    Sine(Sine),
}

impl Default for ReferenceSpec {
    fn default() -> Self {
        Self::Trapezoid(Trapezoid::default())
    }
}

impl ReferenceSpec {
    /// The reference as a trait object for the loop.
    pub fn build(&self) -> Box<dyn Reference + Send + Sync> {
        match *self {
            Self::Trapezoid(r) => Box::new(r),
            Self::Step(r) => Box::new(r),
            Self::Sine(r) => Box::new(r),
        }
    }

    /// Checks every field against its documented range ([`crate::ranges`]); the message
    /// names the field and the range.
    ///
    /// ```
    /// use adaptigrip_core::Sine;
    /// use adaptigrip_plants::ReferenceSpec;
    /// assert!(ReferenceSpec::default().validate().is_ok());
    /// let fast = ReferenceSpec::Sine(Sine { mean_n: 3.0, amplitude_n: 1.0, period_s: 1e-308 });
    /// assert!(fast.validate().unwrap_err().to_string().contains("period_s"));
    /// ```
    pub fn validate(&self) -> Result<(), SpecError> {
        let checks: Vec<(&str, f64, Range)> = match *self {
            Self::Trapezoid(t) => vec![
                ("low_n", t.low_n, r::FORCE_N),
                ("high_n", t.high_n, r::FORCE_N),
                ("rise_s", t.rise_s, r::REFERENCE_RAMP_S),
                ("hold_high_s", t.hold_high_s, r::REFERENCE_HOLD_S),
                ("fall_s", t.fall_s, r::REFERENCE_RAMP_S),
                ("hold_low_s", t.hold_low_s, r::REFERENCE_HOLD_S),
            ],
            Self::Step(t) => vec![
                ("before_n", t.before_n, r::FORCE_N),
                ("after_n", t.after_n, r::FORCE_N),
                ("at_s", t.at_s, r::REFERENCE_HOLD_S),
            ],
            Self::Sine(t) => vec![
                ("mean_n", t.mean_n, r::FORCE_N),
                ("amplitude_n", t.amplitude_n, r::FORCE_AMPLITUDE_N),
                ("period_s", t.period_s, r::REFERENCE_RAMP_S),
            ],
        };
        for (key, value, range) in checks {
            range.check(key, value)?;
        }
        match *self {
            Self::Trapezoid(t) if t.high_n < t.low_n => Err(SpecError::HighBelowLow {
                low_n: t.low_n,
                high_n: t.high_n,
            }),
            Self::Sine(t) if t.amplitude_n >= t.mean_n => Err(SpecError::AmplitudeNotBelowMean {
                mean_n: t.mean_n,
                amplitude_n: t.amplitude_n,
            }),
            _ => Ok(()),
        }
    }

    /// The sliding-RMSE window: the reference's cycle, or `fallback_s` for a step.
    pub fn cycle_s(&self, fallback_s: f64) -> f64 {
        self.build().cycle_s().unwrap_or(fallback_s)
    }
}

/// The mechanics of one object.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "model", rename_all = "snake_case")]
pub enum ModelSpec {
    /// F = k x.
    Linear {
        /// k, in N/mm.
        stiffness_n_per_mm: f64,
    },
    /// A random object of the paper's generalized-stiffness model (eq. 19), drawn from the
    /// training distribution with this seed.
    Generalized {
        /// Generator seed.
        seed: u64,
    },
    /// Hertzian contact F = K x^1.5.
    Hertz {
        /// K, in N/mm^1.5.
        k_n_per_mm1_5: f64,
    },
    /// Spring and dashpot in parallel.
    KelvinVoigt {
        /// Spring, in N/mm.
        stiffness_n_per_mm: f64,
        /// Dashpot, in N s/mm.
        damping_n_s_per_mm: f64,
    },
    /// A spring in parallel with a Maxwell arm (spring in series with a dashpot).
    StandardLinearSolid {
        /// Parallel spring, in N/mm.
        k_inf_n_per_mm: f64,
        /// Maxwell spring, in N/mm.
        k_maxwell_n_per_mm: f64,
        /// Maxwell dashpot, in N s/mm.
        damping_n_s_per_mm: f64,
    },
    /// A Maxwell element in series with a Kelvin-Voigt element.
    Burgers {
        /// Maxwell spring, in N/mm.
        k_maxwell_n_per_mm: f64,
        /// Maxwell dashpot, in N s/mm.
        c_maxwell_n_s_per_mm: f64,
        /// Kelvin spring, in N/mm.
        k_kelvin_n_per_mm: f64,
        /// Kelvin dashpot, in N s/mm.
        c_kelvin_n_s_per_mm: f64,
    },
    /// Elastic up to a yield force, hardening beyond it, elastic unloading, permanent set.
    Elastoplastic {
        /// Elastic slope, in N/mm.
        stiffness_n_per_mm: f64,
        /// Initial yield force, in N.
        yield_force_n: f64,
        /// Hardening modulus, in N/mm (0: perfectly plastic).
        hardening_n_per_mm: f64,
    },
    /// A piecewise-linear (usually stiffening) spring.
    Piecewise {
        /// Compressions where the slope changes, ascending, in mm.
        breakpoints_mm: Vec<f64>,
        /// Slopes, one more than breakpoints, in N/mm.
        stiffness_n_per_mm: Vec<f64>,
    },
}

impl ModelSpec {
    /// The model's name in scenario files.
    pub fn kind(&self) -> &'static str {
        match self {
            Self::Linear { .. } => "linear",
            Self::Generalized { .. } => "generalized",
            Self::Hertz { .. } => "hertz",
            Self::KelvinVoigt { .. } => "kelvin_voigt",
            Self::StandardLinearSolid { .. } => "standard_linear_solid",
            Self::Burgers { .. } => "burgers",
            Self::Elastoplastic { .. } => "elastoplastic",
            Self::Piecewise { .. } => "piecewise",
        }
    }

    fn build(&self) -> Result<Box<dyn ObjectModel>, PlantsError> {
        Ok(match self.clone() {
            Self::Linear { stiffness_n_per_mm } => Box::new(LinearObject::new(stiffness_n_per_mm)?),
            Self::Generalized { seed } => Box::new(GeneralizedObject::try_random(
                seed,
                &GeneratorSettings::default(),
            )?),
            Self::Hertz { k_n_per_mm1_5 } => Box::new(HertzObject::new(k_n_per_mm1_5)?),
            Self::KelvinVoigt {
                stiffness_n_per_mm,
                damping_n_s_per_mm,
            } => Box::new(KelvinVoigtObject::new(
                stiffness_n_per_mm,
                damping_n_s_per_mm,
            )?),
            Self::StandardLinearSolid {
                k_inf_n_per_mm,
                k_maxwell_n_per_mm,
                damping_n_s_per_mm,
            } => Box::new(StandardLinearSolid::new(
                k_inf_n_per_mm,
                k_maxwell_n_per_mm,
                damping_n_s_per_mm,
            )?),
            Self::Burgers {
                k_maxwell_n_per_mm,
                c_maxwell_n_s_per_mm,
                k_kelvin_n_per_mm,
                c_kelvin_n_s_per_mm,
            } => Box::new(BurgersObject::new(
                k_maxwell_n_per_mm,
                c_maxwell_n_s_per_mm,
                k_kelvin_n_per_mm,
                c_kelvin_n_s_per_mm,
            )?),
            Self::Elastoplastic {
                stiffness_n_per_mm,
                yield_force_n,
                hardening_n_per_mm,
            } => Box::new(ElastoplasticObject::new(
                stiffness_n_per_mm,
                yield_force_n,
                hardening_n_per_mm,
            )?),
            Self::Piecewise {
                breakpoints_mm,
                stiffness_n_per_mm,
            } => Box::new(PiecewiseObject::new(breakpoints_mm, stiffness_n_per_mm)?),
        })
    }
}

/// A named object of a scenario.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ObjectSpec {
    /// The object's name.
    pub name: String,
    /// Its mechanics.
    #[serde(flatten)]
    pub model: ModelSpec,
    /// Fingertip stiffness for this object, in N/mm (default: the conditions').
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fingertip_n_per_mm: Option<f64>,
    /// Slow sinusoidal zero-force drift of the contact point.
    #[serde(flatten, skip_serializing_if = "Option::is_none")]
    pub drift: Option<DriftSpec>,
    /// Force above which the object is damaged, in N.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub break_force_n: Option<f64>,
    /// Friction coefficient between fingertip and object (the grasp planner's mu).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub friction_mu: Option<f64>,
    /// The object's mass, in kg (what `grasp` lifts; its weight makes the tangential force).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mass_kg: Option<f64>,
}

/// Zero-force drift of an object: the contact point moves by `drift_mm` sin(2 pi t / period).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct DriftSpec {
    /// Amplitude, in mm.
    pub drift_mm: f64,
    /// Period, in s.
    pub drift_period_s: f64,
}

impl DriftSpec {
    /// The plant's drift model.
    pub fn to_plant(self) -> ZeroForceDrift {
        ZeroForceDrift {
            amplitude_mm: self.drift_mm,
            period_s: self.drift_period_s,
        }
    }
}

impl ObjectSpec {
    /// An object of `model` with no optional keys.
    pub fn new(name: &str, model: ModelSpec) -> Self {
        Self {
            name: name.to_string(),
            model,
            fingertip_n_per_mm: None,
            drift: None,
            break_force_n: None,
            friction_mu: None,
            mass_kg: None,
        }
    }

    /// Checks every parameter against its documented range ([`crate::ranges`]); the message
    /// names the key and the range (the object's name is the caller's to add).
    ///
    /// ```
    /// use adaptigrip_plants::{ModelSpec, ObjectSpec};
    /// let stiff = ObjectSpec::new("steel", ModelSpec::Linear { stiffness_n_per_mm: 1e200 });
    /// assert!(stiff.validate().unwrap_err().to_string().contains("[1e-9, 1e9] N/mm"));
    /// ```
    pub fn validate(&self) -> Result<(), SpecError> {
        use ModelSpec::*;
        let k = r::STIFFNESS_N_PER_MM;
        let c = r::DAMPING_N_S_PER_MM;
        let mut checks: Vec<(&str, f64, Range)> = match &self.model {
            Linear { stiffness_n_per_mm } => vec![("stiffness_n_per_mm", *stiffness_n_per_mm, k)],
            Generalized { .. } => vec![],
            Hertz { k_n_per_mm1_5 } => {
                vec![("k_n_per_mm1_5", *k_n_per_mm1_5, r::HERTZ_K_N_PER_MM1_5)]
            }
            KelvinVoigt {
                stiffness_n_per_mm,
                damping_n_s_per_mm,
            } => vec![
                ("stiffness_n_per_mm", *stiffness_n_per_mm, k),
                ("damping_n_s_per_mm", *damping_n_s_per_mm, c),
            ],
            StandardLinearSolid {
                k_inf_n_per_mm,
                k_maxwell_n_per_mm,
                damping_n_s_per_mm,
            } => vec![
                ("k_inf_n_per_mm", *k_inf_n_per_mm, k),
                ("k_maxwell_n_per_mm", *k_maxwell_n_per_mm, k),
                ("damping_n_s_per_mm", *damping_n_s_per_mm, c),
            ],
            Burgers {
                k_maxwell_n_per_mm,
                c_maxwell_n_s_per_mm,
                k_kelvin_n_per_mm,
                c_kelvin_n_s_per_mm,
            } => vec![
                ("k_maxwell_n_per_mm", *k_maxwell_n_per_mm, k),
                ("c_maxwell_n_s_per_mm", *c_maxwell_n_s_per_mm, c),
                ("k_kelvin_n_per_mm", *k_kelvin_n_per_mm, k),
                ("c_kelvin_n_s_per_mm", *c_kelvin_n_s_per_mm, c),
            ],
            Elastoplastic {
                stiffness_n_per_mm,
                yield_force_n,
                hardening_n_per_mm,
            } => vec![
                ("stiffness_n_per_mm", *stiffness_n_per_mm, k),
                ("yield_force_n", *yield_force_n, r::FORCE_N),
                (
                    "hardening_n_per_mm",
                    *hardening_n_per_mm,
                    r::HARDENING_N_PER_MM,
                ),
            ],
            Piecewise {
                breakpoints_mm,
                stiffness_n_per_mm,
            } => breakpoints_mm
                .iter()
                .map(|b| ("breakpoints_mm", *b, r::BREAKPOINT_MM))
                .chain(
                    stiffness_n_per_mm
                        .iter()
                        .map(|s| ("stiffness_n_per_mm", *s, k)),
                )
                .collect(),
        };
        let optional = [
            (
                "fingertip_n_per_mm",
                self.fingertip_n_per_mm,
                r::FINGERTIP_N_PER_MM,
            ),
            ("drift_mm", self.drift.map(|d| d.drift_mm), r::DRIFT_MM),
            (
                "drift_period_s",
                self.drift.map(|d| d.drift_period_s),
                r::DRIFT_PERIOD_S,
            ),
            ("break_force_n", self.break_force_n, r::FORCE_N),
            ("friction_mu", self.friction_mu, r::FRICTION_MU),
            ("mass_kg", self.mass_kg, r::MASS_KG),
        ];
        checks.extend(
            optional
                .into_iter()
                .filter_map(|(key, value, range)| value.map(|v| (key, v, range))),
        );
        for (key, value, range) in checks {
            range.check(key, value)?;
        }
        Ok(())
    }

    /// The object's model, ready for a simulated plant (wrapped to record damage when it has
    /// a break force).
    pub fn build(&self) -> Result<Box<dyn ObjectModel>, PlantsError> {
        let model = self.model.build()?;
        Ok(match self.break_force_n {
            Some(f) => Box::new(BreakableObject::new(model, f)?),
            None => model,
        })
    }
}

impl fmt::Display for ObjectSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let params = serde_json::to_value(&self.model).unwrap_or_default();
        let mut parts = Vec::new();
        if let Some(map) = params.as_object() {
            for (k, v) in map {
                if k != "model" {
                    parts.push(format!("{k} = {v}"));
                }
            }
        }
        let optional = [
            ("fingertip_n_per_mm", self.fingertip_n_per_mm),
            ("drift_mm", self.drift.map(|d| d.drift_mm)),
            ("drift_period_s", self.drift.map(|d| d.drift_period_s)),
            ("break_force_n", self.break_force_n),
            ("friction_mu", self.friction_mu),
            ("mass_kg", self.mass_kg),
        ];
        for (k, v) in optional {
            if let Some(v) = v {
                parts.push(format!("{k} = {v}"));
            }
        }
        write!(
            f,
            "{}: {} ({})",
            self.name,
            self.model.kind(),
            parts.join(", ")
        )
    }
}

/// A whole scenario: conditions, reference, objects.
#[derive(Debug, Clone, PartialEq, Serialize, Default)]
pub struct Scenario {
    /// The simulation conditions.
    pub conditions: Conditions,
    /// The target force.
    pub reference: ReferenceSpec,
    /// The objects, in file order.
    pub objects: Vec<ObjectSpec>,
}

impl Scenario {
    /// Reads and validates a scenario file.
    pub fn from_path(path: &Path) -> Result<Self, ScenarioError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| ScenarioError {
            file: file.clone(),
            place: "file".into(),
            message: format!("cannot read: {e}"),
        })?;
        Self::from_toml(&text, &file)
    }

    /// Parses and validates scenario text; `file` names it in errors.
    pub fn from_toml(text: &str, file: &str) -> Result<Self, ScenarioError> {
        let err = |place: &str, message: String| ScenarioError {
            file: file.to_string(),
            place: place.to_string(),
            message,
        };
        let table: Table = text
            .parse()
            .map_err(|e: toml::de::Error| err("syntax", e.to_string().trim().to_string()))?;
        let mut scenario = Scenario::default();
        for (key, value) in &table {
            match key.as_str() {
                "conditions" => {
                    let t = as_table(value)
                        .ok_or_else(|| err("[conditions]", "must be a table".into()))?;
                    scenario.conditions = parse_conditions(t, file)?;
                }
                "reference" => {
                    let t = as_table(value)
                        .ok_or_else(|| err("[reference]", "must be a table".into()))?;
                    scenario.reference = parse_reference(t, file)?;
                }
                "object" => {
                    let list = value.as_array().ok_or_else(|| {
                        err(
                            "object",
                            "must be an array of tables: write [[object]]".into(),
                        )
                    })?;
                    for (index, item) in list.iter().enumerate() {
                        let t = as_table(item).ok_or_else(|| {
                            err(&format!("object #{}", index + 1), "must be a table".into())
                        })?;
                        scenario.objects.push(parse_object(t, index, file)?);
                    }
                }
                other => {
                    return Err(err(
                        other,
                        "unknown top-level key (expected [conditions], [reference] or [[object]])"
                            .into(),
                    ))
                }
            }
        }
        let mut seen = std::collections::HashSet::new();
        for o in &scenario.objects {
            if !seen.insert(o.name.clone()) {
                return Err(err(
                    &format!("object \"{}\"", o.name),
                    "name used twice".into(),
                ));
            }
        }
        Ok(scenario)
    }

    /// The object called `name`.
    pub fn object(&self, name: &str) -> Option<&ObjectSpec> {
        self.objects.iter().find(|o| o.name == name)
    }

    /// The objects in the scenario-file format (`[[object]]` tables).
    pub fn objects_toml(&self) -> Result<String, toml::ser::Error> {
        #[derive(Serialize)]
        struct Objects<'a> {
            object: &'a [ObjectSpec],
        }
        toml::to_string(&Objects {
            object: &self.objects,
        })
    }
}

fn as_table(value: &Value) -> Option<&Table> {
    value.as_table()
}

/// Reads keys of one table, checking each and remembering which were used.
struct Fields<'a> {
    table: &'a Table,
    file: &'a str,
    place: String,
}

impl<'a> Fields<'a> {
    fn err(&self, key: &str, message: impl Into<String>) -> ScenarioError {
        ScenarioError {
            file: self.file.to_string(),
            place: if key.is_empty() {
                self.place.clone()
            } else {
                format!("{} key `{key}`", self.place)
            },
            message: message.into(),
        }
    }

    /// The number at `key`, if present, checked against `range` (NaN and infinities
    /// included: they are outside every range); the error names the key and the range.
    fn ranged(&self, key: &str, range: &Range) -> Result<Option<f64>, ScenarioError> {
        let v = match self.table.get(key) {
            None => return Ok(None),
            Some(Value::Float(v)) => *v,
            Some(Value::Integer(v)) => *v as f64,
            Some(other) => {
                return Err(self.err(
                    key,
                    format!("must be a number in {range}, got {}", other.type_str()),
                ))
            }
        };
        if range.contains(v) {
            Ok(Some(v))
        } else {
            Err(self.err(key, range.message(v)))
        }
    }

    /// [`ranged`](Self::ranged), and the key must be there.
    fn required(&self, key: &str, range: &Range) -> Result<f64, ScenarioError> {
        self.ranged(key, range)?
            .ok_or_else(|| self.err(key, format!("is required (a number in {range})")))
    }

    fn unsigned(&self, key: &str) -> Result<Option<u64>, ScenarioError> {
        match self.table.get(key) {
            None => Ok(None),
            Some(Value::Integer(v)) if *v >= 0 => Ok(Some(*v as u64)),
            Some(other) => Err(self.err(
                key,
                format!("must be a non-negative integer, got {}", other),
            )),
        }
    }

    fn numbers(&self, key: &str, range: &Range) -> Result<Vec<f64>, ScenarioError> {
        let list = match self.table.get(key) {
            None => return Err(self.err(key, format!("is required (numbers in {range})"))),
            Some(Value::Array(list)) => list,
            Some(other) => {
                return Err(self.err(
                    key,
                    format!(
                        "must be an array of numbers in {range}, got {}",
                        other.type_str()
                    ),
                ))
            }
        };
        list.iter()
            .enumerate()
            .map(|(i, v)| {
                let x = match v {
                    Value::Float(x) => *x,
                    Value::Integer(x) => *x as f64,
                    other => {
                        return Err(self.err(
                            key,
                            format!(
                                "entry {} must be a number in {range}, got {}",
                                i + 1,
                                other.type_str()
                            ),
                        ))
                    }
                };
                if range.contains(x) {
                    Ok(x)
                } else {
                    Err(self.err(key, format!("entry {} {}", i + 1, range.message(x))))
                }
            })
            .collect()
    }

    fn string(&self, key: &str) -> Result<Option<&'a str>, ScenarioError> {
        match self.table.get(key) {
            None => Ok(None),
            Some(Value::String(s)) => Ok(Some(s.as_str())),
            Some(other) => {
                Err(self.err(key, format!("must be a string, got {}", other.type_str())))
            }
        }
    }

    fn only(&self, allowed: &[&str]) -> Result<(), ScenarioError> {
        for key in self.table.keys() {
            if !allowed.contains(&key.as_str()) {
                return Err(self.err(
                    key,
                    format!("unknown key (allowed here: {})", allowed.join(", ")),
                ));
            }
        }
        Ok(())
    }
}

fn parse_conditions(table: &Table, file: &str) -> Result<Conditions, ScenarioError> {
    let f = Fields {
        table,
        file,
        place: "[conditions]".into(),
    };
    f.only(&[
        "period_s",
        "duration_s",
        "force_noise_n",
        "position_quantum_mm",
        "velocity_lag_s",
        "max_velocity_mm_s",
        "fingertip_n_per_mm",
        "contact_force_n",
        "approach_velocity_mm_s",
        "force_delay_s",
        "force_bandwidth_hz",
        "force_bias_drift_n_per_sqrt_s",
        "backlash_mm",
        "period_jitter_s",
        "velocity_loop",
        "preset",
        "seed",
    ])?;
    // A preset is the base the other keys override.
    let d = match f.string("preset")? {
        Some(name) => Conditions::preset(name).map_err(|message| f.err("preset", message))?,
        None => Conditions::default(),
    };
    let conditions = Conditions {
        period_s: f.ranged("period_s", &r::PERIOD_S)?.unwrap_or(d.period_s),
        duration_s: f
            .ranged("duration_s", &r::DURATION_S)?
            .unwrap_or(d.duration_s),
        force_noise_n: f
            .ranged("force_noise_n", &r::FORCE_NOISE_N)?
            .unwrap_or(d.force_noise_n),
        position_quantum_mm: f
            .ranged("position_quantum_mm", &r::POSITION_QUANTUM_MM)?
            .unwrap_or(d.position_quantum_mm),
        velocity_lag_s: f
            .ranged("velocity_lag_s", &r::VELOCITY_LAG_S)?
            .unwrap_or(d.velocity_lag_s),
        max_velocity_mm_s: f
            .ranged("max_velocity_mm_s", &r::MAX_VELOCITY_MM_S)?
            .unwrap_or(d.max_velocity_mm_s),
        fingertip_n_per_mm: f
            .ranged("fingertip_n_per_mm", &r::FINGERTIP_N_PER_MM)?
            .unwrap_or(d.fingertip_n_per_mm),
        contact_force_n: f
            .ranged("contact_force_n", &r::FORCE_N)?
            .unwrap_or(d.contact_force_n),
        approach_velocity_mm_s: f
            .ranged("approach_velocity_mm_s", &r::APPROACH_VELOCITY_MM_S)?
            .unwrap_or(d.approach_velocity_mm_s),
        force_delay_s: f
            .ranged("force_delay_s", &r::FORCE_DELAY_S)?
            .unwrap_or(d.force_delay_s),
        force_bandwidth_hz: f
            .ranged("force_bandwidth_hz", &r::FORCE_BANDWIDTH_HZ)?
            .unwrap_or(d.force_bandwidth_hz),
        force_bias_drift_n_per_sqrt_s: f
            .ranged("force_bias_drift_n_per_sqrt_s", &r::FORCE_BIAS_DRIFT)?
            .unwrap_or(d.force_bias_drift_n_per_sqrt_s),
        backlash_mm: f
            .ranged("backlash_mm", &r::BACKLASH_MM)?
            .unwrap_or(d.backlash_mm),
        period_jitter_s: f
            .ranged("period_jitter_s", &r::PERIOD_JITTER_S)?
            .unwrap_or(d.period_jitter_s),
        velocity_loop: match f.string("velocity_loop")? {
            Some(name) => name
                .parse()
                .map_err(|message| f.err("velocity_loop", message))?,
            None => d.velocity_loop,
        },
        seed: f.unsigned("seed")?.unwrap_or(d.seed),
    };
    // The run's length in periods bounds its work and memory.
    let key = if table.contains_key("duration_s") || !table.contains_key("period_s") {
        "duration_s"
    } else {
        "period_s"
    };
    r::check_steps("duration_s", conditions.duration_s, conditions.period_s)
        .map_err(|e| f.err(key, e.to_string()))?;
    Ok(conditions)
}

fn parse_reference(table: &Table, file: &str) -> Result<ReferenceSpec, ScenarioError> {
    let f = Fields {
        table,
        file,
        place: "[reference]".into(),
    };
    let kind = f.string("kind")?.unwrap_or("trapezoid");
    match kind {
        "trapezoid" => {
            f.only(&[
                "kind",
                "low_n",
                "high_n",
                "rise_s",
                "hold_high_s",
                "fall_s",
                "hold_low_s",
            ])?;
            let d = Trapezoid::default();
            let r = Trapezoid {
                low_n: f.ranged("low_n", &r::FORCE_N)?.unwrap_or(d.low_n),
                high_n: f.ranged("high_n", &r::FORCE_N)?.unwrap_or(d.high_n),
                rise_s: f
                    .ranged("rise_s", &r::REFERENCE_RAMP_S)?
                    .unwrap_or(d.rise_s),
                hold_high_s: f
                    .ranged("hold_high_s", &r::REFERENCE_HOLD_S)?
                    .unwrap_or(d.hold_high_s),
                fall_s: f
                    .ranged("fall_s", &r::REFERENCE_RAMP_S)?
                    .unwrap_or(d.fall_s),
                hold_low_s: f
                    .ranged("hold_low_s", &r::REFERENCE_HOLD_S)?
                    .unwrap_or(d.hold_low_s),
            };
            if r.high_n < r.low_n {
                return Err(f.err("high_n", format!("must be >= low_n ({})", r.low_n)));
            }
            Ok(ReferenceSpec::Trapezoid(r))
        }
        "step" => {
            f.only(&["kind", "before_n", "after_n", "at_s"])?;
            Ok(ReferenceSpec::Step(Step {
                before_n: f.ranged("before_n", &r::FORCE_N)?.unwrap_or(1.0),
                after_n: f.required("after_n", &r::FORCE_N)?,
                at_s: f.ranged("at_s", &r::REFERENCE_HOLD_S)?.unwrap_or(0.0),
            }))
        }
        "sine" => {
            f.only(&["kind", "mean_n", "amplitude_n", "period_s"])?;
            let r = Sine {
                mean_n: f.required("mean_n", &r::FORCE_N)?,
                amplitude_n: f
                    .ranged("amplitude_n", &r::FORCE_AMPLITUDE_N)?
                    .unwrap_or(0.0),
                period_s: f.required("period_s", &r::REFERENCE_RAMP_S)?,
            };
            if r.amplitude_n >= r.mean_n {
                return Err(f.err(
                    "amplitude_n",
                    "must be below mean_n: the target force must stay positive",
                ));
            }
            Ok(ReferenceSpec::Sine(r))
        }
        other => Err(f.err(
            "kind",
            format!("unknown reference kind \"{other}\" (expected trapezoid, step or sine)"),
        )),
    }
}

fn parse_object(table: &Table, index: usize, file: &str) -> Result<ObjectSpec, ScenarioError> {
    let mut f = Fields {
        table,
        file,
        place: format!("object #{}", index + 1),
    };
    let name = f
        .string("name")?
        .ok_or_else(|| f.err("name", "is required"))?
        .to_string();
    if name.trim().is_empty() {
        return Err(f.err("name", "must not be empty"));
    }
    f.place = format!("object \"{name}\"");
    let model = f
        .string("model")?
        .ok_or_else(|| f.err("model", "is required (linear or generalized)"))?;
    const COMMON: [&str; 8] = [
        "name",
        "model",
        "fingertip_n_per_mm",
        "drift_mm",
        "drift_period_s",
        "break_force_n",
        "friction_mu",
        "mass_kg",
    ];
    let with_common = |keys: &[&'static str]| -> Vec<&'static str> {
        COMMON.iter().copied().chain(keys.iter().copied()).collect()
    };
    let model = match model {
        "linear" => {
            f.only(&with_common(&["stiffness_n_per_mm"]))?;
            ModelSpec::Linear {
                stiffness_n_per_mm: f.required("stiffness_n_per_mm", &r::STIFFNESS_N_PER_MM)?,
            }
        }
        "generalized" => {
            f.only(&with_common(&["seed"]))?;
            ModelSpec::Generalized {
                seed: f
                    .unsigned("seed")?
                    .ok_or_else(|| f.err("seed", "is required"))?,
            }
        }
        "hertz" => {
            f.only(&with_common(&["k_n_per_mm1_5"]))?;
            ModelSpec::Hertz { k_n_per_mm1_5: f.required("k_n_per_mm1_5", &r::HERTZ_K_N_PER_MM1_5)? }
        }
        "kelvin_voigt" => {
            f.only(&with_common(&["stiffness_n_per_mm", "damping_n_s_per_mm"]))?;
            ModelSpec::KelvinVoigt {
                stiffness_n_per_mm: f.required("stiffness_n_per_mm", &r::STIFFNESS_N_PER_MM)?,
                damping_n_s_per_mm: f.required("damping_n_s_per_mm", &r::DAMPING_N_S_PER_MM)?,
            }
        }
        "standard_linear_solid" => {
            f.only(&with_common(&["k_inf_n_per_mm", "k_maxwell_n_per_mm", "damping_n_s_per_mm"]))?;
            ModelSpec::StandardLinearSolid {
                k_inf_n_per_mm: f.required("k_inf_n_per_mm", &r::STIFFNESS_N_PER_MM)?,
                k_maxwell_n_per_mm: f.required("k_maxwell_n_per_mm", &r::STIFFNESS_N_PER_MM)?,
                damping_n_s_per_mm: f.required("damping_n_s_per_mm", &r::DAMPING_N_S_PER_MM)?,
            }
        }
        "burgers" => {
            f.only(&with_common(&[
                "k_maxwell_n_per_mm",
                "c_maxwell_n_s_per_mm",
                "k_kelvin_n_per_mm",
                "c_kelvin_n_s_per_mm",
            ]))?;
            ModelSpec::Burgers {
                k_maxwell_n_per_mm: f.required("k_maxwell_n_per_mm", &r::STIFFNESS_N_PER_MM)?,
                c_maxwell_n_s_per_mm: f.required("c_maxwell_n_s_per_mm", &r::DAMPING_N_S_PER_MM)?,
                k_kelvin_n_per_mm: f.required("k_kelvin_n_per_mm", &r::STIFFNESS_N_PER_MM)?,
                c_kelvin_n_s_per_mm: f.required("c_kelvin_n_s_per_mm", &r::DAMPING_N_S_PER_MM)?,
            }
        }
        "elastoplastic" => {
            f.only(&with_common(&["stiffness_n_per_mm", "yield_force_n", "hardening_n_per_mm"]))?;
            ModelSpec::Elastoplastic {
                stiffness_n_per_mm: f.required("stiffness_n_per_mm", &r::STIFFNESS_N_PER_MM)?,
                yield_force_n: f.required("yield_force_n", &r::FORCE_N)?,
                hardening_n_per_mm: f.required("hardening_n_per_mm", &r::HARDENING_N_PER_MM)?,
            }
        }
        "piecewise" => {
            f.only(&with_common(&["breakpoints_mm", "stiffness_n_per_mm"]))?;
            let breakpoints_mm = f.numbers("breakpoints_mm", &r::BREAKPOINT_MM)?;
            let stiffness_n_per_mm = f.numbers("stiffness_n_per_mm", &r::STIFFNESS_N_PER_MM)?;
            if let Some(i) = breakpoints_mm.windows(2).position(|w| w[1] <= w[0]) {
                return Err(f.err(
                    "breakpoints_mm",
                    format!("must be strictly ascending: entry {} ({}) is not above entry {} ({})", i + 2, breakpoints_mm[i + 1], i + 1, breakpoints_mm[i]),
                ));
            }
            if stiffness_n_per_mm.len() != breakpoints_mm.len() + 1 {
                return Err(f.err(
                    "stiffness_n_per_mm",
                    format!("needs one more entry than breakpoints_mm: {} breakpoints, {} stiffnesses", breakpoints_mm.len(), stiffness_n_per_mm.len()),
                ));
            }
            ModelSpec::Piecewise { breakpoints_mm, stiffness_n_per_mm }
        }
        other => {
            return Err(f.err(
                "model",
                format!("unknown model \"{other}\" (expected one of linear, generalized, hertz, kelvin_voigt, standard_linear_solid, burgers, elastoplastic, piecewise)"),
            ))
        }
    };
    let drift = match (
        f.ranged("drift_mm", &r::DRIFT_MM)?,
        f.ranged("drift_period_s", &r::DRIFT_PERIOD_S)?,
    ) {
        (Some(drift_mm), Some(drift_period_s)) => Some(DriftSpec {
            drift_mm,
            drift_period_s,
        }),
        (None, None) => None,
        (Some(_), None) => return Err(f.err("drift_period_s", "is required with drift_mm")),
        (None, Some(_)) => return Err(f.err("drift_mm", "is required with drift_period_s")),
    };
    let friction_mu = f.ranged("friction_mu", &r::FRICTION_MU)?;
    let spec = ObjectSpec {
        name,
        model,
        fingertip_n_per_mm: f.ranged("fingertip_n_per_mm", &r::FINGERTIP_N_PER_MM)?,
        drift,
        break_force_n: f.ranged("break_force_n", &r::FORCE_N)?,
        friction_mu,
        mass_kg: f.ranged("mass_kg", &r::MASS_KG)?,
    };
    // Anything the plants crate still refuses (e.g. a parameter beyond its range) is
    // reported here, at load time, rather than when the simulation starts.
    spec.build().map_err(|e| f.err("", e.to_string()))?;
    Ok(spec)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Scenario, ScenarioError> {
        Scenario::from_toml(text, "test.toml")
    }

    #[test]
    fn reads_a_full_scenario() {
        let s = parse(
            r#"
            [conditions]
            force_noise_n = 0.0
            seed = 9
            [reference]
            kind = "step"
            after_n = 3
            [[object]]
            name = "a"
            model = "linear"
            stiffness_n_per_mm = 0.5
            [[object]]
            name = "b"
            model = "generalized"
            seed = 4
            "#,
        )
        .unwrap();
        assert_eq!(s.conditions.force_noise_n, 0.0);
        assert_eq!(s.conditions.seed, 9);
        assert_eq!(s.conditions.period_s, 0.01);
        assert_eq!(s.objects.len(), 2);
        assert_eq!(
            s.object("b").unwrap().model,
            ModelSpec::Generalized { seed: 4 }
        );
        assert!(matches!(s.reference, ReferenceSpec::Step(Step { after_n, .. }) if after_n == 3.0));
    }

    #[test]
    fn errors_name_file_object_and_key() {
        let cases = [
            ("[[object]]\nname = \"x\"\nmodel = \"linear\"\nstiffness_n_per_mm = nan\n", "object \"x\" key `stiffness_n_per_mm`", "finite number in [1e-9, 1e9] N/mm, got NaN"),
            ("[[object]]\nname = \"x\"\nmodel = \"linear\"\nstiffness_n_per_mm = -1\n", "object \"x\" key `stiffness_n_per_mm`", "in [1e-9, 1e9] N/mm, got -1"),
            ("[[object]]\nname = \"x\"\nmodel = \"linear\"\nstiffness_n_per_mm = 1e200\n", "object \"x\" key `stiffness_n_per_mm`", "in [1e-9, 1e9] N/mm, got 1e200"),
            ("[[object]]\nname = \"x\"\nmodel = \"linear\"\nstiffness_n_per_mm = 1e11\n", "object \"x\" key `stiffness_n_per_mm`", "in [1e-9, 1e9] N/mm"),
            ("[[object]]\nname = \"x\"\nmodel = \"linear\"\n", "object \"x\" key `stiffness_n_per_mm`", "required"),
            ("[[object]]\nname = \"x\"\nmodel = \"linear\"\nstiffness_n_per_mm = 1\nstifness = 2\n", "object \"x\" key `stifness`", "unknown key"),
            ("[[object]]\nname = \"x\"\nmodel = \"jelly\"\n", "object \"x\" key `model`", "unknown model"),
            ("[[object]]\nmodel = \"linear\"\n", "object #1 key `name`", "required"),
            ("[conditions]\nperiod_s = 0\n", "[conditions] key `period_s`", "in [1e-4, 1] s, got 0"),
            ("[conditions]\nperiod_s = 1e-9\n", "[conditions] key `period_s`", "in [1e-4, 1] s, got 1e-9"),
            ("[conditions]\nperiod_s = 10\nduration_s = 5\n", "[conditions] key `period_s`", "in [1e-4, 1] s, got 10"),
            ("[conditions]\nperiod_s = 1\nduration_s = 5\n", "[conditions] key `duration_s`", "at least 10"),
            ("[conditions]\nperiod_s = 1e-4\nduration_s = 200\n", "[conditions] key `duration_s`", "at most 1e6"),
            ("[conditions]\nduration_s = 1e9\n", "[conditions] key `duration_s`", "in (0, 3600] s, got 1e9"),
            ("[conditions]\nposition_quantum_mm = 1e308\n", "[conditions] key `position_quantum_mm`", "in [0, 1] mm, got 1e308"),
            ("[reference]\nlow_n = 1e308\nhigh_n = 1e308\n", "[reference] key `low_n`", "in (0, 1e4] N, got 1e308"),
            ("[reference]\nkind = \"sine\"\nmean_n = 3\nperiod_s = 1e-308\n", "[reference] key `period_s`", "in [1e-4, 3600] s, got 1e-308"),
            ("[[object]]\nname = \"h\"\nmodel = \"hertz\"\nk_n_per_mm1_5 = 1\ndrift_mm = 1e308\ndrift_period_s = 3\n", "object \"h\" key `drift_mm`", "in (0, 10] mm, got 1e308"),
            ("[[object]]\nname = \"h\"\nmodel = \"hertz\"\nk_n_per_mm1_5 = 1\nfriction_mu = 1e-308\n", "object \"h\" key `friction_mu`", "in [0.01, 10], got 1e-308"),
            ("[[object]]\nname = \"h\"\nmodel = \"hertz\"\nk_n_per_mm1_5 = 1\nmass_kg = \"heavy\"\n", "object \"h\" key `mass_kg`", "must be a number in (0, 100] kg, got string"),
            ("[conditions]\nfoo = 1\n", "[conditions] key `foo`", "unknown key"),
            ("[conditions]\nforce_noise_n = inf\n", "[conditions] key `force_noise_n`", "finite number in [0, 10] N, got inf"),
            ("[reference]\nkind = \"saw\"\n", "[reference] key `kind`", "unknown reference kind"),
            ("[[object]]\nname = \"x\"\nmodel = \"generalized\"\nseed = -3\n", "object \"x\" key `seed`", "non-negative integer"),
            ("[[object]]\nname = \"p\"\nmodel = \"piecewise\"\nbreakpoints_mm = [1.0, 0.5]\nstiffness_n_per_mm = [1, 2, 3]\n", "object \"p\" key `breakpoints_mm`", "strictly ascending"),
            ("[[object]]\nname = \"p\"\nmodel = \"piecewise\"\nbreakpoints_mm = [1.0]\nstiffness_n_per_mm = [1, 2, 3]\n", "object \"p\" key `stiffness_n_per_mm`", "one more entry"),
            ("[[object]]\nname = \"p\"\nmodel = \"piecewise\"\nbreakpoints_mm = [1.0, nan]\nstiffness_n_per_mm = [1, 2, 3]\n", "object \"p\" key `breakpoints_mm`", "entry 2 must be a finite number in (0, 1000] mm, got NaN"),
            ("[[object]]\nname = \"b\"\nmodel = \"burgers\"\nk_maxwell_n_per_mm = 1\nc_maxwell_n_s_per_mm = 1\nk_kelvin_n_per_mm = 1\n", "object \"b\" key `c_kelvin_n_s_per_mm`", "required"),
            ("[[object]]\nname = \"e\"\nmodel = \"elastoplastic\"\nstiffness_n_per_mm = 1\nyield_force_n = 2\nhardening_n_per_mm = -1\n", "object \"e\" key `hardening_n_per_mm`", "in [0, 1e9] N/mm, got -1"),
            ("[[object]]\nname = \"h\"\nmodel = \"hertz\"\nk_n_per_mm1_5 = 1\ndrift_mm = 0.1\n", "object \"h\" key `drift_period_s`", "required with drift_mm"),
            ("[[object]]\nname = \"h\"\nmodel = \"hertz\"\nk_n_per_mm1_5 = 1\nbreak_force_n = 0\n", "object \"h\" key `break_force_n`", "in (0, 1e4] N, got 0"),
        ];
        for (text, place, message) in cases {
            let e = parse(text).unwrap_err();
            assert_eq!(e.file, "test.toml", "{text}");
            assert_eq!(e.place, place, "{text}");
            assert!(e.message.contains(message), "{text}: {}", e.message);
        }
    }

    #[test]
    fn syntax_errors_name_the_file() {
        let e = parse("[[object]\n").unwrap_err();
        assert!(e.to_string().starts_with("test.toml: syntax"));
    }

    #[test]
    fn duplicate_names_are_rejected() {
        let one = "[[object]]\nname = \"x\"\nmodel = \"linear\"\nstiffness_n_per_mm = 1\n";
        let e = parse(&format!("{one}{one}")).unwrap_err();
        assert!(e.message.contains("twice"));
    }
}
