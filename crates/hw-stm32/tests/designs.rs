//! The designable image's rule as a property over random designs (values in and out of the
//! device's ranges, NaN and infinities, every estimator, the PI and the MPC with and
//! without compensation, the host's estimate in every mode), each sent with a `Configure`
//! to a configured device:
//!
//! - a design whose every value is in range ([`PartsDesign::problem`] is `None`) and whose
//!   parts the image carries is taken as a whole: `Configured` echoes it, and the device's
//!   preview is its controller's;
//! - any other is refused: `DesignRefused` names the first value outside its range (or the
//!   estimator the image lacks), a `BadConfig` fault follows, and the configuration and
//!   the design in force stay as they were; the motor is not driven.

use adaptigrip_hw_stm32::designed::{build, DesignedController, DesignedEstimator};
use adaptigrip_hw_stm32::emulation::{EmulatedBoard, EmulatedObject};
use adaptigrip_hw_stm32::firmware::{DeviceParts, Firmware, FirmwareSettings};
use adaptigrip_hw_stm32::frame::{encode, FrameDecoder, MAX_FRAME};
use adaptigrip_hw_stm32::protocol::{
    CompensationDesign, Config, ControllerDesign, DesignParameter, DeviceMessage, EstimatorDesign,
    FaultKind, HostMessage, LagDesign, Mode, PartsDesign, PROTOCOL_VERSION,
};
use proptest::prelude::*;

mod common;
use common::{cases, drain};

type Fw = Firmware<EmulatedBoard, DesignedEstimator<'static>, DesignedController>;

/// The built-in image's core without a network (so `lstm` is an estimator it lacks).
fn firmware() -> Fw {
    let parts = DeviceParts::designed(
        "lsm+pi",
        "pi",
        PartsDesign::paper_pi(EstimatorDesign::Lsm),
        |design, period_s| build(design, period_s, None),
        0.01,
    )
    .unwrap();
    Firmware::new(
        EmulatedBoard::new(EmulatedObject::default(), 3),
        FirmwareSettings::default(),
        parts,
    )
}

fn send(fw: &mut Fw, m: HostMessage) {
    let mut buf = [0u8; MAX_FRAME];
    let n = encode(&m, &mut buf).unwrap();
    buf[..n].iter().for_each(|&b| fw.receive(b));
}

/// A value that is in a range's middle, at its bounds, just past them, or not a number.
fn value((min, max): (f32, f32)) -> impl Strategy<Value = f32> {
    prop_oneof![
        4 => min..=max,
        1 => Just(min),
        1 => Just(max),
        1 => Just(min - 1e-3 - min.abs() * 0.01),
        1 => Just(max * 1.01 + 1e-3),
        1 => Just(f32::NAN),
        1 => Just(f32::INFINITY),
        1 => Just(f32::NEG_INFINITY),
    ]
}

fn design() -> impl Strategy<Value = PartsDesign> {
    let estimator = prop_oneof![
        Just(EstimatorDesign::Lsm),
        Just(EstimatorDesign::Lstm),
        Just(EstimatorDesign::Host),
        value(PartsDesign::FORCE_NOISE_N)
            .prop_map(|force_noise_n| EstimatorDesign::Kalman { force_noise_n }),
        value(PartsDesign::STIFFNESS_N_PER_MM)
            .prop_map(|stiffness_n_per_mm| EstimatorDesign::Fixed { stiffness_n_per_mm }),
    ];
    let aligned = proptest::option::of(
        (
            value(PartsDesign::ALIGNED_DELAY_S),
            value(PartsDesign::ALIGNED_BANDWIDTH_HZ),
        )
            .prop_map(|(force_delay_s, force_bandwidth_hz)| LagDesign {
                force_delay_s,
                force_bandwidth_hz,
            }),
    );
    let pi = (
        value(PartsDesign::PI_P),
        value(PartsDesign::PI_I),
        proptest::option::of(value(PartsDesign::FEEDFORWARD_LEAD_S)),
        value(PartsDesign::MAX_VELOCITY_MM_S),
    )
        .prop_map(
            |(p, i, feedforward_lead_s, max_velocity_mm_s)| ControllerDesign::Pi {
                p,
                i,
                feedforward_lead_s,
                max_velocity_mm_s,
            },
        );
    let compensation = proptest::option::of(
        (
            value(PartsDesign::ALIGNED_DELAY_S),
            value(PartsDesign::ALIGNED_BANDWIDTH_HZ),
            value(PartsDesign::COMPENSATED_LEAD_S),
        )
            .prop_map(
                |(force_delay_s, force_bandwidth_hz, lead_s)| CompensationDesign {
                    force_delay_s,
                    force_bandwidth_hz,
                    lead_s,
                },
            ),
    );
    let mpc = (
        prop_oneof![4 => 1..=20_u16, 1 => Just(0_u16), 1 => 21..=u16::MAX],
        (
            value(PartsDesign::MPC_FORCE_WEIGHT),
            value(PartsDesign::MPC_VELOCITY_WEIGHT),
            value(PartsDesign::MPC_VELOCITY_WEIGHT),
        ),
        (
            value(PartsDesign::MAX_VELOCITY_MM_S),
            value(PartsDesign::MPC_MAX_VELOCITY_CHANGE_MM_S),
            value(PartsDesign::MPC_MAX_FORCE_N),
        ),
        compensation,
    )
        .prop_map(
            |(horizon_steps, (w_f, w_v, w_dv), (v_max, dv_max, f_max), compensation)| {
                ControllerDesign::Mpc {
                    horizon_steps,
                    force_weight_per_n2: w_f,
                    velocity_weight_s2_per_mm2: w_v,
                    velocity_change_weight_s2_per_mm2: w_dv,
                    max_velocity_mm_s: v_max,
                    max_velocity_change_mm_s: dv_max,
                    max_force_n: f_max,
                    compensation,
                }
            },
        );
    let controller = prop_oneof![pi, mpc];
    (estimator, aligned, controller).prop_map(|(estimator, aligned, controller)| PartsDesign {
        estimator,
        aligned,
        controller,
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(cases(10_000)))]

    #[test]
    fn a_design_is_taken_whole_or_refused_naming_its_value(
        design in design(),
        mode in prop_oneof![Just(Mode::Host), Just(Mode::Split), Just(Mode::Onboard)],
    ) {
        let mut fw = firmware();
        let mut decoder = FrameDecoder::new();
        send(&mut fw, HostMessage::Hello { version: PROTOCOL_VERSION, nonce: 1 });
        let before = Config { mode: Mode::Host, ..Config::default() };
        let session = fw.session();
        send(&mut fw, HostMessage::Configure { session, config: before, design: None });
        drain(&mut fw, &mut decoder);
        prop_assert_eq!(fw.config().copied(), Some(before));
        let config = Config { mode, ..Config::default() };
        send(&mut fw, HostMessage::Configure { session, config, design: Some(design) });
        for t in 1..=20u64 {
            fw.tick(t * 1000);
        }
        let replies = drain(&mut fw, &mut decoder);
        let lacks = match design.estimator {
            EstimatorDesign::Lstm => true,
            EstimatorDesign::Host => mode != Mode::Split,
            _ => false,
        };
        // Split mode sends only the newest target: a feed-forward cannot run there.
        let split_preview = mode == Mode::Split && design.previews();
        let configured = replies.iter().find_map(|m| match m {
            DeviceMessage::Configured { config, design } => Some((*config, *design)),
            _ => None,
        });
        let refused = replies.iter().find_map(|m| match m {
            DeviceMessage::DesignRefused(problem) => Some(*problem),
            _ => None,
        });
        let bad_config = replies.iter().any(|m| matches!(
            m,
            DeviceMessage::Fault { kind: FaultKind::BadConfig, .. }
        ));
        match design.problem() {
            None if !lacks && !split_preview => {
                prop_assert_eq!(configured, Some((config, Some(design))), "{:?}", replies);
                prop_assert_eq!(fw.config().copied(), Some(config));
                prop_assert_eq!(fw.design(), Some(design));
                prop_assert!(refused.is_none() && !bad_config, "{:?}", replies);
            }
            problem => {
                prop_assert!(configured.is_none(), "{:?}", replies);
                prop_assert!(bad_config, "{:?}", replies);
                match (problem, refused) {
                    (Some(expected), Some(got)) => {
                        prop_assert_eq!(got.parameter, expected.parameter);
                        prop_assert!(got.value.to_bits() == expected.value.to_bits());
                    }
                    (None, Some(got)) => {
                        prop_assert!(lacks, "{:?}", got);
                        prop_assert_eq!(got.parameter, DesignParameter::Estimator);
                    }
                    // The design is fine; the mode is what cannot run it.
                    (None, None) => prop_assert!(split_preview),
                    (Some(expected), None) => prop_assert!(false, "{:?} not named: {:?}", expected, replies),
                }
                // Refused as a whole: the configuration in force stays, nothing moves.
                prop_assert_eq!(fw.config().copied(), Some(before));
                prop_assert_eq!(fw.design(), Some(PartsDesign::paper_pi(EstimatorDesign::Lsm)));
                prop_assert_eq!(fw.board().duty(), 0.0);
            }
        }
    }
}
