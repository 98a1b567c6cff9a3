//! The paper's tracking metrics (section 5), computed from traces.
//!
//! * **Sliding RMSE** at t: RMSE of F - F_d over the previous reference cycle, or over
//!   [0, t] while t is shorter than one cycle.
//! * **Asymptotic error** E: the level the sliding RMSE settles to, here the mean of the
//!   sliding RMSE over the last `settle_cycles` cycles of the run.
//! * **Probing time**: the earliest t after which the sliding RMSE stays within
//!   `probing_band` (70 %) of E: |RMSE(t') - E| <= 0.7 E for every t' >= t. If even the last
//!   sample is outside the band, the probing time is the run's duration (it never settled).
//!   The band is never narrower than `probing_floor_n`, so a noise-free run whose E is
//!   numerically zero gets a meaningful answer.

use crate::StepRecord;
use alloc::vec::Vec;

/// How the metrics are computed.
///
/// ```
/// let m = adaptigrip_core::metrics::MetricsSettings::default();
/// assert_eq!(m.cycle_s, 8.0);
/// assert_eq!(m.probing_band, 0.7);
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct MetricsSettings {
    /// Sliding-RMSE window: one reference cycle, in seconds.
    pub cycle_s: f64,
    /// Cycles at the end of the run averaged into the asymptotic error.
    pub settle_cycles: f64,
    /// Relative band around E that the sliding RMSE must stay in (the paper: 0.7).
    pub probing_band: f64,
    /// Narrowest band, in newtons.
    pub probing_floor_n: f64,
}

impl Default for MetricsSettings {
    fn default() -> Self {
        Self {
            cycle_s: 8.0,
            settle_cycles: 2.0,
            probing_band: 0.7,
            probing_floor_n: 1e-3,
        }
    }
}

/// The metrics of one run.
///
/// ```
/// use adaptigrip_core::{metrics::{evaluate, MetricsSettings}, StepRecord};
/// let records: Vec<StepRecord> = (0..100)
///     .map(|i| StepRecord { time_s: i as f64 * 0.1, force_n: 1.0, target_force_n: 1.5, ..Default::default() })
///     .collect();
/// let m = evaluate(&records, 0.1, &MetricsSettings { cycle_s: 1.0, ..Default::default() });
/// assert!((m.asymptotic_error_n - 0.5).abs() < 1e-12);
/// assert_eq!(m.probing_time_s, 0.0);
/// ```
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct TrackingMetrics {
    /// Asymptotic error E, in newtons.
    pub asymptotic_error_n: f64,
    /// Probing time, in seconds.
    pub probing_time_s: f64,
    /// Whether the sliding RMSE ended inside the probing band.
    pub settled: bool,
    /// Largest measured force, in newtons.
    pub max_force_n: f64,
    /// Largest excess of F over F_d, in newtons (0 if F never exceeded F_d).
    pub overshoot_n: f64,
    /// RMSE of F - F_d over the whole run, in newtons.
    pub rmse_n: f64,
}

/// Sliding RMSE of `errors_n` over windows of `window_steps` samples (growing from the
/// first sample until the window is full).
///
/// ```
/// let r = adaptigrip_core::metrics::sliding_rmse(&[3.0, 4.0, 0.0], 2);
/// assert_eq!(r[0], 3.0);
/// assert!((r[1] - 12.5_f64.sqrt()).abs() < 1e-12);
/// assert!((r[2] - 8.0_f64.sqrt()).abs() < 1e-12);
/// ```
pub fn sliding_rmse(errors_n: &[f64], window_steps: usize) -> Vec<f64> {
    let window = window_steps.max(1);
    let mut out = Vec::with_capacity(errors_n.len());
    // The window sum is recomputed every `window` samples so rounding cannot accumulate.
    let mut sum_sq = 0.0;
    for (i, e) in errors_n.iter().enumerate() {
        sum_sq += e * e;
        if i >= window {
            let old = errors_n[i - window];
            sum_sq -= old * old;
        }
        if i % window == 0 && i >= window {
            sum_sq = errors_n[i + 1 - window..=i].iter().map(|e| e * e).sum();
        }
        let n = (i + 1).min(window) as f64;
        out.push(libm::sqrt(sum_sq.max(0.0) / n));
    }
    out
}

/// Asymptotic error and probing time from a sliding-RMSE series sampled every `period_s`.
///
/// ```
/// use adaptigrip_core::metrics::{asymptotic_and_probing, MetricsSettings};
/// let mut rmse = vec![2.0; 10];
/// rmse.extend(vec![0.1; 90]);
/// let s = MetricsSettings { cycle_s: 1.0, ..Default::default() };
/// let (e, t, settled) = asymptotic_and_probing(&rmse, 0.1, &s);
/// assert!((e - 0.1).abs() < 1e-12);
/// assert!((t - 1.0).abs() < 1e-12);
/// assert!(settled);
/// ```
pub fn asymptotic_and_probing(
    sliding_rmse_n: &[f64],
    period_s: f64,
    settings: &MetricsSettings,
) -> (f64, f64, bool) {
    if sliding_rmse_n.is_empty() {
        return (0.0, 0.0, true);
    }
    let n = sliding_rmse_n.len();
    let tail_steps = libm::round(settings.settle_cycles * settings.cycle_s / period_s) as usize;
    let tail_steps = if tail_steps == 0 || tail_steps > n / 2 {
        (n / 2).max(1)
    } else {
        tail_steps
    };
    let tail = &sliding_rmse_n[n - tail_steps..];
    let asymptotic = tail.iter().sum::<f64>() / tail.len() as f64;
    let band = (settings.probing_band * asymptotic).max(settings.probing_floor_n);
    let last_outside = sliding_rmse_n
        .iter()
        .rposition(|r| (r - asymptotic).abs() > band || r.is_nan());
    match last_outside {
        None => (asymptotic, 0.0, true),
        Some(i) if i + 1 == n => (asymptotic, n as f64 * period_s, false),
        Some(i) => (asymptotic, (i + 1) as f64 * period_s, true),
    }
}

/// All metrics of a trace's records, taken every `period_s`.
pub fn evaluate(
    records: &[StepRecord],
    period_s: f64,
    settings: &MetricsSettings,
) -> TrackingMetrics {
    if records.is_empty() {
        return TrackingMetrics::default();
    }
    let errors: Vec<f64> = records.iter().map(StepRecord::error_n).collect();
    let window = libm::round(settings.cycle_s / period_s).max(1.0) as usize;
    let rmse = sliding_rmse(&errors, window);
    let (asymptotic_error_n, probing_time_s, settled) =
        asymptotic_and_probing(&rmse, period_s, settings);
    let max_force_n = records.iter().map(|r| r.force_n).fold(f64::MIN, f64::max);
    let overshoot_n = records
        .iter()
        .map(|r| r.force_n - r.target_force_n)
        .fold(0.0, f64::max);
    let rmse_n = libm::sqrt(errors.iter().map(|e| e * e).sum::<f64>() / errors.len() as f64);
    TrackingMetrics {
        asymptotic_error_n,
        probing_time_s,
        settled,
        max_force_n,
        overshoot_n,
        rmse_n,
    }
}
