//! A `Combination` and a reference on the firmware core over the in-memory emulated link
//! (simulated time, reproducible): each mode tracks the reference it is given, and the
//! image's combination is checked where the device runs its parts.

use adaptigrip_controllers::{PiSettings, StiffnessScaledPi};
use adaptigrip_core::{Sine, Step};
use adaptigrip_deploy::{run_on_gripper, DeployError};
use adaptigrip_estimators::{Lsm, LsmSettings};
use adaptigrip_hw_stm32::emulation::{EmulatedBoard, EmulatedObject};
use adaptigrip_hw_stm32::firmware::{DeviceParts, Firmware, FirmwareSettings};
use adaptigrip_hw_stm32::link::EmulatedLink;
use adaptigrip_hw_stm32::protocol::Mode;
use adaptigrip_hw_stm32::runner::{RunError, RunSettings};
use adaptigrip_plants::ReferenceSpec;
use adaptigrip_sim::Combination;

/// The `lsm+pi` image on an emulated board with the default object.
fn gripper() -> EmulatedLink<Lsm, StiffnessScaledPi> {
    let parts = DeviceParts {
        name: "lsm+pi",
        controller_name: "pi",
        estimator: Lsm::new(LsmSettings::default()).unwrap(),
        controller: StiffnessScaledPi::new(PiSettings::for_period(0.01)).unwrap(),
    };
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
        let report = run_on_gripper(gripper(), &lsm_pi, mode, &STEP, &settings())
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
    let report = run_on_gripper(gripper(), &mine, Mode::Host, &STEP, &settings()).unwrap();
    assert_eq!(report.combo, "my-lsm+pi");
    assert!(report.metrics.is_some());
    // Onboard, the device runs its image's own combination, which is not this one.
    let err = run_on_gripper(gripper(), &mine, Mode::Onboard, &STEP, &settings()).unwrap_err();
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
        let err = run_on_gripper(gripper(), &lsm_pi, mode, &sine, &settings()).unwrap_err();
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
        let error =
            run_on_gripper(&mut device, &lsm_pi, Mode::Host, &reference, &settings).unwrap_err();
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
    let error = adaptigrip_deploy::hil::bench_hil(&scenario, &images, 1, &|_, _, _| {})
        .unwrap_err()
        .to_string();
    assert!(
        error.contains("`period_s` = 0.05 s: the firmware's control period is 0.01 s"),
        "{error}"
    );
}
