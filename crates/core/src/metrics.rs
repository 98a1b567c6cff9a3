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
//! * **Oscillation**: the largest periodic component of the error F − F_d over the same
//!   last `settle_cycles` cycles, at a frequency of at least `oscillation_min_hz`: the rms
//!   of the strongest spectral line of the Hann-windowed, mean-removed error (scanned at a
//!   quarter of the DFT's bin spacing). Sensor noise spreads over every frequency and puts
//!   about σ √(3/N) into one line (0.002 N for σ = 0.05 N over 16 s at 100 Hz); a loop
//!   that oscillates puts its whole oscillation there.
//! * **Settled**: the sliding RMSE ended inside the probing band, the oscillation is at
//!   most `oscillation_multiple` × the noise floor (`noise_floor_n`, never taken below
//!   0.01 N), *and* the target was reached: E is at most `reach_fraction` of the rms target
//!   over the same last cycles (or at most that noise floor). A loop held off its target (by
//!   a force limit, a stalled finger, a saturated command) has a steady sliding RMSE of the
//!   order of the target itself, and does not count as settled. A run that does not settle
//!   gets the run's length as its probing time, so an oscillating loop, whose sliding RMSE
//!   is steady from the start, can never show a short one.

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
#[cfg_attr(feature = "serde", serde(default))]
pub struct MetricsSettings {
    /// Sliding-RMSE window: one reference cycle, in seconds.
    pub cycle_s: f64,
    /// Cycles at the end of the run averaged into the asymptotic error.
    pub settle_cycles: f64,
    /// Relative band around E that the sliding RMSE must stay in (the paper: 0.7).
    pub probing_band: f64,
    /// Narrowest band, in newtons.
    pub probing_floor_n: f64,
    /// The force sensor's noise standard deviation, in newtons: the scale an oscillation
    /// is judged on.
    pub noise_floor_n: f64,
    /// The largest oscillation a settled run may have, as a multiple of
    /// max(`noise_floor_n`, 0.01 N).
    pub oscillation_multiple: f64,
    /// The lowest frequency counted as an oscillation, in Hz: slower periodic error is the
    /// plan's own (a trapezoid's ramps, a sine), which the asymptotic error already holds.
    pub oscillation_min_hz: f64,
    /// The largest asymptotic error a settled run may keep, as a fraction of the rms target
    /// over the last cycles: beyond it the target was not reached.
    pub reach_fraction: f64,
}

impl Default for MetricsSettings {
    fn default() -> Self {
        Self {
            cycle_s: 8.0,
            settle_cycles: 2.0,
            probing_band: 0.7,
            probing_floor_n: 1e-3,
            noise_floor_n: 0.02,
            oscillation_multiple: 1.0,
            oscillation_min_hz: 1.0,
            reach_fraction: 0.3,
        }
    }
}

/// The metrics of one run.
///
/// ```
/// use adaptigrip_core::{metrics::{evaluate, MetricsSettings}, StepRecord};
/// let records: Vec<StepRecord> = (0..100)
///     .map(|i| StepRecord { time_s: i as f64 * 0.1, force_n: 1.4, target_force_n: 1.5, ..Default::default() })
///     .collect();
/// let m = evaluate(&records, 0.1, &MetricsSettings { cycle_s: 1.0, ..Default::default() });
/// assert!((m.asymptotic_error_n - 0.1).abs() < 1e-12);
/// assert!(m.settled);
/// assert_eq!(m.probing_time_s, 0.0);
/// // Held a third short of the target: steady, but the target was not reached.
/// let held: Vec<StepRecord> = records.iter().map(|r| StepRecord { force_n: 1.0, ..*r }).collect();
/// let m = evaluate(&held, 0.1, &MetricsSettings { cycle_s: 1.0, ..Default::default() });
/// assert!(!m.settled);
/// ```
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct TrackingMetrics {
    /// Asymptotic error E, in newtons.
    pub asymptotic_error_n: f64,
    /// Probing time, in seconds.
    pub probing_time_s: f64,
    /// Whether the run settled: the sliding RMSE ended inside the probing band and the
    /// oscillation is within its limit (module documentation).
    pub settled: bool,
    /// The rms of the error's largest periodic component above `oscillation_min_hz` over
    /// the last cycles, in newtons.
    pub oscillation_n: f64,
    /// The frequency of that component, in Hz.
    pub oscillation_hz: f64,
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
    let tail_steps = tail_length(n, period_s, settings);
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

/// The samples at the end of a run of `n` that the asymptotic error averages: the last
/// `settle_cycles` cycles, or half the run when that is longer than half.
fn tail_length(n: usize, period_s: f64, settings: &MetricsSettings) -> usize {
    let tail_steps = libm::round(settings.settle_cycles * settings.cycle_s / period_s) as usize;
    if tail_steps == 0 || tail_steps > n / 2 {
        (n / 2).max(1)
    } else {
        tail_steps
    }
}

/// The largest periodic component of `errors_n` (sampled every `period_s`) at `min_hz` or
/// above: (its rms in N, its frequency in Hz); (0, 0) for fewer than 8 samples, and
/// (∞, 0) if a sample is not finite.
///
/// The mean is removed, a Hann window applied, and the DFT evaluated (Goertzel's
/// recurrence) on a grid of a quarter of the bin spacing from `min_hz` to the Nyquist
/// frequency; a line's amplitude is 2|X(f)| / Σw. Written here because the core runs
/// without `std` and one scan of a few thousand frequencies over one tail per run needs no
/// FFT library.
///
/// ```
/// use adaptigrip_core::metrics::oscillation;
/// let e: Vec<f64> = (0..1600).map(|i| 0.3 * (std::f64::consts::TAU * 7.0 * i as f64 * 0.01).sin()).collect();
/// let (rms, hz) = oscillation(&e, 0.01, 1.0);
/// assert!((rms - 0.3 / 2f64.sqrt()).abs() < 0.01 && (hz - 7.0).abs() < 0.05, "{rms} {hz}");
/// ```
pub fn oscillation(errors_n: &[f64], period_s: f64, min_hz: f64) -> (f64, f64) {
    let n = errors_n.len();
    if n < 8 || period_s.is_nan() || period_s <= 0.0 {
        return (0.0, 0.0);
    }
    if errors_n.iter().any(|e| !e.is_finite()) {
        return (f64::INFINITY, 0.0);
    }
    let mean = errors_n.iter().sum::<f64>() / n as f64;
    let window =
        |i: usize| 0.5 - 0.5 * libm::cos(core::f64::consts::TAU * i as f64 / (n - 1) as f64);
    let mut window_sum = 0.0;
    let windowed: Vec<f64> = errors_n
        .iter()
        .enumerate()
        .map(|(i, e)| {
            let w = window(i);
            window_sum += w;
            (e - mean) * w
        })
        .collect();
    let duration_s = n as f64 * period_s;
    let nyquist_hz = 0.5 / period_s;
    let step_hz = 0.25 / duration_s;
    let mut best = (0.0, 0.0);
    let mut f = min_hz.max(step_hz);
    while f < nyquist_hz {
        let omega = core::f64::consts::TAU * f * period_s;
        let coefficient = 2.0 * libm::cos(omega);
        let (mut s1, mut s2) = (0.0, 0.0);
        for x in &windowed {
            let s0 = x + coefficient * s1 - s2;
            s2 = s1;
            s1 = s0;
        }
        let power = s1 * s1 + s2 * s2 - coefficient * s1 * s2;
        let amplitude = 2.0 * libm::sqrt(power.max(0.0)) / window_sum;
        if amplitude > best.0 {
            best = (amplitude, f);
        }
        f += step_hz;
    }
    (best.0 / core::f64::consts::SQRT_2, best.1)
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
    let (asymptotic_error_n, mut probing_time_s, mut settled) =
        asymptotic_and_probing(&rmse, period_s, settings);
    let tail_steps = tail_length(errors.len(), period_s, settings);
    let (oscillation_n, oscillation_hz) = oscillation(
        &errors[errors.len() - tail_steps..],
        period_s,
        settings.oscillation_min_hz,
    );
    let floor_n = settings.noise_floor_n.max(0.01);
    let limit_n = settings.oscillation_multiple * floor_n;
    if oscillation_n.is_nan() || oscillation_n > limit_n {
        settled = false;
    }
    // The target reached: a steady error the size of the target is a loop held off it.
    let tail = &records[records.len() - tail_steps..];
    let target_rms_n = libm::sqrt(
        tail.iter()
            .map(|r| r.target_force_n * r.target_force_n)
            .sum::<f64>()
            / tail.len().max(1) as f64,
    );
    let reached = asymptotic_error_n <= (settings.reach_fraction * target_rms_n).max(floor_n);
    if !reached {
        settled = false;
    }
    if !settled {
        probing_time_s = errors.len() as f64 * period_s;
    }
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
        oscillation_n,
        oscillation_hz,
        max_force_n,
        overshoot_n,
        rmse_n,
    }
}
