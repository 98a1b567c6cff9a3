//! Onboard mode's rules as properties over random sequences of inputs: plans of any length
//! (steps and trapezoids, some out of range), host silences of any length, reconnections
//! (`Hello` with new nonces) in the middle of a run, record requests, stops, configurations
//! during a run, garbage bytes and non-finite sensor readings, on stiff and soft objects.
//!
//! After every 1 kHz tick, the firmware must keep them:
//!
//! - the motor is driven by a command only during the device's own run, or for a host
//!   command within the watchdog time (host silence never ends a run: no run ends on the
//!   watchdog);
//! - a non-finite force reading gets no duty but a brake's on a finger the encoder sees
//!   closing, and ends a run in progress (its record says `SensorInvalid`);
//! - the force never passes the configured limit, a NaN force reading included;
//! - a run never tracks more steps than its plan, and it ends only as its record says;
//! - the record holds at most its capacity, evenly decimated (a power-of-two stride, entry i
//!   the step i x stride), and each recorded step the host downloads is the step its
//!   telemetry carried live.

use adaptigrip_controllers::{PiSettings, StiffnessScaledPi};
use adaptigrip_estimators::{Lsm, LsmSettings};
use adaptigrip_hw_stm32::emulation::{EmulatedBoard, EmulatedObject};
use adaptigrip_hw_stm32::firmware::{
    Board, DeviceParts, Drive, Firmware, FirmwareSettings, SensorReading,
};
use adaptigrip_hw_stm32::frame::{encode, FrameDecoder, MAX_FRAME};
use adaptigrip_hw_stm32::protocol::{
    Config, DeviceMessage, FaultKind, HostMessage, Mode, OnboardPlan, OnboardReference, Phase,
    RunEnd, StepEntry, Telemetry, PROTOCOL_VERSION,
};
use proptest::prelude::*;

mod common;
use common::{cases, drain};
use std::collections::BTreeMap;

/// The emulated gripper, whose readings can be made non-finite.
struct GlitchyBoard {
    inner: EmulatedBoard,
    nan: bool,
}

impl Board for GlitchyBoard {
    fn read_sensors(&mut self) -> SensorReading {
        let mut r = self.inner.read_sensors();
        if self.nan {
            r.force_n = f32::NAN;
        }
        r
    }
    fn set_motor_duty(&mut self, duty: f32) {
        self.inner.set_motor_duty(duty)
    }
}

/// A small record (64 steps), so that random runs fill and decimate it.
type Fw = Firmware<GlitchyBoard, Lsm, StiffnessScaledPi, 64>;

#[derive(Clone, Debug)]
enum Op {
    /// A `Start` of this plan with the next sequence number.
    Start(OnboardPlan),
    /// A reconnecting host's `Hello` (a new nonce); `configure` sends an onboard
    /// configuration after it (refused while a run goes on).
    Reconnect {
        configure: bool,
    },
    Summary,
    Steps {
        from_step: u32,
        count: u32,
    },
    Stop,
    /// A host's opening command (`Open`), which needs the host alive.
    Open(f32),
    Garbage(Vec<u8>),
    /// `ticks` ms of device time, the `nan` of them from the `from`-th on with a NaN force.
    Ticks {
        ticks: u16,
        from: u16,
        nan: u16,
    },
}

fn plan() -> impl Strategy<Value = OnboardPlan> {
    let reference = prop_oneof![
        (0.0f32..8.0, 0.0f32..8.0, 0.0f32..1.0).prop_map(|(before_n, after_n, at_s)| {
            OnboardReference::Step {
                before_n,
                after_n,
                at_s,
            }
        }),
        (0.5f32..2.0, 2.0f32..8.0, 0.0f32..0.5).prop_map(|(low_n, high_n, ramp_s)| {
            OnboardReference::Trapezoid {
                low_n,
                high_n,
                rise_s: ramp_s,
                hold_high_s: 0.2,
                fall_s: ramp_s,
                hold_low_s: 0.2,
            }
        }),
    ];
    (
        reference,
        prop_oneof![8 => 0.5f32..20.0, 1 => Just(500.0f32)],
        prop_oneof![8 => 0.2f32..1.0, 1 => Just(f32::NAN)],
        0.05f32..3.0,
        prop_oneof![8 => 0.05f32..2.0, 1 => Just(0.0f32)],
    )
        .prop_map(
            |(
                reference,
                approach_velocity_mm_s,
                contact_force_n,
                approach_timeout_s,
                duration_s,
            )| {
                OnboardPlan {
                    reference,
                    approach_velocity_mm_s,
                    contact_force_n,
                    approach_timeout_s,
                    duration_s,
                }
            },
        )
}

fn op() -> impl Strategy<Value = Op> {
    prop_oneof![
        3 => plan().prop_map(Op::Start),
        2 => any::<bool>().prop_map(|configure| Op::Reconnect { configure }),
        1 => Just(Op::Summary),
        3 => (0u32..300, 1u32..400).prop_map(|(from_step, count)| Op::Steps { from_step, count }),
        1 => Just(Op::Stop),
        1 => (0.5f32..20.0).prop_map(Op::Open),
        1 => prop::collection::vec(any::<u8>(), 1..30).prop_map(Op::Garbage),
        12 => (1u16..400, 0u16..400, prop_oneof![6 => Just(0u16), 1 => 1u16..5])
            .prop_map(|(ticks, from, nan)| Op::Ticks { ticks, from, nan }),
    ]
}

fn object() -> impl Strategy<Value = EmulatedObject> {
    (
        0.0f32..2.0,
        prop_oneof![2 => 0.05f32..5.0, 1 => 5.0f32..60.0],
        any::<bool>(),
    )
        .prop_map(|(gap_mm, stiffness, hertz)| EmulatedObject {
            gap_mm,
            stiffness,
            hertz,
            force_noise_n: 0.005,
            ..EmulatedObject::default()
        })
}

/// Sends the message `m` makes of the session in force.
fn send(fw: &mut Fw, m: impl FnOnce(u32) -> HostMessage) {
    let m = m(fw.session());
    let mut buf = [0u8; MAX_FRAME];
    let n = encode(&m, &mut buf).unwrap();
    for &b in &buf[..n] {
        fw.receive(b);
    }
}

fn onboard_config(max_force_n: f32) -> Config {
    Config {
        mode: Mode::Onboard,
        watchdog_ms: 50,
        max_force_n,
        ..Config::default()
    }
}

/// What the host has seen: the telemetry of every tracking step of each run, and the steps
/// downloaded, to compare.
#[derive(Default)]
struct Seen {
    live: BTreeMap<(u32, u32), Telemetry>,
    downloaded: BTreeMap<(u32, u32), StepEntry>,
}

fn check(ops: Vec<Op>, object: EmulatedObject, max_force_n: f32) -> Result<(), TestCaseError> {
    let parts = DeviceParts {
        design: None,
        designer: None,
        name: "lsm+pi",
        controller_name: "pi",
        estimator: Lsm::new(LsmSettings::default()).unwrap(),
        controller: StiffnessScaledPi::new(PiSettings::for_period(0.01)).unwrap(),
    };
    let board = GlitchyBoard {
        inner: EmulatedBoard::new(object, 11),
        nan: false,
    };
    let mut fw: Fw = Firmware::with_record_capacity(board, FirmwareSettings::default(), parts);
    let mut decoder = FrameDecoder::<DeviceMessage>::new();
    let mut nonce = 1u32;
    send(&mut fw, |_| HostMessage::Hello {
        version: PROTOCOL_VERSION,
        nonce,
    });
    let config = onboard_config(max_force_n);
    send(&mut fw, |session| HostMessage::Configure {
        session,
        config,
        design: None,
    });
    prop_assert_eq!(fw.config().copied(), Some(config));
    let mut seq = 0u32;
    let mut now_us = 0u64;
    // The newest host command that drives the motor (an `Open`), while it is in force.
    let mut host_command_us: Option<u64> = None;
    let mut seen = Seen::default();
    let mut run = fw.record_summary().run;
    // Whether the session in force sent the configuration (one opened during a run has
    // not, until it configures after the run).
    let mut session_configured = true;
    for op in ops {
        match op {
            Op::Start(plan) => {
                seq += 1;
                let before = fw.record_summary();
                let active = matches!(fw.phase(), Phase::Approach | Phase::Tracking);
                send(&mut fw, |session| HostMessage::Start { session, seq, plan });
                let accepted = session_configured && !active && plan.problem(&config).is_none();
                let after = fw.record_summary();
                prop_assert_eq!(after.run != before.run, accepted, "plan {:?}", plan);
                if accepted {
                    prop_assert_eq!(after.end, RunEnd::Running);
                    host_command_us = None;
                } else if active {
                    // A refused command stops the run, as every refusal does.
                    prop_assert_eq!(fw.phase(), Phase::Done);
                    prop_assert!(matches!(after.end, RunEnd::Fault(_)), "{:?}", after.end);
                }
                run = after.run;
            }
            Op::Reconnect { configure } => {
                let active = matches!(fw.phase(), Phase::Approach | Phase::Tracking);
                nonce += 1;
                send(&mut fw, |_| HostMessage::Hello {
                    version: PROTOCOL_VERSION,
                    nonce,
                });
                seq = 0;
                host_command_us = None;
                session_configured = false;
                // A Hello keeps the device's run and its configuration.
                prop_assert_eq!(
                    matches!(fw.phase(), Phase::Approach | Phase::Tracking),
                    active
                );
                prop_assert_eq!(fw.config().is_some(), active);
                if configure || !active {
                    send(&mut fw, |session| HostMessage::Configure {
                        session,
                        config,
                        design: None,
                    });
                    if active {
                        prop_assert_eq!(
                            fw.record_summary().end,
                            RunEnd::Fault(FaultKind::BadConfig)
                        );
                    } else {
                        session_configured = true;
                    }
                }
            }
            Op::Summary => send(&mut fw, |_| HostMessage::RecordSummary { nonce: 1 }),
            Op::Steps { from_step, count } => {
                send(&mut fw, |_| HostMessage::RecordSteps { from_step, count })
            }
            Op::Stop => {
                let active = matches!(fw.phase(), Phase::Approach | Phase::Tracking);
                send(&mut fw, |session| HostMessage::Stop { session });
                host_command_us = None;
                if active {
                    prop_assert_eq!(fw.phase(), Phase::Done);
                }
            }
            Op::Open(v) => {
                seq += 1;
                send(&mut fw, |session| HostMessage::Open {
                    session,
                    seq,
                    velocity_mm_s: v,
                });
                host_command_us = session_configured.then_some(now_us);
            }
            Op::Garbage(mut bytes) => {
                bytes.push(0);
                for b in bytes {
                    fw.receive(b);
                }
            }
            Op::Ticks { ticks, from, nan } => {
                for i in 0..ticks {
                    now_us += 1000;
                    let glitch = nan > 0 && (from..from.saturating_add(nan)).contains(&i);
                    fw.board_mut().nan = glitch;
                    let active = matches!(fw.phase(), Phase::Approach | Phase::Tracking);
                    fw.tick(now_us);
                    let summary = fw.record_summary();
                    let duty = fw.board().inner.duty();
                    if glitch {
                        // At most a brake on the encoder, which never closes.
                        prop_assert!(
                            matches!(fw.drive(), Drive::Off | Drive::Brake) && duty <= 0.0,
                            "{:?} with duty {} on a NaN reading",
                            fw.drive(),
                            duty
                        );
                        host_command_us = None;
                        if active {
                            prop_assert_eq!(fw.phase(), Phase::Done);
                            prop_assert_eq!(summary.end, RunEnd::SensorInvalid);
                        }
                    }
                    let running = matches!(fw.phase(), Phase::Approach | Phase::Tracking);
                    let host_alive = host_command_us.is_some_and(|t| {
                        now_us.saturating_sub(t) <= config.watchdog_ms as u64 * 1000
                    });
                    if !host_alive {
                        host_command_us = None;
                    }
                    if fw.drive() == Drive::Command {
                        prop_assert!(
                            running || host_alive,
                            "driven with no run and no live host command"
                        );
                    }
                    prop_assert!(
                        summary.end != RunEnd::Fault(FaultKind::Watchdog),
                        "host silence ended an onboard run"
                    );
                    prop_assert!(summary.steps <= summary.planned_steps);
                    prop_assert!(summary.entries <= summary.capacity);
                    prop_assert!(summary.stride.is_power_of_two());
                    prop_assert_eq!(summary.entries, summary.steps.div_ceil(summary.stride));
                    if running {
                        prop_assert_eq!(summary.end, RunEnd::Running);
                    } else if summary.run > 0 {
                        prop_assert!(summary.end != RunEnd::Running);
                    }
                    let force_n = fw.board().inner.true_force_n();
                    // A NaN force reading included: the device brakes on the encoder.
                    prop_assert!(
                        force_n <= max_force_n + 1e-3,
                        "{} N above the limit {} N",
                        force_n,
                        max_force_n
                    );
                }
                fw.board_mut().nan = false;
            }
        }
        for m in drain(&mut fw, &mut decoder) {
            match m {
                DeviceMessage::Telemetry(t) if t.phase == Phase::Tracking => {
                    seen.live.insert((run, t.control_step), t);
                }
                DeviceMessage::Step(s) => {
                    seen.downloaded.insert((s.run, s.step), s.entry);
                }
                _ => {}
            }
        }
    }
    // Every step downloaded is the one its telemetry carried.
    for (key, entry) in &seen.downloaded {
        if let Some(t) = seen.live.get(key) {
            prop_assert_eq!(
                (entry.force_n.to_bits(), entry.target_force_n.to_bits()),
                (t.force_n.to_bits(), t.target_force_n.to_bits()),
                "run {} step {}",
                key.0,
                key.1
            );
            prop_assert_eq!(
                entry.stiffness_n_per_mm.to_bits(),
                t.stiffness_n_per_mm.to_bits()
            );
            prop_assert_eq!(
                entry.velocity_command_mm_s.to_bits(),
                t.velocity_command_mm_s.to_bits()
            );
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: cases(2_000),
        failure_persistence: None,
        ..ProptestConfig::default()
    })]

    /// The rules above, after every tick of every sequence.
    #[test]
    fn onboard_runs_keep_their_rules_on_any_input_sequence(
        ops in prop::collection::vec(op(), 1..40),
        object in object(),
        max_force_n in prop_oneof![Just(15.0f32), 2.0f32..15.0],
    ) {
        check(ops, object, max_force_n)?;
    }
}
