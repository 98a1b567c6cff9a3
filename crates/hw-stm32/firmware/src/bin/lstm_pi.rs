//! The `lstm+pi` image: the LSTM residual estimator (the native network, its weights
//! compiled in from the repository's `models/lstm.bin`, checked by `build.rs`) and the
//! stiffness-scaled PI.
#![no_std]
#![no_main]

use adaptigrip_firmware::estimators::NativeLstmEstimator;
use adaptigrip_firmware::hw::firmware::DeviceParts;
use adaptigrip_firmware::{entry, paper_pi, run};

/// Bytes aligned to 4, so that the network reads its weights as f32s (one load each).
#[repr(C, align(4))]
struct Aligned<T: ?Sized>(T);

/// The shipped model's native blob (`adaptigrip export-native` writes it from an ONNX model).
static MODEL: &Aligned<[u8]> = &Aligned(*include_bytes!(concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../../models/lstm.bin"
)));

#[entry]
fn main() -> ! {
    let estimator: NativeLstmEstimator<'static, 2, 64> =
        NativeLstmEstimator::from_blob(&MODEL.0).expect("build.rs checked the blob");
    run(DeviceParts {
        name: "lstm+pi",
        controller_name: "pi",
        estimator,
        controller: paper_pi(),
    })
}
