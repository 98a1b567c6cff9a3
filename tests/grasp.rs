//! The grasp application (the paper's section 5) and its fixed-stiffness ablation.

use adaptigrip::plants::library::{grasp_objects, GRASP_OBJECTS};
use adaptigrip::plants::scenario::{Conditions, ObjectSpec};
use adaptigrip::sim::Combination;
use adaptigrip::sim::{grasp, grasp_all, GraspRow, GraspSettings};

fn object(name: &str) -> ObjectSpec {
    grasp_objects()
        .into_iter()
        .find(|o| o.name == name)
        .unwrap_or_else(|| panic!("no grasp object {name}"))
}

fn row(name: &str, combo: &str) -> GraspRow {
    let combo: Combination = combo.parse().unwrap();
    grasp(
        &object(name),
        &combo,
        &Conditions::default(),
        &GraspSettings::default(),
    )
    .unwrap()
    .row
}

/// `combo` grasps every grasp object on seeds 1 to 5 and holds each (no slip, no damage) on
/// at least `at_least` of them: one seed is a lottery (the ice cup's drift decides a slip
/// within a few tenths of a millimetre).
fn holds_every_object(combo: &str, at_least: usize) {
    let combos = vec![combo.parse::<Combination>().unwrap()];
    let mut held = vec![0usize; GRASP_OBJECTS.len()];
    for seed in 1..=5 {
        let conditions = Conditions {
            seed,
            ..Conditions::default()
        };
        let rows = grasp_all(
            &grasp_objects(),
            &combos,
            &conditions,
            &GraspSettings::default(),
            &|_| {},
        )
        .unwrap();
        assert_eq!(rows.len(), GRASP_OBJECTS.len());
        for (i, r) in rows.iter().enumerate() {
            assert!(r.peak_tangential_force_n > 0.5, "never lifted: {r:?}");
            if !r.slipped && !r.damaged {
                held[i] += 1;
            }
        }
    }
    for (name, held) in GRASP_OBJECTS.iter().zip(&held) {
        assert!(
            *held >= at_least,
            "{combo} held {name} on {held} of 5 seeds"
        );
    }
}

/// The paper's ablation, first half: k̂ = 5 N/mm, tuned for the egg, is 17 times the water
/// balloon's stiffness; the gains it gives are too small to follow the rising target.
#[test]
fn fixed_5_lets_the_water_balloon_slip_but_holds_the_egg() {
    let balloon = row("water_balloon", "fixed:5+pi");
    assert!(balloon.slipped, "{balloon:?}");
    let egg = row("goose_egg", "fixed:5+pi");
    assert!(!egg.slipped && !egg.damaged, "{egg:?}");
}

/// Second half: k̂ = 0.8 N/mm on the egg (5.2 N/mm) is eta = 0.15, far outside the stable
/// interval: the force oscillates, and its low points let the egg slip.
#[test]
fn fixed_0_8_loses_the_goose_egg_but_holds_the_water_balloon() {
    let egg = row("goose_egg", "fixed:0.8+pi");
    assert!(egg.slipped || egg.damaged, "{egg:?}");
    assert!(egg.rmse_n > 1.0, "no oscillation: {egg:?}");
    let balloon = row("water_balloon", "fixed:0.8+pi");
    assert!(!balloon.slipped && !balloon.damaged, "{balloon:?}");
}

/// The physical heuristic alone (LSM) already holds every grasp object, on every seed.
#[test]
fn lsm_pi_holds_all_six_objects_on_every_seed() {
    holds_every_object("lsm+pi", 5);
}

/// The shipped estimator holds every grasp object (the paper's claim for its method) on 4
/// of 5 seeds at least: under the firmware's velocity loop it lets the ice cup slip on one
/// (2.6 mm on seed 1), under the ideal first-order servo on three.
#[test]
fn lstm_pi_holds_all_six_objects_on_most_seeds() {
    holds_every_object("lstm+pi", 4);
}

/// Damage is the object's break force on the true force: the oscillating ablation crushes an
/// egg that breaks at 3 N.
#[test]
fn damage_is_reported_when_the_force_exceeds_the_break_force() {
    let fragile = ObjectSpec {
        break_force_n: Some(3.0),
        ..object("goose_egg")
    };
    let combo: Combination = "fixed:0.8+pi".parse().unwrap();
    let r = grasp(
        &fragile,
        &combo,
        &Conditions::default(),
        &GraspSettings::default(),
    )
    .unwrap()
    .row;
    assert!(r.damaged && r.peak_force_n > 3.0, "{r:?}");
}

#[test]
fn an_object_without_mass_or_friction_is_refused_by_name() {
    let combo: Combination = "lsm+pi".parse().unwrap();
    let no_mass = ObjectSpec {
        mass_kg: None,
        ..object("sandbag")
    };
    let e = grasp(
        &no_mass,
        &combo,
        &Conditions::default(),
        &GraspSettings::default(),
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("\"sandbag\"") && e.contains("mass_kg"), "{e}");
    let no_mu = ObjectSpec {
        friction_mu: None,
        ..object("sandbag")
    };
    let e = grasp(
        &no_mu,
        &combo,
        &Conditions::default(),
        &GraspSettings::default(),
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("friction_mu"), "{e}");
}
