//! The Kalman stiffness estimator: convergence, tracking, drift, robustness and properties.

use adaptigrip_core::{Sample, StiffnessEstimator};
use adaptigrip_estimators::{Kalman, KalmanSettings};

/// Control period, in seconds.
const PERIOD_S: f64 = 0.01;

fn kalman() -> Kalman {
    Kalman::new(KalmanSettings::default()).unwrap()
}

/// SplitMix64 with Box–Muller: reproducible Gaussian noise without a dependency.
struct Noise(u64);

impl Noise {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1_u64 << 53) as f64
    }

    fn gaussian(&mut self) -> f64 {
        let u1 = self.uniform().max(1e-300);
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
    }
}

/// A loading profile with a varying rate: a rising trend with a wobble, in N.
fn wobbly_loading_n(t_s: f64) -> f64 {
    1.0 + 1.25 * t_s + 0.5 * (2.0 * std::f64::consts::PI * t_s).sin()
}

/// A triangle between 1 and 6 N: up in `rise_s`, down in `fall_s`, in N.
fn triangle_n(t_s: f64, rise_s: f64, fall_s: f64) -> f64 {
    let u = t_s % (rise_s + fall_s);
    if u < rise_s {
        1.0 + 5.0 * u / rise_s
    } else {
        6.0 - 5.0 * (u - rise_s) / fall_s
    }
}

/// Feeds F = k x (x = F / k) along `force_n(t)` for `steps` periods; returns the last k̂.
fn run_linear(e: &mut Kalman, k: f64, steps: usize, force_n: impl Fn(f64) -> f64) -> f64 {
    let mut estimate = 0.0;
    for i in 0..steps {
        let t = i as f64 * PERIOD_S;
        let f = force_n(t);
        estimate = e.update(&Sample::new(t, f, f / k));
    }
    estimate
}

mod behaviour {
    use super::*;

    #[test]
    fn converges_on_linear_objects_within_one_percent() {
        for k in [0.05, 0.5, 8.0] {
            let mut e = kalman();
            let estimate = run_linear(&mut e, k, 400, wobbly_loading_n);
            assert!(
                (estimate / k - 1.0).abs() < 0.01,
                "k = {k}: estimate {estimate}"
            );
        }
    }

    #[test]
    fn converges_with_sensor_noise_after_a_loading_ramp() {
        // The benchmark's ramp (1 -> 6 N in 2 s) after a short hold, on k = 1 N/mm, with
        // 0.02 N force noise and a 0.001 mm encoder quantum.
        let k = 1.0;
        for seed in 0..20 {
            let mut noise = Noise(seed);
            let mut e = kalman();
            let mut estimate = 0.0;
            for i in 0..250 {
                let t = i as f64 * PERIOD_S;
                let f = if t < 0.5 { 1.0 } else { 1.0 + 2.5 * (t - 0.5) };
                let x = ((f / k) / 0.001).round() * 0.001;
                estimate = e.update(&Sample::new(t, f + 0.02 * noise.gaussian(), x));
            }
            assert!(
                (estimate / k - 1.0).abs() < 0.10,
                "seed {seed}: estimate {estimate}"
            );
        }
    }

    #[test]
    fn tracks_a_stiffness_step_during_loading() {
        // k jumps from 1 to 2 N/mm at t = 3 s while the force keeps cycling at 2.5 N/s.
        let mut e = kalman();
        let (mut x, mut last_f) = (1.0, 1.0);
        for i in 0..1000 {
            let t = i as f64 * PERIOD_S;
            let k = if t < 3.0 { 1.0 } else { 2.0 };
            let f = triangle_n(t, 2.0, 2.0);
            x += (f - last_f) / k;
            last_f = f;
            let estimate = e.update(&Sample::new(t, f, x));
            if (2.5..3.0).contains(&t) {
                assert!((estimate - 1.0).abs() < 0.01, "t = {t}: {estimate}");
            }
            if t >= 4.0 {
                assert!((estimate - 2.0).abs() < 0.02, "t = {t}: {estimate}");
            }
        }
    }

    #[test]
    fn tracks_a_stiffness_rising_during_loading() {
        // k rises linearly from 1 to 2 N/mm between t = 2 and 4 s during the cycling.
        let mut e = kalman();
        let (mut x, mut last_f) = (1.0, 1.0);
        for i in 0..800 {
            let t = i as f64 * PERIOD_S;
            let k = 1.0 + ((t - 2.0) / 2.0).clamp(0.0, 1.0);
            let f = triangle_n(t, 2.0, 2.0);
            x += (f - last_f) / k;
            last_f = f;
            let estimate = e.update(&Sample::new(t, f, x));
            if t >= 1.0 {
                assert!(
                    (estimate / k - 1.0).abs() < 0.10,
                    "t = {t}: k {k}, estimate {estimate}"
                );
            }
            if t >= 5.0 {
                assert!((estimate - 2.0).abs() < 0.02, "t = {t}: {estimate}");
            }
        }
    }

    #[test]
    fn estimates_stiffness_and_drift_together() {
        // x = F / k + d i: a constant creep of d mm per period (0.1 mm/s = 0.001 mm per
        // period is 16 % of the loading motion), with the force cycling up at 2.5 N/s and
        // down at 1.25 N/s. Without the drift state k̂ would be off by about that much.
        let k = 4.0;
        for drift in [0.001, -0.0005] {
            let mut e = kalman();
            let mut estimate = 0.0;
            for i in 0..2000 {
                let t = i as f64 * PERIOD_S;
                let f = triangle_n(t, 2.0, 4.0);
                estimate = e.update(&Sample::new(t, f, f / k + drift * i as f64));
            }
            assert!(
                (estimate / k - 1.0).abs() < 0.01,
                "d {drift}: estimate {estimate}"
            );
            let d = e.drift_mm_per_period();
            assert!(
                (d / drift - 1.0).abs() < 0.1,
                "d {drift}: drift estimate {d}"
            );
        }
    }

    #[test]
    fn holds_while_the_force_does_not_change() {
        let mut e = kalman();
        run_linear(&mut e, 2.0, 300, wobbly_loading_n);
        let (f, x) = (wobbly_loading_n(2.99), wobbly_loading_n(2.99) / 2.0);
        // Let the smoother settle on the constant force...
        for i in 0..50 {
            e.update(&Sample::new(3.0 + i as f64 * PERIOD_S, f, x));
        }
        let before = e.estimate_n_per_mm();
        assert!((before / 2.0 - 1.0).abs() < 0.01);
        // ...then the finger creeps at constant force: drift or no contact, not stiffness.
        for i in 0..300 {
            let k = e.update(&Sample::new(
                3.5 + i as f64 * PERIOD_S,
                f,
                x + 0.01 * i as f64,
            ));
            assert_eq!(k, before);
        }
    }

    #[test]
    fn clamps_objects_outside_the_range() {
        // Stiffer than the clamp range: increments look like spikes at first, but a long
        // streak of them is let through, and the estimate saturates near the bound.
        let mut stiff = kalman();
        let k = run_linear(&mut stiff, 100.0, 400, wobbly_loading_n);
        assert!((7.5..=8.0).contains(&k), "{k}");
        let mut soft = kalman();
        let k = run_linear(&mut soft, 0.001, 400, wobbly_loading_n);
        assert!((0.05..=0.055).contains(&k), "{k}");
    }

    #[test]
    fn raw_increments_without_smoothing_also_converge() {
        let settings = KalmanSettings {
            smoothing: 1.0,
            ..Default::default()
        };
        let mut e = Kalman::new(settings).unwrap();
        let estimate = run_linear(&mut e, 0.5, 400, wobbly_loading_n);
        assert!((estimate / 0.5 - 1.0).abs() < 0.01, "estimate {estimate}");
    }

    #[test]
    fn reset_forgets() {
        let mut e = kalman();
        run_linear(&mut e, 4.0, 400, wobbly_loading_n);
        e.reset();
        let fresh = kalman();
        assert_eq!(e.estimate_n_per_mm(), 1.0);
        assert_eq!(e.covariance(), fresh.covariance());
        assert_eq!(e.drift_mm_per_period(), 0.0);
    }
}

mod robustness {
    use super::*;

    fn converged(k: f64) -> Kalman {
        let mut e = kalman();
        run_linear(&mut e, k, 300, wobbly_loading_n);
        e
    }

    #[test]
    fn ignores_non_finite_samples_entirely() {
        let mut e = converged(2.0);
        let untouched = e.clone();
        let bad = [
            Sample::new(3.0, f64::NAN, 1.0),
            Sample::new(3.0, 1.0, f64::NAN),
            Sample::new(3.0, f64::INFINITY, 1.0),
            Sample::new(3.0, 1.0, f64::NEG_INFINITY),
        ];
        for s in &bad {
            assert_eq!(e.update(s), untouched.estimate_n_per_mm());
            assert_eq!(e.covariance(), untouched.covariance());
            assert_eq!(e.compliance_mm_per_n(), untouched.compliance_mm_per_n());
            assert_eq!(e.drift_mm_per_period(), untouched.drift_mm_per_period());
        }
        // Carrying on, it behaves as if the bad samples never came.
        let mut reference = untouched;
        for i in 300..400 {
            let t = i as f64 * PERIOD_S;
            let f = wobbly_loading_n(t);
            let s = Sample::new(t, f, f / 2.0);
            assert_eq!(e.update(&s), reference.update(&s));
        }
    }

    /// Loads k = 1 with force noise, puts `corrupt` on samples 300.. (for `len` samples),
    /// and returns every estimate after the corruption started.
    fn with_corruption(corrupt: impl Fn(Sample) -> Sample, len: usize) -> Vec<f64> {
        let mut noise = Noise(7);
        let mut e = kalman();
        let mut after = Vec::new();
        for i in 0..600 {
            let t = i as f64 * PERIOD_S;
            let f = triangle_n(t, 2.0, 2.0);
            let mut s = Sample::new(t, f + 0.02 * noise.gaussian(), (f / 0.001).round() * 0.001);
            if (300..300 + len).contains(&i) {
                s = corrupt(s);
            }
            let k = e.update(&s);
            if i >= 300 {
                after.push(k);
            }
        }
        after
    }

    fn assert_unpoisoned(estimates: &[f64]) {
        for (i, k) in estimates.iter().enumerate() {
            assert!((k - 1.0).abs() < 0.15, "{i} periods after the spike: {k}");
        }
    }

    #[test]
    fn a_force_spike_does_not_poison_the_state() {
        for spike in [1e6, -1e6, 1e12, 50.0, f64::MAX] {
            let estimates = with_corruption(
                |mut s| {
                    s.force_n += spike;
                    s
                },
                1,
            );
            assert_unpoisoned(&estimates);
        }
    }

    #[test]
    fn a_position_spike_does_not_poison_the_state() {
        for spike in [1e6, -1e3, 5.0] {
            let estimates = with_corruption(
                |mut s| {
                    s.position_mm += spike;
                    s
                },
                1,
            );
            assert_unpoisoned(&estimates);
        }
    }

    #[test]
    fn a_burst_of_spikes_does_not_poison_the_state() {
        let estimates = with_corruption(
            |mut s| {
                s.force_n = 1e6;
                s
            },
            5,
        );
        assert_unpoisoned(&estimates);
    }

    #[test]
    fn a_burst_of_zeros_does_not_poison_the_state() {
        // A sensor dropout that reads 0 for a few periods.
        let estimates = with_corruption(
            |mut s| {
                s.force_n = 0.0;
                s
            },
            3,
        );
        assert_unpoisoned(&estimates);
    }

    #[test]
    fn huge_finite_values_keep_the_output_in_range() {
        let mut e = kalman();
        let extremes = [f64::MAX, -f64::MAX, 1e300, -1e300, f64::MIN_POSITIVE, 0.0];
        for (i, &f) in extremes.iter().enumerate() {
            for &x in &extremes {
                let k = e.update(&Sample::new(i as f64, f, x));
                assert!(k.is_finite() && (0.05..=8.0).contains(&k), "{f}, {x}: {k}");
                let p = e.covariance();
                assert!(p.iter().flatten().all(|v| v.is_finite()));
                assert!(p[0][0] > 0.0 && p[1][1] > 0.0);
                assert!(p[0][0] * p[1][1] - p[0][1] * p[1][0] > 0.0);
            }
        }
        // And it still learns afterwards.
        e.reset();
        let estimate = run_linear(&mut e, 3.0, 400, wobbly_loading_n);
        assert!((estimate / 3.0 - 1.0).abs() < 0.01);
    }

    #[test]
    fn settings_are_validated_by_name() {
        let d = KalmanSettings::default();
        let cases = [
            (
                KalmanSettings {
                    initial_stiffness_n_per_mm: 10.0,
                    ..d
                },
                "initial_stiffness_n_per_mm",
            ),
            (
                KalmanSettings {
                    initial_relative_uncertainty: 0.0,
                    ..d
                },
                "initial_relative_uncertainty",
            ),
            (
                KalmanSettings {
                    compliance_process_noise_per_period: -1.0,
                    ..d
                },
                "compliance_process_noise_per_period",
            ),
            (
                KalmanSettings {
                    compliance_process_noise_per_n: f64::NAN,
                    ..d
                },
                "compliance_process_noise_per_n",
            ),
            (
                KalmanSettings {
                    initial_drift_uncertainty_mm_per_period: f64::INFINITY,
                    ..d
                },
                "initial_drift_uncertainty_mm_per_period",
            ),
            (
                KalmanSettings {
                    drift_process_noise_mm_per_period: -1e-6,
                    ..d
                },
                "drift_process_noise_mm_per_period",
            ),
            (
                KalmanSettings {
                    position_noise_mm: f64::NAN,
                    ..d
                },
                "position_noise_mm",
            ),
            (
                KalmanSettings {
                    force_noise_n: -0.02,
                    ..d
                },
                "force_noise_n",
            ),
            (
                KalmanSettings {
                    min_stiffness_n_per_mm: 0.0,
                    ..d
                },
                "min_stiffness_n_per_mm",
            ),
            (
                KalmanSettings {
                    max_stiffness_n_per_mm: 0.01,
                    ..d
                },
                "max_stiffness_n_per_mm",
            ),
            (
                KalmanSettings {
                    min_force_change_n: -0.01,
                    ..d
                },
                "min_force_change_n",
            ),
            (
                KalmanSettings {
                    smoothing: 1.5,
                    ..d
                },
                "smoothing",
            ),
            (
                KalmanSettings {
                    innovation_gate: 0.0,
                    ..d
                },
                "innovation_gate",
            ),
            (
                KalmanSettings {
                    max_rejected_periods: 0,
                    ..d
                },
                "max_rejected_periods",
            ),
        ];
        for (settings, name) in cases {
            let message = Kalman::new(settings).unwrap_err().to_string();
            assert!(message.contains(name), "{name}: {message}");
        }
    }
}

mod properties {
    use super::*;
    use proptest::prelude::*;

    /// Ordinary readings and every kind of garbage a sensor or link can produce.
    fn reading() -> impl Strategy<Value = f64> {
        prop_oneof![
            4 => -1.0..10.0_f64,
            1 => Just(f64::NAN),
            1 => Just(f64::INFINITY),
            1 => Just(f64::NEG_INFINITY),
            1 => Just(1e12),
            1 => Just(-1e12),
            1 => Just(0.0),
            1 => Just(f64::MAX),
            1 => Just(f64::MIN),
            1 => Just(f64::MIN_POSITIVE),
        ]
    }

    fn settings() -> impl Strategy<Value = KalmanSettings> {
        (
            prop::sample::select(vec![0.1, 1.0]),
            prop::sample::select(vec![0.0, 0.02]),
        )
            .prop_map(|(smoothing, force_noise_n)| KalmanSettings {
                smoothing,
                force_noise_n,
                ..Default::default()
            })
    }

    /// A loading profile: segments of constant rate (|rate| 0.02..0.1 N per period, 10..80
    /// periods each), reflected to stay within 0.1..10 N.
    fn loading_profile() -> impl Strategy<Value = Vec<(f64, usize)>> {
        prop::collection::vec(
            (prop_oneof![0.02..0.1_f64, -0.1..-0.02_f64], 10_usize..80),
            5..20,
        )
    }

    proptest! {
        #[test]
        fn every_output_is_finite_positive_and_clamped(
            settings in settings(),
            samples in prop::collection::vec((reading(), reading()), 1..300),
        ) {
            let mut e = Kalman::new(settings).unwrap();
            for (i, &(force_n, position_mm)) in samples.iter().enumerate() {
                let k = e.update(&Sample::new(i as f64 * PERIOD_S, force_n, position_mm));
                prop_assert!(k.is_finite() && k > 0.0, "{}: {}", i, k);
                prop_assert!((0.05..=8.0).contains(&k), "{}: {}", i, k);
                prop_assert!(e.covariance().iter().flatten().all(|v| v.is_finite()));
            }
        }

        #[test]
        fn converges_to_any_linear_stiffness_on_any_loading(
            ln_k in (0.05_f64).ln()..(8.0_f64).ln(),
            profile in loading_profile(),
        ) {
            let k = ln_k.exp();
            let mut e = kalman();
            let (mut f, mut estimate, mut i) = (1.0_f64, 0.0, 0);
            for &(rate, periods) in &profile {
                let mut rate = rate;
                for _ in 0..periods {
                    if !(0.1..=10.0).contains(&(f + rate)) {
                        rate = -rate;
                    }
                    f += rate;
                    estimate = e.update(&Sample::new(i as f64 * PERIOD_S, f, f / k));
                    i += 1;
                }
            }
            prop_assert!((estimate / k - 1.0).abs() < 0.05, "k {}: estimate {}", k, estimate);
        }
    }
}
