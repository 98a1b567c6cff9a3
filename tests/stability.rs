//! The stability analysis of section 4: contraction inside the interval, divergence outside.

use adaptigrip::stability::{
    constant_eta_bound, norm_at, spectral_radius, stable_interval, system_matrix, NormGrid,
};
use adaptigrip_testing::eta_sequence;
use nalgebra::Vector2;
use proptest::prelude::*;

#[test]
fn numerical_interval_equals_closed_form() {
    let (lo, hi) = stable_interval();
    let sqrt3 = 3f64.sqrt();
    assert!((lo - (3.0 - sqrt3) / 2.0).abs() < 1e-9, "lo = {lo}");
    assert!((hi - (3.0 + sqrt3) / 2.0).abs() < 1e-9, "hi = {hi}");
    assert!(norm_at(lo - 1e-6) > 1.0 && norm_at(lo + 1e-6) < 1.0);
    assert!(norm_at(hi - 1e-6) < 1.0 && norm_at(hi + 1e-6) > 1.0);
}

#[test]
fn minimum_norm_is_sqrt_half_at_i_half() {
    let grid = NormGrid::uniform((0.0, 2.0), (0.0, 2.0), 201);
    let (min, at) = grid.minimum(1e-9);
    assert!((min - 0.5f64.sqrt()).abs() < 1e-12, "min = {min}");
    assert!(at.iter().all(|&(i, _)| (i - 0.5).abs() < 1e-9));
    let ps: Vec<f64> = at.iter().map(|&(_, p)| p).collect();
    let (p_lo, p_hi) = (
        ps.iter().cloned().fold(9.0, f64::min),
        ps.iter().cloned().fold(-9.0, f64::max),
    );
    assert!(
        (p_lo - 0.5).abs() < 1e-9 && (p_hi - 1.5).abs() < 1e-9,
        "P range {p_lo}..{p_hi}"
    );
}

#[test]
fn constant_eta_bound_is_0_625() {
    assert!((constant_eta_bound() - 0.625).abs() < 1e-9);
    assert!(spectral_radius(&system_matrix(0.62)) > 1.0);
    assert!(spectral_radius(&system_matrix(0.63)) < 1.0);
}

#[test]
fn constant_eta_0_6_diverges() {
    let a = system_matrix(0.6);
    let mut state = Vector2::new(0.0, 1.0);
    for _ in 0..200 {
        state = a * state;
    }
    assert!(state.norm() > 1e3, "|a| = {}", state.norm());
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    /// (a) any eta(t) inside [0.64, 2.36] contracts the error dynamics from any start.
    #[test]
    fn error_dynamics_contract_inside_interval(
        etas in eta_sequence(20_000, 0.64, 2.36),
        s0 in -100.0..100.0f64,
        e0 in -100.0..100.0f64,
    ) {
        let mut state = Vector2::new(s0, e0);
        let start = state.norm();
        for &eta in &etas {
            if state.norm() < 1e-150 {
                break; // far below any tolerance; squares would underflow from here on
            }
            let next = system_matrix(eta) * state;
            prop_assert!(next.norm() <= norm_at(eta) * state.norm() * (1.0 + 1e-12));
            state = next;
        }
        prop_assert!(state.norm() <= 1e-7 * start.max(1.0), "|a| = {} from {}", state.norm(), start);
    }

    /// Outside the interval the norm exceeds 1: a single step can grow the error.
    #[test]
    fn norm_exceeds_one_outside_interval(eta in prop_oneof![0.05..0.633f64, 2.367..20.0f64]) {
        prop_assert!(norm_at(eta) > 1.0);
    }
}

/// `stability --delay-steps` accepts exactly the delays the analysis handles (the range is
/// written out in the plants crate, which does not depend on the analysis).
#[test]
fn the_delay_range_is_the_analysis_limit() {
    assert_eq!(
        adaptigrip::plants::ranges::DELAY_STEPS.max,
        adaptigrip::stability::MAX_DELAY_STEPS as f64
    );
}
