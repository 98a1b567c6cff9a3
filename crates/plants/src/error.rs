//! The crate's error type.

/// Why a plant, an object or a generator could not be built: a setting out of its domain
/// (NaN, infinite, negative, or inconsistent with another), named as a path from the settings
/// struct (`actuator.lag_s`). It is core's [`SettingError`](adaptigrip_core::SettingError), the
/// one setting error of every part.
///
/// ```
/// use adaptigrip_plants::PlantsError;
/// let e = PlantsError { setting: "period_s", value: -1.0, rule: "must be finite and > 0" };
/// assert_eq!(e.to_string(), "invalid setting period_s = -1: must be finite and > 0");
/// ```
pub type PlantsError = adaptigrip_core::SettingError;

/// Shorthand for the checks every `validate()` does.
pub(crate) fn invalid(setting: &'static str, value: f64, rule: &'static str) -> PlantsError {
    PlantsError {
        setting,
        value,
        rule,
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
