//! Why a simulation could not run.

use adaptigrip_core::LoopError;
use adaptigrip_plants::{PlantsError, SpecError};

/// Why a run, a benchmark or a grasp could not be carried out. Each variant names the
/// object and the combination it happened to.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SimError {
    /// The object's model or the simulated plant rejected its parameters.
    #[error("object \"{object}\": {error}")]
    Object {
        /// The object's name.
        object: String,
        /// What the plant said.
        error: PlantsError,
    },
    /// A part of the scenario (`conditions`, `reference`, `object "name"`) breaks its
    /// documented ranges or a rule between its values.
    #[error("{part}: {error}")]
    Spec {
        /// Which part.
        part: String,
        /// What is wrong with it.
        error: SpecError,
    },
    /// The combination's factory could not build its parts.
    #[error("{combination}: {error}")]
    Build {
        /// The combination's name.
        combination: String,
        /// What the factory said.
        error: Box<dyn std::error::Error + Send + Sync>,
    },
    /// The closed loop ended with an error.
    #[error("{combination} on \"{object}\": {error}")]
    Loop {
        /// The combination's name.
        combination: String,
        /// The object's name.
        object: String,
        /// What the loop said.
        error: LoopError,
    },
    /// A run finished but a metric of it is not a finite number (NaN or infinite): reported
    /// as an error rather than written as `null`.
    #[error("{combination} on \"{object}\": the run's {metric} is not finite ({value}); the object or the conditions are outside what the models represent")]
    NonFinite {
        /// The combination's name.
        combination: String,
        /// The object's name.
        object: String,
        /// Which metric.
        metric: &'static str,
        /// Its value.
        value: f64,
    },
    /// A setting of the runner is out of range.
    #[error("{0}")]
    Invalid(String),
}
