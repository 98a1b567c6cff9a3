//! The crate's error type.

/// Why a plant, an object or a generator could not be built.
///
/// ```
/// use adaptigrip_plants::PlantsError;
/// let e = PlantsError::InvalidSetting { setting: "period_s", value: -1.0, reason: "must be finite and > 0" };
/// assert_eq!(e.to_string(), "invalid setting `period_s` = -1: must be finite and > 0");
/// ```
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum PlantsError {
    /// A setting is out of its domain (NaN, infinite, negative, or inconsistent with another).
    #[error("invalid setting `{setting}` = {value}: {reason}")]
    InvalidSetting {
        /// The setting's name, as a path from the settings struct (`actuator.lag_s`, ...).
        setting: &'static str,
        /// The offending value (counts are converted to `f64`).
        value: f64,
        /// What the setting must satisfy.
        reason: &'static str,
    },
}

/// Shorthand for the checks every `validate()` does.
pub(crate) fn invalid(setting: &'static str, value: f64, reason: &'static str) -> PlantsError {
    PlantsError::InvalidSetting {
        setting,
        value,
        reason,
    }
}

/// `Ok` when `value` is finite and > 0.
pub(crate) fn check_positive(setting: &'static str, value: f64) -> Result<(), PlantsError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(invalid(setting, value, "must be finite and > 0"))
    }
}

/// `Ok` when `value` is finite and >= 0.
pub(crate) fn check_non_negative(setting: &'static str, value: f64) -> Result<(), PlantsError> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(invalid(setting, value, "must be finite and >= 0"))
    }
}

/// `Ok` when `value` is finite.
pub(crate) fn check_finite(setting: &'static str, value: f64) -> Result<(), PlantsError> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(invalid(setting, value, "must be finite"))
    }
}
