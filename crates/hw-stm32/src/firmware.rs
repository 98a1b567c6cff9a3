//! The firmware's logic, independent of the chip: the 1 kHz loop, the motor's velocity loop,
//! the watchdog, the force limit, split mode and the protocol session. The board glue
//! (`firmware/` for the STM32F405) only moves bytes between the UART and [`Firmware::receive`]
//! / [`Firmware::pop_tx`] and calls [`Firmware::tick`] from its 1 kHz timer; everything that
//! decides what the motor does is here, tested on the host.

use crate::frame::{encode, FrameDecoder, MAX_FRAME};
use crate::protocol::{
    status, Config, DeviceMessage, FaultKind, HostMessage, Mode, Telemetry, PROTOCOL_VERSION,
};
use adaptigrip_controllers::{PiSettings, StiffnessScaledPi};
use adaptigrip_core::{Controller, Sample, Target};

/// One reading of the board's sensors.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SensorReading {
    /// Normal force, in N.
    pub force_n: f32,
    /// Tangential force, in N.
    pub tangential_force_n: f32,
    /// Finger position from the encoder, in mm (positive closed).
    pub position_mm: f32,
}

/// The board's sensors and motor driver, in physical units; a port implements it over its
/// ADC / encoder timer / PWM (see the crate's porting notes).
pub trait Board {
    /// Reads force sensor and encoder, converted to physical units.
    fn read_sensors(&mut self) -> SensorReading;
    /// Sets the motor drive, a duty cycle in [-1, 1] (positive closes).
    fn set_motor_duty(&mut self, duty: f32);
}

/// Settings of the firmware loop (compiled in; the host changes only [`Config`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FirmwareSettings {
    /// Loop rate, in Hz.
    pub tick_hz: f32,
    /// Feed-forward of the velocity loop: duty per mm/s (1 / the motor's no-load speed).
    pub duty_per_mm_s: f32,
    /// Proportional gain of the velocity loop, duty per mm/s of error.
    pub velocity_kp: f32,
    /// Integral gain of the velocity loop, duty per mm of accumulated error.
    pub velocity_ki: f32,
    /// Opening speed while the force is above the limit, in mm/s.
    pub backoff_mm_s: f32,
    /// Fraction of `max_force_n` below which a force-limit event ends.
    pub force_release_fraction: f32,
    /// Split-mode PI: proportional gain K_P, in 1/s.
    pub split_kp_per_s: f32,
    /// Split-mode PI: integral gain per 1 kHz tick (K_I T_host / T_tick scaled: see
    /// [`FirmwareSettings::default`]).
    pub split_ki_per_s: f32,
}

impl Default for FirmwareSettings {
    /// A 1 kHz loop for a motor of 125 mm/s no-load speed. The split-mode gains are the
    /// paper's (K_P = 1/T, K_I = 1/(2T) for the host's T = 10 ms) rewritten for the 1 ms tick,
    /// so the same continuous-time law runs: K_P = 100 /s, and the integral's per-tick weight
    /// is 50 /s x (1 ms / 10 ms) = 5 /s.
    fn default() -> Self {
        Self {
            tick_hz: 1000.0,
            duty_per_mm_s: 1.0 / 125.0,
            velocity_kp: 0.004,
            velocity_ki: 0.2,
            backoff_mm_s: 5.0,
            force_release_fraction: 0.9,
            split_kp_per_s: 100.0,
            split_ki_per_s: 5.0,
        }
    }
}

/// Bytes waiting for the UART; when full, the oldest whole frames are not overwritten: the
/// newest frame is dropped instead (telemetry is periodic, the next one follows).
struct TxQueue {
    buf: [u8; 1024],
    head: usize,
    len: usize,
    dropped_frames: u32,
}

impl TxQueue {
    const fn new() -> Self {
        Self {
            buf: [0; 1024],
            head: 0,
            len: 0,
            dropped_frames: 0,
        }
    }

    fn push_frame(&mut self, frame: &[u8]) {
        if self.len + frame.len() > self.buf.len() {
            self.dropped_frames = self.dropped_frames.saturating_add(1);
            return;
        }
        for &b in frame {
            let i = (self.head + self.len) % self.buf.len();
            self.buf[i] = b;
            self.len += 1;
        }
    }

    fn pop(&mut self) -> Option<u8> {
        if self.len == 0 {
            return None;
        }
        let b = self.buf[self.head];
        self.head = (self.head + 1) % self.buf.len();
        self.len -= 1;
        Some(b)
    }
}

/// The firmware: protocol session, safety supervision and the two control loops.
///
/// ```
/// use adaptigrip_hw_stm32::emulation::{EmulatedBoard, EmulatedObject};
/// use adaptigrip_hw_stm32::firmware::{Firmware, FirmwareSettings};
/// let mut fw = Firmware::new(EmulatedBoard::new(EmulatedObject::default(), 1), FirmwareSettings::default());
/// for t in 0..20u64 {
///     fw.tick(t * 1000);
/// }
/// // Unconfigured: the motor is never driven, and telemetry still flows.
/// assert_eq!(fw.board().duty(), 0.0);
/// assert!(fw.pop_tx().is_some());
/// ```
pub struct Firmware<B: Board> {
    board: B,
    settings: FirmwareSettings,
    decoder: FrameDecoder<HostMessage>,
    tx: TxQueue,
    version_ok: bool,
    config: Option<Config>,
    motor_active: bool,
    velocity_setpoint_mm_s: f32,
    split_target_n: f32,
    split_stiffness_n_per_mm: f32,
    split_pi: Option<StiffnessScaledPi>,
    split_active: bool,
    last_command_us: u64,
    last_command_seq: u32,
    watchdog_tripped: bool,
    force_limited: bool,
    ticks: u64,
    telemetry_seq: u32,
    previous_position_mm: Option<f32>,
    velocity_mm_s: f32,
    velocity_error_sum: f32,
    last_reading: SensorReading,
    now_us: u64,
}

impl<B: Board> Firmware<B> {
    /// Firmware on `board`, unconfigured, motor off.
    pub fn new(board: B, settings: FirmwareSettings) -> Self {
        Self {
            board,
            settings,
            decoder: FrameDecoder::new(),
            tx: TxQueue::new(),
            version_ok: false,
            config: None,
            motor_active: false,
            velocity_setpoint_mm_s: 0.0,
            split_target_n: 0.0,
            split_stiffness_n_per_mm: 1.0,
            split_pi: None,
            split_active: false,
            last_command_us: 0,
            last_command_seq: 0,
            watchdog_tripped: false,
            force_limited: false,
            ticks: 0,
            telemetry_seq: 0,
            previous_position_mm: None,
            velocity_mm_s: 0.0,
            velocity_error_sum: 0.0,
            last_reading: SensorReading::default(),
            now_us: 0,
        }
    }

    /// The board (e.g. to inspect an emulated object in tests).
    pub fn board(&self) -> &B {
        &self.board
    }

    /// The configuration in force, if any.
    pub fn config(&self) -> Option<&Config> {
        self.config.as_ref()
    }

    /// Frames received, dropped for a bad CRC, and otherwise malformed.
    pub fn link_stats(&self) -> crate::frame::FrameStats {
        self.decoder.stats()
    }

    /// Outgoing frames dropped because the UART could not keep up.
    pub fn tx_dropped_frames(&self) -> u32 {
        self.tx.dropped_frames
    }

    /// The next byte for the UART.
    pub fn pop_tx(&mut self) -> Option<u8> {
        self.tx.pop()
    }

    /// One byte from the UART; a complete valid frame is acted on at once.
    pub fn receive(&mut self, byte: u8) {
        if let Some(Ok(message)) = self.decoder.push(byte) {
            self.handle(message);
        }
    }

    fn send(&mut self, message: &DeviceMessage) {
        let mut frame = [0u8; MAX_FRAME];
        if let Ok(n) = encode(message, &mut frame) {
            self.tx.push_frame(&frame[..n]);
        }
    }

    fn fault(&mut self, kind: FaultKind) {
        let message = DeviceMessage::Fault {
            kind,
            time_us: self.now_us,
            force_n: self.last_reading.force_n,
        };
        self.send(&message);
    }

    fn status(&self) -> u8 {
        let mut s = 0;
        if self.config.is_some() {
            s |= status::CONFIGURED;
        }
        if self.motor_active {
            s |= status::MOTOR_ACTIVE;
        }
        if self.watchdog_tripped {
            s |= status::WATCHDOG;
        }
        if self.force_limited {
            s |= status::FORCE_LIMIT;
        }
        if self.split_active {
            s |= status::SPLIT;
        }
        s
    }

    fn stop_motor(&mut self) {
        self.motor_active = false;
        self.split_active = false;
        self.velocity_setpoint_mm_s = 0.0;
    }

    /// A valid command from the host: feeds the watchdog and re-arms it.
    fn commanded(&mut self, seq: Option<u32>) {
        self.last_command_us = self.now_us;
        self.watchdog_tripped = false;
        if let Some(seq) = seq {
            self.last_command_seq = seq;
        }
    }

    fn handle(&mut self, message: HostMessage) {
        match message {
            HostMessage::Hello { version } => {
                self.version_ok = version == PROTOCOL_VERSION;
                self.config = None;
                self.stop_motor();
                self.send(&DeviceMessage::Hello {
                    version: PROTOCOL_VERSION,
                    accepted: self.version_ok,
                });
                if !self.version_ok {
                    self.fault(FaultKind::VersionMismatch);
                }
            }
            HostMessage::Ping { nonce } => self.send(&DeviceMessage::Pong { nonce }),
            _ if !self.version_ok => self.fault(FaultKind::NotConfigured),
            HostMessage::Configure(config) => {
                if config.problem().is_some() {
                    self.fault(FaultKind::BadConfig);
                    return;
                }
                let pi = StiffnessScaledPi::new(PiSettings {
                    period_s: 1.0 / self.settings.tick_hz as f64,
                    proportional_gain_per_s: self.settings.split_kp_per_s as f64,
                    integral_gain_per_s: self.settings.split_ki_per_s as f64,
                    max_velocity_mm_s: config.max_velocity_mm_s as f64,
                });
                self.split_pi = pi.ok();
                self.config = Some(config);
                self.stop_motor();
                self.commanded(None);
                self.send(&DeviceMessage::Configured(config));
            }
            _ if self.config.is_none() => self.fault(FaultKind::NotConfigured),
            HostMessage::Stop => {
                self.stop_motor();
                self.commanded(None);
            }
            HostMessage::Open { velocity_mm_s } => {
                if !(velocity_mm_s.is_finite() && velocity_mm_s > 0.0) {
                    self.fault(FaultKind::BadCommand);
                    return;
                }
                let limit = self.config.map_or(0.0, |c| c.max_velocity_mm_s);
                self.velocity_setpoint_mm_s = -velocity_mm_s.min(limit);
                self.motor_active = true;
                self.commanded(None);
            }
            // Accepted in both modes: split mode approaches the object by velocity commands
            // before it hands the force loop to the firmware.
            HostMessage::Velocity { seq, velocity_mm_s } => {
                let Some(config) = self.config else { return };
                if !velocity_mm_s.is_finite() {
                    self.fault(FaultKind::BadCommand);
                    return;
                }
                let limit = config.max_velocity_mm_s;
                self.velocity_setpoint_mm_s = velocity_mm_s.clamp(-limit, limit);
                self.motor_active = true;
                self.split_active = false;
                self.commanded(Some(seq));
            }
            HostMessage::Split {
                seq,
                target_force_n,
                stiffness_n_per_mm,
            } => {
                let Some(config) = self.config else { return };
                let valid = target_force_n.is_finite()
                    && target_force_n >= 0.0
                    && target_force_n <= config.max_force_n
                    && stiffness_n_per_mm.is_finite()
                    && stiffness_n_per_mm > 0.0;
                if config.mode != Mode::Split || !valid {
                    self.fault(FaultKind::BadCommand);
                    return;
                }
                if !self.split_active {
                    if let Some(pi) = self.split_pi.as_mut() {
                        pi.reset();
                    }
                }
                self.split_target_n = target_force_n;
                self.split_stiffness_n_per_mm = stiffness_n_per_mm;
                self.motor_active = true;
                self.split_active = true;
                self.commanded(Some(seq));
            }
        }
    }

    /// One period of the 1 kHz loop at device time `now_us`: read the sensors, supervise,
    /// compute the velocity set-point, close the velocity loop, and queue telemetry.
    pub fn tick(&mut self, now_us: u64) {
        self.now_us = now_us;
        let dt_s = 1.0 / self.settings.tick_hz;
        let reading = self.board.read_sensors();
        self.last_reading = reading;
        let finite = reading.force_n.is_finite() && reading.position_mm.is_finite();
        // Velocity from encoder differences, lightly filtered (2 ms).
        if let (Some(prev), true) = (self.previous_position_mm, finite) {
            let raw = (reading.position_mm - prev) / dt_s;
            self.velocity_mm_s += (raw - self.velocity_mm_s) * 0.5;
        }
        if finite {
            self.previous_position_mm = Some(reading.position_mm);
        }

        if let Some(config) = self.config {
            // Watchdog: host silent longer than the timeout stops the motor.
            let silent_us = now_us.saturating_sub(self.last_command_us);
            if self.motor_active && silent_us > config.watchdog_ms as u64 * 1000 {
                self.stop_motor();
                self.watchdog_tripped = true;
                self.fault(FaultKind::Watchdog);
            }
            // Force limit: back off until the force is clearly below the maximum.
            if finite && reading.force_n > config.max_force_n && !self.force_limited {
                self.force_limited = true;
                self.fault(FaultKind::ForceLimit);
            } else if self.force_limited
                && finite
                && reading.force_n < config.max_force_n * self.settings.force_release_fraction
            {
                self.force_limited = false;
                if let Some(pi) = self.split_pi.as_mut() {
                    pi.reset();
                }
            }
            if !finite {
                // A sensor that reads NaN cannot be controlled on: hold still.
                self.stop_motor();
            }
            if self.motor_active && self.split_active {
                if let Some(pi) = self.split_pi.as_mut() {
                    let sample = Sample::new(
                        now_us as f64 * 1e-6,
                        reading.force_n as f64,
                        reading.position_mm as f64,
                    );
                    let v = pi.update(
                        &sample,
                        &Target::now(self.split_target_n as f64),
                        self.split_stiffness_n_per_mm as f64,
                    );
                    self.velocity_setpoint_mm_s = v as f32;
                }
            }
        }

        let setpoint = if self.force_limited {
            -self.settings.backoff_mm_s
        } else if self.motor_active {
            self.velocity_setpoint_mm_s
        } else {
            0.0
        };
        let duty = if self.motor_active || self.force_limited {
            let error = setpoint - self.velocity_mm_s;
            self.velocity_error_sum = (self.velocity_error_sum + error * dt_s).clamp(-5.0, 5.0);
            setpoint * self.settings.duty_per_mm_s
                + self.settings.velocity_kp * error
                + self.settings.velocity_ki * self.velocity_error_sum
        } else {
            self.velocity_error_sum = 0.0;
            0.0
        };
        self.board.set_motor_duty(duty.clamp(-1.0, 1.0));

        self.ticks += 1;
        let every = self.config.map_or(10, |c| c.telemetry_every_ticks) as u64;
        if self.ticks.is_multiple_of(every) {
            let telemetry = Telemetry {
                seq: self.telemetry_seq,
                time_us: now_us,
                force_n: reading.force_n,
                tangential_force_n: reading.tangential_force_n,
                position_mm: reading.position_mm,
                velocity_mm_s: self.velocity_mm_s,
                last_command_seq: self.last_command_seq,
                status: self.status(),
            };
            self.telemetry_seq = self.telemetry_seq.wrapping_add(1);
            self.send(&DeviceMessage::Telemetry(telemetry));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::{encode, MAX_FRAME};

    /// A board whose force sensor reads `force_n` (NaN to fake a broken sensor).
    struct FakeBoard {
        force_n: f32,
        duty: f32,
    }

    impl Board for FakeBoard {
        fn read_sensors(&mut self) -> SensorReading {
            SensorReading {
                force_n: self.force_n,
                tangential_force_n: 0.0,
                position_mm: 0.0,
            }
        }
        fn set_motor_duty(&mut self, duty: f32) {
            self.duty = duty;
        }
    }

    fn send(fw: &mut Firmware<FakeBoard>, m: &HostMessage) {
        let mut buf = [0u8; MAX_FRAME];
        let n = encode(m, &mut buf).unwrap();
        for &b in &buf[..n] {
            fw.receive(b);
        }
    }

    fn configured(force_n: f32) -> Firmware<FakeBoard> {
        let mut fw = Firmware::new(
            FakeBoard { force_n, duty: 0.0 },
            FirmwareSettings::default(),
        );
        send(
            &mut fw,
            &HostMessage::Hello {
                version: PROTOCOL_VERSION,
            },
        );
        send(&mut fw, &HostMessage::Configure(Config::default()));
        assert!(fw.config().is_some());
        fw
    }

    #[test]
    fn a_velocity_command_drives_the_motor_and_stop_ends_it() {
        let mut fw = configured(1.0);
        send(
            &mut fw,
            &HostMessage::Velocity {
                seq: 1,
                velocity_mm_s: 10.0,
            },
        );
        fw.tick(1000);
        assert!(fw.board().duty > 0.0);
        send(&mut fw, &HostMessage::Stop);
        fw.tick(2000);
        assert_eq!(fw.board().duty, 0.0);
    }

    #[test]
    fn a_nan_force_reading_stops_the_motor() {
        let mut fw = configured(f32::NAN);
        send(
            &mut fw,
            &HostMessage::Velocity {
                seq: 1,
                velocity_mm_s: 10.0,
            },
        );
        fw.tick(1000);
        assert_eq!(fw.board().duty, 0.0);
    }

    #[test]
    fn commands_before_the_handshake_are_refused() {
        let mut fw = Firmware::new(
            FakeBoard {
                force_n: 1.0,
                duty: 0.0,
            },
            FirmwareSettings::default(),
        );
        send(
            &mut fw,
            &HostMessage::Velocity {
                seq: 1,
                velocity_mm_s: 10.0,
            },
        );
        fw.tick(1000);
        assert_eq!(fw.board().duty, 0.0);
        send(
            &mut fw,
            &HostMessage::Split {
                seq: 2,
                target_force_n: 1.0,
                stiffness_n_per_mm: 1.0,
            },
        );
        fw.tick(2000);
        assert_eq!(fw.board().duty, 0.0);
    }

    #[test]
    fn split_commands_out_of_range_are_ignored() {
        let mut fw = configured(1.0);
        let config = Config {
            mode: Mode::Split,
            ..Config::default()
        };
        send(&mut fw, &HostMessage::Configure(config));
        for (target, k) in [
            (f32::NAN, 1.0),
            (1.0, 0.0),
            (1.0, f32::INFINITY),
            (-1.0, 1.0),
            (1e6, 1.0),
        ] {
            send(
                &mut fw,
                &HostMessage::Split {
                    seq: 3,
                    target_force_n: target,
                    stiffness_n_per_mm: k,
                },
            );
            fw.tick(1000);
            assert_eq!(fw.board().duty, 0.0, "acted on target {target}, k {k}");
        }
        // A valid one moves the finger toward the target (1.5 N > 1 N measured).
        send(
            &mut fw,
            &HostMessage::Split {
                seq: 4,
                target_force_n: 1.5,
                stiffness_n_per_mm: 1.0,
            },
        );
        fw.tick(2000);
        assert!(fw.board().duty > 0.0);
    }
}
