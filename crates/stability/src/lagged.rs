//! The stiffness-scaled PI loop on a rig: the force reading is low-passed by the sensor and
//! arrives a fractional number of periods late, and the drive follows its command through a
//! first-order velocity loop. The model the lag-designed PI (`pi:lag`) is designed on.
//!
//! Per period T, with η = k̂/k, a constant target F_d and errors e = F_d − F (true force),
//! e_y = F_d − y (the sensor's filtered force) and e_m the error the controller reads:
//!
//! * **controller** (the paper's law on the reading): s ← s + e_m, c = (P e_m + I s)/η, the
//!   commanded force change per period (c = k T v);
//! * **drive**: the velocity q (as k T u) approaches c with pole β = e^{−T/τ_v}; the force
//!   changes by c + (q − c)(τ_v/T)(1 − β) over the period (exact for a first-order lag under
//!   a command held for the period);
//! * **sensor**: y follows F through a first-order low-pass of time constant τ_f
//!   (pole a = e^{−T/τ_f}, exact for a force linear over the period), and the reading at t is
//!   y at t − δ T, δ = n + w (n whole periods, w in [0, 1)), linearly interpolated:
//!   e_m(t) = (1 − w) e_y(t − n) + w e_y(t − n − 1) − noise.
//!
//! This is what `adaptigrip-plants` simulates (its sensor and actuator are built the same
//! way), so the model is exact for a linear object at a fixed period. The state is
//! x = [s, e, q, e_y(t), …, e_y(t − n − 1)]; the matrices are built by applying one period of
//! the loop to each unit vector, which keeps the code one transcription of the loop above.
//! With no filter, no velocity lag and a whole delay D it has the eigenvalues of
//! [`delayed_system_matrix`](super::delayed_system_matrix) (plus zeros from the unused
//! states); a test checks it.

use super::delayed::{
    components, containing, discrete_lyapunov, spectral_radius_of, GainSearch, PiGains,
    WeightedNorm,
};
use adaptigrip_core::lag::{low_pass_step, time_constant_s};
use alloc::vec::Vec;
use nalgebra::{DMatrix, DVector};

/// The dynamics between a PI's command and its force reading, in seconds.
///
/// ```
/// use adaptigrip_stability::LoopLag;
/// let rig = LoopLag { force_delay_s: 0.015, force_bandwidth_hz: 20.0, ..LoopLag::none(0.01) };
/// assert_eq!(rig.delay_periods(), 1.5);
/// assert!(rig.validate().is_ok());
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct LoopLag {
    /// Control period T, in seconds.
    pub period_s: f64,
    /// How late the force reading is, in seconds (0: none).
    pub force_delay_s: f64,
    /// Corner of the sensor's first-order low-pass, in Hz (0: unfiltered).
    pub force_bandwidth_hz: f64,
    /// Time constant of the drive's velocity loop, in seconds (0: the velocity is the
    /// command).
    pub velocity_lag_s: f64,
}

/// Largest delay [`LoopLag`] accepts, in periods (as [`MAX_DELAY_STEPS`](super::MAX_DELAY_STEPS)).
pub const MAX_LAG_DELAY_PERIODS: f64 = 20.0;

impl LoopLag {
    /// No lag at all at period `period_s`: the paper's loop.
    pub const fn none(period_s: f64) -> Self {
        Self {
            period_s,
            force_delay_s: 0.0,
            force_bandwidth_hz: 0.0,
            velocity_lag_s: 0.0,
        }
    }

    /// The delay in periods, δ = force_delay_s / period_s.
    pub fn delay_periods(&self) -> f64 {
        self.force_delay_s / self.period_s
    }

    /// Checks that the period is finite and > 0, every other field finite and >= 0, and the
    /// delay at most [`MAX_LAG_DELAY_PERIODS`] periods; the message names the field.
    pub fn validate(&self) -> Result<(), &'static str> {
        if !(self.period_s.is_finite() && self.period_s > 0.0) {
            return Err("period_s must be finite and > 0");
        }
        if !(self.force_delay_s.is_finite() && self.force_delay_s >= 0.0) {
            return Err("force_delay_s must be finite and >= 0");
        }
        if !(self.force_bandwidth_hz.is_finite() && self.force_bandwidth_hz >= 0.0) {
            return Err("force_bandwidth_hz must be finite and >= 0");
        }
        if !(self.velocity_lag_s.is_finite() && self.velocity_lag_s >= 0.0) {
            return Err("velocity_lag_s must be finite and >= 0");
        }
        if self.delay_periods() > MAX_LAG_DELAY_PERIODS {
            return Err("force_delay_s must be at most 20 periods");
        }
        Ok(())
    }

    /// The same lag with the delay moved by `shift_s` (clamped at 0).
    pub fn with_delay_shift(&self, shift_s: f64) -> Self {
        Self {
            force_delay_s: (self.force_delay_s + shift_s).max(0.0),
            ..*self
        }
    }

    /// The sensor filter's time constant τ_f = 1/(2π · bandwidth), in seconds (0: none).
    pub fn filter_time_constant_s(&self) -> f64 {
        time_constant_s(self.force_bandwidth_hz)
    }

    /// How late the reading is for a ramp, in seconds: δ + τ_f + τ_v (a first-order lag
    /// trails a ramp by its time constant). The lead of `pi:lag`'s feed-forward, and the L
    /// [`LagDesign::for_lag`] scales its decay rates to.
    ///
    /// ```
    /// use adaptigrip_stability::LoopLag;
    /// let lag = LoopLag { force_delay_s: 0.015, velocity_lag_s: 0.005, ..LoopLag::none(0.01) };
    /// assert!((lag.lead_s() - 0.02).abs() < 1e-15);
    /// ```
    pub fn lead_s(&self) -> f64 {
        self.force_delay_s + self.filter_time_constant_s() + self.velocity_lag_s
    }

    /// (n, w, drive pole β, drive gain (τ_v/T)(1 − β)).
    fn coefficients(&self) -> (usize, f64, f64, f64) {
        let delta = self.delay_periods().max(0.0);
        let n = libm::floor(delta) as usize;
        let w = delta - n as f64;
        let (beta, gv) = if self.velocity_lag_s > 0.0 {
            let pole = libm::exp(-self.period_s / self.velocity_lag_s);
            (pole, self.velocity_lag_s / self.period_s * (1.0 - pole))
        } else {
            (0.0, 0.0)
        };
        (n, w, beta, gv)
    }
}

/// The loop of the module documentation as x(t+1) = A x(t) + B w(t) for unit measurement
/// noise w, at η with `gains` and `lag`. The true force error e is entry 1 of x.
///
/// ```
/// use adaptigrip_stability::{lagged_system, spectral_radius_of, LoopLag, PiGains};
/// let (a, _) = lagged_system(1.0, PiGains::PAPER, &LoopLag::none(0.01));
/// assert!((spectral_radius_of(&a) - 0.5).abs() < 1e-9); // the paper's loop at η = 1
/// ```
pub fn lagged_system(eta: f64, gains: PiGains, lag: &LoopLag) -> (DMatrix<f64>, DVector<f64>) {
    let (n, w, beta, gv) = lag.coefficients();
    let (tau_f, period_s) = (lag.filter_time_constant_s(), lag.period_s);
    let history = n + 2;
    let size = 3 + history;
    let (p, i) = (gains.p / eta, gains.i / eta);
    // One period of the loop from state x with measurement noise `noise`.
    let step = |x: &[f64], noise: f64| -> Vec<f64> {
        let (s, e, q) = (x[0], x[1], x[2]);
        let ey = &x[3..];
        let em = (1.0 - w) * ey[n] + w * ey[n + 1] - noise;
        let s1 = s + em;
        let c = p * em + i * s1;
        let e1 = e - (c + (q - c) * gv);
        let q1 = c + (q - c) * beta;
        // The sensor's update, in error coordinates (e_y follows e as y follows F).
        let ey1 = low_pass_step(tau_f, period_s, e, e1, ey[0]);
        let mut out = Vec::with_capacity(size);
        out.extend_from_slice(&[s1, e1, q1, ey1]);
        out.extend_from_slice(&ey[..history - 1]);
        out
    };
    let mut matrix = DMatrix::zeros(size, size);
    let mut unit = alloc::vec![0.0; size];
    for col in 0..size {
        unit.iter_mut().for_each(|v| *v = 0.0);
        unit[col] = 1.0;
        for (row, v) in step(&unit, 0.0).into_iter().enumerate() {
            matrix[(row, col)] = v;
        }
    }
    let zero = alloc::vec![0.0; size];
    let b = DVector::from_vec(step(&zero, 1.0));
    (matrix, b)
}

/// The std of the true force per unit std of white noise on the reading, for `gains` on
/// `lag` at η (infinite where the loop is unstable there).
///
/// ```
/// use adaptigrip_stability::{lagged_noise_gain, noise_gain, LoopLag, PiGains};
/// let g = lagged_noise_gain(PiGains::PAPER, &LoopLag::none(0.01), 1.0);
/// assert!((g - noise_gain(PiGains::PAPER, 0, 1.0)).abs() < 1e-9);
/// ```
pub fn lagged_noise_gain(gains: PiGains, lag: &LoopLag, eta: f64) -> f64 {
    let (a, b) = lagged_system(eta, gains, lag);
    let radius = spectral_radius_of(&a);
    if radius.is_nan() || radius >= 1.0 {
        return f64::INFINITY;
    }
    match discrete_lyapunov(&a, &(&b * b.transpose())) {
        Some(x) if x[(1, 1)] >= 0.0 => libm::sqrt(x[(1, 1)]),
        _ => f64::INFINITY,
    }
}

/// The PI loop with `gains` on `lag`: its constant-η stable set, its time-varying
/// contraction interval, its noise gain and its smallest spectral radius.
///
/// ```
/// use adaptigrip_stability::{LaggedLoop, LoopLag, PiGains};
/// let rig = LoopLag { force_delay_s: 0.015, force_bandwidth_hz: 20.0, velocity_lag_s: 0.005, period_s: 0.01 };
/// // The paper's gains are unstable on it at η = 1; slow gains are not.
/// assert!(LaggedLoop::new(PiGains::PAPER, rig).spectral_radius(1.0) > 1.0);
/// let slow = LaggedLoop::new(PiGains::new(0.2, 0.02), rig);
/// assert!(slow.spectral_radius(1.0) < 1.0);
/// let (lo, hi) = slow.constant_eta_interval().unwrap();
/// assert!(lo < 1.0 && hi.is_infinite());
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LaggedLoop {
    /// The gains.
    pub gains: PiGains,
    /// The lag.
    pub lag: LoopLag,
}

impl LaggedLoop {
    /// The loop of `gains` on `lag`.
    pub const fn new(gains: PiGains, lag: LoopLag) -> Self {
        Self { gains, lag }
    }

    /// The error dynamics at η.
    pub fn matrix(&self, eta: f64) -> DMatrix<f64> {
        lagged_system(eta, self.gains, &self.lag).0
    }

    /// The spectral radius at a constant η: the error's asymptotic decay per period.
    pub fn spectral_radius(&self, eta: f64) -> f64 {
        spectral_radius_of(&self.matrix(eta))
    }

    /// The noise gain at η ([`lagged_noise_gain`]).
    pub fn noise_gain(&self, eta: f64) -> f64 {
        lagged_noise_gain(self.gains, &self.lag, eta)
    }

    /// The interval of **constant** η containing the best-damped one on which the loop
    /// converges (spectral radius < 1), scanned over [`ETA_SCAN`](super::ETA_SCAN) and refined
    /// by bisection to 1e-12; `None` if no η of the scan is stable. It certifies a fixed
    /// estimate bias only.
    pub fn constant_eta_interval(&self) -> Option<(f64, f64)> {
        let set = components(|eta| self.spectral_radius(eta) - 1.0);
        let (best, _) = self.smallest_radius();
        containing(&set, best).or_else(|| set.first().copied())
    }

    /// The interval around η = 1 (or the best-damped η where 1 is unstable) on which one
    /// weighted norm ‖x‖_W, W from the Lyapunov equation at that η, contracts: any
    /// **time-varying** η(t) inside it contracts the error. Sufficient, not necessary, so
    /// narrower than [`constant_eta_interval`](Self::constant_eta_interval); `None` where the
    /// loop is nowhere stable.
    pub fn contraction_interval(&self) -> Option<(f64, f64)> {
        let reference = if self.spectral_radius(1.0) < 1.0 {
            1.0
        } else {
            self.smallest_radius().0
        };
        let norm = WeightedNorm::lyapunov(&self.matrix(reference))?;
        let set = components(|eta| norm.of(&self.matrix(eta)) - 1.0);
        containing(&set, reference)
    }

    /// The η with the smallest spectral radius and that radius: a log-spaced scan of
    /// [`ETA_SCAN`](super::ETA_SCAN), then a golden-section refinement around the best
    /// point, so that a minimum at a cusp (where two eigenvalues meet) is found to 1e-10 in
    /// η rather than to the scan's spacing.
    pub fn smallest_radius(&self) -> (f64, f64) {
        minimise_radius(|eta| self.spectral_radius(eta))
    }
}

/// The η of [`ETA_SCAN`](super::ETA_SCAN) minimising `radius`, refined: a 600-point
/// log-spaced scan, then golden-section search in ln η between the best point's neighbours
/// (the radius is unimodal there for every loop tried).
pub(crate) fn minimise_radius(radius: impl Fn(f64) -> f64) -> (f64, f64) {
    let (lo, hi) = super::ETA_SCAN;
    let points = 600;
    let at = |k: usize| lo * libm::pow(hi / lo, k as f64 / (points - 1) as f64);
    let mut best = (0, f64::INFINITY);
    for k in 0..points {
        let r = radius(at(k));
        if r < best.1 {
            best = (k, r);
        }
    }
    let (mut a, mut b) = (
        libm::log(at(best.0.saturating_sub(1))),
        libm::log(at((best.0 + 1).min(points - 1))),
    );
    let g = (libm::sqrt(5.0) - 1.0) / 2.0;
    let f = |x: f64| radius(libm::exp(x));
    let (mut c, mut d) = (b - g * (b - a), a + g * (b - a));
    let (mut fc, mut fd) = (f(c), f(d));
    while b - a > 1e-11 {
        if fc < fd {
            b = d;
            d = c;
            fd = fc;
            c = b - g * (b - a);
            fc = f(c);
        } else {
            a = c;
            c = d;
            fc = fd;
            d = a + g * (b - a);
            fd = f(d);
        }
    }
    let x = 0.5 * (a + b);
    let refined = (libm::exp(x), f(x));
    if refined.1 <= best.1 {
        refined
    } else {
        (at(best.0), best.1)
    }
}

/// What the lag-designed PI must meet ([`lag_gains`]): a spectral radius of at most
/// `max_spectral_radius` for every constant η in `eta_range` and every delay in
/// `lag.force_delay_s ± delay_margin_s`, with the lag's filter and drive.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct LagDesign {
    /// The lag designed for (the identified one).
    pub lag: LoopLag,
    /// How far the true delay may be from `lag.force_delay_s`, in seconds.
    pub delay_margin_s: f64,
    /// The η = k̂/k over which the constraint holds: [lo, hi].
    pub eta_range: (f64, f64),
    /// The largest spectral radius allowed anywhere in the ranges.
    pub max_spectral_radius: f64,
    /// The largest spectral radius allowed at η = 1 on the designed lag: the speed of the
    /// loop when the estimate is right (without it the noise-optimal gains are as slow as
    /// the range allows, and the ramps of a plan are tracked late).
    pub nominal_spectral_radius: f64,
}

impl LagDesign {
    /// The design `pi:lag` uses for `lag`: η in [0.5, 2] (the shipped estimators' spread on
    /// a rig once their positions are aligned with the late force), the delay ± half a
    /// period, and decay rates scaled to the lag. With L = max(T, delay + τ_f + τ_v), the
    /// time by which the reading trails the force, the slowest mode's time constant is at
    /// most 3.4 L at η = 1 and 12 L anywhere in the ranges: radii e^{−T/(3.4 L)} and
    /// e^{−T/(12 L)}, 0.900 and 0.971 on the rig preset (L = 28 ms). A loop cannot act
    /// much faster than the lag it sees; these multiples are the ones that gave the rig
    /// bench its best error (docs/architecture.md, "Loops designed for the lag").
    pub fn for_lag(lag: LoopLag) -> Self {
        let lag_periods = (lag.lead_s() / lag.period_s).max(1.0);
        Self {
            lag,
            delay_margin_s: 0.5 * lag.period_s,
            eta_range: (0.5, 2.0),
            max_spectral_radius: libm::exp(-1.0 / (12.0 * lag_periods)),
            nominal_spectral_radius: libm::exp(-1.0 / (3.4 * lag_periods)),
        }
    }

    /// The same design with both time constants `factor` times longer (slower, so easier to
    /// meet).
    pub fn relaxed(&self, factor: f64) -> Self {
        let slower = |r: f64| libm::exp(libm::log(r) / factor);
        Self {
            max_spectral_radius: slower(self.max_spectral_radius),
            nominal_spectral_radius: slower(self.nominal_spectral_radius),
            ..*self
        }
    }

    /// The lags the constraint is checked on: the delay at −margin, 0 and +margin.
    pub fn lags(&self) -> [LoopLag; 3] {
        [
            self.lag.with_delay_shift(-self.delay_margin_s),
            self.lag,
            self.lag.with_delay_shift(self.delay_margin_s),
        ]
    }

    /// The η the constraint is checked at: 15 log-spaced points of `eta_range`.
    pub fn eta_points(&self) -> Vec<f64> {
        let (lo, hi) = self.eta_range;
        let n = 15;
        (0..n)
            .map(|k| lo * libm::pow(hi / lo, k as f64 / (n - 1) as f64))
            .collect()
    }

    /// Whether `gains` meet the constraint.
    pub fn admits(&self, gains: PiGains) -> bool {
        let etas = self.eta_points();
        gains.validate().is_ok()
            && spectral_radius_of(&lagged_system(1.0, gains, &self.lag).0)
                <= self.nominal_spectral_radius
            && self.lags().iter().all(|lag| {
                etas.iter().all(|&eta| {
                    spectral_radius_of(&lagged_system(eta, gains, lag).0)
                        <= self.max_spectral_radius
                })
            })
    }

    /// Checks the fields; the message names the wrong one.
    pub fn validate(&self) -> Result<(), &'static str> {
        self.lag.validate()?;
        if !(self.delay_margin_s.is_finite() && self.delay_margin_s >= 0.0) {
            return Err("delay_margin_s must be finite and >= 0");
        }
        let (lo, hi) = self.eta_range;
        if !(lo.is_finite() && hi.is_finite() && 0.0 < lo && lo <= 1.0 && 1.0 <= hi) {
            return Err("eta_range must hold 1 and be finite and > 0");
        }
        if !(self.max_spectral_radius > 0.0 && self.max_spectral_radius < 1.0) {
            return Err("max_spectral_radius must be in (0, 1)");
        }
        if !(self.nominal_spectral_radius > 0.0 && self.nominal_spectral_radius < 1.0) {
            return Err("nominal_spectral_radius must be in (0, 1)");
        }
        Ok(())
    }
}

/// The design `pi:lag` builds for `lag`: [`LagDesign::for_lag`], or where no gains meet it
/// (a long delay against a fast filter, where the ±half-period margin bites), the same design
/// relaxed by 1.25 at a time, up to 10 times; with its gains and their noise gain. `None`
/// for an invalid lag.
///
/// ```
/// use adaptigrip_stability::{design_for_lag, LoopLag};
/// let late = LoopLag { force_delay_s: 0.03, force_bandwidth_hz: 100.0, velocity_lag_s: 0.0, period_s: 0.01 };
/// let (design, gains, _) = design_for_lag(late).unwrap();
/// assert!(design.admits(gains));
/// ```
pub fn design_for_lag(lag: LoopLag) -> Option<(LagDesign, PiGains, f64)> {
    lag.validate().ok()?;
    let base = LagDesign::for_lag(lag);
    let mut factor = 1.0;
    for _ in 0..=10 {
        let design = base.relaxed(factor);
        if let Some((gains, noise)) = lag_gains(&design) {
            return Some((design, gains, noise));
        }
        factor *= 1.25;
    }
    None
}

/// The gains (P, I) minimising the noise gain at η = 1 on the design's lag
/// ([`lagged_noise_gain`]) among those the [`LagDesign`] admits, and that noise gain; `None`
/// when no gains of the search admit it (or the design is invalid).
///
/// Method: the search of [`h2_gains`](super::h2_gains) on a grid of P in (0, 1.2] by 0.02 and
/// I in (0, 0.3] by 0.005, the compass steps halved to 1e-6.
///
/// ```
/// use adaptigrip_stability::{lag_gains, LagDesign, LoopLag};
/// let rig = LoopLag { force_delay_s: 0.015, force_bandwidth_hz: 20.0, velocity_lag_s: 0.005, period_s: 0.01 };
/// let design = LagDesign::for_lag(rig);
/// let (gains, noise) = lag_gains(&design).unwrap();
/// assert!(design.admits(gains) && noise.is_finite());
/// ```
pub fn lag_gains(design: &LagDesign) -> Option<(PiGains, f64)> {
    design.validate().ok()?;
    let search = GainSearch {
        p_grid: (0.02, 60),
        i_grid: (0.005, 60),
        min_step: 1e-6,
    };
    search.minimise(|g| {
        if design.admits(g) {
            lagged_noise_gain(g, &design.lag, 1.0)
        } else {
            f64::INFINITY
        }
    })
}

#[cfg(test)]
mod tests {
    use super::super::delayed_system_matrix;
    use super::*;

    #[test]
    fn a_whole_delay_without_filter_or_drive_is_the_delayed_loop() {
        for d in 0..=3usize {
            let lag = LoopLag {
                force_delay_s: d as f64 * 0.01,
                ..LoopLag::none(0.01)
            };
            for (g, eta) in [(PiGains::PAPER, 2.5), (PiGains::new(0.4, 0.05), 1.0)] {
                let r1 = spectral_radius_of(&delayed_system_matrix(eta, g, d));
                let r2 = spectral_radius_of(&lagged_system(eta, g, &lag).0);
                assert!((r1 - r2).abs() < 1e-9, "D={d} eta={eta}: {r1} vs {r2}");
            }
        }
    }

    #[test]
    fn the_smallest_radius_of_the_paper_gains_is_found_at_the_cusp() {
        // Exact: 1/3 at η = 9/8 (the double root of z² − (2 − p − i) z + 1 − p... with
        // p = 1/η, i = 1/(2η)).
        let l = LaggedLoop::new(PiGains::PAPER, LoopLag::none(0.01));
        let (eta, r) = l.smallest_radius();
        assert!((eta - 1.125).abs() < 1e-6, "{eta}");
        assert!((r - 1.0 / 3.0).abs() < 1e-6, "{r}");
    }

    #[test]
    fn the_designed_gains_meet_their_constraint_on_every_delay_and_the_paper_gains_do_not() {
        let rig = LoopLag {
            force_delay_s: 0.015,
            force_bandwidth_hz: 20.0,
            velocity_lag_s: 0.005,
            period_s: 0.01,
        };
        let design = LagDesign::for_lag(rig);
        let (g, noise) = lag_gains(&design).unwrap();
        assert!(design.admits(g), "{g:?}");
        assert!(!design.admits(PiGains::PAPER));
        assert!(noise.is_finite() && noise > 0.0);
        for lag in design.lags() {
            let (lo, hi) = LaggedLoop::new(g, lag).constant_eta_interval().unwrap();
            assert!(lo < 0.5 && hi > 2.0, "{lag:?}: ({lo}, {hi})");
        }
    }
}
