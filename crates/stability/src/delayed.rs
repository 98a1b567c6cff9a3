//! The stiffness-scaled PI loop when the force reaches the controller `D` periods late, for
//! any gains, and its response to white noise on the measured force.
//!
//! The model is the one of the parent module, F(t+T) = F(t) + k T v(t) with
//! v(t) = (K_P e_m(t) + K_I s(t)) / k̂, but the controller's error is the measured one,
//! e_m(t) = F_d − F(t − D T) (plus noise where noted), and s(t) = Σ_{q<=t} e_m(q). With
//! η = k̂/k, p = K_P T / η and i = K_I T / η and a constant target, the error e = F_d − F obeys
//!
//! e(t+1) = e(t) − p e(t−D) − i s(t),   s(t+1) = s(t) + e(t+1−D),
//!
//! so the state x = [s, e(t), e(t−1), …, e(t−D)] (D + 2 entries) evolves as
//! x(t+1) = A_D(η) x(t), a companion-like matrix ([`delayed_system_matrix`]). For D = 0 the
//! two error entries are the same and A_0(η) is exactly [`system_matrix_ip`]`(i, p)`, the
//! paper's matrix. Its characteristic polynomial is z^D (z − 1)² + (p + i) z − p.
//!
//! Why here and on nalgebra's dynamic matrices: the state grows with D, so it is a `DMatrix`
//! (feature `alloc`); the eigenvalues (Schur decomposition) and the linear solves of the
//! Lyapunov equation are nalgebra's, which build without `std` through `libm`.
//!
//! The stability conditions differ from the undelayed case in one way: for D >= 1 the
//! companion matrix has singular values of 1 (its shift rows), so ‖A_D(η)‖₂ >= 1 for every η
//! and the paper's one-step norm bound does not exist in these coordinates. What this module
//! gives instead:
//!
//! * [`DelayedLoop::constant_eta_interval`]: the constant η with spectral radius < 1 (the loop
//!   converges for a fixed estimate bias). Small gains are always stable, so for every gain
//!   tried this set is (η_lo, ∞): bounded below only.
//! * [`DelayedLoop::contraction_interval`]: the η for which ‖A_D(η)‖_W < 1 in one fixed
//!   weighted norm ‖x‖_W = √(xᵀ W x) (W the Lyapunov solution at η = 1; the Euclidean norm for
//!   D = 0, the paper's). A common norm in which every A_D(η) of the interval contracts means
//!   that **any time-varying η(t) inside it contracts the error**, as the paper's interval does
//!   for D = 0; it is bounded on both sides.

use super::{bisect, spectral_norm, spectral_radius, system_matrix_ip};
use alloc::vec::Vec;
use nalgebra::{DMatrix, DVector};

/// Normalised gains of the stiffness-scaled PI at η = 1: P = K_P T and I = K_I T (the
/// paper's are P = 1, I = 0.5: K_P = 1/T, K_I = 1/(2T)).
///
/// ```
/// use adaptigrip_stability::PiGains;
/// assert_eq!(PiGains::PAPER, PiGains::new(1.0, 0.5));
/// assert!(PiGains::new(f64::NAN, 0.5).validate().is_err());
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PiGains {
    /// P = K_P T (dimensionless).
    pub p: f64,
    /// I = K_I T (dimensionless).
    pub i: f64,
}

impl PiGains {
    /// The paper's gains, P = 1 and I = 0.5.
    pub const PAPER: Self = Self { p: 1.0, i: 0.5 };

    /// Gains P and I.
    pub const fn new(p: f64, i: f64) -> Self {
        Self { p, i }
    }

    /// Checks that P is finite and > 0 and I finite and >= 0 (what [`DelayedLoop`] accepts;
    /// bounds beyond that are the caller's, e.g. the command line's).
    pub fn validate(&self) -> Result<(), &'static str> {
        if !(self.p.is_finite() && self.p > 0.0) {
            return Err("P must be finite and > 0");
        }
        if !(self.i.is_finite() && self.i >= 0.0) {
            return Err("I must be finite and >= 0");
        }
        Ok(())
    }
}

/// A_D(η), the error dynamics of the PI loop whose force measurement is `delay_steps` periods
/// old, for `gains` at η = k̂/k: state [s, e(t), …, e(t−D)] (see the module documentation).
///
/// ```
/// use adaptigrip_stability::{delayed_system_matrix, system_matrix, PiGains};
/// let a0 = delayed_system_matrix(1.3, PiGains::PAPER, 0);
/// assert_eq!(a0.fixed_view::<2, 2>(0, 0).into_owned(), system_matrix(1.3));
/// assert_eq!(delayed_system_matrix(1.0, PiGains::PAPER, 3).nrows(), 5);
/// ```
pub fn delayed_system_matrix(eta: f64, gains: PiGains, delay_steps: usize) -> DMatrix<f64> {
    let (p, i) = (gains.p / eta, gains.i / eta);
    if delay_steps == 0 {
        let a = system_matrix_ip(i, p);
        return DMatrix::from_fn(2, 2, |r, c| a[(r, c)]);
    }
    let d = delay_steps;
    let n = d + 2;
    let mut a = DMatrix::zeros(n, n);
    // s(t+1) = s(t) + e(t+1−D): e(t−(D−1)) is entry 1 + (D − 1) = D.
    a[(0, 0)] = 1.0;
    a[(0, d)] += 1.0;
    // e(t+1) = −i s(t) + e(t) − p e(t−D).
    a[(1, 0)] = -i;
    a[(1, 1)] = 1.0;
    a[(1, 1 + d)] -= p;
    // The shift: the new e(t−j) is the old e(t−j+1).
    for j in 1..=d {
        a[(1 + j, j)] = 1.0;
    }
    a
}

/// Spectral radius (largest eigenvalue modulus) of a square matrix, from nalgebra's Schur
/// decomposition; NaN for a matrix with a non-finite entry.
///
/// ```
/// use adaptigrip_stability::{delayed_system_matrix, spectral_radius_of, PiGains};
/// let r = spectral_radius_of(&delayed_system_matrix(1.0, PiGains::PAPER, 0));
/// assert!((r - 0.5).abs() < 1e-12);
/// ```
pub fn spectral_radius_of(m: &DMatrix<f64>) -> f64 {
    if m.iter().any(|v| !v.is_finite()) {
        return f64::NAN;
    }
    if let Some(m2) = as_matrix2(m) {
        return spectral_radius(&m2);
    }
    m.clone()
        .complex_eigenvalues()
        .iter()
        .map(|z| libm::hypot(z.re, z.im))
        .fold(0.0, f64::max)
}

/// `m` as a fixed 2 × 2 matrix when it is one: the undelayed loop, whose radius and norm the
/// parent module computes in closed form (exact where an iterative decomposition is not).
fn as_matrix2(m: &DMatrix<f64>) -> Option<nalgebra::Matrix2<f64>> {
    (m.shape() == (2, 2)).then(|| m.fixed_view::<2, 2>(0, 0).into_owned())
}

/// Solves the discrete Lyapunov equation X = A X Aᵀ + Q for X (A with spectral radius < 1),
/// by nalgebra's LU on the Kronecker form (I − A ⊗ A) vec X = vec Q; `None` if singular.
///
/// With Q = B Bᵀ, X is the stationary covariance of x(t+1) = A x(t) + B w(t) driven by unit
/// white noise w. With A replaced by Aᵀ it is the weight of a quadratic Lyapunov function.
///
/// ```
/// use nalgebra::DMatrix;
/// let a = DMatrix::from_element(1, 1, 0.5);
/// let x = adaptigrip_stability::discrete_lyapunov(&a, &DMatrix::identity(1, 1)).unwrap();
/// assert!((x[(0, 0)] - 4.0 / 3.0).abs() < 1e-12); // 1 / (1 − 0.25)
/// ```
pub fn discrete_lyapunov(a: &DMatrix<f64>, q: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    let n = a.nrows();
    let lhs = DMatrix::<f64>::identity(n * n, n * n) - a.kronecker(a);
    let rhs = DVector::from_column_slice(q.as_slice());
    let vec_x = lhs.lu().solve(&rhs)?;
    let x = DMatrix::from_column_slice(n, n, vec_x.as_slice());
    // Symmetrise away the round-off.
    Some((&x + x.transpose()) * 0.5)
}

/// Largest delay the analysis accepts: 20 periods (0.2 s at 100 Hz). The state has D + 2
/// entries and the Lyapunov solve (I − A ⊗ A) works on (D + 2)² unknowns, 484 here; and a
/// PI loop with a 20-period delay is only stable for tiny gains (P > D I at least).
pub const MAX_DELAY_STEPS: usize = 20;

/// Why a [`DelayedLoop`] cannot be analysed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum DelayedLoopError {
    /// The gains are not finite and positive (the message says which).
    Gains(&'static str),
    /// The delay is above [`MAX_DELAY_STEPS`].
    Delay,
    /// No constant η in [`ETA_SCAN`] makes the loop stable.
    NeverStable,
}

impl core::fmt::Display for DelayedLoopError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::Gains(why) => f.write_str(why),
            Self::Delay => write!(f, "the delay must be at most {MAX_DELAY_STEPS} periods"),
            Self::NeverStable => write!(
                f,
                "no constant eta in [{}, {}] makes the loop stable (spectral radius >= 1)",
                ETA_SCAN.0, ETA_SCAN.1
            ),
        }
    }
}

/// The range of η = k̂/k the scans look at: [1e-2, 1e3].
pub const ETA_SCAN: (f64, f64) = (1e-2, 1e3);

/// Points of the log-spaced η scan over [`ETA_SCAN`].
const SCAN_POINTS: usize = 3000;

fn scan_eta(k: usize) -> f64 {
    ETA_SCAN.0 * libm::pow(ETA_SCAN.1 / ETA_SCAN.0, k as f64 / (SCAN_POINTS - 1) as f64)
}

/// The parts of [`ETA_SCAN`] where `f` < 0, as open intervals with both ends refined by
/// bisection to 1e-12; an interval still inside at the scan's upper edge ends at infinity.
pub(super) fn components(f: impl Fn(f64) -> f64) -> Vec<(f64, f64)> {
    let inside = |eta: f64| f(eta) < 0.0;
    // The crossing between a scan point inside and one outside (either order).
    let refine = |a: f64, b: f64| bisect(&f, a.min(b), a.max(b), 1e-12);
    let mut out = Vec::new();
    let mut start: Option<f64> = None;
    let mut prev = (scan_eta(0), inside(scan_eta(0)));
    if prev.1 {
        start = Some(prev.0);
    }
    for k in 1..SCAN_POINTS {
        let eta = scan_eta(k);
        let now = inside(eta);
        match (prev.1, now) {
            (false, true) => start = Some(refine(eta, prev.0)),
            (true, false) => {
                out.push((start.take().unwrap_or(prev.0), refine(prev.0, eta)));
            }
            _ => {}
        }
        prev = (eta, now);
    }
    if let Some(lo) = start {
        out.push((lo, f64::INFINITY));
    }
    out
}

/// The component of `set` that contains `eta`, if any.
pub(super) fn containing(set: &[(f64, f64)], eta: f64) -> Option<(f64, f64)> {
    set.iter().copied().find(|&(lo, hi)| lo < eta && eta < hi)
}

/// The PI loop with gains `gains` and a measurement `delay_steps` periods old: its stable η
/// sets, contraction and noise gain.
///
/// ```
/// use adaptigrip_stability::{DelayedLoop, PiGains};
/// let paper = DelayedLoop::new(PiGains::PAPER, 0).unwrap();
/// let (lo, hi) = paper.contraction_interval();
/// assert!((lo - 0.6339746).abs() < 1e-7 && (hi - 2.3660254).abs() < 1e-7); // the paper's
/// let (lo, hi) = paper.constant_eta_interval();
/// assert!((lo - 0.625).abs() < 1e-9 && hi.is_infinite());
///
/// // One period of delay: the paper's gains need k̂ > k (eta = 1 itself is unstable).
/// let late = DelayedLoop::new(PiGains::PAPER, 1).unwrap();
/// assert!(late.constant_eta_interval().0 > 1.0);
/// ```
#[derive(Clone, Debug, PartialEq)]
pub struct DelayedLoop {
    gains: PiGains,
    delay_steps: usize,
    /// The scan's η with the smallest spectral radius.
    best_eta: f64,
    /// The η the contraction norm is built at.
    reference_eta: f64,
    /// The contraction norm (the Euclidean one for D = 0 where it contracts).
    norm: WeightedNorm,
}

/// A quadratic norm ‖x‖_W = √(xᵀ W x), and the matrix norm it induces: the contraction
/// certificate of a loop whose η varies in time (shared by [`DelayedLoop`] and the lagged
/// loop).
#[derive(Clone, Debug, PartialEq)]
pub(super) struct WeightedNorm {
    /// W.
    pub weight: DMatrix<f64>,
    /// The Cholesky factor L of W (W = L Lᵀ).
    factor: DMatrix<f64>,
    /// L⁻ᵀ.
    factor_inv_t: DMatrix<f64>,
}

impl WeightedNorm {
    /// The norm of weight `weight` (symmetric positive definite; `None` otherwise).
    pub fn new(weight: DMatrix<f64>) -> Option<Self> {
        let factor = weight.clone().cholesky()?.l();
        let factor_inv_t = factor.clone().try_inverse()?.transpose();
        Some(Self {
            weight,
            factor,
            factor_inv_t,
        })
    }

    /// The Lyapunov norm of `a_ref`: W = a_refᵀ W a_ref + I, in which a_ref contracts
    /// (`None` where a_ref is not stable).
    pub fn lyapunov(a_ref: &DMatrix<f64>) -> Option<Self> {
        let n = a_ref.nrows();
        Self::new(discrete_lyapunov(
            &a_ref.transpose(),
            &DMatrix::identity(n, n),
        )?)
    }

    /// ‖m‖_W = ‖Lᵀ m L⁻ᵀ‖₂ (closed form for 2 × 2; NaN for a non-finite entry).
    pub fn of(&self, m: &DMatrix<f64>) -> f64 {
        let m = self.factor.transpose() * m * &self.factor_inv_t;
        if m.iter().any(|v| !v.is_finite()) {
            return f64::NAN;
        }
        match as_matrix2(&m) {
            Some(m2) => spectral_norm(&m2),
            None => m.singular_values().max(),
        }
    }
}

impl DelayedLoop {
    /// The loop for `gains` and `delay_steps`; refuses invalid gains, a delay above
    /// [`MAX_DELAY_STEPS`] and gains that no constant η of [`ETA_SCAN`] makes stable.
    pub fn new(gains: PiGains, delay_steps: usize) -> Result<Self, DelayedLoopError> {
        gains.validate().map_err(DelayedLoopError::Gains)?;
        if delay_steps > MAX_DELAY_STEPS {
            return Err(DelayedLoopError::Delay);
        }
        let radius = |eta: f64| spectral_radius_of(&delayed_system_matrix(eta, gains, delay_steps));
        let (best_eta, best_radius) = (0..SCAN_POINTS)
            .map(|k| (scan_eta(k), radius(scan_eta(k))))
            .filter(|(_, r)| r.is_finite())
            .fold((1.0, f64::INFINITY), |a, b| if b.1 < a.1 { b } else { a });
        if best_radius >= 1.0 {
            return Err(DelayedLoopError::NeverStable);
        }
        // The reference η of the contraction norm: 1 (a perfect estimate) where the loop is
        // stable there, else the best-damped η.
        let reference_eta = if radius(1.0) < 1.0 { 1.0 } else { best_eta };
        let a_ref = delayed_system_matrix(reference_eta, gains, delay_steps);
        let n = a_ref.nrows();
        let euclidean_contracts = delay_steps == 0
            && spectral_norm(&system_matrix_ip(
                gains.i / reference_eta,
                gains.p / reference_eta,
            )) < 1.0;
        let norm = if euclidean_contracts {
            WeightedNorm::new(DMatrix::identity(n, n))
        } else {
            // V(x) = xᵀ W x with W = Aᵀ W A + I at the reference η: a Lyapunov function there.
            WeightedNorm::lyapunov(&a_ref)
        }
        .ok_or(DelayedLoopError::NeverStable)?;
        Ok(Self {
            gains,
            delay_steps,
            best_eta,
            reference_eta,
            norm,
        })
    }

    /// The gains.
    pub fn gains(&self) -> PiGains {
        self.gains
    }

    /// The delay, in control periods.
    pub fn delay_steps(&self) -> usize {
        self.delay_steps
    }

    /// The η of the scan where the spectral radius is smallest (the best-damped constant
    /// bias; 1 only if the gains were tuned for it).
    pub fn best_eta(&self) -> f64 {
        self.best_eta
    }

    /// The η with the smallest spectral radius and that radius, refined beyond the scan
    /// (golden section around its best point), so a minimum at a cusp, where two eigenvalues
    /// meet, is found: for the paper's gains without delay, 1/3 at η = 9/8.
    ///
    /// ```
    /// use adaptigrip_stability::{DelayedLoop, PiGains};
    /// let (eta, r) = DelayedLoop::new(PiGains::PAPER, 0).unwrap().smallest_radius();
    /// assert!((eta - 1.125).abs() < 1e-6 && (r - 1.0 / 3.0).abs() < 1e-6);
    /// ```
    pub fn smallest_radius(&self) -> (f64, f64) {
        smallest_delayed_radius(self.gains, self.delay_steps)
    }

    /// The η the contraction norm is built at: 1 where the loop is stable at η = 1, else
    /// [`best_eta`](Self::best_eta).
    pub fn reference_eta(&self) -> f64 {
        self.reference_eta
    }

    /// The weight W of the contraction norm ‖x‖_W = √(xᵀ W x): the identity (the paper's
    /// Euclidean norm) for D = 0 where it contracts at η* = [`reference_eta`](Self::reference_eta),
    /// else the solution of W = A_D(η*)ᵀ W A_D(η*) + I (a Lyapunov function at η*).
    pub fn weight(&self) -> &DMatrix<f64> {
        &self.norm.weight
    }

    /// A_D(η).
    pub fn matrix(&self, eta: f64) -> DMatrix<f64> {
        delayed_system_matrix(eta, self.gains, self.delay_steps)
    }

    /// Spectral radius of A_D(η): the asymptotic contraction per period for a constant η.
    pub fn spectral_radius(&self, eta: f64) -> f64 {
        spectral_radius_of(&self.matrix(eta))
    }

    /// ‖A_D(η)‖_W, the induced norm in the weighted norm (the paper's ‖A(η)‖₂ for D = 0): the
    /// worst one-period contraction, valid for a time-varying η.
    pub fn weighted_norm(&self, eta: f64) -> f64 {
        self.norm.of(&self.matrix(eta))
    }

    /// Every open interval of constant η in [`ETA_SCAN`] on which the spectral radius of
    /// A_D(η) is below `rho`: a log-spaced scan (3000 points) and bisection to 1e-12 at each
    /// end; a set still inside at the scan's top ends at infinity (larger η means smaller
    /// effective gains). One interval for every gain and delay tried; more would mean
    /// resonances between the delay and the gains.
    pub fn radius_set(&self, rho: f64) -> Vec<(f64, f64)> {
        components(|eta| self.spectral_radius(eta) - rho)
    }

    /// The interval of constant η, containing [`best_eta`](Self::best_eta), on which the loop
    /// converges (spectral radius < 1). Bounded below only for every gain and delay tried:
    /// large η, small effective gains, are always stable, just slow. For D >= 1 and the
    /// paper's gains it does not contain η = 1.
    pub fn constant_eta_interval(&self) -> (f64, f64) {
        containing(&self.radius_set(1.0), self.best_eta).unwrap_or((f64::NAN, f64::NAN))
    }

    /// Whether the constant-η stable set in [`ETA_SCAN`] is one interval.
    pub fn constant_eta_set_is_interval(&self) -> bool {
        self.radius_set(1.0).len() == 1
    }

    /// The interval around [`reference_eta`](Self::reference_eta) on which ‖A_D(η)‖_W < 1
    /// (for D = 0 and the paper's gains the paper's interval): any time-varying η(t) inside it
    /// contracts the error, by at least [`weighted_norm`](Self::weighted_norm) per period in
    /// the W norm. Sufficient, not necessary: one quadratic norm for all η, so narrower than
    /// the constant-η interval.
    pub fn contraction_interval(&self) -> (f64, f64) {
        let set = components(|eta| self.weighted_norm(eta) - 1.0);
        containing(&set, self.reference_eta).unwrap_or((f64::NAN, f64::NAN))
    }

    /// The noise gain at η: the standard deviation of the true force per unit standard
    /// deviation of white noise on the measured force, √(H2 norm squared) of the loop from
    /// measurement noise to force (the Lyapunov solution of [`noise_system`]). Infinite where
    /// the loop is unstable.
    pub fn noise_gain(&self, eta: f64) -> f64 {
        noise_gain(self.gains, self.delay_steps, eta)
    }
}

/// The η with the smallest spectral radius of A_D(η) for `gains` and `delay_steps`, and that
/// radius, refined beyond a scan (see [`DelayedLoop::smallest_radius`]); it exists whether
/// or not the loop is stable anywhere.
///
/// ```
/// use adaptigrip_stability::{smallest_delayed_radius, PiGains};
/// // The paper's gains with two periods of delay: unstable for every η, least unstable here.
/// let (_, r) = smallest_delayed_radius(PiGains::PAPER, 2);
/// assert!(r >= 1.0);
/// ```
pub fn smallest_delayed_radius(gains: PiGains, delay_steps: usize) -> (f64, f64) {
    super::lagged::minimise_radius(|eta| {
        spectral_radius_of(&delayed_system_matrix(eta, gains, delay_steps))
    })
}

/// The loop driven by white noise w on the measured force, in the state
/// x = [σ, e(t), …, e(t−D)] with σ(t) = s(t−1), the integrator before this period's update
/// (so the noise enters without a direct feedthrough): x(t+1) = A x(t) + B w(t), e = C x.
/// Same eigenvalues as [`delayed_system_matrix`]. Returns (A, B); C = [0, 1, 0, …].
///
/// ```
/// use adaptigrip_stability::{noise_system, PiGains};
/// let (a, b) = noise_system(PiGains::PAPER, 0, 1.0);
/// assert_eq!(a.nrows(), 2);
/// assert_eq!(b.as_slice(), &[-1.0, 1.5]);
/// ```
pub fn noise_system(gains: PiGains, delay_steps: usize, eta: f64) -> (DMatrix<f64>, DVector<f64>) {
    let (p, i) = (gains.p / eta, gains.i / eta);
    let d = delay_steps;
    let n = if d == 0 { 2 } else { d + 2 };
    let last = if d == 0 { 1 } else { 1 + d }; // e(t−D)
    let mut a = DMatrix::zeros(n, n);
    let mut b = DVector::zeros(n);
    // The measured error m = e(t−D) − w; σ(t+1) = σ + m.
    a[(0, 0)] = 1.0;
    a[(0, last)] += 1.0;
    b[0] = -1.0;
    // e(t+1) = e(t) − (p + i) m − i σ.
    a[(1, 0)] = -i;
    a[(1, 1)] += 1.0;
    a[(1, last)] -= p + i;
    b[1] = p + i;
    for j in 1..=d {
        a[(1 + j, j)] = 1.0;
    }
    (a, b)
}

/// √(H2 norm squared) from white measurement noise to the true force of the loop with
/// `gains` and `delay_steps` at η: std of F per unit std of the noise (infinite where the
/// loop is unstable at η).
///
/// ```
/// use adaptigrip_stability::{noise_gain, PiGains};
/// // The paper's gains pass sqrt(7/3) ~ 1.53 of the sensor noise into the true force at η = 1.
/// assert!((noise_gain(PiGains::PAPER, 0, 1.0) - (7.0f64 / 3.0).sqrt()).abs() < 1e-9);
/// ```
pub fn noise_gain(gains: PiGains, delay_steps: usize, eta: f64) -> f64 {
    let (a, b) = noise_system(gains, delay_steps, eta);
    let radius = spectral_radius_of(&a);
    if radius.is_nan() || radius >= 1.0 {
        return f64::INFINITY;
    }
    let q = &b * b.transpose();
    match discrete_lyapunov(&a, &q) {
        Some(x) if x[(1, 1)] >= 0.0 => libm::sqrt(x[(1, 1)]),
        _ => f64::INFINITY,
    }
}

/// The constraint the noise-optimal gains are designed under ([`h2_gains`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct H2Design {
    /// The delay the design assumes, in periods.
    pub delay_steps: usize,
    /// The constant η over which the spectral radius bound holds: [lo, hi]. A bound for a
    /// fixed estimate bias only; what a time-varying η(t) may do is the
    /// [`DelayedLoop::contraction_interval`] of the resulting gains (for `pi:h2`, about
    /// (0.43, 1.18)).
    pub eta_range: (f64, f64),
    /// The largest spectral radius allowed anywhere in `eta_range`.
    pub max_spectral_radius: f64,
}

impl H2Design {
    /// The design of the `pi:h2` controller: no delay, spectral radius <= 0.85 for every
    /// constant η in [0.5, 2.5] (see [`h2_gains`]).
    ///
    /// [0.5, 2.5] holds the paper's admissible interval (0.634, 2.366) and the estimators'
    /// underestimates (the shipped LSTM's 1st percentile of η = k̂/k on the benchmark
    /// objects is 0.51, its 99th 1.30). 0.85 per period is the trade-off between noise and
    /// speed, chosen on the default bench (3 seeds, `lstm+pi:h2`): 0.85 gives noise gain
    /// 0.85, 0.0288 N and a probing time of 3.23 s; 0.83 gives 0.95, 0.0302 N, 3.11 s; 0.87
    /// gives 0.76, 0.0279 N, 3.37 s (the paper's gains: 1.53, 0.0473 N, 3.03 s). The
    /// probing time grows as the error falls: the sliding RMSE must come within 70 % of a
    /// smaller asymptotic error, so the contact transient's squared error must shrink with
    /// its square.
    pub const DEFAULT: Self = Self {
        delay_steps: 0,
        eta_range: (0.5, 2.5),
        max_spectral_radius: 0.85,
    };

    /// The η values the constraint is checked at: 61 log-spaced points of `eta_range`.
    pub fn eta_points(&self) -> Vec<f64> {
        let (lo, hi) = self.eta_range;
        let n = 61;
        (0..n)
            .map(|k| lo * libm::pow(hi / lo, k as f64 / (n - 1) as f64))
            .collect()
    }

    /// Whether `gains` meet the constraint: spectral radius <= `max_spectral_radius` at
    /// every point of [`eta_points`](Self::eta_points).
    pub fn admits(&self, gains: PiGains) -> bool {
        gains.validate().is_ok()
            && self.eta_points().iter().all(|&eta| {
                spectral_radius_of(&delayed_system_matrix(eta, gains, self.delay_steps))
                    <= self.max_spectral_radius
            })
    }
}

/// The gains (P, I) that minimise the noise gain at η = 1 ([`noise_gain`]) subject to the
/// [`H2Design`] constraint, and that noise gain.
///
/// Method: a grid of P in (0, 2] × I in (0, 1] (step 0.01), then a compass search (steps
/// halved down to 1e-7) from the best admissible point (`GainSearch`: the constraint is not
/// convex in (P, I) and a grid is what finds the global basin).
///
/// ```
/// use adaptigrip_stability::{h2_gains, noise_gain, H2Design, PiGains};
/// let (g, gain) = h2_gains(&H2Design::DEFAULT).unwrap();
/// assert!(H2Design::DEFAULT.admits(g));
/// assert!(gain < noise_gain(PiGains::PAPER, 0, 1.0));
/// ```
pub fn h2_gains(design: &H2Design) -> Option<(PiGains, f64)> {
    let search = GainSearch {
        p_grid: (0.01, 200),
        i_grid: (0.01, 100),
        min_step: 1e-7,
    };
    search.minimise(|g| {
        if design.admits(g) {
            noise_gain(g, design.delay_steps, 1.0)
        } else {
            f64::INFINITY
        }
    })
}

/// The two-variable search both gain designs use: a grid of P in (0, step × count] × I in
/// (0, step × count], then a compass search (steps of 0.005 halved down to `min_step`) from
/// the grid's best finite point. Written here because the constraint is not convex in
/// (P, I), the problem has two variables, the workspace has no constrained optimiser for
/// that, and a grid is what finds the global basin.
pub(super) struct GainSearch {
    /// (step, count) of the P grid.
    pub p_grid: (f64, u32),
    /// (step, count) of the I grid.
    pub i_grid: (f64, u32),
    /// The compass search stops below this step.
    pub min_step: f64,
}

impl GainSearch {
    /// The gains with the smallest finite `cost` (infinite: not admitted) and that cost.
    pub fn minimise(&self, cost: impl Fn(PiGains) -> f64) -> Option<(PiGains, f64)> {
        let mut best: Option<(PiGains, f64)> = None;
        for ip in 1..=self.p_grid.1 {
            for ii in 1..=self.i_grid.1 {
                let g = PiGains::new(ip as f64 * self.p_grid.0, ii as f64 * self.i_grid.0);
                let c = cost(g);
                if c.is_finite() && best.is_none_or(|(_, b)| c < b) {
                    best = Some((g, c));
                }
            }
        }
        let (mut g, mut c) = best?;
        let mut step = 0.005;
        while step > self.min_step {
            let mut moved = false;
            for (dp, di) in [(step, 0.0), (-step, 0.0), (0.0, step), (0.0, -step)] {
                let trial = PiGains::new(g.p + dp, g.i + di);
                let ct = cost(trial);
                if ct < c {
                    g = trial;
                    c = ct;
                    moved = true;
                    break;
                }
            }
            if !moved {
                step *= 0.5;
            }
        }
        Some((g, c))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn no_delay_reproduces_the_paper() {
        let l = DelayedLoop::new(PiGains::PAPER, 0).unwrap();
        let (lo, hi) = l.contraction_interval();
        assert!((lo - (3.0 - 3f64.sqrt()) / 2.0).abs() < 1e-9, "{lo}");
        assert!((hi - (3.0 + 3f64.sqrt()) / 2.0).abs() < 1e-9, "{hi}");
        let (lo, hi) = l.constant_eta_interval();
        assert!((lo - 0.625).abs() < 1e-9 && hi.is_infinite(), "{lo} {hi}");
        assert!(l.constant_eta_set_is_interval());
        assert!((l.weighted_norm(1.0) - 0.5f64.sqrt()).abs() < 1e-12);
    }

    #[test]
    fn one_period_of_delay_needs_eta_above_two_with_the_paper_gains() {
        let l = DelayedLoop::new(PiGains::PAPER, 1).unwrap();
        let (lo, hi) = l.constant_eta_interval();
        assert!((lo - 2.0).abs() < 1e-6 && hi.is_infinite(), "{lo} {hi}");
        let (clo, chi) = l.contraction_interval();
        assert!(lo < clo && clo < chi && chi.is_finite(), "{clo} {chi}");
    }

    #[test]
    fn the_paper_ratio_tolerates_no_two_period_delay() {
        // Small gains are stable iff P > D I (the PI zero leads the delay's phase lag).
        for d in [2, 3] {
            assert_eq!(
                DelayedLoop::new(PiGains::PAPER, d),
                Err(DelayedLoopError::NeverStable)
            );
        }
        assert!(DelayedLoop::new(PiGains::new(0.5, 0.1), 3).is_ok());
    }

    #[test]
    fn noise_form_has_the_same_eigenvalues() {
        for d in 0..=3 {
            for eta in [0.7, 1.0, 2.5] {
                let g = PiGains::new(0.4, 0.05);
                let r1 = spectral_radius_of(&delayed_system_matrix(eta, g, d));
                let r2 = spectral_radius_of(&noise_system(g, d, eta).0);
                assert!((r1 - r2).abs() < 1e-9, "D={d} eta={eta}: {r1} vs {r2}");
            }
        }
    }

    /// A deterministic uniform generator (xorshift), for the noise simulation.
    fn uniform(state: &mut u64) -> f64 {
        *state ^= *state << 13;
        *state ^= *state >> 7;
        *state ^= *state << 17;
        (*state >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Simulates the PI loop itself (not the matrices): F(t+1) = F(t) + k T v(t), the
    /// controller seeing F(t − D) + noise, and returns the variance of the true force.
    fn simulated_force_variance(gains: PiGains, delay: usize, eta: f64, steps: usize) -> f64 {
        let (period_s, k, noise_n) = (0.01, 2.0, 0.1);
        let (kp, ki) = (gains.p / period_s, gains.i / period_s);
        let k_hat = eta * k;
        let target = 3.0;
        let mut force = target;
        let mut history = alloc::collections::VecDeque::from(alloc::vec![force; delay + 1]);
        let mut sum = 0.0;
        let mut rng = 0x9e37_79b9_7f4a_7c15u64;
        let (mut acc, mut acc2, mut count) = (0.0, 0.0, 0.0);
        for t in 0..steps {
            // Unit-variance noise: the sum of 12 uniforms minus 6.
            let w: f64 = (0..12).map(|_| uniform(&mut rng)).sum::<f64>() - 6.0;
            let measured = history[0] + noise_n * w;
            let e = target - measured;
            sum += e;
            let v = (kp * e + ki * sum) / k_hat;
            force += k * period_s * v;
            history.pop_front();
            history.push_back(force);
            if t > steps / 10 {
                acc += force;
                acc2 += force * force;
                count += 1.0;
            }
        }
        let mean = acc / count;
        (acc2 / count - mean * mean) / (noise_n * noise_n)
    }

    #[test]
    fn noise_gain_matches_a_long_noise_run() {
        for (g, d, eta) in [
            (PiGains::PAPER, 0, 1.0),
            (PiGains::PAPER, 0, 1.7),
            (PiGains::new(0.342, 0.0313), 0, 1.0),
            (PiGains::new(0.5, 0.1), 1, 1.3),
            (PiGains::new(0.4, 0.05), 3, 2.3),
        ] {
            let predicted = noise_gain(g, d, eta).powi(2);
            let simulated = simulated_force_variance(g, d, eta, 400_000);
            assert!(
                (simulated / predicted - 1.0).abs() < 0.05,
                "{g:?} D={d} eta={eta}: simulated {simulated}, H2² {predicted}"
            );
        }
    }

    #[test]
    fn just_outside_the_constant_interval_diverges_and_inside_converges() {
        for (g, d) in [
            (PiGains::PAPER, 0),
            (PiGains::PAPER, 1),
            (PiGains::new(0.5, 0.1), 2),
            (PiGains::new(0.4, 0.05), 3),
        ] {
            let l = DelayedLoop::new(g, d).unwrap();
            let (lo, _) = l.constant_eta_interval();
            // The growth of the error over 20 000 periods, renormalised every period so that
            // a divergence does not overflow.
            let grow = |eta: f64| {
                let a = l.matrix(eta);
                let mut x = DVector::from_element(a.nrows(), 1.0);
                let mut log_growth = 0.0;
                for _ in 0..20_000 {
                    x = &a * x;
                    let n = x.norm();
                    log_growth += n.ln();
                    x /= n;
                }
                log_growth.exp()
            };
            assert!(grow(lo * 0.98) > 1e3, "D={d} {g:?} below {lo}");
            assert!(grow(lo * 1.02) < 1e-3, "D={d} {g:?} above {lo}");
        }
    }

    #[test]
    fn refuses_what_it_cannot_analyse() {
        assert!(matches!(
            DelayedLoop::new(PiGains::new(f64::NAN, 0.5), 0),
            Err(DelayedLoopError::Gains(_))
        ));
        assert!(matches!(
            DelayedLoop::new(PiGains::new(1.0, -0.1), 0),
            Err(DelayedLoopError::Gains(_))
        ));
        assert_eq!(
            DelayedLoop::new(PiGains::PAPER, MAX_DELAY_STEPS + 1),
            Err(DelayedLoopError::Delay)
        );
        assert!(DelayedLoop::new(PiGains::new(0.05, 0.001), MAX_DELAY_STEPS).is_ok());
    }

    #[test]
    fn h2_gains_meet_their_constraint_and_beat_the_paper_on_noise() {
        let design = H2Design::DEFAULT;
        let (g, gain) = h2_gains(&design).unwrap();
        assert!(design.admits(g));
        assert!(gain < 0.6 * noise_gain(PiGains::PAPER, 0, 1.0), "{gain}");
        // The optimum sits on the constraint: a little more gain breaks it somewhere.
        let tighter = H2Design {
            max_spectral_radius: design.max_spectral_radius - 0.01,
            ..design
        };
        assert!(!tighter.admits(g));
    }
}
