//! A `Combination` and a reference on the firmware core over the in-memory emulated link
//! (simulated time, reproducible): each mode tracks the reference it is given, and the
//! image's combination is checked where the device runs its parts.

use adaptigrip_controllers::{PiSettings, StiffnessScaledPi};
use adaptigrip_core::{Sine, Step};
use adaptigrip_deploy::{run_on_gripper, DeployError};
use adaptigrip_estimators::{Lsm, LsmSettings};
use adaptigrip_hw_stm32::designed::{build, DesignedController, DesignedEstimator};
use adaptigrip_hw_stm32::emulation::{EmulatedBoard, EmulatedObject};
use adaptigrip_hw_stm32::firmware::{DeviceParts, Firmware, FirmwareSettings};
use adaptigrip_hw_stm32::link::EmulatedLink;
use adaptigrip_hw_stm32::protocol::{
    ControllerDesign, DesignParameter, EstimatorDesign, LagDesign, Mode, PartsDesign,
};
use adaptigrip_hw_stm32::runner::{RunError, RunSettings};
use adaptigrip_plants::{Conditions, ReferenceSpec};
use adaptigrip_sim::Combination;

/// The built-in image's core (every built-in part but the LSTM, which needs the network)
/// on an emulated board with the default object, booted as `lsm+pi`.
fn gripper() -> EmulatedLink<DesignedEstimator<'static>, DesignedController> {
    let parts = DeviceParts::designed(
        "lsm+pi",
        "pi",
        PartsDesign::paper_pi(EstimatorDesign::Lsm),
        |design, period_s| build(design, period_s, None),
        0.01,
    )
    .unwrap();
    EmulatedLink::new(Firmware::new(
        EmulatedBoard::new(EmulatedObject::default(), 7),
        FirmwareSettings::default(),
        parts,
    ))
}

const STEP: ReferenceSpec = ReferenceSpec::Step(Step {
    before_n: 1.0,
    after_n: 4.0,
    at_s: 3.0,
});

fn settings() -> RunSettings {
    RunSettings {
        duration_s: 8.0,
        ..RunSettings::default()
    }
}

#[test]
fn every_mode_tracks_the_reference_it_is_given() {
    let lsm_pi: Combination = "lsm+pi".parse().unwrap();
    for mode in [Mode::Host, Mode::Split, Mode::Onboard] {
        let report = run_on_gripper(
            gripper(),
            &lsm_pi,
            mode,
            &STEP,
            &Conditions::default(),
            &settings(),
        )
        .unwrap_or_else(|e| panic!("{mode:?}: {e}"));
        assert_eq!(report.mode, mode);
        let records = &report.trace.records;
        assert!(records.len() >= 790, "{mode:?}: {} records", records.len());
        for r in records {
            let expected = if r.time_s < 3.0 - 0.005 { 1.0 } else { 4.0 };
            if (r.time_s - 3.0).abs() > 0.015 {
                assert_eq!(r.target_force_n, expected, "{mode:?} at {} s", r.time_s);
            }
        }
        // Settled on the step's level within a few seconds of it.
        let last = records.last().unwrap();
        assert!((last.force_n - 4.0).abs() < 0.3, "{mode:?}: {last:?}");
    }
}

#[test]
fn a_users_own_combination_runs_in_host_mode_and_is_refused_onboard() {
    let mine = Combination::new("my-lsm+pi", |c| {
        Ok((
            Lsm::new(LsmSettings::default())?,
            StiffnessScaledPi::new(PiSettings::for_period(c.period_s))?,
        ))
    });
    let report = run_on_gripper(
        gripper(),
        &mine,
        Mode::Host,
        &STEP,
        &Conditions::default(),
        &settings(),
    )
    .unwrap();
    assert_eq!(report.combo, "my-lsm+pi");
    assert!(report.metrics.is_some());
    // Onboard, the device runs its image's own combination, which is not this one.
    let err = run_on_gripper(
        gripper(),
        &mine,
        Mode::Onboard,
        &STEP,
        &Conditions::default(),
        &settings(),
    )
    .unwrap_err();
    assert!(
        matches!(err, DeployError::Run(RunError::WrongImage { .. })),
        "{err}"
    );
}

#[test]
fn a_reference_the_device_cannot_compute_is_refused_before_the_gripper_is_touched() {
    let sine = ReferenceSpec::Sine(Sine {
        mean_n: 3.0,
        amplitude_n: 1.0,
        period_s: 4.0,
    });
    let lsm_pi: Combination = "lsm+pi".parse().unwrap();
    for mode in [Mode::Host, Mode::Split, Mode::Onboard] {
        let err = run_on_gripper(
            gripper(),
            &lsm_pi,
            mode,
            &sine,
            &Conditions::default(),
            &settings(),
        )
        .unwrap_err();
        assert!(
            matches!(err, DeployError::UnsupportedReference { kind: "sine" }),
            "{err}"
        );
    }
}

/// What a run on the gripper cannot honour is refused before any link is touched (the
/// gripper here would have moved): a duration of fewer than 10 periods, a plan above the
/// force limit; and a bench in the loop refuses a scenario period that is not the
/// firmware's, which it used to ignore and report.
#[test]
fn what_the_gripper_cannot_honour_is_refused_before_it_moves() {
    let lsm_pi: Combination = "lsm+pi".parse().unwrap();
    let reference = ReferenceSpec::default();
    let cases = [
        (
            RunSettings {
                duration_s: 0.05,
                ..RunSettings::default()
            },
            "a run needs at least 10",
        ),
        (
            {
                let mut s = RunSettings::default();
                s.config.max_force_n = 5.0;
                s
            },
            "the plan's highest target, 6 N, is not below the force limit",
        ),
    ];
    for (settings, needle) in cases {
        let mut device = gripper();
        let error = run_on_gripper(
            &mut device,
            &lsm_pi,
            Mode::Host,
            &reference,
            &Conditions::default(),
            &settings,
        )
        .unwrap_err();
        assert!(matches!(error, DeployError::Invalid(_)), "{error}");
        assert!(error.to_string().contains(needle), "{error}");
        assert_eq!(device.now_us(), 0, "the link was used: {error}");
    }
    let mut scenario = adaptigrip_plants::Scenario {
        objects: adaptigrip_plants::library::paper_objects()[..1].to_vec(),
        ..adaptigrip_plants::Scenario::default()
    };
    scenario.conditions.period_s = 0.05;
    let images = [(
        "lsm+pi".to_string(),
        std::path::PathBuf::from("/nonexistent.elf"),
    )];
    let error = adaptigrip_deploy::hil::bench_hil(
        &scenario,
        &images,
        &adaptigrip_deploy::hil::HilBenchSettings {
            seeds: 1,
            jobs: 1,
            mode: adaptigrip_hw_stm32::protocol::Mode::Onboard,
            combination: &|name| {
                name.parse()
                    .map_err(|e: adaptigrip_sim::CombinationError| e.to_string())
            },
        },
        &|_, _, _| {},
    )
    .unwrap_err()
    .to_string();
    assert!(
        error.contains("`period_s` = 0.05 s: the firmware's control period is 0.01 s"),
        "{error}"
    );
}

/// A designed combination goes to the device as its parameters: onboard, the device builds
/// the Kalman filter told the rig's noise, aligned to the named lag, and the PI designed for
/// it; its handshake and its record name that design, which is the host's own for the
/// conditions. In split mode the host estimates and the device runs the designed PI.
#[test]
fn a_designed_combination_runs_onboard_by_parameter_and_its_record_names_it() {
    let conditions = Conditions {
        force_noise_n: 0.03,
        ..Conditions::default()
    };
    let combo: Combination = "kalman@lag:15:20+pi:lag:15:20".parse().unwrap();
    let expected =
        adaptigrip_deploy::device_design(combo.spec().unwrap(), &conditions, Mode::Onboard)
            .unwrap();
    assert_eq!(
        expected.estimator,
        EstimatorDesign::Kalman {
            force_noise_n: 0.03
        }
    );
    assert_eq!(
        expected.aligned,
        Some(LagDesign {
            force_delay_s: 0.015,
            force_bandwidth_hz: 20.0
        })
    );
    let ControllerDesign::Pi {
        p,
        feedforward_lead_s,
        ..
    } = expected.controller
    else {
        panic!("not a PI: {expected:?}")
    };
    assert!(p < 1.0 && feedforward_lead_s.is_some(), "{expected:?}");
    let report = run_on_gripper(
        gripper(),
        &combo,
        Mode::Onboard,
        &STEP,
        &conditions,
        &settings(),
    )
    .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(report.combo, "kalman@lag:15:20+pi:lag:15:20");
    assert_eq!(report.device.design, Some(expected));
    assert_eq!(report.device_record.unwrap().design, Some(expected));
    assert!(report.metrics.is_some(), "{:?}", report.failures);
    // Split mode: the host's estimate, the device's PI (with gains and no feed-forward:
    // split mode sends no preview).
    let split: Combination = "kalman@lag:15:20+pi:0.6:0.1".parse().unwrap();
    let report = run_on_gripper(
        gripper(),
        &split,
        Mode::Split,
        &STEP,
        &conditions,
        &settings(),
    )
    .unwrap_or_else(|e| panic!("{e}"));
    let design = report.device.design.unwrap();
    assert_eq!(design.estimator, EstimatorDesign::Host);
    assert_eq!(design.to_string(), "host+pi:0.6:0.1");
}

/// A design value outside the device's range is refused by the device, naming it, before
/// anything moves; so is a part the device does not carry, by the host.
#[test]
fn a_design_out_of_the_devices_range_is_refused_naming_the_value() {
    // 1e-5 N/mm is within the host's fixed:K range but not the device's.
    let soft: Combination = "fixed:1e-5+pi".parse().unwrap();
    let err = run_on_gripper(
        gripper(),
        &soft,
        Mode::Onboard,
        &STEP,
        &Conditions::default(),
        &settings(),
    )
    .unwrap_err();
    let DeployError::Run(RunError::Connect(
        adaptigrip_hw_stm32::host::GripperError::DesignRefused(problem),
    )) = &err
    else {
        panic!("{err}");
    };
    assert_eq!(problem.parameter, DesignParameter::FixedStiffness);
    assert!(
        err.to_string().contains(
            "fixed:K stiffness (N/mm) = 0.00001 is outside the device's range [0.001, 1000]"
        ),
        "{err}"
    );
    let mifren: Combination = "lsm+mifren".parse().unwrap();
    let err = run_on_gripper(
        gripper(),
        &mifren,
        Mode::Onboard,
        &STEP,
        &Conditions::default(),
        &settings(),
    )
    .unwrap_err();
    assert!(matches!(err, DeployError::NotOnDevice { .. }), "{err}");
    assert!(
        err.to_string().contains("MiFREN runs in host mode"),
        "{err}"
    );
}
