//! The messages host and gripper exchange. Encoded with postcard (compact, no_std, serde), so
//! the host and the firmware share these very types; framing and integrity are in
//! [`crate::frame`].
//!
//! Floats are `f32`: the Cortex-M4 FPU is single precision, and 0.1 mN and 0.1 µm are far
//! below the sensors' resolution.

use serde::{Deserialize, Serialize};

/// The protocol version. A peer with another version is refused at the handshake.
pub const PROTOCOL_VERSION: u16 = 8;

/// Who computes the velocity command. Serialized by name (`"host"`, `"split"`,
/// `"onboard"`) in JSON; on the wire (postcard) by index, as every enum.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Mode {
    /// The host runs estimator and controller at 100 Hz and sends velocity commands.
    Host,
    /// The host sends the target force and its stiffness estimate every control period; the
    /// firmware runs its combination's controller with the latest of both.
    Split,
    /// The firmware runs estimator and controller itself, on the reference and approach of
    /// an [`OnboardPlan`] sent with [`HostMessage::Start`], to the plan's end with no host:
    /// the device's own supervision (force limit, sensor sanity, the plan's duration) stops
    /// it, and it keeps a [`RecordSummary`] and the run's steps ([`RecordedStep`]) for the
    /// host to download, live or afterwards. The host may disconnect after the start.
    Onboard,
}

impl Mode {
    /// The mode's name, as the command line's `--mode` and the JSON report spell it.
    ///
    /// ```
    /// assert_eq!(adaptigrip_hw_stm32::protocol::Mode::Onboard.name(), "onboard");
    /// ```
    pub fn name(self) -> &'static str {
        match self {
            Mode::Host => "host",
            Mode::Split => "split",
            Mode::Onboard => "onboard",
        }
    }
}

impl core::fmt::Display for Mode {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.name())
    }
}

/// The force profile an onboard run tracks, as parameters (the device evaluates it).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum OnboardReference {
    /// `adaptigrip_core::Trapezoid`: low, ramp up, hold high, ramp down, hold low, repeated.
    Trapezoid {
        /// Low level, in N.
        low_n: f32,
        /// High level, in N.
        high_n: f32,
        /// Ramp-up duration, in s.
        rise_s: f32,
        /// Time at the high level, in s.
        hold_high_s: f32,
        /// Ramp-down duration, in s.
        fall_s: f32,
        /// Time at the low level, in s.
        hold_low_s: f32,
    },
    /// `adaptigrip_core::Step`: `before_n` until `at_s`, then `after_n`.
    Step {
        /// Level before the step, in N.
        before_n: f32,
        /// Level after the step, in N.
        after_n: f32,
        /// Time of the step after contact, in s.
        at_s: f32,
    },
}

/// What an onboard run does: approach until the contact force, then track the reference for
/// `duration_s`, then hold position (motor stopped) and report [`Phase::Done`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct OnboardPlan {
    /// The target force profile.
    pub reference: OnboardReference,
    /// Closing velocity of the approach, in mm/s.
    pub approach_velocity_mm_s: f32,
    /// Force at which contact counts as made and tracking starts, in N.
    pub contact_force_n: f32,
    /// Longest approach before the run is abandoned, in s.
    pub approach_timeout_s: f32,
    /// Tracking duration after contact, in s.
    pub duration_s: f32,
}

impl OnboardPlan {
    /// The longest tracking duration a plan may ask for, in s (an hour: a run's record is
    /// bounded, and a grasp held longer is a different application).
    pub const MAX_DURATION_S: f32 = 3600.0;
    /// The longest approach a plan may allow, in s.
    pub const MAX_APPROACH_S: f32 = 600.0;

    /// Why the plan is unusable on a gripper configured with `config`, or `None`.
    pub fn problem(&self, config: &Config) -> Option<&'static str> {
        let positive = |v: f32| v.is_finite() && v > 0.0;
        // Levels above the force limit are allowed: the device's limit, not the plan, keeps
        // the force in bounds (and a plan is no way around it).
        let force = |v: f32| v.is_finite() && v >= 0.0;
        match self.reference {
            OnboardReference::Trapezoid {
                low_n,
                high_n,
                rise_s,
                hold_high_s,
                fall_s,
                hold_low_s,
            } => {
                if !(force(low_n) && force(high_n)) {
                    return Some("trapezoid levels must be finite and >= 0");
                }
                let times = [rise_s, hold_high_s, fall_s, hold_low_s];
                if !times.iter().all(|t| t.is_finite() && *t >= 0.0)
                    || !positive(rise_s + hold_high_s + fall_s + hold_low_s)
                {
                    return Some("trapezoid durations must be finite, >= 0, with a cycle > 0");
                }
            }
            OnboardReference::Step {
                before_n,
                after_n,
                at_s,
            } => {
                if !(force(before_n) && force(after_n)) {
                    return Some("step levels must be finite and >= 0");
                }
                if !(at_s.is_finite() && at_s >= 0.0) {
                    return Some("step time must be finite and >= 0");
                }
            }
        }
        if !(positive(self.approach_velocity_mm_s)
            && self.approach_velocity_mm_s <= config.max_velocity_mm_s)
        {
            return Some("approach velocity must be in (0, max_velocity_mm_s]");
        }
        if !(positive(self.contact_force_n) && self.contact_force_n < config.max_force_n) {
            return Some("contact force must be in (0, max_force_n)");
        }
        if !(positive(self.approach_timeout_s) && self.approach_timeout_s <= Self::MAX_APPROACH_S) {
            return Some("approach timeout must be in (0, 600] s");
        }
        if !(positive(self.duration_s) && self.duration_s <= Self::MAX_DURATION_S) {
            return Some("duration must be in (0, 3600] s");
        }
        None
    }
}

/// Where an onboard run is (reported in every [`Telemetry`]; `Idle` outside onboard runs).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum Phase {
    /// No onboard run (host or split mode, or before [`HostMessage::Start`]).
    #[default]
    Idle,
    /// Closing until the contact force.
    Approach,
    /// Tracking the reference; [`Telemetry::control_step`] counts the periods since contact.
    Tracking,
    /// The run ended (its duration, a fault, the watchdog or a `Stop`): motor stopped.
    Done,
}

/// The name of the combination a firmware image runs (e.g. `lstm+pi`), or of its controller
/// (`pi`): at most 24 bytes of UTF-8. Reported at the handshake so the host cannot run onboard
/// or split mode against another combination than it asked for. On the wire it is its bytes
/// with their length (postcard's byte string: `pi` is 3 bytes, not 24), so the handshake's
/// answer stays short and gets through a link that corrupts a few bytes in a hundred.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CombinationName([u8; 24]);

impl Serialize for CombinationName {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.serialize_bytes(self.as_str().as_bytes())
    }
}

impl<'de> Deserialize<'de> for CombinationName {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        /// Copies a byte string of at most 24 bytes of UTF-8 (hand-written: serde's derive
        /// would read a fixed array).
        struct Bytes;
        impl serde::de::Visitor<'_> for Bytes {
            type Value = CombinationName;
            fn expecting(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
                f.write_str("a name of at most 24 bytes of UTF-8")
            }
            fn visit_bytes<E: serde::de::Error>(self, bytes: &[u8]) -> Result<CombinationName, E> {
                let name = core::str::from_utf8(bytes).map_err(E::custom)?;
                if name.len() > 24 || name.contains('\0') {
                    return Err(E::invalid_length(name.len(), &self));
                }
                Ok(CombinationName::new(name))
            }
        }
        deserializer.deserialize_bytes(Bytes)
    }
}

impl CombinationName {
    /// `name`, cut at 24 bytes (at a character boundary).
    pub fn new(name: &str) -> Self {
        let mut bytes = [0u8; 24];
        let mut end = name.len().min(24);
        while !name.is_char_boundary(end) {
            end -= 1;
        }
        bytes[..end].copy_from_slice(&name.as_bytes()[..end]);
        Self(bytes)
    }

    /// The name (what is valid UTF-8 of it).
    pub fn as_str(&self) -> &str {
        let end = self.0.iter().position(|&b| b == 0).unwrap_or(24);
        match core::str::from_utf8(&self.0[..end]) {
            Ok(s) => s,
            Err(e) => core::str::from_utf8(&self.0[..e.valid_up_to()]).unwrap_or(""),
        }
    }
}

/// The gripper's configuration; sent by the host before it starts a run.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Config {
    /// Who computes the velocity command.
    pub mode: Mode,
    /// Host silence after which the motor stops, in ms: in `1..=`[`Config::MAX_WATCHDOG_MS`]
    /// (the device's range, not the host's choice). It guards what the host drives: every
    /// motion in host and split mode; in onboard mode a host's `Open` or `Velocity`, not the
    /// device's own run.
    pub watchdog_ms: u16,
    /// Normal force above which the firmware backs off and reports a fault, in N.
    pub max_force_n: f32,
    /// Finger velocity limit, in mm/s.
    pub max_velocity_mm_s: f32,
    /// Telemetry every this many 1 kHz ticks (10: 100 Hz).
    pub telemetry_every_ticks: u16,
}

impl Default for Config {
    fn default() -> Self {
        Self {
            mode: Mode::Host,
            watchdog_ms: 50,
            max_force_n: 15.0,
            max_velocity_mm_s: 100.0,
            telemetry_every_ticks: 10,
        }
    }
}

impl Config {
    /// The longest watchdog timeout the device accepts, in ms: a host that has been silent
    /// for longer is gone, whatever it configured, and the motor stops within this bound.
    pub const MAX_WATCHDOG_MS: u16 = 200;

    /// Why the configuration is unusable, or `None` when it is fine.
    pub fn problem(&self) -> Option<&'static str> {
        if !(1..=Self::MAX_WATCHDOG_MS).contains(&self.watchdog_ms) {
            return Some("watchdog_ms must be in [1, 200]");
        }
        if !(self.max_force_n.is_finite() && self.max_force_n > 0.0) {
            return Some("max_force_n must be finite and > 0");
        }
        if !(self.max_velocity_mm_s.is_finite() && self.max_velocity_mm_s > 0.0) {
            return Some("max_velocity_mm_s must be finite and > 0");
        }
        if self.telemetry_every_ticks == 0 {
            return Some("telemetry_every_ticks must be > 0");
        }
        None
    }
}

/// The estimator of a [`PartsDesign`], with the parameters the host chose for it.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EstimatorDesign {
    /// Least squares with the paper's hold rule, default settings (`lsm`).
    Lsm,
    /// The Kalman filter on compliance and drift (`kalman`), told the sensor's noise.
    Kalman {
        /// Standard deviation of the force reading's noise, in N: the filter's measurement
        /// model.
        force_noise_n: f32,
    },
    /// The LSTM residual estimator (`lstm`): the network compiled into the image.
    Lstm,
    /// A constant k̂ (`fixed:K`).
    Fixed {
        /// The estimate, in N/mm.
        stiffness_n_per_mm: f32,
    },
    /// No estimator on the device: the host estimates and sends k̂ (split mode only).
    Host,
}

/// A force sensor's lag, as `@lag` aligns an estimator's positions to it.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct LagDesign {
    /// How late the force reading is, in s.
    pub force_delay_s: f32,
    /// The sensor's first-order low-pass corner, in Hz (0: unfiltered).
    pub force_bandwidth_hz: f32,
}

/// The controller of a [`PartsDesign`], with the parameters the host designed.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ControllerDesign {
    /// The stiffness-scaled PI, `v = (K_P e + K_I Σe) / k̂`, with its gains as the
    /// dimensionless `P = K_P T` and `I = K_I T` (`pi`: 1 and 0.5; `pi:h2`, `pi:lag` and
    /// `pi:P:I` their own), and the plan's feed-forward `feedforward_lead_s` ahead
    /// (`pi:lag`).
    Pi {
        /// `P = K_P T`.
        p: f32,
        /// `I = K_I T`.
        i: f32,
        /// How far ahead the plan's change is fed forward, in s (`None`: no feed-forward).
        feedforward_lead_s: Option<f32>,
        /// The controller's velocity limit, in mm/s.
        max_velocity_mm_s: f32,
    },
    /// The model-predictive controller (`mpc`), its QP solved onboard by the active-set
    /// solver ([`adaptigrip_controllers::ActiveSetMpc`]), inside a Smith predictor for the
    /// sensor's lag when `compensation` is given (`mpc:lag`). The settings not sent (the
    /// force limit's penalty, the stiffness clamp) are [`adaptigrip_controllers::MpcSettings`]'
    /// defaults.
    Mpc {
        /// Prediction horizon N, in periods.
        horizon_steps: u16,
        /// Weight on each squared force error, in 1/N².
        force_weight_per_n2: f32,
        /// Weight on each squared velocity, in s²/mm².
        velocity_weight_s2_per_mm2: f32,
        /// Weight on each squared velocity change, in s²/mm².
        velocity_change_weight_s2_per_mm2: f32,
        /// The controller's velocity limit, in mm/s.
        max_velocity_mm_s: f32,
        /// Largest velocity change in a period, in mm/s.
        max_velocity_change_mm_s: f32,
        /// The plan's force limit, in N.
        max_force_n: f32,
        /// `mpc:lag`'s compensation (`None`: plain `mpc`).
        compensation: Option<CompensationDesign>,
    },
}

/// What `mpc:lag`'s Smith predictor compensates: the sensor's lag and how far ahead the
/// plan is read ([`adaptigrip_controllers::CompensatedLag`]).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct CompensationDesign {
    /// How late the force reading is, in s.
    pub force_delay_s: f32,
    /// The sensor's low-pass corner, in Hz (0: unfiltered).
    pub force_bandwidth_hz: f32,
    /// How far ahead the plan is handed to the MPC, in s.
    pub lead_s: f32,
}

/// A combination as parameters: what a host designed (`lstm@lag:15:20+pi:lag:15:20` under
/// its conditions, say: the alignment's lag, the gains and the lead) and a designable image
/// builds on [`HostMessage::Configure`]. One image serves every designed loop; the device
/// checks each value against its range ([`PartsDesign::problem`]) and echoes the design in
/// force in [`DeviceMessage::Configured`] and in every [`RecordSummary`], so a run's record
/// says exactly what ran.
///
/// ```
/// use adaptigrip_hw_stm32::protocol::{ControllerDesign, DesignParameter, PartsDesign};
/// let paper = PartsDesign::paper_pi(adaptigrip_hw_stm32::protocol::EstimatorDesign::Lsm);
/// assert!(paper.problem().is_none());
/// assert_eq!(paper.to_string(), "lsm+pi:1:0.5");
/// let wild = PartsDesign {
///     controller: ControllerDesign::Pi { p: 3.0, i: 0.5, feedforward_lead_s: None, max_velocity_mm_s: 100.0 },
///     ..paper
/// };
/// assert_eq!(wild.problem().unwrap().parameter, DesignParameter::PiP);
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PartsDesign {
    /// The estimator.
    pub estimator: EstimatorDesign,
    /// `@lag`: the estimator's positions delayed and filtered like the force reading
    /// (`None`: as read).
    pub aligned: Option<LagDesign>,
    /// The controller.
    pub controller: ControllerDesign,
}

/// A value of a [`PartsDesign`] (named in a refusal).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DesignParameter {
    /// The estimator itself: the host's (split mode only) asked for onboard.
    Estimator,
    /// The Kalman filter's `force_noise_n`.
    KalmanForceNoise,
    /// `fixed:K`'s stiffness.
    FixedStiffness,
    /// `@lag`'s delay.
    AlignedDelay,
    /// `@lag`'s bandwidth.
    AlignedBandwidth,
    /// The PI's `P = K_P T`.
    PiP,
    /// The PI's `I = K_I T`.
    PiI,
    /// The PI's feed-forward lead.
    FeedforwardLead,
    /// The controller's velocity limit.
    MaxVelocity,
    /// The MPC's horizon.
    MpcHorizon,
    /// The MPC's weight on force errors.
    MpcForceWeight,
    /// The MPC's weight on velocities.
    MpcVelocityWeight,
    /// The MPC's weight on velocity changes.
    MpcVelocityChangeWeight,
    /// The MPC's velocity-change limit.
    MpcMaxVelocityChange,
    /// The MPC's force limit.
    MpcMaxForce,
    /// `mpc:lag`'s sensor delay.
    CompensatedDelay,
    /// `mpc:lag`'s sensor bandwidth.
    CompensatedBandwidth,
    /// `mpc:lag`'s lead.
    CompensatedLead,
}

impl DesignParameter {
    /// The parameter's name, with its unit, as a refusal says it.
    ///
    /// ```
    /// assert_eq!(adaptigrip_hw_stm32::protocol::DesignParameter::PiP.name(), "pi P (K_P T)");
    /// ```
    pub fn name(self) -> &'static str {
        match self {
            Self::Estimator => {
                "estimator (one the image lacks, or the host's estimate outside split mode)"
            }
            Self::KalmanForceNoise => "kalman force_noise_n (N)",
            Self::FixedStiffness => "fixed:K stiffness (N/mm)",
            Self::AlignedDelay => "@lag delay (s)",
            Self::AlignedBandwidth => "@lag bandwidth (Hz)",
            Self::PiP => "pi P (K_P T)",
            Self::PiI => "pi I (K_I T)",
            Self::FeedforwardLead => "pi feed-forward lead (s)",
            Self::MaxVelocity => "controller max_velocity_mm_s (mm/s)",
            Self::MpcHorizon => "mpc horizon_steps (periods)",
            Self::MpcForceWeight => "mpc force_weight_per_n2 (1/N²)",
            Self::MpcVelocityWeight => "mpc velocity_weight_s2_per_mm2 (s²/mm²)",
            Self::MpcVelocityChangeWeight => "mpc velocity_change_weight_s2_per_mm2 (s²/mm²)",
            Self::MpcMaxVelocityChange => "mpc max_velocity_change_mm_s (mm/s)",
            Self::MpcMaxForce => "mpc max_force_n (N)",
            Self::CompensatedDelay => "mpc:lag delay (s)",
            Self::CompensatedBandwidth => "mpc:lag bandwidth (Hz)",
            Self::CompensatedLead => "mpc:lag lead (s)",
        }
    }
}

/// A design value the device refused, and the range it accepts ([`PartsDesign::problem`]).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct DesignProblem {
    /// Which value.
    pub parameter: DesignParameter,
    /// What it was.
    pub value: f32,
    /// The smallest the device accepts.
    pub min: f32,
    /// The largest the device accepts.
    pub max: f32,
}

impl core::fmt::Display for DesignProblem {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(
            f,
            "{} = {} is outside the device's range [{}, {}]",
            self.parameter.name(),
            self.value,
            self.min,
            self.max
        )
    }
}

impl PartsDesign {
    /// The range of [`DesignParameter::KalmanForceNoise`], in N.
    pub const FORCE_NOISE_N: (f32, f32) = (0.0, 10.0);
    /// The range of [`DesignParameter::FixedStiffness`], in N/mm: a gripper's objects, from
    /// a sponge to a steel part behind a fingertip pad.
    pub const STIFFNESS_N_PER_MM: (f32, f32) = (1e-3, 1e3);
    /// The range of [`DesignParameter::AlignedDelay`], in s: the 60 samples the alignment
    /// keeps at the 10 ms period, less a margin for its interpolation.
    pub const ALIGNED_DELAY_S: (f32, f32) = (0.0, 0.5);
    /// The range of [`DesignParameter::AlignedBandwidth`], in Hz (0: no filter).
    pub const ALIGNED_BANDWIDTH_HZ: (f32, f32) = (0.0, 1e5);
    /// The range of [`DesignParameter::PiP`]: past 2 the loop is unstable even with k̂
    /// exact.
    pub const PI_P: (f32, f32) = (1e-3, 2.0);
    /// The range of [`DesignParameter::PiI`].
    pub const PI_I: (f32, f32) = (0.0, 1.0);
    /// The range of [`DesignParameter::FeedforwardLead`], in s: the plan the loop previews
    /// (64 periods of 10 ms, less the feed-forward's own two).
    pub const FEEDFORWARD_LEAD_S: (f32, f32) = (0.0, 0.6);
    /// The range of [`DesignParameter::MaxVelocity`], in mm/s.
    pub const MAX_VELOCITY_MM_S: (f32, f32) = (1e-3, 1e3);
    /// The range of [`DesignParameter::MpcHorizon`], in periods: the onboard solver's
    /// fixed-size matrices hold at most
    /// [`ACTIVE_SET_MAX_HORIZON_STEPS`](adaptigrip_controllers::ACTIVE_SET_MAX_HORIZON_STEPS).
    pub const MPC_HORIZON_STEPS: (f32, f32) = (
        1.0,
        adaptigrip_controllers::ACTIVE_SET_MAX_HORIZON_STEPS as f32,
    );
    /// The range of [`DesignParameter::MpcForceWeight`], in 1/N² (positive).
    pub const MPC_FORCE_WEIGHT: (f32, f32) = (1e-6, 1e6);
    /// The range of [`DesignParameter::MpcVelocityWeight`] and
    /// [`DesignParameter::MpcVelocityChangeWeight`], in s²/mm².
    pub const MPC_VELOCITY_WEIGHT: (f32, f32) = (0.0, 1e3);
    /// The range of [`DesignParameter::MpcMaxVelocityChange`], in mm/s.
    pub const MPC_MAX_VELOCITY_CHANGE_MM_S: (f32, f32) = (1e-3, 1e3);
    /// The range of [`DesignParameter::MpcMaxForce`], in N.
    pub const MPC_MAX_FORCE_N: (f32, f32) = (1e-3, 1e3);
    /// The range of [`DesignParameter::CompensatedLead`], in s: the plan the loop previews
    /// (64 periods of 10 ms) less the horizon's and the interpolation's.
    pub const COMPENSATED_LEAD_S: (f32, f32) = (0.0, 0.35);

    /// Whether its controller reads the plan ahead (a feed-forward): split mode, which
    /// sends only the newest target, cannot run it.
    pub fn previews(&self) -> bool {
        match self.controller {
            ControllerDesign::Pi {
                feedforward_lead_s, ..
            } => feedforward_lead_s.is_some(),
            ControllerDesign::Mpc { .. } => true,
        }
    }

    /// `estimator` with the paper's PI (P = 1, I = 0.5, 100 mm/s), not aligned.
    pub fn paper_pi(estimator: EstimatorDesign) -> Self {
        Self {
            estimator,
            aligned: None,
            controller: ControllerDesign::Pi {
                p: 1.0,
                i: 0.5,
                feedforward_lead_s: None,
                max_velocity_mm_s: 100.0,
            },
        }
    }

    /// The first value outside the device's range, or `None` when every one is within it
    /// (NaN is outside every range).
    pub fn problem(&self) -> Option<DesignProblem> {
        let check = |parameter, value: f32, (min, max): (f32, f32)| {
            (!(value >= min && value <= max)).then_some(DesignProblem {
                parameter,
                value,
                min,
                max,
            })
        };
        let estimator = match self.estimator {
            EstimatorDesign::Kalman { force_noise_n } => check(
                DesignParameter::KalmanForceNoise,
                force_noise_n,
                Self::FORCE_NOISE_N,
            ),
            EstimatorDesign::Fixed { stiffness_n_per_mm } => check(
                DesignParameter::FixedStiffness,
                stiffness_n_per_mm,
                Self::STIFFNESS_N_PER_MM,
            ),
            EstimatorDesign::Lsm | EstimatorDesign::Lstm | EstimatorDesign::Host => None,
        };
        let aligned = self.aligned.and_then(|lag| {
            check(
                DesignParameter::AlignedDelay,
                lag.force_delay_s,
                Self::ALIGNED_DELAY_S,
            )
            .or_else(|| {
                check(
                    DesignParameter::AlignedBandwidth,
                    lag.force_bandwidth_hz,
                    Self::ALIGNED_BANDWIDTH_HZ,
                )
            })
        });
        let controller = match self.controller {
            ControllerDesign::Pi {
                p,
                i,
                feedforward_lead_s,
                max_velocity_mm_s,
            } => check(DesignParameter::PiP, p, Self::PI_P)
                .or_else(|| check(DesignParameter::PiI, i, Self::PI_I))
                .or_else(|| {
                    feedforward_lead_s.and_then(|lead| {
                        check(
                            DesignParameter::FeedforwardLead,
                            lead,
                            Self::FEEDFORWARD_LEAD_S,
                        )
                    })
                })
                .or_else(|| {
                    check(
                        DesignParameter::MaxVelocity,
                        max_velocity_mm_s,
                        Self::MAX_VELOCITY_MM_S,
                    )
                }),
            ControllerDesign::Mpc {
                horizon_steps,
                force_weight_per_n2,
                velocity_weight_s2_per_mm2,
                velocity_change_weight_s2_per_mm2,
                max_velocity_mm_s,
                max_velocity_change_mm_s,
                max_force_n,
                compensation,
            } => [
                (
                    DesignParameter::MpcHorizon,
                    f32::from(horizon_steps),
                    Self::MPC_HORIZON_STEPS,
                ),
                (
                    DesignParameter::MpcForceWeight,
                    force_weight_per_n2,
                    Self::MPC_FORCE_WEIGHT,
                ),
                (
                    DesignParameter::MpcVelocityWeight,
                    velocity_weight_s2_per_mm2,
                    Self::MPC_VELOCITY_WEIGHT,
                ),
                (
                    DesignParameter::MpcVelocityChangeWeight,
                    velocity_change_weight_s2_per_mm2,
                    Self::MPC_VELOCITY_WEIGHT,
                ),
                (
                    DesignParameter::MaxVelocity,
                    max_velocity_mm_s,
                    Self::MAX_VELOCITY_MM_S,
                ),
                (
                    DesignParameter::MpcMaxVelocityChange,
                    max_velocity_change_mm_s,
                    Self::MPC_MAX_VELOCITY_CHANGE_MM_S,
                ),
                (
                    DesignParameter::MpcMaxForce,
                    max_force_n,
                    Self::MPC_MAX_FORCE_N,
                ),
            ]
            .into_iter()
            .chain(compensation.into_iter().flat_map(|lag| {
                [
                    (
                        DesignParameter::CompensatedDelay,
                        lag.force_delay_s,
                        Self::ALIGNED_DELAY_S,
                    ),
                    (
                        DesignParameter::CompensatedBandwidth,
                        lag.force_bandwidth_hz,
                        Self::ALIGNED_BANDWIDTH_HZ,
                    ),
                    (
                        DesignParameter::CompensatedLead,
                        lag.lead_s,
                        Self::COMPENSATED_LEAD_S,
                    ),
                ]
            }))
            .find_map(|(parameter, value, range)| check(parameter, value, range)),
        };
        estimator.or(aligned).or(controller)
    }
}

/// A design as a combination name the host parses back to the same parts (`lstm@lag:15:20+
/// pi:0.31:0.041:28.5`: the alignment's delay in ms and bandwidth in Hz, the PI's P, I and
/// feed-forward lead in ms; `+mpc:lag:15:20`: the Smith predictor's lag); the Kalman
/// filter's noise, the velocity limit and the MPC's settings and lead are in the design's
/// JSON, not the name.
impl core::fmt::Display for PartsDesign {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self.estimator {
            EstimatorDesign::Lsm => f.write_str("lsm")?,
            EstimatorDesign::Kalman { .. } => f.write_str("kalman")?,
            EstimatorDesign::Lstm => f.write_str("lstm")?,
            EstimatorDesign::Fixed { stiffness_n_per_mm } => {
                write!(f, "fixed:{stiffness_n_per_mm}")?
            }
            EstimatorDesign::Host => f.write_str("host")?,
        }
        if let Some(lag) = self.aligned {
            write!(
                f,
                "@lag:{}:{}",
                milliseconds(lag.force_delay_s),
                lag.force_bandwidth_hz
            )?;
        }
        match self.controller {
            ControllerDesign::Pi {
                p,
                i,
                feedforward_lead_s,
                ..
            } => {
                write!(f, "+pi:{p}:{i}")?;
                if let Some(lead_s) = feedforward_lead_s {
                    write!(f, ":{}", milliseconds(lead_s))?;
                }
                Ok(())
            }
            ControllerDesign::Mpc { compensation, .. } => match compensation {
                None => f.write_str("+mpc"),
                Some(lag) => write!(
                    f,
                    "+mpc:lag:{}:{}",
                    milliseconds(lag.force_delay_s),
                    lag.force_bandwidth_hz
                ),
            },
        }
    }
}

/// Seconds as milliseconds, rounded to the microsecond (f32's 0.015 s is 15, not
/// 15.000001).
fn milliseconds(s: f32) -> f32 {
    libm::roundf(s * 1e6) / 1e3
}

/// Host to gripper.
///
/// Every command but `Hello`, `Ping` and the read-only record requests carries the `session`
/// the device chose in its answer
/// to the newest `Hello`: a command of any other session (a host that reconnected, a replay of
/// an old recording) is refused with [`FaultKind::WrongSession`], counted in
/// [`Telemetry::wrong_session`], and stops the motor.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum HostMessage {
    /// Opens a session (ending every motion, dropping the configuration); the gripper answers
    /// [`DeviceMessage::Hello`] with the session's identifier and accepts commands only if
    /// the versions match.
    Hello {
        /// The host's [`PROTOCOL_VERSION`].
        version: u16,
        /// Echoed in the answer. A `Hello` with the nonce of the one that opened the session
        /// in force (a host repeating its `Hello` until it is answered) keeps that session;
        /// any other nonce opens a new one.
        nonce: u32,
    },
    /// Liveness check; answered by [`DeviceMessage::Pong`].
    Ping {
        /// Echoed back.
        nonce: u32,
    },
    /// Sets limits, watchdog, mode and the parts; answered by [`DeviceMessage::Configured`]
    /// or a fault (a design out of the device's range first by
    /// [`DeviceMessage::DesignRefused`], naming the value).
    Configure {
        /// The session the command belongs to.
        session: u32,
        /// The configuration.
        config: Config,
        /// The parts to run in split and onboard mode, built by a designable image
        /// (`DeviceInfo::takes_design`); `None`: the image's own parts, as it boots.
        design: Option<PartsDesign>,
    },
    /// The finger velocity to hold until the next command (host mode; in split mode, for
    /// the approach before the first `Split`).
    Velocity {
        /// The session the command belongs to.
        session: u32,
        /// The command's sequence number.
        seq: u32,
        /// Finger velocity, in mm/s (positive closes).
        velocity_mm_s: f32,
    },
    /// Onboard mode: start the approach and tracking of `plan` (answered by telemetry whose
    /// phase is `Approach`, or a `BadCommand` fault naming nothing more).
    Start {
        /// The session the command belongs to.
        session: u32,
        /// The command's sequence number.
        seq: u32,
        /// What to run.
        plan: OnboardPlan,
    },
    /// Asks for the summary of the device's newest onboard run (answered by
    /// [`DeviceMessage::Summary`] with the nonce). Read-only, and so of no session: answered
    /// to any host, in any mode, configured or not, and it neither moves nor stops anything
    /// (a host following a run while another reads it stops nothing).
    RecordSummary {
        /// Echoed in the answer, so that an answer to an earlier request is not taken for
        /// this one's.
        nonce: u32,
    },
    /// Asks for the recorded steps of the newest onboard run in `[from_step, from_step +
    /// count)`: the device answers one [`DeviceMessage::Step`] per recorded step in the range,
    /// as fast as its link carries them beside the telemetry. Read-only and of no session,
    /// as `RecordSummary`; a new request replaces one not yet answered.
    RecordSteps {
        /// The first tracking step asked for.
        from_step: u32,
        /// How many steps from it.
        count: u32,
    },
    /// Split mode: the target force and the host's stiffness estimate.
    Split {
        /// The session the command belongs to.
        session: u32,
        /// The command's sequence number.
        seq: u32,
        /// Target normal force, in N.
        target_force_n: f32,
        /// Stiffness estimate k̂, in N/mm.
        stiffness_n_per_mm: f32,
    },
    /// Stop the motor and hold position (a `Stop` of another session stops it too, as
    /// every refused command does).
    Stop {
        /// The session the command belongs to.
        session: u32,
    },
    /// Open the fingers at this speed (a release), in mm/s.
    Open {
        /// The session the command belongs to.
        session: u32,
        /// The command's sequence number.
        seq: u32,
        /// Opening speed, in mm/s (> 0).
        velocity_mm_s: f32,
    },
}

/// How the newest onboard run ended (or that it has not).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RunEnd {
    /// No onboard run since boot.
    #[default]
    NotStarted,
    /// Approaching or tracking now.
    Running,
    /// It tracked the plan's whole duration.
    Completed,
    /// A host's `Stop` or `Open` ended it.
    Stopped,
    /// A fault ended it: the contact was not reached, the controller failed, or the device
    /// refused a command (a refusal stops the motor).
    Fault(FaultKind),
    /// A non-finite sensor reading ended it (the motor stopped; nothing drives it on such a
    /// reading).
    SensorInvalid,
}

impl RunEnd {
    /// Whether the run tracked its plan to the end.
    pub fn completed(self) -> bool {
        self == RunEnd::Completed
    }
}

impl core::fmt::Display for RunEnd {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            RunEnd::NotStarted => f.write_str("no onboard run has started"),
            RunEnd::Running => f.write_str("the run is still going"),
            RunEnd::Completed => f.write_str("the run tracked its whole plan"),
            RunEnd::Stopped => f.write_str("a host's stop ended the run"),
            RunEnd::Fault(kind) => write!(f, "the fault {kind} ended the run"),
            RunEnd::SensorInvalid => f.write_str("a non-finite sensor reading ended the run"),
        }
    }
}

/// What the device knows of its newest onboard run, kept in its RAM until the next `Start`
/// (a `Hello` keeps it: a host that reconnects downloads it).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RecordSummary {
    /// Onboard runs started since boot: this one's number (0: none yet). Every
    /// [`RecordedStep`] carries it, so steps of another run are never mixed in.
    pub run: u32,
    /// How it ended, or that it goes on.
    pub end: RunEnd,
    /// Device time of the `Start`, in µs.
    pub started_us: u64,
    /// Device time of the contact (the first tracking step's sample), in µs; 0 before it.
    pub contact_us: u64,
    /// Tracking steps run so far (step `n`'s time after contact is `n` control periods).
    pub steps: u32,
    /// The tracking steps the plan asked for.
    pub planned_steps: u32,
    /// The record keeps every `stride`-th step (1: every step; doubled each time the record
    /// fills, so that a long run fits in RAM, evenly decimated).
    pub stride: u32,
    /// Steps in the record.
    pub entries: u32,
    /// The record's capacity, in steps.
    pub capacity: u32,
    /// The device's control period, in µs.
    pub control_period_us: u32,
    /// The design of the parts that ran it (`None`: an image's own parts, or no run).
    pub design: Option<PartsDesign>,
}

/// One tracking step as the device recorded it: the sample its estimator and controller saw,
/// and what they made of it (the same values its telemetry carries live).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct StepEntry {
    /// Normal force, in N.
    pub force_n: f32,
    /// Tangential force, in N.
    pub tangential_force_n: f32,
    /// Finger position, in mm.
    pub position_mm: f32,
    /// The target force F_d, in N.
    pub target_force_n: f32,
    /// The device's stiffness estimate k̂, in N/mm.
    pub stiffness_n_per_mm: f32,
    /// The velocity command v_d, in mm/s.
    pub velocity_command_mm_s: f32,
}

/// What a tracking step's telemetry carries of it: the step as the record keeps it.
impl From<&Telemetry> for StepEntry {
    fn from(t: &Telemetry) -> Self {
        Self {
            force_n: t.force_n,
            tangential_force_n: t.tangential_force_n,
            position_mm: t.position_mm,
            target_force_n: t.target_force_n,
            stiffness_n_per_mm: t.stiffness_n_per_mm,
            velocity_command_mm_s: t.velocity_command_mm_s,
        }
    }
}

/// A recorded step, as [`HostMessage::RecordSteps`] is answered.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct RecordedStep {
    /// The run it belongs to ([`RecordSummary::run`]).
    pub run: u32,
    /// Tracking steps since contact.
    pub step: u32,
    /// What the device recorded.
    pub entry: StepEntry,
}

/// Status bits of [`Telemetry::status`].
pub mod status {
    /// The session's handshake succeeded and a configuration is in force.
    pub const CONFIGURED: u8 = 1 << 0;
    /// The motor is driven (not stopped).
    pub const MOTOR_ACTIVE: u8 = 1 << 1;
    /// The watchdog fired: no host command for longer than the timeout.
    pub const WATCHDOG: u8 = 1 << 2;
    /// The force exceeded the configured maximum; the firmware is backing off.
    pub const FORCE_LIMIT: u8 = 1 << 3;
    /// The firmware's controller is closing the force loop on the host's estimate (split).
    pub const SPLIT: u8 = 1 << 4;
    /// The firmware's estimator and controller are closing the force loop (onboard).
    pub const ONBOARD: u8 = 1 << 5;
}

/// One telemetry record (100 Hz by default).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Telemetry {
    /// Increments by one per record; gaps reveal dropped frames.
    pub seq: u32,
    /// Device time since boot, in µs.
    pub time_us: u64,
    /// Normal force, in N.
    pub force_n: f32,
    /// Tangential force, in N.
    pub tangential_force_n: f32,
    /// Finger position, in mm (positive closed).
    pub position_mm: f32,
    /// Finger velocity, in mm/s.
    pub velocity_mm_s: f32,
    /// The last host command's sequence number the device applied.
    pub last_command_seq: u32,
    /// [`status`] bits.
    pub status: u8,
    /// The onboard run's phase.
    pub phase: Phase,
    /// Tracking periods since contact (onboard); the record's time after contact is this
    /// times the control period.
    pub control_step: u32,
    /// The target force F_d the device's controller worked to, in N (0 in host mode).
    pub target_force_n: f32,
    /// The stiffness estimate k̂ the device's controller used, in N/mm: the device's own in
    /// onboard mode, the host's in split mode, 0 in host mode (where only the host has it).
    pub stiffness_n_per_mm: f32,
    /// The velocity command v_d in force, in mm/s: the host's in host mode, the device
    /// controller's in split and onboard mode. While [`status::FORCE_LIMIT`] is set the
    /// device opens at its back-off speed instead.
    pub velocity_command_mm_s: f32,
    /// Cycles of the last control step (estimator and controller) as the board's cycle
    /// counter measured them; 0 where the board has none or no step ran.
    pub step_cycles: u32,
    /// Commands refused since boot because they carried another session than the newest
    /// `Hello` opened.
    pub wrong_session: u32,
}

/// What went wrong on the device. Serialized by name (`"force_limit"`) in JSON; on the
/// wire by index.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FaultKind {
    /// No host command within the watchdog timeout: the motor was stopped.
    Watchdog,
    /// The force exceeded the configured maximum: the fingers backed off.
    ForceLimit,
    /// A command arrived before a successful handshake and configuration.
    NotConfigured,
    /// The host's protocol version differs.
    VersionMismatch,
    /// A configuration was refused (see the firmware's documentation of [`Config::problem`]).
    BadConfig,
    /// A command carried a non-finite or out-of-range value, or does not belong in the
    /// mode: refused, and the motor stopped.
    BadCommand,
    /// A command whose sequence number is not newer than every one of the session
    /// (replayed, reordered or from an old session): refused, and the motor stopped.
    StaleCommand,
    /// Onboard: the contact force was not reached within the plan's approach timeout.
    ContactNotReached,
    /// The device's controller produced a non-finite velocity command: motor stopped.
    ControlFailed,
    /// A command carrying another session than the one the newest `Hello` opened (a host
    /// that reconnected, or a replay): refused, counted, and the motor stopped.
    WrongSession,
    /// Onboard: the device's estimator returned a k̂ that is not finite and positive (the
    /// fault carries it): the run ended in that period, before its controller acted on it,
    /// and the motor stopped.
    EstimateInvalid,
}

impl FaultKind {
    /// The fault's name in reports (`force_limit`).
    ///
    /// ```
    /// use adaptigrip_hw_stm32::protocol::FaultKind;
    /// assert_eq!(FaultKind::ContactNotReached.name(), "contact_not_reached");
    /// ```
    pub fn name(self) -> &'static str {
        match self {
            FaultKind::Watchdog => "watchdog",
            FaultKind::ForceLimit => "force_limit",
            FaultKind::NotConfigured => "not_configured",
            FaultKind::VersionMismatch => "version_mismatch",
            FaultKind::BadConfig => "bad_config",
            FaultKind::BadCommand => "bad_command",
            FaultKind::StaleCommand => "stale_command",
            FaultKind::ContactNotReached => "contact_not_reached",
            FaultKind::ControlFailed => "control_failed",
            FaultKind::WrongSession => "wrong_session",
            FaultKind::EstimateInvalid => "estimate_invalid",
        }
    }

    /// Whether the device refused a command and stopped the motor for it (a fault of the
    /// host's commands, not of the grasp).
    pub fn is_refusal(self) -> bool {
        matches!(
            self,
            FaultKind::StaleCommand
                | FaultKind::BadCommand
                | FaultKind::WrongSession
                | FaultKind::NotConfigured
                | FaultKind::ControlFailed
        )
    }
}

impl core::fmt::Display for FaultKind {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.name())
    }
}

/// Gripper to host.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum DeviceMessage {
    /// The handshake's answer: the device's version and whether it accepted the host's.
    Hello {
        /// The device's [`PROTOCOL_VERSION`].
        version: u16,
        /// Whether the host's version matched.
        accepted: bool,
        /// The nonce of the `Hello` this answers.
        nonce: u32,
        /// The session the device opened (never 0): every later command must carry it.
        session: u32,
        /// The combination the firmware image runs in split and onboard mode.
        combo: CombinationName,
        /// The name of its controller (`pi`): split mode runs it on the host's estimate.
        controller: CombinationName,
        /// The target preview its controller asks for, in periods
        /// (`Controller::preview_steps`): split mode sends only the newest target, so the
        /// device refuses split mode for a controller that asks for one.
        preview_steps: u16,
        /// The device's control period, in µs (its parts were built for it).
        control_period_us: u32,
        /// The frequency of the cycle counter behind [`Telemetry::step_cycles`], in Hz.
        cycle_hz: u32,
        /// Bytes of the firmware's state (session, supervision, the combination's parts and
        /// their buffers): what the image needs in RAM beside its statics and call stack.
        state_bytes: u32,
        /// The board's own force limit, in N: `Config::max_force_n` may not exceed it.
        hard_max_force_n: f32,
        /// Whether the image builds its parts from a [`PartsDesign`] sent with `Configure`
        /// (the built-in image does; a user's own image of fixed parts does not).
        takes_design: bool,
    },
    /// Answer to [`HostMessage::Ping`].
    Pong {
        /// The ping's nonce.
        nonce: u32,
    },
    /// The configuration is in force, with the parts' design (`None`: an image's own parts,
    /// not described by a design).
    Configured {
        /// The configuration.
        config: Config,
        /// The design of the parts in force.
        design: Option<PartsDesign>,
    },
    /// A `Configure`'s design had a value outside the device's range (a `BadConfig` fault
    /// follows): nothing of it was applied, and the device is not configured.
    DesignRefused(DesignProblem),
    /// A telemetry record.
    Telemetry(Telemetry),
    /// The summary of the newest onboard run (answers [`HostMessage::RecordSummary`]).
    Summary {
        /// The request's nonce.
        nonce: u32,
        /// The summary.
        summary: RecordSummary,
    },
    /// One recorded step (answers [`HostMessage::RecordSteps`]).
    Step(RecordedStep),
    /// A fault report.
    Fault {
        /// What happened.
        kind: FaultKind,
        /// Device time, in µs.
        time_us: u64,
        /// The force at the time, in N.
        force_n: f32,
        /// Device time of the newest host message that fed the watchdog (a valid command,
        /// configuration or stop), in µs (0: none since boot): the watchdog's silence, and
        /// the latency from the host's last command to a fault, on the device's clock
        /// rather than the host's.
        last_command_us: u64,
        /// The value a part produced that the fault is about: the estimate k̂ in N/mm for
        /// `EstimateInvalid`, the velocity command in mm/s for `ControlFailed`; NaN for
        /// every other fault.
        value: f32,
    },
}

/// Hardware in the loop: the sensor sample of one 1 kHz tick, from the host's plant to a
/// firmware image built with its sensors and motor on a second serial link (the `hil`
/// build). The image runs tick `tick` on it, and answers [`HilActuation`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct HilSample {
    /// The tick this sample is for (1, 2, ...: the device's time is `tick` ms).
    pub tick: u32,
    /// Normal force, in N.
    pub force_n: f32,
    /// Tangential force, in N.
    pub tangential_force_n: f32,
    /// Finger position, in mm.
    pub position_mm: f32,
}

/// Hardware in the loop: the motor duty the image set in tick `tick`, for the host's plant
/// to apply for the next millisecond.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct HilActuation {
    /// The tick it answers.
    pub tick: u32,
    /// Motor duty in [-1, 1] (positive closes).
    pub duty: f32,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn combo_names_round_trip_and_cut_at_a_character_boundary() {
        assert_eq!(CombinationName::new("lstm+pi").as_str(), "lstm+pi");
        assert_eq!(CombinationName::new("").as_str(), "");
        let long = "a-name-that-is-longer-than-24-bytes";
        assert_eq!(CombinationName::new(long).as_str(), &long[..24]);
        // 23 ASCII bytes and a two-byte character: the character does not fit, and is left
        // out whole.
        let name = format!("{}é", "x".repeat(23));
        assert_eq!(CombinationName::new(&name).as_str(), "x".repeat(23));
    }

    /// On the wire a name is its length and its bytes; a name over 24 bytes, one holding a
    /// NUL and one that is not UTF-8 are refused, not cut or garbled.
    #[test]
    fn combo_names_travel_as_short_byte_strings_and_bad_ones_are_refused() {
        let mut buf = [0u8; 64];
        let wire = postcard::to_slice(&CombinationName::new("pi"), &mut buf).unwrap();
        assert_eq!(wire, &[2, b'p', b'i']);
        let back: CombinationName = postcard::from_bytes(wire).unwrap();
        assert_eq!(back.as_str(), "pi");
        let mut long = vec![25u8];
        long.extend(std::iter::repeat_n(b'x', 25));
        assert!(postcard::from_bytes::<CombinationName>(&long).is_err());
        assert!(postcard::from_bytes::<CombinationName>(&[2, b'p', 0]).is_err());
        assert!(postcard::from_bytes::<CombinationName>(&[2, 0xC3, 0x28]).is_err());
    }

    #[test]
    fn onboard_plans_out_of_range_name_what_is_wrong() {
        let config = Config::default();
        let plan = OnboardPlan {
            reference: OnboardReference::Trapezoid {
                low_n: 1.0,
                high_n: 6.0,
                rise_s: 2.0,
                hold_high_s: 2.0,
                fall_s: 2.0,
                hold_low_s: 2.0,
            },
            approach_velocity_mm_s: 2.0,
            contact_force_n: 0.5,
            approach_timeout_s: 30.0,
            duration_s: 20.0,
        };
        assert_eq!(plan.problem(&config), None);
        let fast = OnboardPlan {
            approach_velocity_mm_s: 1e3,
            ..plan
        };
        assert!(fast.problem(&config).unwrap().contains("approach velocity"));
        let endless = OnboardPlan {
            duration_s: f32::INFINITY,
            ..plan
        };
        assert!(endless.problem(&config).unwrap().contains("duration"));
        let flat = OnboardPlan {
            reference: OnboardReference::Trapezoid {
                low_n: 1.0,
                high_n: 6.0,
                rise_s: 0.0,
                hold_high_s: 0.0,
                fall_s: 0.0,
                hold_low_s: 0.0,
            },
            ..plan
        };
        assert!(flat.problem(&config).unwrap().contains("cycle"));
    }
}
