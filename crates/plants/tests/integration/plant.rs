//! The simulated plant: fingertip, actuator, sensor, ground truth.

use adaptigrip_core::{Plant, PlantError};
use adaptigrip_plants::{
    ActuatorSettings, GeneralizedObject, GeneratorSettings, LinearObject, SensorSettings,
    SimulatedPlant, SimulationSettings, ZeroForceDrift,
};
use approx::assert_relative_eq;

use crate::{relative, ProbeOnly};

fn linear(k: f64) -> Box<LinearObject> {
    Box::new(LinearObject::new(k).unwrap())
}

fn ideal_with_fingertip(k_m: f64) -> SimulationSettings {
    SimulationSettings {
        fingertip_n_per_mm: Some(k_m),
        ..SimulationSettings::ideal(0.01)
    }
}

#[test]
fn plant_is_send() {
    fn assert_send<T: Send>() {}
    assert_send::<SimulatedPlant>();
}

#[test]
fn linear_object_in_series_with_fingertip() {
    let (k, k_m) = (2.0, 8.0);
    let k_eq = 1.0 / (1.0 / k + 1.0 / k_m);
    let mut plant = SimulatedPlant::new(linear(k), ideal_with_fingertip(k_m)).unwrap();
    assert_relative_eq!(plant.true_stiffness_n_per_mm(), k_eq, max_relative = 1e-12);
    for _ in 0..10 {
        plant.actuate(10.0).unwrap(); // 1 mm in total
    }
    assert_relative_eq!(plant.finger_position_mm(), 1.0, max_relative = 1e-12);
    assert_relative_eq!(plant.true_force_n(), k_eq * 1.0, max_relative = 1e-10);
    assert_relative_eq!(
        plant.object_compression_mm(),
        k_eq / k,
        max_relative = 1e-10
    );
    assert_relative_eq!(plant.true_stiffness_n_per_mm(), k_eq, max_relative = 1e-12);
    let sample = plant.read().unwrap();
    assert_eq!(
        sample.true_stiffness_n_per_mm,
        Some(plant.true_stiffness_n_per_mm())
    );
    assert_eq!(sample.force_n, plant.true_force_n());
    assert_eq!(sample.tangential_force_n, 0.0);
}

#[test]
fn probed_linear_stiffness_matches_series_formula() {
    let k_eq = 1.0 / (1.0 / 2.0 + 1.0 / 8.0);
    let object = Box::new(ProbeOnly(LinearObject::new(2.0).unwrap()));
    let mut plant = SimulatedPlant::new(object, ideal_with_fingertip(8.0)).unwrap();
    // Out of contact at t = 0: the stiffness just past the contact point.
    assert!(relative(plant.true_stiffness_n_per_mm(), k_eq) < 1e-6);
    for v in [20.0, 20.0, -5.0, 3.0] {
        plant.actuate(v).unwrap();
        assert!(relative(plant.true_stiffness_n_per_mm(), k_eq) < 1e-6);
    }
}

#[test]
fn out_of_contact_reports_contact_stiffness() {
    let settings = SimulationSettings {
        initial_gap_mm: 1.0,
        ..ideal_with_fingertip(8.0)
    };
    let k_eq = 1.0 / (1.0 / 2.0 + 1.0 / 8.0);
    for object in [
        linear(2.0) as Box<dyn adaptigrip_plants::ObjectModel>,
        Box::new(ProbeOnly(LinearObject::new(2.0).unwrap())),
    ] {
        let mut plant = SimulatedPlant::new(object, settings).unwrap();
        assert_eq!(plant.finger_position_mm(), -1.0);
        for _ in 0..5 {
            plant.actuate(10.0).unwrap(); // 0.5 mm: still 0.5 mm away
            assert_eq!(plant.true_force_n(), 0.0);
            assert!(relative(plant.true_stiffness_n_per_mm(), k_eq) < 1e-6);
        }
        for _ in 0..10 {
            plant.actuate(10.0).unwrap(); // 0.5 mm past contact
        }
        assert!(relative(plant.true_force_n(), k_eq * 0.5) < 1e-9);
    }
}

#[test]
fn object_that_never_pushes_back_reports_positive_stiffness() {
    struct Air;
    impl adaptigrip_plants::ObjectModel for Air {
        fn advance(&mut self, _: f64, _: f64, _: f64) -> f64 {
            0.0
        }
        fn boxed_clone(&self) -> Box<dyn adaptigrip_plants::ObjectModel> {
            Box::new(Air)
        }
        fn reset(&mut self) {}
    }
    let mut plant = SimulatedPlant::new(Box::new(Air), SimulationSettings::default()).unwrap();
    plant.actuate(10.0).unwrap();
    let k = plant.true_stiffness_n_per_mm();
    assert!(k.is_finite() && k > 0.0);
}

#[test]
fn ideal_actuator_integrates_exactly() {
    let mut plant = SimulatedPlant::new(linear(1.0), SimulationSettings::ideal(0.01)).unwrap();
    let mut expected = plant.finger_position_mm();
    for i in 0..200 {
        let v = ((i * 37) % 23) as f64 * 1.7 - 15.0;
        plant.actuate(v).unwrap();
        expected += v * 0.01;
        assert_eq!(plant.finger_position_mm(), expected);
        assert_eq!(plant.true_force_n(), expected.max(0.0));
    }
    assert_relative_eq!(plant.time_s(), 2.0, max_relative = 1e-15);
}

#[test]
fn lag_response_matches_closed_form() {
    let lag_s = 0.005;
    let settings = SimulationSettings {
        actuator: ActuatorSettings {
            lag_s,
            max_velocity_mm_s: f64::INFINITY,
            ..ActuatorSettings::default()
        },
        ..SimulationSettings::ideal(0.01)
    };
    let mut plant = SimulatedPlant::new(linear(1.0), settings).unwrap();
    let v = 10.0;
    for n in 1..=3 {
        plant.actuate(v).unwrap();
        let t = n as f64 * 0.01;
        let velocity = v * (1.0 - (-t / lag_s).exp());
        let position = v * (t - lag_s * (1.0 - (-t / lag_s).exp()));
        assert_relative_eq!(plant.velocity_mm_s(), velocity, max_relative = 1e-12);
        assert_relative_eq!(plant.finger_position_mm(), position, max_relative = 1e-12);
    }
    // After 1 period (2 lags) the velocity is 1 - e^-2 = 86.5 % of the command.
    assert!((plant.velocity_mm_s() / v - (1.0 - (-6.0f64).exp())).abs() < 1e-12);
}

#[test]
fn gain_error_scales_the_motion() {
    let settings = SimulationSettings {
        actuator: ActuatorSettings {
            gain_error: -0.1,
            ..ActuatorSettings::ideal()
        },
        ..SimulationSettings::ideal(0.01)
    };
    let mut plant = SimulatedPlant::new(linear(1.0), settings).unwrap();
    plant.actuate(10.0).unwrap();
    assert_relative_eq!(plant.finger_position_mm(), 0.09, max_relative = 1e-12);
}

#[test]
fn velocity_saturates() {
    let settings = SimulationSettings {
        actuator: ActuatorSettings {
            max_velocity_mm_s: 100.0,
            ..ActuatorSettings::ideal()
        },
        ..SimulationSettings::ideal(0.01)
    };
    let mut plant = SimulatedPlant::new(linear(1.0), settings).unwrap();
    plant.actuate(1000.0).unwrap();
    assert_relative_eq!(plant.finger_position_mm(), 1.0, max_relative = 1e-12);
    plant.actuate(-1e9).unwrap();
    assert!(plant.finger_position_mm().abs() < 1e-12);
    plant.actuate(50.0).unwrap();
    assert_relative_eq!(plant.finger_position_mm(), 0.5, max_relative = 1e-12);
    // With lag the saturated velocity is approached, never exceeded.
    let settings = SimulationSettings {
        actuator: ActuatorSettings::default(),
        ..SimulationSettings::ideal(0.01)
    };
    let mut plant = SimulatedPlant::new(linear(1.0), settings).unwrap();
    for _ in 0..20 {
        plant.actuate(500.0).unwrap();
        assert!(plant.velocity_mm_s() <= 100.0);
    }
    assert!(plant.velocity_mm_s() > 99.999);
}

#[test]
fn velocity_noise_is_seeded() {
    let settings = |seed| SimulationSettings {
        actuator: ActuatorSettings {
            velocity_noise_mm_s: 1.0,
            ..ActuatorSettings::ideal()
        },
        seed,
        ..SimulationSettings::ideal(0.01)
    };
    let run = |seed| {
        let mut plant = SimulatedPlant::new(linear(1.0), settings(seed)).unwrap();
        (0..50)
            .map(|_| {
                plant.actuate(5.0).unwrap();
                plant.finger_position_mm()
            })
            .collect::<Vec<_>>()
    };
    assert_eq!(run(3), run(3));
    assert_ne!(run(3), run(4));
    let last = *run(3).last().unwrap();
    assert!((last - 2.5).abs() > 1e-9 && (last - 2.5).abs() < 0.1);
}

#[test]
fn position_is_quantized() {
    let settings = SimulationSettings {
        sensor: SensorSettings {
            force_noise_n: 0.0,
            position_quantum_mm: 0.001,
            ..SensorSettings::ideal()
        },
        ..SimulationSettings::ideal(0.01)
    };
    let mut plant = SimulatedPlant::new(linear(1.0), settings).unwrap();
    plant.actuate(1.23456).unwrap(); // 0.0123456 mm
    assert_eq!(plant.read().unwrap().position_mm, 0.012);
    assert_eq!(plant.finger_position_mm(), 1.23456 * 0.01);
    plant.actuate(0.0004 / 0.01 - 1.23456).unwrap(); // to 0.0004 mm
    assert_eq!(plant.read().unwrap().position_mm, 0.0);
}

#[test]
fn force_noise_has_the_set_deviation() {
    let settings = SimulationSettings {
        sensor: SensorSettings {
            force_noise_n: 0.02,
            position_quantum_mm: 0.0,
            ..SensorSettings::ideal()
        },
        ..SimulationSettings::ideal(0.01)
    };
    let mut plant = SimulatedPlant::new(linear(1.0), settings).unwrap();
    plant.actuate(100.0).unwrap(); // F = 1 N
    let n = 4000;
    let errors: Vec<f64> = (0..n)
        .map(|_| plant.read().unwrap().force_n - plant.true_force_n())
        .collect();
    let mean = errors.iter().sum::<f64>() / n as f64;
    let sd = (errors.iter().map(|e| (e - mean).powi(2)).sum::<f64>() / n as f64).sqrt();
    assert!(mean.abs() < 0.002, "mean {mean}");
    assert!((sd - 0.02).abs() < 0.002, "sd {sd}");
    // Reading does not advance time.
    assert_eq!(plant.read().unwrap().time_s, 0.01);
}

#[test]
fn invalid_command_is_rejected_and_changes_nothing() {
    let mut plant = SimulatedPlant::new(linear(1.0), SimulationSettings::default()).unwrap();
    plant.actuate(10.0).unwrap();
    let before = (
        plant.time_s(),
        plant.finger_position_mm(),
        plant.true_force_n(),
    );
    for v in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        let err = plant.actuate(v).unwrap_err();
        assert!(matches!(err, PlantError::InvalidCommand { .. }));
    }
    let after = (
        plant.time_s(),
        plant.finger_position_mm(),
        plant.true_force_n(),
    );
    assert_eq!(before, after);
}

#[test]
fn plant_level_zero_force_drift_shifts_the_contact_point() {
    let settings = SimulationSettings {
        zero_force_drift: Some(ZeroForceDrift {
            amplitude_mm: 0.5,
            period_s: 4.0,
        }),
        ..SimulationSettings::ideal(0.01)
    };
    let mut plant = SimulatedPlant::new(linear(2.0), settings).unwrap();
    for _ in 0..100 {
        plant.actuate(1.0).unwrap(); // 1 mm at t = 1 s, where the drift is at its 0.5 mm peak
    }
    assert_relative_eq!(plant.true_force_n(), 2.0 * 0.5, max_relative = 1e-9);
}

#[test]
fn generalized_object_probed_stiffness_matches_analytic() {
    // The same trajectory on the analytic and on the probe-only object, with the fingertip.
    for seed in 0..8 {
        let object = GeneralizedObject::random(seed, &GeneratorSettings::default());
        let mut analytic =
            SimulatedPlant::new(Box::new(object.clone()), SimulationSettings::default()).unwrap();
        let mut probed =
            SimulatedPlant::new(Box::new(ProbeOnly(object)), SimulationSettings::default())
                .unwrap();
        for i in 0..300 {
            let v = if i < 200 { 3.0 } else { -1.0 };
            analytic.actuate(v).unwrap();
            probed.actuate(v).unwrap();
            assert_eq!(analytic.true_force_n(), probed.true_force_n());
            let (a, p) = (
                analytic.true_stiffness_n_per_mm(),
                probed.true_stiffness_n_per_mm(),
            );
            assert!(relative(p, a) < 1e-4, "seed {seed} step {i}: {p} vs {a}");
        }
    }
}

#[test]
fn generalized_object_force_follows_the_series_equation() {
    let object = GeneralizedObject::random(5, &GeneratorSettings::default());
    let mut plant =
        SimulatedPlant::new(Box::new(object.clone()), SimulationSettings::default()).unwrap();
    for _ in 0..150 {
        plant.actuate(4.0).unwrap();
        let t = plant.time_s();
        let f = plant.true_force_n();
        // x = x(t, F) + F / k_m, and F = force_at(t, x_o).
        let x = object.position_at(t, f) + f / 8.0;
        if f > 0.0 {
            assert!((x - plant.finger_position_mm()).abs() < 1e-9);
        }
        assert_eq!(f, object.force_at(t, plant.object_compression_mm()));
        let k = plant.true_stiffness_n_per_mm();
        assert!(k > 0.0 && k < 4.0 + 1e-12, "{k}"); // object <= 8 in series with 8
    }
}

#[test]
fn stop_and_reset() {
    let mut plant = SimulatedPlant::new(linear(1.0), SimulationSettings::default()).unwrap();
    for _ in 0..10 {
        plant.actuate(50.0).unwrap();
    }
    plant.stop().unwrap();
    let first = plant.read().unwrap();
    plant.reset();
    assert_eq!(plant.time_s(), 0.0);
    assert_eq!(plant.finger_position_mm(), 0.0);
    assert_eq!(plant.true_force_n(), 0.0);
    assert_eq!(plant.velocity_mm_s(), 0.0);
    assert!(first.force_n > 0.0);
}

/// An ideal plant on a 1 N/mm linear object with `sensor` and `actuator` changed.
fn rig_plant(sensor: SensorSettings, backlash_mm: f64, jitter_s: f64) -> SimulatedPlant {
    let settings = SimulationSettings {
        sensor,
        actuator: ActuatorSettings {
            backlash_mm,
            ..ActuatorSettings::ideal()
        },
        period_jitter_s: jitter_s,
        ..SimulationSettings::ideal(0.01)
    };
    SimulatedPlant::new(linear(1.0), settings).unwrap()
}

#[test]
fn the_force_reading_is_delayed() {
    // 1.5 periods of delay: after a ramp of 0.01 N per period, the reading is 0.015 N behind.
    let mut plant = rig_plant(
        SensorSettings {
            force_delay_s: 0.015,
            ..SensorSettings::ideal()
        },
        0.0,
        0.0,
    );
    for _ in 0..10 {
        plant.actuate(1.0).unwrap(); // 0.01 mm, 0.01 N per period
    }
    let read = plant.read().unwrap().force_n;
    assert!((plant.true_force_n() - 0.1).abs() < 1e-12);
    assert!((read - 0.085).abs() < 1e-12, "{read}");
}

#[test]
fn the_force_sensor_is_a_first_order_low_pass() {
    // A step of 1 N seen through a 10 Hz low-pass: 1 - e^{-t/tau} after t (tau = 15.9 ms),
    // from the period after the step (the step is linear over its own period).
    let mut plant = rig_plant(
        SensorSettings {
            force_bandwidth_hz: 10.0,
            ..SensorSettings::ideal()
        },
        0.0,
        0.0,
    );
    plant.actuate(100.0).unwrap(); // 1 mm: 1 N
    for _ in 0..4 {
        plant.actuate(0.0).unwrap();
    }
    let tau = 1.0 / (std::f64::consts::TAU * 10.0);
    let first = 1.0 - (tau / 0.01) * (1.0 - (-0.01 / tau).exp());
    let expected = 1.0 - (1.0 - first) * (-0.04 / tau).exp();
    let read = plant.read().unwrap().force_n;
    assert!((read - expected).abs() < 1e-12, "{read} vs {expected}");
    assert!(read < 1.0 && read > 0.9);
}

#[test]
fn the_bias_drifts_as_a_random_walk() {
    // 200 plants of 100 s each: the bias's spread is 0.01 N/sqrt(s) * 10 sqrt(s) = 0.1 N.
    let finals: Vec<f64> = (0..200)
        .map(|seed| {
            let settings = SimulationSettings {
                sensor: SensorSettings {
                    force_bias_drift_n_per_sqrt_s: 0.01,
                    ..SensorSettings::ideal()
                },
                seed,
                ..SimulationSettings::ideal(0.01)
            };
            let mut plant = SimulatedPlant::new(linear(1.0), settings).unwrap();
            for _ in 0..10_000 {
                plant.actuate(0.0).unwrap();
            }
            plant.read().unwrap().force_n - plant.true_force_n()
        })
        .collect();
    let rms = (finals.iter().map(|b| b * b).sum::<f64>() / finals.len() as f64).sqrt();
    assert!((rms - 0.1).abs() < 0.02, "{rms}");
}

#[test]
fn backlash_loses_motion_at_a_reversal_and_the_encoder_reads_the_motor() {
    let mut plant = rig_plant(SensorSettings::ideal(), 0.03, 0.0);
    plant.actuate(10.0).unwrap(); // close 0.1 mm: the finger follows at once
    assert!((plant.finger_position_mm() - 0.1).abs() < 1e-12);
    plant.actuate(-2.0).unwrap(); // open 0.02 mm: inside the play, the finger stays
    assert!((plant.finger_position_mm() - 0.1).abs() < 1e-12);
    let read = plant.read().unwrap().position_mm;
    assert!(
        (read - 0.08).abs() < 1e-12,
        "the encoder is on the motor: {read}"
    );
    plant.actuate(-2.0).unwrap(); // 0.02 mm more: 0.01 mm past the play
    assert!((plant.finger_position_mm() - 0.09).abs() < 1e-12);
    plant.actuate(1.0).unwrap(); // close 0.01 mm: inside the play again
    assert!((plant.finger_position_mm() - 0.09).abs() < 1e-12);
}

#[test]
fn period_jitter_changes_how_long_a_command_is_held() {
    let mut plant = rig_plant(SensorSettings::ideal(), 0.0, 0.002);
    let mut lengths = Vec::new();
    let mut last = 0.0;
    for _ in 0..2000 {
        plant.actuate(0.0).unwrap();
        lengths.push(plant.time_s() - last);
        last = plant.time_s();
    }
    let mean = lengths.iter().sum::<f64>() / lengths.len() as f64;
    let sd =
        (lengths.iter().map(|l| (l - mean).powi(2)).sum::<f64>() / lengths.len() as f64).sqrt();
    assert!((mean - 0.01).abs() < 2e-4, "{mean}");
    assert!((sd - 0.002).abs() < 3e-4, "{sd}");
    assert!(lengths
        .iter()
        .all(|&l| (0.005 - 1e-9..=0.015 + 1e-9).contains(&l)));
}

#[test]
fn without_rig_effects_readings_are_unchanged() {
    // The default settings read exactly the true force plus the noise stream they always
    // drew: the rig effects draw from streams of their own.
    let settings = SimulationSettings {
        seed: 5,
        ..SimulationSettings::default()
    };
    let mut a = SimulatedPlant::new(linear(1.0), settings).unwrap();
    let mut b = SimulatedPlant::new(linear(1.0), settings).unwrap();
    for _ in 0..50 {
        a.actuate(3.0).unwrap();
        b.actuate(3.0).unwrap();
        assert_eq!(a.sensed_force_n(), a.true_force_n());
        assert_eq!(a.read().unwrap(), b.read().unwrap());
    }
}
