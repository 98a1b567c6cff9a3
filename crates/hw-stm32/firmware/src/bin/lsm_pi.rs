//! The `lsm+pi` image: the least-squares estimator and the stiffness-scaled PI.
#![no_std]
#![no_main]

use adaptigrip_firmware::estimators::{Lsm, LsmSettings};
use adaptigrip_firmware::hw::firmware::DeviceParts;
use adaptigrip_firmware::{entry, paper_pi, run};

#[entry]
fn main() -> ! {
    run(DeviceParts {
        name: "lsm+pi",
        controller_name: "pi",
        estimator: Lsm::new(LsmSettings::default()).expect("the default settings are valid"),
        controller: paper_pi(),
    })
}
