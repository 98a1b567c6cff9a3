//! The runners treat a user's parts exactly as the built-in ones: same runs, same numbers,
//! same reports.

use adaptigrip_controllers::{PiSettings, StiffnessScaledPi};
use adaptigrip_core::{Sample, StiffnessEstimator};
use adaptigrip_estimators::{Lsm, LsmSettings};
use adaptigrip_plants::library::{grasp_objects, paper_objects};
use adaptigrip_plants::Scenario;
use adaptigrip_sim::{
    bench, bench_table, grasp, grasp_parts, Combination, GraspSettings, SimError,
};

/// `lsm+pi` assembled by hand, as a user would.
fn hand_made_lsm_pi(name: &str) -> Combination {
    Combination::new(name, |c| {
        let pi = StiffnessScaledPi::new(PiSettings {
            max_velocity_mm_s: c.max_velocity_mm_s,
            ..PiSettings::for_period(c.period_s)
        })?;
        Ok((Lsm::new(LsmSettings::default())?, pi))
    })
}

fn short_scenario(objects: usize) -> Scenario {
    let mut s = Scenario {
        objects: paper_objects()[..objects].to_vec(),
        ..Scenario::default()
    };
    s.conditions.duration_s = 16.0;
    s
}

#[test]
fn a_hand_made_combination_gets_the_same_numbers_as_the_built_in_one() {
    let scenario = short_scenario(3);
    let combos = [
        hand_made_lsm_pi("mine"),
        "lsm+pi".parse::<Combination>().unwrap(),
    ];
    let report = bench(&scenario, &combos, 2, &|| {}, &|_| {}).unwrap();
    assert_eq!(report.rows.len(), 6);
    for pair in report.rows.chunks(2) {
        assert_eq!(pair[0].combo, "mine");
        assert_eq!(pair[1].combo, "lsm+pi");
        assert_eq!(pair[0].asymptotic_error_n, pair[1].asymptotic_error_n);
        assert_eq!(pair[0].probing_time_s, pair[1].probing_time_s);
        assert_eq!(pair[0].max_force_n, pair[1].max_force_n);
    }
    let table = bench_table(&report);
    assert!(
        table.contains("mine") && table.contains("lsm+pi"),
        "{table}"
    );
}

#[test]
fn two_columns_with_one_name_are_refused() {
    let combos = [hand_made_lsm_pi("lsm+pi"), "lsm+pi".parse().unwrap()];
    let err = bench(&short_scenario(1), &combos, 1, &|| {}, &|_| {}).unwrap_err();
    assert!(matches!(err, SimError::Invalid(_)), "{err}");
    assert!(err.to_string().contains("named twice"), "{err}");
    // The grasp table too: two row groups of one name are refused before any grasp runs.
    let err = adaptigrip_sim::grasp_all(
        &grasp_objects()[..1],
        &combos,
        &Scenario::default().conditions,
        &GraspSettings::default(),
        &|_| {},
    )
    .unwrap_err();
    assert!(err.to_string().contains("named twice"), "{err}");
}

#[test]
fn a_failing_factory_is_reported_with_the_combination_name_once() {
    let broken = Combination::new("broken+pi", |_| {
        Ok((
            Lsm::new(LsmSettings {
                window: 0,
                ..LsmSettings::default()
            })?,
            StiffnessScaledPi::new(PiSettings::for_period(0.01))?,
        ))
    });
    let err = bench(&short_scenario(1), &[broken], 1, &|| {}, &|_| {}).unwrap_err();
    let text = err.to_string();
    assert!(text.starts_with("broken+pi: "), "{text}");
    assert_eq!(text.matches("broken+pi").count(), 1, "{text}");
    assert!(text.contains("window"), "{text}");
}

/// An estimator that is only correct by accident: it always answers 5 N/mm.
struct StuckAtFive;
impl StiffnessEstimator for StuckAtFive {
    fn update(&mut self, _: &Sample) -> f64 {
        5.0
    }
    fn reset(&mut self) {}
}

#[test]
fn user_parts_grasp_like_built_in_parts() {
    let objects = grasp_objects();
    let balloon = objects.iter().find(|o| o.name == "water_balloon").unwrap();
    let conditions = Scenario::default().conditions;
    let settings = GraspSettings::default();
    let pi = StiffnessScaledPi::new(PiSettings::for_period(conditions.period_s)).unwrap();
    let mine = grasp_parts(
        "stuck5+pi",
        balloon,
        StuckAtFive,
        pi,
        &conditions,
        &settings,
    )
    .unwrap();
    let builtin = grasp(
        balloon,
        &"fixed:5+pi".parse().unwrap(),
        &conditions,
        &settings,
    )
    .unwrap();
    assert_eq!(mine.row.combo, "stuck5+pi");
    assert_eq!(mine.row.slip_mm, builtin.row.slip_mm);
    assert_eq!(mine.row.peak_force_n, builtin.row.peak_force_n);
    // The paper's ablation: hand-tuned stiff gains let the water balloon slip.
    assert!(mine.row.slipped, "{:?}", mine.row);
}

/// A scenario built in code gets the same ranges as a scenario file: out-of-range
/// conditions, references and objects are refused before anything runs, naming what and
/// the range.
#[test]
fn the_runners_refuse_settings_outside_the_documented_ranges() {
    use adaptigrip_core::Sine;
    use adaptigrip_plants::{Conditions, ModelSpec, ObjectSpec, ReferenceSpec};
    use adaptigrip_sim::simulate;
    use std::sync::atomic::{AtomicUsize, Ordering};

    let foam = ObjectSpec::new(
        "foam",
        ModelSpec::Linear {
            stiffness_n_per_mm: 0.4,
        },
    );
    let combo: Combination = "lsm+pi".parse().unwrap();
    let refused = |object: &ObjectSpec,
                   conditions: Conditions,
                   reference: ReferenceSpec,
                   needles: &[&str]| {
        let err = simulate(object, &combo, &conditions, &reference).unwrap_err();
        assert!(matches!(err, SimError::Spec { .. }), "{err}");
        for n in needles {
            assert!(err.to_string().contains(n), "no {n:?} in {err}");
        }
    };
    let d = Conditions::default();
    let r = ReferenceSpec::default();
    refused(
        &foam,
        Conditions {
            duration_s: 1e9,
            ..d
        },
        r,
        &["duration_s", "(0, 3600] s"],
    );
    refused(
        &foam,
        Conditions {
            period_s: 1e-9,
            ..d
        },
        r,
        &["period_s", "[1e-4, 1] s"],
    );
    refused(
        &foam,
        Conditions {
            period_s: 10.0,
            duration_s: 5.0,
            ..d
        },
        r,
        &["period_s", "[1e-4, 1] s"],
    );
    refused(
        &foam,
        Conditions {
            period_s: 1.0,
            duration_s: 5.0,
            ..d
        },
        r,
        &["duration_s", "at least 10"],
    );
    refused(
        &foam,
        Conditions {
            position_quantum_mm: 1e308,
            ..d
        },
        r,
        &["position_quantum_mm", "[0, 1] mm"],
    );
    refused(
        &foam,
        Conditions {
            force_noise_n: f64::NAN,
            ..d
        },
        r,
        &["force_noise_n", "got NaN"],
    );
    let fast = ReferenceSpec::Sine(Sine {
        mean_n: 3.0,
        amplitude_n: 1.0,
        period_s: 1e-308,
    });
    refused(&foam, d, fast, &["period_s", "[1e-4, 3600] s"]);
    let steel = ObjectSpec::new(
        "steel",
        ModelSpec::Linear {
            stiffness_n_per_mm: 1e200,
        },
    );
    refused(
        &steel,
        d,
        r,
        &["object \"steel\"", "stiffness_n_per_mm", "[1e-9, 1e9] N/mm"],
    );
    let slippery = ObjectSpec {
        friction_mu: Some(1e-308),
        ..foam.clone()
    };
    refused(
        &slippery,
        d,
        r,
        &["object \"foam\"", "friction_mu", "[0.01, 10]"],
    );
    let rigid = ObjectSpec {
        fingertip_n_per_mm: Some(1e9),
        ..foam.clone()
    };
    refused(&rigid, d, r, &["fingertip_n_per_mm", "[0.1, 100] N/mm"]);
    refused(
        &foam,
        Conditions {
            fingertip_n_per_mm: 1e9,
            ..d
        },
        r,
        &["fingertip_n_per_mm", "[0.1, 100] N/mm"],
    );

    // One bad object refuses the whole benchmark before any run, not a `null` average.
    let mut scenario = short_scenario(2);
    scenario.objects.push(steel);
    let runs = AtomicUsize::new(0);
    let err = bench(
        &scenario,
        std::slice::from_ref(&combo),
        1,
        &|| {
            runs.fetch_add(1, Ordering::Relaxed);
        },
        &|_| {},
    )
    .unwrap_err();
    assert!(err.to_string().contains("object \"steel\""), "{err}");
    assert_eq!(runs.load(Ordering::Relaxed), 0);
    let err = bench(&short_scenario(1), &[combo], 1001, &|| {}, &|_| {}).unwrap_err();
    assert!(err.to_string().contains("[1, 1000]"), "{err}");
}

/// The ends of the stiffness range: the stiffest objects track with finite metrics and
/// forces of the reference's size (the series-fingertip solve holds at 1e9 N/mm), and the
/// softest is an honest error (contact is never reached), never a wrong result.
#[test]
fn the_ends_of_the_stiffness_range_give_finite_results_or_an_honest_error() {
    use adaptigrip_plants::{Conditions, ModelSpec, ObjectSpec, ReferenceSpec};
    use adaptigrip_sim::simulate;

    let combo: Combination = "lsm+pi".parse().unwrap();
    let conditions = Conditions {
        duration_s: 16.0,
        ..Conditions::default()
    };
    let stiff = [
        ObjectSpec::new(
            "linear",
            ModelSpec::Linear {
                stiffness_n_per_mm: 1e9,
            },
        ),
        ObjectSpec::new("hertz", ModelSpec::Hertz { k_n_per_mm1_5: 1e9 }),
        ObjectSpec {
            fingertip_n_per_mm: Some(100.0),
            ..ObjectSpec::new(
                "hard-tip",
                ModelSpec::Linear {
                    stiffness_n_per_mm: 1e9,
                },
            )
        },
    ];
    for object in &stiff {
        let r = simulate(object, &combo, &conditions, &ReferenceSpec::default())
            .unwrap_or_else(|e| panic!("{}: {e}", object.name));
        let m = r.metrics;
        for v in [
            m.asymptotic_error_n,
            m.probing_time_s,
            m.max_force_n,
            m.overshoot_n,
            m.rmse_n,
        ] {
            assert!(v.is_finite(), "{}: {m:?}", object.name);
        }
        assert!(m.max_force_n < 100.0, "{}: {m:?}", object.name);
    }
    let soft = ObjectSpec::new(
        "soft",
        ModelSpec::Linear {
            stiffness_n_per_mm: 1e-9,
        },
    );
    let err = simulate(&soft, &combo, &conditions, &ReferenceSpec::default()).unwrap_err();
    assert!(matches!(err, SimError::Loop { .. }), "{err}");
    assert!(err.to_string().contains("\"soft\""), "{err}");
}

#[test]
fn seeds_give_each_cell_and_the_average_a_t_interval_and_the_floor_is_the_noise() {
    use adaptigrip_sim::simulate;
    use adaptigrip_sim::stats::mean_ci95;
    let mut scenario = short_scenario(2);
    scenario.conditions.duration_s = 8.0;
    scenario.conditions.force_noise_n = 0.03;
    let combos = Combination::parse_list("lsm+pi,fixed:5+pi").unwrap();
    let report = bench(&scenario, &combos, 3, &|| {}, &|_| {}).unwrap();
    assert_eq!(
        report.noise_floor_n, 0.03,
        "the floor is the noise's deviation"
    );
    // Every run by hand: per cell the seeds' metrics, per seed the average over objects.
    let mut per_seed_average = vec![vec![0.0; 3]; combos.len()];
    for (o, object) in scenario.objects.iter().enumerate() {
        for (c, combo) in combos.iter().enumerate() {
            let errors: Vec<f64> = (0..3)
                .map(|s| {
                    let conditions = adaptigrip_plants::Conditions {
                        seed: scenario.conditions.seed + s,
                        ..scenario.conditions
                    };
                    simulate(object, combo, &conditions, &scenario.reference)
                        .unwrap()
                        .metrics
                        .asymptotic_error_n
                })
                .collect();
            for (s, e) in errors.iter().enumerate() {
                per_seed_average[c][s] += e / scenario.objects.len() as f64;
            }
            let row = &report.rows[o * combos.len() + c];
            let (mean, half) = mean_ci95(&errors);
            assert_eq!(row.asymptotic_error_n, mean);
            assert_eq!(row.asymptotic_error_ci95_n, half);
            assert!(half.unwrap() > 0.0);
        }
    }
    for (c, average) in report.averages.iter().enumerate() {
        let (mean, half) = mean_ci95(&per_seed_average[c]);
        assert!((average.asymptotic_error_n - mean).abs() < 1e-15);
        assert!((average.asymptotic_error_ci95_n.unwrap() - half.unwrap()).abs() < 1e-15);
        let multiple = average.asymptotic_error_floor_multiple.unwrap();
        assert!((multiple - average.asymptotic_error_n / 0.03).abs() < 1e-12);
    }
    let table = bench_table(&report);
    assert!(
        table.contains('±') && table.contains("× floor") && table.contains("noise floor 0.03 N"),
        "{table}"
    );
}

#[test]
fn one_seed_has_no_interval_and_no_noise_no_multiple() {
    let mut scenario = short_scenario(1);
    scenario.conditions.force_noise_n = 0.0;
    let combos = Combination::parse_list("lsm+pi").unwrap();
    let report = bench(&scenario, &combos, 1, &|| {}, &|_| {}).unwrap();
    assert_eq!(report.rows[0].asymptotic_error_ci95_n, None);
    assert_eq!(report.averages[0].probing_time_ci95_s, None);
    assert_eq!(report.averages[0].asymptotic_error_floor_multiple, None);
    assert!(!bench_table(&report).contains('±'));
}

#[test]
fn the_rig_conditions_run_and_differ_from_the_default() {
    let mut scenario = short_scenario(1);
    scenario.conditions = adaptigrip_plants::Conditions {
        duration_s: 16.0,
        ..adaptigrip_plants::Conditions::rig()
    };
    let combos = Combination::parse_list("lsm+pi").unwrap();
    let rig = bench(&scenario, &combos, 1, &|| {}, &|_| {}).unwrap();
    let default = bench(&short_scenario(1), &combos, 1, &|| {}, &|_| {}).unwrap();
    assert_eq!(rig.noise_floor_n, 0.05);
    assert!(rig.rows[0].asymptotic_error_n.is_finite());
    assert_ne!(
        rig.rows[0].asymptotic_error_n,
        default.rows[0].asymptotic_error_n
    );
}

#[cfg(feature = "lstm")]
#[test]
fn the_native_lstm_gives_the_onnx_runtime_numbers() {
    let scenario = short_scenario(2);
    let ort = Combination::parse_list("lstm+pi").unwrap();
    let native = vec![Combination::with_native_lstm("lstm+pi".parse().unwrap()).unwrap()];
    let a = bench(&scenario, &ort, 1, &|| {}, &|_| {}).unwrap();
    let b = bench(&scenario, &native, 1, &|| {}, &|_| {}).unwrap();
    for (x, y) in a.rows.iter().zip(&b.rows) {
        assert_eq!(x.combo, y.combo);
        let rel = (x.asymptotic_error_n - y.asymptotic_error_n).abs() / x.asymptotic_error_n;
        assert!(
            rel < 0.05,
            "{}: {} vs {}",
            x.object,
            x.asymptotic_error_n,
            y.asymptotic_error_n
        );
    }
}

/// A broken estimate (NaN, infinite, zero, negative) fails `simulate` and the bench, naming
/// the combination, the value and the time: nothing holds a previous estimate in its place,
/// so no figure of such a run is ever tabulated.
#[test]
fn a_broken_estimate_fails_simulate_and_the_bench_naming_the_value() {
    struct Broken(f64, u32);
    impl StiffnessEstimator for Broken {
        fn update(&mut self, _: &Sample) -> f64 {
            self.1 += 1;
            if self.1 > 200 {
                self.0
            } else {
                1.0
            }
        }
        fn reset(&mut self) {
            self.1 = 0;
        }
    }
    let scenario = short_scenario(1);
    for value in [f64::NAN, f64::INFINITY, 0.0, -0.0, -1.0] {
        let combo = Combination::new("broken+pi", move |c| {
            Ok((
                Broken(value, 0),
                StiffnessScaledPi::new(PiSettings::for_period(c.period_s))?,
            ))
        });
        let err = adaptigrip_sim::simulate(
            &scenario.objects[0],
            &combo,
            &scenario.conditions,
            &scenario.reference,
        )
        .unwrap_err();
        let text = err.to_string();
        assert!(text.starts_with("broken+pi on \"weight\": "), "{text}");
        assert!(
            text.contains(&format!("the estimator returned k̂ = {value} N/mm at t = ")),
            "{text}"
        );
        let err = bench(&scenario, &[combo], 1, &|| {}, &|_| {}).unwrap_err();
        assert!(err.to_string().contains("the estimator returned"), "{err}");
    }
}
