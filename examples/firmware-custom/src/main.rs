//! A gripper firmware image of your own: the estimator and the controller below are written
//! here, not in adaptigrip, and run on the STM32F405 with adaptigrip's board glue and
//! supervision (watchdog, force limit, NaN policy, the protocol) in split and onboard mode.
//!
//! Replace `SecantEma` and `RateFeedForwardP` with your own parts (any `no_std`
//! `StiffnessEstimator` and `Controller`), keep `NAME` to 24 bytes, and build:
//!
//! ```sh
//! cargo build --release          # emulated board, for QEMU
//! adaptigrip run --emulated --firmware target/thumbv7em-none-eabihf/release/firmware-custom \
//!     --mode onboard --json
//! cargo build --release --no-default-features --target-dir target/board   # the real board
//! ```
#![no_std]
#![no_main]

use adaptigrip_firmware::core_api::{Controller, Sample, StiffnessEstimator, Target};
use adaptigrip_firmware::hw::firmware::DeviceParts;
use adaptigrip_firmware::{entry, run, CONTROL_PERIOD_S};

/// The name the image reports at the handshake (`run --combo NAME` must match it).
const NAME: &str = "ema+ffp";

/// Exponential moving average of the ten-sample secant slope dF/dx, in N/mm, taken only
/// when the force has moved enough for the slope to rise above the sensor noise.
struct SecantEma {
    window: [(f64, f64); 10],
    filled: usize,
    next: usize,
    estimate_n_per_mm: f64,
}

impl SecantEma {
    /// Weight of the newest slope.
    const ALPHA: f64 = 0.1;
    /// Smallest force change that counts as a slope, in N (several times the noise).
    const MIN_FORCE_CHANGE_N: f64 = 0.15;
    const MIN_N_PER_MM: f64 = 0.01;
    const MAX_N_PER_MM: f64 = 20.0;

    const fn new() -> Self {
        Self {
            window: [(0.0, 0.0); 10],
            filled: 0,
            next: 0,
            estimate_n_per_mm: 1.0,
        }
    }
}

impl StiffnessEstimator for SecantEma {
    fn update(&mut self, sample: &Sample) -> f64 {
        if self.filled == self.window.len() {
            // `next` is the oldest pair: the slope over the whole window.
            let (old_force_n, old_position_mm) = self.window[self.next];
            let force_change_n = sample.force_n - old_force_n;
            let slope = force_change_n / (sample.position_mm - old_position_mm);
            if force_change_n.abs() >= Self::MIN_FORCE_CHANGE_N && slope.is_finite() && slope > 0.0
            {
                let slope = slope.clamp(Self::MIN_N_PER_MM, Self::MAX_N_PER_MM);
                self.estimate_n_per_mm += Self::ALPHA * (slope - self.estimate_n_per_mm);
            }
        }
        self.window[self.next] = (sample.force_n, sample.position_mm);
        self.next = (self.next + 1) % self.window.len();
        self.filled = (self.filled + 1).min(self.window.len());
        self.estimate_n_per_mm
    }

    fn reset(&mut self) {
        *self = Self::new();
    }
}

/// A stiffness-scaled proportional controller with feed-forward of the target's rate:
/// v = (K_P (F_d - F) + dF_d/dt) / k̂, the rate from the target's change over one period.
/// With k̂ exact, the error decays by (1 - K_P T) a period; K_P T = 0.5 here.
struct RateFeedForwardP {
    period_s: f64,
    proportional_gain_per_s: f64,
    max_velocity_mm_s: f64,
    previous_target_n: Option<f64>,
}

impl Controller for RateFeedForwardP {
    fn update(&mut self, sample: &Sample, target: &Target<'_>, stiffness_n_per_mm: f64) -> f64 {
        let rate_n_per_s = self
            .previous_target_n
            .map_or(0.0, |previous| (target.force_n - previous) / self.period_s);
        self.previous_target_n = Some(target.force_n);
        let error_n = target.force_n - sample.force_n;
        let v = (self.proportional_gain_per_s * error_n + rate_n_per_s) / stiffness_n_per_mm;
        v.clamp(-self.max_velocity_mm_s, self.max_velocity_mm_s)
    }

    fn reset(&mut self) {
        self.previous_target_n = None;
    }

    fn period_s(&self) -> Option<f64> {
        Some(self.period_s)
    }
}

#[entry]
fn main() -> ! {
    run(DeviceParts {
        design: None,
        designer: None,
        name: NAME,
        controller_name: "ffp",
        estimator: SecantEma::new(),
        controller: RateFeedForwardP {
            period_s: CONTROL_PERIOD_S,
            proportional_gain_per_s: 0.5 / CONTROL_PERIOD_S,
            max_velocity_mm_s: 50.0,
            previous_target_n: None,
        },
    })
}
