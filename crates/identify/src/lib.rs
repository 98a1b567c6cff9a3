#![doc = include_str!("../README.md")]
//!
//! # Method
//!
//! Every figure is a least-squares fit of a model the simulator also uses
//! (`adaptigrip-plants`), profiled over its parameter:
//!
//! * **Period and jitter**: the median and the standard deviation of the sample spacing.
//! * **Velocity lag** τ_v: the encoder's increments against the commanded velocity held over
//!   each period through a first-order velocity loop (with a fitted gain), for τ_v on a grid.
//! * **Sensor delay δ, bandwidth and backlash b**: after contact, the force reading against
//!   the finger position, where the finger is the encoder through a play operator of width b,
//!   passed through a first-order low-pass of time constant τ_f and delayed by δ. The
//!   object's law is unknown and nonlinear, so the fit is affine (F = k x + c) in each
//!   1-second window, with its own k and c: the rig's lag is what all windows share. The
//!   grid is searched coarse, then fine, alternating with b.
//! * **Noise**: the residual of that fit is the white sensor noise plus a smooth model
//!   error, so σ² is half the mean squared difference of consecutive residuals.
//!
//! **What to record.** The sensor fit assumes the force follows the finger's position
//! (an elastic object, possibly nonlinear: a calibration spring, a rubber block, a rigid
//! part through the fingertip pad). On a viscoelastic object the force also depends on the
//! rate, which looks like a lag and biases the delay and the bandwidth; on a plastic one
//! it does not follow the position back. `simulate --identify` and `run --identify` add a
//! relay experiment after contact that excites the rig at several rates.
//!
//! **Uncertainties** are one-σ profile-likelihood half-widths: the range of the parameter
//! over which the fit's sum of squares rises by at most σ² (the residual variance), the
//! other parameters refitted. A recording with little excitation (a slow plan, no
//! `--identify` steps) gives wide ones, and the delay and the filter then trade off (both
//! look like a lag). The noise's is its sampling error, σ/√(2n).

use adaptigrip_core::lag::low_pass_step;
use adaptigrip_core::StepRecord;
use adaptigrip_plants::Conditions;
use serde::Serialize;

/// A recorded run: one entry per control period.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct Recording {
    /// Sample time, in seconds (increasing).
    pub time_s: Vec<f64>,
    /// The force reading, in newtons.
    pub force_n: Vec<f64>,
    /// The encoder position, in millimetres.
    pub position_mm: Vec<f64>,
    /// The velocity commanded after each sample, in mm/s (held until the next).
    pub velocity_command_mm_s: Vec<f64>,
}

impl From<&[StepRecord]> for Recording {
    /// The columns of a closed loop's trace (`Trace::records`).
    fn from(records: &[StepRecord]) -> Self {
        Self {
            time_s: records.iter().map(|r| r.time_s).collect(),
            force_n: records.iter().map(|r| r.force_n).collect(),
            position_mm: records.iter().map(|r| r.position_mm).collect(),
            velocity_command_mm_s: records.iter().map(|r| r.velocity_command_mm_s).collect(),
        }
    }
}

/// A value and its one-σ uncertainty.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Estimate {
    /// The identified value.
    pub value: f64,
    /// Its one-σ uncertainty (same unit).
    pub uncertainty: f64,
}

/// What [`identify`] found.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Identified {
    /// The median control period, in seconds.
    pub period_s: f64,
    /// Samples in the recording.
    pub samples: usize,
    /// Samples from contact on (what the sensor fit used).
    pub contact_samples: usize,
    /// How late the force reading is, in seconds.
    pub force_delay_s: Estimate,
    /// The sensor's low-pass corner, in Hz (0: no filter found; its uncertainty is then 0,
    /// and [`filter_time_constant_s`](Self::filter_time_constant_s) says how fast a filter
    /// could be and go unseen).
    pub force_bandwidth_hz: Estimate,
    /// The sensor filter's time constant τ_f = 1/(2π · bandwidth), in seconds: the
    /// parameter the fit works in, well defined where no filter is found (0 ± σ).
    pub filter_time_constant_s: Estimate,
    /// The sensor's white-noise standard deviation, in newtons.
    pub force_noise_n: Estimate,
    /// The drive's backlash, in millimetres.
    pub backlash_mm: Estimate,
    /// The velocity loop's time constant, in seconds.
    pub velocity_lag_s: Estimate,
    /// The control period's standard deviation, in seconds.
    pub period_jitter_s: Estimate,
}

/// Why a recording cannot be identified.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum IdentifyError {
    /// The columns have different lengths.
    #[error("the recording's columns have different lengths (time {time}, force {force}, position {position}, velocity {velocity})")]
    Lengths {
        /// Entries of each column.
        time: usize,
        /// Force entries.
        force: usize,
        /// Position entries.
        position: usize,
        /// Velocity entries.
        velocity: usize,
    },
    /// Too few samples.
    #[error("{samples} samples from contact on; identification needs at least {needed} (several seconds of a run)")]
    TooShort {
        /// Samples available.
        samples: usize,
        /// Samples needed.
        needed: usize,
    },
    /// A value is not finite.
    #[error("row {row}: {column} is {value}, not a finite number")]
    NonFinite {
        /// The 0-based row.
        row: usize,
        /// The column.
        column: &'static str,
        /// The value.
        value: f64,
    },
    /// Time does not increase.
    #[error("row {row}: time {time_s} s does not increase")]
    TimeNotIncreasing {
        /// The 0-based row.
        row: usize,
        /// Its time.
        time_s: f64,
    },
}

/// Fewest samples from contact on: 3 s at 100 Hz.
pub const MIN_CONTACT_SAMPLES: usize = 300;

/// Identifies the rig that recorded `recording` (see the crate documentation for the method).
pub fn identify(recording: &Recording) -> Result<Identified, IdentifyError> {
    let r = recording;
    let n = r.time_s.len();
    if r.force_n.len() != n || r.position_mm.len() != n || r.velocity_command_mm_s.len() != n {
        return Err(IdentifyError::Lengths {
            time: n,
            force: r.force_n.len(),
            position: r.position_mm.len(),
            velocity: r.velocity_command_mm_s.len(),
        });
    }
    for (column, values) in [
        ("time_s", &r.time_s),
        ("force_n", &r.force_n),
        ("position_mm", &r.position_mm),
        ("velocity_command_mm_s", &r.velocity_command_mm_s),
    ] {
        if let Some((row, &value)) = values.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(IdentifyError::NonFinite { row, column, value });
        }
    }
    if let Some(row) = (1..n).find(|&i| r.time_s[i] <= r.time_s[i - 1]) {
        return Err(IdentifyError::TimeNotIncreasing {
            row,
            time_s: r.time_s[row],
        });
    }
    if n < MIN_CONTACT_SAMPLES {
        return Err(IdentifyError::TooShort {
            samples: n,
            needed: MIN_CONTACT_SAMPLES,
        });
    }
    let spacing: Vec<f64> = r.time_s.windows(2).map(|w| w[1] - w[0]).collect();
    let period_s = median(&spacing);
    let (jitter, jitter_sigma) = {
        let mean = spacing.iter().sum::<f64>() / spacing.len() as f64;
        let var = spacing.iter().map(|d| (d - mean).powi(2)).sum::<f64>()
            / (spacing.len() - 1).max(1) as f64;
        let std = var.sqrt();
        (std, std / (2.0 * (spacing.len() - 1).max(1) as f64).sqrt())
    };
    let (velocity_lag_s, residual_jitter) = fit_velocity_lag(r, period_s);
    // A recording whose clock is the loop's nominal one shows no jitter in its time
    // column; the drive then moved v × (the real period), and the spread of its increments
    // beyond the fit tells the jitter.
    let (jitter, jitter_sigma) = if jitter > 1e-9 * period_s {
        (jitter, jitter_sigma)
    } else {
        residual_jitter
    };
    let start = contact_start(&r.force_n);
    let contact_samples = n - start;
    if contact_samples < MIN_CONTACT_SAMPLES {
        return Err(IdentifyError::TooShort {
            samples: contact_samples,
            needed: MIN_CONTACT_SAMPLES,
        });
    }
    let sensor = SensorFit::new(r, start, period_s);
    let (delay, tau, backlash) = sensor.search();
    let residual = sensor.residuals(delay, tau, backlash);
    let noise_var = residual
        .windows(2)
        .map(|w| (w[1] - w[0]).powi(2))
        .sum::<f64>()
        / (2.0 * (residual.len() - 1).max(1) as f64);
    let noise = noise_var.sqrt();
    let best = sensor.sse(delay, tau, backlash);
    // One-σ profile intervals: the parameter's range where SSE <= best + σ², the others
    // refitted on the fine grid.
    let rise = noise_var.max(1e-18);
    let delay_sigma = profile_half_width(
        delay,
        (0.0, 0.3),
        period_s * 0.02,
        |d| sensor.best_over_tau(d, tau, backlash),
        best + rise,
    );
    let tau_sigma = profile_half_width(
        tau,
        (0.0, 0.2),
        (tau * 0.02).max(1e-5),
        |t| sensor.best_over_delay(delay, t, backlash),
        best + rise,
    );
    let backlash_sigma = profile_half_width(
        backlash,
        (0.0, 1.0),
        0.0005,
        |b| sensor.sse(delay, tau, b),
        best + rise,
    );
    let (bandwidth, bandwidth_sigma) = if tau > 0.0 {
        let bw = 1.0 / (std::f64::consts::TAU * tau);
        (bw, bw * tau_sigma / tau)
    } else {
        (0.0, 0.0)
    };
    Ok(Identified {
        period_s,
        samples: n,
        contact_samples,
        force_delay_s: Estimate {
            value: delay,
            uncertainty: delay_sigma,
        },
        filter_time_constant_s: Estimate {
            value: tau,
            uncertainty: tau_sigma,
        },
        force_bandwidth_hz: Estimate {
            value: bandwidth,
            uncertainty: bandwidth_sigma,
        },
        force_noise_n: Estimate {
            value: noise,
            uncertainty: noise / (2.0 * residual.len() as f64).sqrt(),
        },
        backlash_mm: Estimate {
            value: backlash,
            uncertainty: backlash_sigma,
        },
        velocity_lag_s,
        period_jitter_s: Estimate {
            value: jitter,
            uncertainty: jitter_sigma,
        },
    })
}

impl Identified {
    /// `base` with every identified field replaced (the nominal period,
    /// [`nominal_period_s`], sensor delay, bandwidth and noise, backlash, velocity lag,
    /// jitter); the rest (the object-side values, the bias drift, which one run cannot tell
    /// from the object's creep) as in `base`.
    pub fn conditions(&self, base: &Conditions) -> Conditions {
        Conditions {
            period_s: nominal_period_s(self.period_s),
            force_delay_s: self.force_delay_s.value,
            force_bandwidth_hz: self.force_bandwidth_hz.value,
            force_noise_n: self.force_noise_n.value,
            backlash_mm: self.backlash_mm.value,
            velocity_lag_s: self.velocity_lag_s.value,
            period_jitter_s: self.period_jitter_s.value,
            ..*base
        }
    }

    /// The identified fields as a scenario's `[conditions]` block, each with its
    /// uncertainty in a comment.
    pub fn conditions_toml(&self) -> String {
        let line = |key: &str, e: &Estimate, unit: &str| {
            format!(
                "{key} = {}  # ± {} {unit}\n",
                round_sig(e.value),
                round_sig(e.uncertainty)
            )
        };
        let mut out = String::from("[conditions]\n");
        let nominal_s = nominal_period_s(self.period_s);
        if nominal_s == round_sig(self.period_s) {
            out += &format!("period_s = {nominal_s}\n");
        } else {
            out += &format!(
                "period_s = {nominal_s}  # the loop's nominal period; the samples' median spacing is {} s\n",
                round_sig(self.period_s)
            );
        }
        out += &line("force_delay_s", &self.force_delay_s, "s");
        if self.force_bandwidth_hz.value > 0.0 {
            out += &line("force_bandwidth_hz", &self.force_bandwidth_hz, "Hz");
        } else {
            let tau = self.filter_time_constant_s.uncertainty;
            out += &format!(
                "force_bandwidth_hz = 0  # no filter found; one faster than {} Hz (τ_f = {} s) fits as well\n",
                round_sig(1.0 / (std::f64::consts::TAU * tau)),
                round_sig(tau)
            );
        }
        out += &line("force_noise_n", &self.force_noise_n, "N");
        out += &line("backlash_mm", &self.backlash_mm, "mm");
        out += &line("velocity_lag_s", &self.velocity_lag_s, "s");
        out += &line("period_jitter_s", &self.period_jitter_s, "s");
        out
    }
}

/// The control period a loop was built for, from the median spacing of its samples: that
/// spacing to 2 significant digits when it lies within 1 % of it (a loop's period is a
/// round number; a real clock runs a little off it, and a part built for 0.01 s refuses a
/// plant at 0.01005 s), else to 4.
///
/// ```
/// use adaptigrip_identify::nominal_period_s;
/// assert_eq!(nominal_period_s(0.01005), 0.01);
/// assert_eq!(nominal_period_s(0.0125), 0.0125);
/// ```
pub fn nominal_period_s(median_spacing_s: f64) -> f64 {
    if !(median_spacing_s.is_finite() && median_spacing_s > 0.0) {
        return median_spacing_s;
    }
    let magnitude = 10f64.powf(median_spacing_s.log10().floor() - 1.0);
    let round = (median_spacing_s / magnitude).round() * magnitude;
    let round = format!("{round:.2e}").parse::<f64>().unwrap_or(round);
    if (round - median_spacing_s).abs() <= 0.01 * median_spacing_s {
        round
    } else {
        round_sig(median_spacing_s)
    }
}

/// `v` to 4 significant digits (what a scenario file needs, and no float noise).
fn round_sig(v: f64) -> f64 {
    if v == 0.0 || !v.is_finite() {
        return v;
    }
    let digits = 3 - v.abs().log10().floor() as i32;
    let scale = 10f64.powi(digits);
    (v * scale).round() / scale
}

fn median(values: &[f64]) -> f64 {
    let mut sorted = values.to_vec();
    sorted.sort_by(f64::total_cmp);
    sorted[sorted.len() / 2]
}

/// The first sample at a quarter of the median force of the run's second half: contact.
fn contact_start(force_n: &[f64]) -> usize {
    let half = &force_n[force_n.len() / 2..];
    let threshold = 0.25 * median(half);
    force_n.iter().position(|&f| f >= threshold).unwrap_or(0)
}

/// The velocity loop's time constant from the encoder's increments (a grid of 0.25 ms to
/// 100 ms and a fitted gain), with its profile half-width; and the period jitter the
/// increments' residuals imply: ε² = a + σ_T² ū² regressed over the periods, ū the
/// period's mean velocity (the residual of a period σ_T longer is ū σ_T).
fn fit_velocity_lag(r: &Recording, period_s: f64) -> (Estimate, (f64, f64)) {
    let n = r.time_s.len();
    // (predicted increments at unit gain) for τ.
    let predict = |tau: f64| -> Vec<f64> {
        let mut u = r.velocity_command_mm_s[0];
        let mut out = Vec::with_capacity(n - 1);
        for i in 0..n - 1 {
            let dt = r.time_s[i + 1] - r.time_s[i];
            let v = r.velocity_command_mm_s[i];
            let (predicted, next_u) = if tau > 0.0 {
                let beta = (-dt / tau).exp();
                (v * dt + (u - v) * tau * (1.0 - beta), v + (u - v) * beta)
            } else {
                (v * dt, v)
            };
            u = next_u;
            out.push(predicted);
        }
        out
    };
    let measured: Vec<f64> = r.position_mm.windows(2).map(|w| w[1] - w[0]).collect();
    // The residual sum of squares of the increments at the least-squares gain.
    let sse = |tau: f64| -> f64 {
        let predicted = predict(tau);
        let pp: f64 = predicted.iter().map(|p| p * p).sum();
        let pd: f64 = predicted.iter().zip(&measured).map(|(p, d)| p * d).sum();
        let dd: f64 = measured.iter().map(|d| d * d).sum();
        if pp > 0.0 {
            dd - pd * pd / pp
        } else {
            dd
        }
    };
    let grid: Vec<f64> = (0..=400).map(|i| i as f64 * 0.25e-3).collect();
    let values: Vec<f64> = grid.iter().map(|&t| sse(t)).collect();
    let (best_i, &best) = values
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(b.1))
        .unwrap_or((0, &0.0));
    let sigma2 = best / (n.saturating_sub(3)).max(1) as f64;
    let tau = grid[best_i];
    let uncertainty = profile_half_width(tau, (0.0, 0.1), 0.25e-4, sse, best + sigma2);
    // The jitter: regress the squared residuals on the squared mean velocity.
    let predicted = predict(tau);
    let pp: f64 = predicted.iter().map(|p| p * p).sum();
    let pd: f64 = predicted.iter().zip(&measured).map(|(p, d)| p * d).sum();
    let gain = if pp > 0.0 { pd / pp } else { 1.0 };
    let (xs, ys): (Vec<f64>, Vec<f64>) = predicted
        .iter()
        .zip(&measured)
        .map(|(p, d)| ((gain * p / period_s).powi(2), (d - gain * p).powi(2)))
        .unzip();
    let m = xs.len() as f64;
    let (mx, my) = (xs.iter().sum::<f64>() / m, ys.iter().sum::<f64>() / m);
    let sxx: f64 = xs.iter().map(|x| (x - mx).powi(2)).sum();
    let sxy: f64 = xs.iter().zip(&ys).map(|(x, y)| (x - mx) * (y - my)).sum();
    let slope = if sxx > 0.0 { sxy / sxx } else { 0.0 };
    let resid: f64 = xs
        .iter()
        .zip(&ys)
        .map(|(x, y)| (y - my - slope * (x - mx)).powi(2))
        .sum::<f64>();
    let slope_sigma = if sxx > 0.0 {
        (resid / (m - 2.0).max(1.0) / sxx).sqrt()
    } else {
        0.0
    };
    let jitter = slope.max(0.0).sqrt();
    // σ(√b) = σ_b / (2 √b), bounded by √σ_b where b is near 0.
    let jitter_sigma = if jitter > 0.0 {
        (slope_sigma / (2.0 * jitter)).min(slope_sigma.sqrt())
    } else {
        slope_sigma.sqrt()
    };
    (
        Estimate {
            value: tau,
            uncertainty,
        },
        (jitter, jitter_sigma),
    )
}

/// Half the width of the set around `at` where `f` <= `level`, walked in steps of `step`
/// within `bounds` (at least half a step).
fn profile_half_width(
    at: f64,
    bounds: (f64, f64),
    step: f64,
    f: impl Fn(f64) -> f64,
    level: f64,
) -> f64 {
    let walk = |direction: f64| -> f64 {
        let mut x = at;
        for _ in 0..2000 {
            let next = x + direction * step;
            if next < bounds.0 || next > bounds.1 || f(next) > level {
                return (x - at).abs();
            }
            x = next;
        }
        (x - at).abs()
    };
    (0.5 * (walk(-1.0) + walk(1.0))).max(0.5 * step)
}

/// The sensor fit's data: the contact part of the recording.
struct SensorFit<'a> {
    time_s: &'a [f64],
    force_n: &'a [f64],
    /// Every encoder position (the filter and the play need the history before contact).
    position_mm: &'a [f64],
    start: usize,
    window: usize,
}

impl<'a> SensorFit<'a> {
    fn new(r: &'a Recording, start: usize, period_s: f64) -> Self {
        Self {
            time_s: &r.time_s,
            force_n: &r.force_n,
            position_mm: &r.position_mm,
            start,
            window: ((1.0 / period_s).round() as usize).max(10),
        }
    }

    /// The finger position through the play of width `backlash`, low-passed with time
    /// constant `tau` and read `delay` late: what the force reading is affine in.
    fn lagged_position(&self, delay: f64, tau: f64, backlash: f64) -> Vec<f64> {
        let x = self.position_mm;
        let t = self.time_s;
        let n = x.len();
        let mut finger = Vec::with_capacity(n);
        let mut p = x[0];
        for &xi in x {
            if backlash > 0.0 {
                p = p.clamp(xi - 0.5 * backlash, xi + 0.5 * backlash);
            } else {
                p = xi;
            }
            finger.push(p);
        }
        let mut filtered = Vec::with_capacity(n);
        let mut y = finger[0];
        filtered.push(y);
        for i in 1..n {
            y = low_pass_step(tau, t[i] - t[i - 1], finger[i - 1], finger[i], y);
            filtered.push(y);
        }
        if delay <= 0.0 {
            return filtered;
        }
        let mut out = Vec::with_capacity(n);
        let mut j = 0;
        for i in 0..n {
            let wanted = t[i] - delay;
            while j + 1 < n && t[j + 1] <= wanted {
                j += 1;
            }
            if wanted <= t[0] {
                out.push(filtered[0]);
            } else {
                let span = t[j + 1] - t[j];
                let w = if span > 0.0 {
                    (wanted - t[j]) / span
                } else {
                    0.0
                };
                out.push(
                    filtered[j] + w.clamp(0.0, 1.0) * (filtered[(j + 1).min(i)] - filtered[j]),
                );
            }
        }
        out
    }

    /// The residuals of the windowed affine fit of the force on the lagged position. (A rate
    /// term for a viscous object was tried: a low-pass and a dashpot then explain each other
    /// at the frequencies a run holds, so the lag is no longer identifiable; identify on an
    /// elastic object instead, see the crate documentation.)
    fn residuals(&self, delay: f64, tau: f64, backlash: f64) -> Vec<f64> {
        let q = self.lagged_position(delay, tau, backlash);
        let mut out = Vec::with_capacity(self.force_n.len() - self.start);
        let mut i = self.start;
        while i < self.force_n.len() {
            let end = (i + self.window).min(self.force_n.len());
            let (xs, ys) = (&q[i..end], &self.force_n[i..end]);
            let m = xs.len() as f64;
            let mx = xs.iter().sum::<f64>() / m;
            let my = ys.iter().sum::<f64>() / m;
            let sxx: f64 = xs.iter().map(|x| (x - mx).powi(2)).sum();
            let sxy: f64 = xs.iter().zip(ys).map(|(x, y)| (x - mx) * (y - my)).sum();
            let slope = if sxx > 1e-18 { sxy / sxx } else { 0.0 };
            for (x, y) in xs.iter().zip(ys) {
                out.push(y - my - slope * (x - mx));
            }
            i = end;
        }
        out
    }

    fn sse(&self, delay: f64, tau: f64, backlash: f64) -> f64 {
        self.residuals(delay, tau, backlash)
            .iter()
            .map(|r| r * r)
            .sum()
    }

    /// The best SSE over τ on a local grid around `tau`, at this delay.
    fn best_over_tau(&self, delay: f64, tau: f64, backlash: f64) -> f64 {
        tau_grid_around(tau)
            .into_iter()
            .map(|t| self.sse(delay, t, backlash))
            .fold(f64::INFINITY, f64::min)
    }

    /// The best SSE over the delay on a local grid around `delay`, at this τ.
    fn best_over_delay(&self, delay: f64, tau: f64, backlash: f64) -> f64 {
        (-10..=10)
            .map(|k| (delay + k as f64 * 1e-3).max(0.0))
            .map(|d| self.sse(d, tau, backlash))
            .fold(f64::INFINITY, f64::min)
    }

    /// (delay, τ, backlash) minimising the SSE: a coarse grid over delay and τ, a fine one
    /// around its best, the backlash on its grid, then the fine grid again.
    fn search(&self) -> (f64, f64, f64) {
        let coarse_taus: Vec<f64> = core::iter::once(0.0)
            .chain((0..30).map(|k| 3e-4 * (200.0f64).powf(k as f64 / 29.0)))
            .collect();
        let mut best = (f64::INFINITY, 0.0, 0.0);
        for d in (0..=60).map(|k| k as f64 * 1e-3) {
            for &t in &coarse_taus {
                let s = self.sse(d, t, 0.0);
                if s < best.0 {
                    best = (s, d, t);
                }
            }
        }
        let (mut delay, mut tau) = (best.1, best.2);
        let mut backlash = 0.0;
        for _ in 0..2 {
            let fine = self.fine(delay, tau, backlash);
            delay = fine.0;
            tau = fine.1;
            let mut best_b = (f64::INFINITY, 0.0);
            for b in (0..=80).map(|k| k as f64 * 0.0025) {
                let s = self.sse(delay, tau, b);
                if s < best_b.0 {
                    best_b = (s, b);
                }
            }
            backlash = best_b.1;
        }
        let fine = self.fine(delay, tau, backlash);
        (fine.0, fine.1, backlash)
    }

    /// The best (delay, τ) on a fine grid around (delay, τ): ±1.5 ms by 0.1 ms, τ on
    /// [`tau_grid_around`].
    fn fine(&self, delay: f64, tau: f64, backlash: f64) -> (f64, f64) {
        let mut best = (f64::INFINITY, delay, tau);
        for k in -15..=15 {
            let d = (delay + k as f64 * 1e-4).max(0.0);
            for t in tau_grid_around(tau) {
                let s = self.sse(d, t, backlash);
                if s < best.0 {
                    best = (s, d, t);
                }
            }
        }
        (best.1, best.2)
    }
}

/// τ values around `tau`: 0 and 13 log-spaced points over [τ/1.5, 1.5 τ] (or small ones
/// for τ = 0).
fn tau_grid_around(tau: f64) -> Vec<f64> {
    let centre = if tau > 0.0 { tau } else { 3e-4 };
    core::iter::once(0.0)
        .chain((0..13).map(|k| centre * 1.5f64.powf(-1.0 + 2.0 * k as f64 / 12.0)))
        .collect()
}
