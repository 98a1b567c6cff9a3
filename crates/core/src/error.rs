//! Errors of plants and of the loop.

/// Why a plant could not deliver a sample or carry out a command.
///
/// ```
/// use adaptigrip_core::PlantError;
/// let e = PlantError::InvalidReading { quantity: "force_n", value: f64::NAN };
/// assert_eq!(e.to_string(), "invalid force_n reading: NaN");
/// ```
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum PlantError {
    /// A sensor produced a NaN or infinite value.
    #[error("invalid {quantity} reading: {value}")]
    InvalidReading {
        /// Which quantity (`force_n`, `position_mm`, ...).
        quantity: &'static str,
        /// The value read.
        value: f64,
    },
    /// A command was NaN or infinite and was not sent.
    #[error("invalid velocity command: {velocity_mm_s} mm/s")]
    InvalidCommand {
        /// The rejected command, in mm/s.
        velocity_mm_s: f64,
    },
    /// No telemetry arrived within the link timeout.
    #[error("link lost: no telemetry for {silent_ms} ms")]
    LinkLost {
        /// How long the device was silent, in milliseconds.
        silent_ms: u32,
    },
    /// The device reported a fault and stopped.
    #[error("device fault: {0}")]
    Fault(&'static str),
    /// Any other device or transport failure, described.
    #[cfg(feature = "alloc")]
    #[error("{0}")]
    Device(alloc::string::String),
}

/// Why a closed-loop run ended early. The plant has been stopped whenever this is returned.
///
/// ```
/// use adaptigrip_core::LoopError;
/// let e = LoopError::ContactNotReached { timeout_s: 10.0, force_n: 0.1 };
/// assert!(e.to_string().contains("0.1 N"));
/// ```
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum LoopError {
    /// The plant failed at `time_s`: seconds since tracking started, or since the approach
    /// started for a failure during the approach.
    ///
    /// The message includes the plant's; it is not also returned as
    /// [`source`](core::error::Error::source), so an error chain prints it once.
    #[error("plant error at t = {time_s} s: {error}")]
    Plant {
        /// Seconds since tracking (or the approach) started.
        time_s: f64,
        /// What the plant said.
        error: PlantError,
    },
    /// A sample carried a NaN or infinite value; the run was stopped rather than act on it.
    #[error("sample at t = {time_s} s has a non-finite {quantity}: {value}")]
    InvalidSample {
        /// Time since tracking started, in seconds.
        time_s: f64,
        /// Which quantity.
        quantity: &'static str,
        /// The value.
        value: f64,
    },
    /// The approach did not reach the contact force within its timeout.
    #[error("no contact within {timeout_s} s of approach (force reached {force_n} N)")]
    ContactNotReached {
        /// The approach timeout, in seconds.
        timeout_s: f64,
        /// The largest force seen, in newtons.
        force_n: f64,
    },
    /// The loop settings are invalid.
    #[error("invalid loop settings: {0}")]
    InvalidSettings(&'static str),
    /// A part was built for another control period than the plant runs at: its gains or
    /// model would be wrong by the ratio of the two.
    #[error("the {part} was built for a period of {part_period_s} s, but the plant runs at {plant_period_s} s: build it for the plant's period")]
    PeriodMismatch {
        /// `"estimator"` or `"controller"`.
        part: &'static str,
        /// The period the part declares, in seconds.
        part_period_s: f64,
        /// The plant's period, in seconds.
        plant_period_s: f64,
    },
    /// The estimator returned a k̂ that is not finite and positive: a fault of the part,
    /// which no controller can act on (the stiffness-scaled PI divides by it). The run was
    /// stopped in that period, before anything acted on it, and nothing stands in for the
    /// value.
    ///
    /// ```
    /// use adaptigrip_core::LoopError;
    /// let e = LoopError::InvalidEstimate { time_s: 0.25, value: f64::NAN };
    /// assert_eq!(
    ///     e.to_string(),
    ///     "the estimator returned k̂ = NaN N/mm at t = 0.25 s: an estimate must be finite and > 0"
    /// );
    /// ```
    #[error("the estimator returned k̂ = {value} N/mm at t = {time_s} s: an estimate must be finite and > 0")]
    InvalidEstimate {
        /// Seconds since tracking started, or since the approach started for an estimate
        /// during the approach.
        time_s: f64,
        /// What the estimator returned.
        value: f64,
    },
}

impl LoopError {
    /// `Ok` for an estimate k̂ a controller can act on (finite and > 0), else
    /// [`LoopError::InvalidEstimate`] at `time_s`: the one rule of every loop, on the host and
    /// on the device.
    ///
    /// ```
    /// use adaptigrip_core::LoopError;
    /// assert!(LoopError::check_estimate(0.0, 1.5).is_ok());
    /// assert!(LoopError::check_estimate(0.0, -0.0).is_err());
    /// ```
    pub fn check_estimate(time_s: f64, value: f64) -> Result<(), Self> {
        if value.is_finite() && value > 0.0 {
            Ok(())
        } else {
            Err(Self::InvalidEstimate { time_s, value })
        }
    }
}

/// A setting that is out of range: which one, the value it had and the rule it breaks. The
/// one setting error of every part (the estimators' and the controllers' settings, and your
/// own parts'); no allocation, so the firmware's parts report it too.
///
/// ```
/// use adaptigrip_core::SettingError;
/// let e = SettingError::require_positive("period_s", 0.0).unwrap_err();
/// assert_eq!(e.to_string(), "invalid setting period_s = 0: must be finite and > 0");
/// assert!(SettingError::require_non_negative("noise_n", 0.0).is_ok());
/// ```
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
#[error("invalid setting {setting} = {value}: {rule}")]
pub struct SettingError {
    /// Which setting.
    pub setting: &'static str,
    /// Its value (NaN for a setting that is not a number).
    pub value: f64,
    /// What it must satisfy.
    pub rule: &'static str,
}

impl SettingError {
    /// `Ok` if `ok`, else the error of `setting` = `value` breaking `rule`.
    pub fn require(
        ok: bool,
        setting: &'static str,
        value: f64,
        rule: &'static str,
    ) -> Result<(), Self> {
        if ok {
            Ok(())
        } else {
            Err(Self {
                setting,
                value,
                rule,
            })
        }
    }

    /// [`require`](Self::require) for a setting that must be finite and > 0.
    pub fn require_positive(setting: &'static str, value: f64) -> Result<(), Self> {
        Self::require(
            value.is_finite() && value > 0.0,
            setting,
            value,
            "must be finite and > 0",
        )
    }

    /// [`require`](Self::require) for a setting that must be finite and >= 0.
    pub fn require_non_negative(setting: &'static str, value: f64) -> Result<(), Self> {
        Self::require(
            value.is_finite() && value >= 0.0,
            setting,
            value,
            "must be finite and >= 0",
        )
    }
}
