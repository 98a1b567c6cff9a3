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
