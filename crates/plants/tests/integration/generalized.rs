//! The generalized-stiffness object, its generator and the open-loop sequences.

use adaptigrip_plants::{
    generate_sequence, GeneralizedObject, GeneratorSettings, ObjectModel, MAX_MODEL_FORCE_N,
};
use proptest::prelude::*;

use crate::relative;

fn objects(count: u64) -> impl Iterator<Item = GeneralizedObject> {
    (0..count).map(|seed| GeneralizedObject::random(seed, &GeneratorSettings::default()))
}

#[test]
fn same_seed_same_object_different_seed_different() {
    let s = GeneratorSettings::default();
    assert_eq!(
        GeneralizedObject::random(9, &s),
        GeneralizedObject::random(9, &s)
    );
    assert_ne!(
        GeneralizedObject::random(9, &s),
        GeneralizedObject::random(10, &s)
    );
    let (a, b) = (generate_sequence(9, &s), generate_sequence(9, &s));
    assert_eq!(a, b);
    let c = generate_sequence(10, &s);
    assert_ne!(a.force_n, c.force_n);
    assert_ne!(a.stiffness_n_per_mm, c.stiffness_n_per_mm);
}

#[test]
fn stiffness_stays_in_bounds_and_drift_bound() {
    let s = GeneratorSettings::default();
    for object in objects(200) {
        for ti in 0..=160 {
            let t = ti as f64 * 0.5; // 0..80 s, past the generated 20 s
            for fi in 0..=60 {
                let f = fi as f64 * 0.2; // 0..12 N, past the last characteristic point
                let k = object.stiffness_at(t, f);
                let k0 = object.base_stiffness_at(f);
                assert!((0.05..=8.0).contains(&k), "{k}");
                assert!((k - k0).abs() / k0 <= s.stiffness_drift + 1e-12);
            }
        }
    }
}

#[test]
fn stiffness_drifts_slowly() {
    let mut largest_drift: f64 = 0.0;
    for object in objects(50) {
        for step in 0..8000 {
            let t = step as f64 * 0.01;
            let (a, b) = (
                object.stiffness_at(t, 3.0),
                object.stiffness_at(t + 0.01, 3.0),
            );
            assert!(relative(b, a) < 0.0052, "{}", relative(b, a));
            largest_drift = largest_drift.max(relative(a, object.base_stiffness_at(3.0)));
        }
    }
    assert!(largest_drift > 0.1, "the drift is visible: {largest_drift}");
}

#[test]
fn zero_force_drift_is_bounded_and_slow() {
    for object in objects(100) {
        let scale = object.deformation_scale_mm();
        assert!(scale > 10.0 / 8.0 - 1e-9 && scale < 10.0 / 0.05 + 1e-9);
        assert_eq!(object.zero_force_drift_mm(0.0), 0.0);
        let mut previous = 0.0;
        for step in 1..8000 {
            let c = object.zero_force_drift_mm(step as f64 * 0.01);
            assert!(c >= -0.02 * scale - 1e-12 && c <= 0.04 * scale + 1e-12);
            // smoothstep over 2.5 s: at most 1.5 * 0.06 * scale * 0.01 / 2.5 per period
            assert!((c - previous).abs() <= 3.6e-4 * scale + 1e-12);
            previous = c;
        }
    }
}

#[test]
fn round_trip_force_position_force() {
    let mut rng_state = 12345_u64;
    let mut next = || {
        rng_state = rng_state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (rng_state >> 11) as f64 / (1u64 << 53) as f64
    };
    for object in objects(200) {
        for _ in 0..200 {
            let t = next() * 40.0;
            let f = next() * 10.0;
            let x = object.position_at(t, f);
            let back = object.force_at(t, x);
            assert!(
                (back - f).abs() <= 1e-9 * f.max(1.0),
                "{f} -> {x} -> {back}"
            );
        }
        // Exactly at the characteristic points and beyond the last.
        for f in [0.0, 2.5, 5.0, 7.5, 10.0, 12.0] {
            let back = object.force_at(3.0, object.position_at(3.0, f));
            assert!((back - f).abs() <= 1e-9 * f.max(1.0));
        }
    }
}

#[test]
fn position_is_increasing_in_force() {
    for object in objects(100) {
        for t in [0.0, 7.3, 19.9, 55.0] {
            let mut previous = object.position_at(t, 0.0);
            assert_eq!(previous, object.zero_force_drift_mm(t));
            for i in 1..=1200 {
                let x = object.position_at(t, i as f64 * 0.01);
                assert!(x > previous);
                previous = x;
            }
        }
    }
}

#[test]
fn probed_stiffness_matches_analytic() {
    let delta = 1e-6;
    for object in objects(100) {
        for t in [0.0, 4.2, 13.7] {
            for i in 1..100 {
                let f = i as f64 * 0.1;
                let x = object.position_at(t, f);
                let slope = (object.force_at(t, x + delta) - object.force_at(t, x)) / delta;
                let k = object.stiffness_at(t, f);
                assert!(relative(slope, k) < 1e-4, "t {t} F {f}: {slope} vs {k}");
            }
        }
    }
}

#[test]
fn object_model_reports_the_tangent() {
    let mut object = GeneralizedObject::random(2, &GeneratorSettings::default());
    let x = object.position_at(1.0, 4.0);
    let f = object.advance(1.0, 0.01, x);
    assert!((f - 4.0).abs() < 1e-9);
    assert_eq!(
        object.stiffness_n_per_mm(),
        Some(object.stiffness_at(1.0, f))
    );
    assert_eq!(object.probe(1.0, 0.01, x), f);
    // Out of contact: the stiffness at F = 0+.
    object.advance(2.0, 0.01, object.zero_force_drift_mm(2.0) - 1.0);
    assert_eq!(
        object.stiffness_n_per_mm(),
        Some(object.stiffness_at(2.0, 0.0))
    );
    object.reset();
    assert_eq!(
        object.stiffness_n_per_mm(),
        Some(object.stiffness_at(0.0, 0.0))
    );
}

#[test]
fn without_drift_is_time_invariant_with_the_same_base() {
    let s = GeneratorSettings::default();
    let (drifting, still) = (
        GeneralizedObject::random(4, &s),
        GeneralizedObject::random(4, &s.without_drift()),
    );
    for t in [0.0, 3.0, 17.0, 70.0] {
        assert_eq!(still.zero_force_drift_mm(t), 0.0);
        for f in [0.0, 1.0, 6.0, 11.0] {
            assert_eq!(still.stiffness_at(t, f), drifting.base_stiffness_at(f));
        }
    }
    let (a, b) = (
        generate_sequence(4, &s),
        generate_sequence(4, &s.without_drift()),
    );
    assert_eq!(a.force_n, b.force_n);
    assert_ne!(a.position_mm, b.position_mm);
}

#[test]
fn open_loop_sequence_follows_the_protocol() {
    let s = GeneratorSettings::default();
    let mut bins = [0usize; 5];
    let mut total = 0;
    for seed in 0..200 {
        let seq = generate_sequence(seed, &s);
        assert_eq!(seq.len(), 2000);
        assert_eq!(seq.period_s, 0.01);
        assert_eq!(seq.force_n[0], 0.1);
        let object = GeneralizedObject::random(seed, &s);
        for (i, &f) in seq.force_n.iter().enumerate() {
            assert!((0.1..=10.0).contains(&f), "{f}");
            let t = seq.time_s(i);
            assert_eq!(seq.position_mm[i], object.position_at(t, f));
            assert_eq!(seq.stiffness_n_per_mm[i], object.stiffness_at(t, f));
            bins[(((f - 0.1) / 9.9 * 5.0) as usize).min(4)] += 1;
            total += 1;
        }
        for w in seq.force_n.windows(2) {
            assert!((w[1] - w[0]).abs() <= 20.0 * 0.01 + 1e-12);
        }
    }
    // Roughly uniform on 0.1..10 N: each fifth holds 15..26 % of the samples (the lowest
    // is the fullest: every sequence starts at 0.1 N).
    for count in bins {
        let share = count as f64 / total as f64;
        assert!((0.15..0.26).contains(&share), "{bins:?}");
    }
}

#[test]
fn non_finite_inputs_give_finite_outputs() {
    let object = GeneralizedObject::random(1, &GeneratorSettings::default());
    assert_eq!(object.force_at(1.0, f64::NAN), 0.0);
    assert_eq!(object.force_at(1.0, f64::NEG_INFINITY), 0.0);
    assert_eq!(object.force_at(1.0, f64::INFINITY), MAX_MODEL_FORCE_N);
    assert_eq!(object.force_at(1.0, f64::MAX), MAX_MODEL_FORCE_N);
    assert_eq!(object.force_at(f64::NAN, 1.0), object.force_at(0.0, 1.0));
    assert_eq!(
        object.position_at(1.0, f64::NAN),
        object.zero_force_drift_mm(1.0)
    );
    assert!(object.position_at(f64::INFINITY, f64::INFINITY).is_finite());
    assert!(object.stiffness_at(f64::NAN, f64::NAN).is_finite());
    assert_eq!(
        object.stiffness_at(-1.0, -5.0),
        object.stiffness_at(0.0, 0.0)
    );
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    #[test]
    fn never_nan(
        seed in 0u64..1000,
        t in prop_oneof![-1e3f64..1e3, any::<f64>()],
        x in prop_oneof![-50f64..250.0, any::<f64>()],
        f in prop_oneof![-5f64..20.0, any::<f64>()],
    ) {
        let object = GeneralizedObject::random(seed, &GeneratorSettings::default());
        let force = object.force_at(t, x);
        prop_assert!(force.is_finite() && force >= 0.0);
        prop_assert!(object.position_at(t, f).is_finite());
        let k = object.stiffness_at(t, f);
        prop_assert!(k.is_finite() && k > 0.0);
    }
}
