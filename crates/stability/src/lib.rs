#![doc = include_str!("../README.md")]
//!
//! # The paper's analysis (section 4)
//!
//!
//! With v_d(t+T) = (K_P e + K_I sum e) / k̂ and eta = k̂ / k, the error state
//! a = [sum e, e] obeys a(t+T) = A a(t) + D, where
//! A(I, P) = [[1 - I, 1 - P], [-I, 1 - P]], P = K_P T / eta and I = K_I T / eta.
//! With the default gains K_P = 1/T, K_I = 1/(2T) this is
//! A(eta) = [[1 - 1/(2 eta), 1 - 1/eta], [-1/(2 eta), 1 - 1/eta]].
//!
//! ||A(eta)||_2 < 1 on the open interval ((3 - sqrt 3)/2, (3 + sqrt 3)/2) ~ (0.634, 2.366),
//! so any time-varying eta(t) in it contracts the error; the minimum norm sqrt(1/2) ~ 0.707 is
//! attained at I = 0.5 for every P in [0.5, 1.5]. For a constant eta the weaker condition
//! spectral radius < 1 holds for every eta > 0.625.
//!
//! Beyond the paper's one-period loop: [`DelayedLoop`] (a measurement D periods old, the
//! H2 design of [`h2_gains`]) and [`LaggedLoop`] (a sensor with a first-order filter and a
//! fractional delay, the design of [`design_for_lag`]).
//!
//! This crate analyses one controller, the stiffness-scaled PI of `adaptigrip-controllers`,
//! and is kept out of `adaptigrip-core` so that the loop's vocabulary does not carry a linear
//! algebra library. It is `no_std` and needs `alloc` (the delayed and lagged systems are
//! matrices of run-time size).
#![cfg_attr(not(feature = "std"), no_std)]
#![warn(missing_docs)]

extern crate alloc;

use nalgebra::Matrix2;

mod delayed;
pub use delayed::{
    delayed_system_matrix, discrete_lyapunov, h2_gains, noise_gain, noise_system,
    smallest_delayed_radius, spectral_radius_of, DelayedLoop, DelayedLoopError, H2Design, PiGains,
    ETA_SCAN, MAX_DELAY_STEPS,
};
mod lagged;
pub use lagged::{
    design_for_lag, lag_gains, lagged_noise_gain, lagged_system, LagDesign, LaggedLoop, LoopLag,
    MAX_LAG_DELAY_PERIODS,
};

/// A(I, P), the error-dynamics matrix for normalised gains I and P.
///
/// ```
/// let a = adaptigrip_stability::system_matrix_ip(0.5, 1.0);
/// assert_eq!(a[(0, 0)], 0.5);
/// assert_eq!(a[(1, 0)], -0.5);
/// ```
pub fn system_matrix_ip(i: f64, p: f64) -> Matrix2<f64> {
    Matrix2::new(1.0 - i, 1.0 - p, -i, 1.0 - p)
}

/// A(eta) for the default gains K_P = 1/T, K_I = 1/(2T).
///
/// ```
/// let a = adaptigrip_stability::system_matrix(1.0);
/// assert_eq!(a, adaptigrip_stability::system_matrix_ip(0.5, 1.0));
/// ```
pub fn system_matrix(eta: f64) -> Matrix2<f64> {
    system_matrix_ip(0.5 / eta, 1.0 / eta)
}

/// Spectral norm (largest singular value) of a 2x2 matrix.
///
/// ```
/// let n = adaptigrip_stability::spectral_norm(&adaptigrip_stability::system_matrix(1.0));
/// assert!((n - 0.5_f64.sqrt()).abs() < 1e-12);
/// ```
pub fn spectral_norm(m: &Matrix2<f64>) -> f64 {
    m.singular_values().max()
}

/// ||A(eta)||_2.
///
/// ```
/// assert!(adaptigrip_stability::norm_at(0.6) > 1.0);
/// ```
pub fn norm_at(eta: f64) -> f64 {
    spectral_norm(&system_matrix(eta))
}

/// Spectral radius (largest eigenvalue modulus) of a 2x2 matrix.
///
/// ```
/// let r = adaptigrip_stability::spectral_radius(&adaptigrip_stability::system_matrix(1.0));
/// assert!((r - 0.5).abs() < 1e-12); // eigenvalues 0.5 and 0
/// ```
pub fn spectral_radius(m: &Matrix2<f64>) -> f64 {
    // Closed form: the eigenvalues of a 2x2 matrix are tr/2 +- sqrt(tr^2/4 - det).
    let half_trace = 0.5 * m.trace();
    let det = m.determinant();
    let disc = half_trace * half_trace - det;
    if disc < 0.0 {
        libm::sqrt(det)
    } else {
        let root = libm::sqrt(disc);
        libm::fabs(half_trace + root).max(libm::fabs(half_trace - root))
    }
}

/// Bisects `f` (which changes sign on [lo, hi]) down to `tolerance`.
fn bisect(f: impl Fn(f64) -> f64, mut lo: f64, mut hi: f64, tolerance: f64) -> f64 {
    let f_lo = f(lo);
    for _ in 0..200 {
        if hi - lo <= tolerance {
            break;
        }
        let mid = 0.5 * (lo + hi);
        if (f(mid) > 0.0) == (f_lo > 0.0) {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// The open interval of eta on which ||A(eta)||_2 < 1, found numerically: a scan of eta in
/// [0.1, 10] for crossings of 1, each refined by bisection to 1e-13.
///
/// ```
/// let (lo, hi) = adaptigrip_stability::stable_interval();
/// assert!((lo - 0.6339746).abs() < 1e-7 && (hi - 2.3660254).abs() < 1e-7);
/// ```
pub fn stable_interval() -> (f64, f64) {
    let f = |eta: f64| norm_at(eta) - 1.0;
    let (mut lo, mut hi) = (f64::NAN, f64::NAN);
    let steps = 10_000;
    let eta_at = |i: usize| 0.1 * libm::pow(100.0, i as f64 / steps as f64);
    for i in 0..steps {
        let (a, b) = (eta_at(i), eta_at(i + 1));
        let (fa, fb) = (f(a), f(b));
        if fa > 0.0 && fb <= 0.0 && lo.is_nan() {
            lo = bisect(f, a, b, 1e-13);
        }
        if fa <= 0.0 && fb > 0.0 {
            hi = bisect(f, a, b, 1e-13);
        }
    }
    (lo, hi)
}

/// The smallest constant eta for which the spectral radius of A(eta) is below 1 (0.625):
/// the bound for a constant estimate bias, weaker than the norm condition.
///
/// ```
/// let b = adaptigrip_stability::constant_eta_bound();
/// assert!((b - 0.625).abs() < 1e-9);
/// ```
pub fn constant_eta_bound() -> f64 {
    bisect(
        |eta| spectral_radius(&system_matrix(eta)) - 1.0,
        0.51,
        1.0,
        1e-13,
    )
}

/// ||A(I, P)||_2 over a grid: `norms[row][col]` is at I = `i_values[row]`, P = `p_values[col]`
/// (the paper's spectral-norm figure).
///
/// ```
/// let g = adaptigrip_stability::NormGrid::new(&[0.5], &[1.0]);
/// assert!((g.norms[0][0] - 0.5_f64.sqrt()).abs() < 1e-12);
/// ```
#[derive(Clone, Debug, PartialEq)]
pub struct NormGrid {
    /// I values (rows).
    pub i_values: alloc::vec::Vec<f64>,
    /// P values (columns).
    pub p_values: alloc::vec::Vec<f64>,
    /// The norms.
    pub norms: alloc::vec::Vec<alloc::vec::Vec<f64>>,
}

impl NormGrid {
    /// Evaluates the norm at every grid point.
    pub fn new(i_values: &[f64], p_values: &[f64]) -> Self {
        let norms = i_values
            .iter()
            .map(|&i| {
                p_values
                    .iter()
                    .map(|&p| spectral_norm(&system_matrix_ip(i, p)))
                    .collect()
            })
            .collect();
        Self {
            i_values: i_values.to_vec(),
            p_values: p_values.to_vec(),
            norms,
        }
    }

    /// Evenly spaced grid over [i_lo, i_hi] x [p_lo, p_hi] with `n` points per axis.
    ///
    /// ```
    /// let g = adaptigrip_stability::NormGrid::uniform((0.0, 1.0), (0.0, 2.0), 3);
    /// assert_eq!(g.p_values, vec![0.0, 1.0, 2.0]);
    /// ```
    pub fn uniform(i_range: (f64, f64), p_range: (f64, f64), n: usize) -> Self {
        let axis = |(lo, hi): (f64, f64)| -> alloc::vec::Vec<f64> {
            let n = n.max(2);
            (0..n)
                .map(|k| lo + (hi - lo) * k as f64 / (n - 1) as f64)
                .collect()
        };
        Self::new(&axis(i_range), &axis(p_range))
    }

    /// The smallest norm on the grid and every (I, P) within `tolerance` of it.
    ///
    /// ```
    /// let g = adaptigrip_stability::NormGrid::uniform((0.0, 1.0), (0.0, 2.0), 21);
    /// let (min, at) = g.minimum(1e-9);
    /// assert!((min - 0.5_f64.sqrt()).abs() < 1e-9);
    /// assert!(at.iter().all(|&(i, p)| (i - 0.5).abs() < 1e-9 && (0.5..=1.5).contains(&p)));
    /// ```
    pub fn minimum(&self, tolerance: f64) -> (f64, alloc::vec::Vec<(f64, f64)>) {
        let min = self
            .norms
            .iter()
            .flatten()
            .copied()
            .fold(f64::INFINITY, f64::min);
        let mut at = alloc::vec::Vec::new();
        for (row, &i) in self.norms.iter().zip(&self.i_values) {
            for (&n, &p) in row.iter().zip(&self.p_values) {
                if n - min <= tolerance {
                    at.push((i, p));
                }
            }
        }
        (min, at)
    }
}
