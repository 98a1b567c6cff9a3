//! Loops designed for a rig's lag: the designed PI converges on the simulated rig for every
//! η of its design, `@lag` estimators see the stiffness and not the lag, and an oscillating
//! run never reads as a settled one.

use adaptigrip::core::metrics::{evaluate, MetricsSettings};
use adaptigrip::core::Step;
use adaptigrip::core::{ClosedLoop, LoopSettings, StepRecord};
use adaptigrip::estimators::Oracle;
use adaptigrip::plants::{Conditions, ModelSpec, ObjectSpec, ReferenceSpec, VelocityLoopModel};
use adaptigrip::sim::combination_spec::{lag_designed_gains, LagSource};
use adaptigrip::sim::{simulate, simulated_plant, Combination, CombinationSpec};
use adaptigrip::stability::{design_for_lag, LagDesign, LaggedLoop};
use proptest::prelude::*;

/// Rig conditions without noise, drift, backlash or jitter, with the given lag.
fn lag_conditions(delay_s: f64, bandwidth_hz: f64, velocity_lag_s: f64) -> Conditions {
    Conditions {
        force_noise_n: 0.0,
        force_delay_s: delay_s,
        force_bandwidth_hz: bandwidth_hz,
        velocity_lag_s,
        duration_s: 12.0,
        ..Conditions::default()
    }
}

fn linear(k: f64) -> ObjectSpec {
    ObjectSpec {
        name: "spring".into(),
        model: ModelSpec::Linear {
            stiffness_n_per_mm: k,
        },
        fingertip_n_per_mm: None,
        drift: None,
        break_force_n: None,
        friction_mu: None,
        mass_kg: None,
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]

    /// For any lag of the design's range and any constant η in the design's interval, the
    /// `pi:lag` loop on the simulated plant (its own sensor filter, delay and velocity loop)
    /// takes the force to a step target and holds it there.
    #[test]
    fn the_lag_designed_pi_converges_on_its_lag_for_every_eta_of_its_design(
        delay_ms in 0.0f64..30.0,
        bandwidth_hz in prop_oneof![Just(0.0), 10.0f64..100.0],
        velocity_lag_ms in 0.0f64..10.0,
        eta in 0.5f64..2.0,
        k in 0.1f64..3.0,
    ) {
        let conditions = lag_conditions(delay_ms * 1e-3, bandwidth_hz, velocity_lag_ms * 1e-3);
        let lag = LagSource::Conditions.loop_lag(&conditions);
        let gains = lag_designed_gains(&lag).expect("a design for every lag of the range");
        let (design, designed, _) = design_for_lag(lag).unwrap();
        prop_assert_eq!(designed, gains);
        prop_assert!(design.admits(gains));
        let combo: CombinationSpec = "oracle:1+pi:lag".parse().unwrap();
        let mut controller = combo.build_controller(&conditions).unwrap();
        let estimator = Oracle::new(eta).unwrap();
        let plant = simulated_plant(&linear(k), &conditions).unwrap();
        let reference = ReferenceSpec::Step(Step { before_n: 1.0, after_n: 3.0, at_s: 1.0 });
        let mut closed_loop = ClosedLoop::new(
            plant,
            estimator,
            controller.as_mut(),
            reference.build(),
            LoopSettings { duration_s: conditions.duration_s, approach: None },
        );
        let trace = closed_loop.run().unwrap();
        let last: Vec<&StepRecord> = trace.records.iter().rev().take(100).collect();
        for r in last {
            prop_assert!((r.force_n - 3.0).abs() < 0.02,
                "{delay_ms} ms, {bandwidth_hz} Hz, {velocity_lag_ms} ms, eta {eta}, k {k}: F = {} at {}",
                r.force_n, r.time_s);
        }
    }
}

#[test]
fn the_paper_gains_oscillate_on_the_rig_and_the_designed_ones_do_not() {
    let rig = Conditions {
        duration_s: 24.0,
        ..Conditions::rig()
    };
    let tofu = adaptigrip::plants::library::paper_objects()
        .into_iter()
        .find(|o| o.name == "tofu")
        .unwrap();
    let reference = ReferenceSpec::default();
    let run = |name: &str| {
        let combination: Combination = name.parse().unwrap();
        simulate(&tofu, &combination, &rig, &reference)
            .unwrap()
            .metrics
    };
    let paper = run("oracle:1+pi");
    assert!(!paper.settled, "{paper:?}");
    assert!(paper.oscillation_n > 0.05, "{paper:?}");
    assert_eq!(paper.probing_time_s, rig.duration_s);
    let designed = run("oracle:1@lag+pi:lag");
    assert!(designed.settled, "{designed:?}");
    assert!(designed.oscillation_n < 0.02, "{designed:?}");
    assert!(designed.asymptotic_error_n < 0.08, "{designed:?}");
}

#[test]
fn an_oscillation_unsettles_a_run_whose_sliding_rmse_is_steady() {
    // A steady 6 Hz oscillation of 0.1 N rms on top of white-ish noise: the sliding RMSE is
    // flat, so the band alone would call it settled at once.
    let mut state = 7u64;
    let records: Vec<StepRecord> = (0..4000)
        .map(|i| {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            let noise = ((state >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 0.07;
            let t = i as f64 * 0.01;
            let e = 0.1 * 2f64.sqrt() * (std::f64::consts::TAU * 6.0 * t).sin() + noise;
            StepRecord {
                time_s: t,
                force_n: 2.0 - e,
                target_force_n: 2.0,
                ..Default::default()
            }
        })
        .collect();
    let settings = MetricsSettings {
        cycle_s: 8.0,
        noise_floor_n: 0.02,
        ..Default::default()
    };
    let m = evaluate(&records, 0.01, &settings);
    assert!(!m.settled);
    assert!(
        (m.oscillation_n - 0.1).abs() < 0.01 && (m.oscillation_hz - 6.0).abs() < 0.05,
        "{m:?}"
    );
    assert_eq!(m.probing_time_s, 40.0);
    // The noise alone settles at once.
    let quiet: Vec<StepRecord> = records
        .iter()
        .map(|r| {
            let t = r.time_s;
            let e = 2.0 - r.force_n - 0.1 * 2f64.sqrt() * (std::f64::consts::TAU * 6.0 * t).sin();
            StepRecord {
                force_n: 2.0 - e,
                ..*r
            }
        })
        .collect();
    let m = evaluate(&quiet, 0.01, &settings);
    assert!(m.settled && m.oscillation_n < 0.005, "{m:?}");
    assert!(m.probing_time_s < 1.0, "{m:?}");
}

#[test]
fn lag_names_parse_print_and_refuse_what_they_cannot_be() {
    for text in [
        "lsm@lag+pi:lag",
        "kalman@lag:15:20+pi:lag:15:20",
        "lstm@lag+pi:h2",
        "oracle:1+pi:lag:0:0",
        "lstm@lag+mpc:lag",
        "kalman@lag:15:20+mpc:lag:15:20",
    ] {
        let c: CombinationSpec = text.parse().unwrap();
        assert_eq!(c.to_string(), text);
    }
    let c: CombinationSpec = "kalman@lag:15:20+pi".parse().unwrap();
    assert_eq!(
        c.aligned,
        Some(LagSource::Explicit {
            force_delay_s: 0.015,
            force_bandwidth_hz: 20.0
        })
    );
    for (text, message) in [
        ("lsm@lagg+pi", "expected lag or lag:DELAY_MS:BANDWIDTH_HZ"),
        ("lsm@late+pi", "unknown estimator suffix \"@late\""),
        ("lsm+pi:lag:15", "expected lag or lag:DELAY_MS:BANDWIDTH_HZ"),
        (
            "lsm+pi:lag:-1:20",
            "lag DELAY_MS must be a finite number in [0, 1000] ms",
        ),
        ("lsm+pi:lag:15:abc", "lag BANDWIDTH_HZ needs a number"),
        ("none@lag+mifren", "no estimate to align"),
    ] {
        let e = text.parse::<CombinationSpec>().unwrap_err();
        assert!(e.message.contains(message), "{text}: {}", e.message);
    }
}

#[test]
fn the_designed_loop_is_stable_over_its_delay_margin_and_the_paper_loop_is_not() {
    let lag = LagSource::Conditions.loop_lag(&Conditions::rig());
    let gains = lag_designed_gains(&lag).unwrap();
    let design = LagDesign::for_lag(lag);
    assert!(design.admits(gains), "the rig needs no relaxed design");
    for shifted in design.lags() {
        let l = LaggedLoop::new(gains, shifted);
        for eta in design.eta_points() {
            assert!(l.spectral_radius(eta) <= design.max_spectral_radius + 1e-12);
        }
    }
    let paper = LaggedLoop::new(adaptigrip::stability::PiGains::PAPER, lag);
    assert!(paper.spectral_radius(1.0) > 1.0);
}

#[test]
fn identify_recovers_a_rig_it_was_not_told_from_a_relay_recording() {
    use adaptigrip::identify::{identify, Recording};
    let spring = linear(1.0);
    let truth = Conditions {
        duration_s: 30.0,
        force_noise_n: 0.05,
        force_delay_s: 0.015,
        force_bandwidth_hz: 20.0,
        backlash_mm: 0.03,
        // The model `identify` fits: a first-order velocity lag. Under the firmware's own
        // velocity loop (feed-forward and PI on a 5 ms motor) the drive is faster than its
        // motor, and the fit gives 2.5 ms of velocity lag, a 25 Hz filter and 16 ms of delay.
        velocity_loop: VelocityLoopModel::FirstOrder,
        ..Conditions::default()
    };
    let combination: Combination = "kalman@lag+pi:lag".parse().unwrap();
    let run = simulate(
        &spring,
        &combination.excited(),
        &truth,
        &ReferenceSpec::default(),
    )
    .unwrap();
    // The relay keeps the force near its centre (the first target, 1 N) for its 4 s.
    let relay: Vec<f64> = run
        .trace
        .records
        .iter()
        .filter(|r| r.time_s < 4.0)
        .map(|r| r.force_n)
        .collect();
    assert!(relay.iter().all(|f| (0.3..1.9).contains(f)), "{relay:?}");
    let rig = identify(&Recording::from(run.trace.records.as_slice())).unwrap();
    assert!((rig.force_delay_s.value - 0.015).abs() < 0.002, "{rig:?}");
    assert!(
        (rig.force_bandwidth_hz.value / 20.0 - 1.0).abs() < 0.2,
        "{rig:?}"
    );
    assert!(
        (rig.force_noise_n.value / 0.05 - 1.0).abs() < 0.1,
        "{rig:?}"
    );
    assert!((rig.backlash_mm.value - 0.03).abs() < 0.01, "{rig:?}");
    assert!((rig.velocity_lag_s.value - 0.005).abs() < 0.001, "{rig:?}");
    let toml = rig.conditions_toml();
    assert!(
        toml.starts_with("[conditions]\n") && toml.contains("force_delay_s = "),
        "{toml}"
    );
}

#[test]
fn the_smith_predictor_hands_its_controller_the_force_now() {
    use adaptigrip::controllers::{CompensatedLag, LagCompensated};
    use adaptigrip::core::{Controller, Sample, Target};
    /// Records the force it is handed.
    struct Spy(Vec<f64>);
    impl Controller for Spy {
        fn update(&mut self, sample: &Sample, _: &Target, _: f64) -> f64 {
            self.0.push(sample.force_n);
            0.0
        }
        fn reset(&mut self) {}
    }
    // A 2 N/mm spring read 30 ms late through a 20 Hz filter: the reading is the position
    // through the same lag, times k.
    let (k, delay, bandwidth) = (2.0, 0.03, 20.0);
    let lag = CompensatedLag {
        period_s: 0.01,
        force_delay_s: delay,
        force_bandwidth_hz: bandwidth,
        lead_s: 0.0,
    };
    let mut controller = LagCompensated::new(Spy(Vec::new()), lag).unwrap();
    let mut sensor = adaptigrip::core::lag::LagLine::new(delay, bandwidth);
    let position = |t: f64| 1.0 + 0.5 * (4.0 * t).sin();
    for i in 0..300 {
        let t = i as f64 * 0.01;
        let reading = k * sensor.push(t, position(t));
        controller.update(&Sample::new(t, reading, position(t)), &Target::now(2.0), k);
    }
    let handed = &controller.inner().0;
    for (i, f) in handed.iter().enumerate() {
        let truth = k * position(i as f64 * 0.01);
        assert!((f - truth).abs() < 1e-9, "step {i}: {f} against {truth}");
    }
}
