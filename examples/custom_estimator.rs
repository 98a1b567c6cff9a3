//! A user-written estimator plugged into the loop and property-tested.
//!
//! `Rls` is recursive least squares with a forgetting factor on the increments
//! (dF = k dx): unlike a sliding window it weighs all history, fading it with λ per period,
//! and it skips increments too small to carry information. It is property-tested with the
//! strategies and the convergence checker of `adaptigrip::testing`: on any linear object of
//! the paper's range it must drive a step error below 1 mN with the stiffness-scaled PI.
//!
//! Run with `cargo run --example custom_estimator --no-default-features --features testing`.

use adaptigrip::controllers::{PiSettings, StiffnessScaledPi};
use adaptigrip::core::{Sample, StiffnessEstimator};
use adaptigrip::plants::LinearObject;
use adaptigrip::testing::{check_convergence, stiffness_n_per_mm, ConvergenceCheck};
use proptest::test_runner::{Config, TestRunner};

/// Recursive least squares on (dx, dF) with forgetting factor `lambda`.
struct Rls {
    lambda: f64,
    estimate_n_per_mm: f64,
    covariance: f64,
    last: Option<(f64, f64)>,
}

impl Rls {
    fn new(lambda: f64, initial_n_per_mm: f64) -> Self {
        Self {
            lambda,
            estimate_n_per_mm: initial_n_per_mm,
            covariance: 1e3,
            last: None,
        }
    }
}

impl StiffnessEstimator for Rls {
    fn update(&mut self, s: &Sample) -> f64 {
        if !(s.force_n.is_finite() && s.position_mm.is_finite()) {
            return self.estimate_n_per_mm;
        }
        if let Some((x0, f0)) = self.last.replace((s.position_mm, s.force_n)) {
            let (dx, df) = (s.position_mm - x0, s.force_n - f0);
            if dx.abs() > 1e-4 && s.force_n > 0.05 {
                let gain = self.covariance * dx / (self.lambda + dx * self.covariance * dx);
                let k = self.estimate_n_per_mm + gain * (df - dx * self.estimate_n_per_mm);
                self.covariance = (self.covariance - gain * dx * self.covariance) / self.lambda;
                if k.is_finite() {
                    self.estimate_n_per_mm = k.clamp(0.05, 8.0);
                }
            }
        }
        self.estimate_n_per_mm
    }

    fn reset(&mut self) {
        *self = Self::new(self.lambda, 1.0);
    }
}

fn main() {
    let mut runner = TestRunner::new(Config {
        cases: 32,
        ..Config::default()
    });
    let result = runner.run(&stiffness_n_per_mm(), |k| {
        let report = check_convergence(
            LinearObject::new(k).expect("k in range"),
            Rls::new(0.98, 1.0),
            StiffnessScaledPi::new(PiSettings::for_period(0.01)).expect("valid settings"),
            &ConvergenceCheck::default(),
        )
        .expect("loop runs");
        proptest::prop_assert!(
            report.converged(1e-3),
            "k = {k}: final error {} N",
            report.final_error_n
        );
        Ok(())
    });
    match result {
        Ok(()) => println!("Rls + PI converged on 32 random linear objects in 0.05..8 N/mm"),
        Err(e) => {
            eprintln!("property failed: {e}");
            std::process::exit(1);
        }
    }
}
