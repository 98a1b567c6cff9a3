//! The condition presets: `default` is the benchmark's conditions as they always were, `rig`
//! parses from a scenario file, unknown names list the valid ones.

use adaptigrip_plants::{Conditions, Scenario, VelocityLoopModel, CONDITION_PRESETS};

#[test]
fn the_default_preset_is_the_benchmark_conditions_on_the_firmware_velocity_loop() {
    // The values the benchmark has always been run under (README, docs/architecture.md),
    // with the firmware's own velocity loop closing the drive (before, an ideal first-order
    // servo: `velocity_loop = "first-order"` gives those figures back).
    let today = Conditions {
        period_s: 0.01,
        duration_s: 80.0,
        force_noise_n: 0.02,
        position_quantum_mm: 0.001,
        velocity_lag_s: 0.005,
        max_velocity_mm_s: 100.0,
        fingertip_n_per_mm: 8.0,
        contact_force_n: 0.5,
        approach_velocity_mm_s: 2.0,
        force_delay_s: 0.0,
        force_bandwidth_hz: 0.0,
        force_bias_drift_n_per_sqrt_s: 0.0,
        backlash_mm: 0.0,
        period_jitter_s: 0.0,
        velocity_loop: VelocityLoopModel::Firmware,
        seed: 1,
    };
    assert_eq!(Conditions::default(), today);
    assert_eq!(Conditions::preset("default").unwrap(), today);
    let file = Scenario::from_toml("[conditions]\npreset = \"default\"\n", "d.toml").unwrap();
    assert_eq!(file.conditions, today);
    assert_eq!(Scenario::from_toml("", "e.toml").unwrap().conditions, today);
}

#[test]
fn the_rig_preset_parses_from_a_scenario_file_and_keys_override_it() {
    let s = Scenario::from_toml("[conditions]\npreset = \"rig\"\n", "rig.toml").unwrap();
    assert_eq!(s.conditions, Conditions::rig());
    let rig = Conditions::rig();
    assert!(rig.force_delay_s > 0.0 && rig.force_bandwidth_hz > 0.0);
    assert!(rig.force_bias_drift_n_per_sqrt_s > 0.0 && rig.backlash_mm > 0.0);
    assert!(rig.period_jitter_s > 0.0 && rig.force_noise_n > Conditions::default().force_noise_n);
    let s = Scenario::from_toml(
        "[conditions]\npreset = \"rig\"\nbacklash_mm = 0.05\nduration_s = 20\n",
        "rig.toml",
    )
    .unwrap();
    assert_eq!(s.conditions.backlash_mm, 0.05);
    assert_eq!(s.conditions.duration_s, 20.0);
    assert_eq!(s.conditions.force_delay_s, rig.force_delay_s);
}

#[test]
fn an_unknown_preset_is_refused_with_the_valid_ones() {
    let err = Scenario::from_toml("[conditions]\npreset = \"lab\"\n", "bad.toml").unwrap_err();
    let text = err.to_string();
    assert!(
        text.contains("bad.toml") && text.contains("preset"),
        "{text}"
    );
    assert!(
        text.contains("\"lab\"") && text.contains("default, rig"),
        "{text}"
    );
    assert_eq!(CONDITION_PRESETS, ["default", "rig"]);
    for name in CONDITION_PRESETS {
        assert!(
            Conditions::preset(name).unwrap().validate().is_ok(),
            "{name}"
        );
    }
}

#[test]
fn rig_values_outside_their_range_are_refused() {
    for (key, value) in [
        ("force_delay_s", "2.0"),
        ("force_bandwidth_hz", "-1"),
        ("force_bias_drift_n_per_sqrt_s", "nan"),
        ("backlash_mm", "11"),
        ("period_jitter_s", "0.5"),
    ] {
        let text = format!("[conditions]\n{key} = {value}\n");
        let err = Scenario::from_toml(&text, "r.toml")
            .unwrap_err()
            .to_string();
        assert!(err.contains(key), "{key}: {err}");
    }
}
