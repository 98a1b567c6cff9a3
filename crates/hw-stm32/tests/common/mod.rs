//! Helpers of the firmware property tests.

use adaptigrip_core::{Controller, StiffnessEstimator};
use adaptigrip_hw_stm32::firmware::{Board, Firmware};
use adaptigrip_hw_stm32::frame::FrameDecoder;
use adaptigrip_hw_stm32::protocol::DeviceMessage;

/// The device's messages queued since the last call.
pub fn drain<B: Board, E: StiffnessEstimator, C: Controller, const N: usize>(
    fw: &mut Firmware<B, E, C, N>,
    decoder: &mut FrameDecoder<DeviceMessage>,
) -> Vec<DeviceMessage> {
    let mut out = Vec::new();
    while let Some(b) = fw.pop_tx() {
        if let Some(Ok(m)) = decoder.push(b) {
            out.push(m);
        }
    }
    out
}

/// Proptest cases: `PROPTEST_CASES`, else `default`.
pub fn cases(default: u32) -> u32 {
    std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}
