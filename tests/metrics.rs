//! The tracking metrics on traces whose answers are known by hand.

use adaptigrip::core::metrics::{evaluate, sliding_rmse, MetricsSettings};
use adaptigrip::core::StepRecord;

fn records(errors: &[f64], period_s: f64) -> Vec<StepRecord> {
    errors
        .iter()
        .enumerate()
        .map(|(i, e)| StepRecord {
            time_s: i as f64 * period_s,
            force_n: 2.0 - e,
            target_force_n: 2.0,
            ..Default::default()
        })
        .collect()
}

fn one_second_cycles() -> MetricsSettings {
    MetricsSettings {
        cycle_s: 1.0,
        ..Default::default()
    }
}

#[test]
fn constant_error_is_its_own_asymptote_and_probes_at_once() {
    let m = evaluate(&records(&[0.5; 1000], 0.01), 0.01, &one_second_cycles());
    assert!((m.asymptotic_error_n - 0.5).abs() < 1e-12);
    assert_eq!(m.probing_time_s, 0.0);
    assert!(m.settled);
    assert!((m.rmse_n - 0.5).abs() < 1e-12);
}

#[test]
fn probing_time_is_when_the_last_bad_sample_leaves_the_window() {
    // Error 1 N for the first second, then exactly 0: the asymptote is 0, the 1-s window
    // still holds sample 99 up to sample 198, so the RMSE is in the band from sample 199 on.
    let mut errors = vec![1.0; 100];
    errors.extend(vec![0.0; 900]);
    let m = evaluate(&records(&errors, 0.01), 0.01, &one_second_cycles());
    assert_eq!(m.asymptotic_error_n, 0.0);
    assert!(
        (m.probing_time_s - 1.99).abs() < 1e-9,
        "{}",
        m.probing_time_s
    );
}

#[test]
fn band_is_seventy_percent_of_the_asymptote() {
    // 2 s of error 0.5 then 0.1 for good: the sliding RMSE over 1 s falls from 0.5 to 0.1;
    // it is within 0.7 * 0.1 of 0.1 once sqrt((n 0.25 + (100 - n) 0.01) / 100) <= 0.17,
    // i.e. once at most n = 7 samples of 0.5 remain in the window (n <= 7.875).
    let mut errors = vec![0.5; 200];
    errors.extend(vec![0.1; 1800]);
    let m = evaluate(&records(&errors, 0.01), 0.01, &one_second_cycles());
    assert!((m.asymptotic_error_n - 0.1).abs() < 1e-12);
    // Window [i - 99, i] holds 8 samples of 0.5 (indices 192..199) at i = 291: last bad one.
    assert!(
        (m.probing_time_s - 2.92).abs() < 1e-9,
        "{}",
        m.probing_time_s
    );
}

#[test]
fn sliding_rmse_grows_its_window_from_the_start() {
    let r = sliding_rmse(&[1.0, 3.0, 3.0, 3.0], 2);
    assert_eq!(r[0], 1.0);
    assert!((r[1] - 5f64.sqrt()).abs() < 1e-12);
    assert!((r[2] - 3.0).abs() < 1e-12);
    assert!((r[3] - 3.0).abs() < 1e-12);
}

#[test]
fn sliding_rmse_has_no_drift_over_long_runs() {
    let errors: Vec<f64> = (0..100_000)
        .map(|i| if i % 2 == 0 { 1e3 } else { 1e-3 })
        .collect();
    let r = sliding_rmse(&errors, 100);
    let exact = ((1e6 + 1e-6) / 2.0f64).sqrt();
    assert!((r[99_999] - exact).abs() / exact < 1e-12);
}

#[test]
fn max_force_and_overshoot() {
    let mut recs = records(&[0.0; 10], 0.01);
    recs[3].force_n = 2.7;
    recs[5].force_n = 1.0;
    let m = evaluate(&recs, 0.01, &one_second_cycles());
    assert_eq!(m.max_force_n, 2.7);
    assert!((m.overshoot_n - 0.7).abs() < 1e-12);
}

#[test]
fn a_late_burst_never_settles() {
    // 0.1 N throughout, then a 100 N burst in the very last period: the final sliding RMSE
    // (10 N) is far outside the band around the asymptote (about 0.15 N).
    let mut errors = vec![0.1; 1000];
    errors[999] = 100.0;
    let m = evaluate(&records(&errors, 0.01), 0.01, &one_second_cycles());
    assert!(!m.settled);
    assert!((m.probing_time_s - 10.0).abs() < 1e-9);
}

/// A loop held off its target (a 100 N plan the finger stays 65 N short of, as a force limit
/// or a stalled finger leaves it) has a perfectly steady sliding RMSE, and is not settled:
/// settled means the target was reached. The same steady error on a target it is small
/// against settles.
#[test]
fn a_steady_error_the_size_of_the_target_is_not_settled() {
    let held: Vec<StepRecord> = (0..1000)
        .map(|i| StepRecord {
            time_s: i as f64 * 0.01,
            force_n: 35.0,
            target_force_n: 100.0,
            ..Default::default()
        })
        .collect();
    let m = evaluate(&held, 0.01, &one_second_cycles());
    assert!((m.asymptotic_error_n - 65.0).abs() < 1e-9, "{m:?}");
    assert!(!m.settled, "{m:?}");
    assert_eq!(
        m.probing_time_s, 10.0,
        "an unsettled run probes for its whole length"
    );
    let close: Vec<StepRecord> = held
        .iter()
        .map(|r| StepRecord {
            force_n: 99.0,
            ..*r
        })
        .collect();
    let m = evaluate(&close, 0.01, &one_second_cycles());
    assert!(m.settled, "{m:?}");
}
