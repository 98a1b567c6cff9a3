//! Validation: every bad setting is refused with its name in the message.

use adaptigrip_plants::{
    try_generate_sequence, ActuatorSettings, GeneralizedObject, GeneratorSettings, LinearObject,
    PlantsError, SensorSettings, SimulatedPlant, SimulationSettings, ZeroForceDrift,
};

fn assert_names(result: Result<(), PlantsError>, setting: &str) {
    let err = result.expect_err(setting);
    let PlantsError { setting: named, .. } = &err;
    assert_eq!(*named, setting);
    assert!(err.to_string().contains(setting), "{err}");
}

#[test]
fn simulation_settings_name_the_bad_one() {
    let d = SimulationSettings::default();
    let cases: Vec<(SimulationSettings, &str)> = vec![
        (SimulationSettings { period_s: 0.0, ..d }, "period_s"),
        (
            SimulationSettings {
                period_s: f64::NAN,
                ..d
            },
            "period_s",
        ),
        (
            SimulationSettings {
                actuator: ActuatorSettings {
                    lag_s: f64::INFINITY,
                    ..d.actuator
                },
                ..d
            },
            "actuator.lag_s",
        ),
        (
            SimulationSettings {
                actuator: ActuatorSettings {
                    inner_rate_hz: 0.0,
                    ..d.actuator
                },
                ..d
            },
            "actuator.inner_rate_hz",
        ),
        (
            SimulationSettings {
                actuator: ActuatorSettings {
                    inner_rate_hz: 1e12,
                    ..d.actuator
                },
                ..d
            },
            "actuator.inner_rate_hz",
        ),
        (
            SimulationSettings {
                actuator: ActuatorSettings {
                    max_velocity_mm_s: 0.0,
                    ..d.actuator
                },
                ..d
            },
            "actuator.max_velocity_mm_s",
        ),
        (
            SimulationSettings {
                actuator: ActuatorSettings {
                    gain_error: -1.0,
                    ..d.actuator
                },
                ..d
            },
            "actuator.gain_error",
        ),
        (
            SimulationSettings {
                actuator: ActuatorSettings {
                    velocity_noise_mm_s: -1.0,
                    ..d.actuator
                },
                ..d
            },
            "actuator.velocity_noise_mm_s",
        ),
        (
            SimulationSettings {
                sensor: SensorSettings {
                    force_noise_n: -0.1,
                    ..d.sensor
                },
                ..d
            },
            "sensor.force_noise_n",
        ),
        (
            SimulationSettings {
                sensor: SensorSettings {
                    position_quantum_mm: f64::NAN,
                    ..d.sensor
                },
                ..d
            },
            "sensor.position_quantum_mm",
        ),
        (
            SimulationSettings {
                fingertip_n_per_mm: Some(0.0),
                ..d
            },
            "fingertip_n_per_mm",
        ),
        (
            SimulationSettings {
                zero_force_drift: Some(ZeroForceDrift {
                    amplitude_mm: f64::NAN,
                    period_s: 1.0,
                }),
                ..d
            },
            "zero_force_drift.amplitude_mm",
        ),
        (
            SimulationSettings {
                zero_force_drift: Some(ZeroForceDrift {
                    amplitude_mm: 0.1,
                    period_s: 0.0,
                }),
                ..d
            },
            "zero_force_drift.period_s",
        ),
        (
            SimulationSettings {
                initial_gap_mm: f64::INFINITY,
                ..d
            },
            "initial_gap_mm",
        ),
    ];
    for (settings, name) in cases {
        assert_names(settings.validate(), name);
        let object = Box::new(LinearObject::new(1.0).unwrap());
        assert_names(SimulatedPlant::new(object, settings).map(|_| ()), name);
    }
    assert!(SimulationSettings::ideal(0.01).validate().is_ok());
    assert_names(SimulationSettings::ideal(-0.01).validate(), "period_s");
}

#[test]
fn generator_settings_name_the_bad_one() {
    let d = GeneratorSettings::default();
    let cases: Vec<(GeneratorSettings, &str)> = vec![
        (
            GeneratorSettings {
                min_stiffness_n_per_mm: 0.0,
                ..d
            },
            "min_stiffness_n_per_mm",
        ),
        (
            GeneratorSettings {
                max_stiffness_n_per_mm: f64::NAN,
                ..d
            },
            "max_stiffness_n_per_mm",
        ),
        (
            GeneratorSettings {
                max_stiffness_n_per_mm: 0.01,
                ..d
            },
            "max_stiffness_n_per_mm",
        ),
        (
            GeneratorSettings {
                max_force_n: -1.0,
                ..d
            },
            "max_force_n",
        ),
        (
            GeneratorSettings {
                max_force_n: 1e10,
                ..d
            },
            "max_force_n",
        ),
        (
            GeneratorSettings {
                min_stiffness_n_per_mm: 1e-12,
                ..d
            },
            "min_stiffness_n_per_mm",
        ),
        (
            GeneratorSettings {
                max_stiffness_n_per_mm: 1e12,
                ..d
            },
            "max_stiffness_n_per_mm",
        ),
        (
            GeneratorSettings {
                zero_force_drift_low: -2.0,
                ..d
            },
            "zero_force_drift_low",
        ),
        (
            GeneratorSettings {
                min_force_n: 10.0,
                ..d
            },
            "min_force_n",
        ),
        (
            GeneratorSettings {
                characteristic_points: 1,
                ..d
            },
            "characteristic_points",
        ),
        (
            GeneratorSettings {
                stiffness_drift: 1.0,
                ..d
            },
            "stiffness_drift",
        ),
        (
            GeneratorSettings {
                stiffness_drift: -0.1,
                ..d
            },
            "stiffness_drift",
        ),
        (
            GeneratorSettings {
                stiffness_drift_interval_s: 0.0,
                ..d
            },
            "stiffness_drift_interval_s",
        ),
        (
            GeneratorSettings {
                zero_force_drift_low: f64::NAN,
                ..d
            },
            "zero_force_drift_low",
        ),
        (
            GeneratorSettings {
                zero_force_drift_high: -0.5,
                ..d
            },
            "zero_force_drift_high",
        ),
        (
            GeneratorSettings {
                zero_force_drift_interval_s: f64::INFINITY,
                ..d
            },
            "zero_force_drift_interval_s",
        ),
        (
            GeneratorSettings {
                max_force_rate_n_per_s: 0.0,
                ..d
            },
            "max_force_rate_n_per_s",
        ),
        (
            GeneratorSettings {
                hold_probability: 1.5,
                ..d
            },
            "hold_probability",
        ),
        (
            GeneratorSettings {
                duration_s: 0.0,
                ..d
            },
            "duration_s",
        ),
        (
            GeneratorSettings {
                period_s: 30.0,
                ..d
            },
            "period_s",
        ),
        (
            GeneratorSettings {
                duration_s: 1e9,
                period_s: 1e-3,
                ..d
            },
            "duration_s",
        ),
    ];
    for (settings, name) in cases {
        assert_names(settings.validate(), name);
        assert_names(
            GeneralizedObject::try_random(0, &settings).map(|_| ()),
            name,
        );
        assert_names(try_generate_sequence(0, &settings).map(|_| ()), name);
        // The infallible versions fall back to defaults and still work.
        let object = GeneralizedObject::random(0, &settings);
        assert!(object.stiffness_at(1.0, 1.0).is_finite());
        assert!(settings.sanitized().validate().is_ok());
    }
    assert!(d.validate().is_ok() && d.without_drift().validate().is_ok());
}

#[test]
fn linear_object_refuses_bad_stiffness() {
    for k in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        assert_names(LinearObject::new(k).map(|_| ()), "stiffness_n_per_mm");
    }
}
