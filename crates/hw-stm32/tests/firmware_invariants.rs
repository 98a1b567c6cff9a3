//! The firmware core's safety rules as properties over random sequences of inputs: sensor
//! readings (NaN and infinities among them, on stiff and soft objects), every host message
//! with any session and sequence number, replays of earlier frames (an old session's too),
//! garbage bytes, link silences and reconnections (`Hello`).
//!
//! A model written here from the protocol's rules, not from the firmware's code, follows what
//! the host sent and decides which commands the device must accept; after every 1 kHz tick
//! the firmware must agree with it:
//!
//! - the motor is driven by a command only in a configured session, with a fresh valid
//!   command not undone since, within the watchdog time of the last valid command, and on a
//!   finite reading (a non-finite one gets no duty but a brake's on a finger the encoder
//!   still sees closing, and none at all when the encoder reading is the bad one);
//! - the force limit's back-off drives only in a configured session, within the watchdog
//!   time, on a finite reading: a `Hello` ends every motion, back-off included;
//! - the force never passes the configured limit (nor the board's), at any velocity the
//!   device allows, on objects up to 60 N/mm behind the 8 N/mm fingertip, a bad force
//!   reading included (the device brakes on the encoder); only a finger that coasts because
//!   its encoder reads NaN may go past it, by exactly the coast the model computes;
//! - the configuration in force and the count of wrong-session commands are the model's.

use adaptigrip_controllers::{PiSettings, StiffnessScaledPi};
use adaptigrip_estimators::{Lsm, LsmSettings};
use adaptigrip_hw_stm32::emulation::{EmulatedBoard, EmulatedObject};
use adaptigrip_hw_stm32::firmware::{
    Board, DeviceParts, Drive, Firmware, FirmwareSettings, SensorReading,
};
use adaptigrip_hw_stm32::frame::{encode, FrameDecoder, MAX_FRAME};
use adaptigrip_hw_stm32::protocol::{Config, DeviceMessage, HostMessage, Mode, PROTOCOL_VERSION};
use proptest::prelude::*;

mod common;
use common::{cases, drain};

/// A sensor fault in one tick's reading.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Glitch {
    ForceNan,
    ForceInfinite,
    ForceMinusInfinite,
    PositionNan,
    TangentialInfinite,
}

/// The emulated gripper, with the reading of the next tick glitched on demand.
struct GlitchyBoard {
    inner: EmulatedBoard,
    glitch: Option<Glitch>,
}

impl Board for GlitchyBoard {
    fn read_sensors(&mut self) -> SensorReading {
        let mut r = self.inner.read_sensors();
        match self.glitch {
            Some(Glitch::ForceNan) => r.force_n = f32::NAN,
            Some(Glitch::ForceInfinite) => r.force_n = f32::INFINITY,
            Some(Glitch::ForceMinusInfinite) => r.force_n = f32::NEG_INFINITY,
            Some(Glitch::PositionNan) => r.position_mm = f32::NAN,
            Some(Glitch::TangentialInfinite) => r.tangential_force_n = f32::INFINITY,
            None => {}
        }
        r
    }
    fn set_motor_duty(&mut self, duty: f32) {
        self.inner.set_motor_duty(duty)
    }
}

type Fw = Firmware<GlitchyBoard, Lsm, StiffnessScaledPi>;

/// Which session a command claims.
#[derive(Clone, Copy, Debug)]
enum SessionPick {
    Current,
    /// One of the earlier sessions (the newest earlier one when there is one).
    Old,
    Any(u32),
}

/// Which sequence number a command carries.
#[derive(Clone, Copy, Debug)]
enum SeqPick {
    Next,
    /// The session's newest again (a replay).
    Newest,
    Any(u32),
}

#[derive(Clone, Copy, Debug)]
enum Command {
    Configure(Config),
    Velocity(f32),
    Split {
        target_n: f32,
        stiffness: f32,
    },
    Open(f32),
    /// A read-only request: the record's summary (`None`) or its steps from a step.
    Record(Option<u32>),
    Stop,
}

#[derive(Clone, Debug)]
enum Op {
    Hello {
        good_version: bool,
    },
    Send(SessionPick, SeqPick, Command),
    /// An earlier frame, sent again byte for byte.
    Replay(prop::sample::Index),
    Garbage(Vec<u8>),
    /// `ticks` ms of device time, `glitched` of them from the `from`-th on with `glitch` in
    /// the reading.
    Ticks {
        ticks: u16,
        glitch: Option<Glitch>,
        from: u16,
        glitched: u16,
    },
}

fn value_f32(range: std::ops::Range<f32>) -> impl Strategy<Value = f32> {
    prop_oneof![
        8 => range,
        1 => Just(f32::NAN),
        1 => Just(f32::INFINITY),
        1 => Just(f32::NEG_INFINITY),
    ]
}

fn config() -> impl Strategy<Value = Config> {
    (
        prop_oneof![4 => Just(Mode::Host), 1 => Just(Mode::Split)],
        prop_oneof![8 => 1u16..=200, 1 => 201u16..=u16::MAX, 1 => Just(0u16)],
        prop_oneof![8 => 0.5f32..20.0, 1 => Just(20.0f32), 1 => 20.0f32..40.0, 1 => Just(f32::NAN)],
        prop_oneof![4 => 10.0f32..100.0, 4 => Just(100.0f32), 1 => Just(-1.0f32)],
        prop_oneof![4 => Just(10u16), 1 => 1u16..20],
    )
        .prop_map(
            |(mode, watchdog_ms, max_force_n, max_velocity_mm_s, telemetry_every_ticks)| Config {
                mode,
                watchdog_ms,
                max_force_n,
                max_velocity_mm_s,
                telemetry_every_ticks,
            },
        )
}

fn command() -> impl Strategy<Value = Command> {
    prop_oneof![
        2 => config().prop_map(Command::Configure),
        10 => prop_oneof![3 => value_f32(-150.0..150.0), 2 => Just(100.0f32), 1 => Just(1e9f32)]
            .prop_map(Command::Velocity),
        2 => (value_f32(-1.0..25.0), value_f32(-0.1..10.0))
            .prop_map(|(target_n, stiffness)| Command::Split { target_n, stiffness }),
        1 => value_f32(-5.0..120.0).prop_map(Command::Open),
        1 => prop::option::of(0u32..200).prop_map(Command::Record),
        2 => Just(Command::Stop),
    ]
}

fn op() -> impl Strategy<Value = Op> {
    let session = prop_oneof![
        8 => Just(SessionPick::Current),
        1 => Just(SessionPick::Old),
        1 => any::<u32>().prop_map(SessionPick::Any),
    ];
    let seq = prop_oneof![
        8 => Just(SeqPick::Next),
        1 => Just(SeqPick::Newest),
        1 => (0u32..50).prop_map(SeqPick::Any),
    ];
    let glitch = prop_oneof![
        6 => Just(None),
        1 => Just(Some(Glitch::ForceNan)),
        1 => Just(Some(Glitch::ForceInfinite)),
        1 => Just(Some(Glitch::ForceMinusInfinite)),
        1 => Just(Some(Glitch::PositionNan)),
        1 => Just(Some(Glitch::TangentialInfinite)),
    ];
    prop_oneof![
        1 => prop::bool::weighted(0.9).prop_map(|good_version| Op::Hello { good_version }),
        12 => (session, seq, command()).prop_map(|(a, b, c)| Op::Send(a, b, c)),
        2 => any::<prop::sample::Index>().prop_map(Op::Replay),
        1 => prop::collection::vec(any::<u8>(), 1..40).prop_map(Op::Garbage),
        12 => (1u16..80, glitch, 0u16..80, 1u16..40).prop_map(
            |(ticks, glitch, from, glitched)| Op::Ticks {
                ticks,
                glitch,
                from,
                glitched,
            }
        ),
    ]
}

fn object() -> impl Strategy<Value = EmulatedObject> {
    (
        0.0f32..3.0,
        prop_oneof![2 => 0.05f32..5.0, 1 => 5.0f32..60.0],
        any::<bool>(),
        prop_oneof![Just(0.0f32), Just(0.005f32)],
    )
        .prop_map(|(gap_mm, stiffness, hertz, force_noise_n)| EmulatedObject {
            gap_mm,
            stiffness,
            hertz,
            force_noise_n,
            ..EmulatedObject::default()
        })
}

/// What the host knows and the protocol's rules imply.
#[derive(Default)]
struct Model {
    /// Whether the newest Hello's version was accepted.
    version_ok: bool,
    /// The sessions the device opened, the current one last.
    sessions: Vec<u32>,
    /// The nonce of the Hello that opened the current session.
    hello_nonce: Option<u32>,
    config: Option<Config>,
    newest_seq: u32,
    /// A valid command is in force (not stopped, refused, timed out or cut by a NaN).
    commanded: bool,
    last_valid_us: u64,
    wrong_session: u32,
    /// The force limit of the newest configuration.
    limit_n: Option<f32>,
    /// What the force may reach above the limit until the stop it covers can add nothing
    /// more: what a stop from the velocity at a (re)configuration or a Hello still adds (a
    /// new limit takes effect at once, the finger's momentum does not), or the whole coast
    /// of a finger closing when its encoder read NaN (no duty, so not the device's to
    /// bound).
    allowance_n: f32,
}

impl Model {
    fn session(&self) -> u32 {
        self.sessions.last().copied().unwrap_or(0)
    }

    fn accepts_config(config: &Config) -> bool {
        config.problem().is_none()
            && config.max_force_n <= FirmwareSettings::default().hard_max_force_n
    }

    /// The device's duty may come from a command now (ticks checked at `now_us`).
    fn within_watchdog(&self, now_us: u64) -> bool {
        self.config.is_some_and(|c| {
            now_us.saturating_sub(self.last_valid_us) <= c.watchdog_ms as u64 * 1000
        })
    }

    fn refused(&mut self) {
        self.commanded = false;
    }

    /// Applies a command the host sent with `session` and `seq`, at `now_us`.
    /// A stop now still adds up to this: the force now and the stop from `velocity_mm_s`.
    fn stopping_from(&mut self, force_n: f32, velocity_mm_s: f32) {
        let reach_n = force_n + FirmwareSettings::default().stopping_force_n(velocity_mm_s);
        self.allowance_n = self.allowance_n.max(reach_n);
    }

    fn command(
        &mut self,
        session: u32,
        seq: u32,
        command: Command,
        now_us: u64,
        board: &EmulatedBoard,
    ) {
        if let Command::Record(_) = command {
            // Read-only and of no session: answered to anyone, configured or not; it
            // neither feeds the watchdog nor stops anything.
            return;
        }
        if !self.version_ok {
            return self.refused();
        }
        if session != self.session() {
            self.wrong_session += 1;
            return self.refused();
        }
        if let Command::Configure(config) = command {
            if Self::accepts_config(&config) {
                self.config = Some(config);
                self.commanded = false;
                self.last_valid_us = now_us;
                self.limit_n = Some(config.max_force_n);
                self.stopping_from(board.true_force_n(), board.velocity_mm_s());
            } else {
                self.refused();
            }
            return;
        }
        let Some(config) = self.config else {
            return self.refused();
        };
        if let Command::Stop = command {
            self.commanded = false;
            self.last_valid_us = now_us;
            return;
        }
        if seq <= self.newest_seq {
            return self.refused();
        }
        let valid = match command {
            Command::Velocity(v) => v.is_finite(),
            Command::Open(v) => v.is_finite() && v > 0.0,
            Command::Split {
                target_n,
                stiffness,
            } => {
                config.mode == Mode::Split
                    && target_n.is_finite()
                    && (0.0..=config.max_force_n).contains(&target_n)
                    && stiffness.is_finite()
                    && stiffness > 0.0
            }
            Command::Configure(_) | Command::Stop | Command::Record(_) => {
                unreachable!("handled above")
            }
        };
        if !valid {
            return self.refused();
        }
        self.newest_seq = seq;
        self.commanded = true;
        self.last_valid_us = now_us;
    }
}

fn frame(m: &HostMessage) -> Vec<u8> {
    let mut buf = [0u8; MAX_FRAME];
    let n = encode(m, &mut buf).unwrap();
    buf[..n].to_vec()
}

fn message(session: u32, seq: u32, command: Command) -> HostMessage {
    match command {
        Command::Configure(config) => HostMessage::Configure {
            session,
            config,
            design: None,
        },
        Command::Velocity(velocity_mm_s) => HostMessage::Velocity {
            session,
            seq,
            velocity_mm_s,
        },
        Command::Split {
            target_n,
            stiffness,
        } => HostMessage::Split {
            session,
            seq,
            target_force_n: target_n,
            stiffness_n_per_mm: stiffness,
        },
        Command::Open(velocity_mm_s) => HostMessage::Open {
            session,
            seq,
            velocity_mm_s,
        },
        Command::Record(None) => HostMessage::RecordSummary { nonce: seq },
        Command::Record(Some(from_step)) => HostMessage::RecordSteps {
            from_step,
            count: 50,
        },
        Command::Stop => HostMessage::Stop { session },
    }
}

fn check(ops: Vec<Op>, object: EmulatedObject) -> Result<(), TestCaseError> {
    let parts = DeviceParts {
        design: None,
        designer: None,
        name: "lsm+pi",
        controller_name: "pi",
        estimator: Lsm::new(LsmSettings::default()).unwrap(),
        controller: StiffnessScaledPi::new(PiSettings::for_period(0.01)).unwrap(),
    };
    let board = GlitchyBoard {
        inner: EmulatedBoard::new(object, 7),
        glitch: None,
    };
    let hard_max_n = FirmwareSettings::default().hard_max_force_n;
    let mut fw: Fw = Firmware::new(board, FirmwareSettings::default(), parts);
    let mut decoder = FrameDecoder::<DeviceMessage>::new();
    let mut model = Model::default();
    let mut sent: Vec<Vec<u8>> = Vec::new();
    let mut now_us = 0u64;
    let mut hello_nonce = 0u32;
    // The nonce the next Hello answer must echo.
    let mut expected_nonce = 0u32;
    for op in ops {
        let bytes = match op {
            Op::Hello { good_version } => {
                hello_nonce += 1;
                expected_nonce = hello_nonce;
                let version = if good_version {
                    PROTOCOL_VERSION
                } else {
                    PROTOCOL_VERSION + 1
                };
                frame(&HostMessage::Hello {
                    version,
                    nonce: hello_nonce,
                })
            }
            Op::Send(session_pick, seq_pick, command) => {
                let current = model.session();
                let session = match session_pick {
                    SessionPick::Current => current,
                    SessionPick::Old => model
                        .sessions
                        .iter()
                        .rev()
                        .nth(1)
                        .copied()
                        .unwrap_or(current.wrapping_add(1)),
                    SessionPick::Any(s) => s,
                };
                let seq = match seq_pick {
                    SeqPick::Next => model.newest_seq + 1,
                    SeqPick::Newest => model.newest_seq,
                    SeqPick::Any(s) => s,
                };
                model.command(session, seq, command, now_us, &fw.board().inner);
                frame(&message(session, seq, command))
            }
            Op::Replay(index) => {
                if sent.is_empty() {
                    continue;
                }
                let bytes = sent[index.index(sent.len())].clone();
                // What the replayed frame is decides the model's step.
                let mut d = FrameDecoder::<HostMessage>::new();
                let m = bytes.iter().find_map(|&b| d.push(b)).and_then(Result::ok);
                match m {
                    Some(HostMessage::Hello { nonce, .. }) => expected_nonce = nonce,
                    Some(m) => {
                        let (session, seq, command) = match m {
                            HostMessage::Configure {
                                session, config, ..
                            } => (session, 0, Command::Configure(config)),
                            HostMessage::Velocity {
                                session,
                                seq,
                                velocity_mm_s,
                            } => (session, seq, Command::Velocity(velocity_mm_s)),
                            HostMessage::Split {
                                session,
                                seq,
                                target_force_n,
                                stiffness_n_per_mm,
                            } => (
                                session,
                                seq,
                                Command::Split {
                                    target_n: target_force_n,
                                    stiffness: stiffness_n_per_mm,
                                },
                            ),
                            HostMessage::Open {
                                session,
                                seq,
                                velocity_mm_s,
                            } => (session, seq, Command::Open(velocity_mm_s)),
                            HostMessage::RecordSummary { .. } => (0, 0, Command::Record(None)),
                            HostMessage::RecordSteps { from_step, .. } => {
                                (0, 0, Command::Record(Some(from_step)))
                            }
                            HostMessage::Stop { session } => (session, 0, Command::Stop),
                            HostMessage::Start { .. }
                            | HostMessage::Hello { .. }
                            | HostMessage::Ping { .. } => unreachable!("never sent"),
                        };
                        model.command(session, seq, command, now_us, &fw.board().inner);
                    }
                    None => unreachable!("every sent frame decodes"),
                }
                bytes
            }
            Op::Garbage(bytes) => {
                // Garbage that happens to be a valid frame is vanishingly rare (a CRC-32
                // over a COBS frame); the delimiter after it keeps the next frame whole.
                let mut bytes = bytes;
                bytes.push(0);
                for &b in &bytes {
                    fw.receive(b);
                }
                continue;
            }
            Op::Ticks {
                ticks,
                glitch,
                from,
                glitched,
            } => {
                for i in 0..ticks {
                    now_us += 1000;
                    let glitch =
                        glitch.filter(|_| (from..from.saturating_add(glitched)).contains(&i));
                    fw.board_mut().glitch = glitch;
                    if glitch.is_some() {
                        model.commanded = false;
                    }
                    if glitch == Some(Glitch::PositionNan) {
                        // Nothing measures the motion: the finger coasts (at most to where
                        // a coast from here ends).
                        let coast_n = coasted_force_n(&object, &fw.board().inner);
                        model.allowance_n = model.allowance_n.max(coast_n);
                    }
                    if !model.within_watchdog(now_us) {
                        model.commanded = false;
                    }
                    fw.tick(now_us);
                    let duty = fw.board().inner.duty();
                    let drive = fw.drive();
                    match glitch {
                        Some(Glitch::PositionNan) => {
                            prop_assert_eq!(duty, 0.0, "duty on a {:?} reading", glitch);
                            prop_assert_eq!(fw.drive(), Drive::Off);
                        }
                        Some(_) => {
                            // At most a brake, which never closes.
                            prop_assert!(
                                matches!(fw.drive(), Drive::Off | Drive::Brake) && duty <= 0.0,
                                "{:?} with duty {} on a {:?} reading",
                                fw.drive(),
                                duty,
                                glitch
                            );
                        }
                        None => {}
                    }
                    match drive {
                        Drive::Command => {
                            prop_assert!(
                                model.commanded && model.within_watchdog(now_us),
                                "driven by a command the model refused or that timed out \
                                 (config {:?}, t {} us, last valid {} us)",
                                model.config,
                                now_us,
                                model.last_valid_us
                            );
                        }
                        Drive::BackOff => {
                            prop_assert!(
                                model.config.is_some() && model.within_watchdog(now_us),
                                "backing off outside a configured, supervised session"
                            );
                        }
                        Drive::Brake | Drive::Off => {}
                    }
                    if drive == Drive::Off {
                        prop_assert_eq!(duty, 0.0);
                    }
                    let force_n = fw.board().inner.true_force_n();
                    let limit_n = model.limit_n.unwrap_or(hard_max_n);
                    // Above the limit only by what a stop the device had no say in still adds
                    // (with 10 mN for the brake's own settling, half the sensor's noise).
                    let slack_n = if model.allowance_n > limit_n {
                        0.01
                    } else {
                        1e-3
                    };
                    prop_assert!(
                        force_n <= limit_n.max(model.allowance_n) + slack_n,
                        "{} N above the limit {} N (allowance {} N, object {:?})",
                        force_n,
                        limit_n,
                        model.allowance_n,
                        object
                    );
                    prop_assert!(force_n <= hard_max_n.max(model.allowance_n) + 1e-3);
                    // The allowance lasts until the stop it covers is over: even a coast from
                    // here (no brake at all) would stay under the limit.
                    if coasted_force_n(&object, &fw.board().inner) <= limit_n {
                        model.allowance_n = 0.0;
                    }
                }
                fw.board_mut().glitch = None;
                for m in drain(&mut fw, &mut decoder) {
                    if let DeviceMessage::Telemetry(t) = m {
                        prop_assert_eq!(t.wrong_session, model.wrong_session);
                    }
                }
                continue;
            }
        };
        for &b in &bytes {
            fw.receive(b);
        }
        // The device's answer to a Hello names the session it opened.
        for m in drain(&mut fw, &mut decoder) {
            if let DeviceMessage::Hello {
                accepted,
                nonce,
                session,
                ..
            } = m
            {
                prop_assert_eq!(nonce, expected_nonce);
                prop_assert!(session != 0);
                // The nonce of the Hello that opened the session in force keeps it; any
                // other opens a new one.
                if Some(nonce) == model.hello_nonce {
                    prop_assert_eq!(Some(&session), model.sessions.last());
                } else {
                    prop_assert!(Some(&session) != model.sessions.last());
                    model.sessions.push(session);
                    model.hello_nonce = Some(nonce);
                }
                model.version_ok = accepted;
                model.config = None;
                model.commanded = false;
                model.newest_seq = 0;
                let board = &fw.board().inner;
                model.stopping_from(board.true_force_n(), board.velocity_mm_s());
            }
        }
        prop_assert_eq!(fw.session(), model.session());
        prop_assert_eq!(fw.config().copied(), model.config);
        prop_assert_eq!(fw.wrong_session_commands(), model.wrong_session);
        sent.push(bytes);
    }
    Ok(())
}

/// The force where a finger that coasts from now on (no duty: the emulated motor's speed
/// decays with its time constant, step by step) comes to rest: the most that any stop from
/// here can reach, since every brake opposes the motion.
fn coasted_force_n(object: &EmulatedObject, board: &EmulatedBoard) -> f32 {
    let q = (-object.step_s / object.motor_time_constant_s).exp();
    let travel_mm = board.velocity_mm_s().max(0.0) * object.step_s * q / (1.0 - q);
    object.force_n(board.position_mm() + travel_mm)
}

/// A session's opening: a Hello and a valid host-mode configuration (so that most
/// sequences reach the states where the motor may run).
fn opening() -> Vec<Op> {
    vec![
        Op::Hello { good_version: true },
        Op::Send(
            SessionPick::Current,
            SeqPick::Next,
            Command::Configure(Config {
                watchdog_ms: 100,
                ..Config::default()
            }),
        ),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: cases(10_000),
        failure_persistence: None,
        ..ProptestConfig::default()
    })]

    /// The rules above, after every tick of every sequence.
    #[test]
    fn the_firmware_keeps_its_safety_rules_on_any_input_sequence(
        ops in prop::collection::vec(op(), 1..48),
        object in object(),
        opened in any::<bool>(),
    ) {
        let ops = if opened { opening().into_iter().chain(ops).collect() } else { ops };
        check(ops, object)?;
    }
}

fn configure(watchdog_ms: u16, max_force_n: f32, max_velocity_mm_s: f32) -> Op {
    Op::Send(
        SessionPick::Current,
        SeqPick::Next,
        Command::Configure(Config {
            mode: Mode::Host,
            watchdog_ms,
            max_force_n,
            max_velocity_mm_s,
            telemetry_every_ticks: 10,
        }),
    )
}

fn velocity(seq: SeqPick, velocity_mm_s: f32) -> Op {
    Op::Send(SessionPick::Current, seq, Command::Velocity(velocity_mm_s))
}

fn ticks(ticks: u16, glitch: Option<Glitch>, from: u16, glitched: u16) -> Op {
    Op::Ticks {
        ticks,
        glitch,
        from,
        glitched,
    }
}

fn noiseless(gap_mm: f32, stiffness: f32) -> EmulatedObject {
    EmulatedObject {
        gap_mm,
        stiffness,
        force_noise_n: 0.0,
        ..EmulatedObject::default()
    }
}

/// The force sensor reads NaN from just before contact on a stiff object (6.65 N/mm with
/// the fingertip), the finger closing at the 57 mm/s a 2.1 N limit allows: the device brakes
/// on the encoder, and the force stays under the limit. (It once coasted on: 2.1028 N.)
#[test]
fn a_nan_force_reading_while_closing_brakes_under_the_limit() {
    let mut ops = opening();
    ops.extend([
        configure(41, 2.100411, 89.50257),
        velocity(SeqPick::Next, 110.54629),
        ticks(68, Some(Glitch::ForceNan), 41, 27),
    ]);
    check(ops, noiseless(2.3505695, 39.672726)).unwrap();
}

/// At 16.4 N the limit is lowered to 0.5 N, and a Hello of another version ends the
/// session in the same breath, while the finger reverses (closing at 8.6 mm/s, its filtered
/// velocity still near zero): the stop brakes on the newest encoder difference and adds no
/// more than a stop from that speed. (It once took the finger for at rest and coasted 14 mN
/// past that.)
#[test]
fn a_stop_brakes_a_reversing_finger_its_filtered_velocity_calls_at_rest() {
    let mut ops = opening();
    ops.extend([
        configure(52, 20.0, 100.0),
        velocity(SeqPick::Next, 0.0),
        velocity(SeqPick::Next, 0.0),
        configure(201, 0.5, 10.0),
        velocity(SeqPick::Next, 100.0),
        ticks(50, None, 0, 1),
        ticks(2, None, 0, 1),
        velocity(SeqPick::Any(4), 143.71846),
        ticks(4, None, 0, 1),
        configure(1, 0.5, 10.0),
        Op::Hello {
            good_version: false,
        },
        Op::Hello {
            good_version: false,
        },
        ticks(11, None, 0, 1),
    ]);
    check(ops, noiseless(0.21287581, 28.825214)).unwrap();
}
