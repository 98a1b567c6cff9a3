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
