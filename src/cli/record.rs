//! The `run.mcap` that `grasp` and `run` write beside `trace.csv` (`simulate`'s is
//! `adaptigrip::report::write_simulation_mcap`).

use adaptigrip::core::Trace;
use adaptigrip::recording::{write_run_mcap, RunEvent, RunMetadata};
pub use adaptigrip::report::model_sha256;
use adaptigrip::report::RUN_MCAP;
use std::path::Path;

/// Writes `dir/run.mcap` of `trace`.
pub fn write(
    dir: &Path,
    trace: &Trace,
    metadata: &RunMetadata,
    events: &[RunEvent],
) -> anyhow::Result<()> {
    write_run_mcap(&dir.join(RUN_MCAP), trace, metadata, events)?;
    Ok(())
}
