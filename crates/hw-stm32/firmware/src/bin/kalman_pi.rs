//! The `kalman+pi` image: the Kalman filter on the generalized-stiffness model and the
//! stiffness-scaled PI.
#![no_std]
#![no_main]

use adaptigrip_firmware::estimators::{Kalman, KalmanSettings};
use adaptigrip_firmware::hw::firmware::DeviceParts;
use adaptigrip_firmware::{entry, paper_pi, run};

#[entry]
fn main() -> ! {
    run(DeviceParts {
        name: "kalman+pi",
        controller_name: "pi",
        estimator: Kalman::new(KalmanSettings::default()).expect("the default settings are valid"),
        controller: paper_pi(),
    })
}
