//! (e) Estimators and controllers stay finite and bounded whatever the samples hold.

use adaptigrip::controllers::{PiSettings, StiffnessScaledPi};
use adaptigrip::core::{Controller, Sample, StiffnessEstimator, Target};
use adaptigrip::estimators::{Fixed, Lsm, LsmSettings, Oracle};
use proptest::prelude::*;

/// Any f64 a wire could deliver: ordinary values, spikes, zeros, NaN and infinities.
fn reading() -> impl Strategy<Value = f64> {
    prop_oneof![
        6 => -1.0..12.0f64,
        1 => prop_oneof![Just(f64::NAN), Just(f64::INFINITY), Just(f64::NEG_INFINITY)],
        1 => prop_oneof![Just(1e12), Just(-1e12), Just(0.0), Just(f64::MIN_POSITIVE), Just(f64::MAX)],
        1 => any::<f64>(),
    ]
}

fn samples() -> impl Strategy<Value = Vec<Sample>> {
    proptest::collection::vec((reading(), reading(), reading(), reading()), 1..300).prop_map(|v| {
        v.into_iter()
            .enumerate()
            .map(|(i, (f, x, k, ft))| Sample {
                time_s: i as f64 * 0.01,
                force_n: f,
                position_mm: x,
                tangential_force_n: ft,
                true_stiffness_n_per_mm: Some(k),
            })
            .collect()
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn lsm_estimate_is_always_finite_and_within_bounds(samples in samples()) {
        let settings = LsmSettings::default();
        let mut lsm = Lsm::new(settings).unwrap();
        for s in &samples {
            let k = lsm.update(s);
            prop_assert!(k.is_finite());
            prop_assert!(k >= settings.min_stiffness_n_per_mm && k <= settings.max_stiffness_n_per_mm, "k = {k}");
        }
    }

    #[test]
    fn oracle_and_fixed_are_always_finite_and_positive(samples in samples(), eta in 0.01..10.0f64) {
        let mut oracle = Oracle::new(eta).unwrap();
        let mut fixed = Fixed::new(eta).unwrap();
        for s in &samples {
            let k = oracle.update(s);
            prop_assert!(k.is_finite() && k > 0.0);
            prop_assert_eq!(fixed.update(s), eta);
        }
    }

    #[test]
    fn pi_command_is_always_finite_and_within_the_velocity_limit(
        samples in samples(),
        targets in proptest::collection::vec(reading(), 300),
        stiffness in proptest::collection::vec(reading(), 300),
    ) {
        let settings = PiSettings::for_period(0.01);
        let mut pi = StiffnessScaledPi::new(settings).unwrap();
        for (i, s) in samples.iter().enumerate() {
            let v = pi.update(s, &Target::now(targets[i]), stiffness[i]);
            prop_assert!(v.is_finite(), "v = {v}");
            prop_assert!(v.abs() <= settings.max_velocity_mm_s);
            prop_assert!(pi.error_sum_n().is_finite());
        }
    }

    /// LSM and PI composed on the same hostile stream: the command stays bounded.
    #[test]
    fn lsm_and_pi_together_stay_bounded(samples in samples(), target in 0.1..10.0f64) {
        let mut lsm = Lsm::new(LsmSettings::default()).unwrap();
        let mut pi = StiffnessScaledPi::new(PiSettings::for_period(0.01)).unwrap();
        for s in &samples {
            let k = lsm.update(s);
            let v = pi.update(s, &Target::now(target), k);
            prop_assert!(v.is_finite() && v.abs() <= 100.0);
        }
    }
}

#[test]
fn integrator_sum_stays_finite_under_huge_errors() {
    let mut pi = StiffnessScaledPi::new(PiSettings::for_period(0.01)).unwrap();
    for _ in 0..10_000 {
        let v = pi.update(&Sample::new(0.0, -1e300, 0.0), &Target::now(1e300), 8.0);
        assert!(v.is_finite());
    }
    assert!(pi.error_sum_n().is_finite());
}
