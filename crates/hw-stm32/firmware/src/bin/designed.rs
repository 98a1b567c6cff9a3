//! The built-in image, `adaptigrip-firmware-designed`: every built-in estimator (least
//! squares, the Kalman filter, the LSTM, a fixed k̂; the LSTM's native network compiled in
//! from the repository's `models/lstm.bin`, checked by `build.rs`), `@lag` alignment, and the
//! stiffness-scaled PI with any gains and feed-forward or the MPC with any settings (`mpc`,
//! `mpc:lag`, solved onboard by the active-set solver), built from the design the host sends
//! with its configuration (`adaptigrip_hw_stm32::designed`). It boots as `lstm+pi`.
#![no_std]
#![no_main]

use adaptigrip_firmware::hw::designed::{build, DesignedController, DesignedEstimator};
use adaptigrip_firmware::hw::firmware::DeviceParts;
use adaptigrip_firmware::hw::protocol::{DesignProblem, EstimatorDesign, PartsDesign};
use adaptigrip_firmware::{entry, run, CONTROL_PERIOD_S};

/// Bytes aligned to 4, so that the network reads its weights as f32s (one load each).
#[repr(C, align(4))]
struct Aligned<T: ?Sized>(T);

/// The shipped model's native blob (`adaptigrip export-native` writes it from an ONNX model).
static MODEL: &Aligned<[u8]> = &Aligned(*include_bytes!(concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../../models/lstm.bin"
)));

/// The parts of `design`, the LSTM on the compiled-in network.
fn designer(
    design: &PartsDesign,
    period_s: f64,
) -> Result<(DesignedEstimator<'static>, DesignedController), DesignProblem> {
    build(design, period_s, Some(&MODEL.0))
}

/// The parts the image boots with. Not inlined: its temporaries (the parts' `Result` and
/// their copies) leave the stack before `run`, which never returns, takes it over.
#[inline(never)]
fn boot_parts() -> DeviceParts<DesignedEstimator<'static>, DesignedController> {
    let boot = PartsDesign::paper_pi(EstimatorDesign::Lstm);
    DeviceParts::designed("lstm+pi", "pi", boot, designer, CONTROL_PERIOD_S)
        .expect("the shipped models/lstm.bin is a 2x64 network (checked by the host tests)")
}

#[entry]
fn main() -> ! {
    run(boot_parts())
}
