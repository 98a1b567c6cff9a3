//! The messages host and gripper exchange. Encoded with postcard (compact, no_std, serde), so
//! the host and the firmware share these very types; framing and integrity are in
//! [`crate::frame`].
//!
//! Floats are `f32`: the Cortex-M4 FPU is single precision, and 0.1 mN and 0.1 µm are far
//! below the sensors' resolution.

use serde::{Deserialize, Serialize};

/// The protocol version. A peer with another version is refused at the handshake.
pub const PROTOCOL_VERSION: u16 = 1;

/// Who computes the velocity command.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Mode {
    /// The host runs estimator and controller at 100 Hz and sends velocity commands.
    Host,
    /// The host sends the target force and its stiffness estimate; the firmware runs the
    /// stiffness-scaled PI at 1 kHz with the latest of both.
    Split,
}

/// The gripper's configuration; sent by the host before it starts a run.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Config {
    /// Who computes the velocity command.
    pub mode: Mode,
    /// Host silence after which the motor stops, in ms.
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
    /// Why the configuration is unusable, or `None` when it is fine.
    pub fn problem(&self) -> Option<&'static str> {
        if self.watchdog_ms == 0 {
            return Some("watchdog_ms must be > 0");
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

/// Host to gripper.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum HostMessage {
    /// Opens the session; the gripper answers [`DeviceMessage::Hello`] and accepts commands
    /// only if the versions match.
    Hello {
        /// The host's [`PROTOCOL_VERSION`].
        version: u16,
    },
    /// Liveness check; answered by [`DeviceMessage::Pong`].
    Ping {
        /// Echoed back.
        nonce: u32,
    },
    /// Sets limits, watchdog and mode; answered by [`DeviceMessage::Configured`] or a fault.
    Configure(Config),
    /// The finger velocity to hold until the next command (host mode; in split mode, for
    /// the approach before the first `Split`).
    Velocity {
        /// The command's sequence number.
        seq: u32,
        /// Finger velocity, in mm/s (positive closes).
        velocity_mm_s: f32,
    },
    /// Split mode: the target force and the host's stiffness estimate.
    Split {
        /// The command's sequence number.
        seq: u32,
        /// Target normal force, in N.
        target_force_n: f32,
        /// Stiffness estimate k̂, in N/mm.
        stiffness_n_per_mm: f32,
    },
    /// Stop the motor and hold position.
    Stop,
    /// Open the fingers at this speed (a release), in mm/s.
    Open {
        /// Opening speed, in mm/s (> 0).
        velocity_mm_s: f32,
    },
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
    /// The firmware's split-mode PI is closing the force loop.
    pub const SPLIT: u8 = 1 << 4;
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
}

/// What went wrong on the device.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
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
    /// A command carried a non-finite or out-of-range value and was ignored.
    BadCommand,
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
    },
    /// Answer to [`HostMessage::Ping`].
    Pong {
        /// The ping's nonce.
        nonce: u32,
    },
    /// The configuration is in force.
    Configured(Config),
    /// A telemetry record.
    Telemetry(Telemetry),
    /// A fault report.
    Fault {
        /// What happened.
        kind: FaultKind,
        /// Device time, in µs.
        time_us: u64,
        /// The force at the time, in N.
        force_n: f32,
    },
}
