//! # adaptigrip-plants
//!
//! Simulated things to grasp: the paper's generalized-stiffness object and its random
//! generator ([`GeneralizedObject`], [`generate_sequence`]), a linear spring
//! ([`LinearObject`]), physical object models for testing beyond the training distribution
//! (Hertzian contact [`HertzObject`], viscoelastic [`KelvinVoigtObject`],
//! [`StandardLinearSolid`] and [`BurgersObject`], [`ElastoplasticObject`] with hardening and
//! permanent set, the piecewise-stiffening [`PiecewiseObject`], and the [`BreakableObject`]
//! wrapper; their shared conventions are in [`physical`]), and a simulated gripper
//! ([`SimulatedPlant`]) that presses any of them through a fingertip spring, an inner
//! velocity loop ([`Actuator`]) and noisy sensors, behind [`adaptigrip_core::Plant`].
//!
//! Scenario files ([`scenario`]: conditions, reference and objects in TOML, every error
//! naming the file, the object and the key) and the built-in object library ([`library`]:
//! the paper's 14 Table I objects and its grasp objects as documented physical models) live
//! here too, because they are descriptions of plants.
//!
//! The main design decision: **an object is only a force response to compression**
//! ([`ObjectModel`]: "advance by dt with this compression, return the force"). It knows no
//! finger, fingertip, actuator, sensor or ground truth. [`SimulatedPlant`] composes the
//! rest around it once, for every object: it solves the series-fingertip equation through the
//! object's own step, and derives the ground-truth generalized stiffness (what metrics and the
//! oracle estimator need) by perturbing that step on a copy of the pre-step state, so a new
//! physical model gets a correct ground truth without writing one. Objects that know their
//! stiffness in closed form say so ([`ObjectModel::stiffness_n_per_mm`]) and skip the probe.
//!
//! The generalized object is closed-form throughout (piecewise linear ln k in F and a
//! force-independent drift factor), so x(t, F), its inverse and k_t(F) cost a few
//! nanoseconds: the dataset evaluates them millions of times and the benchmark counts
//! closed-loop steps per second. Every choice the paper leaves open is in [`generalized`].
//!
//! ```
//! use adaptigrip_core::Plant;
//! use adaptigrip_plants::{GeneralizedObject, GeneratorSettings, SimulatedPlant, SimulationSettings};
//!
//! let object = GeneralizedObject::random(1, &GeneratorSettings::default());
//! let mut plant = SimulatedPlant::new(Box::new(object), SimulationSettings::default()).unwrap();
//! for _ in 0..100 {
//!     plant.actuate(2.0).unwrap(); // close at 2 mm/s for 1 s
//! }
//! let sample = plant.read().unwrap();
//! assert!(sample.force_n.is_finite());
//! let k = sample.true_stiffness_n_per_mm.unwrap();
//! assert!(k > 0.0 && k < 8.0); // in series with the 8 N/mm fingertip
//! ```
#![warn(missing_docs)]

pub mod actuator;
pub mod breakable;
pub mod burgers;
pub mod elastoplastic;
mod error;
pub mod families;
pub mod generalized;
pub mod hertz;
pub mod kelvin_voigt;
pub mod library;
pub mod lift;
pub mod linear;
pub mod object;
pub mod physical;
pub mod piecewise;
pub mod ranges;
pub mod scenario;
pub mod sensor;
pub mod simulated;
pub mod standard_linear_solid;

pub use actuator::{Actuator, ActuatorSettings, VelocityLoopModel};
pub use breakable::{BreakableObject, BROKEN_FORCE_FRACTION};
pub use burgers::BurgersObject;
pub use elastoplastic::ElastoplasticObject;
pub use error::PlantsError;
pub use families::{Axis, Family, FamilySet, SequenceFamilies};
pub use generalized::{
    generate_sequence, try_generate_sequence, GeneralizedObject, GeneratorSettings,
    OpenLoopSequence, MAX_MODEL_FORCE_N,
};
pub use hertz::HertzObject;
pub use kelvin_voigt::KelvinVoigtObject;
pub use lift::{GraspOutcome, LiftProfile, LiftedPlant, CONTACTS, GRAVITY_M_S2};
pub use linear::LinearObject;
pub use object::ObjectModel;
pub use physical::{MAX_COMPRESSION_MM, MAX_PARAMETER, MAX_STEP_S, MIN_PARAMETER, MIN_STEP_S};
pub use piecewise::PiecewiseObject;
pub use ranges::{Range, RangeError, StepsError};
pub use scenario::{
    Conditions, DriftSpec, ModelSpec, ObjectSpec, ReferenceSpec, Scenario, ScenarioError,
    SpecError, CONDITION_PRESETS,
};
pub use sensor::SensorSettings;
pub use simulated::{
    SimulatedPlant, SimulationSettings, ZeroForceDrift, MIN_REPORTED_STIFFNESS_N_PER_MM,
    PROBE_DELTA_MM,
};
pub use standard_linear_solid::StandardLinearSolid;

/// The README's examples, compiled and run as doc tests.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
pub struct ReadmeDoctests;
