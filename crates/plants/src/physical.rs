//! Conventions shared by the physical object models (Hertz, Kelvin-Voigt, standard linear
//! solid, Burgers, elasto-plastic, piecewise), and their input bounds.
//!
//! - **Unilateral contact.** The finger can push an object, never pull it. Each stateful
//!   model tracks its own surface deformation u >= 0 (how far the object's surface is pressed
//!   in). A step whose prescribed compression x would need a negative (pulling) force is a
//!   step in which the object has separated from the finger: it returns F = 0 and the object
//!   recovers freely (F = 0 through its own dynamics), so a viscoelastic surface lags behind a
//!   retracting finger and touches it again only once the finger catches up. While in contact
//!   u = x. The force of a step is therefore `max(0, F_contact(x))` with `F_contact`
//!   increasing in x: nondecreasing in the compression, as the plant's series solve needs.
//! - **Out of contact** (x <= 0, or x below the freely recovering surface): F = 0.
//! - **Inputs outside the domain never panic or produce NaN**: a NaN compression is evaluated
//!   as 0 (no contact); compressions are clamped to +-[`MAX_COMPRESSION_MM`] (so +inf gives
//!   the force at that bound, finite); a NaN or non-positive step `dt_s` is a step of zero
//!   length (an instantaneous change: springs respond, dashpots do not move), a step longer
//!   than [`MAX_STEP_S`] (or +inf) is evaluated as that long; the time `time_s` is ignored
//!   (every physical model is time-invariant; plant-level drift of the contact point is
//!   [`SimulationSettings::zero_force_drift`](crate::SimulationSettings::zero_force_drift)).
//! - **Parameters** (stiffnesses, dampings) are finite and in [[`MIN_PARAMETER`],
//!   [`MAX_PARAMETER`]] in their units, forces in (0, [`MAX_MODEL_FORCE_N`]], lengths in
//!   (0, [`MAX_COMPRESSION_MM`]]: with the bounds on the inputs every force and every internal
//!   state stays finite.
//! - **Ground truth.** None of these models reports an analytic stiffness
//!   ([`ObjectModel::stiffness_n_per_mm`](crate::ObjectModel::stiffness_n_per_mm) is `None`):
//!   the plant probes the incremental one-period stiffness on the model's own step, from the
//!   state before the step and in the direction of motion, so loading and unloading, the rate
//!   terms (c / dt for a dashpot) and the Hertzian contact onset are all captured. Every model
//!   overrides [`ObjectModel::probe`](crate::ObjectModel::probe) with an allocation-free pure
//!   step.
//!
//! [`MAX_MODEL_FORCE_N`]: crate::MAX_MODEL_FORCE_N

use crate::error::invalid;
use crate::{PlantsError, MAX_MODEL_FORCE_N};

/// The largest compression, in mm, a physical model evaluates (larger ones, +inf included,
/// are clamped to it; -inf to its negative). Also the bound on length parameters.
pub const MAX_COMPRESSION_MM: f64 = 1e6;

/// The longest step, in seconds, a physical model evaluates (longer ones, +inf included, are
/// evaluated as this long).
pub const MAX_STEP_S: f64 = 1e9;

/// The shortest step, in seconds, of the models whose step divides by dt (Kelvin-Voigt: the
/// rate (x - x_prev) / dt); shorter steps, zero included, are evaluated as this long.
pub const MIN_STEP_S: f64 = 1e-9;

/// The smallest stiffness (N/mm, N/mm^1.5) or damping (N s/mm) parameter a physical model
/// accepts.
pub const MIN_PARAMETER: f64 = 1e-9;

/// The largest stiffness (N/mm, N/mm^1.5) or damping (N s/mm) parameter a physical model
/// accepts.
pub const MAX_PARAMETER: f64 = 1e9;

/// `Ok` when `value` is finite and in [`MIN_PARAMETER`, `MAX_PARAMETER`].
pub(crate) fn check_parameter(setting: &'static str, value: f64) -> Result<(), PlantsError> {
    if value.is_finite() && (MIN_PARAMETER..=MAX_PARAMETER).contains(&value) {
        Ok(())
    } else {
        Err(invalid(setting, value, "must be finite and in [1e-9, 1e9]"))
    }
}

/// `Ok` when `value` is finite, > 0 and <= [`MAX_MODEL_FORCE_N`].
pub(crate) fn check_force(setting: &'static str, value: f64) -> Result<(), PlantsError> {
    if value.is_finite() && value > 0.0 && value <= MAX_MODEL_FORCE_N {
        Ok(())
    } else {
        Err(invalid(setting, value, "must be finite, > 0 and <= 1e9"))
    }
}

/// The compression a model evaluates: NaN as 0, clamped to +-[`MAX_COMPRESSION_MM`].
#[inline]
pub(crate) fn sanitize_compression(compression_mm: f64) -> f64 {
    if compression_mm.is_nan() {
        0.0
    } else {
        compression_mm.clamp(-MAX_COMPRESSION_MM, MAX_COMPRESSION_MM)
    }
}

/// The step a model evaluates: NaN or <= 0 as 0, at most [`MAX_STEP_S`].
#[inline]
pub(crate) fn sanitize_step(dt_s: f64) -> f64 {
    if dt_s > 0.0 {
        dt_s.min(MAX_STEP_S)
    } else {
        0.0
    }
}

/// (1 - e^{-y}) / y for y >= 0 (1 at y = 0), accurate for small y: the mean of e^{-s} over
/// [0, y], the weight of a linear input in an exactly integrated first-order lag.
#[inline]
pub(crate) fn mean_decay(y: f64) -> f64 {
    if y > 0.0 {
        let m = -(-y).exp_m1() / y;
        if m.is_finite() {
            m
        } else {
            0.0
        }
    } else {
        1.0
    }
}

/// The force a model returns: finite and >= 0 (NaN, negative: 0; +inf: `f64::MAX`).
#[inline]
pub(crate) fn sanitize_output(force_n: f64) -> f64 {
    if force_n > 0.0 {
        force_n.min(f64::MAX)
    } else {
        0.0
    }
}
