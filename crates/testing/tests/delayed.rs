//! The delayed-measurement analysis against the simulated loop: any η(t) inside the
//! contraction interval (shrunk) converges, a constant η just below the stable interval
//! diverges.

use adaptigrip_controllers::{PiSettings, StiffnessScaledPi};
use adaptigrip_estimators::Oracle;
use adaptigrip_plants::LinearObject;
use adaptigrip_stability::{DelayedLoop, PiGains};
use adaptigrip_testing::{
    check_convergence, eta_sequence, interval_with_margin, stiffness_n_per_mm, ConvergenceCheck,
    MeasurementDelay, ScheduledOracle,
};
use proptest::prelude::*;
use proptest::strategy::ValueTree;

const PERIOD_S: f64 = 0.01;

/// A PI with normalised gains `g` and no practical velocity limit, so that the loop is the
/// linear one the analysis is about.
fn pi(g: PiGains) -> StiffnessScaledPi {
    StiffnessScaledPi::new(PiSettings {
        proportional_gain_per_s: g.p / PERIOD_S,
        integral_gain_per_s: g.i / PERIOD_S,
        max_velocity_mm_s: 1e9,
        ..PiSettings::for_period(PERIOD_S)
    })
    .unwrap()
}

/// A 0.5 N step from contact (0.5 N to 1 N): small enough that the force stays positive.
fn check(duration_s: f64) -> ConvergenceCheck {
    ConvergenceCheck {
        target_n: 1.0,
        duration_s,
        tail_s: 1.0,
        ..ConvergenceCheck::default()
    }
}

/// Gains the delay `d` tolerates at small gain (P > D I, with room), in a box around the
/// paper's and the noise-optimal gains.
fn gains(d: usize) -> impl Strategy<Value = PiGains> {
    (0.2..1.2f64, 0.0..1.0f64).prop_map(move |(p, frac)| {
        let i_max = if d == 0 {
            0.6
        } else {
            (0.6f64).min(0.8 * p / d as f64)
        };
        PiGains::new(p, 0.01 + frac * (i_max - 0.01))
    })
}

fn case() -> impl Strategy<Value = (usize, PiGains)> {
    (0usize..=3).prop_flat_map(|d| (Just(d), gains(d)))
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    /// Any piecewise-constant η(t) inside the delayed contraction interval shrunk by 2 %
    /// drives the simulated loop (linear object, the controller seeing the force D periods
    /// late) to the target, for D in 0..=3 and gains in a box.
    #[test]
    fn time_varying_eta_inside_the_delayed_interval_converges(
        (d, g) in case(),
        k in stiffness_n_per_mm(),
        seed in any::<u64>(),
    ) {
        prop_assume!(DelayedLoop::new(g, d).is_ok());
        let (lo, hi) = interval_with_margin(0.02, d, g);
        prop_assume!(lo.is_finite() && hi.is_finite() && lo < hi);
        let analysis = DelayedLoop::new(g, d).unwrap();
        // The slowest contraction inside: the run lasts long enough for it to reach 1e-6.
        let worst = (0..=50)
            .map(|j| lo * (hi / lo).powf(j as f64 / 50.0))
            .map(|eta| analysis.weighted_norm(eta))
            .fold(0.0, f64::max);
        prop_assert!(worst < 1.0);
        let periods = ((1e-8f64).ln() / worst.ln()).clamp(500.0, 200_000.0);
        let duration_s = periods * PERIOD_S;
        let steps = periods as usize + 2000;
        let etas = eta_sequence(steps, lo, hi)
            .new_tree(&mut proptest::test_runner::TestRunner::new_with_rng(
                Default::default(),
                proptest::test_runner::TestRng::from_seed(
                    proptest::test_runner::RngAlgorithm::ChaCha,
                    &{
                        let mut b = [0u8; 32];
                        b[..8].copy_from_slice(&seed.to_le_bytes());
                        b
                    },
                ),
            ))
            .unwrap()
            .current();
        let report = check_convergence(
            LinearObject::new(k).unwrap(),
            ScheduledOracle::new(etas),
            MeasurementDelay::new(pi(g), d),
            &check(duration_s),
        )
        .unwrap();
        prop_assert!(
            report.converged(1e-5),
            "D={d} {g:?} eta in [{lo}, {hi}] (worst norm {worst}): final error {} N, tail {} N",
            report.final_error_n,
            report.max_tail_error_n
        );
    }
}

/// A constant η 3 % below the stable interval's lower end makes the simulated loop diverge;
/// 3 % above it converges (slowly: the spectral radius is near 1 there).
#[test]
fn constant_eta_just_outside_the_interval_diverges() {
    for (d, g) in [
        (0, PiGains::PAPER),
        (1, PiGains::PAPER),
        (2, PiGains::new(0.5, 0.1)),
        (3, PiGains::new(0.4, 0.05)),
    ] {
        let (lo, _) = DelayedLoop::new(g, d).unwrap().constant_eta_interval();
        let run = |eta: f64| {
            check_convergence(
                LinearObject::new(1.0).unwrap(),
                Oracle::new(eta).unwrap(),
                MeasurementDelay::new(pi(g), d),
                &check(60.0),
            )
        };
        let outside = run(lo * 0.97);
        let diverged = match &outside {
            Err(_) => true,
            Ok(r) => !r.final_error_n.is_finite() || r.max_tail_error_n > 1.0,
        };
        assert!(diverged, "D={d} {g:?}: eta = {} did not diverge", lo * 0.97);
        let inside = run(lo * 1.03).unwrap();
        assert!(
            inside.converged(1e-3),
            "D={d} {g:?}: eta = {}: {}",
            lo * 1.03,
            inside.final_error_n
        );
    }
}
