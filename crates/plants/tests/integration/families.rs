//! The generator families: every family keeps the protocol's ranges, each draws what it says,
//! and the hysteretic object answers the same as an object model and as a sequence.

use adaptigrip_plants::{
    generate_sequence, Family, FamilySet, GeneralizedObject, GeneratorSettings, ObjectModel,
    SequenceFamilies,
};
use proptest::prelude::*;

/// Settings that draw only `family` on its axis (the paper family on the others).
fn only(family: Family) -> GeneratorSettings {
    GeneratorSettings {
        families: FamilySet::alone(family),
        ..GeneratorSettings::default()
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// Whatever the families, the force stays in [0.1, 10] N, the true stiffness in
    /// [0.05, 8] N/mm, the position finite and every value reproducible from the seed.
    #[test]
    fn every_family_keeps_the_protocols_ranges(seed in any::<u64>(), mix in 0u32..(1 << 16)) {
        let mut set = FamilySet::PAPER;
        for f in Family::ALL {
            if mix & (1 << f.code()) != 0 {
                set = set.with(f);
            }
        }
        let s = GeneratorSettings { families: set, ..GeneratorSettings::default() };
        let q = generate_sequence(seed, &s);
        prop_assert_eq!(q.len(), 2000);
        for i in 0..q.len() {
            prop_assert!((0.1..=10.0).contains(&q.force_n[i]), "F = {} at {}", q.force_n[i], i);
            prop_assert!((0.05..=8.0).contains(&q.stiffness_n_per_mm[i]));
            prop_assert!(q.position_mm[i].is_finite());
        }
        prop_assert_eq!(&q, &generate_sequence(seed, &s));
        let families = SequenceFamilies::draw(seed, set);
        prop_assert_eq!(GeneralizedObject::random(seed, &s).families(), families);
        for f in families.as_array() {
            prop_assert!(set.contains(f));
        }
    }
}

/// The steepest rise of a profile, in N per period.
fn steepest(force_n: &[f64]) -> f64 {
    force_n
        .windows(2)
        .map(|w| (w[1] - w[0]).abs())
        .fold(0.0, f64::max)
}

#[test]
fn profiles_have_their_shapes() {
    let (mut paper, mut steps, mut smooth, mut ramps) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
    let mut ramp_rates = Vec::new();
    for seed in 0..50 {
        paper = paper.max(steepest(
            &generate_sequence(seed, &only(Family::ProfilePaper)).force_n,
        ));
        steps = steps.max(steepest(
            &generate_sequence(seed, &only(Family::ProfileSteps)).force_n,
        ));
        smooth = smooth.max(steepest(
            &generate_sequence(seed, &only(Family::ProfileSmooth)).force_n,
        ));
        let q = generate_sequence(seed, &only(Family::ProfileRamps));
        ramps = ramps.max(steepest(&q.force_n));
        ramp_rates.push(q.force_n[2] - q.force_n[1]);
    }
    // The paper's and the smooth profiles keep the 20 N/s bound (0.2 N per 10 ms), the steps
    // exceed it, and the ramps are linear: constant increments within a ramp.
    assert!(paper <= 0.2 + 1e-9, "{paper}");
    assert!(smooth <= 0.2 + 1e-9, "{smooth}");
    assert!(steps > 0.5, "{steps}");
    assert!(ramps <= 0.2 + 1e-9, "{ramps}");
    assert!(
        ramp_rates.iter().any(|&r| r > 0.0 && r < 0.02),
        "{ramp_rates:?}"
    );
    for seed in 0..20 {
        let q = generate_sequence(seed, &only(Family::ProfileRamps));
        let d: Vec<f64> = q.force_n.windows(2).take(20).map(|w| w[1] - w[0]).collect();
        if d.iter().all(|&x| x > 0.0) {
            assert!(
                d.iter().all(|&x| (x - d[0]).abs() < 1e-9),
                "seed {seed}: {d:?}"
            );
        }
    }
}

#[test]
fn starts_begin_where_they_say() {
    for seed in 0..50 {
        let paper = generate_sequence(seed, &only(Family::StartPaper));
        assert_eq!(paper.force_n[0], 0.1);
        assert!(paper.force_n[1] > 0.1, "the paper start loads first");
        let preloaded = generate_sequence(seed, &only(Family::StartPreloaded));
        assert!((0.5..=6.0).contains(&preloaded.force_n[0]));
        let gentle = generate_sequence(seed, &only(Family::StartGentle));
        assert_eq!(gentle.force_n[0], 0.1);
        // At most 0.5 N/s for the first second.
        assert!(
            gentle.force_n[100] <= 0.1 + 0.5 + 1e-9,
            "{}",
            gentle.force_n[100]
        );
        assert!(gentle.force_n[100] > 0.1 + 0.05 - 1e-9);
    }
}

#[test]
fn laws_have_their_shapes() {
    let forces: Vec<f64> = (0..=100).map(|i| 0.1 * i as f64).collect();
    let mut bumps = 0;
    for seed in 0..50 {
        let k = |family: Family| {
            let o = GeneralizedObject::random(seed, &only(family));
            forces
                .iter()
                .map(|&f| o.base_stiffness_at(f))
                .collect::<Vec<f64>>()
        };
        let stiffening = k(Family::LawStiffening);
        assert!(stiffening.windows(2).all(|w| w[1] >= w[0]), "seed {seed}");
        assert!(
            stiffening[100] >= 1.99 * stiffening[0],
            "seed {seed}: {stiffening:?}"
        );
        let softening = k(Family::LawSoftening);
        assert!(softening.windows(2).all(|w| w[1] <= w[0]), "seed {seed}");
        let bump = k(Family::LawBump);
        let interior_extreme = (1..100).any(|i| {
            (bump[i] > bump[i - 1] && bump[i] > bump[i + 1])
                || (bump[i] < bump[i - 1] && bump[i] < bump[i + 1])
        });
        bumps += interior_extreme as usize;
    }
    // A bump clamped at the stiffness bounds or centred near an end can look monotone.
    assert!(bumps >= 40, "{bumps} of 50 bumps are non-monotone");
}

#[test]
fn creep_is_monotone_and_the_paper_drift_is_not() {
    let mut non_monotone_paper = 0;
    for seed in 0..30 {
        let creep = GeneralizedObject::random(seed, &only(Family::DriftCreep));
        let c: Vec<f64> = (0..=200)
            .map(|i| creep.zero_force_drift_mm(0.1 * i as f64))
            .collect();
        let rising = c.windows(2).all(|w| w[1] >= w[0] - 1e-15);
        let falling = c.windows(2).all(|w| w[1] <= w[0] + 1e-15);
        assert!(rising || falling, "seed {seed}");
        assert!(c[200].abs() > 0.0);
        let paper = GeneralizedObject::random(seed, &only(Family::DriftPaper));
        let c: Vec<f64> = (0..=200)
            .map(|i| paper.zero_force_drift_mm(0.1 * i as f64))
            .collect();
        non_monotone_paper +=
            !(c.windows(2).all(|w| w[1] >= w[0]) || c.windows(2).all(|w| w[1] <= w[0])) as usize;
        let fast = GeneralizedObject::random(seed, &only(Family::DriftFast));
        let slow = GeneralizedObject::random(seed, &only(Family::DriftSlow));
        let turns = |o: &GeneralizedObject| {
            let g: Vec<f64> = (0..=2000)
                .map(|i| o.stiffness_scale_at(0.01 * i as f64))
                .collect();
            g.windows(3)
                .filter(|w| (w[1] - w[0]) * (w[2] - w[1]) < 0.0)
                .count()
        };
        assert!(turns(&fast) > turns(&slow), "seed {seed}");
    }
    assert!(non_monotone_paper >= 25);
}

#[test]
fn without_drift_stills_every_drift_family() {
    for family in [Family::DriftFast, Family::DriftSlow, Family::DriftCreep] {
        let o = GeneralizedObject::random(4, &only(family).without_drift());
        for t in [0.0, 3.0, 11.0, 19.9] {
            assert_eq!(o.stiffness_scale_at(t), 1.0);
            assert_eq!(o.zero_force_drift_mm(t), 0.0);
        }
    }
}

/// Loading softer than unloading: a press up and back down traces a loop, the labels are the
/// branches' tangents, and the object model (position in, force out) follows the sequence.
#[test]
fn a_hysteretic_object_is_softer_loading_than_unloading() {
    let s = only(Family::LawHysteresis).without_drift();
    for seed in 0..20 {
        let mut o = GeneralizedObject::random(seed, &s);
        assert!(o.is_hysteretic());
        let up: Vec<(f64, f64)> = (1..=50).map(|i| o.press(0.0, 0.1 * i as f64)).collect();
        let down: Vec<(f64, f64)> = (1..50)
            .rev()
            .map(|i| o.press(0.0, 0.1 * i as f64))
            .collect();
        // At 2.5 N, on the way down the finger is deeper (the play holds) than on the way up.
        let (x_up, k_up) = up[24];
        let (x_down, k_down) = down[24];
        assert!(x_down > x_up, "seed {seed}: {x_down} vs {x_up}");
        // Right after the reversal the tangent is the stiff one.
        assert!(down[0].1 > up[49].1 * 1.4, "seed {seed}");
        assert!(k_up > 0.0 && k_down > 0.0);
        // The object model follows the same curve: from a fresh state, advancing through the
        // loading positions gives back the loading forces.
        let mut model = GeneralizedObject::random(seed, &s);
        for (i, &(x, _)) in up.iter().enumerate() {
            let f = model.advance(0.0, 0.01, x);
            assert!(
                (f - 0.1 * (i + 1) as f64).abs() < 1e-9,
                "seed {seed} step {i}: {f}"
            );
        }
        for (i, &(x, k)) in down.iter().enumerate() {
            let f = model.advance(0.0, 0.01, x);
            assert!(
                (f - 0.1 * (49 - i) as f64).abs() < 1e-9,
                "seed {seed} down {i}: {f}"
            );
            assert!((model.stiffness_n_per_mm().unwrap() - k).abs() < 1e-9 * k);
        }
        // A probe does not move the state; reset returns to the virgin curve.
        let probe = model.probe(0.0, 0.01, 0.0);
        assert_eq!(probe, 0.0);
        model.reset();
        assert!((model.advance(0.0, 0.01, up[9].0) - 1.0).abs() < 1e-9);
    }
}
