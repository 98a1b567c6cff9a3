//! The first-order lag every part of a rig model shares: the force sensor's low-pass in the
//! simulated plant, the same low-pass run on the positions by an aligned estimator, the
//! identification fit and the lagged-loop analysis all use this one update, so they agree to
//! the last bit (on one build: `std` and `no_std` builds may differ in `exp`'s last bit).

/// The time constant of a first-order low-pass with corner `bandwidth_hz`, in seconds
/// (0 for 0 or a negative corner: no filter).
///
/// ```
/// let tau = adaptigrip_core::lag::time_constant_s(20.0);
/// assert!((tau - 1.0 / (2.0 * std::f64::consts::PI * 20.0)).abs() < 1e-15);
/// assert_eq!(adaptigrip_core::lag::time_constant_s(0.0), 0.0);
/// ```
pub fn time_constant_s(bandwidth_hz: f64) -> f64 {
    if bandwidth_hz > 0.0 {
        1.0 / (core::f64::consts::TAU * bandwidth_hz)
    } else {
        0.0
    }
}

/// One update of y' = (u − y)/τ over `dt_s`, for an input linear from `input_before` to
/// `input_now` over the interval (exact for such an input): the output after it, from
/// `output_before`. `tau_s` <= 0 is no filter (the output is the input).
///
/// ```
/// use adaptigrip_core::lag::low_pass_step;
/// // A constant input is held; a step input decays towards it.
/// assert_eq!(low_pass_step(0.01, 0.01, 2.0, 2.0, 2.0), 2.0);
/// let y = low_pass_step(0.01, 0.01, 1.0, 1.0, 0.0);
/// assert!((y - (1.0 - (-1.0f64).exp())).abs() < 1e-12);
/// assert_eq!(low_pass_step(0.0, 0.01, 0.0, 3.0, 0.0), 3.0);
/// ```
pub fn low_pass_step(
    tau_s: f64,
    dt_s: f64,
    input_before: f64,
    input_now: f64,
    output_before: f64,
) -> f64 {
    if !(tau_s > 0.0 && dt_s > 0.0) {
        return input_now;
    }
    let a = exp(-dt_s / tau_s);
    let slope_part = (input_now - input_before) * (tau_s / dt_s) * (1.0 - a);
    input_now - slope_part + a * (output_before - input_before)
}

/// e^x: the standard library's where there is one (the simulated plant has always used it,
/// and its recorded figures stay bit for bit), libm's without it.
#[cfg(feature = "std")]
fn exp(x: f64) -> f64 {
    x.exp()
}

#[cfg(not(feature = "std"))]
fn exp(x: f64) -> f64 {
    libm::exp(x)
}

/// Most samples of history a [`LagLine`] keeps: a delay of up to 60 samples (0.6 s at
/// 100 Hz).
pub const MAX_LAG_LINE_SAMPLES: usize = 60;

/// A signal through the force sensor's lag: the first-order low-pass ([`low_pass_step`], each
/// sample's own interval, so jitter is followed) and a delay read by linear interpolation in
/// a fixed ring of recent samples, as the simulated sensor reads its history. No heap, so it
/// runs on the device. What an aligned estimator feeds its positions through, and what a
/// lag-compensated controller predicts the reading with.
///
/// ```
/// use adaptigrip_core::lag::LagLine;
/// let mut line = LagLine::new(0.02, 0.0);
/// let out: Vec<f64> = (0..5).map(|i| line.push(i as f64 * 0.01, i as f64)).collect();
/// // Two periods late (to rounding: the times are sums of 0.01).
/// for (got, want) in out.iter().zip([0.0, 0.0, 0.0, 1.0, 2.0]) {
///     assert!((got - want).abs() < 1e-9, "{out:?}");
/// }
/// ```
#[derive(Clone, Debug)]
pub struct LagLine {
    delay_s: f64,
    tau_s: f64,
    /// The low-pass's last (time, input, output).
    last: Option<(f64, f64, f64)>,
    /// (time, filtered value) of recent samples, a ring of `len` entries ending at `head`.
    history: [(f64, f64); MAX_LAG_LINE_SAMPLES + 2],
    head: usize,
    len: usize,
}

impl LagLine {
    /// A line with the sensor's delay `delay_s` and low-pass corner `bandwidth_hz` (0: none).
    pub fn new(delay_s: f64, bandwidth_hz: f64) -> Self {
        Self {
            delay_s,
            tau_s: time_constant_s(bandwidth_hz),
            last: None,
            history: [(0.0, 0.0); MAX_LAG_LINE_SAMPLES + 2],
            head: 0,
            len: 0,
        }
    }

    /// Feeds `value` at `time_s` and returns the line's output then: the value low-passed and
    /// read `delay_s` back (the oldest kept value before the history).
    pub fn push(&mut self, time_s: f64, value: f64) -> f64 {
        let filtered = match self.last {
            Some((t0, x0, y0)) if time_s > t0 => {
                low_pass_step(self.tau_s, time_s - t0, x0, value, y0)
            }
            Some((_, _, y0)) if self.tau_s > 0.0 => y0,
            _ => value,
        };
        let filtered = if filtered.is_finite() {
            filtered
        } else {
            value
        };
        self.last = Some((time_s, value, filtered));
        let capacity = self.history.len();
        self.head = (self.head + 1) % capacity;
        self.history[self.head] = (time_s, filtered);
        self.len = (self.len + 1).min(capacity);
        if self.delay_s.is_nan() || self.delay_s <= 0.0 {
            return filtered;
        }
        let wanted = time_s - self.delay_s;
        let mut later = self.history[self.head];
        for back in 1..self.len {
            let entry = self.history[(self.head + capacity - back) % capacity];
            if entry.0 <= wanted {
                let span = later.0 - entry.0;
                if span <= 0.0 {
                    return entry.1;
                }
                let w = (wanted - entry.0) / span;
                return entry.1 + w * (later.1 - entry.1);
            }
            later = entry;
        }
        later.1
    }

    /// Forgets the history.
    pub fn reset(&mut self) {
        self.last = None;
        self.head = 0;
        self.len = 0;
    }
}
